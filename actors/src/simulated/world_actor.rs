//! The simulated world as an actor.
//!
//! The world steps [`WorldSim`] at the physics rate in virtual time. On an IMU tick it sends the
//! sample and waits, at the same virtual instant, for the command the pipeline answers with (as
//! the lockstep runner does), but never longer than half a physics step: a hung pipeline does
//! not stop the world. Its simulated autopilot holds when setpoints stop for 0.5 s (PX4's
//! offboard-loss failsafe).

use actix::prelude::*;
use deckland_flight::types::{Command, CommandMode};
use deckland_onboard::app::Configure;
use deckland_onboard::app::child::secs;
use deckland_onboard::app::messages::*;
use deckland_world::runner::{StepStart, WorldEnd, WorldSim};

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
    pub log: Option<Recipient<TruthMsg<StepStart>>>,
    pub log_end: Option<Recipient<WorldEndMsg<WorldEnd>>>,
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
            span: tracing::info_span!(
                "actor",
                name = deckland_onboard::actor::ActorId::World.name()
            ),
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
        self.sim.end(deckland_world::runner::Outcome::Aborted);
    }
}

/// Asks the world for its counters.
impl Handler<GetCounters> for WorldActor {
    type Result = Counters;
    fn handle(&mut self, _: GetCounters, _: &mut Context<Self>) -> Counters {
        self.counters
    }
}

impl Handler<Configure<WorldActor>> for WorldActor {
    type Result = ();
    fn handle(&mut self, m: Configure<WorldActor>, _: &mut Context<Self>) {
        (m.0)(self)
    }
}
