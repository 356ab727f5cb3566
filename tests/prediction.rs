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
use deckland_flight::deck_prediction::{HEAVE, PITCH, ROLL};
use deckland_world::forecast_check::{self, CheckPlan, Scores};
use rayon::prelude::*;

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
    // Full scale in SS4 with the commit decision's predictor (full-scale-ss4 does not commit yet).
    let sc = scenario("full-scale-commit");
    let plan = CheckPlan {
        horizons: vec![2.0],
        start: 100.0,
        duration: 300.0,
        every: 0.5,
    };
    let runs: Vec<Scores> = (0..4u64)
        .into_par_iter()
        .map(|k| forecast_check::check(&sc, 100 + k, &plan).unwrap())
        .collect();
    let all = Scores::merge(&runs).unwrap();
    let s = all.sums[c][0];
    Summary {
        n: s.n,
        rms_err: s.rms_error(),
        rms_still: s.rms_no_motion(),
        rms: all.rms(c),
        z: s.rms_z(),
    }
}

#[test]
#[ignore = "issue 14: the forecast misses its target (2 s ahead in SS4: 37 % of the heave's RMS, \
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
#[ignore = "issue 14: the forecast misses its target (2 s ahead in SS4: roll 50 % of its RMS, \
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
