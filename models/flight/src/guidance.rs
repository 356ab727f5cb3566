//! Tau guidance (Approach Trajectory Generation, (22)–(29)).
//!
//! A gap `χ` closes with `τ = χ/χ̇` and `τ̇ = k` (22). [`constant_tau_dot`] is the solution from a
//! nonzero initial closing rate, (23)–(25) corrected as in erratum 3. [`guided_gap`] is the
//! intrinsic guiding gap that starts at rest and closes in a fixed time `T_g`, (26)–(29) with
//! (29) corrected as in erratum 4. [`TauGuidance`] flies one guided gap per deck axis, all with the
//! same `k` and `T_g`, so the approach is a straight line in deck axes that reaches the target at
//! `T_g`.
//!
//! Table 1 (touchdown behaviour against `k`, see `PAPER-NOTES.md`) is shown numerically in the
//! tests for both forms.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::types::Setpoint;

/// One gap and its first two time derivatives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GapState {
    pub chi: f64,
    pub chi_dot: f64,
    pub chi_ddot: f64,
}

/// `c · base^e` for `base ≥ 0`, taking the limit at `base = 0` (`0` for `e > 0`, `c` for `e = 0`,
/// `±∞` for `e < 0`) and `0` whenever `c = 0`, so that no exponent of a zero base gives NaN.
fn scaled_pow(c: f64, base: f64, e: f64) -> f64 {
    if c == 0.0 {
        0.0
    } else if base > 0.0 {
        c * base.powf(e)
    } else if e > 0.0 {
        0.0
    } else if e == 0.0 {
        c
    } else {
        c.signum() * f64::INFINITY
    }
}

/// Constant tau-dot gap, (23)–(25) with erratum 3 (`χ₀` in the denominators, no leading `χ₀` in
/// (25)). With `b = 1 + k·χ̇₀·t/χ₀`:
///
/// * (23) `χ = χ₀·b^(1/k)`
/// * (24) `χ̇ = χ̇₀·b^((1−k)/k)`
/// * (25) `χ̈ = (χ̇₀²/χ₀)(1−k)·b^((1−2k)/k)`
///
/// A closing gap has `χ̇₀` of the opposite sign to `χ₀`; it meets the target at
/// `t_c = −χ₀/(k·χ̇₀)`, where `b = 0`. From then on (`b ≤ 0`) the gap holds at 0 at rest. A zero
/// gap `χ₀ = 0` stays at rest. `k` must be nonzero.
pub fn constant_tau_dot(chi0: f64, chi_dot0: f64, k: f64, t: f64) -> GapState {
    if chi0 == 0.0 {
        return GapState::default();
    }
    let b = 1.0 + k * chi_dot0 * t / chi0;
    if b <= 0.0 {
        return GapState::default();
    }
    GapState {
        chi: scaled_pow(chi0, b, 1.0 / k),
        chi_dot: scaled_pow(chi_dot0, b, (1.0 - k) / k),
        chi_ddot: scaled_pow(
            chi_dot0 * chi_dot0 / chi0 * (1.0 - k),
            b,
            (1.0 - 2.0 * k) / k,
        ),
    }
}

/// Intrinsic guided gap that starts at rest at `χ₀` and closes at `T_g`: (27), (28) and (29)
/// with erratum 4 (no spurious factor `t`). It satisfies (26), `χ/χ̇ = (k/2)(t − T_g²/t)`.
///
/// * (27) `χ = χ₀/T_g^(2/k) · (T_g² − t²)^(1/k)`
/// * (28) `χ̇ = −(2χ₀/(k·T_g^(2/k))) · t · (T_g² − t²)^((1−k)/k)`
/// * (29) `χ̈ = (2χ₀/(k·T_g^(2/k))) · ((2−k)/k·t² − T_g²) · (T_g² − t²)^((1−2k)/k)`
///
/// They are evaluated in the equivalent form with `u = t/T_g` and `s = 1 − u² = (1−u)(1+u)`,
/// `χ = χ₀·s^(1/k)`, `χ̇ = −(2χ₀·t/(k·T_g²))·s^((1−k)/k)`,
/// `χ̈ = (2χ₀/(k·T_g²))·((2−k)/k·u² − 1)·s^((1−2k)/k)`, which does not overflow `T_g^(2/k)` for
/// small `k`. Times before 0 are taken as 0 (the start, at rest); from `T_g` on the gap holds at 0
/// with zero velocity and acceleration. Requires `k > 0` and `T_g > 0`.
pub fn guided_gap(chi0: f64, k: f64, t_g: f64, t: f64) -> GapState {
    if t >= t_g {
        return GapState::default();
    }
    let t = t.max(0.0);
    let u = t / t_g;
    let s = (1.0 - u) * (1.0 + u);
    let c = 2.0 * chi0 / (k * t_g * t_g);
    GapState {
        chi: scaled_pow(chi0, s, 1.0 / k),
        chi_dot: scaled_pow(-c * t, s, (1.0 - k) / k),
        chi_ddot: scaled_pow(c * ((2.0 - k) / k * u * u - 1.0), s, (1.0 - 2.0 * k) / k),
    }
}

/// An invalid configuration value.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("guidance config: `{field}` = {value}: {reason}")]
pub struct GuidanceConfigError {
    pub field: &'static str,
    pub value: f64,
    pub reason: &'static str,
}

fn default_k() -> f64 {
    0.3
}

/// Tau guidance settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuidanceConfig {
    /// `τ̇ = k` of the guided gap, same in every deck axis; the paper flies 0.3 (default). Must be
    /// in `(0, 1]`: for `k < 0.5` the touchdown velocity and acceleration both go to 0, for
    /// `0.5 < k < 1` the acceleration is unbounded at touchdown, `k = 1` touches at `−2χ₀/T_g`
    /// and `k > 1` is rejected (unbounded velocity).
    #[serde(default = "default_k")]
    pub k: f64,
    /// Time to close the gap, `T_g` in (26)–(29), s. Must be > 0.
    pub t_g: f64,
    /// Point of the deck, in deck coordinates, that the landing gear should meet, m; usually the
    /// deck origin `[0, 0, 0]` (default).
    #[serde(default)]
    pub touchdown_point: [f64; 3],
    /// Height of the vehicle CG above the deck when landed (landing-gear height), m. Must be ≥ 0.
    pub cg_height: f64,
}

impl GuidanceConfig {
    /// Checks every field; the first bad one is reported.
    pub fn validate(&self) -> Result<(), GuidanceConfigError> {
        let bad = |field, value, reason| {
            Err(GuidanceConfigError {
                field,
                value,
                reason,
            })
        };
        if !self.k.is_finite() || self.k <= 0.0 || self.k > 1.0 {
            return bad("k", self.k, "must be finite and in (0, 1]");
        }
        if !self.t_g.is_finite() || self.t_g <= 0.0 {
            return bad("t_g", self.t_g, "must be finite and > 0");
        }
        if let Some(&v) = self.touchdown_point.iter().find(|v| !v.is_finite()) {
            return bad("touchdown_point", v, "must be finite");
        }
        if !self.cg_height.is_finite() || self.cg_height < 0.0 {
            return bad("cg_height", self.cg_height, "must be finite and ≥ 0");
        }
        Ok(())
    }

    /// Where the CG is when landed on the touchdown point, deck coordinates:
    /// `touchdown_point + (0, 0, −cg_height)` (deck `z` is down).
    pub fn target_point(&self) -> Vector3<f64> {
        Vector3::from(self.touchdown_point) - Vector3::new(0.0, 0.0, self.cg_height)
    }
}

/// Tau guidance to the touchdown target: one [`guided_gap`] per deck axis, started from the
/// vehicle's gap at [`TauGuidance::start`] and closing together at `T_g`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TauGuidance {
    cfg: GuidanceConfig,
    /// Start time, when active.
    t0: Option<f64>,
    /// Vehicle CG relative to the target at the start, deck axes.
    gap0: Vector3<f64>,
    /// This trajectory's `T_g` when not the configured one (a committed final descent).
    #[serde(default)]
    t_g: Option<f64>,
}

impl TauGuidance {
    pub fn new(cfg: GuidanceConfig) -> Result<Self, GuidanceConfigError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            t0: None,
            gap0: Vector3::zeros(),
            t_g: None,
        })
    }

    pub fn config(&self) -> &GuidanceConfig {
        &self.cfg
    }

    /// Starts a trajectory at time `t` from `gap0`, the vehicle CG relative to
    /// [`target_point`](Self::target_point), deck axes. A non-finite `t` or `gap0` leaves the
    /// guidance inactive (check [`is_active`](Self::is_active)).
    pub fn start(&mut self, t: f64, gap0: Vector3<f64>) {
        self.start_over(t, gap0, self.cfg.t_g);
    }

    /// [`start`](Self::start) with its own duration `t_g` (s, > 0).
    pub fn start_over(&mut self, t: f64, gap0: Vector3<f64>, t_g: f64) {
        if t.is_finite() && gap0.iter().all(|v| v.is_finite()) && t_g.is_finite() && t_g > 0.0 {
            self.t0 = Some(t);
            self.gap0 = gap0;
            self.t_g = (t_g != self.cfg.t_g).then_some(t_g);
        } else {
            self.stop();
        }
    }

    pub fn stop(&mut self) {
        self.t0 = None;
    }

    pub fn is_active(&self) -> bool {
        self.t0.is_some()
    }

    /// Gap at the start, deck axes.
    pub fn initial_gap(&self) -> Vector3<f64> {
        self.gap0
    }

    /// Time since the start, when active (negative before it).
    pub fn elapsed(&self, t: f64) -> Option<f64> {
        self.t0.map(|t0| t - t0)
    }

    /// The trajectory point at time `t`: vehicle CG position, velocity and acceleration relative to
    /// the target, deck axes. Before the start it is the start point at rest; from `T_g` on it
    /// holds at the target. `None` when inactive.
    pub fn setpoint(&self, t: f64) -> Option<Setpoint> {
        let tau = self.elapsed(t)?;
        let mut sp = Setpoint {
            t,
            ..Setpoint::default()
        };
        for i in 0..3 {
            let t_g = self.t_g.unwrap_or(self.cfg.t_g);
            let g = guided_gap(self.gap0[i], self.cfg.k, t_g, tau);
            sp.position[i] = g.chi;
            sp.velocity[i] = g.chi_dot;
            sp.acceleration[i] = g.chi_ddot;
        }
        Some(sp)
    }

    /// The CG target, deck coordinates: `touchdown_point + (0, 0, −cg_height)`.
    pub fn target_point(&self) -> Vector3<f64> {
        self.cfg.target_point()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const KS: [f64; 5] = [0.2, 0.3, 0.5, 0.7, 1.0];
    const CHI0: f64 = 1.5;
    const TG: f64 = 8.0;

    fn close(a: f64, b: f64, rel: f64, abs: f64) -> bool {
        (a - b).abs() <= abs + rel * a.abs().max(b.abs())
    }

    /// (28) and corrected (29) against central differences of (27).
    #[test]
    fn guided_gap_derivatives_match_finite_differences() {
        let h = 1e-4;
        for &k in &KS {
            for i in 1..=95 {
                let t = TG * i as f64 / 100.0;
                let g = |t| guided_gap(CHI0, k, TG, t).chi;
                let fd1 = (g(t + h) - g(t - h)) / (2.0 * h);
                let fd2 = (g(t + h) - 2.0 * g(t) + g(t - h)) / (h * h);
                let s = guided_gap(CHI0, k, TG, t);
                assert!(
                    close(s.chi_dot, fd1, 1e-6, 1e-9),
                    "k {k} t {t}: {s:?} fd {fd1}"
                );
                assert!(
                    close(s.chi_ddot, fd2, 1e-4, 1e-6),
                    "k {k} t {t}: {s:?} fd {fd2}"
                );
            }
        }
    }

    /// The printed (29) (with the extra `t`) is not the derivative of (28): erratum 4.
    #[test]
    fn printed_29_is_wrong() {
        let (k, t) = (0.3, 2.0);
        let printed = 2.0 * CHI0 / TG.powf(2.0 / k) / k
            * t
            * ((2.0 - k) / k * t * t - TG * TG)
            * (TG * TG - t * t).powf((1.0 - 2.0 * k) / k);
        let right = guided_gap(CHI0, k, TG, t).chi_ddot;
        assert!((printed - right).abs() > 0.1 * right.abs());
        // The literal form of (27)–(29) agrees with the normalised one used in the code.
        let c = 2.0 * CHI0 / (k * TG.powf(2.0 / k));
        let chi = CHI0 / TG.powf(2.0 / k) * (TG * TG - t * t).powf(1.0 / k);
        let chi_dot = -c * t * (TG * TG - t * t).powf((1.0 - k) / k);
        let chi_ddot =
            c * ((2.0 - k) / k * t * t - TG * TG) * (TG * TG - t * t).powf((1.0 - 2.0 * k) / k);
        let g = guided_gap(CHI0, k, TG, t);
        assert!(close(g.chi, chi, 1e-12, 0.0));
        assert!(close(g.chi_dot, chi_dot, 1e-12, 0.0));
        assert!(close(g.chi_ddot, chi_ddot, 1e-12, 0.0));
    }

    /// (26): `χ/χ̇ = (k/2)(t − T_g²/t)`, and the gap starts at rest at `χ₀`.
    #[test]
    fn guided_gap_satisfies_26() {
        for &k in &KS {
            let g0 = guided_gap(CHI0, k, TG, 0.0);
            assert_eq!((g0.chi, g0.chi_dot), (CHI0, 0.0));
            assert!(close(g0.chi_ddot, -2.0 * CHI0 / (k * TG * TG), 1e-12, 0.0));
            for i in 1..100 {
                let t = TG * i as f64 / 100.0;
                let g = guided_gap(CHI0, k, TG, t);
                let want = 0.5 * k * (t - TG * TG / t);
                assert!(close(g.chi / g.chi_dot, want, 1e-10, 1e-12), "k {k} t {t}");
            }
        }
    }

    /// (24), corrected (25) against central differences of corrected (23), and `τ̇ = k` (22).
    #[test]
    fn constant_tau_dot_derivatives_match_finite_differences() {
        let chi_dot0 = -0.5;
        let h = 1e-4;
        for &k in &[0.2, 0.3, 0.5, 0.7, 1.0, 1.5] {
            let t_c = -CHI0 / (k * chi_dot0);
            for i in 1..=95 {
                let t = t_c * i as f64 / 100.0;
                let g = |t| constant_tau_dot(CHI0, chi_dot0, k, t);
                let fd1 = (g(t + h).chi - g(t - h).chi) / (2.0 * h);
                let fd2 = (g(t + h).chi - 2.0 * g(t).chi + g(t - h).chi) / (h * h);
                let s = g(t);
                assert!(
                    close(s.chi_dot, fd1, 1e-6, 1e-9),
                    "k {k} t {t}: {s:?} fd {fd1}"
                );
                assert!(
                    close(s.chi_ddot, fd2, 1e-4, 1e-6),
                    "k {k} t {t}: {s:?} fd {fd2}"
                );
                let tau = |s: GapState| s.chi / s.chi_dot;
                let tau_dot = (tau(g(t + h)) - tau(g(t - h))) / (2.0 * h);
                assert!(close(tau_dot, k, 1e-6, 1e-9), "k {k} t {t}: τ̇ {tau_dot}");
            }
            let s0 = constant_tau_dot(CHI0, chi_dot0, k, 0.0);
            assert_eq!((s0.chi, s0.chi_dot), (CHI0, chi_dot0));
            assert_eq!(
                constant_tau_dot(CHI0, chi_dot0, k, t_c + 0.1),
                GapState::default()
            );
        }
    }

    /// Times approaching the contact time `t_c` from below: `t_c(1 − 10⁻ⁿ)`.
    fn approach(t_c: f64) -> impl Iterator<Item = f64> {
        (3..=9).map(move |n| t_c * (1.0 - 10f64.powi(-n)))
    }

    /// Slope of `log|f|` against `log(t_c − t)` between the last two approach points: the power
    /// with which `f` goes to 0 (> 0), to a constant (0) or to infinity (< 0) at contact.
    fn contact_power(t_c: f64, f: impl Fn(f64) -> f64) -> f64 {
        let (t1, t2) = (t_c * (1.0 - 1e-8), t_c * (1.0 - 1e-9));
        (f(t2).abs().ln() - f(t1).abs().ln()) / ((t_c - t2).ln() - (t_c - t1).ln())
    }

    /// Table 1 for the guided gap (27)–(29), as PAPER-NOTES states it: touchdown velocity → 0 for
    /// every 0 < k < 1; acceleration → 0 for k < 0.5, → 8χ₀/T_g² at k = 0.5, unbounded for
    /// 0.5 < k < 1; at k = 1, velocity −2χ₀/T_g and constant acceleration −2χ₀/T_g².
    #[test]
    fn table_1_guided_gap() {
        let g = |k, t| guided_gap(CHI0, k, TG, t);
        for &k in &[0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.9] {
            // Near T_g, χ̇ ∝ (T_g − t)^((1−k)/k) and χ̈ ∝ (T_g − t)^((1−2k)/k).
            let pv = contact_power(TG, |t| g(k, t).chi_dot);
            assert!(
                close(pv, (1.0 - k) / k, 1e-6, 1e-6),
                "k {k}: velocity power {pv}"
            );
            let speeds: Vec<f64> = approach(TG).map(|t| g(k, t).chi_dot.abs()).collect();
            assert!(speeds.windows(2).all(|w| w[1] < w[0]), "k {k}: {speeds:?}");
            let pa = contact_power(TG, |t| g(k, t).chi_ddot);
            assert!(
                close(pa, (1.0 - 2.0 * k) / k, 1e-5, 1e-6),
                "k {k}: accel power {pa}"
            );
        }
        // Values at t = T_g(1 − 10⁻⁹).
        let t = TG * (1.0 - 1e-9);
        assert!(g(0.3, t).chi_dot.abs() < 1e-15 && g(0.3, t).chi_ddot.abs() < 1e-9);
        assert!(g(0.45, t).chi_ddot.abs() < 1e-1);
        assert!(close(g(0.5, t).chi_ddot, 8.0 * CHI0 / (TG * TG), 1e-8, 0.0));
        assert!(g(0.5, t).chi_dot.abs() < 1e-7);
        assert!(
            g(0.7, t).chi_ddot > 1e3 * CHI0 / (TG * TG),
            "{:?}",
            g(0.7, t)
        );
        // k = 1: constant acceleration, touchdown at −2χ₀/T_g.
        for i in 0..100 {
            let s = g(1.0, TG * i as f64 / 100.0);
            assert!(close(s.chi_ddot, -2.0 * CHI0 / (TG * TG), 1e-12, 0.0));
        }
        assert!(close(g(1.0, t).chi_dot, -2.0 * CHI0 / TG, 1e-8, 0.0));
        // At and after T_g the gap holds at rest, never NaN.
        for &k in &[0.2, 0.5, 0.7, 1.0] {
            assert_eq!(g(k, TG), GapState::default());
            assert_eq!(g(k, TG + 3.0), GapState::default());
        }
    }

    /// A double integrator follows a constant tau-dot profile (feed-forward + PD) with its
    /// acceleration limited to `±a_max`; returns its speed when it reaches the gap 0, or at the
    /// profile's contact time `t_c` if it has not crossed by then (then with its gap, else 0).
    fn bounded_touchdown(k: f64, chi_dot0: f64, a_max: f64) -> (f64, f64) {
        let (dt, kp, kd) = (1e-5, 4.0, 4.0);
        let (mut x, mut v, mut t) = (CHI0, chi_dot0, 0.0);
        let t_c = -CHI0 / (k * chi_dot0);
        while t < t_c {
            let r = constant_tau_dot(CHI0, chi_dot0, k, t);
            let u = (r.chi_ddot + kp * (r.chi - x) + kd * (r.chi_dot - v)).clamp(-a_max, a_max);
            let x_next = x + v * dt + 0.5 * u * dt * dt;
            if x_next <= 0.0 {
                // Speed at the crossing under constant acceleration u.
                return ((v * v - 2.0 * u * x).max(0.0).sqrt(), 0.0);
            }
            x = x_next;
            v += u * dt;
            t += dt;
        }
        (v.abs(), x)
    }

    fn bounded_touchdown_speed(k: f64, chi_dot0: f64, a_max: f64) -> f64 {
        let (speed, gap) = bounded_touchdown(k, chi_dot0, a_max);
        assert!(gap.abs() < 1e-6, "k {k}: gap {gap} at contact time");
        speed
    }

    /// Table 1 for the constant tau-dot form (23)–(25), the table's own subject.
    ///
    /// Mathematically, for 0 < k < 1, χ̇ → 0 at contact with power (1−k)/k; χ̈ → 0 for k < 0.5
    /// and → ∞ for 0.5 < k < 1; k = 1 keeps χ̇ = χ̇₀, χ̈ = 0; k > 1 has χ̇ → ∞.
    ///
    /// With a deceleration limit `a`, a profile with 0.5 < k < 1 saturates when
    /// `(χ̇₀²/χ₀)(1−k)·b^((1−2k)/k) = a`, i.e. at `b* = (a·χ₀/(χ̇₀²(1−k)))^(k/(1−2k))`, with speed
    /// `v* = χ̇₀·b*^((1−k)/k)` and gap `χ* = χ₀·b*^(1/k)`. On the profile `v²/(2χ) = a/(2(1−k))`,
    /// so braking at `a` from there reaches the deck at `v_td² = v*² − 2aχ* = v*²(2k − 1) > 0`.
    #[test]
    fn table_1_constant_tau_dot() {
        let chi_dot0 = -0.5;
        let a_max = 0.5;
        let t_c = |k: f64| -CHI0 / (k * chi_dot0);
        let g = |k, t| constant_tau_dot(CHI0, chi_dot0, k, t);
        for &k in &[0.2, 0.3, 0.4, 0.6, 0.7, 0.9, 1.5, 2.0] {
            let pv = contact_power(t_c(k), |t| g(k, t).chi_dot);
            assert!(
                close(pv, (1.0 - k) / k, 1e-5, 1e-6),
                "k {k}: velocity power {pv}"
            );
            let pa = contact_power(t_c(k), |t| g(k, t).chi_ddot);
            assert!(
                close(pa, (1.0 - 2.0 * k) / k, 1e-5, 1e-6),
                "k {k}: accel power {pa}"
            );
        }
        let near = |k| g(k, t_c(k) * (1.0 - 1e-9));
        // 0 < k < 0.5: velocity and acceleration both go to 0.
        assert!(near(0.3).chi_dot.abs() < 1e-9 && near(0.3).chi_ddot.abs() < 1e-6);
        // 0.5 < k < 1: velocity goes to 0, acceleration is unbounded.
        assert!(near(0.7).chi_dot.abs() < 1e-3 && near(0.7).chi_ddot > 1e3);
        // k = 1: χ̇ = χ̇₀ throughout, χ̈ = 0.
        assert_eq!((near(1.0).chi_dot, near(1.0).chi_ddot), (chi_dot0, 0.0));
        // k > 1: unbounded velocity.
        assert!(near(1.5).chi_dot.abs() > 100.0 * chi_dot0.abs());

        // Bounded deceleration. The k < 0.5 profile needs at most (χ̇₀²/χ₀)(1−k) (at t = 0),
        // below a_max: it lands at rest.
        assert!(chi_dot0 * chi_dot0 / CHI0 * 0.7 < a_max);
        assert!(bounded_touchdown_speed(0.3, chi_dot0, a_max) < 2e-3);
        // 0.5 < k < 1 touches down at v*·sqrt(2k − 1) > 0.
        for &k in &[0.6, 0.7, 0.9] {
            let b_star =
                (a_max * CHI0 / (chi_dot0 * chi_dot0 * (1.0 - k))).powf(k / (1.0 - 2.0 * k));
            let v_star = chi_dot0.abs() * b_star.powf((1.0 - k) / k);
            let want = v_star * (2.0 * k - 1.0).sqrt();
            let got = bounded_touchdown_speed(k, chi_dot0, a_max);
            assert!(
                want > 1e-3 && close(got, want, 0.02, 1e-5),
                "k {k}: {got} vs {want}"
            );
        }
        // k = 0.7 by hand: b* = 10^(−1.75), v* ≈ 0.0889, v_td ≈ 0.0562 m/s.
        assert!(close(
            bounded_touchdown_speed(0.7, chi_dot0, a_max),
            0.0562,
            0.02,
            0.0
        ));
        // k = 1 touches down at χ̇₀.
        let v1 = bounded_touchdown_speed(1.0, chi_dot0, a_max);
        assert!(close(v1, chi_dot0.abs(), 1e-6, 0.0), "{v1}");
    }

    fn cfg() -> GuidanceConfig {
        GuidanceConfig {
            k: 0.3,
            t_g: TG,
            touchdown_point: [0.1, -0.2, 0.0],
            cg_height: 0.15,
        }
    }

    #[test]
    fn axes_close_together_on_a_straight_line() {
        let mut g = TauGuidance::new(cfg()).unwrap();
        assert!(g.setpoint(0.0).is_none());
        let t0 = 3.0;
        let gap0 = Vector3::new(0.4, -0.3, -1.5);
        g.start(t0, gap0);
        assert!(g.is_active());
        assert_eq!(g.setpoint(t0).unwrap().position, gap0);
        for i in 1..100 {
            let t = t0 + TG * i as f64 / 100.0;
            let sp = g.setpoint(t).unwrap();
            // Straight line: every quantity is parallel to gap0.
            for v in [sp.position, sp.velocity, sp.acceleration] {
                assert!(v.cross(&gap0).norm() <= 1e-12 * v.norm().max(1e-300));
            }
            let frac = sp.position.norm() / gap0.norm();
            assert!((0.0..1.0).contains(&frac));
        }
        let near = g.setpoint(t0 + TG - 1e-6).unwrap();
        assert!(near.position.norm() < 1e-12 && near.velocity.norm() < 1e-9);
        let end = g.setpoint(t0 + TG).unwrap();
        assert_eq!(end.position, Vector3::zeros());
        assert_eq!(end.velocity, Vector3::zeros());
        assert_eq!(g.elapsed(t0 + 2.0), Some(2.0));
        assert_eq!(g.target_point(), Vector3::new(0.1, -0.2, -0.15));
        g.stop();
        assert!(!g.is_active() && g.setpoint(t0).is_none());
        g.start(f64::NAN, gap0);
        assert!(!g.is_active());
    }

    #[test]
    fn config_validation_and_serde() {
        assert!(cfg().validate().is_ok());
        for (f, bad) in [
            ("k", GuidanceConfig { k: 0.0, ..cfg() }),
            ("k", GuidanceConfig { k: -0.3, ..cfg() }),
            (
                "k",
                GuidanceConfig {
                    k: f64::NAN,
                    ..cfg()
                },
            ),
            ("k", GuidanceConfig { k: 1.5, ..cfg() }),
            ("t_g", GuidanceConfig { t_g: 0.0, ..cfg() }),
            (
                "t_g",
                GuidanceConfig {
                    t_g: f64::INFINITY,
                    ..cfg()
                },
            ),
            (
                "touchdown_point",
                GuidanceConfig {
                    touchdown_point: [0.0, f64::NAN, 0.0],
                    ..cfg()
                },
            ),
            (
                "cg_height",
                GuidanceConfig {
                    cg_height: -0.1,
                    ..cfg()
                },
            ),
        ] {
            let e = bad.validate().unwrap_err();
            assert_eq!(e.field, f);
            assert!(TauGuidance::new(bad).is_err());
            assert!(e.to_string().contains(f));
        }
        let c = from_pairs(&[("t_g", 8.0), ("cg_height", 0.1)]).unwrap();
        assert_eq!((c.k, c.touchdown_point), (0.3, [0.0; 3]));
        assert!(from_pairs(&[("t_g", 8.0), ("cg_height", 0.1), ("tg", 1.0)]).is_err());
    }

    /// Deserializes a config from flat `(key, number)` pairs.
    fn from_pairs(
        pairs: &[(&'static str, f64)],
    ) -> Result<GuidanceConfig, serde::de::value::Error> {
        use serde::de::value::MapDeserializer;
        GuidanceConfig::deserialize(MapDeserializer::new(pairs.iter().copied()))
    }
}
