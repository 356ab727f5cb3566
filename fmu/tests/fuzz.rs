//! The FMU's setters and state calls under random call sequences (the fuzz harness's FMU
//! target; the others are `actors/tests/fuzz.rs`), for a fixed budget from a fixed seed
//! (`DECKLAND_FUZZ_SEED=N` explores from another). The claim: whatever the host calls, in
//! whatever order, with whatever value references, values, times and pointers, every call
//! returns a status of the standard and nothing crashes; the instance is freed at the end.

mod common;

use std::ffi::{CString, c_void};

use proptest::prelude::*;
#[path = "../../tests/support/fuzz_runner.rs"]
mod fuzz_runner;

use common::{dir_with, scenario};
use deckland_fmu::fmi2::*;
use deckland_fmu::kind::FmuKind;

const CASES: u32 = 512;

#[derive(Clone, Debug)]
enum Op {
    SetReal(u32, f64),
    SetInteger(u32, i32),
    SetBoolean(u32, i32),
    GetReal(u32),
    DoStep(f64, f64),
    GetState,
    SetState(usize),
    FreeState(usize),
    SetGarbageState(usize),
    Setup(f64),
    EnterInit,
    ExitInit,
    Reset,
    Terminate,
}

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<f64>(),
        Just(f64::NAN),
        Just(f64::INFINITY),
        -10.0..10.0f64,
        Just(0.0)
    ]
}

fn op() -> impl Strategy<Value = Op> {
    let vr = prop_oneof![0..200u32, any::<u32>()];
    prop_oneof![
        (vr.clone(), value()).prop_map(|(r, v)| Op::SetReal(r, v)),
        (vr.clone(), any::<i32>()).prop_map(|(r, v)| Op::SetInteger(r, v)),
        (vr.clone(), any::<i32>()).prop_map(|(r, v)| Op::SetBoolean(r, v)),
        vr.prop_map(Op::GetReal),
        (value(), value()).prop_map(|(t, h)| Op::DoStep(t, h)),
        (0.0..2.0f64, 0.001..0.02f64).prop_map(|(t, h)| Op::DoStep(t, h)),
        Just(Op::GetState),
        (0..4usize).prop_map(Op::SetState),
        (0..4usize).prop_map(Op::FreeState),
        any::<usize>().prop_map(Op::SetGarbageState),
        value().prop_map(Op::Setup),
        Just(Op::EnterInit),
        Just(Op::ExitInit),
        Just(Op::Reset),
        Just(Op::Terminate),
    ]
}

/// Why: an FMU runs inside someone else's process, called by a master that may be buggy or
/// hostile. What: random sequences of 0–48 calls on a flight instance (setters, getters, steps
/// at any time and size, FMU states got, set, freed twice and invented, the standard's mode
/// calls in any order): every status is one of the standard's five, and nothing crashes.
#[test]
fn random_call_sequences_return_statuses_and_never_crash() {
    let dir = dir_with(&scenario());
    let loc = CString::new(format!("file://{}", dir.display())).unwrap();
    let guid = CString::new(FmuKind::Flight.guid()).unwrap();
    let mut runner = fuzz_runner::seeded_runner(CASES);
    let status = |s: i32| assert!((0..=4).contains(&s), "status {s}");
    runner
        .run(&prop::collection::vec(op(), 0..48), |ops| {
            // SAFETY: the standard's arguments; state slots are ours; invented states are
            // the point (the FMU must refuse them).
            unsafe {
                let c = fmi2Instantiate(
                    c"fuzz".as_ptr(),
                    1,
                    guid.as_ptr(),
                    loc.as_ptr(),
                    std::ptr::null(),
                    0,
                    0,
                );
                assert!(!c.is_null());
                let mut states: Vec<*mut c_void> = Vec::new();
                for op in ops {
                    match op {
                        Op::SetReal(r, v) => status(fmi2SetReal(c, &r, 1, &v)),
                        Op::SetInteger(r, v) => status(fmi2SetInteger(c, &r, 1, &v)),
                        Op::SetBoolean(r, v) => status(fmi2SetBoolean(c, &r, 1, &v)),
                        Op::GetReal(r) => {
                            let mut v = 0.0;
                            status(fmi2GetReal(c, &r, 1, &mut v));
                        }
                        Op::DoStep(t, h) => status(fmi2DoStep(c, t, h, 1)),
                        Op::GetState => {
                            let mut s = std::ptr::null_mut();
                            status(fmi2GetFMUstate(c, &mut s));
                            if !s.is_null() {
                                states.push(s);
                            }
                        }
                        Op::SetState(k) => {
                            if let Some(s) = states.get(k) {
                                status(fmi2SetFMUstate(c, *s));
                            }
                        }
                        Op::FreeState(k) => {
                            // Freed through a copy of the pointer: the kept one is now stale,
                            // and setting or freeing it again must be refused.
                            if let Some(s) = states.get(k) {
                                let mut copy = *s;
                                status(fmi2FreeFMUstate(c, &mut copy));
                            }
                        }
                        Op::SetGarbageState(p) => {
                            status(fmi2SetFMUstate(c, (p | 1) as *mut c_void));
                        }
                        Op::Setup(t) => status(fmi2SetupExperiment(c, 0, 0.0, t, 0, 0.0)),
                        Op::EnterInit => status(fmi2EnterInitializationMode(c)),
                        Op::ExitInit => status(fmi2ExitInitializationMode(c)),
                        Op::Reset => status(fmi2Reset(c)),
                        Op::Terminate => status(fmi2Terminate(c)),
                    }
                }
                for mut s in states {
                    // Some are freed already: refused, not double-freed.
                    status(fmi2FreeFMUstate(c, &mut s));
                }
                fmi2FreeInstance(c);
            }
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
}
