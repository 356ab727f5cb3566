//! Replay: the flight components re-run on a flight's traced inputs give its ticks (estimate,
//! σ, phase and command) bit for bit, from the lockstep loop and from the actors, with and
//! without supervised restarts.

mod common;
use common::*;
use deckland::app::supervision::SupervisionConfig;
use deckland::app::{ActorRunOptions, run_actors};
use deckland_models::flight::trace::{GuidanceEvent, Replay, ReplayError, compare};
use deckland_models::world::faults::FaultPlan;
use deckland_models::world::runner::{RunOptions, RunResult, run};
use deckland_models::world::scenario::Scenario;

fn record(seed: u64) -> RunOptions {
    RunOptions {
        seed,
        record: true,
        keep_commands: true,
    }
}

fn replays_exactly(sc: &Scenario, r: &RunResult, what: &str) {
    let tr = &r.trace;
    assert!(!tr.ticks.is_empty(), "{what}: ticks traced");
    assert_eq!(
        tr.ticks.len(),
        r.commands.len(),
        "{what}: a tick per command"
    );
    for (t, c) in tr.ticks.iter().zip(&r.commands) {
        assert_eq!(&t.command, c, "{what}: the traced command is the flown one");
    }
    let replay = Replay::new(&sc.flight_config())
        .unwrap()
        .run(&tr.estimator, &tr.guidance);
    assert!(replay.error.is_none(), "{what}: {:?}", replay.error);
    compare(&tr.ticks, &replay.ticks).unwrap_or_else(|e| panic!("{what}: {e}"));
    println!(
        "{what}: {} estimator inputs, {} guidance inputs, {} ticks replayed bit for bit ({})",
        tr.estimator.len(),
        tr.guidance.len(),
        replay.ticks.len(),
        describe(&r.summary)
    );
}

#[test]
fn a_lockstep_flight_replays_bit_for_bit() {
    for (name, seed) in [("paper-moving", 3), ("paper-stationary", 4)] {
        let sc = scenario(name);
        let r = run(&sc, record(seed)).unwrap();
        replays_exactly(&sc, &r, name);
    }
}

#[test]
fn an_actor_flight_replays_bit_for_bit_through_restarts() {
    let sc = scenario("paper-moving");
    for (what, plan) in [
        ("no faults", String::new()),
        (
            "estimator and guidance panics",
            "[[faults]]\nat = 6.0\ntarget = \"estimator\"\nkind = \"panic\"\n\
             [[faults]]\nat = 8.0\ntarget = \"guidance\"\nkind = \"panic\"\n"
                .to_string(),
        ),
    ] {
        let faults: FaultPlan = toml::from_str(&plan).unwrap();
        let o = ActorRunOptions {
            run: record(5),
            faults,
            supervision: SupervisionConfig::default(),
            realtime: false,
        };
        let r = run_actors(&sc, &o).unwrap();
        if !plan.is_empty() {
            assert!(r.restarts >= 2, "{what}: restarts {}", r.restarts);
        }
        replays_exactly(&sc, &r.result, what);
    }
}

#[test]
fn an_estimate_the_estimator_never_made_stops_the_replay() {
    let sc = scenario("paper-moving");
    let r = Replay::new(&sc.flight_config())
        .unwrap()
        .run(&[], &[GuidanceEvent::Estimate { t: 1.0 }]);
    assert!(r.ticks.is_empty());
    assert_eq!(r.error, Some(ReplayError::NoEstimate { index: 0, t: 1.0 }));
}
