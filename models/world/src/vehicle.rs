//! Six-degree-of-freedom multirotor with the autopilot's inner loop, and the wind it flies in.
//!
//! The autopilot is modelled, not the rotors: the attitude error (quaternion) sets a desired body
//! rate `error / tau_attitude` (clamped to `rate_max`), and the thrust follows its setpoint with a
//! lag `tau_thrust`. The inner loop is one of two kinds ([`InnerLoop`]): a rate loop, where the
//! body rate follows the desired rate with a lag `tau_rate` (so the gyro is continuous), or a bare
//! first-order attitude lag, where the body rate *is* the desired rate and steps when the command
//! steps (as in many simple simulators and some autopilots' attitude modes). The command may reach
//! the inner loop after a pure delay (`command_delay_s`), and the rotors may give `thrust_scale`
//! times the thrust asked for (a wrong hover-thrust mapping, battery sag). Translation is
//! `m·a = r_ih·(0, 0, −T) + m·g + drag + external`, with quadratic drag on the air-relative
//! velocity in body axes. Integration is semi-implicit Euler (exact exponentials for the lags,
//! the quaternion exponential for the attitude), meant for steps of about 1 ms.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::config_checks::{ConfigError, check, check_finite, check_non_negative, check_positive};
use deckland_flight::frames::{G0, gravity_ned};

/// The vehicle and its autopilot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// Mass, kg.
    pub mass: f64,
    /// Largest dimension across the rotors, m.
    pub span: f64,
    /// Largest total thrust, N.
    pub thrust_max: f64,
    /// Largest tilt the autopilot flies (angle of the thrust axis from vertical), deg.
    pub tilt_max_deg: f64,
    /// Attitude loop time constant: desired rate = attitude error / `tau_attitude`, s.
    pub tau_attitude: f64,
    /// Lag of the body rate behind the desired rate, s.
    pub tau_rate: f64,
    /// Lag of the thrust behind its setpoint, s.
    pub tau_thrust: f64,
    /// Largest desired body rate, rad/s.
    pub rate_max: f64,
    /// Quadratic drag coefficients along body x, y, z, N/(m/s)².
    pub drag: [f64; 3],
    /// From the centre of gravity down to the bottom of the landing gear, m.
    pub gear_height: f64,
    /// Natural frequency of the autopilot's (or pilot's) position hold, rad/s.
    pub hold_frequency: f64,
    /// Damping ratio of the position hold.
    pub hold_damping: f64,
    /// How the body rate follows the attitude error; `rate-loop` by default.
    #[serde(default)]
    pub inner_loop: InnerLoop,
    /// Pure delay between a command leaving the flight side and the inner loop acting on it, s
    /// (rounded to whole physics steps); 0 by default.
    #[serde(default)]
    pub command_delay_s: f64,
    /// White noise added to each gyro sample on each axis by airframe vibration, rad/s (on top of
    /// the IMU's own noise); 0 by default.
    #[serde(default)]
    pub gyro_vibration: f64,
    /// Thrust the rotors give per newton of commanded thrust (attitude commands only; the
    /// autopilot's own hold knows its rotors); 1 by default.
    #[serde(default = "one")]
    pub thrust_scale: f64,
}

fn one() -> f64 {
    1.0
}

/// The autopilot's inner loop between the attitude error and the body rate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InnerLoop {
    /// Desired rate `error / tau_attitude`, followed by the body rate with a lag `tau_rate`.
    #[default]
    RateLoop,
    /// The body rate is `error / tau_attitude` itself: a first-order attitude lag with no rate
    /// loop (`tau_rate` is not used).
    AttitudeLag,
}

impl InnerLoop {
    pub fn name(&self) -> &'static str {
        match self {
            InnerLoop::RateLoop => "rate-loop",
            InnerLoop::AttitudeLag => "attitude-lag",
        }
    }
}

impl Default for VehicleConfig {
    /// A small hexacopter like the paper's: 1.5 kg, 30 cm across, thrust-to-weight 2.
    fn default() -> Self {
        VehicleConfig {
            mass: 1.5,
            span: 0.3,
            thrust_max: 30.0,
            tilt_max_deg: 30.0,
            tau_attitude: 0.08,
            tau_rate: 0.03,
            tau_thrust: 0.05,
            rate_max: 3.5,
            drag: [0.03, 0.03, 0.05],
            gear_height: 0.1,
            hold_frequency: 1.2,
            hold_damping: 0.9,
            inner_loop: InnerLoop::RateLoop,
            command_delay_s: 0.0,
            gyro_vibration: 0.0,
            thrust_scale: 1.0,
        }
    }
}

impl VehicleConfig {
    /// Checks every value; [`Vehicle::new`] assumes a valid config.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_positive("vehicle.mass", self.mass)?;
        check_positive("vehicle.span", self.span)?;
        check(
            self.thrust_max.is_finite() && self.thrust_max > self.mass * G0,
            "vehicle.thrust_max",
            self.thrust_max,
            "must exceed the weight",
        )?;
        check(
            self.tilt_max_deg > 0.0 && self.tilt_max_deg < 90.0,
            "vehicle.tilt_max_deg",
            self.tilt_max_deg,
            "must be in (0, 90)",
        )?;
        check_positive("vehicle.tau_attitude", self.tau_attitude)?;
        check_positive("vehicle.tau_rate", self.tau_rate)?;
        check_positive("vehicle.tau_thrust", self.tau_thrust)?;
        check_positive("vehicle.rate_max", self.rate_max)?;
        check_finite("vehicle.drag", &self.drag)?;
        if let Some(&c) = self.drag.iter().find(|c| **c < 0.0) {
            return check(false, "vehicle.drag", c, "must be non-negative");
        }
        check_non_negative(&[("vehicle.gear_height", self.gear_height)])?;
        check_positive("vehicle.hold_frequency", self.hold_frequency)?;
        check_positive("vehicle.hold_damping", self.hold_damping)?;
        check(
            self.command_delay_s.is_finite() && (0.0..=1.0).contains(&self.command_delay_s),
            "vehicle.command_delay_s",
            self.command_delay_s,
            "must be in [0, 1] s",
        )?;
        check_non_negative(&[("vehicle.gyro_vibration", self.gyro_vibration)])?;
        check(
            self.thrust_scale.is_finite() && self.thrust_scale > 0.1 && self.thrust_scale < 10.0,
            "vehicle.thrust_scale",
            self.thrust_scale,
            "must be in (0.1, 10)",
        )
    }

    /// Thrust that balances the weight, N.
    pub fn hover_thrust(&self) -> f64 {
        self.mass * G0
    }
}

/// Truth state of the vehicle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    /// Centre of gravity, NED, m.
    pub position: Vector3<f64>,
    /// NED, m/s.
    pub velocity: Vector3<f64>,
    /// `q_ih`: maps body vectors into NED.
    pub attitude: UnitQuaternion<f64>,
    /// Body angular velocity, body axes, rad/s.
    pub omega: Vector3<f64>,
    /// Actual total thrust, N.
    pub thrust: f64,
}

impl VehicleState {
    /// At rest, level, heading `yaw`, at `position`, with no thrust.
    pub fn at_rest(position: Vector3<f64>, yaw: f64) -> Self {
        VehicleState {
            position,
            velocity: Vector3::zeros(),
            attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            omega: Vector3::zeros(),
            thrust: 0.0,
        }
    }

    /// `r_ih`.
    pub fn r_ih(&self) -> Matrix3<f64> {
        *self.attitude.to_rotation_matrix().matrix()
    }
}

/// What the autopilot is asked to do.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum AutopilotInput {
    /// Fly this attitude (ZYX Euler, rad) and total thrust (N).
    Attitude {
        thrust: f64,
        roll: f64,
        pitch: f64,
        yaw: f64,
    },
    /// Hold position: PD on position and velocity toward a (moving) NED target.
    Hold {
        position: Vector3<f64>,
        velocity: Vector3<f64>,
        yaw: f64,
    },
    /// Motors at idle: thrust to zero, no attitude control.
    Idle,
}

/// The multirotor with its autopilot inner loop.
#[derive(Clone, Debug)]
pub struct Vehicle {
    cfg: VehicleConfig,
    tilt_max: f64,
    state: VehicleState,
    acceleration: Vector3<f64>,
    /// Last valid setpoint (attitude, thrust), kept when an input is not finite.
    setpoint: (UnitQuaternion<f64>, f64),
    rejected_inputs: u64,
    /// Inputs on their way to the inner loop (`command_delay_s`), oldest first.
    delay_line: VecDeque<AutopilotInput>,
}

impl Vehicle {
    /// A vehicle at `initial`; the config is assumed valid ([`VehicleConfig::validate`]).
    pub fn new(cfg: VehicleConfig, initial: VehicleState) -> Self {
        let mut v = Vehicle {
            tilt_max: cfg.tilt_max_deg.to_radians(),
            setpoint: (initial.attitude, initial.thrust),
            cfg,
            state: initial,
            acceleration: Vector3::zeros(),
            rejected_inputs: 0,
            delay_line: VecDeque::new(),
        };
        v.acceleration = v.acceleration_at(&v.state, &Vector3::zeros(), &Vector3::zeros());
        v
    }

    pub fn config(&self) -> &VehicleConfig {
        &self.cfg
    }

    pub fn state(&self) -> &VehicleState {
        &self.state
    }

    /// Replaces the state (e.g. after a contact resolution); the acceleration is re-evaluated
    /// in still air with no external force.
    pub fn set_state(&mut self, state: VehicleState) {
        self.state = state;
        self.acceleration = self.acceleration_at(&state, &Vector3::zeros(), &Vector3::zeros());
    }

    /// NED acceleration at the current state (from the last step).
    pub fn acceleration(&self) -> Vector3<f64> {
        self.acceleration
    }

    /// Specific force `r_hi·(a − g)`, body axes: what a perfect accelerometer reads.
    pub fn specific_force_body(&self) -> Vector3<f64> {
        self.state
            .attitude
            .inverse_transform_vector(&(self.acceleration - gravity_ned()))
    }

    /// Thrust that balances the weight, N.
    pub fn hover_thrust(&self) -> f64 {
        self.cfg.hover_thrust()
    }

    /// Inputs that were not finite and were replaced by the last valid setpoint.
    pub fn rejected_inputs(&self) -> u64 {
        self.rejected_inputs
    }

    /// Advances by `dt` in the wind `wind_ned`.
    pub fn step(&mut self, dt: f64, input: &AutopilotInput, wind_ned: &Vector3<f64>) {
        self.step_with_force(dt, input, wind_ned, &Vector3::zeros());
    }

    /// Advances by `dt` with an extra force on the centre of gravity (NED, N), e.g. deck
    /// contact; the accelerometer sees it.
    pub fn step_with_force(
        &mut self,
        dt: f64,
        input: &AutopilotInput,
        wind_ned: &Vector3<f64>,
        force_ned: &Vector3<f64>,
    ) {
        if !(dt > 0.0 && dt.is_finite()) {
            return;
        }
        let delayed;
        let input = if self.cfg.command_delay_s > 0.0 {
            let steps = (self.cfg.command_delay_s / dt).round() as usize;
            if self.delay_line.is_empty() {
                // Before the first command the inner loop was flying this one.
                self.delay_line.extend(std::iter::repeat_n(*input, steps));
            }
            self.delay_line.push_back(*input);
            delayed = self.delay_line.pop_front().expect("pushed");
            &delayed
        } else {
            input
        };
        let scale = match input {
            AutopilotInput::Attitude { .. } => self.cfg.thrust_scale,
            _ => 1.0,
        };
        let (attitude_cmd, thrust_cmd) = match self.setpoint_of(input) {
            Some((q, thrust)) => {
                self.setpoint = (q, thrust);
                (Some(q), thrust)
            }
            None if matches!(input, AutopilotInput::Idle) => (None, 0.0),
            None => {
                self.rejected_inputs += 1;
                (Some(self.setpoint.0), self.setpoint.1)
            }
        };
        let s = &mut self.state;
        let thrust_cmd = (thrust_cmd * scale).clamp(0.0, self.cfg.thrust_max);
        s.thrust += (thrust_cmd - s.thrust) * lag_gain(dt, self.cfg.tau_thrust);
        let rate_cmd = match attitude_cmd {
            Some(q) => {
                let error = (s.attitude.inverse() * q).scaled_axis();
                let rate = error / self.cfg.tau_attitude;
                let norm = rate.norm();
                if norm > self.cfg.rate_max {
                    rate * (self.cfg.rate_max / norm)
                } else {
                    rate
                }
            }
            None => Vector3::zeros(),
        };
        match self.cfg.inner_loop {
            InnerLoop::RateLoop => {
                s.omega += (rate_cmd - s.omega) * lag_gain(dt, self.cfg.tau_rate)
            }
            InnerLoop::AttitudeLag => s.omega = rate_cmd,
        }
        s.attitude *= UnitQuaternion::from_scaled_axis(s.omega * dt);
        s.attitude.renormalize();
        let a = self.acceleration_at(&self.state, wind_ned, force_ned);
        let s = &mut self.state;
        s.velocity += a * dt;
        s.position += s.velocity * dt;
        self.acceleration = self.acceleration_at(&self.state, wind_ned, force_ned);
    }

    /// NED acceleration of a state in a wind with an extra force.
    fn acceleration_at(
        &self,
        s: &VehicleState,
        wind_ned: &Vector3<f64>,
        force_ned: &Vector3<f64>,
    ) -> Vector3<f64> {
        let air = s
            .attitude
            .inverse_transform_vector(&(s.velocity - wind_ned));
        let drag_body = -Vector3::from(self.cfg.drag).component_mul(&air.component_mul(&air.abs()));
        let force_body = Vector3::new(0.0, 0.0, -s.thrust) + drag_body;
        s.attitude.transform_vector(&force_body) / self.cfg.mass
            + gravity_ned()
            + force_ned / self.cfg.mass
    }

    /// Attitude and thrust setpoint for an input; `None` for idle or a non-finite input.
    fn setpoint_of(&self, input: &AutopilotInput) -> Option<(UnitQuaternion<f64>, f64)> {
        match *input {
            AutopilotInput::Attitude {
                thrust,
                roll,
                pitch,
                yaw,
            } => {
                if ![thrust, roll, pitch, yaw].iter().all(|v| v.is_finite()) {
                    return None;
                }
                let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
                let b3 = q * Vector3::z();
                if b3.z.clamp(-1.0, 1.0).acos() <= self.tilt_max {
                    Some((q, thrust))
                } else {
                    Some((attitude_of(&clamp_tilt(&b3, self.tilt_max), yaw), thrust))
                }
            }
            AutopilotInput::Hold {
                position,
                velocity,
                yaw,
            } => {
                let finite = position
                    .iter()
                    .chain(velocity.iter())
                    .all(|v| v.is_finite());
                if !(finite && yaw.is_finite()) {
                    return None;
                }
                let (w, z) = (self.cfg.hold_frequency, self.cfg.hold_damping);
                let s = &self.state;
                let accel =
                    (position - s.position) * (w * w) + (velocity - s.velocity) * (2.0 * z * w);
                // Force the rotors must give: m(a − g) = −T·b3.
                let force = (accel - gravity_ned()) * self.cfg.mass;
                let norm = force.norm();
                if norm < 1e-9 {
                    return Some((attitude_of(&Vector3::z(), yaw), 0.0));
                }
                let b3 = -force / norm;
                if b3.z.clamp(-1.0, 1.0).acos() <= self.tilt_max {
                    Some((attitude_of(&b3, yaw), norm))
                } else {
                    // Tilt limited: keep the vertical force.
                    let b3 = clamp_tilt(&b3, self.tilt_max);
                    Some((attitude_of(&b3, yaw), (-force.z / b3.z).max(0.0)))
                }
            }
            AutopilotInput::Idle => None,
        }
    }
}

/// `1 − e^{−dt/τ}`: the exact step of a first-order lag with a held input.
fn lag_gain(dt: f64, tau: f64) -> f64 {
    1.0 - (-dt / tau).exp()
}

/// The thrust axis (body `z`, NED) tilted from vertical by at most `tilt_max`, same azimuth.
fn clamp_tilt(b3: &Vector3<f64>, tilt_max: f64) -> Vector3<f64> {
    let horizontal = Vector3::new(b3.x, b3.y, 0.0);
    let h = horizontal.norm();
    if h < 1e-12 {
        return Vector3::z();
    }
    let (s, c) = tilt_max.sin_cos();
    horizontal * (s / h) + Vector3::new(0.0, 0.0, c)
}

/// Attitude with body `z` along `b3` (NED, below the horizon) and ZYX yaw `yaw`: body `x` lies
/// in the vertical plane of the heading, as it does for ZYX Euler angles.
fn attitude_of(b3: &Vector3<f64>, yaw: f64) -> UnitQuaternion<f64> {
    let normal = Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
    let b1 = normal.cross(b3).normalize();
    let b2 = b3.cross(&b1);
    let r = Matrix3::from_columns(&[b1, b2, *b3]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r))
}

/// Mean wind and Gauss–Markov gusts.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindConfig {
    /// Mean wind velocity (where the air goes), NED, m/s.
    pub mean: [f64; 3],
    /// Standard deviation of the gusts on each axis, m/s.
    pub gust_sigma: f64,
    /// Correlation time of the gusts, s.
    pub gust_tau: f64,
    /// Per-run spread of the mean wind: each run's seed adds a normal draw of this standard
    /// deviation to the north and east mean, m/s (campaigns randomise the wind by it).
    pub mean_sigma: f64,
    /// Each run's seed turns the horizontal mean wind to a direction drawn uniformly (its speed
    /// kept), before the spread: a wind from any direction.
    pub random_direction: bool,
}

impl WindConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_finite("wind.mean", &self.mean)?;
        check_non_negative(&[
            ("wind.gust_sigma", self.gust_sigma),
            ("wind.mean_sigma", self.mean_sigma),
        ])?;
        if self.gust_sigma > 0.0 {
            check_positive("wind.gust_tau", self.gust_tau)?;
        }
        Ok(())
    }
}

/// Wind: the mean plus a first-order Gauss–Markov gust per axis, started in its stationary
/// distribution.
#[derive(Clone, Debug)]
pub struct Wind {
    mean: Vector3<f64>,
    sigma: f64,
    tau: f64,
    gust: Vector3<f64>,
    rng: ChaCha8Rng,
}

impl Wind {
    pub fn new(cfg: &WindConfig, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let gust = if cfg.gust_sigma > 0.0 {
            normal3(&mut rng) * cfg.gust_sigma
        } else {
            Vector3::zeros()
        };
        let mut mean = Vector3::from(cfg.mean);
        if cfg.random_direction {
            // Its own stream too.
            let mut d = ChaCha8Rng::seed_from_u64(seed ^ 0x6469_7265_6374_696f);
            let heading = d.random_range(0.0..std::f64::consts::TAU);
            let speed = mean.xy().norm();
            mean.x = speed * heading.cos();
            mean.y = speed * heading.sin();
        }
        if cfg.mean_sigma > 0.0 {
            // Its own stream, so that the gusts of a run do not depend on the spread.
            let mut m = ChaCha8Rng::seed_from_u64(seed ^ 0x6d65_616e_5769_6e64);
            let d = normal3(&mut m) * cfg.mean_sigma;
            mean.x += d.x;
            mean.y += d.y;
        }
        Wind {
            mean,
            sigma: cfg.gust_sigma,
            tau: cfg.gust_tau,
            gust,
            rng,
        }
    }

    /// The wind now, NED, m/s.
    pub fn current(&self) -> Vector3<f64> {
        self.mean + self.gust
    }

    /// Advances the gusts by `dt` and returns the wind, NED, m/s.
    pub fn step(&mut self, dt: f64) -> Vector3<f64> {
        if self.sigma > 0.0 && dt > 0.0 && self.tau > 0.0 {
            let phi = (-dt / self.tau).exp();
            let q = self.sigma * (1.0 - phi * phi).sqrt();
            self.gust = self.gust * phi + normal3(&mut self.rng) * q;
        }
        self.current()
    }
}

/// Three independent standard normal draws.
pub(crate) fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use deckland_flight::frames::r_to_euler;

    const DT: f64 = 1e-3;

    fn hover_vehicle() -> Vehicle {
        let cfg = VehicleConfig::default();
        cfg.validate().unwrap();
        let mut s = VehicleState::at_rest(Vector3::new(0.0, 0.0, -5.0), 0.3);
        s.thrust = cfg.hover_thrust();
        Vehicle::new(cfg, s)
    }

    fn tilt(q: &UnitQuaternion<f64>) -> f64 {
        (q * Vector3::z()).z.clamp(-1.0, 1.0).acos()
    }

    #[test]
    fn hover_is_still_and_reads_minus_g() {
        let mut v = hover_vehicle();
        let hover = v.hover_thrust();
        let input = AutopilotInput::Attitude {
            thrust: hover,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.3,
        };
        for _ in 0..2000 {
            v.step(DT, &input, &Vector3::zeros());
        }
        assert!(v.acceleration().norm() < 1e-12, "{}", v.acceleration());
        assert!((v.state().position - Vector3::new(0.0, 0.0, -5.0)).norm() < 1e-9);
        let f = v.specific_force_body();
        assert!((f - Vector3::new(0.0, 0.0, -G0)).norm() < 1e-12, "{f}");
        assert!(v.state().omega.norm() < 1e-12);
    }

    /// For the loop `rate = e/τa` behind a lag `τr`, the step response `y` has
    /// `∫(1 − y) dt = τa` (its mean delay); the 63 % point lies between `τa` and `τa + τr`.
    #[test]
    fn attitude_step_follows_the_time_constant() {
        let mut v = hover_vehicle();
        let cfg = v.config().clone();
        let step = 4f64.to_radians();
        let input = AutopilotInput::Attitude {
            thrust: v.hover_thrust(),
            roll: step,
            pitch: 0.0,
            yaw: 0.3,
        };
        let (mut area, mut t63) = (0.0, None);
        for i in 0..2000 {
            v.step(DT, &input, &Vector3::zeros());
            let roll = r_to_euler(&v.state().r_ih()).x;
            area += (1.0 - roll / step) * DT;
            if t63.is_none() && roll >= (1.0 - (-1f64).exp()) * step {
                t63 = Some((i + 1) as f64 * DT);
            }
        }
        assert!(
            (area - cfg.tau_attitude).abs() < 0.03 * cfg.tau_attitude,
            "area {area}"
        );
        let t63 = t63.unwrap();
        assert!(
            t63 > cfg.tau_attitude && t63 < cfg.tau_attitude + cfg.tau_rate,
            "t63 {t63}"
        );
        let final_roll = r_to_euler(&v.state().r_ih()).x;
        assert!((final_roll - step).abs() < 1e-6);
    }

    /// Without a rate loop the body rate is the attitude error over τ: it steps with the command
    /// and the roll is the exact first-order lag `1 − e^{−t/τ}`.
    #[test]
    fn attitude_lag_steps_the_rate_and_lags_the_attitude() {
        for tau in [0.04, 0.08, 0.25] {
            let cfg = VehicleConfig {
                inner_loop: InnerLoop::AttitudeLag,
                tau_attitude: tau,
                ..VehicleConfig::default()
            };
            cfg.validate().unwrap();
            let mut s = VehicleState::at_rest(Vector3::new(0.0, 0.0, -5.0), 0.3);
            s.thrust = cfg.hover_thrust();
            let mut v = Vehicle::new(cfg, s);
            let step = 4f64.to_radians();
            let input = AutopilotInput::Attitude {
                thrust: v.hover_thrust(),
                roll: step,
                pitch: 0.0,
                yaw: 0.3,
            };
            v.step(DT, &input, &Vector3::zeros());
            // The whole rate at the first step: no rate lag.
            assert!(
                (v.state().omega.x - step / tau).abs() < 1e-9,
                "{}",
                v.state().omega
            );
            let n = (tau / DT).round() as usize;
            for _ in 1..n {
                v.step(DT, &input, &Vector3::zeros());
            }
            let roll = r_to_euler(&v.state().r_ih()).x;
            // Explicit Euler of the lag: (1 − dt/τ)^n against e^{−1}.
            let expect = 1.0 - (1.0 - DT / tau).powi(n as i32);
            assert!(
                (roll / step - expect).abs() < 1e-3,
                "τ {tau}: {}",
                roll / step
            );
        }
    }

    /// A command delay shifts the response by whole physics steps and changes nothing else.
    #[test]
    fn command_delay_shifts_the_response() {
        let delayed_cfg = VehicleConfig {
            command_delay_s: 0.012,
            ..VehicleConfig::default()
        };
        delayed_cfg.validate().unwrap();
        let mut s = VehicleState::at_rest(Vector3::new(0.0, 0.0, -5.0), 0.0);
        s.thrust = delayed_cfg.hover_thrust();
        let mut now = Vehicle::new(VehicleConfig::default(), s);
        let mut late = Vehicle::new(delayed_cfg, s);
        let hover = AutopilotInput::Attitude {
            thrust: now.hover_thrust(),
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
        };
        let tilt = AutopilotInput::Attitude {
            thrust: now.hover_thrust(),
            roll: 0.0,
            pitch: -0.1,
            yaw: 0.0,
        };
        let mut rolls_now = Vec::new();
        let mut rolls_late = Vec::new();
        for k in 0..300 {
            let input = if k >= 10 { tilt } else { hover };
            now.step(DT, &input, &Vector3::zeros());
            late.step(DT, &input, &Vector3::zeros());
            rolls_now.push(r_to_euler(&now.state().r_ih()).y);
            rolls_late.push(r_to_euler(&late.state().r_ih()).y);
        }
        for k in 0..288 {
            assert_eq!(rolls_late[k + 12], rolls_now[k], "step {k}");
        }
        assert!(rolls_late[..22].iter().all(|p| *p == 0.0));
    }

    /// The rotors give `thrust_scale` times an attitude command's thrust; the autopilot's own
    /// hold knows its rotors.
    #[test]
    fn thrust_scale_applies_to_attitude_commands() {
        let cfg = VehicleConfig {
            thrust_scale: 0.8,
            ..VehicleConfig::default()
        };
        cfg.validate().unwrap();
        let mut s = VehicleState::at_rest(Vector3::new(0.0, 0.0, -5.0), 0.0);
        s.thrust = cfg.hover_thrust();
        let mut v = Vehicle::new(cfg.clone(), s);
        let input = AutopilotInput::Attitude {
            thrust: 10.0,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
        };
        for _ in 0..2000 {
            v.step(DT, &input, &Vector3::zeros());
        }
        assert!((v.state().thrust - 8.0).abs() < 1e-6);
        let mut v = Vehicle::new(cfg, s);
        let hold = AutopilotInput::Hold {
            position: s.position,
            velocity: Vector3::zeros(),
            yaw: 0.0,
        };
        for _ in 0..5000 {
            v.step(DT, &hold, &Vector3::zeros());
        }
        assert!((v.state().position - s.position).norm() < 1e-3);
        for bad in [0.0, f64::NAN, 20.0] {
            let c = VehicleConfig {
                thrust_scale: bad,
                ..VehicleConfig::default()
            };
            assert_eq!(c.validate().unwrap_err().field, "vehicle.thrust_scale");
        }
        let c = VehicleConfig {
            command_delay_s: -0.01,
            ..VehicleConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "vehicle.command_delay_s");
    }

    #[test]
    fn thrust_follows_with_its_lag_and_is_clamped() {
        let mut v = hover_vehicle();
        let cfg = v.config().clone();
        let t0 = v.hover_thrust();
        let up = AutopilotInput::Attitude {
            thrust: 1000.0,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.3,
        };
        let n = (cfg.tau_thrust / DT).round() as usize;
        for _ in 0..n {
            v.step(DT, &up, &Vector3::zeros());
        }
        let frac = (v.state().thrust - t0) / (cfg.thrust_max - t0);
        assert!((frac - (1.0 - (-1f64).exp())).abs() < 1e-9, "{frac}");
        for _ in 0..1000 {
            v.step(DT, &up, &Vector3::zeros());
            assert!(v.state().thrust <= cfg.thrust_max);
        }
        assert!((v.state().thrust - cfg.thrust_max).abs() < 1e-6);
        let down = AutopilotInput::Attitude {
            thrust: -5.0,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.3,
        };
        for _ in 0..1000 {
            v.step(DT, &down, &Vector3::zeros());
            assert!(v.state().thrust >= 0.0);
        }
        assert!(v.state().thrust < 1e-6);
    }

    #[test]
    fn tilt_and_rate_are_clamped() {
        let mut v = hover_vehicle();
        let cfg = v.config().clone();
        let input = AutopilotInput::Attitude {
            thrust: v.hover_thrust(),
            roll: 70f64.to_radians(),
            pitch: -40f64.to_radians(),
            yaw: 2.0,
        };
        for _ in 0..3000 {
            v.step(DT, &input, &Vector3::zeros());
            assert!(v.state().omega.norm() <= cfg.rate_max + 1e-9);
        }
        let q = v.state().attitude;
        assert!((tilt(&q) - cfg.tilt_max_deg.to_radians()).abs() < 1e-6);
        let e = r_to_euler(&v.state().r_ih());
        assert!((e.z - 2.0).abs() < 1e-6, "yaw {}", e.z);
        // Body z leans left and back, so the thrust (−z) pushes right (roll > 0) and forward
        // (pitch < 0), as commanded.
        let b3 = q * Vector3::z();
        let b3_body_heading = deckland_flight::frames::rz(-2.0) * b3;
        assert!(b3_body_heading.y < 0.0 && b3_body_heading.x < 0.0, "{b3}");
    }

    #[test]
    fn hold_converges_to_a_moving_target() {
        let mut v = hover_vehicle();
        let target0 = Vector3::new(4.0, -3.0, -8.0);
        let target_vel = Vector3::new(1.0, 0.5, 0.0);
        let mut t = 0.0;
        for _ in 0..20_000 {
            let input = AutopilotInput::Hold {
                position: target0 + target_vel * t,
                velocity: target_vel,
                yaw: -1.0,
            };
            v.step(DT, &input, &Vector3::new(2.0, 0.0, 0.0));
            t += DT;
            assert!(tilt(&v.state().attitude) <= v.config().tilt_max_deg.to_radians() + 1e-6);
        }
        let s = v.state();
        let err = s.position - (target0 + target_vel * t);
        assert!(err.norm() < 0.1, "position error {err}");
        assert!((s.velocity - target_vel).norm() < 0.02, "{}", s.velocity);
        assert!((r_to_euler(&s.r_ih()).z + 1.0).abs() < 1e-3);
    }

    #[test]
    fn idle_falls_and_bad_input_keeps_the_setpoint() {
        let mut v = hover_vehicle();
        let no_drag = VehicleConfig {
            drag: [0.0; 3],
            ..v.config().clone()
        };
        v = Vehicle::new(no_drag, *v.state());
        for _ in 0..500 {
            v.step(DT, &AutopilotInput::Idle, &Vector3::zeros());
        }
        assert!(v.state().thrust < 1e-4 * v.hover_thrust());
        assert!((v.acceleration().z - G0).abs() < 1e-3);
        assert!(
            v.specific_force_body().norm() < 1e-3,
            "free fall reads zero"
        );

        let mut v = hover_vehicle();
        let bad = AutopilotInput::Attitude {
            thrust: f64::NAN,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
        };
        for _ in 0..100 {
            v.step(DT, &bad, &Vector3::zeros());
        }
        assert_eq!(v.rejected_inputs(), 100);
        assert!(v.acceleration().norm() < 1e-12);
    }

    #[test]
    fn wind_pushes_and_drag_reads_on_the_accelerometer() {
        let cfg = VehicleConfig::default();
        let mut s = VehicleState::at_rest(Vector3::zeros(), 0.0);
        s.thrust = cfg.hover_thrust();
        let mut v = Vehicle::new(cfg, s);
        let input = AutopilotInput::Attitude {
            thrust: v.hover_thrust(),
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
        };
        v.step(DT, &input, &Vector3::new(5.0, 0.0, 0.0));
        let c = v.config().drag[0];
        let m = v.config().mass;
        // Air from the north at 5 m/s on a body facing north: drag forward, c·25/m.
        assert!((v.acceleration().x - c * 25.0 / m).abs() < 1e-3);
        assert!((v.specific_force_body().x - c * 25.0 / m).abs() < 1e-3);
    }

    #[test]
    fn the_mean_wind_spreads_per_seed_horizontally_with_its_sigma() {
        let cfg = WindConfig {
            mean: [3.0, -1.0, 0.5],
            mean_sigma: 2.0,
            ..Default::default()
        };
        cfg.validate().unwrap();
        let n = 20_000;
        let means: Vec<Vector3<f64>> = (0..n).map(|s| Wind::new(&cfg, s).current()).collect();
        let avg = means.iter().sum::<Vector3<f64>>() / n as f64;
        let sd = |i: usize| {
            (means.iter().map(|m| (m[i] - avg[i]).powi(2)).sum::<f64>() / n as f64).sqrt()
        };
        assert!((avg - Vector3::from(cfg.mean)).xy().norm() < 0.05, "{avg}");
        assert_eq!(avg.z, 0.5, "vertical mean untouched");
        assert!((sd(0) / 2.0 - 1.0).abs() < 0.03 && (sd(1) / 2.0 - 1.0).abs() < 0.03);
        // No spread: the configured mean, whatever the seed.
        let still = WindConfig {
            mean_sigma: 0.0,
            ..cfg.clone()
        };
        assert_eq!(Wind::new(&still, 5).current(), Vector3::from(still.mean));
        assert!(
            WindConfig {
                mean_sigma: -1.0,
                ..cfg
            }
            .validate()
            .is_err()
        );
    }

    /// A random direction keeps the speed and spreads the heading uniformly.
    #[test]
    fn the_mean_wind_turns_to_any_direction_per_seed() {
        let cfg = WindConfig {
            mean: [2.0, 0.0, 0.3],
            random_direction: true,
            ..Default::default()
        };
        let n = 4000;
        let mut quadrants = [0usize; 4];
        for seed in 0..n {
            let m = Wind::new(&cfg, seed).current();
            assert!((m.xy().norm() - 2.0).abs() < 1e-12 && m.z == 0.3);
            let q = (m.y.atan2(m.x) + std::f64::consts::PI) / std::f64::consts::FRAC_PI_2;
            quadrants[(q as usize).min(3)] += 1;
        }
        for q in quadrants {
            assert!((q as f64 / n as f64 - 0.25).abs() < 0.03, "{quadrants:?}");
        }
    }

    #[test]
    fn gusts_have_their_sigma_and_correlation_time() {
        let cfg = WindConfig {
            mean: [1.0, 2.0, 0.0],
            gust_sigma: 1.5,
            gust_tau: 2.0,
            mean_sigma: 0.0,
            random_direction: false,
        };
        cfg.validate().unwrap();
        let mut w = Wind::new(&cfg, 9);
        let (dt, n) = (0.1, 400_000);
        let lag = (cfg.gust_tau / dt) as usize;
        let mut hist = vec![Vector3::zeros(); n];
        for h in hist.iter_mut() {
            *h = w.step(dt) - Vector3::from(cfg.mean);
        }
        let var: f64 = hist.iter().map(|g| g.norm_squared()).sum::<f64>() / (3 * n) as f64;
        let cov: f64 = hist
            .iter()
            .zip(hist.iter().skip(lag))
            .map(|(a, b)| a.dot(b))
            .sum::<f64>()
            / (3 * (n - lag)) as f64;
        assert!(
            (var.sqrt() / cfg.gust_sigma - 1.0).abs() < 0.05,
            "{}",
            var.sqrt()
        );
        assert!((cov / var - (-1f64).exp()).abs() < 0.05, "{}", cov / var);
        assert_eq!(
            Wind::new(&WindConfig::default(), 1).step(0.1),
            Vector3::zeros()
        );
    }

    /// The thrust-axis construction reproduces ZYX Euler attitudes.
    #[test]
    fn attitude_from_thrust_axis_is_zyx() {
        for &(f, t, p) in &[(0.3, -0.2, 2.0), (-0.5, 0.4, -2.5), (0.0, 0.0, 0.7)] {
            let q = UnitQuaternion::from_euler_angles(f, t, p);
            let back = attitude_of(&(q * Vector3::z()), p);
            assert!(back.angle_to(&q) < 1e-12);
        }
    }

    #[test]
    fn invalid_vehicle_config_is_rejected() {
        let cfg = VehicleConfig {
            thrust_max: 5.0,
            ..VehicleConfig::default()
        };
        assert_eq!(cfg.validate().unwrap_err().field, "vehicle.thrust_max");
        let cfg = VehicleConfig {
            tilt_max_deg: 95.0,
            ..VehicleConfig::default()
        };
        assert!(cfg.validate().is_err());
    }
}
