//! The FMI 2.0 co-simulation C ABI: all 34 functions of the standard (common + CS), each body
//! behind `catch_unwind` (a panic returns `fmi2Error` and the host lives), the standard's
//! call-order state machine enforced (a call out of order returns `fmi2Error` and says why
//! through the logger). No global state: an instance owns everything.

use std::ffi::{CStr, CString, c_char, c_int, c_void};
use std::panic::catch_unwind;
use std::path::PathBuf;

use crate::kind::{AnyModel, FmuKind};
use crate::session::{Session, host_slice, host_slice_mut};
use crate::vars::Kind;

pub type Component = *mut c_void;
pub type Env = *mut c_void;
pub type Status = c_int;
pub const OK: Status = 0;
pub const WARNING: Status = 1;
pub const DISCARD: Status = 2;
pub const ERROR: Status = 3;

type Logger = unsafe extern "C" fn(Env, *const c_char, Status, *const c_char, *const c_char, ...);

#[repr(C)]
pub struct CallbackFunctions {
    logger: Option<Logger>,
    allocate_memory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    free_memory: Option<unsafe extern "C" fn(*mut c_void)>,
    step_finished: Option<unsafe extern "C" fn(Env, Status)>,
    component_environment: Env,
}

/// The standard's states (FMI 2.0, section 4.2.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum State {
    Instantiated,
    InitializationMode,
    StepComplete,
    Terminated,
    Error,
}
use State::*;

struct Instance {
    name: CString,
    env: Env,
    logger: Option<Logger>,
    logging: bool,
    s: Session<State>,
}

impl Instance {
    fn log(&self, status: Status, category: &str, msg: &str) {
        if !self.logging && status == OK {
            return;
        }
        let Some(logger) = self.logger else { return };
        // The logger formats the message as printf does.
        let msg = CString::new(msg.replace('%', "%%")).unwrap_or_default();
        let cat = CString::new(category).unwrap_or_default();
        // SAFETY: the host's logger, called with NUL-terminated strings that outlive the call.
        unsafe {
            logger(
                self.env,
                self.name.as_ptr(),
                status,
                cat.as_ptr(),
                msg.as_ptr(),
            )
        };
    }
}

impl crate::session::Guarded for Instance {
    const ABI: &'static str = "fmi2";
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
    c: Component,
    func: &str,
    allowed: &[State],
    f: impl FnOnce(&mut Instance) -> Status,
) -> Status {
    crate::session::guard::<Instance>(c, func, allowed, ERROR, f)
}

const ALL: &[State] = &[
    Instantiated,
    InitializationMode,
    StepComplete,
    Terminated,
    Error,
];
const SET_STATES: &[State] = &[Instantiated, InitializationMode, StepComplete];
const GET_STATES: &[State] = &[InitializationMode, StepComplete, Terminated, Error];

#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    c"default".as_ptr()
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    c"2.0".as_ptr()
}

fn resource_dir(location: *const c_char) -> Option<PathBuf> {
    if location.is_null() {
        return None;
    }
    // SAFETY: a NUL-terminated string from the host.
    let s = unsafe { CStr::from_ptr(location) }.to_str().ok()?;
    let path = s
        .strip_prefix("file://localhost")
        .or_else(|| s.strip_prefix("file://"))
        .or_else(|| s.strip_prefix("file:"))
        .unwrap_or(s);
    // Percent-decoding of the few characters paths here may carry.
    let path = path.replace("%20", " ");
    Some(PathBuf::from(path))
}

/// # Safety
/// Called by an FMI host with the standard's arguments.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2Instantiate(
    instance_name: *const c_char,
    fmu_type: c_int,
    guid: *const c_char,
    resource_location: *const c_char,
    functions: *const CallbackFunctions,
    _visible: c_int,
    logging_on: c_int,
) -> Component {
    let r = catch_unwind(|| {
        // SAFETY: the host passes valid pointers or null.
        let (logger, env) = match unsafe { functions.as_ref() } {
            Some(f) => (f.logger, f.component_environment),
            None => (None, std::ptr::null_mut()),
        };
        let name = if instance_name.is_null() {
            CString::new("deckland").expect("name")
        } else {
            // SAFETY: NUL-terminated string from the host.
            unsafe { CStr::from_ptr(instance_name) }.to_owned()
        };
        let fail = |msg: String| {
            if let Some(l) = logger {
                let m = CString::new(msg.replace('%', "%%")).unwrap_or_default();
                // SAFETY: the host's logger with NUL-terminated strings.
                unsafe {
                    l(
                        env,
                        name.as_ptr(),
                        ERROR,
                        c"logStatusError".as_ptr(),
                        m.as_ptr(),
                    );
                }
            }
            std::ptr::null_mut()
        };
        if fmu_type != 1 {
            return fail("this FMU supports co-simulation only (fmi2CoSimulation)".into());
        }
        // SAFETY: NUL-terminated string from the host.
        let g = (!guid.is_null()).then(|| unsafe { CStr::from_ptr(guid) }.to_string_lossy());
        let Some(kind) = g.as_deref().and_then(FmuKind::from_guid) else {
            return fail(format!(
                "GUID {g:?} is none of this binary's: {}",
                FmuKind::ALL
                    .map(|k| format!("{} {}", k.identifier(), k.guid()))
                    .join(", ")
            ));
        };
        let Some(dir) = resource_dir(resource_location) else {
            return fail("no fmuResourceLocation".into());
        };
        let model = match AnyModel::load(kind, &dir) {
            Ok(m) => m,
            Err(e) => return fail(format!("{}: default configuration: {e}", kind.identifier())),
        };
        let access = match kind.table(&dir) {
            Ok(t) => crate::session::Access::new(&t),
            Err(e) => return fail(format!("{}: variable table: {e}", kind.identifier())),
        };
        let inst = Box::new(Instance {
            name: name.clone(),
            env,
            logger,
            logging: logging_on != 0,
            s: Session::new(model, access, Instantiated),
        });
        let c = Box::into_raw(inst) as Component;
        crate::session::register(c, crate::session::Handle::Instance("fmi2"));
        c
    });
    r.unwrap_or(std::ptr::null_mut())
}

/// # Safety
/// `c` from `fmi2Instantiate`, not used again.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2FreeInstance(c: Component) {
    if c.is_null() {
        return;
    }
    // Only a live instance of ours is freed: a second free, or a pointer that never was one,
    // is ignored (there is no instance to log it through).
    if crate::session::unregister(c) != Some(crate::session::Handle::Instance("fmi2")) {
        return;
    }
    let _ = catch_unwind(|| {
        // SAFETY: ours, from Box::into_raw, registered until now; freed once.
        drop(unsafe { Box::from_raw(c as *mut Instance) });
    });
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2SetDebugLogging(
    c: Component,
    logging_on: c_int,
    _n: usize,
    _categories: *const *const c_char,
) -> Status {
    guard(c, "fmi2SetDebugLogging", ALL, |i| {
        i.logging = logging_on != 0;
        OK
    })
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2SetupExperiment(
    c: Component,
    _tolerance_defined: c_int,
    _tolerance: f64,
    start_time: f64,
    _stop_time_defined: c_int,
    _stop_time: f64,
) -> Status {
    guard(c, "fmi2SetupExperiment", &[Instantiated], |i| {
        if !start_time.is_finite() {
            i.log(
                ERROR,
                "logStatusError",
                &format!("fmi2SetupExperiment: startTime {start_time} is not a finite time"),
            );
            return ERROR;
        }
        i.s.time = start_time;
        OK
    })
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2EnterInitializationMode(c: Component) -> Status {
    guard(c, "fmi2EnterInitializationMode", &[Instantiated], |i| {
        i.s.state = InitializationMode;
        OK
    })
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2ExitInitializationMode(c: Component) -> Status {
    guard(
        c,
        "fmi2ExitInitializationMode",
        &[InitializationMode],
        |i| match i.s.model.build(i.s.time) {
            Ok(()) => {
                i.s.state = StepComplete;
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
pub extern "C" fn fmi2Terminate(c: Component) -> Status {
    guard(c, "fmi2Terminate", &[StepComplete, Error], |i| {
        i.s.state = Terminated;
        OK
    })
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2Reset(c: Component) -> Status {
    guard(c, "fmi2Reset", ALL, |i| {
        i.s.reset(Instantiated);
        OK
    })
}

macro_rules! get_set {
    ($get:ident, $set:ident, $cty:ty, $field:ident, $kind:expr, $to_c:expr, $from_c:expr) => {
        /// # Safety
        /// Arrays of `n` elements, as the standard requires.
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn $get(
            c: Component,
            vr: *const u32,
            n: usize,
            value: *mut $cty,
        ) -> Status {
            guard(c, stringify!($get), GET_STATES, |i| {
                // SAFETY: n-element arrays from the host.
                let (Some(vr), Some(out)) = (unsafe { host_slice(vr, n) }, unsafe {
                    host_slice_mut(value, n)
                }) else {
                    i.log(
                        ERROR,
                        "logStatusError",
                        concat!(stringify!($get), ": null array"),
                    );
                    return ERROR;
                };
                for (r, o) in vr.iter().zip(out.iter_mut()) {
                    match i.s.model.values().$field.get(*r as usize) {
                        Some(v) => *o = $to_c(*v),
                        None => {
                            i.log(
                                ERROR,
                                "logStatusError",
                                &format!("{}: no value reference {r}", stringify!($get)),
                            );
                            return ERROR;
                        }
                    }
                }
                OK
            })
        }

        /// # Safety
        /// Arrays of `n` elements, as the standard requires.
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn $set(
            c: Component,
            vr: *const u32,
            n: usize,
            value: *const $cty,
        ) -> Status {
            guard(c, stringify!($set), SET_STATES, |i| {
                // SAFETY: n-element arrays from the host.
                let (Some(vr), Some(vals)) = (unsafe { host_slice(vr, n) }, unsafe {
                    host_slice(value, n)
                }) else {
                    i.log(
                        ERROR,
                        "logStatusError",
                        concat!(stringify!($set), ": null array"),
                    );
                    return ERROR;
                };
                let initialised = !matches!(i.s.state, Instantiated | InitializationMode);
                for (r, v) in vr.iter().zip(vals) {
                    if let Err(why) = i.s.access.settable($kind, *r, initialised) {
                        i.log(
                            ERROR,
                            "logStatusError",
                            &format!("{}: {why}", stringify!($set)),
                        );
                        return ERROR;
                    }
                    match i.s.model.values_mut().$field.get_mut(*r as usize) {
                        Some(slot) => *slot = $from_c(*v),
                        None => {
                            i.log(
                                ERROR,
                                "logStatusError",
                                &format!("{}: no value reference {r}", stringify!($set)),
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

get_set!(
    fmi2GetReal,
    fmi2SetReal,
    f64,
    reals,
    Kind::Real,
    |v: f64| v,
    |v: f64| v
);
get_set!(
    fmi2GetInteger,
    fmi2SetInteger,
    c_int,
    ints,
    Kind::Integer,
    |v: i32| v,
    |v: c_int| v
);
get_set!(
    fmi2GetBoolean,
    fmi2SetBoolean,
    c_int,
    bools,
    Kind::Boolean,
    |v: bool| v as c_int,
    |v: c_int| v != 0
);

/// # Safety
/// As the standard requires. There are no string variables.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetString(
    c: Component,
    _vr: *const u32,
    n: usize,
    _v: *mut *const c_char,
) -> Status {
    guard(c, "fmi2GetString", GET_STATES, |i| {
        if n == 0 {
            return OK;
        }
        i.log(
            ERROR,
            "logStatusError",
            "fmi2GetString: this FMU has no string variables",
        );
        ERROR
    })
}

/// # Safety
/// As the standard requires. There are no string variables.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetString(
    c: Component,
    _vr: *const u32,
    n: usize,
    _v: *const *const c_char,
) -> Status {
    guard(c, "fmi2SetString", SET_STATES, |i| {
        if n == 0 {
            return OK;
        }
        i.log(
            ERROR,
            "logStatusError",
            "fmi2SetString: this FMU has no string variables",
        );
        ERROR
    })
}

/// # Safety
/// `state` is a writable pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetFMUstate(c: Component, state: *mut *mut c_void) -> Status {
    guard(c, "fmi2GetFMUstate", ALL, |i| {
        // SAFETY: the host's writable slot.
        let r = unsafe { i.s.save("fmi2", state) };
        crate::session::answer(i, "fmi2GetFMUstate", r, OK, ERROR)
    })
}

/// # Safety
/// `state` from `fmi2GetFMUstate` of this FMU.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetFMUstate(c: Component, state: *mut c_void) -> Status {
    guard(c, "fmi2SetFMUstate", ALL, |i| {
        let r = i.s.restore("fmi2", state);
        crate::session::answer(i, "fmi2SetFMUstate", r, OK, ERROR)
    })
}

/// # Safety
/// `state` points to a snapshot from `fmi2GetFMUstate` (or null).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2FreeFMUstate(c: Component, state: *mut *mut c_void) -> Status {
    guard(c, "fmi2FreeFMUstate", ALL, |i| {
        // SAFETY: the host's slot.
        let r = unsafe { Session::<State>::free("fmi2", state) };
        crate::session::answer(i, "fmi2FreeFMUstate", r, OK, ERROR)
    })
}

fn unsupported(c: Component, func: &str, why: &str) -> Status {
    crate::session::unsupported::<Instance>(c, func, why, ALL, ERROR)
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2SerializedFMUstateSize(
    c: Component,
    _s: *mut c_void,
    _size: *mut usize,
) -> Status {
    unsupported(
        c,
        "fmi2SerializedFMUstateSize",
        "canSerializeFMUstate is false",
    )
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2SerializeFMUstate(
    c: Component,
    _s: *mut c_void,
    _b: *mut u8,
    _n: usize,
) -> Status {
    unsupported(c, "fmi2SerializeFMUstate", "canSerializeFMUstate is false")
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2DeSerializeFMUstate(
    c: Component,
    _b: *const u8,
    _n: usize,
    _s: *mut *mut c_void,
) -> Status {
    unsupported(
        c,
        "fmi2DeSerializeFMUstate",
        "canSerializeFMUstate is false",
    )
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetDirectionalDerivative(
    c: Component,
    _u: *const u32,
    _nu: usize,
    _z: *const u32,
    _nz: usize,
    _du: *const f64,
    _dz: *mut f64,
) -> Status {
    unsupported(
        c,
        "fmi2GetDirectionalDerivative",
        "providesDirectionalDerivative is false",
    )
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2SetRealInputDerivatives(
    c: Component,
    _vr: *const u32,
    _n: usize,
    _order: *const c_int,
    _v: *const f64,
) -> Status {
    unsupported(
        c,
        "fmi2SetRealInputDerivatives",
        "canInterpolateInputs is false",
    )
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetRealOutputDerivatives(
    c: Component,
    _vr: *const u32,
    _n: usize,
    _order: *const c_int,
    _v: *mut f64,
) -> Status {
    unsupported(
        c,
        "fmi2GetRealOutputDerivatives",
        "maxOutputDerivativeOrder is 0",
    )
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2DoStep(c: Component, t: f64, h: f64, _no_prior: c_int) -> Status {
    guard(c, "fmi2DoStep", &[StepComplete], |i| {
        let r = i.s.step(t, h);
        log_step(i, "fmi2DoStep", t, r)
    })
}

/// Logs what a step did and gives its status.
fn log_step(
    i: &Instance,
    func: &str,
    t: f64,
    r: Result<crate::session::Stepped, String>,
) -> Status {
    match r {
        Ok(s) => {
            if let Some(at) = s.time_mismatch {
                i.log(
                    WARNING,
                    "logStatusWarning",
                    &format!("{func} at t={t}, but the FMU was at {at}"),
                );
            }
            if let Some(e) = &s.event {
                i.log(OK, "logEvents", e);
            }
            OK
        }
        Err(e) => {
            i.log(ERROR, "logStatusError", &format!("{func}: {e}"));
            ERROR
        }
    }
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2CancelStep(c: Component) -> Status {
    unsupported(c, "fmi2CancelStep", "steps are not asynchronous")
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetStatus(c: Component, _kind: c_int, _v: *mut Status) -> Status {
    unsupported(c, "fmi2GetStatus", "steps are not asynchronous")
}

/// # Safety
/// `v` is writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetRealStatus(c: Component, kind: c_int, v: *mut f64) -> Status {
    guard(c, "fmi2GetRealStatus", ALL, |i| {
        // fmi2LastSuccessfulTime = 2
        if kind == 2 && !v.is_null() {
            // SAFETY: writable pointer from the host.
            unsafe { *v = i.s.time };
            return OK;
        }
        DISCARD
    })
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetIntegerStatus(c: Component, _kind: c_int, _v: *mut c_int) -> Status {
    unsupported(c, "fmi2GetIntegerStatus", "no integer status")
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetBooleanStatus(c: Component, _kind: c_int, _v: *mut c_int) -> Status {
    unsupported(c, "fmi2GetBooleanStatus", "steps are not asynchronous")
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetStringStatus(
    c: Component,
    _kind: c_int,
    _v: *mut *const c_char,
) -> Status {
    unsupported(c, "fmi2GetStringStatus", "steps are not asynchronous")
}
