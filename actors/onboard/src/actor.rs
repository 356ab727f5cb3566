//! Who is who in the actor application: one enum names every actor, for supervision, restart
//! policies, counters and fault injection.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// An actor of the application. The discriminants are part of the fault gate's seed (so that a
/// plan and seed give the same drops); append, do not reorder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActorId {
    /// Reads the camera and emits pixel frames.
    CameraSource,
    /// The image pipeline: pixel frames to bearings.
    Vision,
    /// Emits IMU samples.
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
    /// The simulated world, in simulation: the sensors' and the autopilot's side.
    World,
}

impl ActorId {
    /// Every actor: the world, then the supervised flight actors in their start order
    /// (consumers before producers; rest-for-one restarts the later ones).
    pub const START_ORDER: [ActorId; 10] = [
        ActorId::World,
        ActorId::FlightLog,
        ActorId::AutopilotLink,
        ActorId::Control,
        ActorId::Guidance,
        ActorId::Estimator,
        ActorId::Vision,
        ActorId::CameraSource,
        ActorId::ImuSource,
        ActorId::GroundStationLink,
    ];

    /// The supervised flight actors, in start order (the world is not one).
    pub const SUPERVISED: [ActorId; 9] = {
        let mut a = [ActorId::World; 9];
        let mut i = 0;
        while i < 9 {
            a[i] = ActorId::START_ORDER[i + 1];
            i += 1;
        }
        a
    };

    /// The actor's name (kebab-case): in logs, counters, restart policies and fault plans.
    pub const fn name(self) -> &'static str {
        match self {
            ActorId::CameraSource => "camera-source",
            ActorId::Vision => "vision",
            ActorId::ImuSource => "imu-source",
            ActorId::Estimator => "estimator",
            ActorId::Guidance => "guidance",
            ActorId::Control => "control",
            ActorId::AutopilotLink => "autopilot-link",
            ActorId::GroundStationLink => "ground-station-link",
            ActorId::FlightLog => "flight-log",
            ActorId::World => "world",
        }
    }
}

impl fmt::Display for ActorId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is no actor's.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("unknown actor '{0}' (actors: {names})", names = ActorId::START_ORDER.map(ActorId::name).join(", "))]
pub struct UnknownActor(pub String);

impl FromStr for ActorId {
    type Err = UnknownActor;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        ActorId::START_ORDER
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| UnknownActor(s.to_owned()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Why: names are the actors' identity in config files and logs; each must parse back to
    /// its actor, and the serde name must be the same name.
    #[test]
    fn every_actor_name_parses_back_and_serializes_the_same() {
        for a in ActorId::START_ORDER {
            assert_eq!(a.name().parse::<ActorId>(), Ok(a));
            assert_eq!(serde_json::to_value(a).unwrap(), a.name());
        }
        assert!("camera".parse::<ActorId>().is_err());
        assert_eq!(ActorId::SUPERVISED.len() + 1, ActorId::START_ORDER.len());
        assert!(!ActorId::SUPERVISED.contains(&ActorId::World));
    }
}
