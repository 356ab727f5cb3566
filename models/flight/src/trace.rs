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
    EstimatorOutput, FlightConfig, FlightConfigError, FlightCore, autopilot_step, control_step,
    guidance_step, operator_step,
};
use super::estimator::DeckEstimator;
use super::phases::{Guidance, Phase};
use super::types::{
    AutopilotStatus, Command, DeckEstimate, Frame, ImuSample, OperatorCommand, StateVector,
};

/// An input the estimator handled.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum EstimatorEvent {
    Imu(ImuSample),
    /// Boxed: a frame's detections are 20 times the size of an IMU sample.
    Frame(Box<Frame>),
    /// A reset (by guidance or the operator), handled at `t`.
    Reset {
        t: f64,
    },
}

/// An input guidance handled.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum GuidanceEvent {
    /// The estimator's output after its `imu`-th IMU sample (0-based), stamped `t`: one guidance
    /// and control tick.
    Estimate {
        t: f64,
        imu: u64,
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
    /// Guidance's count of ticks before this one: a tick lost on its way to the log leaves a gap.
    pub tick: u64,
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

impl TickOutput {
    pub fn new(
        tick: u64,
        t: f64,
        phase: Phase,
        command: Command,
        estimate: Option<&DeckEstimate>,
    ) -> Self {
        TickOutput {
            tick,
            t,
            phase,
            command,
            estimate: estimate.map(|e| e.x),
            sigma: estimate.map(|e| e.sigma()),
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    #[error("flight configuration: {0}")]
    Config(#[from] FlightConfigError),
    #[error(
        "guidance input {index} is the estimate of IMU sample {imu} (t = {t} s), which the \
         estimator never handled"
    )]
    NoEstimate { index: usize, imu: u64, t: f64 },
    #[error(
        "guidance input {index} is the estimate of IMU sample {imu} at t = {t} s, but the \
         estimator's sample {imu} is stamped {estimator_t} s"
    )]
    WrongEstimate {
        index: usize,
        imu: u64,
        t: f64,
        estimator_t: f64,
    },
}

/// The first difference between logged and replayed ticks.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Mismatch {
    #[error("logged tick {tick} (t = {t} s) was not replayed")]
    Missing { tick: u64, t: f64 },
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

    /// The estimator's output after its `imu`-th sample: it steps the estimator on to it. The
    /// estimator's inputs do not depend on guidance's (a reset guidance asks for is an input
    /// of its own), so one pass over each stream suffices.
    fn estimate_after(
        &mut self,
        estimator: &[EstimatorEvent],
        cursor: &mut Cursor,
        imu: u64,
    ) -> Option<EstimatorOutput> {
        while cursor.imu_seen <= imu {
            let e = estimator.get(cursor.next)?;
            cursor.next += 1;
            match e {
                EstimatorEvent::Imu(s) => {
                    if self.estimator.on_imu(s).is_err() {
                        cursor.imu_rejected += 1;
                    }
                    cursor.imu_seen += 1;
                    cursor.last = Some(EstimatorOutput::of(&self.estimator, s.t));
                }
                EstimatorEvent::Frame(f) => self.estimator.on_frame(f),
                EstimatorEvent::Reset { .. } => self.estimator.reset(),
            }
        }
        (cursor.imu_seen == imu + 1)
            .then_some(cursor.last)
            .flatten()
    }

    /// Guidance and control over guidance's inputs, the estimator stepped along as they need
    /// its outputs; the ticks. `logged` are the ticks that reached the log, in tick order: control
    /// carries a state from tick to tick, so it steps on those (which control handled); a tick
    /// lost before control is replayed on a copy of the controller, so that it does not advance.
    pub fn run(
        mut self,
        estimator: &[EstimatorEvent],
        guidance: &[GuidanceEvent],
        logged: &[TickOutput],
    ) -> ReplayRun {
        let mut logged = logged.iter().map(|t| t.tick).peekable();
        let mut cursor = Cursor::default();
        let mut ticks = Vec::with_capacity(guidance.len());
        let mut landed = false;
        let mut last_fusion_seen = None;
        let mut error = None;
        for (index, g) in guidance.iter().enumerate() {
            match *g {
                GuidanceEvent::Estimate { t, imu } => {
                    // An estimate that never reached guidance (a lost message) is skipped.
                    let Some(out) = self.estimate_after(estimator, &mut cursor, imu) else {
                        error = Some(ReplayError::NoEstimate { index, imu, t });
                        break;
                    };
                    if out.t.to_bits() != t.to_bits() {
                        error = Some(ReplayError::WrongEstimate {
                            index,
                            imu,
                            t,
                            estimator_t: out.t,
                        });
                        break;
                    }
                    let (g, rel, _) =
                        guidance_step(&mut self.guidance, &mut last_fusion_seen, landed, &out);
                    if g.reset_estimator {
                        last_fusion_seen = None;
                    }
                    let tick = ticks.len() as u64;
                    while logged.next_if(|&n| n < tick).is_some() {}
                    let handled = logged.next_if_eq(&tick).is_some();
                    let mut lost;
                    let controller = if handled {
                        &mut self.controller
                    } else {
                        lost = self.controller.clone();
                        &mut lost
                    };
                    let (command, _) = control_step(controller, t, &g, rel.as_ref(), &out);
                    ticks.push(TickOutput::new(
                        ticks.len() as u64,
                        t,
                        g.phase,
                        command,
                        out.estimate.as_ref(),
                    ));
                }
                GuidanceEvent::Autopilot(s) => {
                    autopilot_step(&mut self.guidance, &mut landed, &s);
                }
                GuidanceEvent::Operator { command, .. } => {
                    operator_step(&mut self.guidance, &mut last_fusion_seen, command)
                }
                GuidanceEvent::Escalate { .. } => self.guidance.escalate(),
            }
        }
        ReplayRun {
            ticks,
            imu_rejected: cursor.imu_rejected,
            error,
        }
    }
}

/// Where a replay is in the estimator's inputs.
#[derive(Default)]
struct Cursor {
    next: usize,
    imu_seen: u64,
    imu_rejected: u64,
    last: Option<EstimatorOutput>,
}

/// What a replay gave: the ticks up to the end or to the first input it could not follow.
#[derive(Debug)]
pub struct ReplayRun {
    pub ticks: Vec<TickOutput>,
    pub imu_rejected: u64,
    pub error: Option<ReplayError>,
}

/// Bits of a number, with every NaN the same (a NaN's sign and payload do not survive JSON).
fn num_bits(x: f64) -> u64 {
    if x.is_nan() {
        f64::NAN.to_bits()
    } else {
        x.to_bits()
    }
}

fn bits(v: &Option<StateVector>) -> Option<[u64; 12]> {
    v.map(|v| std::array::from_fn(|i| num_bits(v[i])))
}

fn cmd_bits(c: &Command) -> ([u64; 5], super::types::CommandMode) {
    (
        [c.t, c.thrust, c.roll, c.pitch, c.yaw].map(num_bits),
        c.mode,
    )
}

/// What [`compare`] found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Agreement {
    /// Logged ticks, each equal to its replayed tick.
    pub equal: usize,
    /// Replayed ticks that never reached the log (lost between guidance and the log).
    pub not_logged: usize,
}

/// Compares each logged tick with the replayed tick of the same number, bit for bit (every NaN
/// equal, −0 differing from 0). Replayed ticks the log lacks are counted, not an error.
pub fn compare(logged: &[TickOutput], replayed: &[TickOutput]) -> Result<Agreement, Mismatch> {
    let mut j = 0usize;
    for (index, a) in logged.iter().enumerate() {
        while j < replayed.len() && replayed[j].tick < a.tick {
            j += 1;
        }
        let Some(b) = replayed.get(j).filter(|b| b.tick == a.tick) else {
            return Err(Mismatch::Missing {
                tick: a.tick,
                t: a.t,
            });
        };
        let diff = |what: &'static str, l: String, r: String| Mismatch::Tick {
            index,
            t: a.t,
            what,
            logged: l,
            replayed: r,
        };
        if num_bits(a.t) != num_bits(b.t) {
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
        j += 1;
    }
    Ok(Agreement {
        equal: logged.len(),
        not_logged: replayed.len().saturating_sub(logged.len()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::CommandMode;

    fn tick(tick: u64, t: f64, thrust: f64, x0: f64) -> TickOutput {
        let mut x = StateVector::zeros();
        x[0] = x0;
        TickOutput {
            tick,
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
        let a = [tick(0, 0.0, 10.0, 1.0), tick(1, 0.005, f64::NAN, 2.0)];
        let all = Agreement {
            equal: 2,
            not_logged: 0,
        };
        assert_eq!(compare(&a, &a), Ok(all), "NaN equals NaN");
        let mut b = a;
        b[1].command.thrust = -f64::NAN;
        assert_eq!(compare(&a, &b), Ok(all), "whatever its sign");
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
        assert_eq!(
            compare(&a, &a[..1]),
            Err(Mismatch::Missing { tick: 1, t: 0.005 })
        );
        // A tick lost on its way to the log: the others still line up.
        let replayed = [
            a[0],
            tick(1, 0.0025, 0.0, 0.0),
            tick(2, 0.005, f64::NAN, 2.0),
        ];
        let logged = [a[0], tick(2, 0.005, f64::NAN, 2.0)];
        assert_eq!(
            compare(&logged, &replayed),
            Ok(Agreement {
                equal: 2,
                not_logged: 1
            })
        );
    }
}
