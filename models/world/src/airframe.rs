//! The vehicle as every runner of the world steps it: the airframe with its autopilot, the wind
//! and the IMU that integrates between samples, the barometer, where the autopilot holds without
//! offboard commands, and the camera's schedule and latency. [`super::world_sim::WorldSim`]
//! (lockstep and actors) and the vehicle FMU step the same [`Airframe`].

use std::collections::VecDeque;

use nalgebra::Vector3;

use deckland_flight::types::{Command, CommandMode};

use super::baro::Baro;
use super::imu::Imu;
use super::scenario::Scenario;
use super::truth::stream_seed;
use super::vehicle::{AutopilotInput, Vehicle, VehicleState, Wind};

/// The airframe, the air it flies in and the sensors that ride on it.
#[derive(Clone, Debug)]
pub struct Airframe {
    pub vehicle: Vehicle,
    pub wind: Wind,
    pub imu: Imu,
    pub baro: Baro,
    /// Where the pilot (or the autopilot's own position hold) keeps the vehicle when there is
    /// no offboard command: `hold_origin` at time 0, moving at `hold_velocity`.
    hold_origin: Vector3<f64>,
    hold_velocity: Vector3<f64>,
    hold_yaw: f64,
}

impl Airframe {
    /// Starts at `initial`, holding there (moving on at its velocity) with heading `hold_yaw`;
    /// the random streams of the wind, the IMU and the barometer are the run's `seed`'s.
    pub fn new(sc: &Scenario, seed: u64, initial: VehicleState, hold_yaw: f64) -> Self {
        Airframe {
            vehicle: Vehicle::new(sc.vehicle.clone(), initial),
            wind: Wind::new(&sc.wind, stream_seed(seed, 3)),
            imu: Imu::new(sc.imu.clone(), stream_seed(seed, 4))
                .with_gyro_vibration(sc.vehicle.gyro_vibration),
            baro: Baro::new(sc.baro.clone(), stream_seed(seed, 10)),
            hold_origin: initial.position,
            hold_velocity: initial.velocity,
            hold_yaw,
        }
    }

    /// The autopilot input for a flight command at `t`.
    pub fn autopilot_input(&self, t: f64, c: &Command) -> AutopilotInput {
        match c.mode {
            CommandMode::Attitude => AutopilotInput::Attitude {
                thrust: c.thrust,
                roll: c.roll,
                pitch: c.pitch,
                yaw: c.yaw,
            },
            CommandMode::Hold => AutopilotInput::Hold {
                position: self.hold_origin + self.hold_velocity * t,
                velocity: self.hold_velocity,
                yaw: self.hold_yaw,
            },
            CommandMode::Idle => AutopilotInput::Idle,
        }
    }

    /// One physics step of `dt`: the gust, the airframe under `input`, and the IMU's
    /// integration of what the airframe felt.
    pub fn substep(&mut self, dt: f64, input: &AutopilotInput) {
        let wind = self.wind.step(dt);
        self.vehicle.step(dt, input, &wind);
        let v = &self.vehicle;
        self.imu.accumulate(dt, v.state(), &v.acceleration());
    }
}

/// When the camera captures: every `period` from the first capture.
#[derive(Clone, Copy, Debug)]
pub struct CameraClock {
    period: f64,
    next: f64,
}

impl CameraClock {
    /// Capturing at `rate_hz` from `t0` on.
    pub fn new(rate_hz: f64, t0: f64) -> Self {
        CameraClock {
            period: 1.0 / rate_hz,
            next: t0,
        }
    }

    /// Whether a frame is captured at `t` (at most one per call; the schedule moves on).
    pub fn capture_at(&mut self, t: f64) -> bool {
        if t + 1e-12 >= self.next {
            self.next += self.period;
            true
        } else {
            false
        }
    }
}

/// Frames on their way from the camera to the flight side, each delivered once its latency has
/// run out, in capture order.
#[derive(Clone, Debug)]
pub struct LatencyQueue<F> {
    latency: f64,
    in_flight: VecDeque<(f64, F)>,
}

impl<F> LatencyQueue<F> {
    pub fn new(latency: f64) -> Self {
        LatencyQueue {
            latency,
            in_flight: VecDeque::new(),
        }
    }

    /// A frame captured at `t`.
    pub fn push(&mut self, t: f64, frame: F) {
        self.in_flight.push_back((t + self.latency, frame));
    }

    /// The oldest frame due by `deadline`, if any.
    pub fn pop_due(&mut self, deadline: f64) -> Option<F> {
        if self.in_flight.front()?.0 <= deadline {
            self.in_flight.pop_front().map(|(_, f)| f)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Why: the world and the vehicle FMU deliver frames through this queue, and a frame
    /// delivered early (before its latency) or out of order would reach the estimator in a way no
    /// camera can. What: frames come out in capture order, each only once its latency has run
    /// out, none twice.
    #[test]
    fn frames_come_out_in_order_once_their_latency_has_run_out() {
        let mut q = LatencyQueue::new(0.03);
        q.push(0.0, 'a');
        q.push(0.01, 'b');
        assert_eq!(q.pop_due(0.029), None);
        assert_eq!(q.pop_due(0.035), Some('a'));
        assert_eq!(q.pop_due(0.035), None);
        assert_eq!(q.pop_due(1.0), Some('b'));
        assert_eq!(q.pop_due(1.0), None);
    }

    /// Why: a camera that captured at the IMU's physics steps instead of its own rate would
    /// feed the estimator more (or fewer) frames than the scenario says. What: stepped at 1 kHz
    /// for 10 s, a 30 Hz clock captures 300 frames, at most one per step.
    #[test]
    fn the_camera_captures_at_its_rate_whatever_the_physics_step() {
        let mut c = CameraClock::new(30.0, 0.0);
        let n = (0..10_000)
            .filter(|k| c.capture_at(*k as f64 * 1e-3))
            .count();
        assert_eq!(n, 300);
    }
}
