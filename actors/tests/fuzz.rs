//! The fuzz harness of the inputs that come from outside, run for a fixed budget in every test
//! run: each target replays its corpus (`tests/corpus/<target>/`, in the repository: seeds and
//! every input that ever failed) and then `CASES` proptest mutations of it. The claim of each:
//! nothing panics, and what is rejected is counted or answered with an error, never lost
//! silently. `DECKLAND_WRITE_CORPUS=1` (re)writes the seed files from the code.
//!
//! Targets: MAVLink datagrams through both decoders (plain and signing) and the serial stream
//! decoder, then the autopilot and ground-station components; the camera frame stream; flight
//! logs through `replay`'s MCAP reader; scenario files through the configuration loader. The
//! FMU's setters and state calls are `fmu/tests/fuzz.rs`.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
#[path = "../../tests/support/fuzz_runner.rs"]
mod fuzz_runner;

use deckland_onboard::links::autopilot::{AutopilotLink, AutopilotLinkConfig};
use deckland_onboard::links::codec::{Decoder, Encoder, Signing, StreamDecoder, sha256};
use deckland_onboard::links::gcs::GcsLink;
use mavlink::dialects::common::*;

/// Mutations per target and test run (the fixed budget), from a fixed seed so that a run is
/// repeatable; `DECKLAND_FUZZ_SEED=N` explores from another (a failure found there belongs in
/// the corpus).
const CASES: u32 = 2048;

fn corpus_dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/corpus")
        .join(target)
}

/// The corpus of `target`: the committed files, after (re)writing `seeds` when asked to.
fn corpus(target: &str, seeds: impl FnOnce() -> Vec<(String, Vec<u8>)>) -> Vec<Vec<u8>> {
    let dir = corpus_dir(target);
    if std::env::var_os("DECKLAND_WRITE_CORPUS").is_some() {
        std::fs::create_dir_all(&dir).unwrap();
        for (name, bytes) in seeds() {
            std::fs::write(dir.join(name), bytes).unwrap();
        }
    }
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e} (DECKLAND_WRITE_CORPUS=1 writes it)", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    let inputs: Vec<Vec<u8>> = files.iter().map(|p| std::fs::read(p).unwrap()).collect();
    assert!(!inputs.is_empty(), "{}: empty corpus", dir.display());
    inputs
}

/// A corpus input mutated: bytes flipped, cut, spliced with another or with random bytes.
fn mutated(corpus: Vec<Vec<u8>>) -> impl Strategy<Value = Vec<u8>> {
    let n = corpus.len();
    (
        0..n,
        0..n,
        prop::collection::vec((any::<u32>(), any::<u8>()), 0..8),
        any::<u32>(),
        prop::collection::vec(any::<u8>(), 0..64),
        0..4u8,
    )
        .prop_map(move |(a, b, flips, cut, noise, how)| {
            let mut v = corpus[a].clone();
            for (at, x) in flips {
                if !v.is_empty() {
                    let i = at as usize % v.len();
                    v[i] ^= x;
                }
            }
            match how {
                0 => v.truncate(cut as usize % (v.len() + 1)),
                1 => v.extend_from_slice(&corpus[b]),
                2 => {
                    let i = cut as usize % (v.len() + 1);
                    v.splice(i..i, noise);
                }
                _ => {}
            }
            v
        })
}

/// Runs `check` on every corpus input, then on `CASES` mutations.
fn fuzz(target: &str, seeds: impl FnOnce() -> Vec<(String, Vec<u8>)>, check: impl Fn(&[u8])) {
    let corpus = corpus(target, seeds);
    for input in &corpus {
        check(input);
    }
    let mut runner = fuzz_runner::seeded_runner(CASES);
    runner
        .run(&mutated(corpus), |input| {
            check(&input);
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{target}: {e}"));
}

fn datagram(enc: &mut Encoder, m: &MavMessage) -> Vec<u8> {
    let mut buf = Vec::new();
    enc.encode(m, &mut buf);
    buf
}

fn mavlink_seeds() -> Vec<(String, Vec<u8>)> {
    let key = sha256(b"fuzz");
    let mut plain = Encoder::new(1, 1, None);
    let mut signed = Encoder::new(255, 190, Some(Signing::new(key, 3)));
    let imu = MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
        time_usec: 5_000_000,
        zacc: -9.81,
        ..Default::default()
    });
    let att = MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
        q1: 1.0,
        ..Default::default()
    });
    let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 191,
        command: MavCmd::MAV_CMD_USER_1,
        param1: 1.0,
        ..Default::default()
    });
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    let ts = MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 5,
        ts1: 1_000_000_000,
        ..Default::default()
    });
    let mut two = datagram(&mut plain, &imu);
    two.extend(datagram(&mut plain, &att));
    // A COMMAND_LONG of id 42000, outside the common dialect: the stand-in id replaced in the
    // payload (bytes 28..30 after the 10-byte header) and the checksum recomputed.
    let mut unknown = datagram(&mut Encoder::new(255, 190, None), &cmd);
    let len = unknown[1] as usize;
    unknown[10 + 28..10 + 30].copy_from_slice(&42000u16.to_le_bytes());
    let crc = mavlink::calculate_crc(
        &unknown[1..10 + len],
        <MavMessage as mavlink::Message>::extra_crc(76),
    );
    unknown[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
    vec![
        ("unknown-command.bin".into(), unknown),
        ("heartbeat.bin".into(), datagram(&mut plain, &hb)),
        ("imu-attitude.bin".into(), two),
        ("timesync.bin".into(), datagram(&mut plain, &ts)),
        ("signed-command.bin".into(), datagram(&mut signed, &cmd)),
        ("signed-heartbeat.bin".into(), datagram(&mut signed, &hb)),
    ]
}

/// Why: every byte of the autopilot and ground-station links comes from outside. What: corpus
/// datagrams and their mutations through the plain, signing and serial decoders and on into
/// the autopilot and ground-station components: no panic, each datagram counted by both
/// datagram decoders and no byte counted twice by the serial one, and every IMU sample passed on
/// finite.
#[test]
fn mavlink_datagrams_and_the_protocol_components() {
    let key = sha256(b"fuzz");
    fuzz("mavlink", mavlink_seeds, |d| {
        let mut plain = Decoder::new(None);
        let mut signing = Decoder::new(Some(Signing::new(key, 0)));
        let mut serial = StreamDecoder::new(None);
        let mut out = Vec::new();
        plain.decode(d, &mut out);
        signing.decode(d, &mut out);
        serial.push(d, &mut out);
        assert_eq!(plain.stats.datagrams, 1);
        assert_eq!(signing.stats.datagrams, 1);
        assert!(serial.decoder.stats.bytes + serial.skipped <= d.len() as u64);
        let mut ap = AutopilotLink::new(AutopilotLinkConfig::default(), 0.0);
        let mut gcs = GcsLink::new(1, 191, 0.0);
        for r in &out {
            if let Some(deckland_onboard::links::autopilot::AutopilotEvent::Imu(s)) =
                ap.on_message(1.0, r)
            {
                assert!(s.t.is_finite() && s.specific_force.iter().all(|v| v.is_finite()));
            }
            let _ = gcs.on_message(r);
        }
        // An unknown command's answer is a whole frame with a valid checksum, carrying its id.
        let mut enc = Encoder::new(1, 191, None);
        let mut ack = Vec::new();
        for c in plain.take_unknown_commands() {
            if let Some(result) = gcs.on_unknown_command(&c) {
                enc.encode_command_ack(&c, result, &mut ack);
                let mut check = Decoder::new(None);
                check.decode(&ack, &mut out);
                let s = check.stats;
                assert_eq!((s.bad_crc, s.v1_frames), (0, 0));
                assert_eq!(u16::from_le_bytes([ack[10], ack[11]]), c.command);
            }
        }
    });
}

fn frame_seeds() -> Vec<(String, Vec<u8>)> {
    use deckland_flight::vision::Image;
    use deckland_onboard::links::frames::{StreamFrame, write_frame};
    let mut bytes = Vec::new();
    for seq in 0..2 {
        let f = StreamFrame {
            seq,
            t_capture_us: 1_000_000 + seq * 33_000,
            image: std::sync::Arc::new(Image::filled(8, 4, 10 + seq as u8)),
        };
        write_frame(&mut bytes, &f).unwrap();
    }
    vec![("two-frames.bin".into(), bytes)]
}

/// Why: the camera frame stream comes from another process over TCP. What: corpus streams and
/// their mutations read frame by frame: no panic, and every frame read is whole (its pixels
/// match its size); a stream whose first header is not `DKLF` is an error, not a frame.
#[test]
fn the_camera_frame_stream() {
    fuzz("frames", frame_seeds, |d| {
        if d.len() >= 32 && &d[..4] != deckland_onboard::links::frames::MAGIC {
            let first = deckland_onboard::links::frames::read_frame(&mut std::io::Cursor::new(d));
            assert!(first.is_err(), "a bad magic read as a frame");
        }
        let mut r = std::io::Cursor::new(d);
        for _ in 0..16 {
            match deckland_onboard::links::frames::read_frame(&mut r) {
                Ok(Some(f)) => assert!(f.image.is_consistent()),
                Ok(None) | Err(_) => break,
            }
        }
    });
}

fn log_seeds() -> Vec<(String, Vec<u8>)> {
    use deckland_onboard::flightlog::{FlightLog, LogHeader};
    use deckland_world::runner::{RunOptions, run};
    let mut sc = deckland::config::load_scenario("paper-stationary").unwrap();
    sc.sim.duration = 0.6;
    let r = run(
        &sc,
        RunOptions {
            seed: 1,
            record: true,
            keep_commands: false,
        },
    )
    .unwrap();
    let p = std::env::temp_dir().join(format!("deckland-fuzz-seed-{}.mcap", std::process::id()));
    deckland_onboard::flightlog::write(
        &p,
        &FlightLog {
            header: LogHeader {
                program: "sim",
                scenario: sc.name.clone(),
                seed: Some(1),
                runner: "lockstep".into(),
                flight: Some(sc.flight_config()),
            },
            series: &r
                .series
                .iter()
                .map(deckland::sim::world_row)
                .collect::<Vec<_>>(),
            trace: &r.trace,
            phase_events: &r.summary.phase_events,
            supervision: &[],
            faults: &[],
            summary: serde_json::to_value(&r.summary).ok(),
        },
    )
    .unwrap();
    vec![("short-flight.mcap".into(), std::fs::read(&p).unwrap())]
}

/// Why: `replay` reads logs users bring from anywhere (and files that are not logs). What: a
/// short flight's log and its mutations through the MCAP reader: no panic; a log read is one
/// whose ticks all parsed.
#[test]
fn flight_logs_through_the_replay_reader() {
    let p = std::env::temp_dir().join(format!("deckland-fuzz-log-{}.mcap", std::process::id()));
    fuzz("mcap", log_seeds, |d| {
        std::fs::write(&p, d).unwrap();
        if let Ok(log) = deckland_onboard::flightlog::read(&p) {
            assert!(log.trace.ticks.len() <= log.trace.guidance.len() + 1);
        }
    });
}

fn config_seeds() -> Vec<(String, Vec<u8>)> {
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
    ["paper-base.toml", "full-scale-base.toml"]
        .iter()
        .map(|f| (f.to_string(), std::fs::read(base.join(f)).unwrap()))
        .chain([(
            "override.toml".to_string(),
            b"base = \"paper-moving\"\n[sim]\nduration = 20.0\n[wind]\nmean = [2.0, 0.0, 0.0]\n"
                .to_vec(),
        )])
        .collect()
}

/// Why: scenario files are written by hand. What: the base configurations and an override, and
/// their mutations, through the loader: no panic; a refusal names the file.
#[test]
fn scenario_files_through_the_configuration_loader() {
    let p = std::env::temp_dir().join(format!("deckland-fuzz-{}.toml", std::process::id()));
    fuzz("config", config_seeds, |d| {
        std::fs::write(&p, d).unwrap();
        if let Err(e) = deckland::config::load(p.to_str().unwrap()) {
            let e = e.to_string();
            assert!(e.contains("deckland-fuzz") || e.contains("built-in"), "{e}");
        }
    });
}
