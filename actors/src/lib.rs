//! deckland: the onboard application and the command line around it.
//!
//! - [`app`]: the actix actors (sensing, estimation, guidance, control, the flight log, the
//!   simulated world's actor) and their supervision; [`links`] and [`sensing`]: the MAVLink
//!   autopilot and ground-station links and the OpenCV camera; [`flightlog`]: the MCAP log.
//! - The simulator front end: scenario loading ([`config`]), one landing with its outputs
//!   ([`sim`]; the time series' columns, writer and reader in [`timeseries`]), Monte Carlo campaigns and sweeps ([`campaign`], [`stats`]), the forecast check
//!   ([`forecast`]), figures and tables ([`report`]), log replay ([`replay`]) and the autopilot
//!   emulator ([`sitl`]).
//! - [`cli`]: the `deckland` command line over all of it.

pub mod app;
pub mod campaign;
pub mod cli;
pub mod config;
pub mod flightlog;
pub mod forecast;
pub mod links;
pub mod replay;
pub mod report;
pub mod sensing;
pub mod sim;
pub mod sitl;
pub mod stats;
pub mod timeseries;
