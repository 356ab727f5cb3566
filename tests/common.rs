//! Shared helpers of the integration tests.
#![allow(dead_code)]

use deckland::config::load_scenario;
use deckland_world::runner::{Outcome, RunOptions, Summary, run};
use deckland_world::scenario::Scenario;
use rayon::prelude::*;

/// The vehicle variants the flight core must hold on, each over `base`: its own inner loop, a
/// first-order attitude lag with no rate loop of 0.04, 0.08 and 0.25 s, a 20 ms command delay on
/// the rate loop and on the slowest lag, and a vibrating gyro (0.02 rad/s a sample) on the fastest.
pub fn vehicle_variants(base: &Scenario) -> Vec<(String, Scenario)> {
    use deckland_world::vehicle::InnerLoop;
    let with = |inner_loop: Option<f64>, delay: f64, vibration: f64| {
        let mut sc = base.clone();
        if let Some(tau) = inner_loop {
            sc.vehicle.inner_loop = InnerLoop::AttitudeLag;
            sc.vehicle.tau_attitude = tau;
        }
        sc.vehicle.command_delay_s = delay;
        sc.vehicle.gyro_vibration = vibration;
        sc
    };
    vec![
        ("rate loop".into(), with(None, 0.0, 0.0)),
        ("attitude lag 0.04 s".into(), with(Some(0.04), 0.0, 0.0)),
        ("attitude lag 0.08 s".into(), with(Some(0.08), 0.0, 0.0)),
        ("attitude lag 0.25 s".into(), with(Some(0.25), 0.0, 0.0)),
        ("rate loop, 20 ms delay".into(), with(None, 0.02, 0.0)),
        (
            "attitude lag 0.25 s, 20 ms delay".into(),
            with(Some(0.25), 0.02, 0.0),
        ),
        (
            "attitude lag 0.04 s, vibrating gyro".into(),
            with(Some(0.04), 0.0, 0.02),
        ),
    ]
}

pub fn scenario(name: &str) -> Scenario {
    load_scenario(name).unwrap_or_else(|e| panic!("built-in scenario {name}: {e:#}"))
}

/// Flies `sc` once per seed, in parallel, summaries in seed order.
pub fn fly_seeds(sc: &Scenario, seeds: impl IntoParallelIterator<Item = u64>) -> Vec<Summary> {
    let mut out: Vec<Summary> = seeds
        .into_par_iter()
        .map(|seed| {
            run(
                sc,
                RunOptions {
                    seed,
                    record: false,
                    keep_commands: false,
                },
            )
            .expect("runs")
            .summary
        })
        .collect();
    out.sort_by_key(|s| s.seed);
    out
}

/// Flies `sc` once per seed through the vision pipeline of its camera model (rendered frames
/// through the detector) with the sensor faults of `plan`, in parallel, summaries in seed order.
#[allow(dead_code)]
pub fn fly_seeds_with(
    sc: &Scenario,
    seeds: impl IntoParallelIterator<Item = u64>,
    plan: &deckland_world::faults::FaultPlan,
) -> Vec<Summary> {
    let mut out: Vec<Summary> = seeds
        .into_par_iter()
        .map(|seed| {
            let o = RunOptions {
                seed,
                record: false,
                keep_commands: false,
            };
            deckland::simulated::lockstep(sc, o, plan)
                .expect("runs")
                .run()
                .summary
        })
        .collect();
    out.sort_by_key(|s| s.seed);
    out
}

/// Asserts that no run touched down unsafely or crashed (a wave-off or a timeout may be), and
/// returns how many were safe.
#[allow(dead_code)]
pub fn none_unsafe(runs: &[Summary]) -> usize {
    for s in runs {
        assert!(
            s.safe || matches!(s.outcome, Outcome::Aborted | Outcome::Timeout),
            "unsafe or crashed: {}",
            describe(s)
        );
    }
    runs.iter().filter(|s| s.safe).count()
}

pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// One line per run for the test log.
pub fn describe(s: &Summary) -> String {
    let td = s.touchdown.map(|t| {
        format!(
            "v=[{:+.3},{:+.3},{:+.3}] miss={:.3} tilt={:.1}deg",
            t.rel_velocity[0],
            t.rel_velocity[1],
            t.rel_velocity[2],
            t.miss,
            t.tilt.to_degrees()
        )
    });
    let err = s.error_at_touchdown.map(|e| {
        format!(
            "err pos={:.2}cm att={:.2}deg",
            e.position * 100.0,
            e.attitude.to_degrees()
        )
    });
    format!(
        "seed {:3}: {:?} safe={} {} {} nees={:.2} retries={}",
        s.seed,
        s.outcome,
        s.safe,
        td.unwrap_or_default(),
        err.unwrap_or_default(),
        s.nees_mean.unwrap_or(f64::NAN),
        s.retries
    )
}
