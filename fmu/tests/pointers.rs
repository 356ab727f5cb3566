//! What a careless or hostile host passes the FMI 2.0 ABI: states of another kind of instance,
//! freed and garbage pointers. Each is refused with an error status, nothing crashes, and the
//! instance goes on working.

mod common;

use std::ffi::{CString, c_void};

use common::{dir_with, find, scenario};
use deckland_fmu::fmi2::*;
use deckland_fmu::kind::FmuKind;

fn instantiate(kind: FmuKind, dir: &std::path::Path, name: &str) -> *mut c_void {
    let loc = CString::new(format!("file://{}", dir.display())).unwrap();
    let guid = CString::new(kind.guid()).unwrap();
    let name = CString::new(name).unwrap();
    // SAFETY: the standard's arguments; no callbacks.
    let c = unsafe {
        fmi2Instantiate(
            name.as_ptr(),
            1,
            guid.as_ptr(),
            loc.as_ptr(),
            std::ptr::null(),
            0,
            0,
        )
    };
    assert!(!c.is_null(), "{kind:?} instantiates");
    assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), 0);
    assert_eq!(fmi2EnterInitializationMode(c), 0);
    assert_eq!(fmi2ExitInitializationMode(c), 0);
    c
}

/// Why (issue 16, item 10): `fmi2SetFMUstate` with a state from a ship instance returned OK and
/// the flight instance silently became a ship; freed or garbage instance and state pointers
/// crashed the host. What: a ship's state set on a flight instance is an error and the flight
/// instance still steps as a flight; a freed instance, a garbage instance pointer, a freed
/// state and a garbage state are each an error (a second free of an instance is ignored); the
/// flight's own state still round-trips.
#[test]
fn states_of_other_instances_and_dead_pointers_are_refused() {
    const ERR: i32 = 3;
    let dir = dir_with(&scenario());
    let flight = instantiate(FmuKind::Flight, &dir, "flight");
    let ship = instantiate(FmuKind::Ship, &dir, "ship");
    let (mut ship_state, mut flight_state) = (std::ptr::null_mut(), std::ptr::null_mut());
    // SAFETY: writable state slots.
    unsafe {
        assert_eq!(fmi2GetFMUstate(ship, &mut ship_state), 0);
        assert_eq!(fmi2GetFMUstate(flight, &mut flight_state), 0);
        assert_eq!(
            fmi2SetFMUstate(flight, ship_state),
            ERR,
            "a ship's state on a flight"
        );
        // A slot holding the ship's state is not the flight's to replace.
        let mut borrowed = ship_state;
        assert_eq!(fmi2GetFMUstate(flight, &mut borrowed), ERR);
        assert_eq!(fmi2SetFMUstate(flight, flight_state), 0, "its own state");
        assert_eq!(
            fmi2DoStep(flight, 0.0, 0.005, 1),
            0,
            "the flight still steps"
        );

        // A garbage state pointer, and a state freed already.
        let mut garbage = 0x1234_5678usize as *mut c_void;
        assert_eq!(fmi2SetFMUstate(flight, garbage), ERR);
        assert_eq!(fmi2FreeFMUstate(flight, &mut garbage), ERR);
        let stale = flight_state;
        assert_eq!(fmi2FreeFMUstate(flight, &mut flight_state), 0);
        assert!(flight_state.is_null());
        assert_eq!(fmi2SetFMUstate(flight, stale), ERR, "a freed state");
        assert_eq!(fmi2FreeFMUstate(ship, &mut ship_state), 0);

        // A freed instance and a garbage instance pointer.
        fmi2FreeInstance(ship);
        assert_eq!(fmi2DoStep(ship, 0.0, 0.005, 1), ERR, "a freed instance");
        fmi2FreeInstance(ship); // a second free is ignored
        let junk = 0xdead_beefusize as *mut c_void;
        assert_eq!(fmi2DoStep(junk, 0.0, 0.005, 1), ERR, "a garbage instance");
        fmi2FreeInstance(junk);
        assert_eq!(fmi2DoStep(flight, 0.005, 0.005, 1), 0, "the flight goes on");
        fmi2FreeInstance(flight);
    }
}

/// Why (issue 16, item 10): setting an output returned OK (`phase` set to 4 read back 4),
/// setting the fixed parameter `vehicle.mass` after initialisation returned OK, and
/// `fmi2SetupExperiment(startTime = NaN)` returned OK. What: each is an error, and the values
/// are unchanged; a parameter is still settable before initialisation ends.
#[test]
fn outputs_fixed_parameters_and_a_nan_start_are_refused() {
    const ERR: i32 = 3;
    let sc = scenario();
    let dir = dir_with(&sc);
    let t = deckland_fmu::vars::Table::new(&sc.flight_config());
    let phase = find(&t, "phase").expect("phase").vr;
    let mass = find(&t, "vehicle.mass").expect("vehicle.mass").vr;
    let loc = CString::new(format!("file://{}", dir.display())).unwrap();
    let guid = CString::new(FmuKind::Flight.guid()).unwrap();
    // SAFETY: the standard's arguments and arrays of one element.
    unsafe {
        let c = fmi2Instantiate(
            c"f".as_ptr(),
            1,
            guid.as_ptr(),
            loc.as_ptr(),
            std::ptr::null(),
            0,
            0,
        );
        assert!(!c.is_null());
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, f64::NAN, 0, 0.0), ERR);
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), 0);
        assert_eq!(fmi2EnterInitializationMode(c), 0);
        assert_eq!(
            fmi2SetReal(c, &mass, 1, &1.9),
            0,
            "a parameter, before the end of init"
        );
        assert_eq!(fmi2ExitInitializationMode(c), 0);
        assert_eq!(
            fmi2SetReal(c, &mass, 1, &2.5),
            ERR,
            "a fixed parameter after init"
        );
        let mut m = 0.0;
        assert_eq!(fmi2GetReal(c, &mass, 1, &mut m), 0);
        assert_eq!(m, 1.9);
        assert_eq!(fmi2SetInteger(c, &phase, 1, &4), ERR, "an output");
        let mut p = -1;
        assert_eq!(fmi2GetInteger(c, &phase, 1, &mut p), 0);
        assert_ne!(p, 4);
        fmi2FreeInstance(c);
    }
}
