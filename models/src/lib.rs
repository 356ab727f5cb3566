//! deckland computation. `flight` is what flies; `world` is what is simulated. `flight` never
//! imports `world`.
#[cfg(test)]
pub(crate) mod fixtures;
pub mod flight;
pub mod world;
