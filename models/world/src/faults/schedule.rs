//! The actor faults of a plan, indexed per target and queried by time ([`FaultSchedule`]).

use serde::Serialize;

use super::plan::{Fault, FaultKind, FaultPlan, Target};

/// The actor faults in force for one target at one time.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ActorFaultState {
    /// A panic whose `at` has passed and which has not fired: its index in the plan. The caller
    /// panics the actor and calls [`FaultSchedule::mark_fired`]. The earliest such panic.
    pub panic_due: Option<usize>,
    /// The actor is hung until this time, s (latest end of the active hangs).
    pub hung_until: Option<f64>,
    /// Extra processing time per message, s (largest of the active slow faults).
    pub slow_per_message: Option<f64>,
    /// Probability that a message is lost, `1 − Π(1 − pᵢ)` over the active drop faults; 0 when
    /// none.
    pub drop_probability: f64,
    /// Extra delivery delay, s (largest of the active delay faults).
    pub delay_by: Option<f64>,
}

impl ActorFaultState {
    /// No fault in force.
    pub fn is_nominal(&self) -> bool {
        *self == ActorFaultState::default()
    }
}

/// The plan's faults indexed per target (sorted by start time), with the fired state of the
/// panics. Built once; queries do not allocate. The plan is assumed valid
/// ([`FaultPlan::validate`]); faults with non-finite times are simply never active.
#[derive(Clone, Debug)]
pub struct FaultSchedule {
    faults: Vec<Fault>,
    by_target: [Vec<usize>; Target::COUNT],
    fired: Vec<bool>,
}

impl FaultSchedule {
    pub fn new(plan: &FaultPlan) -> Self {
        let faults = plan.faults.clone();
        let mut by_target: [Vec<usize>; Target::COUNT] = Default::default();
        for (i, f) in faults.iter().enumerate() {
            by_target[f.target.index()].push(i);
        }
        for list in &mut by_target {
            list.sort_by(|&a, &b| faults[a].at.total_cmp(&faults[b].at).then(a.cmp(&b)));
        }
        let fired = vec![false; faults.len()];
        FaultSchedule {
            faults,
            by_target,
            fired,
        }
    }

    /// The plan's faults, indexed as in the plan.
    pub fn faults(&self) -> &[Fault] {
        &self.faults
    }

    /// Indices of the faults on `target`, sorted by start time.
    pub fn faults_for(&self, target: Target) -> &[usize] {
        &self.by_target[target.index()]
    }

    /// The actor faults in force for `target` at `t` (s, simulation time).
    pub fn actor_faults_at(&self, target: Target, t: f64) -> ActorFaultState {
        let mut s = ActorFaultState::default();
        let mut keep = 1.0;
        for &i in &self.by_target[target.index()] {
            let f = &self.faults[i];
            // Sorted by start: nothing further has started.
            if f.at > t {
                break;
            }
            if let FaultKind::Panic {} = f.kind {
                if !self.fired[i] && s.panic_due.is_none() {
                    s.panic_due = Some(i);
                }
                continue;
            }
            if !f.is_active(t) {
                continue;
            }
            match f.kind {
                FaultKind::Hang { .. } => {
                    let end = f.end();
                    s.hung_until = Some(s.hung_until.map_or(end, |u| u.max(end)));
                }
                FaultKind::Slow { per_message_s, .. } => {
                    s.slow_per_message = Some(
                        s.slow_per_message
                            .map_or(per_message_s, |v| v.max(per_message_s)),
                    );
                }
                FaultKind::Drop { probability, .. } => keep *= 1.0 - probability,
                FaultKind::Delay { by_s, .. } => {
                    s.delay_by = Some(s.delay_by.map_or(by_s, |v| v.max(by_s)));
                }
                _ => {}
            }
        }
        s.drop_probability = 1.0 - keep;
        s
    }

    /// Marks the panic at plan index `index` as fired; it is not due again. Out-of-range indices
    /// are ignored.
    pub fn mark_fired(&mut self, index: usize) {
        if let Some(f) = self.fired.get_mut(index) {
            *f = true;
        }
    }

    /// Whether the panic at `index` has fired.
    pub fn is_fired(&self, index: usize) -> bool {
        self.fired.get(index).copied().unwrap_or(false)
    }

    /// Forgets which panics fired (for a new run with the same plan).
    pub fn reset(&mut self) {
        self.fired.fill(false);
    }

    /// The first time strictly after `t` at which the state of `target` may change (a fault
    /// starts or ends), for actors that schedule a timer rather than poll.
    pub fn next_change_after(&self, target: Target, t: f64) -> Option<f64> {
        let mut next: Option<f64> = None;
        for &i in &self.by_target[target.index()] {
            let f = &self.faults[i];
            for e in [f.at, f.end()] {
                if e > t && next.is_none_or(|n| e < n) {
                    next = Some(e);
                }
            }
        }
        next
    }
}
