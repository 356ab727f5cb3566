//! deckland's `FlightCore` (deck estimator, flight phases, guidance, control) as an FMI 2.0
//! co-simulation FMU: the variable table ([`vars`]), the model ([`model`]),
//! `modelDescription.xml` generated from the table ([`xml`]), and the C ABIs of FMI 2.0
//! ([`fmi2`]) and FMI 3.0 ([`fmi3`]) co-simulation, both exported by the one library. `ci/fmu`
//! packages it twice: `deckland.fmu` (FMI 2.0) and `deckland-fmi3.fmu`; `fmu/README.md` shows
//! their use.

pub mod fmi2;
pub mod fmi3;
pub mod model;
pub mod session;
pub mod vars;
pub mod xml;
