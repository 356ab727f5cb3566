//! The autopilot side of the onboard application, PX4 offboard conventions: a pure protocol
//! component (messages in, messages out, timestamps given), which the link actor runs over a
//! transport.
//!
//! - Out: HEARTBEAT at 1 Hz as an onboard controller; `MAV_CMD_SET_MESSAGE_INTERVAL` for
//!   HIGHRES_IMU (200 Hz) and ATTITUDE_QUATERNION (100 Hz), repeated each second until
//!   acknowledged; TIMESYNC requests at 1 Hz; SET_ATTITUDE_TARGET for attitude commands, with the
//!   thrust normalised through the hover-thrust mapping and `type_mask` set explicitly (body
//!   rates ignored); `MAV_CMD_DO_SET_MODE` to PX4's Hold for a hold command.
//! - In: HIGHRES_IMU (an [`ImuSample`] with the latest attitude), ATTITUDE_QUATERNION,
//!   HEARTBEAT (armed, mode), EXTENDED_SYS_STATE (landed state), SCALED_PRESSURE (a status
//!   carrying the barometer's pressure altitude, for the deck-motion forecast's height filter;
//!   taken when the autopilot streams it, its rate not requested), TIMESYNC answers, COMMAND_ACK.
//! - Time: the autopilot's boot-time clock is mapped to local time by TIMESYNC (the offset of
//!   the round trip with the shortest delay in a window); before the first answer, by the first
//!   IMU sample's arrival. The offset applied to samples slews towards the measured one by at
//!   most [`MAX_SLEW_S`] per sample, so sample times never step backwards.
//! - Time jumps: a sample whose mapped time is more than [`TIME_JUMP_S`] from its arrival (a
//!   corrupt timestamp far ahead, or an autopilot that rebooted and restarted its clock) is
//!   rejected and counted; [`TIME_JUMP_CONFIRM`] such samples in a row that agree on a new offset
//!   are a clock that moved: the mapping is resynchronised to it (logged, counted), the TIMESYNC
//!   window restarted, and samples flow again.
//! - Link loss: nothing heard for `link_timeout_s`.

use arrayvec::ArrayVec;
use mavlink::dialects::common::{
    ATTITUDE_QUATERNION_DATA, AttitudeTargetTypemask, COMMAND_LONG_DATA, MavCmd, MavLandedState,
    MavMessage, MavModeFlag, MavResult, SET_ATTITUDE_TARGET_DATA, TIMESYNC_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use deckland_flight::frames::G0;
use deckland_flight::types::{AutopilotStatus, BaroSample, Command, CommandMode, ImuSample};

use super::codec::Received;

/// PX4 custom modes (main mode in bits 16–23, sub mode in bits 24–31).
pub const PX4_OFFBOARD: u32 = 6 << 16;
pub const PX4_AUTO_LOITER: u32 = (4 << 16) | (3 << 24);

/// Largest change of the applied clock offset per IMU sample, s (1 % of a 200 Hz period).
pub const MAX_SLEW_S: f64 = 50e-6;

/// A sample mapped further than this from its arrival is not on the mapped clock, s (the
/// estimator's history is 0.8 s: a sample that late is no use either).
pub const TIME_JUMP_S: f64 = 1.0;
/// Samples in a row, agreeing on a new offset within [`TIME_JUMP_AGREE_S`], that resynchronise.
pub const TIME_JUMP_CONFIRM: u32 = 5;
pub const TIME_JUMP_AGREE_S: f64 = 0.1;

/// HIGHRES_IMU and ATTITUDE_QUATERNION message ids.
const HIGHRES_IMU_ID: u32 = 105;
const ATTITUDE_QUATERNION_ID: u32 = 31;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AutopilotLinkConfig {
    /// Our system id (the vehicle's) and component id (an onboard computer).
    pub system_id: u8,
    pub component_id: u8,
    /// The autopilot's system and component ids.
    pub target_system: u8,
    pub target_component: u8,
    /// Normalised thrust (0–1) that holds the vehicle in hover.
    pub hover_thrust: f64,
    /// Vehicle mass, kg (thrust `m·g` maps to `hover_thrust`).
    pub mass_kg: f64,
    pub imu_rate_hz: f64,
    pub attitude_rate_hz: f64,
    /// Nothing heard from the autopilot for this long is a lost link, s.
    pub link_timeout_s: f64,
}

impl Default for AutopilotLinkConfig {
    fn default() -> Self {
        AutopilotLinkConfig {
            system_id: 1,
            component_id: 191, // MAV_COMP_ID_ONBOARD_COMPUTER
            target_system: 1,
            target_component: 1,
            hover_thrust: 0.5,
            mass_kg: 1.5,
            imu_rate_hz: 200.0,
            attitude_rate_hz: 100.0,
            link_timeout_s: 0.5,
        }
    }
}

/// What the autopilot told us, for the flight side.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AutopilotEvent {
    Imu(ImuSample),
    Status(AutopilotStatus),
}

/// Counters of the protocol.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct AutopilotLinkStats {
    pub imu: u64,
    pub attitude: u64,
    pub heartbeats_in: u64,
    pub setpoints: u64,
    pub timesync_answers: u64,
    /// Messages from other systems, or ones the link does not use.
    pub ignored: u64,
    /// IMU samples before any attitude was known (dropped: the estimator needs it).
    pub imu_without_attitude: u64,
    pub non_finite: u64,
    pub link_losses: u64,
    /// IMU samples whose time was off the mapped clock by more than [`TIME_JUMP_S`] (dropped),
    /// and the resynchronisations to a clock that moved.
    pub time_jump_rejected: u64,
    pub resyncs: u64,
    /// Barometer samples (SCALED_PRESSURE) passed on, and ones dropped: before the clock was
    /// mapped by an IMU sample, or off it by more than [`TIME_JUMP_S`].
    pub pressures: u64,
    pub pressures_dropped: u64,
}

/// The autopilot as last heard.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AutopilotState {
    pub armed: bool,
    pub custom_mode: u32,
    pub landed: Option<bool>,
    pub last_heard: Option<f64>,
    pub link_lost: bool,
    pub intervals_acked: [bool; 2],
}

/// The pressure altitude (m) of a static pressure `hpa` in the International Standard
/// Atmosphere's troposphere (ICAO Doc 7488): 44 330.77 · (1 − (p / 1013.25)^0.190263). Only its
/// changes are used (the deck-motion forecast's height filter), so the day's sea-level pressure
/// does not matter. NaN for a pressure that is not positive and finite.
pub fn pressure_altitude(hpa: f64) -> f64 {
    if !(hpa.is_finite() && hpa > 0.0) {
        return f64::NAN;
    }
    44_330.77 * (1.0 - (hpa / 1013.25).powf(0.190_263))
}

/// The static pressure (hPa) at pressure altitude `altitude` (m): the inverse of
/// [`pressure_altitude`], for the simulated autopilot.
pub fn isa_pressure(altitude: f64) -> f64 {
    1013.25 * (1.0 - altitude / 44_330.77).powf(1.0 / 0.190_263)
}

/// The protocol component.
pub struct AutopilotLink {
    pub cfg: AutopilotLinkConfig,
    pub state: AutopilotState,
    pub stats: AutopilotLinkStats,
    attitude: Option<UnitQuaternion<f64>>,
    /// Local time minus autopilot boot time, s: as measured, and as applied to samples.
    measured: Option<f64>,
    applied: Option<f64>,
    /// Best (shortest) TIMESYNC round trip of the current window and its offset.
    best_sync: Option<(f64, f64)>,
    next_heartbeat: f64,
    next_sync: f64,
    next_intervals: f64,
    last_mode: Option<CommandMode>,
    boot: f64,
    /// Samples in a row off the mapped clock, and the offset the first of them implied.
    off_clock: Option<(u32, f64)>,
}

impl AutopilotLink {
    /// `now` is the local clock at start (the onboard application's boot).
    pub fn new(cfg: AutopilotLinkConfig, now: f64) -> Self {
        AutopilotLink {
            cfg,
            state: AutopilotState::default(),
            stats: AutopilotLinkStats::default(),
            attitude: None,
            measured: None,
            applied: None,
            best_sync: None,
            next_heartbeat: now,
            next_sync: now,
            next_intervals: now,
            last_mode: None,
            boot: now,
            off_clock: None,
        }
    }

    /// The offset applied to samples (local − autopilot clock), s.
    pub fn offset(&self) -> Option<f64> {
        self.applied
    }

    /// The offset TIMESYNC measured, s.
    pub fn measured_offset(&self) -> Option<f64> {
        self.measured
    }

    /// Handles one received message at local time `now`.
    pub fn on_message(&mut self, now: f64, r: &Received) -> Option<AutopilotEvent> {
        if r.header.system_id != u32::from(self.cfg.target_system) {
            self.stats.ignored += 1;
            return None;
        }
        if self.state.link_lost {
            tracing::info!("autopilot link regained");
        }
        self.state.last_heard = Some(now);
        self.state.link_lost = false;
        match &r.message {
            MavMessage::HIGHRES_IMU(m) => {
                let f = Vector3::new(m.xacc as f64, m.yacc as f64, m.zacc as f64);
                let g = Vector3::new(m.xgyro as f64, m.ygyro as f64, m.zgyro as f64);
                if !(f.iter().chain(g.iter()).all(|v| v.is_finite())) {
                    self.stats.non_finite += 1;
                    return None;
                }
                let Some(attitude) = self.attitude else {
                    self.stats.imu_without_attitude += 1;
                    return None;
                };
                let t_ap = m.time_usec as f64 * 1e-6;
                let measured = *self.measured.get_or_insert(now - t_ap);
                if !self.on_clock(now, t_ap, measured) {
                    return None;
                }
                let measured = self.measured.unwrap_or(measured);
                let offset = match self.applied {
                    None => measured,
                    Some(a) => a + (measured - a).clamp(-MAX_SLEW_S, MAX_SLEW_S),
                };
                self.applied = Some(offset);
                self.stats.imu += 1;
                Some(AutopilotEvent::Imu(ImuSample {
                    t: t_ap + offset,
                    specific_force: f,
                    gyro: g,
                    attitude,
                }))
            }
            MavMessage::ATTITUDE_QUATERNION(m) => {
                let q = Quaternion::new(m.q1 as f64, m.q2 as f64, m.q3 as f64, m.q4 as f64);
                if !q.coords.iter().all(|v| v.is_finite()) || q.norm() < 0.5 {
                    self.stats.non_finite += 1;
                    return None;
                }
                self.attitude = Some(UnitQuaternion::from_quaternion(q));
                self.stats.attitude += 1;
                None
            }
            MavMessage::HEARTBEAT(m) => {
                self.stats.heartbeats_in += 1;
                self.state.armed = m
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                self.state.custom_mode = m.custom_mode;
                None
            }
            MavMessage::EXTENDED_SYS_STATE(m) => {
                let landed = m.landed_state == MavLandedState::MAV_LANDED_STATE_ON_GROUND;
                self.state.landed = Some(landed);
                Some(AutopilotEvent::Status(AutopilotStatus {
                    t: now,
                    landed,
                    baro: None,
                }))
            }
            MavMessage::SCALED_PRESSURE(m) => {
                let t_ap = m.time_boot_ms as f64 * 1e-3;
                let altitude = pressure_altitude(m.press_abs as f64);
                let t = self.applied.map(|a| t_ap + a);
                match t {
                    Some(t) if altitude.is_finite() && (t - now).abs() <= TIME_JUMP_S => {
                        self.stats.pressures += 1;
                        // The status repeats the landed state last heard, with the sample.
                        Some(AutopilotEvent::Status(AutopilotStatus {
                            t,
                            landed: self.state.landed.unwrap_or(false),
                            baro: Some(BaroSample { t, altitude }),
                        }))
                    }
                    _ => {
                        self.stats.pressures_dropped += 1;
                        None
                    }
                }
            }
            MavMessage::TIMESYNC(m) => {
                // An answer to our request carries our ts1 and the autopilot's tc1 (ns).
                if m.tc1 != 0 {
                    let sent = m.ts1 as f64 * 1e-9 + self.boot;
                    let rtt = now - sent;
                    if (0.0..1.0).contains(&rtt) {
                        self.stats.timesync_answers += 1;
                        let offset = sent + 0.5 * rtt - m.tc1 as f64 * 1e-9;
                        if self.best_sync.is_none_or(|(best, _)| rtt < best) {
                            self.best_sync = Some((rtt, offset));
                            self.measured = Some(offset);
                        }
                    }
                }
                None
            }
            MavMessage::COMMAND_ACK(m) => {
                if m.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                    && m.result == MavResult::MAV_RESULT_ACCEPTED
                {
                    // Both requests are acknowledged alike; count them in order.
                    let i = usize::from(self.state.intervals_acked[0]);
                    self.state.intervals_acked[i.min(1)] = true;
                }
                None
            }
            _ => {
                self.stats.ignored += 1;
                None
            }
        }
    }

    /// Whether a sample stamped `t_ap` arriving at `now` is on the mapped clock; off it, counts
    /// it and, once [`TIME_JUMP_CONFIRM`] in a row agree on a new offset, resynchronises to that
    /// offset (the sample that completes the run is then on the clock).
    fn on_clock(&mut self, now: f64, t_ap: f64, measured: f64) -> bool {
        let offset = self.applied.unwrap_or(measured);
        let implied = now - t_ap;
        if (implied - offset).abs() <= TIME_JUMP_S {
            self.off_clock = None;
            return true;
        }
        let run = match self.off_clock {
            Some((n, first)) if (implied - first).abs() <= TIME_JUMP_AGREE_S => (n + 1, first),
            _ => (1, implied),
        };
        if run.0 < TIME_JUMP_CONFIRM {
            self.off_clock = Some(run);
            self.stats.time_jump_rejected += 1;
            tracing::debug!(
                jump_s = offset - implied,
                "IMU sample off the autopilot clock mapping"
            );
            return false;
        }
        tracing::warn!(
            jump_s = offset - implied,
            "the autopilot's clock moved (a reboot, or a clock step): resynchronised"
        );
        self.off_clock = None;
        self.stats.resyncs += 1;
        self.measured = Some(implied);
        self.applied = Some(implied);
        self.best_sync = None;
        true
    }

    /// What is due at `now`: heartbeat, message-interval requests, TIMESYNC. Marks the link lost
    /// when nothing has been heard for the timeout.
    pub fn periodic(&mut self, now: f64) -> ArrayVec<MavMessage, 4> {
        let mut out = ArrayVec::new();
        let heard = self.state.last_heard.unwrap_or(self.boot);
        if !self.state.link_lost && now - heard > self.cfg.link_timeout_s {
            self.state.link_lost = true;
            self.stats.link_losses += 1;
            tracing::warn!(silent_s = now - heard, "autopilot link lost");
        }
        if now >= self.next_heartbeat {
            self.next_heartbeat = now + 1.0;
            out.push(super::onboard_heartbeat());
        }
        if now >= self.next_intervals && !self.state.intervals_acked.iter().all(|a| *a) {
            self.next_intervals = now + 1.0;
            let c = &self.cfg;
            for (id, hz) in [
                (HIGHRES_IMU_ID, c.imu_rate_hz),
                (ATTITUDE_QUATERNION_ID, c.attitude_rate_hz),
            ] {
                out.push(self.command(
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    [id as f32, (1e6 / hz) as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
                ));
            }
        }
        if now >= self.next_sync {
            self.next_sync = now + 1.0;
            // A fresh window every 10 s so the offset follows clock drift.
            if (now - self.boot) % 10.0 < 1.0 {
                self.best_sync = None;
            }
            out.push(MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: 0,
                ts1: ((now - self.boot) * 1e9) as i64,
                target_system: self.cfg.target_system,
                target_component: self.cfg.target_component,
            }));
        }
        out
    }

    fn command(&self, command: MavCmd, p: [f32; 7]) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: self.cfg.target_system,
            target_component: self.cfg.target_component,
            confirmation: 0,
        })
    }

    /// Normalised thrust for `thrust_n` newtons, clamped to [0, 1].
    pub fn normalised_thrust(&self, thrust_n: f64) -> f32 {
        let hover_n = self.cfg.mass_kg * G0;
        ((thrust_n / hover_n) * self.cfg.hover_thrust).clamp(0.0, 1.0) as f32
    }

    /// The messages that carry a flight command: SET_ATTITUDE_TARGET for attitude and idle
    /// (zero thrust) commands; PX4 Hold (`DO_SET_MODE`) once when a hold begins.
    pub fn command_messages(&mut self, c: &Command) -> ArrayVec<MavMessage, 2> {
        let mut out = ArrayVec::new();
        let began = self.last_mode != Some(c.mode);
        self.last_mode = Some(c.mode);
        let (thrust, q) = match c.mode {
            CommandMode::Hold => {
                if began {
                    let base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
                    // param1 base mode, param2 main mode, param3 sub mode: PX4's AUTO.LOITER
                    // (`PX4_AUTO_LOITER`).
                    out.push(self.command(
                        MavCmd::MAV_CMD_DO_SET_MODE,
                        [base, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0],
                    ));
                }
                return out;
            }
            CommandMode::Idle => (0.0, UnitQuaternion::from_euler_angles(0.0, 0.0, c.yaw)),
            CommandMode::Attitude => (
                self.normalised_thrust(c.thrust),
                UnitQuaternion::from_euler_angles(c.roll, c.pitch, c.yaw),
            ),
        };
        self.stats.setpoints += 1;
        let q = q.into_inner();
        out.push(MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: ((c.t - self.boot).max(0.0) * 1e3) as u32,
            q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            body_roll_rate: 0.0,
            body_pitch_rate: 0.0,
            body_yaw_rate: 0.0,
            thrust,
            target_system: self.cfg.target_system,
            target_component: self.cfg.target_component,
            type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
            thrust_body: [0.0, 0.0, 0.0],
        }));
        out
    }

    /// An ATTITUDE_QUATERNION message, for simulated autopilots and tests.
    pub fn attitude_message(time_boot_ms: u32, q: &UnitQuaternion<f64>) -> MavMessage {
        let q = q.quaternion();
        MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms,
            q1: q.w as f32,
            q2: q.i as f32,
            q3: q.j as f32,
            q4: q.k as f32,
            ..Default::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use deckland_flight::estimator::DeckEstimator;
    use mavlink::MavHeader;
    use mavlink::dialects::common::{HEARTBEAT_DATA, HIGHRES_IMU_DATA};

    fn rx(message: MavMessage) -> Received {
        Received {
            header: MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 0,
            },
            message,
            signed: false,
        }
    }

    #[test]
    fn imu_needs_an_attitude_and_maps_time() {
        let mut l = AutopilotLink::new(AutopilotLinkConfig::default(), 100.0);
        let imu = |us| {
            rx(MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: us,
                zacc: -9.81,
                ..Default::default()
            }))
        };
        assert!(l.on_message(100.0, &imu(5_000_000)).is_none());
        assert_eq!(l.stats.imu_without_attitude, 1);
        let q = UnitQuaternion::from_euler_angles(0.1, 0.0, 0.3);
        l.on_message(100.0, &rx(AutopilotLink::attitude_message(0, &q)));
        let Some(AutopilotEvent::Imu(s)) = l.on_message(100.01, &imu(5_010_000)) else {
            panic!()
        };
        assert!((s.t - 100.01).abs() < 1e-9);
        assert!((s.attitude.angle_to(&q)) < 1e-6);
        let Some(AutopilotEvent::Imu(s)) = l.on_message(100.5, &imu(5_015_000)) else {
            panic!()
        };
        // Stamped by the autopilot's clock, not the (late) arrival.
        assert!((s.t - 100.015).abs() < 1e-9);
    }

    #[test]
    fn setpoints_normalise_thrust_and_set_the_type_mask() {
        let mut l = AutopilotLink::new(AutopilotLinkConfig::default(), 0.0);
        let c = Command {
            t: 1.0,
            mode: CommandMode::Attitude,
            thrust: 1.5 * G0 * 1.2,
            roll: 0.1,
            pitch: -0.05,
            yaw: 1.0,
        };
        let m = l.command_messages(&c);
        let MavMessage::SET_ATTITUDE_TARGET(s) = &m[0] else {
            panic!()
        };
        assert!((s.thrust - 0.6).abs() < 1e-6);
        assert_eq!(s.type_mask.bits(), 7);
        let q = UnitQuaternion::from_quaternion(Quaternion::new(
            s.q[0] as f64,
            s.q[1] as f64,
            s.q[2] as f64,
            s.q[3] as f64,
        ));
        let (r, p, y) = q.euler_angles();
        assert!((r - 0.1).abs() < 1e-6 && (p + 0.05).abs() < 1e-6 && (y - 1.0).abs() < 1e-6);
        let hold = l.command_messages(&Command::hold(2.0));
        assert!(
            matches!(&hold[0], MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE)
        );
        assert!(l.command_messages(&Command::hold(2.1)).is_empty());
    }

    #[test]
    fn periodic_messages_and_link_loss() {
        let mut l = AutopilotLink::new(AutopilotLinkConfig::default(), 0.0);
        let first = l.periodic(0.0);
        assert_eq!(first.len(), 4); // heartbeat, two intervals, timesync
        assert!(l.periodic(0.5).is_empty());
        assert!(!l.state.link_lost);
        l.periodic(0.6);
        assert!(l.state.link_lost);
        assert_eq!(l.stats.link_losses, 1);
        l.on_message(0.7, &rx(MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())));
        assert!(!l.state.link_lost);
        let landed = rx(MavMessage::EXTENDED_SYS_STATE(
            mavlink::dialects::common::EXTENDED_SYS_STATE_DATA {
                vtol_state: mavlink::dialects::common::MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: MavLandedState::MAV_LANDED_STATE_ON_GROUND,
            },
        ));
        assert_eq!(
            l.on_message(0.8, &landed),
            Some(AutopilotEvent::Status(AutopilotStatus {
                t: 0.8,
                landed: true,
                baro: None,
            }))
        );
    }

    /// Why: the forecast's height filter trusts the barometer's altitude and its time, so a
    /// pressure must become the right altitude on the local clock, and one before the clock is
    /// mapped must not pass with a wrong time. What: 1013.25 hPa is 0 m and 1001.29 hPa about
    /// 100 m (ISA); a sample before any IMU sample is dropped and counted; after one, it comes
    /// stamped on the mapped clock with the landed state last heard.
    #[test]
    fn a_pressure_becomes_an_altitude_on_the_local_clock() {
        assert!(pressure_altitude(1013.25).abs() < 1e-9);
        assert!((pressure_altitude(1001.29) - 100.0).abs() < 0.5);
        assert!(pressure_altitude(-1.0).is_nan());
        assert!((pressure_altitude(isa_pressure(37.5)) - 37.5).abs() < 1e-9);
        let mut l = AutopilotLink::new(AutopilotLinkConfig::default(), 10.0);
        let pressure = |ms: u32| {
            rx(MavMessage::SCALED_PRESSURE(
                mavlink::dialects::common::SCALED_PRESSURE_DATA {
                    time_boot_ms: ms,
                    press_abs: 1001.29,
                    ..Default::default()
                },
            ))
        };
        assert!(l.on_message(100.0, &pressure(5_000)).is_none());
        assert_eq!(l.stats.pressures_dropped, 1);
        let q = UnitQuaternion::identity();
        l.on_message(100.0, &rx(AutopilotLink::attitude_message(0, &q)));
        let imu = rx(MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec: 5_000_000,
            zacc: -9.81,
            ..Default::default()
        }));
        assert!(matches!(
            l.on_message(100.0, &imu),
            Some(AutopilotEvent::Imu(_))
        ));
        let Some(AutopilotEvent::Status(s)) = l.on_message(100.02, &pressure(5_020)) else {
            panic!("no status from a pressure: {:?}", l.stats);
        };
        let b = s.baro.expect("a barometer sample");
        assert!(
            (b.t - 100.02).abs() < 1e-6 && (s.t - b.t).abs() < 1e-12,
            "{s:?}"
        );
        assert!((b.altitude - 100.0).abs() < 0.5 && !s.landed, "{s:?}");
        assert_eq!(l.stats.pressures, 1);
    }

    #[test]
    fn timesync_takes_the_shortest_round_trip() {
        let mut l = AutopilotLink::new(AutopilotLinkConfig::default(), 10.0);
        let answer = |ts1: i64, tc1_s: f64| {
            rx(MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: (tc1_s * 1e9) as i64,
                ts1,
                ..Default::default()
            }))
        };
        // Autopilot clock = local − 7 s. Request at local 11.0 (ts1 = 1 s since our boot).
        l.on_message(11.2, &answer(1_000_000_000, 11.1 - 7.0));
        assert!((l.measured_offset().unwrap() - 7.0).abs() < 1e-9);
        // A slower round trip with a skewed answer is not taken.
        l.on_message(12.9, &answer(2_000_000_000, 12.0 - 7.0));
        assert!((l.measured_offset().unwrap() - 7.0).abs() < 1e-9);
        // Samples take the offset at once when it is the first, then slew towards changes.
        l.on_message(
            13.0,
            &rx(AutopilotLink::attitude_message(
                0,
                &UnitQuaternion::identity(),
            )),
        );
        let imu = |us: u64| {
            rx(MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: us,
                ..Default::default()
            }))
        };
        let Some(AutopilotEvent::Imu(a)) = l.on_message(13.0, &imu(6_000_000)) else {
            panic!()
        };
        assert!((a.t - 13.0).abs() < 1e-6, "{}", a.t);
        l.measured = Some(6.99); // a new measurement 10 ms earlier
        let mut last = a.t;
        for k in 1..=300u64 {
            let now = 13.0 + 0.005 * k as f64;
            let Some(AutopilotEvent::Imu(s)) = l.on_message(now, &imu(6_000_000 + 5_000 * k))
            else {
                panic!()
            };
            let dt = s.t - last;
            assert!(dt > 0.005 - 51e-6 && dt < 0.005 + 1e-9, "dt {dt}");
            last = s.t;
        }
        assert!((l.offset().unwrap() - 6.99).abs() < 1e-6);
    }

    /// The estimator of a paper flight, from the flight configuration of a log kept as a
    /// fixture (this crate has no scenario loader).
    fn estimator() -> DeckEstimator {
        let log = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/corpus/mcap/short-flight.mcap");
        let flight = crate::flightlog::read(&log).unwrap().flight.unwrap();
        let markers: Vec<_> = flight.markers.iter().map(|m| Vector3::from(*m)).collect();
        let mount = deckland_flight::camera::Mount::from(&flight.mount);
        DeckEstimator::new(&flight.estimator, &markers, mount).unwrap()
    }

    /// 200 Hz samples for 5 s, the autopilot's clock 100 s behind local time with 3 ms of
    /// latency; `stamp(k, us)` may change sample k's timestamp. Returns how many samples after
    /// sample 400 (t = 2 s) the estimator accepted, and the link.
    fn fly(stamp: impl Fn(u64, u64) -> u64) -> (usize, usize, AutopilotLink) {
        let mut l = AutopilotLink::new(AutopilotLinkConfig::default(), 100.0);
        l.on_message(
            100.0,
            &rx(AutopilotLink::attitude_message(
                0,
                &UnitQuaternion::identity(),
            )),
        );
        let mut est = estimator();
        let (mut after, mut accepted) = (0, 0);
        for k in 0..1000u64 {
            let now = 100.0 + 0.005 * k as f64 + 0.003;
            let us = stamp(k, 5_000 * k);
            let m = rx(MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: us,
                zacc: -G0 as f32,
                ..Default::default()
            }));
            let ok = match l.on_message(now, &m) {
                Some(AutopilotEvent::Imu(s)) => est.on_imu(&s).is_ok(),
                _ => false,
            };
            if k > 400 {
                after += 1;
                accepted += usize::from(ok);
            }
        }
        (after, accepted, l)
    }

    /// Why (issue 16, item 2): one HIGHRES_IMU sample stamped far ahead, or an autopilot that
    /// reboots and restarts its clock, made the estimator reject every later sample as out of
    /// order, for the rest of the flight and without a word. What: the sample 2⁴⁰ µs ahead is
    /// rejected alone (counted) and every later one is accepted; after a clock restart at 2 s the
    /// link resynchronises within `TIME_JUMP_CONFIRM` samples and the estimator accepts the rest.
    #[test]
    fn a_time_jump_is_rejected_or_resynchronised_never_latched() {
        let (after, accepted, l) = fly(|k, us| if k == 400 { us + (1 << 40) } else { us });
        assert_eq!(accepted, after, "{:?}", l.stats);
        assert_eq!((l.stats.time_jump_rejected, l.stats.resyncs), (1, 0));

        let (after, accepted, l) = fly(|k, us| if k >= 400 { us - 5_000 * 400 } else { us });
        assert_eq!(l.stats.resyncs, 1, "{:?}", l.stats);
        assert_eq!(l.stats.time_jump_rejected, u64::from(TIME_JUMP_CONFIRM) - 1);
        assert!(
            accepted + TIME_JUMP_CONFIRM as usize >= after,
            "{accepted} of {after}"
        );
    }
}
