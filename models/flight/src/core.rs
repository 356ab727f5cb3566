//! [`FlightCore`]: estimator → flight phases and guidance → control, stepped in this one order.
//! The lockstep runner, the actors and the FMU all drive these same components.

use arrayvec::ArrayVec;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::camera::{Mount, MountConfig};
use super::control::{
    ControlConfig, ControlConfigError, ControlOutput, Controller, ImuReading, RelativeKinematics,
};
use super::deck_model::vehicle_in_deck;
use super::estimator::{
    DeckEstimator, EstimatorConfig, EstimatorConfigError, FusionReport, ImuRejection,
};
use super::frames::{euler_to_r, heading_of, quat_to_r};
use super::guidance::GuidanceConfig;
use super::phases::{
    Guidance, GuidanceInput, GuidanceOutput, Phase, PhaseConfig, PhaseConfigError, PhaseEvent,
    TouchdownModel,
};
use super::types::{
    AutopilotStatus, Command, CommandMode, DeckEstimate, Frame, ImuSample, OperatorCommand,
    Setpoint,
};

/// Everything the flight side is configured with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlightConfig {
    /// The vehicle's own mass, kg (for (30)–(35)).
    pub vehicle_mass: f64,
    /// Marker positions `b_i` in deck axes, m (Table 3).
    pub markers: Vec<[f64; 3]>,
    pub mount: MountConfig,
    pub estimator: EstimatorConfig,
    pub guidance: GuidanceConfig,
    pub control: ControlConfig,
    pub phases: PhaseConfig,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlightConfigError {
    #[error("estimator: {0}")]
    Estimator(#[from] EstimatorConfigError),
    #[error("{0}")]
    Phases(#[from] PhaseConfigError),
    #[error("control: {0}")]
    Control(#[from] ControlConfigError),
    #[error("markers: every coordinate must be finite")]
    Markers,
}

/// Relative kinematics for control: the vehicle CG relative to the touchdown target in deck
/// axes, its rate, `r_id = r_ih·r_hd` and the vehicle heading.
pub fn relative_kinematics(
    e: &DeckEstimate,
    imu: &ImuSample,
    target: &Vector3<f64>,
) -> RelativeKinematics {
    let (p, p_dot) = vehicle_in_deck(&e.x, &imu.gyro);
    let att = e.euler();
    let r_ih = quat_to_r(&imu.attitude);
    RelativeKinematics {
        position: p - target,
        velocity: p_dot,
        r_id: r_ih * euler_to_r(att.x, att.y, att.z),
        vehicle_yaw: heading_of(&r_ih),
    }
}

/// The control component: the command for a guidance output. The estimator's output gives the
/// IMU sample of the tick and the accelerometer bias, which the controller's disturbance and
/// thrust-scale estimates read.
pub fn control_step(
    controller: &mut Controller,
    t: f64,
    g: &GuidanceOutput,
    rel: Option<&RelativeKinematics>,
    est: &EstimatorOutput,
) -> (Command, Option<ControlOutput>) {
    let imu = est.imu.as_ref().map(|sample| ImuReading {
        sample,
        accel_bias: est.accel_bias.as_ref(),
    });
    if g.phase != Phase::Landed
        && let Some(r) = imu
    {
        controller.observe(r);
        if let Some(rel) = rel {
            controller.observe_deck(t, rel, r, est.initialisations);
        }
    }
    match (g.phase, g.mode, rel) {
        (Phase::Landed, _, _) => {
            controller.stop();
            (
                Command {
                    mode: CommandMode::Idle,
                    ..Command::hold(t)
                },
                None,
            )
        }
        (_, Some(mode), Some(rel)) => {
            let out = controller.step(t, &mode, g.setpoint.as_ref(), rel, g.yaw_hold, imu);
            (out.command, Some(out))
        }
        _ => {
            controller.stop();
            (Command::hold(t), None)
        }
    }
}

/// What the estimator hands guidance after each IMU sample.
#[derive(Clone, Copy, Debug)]
pub struct EstimatorOutput {
    pub t: f64,
    pub estimate: Option<DeckEstimate>,
    pub imu: Option<ImuSample>,
    /// The estimated accelerometer bias, body axes, m/s² (with an estimate).
    pub accel_bias: Option<Vector3<f64>>,
    pub last_fused_capture: Option<f64>,
    pub fusion: Option<FusionReport>,
    /// The estimator's initialisations so far: a change is a new estimate.
    pub initialisations: u64,
}

impl EstimatorOutput {
    pub fn of(estimator: &DeckEstimator, t: f64) -> Self {
        EstimatorOutput {
            t,
            estimate: estimator.estimate(),
            imu: estimator.last_imu().copied(),
            accel_bias: estimator.accel_bias().map(|b| b.0),
            last_fused_capture: estimator.last_fused_capture(),
            fusion: estimator.last_fusion(),
            initialisations: estimator.stats().initialisations,
        }
    }
}

/// The guidance component's step: the NIS of a new fusion into the consistency monitor, the
/// relative kinematics, the phases and the trajectory. `last_fusion_seen` is guidance's memory of
/// the fusions it has counted. With no estimate (the estimator reset itself or was reset) the
/// consistency window is emptied, and a fusion of a newer initialisation starts a new window.
pub fn guidance_step(
    guidance: &mut Guidance,
    last_fusion_seen: &mut Option<f64>,
    landed: bool,
    inp: &EstimatorOutput,
) -> (
    GuidanceOutput,
    Option<RelativeKinematics>,
    ArrayVec<PhaseEvent, 4>,
) {
    if inp.estimate.is_none() {
        guidance.forget_fusions();
        *last_fusion_seen = None;
    }
    if let Some(f) = inp.fusion
        && *last_fusion_seen != Some(f.t_capture)
    {
        *last_fusion_seen = Some(f.t_capture);
        guidance.on_fusion(&f);
    }
    let target = guidance.tau().target_point();
    let rel = match (&inp.estimate, &inp.imu) {
        (Some(e), Some(s)) => Some(relative_kinematics(e, s, &target)),
        _ => None,
    };
    if let Some(p) = guidance.predictor.as_mut() {
        match (&inp.imu, &rel) {
            (Some(s), Some(r)) if r.is_finite() => {
                // The raw specific force: a constant bias integrates to a quadratic, which the
                // predictor's detrending removes exactly; the filter's converging estimate of it
                // would not (with a barometer the predictor learns its own, see `on_altitude`).
                p.on_imu(s.t, &s.specific_force, &quat_to_r(&s.attitude));
                // The spot's NED down-offset from the vehicle: the vehicle is at `position` from
                // the spot, deck axes.
                p.on_estimate(inp.t, -(r.r_id * r.position).z, &r.r_id);
            }
            // A new estimate's history is not the old one's.
            _ if inp.estimate.is_none() && p.has_history() => p.reset(),
            _ => {}
        }
    }
    let mut events = ArrayVec::new();
    let g = guidance.step(
        &GuidanceInput {
            t: inp.t,
            estimate: inp.estimate.as_ref(),
            rel: rel.as_ref(),
            last_fused_capture: inp.last_fused_capture,
            landed,
        },
        &mut events,
    );
    (g, rel, events)
}

/// The autopilot's status: its landed state, and its barometer sample to the deck-motion
/// predictor. Returns false (nothing taken) for a status that is not stamped.
pub fn autopilot_step(guidance: &mut Guidance, landed: &mut bool, s: &AutopilotStatus) -> bool {
    if !s.t.is_finite() {
        return false;
    }
    *landed = s.landed;
    if let (Some(b), Some(p)) = (&s.baro, guidance.predictor.as_mut()) {
        p.on_altitude(b.t, b.altitude);
    }
    true
}

/// Guidance's part of an operator command (the estimator's part of a reset is its own input).
pub fn operator_step(
    guidance: &mut Guidance,
    last_fusion_seen: &mut Option<f64>,
    c: OperatorCommand,
) {
    match c {
        OperatorCommand::EnableAutonomy => guidance.set_autonomy(true),
        OperatorCommand::DisableAutonomy => guidance.set_autonomy(false),
        OperatorCommand::ResetEstimator => {
            guidance.forget_fusions();
            *last_fusion_seen = None;
        }
        OperatorCommand::Abort => guidance.request_abort(),
        OperatorCommand::WatchdogAbort => guidance.request_watchdog_abort(),
    }
}

/// One tick's results.
#[derive(Clone, Debug)]
pub struct Tick {
    pub t: f64,
    pub command: Command,
    pub phase: Phase,
    pub setpoint: Option<Setpoint>,
    pub estimate: Option<DeckEstimate>,
    pub rel: Option<RelativeKinematics>,
    pub control: Option<ControlOutput>,
    pub events: ArrayVec<PhaseEvent, 4>,
    /// Guidance reset the estimator after this tick.
    pub reset_estimator: bool,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CoreStats {
    pub ticks: u64,
    pub operator_commands: u64,
    pub autopilot_status_rejected: u64,
}

#[derive(Clone, Debug)]
pub struct FlightCore {
    pub estimator: DeckEstimator,
    pub guidance: Guidance,
    pub controller: Controller,
    landed: bool,
    last_fusion_seen: Option<f64>,
    stats: CoreStats,
}

impl FlightCore {
    pub fn new(cfg: &FlightConfig) -> Result<Self, FlightConfigError> {
        if !cfg.markers.iter().flatten().all(|v| v.is_finite()) {
            return Err(FlightConfigError::Markers);
        }
        let markers: Vec<Vector3<f64>> = cfg.markers.iter().map(|m| Vector3::from(*m)).collect();
        let estimator = DeckEstimator::new(&cfg.estimator, &markers, Mount::from(&cfg.mount))?;
        let touchdown = TouchdownModel {
            switch_gap: cfg.control.touchdown_switch_gap,
            speed: cfg.control.touchdown_speed,
            damping_xy: cfg.control.b[0].min(cfg.control.b[1]) / cfg.vehicle_mass,
        };
        let guidance = Guidance::new(&cfg.phases, &cfg.guidance, touchdown)?;
        let controller =
            Controller::new(cfg.control, cfg.vehicle_mass, &cfg.guidance.target_point())?;
        Ok(FlightCore {
            estimator,
            guidance,
            controller,
            landed: false,
            last_fusion_seen: None,
            stats: CoreStats::default(),
        })
    }

    pub fn stats(&self) -> &CoreStats {
        &self.stats
    }

    pub fn on_imu(&mut self, s: &ImuSample) -> Result<(), ImuRejection> {
        self.estimator.on_imu(s)
    }

    pub fn on_frame(&mut self, f: &Frame) {
        self.estimator.on_frame(f);
    }

    pub fn on_operator(&mut self, c: OperatorCommand) {
        self.stats.operator_commands += 1;
        if c == OperatorCommand::ResetEstimator {
            self.estimator.reset();
        }
        operator_step(&mut self.guidance, &mut self.last_fusion_seen, c);
    }

    pub fn on_autopilot(&mut self, s: &AutopilotStatus) {
        if !autopilot_step(&mut self.guidance, &mut self.landed, s) {
            self.stats.autopilot_status_rejected += 1;
        }
    }

    /// Guidance then control at time `t`, on the estimator's newest state.
    pub fn tick(&mut self, t: f64) -> Tick {
        self.stats.ticks += 1;
        let out = EstimatorOutput::of(&self.estimator, t);
        let (g, rel, events) = guidance_step(
            &mut self.guidance,
            &mut self.last_fusion_seen,
            self.landed,
            &out,
        );
        if g.reset_estimator {
            self.estimator.reset();
            self.last_fusion_seen = None;
        }
        let (command, control) = control_step(&mut self.controller, t, &g, rel.as_ref(), &out);
        Tick {
            t,
            command,
            phase: g.phase,
            setpoint: g.setpoint,
            estimate: out.estimate,
            rel,
            control,
            events,
            reset_estimator: g.reset_estimator,
        }
    }
}
