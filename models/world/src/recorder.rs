//! The flight recorder: what both runners feed it (truths, ticks, phase events) becomes the
//! summary and the time series.

use deckland_flight::estimator::EstimatorStats;
use deckland_flight::phases::{Phase, PhaseEvent};
use deckland_flight::trace::{EstimatorEvent, FlightTrace, GuidanceEvent, TickOutput};
use deckland_flight::types::{Command, DeckEstimate, Frame, Setpoint};
use deckland_flight::ukf::UkfStats;
use deckland_flight::vision::VisionStats;

use super::contact::Outcome;
use super::results::{Inside2Sigma, Record, RunOptions, RunResult, Summary, TouchdownError};
use super::scenario::Scenario;
use super::truth::{attitude_error, nees, state_error, true_relative_state};
use super::world_sim::{StepStart, WorldEnd};

/// Records a flight for its summary and time series: both runners feed it the same things.
pub struct FlightRecorder {
    name: String,
    criteria: super::scenario::Criteria,
    record: bool,
    keep_commands: bool,
    rec_every: u64,
    ticks: u64,
    series: Vec<Record>,
    commands: Vec<Command>,
    nees_sum: f64,
    nees_n: u64,
    /// Sums of squared position and attitude errors over the NEES samples.
    err_sq: [f64; 2],
    /// Position and attitude error components inside ±2σ over the NEES samples.
    inside: [u64; 2],
    init_t: Option<f64>,
    events: Vec<PhaseEvent>,
    err_td: Option<TouchdownError>,
    last_estimate: Option<DeckEstimate>,
    last_phase: Phase,
    abort_since: Option<f64>,
    trace: FlightTrace,
}

/// One IMU tick as the recorder sees it.
pub struct TickRecord<'a> {
    pub start: &'a StepStart,
    pub phase: Phase,
    pub estimate: Option<&'a DeckEstimate>,
    pub setpoint: Option<&'a Setpoint>,
    pub command: &'a Command,
    pub events: &'a [PhaseEvent],
}

impl FlightRecorder {
    pub fn new(sc: &Scenario, opts: &RunOptions) -> Self {
        FlightRecorder {
            name: sc.name.clone(),
            criteria: sc.criteria.clone(),
            record: opts.record,
            keep_commands: opts.keep_commands,
            rec_every: (sc.imu.rate_hz / sc.sim.record_rate_hz).round().max(1.0) as u64,
            ticks: 0,
            series: Vec::new(),
            commands: Vec::new(),
            nees_sum: 0.0,
            nees_n: 0,
            err_sq: [0.0; 2],
            inside: [0; 2],
            init_t: None,
            events: Vec::new(),
            err_td: None,
            last_estimate: None,
            last_phase: Phase::Idle,
            abort_since: None,
            trace: FlightTrace::default(),
        }
    }

    /// Traces an input the estimator has handled (when recording).
    pub fn trace_estimator(&mut self, e: EstimatorEvent) {
        if self.record {
            self.trace.estimator.push(e);
        }
    }

    /// Traces an input guidance has handled (when recording).
    pub fn trace_guidance(&mut self, e: GuidanceEvent) {
        if self.record {
            self.trace.guidance.push(e);
        }
    }

    /// Traces a frame the estimator has handled (when recording; boxed only then).
    pub fn trace_frame(&mut self, f: &Frame) {
        if self.record {
            self.trace
                .estimator
                .push(EstimatorEvent::Frame(Box::new(f.clone())));
        }
    }

    /// Traces a tick's output (when recording; σ is worked out only then).
    pub fn trace_tick(
        &mut self,
        tick: u64,
        t: f64,
        phase: Phase,
        command: Command,
        estimate: Option<&DeckEstimate>,
    ) {
        if self.record {
            self.trace
                .ticks
                .push(TickOutput::new(tick, t, phase, command, estimate));
        }
    }

    pub fn phase(&self) -> Phase {
        self.last_phase
    }

    /// Records one tick; returns true when the flight has been aborted for good (in abort with
    /// no retries left for `settle + 5 s`).
    pub fn on_tick(&mut self, r: &TickRecord, retries_left: bool, settle_s: f64) -> bool {
        let t = r.start.t;
        self.ticks += 1;
        self.events.extend_from_slice(r.events);
        if self.keep_commands {
            self.commands.push(*r.command);
        }
        let truth = true_relative_state(&r.start.vehicle, &r.start.deck);
        if let Some(e) = r.estimate {
            let t0 = *self.init_t.get_or_insert(t);
            let err = state_error(&e.x, &truth);
            if t - t0 >= 1.0
                && let Some(v) = nees(&err, &e.p)
            {
                self.nees_sum += v;
                self.nees_n += 1;
                self.err_sq[0] += err.fixed_rows::<3>(0).norm_squared();
                self.err_sq[1] += err.fixed_rows::<3>(3).norm_squared();
                let s = e.sigma();
                for i in 0..6 {
                    if err[i].abs() <= 2.0 * s[i] {
                        self.inside[i / 3] += 1;
                    }
                }
            }
        } else {
            self.init_t = None;
        }
        self.last_estimate = r.estimate.copied();
        if self.record && (self.ticks - 1).is_multiple_of(self.rec_every) {
            self.series.push(Record {
                t,
                phase: r.phase,
                truth,
                estimate: r.estimate.map(|e| e.x),
                sigma: r.estimate.map(|e| e.sigma()),
                setpoint: r.setpoint.copied(),
                command: *r.command,
                vehicle_position: r.start.vehicle.position,
                deck_position: r.start.deck.position,
            });
        }
        self.last_phase = r.phase;
        if r.phase == Phase::Abort {
            let since = *self.abort_since.get_or_insert(t);
            !retries_left && t - since > settle_s + 5.0
        } else {
            self.abort_since = None;
            false
        }
    }

    /// The summary and records once the flight has ended.
    pub fn finish(mut self, end: &WorldEnd, seed: u64, flight: FlightStats) -> RunResult {
        let mut outcome = end.outcome.unwrap_or(Outcome::Timeout);
        if outcome == Outcome::Timeout && self.last_phase == Phase::Abort {
            outcome = Outcome::Aborted;
        }
        let touchdown = end.touchdown;
        if let (Some(_), Some(e)) = (touchdown, self.last_estimate) {
            let truth = true_relative_state(&end.vehicle, &end.deck);
            self.err_td = Some(TouchdownError {
                position: (e.r() - truth.fixed_rows::<3>(0)).norm(),
                attitude: attitude_error(&e.euler(), &truth.fixed_rows::<3>(3).into_owned()),
            });
        }
        let safe =
            outcome == Outcome::Landed && touchdown.is_some_and(|td| self.criteria.is_safe(&td));
        let summary = Summary {
            scenario: self.name.clone(),
            seed,
            outcome,
            safe,
            touchdown,
            time_to_touchdown: match (touchdown, end.autonomy_t) {
                (Some(td), Some(ta)) => Some(td.t - ta),
                _ => None,
            },
            error_at_touchdown: self.err_td,
            nees_mean: (self.nees_n > 0).then(|| self.nees_sum / self.nees_n as f64),
            nees_samples: self.nees_n,
            inside_2sigma: (self.nees_n > 0).then(|| Inside2Sigma {
                position: self.inside[0] as f64 / (3 * self.nees_n) as f64,
                attitude: self.inside[1] as f64 / (3 * self.nees_n) as f64,
            }),
            estimate_rms: (self.nees_n > 0).then(|| TouchdownError {
                position: (self.err_sq[0] / self.nees_n as f64).sqrt(),
                attitude: (self.err_sq[1] / self.nees_n as f64).sqrt(),
            }),
            sim_time: end.sim_time,
            retries: flight.retries,
            phase_events: self.events,
            estimator: flight.estimator,
            ukf: flight.ukf,
            imu_rejected: flight.imu_rejected,
            vision: flight.vision,
            restarts: flight.restarts,
            lost_messages: flight.lost_messages,
        };
        RunResult {
            summary,
            series: self.series,
            commands: self.commands,
            trace: self.trace,
        }
    }
}

/// Counters of the flight side that go into the summary.
#[derive(Clone, Copy, Debug, Default)]
pub struct FlightStats {
    pub retries: u32,
    pub estimator: EstimatorStats,
    pub ukf: UkfStats,
    pub imu_rejected: u64,
    pub vision: VisionStats,
    pub restarts: u64,
    pub lost_messages: u64,
}
