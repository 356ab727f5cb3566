//! Timestamped messages that flow through the flight stack. Times are seconds on the sensor clock.

use arrayvec::ArrayVec;
use nalgebra::{SMatrix, SVector, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Most markers a layout may have.
pub const MAX_MARKERS: usize = 8;
/// Most detections one frame may carry; more are rejected and counted.
pub const MAX_DETECTIONS: usize = 32;

/// Relative deck state dimension, (1).
pub const NX: usize = 12;
/// The relative states' names, in order (the columns of `timeseries.csv`, the FMU's variables).
pub const STATE_NAMES: [&str; NX] = [
    "x", "y", "z", "phi", "theta", "psi", "xdot", "ydot", "zdot", "p", "q", "r",
];
pub type StateVector = SVector<f64, NX>;
pub type StateMatrix = SMatrix<f64, NX, NX>;
/// Index of the relative position `r = [x y z]` (deck origin from the vehicle, helicopter axes).
pub const POS: usize = 0;
/// Index of the relative attitude `[φ θ ψ]` of the deck with respect to the helicopter.
pub const ATT: usize = 3;
/// Index of `ṙ = [ẋ ẏ ż]`, the rate of the helicopter-axis components of `r`.
pub const VEL: usize = 6;
/// Index of the deck's inertial angular velocity `[p q r]`, in deck axes.
pub const RATE: usize = 9;

/// One IMU sample with the autopilot's attitude estimate at the same time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    pub t: f64,
    /// Specific force `a − g` in body (FRD) axes, m/s².
    pub specific_force: Vector3<f64>,
    /// Body angular rate in body axes, rad/s.
    pub gyro: Vector3<f64>,
    /// Vehicle attitude from the autopilot, `q_ih` (maps body vectors into NED).
    pub attitude: UnitQuaternion<f64>,
}

impl ImuSample {
    pub fn is_finite(&self) -> bool {
        self.t.is_finite()
            && self.specific_force.iter().all(|v| v.is_finite())
            && self.gyro.iter().all(|v| v.is_finite())
            && self.attitude.coords.iter().all(|v| v.is_finite())
    }
}

/// One unlabelled light seen in a frame: bearings of (15), optionally bearing rates of (17).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// `atan(s_y / s_x)`, rad.
    pub azimuth: f64,
    /// `atan(s_z / s_x)`, rad.
    pub depression: f64,
    /// `[ż_az, ż_dep]`, rad/s, when the light was tracked from the previous frame.
    pub rate: Option<[f64; 2]>,
    /// The blob's half-maximum radius as an angle, rad, when the detector measured one (image
    /// frames; the geometric camera gives points).
    #[serde(default)]
    pub size_rad: Option<f64>,
}

impl Detection {
    pub fn is_finite(&self) -> bool {
        self.azimuth.is_finite()
            && self.depression.is_finite()
            && self
                .rate
                .is_none_or(|r| r[0].is_finite() && r[1].is_finite())
            && self.size_rad.is_none_or(f64::is_finite)
    }
}

/// The detections of one camera frame, stamped with the frame's capture time.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    pub t_capture: f64,
    pub seq: u64,
    pub detections: ArrayVec<Detection, MAX_DETECTIONS>,
    /// The interval the bearing rates were differenced over, s (the tracker's: from the previous
    /// frame to this one): the rates are then the means over `[t_capture − interval, t_capture]`.
    /// `None`: instantaneous rates (or none).
    #[serde(default)]
    pub rate_interval: Option<f64>,
}

/// Pixel centroids of one frame (geometric camera or image pipeline), before undistortion.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PixelFrame {
    pub t_capture: f64,
    pub seq: u64,
    pub points: ArrayVec<[f64; 2], MAX_DETECTIONS>,
}

/// Operator commands from the ground station.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum OperatorCommand {
    EnableAutonomy,
    DisableAutonomy,
    ResetEstimator,
    Abort,
    /// Not the operator's: the onboard watchdog took over (no command left in time, or commands
    /// flew on a stale estimate) and aborts the approach, logged as `watchdog`.
    WatchdogAbort,
}

/// What the autopilot reports about itself.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AutopilotStatus {
    pub t: f64,
    /// Landed state as the autopilot detects it (ground contact).
    pub landed: bool,
    /// Its newest barometer sample, when this status carries one (each sample once).
    #[serde(default)]
    pub baro: Option<BaroSample>,
}

/// One barometer sample: the vehicle's pressure altitude (m, up, from any reference; MAVLink
/// `SCALED_PRESSURE` converted by the standard atmosphere) at `t`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BaroSample {
    pub t: f64,
    pub altitude: f64,
}

/// How the autopilot is to be driven.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum CommandMode {
    /// No offboard setpoint: the autopilot holds by itself (pilot or position hold).
    Hold,
    /// Follow the attitude and thrust of the command.
    Attitude,
    /// On the deck: motors at idle.
    Idle,
}

/// Attitude and thrust setpoint for the autopilot inner loop.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Command {
    pub t: f64,
    pub mode: CommandMode,
    /// Total thrust, N.
    pub thrust: f64,
    /// Roll, pitch, yaw of the vehicle in NED, rad.
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

impl Command {
    pub fn hold(t: f64) -> Self {
        Command {
            t,
            mode: CommandMode::Hold,
            thrust: 0.0,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
        }
    }
}

/// The estimator's output: relative deck state (1) and covariance at time `t`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeckEstimate {
    pub t: f64,
    pub x: StateVector,
    pub p: StateMatrix,
}

impl DeckEstimate {
    pub fn r(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(POS).into_owned()
    }
    pub fn euler(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(ATT).into_owned()
    }
    pub fn r_dot(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(VEL).into_owned()
    }
    pub fn omega_deck(&self) -> Vector3<f64> {
        self.x.fixed_rows::<3>(RATE).into_owned()
    }
    /// Standard deviations of the 12 states.
    pub fn sigma(&self) -> StateVector {
        self.p.diagonal().map(|v| v.max(0.0).sqrt())
    }
}

/// A trajectory setpoint: the vehicle's position, velocity and acceleration relative to the
/// touchdown point, in deck axes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Setpoint {
    pub t: f64,
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub acceleration: Vector3<f64>,
}
