//! The flight trace: every input the estimator and guidance handled, each in the order it handled
//! them, and every tick's output. [`Replay`] re-runs the flight components on a trace and gives
//! the ticks again; on the same configuration they are bit-for-bit the logged ones.
//!
//! The two input streams are kept apart because they are two actors' mailboxes: the estimator
//! takes IMU samples, frames and resets; guidance takes the estimate of each IMU sample, the
//! autopilot's landed state, operator commands and escalations. Inputs are traced when they have
//! been handled, so a supervised restart (which restores a checkpoint and handles the failed
//! input again) leaves the effective order.

use serde::{Deserialize, Serialize};

use super::control::Controller;
use super::core::{
    EstimatorOutput, FlightConfig, FlightConfigError, FlightCore, control_step, guidance_step,
    operator_step,
};
use super::estimator::DeckEstimator;
use super::phases::{Guidance, Phase};
use super::types::{AutopilotStatus, Command, Frame, ImuSample, OperatorCommand, StateVector};

/// An input the estimator handled.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum EstimatorEvent {
    Imu(ImuSample),
    Frame(Frame),
    /// A reset (by guidance or the operator), handled at `t`.
    Reset {
        t: f64,
    },
}

/// An input guidance handled.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum GuidanceEvent {
    /// The estimator's output after the IMU sample stamped `t` (one guidance and control tick).
    Estimate {
        t: f64,
    },
    Autopilot(AutopilotStatus),
    Operator {
        t: f64,
        command: OperatorCommand,
    },
    /// Supervision escalated (a child exceeded its restart intensity).
    Escalate {
        t: f64,
    },
}

/// What one tick put out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickOutput {
    pub t: f64,
    pub phase: Phase,
    pub command: Command,
    pub estimate: Option<StateVector>,
    pub sigma: Option<StateVector>,
}

/// A flight's inputs in handling order and its outputs in tick order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FlightTrace {
    pub estimator: Vec<EstimatorEvent>,
    pub guidance: Vec<GuidanceEvent>,
    pub ticks: Vec<TickOutput>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    #[error("flight configuration: {0}")]
    Config(#[from] FlightConfigError),
    #[error(
        "guidance input {index} is the estimate of the IMU sample at t = {t} s, which the \
         estimator never handled (or handled out of order)"
    )]
    NoEstimate { index: usize, t: f64 },
}

/// The first difference between logged and replayed ticks.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Mismatch {
    #[error("{logged} ticks logged, {replayed} replayed")]
    Count { logged: usize, replayed: usize },
    #[error("tick {index} (t = {t} s): {what} differs: logged {logged}, replayed {replayed}")]
    Tick {
        index: usize,
        t: f64,
        what: &'static str,
        logged: String,
        replayed: String,
    },
}

/// The flight components stepped as the actors step them, on traced inputs.
pub struct Replay {
    estimator: DeckEstimator,
    guidance: Guidance,
    controller: Controller,
}

impl Replay {
    pub fn new(cfg: &FlightConfig) -> Result<Self, ReplayError> {
        let core = FlightCore::new(cfg)?;
        Ok(Replay {
            estimator: core.estimator,
            guidance: core.guidance,
            controller: core.controller,
        })
    }

    /// The estimator over its inputs, then guidance and control over theirs; the ticks.
    pub fn run(mut self, estimator: &[EstimatorEvent], guidance: &[GuidanceEvent]) -> ReplayRun {
        let mut outputs = Vec::with_capacity(estimator.len());
        let mut imu_rejected = 0u64;
        for e in estimator {
            match e {
                EstimatorEvent::Imu(s) => {
                    if self.estimator.on_imu(s).is_err() {
                        imu_rejected += 1;
                    }
                    outputs.push(EstimatorOutput::of(&self.estimator, s.t));
                }
                EstimatorEvent::Frame(f) => self.estimator.on_frame(f),
                EstimatorEvent::Reset { .. } => self.estimator.reset(),
            }
        }
        let mut ticks = Vec::with_capacity(outputs.len());
        let mut next = 0usize;
        let mut landed = false;
        let mut last_fusion_seen = None;
        let mut error = None;
        for (index, g) in guidance.iter().enumerate() {
            match *g {
                GuidanceEvent::Estimate { t } => {
                    // Skipped outputs are estimates that never reached guidance (lost messages).
                    let Some(k) = outputs[next..].iter().position(|o| o.t == t) else {
                        error = Some(ReplayError::NoEstimate { index, t });
                        break;
                    };
                    let out = outputs[next + k];
                    next += k + 1;
                    let (g, rel, _) =
                        guidance_step(&mut self.guidance, &mut last_fusion_seen, landed, &out);
                    if g.reset_estimator {
                        last_fusion_seen = None;
                    }
                    let (command, _) = control_step(&self.controller, t, &g, rel.as_ref());
                    ticks.push(TickOutput {
                        t,
                        phase: g.phase,
                        command,
                        estimate: out.estimate.map(|e| e.x),
                        sigma: out.estimate.map(|e| e.sigma()),
                    });
                }
                GuidanceEvent::Autopilot(s) => {
                    if s.t.is_finite() {
                        landed = s.landed;
                    }
                }
                GuidanceEvent::Operator { command, .. } => {
                    operator_step(&mut self.guidance, &mut last_fusion_seen, command)
                }
                GuidanceEvent::Escalate { .. } => self.guidance.escalate(),
            }
        }
        ReplayRun {
            ticks,
            imu_rejected,
            error,
        }
    }
}

/// What a replay gave: the ticks up to the end or to the first input it could not follow.
#[derive(Debug)]
pub struct ReplayRun {
    pub ticks: Vec<TickOutput>,
    pub imu_rejected: u64,
    pub error: Option<ReplayError>,
}

fn bits(v: &Option<StateVector>) -> Option<[u64; 12]> {
    v.map(|v| std::array::from_fn(|i| v[i].to_bits()))
}

fn cmd_bits(c: &Command) -> ([u64; 5], super::types::CommandMode) {
    (
        [c.t, c.thrust, c.roll, c.pitch, c.yaw].map(f64::to_bits),
        c.mode,
    )
}

/// Compares ticks bit for bit (so NaN equals NaN and −0 differs from 0).
pub fn compare(logged: &[TickOutput], replayed: &[TickOutput]) -> Result<(), Mismatch> {
    for (index, (a, b)) in logged.iter().zip(replayed).enumerate() {
        let diff = |what: &'static str, l: String, r: String| Mismatch::Tick {
            index,
            t: a.t,
            what,
            logged: l,
            replayed: r,
        };
        if a.t.to_bits() != b.t.to_bits() {
            return Err(diff("time", a.t.to_string(), b.t.to_string()));
        }
        if a.phase != b.phase {
            return Err(diff("phase", a.phase.name().into(), b.phase.name().into()));
        }
        if cmd_bits(&a.command) != cmd_bits(&b.command) {
            return Err(diff(
                "command",
                format!("{:?}", a.command),
                format!("{:?}", b.command),
            ));
        }
        if bits(&a.estimate) != bits(&b.estimate) {
            return Err(diff(
                "estimate",
                format!("{:?}", a.estimate.map(|v| v.as_slice().to_vec())),
                format!("{:?}", b.estimate.map(|v| v.as_slice().to_vec())),
            ));
        }
        if bits(&a.sigma) != bits(&b.sigma) {
            return Err(diff(
                "sigma",
                format!("{:?}", a.sigma.map(|v| v.as_slice().to_vec())),
                format!("{:?}", b.sigma.map(|v| v.as_slice().to_vec())),
            ));
        }
    }
    if logged.len() != replayed.len() {
        return Err(Mismatch::Count {
            logged: logged.len(),
            replayed: replayed.len(),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flight::types::CommandMode;

    fn tick(t: f64, thrust: f64, x0: f64) -> TickOutput {
        let mut x = StateVector::zeros();
        x[0] = x0;
        TickOutput {
            t,
            phase: Phase::Approach,
            command: Command {
                t,
                mode: CommandMode::Attitude,
                thrust,
                roll: 0.0,
                pitch: 0.0,
                yaw: 0.0,
            },
            estimate: Some(x),
            sigma: Some(x),
        }
    }

    #[test]
    fn compare_is_bit_for_bit() {
        let a = [tick(0.0, 10.0, 1.0), tick(0.005, f64::NAN, 2.0)];
        assert_eq!(compare(&a, &a), Ok(()), "NaN equals NaN");
        let mut b = a;
        b[1].command.thrust = f64::NAN;
        assert_eq!(compare(&a, &b), Ok(()));
        b[0].command.thrust = f64::from_bits(10.0f64.to_bits() + 1);
        assert!(matches!(
            compare(&a, &b),
            Err(Mismatch::Tick {
                index: 0,
                what: "command",
                ..
            })
        ));
        let mut c = a;
        c[1].estimate.as_mut().unwrap()[0] = 2.0 + f64::EPSILON * 2.0;
        assert!(matches!(
            compare(&a, &c),
            Err(Mismatch::Tick {
                index: 1,
                what: "estimate",
                ..
            })
        ));
        assert!(matches!(
            compare(&a, &a[..1]),
            Err(Mismatch::Count {
                logged: 2,
                replayed: 1
            })
        ));
    }
}
