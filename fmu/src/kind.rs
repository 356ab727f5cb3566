//! The three FMUs of the one library: deckland's flight core, the ship and the vehicle. Each has
//! its own model identifier (the binary is copied under each), GUID, variable table and
//! resource file; the GUID (FMI 3.0: instantiation token) the host passes at instantiation picks
//! the model.

use std::path::Path;

use crate::model::Model;
use crate::vars::{Table, Values};
use crate::world::{ShipModel, VehicleModel, load_scenario, ship_table, vehicle_table};

/// The flight FMU's GUID; changes whenever its variable table changes.
pub const FLIGHT_GUID: &str = "{6d656b6c-6431-4b7f-9a55-deck1and0003}";

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FmuKind {
    /// The flight core: estimator, phases, guidance, control (`deckland.fmu`).
    Flight,
    /// The ship's deck motion (`deckland-ship.fmu`).
    Ship,
    /// The vehicle with its autopilot, IMU and camera geometry (`deckland-vehicle.fmu`).
    Vehicle,
}

impl FmuKind {
    pub const ALL: [FmuKind; 3] = [FmuKind::Flight, FmuKind::Ship, FmuKind::Vehicle];

    /// The `modelIdentifier`: the binary's file name without extension.
    pub fn identifier(self) -> &'static str {
        match self {
            FmuKind::Flight => "deckland",
            FmuKind::Ship => "deckland_ship",
            FmuKind::Vehicle => "deckland_vehicle",
        }
    }

    /// The name on the command line and of the package (`deckland-ship.fmu`).
    pub fn name(self) -> &'static str {
        match self {
            FmuKind::Flight => "flight",
            FmuKind::Ship => "ship",
            FmuKind::Vehicle => "vehicle",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Changes whenever the kind's variable table changes.
    pub fn guid(self) -> &'static str {
        match self {
            FmuKind::Flight => FLIGHT_GUID,
            FmuKind::Ship => "{6d656b6c-6431-4b7f-9a55-0000000005e1}",
            FmuKind::Vehicle => "{6d656b6c-6431-4b7f-9a55-0000000000ee}",
        }
    }

    pub fn from_guid(guid: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.guid() == guid)
    }

    /// The file in `resources/` the model is built from.
    pub fn resource_file(self) -> &'static str {
        match self {
            FmuKind::Flight => "flight.toml",
            FmuKind::Ship | FmuKind::Vehicle => "scenario.toml",
        }
    }

    pub fn description(self) -> &'static str {
        match self {
            FmuKind::Flight => {
                "Deck estimator (12-state UKF), tau guidance and control for landing a multirotor on a moving deck"
            }
            FmuKind::Ship => "Ship deck motion of a deckland scenario: the deck's pose and rates",
            FmuKind::Vehicle => {
                "Multirotor with its autopilot, wind, IMU and camera geometry over a given deck (deckland scenario)"
            }
        }
    }

    /// The variable table of the kind built from the resources in `dir`.
    pub fn table(self, dir: &Path) -> Result<Table, String> {
        match self {
            FmuKind::Flight => Ok(Table::new(&crate::model::load_config(dir)?)),
            FmuKind::Ship => Ok(ship_table()),
            FmuKind::Vehicle => vehicle_table(&load_scenario(dir)?),
        }
    }
}

/// One of the three models, as an instance holds it.
#[derive(Clone, Debug)]
pub enum AnyModel {
    Flight(Box<Model>),
    Ship(Box<ShipModel>),
    Vehicle(Box<VehicleModel>),
}

impl AnyModel {
    /// The model of `kind` from the resources in `dir`, every variable at its start value.
    pub fn load(kind: FmuKind, dir: &Path) -> Result<Self, String> {
        Ok(match kind {
            FmuKind::Flight => {
                AnyModel::Flight(Box::new(Model::new(crate::model::load_config(dir)?)))
            }
            FmuKind::Ship => AnyModel::Ship(Box::new(ShipModel::new(load_scenario(dir)?))),
            FmuKind::Vehicle => {
                AnyModel::Vehicle(Box::new(VehicleModel::new(load_scenario(dir)?)?))
            }
        })
    }

    pub fn kind(&self) -> FmuKind {
        match self {
            AnyModel::Flight(_) => FmuKind::Flight,
            AnyModel::Ship(_) => FmuKind::Ship,
            AnyModel::Vehicle(_) => FmuKind::Vehicle,
        }
    }

    pub fn values(&self) -> &Values {
        match self {
            AnyModel::Flight(m) => &m.values,
            AnyModel::Ship(m) => &m.values,
            AnyModel::Vehicle(m) => &m.values,
        }
    }

    pub fn values_mut(&mut self) -> &mut Values {
        match self {
            AnyModel::Flight(m) => &mut m.values,
            AnyModel::Ship(m) => &mut m.values,
            AnyModel::Vehicle(m) => &mut m.values,
        }
    }

    /// Builds the model from its parameters at the end of initialisation, at time `t0`.
    pub fn build(&mut self, t0: f64) -> Result<(), String> {
        match self {
            AnyModel::Flight(m) => m.build(),
            AnyModel::Ship(m) => m.build(t0),
            AnyModel::Vehicle(m) => m.build(t0),
        }
    }

    /// One communication step from `t` over `h`; an event to log (a phase change, the
    /// touchdown).
    pub fn step(&mut self, t: f64, h: f64) -> Result<Option<String>, String> {
        match self {
            AnyModel::Flight(m) => {
                let before = m.phase();
                m.step(t)?;
                let after = m.phase();
                // The reason as the flight log names it (`/phase`), and what the decision saw.
                let why = m.last_event.map_or(String::new(), |e| match e.detail {
                    Some(d) => format!(" ({}; {})", e.reason.name(), d.describe()),
                    None => format!(" ({})", e.reason.name()),
                });
                Ok((before != after).then(|| format!("t={t}: phase {before} -> {after}{why}")))
            }
            AnyModel::Ship(m) => m.step(t, h),
            AnyModel::Vehicle(m) => m.step(t, h),
        }
    }
}
