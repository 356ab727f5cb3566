//! The flight log: an MCAP file of JSON messages on channels with JSON-schema schemas, which
//! Foxglove opens. Written from a flight's records: the truth, the estimate with its σ, the
//! trajectory setpoint, the command, the vehicle and deck positions (one message per recorded
//! tick on each), and the phase changes.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::Context;
use deckland_models::world::runner::RunResult;
use mcap::records::MessageHeader;
use serde_json::{Value, json};

/// The channels of a flight log: topic, schema name, and the JSON schema's properties.
pub const CHANNELS: [(&str, &str); 7] = [
    ("/truth", "deckland.RelativeState"),
    ("/estimate", "deckland.Estimate"),
    ("/setpoint", "deckland.Setpoint"),
    ("/command", "deckland.Command"),
    ("/phase", "deckland.PhaseChange"),
    ("/vehicle", "deckland.Position"),
    ("/deck", "deckland.Position"),
];

const STATE: [&str; 12] = [
    "x", "y", "z", "phi", "theta", "psi", "xdot", "ydot", "zdot", "p", "q", "r",
];

fn number() -> Value {
    json!({"type": "number"})
}

fn object(props: &[(&str, Value)]) -> Value {
    let p: serde_json::Map<String, Value> = props
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    json!({"type": "object", "properties": p, "required": props.iter().map(|(k, _)| *k).collect::<Vec<_>>()})
}

fn schema(name: &str) -> Value {
    let state = || object(&STATE.map(|n| (n, number())));
    let xyz = || object(&[("x", number()), ("y", number()), ("z", number())]);
    let t = ("t", number());
    match name {
        "deckland.RelativeState" => object(&[t, ("state", state())]),
        "deckland.Estimate" => object(&[t, ("state", state()), ("sigma", state())]),
        "deckland.Setpoint" => object(&[
            t,
            ("position", xyz()),
            ("velocity", xyz()),
            ("acceleration", xyz()),
        ]),
        "deckland.Command" => object(&[
            t,
            ("mode", json!({"type": "string"})),
            ("thrust", number()),
            ("roll", number()),
            ("pitch", number()),
            ("yaw", number()),
        ]),
        "deckland.PhaseChange" => object(&[
            t,
            ("from", json!({"type": "string"})),
            ("to", json!({"type": "string"})),
            ("reason", json!({"type": "string"})),
        ]),
        _ => object(&[t, ("ned", xyz())]),
    }
}

fn named(v: &[f64]) -> Value {
    Value::Object(
        STATE
            .iter()
            .zip(v)
            .map(|(k, x)| (k.to_string(), json!(x)))
            .collect(),
    )
}

fn xyz(v: &nalgebra::Vector3<f64>) -> Value {
    json!({"x": v.x, "y": v.y, "z": v.z})
}

/// Writes the flight log of `result` to `path`; the number of messages.
pub fn write(path: &Path, result: &RunResult) -> anyhow::Result<u64> {
    let io = || format!("cannot write {}", path.display());
    let file = File::create(path).with_context(io)?;
    let mut w = mcap::Writer::new(BufWriter::new(file)).with_context(io)?;
    let mut ids = BTreeMap::new();
    for (topic, name) in CHANNELS {
        let s = w
            .add_schema(name, "jsonschema", schema(name).to_string().as_bytes())
            .with_context(io)?;
        let c = w
            .add_channel(s, topic, "json", &BTreeMap::new())
            .with_context(io)?;
        ids.insert(topic, c);
    }
    let mut n = 0u64;
    let mut put = |w: &mut mcap::Writer<BufWriter<File>>, topic: &str, t: f64, v: Value| {
        let ns = (t.max(0.0) * 1e9).round() as u64;
        n += 1;
        w.write_to_known_channel(
            &MessageHeader {
                channel_id: ids[topic],
                sequence: n as u32,
                log_time: ns,
                publish_time: ns,
            },
            v.to_string().as_bytes(),
        )
    };
    for r in &result.series {
        let t = r.t;
        put(
            &mut w,
            "/truth",
            t,
            json!({"t": t, "state": named(r.truth.as_slice())}),
        )
        .with_context(io)?;
        if let (Some(e), Some(s)) = (&r.estimate, &r.sigma) {
            let v = json!({"t": t, "state": named(e.as_slice()), "sigma": named(s.as_slice())});
            put(&mut w, "/estimate", t, v).with_context(io)?;
        }
        if let Some(s) = &r.setpoint {
            let v = json!({"t": t, "position": xyz(&s.position), "velocity": xyz(&s.velocity), "acceleration": xyz(&s.acceleration)});
            put(&mut w, "/setpoint", t, v).with_context(io)?;
        }
        let c = &r.command;
        let v = json!({"t": t, "mode": crate::sim::tag(&c.mode), "thrust": c.thrust, "roll": c.roll, "pitch": c.pitch, "yaw": c.yaw});
        put(&mut w, "/command", t, v).with_context(io)?;
        put(
            &mut w,
            "/vehicle",
            t,
            json!({"t": t, "ned": xyz(&r.vehicle_position)}),
        )
        .with_context(io)?;
        put(
            &mut w,
            "/deck",
            t,
            json!({"t": t, "ned": xyz(&r.deck_position)}),
        )
        .with_context(io)?;
    }
    for e in &result.summary.phase_events {
        let v = json!({"t": e.t, "from": crate::sim::tag(&e.from), "to": crate::sim::tag(&e.to), "reason": crate::sim::tag(&e.reason)});
        put(&mut w, "/phase", e.t, v).with_context(io)?;
    }
    w.finish().with_context(io)?;
    Ok(n)
}
