//! Flight phases and the guidance component: idle → tracking → approach → touchdown → landed, with
//! abort (lost track, inconsistent estimate, operator) and retries of the approach.
//!
//! Only a *trusted* estimate is flown: converged, with fresh vision, its position σ within bounds,
//! a deck no more tilted than a deck can be (`max_deck_tilt_deg`: a lock on a wrong association can
//! be consistent with itself, but not with gravity), and a full window of fusions since the
//! estimator last started that passed the NIS test ([`NisMonitor::proven`]). An implausible
//! estimate is dropped wherever it appears. An abort leaves the estimate it had unless that estimate is trusted
//! (an operator's abort of a healthy approach): after a failed check, a lost track or an
//! escalation the autopilot holds by itself (its own inertial hold, which climbs back to where the
//! pilot left it) until a new estimate has proven itself; only then does the abort hold at
//! `abort_height` above the deck and may a retry follow. An estimate that failed its check is
//! never flown toward the deck.

mod config;
mod events;
mod monitor;
#[cfg(test)]
mod tests;

use arrayvec::ArrayVec;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::control::{ControlMode, RelativeKinematics};
use crate::deck_prediction::{DeckPredictor, HEAVE, PITCH, ROLL};
use crate::estimator::FusionReport;
use crate::guidance::{GuidanceConfig, TauGuidance};
use crate::types::{ATT, DeckEstimate, POS, RATE, Setpoint};

pub use config::*;
use config::{REGAINED, all_positive, tilt_bound};
pub use events::*;
pub use monitor::*;

/// What guidance tells the controller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GuidanceOutput {
    pub phase: Phase,
    /// `None`: no offboard control (the autopilot holds), or motors idle when landed.
    pub mode: Option<ControlMode>,
    pub setpoint: Option<Setpoint>,
    pub yaw_hold: f64,
    /// The estimate failed its consistency check: the estimator is to be reset (guidance has
    /// stopped using it; the autopilot holds until a new estimate converges).
    pub reset_estimator: bool,
}

/// Everything guidance needs from the estimator at a step.
#[derive(Clone, Copy, Debug)]
pub struct GuidanceInput<'a> {
    pub t: f64,
    pub estimate: Option<&'a DeckEstimate>,
    pub rel: Option<&'a RelativeKinematics>,
    pub last_fused_capture: Option<f64>,
    pub landed: bool,
}

/// Flight phases + tau guidance.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Guidance {
    cfg: PhaseConfig,
    tau: TauGuidance,
    phase: Phase,
    autonomy: bool,
    abort_requested: bool,
    /// The pending abort is the watchdog's, not the operator's.
    watchdog_abort: bool,
    escalated: bool,
    retries: u32,
    /// Where the abort holds relative to the target (deck axes), taken from the first trusted
    /// estimate in the abort; `None` while the autopilot holds by itself.
    hold_gap: Option<Vector3<f64>>,
    yaw_hold: f64,
    abort_since: f64,
    /// The touchdown controller as guidance sees it.
    touchdown: TouchdownModel,
    pub nis: NisMonitor,
    /// The estimator initialisation whose estimate has converged (seen through the NIS window's):
    /// only such an estimate is dropped for a covariance grown too large; a new one is given the
    /// time to converge.
    #[serde(default)]
    converged_in: Option<u64>,
    /// The deck-motion predictor (with a commit configuration).
    pub predictor: Option<DeckPredictor>,
    /// When the wait at the commit height began; whether this approach has committed.
    #[serde(default)]
    waiting_since: f64,
    #[serde(default)]
    committed: bool,
    /// Back in the wait after a go-around, not yet at the commit height again: no window is
    /// tested until it is (the contact is timed from there).
    #[serde(default)]
    regaining: bool,
    /// The contact's time after a commit, s.
    contact_time: f64,
    /// The newest capture fused with at least `min_fused_markers` lights.
    well_fused: Option<f64>,
    /// Whether a fusion of at least `POSE_LIGHTS` lights (a pose's worth) came since the
    /// estimate appeared: it confirms the estimate before flight.
    #[serde(default)]
    confirmed: bool,
    /// When the current estimate appeared (its initialisation, as guidance saw it).
    #[serde(default)]
    estimate_since: Option<f64>,
    /// The initialisation of the estimate the current approach started on.
    #[serde(default)]
    flown_initialisation: Option<u64>,
    /// The last commit test's outcome (for logs): margins of heave rate (m/s) and tilt (deg),
    /// negative when failed.
    #[serde(default)]
    pub last_window: Option<WindowTest>,
    /// The last contact check, when one ran.
    #[serde(default)]
    pub last_contact: Option<ContactPrediction>,
}

/// Lights whose fusion holds the estimate to a pose (three bearings pairs give the six of a pose).
pub const POSE_LIGHTS: usize = 3;

impl Guidance {
    pub fn new(
        cfg: &PhaseConfig,
        guidance: &GuidanceConfig,
        touchdown: TouchdownModel,
    ) -> Result<Self, PhaseConfigError> {
        all_positive(&[
            ("converged_sigma_position", cfg.converged_sigma_position),
            (
                "converged_sigma_attitude_deg",
                cfg.converged_sigma_attitude_deg,
            ),
            ("lost_track_s", cfg.lost_track_s),
            ("max_sigma_position", cfg.max_sigma_position),
            ("max_deck_tilt_deg", cfg.max_deck_tilt_deg),
            ("abort_height", cfg.abort_height),
            ("retry_settle_s", cfg.retry_settle_s),
            ("nis_max_ratio", cfg.nis_max_ratio),
        ])?;
        if !(cfg.nis_false_alarm > 0.0 && cfg.nis_false_alarm < 0.5) {
            return Err(PhaseConfigError::Invalid(
                "nis_false_alarm",
                "must be in (0, 0.5)".into(),
            ));
        }
        if cfg.nis_window == 0 || cfg.nis_window > 64 {
            return Err(PhaseConfigError::Invalid(
                "nis_window",
                "must be in 1..=64".into(),
            ));
        }
        if let Some(c) = &cfg.contact_check {
            c.validate()?;
            if touchdown.speed.is_none() {
                return Err(PhaseConfigError::Invalid(
                    "contact_check",
                    "times the contact by the touchdown controller's descent: set \
                     control.touchdown_speed"
                        .into(),
                ));
            }
        }
        let (predictor, contact_time) = match &cfg.commit {
            Some(c) => {
                c.validate()?;
                (
                    Some(
                        DeckPredictor::new(&c.prediction)
                            .map_err(|e| PhaseConfigError::Invalid("commit.prediction", e))?,
                    ),
                    c.contact_time(guidance.k, &touchdown)?,
                )
            }
            None => (None, 0.0),
        };
        Ok(Guidance {
            cfg: cfg.clone(),
            tau: TauGuidance::new(*guidance)?,
            phase: Phase::Idle,
            autonomy: false,
            abort_requested: false,
            watchdog_abort: false,
            escalated: false,
            retries: 0,
            hold_gap: None,
            yaw_hold: 0.0,
            abort_since: 0.0,
            touchdown,
            nis: NisMonitor::new(cfg.nis_window, cfg.nis_false_alarm, cfg.nis_max_ratio),
            converged_in: None,
            predictor,
            waiting_since: 0.0,
            committed: false,
            regaining: false,
            contact_time,
            well_fused: None,
            confirmed: false,
            estimate_since: None,
            flown_initialisation: None,
            last_window: None,
            last_contact: None,
        })
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// A fusion of the estimate flown on: into the consistency window, and its capture time when
    /// it had lights enough.
    pub fn on_fusion(&mut self, f: &FusionReport) {
        self.nis.push_fusion(f.initialisation, f.nis, f.rows);
        if f.markers >= self.cfg.min_fused_markers {
            self.well_fused = Some(f.t_capture);
        }
        self.confirmed |= f.markers >= POSE_LIGHTS;
    }

    /// A new estimate (or none): its fusions start again.
    pub fn forget_fusions(&mut self) {
        self.nis.clear();
        self.well_fused = None;
        self.confirmed = false;
        self.estimate_since = None;
    }
    pub fn autonomy(&self) -> bool {
        self.autonomy
    }
    pub fn retries(&self) -> u32 {
        self.retries
    }
    pub fn tau(&self) -> &TauGuidance {
        &self.tau
    }
    pub fn set_autonomy(&mut self, on: bool) {
        self.autonomy = on;
    }
    pub fn request_abort(&mut self) {
        self.abort_requested = true;
    }
    /// The onboard watchdog took over: abort, logged as its reason.
    pub fn request_watchdog_abort(&mut self) {
        self.abort_requested = true;
        self.watchdog_abort = true;
    }
    /// A supervisor reports a failure it could not contain: abort and stay aborted.
    pub fn escalate(&mut self) {
        self.escalated = true;
        self.abort_requested = true;
    }

    fn converged(&self, e: &DeckEstimate) -> bool {
        let s = e.sigma();
        let pos = s.fixed_rows::<3>(POS).max();
        let att = s.fixed_rows::<3>(ATT).max();
        pos < self.cfg.converged_sigma_position
            && att < self.cfg.converged_sigma_attitude_deg.to_radians()
    }

    fn go(&mut self, events: &mut ArrayVec<PhaseEvent, 4>, t: f64, to: Phase, reason: Reason) {
        if to == Phase::Approach && !matches!(self.phase, Phase::Waiting) {
            // The estimate an approach is flown on: another one (a relock) is not flown on.
            self.flown_initialisation = self.nis.initialisation();
        }
        if self.phase != to {
            let detail = match reason {
                Reason::ContactCheck => self.last_contact.map(Decision::Contact),
                // Only a test of this tick: a wave-off while nothing could be tested (no trusted
                // estimate) has none, not the last wait's.
                Reason::Committed | Reason::WaveOff => {
                    self.last_window.filter(|w| w.t == t).map(Decision::Window)
                }
                _ => None,
            };
            if !events.is_full() {
                events.push(PhaseEvent {
                    t,
                    from: self.phase,
                    to,
                    reason,
                    detail,
                });
            }
            self.phase = to;
        }
    }

    fn enter_abort(
        &mut self,
        events: &mut ArrayVec<PhaseEvent, 4>,
        t: f64,
        trusted: Option<&RelativeKinematics>,
        reason: Reason,
    ) {
        self.tau.stop();
        self.regaining = false;
        self.hold_gap = trusted.map(|r| self.hold_point(r));
        self.abort_since = t;
        self.go(events, t, Phase::Abort, reason);
    }

    /// A contact the check refused: after a commit, a go-around to the commit height to wait for
    /// the next window (issue 14: "otherwise hold at the commit height relative to the deck and
    /// wait"), the wait's clock running on from its first arrival, so `max_wait_s` still bounds
    /// it; without one (or not committed), the wave-off: abort, climb, hold, retry.
    fn refuse_contact(
        &mut self,
        events: &mut ArrayVec<PhaseEvent, 4>,
        t: f64,
        r: &RelativeKinematics,
    ) {
        // Only a commit decision commits.
        if self.committed {
            self.tau.stop();
            self.committed = false;
            self.regaining = true;
            self.go(events, t, Phase::Waiting, Reason::ContactCheck);
        } else {
            self.enter_abort(events, t, Some(r), Reason::ContactCheck);
        }
    }

    /// The contact check on `r` (from the switch down to its final gap), recorded in
    /// `last_contact`; true without a check, below its final gap, or when it passes.
    fn contact_ok(&mut self, r: &RelativeKinematics, est: Option<&DeckEstimate>) -> bool {
        let (Some(c), Some(e)) = (self.cfg.contact_check, est) else {
            return true;
        };
        if -r.position.z <= c.final_gap {
            return true;
        }
        let p = c.predict(r, &e.x.fixed_rows::<3>(RATE).into_owned(), &self.touchdown);
        let p = c.bounded(p, &e.sigma());
        self.last_contact = Some(p);
        p.pass
    }

    /// The abort's hold: over the current position, at least `abort_height` above the target.
    fn hold_point(&self, r: &RelativeKinematics) -> Vector3<f64> {
        let p = r.position;
        Vector3::new(p.x, p.y, p.z.min(-self.cfg.abort_height))
    }

    /// The commit test at `t`: over the touchdown window, the predicted heave rate of the spot
    /// and the deck's roll and pitch, each with its one-sided confidence bound, inside the
    /// limits. Recorded in `last_window`.
    fn window_open(&mut self, t: f64) -> bool {
        let (Some(c), Some(p)) = (&self.cfg.commit, &self.predictor) else {
            return true;
        };
        let z = normal_quantile(c.confidence);
        let step = 1.0 / c.prediction.sample_hz;
        let (mut rate, mut tilt) = (0.0_f64, 0.0_f64);
        let mut complete = p.ready();
        let mut h = self.contact_time - c.window_s;
        while complete && h <= self.contact_time + c.window_s + 1e-9 {
            match (
                p.forecast(HEAVE, t, h),
                p.forecast(ROLL, t, h),
                p.forecast(PITCH, t, h),
            ) {
                (Some(w), Some(r), Some(q)) => {
                    rate = rate.max(w.rate.abs() + z * w.sigma_rate);
                    tilt = tilt.max(tilt_bound(
                        r.value.abs() + z * r.sigma,
                        q.value.abs() + z * q.sigma,
                    ));
                }
                _ => complete = false,
            }
            h += step;
        }
        let tilt_deg = tilt.to_degrees();
        let pass = complete && rate <= c.max_heave_rate && tilt_deg <= c.max_tilt_deg;
        self.last_window = Some(WindowTest {
            t,
            heave_rate_bound: if complete { rate } else { f64::INFINITY },
            tilt_bound_deg: if complete { tilt_deg } else { f64::INFINITY },
            pass,
        });
        pass
    }

    /// One guidance step: phase transitions, then the trajectory for the controller.
    pub fn step(
        &mut self,
        inp: &GuidanceInput,
        events: &mut ArrayVec<PhaseEvent, 4>,
    ) -> GuidanceOutput {
        let t = inp.t;
        let est = inp.estimate.filter(|e| e.x.iter().all(|v| v.is_finite()));
        let rel = inp.rel.filter(|r| r.is_finite() && est.is_some());
        // An initialisation sets the estimator's capture time but reports no fusion: with any
        // number of lights enough, the estimator's time is the one that also counts it. With more
        // required, a new estimate's initialisation counts as a fusion of the pose's lights (it
        // solved a pose from `POSE_LIGHTS` or more): else an estimate dropped in an abort for
        // stale vision is followed by one that is stale from its first tick, dropped in turn,
        // every frame, and the abort never retries.
        if est.is_some()
            && self.estimate_since.is_none()
            && self.well_fused.is_none()
            && self.cfg.min_fused_markers <= POSE_LIGHTS
        {
            self.well_fused = inp.last_fused_capture;
        }
        let fresh_capture = if self.cfg.min_fused_markers > 1 {
            self.well_fused
        } else {
            inp.last_fused_capture
        };
        let vision_fresh = fresh_capture.is_some_and(|tc| t - tc <= self.cfg.lost_track_s);
        let converged = est.is_some_and(|e| self.converged(e));
        let sigma_ok = est
            .is_some_and(|e| e.sigma().fixed_rows::<3>(POS).max() <= self.cfg.max_sigma_position);
        let consistent = self.nis.consistent();
        if converged && self.nis.initialisation().is_some() {
            self.converged_in = self.nis.initialisation();
        }
        let has_converged =
            self.converged_in.is_some() && self.converged_in == self.nis.initialisation();
        // The deck's z axis against the vertical.
        let plausible = rel.is_none_or(|r| {
            r.r_id[(2, 2)].clamp(-1.0, 1.0).acos() <= self.cfg.max_deck_tilt_deg.to_radians()
        });
        // What may be flown: see the module documentation.
        let trusted = (converged && vision_fresh && sigma_ok && plausible && self.nis.proven())
            .then_some(rel)
            .flatten();
        let autonomous = matches!(
            self.phase,
            Phase::Approach | Phase::Touchdown | Phase::Abort
        );
        let mut reset_estimator = false;

        if inp.landed && matches!(self.phase, Phase::Approach | Phase::Touchdown) {
            self.tau.stop();
            self.go(events, t, Phase::Landed, Reason::Contact);
        }
        if self.abort_requested {
            self.abort_requested = false;
            let by_watchdog = std::mem::take(&mut self.watchdog_abort);
            if matches!(
                self.phase,
                Phase::Approach | Phase::Touchdown | Phase::Tracking | Phase::Idle
            ) {
                let (reason, fly) = if self.escalated {
                    // The flight stack itself is failing: the autopilot holds.
                    (Reason::Escalation, None)
                } else if by_watchdog {
                    (Reason::Watchdog, trusted)
                } else {
                    (Reason::OperatorAbort, trusted)
                };
                self.enter_abort(events, t, fly, reason);
            }
        }
        if !self.autonomy && autonomous {
            self.tau.stop();
            let to = if converged {
                Phase::Tracking
            } else {
                Phase::Idle
            };
            self.go(events, t, to, Reason::AutonomyDisabled);
        }
        // Not yet flying, an estimate is dropped (so that the estimator initialises afresh) when
        // it is implausible, when no light fused for `lost_track_s`, when its covariance grew
        // past its limit after converging, or when no fusion of a pose's worth of lights
        // confirmed it within `lost_track_s` of its appearance: fusions of one or two lights keep
        // any pose, a wrong initialisation's from clutter among them, since clutter near one
        // predicted light is always found. Once confirmed it may go on with fewer (lights leave
        // the view).
        let grown = !sigma_ok && has_converged;
        if est.is_none() {
            self.estimate_since = None;
        } else if self.estimate_since.is_none() {
            self.estimate_since = Some(t);
        }
        let unconfirmed = !self.confirmed
            && self
                .estimate_since
                .is_some_and(|t0| t - t0 > self.cfg.lost_track_s);
        let lights_seen = inp
            .last_fused_capture
            .is_some_and(|tc| t - tc <= self.cfg.lost_track_s);
        if est.is_some()
            && (!plausible || !lights_seen || unconfirmed || grown)
            && matches!(self.phase, Phase::Idle | Phase::Tracking)
        {
            reset_estimator = true;
        }
        match self.phase {
            Phase::Idle => {
                if converged && plausible {
                    self.go(events, t, Phase::Tracking, Reason::Converged);
                }
            }
            Phase::Tracking => {
                if est.is_none() {
                    self.go(events, t, Phase::Idle, Reason::EstimateLost);
                } else if self.autonomy
                    && let Some(r) = trusted
                {
                    self.tau.start(t, r.position);
                    self.yaw_hold = r.vehicle_yaw;
                    self.committed = false;
                    self.go(events, t, Phase::Approach, Reason::AutonomyEnabled);
                }
            }
            Phase::Approach | Phase::Touchdown | Phase::Waiting => {
                let relocked = self.nis.initialisation().is_some()
                    && self.nis.initialisation() != self.flown_initialisation;
                let reason = if est.is_none() || relocked {
                    Some(Reason::EstimatorReset)
                } else if !vision_fresh && self.phase != Phase::Touchdown {
                    // Close to the deck the lights leave the view: the touchdown controller goes on
                    // with the IMU-propagated estimate while it stays consistent.
                    Some(Reason::LostTrack)
                } else if !plausible {
                    Some(Reason::Implausible)
                } else if !consistent {
                    Some(Reason::Inconsistent)
                } else if !sigma_ok {
                    Some(Reason::CovarianceTooLarge)
                } else {
                    None
                };
                if let Some(reason) = reason {
                    // A failed check, a lost track or a reset: nothing here is trusted.
                    self.enter_abort(events, t, None, reason);
                    // An estimate that failed its check is not flown on.
                    reset_estimator = matches!(
                        reason,
                        Reason::Inconsistent | Reason::CovarianceTooLarge | Reason::Implausible
                    );
                } else if self.phase == Phase::Approach
                    && let Some(r) = rel
                {
                    let gap_z = -r.position.z;
                    let commit_height = self.cfg.commit.as_ref().map(|c| c.height);
                    if let Some(h) = commit_height
                        && !self.committed
                        && gap_z <= h
                    {
                        self.tau.stop();
                        self.waiting_since = t;
                        self.regaining = false;
                        self.go(events, t, Phase::Waiting, Reason::CommitHeight);
                    } else if gap_z <= self.touchdown.switch_gap {
                        if self.contact_ok(r, est) {
                            self.tau.stop();
                            self.go(events, t, Phase::Touchdown, Reason::TouchdownGap);
                        } else {
                            self.refuse_contact(events, t, r);
                        }
                    }
                } else if self.phase == Phase::Touchdown
                    && let Some(r) = rel
                    && !self.contact_ok(r, est)
                {
                    // The estimate is consistent here (the checks above): its hold is flown.
                    self.refuse_contact(events, t, r);
                } else if self.phase == Phase::Waiting
                    && let Some(c) = self.cfg.commit.as_ref()
                {
                    let (max_wait, descent, height) = (c.max_wait_s, c.descent_s, c.height);
                    if self.regaining && rel.is_some_and(|r| -r.position.z >= REGAINED * height) {
                        self.regaining = false;
                    }
                    if t - self.waiting_since > max_wait {
                        self.enter_abort(events, t, trusted, Reason::WaveOff);
                    } else if let Some(r) = trusted
                        && !self.regaining
                        && self.window_open(t)
                    {
                        self.committed = true;
                        self.tau.start_over(t, r.position, descent);
                        self.go(events, t, Phase::Approach, Reason::Committed);
                    }
                }
            }
            Phase::Abort => {
                // Holding on an estimate that has lost the lights or failed its check drifts
                // into the deck: drop it and let the autopilot hold until vision re-acquires. A new
                // estimate still converging is kept (it is not flown before it has converged).
                if est.is_some() && (!consistent || grown || !vision_fresh || !plausible) {
                    reset_estimator = true;
                }
                if self.hold_gap.is_none()
                    && !self.escalated
                    && let Some(r) = trusted
                {
                    self.hold_gap = Some(self.hold_point(r));
                }
                let settled = match (trusted, self.hold_gap) {
                    (Some(r), Some(gap)) => {
                        (r.position - gap).norm() < 0.25 * self.cfg.abort_height
                            && r.velocity.norm() < 0.5
                    }
                    _ => false,
                };
                if !self.escalated
                    && self.autonomy
                    && self.retries < self.cfg.max_retries
                    && t - self.abort_since >= self.cfg.retry_settle_s
                    && settled
                    && let Some(r) = trusted
                {
                    self.retries += 1;
                    self.tau.start(t, r.position);
                    self.committed = false;
                    self.go(events, t, Phase::Approach, Reason::Retry);
                }
            }
            Phase::Landed => {}
        }
        let usable = rel.is_some() && !reset_estimator;
        let mode = match (self.phase, self.hold_gap) {
            (Phase::Approach, _) if usable => Some(ControlMode::Follow),
            (Phase::Touchdown, _) if usable => Some(ControlMode::Touchdown),
            (Phase::Waiting, _) if usable => self.cfg.commit.as_ref().map(|c| ControlMode::Hold {
                gap: Vector3::new(0.0, 0.0, -c.height),
            }),
            (Phase::Abort, Some(gap)) if usable && trusted.is_some() && !self.escalated => {
                Some(ControlMode::Hold { gap })
            }
            _ => None,
        };
        if reset_estimator {
            self.forget_fusions();
        }
        GuidanceOutput {
            phase: self.phase,
            mode,
            setpoint: if self.phase == Phase::Approach {
                self.tau.setpoint(t)
            } else {
                None
            },
            yaw_hold: self.yaw_hold,
            reset_estimator,
        }
    }
}
