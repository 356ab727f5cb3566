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

/// Over 50 moving-deck runs the time-averaged NEES, averaged over the runs, lies inside the
/// two-sided 95 % band of the N-run average of a 12-dof chi-square: [χ²(0.025, 12N), χ²(0.975, 12N)]/N.
#[test]
fn nees_over_fifty_moving_deck_runs_is_inside_its_95_percent_band() {
    let sc = scenario("paper-moving");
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
    println!("NEES per run: {nees:.2?}");
    println!("mean NEES {mean:.3}, band [{lo:.3}, {hi:.3}]");
    assert!(
        mean >= lo && mean <= hi,
        "mean NEES {mean} outside [{lo}, {hi}]"
    );
}
