//! deckland's onboard application: what runs on the companion computer. It does not depend on
//! the simulated world; it meets it (and the real vehicle) only through narrow interfaces.
//!
//! - [`app`]: the actix actors (sensing, estimation, guidance, control, the flight log), their
//!   supervision and watchdog, and `deckland fly`'s wiring to real links ([`app::onboard`]).
//! - [`links`]: MAVLink (codec and signing, UDP and serial, the autopilot and ground-station
//!   protocols, the sitl frame stream); [`sensing`]: the OpenCV camera and light detector.
//! - [`flightlog`]: the MCAP flight log, written and read.
//! - [`actor`]: who is who; [`faults`]: how injected faults reach the actors.

pub mod actor;
pub mod app;
pub mod faults;
pub mod flightlog;
pub mod links;
pub mod sensing;
pub mod stats;
