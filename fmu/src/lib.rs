//! deckland as FMI co-simulation FMUs, from one library: the flight core (deck estimator,
//! flight phases, guidance, control), and the world's ship and vehicle, so that a chain made only
//! of FMUs runs in any master ([`kind`]). The variable tables ([`vars`], [`world`]), the models
//! ([`model`], [`world`]), `modelDescription.xml` generated from the tables ([`xml`]), the C ABIs
//! of FMI 2.0 ([`fmi2`]) and FMI 3.0 ([`fmi3`]), and the package layout ([`package`]). `ci/fmu`
//! packages each model twice (FMI 2.0 and 3.0); `fmu/README.md` shows their use.

pub mod fmi2;
pub mod fmi3;
pub mod kind;
pub mod model;
pub mod package;
pub mod session;
pub mod vars;
pub mod world;
pub mod xml;
