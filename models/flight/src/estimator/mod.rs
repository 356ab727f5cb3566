//! The deck estimator: the UKF of (20)–(21) driven by IMU samples, fed by unlabelled detections
//! that it associates to the known markers, initialised by a pose solve, with latency
//! compensation from a short history of states and IMU samples. The filter runs on the 15 states
//! of [`deck_model`](crate::deck_model) (the paper's 12 with the inertial relative velocity for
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

mod association;
mod config;
mod fusion;
mod history;

use arrayvec::ArrayVec;
use nalgebra::{Matrix3, SVector, Vector3};

use crate::camera::Mount;
use crate::deck_model::{
    ACCEL_BIAS, FilterMatrix, FilterVector, NF, NW, NoiseVector, ProcessInput, ROTATION_FIRST,
    StructuredStep, paper_covariance, paper_state,
};
use crate::frames::{gravity_ned, quat_to_r};
use crate::types::{DeckEstimate, Frame, ImuSample, MAX_MARKERS};
use crate::ukf::{Ukf, UkfError, UkfStats};

pub use association::associate;
use config::positive;
pub use config::{EstimatorConfig, EstimatorConfigError, EstimatorStats, FusionReport};
pub use history::HISTORY;
use history::{Disturbance, Entry, History, IMU_QUIET_S, ImuDoubt, add_doubt};

/// Rows of the stacked measurement (21): four per marker.
pub const MZ: usize = 4 * MAX_MARKERS;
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
        let w = crate::ukf::Weights::new(&cfg.ukf, NF + NW);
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
