//! A scenario: the simulated world, the flight configuration, the start and the criteria of a safe
//! touchdown, as one serde structure (the CLI reads it from TOML).

use serde::{Deserialize, Serialize};

use deckland_flight::FlightConfig;
use deckland_flight::camera::{BearingTracker, Intrinsics};
use deckland_flight::control::ControlConfig;
use deckland_flight::estimator::EstimatorConfig;
use deckland_flight::guidance::GuidanceConfig;
use deckland_flight::phases::PhaseConfig;
use deckland_flight::vision::DetectorConfig;

use super::baro::BaroConfig;
use super::camera::CameraSimConfig;
use super::config_checks::{ConfigError, check, check_finite, check_non_negative, check_positive};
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
    /// The autopilot's barometer (none by default).
    #[serde(default)]
    pub baro: BaroConfig,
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

/// Physics steps no shorter than this, s: a 40 s flight is then at most 400 000 steps (a step of
/// 10⁻⁹ s was accepted and never finished).
pub const MIN_PHYSICS_DT: f64 = 1e-4;
/// Longest flight simulated, s.
pub const MAX_DURATION_S: f64 = 3600.0;
/// Fastest wind (mean plus three gust σ), m/s: beyond any multirotor's envelope, and a wind of
/// 10³⁰⁸ m/s wrote non-finite cells.
pub const MAX_WIND_MPS: f64 = 100.0;
/// Two markers closer than this are one light, m.
pub const MIN_MARKER_SPACING_M: f64 = 1e-3;

/// Frame intervals over which a light's bearing rate is still formed: a frame lost, and the
/// next one late, before the tracker starts the rate over.
const TRACK_FRAMES: f64 = 2.5;

impl Scenario {
    /// The bearing tracker of this scenario's camera: its gate, and rates formed over at most
    /// [`TRACK_FRAMES`] frame intervals. The one every runner (lockstep, actors, FMU) builds.
    pub fn bearing_tracker(&self) -> BearingTracker {
        BearingTracker::new(self.sim.tracker_gate, TRACK_FRAMES / self.camera.rate_hz)
    }

    /// The checks of the simulation's own settings that the models' sections do not make
    /// (check-config and sim refuse the same things): time steps and rates that the physics step
    /// can carry, a start above the deck, safe-touchdown criteria, the wind's size, distinct
    /// markers, a lens model that does not fold over within the image.
    pub fn validate_sim(&self) -> Result<(), ConfigError> {
        let sim = &self.sim;
        check(
            sim.physics_dt.is_finite() && (MIN_PHYSICS_DT..=0.01).contains(&sim.physics_dt),
            "sim.physics_dt",
            sim.physics_dt,
            "must be in [1e-4, 0.01] s",
        )?;
        check(
            sim.duration.is_finite() && sim.duration > 0.0 && sim.duration <= MAX_DURATION_S,
            "sim.duration",
            sim.duration,
            "must be in (0, 3600] s",
        )?;
        check_non_negative(&[("sim.autonomy_at", sim.autonomy_at)])?;
        let physics_hz = 1.0 / sim.physics_dt;
        for (field, hz) in [
            ("sim.record_rate_hz", sim.record_rate_hz),
            ("imu.rate_hz", self.imu.rate_hz),
            ("camera.rate_hz", self.camera.rate_hz),
        ] {
            check(
                hz.is_finite() && hz > 0.0 && hz <= physics_hz * (1.0 + 1e-9),
                field,
                hz,
                "must be positive and at most the physics rate 1/sim.physics_dt",
            )?;
        }
        check_finite("start.position", &self.start.position)?;
        check(
            self.start.position[2] < 0.0,
            "start.position",
            self.start.position[2],
            "z must be negative: the vehicle starts above the deck (deck axes, z down)",
        )?;
        check_non_negative(&[
            ("start.position_sigma", self.start.position_sigma[0]),
            ("start.position_sigma", self.start.position_sigma[1]),
            ("start.position_sigma", self.start.position_sigma[2]),
            ("start.yaw_sigma_deg", self.start.yaw_sigma_deg),
            (
                "start.deck_time_offset_max",
                self.start.deck_time_offset_max,
            ),
        ])?;
        let c = &self.criteria;
        for (field, v) in [
            ("criteria.max_vertical_speed", c.max_vertical_speed),
            ("criteria.max_horizontal_speed", c.max_horizontal_speed),
            ("criteria.max_miss", c.max_miss),
            ("criteria.max_tilt_deg", c.max_tilt_deg),
            ("criteria.crash_vertical_speed", c.crash_vertical_speed),
            ("criteria.crash_tilt_deg", c.crash_tilt_deg),
        ] {
            check_positive(field, v)?;
        }
        let w = &self.wind;
        let wind = nalgebra::Vector3::from(w.mean).norm() + 3.0 * (w.gust_sigma + w.mean_sigma);
        check(
            wind.is_finite() && wind <= MAX_WIND_MPS,
            "wind.mean",
            wind,
            "the mean wind plus three σ of gusts and spread must be at most 100 m/s",
        )?;
        for (i, a) in self.markers.iter().enumerate() {
            for b in &self.markers[i + 1..] {
                let d = nalgebra::Vector3::from(*a) - nalgebra::Vector3::from(*b);
                check(
                    d.norm() >= MIN_MARKER_SPACING_M,
                    "markers",
                    d.norm(),
                    "two markers are closer than 1 mm: one light cannot be two",
                )?;
            }
        }
        check(
            self.intrinsics().is_monotonic_over_image(),
            "camera.intrinsics.distortion",
            self.intrinsics()
                .distortion
                .iter()
                .fold(0.0, |m, v| f64::max(m, v.abs())),
            "the lens model folds over within the image's inscribed circle, or scales it by more than 5×",
        )?;
        Ok(())
    }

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
