//! The ground-station side: a pure protocol component (messages in, messages out) that the
//! ground-station link actor runs over its own endpoint, with MAVLink 2 signing.
//!
//! Commands (COMMAND_LONG to our system and component, each answered by COMMAND_ACK):
//!
//! | command | id | param1 | effect |
//! |---|---|---|---|
//! | `MAV_CMD_USER_1` | 31010 | 1 enable, 0 disable | autonomy on / off |
//! | `MAV_CMD_USER_2` | 31011 | – | reset the deck estimator |
//! | `MAV_CMD_USER_3` | 31012 | – | abort the approach |
//!
//! Other commands to us are answered `MAV_RESULT_UNSUPPORTED`, also those with ids outside the
//! common dialect (the decoder hands them on as [`UnknownCommand`]s); commands to other systems
//! are ignored. Telemetry: HEARTBEAT at 1 Hz; LANDING_TARGET with the deck position relative to the
//! vehicle in body axes (`MAV_FRAME_BODY_FRD`, `position_valid`), for the ground station (not an
//! autopilot's precision landing: it goes on this link only, and PX4 takes only
//! `MAV_FRAME_LOCAL_NED`); DEBUG_FLOAT_ARRAY `deck_est` (array id 1) with the 12 states and their 12
//! standard deviations; STATUSTEXT on each phase change.

use arrayvec::ArrayVec;
use mavlink::dialects::common::{
    DEBUG_FLOAT_ARRAY_DATA, LANDING_TARGET_DATA, LandingTargetType, MavBool, MavFrame, MavMessage,
    MavResult, MavSeverity, STATUSTEXT_DATA,
};
use serde::Serialize;

use deckland_flight::phases::{Phase, PhaseEvent};
use deckland_flight::types::{DeckEstimate, OperatorCommand};

use super::codec::{Received, UnknownCommand};

pub const CMD_AUTONOMY: u16 = 31010;
pub const CMD_RESET_ESTIMATOR: u16 = 31011;
pub const CMD_ABORT: u16 = 31012;
/// DEBUG_FLOAT_ARRAY id of the estimate.
pub const ESTIMATE_ARRAY_ID: u16 = 1;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct GcsLinkStats {
    pub commands: u64,
    pub unsupported: u64,
    pub not_for_us: u64,
    pub telemetry: u64,
}

/// The protocol component.
pub struct GcsLink {
    pub system_id: u8,
    pub component_id: u8,
    pub stats: GcsLinkStats,
    next_heartbeat: f64,
    last_phase: Option<Phase>,
}

impl GcsLink {
    pub fn new(system_id: u8, component_id: u8, now: f64) -> Self {
        GcsLink {
            system_id,
            component_id,
            stats: GcsLinkStats::default(),
            next_heartbeat: now,
            last_phase: None,
        }
    }

    /// The next telemetry repeats the current phase (a ground station just connected).
    pub fn announce_again(&mut self) {
        self.last_phase = None;
        self.next_heartbeat = f64::NEG_INFINITY;
    }

    /// A command for the flight side, and the acknowledgement to send back.
    pub fn on_message(&mut self, r: &Received) -> (Option<OperatorCommand>, Option<MavMessage>) {
        let MavMessage::COMMAND_LONG(c) = &r.message else {
            return (None, None);
        };
        if !self.is_for_us(c.target_system, c.target_component) {
            self.stats.not_for_us += 1;
            return (None, None);
        }
        self.stats.commands += 1;
        let op = match c.command as u16 {
            CMD_AUTONOMY if c.param1 == 1.0 => Some(OperatorCommand::EnableAutonomy),
            CMD_AUTONOMY if c.param1 == 0.0 => Some(OperatorCommand::DisableAutonomy),
            CMD_RESET_ESTIMATOR => Some(OperatorCommand::ResetEstimator),
            CMD_ABORT => Some(OperatorCommand::Abort),
            _ => None,
        };
        let result = if op.is_some() {
            MavResult::MAV_RESULT_ACCEPTED
        } else {
            self.stats.unsupported += 1;
            MavResult::MAV_RESULT_UNSUPPORTED
        };
        (op, Some(super::command_ack(r, c.command, result)))
    }

    /// A command with an id outside the common dialect: `MAV_RESULT_UNSUPPORTED` when it is for
    /// us (the caller encodes the answer with `Encoder::encode_command_ack`).
    pub fn on_unknown_command(&mut self, c: &UnknownCommand) -> Option<MavResult> {
        if !self.is_for_us(c.target_system, c.target_component) {
            self.stats.not_for_us += 1;
            return None;
        }
        self.stats.commands += 1;
        self.stats.unsupported += 1;
        Some(MavResult::MAV_RESULT_UNSUPPORTED)
    }

    fn is_for_us(&self, system: u8, component: u8) -> bool {
        (system == self.system_id || system == 0)
            && (component == self.component_id || component == 0)
    }

    /// Telemetry at `now` for the latest estimate and phase: a heartbeat when due, the landing
    /// target and estimate when there is one, a STATUSTEXT when the phase changed, with the
    /// reason of the change `why` when given (a wave-off says why), and a second with the numbers
    /// its decision saw when it has them (a contact check's predicted miss, tilt and speeds).
    pub fn telemetry(
        &mut self,
        now: f64,
        estimate: Option<&DeckEstimate>,
        phase: Phase,
        why: Option<&PhaseEvent>,
    ) -> ArrayVec<MavMessage, 5> {
        let mut out = ArrayVec::new();
        if now >= self.next_heartbeat {
            self.next_heartbeat = now + 1.0;
            out.push(super::onboard_heartbeat());
        }
        if self.last_phase != Some(phase) {
            let from = self.last_phase.map_or("start", |p| p.name());
            self.last_phase = Some(phase);
            let reason = why.map_or(String::new(), |e| format!(" ({})", e.reason.name()));
            let text = format!("deckland: {from} -> {}{reason}", phase.name());
            let detail = why.and_then(|e| e.detail).map(|d| d.describe());
            for text in std::iter::once(text).chain(detail) {
                out.push(MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                    severity: MavSeverity::MAV_SEVERITY_NOTICE,
                    text: text.as_str().into(),
                    id: 0,
                    chunk_seq: 0,
                }));
            }
        }
        if let Some(e) = estimate {
            let r = e.r();
            let time_usec = (e.t.max(0.0) * 1e6) as u64;
            out.push(MavMessage::LANDING_TARGET(LANDING_TARGET_DATA {
                time_usec,
                angle_x: r.y.atan2(r.z) as f32,
                angle_y: (-r.x).atan2(r.z) as f32,
                distance: r.norm() as f32,
                size_x: 0.0,
                size_y: 0.0,
                target_num: 0,
                frame: MavFrame::MAV_FRAME_BODY_FRD,
                x: r.x as f32,
                y: r.y as f32,
                z: r.z as f32,
                q: [1.0, 0.0, 0.0, 0.0],
                mavtype: LandingTargetType::LANDING_TARGET_TYPE_VISION_FIDUCIAL,
                position_valid: MavBool::MAV_BOOL_TRUE,
            }));
            let sigma = e.sigma();
            let mut data = [0f32; 58];
            for i in 0..12 {
                data[i] = e.x[i] as f32;
                data[12 + i] = sigma[i] as f32;
            }
            out.push(MavMessage::DEBUG_FLOAT_ARRAY(DEBUG_FLOAT_ARRAY_DATA {
                time_usec,
                array_id: ESTIMATE_ARRAY_ID,
                name: "deck_est".into(),
                data,
            }));
            self.stats.telemetry += 1;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use deckland_flight::phases::{ContactPrediction, Decision, Reason};
    use mavlink::MavHeader;
    use mavlink::dialects::common::{COMMAND_LONG_DATA, MavCmd};
    use nalgebra::{SMatrix, SVector};

    fn cmd(command: u16, p1: f32, target: u8) -> Received {
        Received {
            header: MavHeader {
                system_id: 255,
                component_id: 190,
                sequence: 0,
            },
            message: MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                command: num_cmd(command),
                param1: p1,
                target_system: target,
                target_component: 191,
                ..Default::default()
            }),
            signed: true,
        }
    }

    fn num_cmd(id: u16) -> MavCmd {
        match id {
            CMD_AUTONOMY => MavCmd::MAV_CMD_USER_1,
            CMD_RESET_ESTIMATOR => MavCmd::MAV_CMD_USER_2,
            CMD_ABORT => MavCmd::MAV_CMD_USER_3,
            _ => MavCmd::MAV_CMD_NAV_LAND,
        }
    }

    #[test]
    fn commands_are_acknowledged() {
        let mut g = GcsLink::new(1, 191, 0.0);
        let (op, ack) = g.on_message(&cmd(CMD_AUTONOMY, 1.0, 1));
        assert_eq!(op, Some(OperatorCommand::EnableAutonomy));
        let Some(MavMessage::COMMAND_ACK(a)) = ack else {
            panic!()
        };
        assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!((a.target_system, a.target_component), (255, 190));
        assert_eq!(
            g.on_message(&cmd(CMD_AUTONOMY, 0.0, 1)).0,
            Some(OperatorCommand::DisableAutonomy)
        );
        assert_eq!(
            g.on_message(&cmd(CMD_RESET_ESTIMATOR, 0.0, 1)).0,
            Some(OperatorCommand::ResetEstimator)
        );
        assert_eq!(
            g.on_message(&cmd(CMD_ABORT, 0.0, 1)).0,
            Some(OperatorCommand::Abort)
        );
        let (op, ack) = g.on_message(&cmd(0, 0.0, 1));
        assert!(op.is_none());
        assert!(
            matches!(ack, Some(MavMessage::COMMAND_ACK(a)) if a.result == MavResult::MAV_RESULT_UNSUPPORTED)
        );
        assert_eq!(g.on_message(&cmd(CMD_ABORT, 0.0, 9)), (None, None));
        assert_eq!(g.stats.not_for_us, 1);
    }

    /// Why: a command id outside the common dialect is still a command, and the protocol
    /// answers each one. What: to us (or broadcast) it is unsupported and counted; to another
    /// system it is ignored as any command is.
    #[test]
    fn commands_of_unknown_ids_are_unsupported() {
        let mut g = GcsLink::new(1, 191, 0.0);
        let c = |command, target_system| UnknownCommand {
            header: MavHeader {
                system_id: 255,
                component_id: 190,
                sequence: 0,
            },
            command,
            target_system,
            target_component: 0,
            signed: true,
        };
        for id in [42000, 0, 65535] {
            assert_eq!(
                g.on_unknown_command(&c(id, 1)),
                Some(MavResult::MAV_RESULT_UNSUPPORTED)
            );
        }
        assert_eq!(
            g.on_unknown_command(&c(42000, 0)),
            Some(MavResult::MAV_RESULT_UNSUPPORTED)
        );
        assert_eq!(g.on_unknown_command(&c(42000, 9)), None);
        assert_eq!(
            (g.stats.commands, g.stats.unsupported, g.stats.not_for_us),
            (4, 4, 1)
        );
    }

    #[test]
    fn telemetry_carries_the_estimate_in_body_axes() {
        let mut g = GcsLink::new(1, 191, 0.0);
        let mut x = SVector::<f64, 12>::zeros();
        x[0] = 0.3;
        x[1] = -0.2;
        x[2] = 1.2;
        let e = DeckEstimate {
            t: 2.5,
            x,
            p: SMatrix::<f64, 12, 12>::identity() * 0.01,
        };
        let out = g.telemetry(0.0, Some(&e), Phase::Tracking, None);
        assert!(matches!(out[0], MavMessage::HEARTBEAT(_)));
        let MavMessage::STATUSTEXT(s) = &out[1] else {
            panic!()
        };
        assert_eq!(s.text.to_str().unwrap(), "deckland: start -> tracking");
        let MavMessage::LANDING_TARGET(l) = &out[2] else {
            panic!()
        };
        assert_eq!((l.x, l.y, l.z), (0.3, -0.2, 1.2));
        assert_eq!(l.frame, MavFrame::MAV_FRAME_BODY_FRD);
        let MavMessage::DEBUG_FLOAT_ARRAY(d) = &out[3] else {
            panic!()
        };
        assert_eq!(d.data[2], 1.2);
        assert!((d.data[12] - 0.1).abs() < 1e-6);
        // No heartbeat or status text again within the second.
        let again = g.telemetry(0.5, Some(&e), Phase::Tracking, None);
        assert_eq!(again.len(), 2);
        // A wave-off says why, and what its decision saw.
        let contact = ContactPrediction {
            t_c: 0.8,
            vertical_speed: 0.25,
            horizontal_speed: 0.05,
            miss: 0.081,
            tilt_deg: 11.8,
            pass: false,
        };
        let e = PhaseEvent {
            t: 0.6,
            from: Phase::Touchdown,
            to: Phase::Abort,
            reason: Reason::ContactCheck,
            detail: Some(Decision::Contact(contact)),
        };
        let out = g.telemetry(0.6, None, Phase::Abort, Some(&e));
        let texts: Vec<_> = out
            .iter()
            .filter_map(|m| match m {
                MavMessage::STATUSTEXT(s) => Some(s.text.to_str().unwrap().to_owned()),
                _ => None,
            })
            .collect();
        assert_eq!(
            texts,
            [
                "deckland: tracking -> abort (contact-check)",
                "contact: miss 0.08 tilt 11.8 v 0.25/0.05"
            ]
        );
        assert!(texts.iter().all(|t| t.len() <= 50), "one STATUSTEXT each");
    }
}
