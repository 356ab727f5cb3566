//! The flight phases' tests.

use super::*;
use crate::deck_prediction::PredictionConfig;
use crate::types::{StateMatrix, StateVector, VEL};
use nalgebra::Matrix3;

fn cfg() -> PhaseConfig {
    PhaseConfig {
        converged_sigma_position: 0.05,
        converged_sigma_attitude_deg: 5.0,
        lost_track_s: 1.0,
        max_sigma_position: 0.3,
        max_deck_tilt_deg: 30.0,
        nis_window: 4,
        nis_false_alarm: 0.001,
        nis_max_ratio: 3.0,
        abort_height: 1.0,
        max_retries: 1,
        retry_settle_s: 2.0,
        commit: None,
        contact_check: None,
        min_fused_markers: 1,
    }
}

fn guidance() -> Guidance {
    let g = GuidanceConfig {
        k: 0.3,
        t_g: 8.0,
        touchdown_point: [0.0; 3],
        cg_height: 0.1,
    };
    Guidance::new(&cfg(), &g, TouchdownModel::at(0.1)).unwrap()
}

fn estimate(t: f64, sigma: f64) -> DeckEstimate {
    DeckEstimate {
        t,
        x: StateVector::zeros(),
        p: StateMatrix::identity() * sigma * sigma,
    }
}

fn rel(z: f64) -> RelativeKinematics {
    RelativeKinematics {
        position: Vector3::new(0.3, 0.0, z),
        velocity: Vector3::zeros(),
        r_id: Matrix3::identity(),
        vehicle_yaw: 0.0,
    }
}

/// A window of consistent fusions (what the core pushes on each fusion).
fn prove(g: &mut Guidance) {
    for _ in 0..4 {
        g.nis.push(16.0, 16);
    }
}

/// A fusion of `markers` lights at `t` whose NIS is its expectation (two rows a light).
fn fusion_of(t: f64, markers: usize, initialisation: u64) -> crate::estimator::FusionReport {
    crate::estimator::FusionReport {
        initialisation,
        t_capture: t,
        markers,
        rows: 4 * markers,
        nis: 4.0 * markers as f64,
    }
}

fn step(
    g: &mut Guidance,
    t: f64,
    e: Option<&DeckEstimate>,
    r: Option<&RelativeKinematics>,
    fused: f64,
) -> (GuidanceOutput, Vec<PhaseEvent>) {
    let mut ev = ArrayVec::new();
    let out = g.step(
        &GuidanceInput {
            t,
            estimate: e,
            rel: r,
            last_fused_capture: Some(fused),
            landed: false,
        },
        &mut ev,
    );
    (out, ev.to_vec())
}

#[test]
fn idle_tracking_approach_touchdown_landed() {
    let mut g = guidance();
    let loose = estimate(0.0, 0.2);
    assert_eq!(
        step(&mut g, 0.0, Some(&loose), Some(&rel(-1.2)), 0.0)
            .0
            .phase,
        Phase::Idle
    );
    let tight = estimate(0.1, 0.01);
    let (o, ev) = step(&mut g, 0.1, Some(&tight), Some(&rel(-1.2)), 0.1);
    assert_eq!(
        (o.phase, ev[0].reason),
        (Phase::Tracking, Reason::Converged)
    );
    assert!(o.mode.is_none(), "no offboard control before autonomy");
    g.set_autonomy(true);
    // Converged, but no window of fusions has tested it yet: not flown.
    let (o, _) = step(&mut g, 0.15, Some(&tight), Some(&rel(-1.2)), 0.15);
    assert_eq!((o.phase, o.mode), (Phase::Tracking, None));
    prove(&mut g);
    let (o, _) = step(&mut g, 0.2, Some(&tight), Some(&rel(-1.2)), 0.2);
    assert_eq!(o.phase, Phase::Approach);
    assert_eq!(o.mode, Some(ControlMode::Follow));
    assert!(o.setpoint.is_some());
    let (o, ev) = step(&mut g, 7.0, Some(&tight), Some(&rel(-0.05)), 7.0);
    assert_eq!(
        (o.phase, ev[0].reason),
        (Phase::Touchdown, Reason::TouchdownGap)
    );
    // Touchdown goes on without vision.
    let (o, _) = step(&mut g, 9.0, Some(&tight), Some(&rel(-0.02)), 7.0);
    assert_eq!(o.phase, Phase::Touchdown);
    let mut ev = ArrayVec::new();
    let o = g.step(
        &GuidanceInput {
            t: 9.1,
            estimate: Some(&tight),
            rel: Some(&rel(0.0)),
            last_fused_capture: Some(7.0),
            landed: true,
        },
        &mut ev,
    );
    assert_eq!(o.phase, Phase::Landed);
}

/// A lost track is not flown on: the autopilot holds until vision is back and the new
/// estimate has proven itself; then the abort holds at `abort_height` and retries once.
#[test]
fn lost_track_aborts_climbs_and_retries_once() {
    let mut g = guidance();
    let e = estimate(0.0, 0.01);
    g.set_autonomy(true);
    prove(&mut g);
    step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
    assert_eq!(
        step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1).0.phase,
        Phase::Approach
    );
    let (o, ev) = step(&mut g, 1.5, Some(&e), Some(&rel(-0.6)), 0.1);
    assert_eq!((o.phase, ev[0].reason), (Phase::Abort, Reason::LostTrack));
    assert_eq!(o.mode, None, "the autopilot holds");
    // The stale estimate is dropped; a new one is not flown before it has proven itself.
    let (o, _) = step(&mut g, 1.6, Some(&e), Some(&rel(-0.6)), 0.1);
    assert!(o.reset_estimator && o.mode.is_none());
    g.nis.clear();
    let (o, _) = step(&mut g, 2.0, Some(&e), Some(&rel(-0.7)), 2.0);
    assert_eq!(o.mode, None);
    prove(&mut g);
    // Then it climbs to the abort height above the target, over its current position.
    let (o, _) = step(&mut g, 2.1, Some(&e), Some(&rel(-0.7)), 2.1);
    assert_eq!(
        o.mode,
        Some(ControlMode::Hold {
            gap: Vector3::new(0.3, 0.0, -1.0)
        })
    );
    // Settled at the hold point with vision back: one retry, then no more.
    let (o, ev) = step(&mut g, 4.2, Some(&e), Some(&rel(-1.0)), 4.2);
    assert_eq!((o.phase, ev[0].reason), (Phase::Approach, Reason::Retry));
    assert_eq!(
        step(&mut g, 6.0, Some(&e), Some(&rel(-1.0)), 4.0).0.phase,
        Phase::Abort
    );
    assert_eq!(
        step(&mut g, 10.0, Some(&e), Some(&rel(-1.0)), 10.0).0.phase,
        Phase::Abort
    );
    assert_eq!(g.retries(), 1);
}

#[test]
fn inconsistent_estimate_aborts_and_is_reset_operator_abort_and_escalation() {
    let mut g = guidance();
    let e = estimate(0.0, 0.01);
    g.set_autonomy(true);
    prove(&mut g);
    step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
    step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
    for _ in 0..4 {
        g.nis.push(200.0, 16);
    }
    let (o, ev) = step(&mut g, 0.2, Some(&e), Some(&rel(-0.8)), 0.2);
    assert_eq!(
        (o.phase, ev[0].reason),
        (Phase::Abort, Reason::Inconsistent)
    );
    assert!(
        o.reset_estimator && o.mode.is_none(),
        "not flown on; the autopilot holds"
    );
    // A new estimate that has not yet passed a whole window is not flown either, however
    // converged it looks.
    g.nis.clear();
    g.nis.push(16.0, 16);
    let (o, _) = step(&mut g, 0.3, Some(&e), Some(&rel(-0.8)), 0.3);
    assert_eq!((o.phase, o.mode), (Phase::Abort, None));

    // The operator aborts a healthy approach: it climbs on the estimate at once.
    let mut g = guidance();
    g.set_autonomy(true);
    prove(&mut g);
    step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
    g.request_abort();
    let (o, ev) = step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
    assert_eq!(
        (o.phase, ev[0].reason),
        (Phase::Abort, Reason::OperatorAbort)
    );
    assert_eq!(
        o.mode,
        Some(ControlMode::Hold {
            gap: Vector3::new(0.3, 0.0, -1.0)
        })
    );

    let mut g = guidance();
    g.set_autonomy(true);
    prove(&mut g);
    step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
    step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
    g.escalate();
    let (o, ev) = step(&mut g, 0.2, Some(&e), Some(&rel(-0.8)), 0.2);
    assert_eq!((o.phase, ev[0].reason), (Phase::Abort, Reason::Escalation));
    assert_eq!(o.mode, None, "escalated: the autopilot holds");
    // No retry after an escalation.
    assert_eq!(
        step(&mut g, 9.0, Some(&e), Some(&rel(-1.0)), 9.0).0.phase,
        Phase::Abort
    );
}

/// A lock on a wrong association can be consistent with itself but shows a deck tilted as no
/// deck is: it is dropped before autonomy and aborts an approach, and is never flown.
#[test]
fn an_implausibly_tilted_deck_is_dropped_and_aborts() {
    let tilted = |z: f64| RelativeKinematics {
        r_id: Matrix3::from(nalgebra::Rotation3::from_euler_angles(
            40f64.to_radians(),
            0.0,
            0.0,
        )),
        ..rel(z)
    };
    let e = estimate(0.0, 0.01);
    let mut g = guidance();
    g.set_autonomy(true);
    prove(&mut g);
    let (o, _) = step(&mut g, 0.0, Some(&e), Some(&tilted(-0.8)), 0.0);
    assert_eq!((o.phase, o.mode), (Phase::Idle, None));
    assert!(o.reset_estimator);
    // A new, level estimate proves itself and goes on to approach; tilted mid-approach, it
    // aborts and is not flown.
    prove(&mut g);
    step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
    assert_eq!(
        step(&mut g, 0.2, Some(&e), Some(&rel(-0.8)), 0.2).0.phase,
        Phase::Approach
    );
    let (o, ev) = step(&mut g, 0.3, Some(&e), Some(&tilted(-0.7)), 0.3);
    assert_eq!((o.phase, ev[0].reason), (Phase::Abort, Reason::Implausible));
    assert!(o.reset_estimator && o.mode.is_none());
}

/// Why: an estimate the estimator restarted (a filter error, or a reset) has proven nothing
/// yet; if it inherited the old estimate's full window of consistent fusions, one fusion of a
/// wrong lock would be trusted. What: through the core's `guidance_step`, a fusion of a newer
/// initialisation, and a tick with no estimate, each leave the window unproven.
#[test]
fn a_restarted_estimate_inherits_no_proof_of_consistency() {
    use crate::core::{EstimatorOutput, guidance_step};
    use crate::estimator::FusionReport;
    use crate::types::ImuSample;
    let mut g = guidance();
    let mut seen = None;
    let imu = ImuSample {
        t: 0.0,
        specific_force: Vector3::new(0.0, 0.0, -9.81),
        gyro: Vector3::zeros(),
        attitude: nalgebra::UnitQuaternion::identity(),
    };
    let out = |t: f64, initialisation: u64, with_estimate: bool| EstimatorOutput {
        t,
        estimate: with_estimate.then(|| estimate(t, 0.01)),
        imu: Some(ImuSample { t, ..imu }),
        accel_bias: None,
        last_fused_capture: Some(t),
        fusion: with_estimate.then_some(FusionReport {
            initialisation,
            t_capture: t,
            markers: 4,
            rows: 16,
            nis: 16.0,
        }),
        initialisations: initialisation,
    };
    let mut t = 0.0;
    let mut fuse = |g: &mut Guidance, seen: &mut Option<f64>, init: u64, with: bool| {
        t += 0.1;
        guidance_step(g, seen, false, &out(t, init, with));
    };
    for _ in 0..4 {
        fuse(&mut g, &mut seen, 1, true);
    }
    assert!(
        g.nis.proven(),
        "four consistent fusions of one estimate prove it"
    );
    fuse(&mut g, &mut seen, 2, true);
    assert!(!g.nis.proven(), "a new initialisation starts a new window");
    for _ in 0..3 {
        fuse(&mut g, &mut seen, 2, true);
    }
    assert!(g.nis.proven());
    fuse(&mut g, &mut seen, 2, false);
    assert!(
        !g.nis.proven(),
        "a tick without an estimate empties the window"
    );
    fuse(&mut g, &mut seen, 3, true);
    assert!(!g.nis.proven());
}

/// Guidance of `c` in an abort entered with no estimate.
fn aborted(c: &PhaseConfig) -> Guidance {
    let gc = GuidanceConfig {
        k: 0.3,
        t_g: 8.0,
        touchdown_point: [0.0; 3],
        cg_height: 0.1,
    };
    let mut g = Guidance::new(c, &gc, TouchdownModel::at(0.1)).unwrap();
    let mut ev = ArrayVec::new();
    g.set_autonomy(true);
    g.request_abort();
    g.step(
        &GuidanceInput {
            t: 0.0,
            estimate: None,
            rel: None,
            last_fused_capture: None,
            landed: false,
        },
        &mut ev,
    );
    assert_eq!(g.phase(), Phase::Abort);
    g
}

/// The estimator's output at `t`: an estimate of position σ `sigma`, a level IMU at rest.
fn estimator_output(
    t: f64,
    sigma: f64,
    last_fused_capture: f64,
    fusion: Option<crate::estimator::FusionReport>,
) -> crate::core::EstimatorOutput {
    crate::core::EstimatorOutput {
        t,
        estimate: Some(estimate(t, sigma)),
        imu: Some(crate::types::ImuSample {
            t,
            specific_force: Vector3::new(0.0, 0.0, -9.81),
            gyro: Vector3::zeros(),
            attitude: nalgebra::UnitQuaternion::identity(),
        }),
        accel_bias: None,
        last_fused_capture: Some(last_fused_capture),
        initialisations: fusion.map_or(0, |f| f.initialisation),
        fusion,
    }
}

/// Why: in an abort, an estimate whose covariance has grown past the bound is dropped, but an
/// estimate just initialised starts with a large covariance; dropping it too would keep the
/// abort from ever re-acquiring. What: a new estimate above the bound is kept (and not flown),
/// the same estimate once converged and grown again is dropped.
#[test]
fn an_abort_drops_a_grown_estimate_but_lets_a_new_one_converge() {
    use crate::core::guidance_step;
    use crate::estimator::FusionReport;
    let mut g = aborted(&cfg());
    let mut seen = None;
    let mut t = 0.0;
    let mut tick = |g: &mut Guidance, sigma: f64| {
        t += 0.05;
        let fusion = FusionReport {
            initialisation: 1,
            t_capture: t,
            markers: 4,
            rows: 16,
            nis: 16.0,
        };
        guidance_step(
            g,
            &mut seen,
            false,
            &estimator_output(t, sigma, t, Some(fusion)),
        )
        .0
    };
    for _ in 0..6 {
        let out = tick(&mut g, 0.5);
        assert!(!out.reset_estimator, "a converging estimate is kept");
        assert!(out.mode.is_none(), "and not flown");
    }
    assert!(!tick(&mut g, 0.01).reset_estimator);
    assert!(
        tick(&mut g, 0.5).reset_estimator,
        "a converged estimate that grew is dropped"
    );
}

/// Why: with vision trusted only from fusions of two lights or more (`min_fused_markers`),
/// an initialisation reports no fusion, so in an abort a new estimate was stale from its
/// first tick and dropped, the next one too, every frame (1552 resets in one flight of the
/// lively deck: 23 of 200 landings ended aborted, never retrying). What: in an abort, a new
/// estimate with its initialisation's capture time and no fusion yet is kept, is fresh
/// through its first `lost_track_s`, and once that passes with no fusion it is dropped.
#[test]
fn an_abort_keeps_a_new_estimate_whose_initialisation_is_its_only_view() {
    use crate::core::guidance_step;
    let mut c = cfg();
    c.min_fused_markers = 2;
    let mut g = aborted(&c);
    let mut seen = None;
    let init_capture = 0.05;
    let tick = |g: &mut Guidance, seen: &mut Option<f64>, t: f64| {
        guidance_step(
            g,
            seen,
            false,
            &estimator_output(t, 0.01, init_capture, None),
        )
        .0
    };
    for k in 1..=19 {
        let out = tick(&mut g, &mut seen, init_capture + 0.05 * k as f64);
        assert!(!out.reset_estimator, "tick {k}: the new estimate is kept");
    }
    assert!(
        tick(&mut g, &mut seen, init_capture + 1.1).reset_estimator,
        "no fusion within lost_track_s: stale, dropped"
    );
}

fn committing_guidance() -> Guidance {
    committing_guidance_with(None, TouchdownModel::at(0.1))
}

fn committing_guidance_with(check: Option<ContactCheck>, td: TouchdownModel) -> Guidance {
    let mut c = cfg();
    c.contact_check = check;
    c.commit = Some(CommitConfig {
        height: 0.5,
        descent_s: 2.0,
        contact_s: Some(2.0),
        window_s: 0.5,
        max_heave_rate: 0.1,
        max_tilt_deg: 5.0,
        confidence: 0.99,
        max_wait_s: 3.0,
        prediction: PredictionConfig {
            sample_hz: 10.0,
            window_s: 10.0,
            min_history_s: 2.0,
            order: 4,
            observation_noise: [0.0; 3],
            integrated: [false; 3],
            baro_time_constant_s: None,
            trend_degree: [2; 3],
        },
    });
    let g = GuidanceConfig {
        k: 0.3,
        t_g: 8.0,
        touchdown_point: [0.0; 3],
        cg_height: 0.1,
    };
    Guidance::new(&c, &g, td).unwrap()
}

/// Approaches from 0.8 m to the commit height (0.45 m) by 3 s over estimate `e`.
fn to_the_commit_height(g: &mut Guidance, e: &DeckEstimate) {
    step(g, 2.9, Some(e), Some(&rel(-0.8)), 2.9);
    step(g, 2.95, Some(e), Some(&rel(-0.8)), 2.95);
    step(g, 3.0, Some(e), Some(&rel(-0.45)), 3.0);
}

/// A predictor that has seen 3 s of a still, level deck 0.45 m below a hovering vehicle.
fn seen_still(g: &mut Guidance) {
    seen_still_at(g, &nalgebra::Matrix3::identity());
}

/// The same with the deck held at attitude `r_id` (deck → NED).
fn seen_still_at(g: &mut Guidance, r_id: &nalgebra::Matrix3<f64>) {
    let p = g.predictor.as_mut().unwrap();
    let level = nalgebra::Matrix3::identity();
    for k in 0..=600 {
        let t = k as f64 * 0.005;
        p.on_imu(t, &Vector3::new(0.0, 0.0, -crate::frames::G0), &level);
        p.on_estimate(t, 0.45, r_id);
    }
    assert!(p.ready());
}

/// Why: after a commit, a contact the last look refuses is one window missed, not a failed
/// approach: the issue's design holds at the commit height and waits for the next window, and
/// a full wave-off (climb, settle, approach again) costs a lively deck several windows. What:
/// committed, the contact check at the switch refuses a rolling deck: back to waiting
/// (`contact-check`, its numbers in the event), held at the commit height; no window is
/// tested until the gap is back at the commit height, then the next commits; and the wait's
/// clock runs on from its first arrival, so `max_wait_s` still waves off.
#[test]
fn a_refused_contact_after_a_commit_goes_around_to_the_commit_height() {
    let still = estimate(0.0, 0.01);
    let mut rolling = estimate(0.0, 0.01);
    rolling.x[RATE] = 1.0;
    let committed = || {
        let mut g =
            committing_guidance_with(Some(contact_check()), touchdown_at_half_a_metre_a_second());
        seen_still(&mut g);
        g.set_autonomy(true);
        prove(&mut g);
        to_the_commit_height(&mut g, &still);
        let (o, _) = step(&mut g, 3.0, Some(&still), Some(&rel(-0.45)), 3.0);
        assert_eq!(o.phase, Phase::Approach);
        let (o, ev) = step(&mut g, 3.1, Some(&rolling), Some(&rel(-0.09)), 3.1);
        assert_eq!(
            (o.phase, ev[0].reason),
            (Phase::Waiting, Reason::ContactCheck)
        );
        assert_eq!(ev[0].detail, g.last_contact.map(Decision::Contact));
        assert_eq!(
            o.mode,
            Some(ControlMode::Hold {
                gap: Vector3::new(0.0, 0.0, -0.5)
            })
        );
        g
    };
    let mut g = committed();
    let tested = g.last_window.map(|w| w.t);
    let (o, ev) = step(&mut g, 3.2, Some(&still), Some(&rel(-0.2)), 3.2);
    assert!(o.phase == Phase::Waiting && ev.is_empty());
    assert_eq!(g.last_window.map(|w| w.t), tested, "no window tested below");
    let (o, ev) = step(&mut g, 3.4, Some(&still), Some(&rel(-0.46)), 3.4);
    assert_eq!(
        (o.phase, ev[0].reason),
        (Phase::Approach, Reason::Committed)
    );
    // Never back at the commit height: waved off 3 s after the first arrival.
    let mut g = committed();
    let (o, _) = step(&mut g, 5.9, Some(&still), Some(&rel(-0.2)), 5.9);
    assert_eq!(o.phase, Phase::Waiting);
    let (o, ev) = step(&mut g, 6.1, Some(&still), Some(&rel(-0.2)), 6.1);
    assert_eq!((o.phase, ev[0].reason), (Phase::Abort, Reason::WaveOff));
}

/// Why: a touchdown is only committed into a window the deck-motion forecast says is safe;
/// without a forecast, or with none safe in time, the approach must wave off, never descend.
/// What: the approach stops at the commit height and holds there over the spot; with no
/// forecast it waves off after `max_wait_s`; over a deck the predictor has seen still, it
/// commits at once and flies the final descent.
#[test]
fn the_approach_waits_at_the_commit_height_commits_or_waves_off() {
    let e = estimate(0.0, 0.01);
    // No forecast: wait, then wave off.
    let mut g = committing_guidance();
    g.set_autonomy(true);
    prove(&mut g);
    step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
    step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
    assert_eq!(g.phase(), Phase::Approach);
    let (o, ev) = step(&mut g, 0.2, Some(&e), Some(&rel(-0.45)), 0.2);
    assert_eq!(
        (o.phase, ev[0].reason),
        (Phase::Waiting, Reason::CommitHeight)
    );
    let (o, _) = step(&mut g, 0.3, Some(&e), Some(&rel(-0.45)), 0.3);
    assert_eq!(
        o.mode,
        Some(ControlMode::Hold {
            gap: Vector3::new(0.0, 0.0, -0.5)
        }),
        "holds over the spot at the commit height"
    );
    assert!(g.last_window.is_some_and(|w| !w.pass));
    let (o, _) = step(&mut g, 3.0, Some(&e), Some(&rel(-0.5)), 3.0);
    assert_eq!(o.phase, Phase::Waiting);
    let (o, ev) = step(&mut g, 3.3, Some(&e), Some(&rel(-0.5)), 3.3);
    assert_eq!((o.phase, ev[0].reason), (Phase::Abort, Reason::WaveOff));
    // A still deck, seen for 3 s: commit.
    let mut g = committing_guidance();
    seen_still(&mut g);
    g.set_autonomy(true);
    prove(&mut g);
    to_the_commit_height(&mut g, &e);
    assert_eq!(g.phase(), Phase::Waiting);
    let (o, ev) = step(&mut g, 3.0, Some(&e), Some(&rel(-0.45)), 3.0);
    assert_eq!(
        (o.phase, ev[0].reason),
        (Phase::Approach, Reason::Committed)
    );
    assert!(g.last_window.is_some_and(|w| w.pass));
    assert_eq!(ev[0].detail, g.last_window.map(Decision::Window));
    assert!(g.tau().is_active() && o.mode == Some(ControlMode::Follow));
    // Committed: the approach does not stop at the commit height again.
    let (o, _) = step(&mut g, 3.1, Some(&e), Some(&rel(-0.4)), 3.1);
    assert_eq!(o.phase, Phase::Approach);
}

/// Why: the touchdown criteria count the deck's tilt as its normal's angle from the vertical,
/// roll and pitch together; a commit test of each alone opens windows on a deck rolled and
/// pitched at once beyond the limit (the lively paper deck: committed at 8.5° each, met by
/// the contact check at 9.5–12.3° of tilt, waved off four times a run). What: over a deck held
/// still at roll 4° and pitch 4° (each below the 5° limit, tilted 5.66°) the window stays
/// shut; at roll 4° and pitch 0 it opens.
#[test]
fn the_commit_test_counts_roll_and_pitch_together_as_tilt() {
    let e = estimate(0.0, 0.01);
    let window_after_still_deck = |roll_deg: f64, pitch_deg: f64| {
        let mut g = committing_guidance();
        let r_id = crate::frames::euler_to_r(roll_deg.to_radians(), pitch_deg.to_radians(), 0.3);
        seen_still_at(&mut g, &r_id);
        g.set_autonomy(true);
        prove(&mut g);
        to_the_commit_height(&mut g, &e);
        step(&mut g, 3.0, Some(&e), Some(&rel(-0.45)), 3.0);
        (g.phase(), g.last_window.unwrap())
    };
    let (phase, w) = window_after_still_deck(4.0, 4.0);
    let tilt = (4f64.to_radians().cos().powi(2)).acos().to_degrees();
    assert_eq!(phase, Phase::Waiting, "{w:?}");
    assert!(!w.pass && (w.tilt_bound_deg - tilt).abs() < 0.01, "{w:?}");
    let (phase, w) = window_after_still_deck(4.0, 0.0);
    assert_eq!(phase, Phase::Approach, "{w:?}");
    assert!(w.pass && (w.tilt_bound_deg - 4.0).abs() < 0.01, "{w:?}");
}

fn touchdown_at_half_a_metre_a_second() -> TouchdownModel {
    TouchdownModel {
        switch_gap: 0.1,
        speed: Some(0.5),
        damping_xy: 0.0,
    }
}

fn contact_check() -> ContactCheck {
    ContactCheck {
        final_gap: 0.05,
        max_vertical_speed: 1.2,
        max_horizontal_speed: 0.45,
        max_miss: 0.8,
        max_tilt_deg: 8.5,
        confidence: None,
    }
}

/// Why: near the deck the lights leave the view and the estimate coasts on its rates; a
/// contact the nominal prediction passes may then be one the estimate cannot vouch for (a
/// run landed on an 11.6° deck so). What: a contact 1 s away with a 4° tilt passes the
/// nominal check; at 99 % it still passes with σ 0.1° and 0.1°/s, fails with σ 1.5° and
/// 1.5°/s (its tilt bound 4° + 2.33 · 1.5 · √2°), and the miss and speeds are raised by their
/// own σ;
/// without a confidence the prediction is unchanged; a confidence outside (0.5, 1) is refused.
#[test]
fn the_contact_check_bounds_the_contact_by_the_estimates_sigma() {
    let td = touchdown_at_half_a_metre_a_second();
    let mut r = rel(-0.5);
    r.r_id =
        nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), 4f64.to_radians()).into_inner();
    let nominal = contact_check().predict(&r, &Vector3::zeros(), &td);
    assert!(nominal.pass, "{nominal:?}");
    let sure = ContactCheck {
        confidence: Some(0.99),
        ..contact_check()
    };
    let sigma = |pos: f64, vel: f64, deg: f64| {
        let mut s = StateVector::zeros();
        s.fixed_rows_mut::<3>(POS).fill(pos);
        s.fixed_rows_mut::<3>(VEL).fill(vel);
        s.fixed_rows_mut::<3>(ATT).fill(deg.to_radians());
        s.fixed_rows_mut::<3>(RATE).fill(deg.to_radians());
        s
    };
    let z = normal_quantile(0.99);
    let small = sure.bounded(nominal, &sigma(0.01, 0.01, 0.1));
    assert!(small.pass, "{small:?}");
    let large = sure.bounded(nominal, &sigma(0.01, 0.01, 1.5));
    let want = nominal.tilt_deg + z * 1.5 * 2f64.sqrt();
    assert!(
        (large.tilt_deg - want).abs() < 1e-9 && !large.pass,
        "{large:?}"
    );
    assert!((large.miss - (nominal.miss + z * 0.02)).abs() < 1e-12);
    assert!((large.vertical_speed - (nominal.vertical_speed + z * 0.01)).abs() < 1e-12);
    assert_eq!(
        contact_check().bounded(nominal, &sigma(1.0, 1.0, 10.0)),
        nominal
    );
    for bad in [0.5, 1.0, f64::NAN] {
        let c = ContactCheck {
            confidence: Some(bad),
            ..contact_check()
        };
        assert!(c.validate().is_err(), "confidence {bad}");
    }
}

/// Why: the contact is what the criteria judge, so the check must predict it, not the state
/// at the switch. What: 0.5 m above the target at 0.5 m/s the contact is 1 s away; a sideways
/// drift of 0.6 m/s misses by its distance then, a deck rolling at 0.1 rad/s from 3° tilts
/// 3° + 5.7°, a closing speed above the descent speed is kept, each against its limit.
#[test]
fn the_contact_check_predicts_the_contact() {
    let c = contact_check();
    let td = touchdown_at_half_a_metre_a_second();
    let mut r = rel(-0.5);
    r.position.x = 0.1;
    let still = c.predict(&r, &Vector3::zeros(), &td);
    assert!((still.t_c - 1.0).abs() < 1e-12 && still.pass, "{still:?}");
    assert!((still.miss - 0.1).abs() < 1e-12 && still.tilt_deg.abs() < 1e-9);
    r.velocity = Vector3::new(0.0, 0.4, 1.3);
    let p = c.predict(&r, &Vector3::zeros(), &td);
    assert!((p.miss - (0.1f64.powi(2) + 0.4f64.powi(2)).sqrt()).abs() < 1e-12);
    // A controller that damps the drift at 2/s travels (1 − e⁻²)/2 of it.
    let damped = TouchdownModel {
        damping_xy: 2.0,
        ..td
    };
    let p = c.predict(&r, &Vector3::zeros(), &damped);
    let travel = 0.4 * (1.0 - (-2.0f64).exp()) / 2.0;
    assert!((p.miss - (0.1f64.powi(2) + travel * travel).sqrt()).abs() < 1e-12);
    assert!((p.vertical_speed - 1.3).abs() < 1e-12 && !p.pass);
    // A deck rolled 3° about its x axis, rolling on at 0.1 rad/s.
    let mut r = rel(-0.5);
    r.r_id =
        nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), 3f64.to_radians()).into_inner();
    let p = c.predict(&r, &Vector3::new(0.1, 0.0, 0.0), &td);
    let want = (3f64.to_radians() + 0.1f64).to_degrees();
    assert!((p.tilt_deg - want).abs() < 0.1, "{p:?} against {want}");
    assert!(!p.pass);
    let mut bad = contact_check();
    bad.max_miss = 0.0;
    let mut pc = cfg();
    pc.contact_check = Some(bad);
    let g = GuidanceConfig {
        k: 0.3,
        t_g: 8.0,
        touchdown_point: [0.0; 3],
        cg_height: 0.1,
    };
    assert!(matches!(
        Guidance::new(&pc, &g, td),
        Err(PhaseConfigError::Invalid("contact_check.max_miss", _))
    ));
    // The contact is timed by the touchdown controller's speed: none, no check.
    pc.contact_check = Some(contact_check());
    assert!(matches!(
        Guidance::new(&pc, &g, TouchdownModel::at(0.1)),
        Err(PhaseConfigError::Invalid("contact_check", _))
    ));
}

/// Why: a touchdown into a deck that is about to tilt or sway beyond the criteria must be
/// waved off while climbing away is still possible, and only then. What: at the switch a
/// tilting deck sends the approach to abort (`contact-check`) with a hold; a level deck goes
/// to touchdown, and a check failing below `final_gap` does not stop it.
#[test]
fn a_failed_contact_check_waves_off_above_the_final_gap_only() {
    let with_check = || {
        let mut pc = cfg();
        pc.contact_check = Some(contact_check());
        let g = GuidanceConfig {
            k: 0.3,
            t_g: 8.0,
            touchdown_point: [0.0; 3],
            cg_height: 0.1,
        };
        let mut g = Guidance::new(&pc, &g, touchdown_at_half_a_metre_a_second()).unwrap();
        g.set_autonomy(true);
        prove(&mut g);
        g
    };
    let mut e = estimate(0.0, 0.01);
    // A deck rolling at 1 rad/s: 0.09 m above the target at 0.5 m/s is 0.18 s, 10.3°.
    e.x[RATE] = 1.0;
    let mut g = with_check();
    step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
    step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
    let (o, ev) = step(&mut g, 0.2, Some(&e), Some(&rel(-0.09)), 0.2);
    assert_eq!(
        (o.phase, ev[0].reason),
        (Phase::Abort, Reason::ContactCheck)
    );
    assert!(matches!(o.mode, Some(ControlMode::Hold { .. })), "{o:?}");
    assert!(g.last_contact.is_some_and(|p| !p.pass && p.tilt_deg > 8.5));
    // The event carries what the check saw (for `/phase`, STATUSTEXT and the FMU's logger).
    assert_eq!(ev[0].detail, g.last_contact.map(Decision::Contact));
    // A level, still deck: touchdown.
    let e = estimate(0.0, 0.01);
    let mut g = with_check();
    step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
    step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
    let (o, ev) = step(&mut g, 0.2, Some(&e), Some(&rel(-0.09)), 0.2);
    assert_eq!(
        (o.phase, ev[0].reason),
        (Phase::Touchdown, Reason::TouchdownGap)
    );
    // In touchdown the deck starts rolling: above the final gap, wave off …
    let mut rolling = estimate(0.0, 0.01);
    rolling.x[RATE] = 1.0;
    let (o, ev) = step(&mut g, 0.3, Some(&rolling), Some(&rel(-0.08)), 0.3);
    assert_eq!(
        (o.phase, ev[0].reason),
        (Phase::Abort, Reason::ContactCheck)
    );
    // … below it, go on.
    let mut g = with_check();
    step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
    step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
    step(&mut g, 0.2, Some(&e), Some(&rel(-0.09)), 0.2);
    let (o, ev) = step(&mut g, 0.3, Some(&rolling), Some(&rel(-0.04)), 0.3);
    assert_eq!(o.phase, Phase::Touchdown);
    assert!(ev.is_empty());
}

/// Why: the window must be tested at the time the contact will come, or a safe window is
/// tested and an unsafe moment flown into. What: without `contact_s` the time is the tau
/// descent's to the switch gap plus the touchdown at its speed; with neither, the config is
/// refused by name.
#[test]
fn the_contact_time_is_the_descents_own() {
    let mut c = committing_guidance().cfg.clone();
    let commit = c.commit.as_mut().unwrap();
    commit.contact_s = None;
    commit.height = 0.5;
    commit.descent_s = 2.0;
    commit.window_s = 0.3;
    let g = GuidanceConfig {
        k: 0.3,
        t_g: 8.0,
        touchdown_point: [0.0; 3],
        cg_height: 0.1,
    };
    let gd = Guidance::new(&c, &g, touchdown_at_half_a_metre_a_second()).unwrap();
    let want = 2.0 * (1.0 - 0.2f64.powf(0.3)).sqrt() + 0.1 / 0.5;
    assert!(
        (gd.contact_time - want).abs() < 1e-12,
        "{}",
        gd.contact_time
    );
    assert!(matches!(
        Guidance::new(&c, &g, TouchdownModel::at(0.1)),
        Err(PhaseConfigError::Invalid("commit.contact_s", _))
    ));
}

/// Why: one light fused gives neither range nor attitude; an estimate fed only such fusions
/// drifts on the IMU while its vision still looks fresh (an unsafe contact on the lively paper
/// deck). What: with `min_fused_markers = 2`, fusions of one light do not keep vision fresh:
/// the approach aborts on a lost track `lost_track_s` after the last fusion of two; with the
/// default (1) the same fusions keep it going.
#[test]
fn fusions_of_too_few_lights_do_not_keep_vision_fresh() {
    let fusion = |t: f64, markers: usize| fusion_of(t, markers, 1);
    for (min, aborts) in [(2, true), (1, false)] {
        let mut c = cfg();
        c.min_fused_markers = min;
        let g = GuidanceConfig {
            k: 0.3,
            t_g: 8.0,
            touchdown_point: [0.0; 3],
            cg_height: 0.1,
        };
        let mut g = Guidance::new(&c, &g, TouchdownModel::at(0.1)).unwrap();
        g.set_autonomy(true);
        let e = estimate(0.0, 0.01);
        for k in 0..4 {
            g.on_fusion(&fusion(0.1 * k as f64, 4));
        }
        step(&mut g, 0.3, Some(&e), Some(&rel(-0.8)), 0.3);
        step(&mut g, 0.35, Some(&e), Some(&rel(-0.8)), 0.3);
        assert_eq!(g.phase(), Phase::Approach);
        // From here on one light a frame, every 0.1 s, for 2 s.
        let mut phase = g.phase();
        for k in 4..24 {
            let t = 0.1 * k as f64;
            g.on_fusion(&fusion(t, 1));
            phase = step(&mut g, t, Some(&e), Some(&rel(-0.8)), t).0.phase;
        }
        assert_eq!(phase == Phase::Abort, aborts, "min_fused_markers {min}");
    }
}

/// Why: fusions of one or two lights keep any pose, a wrong initialisation's from clutter
/// among them; before flight such an estimate must not linger. What: an estimate fused one
/// light a frame from its start is dropped once `lost_track_s` (1 s) has passed; one
/// confirmed by a fusion of three lights is kept when it goes on with fewer.
#[test]
fn an_estimate_not_confirmed_by_three_lights_is_dropped_before_flight() {
    let fusion = |t: f64, markers: usize| fusion_of(t, markers, 1);
    for (first, dropped) in [(1, true), (3, false)] {
        let mut g = guidance();
        let e = estimate(0.0, 0.01);
        let mut reset_at = None;
        for k in 0..30 {
            let t = 0.1 * k as f64;
            g.on_fusion(&fusion(t, if k == 0 { first } else { 1 }));
            let (o, _) = step(&mut g, t, Some(&e), Some(&rel(-0.8)), t);
            if o.reset_estimator && reset_at.is_none() {
                reset_at = Some(t);
            }
        }
        match (dropped, reset_at) {
            (true, Some(t)) => assert!((1.0..1.3).contains(&t), "dropped at {t}"),
            (false, None) => {}
            _ => panic!("first fusion of {first} lights: reset at {reset_at:?}"),
        }
    }
}

/// Why: a relock replaces the estimate an approach was flown on by an unproven one. What:
/// in an approach, fusions of a newer initialisation wave off with `estimator-reset`.
#[test]
fn an_approach_waves_off_when_its_estimate_is_replaced() {
    let fusion = |t: f64, initialisation: u64| fusion_of(t, 4, initialisation);
    let mut g = guidance();
    g.set_autonomy(true);
    let e = estimate(0.0, 0.01);
    for k in 0..4 {
        g.on_fusion(&fusion(0.1 * k as f64, 1));
    }
    step(&mut g, 0.3, Some(&e), Some(&rel(-0.8)), 0.3);
    step(&mut g, 0.35, Some(&e), Some(&rel(-0.8)), 0.3);
    assert_eq!(g.phase(), Phase::Approach);
    g.on_fusion(&fusion(0.4, 1));
    step(&mut g, 0.4, Some(&e), Some(&rel(-0.8)), 0.4);
    assert_eq!(g.phase(), Phase::Approach);
    g.on_fusion(&fusion(0.45, 2));
    let (o, ev) = step(&mut g, 0.45, Some(&e), Some(&rel(-0.8)), 0.45);
    assert_eq!(o.phase, Phase::Abort);
    assert_eq!(ev[0].reason, Reason::EstimatorReset);
}

/// The logs' names are serde's (the flight log writes the serialised reason).
#[test]
fn reason_names_are_the_serialised_ones() {
    for r in [
        Reason::Converged,
        Reason::EstimateLost,
        Reason::AutonomyEnabled,
        Reason::AutonomyDisabled,
        Reason::TouchdownGap,
        Reason::Contact,
        Reason::LostTrack,
        Reason::Inconsistent,
        Reason::CovarianceTooLarge,
        Reason::Implausible,
        Reason::OperatorAbort,
        Reason::EstimatorReset,
        Reason::Retry,
        Reason::Escalation,
        Reason::CommitHeight,
        Reason::Committed,
        Reason::WaveOff,
        Reason::ContactCheck,
    ] {
        let v = toml::Value::try_from(std::collections::BTreeMap::from([("r", r)])).unwrap();
        assert_eq!(v["r"].as_str(), Some(r.name()), "{r:?}");
    }
}

#[test]
fn chi_square_quantiles() {
    // Reference values: regularised incomplete gamma inverted by bisection.
    for (p, k, q, tol) in [
        (0.975, 600.0, 669.7692, 5e-4),
        (0.025, 600.0, 534.0186, 5e-4),
        (0.999, 16.0, 39.25235, 5e-3),
        (0.5, 12.0, 11.34032, 5e-3),
    ] {
        let v = chi2_quantile(p, k);
        assert!(
            (v - q).abs() / q < tol,
            "chi2({p}, {k}) = {v}, expected {q}"
        );
    }
    assert!((normal_quantile(0.975) - 1.959964).abs() < 1e-6);
}
