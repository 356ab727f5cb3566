//! deckland computation. `flight` is what flies; `world` is what is simulated. `flight` never
//! imports `world`.
pub mod flight;
pub mod world;
