//! The simulated world of one run (deck, vehicle, wind, IMU, barometer, cameras) and its stepper
//! [`WorldSim`]: fixed physics steps, sensor deliveries and the autopilot's input, the same for
//! the lockstep loop and the actors' world.

use std::sync::Arc;

use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use deckland_flight::frames::rz;
use deckland_flight::types::{AutopilotStatus, BaroSample, Command, ImuSample, OperatorCommand};
use deckland_flight::vision::{CameraFrame, ImageFrame};

use super::airframe::{Airframe, CameraClock, LatencyQueue};
use super::camera::GeometricCamera;
use super::clutter;
use super::contact::{Outcome, Touchdown, contact};
use super::deck::{DeckMotion, DeckState};
use super::faults::{FaultPlan, SensorFaultStats, SensorFaults};
use super::render::RenderedCamera;
use super::results::RunError;
use super::scenario::{CameraModel, Scenario};
use super::truth::stream_seed;
use super::vehicle::{AutopilotInput, VehicleState};

/// The simulated world: deck, vehicle with its autopilot, wind, IMU and camera.
pub struct World {
    pub deck: DeckMotion,
    /// The vehicle, its wind, IMU, barometer and hold.
    pub airframe: Airframe,
    pub camera: GeometricCamera,
    /// The rendered camera, when the scenario's camera model is `rendered`.
    pub rendered: Option<RenderedCamera>,
    pub markers: Vec<Vector3<f64>>,
    /// Deck motion time at simulation time 0 (a per-seed phase of the deck motion).
    deck_t0: f64,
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
        // The pilot holds the start point, moving with the deck's mean motion.
        let yaw = deck.state(deck_t0).euler().z + yaw_offset;
        Ok(World {
            deck,
            airframe: Airframe::new(sc, seed, initial, yaw),
            camera: GeometricCamera::new(sc.camera.clone(), stream_seed(seed, 5)),
            rendered: (sc.sim.camera == CameraModel::Rendered).then(|| {
                RenderedCamera::new(sc.render, sc.camera.intrinsics, stream_seed(seed, 7))
            }),
            markers: sc.markers.iter().map(|m| Vector3::from(*m)).collect(),
            deck_t0,
        })
    }

    /// The deck at simulation time `t`.
    pub fn deck_state(&self, t: f64) -> DeckState {
        self.deck.state(self.deck_t0 + t)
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
        thrust: sc.vehicle.mass * deckland_flight::frames::G0,
    }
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
    camera_clock: CameraClock,
    frame_seq: u64,
    in_flight: LatencyQueue<CameraFrame>,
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
        let input = world.airframe.autopilot_input(0.0, &Command::hold(0.0));
        Ok(WorldSim {
            scenario: scenario.clone(),
            world,
            k: 0,
            t: 0.0,
            steps: (sc.sim.duration / dt).ceil() as u64,
            imu_every: (1.0 / (sc.imu.rate_hz * dt)).round().max(1.0) as u64,
            camera_clock: CameraClock::new(sc.camera.rate_hz, 0.0),
            frame_seq: 0,
            in_flight: LatencyQueue::new(sc.camera.latency_s),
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
        let vs = *self.world.airframe.vehicle.state();
        if let Some((td, outcome)) = contact(sc, &vs, &deck, t) {
            self.touchdown = Some(td);
            self.ended = Some(outcome);
            return None;
        }
        let a = &mut self.world.airframe;
        let mut imu = self
            .k
            .is_multiple_of(self.imu_every)
            .then(|| a.imu.sample(t, &vs, &a.vehicle.acceleration()));
        if let (Some(s), Some(f)) = (imu.as_mut(), self.faults.as_mut()) {
            f.apply_imu(s);
        }
        let baro = if imu.is_some() {
            self.world.airframe.baro.sample(t, vs.position.z)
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
            self.input = self.world.airframe.autopilot_input(t, c);
        }
        let dt = self.scenario.sim.physics_dt;
        let vs = *self.world.airframe.vehicle.state();
        if self.camera_clock.capture_at(t) {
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
                self.in_flight.push(t, frame);
            }
        }
        self.world.airframe.substep(dt, &self.input);
        self.k += 1;
        let mut out = Deliveries::default();
        if self.k.is_multiple_of(self.imu_every) {
            let t_next = self.k as f64 * dt;
            while let Some(f) = self.in_flight.pop_due(t_next) {
                out.frames.push(f);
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
            vehicle: *self.world.airframe.vehicle.state(),
            deck: self.world.deck_state(self.t),
        }
    }

    /// A command outside the step cycle (late, or the failsafe's): in force from the next step.
    pub fn apply_command(&mut self, c: &Command) {
        self.input = self.world.airframe.autopilot_input(self.t, c);
    }
}
