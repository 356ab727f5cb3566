//! The simulated world as an actor, the safety watchdog and the supervisor.
//!
//! The world steps [`WorldSim`] at the physics rate in virtual time. On an IMU tick it sends the
//! sample and waits, at the same virtual instant, for the command the pipeline answers with (as
//! the lockstep runner does), but never longer than half a physics step: a hung pipeline does
//! not stop the world. Its simulated autopilot holds when setpoints stop for 0.5 s (PX4's
//! offboard-loss failsafe).

use actix::prelude::*;
use deckland_flight::types::{Command, CommandMode, OperatorCommand};
use deckland_world::runner::WorldSim;

use super::child::{Clock, secs};
use super::messages::*;
use super::supervision::{Strategy, SupervisionConfig};

/// Setpoints older than this make the simulated autopilot hold, s.
pub const OFFBOARD_LOSS_S: f64 = 0.5;

#[derive(Message)]
#[rtype(result = "()")]
struct Step;

pub struct WorldActor {
    pub sim: WorldSim,
    awaiting: Option<u64>,
    step_id: u64,
    last_setpoint_t: f64,
    offboard_lost: bool,
    pub imu: Option<Recipient<ImuMsg>>,
    /// The autopilot's status with the barometer's sample, on its ticks (guidance).
    pub autopilot_status: Option<Recipient<AutopilotStatusMsg>>,
    pub camera: Option<Recipient<CameraFrameMsg>>,
    pub ground_station: Option<Recipient<OperatorMsg>>,
    pub log: Option<Recipient<TruthMsg>>,
    pub log_end: Option<Recipient<WorldEndMsg>>,
    pub done: Option<tokio::sync::oneshot::Sender<()>>,
    pub counters: Counters,
    /// Commands the world applied, in order, with their origin.
    pub commands: Vec<(Command, bool)>,
    pub failsafe_commands: Vec<f64>,
    span: tracing::Span,
    clock_start: actix::clock::Instant,
}

impl WorldActor {
    pub fn new(sim: WorldSim) -> Self {
        WorldActor {
            clock_start: actix::clock::Instant::now(),
            sim,
            awaiting: None,
            step_id: 0,
            last_setpoint_t: 0.0,
            offboard_lost: false,
            imu: None,
            autopilot_status: None,
            camera: None,
            ground_station: None,
            log: None,
            log_end: None,
            done: None,
            counters: Counters::default(),
            commands: Vec::new(),
            failsafe_commands: Vec::new(),
            span: tracing::info_span!("actor", name = "world"),
        }
    }

    fn finish_step(&mut self, command: Option<&Command>, ctx: &mut Context<Self>) {
        self.awaiting = None;
        let t = self.sim.time();
        // The simulated autopilot's offboard-loss failsafe.
        let lost = t - self.last_setpoint_t > OFFBOARD_LOSS_S;
        if lost && !self.offboard_lost {
            let _e = self.span.enter();
            tracing::warn!(t, "simulated autopilot: setpoints lost, holding");
        }
        self.offboard_lost = lost;
        let command = if lost {
            Some(Command::hold(t))
        } else {
            command.copied()
        };
        let d = self.sim.end_step(command.as_ref());
        for f in d.frames {
            if let Some(c) = &self.camera {
                c.do_send(CameraFrameMsg(f, None));
                self.counters.sent += 1;
            }
        }
        if let (Some(op), Some(g)) = (d.operator, &self.ground_station) {
            g.do_send(OperatorMsg {
                t: self.sim.time() + self.sim.physics_dt(),
                command: op,
            });
        }
        self.step_id += 1;
        // The next step at its deadline on the clock: in real time a late step catches up.
        let deadline = self.clock_start.elapsed().as_secs_f64();
        let next = (self.step_id as f64) * self.sim.physics_dt();
        ctx.notify_later(Step, secs(next - deadline));
    }

    fn step(&mut self, ctx: &mut Context<Self>) {
        let Some(start) = self.sim.begin_step() else {
            if let Some(l) = &self.log_end {
                l.do_send(WorldEndMsg(self.sim.end_state()));
            }
            if let Some(d) = self.done.take() {
                let _ = d.send(());
            }
            return;
        };
        if let Some(imu) = start.imu {
            if let Some(l) = &self.log {
                l.do_send(TruthMsg(start));
            }
            // As the lockstep runner: the status (with its barometer sample) before the tick
            // this IMU sample makes.
            if let (Some(_), Some(a)) = (start.baro, &self.autopilot_status) {
                a.do_send(AutopilotStatusMsg(start.autopilot_status()));
            }
            if let Some(i) = &self.imu {
                i.do_send(ImuMsg(imu));
                self.counters.sent += 1;
            }
            let id = self.step_id;
            self.awaiting = Some(id);
            ctx.run_later(secs(0.5 * self.sim.physics_dt()), move |act, ctx| {
                if act.awaiting == Some(id) {
                    act.finish_step(None, ctx);
                }
            });
        } else {
            self.finish_step(None, ctx);
        }
    }
}

impl Actor for WorldActor {
    type Context = Context<Self>;
    fn started(&mut self, ctx: &mut Context<Self>) {
        ctx.set_mailbox_capacity(usize::MAX);
        ctx.notify(Step);
    }
}

impl Handler<Step> for WorldActor {
    type Result = ();
    fn handle(&mut self, _: Step, ctx: &mut Context<Self>) {
        self.step(ctx);
    }
}

impl Handler<CommandMsg> for WorldActor {
    type Result = ();
    fn handle(&mut self, m: CommandMsg, ctx: &mut Context<Self>) {
        self.counters.received += 1;
        self.commands.push((m.command, m.failsafe));
        if m.failsafe {
            self.failsafe_commands.push(self.sim.time());
        }
        if m.command.mode == CommandMode::Attitude
            || m.failsafe
            || m.command.mode == CommandMode::Hold
        {
            self.last_setpoint_t = self.sim.time();
        }
        if !m.failsafe && self.awaiting == Some(self.step_id) {
            self.finish_step(Some(&m.command), ctx);
        } else {
            self.sim.apply_command(&m.command);
        }
    }
}

impl Handler<EndFlightMsg> for WorldActor {
    type Result = ();
    fn handle(&mut self, _: EndFlightMsg, _: &mut Context<Self>) {
        self.sim
            .end(deckland_world::runner::Outcome::Aborted);
    }
}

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
    pub children: Vec<(&'static str, Recipient<RestartMsg>)>,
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
            tracing::error!(child = m.child, t = m.t, "escalation: aborting the flight");
            for r in &self.escalate_to {
                r.do_send(EscalateMsg { t: m.t });
            }
        }
        self.failures.push(m);
    }
}

/// Asks the world for its counters.
impl Handler<GetCounters> for WorldActor {
    type Result = Counters;
    fn handle(&mut self, _: GetCounters, _: &mut Context<Self>) -> Counters {
        self.counters
    }
}
