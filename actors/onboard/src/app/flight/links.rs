//! The link actors: commands out to the autopilot, operator commands in from the ground station.

use actix::prelude::*;
use deckland_flight::types::OperatorCommand;

use super::super::child::Child;
use super::super::messages::*;
use super::shell::{Node, Shell};

/// The autopilot link: commands out to the autopilot (in simulation, the world). After an
/// escalation only the failsafe's holds go out.
pub struct AutopilotLinkNode {
    escalated: bool,
    pub autopilot: Option<Recipient<CommandMsg>>,
    pub watchdog: Option<Recipient<HeartbeatMsg>>,
    pub blocked_after_escalation: u64,
    /// Clock seconds from a frame's arrival to the first command that uses it leaving.
    pub pipeline_latencies: Vec<f64>,
}

pub type AutopilotLinkActor = Shell<AutopilotLinkNode>;

impl AutopilotLinkActor {
    pub fn new(child: Child) -> Self {
        Shell::with(
            child,
            AutopilotLinkNode {
                escalated: false,
                autopilot: None,
                watchdog: None,
                blocked_after_escalation: 0,
                pipeline_latencies: Vec::new(),
            },
        )
    }
}

impl Node for AutopilotLinkNode {
    type Input = CommandMsg;
    type Output = ();

    fn t(m: &CommandMsg) -> f64 {
        m.command.t
    }

    fn step(&mut self, _: &CommandMsg) {}

    fn deliver(&mut self, m: CommandMsg, _: (), child: &mut Child) {
        if self.escalated && !m.failsafe {
            self.blocked_after_escalation += 1;
            return;
        }
        if let Some(a) = &self.autopilot {
            a.do_send(m);
            child.counters.sent += 1;
            if let Some(arrived) = m.frame_arrival {
                self.pipeline_latencies.push(child.clock.now() - arrived);
            }
        }
        if let (Some(w), false) = (&self.watchdog, m.failsafe) {
            w.do_send(HeartbeatMsg {
                command_t: Some(m.command.t),
                estimate_t: m.estimate_t,
            });
        }
    }
}

impl Handler<CommandMsg> for AutopilotLinkActor {
    type Result = ();
    fn handle(&mut self, m: CommandMsg, ctx: &mut Context<Self>) {
        self.receive(m, ctx)
    }
}

impl Handler<EscalateMsg> for AutopilotLinkActor {
    type Result = ();
    fn handle(&mut self, _: EscalateMsg, _: &mut Context<Self>) {
        self.node.escalated = true;
    }
}

/// The ground-station link: operator commands in (in simulation, scripted by the world).
pub struct GroundStationLinkNode {
    pub guidance: Option<Recipient<OperatorMsg>>,
    pub estimator: Option<Recipient<OperatorMsg>>,
}

pub type GroundStationLinkActor = Shell<GroundStationLinkNode>;

impl GroundStationLinkActor {
    pub fn new(child: Child) -> Self {
        Shell::with(
            child,
            GroundStationLinkNode {
                guidance: None,
                estimator: None,
            },
        )
    }
}

impl Node for GroundStationLinkNode {
    type Input = OperatorMsg;
    type Output = ();

    fn t(m: &OperatorMsg) -> f64 {
        m.t
    }

    fn step(&mut self, _: &OperatorMsg) {}

    fn deliver(&mut self, m: OperatorMsg, _: (), child: &mut Child) {
        tracing::info!(t = m.t, command = ?m.command, "operator command");
        if let Some(g) = &self.guidance {
            g.do_send(m);
        }
        if let (Some(e), OperatorCommand::ResetEstimator) = (&self.estimator, m.command) {
            e.do_send(m);
        }
        child.counters.sent += 1;
    }
}

impl Handler<OperatorMsg> for GroundStationLinkActor {
    type Result = ();
    fn handle(&mut self, m: OperatorMsg, ctx: &mut Context<Self>) {
        self.receive(m, ctx)
    }
}

/// Takes the autopilot link's pipeline latencies (at the end of a run).
#[derive(Message)]
#[rtype(result = "Vec<f64>")]
pub struct TakePipeline;

impl Handler<TakePipeline> for AutopilotLinkActor {
    type Result = MessageResult<TakePipeline>;
    fn handle(&mut self, _: TakePipeline, _: &mut Context<Self>) -> Self::Result {
        MessageResult(std::mem::take(&mut self.node.pipeline_latencies))
    }
}
