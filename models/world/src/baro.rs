//! The autopilot's barometer: the vehicle's pressure altitude with white noise and a random-walk
//! drift (temperature, weather, the airflow about the airframe), sampled at `rate_hz` as
//! autopilots publish it (MAVLink `SCALED_PRESSURE`). Off (`rate_hz = 0`) by default, so that a
//! scenario without one draws and delivers exactly what it did before the barometer existed.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::config_checks::{ConfigError, check_non_negative};
use deckland_flight::types::BaroSample;
use rand::Rng;

/// Barometer noise. With `rate_hz > 0`, typical values are an MS5611-class sensor in hover: about
/// 0.1–0.3 m of white noise per sample at 20–50 Hz and a drift of centimetres a minute.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BaroConfig {
    /// Sample rate, Hz (0: no barometer).
    pub rate_hz: f64,
    /// White noise per sample, m.
    pub noise: f64,
    /// Random-walk drift density, m/√s.
    pub drift_walk: f64,
}

impl Default for BaroConfig {
    fn default() -> Self {
        BaroConfig {
            rate_hz: 0.0,
            noise: 0.2,
            drift_walk: 0.005,
        }
    }
}

impl BaroConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_non_negative(&[
            ("baro.rate_hz", self.rate_hz),
            ("baro.noise", self.noise),
            ("baro.drift_walk", self.drift_walk),
        ])
    }
}

/// The simulated barometer; the config is assumed valid ([`BaroConfig::validate`]).
#[derive(Clone, Debug)]
pub struct Baro {
    cfg: BaroConfig,
    drift: f64,
    next_t: f64,
    last_t: Option<f64>,
    rng: ChaCha8Rng,
}

impl Baro {
    pub fn new(cfg: BaroConfig, seed: u64) -> Self {
        Baro {
            cfg,
            drift: 0.0,
            next_t: 0.0,
            last_t: None,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The sample due at `t` (the first at or after each `1/rate_hz` mark), of a vehicle whose
    /// NED down position is `down`; `None` between samples or without a barometer.
    pub fn sample(&mut self, t: f64, down: f64) -> Option<BaroSample> {
        if self.cfg.rate_hz <= 0.0 || t + 1e-9 < self.next_t {
            return None;
        }
        self.next_t += 1.0 / self.cfg.rate_hz;
        if let Some(dt) = self.last_t.map(|t0| t - t0).filter(|dt| *dt > 0.0) {
            self.drift +=
                self.cfg.drift_walk * dt.sqrt() * self.rng.sample::<f64, _>(StandardNormal);
        }
        self.last_t = Some(t);
        let white = self.cfg.noise * self.rng.sample::<f64, _>(StandardNormal);
        Some(BaroSample {
            t,
            altitude: -down + self.drift + white,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Why: the forecast's height filter is tuned to the barometer's noise, so the simulated one
    /// must have the noise and rate it is configured with. What: 25 Hz over 400 s of a vehicle
    /// at 10 m: 10 000 samples, the white part's σ within 5 % of `noise`, none with no barometer.
    #[test]
    fn samples_at_its_rate_with_its_noise() {
        let cfg = BaroConfig {
            rate_hz: 25.0,
            noise: 0.2,
            drift_walk: 0.0,
        };
        let mut b = Baro::new(cfg.clone(), 7);
        let (mut n, mut s2) = (0, 0.0);
        for k in 0..80_000 {
            if let Some(s) = b.sample(k as f64 * 0.005, -10.0) {
                n += 1;
                s2 += (s.altitude - 10.0).powi(2);
            }
        }
        assert_eq!(n, 10_000);
        let sigma = (s2 / n as f64).sqrt();
        assert!((sigma - 0.2).abs() < 0.01, "σ {sigma}");
        let mut off = Baro::new(BaroConfig::default(), 7);
        assert!((0..1000).all(|k| off.sample(k as f64 * 0.005, -10.0).is_none()));
    }
}
