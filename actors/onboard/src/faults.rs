//! Fault injection into the actors, through one narrow interface: the actors ask what is in
//! force for them at a time ([`ActorFaults`]); a fault plan (the simulator's, or one given to
//! `deckland fly` for a drill) answers. The onboard application knows no plan format.

use std::cell::RefCell;
use std::rc::Rc;

use crate::actor::ActorId;

/// The actor faults in force for one actor at one time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActorFaultState {
    /// A panic that is due and has not fired: its index in the plan. The actor panics and
    /// calls [`ActorFaults::mark_fired`].
    pub panic_due: Option<usize>,
    /// The actor is hung until this time, s.
    pub hung_until: Option<f64>,
    /// Extra processing time per message, s.
    pub slow_per_message: Option<f64>,
    /// Probability that a message is lost; 0 when none.
    pub drop_probability: f64,
    /// Extra delivery delay, s.
    pub delay_by: Option<f64>,
}

impl ActorFaultState {
    /// No fault in force.
    pub fn is_nominal(&self) -> bool {
        *self == ActorFaultState::default()
    }
}

/// The faults an actor is to suffer, by actor and time (s, the flight's time axis).
pub trait ActorFaults {
    /// What is in force for `actor` at `t`.
    fn faults_at(&self, actor: ActorId, t: f64) -> ActorFaultState;
    /// The panic at `index` has fired: it is not due again.
    fn mark_fired(&mut self, index: usize);
}

/// The faults shared by the actors of one run (they run on one thread).
pub type SharedFaults = Rc<RefCell<dyn ActorFaults>>;
