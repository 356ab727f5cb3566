//! What a run gives back: the summary (`summary.json`), the time series' rows, the run's options.

use nalgebra::Vector3;
use serde::Serialize;

use deckland_flight::estimator::EstimatorStats;
use deckland_flight::phases::{Phase, PhaseEvent};
use deckland_flight::trace::FlightTrace;
use deckland_flight::types::{Command, Setpoint, StateVector};
use deckland_flight::ukf::UkfStats;
use deckland_flight::vision::VisionStats;

use super::contact::{Outcome, Touchdown};

/// Shares of error components inside ±2σ (95.4 % for a consistent Gaussian estimate).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Inside2Sigma {
    pub position: f64,
    pub attitude: f64,
}

#[derive(Clone, Copy, Debug, Serialize)]
pub struct TouchdownError {
    /// |r̂ − r|, m.
    pub position: f64,
    /// Rotation angle between estimated and true relative attitude, rad.
    pub attitude: f64,
}

/// What `summary.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub seed: u64,
    pub outcome: Outcome,
    pub safe: bool,
    pub touchdown: Option<Touchdown>,
    /// From autonomy on to contact, s.
    pub time_to_touchdown: Option<f64>,
    pub error_at_touchdown: Option<TouchdownError>,
    /// Time-averaged NEES over the tracked part of the flight (12 states).
    pub nees_mean: Option<f64>,
    pub nees_samples: u64,
    /// Share of the position and attitude error components inside ±2σ over the NEES samples.
    pub inside_2sigma: Option<Inside2Sigma>,
    pub sim_time: f64,
    pub retries: u32,
    pub phase_events: Vec<PhaseEvent>,
    /// RMS estimate error over the tracked part of the flight (after the first second).
    pub estimate_rms: Option<TouchdownError>,
    pub estimator: EstimatorStats,
    pub ukf: UkfStats,
    pub imu_rejected: u64,
    pub vision: VisionStats,
    /// Supervised restarts of flight actors (0 in the lockstep runner).
    pub restarts: u64,
    /// Sensor messages that entered the flight side and were never handled.
    pub lost_messages: u64,
}

/// One row of the time series.
#[derive(Clone, Debug)]
pub struct Record {
    pub t: f64,
    pub phase: Phase,
    pub truth: StateVector,
    pub estimate: Option<StateVector>,
    pub sigma: Option<StateVector>,
    pub setpoint: Option<Setpoint>,
    pub command: Command,
    pub vehicle_position: Vector3<f64>,
    pub deck_position: Vector3<f64>,
}

#[derive(Debug)]
pub struct RunResult {
    pub summary: Summary,
    pub series: Vec<Record>,
    pub commands: Vec<Command>,
    /// The flight side's inputs and every tick's output (when recording), for replay.
    pub trace: FlightTrace,
}

/// Options of one run.
#[derive(Clone, Copy, Debug)]
pub struct RunOptions {
    pub seed: u64,
    pub record: bool,
    /// Keep every command (for equality tests between runners).
    pub keep_commands: bool,
}

/// Why a run could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("deck: {0}")]
    Deck(String),
    #[error("flight configuration: {0}")]
    Flight(#[from] deckland_flight::core::FlightConfigError),
    #[error("scenario: {0}")]
    Invalid(String),
}
