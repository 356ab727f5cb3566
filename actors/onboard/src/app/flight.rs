//! The flight actors: thin shells over the `models` components. Each handler runs behind the
//! panic guard; a caught panic stops the actor, actix's `Supervisor` restarts it on the same
//! address with its queue intact, and `restarting` restores the actor's checkpoint, so that the
//! restarted actor resumes exactly where it was and handles the failed message again.

use actix::prelude::*;
use deckland_flight::control::Controller;
use deckland_flight::core::{
    EstimatorOutput, autopilot_step, control_step, guidance_step, operator_step,
};
use deckland_flight::estimator::DeckEstimator;
use deckland_flight::phases::Guidance;
use deckland_flight::trace::{EstimatorEvent, FlightTrace, GuidanceEvent, TickOutput};
use deckland_flight::types::{CommandMode, Frame, ImuSample, OperatorCommand};
use deckland_flight::vision::{Vision, VisionState, VisionStats};

use super::child::{Child, Gate, secs};
use super::messages::*;
use super::supervision::guarded;
use crate::flightlog::LogItem;

/// Handles a message behind the fault gate and the panic guard. `$process` is the actor's
/// `fn(&mut self, msg, &mut Context, inject_panic: bool)`.
macro_rules! gated {
    ($self:ident, $ctx:ident, $msg:ident, $t:expr, $process:ident) => {{
        $self.child.counters.received += 1;
        match $self.child.gate($t) {
            Gate::Go => $self.$process($msg, $ctx, false),
            Gate::Panic => $self.$process($msg, $ctx, true),
            Gate::Drop => $self.child.counters.dropped_by_fault += 1,
            Gate::Defer(d) => {
                $ctx.wait(
                    actix::clock::sleep(secs(d))
                        .into_actor($self)
                        .map(move |_, act, ctx| act.$process($msg, ctx, false)),
                );
            }
        }
    }};
}

fn inject(on: bool) {
    if on {
        panic!("{INJECTED_PANIC}");
    }
}

/// Common restart mechanics: the backoff wait and the retry of the failed message.
macro_rules! restartable {
    ([$($g:tt)*] $actor:ty, $retry:ident, $process:ident) => {
        impl<$($g)*> Actor for $actor {
            type Context = Context<Self>;
            fn started(&mut self, ctx: &mut Context<Self>) {
                ctx.set_mailbox_capacity(usize::MAX);
                if self.child.consecutive_failures >= super::child::POISON_FAILURES
                    && self.$retry.take().is_some()
                {
                    let span = self.child.span.clone();
                    let _e = span.enter();
                    tracing::error!(
                        failures = self.child.consecutive_failures,
                        "a message failed repeatedly: dropped"
                    );
                    self.child.consecutive_failures = 0;
                }
                if let Some(msg) = self.$retry.take() {
                    let backoff = self.child.pending_restart.map(|p| p.0).unwrap_or(0.0);
                    if backoff > 0.0 {
                        ctx.wait(
                            actix::clock::sleep(secs(backoff))
                                .into_actor(self)
                                .map(move |_, act, ctx| act.$process(msg, ctx, false)),
                        );
                    } else {
                        self.$process(msg, ctx, false);
                    }
                }
            }
        }
        impl<$($g)*> Handler<GetCounters> for $actor {
            type Result = Counters;
            fn handle(&mut self, _: GetCounters, _: &mut Context<Self>) -> Counters {
                self.child.counters
            }
        }
        impl<$($g)*> Handler<TakeLatencies> for $actor {
            type Result = MessageResult<TakeLatencies>;
            fn handle(&mut self, _: TakeLatencies, _: &mut Context<Self>) -> Self::Result {
                MessageResult(std::mem::take(&mut self.child.restart_latencies))
            }
        }
        impl<$($g)*> Handler<RestartMsg> for $actor {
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
    };
    ($actor:ty, $retry:ident, $process:ident) => {
        restartable!([] $actor, $retry, $process);
    };
}

// ---------------------------------------------------------------------------------------------
// Estimator
// ---------------------------------------------------------------------------------------------

// Inputs are moved through the mailboxes by value anyway; boxing would add an allocation.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum EstimatorInput {
    Imu(ImuSample),
    Frame(Frame, Option<f64>),
    /// A reset stamped with its request's time.
    Reset(f64),
}

impl EstimatorInput {
    fn t(&self) -> f64 {
        match self {
            EstimatorInput::Imu(s) => s.t,
            EstimatorInput::Frame(f, _) => f.t_capture,
            EstimatorInput::Reset(t) => *t,
        }
    }
}

/// Most inputs a restart replays: the estimator is checkpointed at each fusion or reset, and
/// after this many inputs without one (1 s of 200 Hz IMU samples), so that its restart log stays
/// bounded while no frame is fused (no camera, no lights in view).
pub const CHECKPOINT_MAX_INPUTS: usize = 200;

/// The deck estimator. Checkpoint: the estimator at its last fusion (or reset, or
/// [`CHECKPOINT_MAX_INPUTS`] inputs ago) plus every input since; a restart restores the
/// checkpoint and replays the inputs (outputs suppressed), so nothing re-initialises and nothing
/// is lost.
pub struct EstimatorActor {
    pub child: Child,
    est: DeckEstimator,
    checkpoint: DeckEstimator,
    /// Inputs handled since the checkpoint, handled again after a restart.
    since_checkpoint: Vec<EstimatorInput>,
    retry: Option<EstimatorInput>,
    frame_arrival: Option<f64>,
    pub guidance: Option<Recipient<EstimateMsg>>,
    /// Each input handled goes to the flight log.
    pub trace: Option<Recipient<TraceMsg>>,
    /// IMU samples handled (each once, whatever restarts replayed).
    imu_handled: u64,
}

impl EstimatorActor {
    pub fn new(child: Child, est: DeckEstimator) -> Self {
        EstimatorActor {
            child,
            checkpoint: est.clone(),
            est,
            since_checkpoint: Vec::new(),
            retry: None,
            frame_arrival: None,
            guidance: None,
            trace: None,
            imu_handled: 0,
        }
    }

    fn apply(&mut self, i: &EstimatorInput) -> Option<EstimateMsg> {
        match i {
            EstimatorInput::Imu(s) => {
                let jumps = self.est.stats().imu_time_jumps;
                if let Err(e) = self.est.on_imu(s) {
                    tracing::debug!(t = s.t, reason = %e, "IMU sample rejected");
                }
                if self.est.stats().imu_time_jumps != jumps {
                    tracing::warn!(
                        t = s.t,
                        "the IMU's clock moved: the estimate was dropped and restarts on it"
                    );
                }
                Some(EstimateMsg {
                    out: EstimatorOutput::of(&self.est, s.t),
                    stats: *self.est.stats(),
                    ukf: self.est.ukf_stats(),
                    frame_arrival: self.frame_arrival.take(),
                    imu: 0,
                })
            }
            EstimatorInput::Frame(f, arrival) => {
                let fused = self.est.stats().frames_fused;
                self.est.on_frame(f);
                if self.est.stats().frames_fused != fused {
                    self.frame_arrival = *arrival;
                }
                None
            }
            EstimatorInput::Reset(_) => {
                self.est.reset();
                None
            }
        }
    }

    fn process(&mut self, i: EstimatorInput, ctx: &mut Context<Self>, panic: bool) {
        let span = self.child.span.clone();
        let _e = span.enter();
        let fused = self.est.stats().frames_fused;
        self.since_checkpoint.push(i.clone());
        match guarded(|| {
            inject(panic);
            self.apply(&i)
        }) {
            Ok(out) => {
                self.child.handled();
                if let Some(tr) = &self.trace {
                    tr.do_send(TraceMsg::Estimator(match &i {
                        EstimatorInput::Imu(s) => EstimatorEvent::Imu(*s),
                        EstimatorInput::Frame(f, _) => EstimatorEvent::Frame(Box::new(f.clone())),
                        EstimatorInput::Reset(t) => EstimatorEvent::Reset { t: *t },
                    }));
                }
                let out = out.map(|o| EstimateMsg {
                    imu: self.imu_handled,
                    ..o
                });
                if matches!(i, EstimatorInput::Imu(_)) {
                    self.imu_handled += 1;
                }
                if let (Some(o), Some(g)) = (out, &self.guidance) {
                    g.do_send(o);
                    self.child.counters.sent += 1;
                }
                if self.est.stats().frames_fused != fused
                    || matches!(i, EstimatorInput::Reset(_))
                    || self.since_checkpoint.len() >= CHECKPOINT_MAX_INPUTS
                {
                    self.checkpoint = self.est.clone();
                    self.since_checkpoint.clear();
                }
            }
            Err(reason) => {
                self.child.failed(i.t(), reason);
                ctx.stop();
            }
        }
    }
}

restartable!(EstimatorActor, retry, process);

impl Supervised for EstimatorActor {
    fn restarting(&mut self, _: &mut Context<Self>) {
        self.est = self.checkpoint.clone();
        let mut log = std::mem::take(&mut self.since_checkpoint);
        // The failed input (if any) is handled again after the backoff; the rest are replayed.
        if self.child.pending_restart.is_some() {
            self.retry = log.pop();
        }
        for i in &log {
            let _ = self.apply(i);
        }
        self.since_checkpoint = log;
    }
}

impl Handler<RestartLogLen> for EstimatorActor {
    type Result = usize;
    fn handle(&mut self, _: RestartLogLen, _: &mut Context<Self>) -> usize {
        self.since_checkpoint.len()
    }
}

impl Handler<ImuMsg> for EstimatorActor {
    type Result = ();
    fn handle(&mut self, m: ImuMsg, ctx: &mut Context<Self>) {
        self.child.counters.sensor_in += 1;
        let msg = EstimatorInput::Imu(m.0);
        gated!(self, ctx, msg, m.0.t, process)
    }
}

impl Handler<FrameMsg> for EstimatorActor {
    type Result = ();
    fn handle(&mut self, m: FrameMsg, ctx: &mut Context<Self>) {
        self.child.counters.sensor_in += 1;
        let t = m.0.t_capture;
        let msg = EstimatorInput::Frame(m.0, m.1);
        gated!(self, ctx, msg, t, process)
    }
}

impl Handler<ResetEstimatorMsg> for EstimatorActor {
    type Result = ();
    fn handle(&mut self, m: ResetEstimatorMsg, ctx: &mut Context<Self>) {
        let msg = EstimatorInput::Reset(m.t);
        gated!(self, ctx, msg, m.t, process)
    }
}

impl Handler<OperatorMsg> for EstimatorActor {
    type Result = ();
    fn handle(&mut self, m: OperatorMsg, ctx: &mut Context<Self>) {
        if m.command == OperatorCommand::ResetEstimator {
            let msg = EstimatorInput::Reset(m.t);
            gated!(self, ctx, msg, m.t, process)
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Guidance
// ---------------------------------------------------------------------------------------------

// Inputs are moved through the mailboxes by value anyway; boxing would add an allocation.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum GuidanceInput {
    Estimate(EstimateMsg),
    Operator(OperatorMsg),
    Escalate(EscalateMsg),
}

/// Flight phases and tau guidance. Checkpoint: its state before each message.
pub struct GuidanceActor {
    pub child: Child,
    g: Guidance,
    last_fusion_seen: Option<f64>,
    checkpoint: (Guidance, Option<f64>),
    retry: Option<GuidanceInput>,
    phase_span: tracing::Span,
    pub control: Option<Recipient<GuidanceMsg>>,
    pub estimator: Option<Recipient<ResetEstimatorMsg>>,
    /// The autopilot's landed state (EXTENDED_SYS_STATE on a real link).
    landed: bool,
    /// Each input handled goes to the flight log.
    pub trace: Option<Recipient<TraceMsg>>,
    /// Ticks handled (each estimate once, whatever restarts retried).
    ticks: u64,
}

impl GuidanceActor {
    pub fn new(child: Child, g: Guidance) -> Self {
        let phase_span = tracing::info_span!("phase", name = g.phase().name());
        GuidanceActor {
            child,
            checkpoint: (g.clone(), None),
            g,
            last_fusion_seen: None,
            retry: None,
            phase_span,
            control: None,
            estimator: None,
            landed: false,
            trace: None,
            ticks: 0,
        }
    }

    fn apply(&mut self, i: &GuidanceInput) -> Option<(GuidanceMsg, bool)> {
        match i {
            GuidanceInput::Estimate(e) => {
                let (g, rel, events) =
                    guidance_step(&mut self.g, &mut self.last_fusion_seen, self.landed, &e.out);
                if g.reset_estimator {
                    self.last_fusion_seen = None;
                }
                Some((
                    GuidanceMsg {
                        t: e.out.t,
                        g,
                        rel,
                        events: events.to_vec(),
                        retries: self.g.retries(),
                        est: *e,
                        tick: 0,
                    },
                    g.reset_estimator,
                ))
            }
            GuidanceInput::Operator(o) => {
                operator_step(&mut self.g, &mut self.last_fusion_seen, o.command);
                None
            }
            GuidanceInput::Escalate(_) => {
                self.g.escalate();
                None
            }
        }
    }

    fn process(&mut self, i: GuidanceInput, ctx: &mut Context<Self>, panic: bool) {
        let span = self.child.span.clone();
        let _e = span.enter();
        let t = match &i {
            GuidanceInput::Estimate(e) => e.out.t,
            GuidanceInput::Operator(o) => o.t,
            GuidanceInput::Escalate(e) => e.t,
        };
        self.checkpoint = (self.g.clone(), self.last_fusion_seen);
        match guarded(|| {
            inject(panic);
            self.apply(&i)
        }) {
            Ok(out) => {
                self.child.handled();
                if let Some(tr) = &self.trace {
                    tr.do_send(TraceMsg::Guidance(match &i {
                        GuidanceInput::Estimate(e) => GuidanceEvent::Estimate { t, imu: e.imu },
                        GuidanceInput::Operator(o) => GuidanceEvent::Operator {
                            t,
                            command: o.command,
                        },
                        GuidanceInput::Escalate(_) => GuidanceEvent::Escalate { t },
                    }));
                }
                if let Some((mut msg, reset)) = out {
                    msg.tick = self.ticks;
                    self.ticks += 1;
                    for ev in &msg.events {
                        {
                            let _p = self.phase_span.enter();
                            tracing::info!(t = ev.t, from = ev.from.name(), to = ev.to.name(), reason = ?ev.reason, "phase change");
                        }
                        self.phase_span = tracing::info_span!("phase", name = ev.to.name());
                    }
                    if reset && let Some(est) = &self.estimator {
                        est.do_send(ResetEstimatorMsg { t });
                    }
                    if let Some(c) = &self.control {
                        c.do_send(msg);
                        self.child.counters.sent += 1;
                    }
                }
            }
            Err(reason) => {
                self.retry = Some(i);
                self.child.failed(t, reason);
                ctx.stop();
            }
        }
    }
}

restartable!(GuidanceActor, retry, process);

impl Supervised for GuidanceActor {
    fn restarting(&mut self, _: &mut Context<Self>) {
        // After its own failure: back to before the failed message. Restarted with a sibling
        // (rest-for-one): the state after its last message is its checkpoint already.
        if self.child.pending_restart.is_some() {
            (self.g, self.last_fusion_seen) = self.checkpoint.clone();
        }
    }
}

impl Handler<EstimateMsg> for GuidanceActor {
    type Result = ();
    fn handle(&mut self, m: EstimateMsg, ctx: &mut Context<Self>) {
        let t = m.out.t;
        let msg = GuidanceInput::Estimate(m);
        gated!(self, ctx, msg, t, process)
    }
}

impl Handler<AutopilotStatusMsg> for GuidanceActor {
    type Result = ();
    fn handle(&mut self, m: AutopilotStatusMsg, _: &mut Context<Self>) {
        autopilot_step(&mut self.g, &mut self.landed, &m.0);
        if let Some(tr) = &self.trace {
            tr.do_send(TraceMsg::Guidance(GuidanceEvent::Autopilot(m.0)));
        }
    }
}
impl Handler<OperatorMsg> for GuidanceActor {
    type Result = ();
    fn handle(&mut self, m: OperatorMsg, ctx: &mut Context<Self>) {
        let msg = GuidanceInput::Operator(m);
        gated!(self, ctx, msg, m.t, process)
    }
}

impl Handler<EscalateMsg> for GuidanceActor {
    type Result = ();
    fn handle(&mut self, m: EscalateMsg, ctx: &mut Context<Self>) {
        let msg = GuidanceInput::Escalate(m);
        gated!(self, ctx, msg, m.t, process)
    }
}

// ---------------------------------------------------------------------------------------------
// Control
// ---------------------------------------------------------------------------------------------

/// The trajectory follower and touchdown controller. Checkpoint: its state before each message
/// (the integral action and the thrust-scale estimate).
pub struct ControlActor {
    pub child: Child,
    controller: Controller,
    checkpoint: Controller,
    retry: Option<GuidanceMsg>,
    pub autopilot: Option<Recipient<CommandMsg>>,
    pub log: Option<Recipient<TickLogMsg>>,
}

impl ControlActor {
    pub fn new(child: Child, controller: Controller) -> Self {
        ControlActor {
            child,
            checkpoint: controller.clone(),
            controller,
            retry: None,
            autopilot: None,
            log: None,
        }
    }

    fn process(&mut self, m: GuidanceMsg, ctx: &mut Context<Self>, panic: bool) {
        let span = self.child.span.clone();
        let _e = span.enter();
        self.checkpoint.clone_from(&self.controller);
        match guarded(|| {
            inject(panic);
            control_step(&mut self.controller, m.t, &m.g, m.rel.as_ref(), &m.est.out).0
        }) {
            Ok(command) => {
                self.child.handled();
                if let Some(a) = &self.autopilot {
                    a.do_send(CommandMsg {
                        command,
                        failsafe: false,
                        frame_arrival: m.est.frame_arrival,
                        estimate_t: (command.mode == CommandMode::Attitude)
                            .then(|| m.est.out.estimate.map(|e| e.t))
                            .flatten(),
                    });
                    self.child.counters.sent += 1;
                }
                if let Some(l) = &self.log {
                    l.do_send(TickLogMsg {
                        guidance: m,
                        command,
                    });
                }
            }
            Err(reason) => {
                let t = m.t;
                self.retry = Some(m);
                self.child.failed(t, reason);
                ctx.stop();
            }
        }
    }
}

restartable!(ControlActor, retry, process);

impl Supervised for ControlActor {
    fn restarting(&mut self, _: &mut Context<Self>) {
        // After its own failure: back to before the failed message. Restarted with a sibling
        // (rest-for-one), it keeps the state after its last message.
        if self.child.pending_restart.is_some() {
            self.controller.clone_from(&self.checkpoint);
        }
    }
}

impl Handler<GuidanceMsg> for ControlActor {
    type Result = ();
    fn handle(&mut self, m: GuidanceMsg, ctx: &mut Context<Self>) {
        let t = m.t;
        gated!(self, ctx, m, t, process)
    }
}

// ---------------------------------------------------------------------------------------------
// Sensing: IMU source, camera source, vision
// ---------------------------------------------------------------------------------------------

/// A message a source forwards: its timestamp, and what the source adds on arrival.
pub trait SourceMessage: Message<Result = ()> + Clone + Send + Unpin + 'static {
    fn t(&self) -> f64;
    /// The message as it leaves the source, given the clock time it arrived.
    fn on_arrival(self, _now: f64) -> Self {
        self
    }
}

impl SourceMessage for ImuMsg {
    fn t(&self) -> f64 {
        self.0.t
    }
}

impl SourceMessage for CameraFrameMsg {
    fn t(&self) -> f64 {
        self.0.t_capture()
    }
    fn on_arrival(self, now: f64) -> Self {
        CameraFrameMsg(self.0, Some(now))
    }
}

/// A sensor source: in simulation it forwards the world's IMU samples or camera frames (the
/// MAVLink and OpenCV issues read them from the autopilot and the camera behind the same
/// messages).
pub struct SourceActor<M: SourceMessage> {
    pub child: Child,
    retry: Option<M>,
    pub out: Option<Recipient<M>>,
}

pub type ImuSourceActor = SourceActor<ImuMsg>;
pub type CameraSourceActor = SourceActor<CameraFrameMsg>;

impl<M: SourceMessage> SourceActor<M>
where
    SourceActor<M>: Actor<Context = Context<SourceActor<M>>>,
{
    pub fn new(child: Child) -> Self {
        SourceActor {
            child,
            retry: None,
            out: None,
        }
    }
    fn process(&mut self, m: M, ctx: &mut Context<Self>, panic: bool) {
        match guarded(|| inject(panic)) {
            Ok(()) => {
                self.child.handled();
                if let Some(o) = &self.out {
                    o.do_send(m.on_arrival(self.child.clock.now()));
                    self.child.counters.sent += 1;
                }
            }
            Err(reason) => {
                let t = m.t();
                self.retry = Some(m);
                self.child.failed(t, reason);
                ctx.stop();
            }
        }
    }
}
restartable!(SourceActor<ImuMsg>, retry, process);
restartable!(SourceActor<CameraFrameMsg>, retry, process);
impl<M: SourceMessage> Supervised for SourceActor<M> where
    SourceActor<M>: Actor<Context = Context<SourceActor<M>>>
{
}
impl<M: SourceMessage> Handler<M> for SourceActor<M>
where
    SourceActor<M>: Actor<Context = Context<SourceActor<M>>>,
{
    type Result = ();
    fn handle(&mut self, m: M, ctx: &mut Context<Self>) {
        let t = m.t();
        gated!(self, ctx, m, t, process)
    }
}

/// Vision: camera frames (pixels or images) to bearings and bearing rates; its tracker and
/// counters are checkpointed before each frame.
pub struct VisionActor {
    pub child: Child,
    vision: Vision,
    checkpoint: VisionState,
    retry: Option<CameraFrameMsg>,
    pub estimator: Option<Recipient<FrameMsg>>,
}

impl VisionActor {
    pub fn new(child: Child, vision: Vision) -> Self {
        VisionActor {
            child,
            checkpoint: vision.snapshot(),
            vision,
            retry: None,
            estimator: None,
        }
    }
    pub fn stats(&self) -> &VisionStats {
        self.vision.stats()
    }
    fn process(&mut self, m: CameraFrameMsg, ctx: &mut Context<Self>, panic: bool) {
        let span = self.child.span.clone();
        let _e = span.enter();
        self.checkpoint = self.vision.snapshot();
        match guarded(|| {
            inject(panic);
            self.vision.process(&m.0)
        }) {
            Ok(frame) => {
                self.child.handled();
                match frame {
                    Some(frame) => {
                        if let Some(e) = &self.estimator {
                            e.do_send(FrameMsg(frame, m.1));
                            self.child.counters.sent += 1;
                        }
                    }
                    None => {
                        let reason = self.vision.last_error().map(|e| e.to_string());
                        tracing::debug!(seq = m.0.seq(), reason, "frame rejected");
                    }
                }
            }
            Err(reason) => {
                let t = m.0.t_capture();
                self.retry = Some(m);
                self.child.failed(t, reason);
                ctx.stop();
            }
        }
    }
}
restartable!(VisionActor, retry, process);
impl Supervised for VisionActor {
    fn restarting(&mut self, _: &mut Context<Self>) {
        if self.child.pending_restart.is_some() {
            self.vision.restore(self.checkpoint.clone());
        }
    }
}
impl Handler<TakeVisionStats> for VisionActor {
    type Result = MessageResult<TakeVisionStats>;
    fn handle(&mut self, _: TakeVisionStats, _: &mut Context<Self>) -> Self::Result {
        MessageResult(*self.vision.stats())
    }
}
impl Handler<CameraFrameMsg> for VisionActor {
    type Result = ();
    fn handle(&mut self, m: CameraFrameMsg, ctx: &mut Context<Self>) {
        let t = m.0.t_capture();
        gated!(self, ctx, m, t, process)
    }
}

// ---------------------------------------------------------------------------------------------
// Links
// ---------------------------------------------------------------------------------------------

/// The autopilot link: commands out to the autopilot (in simulation, the world). After an
/// escalation only the failsafe's holds go out.
pub struct AutopilotLinkActor {
    pub child: Child,
    escalated: bool,
    retry: Option<CommandMsg>,
    pub autopilot: Option<Recipient<CommandMsg>>,
    pub watchdog: Option<Recipient<HeartbeatMsg>>,
    pub blocked_after_escalation: u64,
    /// Clock seconds from a frame's arrival to the first command that uses it leaving.
    pub pipeline_latencies: Vec<f64>,
}

impl AutopilotLinkActor {
    pub fn new(child: Child) -> Self {
        AutopilotLinkActor {
            child,
            escalated: false,
            retry: None,
            autopilot: None,
            watchdog: None,
            blocked_after_escalation: 0,
            pipeline_latencies: Vec::new(),
        }
    }
    fn process(&mut self, m: CommandMsg, ctx: &mut Context<Self>, panic: bool) {
        match guarded(|| inject(panic)) {
            Ok(()) => {
                self.child.handled();
                if self.escalated && !m.failsafe {
                    self.blocked_after_escalation += 1;
                    return;
                }
                if let Some(a) = &self.autopilot {
                    a.do_send(m);
                    self.child.counters.sent += 1;
                    if let Some(arrived) = m.frame_arrival {
                        self.pipeline_latencies
                            .push(self.child.clock.now() - arrived);
                    }
                }
                if let (Some(w), false) = (&self.watchdog, m.failsafe) {
                    w.do_send(HeartbeatMsg {
                        command_t: Some(m.command.t),
                        estimate_t: m.estimate_t,
                    });
                }
            }
            Err(reason) => {
                self.retry = Some(m);
                self.child.failed(m.command.t, reason);
                ctx.stop();
            }
        }
    }
}
restartable!(AutopilotLinkActor, retry, process);
impl Supervised for AutopilotLinkActor {}
impl Handler<CommandMsg> for AutopilotLinkActor {
    type Result = ();
    fn handle(&mut self, m: CommandMsg, ctx: &mut Context<Self>) {
        gated!(self, ctx, m, m.command.t, process)
    }
}
impl Handler<EscalateMsg> for AutopilotLinkActor {
    type Result = ();
    fn handle(&mut self, _: EscalateMsg, _: &mut Context<Self>) {
        self.escalated = true;
    }
}

/// The ground-station link: operator commands in (in simulation, scripted by the world).
pub struct GroundStationLinkActor {
    pub child: Child,
    retry: Option<OperatorMsg>,
    pub guidance: Option<Recipient<OperatorMsg>>,
    pub estimator: Option<Recipient<OperatorMsg>>,
}

impl GroundStationLinkActor {
    pub fn new(child: Child) -> Self {
        GroundStationLinkActor {
            child,
            retry: None,
            guidance: None,
            estimator: None,
        }
    }
    fn process(&mut self, m: OperatorMsg, ctx: &mut Context<Self>, panic: bool) {
        match guarded(|| inject(panic)) {
            Ok(()) => {
                self.child.handled();
                let span = self.child.span.clone();
                let _e = span.enter();
                tracing::info!(t = m.t, command = ?m.command, "operator command");
                if let Some(g) = &self.guidance {
                    g.do_send(m);
                }
                if let (Some(e), OperatorCommand::ResetEstimator) = (&self.estimator, m.command) {
                    e.do_send(m);
                }
                self.child.counters.sent += 1;
            }
            Err(reason) => {
                self.retry = Some(m);
                self.child.failed(m.t, reason);
                ctx.stop();
            }
        }
    }
}
restartable!(GroundStationLinkActor, retry, process);
impl Supervised for GroundStationLinkActor {}
impl Handler<OperatorMsg> for GroundStationLinkActor {
    type Result = ();
    fn handle(&mut self, m: OperatorMsg, ctx: &mut Context<Self>) {
        gated!(self, ctx, m, m.t, process)
    }
}

// ---------------------------------------------------------------------------------------------
// Flight log
// ---------------------------------------------------------------------------------------------

/// What the flight log hands each tick to besides the log: in simulation, the world's recorder,
/// which pairs the tick with the truth of its instant and scores the run; in flight,
/// [`NoRecorder`].
pub trait RunRecorder: Unpin + 'static {
    /// The world's state at an IMU tick (world → flight log).
    type Truth: Clone + Send + Unpin + 'static;
    /// How the world ended the flight (world → flight log).
    type End: Send + 'static;
    /// What the run produced.
    type Output: 'static;
    /// The truth's time, s.
    fn truth_t(truth: &Self::Truth) -> f64;
    fn on_truth(&mut self, truth: Self::Truth);
    /// One tick of the flight side; true when the run is over (the world is asked to end).
    fn on_tick(&mut self, tick: &TickLogMsg) -> bool;
    fn finish(self, end: &Self::End) -> Self::Output;
}

/// In flight there is no world: no truth to pair, no run to score.
pub struct NoRecorder;

impl RunRecorder for NoRecorder {
    type Truth = ();
    type End = ();
    type Output = ();
    fn truth_t(_: &()) -> f64 {
        0.0
    }
    fn on_truth(&mut self, _: ()) {}
    fn on_tick(&mut self, _: &TickLogMsg) -> bool {
        false
    }
    fn finish(self, _: &()) {}
}

// Inputs are moved through the mailboxes by value anyway; boxing would add an allocation.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum LogInput<T> {
    Truth(T),
    Tick(TickLogMsg),
}

/// The flight log writer: the run's trace, handed over when the run ends (`deckland sim` writes
/// `flight.mcap` from it), or with `stream` set, each item to a
/// [`crate::flightlog::LogStream`] (`deckland fly`'s log) as it comes; each tick also to the
/// recorder. It keeps no checkpoint: a failed message is handled again, which is exact when the
/// failure came before the recorder appended (as an injected panic does); a failure in the
/// middle of an append could record that tick twice.
pub struct FlightLogActor<R: RunRecorder> {
    pub child: Child,
    recorder: Option<R>,
    retry: Option<LogInput<R::Truth>>,
    pub world: Option<Recipient<EndFlightMsg>>,
    /// Each tick is also handed here (the ground-station telemetry of the onboard application).
    pub telemetry: Option<Recipient<TickLogMsg>>,
    pub result: std::rc::Rc<std::cell::RefCell<Option<R::Output>>>,
    /// Every input and tick output (when recording), kept past the world's end so that the
    /// ticks still in flight then are not cut off.
    trace: FlightTrace,
    record: bool,
    /// In flight: the inputs, ticks and phase changes go to the log as they come instead.
    pub stream: Option<crate::flightlog::LogStream>,
}

impl<R: RunRecorder> FlightLogActor<R> {
    /// With `record`, the trace (every input and tick output) is kept or streamed.
    pub fn new(child: Child, recorder: Option<R>, record: bool) -> Self {
        FlightLogActor {
            child,
            recorder,
            retry: None,
            world: None,
            telemetry: None,
            result: Default::default(),
            trace: FlightTrace::default(),
            record,
            stream: None,
        }
    }

    fn process(&mut self, i: LogInput<R::Truth>, ctx: &mut Context<Self>, panic: bool) {
        let t = match &i {
            LogInput::Truth(s) => R::truth_t(s),
            LogInput::Tick(m) => m.guidance.t,
        };
        let r = guarded(|| {
            inject(panic);
            // A tick that arrives after the end of the flight is not part of it.
            let Some(rec) = self.recorder.as_mut() else {
                return false;
            };
            match &i {
                LogInput::Truth(s) => {
                    rec.on_truth(s.clone());
                    false
                }
                LogInput::Tick(m) => rec.on_tick(m),
            }
        });
        match r {
            Ok(done) => {
                self.child.handled();
                if done && let Some(w) = &self.world {
                    w.do_send(EndFlightMsg);
                }
            }
            Err(reason) => {
                self.retry = Some(i);
                self.child.failed(t, reason);
                ctx.stop();
            }
        }
    }
}
restartable!([R: RunRecorder] FlightLogActor<R>, retry, process);
impl<R: RunRecorder> Supervised for FlightLogActor<R> {}
impl<R: RunRecorder> Handler<TruthMsg<R::Truth>> for FlightLogActor<R> {
    type Result = ();
    fn handle(&mut self, m: TruthMsg<R::Truth>, ctx: &mut Context<Self>) {
        let t = R::truth_t(&m.0);
        let msg = LogInput::Truth(m.0);
        gated!(self, ctx, msg, t, process)
    }
}
impl<R: RunRecorder> Handler<TickLogMsg> for FlightLogActor<R> {
    type Result = ();
    fn handle(&mut self, m: TickLogMsg, ctx: &mut Context<Self>) {
        if let Some(t) = &self.telemetry {
            t.do_send(m.clone());
        }
        if self.record {
            let tick = TickOutput::new(
                m.guidance.tick,
                m.guidance.t,
                m.guidance.g.phase,
                m.command,
                m.guidance.est.out.estimate.as_ref(),
            );
            match &self.stream {
                Some(s) => {
                    s.send(LogItem::Tick(tick));
                    for e in &m.guidance.events {
                        s.send(LogItem::Phase(*e));
                    }
                }
                None => self.trace.ticks.push(tick),
            }
        }
        let t = m.guidance.t;
        let msg = LogInput::Tick(m);
        gated!(self, ctx, msg, t, process)
    }
}
impl<R: RunRecorder> Handler<WorldEndMsg<R::End>> for FlightLogActor<R> {
    type Result = ();
    fn handle(&mut self, m: WorldEndMsg<R::End>, _: &mut Context<Self>) {
        if let Some(rec) = self.recorder.take() {
            *self.result.borrow_mut() = Some(rec.finish(&m.0));
        }
    }
}

impl<R: RunRecorder> Handler<TraceMsg> for FlightLogActor<R> {
    type Result = ();
    fn handle(&mut self, m: TraceMsg, _: &mut Context<Self>) {
        // Only sent when recording (start_flight wires the tracers then).
        match (&self.stream, m) {
            (Some(s), TraceMsg::Estimator(e)) => s.send(LogItem::Estimator(e)),
            (Some(s), TraceMsg::Guidance(g)) => s.send(LogItem::Guidance(g)),
            (None, TraceMsg::Estimator(e)) => self.trace.estimator.push(e),
            (None, TraceMsg::Guidance(g)) => self.trace.guidance.push(g),
        }
    }
}

impl<R: RunRecorder> Handler<TakeTrace> for FlightLogActor<R> {
    type Result = MessageResult<TakeTrace>;
    fn handle(&mut self, _: TakeTrace, _: &mut Context<Self>) -> Self::Result {
        MessageResult(std::mem::take(&mut self.trace))
    }
}

impl<R: RunRecorder> Handler<TakeLogStream> for FlightLogActor<R> {
    type Result = MessageResult<TakeLogStream>;
    fn handle(&mut self, _: TakeLogStream, _: &mut Context<Self>) -> Self::Result {
        MessageResult(self.stream.take())
    }
}
