//! What the FMI 2.0 and 3.0 instances share: the model, the model as instantiated (for reset),
//! the time, the standard's state (each ABI's own enum), FMU-state snapshots and one step.

use std::ffi::c_void;

use crate::kind::AnyModel;

#[derive(Clone, Debug)]
pub struct Session<S: Copy> {
    pub model: AnyModel,
    pub initial: AnyModel,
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
    pub fn new(model: AnyModel, state: S) -> Self {
        Session {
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

    /// Stores a snapshot in `*slot` (replacing one already there); false for a null slot.
    ///
    /// # Safety
    /// `slot` is null or writable, and `*slot` null or a snapshot of this session type.
    pub unsafe fn save(&self, slot: *mut *mut c_void) -> bool {
        if slot.is_null() {
            return false;
        }
        let snap = Box::into_raw(Box::new(self.clone())) as *mut c_void;
        // SAFETY: the caller's contract.
        unsafe {
            if !(*slot).is_null() {
                drop(Box::from_raw(*slot as *mut Self));
            }
            *slot = snap;
        }
        true
    }

    /// Restores a snapshot; false for null.
    ///
    /// # Safety
    /// `snap` is null or a live snapshot of this session type.
    pub unsafe fn restore(&mut self, snap: *mut c_void) -> bool {
        if snap.is_null() {
            return false;
        }
        // SAFETY: the caller's contract.
        *self = unsafe { &*(snap as *const Self) }.clone();
        true
    }

    /// Frees the snapshot in `*slot` and nulls it.
    ///
    /// # Safety
    /// `slot` is null or points to null or a snapshot of this session type, freed once.
    pub unsafe fn free(slot: *mut *mut c_void) {
        if slot.is_null() {
            return;
        }
        // SAFETY: the caller's contract.
        unsafe {
            if !(*slot).is_null() {
                drop(Box::from_raw(*slot as *mut Self));
                *slot = std::ptr::null_mut();
            }
        }
    }
}

/// An ABI's instance, as the call guard sees it.
pub trait Guarded {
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
    // SAFETY: a non-null instance is one of ours, from the ABI's instantiate function, not yet
    // freed; the standards forbid concurrent calls on one instance.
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
