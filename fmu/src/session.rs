//! What the FMI 2.0 and 3.0 instances share: the model, the model as instantiated (for reset),
//! the time, the standard's state (each ABI's own enum), FMU-state snapshots and one step.

use std::collections::BTreeMap;
use std::ffi::c_void;
use std::sync::Mutex;

use crate::kind::{AnyModel, FmuKind};
use crate::vars::{Causality, Kind, Table};

/// Each variable's causality and name by kind and value reference: what the host may set, and
/// when (FMI 2.0 § 2.2.7, FMI 3.0 § 2.4.7: outputs are never set; the FMU's parameters, all
/// `fixed`, only before initialisation ends).
#[derive(Clone, Debug, Default)]
pub struct Access {
    by_kind: [Vec<Option<(Causality, String)>>; 3],
}

impl Access {
    pub fn new(t: &Table) -> Self {
        let mut a = Access::default();
        for v in &t.vars {
            let slots = &mut a.by_kind[v.kind as usize];
            let i = v.vr as usize;
            if slots.len() <= i {
                slots.resize(i + 1, None);
            }
            slots[i] = Some((v.causality, v.name.clone()));
        }
        a
    }

    /// Whether the host may set variable `vr` of `kind` now (`initialised`: after
    /// initialisation mode), else why not.
    pub fn settable(&self, kind: Kind, vr: u32, initialised: bool) -> Result<(), String> {
        match self.by_kind[kind as usize]
            .get(vr as usize)
            .and_then(|v| v.as_ref())
        {
            None => Err(format!("no {kind:?} value reference {vr}")),
            Some((Causality::Output, name)) => Err(format!("`{name}` is an output: not settable")),
            Some((Causality::Parameter, name)) if initialised => Err(format!(
                "`{name}` is a fixed parameter: settable only before initialisation ends"
            )),
            Some(_) => Ok(()),
        }
    }
}

/// What a pointer this library handed out is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Handle {
    /// An instance of an ABI (`"fmi2"`, `"fmi3"`).
    Instance(&'static str),
    /// An FMU-state snapshot of an ABI's instance of a kind.
    Snapshot(&'static str, FmuKind),
}

/// The pointers handed out and not yet freed. A call with any other (freed, garbage, another
/// library's) is refused instead of dereferenced: hosts do pass them.
static LIVE: Mutex<BTreeMap<usize, Handle>> = Mutex::new(BTreeMap::new());

fn live() -> std::sync::MutexGuard<'static, BTreeMap<usize, Handle>> {
    // A panic while holding the lock leaves the map whole (inserts and removes only).
    LIVE.lock().unwrap_or_else(|p| p.into_inner())
}

/// Records a pointer handed out.
pub fn register(p: *mut c_void, h: Handle) {
    live().insert(p as usize, h);
}

/// Forgets a pointer being freed; what it was, or `None` if it is not ours (not to be freed).
pub fn unregister(p: *mut c_void) -> Option<Handle> {
    live().remove(&(p as usize))
}

/// What a live pointer is.
pub fn handle(p: *const c_void) -> Option<Handle> {
    live().get(&(p as usize)).copied()
}

#[derive(Clone, Debug)]
pub struct Session<S: Copy> {
    pub model: AnyModel,
    pub initial: AnyModel,
    pub access: std::sync::Arc<Access>,
    pub time: f64,
    pub state: S,
}

/// What one communication step did.
pub struct Stepped {
    /// What to log of the step (a phase change, the touchdown).
    pub event: Option<String>,
    /// The step started away from the FMU's time (the host skipped or repeated time).
    pub time_mismatch: Option<f64>,
}

impl<S: Copy> Session<S> {
    pub fn new(model: AnyModel, access: Access, state: S) -> Self {
        Session {
            access: std::sync::Arc::new(access),
            initial: model.clone(),
            model,
            time: 0.0,
            state,
        }
    }

    /// Back to the model as instantiated.
    pub fn reset(&mut self, state: S) {
        self.model = self.initial.clone();
        self.time = 0.0;
        self.state = state;
    }

    /// One step from `t` over `h`; the time is set to `t + h`, not accumulated.
    pub fn step(&mut self, t: f64, h: f64) -> Result<Stepped, String> {
        if !(h > 0.0 && h.is_finite() && t.is_finite()) {
            return Err(format!("bad step t={t} h={h}"));
        }
        let time_mismatch = ((t - self.time).abs() > 1e-9 * (1.0 + t.abs())).then_some(self.time);
        let event = self.model.step(t, h)?;
        self.time = t + h;
        Ok(Stepped {
            event,
            time_mismatch,
        })
    }

    /// Stores a snapshot in `*slot`, replacing one of ours already there (the standard's reuse of
    /// a state); an error for a null slot or a slot holding a pointer that is not a live snapshot
    /// of this ABI and kind.
    ///
    /// # Safety
    /// `slot` is null or writable.
    pub unsafe fn save(&self, abi: &'static str, slot: *mut *mut c_void) -> Result<(), String> {
        if slot.is_null() {
            return Err("null state slot".into());
        }
        let mine = Handle::Snapshot(abi, self.model.kind());
        // SAFETY: the caller's contract: a writable (so readable) slot.
        let old = unsafe { *slot };
        if !old.is_null() {
            match handle(old) {
                Some(h) if h == mine => {
                    unregister(old);
                    // SAFETY: a live snapshot of ours of this type (registered), freed once.
                    drop(unsafe { Box::from_raw(old as *mut Self) });
                }
                other => return Err(snapshot_mismatch(other, mine)),
            }
        }
        let snap = Box::into_raw(Box::new(self.clone())) as *mut c_void;
        register(snap, mine);
        // SAFETY: the caller's contract.
        unsafe { *slot = snap };
        Ok(())
    }

    /// Restores a snapshot: an error unless `snap` is a live snapshot of this ABI and kind (a
    /// ship's state set on a flight instance made it a ship).
    pub fn restore(&mut self, abi: &'static str, snap: *mut c_void) -> Result<(), String> {
        let mine = Handle::Snapshot(abi, self.model.kind());
        match handle(snap) {
            // SAFETY: registered as a live snapshot of this session type.
            Some(h) if h == mine => *self = unsafe { &*(snap as *const Self) }.clone(),
            other => return Err(snapshot_mismatch(other, mine)),
        }
        Ok(())
    }

    /// Frees the snapshot in `*slot` and nulls it; an error (nothing freed) for a pointer that
    /// is not a live snapshot of this ABI.
    ///
    /// # Safety
    /// `slot` is null or readable and writable.
    pub unsafe fn free(abi: &'static str, slot: *mut *mut c_void) -> Result<(), String> {
        if slot.is_null() {
            return Ok(());
        }
        // SAFETY: the caller's contract.
        let snap = unsafe { *slot };
        if snap.is_null() {
            return Ok(());
        }
        match handle(snap) {
            Some(Handle::Snapshot(a, _)) if a == abi => {
                unregister(snap);
                // SAFETY: a live snapshot of this ABI's session type, freed once.
                drop(unsafe { Box::from_raw(snap as *mut Self) });
                // SAFETY: the caller's contract.
                unsafe { *slot = std::ptr::null_mut() };
                Ok(())
            }
            other => Err(snapshot_mismatch(
                other,
                Handle::Snapshot(abi, FmuKind::Flight),
            )),
        }
    }
}

fn snapshot_mismatch(got: Option<Handle>, want: Handle) -> String {
    match (got, want) {
        (None, _) => "not a live FMU state of this FMU (freed, or never one)".into(),
        (Some(Handle::Snapshot(_, k)), Handle::Snapshot(_, w)) if k != w => {
            format!("a state of a {k:?} instance, not of this {w:?} instance")
        }
        (Some(h), _) => format!("not a state of this instance ({h:?})"),
    }
}

/// An ABI's instance, as the call guard sees it.
pub trait Guarded {
    /// The ABI the instance belongs to, as registered.
    const ABI: &'static str;
    type State: Copy + PartialEq + std::fmt::Debug;
    fn state(&self) -> Self::State;
    /// Enters the standard's error state.
    fn set_error(&mut self);
    /// Reports an error through the host's logger.
    fn log_error(&self, msg: &str);
}

/// Runs `f` on the instance behind `c` if the call is allowed in its state, behind a panic
/// guard: a panic enters the error state and answers `error`; a call out of order is logged and
/// answers `error`.
pub fn guard<I: Guarded>(
    c: *mut c_void,
    func: &str,
    allowed: &[I::State],
    error: i32,
    f: impl FnOnce(&mut I) -> i32,
) -> i32 {
    if c.is_null() {
        return error;
    }
    // A freed or garbage pointer (or another ABI's instance) has no logger to report to.
    if handle(c) != Some(Handle::Instance(I::ABI)) {
        return error;
    }
    // SAFETY: a live instance of this ABI (registered at instantiation, unregistered when
    // freed); the standards forbid concurrent calls on one instance.
    let inst = unsafe { &mut *(c as *mut I) };
    if !allowed.contains(&inst.state()) {
        inst.log_error(&format!(
            "{func} called in state {:?}: not allowed there",
            inst.state()
        ));
        return error;
    }
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f(inst))) {
        Ok(s) => s,
        Err(p) => {
            let why = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            inst.set_error();
            inst.log_error(&format!("{func}: internal error: {why}"));
            error
        }
    }
}

/// `ok` for `Ok`; else the reason logged through the host's logger, prefixed with `func`, and
/// `error`.
pub fn answer<I: Guarded>(i: &I, func: &str, r: Result<(), String>, ok: i32, error: i32) -> i32 {
    match r {
        Ok(()) => ok,
        Err(why) => {
            i.log_error(&format!("{func}: {why}"));
            error
        }
    }
}

/// A call the FMU does not support: logged with the reason, answered `error`.
pub fn unsupported<I: Guarded>(
    c: *mut c_void,
    func: &str,
    why: &str,
    any_state: &[I::State],
    error: i32,
) -> i32 {
    guard::<I>(c, func, any_state, error, |i| {
        i.log_error(&format!("{func}: {why}"));
        error
    })
}

/// The host's array of `n` values (`None` for a null pointer with `n > 0`).
///
/// # Safety
/// `p` points to `n` readable values, or `n` is 0.
pub unsafe fn host_slice<'a, T>(p: *const T, n: usize) -> Option<&'a [T]> {
    if n == 0 {
        return Some(&[]);
    }
    // SAFETY: the caller's contract (the standards' array arguments).
    (!p.is_null()).then(|| unsafe { std::slice::from_raw_parts(p, n) })
}

/// The host's writable array of `n` values.
///
/// # Safety
/// `p` points to `n` writable values, or `n` is 0.
pub unsafe fn host_slice_mut<'a, T>(p: *mut T, n: usize) -> Option<&'a mut [T]> {
    if n == 0 {
        return Some(&mut []);
    }
    // SAFETY: as `host_slice`, writable.
    (!p.is_null()).then(|| unsafe { std::slice::from_raw_parts_mut(p, n) })
}
