//! deckland: the command line around the onboard application (crate `deckland-onboard`) and
//! the simulator it flies against.
//!
//! - [`simulated`]: the onboard crate's actors flown against the simulated world's actor.
//! - The simulator front end: scenario loading ([`config`]), one landing with its outputs
//!   ([`sim`]; the time series' columns, writer and reader in [`timeseries`]), Monte Carlo
//!   campaigns and sweeps ([`campaign`]), the forecast check ([`forecast`]), figures and tables
//!   ([`report`]), log replay ([`replay`]) and the autopilot emulator ([`sitl`]).
//! - [`cli`]: the `deckland` command line over all of it, `deckland fly` included.

pub mod campaign;
pub mod cli;
pub mod config;
pub mod forecast;
pub mod replay;
pub mod report;
pub mod sim;
pub mod simulated;
pub mod sitl;
pub mod timeseries;
