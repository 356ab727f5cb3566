//! Test fixtures shared by the unit tests of both modules.

use nalgebra::Vector3;

use crate::world::deck::{DeckMotion, DeckMotionConfig, DeckState};

/// The paper's marker layout, Table 3, deck axes, m.
pub fn table3_markers() -> Vec<Vector3<f64>> {
    vec![
        Vector3::new(-0.128, 0.0, 0.0),
        Vector3::new(0.052, 0.0, 0.0),
        Vector3::new(0.0, 0.102, 0.0),
        Vector3::new(0.0, -0.102, 0.0),
    ]
}

/// A deck at rest at the origin, level, heading north.
pub fn still_deck() -> DeckState {
    DeckMotion::new(&DeckMotionConfig::stationary([0.0, 0.0, 0.0], 0.0), 0)
        .unwrap()
        .state(0.0)
}
