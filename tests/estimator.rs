//! The estimator on bad input, over a long run, and the determinism of the lockstep runner.

mod common;
use common::*;
use deckland_flight::deck_model::filter_state;
use deckland_flight::types::{Detection, Frame, ImuSample};
use deckland_world::runner::{Lockstep, RunOptions, run, true_relative_state};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};

fn opts(seed: u64) -> RunOptions {
    RunOptions {
        seed,
        record: false,
        keep_commands: false,
    }
}

/// The paper's estimator with its lights and camera mount, for the tests that feed it by hand.
struct Bench {
    flight: deckland_flight::core::FlightConfig,
    markers: Vec<Vector3<f64>>,
    mount: deckland_flight::camera::Mount,
    estimator: deckland_flight::estimator::DeckEstimator,
}

fn bench() -> Bench {
    let flight = scenario("paper-moving").flight_config();
    let markers: Vec<Vector3<f64>> = flight.markers.iter().map(|m| Vector3::from(*m)).collect();
    let mount = deckland_flight::camera::Mount::from(&flight.mount);
    let estimator =
        deckland_flight::estimator::DeckEstimator::new(&flight.estimator, &markers, mount).unwrap();
    Bench {
        flight,
        markers,
        mount,
        estimator,
    }
}

/// A level, unrotating vehicle at rest: gravity alone.
fn hover_imu(t: f64) -> ImuSample {
    ImuSample {
        t,
        specific_force: Vector3::new(0.0, 0.0, -deckland_flight::frames::G0),
        gyro: Vector3::zeros(),
        attitude: nalgebra::UnitQuaternion::identity(),
    }
}

impl Bench {
    fn estimator_config(&self) -> &deckland_flight::estimator::EstimatorConfig {
        &self.flight.estimator
    }

    /// A frame of the lights' true bearings from the relative state `truth` (deck at rest),
    /// each with ±2 mrad of uniform noise and the given rates.
    fn frame(
        &self,
        truth: &deckland_flight::types::StateVector,
        t_capture: f64,
        seq: u64,
        rate: Option<[f64; 2]>,
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Frame {
        let mut f = Frame {
            t_capture,
            seq,
            detections: Default::default(),
            rate_interval: rate.map(|_| 0.035),
        };
        for b in &self.markers {
            let z = deckland_flight::deck_model::predict_marker(
                &filter_state(truth, &Vector3::zeros(), &Vector3::zeros()),
                &Vector3::zeros(),
                b,
                &self.mount.s_c,
                &self.mount.r_ch,
            );
            let n: f64 = rng.random_range(-0.002..0.002);
            f.detections.push(Detection {
                azimuth: z[0] + n,
                depression: z[1] - n,
                rate,
                size_rad: None,
            });
        }
        f
    }
}

fn assert_finite_estimate(ls: &Lockstep) {
    let e = ls.core.estimator.estimate().expect("estimate");
    assert!(e.x.iter().all(|v| v.is_finite()) && e.p.iter().all(|v| v.is_finite()));
    assert!(e.p.cholesky().is_some(), "covariance positive definite");
}

/// A NaN IMU sample, a frame with no markers, a frame with 20 spurious lights and out-of-order
/// timestamps, mid-approach: each is rejected and counted, nothing panics, the estimate stays
/// finite and close to the truth, and the landing still completes safely.
#[test]
fn bad_input_is_rejected_and_counted_and_the_landing_completes() {
    let sc = scenario("paper-moving");
    let mut ls = Lockstep::new(&sc, opts(7)).unwrap();
    ls.advance(6.0);
    assert_finite_estimate(&ls);
    let last = *ls.core.estimator.last_imu().expect("imu");
    let before = *ls.core.estimator.stats();

    // NaN IMU sample.
    let mut nan = last;
    nan.t += 0.001;
    nan.specific_force.x = f64::NAN;
    assert!(ls.core.on_imu(&nan).is_err());
    // Spike beyond the sensor range.
    let mut spike = last;
    spike.t += 0.001;
    spike.gyro.z = 1e4;
    assert!(ls.core.on_imu(&spike).is_err());
    // Out-of-order IMU timestamp.
    let old = ImuSample {
        t: last.t - 0.5,
        ..last
    };
    assert!(ls.core.on_imu(&old).is_err());
    let s = *ls.core.estimator.stats();
    assert_eq!(s.imu_rejected_nonfinite, before.imu_rejected_nonfinite + 1);
    assert_eq!(s.imu_rejected_range, before.imu_rejected_range + 1);
    assert_eq!(s.imu_rejected_order, before.imu_rejected_order + 1);
    assert_finite_estimate(&ls);

    // A frame with no markers.
    let t_c = last.t - 0.002;
    ls.core.on_frame(&Frame {
        t_capture: t_c,
        seq: 90_000,
        detections: Default::default(),
        rate_interval: None,
    });
    assert_eq!(
        ls.core.estimator.stats().frames_without_match,
        before.frames_without_match + 1
    );

    // The true lights of this instant plus 20 spurious ones, shuffled in among them.
    let vs = *ls.sim.world.airframe.vehicle.state();
    let deck = ls.sim.world.deck_state(ls.time());
    let truth = true_relative_state(&vs, &deck);
    let mount = *ls.core.estimator.mount();
    let markers: Vec<Vector3<f64>> = ls.core.estimator.markers().to_vec();
    let mut dets = Vec::new();
    for b in &markers {
        let z = deckland_flight::deck_model::predict_marker(
            &filter_state(&truth, &last.gyro, &Vector3::zeros()),
            &last.gyro,
            b,
            &mount.s_c,
            &mount.r_ch,
        );
        dets.push(Detection {
            azimuth: z[0],
            depression: z[1],
            rate: None,
            size_rad: None,
        });
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for _ in 0..20 {
        dets.push(Detection {
            azimuth: rng.random_range(-0.9..0.9),
            depression: rng.random_range(-0.7..0.7),
            rate: None,
            size_rad: None,
        });
    }
    let mut frame = Frame {
        t_capture: last.t - 0.001,
        seq: 90_001,
        detections: Default::default(),
        rate_interval: None,
    };
    frame.detections.extend(dets);
    let before_spurious = *ls.core.estimator.stats();
    ls.core.on_frame(&frame);
    let s = *ls.core.estimator.stats();
    assert_eq!(
        s.frames_fused,
        before_spurious.frames_fused + 1,
        "the frame is fused"
    );
    let associated = s.detections_associated - before_spurious.detections_associated;
    let rejected = s.detections_unassociated - before_spurious.detections_unassociated;
    assert!((3..=4).contains(&associated), "associated {associated}");
    assert!(
        rejected >= 20,
        "spurious lights rejected and counted: {rejected}"
    );
    assert_finite_estimate(&ls);
    // A non-finite detection and a frame captured before the last fused one.
    let mut bad = Frame {
        t_capture: last.t - 0.0005,
        seq: 90_002,
        detections: Default::default(),
        rate_interval: None,
    };
    bad.detections.push(Detection {
        azimuth: f64::NAN,
        depression: 0.0,
        rate: None,
        size_rad: None,
    });
    ls.core.on_frame(&bad);
    ls.core.on_frame(&Frame {
        t_capture: last.t - 0.2,
        seq: 90_003,
        detections: Default::default(),
        rate_interval: None,
    });
    let s2 = *ls.core.estimator.stats();
    assert_eq!(s2.detections_nonfinite, s.detections_nonfinite + 1);
    assert!(s2.frames_rejected_order > s.frames_rejected_order);
    let e = ls.core.estimator.estimate().unwrap();
    assert!(
        (e.r() - truth.fixed_rows::<3>(0)).norm() < 0.05,
        "estimate still near the truth"
    );

    let summary = ls.run().summary;
    println!("{}", describe(&summary));
    assert!(
        summary.safe,
        "landing after bad input: {:?}",
        summary.outcome
    );
}

/// Spurious lights in every frame (a few per frame on average) during a whole flight: the gate
/// rejects them and the landing is safe.
#[test]
fn landing_with_spurious_lights_in_every_frame() {
    let mut sc = scenario("paper-moving");
    sc.camera.spurious_per_frame = 2.0;
    let runs = fly_seeds(&sc, 1..=8u64);
    for s in &runs {
        println!(
            "{} unassociated={}",
            describe(s),
            s.estimator.detections_unassociated
        );
        assert!(s.safe, "seed {}", s.seed);
        assert!(s.estimator.detections_unassociated > 0);
    }
}

/// Ten minutes of tracking a moving deck while hovering: the covariance stays symmetric positive
/// definite and finite at every IMU step, with no Cholesky repair needed.
#[test]
fn covariance_stays_symmetric_positive_definite_over_ten_minutes() {
    let mut sc = scenario("paper-moving");
    sc.sim.duration = 600.0;
    sc.sim.autonomy_at = f64::INFINITY;
    let mut ls = Lockstep::new(&sc, opts(11)).unwrap();
    let mut checked = 0u64;
    let mut last_t = f64::NEG_INFINITY;
    while ls.step() {
        if let Some(e) = ls.core.estimator.estimate()
            && e.t > last_t
        {
            last_t = e.t;
            assert!(e.p.iter().all(|v| v.is_finite()), "finite at {}", e.t);
            assert!(
                (e.p - e.p.transpose()).norm() <= 1e-12 * e.p.norm(),
                "symmetric at {}",
                e.t
            );
            assert!(e.p.cholesky().is_some(), "positive definite at {}", e.t);
            checked += 1;
        }
    }
    assert!(ls.time() > 599.0, "ran ten minutes: {}", ls.time());
    assert!(checked > 110_000, "checked {checked} estimates");
    let u = ls.core.estimator.ukf_stats();
    println!(
        "ukf stats over ten minutes: {u:?}; estimator: {:?}",
        ls.core.estimator.stats()
    );
    assert_eq!(u.covariance_repairs, 0);
    assert_eq!(ls.core.estimator.stats().resets, 0);
}

/// Determinism: the same scenario and seed give the same commands, float for float.
#[test]
fn same_seed_same_commands() {
    let sc = scenario("paper-moving");
    let o = RunOptions {
        seed: 5,
        record: true,
        keep_commands: true,
    };
    let a = run(&sc, o).unwrap();
    let b = run(&sc, o).unwrap();
    assert!(!a.commands.is_empty());
    assert_eq!(a.commands, b.commands);
    assert_eq!(a.series.len(), b.series.len());
    let c = run(&sc, RunOptions { seed: 6, ..o }).unwrap();
    assert_ne!(a.commands, c.commands, "a different seed flies differently");
}

/// Latency compensation is exact: frames delivered 120 ms after capture give the same estimate
/// as the same frames delivered at once, because each is fused at its capture time from the
/// stored history and the stored IMU samples are replayed after it.
#[test]
fn late_frames_are_fused_at_their_capture_time() {
    let b = bench();
    let mut now = b.estimator.clone();
    let mut late = now.clone();
    // A hovering vehicle over a still deck 1.2 m below, slightly yawed.
    let mut truth = deckland_flight::types::StateVector::zeros();
    truth[0] = 0.2;
    truth[1] = -0.1;
    truth[2] = 1.2;
    truth[5] = 0.3;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut queue: Vec<(f64, Frame)> = Vec::new();
    for k in 0..600u64 {
        let t = k as f64 * 0.005;
        now.on_imu(&hover_imu(t)).unwrap();
        late.on_imu(&hover_imu(t)).unwrap();
        if k % 7 == 3 {
            // Captured between two IMU samples.
            let f = b.frame(&truth, t - 0.0021, k, None, &mut rng);
            now.on_frame(&f);
            queue.push((t + 0.12, f));
        }
        while queue.first().is_some_and(|(td, _)| *td <= t) {
            late.on_frame(&queue.remove(0).1);
        }
    }
    for (_, f) in queue.drain(..) {
        late.on_frame(&f);
    }
    let (a, b) = (now.estimate().unwrap(), late.estimate().unwrap());
    assert_eq!(now.stats().frames_fused, late.stats().frames_fused);
    assert!(now.stats().frames_fused > 80);
    assert!(
        (a.x - b.x).norm() < 1e-9,
        "states differ by {}",
        (a.x - b.x).norm()
    );
    assert!(
        (a.p - b.p).norm() < 1e-12,
        "covariances differ by {}",
        (a.p - b.p).norm()
    );
    assert!(
        (a.r() - truth.fixed_rows::<3>(0)).norm() < 0.01,
        "converged near the truth"
    );
}

/// Sensor faults of a plan reach the flight side in the lockstep runner: an IMU NaN burst is
/// rejected sample by sample, a camera dropout leaves frames without lights, spurious lights are
/// rejected by the gate, an occlusion hides lights; the landing still completes safely.
#[test]
fn sensor_faults_reach_the_estimator_and_are_survived() {
    use deckland_world::faults::FaultPlan;
    let sc = scenario("paper-moving");
    let plan: FaultPlan = toml::from_str(
        r#"
        [[faults]]
        at = 5.0
        target = "imu"
        kind = "imu-nan"
        duration = 0.05
        [[faults]]
        at = 5.5
        target = "camera"
        kind = "camera-dropout"
        duration = 0.3
        [[faults]]
        at = 6.0
        target = "camera"
        kind = "spurious"
        duration = 1.0
        per_frame = 3.0
        [[faults]]
        at = 7.5
        target = "camera"
        kind = "occlusion"
        duration = 0.5
        markers = [0]
        "#,
    )
    .unwrap();
    let r = Lockstep::with_faults(&sc, opts(31), &plan).unwrap().run();
    let s = &r.summary;
    println!("{} {:?}", describe(s), s.estimator);
    assert!(
        s.estimator.imu_rejected_nonfinite >= 9,
        "NaN samples rejected"
    );
    assert!(
        s.estimator.frames_without_match >= 8,
        "dropout frames carry no lights"
    );
    assert!(
        s.estimator.detections_unassociated >= 60,
        "spurious lights rejected"
    );
    assert!(s.safe, "landing safe: {:?}", s.outcome);
}

/// Why: an IMU spike late in the approach (±0.7 rad/s and m/s² on each axis, random signs, for
/// 80 ms) tilted the estimate by a few degrees: every light then fell outside the association
/// gate, nothing more was fused, and the vehicle flew the wrong estimate down (13 % and 15 % of
/// landings unsafe with the spike at 8.5 s and 9.3 s; random-fault run 73). What: the samples
/// accepted between refused spikes add the disturbance's doubt to the covariance, so the gate
/// takes the lights again; a lock that fuses nothing is replaced by a fresh pose outside its
/// uncertainty. Claim: over 40 seeds at each spike time, no landing is unsafe (a wave-off is
/// allowed), and the doubt was added.
#[test]
fn an_imu_spike_late_in_the_approach_is_survived() {
    use deckland_world::faults::FaultPlan;
    use rayon::prelude::*;
    let sc = scenario("paper-moving");
    let mut doubted = 0;
    for at in [8.5, 9.3] {
        let plan: FaultPlan = toml::from_str(&format!(
            "[[faults]]\nat = {at}\ntarget = \"imu\"\nkind = \"imu-spike\"\n\
             duration = 0.08\nmagnitude = 0.7\n"
        ))
        .unwrap();
        let runs: Vec<_> = (100_000..100_040u64)
            .into_par_iter()
            .map(|seed| {
                Lockstep::with_faults(&sc, opts(seed), &plan)
                    .unwrap()
                    .run()
                    .summary
            })
            .collect();
        none_unsafe(&runs);
        doubted += runs.iter().map(|s| s.estimator.imu_doubted).sum::<u64>();
    }
    assert!(doubted > 0, "the spikes opened no disturbance");
}

/// Why: the IMU gate once refused real flight (a body rate that steps with the command, a
/// vibrating gyro) because the filter differenced the gyro. What: mid-approach, a gyro that steps
/// by 0.8 rad/s and stays there is taken at once, and so is a vibrating gyro (0.02 rad/s per
/// sample, white); a one-sample jump of 1.5 rad/s (300 rad/s² at 200 Hz, beyond the rotors) is
/// refused as a spike, and a step that persists is taken after the gate's count of refusals.
#[test]
fn the_imu_gate_takes_real_rate_steps_and_vibration_and_refuses_spikes() {
    let sc = scenario("paper-moving");
    let mut ls = Lockstep::new(&sc, opts(9)).unwrap();
    ls.advance(6.0);
    let last = *ls.core.estimator.last_imu().expect("imu");
    let base = *ls.core.estimator.stats();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut t = last.t;
    let mut sample = |gyro: Vector3<f64>| {
        t += 0.005;
        ImuSample { t, gyro, ..last }
    };
    // A real step, then vibration on top of it.
    assert!(
        ls.core
            .on_imu(&sample(last.gyro + Vector3::new(0.8, -0.8, 0.3)))
            .is_ok()
    );
    for _ in 0..200 {
        let n = Vector3::from_fn(|_, _| 0.02 * rng.random_range(-1.7..1.7));
        let s = sample(last.gyro + Vector3::new(0.8, -0.8, 0.3) + n);
        assert!(ls.core.on_imu(&s).is_ok(), "vibration refused");
    }
    let s = *ls.core.estimator.stats();
    assert_eq!(s.imu_rejected_step, base.imu_rejected_step);
    // A spike of 1.5 rad/s in one sample is refused; the sample after it is taken.
    let here = ls.core.estimator.last_imu().unwrap().gyro;
    assert!(
        ls.core
            .on_imu(&sample(here + Vector3::new(1.5, 0.0, 0.0)))
            .is_err()
    );
    assert!(ls.core.on_imu(&sample(here)).is_ok());
    assert_eq!(
        ls.core.estimator.stats().imu_rejected_step,
        base.imu_rejected_step + 1
    );
    // A jump that persists is taken after `imu_step_rejections_max` refusals.
    let max = sc.estimator.imu_step_rejections_max as usize;
    let jumped = here + Vector3::new(0.0, 1.5, 0.0);
    let taken = (0..=max)
        .filter(|_| ls.core.on_imu(&sample(jumped)).is_ok())
        .count();
    assert_eq!(taken, 1, "refused {max} times, then taken");
    assert_finite_estimate(&ls);
}

/// Why: a light missed in one frame is paired by the bearing tracker in the next with whatever
/// lit the missed frame nearby, a clutter light: its rate is then off by about 1 rad/s, and fused
/// beside the light's good bearing it pulls the estimate and trips the NIS monitor (every abort
/// of 100 cluttered landings before the fix). What: two estimators over a still deck fed the
/// same frames with bearing rates, one of them with light 0's rate 1 rad/s off in every fourth
/// frame. Claim: those rates are rejected and counted, the good ones never, and the two
/// estimates stay within 2 mm and 0.2° of each other.
#[test]
fn a_bearing_rate_from_a_wrong_pairing_is_rejected() {
    let b = bench();
    let mut good = b.estimator.clone();
    let mut bad = good.clone();
    let mut truth = deckland_flight::types::StateVector::zeros();
    truth[0] = 0.1;
    truth[1] = 0.05;
    truth[2] = 1.1;
    truth[5] = -0.4;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut wrong = 0;
    for k in 0..900u64 {
        let t = k as f64 * 0.005;
        good.on_imu(&hover_imu(t)).unwrap();
        bad.on_imu(&hover_imu(t)).unwrap();
        if k % 7 != 3 {
            continue;
        }
        let mut f = b.frame(&truth, t, k, (k > 7).then_some([0.0, 0.0]), &mut rng);
        good.on_frame(&f);
        if k > 7 && (k / 7) % 4 == 0 {
            // The first light is the first detection: paired with a clutter light.
            f.detections[0].rate = Some([1.0, -1.0]);
            wrong += 1;
        }
        bad.on_frame(&f);
    }
    assert_eq!(good.stats().rates_rejected, 0);
    assert!(
        bad.stats().rates_rejected >= wrong - 1 && bad.stats().rates_rejected <= wrong,
        "{} of {wrong} wrong rates rejected",
        bad.stats().rates_rejected
    );
    let (a, b) = (good.estimate().unwrap(), bad.estimate().unwrap());
    assert!(
        (a.r() - b.r()).norm() < 0.002,
        "{} m apart",
        (a.r() - b.r()).norm()
    );
    let dpsi = (a.x[5] - b.x[5]).abs().to_degrees();
    assert!(dpsi < 0.2, "{dpsi}° apart");
}

/// Why: a landing light seen from 1.2 m is a blob of a known size, and a glint or a hot pixel is
/// smaller. What: with `light_radius_m`, a detection whose half-maximum radius is below
/// `min_light_size_fraction` of a light's image at the farthest a light can be is rejected and
/// counted once the estimate stands, and the lights at their true size are fused as before (the
/// same estimate to the bit as frames without the small detections); before the estimate
/// stands, nothing is judged by size.
#[test]
fn detections_smaller_than_a_light_at_the_estimated_range_are_rejected() {
    let b = bench();
    let radius = b
        .estimator_config()
        .light_radius_m
        .expect("the built-in gates");
    let mut gated = b.estimator.clone();
    let mut clean = b.estimator.clone();
    let mut truth = deckland_flight::types::StateVector::zeros();
    truth[2] = 1.2;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut small_before_init = 0;
    for k in 0..400u64 {
        let t = k as f64 * 0.005;
        gated.on_imu(&hover_imu(t)).unwrap();
        clean.on_imu(&hover_imu(t)).unwrap();
        if k % 7 != 3 {
            continue;
        }
        let mut f = b.frame(&truth, t - 0.0021, k, None, &mut rng);
        clean.on_frame(&f);
        // Every light at a Gaussian spot's half-maximum radius (0.59 of its image radius), and
        // a speck a tenth of that beside the first.
        for d in &mut f.detections {
            d.size_rad = Some(0.59 * radius / 1.2);
        }
        let mut speck = f.detections[0];
        speck.azimuth += 0.05;
        speck.size_rad = Some(0.059 * radius / 1.2);
        f.detections.push(speck);
        if !gated.is_initialised() {
            small_before_init += 1;
        }
        gated.on_frame(&f);
    }
    let s = gated.stats();
    assert!(s.frames_fused > 40, "{s:?}");
    assert_eq!(s.frames_fused, clean.stats().frames_fused);
    assert!(small_before_init >= 1);
    assert_eq!(
        s.detections_too_small,
        s.frames_received - small_before_init,
        "the speck of every frame after the first"
    );
    assert_eq!(gated.estimate().unwrap().x, clean.estimate().unwrap().x);
}

/// Why (issue 16, item 2): an IMU sample stamped far ahead was accepted, after which every
/// later sample was "out of order" for the rest of the flight; a clock that restarts (an
/// autopilot reboot) latched the same way; and an estimate flown across a jump of 2⁴⁰ µs would
/// be 10⁸ RK4 steps. What: a sample more than `IMU_TIME_JUMP_S` from the previous one is
/// rejected and counted and the estimate stands; `IMU_TIME_JUMP_CONFIRM` in a row on a new time
/// base are a clock that moved: the estimate is dropped (it cannot be carried over), the history
/// restarts there, and the lights initialise it again.
#[test]
fn an_imu_time_jump_is_rejected_or_restarts_the_estimator_never_latches() {
    use deckland_flight::estimator::{IMU_TIME_JUMP_CONFIRM, ImuRejection};
    let b = bench();
    let mut est = b.estimator.clone();
    let mut truth = deckland_flight::types::StateVector::zeros();
    truth[2] = 1.2;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut feed = |est: &mut deckland_flight::estimator::DeckEstimator, t0: f64, n: u64| {
        for k in 0..n {
            let t = t0 + k as f64 * 0.005;
            est.on_imu(&hover_imu(t)).unwrap();
            if k % 7 == 3 {
                est.on_frame(&b.frame(&truth, t - 0.0021, k, None, &mut rng));
            }
        }
    };
    feed(&mut est, 10.0, 200);
    assert!(est.is_initialised());
    let t_last = est.last_imu().unwrap().t;
    // One sample 2⁴⁰ µs ahead: rejected, and the next sample goes on.
    assert_eq!(
        est.on_imu(&hover_imu(t_last + (1u64 << 40) as f64 * 1e-6)),
        Err(ImuRejection::TimeJump)
    );
    est.on_imu(&hover_imu(t_last + 0.005)).unwrap();
    assert!(est.is_initialised());
    assert_eq!(est.stats().imu_rejected_time_jump, 1);
    // The clock restarts at 0: rejected until confirmed, then a fresh start.
    for k in 0..IMU_TIME_JUMP_CONFIRM - 1 {
        assert!(est.on_imu(&hover_imu(k as f64 * 0.005)).is_err());
    }
    let t = (IMU_TIME_JUMP_CONFIRM - 1) as f64 * 0.005;
    est.on_imu(&hover_imu(t)).unwrap();
    assert!(
        !est.is_initialised(),
        "the estimate is not carried across a jump"
    );
    assert_eq!(est.stats().imu_time_jumps, 1);
    feed(&mut est, t + 0.005, 200);
    assert!(
        est.is_initialised(),
        "initialised again on the new time base"
    );
    assert_eq!(est.stats().imu_rejected_order, 0);
}
