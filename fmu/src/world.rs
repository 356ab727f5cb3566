//! The world FMUs: the ship's deck motion and the vehicle (autopilot, airframe, wind, IMU,
//! camera geometry, contact) from `models::world`, with their variable tables. Built from a
//! scenario (`resources/scenario.toml`, `deckland scenario-config`), so that a chain made only of
//! FMUs (ship → vehicle → deckland) runs in any FMI master, and a user can swap in their own
//! ship for ours: the vehicle takes the deck's pose and rates as inputs.
//!
//! Names are a public contract (`fmu/README.md`): the vehicle's sensor outputs carry the flight
//! FMU's input names and its command inputs the flight FMU's output names, so a master that
//! links ports by name (fmucontainer's auto-link) wires the chain by itself.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use deckland_flight::camera::BearingTracker;
use deckland_flight::frames::{G0, euler_to_r, quat_to_r, r_to_euler};
use deckland_flight::types::{Command, CommandMode, PixelFrame};
use deckland_world::airframe::{Airframe, CameraClock, LatencyQueue};
use deckland_world::camera::GeometricCamera;
use deckland_world::deck::{DeckMotion, DeckState};
use deckland_world::runner::{
    Outcome, Touchdown, contact, start_state, stream_seed, true_relative_state,
};
use deckland_world::scenario::Scenario;
use deckland_world::vehicle::{InnerLoop, VehicleState};

use crate::vars::{Causality, Kind, MAX_DETECTIONS, MAX_MARKERS, STATE_NAMES, Table, Values};

/// The seed both world FMUs start with: the start values of the vehicle's initial state are
/// computed over the ship's deck with this seed and no time offset.
pub const DEFAULT_SEED: i32 = 1;

const XYZ: [&str; 3] = ["x", "y", "z"];
const EULER: [&str; 3] = ["phi", "theta", "psi"];

/// The scenario in `resources/scenario.toml`.
pub fn load_scenario(dir: &std::path::Path) -> Result<Scenario, String> {
    let p = dir.join("scenario.toml");
    let text = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))?;
    toml::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))
}

fn deck_motion(sc: &Scenario, seed: i32) -> Result<DeckMotion, String> {
    DeckMotion::new(&sc.deck, stream_seed(seed as u64, 1)).map_err(|e| format!("deck: {e}"))
}

/// The deck-state outputs (ship) or inputs (vehicle), in this order: position, velocity,
/// acceleration, attitude, angular rate, angular acceleration (the last three only if `full`).
fn add_deck_vars(t: &mut Table, causality: Causality, full: bool, start: Option<&DeckState>) {
    let s = |v: f64| start.map(|_| v);
    let zero = DeckState {
        t: 0.0,
        position: Vector3::zeros(),
        velocity: Vector3::zeros(),
        acceleration: Vector3::zeros(),
        r_id: Matrix3::identity(),
        omega: Vector3::zeros(),
        alpha: Vector3::zeros(),
    };
    let d = start.unwrap_or(&zero);
    let e = d.euler();
    for (i, a) in XYZ.iter().enumerate() {
        let n = format!("deck.position.{a}");
        t.add(
            &n,
            Kind::Real,
            causality,
            s(d.position[i]),
            "deck origin, NED, m",
        );
    }
    for (i, a) in XYZ.iter().enumerate() {
        let n = format!("deck.velocity.{a}");
        t.add(
            &n,
            Kind::Real,
            causality,
            s(d.velocity[i]),
            "deck origin velocity, NED, m/s",
        );
    }
    if full {
        for (i, a) in XYZ.iter().enumerate() {
            let n = format!("deck.acceleration.{a}");
            let v = s(d.acceleration[i]);
            t.add(
                &n,
                Kind::Real,
                causality,
                v,
                "deck origin acceleration, NED, m/s2",
            );
        }
    }
    for (i, a) in EULER.iter().enumerate() {
        let n = format!("deck.attitude.{a}");
        t.add(
            &n,
            Kind::Real,
            causality,
            s(e[i]),
            "deck attitude, ZYX Euler (deck to NED), rad",
        );
    }
    for (i, a) in XYZ.iter().enumerate() {
        let n = format!("deck.omega.{a}");
        t.add(
            &n,
            Kind::Real,
            causality,
            s(d.omega[i]),
            "deck angular rate, deck axes, rad/s",
        );
    }
    if full {
        for (i, a) in XYZ.iter().enumerate() {
            let n = format!("deck.alpha.{a}");
            let v = s(d.alpha[i]);
            t.add(
                &n,
                Kind::Real,
                causality,
                v,
                "deck angular acceleration, deck axes, rad/s2",
            );
        }
    }
}

/// The ship FMU's table.
pub fn ship_table() -> Table {
    use Causality::*;
    let mut t = Table::empty();
    add_deck_vars(&mut t, Output, true, None);
    t.add(
        "seed",
        Kind::Integer,
        Parameter,
        Some(DEFAULT_SEED as f64),
        "random stream of the sea (irregular-sea component phases)",
    );
    t.add(
        "time_offset",
        Kind::Real,
        Parameter,
        Some(0.0),
        "deck-motion time at simulation time 0, s (the phase of the motion)",
    );
    t
}

/// The ship: the scenario's deck motion, a function of time.
#[derive(Clone, Debug)]
pub struct ShipModel {
    pub values: Values,
    scenario: Scenario,
    motion: Option<DeckMotion>,
    time_offset: f64,
}

impl ShipModel {
    pub fn new(scenario: Scenario) -> Self {
        ShipModel {
            values: ship_table().values(),
            scenario,
            motion: None,
            time_offset: 0.0,
        }
    }

    fn param_index(&self, name: &str) -> usize {
        ship_table().vr(name) as usize
    }

    pub fn build(&mut self, t0: f64) -> Result<(), String> {
        let seed = self.values.ints[self.param_index("seed")];
        self.time_offset = self.values.reals[self.param_index("time_offset")];
        if !self.time_offset.is_finite() {
            return Err(format!(
                "time_offset = {}: must be finite",
                self.time_offset
            ));
        }
        self.motion = Some(deck_motion(&self.scenario, seed)?);
        self.write(t0);
        Ok(())
    }

    fn write(&mut self, t: f64) {
        let Some(m) = &self.motion else { return };
        let d = m.state(self.time_offset + t);
        let e = d.euler();
        let r = &mut self.values.reals;
        for i in 0..3 {
            r[i] = d.position[i];
            r[3 + i] = d.velocity[i];
            r[6 + i] = d.acceleration[i];
            r[9 + i] = e[i];
            r[12 + i] = d.omega[i];
            r[15 + i] = d.alpha[i];
        }
    }

    /// The deck at `t + h`.
    pub fn step(&mut self, t: f64, h: f64) -> Result<Option<String>, String> {
        if self.motion.is_none() {
            return Err("the deck motion is not built".into());
        }
        self.write(t + h);
        Ok(None)
    }
}

/// Value references of the vehicle's variables, looked up once.
#[derive(Clone, Copy, Debug)]
struct VehicleRefs {
    command: usize,
    mode: usize,
    deck: usize,
    force: usize,
    t_capture: usize,
    rate_interval: usize,
    det: usize,
    counter: usize,
    det_valid: usize,
    detections: usize,
    skipped: usize,
    autonomy: usize,
    position: usize,
    truth: usize,
    outcome: usize,
    safe: usize,
    touchdown: usize,
    rejected: usize,
    landed: usize,
    baro_altitude: usize,
    baro_counter: usize,
}

/// The vehicle FMU's table; start values of the initial state from the scenario's nominal start
/// over the ship's deck ([`DEFAULT_SEED`], no time offset).
pub fn vehicle_table(sc: &Scenario) -> Result<Table, String> {
    use Causality::*;
    use Kind::*;
    let deck = deck_motion(sc, DEFAULT_SEED)?;
    let d0 = deck.state(0.0);
    let v0 = start_state(
        sc,
        &deck,
        0.0,
        &Vector3::from(sc.start.position),
        sc.start.yaw_deg.to_radians(),
    );
    let yaw0 = r_to_euler(&quat_to_r(&v0.attitude)).z;
    let mut t = Table::empty();
    // Inputs: the flight FMU's command, the ship's deck.
    for n in ["thrust", "roll", "pitch", "yaw"] {
        let s = if n == "thrust" {
            sc.vehicle.mass * G0
        } else {
            0.0
        };
        t.add(
            &format!("command.{n}"),
            Real,
            Input,
            Some(s),
            "flight command: thrust N, ZYX Euler attitude rad",
        );
    }
    t.add(
        "command.mode",
        Integer,
        Input,
        Some(0.0),
        "0 hold (the autopilot's position hold at the start point), 1 attitude, 2 idle",
    );
    add_deck_vars(&mut t, Input, true, Some(&d0));
    // Outputs: the IMU and the camera, named as the flight FMU's inputs.
    for a in XYZ {
        let n = format!("imu.specific_force.{a}");
        t.add(&n, Real, Output, None, "IMU specific force, body FRD, m/s2");
    }
    for a in XYZ {
        let n = format!("imu.gyro.{a}");
        t.add(&n, Real, Output, None, "IMU angular rate, body FRD, rad/s");
    }
    for a in ["w", "x", "y", "z"] {
        let n = format!("attitude.q{a}");
        t.add(
            &n,
            Real,
            Output,
            None,
            "attitude from the autopilot (body to NED)",
        );
    }
    t.add(
        "frame.t_capture",
        Real,
        Output,
        None,
        "capture time of the last frame delivered, s",
    );
    t.add(
        "frame.rate_interval",
        Real,
        Output,
        None,
        "interval the frame's bearing rates were differenced over, s (0: no rates)",
    );
    for i in 0..MAX_DETECTIONS {
        for (n, d) in [
            ("azimuth", "bearing (15), rad"),
            ("depression", "bearing (15), rad"),
            ("azimuth_rate", "bearing rate (17), rad/s"),
            ("depression_rate", "bearing rate (17), rad/s"),
        ] {
            t.add(&format!("det{i}.{n}"), Real, Output, None, d);
        }
    }
    t.add("frame.counter", Integer, Output, None, "frames delivered");
    t.add(
        "baro.altitude",
        Real,
        Output,
        None,
        "the barometer's newest pressure altitude, m up (the scenario's [baro])",
    );
    t.add(
        "baro.counter",
        Integer,
        Output,
        None,
        "barometer samples delivered (none without a [baro] rate)",
    );
    for i in 0..MAX_DETECTIONS {
        t.add(
            &format!("det{i}.valid"),
            Boolean,
            Output,
            None,
            "detection present",
        );
        t.add(
            &format!("det{i}.rate_valid"),
            Boolean,
            Output,
            None,
            "rates present",
        );
    }
    t.add(
        "frame.detections",
        Integer,
        Output,
        None,
        "lights detected in the last frame (beyond 8 they are not output)",
    );
    t.add(
        "frame.skipped",
        Integer,
        Output,
        None,
        "frames overwritten before a communication point (steps longer than the frame period)",
    );
    t.add(
        "autonomy.enable",
        Boolean,
        Output,
        None,
        "the operator: true from operator.autonomy_at",
    );
    for (k, d) in [("position", "NED, m"), ("velocity", "NED, m/s")] {
        for a in XYZ {
            t.add(&format!("vehicle.{k}.{a}"), Real, Output, None, d);
        }
    }
    for a in EULER {
        let n = format!("vehicle.attitude.{a}");
        t.add(&n, Real, Output, None, "ZYX Euler (body to NED), rad");
    }
    for n in STATE_NAMES {
        let d = "true relative deck state (1)";
        t.add(&format!("truth.{n}"), Real, Output, None, d);
    }
    t.add(
        "outcome",
        Integer,
        Output,
        None,
        "0 flying, 1 landed, 2 crashed",
    );
    t.add(
        "autopilot.landed",
        Boolean,
        Output,
        None,
        "the autopilot reports contact (the vehicle then rides on the deck)",
    );
    t.add(
        "touchdown.safe",
        Boolean,
        Output,
        None,
        "landed within the scenario's safe limits",
    );
    for (n, d) in [
        ("t", "time of contact, s"),
        ("vertical_speed", "relative to the deck at contact, m/s"),
        ("horizontal_speed", "relative to the deck at contact, m/s"),
        ("miss", "horizontal distance from the touchdown point, m"),
        ("tilt", "between the vehicle's and the deck's z axes, rad"),
    ] {
        t.add(&format!("touchdown.{n}"), Real, Output, None, d);
    }
    t.add(
        "command.rejected",
        Integer,
        Output,
        None,
        "commands the autopilot rejected (non-finite)",
    );
    // Parameters.
    t.add(
        "seed",
        Integer,
        Parameter,
        Some(DEFAULT_SEED as f64),
        "random streams of wind, IMU, camera",
    );
    for (i, a) in XYZ.iter().enumerate() {
        let n = format!("start.position.{a}");
        t.add(
            &n,
            Real,
            Parameter,
            Some(v0.position[i]),
            "initial position, NED, m",
        );
    }
    for (i, a) in XYZ.iter().enumerate() {
        let n = format!("start.velocity.{a}");
        t.add(
            &n,
            Real,
            Parameter,
            Some(v0.velocity[i]),
            "initial velocity (and of the position hold), NED, m/s",
        );
    }
    t.add(
        "start.yaw",
        Real,
        Parameter,
        Some(yaw0),
        "initial heading (and of the hold), rad",
    );
    t.add(
        "operator.autonomy_at",
        Real,
        Parameter,
        Some(sc.sim.autonomy_at),
        "the operator enables autonomy, s",
    );
    t.add("vehicle.mass", Real, Parameter, Some(sc.vehicle.mass), "kg");
    t.add(
        "vehicle.inner_loop",
        Integer,
        Parameter,
        Some(match sc.vehicle.inner_loop {
            InnerLoop::RateLoop => 0.0,
            InnerLoop::AttitudeLag => 1.0,
        }),
        "0 rate loop (body rate lags the desired rate by tau_rate), 1 first-order attitude lag with no rate loop",
    );
    for (n, v, d) in [
        (
            "vehicle.tau_attitude",
            sc.vehicle.tau_attitude,
            "attitude loop time constant, s",
        ),
        (
            "vehicle.tau_rate",
            sc.vehicle.tau_rate,
            "lag of the body rate behind the desired rate (rate loop only), s",
        ),
        (
            "vehicle.command_delay",
            sc.vehicle.command_delay_s,
            "pure delay of the command before the inner loop, s",
        ),
        (
            "vehicle.gyro_vibration",
            sc.vehicle.gyro_vibration,
            "white vibration noise on each gyro sample, rad/s",
        ),
        (
            "vehicle.thrust_scale",
            sc.vehicle.thrust_scale,
            "thrust the rotors give per newton commanded",
        ),
    ] {
        t.add(n, Real, Parameter, Some(v), d);
    }
    for (i, a) in XYZ.iter().enumerate() {
        let n = format!("wind.mean.{a}");
        t.add(
            &n,
            Real,
            Parameter,
            Some(sc.wind.mean[i]),
            "mean wind, NED, m/s",
        );
    }
    t.add(
        "wind.gust_sigma",
        Real,
        Parameter,
        Some(sc.wind.gust_sigma),
        "gust standard deviation, m/s",
    );
    t.add(
        "camera.rate",
        Real,
        Parameter,
        Some(sc.camera.rate_hz),
        "frames per second",
    );
    t.add(
        "camera.latency",
        Real,
        Parameter,
        Some(sc.camera.latency_s),
        "capture to delivery, s",
    );
    t.add(
        "camera.pixel_noise",
        Real,
        Parameter,
        Some(sc.camera.pixel_noise),
        "centroid noise, px (1 sigma)",
    );
    for m in 0..MAX_MARKERS {
        for (i, a) in XYZ.iter().enumerate() {
            let s = sc.markers.get(m).map_or(0.0, |p| p[i]);
            t.add(
                &format!("marker{m}.{a}"),
                Real,
                Parameter,
                Some(s),
                "deck light, deck axes, m",
            );
        }
    }
    t.add(
        "markers.count",
        Integer,
        Parameter,
        Some(sc.markers.len() as f64),
        "deck lights",
    );
    Ok(t)
}

/// The vehicle: the scenario's airframe and autopilot, wind, IMU and geometric camera, flown by
/// the flight command over the deck it is given.
///
/// `doStep(t, h)`: the command and the deck at `t` act over the step, in physics substeps of
/// the scenario's `physics_dt` (the deck extrapolated at its velocity and rate), and contact
/// ends the flight; at `t + h` the IMU is sampled, the camera captures when due, and frames whose
/// latency has passed are delivered (bearings and rates through the onboard tracker).
#[derive(Clone, Debug)]
pub struct VehicleModel {
    pub values: Values,
    scenario: Scenario,
    refs: VehicleRefs,
    world: Option<VehicleWorld>,
}

#[derive(Clone, Debug)]
struct VehicleWorld {
    /// The vehicle, its wind, IMU, barometer and hold: what the world's runners step.
    airframe: Airframe,
    camera: GeometricCamera,
    tracker: BearingTracker,
    markers: Vec<Vector3<f64>>,
    autonomy_at: f64,
    camera_clock: CameraClock,
    seq: u64,
    in_flight: LatencyQueue<PixelFrame>,
    touchdown: Option<(Touchdown, Outcome)>,
    /// After contact the vehicle rides on the deck: its CG in deck axes and `r_dh`.
    riding: Option<(Vector3<f64>, Matrix3<f64>)>,
}

impl VehicleWorld {
    /// On the deck at `d` (after contact): pose and rates carried by the deck; the NED
    /// acceleration of the vehicle's point.
    fn ride(&mut self, d: &DeckState) -> Option<Vector3<f64>> {
        let (p_d, r_dh) = self.riding?;
        let r_ih = d.r_id * r_dh;
        let thrust = self.airframe.vehicle.state().thrust;
        self.airframe.vehicle.set_state(VehicleState {
            position: d.point_position(&p_d),
            velocity: d.point_velocity(&p_d),
            attitude: UnitQuaternion::from_matrix(&r_ih),
            omega: r_dh.transpose() * d.omega,
            thrust,
        });
        Some(d.point_acceleration(&p_d))
    }
}

impl VehicleModel {
    pub fn new(scenario: Scenario) -> Result<Self, String> {
        let t = vehicle_table(&scenario)?;
        let r = |n: &str| t.vr(n) as usize;
        let refs = VehicleRefs {
            command: r("command.thrust"),
            mode: r("command.mode"),
            deck: r("deck.position.x"),
            force: r("imu.specific_force.x"),
            t_capture: r("frame.t_capture"),
            rate_interval: r("frame.rate_interval"),
            det: r("det0.azimuth"),
            counter: r("frame.counter"),
            det_valid: r("det0.valid"),
            detections: r("frame.detections"),
            skipped: r("frame.skipped"),
            autonomy: r("autonomy.enable"),
            position: r("vehicle.position.x"),
            truth: r("truth.x"),
            outcome: r("outcome"),
            safe: r("touchdown.safe"),
            touchdown: r("touchdown.t"),
            rejected: r("command.rejected"),
            landed: r("autopilot.landed"),
            baro_altitude: r("baro.altitude"),
            baro_counter: r("baro.counter"),
        };
        let mut values = t.values();
        for x in &mut values.reals[refs.force..refs.force + 10] {
            *x = f64::NAN;
        }
        Ok(VehicleModel {
            values,
            scenario,
            refs,
            world: None,
        })
    }

    /// Builds the vehicle from the parameters at `t0` and writes the outputs there.
    pub fn build(&mut self, t0: f64) -> Result<(), String> {
        let t = vehicle_table(&self.scenario)?;
        let g = |n: &str| self.values.reals[t.vr(n) as usize];
        let gi = |n: &str| self.values.ints[t.vr(n) as usize];
        let v3 = |k: &str| {
            Vector3::new(
                g(&format!("{k}.x")),
                g(&format!("{k}.y")),
                g(&format!("{k}.z")),
            )
        };
        let seed = gi("seed") as u64;
        let mut sc = self.scenario.clone();
        sc.vehicle.mass = g("vehicle.mass");
        sc.vehicle.inner_loop = match gi("vehicle.inner_loop") {
            0 => InnerLoop::RateLoop,
            1 => InnerLoop::AttitudeLag,
            k => return Err(format!("vehicle.inner_loop = {k}: must be 0 or 1")),
        };
        sc.vehicle.tau_attitude = g("vehicle.tau_attitude");
        sc.vehicle.tau_rate = g("vehicle.tau_rate");
        sc.vehicle.command_delay_s = g("vehicle.command_delay");
        sc.vehicle.gyro_vibration = g("vehicle.gyro_vibration");
        sc.vehicle.thrust_scale = g("vehicle.thrust_scale");
        sc.wind.mean = v3("wind.mean").into();
        sc.wind.gust_sigma = g("wind.gust_sigma");
        sc.camera.rate_hz = g("camera.rate");
        sc.camera.latency_s = g("camera.latency");
        sc.camera.pixel_noise = g("camera.pixel_noise");
        let n = gi("markers.count");
        if !(1..=MAX_MARKERS as i32).contains(&n) {
            return Err(format!("markers.count = {n}: must be 1 to {MAX_MARKERS}"));
        }
        let markers: Vec<Vector3<f64>> =
            (0..n as usize).map(|m| v3(&format!("marker{m}"))).collect();
        sc.vehicle.validate().map_err(|e| format!("vehicle: {e}"))?;
        sc.wind.validate().map_err(|e| format!("wind: {e}"))?;
        sc.baro.validate().map_err(|e| format!("baro: {e}"))?;
        sc.camera.validate().map_err(|e| format!("camera: {e}"))?;
        let position = v3("start.position");
        let velocity = v3("start.velocity");
        let yaw = g("start.yaw");
        let autonomy_at = g("operator.autonomy_at");
        if !(position
            .iter()
            .chain(velocity.iter())
            .all(|x| x.is_finite())
            && yaw.is_finite()
            && autonomy_at.is_finite()
            && markers.iter().all(|m| m.iter().all(|x| x.is_finite())))
        {
            return Err("start, operator.autonomy_at and the markers must be finite".into());
        }
        let initial = VehicleState {
            position,
            velocity,
            attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            omega: Vector3::zeros(),
            thrust: sc.vehicle.mass * G0,
        };
        let world = VehicleWorld {
            airframe: Airframe::new(&sc, seed, initial, yaw),
            camera: GeometricCamera::new(sc.camera.clone(), stream_seed(seed, 5)),
            tracker: sc.bearing_tracker(),
            markers,
            autonomy_at,
            camera_clock: CameraClock::new(sc.camera.rate_hz, t0),
            seq: 0,
            in_flight: LatencyQueue::new(sc.camera.latency_s),
            touchdown: None,
            riding: None,
        };
        self.scenario = sc;
        self.world = Some(world);
        self.values.ints[self.refs.counter] = 0;
        self.values.ints[self.refs.skipped] = 0;
        self.values.ints[self.refs.outcome] = 0;
        self.values.bools[self.refs.safe] = false;
        for x in &mut self.values.reals[self.refs.touchdown..self.refs.touchdown + 5] {
            *x = f64::NAN;
        }
        self.values.bools[self.refs.landed] = false;
        self.sense(t0, &self.deck_input(t0)?, None);
        Ok(())
    }

    /// The deck as the inputs give it at `t`.
    fn deck_input(&self, t: f64) -> Result<DeckState, String> {
        let r = &self.values.reals[self.refs.deck..self.refs.deck + 18];
        if !r.iter().all(|x| x.is_finite()) {
            return Err(format!("t={t}: non-finite deck input"));
        }
        let v = |i: usize| Vector3::new(r[i], r[i + 1], r[i + 2]);
        Ok(DeckState {
            t,
            position: v(0),
            velocity: v(3),
            acceleration: v(6),
            r_id: euler_to_r(r[9], r[10], r[11]),
            omega: v(12),
            alpha: v(15),
        })
    }

    /// One communication step (see the type's documentation); the touchdown as an event.
    pub fn step(&mut self, t: f64, h: f64) -> Result<Option<String>, String> {
        let deck = self.deck_input(t)?;
        let rf = self.refs;
        let c = &self.values.reals[rf.command..rf.command + 4];
        let w = self.world.as_mut().ok_or("the vehicle is not built")?;
        if w.touchdown.is_some() {
            let d = extrapolate(&deck, h);
            let accel = w.ride(&d);
            self.sense(t + h, &d, accel);
            return Ok(None);
        }
        let mode = match self.values.ints[rf.mode] {
            0 => CommandMode::Hold,
            1 => CommandMode::Attitude,
            2 => CommandMode::Idle,
            m => return Err(format!("t={t}: command.mode = {m}: must be 0, 1 or 2")),
        };
        let command = Command {
            t,
            mode,
            thrust: c[0],
            roll: c[1],
            pitch: c[2],
            yaw: c[3],
        };
        let input = w.airframe.autopilot_input(t, &command);
        let dt_max = self.scenario.sim.physics_dt;
        // Substeps of at most physics_dt (a step of 5 physics_dt in floating point is 5).
        let n = (h / dt_max * (1.0 - 1e-9)).ceil().max(1.0) as usize;
        let dt = h / n as f64;
        let mut event = None;
        for k in 0..n {
            let tau = k as f64 * dt;
            let d = extrapolate(&deck, tau);
            if let Some(td) = contact(&self.scenario, w.airframe.vehicle.state(), &d, t + tau) {
                event = Some(touchdown_event(
                    &td.0,
                    td.1,
                    self.scenario.criteria.is_safe(&td.0),
                ));
                w.touchdown = Some(td);
                let vs = w.airframe.vehicle.state();
                let r_di = d.r_id.transpose();
                w.riding = Some((
                    r_di * (vs.position - d.position),
                    r_di * quat_to_r(&vs.attitude),
                ));
                break;
            }
            w.airframe.substep(dt, &input);
        }
        let rejected = w.airframe.vehicle.rejected_inputs();
        self.values.ints[rf.rejected] = rejected.min(i32::MAX as u64) as i32;
        if let Some((td, outcome)) = w.touchdown {
            let v = td.rel_velocity;
            let safe = outcome == Outcome::Landed && self.scenario.criteria.is_safe(&td);
            self.values.ints[rf.outcome] = if outcome == Outcome::Landed { 1 } else { 2 };
            self.values.bools[rf.safe] = safe;
            self.values.reals[rf.touchdown..rf.touchdown + 5].copy_from_slice(&[
                td.t,
                v[2],
                v[0].hypot(v[1]),
                td.miss,
                td.tilt,
            ]);
            self.values.bools[rf.landed] = true;
            let d = extrapolate(&deck, h);
            let accel = w.ride(&d);
            self.sense(t + h, &d, accel);
            return Ok(event);
        }
        self.sense(t + h, &extrapolate(&deck, h), None);
        Ok(event)
    }

    /// The sensors and truth at `t`, over `deck`; `accel` (NED) overrides the airframe's.
    fn sense(&mut self, t: f64, deck: &DeckState, accel: Option<Vector3<f64>>) {
        let rf = self.refs;
        let Some(w) = self.world.as_mut() else { return };
        let vs = *w.airframe.vehicle.state();
        let accel = accel.unwrap_or_else(|| w.airframe.vehicle.acceleration());
        let s = w.airframe.imu.sample(t, &vs, &accel);
        let q = s.attitude.into_inner();
        let r = &mut self.values.reals;
        r[rf.force..rf.force + 10].copy_from_slice(&[
            s.specific_force.x,
            s.specific_force.y,
            s.specific_force.z,
            s.gyro.x,
            s.gyro.y,
            s.gyro.z,
            q.w,
            q.i,
            q.j,
            q.k,
        ]);
        if let Some(b) = w.airframe.baro.sample(t, vs.position.z) {
            r[rf.baro_altitude] = b.altitude;
            self.values.ints[rf.baro_counter] += 1;
        }
        if w.camera_clock.capture_at(t) {
            let px = w.camera.capture(t, w.seq, &vs, deck, &w.markers);
            w.seq += 1;
            w.in_flight.push(t, px);
        }
        let mut delivered = 0;
        while let Some(px) = w.in_flight.pop_due(t + 1e-12) {
            let f = w.tracker.process(&self.scenario.intrinsics(), &px);
            delivered += 1;
            r[rf.t_capture] = f.t_capture;
            r[rf.rate_interval] = f.rate_interval.unwrap_or(0.0);
            self.values.ints[rf.detections] = f.detections.len() as i32;
            for i in 0..MAX_DETECTIONS {
                let d = f.detections.get(i);
                let rates = d.and_then(|d| d.rate);
                let out = &mut r[rf.det + 4 * i..rf.det + 4 * i + 4];
                match d {
                    Some(d) => {
                        let [ra, rd] = rates.unwrap_or([f64::NAN; 2]);
                        out.copy_from_slice(&[d.azimuth, d.depression, ra, rd]);
                    }
                    None => out.fill(f64::NAN),
                }
                self.values.bools[rf.det_valid + 2 * i] = d.is_some();
                self.values.bools[rf.det_valid + 2 * i + 1] = rates.is_some();
            }
        }
        if delivered > 0 {
            let ints = &mut self.values.ints;
            ints[rf.counter] = ints[rf.counter].wrapping_add(delivered);
            ints[rf.skipped] += delivered - 1;
        }
        self.values.bools[rf.autonomy] = t >= w.autonomy_at;
        let e = r_to_euler(&quat_to_r(&vs.attitude));
        for i in 0..3 {
            r[rf.position + i] = vs.position[i];
            r[rf.position + 3 + i] = vs.velocity[i];
            r[rf.position + 6 + i] = e[i];
        }
        let truth = true_relative_state(&vs, deck);
        r[rf.truth..rf.truth + 12].copy_from_slice(truth.as_slice());
    }
}

/// The deck `tau` after `d`, at constant velocity and angular rate.
fn extrapolate(d: &DeckState, tau: f64) -> DeckState {
    if tau == 0.0 {
        return *d;
    }
    DeckState {
        t: d.t + tau,
        position: d.position + d.velocity * tau,
        r_id: d.r_id * Rotation3::new(d.omega * tau).into_inner(),
        ..*d
    }
}

fn touchdown_event(td: &Touchdown, outcome: Outcome, safe: bool) -> String {
    format!(
        "t={:.3}: touchdown, {} ({}): vertical {:.3} m/s, horizontal {:.3} m/s, miss {:.3} m, tilt {:.1} deg",
        td.t,
        if outcome == Outcome::Landed {
            "landed"
        } else {
            "crashed"
        },
        if safe { "safe" } else { "not safe" },
        td.rel_velocity[2],
        td.rel_velocity[0].hypot(td.rel_velocity[1]),
        td.miss,
        td.tilt.to_degrees()
    )
}
