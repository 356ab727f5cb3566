//! Ship deck motion: a still deck, the paper's Stewart platform (pure sinusoids), and a ship in an
//! irregular sea (JONSWAP spectrum through per-axis second-order response operators).
//!
//! Every motion is six degrees of freedom of a pivot: surge, sway, heave along the mean heading
//! axes `Rz(ψ₀)` (heave down) and Euler angles roll, pitch, yaw-about-the-mean-heading, with
//! analytic first and second time derivatives. The deck reference point sits at a fixed offset
//! from the pivot in deck axes (zero for the still deck and the Stewart platform, the helideck's
//! position from the ship's centre of gravity at sea). Deck axes are ship axes, FRD.
//!
//! Here: [`DeckState`], the motion config and [`DeckMotion`] (building and evaluating every
//! kind). The Stewart platform's config is in `stewart`; the irregular sea's, with its response
//! operators, spectrum and significant amplitudes, in `sea`. The checks every world config makes
//! are in [`crate::config_checks`].

use std::f64::consts::TAU;

use nalgebra::{Complex, Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use deckland_flight::frames::{euler_to_r, r_to_euler, rz};

mod sea;
mod stewart;

pub use crate::config_checks::ConfigError;
use crate::config_checks::{check_finite, check_positive};
pub use sea::{IrregularSeaConfig, Rao, SignificantAmplitudes};
pub use stewart::{AngularOscillation, LinearOscillation, STEWART_DEFAULT_PERIODS, StewartConfig};

/// Why a deck motion could not be built.
pub type DeckError = ConfigError;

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
