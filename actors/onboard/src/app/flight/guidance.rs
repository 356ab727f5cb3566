//! The actors of flight phases and tau guidance, and of trajectory and touchdown control.

use actix::prelude::*;
use deckland_flight::control::Controller;
use deckland_flight::core::{autopilot_step, control_step, guidance_step, operator_step};
use deckland_flight::phases::Guidance;
use deckland_flight::trace::GuidanceEvent;
use deckland_flight::types::{Command, CommandMode};

use super::super::child::Child;
use super::super::messages::*;
use super::shell::{Node, Shell};

// Inputs are moved through the mailboxes by value anyway; boxing would add an allocation.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum GuidanceInput {
    Estimate(EstimateMsg),
    Operator(OperatorMsg),
    Escalate(EscalateMsg),
}

/// Flight phases and tau guidance. Checkpoint: its state before each message.
pub struct GuidanceNode {
    g: Guidance,
    last_fusion_seen: Option<f64>,
    checkpoint: (Guidance, Option<f64>),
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

pub type GuidanceActor = Shell<GuidanceNode>;

impl GuidanceActor {
    pub fn new(child: Child, g: Guidance) -> Self {
        let phase_span = tracing::info_span!("phase", name = g.phase().name());
        Shell::with(
            child,
            GuidanceNode {
                checkpoint: (g.clone(), None),
                g,
                last_fusion_seen: None,
                phase_span,
                control: None,
                estimator: None,
                landed: false,
                trace: None,
                ticks: 0,
            },
        )
    }
}

impl Node for GuidanceNode {
    type Input = GuidanceInput;
    /// A tick for control, and whether the estimator is to be reset.
    type Output = Option<(GuidanceMsg, bool)>;

    fn t(i: &GuidanceInput) -> f64 {
        match i {
            GuidanceInput::Estimate(e) => e.out.t,
            GuidanceInput::Operator(o) => o.t,
            GuidanceInput::Escalate(e) => e.t,
        }
    }

    fn checkpoint(&mut self, _: &GuidanceInput) {
        self.checkpoint = (self.g.clone(), self.last_fusion_seen);
    }

    fn step(&mut self, i: &GuidanceInput) -> Self::Output {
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

    fn deliver(&mut self, i: GuidanceInput, out: Self::Output, child: &mut Child) {
        let t = Self::t(&i);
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
                child.counters.sent += 1;
            }
        }
    }

    fn restore(&mut self, failed: bool, _: &mut Option<GuidanceInput>) {
        // After its own failure: back to before the failed message. Restarted with a sibling
        // (rest-for-one): the state after its last message is its checkpoint already.
        if failed {
            (self.g, self.last_fusion_seen) = self.checkpoint.clone();
        }
    }
}

impl Handler<EstimateMsg> for GuidanceActor {
    type Result = ();
    fn handle(&mut self, m: EstimateMsg, ctx: &mut Context<Self>) {
        self.receive(GuidanceInput::Estimate(m), ctx)
    }
}

impl Handler<AutopilotStatusMsg> for GuidanceActor {
    type Result = ();
    fn handle(&mut self, m: AutopilotStatusMsg, _: &mut Context<Self>) {
        let n = &mut self.node;
        autopilot_step(&mut n.g, &mut n.landed, &m.0);
        if let Some(tr) = &n.trace {
            tr.do_send(TraceMsg::Guidance(GuidanceEvent::Autopilot(m.0)));
        }
    }
}

impl Handler<OperatorMsg> for GuidanceActor {
    type Result = ();
    fn handle(&mut self, m: OperatorMsg, ctx: &mut Context<Self>) {
        self.receive(GuidanceInput::Operator(m), ctx)
    }
}

impl Handler<EscalateMsg> for GuidanceActor {
    type Result = ();
    fn handle(&mut self, m: EscalateMsg, ctx: &mut Context<Self>) {
        self.receive(GuidanceInput::Escalate(m), ctx)
    }
}

/// The trajectory follower and touchdown controller. Checkpoint: its state before each message
/// (the integral action and the thrust-scale estimate).
pub struct ControlNode {
    controller: Controller,
    checkpoint: Controller,
    pub autopilot: Option<Recipient<CommandMsg>>,
    pub log: Option<Recipient<TickLogMsg>>,
}

pub type ControlActor = Shell<ControlNode>;

impl ControlActor {
    pub fn new(child: Child, controller: Controller) -> Self {
        Shell::with(
            child,
            ControlNode {
                checkpoint: controller.clone(),
                controller,
                autopilot: None,
                log: None,
            },
        )
    }
}

impl Node for ControlNode {
    type Input = GuidanceMsg;
    type Output = Command;

    fn t(m: &GuidanceMsg) -> f64 {
        m.t
    }

    fn checkpoint(&mut self, _: &GuidanceMsg) {
        self.checkpoint.clone_from(&self.controller);
    }

    fn step(&mut self, m: &GuidanceMsg) -> Command {
        control_step(&mut self.controller, m.t, &m.g, m.rel.as_ref(), &m.est.out).0
    }

    fn deliver(&mut self, m: GuidanceMsg, command: Command, child: &mut Child) {
        if let Some(a) = &self.autopilot {
            a.do_send(CommandMsg {
                command,
                failsafe: false,
                frame_arrival: m.est.frame_arrival,
                estimate_t: (command.mode == CommandMode::Attitude)
                    .then(|| m.est.out.estimate.map(|e| e.t))
                    .flatten(),
            });
            child.counters.sent += 1;
        }
        if let Some(l) = &self.log {
            l.do_send(TickLogMsg {
                guidance: m,
                command,
            });
        }
    }

    fn restore(&mut self, failed: bool, _: &mut Option<GuidanceMsg>) {
        // After its own failure: back to before the failed message. Restarted with a sibling
        // (rest-for-one), it keeps the state after its last message.
        if failed {
            self.controller.clone_from(&self.checkpoint);
        }
    }
}

impl Handler<GuidanceMsg> for ControlActor {
    type Result = ();
    fn handle(&mut self, m: GuidanceMsg, ctx: &mut Context<Self>) {
        self.receive(m, ctx)
    }
}
