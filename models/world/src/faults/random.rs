//! Seeded random fault plans for fault-injection campaigns ([`random_plan`]).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use deckland_flight::types::MAX_MARKERS;

use super::plan::{Fault, FaultKind, FaultPlan, FaultPlanError, Target};

/// Relative frequencies of the fault kinds in random plans (any non-negative scale).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KindWeights {
    /// Weight of `panic`.
    pub panic: f64,
    /// Weight of `hang`.
    pub hang: f64,
    /// Weight of `slow`.
    pub slow: f64,
    /// Weight of `drop`.
    pub drop: f64,
    /// Weight of `delay`.
    pub delay: f64,
    /// Weight of `camera-dropout`.
    pub camera_dropout: f64,
    /// Weight of `occlusion`.
    pub occlusion: f64,
    /// Weight of `spurious`.
    pub spurious: f64,
    /// Weight of `imu-nan`.
    pub imu_nan: f64,
    /// Weight of `imu-spike`.
    pub imu_spike: f64,
}

impl Default for KindWeights {
    /// Panics the most common kind (about 30 %), then hangs and camera dropouts.
    fn default() -> Self {
        KindWeights {
            panic: 4.0,
            hang: 2.0,
            slow: 1.0,
            drop: 1.0,
            delay: 1.0,
            camera_dropout: 1.5,
            occlusion: 1.0,
            spurious: 1.0,
            imu_nan: 0.5,
            imu_spike: 1.0,
        }
    }
}

impl KindWeights {
    fn as_array(&self) -> [(&'static str, f64); 10] {
        [
            ("weights.panic", self.panic),
            ("weights.hang", self.hang),
            ("weights.slow", self.slow),
            ("weights.drop", self.drop),
            ("weights.delay", self.delay),
            ("weights.camera_dropout", self.camera_dropout),
            ("weights.occlusion", self.occlusion),
            ("weights.spurious", self.spurious),
            ("weights.imu_nan", self.imu_nan),
            ("weights.imu_spike", self.imu_spike),
        ]
    }
}

/// How [`random_plan`] draws plans. Durations and magnitudes are drawn uniformly in
/// `[max/10, max]`; times are rounded to 1 ms and other values to 3 decimals so that plans read
/// well when written out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomFaultConfig {
    /// Simulation-time range where faults start, s (default the approach of a paper-scale
    /// flight, [4, 10]).
    pub window: [f64; 2],
    /// Fewest faults per plan.
    pub min_faults: usize,
    /// Most faults per plan; the count is uniform in `[min_faults, max_faults]`.
    pub max_faults: usize,
    /// Actors that actor faults may hit (default every actor but `world`, the simulator itself).
    pub actor_targets: Vec<Target>,
    /// Whether camera and IMU faults may be drawn.
    pub include_sensor_faults: bool,
    /// Relative frequencies of the kinds.
    pub weights: KindWeights,
    /// Longest hang, s.
    pub hang_max_s: f64,
    /// Longest slow window, s.
    pub slow_max_s: f64,
    /// Largest extra time per message in a slow window, s.
    pub slow_per_message_max_s: f64,
    /// Longest drop window, s.
    pub drop_max_s: f64,
    /// Largest message-loss probability in a drop window.
    pub drop_probability_max: f64,
    /// Longest delay window, s.
    pub delay_max_s: f64,
    /// Largest extra delivery delay in a delay window, s.
    pub delay_by_max_s: f64,
    /// Longest camera dropout, s.
    pub dropout_max_s: f64,
    /// Longest occlusion, s.
    pub occlusion_max_s: f64,
    /// Number of markers in the layout: occlusions hide a random non-empty subset of
    /// `0..marker_count`, leaving at least one marker visible when there are two or more.
    pub marker_count: usize,
    /// Longest spurious-light window, s.
    pub spurious_max_s: f64,
    /// Largest mean number of false lights per frame.
    pub spurious_per_frame_max: f64,
    /// Longest NaN burst on the IMU, s.
    pub imu_nan_max_s: f64,
    /// Longest IMU spike window, s.
    pub imu_spike_max_s: f64,
    /// Largest IMU spike, m/s² and rad/s.
    pub imu_spike_magnitude_max: f64,
}

impl Default for RandomFaultConfig {
    fn default() -> Self {
        RandomFaultConfig {
            window: [4.0, 10.0],
            min_faults: 1,
            max_faults: 3,
            actor_targets: Target::ALL_ACTORS
                .into_iter()
                .filter(|t| *t != Target::World)
                .collect(),
            include_sensor_faults: true,
            weights: KindWeights::default(),
            hang_max_s: 0.3,
            slow_max_s: 2.0,
            slow_per_message_max_s: 0.02,
            drop_max_s: 1.0,
            drop_probability_max: 0.5,
            delay_max_s: 1.0,
            delay_by_max_s: 0.1,
            dropout_max_s: 0.5,
            occlusion_max_s: 1.0,
            marker_count: 4,
            spurious_max_s: 1.0,
            spurious_per_frame_max: 3.0,
            imu_nan_max_s: 0.05,
            imu_spike_max_s: 0.1,
            imu_spike_magnitude_max: 5.0,
        }
    }
}

impl RandomFaultConfig {
    /// Checks the window (finite, 0 ≤ start ≤ end), the counts, the maxima (finite, ≥ 0),
    /// `drop_probability_max` in [0, 1], the weights (finite, ≥ 0), the actor targets (actors
    /// only) and `marker_count` (1..=MAX_MARKERS).
    pub fn validate(&self) -> Result<(), FaultPlanError> {
        let bad = |field, value: f64, reason| {
            Err(FaultPlanError::Config {
                field,
                value: value.to_string(),
                reason,
            })
        };
        let [a, b] = self.window;
        if !(a.is_finite() && b.is_finite() && a >= 0.0 && a <= b) {
            return Err(FaultPlanError::Config {
                field: "window",
                value: format!("[{a}, {b}]"),
                reason: "must be finite with 0 ≤ start ≤ end",
            });
        }
        if self.min_faults > self.max_faults {
            return bad(
                "min_faults",
                self.min_faults as f64,
                "must not exceed max_faults",
            );
        }
        let maxima = [
            ("hang_max_s", self.hang_max_s),
            ("slow_max_s", self.slow_max_s),
            ("slow_per_message_max_s", self.slow_per_message_max_s),
            ("drop_max_s", self.drop_max_s),
            ("delay_max_s", self.delay_max_s),
            ("delay_by_max_s", self.delay_by_max_s),
            ("dropout_max_s", self.dropout_max_s),
            ("occlusion_max_s", self.occlusion_max_s),
            ("spurious_max_s", self.spurious_max_s),
            ("spurious_per_frame_max", self.spurious_per_frame_max),
            ("imu_nan_max_s", self.imu_nan_max_s),
            ("imu_spike_max_s", self.imu_spike_max_s),
            ("imu_spike_magnitude_max", self.imu_spike_magnitude_max),
        ];
        for (field, v) in maxima.into_iter().chain(self.weights.as_array()) {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, v, "must be finite and non-negative");
            }
        }
        if !(0.0..=1.0).contains(&self.drop_probability_max) {
            return bad(
                "drop_probability_max",
                self.drop_probability_max,
                "must be in [0, 1]",
            );
        }
        if let Some(t) = self.actor_targets.iter().find(|t| !t.is_actor()) {
            return Err(FaultPlanError::Config {
                field: "actor_targets",
                value: t.name().to_owned(),
                reason: "must be actors, not sensors",
            });
        }
        if !(1..=MAX_MARKERS).contains(&self.marker_count) {
            return bad(
                "marker_count",
                self.marker_count as f64,
                "must be in 1..=MAX_MARKERS",
            );
        }
        Ok(())
    }
}

/// `x` rounded to `1/scale`.
fn round_to(x: f64, scale: f64) -> f64 {
    (x * scale).round() / scale
}

/// Uniform in `[lo, hi)`, or `lo` when the range is empty or not finite (never panics).
fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi > lo && (hi - lo).is_finite() {
        lo + (hi - lo) * rng.random::<f64>()
    } else {
        lo
    }
}

/// Uniform in `[max/10, max]`, rounded to 3 decimals.
fn up_to(rng: &mut ChaCha8Rng, max: f64) -> f64 {
    round_to(uniform(rng, 0.1 * max, max), 1e3)
}

/// A random plan for a fault-injection campaign, the same for the same seed and config, sorted
/// by start time. Kinds are drawn by [`KindWeights`] among those possible (actor kinds need
/// `actor_targets`, sensor kinds `include_sensor_faults`); when none is, the plan is empty. The
/// plan is valid when `cfg` is ([`RandomFaultConfig::validate`]); `random_plan` never panics.
pub fn random_plan(seed: u64, cfg: &RandomFaultConfig) -> FaultPlan {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let weights = cfg
        .weights
        .as_array()
        .map(|(_, w)| if w.is_finite() && w > 0.0 { w } else { 0.0 });
    // Kinds 0..5 act on actors, 5..10 on sensors.
    let possible = |k: usize| {
        if k < 5 {
            !cfg.actor_targets.is_empty()
        } else {
            cfg.include_sensor_faults
        }
    };
    let weights: [f64; 10] = std::array::from_fn(|k| if possible(k) { weights[k] } else { 0.0 });
    let total: f64 = weights.iter().sum();
    if !(total > 0.0 && total.is_finite()) || cfg.max_faults == 0 {
        return FaultPlan::default();
    }
    let n = rng.random_range(cfg.min_faults.min(cfg.max_faults)..=cfg.max_faults);
    let [lo, hi] = cfg.window;
    let mut faults = Vec::with_capacity(n);
    for _ in 0..n {
        let at = round_to(uniform(&mut rng, lo, hi), 1e3);
        let r = rng.random::<f64>() * total;
        let mut acc = 0.0;
        let k = (0..10)
            .find(|&k| {
                acc += weights[k];
                weights[k] > 0.0 && r < acc
            })
            .unwrap_or_else(|| (0..10).rev().find(|&k| weights[k] > 0.0).unwrap_or(0));
        let target = if k < 5 {
            cfg.actor_targets[rng.random_range(0..cfg.actor_targets.len())]
        } else if k < 8 {
            Target::Camera
        } else {
            Target::Imu
        };
        let r = &mut rng;
        let kind = match k {
            0 => FaultKind::Panic {},
            1 => FaultKind::Hang {
                duration: up_to(r, cfg.hang_max_s),
            },
            2 => FaultKind::Slow {
                duration: up_to(r, cfg.slow_max_s),
                per_message_s: up_to(r, cfg.slow_per_message_max_s),
            },
            3 => FaultKind::Drop {
                duration: up_to(r, cfg.drop_max_s),
                probability: up_to(r, cfg.drop_probability_max),
            },
            4 => FaultKind::Delay {
                duration: up_to(r, cfg.delay_max_s),
                by_s: up_to(r, cfg.delay_by_max_s),
            },
            5 => FaultKind::CameraDropout {
                duration: up_to(r, cfg.dropout_max_s),
            },
            6 => {
                let duration = up_to(r, cfg.occlusion_max_s);
                FaultKind::Occlusion {
                    duration,
                    markers: random_markers(r, cfg.marker_count),
                }
            }
            7 => FaultKind::Spurious {
                duration: up_to(r, cfg.spurious_max_s),
                per_frame: up_to(r, cfg.spurious_per_frame_max),
            },
            8 => FaultKind::ImuNan {
                duration: up_to(r, cfg.imu_nan_max_s),
            },
            _ => FaultKind::ImuSpike {
                duration: up_to(r, cfg.imu_spike_max_s),
                magnitude: up_to(r, cfg.imu_spike_magnitude_max),
            },
        };
        faults.push(Fault { at, target, kind });
    }
    FaultPlan { faults }.sorted()
}

/// A random non-empty subset of `0..count` (count clamped to 1..=MAX_MARKERS), ascending,
/// leaving at least one marker out when `count ≥ 2`.
fn random_markers(rng: &mut ChaCha8Rng, count: usize) -> Vec<usize> {
    let count = count.clamp(1, MAX_MARKERS);
    let k = rng.random_range(1..=(count - 1).max(1));
    let mut idx: [usize; MAX_MARKERS] = std::array::from_fn(|i| i);
    // Partial Fisher–Yates: the first k of a random permutation.
    for i in 0..k {
        let j = rng.random_range(i..count);
        idx.swap(i, j);
    }
    let mut m = idx[..k].to_vec();
    m.sort_unstable();
    m
}
