//! The one supervised shell every flight actor is: a [`Node`] (the component it runs, built
//! from config, with its ports) stepped with timestamped inputs behind the fault gate and the
//! panic guard. A caught panic stops the actor; actix's `Supervisor` restarts it on the same
//! address with its queue intact, the node restores its checkpoint, and the failed input is
//! handled again after the restart's backoff (dropped after [`POISON_FAILURES`] in a row).

use actix::prelude::*;

use super::super::Configure;
use super::super::child::{Child, Gate, POISON_FAILURES, secs};
use super::super::messages::*;
use super::super::supervision::guarded;

/// What a flight actor runs.
pub trait Node: Unpin + Sized + 'static {
    /// What it handles: every message it takes through the gate, as one input.
    type Input: Clone + Unpin + 'static;
    /// What handling an input produced, for [`Node::deliver`].
    type Output;
    /// The input's time, s (the fault gate's and the failure's stamp).
    fn t(input: &Self::Input) -> f64;
    /// Before the input: the checkpoint a failure handling it goes back to.
    fn checkpoint(&mut self, _input: &Self::Input) {}
    /// Handles the input, behind the panic guard.
    fn step(&mut self, input: &Self::Input) -> Self::Output;
    /// After the input was handled: sends on what it produced.
    fn deliver(&mut self, input: Self::Input, out: Self::Output, child: &mut Child);
    /// At a restart, `failed` when this actor failed (not a sibling under rest-for-one): the
    /// checkpoint restored; `retry` holds the failed input, to be handled again.
    fn restore(&mut self, _failed: bool, _retry: &mut Option<Self::Input>) {}
}

/// A supervised actor running `N`.
pub struct Shell<N: Node> {
    pub child: Child,
    pub node: N,
    retry: Option<N::Input>,
    /// The actor failed since its node last restored (the next restart is its own, not a
    /// sibling's; `Child::pending_restart` outlives a poison drop, this does not).
    failed: bool,
}

impl<N: Node> Shell<N> {
    pub fn with(child: Child, node: N) -> Self {
        Shell {
            child,
            node,
            retry: None,
            failed: false,
        }
    }

    /// Takes `input` through the fault gate: counted, then processed now, with an injected
    /// panic, later (a hung or slow actor, a delayed message) or not at all.
    pub(super) fn receive(&mut self, input: N::Input, ctx: &mut Context<Self>) {
        let t = N::t(&input);
        self.child.counters.received += 1;
        match self.child.gate(t) {
            Gate::Go => self.process(input, ctx, false),
            Gate::Panic => self.process(input, ctx, true),
            Gate::Drop => self.child.counters.dropped_by_fault += 1,
            Gate::Defer(d) => {
                ctx.wait(
                    actix::clock::sleep(secs(d))
                        .into_actor(self)
                        .map(move |_, act, ctx| act.process(input, ctx, false)),
                );
            }
        }
    }

    /// Handles `input` (with an injected panic when `panic`): the node's checkpoint, its step
    /// behind the guard, then its delivery; a failure books the restart and stops the actor.
    pub(super) fn process(&mut self, input: N::Input, ctx: &mut Context<Self>, panic: bool) {
        let span = self.child.span.clone();
        let _e = span.enter();
        self.node.checkpoint(&input);
        match guarded(|| {
            inject(panic);
            self.node.step(&input)
        }) {
            Ok(out) => {
                self.child.handled();
                self.node.deliver(input, out, &mut self.child);
            }
            Err(reason) => {
                let t = N::t(&input);
                self.retry = Some(input);
                self.failed = true;
                self.child.failed(t, reason);
                ctx.stop();
            }
        }
    }
}

fn inject(on: bool) {
    if on {
        panic!("{INJECTED_PANIC}");
    }
}

impl<N: Node> Actor for Shell<N> {
    type Context = Context<Self>;
    fn started(&mut self, ctx: &mut Context<Self>) {
        ctx.set_mailbox_capacity(usize::MAX);
        if self.child.consecutive_failures >= POISON_FAILURES && self.retry.take().is_some() {
            let span = self.child.span.clone();
            let _e = span.enter();
            tracing::error!(
                failures = self.child.consecutive_failures,
                "a message failed repeatedly: dropped"
            );
            self.child.consecutive_failures = 0;
        }
        if let Some(input) = self.retry.take() {
            let backoff = self.child.pending_restart.map(|p| p.0).unwrap_or(0.0);
            if backoff > 0.0 {
                ctx.wait(
                    actix::clock::sleep(secs(backoff))
                        .into_actor(self)
                        .map(move |_, act, ctx| act.process(input, ctx, false)),
                );
            } else {
                self.process(input, ctx, false);
            }
        }
    }
}

impl<N: Node> Supervised for Shell<N> {
    fn restarting(&mut self, _: &mut Context<Self>) {
        let failed = std::mem::take(&mut self.failed);
        self.node.restore(failed, &mut self.retry);
    }
}

impl<N: Node> Handler<GetCounters> for Shell<N> {
    type Result = Counters;
    fn handle(&mut self, _: GetCounters, _: &mut Context<Self>) -> Counters {
        self.child.counters
    }
}

impl<N: Node> Handler<TakeLatencies> for Shell<N> {
    type Result = MessageResult<TakeLatencies>;
    fn handle(&mut self, _: TakeLatencies, _: &mut Context<Self>) -> Self::Result {
        MessageResult(std::mem::take(&mut self.child.restart_latencies))
    }
}

impl<N: Node> Handler<RestartMsg> for Shell<N> {
    type Result = ();
    fn handle(&mut self, m: RestartMsg, ctx: &mut Context<Self>) {
        // A sibling failed (rest-for-one): restart from the checkpoint.
        self.child.counters.restarts += 1;
        let span = self.child.span.clone();
        let _e = span.enter();
        tracing::info!(t = m.t, "restarted with a failed sibling");
        ctx.stop();
    }
}

impl<N: Node> Handler<Configure<Shell<N>>> for Shell<N> {
    type Result = ();
    fn handle(&mut self, m: Configure<Shell<N>>, _: &mut Context<Self>) {
        (m.0)(self)
    }
}

#[cfg(test)]
mod tests {
    use std::cell::RefCell;
    use std::rc::Rc;

    use super::*;
    use crate::actor::ActorId;
    use crate::app::child::Clock;
    use crate::app::supervision::SupervisionConfig;

    /// Fails on every input equal to `poison`; records each restore's `failed`.
    struct Probe {
        poison: u32,
        restores: Rc<RefCell<Vec<bool>>>,
        handled: Rc<RefCell<Vec<u32>>>,
    }

    impl Node for Probe {
        type Input = u32;
        type Output = ();
        fn t(i: &u32) -> f64 {
            f64::from(*i)
        }
        fn step(&mut self, i: &u32) {
            if *i == self.poison {
                panic!("{INJECTED_PANIC}: poison");
            }
        }
        fn deliver(&mut self, i: u32, _: (), _: &mut Child) {
            self.handled.borrow_mut().push(i);
        }
        fn restore(&mut self, failed: bool, _: &mut Option<u32>) {
            self.restores.borrow_mut().push(failed);
        }
    }

    #[derive(Message)]
    #[rtype(result = "()")]
    struct In(u32);

    impl Handler<In> for Shell<Probe> {
        type Result = ();
        fn handle(&mut self, m: In, ctx: &mut Context<Self>) {
            self.receive(m.0, ctx)
        }
    }

    /// Why: a node restores its checkpoint differently after its own failure (the failed input
    /// is retried) than after a sibling's (everything is replayed); the estimator, told "own
    /// failure" after a message it had already dropped as poison, took the last good input of
    /// its replay log for the failed one and handled it twice. What: an input that fails every
    /// time is retried and dropped after `POISON_FAILURES`; a sibling's restart that follows,
    /// before any other input is handled, restores as a sibling's (`failed = false`), and the
    /// inputs around it are each handled once.
    #[test]
    fn a_restart_after_a_poison_drop_is_a_siblings_not_its_own() {
        crate::app::supervision::install_quiet_panic_hook();
        let restores = Rc::new(RefCell::new(Vec::new()));
        let handled = Rc::new(RefCell::new(Vec::new()));
        let (r, h) = (restores.clone(), handled.clone());
        let sys = actix::System::with_tokio_rt(|| {
            tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .start_paused(true)
                .build()
                .expect("runtime")
        });
        sys.block_on(async move {
            let child = Child::new(
                ActorId::Estimator,
                &SupervisionConfig::default(),
                None,
                Clock::start(0.0),
            );
            let probe = Probe {
                poison: 2,
                restores: r,
                handled: h,
            };
            let addr = actix::Supervisor::start(move |_| Shell::with(child, probe));
            for i in [1, 2] {
                addr.send(In(i)).await.unwrap();
            }
            actix::clock::sleep(std::time::Duration::from_millis(200)).await;
            addr.send(RestartMsg { t: 2.5 }).await.unwrap();
            actix::clock::sleep(std::time::Duration::from_millis(200)).await;
            addr.send(In(3)).await.unwrap();
            actix::clock::sleep(std::time::Duration::from_millis(200)).await;
        });
        let restores = restores.borrow().clone();
        assert_eq!(restores.len(), POISON_FAILURES as usize + 1, "{restores:?}");
        assert!(restores[..POISON_FAILURES as usize].iter().all(|f| *f));
        assert!(!restores[POISON_FAILURES as usize], "{restores:?}");
        assert_eq!(*handled.borrow(), vec![1, 3]);
    }
}
