//! What every supervised actor carries: its name, restart book, fault gate, counters, clock and
//! tracing span.

use std::time::Duration;

use actix::Recipient;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::messages::{ChildFailed, Counters};
use super::supervision::{RestartBook, SupervisionConfig};
use crate::actor::ActorId;
use crate::faults::SharedFaults;

/// The application's clock: virtual time in simulation, monotonic time in flight. Actors read
/// it only for watchdogs and restart latencies; flight logic uses message timestamps.
#[derive(Clone, Copy, Debug)]
pub struct Clock {
    start: actix::clock::Instant,
    /// Time of the clock's start on the flight's time axis, s.
    offset: f64,
}

impl Clock {
    pub fn start(offset: f64) -> Self {
        Clock {
            start: actix::clock::Instant::now(),
            offset,
        }
    }
    pub fn now(&self) -> f64 {
        self.offset + self.start.elapsed().as_secs_f64()
    }
}

/// What an injected fault makes of a message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Gate {
    Go,
    Panic,
    /// Handle it after this many seconds (hung or slow actor, delayed message).
    Defer(f64),
    Drop,
}

pub struct Child {
    pub actor: ActorId,
    pub book: RestartBook,
    pub supervisor: Option<Recipient<ChildFailed>>,
    faults: Option<SharedFaults>,
    rng: ChaCha8Rng,
    pub counters: Counters,
    pub clock: Clock,
    /// Set when the actor failed: the restart delay and the clock time of the failure.
    pub pending_restart: Option<(f64, f64)>,
    /// Clock seconds from each failure to the next message handled.
    pub restart_latencies: Vec<f64>,
    /// Failures since the last message handled: a message that keeps failing is dropped.
    pub consecutive_failures: u32,
    pub span: tracing::Span,
}

impl Child {
    /// The child that is `actor` (its restart policy and faults are the actor's).
    pub fn new(
        actor: ActorId,
        sup: &SupervisionConfig,
        faults: Option<SharedFaults>,
        clock: Clock,
    ) -> Self {
        let name = actor.name();
        Child {
            actor,
            book: RestartBook::new(sup.policy(actor)),
            supervisor: None,
            faults,
            rng: ChaCha8Rng::seed_from_u64(name.len() as u64 * 7919 + actor as u64),
            counters: Counters::default(),
            clock,
            pending_restart: None,
            restart_latencies: Vec::new(),
            consecutive_failures: 0,
            span: tracing::info_span!("actor", name),
        }
    }

    /// The fault in force for a message stamped `t`.
    pub fn gate(&mut self, t: f64) -> Gate {
        let Some(f) = &self.faults else {
            return Gate::Go;
        };
        let now = self.clock.now();
        let st = f.borrow().faults_at(self.actor, t.max(now));
        if let Some(i) = st.panic_due {
            f.borrow_mut().mark_fired(i);
            return Gate::Panic;
        }
        if st.drop_probability > 0.0 && self.rng.random::<f64>() < st.drop_probability {
            return Gate::Drop;
        }
        let mut defer: f64 = 0.0;
        if let Some(h) = st.hung_until {
            defer = defer.max(h - now);
        }
        if let Some(s) = st.slow_per_message {
            defer = defer.max(s);
        }
        if let Some(d) = st.delay_by {
            defer = defer.max(d);
        }
        if defer > 0.0 {
            Gate::Defer(defer)
        } else {
            Gate::Go
        }
    }

    /// Books a failure and tells the supervisor; returns the restart delay.
    pub fn failed(&mut self, t: f64, reason: String) -> f64 {
        let v = self.book.failed(t);
        self.counters.restarts += 1;
        self.consecutive_failures += 1;
        let span = self.span.clone();
        let _e = span.enter();
        if v.escalate {
            tracing::error!(
                t,
                reason,
                restarts = self.book.restarts,
                "restart intensity exceeded: escalating"
            );
        } else {
            tracing::warn!(
                t,
                reason,
                backoff_s = v.backoff_s,
                "actor failed: supervised restart"
            );
        }
        if let Some(s) = &self.supervisor {
            s.do_send(ChildFailed {
                child: self.actor,
                t,
                reason,
                escalate: v.escalate,
            });
        }
        self.pending_restart = Some((v.backoff_s, self.clock.now()));
        v.backoff_s
    }

    /// A message has been handled: closes a restart-latency measurement.
    pub fn handled(&mut self) {
        self.counters.handled += 1;
        self.consecutive_failures = 0;
        if let Some((_, t_fail)) = self.pending_restart.take() {
            self.restart_latencies.push(self.clock.now() - t_fail);
        }
    }
}

/// A message that failed this many times in a row is dropped (and counted lost), not retried.
pub const POISON_FAILURES: u32 = 3;

pub fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s.max(0.0))
}
