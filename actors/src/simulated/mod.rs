//! The actor application flown against the simulated world (`deckland sim --runner actors`
//! and `realtime`): the onboard crate's flight actors, started by its `start_flight`, with the
//! world as an actor ([`world_actor`]) in place of the links and the camera, a recorder that
//! scores the run against the truth ([`recorder`]) and the fault plan as the actors see it
//! ([`faults`]).
//!
//! ```text
//! world ─ImuMsg→ imu-source ─ImuMsg→ estimator ─EstimateMsg→ guidance ─GuidanceMsg→ control
//!   │                                   ▲                        │ ▲                  │
//!   ├─CameraFrameMsg→ camera-source → vision ─FrameMsg┘   ResetEstimator  OperatorMsg   CommandMsg
//!   ├─OperatorMsg→ ground-station-link ───────────────────────────┘                    ▼
//!   ├─TruthMsg→ flight-log (recorder)                                                   │
//!   └◄──────────────────────── CommandMsg ◄── autopilot-link ◄──────────────────────────┘
//!                                               ▲ watchdog (failsafe hold), supervisor (escalation)
//! ```
//!
//! In virtual time all actors run on one arbiter of a current-thread tokio runtime with paused
//! time: the same scenario and seed give the same flight.

pub mod faults;
pub mod recorder;
pub mod schedule;
pub mod world_actor;

use std::collections::BTreeMap;

use actix::prelude::*;
use anyhow::Context as _;
use deckland_flight::FlightCore;
use deckland_flight::types::Command;
use deckland_flight::vision::Vision;
use deckland_onboard::actor::ActorId;
use deckland_onboard::app::child::Clock;
use deckland_onboard::app::flight::*;
use deckland_onboard::app::messages::*;
use deckland_onboard::app::supervision::{SupervisionConfig, install_quiet_panic_hook};
use deckland_onboard::app::watchdog::DisarmWatchdog;
use deckland_onboard::app::{
    Configure, FlightActors, TakeSupervisor, TakeWatchdog, lost_messages, start_flight,
};
use deckland_world::faults::FaultPlan;
use deckland_world::runner::{Lockstep, RunOptions, RunResult, WorldSim};
use deckland_world::scenario::{CameraModel, Scenario};

pub use recorder::SimRecorder;
use world_actor::WorldActor;

/// The vision step a scenario flies with: with the rendered camera, images through the OpenCV
/// detector; with the geometric camera, pixel centroids only.
pub fn vision_for(sc: &Scenario) -> anyhow::Result<Vision> {
    let detector = match sc.sim.camera {
        CameraModel::Geometric => None,
        CameraModel::Rendered => Some(sc.vision),
    };
    deckland_onboard::sensing::vision(sc.intrinsics(), sc.bearing_tracker(), detector)
}

/// The lockstep runner for a scenario, with the OpenCV detector when its camera is rendered.
pub fn lockstep(sc: &Scenario, opts: RunOptions, faults: &FaultPlan) -> anyhow::Result<Lockstep> {
    let mut ls = Lockstep::with_faults(sc, opts, faults)?;
    ls.vision = vision_for(sc)?;
    Ok(ls)
}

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
    pub counters: BTreeMap<ActorId, Counters>,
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
#[rtype(result = "(Counters, Vec<(Command, bool)>)")]
struct TakeWorld;

impl Handler<TakeWorld> for WorldActor {
    type Result = MessageResult<TakeWorld>;
    fn handle(&mut self, _: TakeWorld, _: &mut Context<Self>) -> Self::Result {
        MessageResult((self.counters, std::mem::take(&mut self.commands)))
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
    let vision = vision_for(sc)?;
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

async fn fly(
    sc: Scenario,
    o: ActorRunOptions,
    core: FlightCore,
    vision: Vision,
    sim: WorldSim,
) -> anyhow::Result<ActorRun> {
    let clock = Clock::start(0.0);
    let faults = faults::shared(&o.faults);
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
    } = start_flight(
        SimRecorder::new(&sc, &o.run),
        o.run.record,
        &o.supervision,
        core,
        vision,
        faults,
        clock,
    );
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
            a.node.autopilot = Some(w);
            a.node.watchdog = Some(wd);
        })));
        let w: Recipient<EndFlightMsg> = world.clone().recipient();
        log.do_send(Configure(Box::new(
            move |l: &mut FlightLogActor<SimRecorder>| l.node.world = Some(w),
        )));
    }
    done_rx.await.context("the world ended without reporting")?;
    watchdog.do_send(DisarmWatchdog);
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
        ($($actor:expr => $addr:ident),*) => {$(
            counters.insert($actor, $addr.send(GetCounters).await?);
            restart_latencies.extend($addr.send(TakeLatencies).await?);
        )*};
    }
    collect!(
        ActorId::FlightLog => log,
        ActorId::AutopilotLink => autopilot,
        ActorId::Control => control,
        ActorId::Guidance => guidance,
        ActorId::Estimator => estimator,
        ActorId::Vision => vision,
        ActorId::CameraSource => camera,
        ActorId::ImuSource => imu,
        ActorId::GroundStationLink => gcs
    );
    let pipeline_latencies = autopilot.send(TakePipeline).await?;
    let (world_counters, autopilot_commands) = world.send(TakeWorld).await?;
    counters.insert(ActorId::World, world_counters);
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
