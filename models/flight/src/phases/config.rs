//! The flight phases' configuration and its checks: the trust in an estimate, the abort, the
//! commit decision, the last look before contact (with its prediction of the contact) and the
//! touchdown model.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::control::RelativeKinematics;
use crate::deck_prediction::PredictionConfig;
use crate::guidance::GuidanceConfigError;
use crate::types::{ATT, POS, RATE, StateVector, VEL};

use super::events::*;
use super::monitor::normal_quantile;
use std::f64::consts::FRAC_PI_2;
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
    pub(super) fn validate(&self) -> Result<(), PhaseConfigError> {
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
    pub(super) fn validate(&self) -> Result<(), PhaseConfigError> {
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
    pub(super) fn contact_time(
        &self,
        k: f64,
        td: &TouchdownModel,
    ) -> Result<f64, PhaseConfigError> {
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
pub(super) fn all_positive(values: &[(&'static str, f64)]) -> Result<(), PhaseConfigError> {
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
pub(super) fn tilt_bound(roll: f64, pitch: f64) -> f64 {
    let c = roll.min(FRAC_PI_2).cos() * pitch.min(FRAC_PI_2).cos();
    c.clamp(-1.0, 1.0).acos()
}

/// After a go-around, the share of the commit height the gap must regain before a window is tested.
pub(super) const REGAINED: f64 = 0.9;

fn default_max_deck_tilt_deg() -> f64 {
    30.0
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PhaseConfigError {
    #[error(transparent)]
    Guidance(#[from] GuidanceConfigError),
    #[error("phases config: `{0}`: {1}")]
    Invalid(&'static str, String),
}
