//! A scenario: the simulated world, the flight configuration, the start and the criteria of a safe
//! touchdown, as one serde structure (the CLI reads it from TOML).

use serde::{Deserialize, Serialize};

use crate::flight::FlightConfig;
use crate::flight::camera::Intrinsics;
use crate::flight::control::ControlConfig;
use crate::flight::estimator::EstimatorConfig;
use crate::flight::guidance::GuidanceConfig;
use crate::flight::phases::PhaseConfig;
use crate::flight::vision::DetectorConfig;

use super::camera::CameraSimConfig;
use super::deck::DeckMotionConfig;
use super::imu::ImuConfig;
use super::render::RenderConfig;
use super::vehicle::{VehicleConfig, WindConfig};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub sim: SimConfig,
    pub start: StartConfig,
    pub criteria: Criteria,
    pub deck: DeckMotionConfig,
    /// Deck extent for contact: half length and half width around the deck origin, m.
    pub deck_half_size: [f64; 2],
    /// Marker positions `b_i` in deck axes, m (Table 3).
    pub markers: Vec<[f64; 3]>,
    pub vehicle: VehicleConfig,
    #[serde(default)]
    pub wind: WindConfig,
    pub imu: ImuConfig,
    pub camera: CameraSimConfig,
    /// Photometry and clutter of rendered frames (`sim.camera = "rendered"`).
    #[serde(default)]
    pub render: RenderConfig,
    /// The light detector that runs on images.
    #[serde(default)]
    pub vision: DetectorConfig,
    /// Lights besides the markers, and markers that flicker (both cameras).
    #[serde(default)]
    pub clutter: super::clutter::ClutterConfig,
    pub estimator: EstimatorConfig,
    pub guidance: GuidanceConfig,
    pub control: ControlConfig,
    pub phases: PhaseConfig,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Longest flight simulated, s.
    pub duration: f64,
    /// Physics step, s.
    pub physics_dt: f64,
    /// When the operator enables autonomy, s.
    pub autonomy_at: f64,
    /// Time-series rows per second in the CSV.
    #[serde(default = "default_record_rate")]
    pub record_rate_hz: f64,
    /// Bearing tracker gate between consecutive frames, rad.
    #[serde(default = "default_tracker_gate")]
    pub tracker_gate: f64,
    /// What the simulated camera delivers.
    #[serde(default)]
    pub camera: CameraModel,
}

/// The simulated camera's output.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CameraModel {
    /// Noisy pixel centroids of the lights, straight from the projection: fast, for campaigns.
    #[default]
    Geometric,
    /// Rendered 8-bit images, which the image pipeline turns into centroids.
    Rendered,
}

impl std::str::FromStr for CameraModel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "geometric" => Ok(CameraModel::Geometric),
            "rendered" => Ok(CameraModel::Rendered),
            _ => Err(format!(
                "camera model {s:?}: expected \"rendered\" or \"geometric\""
            )),
        }
    }
}

fn default_record_rate() -> f64 {
    50.0
}
fn default_tracker_gate() -> f64 {
    0.05
}

/// The vehicle's start: hovering relative to the deck's mean pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartConfig {
    /// CG relative to the deck origin, mean deck axes, m (z negative: above).
    pub position: [f64; 3],
    /// Heading relative to the deck heading, deg.
    #[serde(default)]
    pub yaw_deg: f64,
    /// σ of a per-seed random offset of the start position, m.
    #[serde(default)]
    pub position_sigma: [f64; 3],
    /// σ of a per-seed random heading offset, deg.
    #[serde(default)]
    pub yaw_sigma_deg: f64,
    /// The deck motion starts at a per-seed time drawn uniformly from `[0, this)`, s, so that
    /// runs meet the deck in different phases of its motion.
    #[serde(default)]
    pub deck_time_offset_max: f64,
}

/// Safe touchdown (paper scale: |v_z| ≤ 0.5, |v_xy| ≤ 0.3 m/s, miss ≤ 0.10 m, tilt ≤ 10°), and
/// what counts as a crash.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Criteria {
    pub max_vertical_speed: f64,
    pub max_horizontal_speed: f64,
    pub max_miss: f64,
    pub max_tilt_deg: f64,
    /// Contact faster than this vertically, or more tilted, is a crash.
    pub crash_vertical_speed: f64,
    pub crash_tilt_deg: f64,
}

impl Criteria {
    /// A touchdown within the safe limits (the outcome must also be a landing).
    pub fn is_safe(&self, td: &super::runner::Touchdown) -> bool {
        let v = td.rel_velocity;
        v[2].abs() <= self.max_vertical_speed
            && (v[0] * v[0] + v[1] * v[1]).sqrt() <= self.max_horizontal_speed
            && td.miss <= self.max_miss
            && td.tilt <= self.max_tilt_deg.to_radians()
    }
}

impl Scenario {
    /// The flight side's configuration: what the vehicle knows about itself and the deck.
    pub fn flight_config(&self) -> FlightConfig {
        FlightConfig {
            vehicle_mass: self.vehicle.mass,
            markers: self.markers.clone(),
            mount: self.camera.mount,
            estimator: self.estimator.clone(),
            guidance: self.guidance,
            control: self.control,
            phases: self.phases.clone(),
        }
    }

    /// The camera calibration the flight side undistorts with.
    pub fn intrinsics(&self) -> Intrinsics {
        self.camera.intrinsics
    }
}
