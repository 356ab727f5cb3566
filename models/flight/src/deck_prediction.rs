//! Deck-motion prediction: the touchdown spot's heave and the deck's roll and pitch, seconds
//! ahead, with an uncertainty, from the estimate history and the IMU.
//!
//! The method is the autoregressive one of the ship-motion prediction literature (Triantafyllou,
//! Bodson & Athans 1983 used a Kalman filter on a fitted ARMA model; Yumori 1981 and the
//! quiescent-period predictors since fit AR models to the recent motion): each channel is sampled
//! at `sample_hz`, the last `window_s` of it detrended (a polynomial of `trend_degree`, by default
//! a quadratic: the vehicle's inertial height, integrated from the accelerometer, drifts with its
//! bias), an AR(`order`) model
//! fitted by Burg's method (Burg 1975; the lattice recursion of Kay & Marple 1981, §III-B), and
//! the model run forward from the newest samples (or, with `observation_noise`, from the state a
//! Kalman filter of the fitted model in companion form gives at the newest sample, as Triantafyllou
//! et al. do). The forecast's σ is the model's covariance carried forward: from the newest
//! samples, the innovation σ times the root sum of squares of the model's first `k`
//! impulse-response terms (Box & Jenkins, §5.1). The commit decision tests it against the
//! touchdown limits. The forecasts of every horizon are tabulated once per sample.
//!
//! Heave is the touchdown spot's height in NED (`down`, m): the vehicle's inertial height from the
//! IMU (specific force rotated, plus gravity, integrated twice) plus the
//! spot's height below the vehicle from the estimate. Roll and pitch are the deck's, from `r_id`.
//! Fixed-size buffers: no allocation after construction.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::frames::{G0, r_to_euler};

/// Samples kept per channel.
pub const MAX_SAMPLES: usize = 512;
/// Largest AR order.
pub const MAX_ORDER: usize = 32;
/// Forecast steps the predictor can look ahead.
pub const MAX_STEPS: usize = 64;
/// Largest reflection coefficient magnitude the fit keeps (a stable model).
const MAX_REFLECTION: f64 = 0.9999;
/// Channels: heave (m, down), roll, pitch (rad).
pub const CHANNELS: usize = 3;
pub const HEAVE: usize = 0;
pub const ROLL: usize = 1;
pub const PITCH: usize = 2;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PredictionConfig {
    /// Rate the channels are sampled at (means over each period), Hz.
    pub sample_hz: f64,
    /// History the model is fitted on, s (at most `MAX_SAMPLES` samples).
    pub window_s: f64,
    /// History needed before anything is predicted, s.
    pub min_history_s: f64,
    /// AR model order (≤ `MAX_ORDER`, less than a quarter of the shortest history).
    pub order: usize,
    /// σ of the noise on each channel's samples that is not deck motion (heave m, roll and
    /// pitch rad: the estimate's error, the IMU's integration error): the forecast starts from
    /// the Kalman-filtered state of the fitted model instead of the raw newest samples, so that
    /// the model does not carry that noise forward. Default 0 (the raw samples). In SS4 it did
    /// not help (2 s ahead: 68 % of the heave's RMS at 0, 68–73 % at 0.02–0.2 m): the error
    /// there is not white.
    #[serde(default)]
    pub observation_noise: [f64; CHANNELS],
    /// Channels modelled as integrated, ARIMA(p, 1, 0) (Box & Jenkins, ch. 4): the AR model is
    /// fitted to the detrended channel's first differences and forecast as their running sum.
    /// Differencing weights the spectrum by frequency, so a slow residual (the heave's IMU
    /// double-integration drift left after the detrend) stops dominating the fit. Needs
    /// `order < MAX_ORDER`. Default none.
    #[serde(default)]
    pub integrated: [bool; CHANNELS],
    /// With a barometer: the time constant of each of the three poles of the baro-inertial
    /// height filter, s (a third-order complementary filter on height, vertical speed and the
    /// accelerometer's vertical bias, as autopilots' altitude filters are: the accelerometer
    /// above `1/τ`, the barometer below it). It bounds the double-integration drift that
    /// otherwise dominates the heave's error. Absent: the IMU's height alone.
    #[serde(default)]
    pub baro_time_constant_s: Option<f64>,
    /// Degree of the polynomial trend taken out of each channel's window before the fit (0 its
    /// mean, 1 a line, 2 a quadratic) and held at its newest value in the forecast. The heave
    /// needs 2 (the IMU's height drifts by a quadratic). Roll and pitch are absolute, but what
    /// suits them depends on their errors: on a few periods of a clean swell a quadratic misses
    /// the mean at the window's end (a 10° roll at 8 s over 40 s: by 1.4° RMS) and that miss is
    /// forecast as motion (the lively paper deck, 1.5 s ahead: roll 43 % of its RMS with 2, 19 %
    /// with 0); over the 20 periods of full scale's 180 s window it makes no measurable
    /// difference (SS4, 2 s ahead: roll 76 % either way). Default `[2, 2, 2]`.
    #[serde(default = "default_trend_degree")]
    pub trend_degree: [usize; CHANNELS],
}

fn default_trend_degree() -> [usize; CHANNELS] {
    [2; CHANNELS]
}

impl PredictionConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.sample_hz.is_finite() && self.sample_hz > 0.0) {
            return Err(format!("sample_hz must be > 0, got {}", self.sample_hz));
        }
        let n = self.window_s * self.sample_hz;
        if !(n.is_finite() && n >= 8.0 && n <= MAX_SAMPLES as f64) {
            return Err(format!(
                "window_s × sample_hz must be between 8 and {MAX_SAMPLES} samples, got {n:.1}"
            ));
        }
        let m = self.min_history_s * self.sample_hz;
        if !(m.is_finite() && m <= n && m >= 4.0 * self.order as f64) {
            return Err(format!(
                "min_history_s × sample_hz ({m:.1} samples) must be at least 4 × order ({}) and \
                 at most the window",
                self.order
            ));
        }
        if self.order < 2 || self.order > MAX_ORDER {
            return Err(format!("order must be 2..={MAX_ORDER}, got {}", self.order));
        }
        if let Some(tau) = self.baro_time_constant_s
            && !(tau.is_finite() && tau >= 0.5)
        {
            return Err(format!("baro_time_constant_s must be ≥ 0.5 s, got {tau}"));
        }
        if self.trend_degree.iter().any(|&d| d > 2) {
            return Err(format!(
                "trend_degree must be 0, 1 or 2 per channel, got {:?}",
                self.trend_degree
            ));
        }
        if self.integrated.iter().any(|&i| i) && self.order >= MAX_ORDER {
            return Err(format!(
                "order must be below {MAX_ORDER} with an integrated channel (its model on the \
                 level is of order + 1), got {}",
                self.order
            ));
        }
        if !self
            .observation_noise
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0)
        {
            return Err(format!(
                "observation_noise must be ≥ 0, got {:?}",
                self.observation_noise
            ));
        }
        Ok(())
    }

    fn samples(&self) -> usize {
        (self.window_s * self.sample_hz).round() as usize
    }
}

/// One channel's forecast at a horizon.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ChannelForecast {
    /// The value (heave: relative to the channel's detrended mean, i.e. the deck's mean height).
    pub value: f64,
    /// Its rate, per s.
    pub rate: f64,
    /// σ of the value and of the rate.
    pub sigma: f64,
    pub sigma_rate: f64,
}

/// A fitted AR model of one channel.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct ArModel {
    /// `x[n] = Σ a[i]·x[n−1−i] + e[n]`.
    a: Vec<f64>,
    /// Innovation variance.
    var: f64,
    /// Quadratic trend `c0 + c1·τ + c2·τ²` of the window (τ in samples from its newest).
    trend: [f64; 3],
    /// The forecast k = 0..=MAX_STEPS samples after the newest (detrended): mean, variance and
    /// the variance of the step from k − 1 to k.
    mean: Vec<f64>,
    var_k: Vec<f64>,
    var_step: Vec<f64>,
    fitted: bool,
}

/// The predictor: sampled channel histories and their fitted models.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DeckPredictor {
    cfg: PredictionConfig,
    period: f64,
    /// Ring buffers, one per channel.
    hist: Vec<[f64; CHANNELS]>,
    head: usize,
    len: usize,
    /// Accumulating the current sample period: sums and count, and its start.
    acc: [f64; CHANNELS],
    acc_n: u32,
    period_start: Option<f64>,
    /// The vehicle's inertial vertical velocity and height (down), integrated from the IMU,
    /// and (with a barometer) the estimated vertical accelerometer bias (down, m/s²).
    w: f64,
    z: f64,
    bias: f64,
    imu_t: Option<f64>,
    /// The barometer's reference: `z = offset − altitude` at its first sample (the height's
    /// level is arbitrary; the filter corrects its drift, not its level), and the last sample's
    /// time.
    baro_offset: Option<f64>,
    baro_t: f64,
    models: Vec<ArModel>,
    /// Scratch for the fit (forward and backward errors, detrended data) and for the Kalman
    /// filter's covariance.
    scratch: Vec<f64>,
    kf: Vec<f64>,
    pub stats: PredictionStats,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PredictionStats {
    pub samples: u64,
    pub fits: u64,
    pub fits_failed: u64,
    pub resets: u64,
    /// Barometer samples taken, and refused (not finite, or not newer than the last).
    pub altitudes: u64,
    pub altitudes_rejected: u64,
}

impl DeckPredictor {
    pub fn new(cfg: &PredictionConfig) -> Result<Self, String> {
        cfg.validate()?;
        let model = ArModel {
            a: vec![0.0; MAX_ORDER],
            mean: vec![0.0; MAX_STEPS + 1],
            var_k: vec![0.0; MAX_STEPS + 1],
            var_step: vec![0.0; MAX_STEPS + 1],
            ..ArModel::default()
        };
        Ok(DeckPredictor {
            cfg: cfg.clone(),
            period: 1.0 / cfg.sample_hz,
            hist: vec![[0.0; CHANNELS]; MAX_SAMPLES],
            head: 0,
            len: 0,
            acc: [0.0; CHANNELS],
            acc_n: 0,
            period_start: None,
            w: 0.0,
            z: 0.0,
            bias: 0.0,
            imu_t: None,
            baro_offset: None,
            baro_t: f64::NEG_INFINITY,
            models: vec![model; CHANNELS],
            scratch: vec![0.0; 3 * MAX_SAMPLES],
            kf: vec![0.0; 2 * MAX_ORDER * MAX_ORDER],
            stats: PredictionStats::default(),
        })
    }

    pub fn config(&self) -> &PredictionConfig {
        &self.cfg
    }

    /// Forgets everything (a new estimate: its history is not the old one's).
    pub fn reset(&mut self) {
        self.head = 0;
        self.len = 0;
        self.acc = [0.0; CHANNELS];
        self.acc_n = 0;
        self.period_start = None;
        self.w = 0.0;
        self.z = 0.0;
        self.bias = 0.0;
        self.imu_t = None;
        self.baro_offset = None;
        self.baro_t = f64::NEG_INFINITY;
        for m in &mut self.models {
            m.fitted = false;
        }
        self.stats.resets += 1;
    }

    /// Integrates one IMU interval into the vehicle's inertial height: `f` the interval's mean
    /// specific force (body axes; a constant bias drifts the height by a quadratic, detrended),
    /// `r_ih` the attitude, at time `t`. A sample seen
    /// already is skipped; a gap over 0.1 s restarts the history (its drift is not smooth).
    pub fn on_imu(&mut self, t: f64, f: &Vector3<f64>, r_ih: &Matrix3<f64>) {
        if !(t.is_finite() && f.iter().all(|v| v.is_finite())) {
            return;
        }
        match self.imu_t {
            Some(t0) if t <= t0 => {}
            Some(t0) if t - t0 < 0.1 => {
                let dt = t - t0;
                let a_down = (r_ih * f).z + G0 - self.bias;
                self.z += self.w * dt + 0.5 * a_down * dt * dt;
                self.w += a_down * dt;
                self.imu_t = Some(t);
            }
            Some(_) => {
                self.reset();
                self.imu_t = Some(t);
            }
            None => self.imu_t = Some(t),
        }
    }

    /// One barometric altitude (m, up, any reference) at time `t`: with `baro_time_constant_s`
    /// set, corrects the IMU's height, vertical speed and vertical bias towards it over the
    /// interval since the previous one (a gap over 1 s corrects nothing: the filter carries on
    /// on the IMU). Returns whether it was taken.
    pub fn on_altitude(&mut self, t: f64, altitude: f64) -> bool {
        let Some(tau) = self.cfg.baro_time_constant_s else {
            return false;
        };
        if !(t.is_finite() && altitude.is_finite()) || t <= self.baro_t {
            self.stats.altitudes_rejected += 1;
            return false;
        }
        let Some(imu_t) = self.imu_t else {
            return false;
        };
        let dt = t - self.baro_t;
        self.baro_t = t;
        self.stats.altitudes += 1;
        // The height at the sample's time, extrapolated from the newest IMU sample.
        let z = self.z + self.w * (t - imu_t);
        let offset = *self.baro_offset.get_or_insert(z + altitude);
        if dt > 1.0 {
            return true;
        }
        // Poles at −1/τ: s³ + L1·s² + L2·s + L3 = (s + 1/τ)³, one Euler step per sample; that
        // step is stable only for intervals well inside τ (it diverges past about τ/2), so a
        // slower barometer corrects over at most τ/5 per sample (a lower bandwidth, not a
        // divergence).
        let dt = dt.min(0.2 * tau);
        let e = (offset - altitude) - z;
        let k = 1.0 / tau;
        self.z += 3.0 * k * e * dt;
        self.w += 3.0 * k * k * e * dt;
        self.bias -= k * k * k * e * dt;
        true
    }

    /// One estimate at time `t`: `spot_below_vehicle` the touchdown spot's NED down-offset from
    /// the vehicle (m), `r_id` deck → NED. Returns whether a new sample closed (and the models
    /// were refitted).
    pub fn on_estimate(&mut self, t: f64, spot_below_vehicle: f64, r_id: &Matrix3<f64>) -> bool {
        if self.imu_t.is_none() || !t.is_finite() || !spot_below_vehicle.is_finite() {
            return false;
        }
        let e = r_to_euler(r_id);
        let v = [self.z + spot_below_vehicle, e.x, e.y];
        if !v.iter().all(|x| x.is_finite()) {
            return false;
        }
        let start = *self.period_start.get_or_insert(t);
        if t - start > 2.0 * self.period {
            // A gap in the estimates: the history no longer has a fixed step.
            self.reset();
            self.imu_t = Some(t);
            self.period_start = Some(t);
        }
        for (a, x) in self.acc.iter_mut().zip(v) {
            *a += x;
        }
        self.acc_n += 1;
        let start = self.period_start.unwrap_or(t);
        if t - start + 1e-9 < self.period {
            return false;
        }
        let n = self.acc_n as f64;
        let sample = self.acc.map(|a| a / n);
        self.acc = [0.0; CHANNELS];
        self.acc_n = 0;
        self.period_start = Some(start + self.period);
        self.head = (self.head + 1) % MAX_SAMPLES;
        self.hist[self.head] = sample;
        self.len = (self.len + 1).min(self.cfg.samples());
        self.stats.samples += 1;
        if self.len as f64 >= self.cfg.min_history_s * self.cfg.sample_hz {
            for c in 0..CHANNELS {
                let ok = self.fit(c);
                self.stats.fits += 1;
                if !ok {
                    self.stats.fits_failed += 1;
                }
            }
        }
        true
    }

    /// Whether anything has been taken in since the last reset.
    pub fn has_history(&self) -> bool {
        self.imu_t.is_some() || self.len > 0
    }

    /// Whether every channel has a model.
    pub fn ready(&self) -> bool {
        self.models.iter().all(|m| m.fitted)
    }

    /// Seconds since the newest closed sample's centre, to add to a horizon measured from now.
    fn age(&self, now: f64) -> f64 {
        match self.period_start {
            Some(s) => (now - s) + 0.5 * self.period,
            None => 0.0,
        }
    }

    /// The forecast of channel `c` at `horizon` seconds after `now` (the time of the newest
    /// estimate), or `None` before a model stands or beyond `MAX_STEPS` samples.
    pub fn forecast(&self, c: usize, now: f64, horizon: f64) -> Option<ChannelForecast> {
        let m = self.models.get(c)?;
        if !m.fitted || !horizon.is_finite() || horizon < 0.0 {
            return None;
        }
        let steps_f = (horizon + self.age(now)) / self.period;
        let k0 = steps_f.floor() as usize;
        if k0 + 2 >= MAX_STEPS {
            return None;
        }
        let frac = steps_f - k0 as f64;
        let value = m.mean[k0] + (m.mean[k0 + 1] - m.mean[k0]) * frac;
        let rate = (m.mean[k0 + 1] - m.mean[k0]) / self.period;
        let sigma = (m.var_k[k0] + (m.var_k[k0 + 1] - m.var_k[k0]) * frac)
            .max(0.0)
            .sqrt();
        let var_rate = m.var_step[k0 + 1].max(0.0);
        // About the trend's value at the newest sample, held: the trend is the mean (roll,
        // pitch) or the IMU's drift (heave), neither of which a deck's motion extrapolates.
        let value = value + m.trend[0];
        Some(ChannelForecast {
            value,
            rate,
            sigma,
            sigma_rate: var_rate.sqrt() / self.period,
        })
    }

    /// The newest closed sample of channel `c` and its centre time, relative to `now`
    /// (negative): a forecast's value less this is the motion from then on.
    pub fn newest(&self, c: usize, now: f64) -> Option<(f64, f64)> {
        (c < CHANNELS && self.len > 0).then(|| (self.sample(c, 0), -self.age(now)))
    }

    fn sample(&self, c: usize, back: usize) -> f64 {
        self.hist[(self.head + MAX_SAMPLES - back) % MAX_SAMPLES][c]
    }

    /// Detrends channel `c`'s window and fits the AR model by Burg's method.
    fn fit(&mut self, c: usize) -> bool {
        let n = self.len;
        let p = self.cfg.order;
        // The trend `c0 + c1·τ + c2·τ²` by least squares on τ = −back (normal equations, 3 × 3),
        // the terms above the channel's degree held at 0 (a unit row and column of their own).
        let degree = self.cfg.trend_degree[c];
        let mut ata = Matrix3::zeros();
        let mut atb = Vector3::zeros();
        for back in 0..n {
            let tau = -(back as f64);
            let mut phi = Vector3::new(1.0, tau, tau * tau);
            for j in degree + 1..3 {
                phi[j] = 0.0;
            }
            ata += phi * phi.transpose();
            atb += phi * self.sample(c, back);
        }
        for j in degree + 1..3 {
            ata[(j, j)] = 1.0;
        }
        let Some(coef) = ata.try_inverse().map(|inv| inv * atb) else {
            return false;
        };
        let (hist, head) = (&self.hist, self.head);
        let (x, rest) = self.scratch.split_at_mut(MAX_SAMPLES);
        let (fwd, bwd) = rest.split_at_mut(MAX_SAMPLES);
        // Oldest first.
        for (i, xi) in x.iter_mut().enumerate().take(n) {
            let back = n - 1 - i;
            let tau = -(back as f64);
            let raw = hist[(head + MAX_SAMPLES - back) % MAX_SAMPLES][c];
            *xi = raw - (coef[0] + coef[1] * tau + coef[2] * tau * tau);
        }
        let m = &mut self.models[c];
        m.trend = [coef[0], coef[1], coef[2]];
        let integrated = self.cfg.integrated[c];
        // The series Burg fits: the detrended level, or its first differences (`nf` of them).
        let nf = if integrated { n - 1 } else { n };
        if integrated {
            for i in 0..nf {
                fwd[i] = x[i + 1] - x[i];
            }
        } else {
            fwd[..n].copy_from_slice(&x[..n]);
        }
        // Burg: forward and backward prediction errors, reflection coefficients.
        let mut var = fwd[..nf].iter().map(|v| v * v).sum::<f64>() / nf as f64;
        if !var.is_finite() {
            m.fitted = false;
            return false;
        }
        if var < 1e-18 {
            // Nothing moves beyond the trend: it is the forecast, exactly.
            m.a.iter_mut().for_each(|v| *v = 0.0);
            m.var = 0.0;
            m.mean.iter_mut().for_each(|v| *v = 0.0);
            m.var_k.iter_mut().for_each(|v| *v = 0.0);
            m.var_step.iter_mut().for_each(|v| *v = 0.0);
            m.fitted = true;
            return true;
        }
        bwd[..nf].copy_from_slice(&fwd[..nf]);
        let mut a = [0.0; MAX_ORDER];
        let mut prev = [0.0; MAX_ORDER];
        for k in 0..p {
            let mut num = 0.0;
            let mut den = 0.0;
            for i in k + 1..nf {
                num += fwd[i] * bwd[i - 1];
                den += fwd[i] * fwd[i] + bwd[i - 1] * bwd[i - 1];
            }
            if den <= 0.0 {
                m.fitted = false;
                return false;
            }
            // |k| ≤ 1 by Cauchy–Schwarz; round-off on a near-deterministic signal can pass it,
            // and a root outside the unit circle makes the forecast explode.
            let refl = (2.0 * num / den).clamp(-MAX_REFLECTION, MAX_REFLECTION);
            // Levinson update of the coefficients (x[n] = Σ a_i x[n−1−i] convention).
            prev[..k].copy_from_slice(&a[..k]);
            a[k] = refl;
            for i in 0..k {
                a[i] = prev[i] - refl * prev[k - 1 - i];
            }
            for i in (k + 1..nf).rev() {
                let f = fwd[i];
                let b = bwd[i - 1];
                fwd[i] = f - refl * b;
                bwd[i] = b - refl * f;
            }
            var *= 1.0 - refl * refl;
        }
        if !(var.is_finite() && var >= 0.0 && a[..p].iter().all(|v| v.is_finite())) {
            m.fitted = false;
            return false;
        }
        // On the level: (1 − φ(B))(1 − B)·x = e is an AR(p + 1) with a unit root.
        let p = if integrated {
            m.a[0] = 1.0 + a[0];
            for i in 1..p {
                m.a[i] = a[i] - a[i - 1];
            }
            m.a[p] = -a[p - 1];
            p + 1
        } else {
            m.a[..p].copy_from_slice(&a[..p]);
            p
        };
        m.var = var;
        let r = self.cfg.observation_noise[c].powi(2);
        let var0 = x[..n].iter().map(|v| v * v).sum::<f64>() / n as f64;
        tabulate(m, p, r, var0, &x[..n], &mut self.kf);
        m.fitted = true;
        true
    }
}

/// The fitted AR(`p`) model in companion form, `X = [x_k … x_{k−p+1}]`, observed as
/// `y = x_k + v` (`var v = r`): a Kalman filter over the window `data` (oldest first) gives the
/// state at the newest sample, from which the model is run forward, its covariance with it,
/// into `m`'s tables. With `r = 0` the state is the newest `p` samples themselves and the tables
/// are the plain AR forecast (its variance the innovation variance times the impulse response's
/// running sum of squares). `kf` holds two `p × p` matrices.
fn tabulate(m: &mut ArModel, p: usize, r: f64, var0: f64, data: &[f64], kf: &mut [f64]) {
    let (cov, tmp) = kf.split_at_mut(MAX_ORDER * MAX_ORDER);
    let at = |i: usize, j: usize| i * MAX_ORDER + j;
    let a = &m.a[..p];
    let q = m.var;
    let mut x = [0.0; MAX_ORDER];
    for i in 0..p {
        for j in 0..p {
            cov[at(i, j)] = if i == j { var0 } else { 0.0 };
        }
    }
    // P ← F P Fᵀ + Q, and X ← F X.
    let predict = |x: &mut [f64; MAX_ORDER], cov: &mut [f64], tmp: &mut [f64]| {
        let next: f64 = (0..p).map(|i| a[i] * x[i]).sum();
        x.copy_within(0..p - 1, 1);
        x[0] = next;
        // tmp = F P: row 0 = Σ a_i P[i, ·], row i = P[i − 1, ·].
        for j in 0..p {
            tmp[at(0, j)] = (0..p).map(|i| a[i] * cov[at(i, j)]).sum();
        }
        for i in 1..p {
            for j in 0..p {
                tmp[at(i, j)] = cov[at(i - 1, j)];
            }
        }
        // P = tmp Fᵀ: column 0 = Σ_j tmp[·, j] a_j, column j = tmp[·, j − 1].
        for i in 0..p {
            cov[at(i, 0)] = (0..p).map(|j| tmp[at(i, j)] * a[j]).sum();
            for j in 1..p {
                cov[at(i, j)] = tmp[at(i, j - 1)];
            }
        }
        cov[at(0, 0)] += q;
    };
    for (k, &y) in data.iter().enumerate() {
        if k > 0 {
            predict(&mut x, cov, tmp);
        }
        let s = cov[at(0, 0)] + r;
        if s <= 0.0 || !s.is_finite() {
            continue;
        }
        let innov = y - x[0];
        // K = P[·, 0] / s; X += K·innov; P −= K·P[0, ·].
        let mut gain = [0.0; MAX_ORDER];
        for i in 0..p {
            gain[i] = cov[at(i, 0)] / s;
            x[i] += gain[i] * innov;
        }
        for i in 0..p {
            for j in 0..p {
                tmp[at(i, j)] = cov[at(i, j)] - gain[i] * cov[at(0, j)];
            }
        }
        for i in 0..p {
            for j in 0..p {
                // Symmetrised against round-off.
                cov[at(i, j)] = 0.5 * (tmp[at(i, j)] + tmp[at(j, i)]);
            }
        }
    }
    for k in 0..=MAX_STEPS {
        if k > 0 {
            predict(&mut x, cov, tmp);
        }
        m.mean[k] = x[0];
        m.var_k[k] = cov[at(0, 0)].max(0.0);
        // The step from k − 1 to k: x_k − x_{k−1} = X[0] − X[1].
        m.var_step[k] = (cov[at(0, 0)] + cov[at(1, 1)] - 2.0 * cov[at(0, 1)]).max(0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> PredictionConfig {
        PredictionConfig {
            sample_hz: 4.0,
            window_s: 60.0,
            min_history_s: 20.0,
            order: 16,
            observation_noise: [0.0; 3],
            integrated: [false; 3],
            baro_time_constant_s: None,
            trend_degree: [2; 3],
        }
    }

    /// Heave forecasts 2 s ahead over 400 s of a hovering vehicle above `heave(t)` (plus a
    /// little white noise on each estimate): RMS error, the signal's RMS and the mean error in σ.
    fn heave_forecast_errors(
        cfg: &PredictionConfig,
        heave: impl Fn(f64) -> f64,
    ) -> (f64, f64, f64) {
        let mut p = DeckPredictor::new(cfg).unwrap();
        let mut rng = 12345u64;
        let mut noise = || {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.02
        };
        let level = Matrix3::identity();
        let hover = Vector3::new(0.0, 0.0, -G0);
        let dt = 0.005;
        let (mut se, mut ss, mut sz, mut n) = (0.0, 0.0, 0.0, 0);
        let mut pending: Vec<(f64, f64, f64)> = Vec::new();
        for i in 0..(500.0 / dt) as usize {
            let t = i as f64 * dt;
            // A hovering vehicle (no inertial motion) over the heaving spot.
            p.on_imu(t, &hover, &level);
            p.on_estimate(t, heave(t) + noise(), &level);
            if i % 100 == 0 && t > 60.0 && p.ready() {
                let f = p.forecast(HEAVE, t, 2.0).unwrap();
                // The motion from the newest sample on, against the truth's.
                let (z0, dt0) = p.newest(HEAVE, t).unwrap();
                pending.push((t + 2.0, f.value - z0 + heave(t + dt0), f.sigma));
            }
            while let Some(&(tt, v, s)) = pending.first() {
                if tt > t {
                    break;
                }
                let e = v - heave(tt);
                se += e * e;
                ss += heave(tt).powi(2);
                sz += (e / s).powi(2);
                n += 1;
                pending.remove(0);
            }
        }
        assert!(n > 100, "{n} forecasts, {:?}", p.stats);
        let n = n as f64;
        ((se / n).sqrt(), (ss / n).sqrt(), (sz / n).sqrt())
    }

    fn swells(t: f64) -> f64 {
        0.8 * (0.71 * t).sin() + 0.4 * (0.55 * t + 1.0).sin() + 0.3 * (0.9 * t + 2.0).sin()
    }

    /// Why: the forecast is only worth its σ if, on a sea-like signal (three incommensurate
    /// swells plus noise), it beats "no change" by far at 2 s and its σ covers its error. What:
    /// heave forecasts 2 s ahead over 400 s: RMS error under 30 % of the signal's RMS, and
    /// between 0.5 and 2 σ on average, for the plain and the integrated model.
    #[test]
    fn a_multi_swell_heave_is_forecast_two_seconds_ahead() {
        for integrated in [false, true] {
            let c = PredictionConfig {
                integrated: [integrated, false, false],
                ..cfg()
            };
            let (rms_e, rms, z) = heave_forecast_errors(&c, swells);
            eprintln!("integrated {integrated}: RMS error {rms_e:.3} m of {rms:.3} m, {z:.2} σ");
            assert!(rms_e < 0.3 * rms, "RMS error {rms_e:.3} against {rms:.3}");
            assert!((0.5..2.0).contains(&z), "errors {z:.2} σ on average");
        }
    }

    /// Why: the heave forecast's error is mostly the IMU's double-integration drift, and the
    /// barometer is there to bound it. What: a vehicle moving vertically (a 1 m, 0.5 rad/s
    /// sinusoid) under a 0.05 m/s² accelerometer bias, for 300 s: the IMU alone drifts by
    /// kilometres; with a 25 Hz barometer (0.2 m of noise) and 3 s poles the height stays within
    /// 0.15 m of the truth (from its first sample on), the bias is learnt within 0.005 m/s², and
    /// samples out of order or not finite are refused and counted; a 1 Hz barometer on 0.5 s
    /// poles stays bounded.
    #[test]
    fn a_barometer_bounds_the_height_drift() {
        let run = |tau: Option<f64>, every: usize| {
            let c = PredictionConfig {
                baro_time_constant_s: tau,
                ..cfg()
            };
            let mut p = DeckPredictor::new(&c).unwrap();
            let level = Matrix3::identity();
            let mut rng = 99u64;
            let mut gauss = || {
                // Sum of 12 uniforms: near-normal, σ 1.
                (0..12)
                    .map(|_| {
                        rng = rng
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        (rng >> 11) as f64 / (1u64 << 53) as f64
                    })
                    .sum::<f64>()
                    - 6.0
            };
            let (dt, bias) = (0.005, 0.05);
            let down = |t: f64| (0.5 * t).sin();
            let mut worst: f64 = 0.0;
            for i in 0..(300.0 / dt) as usize {
                let t = i as f64 * dt;
                // Specific force down is a_down − g; the accelerometer reads it plus its bias.
                let a_down = -0.25 * (0.5 * t).sin();
                p.on_imu(t, &Vector3::new(0.0, 0.0, a_down - G0 + bias), &level);
                if i % every == 0 {
                    p.on_altitude(t, -down(t) + 0.2 * gauss());
                }
                // The height's level is the barometer's reference (the IMU's own start, 0,
                // without one): z = offset − altitude.
                if t > 60.0 {
                    let off = p.baro_offset.unwrap_or(0.0);
                    worst = worst.max((p.z - off - down(t)).abs());
                }
            }
            (worst, p.bias, p.stats)
        };
        let (drift, _, _) = run(None, 8);
        assert!(drift > 1000.0, "the IMU alone drifts {drift:.1} m");
        let (err, b, stats) = run(Some(3.0), 8);
        assert!(err < 0.15, "baro-inertial height off by {err:.3} m");
        assert!((b - 0.05).abs() < 0.005, "bias {b}");
        assert_eq!(stats.altitudes, 7500);
        // A barometer slow for its poles (1 Hz against τ 0.5 s, where one Euler step per sample
        // would diverge) corrects less per sample but stays bounded.
        let (slow, _, _) = run(Some(0.5), 200);
        assert!(slow < 5.0, "1 Hz barometer, τ 0.5 s: off by {slow:.2} m");
        let mut p = DeckPredictor::new(&PredictionConfig {
            baro_time_constant_s: Some(3.0),
            trend_degree: [2; 3],
            ..cfg()
        })
        .unwrap();
        p.on_imu(0.0, &Vector3::new(0.0, 0.0, -G0), &Matrix3::identity());
        assert!(p.on_altitude(1.0, 5.0));
        assert!(!p.on_altitude(1.0, 5.0) && !p.on_altitude(2.0, f64::NAN));
        assert_eq!(p.stats.altitudes_rejected, 2);
    }

    /// Why: a quadratic detrend on a channel that does not drift misses the channel's mean at the
    /// window's end when the window holds only a few periods, and the forecast carries that miss
    /// as motion. What: a single clean swell (0.1 m at 6 s) over a 40 s window, 2 s ahead: the
    /// mean taken out (`trend_degree` 0) forecasts it at least twice as well as the quadratic, and
    /// a degree above 2 is refused by name.
    #[test]
    fn a_channel_without_drift_is_detrended_by_its_mean() {
        let swell = |t: f64| 0.1 * (std::f64::consts::TAU * t / 6.0).sin();
        let errors = |degree: usize| {
            let c = PredictionConfig {
                window_s: 40.0,
                min_history_s: 16.0,
                trend_degree: [degree, 2, 2],
                ..cfg()
            };
            heave_forecast_errors(&c, swell)
        };
        let (quadratic, rms, _) = errors(2);
        let (mean, _, z) = errors(0);
        eprintln!(
            "RMS error of {rms:.3} m: quadratic {quadratic:.4} m, mean {mean:.4} m ({z:.2} σ)"
        );
        assert!(
            mean < 0.5 * quadratic,
            "mean {mean:.4} m, quadratic {quadratic:.4} m"
        );
        let c = PredictionConfig {
            trend_degree: [3, 2, 2],
            ..cfg()
        };
        assert!(DeckPredictor::new(&c).unwrap_err().contains("trend_degree"));
    }

    #[test]
    fn an_integrated_model_needs_room_for_its_order() {
        let c = PredictionConfig {
            order: MAX_ORDER,
            min_history_s: 40.0,
            integrated: [true, false, false],
            ..cfg()
        };
        assert!(DeckPredictor::new(&c).unwrap_err().contains("integrated"));
    }

    #[test]
    fn bad_configs_are_named() {
        let mut c = cfg();
        c.order = 0;
        assert!(DeckPredictor::new(&c).unwrap_err().contains("order"));
        let mut c = cfg();
        c.window_s = 1000.0;
        assert!(DeckPredictor::new(&c).unwrap_err().contains("window_s"));
    }
}
