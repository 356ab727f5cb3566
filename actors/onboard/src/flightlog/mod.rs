//! The flight log: an MCAP file of JSON messages on channels with JSON-schema schemas, which
//! Foxglove opens. `deckland sim`, `sitl` and `fly` write one ([`LogWriter`], [`write`], or
//! [`LogStream`] as the flight goes); [`read`] takes back what `deckland replay` needs. Each
//! channel is one serde type ([`messages`]) holding its schema, encoding and decoding.
//!
//! Channels: the flight configuration (one message); the flight side's inputs in the order they
//! were handled (`/imu`, `/detections` and `/estimator_reset` share the estimator's order `n`,
//! `/guidance_input` has guidance's); every tick's `/estimate` (with σ) and `/command`; the
//! recorded `/truth`, `/setpoint`, `/vehicle` and `/deck`; `/phase` changes; `/supervision`
//! events (restarts, escalations); `/fault` (the plan injected). Numbers are JSON numbers, and
//! non-finite ones the strings `"NaN"`, `"inf"`, `"-inf"`, so every sample survives the trip.

mod channels;
mod reader;
mod stream;
mod values;
mod writer;

use std::path::Path;

use deckland_flight::FlightConfig;
use deckland_flight::phases::{Phase, PhaseEvent};
use deckland_flight::trace::FlightTrace;
use deckland_flight::types::{Command, Setpoint, StateVector};
use nalgebra::Vector3;
use serde_json::Value;

pub use channels::{CHANNELS, Channel, Num, decode, encode, schema};
pub use reader::{ReadLog, read};
pub use stream::{LogItem, LogStream};
pub use writer::{LogWriter, STREAM_CHUNK};

/// Every channel's message type, by the schema it is declared with.
pub mod messages {
    pub use super::channels::{
        Baro, Bearing, BearingRate, Command, Detail, Detections, Estimate, EstimatorReset, Fault,
        GuidanceInput, GuidanceKind, Header, Imu, PhaseChange, Position, Quat, RelativeState,
        Setpoint, State, Summary, Supervision, SupervisionAction, Xyz,
    };
}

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

/// Writes `log` to `path`; the number of messages.
pub fn write(path: &Path, log: &FlightLog) -> anyhow::Result<u64> {
    let mut w = LogWriter::create(path, &log.header, log.faults, writer::CHUNK)?;
    for e in &log.trace.estimator {
        w.estimator(e)?;
    }
    for g in &log.trace.guidance {
        w.guidance(g)?;
    }
    for k in &log.trace.ticks {
        w.tick(k)?;
    }
    for r in log.series {
        w.record(r)?;
    }
    for e in log.phase_events {
        w.phase(e)?;
    }
    for e in log.supervision {
        w.supervision(e)?;
    }
    if let Some(s) = &log.summary {
        w.summary(s["sim_time"].as_f64().unwrap_or(0.0), s)?;
    }
    w.finish()
}

/// Kebab-case name of a serde unit enum value (outcome, reason).
pub fn tag(v: &impl serde::Serialize) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s,
        Ok(other) => other.to_string(),
        Err(_) => "?".to_string(),
    }
}

#[cfg(test)]
mod tests;
