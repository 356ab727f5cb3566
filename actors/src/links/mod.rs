//! MAVLink links: framing and signing ([`codec`]), UDP transport ([`udp`]), and the protocol
//! components that the link actors run: the autopilot ([`autopilot`]) and the ground station
//! ([`gcs`]).

pub mod autopilot;
pub mod codec;
pub mod frames;
pub mod gcs;
pub mod udp;
