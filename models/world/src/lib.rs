//! What is simulated: ship deck motion, vehicle with autopilot inner loop, IMU, camera, contact,
//! scenarios and the lockstep runner. It flies the flight software (`deckland-flight`).

#[cfg(test)]
pub(crate) mod fixtures;

pub mod airframe;
pub mod baro;
pub mod camera;
pub mod clutter;
pub mod config_checks;
pub mod contact;
pub mod deck;
pub mod forecast_check;
pub mod imu;
pub mod margins;
pub mod recorder;
pub mod results;
pub mod runner;
pub mod scenario;
pub mod truth;
pub mod vehicle;
pub mod world_sim;

pub use camera::{CameraSimConfig, GeometricCamera};
pub use deck::{
    AngularOscillation, ConfigError, DeckError, DeckMotion, DeckMotionConfig, DeckState,
    IrregularSeaConfig, LinearOscillation, Rao, SignificantAmplitudes, StationaryDeckConfig,
    StewartConfig,
};
pub use imu::{Imu, ImuConfig};
pub use vehicle::{AutopilotInput, Vehicle, VehicleConfig, VehicleState, Wind, WindConfig};
pub mod faults;
pub mod render;
