//! The FMI 3.0 co-simulation C ABI over the same [`Model`]: every function of the standard
//! exported (75), the unsupported ones (model exchange, scheduled execution, clocks, other
//! integer widths, binaries, strings, derivatives, serialisation) answering `fmi3Error` and
//! saying why through the logger; the call-order state machine enforced; each body behind
//! `catch_unwind`. `fmi3Boolean` is taken as a byte and enums as integers (C ABI).
//!
//! Value references are unique across types, as FMI 3.0 requires: `time` is 0, the table's
//! Float64 variables `1 + vr`, Int32 `1000 + vr`, Boolean `2000 + vr` ([`crate::vars::vr3`]).

use std::ffi::{CStr, CString, c_char, c_int, c_void};
use std::panic::catch_unwind;
use std::path::PathBuf;

use crate::kind::{AnyModel, FmuKind};
use crate::session::{Session, host_slice, host_slice_mut};
use crate::vars::Kind;

pub type Instance3 = *mut c_void;
pub type Status = c_int;
const OK: Status = 0;
const WARNING: Status = 1;
const ERROR: Status = 3;
type Bool3 = u8;
type LogMessage = unsafe extern "C" fn(*mut c_void, Status, *const c_char, *const c_char);

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum State {
    Instantiated,
    InitializationMode,
    StepMode,
    Terminated,
    Error,
}
use State::*;

struct Inst {
    env: *mut c_void,
    log_message: Option<LogMessage>,
    logging: bool,
    s: Session<State>,
}

impl Inst {
    fn log(&self, status: Status, category: &str, msg: &str) {
        if !self.logging && status == OK {
            return;
        }
        let Some(f) = self.log_message else { return };
        let m = CString::new(msg).unwrap_or_default();
        let c = CString::new(category).unwrap_or_default();
        // SAFETY: the host's callback with NUL-terminated strings that outlive the call.
        unsafe { f(self.env, status, c.as_ptr(), m.as_ptr()) };
    }
}

impl crate::session::Guarded for Inst {
    const ABI: &'static str = "fmi3";
    type State = State;
    fn state(&self) -> State {
        self.s.state
    }
    fn set_error(&mut self) {
        self.s.state = Error;
    }
    fn log_error(&self, msg: &str) {
        self.log(ERROR, "logStatusError", msg);
    }
}

/// [`crate::session::guard`] on this ABI's instances.
fn guard(
    c: Instance3,
    func: &str,
    allowed: &[State],
    f: impl FnOnce(&mut Inst) -> Status,
) -> Status {
    crate::session::guard::<Inst>(c, func, allowed, ERROR, f)
}

const ALL: &[State] = &[
    Instantiated,
    InitializationMode,
    StepMode,
    Terminated,
    Error,
];
const SET_STATES: &[State] = &[Instantiated, InitializationMode, StepMode];
const GET_STATES: &[State] = &[InitializationMode, StepMode, Terminated, Error];

#[unsafe(no_mangle)]
pub extern "C" fn fmi3GetVersion() -> *const c_char {
    c"3.0".as_ptr()
}

/// # Safety
/// Called by an FMI 3 host with the standard's arguments.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3InstantiateCoSimulation(
    _name: *const c_char,
    token: *const c_char,
    resource_path: *const c_char,
    _visible: Bool3,
    logging_on: Bool3,
    _event_mode_used: Bool3,
    _early_return_allowed: Bool3,
    _required: *const u32,
    _n_required: usize,
    env: *mut c_void,
    log_message: Option<LogMessage>,
    _intermediate_update: *const c_void,
) -> Instance3 {
    catch_unwind(|| {
        let fail = |msg: String| {
            if let Some(f) = log_message {
                let m = CString::new(msg).unwrap_or_default();
                // SAFETY: the host's callback with NUL-terminated strings.
                unsafe { f(env, ERROR, c"logStatusError".as_ptr(), m.as_ptr()) };
            }
            std::ptr::null_mut()
        };
        // SAFETY: NUL-terminated strings from the host (or null).
        let tok = (!token.is_null()).then(|| unsafe { CStr::from_ptr(token) }.to_string_lossy());
        let Some(kind) = tok.as_deref().and_then(FmuKind::from_guid) else {
            return fail(format!(
                "instantiationToken {tok:?} is none of this binary's: {}",
                FmuKind::ALL
                    .map(|k| format!("{} {}", k.identifier(), k.guid()))
                    .join(", ")
            ));
        };
        if resource_path.is_null() {
            return fail("no resourcePath".into());
        }
        // SAFETY: as above.
        let dir = PathBuf::from(
            unsafe { CStr::from_ptr(resource_path) }
                .to_string_lossy()
                .as_ref(),
        );
        let model = match AnyModel::load(kind, &dir) {
            Ok(m) => m,
            Err(e) => return fail(format!("{}: default configuration: {e}", kind.identifier())),
        };
        let access = match kind.table(&dir) {
            Ok(t) => crate::session::Access::new(&t),
            Err(e) => return fail(format!("{}: variable table: {e}", kind.identifier())),
        };
        let inst = Box::new(Inst {
            env,
            log_message,
            logging: logging_on != 0,
            s: Session::new(model, access, Instantiated),
        });
        let c = Box::into_raw(inst) as Instance3;
        crate::session::register(c, crate::session::Handle::Instance("fmi3"));
        c
    })
    .unwrap_or(std::ptr::null_mut())
}

/// # Safety
/// As the standard: model exchange is not supported.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3InstantiateModelExchange(
    _n: *const c_char,
    _t: *const c_char,
    _r: *const c_char,
    _v: Bool3,
    _l: Bool3,
    _e: *mut c_void,
    _m: Option<LogMessage>,
) -> Instance3 {
    std::ptr::null_mut()
}

/// # Safety
/// As the standard: scheduled execution is not supported.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3InstantiateScheduledExecution(
    _n: *const c_char,
    _t: *const c_char,
    _r: *const c_char,
    _v: Bool3,
    _l: Bool3,
    _e: *mut c_void,
    _m: Option<LogMessage>,
    _c: *const c_void,
    _lp: *const c_void,
    _up: *const c_void,
) -> Instance3 {
    std::ptr::null_mut()
}

/// # Safety
/// `c` from fmi3InstantiateCoSimulation, not used again.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3FreeInstance(c: Instance3) {
    if c.is_null() {
        return;
    }
    // Only a live instance of ours is freed (a second free, or a pointer that never was one,
    // is ignored: there is no instance to log it through).
    if crate::session::unregister(c) != Some(crate::session::Handle::Instance("fmi3")) {
        return;
    }
    let _ = catch_unwind(|| {
        // SAFETY: ours, registered until now; freed once.
        drop(unsafe { Box::from_raw(c as *mut Inst) });
    });
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi3SetDebugLogging(
    c: Instance3,
    on: Bool3,
    _n: usize,
    _cats: *const *const c_char,
) -> Status {
    guard(c, "fmi3SetDebugLogging", ALL, |i| {
        i.logging = on != 0;
        OK
    })
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi3EnterInitializationMode(
    c: Instance3,
    _tol_defined: Bool3,
    _tol: f64,
    start: f64,
    _stop_defined: Bool3,
    _stop: f64,
) -> Status {
    guard(c, "fmi3EnterInitializationMode", &[Instantiated], |i| {
        if !start.is_finite() {
            i.log(
                ERROR,
                "logStatusError",
                &format!("fmi3EnterInitializationMode: startTime {start} is not a finite time"),
            );
            return ERROR;
        }
        i.s.time = start;
        i.s.state = InitializationMode;
        OK
    })
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi3ExitInitializationMode(c: Instance3) -> Status {
    guard(
        c,
        "fmi3ExitInitializationMode",
        &[InitializationMode],
        |i| match i.s.model.build(i.s.time) {
            Ok(()) => {
                i.s.state = StepMode;
                OK
            }
            Err(e) => {
                i.log(
                    ERROR,
                    "logStatusError",
                    &format!("parameters rejected: {e}"),
                );
                ERROR
            }
        },
    )
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi3Terminate(c: Instance3) -> Status {
    guard(c, "fmi3Terminate", &[StepMode, Error], |i| {
        i.s.state = Terminated;
        OK
    })
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi3Reset(c: Instance3) -> Status {
    guard(c, "fmi3Reset", ALL, |i| {
        i.s.reset(Instantiated);
        OK
    })
}

/// Where an FMI 3.0 value reference points.
enum Slot {
    Time,
    Var(Kind, usize),
}

/// How many variables of a kind the instance's model has.
fn count(i: &Inst, k: Kind) -> usize {
    let v = i.s.model.values();
    match k {
        Kind::Real => v.reals.len(),
        Kind::Integer => v.ints.len(),
        Kind::Boolean => v.bools.len(),
    }
}

fn slot(vr: u32) -> Option<Slot> {
    match vr {
        0 => Some(Slot::Time),
        1..=999 => Some(Slot::Var(Kind::Real, vr as usize - 1)),
        1000..=1999 => Some(Slot::Var(Kind::Integer, vr as usize - 1000)),
        2000..=2999 => Some(Slot::Var(Kind::Boolean, vr as usize - 2000)),
        _ => None,
    }
}

macro_rules! get_set3 {
    ($get:ident, $set:ident, $t:ty, $kind:expr, $read:expr, $write:expr) => {
        /// # Safety
        /// Arrays as the standard requires (scalars only: `nValues == nValueReferences`).
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn $get(
            c: Instance3,
            vr: *const u32,
            n: usize,
            v: *mut $t,
            nv: usize,
        ) -> Status {
            guard(c, stringify!($get), GET_STATES, |i| {
                // SAFETY: arrays from the host.
                let (Some(vr), Some(out)) = (unsafe { host_slice(vr, n) }, unsafe {
                    host_slice_mut(v, nv)
                }) else {
                    return ERROR;
                };
                if n != nv {
                    i.log(
                        ERROR,
                        "logStatusError",
                        concat!(stringify!($get), ": scalars only"),
                    );
                    return ERROR;
                }
                for (r, o) in vr.iter().zip(out.iter_mut()) {
                    match slot(*r) {
                        Some(Slot::Time) if $kind == Kind::Real => *o = $read(i, Slot::Time),
                        Some(Slot::Var(k, x)) if k == $kind && x < count(i, k) => {
                            *o = $read(i, Slot::Var(k, x))
                        }
                        _ => {
                            i.log(
                                ERROR,
                                "logStatusError",
                                &format!("{}: no such variable {r}", stringify!($get)),
                            );
                            return ERROR;
                        }
                    }
                }
                OK
            })
        }

        /// # Safety
        /// Arrays as the standard requires (scalars only).
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn $set(
            c: Instance3,
            vr: *const u32,
            n: usize,
            v: *const $t,
            nv: usize,
        ) -> Status {
            guard(c, stringify!($set), SET_STATES, |i| {
                // SAFETY: arrays from the host.
                let (Some(vr), Some(vals)) =
                    (unsafe { host_slice(vr, n) }, unsafe { host_slice(v, nv) })
                else {
                    return ERROR;
                };
                if n != nv {
                    i.log(
                        ERROR,
                        "logStatusError",
                        concat!(stringify!($set), ": scalars only"),
                    );
                    return ERROR;
                }
                let initialised = !matches!(i.s.state, Instantiated | InitializationMode);
                for (r, x) in vr.iter().zip(vals) {
                    match slot(*r) {
                        Some(Slot::Var(k, idx)) if k == $kind && idx < count(i, k) => {
                            if let Err(why) = i.s.access.settable(k, idx as u32, initialised) {
                                i.log(
                                    ERROR,
                                    "logStatusError",
                                    &format!("{}: {why}", stringify!($set)),
                                );
                                return ERROR;
                            }
                            $write(i, idx, *x)
                        }
                        _ => {
                            i.log(
                                ERROR,
                                "logStatusError",
                                &format!("{}: no settable variable {r}", stringify!($set)),
                            );
                            return ERROR;
                        }
                    }
                }
                OK
            })
        }
    };
}

fn read_real(i: &Inst, s: Slot) -> f64 {
    match s {
        Slot::Time => i.s.time,
        Slot::Var(_, x) => i.s.model.values().reals.get(x).copied().unwrap_or(f64::NAN),
    }
}

get_set3!(
    fmi3GetFloat64,
    fmi3SetFloat64,
    f64,
    Kind::Real,
    read_real,
    |i: &mut Inst, x: usize, v: f64| {
        if let Some(s) = i.s.model.values_mut().reals.get_mut(x) {
            *s = v
        }
    }
);
get_set3!(
    fmi3GetInt32,
    fmi3SetInt32,
    i32,
    Kind::Integer,
    |i: &Inst, s: Slot| match s {
        Slot::Var(_, x) => i.s.model.values().ints.get(x).copied().unwrap_or(0),
        Slot::Time => 0,
    },
    |i: &mut Inst, x: usize, v: i32| {
        if let Some(s) = i.s.model.values_mut().ints.get_mut(x) {
            *s = v
        }
    }
);
get_set3!(
    fmi3GetBoolean,
    fmi3SetBoolean,
    Bool3,
    Kind::Boolean,
    |i: &Inst, s: Slot| match s {
        Slot::Var(_, x) => i.s.model.values().bools.get(x).copied().unwrap_or(false) as u8,
        Slot::Time => 0,
    },
    |i: &mut Inst, x: usize, v: Bool3| {
        if let Some(s) = i.s.model.values_mut().bools.get_mut(x) {
            *s = v != 0
        }
    }
);

/// # Safety
/// The flag and time pointers are writable or null.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3DoStep(
    c: Instance3,
    t: f64,
    h: f64,
    _no_prior: Bool3,
    event_needed: *mut Bool3,
    terminate: *mut Bool3,
    early_return: *mut Bool3,
    last_time: *mut f64,
) -> Status {
    guard(c, "fmi3DoStep", &[StepMode], |i| {
        let r = i.s.step(t, h);
        // SAFETY: writable flags and time from the host (or null).
        unsafe {
            for p in [event_needed, terminate, early_return] {
                if !p.is_null() {
                    *p = 0;
                }
            }
            if r.is_ok() && !last_time.is_null() {
                *last_time = i.s.time;
            }
        }
        match r {
            Ok(s) => {
                if let Some(at) = s.time_mismatch {
                    i.log(
                        WARNING,
                        "logStatusWarning",
                        &format!("fmi3DoStep at t={t}, but the FMU was at {at}"),
                    );
                }
                if let Some(e) = &s.event {
                    i.log(OK, "logEvents", e);
                }
                OK
            }
            Err(e) => {
                i.log(ERROR, "logStatusError", &format!("fmi3DoStep: {e}"));
                ERROR
            }
        }
    })
}

/// # Safety
/// `s` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3GetFMUState(c: Instance3, s: *mut *mut c_void) -> Status {
    guard(c, "fmi3GetFMUState", ALL, |i| {
        // SAFETY: the host's writable slot.
        let r = unsafe { i.s.save("fmi3", s) };
        crate::session::answer(i, "fmi3GetFMUState", r, OK, ERROR)
    })
}

/// # Safety
/// `s` from fmi3GetFMUState.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3SetFMUState(c: Instance3, s: *mut c_void) -> Status {
    guard(c, "fmi3SetFMUState", ALL, |i| {
        let r = i.s.restore("fmi3", s);
        crate::session::answer(i, "fmi3SetFMUState", r, OK, ERROR)
    })
}

/// # Safety
/// `s` points to a snapshot pointer (or null).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3FreeFMUState(c: Instance3, s: *mut *mut c_void) -> Status {
    guard(c, "fmi3FreeFMUState", ALL, |i| {
        // SAFETY: the host's slot.
        let r = unsafe { Session::<State>::free("fmi3", s) };
        crate::session::answer(i, "fmi3FreeFMUState", r, OK, ERROR)
    })
}

fn unsupported(c: Instance3, func: &str, why: &str) -> Status {
    crate::session::unsupported::<Inst>(c, func, why, ALL, ERROR)
}

/// Exports functions this FMU does not support: each logs why and answers `fmi3Error`.
macro_rules! unsupported3 {
    ($why:expr; $($name:ident($($arg:ident: $ty:ty),*);)*) => {$(
        #[unsafe(no_mangle)]
        pub extern "C" fn $name(c: Instance3, $($arg: $ty),*) -> Status {
            $(let _ = $arg;)*
            unsupported(c, stringify!($name), $why)
        }
    )*};
}

unsupported3! { "this FMU has only Float64, Int32 and Boolean variables";
    fmi3GetFloat32(a: *const u32, b: usize, d: *mut f32, e: usize);
    fmi3GetInt8(a: *const u32, b: usize, d: *mut i8, e: usize);
    fmi3GetUInt8(a: *const u32, b: usize, d: *mut u8, e: usize);
    fmi3GetInt16(a: *const u32, b: usize, d: *mut i16, e: usize);
    fmi3GetUInt16(a: *const u32, b: usize, d: *mut u16, e: usize);
    fmi3GetUInt32(a: *const u32, b: usize, d: *mut u32, e: usize);
    fmi3GetInt64(a: *const u32, b: usize, d: *mut i64, e: usize);
    fmi3GetUInt64(a: *const u32, b: usize, d: *mut u64, e: usize);
    fmi3GetString(a: *const u32, b: usize, d: *mut *const c_char, e: usize);
    fmi3GetBinary(a: *const u32, b: usize, s: *mut usize, d: *mut *const u8, e: usize);
    fmi3SetFloat32(a: *const u32, b: usize, d: *const f32, e: usize);
    fmi3SetInt8(a: *const u32, b: usize, d: *const i8, e: usize);
    fmi3SetUInt8(a: *const u32, b: usize, d: *const u8, e: usize);
    fmi3SetInt16(a: *const u32, b: usize, d: *const i16, e: usize);
    fmi3SetUInt16(a: *const u32, b: usize, d: *const u16, e: usize);
    fmi3SetUInt32(a: *const u32, b: usize, d: *const u32, e: usize);
    fmi3SetInt64(a: *const u32, b: usize, d: *const i64, e: usize);
    fmi3SetUInt64(a: *const u32, b: usize, d: *const u64, e: usize);
    fmi3SetString(a: *const u32, b: usize, d: *const *const c_char, e: usize);
    fmi3SetBinary(a: *const u32, b: usize, s: *const usize, d: *const *const u8, e: usize);
}

unsupported3! { "this FMU has no clocks (no scheduled execution, no event mode)";
    fmi3GetClock(a: *const u32, b: usize, d: *mut Bool3);
    fmi3SetClock(a: *const u32, b: usize, d: *const Bool3);
    fmi3GetIntervalDecimal(a: *const u32, b: usize, d: *mut f64, q: *mut c_int);
    fmi3GetIntervalFraction(a: *const u32, b: usize, d: *mut u64, r: *mut u64, q: *mut c_int);
    fmi3GetShiftDecimal(a: *const u32, b: usize, d: *mut f64);
    fmi3GetShiftFraction(a: *const u32, b: usize, d: *mut u64, r: *mut u64);
    fmi3SetIntervalDecimal(a: *const u32, b: usize, d: *const f64);
    fmi3SetIntervalFraction(a: *const u32, b: usize, d: *const u64, r: *const u64);
    fmi3SetShiftDecimal(a: *const u32, b: usize, d: *const f64);
    fmi3SetShiftFraction(a: *const u32, b: usize, d: *const u64, r: *const u64);
    fmi3ActivateModelPartition(a: u32, t: f64);
    fmi3EnterEventMode();
    fmi3EvaluateDiscreteStates();
    fmi3UpdateDiscreteStates(a: *mut Bool3, b: *mut Bool3, d: *mut Bool3, e: *mut Bool3, f: *mut Bool3, g: *mut f64);
    fmi3EnterConfigurationMode();
    fmi3ExitConfigurationMode();
    fmi3EnterStepMode();
}

unsupported3! { "model-exchange functions: this FMU is co-simulation only";
    fmi3EnterContinuousTimeMode();
    fmi3CompletedIntegratorStep(a: Bool3, b: *mut Bool3, d: *mut Bool3);
    fmi3SetTime(t: f64);
    fmi3SetContinuousStates(a: *const f64, n: usize);
    fmi3GetContinuousStateDerivatives(a: *mut f64, n: usize);
    fmi3GetEventIndicators(a: *mut f64, n: usize);
    fmi3GetContinuousStates(a: *mut f64, n: usize);
    fmi3GetNominalsOfContinuousStates(a: *mut f64, n: usize);
    fmi3GetNumberOfEventIndicators(n: *mut usize);
    fmi3GetNumberOfContinuousStates(n: *mut usize);
}

unsupported3! { "no dependency information, derivatives or state serialisation";
    fmi3GetNumberOfVariableDependencies(v: u32, n: *mut usize);
    fmi3GetVariableDependencies(v: u32, a: *mut usize, b: *mut u32, d: *mut usize, e: *mut c_int, n: usize);
    fmi3SerializedFMUStateSize(s: *mut c_void, n: *mut usize);
    fmi3SerializeFMUState(s: *mut c_void, b: *mut u8, n: usize);
    fmi3DeserializeFMUState(b: *const u8, n: usize, s: *mut *mut c_void);
    fmi3GetDirectionalDerivative(a: *const u32, b: usize, d: *const u32, e: usize, f: *const f64, g: usize, h: *mut f64, k: usize);
    fmi3GetAdjointDerivative(a: *const u32, b: usize, d: *const u32, e: usize, f: *const f64, g: usize, h: *mut f64, k: usize);
    fmi3GetOutputDerivatives(a: *const u32, b: usize, d: *const i32, e: *mut f64, f: usize);
}
