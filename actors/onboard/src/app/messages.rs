//! Messages between the actors. Every one carries its sensor or simulation timestamp.

use actix::Message;
use deckland_flight::control::RelativeKinematics;
use deckland_flight::core::EstimatorOutput;
use deckland_flight::estimator::EstimatorStats;
use deckland_flight::phases::{GuidanceOutput, PhaseEvent};
use deckland_flight::types::{Command, Frame, ImuSample, OperatorCommand};
use deckland_flight::ukf::UkfStats;
use deckland_flight::vision::CameraFrame;

use crate::actor::ActorId;

/// Prefix of injected panics (the quiet panic hook leaves them to tracing).
pub const INJECTED_PANIC: &str = "injected fault";

/// An IMU sample (world → IMU source → estimator).
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "()")]
pub struct ImuMsg(pub ImuSample);

/// A camera frame, pixel centroids or an image (world or camera → camera source → vision).
#[derive(Message, Clone, Debug)]
#[rtype(result = "()")]
pub struct CameraFrameMsg(
    pub CameraFrame,
    /** clock time the camera source took it in */ pub Option<f64>,
);

/// Detections with bearings (vision → estimator).
#[derive(Message, Clone, Debug)]
#[rtype(result = "()")]
pub struct FrameMsg(
    pub Frame,
    /** clock time its pixels arrived */ pub Option<f64>,
);

/// The estimator's output after an IMU sample (estimator → guidance).
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "()")]
pub struct EstimateMsg {
    pub out: EstimatorOutput,
    /// Counters, for the flight log.
    pub stats: EstimatorStats,
    pub ukf: UkfStats,
    /// Arrival (clock) of the newest frame fused since the previous output, for latency.
    pub frame_arrival: Option<f64>,
    /// The estimator's count of IMU samples handled before this one (the flight log's order).
    pub imu: u64,
}

/// Guidance's output (guidance → control).
#[derive(Message, Clone, Debug)]
#[rtype(result = "()")]
pub struct GuidanceMsg {
    pub t: f64,
    pub g: GuidanceOutput,
    pub rel: Option<RelativeKinematics>,
    pub events: Vec<PhaseEvent>,
    pub retries: u32,
    pub est: EstimateMsg,
    /// Guidance's count of ticks before this one (the flight log's order).
    pub tick: u64,
}

/// A command (control → autopilot link → world), or the watchdog's failsafe hold.
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "()")]
pub struct CommandMsg {
    pub command: Command,
    /// From the failsafe path rather than control.
    pub failsafe: bool,
    /// Arrival (clock) of the frame this command is the first to use, for latency.
    pub frame_arrival: Option<f64>,
    /// Time of the estimate the command was computed from.
    pub estimate_t: Option<f64>,
}

/// What one tick produced, for the flight log (control → flight log).
#[derive(Message, Clone, Debug)]
#[rtype(result = "()")]
pub struct TickLogMsg {
    pub guidance: GuidanceMsg,
    pub command: Command,
}

/// An operator command (ground station link → guidance / estimator).
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "()")]
pub struct OperatorMsg {
    pub t: f64,
    pub command: OperatorCommand,
}

/// Guidance asks the estimator to drop an estimate that failed its check.
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "()")]
pub struct ResetEstimatorMsg {
    pub t: f64,
}

/// The world's truth at an IMU tick (world → flight log, in simulation).
#[derive(Clone, Copy, Debug)]
pub struct TruthMsg<T>(pub T);

impl<T: 'static> actix::Message for TruthMsg<T> {
    type Result = ();
}

/// The flight has ended (world → flight log, in simulation).
#[derive(Clone, Debug)]
pub struct WorldEndMsg<E>(pub E);

impl<E: 'static> actix::Message for WorldEndMsg<E> {
    type Result = ();
}

/// The flight log asks the world to end (aborted for good).
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "()")]
pub struct EndFlightMsg;

/// A child failed (child → supervisor).
#[derive(Message, Clone, Debug)]
#[rtype(result = "()")]
pub struct ChildFailed {
    pub child: ActorId,
    pub t: f64,
    pub reason: String,
    pub escalate: bool,
}

/// Restart now (supervisor → child, for rest-for-one).
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "()")]
pub struct RestartMsg {
    pub t: f64,
}

/// Supervisor → guidance and watchdog: intensity exceeded, abort for good.
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "()")]
pub struct EscalateMsg {
    pub t: f64,
}

/// A command left for the autopilot (autopilot link → watchdog); also the estimate's time.
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "()")]
pub struct HeartbeatMsg {
    pub command_t: Option<f64>,
    pub estimate_t: Option<f64>,
}

/// Message counters of one actor.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, actix::MessageResponse)]
pub struct Counters {
    pub received: u64,
    pub handled: u64,
    pub sent: u64,
    /// Dropped on purpose by an injected fault.
    pub dropped_by_fault: u64,
    pub restarts: u64,
    /// Sensor messages (IMU samples and frames) received, for actors that take both.
    pub sensor_in: u64,
}

/// Asks an actor for its counters.
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "Counters")]
pub struct GetCounters;

/// Takes an actor's restart latencies (clock seconds from a failure to the next message handled).
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "Vec<f64>")]
pub struct TakeLatencies;

/// Asks the estimator actor how many inputs a restart would replay (its restart log, bounded
/// by `flight::CHECKPOINT_MAX_INPUTS`).
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "usize")]
pub struct RestartLogLen;

/// Asks the vision actor for its counters (at the end of a run).
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "deckland_flight::vision::VisionStats")]
pub struct TakeVisionStats;

/// What the autopilot reports about itself: its landed state (autopilot link → guidance).
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "()")]
pub struct AutopilotStatusMsg(pub deckland_flight::types::AutopilotStatus);

/// An input the estimator or guidance has handled (→ flight log, for replay).
#[allow(clippy::large_enum_variant)]
#[derive(Message, Clone, Debug)]
#[rtype(result = "()")]
pub enum TraceMsg {
    Estimator(deckland_flight::trace::EstimatorEvent),
    Guidance(deckland_flight::trace::GuidanceEvent),
}

/// Takes the flight log's trace (at the end of a simulated run).
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "deckland_flight::trace::FlightTrace")]
pub struct TakeTrace;

/// Takes the flight log's stream to finish it (at the end of a flight).
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "Option<crate::flightlog::LogStream>")]
pub struct TakeLogStream;

/// A supervision event as the flight log records it.
impl From<&ChildFailed> for crate::flightlog::SupervisionEvent {
    fn from(f: &ChildFailed) -> Self {
        crate::flightlog::SupervisionEvent {
            t: f.t,
            child: f.child.name().to_owned(),
            reason: f.reason.clone(),
            escalate: f.escalate,
        }
    }
}
