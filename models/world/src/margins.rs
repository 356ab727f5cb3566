//! Stability margins of the closed loop as it is flown: the actual flight core (estimator,
//! guidance, control) and the simulated vehicle, linearised by finite differences around a hover
//! and broken at the autopilot's input, one command channel at a time.
//!
//! The scenario is made noise-free and still (stationary deck, ideal IMU, exact centroids, no
//! wind, no vibration), so that the flight is deterministic. The vehicle starts at the scenario's
//! nominal start; the operator enables autonomy and aborts at once, so that the abort holds the
//! vehicle over the deck on the trusted estimate: the follower's feedback (springs, dampers,
//! integral action, drag measurement, thrust scale) around a fixed point. After it has settled,
//! two flights are compared from the same start: a nominal one and one whose command channel `c`
//! carries an added multisine `d` (small sinusoids on the bins of a window of [`WINDOW_S`], whose
//! frequencies are whole multiples of both the 200 Hz IMU and the 30 Hz camera periods). With `y`
//! the flight core's command and `u = y + d` the command applied, the broken loop's frequency
//! response is `L(jω) = −ΔY/ΔU` on each bin (the differences between the two flights, over the
//! last window, after the transient has died out in the first): a closed-loop measurement, valid
//! although the open loop has integrators.
//!
//! From `L`: the gain crossovers (`|L| = 1`) give the phase margin and the delay margin
//! (`PM/ω_c`, the pure delay the loop tolerates); the phase crossovers (`∠L = −180°`) above give the
//! gain margin (how much the loop gain may grow) and those with `|L| > 1` below the lower gain
//! margin (how much it may shrink: integral action makes the loop conditionally stable).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::deck::{DeckMotionConfig, StationaryDeckConfig};
use super::imu::ImuConfig;
use super::runner::{Lockstep, RunError, RunOptions};
use super::scenario::{CameraModel, Scenario};
use deckland_flight::types::{Command, CommandMode, OperatorCommand};

/// Length of the measured window, s: 8000 IMU ticks and 1200 frames.
pub const WINDOW_S: f64 = 40.0;
/// Hover before the injection starts, s after the abort.
const SETTLE_S: f64 = 15.0;

/// A command channel the loop is broken at.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Channel {
    Roll,
    Pitch,
    Thrust,
}

impl Channel {
    pub const ALL: [Channel; 3] = [Channel::Roll, Channel::Pitch, Channel::Thrust];

    pub fn name(&self) -> &'static str {
        match self {
            Channel::Roll => "roll",
            Channel::Pitch => "pitch",
            Channel::Thrust => "thrust",
        }
    }

    fn value(&self, c: &Command) -> f64 {
        match self {
            Channel::Roll => c.roll,
            Channel::Pitch => c.pitch,
            Channel::Thrust => c.thrust,
        }
    }

    fn value_mut<'a>(&self, c: &'a mut Command) -> &'a mut f64 {
        match self {
            Channel::Roll => &mut c.roll,
            Channel::Pitch => &mut c.pitch,
            Channel::Thrust => &mut c.thrust,
        }
    }
}

/// One point of the broken loop's frequency response.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct ResponsePoint {
    /// rad/s.
    pub omega: f64,
    pub magnitude: f64,
    /// `∠L`, deg, in (−180, 180].
    pub phase_deg: f64,
}

/// The margins of one broken loop.
#[derive(Clone, Debug, Serialize)]
pub struct LoopMargins {
    pub channel: Channel,
    /// Gain crossover frequency (the lowest, if several), rad/s.
    pub crossover_rad_s: f64,
    /// Smallest phase margin over the gain crossovers, deg.
    pub phase_margin_deg: f64,
    /// Smallest delay margin over the gain crossovers, s.
    pub delay_margin_s: f64,
    /// How much the loop gain may grow, dB (infinite: no phase crossover above).
    pub gain_margin_db: f64,
    /// How much the loop gain may shrink, dB (infinite: no phase crossover with |L| > 1).
    pub lower_gain_margin_db: f64,
    pub response: Vec<ResponsePoint>,
}

#[derive(Debug, thiserror::Error)]
pub enum MarginError {
    #[error(transparent)]
    Run(#[from] RunError),
    #[error("t = {t:.3} s: {what}")]
    NotClosed { t: f64, what: String },
    #[error(
        "no gain crossover between {lo:.3} and {hi:.1} rad/s (|L| from {mag_lo:.3e} to {mag_hi:.3e})"
    )]
    NoCrossover {
        lo: f64,
        hi: f64,
        mag_lo: f64,
        mag_hi: f64,
    },
}

/// The scenario made still and noise-free for the linearisation, at its nominal start.
pub fn linearisation_scenario(sc: &Scenario) -> Scenario {
    let mut s = sc.clone();
    let heading = match &sc.deck {
        DeckMotionConfig::Stationary(d) => d.yaw_deg,
        DeckMotionConfig::Stewart(d) => d.yaw_deg,
        DeckMotionConfig::IrregularSea(d) => d.heading_deg,
    };
    s.deck = DeckMotionConfig::Stationary(StationaryDeckConfig {
        position: [0.0; 3],
        yaw_deg: heading,
    });
    s.imu = ImuConfig {
        rate_hz: sc.imu.rate_hz,
        ..ImuConfig::ideal()
    };
    s.camera.pixel_noise = 0.0;
    s.camera.spurious_per_frame = 0.0;
    s.camera.dropout_prob = 0.0;
    s.sim.camera = CameraModel::Geometric;
    s.wind = Default::default();
    s.vehicle.gyro_vibration = 0.0;
    s.start.position_sigma = [0.0; 3];
    s.start.yaw_sigma_deg = 0.0;
    s.start.deck_time_offset_max = 0.0;
    // The abort holds for good: no retry, and the runner does not end the flight for it.
    s.phases.max_retries = 0;
    s.phases.retry_settle_s = 1e9;
    s.sim.duration = s.sim.autonomy_at + 1.0 + SETTLE_S + 2.0 * WINDOW_S + 1.0;
    s
}

/// Bins of the multisine: about 40, log-spaced from 1 to 800 (0.157 to 126 rad/s).
fn bins() -> Vec<usize> {
    let mut out: Vec<usize> = Vec::new();
    for i in 0..48 {
        let k = (800f64.powf(i as f64 / 47.0)).round() as usize;
        if out.last() != Some(&k) {
            out.push(k);
        }
    }
    out
}

/// The per-tick values of `channel` (the flight core's command `y` and the applied `u`), over
/// the flight, with a multisine of total amplitude `amplitude` added from `t0` (none if 0).
fn fly(
    sc: &Scenario,
    channel: Channel,
    amplitude: f64,
    t0: f64,
    bins: &[usize],
    phases: &[f64],
) -> Result<(Vec<f64>, Vec<f64>), MarginError> {
    let mut ls = Lockstep::new(
        sc,
        RunOptions {
            seed: 1,
            record: false,
            keep_commands: false,
        },
    )?;
    let abort_at = sc.sim.autonomy_at + 0.5;
    ls.advance(abort_at);
    ls.core.on_operator(OperatorCommand::Abort);
    let per_bin = amplitude / (bins.len() as f64).sqrt();
    let window = WINDOW_S;
    let (mut ys, mut us) = (Vec::new(), Vec::new());
    let mut fault = None;
    let end = t0 + 2.0 * window;
    while ls.time() < end && !ls.is_finished() {
        ls.step_with(&mut |t, c| {
            if t < t0 - 1e-9 {
                return;
            }
            if c.mode != CommandMode::Attitude && fault.is_none() {
                fault = Some(MarginError::NotClosed {
                    t,
                    what: format!("the flight core commands {:?}, not an attitude", c.mode),
                });
            }
            let y = channel.value(c);
            let tau = t - t0;
            let d: f64 = bins
                .iter()
                .zip(phases)
                .map(|(&k, &ph)| {
                    (std::f64::consts::TAU * k as f64 * tau / window + ph).sin() * per_bin
                })
                .sum();
            *channel.value_mut(c) = y + d;
            ys.push(y);
            us.push(y + d);
        });
        if let Some(f) = fault.take() {
            return Err(f);
        }
    }
    if ls.is_finished() {
        return Err(MarginError::NotClosed {
            t: ls.time(),
            what: "the flight ended (contact or time limit) during the measurement".into(),
        });
    }
    Ok((ys, us))
}

/// DFT of the last `n` samples of `x` at bin `k` of an `n`-sample window.
fn dft(x: &[f64], n: usize, k: usize) -> (f64, f64) {
    let x = &x[x.len() - n..];
    let (mut re, mut im) = (0.0, 0.0);
    for (i, v) in x.iter().enumerate() {
        let a = -std::f64::consts::TAU * (k * i % n) as f64 / n as f64;
        re += v * a.cos();
        im += v * a.sin();
    }
    (re, im)
}

/// The broken loop's margins at `channel`, with a multisine of total amplitude `amplitude`
/// (rad for roll and pitch, N for thrust).
pub fn loop_margins(
    sc: &Scenario,
    channel: Channel,
    amplitude: f64,
) -> Result<LoopMargins, MarginError> {
    let lin = linearisation_scenario(sc);
    let t0 = lin.sim.autonomy_at + 0.5 + SETTLE_S;
    let bins = bins();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let phases: Vec<f64> = bins
        .iter()
        .map(|_| rng.random_range(0.0..std::f64::consts::TAU))
        .collect();
    let (y0, u0) = fly(&lin, channel, 0.0, t0, &bins, &phases)?;
    let (y1, u1) = fly(&lin, channel, amplitude, t0, &bins, &phases)?;
    let n = (WINDOW_S * lin.imu.rate_hz).round() as usize;
    let len = y0.len().min(y1.len());
    let dy: Vec<f64> = (0..len).map(|i| y1[i] - y0[i]).collect();
    let du: Vec<f64> = (0..len).map(|i| u1[i] - u0[i]).collect();
    let response: Vec<ResponsePoint> = bins
        .iter()
        .map(|&k| {
            let (yr, yi) = dft(&dy, n, k);
            let (ur, ui) = dft(&du, n, k);
            // L = −Y/U.
            let den = ur * ur + ui * ui;
            let lr = -(yr * ur + yi * ui) / den;
            let li = -(yi * ur - yr * ui) / den;
            ResponsePoint {
                omega: std::f64::consts::TAU * k as f64 / WINDOW_S,
                magnitude: lr.hypot(li),
                phase_deg: li.atan2(lr).to_degrees(),
            }
        })
        .collect();
    margins_of(channel, response)
}

/// `a` wrapped into (−180, 180].
fn wrap_deg(a: f64) -> f64 {
    let w = (a + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 { 180.0 } else { w }
}

/// Margins from a sampled frequency response (ascending ω), interpolating between samples in
/// `log ω`.
pub fn margins_of(
    channel: Channel,
    response: Vec<ResponsePoint>,
) -> Result<LoopMargins, MarginError> {
    let lerp = |a: f64, b: f64, s: f64| a + (b - a) * s;
    let mut crossovers = Vec::new();
    let mut gm = f64::INFINITY;
    let mut lower_gm = f64::INFINITY;
    for w in response.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let (la, lb) = (a.magnitude.ln(), b.magnitude.ln());
        // Phase relative to −180°, unwrapped across the pair.
        let pa = wrap_deg(a.phase_deg + 180.0);
        let pb = pa + wrap_deg(b.phase_deg - a.phase_deg);
        if (la >= 0.0) != (lb >= 0.0) {
            let s = la / (la - lb);
            let omega = (lerp(a.omega.ln(), b.omega.ln(), s)).exp();
            let pm = wrap_deg(lerp(pa, pb, s));
            crossovers.push((omega, pm));
        }
        if (pa >= 0.0) != (pb >= 0.0) && pa.abs() < 90.0 && pb.abs() < 90.0 {
            let s = pa / (pa - pb);
            let mag_db = 20.0 * lerp(la, lb, s) / std::f64::consts::LN_10;
            if mag_db < 0.0 {
                gm = gm.min(-mag_db);
            } else {
                lower_gm = lower_gm.min(mag_db);
            }
        }
    }
    let (first, last) = (&response[0], &response[response.len() - 1]);
    if crossovers.is_empty() {
        return Err(MarginError::NoCrossover {
            lo: first.omega,
            hi: last.omega,
            mag_lo: first.magnitude,
            mag_hi: last.magnitude,
        });
    }
    let pm = crossovers.iter().map(|c| c.1).fold(f64::INFINITY, f64::min);
    let dm = crossovers
        .iter()
        .map(|&(w, pm)| (pm.max(0.0)).to_radians() / w)
        .fold(f64::INFINITY, f64::min);
    Ok(LoopMargins {
        channel,
        crossover_rad_s: crossovers[0].0,
        phase_margin_deg: pm,
        delay_margin_s: dm,
        gain_margin_db: gm,
        lower_gain_margin_db: lower_gm,
        response,
    })
}

/// The injection amplitude for a channel at this scenario's scale: 0.2° of roll or pitch, 0.2 %
/// of the hover thrust.
pub fn default_amplitude(sc: &Scenario, channel: Channel) -> f64 {
    match channel {
        Channel::Roll | Channel::Pitch => 0.2f64.to_radians(),
        Channel::Thrust => 0.002 * sc.vehicle.hover_thrust(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A known loop, `L(s) = K·e^{−sT}/(s(τs + 1))`: the extraction finds its margins.
    #[test]
    fn margins_of_a_known_loop() {
        let (k, tau, delay) = (2.0, 0.1, 0.05);
        let response: Vec<ResponsePoint> = (0..400)
            .map(|i| {
                let omega = 0.1 * 1000f64.powf(i as f64 / 399.0);
                let mag = k / (omega * (1.0 + (tau * omega).powi(2)).sqrt());
                let phase =
                    -90.0 - (tau * omega).atan().to_degrees() - (omega * delay).to_degrees();
                ResponsePoint {
                    omega,
                    magnitude: mag,
                    phase_deg: wrap_deg(phase),
                }
            })
            .collect();
        let m = margins_of(Channel::Roll, response).unwrap();
        // |L| = 1: ω²(1 + τ²ω²) = K².
        let wc = (((1.0 + 4.0 * (tau * k).powi(2)).sqrt() - 1.0) / (2.0 * tau * tau)).sqrt();
        let pm = 90.0 - (tau * wc).atan().to_degrees() - (wc * delay).to_degrees();
        assert!(
            (m.crossover_rad_s / wc - 1.0).abs() < 1e-3,
            "{}",
            m.crossover_rad_s
        );
        assert!(
            (m.phase_margin_deg - pm).abs() < 0.05,
            "{}",
            m.phase_margin_deg
        );
        assert!((m.delay_margin_s - pm.to_radians() / wc).abs() < 1e-3);
        // Phase crossover: 90° = atan(τω) + ωT, found by bisection.
        let (mut lo, mut hi) = (1.0, 100.0);
        for _ in 0..100 {
            let w: f64 = 0.5 * (lo + hi);
            if (tau * w).atan() + w * delay < std::f64::consts::FRAC_PI_2 {
                lo = w;
            } else {
                hi = w;
            }
        }
        let w180 = lo;
        let gm = -20.0 * (k / (w180 * (1.0 + (tau * w180).powi(2)).sqrt())).log10();
        assert!(
            (m.gain_margin_db - gm).abs() < 0.05,
            "{} vs {gm}",
            m.gain_margin_db
        );
        assert!(m.lower_gain_margin_db.is_infinite());
    }

    #[test]
    fn wrapping() {
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(-540.0), 180.0);
        assert!((wrap_deg(-270.0) - 90.0).abs() < 1e-12);
    }
}
