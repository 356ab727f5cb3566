//! The fault plan: its faults (target, kind, start), their TOML form and the plan's validation.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use deckland_flight::types::MAX_MARKERS;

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
    /// the actors' schedule of a plan (a panic fires once, when due).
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
pub const MAX_FAULT_TIME_S: f64 = crate::scenario::MAX_DURATION_S;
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
