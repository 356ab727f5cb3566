//! deckland's `FlightCore` (deck estimator, flight phases, guidance, control) as an FMI 2.0
//! co-simulation FMU: the variable table ([`vars`]), the model ([`model`]),
//! `modelDescription.xml` generated from the table ([`xml`]), and the C ABI ([`fmi2`]).
//! `ci/fmu` builds and packages `target/fmu/deckland.fmu`; `fmu/README.md` shows its use.

pub mod fmi2;
pub mod model;
pub mod vars;
pub mod xml;
