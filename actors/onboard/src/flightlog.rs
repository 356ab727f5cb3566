//! The flight log: an MCAP file of JSON messages on channels with JSON-schema schemas, which
//! Foxglove opens. `deckland sim`, `sitl` and `fly` write one; [`read`] takes back what
//! `deckland replay` needs.
//!
//! Channels: the flight configuration (one message); the flight side's inputs in the order they
//! were handled (`/imu`, `/detections` and `/estimator_reset` share the estimator's order `n`,
//! `/guidance_input` has guidance's); every tick's `/estimate` (with σ) and `/command`; the
//! recorded `/truth`, `/setpoint`, `/vehicle` and `/deck`; `/phase` changes; `/supervision`
//! events (restarts, escalations); `/fault` (the plan injected). Numbers are JSON numbers, and
//! non-finite ones the strings `"NaN"`, `"inf"`, `"-inf"`, so every sample survives the trip.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::Path;

use anyhow::{Context, anyhow, bail};
use arrayvec::ArrayVec;
use deckland_flight::FlightConfig;
use deckland_flight::phases::{Decision, Phase, PhaseEvent};
use deckland_flight::trace::{EstimatorEvent, FlightTrace, GuidanceEvent, TickOutput};
use deckland_flight::types::{
    AutopilotStatus, BaroSample, Command, Detection, Frame, ImuSample, NX, OperatorCommand,
    Setpoint, StateVector,
};
use mcap::records::MessageHeader;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde_json::{Value, json};

use deckland_flight::types::STATE_NAMES;

/// The channels of a flight log: topic and schema name.
pub const CHANNELS: [(&str, &str); 16] = [
    ("/flight_config", "deckland.FlightConfig"),
    ("/imu", "deckland.Imu"),
    ("/detections", "deckland.Detections"),
    ("/estimator_reset", "deckland.EstimatorReset"),
    ("/guidance_input", "deckland.GuidanceInput"),
    ("/estimate", "deckland.Estimate"),
    ("/command", "deckland.Command"),
    ("/truth", "deckland.RelativeState"),
    ("/setpoint", "deckland.Setpoint"),
    ("/vehicle", "deckland.Position"),
    ("/deck", "deckland.Position"),
    ("/phase", "deckland.PhaseChange"),
    ("/supervision", "deckland.SupervisionEvent"),
    ("/fault", "deckland.Fault"),
    ("/autopilot_command", "deckland.Command"),
    ("/summary", "deckland.Summary"),
];

/// A supervision event: a child failed and was restarted, or its failures escalated.
#[derive(Clone, Debug, PartialEq)]
pub struct SupervisionEvent {
    pub t: f64,
    pub child: String,
    pub reason: String,
    pub escalate: bool,
}

/// Who wrote the log and what it flew.
#[derive(Clone, Debug)]
pub struct LogHeader {
    /// `sim`, `sitl` or `fly`.
    pub program: &'static str,
    pub scenario: String,
    pub seed: Option<u64>,
    pub runner: String,
    /// The flight side's configuration (what replay builds the components from); `None` where
    /// no flight stack ran (sitl).
    pub flight: Option<FlightConfig>,
}

/// An injected fault as the log's `/fault` channel records it: the flight side knows faults
/// only through [`crate::faults::ActorFaults`], so whoever injects them describes them here.
#[derive(Clone, Debug, PartialEq)]
pub struct LoggedFault {
    /// Start and end, s.
    pub at: f64,
    pub end: f64,
    /// The actor or sensor it is injected into.
    pub target: String,
    /// Its kind (`panic`, `hang`, `drop`, …).
    pub kind: String,
    /// The fault as its plan gives it.
    pub fault: Value,
}

/// A row of the simulated world (simulation only): what `/truth`, `/setpoint`, `/vehicle`,
/// `/deck` and, without a flight stack, `/autopilot_command` carry.
#[derive(Clone, Copy, Debug)]
pub struct WorldRow<'a> {
    pub t: f64,
    pub phase: Phase,
    pub truth: &'a StateVector,
    /// Whether the flight side had an estimate.
    pub estimate_valid: bool,
    pub setpoint: Option<&'a Setpoint>,
    /// The command the autopilot received.
    pub command: &'a Command,
    pub vehicle_position: &'a Vector3<f64>,
    pub deck_position: &'a Vector3<f64>,
}

/// What goes into a flight log.
pub struct FlightLog<'a> {
    pub header: LogHeader,
    /// Recorded world rows (truth, setpoint, vehicle, deck); empty in flight.
    pub series: &'a [WorldRow<'a>],
    pub trace: &'a FlightTrace,
    pub phase_events: &'a [PhaseEvent],
    pub supervision: &'a [SupervisionEvent],
    pub faults: &'a [LoggedFault],
    /// The run's summary, if there is one (`summary.json`).
    pub summary: Option<Value>,
}

fn number() -> Value {
    json!({"type": ["number", "string"]})
}

fn string() -> Value {
    json!({"type": "string"})
}

fn integer() -> Value {
    json!({"type": "integer"})
}

fn object(props: &[(&str, Value)]) -> Value {
    let p: serde_json::Map<String, Value> = props
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    json!({"type": "object", "properties": p, "required": props.iter().map(|(k, _)| *k).collect::<Vec<_>>()})
}

fn nullable(v: Value) -> Value {
    json!({"anyOf": [v, {"type": "null"}]})
}

fn schema(name: &str) -> Value {
    let state = || object(&STATE_NAMES.map(|n| (n, number())));
    let xyz = || object(&[("x", number()), ("y", number()), ("z", number())]);
    let t = ("t", number());
    let n = ("n", integer());
    match name {
        "deckland.FlightConfig" => object(&[
            t,
            ("program", string()),
            ("scenario", string()),
            ("seed", nullable(integer())),
            ("runner", string()),
            ("flight", nullable(json!({"type": "object"}))),
        ]),
        "deckland.Imu" => object(&[
            t,
            n,
            ("specific_force", xyz()),
            ("gyro", xyz()),
            (
                "attitude",
                object(&[
                    ("w", number()),
                    ("x", number()),
                    ("y", number()),
                    ("z", number()),
                ]),
            ),
        ]),
        "deckland.Detections" => object(&[
            t,
            n,
            ("seq", integer()),
            (
                "detections",
                json!({"type": "array", "items": object(&[
                    ("azimuth", number()),
                    ("depression", number()),
                    ("rate", nullable(object(&[("azimuth", number()), ("depression", number())]))),
                    ("size", nullable(number())),
                ])}),
            ),
            ("rate_interval", nullable(number())),
        ]),
        "deckland.EstimatorReset" => object(&[t, n]),
        "deckland.GuidanceInput" => {
            let mut s = object(&[
                t,
                n,
                (
                    "kind",
                    json!({"enum": ["estimate", "autopilot", "operator", "escalation"]}),
                ),
                ("imu", nullable(integer())),
                ("landed", nullable(json!({"type": "boolean"}))),
                ("command", nullable(string())),
            ]);
            // Optional: only on an autopilot status that carried a barometer sample.
            s["properties"]["baro"] = object(&[("t", number()), ("altitude", number())]);
            s
        }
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
            ("tick", nullable(integer())),
            ("command_t", number()),
            ("phase", nullable(string())),
            ("mode", string()),
            ("thrust", number()),
            ("roll", number()),
            ("pitch", number()),
            ("yaw", number()),
            ("estimate", json!({"type": "boolean"})),
        ]),
        "deckland.PhaseChange" => {
            let mut o = object(&[
                t,
                ("from", string()),
                ("to", string()),
                ("reason", string()),
            ]);
            // Optional: the numbers a commit, wave-off or contact-check decision saw.
            let bool_ = json!({"type": "boolean"});
            o["properties"]["detail"] = json!({"oneOf": [
                object(&[
                    ("kind", json!({"const": "window"})),
                    ("t", number()),
                    ("heave_rate_bound", number()),
                    ("tilt_bound_deg", number()),
                    ("pass", bool_.clone()),
                ]),
                object(&[
                    ("kind", json!({"const": "contact"})),
                    ("t_c", number()),
                    ("vertical_speed", number()),
                    ("horizontal_speed", number()),
                    ("miss", number()),
                    ("tilt_deg", number()),
                    ("pass", bool_),
                ]),
            ]});
            o
        }
        "deckland.SupervisionEvent" => object(&[
            t,
            ("child", string()),
            ("action", json!({"enum": ["restart", "escalate"]})),
            ("reason", string()),
        ]),
        "deckland.Fault" => object(&[
            t,
            ("end", number()),
            ("target", string()),
            ("kind", string()),
            ("fault", json!({"type": "object"})),
        ]),
        "deckland.Summary" => object(&[t, ("summary", json!({"type": "object"}))]),
        _ => object(&[t, ("ned", xyz())]),
    }
}

/// A number, or its name when it is not finite (JSON has no NaN).
fn num(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else if x.is_nan() {
        json!("NaN")
    } else if x > 0.0 {
        json!("inf")
    } else {
        json!("-inf")
    }
}

fn named(v: &[f64]) -> Value {
    Value::Object(
        STATE_NAMES
            .iter()
            .zip(v)
            .map(|(k, x)| (k.to_string(), num(*x)))
            .collect(),
    )
}

fn xyz(v: &Vector3<f64>) -> Value {
    json!({"x": num(v.x), "y": num(v.y), "z": num(v.z)})
}

fn imu_json(n: usize, s: &ImuSample) -> Value {
    let q = s.attitude.quaternion();
    json!({"t": num(s.t), "n": n, "specific_force": xyz(&s.specific_force), "gyro": xyz(&s.gyro),
           "attitude": {"w": num(q.w), "x": num(q.i), "y": num(q.j), "z": num(q.k)}})
}

fn frame_json(n: usize, f: &Frame) -> Value {
    let d: Vec<Value> = f
        .detections
        .iter()
        .map(|d| {
            json!({"azimuth": num(d.azimuth), "depression": num(d.depression),
               "rate": d.rate.map(|r| json!({"azimuth": num(r[0]), "depression": num(r[1])})),
               "size": d.size_rad.map(num)})
        })
        .collect();
    json!({"t": num(f.t_capture), "n": n, "seq": f.seq, "detections": d,
           "rate_interval": f.rate_interval.map(num)})
}

fn operator_name(c: OperatorCommand) -> &'static str {
    match c {
        OperatorCommand::EnableAutonomy => "enable-autonomy",
        OperatorCommand::DisableAutonomy => "disable-autonomy",
        OperatorCommand::ResetEstimator => "reset-estimator",
        OperatorCommand::Abort => "abort",
        OperatorCommand::WatchdogAbort => "watchdog-abort",
    }
}

fn guidance_json(n: usize, g: &GuidanceEvent) -> Value {
    let (t, kind, imu, landed, command) = match *g {
        GuidanceEvent::Estimate { t, imu } => (t, "estimate", Some(imu), None, None),
        GuidanceEvent::Autopilot(s) => (s.t, "autopilot", None, Some(s.landed), None),
        GuidanceEvent::Operator { t, command } => {
            (t, "operator", None, None, Some(operator_name(command)))
        }
        GuidanceEvent::Escalate { t } => (t, "escalation", None, None, None),
    };
    let mut v = json!({"t": num(t), "n": n, "kind": kind, "imu": imu, "landed": landed, "command": command});
    if let GuidanceEvent::Autopilot(AutopilotStatus { baro: Some(b), .. }) = g {
        v["baro"] = json!({"t": num(b.t), "altitude": num(b.altitude)});
    }
    v
}

/// A command at tick number `tick`, time `t` (its own stamp is `command_t`).
fn command_json(
    tick: Option<u64>,
    t: f64,
    c: &Command,
    phase: Option<Phase>,
    estimate: bool,
) -> Value {
    json!({"t": num(t), "tick": tick, "command_t": num(c.t), "phase": phase.map(|p| p.name()), "mode": tag(&c.mode),
           "thrust": num(c.thrust), "roll": num(c.roll), "pitch": num(c.pitch), "yaw": num(c.yaw),
           "estimate": estimate})
}

/// The file is written forward only: each chunk is compressed in memory and written whole once
/// complete (with seeking, the writer streams a chunk behind a placeholder length of all ones,
/// which a process killed mid-chunk leaves for standard readers to choke on).
type McapWriter = mcap::Writer<mcap::write::NoSeek<TailFile>>;

/// A summary-less end of an MCAP file: DataEnd (no data CRC), a Footer pointing at no summary,
/// the magic. Standard readers (Python `mcap`'s `make_reader`, the `mcap` crate) read
/// a file so ended linearly.
const PROVISIONAL_END: [u8; 50] = {
    let mut e = [0u8; 50];
    e[0] = 0x0F; // DataEnd, length 4, CRC 0
    e[1] = 4;
    e[13] = 0x02; // Footer, length 20: summary start 0, summary offset start 0, CRC 0
    e[14] = 20;
    let magic = *b"\x89MCAP0\r\n";
    let mut i = 0;
    while i < 8 {
        e[42 + i] = magic[i];
        i += 1;
    }
    e
};

/// The log file, kept readable by standard MCAP readers whenever a chunk is whole: after the
/// writer has put out a chunk, [`TailFile::end_provisionally`] appends [`PROVISIONAL_END`], and
/// the next bytes written replace it. A process killed between chunks leaves a valid file of its
/// whole chunks; one killed while a chunk is being written (microseconds a second) leaves a file
/// `deckland replay` still reads up to its last whole chunk.
#[derive(Clone)]
struct TailFile(std::sync::Arc<std::sync::Mutex<Tail>>);

struct Tail {
    file: File,
    /// Where the next byte goes (the provisional end, if any, starts here).
    pos: u64,
    ended: bool,
}

impl TailFile {
    fn new(file: File) -> Self {
        TailFile(std::sync::Arc::new(std::sync::Mutex::new(Tail {
            file,
            pos: 0,
            ended: false,
        })))
    }

    fn lock(&self) -> std::io::Result<std::sync::MutexGuard<'_, Tail>> {
        self.0
            .lock()
            .map_err(|_| std::io::Error::other("log file lock poisoned"))
    }

    fn end_provisionally(&self) -> std::io::Result<()> {
        use std::io::{Seek, SeekFrom};
        let mut t = self.lock()?;
        if t.ended {
            return Ok(());
        }
        let pos = t.pos;
        let written = t.file.write_all(&PROVISIONAL_END);
        // Back to where the next record goes, whether the end was written whole or not (a full
        // disk): a partial end is cut off by the next write, which finds `ended` set.
        t.file.seek(SeekFrom::Start(pos))?;
        t.ended = true;
        written
    }

    fn sync(&self) -> std::io::Result<()> {
        self.lock()?.file.sync_all()
    }
}

impl Write for TailFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let mut t = self.lock()?;
        if t.ended {
            let pos = t.pos;
            t.file.set_len(pos)?;
            t.ended = false;
        }
        let n = t.file.write(buf)?;
        t.pos += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.lock()?.file.flush()
    }
}

/// A flight log being written: the channels declared, messages appended as they come.
pub struct LogWriter {
    w: McapWriter,
    tail: TailFile,
    ids: BTreeMap<&'static str, u16>,
    path: std::path::PathBuf,
    count: u64,
    /// Numbers of the next estimator and guidance inputs.
    estimator_n: usize,
    guidance_n: usize,
    /// The header declared no flight stack (sitl): records carry the autopilot's commands.
    no_flight: bool,
}

impl LogWriter {
    /// Creates the file, declares every channel and writes the header and the fault plan.
    /// `chunk_size`: uncompressed bytes per chunk (smaller loses less when the process dies).
    pub fn create(
        path: &Path,
        header: &LogHeader,
        faults: &[LoggedFault],
        chunk_size: u64,
    ) -> anyhow::Result<Self> {
        let io = || format!("cannot write {}", path.display());
        let file = File::create(path).with_context(io)?;
        let opts = mcap::WriteOptions::new()
            .chunk_size(Some(chunk_size))
            .disable_seeking(true);
        let tail = TailFile::new(file);
        let mut w = opts
            .create(mcap::write::NoSeek::new(tail.clone()))
            .with_context(io)?;
        let mut ids = BTreeMap::new();
        let mut schemas = BTreeMap::new();
        for (topic, name) in CHANNELS {
            let s = match schemas.get(name) {
                Some(s) => *s,
                None => {
                    let s = w
                        .add_schema(name, "jsonschema", schema(name).to_string().as_bytes())
                        .with_context(io)?;
                    schemas.insert(name, s);
                    s
                }
            };
            let c = w
                .add_channel(s, topic, "json", &BTreeMap::new())
                .with_context(io)?;
            ids.insert(topic, c);
        }
        let mut log = LogWriter {
            w,
            tail,
            ids,
            path: path.to_path_buf(),
            count: 0,
            estimator_n: 0,
            guidance_n: 0,
            no_flight: header.flight.is_none(),
        };
        let flight = header
            .flight
            .as_ref()
            .map(serde_json::to_value)
            .transpose()
            .context("cannot serialize the flight configuration")?;
        let h = header;
        log.put(
            "/flight_config",
            0.0,
            json!({"t": 0.0, "program": h.program, "scenario": h.scenario, "seed": h.seed,
                   "runner": h.runner, "flight": flight}),
        )?;
        for f in faults {
            let v = json!({"t": num(f.at), "end": num(f.end), "target": f.target,
                           "kind": f.kind, "fault": f.fault});
            log.put("/fault", f.at, v)?;
        }
        Ok(log)
    }

    fn put(&mut self, topic: &str, t: f64, v: Value) -> anyhow::Result<()> {
        let ns = if t.is_finite() {
            (t.max(0.0) * 1e9).round() as u64
        } else {
            0
        };
        self.count += 1;
        self.w
            .write_to_known_channel(
                &MessageHeader {
                    channel_id: self.ids[topic],
                    sequence: self.count as u32,
                    log_time: ns,
                    publish_time: ns,
                },
                v.to_string().as_bytes(),
            )
            .with_context(|| format!("cannot write {}", self.path.display()))?;
        // The writer puts out bytes only when a chunk is whole (with its message indexes): then
        // the file gets its provisional end (a no-op while nothing was written since the last).
        self.tail
            .end_provisionally()
            .with_context(|| format!("cannot write {}", self.path.display()))
    }

    /// The next input the estimator handled.
    pub fn estimator(&mut self, e: &EstimatorEvent) -> anyhow::Result<()> {
        let n = self.estimator_n;
        self.estimator_n += 1;
        let (topic, t, v) = match e {
            EstimatorEvent::Imu(s) => ("/imu", s.t, imu_json(n, s)),
            EstimatorEvent::Frame(f) => ("/detections", f.t_capture, frame_json(n, f)),
            EstimatorEvent::Reset { t } => ("/estimator_reset", *t, json!({"t": num(*t), "n": n})),
        };
        self.put(topic, t, v)
    }

    /// The next input guidance handled.
    pub fn guidance(&mut self, g: &GuidanceEvent) -> anyhow::Result<()> {
        let n = self.guidance_n;
        self.guidance_n += 1;
        let v = guidance_json(n, g);
        let t = v["t"].as_f64().unwrap_or(0.0);
        self.put("/guidance_input", t, v)
    }

    /// A tick's estimate (if any) and command.
    pub fn tick(&mut self, k: &TickOutput) -> anyhow::Result<()> {
        if let (Some(e), Some(s)) = (&k.estimate, &k.sigma) {
            let v =
                json!({"t": num(k.t), "state": named(e.as_slice()), "sigma": named(s.as_slice())});
            self.put("/estimate", k.t, v)?;
        }
        let v = command_json(
            Some(k.tick),
            k.t,
            &k.command,
            Some(k.phase),
            k.estimate.is_some(),
        );
        self.put("/command", k.t, v)
    }

    /// A recorded world row: truth, setpoint, positions (and, without a flight stack, the
    /// command the simulated autopilot received).
    pub fn record(&mut self, r: &WorldRow) -> anyhow::Result<()> {
        let t = r.t;
        self.put(
            "/truth",
            t,
            json!({"t": num(t), "state": named(r.truth.as_slice())}),
        )?;
        if let Some(s) = r.setpoint {
            let v = json!({"t": num(t), "position": xyz(&s.position), "velocity": xyz(&s.velocity), "acceleration": xyz(&s.acceleration)});
            self.put("/setpoint", t, v)?;
        }
        if self.no_flight {
            let v = command_json(None, t, r.command, Some(r.phase), r.estimate_valid);
            self.put("/autopilot_command", t, v)?;
        }
        for (topic, p) in [("/vehicle", r.vehicle_position), ("/deck", r.deck_position)] {
            self.put(topic, t, json!({"t": num(t), "ned": xyz(p)}))?;
        }
        Ok(())
    }

    pub fn phase(&mut self, e: &PhaseEvent) -> anyhow::Result<()> {
        let mut v = json!({"t": num(e.t), "from": tag(&e.from), "to": tag(&e.to), "reason": tag(&e.reason)});
        match &e.detail {
            Some(Decision::Window(w)) => {
                v["detail"] = json!({"kind": "window", "t": num(w.t),
                    "heave_rate_bound": num(w.heave_rate_bound), "tilt_bound_deg": num(w.tilt_bound_deg),
                    "pass": w.pass});
            }
            Some(Decision::Contact(c)) => {
                v["detail"] = json!({"kind": "contact", "t_c": num(c.t_c),
                    "vertical_speed": num(c.vertical_speed), "horizontal_speed": num(c.horizontal_speed),
                    "miss": num(c.miss), "tilt_deg": num(c.tilt_deg), "pass": c.pass});
            }
            None => {}
        }
        self.put("/phase", e.t, v)
    }

    pub fn supervision(&mut self, e: &SupervisionEvent) -> anyhow::Result<()> {
        let action = if e.escalate { "escalate" } else { "restart" };
        let v = json!({"t": num(e.t), "child": e.child, "action": action, "reason": e.reason});
        self.put("/supervision", e.t, v)
    }

    /// The run's summary or report, stamped `t`.
    pub fn summary(&mut self, t: f64, s: &Value) -> anyhow::Result<()> {
        self.put("/summary", t, json!({"t": num(t), "summary": s}))
    }

    /// Writes the index and footer; the number of messages.
    pub fn finish(mut self) -> anyhow::Result<u64> {
        let io = || format!("cannot write {}", self.path.display());
        self.w.finish().with_context(io)?;
        // On disk before anyone is told it is whole (`sim` renames it into place next).
        self.tail.sync().with_context(io)?;
        Ok(self.count)
    }
}

/// Chunk size of logs written whole, bytes.
const CHUNK: u64 = 1 << 20;
/// Chunk size of logs streamed in flight, bytes: a killed process loses about a second.
pub const STREAM_CHUNK: u64 = 1 << 17;

/// Writes `log` to `path`; the number of messages.
pub fn write(path: &Path, log: &FlightLog) -> anyhow::Result<u64> {
    let mut w = LogWriter::create(path, &log.header, log.faults, CHUNK)?;
    for e in &log.trace.estimator {
        w.estimator(e)?;
    }
    for g in &log.trace.guidance {
        w.guidance(g)?;
    }
    for k in &log.trace.ticks {
        w.tick(k)?;
    }
    for r in log.series {
        w.record(r)?;
    }
    for e in log.phase_events {
        w.phase(e)?;
    }
    for e in log.supervision {
        w.supervision(e)?;
    }
    if let Some(s) = &log.summary {
        w.summary(s["sim_time"].as_f64().unwrap_or(0.0), s)?;
    }
    w.finish()
}

/// What a streamed log is sent.
#[allow(clippy::large_enum_variant)]
pub enum LogItem {
    Estimator(EstimatorEvent),
    Guidance(GuidanceEvent),
    Tick(TickOutput),
    Phase(PhaseEvent),
    Supervision(SupervisionEvent),
    Summary(f64, Value),
}

/// A flight log written as the flight goes, on a thread of its own (the flight actors only
/// queue items), so that a flight of any length is logged in constant memory and a killed
/// process keeps all but the last chunk.
pub struct LogStream {
    tx: std::sync::mpsc::Sender<LogItem>,
    writer: std::thread::JoinHandle<anyhow::Result<u64>>,
}

impl LogStream {
    /// Creates the log (errors now, before the flight) and starts its writer.
    pub fn start(path: &Path, header: &LogHeader, faults: &[LoggedFault]) -> anyhow::Result<Self> {
        let mut w = LogWriter::create(path, header, faults, STREAM_CHUNK)?;
        let (tx, rx) = std::sync::mpsc::channel::<LogItem>();
        let writer = std::thread::Builder::new()
            .name("flight-log".into())
            .spawn(move || {
                let mut failed: Option<anyhow::Error> = None;
                let mut lost = 0u64;
                for item in rx {
                    if failed.is_some() {
                        lost += 1;
                        continue;
                    }
                    let r = match &item {
                        LogItem::Estimator(e) => w.estimator(e),
                        LogItem::Guidance(g) => w.guidance(g),
                        LogItem::Tick(k) => w.tick(k),
                        LogItem::Phase(e) => w.phase(e),
                        LogItem::Supervision(e) => w.supervision(e),
                        LogItem::Summary(t, s) => w.summary(*t, s),
                    };
                    if let Err(e) = r {
                        tracing::error!("flight log: {e:#}; what follows is not logged");
                        failed = Some(e);
                        lost += 1;
                    }
                }
                match failed {
                    Some(e) => Err(e.context(format!("{lost} log messages not written"))),
                    None => w.finish(),
                }
            })
            .context("cannot start the flight-log thread")?;
        Ok(LogStream { tx, writer })
    }

    /// Queues an item (never blocks the flight).
    pub fn send(&self, item: LogItem) {
        // The writer only ends when this stream is finished.
        let _ = self.tx.send(item);
    }

    /// Writes what is queued and the footer; the number of messages.
    pub fn finish(self) -> anyhow::Result<u64> {
        drop(self.tx);
        self.writer
            .join()
            .map_err(|_| anyhow!("the flight-log thread panicked"))?
    }
}

// ---------------------------------------------------------------------------------------------
// Reading
// ---------------------------------------------------------------------------------------------

/// What replay reads back from a log.
#[derive(Debug)]
pub struct ReadLog {
    pub program: String,
    pub scenario: String,
    pub seed: Option<u64>,
    pub runner: String,
    pub flight: Option<FlightConfig>,
    pub trace: FlightTrace,
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// Why reading stopped before the end (a log cut off when its process died): what comes
    /// before is whole, what follows is lost.
    pub truncated: Option<String>,
}

fn f(v: &Value, key: &str) -> anyhow::Result<f64> {
    let x = &v[key];
    match x {
        Value::Number(n) => n
            .as_f64()
            .ok_or_else(|| anyhow!("`{key}` = {n}: not a float")),
        Value::String(s) => match s.as_str() {
            "NaN" => Ok(f64::NAN),
            "inf" => Ok(f64::INFINITY),
            "-inf" => Ok(f64::NEG_INFINITY),
            _ => bail!("`{key}` = {s:?}: not a number"),
        },
        Value::Null => bail!("`{key}` is missing"),
        other => bail!("`{key}` = {other}: not a number"),
    }
}

fn v3(v: &Value, key: &str) -> anyhow::Result<Vector3<f64>> {
    let o = &v[key];
    let g = |k| f(o, k).with_context(|| format!("`{key}`"));
    Ok(Vector3::new(g("x")?, g("y")?, g("z")?))
}

fn index(v: &Value) -> anyhow::Result<usize> {
    v["n"]
        .as_u64()
        .map(|n| n as usize)
        .ok_or_else(|| anyhow!("`n` is missing or not an integer"))
}

fn state(v: &Value, key: &str) -> anyhow::Result<StateVector> {
    let o = &v[key];
    let mut s = StateVector::zeros();
    for (i, name) in STATE_NAMES.iter().enumerate().take(NX) {
        s[i] = f(o, name).with_context(|| format!("`{key}`"))?;
    }
    Ok(s)
}

fn parse_imu(v: &Value) -> anyhow::Result<ImuSample> {
    let a = &v["attitude"];
    let g = |k| f(a, k).context("`attitude`");
    let q = Quaternion::new(g("w")?, g("x")?, g("y")?, g("z")?);
    // The logged quaternion was unit: taken as it is, bit for bit, unless it is not (an edited
    // log); a non-finite one is the sample's own problem, which the estimator rejects.
    if q.norm().is_finite() && (q.norm() - 1.0).abs() > 1e-9 {
        bail!("`attitude`: |q| = {}, not a unit quaternion", q.norm());
    }
    Ok(ImuSample {
        t: f(v, "t")?,
        specific_force: v3(v, "specific_force")?,
        gyro: v3(v, "gyro")?,
        attitude: UnitQuaternion::new_unchecked(q),
    })
}

fn parse_frame(v: &Value) -> anyhow::Result<Frame> {
    let mut detections = ArrayVec::new();
    let list = v["detections"]
        .as_array()
        .ok_or_else(|| anyhow!("`detections` is not an array"))?;
    for (i, d) in list.iter().enumerate() {
        let at = || format!("`detections[{i}]`");
        let rate = match &d["rate"] {
            Value::Null => None,
            r => Some([
                f(r, "azimuth").with_context(at)?,
                f(r, "depression").with_context(at)?,
            ]),
        };
        // Logs written before detections carried their size have none.
        let size_rad = match d.get("size") {
            None | Some(Value::Null) => None,
            Some(_) => Some(f(d, "size").with_context(at)?),
        };
        detections
            .try_push(Detection {
                azimuth: f(d, "azimuth").with_context(at)?,
                depression: f(d, "depression").with_context(at)?,
                rate,
                size_rad,
            })
            .map_err(|_| anyhow!("{} detections, more than a frame holds", list.len()))?;
    }
    // Logs written before frames carried their rate interval have none.
    let rate_interval = match v.get("rate_interval") {
        None | Some(Value::Null) => None,
        Some(_) => Some(f(v, "rate_interval")?),
    };
    Ok(Frame {
        t_capture: f(v, "t")?,
        seq: u64_field(v, "seq")?,
        detections,
        rate_interval,
    })
}

fn parse_operator(s: &str) -> anyhow::Result<OperatorCommand> {
    Ok(match s {
        "enable-autonomy" => OperatorCommand::EnableAutonomy,
        "disable-autonomy" => OperatorCommand::DisableAutonomy,
        "reset-estimator" => OperatorCommand::ResetEstimator,
        "abort" => OperatorCommand::Abort,
        "watchdog-abort" => OperatorCommand::WatchdogAbort,
        _ => bail!("unknown operator command {s:?}"),
    })
}

fn string_field<'a>(v: &'a Value, key: &str) -> anyhow::Result<&'a str> {
    v[key]
        .as_str()
        .ok_or_else(|| anyhow!("`{key}` is missing or not a string"))
}

fn u64_field(v: &Value, key: &str) -> anyhow::Result<u64> {
    v[key]
        .as_u64()
        .ok_or_else(|| anyhow!("`{key}` is missing or not an integer"))
}

fn parse_guidance(v: &Value) -> anyhow::Result<GuidanceEvent> {
    let t = f(v, "t")?;
    Ok(match string_field(v, "kind")? {
        "estimate" => GuidanceEvent::Estimate {
            t,
            imu: u64_field(v, "imu")?,
        },
        "autopilot" => GuidanceEvent::Autopilot(AutopilotStatus {
            t,
            landed: v["landed"]
                .as_bool()
                .ok_or_else(|| anyhow!("`landed` is not a boolean"))?,
            baro: match &v["baro"] {
                Value::Null => None,
                b => Some(BaroSample {
                    t: f(b, "t")?,
                    altitude: f(b, "altitude")?,
                }),
            },
        }),
        "operator" => GuidanceEvent::Operator {
            t,
            command: parse_operator(string_field(v, "command")?)?,
        },
        "escalation" => GuidanceEvent::Escalate { t },
        k => bail!("unknown guidance input kind {k:?}"),
    })
}

fn parse_phase(s: &str) -> anyhow::Result<Phase> {
    serde_json::from_value(json!(s)).map_err(|_| anyhow!("unknown phase {s:?}"))
}

fn parse_tick(
    v: &Value,
    estimate: Option<(StateVector, StateVector)>,
) -> anyhow::Result<TickOutput> {
    let mode = serde_json::from_value(v["mode"].clone())
        .map_err(|_| anyhow!("unknown command mode {}", v["mode"]))?;
    Ok(TickOutput {
        tick: u64_field(v, "tick")?,
        t: f(v, "t")?,
        phase: parse_phase(string_field(v, "phase")?)?,
        command: Command {
            t: f(v, "command_t")?,
            mode,
            thrust: f(v, "thrust")?,
            roll: f(v, "roll")?,
            pitch: f(v, "pitch")?,
            yaw: f(v, "yaw")?,
        },
        estimate: estimate.map(|e| e.0),
        sigma: estimate.map(|e| e.1),
    })
}

/// Largest record a flight log holds, bytes: a chunk is at most `CHUNK` uncompressed, plus a
/// message; a record declaring more is corrupt (a length field of 2⁶² read as a cut log).
const MAX_RECORD_BYTES: u64 = 64 << 20;

/// A chunk record of the file: where it starts and the CRC written in it.
struct ChunkAt {
    offset: u64,
    crc: u32,
}

/// One message of a log: its channel's topic and its bytes.
struct LogMessage {
    topic: String,
    data: Vec<u8>,
}

/// The messages of an MCAP file in the order written, through the `mcap` crate's sans-io reader
/// with the limits its `MessageStream` does not set: a chunk's CRC checked before any of its
/// records is parsed (a corrupt chunk otherwise declared records of 10¹⁸ bytes, which the reader
/// tried to allocate), and no record longer than [`MAX_RECORD_BYTES`].
struct Messages<'a> {
    buf: &'a [u8],
    /// Bytes handed to the reader so far: where an error arose, near enough to tell a cut (at the
    /// scan's `cut_at`) from damage before it.
    consumed: usize,
    reader: mcap::sans_io::linear_reader::LinearReader,
    topics: BTreeMap<u16, String>,
    done: bool,
}

impl<'a> Messages<'a> {
    fn new(buf: &'a [u8]) -> Self {
        use mcap::sans_io::linear_reader::{LinearReader, LinearReaderOptions};
        let options = LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(MAX_RECORD_BYTES as usize);
        Messages {
            buf,
            consumed: 0,
            reader: LinearReader::new_with_options(options),
            topics: BTreeMap::new(),
            done: false,
        }
    }
}

impl Iterator for Messages<'_> {
    type Item = Result<LogMessage, mcap::McapError>;

    fn next(&mut self) -> Option<Self::Item> {
        use mcap::records::Record;
        use mcap::sans_io::linear_reader::LinearReadEvent;
        if self.done {
            return None;
        }
        while let Some(event) = self.reader.next_event() {
            let record = match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = need.min(self.buf.len());
                    self.reader.insert(n).copy_from_slice(&self.buf[..n]);
                    self.reader.notify_read(n);
                    self.buf = &self.buf[n..];
                    self.consumed += n;
                    continue;
                }
                Ok(LinearReadEvent::Record { data, opcode }) => mcap::parse_record(opcode, data),
                Err(e) => Err(e),
            };
            match record {
                Ok(Record::Channel(c)) => {
                    self.topics.insert(c.id, c.topic);
                }
                Ok(Record::Message { header, data }) => {
                    let Some(topic) = self.topics.get(&header.channel_id) else {
                        self.done = true;
                        return Some(Err(mcap::McapError::UnknownChannel(
                            header.sequence,
                            header.channel_id,
                        )));
                    };
                    return Some(Ok(LogMessage {
                        topic: topic.clone(),
                        data: data.into_owned(),
                    }));
                }
                // The summary repeats what the data section said.
                Ok(Record::DataEnd(_)) => {
                    self.done = true;
                    return None;
                }
                Ok(_) => {}
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
            }
        }
        None
    }
}

/// The file's top-level records, scanned by their lengths alone.
struct Layout {
    chunks: Vec<ChunkAt>,
    /// Where a record runs past the end of the file: the file was cut there.
    cut_at: Option<u64>,
}

/// Walks the records after the magic (opcode, u64 length, body): chunk records and their CRCs,
/// and where the file is cut if it is. A record declaring more than [`MAX_RECORD_BYTES`] is
/// corruption, not a cut, and an error naming it.
fn scan_records(bytes: &[u8]) -> anyhow::Result<Layout> {
    const CHUNK_OPCODE: u8 = 0x06;
    const FOOTER_OPCODE: u8 = 0x02;
    let mut layout = Layout {
        chunks: Vec::new(),
        cut_at: None,
    };
    // A file that ends in a footer and the magic was finished: nothing of it is missing, so a
    // record running past its end is damage, not a cut.
    let finished = bytes.len() >= 8 + 29 + 8
        && bytes.ends_with(b"\x89MCAP0\r\n")
        && bytes[bytes.len() - 37] == FOOTER_OPCODE
        && bytes[bytes.len() - 36..bytes.len() - 28] == 20u64.to_le_bytes();
    let mut at = 8usize;
    let mut n = 0usize;
    while at < bytes.len() {
        let Some(head) = bytes.get(at..at + 9) else {
            layout.cut_at = Some(at as u64);
            break;
        };
        let opcode = head[0];
        let len = u64::from_le_bytes(head[1..9].try_into().expect("8 bytes"));
        // The placeholder of a chunk a seeking writer had not finished (logs written before the
        // writer went forward-only): the file was cut there.
        if len == u64::MAX && opcode == CHUNK_OPCODE {
            layout.cut_at = Some(at as u64);
            break;
        }
        if len > MAX_RECORD_BYTES {
            bail!(
                "record {n} at byte {at} (opcode {opcode:#04x}) declares {len} bytes, more than \
                 any record of a flight log: the log is corrupt, not cut"
            );
        }
        // The reader allocates a chunk's uncompressed size as soon as it has the header.
        if opcode == CHUNK_OPCODE && bytes.len() >= at + 9 + 28 {
            let size = u64::from_le_bytes(bytes[at + 9 + 16..at + 9 + 24].try_into().expect("8"));
            if size > MAX_RECORD_BYTES {
                bail!(
                    "chunk {} at byte {at} declares {size} bytes uncompressed, more than any \
                     chunk of a flight log: the log is corrupt",
                    layout.chunks.len()
                );
            }
        }
        let end = at + 9 + len as usize;
        if end > bytes.len() {
            if finished {
                bail!(
                    "record {n} at byte {at} (opcode {opcode:#04x}) runs past the end of a \
                     finished log: the log is corrupt"
                );
            }
            layout.cut_at = Some(at as u64);
            break;
        }
        if opcode == CHUNK_OPCODE && len >= 28 {
            // Chunk: start time, end time, uncompressed size (u64 each), then its CRC (u32).
            let crc = &bytes[at + 9 + 24..at + 9 + 28];
            layout.chunks.push(ChunkAt {
                offset: at as u64,
                crc: u32::from_le_bytes(crc.try_into().expect("4 bytes")),
            });
        }
        // The footer is the last record, before the closing magic (one elsewhere is damage,
        // and the records after it are scanned too).
        if opcode == FOOTER_OPCODE && bytes.len() == end + 8 {
            return Ok(layout);
        }
        at = end;
        n += 1;
    }
    // No footer: the file stops at `at` (mid-record, or between two).
    layout.cut_at.get_or_insert(at as u64);
    Ok(layout)
}

/// Reads a flight log back: its header, the traced inputs in their handling order, and the
/// ticks. Errors name the file, the topic, the message and the field; a chunk whose CRC fails
/// or a record longer than any is corruption and an error; a file that stops mid-record is a
/// cut log and read up to its last whole chunk.
pub fn read(path: &Path) -> anyhow::Result<ReadLog> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    if !bytes.starts_with(b"\x89MCAP0\r\n") {
        bail!("{}: not MCAP (no MCAP magic at the start)", path.display());
    }
    let layout = scan_records(&bytes).with_context(|| format!("{}", path.display()))?;
    let mut stream = Messages::new(&bytes);
    let mut header = None;
    let mut estimator: Vec<(usize, EstimatorEvent)> = Vec::new();
    let mut guidance: Vec<(usize, GuidanceEvent)> = Vec::new();
    let mut estimates: Vec<(f64, StateVector, StateVector)> = Vec::new();
    let mut commands: Vec<Value> = Vec::new();
    let mut counts = BTreeMap::new();
    let mut truncated = None;
    for k in 0.. {
        let Some(m) = stream.next() else { break };
        let m = match m {
            Ok(m) => m,
            // A chunk whose bytes changed: corrupt, wherever it is (a cut chunk ends early instead).
            Err(mcap::McapError::BadChunkCrc { saved, calculated }) => {
                let at = layout
                    .chunks
                    .iter()
                    .position(|c| c.crc == saved)
                    .map(|i| format!("chunk {i} at byte {}", layout.chunks[i].offset))
                    .unwrap_or_else(|| "a chunk".into());
                bail!(
                    "{}: {at} is corrupt: its CRC is {calculated:08X}, {saved:08X} was written \
                     (after message {k})",
                    path.display()
                );
            }
            // A log cut off mid-chunk (the process died): keep what was whole. Only the end may
            // be missing: the scan found where the file stops, and the reader failed there.
            Err(e)
                if header.is_some()
                    && layout.cut_at.is_some_and(|at| stream.consumed as u64 > at) =>
            {
                truncated = Some(format!(
                    "after message {k}, at byte {}: {e}",
                    layout.cut_at.unwrap_or(0)
                ));
                break;
            }
            Err(e) => return Err(e).with_context(|| format!("{}: message {k}", path.display())),
        };
        let topic = m.topic.clone();
        *counts.entry(topic.clone()).or_insert(0u64) += 1;
        let at = || format!("{}: message {k} on {topic}", path.display());
        let v: Value = serde_json::from_slice(&m.data).with_context(at)?;
        match topic.as_str() {
            "/flight_config" => header = Some(v),
            "/imu" => estimator.push((
                index(&v).with_context(at)?,
                EstimatorEvent::Imu(parse_imu(&v).with_context(at)?),
            )),
            "/detections" => estimator.push((
                index(&v).with_context(at)?,
                EstimatorEvent::Frame(Box::new(parse_frame(&v).with_context(at)?)),
            )),
            "/estimator_reset" => estimator.push((
                index(&v).with_context(at)?,
                EstimatorEvent::Reset {
                    t: f(&v, "t").with_context(at)?,
                },
            )),
            "/guidance_input" => guidance.push((
                index(&v).with_context(at)?,
                parse_guidance(&v).with_context(at)?,
            )),
            "/estimate" => estimates.push((
                f(&v, "t").with_context(at)?,
                state(&v, "state").with_context(at)?,
                state(&v, "sigma").with_context(at)?,
            )),
            "/command" => commands.push(v),
            _ => {}
        }
    }
    let h = header.ok_or_else(|| anyhow!("{}: no /flight_config message", path.display()))?;
    let flight = match &h["flight"] {
        Value::Null => None,
        v => Some(
            serde_json::from_value::<FlightConfig>(v.clone())
                .with_context(|| format!("{}: /flight_config: `flight`", path.display()))?,
        ),
    };
    let ordered = |what: &str, ns: Vec<usize>| -> anyhow::Result<()> {
        for (i, n) in ns.into_iter().enumerate() {
            if n != i {
                bail!(
                    "{}: the {what} inputs are not numbered 0, 1, 2, …: input {i} has n = {n} \
                     (a message is missing or repeated)",
                    path.display()
                );
            }
        }
        Ok(())
    };
    estimator.sort_by_key(|e| e.0);
    guidance.sort_by_key(|e| e.0);
    ordered("estimator", estimator.iter().map(|e| e.0).collect())?;
    ordered("guidance", guidance.iter().map(|e| e.0).collect())?;
    // A tick's /estimate is written just before its /command.
    let mut ticks = Vec::with_capacity(commands.len());
    let mut est = estimates.into_iter().peekable();
    for (i, c) in commands.iter().enumerate() {
        let at = || format!("{}: /command {i}", path.display());
        let t = f(c, "t").with_context(at)?;
        let with = c["estimate"]
            .as_bool()
            .ok_or_else(|| anyhow!("`estimate` is missing or not a boolean"))
            .with_context(at)?;
        let e = if with {
            match est.next() {
                Some((te, x, s)) if te.to_bits() == t.to_bits() => Some((x, s)),
                _ => bail!(
                    "{}: /command {i} (t = {t} s) flew on an estimate that is not logged",
                    path.display()
                ),
            }
        } else {
            None
        };
        ticks.push(parse_tick(c, e).with_context(at)?);
    }
    // A log whose writer stopped between chunks ends validly (its provisional end) but without
    // the summary every finished log closes with: it was cut there.
    if truncated.is_none() && !counts.contains_key("/summary") {
        truncated = Some("at a chunk's end, before the summary: its process stopped".into());
    }
    // A log cut off may end between a tick's /estimate and its /command.
    let unused = est.count();
    if unused > 0 && truncated.is_none() {
        bail!(
            "{}: {unused} /estimate messages belong to no /command",
            path.display()
        );
    }
    Ok(ReadLog {
        program: h["program"].as_str().unwrap_or("").into(),
        scenario: h["scenario"].as_str().unwrap_or("").into(),
        seed: h["seed"].as_u64(),
        runner: h["runner"].as_str().unwrap_or("").into(),
        flight,
        trace: FlightTrace {
            estimator: estimator.into_iter().map(|e| e.1).collect(),
            guidance: guidance.into_iter().map(|e| e.1).collect(),
            ticks,
        },
        counts,
        truncated,
    })
}

/// Kebab-case name of a serde unit enum value (outcome, reason).
pub fn tag(v: &impl serde::Serialize) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s,
        Ok(other) => other.to_string(),
        Err(_) => "?".to_string(),
    }
}

#[cfg(test)]
mod tests {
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
        let v = frame_json(3, &f);
        assert_eq!(parse_frame(&v).unwrap(), f);
        let mut old = v.clone();
        old["detections"][0].as_object_mut().unwrap().remove("size");
        assert_eq!(parse_frame(&old).unwrap().detections[0].size_rad, None);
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
            let v = guidance_json(4, &g);
            assert_eq!(v.get("baro").is_some(), baro.is_some(), "{v}");
            assert_eq!(parse_guidance(&v).unwrap(), g);
        }
        let schema = schema("deckland.GuidanceInput");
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
        let schema = schema("deckland.PhaseChange");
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
}
