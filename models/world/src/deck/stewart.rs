//! The Stewart platform's configuration: a sinusoid on each degree of freedom, the paper's default
//! periods, and the paper-like motion.

use serde::{Deserialize, Serialize};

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
