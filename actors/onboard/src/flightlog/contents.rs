//! What goes into a flight log besides the flight side's own types: who wrote it, the faults
//! injected, the supervision events, the simulated world's rows, and a whole run's log.

use deckland_flight::FlightConfig;
use deckland_flight::phases::{Phase, PhaseEvent};
use deckland_flight::trace::FlightTrace;
use deckland_flight::types::{Command, Setpoint, StateVector};
use nalgebra::Vector3;
use serde_json::Value;

/// A supervision event: a child failed and was restarted, or its failures escalated.
#[derive(Clone, Debug, PartialEq)]
pub struct SupervisionEvent {
    pub t: f64,
    pub child: String,
    pub reason: String,
    pub escalate: bool,
}

/// Who wrote the log and what it flew.
#[derive(Clone, Debug)]
pub struct LogHeader {
    /// `sim`, `sitl` or `fly`.
    pub program: &'static str,
    pub scenario: String,
    pub seed: Option<u64>,
    pub runner: String,
    /// The flight side's configuration (what replay builds the components from); `None` where
    /// no flight stack ran (sitl).
    pub flight: Option<FlightConfig>,
}

/// An injected fault as the log's `/fault` channel records it: the flight side knows faults
/// only through [`crate::faults::ActorFaults`], so whoever injects them describes them here.
#[derive(Clone, Debug, PartialEq)]
pub struct LoggedFault {
    /// Start and end, s.
    pub at: f64,
    pub end: f64,
    /// The actor or sensor it is injected into.
    pub target: String,
    /// Its kind (`panic`, `hang`, `drop`, …).
    pub kind: String,
    /// The fault as its plan gives it.
    pub fault: Value,
}

/// A row of the simulated world (simulation only): what `/truth`, `/setpoint`, `/vehicle`,
/// `/deck` and, without a flight stack, `/autopilot_command` carry.
#[derive(Clone, Copy, Debug)]
pub struct WorldRow<'a> {
    pub t: f64,
    pub phase: Phase,
    pub truth: &'a StateVector,
    /// Whether the flight side had an estimate.
    pub estimate_valid: bool,
    pub setpoint: Option<&'a Setpoint>,
    /// The command the autopilot received.
    pub command: &'a Command,
    pub vehicle_position: &'a Vector3<f64>,
    pub deck_position: &'a Vector3<f64>,
}

/// What goes into a flight log.
pub struct FlightLog<'a> {
    pub header: LogHeader,
    /// Recorded world rows (truth, setpoint, vehicle, deck); empty in flight.
    pub series: &'a [WorldRow<'a>],
    pub trace: &'a FlightTrace,
    pub phase_events: &'a [PhaseEvent],
    pub supervision: &'a [SupervisionEvent],
    pub faults: &'a [LoggedFault],
    /// The run's summary, if there is one (`summary.json`).
    pub summary: Option<Value>,
}
