//! IMU and the autopilot's attitude estimate: specific force and body rate with a constant-plus-
//! random-walk bias and white noise, and the true attitude perturbed by white small-angle noise.
//! Per-sample white noise is `density·√rate_hz`.
//!
//! A sample is the mean over the interval since the previous one (what the physics steps
//! [`accumulate`](Imu::accumulate)d), as autopilots publish their high-rate IMU (PX4's
//! `sensor_combined` is the integral over the interval divided by it; ArduPilot integrates delta
//! angles and velocities): the body rate that a rate-stepping inner loop flew over the interval,
//! not the one at its end.

use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::config_checks::{ConfigError, check_non_negative, check_positive};
use super::vehicle::{VehicleState, normal3};
use deckland_flight::frames::gravity_ned;
use deckland_flight::types::ImuSample;

/// IMU noise and biases. Defaults are a consumer MEMS unit (MPU-6000/ICM-20xxx class) on a
/// multirotor, vibration included, after the autopilot's start-up calibration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuConfig {
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Accelerometer white noise density, m/s²/√Hz.
    pub accel_noise_density: f64,
    /// Gyro white noise density, rad/s/√Hz.
    pub gyro_noise_density: f64,
    /// Standard deviation of the initial accelerometer bias, m/s².
    pub accel_bias_sigma: f64,
    /// Standard deviation of the initial gyro bias, rad/s.
    pub gyro_bias_sigma: f64,
    /// Accelerometer bias random-walk density, m/s²/√s.
    pub accel_bias_walk: f64,
    /// Gyro bias random-walk density, rad/s/√s.
    pub gyro_bias_walk: f64,
    /// White noise on each axis of the autopilot's attitude estimate, deg.
    pub attitude_noise_deg: f64,
}

impl Default for ImuConfig {
    fn default() -> Self {
        ImuConfig {
            rate_hz: 200.0,
            // 400 µg/√Hz.
            accel_noise_density: 4.0e-3,
            // 0.01 °/s/√Hz.
            gyro_noise_density: 1.7e-4,
            // 5 mg.
            accel_bias_sigma: 0.05,
            // 0.1 °/s.
            gyro_bias_sigma: 1.7e-3,
            accel_bias_walk: 1.0e-4,
            gyro_bias_walk: 2.0e-5,
            attitude_noise_deg: 0.2,
        }
    }
}

impl ImuConfig {
    /// A perfect IMU at 200 Hz.
    pub fn ideal() -> Self {
        ImuConfig {
            rate_hz: 200.0,
            accel_noise_density: 0.0,
            gyro_noise_density: 0.0,
            accel_bias_sigma: 0.0,
            gyro_bias_sigma: 0.0,
            accel_bias_walk: 0.0,
            gyro_bias_walk: 0.0,
            attitude_noise_deg: 0.0,
        }
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        check_positive("imu.rate_hz", self.rate_hz)?;
        check_non_negative(&[
            ("imu.accel_noise_density", self.accel_noise_density),
            ("imu.gyro_noise_density", self.gyro_noise_density),
            ("imu.accel_bias_sigma", self.accel_bias_sigma),
            ("imu.gyro_bias_sigma", self.gyro_bias_sigma),
            ("imu.accel_bias_walk", self.accel_bias_walk),
            ("imu.gyro_bias_walk", self.gyro_bias_walk),
            ("imu.attitude_noise_deg", self.attitude_noise_deg),
        ])?;
        Ok(())
    }
}

/// The simulated IMU; the config is assumed valid ([`ImuConfig::validate`]).
#[derive(Clone, Debug)]
pub struct Imu {
    cfg: ImuConfig,
    accel_sigma: f64,
    gyro_sigma: f64,
    attitude_sigma: f64,
    accel_bias: Vector3<f64>,
    gyro_bias: Vector3<f64>,
    last_t: Option<f64>,
    rng: ChaCha8Rng,
    /// Airframe vibration on the gyro, rad/s per sample, and its own stream (so that a run
    /// without vibration draws exactly what it drew before vibration existed).
    gyro_vibration: f64,
    vibration_rng: ChaCha8Rng,
    /// Integrals of body rate and specific force since the last sample, and their span.
    sum_gyro: Vector3<f64>,
    sum_force: Vector3<f64>,
    sum_dt: f64,
}

impl Imu {
    /// Draws the initial biases from `seed`.
    pub fn new(cfg: ImuConfig, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let accel_bias = normal3(&mut rng) * cfg.accel_bias_sigma;
        let gyro_bias = normal3(&mut rng) * cfg.gyro_bias_sigma;
        let root_rate = cfg.rate_hz.sqrt();
        Imu {
            accel_sigma: cfg.accel_noise_density * root_rate,
            gyro_sigma: cfg.gyro_noise_density * root_rate,
            attitude_sigma: cfg.attitude_noise_deg.to_radians(),
            cfg,
            accel_bias,
            gyro_bias,
            last_t: None,
            rng,
            gyro_vibration: 0.0,
            vibration_rng: ChaCha8Rng::seed_from_u64(seed ^ 0x7669_6272_6174_696f),
            sum_gyro: Vector3::zeros(),
            sum_force: Vector3::zeros(),
            sum_dt: 0.0,
        }
    }

    /// Adds one physics step of `dt` that ended in `state` with NED acceleration `accel_ned`
    /// (the body rate the step flew is the state's) to the next sample's means.
    pub fn accumulate(&mut self, dt: f64, state: &VehicleState, accel_ned: &Vector3<f64>) {
        self.sum_gyro += state.omega * dt;
        self.sum_force += state
            .attitude
            .inverse_transform_vector(&(accel_ned - gravity_ned()))
            * dt;
        self.sum_dt += dt;
    }

    /// Adds white vibration noise of `sigma` rad/s per sample and axis to the gyro
    /// (`vehicle.gyro_vibration`).
    pub fn with_gyro_vibration(mut self, sigma: f64) -> Self {
        self.gyro_vibration = sigma;
        self
    }

    pub fn config(&self) -> &ImuConfig {
        &self.cfg
    }

    /// Current biases `(accelerometer, gyro)`, body axes.
    pub fn biases(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.accel_bias, self.gyro_bias)
    }

    /// One sample at `t` of the vehicle in `state`: the means of what was accumulated since the
    /// previous sample, or, with nothing accumulated, the state's body rate and the specific force
    /// of `accel_ned` (NED acceleration) at this instant. The biases walk over the time since the
    /// previous sample.
    pub fn sample(&mut self, t: f64, state: &VehicleState, accel_ned: &Vector3<f64>) -> ImuSample {
        if let Some(dt) = self.last_t.map(|t0| t - t0).filter(|dt| *dt > 0.0) {
            let root_dt = dt.sqrt();
            self.accel_bias += normal3(&mut self.rng) * (self.cfg.accel_bias_walk * root_dt);
            self.gyro_bias += normal3(&mut self.rng) * (self.cfg.gyro_bias_walk * root_dt);
        }
        self.last_t = Some(t);
        let (specific_force, omega) = if self.sum_dt > 0.0 {
            let k = 1.0 / self.sum_dt;
            (self.sum_force * k, self.sum_gyro * k)
        } else {
            (
                state
                    .attitude
                    .inverse_transform_vector(&(accel_ned - gravity_ned())),
                state.omega,
            )
        };
        (self.sum_gyro, self.sum_force, self.sum_dt) = (Vector3::zeros(), Vector3::zeros(), 0.0);
        let accel_noise = normal3(&mut self.rng) * self.accel_sigma;
        let gyro_noise = normal3(&mut self.rng) * self.gyro_sigma;
        let attitude_noise = normal3(&mut self.rng) * self.attitude_sigma;
        let vibration = if self.gyro_vibration > 0.0 {
            normal3(&mut self.vibration_rng) * self.gyro_vibration
        } else {
            Vector3::zeros()
        };
        ImuSample {
            t,
            specific_force: specific_force + self.accel_bias + accel_noise,
            gyro: omega + self.gyro_bias + gyro_noise + vibration,
            attitude: state.attitude * UnitQuaternion::from_scaled_axis(attitude_noise),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use deckland_flight::frames::G0;

    fn level() -> VehicleState {
        VehicleState::at_rest(Vector3::new(1.0, 2.0, -3.0), 0.0)
    }

    #[test]
    fn ideal_imu_is_exact() {
        let mut imu = Imu::new(ImuConfig::ideal(), 1);
        let s = imu.sample(0.0, &level(), &Vector3::zeros());
        assert_eq!(s.specific_force, Vector3::new(0.0, 0.0, -G0));
        assert_eq!(s.specific_force.z, -9.80665);
        assert_eq!(s.gyro, Vector3::zeros());
        assert_eq!(s.attitude, level().attitude);
        // Rotated and accelerating: f = r_hi·(a − g), gyro = ω.
        let mut st = level();
        st.attitude = UnitQuaternion::from_euler_angles(0.2, -0.3, 1.0);
        st.omega = Vector3::new(0.1, -0.2, 0.3);
        let a = Vector3::new(1.0, -2.0, 0.5);
        let s = imu.sample(0.005, &st, &a);
        let want = st.attitude.inverse() * (a - gravity_ned());
        assert!((s.specific_force - want).norm() < 1e-15);
        assert_eq!(s.gyro, st.omega);
        assert_eq!(s.t, 0.005);
        assert!(s.is_finite());
    }

    /// White noise with σ = density·√rate, unbiased when the biases are zero.
    #[test]
    fn noise_statistics() {
        let cfg = ImuConfig {
            accel_bias_sigma: 0.0,
            gyro_bias_sigma: 0.0,
            accel_bias_walk: 0.0,
            gyro_bias_walk: 0.0,
            ..ImuConfig::default()
        };
        let mut imu = Imu::new(cfg.clone(), 5);
        let n = 40_000;
        let (mut sa, mut sa2, mut sg, mut sg2, mut sq2) =
            (Vector3::zeros(), 0.0, Vector3::zeros(), 0.0, 0.0);
        let st = level();
        for i in 0..n {
            let s = imu.sample(i as f64 / cfg.rate_hz, &st, &Vector3::zeros());
            let ea = s.specific_force - Vector3::new(0.0, 0.0, -G0);
            sa += ea;
            sa2 += ea.norm_squared();
            sg += s.gyro;
            sg2 += s.gyro.norm_squared();
            sq2 += s.attitude.angle_to(&st.attitude).powi(2);
        }
        let nf = n as f64;
        let sa_want = cfg.accel_noise_density * cfg.rate_hz.sqrt();
        let sg_want = cfg.gyro_noise_density * cfg.rate_hz.sqrt();
        let sq_want = cfg.attitude_noise_deg.to_radians();
        let per_axis = |s2: f64| (s2 / (3.0 * nf)).sqrt();
        assert!((per_axis(sa2) / sa_want - 1.0).abs() < 0.02);
        assert!((per_axis(sg2) / sg_want - 1.0).abs() < 0.02);
        assert!((per_axis(sq2) / sq_want - 1.0).abs() < 0.02);
        assert!((sa / nf).norm() < 4.0 * sa_want / nf.sqrt());
        assert!((sg / nf).norm() < 4.0 * sg_want / nf.sqrt());
    }

    /// Vibration adds its σ to the gyro's in quadrature, from a stream of its own: with none
    /// the samples are those of an IMU that never heard of vibration.
    #[test]
    fn gyro_vibration_adds_white_noise_from_its_own_stream() {
        let cfg = ImuConfig {
            gyro_bias_sigma: 0.0,
            gyro_bias_walk: 0.0,
            ..ImuConfig::default()
        };
        let vib = 0.02;
        let mut plain = Imu::new(cfg.clone(), 8);
        let mut off = Imu::new(cfg.clone(), 8).with_gyro_vibration(0.0);
        let mut on = Imu::new(cfg.clone(), 8).with_gyro_vibration(vib);
        let n = 40_000;
        let mut s2 = 0.0;
        for i in 0..n {
            let t = i as f64 / cfg.rate_hz;
            let a = plain.sample(t, &level(), &Vector3::zeros());
            assert_eq!(a, off.sample(t, &level(), &Vector3::zeros()));
            let b = on.sample(t, &level(), &Vector3::zeros());
            // Everything but the gyro is drawn as without vibration.
            assert_eq!(
                (a.specific_force, a.attitude),
                (b.specific_force, b.attitude)
            );
            s2 += b.gyro.norm_squared();
        }
        let want = (vib * vib + (cfg.gyro_noise_density * cfg.rate_hz.sqrt()).powi(2)).sqrt();
        let got = (s2 / (3.0 * n as f64)).sqrt();
        assert!((got / want - 1.0).abs() < 0.02, "{got} vs {want}");
    }

    /// Initial biases over many units have their σ; the walk grows as `walk·√T`.
    #[test]
    fn bias_statistics() {
        let cfg = ImuConfig {
            accel_noise_density: 0.0,
            gyro_noise_density: 0.0,
            attitude_noise_deg: 0.0,
            ..ImuConfig::default()
        };
        let (units, horizon) = (2000, 100.0);
        let (mut b0a, mut b0g, mut wa, mut wg) = (0.0, 0.0, 0.0, 0.0);
        for seed in 0..units {
            let mut imu = Imu::new(cfg.clone(), seed);
            let (a0, g0) = imu.biases();
            let s = imu.sample(0.0, &level(), &Vector3::zeros());
            assert_eq!(s.gyro, g0);
            for k in 1..=100 {
                imu.sample(k as f64 * horizon / 100.0, &level(), &Vector3::zeros());
            }
            let (a1, g1) = imu.biases();
            b0a += a0.norm_squared();
            b0g += g0.norm_squared();
            wa += (a1 - a0).norm_squared();
            wg += (g1 - g0).norm_squared();
        }
        let n = 3.0 * units as f64;
        let close = |got: f64, want: f64| ((got / n).sqrt() / want - 1.0).abs() < 0.05;
        assert!(close(b0a, cfg.accel_bias_sigma));
        assert!(close(b0g, cfg.gyro_bias_sigma));
        assert!(close(wa, cfg.accel_bias_walk * horizon.sqrt()));
        assert!(close(wg, cfg.gyro_bias_walk * horizon.sqrt()));
    }

    #[test]
    fn validation() {
        ImuConfig::default().validate().unwrap();
        let bad = ImuConfig {
            gyro_noise_density: -1.0,
            ..ImuConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "imu.gyro_noise_density");
    }
}
