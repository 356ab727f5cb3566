//! The lockstep runner: the world and [`FlightCore`] stepped at fixed rates in one thread. The
//! same scenario and seed give the same flight, bit for bit.

use std::collections::VecDeque;
use std::sync::Arc;

use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;

use crate::flight::camera::BearingTracker;
use crate::flight::estimator::EstimatorStats;
use crate::flight::frames::{quat_to_r, r_to_euler, rz, wrap_pi};
use crate::flight::phases::{Phase, PhaseEvent};
use crate::flight::trace::{EstimatorEvent, FlightTrace, GuidanceEvent, TickOutput};
use crate::flight::types::{
    ATT, AutopilotStatus, BaroSample, Command, CommandMode, DeckEstimate, Frame, ImuSample, NX,
    OperatorCommand, Setpoint, StateVector,
};
use crate::flight::ukf::UkfStats;
use crate::flight::vision::{CameraFrame, ImageFrame, LightDetector, Vision, VisionStats};
use crate::flight::{FlightConfig, FlightCore};

use super::baro::Baro;
use super::camera::GeometricCamera;
use super::clutter;
use super::deck::{DeckMotion, DeckState};
use super::faults::{FaultPlan, SensorFaultStats, SensorFaults};
use super::imu::Imu;
use super::render::RenderedCamera;
use super::scenario::{CameraModel, Scenario};
use super::vehicle::{AutopilotInput, Vehicle, VehicleState, Wind};

/// Seeds of the independent random streams of one run: 1 deck, 2 start, 3 wind, 4 IMU,
/// 5 camera, 6 sensor faults, 7 rendering.
pub fn stream_seed(seed: u64, stream: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(stream.wrapping_mul(0xD1B5_4A32_D192_ED03))
        ^ stream
}

/// The true relative deck state (1) of a vehicle over a deck.
pub fn true_relative_state(v: &VehicleState, d: &DeckState) -> StateVector {
    let r_hi = quat_to_r(&v.attitude).transpose();
    let r = r_hi * (d.position - v.position);
    let att = r_to_euler(&(r_hi * d.r_id));
    let r_dot = -v.omega.cross(&r) + r_hi * (d.velocity - v.velocity);
    let mut x = StateVector::zeros();
    x.fixed_rows_mut::<3>(0).copy_from(&r);
    x.fixed_rows_mut::<3>(3).copy_from(&att);
    x.fixed_rows_mut::<3>(6).copy_from(&r_dot);
    x.fixed_rows_mut::<3>(9).copy_from(&d.omega);
    x
}

/// Estimate minus truth, angles wrapped.
pub fn state_error(est: &StateVector, truth: &StateVector) -> StateVector {
    let mut e = est - truth;
    for i in ATT..ATT + 3 {
        e[i] = wrap_pi(e[i]);
    }
    e
}

/// Rotation angle between two relative attitudes (Euler triples), rad.
pub fn attitude_error(est: &Vector3<f64>, truth: &Vector3<f64>) -> f64 {
    use crate::flight::frames::euler_to_r;
    let d = euler_to_r(est.x, est.y, est.z).transpose() * euler_to_r(truth.x, truth.y, truth.z);
    ((d.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
}

/// The simulated world: deck, vehicle with its autopilot, wind, IMU and camera.
pub struct World {
    pub deck: DeckMotion,
    pub vehicle: Vehicle,
    pub wind: Wind,
    pub imu: Imu,
    pub baro: Baro,
    pub camera: GeometricCamera,
    /// The rendered camera, when the scenario's camera model is `rendered`.
    pub rendered: Option<RenderedCamera>,
    pub markers: Vec<Vector3<f64>>,
    /// Deck motion time at simulation time 0 (a per-seed phase of the deck motion).
    deck_t0: f64,
    /// Where the pilot (or the autopilot's own position hold) keeps the vehicle when there is no
    /// offboard command: the start point, moving with the deck's mean motion.
    hold_origin: Vector3<f64>,
    hold_velocity: Vector3<f64>,
    hold_yaw: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("deck: {0}")]
    Deck(String),
    #[error("flight configuration: {0}")]
    Flight(#[from] crate::flight::core::FlightConfigError),
    #[error("scenario: {0}")]
    Invalid(String),
}

impl World {
    pub fn new(sc: &Scenario, seed: u64) -> Result<Self, RunError> {
        let deck = DeckMotion::new(&sc.deck, stream_seed(seed, 1))
            .map_err(|e| RunError::Deck(e.to_string()))?;
        let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(seed, 2));
        let s = &sc.start;
        let deck_t0 = if s.deck_time_offset_max > 0.0 {
            rng.random_range(0.0..s.deck_time_offset_max)
        } else {
            0.0
        };
        let mut offset = Vector3::from(s.position);
        for i in 0..3 {
            offset[i] += s.position_sigma[i] * rng.sample::<f64, _>(StandardNormal);
        }
        let yaw_offset =
            (s.yaw_deg + s.yaw_sigma_deg * rng.sample::<f64, _>(StandardNormal)).to_radians();
        let initial = start_state(sc, &deck, deck_t0, &offset, yaw_offset);
        let (hold_origin, hold_velocity) = (initial.position, initial.velocity);
        let yaw = deck.state(deck_t0).euler().z + yaw_offset;
        let vehicle = Vehicle::new(sc.vehicle.clone(), initial);
        Ok(World {
            deck,
            vehicle,
            wind: Wind::new(&sc.wind, stream_seed(seed, 3)),
            imu: Imu::new(sc.imu.clone(), stream_seed(seed, 4))
                .with_gyro_vibration(sc.vehicle.gyro_vibration),
            baro: Baro::new(sc.baro.clone(), stream_seed(seed, 10)),
            camera: GeometricCamera::new(sc.camera.clone(), stream_seed(seed, 5)),
            rendered: (sc.sim.camera == CameraModel::Rendered).then(|| {
                RenderedCamera::new(sc.render, sc.camera.intrinsics, stream_seed(seed, 7))
            }),
            markers: sc.markers.iter().map(|m| Vector3::from(*m)).collect(),
            deck_t0,
            hold_origin,
            hold_velocity,
            hold_yaw: yaw,
        })
    }

    /// The deck at simulation time `t`.
    pub fn deck_state(&self, t: f64) -> DeckState {
        self.deck.state(self.deck_t0 + t)
    }

    /// The autopilot input for a flight command.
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
}

/// The vehicle at rest in hover at `offset` from the deck (deck-heading axes) at deck time
/// `deck_t`, heading `yaw_offset` from the deck's, moving with the deck's mean motion.
pub fn start_state(
    sc: &Scenario,
    deck: &DeckMotion,
    deck_t: f64,
    offset: &Vector3<f64>,
    yaw_offset: f64,
) -> VehicleState {
    let d0 = deck.state(deck_t);
    let deck_yaw = d0.euler().z;
    VehicleState {
        // Mean deck pose: the oscillation-free heading and the position at t = 0.
        position: d0.position + rz(deck_yaw) * offset,
        velocity: deck.mean_velocity(),
        attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, deck_yaw + yaw_offset),
        omega: Vector3::zeros(),
        thrust: sc.vehicle.mass * crate::flight::frames::G0,
    }
}

/// Contact: the bottom of the landing gear meets the deck plane (on the deck, or half a metre
/// below its plane outside it). The touchdown, and whether it landed or crashed.
pub fn contact(
    sc: &Scenario,
    vs: &VehicleState,
    deck: &DeckState,
    t: f64,
) -> Option<(Touchdown, Outcome)> {
    let r_ih = quat_to_r(&vs.attitude);
    let gear = vs.position + r_ih * Vector3::new(0.0, 0.0, sc.vehicle.gear_height);
    let gear_d = deck.r_id.transpose() * (gear - deck.position);
    if gear_d.z < 0.0 {
        return None;
    }
    let on_deck = gear_d.x.abs() <= sc.deck_half_size[0] && gear_d.y.abs() <= sc.deck_half_size[1];
    if !(on_deck || gear_d.z > 0.5) {
        return None;
    }
    let target_td = Vector3::from(sc.guidance.touchdown_point);
    let v_rel = deck.r_id.transpose() * (vs.velocity - deck.point_velocity(&gear_d));
    let cg_d = deck.r_id.transpose() * (vs.position - deck.position) - target_td;
    let z_h: Vector3<f64> = r_ih.column(2).into();
    let z_d: Vector3<f64> = deck.r_id.column(2).into();
    let td = Touchdown {
        t,
        rel_velocity: v_rel.into(),
        miss: cg_d.xy().norm(),
        tilt: z_h.dot(&z_d).clamp(-1.0, 1.0).acos(),
        on_deck,
    };
    let c = &sc.criteria;
    let crashed = !td.on_deck
        || td.rel_velocity[2].abs() > c.crash_vertical_speed
        || td.tilt > c.crash_tilt_deg.to_radians();
    Some((
        td,
        if crashed {
            Outcome::Crashed
        } else {
            Outcome::Landed
        },
    ))
}

/// The touchdown as the contact model saw it.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Touchdown {
    pub t: f64,
    /// Vehicle velocity relative to the deck point it touches, deck axes, m/s.
    pub rel_velocity: [f64; 3],
    /// Horizontal distance of the CG from the touchdown point, deck axes, m.
    pub miss: f64,
    /// Angle between the vehicle's and the deck's z axes, rad.
    pub tilt: f64,
    /// Within the deck's extent.
    pub on_deck: bool,
}

/// Shares of error components inside ±2σ (95.4 % for a consistent Gaussian estimate).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Inside2Sigma {
    pub position: f64,
    pub attitude: f64,
}

#[derive(Clone, Copy, Debug, Serialize)]
pub struct TouchdownError {
    /// |r̂ − r|, m.
    pub position: f64,
    /// Rotation angle between estimated and true relative attitude, rad.
    pub attitude: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    Landed,
    Aborted,
    Crashed,
    Timeout,
}

/// What `summary.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub seed: u64,
    pub outcome: Outcome,
    pub safe: bool,
    pub touchdown: Option<Touchdown>,
    /// From autonomy on to contact, s.
    pub time_to_touchdown: Option<f64>,
    pub error_at_touchdown: Option<TouchdownError>,
    /// Time-averaged NEES over the tracked part of the flight (12 states).
    pub nees_mean: Option<f64>,
    pub nees_samples: u64,
    /// Share of the position and attitude error components inside ±2σ over the NEES samples.
    pub inside_2sigma: Option<Inside2Sigma>,
    pub sim_time: f64,
    pub retries: u32,
    pub phase_events: Vec<PhaseEvent>,
    /// RMS estimate error over the tracked part of the flight (after the first second).
    pub estimate_rms: Option<TouchdownError>,
    pub estimator: EstimatorStats,
    pub ukf: UkfStats,
    pub imu_rejected: u64,
    pub vision: VisionStats,
    /// Supervised restarts of flight actors (0 in the lockstep runner).
    pub restarts: u64,
    /// Sensor messages that entered the flight side and were never handled.
    pub lost_messages: u64,
}

/// One row of the time series.
#[derive(Clone, Debug)]
pub struct Record {
    pub t: f64,
    pub phase: Phase,
    pub truth: StateVector,
    pub estimate: Option<StateVector>,
    pub sigma: Option<StateVector>,
    pub setpoint: Option<Setpoint>,
    pub command: Command,
    pub vehicle_position: Vector3<f64>,
    pub deck_position: Vector3<f64>,
}

#[derive(Debug)]
pub struct RunResult {
    pub summary: Summary,
    pub series: Vec<Record>,
    pub commands: Vec<Command>,
    /// The flight side's inputs and every tick's output (when recording), for replay.
    pub trace: FlightTrace,
}

/// Options of one run.
#[derive(Clone, Copy, Debug)]
pub struct RunOptions {
    pub seed: u64,
    pub record: bool,
    /// Keep every command (for equality tests between runners).
    pub keep_commands: bool,
}

fn nees(err: &StateVector, p: &nalgebra::SMatrix<f64, NX, NX>) -> Option<f64> {
    let c = p.cholesky()?;
    Some(err.dot(&c.solve(err)))
}

/// What a physics step hands the flight side at its start.
#[derive(Clone, Copy, Debug)]
pub struct StepStart {
    pub t: f64,
    /// The IMU sample, on IMU ticks.
    pub imu: Option<ImuSample>,
    /// The barometer's sample, on its ticks (at IMU ticks only).
    pub baro: Option<BaroSample>,
    pub vehicle: VehicleState,
    pub deck: DeckState,
}

impl StepStart {
    /// The simulated autopilot's status at this step: in the air (contact ends the run), with
    /// the barometer's sample when it has one.
    pub fn autopilot_status(&self) -> AutopilotStatus {
        AutopilotStatus {
            t: self.t,
            landed: false,
            baro: self.baro,
        }
    }
}

/// What the world delivers at the end of a step, before the next IMU tick: camera frames whose
/// latency has run out by then, and the scripted operator command.
#[derive(Clone, Debug, Default)]
pub struct Deliveries {
    pub frames: Vec<CameraFrame>,
    pub operator: Option<OperatorCommand>,
}

/// The world stepped at the physics rate with its sensor schedule: the part both runners (the
/// lockstep loop and the actors) share, so that they see the same world.
pub struct WorldSim {
    pub scenario: Scenario,
    pub world: World,
    k: u64,
    t: f64,
    steps: u64,
    imu_every: u64,
    cam_period: f64,
    next_cam: f64,
    frame_seq: u64,
    in_flight: VecDeque<(f64, CameraFrame)>,
    input: AutopilotInput,
    autonomy_t: Option<f64>,
    touchdown: Option<Touchdown>,
    ended: Option<Outcome>,
    faults: Option<SensorFaults>,
    /// The scene's clutter (reflections, ship lights, flicker): its own random stream.
    clutter_rng: ChaCha8Rng,
    /// Whole frames lost on the way (`camera.frame_drop_prob`): their own random stream.
    drop_rng: ChaCha8Rng,
}

impl WorldSim {
    pub fn new(scenario: &Scenario, seed: u64) -> Result<Self, RunError> {
        let sc = scenario;
        let dt = sc.sim.physics_dt;
        if !(dt > 0.0
            && dt <= 0.01
            && sc.sim.duration > 0.0
            && sc.imu.rate_hz > 0.0
            && sc.camera.rate_hz > 0.0)
        {
            return Err(RunError::Invalid(
                "sim.physics_dt must be in (0, 0.01], sim.duration, imu.rate_hz and camera.rate_hz positive".into(),
            ));
        }
        let world = World::new(scenario, seed)?;
        let input = world.autopilot_input(0.0, &Command::hold(0.0));
        Ok(WorldSim {
            scenario: scenario.clone(),
            world,
            k: 0,
            t: 0.0,
            steps: (sc.sim.duration / dt).ceil() as u64,
            imu_every: (1.0 / (sc.imu.rate_hz * dt)).round().max(1.0) as u64,
            cam_period: 1.0 / sc.camera.rate_hz,
            next_cam: 0.0,
            frame_seq: 0,
            in_flight: VecDeque::new(),
            input,
            autonomy_t: None,
            touchdown: None,
            ended: None,
            faults: None,
            clutter_rng: ChaCha8Rng::seed_from_u64(stream_seed(seed, 8)),
            drop_rng: ChaCha8Rng::seed_from_u64(stream_seed(seed, 9)),
        })
    }

    /// Injects the sensor faults of a plan (camera dropouts, occlusions, spurious lights, IMU
    /// NaN and spikes).
    pub fn set_sensor_faults(&mut self, plan: &FaultPlan, seed: u64) {
        let f = SensorFaults::new(plan, stream_seed(seed, 6));
        self.faults = (!f.is_empty()).then_some(f);
    }

    pub fn sensor_fault_stats(&self) -> Option<SensorFaultStats> {
        self.faults.as_ref().map(|f| *f.stats())
    }

    pub fn time(&self) -> f64 {
        self.t
    }
    pub fn physics_dt(&self) -> f64 {
        self.scenario.sim.physics_dt
    }
    pub fn ended(&self) -> Option<Outcome> {
        self.ended
    }
    pub fn touchdown(&self) -> Option<Touchdown> {
        self.touchdown
    }
    /// When the operator enabled autonomy.
    pub fn autonomy_time(&self) -> Option<f64> {
        self.autonomy_t
    }
    /// Ends the flight (e.g. aborted for good) if it has not ended.
    pub fn end(&mut self, outcome: Outcome) {
        self.ended.get_or_insert(outcome);
    }

    /// Starts the next physics step: ends the flight on contact or at the time limit, else
    /// samples the IMU on IMU ticks.
    pub fn begin_step(&mut self) -> Option<StepStart> {
        if self.ended.is_some() {
            return None;
        }
        if self.k >= self.steps {
            self.ended = Some(Outcome::Timeout);
            return None;
        }
        let sc = &self.scenario;
        let t = self.k as f64 * sc.sim.physics_dt;
        self.t = t;
        let deck = self.world.deck_state(t);
        let vs = *self.world.vehicle.state();
        if let Some((td, outcome)) = contact(sc, &vs, &deck, t) {
            self.touchdown = Some(td);
            self.ended = Some(outcome);
            return None;
        }
        let mut imu = self.k.is_multiple_of(self.imu_every).then(|| {
            self.world
                .imu
                .sample(t, &vs, &self.world.vehicle.acceleration())
        });
        if let (Some(s), Some(f)) = (imu.as_mut(), self.faults.as_mut()) {
            f.apply_imu(s);
        }
        let baro = if imu.is_some() {
            self.world.baro.sample(t, vs.position.z)
        } else {
            None
        };
        Some(StepStart {
            t,
            imu,
            baro,
            vehicle: vs,
            deck,
        })
    }

    /// Ends the step: `command` (the flight side's answer to this step's IMU sample, if any)
    /// takes effect, the camera captures, the vehicle moves, and what is due before the next IMU
    /// tick is delivered.
    pub fn end_step(&mut self, command: Option<&Command>) -> Deliveries {
        let t = self.t;
        if let Some(c) = command {
            self.input = self.world.autopilot_input(t, c);
        }
        let dt = self.scenario.sim.physics_dt;
        let vs = *self.world.vehicle.state();
        if t + 1e-12 >= self.next_cam {
            self.next_cam += self.cam_period;
            let deck = self.world.deck_state(t);
            let mask = self.faults.as_ref().map_or(0, |f| f.occluded_mask(t));
            // Occluded lights are left out before projection (frames are unlabelled).
            let occluded;
            let visible = if mask == 0 {
                &self.world.markers[..]
            } else {
                occluded = (0..self.world.markers.len())
                    .filter(|i| mask & (1 << i) == 0)
                    .map(|i| self.world.markers[i])
                    .collect::<Vec<_>>();
                &occluded[..]
            };
            // Reflections, ship lights and flicker (`[clutter]`), over the unoccluded markers.
            let scene = (!self.scenario.clutter.is_empty()).then(|| {
                clutter::scene_lights(
                    &self.scenario.clutter,
                    &deck,
                    visible,
                    &mut self.clutter_rng,
                )
            });
            let (visible, gains) = match &scene {
                Some(l) => (&l.points[..], Some(&l.gains[..])),
                None => (visible, None),
            };
            let intr = &self.scenario.camera.intrinsics;
            let size = (intr.width, intr.height);
            let seq = self.frame_seq;
            let faults = self.faults.as_mut();
            let frame = match self.world.rendered.as_mut() {
                None => {
                    let mut px = self.world.camera.capture(t, seq, &vs, &deck, visible);
                    if let Some(f) = faults {
                        f.apply_frame(t, &mut px, size);
                    }
                    CameraFrame::Pixels(px)
                }
                Some(cam) => {
                    let image = cam.capture(&self.world.camera, &vs, &deck, visible, gains, |px| {
                        if let Some(f) = faults {
                            f.apply_frame(t, px, size);
                        }
                    });
                    CameraFrame::Image(ImageFrame {
                        t_capture: t,
                        seq,
                        image: Arc::new(image),
                    })
                }
            };
            self.frame_seq += 1;
            let p_drop = self.scenario.camera.frame_drop_prob;
            if p_drop == 0.0 || !self.drop_rng.random_bool(p_drop) {
                self.in_flight
                    .push_back((t + self.scenario.camera.latency_s, frame));
            }
        }
        let wind = self.world.wind.step(dt);
        self.world.vehicle.step(dt, &self.input, &wind);
        let v = &self.world.vehicle;
        self.world.imu.accumulate(dt, v.state(), &v.acceleration());
        self.k += 1;
        let mut out = Deliveries::default();
        if self.k.is_multiple_of(self.imu_every) {
            let t_next = self.k as f64 * dt;
            while self.in_flight.front().is_some_and(|(td, _)| *td <= t_next) {
                out.frames
                    .push(self.in_flight.pop_front().expect("front").1);
            }
            if self.autonomy_t.is_none() && t_next >= self.scenario.sim.autonomy_at {
                self.autonomy_t = Some(t_next);
                out.operator = Some(OperatorCommand::EnableAutonomy);
            }
        }
        out
    }
}

/// The world's state when the flight ends, for the summary.
#[derive(Clone, Copy, Debug)]
pub struct WorldEnd {
    pub outcome: Option<Outcome>,
    pub touchdown: Option<Touchdown>,
    pub autonomy_t: Option<f64>,
    pub sim_time: f64,
    pub vehicle: VehicleState,
    pub deck: DeckState,
}

impl WorldSim {
    pub fn end_state(&self) -> WorldEnd {
        WorldEnd {
            outcome: self.ended,
            touchdown: self.touchdown,
            autonomy_t: self.autonomy_t,
            sim_time: self.t,
            vehicle: *self.world.vehicle.state(),
            deck: self.world.deck_state(self.t),
        }
    }

    /// A command outside the step cycle (late, or the failsafe's): in force from the next step.
    pub fn apply_command(&mut self, c: &Command) {
        self.input = self.world.autopilot_input(self.t, c);
    }
}

/// Records a flight for its summary and time series: both runners feed it the same things.
pub struct FlightRecorder {
    name: String,
    criteria: super::scenario::Criteria,
    record: bool,
    keep_commands: bool,
    rec_every: u64,
    ticks: u64,
    series: Vec<Record>,
    commands: Vec<Command>,
    nees_sum: f64,
    nees_n: u64,
    /// Sums of squared position and attitude errors over the NEES samples.
    err_sq: [f64; 2],
    /// Position and attitude error components inside ±2σ over the NEES samples.
    inside: [u64; 2],
    init_t: Option<f64>,
    events: Vec<PhaseEvent>,
    err_td: Option<TouchdownError>,
    last_estimate: Option<DeckEstimate>,
    last_phase: Phase,
    abort_since: Option<f64>,
    trace: FlightTrace,
}

/// One IMU tick as the recorder sees it.
pub struct TickRecord<'a> {
    pub start: &'a StepStart,
    pub phase: Phase,
    pub estimate: Option<&'a DeckEstimate>,
    pub setpoint: Option<&'a Setpoint>,
    pub command: &'a Command,
    pub events: &'a [PhaseEvent],
}

impl FlightRecorder {
    pub fn new(sc: &Scenario, opts: &RunOptions) -> Self {
        FlightRecorder {
            name: sc.name.clone(),
            criteria: sc.criteria.clone(),
            record: opts.record,
            keep_commands: opts.keep_commands,
            rec_every: (sc.imu.rate_hz / sc.sim.record_rate_hz).round().max(1.0) as u64,
            ticks: 0,
            series: Vec::new(),
            commands: Vec::new(),
            nees_sum: 0.0,
            nees_n: 0,
            err_sq: [0.0; 2],
            inside: [0; 2],
            init_t: None,
            events: Vec::new(),
            err_td: None,
            last_estimate: None,
            last_phase: Phase::Idle,
            abort_since: None,
            trace: FlightTrace::default(),
        }
    }

    /// Traces an input the estimator has handled (when recording).
    pub fn trace_estimator(&mut self, e: EstimatorEvent) {
        if self.record {
            self.trace.estimator.push(e);
        }
    }

    /// Traces an input guidance has handled (when recording).
    pub fn trace_guidance(&mut self, e: GuidanceEvent) {
        if self.record {
            self.trace.guidance.push(e);
        }
    }

    /// Traces a frame the estimator has handled (when recording; boxed only then).
    pub fn trace_frame(&mut self, f: &Frame) {
        if self.record {
            self.trace
                .estimator
                .push(EstimatorEvent::Frame(Box::new(f.clone())));
        }
    }

    /// Traces a tick's output (when recording; σ is worked out only then).
    pub fn trace_tick(
        &mut self,
        tick: u64,
        t: f64,
        phase: Phase,
        command: Command,
        estimate: Option<&DeckEstimate>,
    ) {
        if self.record {
            self.trace
                .ticks
                .push(TickOutput::new(tick, t, phase, command, estimate));
        }
    }

    pub fn phase(&self) -> Phase {
        self.last_phase
    }

    /// Records one tick; returns true when the flight has been aborted for good (in abort with
    /// no retries left for `settle + 5 s`).
    pub fn on_tick(&mut self, r: &TickRecord, retries_left: bool, settle_s: f64) -> bool {
        let t = r.start.t;
        self.ticks += 1;
        self.events.extend_from_slice(r.events);
        if self.keep_commands {
            self.commands.push(*r.command);
        }
        let truth = true_relative_state(&r.start.vehicle, &r.start.deck);
        if let Some(e) = r.estimate {
            let t0 = *self.init_t.get_or_insert(t);
            let err = state_error(&e.x, &truth);
            if t - t0 >= 1.0
                && let Some(v) = nees(&err, &e.p)
            {
                self.nees_sum += v;
                self.nees_n += 1;
                self.err_sq[0] += err.fixed_rows::<3>(0).norm_squared();
                self.err_sq[1] += err.fixed_rows::<3>(3).norm_squared();
                let s = e.sigma();
                for i in 0..6 {
                    if err[i].abs() <= 2.0 * s[i] {
                        self.inside[i / 3] += 1;
                    }
                }
            }
        } else {
            self.init_t = None;
        }
        self.last_estimate = r.estimate.copied();
        if self.record && (self.ticks - 1).is_multiple_of(self.rec_every) {
            self.series.push(Record {
                t,
                phase: r.phase,
                truth,
                estimate: r.estimate.map(|e| e.x),
                sigma: r.estimate.map(|e| e.sigma()),
                setpoint: r.setpoint.copied(),
                command: *r.command,
                vehicle_position: r.start.vehicle.position,
                deck_position: r.start.deck.position,
            });
        }
        self.last_phase = r.phase;
        if r.phase == Phase::Abort {
            let since = *self.abort_since.get_or_insert(t);
            !retries_left && t - since > settle_s + 5.0
        } else {
            self.abort_since = None;
            false
        }
    }

    /// The summary and records once the flight has ended.
    pub fn finish(mut self, end: &WorldEnd, seed: u64, flight: FlightStats) -> RunResult {
        let mut outcome = end.outcome.unwrap_or(Outcome::Timeout);
        if outcome == Outcome::Timeout && self.last_phase == Phase::Abort {
            outcome = Outcome::Aborted;
        }
        let touchdown = end.touchdown;
        if let (Some(_), Some(e)) = (touchdown, self.last_estimate) {
            let truth = true_relative_state(&end.vehicle, &end.deck);
            self.err_td = Some(TouchdownError {
                position: (e.r() - truth.fixed_rows::<3>(0)).norm(),
                attitude: attitude_error(&e.euler(), &truth.fixed_rows::<3>(3).into_owned()),
            });
        }
        let safe =
            outcome == Outcome::Landed && touchdown.is_some_and(|td| self.criteria.is_safe(&td));
        let summary = Summary {
            scenario: self.name.clone(),
            seed,
            outcome,
            safe,
            touchdown,
            time_to_touchdown: match (touchdown, end.autonomy_t) {
                (Some(td), Some(ta)) => Some(td.t - ta),
                _ => None,
            },
            error_at_touchdown: self.err_td,
            nees_mean: (self.nees_n > 0).then(|| self.nees_sum / self.nees_n as f64),
            nees_samples: self.nees_n,
            inside_2sigma: (self.nees_n > 0).then(|| Inside2Sigma {
                position: self.inside[0] as f64 / (3 * self.nees_n) as f64,
                attitude: self.inside[1] as f64 / (3 * self.nees_n) as f64,
            }),
            estimate_rms: (self.nees_n > 0).then(|| TouchdownError {
                position: (self.err_sq[0] / self.nees_n as f64).sqrt(),
                attitude: (self.err_sq[1] / self.nees_n as f64).sqrt(),
            }),
            sim_time: end.sim_time,
            retries: flight.retries,
            phase_events: self.events,
            estimator: flight.estimator,
            ukf: flight.ukf,
            imu_rejected: flight.imu_rejected,
            vision: flight.vision,
            restarts: flight.restarts,
            lost_messages: flight.lost_messages,
        };
        RunResult {
            summary,
            series: self.series,
            commands: self.commands,
            trace: self.trace,
        }
    }
}

/// Counters of the flight side that go into the summary.
#[derive(Clone, Copy, Debug, Default)]
pub struct FlightStats {
    pub retries: u32,
    pub estimator: EstimatorStats,
    pub ukf: UkfStats,
    pub imu_rejected: u64,
    pub vision: VisionStats,
    pub restarts: u64,
    pub lost_messages: u64,
}

/// The lockstep runner: the world and one [`FlightCore`] in one loop.
pub struct Lockstep {
    pub sim: WorldSim,
    pub core: FlightCore,
    pub vision: Vision,
    recorder: FlightRecorder,
    opts: RunOptions,
    imu_rejected: u64,
    /// Ticks so far (one per IMU sample).
    ticks: u64,
}

impl Lockstep {
    /// The lockstep runner with the sensor faults of a plan (actor faults need the actors).
    pub fn with_faults(
        scenario: &Scenario,
        opts: RunOptions,
        plan: &FaultPlan,
    ) -> Result<Self, RunError> {
        let mut ls = Lockstep::new(scenario, opts)?;
        ls.sim.set_sensor_faults(plan, opts.seed);
        Ok(ls)
    }

    pub fn new(scenario: &Scenario, opts: RunOptions) -> Result<Self, RunError> {
        let sim = WorldSim::new(scenario, opts.seed)?;
        let flight: FlightConfig = scenario.flight_config();
        let core = FlightCore::new(&flight)?;
        Ok(Lockstep {
            vision: Vision::new(
                scenario.intrinsics(),
                BearingTracker::new(scenario.sim.tracker_gate, 2.5 / scenario.camera.rate_hz),
                None,
            ),
            recorder: FlightRecorder::new(scenario, &opts),
            sim,
            core,
            opts,
            imu_rejected: 0,
            ticks: 0,
        })
    }

    /// Runs images through `detector` (needed with the rendered camera).
    pub fn with_detector(mut self, detector: Box<dyn LightDetector>) -> Self {
        self.vision.set_detector(detector);
        self
    }

    /// Simulated time of the last step.
    pub fn time(&self) -> f64 {
        self.sim.time()
    }

    /// The simulated world.
    pub fn world(&self) -> &World {
        &self.sim.world
    }

    pub fn is_finished(&self) -> bool {
        self.sim.ended().is_some()
    }

    /// Steps until `t_end` or the end of the flight.
    pub fn advance(&mut self, t_end: f64) {
        while self.time() < t_end && self.step() {}
    }

    /// One physics step; false once the flight has ended.
    pub fn step(&mut self) -> bool {
        self.step_with(&mut |_, _| {})
    }

    /// [`step`](Self::step) with the flight side's command passed through `shape` (time, command)
    /// on its way to the autopilot: what the loop-margin analysis injects at the loop's break.
    pub fn step_with(&mut self, shape: &mut dyn FnMut(f64, &mut Command)) -> bool {
        let Some(start) = self.sim.begin_step() else {
            return false;
        };
        let mut command = None;
        if let Some(imu) = &start.imu {
            self.recorder.trace_estimator(EstimatorEvent::Imu(*imu));
            let n = self.ticks;
            self.ticks += 1;
            if self.core.on_imu(imu).is_err() {
                self.imu_rejected += 1;
            }
            let status = start.autopilot_status();
            if status.baro.is_some() {
                self.recorder
                    .trace_guidance(GuidanceEvent::Autopilot(status));
            }
            self.core.on_autopilot(&status);
            let tick = self.core.tick(start.t);
            // One tick per IMU sample here: the tick's number is the sample's.
            self.recorder
                .trace_guidance(GuidanceEvent::Estimate { t: start.t, imu: n });
            if tick.reset_estimator {
                self.recorder
                    .trace_estimator(EstimatorEvent::Reset { t: start.t });
            }
            self.recorder
                .trace_tick(n, start.t, tick.phase, tick.command, tick.estimate.as_ref());
            let phases = &self.sim.scenario.phases;
            let done = self.recorder.on_tick(
                &TickRecord {
                    start: &start,
                    phase: tick.phase,
                    estimate: tick.estimate.as_ref(),
                    setpoint: tick.setpoint.as_ref(),
                    command: &tick.command,
                    events: &tick.events,
                },
                self.core.guidance.retries() < phases.max_retries,
                phases.retry_settle_s,
            );
            if done {
                self.sim.end(Outcome::Aborted);
            }
            let mut applied = tick.command;
            shape(start.t, &mut applied);
            command = Some(applied);
        }
        let d = self.sim.end_step(command.as_ref());
        for f in &d.frames {
            if let Some(frame) = self.vision.process(f) {
                self.core.on_frame(&frame);
                self.recorder.trace_frame(&frame);
            }
        }
        if let Some(op) = d.operator {
            self.core.on_operator(op);
            let t = self.sim.time();
            if op == OperatorCommand::ResetEstimator {
                self.recorder.trace_estimator(EstimatorEvent::Reset { t });
            }
            self.recorder
                .trace_guidance(GuidanceEvent::Operator { t, command: op });
        }
        true
    }

    /// Flies the scenario to its end.
    pub fn run(mut self) -> RunResult {
        while self.step() {}
        self.finish()
    }

    /// The summary and records of the flight so far.
    pub fn finish(self) -> RunResult {
        let stats = FlightStats {
            retries: self.core.guidance.retries(),
            estimator: *self.core.estimator.stats(),
            ukf: self.core.estimator.ukf_stats(),
            imu_rejected: self.imu_rejected,
            vision: *self.vision.stats(),
            restarts: 0,
            lost_messages: 0,
        };
        self.recorder
            .finish(&self.sim.end_state(), self.opts.seed, stats)
    }
}

/// Flies one scenario with one seed.
/// With the rendered camera it needs a detector: use [`Lockstep::with_detector`].
pub fn run(scenario: &Scenario, opts: RunOptions) -> Result<RunResult, RunError> {
    if scenario.sim.camera == CameraModel::Rendered {
        return Err(RunError::Invalid(
            "the rendered camera needs a light detector (Lockstep::with_detector)".into(),
        ));
    }
    Ok(Lockstep::new(scenario, opts)?.run())
}
