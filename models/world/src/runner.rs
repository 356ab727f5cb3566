//! The lockstep runner: the world and [`FlightCore`] stepped at fixed rates in one thread. The
//! same scenario and seed give the same flight, bit for bit.

use deckland_flight::trace::{EstimatorEvent, GuidanceEvent};
use deckland_flight::types::{Command, OperatorCommand};
use deckland_flight::vision::{LightDetector, Vision};
use deckland_flight::{FlightConfig, FlightCore};

use super::faults::FaultPlan;
use super::scenario::{CameraModel, Scenario};

pub use super::contact::{Outcome, Touchdown, contact};
pub use super::recorder::{FlightRecorder, FlightStats, TickRecord};
pub use super::results::{
    Inside2Sigma, Record, RunError, RunOptions, RunResult, Summary, TouchdownError,
};
pub use super::truth::{attitude_error, state_error, stream_seed, true_relative_state};
pub use super::world_sim::{Deliveries, StepStart, World, WorldEnd, WorldSim, start_state};

/// The lockstep runner: the world and one [`FlightCore`] in one loop.
pub struct Lockstep {
    pub sim: WorldSim,
    pub core: FlightCore,
    pub vision: Vision,
    recorder: FlightRecorder,
    opts: RunOptions,
    imu_rejected: u64,
    /// Ticks so far (one per IMU sample).
    ticks: u64,
}

impl Lockstep {
    /// The lockstep runner with the sensor faults of a plan (actor faults need the actors).
    pub fn with_faults(
        scenario: &Scenario,
        opts: RunOptions,
        plan: &FaultPlan,
    ) -> Result<Self, RunError> {
        let mut ls = Lockstep::new(scenario, opts)?;
        ls.sim.set_sensor_faults(plan, opts.seed);
        Ok(ls)
    }

    pub fn new(scenario: &Scenario, opts: RunOptions) -> Result<Self, RunError> {
        let sim = WorldSim::new(scenario, opts.seed)?;
        let flight: FlightConfig = scenario.flight_config();
        let core = FlightCore::new(&flight)?;
        Ok(Lockstep {
            vision: Vision::new(scenario.intrinsics(), scenario.bearing_tracker(), None),
            recorder: FlightRecorder::new(scenario, &opts),
            sim,
            core,
            opts,
            imu_rejected: 0,
            ticks: 0,
        })
    }

    /// Runs images through `detector` (needed with the rendered camera).
    pub fn with_detector(mut self, detector: Box<dyn LightDetector>) -> Self {
        self.vision.set_detector(detector);
        self
    }

    /// Simulated time of the last step.
    pub fn time(&self) -> f64 {
        self.sim.time()
    }

    /// The simulated world.
    pub fn world(&self) -> &World {
        &self.sim.world
    }

    pub fn is_finished(&self) -> bool {
        self.sim.ended().is_some()
    }

    /// Steps until `t_end` or the end of the flight.
    pub fn advance(&mut self, t_end: f64) {
        while self.time() < t_end && self.step() {}
    }

    /// One physics step; false once the flight has ended.
    pub fn step(&mut self) -> bool {
        self.step_with(&mut |_, _| {})
    }

    /// [`step`](Self::step) with the flight side's command passed through `shape` (time, command)
    /// on its way to the autopilot: what the loop-margin analysis injects at the loop's break.
    pub fn step_with(&mut self, shape: &mut dyn FnMut(f64, &mut Command)) -> bool {
        let Some(start) = self.sim.begin_step() else {
            return false;
        };
        let mut command = None;
        if let Some(imu) = &start.imu {
            self.recorder.trace_estimator(EstimatorEvent::Imu(*imu));
            let n = self.ticks;
            self.ticks += 1;
            if self.core.on_imu(imu).is_err() {
                self.imu_rejected += 1;
            }
            let status = start.autopilot_status();
            if status.baro.is_some() {
                self.recorder
                    .trace_guidance(GuidanceEvent::Autopilot(status));
            }
            self.core.on_autopilot(&status);
            let tick = self.core.tick(start.t);
            // One tick per IMU sample here: the tick's number is the sample's.
            self.recorder
                .trace_guidance(GuidanceEvent::Estimate { t: start.t, imu: n });
            if tick.reset_estimator {
                self.recorder
                    .trace_estimator(EstimatorEvent::Reset { t: start.t });
            }
            self.recorder
                .trace_tick(n, start.t, tick.phase, tick.command, tick.estimate.as_ref());
            let phases = &self.sim.scenario.phases;
            let done = self.recorder.on_tick(
                &TickRecord {
                    start: &start,
                    phase: tick.phase,
                    estimate: tick.estimate.as_ref(),
                    setpoint: tick.setpoint.as_ref(),
                    command: &tick.command,
                    events: &tick.events,
                },
                self.core.guidance.retries() < phases.max_retries,
                phases.retry_settle_s,
            );
            if done {
                self.sim.end(Outcome::Aborted);
            }
            let mut applied = tick.command;
            shape(start.t, &mut applied);
            command = Some(applied);
        }
        let d = self.sim.end_step(command.as_ref());
        for f in &d.frames {
            if let Some(frame) = self.vision.process(f) {
                self.core.on_frame(&frame);
                self.recorder.trace_frame(&frame);
            }
        }
        if let Some(op) = d.operator {
            self.core.on_operator(op);
            let t = self.sim.time();
            if op == OperatorCommand::ResetEstimator {
                self.recorder.trace_estimator(EstimatorEvent::Reset { t });
            }
            self.recorder
                .trace_guidance(GuidanceEvent::Operator { t, command: op });
        }
        true
    }

    /// Flies the scenario to its end.
    pub fn run(mut self) -> RunResult {
        while self.step() {}
        self.finish()
    }

    /// The summary and records of the flight so far.
    pub fn finish(self) -> RunResult {
        let stats = FlightStats {
            retries: self.core.guidance.retries(),
            estimator: *self.core.estimator.stats(),
            ukf: self.core.estimator.ukf_stats(),
            imu_rejected: self.imu_rejected,
            vision: *self.vision.stats(),
            restarts: 0,
            lost_messages: 0,
        };
        self.recorder
            .finish(&self.sim.end_state(), self.opts.seed, stats)
    }
}

/// Flies one scenario with one seed.
/// With the rendered camera it needs a detector: use [`Lockstep::with_detector`].
pub fn run(scenario: &Scenario, opts: RunOptions) -> Result<RunResult, RunError> {
    if scenario.sim.camera == CameraModel::Rendered {
        return Err(RunError::Invalid(
            "the rendered camera needs a light detector (Lockstep::with_detector)".into(),
        ));
    }
    Ok(Lockstep::new(scenario, opts)?.run())
}
