//! The flight log's round trips: each channel's message back to what was logged.

use std::path::Path;

use arrayvec::ArrayVec;
use deckland_flight::phases::{Decision, Phase, PhaseEvent};
use deckland_flight::trace::GuidanceEvent;
use deckland_flight::types::{AutopilotStatus, BaroSample, Detection, Frame};
use serde_json::{Value, json};

use super::*;

/// Why: replay re-runs the estimator on the logged detections, and the size gate reads each
/// detection's size, so a size lost in the log would replay differently. What: a frame's
/// detections (bearings, rates, sizes, and their absence) come back from the log's JSON
/// exactly, and a detection logged before sizes were logged reads back with none.
#[test]
fn a_frame_round_trips_through_its_log_message() {
    let mut f = Frame {
        t_capture: 1.25,
        seq: 7,
        detections: ArrayVec::new(),
        rate_interval: Some(0.02),
    };
    f.detections.push(Detection {
        azimuth: 0.1,
        depression: -0.2,
        rate: Some([0.01, -0.02]),
        size_rad: Some(0.004),
    });
    f.detections.push(Detection {
        azimuth: -0.3,
        depression: 0.05,
        rate: None,
        size_rad: None,
    });
    let v = encode(&messages::Detections::new(3, &f)).unwrap();
    let back = |v: &Value| {
        decode::<messages::Detections>(v.clone())
            .unwrap()
            .frame()
            .unwrap()
    };
    assert_eq!(back(&v), f);
    let mut old = v.clone();
    old["detections"][0].as_object_mut().unwrap().remove("size");
    assert_eq!(back(&old).detections[0].size_rad, None);
}

/// Why: replay feeds the logged barometer samples to the deck-motion forecast again, so a
/// sample lost in the log would replay a different forecast. What: an autopilot status with
/// a sample comes back exactly, one without has no `baro` key (a log written before the
/// barometer reads back the same), and the schema lists `baro` without requiring it.
#[test]
fn an_autopilot_status_round_trips_with_its_barometer_sample() {
    for baro in [
        None,
        Some(BaroSample {
            t: 12.5,
            altitude: 17.25,
        }),
    ] {
        let g = GuidanceEvent::Autopilot(AutopilotStatus {
            t: 12.5,
            landed: false,
            baro,
        });
        let v = encode(&messages::GuidanceInput::new(4, &g)).unwrap();
        assert_eq!(v.get("baro").is_some(), baro.is_some(), "{v}");
        let back = decode::<messages::GuidanceInput>(v)
            .unwrap()
            .event()
            .unwrap();
        assert_eq!(back, g);
    }
    let schema = schema("deckland.GuidanceInput").unwrap();
    assert!(schema["properties"]["baro"].is_object(), "{schema}");
    let required = schema["required"].as_array().unwrap();
    assert!(!required.iter().any(|k| k == "baro"), "{schema}");
}

/// Why (issue 14): every decision goes to `/phase` with its reason, and a wave-off on a
/// contact check could not be told apart (miss, tilt or speed) without the numbers it saw.
/// What: a phase change with a decision's numbers is logged with them (non-finite bounds by
/// name), one without has no `detail`, and each detail's fields are those its schema lists.
#[test]
fn a_phase_change_is_logged_with_what_its_decision_saw() {
    use deckland_flight::phases::{ContactPrediction, Reason, WindowTest};
    let dir = std::env::temp_dir().join(format!("deckland-phase-log-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("phase.mcap");
    let header = LogHeader {
        program: "sim",
        scenario: "test".into(),
        seed: None,
        runner: "lockstep".into(),
        flight: None,
    };
    let contact = ContactPrediction {
        t_c: 0.8,
        vertical_speed: 0.25,
        horizontal_speed: 0.05,
        miss: 0.081,
        tilt_deg: 11.8,
        pass: false,
    };
    let window = WindowTest {
        t: 3.0,
        heave_rate_bound: f64::INFINITY,
        tilt_bound_deg: 7.5,
        pass: false,
    };
    let event = |t, reason, detail| PhaseEvent {
        t,
        from: Phase::Approach,
        to: Phase::Abort,
        reason,
        detail,
    };
    let mut w = LogWriter::create(&path, &header, &[], STREAM_CHUNK).unwrap();
    w.phase(&event(1.0, Reason::LostTrack, None)).unwrap();
    w.phase(&event(
        2.0,
        Reason::ContactCheck,
        Some(Decision::Contact(contact)),
    ))
    .unwrap();
    w.phase(&event(3.0, Reason::WaveOff, Some(Decision::Window(window))))
        .unwrap();
    w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let logged: Vec<Value> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/phase")
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    assert_eq!(logged.len(), 3);
    assert!(logged[0].get("detail").is_none());
    let d = &logged[1]["detail"];
    assert_eq!(
        (d["kind"].as_str(), d["miss"].as_f64()),
        (Some("contact"), Some(0.081))
    );
    assert_eq!(d["tilt_deg"].as_f64(), Some(11.8));
    assert_eq!(logged[2]["detail"]["heave_rate_bound"], "inf");
    let schema = schema("deckland.PhaseChange").unwrap();
    for (d, variant) in [(&logged[1]["detail"], 1), (&logged[2]["detail"], 0)] {
        let s = &schema["properties"]["detail"]["oneOf"][variant];
        let mut want: Vec<_> = s["properties"].as_object().unwrap().keys().collect();
        let mut got: Vec<_> = d.as_object().unwrap().keys().collect();
        want.sort();
        got.sort();
        assert_eq!(got, want, "{d} against {s}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Why (issue 16, item 8): a `fly` killed mid-flight left its last chunk behind a length of
/// all ones and no end, which standard readers refuse whole (Python `mcap` yielded nothing
/// and raised). What: a streamed log whose writer stops without finishing (as under kill -9)
/// is, at every chunk boundary, a valid MCAP file: the `mcap` crate's reader and Python's
/// `make_reader` read every message of its whole chunks without an error.
#[test]
fn a_log_whose_writer_is_killed_reads_in_standard_readers() {
    let dir = std::env::temp_dir().join(format!("deckland-killed-log-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("killed.mcap");
    let header = LogHeader {
        program: "fly",
        scenario: "test".into(),
        seed: None,
        runner: "onboard".into(),
        flight: None,
    };
    let mut w = LogWriter::create(&path, &header, &[], STREAM_CHUNK).unwrap();
    for k in 0..20_000u32 {
        let t = f64::from(k) * 0.005;
        w.put("/fault", t, json!({"t": t, "k": k, "pad": "x".repeat(40)}))
            .unwrap();
    }
    // Killed: no finish, no drop.
    std::mem::forget(w);
    let bytes = std::fs::read(&path).unwrap();
    let read: Vec<_> = mcap::MessageStream::new(&bytes).unwrap().collect();
    assert!(read.iter().all(|m| m.is_ok()), "the mcap crate failed");
    let n = read.len();
    assert!(n > 15_000 && n < 20_001, "{n} messages");
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    assert!(
        python.exists(),
        "run ci/deps (the README's test command does)"
    );
    let o = std::process::Command::new(python)
        .args([
            "-c",
            "import sys\nfrom mcap.reader import make_reader\n\
             print(sum(1 for _ in make_reader(open(sys.argv[1], 'rb')).iter_messages()))",
        ])
        .arg(&path)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let py: usize = String::from_utf8_lossy(&o.stdout).trim().parse().unwrap();
    assert_eq!(py, n, "Python mcap read as many");
}

/// Why: each channel is one type that holds its schema, its encoding and its decoding; a field
/// renamed in one and not the others would write logs that Foxglove mislabels or that replay
/// cannot read. What: every message of a log written by an earlier build
/// (`tests/corpus/mcap/short-flight.mcap`) decodes through its channel's type and encodes back
/// to the very bytes it was written as, and its keys are those its schema lists (every required
/// one present, none unlisted).
#[test]
fn every_message_of_an_earlier_log_round_trips_through_its_channel_type() {
    fn again<C: Channel>(v: Value) -> Value {
        encode(&decode::<C>(v).unwrap()).unwrap()
    }
    let log =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/corpus/mcap/short-flight.mcap");
    let bytes = std::fs::read(&log).unwrap();
    let mut seen = std::collections::BTreeSet::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.as_str();
        let name = CHANNELS
            .iter()
            .find(|c| c.0 == topic)
            .unwrap_or_else(|| panic!("{topic}: no such channel"))
            .1;
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        let back = match name {
            "deckland.FlightConfig" => again::<messages::Header>(v.clone()),
            "deckland.Imu" => again::<messages::Imu>(v.clone()),
            "deckland.Detections" => again::<messages::Detections>(v.clone()),
            "deckland.EstimatorReset" => again::<messages::EstimatorReset>(v.clone()),
            "deckland.GuidanceInput" => again::<messages::GuidanceInput>(v.clone()),
            "deckland.Estimate" => again::<messages::Estimate>(v.clone()),
            "deckland.Command" => again::<messages::Command>(v.clone()),
            "deckland.RelativeState" => again::<messages::RelativeState>(v.clone()),
            "deckland.Setpoint" => again::<messages::Setpoint>(v.clone()),
            "deckland.Position" => again::<messages::Position>(v.clone()),
            "deckland.PhaseChange" => again::<messages::PhaseChange>(v.clone()),
            "deckland.SupervisionEvent" => again::<messages::Supervision>(v.clone()),
            "deckland.Fault" => again::<messages::Fault>(v.clone()),
            "deckland.Summary" => again::<messages::Summary>(v.clone()),
            other => panic!("{other}: no type"),
        };
        assert_eq!(back.to_string().as_bytes(), &m.data[..], "{topic}");
        let schema = schema(name).unwrap();
        let listed = schema["properties"].as_object().unwrap();
        let keys = v.as_object().unwrap();
        for k in keys.keys() {
            assert!(listed.contains_key(k), "{topic}: `{k}` is not in {name}");
        }
        for k in schema["required"].as_array().unwrap() {
            assert!(
                keys.contains_key(k.as_str().unwrap()),
                "{topic}: `{k}` missing"
            );
        }
        seen.insert(topic.to_owned());
    }
    assert!(seen.len() >= 10, "channels seen: {seen:?}");
}

/// Why: JSON has no NaN or infinity, and a sample that is not finite is exactly the one a
/// replay must see as it was. What: NaN, ±inf and ordinary numbers survive a message's trip,
/// and a string that names no number is refused.
#[test]
fn numbers_that_are_not_finite_survive_the_trip() {
    for x in [0.0, -1.5e-300, 1e308, f64::INFINITY, f64::NEG_INFINITY] {
        let v = serde_json::to_value(Num(x)).unwrap();
        assert_eq!(
            serde_json::from_value::<Num>(v).unwrap().0.to_bits(),
            x.to_bits()
        );
    }
    let v = serde_json::to_value(Num(f64::NAN)).unwrap();
    assert_eq!(v, json!("NaN"));
    assert!(serde_json::from_value::<Num>(v).unwrap().0.is_nan());
    assert!(serde_json::from_value::<Num>(json!("nan")).is_err());
}
