//! What the flight phases are and what happens between them: phases, reasons, phase changes
//! and the numbers each commit, wave-off or contact-check decision saw.

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Phase {
    /// No converged estimate.
    Idle,
    /// Converged estimate, autonomy off (or waiting for it).
    Tracking,
    Approach,
    Touchdown,
    Landed,
    Abort,
    /// Holding at the commit height over the deck for a predicted safe touchdown window.
    Waiting,
}

impl Phase {
    pub fn name(&self) -> &'static str {
        match self {
            Phase::Idle => "idle",
            Phase::Tracking => "tracking",
            Phase::Approach => "approach",
            Phase::Touchdown => "touchdown",
            Phase::Landed => "landed",
            Phase::Abort => "abort",
            Phase::Waiting => "waiting",
        }
    }
    /// Index for logs and the FMU.
    pub fn code(&self) -> u8 {
        *self as u8
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Reason {
    Converged,
    EstimateLost,
    AutonomyEnabled,
    AutonomyDisabled,
    TouchdownGap,
    Contact,
    LostTrack,
    Inconsistent,
    CovarianceTooLarge,
    /// The estimated deck is tilted beyond `max_deck_tilt_deg` from level.
    Implausible,
    OperatorAbort,
    /// The onboard watchdog took over (no command left in time, or one flew on a stale
    /// estimate).
    Watchdog,
    EstimatorReset,
    Retry,
    /// A supervisor escalated a failure.
    Escalation,
    /// The approach reached the commit height: it waits for a touchdown window.
    CommitHeight,
    /// The predicted touchdown state is inside the limits at the configured confidence.
    Committed,
    /// No safe window came within `max_wait_s`: wave off.
    WaveOff,
    /// The contact predicted in the last metres lies outside the check's limits: wave off.
    ContactCheck,
}

impl Reason {
    /// The name the flight log, the ground station and the FMU's logger give it (serde's).
    pub fn name(&self) -> &'static str {
        match self {
            Reason::Converged => "converged",
            Reason::EstimateLost => "estimate-lost",
            Reason::AutonomyEnabled => "autonomy-enabled",
            Reason::AutonomyDisabled => "autonomy-disabled",
            Reason::TouchdownGap => "touchdown-gap",
            Reason::Contact => "contact",
            Reason::LostTrack => "lost-track",
            Reason::Inconsistent => "inconsistent",
            Reason::CovarianceTooLarge => "covariance-too-large",
            Reason::Implausible => "implausible",
            Reason::OperatorAbort => "operator-abort",
            Reason::Watchdog => "watchdog",
            Reason::EstimatorReset => "estimator-reset",
            Reason::Retry => "retry",
            Reason::Escalation => "escalation",
            Reason::CommitHeight => "commit-height",
            Reason::Committed => "committed",
            Reason::WaveOff => "wave-off",
            Reason::ContactCheck => "contact-check",
        }
    }
}

/// A phase change and why.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseEvent {
    pub t: f64,
    pub from: Phase,
    pub to: Phase,
    pub reason: Reason,
    /// The numbers the decision was taken on: the window test of a commit or a wave-off, the
    /// predicted contact of a failed contact check.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<Decision>,
}

/// What a commit, wave-off or contact-check decision saw.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Decision {
    Window(WindowTest),
    Contact(ContactPrediction),
}

impl Decision {
    /// One line for a ground station (at most 50 characters: one STATUSTEXT).
    pub fn describe(&self) -> String {
        match self {
            Decision::Window(w) => format!(
                "window: heave {:.2} m/s, tilt {:.1} deg",
                w.heave_rate_bound, w.tilt_bound_deg
            ),
            Decision::Contact(c) => format!(
                "contact: miss {:.2} tilt {:.1} v {:.2}/{:.2}",
                c.miss, c.tilt_deg, c.vertical_speed, c.horizontal_speed
            ),
        }
    }
}

/// A contact predicted by the [`ContactCheck`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ContactPrediction {
    /// Time to contact, s.
    pub t_c: f64,
    pub vertical_speed: f64,
    pub horizontal_speed: f64,
    pub miss: f64,
    pub tilt_deg: f64,
    pub pass: bool,
}

/// One test of the touchdown window: the worst predicted value plus its confidence bound over the
/// window, against the limit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WindowTest {
    pub t: f64,
    pub heave_rate_bound: f64,
    pub tilt_bound_deg: f64,
    pub pass: bool,
}
