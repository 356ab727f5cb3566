//! The FMU's model: the variable values, the flight core built from the parameters, and one
//! communication step. Pure Rust (the C ABI is in [`crate::fmi2`]), so it is tested natively.
//!
//! A step at communication point `t`, in the order the lockstep runner uses: a new frame (when
//! `frame.counter` changed) is fused; then the operator inputs (an `autonomy.enable` change, a
//! rising `estimator.reset`); then the IMU sample stamped `t` and the autopilot's `landed` (with
//! `baro.altitude` as a barometer sample at `t` when `baro.counter` changed); then
//! guidance and control at `t`, whose command and estimate are the outputs.

use arrayvec::ArrayVec;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use deckland_flight::phases::{Phase, PhaseEvent};
use deckland_flight::types::{
    AutopilotStatus, BaroSample, CommandMode, Detection, Frame, ImuSample,
    MAX_DETECTIONS as FRAME_MAX, OperatorCommand,
};
use deckland_flight::{FlightConfig, FlightCore};

use crate::vars::{MAX_DETECTIONS, MAX_MARKERS, STATE_NAMES, Table, Values};

/// The flight configuration in `resources/flight.toml` (the flight FMU's).
pub fn load_config(dir: &std::path::Path) -> Result<FlightConfig, String> {
    let p = dir.join("flight.toml");
    let text = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))?;
    toml::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))
}

/// Value references the step uses, looked up once.
#[derive(Clone, Copy, Debug)]
struct Refs {
    force: usize,
    gyro: usize,
    quat: usize,
    t_capture: usize,
    rate_interval: usize,
    det: usize,
    counter: usize,
    det_valid: usize,
    autonomy: usize,
    reset: usize,
    landed: usize,
    baro_altitude: usize,
    baro_counter: usize,
    estimate: usize,
    sigma: usize,
    command: usize,
    setpoint: usize,
    nis: usize,
    phase: usize,
    mode: usize,
    estimate_valid: usize,
    panic: usize,
}

/// Values, the core and the edge detectors: everything an FMU state snapshot holds.
#[derive(Clone, Debug)]
pub struct Model {
    pub values: Values,
    core: Option<FlightCore>,
    last_counter: i32,
    last_baro_counter: i32,
    last_autonomy: bool,
    last_reset: bool,
    refs: Refs,
    base: FlightConfig,
    /// IMU samples the core rejected (non-finite, out of range, out of order).
    pub imu_rejected: u64,
    /// The newest phase change (its reason and what its decision saw), for the logger.
    pub last_event: Option<PhaseEvent>,
}

pub fn phase_index(p: Phase) -> i32 {
    match p {
        Phase::Idle => 0,
        Phase::Tracking => 1,
        Phase::Approach => 2,
        Phase::Touchdown => 3,
        Phase::Landed => 4,
        Phase::Abort => 5,
        Phase::Waiting => 6,
    }
}

impl Model {
    /// The model with every variable at its start value.
    pub fn new(base: FlightConfig) -> Self {
        let t = Table::new(&base);
        let r = |n: &str| t.vr(n) as usize;
        let refs = Refs {
            force: r("imu.specific_force.x"),
            gyro: r("imu.gyro.x"),
            quat: r("attitude.qw"),
            t_capture: r("frame.t_capture"),
            rate_interval: r("frame.rate_interval"),
            det: r("det0.azimuth"),
            counter: r("frame.counter"),
            det_valid: r("det0.valid"),
            autonomy: r("autonomy.enable"),
            reset: r("estimator.reset"),
            landed: r("autopilot.landed"),
            baro_altitude: r("baro.altitude"),
            baro_counter: r("baro.counter"),
            estimate: r("estimate.x"),
            sigma: r("sigma.x"),
            command: r("command.thrust"),
            setpoint: r("setpoint.position.x"),
            nis: r("nis"),
            phase: r("phase"),
            mode: r("command.mode"),
            estimate_valid: r("estimate.valid"),
            panic: r("test.panic_in_do_step"),
        };
        let mut m = Model {
            values: t.values(),
            core: None,
            last_counter: 0,
            last_baro_counter: 0,
            last_autonomy: false,
            last_reset: false,
            refs,
            base,
            imu_rejected: 0,
            last_event: None,
        };
        m.values.reals[m.refs.nis] = f64::NAN;
        m
    }

    /// The flight configuration the parameters describe.
    pub fn config(&self) -> Result<FlightConfig, String> {
        let t = Table::new(&self.base);
        let g = |n: &str| self.values.reals[t.vr(n) as usize];
        let mut c = self.base.clone();
        c.vehicle_mass = g("vehicle.mass");
        c.guidance.k = g("guidance.k");
        c.guidance.t_g = g("guidance.t_g");
        for (i, a) in ["x", "y", "z"].iter().enumerate() {
            c.control.k[i] = g(&format!("control.k.{a}"));
            c.control.b[i] = g(&format!("control.b.{a}"));
            c.mount.position[i] = g(&format!("camera.mount.{a}"));
        }
        for (i, a) in ["roll", "pitch", "yaw"].iter().enumerate() {
            c.mount.tilt_deg[i] = g(&format!("camera.tilt.{a}"));
        }
        let n = self.values.ints[t.vr("markers.count") as usize];
        if !(3..=MAX_MARKERS as i32).contains(&n) {
            return Err(format!("markers.count = {n}: must be 3 to {MAX_MARKERS}"));
        }
        c.markers = (0..n as usize)
            .map(|m| {
                let p = |a: &str| g(&format!("marker{m}.{a}"));
                [p("x"), p("y"), p("z")]
            })
            .collect();
        c.estimator.sigma_bearing = g("estimator.sigma_bearing");
        c.estimator.sigma_bearing_rate = g("estimator.sigma_bearing_rate");
        c.estimator.init_min_markers = c.estimator.init_min_markers.min(c.markers.len());
        Ok(c)
    }

    /// Builds the flight core from the parameters (at the end of initialisation).
    pub fn build(&mut self) -> Result<(), String> {
        let c = self.config()?;
        self.core = Some(FlightCore::new(&c).map_err(|e| e.to_string())?);
        self.last_counter = self.values.ints[self.refs.counter];
        self.last_baro_counter = self.values.ints[self.refs.baro_counter];
        self.last_autonomy = false;
        self.last_reset = self.values.bools[self.refs.reset];
        Ok(())
    }

    /// One communication step at `t` (see the module documentation).
    pub fn step(&mut self, t: f64) -> Result<(), String> {
        let rf = self.refs;
        if self.values.bools[rf.panic] {
            panic!("test.panic_in_do_step is set");
        }
        let baro = self.baro_sample(t);
        let core = self.core.as_mut().ok_or("the flight core is not built")?;
        let counter = self.values.ints[rf.counter];
        if counter != self.last_counter {
            self.last_counter = counter;
            let mut detections = ArrayVec::<Detection, FRAME_MAX>::new();
            for i in 0..MAX_DETECTIONS {
                if !self.values.bools[rf.det_valid + 2 * i] {
                    continue;
                }
                let d = &self.values.reals[rf.det + 4 * i..rf.det + 4 * i + 4];
                detections.push(Detection {
                    azimuth: d[0],
                    depression: d[1],
                    rate: self.values.bools[rf.det_valid + 2 * i + 1].then_some([d[2], d[3]]),
                    size_rad: None,
                });
            }
            let interval = self.values.reals[rf.rate_interval];
            core.on_frame(&Frame {
                t_capture: self.values.reals[rf.t_capture],
                seq: counter as u64,
                detections,
                rate_interval: (interval.is_finite() && interval > 0.0).then_some(interval),
            });
        }
        let autonomy = self.values.bools[rf.autonomy];
        if autonomy != self.last_autonomy {
            self.last_autonomy = autonomy;
            core.on_operator(if autonomy {
                OperatorCommand::EnableAutonomy
            } else {
                OperatorCommand::DisableAutonomy
            });
        }
        let reset = self.values.bools[rf.reset];
        if reset && !self.last_reset {
            core.on_operator(OperatorCommand::ResetEstimator);
        }
        self.last_reset = reset;
        let v3 = |i: usize| {
            Vector3::new(
                self.values.reals[i],
                self.values.reals[i + 1],
                self.values.reals[i + 2],
            )
        };
        let q = &self.values.reals[rf.quat..rf.quat + 4];
        let sample = ImuSample {
            t,
            specific_force: v3(rf.force),
            gyro: v3(rf.gyro),
            attitude: UnitQuaternion::new_unchecked(Quaternion::new(q[0], q[1], q[2], q[3])),
        };
        // A non-unit quaternion is normalised; a zero or non-finite one is bad input, which the
        // core rejects and counts with the sample.
        let sample = ImuSample {
            attitude: UnitQuaternion::try_new(sample.attitude.into_inner(), 1e-12)
                .unwrap_or(sample.attitude),
            ..sample
        };
        if core.on_imu(&sample).is_err() {
            self.imu_rejected += 1;
        }
        core.on_autopilot(&AutopilotStatus {
            t,
            landed: self.values.bools[rf.landed],
            baro,
        });
        let tick = core.tick(t);
        if let Some(e) = tick.events.last() {
            self.last_event = Some(*e);
        }
        let valid = tick.estimate.is_some();
        self.values.bools[rf.estimate_valid] = valid;
        let n = STATE_NAMES.len();
        match &tick.estimate {
            Some(e) => {
                self.values.reals[rf.estimate..rf.estimate + n].copy_from_slice(e.x.as_slice());
                self.values.reals[rf.sigma..rf.sigma + n].copy_from_slice(e.sigma().as_slice());
            }
            None => {
                self.values.reals[rf.estimate..rf.estimate + n].fill(f64::NAN);
                self.values.reals[rf.sigma..rf.sigma + n].fill(f64::NAN);
            }
        }
        let c = &tick.command;
        self.values.reals[rf.command..rf.command + 4]
            .copy_from_slice(&[c.thrust, c.roll, c.pitch, c.yaw]);
        self.values.ints[rf.mode] = match c.mode {
            CommandMode::Hold => 0,
            CommandMode::Attitude => 1,
            CommandMode::Idle => 2,
        };
        let sp = tick.setpoint.map_or([f64::NAN; 9], |s| {
            let mut a = [0.0; 9];
            for i in 0..3 {
                a[i] = s.position[i];
                a[3 + i] = s.velocity[i];
                a[6 + i] = s.acceleration[i];
            }
            a
        });
        self.values.reals[rf.setpoint..rf.setpoint + 9].copy_from_slice(&sp);
        if let Some(f) = core.estimator.last_fusion() {
            self.values.reals[rf.nis] = f.nis;
        }
        self.values.ints[rf.phase] = phase_index(tick.phase);
        Ok(())
    }

    /// The barometer sample of the step at `t`: `baro.altitude` when `baro.counter` changed.
    fn baro_sample(&mut self, t: f64) -> Option<BaroSample> {
        let counter = self.values.ints[self.refs.baro_counter];
        let changed = counter != self.last_baro_counter;
        self.last_baro_counter = counter;
        changed.then(|| BaroSample {
            t,
            altitude: self.values.reals[self.refs.baro_altitude],
        })
    }

    /// The flight phase output (see the `phase` variable).
    pub fn phase(&self) -> i32 {
        self.values.ints[self.refs.phase]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vars::Table;

    /// Why: a co-simulation that gives the FMU its vehicle's barometer must pass each sample
    /// to the flight core once, stamped with the step that brought it, as the lockstep runner
    /// does. What: 100 steps with `baro.counter` changed on every fourth give 25 samples, each
    /// with the altitude of its step; the steps between give none, and a counter that stands
    /// still after build gives none.
    #[test]
    fn a_barometer_sample_is_taken_once_per_counter_change() {
        let cfg = deckland::config::load("full-scale-commit")
            .expect("full-scale-commit")
            .scenario
            .flight_config();
        let t = Table::new(&cfg);
        let mut m = Model::new(cfg);
        let (alt, counter) = (
            t.vr("baro.altitude") as usize,
            t.vr("baro.counter") as usize,
        );
        m.values.ints[counter] = 7;
        m.build().unwrap();
        assert_eq!(m.baro_sample(0.0), None);
        let mut taken = Vec::new();
        for k in 0..100 {
            if k % 4 == 0 {
                m.values.ints[counter] += 1;
                m.values.reals[alt] = 20.0 + 0.01 * k as f64;
            }
            let t = k as f64 * 0.005;
            if let Some(b) = m.baro_sample(t) {
                assert_eq!(
                    b,
                    BaroSample {
                        t,
                        altitude: 20.0 + 0.01 * k as f64
                    }
                );
                taken.push(k);
            }
        }
        assert_eq!(taken, (0..100).step_by(4).collect::<Vec<_>>());
    }
}
