//! MAVLink link figures (plain harness, one run): `deckland fly` (camera off) against a
//! synthetic autopilot streaming HIGHRES_IMU at 200 Hz, ATTITUDE_QUATERNION at 100 Hz and a
//! heartbeat at 1 Hz, and a ground station that keeps the 20 Hz telemetry flowing, for 20 s:
//! - receive-to-handled latency of HIGHRES_IMU (datagram read to sample sent on), p50/p99, from
//!   the process's own report;
//! - CPU used: the whole process, and its link threads (`autopilot-rx`, `gcs-rx`) from
//!   `/proc/PID/task/*/stat`, as % of one core. The bridges themselves run on the actor thread,
//!   with the flight stack.

use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use deckland_onboard::links::autopilot::AutopilotLink;
use deckland_onboard::links::codec::Encoder;
use mavlink::dialects::common::{
    HEARTBEAT_DATA, HIGHRES_IMU_DATA, MavAutopilot, MavMessage, MavModeFlag, MavState, MavType,
};
use nalgebra::UnitQuaternion;

const SECONDS: f64 = 20.0;

/// utime + stime of a /proc stat line, clock ticks.
fn cpu_ticks(stat: &str) -> u64 {
    let after = &stat[stat.rfind(')').map_or(0, |i| i + 2)..];
    let f: Vec<&str> = after.split_whitespace().collect();
    f.get(11).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0)
        + f.get(12).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0)
}

fn thread_ticks(pid: u32) -> Vec<(String, u64)> {
    let mut out = Vec::new();
    if let Ok(dir) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for t in dir.flatten() {
            let stat = std::fs::read_to_string(t.path().join("stat")).unwrap_or_default();
            let name = stat
                .split_once('(')
                .and_then(|(_, r)| r.split_once(')'))
                .map_or(String::new(), |(n, _)| n.to_string());
            out.push((name, cpu_ticks(&stat)));
        }
    }
    out
}

fn main() {
    let ap = UdpSocket::bind("127.0.0.1:0").unwrap();
    let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
    let gcs_port = {
        let p = UdpSocket::bind("127.0.0.1:0").unwrap();
        p.local_addr().unwrap().port()
    };
    let child = Command::new(env!("CARGO_BIN_EXE_deckland"))
        .args([
            "fly",
            "--autopilot",
            &format!("udpout:{}", ap.local_addr().unwrap()),
            "--gcs",
            &format!("udpin:127.0.0.1:{gcs_port}"),
            "--camera",
            "none",
            "--duration",
            &format!("{}", SECONDS + 2.0),
        ])
        .env("RUST_LOG", "error")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start deckland fly");
    let pid = child.id();
    // Wait for the first datagram from fly (its heartbeat) to learn its address.
    ap.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut buf = [0u8; 2048];
    let (_, fly_addr) = ap.recv_from(&mut buf).expect("fly's first datagram");
    ap.set_nonblocking(true).unwrap();
    let mut enc = Encoder::new(1, 1, None);
    let mut genc = Encoder::new(255, 190, None);
    let mut out = Vec::new();
    let q = UnitQuaternion::identity();
    let t0 = Instant::now();
    let start_ticks = thread_ticks(pid);
    let mut k: u64 = 0;
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 6 << 16,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    while t0.elapsed().as_secs_f64() < SECONDS {
        let t = k as f64 * 0.005;
        if k.is_multiple_of(2) {
            enc.encode(
                &AutopilotLink::attitude_message((t * 1e3) as u32, &q),
                &mut out,
            );
            let _ = ap.send_to(&out, fly_addr);
        }
        enc.encode(
            &MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: (t * 1e6) as u64,
                zacc: -9.81,
                ..Default::default()
            }),
            &mut out,
        );
        let _ = ap.send_to(&out, fly_addr);
        if k.is_multiple_of(200) {
            enc.encode(&hb, &mut out);
            let _ = ap.send_to(&out, fly_addr);
            genc.encode(&hb, &mut out);
            let _ = gcs.send_to(&out, ("127.0.0.1", gcs_port));
        }
        while ap.recv_from(&mut buf).is_ok() {}
        k += 1;
        let due = t0 + Duration::from_secs_f64(k as f64 * 0.005);
        if let Some(d) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    let end_ticks = thread_ticks(pid);
    let hz = 100.0; // USER_HZ
    let mut total = 0.0;
    let mut links = 0.0;
    for (name, t1) in &end_ticks {
        let t0 = start_ticks
            .iter()
            .find(|(n, _)| n == name)
            .map_or(0, |(_, t)| *t);
        let s = (t1.saturating_sub(t0)) as f64 / hz;
        total += s;
        if name == "autopilot-rx" || name == "gcs-rx" {
            links += s;
        }
    }
    let o = child.wait_with_output().unwrap();
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).expect("fly report (JSON)");
    let p50 = report["imu_latency_p50_s"].as_f64().unwrap_or(f64::NAN);
    let p99 = report["imu_latency_p99_s"].as_f64().unwrap_or(f64::NAN);
    println!(
        "links: {k} HIGHRES_IMU at 200 Hz over {wall:.1} s; {} handled; receive-to-handled p50 \
         {:.1} µs, p99 {:.1} µs",
        report["autopilot"]["imu"],
        p50 * 1e6,
        p99 * 1e6
    );
    println!(
        "CPU: fly process {:.1} % of one core (flight stack included, camera off); link \
         receive threads {:.1} %",
        100.0 * total / wall,
        100.0 * links / wall
    );
}
