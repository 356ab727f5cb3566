//! The world FMUs' models natively: the ports of the three tables link by name, the ship is the
//! scenario's deck motion, the vehicle rejects bad input with a reason, and the three models
//! stepped as a Jacobi master steps them (every model on the others' outputs of the last
//! communication point) land safely and end with the flight core landed.

mod common;

use common::{dir_with, find, jacobi_chain, scenario};
use deckland_fmu::kind::{AnyModel, FmuKind};
use deckland_fmu::vars::{Causality, Kind, Table};
use deckland_fmu::world::{DEFAULT_SEED, ship_table, vehicle_table};
use deckland_world::deck::DeckMotion;
use deckland_world::runner::stream_seed;

#[test]
fn ports_link_by_name_and_kind() {
    let sc = scenario();
    let flight = Table::new(&sc.flight_config());
    let vehicle = vehicle_table(&sc).unwrap();
    let ship = ship_table();
    let linked = |from: &Table, to: &Table| {
        to.vars
            .iter()
            .filter(|v| v.causality == Causality::Input)
            .filter(|v| {
                find(from, &v.name)
                    .is_some_and(|o| o.causality == Causality::Output && o.kind == v.kind)
            })
            .count()
    };
    let inputs = |t: &Table| {
        t.vars
            .iter()
            .filter(|v| v.causality == Causality::Input)
            .count()
    };
    // Every vehicle input comes from the ship (the deck) or the flight core (the command).
    assert_eq!(
        linked(&ship, &vehicle) + linked(&flight, &vehicle),
        inputs(&vehicle)
    );
    assert_eq!(linked(&ship, &vehicle), 18);
    // Every flight input but the operator's reset comes from the vehicle.
    assert_eq!(linked(&vehicle, &flight), inputs(&flight) - 1);
    assert!(find(&vehicle, "estimator.reset").is_none());
    assert_eq!(find(&vehicle, "frame.counter").unwrap().kind, Kind::Integer);
}

#[test]
fn ship_outputs_the_scenarios_deck_motion() {
    let sc = scenario();
    let dir = dir_with(&sc);
    let mut m = AnyModel::load(FmuKind::Ship, &dir).unwrap();
    let t = ship_table();
    let offset = 7.25;
    m.values_mut().reals[t.vr("time_offset") as usize] = offset;
    m.values_mut().ints[t.vr("seed") as usize] = 3;
    m.build(0.0).unwrap();
    let motion = DeckMotion::new(&sc.deck, stream_seed(3, 1)).unwrap();
    let mut time = 0.0;
    for _ in 0..400 {
        m.step(time, 0.005).unwrap();
        time += 0.005;
        let d = motion.state(offset + time);
        let v = &m.values().reals;
        let get = |n: &str| v[t.vr(n) as usize];
        assert_eq!(get("deck.position.y"), d.position.y);
        assert_eq!(get("deck.velocity.z"), d.velocity.z);
        assert_eq!(get("deck.attitude.phi"), d.euler().x);
        assert_eq!(get("deck.omega.y"), d.omega.y);
        assert_eq!(get("deck.alpha.x"), d.alpha.x);
        assert_eq!(get("deck.acceleration.z"), d.acceleration.z);
    }
    assert_eq!(DEFAULT_SEED, 1);
}

#[test]
fn vehicle_rejects_bad_input_with_a_reason() {
    let sc = scenario();
    let dir = dir_with(&sc);
    let t = vehicle_table(&sc).unwrap();
    let mut m = AnyModel::load(FmuKind::Vehicle, &dir).unwrap();
    m.values_mut().ints[t.vr("markers.count") as usize] = 0;
    let e = m.build(0.0).unwrap_err();
    assert!(e.contains("markers.count = 0"), "{e}");
    let mut m = AnyModel::load(FmuKind::Vehicle, &dir).unwrap();
    m.values_mut().reals[t.vr("camera.rate") as usize] = -1.0;
    let e = m.build(0.0).unwrap_err();
    assert!(e.contains("camera"), "{e}");
    let mut m = AnyModel::load(FmuKind::Vehicle, &dir).unwrap();
    m.build(0.0).unwrap();
    m.values_mut().ints[t.vr("command.mode") as usize] = 7;
    let e = m.step(0.0, 0.005).unwrap_err();
    assert!(e.contains("command.mode = 7"), "{e}");
    m.values_mut().ints[t.vr("command.mode") as usize] = 0;
    m.values_mut().reals[t.vr("deck.attitude.psi") as usize] = f64::NAN;
    let e = m.step(0.0, 0.005).unwrap_err();
    assert!(e.contains("non-finite deck input"), "{e}");
    // A non-finite command is the autopilot's to reject, and it is counted.
    let mut m = AnyModel::load(FmuKind::Vehicle, &dir).unwrap();
    m.build(0.0).unwrap();
    m.values_mut().ints[t.vr("command.mode") as usize] = 1;
    m.values_mut().reals[t.vr("command.thrust") as usize] = f64::NAN;
    m.step(0.0, 0.005).unwrap();
    assert!(m.values().ints[t.vr("command.rejected") as usize] > 0);
}

#[test]
fn the_three_models_land_as_a_jacobi_master_steps_them() {
    for (seed, offset) in [(1, 0.0), (4, 19.0)] {
        let r = jacobi_chain(seed, offset, 25.0);
        println!("seed {seed} offset {offset}: {r:?}");
        assert_eq!(r.outcome, 1, "landed");
        assert!(r.safe);
        assert_eq!(r.final_phase, 4, "the flight core ends landed");
        assert!(r.rode_the_deck);
        assert!(
            r.events
                .iter()
                .any(|e| e.contains("touchdown, landed (safe)"))
        );
    }
}
