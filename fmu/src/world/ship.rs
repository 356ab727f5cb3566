//! The ship FMU: its variable table and its model, the scenario's deck motion as a function of
//! time.

use deckland_world::deck::DeckMotion;
use deckland_world::scenario::Scenario;

use super::common::{DEFAULT_SEED, add_deck_vars, deck_motion};
use crate::vars::{Causality, Kind, Table, Values};

/// The ship FMU's table.
pub fn ship_table() -> Table {
    use Causality::*;
    let mut t = Table::empty();
    add_deck_vars(&mut t, Output, true, None);
    t.add(
        "seed",
        Kind::Integer,
        Parameter,
        Some(DEFAULT_SEED as f64),
        "random stream of the sea (irregular-sea component phases)",
    );
    t.add(
        "time_offset",
        Kind::Real,
        Parameter,
        Some(0.0),
        "deck-motion time at simulation time 0, s (the phase of the motion)",
    );
    t
}

/// The ship: the scenario's deck motion, a function of time.
#[derive(Clone, Debug)]
pub struct ShipModel {
    pub values: Values,
    scenario: Scenario,
    motion: Option<DeckMotion>,
    time_offset: f64,
}

impl ShipModel {
    pub fn new(scenario: Scenario) -> Self {
        ShipModel {
            values: ship_table().values(),
            scenario,
            motion: None,
            time_offset: 0.0,
        }
    }

    fn param_index(&self, name: &str) -> usize {
        ship_table().vr(name) as usize
    }

    pub fn build(&mut self, t0: f64) -> Result<(), String> {
        let seed = self.values.ints[self.param_index("seed")];
        self.time_offset = self.values.reals[self.param_index("time_offset")];
        if !self.time_offset.is_finite() {
            return Err(format!(
                "time_offset = {}: must be finite",
                self.time_offset
            ));
        }
        self.motion = Some(deck_motion(&self.scenario, seed)?);
        self.write(t0);
        Ok(())
    }

    fn write(&mut self, t: f64) {
        let Some(m) = &self.motion else { return };
        let d = m.state(self.time_offset + t);
        let e = d.euler();
        let r = &mut self.values.reals;
        for i in 0..3 {
            r[i] = d.position[i];
            r[3 + i] = d.velocity[i];
            r[6 + i] = d.acceleration[i];
            r[9 + i] = e[i];
            r[12 + i] = d.omega[i];
            r[15 + i] = d.alpha[i];
        }
    }

    /// The deck at `t + h`.
    pub fn step(&mut self, t: f64, h: f64) -> Result<Option<String>, String> {
        if self.motion.is_none() {
            return Err("the deck motion is not built".into());
        }
        self.write(t + h);
        Ok(None)
    }
}
