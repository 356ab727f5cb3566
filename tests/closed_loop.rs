//! Closed-loop landings as in the paper and beyond, and estimator consistency over Monte Carlo
//! runs.

mod common;
use common::*;
use deckland_models::flight::phases::chi2_quantile;
use deckland_models::world::runner::Outcome;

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
    let share = |f: fn(&deckland_models::world::runner::Inside2Sigma) -> f64| {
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
