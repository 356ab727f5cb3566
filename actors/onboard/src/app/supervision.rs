//! Supervision: per-child restart policies declared in config, the restart bookkeeping each
//! child keeps (intensity, doubling backoff), and the panic guard every handler runs behind.
//!
//! A panic in an actix handler kills the actor for good (actix's `Supervisor` restarts only an
//! actor that stops itself), so each handler body runs in `catch_unwind`; a caught panic stops
//! the actor, the `Supervisor` restarts it on the same address with its queue intact, and the
//! actor's `restarting` restores its checkpoint.

use std::collections::VecDeque;
use std::panic::{AssertUnwindSafe, catch_unwind};

use serde::{Deserialize, Serialize};

use crate::actor::ActorId;

/// Restart type.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartType {
    /// Always restarted.
    Permanent,
    /// Restarted after a failure, not after a normal stop.
    Transient,
}

/// What else restarts when a child fails.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Strategy {
    /// Only the failed child.
    OneForOne,
    /// The failed child and every child started after it.
    RestForOne,
}

/// One child's policy.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChildPolicy {
    pub restart: RestartType,
    /// At most this many restarts …
    pub max_restarts: u32,
    /// … within this many seconds; more escalates.
    pub within_s: f64,
    /// First restart delay, s; doubles with each restart inside the window.
    pub backoff_initial_s: f64,
    /// Largest restart delay, s.
    pub backoff_max_s: f64,
}

impl Default for ChildPolicy {
    fn default() -> Self {
        ChildPolicy {
            restart: RestartType::Permanent,
            max_restarts: 3,
            within_s: 5.0,
            backoff_initial_s: 0.0,
            backoff_max_s: 0.02,
        }
    }
}

/// The supervision tree's configuration (the `[supervision]` table of a scenario file).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisionConfig {
    pub strategy: Strategy,
    /// Policy for every child not named in `children`.
    #[serde(default)]
    pub default: ChildPolicy,
    /// Per-child overrides, by actor name (`estimator`, `control`, …).
    #[serde(default)]
    pub children: std::collections::BTreeMap<String, ChildPolicy>,
    /// The watchdog commands hold when no command has left for this long, s.
    pub command_timeout_s: f64,
    /// … or when the estimate is older than this, s.
    pub estimate_timeout_s: f64,
    /// Watchdog check period, s.
    pub watchdog_period_s: f64,
}

impl Default for SupervisionConfig {
    fn default() -> Self {
        SupervisionConfig {
            strategy: Strategy::OneForOne,
            default: ChildPolicy::default(),
            children: Default::default(),
            command_timeout_s: 0.05,
            estimate_timeout_s: 0.1,
            watchdog_period_s: 0.01,
        }
    }
}

impl SupervisionConfig {
    pub fn policy(&self, child: ActorId) -> ChildPolicy {
        self.children
            .get(child.name())
            .copied()
            .unwrap_or(self.default)
    }

    pub fn validate(&self) -> Result<(), String> {
        for (name, p) in std::iter::once(("default", &self.default))
            .chain(self.children.iter().map(|(k, v)| (k.as_str(), v)))
        {
            if !(p.within_s > 0.0
                && p.backoff_initial_s >= 0.0
                && p.backoff_max_s >= p.backoff_initial_s)
            {
                return Err(format!(
                    "supervision.{name}: within_s must be > 0 and 0 ≤ backoff_initial_s ≤ backoff_max_s"
                ));
            }
            if name != "default" && name.parse::<ActorId>().is_err() {
                return Err(format!(
                    "supervision.children.{name}: no such actor (one of {:?})",
                    ActorId::START_ORDER.map(ActorId::name)
                ));
            }
        }
        for (k, v) in [
            ("command_timeout_s", self.command_timeout_s),
            ("estimate_timeout_s", self.estimate_timeout_s),
            ("watchdog_period_s", self.watchdog_period_s),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!(
                    "supervision.{k}: must be a positive number, got {v}"
                ));
            }
        }
        // At 10⁻¹² s the watchdog never let the flight advance; 1 ms (1 kHz) is already faster
        // than any command stream it guards.
        if self.watchdog_period_s < MIN_WATCHDOG_PERIOD_S {
            return Err(format!(
                "supervision.watchdog_period_s: must be at least {MIN_WATCHDOG_PERIOD_S} s, got {}",
                self.watchdog_period_s
            ));
        }
        Ok(())
    }
}

/// Shortest watchdog period, s (1 kHz).
pub const MIN_WATCHDOG_PERIOD_S: f64 = 1e-3;

/// A child's restart history.
#[derive(Clone, Debug)]
pub struct RestartBook {
    pub policy: ChildPolicy,
    recent: VecDeque<f64>,
    pub restarts: u64,
    pub escalated: bool,
}

/// What the book says about a failure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Verdict {
    /// Delay before the child handles messages again, s.
    pub backoff_s: f64,
    /// More failures inside the window than the policy allows.
    pub escalate: bool,
}

impl RestartBook {
    pub fn new(policy: ChildPolicy) -> Self {
        RestartBook {
            policy,
            recent: VecDeque::new(),
            restarts: 0,
            escalated: false,
        }
    }

    /// Records a failure at sim time `t`.
    pub fn failed(&mut self, t: f64) -> Verdict {
        while self
            .recent
            .front()
            .is_some_and(|&f| t - f > self.policy.within_s)
        {
            self.recent.pop_front();
        }
        self.recent.push_back(t);
        self.restarts += 1;
        let n = self.recent.len() as u32;
        let escalate = n > self.policy.max_restarts;
        self.escalated |= escalate;
        let backoff = if n <= 1 {
            self.policy.backoff_initial_s
        } else {
            (self.policy.backoff_initial_s.max(1e-3) * 2f64.powi(n as i32 - 1))
                .min(self.policy.backoff_max_s)
        };
        Verdict {
            backoff_s: backoff,
            escalate,
        }
    }
}

/// Runs `f`, turning a panic into `Err` with its message.
pub fn guarded<R>(f: impl FnOnce() -> R) -> Result<R, String> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|e| {
        e.downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| e.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "panic".to_string())
    })
}

/// Silences the default panic message for panics the guard catches (they are logged as
/// tracing events instead); other panics still print.
pub fn install_quiet_panic_hook() {
    use std::sync::Once;
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let msg = info
                .payload()
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| info.payload().downcast_ref::<String>().cloned())
                .unwrap_or_default();
            if !msg.starts_with(super::messages::INJECTED_PANIC) {
                default(info);
            }
        }));
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intensity_and_doubling_backoff() {
        let mut b = RestartBook::new(ChildPolicy {
            restart: RestartType::Permanent,
            max_restarts: 2,
            within_s: 1.0,
            backoff_initial_s: 0.01,
            backoff_max_s: 0.03,
        });
        assert_eq!(
            b.failed(0.0),
            Verdict {
                backoff_s: 0.01,
                escalate: false
            }
        );
        assert_eq!(
            b.failed(0.1),
            Verdict {
                backoff_s: 0.02,
                escalate: false
            }
        );
        assert_eq!(
            b.failed(0.2),
            Verdict {
                backoff_s: 0.03,
                escalate: true
            }
        );
        // Outside the window the count starts again.
        assert_eq!(
            b.failed(5.0),
            Verdict {
                backoff_s: 0.01,
                escalate: false
            }
        );
        assert_eq!(b.restarts, 4);
    }

    #[test]
    fn guard_catches_panics() {
        install_quiet_panic_hook();
        assert_eq!(guarded(|| 3), Ok(3));
        let e = guarded(|| -> u8 { panic!("{} here", super::super::messages::INJECTED_PANIC) });
        assert!(e.unwrap_err().contains("here"));
    }
}
