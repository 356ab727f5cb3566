//! The deck estimator's actor.

use actix::prelude::*;
use deckland_flight::core::EstimatorOutput;
use deckland_flight::estimator::DeckEstimator;
use deckland_flight::trace::EstimatorEvent;
use deckland_flight::types::{Frame, ImuSample, OperatorCommand};

use super::super::child::Child;
use super::super::messages::*;
use super::shell::{Node, Shell};

// Inputs are moved through the mailboxes by value anyway; boxing would add an allocation.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum EstimatorInput {
    Imu(ImuSample),
    Frame(Frame, Option<f64>),
    /// A reset stamped with its request's time.
    Reset(f64),
}

/// Most inputs a restart replays: the estimator is checkpointed at each fusion or reset, and
/// after this many inputs without one (1 s of 200 Hz IMU samples), so that its restart log stays
/// bounded while no frame is fused (no camera, no lights in view).
pub const CHECKPOINT_MAX_INPUTS: usize = 200;

/// The deck estimator. Checkpoint: the estimator at its last fusion (or reset, or
/// [`CHECKPOINT_MAX_INPUTS`] inputs ago) plus every input since; a restart restores the
/// checkpoint and replays the inputs (outputs suppressed), so nothing re-initialises and nothing
/// is lost.
pub struct EstimatorNode {
    est: DeckEstimator,
    checkpoint: DeckEstimator,
    /// Inputs handled since the checkpoint, handled again after a restart.
    since_checkpoint: Vec<EstimatorInput>,
    /// Frames fused before the input being handled.
    fused_before: u64,
    frame_arrival: Option<f64>,
    pub guidance: Option<Recipient<EstimateMsg>>,
    /// Each input handled goes to the flight log.
    pub trace: Option<Recipient<TraceMsg>>,
    /// IMU samples handled (each once, whatever restarts replayed).
    imu_handled: u64,
}

pub type EstimatorActor = Shell<EstimatorNode>;

impl EstimatorActor {
    pub fn new(child: Child, est: DeckEstimator) -> Self {
        Shell::with(
            child,
            EstimatorNode {
                checkpoint: est.clone(),
                est,
                since_checkpoint: Vec::new(),
                fused_before: 0,
                frame_arrival: None,
                guidance: None,
                trace: None,
                imu_handled: 0,
            },
        )
    }
}

impl Node for EstimatorNode {
    type Input = EstimatorInput;
    type Output = Option<EstimateMsg>;

    fn t(i: &EstimatorInput) -> f64 {
        match i {
            EstimatorInput::Imu(s) => s.t,
            EstimatorInput::Frame(f, _) => f.t_capture,
            EstimatorInput::Reset(t) => *t,
        }
    }

    fn checkpoint(&mut self, i: &EstimatorInput) {
        self.fused_before = self.est.stats().frames_fused;
        self.since_checkpoint.push(i.clone());
    }

    fn step(&mut self, i: &EstimatorInput) -> Option<EstimateMsg> {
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

    fn deliver(&mut self, i: EstimatorInput, out: Option<EstimateMsg>, child: &mut Child) {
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
            child.counters.sent += 1;
        }
        if self.est.stats().frames_fused != self.fused_before
            || matches!(i, EstimatorInput::Reset(_))
            || self.since_checkpoint.len() >= CHECKPOINT_MAX_INPUTS
        {
            self.checkpoint = self.est.clone();
            self.since_checkpoint.clear();
        }
    }

    fn restore(&mut self, failed: bool, _: &mut Option<EstimatorInput>) {
        self.est = self.checkpoint.clone();
        let mut log = std::mem::take(&mut self.since_checkpoint);
        // The failed input (the newest in the log) is the shell's retry, handled again after
        // the backoff; the rest are replayed.
        if failed {
            log.pop();
        }
        for i in &log {
            let _ = self.step(i);
        }
        self.since_checkpoint = log;
    }
}

impl Handler<RestartLogLen> for EstimatorActor {
    type Result = usize;
    fn handle(&mut self, _: RestartLogLen, _: &mut Context<Self>) -> usize {
        self.node.since_checkpoint.len()
    }
}

impl Handler<ImuMsg> for EstimatorActor {
    type Result = ();
    fn handle(&mut self, m: ImuMsg, ctx: &mut Context<Self>) {
        self.child.counters.sensor_in += 1;
        self.receive(EstimatorInput::Imu(m.0), ctx)
    }
}

impl Handler<FrameMsg> for EstimatorActor {
    type Result = ();
    fn handle(&mut self, m: FrameMsg, ctx: &mut Context<Self>) {
        self.child.counters.sensor_in += 1;
        self.receive(EstimatorInput::Frame(m.0, m.1), ctx)
    }
}

impl Handler<ResetEstimatorMsg> for EstimatorActor {
    type Result = ();
    fn handle(&mut self, m: ResetEstimatorMsg, ctx: &mut Context<Self>) {
        self.receive(EstimatorInput::Reset(m.t), ctx)
    }
}

impl Handler<OperatorMsg> for EstimatorActor {
    type Result = ();
    fn handle(&mut self, m: OperatorMsg, ctx: &mut Context<Self>) {
        if m.command == OperatorCommand::ResetEstimator {
            self.receive(EstimatorInput::Reset(m.t), ctx)
        }
    }
}
