//! The one supervised shell every flight actor is: a [`Node`] (the component it runs, built
//! from config, with its ports) stepped with timestamped inputs behind the fault gate and the
//! panic guard. A caught panic stops the actor; actix's `Supervisor` restarts it on the same
//! address with its queue intact, the node restores its checkpoint, and the failed input is
//! handled again after the restart's backoff (dropped after [`POISON_FAILURES`] in a row).

use actix::prelude::*;

use super::super::Configure;
use super::super::child::{Child, POISON_FAILURES, secs};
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
}

impl<N: Node> Shell<N> {
    /// The time of an input, s.
    pub(super) fn input_t(input: &N::Input) -> f64 {
        N::t(input)
    }

    pub fn with(child: Child, node: N) -> Self {
        Shell {
            child,
            node,
            retry: None,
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
                self.child.failed(t, reason);
                ctx.stop();
            }
        }
    }
}

/// Handles a message behind the fault gate and the panic guard: counted, then processed now,
/// with an injected panic, later (a hung or slow actor, a delayed message) or not at all.
macro_rules! gated {
    ($self:ident, $ctx:ident, $input:expr) => {{
        let input = $input;
        let t = Self::input_t(&input);
        gated!($self, $ctx, input, t)
    }};
    ($self:ident, $ctx:ident, $input:expr, $t:expr) => {{
        use $crate::app::child::{Gate, secs};
        let input = $input;
        $self.child.counters.received += 1;
        match $self.child.gate($t) {
            Gate::Go => $self.process(input, $ctx, false),
            Gate::Panic => $self.process(input, $ctx, true),
            Gate::Drop => $self.child.counters.dropped_by_fault += 1,
            Gate::Defer(d) => {
                $ctx.wait(
                    actix::clock::sleep(secs(d))
                        .into_actor($self)
                        .map(move |_, act, ctx| act.process(input, ctx, false)),
                );
            }
        }
    }};
}
pub(crate) use gated;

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
        let failed = self.child.pending_restart.is_some();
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
