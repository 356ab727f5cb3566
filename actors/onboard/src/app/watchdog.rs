//! The safety watchdog and the supervisor of the flight actors.

use actix::prelude::*;
use deckland_flight::types::{Command, OperatorCommand};

use super::child::{Clock, secs};
use super::messages::*;
use super::supervision::{Strategy, SupervisionConfig};
use crate::actor::ActorId;

/// The safety watchdog: holds when no command has left for `command_timeout_s`, when the
/// estimate behind offboard commands is older than `estimate_timeout_s`, and for good after an
/// escalation. It depends on no flight actor: it sends straight to the autopilot link.
pub struct Watchdog {
    cfg: SupervisionConfig,
    clock: Clock,
    /// When the last command left; `None` until the first: before it nothing flies (the IMU
    /// stream, and so the flight stack, starts when the autopilot is first heard, which may be
    /// long after start), and nothing is overdue.
    last_command_t: Option<f64>,
    /// The newest offboard command flew on an estimate older than `estimate_timeout_s`.
    stale_estimate: bool,
    escalated: bool,
    holding: bool,
    pub autopilot: Option<Recipient<CommandMsg>>,
    /// Told to abort the approach when the watchdog takes over (a retry may follow).
    pub guidance: Option<Recipient<OperatorMsg>>,
    pub holds: u64,
    pub first_hold_after_escalation: Option<f64>,
    escalated_at: Option<f64>,
    /// The simulated flight is over (the world stopped at contact): nothing left to guard.
    disarmed: bool,
}

impl Watchdog {
    pub fn new(cfg: SupervisionConfig, clock: Clock) -> Self {
        Watchdog {
            cfg,
            clock,
            last_command_t: None,
            stale_estimate: false,
            escalated: false,
            holding: false,
            autopilot: None,
            guidance: None,
            holds: 0,
            first_hold_after_escalation: None,
            escalated_at: None,
            disarmed: false,
        }
    }

    fn check(&mut self) {
        if self.disarmed {
            return;
        }
        let now = self.clock.now();
        let stale = self
            .last_command_t
            .is_some_and(|t| now - t > self.cfg.command_timeout_s)
            || self.stale_estimate;
        if self.escalated || stale {
            if !self.holding {
                tracing::warn!(
                    t = now,
                    escalated = self.escalated,
                    "watchdog: commanding hold"
                );
                if let Some(g) = &self.guidance {
                    g.do_send(OperatorMsg {
                        t: now,
                        command: OperatorCommand::WatchdogAbort,
                    });
                }
            }
            self.holding = true;
            self.holds += 1;
            if self.escalated && self.first_hold_after_escalation.is_none() {
                self.first_hold_after_escalation = Some(now - self.escalated_at.unwrap_or(now));
            }
            if let Some(a) = &self.autopilot {
                a.do_send(CommandMsg {
                    command: Command::hold(now),
                    failsafe: true,
                    frame_arrival: None,
                    estimate_t: None,
                });
            }
        } else {
            self.holding = false;
        }
    }
}

impl Actor for Watchdog {
    type Context = Context<Self>;
    fn started(&mut self, ctx: &mut Context<Self>) {
        ctx.set_mailbox_capacity(usize::MAX);
        // The interval closure runs behind the guard too: the failsafe path must not die.
        ctx.run_interval(secs(self.cfg.watchdog_period_s), |act, _| {
            if let Err(reason) = super::supervision::guarded(|| act.check()) {
                tracing::error!(
                    reason,
                    "watchdog check panicked; it goes on at the next period"
                );
            }
        });
    }
}

impl Handler<HeartbeatMsg> for Watchdog {
    type Result = ();
    fn handle(&mut self, m: HeartbeatMsg, _: &mut Context<Self>) {
        if let Some(tc) = m.command_t {
            self.last_command_t = Some(self.clock.now());
            // An offboard command carries the time of its estimate; a hold needs none.
            self.stale_estimate = m
                .estimate_t
                .is_some_and(|te| tc - te > self.cfg.estimate_timeout_s);
        }
    }
}

/// The simulated world has ended the flight: the watchdog stops guarding (its sensor stream
/// has stopped, so it would otherwise command a hold after the end).
#[derive(Message, Clone, Copy, Debug)]
#[rtype(result = "()")]
pub struct DisarmWatchdog;

impl Handler<DisarmWatchdog> for Watchdog {
    type Result = ();
    fn handle(&mut self, _: DisarmWatchdog, _: &mut Context<Self>) {
        self.disarmed = true;
    }
}

impl Handler<EscalateMsg> for Watchdog {
    type Result = ();
    fn handle(&mut self, _: EscalateMsg, _: &mut Context<Self>) {
        self.escalated = true;
        self.escalated_at = Some(self.clock.now());
        self.check();
    }
}

/// The supervisor: counts restarts, applies the strategy to the siblings, escalates.
pub struct FlightSupervisor {
    strategy: Strategy,
    /// Children in start order, with their restart recipients.
    pub children: Vec<(ActorId, Recipient<RestartMsg>)>,
    pub escalate_to: Vec<Recipient<EscalateMsg>>,
    pub restarts: u64,
    pub escalations: u64,
    pub failures: Vec<ChildFailed>,
}

impl FlightSupervisor {
    pub fn new(strategy: Strategy) -> Self {
        FlightSupervisor {
            strategy,
            children: Vec::new(),
            escalate_to: Vec::new(),
            restarts: 0,
            escalations: 0,
            failures: Vec::new(),
        }
    }
}

impl Actor for FlightSupervisor {
    type Context = Context<Self>;
    fn started(&mut self, ctx: &mut Context<Self>) {
        ctx.set_mailbox_capacity(usize::MAX);
    }
}

impl Handler<ChildFailed> for FlightSupervisor {
    type Result = ();
    fn handle(&mut self, m: ChildFailed, _: &mut Context<Self>) {
        if let Err(reason) = super::supervision::guarded(|| self.on_failure(m)) {
            tracing::error!(reason, "supervisor panicked handling a failure");
        }
    }
}

impl FlightSupervisor {
    fn on_failure(&mut self, m: ChildFailed) {
        self.restarts += 1;
        if self.strategy == Strategy::RestForOne
            && let Some(i) = self.children.iter().position(|c| c.0 == m.child)
        {
            for (_, r) in &self.children[i + 1..] {
                r.do_send(RestartMsg { t: m.t });
            }
        }
        if m.escalate {
            self.escalations += 1;
            tracing::error!(
                child = m.child.name(),
                t = m.t,
                "escalation: aborting the flight"
            );
            for r in &self.escalate_to {
                r.do_send(EscalateMsg { t: m.t });
            }
        }
        self.failures.push(m);
    }
}
