//! The recorder the flight log hands its ticks to in simulation: each tick paired with the
//! world's truth at its instant, scored by the world's [`FlightRecorder`].

use std::collections::VecDeque;

use deckland_onboard::app::flight::RunRecorder;
use deckland_onboard::app::messages::TickLogMsg;
use deckland_world::runner::{
    FlightRecorder, FlightStats, RunOptions, RunResult, StepStart, TickRecord, WorldEnd,
};
use deckland_world::scenario::Scenario;

/// Truths kept for ticks that arrive late, 5 s at 200 Hz.
const TRUTHS_KEPT: usize = 1000;

pub struct SimRecorder {
    recorder: FlightRecorder,
    /// Recent truths by time: a tick may arrive late (a hung or slow actor upstream).
    truths: VecDeque<StepStart>,
    last_tick: Option<TickLogMsg>,
    retries_allowed: u32,
    settle_s: f64,
    seed: u64,
}

impl SimRecorder {
    pub fn new(sc: &Scenario, opts: &RunOptions) -> Self {
        SimRecorder {
            recorder: FlightRecorder::new(sc, opts),
            truths: VecDeque::new(),
            last_tick: None,
            retries_allowed: sc.phases.max_retries,
            settle_s: sc.phases.retry_settle_s,
            seed: opts.seed,
        }
    }
}

impl RunRecorder for SimRecorder {
    type Truth = StepStart;
    type End = WorldEnd;
    type Output = (RunResult, FlightStats);

    fn truth_t(truth: &StepStart) -> f64 {
        truth.t
    }

    fn on_truth(&mut self, truth: StepStart) {
        if self.truths.len() == TRUTHS_KEPT {
            self.truths.pop_front();
        }
        self.truths.push_back(truth);
    }

    fn on_tick(&mut self, m: &TickLogMsg) -> bool {
        let Some(start) = self
            .truths
            .iter()
            .rev()
            .find(|s| s.t == m.guidance.t)
            .copied()
        else {
            return false;
        };
        let done = self.recorder.on_tick(
            &TickRecord {
                start: &start,
                phase: m.guidance.g.phase,
                estimate: m.guidance.est.out.estimate.as_ref(),
                setpoint: m.guidance.g.setpoint.as_ref(),
                command: &m.command,
                events: &m.guidance.events,
            },
            m.guidance.retries < self.retries_allowed,
            self.settle_s,
        );
        self.last_tick = Some(m.clone());
        done
    }

    fn finish(self, end: &WorldEnd) -> (RunResult, FlightStats) {
        let last = self.last_tick.as_ref().map(|t| &t.guidance);
        let stats = FlightStats {
            retries: last.map(|g| g.retries).unwrap_or(0),
            estimator: last.map(|g| g.est.stats).unwrap_or_default(),
            ukf: last.map(|g| g.est.ukf).unwrap_or_default(),
            imu_rejected: last
                .map(|g| {
                    let s = g.est.stats;
                    s.imu_rejected_nonfinite
                        + s.imu_rejected_order
                        + s.imu_rejected_range
                        + s.imu_rejected_step
                })
                .unwrap_or(0),
            // Filled in from the vision actor when the run ends.
            vision: Default::default(),
            restarts: 0,
            lost_messages: 0,
        };
        (self.recorder.finish(end, self.seed, stats), stats)
    }
}
