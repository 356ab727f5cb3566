//! The estimator's configuration, its checks, and the counters and fusion reports it keeps.

use serde::{Deserialize, Serialize};

use crate::types::MAX_MARKERS;
use crate::ukf::UkfParams;
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    #[serde(default)]
    pub ukf: UkfParams,
    /// Bearing noise σ, rad.
    pub sigma_bearing: f64,
    /// Bearing-rate noise σ, rad/s.
    pub sigma_bearing_rate: f64,
    /// Fuse bearing rates when a detection carries them.
    pub use_bearing_rates: bool,
    /// Deck linear acceleration noise (12): spectral density per NED axis, (m/s²)²/Hz.
    pub q_trans: [f64; 3],
    /// Deck angular acceleration noise (14): spectral density per deck axis, (rad/s²)²/Hz.
    pub q_rot: [f64; 3],
    /// Initial σ of the accelerometer bias on each axis, m/s² (a state of the filter). The three
    /// IMU terms below default to a consumer MEMS IMU (a configuration written before the filter
    /// had a bias state still loads).
    #[serde(default = "default_init_sigma_accel_bias")]
    pub init_sigma_accel_bias: f64,
    /// Random walk of the accelerometer bias, m/s²/√s.
    #[serde(default = "default_accel_bias_walk")]
    pub accel_bias_walk: f64,
    /// White noise of one gyro sample on each axis, rad/s (sensor and vibration): the paper's
    /// `ṙ = v − ω × r` at the output carries it, so its covariance does.
    #[serde(default = "default_sigma_gyro")]
    pub sigma_gyro: f64,
    /// Squared Mahalanobis distance gate of a detection's bearings to a marker (2 dof).
    pub gate_chi2: f64,
    /// Initial σ of the relative velocity (m/s) and of the deck rates (rad/s).
    pub init_sigma_velocity: f64,
    pub init_sigma_rate: f64,
    /// Factor on the pose-solve covariance at initialisation.
    pub init_cov_inflation: f64,
    /// Markers that must be matched to initialise (≥ 3).
    pub init_min_markers: usize,
    /// The first this many markers are the pattern an initialisation searches for; the rest (an
    /// inner set of lights that stays in view close to the deck, as nested fiducials do) are
    /// tracked and fused once the estimate stands. Default: all markers.
    #[serde(default)]
    pub init_markers: Option<usize>,
    /// Largest RMS bearing residual of an accepted pose solve, rad.
    pub init_max_rms: f64,
    /// Prior σ of the deck's tilt from level in the pose solve, deg.
    pub init_tilt_prior_deg: f64,
    /// IMU plausibility limits: |specific force| (m/s²) and |rate| (rad/s).
    pub accel_range: f64,
    pub gyro_range: f64,
    /// Largest change from the last accepted sample a sample may show: specific force (m/s²)
    /// and rate (rad/s) per axis; a spike beyond it is physically impossible and rejected (the
    /// filter does not difference the gyro, so a body rate that steps with the command, or a
    /// vibrating gyro, is fine: set the gyro's well above both). After this many rejections in a
    /// row the next sample is accepted as the new reference (a real step is not refused forever).
    pub imu_accel_step_max: f64,
    pub imu_gyro_step_max: f64,
    pub imu_step_rejections_max: u32,
    /// Physical radius of a deck light, m. With it, a detection whose blob (its half-maximum
    /// radius, measured by the image detector) is smaller than `min_light_size_fraction` of a
    /// light's image radius at the farthest a light can be now (the estimate's range plus the
    /// layout's extent, the camera's lever arm and 3σ) is rejected: a glint, a hot pixel or a
    /// distant light is smaller than a landing light close by. Without it, no size gate.
    #[serde(default)]
    pub light_radius_m: Option<f64>,
    /// A light's half-maximum radius is its image radius for a sharp disc and 0.59 of it for a
    /// Gaussian spot of the same second moment; blur only widens it.
    #[serde(default = "default_min_light_size_fraction")]
    pub min_light_size_fraction: f64,
}

fn default_min_light_size_fraction() -> f64 {
    0.3
}

fn default_init_sigma_accel_bias() -> f64 {
    0.05
}
fn default_accel_bias_walk() -> f64 {
    1.0e-4
}
fn default_sigma_gyro() -> f64 {
    0.0025
}

/// Everything the estimator rejected or did, counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EstimatorStats {
    pub imu_accepted: u64,
    pub imu_rejected_nonfinite: u64,
    pub imu_rejected_order: u64,
    pub imu_rejected_range: u64,
    /// Samples rejected as spikes: a step from the last accepted sample beyond the gate.
    pub imu_rejected_step: u64,
    /// Samples more than `IMU_TIME_JUMP_S` from the previous one (rejected), and the clock moves
    /// they confirmed (the estimate dropped and the history restarted on the new time base).
    #[serde(default)]
    pub imu_rejected_time_jump: u64,
    #[serde(default)]
    pub imu_time_jumps: u64,
    /// Accepted samples inside an IMU disturbance (spikes refused around them), whose interval
    /// added the disturbance's doubt to the covariance.
    #[serde(default)]
    pub imu_doubted: u64,
    pub frames_received: u64,
    pub frames_fused: u64,
    pub frames_without_match: u64,
    pub frames_rejected_nonfinite_time: u64,
    pub frames_rejected_too_old: u64,
    pub frames_rejected_order: u64,
    pub frames_dropped_pending: u64,
    pub detections_associated: u64,
    pub detections_unassociated: u64,
    pub detections_nonfinite: u64,
    /// Detections smaller than a light can be at the estimated range (`light_radius_m`).
    #[serde(default)]
    pub detections_too_small: u64,
    pub init_attempts: u64,
    /// Initialisation attempts with no pose: no assignment supported and fitted, or two with
    /// different poses fitted nearly as well (`pose::NoPose`; lock challenges not counted).
    #[serde(default)]
    pub init_no_fit: u64,
    #[serde(default)]
    pub init_ambiguous: u64,
    /// Frames whose association failed the layout's joint consistency test and had a light
    /// dropped from it, and frames rejected because no consistent subset was left.
    #[serde(default)]
    pub associations_pruned: u64,
    #[serde(default)]
    pub frames_rejected_layout: u64,
    /// Matched lights whose bearing rates failed their own gate (the bearings were fused).
    #[serde(default)]
    pub rates_rejected: u64,
    /// Locks challenged by a fresh pose search (held by fewer lights than the pattern has), and
    /// those given up for the challenger: a pose within the noise that explains more lights.
    #[serde(default)]
    pub lock_challenges: u64,
    #[serde(default)]
    pub relocks: u64,
    pub initialisations: u64,
    pub resets: u64,
    pub filter_errors: u64,
}

/// The latest fusion, for consistency monitoring and logs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FusionReport {
    /// Which initialisation of the estimator the fused estimate descends from (the count of
    /// initialisations when it was fused): a new one owes the consistency check a new window.
    #[serde(default)]
    pub initialisation: u64,
    pub t_capture: f64,
    pub markers: usize,
    pub rows: usize,
    pub nis: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimatorConfigError {
    #[error("markers: need at least 3 and at most {MAX_MARKERS}, got {0}")]
    MarkerCount(usize),
    #[error("{0}: {1}")]
    Invalid(&'static str, String),
}

pub(super) fn positive(name: &'static str, v: f64) -> Result<(), EstimatorConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(EstimatorConfigError::Invalid(
            name,
            format!("must be a positive number, got {v}"),
        ))
    }
}
