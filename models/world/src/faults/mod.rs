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
//! - the actors, through the command line's schedule of a plan (`deckland::simulated::schedule`);
//! - [`SensorFaults`]: applies the camera and IMU faults to samples and frames, deterministically
//!   for a seed, and counts what it did ([`SensorFaultStats`]).
//! - [`random_plan`]: seeded random plans for fault-injection campaigns.

mod plan;
mod random;
mod sensor;

pub use plan::*;
pub use random::*;
pub use sensor::*;

#[cfg(test)]
mod tests;
