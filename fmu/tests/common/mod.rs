//! What the FMU tests share: the scenario the packages are built from, and the three models
//! stepped natively as a Jacobi master (fmucontainer's parallel mode) steps them.

#![allow(dead_code)]

use deckland_fmu::kind::{AnyModel, FmuKind};
use deckland_fmu::vars::{Causality, Kind, Table};
use deckland_fmu::world::{ship_table, vehicle_table};
use deckland_world::scenario::Scenario;

/// The scenario `ci/fmu` builds the packages from.
pub fn scenario() -> Scenario {
    deckland::config::load("paper-moving")
        .expect("paper-moving")
        .scenario
}

pub fn dir_with(sc: &Scenario) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!(
        "deckland-world-fmu-{}-{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("scenario.toml"), toml::to_string(sc).unwrap()).unwrap();
    std::fs::write(
        d.join("flight.toml"),
        toml::to_string(&sc.flight_config()).unwrap(),
    )
    .unwrap();
    d
}

pub fn find<'a>(t: &'a Table, name: &str) -> Option<&'a deckland_fmu::vars::Var> {
    t.vars.iter().find(|v| v.name == name)
}

/// Copies the outputs of `from` to the inputs of `to` that have the same name.
pub fn link(from: (&Table, &AnyModel), to: (&Table, &mut AnyModel)) {
    for v in to.0.vars.iter().filter(|v| v.causality == Causality::Input) {
        let Some(o) = find(from.0, &v.name) else {
            continue;
        };
        let (src, dst) = (from.1.values(), to.1.values_mut());
        let (i, j) = (o.vr as usize, v.vr as usize);
        match v.kind {
            Kind::Real => dst.reals[j] = src.reals[i],
            Kind::Integer => dst.ints[j] = src.ints[i],
            Kind::Boolean => dst.bools[j] = src.bools[i],
        }
    }
}

/// What a chain run ends with.
#[derive(Debug)]
pub struct ChainRun {
    pub outcome: i32,
    pub safe: bool,
    pub touchdown_t: f64,
    pub vertical_speed: f64,
    pub horizontal_speed: f64,
    pub miss: f64,
    pub final_phase: i32,
    pub events: Vec<String>,
    /// After contact the true relative pose stayed as at contact (the vehicle rides the deck).
    pub rode_the_deck: bool,
}

/// Ship, vehicle and flight models stepped natively to `stop` s in 5 ms steps at `t = k h`,
/// every model on the others' outputs of the last communication point, with the ship's
/// `time_offset` and both world models' `seed` set.
pub fn jacobi_chain(seed: i32, offset: f64, stop: f64) -> ChainRun {
    let sc = scenario();
    let dir = dir_with(&sc);
    let (ts, tv, tf) = (
        ship_table(),
        vehicle_table(&sc).unwrap(),
        Table::new(&sc.flight_config()),
    );
    let mut ship = AnyModel::load(FmuKind::Ship, &dir).unwrap();
    let mut vehicle = AnyModel::load(FmuKind::Vehicle, &dir).unwrap();
    let mut flight = AnyModel::load(FmuKind::Flight, &dir).unwrap();
    ship.values_mut().reals[ts.vr("time_offset") as usize] = offset;
    ship.values_mut().ints[ts.vr("seed") as usize] = seed;
    vehicle.values_mut().ints[tv.vr("seed") as usize] = seed;
    ship.build(0.0).unwrap();
    link((&ts, &ship), (&tv, &mut vehicle));
    vehicle.build(0.0).unwrap();
    flight.build(0.0).unwrap();
    let h = 0.005;
    let (mut k, mut t) = (0u32, 0.0);
    let mut events = Vec::new();
    let mut landed_truth = None;
    let mut rode = true;
    while t < stop - 1e-9 {
        link((&ts, &ship), (&tv, &mut vehicle));
        link((&tf, &flight), (&tv, &mut vehicle));
        link((&tv, &vehicle), (&tf, &mut flight));
        for m in [&mut ship, &mut vehicle, &mut flight] {
            if let Some(e) = m.step(t, h).unwrap() {
                events.push(e);
            }
        }
        k += 1;
        t = k as f64 * h;
        let v = vehicle.values();
        if v.bools[tv.vr("autopilot.landed") as usize] {
            let z = v.reals[tv.vr("truth.z") as usize];
            let z0 = *landed_truth.get_or_insert(z);
            rode &= (z - z0).abs() < 1e-9;
        }
    }
    let v = vehicle.values();
    let r = |n: &str| v.reals[tv.vr(n) as usize];
    ChainRun {
        outcome: v.ints[tv.vr("outcome") as usize],
        safe: v.bools[tv.vr("touchdown.safe") as usize],
        touchdown_t: r("touchdown.t"),
        vertical_speed: r("touchdown.vertical_speed"),
        horizontal_speed: r("touchdown.horizontal_speed"),
        miss: r("touchdown.miss"),
        final_phase: flight.values().ints[tf.vr("phase") as usize],
        events,
        rode_the_deck: rode && landed_truth.is_some(),
    }
}
