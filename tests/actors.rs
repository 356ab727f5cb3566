//! The actor application: equal to the lockstep runner without faults, and surviving the failure
//! of any of its parts.

mod common;
use common::*;
use deckland::simulated::{ActorRunOptions, run_actors};
use deckland_onboard::actor::ActorId;
use deckland_onboard::app::supervision::SupervisionConfig;
use deckland_world::faults::FaultPlan;
use deckland_world::runner::{RunOptions, run};

fn actor_opts(seed: u64, faults: FaultPlan) -> ActorRunOptions {
    ActorRunOptions {
        run: RunOptions {
            seed,
            record: false,
            keep_commands: true,
        },
        faults,
        supervision: SupervisionConfig::default(),
        realtime: false,
    }
}

/// Flies `sc` with `seed` through the lockstep loop and through the actors and asserts the two
/// command sequences equal float for float, with the same touchdown and nothing lost or
/// restarted; returns the lockstep run's summary.
fn assert_actors_equal_lockstep(
    name: &str,
    sc: &deckland_world::scenario::Scenario,
    seed: u64,
) -> deckland_world::runner::Summary {
    let lock = run(
        sc,
        RunOptions {
            seed,
            record: false,
            keep_commands: true,
        },
    )
    .unwrap();
    let act = run_actors(sc, &actor_opts(seed, FaultPlan::default())).unwrap();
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
    lock.summary
}

/// Three runners, one core: the same scenario and seed through the actors and through the
/// lockstep loop give the same command sequence, float for float.
#[test]
fn actors_and_lockstep_agree_float_for_float() {
    for (name, seed) in [("paper-moving", 3), ("paper-stationary", 4)] {
        assert_actors_equal_lockstep(name, &scenario(name), seed);
    }
}

/// Why: the deck-motion forecast's heave runs on the autopilot's barometer, which the lockstep
/// runner hands the flight core before each tick; the actors must hand it to guidance the same
/// way, or their forecast (and so their commit decisions) differ. What: full scale with the
/// commit decision on a forecast that is ready within the flight (24 s of history, AR(8) at
/// 2 Hz on a 25 Hz barometer, windows up to 1 m/s of heave rate): the two command sequences are
/// equal float for float, and the forecast decided (a window opened and the descent committed).
#[test]
fn actors_and_lockstep_agree_with_a_barometer_and_a_forecast() {
    use deckland_flight::phases::Reason;
    let mut sc = scenario("full-scale-commit");
    assert!(sc.baro.rate_hz > 0.0, "the scenario has a barometer");
    let c = sc.phases.commit.as_mut().expect("a commit decision");
    c.max_heave_rate = 1.0;
    c.height = 2.5;
    c.descent_s = 3.0;
    c.contact_s = Some(3.0);
    c.window_s = 1.0;
    c.prediction.min_history_s = 24.0;
    c.prediction.window_s = 60.0;
    c.prediction.order = 8;
    let lock = assert_actors_equal_lockstep("full-scale-commit", &sc, 5);
    assert!(
        lock.phase_events
            .iter()
            .any(|e| e.reason == Reason::Committed),
        "the forecast opened a window: {:?}",
        lock.phase_events
    );
}

/// With rendered frames through the OpenCV pipeline too: the actors and the lockstep loop fly
/// the same commands, and their vision counters agree.
#[test]
fn actors_and_lockstep_agree_on_rendered_frames() {
    let mut sc = scenario("paper-moving");
    sc.sim.camera = deckland_world::scenario::CameraModel::Rendered;
    let o = RunOptions {
        seed: 2,
        record: false,
        keep_commands: true,
    };
    let lock = deckland::simulated::lockstep(&sc, o, &FaultPlan::default())
        .unwrap()
        .run();
    let act = run_actors(&sc, &actor_opts(2, FaultPlan::default())).unwrap();
    assert!(lock.summary.vision.image_frames > 0);
    assert_eq!(act.result.summary.vision, lock.summary.vision);
    assert_eq!(act.result.commands, lock.commands);
    assert!(lock.summary.safe, "{}", describe(&lock.summary));
}

fn plan(toml_text: &str) -> FaultPlan {
    let p: FaultPlan = toml::from_str(toml_text).expect("fault plan");
    p.validate().expect("valid plan");
    p
}

/// For each actor, a panic injected mid-approach: it restarts, the landing completes safely, no
/// message is lost and the estimator does not re-initialise.
#[test]
fn a_panic_in_any_actor_mid_approach_is_survived() {
    let sc = scenario("paper-moving");
    for target in [
        "camera-source",
        "vision",
        "imu-source",
        "estimator",
        "guidance",
        "control",
        "autopilot-link",
        "ground-station-link",
        "flight-log",
    ] {
        let p = plan(&format!(
            "[[faults]]\nat = 6.0\ntarget = \"{target}\"\nkind = \"panic\"\n"
        ));
        let r = run_actors(&sc, &actor_opts(21, p)).unwrap();
        let s = &r.result.summary;
        println!(
            "{target:>20}: {} restarts={} lost={} latency={:?}",
            describe(s),
            r.restarts,
            r.lost_messages,
            r.restart_latencies
        );
        // The ground-station link only carries the operator's one command, before 6 s.
        if target != "ground-station-link" {
            assert_eq!(r.restarts, 1, "{target}: one supervised restart");
        }
        assert!(s.safe, "{target}: landing safe");
        assert_eq!(r.lost_messages, 0, "{target}: no message lost");
        assert_eq!(
            s.estimator.initialisations, 1,
            "{target}: the estimator did not re-initialise"
        );
    }
}

/// Panics beyond the restart intensity: the failure escalates, a hold is commanded within 50 ms
/// of simulated time, and the vehicle ends clear of the deck.
#[test]
fn panics_beyond_the_intensity_escalate_to_a_hold() {
    let sc = scenario("paper-moving");
    let mut text = String::new();
    for i in 0..5 {
        text += &format!(
            "[[faults]]\nat = {}\ntarget = \"control\"\nkind = \"panic\"\n",
            6.0 + 0.1 * i as f64
        );
    }
    let r = run_actors(&sc, &actor_opts(22, plan(&text))).unwrap();
    let s = &r.result.summary;
    println!(
        "{} escalations={} hold after {:?} s",
        describe(s),
        r.escalations,
        r.hold_after_escalation
    );
    assert!(r.escalations >= 1);
    let hold = r.hold_after_escalation.expect("a hold was commanded");
    assert!(hold <= 0.05, "hold {hold} s after the escalation");
    assert!(s.touchdown.is_none(), "no touchdown after the escalation");
    assert_eq!(s.outcome, deckland_world::runner::Outcome::Aborted);
    let last = s.phase_events.last().expect("phase events");
    assert_eq!(last.to, deckland_flight::phases::Phase::Abort);
}

/// A hung control actor: the watchdog holds, the approach is aborted and retried, and the
/// vehicle never touches down unsafely.
#[test]
fn a_hung_control_actor_is_held_by_the_watchdog() {
    let sc = scenario("paper-moving");
    let p = plan("[[faults]]\nat = 6.0\ntarget = \"control\"\nkind = \"hang\"\nduration = 0.3\n");
    let r = run_actors(&sc, &actor_opts(23, p)).unwrap();
    let s = &r.result.summary;
    println!(
        "{} watchdog holds={} retries={}",
        describe(s),
        r.watchdog_holds,
        s.retries
    );
    assert!(r.watchdog_holds > 0, "the watchdog held");
    assert!(
        r.autopilot_commands.iter().any(|c| c.1),
        "failsafe commands reached the autopilot"
    );
    assert!(
        s.touchdown.is_none() || s.safe,
        "never an unsafe touchdown: {:?}",
        s.outcome
    );
}

/// A random fault campaign of 240 runs: no unsafe outcome, every run ends landed or safely
/// aborted, no message lost.
#[test]
fn random_fault_campaign_has_no_unsafe_outcome() {
    use deckland::campaign::{self, FaultChoice};
    use deckland_world::runner::Outcome;
    let sc = scenario("paper-moving");
    let faults = FaultChoice::parse("random").unwrap();
    let c = campaign::run(&campaign::CampaignSpec {
        scenario: &sc,
        supervision: &SupervisionConfig::default(),
        faults: &faults,
        seed: 7,
        first: 0,
        runs: 240,
        shard: None,
        jobs: None,
        runner: deckland::sim::Runner::Actors,
        progress: false,
        series: None,
    })
    .unwrap();
    println!("{}", campaign::human(&c));
    assert_eq!(c.runs, 240);
    assert_eq!(
        c.unsafe_runs,
        0,
        "unsafe runs: {:?}",
        c.per_run.iter().filter(|r| !r.safe).collect::<Vec<_>>()
    );
    assert!(
        c.per_run
            .iter()
            .all(|r| matches!(r.outcome, Outcome::Landed | Outcome::Aborted))
    );
    assert_eq!(c.lost_messages, 0);
    assert!(
        c.restarts > 50,
        "the plans did inject panics: {} restarts",
        c.restarts
    );
}

/// A stale estimate (an IMU NaN burst: every sample rejected for 0.3 s) behind offboard
/// commands: the watchdog holds and the landing still ends safely.
#[test]
fn a_stale_estimate_is_held_by_the_watchdog() {
    let sc = scenario("paper-moving");
    let p = plan("[[faults]]\nat = 6.0\ntarget = \"imu\"\nkind = \"imu-nan\"\nduration = 0.3\n");
    let r = run_actors(&sc, &actor_opts(24, p)).unwrap();
    let s = &r.result.summary;
    println!(
        "{} watchdog holds={} imu rejected={}",
        describe(s),
        r.watchdog_holds,
        s.imu_rejected
    );
    assert!(
        s.imu_rejected >= 50,
        "the NaN samples were rejected: {}",
        s.imu_rejected
    );
    assert!(r.watchdog_holds > 0, "the watchdog held");
    assert!(
        s.touchdown.is_none() || s.safe,
        "never an unsafe touchdown: {:?}",
        s.outcome
    );
}

/// Rest-for-one: a panic in the estimator restarts it and every actor started after it (vision,
/// camera source, IMU source, ground-station link); each resumes from its checkpoint, so the
/// landing is the fault-free one and nothing is lost.
#[test]
fn rest_for_one_restarts_the_later_siblings() {
    use deckland_onboard::app::supervision::Strategy;
    let sc = scenario("paper-moving");
    let p = plan("[[faults]]\nat = 6.0\ntarget = \"estimator\"\nkind = \"panic\"\n");
    let mut o = actor_opts(21, p);
    o.supervision.strategy = Strategy::RestForOne;
    let r = run_actors(&sc, &o).unwrap();
    let clean = run_actors(&sc, &actor_opts(21, FaultPlan::default())).unwrap();
    for a in [
        ActorId::Vision,
        ActorId::CameraSource,
        ActorId::ImuSource,
        ActorId::GroundStationLink,
    ] {
        assert_eq!(
            r.counters[&a].restarts, 1,
            "{a} restarted with its elder sibling"
        );
    }
    for a in [
        ActorId::Control,
        ActorId::Guidance,
        ActorId::AutopilotLink,
        ActorId::FlightLog,
    ] {
        assert_eq!(
            r.counters[&a].restarts, 0,
            "{a} was started before the estimator"
        );
    }
    assert_eq!(r.counters[&ActorId::Estimator].restarts, 1);
    assert_eq!(r.lost_messages, 0);
    assert_eq!(
        r.result.commands, clean.result.commands,
        "the restarts changed nothing"
    );
}

/// Why (issue 16, item 3): the estimator actor keeps every input since its last checkpoint to
/// replay after a restart, and checkpointed only at a fusion or a reset: with no camera (or no
/// light in view) the log grew without bound, `fly` by about 260 kB/s. What: 5000 IMU samples
/// and no frame leave a restart log of at most `CHECKPOINT_MAX_INPUTS` inputs (restarts replaying
/// the log exactly are `a_panic_in_any_actor_mid_approach_is_survived` and the equality tests).
#[test]
fn the_estimator_restart_log_is_bounded_without_fusions() {
    use actix::Actor;
    use deckland_flight::estimator::DeckEstimator;
    use deckland_flight::types::ImuSample;
    use deckland_onboard::app::child::{Child, Clock};
    use deckland_onboard::app::flight::{CHECKPOINT_MAX_INPUTS, EstimatorActor};
    use deckland_onboard::app::messages::{ImuMsg, RestartLogLen};
    use nalgebra::{UnitQuaternion, Vector3};

    let sc = scenario("paper-moving");
    let flight = sc.flight_config();
    let markers: Vec<_> = flight.markers.iter().map(|m| Vector3::from(*m)).collect();
    let mount = deckland_flight::camera::Mount::from(&flight.mount);
    let est = DeckEstimator::new(&flight.estimator, &markers, mount).unwrap();
    let sup = SupervisionConfig::default();
    actix::System::new().block_on(async move {
        let child = Child::new(ActorId::Estimator, &sup, None, Clock::start(0.0));
        let addr = EstimatorActor::new(child, est).start();
        let mut longest = 0;
        for k in 0..5000u32 {
            let s = ImuSample {
                t: f64::from(k) * 0.005,
                specific_force: Vector3::new(0.0, 0.0, -9.81),
                gyro: Vector3::zeros(),
                attitude: UnitQuaternion::identity(),
            };
            addr.send(ImuMsg(s)).await.unwrap();
            if k % 100 == 99 {
                longest = longest.max(addr.send(RestartLogLen).await.unwrap());
            }
        }
        println!("longest restart log: {longest} inputs");
        assert!(longest > 0 && longest <= CHECKPOINT_MAX_INPUTS, "{longest}");
    });
}

/// Collects the operator messages the watchdog sends guidance.
struct Operators(std::sync::Arc<std::sync::Mutex<Vec<deckland_flight::types::OperatorCommand>>>);
impl actix::Actor for Operators {
    type Context = actix::Context<Self>;
}
impl actix::Handler<deckland_onboard::app::messages::OperatorMsg> for Operators {
    type Result = ();
    fn handle(
        &mut self,
        m: deckland_onboard::app::messages::OperatorMsg,
        _: &mut actix::Context<Self>,
    ) {
        self.0.lock().unwrap().push(m.command);
    }
}

/// Why (issue 16, item 13): `fly`'s watchdog counted the command timeout from start, so an
/// autopilot first heard a second after start (no IMU, so no command, before it) had the
/// approach aborted at 0.15 s, and the log called it `operator-abort`. What: with no command yet
/// the watchdog waits (0.4 s, over twice the timeout); once commands flow and then stop, it takes
/// over, and the abort it sends is the watchdog's own (`WatchdogAbort`, logged `watchdog`).
#[test]
fn the_watchdog_waits_for_the_first_command_and_names_its_abort() {
    use actix::Actor;
    use deckland_flight::phases::Reason;
    use deckland_flight::types::OperatorCommand;
    use deckland_onboard::app::child::Clock;
    use deckland_onboard::app::messages::HeartbeatMsg;
    use deckland_onboard::app::watchdog::Watchdog;
    use std::time::Duration;

    let sent = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let seen = sent.clone();
    actix::System::new().block_on(async move {
        let cfg = SupervisionConfig::default();
        assert!(cfg.command_timeout_s < 0.2);
        let clock = Clock::start(0.0);
        let ops = Operators(seen).start();
        let mut w = Watchdog::new(cfg, clock);
        w.guidance = Some(ops.recipient());
        let w = w.start();
        actix::clock::sleep(Duration::from_millis(400)).await;
        assert!(
            sent.lock().unwrap().is_empty(),
            "aborted before any command"
        );
        w.send(HeartbeatMsg {
            command_t: Some(clock.now()),
            estimate_t: Some(clock.now()),
        })
        .await
        .unwrap();
        actix::clock::sleep(Duration::from_millis(400)).await;
        assert_eq!(
            sent.lock().unwrap().first(),
            Some(&OperatorCommand::WatchdogAbort)
        );
    });
    assert_eq!(Reason::Watchdog.name(), "watchdog");
}
