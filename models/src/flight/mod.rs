//! What flies: frames, the relative deck process and camera measurement models, the UKF, the deck
//! estimator, tau guidance, trajectory and touchdown control, flight phases and [`FlightCore`].
//! No I/O and no allocation in a step.

pub mod camera;
pub mod frames;
pub mod types;
pub mod deck_model;
pub mod ukf;
pub mod guidance;
pub mod control;
pub mod pose;
pub mod estimator;
pub mod phases;
pub mod core;

pub use core::{FlightConfig, FlightCore, Tick};
