//! What flies: frames, the relative deck process and camera measurement models, the UKF, the deck
//! estimator, tau guidance, trajectory and touchdown control, flight phases and [`FlightCore`].
//! No I/O and no allocation in a step. It never depends on the simulated world (`deckland-world`).
#![forbid(unsafe_code)]

pub mod camera;
pub mod control;
pub mod core;
pub mod deck_model;
pub mod deck_prediction;
pub mod estimator;
pub mod frames;
pub mod guidance;
pub mod paper;
pub mod phases;
pub mod pose;
pub mod trace;
pub mod types;
pub mod ukf;
pub mod vision;

pub use core::{FlightConfig, FlightCore, Tick};
