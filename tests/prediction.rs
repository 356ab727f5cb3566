//! Why: the commit decision is only as good as the deck-motion forecast it tests; a forecast that
//! is wrong, or surer than it is right, commits into a heaving deck. The forecast is formed from
//! what the flight side has (the estimate and the IMU, no ship sensors), so it must be checked
//! against the simulated truth, not against itself.
//!
//! What: the vehicle hovers (autonomy off) over a full-scale deck in sea state 4 while the flight
//! core's predictor runs; every half second, the touchdown spot's heave 2 s ahead (its motion from
//! the newest sample on) against the truth. Claim: RMS error ≤ 30 % of the heave's own RMS, well
//! below the error of assuming no motion, with the forecast's σ covering its errors.

mod common;
use common::*;
use deckland_models::flight::deck_prediction::{HEAVE, PITCH, PredictionConfig, ROLL};
use deckland_models::flight::phases::CommitConfig;
use deckland_models::world::runner::{Lockstep, RunOptions};
use nalgebra::Vector3;
use rayon::prelude::*;

fn commit_config() -> CommitConfig {
    CommitConfig {
        height: 4.0,
        descent_s: 6.0,
        contact_s: Some(6.0),
        window_s: 2.0,
        max_heave_rate: 0.7,
        max_tilt_deg: 8.0,
        confidence: 0.99,
        max_wait_s: 40.0,
        prediction: PredictionConfig {
            sample_hz: 1.0,
            window_s: 180.0,
            min_history_s: 96.0,
            order: 24,
            observation_noise: [0.0; 3],
        },
    }
}

struct Scores {
    err2: f64,
    still2: f64,
    /// The channel's own variance (heave, or the tilt for a tilt channel).
    heave2: f64,
    z2: f64,
    n: usize,
}

fn forecast_errors(seed: u64, horizon: f64, channel: usize) -> Scores {
    let mut sc = scenario("full-scale-ss4");
    // The predictor of the commit decision (the scenario does not commit yet: issue 14).
    sc.phases.commit = Some(commit_config());
    sc.sim.autonomy_at = 1.0e9;
    sc.sim.duration = 300.0;
    let spot = Vector3::from(sc.guidance.touchdown_point);
    let mut ls = Lockstep::new(
        &sc,
        RunOptions {
            seed,
            record: false,
            keep_commands: false,
        },
    )
    .unwrap();
    let mut pending: Vec<(f64, f64, f64, f64)> = Vec::new();
    let mut s = Scores {
        err2: 0.0,
        still2: 0.0,
        heave2: 0.0,
        z2: 0.0,
        n: 0,
    };
    let mut next = 100.0;
    let truth = |ls: &Lockstep, t: f64| match channel {
        HEAVE => ls.world().deck_state(t).point_position(&spot).z,
        c => ls.world().deck_state(t).euler()[c - 1],
    };
    let mut history: Vec<(f64, f64)> = Vec::new();
    while ls.step() {
        let t = ls.time();
        history.push((t, truth(&ls, t)));
        if t >= next {
            next += 0.5;
            let p = ls.core.guidance.predictor.as_ref().expect("a predictor");
            if let (Some(f), Some((z0, age))) =
                (p.forecast(channel, t, horizon), p.newest(channel, t))
            {
                // Truth at the newest sample's centre, from the recorded history.
                let tc = t + age;
                let z_then = history
                    .iter()
                    .rev()
                    .find(|(tt, _)| *tt <= tc)
                    .map(|h| h.1)
                    .unwrap();
                pending.push((t + horizon, f.value - z0, f.sigma, z_then));
            }
        }
        while let Some(&(tt, dz, sigma, z_then)) = pending.first() {
            if tt > t {
                break;
            }
            let actual = truth(&ls, t) - z_then;
            s.err2 += (dz - actual).powi(2);
            s.still2 += actual.powi(2);
            s.z2 += ((dz - actual) / sigma).powi(2);
            s.n += 1;
            pending.remove(0);
        }
    }
    let mean = history.iter().map(|h| h.1).sum::<f64>() / history.len() as f64;
    s.heave2 = history.iter().map(|h| (h.1 - mean).powi(2)).sum::<f64>() / history.len() as f64;
    s
}

/// Over 4 seeds, channel `c` 2 s ahead: forecasts, RMS error, RMS of "no motion", the channel's
/// own RMS, and the errors' RMS in σ.
struct Summary {
    n: usize,
    rms_err: f64,
    rms_still: f64,
    rms: f64,
    z: f64,
}

fn two_seconds_ahead(c: usize) -> Summary {
    let runs: Vec<Scores> = (0..4u64)
        .into_par_iter()
        .map(|k| forecast_errors(100 + k, 2.0, c))
        .collect();
    let n: usize = runs.iter().map(|s| s.n).sum();
    let over_n = |f: fn(&Scores) -> f64| (runs.iter().map(f).sum::<f64>() / n as f64).sqrt();
    Summary {
        n,
        rms_err: over_n(|s| s.err2),
        rms_still: over_n(|s| s.still2),
        rms: (runs.iter().map(|s| s.heave2).sum::<f64>() / runs.len() as f64).sqrt(),
        z: over_n(|s| s.z2),
    }
}

#[test]
#[ignore = "issue 14: the forecast misses its target (2 s ahead in SS4: 58 % of the heave's RMS, \
            target 30 %); run with --ignored"]
fn the_heave_two_seconds_ahead_in_sea_state_4() {
    let Summary {
        n,
        rms_err,
        rms_still,
        rms: rms_heave,
        z,
    } = two_seconds_ahead(HEAVE);
    println!(
        "SS4, 2 s ahead, {n} forecasts: RMS error {rms_err:.3} m, no-motion {rms_still:.3} m, \
         heave RMS {rms_heave:.3} m ({:.0} %), errors {z:.2} σ",
        100.0 * rms_err / rms_heave
    );
    assert!(n > 300, "{n} forecasts");
    assert!(
        rms_err <= 0.3 * rms_heave,
        "RMS error {rms_err:.3} m of {rms_heave:.3} m"
    );
    assert!(rms_err < 0.5 * rms_still);
    assert!((0.5..=2.0).contains(&z), "errors {z:.2} σ on average");
}

/// Why and what as above, for the deck's roll and pitch (absolute: through the autopilot's
/// attitude, no integration), 2 s ahead. Claim: RMS error ≤ 30 % of each one's own RMS.
#[test]
#[ignore = "issue 14: the forecast misses its target (2 s ahead in SS4: roll 51 % of its RMS, \
            target 30 %); run with --ignored"]
fn the_deck_tilt_two_seconds_ahead_in_sea_state_4() {
    for (name, c) in [("roll", ROLL), ("pitch", PITCH)] {
        let Summary {
            n, rms_err, rms, z, ..
        } = two_seconds_ahead(c);
        println!(
            "SS4 {name}, 2 s ahead, {n} forecasts: RMS error {:.3}°, RMS {:.3}° ({:.0} %), \
             errors {z:.2} σ",
            rms_err.to_degrees(),
            rms.to_degrees(),
            100.0 * rms_err / rms
        );
        assert!(n > 300);
        assert!(rms_err <= 0.3 * rms, "{name}: {rms_err} of {rms}");
        assert!(
            (0.5..=2.0).contains(&z),
            "{name}: errors {z:.2} σ on average"
        );
    }
}
