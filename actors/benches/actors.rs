//! Actor-application figures (plain harness, one run each):
//! - virtual-time speed of the actor runner against the lockstep runner on paper-moving;
//! - in real time: actor-pipeline latency from a camera frame's arrival to the first command
//!   that uses it leaving, and restart latency (panic to the next message handled), p50/p99.

use std::time::Instant;

use deckland::config::load_scenario;
use deckland::simulated::{ActorRunOptions, run_actors};
use deckland_onboard::app::supervision::SupervisionConfig;
use deckland_world::faults::{Fault, FaultKind, FaultPlan, Target};
use deckland_world::runner::{RunOptions, run};

fn pct(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)]
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` would too: run once either way.
    let sc = load_scenario("paper-moving").expect("built-in scenario");
    let opts = RunOptions {
        seed: 1,
        record: false,
        keep_commands: false,
    };
    let n = 10;
    let t0 = Instant::now();
    let mut sim_s = 0.0;
    for _ in 0..n {
        sim_s = run(&sc, opts).unwrap().summary.sim_time;
    }
    let lock = t0.elapsed().as_secs_f64() / n as f64;
    let ao = |faults: FaultPlan, realtime: bool| ActorRunOptions {
        run: opts,
        faults,
        supervision: SupervisionConfig::default(),
        realtime,
    };
    let t0 = Instant::now();
    for _ in 0..n {
        run_actors(&sc, &ao(FaultPlan::default(), false)).unwrap();
    }
    let act = t0.elapsed().as_secs_f64() / n as f64;
    println!("virtual time, paper-moving seed 1 ({sim_s:.2} s simulated, mean of {n} runs):");
    println!(
        "  lockstep runner  {:8.1} ms per flight  ({:6.0}x real time)",
        lock * 1e3,
        sim_s / lock
    );
    println!(
        "  actor runner     {:8.1} ms per flight  ({:6.0}x real time)",
        act * 1e3,
        sim_s / act
    );
    println!("  actors / lockstep wall-time ratio: {:.2}", act / lock);

    // Real time, with one panic in each flight actor on the sensor-to-command path (not the
    // ground-station link, which sees no traffic mid-approach) spread over the approach.
    let targets: Vec<Target> = Target::ALL_ACTORS
        .into_iter()
        .filter(|t| !matches!(t, Target::World | Target::GroundStationLink))
        .collect();
    let faults = FaultPlan {
        faults: targets
            .iter()
            .enumerate()
            .map(|(i, t)| Fault {
                at: 5.0 + 0.5 * i as f64,
                target: *t,
                kind: FaultKind::Panic {},
            })
            .collect(),
    };
    let r = run_actors(&sc, &ao(faults, true)).unwrap();
    let mut pipe = r.pipeline_latencies.clone();
    let mut rest = r.restart_latencies.clone();
    println!(
        "real time, paper-moving seed 1, {} panics injected ({:?}, safe = {}):",
        rest.len(),
        r.result.summary.outcome,
        r.result.summary.safe
    );
    println!(
        "  frame arrival -> command leaving: p50 {:.1} us, p99 {:.1} us over {} frames",
        pct(&mut pipe, 0.5) * 1e6,
        pct(&mut pipe, 0.99) * 1e6,
        pipe.len()
    );
    println!(
        "  restart (panic -> next message handled): p50 {:.1} us, p99 {:.1} us over {} restarts",
        pct(&mut rest, 0.5) * 1e6,
        pct(&mut rest, 0.99) * 1e6,
        rest.len()
    );
}
