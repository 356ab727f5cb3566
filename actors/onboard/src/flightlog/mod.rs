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
mod contents;
mod reader;
mod stream;
mod values;
mod writer;

use std::path::Path;

pub use channels::{CHANNELS, Channel, Num, decode, encode, schema};
pub use contents::{FlightLog, LogHeader, LoggedFault, SupervisionEvent, WorldRow};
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
