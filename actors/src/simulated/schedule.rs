//! The actor faults of a plan, indexed per target and queried by time ([`FaultSchedule`]): what
//! a plan answers the actors through their [`ActorFaults`] interface. For each target: the
//! earliest due panic, the latest end of the active hangs, the largest active slow and delay
//! faults, and the loss probability `1 − Π(1 − pᵢ)` over the active drop faults.

use deckland_onboard::actor::ActorId;
use deckland_onboard::faults::{ActorFaultState, ActorFaults};
use deckland_world::faults::{Fault, FaultKind, FaultPlan, Target};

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

/// The plan's target that is `actor`.
pub const fn target(actor: ActorId) -> Target {
    match actor {
        ActorId::CameraSource => Target::CameraSource,
        ActorId::Vision => Target::Vision,
        ActorId::ImuSource => Target::ImuSource,
        ActorId::Estimator => Target::Estimator,
        ActorId::Guidance => Target::Guidance,
        ActorId::Control => Target::Control,
        ActorId::AutopilotLink => Target::AutopilotLink,
        ActorId::GroundStationLink => Target::GroundStationLink,
        ActorId::FlightLog => Target::FlightLog,
        ActorId::World => Target::World,
    }
}

impl ActorFaults for FaultSchedule {
    fn faults_at(&self, actor: ActorId, t: f64) -> ActorFaultState {
        self.actor_faults_at(target(actor), t)
    }

    fn mark_fired(&mut self, index: usize) {
        FaultSchedule::mark_fired(self, index)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panic_fires_once() {
        let plan = FaultPlan {
            faults: vec![
                Fault {
                    at: 2.0,
                    target: Target::Estimator,
                    kind: FaultKind::Panic {},
                },
                Fault {
                    at: 1.0,
                    target: Target::Estimator,
                    kind: FaultKind::Panic {},
                },
                Fault {
                    at: 0.5,
                    target: Target::Guidance,
                    kind: FaultKind::Panic {},
                },
            ],
        };
        let mut s = FaultSchedule::new(&plan);
        assert_eq!(s.faults_for(Target::Estimator), &[1, 0]);
        assert_eq!(s.actor_faults_at(Target::Estimator, 0.99).panic_due, None);
        // The earliest first, and again until marked.
        assert_eq!(s.actor_faults_at(Target::Estimator, 1.0).panic_due, Some(1));
        assert_eq!(s.actor_faults_at(Target::Estimator, 3.0).panic_due, Some(1));
        s.mark_fired(1);
        assert!(s.is_fired(1));
        assert_eq!(s.actor_faults_at(Target::Estimator, 1.5).panic_due, None);
        assert_eq!(s.actor_faults_at(Target::Estimator, 2.5).panic_due, Some(0));
        s.mark_fired(0);
        assert_eq!(s.actor_faults_at(Target::Estimator, 100.0).panic_due, None);
        // Other targets are independent.
        assert_eq!(s.actor_faults_at(Target::Guidance, 1.0).panic_due, Some(2));
        assert!(s.actor_faults_at(Target::Control, 1.0).is_nominal());
        s.mark_fired(99);
        s.reset();
        assert_eq!(s.actor_faults_at(Target::Estimator, 3.0).panic_due, Some(1));
    }

    #[test]
    fn lasting_actor_faults_are_active_on_their_window() {
        let f = |at, kind| Fault {
            at,
            target: Target::Vision,
            kind,
        };
        let plan = FaultPlan {
            faults: vec![
                f(1.0, FaultKind::Hang { duration: 0.3 }),
                f(1.2, FaultKind::Hang { duration: 0.3 }),
                f(
                    2.0,
                    FaultKind::Slow {
                        duration: 1.0,
                        per_message_s: 0.01,
                    },
                ),
                f(
                    2.5,
                    FaultKind::Slow {
                        duration: 1.0,
                        per_message_s: 0.02,
                    },
                ),
                f(
                    4.0,
                    FaultKind::Drop {
                        duration: 1.0,
                        probability: 0.5,
                    },
                ),
                f(
                    4.5,
                    FaultKind::Drop {
                        duration: 1.0,
                        probability: 0.5,
                    },
                ),
                f(
                    6.0,
                    FaultKind::Delay {
                        duration: 1.0,
                        by_s: 0.1,
                    },
                ),
                f(8.0, FaultKind::Hang { duration: 0.0 }),
            ],
        };
        plan.validate().unwrap();
        let s = FaultSchedule::new(&plan);
        let at = |t| s.actor_faults_at(Target::Vision, t);
        assert!(at(0.999).is_nominal());
        assert_eq!(at(1.0).hung_until, Some(1.3));
        assert_eq!(at(1.25).hung_until, Some(1.5));
        assert_eq!(at(1.4).hung_until, Some(1.5));
        assert_eq!(at(1.5).hung_until, None);
        assert_eq!(at(2.2).slow_per_message, Some(0.01));
        assert_eq!(at(2.7).slow_per_message, Some(0.02));
        assert_eq!(at(3.2).slow_per_message, Some(0.02));
        assert_eq!(at(3.5).slow_per_message, None);
        assert_eq!(at(4.2).drop_probability, 0.5);
        assert_eq!(at(4.7).drop_probability, 0.75);
        assert_eq!(at(5.2).drop_probability, 0.5);
        assert_eq!(at(5.6).drop_probability, 0.0);
        assert_eq!(at(6.0).delay_by, Some(0.1));
        assert_eq!(at(7.0).delay_by, None);
        assert!(at(8.0).is_nominal());
        // Other targets see nothing.
        assert!(s.actor_faults_at(Target::Control, 1.1).is_nominal());
        // Change points.
        assert_eq!(s.next_change_after(Target::Vision, 0.0), Some(1.0));
        assert_eq!(s.next_change_after(Target::Vision, 1.0), Some(1.2));
        assert_eq!(s.next_change_after(Target::Vision, 8.0), None);
        assert_eq!(s.next_change_after(Target::Control, 0.0), None);
    }
}
