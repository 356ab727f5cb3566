//! The MAVLink links against pymavlink (an independent implementation), and fuzzed.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    COMMAND_LONG_DATA, HEARTBEAT_DATA, HIGHRES_IMU_DATA, MavCmd, MavMessage, MavModeFlag,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use deckland_flight::types::{Command as FlightCommand, CommandMode};
use deckland_onboard::links::autopilot::{AutopilotEvent, AutopilotLink, AutopilotLinkConfig};
use deckland_onboard::links::codec::{Decoder, Encoder, Received, Signing, sha256};
use deckland_onboard::links::udp::{UdpAddress, UdpLink};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The ci/ virtual environment's Python (ci/deps makes it; the README's test command runs
/// ci/deps first).
fn python() -> PathBuf {
    let p = repo().join(".venv/bin/python");
    assert!(
        p.exists(),
        "{} missing: run ci/deps (the README's test command does)",
        p.display()
    );
    p
}

fn spawn_py(script: &str, args: &[String]) -> Child {
    Command::new(python())
        .arg(repo().join("tests/py").join(script))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start the pymavlink peer")
}

/// The JSON lines a peer printed, once it exits successfully.
fn json_lines(py: &mut Child) -> Vec<serde_json::Value> {
    let out = py.stdout.take().unwrap();
    let lines = BufReader::new(out)
        .lines()
        .map_while(Result::ok)
        .map(|l| serde_json::from_str(&l).unwrap())
        .collect();
    assert!(py.wait().unwrap().success());
    lines
}

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        base_mode: MavModeFlag::empty(),
        ..Default::default()
    })
}

fn listen() -> UdpLink {
    UdpLink::open(&"udpin:127.0.0.1:0".parse::<UdpAddress>().unwrap()).unwrap()
}

/// A pymavlink autopilot streams heartbeat, attitude and 200 HIGHRES_IMU samples: each arrives
/// as an IMU sample with exactly its values; every SET_ATTITUDE_TARGET we send is decoded by
/// pymavlink exactly; heartbeats and message-interval requests arrive; TIMESYNC maps its clock.
#[test]
fn pymavlink_autopilot_interop() {
    let mut link = listen();
    let port = link.local_addr().unwrap().port();
    let n_imu = 200;
    let mut py = spawn_py(
        "mav_autopilot.py",
        &[
            format!("udpout:127.0.0.1:{port}"),
            n_imu.to_string(),
            "1.5".into(),
        ],
    );
    let t0 = Instant::now();
    let now = || t0.elapsed().as_secs_f64();
    let mut ap = AutopilotLink::new(AutopilotLinkConfig::default(), now());
    let mut dec = Decoder::new(None);
    let mut enc = Encoder::new(1, 191, None);
    let mut rx = Vec::new();
    let mut imu = Vec::new();
    let mut buf = Vec::new();
    let mut sent = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut k = 0;
    while Instant::now() < deadline && (imu.len() < n_imu || sent.len() < 50) {
        for m in ap.periodic(now()) {
            enc.encode(&m, &mut buf);
            link.send(&buf).unwrap();
        }
        if imu.len() >= n_imu && sent.len() < 50 {
            // Attitude commands at 50 Hz once the IMU stream is in.
            let c = FlightCommand {
                t: now(),
                mode: CommandMode::Attitude,
                thrust: 10.0 + k as f64 * 0.1,
                roll: 0.01 * k as f64,
                pitch: -0.005 * k as f64,
                yaw: 0.3,
            };
            k += 1;
            for m in ap.command_messages(&c) {
                enc.encode(&m, &mut buf);
                link.send(&buf).unwrap();
                sent.push(m);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        if let Some(d) = link.recv(Duration::from_millis(2)).unwrap() {
            rx.clear();
            dec.decode(d, &mut rx);
            for r in &rx {
                if let Some(AutopilotEvent::Imu(s)) = ap.on_message(now(), r) {
                    imu.push(s);
                }
            }
        }
    }
    // Keep answering for the rest of the script's listening time.
    let lines = json_lines(&mut py);

    assert_eq!(imu.len(), n_imu, "IMU samples: {:?}", dec.stats);
    for (k, s) in imu.iter().enumerate() {
        let k = k as f64;
        let f = |x: f64| x as f32 as f64;
        assert_eq!(s.specific_force.x, f(0.01 * k));
        assert_eq!(s.specific_force.y, f(-0.02 * k));
        assert_eq!(s.specific_force.z, f(-9.81 + 0.001 * k));
        assert_eq!(s.gyro.x, f(0.001 * k));
        assert_eq!(s.gyro.y, f(-0.002 * k));
        assert_eq!(s.gyro.z, f(0.003 * k));
        // The autopilot's 5 ms steps survive the time mapping.
        if k > 0.0 {
            let dt = s.t - imu[k as usize - 1].t;
            assert!((dt - 0.005).abs() < 1e-9, "dt {dt}");
        }
    }
    let yaw = imu[0].attitude.euler_angles().2;
    assert!(
        (yaw - 0.2).abs() < 1e-6,
        "attitude from ATTITUDE_QUATERNION: yaw {yaw}"
    );

    let targets: Vec<_> = lines
        .iter()
        .filter(|l| l["type"] == "SET_ATTITUDE_TARGET")
        .collect();
    assert_eq!(targets.len(), sent.len(), "every setpoint decoded");
    for (l, m) in targets.iter().zip(&sent) {
        let MavMessage::SET_ATTITUDE_TARGET(s) = m else {
            panic!()
        };
        let q: Vec<f32> = l["q"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(q, s.q.to_vec());
        assert_eq!(l["thrust"].as_f64().unwrap() as f32, s.thrust);
        assert_eq!(l["type_mask"].as_u64().unwrap(), s.type_mask.bits() as u64);
        assert_eq!(l["type_mask"].as_u64().unwrap(), 7);
        assert_eq!(l["target_system"], 1);
        assert_eq!(l["target_component"], 1);
        assert_eq!(l["time_boot_ms"].as_u64().unwrap(), s.time_boot_ms as u64);
    }
    let hb = lines
        .iter()
        .find(|l| l["type"] == "HEARTBEAT")
        .expect("heartbeat");
    assert_eq!(hb["mavtype"], 18, "MAV_TYPE_ONBOARD_CONTROLLER");
    assert_eq!(hb["comp"], 191);
    let intervals: Vec<_> = lines
        .iter()
        .filter(|l| l["type"] == "COMMAND_LONG" && l["command"] == 511)
        .map(|l| (l["param1"].as_f64().unwrap(), l["param2"].as_f64().unwrap()))
        .collect();
    assert!(intervals.contains(&(105.0, 5000.0)), "{intervals:?}");
    assert!(intervals.contains(&(31.0, 10000.0)), "{intervals:?}");
    assert!(ap.stats.timesync_answers >= 1, "{:?}", ap.stats);
    assert!(ap.state.armed);
    assert_eq!(ap.state.custom_mode, 6 << 16);
}

/// pymavlink's signing against ours: its signed commands accepted, its unsigned and wrong-key
/// ones rejected and counted, a replay of an accepted datagram rejected; our signed frames
/// accepted by pymavlink's check.
#[test]
fn pymavlink_signing_interop() {
    let mut link = listen();
    let port = link.local_addr().unwrap().port();
    let mut py = spawn_py(
        "mav_signing.py",
        &[format!("udpout:127.0.0.1:{port}"), "deck landing".into()],
    );
    let key = sha256(b"deck landing");
    let mut dec = Decoder::new(Some(Signing::new(key, 0)));
    let mut enc = Encoder::new(1, 191, Some(Signing::new(key, 3)));
    let mut accepted = Vec::new();
    let mut first_signed: Option<Vec<u8>> = None;
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut rx = Vec::new();
    let mut buf = Vec::new();
    while Instant::now() < deadline && accepted.len() < 3 {
        if let Some(d) = link.recv(Duration::from_millis(5)).unwrap() {
            let d = d.to_vec();
            rx.clear();
            dec.decode(&d, &mut rx);
            for r in &rx {
                if let MavMessage::COMMAND_LONG(c) = &r.message {
                    assert!(r.signed);
                    accepted.push(c.param1);
                    first_signed.get_or_insert(d.clone());
                }
            }
        }
    }
    assert_eq!(accepted, vec![1.0, 2.0, 5.0]);
    assert_eq!(dec.stats.unsigned_rejected, 1, "{:?}", dec.stats);
    assert_eq!(dec.stats.bad_signature, 1, "{:?}", dec.stats);
    rx.clear();
    dec.decode(&first_signed.unwrap(), &mut rx);
    assert!(rx.is_empty());
    assert_eq!(dec.stats.replayed, 1);
    for _ in 0..3 {
        enc.encode(&heartbeat(), &mut buf);
        link.send(&buf).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    let lines = json_lines(&mut py);
    let hb: Vec<_> = lines.iter().filter(|l| l["type"] == "HEARTBEAT").collect();
    assert_eq!(hb.len(), 3, "{lines:?}");
    assert!(hb.iter().all(|l| l["signed"] == true));
}

/// 10⁵ random, truncated and corrupted datagrams through both decoders (plain and signing): no
/// panic, and a valid frame right after garbage is decoded from its own datagram.
#[test]
fn fuzzed_datagrams_never_panic_and_never_hold_back_a_valid_frame() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let key = sha256(b"k");
    let mut plain_enc = Encoder::new(1, 1, None);
    let mut signed_enc = Encoder::new(255, 190, Some(Signing::new(key, 1)));
    let mut decoders = [Decoder::new(None), Decoder::new(Some(Signing::new(key, 0)))];
    let mut valid = Vec::new();
    let mut signed_valid = Vec::new();
    let imu = MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
        time_usec: 7,
        ..Default::default()
    });
    let mut rx: Vec<Received> = Vec::new();
    let mut frame = Vec::new();
    for i in 0..100_000u32 {
        plain_enc.encode(&imu, &mut valid);
        signed_enc.encode(&imu, &mut signed_valid);
        let base = if (i / 4) % 2 == 0 {
            &valid
        } else {
            &signed_valid
        };
        frame.clear();
        match i % 4 {
            0 => {
                let n = rng.random_range(0..300);
                frame.extend((0..n).map(|_| rng.random::<u8>()));
            }
            1 => frame.extend_from_slice(&base[..rng.random_range(0..base.len())]),
            2 => {
                frame.extend_from_slice(base);
                for _ in 0..rng.random_range(1..4) {
                    let j = rng.random_range(0..frame.len());
                    frame[j] ^= 1 << rng.random_range(0..8);
                }
            }
            _ => {
                // Magic bytes and plausible headers with junk.
                frame.push(0xfd);
                frame.extend((0..rng.random_range(0..40)).map(|_| rng.random::<u8>()));
            }
        }
        for d in &mut decoders {
            rx.clear();
            d.decode(&frame, &mut rx);
            // Whatever garbage came before, the next valid datagram decodes at once.
            if i % 1000 == 0 {
                rx.clear();
                d.decode(
                    if d.signing.is_some() {
                        &signed_valid
                    } else {
                        &valid
                    },
                    &mut rx,
                );
                assert_eq!(rx.len(), 1, "valid frame after garbage (datagram {i})");
            }
        }
    }
    for d in &decoders {
        println!("{:?}", d.stats);
        assert!(d.stats.datagrams >= 100_000);
    }
    // Flipped signature bits (outside the CRC) are caught by the signing decoder.
    assert!(decoders[1].stats.bad_signature > 0);
}

/// Over loopback UDP: a burst of garbage datagrams, then a valid command: it is handled within
/// 10 ms of being sent.
#[test]
fn a_valid_frame_after_a_garbage_burst_is_handled_within_10_ms() {
    let mut link = listen();
    let port = link.local_addr().unwrap().port();
    let sender = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut enc = Encoder::new(255, 190, None);
    let mut valid = Vec::new();
    enc.encode(
        &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_USER_1,
            param1: 42.0,
            ..Default::default()
        }),
        &mut valid,
    );
    let to = ("127.0.0.1", port);
    let mut worst = Duration::ZERO;
    let mut dec = Decoder::new(None);
    let mut rx = Vec::new();
    for round in 0..20 {
        for _ in 0..200 {
            let n = rng.random_range(1..280);
            let g: Vec<u8> = (0..n).map(|_| rng.random()).collect();
            sender.send_to(&g, to).unwrap();
        }
        sender.send_to(&valid[..3], to).unwrap(); // a fragment just before
        let sent_at = Instant::now();
        sender.send_to(&valid, to).unwrap();
        let mut found = false;
        while !found {
            let d = link
                .recv(Duration::from_secs(1))
                .unwrap()
                .unwrap_or_else(|| panic!("round {round}: valid frame never arrived"));
            rx.clear();
            dec.decode(d, &mut rx);
            found = rx.iter().any(|r| {
                matches!(&r.message,
                MavMessage::COMMAND_LONG(c) if c.param1 == 42.0)
            });
        }
        worst = worst.max(sent_at.elapsed());
    }
    println!("worst send-to-handled after 200 garbage datagrams: {worst:?}");
    assert!(worst < Duration::from_millis(10), "{worst:?}");
}

/// A pymavlink ground station, signed: enables autonomy, resets, aborts, gets every
/// COMMAND_ACK (unsupported commands answered so, also those with ids outside the common dialect,
/// which the `mavlink` crate cannot parse, each answered with its own id), and reads LANDING_TARGET, the estimate array,
/// phase STATUSTEXTs and heartbeats.
#[test]
fn pymavlink_ground_station_interop() {
    use deckland_flight::phases::Phase;
    use deckland_flight::types::{DeckEstimate, OperatorCommand};
    use deckland_onboard::links::gcs::GcsLink;
    use nalgebra::{SMatrix, SVector};

    let mut link = listen();
    let port = link.local_addr().unwrap().port();
    let mut py = spawn_py(
        "mav_gcs.py",
        &[format!("udpout:127.0.0.1:{port}"), "ground".into()],
    );
    let key = sha256(b"ground");
    let mut dec = Decoder::new(Some(Signing::new(key, 0)));
    let mut enc = Encoder::new(1, 191, Some(Signing::new(key, 5)));
    let t0 = Instant::now();
    let mut gcs = GcsLink::new(1, 191, 0.0);
    let mut ops = Vec::new();
    let mut rx = Vec::new();
    let mut buf = Vec::new();
    let mut x = SVector::<f64, 12>::zeros();
    x[2] = 1.25;
    let mut next_tel = 0.0;
    let mut phase = Phase::Tracking;
    while t0.elapsed() < Duration::from_secs(15) {
        if let Some(d) = link.recv(Duration::from_millis(5)).unwrap() {
            rx.clear();
            dec.decode(d, &mut rx);
            for r in &rx {
                let (op, ack) = gcs.on_message(r);
                if let Some(op) = op {
                    ops.push(op);
                    if op == OperatorCommand::EnableAutonomy {
                        phase = Phase::Approach;
                    }
                }
                if let Some(a) = ack {
                    enc.encode(&a, &mut buf);
                    link.send(&buf).unwrap();
                }
            }
            for c in dec.take_unknown_commands() {
                if let Some(result) = gcs.on_unknown_command(&c) {
                    enc.encode_command_ack(&c, result, &mut buf);
                    link.send(&buf).unwrap();
                }
            }
        }
        let now = t0.elapsed().as_secs_f64();
        if now >= next_tel && link.peer().is_some() {
            next_tel = now + 0.02;
            let e = DeckEstimate {
                t: now,
                x,
                p: SMatrix::<f64, 12, 12>::identity() * 1e-4,
            };
            for m in gcs.telemetry(now, Some(&e), phase, None) {
                enc.encode(&m, &mut buf);
                link.send(&buf).unwrap();
            }
        }
        if ops.len() == 4 && py.try_wait().unwrap().is_some() {
            break;
        }
    }
    let lines = json_lines(&mut py);
    assert_eq!(
        ops,
        vec![
            OperatorCommand::EnableAutonomy,
            OperatorCommand::ResetEstimator,
            OperatorCommand::Abort,
            OperatorCommand::DisableAutonomy
        ]
    );
    let acks: Vec<_> = lines.iter().filter_map(|l| l.get("ack")).collect();
    assert_eq!(acks.len(), 8, "{lines:?}");
    let answered: Vec<(u64, u64)> = acks
        .iter()
        .map(|a| (a[0].as_u64().unwrap_or(99), a[1].as_u64().unwrap_or(99)))
        .collect();
    assert_eq!(
        answered,
        vec![
            (31010, 0),
            (31011, 0),
            (31012, 0),
            (21, 3),
            (31010, 0),
            (42000, 3),
            (0, 3),
            (65535, 3)
        ],
        "accepted, …, unsupported; ids outside the dialect answered unsupported with their id"
    );
    let summary = lines.last().unwrap();
    for t in [
        "LANDING_TARGET",
        "DEBUG_FLOAT_ARRAY",
        "STATUSTEXT",
        "HEARTBEAT",
    ] {
        assert!(
            summary["seen"][t].as_u64().unwrap_or(0) > 0,
            "{t}: {summary}"
        );
    }
    let lt = &summary["last"]["lt"];
    assert_eq!(lt[2].as_f64().unwrap(), 1.25);
    assert_eq!(lt[3], 12, "MAV_FRAME_BODY_FRD");
    assert_eq!(summary["last"]["est"][0], "deck_est");
    let texts: Vec<_> = summary["texts"].as_array().unwrap().iter().collect();
    assert!(
        texts
            .iter()
            .any(|t| t.as_str().unwrap().contains("tracking -> approach"))
    );
    assert_eq!(dec.stats.unsigned_rejected, 0);
}

/// Both receive paths up to the protocol components: 10⁵ random messages of the kinds they
/// handle, with random field bits (NaN, infinities, huge values, wrong targets), through the
/// autopilot and ground-station components: no panic, and every IMU sample they pass on is
/// finite.
#[test]
fn fuzzed_messages_through_the_protocol_components() {
    use deckland_flight::phases::Phase;
    use deckland_onboard::links::gcs::GcsLink;
    use mavlink::dialects::common::{ATTITUDE_QUATERNION_DATA, TIMESYNC_DATA};
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut ap = AutopilotLink::new(AutopilotLinkConfig::default(), 0.0);
    let mut gcs = GcsLink::new(1, 191, 0.0);
    let mut enc = Encoder::new(1, 1, None);
    let mut dec = Decoder::new(None);
    let (mut buf, mut rx) = (Vec::new(), Vec::new());
    let mut passed = 0;
    for i in 0..100_000u32 {
        let f = |rng: &mut ChaCha8Rng| f32::from_bits(rng.random());
        let msg = match i % 5 {
            0 => MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: rng.random(),
                xacc: f(&mut rng),
                yacc: f(&mut rng),
                zacc: f(&mut rng),
                xgyro: f(&mut rng),
                ygyro: f(&mut rng),
                zgyro: f(&mut rng),
                ..Default::default()
            }),
            1 => MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                q1: f(&mut rng),
                q2: f(&mut rng),
                q3: f(&mut rng),
                q4: f(&mut rng),
                ..Default::default()
            }),
            2 => MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: rng.random(),
                ts1: rng.random(),
                ..Default::default()
            }),
            3 => MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                command: MavCmd::MAV_CMD_USER_1,
                param1: f(&mut rng),
                target_system: rng.random(),
                target_component: rng.random(),
                ..Default::default()
            }),
            _ => heartbeat(),
        };
        // Through the wire, so the decoder sees what a peer could send.
        enc.system_id = if rng.random_bool(0.9) {
            1
        } else {
            rng.random::<u8>() as u32
        };
        enc.encode(&msg, &mut buf);
        rx.clear();
        dec.decode(&buf, &mut rx);
        let now = i as f64 * 0.001;
        for r in &rx {
            if let Some(AutopilotEvent::Imu(s)) = ap.on_message(now, r) {
                assert!(s.is_finite(), "{s:?}");
                passed += 1;
            }
            let _ = gcs.on_message(r);
        }
        if i % 100 == 0 {
            let _ = ap.periodic(now);
            let _ = gcs.telemetry(now, None, Phase::Idle, None);
        }
    }
    println!("{passed} IMU samples passed on; {:?}", ap.stats);
    assert!(ap.stats.non_finite > 0);
}

/// Over a serial port (a pseudo-terminal pair): an IMU stream written in chunks of random size
/// arrives whole through the stream decoder, and our setpoints reach the other end.
#[test]
fn serial_link_carries_the_imu_stream_and_setpoints() {
    use deckland_onboard::links::codec::StreamDecoder;
    use deckland_onboard::links::serial::SerialLink;
    use std::io::Write;
    let (mut master, slave) = serialport::TTYPort::pair().expect("pseudo-terminal pair");
    let mut link = SerialLink::from_port(slave);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut enc = Encoder::new(1, 1, None);
    let (mut stream, mut buf) = (Vec::new(), Vec::new());
    let q = nalgebra::UnitQuaternion::identity();
    enc.encode(&AutopilotLink::attitude_message(0, &q), &mut buf);
    stream.extend_from_slice(&buf);
    for k in 0..200u64 {
        enc.encode(
            &MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: 1_000 + 5_000 * k,
                xacc: k as f32,
                ..Default::default()
            }),
            &mut buf,
        );
        stream.extend_from_slice(&buf);
    }
    let writer = std::thread::spawn(move || {
        let mut at = 0;
        while at < stream.len() {
            let n = rng.random_range(1..100).min(stream.len() - at);
            master.write_all(&stream[at..at + n]).unwrap();
            at += n;
            if rng.random_bool(0.2) {
                std::thread::sleep(Duration::from_micros(300));
            }
        }
        master
    });
    let mut dec = StreamDecoder::new(None);
    let mut ap = AutopilotLink::new(AutopilotLinkConfig::default(), 0.0);
    let (mut rx, mut imu) = (Vec::new(), Vec::new());
    let end = Instant::now() + Duration::from_secs(10);
    while imu.len() < 200 && Instant::now() < end {
        if let Some(chunk) = link.recv(Duration::from_millis(20)).unwrap() {
            rx.clear();
            dec.push(chunk, &mut rx);
            for r in &rx {
                if let Some(AutopilotEvent::Imu(s)) = ap.on_message(0.0, r) {
                    imu.push(s);
                }
            }
        }
    }
    let mut master = writer.join().unwrap();
    assert_eq!(imu.len(), 200, "{:?}", dec.decoder.stats);
    assert!(
        imu.iter()
            .enumerate()
            .all(|(k, s)| s.specific_force.x == k as f64)
    );

    // Setpoints back to the autopilot side.
    let c = FlightCommand {
        t: 1.0,
        mode: CommandMode::Attitude,
        thrust: 12.0,
        roll: 0.05,
        pitch: 0.0,
        yaw: 0.0,
    };
    for _ in 0..10 {
        for m in ap.command_messages(&c) {
            enc.encode(&m, &mut buf);
            link.send(&buf).unwrap();
        }
    }
    let mut back = StreamDecoder::new(None);
    let mut got = Vec::new();
    let mut b = [0u8; 512];
    let end = Instant::now() + Duration::from_secs(5);
    serialport::SerialPort::set_timeout(&mut master, Duration::from_millis(50)).unwrap();
    while got.len() < 10 && Instant::now() < end {
        use std::io::Read;
        if let Ok(n) = master.read(&mut b) {
            back.push(&b[..n], &mut got);
        }
    }
    assert_eq!(got.len(), 10);
    assert!(
        got.iter()
            .all(|r| matches!(r.message, MavMessage::SET_ATTITUDE_TARGET(_)))
    );
}

/// Why: the README promises that a captured signed command is refused, and a capture made
/// during one flight must not be accepted by the next one (issue 16, item 1: the sending side's
/// marks overwrote the receiving side's in the shared `.clock` file, so a restarted `fly`
/// acknowledged a recorded ABORT). What: pymavlink's signed commands are accepted by the
/// ground-station link as `fly` builds it (`Signing::persistent_pair` on one clock file) while
/// its sender signs heartbeats; after a restart from the same file the captured datagram is
/// refused as a replay, and a new signed command is accepted.
#[test]
fn a_signed_command_captured_before_a_restart_is_refused_after_it() {
    let dir = std::env::temp_dir().join(format!("deckland-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let clock = dir.join("gcs.clock");
    let _ = std::fs::remove_file(&clock);
    let key = sha256(b"deck landing");
    let start = || {
        let (send, receive) = Signing::persistent_pair(key, &clock);
        (
            Encoder::new(1, 191, Some(send)),
            Decoder::new(Some(receive)),
        )
    };
    let mut link = listen();
    let port = link.local_addr().unwrap().port();
    let mut py = spawn_py(
        "mav_signing.py",
        &[format!("udpout:127.0.0.1:{port}"), "deck landing".into()],
    );
    let (mut enc, mut dec) = start();
    let (mut rx, mut buf) = (Vec::new(), Vec::new());
    let mut captured: Vec<Vec<u8>> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline && captured.len() < 3 {
        if let Some(d) = link.recv(Duration::from_millis(5)).unwrap() {
            let d = d.to_vec();
            rx.clear();
            dec.decode(&d, &mut rx);
            if rx
                .iter()
                .any(|r| matches!(r.message, MavMessage::COMMAND_LONG(_)))
            {
                captured.push(d);
            }
            // The flight side keeps talking: its sender signs (and persists) too.
            enc.encode(&heartbeat(), &mut buf);
            link.send(&buf).unwrap();
        }
    }
    assert_eq!(captured.len(), 3, "three signed commands accepted");
    let _ = json_lines(&mut py);
    drop((enc, dec));

    // `fly` restarts with the same key: its sender speaks first, then the captures arrive.
    let (mut enc, mut dec) = start();
    enc.encode(&heartbeat(), &mut buf);
    for d in &captured {
        rx.clear();
        dec.decode(d, &mut rx);
        assert!(
            rx.is_empty(),
            "a captured command accepted after the restart"
        );
    }
    assert_eq!(dec.stats.replayed, 3, "{:?}", dec.stats);
    // The ground station's next command is newer than any captured: accepted.
    let mut gcs = Encoder::new(255, 190, Some(Signing::new(key, 7)));
    gcs.encode(&heartbeat(), &mut buf);
    rx.clear();
    dec.decode(&buf, &mut rx);
    assert_eq!(rx.len(), 1, "{:?}", dec.stats);
}
