//! The actix application: supervised actors that own sensing, estimation, guidance and control,
//! driven by the simulated world in virtual time (`deckland sim`).
//!
//! ```text
//! world ─ImuMsg→ imu-source ─ImuMsg→ estimator ─EstimateMsg→ guidance ─GuidanceMsg→ control
//!   │                                   ▲                        │ ▲                  │
//!   ├─CameraFrameMsg→ camera-source → vision ─FrameMsg┘   ResetEstimator  OperatorMsg   CommandMsg
//!   ├─OperatorMsg→ ground-station-link ───────────────────────────┘                    ▼
//!   └◄──────────────────────── CommandMsg ◄── autopilot-link ◄──────────────────────────┘
//!                                               ▲ watchdog (failsafe hold), supervisor (escalation)
//! ```
//!
//! All actors run on one arbiter of a current-thread tokio runtime with paused time: timers run
//! in virtual time as fast as the CPU allows, and the same scenario and seed give the same
//! flight.

pub mod child;
pub mod flight;
pub mod messages;
pub mod onboard;
pub mod supervision;
pub mod world;

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::Rc;

use actix::prelude::*;
use anyhow::Context as _;
use deckland_flight::FlightCore;
use deckland_flight::types::Command;
use deckland_flight::vision::Vision;
use deckland_world::faults::{FaultPlan, FaultSchedule, Target};
use deckland_world::runner::{RunOptions, RunResult, WorldSim};
use deckland_world::scenario::Scenario;

use child::{Child, Clock, SharedFaults};
use flight::*;
use messages::*;
use supervision::{SupervisionConfig, install_quiet_panic_hook};
use world::{FlightSupervisor, Watchdog, WorldActor};

/// Sets up an actor after it has started (wiring addresses that did not exist yet).
pub struct Configure<A>(pub Box<dyn FnOnce(&mut A) + Send>);

impl<A: 'static> Message for Configure<A> {
    type Result = ();
}

macro_rules! configurable {
    ($($a:ty),*) => {$(
        impl Handler<Configure<$a>> for $a {
            type Result = ();
            fn handle(&mut self, m: Configure<$a>, _: &mut Context<Self>) {
                (m.0)(self)
            }
        }
    )*};
}
configurable!(
    EstimatorActor,
    GuidanceActor,
    ControlActor,
    ImuSourceActor,
    CameraSourceActor,
    VisionActor,
    AutopilotLinkActor,
    GroundStationLinkActor,
    FlightLogActor,
    WorldActor,
    Watchdog,
    FlightSupervisor
);

/// Options of an actor run.
#[derive(Clone, Debug)]
pub struct ActorRunOptions {
    pub run: RunOptions,
    pub faults: FaultPlan,
    pub supervision: SupervisionConfig,
    /// Run the actors in real time (monotonic clock) instead of virtual time.
    pub realtime: bool,
}

/// What an actor run produced.
#[derive(Debug)]
pub struct ActorRun {
    pub result: RunResult,
    pub counters: BTreeMap<&'static str, Counters>,
    pub restarts: u64,
    pub escalations: u64,
    /// Clock seconds from each failure to the failed actor's next handled message.
    pub restart_latencies: Vec<f64>,
    pub lost_messages: u64,
    /// Virtual seconds from an escalation to the first failsafe hold.
    pub hold_after_escalation: Option<f64>,
    pub watchdog_holds: u64,
    /// Commands the autopilot received, in order, and whether each came from the failsafe path.
    pub autopilot_commands: Vec<(Command, bool)>,
    pub failures: Vec<ChildFailed>,
    /// Clock seconds from a camera frame's arrival to the first command using it leaving.
    pub pipeline_latencies: Vec<f64>,
}

#[derive(Message)]
#[rtype(result = "Vec<f64>")]
struct TakePipeline;

impl Handler<TakePipeline> for AutopilotLinkActor {
    type Result = MessageResult<TakePipeline>;
    fn handle(&mut self, _: TakePipeline, _: &mut Context<Self>) -> Self::Result {
        MessageResult(std::mem::take(&mut self.pipeline_latencies))
    }
}

#[derive(Message)]
#[rtype(result = "(Counters, Vec<(Command, bool)>)")]
struct TakeWorld;

impl Handler<TakeWorld> for WorldActor {
    type Result = MessageResult<TakeWorld>;
    fn handle(&mut self, _: TakeWorld, _: &mut Context<Self>) -> Self::Result {
        MessageResult((self.counters, std::mem::take(&mut self.commands)))
    }
}

#[derive(Message)]
#[rtype(result = "(u64, u64, Vec<ChildFailed>)")]
pub(crate) struct TakeSupervisor;

impl Handler<TakeSupervisor> for FlightSupervisor {
    type Result = MessageResult<TakeSupervisor>;
    fn handle(&mut self, _: TakeSupervisor, _: &mut Context<Self>) -> Self::Result {
        MessageResult((
            self.restarts,
            self.escalations,
            std::mem::take(&mut self.failures),
        ))
    }
}

#[derive(Message)]
#[rtype(result = "(u64, Option<f64>)")]
struct TakeWatchdog;

impl Handler<TakeWatchdog> for Watchdog {
    type Result = MessageResult<TakeWatchdog>;
    fn handle(&mut self, _: TakeWatchdog, _: &mut Context<Self>) -> Self::Result {
        MessageResult((self.holds, self.first_hold_after_escalation))
    }
}

/// Flies one scenario through the actor application in virtual time.
pub fn run_actors(sc: &Scenario, o: &ActorRunOptions) -> anyhow::Result<ActorRun> {
    install_quiet_panic_hook();
    o.faults.validate().context("fault plan")?;
    o.supervision.validate().map_err(anyhow::Error::msg)?;
    let flight = sc.flight_config();
    let core = FlightCore::new(&flight).context("flight configuration")?;
    let mut sim = WorldSim::new(sc, o.run.seed).context("world")?;
    sim.set_sensor_faults(&o.faults, o.run.seed);
    let vision = crate::sensing::vision_for(sc)?;
    let sc = sc.clone();
    let o = o.clone();
    let paused = !o.realtime;
    let system = actix::System::with_tokio_rt(move || {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .start_paused(paused)
            .build()
            .expect("current-thread runtime")
    });
    system.block_on(async move { fly(sc, o, core, vision, sim).await })
}

/// The flight actors, started and wired to each other; the world (or the real links) still to
/// be wired to `imu`, `camera`, `gcs`, and `autopilot` (its autopilot and watchdog).
pub struct FlightActors {
    pub log: Addr<FlightLogActor>,
    pub autopilot: Addr<AutopilotLinkActor>,
    pub control: Addr<ControlActor>,
    pub guidance: Addr<GuidanceActor>,
    pub estimator: Addr<EstimatorActor>,
    pub vision: Addr<VisionActor>,
    pub camera: Addr<CameraSourceActor>,
    pub imu: Addr<ImuSourceActor>,
    pub gcs: Addr<GroundStationLinkActor>,
    pub watchdog: Addr<Watchdog>,
    pub supervisor: Addr<FlightSupervisor>,
    pub result_cell: Rc<RefCell<Option<(RunResult, deckland_world::runner::FlightStats)>>>,
}

/// Starts the supervised flight actors (estimator, guidance, control, vision, sources, links,
/// log), the watchdog and the supervisor, in one order for every way of flying.
pub fn start_flight(
    sc: &Scenario,
    run: &RunOptions,
    sup_cfg: &SupervisionConfig,
    core: FlightCore,
    vision: Vision,
    faults: Option<SharedFaults>,
    clock: Clock,
) -> FlightActors {
    let child = |target: Target| Child::new(target, sup_cfg, faults.clone(), clock);
    // Start order: consumers before producers, the world last (it starts the flight).
    let log_actor = FlightLogActor::new(child(Target::FlightLog), sc, run);
    let result_cell = log_actor.result.clone();
    let log = Supervisor::start(move |_| log_actor);
    let autopilot = Supervisor::start({
        let a = AutopilotLinkActor::new(child(Target::AutopilotLink));
        move |_| a
    });
    let control = Supervisor::start({
        let mut a = ControlActor::new(child(Target::Control), core.controller.clone());
        a.autopilot = Some(autopilot.clone().recipient());
        a.log = Some(log.clone().recipient());
        move |_| a
    });
    let guidance = Supervisor::start({
        let mut a = GuidanceActor::new(child(Target::Guidance), core.guidance.clone());
        a.control = Some(control.clone().recipient());
        a.trace = run.record.then(|| log.clone().recipient());
        move |_| a
    });
    let estimator = Supervisor::start({
        let mut a = EstimatorActor::new(child(Target::Estimator), core.estimator.clone());
        a.guidance = Some(guidance.clone().recipient());
        a.trace = run.record.then(|| log.clone().recipient());
        move |_| a
    });
    let est_reset: Recipient<ResetEstimatorMsg> = estimator.clone().recipient();
    guidance.do_send(Configure(Box::new(move |g: &mut GuidanceActor| {
        g.estimator = Some(est_reset)
    })));
    let vision = Supervisor::start({
        let mut a = VisionActor::new(child(Target::Vision), vision);
        a.estimator = Some(estimator.clone().recipient());
        move |_| a
    });
    let camera = Supervisor::start({
        let mut a = CameraSourceActor::new(child(Target::CameraSource));
        a.out = Some(vision.clone().recipient());
        move |_| a
    });
    let imu = Supervisor::start({
        let mut a = ImuSourceActor::new(child(Target::ImuSource));
        a.out = Some(estimator.clone().recipient());
        move |_| a
    });
    let gcs = Supervisor::start({
        let mut a = GroundStationLinkActor::new(child(Target::GroundStationLink));
        a.guidance = Some(guidance.clone().recipient());
        a.estimator = Some(estimator.clone().recipient());
        move |_| a
    });
    let watchdog = {
        let mut w = Watchdog::new(sup_cfg.clone(), clock);
        w.autopilot = Some(autopilot.clone().recipient());
        w.guidance = Some(guidance.clone().recipient());
        w.start()
    };
    let supervisor = {
        let mut s = FlightSupervisor::new(sup_cfg.strategy);
        s.children = vec![
            ("flight-log", log.clone().recipient()),
            ("autopilot-link", autopilot.clone().recipient()),
            ("control", control.clone().recipient()),
            ("guidance", guidance.clone().recipient()),
            ("estimator", estimator.clone().recipient()),
            ("vision", vision.clone().recipient()),
            ("camera-source", camera.clone().recipient()),
            ("imu-source", imu.clone().recipient()),
            ("ground-station-link", gcs.clone().recipient()),
        ];
        s.escalate_to = vec![
            watchdog.clone().recipient(),
            autopilot.clone().recipient(),
            guidance.clone().recipient(),
        ];
        s.start()
    };
    macro_rules! wire_supervisor {
        ($($addr:ident: $a:ty),*) => {$(
            let r: Recipient<ChildFailed> = supervisor.clone().recipient();
            $addr.do_send(Configure(Box::new(move |x: &mut $a| x.child.supervisor = Some(r))));
        )*};
    }
    wire_supervisor!(
        log: FlightLogActor,
        autopilot: AutopilotLinkActor,
        control: ControlActor,
        guidance: GuidanceActor,
        estimator: EstimatorActor,
        vision: VisionActor,
        camera: CameraSourceActor,
        imu: ImuSourceActor,
        gcs: GroundStationLinkActor
    );
    FlightActors {
        log,
        autopilot,
        control,
        guidance,
        estimator,
        vision,
        camera,
        imu,
        gcs,
        watchdog,
        supervisor,
        result_cell,
    }
}

async fn fly(
    sc: Scenario,
    o: ActorRunOptions,
    core: FlightCore,
    vision: Vision,
    sim: WorldSim,
) -> anyhow::Result<ActorRun> {
    let clock = Clock::start(0.0);
    let faults: Option<SharedFaults> =
        (!o.faults.faults.is_empty()).then(|| Rc::new(RefCell::new(FaultSchedule::new(&o.faults))));
    let FlightActors {
        log,
        autopilot,
        control,
        guidance,
        estimator,
        vision,
        camera,
        imu,
        gcs,
        watchdog,
        supervisor,
        result_cell,
    } = start_flight(&sc, &o.run, &o.supervision, core, vision, faults, clock);
    let (done_tx, done_rx) = tokio::sync::oneshot::channel();
    let world = {
        let mut w = WorldActor::new(sim);
        w.imu = Some(imu.clone().recipient());
        w.autopilot_status = Some(guidance.clone().recipient());
        w.camera = Some(camera.clone().recipient());
        w.ground_station = Some(gcs.clone().recipient());
        w.log = Some(log.clone().recipient());
        w.log_end = Some(log.clone().recipient());
        w.done = Some(done_tx);
        w.start()
    };
    {
        let (w, wd) = (world.clone().recipient(), watchdog.clone().recipient());
        autopilot.do_send(Configure(Box::new(move |a: &mut AutopilotLinkActor| {
            a.autopilot = Some(w);
            a.watchdog = Some(wd);
        })));
        let w: Recipient<EndFlightMsg> = world.clone().recipient();
        log.do_send(Configure(Box::new(move |l: &mut FlightLogActor| {
            l.world = Some(w)
        })));
    }
    done_rx.await.context("the world ended without reporting")?;
    watchdog.do_send(world::DisarmWatchdog);
    // Let every queue drain.
    actix::clock::sleep(std::time::Duration::from_millis(if o.realtime {
        100
    } else {
        1000
    }))
    .await;

    let mut counters = BTreeMap::new();
    let mut restart_latencies = Vec::new();
    macro_rules! collect {
        ($($name:literal: $addr:ident),*) => {$(
            counters.insert($name, $addr.send(GetCounters).await?);
            restart_latencies.extend($addr.send(TakeLatencies).await?);
        )*};
    }
    collect!(
        "flight-log": log,
        "autopilot-link": autopilot,
        "control": control,
        "guidance": guidance,
        "estimator": estimator,
        "vision": vision,
        "camera-source": camera,
        "imu-source": imu,
        "ground-station-link": gcs
    );
    let pipeline_latencies = autopilot.send(TakePipeline).await?;
    let (world_counters, autopilot_commands) = world.send(TakeWorld).await?;
    counters.insert("world", world_counters);
    let (restarts, escalations, failures) = supervisor.send(TakeSupervisor).await?;
    let (watchdog_holds, hold_after_escalation) = watchdog.send(TakeWatchdog).await?;
    let (mut result, _) = result_cell
        .borrow_mut()
        .take()
        .context("the flight log did not finish")?;
    result.trace = log.send(TakeTrace).await?;
    let lost = lost_messages(&counters);
    result.summary.vision = vision.send(TakeVisionStats).await?;
    result.summary.restarts = restarts;
    result.summary.lost_messages = lost;
    System::current().stop();
    Ok(ActorRun {
        result,
        counters,
        restarts,
        escalations,
        restart_latencies,
        lost_messages: lost,
        hold_after_escalation,
        watchdog_holds,
        autopilot_commands,
        failures,
        pipeline_latencies,
    })
}

/// Sensor messages that entered the flight side and were never handled: still queued or lost
/// at an actor, or sent and never received, along the IMU and camera chains. Messages dropped
/// on purpose by an injected fault are not lost.
pub fn lost_messages(c: &BTreeMap<&'static str, Counters>) -> u64 {
    let g = |n: &str| c.get(n).copied().unwrap_or_default();
    let (world, imu, cam, vision, est) = (
        g("world"),
        g("imu-source"),
        g("camera-source"),
        g("vision"),
        g("estimator"),
    );
    let at = |x: Counters| x.received.saturating_sub(x.handled + x.dropped_by_fault);
    at(imu)
        + at(cam)
        + at(vision)
        + at(est)
        + world.sent.saturating_sub(imu.received + cam.received)
        + cam.sent.saturating_sub(vision.received)
        + (imu.sent + vision.sent).saturating_sub(est.sensor_in)
}
