//! What both world FMUs use: the scenario they are built from, its deck motion, and the deck
//! variables (the ship's outputs, the vehicle's inputs).

use nalgebra::{Matrix3, Vector3};

use deckland_world::deck::{DeckMotion, DeckState};
use deckland_world::runner::stream_seed;
use deckland_world::scenario::Scenario;

use crate::vars::{Causality, Kind, Table};

/// The seed both world FMUs start with: the start values of the vehicle's initial state are
/// computed over the ship's deck with this seed and no time offset.
pub const DEFAULT_SEED: i32 = 1;

pub(super) const XYZ: [&str; 3] = ["x", "y", "z"];
pub(super) const EULER: [&str; 3] = ["phi", "theta", "psi"];

/// The scenario in `resources/scenario.toml`.
pub fn load_scenario(dir: &std::path::Path) -> Result<Scenario, String> {
    let p = dir.join("scenario.toml");
    let text = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))?;
    toml::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))
}

pub(super) fn deck_motion(sc: &Scenario, seed: i32) -> Result<DeckMotion, String> {
    DeckMotion::new(&sc.deck, stream_seed(seed as u64, 1)).map_err(|e| format!("deck: {e}"))
}

/// The deck-state outputs (ship) or inputs (vehicle), in this order: position, velocity,
/// acceleration, attitude, angular rate, angular acceleration (the last three only if `full`).
pub(super) fn add_deck_vars(
    t: &mut Table,
    causality: Causality,
    full: bool,
    start: Option<&DeckState>,
) {
    let s = |v: f64| start.map(|_| v);
    let zero = DeckState {
        t: 0.0,
        position: Vector3::zeros(),
        velocity: Vector3::zeros(),
        acceleration: Vector3::zeros(),
        r_id: Matrix3::identity(),
        omega: Vector3::zeros(),
        alpha: Vector3::zeros(),
    };
    let d = start.unwrap_or(&zero);
    let e = d.euler();
    for (i, a) in XYZ.iter().enumerate() {
        let n = format!("deck.position.{a}");
        t.add(
            &n,
            Kind::Real,
            causality,
            s(d.position[i]),
            "deck origin, NED, m",
        );
    }
    for (i, a) in XYZ.iter().enumerate() {
        let n = format!("deck.velocity.{a}");
        t.add(
            &n,
            Kind::Real,
            causality,
            s(d.velocity[i]),
            "deck origin velocity, NED, m/s",
        );
    }
    if full {
        for (i, a) in XYZ.iter().enumerate() {
            let n = format!("deck.acceleration.{a}");
            let v = s(d.acceleration[i]);
            t.add(
                &n,
                Kind::Real,
                causality,
                v,
                "deck origin acceleration, NED, m/s2",
            );
        }
    }
    for (i, a) in EULER.iter().enumerate() {
        let n = format!("deck.attitude.{a}");
        t.add(
            &n,
            Kind::Real,
            causality,
            s(e[i]),
            "deck attitude, ZYX Euler (deck to NED), rad",
        );
    }
    for (i, a) in XYZ.iter().enumerate() {
        let n = format!("deck.omega.{a}");
        t.add(
            &n,
            Kind::Real,
            causality,
            s(d.omega[i]),
            "deck angular rate, deck axes, rad/s",
        );
    }
    if full {
        for (i, a) in XYZ.iter().enumerate() {
            let n = format!("deck.alpha.{a}");
            let v = s(d.alpha[i]);
            t.add(
                &n,
                Kind::Real,
                causality,
                v,
                "deck angular acceleration, deck axes, rad/s2",
            );
        }
    }
}
