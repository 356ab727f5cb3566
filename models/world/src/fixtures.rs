//! Test fixtures of the world crate's unit tests.

use crate::deck::{DeckMotion, DeckMotionConfig, DeckState};

pub use deckland_flight::paper::table3_markers;

/// A deck at rest at the origin, level, heading north.
pub fn still_deck() -> DeckState {
    DeckMotion::new(&DeckMotionConfig::stationary([0.0, 0.0, 0.0], 0.0), 0)
        .unwrap()
        .state(0.0)
}
