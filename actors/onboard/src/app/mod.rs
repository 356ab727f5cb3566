//! The actix application: supervised actors that own sensing, estimation, guidance and control,
//! started by [`start_flight`] in one order for every way of flying: against MAVLink and a
//! camera ([`onboard`], `deckland fly`), or against the simulated world in virtual time
//! (`deckland sim`, whose world actor lives in the `deckland` crate).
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
//! All actors run on one arbiter of a current-thread tokio runtime; in simulation its time is
//! paused, so timers run in virtual time as fast as the CPU allows, and the same scenario and
//! seed give the same flight.

pub mod child;
pub mod flight;
pub mod fly;
pub mod messages;
pub mod onboard;
pub mod supervision;
pub mod watchdog;

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::Rc;

use actix::prelude::*;
use deckland_flight::FlightCore;
use deckland_flight::vision::Vision;

use crate::actor::ActorId;
use crate::faults::SharedFaults;
use child::{Child, Clock};
use flight::*;
use messages::*;
use supervision::SupervisionConfig;
use watchdog::{FlightSupervisor, Watchdog};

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
configurable!(Watchdog, FlightSupervisor);

// The flight actors' shells take `Configure` generically (`flight::Shell`).

/// Takes the supervisor's restarts, escalations and failures (at the end of a run).
#[derive(Message)]
#[rtype(result = "(u64, u64, Vec<ChildFailed>)")]
pub struct TakeSupervisor;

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

/// Takes the watchdog's holds and its first hold after an escalation (at the end of a run).
#[derive(Message)]
#[rtype(result = "(u64, Option<f64>)")]
pub struct TakeWatchdog;

impl Handler<TakeWatchdog> for Watchdog {
    type Result = MessageResult<TakeWatchdog>;
    fn handle(&mut self, _: TakeWatchdog, _: &mut Context<Self>) -> Self::Result {
        MessageResult((self.holds, self.first_hold_after_escalation))
    }
}

/// The flight actors, started and wired to each other; the world (or the real links) still to
/// be wired to `imu`, `camera`, `gcs`, and `autopilot` (its autopilot and watchdog).
pub struct FlightActors<R: RunRecorder> {
    pub log: Addr<FlightLogActor<R>>,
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
    /// What the recorder made of the run, once the world has ended it.
    pub result_cell: Rc<RefCell<Option<R::Output>>>,
}

/// Starts the supervised flight actors (estimator, guidance, control, vision, sources, links,
/// log), the watchdog and the supervisor, in one order for every way of flying. `recorder`
/// scores the run in simulation (`NoRecorder` in flight); with `record`, the trace (every input
/// and tick) is kept.
pub fn start_flight<R: RunRecorder>(
    recorder: R,
    record: bool,
    sup_cfg: &SupervisionConfig,
    core: FlightCore,
    vision: Vision,
    faults: Option<SharedFaults>,
    clock: Clock,
) -> FlightActors<R> {
    let child = |actor: ActorId| Child::new(actor, sup_cfg, faults.clone(), clock);
    // Start order: consumers before producers, the world last (it starts the flight).
    let log_actor = FlightLogActor::new(child(ActorId::FlightLog), recorder, record);
    let result_cell = log_actor.node.result.clone();
    let log = Supervisor::start(move |_| log_actor);
    let autopilot = Supervisor::start({
        let a = AutopilotLinkActor::new(child(ActorId::AutopilotLink));
        move |_| a
    });
    let control = Supervisor::start({
        let mut a = ControlActor::new(child(ActorId::Control), core.controller.clone());
        a.node.autopilot = Some(autopilot.clone().recipient());
        a.node.log = Some(log.clone().recipient());
        move |_| a
    });
    let guidance = Supervisor::start({
        let mut a = GuidanceActor::new(child(ActorId::Guidance), core.guidance.clone());
        a.node.control = Some(control.clone().recipient());
        a.node.trace = record.then(|| log.clone().recipient());
        move |_| a
    });
    let estimator = Supervisor::start({
        let mut a = EstimatorActor::new(child(ActorId::Estimator), core.estimator.clone());
        a.node.guidance = Some(guidance.clone().recipient());
        a.node.trace = record.then(|| log.clone().recipient());
        move |_| a
    });
    let est_reset: Recipient<ResetEstimatorMsg> = estimator.clone().recipient();
    guidance.do_send(Configure(Box::new(move |g: &mut GuidanceActor| {
        g.node.estimator = Some(est_reset)
    })));
    let vision = Supervisor::start({
        let mut a = VisionActor::new(child(ActorId::Vision), vision);
        a.node.estimator = Some(estimator.clone().recipient());
        move |_| a
    });
    let camera = Supervisor::start({
        let mut a = CameraSourceActor::new(child(ActorId::CameraSource));
        a.node.out = Some(vision.clone().recipient());
        move |_| a
    });
    let imu = Supervisor::start({
        let mut a = ImuSourceActor::new(child(ActorId::ImuSource));
        a.node.out = Some(estimator.clone().recipient());
        move |_| a
    });
    let gcs = Supervisor::start({
        let mut a = GroundStationLinkActor::new(child(ActorId::GroundStationLink));
        a.node.guidance = Some(guidance.clone().recipient());
        a.node.estimator = Some(estimator.clone().recipient());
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
            (ActorId::FlightLog, log.clone().recipient()),
            (ActorId::AutopilotLink, autopilot.clone().recipient()),
            (ActorId::Control, control.clone().recipient()),
            (ActorId::Guidance, guidance.clone().recipient()),
            (ActorId::Estimator, estimator.clone().recipient()),
            (ActorId::Vision, vision.clone().recipient()),
            (ActorId::CameraSource, camera.clone().recipient()),
            (ActorId::ImuSource, imu.clone().recipient()),
            (ActorId::GroundStationLink, gcs.clone().recipient()),
        ];
        debug_assert!(s.children.iter().map(|c| c.0).eq(ActorId::SUPERVISED));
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
        log: FlightLogActor<R>,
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

/// Sensor messages that entered the flight side and were never handled: still queued or lost
/// at an actor, or sent and never received, along the IMU and camera chains. Messages dropped
/// on purpose by an injected fault are not lost.
pub fn lost_messages(c: &BTreeMap<ActorId, Counters>) -> u64 {
    let g = |a: ActorId| c.get(&a).copied().unwrap_or_default();
    let (world, imu, cam, vision, est) = (
        g(ActorId::World),
        g(ActorId::ImuSource),
        g(ActorId::CameraSource),
        g(ActorId::Vision),
        g(ActorId::Estimator),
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
