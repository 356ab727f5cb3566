//! Closed-loop landings as in the paper and beyond, and estimator consistency over Monte Carlo
//! runs.

mod common;
use common::*;
use deckland_flight::phases::chi2_quantile;
use deckland_world::runner::{Lockstep, Outcome, RunOptions, Summary};
use deckland_world::scenario::Scenario;

/// The paper's 64 stationary-deck approaches, from randomised starts: all safe.
#[test]
fn sixty_four_stationary_deck_landings_are_all_safe() {
    let sc = scenario("paper-stationary");
    let runs = fly_seeds(&sc, 1..=64u64);
    for s in &runs {
        println!("{}", describe(s));
    }
    let unsafe_runs: Vec<_> = runs.iter().filter(|s| !s.safe).map(|s| s.seed).collect();
    assert!(
        unsafe_runs.is_empty(),
        "unsafe stationary landings: seeds {unsafe_runs:?}"
    );
}

/// 32 moving-deck landings: all safe; median position error at touchdown ≤ 2 cm and attitude
/// error ≤ 5°.
#[test]
fn thirty_two_moving_deck_landings_are_safe_and_accurate() {
    let sc = scenario("paper-moving");
    let runs = fly_seeds(&sc, 1..=32u64);
    for s in &runs {
        println!("{}", describe(s));
    }
    let unsafe_runs: Vec<_> = runs.iter().filter(|s| !s.safe).map(|s| s.seed).collect();
    assert!(
        unsafe_runs.is_empty(),
        "unsafe moving-deck landings: seeds {unsafe_runs:?}"
    );
    assert!(runs.iter().all(|s| s.outcome == Outcome::Landed));
    let pos = median(
        runs.iter()
            .map(|s| {
                s.error_at_touchdown
                    .expect("estimate at touchdown")
                    .position
            })
            .collect(),
    );
    let att = median(
        runs.iter()
            .map(|s| {
                s.error_at_touchdown
                    .expect("estimate at touchdown")
                    .attitude
            })
            .collect(),
    );
    println!(
        "median error at touchdown: position {:.2} cm, attitude {:.2} deg",
        pos * 100.0,
        att.to_degrees()
    );
    assert!(pos <= 0.02, "median position error {pos} m");
    assert!(
        att <= 5f64.to_radians(),
        "median attitude error {} deg",
        att.to_degrees()
    );
}

/// The estimate is consistent over 50 runs of a scenario: the time-averaged NEES (12 states),
/// averaged over the runs, lies inside the two-sided 95 % band of the N-run average of a 12-dof
/// chi-square, [χ²(0.025, 12N), χ²(0.975, 12N)]/N; and at least 94 % of the position and of the
/// attitude error components lie inside ±2σ (95.4 % for a consistent Gaussian estimate). The
/// accelerometer's bias, which the filter carries as a state, is on (the IMU's defaults).
fn consistent_over_fifty_runs(name: &str) {
    let sc = scenario(name);
    assert!(
        sc.imu.accel_bias_sigma > 0.0,
        "{name}: the bias is simulated"
    );
    let n = 50u64;
    let runs = fly_seeds(&sc, 1001..1001 + n);
    let nees: Vec<f64> = runs
        .iter()
        .map(|s| s.nees_mean.expect("NEES samples"))
        .collect();
    let mean = nees.iter().sum::<f64>() / n as f64;
    let dof = 12.0 * n as f64;
    let (lo, hi) = (
        chi2_quantile(0.025, dof) / n as f64,
        chi2_quantile(0.975, dof) / n as f64,
    );
    let samples: u64 = runs.iter().map(|s| s.nees_samples).sum();
    let share = |f: fn(&deckland_world::runner::Inside2Sigma) -> f64| {
        runs.iter()
            .map(|s| f(&s.inside_2sigma.expect("samples")) * s.nees_samples as f64)
            .sum::<f64>()
            / samples as f64
    };
    let (pos, att) = (share(|c| c.position), share(|c| c.attitude));
    println!("{name}: NEES per run: {nees:.2?}");
    println!(
        "{name}: mean NEES {mean:.3}, band [{lo:.3}, {hi:.3}]; inside ±2σ: position {:.1} %, \
         attitude {:.1} %",
        100.0 * pos,
        100.0 * att
    );
    assert!(
        mean >= lo && mean <= hi,
        "{name}: mean NEES {mean} outside [{lo}, {hi}]"
    );
    assert!(
        pos >= 0.94,
        "{name}: position inside ±2σ {:.1} %",
        100.0 * pos
    );
    assert!(
        att >= 0.94,
        "{name}: attitude inside ±2σ {:.1} %",
        100.0 * att
    );
}

#[test]
fn estimate_is_consistent_on_the_moving_deck() {
    consistent_over_fifty_runs("paper-moving");
}

#[test]
fn estimate_is_consistent_at_full_scale_in_sea_state_4() {
    consistent_over_fifty_runs("full-scale-ss4");
}

/// Flies `sc` on `seeds` and asserts every landing safe; returns the summaries.
fn all_safe(what: &str, sc: &Scenario, seeds: std::ops::Range<u64>) -> Vec<Summary> {
    let runs = fly_seeds(sc, seeds);
    let unsafe_runs: Vec<String> = runs.iter().filter(|s| !s.safe).map(describe).collect();
    assert!(
        unsafe_runs.is_empty(),
        "{what}: unsafe landings:\n{}",
        unsafe_runs.join("\n")
    );
    runs
}

/// Why: the flight core must not depend on one inner loop. What: paper-moving on each vehicle
/// variant (`common::vehicle_variants`: no rate loop with τ from 0.04 to 0.25 s, a 20 ms command
/// delay, a vibrating gyro of 0.02 rad/s per sample): 16 landings each, all safe, and the IMU gate
/// rejects none of the samples (a body rate that steps with the command, or vibration, is real
/// flight).
#[test]
fn every_vehicle_variant_lands_safely_and_no_imu_sample_is_refused() {
    let variants = vehicle_variants(&scenario("paper-moving"));
    for (what, sc) in &variants {
        let runs = all_safe(what, sc, 2001..2017);
        let refused: u64 = runs.iter().map(|s| s.imu_rejected).sum();
        assert_eq!(refused, 0, "{what}: IMU samples refused");
    }
}

/// Why: drag in wind once left a steady tracking error (one paper-scale landing in six missed
/// the 10 cm criterion at 1.5 m/s). What: paper-moving in a 2 m/s mean wind from a direction
/// drawn per run, with 0.5 m/s gusts: 32 landings, all safe.
#[test]
fn wind_from_any_direction_lands_safely() {
    let mut sc = scenario("paper-moving");
    sc.wind.mean = [2.0, 0.0, 0.0];
    sc.wind.random_direction = true;
    sc.wind.gust_sigma = 0.5;
    sc.wind.gust_tau = 1.0;
    all_safe("2 m/s wind", &sc, 3001..3033);
}

/// Why: the thrust the autopilot gives per newton asked for is rarely known exactly (`deckland
/// fly --hover-thrust`, battery sag, a wrong mass). What: the rotors give 20 % less or 20 % more
/// than commanded (a 20 % error in the hover thrust); the controller learns the scale in flight and every landing is safe, with the
/// scale learnt to within 2 %.
#[test]
fn a_wrong_thrust_scale_is_learnt_and_the_landing_is_safe() {
    for scale in [0.8, 1.2] {
        let mut sc = scenario("paper-moving");
        sc.vehicle.thrust_scale = scale;
        all_safe(&format!("thrust scale {scale}"), &sc, 4001..4017);
        let mut ls = Lockstep::new(
            &sc,
            RunOptions {
                seed: 4001,
                record: false,
                keep_commands: false,
            },
        )
        .unwrap();
        ls.advance(8.0);
        let learnt = ls.core.controller.state().thrust_scale;
        assert!(
            (learnt / scale - 1.0).abs() < 0.02,
            "scale {scale}: learnt {learnt}"
        );
    }
}

/// Why: an abort once flew on the estimate that had just failed, 3.7 m and 86° wrong, into the
/// water. What: IMU spikes mid-approach corrupt the estimate (0.45 m/s² and rad/s on every axis
/// for 0.4 s, random signs: steps of 0.9 inside the spike gates, so nothing refuses them; at 0.5
/// the steps reach the gate and the estimator's disturbance doubt carries it through without
/// an abort); the approach aborts (lost track or implausible), the
/// autopilot holds until a new estimate has proven itself, and then the abort holds above the
/// deck: over every abort the vehicle never comes closer to the deck than where the abort began
/// by more than braking from its descent takes (10 cm, as the sitl tests allow), and each flight
/// ends safe (landed after a retry) or aborted, never crashed.
#[test]
fn an_abort_on_a_failed_estimate_never_descends_toward_the_deck() {
    use deckland_flight::phases::Phase;
    use deckland_world::faults::FaultPlan;
    let sc = scenario("paper-moving");
    let plan: FaultPlan = toml::from_str(
        "[[faults]]\nat = 6.0\ntarget = \"imu\"\nkind = \"imu-spike\"\nduration = 0.4\n\
         magnitude = 0.45\n",
    )
    .unwrap();
    let mut aborts = 0;
    for seed in 5001..5009 {
        let opts = RunOptions {
            seed,
            record: true,
            keep_commands: false,
        };
        let r = Lockstep::with_faults(&sc, opts, &plan).unwrap().run();
        let s = &r.summary;
        println!("{}", describe(s));
        assert!(
            s.safe || s.outcome == Outcome::Aborted,
            "seed {seed}: {}",
            describe(s)
        );
        let mut entry: Option<f64> = None;
        for rec in &r.series {
            let height = rec.deck_position.z - rec.vehicle_position.z;
            match (rec.phase, entry) {
                (Phase::Abort, None) => {
                    entry = Some(height);
                    aborts += 1;
                }
                (Phase::Abort, Some(h0)) => assert!(
                    height >= h0 - 0.10,
                    "seed {seed}, t {:.2}: {height:.3} m above the deck, the abort began at \
                     {h0:.3} m",
                    rec.t
                ),
                _ => entry = None,
            }
        }
    }
    assert!(aborts >= 4, "the spikes made {aborts} aborts");
}

/// Why: in clutter (spurious lights, dropped frames) the estimator can lock onto a wrong
/// association that stays consistent with itself; such a lock once flew the vehicle off the deck
/// (seeds 100037 and 100044 below crashed, 2.2 m and 100°, 0.8 m and 31° wrong). What: a lock
/// whose deck is tilted beyond any deck's is dropped, never flown; 32 flights in clutter (3
/// spurious lights a frame, 10 % of frames dropped), those two among them: none crashes and every
/// landing is on an estimate within 10 cm of the truth.
#[test]
fn a_wrong_lock_in_clutter_is_never_flown() {
    let mut sc = scenario("paper-moving");
    sc.camera.spurious_per_frame = 3.0;
    sc.camera.dropout_prob = 0.1;
    let seeds: Vec<u64> = [100037, 100044].into_iter().chain(6001..6031).collect();
    for s in fly_seeds(&sc, seeds) {
        println!("{}", describe(&s));
        assert!(s.outcome != Outcome::Crashed, "{}", describe(&s));
        if let Some(e) = s.error_at_touchdown {
            assert!(e.position < 0.10, "{}", describe(&s));
        }
    }
}

/// Why: at sea a landing that cannot be made safely must be waved off, never flown: issue 14's
/// claim is 0 unsafe and 0 crashed in every cell of the envelope. What: full scale in sea state 5
/// at its worst in the envelope (the SS4 deck's amplitudes × 2, Hs 3.8 m), 12 seeded runs with the
/// stiff vertical loop, the touchdown at a speed and the contact check: none unsafe or crashed,
/// and at least 9 safe (86 % of 50 in docs/results.md).
#[test]
fn a_high_sea_is_landed_or_waved_off_never_unsafe() {
    let mut sc = scenario("full-scale-ss4");
    sc.deck = sc.deck.scaled(2.0, 1.0);
    let runs = fly_seeds(&sc, 14_001..14_013);
    for s in &runs {
        println!("{}", describe(s));
        assert!(
            s.safe || matches!(s.outcome, Outcome::Aborted | Outcome::Timeout),
            "unsafe or crashed: {}",
            describe(s)
        );
    }
    let safe = runs.iter().filter(|s| s.safe).count();
    assert!(safe >= 9, "{safe} of {} safe", runs.len());
}

/// Why: a deck livelier than the paper's (periods × 0.4, amplitudes × 2: tilted 7–12° at every
/// moment) is only landed by timing the contact into a tilt window. What: the campaign file
/// `docs/campaigns/paper-lively.toml` (the commit decision, the contact check, gains and process
/// noise sized to the deck, vision trusted from fusions of two lights, the tilt tested as roll
/// and pitch together, a go-around after a refused contact), 48 seeded runs: none unsafe, at least
/// 45 landed safely (97.8 % of 1000 in docs/results.md; 92 % before the go-around and the tilt
/// tested together, 71 % with the tilt together at the old 8.5° limit).
#[test]
fn a_lively_paper_deck_is_landed_in_its_windows() {
    let sc = deckland::config::load_scenario(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/campaigns/paper-lively.toml"
    ))
    .expect("docs/campaigns/paper-lively.toml");
    let runs = fly_seeds(&sc, 14_101..14_149);
    for s in &runs {
        println!("{}", describe(s));
        assert!(
            s.safe || s.outcome != Outcome::Landed && s.outcome != Outcome::Crashed,
            "unsafe or crashed: {}",
            describe(s)
        );
    }
    let landed = runs.iter().filter(|s| s.safe).count();
    assert!(landed >= 45, "{landed} of {} landed safely", runs.len());
}

/// Why: a deck at sea shows lights that are not the landing lights, and the landing lights drop
/// out; a wrong association flown is a crash. What: paper-moving with 10 spurious lights a frame
/// (uniform over the image) and a fifth of the lights missed in each frame, 24 seeded runs: none
/// crashed or unsafe, at least 23 landed safely (1000 of 1000 landed, 999 safe in
/// docs/results.md; 8 aborted, 4 timed out and 1 crashed of 100 before the layout checks).
#[test]
fn spurious_lights_and_dropouts_do_not_take_the_lock() {
    let mut sc = scenario("paper-moving");
    sc.camera.spurious_per_frame = 10.0;
    sc.camera.dropout_prob = 0.2;
    let runs = fly_seeds(&sc, 15_001..15_025);
    let safe = none_unsafe(&runs);
    assert!(safe >= 23, "{safe} of {} safe", runs.len());
}

/// Why: a deck light fails, and the landing must not depend on every light (three give a pose).
/// What: paper-moving with each of its four lights failed for the whole flight (an occlusion from
/// 0 s), 6 seeded runs each: every run lands safely (1000 of 1000 in docs/results.md; none
/// initialised before `init_min_markers` went from 4 to 3).
#[test]
fn one_failed_deck_light_is_landed_on_the_other_three() {
    let sc = scenario("paper-moving");
    for light in 0..4 {
        let plan: deckland_world::faults::FaultPlan = toml::from_str(&format!(
            "[[faults]]\nat = 0.0\ntarget = \"camera\"\nkind = \"occlusion\"\nduration = 1.0e6\n\
             markers = [{light}]\n"
        ))
        .unwrap();
        let runs = fly_seeds_with(&sc, 15_101..15_107u64, &plan);
        for s in &runs {
            assert!(s.safe, "light {light} failed: {}", describe(s));
        }
    }
}

/// Why: at sea the landing lights are seen beside their reflections in the water and the ship's
/// own lights, which move with the deck and persist from frame to frame (the tracker gives them
/// rates). What: `docs/campaigns/paper-sea-clutter.toml` (reflections, three ship lights, flicker,
/// glints, spurious lights), 16 runs with the geometric camera and 4 with rendered frames through
/// the OpenCV pipeline: every run lands safely (200 of 200 geometric, 199 of 200 rendered in
/// docs/results.md).
#[test]
fn reflections_and_ship_lights_do_not_take_the_lock() {
    let mut sc = deckland::config::load_scenario(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/campaigns/paper-sea-clutter.toml"
    ))
    .expect("docs/campaigns/paper-sea-clutter.toml");
    for s in fly_seeds(&sc, 15_201..15_217) {
        assert!(s.safe, "geometric: {}", describe(&s));
    }
    sc.sim.camera = deckland_world::scenario::CameraModel::Rendered;
    let runs = fly_seeds_with(&sc, 15_301..15_305u64, &Default::default());
    for s in &runs {
        assert!(s.safe, "rendered: {}", describe(s));
    }
}
