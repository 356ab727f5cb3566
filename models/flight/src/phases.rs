//! Flight phases and the guidance component: idle → tracking → approach → touchdown → landed, with
//! abort (lost track, inconsistent estimate, operator) and retries of the approach.
//!
//! Only a *trusted* estimate is flown: converged, with fresh vision, its position σ within bounds,
//! a deck no more tilted than a deck can be (`max_deck_tilt_deg`: a lock on a wrong association can
//! be consistent with itself, but not with gravity), and a full window of fusions since the
//! estimator last started that passed the NIS test ([`NisMonitor::proven`]). An implausible
//! estimate is dropped wherever it appears. An abort leaves the estimate it had unless that estimate is trusted
//! (an operator's abort of a healthy approach): after a failed check, a lost track or an
//! escalation the autopilot holds by itself (its own inertial hold, which climbs back to where the
//! pilot left it) until a new estimate has proven itself; only then does the abort hold at
//! `abort_height` above the deck and may a retry follow. An estimate that failed its check is
//! never flown toward the deck.

use std::f64::consts::FRAC_PI_2;

use arrayvec::ArrayVec;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::control::{ControlMode, RelativeKinematics};
use super::deck_prediction::{DeckPredictor, HEAVE, PITCH, PredictionConfig, ROLL};
use super::estimator::FusionReport;
use super::guidance::{GuidanceConfig, GuidanceConfigError, TauGuidance};
use super::types::{ATT, DeckEstimate, POS, RATE, Setpoint, StateVector, VEL};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Phase {
    /// No converged estimate.
    Idle,
    /// Converged estimate, autonomy off (or waiting for it).
    Tracking,
    Approach,
    Touchdown,
    Landed,
    Abort,
    /// Holding at the commit height over the deck for a predicted safe touchdown window.
    Waiting,
}

impl Phase {
    pub fn name(&self) -> &'static str {
        match self {
            Phase::Idle => "idle",
            Phase::Tracking => "tracking",
            Phase::Approach => "approach",
            Phase::Touchdown => "touchdown",
            Phase::Landed => "landed",
            Phase::Abort => "abort",
            Phase::Waiting => "waiting",
        }
    }
    /// Index for logs and the FMU.
    pub fn code(&self) -> u8 {
        *self as u8
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Reason {
    Converged,
    EstimateLost,
    AutonomyEnabled,
    AutonomyDisabled,
    TouchdownGap,
    Contact,
    LostTrack,
    Inconsistent,
    CovarianceTooLarge,
    /// The estimated deck is tilted beyond `max_deck_tilt_deg` from level.
    Implausible,
    OperatorAbort,
    /// The onboard watchdog took over (no command left in time, or one flew on a stale
    /// estimate).
    Watchdog,
    EstimatorReset,
    Retry,
    /// A supervisor escalated a failure.
    Escalation,
    /// The approach reached the commit height: it waits for a touchdown window.
    CommitHeight,
    /// The predicted touchdown state is inside the limits at the configured confidence.
    Committed,
    /// No safe window came within `max_wait_s`: wave off.
    WaveOff,
    /// The contact predicted in the last metres lies outside the check's limits: wave off.
    ContactCheck,
}

impl Reason {
    /// The name the flight log, the ground station and the FMU's logger give it (serde's).
    pub fn name(&self) -> &'static str {
        match self {
            Reason::Converged => "converged",
            Reason::EstimateLost => "estimate-lost",
            Reason::AutonomyEnabled => "autonomy-enabled",
            Reason::AutonomyDisabled => "autonomy-disabled",
            Reason::TouchdownGap => "touchdown-gap",
            Reason::Contact => "contact",
            Reason::LostTrack => "lost-track",
            Reason::Inconsistent => "inconsistent",
            Reason::CovarianceTooLarge => "covariance-too-large",
            Reason::Implausible => "implausible",
            Reason::OperatorAbort => "operator-abort",
            Reason::Watchdog => "watchdog",
            Reason::EstimatorReset => "estimator-reset",
            Reason::Retry => "retry",
            Reason::Escalation => "escalation",
            Reason::CommitHeight => "commit-height",
            Reason::Committed => "committed",
            Reason::WaveOff => "wave-off",
            Reason::ContactCheck => "contact-check",
        }
    }
}

/// A phase change and why.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseEvent {
    pub t: f64,
    pub from: Phase,
    pub to: Phase,
    pub reason: Reason,
    /// The numbers the decision was taken on: the window test of a commit or a wave-off, the
    /// predicted contact of a failed contact check.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<Decision>,
}

/// What a commit, wave-off or contact-check decision saw.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Decision {
    Window(WindowTest),
    Contact(ContactPrediction),
}

impl Decision {
    /// One line for a ground station (at most 50 characters: one STATUSTEXT).
    pub fn describe(&self) -> String {
        match self {
            Decision::Window(w) => format!(
                "window: heave {:.2} m/s, tilt {:.1} deg",
                w.heave_rate_bound, w.tilt_bound_deg
            ),
            Decision::Contact(c) => format!(
                "contact: miss {:.2} tilt {:.1} v {:.2}/{:.2}",
                c.miss, c.tilt_deg, c.vertical_speed, c.horizontal_speed
            ),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhaseConfig {
    /// Converged when the largest position σ is below this (m) …
    pub converged_sigma_position: f64,
    /// … and the largest attitude σ below this (deg).
    pub converged_sigma_attitude_deg: f64,
    /// Abort when no frame has been fused for this long, s.
    pub lost_track_s: f64,
    /// Abort when the largest position σ exceeds this during an approach, m.
    pub max_sigma_position: f64,
    /// Largest tilt of the deck from level an estimate may show, deg; beyond it the estimate is
    /// dropped as a wrong lock. Default 30.
    #[serde(default = "default_max_deck_tilt_deg")]
    pub max_deck_tilt_deg: f64,
    /// Fusions in the NIS consistency window.
    pub nis_window: usize,
    /// False-alarm probability of the windowed NIS test.
    pub nis_false_alarm: f64,
    /// The window fails only if its mean NIS per degree of freedom also exceeds this: a bound on
    /// model mismatch the filter tolerates (a diverged filter is far beyond it).
    pub nis_max_ratio: f64,
    /// Abort hold: at least this high above the touchdown target, m (climbs if lower).
    pub abort_height: f64,
    /// Approaches that may follow an abort.
    pub max_retries: u32,
    /// Time in abort, settled near the hold point, before a retry, s.
    pub retry_settle_s: f64,
    /// Commit or wave off at a commit height (absent: the approach descends without waiting).
    #[serde(default)]
    pub commit: Option<CommitConfig>,
    /// Vision is fresh only while a fusion of at least this many lights came within
    /// `lost_track_s`: with fewer the pose is not observable (one light gives neither range nor
    /// attitude) and the estimate drifts on the IMU while it still looks fresh. Default 1.
    #[serde(default = "default_min_fused_markers")]
    pub min_fused_markers: usize,
    /// The last look before contact (absent: none).
    #[serde(default)]
    pub contact_check: Option<ContactCheck>,
}

/// The last look before contact: from the touchdown switch down to `final_gap`, the contact is
/// predicted from the relative motion now and the deck's rates, held over the time left (the gap
/// at `descent_speed`); outside these limits (the touchdown criteria less a margin) the touchdown
/// waves off (abort: climb, hold, retry). A deck that tilts, heaves or sways too much at the
/// moment of contact is met on a later approach or not at all, never flown into.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactCheck {
    /// Below this gap above the touchdown target the touchdown goes on whatever the check says
    /// (too late to climb away), m.
    pub final_gap: f64,
    /// Limits on the predicted contact: closing speed, horizontal speed (m/s), miss (m), deck
    /// tilt from level (deg).
    pub max_vertical_speed: f64,
    pub max_horizontal_speed: f64,
    pub max_miss: f64,
    pub max_tilt_deg: f64,
    /// With it, each predicted quantity is tested with its one-sided bound at this confidence
    /// (0.5–1, exclusive) from the estimate's σ ([`ContactCheck::bounded`]): a contact that the
    /// estimate cannot vouch for (lights out of view near the deck, the estimate coasting on its
    /// rates) waves off as one outside the limits does. None (the nominal prediction) by default.
    #[serde(default)]
    pub confidence: Option<f64>,
}

impl ContactCheck {
    fn validate(&self) -> Result<(), PhaseConfigError> {
        all_positive(&[
            ("contact_check.max_vertical_speed", self.max_vertical_speed),
            (
                "contact_check.max_horizontal_speed",
                self.max_horizontal_speed,
            ),
            ("contact_check.max_miss", self.max_miss),
            ("contact_check.max_tilt_deg", self.max_tilt_deg),
        ])?;
        if !(self.final_gap.is_finite() && self.final_gap >= 0.0) {
            return Err(PhaseConfigError::Invalid(
                "contact_check.final_gap",
                format!("must be ≥ 0, got {}", self.final_gap),
            ));
        }
        if let Some(c) = self.confidence
            && !(c > 0.5 && c < 1.0)
        {
            return Err(PhaseConfigError::Invalid(
                "contact_check.confidence",
                format!("must be in (0.5, 1), got {c}"),
            ));
        }
        Ok(())
    }

    /// The prediction `p` with each quantity raised by its one-sided bound at `confidence`
    /// (quantile `z`), from the estimate's σ `sigma` (its axes taken as the deck's, the larger
    /// of x and y for a horizontal quantity): the miss by `z·(σ_xy + σ_vxy·t_c)`, the horizontal
    /// speed by `z·σ_vxy`, the vertical by `z·σ_vz`, the tilt by `z·√(σ_att² + (σ_rate·t_c)²)`
    /// (roll and pitch, the larger); then tested against the limits. Without a confidence, `p` as
    /// it is.
    pub fn bounded(&self, p: ContactPrediction, sigma: &StateVector) -> ContactPrediction {
        let Some(c) = self.confidence else {
            return p;
        };
        let z = normal_quantile(c);
        let xy = |i: usize| sigma[i].max(sigma[i + 1]);
        let (s_pos, s_vel, s_vel_z) = (xy(POS), xy(VEL), sigma[VEL + 2]);
        let (s_att, s_rate) = (xy(ATT), xy(RATE));
        let t_c = if p.t_c.is_finite() { p.t_c } else { 0.0 };
        let mut b = ContactPrediction {
            vertical_speed: p.vertical_speed + z * s_vel_z,
            horizontal_speed: p.horizontal_speed + z * s_vel,
            miss: p.miss + z * (s_pos + s_vel * t_c),
            tilt_deg: p.tilt_deg + z * s_att.hypot(s_rate * t_c).to_degrees(),
            ..p
        };
        b.pass = self.within(&b);
        b
    }

    fn within(&self, p: &ContactPrediction) -> bool {
        p.vertical_speed <= self.max_vertical_speed
            && p.horizontal_speed <= self.max_horizontal_speed
            && p.miss <= self.max_miss
            && p.tilt_deg <= self.max_tilt_deg
    }

    /// The contact predicted from `r` (relative to the touchdown target, deck axes) and the deck's
    /// angular rate `omega_d` (deck axes), for the touchdown controller `td`: the gap closed at its
    /// speed, the horizontal velocity decaying at its damping rate.
    pub fn predict(
        &self,
        r: &RelativeKinematics,
        omega_d: &Vector3<f64>,
        td: &TouchdownModel,
    ) -> ContactPrediction {
        let speed = td.speed.unwrap_or(f64::NAN);
        let gap = (-r.position.z).max(0.0);
        let t_c = gap / speed;
        let vertical_speed = r.velocity.z.max(speed);
        let horizontal_speed = r.velocity.xy().norm();
        let lambda = td.damping_xy;
        let travel = if lambda * t_c > 1e-9 {
            (1.0 - (-lambda * t_c).exp()) / lambda
        } else {
            t_c
        };
        let miss = (r.position.xy() + r.velocity.xy() * travel).norm();
        // The deck's normal in NED, turned at its rate over the time left.
        let n = r.r_id.column(2).into_owned();
        let n_c = n + (r.r_id * omega_d).cross(&n) * t_c;
        let tilt_deg = (n_c.z.abs() / n_c.norm())
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        let mut p = ContactPrediction {
            t_c,
            vertical_speed,
            horizontal_speed,
            miss,
            tilt_deg,
            pass: false,
        };
        p.pass = self.within(&p);
        p
    }
}

/// What guidance knows of the touchdown controller: where it takes over, how fast it descends
/// relative to the deck, and how fast it damps the horizontal motion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TouchdownModel {
    /// Vertical gap at which the approach hands over to the touchdown controller, m.
    pub switch_gap: f64,
    /// Its descent speed relative to the deck (`control.touchdown_speed`), m/s.
    pub speed: Option<f64>,
    /// Its horizontal velocity decay rate `b/m`, 1/s.
    pub damping_xy: f64,
}

impl TouchdownModel {
    /// A hand-over at `switch_gap` with no descent speed (no contact check possible).
    pub fn at(switch_gap: f64) -> Self {
        TouchdownModel {
            switch_gap,
            speed: None,
            damping_xy: 0.0,
        }
    }
}

/// A contact predicted by the [`ContactCheck`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ContactPrediction {
    /// Time to contact, s.
    pub t_c: f64,
    pub vertical_speed: f64,
    pub horizontal_speed: f64,
    pub miss: f64,
    pub tilt_deg: f64,
    pub pass: bool,
}

/// The commit decision: at `height` above the touchdown target the approach holds (following the
/// deck) until the deck's predicted motion over the touchdown window lies inside the limits at
/// `confidence`, then flies the final descent in `descent_s`; after `max_wait_s` it waves off.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommitConfig {
    /// Gap above the touchdown target at which the approach waits, m.
    pub height: f64,
    /// The final descent's duration from the commit height (its tau trajectory's `T_g`), s.
    pub descent_s: f64,
    /// Predicted contact: this long after the commit (the descent and the touchdown
    /// controller's last part), s; the limits must hold from `contact_s − window_s` to
    /// `contact_s + window_s`. Absent: the descent's own, `T_g·√(1 − (g_s/h)^k)` to the touchdown
    /// switch gap `g_s` on the tau trajectory (27) plus `g_s` at `control.touchdown_speed`
    /// (which it then needs): a window tested at another time than the contact's is missed.
    #[serde(default)]
    pub contact_s: Option<f64>,
    pub window_s: f64,
    /// Largest heave rate of the touchdown spot at contact, m/s (the touchdown criteria's vertical
    /// speed less the touchdown controller's own descent rate and a margin).
    pub max_heave_rate: f64,
    /// Largest deck tilt at contact, deg: the normal's angle from the vertical, as the contact
    /// check and the touchdown criteria count it (roll and pitch together, not each alone).
    pub max_tilt_deg: f64,
    /// One-sided confidence of each test, in (0.5, 1).
    pub confidence: f64,
    /// Waiting longer than this waves off (abort, climb), s.
    pub max_wait_s: f64,
    /// The deck-motion predictor.
    pub prediction: PredictionConfig,
}

impl CommitConfig {
    fn validate(&self) -> Result<(), PhaseConfigError> {
        let bad = |k: &'static str, why: String| Err(PhaseConfigError::Invalid(k, why));
        all_positive(&[
            ("commit.height", self.height),
            ("commit.descent_s", self.descent_s),
            ("commit.max_heave_rate", self.max_heave_rate),
            ("commit.max_tilt_deg", self.max_tilt_deg),
            ("commit.max_wait_s", self.max_wait_s),
        ])?;
        // Absent, it is derived and checked against the window in `contact_time`.
        if let Some(t) = self.contact_s {
            all_positive(&[("commit.contact_s", t)])?;
        }
        if !(self.confidence > 0.5 && self.confidence < 1.0) {
            return bad(
                "commit.confidence",
                format!("must be in (0.5, 1), got {}", self.confidence),
            );
        }
        self.prediction
            .validate()
            .map_err(|e| PhaseConfigError::Invalid("commit.prediction", e))
    }

    /// The contact's time after the commit (see `contact_s`), checked against the window.
    fn contact_time(&self, k: f64, td: &TouchdownModel) -> Result<f64, PhaseConfigError> {
        let t = match (self.contact_s, td.speed) {
            (Some(t), _) => t,
            (None, Some(v)) => {
                let ratio = (td.switch_gap / self.height).clamp(0.0, 1.0);
                self.descent_s * (1.0 - ratio.powf(k)).sqrt() + td.switch_gap / v
            }
            (None, None) => {
                return Err(PhaseConfigError::Invalid(
                    "commit.contact_s",
                    "needed without control.touchdown_speed (the contact cannot be timed)".into(),
                ));
            }
        };
        if !(self.window_s.is_finite() && self.window_s >= 0.0 && self.window_s < t) {
            return Err(PhaseConfigError::Invalid(
                "commit.window_s",
                format!(
                    "must be in [0, {t:.2}) (the contact's time), got {}",
                    self.window_s
                ),
            ));
        }
        Ok(t)
    }
}

/// Each named value must be a finite number above 0: the first that is not is named.
fn all_positive(values: &[(&'static str, f64)]) -> Result<(), PhaseConfigError> {
    match values.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
        Some(&(k, v)) => Err(PhaseConfigError::Invalid(
            k,
            format!("must be a positive number, got {v}"),
        )),
        None => Ok(()),
    }
}

fn default_min_fused_markers() -> usize {
    1
}

/// The deck's tilt (its normal's angle from the vertical, rad) with roll and pitch each at their
/// bound: `cos tilt = cos φ · cos θ`, the normal's vertical component under any yaw. Each bound is
/// one-sided at the test's confidence, so both at once is conservative.
fn tilt_bound(roll: f64, pitch: f64) -> f64 {
    let c = roll.min(FRAC_PI_2).cos() * pitch.min(FRAC_PI_2).cos();
    c.clamp(-1.0, 1.0).acos()
}

/// After a go-around, the share of the commit height the gap must regain before a window is tested.
const REGAINED: f64 = 0.9;

fn default_max_deck_tilt_deg() -> f64 {
    30.0
}

/// Windowed NIS test: the sum of the last `n` NIS against the chi-square quantile of the summed
/// degrees of freedom.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct NisMonitor {
    window: ArrayVec<(f64, usize), 64>,
    n: usize,
    false_alarm: f64,
    max_ratio: f64,
    /// The estimator initialisation the window's fusions belong to.
    #[serde(default)]
    initialisation: Option<u64>,
    /// Windows that failed.
    pub failures: u64,
}

impl NisMonitor {
    pub fn new(n: usize, false_alarm: f64, max_ratio: f64) -> Self {
        NisMonitor {
            window: ArrayVec::new(),
            n: n.clamp(1, 64),
            false_alarm,
            max_ratio,
            initialisation: None,
            failures: 0,
        }
    }
    pub fn clear(&mut self) {
        self.window.clear();
        self.initialisation = None;
    }
    /// The estimator initialisation the window's fusions belong to (none since a clear).
    pub fn initialisation(&self) -> Option<u64> {
        self.initialisation
    }
    /// A fusion of the estimate started by `initialisation`: one of a newer start than the
    /// window's clears the window first, so a restarted estimate never inherits the proof of the
    /// one before it.
    pub fn push_fusion(&mut self, initialisation: u64, nis: f64, dof: usize) {
        if self.initialisation != Some(initialisation) {
            self.window.clear();
            self.initialisation = Some(initialisation);
        }
        self.push(nis, dof);
    }
    /// A whole window of fusions since the last clear, consistent: the estimate has proven itself
    /// (a window not yet full can fail no test, so it proves nothing).
    pub fn proven(&self) -> bool {
        self.window.len() >= self.n && self.consistent()
    }
    pub fn push(&mut self, nis: f64, dof: usize) {
        if self.window.len() == self.n {
            self.window.remove(0);
        }
        self.window.push((nis, dof));
    }
    /// Mean NIS per degree of freedom over the window.
    pub fn ratio(&self) -> Option<f64> {
        let dof: usize = self.window.iter().map(|w| w.1).sum();
        (dof > 0).then(|| self.window.iter().map(|w| w.0).sum::<f64>() / dof as f64)
    }
    /// False once the window is full and its NIS sum is beyond both the upper chi-square
    /// quantile and `max_ratio` per degree of freedom.
    pub fn consistent(&self) -> bool {
        if self.window.len() < self.n {
            return true;
        }
        let dof = self.window.iter().map(|w| w.1).sum::<usize>() as f64;
        let sum: f64 = self.window.iter().map(|w| w.0).sum();
        let bound = chi2_quantile(1.0 - self.false_alarm, dof).max(self.max_ratio * dof);
        sum.is_finite() && sum <= bound
    }
}

/// Standard normal quantile (Acklam's rational approximation, |error| < 1.2e-9 after one Newton
/// step is not needed here: < 5e-4 relative).
pub fn normal_quantile(p: f64) -> f64 {
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    const A: [f64; 6] = [
        -3.969683028665376e+01,
        2.209460984245205e+02,
        -2.759285104469687e+02,
        1.383_577_518_672_69e2,
        -3.066479806614716e+01,
        2.506628277459239e+00,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e+01,
        1.615858368580409e+02,
        -1.556989798598866e+02,
        6.680131188771972e+01,
        -1.328068155288572e+01,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-03,
        -3.223964580411365e-01,
        -2.400758277161838e+00,
        -2.549732539343734e+00,
        4.374664141464968e+00,
        2.938163982698783e+00,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-03,
        3.224671290700398e-01,
        2.445134137142996e+00,
        3.754408661907416e+00,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Chi-square quantile by the Wilson–Hilferty transformation (relative error below 5e-3 for
/// `k ≥ 10`, `p ≤ 0.999`, and below 5e-4 for `k ≥ 100`).
pub fn chi2_quantile(p: f64, k: f64) -> f64 {
    let z = normal_quantile(p);
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}

/// What guidance tells the controller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GuidanceOutput {
    pub phase: Phase,
    /// `None`: no offboard control (the autopilot holds), or motors idle when landed.
    pub mode: Option<ControlMode>,
    pub setpoint: Option<Setpoint>,
    pub yaw_hold: f64,
    /// The estimate failed its consistency check: the estimator is to be reset (guidance has
    /// stopped using it; the autopilot holds until a new estimate converges).
    pub reset_estimator: bool,
}

/// Everything guidance needs from the estimator at a step.
#[derive(Clone, Copy, Debug)]
pub struct GuidanceInput<'a> {
    pub t: f64,
    pub estimate: Option<&'a DeckEstimate>,
    pub rel: Option<&'a RelativeKinematics>,
    pub last_fused_capture: Option<f64>,
    pub landed: bool,
}

/// Flight phases + tau guidance.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Guidance {
    cfg: PhaseConfig,
    tau: TauGuidance,
    phase: Phase,
    autonomy: bool,
    abort_requested: bool,
    /// The pending abort is the watchdog's, not the operator's.
    watchdog_abort: bool,
    escalated: bool,
    retries: u32,
    /// Where the abort holds relative to the target (deck axes), taken from the first trusted
    /// estimate in the abort; `None` while the autopilot holds by itself.
    hold_gap: Option<Vector3<f64>>,
    yaw_hold: f64,
    abort_since: f64,
    /// The touchdown controller as guidance sees it.
    touchdown: TouchdownModel,
    pub nis: NisMonitor,
    /// The estimator initialisation whose estimate has converged (seen through the NIS window's):
    /// only such an estimate is dropped for a covariance grown too large; a new one is given the
    /// time to converge.
    #[serde(default)]
    converged_in: Option<u64>,
    /// The deck-motion predictor (with a commit configuration).
    pub predictor: Option<DeckPredictor>,
    /// When the wait at the commit height began; whether this approach has committed.
    #[serde(default)]
    waiting_since: f64,
    #[serde(default)]
    committed: bool,
    /// Back in the wait after a go-around, not yet at the commit height again: no window is
    /// tested until it is (the contact is timed from there).
    #[serde(default)]
    regaining: bool,
    /// The contact's time after a commit, s.
    contact_time: f64,
    /// The newest capture fused with at least `min_fused_markers` lights.
    well_fused: Option<f64>,
    /// Whether a fusion of at least `POSE_LIGHTS` lights (a pose's worth) came since the
    /// estimate appeared: it confirms the estimate before flight.
    #[serde(default)]
    confirmed: bool,
    /// When the current estimate appeared (its initialisation, as guidance saw it).
    #[serde(default)]
    estimate_since: Option<f64>,
    /// The initialisation of the estimate the current approach started on.
    #[serde(default)]
    flown_initialisation: Option<u64>,
    /// The last commit test's outcome (for logs): margins of heave rate (m/s) and tilt (deg),
    /// negative when failed.
    #[serde(default)]
    pub last_window: Option<WindowTest>,
    /// The last contact check, when one ran.
    #[serde(default)]
    pub last_contact: Option<ContactPrediction>,
}

/// Lights whose fusion holds the estimate to a pose (three bearings pairs give the six of a pose).
pub const POSE_LIGHTS: usize = 3;

/// One test of the touchdown window: the worst predicted value plus its confidence bound over the
/// window, against the limit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WindowTest {
    pub t: f64,
    pub heave_rate_bound: f64,
    pub tilt_bound_deg: f64,
    pub pass: bool,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PhaseConfigError {
    #[error(transparent)]
    Guidance(#[from] GuidanceConfigError),
    #[error("phases config: `{0}`: {1}")]
    Invalid(&'static str, String),
}

impl Guidance {
    pub fn new(
        cfg: &PhaseConfig,
        guidance: &GuidanceConfig,
        touchdown: TouchdownModel,
    ) -> Result<Self, PhaseConfigError> {
        all_positive(&[
            ("converged_sigma_position", cfg.converged_sigma_position),
            (
                "converged_sigma_attitude_deg",
                cfg.converged_sigma_attitude_deg,
            ),
            ("lost_track_s", cfg.lost_track_s),
            ("max_sigma_position", cfg.max_sigma_position),
            ("max_deck_tilt_deg", cfg.max_deck_tilt_deg),
            ("abort_height", cfg.abort_height),
            ("retry_settle_s", cfg.retry_settle_s),
            ("nis_max_ratio", cfg.nis_max_ratio),
        ])?;
        if !(cfg.nis_false_alarm > 0.0 && cfg.nis_false_alarm < 0.5) {
            return Err(PhaseConfigError::Invalid(
                "nis_false_alarm",
                "must be in (0, 0.5)".into(),
            ));
        }
        if cfg.nis_window == 0 || cfg.nis_window > 64 {
            return Err(PhaseConfigError::Invalid(
                "nis_window",
                "must be in 1..=64".into(),
            ));
        }
        if let Some(c) = &cfg.contact_check {
            c.validate()?;
            if touchdown.speed.is_none() {
                return Err(PhaseConfigError::Invalid(
                    "contact_check",
                    "times the contact by the touchdown controller's descent: set \
                     control.touchdown_speed"
                        .into(),
                ));
            }
        }
        let (predictor, contact_time) = match &cfg.commit {
            Some(c) => {
                c.validate()?;
                (
                    Some(
                        DeckPredictor::new(&c.prediction)
                            .map_err(|e| PhaseConfigError::Invalid("commit.prediction", e))?,
                    ),
                    c.contact_time(guidance.k, &touchdown)?,
                )
            }
            None => (None, 0.0),
        };
        Ok(Guidance {
            cfg: cfg.clone(),
            tau: TauGuidance::new(*guidance)?,
            phase: Phase::Idle,
            autonomy: false,
            abort_requested: false,
            watchdog_abort: false,
            escalated: false,
            retries: 0,
            hold_gap: None,
            yaw_hold: 0.0,
            abort_since: 0.0,
            touchdown,
            nis: NisMonitor::new(cfg.nis_window, cfg.nis_false_alarm, cfg.nis_max_ratio),
            converged_in: None,
            predictor,
            waiting_since: 0.0,
            committed: false,
            regaining: false,
            contact_time,
            well_fused: None,
            confirmed: false,
            estimate_since: None,
            flown_initialisation: None,
            last_window: None,
            last_contact: None,
        })
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// A fusion of the estimate flown on: into the consistency window, and its capture time when
    /// it had lights enough.
    pub fn on_fusion(&mut self, f: &FusionReport) {
        self.nis.push_fusion(f.initialisation, f.nis, f.rows);
        if f.markers >= self.cfg.min_fused_markers {
            self.well_fused = Some(f.t_capture);
        }
        self.confirmed |= f.markers >= POSE_LIGHTS;
    }

    /// A new estimate (or none): its fusions start again.
    pub fn forget_fusions(&mut self) {
        self.nis.clear();
        self.well_fused = None;
        self.confirmed = false;
        self.estimate_since = None;
    }
    pub fn autonomy(&self) -> bool {
        self.autonomy
    }
    pub fn retries(&self) -> u32 {
        self.retries
    }
    pub fn tau(&self) -> &TauGuidance {
        &self.tau
    }
    pub fn set_autonomy(&mut self, on: bool) {
        self.autonomy = on;
    }
    pub fn request_abort(&mut self) {
        self.abort_requested = true;
    }
    /// The onboard watchdog took over: abort, logged as its reason.
    pub fn request_watchdog_abort(&mut self) {
        self.abort_requested = true;
        self.watchdog_abort = true;
    }
    /// A supervisor reports a failure it could not contain: abort and stay aborted.
    pub fn escalate(&mut self) {
        self.escalated = true;
        self.abort_requested = true;
    }

    fn converged(&self, e: &DeckEstimate) -> bool {
        let s = e.sigma();
        let pos = s.fixed_rows::<3>(POS).max();
        let att = s.fixed_rows::<3>(ATT).max();
        pos < self.cfg.converged_sigma_position
            && att < self.cfg.converged_sigma_attitude_deg.to_radians()
    }

    fn go(&mut self, events: &mut ArrayVec<PhaseEvent, 4>, t: f64, to: Phase, reason: Reason) {
        if to == Phase::Approach && !matches!(self.phase, Phase::Waiting) {
            // The estimate an approach is flown on: another one (a relock) is not flown on.
            self.flown_initialisation = self.nis.initialisation();
        }
        if self.phase != to {
            let detail = match reason {
                Reason::ContactCheck => self.last_contact.map(Decision::Contact),
                // Only a test of this tick: a wave-off while nothing could be tested (no trusted
                // estimate) has none, not the last wait's.
                Reason::Committed | Reason::WaveOff => {
                    self.last_window.filter(|w| w.t == t).map(Decision::Window)
                }
                _ => None,
            };
            if !events.is_full() {
                events.push(PhaseEvent {
                    t,
                    from: self.phase,
                    to,
                    reason,
                    detail,
                });
            }
            self.phase = to;
        }
    }

    fn enter_abort(
        &mut self,
        events: &mut ArrayVec<PhaseEvent, 4>,
        t: f64,
        trusted: Option<&RelativeKinematics>,
        reason: Reason,
    ) {
        self.tau.stop();
        self.regaining = false;
        self.hold_gap = trusted.map(|r| self.hold_point(r));
        self.abort_since = t;
        self.go(events, t, Phase::Abort, reason);
    }

    /// A contact the check refused: after a commit, a go-around to the commit height to wait for
    /// the next window (issue 14: "otherwise hold at the commit height relative to the deck and
    /// wait"), the wait's clock running on from its first arrival, so `max_wait_s` still bounds
    /// it; without one (or not committed), the wave-off: abort, climb, hold, retry.
    fn refuse_contact(
        &mut self,
        events: &mut ArrayVec<PhaseEvent, 4>,
        t: f64,
        r: &RelativeKinematics,
    ) {
        // Only a commit decision commits.
        if self.committed {
            self.tau.stop();
            self.committed = false;
            self.regaining = true;
            self.go(events, t, Phase::Waiting, Reason::ContactCheck);
        } else {
            self.enter_abort(events, t, Some(r), Reason::ContactCheck);
        }
    }

    /// The contact check on `r` (from the switch down to its final gap), recorded in
    /// `last_contact`; true without a check, below its final gap, or when it passes.
    fn contact_ok(&mut self, r: &RelativeKinematics, est: Option<&DeckEstimate>) -> bool {
        let (Some(c), Some(e)) = (self.cfg.contact_check, est) else {
            return true;
        };
        if -r.position.z <= c.final_gap {
            return true;
        }
        let p = c.predict(r, &e.x.fixed_rows::<3>(RATE).into_owned(), &self.touchdown);
        let p = c.bounded(p, &e.sigma());
        self.last_contact = Some(p);
        p.pass
    }

    /// The abort's hold: over the current position, at least `abort_height` above the target.
    fn hold_point(&self, r: &RelativeKinematics) -> Vector3<f64> {
        let p = r.position;
        Vector3::new(p.x, p.y, p.z.min(-self.cfg.abort_height))
    }

    /// The commit test at `t`: over the touchdown window, the predicted heave rate of the spot
    /// and the deck's roll and pitch, each with its one-sided confidence bound, inside the
    /// limits. Recorded in `last_window`.
    fn window_open(&mut self, t: f64) -> bool {
        let (Some(c), Some(p)) = (&self.cfg.commit, &self.predictor) else {
            return true;
        };
        let z = normal_quantile(c.confidence);
        let step = 1.0 / c.prediction.sample_hz;
        let (mut rate, mut tilt) = (0.0_f64, 0.0_f64);
        let mut complete = p.ready();
        let mut h = self.contact_time - c.window_s;
        while complete && h <= self.contact_time + c.window_s + 1e-9 {
            match (
                p.forecast(HEAVE, t, h),
                p.forecast(ROLL, t, h),
                p.forecast(PITCH, t, h),
            ) {
                (Some(w), Some(r), Some(q)) => {
                    rate = rate.max(w.rate.abs() + z * w.sigma_rate);
                    tilt = tilt.max(tilt_bound(
                        r.value.abs() + z * r.sigma,
                        q.value.abs() + z * q.sigma,
                    ));
                }
                _ => complete = false,
            }
            h += step;
        }
        let tilt_deg = tilt.to_degrees();
        let pass = complete && rate <= c.max_heave_rate && tilt_deg <= c.max_tilt_deg;
        self.last_window = Some(WindowTest {
            t,
            heave_rate_bound: if complete { rate } else { f64::INFINITY },
            tilt_bound_deg: if complete { tilt_deg } else { f64::INFINITY },
            pass,
        });
        pass
    }

    /// One guidance step: phase transitions, then the trajectory for the controller.
    pub fn step(
        &mut self,
        inp: &GuidanceInput,
        events: &mut ArrayVec<PhaseEvent, 4>,
    ) -> GuidanceOutput {
        let t = inp.t;
        let est = inp.estimate.filter(|e| e.x.iter().all(|v| v.is_finite()));
        let rel = inp.rel.filter(|r| r.is_finite() && est.is_some());
        // An initialisation sets the estimator's capture time but reports no fusion: with any
        // number of lights enough, the estimator's time is the one that also counts it. With more
        // required, a new estimate's initialisation counts as a fusion of the pose's lights (it
        // solved a pose from `POSE_LIGHTS` or more): else an estimate dropped in an abort for
        // stale vision is followed by one that is stale from its first tick, dropped in turn,
        // every frame, and the abort never retries.
        if est.is_some()
            && self.estimate_since.is_none()
            && self.well_fused.is_none()
            && self.cfg.min_fused_markers <= POSE_LIGHTS
        {
            self.well_fused = inp.last_fused_capture;
        }
        let fresh_capture = if self.cfg.min_fused_markers > 1 {
            self.well_fused
        } else {
            inp.last_fused_capture
        };
        let vision_fresh = fresh_capture.is_some_and(|tc| t - tc <= self.cfg.lost_track_s);
        let converged = est.is_some_and(|e| self.converged(e));
        let sigma_ok = est
            .is_some_and(|e| e.sigma().fixed_rows::<3>(POS).max() <= self.cfg.max_sigma_position);
        let consistent = self.nis.consistent();
        if converged && self.nis.initialisation().is_some() {
            self.converged_in = self.nis.initialisation();
        }
        let has_converged =
            self.converged_in.is_some() && self.converged_in == self.nis.initialisation();
        // The deck's z axis against the vertical.
        let plausible = rel.is_none_or(|r| {
            r.r_id[(2, 2)].clamp(-1.0, 1.0).acos() <= self.cfg.max_deck_tilt_deg.to_radians()
        });
        // What may be flown: see the module documentation.
        let trusted = (converged && vision_fresh && sigma_ok && plausible && self.nis.proven())
            .then_some(rel)
            .flatten();
        let autonomous = matches!(
            self.phase,
            Phase::Approach | Phase::Touchdown | Phase::Abort
        );
        let mut reset_estimator = false;

        if inp.landed && matches!(self.phase, Phase::Approach | Phase::Touchdown) {
            self.tau.stop();
            self.go(events, t, Phase::Landed, Reason::Contact);
        }
        if self.abort_requested {
            self.abort_requested = false;
            let by_watchdog = std::mem::take(&mut self.watchdog_abort);
            if matches!(
                self.phase,
                Phase::Approach | Phase::Touchdown | Phase::Tracking | Phase::Idle
            ) {
                let (reason, fly) = if self.escalated {
                    // The flight stack itself is failing: the autopilot holds.
                    (Reason::Escalation, None)
                } else if by_watchdog {
                    (Reason::Watchdog, trusted)
                } else {
                    (Reason::OperatorAbort, trusted)
                };
                self.enter_abort(events, t, fly, reason);
            }
        }
        if !self.autonomy && autonomous {
            self.tau.stop();
            let to = if converged {
                Phase::Tracking
            } else {
                Phase::Idle
            };
            self.go(events, t, to, Reason::AutonomyDisabled);
        }
        // Not yet flying, an estimate is dropped (so that the estimator initialises afresh) when
        // it is implausible, when no light fused for `lost_track_s`, when its covariance grew
        // past its limit after converging, or when no fusion of a pose's worth of lights
        // confirmed it within `lost_track_s` of its appearance: fusions of one or two lights keep
        // any pose, a wrong initialisation's from clutter among them, since clutter near one
        // predicted light is always found. Once confirmed it may go on with fewer (lights leave
        // the view).
        let grown = !sigma_ok && has_converged;
        if est.is_none() {
            self.estimate_since = None;
        } else if self.estimate_since.is_none() {
            self.estimate_since = Some(t);
        }
        let unconfirmed = !self.confirmed
            && self
                .estimate_since
                .is_some_and(|t0| t - t0 > self.cfg.lost_track_s);
        let lights_seen = inp
            .last_fused_capture
            .is_some_and(|tc| t - tc <= self.cfg.lost_track_s);
        if est.is_some()
            && (!plausible || !lights_seen || unconfirmed || grown)
            && matches!(self.phase, Phase::Idle | Phase::Tracking)
        {
            reset_estimator = true;
        }
        match self.phase {
            Phase::Idle => {
                if converged && plausible {
                    self.go(events, t, Phase::Tracking, Reason::Converged);
                }
            }
            Phase::Tracking => {
                if est.is_none() {
                    self.go(events, t, Phase::Idle, Reason::EstimateLost);
                } else if self.autonomy
                    && let Some(r) = trusted
                {
                    self.tau.start(t, r.position);
                    self.yaw_hold = r.vehicle_yaw;
                    self.committed = false;
                    self.go(events, t, Phase::Approach, Reason::AutonomyEnabled);
                }
            }
            Phase::Approach | Phase::Touchdown | Phase::Waiting => {
                let relocked = self.nis.initialisation().is_some()
                    && self.nis.initialisation() != self.flown_initialisation;
                let reason = if est.is_none() || relocked {
                    Some(Reason::EstimatorReset)
                } else if !vision_fresh && self.phase != Phase::Touchdown {
                    // Close to the deck the lights leave the view: the touchdown controller goes on
                    // with the IMU-propagated estimate while it stays consistent.
                    Some(Reason::LostTrack)
                } else if !plausible {
                    Some(Reason::Implausible)
                } else if !consistent {
                    Some(Reason::Inconsistent)
                } else if !sigma_ok {
                    Some(Reason::CovarianceTooLarge)
                } else {
                    None
                };
                if let Some(reason) = reason {
                    // A failed check, a lost track or a reset: nothing here is trusted.
                    self.enter_abort(events, t, None, reason);
                    // An estimate that failed its check is not flown on.
                    reset_estimator = matches!(
                        reason,
                        Reason::Inconsistent | Reason::CovarianceTooLarge | Reason::Implausible
                    );
                } else if self.phase == Phase::Approach
                    && let Some(r) = rel
                {
                    let gap_z = -r.position.z;
                    let commit_height = self.cfg.commit.as_ref().map(|c| c.height);
                    if let Some(h) = commit_height
                        && !self.committed
                        && gap_z <= h
                    {
                        self.tau.stop();
                        self.waiting_since = t;
                        self.regaining = false;
                        self.go(events, t, Phase::Waiting, Reason::CommitHeight);
                    } else if gap_z <= self.touchdown.switch_gap {
                        if self.contact_ok(r, est) {
                            self.tau.stop();
                            self.go(events, t, Phase::Touchdown, Reason::TouchdownGap);
                        } else {
                            self.refuse_contact(events, t, r);
                        }
                    }
                } else if self.phase == Phase::Touchdown
                    && let Some(r) = rel
                    && !self.contact_ok(r, est)
                {
                    // The estimate is consistent here (the checks above): its hold is flown.
                    self.refuse_contact(events, t, r);
                } else if self.phase == Phase::Waiting
                    && let Some(c) = self.cfg.commit.as_ref()
                {
                    let (max_wait, descent, height) = (c.max_wait_s, c.descent_s, c.height);
                    if self.regaining && rel.is_some_and(|r| -r.position.z >= REGAINED * height) {
                        self.regaining = false;
                    }
                    if t - self.waiting_since > max_wait {
                        self.enter_abort(events, t, trusted, Reason::WaveOff);
                    } else if let Some(r) = trusted
                        && !self.regaining
                        && self.window_open(t)
                    {
                        self.committed = true;
                        self.tau.start_over(t, r.position, descent);
                        self.go(events, t, Phase::Approach, Reason::Committed);
                    }
                }
            }
            Phase::Abort => {
                // Holding on an estimate that has lost the lights or failed its check drifts
                // into the deck: drop it and let the autopilot hold until vision re-acquires. A new
                // estimate still converging is kept (it is not flown before it has converged).
                if est.is_some() && (!consistent || grown || !vision_fresh || !plausible) {
                    reset_estimator = true;
                }
                if self.hold_gap.is_none()
                    && !self.escalated
                    && let Some(r) = trusted
                {
                    self.hold_gap = Some(self.hold_point(r));
                }
                let settled = match (trusted, self.hold_gap) {
                    (Some(r), Some(gap)) => {
                        (r.position - gap).norm() < 0.25 * self.cfg.abort_height
                            && r.velocity.norm() < 0.5
                    }
                    _ => false,
                };
                if !self.escalated
                    && self.autonomy
                    && self.retries < self.cfg.max_retries
                    && t - self.abort_since >= self.cfg.retry_settle_s
                    && settled
                    && let Some(r) = trusted
                {
                    self.retries += 1;
                    self.tau.start(t, r.position);
                    self.committed = false;
                    self.go(events, t, Phase::Approach, Reason::Retry);
                }
            }
            Phase::Landed => {}
        }
        let usable = rel.is_some() && !reset_estimator;
        let mode = match (self.phase, self.hold_gap) {
            (Phase::Approach, _) if usable => Some(ControlMode::Follow),
            (Phase::Touchdown, _) if usable => Some(ControlMode::Touchdown),
            (Phase::Waiting, _) if usable => self.cfg.commit.as_ref().map(|c| ControlMode::Hold {
                gap: Vector3::new(0.0, 0.0, -c.height),
            }),
            (Phase::Abort, Some(gap)) if usable && trusted.is_some() && !self.escalated => {
                Some(ControlMode::Hold { gap })
            }
            _ => None,
        };
        if reset_estimator {
            self.forget_fusions();
        }
        GuidanceOutput {
            phase: self.phase,
            mode,
            setpoint: if self.phase == Phase::Approach {
                self.tau.setpoint(t)
            } else {
                None
            },
            yaw_hold: self.yaw_hold,
            reset_estimator,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{StateMatrix, StateVector};
    use nalgebra::Matrix3;

    fn cfg() -> PhaseConfig {
        PhaseConfig {
            converged_sigma_position: 0.05,
            converged_sigma_attitude_deg: 5.0,
            lost_track_s: 1.0,
            max_sigma_position: 0.3,
            max_deck_tilt_deg: 30.0,
            nis_window: 4,
            nis_false_alarm: 0.001,
            nis_max_ratio: 3.0,
            abort_height: 1.0,
            max_retries: 1,
            retry_settle_s: 2.0,
            commit: None,
            contact_check: None,
            min_fused_markers: 1,
        }
    }

    fn guidance() -> Guidance {
        let g = GuidanceConfig {
            k: 0.3,
            t_g: 8.0,
            touchdown_point: [0.0; 3],
            cg_height: 0.1,
        };
        Guidance::new(&cfg(), &g, TouchdownModel::at(0.1)).unwrap()
    }

    fn estimate(t: f64, sigma: f64) -> DeckEstimate {
        DeckEstimate {
            t,
            x: StateVector::zeros(),
            p: StateMatrix::identity() * sigma * sigma,
        }
    }

    fn rel(z: f64) -> RelativeKinematics {
        RelativeKinematics {
            position: Vector3::new(0.3, 0.0, z),
            velocity: Vector3::zeros(),
            r_id: Matrix3::identity(),
            vehicle_yaw: 0.0,
        }
    }

    /// A window of consistent fusions (what the core pushes on each fusion).
    fn prove(g: &mut Guidance) {
        for _ in 0..4 {
            g.nis.push(16.0, 16);
        }
    }

    /// A fusion of `markers` lights at `t` whose NIS is its expectation (two rows a light).
    fn fusion_of(t: f64, markers: usize, initialisation: u64) -> crate::estimator::FusionReport {
        crate::estimator::FusionReport {
            initialisation,
            t_capture: t,
            markers,
            rows: 4 * markers,
            nis: 4.0 * markers as f64,
        }
    }

    fn step(
        g: &mut Guidance,
        t: f64,
        e: Option<&DeckEstimate>,
        r: Option<&RelativeKinematics>,
        fused: f64,
    ) -> (GuidanceOutput, Vec<PhaseEvent>) {
        let mut ev = ArrayVec::new();
        let out = g.step(
            &GuidanceInput {
                t,
                estimate: e,
                rel: r,
                last_fused_capture: Some(fused),
                landed: false,
            },
            &mut ev,
        );
        (out, ev.to_vec())
    }

    #[test]
    fn idle_tracking_approach_touchdown_landed() {
        let mut g = guidance();
        let loose = estimate(0.0, 0.2);
        assert_eq!(
            step(&mut g, 0.0, Some(&loose), Some(&rel(-1.2)), 0.0)
                .0
                .phase,
            Phase::Idle
        );
        let tight = estimate(0.1, 0.01);
        let (o, ev) = step(&mut g, 0.1, Some(&tight), Some(&rel(-1.2)), 0.1);
        assert_eq!(
            (o.phase, ev[0].reason),
            (Phase::Tracking, Reason::Converged)
        );
        assert!(o.mode.is_none(), "no offboard control before autonomy");
        g.set_autonomy(true);
        // Converged, but no window of fusions has tested it yet: not flown.
        let (o, _) = step(&mut g, 0.15, Some(&tight), Some(&rel(-1.2)), 0.15);
        assert_eq!((o.phase, o.mode), (Phase::Tracking, None));
        prove(&mut g);
        let (o, _) = step(&mut g, 0.2, Some(&tight), Some(&rel(-1.2)), 0.2);
        assert_eq!(o.phase, Phase::Approach);
        assert_eq!(o.mode, Some(ControlMode::Follow));
        assert!(o.setpoint.is_some());
        let (o, ev) = step(&mut g, 7.0, Some(&tight), Some(&rel(-0.05)), 7.0);
        assert_eq!(
            (o.phase, ev[0].reason),
            (Phase::Touchdown, Reason::TouchdownGap)
        );
        // Touchdown goes on without vision.
        let (o, _) = step(&mut g, 9.0, Some(&tight), Some(&rel(-0.02)), 7.0);
        assert_eq!(o.phase, Phase::Touchdown);
        let mut ev = ArrayVec::new();
        let o = g.step(
            &GuidanceInput {
                t: 9.1,
                estimate: Some(&tight),
                rel: Some(&rel(0.0)),
                last_fused_capture: Some(7.0),
                landed: true,
            },
            &mut ev,
        );
        assert_eq!(o.phase, Phase::Landed);
    }

    /// A lost track is not flown on: the autopilot holds until vision is back and the new
    /// estimate has proven itself; then the abort holds at `abort_height` and retries once.
    #[test]
    fn lost_track_aborts_climbs_and_retries_once() {
        let mut g = guidance();
        let e = estimate(0.0, 0.01);
        g.set_autonomy(true);
        prove(&mut g);
        step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
        assert_eq!(
            step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1).0.phase,
            Phase::Approach
        );
        let (o, ev) = step(&mut g, 1.5, Some(&e), Some(&rel(-0.6)), 0.1);
        assert_eq!((o.phase, ev[0].reason), (Phase::Abort, Reason::LostTrack));
        assert_eq!(o.mode, None, "the autopilot holds");
        // The stale estimate is dropped; a new one is not flown before it has proven itself.
        let (o, _) = step(&mut g, 1.6, Some(&e), Some(&rel(-0.6)), 0.1);
        assert!(o.reset_estimator && o.mode.is_none());
        g.nis.clear();
        let (o, _) = step(&mut g, 2.0, Some(&e), Some(&rel(-0.7)), 2.0);
        assert_eq!(o.mode, None);
        prove(&mut g);
        // Then it climbs to the abort height above the target, over its current position.
        let (o, _) = step(&mut g, 2.1, Some(&e), Some(&rel(-0.7)), 2.1);
        assert_eq!(
            o.mode,
            Some(ControlMode::Hold {
                gap: Vector3::new(0.3, 0.0, -1.0)
            })
        );
        // Settled at the hold point with vision back: one retry, then no more.
        let (o, ev) = step(&mut g, 4.2, Some(&e), Some(&rel(-1.0)), 4.2);
        assert_eq!((o.phase, ev[0].reason), (Phase::Approach, Reason::Retry));
        assert_eq!(
            step(&mut g, 6.0, Some(&e), Some(&rel(-1.0)), 4.0).0.phase,
            Phase::Abort
        );
        assert_eq!(
            step(&mut g, 10.0, Some(&e), Some(&rel(-1.0)), 10.0).0.phase,
            Phase::Abort
        );
        assert_eq!(g.retries(), 1);
    }

    #[test]
    fn inconsistent_estimate_aborts_and_is_reset_operator_abort_and_escalation() {
        let mut g = guidance();
        let e = estimate(0.0, 0.01);
        g.set_autonomy(true);
        prove(&mut g);
        step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
        step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
        for _ in 0..4 {
            g.nis.push(200.0, 16);
        }
        let (o, ev) = step(&mut g, 0.2, Some(&e), Some(&rel(-0.8)), 0.2);
        assert_eq!(
            (o.phase, ev[0].reason),
            (Phase::Abort, Reason::Inconsistent)
        );
        assert!(
            o.reset_estimator && o.mode.is_none(),
            "not flown on; the autopilot holds"
        );
        // A new estimate that has not yet passed a whole window is not flown either, however
        // converged it looks.
        g.nis.clear();
        g.nis.push(16.0, 16);
        let (o, _) = step(&mut g, 0.3, Some(&e), Some(&rel(-0.8)), 0.3);
        assert_eq!((o.phase, o.mode), (Phase::Abort, None));

        // The operator aborts a healthy approach: it climbs on the estimate at once.
        let mut g = guidance();
        g.set_autonomy(true);
        prove(&mut g);
        step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
        g.request_abort();
        let (o, ev) = step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
        assert_eq!(
            (o.phase, ev[0].reason),
            (Phase::Abort, Reason::OperatorAbort)
        );
        assert_eq!(
            o.mode,
            Some(ControlMode::Hold {
                gap: Vector3::new(0.3, 0.0, -1.0)
            })
        );

        let mut g = guidance();
        g.set_autonomy(true);
        prove(&mut g);
        step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
        step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
        g.escalate();
        let (o, ev) = step(&mut g, 0.2, Some(&e), Some(&rel(-0.8)), 0.2);
        assert_eq!((o.phase, ev[0].reason), (Phase::Abort, Reason::Escalation));
        assert_eq!(o.mode, None, "escalated: the autopilot holds");
        // No retry after an escalation.
        assert_eq!(
            step(&mut g, 9.0, Some(&e), Some(&rel(-1.0)), 9.0).0.phase,
            Phase::Abort
        );
    }

    /// A lock on a wrong association can be consistent with itself but shows a deck tilted as no
    /// deck is: it is dropped before autonomy and aborts an approach, and is never flown.
    #[test]
    fn an_implausibly_tilted_deck_is_dropped_and_aborts() {
        let tilted = |z: f64| RelativeKinematics {
            r_id: Matrix3::from(nalgebra::Rotation3::from_euler_angles(
                40f64.to_radians(),
                0.0,
                0.0,
            )),
            ..rel(z)
        };
        let e = estimate(0.0, 0.01);
        let mut g = guidance();
        g.set_autonomy(true);
        prove(&mut g);
        let (o, _) = step(&mut g, 0.0, Some(&e), Some(&tilted(-0.8)), 0.0);
        assert_eq!((o.phase, o.mode), (Phase::Idle, None));
        assert!(o.reset_estimator);
        // A new, level estimate proves itself and goes on to approach; tilted mid-approach, it
        // aborts and is not flown.
        prove(&mut g);
        step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
        assert_eq!(
            step(&mut g, 0.2, Some(&e), Some(&rel(-0.8)), 0.2).0.phase,
            Phase::Approach
        );
        let (o, ev) = step(&mut g, 0.3, Some(&e), Some(&tilted(-0.7)), 0.3);
        assert_eq!((o.phase, ev[0].reason), (Phase::Abort, Reason::Implausible));
        assert!(o.reset_estimator && o.mode.is_none());
    }

    /// Why: an estimate the estimator restarted (a filter error, or a reset) has proven nothing
    /// yet; if it inherited the old estimate's full window of consistent fusions, one fusion of a
    /// wrong lock would be trusted. What: through the core's `guidance_step`, a fusion of a newer
    /// initialisation, and a tick with no estimate, each leave the window unproven.
    #[test]
    fn a_restarted_estimate_inherits_no_proof_of_consistency() {
        use crate::core::{EstimatorOutput, guidance_step};
        use crate::estimator::FusionReport;
        use crate::types::ImuSample;
        let mut g = guidance();
        let mut seen = None;
        let imu = ImuSample {
            t: 0.0,
            specific_force: Vector3::new(0.0, 0.0, -9.81),
            gyro: Vector3::zeros(),
            attitude: nalgebra::UnitQuaternion::identity(),
        };
        let out = |t: f64, initialisation: u64, with_estimate: bool| EstimatorOutput {
            t,
            estimate: with_estimate.then(|| estimate(t, 0.01)),
            imu: Some(ImuSample { t, ..imu }),
            accel_bias: None,
            last_fused_capture: Some(t),
            fusion: with_estimate.then_some(FusionReport {
                initialisation,
                t_capture: t,
                markers: 4,
                rows: 16,
                nis: 16.0,
            }),
            initialisations: initialisation,
        };
        let mut t = 0.0;
        let mut fuse = |g: &mut Guidance, seen: &mut Option<f64>, init: u64, with: bool| {
            t += 0.1;
            guidance_step(g, seen, false, &out(t, init, with));
        };
        for _ in 0..4 {
            fuse(&mut g, &mut seen, 1, true);
        }
        assert!(
            g.nis.proven(),
            "four consistent fusions of one estimate prove it"
        );
        fuse(&mut g, &mut seen, 2, true);
        assert!(!g.nis.proven(), "a new initialisation starts a new window");
        for _ in 0..3 {
            fuse(&mut g, &mut seen, 2, true);
        }
        assert!(g.nis.proven());
        fuse(&mut g, &mut seen, 2, false);
        assert!(
            !g.nis.proven(),
            "a tick without an estimate empties the window"
        );
        fuse(&mut g, &mut seen, 3, true);
        assert!(!g.nis.proven());
    }

    /// Guidance of `c` in an abort entered with no estimate.
    fn aborted(c: &PhaseConfig) -> Guidance {
        let gc = GuidanceConfig {
            k: 0.3,
            t_g: 8.0,
            touchdown_point: [0.0; 3],
            cg_height: 0.1,
        };
        let mut g = Guidance::new(c, &gc, TouchdownModel::at(0.1)).unwrap();
        let mut ev = ArrayVec::new();
        g.set_autonomy(true);
        g.request_abort();
        g.step(
            &GuidanceInput {
                t: 0.0,
                estimate: None,
                rel: None,
                last_fused_capture: None,
                landed: false,
            },
            &mut ev,
        );
        assert_eq!(g.phase(), Phase::Abort);
        g
    }

    /// The estimator's output at `t`: an estimate of position σ `sigma`, a level IMU at rest.
    fn estimator_output(
        t: f64,
        sigma: f64,
        last_fused_capture: f64,
        fusion: Option<crate::estimator::FusionReport>,
    ) -> crate::core::EstimatorOutput {
        crate::core::EstimatorOutput {
            t,
            estimate: Some(estimate(t, sigma)),
            imu: Some(crate::types::ImuSample {
                t,
                specific_force: Vector3::new(0.0, 0.0, -9.81),
                gyro: Vector3::zeros(),
                attitude: nalgebra::UnitQuaternion::identity(),
            }),
            accel_bias: None,
            last_fused_capture: Some(last_fused_capture),
            initialisations: fusion.map_or(0, |f| f.initialisation),
            fusion,
        }
    }

    /// Why: in an abort, an estimate whose covariance has grown past the bound is dropped, but an
    /// estimate just initialised starts with a large covariance; dropping it too would keep the
    /// abort from ever re-acquiring. What: a new estimate above the bound is kept (and not flown),
    /// the same estimate once converged and grown again is dropped.
    #[test]
    fn an_abort_drops_a_grown_estimate_but_lets_a_new_one_converge() {
        use crate::core::guidance_step;
        use crate::estimator::FusionReport;
        let mut g = aborted(&cfg());
        let mut seen = None;
        let mut t = 0.0;
        let mut tick = |g: &mut Guidance, sigma: f64| {
            t += 0.05;
            let fusion = FusionReport {
                initialisation: 1,
                t_capture: t,
                markers: 4,
                rows: 16,
                nis: 16.0,
            };
            guidance_step(
                g,
                &mut seen,
                false,
                &estimator_output(t, sigma, t, Some(fusion)),
            )
            .0
        };
        for _ in 0..6 {
            let out = tick(&mut g, 0.5);
            assert!(!out.reset_estimator, "a converging estimate is kept");
            assert!(out.mode.is_none(), "and not flown");
        }
        assert!(!tick(&mut g, 0.01).reset_estimator);
        assert!(
            tick(&mut g, 0.5).reset_estimator,
            "a converged estimate that grew is dropped"
        );
    }

    /// Why: with vision trusted only from fusions of two lights or more (`min_fused_markers`),
    /// an initialisation reports no fusion, so in an abort a new estimate was stale from its
    /// first tick and dropped, the next one too, every frame (1552 resets in one flight of the
    /// lively deck: 23 of 200 landings ended aborted, never retrying). What: in an abort, a new
    /// estimate with its initialisation's capture time and no fusion yet is kept, is fresh
    /// through its first `lost_track_s`, and once that passes with no fusion it is dropped.
    #[test]
    fn an_abort_keeps_a_new_estimate_whose_initialisation_is_its_only_view() {
        use crate::core::guidance_step;
        let mut c = cfg();
        c.min_fused_markers = 2;
        let mut g = aborted(&c);
        let mut seen = None;
        let init_capture = 0.05;
        let tick = |g: &mut Guidance, seen: &mut Option<f64>, t: f64| {
            guidance_step(
                g,
                seen,
                false,
                &estimator_output(t, 0.01, init_capture, None),
            )
            .0
        };
        for k in 1..=19 {
            let out = tick(&mut g, &mut seen, init_capture + 0.05 * k as f64);
            assert!(!out.reset_estimator, "tick {k}: the new estimate is kept");
        }
        assert!(
            tick(&mut g, &mut seen, init_capture + 1.1).reset_estimator,
            "no fusion within lost_track_s: stale, dropped"
        );
    }

    fn committing_guidance() -> Guidance {
        committing_guidance_with(None, TouchdownModel::at(0.1))
    }

    fn committing_guidance_with(check: Option<ContactCheck>, td: TouchdownModel) -> Guidance {
        let mut c = cfg();
        c.contact_check = check;
        c.commit = Some(CommitConfig {
            height: 0.5,
            descent_s: 2.0,
            contact_s: Some(2.0),
            window_s: 0.5,
            max_heave_rate: 0.1,
            max_tilt_deg: 5.0,
            confidence: 0.99,
            max_wait_s: 3.0,
            prediction: PredictionConfig {
                sample_hz: 10.0,
                window_s: 10.0,
                min_history_s: 2.0,
                order: 4,
                observation_noise: [0.0; 3],
                integrated: [false; 3],
                baro_time_constant_s: None,
                trend_degree: [2; 3],
            },
        });
        let g = GuidanceConfig {
            k: 0.3,
            t_g: 8.0,
            touchdown_point: [0.0; 3],
            cg_height: 0.1,
        };
        Guidance::new(&c, &g, td).unwrap()
    }

    /// Approaches from 0.8 m to the commit height (0.45 m) by 3 s over estimate `e`.
    fn to_the_commit_height(g: &mut Guidance, e: &DeckEstimate) {
        step(g, 2.9, Some(e), Some(&rel(-0.8)), 2.9);
        step(g, 2.95, Some(e), Some(&rel(-0.8)), 2.95);
        step(g, 3.0, Some(e), Some(&rel(-0.45)), 3.0);
    }

    /// A predictor that has seen 3 s of a still, level deck 0.45 m below a hovering vehicle.
    fn seen_still(g: &mut Guidance) {
        seen_still_at(g, &nalgebra::Matrix3::identity());
    }

    /// The same with the deck held at attitude `r_id` (deck → NED).
    fn seen_still_at(g: &mut Guidance, r_id: &nalgebra::Matrix3<f64>) {
        let p = g.predictor.as_mut().unwrap();
        let level = nalgebra::Matrix3::identity();
        for k in 0..=600 {
            let t = k as f64 * 0.005;
            p.on_imu(t, &Vector3::new(0.0, 0.0, -crate::frames::G0), &level);
            p.on_estimate(t, 0.45, r_id);
        }
        assert!(p.ready());
    }

    /// Why: after a commit, a contact the last look refuses is one window missed, not a failed
    /// approach: the issue's design holds at the commit height and waits for the next window, and
    /// a full wave-off (climb, settle, approach again) costs a lively deck several windows. What:
    /// committed, the contact check at the switch refuses a rolling deck: back to waiting
    /// (`contact-check`, its numbers in the event), held at the commit height; no window is
    /// tested until the gap is back at the commit height, then the next commits; and the wait's
    /// clock runs on from its first arrival, so `max_wait_s` still waves off.
    #[test]
    fn a_refused_contact_after_a_commit_goes_around_to_the_commit_height() {
        let still = estimate(0.0, 0.01);
        let mut rolling = estimate(0.0, 0.01);
        rolling.x[RATE] = 1.0;
        let committed = || {
            let mut g = committing_guidance_with(
                Some(contact_check()),
                touchdown_at_half_a_metre_a_second(),
            );
            seen_still(&mut g);
            g.set_autonomy(true);
            prove(&mut g);
            to_the_commit_height(&mut g, &still);
            let (o, _) = step(&mut g, 3.0, Some(&still), Some(&rel(-0.45)), 3.0);
            assert_eq!(o.phase, Phase::Approach);
            let (o, ev) = step(&mut g, 3.1, Some(&rolling), Some(&rel(-0.09)), 3.1);
            assert_eq!(
                (o.phase, ev[0].reason),
                (Phase::Waiting, Reason::ContactCheck)
            );
            assert_eq!(ev[0].detail, g.last_contact.map(Decision::Contact));
            assert_eq!(
                o.mode,
                Some(ControlMode::Hold {
                    gap: Vector3::new(0.0, 0.0, -0.5)
                })
            );
            g
        };
        let mut g = committed();
        let tested = g.last_window.map(|w| w.t);
        let (o, ev) = step(&mut g, 3.2, Some(&still), Some(&rel(-0.2)), 3.2);
        assert!(o.phase == Phase::Waiting && ev.is_empty());
        assert_eq!(g.last_window.map(|w| w.t), tested, "no window tested below");
        let (o, ev) = step(&mut g, 3.4, Some(&still), Some(&rel(-0.46)), 3.4);
        assert_eq!(
            (o.phase, ev[0].reason),
            (Phase::Approach, Reason::Committed)
        );
        // Never back at the commit height: waved off 3 s after the first arrival.
        let mut g = committed();
        let (o, _) = step(&mut g, 5.9, Some(&still), Some(&rel(-0.2)), 5.9);
        assert_eq!(o.phase, Phase::Waiting);
        let (o, ev) = step(&mut g, 6.1, Some(&still), Some(&rel(-0.2)), 6.1);
        assert_eq!((o.phase, ev[0].reason), (Phase::Abort, Reason::WaveOff));
    }

    /// Why: a touchdown is only committed into a window the deck-motion forecast says is safe;
    /// without a forecast, or with none safe in time, the approach must wave off, never descend.
    /// What: the approach stops at the commit height and holds there over the spot; with no
    /// forecast it waves off after `max_wait_s`; over a deck the predictor has seen still, it
    /// commits at once and flies the final descent.
    #[test]
    fn the_approach_waits_at_the_commit_height_commits_or_waves_off() {
        let e = estimate(0.0, 0.01);
        // No forecast: wait, then wave off.
        let mut g = committing_guidance();
        g.set_autonomy(true);
        prove(&mut g);
        step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
        step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
        assert_eq!(g.phase(), Phase::Approach);
        let (o, ev) = step(&mut g, 0.2, Some(&e), Some(&rel(-0.45)), 0.2);
        assert_eq!(
            (o.phase, ev[0].reason),
            (Phase::Waiting, Reason::CommitHeight)
        );
        let (o, _) = step(&mut g, 0.3, Some(&e), Some(&rel(-0.45)), 0.3);
        assert_eq!(
            o.mode,
            Some(ControlMode::Hold {
                gap: Vector3::new(0.0, 0.0, -0.5)
            }),
            "holds over the spot at the commit height"
        );
        assert!(g.last_window.is_some_and(|w| !w.pass));
        let (o, _) = step(&mut g, 3.0, Some(&e), Some(&rel(-0.5)), 3.0);
        assert_eq!(o.phase, Phase::Waiting);
        let (o, ev) = step(&mut g, 3.3, Some(&e), Some(&rel(-0.5)), 3.3);
        assert_eq!((o.phase, ev[0].reason), (Phase::Abort, Reason::WaveOff));
        // A still deck, seen for 3 s: commit.
        let mut g = committing_guidance();
        seen_still(&mut g);
        g.set_autonomy(true);
        prove(&mut g);
        to_the_commit_height(&mut g, &e);
        assert_eq!(g.phase(), Phase::Waiting);
        let (o, ev) = step(&mut g, 3.0, Some(&e), Some(&rel(-0.45)), 3.0);
        assert_eq!(
            (o.phase, ev[0].reason),
            (Phase::Approach, Reason::Committed)
        );
        assert!(g.last_window.is_some_and(|w| w.pass));
        assert_eq!(ev[0].detail, g.last_window.map(Decision::Window));
        assert!(g.tau().is_active() && o.mode == Some(ControlMode::Follow));
        // Committed: the approach does not stop at the commit height again.
        let (o, _) = step(&mut g, 3.1, Some(&e), Some(&rel(-0.4)), 3.1);
        assert_eq!(o.phase, Phase::Approach);
    }

    /// Why: the touchdown criteria count the deck's tilt as its normal's angle from the vertical,
    /// roll and pitch together; a commit test of each alone opens windows on a deck rolled and
    /// pitched at once beyond the limit (the lively paper deck: committed at 8.5° each, met by
    /// the contact check at 9.5–12.3° of tilt, waved off four times a run). What: over a deck held
    /// still at roll 4° and pitch 4° (each below the 5° limit, tilted 5.66°) the window stays
    /// shut; at roll 4° and pitch 0 it opens.
    #[test]
    fn the_commit_test_counts_roll_and_pitch_together_as_tilt() {
        let e = estimate(0.0, 0.01);
        let window_after_still_deck = |roll_deg: f64, pitch_deg: f64| {
            let mut g = committing_guidance();
            let r_id =
                crate::frames::euler_to_r(roll_deg.to_radians(), pitch_deg.to_radians(), 0.3);
            seen_still_at(&mut g, &r_id);
            g.set_autonomy(true);
            prove(&mut g);
            to_the_commit_height(&mut g, &e);
            step(&mut g, 3.0, Some(&e), Some(&rel(-0.45)), 3.0);
            (g.phase(), g.last_window.unwrap())
        };
        let (phase, w) = window_after_still_deck(4.0, 4.0);
        let tilt = (4f64.to_radians().cos().powi(2)).acos().to_degrees();
        assert_eq!(phase, Phase::Waiting, "{w:?}");
        assert!(!w.pass && (w.tilt_bound_deg - tilt).abs() < 0.01, "{w:?}");
        let (phase, w) = window_after_still_deck(4.0, 0.0);
        assert_eq!(phase, Phase::Approach, "{w:?}");
        assert!(w.pass && (w.tilt_bound_deg - 4.0).abs() < 0.01, "{w:?}");
    }

    fn touchdown_at_half_a_metre_a_second() -> TouchdownModel {
        TouchdownModel {
            switch_gap: 0.1,
            speed: Some(0.5),
            damping_xy: 0.0,
        }
    }

    fn contact_check() -> ContactCheck {
        ContactCheck {
            final_gap: 0.05,
            max_vertical_speed: 1.2,
            max_horizontal_speed: 0.45,
            max_miss: 0.8,
            max_tilt_deg: 8.5,
            confidence: None,
        }
    }

    /// Why: near the deck the lights leave the view and the estimate coasts on its rates; a
    /// contact the nominal prediction passes may then be one the estimate cannot vouch for (a
    /// run landed on an 11.6° deck so). What: a contact 1 s away with a 4° tilt passes the
    /// nominal check; at 99 % it still passes with σ 0.1° and 0.1°/s, fails with σ 1.5° and
    /// 1.5°/s (its tilt bound 4° + 2.33 · 1.5 · √2°), and the miss and speeds are raised by their
    /// own σ;
    /// without a confidence the prediction is unchanged; a confidence outside (0.5, 1) is refused.
    #[test]
    fn the_contact_check_bounds_the_contact_by_the_estimates_sigma() {
        let td = touchdown_at_half_a_metre_a_second();
        let mut r = rel(-0.5);
        r.r_id = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), 4f64.to_radians())
            .into_inner();
        let nominal = contact_check().predict(&r, &Vector3::zeros(), &td);
        assert!(nominal.pass, "{nominal:?}");
        let sure = ContactCheck {
            confidence: Some(0.99),
            ..contact_check()
        };
        let sigma = |pos: f64, vel: f64, deg: f64| {
            let mut s = StateVector::zeros();
            s.fixed_rows_mut::<3>(POS).fill(pos);
            s.fixed_rows_mut::<3>(VEL).fill(vel);
            s.fixed_rows_mut::<3>(ATT).fill(deg.to_radians());
            s.fixed_rows_mut::<3>(RATE).fill(deg.to_radians());
            s
        };
        let z = normal_quantile(0.99);
        let small = sure.bounded(nominal, &sigma(0.01, 0.01, 0.1));
        assert!(small.pass, "{small:?}");
        let large = sure.bounded(nominal, &sigma(0.01, 0.01, 1.5));
        let want = nominal.tilt_deg + z * 1.5 * 2f64.sqrt();
        assert!(
            (large.tilt_deg - want).abs() < 1e-9 && !large.pass,
            "{large:?}"
        );
        assert!((large.miss - (nominal.miss + z * 0.02)).abs() < 1e-12);
        assert!((large.vertical_speed - (nominal.vertical_speed + z * 0.01)).abs() < 1e-12);
        assert_eq!(
            contact_check().bounded(nominal, &sigma(1.0, 1.0, 10.0)),
            nominal
        );
        for bad in [0.5, 1.0, f64::NAN] {
            let c = ContactCheck {
                confidence: Some(bad),
                ..contact_check()
            };
            assert!(c.validate().is_err(), "confidence {bad}");
        }
    }

    /// Why: the contact is what the criteria judge, so the check must predict it, not the state
    /// at the switch. What: 0.5 m above the target at 0.5 m/s the contact is 1 s away; a sideways
    /// drift of 0.6 m/s misses by its distance then, a deck rolling at 0.1 rad/s from 3° tilts
    /// 3° + 5.7°, a closing speed above the descent speed is kept, each against its limit.
    #[test]
    fn the_contact_check_predicts_the_contact() {
        let c = contact_check();
        let td = touchdown_at_half_a_metre_a_second();
        let mut r = rel(-0.5);
        r.position.x = 0.1;
        let still = c.predict(&r, &Vector3::zeros(), &td);
        assert!((still.t_c - 1.0).abs() < 1e-12 && still.pass, "{still:?}");
        assert!((still.miss - 0.1).abs() < 1e-12 && still.tilt_deg.abs() < 1e-9);
        r.velocity = Vector3::new(0.0, 0.4, 1.3);
        let p = c.predict(&r, &Vector3::zeros(), &td);
        assert!((p.miss - (0.1f64.powi(2) + 0.4f64.powi(2)).sqrt()).abs() < 1e-12);
        // A controller that damps the drift at 2/s travels (1 − e⁻²)/2 of it.
        let damped = TouchdownModel {
            damping_xy: 2.0,
            ..td
        };
        let p = c.predict(&r, &Vector3::zeros(), &damped);
        let travel = 0.4 * (1.0 - (-2.0f64).exp()) / 2.0;
        assert!((p.miss - (0.1f64.powi(2) + travel * travel).sqrt()).abs() < 1e-12);
        assert!((p.vertical_speed - 1.3).abs() < 1e-12 && !p.pass);
        // A deck rolled 3° about its x axis, rolling on at 0.1 rad/s.
        let mut r = rel(-0.5);
        r.r_id = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), 3f64.to_radians())
            .into_inner();
        let p = c.predict(&r, &Vector3::new(0.1, 0.0, 0.0), &td);
        let want = (3f64.to_radians() + 0.1f64).to_degrees();
        assert!((p.tilt_deg - want).abs() < 0.1, "{p:?} against {want}");
        assert!(!p.pass);
        let mut bad = contact_check();
        bad.max_miss = 0.0;
        let mut pc = cfg();
        pc.contact_check = Some(bad);
        let g = GuidanceConfig {
            k: 0.3,
            t_g: 8.0,
            touchdown_point: [0.0; 3],
            cg_height: 0.1,
        };
        assert!(matches!(
            Guidance::new(&pc, &g, td),
            Err(PhaseConfigError::Invalid("contact_check.max_miss", _))
        ));
        // The contact is timed by the touchdown controller's speed: none, no check.
        pc.contact_check = Some(contact_check());
        assert!(matches!(
            Guidance::new(&pc, &g, TouchdownModel::at(0.1)),
            Err(PhaseConfigError::Invalid("contact_check", _))
        ));
    }

    /// Why: a touchdown into a deck that is about to tilt or sway beyond the criteria must be
    /// waved off while climbing away is still possible, and only then. What: at the switch a
    /// tilting deck sends the approach to abort (`contact-check`) with a hold; a level deck goes
    /// to touchdown, and a check failing below `final_gap` does not stop it.
    #[test]
    fn a_failed_contact_check_waves_off_above_the_final_gap_only() {
        let with_check = || {
            let mut pc = cfg();
            pc.contact_check = Some(contact_check());
            let g = GuidanceConfig {
                k: 0.3,
                t_g: 8.0,
                touchdown_point: [0.0; 3],
                cg_height: 0.1,
            };
            let mut g = Guidance::new(&pc, &g, touchdown_at_half_a_metre_a_second()).unwrap();
            g.set_autonomy(true);
            prove(&mut g);
            g
        };
        let mut e = estimate(0.0, 0.01);
        // A deck rolling at 1 rad/s: 0.09 m above the target at 0.5 m/s is 0.18 s, 10.3°.
        e.x[RATE] = 1.0;
        let mut g = with_check();
        step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
        step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
        let (o, ev) = step(&mut g, 0.2, Some(&e), Some(&rel(-0.09)), 0.2);
        assert_eq!(
            (o.phase, ev[0].reason),
            (Phase::Abort, Reason::ContactCheck)
        );
        assert!(matches!(o.mode, Some(ControlMode::Hold { .. })), "{o:?}");
        assert!(g.last_contact.is_some_and(|p| !p.pass && p.tilt_deg > 8.5));
        // The event carries what the check saw (for `/phase`, STATUSTEXT and the FMU's logger).
        assert_eq!(ev[0].detail, g.last_contact.map(Decision::Contact));
        // A level, still deck: touchdown.
        let e = estimate(0.0, 0.01);
        let mut g = with_check();
        step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
        step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
        let (o, ev) = step(&mut g, 0.2, Some(&e), Some(&rel(-0.09)), 0.2);
        assert_eq!(
            (o.phase, ev[0].reason),
            (Phase::Touchdown, Reason::TouchdownGap)
        );
        // In touchdown the deck starts rolling: above the final gap, wave off …
        let mut rolling = estimate(0.0, 0.01);
        rolling.x[RATE] = 1.0;
        let (o, ev) = step(&mut g, 0.3, Some(&rolling), Some(&rel(-0.08)), 0.3);
        assert_eq!(
            (o.phase, ev[0].reason),
            (Phase::Abort, Reason::ContactCheck)
        );
        // … below it, go on.
        let mut g = with_check();
        step(&mut g, 0.0, Some(&e), Some(&rel(-0.8)), 0.0);
        step(&mut g, 0.1, Some(&e), Some(&rel(-0.8)), 0.1);
        step(&mut g, 0.2, Some(&e), Some(&rel(-0.09)), 0.2);
        let (o, ev) = step(&mut g, 0.3, Some(&rolling), Some(&rel(-0.04)), 0.3);
        assert_eq!(o.phase, Phase::Touchdown);
        assert!(ev.is_empty());
    }

    /// Why: the window must be tested at the time the contact will come, or a safe window is
    /// tested and an unsafe moment flown into. What: without `contact_s` the time is the tau
    /// descent's to the switch gap plus the touchdown at its speed; with neither, the config is
    /// refused by name.
    #[test]
    fn the_contact_time_is_the_descents_own() {
        let mut c = committing_guidance().cfg.clone();
        let commit = c.commit.as_mut().unwrap();
        commit.contact_s = None;
        commit.height = 0.5;
        commit.descent_s = 2.0;
        commit.window_s = 0.3;
        let g = GuidanceConfig {
            k: 0.3,
            t_g: 8.0,
            touchdown_point: [0.0; 3],
            cg_height: 0.1,
        };
        let gd = Guidance::new(&c, &g, touchdown_at_half_a_metre_a_second()).unwrap();
        let want = 2.0 * (1.0 - 0.2f64.powf(0.3)).sqrt() + 0.1 / 0.5;
        assert!(
            (gd.contact_time - want).abs() < 1e-12,
            "{}",
            gd.contact_time
        );
        assert!(matches!(
            Guidance::new(&c, &g, TouchdownModel::at(0.1)),
            Err(PhaseConfigError::Invalid("commit.contact_s", _))
        ));
    }

    /// Why: one light fused gives neither range nor attitude; an estimate fed only such fusions
    /// drifts on the IMU while its vision still looks fresh (an unsafe contact on the lively paper
    /// deck). What: with `min_fused_markers = 2`, fusions of one light do not keep vision fresh:
    /// the approach aborts on a lost track `lost_track_s` after the last fusion of two; with the
    /// default (1) the same fusions keep it going.
    #[test]
    fn fusions_of_too_few_lights_do_not_keep_vision_fresh() {
        let fusion = |t: f64, markers: usize| fusion_of(t, markers, 1);
        for (min, aborts) in [(2, true), (1, false)] {
            let mut c = cfg();
            c.min_fused_markers = min;
            let g = GuidanceConfig {
                k: 0.3,
                t_g: 8.0,
                touchdown_point: [0.0; 3],
                cg_height: 0.1,
            };
            let mut g = Guidance::new(&c, &g, TouchdownModel::at(0.1)).unwrap();
            g.set_autonomy(true);
            let e = estimate(0.0, 0.01);
            for k in 0..4 {
                g.on_fusion(&fusion(0.1 * k as f64, 4));
            }
            step(&mut g, 0.3, Some(&e), Some(&rel(-0.8)), 0.3);
            step(&mut g, 0.35, Some(&e), Some(&rel(-0.8)), 0.3);
            assert_eq!(g.phase(), Phase::Approach);
            // From here on one light a frame, every 0.1 s, for 2 s.
            let mut phase = g.phase();
            for k in 4..24 {
                let t = 0.1 * k as f64;
                g.on_fusion(&fusion(t, 1));
                phase = step(&mut g, t, Some(&e), Some(&rel(-0.8)), t).0.phase;
            }
            assert_eq!(phase == Phase::Abort, aborts, "min_fused_markers {min}");
        }
    }

    /// Why: fusions of one or two lights keep any pose, a wrong initialisation's from clutter
    /// among them; before flight such an estimate must not linger. What: an estimate fused one
    /// light a frame from its start is dropped once `lost_track_s` (1 s) has passed; one
    /// confirmed by a fusion of three lights is kept when it goes on with fewer.
    #[test]
    fn an_estimate_not_confirmed_by_three_lights_is_dropped_before_flight() {
        let fusion = |t: f64, markers: usize| fusion_of(t, markers, 1);
        for (first, dropped) in [(1, true), (3, false)] {
            let mut g = guidance();
            let e = estimate(0.0, 0.01);
            let mut reset_at = None;
            for k in 0..30 {
                let t = 0.1 * k as f64;
                g.on_fusion(&fusion(t, if k == 0 { first } else { 1 }));
                let (o, _) = step(&mut g, t, Some(&e), Some(&rel(-0.8)), t);
                if o.reset_estimator && reset_at.is_none() {
                    reset_at = Some(t);
                }
            }
            match (dropped, reset_at) {
                (true, Some(t)) => assert!((1.0..1.3).contains(&t), "dropped at {t}"),
                (false, None) => {}
                _ => panic!("first fusion of {first} lights: reset at {reset_at:?}"),
            }
        }
    }

    /// Why: a relock replaces the estimate an approach was flown on by an unproven one. What:
    /// in an approach, fusions of a newer initialisation wave off with `estimator-reset`.
    #[test]
    fn an_approach_waves_off_when_its_estimate_is_replaced() {
        let fusion = |t: f64, initialisation: u64| fusion_of(t, 4, initialisation);
        let mut g = guidance();
        g.set_autonomy(true);
        let e = estimate(0.0, 0.01);
        for k in 0..4 {
            g.on_fusion(&fusion(0.1 * k as f64, 1));
        }
        step(&mut g, 0.3, Some(&e), Some(&rel(-0.8)), 0.3);
        step(&mut g, 0.35, Some(&e), Some(&rel(-0.8)), 0.3);
        assert_eq!(g.phase(), Phase::Approach);
        g.on_fusion(&fusion(0.4, 1));
        step(&mut g, 0.4, Some(&e), Some(&rel(-0.8)), 0.4);
        assert_eq!(g.phase(), Phase::Approach);
        g.on_fusion(&fusion(0.45, 2));
        let (o, ev) = step(&mut g, 0.45, Some(&e), Some(&rel(-0.8)), 0.45);
        assert_eq!(o.phase, Phase::Abort);
        assert_eq!(ev[0].reason, Reason::EstimatorReset);
    }

    /// The logs' names are serde's (the flight log writes the serialised reason).
    #[test]
    fn reason_names_are_the_serialised_ones() {
        for r in [
            Reason::Converged,
            Reason::EstimateLost,
            Reason::AutonomyEnabled,
            Reason::AutonomyDisabled,
            Reason::TouchdownGap,
            Reason::Contact,
            Reason::LostTrack,
            Reason::Inconsistent,
            Reason::CovarianceTooLarge,
            Reason::Implausible,
            Reason::OperatorAbort,
            Reason::EstimatorReset,
            Reason::Retry,
            Reason::Escalation,
            Reason::CommitHeight,
            Reason::Committed,
            Reason::WaveOff,
            Reason::ContactCheck,
        ] {
            let v = toml::Value::try_from(std::collections::BTreeMap::from([("r", r)])).unwrap();
            assert_eq!(v["r"].as_str(), Some(r.name()), "{r:?}");
        }
    }

    #[test]
    fn chi_square_quantiles() {
        // Reference values: regularised incomplete gamma inverted by bisection.
        for (p, k, q, tol) in [
            (0.975, 600.0, 669.7692, 5e-4),
            (0.025, 600.0, 534.0186, 5e-4),
            (0.999, 16.0, 39.25235, 5e-3),
            (0.5, 12.0, 11.34032, 5e-3),
        ] {
            let v = chi2_quantile(p, k);
            assert!(
                (v - q).abs() / q < tol,
                "chi2({p}, {k}) = {v}, expected {q}"
            );
        }
        assert!((normal_quantile(0.975) - 1.959964).abs() < 1e-6);
    }
}
