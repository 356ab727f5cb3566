//! Trajectory following (30)–(32), the thrust/attitude solve (33)–(37) and the touchdown
//! controller (Trajectory Following Controller and Touchdown Controller sections).
//!
//! The follower works on the vehicle CG relative to the touchdown target in deck axes, the same
//! coordinates as [`Setpoint`] from [`super::guidance::TauGuidance`]. The paper takes the
//! commanded relative acceleration as the inertial one (the estimator's deck moves at constant
//! velocity); with `deck_accel_tau_s` the deck's own acceleration, from an observer
//! ([`Controller::observe_deck`]), is added. It is rotated into NED with `r_id` and then into the
//! vehicle's heading frame with `Rz(ψ)ᵀ` before roll and pitch are solved (erratum 7).
//!
//! The heading frame is NED yawed by the vehicle heading `ψ`: `x` forward, `y` right, `z` down.
//! With the ZYX attitude `r_ih = Rz(ψ)·Ry(θ)·Rx(φ)` and thrust `T` along body `−z`, (33) becomes
//! (34) in that frame exactly, with no small-angle assumption.
//!
//! Beyond the paper, the follower rejects disturbances (drag in wind and gusts, a wrong mass or
//! hover thrust, an accelerometer bias) with three states ([`ControlState`]), besides the deck
//! observer's:
//!
//! * the drag measured: thrust acts along body `−z` only, so the accelerometer's body-`x`/`y`
//!   specific force (less the estimated bias) is the other forces per mass; rotated to NED and
//!   low-passed (`drag_tau`) it is taken off the acceleration the thrust must give;
//! * integral action on the position error, kept as an acceleration in NED, clamped
//!   (`integral_max`) and frozen while a limit is active (anti-windup), integrated in the follow
//!   and hold modes only (the touchdown controller aims below the deck on purpose) and reset when
//!   deckland takes over control: what the drag measurement leaves (its bias, model errors);
//!   the thrust scale below learns in every mode until the gear reaches the deck (the estimate
//!   at the touchdown point: from there the deck's reaction is in the accelerometer), so that the
//!   touchdown controller's gentle push into the deck does not stall on a thrust error;
//! * the thrust scale `s` (thrust the rotors give per newton commanded), from the accelerometer's
//!   body-`z` specific force against the command lagged by `thrust_lag_s`
//!   (`s ≈ −m·(f_z − b_z) / T_lagged`, low-passed with `thrust_scale_tau`); the command is the
//!   wanted thrust divided by `s`.
//!
//! The states integrate over the time between steps; after a gap longer than
//! [`CONTINUOUS_GAP_S`] (a stalled runner, lost estimates) they start again from the present
//! instead of integrating across it.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::frames::{G0, rz};
use super::types::{Command, CommandMode, ImuSample, Setpoint};

/// The longest time between two control steps integrated as one interval, s (20 ticks at 200 Hz,
/// 2 at the slowest 20 Hz a runner should step at).
pub const CONTINUOUS_GAP_S: f64 = 0.1;

/// Feed-forward + PD "virtual spring", (30)–(32), per axis:
/// `ẍ_cmd = (k/m)(x_traj − x) + (b/m)(ẋ_traj − ẋ) + ẍ_traj`.
pub fn follower_accel(
    k: &[f64; 3],
    b: &[f64; 3],
    mass: f64,
    sp: &Setpoint,
    pos: &Vector3<f64>,
    vel: &Vector3<f64>,
) -> Vector3<f64> {
    let k = Vector3::from(*k) / mass;
    let b = Vector3::from(*b) / mass;
    k.component_mul(&(sp.position - pos)) + b.component_mul(&(sp.velocity - vel)) + sp.acceleration
}

/// Exact inverse of (34): thrust (N), roll and pitch (rad) that give the inertial acceleration `a`
/// (heading frame, z down): `T = m·√(aₓ² + a_y² + (g − a_z)²)`, `φ = asin(m·a_y/T)`,
/// `θ = atan2(−aₓ, g − a_z)`. Zero thrust (free fall) gives level attitude.
pub fn thrust_attitude_from_accel(mass: f64, a: &Vector3<f64>) -> (f64, f64, f64) {
    let fz = G0 - a.z;
    let thrust = mass * (a.x * a.x + a.y * a.y + fz * fz).sqrt();
    if thrust == 0.0 {
        return (0.0, 0.0, 0.0);
    }
    let roll = (mass * a.y / thrust).clamp(-1.0, 1.0).asin();
    let pitch = (-a.x).atan2(fz);
    (thrust, roll, pitch)
}

/// (34) forward: the inertial acceleration (heading frame, z down) of thrust `T` at `(φ, θ)`:
/// `m·aₓ = −T·sinθ·cosφ`, `m·a_y = T·sinφ`, `m·(g − a_z) = T·cosθ·cosφ`.
pub fn accel_from_thrust_attitude(mass: f64, thrust: f64, roll: f64, pitch: f64) -> Vector3<f64> {
    let (sf, cf) = roll.sin_cos();
    let (st, ct) = pitch.sin_cos();
    let f = thrust / mass;
    Vector3::new(-f * st * cf, f * sf, G0 - f * ct * cf)
}

/// The paper's small-angle solve as printed, (35)–(37): `T = m(g − a_z)`, `φ = m·a_y/T`,
/// `θ = −m·aₓ/T`. Agrees with [`thrust_attitude_from_accel`] to second order in the horizontal
/// acceleration near hover; the controller uses the exact form.
pub fn small_angle_thrust_attitude(mass: f64, a: &Vector3<f64>) -> (f64, f64, f64) {
    let thrust = mass * (G0 - a.z);
    (thrust, mass * a.y / thrust, -mass * a.x / thrust)
}

/// Which limits [`apply_limits`] enforced.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LimitFlags {
    /// Horizontal acceleration clamped to `accel_max`.
    pub accel: bool,
    /// Horizontal acceleration cut to keep the tilt within `tilt_max_deg`.
    pub tilt: bool,
    /// Vertical acceleration raised so the thrust is at least `thrust_min_n`.
    pub thrust_min: bool,
    /// Vertical or horizontal acceleration cut so the thrust is at most `thrust_max_n`.
    pub thrust_max: bool,
}

impl LimitFlags {
    pub fn any(&self) -> bool {
        self.accel || self.tilt || self.thrust_min || self.thrust_max
    }
}

/// Limits a commanded inertial acceleration (any frame with `z` down, e.g. the heading frame).
///
/// The vertical has priority: the specific force `g − a_z` is first clamped to
/// `[thrust_min_n, thrust_max_n]/m`; then the horizontal acceleration, after the optional
/// `accel_max` clamp, is scaled down (direction kept) to the smaller of the tilt bound
/// `(g − a_z)·tan(tilt_max)` and the thrust left over, `√((T_max/m)² − (g − a_z)²)`.
pub fn apply_limits(
    cfg: &ControlConfig,
    mass: f64,
    a: &Vector3<f64>,
) -> (Vector3<f64>, LimitFlags) {
    let mut flags = LimitFlags::default();
    let (f_min, f_max) = (cfg.thrust_min_n / mass, cfg.thrust_max_n / mass);
    let fz_wanted = G0 - a.z;
    let fz = fz_wanted.clamp(f_min, f_max);
    flags.thrust_min = fz_wanted < f_min;
    flags.thrust_max = fz_wanted > f_max;

    let mut h = a.xy();
    if let Some(a_max) = cfg.accel_max
        && h.norm() > a_max
    {
        h *= a_max / h.norm();
        flags.accel = true;
    }
    let h_tilt = fz * cfg.tilt_max_deg.to_radians().tan();
    let h_thrust = (f_max * f_max - fz * fz).max(0.0).sqrt();
    let h_norm = h.norm();
    if h_norm > h_tilt.min(h_thrust) {
        flags.tilt |= h_tilt <= h_thrust;
        flags.thrust_max |= h_thrust < h_tilt;
        h *= h_tilt.min(h_thrust) / h_norm;
    }
    // Unclamped vertical passes through bit for bit.
    let az = if flags.thrust_min || fz_wanted > f_max {
        G0 - fz
    } else {
        a.z
    };
    (Vector3::new(h.x, h.y, az), flags)
}

/// An invalid controller configuration value.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("control config: `{field}` = {value}: {reason}")]
pub struct ControlConfigError {
    pub field: &'static str,
    pub value: f64,
    pub reason: &'static str,
}

fn default_k() -> [f64; 3] {
    [1.0; 3]
}
fn default_b() -> [f64; 3] {
    [2.0; 3]
}
fn default_tilt_max_deg() -> f64 {
    20.0
}
fn default_touchdown_depth() -> f64 {
    0.10
}
fn default_integral_max() -> f64 {
    1.0
}
fn default_thrust_scale_range() -> [f64; 2] {
    [0.5, 2.0]
}

/// Trajectory follower and touchdown controller settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    /// Spring gains `k_x, k_y, k_z` of (30)–(32), N/m (divided by the mass); Table 2: 1, 1, 1
    /// (default). Must be > 0.
    #[serde(default = "default_k")]
    pub k: [f64; 3],
    /// Damper gains `b_x, b_y, b_z` of (30)–(32), N·s/m (divided by the mass); Table 2: 2, 2, 2
    /// (default). Must be ≥ 0.
    #[serde(default = "default_b")]
    pub b: [f64; 3],
    /// Largest tilt of the thrust from vertical, degrees, in (0, 90); default 20.
    #[serde(default = "default_tilt_max_deg")]
    pub tilt_max_deg: f64,
    /// Least total thrust, N, ≥ 0 and below the hover thrust `m·g`.
    pub thrust_min_n: f64,
    /// Most total thrust, N, above the hover thrust `m·g`.
    pub thrust_max_n: f64,
    /// Vertical gap (m, ≥ 0) below which guidance hands over to the touchdown controller.
    pub touchdown_switch_gap: f64,
    /// How far below the deck surface, directly under the vehicle, the touchdown controller aims
    /// the CG, m, ≥ 0; the paper uses 0.10 (default).
    #[serde(default = "default_touchdown_depth")]
    pub touchdown_depth: f64,
    /// With it, the touchdown controller descends at this speed relative to the deck, m/s > 0,
    /// instead of aiming `touchdown_depth` below it: its velocity loop follows the deck's heave
    /// and the contact speed is this one whatever the gains (a spring to a point below the deck
    /// meets it at `k/b` times the distance: 0.75 m/s at full scale's vertical gains). None (the
    /// paper's controller) by default.
    #[serde(default)]
    pub touchdown_speed: Option<f64>,
    /// Optional clamp of the horizontal commanded acceleration, m/s², > 0; none by default.
    #[serde(default)]
    pub accel_max: Option<f64>,
    /// Integral gains `k_i` on the position error per deck axis, N/(m·s) (divided by the mass),
    /// ≥ 0; none (the paper's follower) by default.
    #[serde(default)]
    pub ki: [f64; 3],
    /// Largest integral action on each NED axis, m/s², > 0; default 1.
    #[serde(default = "default_integral_max")]
    pub integral_max: f64,
    /// Time constant of the thrust-scale estimate, s; 0 (default) keeps the scale at 1.
    #[serde(default)]
    pub thrust_scale_tau: f64,
    /// Lag of the rotors' thrust behind the command that the estimate assumes, s, ≥ 0.
    #[serde(default)]
    pub thrust_lag_s: f64,
    /// Bounds of the thrust scale, `[low, high]` with `0 < low ≤ 1 ≤ high`; default [0.5, 2].
    #[serde(default = "default_thrust_scale_range")]
    pub thrust_scale_range: [f64; 2],
    /// Time constant of the low-pass on the measured drag, s; 0 (default) leaves drag out.
    #[serde(default)]
    pub drag_tau: f64,
    /// With it, the deck's own acceleration is fed forward: a third-order observer of the
    /// vehicle's NED position from the target (from the estimate) driven by the vehicle's
    /// inertial acceleration (the IMU) estimates the target's acceleration, each of its three
    /// poles at `−1/τ` (s, > 0), and the follower asks for it on top of the relative acceleration
    /// of (30)–(32), which the paper takes as inertial. None (the paper's follower) by default.
    #[serde(default)]
    pub deck_accel_tau_s: Option<f64>,
}

impl ControlConfig {
    /// Checks the fields that do not depend on the vehicle mass; the first bad one is reported.
    pub fn validate(&self) -> Result<(), ControlConfigError> {
        let bad = |field, value, reason| {
            Err(ControlConfigError {
                field,
                value,
                reason,
            })
        };
        if let Some(&v) = self.k.iter().find(|v| !v.is_finite() || **v <= 0.0) {
            return bad("k", v, "must be finite and > 0");
        }
        if let Some(&v) = self.b.iter().find(|v| !v.is_finite() || **v < 0.0) {
            return bad("b", v, "must be finite and ≥ 0");
        }
        if !(self.tilt_max_deg > 0.0 && self.tilt_max_deg < 90.0) {
            return bad("tilt_max_deg", self.tilt_max_deg, "must be in (0, 90)");
        }
        if !self.thrust_min_n.is_finite() || self.thrust_min_n < 0.0 {
            return bad("thrust_min_n", self.thrust_min_n, "must be finite and ≥ 0");
        }
        if !self.thrust_max_n.is_finite() || self.thrust_max_n <= self.thrust_min_n {
            return bad(
                "thrust_max_n",
                self.thrust_max_n,
                "must be finite and > thrust_min_n",
            );
        }
        if !self.touchdown_switch_gap.is_finite() || self.touchdown_switch_gap < 0.0 {
            return bad(
                "touchdown_switch_gap",
                self.touchdown_switch_gap,
                "must be finite and ≥ 0",
            );
        }
        if !self.touchdown_depth.is_finite() || self.touchdown_depth < 0.0 {
            return bad(
                "touchdown_depth",
                self.touchdown_depth,
                "must be finite and ≥ 0",
            );
        }
        if let Some(v) = self.touchdown_speed
            && !(v.is_finite() && v > 0.0)
        {
            return bad("touchdown_speed", v, "must be finite and > 0");
        }
        if let Some(v) = self.accel_max
            && !(v.is_finite() && v > 0.0)
        {
            return bad("accel_max", v, "must be finite and > 0");
        }
        if let Some(&v) = self.ki.iter().find(|v| !v.is_finite() || **v < 0.0) {
            return bad("ki", v, "must be finite and ≥ 0");
        }
        if !(self.integral_max.is_finite() && self.integral_max > 0.0) {
            return bad("integral_max", self.integral_max, "must be finite and > 0");
        }
        if !(self.thrust_scale_tau.is_finite() && self.thrust_scale_tau >= 0.0) {
            return bad(
                "thrust_scale_tau",
                self.thrust_scale_tau,
                "must be finite and ≥ 0",
            );
        }
        if !(self.drag_tau.is_finite() && self.drag_tau >= 0.0) {
            return bad("drag_tau", self.drag_tau, "must be finite and ≥ 0");
        }
        if let Some(v) = self.deck_accel_tau_s
            && !(v.is_finite() && v >= 0.5 * CONTINUOUS_GAP_S)
        {
            // The observer steps once a tick (an Euler step, stable for dt < 2τ) over intervals
            // up to CONTINUOUS_GAP_S.
            return bad(
                "deck_accel_tau_s",
                v,
                "must be finite and ≥ 0.05 s (half the longest step integrated)",
            );
        }
        if !(self.thrust_lag_s.is_finite() && self.thrust_lag_s >= 0.0) {
            return bad("thrust_lag_s", self.thrust_lag_s, "must be finite and ≥ 0");
        }
        let [lo, hi] = self.thrust_scale_range;
        if !(lo > 0.0 && lo <= 1.0 && hi >= 1.0 && hi.is_finite()) {
            return bad(
                "thrust_scale_range",
                if lo > 0.0 && lo <= 1.0 { hi } else { lo },
                "must be [low, high] with 0 < low ≤ 1 ≤ high",
            );
        }
        Ok(())
    }
}

/// What the controller regulates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ControlMode {
    /// Follow the tau-guidance setpoint, (30)–(32) with feed-forward.
    Follow,
    /// Touchdown controller: aim `touchdown_depth` below the deck directly under the vehicle, zero
    /// velocity, no feed-forward.
    Touchdown,
    /// Regulate to a fixed position relative to the target (deck axes) at zero relative velocity,
    /// no feed-forward: abort or hold above the deck.
    Hold { gap: Vector3<f64> },
}

/// The vehicle's motion relative to the touchdown target, filled by the estimator side.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RelativeKinematics {
    /// Vehicle CG relative to the touchdown target ([`super::guidance::TauGuidance::target_point`]),
    /// deck axes, m.
    pub position: Vector3<f64>,
    /// Rate of `position`, deck axes, m/s.
    pub velocity: Vector3<f64>,
    /// Deck axes → NED, from the estimate and the vehicle attitude.
    pub r_id: Matrix3<f64>,
    /// Vehicle heading `ψ` in NED, rad.
    pub vehicle_yaw: f64,
}

impl RelativeKinematics {
    pub fn is_finite(&self) -> bool {
        self.position.iter().all(|v| v.is_finite())
            && self.velocity.iter().all(|v| v.is_finite())
            && self.r_id.iter().all(|v| v.is_finite())
            && self.vehicle_yaw.is_finite()
    }
}

/// One control step in detail, for logging.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControlOutput {
    pub command: Command,
    /// Commanded relative acceleration from (30)–(32) and the integral action, deck axes, before
    /// limits.
    pub accel_deck: Vector3<f64>,
    /// Commanded inertial acceleration after limits, heading frame; what the command achieves.
    pub accel_heading: Vector3<f64>,
    pub limits: LimitFlags,
    /// Reference minus position, deck axes, m (what the integral integrates).
    pub position_error: Vector3<f64>,
    /// The thrust the rotors are to give, N; the command's thrust is this over the thrust scale.
    pub thrust_wanted: f64,
}

/// An IMU sample with the estimator's accelerometer bias (body axes, m/s²): what the
/// controller's drag and thrust-scale estimates read.
#[derive(Clone, Copy, Debug)]
pub struct ImuReading<'a> {
    pub sample: &'a ImuSample,
    pub accel_bias: Option<&'a Vector3<f64>>,
}

impl ImuReading<'_> {
    /// The specific force less the bias.
    fn specific_force(&self) -> Vector3<f64> {
        self.sample.specific_force - self.accel_bias.copied().unwrap_or_default()
    }
}

/// What the controller carries from one step to the next ([`Controller::step`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControlState {
    /// Integral action, NED, m/s².
    pub integral_ned: Vector3<f64>,
    /// Thrust the rotors give per newton commanded.
    pub thrust_scale: f64,
    /// Non-thrust forces per mass, NED, low-passed, m/s²; with the time of the last sample.
    pub drag_ned: Vector3<f64>,
    drag_t: Option<f64>,
    /// Time of the last sample the thrust scale learnt from.
    scale_t: Option<f64>,
    /// The commanded thrust as the rotors have it after their lag, N (command units).
    thrust_lagged: f64,
    /// Time of the last step that flew an attitude command, with that command's thrust and
    /// whether a limit was active; `None` while deckland is not flying.
    last: Option<(f64, f64, bool)>,
    /// The deck-acceleration observer (`deck_accel_tau_s`): the vehicle's NED position from the
    /// target, its rate, the target's NED acceleration (m/s²), the time of its last step and of
    /// its start.
    deck_q: Vector3<f64>,
    deck_q_dot: Vector3<f64>,
    pub deck_accel_ned: Vector3<f64>,
    deck_t: Option<(f64, f64)>,
    /// The estimator's initialisation count the observer follows (a new estimate restarts it).
    deck_lineage: u64,
}

impl Default for ControlState {
    fn default() -> Self {
        ControlState {
            integral_ned: Vector3::zeros(),
            thrust_scale: 1.0,
            drag_ned: Vector3::zeros(),
            drag_t: None,
            scale_t: None,
            thrust_lagged: 0.0,
            last: None,
            deck_q: Vector3::zeros(),
            deck_q_dot: Vector3::zeros(),
            deck_accel_ned: Vector3::zeros(),
            deck_t: None,
            deck_lineage: 0,
        }
    }
}

/// Trajectory follower and touchdown controller for one vehicle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Controller {
    cfg: ControlConfig,
    mass: f64,
    state: ControlState,
    /// Touchdown aim in gap coordinates: `z` of the point `touchdown_depth` below the deck surface
    /// (`z_D = 0`) relative to the target point, `touchdown_depth − target_point.z`
    /// (`= touchdown_depth + cg_height` for a touchdown point on the deck surface).
    touchdown_gap_z: f64,
}

impl Controller {
    /// `mass` in kg. `target_point` is the CG target in deck coordinates, as given by
    /// [`super::guidance::TauGuidance::target_point`] (`touchdown_point − (0, 0, cg_height)`);
    /// only its `z` is used, to place the touchdown aim `touchdown_depth` below the deck surface.
    pub fn new(
        cfg: ControlConfig,
        mass: f64,
        target_point: &Vector3<f64>,
    ) -> Result<Self, ControlConfigError> {
        cfg.validate()?;
        let bad = |field, value, reason| {
            Err(ControlConfigError {
                field,
                value,
                reason,
            })
        };
        if !mass.is_finite() || mass <= 0.0 {
            return bad("mass", mass, "must be finite and > 0");
        }
        let hover = mass * G0;
        if cfg.thrust_min_n >= hover {
            return bad(
                "thrust_min_n",
                cfg.thrust_min_n,
                "must be below the hover thrust m·g",
            );
        }
        if cfg.thrust_max_n <= hover {
            return bad(
                "thrust_max_n",
                cfg.thrust_max_n,
                "must be above the hover thrust m·g",
            );
        }
        if let Some(&v) = target_point.iter().find(|v| !v.is_finite()) {
            return bad("target_point", v, "must be finite");
        }
        Ok(Self {
            cfg,
            mass,
            state: ControlState::default(),
            touchdown_gap_z: cfg.touchdown_depth - target_point.z,
        })
    }

    /// The state carried between steps.
    pub fn state(&self) -> &ControlState {
        &self.state
    }

    /// One step of the controller: [`solve`](Self::solve) on the carried state, then the state
    /// updated with this step's error, command and IMU sample. While deckland is not flying (the
    /// autopilot holds, the vehicle is on the deck) the runner calls [`stop`](Self::stop)
    /// instead.
    pub fn step(
        &mut self,
        t: f64,
        mode: &ControlMode,
        sp: Option<&Setpoint>,
        rel: &RelativeKinematics,
        yaw_cmd: f64,
        imu: Option<ImuReading>,
    ) -> ControlOutput {
        let out = self.solve(t, mode, sp, rel, yaw_cmd);
        self.update(t, mode, &out, rel, imu);
        out
    }

    /// The drag measurement of an IMU sample (every tick, flying or not, so that it has settled
    /// when deckland takes over): body `x`/`y` specific force less the bias, to NED, low-passed.
    pub fn observe(&mut self, reading: ImuReading) {
        let imu = reading.sample;
        if self.cfg.drag_tau <= 0.0 || !imu.is_finite() {
            return;
        }
        let st = &mut self.state;
        let f = reading.specific_force();
        let d = imu.attitude * Vector3::new(f.x, f.y, 0.0);
        match st.drag_t {
            // A sample seen already (the estimator rejected the ones since): nothing new.
            Some(t0) if imu.t <= t0 => return,
            Some(t0) if imu.t - t0 < 1.0 => {
                let k = 1.0 - (-(imu.t - t0) / self.cfg.drag_tau).exp();
                st.drag_ned += (d - st.drag_ned) * k;
            }
            // After a gap, start again from this sample.
            _ => st.drag_ned = d,
        }
        st.drag_t = Some(imu.t);
    }

    /// One step of the deck-acceleration observer (with `deck_accel_tau_s`), on every tick with
    /// an estimate, flying or not, so that it has settled when deckland takes over. The vehicle's
    /// NED position from the target, `q = r_id · position`, obeys `q̈ = a_vehicle − a_target`
    /// exactly; the observer (poles at `−1/τ`) runs it on the IMU's inertial acceleration and
    /// corrects it towards the estimate's `q`, the correction's integral being `a_target`. A gap
    /// over [`CONTINUOUS_GAP_S`], or a new estimate (`initialisations`, the estimator's count:
    /// a replaced estimate's `q` jumps by the old one's error), starts it again. Non-finite input
    /// is not taken.
    pub fn observe_deck(
        &mut self,
        t: f64,
        rel: &RelativeKinematics,
        reading: ImuReading,
        initialisations: u64,
    ) {
        let Some(tau) = self.cfg.deck_accel_tau_s else {
            return;
        };
        let q = rel.r_id * rel.position;
        let a_vehicle = reading.sample.attitude * reading.specific_force() + Vector3::z() * G0;
        if !(t.is_finite()
            && rel.is_finite()
            && q.iter().chain(a_vehicle.iter()).all(|v| v.is_finite()))
        {
            return;
        }
        let st = &mut self.state;
        let same_estimate = st.deck_lineage == initialisations;
        st.deck_lineage = initialisations;
        match st.deck_t {
            Some((t0, _)) if t <= t0 && same_estimate => {}
            Some((t0, start)) if t - t0 < CONTINUOUS_GAP_S && same_estimate => {
                let dt = t - t0;
                let k = 1.0 / tau;
                let e = q - st.deck_q;
                st.deck_q += (st.deck_q_dot + e * (3.0 * k)) * dt;
                st.deck_q_dot += (a_vehicle - st.deck_accel_ned + e * (3.0 * k * k)) * dt;
                st.deck_accel_ned -= e * (k * k * k * dt);
                st.deck_t = Some((t, start));
            }
            _ => {
                st.deck_q = q;
                st.deck_q_dot = rel.r_id * rel.velocity;
                st.deck_accel_ned = Vector3::zeros();
                st.deck_t = Some((t, t));
            }
        }
    }

    /// The deck acceleration fed forward at `t` (NED): the observer's, once it has run for ten
    /// time constants without a gap (and is finite); zero before, and without `deck_accel_tau_s`.
    fn deck_feed_forward(&self, t: f64) -> Vector3<f64> {
        let a = self.state.deck_accel_ned;
        match (self.cfg.deck_accel_tau_s, self.state.deck_t) {
            (Some(tau), Some((t0, start)))
                if t - t0 < CONTINUOUS_GAP_S
                    && t0 - start >= 10.0 * tau
                    && a.iter().all(|v| v.is_finite()) =>
            {
                a
            }
            _ => Vector3::zeros(),
        }
    }

    /// Deckland is not flying: the integral is dropped (control starts again from zero), the
    /// thrust scale kept.
    pub fn stop(&mut self) {
        self.state.last = None;
        self.state.integral_ned = Vector3::zeros();
    }

    fn update(
        &mut self,
        t: f64,
        mode: &ControlMode,
        out: &ControlOutput,
        rel: &RelativeKinematics,
        imu: Option<ImuReading>,
    ) {
        if out.command.mode != CommandMode::Attitude {
            self.stop();
            return;
        }
        let st = &mut self.state;
        let (lo, hi) = (
            self.cfg.thrust_scale_range[0],
            self.cfg.thrust_scale_range[1],
        );
        // The rotors' view of the commands: at engagement, what the accelerometer shows now.
        // Each sample once: after rejected samples the tick sees the last accepted one again.
        let fresh = imu.filter(|r| st.scale_t.is_none_or(|t0| r.sample.t > t0));
        if let Some(r) = fresh {
            st.scale_t = Some(r.sample.t);
        }
        let measured = fresh
            .map(|r| -self.mass * r.specific_force().z)
            .filter(|f| f.is_finite() && *f > 0.0);
        // The previous step, when it is close enough to integrate over (a gap, or time going
        // back, starts the lag again from the present).
        let previous = st
            .last
            .filter(|(t0, _, _)| t - t0 > 0.0 && t - t0 < CONTINUOUS_GAP_S);
        match previous {
            None => {
                st.thrust_lagged = measured.map_or(out.command.thrust, |f| f / st.thrust_scale);
            }
            Some((t0, thrust0, limited)) => {
                let dt = t - t0;
                let a = if self.cfg.thrust_lag_s > 0.0 {
                    1.0 - (-dt / self.cfg.thrust_lag_s).exp()
                } else {
                    1.0
                };
                st.thrust_lagged += (thrust0 - st.thrust_lagged) * a;
                // The thrust scale learns until the landing (its weak push into the deck
                // stalls on a few percent of thrust error); the integral not in touchdown,
                // whose aim below the deck is an error on purpose.
                let integrating = !matches!(mode, ControlMode::Touchdown);
                let on_deck = matches!(mode, ControlMode::Touchdown) && rel.position.z >= 0.0;
                if self.cfg.thrust_scale_tau > 0.0
                    && !on_deck
                    && st.thrust_lagged > 0.0
                    && let Some(f) = measured
                {
                    let k = (dt / self.cfg.thrust_scale_tau).min(1.0);
                    let ratio = (f / st.thrust_lagged).clamp(lo, hi);
                    st.thrust_scale =
                        (st.thrust_scale + (ratio - st.thrust_scale) * k).clamp(lo, hi);
                }
                // Anti-windup: no integration over an interval whose command, or the one
                // now, was limited.
                if integrating && !limited && !out.limits.any() {
                    let ki = Vector3::from(self.cfg.ki) / self.mass;
                    let e_ned = rel.r_id * ki.component_mul(&out.position_error);
                    let m = self.cfg.integral_max;
                    st.integral_ned = (st.integral_ned + e_ned * dt).map(|v| v.clamp(-m, m));
                }
            }
        }
        st.last = Some((t, out.command.thrust, out.limits.any()));
    }

    pub fn config(&self) -> &ControlConfig {
        &self.cfg
    }

    pub fn mass(&self) -> f64 {
        self.mass
    }

    /// The touchdown aim's `z` relative to the target, deck axes (positive: below the target).
    pub fn touchdown_gap_z(&self) -> f64 {
        self.touchdown_gap_z
    }

    /// The attitude/thrust command of [`solve`](Self::solve).
    pub fn command(
        &self,
        t: f64,
        mode: &ControlMode,
        sp: Option<&Setpoint>,
        rel: &RelativeKinematics,
        yaw_cmd: f64,
    ) -> Command {
        self.solve(t, mode, sp, rel, yaw_cmd).command
    }

    /// One control step. The reference is, by mode: `Follow`, the setpoint `sp` (without one, the
    /// current position at rest: pure damping); `Touchdown`, `(x, y, touchdown_gap_z)` with `x, y`
    /// the current ones, at rest (with `touchdown_speed`: the current position, descending at
    /// that speed); `Hold`, `gap` at rest. (30)–(32) give the relative acceleration
    /// in deck axes, which is rotated to NED (`r_id`), then to the heading frame (`Rz(ψ)ᵀ`,
    /// erratum 7), limited ([`apply_limits`]) and solved exactly for thrust, roll and pitch.
    /// Any non-finite input gives [`Command::hold`] (the autopilot holds by itself).
    pub fn solve(
        &self,
        t: f64,
        mode: &ControlMode,
        sp: Option<&Setpoint>,
        rel: &RelativeKinematics,
        yaw_cmd: f64,
    ) -> ControlOutput {
        let at_rest = |position| Setpoint {
            t,
            position,
            ..Setpoint::default()
        };
        let reference = match (mode, sp) {
            (ControlMode::Follow, Some(sp)) => *sp,
            (ControlMode::Follow, None) => at_rest(rel.position),
            (ControlMode::Touchdown, _) => match self.cfg.touchdown_speed {
                // Down at the speed, relative to the deck: no position term on z.
                Some(v) => Setpoint {
                    t,
                    position: rel.position,
                    velocity: Vector3::new(0.0, 0.0, v),
                    ..Setpoint::default()
                },
                None => at_rest(Vector3::new(
                    rel.position.x,
                    rel.position.y,
                    self.touchdown_gap_z,
                )),
            },
            (ControlMode::Hold { gap }, _) => at_rest(*gap),
        };
        let reference_finite = reference
            .position
            .iter()
            .chain(reference.velocity.iter())
            .chain(reference.acceleration.iter())
            .all(|v| v.is_finite());
        if !(t.is_finite() && yaw_cmd.is_finite() && rel.is_finite() && reference_finite) {
            return ControlOutput {
                command: Command::hold(t),
                accel_deck: Vector3::zeros(),
                accel_heading: Vector3::zeros(),
                limits: LimitFlags::default(),
                position_error: Vector3::zeros(),
                thrust_wanted: 0.0,
            };
        }
        let (k, b) = (&self.cfg.k, &self.cfg.b);
        let integral = rel.r_id.tr_mul(&self.state.integral_ned);
        let accel_deck =
            follower_accel(k, b, self.mass, &reference, &rel.position, &rel.velocity) + integral;
        // What the thrust must give: the wanted acceleration less the other forces.
        let drag = if self.cfg.drag_tau > 0.0 {
            self.state.drag_ned
        } else {
            Vector3::zeros()
        };
        let deck = self.deck_feed_forward(t);
        let accel_wanted = rz(rel.vehicle_yaw).transpose() * (rel.r_id * accel_deck + deck - drag);
        let (accel_heading, limits) = apply_limits(&self.cfg, self.mass, &accel_wanted);
        let (thrust, roll, pitch) = thrust_attitude_from_accel(self.mass, &accel_heading);
        ControlOutput {
            command: Command {
                t,
                mode: CommandMode::Attitude,
                thrust: thrust / self.state.thrust_scale,
                roll,
                pitch,
                yaw: yaw_cmd,
            },
            accel_deck,
            accel_heading,
            limits,
            position_error: reference.position - rel.position,
            thrust_wanted: thrust,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::guidance::{GuidanceConfig, TauGuidance};
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::FRAC_PI_2;

    const MASS: f64 = 1.5;

    fn cfg() -> ControlConfig {
        ControlConfig {
            k: [1.0; 3],
            b: [2.0; 3],
            tilt_max_deg: 20.0,
            thrust_min_n: 0.3 * MASS * G0,
            thrust_max_n: 2.0 * MASS * G0,
            touchdown_switch_gap: 0.05,
            touchdown_depth: 0.10,
            touchdown_speed: None,
            accel_max: None,
            ki: [0.0; 3],
            integral_max: 1.0,
            thrust_scale_tau: 0.0,
            thrust_lag_s: 0.0,
            thrust_scale_range: [0.5, 2.0],
            drag_tau: 0.0,
            deck_accel_tau_s: None,
        }
    }

    fn controller() -> Controller {
        Controller::new(cfg(), MASS, &Vector3::new(0.0, 0.0, -0.15)).unwrap()
    }

    fn level(position: Vector3<f64>, velocity: Vector3<f64>) -> RelativeKinematics {
        RelativeKinematics {
            position,
            velocity,
            r_id: Matrix3::identity(),
            vehicle_yaw: 0.0,
        }
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn hover_on_the_trajectory() {
        let c = controller();
        let p = Vector3::new(0.3, -0.2, -1.0);
        let v = Vector3::new(0.1, 0.0, 0.2);
        let sp = Setpoint {
            t: 1.0,
            position: p,
            velocity: v,
            acceleration: Vector3::zeros(),
        };
        for (mode, sp) in [
            (ControlMode::Follow, Some(&sp)),
            (ControlMode::Hold { gap: p }, None),
        ] {
            let vel = if sp.is_some() { v } else { Vector3::zeros() };
            let cmd = c.command(1.0, &mode, sp, &level(p, vel), 0.4);
            assert_eq!(cmd.mode, CommandMode::Attitude);
            assert!(close(cmd.thrust, MASS * G0, 1e-12), "{cmd:?}");
            assert_eq!((cmd.roll, cmd.pitch, cmd.yaw), (0.0, 0.0, 0.4));
        }
    }

    #[test]
    fn forward_is_nose_down_and_right_is_roll_right() {
        let (t, r, p) = thrust_attitude_from_accel(MASS, &Vector3::new(1.0, 0.0, 0.0));
        assert!(p < 0.0 && r == 0.0 && t > MASS * G0);
        let (_, r, p) = thrust_attitude_from_accel(MASS, &Vector3::new(0.0, 1.0, 0.0));
        assert!(r > 0.0 && p == 0.0);
        // Through the controller: the vehicle behind the hold point (x < 0) accelerates forward.
        let c = controller();
        let cmd = c.command(
            0.0,
            &ControlMode::Hold {
                gap: Vector3::zeros(),
            },
            None,
            &level(Vector3::new(-0.5, 0.0, 0.0), Vector3::zeros()),
            0.0,
        );
        assert!(cmd.pitch < 0.0 && close(cmd.roll, 0.0, 1e-15));
        let cmd = c.command(
            0.0,
            &ControlMode::Hold {
                gap: Vector3::zeros(),
            },
            None,
            &level(Vector3::new(0.0, -0.5, 0.0), Vector3::zeros()),
            0.0,
        );
        assert!(cmd.roll > 0.0 && close(cmd.pitch, 0.0, 1e-15));
    }

    /// Erratum 7: a deck-x acceleration with the deck yawed +90° from the vehicle heading is a
    /// rightward acceleration for the vehicle, hence a roll command.
    #[test]
    fn deck_heading_is_rotated_into_the_vehicle_heading_frame() {
        let c = controller();
        let yaw = 0.7;
        let rel = RelativeKinematics {
            position: Vector3::new(-0.5, 0.0, 0.0),
            velocity: Vector3::zeros(),
            r_id: rz(yaw + FRAC_PI_2),
            vehicle_yaw: yaw,
        };
        let out = c.solve(
            0.0,
            &ControlMode::Hold {
                gap: Vector3::zeros(),
            },
            None,
            &rel,
            yaw,
        );
        let a = cfg().k[0] / MASS * 0.5;
        assert!((out.accel_deck - Vector3::new(a, 0.0, 0.0)).norm() < 1e-15);
        assert!((out.accel_heading - Vector3::new(0.0, a, 0.0)).norm() < 1e-12);
        assert!(out.command.roll > 0.0 && out.command.pitch.abs() < 1e-12);
        assert!(close(
            out.command.roll,
            (a / (a * a + G0 * G0).sqrt()).asin(),
            1e-12
        ));
    }

    #[test]
    fn touchdown_regulates_z_only_to_below_the_deck() {
        let c = controller();
        // Target point 0.15 m above the deck: aim 0.10 + 0.15 below it.
        assert!(close(c.touchdown_gap_z(), 0.25, 1e-15));
        let p = Vector3::new(0.2, -0.1, -0.05);
        let out = c.solve(
            0.0,
            &ControlMode::Touchdown,
            None,
            &level(p, Vector3::zeros()),
            0.0,
        );
        assert!(out.accel_deck.xy().norm() == 0.0);
        assert!(close(out.accel_deck.z, 1.0 / MASS * (0.25 + 0.05), 1e-15));
        assert!(out.command.thrust < MASS * G0);
        // Damping in every axis, no feed-forward even when a setpoint is passed.
        let sp = Setpoint {
            acceleration: Vector3::new(5.0, 5.0, 5.0),
            ..Setpoint::default()
        };
        let v = Vector3::new(0.3, -0.6, 0.0);
        let out = c.solve(0.0, &ControlMode::Touchdown, Some(&sp), &level(p, v), 0.0);
        assert!((out.accel_deck.xy() - (-2.0 / MASS * v).xy()).norm() < 1e-15);
    }

    /// Why: with stiff vertical gains a spring to a point below the deck meets the deck at `k/b`
    /// times the distance, so the contact speed follows the gains, not the criteria; a rising deck
    /// adds its heave rate. What: with `touchdown_speed` the vertical command is the velocity
    /// loop's alone, `b/m·(v − ż)` in deck axes, whatever the height (no position term), and it
    /// is the same at any height; x and y are damped as before.
    #[test]
    fn touchdown_at_a_speed_relative_to_the_deck() {
        let c = Controller::new(
            ControlConfig {
                touchdown_speed: Some(0.4),
                ..cfg()
            },
            MASS,
            &Vector3::new(0.0, 0.0, -0.15),
        )
        .unwrap();
        let v = Vector3::new(0.3, -0.6, 0.1);
        for z in [-0.5, -0.05, 0.0] {
            let p = Vector3::new(0.2, -0.1, z);
            let out = c.solve(0.0, &ControlMode::Touchdown, None, &level(p, v), 0.0);
            assert!(
                close(out.accel_deck.z, 2.0 / MASS * (0.4 - 0.1), 1e-15),
                "z {z}"
            );
            assert!((out.accel_deck.xy() - (-2.0 / MASS * v).xy()).norm() < 1e-15);
        }
        // A deck rising at 0.5 m/s under the vehicle descending at 0.4 m/s in NED closes at 0.9:
        // the loop brakes.
        let out = c.solve(
            0.0,
            &ControlMode::Touchdown,
            None,
            &level(Vector3::new(0.0, 0.0, -0.3), Vector3::new(0.0, 0.0, 0.9)),
            0.0,
        );
        assert!(out.accel_deck.z < 0.0 && out.command.thrust > MASS * G0);
        let bad = ControlConfig {
            touchdown_speed: Some(0.0),
            ..cfg()
        };
        assert!(Controller::new(bad, MASS, &Vector3::zeros()).is_err());
    }

    /// After rejected IMU samples the controller is handed the last accepted one again, tick
    /// after tick: its drag and thrust-scale estimates learn from each sample once, so a spike
    /// that got through is not learnt fourteen times over.
    #[test]
    fn a_sample_seen_again_is_learnt_once() {
        let mut c = Controller::new(
            ControlConfig {
                drag_tau: 0.1,
                thrust_scale_tau: 0.05,
                ..cfg()
            },
            MASS,
            &Vector3::new(0.0, 0.0, -0.15),
        )
        .unwrap();
        let hover = |t: f64, fx: f64| ImuSample {
            t,
            specific_force: Vector3::new(fx, 0.0, -G0),
            gyro: Vector3::zeros(),
            attitude: nalgebra::UnitQuaternion::identity(),
        };
        let mode = ControlMode::Hold {
            gap: Vector3::zeros(),
        };
        let rel = level(Vector3::zeros(), Vector3::zeros());
        for k in 0..40 {
            let s = hover(k as f64 * 0.005, 0.0);
            let r = ImuReading {
                sample: &s,
                accel_bias: None,
            };
            c.observe(r);
            c.step(s.t, &mode, None, &rel, 0.0, Some(r));
        }
        let spike = hover(0.2, 2.0);
        let r = ImuReading {
            sample: &spike,
            accel_bias: None,
        };
        c.observe(r);
        c.step(0.2, &mode, None, &rel, 0.0, Some(r));
        let (drag, scale) = (c.state().drag_ned, c.state().thrust_scale);
        assert!(drag.x > 0.0 && drag.x < 0.2, "{drag}");
        for k in 1..15 {
            let t = 0.2 + k as f64 * 0.005;
            c.observe(r);
            c.step(t, &mode, None, &rel, 0.0, Some(r));
        }
        assert_eq!(c.state().drag_ned, drag, "the same sample again");
        assert_eq!(c.state().thrust_scale, scale);
    }

    /// Why: the follower can only hold a heaving, surging deck if it asks for the deck's own
    /// acceleration, which no sensor measures: the observer must find it from the estimate's
    /// relative position and the IMU, and feed it forward only once settled. What: a vehicle
    /// accelerating at 0.5 m/s² along x over a target that heaves 1 m at 0.7 rad/s and surges
    /// 0.5 m at 0.9 rad/s, the relative position read with 2 mm of noise, τ 0.1 s: after 10 s
    /// the observed target acceleration is within 10 % of the heave's (0.49 m/s²) RMS of the
    /// truth 3τ earlier (its group delay), and the command asks for it; before ten time
    /// constants it asks for nothing; a 0.5 s gap or a new estimate starts it again, and a
    /// non-finite sample is not taken.
    #[test]
    fn the_deck_acceleration_is_observed_and_fed_forward() {
        let mut c = Controller::new(
            ControlConfig {
                deck_accel_tau_s: Some(0.1),
                ..cfg()
            },
            MASS,
            &Vector3::new(0.0, 0.0, -0.15),
        )
        .unwrap();
        let target = |t: f64| Vector3::new(0.5 * (0.9 * t).sin(), 0.0, (0.7 * t).sin());
        let target_accel =
            |t: f64| Vector3::new(-0.5 * 0.81 * (0.9 * t).sin(), 0.0, -0.49 * (0.7 * t).sin());
        let vehicle = |t: f64| Vector3::new(0.25 * t * t, 0.0, -5.0);
        const NOISE: f64 = 0.002;
        let mut rng = 7u64;
        let mut noise = || {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * NOISE * 2.0 * 3f64.sqrt()
        };
        let mode = ControlMode::Hold {
            gap: Vector3::zeros(),
        };
        let (mut se, mut n) = (0.0, 0);
        for k in 0..4000 {
            let t = k as f64 * 0.005;
            let s = ImuSample {
                t,
                // Level: the specific force is the inertial acceleration less gravity.
                specific_force: Vector3::new(0.5, 0.0, -G0),
                gyro: Vector3::zeros(),
                attitude: nalgebra::UnitQuaternion::identity(),
            };
            let r = ImuReading {
                sample: &s,
                accel_bias: None,
            };
            let p = vehicle(t) - target(t) + Vector3::new(noise(), noise(), noise());
            let rel = level(p, Vector3::zeros());
            if k == 100 {
                // 0.5 s in: not yet settled (ten time constants), nothing fed forward.
                let still = Controller::new(cfg(), MASS, &Vector3::new(0.0, 0.0, -0.15)).unwrap();
                assert_eq!(
                    c.solve(t, &mode, None, &rel, 0.0).accel_deck,
                    still.solve(t, &mode, None, &rel, 0.0).accel_deck
                );
            }
            c.observe_deck(t, &rel, r, 1);
            if t > 10.0 {
                // Its low-frequency group delay is 3τ.
                se += (c.state().deck_accel_ned - target_accel(t - 0.3)).norm_squared();
                n += 1;
            }
        }
        let rms = (se / n as f64).sqrt();
        assert!(rms < 0.1 * 0.49, "observer off by {rms:.4} m/s² RMS");
        // The command asks for it: against the same controller without the observer, the
        // commanded inertial acceleration differs by the observed deck acceleration.
        let t = 4000.0 * 0.005;
        // At the hold point (no limit active), so that the two commands differ by it alone.
        let rel = level(Vector3::zeros(), Vector3::zeros());
        let plain = Controller::new(cfg(), MASS, &Vector3::new(0.0, 0.0, -0.15)).unwrap();
        let (with, without) = (
            c.solve(t, &mode, None, &rel, 0.0),
            plain.solve(t, &mode, None, &rel, 0.0),
        );
        let d = c.state().deck_accel_ned;
        assert!(
            (with.accel_heading - without.accel_heading - d).norm() < 1e-9,
            "{} vs {}",
            with.accel_heading - without.accel_heading,
            d
        );
        // A gap starts it again: nothing fed forward until it has settled anew.
        let s = ImuSample {
            t: t + 0.5,
            specific_force: Vector3::new(0.5, 0.0, -G0),
            gyro: Vector3::zeros(),
            attitude: nalgebra::UnitQuaternion::identity(),
        };
        c.observe_deck(
            t + 0.5,
            &rel,
            ImuReading {
                sample: &s,
                accel_bias: None,
            },
            1,
        );
        assert_eq!(c.state().deck_accel_ned, Vector3::zeros());
        assert_eq!(c.deck_feed_forward(t + 0.5), Vector3::zeros());
        // So does a new estimate with no gap (a relock: its position jumps by the old error),
        // and a non-finite sample is not taken.
        for k in 1..=400 {
            let tk = t + 0.5 + k as f64 * 0.005;
            let s = ImuSample { t: tk, ..s };
            let r = ImuReading {
                sample: &s,
                accel_bias: None,
            };
            c.observe_deck(tk, &rel, r, 1);
        }
        let tk = t + 2.505;
        let s = ImuSample { t: tk, ..s };
        let bad_bias = Vector3::new(f64::NAN, 0.0, 0.0);
        let before = *c.state();
        c.observe_deck(
            tk,
            &rel,
            ImuReading {
                sample: &s,
                accel_bias: Some(&bad_bias),
            },
            1,
        );
        assert_eq!(*c.state(), before, "a non-finite sample is not taken");
        let jumped = level(Vector3::new(1.0, 0.0, 0.0), Vector3::zeros());
        c.observe_deck(
            tk,
            &jumped,
            ImuReading {
                sample: &s,
                accel_bias: None,
            },
            2,
        );
        assert_eq!(c.state().deck_accel_ned, Vector3::zeros());
        assert_eq!(c.deck_feed_forward(tk), Vector3::zeros());
    }

    /// Why: a runner that stalls (or estimates that stop coming) for half a second must not
    /// integrate half a second of position error into the integral in one step, nor learn a thrust
    /// scale across the gap; and once the gear is on the deck, the deck's reaction in the
    /// accelerometer is not rotor thrust. What: the integral after a 0.5 s gap equals the one
    /// before; a touchdown step at the touchdown point leaves the scale as it was.
    #[test]
    fn a_gap_is_not_integrated_and_the_deck_is_not_thrust() {
        let mut c = Controller::new(
            ControlConfig {
                ki: [0.5; 3],
                thrust_scale_tau: 0.05,
                ..cfg()
            },
            MASS,
            &Vector3::new(0.0, 0.0, -0.15),
        )
        .unwrap();
        // One step at `t` with the accelerometer reading `fz` (body z).
        let fly = |c: &mut Controller, t: f64, mode: &ControlMode, rel: &RelativeKinematics, fz| {
            let s = ImuSample {
                t,
                specific_force: Vector3::new(0.0, 0.0, fz),
                gyro: Vector3::zeros(),
                attitude: nalgebra::UnitQuaternion::identity(),
            };
            let r = ImuReading {
                sample: &s,
                accel_bias: None,
            };
            c.step(t, mode, None, rel, 0.0, Some(r));
        };
        let hold = ControlMode::Hold {
            gap: Vector3::new(0.1, 0.0, -1.0),
        };
        let rel = level(Vector3::new(0.0, 0.0, -1.0), Vector3::zeros());
        let mut t = 0.0;
        for _ in 0..10 {
            t += 0.005;
            fly(&mut c, t, &hold, &rel, -G0);
        }
        let before = c.state().integral_ned;
        assert!(before.x > 0.0, "{before}");
        t += 0.5;
        fly(&mut c, t, &hold, &rel, -G0);
        assert_eq!(c.state().integral_ned, before, "the gap is not integrated");
        let scale = c.state().thrust_scale;
        let on_deck = level(Vector3::new(0.0, 0.0, 0.01), Vector3::zeros());
        for _ in 0..10 {
            t += 0.005;
            // The deck pushes back: twice the specific force the command asked for.
            fly(&mut c, t, &ControlMode::Touchdown, &on_deck, -2.0 * G0);
        }
        assert_eq!(
            c.state().thrust_scale,
            scale,
            "the deck's reaction is not learnt"
        );
    }

    #[test]
    fn tilt_and_thrust_limits() {
        let c = cfg();
        let tilt = c.tilt_max_deg.to_radians();
        // Large forward demand: tilt capped, vertical kept.
        let (a, f) = apply_limits(&c, MASS, &Vector3::new(20.0, 0.0, 0.0));
        assert!(f.tilt && !f.thrust_max && !f.thrust_min && !f.accel);
        let (t, r, p) = thrust_attitude_from_accel(MASS, &a);
        assert!(close(p, -tilt, 1e-12) && r == 0.0 && a.z == 0.0);
        assert!(close(t * tilt.cos(), MASS * G0, 1e-12));
        // Diagonal demand: the combined tilt is capped, direction kept.
        let (a, f) = apply_limits(&c, MASS, &Vector3::new(10.0, -10.0, 0.0));
        assert!(f.tilt && close(a.x, -a.y, 1e-12));
        assert!(close(a.xy().norm().atan2(G0), tilt, 1e-12));
        // Strong climb: thrust capped at the maximum, level.
        let (a, f) = apply_limits(&c, MASS, &Vector3::new(0.0, 0.0, -30.0));
        assert!(f.thrust_max && !f.tilt);
        let (t, r, p) = thrust_attitude_from_accel(MASS, &a);
        assert!(close(t, c.thrust_max_n, 1e-12) && r == 0.0 && p == 0.0);
        // Near free fall: thrust raised to the minimum.
        let (a, f) = apply_limits(&c, MASS, &Vector3::new(0.0, 0.0, 9.0));
        assert!(f.thrust_min);
        assert!(close(
            thrust_attitude_from_accel(MASS, &a).0,
            c.thrust_min_n,
            1e-12
        ));
        // Climb at nearly full thrust plus a sideways demand: the horizontal gets what is left.
        let (a, f) = apply_limits(&c, MASS, &Vector3::new(0.0, 5.0, -9.5));
        assert!(f.thrust_max && !f.tilt && close(a.z, -9.5, 1e-12) && a.y > 0.0 && a.y < 5.0);
        assert!(close(
            thrust_attitude_from_accel(MASS, &a).0,
            c.thrust_max_n,
            1e-12
        ));
        // Optional horizontal clamp.
        let c2 = ControlConfig {
            accel_max: Some(1.0),
            ..c
        };
        let (a, f) = apply_limits(&c2, MASS, &Vector3::new(3.0, 4.0, 0.5));
        assert!(f.accel && !f.tilt && f.any());
        assert!((a - Vector3::new(0.6, 0.8, 0.5)).norm() < 1e-12);
        // Inside every limit nothing changes.
        let small = Vector3::new(0.5, -0.4, 0.3);
        assert_eq!(
            apply_limits(&c2, MASS, &small),
            (small, LimitFlags::default())
        );
        // The limits are reported through the controller.
        let out = controller().solve(
            0.0,
            &ControlMode::Hold {
                gap: Vector3::zeros(),
            },
            None,
            &level(Vector3::new(-40.0, 0.0, 0.0), Vector3::zeros()),
            0.0,
        );
        assert!(out.limits.tilt && close(out.command.pitch, -tilt, 1e-12));
    }

    proptest! {
        #[test]
        fn exact_solve_round_trips(
            mass in 0.3f64..10.0,
            ax in -15.0f64..15.0,
            ay in -15.0f64..15.0,
            az in -20.0f64..9.0,
        ) {
            let a = Vector3::new(ax, ay, az);
            let (t, r, p) = thrust_attitude_from_accel(mass, &a);
            let back = accel_from_thrust_attitude(mass, t, r, p);
            prop_assert!((back - a).norm() <= 1e-12 * (1.0 + a.norm()), "{a} -> {back}");
        }

        #[test]
        fn forward_model_round_trips(
            mass in 0.3f64..10.0,
            thrust in 0.5f64..200.0,
            roll in -1.4f64..1.4,
            pitch in -1.4f64..1.4,
        ) {
            let a = accel_from_thrust_attitude(mass, thrust, roll, pitch);
            let (t, r, p) = thrust_attitude_from_accel(mass, &a);
            prop_assert!((t - thrust).abs() <= 1e-12 * thrust);
            prop_assert!((r - roll).abs() <= 1e-12 && (p - pitch).abs() <= 1e-12);
        }
    }

    /// (35)–(37) against the exact solve: thrust differs by `m·|a_h|²/(2(g − a_z))` + O(ε⁴), the
    /// angles by O(ε³), for a horizontal acceleration of size ε.
    #[test]
    fn small_angle_agrees_to_second_order() {
        let dir = Vector3::new(0.6, -0.8, 0.0);
        let az = 0.4;
        for eps in [0.2, 0.1, 0.05, 0.025] {
            let a = dir * eps + Vector3::new(0.0, 0.0, az);
            let (t, r, p) = thrust_attitude_from_accel(MASS, &a);
            let (ts, rs, ps) = small_angle_thrust_attitude(MASS, &a);
            let fz = G0 - az;
            let second = MASS * eps * eps / (2.0 * fz);
            assert!(
                close(t - ts, second, 0.5 * second * (eps / fz).powi(2)),
                "eps {eps}"
            );
            let bound = (eps / fz).powi(3);
            assert!(
                (r - rs).abs() <= bound && (p - ps).abs() <= bound,
                "eps {eps}"
            );
        }
        assert_eq!(
            small_angle_thrust_attitude(MASS, &Vector3::zeros()),
            (MASS * G0, 0.0, 0.0)
        );
    }

    #[test]
    fn non_finite_input_holds() {
        let c = controller();
        let mut rel = level(Vector3::new(0.0, 0.0, -1.0), Vector3::zeros());
        rel.velocity.y = f64::NAN;
        let cmd = c.command(2.0, &ControlMode::Touchdown, None, &rel, 0.0);
        assert_eq!(cmd, Command::hold(2.0));
        let rel = level(Vector3::new(0.0, 0.0, -1.0), Vector3::zeros());
        let sp = Setpoint {
            position: Vector3::new(f64::INFINITY, 0.0, 0.0),
            ..Setpoint::default()
        };
        assert_eq!(
            c.command(2.0, &ControlMode::Follow, Some(&sp), &rel, 0.0),
            Command::hold(2.0)
        );
        assert_eq!(
            c.command(
                2.0,
                &ControlMode::Hold {
                    gap: Vector3::zeros()
                },
                None,
                &rel,
                f64::NAN
            ),
            Command::hold(2.0)
        );
    }

    #[test]
    fn config_validation() {
        let tp = Vector3::zeros();
        assert!(Controller::new(cfg(), MASS, &tp).is_ok());
        let cases = [
            (
                "k",
                ControlConfig {
                    k: [1.0, 0.0, 1.0],
                    ..cfg()
                },
                MASS,
            ),
            (
                "b",
                ControlConfig {
                    b: [2.0, 2.0, f64::NAN],
                    ..cfg()
                },
                MASS,
            ),
            (
                "tilt_max_deg",
                ControlConfig {
                    tilt_max_deg: 90.0,
                    ..cfg()
                },
                MASS,
            ),
            (
                "thrust_min_n",
                ControlConfig {
                    thrust_min_n: -1.0,
                    ..cfg()
                },
                MASS,
            ),
            (
                "thrust_max_n",
                ControlConfig {
                    thrust_max_n: 1.0,
                    thrust_min_n: 2.0,
                    ..cfg()
                },
                MASS,
            ),
            (
                "touchdown_switch_gap",
                ControlConfig {
                    touchdown_switch_gap: f64::NAN,
                    ..cfg()
                },
                MASS,
            ),
            (
                "touchdown_depth",
                ControlConfig {
                    touchdown_depth: -0.1,
                    ..cfg()
                },
                MASS,
            ),
            (
                "accel_max",
                ControlConfig {
                    accel_max: Some(0.0),
                    ..cfg()
                },
                MASS,
            ),
            ("mass", cfg(), 0.0),
            // Hover must lie strictly inside the thrust range.
            ("thrust_max_n", cfg(), 3.0),
            ("thrust_min_n", cfg(), 0.4),
        ];
        for (field, c, m) in cases {
            let e = Controller::new(c, m, &tp).unwrap_err();
            assert_eq!(e.field, field, "{e}");
            assert!(e.to_string().contains(field));
        }
        assert_eq!(
            Controller::new(cfg(), MASS, &Vector3::new(0.0, f64::NAN, 0.0))
                .unwrap_err()
                .field,
            "target_point"
        );
        // Defaults and unknown keys.
        use serde::de::value::{Error, MapDeserializer};
        let pairs = [
            ("thrust_min_n", 5.0),
            ("thrust_max_n", 30.0),
            ("touchdown_switch_gap", 0.05),
        ];
        let c = ControlConfig::deserialize(MapDeserializer::<_, Error>::new(pairs.into_iter()))
            .unwrap();
        assert_eq!((c.k, c.b, c.tilt_max_deg), ([1.0; 3], [2.0; 3], 20.0));
        assert_eq!((c.touchdown_depth, c.accel_max), (0.10, None));
        let extra = pairs.into_iter().chain([("mass", 1.5)]);
        assert!(ControlConfig::deserialize(MapDeserializer::<_, Error>::new(extra)).is_err());
    }

    /// A vehicle that flies the commanded thrust and attitude exactly (the autopilot inner loop is
    /// ideal), over a level deck yawed relative to the vehicle heading; the deck is still, so the
    /// relative and inertial accelerations coincide.
    struct Sim {
        pos: Vector3<f64>,
        vel: Vector3<f64>,
        r_id: Matrix3<f64>,
        yaw: f64,
    }

    impl Sim {
        fn rel(&self) -> RelativeKinematics {
            RelativeKinematics {
                position: self.pos,
                velocity: self.vel,
                r_id: self.r_id,
                vehicle_yaw: self.yaw,
            }
        }
        /// Applies the command for `dt`; returns the deck-axis acceleration.
        fn step(&mut self, cmd: &Command, dt: f64) -> Vector3<f64> {
            let a_h = accel_from_thrust_attitude(MASS, cmd.thrust, cmd.roll, cmd.pitch);
            let a_d = self.r_id.transpose() * (rz(cmd.yaw) * a_h);
            self.pos += self.vel * dt + 0.5 * a_d * dt * dt;
            self.vel += a_d * dt;
            a_d
        }
    }

    fn guidance(t_g: f64) -> TauGuidance {
        TauGuidance::new(GuidanceConfig {
            k: 0.3,
            t_g,
            touchdown_point: [0.0; 3],
            cg_height: 0.15,
        })
        .unwrap()
    }

    /// Table 2 gains, m = 1.5 kg, a tau trajectory from a 1.5 m gap, starting 30 cm off the
    /// trajectory (about the paper's initial estimate error): within a few cm by T_g + 2 s.
    #[test]
    fn closed_loop_follows_tau_to_the_target() {
        let (t_g, dt) = (8.0, 0.005);
        let c = controller();
        let gap0 = Vector3::new(0.6, -0.4, -1.5);
        let mut g = guidance(t_g);
        g.start(0.0, gap0);
        let yaw = -2.0;
        let mut sim = Sim {
            pos: gap0 + Vector3::new(0.2, 0.2, -0.1),
            vel: Vector3::zeros(),
            r_id: rz(yaw + 1.1),
            yaw,
        };
        let mut worst_late = 0.0f64;
        let steps = ((t_g + 2.0) / dt).round() as usize;
        for i in 0..steps {
            let t = i as f64 * dt;
            let sp = g.setpoint(t).unwrap();
            let out = c.solve(t, &ControlMode::Follow, Some(&sp), &sim.rel(), yaw);
            assert!(!out.limits.any(), "t {t}: {:?}", out.limits);
            sim.step(&out.command, dt);
            if t > 0.6 * t_g {
                worst_late =
                    worst_late.max((sim.pos - g.setpoint(t + dt).unwrap().position).norm());
            }
        }
        assert!(
            worst_late < 0.01,
            "tracking error late in the approach {worst_late}"
        );
        assert!(sim.pos.norm() < 0.01, "final gap {}", sim.pos);
        assert!(sim.vel.norm() < 0.01, "final velocity {}", sim.vel);
    }

    /// The whole landing with a deck contact: follow until the vertical gap is within
    /// `touchdown_switch_gap`, then the touchdown controller presses the vehicle onto the deck.
    #[test]
    fn closed_loop_touchdown_lands_softly() {
        let (t_g, dt) = (8.0, 0.002);
        let c = controller();
        let gap0 = Vector3::new(0.5, 0.3, -1.5);
        let mut g = guidance(t_g);
        g.start(0.0, gap0);
        let mut sim = Sim {
            pos: gap0,
            vel: Vector3::zeros(),
            r_id: rz(0.3),
            yaw: 0.0,
        };
        let mut mode = ControlMode::Follow;
        let mut touchdown_speed = None;
        let mut last = Command::hold(0.0);
        for i in 0..((t_g + 4.0) / dt) as usize {
            let t = i as f64 * dt;
            if mode == ControlMode::Follow && -sim.pos.z <= c.config().touchdown_switch_gap {
                mode = ControlMode::Touchdown;
            }
            last = c.command(t, &mode, g.setpoint(t).as_ref(), &sim.rel(), 0.0);
            sim.step(&last, dt);
            // The gear meets the deck at gap z = 0: no penetration, no sliding.
            if sim.pos.z >= 0.0 {
                touchdown_speed.get_or_insert(sim.vel.norm());
                sim.pos.z = 0.0;
                sim.vel = Vector3::zeros();
            }
        }
        assert_eq!(mode, ControlMode::Touchdown);
        let v_td = touchdown_speed.expect("landed");
        assert!(v_td < 0.15, "touchdown speed {v_td}");
        assert!(sim.pos.norm() < 0.03, "landed at {}", sim.pos);
        // On the deck it keeps pushing down: thrust below hover.
        assert!(last.thrust < MASS * G0 && last.roll.abs() < 1e-3 && last.pitch.abs() < 1e-3);
    }
}
