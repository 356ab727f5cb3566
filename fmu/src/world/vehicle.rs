//! The vehicle FMU's model: the airframe, camera and tracker it steps over the deck it is given,
//! the communication step with its physics substeps, contact and riding on the deck, and the
//! sensor and truth outputs.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use deckland_flight::camera::BearingTracker;
use deckland_flight::frames::{G0, euler_to_r, quat_to_r, r_to_euler};
use deckland_flight::types::{Command, CommandMode, PixelFrame};
use deckland_world::airframe::{Airframe, CameraClock, LatencyQueue};
use deckland_world::camera::GeometricCamera;
use deckland_world::deck::DeckState;
use deckland_world::runner::{Outcome, Touchdown, contact, stream_seed, true_relative_state};
use deckland_world::scenario::Scenario;
use deckland_world::vehicle::{InnerLoop, VehicleState};

use super::vehicle_table::vehicle_table;
use crate::vars::{MAX_DETECTIONS, MAX_MARKERS, Values};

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
