//! The world FMUs: the ship's deck motion and the vehicle (autopilot, airframe, wind, IMU,
//! camera geometry, contact) from `models::world`, with their variable tables. Built from a
//! scenario (`resources/scenario.toml`, `deckland scenario-config`), so that a chain made only of
//! FMUs (ship → vehicle → deckland) runs in any FMI master, and a user can swap in their own
//! ship for ours: the vehicle takes the deck's pose and rates as inputs.
//!
//! Names are a public contract (`fmu/README.md`): the vehicle's sensor outputs carry the flight
//! FMU's input names and its command inputs the flight FMU's output names, so a master that
//! links ports by name (fmucontainer's auto-link) wires the chain by itself.
//!
//! What both use (the scenario, its deck motion, the deck variables) is in `common`, the ship in
//! `ship`, the vehicle's table in `vehicle_table` and its model in `vehicle`.

mod common;
mod ship;
mod vehicle;
mod vehicle_table;

pub use common::{DEFAULT_SEED, load_scenario};
pub use ship::{ShipModel, ship_table};
pub use vehicle::VehicleModel;
pub use vehicle_table::vehicle_table;
