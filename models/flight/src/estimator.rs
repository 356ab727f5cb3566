//! The deck estimator: the UKF of (20)–(21) driven by IMU samples, fed by unlabelled detections
//! that it associates to the known markers, initialised by a pose solve, with latency
//! compensation from a short history of states and IMU samples. The filter runs on the 15 states
//! of [`deck_model`](super::deck_model) (the paper's 12 with the inertial relative velocity for
//! `ṙ`, and the accelerometer bias); its output is the paper's state (1) and covariance at the
//! newest IMU sample.
//!
//! Order of work: an IMU sample is the mean over the interval since the previous one (as
//! autopilots publish it), so it propagates the newest state over that interval, held constant,
//! and is stored with the result in the history. A frame is fused at its capture time: the state
//! at the last sample before it is propagated to the capture time with the next sample (the mean
//! over the interval the capture falls in), updated, and propagated again through the stored
//! samples to the newest one. A frame captured after the newest sample waits for the next
//! sample.

use arrayvec::ArrayVec;
use nalgebra::{Matrix2, Matrix3, SMatrix, SVector, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::camera::Mount;
use super::deck_model::{
    ACCEL_BIAS, FilterMatrix, FilterVector, NF, NW, NoiseVector, ProcessInput, ROTATION_FIRST,
    StructuredStep, VEL_INERTIAL, paper_covariance, paper_state, predict_markers,
};
use super::frames::{euler_rates_matrix, euler_to_r, gravity_ned, quat_to_r, skew, wrap_pi};
use super::pose::{self, MAX_INIT_DETECTIONS, PoseProblem};
use super::types::{ATT, DeckEstimate, Frame, ImuSample, MAX_DETECTIONS, MAX_MARKERS, POS, RATE};
use super::ukf::{Innovation, Ukf, UkfError, UkfParams, UkfStats};

/// Rows of the stacked measurement (21): four per marker.
pub const MZ: usize = 4 * MAX_MARKERS;
/// IMU samples kept for latency compensation (0.8 s at 200 Hz).
pub const HISTORY: usize = 160;
/// Frames waiting for an IMU sample at or after their capture time.
const PENDING: usize = 4;
/// Longest single RK4 step; longer IMU gaps are sub-stepped.
const MAX_STEP: f64 = 0.01;
/// A sample further than this from the previous one (ahead or behind) is off the time base, s:
/// longer than the history, and no estimate can be flown across it.
pub const IMU_TIME_JUMP_S: f64 = 1.0;
/// Samples off the time base in a row, each after the one before and within
/// [`IMU_TIME_JUMP_S`] of it, that are a clock that moved: the estimator restarts on them.
pub const IMU_TIME_JUMP_CONFIRM: u32 = 5;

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

#[derive(Clone, Copy, Debug)]
struct Entry {
    imu: ImuSample,
    input: ProcessInput,
    r_hi: Matrix3<f64>,
    state: Option<(FilterVector, FilterMatrix)>,
    /// How much this sample's interval is doubted (an IMU disturbance), if at all.
    doubt: Option<ImuDoubt>,
}

/// The variance a disturbed IMU may have added over one sample's interval: of the rotation the
/// gyro's error integrates to (rad²) and of the velocity the accelerometer's does ((m/s)²).
#[derive(Clone, Copy, Debug, PartialEq)]
struct ImuDoubt {
    gyro_var: f64,
    accel_var: f64,
}

/// An IMU disturbance in progress: samples refused as spikes say the sensor is not reading the
/// motion, and the samples accepted between them (each within the step gate of the last) may be
/// off by as much, all the same way (a spike under the gate from the last clean sample is
/// accepted, and becomes the reference the next are judged by). From `since` (the last sample
/// before the first refusal, itself suspect) until `IMU_QUIET_S` after the last refusal, the
/// error is modelled as a constant rate and specific-force offset of σ = half the largest step
/// refused (a spike of ±m steps by 2m), so the rotation and velocity it integrates to grow as
/// σ·t, and the covariance with them: the lights' gate widens to take the lights again.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Disturbance {
    since: f64,
    last_refusal: f64,
    sigma_gyro: f64,
    sigma_accel: f64,
    /// The σ (gyro, accelerometer) the accepted samples so far were doubted with.
    applied: (f64, f64),
}

/// An IMU disturbance ends this long after its last refused sample, s.
const IMU_QUIET_S: f64 = 0.05;

/// A fixed-capacity ring of history entries, oldest first.
#[derive(Clone, Debug)]
struct History {
    buf: Box<[Option<Entry>; HISTORY]>,
    head: usize,
    len: usize,
}

impl History {
    fn new() -> Self {
        History {
            buf: Box::new([None; HISTORY]),
            head: 0,
            len: 0,
        }
    }
    fn get(&self, i: usize) -> &Entry {
        self.buf[(self.head + i) % HISTORY]
            .as_ref()
            .expect("entry within len")
    }
    fn get_mut(&mut self, i: usize) -> &mut Entry {
        self.buf[(self.head + i) % HISTORY]
            .as_mut()
            .expect("entry within len")
    }
    fn push(&mut self, e: Entry) {
        if self.len == HISTORY {
            self.head = (self.head + 1) % HISTORY;
            self.len -= 1;
        }
        self.buf[(self.head + self.len) % HISTORY] = Some(e);
        self.len += 1;
    }
    fn last(&self) -> Option<&Entry> {
        (self.len > 0).then(|| self.get(self.len - 1))
    }
    /// Index of the last entry with `t ≤ time`.
    fn index_at(&self, time: f64) -> Option<usize> {
        (0..self.len).rev().find(|&i| self.get(i).imu.t <= time)
    }
    /// The mean gyro over `[t0, t1]`: each sample holds over the interval it is the mean of
    /// (since the previous sample); from as much of `[t0, t1]` as the history covers, `None` if
    /// it covers none of it.
    fn mean_gyro(&self, t0: f64, t1: f64) -> Option<Vector3<f64>> {
        let (mut sum, mut span) = (Vector3::zeros(), 0.0);
        for i in 1..self.len {
            let (a, b) = (self.get(i - 1).imu.t, self.get(i).imu.t);
            let overlap = b.min(t1) - a.max(t0);
            if overlap > 0.0 {
                sum += self.get(i).imu.gyro * overlap;
                span += overlap;
            }
        }
        (span > 0.0).then(|| sum / span)
    }

    fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    fn clear_states(&mut self) {
        for i in 0..self.len {
            self.get_mut(i).state = None;
        }
    }
}

#[derive(Clone, Debug)]
pub struct DeckEstimator {
    cfg: EstimatorConfig,
    markers: ArrayVec<Vector3<f64>, MAX_MARKERS>,
    mount: Mount,
    history: History,
    pending: ArrayVec<Frame, PENDING>,
    step_rejections: u32,
    disturbance: Option<Disturbance>,
    /// Samples in a row off the time base, and the newest of them.
    off_time_base: Option<(u32, f64)>,
    last_fused_capture: f64,
    /// State right after the newest fusion, so that a later frame captured before the next IMU
    /// sample starts from it.
    anchor: Option<(FilterVector, FilterMatrix)>,
    last_report: Option<FusionReport>,
    /// Tracking frames since the lock was last challenged by a fresh pose search, the most
    /// lights one of them fused, and how many challenges in a row found a better pose.
    since_challenge: u32,
    held_max: usize,
    challenger_wins: u32,
    stats: EstimatorStats,
    ukf_stats: UkfStats,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimatorConfigError {
    #[error("markers: need at least 3 and at most {MAX_MARKERS}, got {0}")]
    MarkerCount(usize),
    #[error("{0}: {1}")]
    Invalid(&'static str, String),
}

fn positive(name: &'static str, v: f64) -> Result<(), EstimatorConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(EstimatorConfigError::Invalid(
            name,
            format!("must be a positive number, got {v}"),
        ))
    }
}

const ANGLES: [bool; NF] = [
    false, false, false, true, true, true, false, false, false, false, false, false, false, false,
    false,
];

impl DeckEstimator {
    pub fn new(
        cfg: &EstimatorConfig,
        markers: &[Vector3<f64>],
        mount: Mount,
    ) -> Result<Self, EstimatorConfigError> {
        if markers.len() < 3 || markers.len() > MAX_MARKERS {
            return Err(EstimatorConfigError::MarkerCount(markers.len()));
        }
        positive("sigma_bearing", cfg.sigma_bearing)?;
        positive("sigma_bearing_rate", cfg.sigma_bearing_rate)?;
        positive("gate_chi2", cfg.gate_chi2)?;
        positive("init_sigma_velocity", cfg.init_sigma_velocity)?;
        positive("init_sigma_rate", cfg.init_sigma_rate)?;
        positive("init_cov_inflation", cfg.init_cov_inflation)?;
        positive("init_max_rms", cfg.init_max_rms)?;
        positive("init_tilt_prior_deg", cfg.init_tilt_prior_deg)?;
        positive("accel_range", cfg.accel_range)?;
        positive("gyro_range", cfg.gyro_range)?;
        positive("imu_accel_step_max", cfg.imu_accel_step_max)?;
        positive("imu_gyro_step_max", cfg.imu_gyro_step_max)?;
        for (name, q) in [("q_trans", cfg.q_trans), ("q_rot", cfg.q_rot)] {
            if !q.iter().all(|v| v.is_finite() && *v >= 0.0) {
                return Err(EstimatorConfigError::Invalid(
                    name,
                    format!("must be ≥ 0, got {q:?}"),
                ));
            }
        }
        for (name, v) in [
            ("init_sigma_accel_bias", cfg.init_sigma_accel_bias),
            ("accel_bias_walk", cfg.accel_bias_walk),
            ("sigma_gyro", cfg.sigma_gyro),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(EstimatorConfigError::Invalid(
                    name,
                    format!("must be ≥ 0, got {v}"),
                ));
            }
        }
        if let Some(r) = cfg.light_radius_m {
            positive("light_radius_m", r)?;
        }
        if !(cfg.min_light_size_fraction > 0.0 && cfg.min_light_size_fraction <= 1.0) {
            return Err(EstimatorConfigError::Invalid(
                "min_light_size_fraction",
                format!("must be in (0, 1], got {}", cfg.min_light_size_fraction),
            ));
        }
        let init_markers = cfg.init_markers.unwrap_or(markers.len());
        if init_markers < 3 || init_markers > markers.len() {
            return Err(EstimatorConfigError::Invalid(
                "init_markers",
                format!(
                    "must be between 3 and the marker count {}, got {init_markers}",
                    markers.len()
                ),
            ));
        }
        if cfg.init_min_markers < 3 || cfg.init_min_markers > init_markers {
            return Err(EstimatorConfigError::Invalid(
                "init_min_markers",
                format!(
                    "must be between 3 and the initialisation pattern's marker count \
                     {init_markers}, got {}",
                    cfg.init_min_markers
                ),
            ));
        }
        let w = super::ukf::Weights::new(&cfg.ukf, NF + NW);
        if !(w.gamma.is_finite() && w.gamma > 0.0) {
            return Err(EstimatorConfigError::Invalid(
                "ukf",
                "alpha/kappa give L + λ ≤ 0".into(),
            ));
        }
        Ok(DeckEstimator {
            cfg: cfg.clone(),
            markers: markers.iter().copied().collect(),
            mount,
            history: History::new(),
            pending: ArrayVec::new(),
            step_rejections: 0,
            disturbance: None,
            off_time_base: None,
            last_fused_capture: f64::NEG_INFINITY,
            anchor: None,
            last_report: None,
            since_challenge: 0,
            held_max: 0,
            challenger_wins: 0,
            stats: EstimatorStats::default(),
            ukf_stats: UkfStats::default(),
        })
    }

    pub fn stats(&self) -> &EstimatorStats {
        &self.stats
    }
    pub fn ukf_stats(&self) -> UkfStats {
        self.ukf_stats
    }
    pub fn is_initialised(&self) -> bool {
        self.history.last().is_some_and(|e| e.state.is_some())
    }
    pub fn last_fusion(&self) -> Option<FusionReport> {
        self.last_report
    }
    /// Capture time of the newest fused frame.
    pub fn last_fused_capture(&self) -> Option<f64> {
        self.last_fused_capture
            .is_finite()
            .then_some(self.last_fused_capture)
    }
    pub fn markers(&self) -> &[Vector3<f64>] {
        &self.markers
    }
    pub fn mount(&self) -> &Mount {
        &self.mount
    }

    /// Newest IMU sample accepted.
    pub fn last_imu(&self) -> Option<&ImuSample> {
        self.history.last().map(|e| &e.imu)
    }

    /// The estimate at the newest IMU sample: the paper's state (1), its `ṙ` formed with that
    /// sample's gyro.
    pub fn estimate(&self) -> Option<DeckEstimate> {
        let e = self.history.last()?;
        let (x, p) = e.state.as_ref()?;
        let omega = &e.imu.gyro;
        Some(DeckEstimate {
            t: e.imu.t,
            x: paper_state(x, omega),
            p: paper_covariance(x, p, omega, self.cfg.sigma_gyro),
        })
    }

    /// The filter's own state and covariance at the newest IMU sample (`deck_model` layout).
    pub fn filter_estimate(&self) -> Option<(f64, FilterVector, FilterMatrix)> {
        let e = self.history.last()?;
        let (x, p) = e.state?;
        Some((e.imu.t, x, p))
    }

    /// The estimated accelerometer bias and its σ, body axes, m/s².
    pub fn accel_bias(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let (_, x, p) = self.filter_estimate()?;
        let b = x.fixed_rows::<3>(ACCEL_BIAS).into_owned();
        let s = Vector3::from_fn(|i, _| p[(ACCEL_BIAS + i, ACCEL_BIAS + i)].max(0.0).sqrt());
        Some((b, s))
    }

    /// Drops the estimate; the next usable frame initialises again.
    pub fn reset(&mut self) {
        self.history.clear_states();
        self.pending.clear();
        self.last_fused_capture = f64::NEG_INFINITY;
        self.anchor = None;
        self.last_report = None;
        self.since_challenge = 0;
        self.held_max = 0;
        self.challenger_wins = 0;
        self.stats.resets += 1;
    }

    fn absorb(&mut self, f: &mut Ukf<NF>) {
        let s = std::mem::take(&mut f.stats);
        self.ukf_stats.predictions += s.predictions;
        self.ukf_stats.updates += s.updates;
        self.ukf_stats.cholesky_failures += s.cholesky_failures;
        self.ukf_stats.covariance_repairs += s.covariance_repairs;
    }

    fn noise_variance(&self, dt: f64) -> SVector<f64, NW> {
        // White noise of density q held over dt has variance q/dt.
        let q = &self.cfg;
        SVector::<f64, NW>::from_column_slice(&[
            q.q_trans[0] / dt,
            q.q_trans[1] / dt,
            q.q_trans[2] / dt,
            q.q_rot[0] / dt,
            q.q_rot[1] / dt,
            q.q_rot[2] / dt,
        ])
    }

    /// Propagates `filter` over `dt` with the input `u` (a sample: the mean over the interval),
    /// sub-stepping long gaps; the bias walk is additive noise on its own states.
    fn propagate(
        &self,
        filter: &mut Ukf<NF>,
        u: &ProcessInput,
        r_hi: &Matrix3<f64>,
        dt: f64,
    ) -> Result<(), UkfError> {
        if dt <= 0.0 {
            return Ok(());
        }
        let n = (dt / MAX_STEP).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        let q = self.noise_variance(h);
        for _ in 0..n {
            let mut step = StructuredStep::new(u, u, r_hi, h);
            filter.predict(&q, |x, w| {
                step.step(x, &NoiseVector::from_column_slice(w.as_slice()))
            })?;
            let walk = self.cfg.accel_bias_walk.powi(2) * h;
            for i in ACCEL_BIAS..ACCEL_BIAS + 3 {
                filter.p[(i, i)] += walk;
            }
        }
        Ok(())
    }

    /// Takes one IMU sample: validates it, propagates the estimate, fuses frames now due.
    pub fn on_imu(&mut self, s: &ImuSample) -> Result<(), ImuRejection> {
        if !s.is_finite() {
            self.stats.imu_rejected_nonfinite += 1;
            return Err(ImuRejection::NonFinite);
        }
        if s.specific_force.norm() > self.cfg.accel_range || s.gyro.norm() > self.cfg.gyro_range {
            self.stats.imu_rejected_range += 1;
            return Err(ImuRejection::OutOfRange);
        }
        let mut prev = self.history.last().copied();
        if let Some(p) = &prev
            && (s.t - p.imu.t).abs() > IMU_TIME_JUMP_S
        {
            let run = match self.off_time_base {
                Some((n, last)) if s.t > last && s.t - last <= IMU_TIME_JUMP_S => n + 1,
                _ => 1,
            };
            if run < IMU_TIME_JUMP_CONFIRM {
                self.off_time_base = Some((run, s.t));
                self.stats.imu_rejected_time_jump += 1;
                return Err(ImuRejection::TimeJump);
            }
            // The clock moved (an autopilot reboot, a clock step): nothing can be carried over.
            self.off_time_base = None;
            self.stats.imu_time_jumps += 1;
            self.reset();
            self.history.clear();
            self.disturbance = None;
            prev = None;
        }
        self.off_time_base = None;
        if let Some(p) = &prev
            && s.t <= p.imu.t
        {
            self.stats.imu_rejected_order += 1;
            return Err(ImuRejection::OutOfOrder);
        }
        if let Some(p) = &prev {
            let df = (s.specific_force - p.imu.specific_force).amax();
            let dw = (s.gyro - p.imu.gyro).amax();
            let spike = df > self.cfg.imu_accel_step_max || dw > self.cfg.imu_gyro_step_max;
            if spike && self.step_rejections < self.cfg.imu_step_rejections_max {
                self.step_rejections += 1;
                self.stats.imu_rejected_step += 1;
                // One that ended (quiet for `IMU_QUIET_S`, with no sample accepted to close it)
                // is not carried on: a new one starts here.
                if self
                    .disturbance
                    .is_some_and(|d| s.t - d.last_refusal > IMU_QUIET_S)
                {
                    self.disturbance = None;
                }
                let d = self.disturbance.get_or_insert(Disturbance {
                    since: p.imu.t,
                    last_refusal: s.t,
                    sigma_gyro: 0.0,
                    sigma_accel: 0.0,
                    applied: (0.0, 0.0),
                });
                d.last_refusal = s.t;
                d.sigma_gyro = d.sigma_gyro.max(0.5 * dw);
                d.sigma_accel = d.sigma_accel.max(0.5 * df);
                return Err(ImuRejection::Spike);
            }
        }
        self.step_rejections = 0;
        self.stats.imu_accepted += 1;
        if self
            .disturbance
            .is_some_and(|d| s.t - d.last_refusal > IMU_QUIET_S)
        {
            self.disturbance = None;
        }
        let doubt = match (&mut self.disturbance, &prev) {
            (Some(d), Some(p)) => {
                self.stats.imu_doubted += 1;
                // (σ·T₁)² − (σ₀·T₀)²: a constant offset's integral grown over this interval, σ₀
                // the σ the intervals before were doubted with (a larger spike refused since
                // raises the whole disturbance's σ, so the total is always σ·T).
                let (t0, t1) = ((p.imu.t - d.since).max(0.0), s.t - d.since);
                let (g0, a0) = d.applied;
                d.applied = (d.sigma_gyro, d.sigma_accel);
                Some(ImuDoubt {
                    gyro_var: (d.sigma_gyro * t1).powi(2) - (g0 * t0).powi(2),
                    accel_var: (d.sigma_accel * t1).powi(2) - (a0 * t0).powi(2),
                })
            }
            _ => None,
        };
        let r_ih = quat_to_r(&s.attitude);
        let r_hi = r_ih.transpose();
        // The sample's specific force and rate are means over the interval it closes; so is the
        // gravity it is flown with (between the attitudes at the interval's two ends).
        let g_body = match &prev {
            Some(p) => (p.r_hi + r_hi) * (0.5 * gravity_ned()),
            None => r_hi * gravity_ned(),
        };
        let input = ProcessInput {
            f: s.specific_force,
            omega: s.gyro,
            g_body,
        };
        let mut entry = Entry {
            imu: *s,
            input,
            r_hi,
            state: None,
            doubt,
        };
        let mut failed = false;
        if let Some(p) = &prev
            && let Some((x, cov)) = p.state
        {
            let mut f = Ukf::new(x, cov, self.cfg.ukf, ANGLES).with_factor_order(ROTATION_FIRST);
            let ok = self
                .propagate(&mut f, &input, &p.r_hi, s.t - p.imu.t)
                .is_ok();
            self.absorb(&mut f);
            if let Some(d) = &doubt {
                add_doubt(&mut f.p, &f.x, d, 1.0);
            }
            if ok {
                entry.state = Some((f.x, f.p));
            } else {
                failed = true;
            }
        }
        self.history.push(entry);
        if failed {
            self.stats.filter_errors += 1;
            self.reset();
        }
        self.fuse_pending();
        Ok(())
    }

    /// Takes one frame of detections (fused at its capture time once an IMU sample covers it).
    pub fn on_frame(&mut self, frame: &Frame) {
        self.stats.frames_received += 1;
        if !frame.t_capture.is_finite() {
            self.stats.frames_rejected_nonfinite_time += 1;
            return;
        }
        if frame.t_capture <= self.last_fused_capture {
            self.stats.frames_rejected_order += 1;
            return;
        }
        if self.pending.is_full() {
            self.pending.remove(0);
            self.stats.frames_dropped_pending += 1;
        }
        // Keep pending frames in capture order.
        let pos = self
            .pending
            .iter()
            .position(|f| f.t_capture > frame.t_capture)
            .unwrap_or(self.pending.len());
        self.pending.insert(pos, frame.clone());
        self.fuse_pending();
    }

    fn fuse_pending(&mut self) {
        let Some(newest) = self.history.last().map(|e| e.imu.t) else {
            return;
        };
        while let Some(f) = self.pending.first() {
            if f.t_capture > newest {
                break;
            }
            let f = self.pending.remove(0);
            self.fuse(&f);
        }
    }

    fn fuse(&mut self, frame: &Frame) {
        let Some(k) = self.history.index_at(frame.t_capture) else {
            self.stats.frames_rejected_too_old += 1;
            return;
        };
        if frame.t_capture <= self.last_fused_capture {
            self.stats.frames_rejected_order += 1;
            return;
        }
        let entry = *self.history.get(k);
        let next = (k + 1 < self.history.len).then(|| *self.history.get(k + 1));
        // The input over the interval the capture falls in: the next sample's (with none, the
        // capture is at the newest sample and nothing is propagated).
        let (u_c, s_c) = match &next {
            Some(n) => (
                n.input,
                (frame.t_capture - entry.imu.t) / (n.imu.t - entry.imu.t),
            ),
            None => (entry.input, 0.0),
        };
        // Start from the sample before the capture, or from the previous fusion if that is later.
        let start = match (&self.anchor, entry.state) {
            (Some((x, p)), _) if self.last_fused_capture > entry.imu.t => {
                Some((*x, *p, self.last_fused_capture))
            }
            (_, Some((x, p))) => Some((x, p, entry.imu.t)),
            _ => None,
        };
        let smallest = start
            .as_ref()
            .and_then(|(x, p, _)| self.smallest_light_rad(x, p));
        let mut dets: ArrayVec<(f64, f64, Option<[f64; 2]>), MAX_DETECTIONS> = ArrayVec::new();
        for d in &frame.detections {
            if !(d.is_finite() && d.azimuth.abs() < 1.5 && d.depression.abs() < 1.5) {
                self.stats.detections_nonfinite += 1;
            } else if d.size_rad.zip(smallest).is_some_and(|(s, min)| s < min) {
                self.stats.detections_too_small += 1;
            } else {
                dets.push((d.azimuth, d.depression, d.rate));
            }
        }
        // The tracker's rates are means over the frame interval: so is the body rate they are
        // predicted with (the instantaneous one would see a half-interval lag as a velocity).
        let omega_rates = frame
            .rate_interval
            .filter(|dt| dt.is_finite() && *dt > 0.0)
            .and_then(|dt| {
                self.history
                    .mean_gyro(frame.t_capture - dt, frame.t_capture)
            })
            .unwrap_or(u_c.omega);
        // The nearer sample's attitude: the pose search only needs it for its seeds.
        let r_ih_frame = match &next {
            Some(n) if s_c > 0.5 => n.r_hi.transpose(),
            _ => entry.r_hi.transpose(),
        };
        // A lock that fused fewer lights than the pattern has in every one of the last
        // `CHALLENGE_EVERY` frames is challenged: three lights that persist (ship lights moving
        // with the deck) can hold a wrong pose that no fusion contradicts, while the landing
        // lights stand unexplained elsewhere in the frame; and a lock knocked off by an IMU
        // spike fuses nothing at all, its gate too narrow for the lights it now mispredicts. A
        // fresh search that finds a pose within the noise explaining more lights, which the
        // lock cannot be ([`contradicts_lock`]), in `CHALLENGE_WINS` challenges in a row (a
        // coincidence of clutter does not persist) replaces it: an initialisation afresh.
        let mut start = start;
        if let Some((x, p, _)) = &start {
            self.since_challenge += 1;
            if self.since_challenge >= CHALLENGE_EVERY {
                let held = self.held_max;
                self.since_challenge = 0;
                self.held_max = 0;
                let mut won = false;
                // The search matches pattern lights only: a lock holding as many cannot lose.
                let pattern = self.cfg.init_markers.unwrap_or(self.markers.len());
                if held < pattern {
                    self.stats.lock_challenges += 1;
                    if let Ok(sol) = self.search_pose(&dets, &r_ih_frame)
                        && sol.matched > held
                    {
                        won = contradicts_lock(&sol, x, p);
                    }
                }
                self.challenger_wins = if won { self.challenger_wins + 1 } else { 0 };
                if self.challenger_wins >= CHALLENGE_WINS {
                    self.challenger_wins = 0;
                    self.stats.relocks += 1;
                    start = None;
                }
            }
        }
        let result = match start {
            Some((x, p, t0)) => {
                let mut f = Ukf::new(x, p, self.cfg.ukf, ANGLES).with_factor_order(ROTATION_FIRST);
                let dt = frame.t_capture - t0;
                let r = match self.propagate(&mut f, &u_c, &entry.r_hi, dt) {
                    Ok(()) => {
                        // The part of the next sample's doubt that falls before the capture.
                        if let Some(n) = &next
                            && let Some(d) = &n.doubt
                        {
                            add_doubt(&mut f.p, &f.x, d, dt / (n.imu.t - entry.imu.t));
                        }
                        self.update(&mut f, &omega_rates, &dets, frame.t_capture)
                            .map(|fused| (f, fused))
                    }
                    Err(e) => Err(e),
                };
                self.absorb(&mut f);
                r
            }
            None => {
                self.since_challenge = 0;
                self.held_max = 0;
                match self.initialise(&dets, &r_ih_frame) {
                    Some(f) => Ok((f, true)),
                    None => return,
                }
            }
        };
        let (mut f, fused) = match result {
            Ok(v) => v,
            Err(_) => {
                self.stats.filter_errors += 1;
                return;
            }
        };
        if !fused {
            self.stats.frames_without_match += 1;
            return;
        }
        self.anchor = Some((f.x, f.p));
        // Carry the update forward through the stored samples.
        let mut t_prev = frame.t_capture;
        let mut r_prev = entry.r_hi;
        for i in k + 1..self.history.len {
            let e = *self.history.get(i);
            let ok = self
                .propagate(&mut f, &e.input, &r_prev, e.imu.t - t_prev)
                .is_ok();
            self.absorb(&mut f);
            if let Some(d) = &e.doubt {
                // The whole interval, or (the first, split by the capture) its part after it.
                let prev_t = self.history.get(i - 1).imu.t;
                add_doubt(&mut f.p, &f.x, d, (e.imu.t - t_prev) / (e.imu.t - prev_t));
            }
            if !ok {
                self.stats.filter_errors += 1;
                return;
            }
            self.history.get_mut(i).state = Some((f.x, f.p));
            t_prev = e.imu.t;
            r_prev = e.r_hi;
        }
        if k + 1 == self.history.len {
            // The capture time is the newest sample's.
            self.history.get_mut(k).state = Some((f.x, f.p));
        }
        self.last_fused_capture = frame.t_capture;
        self.stats.frames_fused += 1;
    }

    /// The smallest half-maximum radius a deck light's blob can have now, rad, from
    /// `light_radius_m` (none without it): `min_light_size_fraction · R/ρ`, `ρ` the farthest a
    /// light can be (the range to the deck origin, the layout's extent, the camera's lever arm
    /// and 3σ of the position).
    fn smallest_light_rad(&self, x: &FilterVector, p: &FilterMatrix) -> Option<f64> {
        let radius = self.cfg.light_radius_m?;
        let extent = self.markers.iter().map(|b| b.norm()).fold(0.0, f64::max);
        let sigma = p.fixed_view::<3, 3>(POS, POS).trace().max(0.0).sqrt();
        let range = x.fixed_rows::<3>(POS).norm() + extent + self.mount.s_c.norm() + 3.0 * sigma;
        (range.is_finite() && range > 0.0)
            .then(|| self.cfg.min_light_size_fraction * radius / range)
    }

    /// The pose of one frame's detections from the pose search, if it is unambiguous, within
    /// the bearings' noise and the configured limit, with `init_min_markers` lights at least;
    /// else why not (`NoPose::NoFit` for a fit outside those limits).
    fn search_pose(
        &self,
        dets: &[(f64, f64, Option<[f64; 2]>)],
        r_ih: &Matrix3<f64>,
    ) -> Result<pose::PoseSolution, pose::NoPose> {
        // The pose search takes at most MAX_INIT_DETECTIONS lights: those tracked from the
        // previous frame (with rates) first, as clutter rarely persists from frame to frame.
        let bearings: ArrayVec<(f64, f64), MAX_INIT_DETECTIONS> = dets
            .iter()
            .filter(|d| d.2.is_some())
            .chain(dets.iter().filter(|d| d.2.is_none()))
            .take(MAX_INIT_DETECTIONS)
            .map(|d| (d.0, d.1))
            .collect();
        let pattern = self.cfg.init_markers.unwrap_or(self.markers.len());
        let (pattern, layout) = self.markers.split_at(pattern);
        let prob = PoseProblem {
            markers: pattern,
            layout_markers: layout,
            bearings: &bearings,
            mount: &self.mount,
            r_ih,
            sigma_bearing: self.cfg.sigma_bearing,
            sigma_tilt_prior: self.cfg.init_tilt_prior_deg.to_radians(),
            miss_cost: self.cfg.gate_chi2,
        };
        let sol = pose::solve(&prob, self.cfg.init_min_markers)?;
        // The fit must be within the configured limit and the bearings' own noise (the same
        // test as a fusion's: clutter lights in a pattern-like shape fit only loosely).
        if sol.rms > self.cfg.init_max_rms
            || (sol.rms / self.cfg.sigma_bearing).powi(2) > POSTERIOR_FIT_MAX
            || sol.matched < self.cfg.init_min_markers
        {
            return Err(pose::NoPose::NoFit);
        }
        Ok(sol)
    }

    fn initialise(
        &mut self,
        dets: &[(f64, f64, Option<[f64; 2]>)],
        r_ih: &Matrix3<f64>,
    ) -> Option<Ukf<NF>> {
        if dets.len() < self.cfg.init_min_markers {
            return None;
        }
        self.stats.init_attempts += 1;
        let sol = match self.search_pose(dets, r_ih) {
            Ok(s) => s,
            Err(pose::NoPose::Ambiguous) => {
                self.stats.init_ambiguous += 1;
                return None;
            }
            Err(_) => {
                self.stats.init_no_fit += 1;
                return None;
            }
        };
        let mut x = FilterVector::zeros();
        let mut p = FilterMatrix::zeros();
        sol.write_state(&mut x, &mut p);
        for i in 0..6 {
            for j in 0..6 {
                p[(i, j)] *= self.cfg.init_cov_inflation;
            }
        }
        // A hovering vehicle over a deck at rest: v = 0 (whatever the body rate), unknown bias.
        for i in 0..3 {
            p[(VEL_INERTIAL + i, VEL_INERTIAL + i)] = self.cfg.init_sigma_velocity.powi(2);
            p[(RATE + i, RATE + i)] = self.cfg.init_sigma_rate.powi(2);
            p[(ACCEL_BIAS + i, ACCEL_BIAS + i)] = self.cfg.init_sigma_accel_bias.powi(2);
        }
        self.stats.initialisations += 1;
        Some(Ukf::new(x, p, self.cfg.ukf, ANGLES).with_factor_order(ROTATION_FIRST))
    }

    /// Predicts all marker measurements (the rates with the body rate `omega`), associates
    /// detections, fuses the matched rows. Returns whether anything was fused.
    fn update(
        &mut self,
        f: &mut Ukf<NF>,
        omega: &Vector3<f64>,
        dets: &[(f64, f64, Option<[f64; 2]>)],
        t: f64,
    ) -> Result<bool, UkfError> {
        let nm = self.markers.len();
        if dets.is_empty() {
            return Ok(false);
        }
        let markers = self.markers.clone();
        let (s_c, r_ch, omega) = (self.mount.s_c, self.mount.r_ch, *omega);
        let inn: Innovation<NF, MZ> =
            f.predict_measurement(4 * nm, |x, out: &mut SVector<f64, MZ>| {
                predict_markers(x, &omega, &markers, &s_c, &r_ch, out.as_mut_slice());
            })?;
        let r_b = self.cfg.sigma_bearing.powi(2);
        // Squared Mahalanobis distances of each detection's bearings to each marker.
        let mut d2 = [[f64::INFINITY; MAX_DETECTIONS]; MAX_MARKERS];
        for (i, row) in d2.iter_mut().enumerate().take(nm) {
            let Some(s_inv) = pair_s_inv(&inn, 4 * i, r_b) else {
                continue;
            };
            for (j, d) in dets.iter().enumerate() {
                let nu = Vector2::new(d.0 - inn.z_hat[4 * i], d.1 - inn.z_hat[4 * i + 1]);
                let v = (nu.transpose() * s_inv * nu)[0];
                if v <= self.cfg.gate_chi2 {
                    row[j] = v;
                }
            }
        }
        let assignment = associate(&d2, nm, dets.len(), self.cfg.gate_chi2);
        // Each matched light's rates are gated on their own: a tracker pairing a light with a
        // clutter light of the previous frame (the light itself dropped there) gives a rate far
        // off, which would be fused beside a good bearing.
        let r_r = self.cfg.sigma_bearing_rate.powi(2);
        let mut rates_ok = [true; MAX_MARKERS];
        for (i, a) in assignment.iter().enumerate().take(nm) {
            let Some(rate) = a.and_then(|j| dets[j].2) else {
                continue;
            };
            let k = 4 * i + 2;
            let nu = Vector2::new(rate[0] - inn.z_hat[k], rate[1] - inn.z_hat[k + 1]);
            let ok = pair_s_inv(&inn, k, r_r)
                .is_some_and(|s_inv| (nu.transpose() * s_inv * nu)[0] <= self.cfg.gate_chi2);
            if !ok {
                rates_ok[i] = false;
                self.stats.rates_rejected += 1;
            }
        }
        let matched_all = assignment.iter().take(nm).filter(|a| a.is_some()).count();
        self.stats.detections_associated += matched_all as u64;
        self.stats.detections_unassociated += (dets.len() - matched_all) as u64;
        if matched_all == 0 {
            return Ok(false);
        }
        // The whole layout's consistency: the matched lights must be explained by one pose
        // within their noise, judged at the posterior (the prior's gates can be wide enough for
        // clutter to fit one light each). Failing that, each light is left out in turn (bounded:
        // at most 1 + MAX_MARKERS corrections); with nothing consistent the frame is rejected.
        let prior = *f;
        let mut tries = 0;
        let mut fused = None;
        for leave_out in std::iter::once(None).chain((0..nm).map(Some)) {
            if let Some(i) = leave_out
                && (assignment[i].is_none() || matched_all <= LAYOUT_CHECK_MIN_MARKERS)
            {
                continue;
            }
            let (rows, z, r, matched) = self.rows_of(&assignment, &rates_ok, leave_out, dets, nm);
            if matched == 0 {
                continue;
            }
            *f = prior;
            tries += 1;
            let sel = inn.select(&rows)?;
            let c = f.correct(&sel, &z, &r)?;
            if matched < LAYOUT_CHECK_MIN_MARKERS
                || self.posterior_fits(f, &omega, &assignment, leave_out, dets, nm)
            {
                fused = Some((c, matched));
                break;
            }
        }
        let Some((c, matched)) = fused else {
            *f = prior;
            self.stats.frames_rejected_layout += 1;
            return Ok(false);
        };
        if tries > 1 {
            self.stats.associations_pruned += 1;
        }
        self.held_max = self.held_max.max(matched);
        self.last_report = Some(FusionReport {
            initialisation: self.stats.initialisations,
            t_capture: t,
            markers: matched,
            rows: c.m,
            nis: c.nis,
        });
        Ok(true)
    }

    /// The measurement rows of an assignment (bearings, and the rates when used), without
    /// marker `leave_out`: row indices into the predicted measurement, values, variances, and
    /// the markers matched.
    fn rows_of(
        &self,
        assignment: &[Option<usize>; MAX_MARKERS],
        rates_ok: &[bool; MAX_MARKERS],
        leave_out: Option<usize>,
        dets: &[(f64, f64, Option<[f64; 2]>)],
        nm: usize,
    ) -> (
        ArrayVec<usize, MZ>,
        SVector<f64, MZ>,
        SVector<f64, MZ>,
        usize,
    ) {
        let r_b = self.cfg.sigma_bearing.powi(2);
        let r_r = self.cfg.sigma_bearing_rate.powi(2);
        let mut rows: ArrayVec<usize, MZ> = ArrayVec::new();
        let mut z = SVector::<f64, MZ>::zeros();
        let mut r = SVector::<f64, MZ>::zeros();
        let mut matched = 0;
        for (i, a) in assignment.iter().enumerate().take(nm) {
            let Some(j) = *a else { continue };
            if leave_out == Some(i) {
                continue;
            }
            matched += 1;
            let d = &dets[j];
            for (k, (val, var)) in [(d.0, r_b), (d.1, r_b)].into_iter().enumerate() {
                z[rows.len()] = val;
                r[rows.len()] = var;
                rows.push(4 * i + k);
            }
            if let (true, true, Some(rate)) = (self.cfg.use_bearing_rates, rates_ok[i], d.2) {
                for (k, val) in rate.into_iter().enumerate() {
                    z[rows.len()] = val;
                    r[rows.len()] = r_r;
                    rows.push(4 * i + 2 + k);
                }
            }
        }
        (rows, z, r, matched)
    }

    /// Whether the posterior state explains the fused lights' bearings within their noise: the
    /// mean squared normalised residual at most `POSTERIOR_FIT_MAX`.
    fn posterior_fits(
        &self,
        f: &Ukf<NF>,
        omega: &Vector3<f64>,
        assignment: &[Option<usize>; MAX_MARKERS],
        leave_out: Option<usize>,
        dets: &[(f64, f64, Option<[f64; 2]>)],
        nm: usize,
    ) -> bool {
        let mut out = [0.0; MZ];
        predict_markers(
            &f.x,
            omega,
            &self.markers,
            &self.mount.s_c,
            &self.mount.r_ch,
            &mut out[..4 * nm],
        );
        let (mut ss, mut n) = (0.0, 0usize);
        for (i, a) in assignment.iter().enumerate().take(nm) {
            let Some(j) = *a else { continue };
            if leave_out == Some(i) {
                continue;
            }
            let d = &dets[j];
            ss += (wrap_pi(d.0 - out[4 * i]).powi(2) + wrap_pi(d.1 - out[4 * i + 1]).powi(2))
                / self.cfg.sigma_bearing.powi(2);
            n += 2;
        }
        n > 0 && ss / n as f64 <= POSTERIOR_FIT_MAX
    }
}

/// Why an IMU sample was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ImuRejection {
    #[error("non-finite value")]
    NonFinite,
    #[error("beyond the sensor's plausible range")]
    OutOfRange,
    #[error("timestamp not after the previous sample")]
    OutOfOrder,
    #[error("a step from the previous sample beyond the spike gate")]
    Spike,
    #[error("timestamp more than {IMU_TIME_JUMP_S} s from the previous sample's")]
    TimeJump,
}

/// The inverse of the innovation covariance of rows `k`, `k + 1` (a light's bearing pair or its
/// rate pair), each with measurement variance `var`, if it is invertible.
fn pair_s_inv(inn: &Innovation<NF, MZ>, k: usize, var: f64) -> Option<Matrix2<f64>> {
    Matrix2::new(
        inn.s[(k, k)] + var,
        inn.s[(k, k + 1)],
        inn.s[(k + 1, k)],
        inn.s[(k + 1, k + 1)] + var,
    )
    .try_inverse()
}

/// Tracking frames between challenges of a lock held by fewer lights than the pattern has, and
/// the challenges in a row a better pose must win to replace it.
const CHALLENGE_EVERY: u32 = 10;
const CHALLENGE_WINS: u32 = 3;
/// Fewest lights whose fit at the posterior is tested (fewer, any pose fits them).
const LAYOUT_CHECK_MIN_MARKERS: usize = 4;
/// Largest mean squared normalised bearing residual at the posterior for a consistent
/// association: about 3σ RMS per bearing (a wrong light is off by the gate's width, 4σ and more,
/// and the pose cannot follow it without pulling the others off).
const POSTERIOR_FIT_MAX: f64 = 9.0;

/// Adds `fraction` of a sample interval's doubt to the covariance `p` at the state `x`: a rate
/// error `δω` moves `r` by `r × δω`, `Θ` by `−E·R_hdᵀ·δω` ((13)) and `v` by `v × δω` per unit
/// time, and a specific-force error moves `v` by `−δf` ((11)); each is added with the variance
/// the disturbance grew by over the interval.
fn add_doubt(p: &mut FilterMatrix, x: &FilterVector, d: &ImuDoubt, fraction: f64) {
    if !(fraction.is_finite() && fraction > 0.0) {
        return;
    }
    let r = x.fixed_rows::<3>(POS).into_owned();
    let v = x.fixed_rows::<3>(VEL_INERTIAL).into_owned();
    let (phi, theta, psi) = (x[ATT], x[ATT + 1], x[ATT + 2]);
    let mut g = SMatrix::<f64, NF, 3>::zeros();
    g.fixed_view_mut::<3, 3>(POS, 0).copy_from(&skew(&r));
    g.fixed_view_mut::<3, 3>(ATT, 0)
        .copy_from(&-(euler_rates_matrix(phi, theta) * euler_to_r(phi, theta, psi).transpose()));
    g.fixed_view_mut::<3, 3>(VEL_INERTIAL, 0)
        .copy_from(&skew(&v));
    *p += g * g.transpose() * (d.gyro_var * fraction);
    for i in 0..3 {
        p[(VEL_INERTIAL + i, VEL_INERTIAL + i)] += d.accel_var * fraction;
    }
}

/// χ² (6 dof) beyond which a solved pose and a lock's pose are not one pose: 99.9 %.
const LOCK_CONTRADICTED_CHI2: f64 = 22.46;

/// Whether the challenger `sol` and the lock `(x, p)` cannot be the same pose: far apart in
/// space (10 % of the range, or 0.35 rad of heading: a wrong light pattern) or, closer, outside
/// their joint uncertainty (the squared Mahalanobis distance of `[r, Θ]` over the lock's
/// covariance plus the solve's beyond [`LOCK_CONTRADICTED_CHI2`]). The second catches a lock
/// knocked off in attitude alone (an IMU spike tilts it by a few degrees, which moves no light
/// by 10 % of the range, yet puts every light outside the association gate).
fn contradicts_lock(sol: &pose::PoseSolution, x: &FilterVector, p: &FilterMatrix) -> bool {
    let r = x.fixed_rows::<3>(POS).into_owned();
    if (sol.r - r).norm() > 0.1 * r.norm().max(1e-3)
        || wrap_pi(sol.euler.z - x[ATT + 2]).abs() > 0.35
    {
        return true;
    }
    let mut d = SVector::<f64, 6>::zeros();
    d.fixed_rows_mut::<3>(0).copy_from(&(sol.r - r));
    for i in 0..3 {
        d[3 + i] = wrap_pi(sol.euler[i] - x[ATT + i]);
    }
    let s = p.fixed_view::<6, 6>(POS, POS) + sol.cov;
    s.cholesky()
        .is_some_and(|c| d.dot(&c.solve(&d)) > LOCK_CONTRADICTED_CHI2)
}

/// Global nearest-neighbour assignment of detections to markers: each marker takes at most one
/// gated detection and each detection at most one marker; the assignment with the most matches
/// and then the smallest total distance wins (an unmatched marker costs the gate).
pub fn associate(
    d2: &[[f64; MAX_DETECTIONS]; MAX_MARKERS],
    nm: usize,
    nd: usize,
    gate: f64,
) -> [Option<usize>; MAX_MARKERS] {
    // Candidates per marker, nearest first, at most 4.
    let mut cands = [[usize::MAX; 4]; MAX_MARKERS];
    for i in 0..nm {
        let mut list: ArrayVec<(f64, usize), MAX_DETECTIONS> = (0..nd)
            .filter(|&j| d2[i][j].is_finite())
            .map(|j| (d2[i][j], j))
            .collect();
        list.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (k, c) in list.iter().take(4).enumerate() {
            cands[i][k] = c.1;
        }
    }
    let mut best = ([None; MAX_MARKERS], f64::INFINITY);
    let mut cur = [None; MAX_MARKERS];
    let mut used = [false; MAX_DETECTIONS];
    #[allow(clippy::too_many_arguments)]
    fn dfs(
        i: usize,
        nm: usize,
        cost: f64,
        d2: &[[f64; MAX_DETECTIONS]; MAX_MARKERS],
        cands: &[[usize; 4]; MAX_MARKERS],
        gate: f64,
        cur: &mut [Option<usize>; MAX_MARKERS],
        used: &mut [bool; MAX_DETECTIONS],
        best: &mut ([Option<usize>; MAX_MARKERS], f64),
    ) {
        if cost >= best.1 {
            return;
        }
        if i == nm {
            *best = (*cur, cost);
            return;
        }
        for &j in cands[i].iter().filter(|&&j| j != usize::MAX) {
            if !used[j] {
                used[j] = true;
                cur[i] = Some(j);
                dfs(i + 1, nm, cost + d2[i][j], d2, cands, gate, cur, used, best);
                used[j] = false;
                cur[i] = None;
            }
        }
        dfs(i + 1, nm, cost + gate, d2, cands, gate, cur, used, best);
    }
    dfs(0, nm, 0.0, d2, &cands, gate, &mut cur, &mut used, &mut best);
    best.0
}
