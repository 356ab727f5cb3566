//! The irregular sea: the ship's configuration and its response operators ([`Rao`]), the JONSWAP
//! spectrum, each wave component's response at the encounter frequency, and the significant
//! amplitudes of the motion from the spectrum.

use std::f64::consts::TAU;

use nalgebra::{Complex, Vector3};
use serde::{Deserialize, Serialize};

use deckland_flight::frames::G0;

// `DeckError` is `deck::DeckError` (an alias of `ConfigError`), named from its source so that
// this module does not import from `deck`, which re-exports it.
use crate::config_checks::{
    ConfigError as DeckError, check, check_finite, check_non_negative, check_positive,
};

/// Second-order response of one ship degree of freedom to its wave excitation:
/// `gain / (1 − r² + 2jζr)` with `r = ω_e / ω_n`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rao {
    /// Response per unit excitation at low frequency.
    pub gain: f64,
    /// Undamped natural period, s.
    pub natural_period: f64,
    /// Damping ratio (0 < ζ).
    pub damping_ratio: f64,
}

impl Rao {
    fn response(&self, omega: f64) -> Complex<f64> {
        let r = omega * self.natural_period / TAU;
        Complex::new(self.gain, 0.0) / Complex::new(1.0 - r * r, 2.0 * self.damping_ratio * r)
    }
}

/// A ship under way in a long-crested irregular sea. Each wave component of a JONSWAP spectrum
/// excites the six degrees of freedom through the wave kinematics averaged over the ship length
/// (heave: mean elevation; pitch, roll: least-squares wave slope; surge, sway: orbital
/// displacement; yaw: slope of the sway displacement), each through its own [`Rao`], at the
/// encounter frequency. The default RAOs are for a ≈ 50 m patrol vessel: heave and pitch natural
/// period 5.5 s, heavily damped (ζ = 0.3), heave gain 1 (the ship follows long waves), pitch gain
/// 0.6 (the hull does not follow the full slope); roll 9 s, lightly damped (ζ = 0.1, bilge
/// keels), gain 0.7 (effective wave slope coefficient); surge, sway, yaw have no restoring force
/// and are modelled as a well-damped low-pass (3–4 s, ζ = 0.7) with gain 0.2–0.3. In sea state 4
/// this gives 2° significant pitch in head seas, 7° roll in beam seas and about 1–1.4 m of
/// helideck heave (see the tests).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IrregularSeaConfig {
    /// Mean NED position of the deck reference point at `t = 0`, m.
    #[serde(default)]
    pub position: [f64; 3],
    /// Ship length between perpendiculars, m.
    pub length: f64,
    /// Ship heading, deg.
    #[serde(default)]
    pub heading_deg: f64,
    /// Forward speed through the water, m/s.
    #[serde(default)]
    pub speed: f64,
    /// Deck reference point from the ship's centre of gravity, ship (FRD) axes, m.
    #[serde(default)]
    pub deck_offset: [f64; 3],
    /// Significant wave height, m.
    pub hs: f64,
    /// Peak period, s.
    pub tp: f64,
    /// JONSWAP peak enhancement factor (1 = Pierson–Moskowitz).
    #[serde(default = "default_gamma")]
    pub gamma: f64,
    /// Where the waves come from, relative to the bow, clockwise, deg (0 head, 90 starboard beam,
    /// 180 following seas).
    #[serde(default)]
    pub wave_direction_deg: f64,
    /// Number of wave frequency components.
    #[serde(default = "default_components")]
    pub components: usize,
    /// Wave frequency band `[min, max]`, rad/s; default `[0.5, 3]·ω_p`.
    #[serde(default)]
    pub omega_band: Option<[f64; 2]>,
    /// Surge response to the orbital displacement along the ship.
    #[serde(default = "default_surge_rao")]
    pub surge: Rao,
    /// Sway response to the orbital displacement across the ship.
    #[serde(default = "default_sway_rao")]
    pub sway: Rao,
    /// Heave response to the length-averaged elevation.
    #[serde(default = "default_heave_rao")]
    pub heave: Rao,
    /// Roll response to the transverse wave slope.
    #[serde(default = "default_roll_rao")]
    pub roll: Rao,
    /// Pitch response to the length-averaged longitudinal wave slope.
    #[serde(default = "default_pitch_rao")]
    pub pitch: Rao,
    /// Yaw response to the slope of the sway displacement along the ship.
    #[serde(default = "default_yaw_rao")]
    pub yaw: Rao,
}

fn default_gamma() -> f64 {
    3.3
}
fn default_components() -> usize {
    60
}
fn rao(gain: f64, natural_period: f64, damping_ratio: f64) -> Rao {
    Rao {
        gain,
        natural_period,
        damping_ratio,
    }
}
fn default_surge_rao() -> Rao {
    rao(0.2, 3.0, 0.7)
}
fn default_sway_rao() -> Rao {
    rao(0.3, 3.0, 0.7)
}
fn default_heave_rao() -> Rao {
    rao(1.0, 5.5, 0.3)
}
fn default_roll_rao() -> Rao {
    rao(0.7, 9.0, 0.1)
}
fn default_pitch_rao() -> Rao {
    rao(0.6, 5.5, 0.3)
}
fn default_yaw_rao() -> Rao {
    rao(0.2, 4.0, 0.7)
}

impl IrregularSeaConfig {
    /// Sea state 4 (Hs 1.9 m, Tp 8.8 s) on a 50 m vessel at 5 m/s, waves 60° off the starboard
    /// bow, helideck 15 m aft of and 4 m above the centre of gravity.
    pub fn sea_state_4() -> Self {
        IrregularSeaConfig {
            position: [0.0; 3],
            length: 50.0,
            heading_deg: 0.0,
            speed: 5.0,
            deck_offset: [-15.0, 0.0, -4.0],
            hs: 1.9,
            tp: 8.8,
            gamma: default_gamma(),
            wave_direction_deg: 60.0,
            components: default_components(),
            omega_band: None,
            surge: default_surge_rao(),
            sway: default_sway_rao(),
            heave: default_heave_rao(),
            roll: default_roll_rao(),
            pitch: default_pitch_rao(),
            yaw: default_yaw_rao(),
        }
    }

    pub(super) fn validate(&self) -> Result<(), DeckError> {
        check_finite("irregular-sea.position", &self.position)?;
        check_finite("irregular-sea.deck_offset", &self.deck_offset)?;
        check_positive("irregular-sea.length", self.length)?;
        check_finite("irregular-sea.heading_deg", &[self.heading_deg])?;
        check_non_negative(&[("irregular-sea.speed", self.speed)])?;
        check_non_negative(&[("irregular-sea.hs", self.hs)])?;
        check_positive("irregular-sea.tp", self.tp)?;
        check(
            self.gamma.is_finite() && (1.0..=10.0).contains(&self.gamma),
            "irregular-sea.gamma",
            self.gamma,
            "must be in [1, 10]",
        )?;
        check_finite(
            "irregular-sea.wave_direction_deg",
            &[self.wave_direction_deg],
        )?;
        check(
            (1..=10_000).contains(&self.components),
            "irregular-sea.components",
            self.components as f64,
            "must be in 1..=10000",
        )?;
        if let Some([lo, hi]) = self.omega_band {
            check_positive("irregular-sea.omega_band", lo)?;
            check(
                hi.is_finite() && hi > lo,
                "irregular-sea.omega_band",
                hi,
                "upper bound must be finite and above the lower",
            )?;
        }
        let raos = [
            ("irregular-sea.surge", &self.surge),
            ("irregular-sea.sway", &self.sway),
            ("irregular-sea.heave", &self.heave),
            ("irregular-sea.roll", &self.roll),
            ("irregular-sea.pitch", &self.pitch),
            ("irregular-sea.yaw", &self.yaw),
        ];
        for (field, r) in raos {
            check_finite(field, &[r.gain])?;
            check_positive(field, r.natural_period)?;
            check_positive(field, r.damping_ratio)?;
        }
        Ok(())
    }

    fn peak_frequency(&self) -> f64 {
        TAU / self.tp
    }

    pub(super) fn band(&self) -> [f64; 2] {
        let wp = self.peak_frequency();
        self.omega_band.unwrap_or([0.5 * wp, 3.0 * wp])
    }

    /// JONSWAP shape (unnormalised), the DNV form without its constant.
    pub(super) fn spectrum_shape(&self, omega: f64) -> f64 {
        let wp = self.peak_frequency();
        let sigma = if omega <= wp { 0.07 } else { 0.09 };
        let r = (-(omega - wp).powi(2) / (2.0 * sigma * sigma * wp * wp)).exp();
        omega.powi(-5) * (-1.25 * (wp / omega).powi(4)).exp() * self.gamma.powf(r)
    }

    /// Scale that makes the spectrum over the band carry `m0 = (hs/4)²` exactly.
    pub(super) fn spectrum_scale(&self) -> f64 {
        let [lo, hi] = self.band();
        let n = 4000;
        let h = (hi - lo) / n as f64;
        // Simpson's rule.
        let mut sum = self.spectrum_shape(lo) + self.spectrum_shape(hi);
        for i in 1..n {
            let w = if i % 2 == 1 { 4.0 } else { 2.0 };
            sum += w * self.spectrum_shape(lo + i as f64 * h);
        }
        let m0 = sum * h / 3.0;
        if m0 > 0.0 {
            (self.hs / 4.0).powi(2) / m0
        } else {
            0.0
        }
    }

    /// Encounter frequency (absolute) and the complex responses of surge, sway, heave, roll,
    /// pitch, yaw to a wave component `cos(ω t + ε)` of unit amplitude at wave frequency
    /// `omega`: the motion is `Re{R·e^{j(ω_e t ± ε)}}`, the sign of `ε` is returned as `flip`.
    pub(super) fn component_response(&self, omega: f64) -> (f64, bool, [Complex<f64>; 6]) {
        let k = omega * omega / G0;
        // Direction of wave travel relative to the bow.
        let beta = (self.wave_direction_deg + 180.0).to_radians();
        let (sb, cb) = beta.sin_cos();
        let (kx, ky) = (k * cb, k * sb);
        let omega_e = omega - k * self.speed * cb;
        let u = kx * self.length / 2.0;
        let (mean, slope) = (sinc(u), slope_factor(u));
        let j = Complex::new(0.0, 1.0);
        let c = |re: f64| Complex::new(re, 0.0);
        // Excitations, as complex amplitudes relative to the elevation cos(A):
        // heave (down) = −mean elevation; roll = −∂ζ/∂y; pitch = ∂ζ/∂x (least squares);
        // orbital displacement along travel = sin(A); yaw = slope of the sway displacement.
        let excitation = [
            -j * cb * mean,
            -j * sb * mean,
            c(-mean),
            j * ky * mean,
            -j * kx * slope,
            c(-kx * sb * slope),
        ];
        let flip = omega_e < 0.0;
        let we = omega_e.abs();
        let raos = [
            &self.surge,
            &self.sway,
            &self.heave,
            &self.roll,
            &self.pitch,
            &self.yaw,
        ];
        let mut response = [Complex::new(0.0, 0.0); 6];
        for d in 0..6 {
            let x = if flip {
                excitation[d].conj()
            } else {
                excitation[d]
            };
            response[d] = raos[d].response(we) * x;
        }
        (we, flip, response)
    }

    /// Significant single amplitudes (2σ) of the motion, from the spectrum by numerical
    /// integration (independent of the random phases and the frequency discretisation).
    pub fn significant_amplitudes(&self) -> Result<SignificantAmplitudes, DeckError> {
        self.validate()?;
        let scale = self.spectrum_scale();
        let [lo, hi] = self.band();
        let o = Vector3::from(self.deck_offset);
        let n = 20_000;
        let h = (hi - lo) / n as f64;
        let mut var = [0.0; 8];
        for i in 0..n {
            // Midpoint rule.
            let omega = lo + (i as f64 + 0.5) * h;
            let s = scale * self.spectrum_shape(omega) * h;
            let (we, _, r) = self.component_response(omega);
            for d in 0..6 {
                var[d] += s * r[d].norm_sqr();
            }
            let z = deck_heave(&r, &o);
            var[6] += s * z.norm_sqr();
            var[7] += s * we * we * z.norm_sqr();
        }
        let a = var.map(|v| 2.0 * v.sqrt());
        Ok(SignificantAmplitudes {
            surge: a[0],
            sway: a[1],
            heave: a[2],
            roll: a[3],
            pitch: a[4],
            yaw: a[5],
            deck_heave: a[6],
            deck_heave_rate: a[7],
        })
    }
}

/// Linearised vertical motion of the deck point `o` (ship axes from the CG): `z + φ·o_y − θ·o_x`.
fn deck_heave(r: &[Complex<f64>; 6], o: &Vector3<f64>) -> Complex<f64> {
    r[2] + r[3] * o.y - r[4] * o.x
}

/// `sin(u)/u`: the length average of `cos(k x)`.
fn sinc(u: f64) -> f64 {
    if u.abs() < 1e-4 {
        1.0 - u * u / 6.0
    } else {
        u.sin() / u
    }
}

/// `3(sin u − u cos u)/u³`: least-squares slope of `sin(k x)` over the length, per unit `k`.
fn slope_factor(u: f64) -> f64 {
    if u.abs() < 1e-3 {
        1.0 - u * u / 10.0
    } else {
        3.0 * (u.sin() - u * u.cos()) / (u * u * u)
    }
}

/// Significant single amplitudes (twice the standard deviation) of a ship's motion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SignificantAmplitudes {
    /// m.
    pub surge: f64,
    /// m.
    pub sway: f64,
    /// Heave of the centre of gravity, m.
    pub heave: f64,
    /// rad.
    pub roll: f64,
    /// rad.
    pub pitch: f64,
    /// rad.
    pub yaw: f64,
    /// Vertical motion of the deck reference point (small-angle), m.
    pub deck_heave: f64,
    /// Vertical velocity of the deck reference point, m/s.
    pub deck_heave_rate: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whatever the wave direction and speed, sea state 4 stays within a 50 m ship's envelope.
    #[test]
    fn sea_state_4_all_headings() {
        for dir in (0..=180).step_by(15) {
            for speed in [0.0, 5.0, 8.0] {
                let c = IrregularSeaConfig {
                    wave_direction_deg: dir as f64,
                    speed,
                    ..IrregularSeaConfig::sea_state_4()
                };
                let a = c.significant_amplitudes().unwrap();
                let what = format!("dir {dir} speed {speed}: {a:?}");
                assert!(a.roll.to_degrees() < 10.0, "{what}");
                assert!(a.pitch.to_degrees() < 3.0, "{what}");
                assert!((0.5..1.5).contains(&a.deck_heave), "{what}");
                assert!(a.deck_heave_rate < 1.5, "{what}");
            }
        }
    }

    /// Head seas raise the encounter frequency; following seas lower it.
    #[test]
    fn encounter_frequency() {
        let mut c = IrregularSeaConfig::sea_state_4();
        c.wave_direction_deg = 0.0;
        let w = 0.7;
        let k = w * w / G0;
        assert!((c.component_response(w).0 - (w + k * 5.0)).abs() < 1e-12);
        c.wave_direction_deg = 180.0;
        assert!((c.component_response(w).0 - (w - k * 5.0)).abs() < 1e-12);
        // Beam seas from starboard roll the ship but do not pitch it.
        c.wave_direction_deg = 90.0;
        let r = c.component_response(w).2;
        assert!(r[3].norm() > 1e-3 && r[4].norm() < 1e-12);
    }
}
