//! A fault plan as the onboard application sees it: its actor faults through the
//! `ActorFaults` interface (answered by its [`FaultSchedule`]), and every fault as the flight
//! log's `/fault` channel records it.

use std::cell::RefCell;
use std::rc::Rc;

#[cfg(test)]
use deckland_onboard::actor::ActorId;
use deckland_onboard::faults::SharedFaults;
use deckland_onboard::flightlog::LoggedFault;
use deckland_world::faults::FaultPlan;
#[cfg(test)]
use deckland_world::faults::Target;

use super::schedule::FaultSchedule;
#[cfg(test)]
use super::schedule::target;

/// The actors' faults of `plan`; `None` when it has none.
pub fn shared(plan: &FaultPlan) -> Option<SharedFaults> {
    if plan.faults.is_empty() {
        return None;
    }
    let faults: SharedFaults = Rc::new(RefCell::new(FaultSchedule::new(plan)));
    Some(faults)
}

/// Every fault of `plan` as the flight log records it.
pub fn logged(plan: &FaultPlan) -> Vec<LoggedFault> {
    plan.faults
        .iter()
        .map(|f| LoggedFault {
            at: f.at,
            end: f.end(),
            target: f.target.to_string(),
            kind: f.kind.name().to_owned(),
            fault: serde_json::to_value(f).unwrap_or(serde_json::Value::Null),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Why: a plan names actors by the plan's targets, the actors know themselves by
    /// [`ActorId`]; a target mapped to the wrong actor would inject its faults elsewhere.
    #[test]
    fn every_actor_is_the_plan_target_of_its_name() {
        for a in ActorId::START_ORDER {
            assert_eq!(target(a).name(), a.name());
            assert!(target(a).is_actor());
        }
        assert_eq!(
            Target::ALL_ACTORS.len(),
            ActorId::START_ORDER.len(),
            "every actor target is an actor"
        );
    }
}
