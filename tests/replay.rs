//! Replay: the flight components re-run on a flight's traced inputs give its ticks (estimate,
//! σ, phase and command) bit for bit, from the lockstep loop and from the actors, with and
//! without supervised restarts.

mod common;
use common::*;
use deckland::simulated::{ActorRunOptions, run_actors};
use deckland_flight::trace::{GuidanceEvent, Replay, ReplayError, compare};
use deckland_onboard::app::supervision::SupervisionConfig;
use deckland_world::faults::FaultPlan;
use deckland_world::runner::{RunOptions, RunResult, run};
use deckland_world::scenario::Scenario;

fn record(seed: u64) -> RunOptions {
    RunOptions {
        seed,
        record: true,
        keep_commands: true,
    }
}

/// Replays `r`'s trace; `lost`: ticks may be lost between guidance and the log.
fn replays_exactly(sc: &Scenario, r: &RunResult, what: &str, lost: bool) {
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
    let replay =
        Replay::new(&sc.flight_config())
            .unwrap()
            .run(&tr.estimator, &tr.guidance, &tr.ticks);
    assert!(replay.error.is_none(), "{what}: {:?}", replay.error);
    let a = compare(&tr.ticks, &replay.ticks).unwrap_or_else(|e| panic!("{what}: {e}"));
    assert_eq!(a.equal, tr.ticks.len());
    if lost {
        assert!(a.not_logged > 0, "{what}: ticks lost on the way to the log");
    } else {
        assert_eq!(
            a.not_logged, 0,
            "{what}: no tick lost on the way to the log"
        );
    }
    println!(
        "{what}: {} estimator inputs, {} guidance inputs, {} logged ticks replayed bit for bit, \
         {} not logged ({})",
        tr.estimator.len(),
        tr.guidance.len(),
        a.equal,
        a.not_logged,
        describe(&r.summary)
    );
}

#[test]
fn a_lockstep_flight_replays_bit_for_bit() {
    for (name, seed) in [("paper-moving", 3), ("paper-stationary", 4)] {
        let sc = scenario(name);
        let r = run(&sc, record(seed)).unwrap();
        replays_exactly(&sc, &r, name, false);
    }
    // Non-finite IMU samples (rejected by the estimator) are inputs like any other.
    let sc = scenario("paper-moving");
    let faults: FaultPlan = toml::from_str(
        "[[faults]]\nat = 6.0\ntarget = \"imu\"\nkind = \"imu-nan\"\nduration = 0.3\n",
    )
    .unwrap();
    let r = deckland::simulated::lockstep(&sc, record(6), &faults)
        .unwrap()
        .run();
    assert!(r.summary.imu_rejected > 0);
    replays_exactly(&sc, &r, "NaN IMU samples", false);
}

#[test]
fn an_actor_flight_replays_bit_for_bit_through_restarts() {
    let sc = scenario("paper-moving");
    for (what, plan, lost) in [
        ("no faults", String::new(), false),
        (
            "estimator and guidance panics",
            "[[faults]]\nat = 6.0\ntarget = \"estimator\"\nkind = \"panic\"\n\
             [[faults]]\nat = 8.0\ntarget = \"guidance\"\nkind = \"panic\"\n"
                .to_string(),
            false,
        ),
        (
            "control dropping a fifth of its messages for 0.5 s",
            "[[faults]]\nat = 7.0\ntarget = \"control\"\nkind = \"drop\"\nduration = 0.5\n\
             probability = 0.2\n"
                .to_string(),
            true,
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
        if plan.contains("panic") {
            assert!(r.restarts >= 2, "{what}: restarts {}", r.restarts);
        }
        replays_exactly(&sc, &r.result, what, lost);
    }
}

#[test]
fn an_estimate_the_estimator_never_made_stops_the_replay() {
    let sc = scenario("paper-moving");
    let r = Replay::new(&sc.flight_config()).unwrap().run(
        &[],
        &[GuidanceEvent::Estimate { t: 1.0, imu: 0 }],
        &[],
    );
    assert!(r.ticks.is_empty());
    assert_eq!(
        r.error,
        Some(ReplayError::NoEstimate {
            index: 0,
            imu: 0,
            t: 1.0
        })
    );
}

/// Why: a flight log is evidence kept after the code moves on; a refactor that changes what the
/// flight stack computes, or how a log is read, must show up as a log that no longer replays.
/// What: `tests/corpus/mcap/short-flight.mcap`, written by an earlier build (paper-stationary,
/// seed 1, 120 ticks), replays on its logged configuration with every tick equal bit for bit,
/// and a comparison against the same ticks with one thrust changed by 1e-9 N fails.
#[test]
fn a_log_written_by_an_earlier_build_still_replays_bit_for_bit() {
    let log = std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/corpus/mcap/short-flight.mcap"
    ));
    deckland::replay::run(log, None, None).expect("the earlier log replays bit for bit");
    let read = deckland_onboard::flightlog::read(log).unwrap();
    assert_eq!(read.trace.ticks.len(), 120);
    let mut ticks = read.trace.ticks.clone();
    ticks[60].command.thrust += 1e-9;
    assert!(
        compare(&ticks, &read.trace.ticks).is_err(),
        "a changed tick is caught"
    );
}
