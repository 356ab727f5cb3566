//! Ship deck motion: a still deck, the paper's Stewart platform (pure sinusoids), and a ship in an
//! irregular sea (JONSWAP spectrum through per-axis second-order response operators).
//!
//! Every motion is six degrees of freedom of a pivot: surge, sway, heave along the mean heading
//! axes `Rz(ψ₀)` (heave down) and Euler angles roll, pitch, yaw-about-the-mean-heading, with
//! analytic first and second time derivatives. The deck reference point sits at a fixed offset
//! from the pivot in deck axes (zero for the still deck and the Stewart platform, the helideck's
//! position from the ship's centre of gravity at sea). Deck axes are ship axes, FRD.

use std::f64::consts::TAU;

use nalgebra::{Complex, Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use deckland_flight::frames::{G0, euler_to_r, r_to_euler, rz};

/// A configuration value outside its valid range. Shared by the world models.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("invalid config: `{field}` = {value}: {problem}")]
pub struct ConfigError {
    /// Dotted name of the offending key.
    pub field: &'static str,
    pub value: f64,
    pub problem: &'static str,
}

/// Why a deck motion could not be built.
pub type DeckError = ConfigError;

/// `Ok` when `ok`, else the error naming `field`.
pub(crate) fn check(
    ok: bool,
    field: &'static str,
    value: f64,
    problem: &'static str,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError {
            field,
            value,
            problem,
        })
    }
}

pub(crate) fn check_finite(field: &'static str, values: &[f64]) -> Result<(), ConfigError> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(&v) => check(false, field, v, "must be finite"),
        None => Ok(()),
    }
}

/// Each `(field, value)` must be finite and ≥ 0; the first that is not is the error.
pub(crate) fn check_non_negative(fields: &[(&'static str, f64)]) -> Result<(), ConfigError> {
    for &(field, v) in fields {
        check(
            v.is_finite() && v >= 0.0,
            field,
            v,
            "must be non-negative and finite",
        )?;
    }
    Ok(())
}

pub(crate) fn check_positive(field: &'static str, value: f64) -> Result<(), ConfigError> {
    check(
        value.is_finite() && value > 0.0,
        field,
        value,
        "must be positive and finite",
    )
}

/// Truth state of the deck at one time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeckState {
    pub t: f64,
    /// Deck reference point (deck origin), NED, m.
    pub position: Vector3<f64>,
    /// Velocity of the deck origin, NED, m/s.
    pub velocity: Vector3<f64>,
    /// Acceleration of the deck origin, NED, m/s².
    pub acceleration: Vector3<f64>,
    /// Deck attitude: maps deck-axis vectors into NED.
    pub r_id: Matrix3<f64>,
    /// Inertial angular velocity of the deck, deck axes, rad/s.
    pub omega: Vector3<f64>,
    /// Time derivative of `omega`, deck axes, rad/s².
    pub alpha: Vector3<f64>,
}

impl DeckState {
    /// NED position of the deck-fixed point `b_d` (deck axes, from the deck origin).
    pub fn point_position(&self, b_d: &Vector3<f64>) -> Vector3<f64> {
        self.position + self.r_id * b_d
    }

    /// NED velocity of the deck-fixed point `b_d`.
    pub fn point_velocity(&self, b_d: &Vector3<f64>) -> Vector3<f64> {
        self.velocity + self.r_id * self.omega.cross(b_d)
    }

    /// NED acceleration of the deck-fixed point `b_d`.
    pub fn point_acceleration(&self, b_d: &Vector3<f64>) -> Vector3<f64> {
        self.acceleration
            + self.r_id * (self.alpha.cross(b_d) + self.omega.cross(&self.omega.cross(b_d)))
    }

    /// Roll, pitch, yaw of the deck in NED, rad.
    pub fn euler(&self) -> Vector3<f64> {
        r_to_euler(&self.r_id)
    }
}

/// How the deck moves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum DeckMotionConfig {
    /// A deck that does not move.
    Stationary(StationaryDeckConfig),
    /// The paper's Stewart platform: a sinusoid on each degree of freedom.
    Stewart(StewartConfig),
    /// A ship under way in an irregular long-crested sea.
    IrregularSea(IrregularSeaConfig),
}

impl DeckMotionConfig {
    /// The motion with every amplitude times `amplitude` and every period times `period` (the
    /// Stewart platform's sinusoids; the irregular sea's significant wave height and peak
    /// period). A still deck has neither and is returned as it is.
    pub fn scaled(&self, amplitude: f64, period: f64) -> Self {
        let mut m = self.clone();
        match &mut m {
            DeckMotionConfig::Stationary(_) => {}
            DeckMotionConfig::Stewart(s) => {
                for (d, o) in [&mut s.surge, &mut s.sway, &mut s.heave]
                    .into_iter()
                    .enumerate()
                {
                    o.amplitude *= amplitude;
                    o.period = Some(o.period.unwrap_or(STEWART_DEFAULT_PERIODS[d]) * period);
                }
                for (d, o) in [&mut s.roll, &mut s.pitch, &mut s.yaw]
                    .into_iter()
                    .enumerate()
                {
                    o.amplitude_deg *= amplitude;
                    o.period = Some(o.period.unwrap_or(STEWART_DEFAULT_PERIODS[3 + d]) * period);
                }
            }
            DeckMotionConfig::IrregularSea(c) => {
                c.hs *= amplitude;
                c.tp *= period;
            }
        }
        m
    }

    /// A still deck at `position` (NED) with heading `yaw_deg`.
    pub fn stationary(position: [f64; 3], yaw_deg: f64) -> Self {
        DeckMotionConfig::Stationary(StationaryDeckConfig { position, yaw_deg })
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationaryDeckConfig {
    /// Deck origin, NED, m.
    pub position: [f64; 3],
    /// Deck heading, deg.
    #[serde(default)]
    pub yaw_deg: f64,
}

/// A translational sinusoid `amplitude·sin(2π t / period + phase)`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinearOscillation {
    /// Amplitude, m.
    pub amplitude: f64,
    /// Period, s; `None` takes the paper's period for the axis.
    pub period: Option<f64>,
    /// Phase at `t = 0`, deg.
    pub phase_deg: f64,
}

/// An angular sinusoid `amplitude·sin(2π t / period + phase)`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AngularOscillation {
    /// Amplitude, deg.
    pub amplitude_deg: f64,
    /// Period, s; `None` takes the paper's period for the axis.
    pub period: Option<f64>,
    /// Phase at `t = 0`, deg.
    pub phase_deg: f64,
}

/// Default Stewart periods, s, for surge, sway, heave, roll, pitch, yaw: the paper gives roll and
/// pitch ≈ 20 s, surge and sway ≈ 17 s; heave 15 s and yaw 20 s are our choice.
pub const STEWART_DEFAULT_PERIODS: [f64; 6] = [17.0, 17.0, 15.0, 20.0, 20.0, 20.0];

/// The paper's Stewart platform. An axis left out does not move.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StewartConfig {
    /// Mean deck origin, NED, m.
    pub position: [f64; 3],
    /// Mean deck heading, deg.
    pub yaw_deg: f64,
    /// Motion along the mean forward axis.
    pub surge: LinearOscillation,
    /// Motion along the mean right axis.
    pub sway: LinearOscillation,
    /// Motion along down.
    pub heave: LinearOscillation,
    /// Deck roll.
    pub roll: AngularOscillation,
    /// Deck pitch.
    pub pitch: AngularOscillation,
    /// Deck yaw about the mean heading.
    pub yaw: AngularOscillation,
}

impl StewartConfig {
    /// A motion of the size the paper's Fig. 12 suggests (our reading): ±5° roll and pitch,
    /// ±10 cm surge and sway, ±5 cm heave, at the default periods, phases staggered.
    pub fn paper_like(position: [f64; 3]) -> Self {
        let lin = |amplitude, phase_deg| LinearOscillation {
            amplitude,
            period: None,
            phase_deg,
        };
        let ang = |amplitude_deg, phase_deg| AngularOscillation {
            amplitude_deg,
            period: None,
            phase_deg,
        };
        StewartConfig {
            position,
            yaw_deg: 0.0,
            surge: lin(0.10, 0.0),
            sway: lin(0.10, 60.0),
            heave: lin(0.05, 120.0),
            roll: ang(5.0, 30.0),
            pitch: ang(5.0, 90.0),
            yaw: ang(0.0, 0.0),
        }
    }
}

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

    fn validate(&self) -> Result<(), DeckError> {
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

    fn band(&self) -> [f64; 2] {
        let wp = self.peak_frequency();
        self.omega_band.unwrap_or([0.5 * wp, 3.0 * wp])
    }

    /// JONSWAP shape (unnormalised), the DNV form without its constant.
    fn spectrum_shape(&self, omega: f64) -> f64 {
        let wp = self.peak_frequency();
        let sigma = if omega <= wp { 0.07 } else { 0.09 };
        let r = (-(omega - wp).powi(2) / (2.0 * sigma * sigma * wp * wp)).exp();
        omega.powi(-5) * (-1.25 * (wp / omega).powi(4)).exp() * self.gamma.powf(r)
    }

    /// Scale that makes the spectrum over the band carry `m0 = (hs/4)²` exactly.
    fn spectrum_scale(&self) -> f64 {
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
    fn component_response(&self, omega: f64) -> (f64, bool, [Complex<f64>; 6]) {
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

/// Six degrees of freedom (surge, sway, heave, roll, pitch, yaw) and their first two derivatives.
#[derive(Clone, Copy, Debug, Default)]
struct SixDof {
    x: [f64; 6],
    v: [f64; 6],
    a: [f64; 6],
}

/// One wave component: its encounter frequency and the complex response of each DOF.
#[derive(Clone, Debug)]
struct WaveComponent {
    omega_e: f64,
    response: [Complex<f64>; 6],
}

#[derive(Clone, Debug)]
enum Motion {
    Stationary {
        position: Vector3<f64>,
        r_id: Matrix3<f64>,
    },
    /// `amplitude·sin(ω t + phase)` per DOF.
    Stewart {
        amplitude: [f64; 6],
        omega: [f64; 6],
        phase: [f64; 6],
    },
    Sea {
        components: Vec<WaveComponent>,
    },
}

/// The deck's motion in time; [`DeckMotion::state`] is analytic and allocates nothing.
#[derive(Clone, Debug)]
pub struct DeckMotion {
    motion: Motion,
    /// Mean pivot position at `t = 0`, NED.
    pivot0: Vector3<f64>,
    /// Mean pivot velocity, NED.
    mean_velocity: Vector3<f64>,
    /// Mean heading, rad.
    heading: f64,
    r_heading: Matrix3<f64>,
    /// Deck origin from the pivot, deck axes.
    offset: Vector3<f64>,
}

impl DeckMotion {
    /// Builds the motion; `seed` draws the random wave phases and frequencies (irregular sea).
    pub fn new(cfg: &DeckMotionConfig, seed: u64) -> Result<Self, DeckError> {
        match cfg {
            DeckMotionConfig::Stationary(c) => {
                check_finite("stationary.position", &c.position)?;
                check_finite("stationary.yaw_deg", &[c.yaw_deg])?;
                let heading = c.yaw_deg.to_radians();
                Ok(DeckMotion {
                    motion: Motion::Stationary {
                        position: Vector3::from(c.position),
                        r_id: rz(heading),
                    },
                    pivot0: Vector3::from(c.position),
                    mean_velocity: Vector3::zeros(),
                    heading,
                    r_heading: rz(heading),
                    offset: Vector3::zeros(),
                })
            }
            DeckMotionConfig::Stewart(c) => Self::stewart(c),
            DeckMotionConfig::IrregularSea(c) => Self::sea(c, seed),
        }
    }

    fn stewart(c: &StewartConfig) -> Result<Self, DeckError> {
        check_finite("stewart.position", &c.position)?;
        check_finite("stewart.yaw_deg", &[c.yaw_deg])?;
        let lin = [
            ("stewart.surge", &c.surge),
            ("stewart.sway", &c.sway),
            ("stewart.heave", &c.heave),
        ];
        let ang = [
            ("stewart.roll", &c.roll),
            ("stewart.pitch", &c.pitch),
            ("stewart.yaw", &c.yaw),
        ];
        let mut amplitude = [0.0; 6];
        let mut omega = [0.0; 6];
        let mut phase = [0.0; 6];
        let axes = lin
            .iter()
            .map(|(f, o)| (*f, o.amplitude, o.period, o.phase_deg))
            .chain(
                ang.iter()
                    .map(|(f, o)| (*f, o.amplitude_deg.to_radians(), o.period, o.phase_deg)),
            );
        for (d, (field, a, period, phase_deg)) in axes.enumerate() {
            let period = period.unwrap_or(STEWART_DEFAULT_PERIODS[d]);
            check_finite(field, &[a, phase_deg])?;
            check_positive(field, period)?;
            amplitude[d] = a;
            omega[d] = TAU / period;
            phase[d] = phase_deg.to_radians();
        }
        let heading = c.yaw_deg.to_radians();
        Ok(DeckMotion {
            motion: Motion::Stewart {
                amplitude,
                omega,
                phase,
            },
            pivot0: Vector3::from(c.position),
            mean_velocity: Vector3::zeros(),
            heading,
            r_heading: rz(heading),
            offset: Vector3::zeros(),
        })
    }

    fn sea(c: &IrregularSeaConfig, seed: u64) -> Result<Self, DeckError> {
        c.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let scale = c.spectrum_scale();
        let [lo, hi] = c.band();
        let dw = (hi - lo) / c.components as f64;
        let components = (0..c.components)
            .map(|i| {
                // One frequency drawn inside each bin: no repeat period.
                let omega = lo + (i as f64 + rng.random::<f64>()) * dw;
                let eps = TAU * rng.random::<f64>();
                let amplitude = (2.0 * scale * c.spectrum_shape(omega) * dw).sqrt();
                let (omega_e, flip, r) = c.component_response(omega);
                let e = Complex::from_polar(amplitude, if flip { -eps } else { eps });
                WaveComponent {
                    omega_e,
                    response: r.map(|x| x * e),
                }
            })
            .collect();
        let heading = c.heading_deg.to_radians();
        let r_heading = rz(heading);
        let offset = Vector3::from(c.deck_offset);
        Ok(DeckMotion {
            motion: Motion::Sea { components },
            pivot0: Vector3::from(c.position) - r_heading * offset,
            mean_velocity: r_heading * Vector3::new(c.speed, 0.0, 0.0),
            heading,
            r_heading,
            offset,
        })
    }

    /// Ship forward velocity, NED (zero for the still deck and the Stewart platform).
    pub fn mean_velocity(&self) -> Vector3<f64> {
        self.mean_velocity
    }

    /// Truth deck state at time `t`.
    pub fn state(&self, t: f64) -> DeckState {
        let dof = match &self.motion {
            Motion::Stationary { position, r_id } => {
                return DeckState {
                    t,
                    position: *position,
                    velocity: Vector3::zeros(),
                    acceleration: Vector3::zeros(),
                    r_id: *r_id,
                    omega: Vector3::zeros(),
                    alpha: Vector3::zeros(),
                };
            }
            Motion::Stewart {
                amplitude,
                omega,
                phase,
            } => {
                let mut m = SixDof::default();
                for d in 0..6 {
                    let (s, c) = (omega[d] * t + phase[d]).sin_cos();
                    m.x[d] = amplitude[d] * s;
                    m.v[d] = amplitude[d] * omega[d] * c;
                    m.a[d] = -amplitude[d] * omega[d] * omega[d] * s;
                }
                m
            }
            Motion::Sea { components } => {
                let mut m = SixDof::default();
                for w in components {
                    let (s, c) = (w.omega_e * t).sin_cos();
                    let w2 = w.omega_e * w.omega_e;
                    for d in 0..6 {
                        let r = w.response[d];
                        let x = r.re * c - r.im * s;
                        m.x[d] += x;
                        m.v[d] -= w.omega_e * (r.re * s + r.im * c);
                        m.a[d] -= w2 * x;
                    }
                }
                m
            }
        };
        self.state_of(t, &dof)
    }

    fn state_of(&self, t: f64, m: &SixDof) -> DeckState {
        let tr = |v: &[f64; 6]| self.r_heading * Vector3::new(v[0], v[1], v[2]);
        let euler = Vector3::new(m.x[3], m.x[4], self.heading + m.x[5]);
        let euler_dot = Vector3::new(m.v[3], m.v[4], m.v[5]);
        let euler_ddot = Vector3::new(m.a[3], m.a[4], m.a[5]);
        let r_id = euler_to_r(euler.x, euler.y, euler.z);
        let omega = body_rates(&euler, &euler_dot);
        let alpha = body_accelerations(&euler, &euler_dot, &euler_ddot);
        let o = &self.offset;
        DeckState {
            t,
            position: self.pivot0 + self.mean_velocity * t + tr(&m.x) + r_id * o,
            velocity: self.mean_velocity + tr(&m.v) + r_id * omega.cross(o),
            acceleration: tr(&m.a) + r_id * (alpha.cross(o) + omega.cross(&omega.cross(o))),
            r_id,
            omega,
            alpha,
        }
    }
}

/// Body rates from ZYX Euler angles and their rates: the inverse of
/// [`deckland_flight::frames::euler_rates_matrix`].
fn body_rates(e: &Vector3<f64>, e_dot: &Vector3<f64>) -> Vector3<f64> {
    let (sf, cf) = e.x.sin_cos();
    let (st, ct) = e.y.sin_cos();
    Vector3::new(
        e_dot.x - st * e_dot.z,
        cf * e_dot.y + sf * ct * e_dot.z,
        -sf * e_dot.y + cf * ct * e_dot.z,
    )
}

/// Time derivative of [`body_rates`].
fn body_accelerations(
    e: &Vector3<f64>,
    e_dot: &Vector3<f64>,
    e_ddot: &Vector3<f64>,
) -> Vector3<f64> {
    let (sf, cf) = e.x.sin_cos();
    let (st, ct) = e.y.sin_cos();
    let (fd, td, pd) = (e_dot.x, e_dot.y, e_dot.z);
    Vector3::new(
        e_ddot.x - ct * td * pd - st * e_ddot.z,
        -sf * fd * td + cf * e_ddot.y + cf * ct * fd * pd - sf * st * td * pd + sf * ct * e_ddot.z,
        -cf * fd * td - sf * e_ddot.y - sf * ct * fd * pd - cf * st * td * pd + cf * ct * e_ddot.z,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use deckland_flight::frames::{euler_rates_matrix, skew};
    use std::f64::consts::PI;

    fn configs() -> Vec<DeckMotionConfig> {
        let mut stewart = StewartConfig::paper_like([1.0, -2.0, 0.5]);
        stewart.yaw_deg = 40.0;
        stewart.yaw = AngularOscillation {
            amplitude_deg: 3.0,
            period: Some(11.0),
            phase_deg: 10.0,
        };
        vec![
            DeckMotionConfig::stationary([3.0, 4.0, -1.0], 25.0),
            DeckMotionConfig::Stewart(stewart),
            DeckMotionConfig::IrregularSea(IrregularSeaConfig {
                heading_deg: 70.0,
                ..IrregularSeaConfig::sea_state_4()
            }),
        ]
    }

    #[test]
    fn inverse_euler_kinematics() {
        let e = Vector3::new(0.3, -0.4, 1.1);
        let w = Vector3::new(0.2, -0.7, 0.5);
        let back = body_rates(&e, &(euler_rates_matrix(e.x, e.y) * w));
        assert!((back - w).norm() < 1e-14);
    }

    /// Velocity, acceleration, angular velocity and its rate against central differences.
    #[test]
    fn derivatives_match_finite_differences() {
        let h = 1e-4;
        for cfg in configs() {
            let m = DeckMotion::new(&cfg, 7).unwrap();
            for &t in &[0.0, 3.3, 41.7, 250.0] {
                let s = m.state(t);
                let (sp, sm) = (m.state(t + h), m.state(t - h));
                let fd_v = (sp.position - sm.position) / (2.0 * h);
                let fd_a = (sp.velocity - sm.velocity) / (2.0 * h);
                let fd_alpha = (sp.omega - sm.omega) / (2.0 * h);
                // ṙ_id = r_id [ω]×.
                let fd_r = (sp.r_id - sm.r_id) / (2.0 * h);
                let an_r = s.r_id * skew(&s.omega);
                let scale = 1.0 + s.velocity.norm() + s.acceleration.norm();
                assert!(
                    (fd_v - s.velocity).norm() < 1e-6 * scale,
                    "{cfg:?} v at {t}"
                );
                assert!((fd_a - s.acceleration).norm() < 1e-6 * scale, "a at {t}");
                assert!((fd_r - an_r).norm() < 1e-7, "omega at {t}");
                assert!((fd_alpha - s.alpha).norm() < 1e-7, "alpha at {t}");
                // A deck point: velocity and acceleration.
                let b = Vector3::new(0.4, -0.3, 0.0);
                let fd_pv = (sp.point_position(&b) - sm.point_position(&b)) / (2.0 * h);
                let fd_pa = (sp.point_velocity(&b) - sm.point_velocity(&b)) / (2.0 * h);
                assert!((fd_pv - s.point_velocity(&b)).norm() < 1e-6 * scale);
                assert!((fd_pa - s.point_acceleration(&b)).norm() < 1e-6 * scale);
            }
        }
    }

    #[test]
    fn stationary_deck_is_still() {
        let m = DeckMotion::new(&DeckMotionConfig::stationary([3.0, 4.0, -1.0], 90.0), 0).unwrap();
        for &t in &[0.0, 10.0, 1e4] {
            let s = m.state(t);
            assert_eq!(s.position, Vector3::new(3.0, 4.0, -1.0));
            assert_eq!(s.velocity, Vector3::zeros());
            assert_eq!(s.acceleration, Vector3::zeros());
            assert_eq!(s.omega, Vector3::zeros());
            assert_eq!(s.alpha, Vector3::zeros());
            assert!((s.euler() - Vector3::new(0.0, 0.0, PI / 2.0)).norm() < 1e-15);
        }
        assert_eq!(m.mean_velocity(), Vector3::zeros());
    }

    #[test]
    fn stewart_follows_its_sinusoids() {
        let c = StewartConfig::paper_like([0.0, 0.0, -0.3]);
        let m = DeckMotion::new(&DeckMotionConfig::Stewart(c), 0).unwrap();
        // At t = 0 the roll is 5°·sin(30°); a quarter period later of surge it is at its peak.
        let e = m.state(0.0).euler();
        assert!((e.x - 2.5f64.to_radians()).abs() < 1e-12);
        let s = m.state(17.0 / 4.0);
        assert!((s.position.x - 0.10).abs() < 1e-12);
        // Periodic with the paper's periods.
        let (a, b) = (m.state(3.0), m.state(3.0 + 17.0 * 15.0 * 20.0));
        assert!((a.position - b.position).norm() < 1e-9);
        assert!((a.r_id - b.r_id).norm() < 1e-9);
    }

    #[test]
    fn invalid_configs_are_rejected() {
        let mut c = IrregularSeaConfig::sea_state_4();
        c.tp = -1.0;
        let err = DeckMotion::new(&DeckMotionConfig::IrregularSea(c), 0).unwrap_err();
        assert_eq!(err.field, "irregular-sea.tp");
        assert!(err.to_string().contains("positive"), "{err}");
        let mut c = IrregularSeaConfig::sea_state_4();
        c.roll.damping_ratio = 0.0;
        assert!(DeckMotion::new(&DeckMotionConfig::IrregularSea(c), 0).is_err());
        let mut s = StewartConfig::default();
        s.heave.period = Some(0.0);
        let err = DeckMotion::new(&DeckMotionConfig::Stewart(s), 0).unwrap_err();
        assert_eq!(err.field, "stewart.heave");
        let st = DeckMotionConfig::stationary([f64::NAN, 0.0, 0.0], 0.0);
        assert!(DeckMotion::new(&st, 0).is_err());
    }

    #[test]
    fn same_seed_same_sea_other_seed_other_sea() {
        let c = DeckMotionConfig::IrregularSea(IrregularSeaConfig::sea_state_4());
        let (a, b, d) = (
            DeckMotion::new(&c, 1).unwrap(),
            DeckMotion::new(&c, 1).unwrap(),
            DeckMotion::new(&c, 2).unwrap(),
        );
        assert_eq!(a.state(12.3), b.state(12.3));
        assert_ne!(a.state(12.3).position, d.state(12.3).position);
    }

    /// Standard deviations of the time series over a long run against the spectral values.
    fn sample_stats(m: &DeckMotion, c: &IrregularSeaConfig) -> [f64; 8] {
        let (dt, n) = (0.5, 40_000);
        let heading = c.heading_deg.to_radians();
        let mut sum = [0.0; 8];
        let mut sum2 = [0.0; 8];
        for i in 0..n {
            let t = i as f64 * dt;
            let s = m.state(t);
            let e = s.euler();
            let mean_deck = Vector3::from(c.position) + m.mean_velocity() * t;
            let disp = rz(-heading) * (s.position - mean_deck);
            let cg = s.position - s.r_id * Vector3::from(c.deck_offset);
            let cg_disp =
                rz(-heading) * (cg - (mean_deck - rz(heading) * Vector3::from(c.deck_offset)));
            let x = [
                cg_disp.x,
                cg_disp.y,
                cg_disp.z,
                e.x,
                e.y,
                deckland_flight::frames::wrap_pi(e.z - heading),
                disp.z,
                s.velocity.z,
            ];
            for k in 0..8 {
                sum[k] += x[k];
                sum2[k] += x[k] * x[k];
            }
        }
        let nf = n as f64;
        let mut std = [0.0; 8];
        for k in 0..8 {
            let mean = sum[k] / nf;
            std[k] = (sum2[k] / nf - mean * mean).max(0.0).sqrt();
        }
        std
    }

    #[test]
    fn time_series_matches_spectrum() {
        let c = IrregularSeaConfig::sea_state_4();
        let spec = c.significant_amplitudes().unwrap();
        let want = [
            spec.surge,
            spec.sway,
            spec.heave,
            spec.roll,
            spec.pitch,
            spec.yaw,
            spec.deck_heave,
            spec.deck_heave_rate,
        ];
        for seed in [3, 4] {
            let m = DeckMotion::new(&DeckMotionConfig::IrregularSea(c.clone()), seed).unwrap();
            let got = sample_stats(&m, &c);
            for k in 0..8 {
                let ratio = 2.0 * got[k] / want[k];
                assert!(
                    (ratio - 1.0).abs() < 0.15,
                    "seed {seed} dof {k}: sim {} spectrum {} ratio {ratio}",
                    2.0 * got[k],
                    want[k]
                );
            }
        }
    }

    /// Sea state 4 on a 50 m vessel: motions of the size seen on such ships.
    #[test]
    fn sea_state_4_is_plausible() {
        let c = IrregularSeaConfig::sea_state_4();
        let a = c.significant_amplitudes().unwrap();
        let deg = |x: f64| x.to_degrees();
        eprintln!(
            "SS4 significant: roll {:.2}° pitch {:.2}° yaw {:.2}° heave {:.2} m deck heave {:.2} m \
             deck heave rate {:.2} m/s surge {:.2} m sway {:.2} m",
            deg(a.roll),
            deg(a.pitch),
            deg(a.yaw),
            a.heave,
            a.deck_heave,
            a.deck_heave_rate,
            a.surge,
            a.sway
        );
        assert!((1.0..6.0).contains(&deg(a.roll)), "roll {}", deg(a.roll));
        assert!((1.0..3.0).contains(&deg(a.pitch)), "pitch {}", deg(a.pitch));
        assert!(
            (0.5..1.5).contains(&a.deck_heave),
            "deck heave {}",
            a.deck_heave
        );
        assert!(
            a.deck_heave_rate < 1.5,
            "deck heave rate {}",
            a.deck_heave_rate
        );
        assert!(a.surge < 0.5 && a.sway < 0.5 && deg(a.yaw) < 1.0);
        // Landing-spot vertical velocity mostly under 1.5 m/s in a simulated run.
        let m = DeckMotion::new(&DeckMotionConfig::IrregularSea(c), 11).unwrap();
        let n = 20_000;
        let slow = (0..n)
            .filter(|i| m.state(*i as f64 * 0.25).velocity.z.abs() < 1.5)
            .count();
        assert!(slow as f64 > 0.9 * n as f64, "{slow} of {n}");
        assert!((m.mean_velocity() - Vector3::new(5.0, 0.0, 0.0)).norm() < 1e-12);
    }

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

    /// A Stewart platform with its amplitudes ×a and periods ×p moves as the original does,
    /// `a` times as far and `p` times slower: state(p·t) of the scaled = a·state(t) of the
    /// original, about the mean pose.
    #[test]
    fn scaled_motion_is_the_original_stretched() {
        let cfg = DeckMotionConfig::Stewart(StewartConfig::paper_like([0.0, 0.0, 0.0]));
        let (a, p) = (1.7, 2.5);
        let m0 = DeckMotion::new(&cfg, 1).unwrap();
        let m1 = DeckMotion::new(&cfg.scaled(a, p), 1).unwrap();
        for k in 0..50 {
            let t = 0.37 * k as f64;
            let (s0, s1) = (m0.state(t), m1.state(p * t));
            assert!((s1.position - a * s0.position).norm() < 1e-12);
            assert!((s1.velocity - a / p * s0.velocity).norm() < 1e-12);
        }
        let still = DeckMotionConfig::stationary([1.0, 2.0, 3.0], 10.0);
        assert_eq!(still.scaled(3.0, 2.0), still);
        let sea = DeckMotionConfig::IrregularSea(IrregularSeaConfig::sea_state_4());
        let DeckMotionConfig::IrregularSea(s) = sea.scaled(2.0, 0.5) else {
            unreachable!()
        };
        assert_eq!(s.hs, 2.0 * IrregularSeaConfig::sea_state_4().hs);
        assert_eq!(s.tp, 0.5 * IrregularSeaConfig::sea_state_4().tp);
    }
}
