//! Fault plans: which faults to inject, where and when (simulated time), for the lockstep runner
//! and the actor application alike. Pure and deterministic: no I/O, no clock, no threads.
//!
//! A plan is a list of faults. Each has a start time `at` (s, simulation time), a [`Target`] (an
//! actor, or the `camera` / `imu` sensor) and a [`FaultKind`] with the data it needs. In TOML:
//!
//! ```toml
//! [[faults]]
//! at = 5.2                  # s, simulation time
//! target = "estimator"      # an actor name, or "camera" / "imu"
//! kind = "panic"
//!
//! [[faults]]
//! at = 6.0
//! target = "vision"
//! kind = "hang"
//! duration = 0.3            # s; active on [at, at + duration)
//!
//! [[faults]]
//! at = 7.0
//! target = "camera"
//! kind = "occlusion"
//! duration = 1.0
//! markers = [0, 2]          # indices into the scenario's marker list
//! ```
//!
//! | kind             | target  | fields                              |
//! |------------------|---------|-------------------------------------|
//! | `panic`          | actor   | none: fires once, at `at`           |
//! | `hang`           | actor   | `duration`                          |
//! | `slow`           | actor   | `duration`, `per_message_s`         |
//! | `drop`           | actor   | `duration`, `probability`           |
//! | `delay`          | actor   | `duration`, `by_s`                  |
//! | `camera-dropout` | camera  | `duration`                          |
//! | `occlusion`      | camera  | `duration`, `markers`               |
//! | `spurious`       | camera  | `duration`, `per_frame`             |
//! | `imu-nan`        | imu     | `duration`                          |
//! | `imu-spike`      | imu     | `duration`, `magnitude`             |
//!
//! Every field is required for its kind and any other field is rejected. A plan that parses is
//! still checked by [`FaultPlan::validate`] (kind against target, finite non-negative times,
//! probabilities in [0, 1], marker indices).
//!
//! Consumers:
//! - [`FaultSchedule`]: the actor faults, indexed per target, queried with
//!   [`FaultSchedule::actor_faults_at`]; panics are marked fired by the caller so each fires once.
//! - [`SensorFaults`]: applies the camera and IMU faults to samples and frames, deterministically
//!   for a seed, and counts what it did ([`SensorFaultStats`]).
//! - [`random_plan`]: seeded random plans for fault-injection campaigns.

use std::fmt;
use std::str::FromStr;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson};
use serde::{Deserialize, Serialize};

use crate::flight::types::{ImuSample, MAX_DETECTIONS, MAX_MARKERS, PixelFrame};

// Occlusion masks are `u8`, one bit per marker.
const _: () = assert!(MAX_MARKERS <= 8);

/// Where a fault is injected: one of the application's actors, or a sensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Target {
    /// The actor that reads the camera and emits pixel frames.
    CameraSource,
    /// The image pipeline: pixel frames to bearings.
    Vision,
    /// The actor that emits IMU samples.
    ImuSource,
    /// The deck estimator.
    Estimator,
    /// Flight phases and tau guidance.
    Guidance,
    /// Trajectory follower and touchdown controller.
    Control,
    /// MAVLink link to the autopilot.
    AutopilotLink,
    /// MAVLink link to the ground station.
    GroundStationLink,
    /// The flight log writer.
    FlightLog,
    /// The simulated world (simulation only).
    World,
    /// The camera as a sensor: dropouts, occlusions, spurious lights.
    Camera,
    /// The IMU as a sensor: NaN samples, spikes.
    Imu,
}

impl Target {
    /// Number of targets.
    pub const COUNT: usize = 12;

    /// Every target, actors first, in declaration order.
    pub const ALL: [Target; Target::COUNT] = [
        Target::CameraSource,
        Target::Vision,
        Target::ImuSource,
        Target::Estimator,
        Target::Guidance,
        Target::Control,
        Target::AutopilotLink,
        Target::GroundStationLink,
        Target::FlightLog,
        Target::World,
        Target::Camera,
        Target::Imu,
    ];

    /// The actor targets: the first ten of [`Target::ALL`].
    pub const ALL_ACTORS: [Target; 10] = {
        let mut a = [Target::World; 10];
        let mut i = 0;
        while i < 10 {
            a[i] = Target::ALL[i];
            i += 1;
        }
        a
    };

    /// The name used in fault plans (kebab-case), which is also the actor's name.
    pub const fn name(self) -> &'static str {
        match self {
            Target::CameraSource => "camera-source",
            Target::Vision => "vision",
            Target::ImuSource => "imu-source",
            Target::Estimator => "estimator",
            Target::Guidance => "guidance",
            Target::Control => "control",
            Target::AutopilotLink => "autopilot-link",
            Target::GroundStationLink => "ground-station-link",
            Target::FlightLog => "flight-log",
            Target::World => "world",
            Target::Camera => "camera",
            Target::Imu => "imu",
        }
    }

    /// An actor, as opposed to a sensor (`camera`, `imu`).
    pub const fn is_actor(self) -> bool {
        !matches!(self, Target::Camera | Target::Imu)
    }

    /// Position in [`Target::ALL`].
    pub const fn index(self) -> usize {
        self as usize
    }
}

impl fmt::Display for Target {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Target {
    type Err = FaultPlanError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Target::ALL
            .into_iter()
            .find(|t| t.name() == s)
            .ok_or_else(|| FaultPlanError::UnknownTarget(s.to_owned()))
    }
}

/// What a fault does, with the data it needs. Lasting faults are active on
/// `[at, at + duration)`; a zero duration is never active.
///
/// Serialised internally tagged by `kind` (kebab-case) with the fields flattened into the
/// [`Fault`] table; unknown fields are rejected here (serde's `deny_unknown_fields` does not
/// work on a struct that flattens an enum, so [`Fault`] relies on this one).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum FaultKind {
    /// The actor panics in its next handler once `at` has passed. Fires exactly once. (A struct
    /// variant so that stray fields are rejected.)
    Panic {},
    /// The actor handles nothing until the window ends; messages queue up.
    Hang {
        /// s.
        duration: f64,
    },
    /// Every message the actor handles costs extra time.
    Slow {
        /// s.
        duration: f64,
        /// Extra processing time per message, s.
        per_message_s: f64,
    },
    /// Messages to the actor are lost at random.
    Drop {
        /// s.
        duration: f64,
        /// Probability that one message is lost, in [0, 1].
        probability: f64,
    },
    /// Messages to the actor are delivered late.
    Delay {
        /// s.
        duration: f64,
        /// Extra delivery delay, s.
        by_s: f64,
    },
    /// Frames captured in the window carry no points.
    CameraDropout {
        /// s.
        duration: f64,
    },
    /// The listed markers are not seen in frames captured in the window.
    Occlusion {
        /// s.
        duration: f64,
        /// Indices into the scenario's marker list, each below `MAX_MARKERS`.
        markers: Vec<usize>,
    },
    /// False lights, uniform over the image, in frames captured in the window.
    Spurious {
        /// s.
        duration: f64,
        /// Mean number of false lights per frame (Poisson).
        per_frame: f64,
    },
    /// IMU samples in the window have a NaN specific force.
    ImuNan {
        /// s.
        duration: f64,
    },
    /// IMU samples in the window get a spike on every axis, with a random sign per axis.
    ImuSpike {
        /// s.
        duration: f64,
        /// Added to each specific-force axis in m/s² and to each gyro axis in rad/s.
        magnitude: f64,
    },
}

impl FaultKind {
    /// The kind's tag in fault plans.
    pub const fn name(&self) -> &'static str {
        match self {
            FaultKind::Panic {} => "panic",
            FaultKind::Hang { .. } => "hang",
            FaultKind::Slow { .. } => "slow",
            FaultKind::Drop { .. } => "drop",
            FaultKind::Delay { .. } => "delay",
            FaultKind::CameraDropout { .. } => "camera-dropout",
            FaultKind::Occlusion { .. } => "occlusion",
            FaultKind::Spurious { .. } => "spurious",
            FaultKind::ImuNan { .. } => "imu-nan",
            FaultKind::ImuSpike { .. } => "imu-spike",
        }
    }

    /// How long the fault lasts, s; `None` for a panic.
    pub const fn duration(&self) -> Option<f64> {
        match self {
            FaultKind::Panic {} => None,
            FaultKind::Hang { duration }
            | FaultKind::Slow { duration, .. }
            | FaultKind::Drop { duration, .. }
            | FaultKind::Delay { duration, .. }
            | FaultKind::CameraDropout { duration }
            | FaultKind::Occlusion { duration, .. }
            | FaultKind::Spurious { duration, .. }
            | FaultKind::ImuNan { duration }
            | FaultKind::ImuSpike { duration, .. } => Some(*duration),
        }
    }

    /// The sensor this kind applies to; `None` for the actor kinds.
    pub const fn sensor(&self) -> Option<Target> {
        match self {
            FaultKind::CameraDropout { .. }
            | FaultKind::Occlusion { .. }
            | FaultKind::Spurious { .. } => Some(Target::Camera),
            FaultKind::ImuNan { .. } | FaultKind::ImuSpike { .. } => Some(Target::Imu),
            _ => None,
        }
    }

    /// An actor kind (panic, hang, slow, drop, delay).
    pub const fn is_actor_kind(&self) -> bool {
        self.sensor().is_none()
    }
}

/// One fault. `deny_unknown_fields` is enforced by the flattened [`FaultKind`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    /// Start, s, simulation time.
    pub at: f64,
    /// The actor or sensor the fault hits.
    pub target: Target,
    /// What happens, with its data (`kind = "..."` and the kind's fields).
    #[serde(flatten)]
    pub kind: FaultKind,
}

impl Fault {
    /// End of the active window, s (`at` for a panic).
    pub fn end(&self) -> f64 {
        self.at + self.kind.duration().unwrap_or(0.0)
    }

    /// Active at `t`: `t ∈ [at, at + duration)`. A panic is never "active"; see
    /// [`FaultSchedule`].
    pub fn is_active(&self, t: f64) -> bool {
        self.kind
            .duration()
            .is_some_and(|d| t >= self.at && t < self.at + d)
    }
}

/// A fault plan: `[[faults]]` tables in TOML.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultPlan {
    /// The faults, in any order; errors name them by their 0-based position here.
    #[serde(default)]
    pub faults: Vec<Fault>,
}

/// A plan or random-plan configuration that does not make sense.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FaultPlanError {
    #[error("faults[{index}].{field} = {value}: {reason}")]
    Value {
        index: usize,
        field: &'static str,
        value: f64,
        reason: &'static str,
    },
    #[error("faults[{index}].target = \"{target}\": kind \"{kind}\" {reason}")]
    Target {
        index: usize,
        kind: &'static str,
        target: Target,
        reason: &'static str,
    },
    #[error("faults[{index}].markers: {reason}")]
    Markers { index: usize, reason: String },
    #[error("random fault config: {field} = {value}: {reason}")]
    Config {
        field: &'static str,
        value: String,
        reason: &'static str,
    },
    #[error(
        "unknown fault target \"{0}\" (expected camera-source, vision, imu-source, estimator, \
         guidance, control, autopilot-link, ground-station-link, flight-log, world, camera or imu)"
    )]
    UnknownTarget(String),
}

impl FaultPlan {
    /// Checks every fault: `at` finite and ≥ 0; sensor kinds only on their sensor
    /// (camera-dropout, occlusion, spurious → `camera`; imu-nan, imu-spike → `imu`), actor kinds
    /// only on actors; durations, `per_message_s`, `by_s`, `per_frame` and `magnitude` finite and
    /// ≥ 0; `probability` in [0, 1]; occlusion markers non-empty and below `MAX_MARKERS`.
    pub fn validate(&self) -> Result<(), FaultPlanError> {
        for (index, f) in self.faults.iter().enumerate() {
            validate_fault(index, f)?;
        }
        Ok(())
    }

    /// Plan with the faults sorted by start time (stable).
    pub fn sorted(mut self) -> Self {
        self.faults.sort_by(|a, b| a.at.total_cmp(&b.at));
        self
    }
}

/// Latest fault start and longest fault, s: the longest flight (`scenario::MAX_DURATION_S`); a
/// hang of 10⁶ s was accepted and never ended.
pub const MAX_FAULT_TIME_S: f64 = super::scenario::MAX_DURATION_S;
/// Slowest `slow` fault, s per message.
pub const MAX_SLOW_PER_MESSAGE_S: f64 = 1.0;

fn at_most(
    index: usize,
    field: &'static str,
    value: f64,
    limit: f64,
    reason: &'static str,
) -> Result<(), FaultPlanError> {
    if value <= limit {
        Ok(())
    } else {
        Err(FaultPlanError::Value {
            index,
            field,
            value,
            reason,
        })
    }
}

fn non_negative(index: usize, field: &'static str, value: f64) -> Result<(), FaultPlanError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(FaultPlanError::Value {
            index,
            field,
            value,
            reason: "must be finite and non-negative",
        })
    }
}

fn validate_fault(index: usize, f: &Fault) -> Result<(), FaultPlanError> {
    non_negative(index, "at", f.at)?;
    let kind = f.kind.name();
    match f.kind.sensor() {
        Some(sensor) if f.target != sensor => {
            return Err(FaultPlanError::Target {
                index,
                kind,
                target: f.target,
                reason: if sensor == Target::Camera {
                    "is a sensor fault: its target must be \"camera\""
                } else {
                    "is a sensor fault: its target must be \"imu\""
                },
            });
        }
        None if !f.target.is_actor() => {
            return Err(FaultPlanError::Target {
                index,
                kind,
                target: f.target,
                reason: "is an actor fault: its target must be an actor, not a sensor",
            });
        }
        _ => {}
    }
    const LONGEST: &str = "must be at most 3600 s (the longest flight)";
    at_most(index, "at", f.at, MAX_FAULT_TIME_S, LONGEST)?;
    if let Some(d) = f.kind.duration() {
        non_negative(index, "duration", d)?;
        at_most(index, "duration", d, MAX_FAULT_TIME_S, LONGEST)?;
    }
    match &f.kind {
        FaultKind::Slow { per_message_s, .. } => {
            non_negative(index, "per_message_s", *per_message_s)?;
            at_most(
                index,
                "per_message_s",
                *per_message_s,
                MAX_SLOW_PER_MESSAGE_S,
                "must be at most 1 s (an actor slower than that is hung: use `hang`)",
            )?;
        }
        FaultKind::Delay { by_s, .. } => {
            non_negative(index, "by_s", *by_s)?;
            at_most(index, "by_s", *by_s, MAX_FAULT_TIME_S, LONGEST)?;
        }
        FaultKind::Spurious { per_frame, .. } => non_negative(index, "per_frame", *per_frame)?,
        FaultKind::ImuSpike { magnitude, .. } => non_negative(index, "magnitude", *magnitude)?,
        FaultKind::Drop { probability, .. } => {
            if !(0.0..=1.0).contains(probability) {
                return Err(FaultPlanError::Value {
                    index,
                    field: "probability",
                    value: *probability,
                    reason: "must be in [0, 1]",
                });
            }
        }
        FaultKind::Occlusion { markers, .. } => {
            if markers.is_empty() {
                return Err(FaultPlanError::Markers {
                    index,
                    reason: "must list at least one marker".into(),
                });
            }
            if let Some(m) = markers.iter().find(|&&m| m >= MAX_MARKERS) {
                return Err(FaultPlanError::Markers {
                    index,
                    reason: format!(
                        "marker {m} is out of range (indices 0..{MAX_MARKERS} into the marker list)"
                    ),
                });
            }
        }
        FaultKind::Panic {}
        | FaultKind::Hang { .. }
        | FaultKind::CameraDropout { .. }
        | FaultKind::ImuNan { .. } => {}
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Actor faults
// ---------------------------------------------------------------------------------------------

/// The actor faults in force for one target at one time.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ActorFaultState {
    /// A panic whose `at` has passed and which has not fired: its index in the plan. The caller
    /// panics the actor and calls [`FaultSchedule::mark_fired`]. The earliest such panic.
    pub panic_due: Option<usize>,
    /// The actor is hung until this time, s (latest end of the active hangs).
    pub hung_until: Option<f64>,
    /// Extra processing time per message, s (largest of the active slow faults).
    pub slow_per_message: Option<f64>,
    /// Probability that a message is lost, `1 − Π(1 − pᵢ)` over the active drop faults; 0 when
    /// none.
    pub drop_probability: f64,
    /// Extra delivery delay, s (largest of the active delay faults).
    pub delay_by: Option<f64>,
}

impl ActorFaultState {
    /// No fault in force.
    pub fn is_nominal(&self) -> bool {
        *self == ActorFaultState::default()
    }
}

/// The plan's faults indexed per target (sorted by start time), with the fired state of the
/// panics. Built once; queries do not allocate. The plan is assumed valid
/// ([`FaultPlan::validate`]); faults with non-finite times are simply never active.
#[derive(Clone, Debug)]
pub struct FaultSchedule {
    faults: Vec<Fault>,
    by_target: [Vec<usize>; Target::COUNT],
    fired: Vec<bool>,
}

impl FaultSchedule {
    pub fn new(plan: &FaultPlan) -> Self {
        let faults = plan.faults.clone();
        let mut by_target: [Vec<usize>; Target::COUNT] = Default::default();
        for (i, f) in faults.iter().enumerate() {
            by_target[f.target.index()].push(i);
        }
        for list in &mut by_target {
            list.sort_by(|&a, &b| faults[a].at.total_cmp(&faults[b].at).then(a.cmp(&b)));
        }
        let fired = vec![false; faults.len()];
        FaultSchedule {
            faults,
            by_target,
            fired,
        }
    }

    /// The plan's faults, indexed as in the plan.
    pub fn faults(&self) -> &[Fault] {
        &self.faults
    }

    /// Indices of the faults on `target`, sorted by start time.
    pub fn faults_for(&self, target: Target) -> &[usize] {
        &self.by_target[target.index()]
    }

    /// The actor faults in force for `target` at `t` (s, simulation time).
    pub fn actor_faults_at(&self, target: Target, t: f64) -> ActorFaultState {
        let mut s = ActorFaultState::default();
        let mut keep = 1.0;
        for &i in &self.by_target[target.index()] {
            let f = &self.faults[i];
            // Sorted by start: nothing further has started.
            if f.at > t {
                break;
            }
            if let FaultKind::Panic {} = f.kind {
                if !self.fired[i] && s.panic_due.is_none() {
                    s.panic_due = Some(i);
                }
                continue;
            }
            if !f.is_active(t) {
                continue;
            }
            match f.kind {
                FaultKind::Hang { .. } => {
                    let end = f.end();
                    s.hung_until = Some(s.hung_until.map_or(end, |u| u.max(end)));
                }
                FaultKind::Slow { per_message_s, .. } => {
                    s.slow_per_message = Some(
                        s.slow_per_message
                            .map_or(per_message_s, |v| v.max(per_message_s)),
                    );
                }
                FaultKind::Drop { probability, .. } => keep *= 1.0 - probability,
                FaultKind::Delay { by_s, .. } => {
                    s.delay_by = Some(s.delay_by.map_or(by_s, |v| v.max(by_s)));
                }
                _ => {}
            }
        }
        s.drop_probability = 1.0 - keep;
        s
    }

    /// Marks the panic at plan index `index` as fired; it is not due again. Out-of-range indices
    /// are ignored.
    pub fn mark_fired(&mut self, index: usize) {
        if let Some(f) = self.fired.get_mut(index) {
            *f = true;
        }
    }

    /// Whether the panic at `index` has fired.
    pub fn is_fired(&self, index: usize) -> bool {
        self.fired.get(index).copied().unwrap_or(false)
    }

    /// Forgets which panics fired (for a new run with the same plan).
    pub fn reset(&mut self) {
        self.fired.fill(false);
    }

    /// The first time strictly after `t` at which the state of `target` may change (a fault
    /// starts or ends), for actors that schedule a timer rather than poll.
    pub fn next_change_after(&self, target: Target, t: f64) -> Option<f64> {
        let mut next: Option<f64> = None;
        for &i in &self.by_target[target.index()] {
            let f = &self.faults[i];
            for e in [f.at, f.end()] {
                if e > t && next.is_none_or(|n| e < n) {
                    next = Some(e);
                }
            }
        }
        next
    }
}

// ---------------------------------------------------------------------------------------------
// Sensor faults
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Debug)]
enum CameraEffect {
    Dropout,
    /// Bit `i` set: marker `i` occluded.
    Occlusion(u8),
    Spurious(Poisson<f64>),
}

#[derive(Clone, Copy, Debug)]
enum ImuEffect {
    Nan,
    Spike(f64),
}

#[derive(Clone, Debug)]
struct Window<E> {
    start: f64,
    end: f64,
    effect: E,
}

impl<E> Window<E> {
    fn active(&self, t: f64) -> bool {
        t >= self.start && t < self.end
    }
}

/// What [`SensorFaults`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct SensorFaultStats {
    /// IMU samples whose specific force was set to NaN.
    pub imu_nan_samples: u64,
    /// IMU samples that got a spike.
    pub imu_spike_samples: u64,
    /// Frames emptied by a camera dropout.
    pub dropout_frames: u64,
    /// Points removed by camera dropouts.
    pub dropout_points: u64,
    /// Frames captured while at least one marker was occluded.
    pub occluded_frames: u64,
    /// False lights added.
    pub spurious_points: u64,
    /// False lights drawn but not added because the frame was full (`MAX_DETECTIONS`).
    pub spurious_truncated: u64,
}

/// The camera and IMU faults of a plan, applied deterministically for a seed.
///
/// The IMU and the camera draw from separate random streams, so the result depends only on the
/// sequence of samples passed to [`apply_imu`](Self::apply_imu) and the sequence of frames passed
/// to [`apply_frame`](Self::apply_frame), not on how the two interleave: the lockstep runner and
/// the actor application get the same corrupted data.
///
/// Occlusion cannot be applied to a captured frame (its points are unlabelled and shuffled), so
/// the camera capture asks [`occluded_mask`](Self::occluded_mask) (or
/// [`occluded_markers`](Self::occluded_markers)) at the capture time and leaves those markers out
/// of the list it projects; the frame then still goes through `apply_frame`, which counts it.
#[derive(Clone, Debug)]
pub struct SensorFaults {
    camera: Vec<Window<CameraEffect>>,
    imu: Vec<Window<ImuEffect>>,
    imu_rng: ChaCha8Rng,
    camera_rng: ChaCha8Rng,
    stats: SensorFaultStats,
}

impl SensorFaults {
    /// The sensor faults of `plan` (actor faults are ignored). The plan is assumed valid
    /// ([`FaultPlan::validate`]); this never panics on an invalid one: windows with non-finite
    /// times are never active and spurious faults with a mean that is not positive and finite add
    /// nothing.
    pub fn new(plan: &FaultPlan, seed: u64) -> Self {
        let mut camera = Vec::new();
        let mut imu = Vec::new();
        for f in &plan.faults {
            let (start, end) = (f.at, f.end());
            let cam = |effect| Window { start, end, effect };
            let imu_w = |effect| Window { start, end, effect };
            match &f.kind {
                FaultKind::CameraDropout { .. } => camera.push(cam(CameraEffect::Dropout)),
                FaultKind::Occlusion { markers, .. } => {
                    let mask = markers
                        .iter()
                        .filter(|&&m| m < MAX_MARKERS)
                        .fold(0u8, |m, &i| m | (1 << i));
                    camera.push(cam(CameraEffect::Occlusion(mask)));
                }
                FaultKind::Spurious { per_frame, .. } => {
                    if let Ok(p) = Poisson::new(*per_frame) {
                        camera.push(cam(CameraEffect::Spurious(p)));
                    }
                }
                FaultKind::ImuNan { .. } => imu.push(imu_w(ImuEffect::Nan)),
                FaultKind::ImuSpike { magnitude, .. } => {
                    imu.push(imu_w(ImuEffect::Spike(*magnitude)))
                }
                FaultKind::Panic {}
                | FaultKind::Hang { .. }
                | FaultKind::Slow { .. }
                | FaultKind::Drop { .. }
                | FaultKind::Delay { .. } => {}
            }
        }
        let mut imu_rng = ChaCha8Rng::seed_from_u64(seed);
        imu_rng.set_stream(1);
        let mut camera_rng = ChaCha8Rng::seed_from_u64(seed);
        camera_rng.set_stream(2);
        SensorFaults {
            camera,
            imu,
            imu_rng,
            camera_rng,
            stats: SensorFaultStats::default(),
        }
    }

    /// No sensor fault in the plan.
    pub fn is_empty(&self) -> bool {
        self.camera.is_empty() && self.imu.is_empty()
    }

    /// What was applied so far.
    pub fn stats(&self) -> &SensorFaultStats {
        &self.stats
    }

    /// Applies the IMU faults active at `s.t`: spikes (each axis of the specific force gets
    /// ±magnitude m/s², each gyro axis ±magnitude rad/s, signs drawn per axis), then NaN (the
    /// specific force becomes NaN, which the estimator must reject).
    pub fn apply_imu(&mut self, s: &mut ImuSample) {
        let t = s.t;
        let mut nan = false;
        let mut spiked = false;
        for w in self.imu.iter().filter(|w| w.active(t)) {
            match w.effect {
                ImuEffect::Nan => nan = true,
                ImuEffect::Spike(m) => {
                    spiked = true;
                    for i in 0..3 {
                        s.specific_force[i] += random_sign(&mut self.imu_rng) * m;
                    }
                    for i in 0..3 {
                        s.gyro[i] += random_sign(&mut self.imu_rng) * m;
                    }
                }
            }
        }
        if spiked {
            self.stats.imu_spike_samples += 1;
        }
        if nan {
            s.specific_force.fill(f64::NAN);
            self.stats.imu_nan_samples += 1;
        }
    }

    /// Markers occluded at `t` (bit `i`: marker `i` of the scenario's marker list). The camera
    /// capture leaves them out before projecting.
    pub fn occluded_mask(&self, t: f64) -> u8 {
        self.camera
            .iter()
            .filter(|w| w.active(t))
            .fold(0, |m, w| match w.effect {
                CameraEffect::Occlusion(o) => m | o,
                _ => m,
            })
    }

    /// The indices of the markers occluded at `t`, ascending; see
    /// [`occluded_mask`](Self::occluded_mask).
    pub fn occluded_markers(&self, t: f64) -> impl Iterator<Item = usize> + use<> {
        let mask = self.occluded_mask(t);
        (0..MAX_MARKERS).filter(move |i| mask & (1 << i) != 0)
    }

    /// Whether a camera dropout is active at `t`.
    pub fn camera_dropout_at(&self, t: f64) -> bool {
        self.camera
            .iter()
            .any(|w| w.active(t) && matches!(w.effect, CameraEffect::Dropout))
    }

    /// Applies the camera faults active at `t_capture` (normally `frame.t_capture`) to a frame of
    /// an image `image_size = (width, height)` px: a dropout empties the frame (and no spurious
    /// light is added); otherwise each active spurious fault adds a Poisson number of lights,
    /// uniform over the image, each at a random position in the point list, never past
    /// `MAX_DETECTIONS` (the excess is counted in `spurious_truncated`). Frames captured during
    /// an occlusion are counted; the occlusion itself is applied at capture, see
    /// [`occluded_mask`](Self::occluded_mask).
    pub fn apply_frame(&mut self, t_capture: f64, frame: &mut PixelFrame, image_size: (u32, u32)) {
        if self.occluded_mask(t_capture) != 0 {
            self.stats.occluded_frames += 1;
        }
        if self.camera_dropout_at(t_capture) {
            self.stats.dropout_frames += 1;
            self.stats.dropout_points += frame.points.len() as u64;
            frame.points.clear();
            return;
        }
        let w = (image_size.0 as f64 - 1.0).max(0.0);
        let h = (image_size.1 as f64 - 1.0).max(0.0);
        for win in self.camera.iter().filter(|win| win.active(t_capture)) {
            let CameraEffect::Spurious(poisson) = &win.effect else {
                continue;
            };
            // Saturating float-to-int conversion.
            let count = poisson.sample(&mut self.camera_rng) as u64;
            for k in 0..count {
                if frame.points.is_full() {
                    self.stats.spurious_truncated += count - k;
                    break;
                }
                let p = [
                    self.camera_rng.random::<f64>() * w,
                    self.camera_rng.random::<f64>() * h,
                ];
                frame.points.push(p);
                let last = frame.points.len() - 1;
                let j = self.camera_rng.random_range(0..=last);
                frame.points.swap(j, last);
                self.stats.spurious_points += 1;
            }
        }
        debug_assert!(frame.points.len() <= MAX_DETECTIONS);
    }
}

fn random_sign(rng: &mut ChaCha8Rng) -> f64 {
    if rng.random::<bool>() { 1.0 } else { -1.0 }
}

// ---------------------------------------------------------------------------------------------
// Random plans
// ---------------------------------------------------------------------------------------------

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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn every_kind() -> FaultPlan {
        let f = |at, target, kind| Fault { at, target, kind };
        FaultPlan {
            faults: vec![
                f(5.2, Target::Estimator, FaultKind::Panic {}),
                f(5.0, Target::Vision, FaultKind::Hang { duration: 0.3 }),
                f(
                    6.0,
                    Target::Control,
                    FaultKind::Slow {
                        duration: 1.0,
                        per_message_s: 0.01,
                    },
                ),
                f(
                    6.5,
                    Target::AutopilotLink,
                    FaultKind::Drop {
                        duration: 0.5,
                        probability: 0.25,
                    },
                ),
                f(
                    7.0,
                    Target::GroundStationLink,
                    FaultKind::Delay {
                        duration: 1.5,
                        by_s: 0.05,
                    },
                ),
                f(
                    7.5,
                    Target::Camera,
                    FaultKind::CameraDropout { duration: 0.4 },
                ),
                f(
                    8.0,
                    Target::Camera,
                    FaultKind::Occlusion {
                        duration: 1.0,
                        markers: vec![0, 2],
                    },
                ),
                f(
                    8.5,
                    Target::Camera,
                    FaultKind::Spurious {
                        duration: 0.5,
                        per_frame: 2.0,
                    },
                ),
                f(9.0, Target::Imu, FaultKind::ImuNan { duration: 0.02 }),
                f(
                    9.5,
                    Target::Imu,
                    FaultKind::ImuSpike {
                        duration: 0.1,
                        magnitude: 4.0,
                    },
                ),
            ],
        }
    }

    fn sample(t: f64) -> ImuSample {
        ImuSample {
            t,
            specific_force: Vector3::new(0.1, -0.2, -9.81),
            gyro: Vector3::new(0.01, 0.02, -0.03),
            attitude: UnitQuaternion::identity(),
        }
    }

    fn frame(t: f64, n: usize) -> PixelFrame {
        let mut f = PixelFrame {
            t_capture: t,
            seq: 0,
            ..PixelFrame::default()
        };
        for i in 0..n {
            f.points.push([10.0 + i as f64, 20.0]);
        }
        f
    }

    #[test]
    fn toml_round_trip_of_every_kind() {
        let plan = every_kind();
        plan.validate().unwrap();
        let text = toml::to_string(&plan).unwrap();
        let back: FaultPlan = toml::from_str(&text).unwrap();
        assert_eq!(back, plan);
        // Every kind's tag is in the text.
        for f in &plan.faults {
            assert!(
                text.contains(&format!("kind = \"{}\"", f.kind.name())),
                "{text}"
            );
        }
    }

    #[test]
    fn documented_shape_parses() {
        let text = r#"
            [[faults]]
            at = 5
            target = "estimator"
            kind = "panic"

            [[faults]]
            at = 6.0
            target = "ground-station-link"
            kind = "drop"
            duration = 1
            probability = 0.5

            [[faults]]
            at = 7.0
            target = "camera"
            kind = "occlusion"
            duration = 1.0
            markers = [0, 2]
        "#;
        let plan: FaultPlan = toml::from_str(text).unwrap();
        plan.validate().unwrap();
        assert_eq!(plan.faults[0].at, 5.0);
        assert_eq!(plan.faults[0].kind, FaultKind::Panic {});
        assert_eq!(plan.faults[1].target, Target::GroundStationLink);
        assert_eq!(
            plan.faults[1].kind,
            FaultKind::Drop {
                duration: 1.0,
                probability: 0.5
            }
        );
        assert_eq!(
            plan.faults[2].kind,
            FaultKind::Occlusion {
                duration: 1.0,
                markers: vec![0, 2]
            }
        );
        let empty: FaultPlan = toml::from_str("").unwrap();
        assert!(empty.faults.is_empty());
    }

    #[test]
    fn unknown_fields_are_rejected() {
        let base = "[[faults]]\nat = 1.0\ntarget = \"vision\"\nkind = \"hang\"\nduration = 0.1\n";
        toml::from_str::<FaultPlan>(base).unwrap();
        for extra in [
            "colour = 3\n",
            // A field of another kind.
            "probability = 0.5\n",
        ] {
            let e = toml::from_str::<FaultPlan>(&format!("{base}{extra}")).unwrap_err();
            assert!(e.to_string().contains("unknown field"), "{e}");
        }
        // A panic takes no duration.
        let e = toml::from_str::<FaultPlan>(
            "[[faults]]\nat = 1.0\ntarget = \"vision\"\nkind = \"panic\"\nduration = 0.1\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("unknown field `duration`"), "{e}");
        // Top level.
        let e = toml::from_str::<FaultPlan>("fault = []\n").unwrap_err();
        assert!(e.to_string().contains("unknown field `fault`"), "{e}");
        // Unknown kind and target, missing field.
        for bad in [
            "[[faults]]\nat = 1.0\ntarget = \"vision\"\nkind = \"explode\"\n",
            "[[faults]]\nat = 1.0\ntarget = \"radar\"\nkind = \"panic\"\n",
            "[[faults]]\nat = 1.0\ntarget = \"vision\"\nkind = \"hang\"\n",
        ] {
            assert!(toml::from_str::<FaultPlan>(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn validation_errors_name_the_fault_and_field() {
        let mut plan = every_kind();
        // An actor kind on a sensor target.
        plan.faults[3].target = Target::Imu;
        let e = plan.validate().unwrap_err();
        assert!(matches!(
            e,
            FaultPlanError::Target {
                index: 3,
                kind: "drop",
                target: Target::Imu,
                ..
            }
        ));
        assert!(e.to_string().starts_with("faults[3].target"), "{e}");

        // A sensor kind on the wrong sensor and on an actor.
        let mut plan = every_kind();
        plan.faults[8].target = Target::Camera;
        assert!(matches!(
            plan.validate(),
            Err(FaultPlanError::Target { index: 8, .. })
        ));
        plan.faults[8].target = Target::ImuSource;
        assert!(matches!(
            plan.validate(),
            Err(FaultPlanError::Target { index: 8, .. })
        ));

        // A negative duration.
        let mut plan = every_kind();
        plan.faults[1].kind = FaultKind::Hang { duration: -0.1 };
        let e = plan.validate().unwrap_err();
        assert!(matches!(
            e,
            FaultPlanError::Value {
                index: 1,
                field: "duration",
                ..
            }
        ));
        assert!(e.to_string().contains("faults[1].duration = -0.1"), "{e}");

        let cases: [(usize, FaultKind, &str); 4] = [
            (
                3,
                FaultKind::Drop {
                    duration: 1.0,
                    probability: 1.5,
                },
                "probability",
            ),
            (
                7,
                FaultKind::Spurious {
                    duration: 1.0,
                    per_frame: f64::NAN,
                },
                "per_frame",
            ),
            (
                4,
                FaultKind::Delay {
                    duration: f64::INFINITY,
                    by_s: 0.1,
                },
                "duration",
            ),
            (
                9,
                FaultKind::ImuSpike {
                    duration: 0.1,
                    magnitude: -1.0,
                },
                "magnitude",
            ),
        ];
        for (i, kind, field) in cases {
            let mut plan = every_kind();
            plan.faults[i].kind = kind;
            match plan.validate() {
                Err(FaultPlanError::Value {
                    index, field: f, ..
                }) => {
                    assert_eq!((index, f), (i, field))
                }
                other => panic!("{other:?}"),
            }
        }

        // Start time.
        let mut plan = every_kind();
        plan.faults[0].at = -1.0;
        assert!(matches!(
            plan.validate(),
            Err(FaultPlanError::Value {
                index: 0,
                field: "at",
                ..
            })
        ));
        plan.faults[0].at = f64::NAN;
        assert!(plan.validate().is_err());

        // Markers.
        for markers in [vec![], vec![1, MAX_MARKERS]] {
            let mut plan = every_kind();
            plan.faults[6].kind = FaultKind::Occlusion {
                duration: 1.0,
                markers,
            };
            assert!(matches!(
                plan.validate(),
                Err(FaultPlanError::Markers { index: 6, .. })
            ));
        }
    }

    #[test]
    fn targets() {
        assert_eq!(Target::ALL.len(), Target::COUNT);
        for (i, t) in Target::ALL.into_iter().enumerate() {
            assert_eq!(t.index(), i);
            assert_eq!(t.name().parse::<Target>().unwrap(), t);
            // serde and name() agree.
            let v: toml::Value = toml::Value::try_from(t).unwrap();
            assert_eq!(v.as_str(), Some(t.name()));
            assert_eq!(t.is_actor(), Target::ALL_ACTORS.contains(&t));
        }
        assert!(!Target::Camera.is_actor() && !Target::Imu.is_actor());
        assert!(Target::World.is_actor());
        assert!(matches!(
            "radar".parse::<Target>(),
            Err(FaultPlanError::UnknownTarget(_))
        ));
    }

    #[test]
    fn panic_fires_once() {
        let plan = FaultPlan {
            faults: vec![
                Fault {
                    at: 2.0,
                    target: Target::Estimator,
                    kind: FaultKind::Panic {},
                },
                Fault {
                    at: 1.0,
                    target: Target::Estimator,
                    kind: FaultKind::Panic {},
                },
                Fault {
                    at: 0.5,
                    target: Target::Guidance,
                    kind: FaultKind::Panic {},
                },
            ],
        };
        let mut s = FaultSchedule::new(&plan);
        assert_eq!(s.faults_for(Target::Estimator), &[1, 0]);
        assert_eq!(s.actor_faults_at(Target::Estimator, 0.99).panic_due, None);
        // The earliest first, and again until marked.
        assert_eq!(s.actor_faults_at(Target::Estimator, 1.0).panic_due, Some(1));
        assert_eq!(s.actor_faults_at(Target::Estimator, 3.0).panic_due, Some(1));
        s.mark_fired(1);
        assert!(s.is_fired(1));
        assert_eq!(s.actor_faults_at(Target::Estimator, 1.5).panic_due, None);
        assert_eq!(s.actor_faults_at(Target::Estimator, 2.5).panic_due, Some(0));
        s.mark_fired(0);
        assert_eq!(s.actor_faults_at(Target::Estimator, 100.0).panic_due, None);
        // Other targets are independent.
        assert_eq!(s.actor_faults_at(Target::Guidance, 1.0).panic_due, Some(2));
        assert!(s.actor_faults_at(Target::Control, 1.0).is_nominal());
        s.mark_fired(99);
        s.reset();
        assert_eq!(s.actor_faults_at(Target::Estimator, 3.0).panic_due, Some(1));
    }

    #[test]
    fn lasting_actor_faults_are_active_on_their_window() {
        let f = |at, kind| Fault {
            at,
            target: Target::Vision,
            kind,
        };
        let plan = FaultPlan {
            faults: vec![
                f(1.0, FaultKind::Hang { duration: 0.3 }),
                f(1.2, FaultKind::Hang { duration: 0.3 }),
                f(
                    2.0,
                    FaultKind::Slow {
                        duration: 1.0,
                        per_message_s: 0.01,
                    },
                ),
                f(
                    2.5,
                    FaultKind::Slow {
                        duration: 1.0,
                        per_message_s: 0.02,
                    },
                ),
                f(
                    4.0,
                    FaultKind::Drop {
                        duration: 1.0,
                        probability: 0.5,
                    },
                ),
                f(
                    4.5,
                    FaultKind::Drop {
                        duration: 1.0,
                        probability: 0.5,
                    },
                ),
                f(
                    6.0,
                    FaultKind::Delay {
                        duration: 1.0,
                        by_s: 0.1,
                    },
                ),
                f(8.0, FaultKind::Hang { duration: 0.0 }),
            ],
        };
        plan.validate().unwrap();
        let s = FaultSchedule::new(&plan);
        let at = |t| s.actor_faults_at(Target::Vision, t);
        assert!(at(0.999).is_nominal());
        assert_eq!(at(1.0).hung_until, Some(1.3));
        assert_eq!(at(1.25).hung_until, Some(1.5));
        assert_eq!(at(1.4).hung_until, Some(1.5));
        assert_eq!(at(1.5).hung_until, None);
        assert_eq!(at(2.2).slow_per_message, Some(0.01));
        assert_eq!(at(2.7).slow_per_message, Some(0.02));
        assert_eq!(at(3.2).slow_per_message, Some(0.02));
        assert_eq!(at(3.5).slow_per_message, None);
        assert_eq!(at(4.2).drop_probability, 0.5);
        assert_eq!(at(4.7).drop_probability, 0.75);
        assert_eq!(at(5.2).drop_probability, 0.5);
        assert_eq!(at(5.6).drop_probability, 0.0);
        assert_eq!(at(6.0).delay_by, Some(0.1));
        assert_eq!(at(7.0).delay_by, None);
        assert!(at(8.0).is_nominal());
        // Other targets see nothing.
        assert!(s.actor_faults_at(Target::Control, 1.1).is_nominal());
        // Change points.
        assert_eq!(s.next_change_after(Target::Vision, 0.0), Some(1.0));
        assert_eq!(s.next_change_after(Target::Vision, 1.0), Some(1.2));
        assert_eq!(s.next_change_after(Target::Vision, 8.0), None);
        assert_eq!(s.next_change_after(Target::Control, 0.0), None);
    }

    #[test]
    fn imu_nan_and_spike() {
        let plan = every_kind();
        let mut sf = SensorFaults::new(&plan, 7);
        // Outside every window: untouched.
        let mut s = sample(1.0);
        sf.apply_imu(&mut s);
        assert_eq!(s, sample(1.0));
        // NaN window [9.0, 9.02).
        let mut s = sample(9.01);
        sf.apply_imu(&mut s);
        assert!(s.specific_force.iter().all(|v| v.is_nan()));
        assert!(!s.is_finite());
        assert_eq!(s.gyro, sample(9.01).gyro);
        let mut s = sample(9.02);
        sf.apply_imu(&mut s);
        assert!(s.is_finite());
        // Spike window [9.5, 9.6): ±4 on every axis.
        let mut signs = [0i32; 2];
        for k in 0..20 {
            let t = 9.5 + 0.004 * k as f64;
            let clean = sample(t);
            let mut s = clean;
            sf.apply_imu(&mut s);
            for i in 0..3 {
                for d in [
                    s.specific_force[i] - clean.specific_force[i],
                    s.gyro[i] - clean.gyro[i],
                ] {
                    assert!((d.abs() - 4.0).abs() < 1e-12, "{d}");
                    signs[usize::from(d > 0.0)] += 1;
                }
            }
            assert_eq!(s.attitude, clean.attitude);
        }
        // Both signs occur.
        assert!(signs[0] > 20 && signs[1] > 20, "{signs:?}");
        let st = sf.stats();
        assert_eq!(st.imu_nan_samples, 1);
        assert_eq!(st.imu_spike_samples, 20);
    }

    #[test]
    fn dropout_occlusion_and_spurious() {
        let plan = every_kind();
        let mut sf = SensorFaults::new(&plan, 3);
        let size = (640, 480);
        // Nominal frame untouched.
        let mut f = frame(1.0, 4);
        sf.apply_frame(1.0, &mut f, size);
        assert_eq!(f, frame(1.0, 4));
        // Dropout [7.5, 7.9): empty.
        assert!(sf.camera_dropout_at(7.6));
        let mut f = frame(7.6, 4);
        sf.apply_frame(7.6, &mut f, size);
        assert!(f.points.is_empty());
        assert_eq!(sf.stats().dropout_frames, 1);
        assert_eq!(sf.stats().dropout_points, 4);
        // Occlusion [8.0, 9.0) of markers 0 and 2.
        assert_eq!(sf.occluded_mask(7.99), 0);
        assert_eq!(sf.occluded_mask(8.0), 0b101);
        assert_eq!(sf.occluded_markers(8.5).collect::<Vec<_>>(), vec![0, 2]);
        assert_eq!(sf.occluded_markers(9.0).count(), 0);
        let mut f = frame(8.2, 2);
        sf.apply_frame(8.2, &mut f, size);
        assert_eq!(f, frame(8.2, 2));
        assert_eq!(sf.stats().occluded_frames, 1);
        // Spurious [8.5, 9.0), mean 2 per frame: inside the image, Poisson mean.
        let frames = 2000;
        let mut added = 0;
        for k in 0..frames {
            let t = 8.5 + 0.4 * k as f64 / frames as f64;
            let mut f = frame(t, 3);
            sf.apply_frame(t, &mut f, size);
            assert!(f.points.len() >= 3);
            added += f.points.len() - 3;
            for p in &f.points {
                assert!(p[0] >= 0.0 && p[0] <= 639.0 && p[1] >= 0.0 && p[1] <= 479.0);
            }
            // The original points are all still there.
            for p in &frame(t, 3).points {
                assert!(f.points.contains(p));
            }
        }
        let mean = added as f64 / frames as f64;
        assert!((mean - 2.0).abs() < 0.15, "{mean}");
        assert_eq!(sf.stats().spurious_points, added as u64);
        assert_eq!(sf.stats().spurious_truncated, 0);
    }

    #[test]
    fn spurious_never_exceeds_capacity() {
        let plan = FaultPlan {
            faults: vec![Fault {
                at: 0.0,
                target: Target::Camera,
                kind: FaultKind::Spurious {
                    duration: 10.0,
                    per_frame: 50.0,
                },
            }],
        };
        plan.validate().unwrap();
        let mut sf = SensorFaults::new(&plan, 1);
        for (k, n) in [0, 5, MAX_DETECTIONS - 1, MAX_DETECTIONS]
            .into_iter()
            .enumerate()
        {
            let mut f = frame(k as f64, n);
            sf.apply_frame(k as f64, &mut f, (64, 48));
            assert_eq!(f.points.len(), MAX_DETECTIONS);
        }
        let st = sf.stats();
        assert!(st.spurious_truncated > 0);
        assert_eq!(
            st.spurious_points,
            (MAX_DETECTIONS * 4 - (5 + MAX_DETECTIONS - 1 + MAX_DETECTIONS)) as u64
        );
    }

    #[test]
    fn sensor_faults_are_deterministic_per_seed_and_stream() {
        let plan = every_kind();
        let run = |seed, interleave: bool| {
            let mut sf = SensorFaults::new(&plan, seed);
            let mut out = Vec::new();
            for k in 0..200 {
                let t = 8.5 + 0.005 * k as f64;
                if interleave {
                    let mut s = sample(t + 1.0);
                    sf.apply_imu(&mut s);
                }
                let mut f = frame(t, 3);
                sf.apply_frame(t, &mut f, (640, 480));
                out.push(f);
            }
            out
        };
        assert_eq!(run(5, false), run(5, false));
        // IMU calls do not shift the camera's random stream.
        assert_eq!(run(5, false), run(5, true));
        assert_ne!(run(5, false), run(6, false));
    }

    #[test]
    fn random_plans_are_valid_and_deterministic() {
        let cfg = RandomFaultConfig::default();
        cfg.validate().unwrap();
        let mut kinds = std::collections::BTreeMap::<&str, usize>::new();
        for seed in 0..2000 {
            let plan = random_plan(seed, &cfg);
            plan.validate().unwrap();
            assert_eq!(plan, random_plan(seed, &cfg));
            assert!((1..=3).contains(&plan.faults.len()));
            for f in &plan.faults {
                assert!((4.0..=10.0).contains(&f.at));
                assert!(f.target != Target::World);
                *kinds.entry(f.kind.name()).or_default() += 1;
                match f.kind {
                    FaultKind::Hang { duration } => assert!(duration <= 0.3),
                    FaultKind::CameraDropout { duration } => assert!(duration <= 0.5),
                    _ => {}
                }
            }
            assert!(plan.faults.windows(2).all(|w| w[0].at <= w[1].at));
        }
        assert_ne!(random_plan(1, &cfg), random_plan(2, &cfg));
        // Every kind occurs, panics most.
        assert_eq!(kinds.len(), 10, "{kinds:?}");
        let panics = kinds["panic"];
        assert!(kinds.values().all(|&n| n <= panics), "{kinds:?}");
        // Plans survive a TOML round trip.
        let plan = random_plan(42, &cfg);
        let back: FaultPlan = toml::from_str(&toml::to_string(&plan).unwrap()).unwrap();
        assert_eq!(back, plan);
    }

    #[test]
    fn random_plan_respects_the_config() {
        let actors_only = RandomFaultConfig {
            include_sensor_faults: false,
            actor_targets: vec![Target::Estimator],
            min_faults: 3,
            ..RandomFaultConfig::default()
        };
        actors_only.validate().unwrap();
        for seed in 0..200 {
            let plan = random_plan(seed, &actors_only);
            assert_eq!(plan.faults.len(), 3);
            assert!(plan.faults.iter().all(|f| f.target == Target::Estimator));
        }
        let sensors_only = RandomFaultConfig {
            actor_targets: vec![],
            ..RandomFaultConfig::default()
        };
        for seed in 0..200 {
            let plan = random_plan(seed, &sensors_only);
            plan.validate().unwrap();
            assert!(plan.faults.iter().all(|f| !f.target.is_actor()));
            for f in &plan.faults {
                if let FaultKind::Occlusion { markers, .. } = &f.kind {
                    assert!(!markers.is_empty() && markers.len() < 4);
                    assert!(markers.iter().all(|&m| m < 4));
                }
            }
        }
        let nothing = RandomFaultConfig {
            actor_targets: vec![],
            include_sensor_faults: false,
            ..RandomFaultConfig::default()
        };
        assert!(random_plan(1, &nothing).faults.is_empty());
        // Bad configs are reported, and random_plan does not panic on them.
        let bad = [
            RandomFaultConfig {
                window: [10.0, 4.0],
                ..RandomFaultConfig::default()
            },
            RandomFaultConfig {
                min_faults: 4,
                ..RandomFaultConfig::default()
            },
            RandomFaultConfig {
                hang_max_s: f64::NAN,
                ..RandomFaultConfig::default()
            },
            RandomFaultConfig {
                actor_targets: vec![Target::Camera],
                ..RandomFaultConfig::default()
            },
            RandomFaultConfig {
                marker_count: 0,
                ..RandomFaultConfig::default()
            },
        ];
        for cfg in bad {
            assert!(
                matches!(cfg.validate(), Err(FaultPlanError::Config { .. })),
                "{cfg:?}"
            );
            for seed in 0..20 {
                let _ = random_plan(seed, &cfg);
            }
        }
    }

    #[test]
    fn random_config_from_toml() {
        let cfg: RandomFaultConfig =
            toml::from_str("window = [2.0, 6.0]\nmax_faults = 1\nactor_targets = [\"vision\"]\n")
                .unwrap();
        assert_eq!(cfg.window, [2.0, 6.0]);
        assert_eq!(cfg.actor_targets, vec![Target::Vision]);
        assert_eq!(cfg.hang_max_s, 0.3);
        assert!(toml::from_str::<RandomFaultConfig>("hang_max = 1.0\n").is_err());
    }
}
