//! deckland: the application crate. For now the simulator front end: scenario loading
//! ([`config`]), one simulated landing with its outputs ([`sim`]) and the command line ([`cli`]).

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
