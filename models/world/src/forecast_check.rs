//! The deck-motion forecast checked against the simulated truth: the vehicle hovers (autonomy
//! off) while the flight core's predictor (`flight::deck_prediction`) runs on what the flight side
//! has, and every `every` seconds each channel's forecast at each horizon is set beside what the
//! deck then did. Scored as the motion from the forecast's newest sample on (what the commit
//! decision uses), against the error of assuming no motion and the channel's own RMS.
//!
//! `deckland forecast` runs it per sea state and `deckland report` draws error against horizon;
//! `tests/prediction.rs` holds the claim at 2 s in sea state 4.

use std::collections::VecDeque;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::runner::{Lockstep, RunError, RunOptions};
use super::scenario::Scenario;
use deckland_flight::deck_prediction::CHANNELS;

/// Channel names, in `deck_prediction`'s order.
pub const CHANNEL_NAMES: [&str; CHANNELS] = ["heave", "roll", "pitch"];

/// What one flight checks.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckPlan {
    /// Forecast horizons, s.
    pub horizons: Vec<f64>,
    /// First forecast checked, s after the start (the predictor needs its history first).
    pub start: f64,
    /// Hover length, s.
    pub duration: f64,
    /// Forecasts checked this often, s.
    pub every: f64,
}

/// Sums of one channel at one horizon over one or more flights.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Sums {
    /// Forecasts scored.
    pub n: usize,
    /// Σ (forecast change − true change)².
    pub err2: f64,
    /// Σ (true change)²: the error of assuming no motion.
    pub still2: f64,
    /// Σ ((forecast change − true change) / σ)².
    pub z2: f64,
}

impl Sums {
    fn add(&mut self, o: &Sums) {
        self.n += o.n;
        self.err2 += o.err2;
        self.still2 += o.still2;
        self.z2 += o.z2;
    }
    pub fn rms_error(&self) -> f64 {
        (self.err2 / self.n as f64).sqrt()
    }
    pub fn rms_no_motion(&self) -> f64 {
        (self.still2 / self.n as f64).sqrt()
    }
    /// RMS of the errors in their σ (1 for an honest σ).
    pub fn rms_z(&self) -> f64 {
        (self.z2 / self.n as f64).sqrt()
    }
}

/// One or more flights' scores: `sums[channel][horizon]` and each channel's variance about its
/// mean (averaged over the flights).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    pub horizons: Vec<f64>,
    pub sums: Vec<Vec<Sums>>,
    pub variance: [f64; CHANNELS],
    pub flights: usize,
}

impl Scores {
    fn empty(horizons: &[f64]) -> Self {
        Scores {
            horizons: horizons.to_vec(),
            sums: vec![vec![Sums::default(); horizons.len()]; CHANNELS],
            variance: [0.0; CHANNELS],
            flights: 0,
        }
    }

    /// The scores of several flights together (same horizons).
    pub fn merge(all: &[Scores]) -> Option<Scores> {
        let first = all.first()?;
        let mut out = Scores::empty(&first.horizons);
        for s in all {
            for (c, row) in s.sums.iter().enumerate() {
                for (h, x) in row.iter().enumerate() {
                    out.sums[c][h].add(x);
                }
            }
            for c in 0..CHANNELS {
                out.variance[c] += s.variance[c] * s.flights as f64;
            }
            out.flights += s.flights;
        }
        for v in &mut out.variance {
            *v /= out.flights.max(1) as f64;
        }
        Some(out)
    }

    /// The channel's own RMS about its mean.
    pub fn rms(&self, c: usize) -> f64 {
        self.variance[c].sqrt()
    }
}

struct Pending {
    due: f64,
    channel: usize,
    horizon: usize,
    change: f64,
    sigma: f64,
    truth_then: f64,
}

/// Hover `plan.duration` s in `scenario` (autonomy never on) with seed `seed` and score the
/// forecasts. The scenario needs `[phases.commit]` (the predictor's configuration).
pub fn check(scenario: &Scenario, seed: u64, plan: &CheckPlan) -> Result<Scores, RunError> {
    if scenario.phases.commit.is_none() {
        return Err(RunError::Invalid(format!(
            "scenario `{}`: the forecast check needs [phases.commit] (the predictor's \
             configuration)",
            scenario.name
        )));
    }
    let mut sc = scenario.clone();
    sc.sim.autonomy_at = 1.0e9;
    sc.sim.duration = plan.duration;
    let spot = Vector3::from(sc.guidance.touchdown_point);
    let mut ls = Lockstep::new(
        &sc,
        RunOptions {
            seed,
            record: false,
            keep_commands: false,
        },
    )?;
    let truth = |ls: &Lockstep, t: f64| -> [f64; CHANNELS] {
        let d = ls.world().deck_state(t);
        let e = d.euler();
        [d.point_position(&spot).z, e[0], e[1]]
    };
    let mut out = Scores::empty(&plan.horizons);
    out.flights = 1;
    // Truth over the last `max horizon + sample age` seconds, to read it at a sample's centre.
    let keep = plan.horizons.iter().cloned().fold(0.0, f64::max) + 60.0;
    let mut recent: VecDeque<(f64, [f64; CHANNELS])> = VecDeque::new();
    let mut sum = [0.0; CHANNELS];
    let mut sum2 = [0.0; CHANNELS];
    let mut count = 0usize;
    let mut pending: VecDeque<Pending> = VecDeque::new();
    let mut next = plan.start;
    while ls.step() {
        let t = ls.time();
        let now = truth(&ls, t);
        for c in 0..CHANNELS {
            sum[c] += now[c];
            sum2[c] += now[c] * now[c];
        }
        count += 1;
        recent.push_back((t, now));
        while recent.front().is_some_and(|(tt, _)| *tt < t - keep) {
            recent.pop_front();
        }
        if t >= next {
            next += plan.every;
            if let Some(p) = ls.core.guidance.predictor.as_ref() {
                for c in 0..CHANNELS {
                    let Some((v0, age)) = p.newest(c, t) else {
                        continue;
                    };
                    // Truth at the newest sample's centre (`age` is ≤ 0: its time from now).
                    let tc = t + age;
                    let Some(then) = recent.iter().rev().find(|(tt, _)| *tt <= tc) else {
                        continue;
                    };
                    for (h, &horizon) in plan.horizons.iter().enumerate() {
                        if let Some(f) = p.forecast(c, t, horizon) {
                            pending.push_back(Pending {
                                due: t + horizon,
                                channel: c,
                                horizon: h,
                                change: f.value - v0,
                                sigma: f.sigma,
                                truth_then: then.1[c],
                            });
                        }
                    }
                }
            }
        }
        // Due in order of horizon within a check time: scan all (a few hundred at most).
        pending.retain(|q| {
            if q.due > t {
                return true;
            }
            let actual = now[q.channel] - q.truth_then;
            let e = q.change - actual;
            let s = &mut out.sums[q.channel][q.horizon];
            s.n += 1;
            s.err2 += e * e;
            s.still2 += actual * actual;
            s.z2 += (e / q.sigma).powi(2);
            false
        });
    }
    for c in 0..CHANNELS {
        let n = count.max(1) as f64;
        let mean = sum[c] / n;
        out.variance[c] = (sum2[c] / n - mean * mean).max(0.0);
    }
    Ok(out)
}
