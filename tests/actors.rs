//! The actor application: equal to the lockstep runner without faults, and surviving the failure
//! of any of its parts.

mod common;
use common::*;
use deckland::app::supervision::SupervisionConfig;
use deckland::app::{ActorRunOptions, run_actors};
use deckland_models::world::faults::FaultPlan;
use deckland_models::world::runner::{RunOptions, run};

fn actor_opts(seed: u64, faults: FaultPlan) -> ActorRunOptions {
    ActorRunOptions {
        run: RunOptions {
            seed,
            record: false,
            keep_commands: true,
        },
        faults,
        supervision: SupervisionConfig::default(),
    }
}

/// Three runners, one core: the same scenario and seed through the actors and through the
/// lockstep loop give the same command sequence, float for float.
#[test]
fn actors_and_lockstep_agree_float_for_float() {
    for (name, seed) in [("paper-moving", 3), ("paper-stationary", 4)] {
        let sc = scenario(name);
        let lock = run(
            &sc,
            RunOptions {
                seed,
                record: false,
                keep_commands: true,
            },
        )
        .unwrap();
        let act = run_actors(&sc, &actor_opts(seed, FaultPlan::default())).unwrap();
        println!("{name}: lockstep {}", describe(&lock.summary));
        println!("{name}: actors   {}", describe(&act.result.summary));
        assert_eq!(
            act.result.commands.len(),
            lock.commands.len(),
            "{name}: number of commands"
        );
        for (i, (a, b)) in act.result.commands.iter().zip(&lock.commands).enumerate() {
            assert_eq!(a, b, "{name}: command {i} differs");
        }
        assert_eq!(
            act.result.summary.touchdown.map(|t| t.rel_velocity),
            lock.summary.touchdown.map(|t| t.rel_velocity)
        );
        assert_eq!(act.lost_messages, 0);
        assert_eq!(act.restarts, 0);
    }
}
