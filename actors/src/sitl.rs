//! `deckland sitl`: the simulated world behind a PX4-like MAVLink autopilot, in real time.
//!
//! The world ([`WorldSim`]) steps at its physics rate, paced by the wall clock. The autopilot:
//! - streams HIGHRES_IMU at the scenario's IMU rate (`time_usec` on its boot clock),
//!   ATTITUDE_QUATERNION at half that, HEARTBEAT (armed, OFFBOARD or AUTO.LOITER) and
//!   EXTENDED_SYS_STATE at 1 Hz, SCALED_PRESSURE at the scenario's barometer rate (`[baro]`,
//!   none by default), to the last peer heard from (`udpin`);
//! - follows SET_ATTITUDE_TARGET through the vehicle model (thrust through the hover-thrust
//!   mapping; zero thrust idles the motors); `MAV_CMD_DO_SET_MODE` to AUTO.LOITER holds;
//! - falls back to hold when setpoints stop for 0.5 s, as PX4's offboard-loss failsafe does;
//! - answers TIMESYNC and acknowledges `MAV_CMD_SET_MESSAGE_INTERVAL`.
//!
//! Rendered camera frames go to the flight process over TCP ([`deckland_onboard::links::frames`]), stamped
//! on the autopilot's clock. The run ends at contact or the scenario's time limit, and writes
//! `summary.json` (outcome, touchdown, `safe`).

use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use mavlink::dialects::common::{
    EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA, HIGHRES_IMU_DATA, HighresImuUpdatedFlags,
    MavAutopilot, MavCmd, MavLandedState, MavMessage, MavModeFlag, MavResult, MavState, MavType,
    MavVtolState, SCALED_PRESSURE_DATA, TIMESYNC_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion};

use deckland_flight::frames::G0;
use deckland_flight::phases::Phase;
use deckland_flight::trace::EstimatorEvent;
use deckland_flight::types::{Command, CommandMode};
use deckland_flight::vision::CameraFrame;
use deckland_world::runner::{
    FlightRecorder, FlightStats, Outcome, RunOptions, RunResult, TickRecord, WorldSim,
};
use deckland_world::scenario::{CameraModel, Scenario};

use deckland_onboard::links::autopilot::{
    AutopilotLink, PX4_AUTO_LOITER, PX4_OFFBOARD, isa_pressure,
};
use deckland_onboard::links::codec::{Decoder, Encoder};
use deckland_onboard::links::frames::{StreamFrame, write_frame};
use deckland_onboard::links::udp::{UdpAddress, UdpLink};

/// Setpoints older than this make the autopilot hold, s (PX4 `COM_OF_LOSS_T`).
pub const OFFBOARD_LOSS_S: f64 = 0.5;
/// The autopilot's clock at the start of the simulation, µs (it booted a while before).
pub const BOOT_OFFSET_US: u64 = 30_000_000;

#[derive(Clone, Debug)]
pub struct SitlOptions {
    pub mavlink: UdpAddress,
    pub camera: SocketAddr,
    pub seed: u64,
    pub hover_thrust: f64,
}

/// What the simulated autopilot saw.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct SitlStats {
    pub setpoints: u64,
    pub failsafe_holds: u64,
    pub hold_commands: u64,
    pub frames_sent: u64,
    pub frames_dropped: u64,
    pub datagrams_in: u64,
}

/// Converts a SET_ATTITUDE_TARGET to a flight command.
pub fn command_of_setpoint(t: f64, q: [f32; 4], thrust: f32, mass: f64, hover: f64) -> Command {
    let q = UnitQuaternion::from_quaternion(Quaternion::new(
        q[0] as f64,
        q[1] as f64,
        q[2] as f64,
        q[3] as f64,
    ));
    let (roll, pitch, yaw) = q.euler_angles();
    if thrust <= 0.0 {
        return Command {
            t,
            mode: CommandMode::Idle,
            thrust: 0.0,
            roll,
            pitch,
            yaw,
        };
    }
    Command {
        t,
        mode: CommandMode::Attitude,
        thrust: thrust as f64 / hover * mass * G0,
        roll,
        pitch,
        yaw,
    }
}

/// Runs the simulated autopilot until the flight ends.
pub fn run_sitl(scenario: &Scenario, o: &SitlOptions) -> anyhow::Result<(RunResult, SitlStats)> {
    let mut sc = scenario.clone();
    sc.sim.camera = CameraModel::Rendered;
    let mut sim = WorldSim::new(&sc, o.seed).context("world")?;
    let run = RunOptions {
        seed: o.seed,
        record: true,
        keep_commands: false,
    };
    let mut recorder = FlightRecorder::new(&sc, &run);
    let mut link = UdpLink::open(&o.mavlink)
        .with_context(|| format!("cannot open the MAVLink endpoint {:?}", o.mavlink))?;
    let listener = TcpListener::bind(o.camera)
        .with_context(|| format!("cannot listen for the camera stream on {}", o.camera))?;
    tracing::info!(mavlink = %link.local_addr()?, camera = %listener.local_addr()?, "sitl up");
    let (frame_tx, frame_rx) = mpsc::sync_channel::<StreamFrame>(4);
    std::thread::Builder::new()
        .name("sitl-camera".into())
        .spawn(move || camera_server(listener, frame_rx))?;

    let mut dec = Decoder::new(None);
    let mut enc = Encoder::new(1, 1, None);
    let mut buf = Vec::new();
    let mut rx = Vec::new();
    let mut stats = SitlStats::default();
    let mass = sc.vehicle.mass;
    let wall0 = Instant::now();
    let mut last_setpoint: Option<f64> = None;
    let mut holding = true;
    let mut command: Option<Command> = None;
    let mut last_applied = Command::hold(0.0);
    let mut next_slow = 0.0;
    let mut imu_count = 0u64;
    let send = |link: &mut UdpLink, m: &MavMessage, enc: &mut Encoder, buf: &mut Vec<u8>| {
        enc.encode(m, buf);
        let _ = link.send(buf);
    };
    while let Some(start) = sim.begin_step() {
        let t = start.t;
        let ap_us = |t: f64| BOOT_OFFSET_US + (t * 1e6).round() as u64;
        // Inbound: everything pending.
        while let Some(d) = link.poll()? {
            stats.datagrams_in += 1;
            rx.clear();
            dec.decode(d, &mut rx);
            for r in rx.drain(..) {
                match &r.message {
                    MavMessage::SET_ATTITUDE_TARGET(s) => {
                        stats.setpoints += 1;
                        last_setpoint = Some(t);
                        holding = false;
                        command = Some(command_of_setpoint(t, s.q, s.thrust, mass, o.hover_thrust));
                    }
                    MavMessage::COMMAND_LONG(c) => {
                        let result = match c.command {
                            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => MavResult::MAV_RESULT_ACCEPTED,
                            MavCmd::MAV_CMD_DO_SET_MODE if c.param2 == 4.0 && c.param3 == 3.0 => {
                                stats.hold_commands += 1;
                                holding = true;
                                last_setpoint = None;
                                command = Some(Command::hold(t));
                                MavResult::MAV_RESULT_ACCEPTED
                            }
                            _ => MavResult::MAV_RESULT_UNSUPPORTED,
                        };
                        let ack = deckland_onboard::links::command_ack(&r, c.command, result);
                        send(&mut link, &ack, &mut enc, &mut buf);
                    }
                    MavMessage::TIMESYNC(ts) if ts.tc1 == 0 => {
                        let answer = MavMessage::TIMESYNC(TIMESYNC_DATA {
                            tc1: (ap_us(t) * 1000) as i64,
                            ts1: ts.ts1,
                            target_system: r.header.system_id as u8,
                            target_component: r.header.component_id,
                        });
                        send(&mut link, &answer, &mut enc, &mut buf);
                    }
                    _ => {}
                }
            }
        }
        // PX4's offboard-loss failsafe.
        if !holding && last_setpoint.is_some_and(|ls| t - ls > OFFBOARD_LOSS_S) {
            tracing::warn!(t, "sitl: setpoints lost, holding");
            stats.failsafe_holds += 1;
            holding = true;
            command = Some(Command::hold(t));
        }
        if let Some(s) = &start.imu {
            imu_count += 1;
            // The flight log's /imu: what the simulated autopilot sent.
            recorder.trace_estimator(EstimatorEvent::Imu(*s));
            let imu = MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: ap_us(s.t),
                xacc: s.specific_force.x as f32,
                yacc: s.specific_force.y as f32,
                zacc: s.specific_force.z as f32,
                xgyro: s.gyro.x as f32,
                ygyro: s.gyro.y as f32,
                zgyro: s.gyro.z as f32,
                fields_updated: HighresImuUpdatedFlags::from_bits_truncate(0x3f),
                ..Default::default()
            });
            // Attitude first, so the IMU sample after it carries it.
            if imu_count % 2 == 1 {
                let att = AutopilotLink::attitude_message((ap_us(s.t) / 1000) as u32, &s.attitude);
                send(&mut link, &att, &mut enc, &mut buf);
            }
            send(&mut link, &imu, &mut enc, &mut buf);
            if let Some(b) = &start.baro {
                let p = MavMessage::SCALED_PRESSURE(SCALED_PRESSURE_DATA {
                    time_boot_ms: (ap_us(b.t) / 1000) as u32,
                    press_abs: isa_pressure(b.altitude) as f32,
                    ..Default::default()
                });
                send(&mut link, &p, &mut enc, &mut buf);
            }
            if t >= next_slow {
                next_slow = t + 1.0;
                let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: if holding {
                        PX4_AUTO_LOITER
                    } else {
                        PX4_OFFBOARD
                    },
                    mavtype: MavType::MAV_TYPE_QUADROTOR,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                    base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                        | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    system_status: MavState::MAV_STATE_ACTIVE,
                    mavlink_version: 3,
                });
                send(&mut link, &hb, &mut enc, &mut buf);
                let ext = MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                    vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                    landed_state: MavLandedState::MAV_LANDED_STATE_IN_AIR,
                });
                send(&mut link, &ext, &mut enc, &mut buf);
            }
            let applied = command.unwrap_or(last_applied);
            recorder.on_tick(
                &TickRecord {
                    start: &start,
                    phase: Phase::Idle,
                    estimate: None,
                    setpoint: None,
                    command: &applied,
                    events: &[],
                },
                true,
                0.0,
            );
        }
        if let Some(c) = command {
            last_applied = c;
        }
        let d = sim.end_step(command.take().as_ref());
        for f in d.frames {
            if let CameraFrame::Image(i) = f {
                let sf = StreamFrame {
                    seq: i.seq,
                    t_capture_us: ap_us(i.t_capture),
                    image: i.image,
                };
                match frame_tx.try_send(sf) {
                    Ok(()) => stats.frames_sent += 1,
                    Err(_) => stats.frames_dropped += 1,
                }
            }
        }
        // Real time: sleep until the wall clock catches up with the next IMU tick.
        if start.imu.is_some() {
            let ahead = t - wall0.elapsed().as_secs_f64();
            if ahead > 0.0 {
                std::thread::sleep(Duration::from_secs_f64(ahead));
            }
        }
    }
    let outcome = sim.ended().unwrap_or(Outcome::Timeout);
    tracing::info!(?outcome, ?stats, "sitl finished");
    let result = recorder.finish(&sim.end_state(), o.seed, FlightStats::default());
    Ok((result, stats))
}

/// Accepts one flight process at a time and streams frames to it; frames with no client are
/// dropped.
fn camera_server(listener: TcpListener, frames: mpsc::Receiver<StreamFrame>) {
    let _ = listener.set_nonblocking(true);
    let mut client: Option<TcpStream> = None;
    for f in frames.iter() {
        if client.is_none()
            && let Ok((s, peer)) = listener.accept()
        {
            let _ = s.set_nonblocking(false);
            let _ = s.set_nodelay(true);
            tracing::info!(%peer, "sitl: camera client connected");
            client = Some(s);
        }
        if let Some(s) = client.as_mut()
            && let Err(e) = write_frame(s, &f)
        {
            tracing::warn!("sitl: camera client gone: {e}");
            client = None;
        }
    }
}
