//! Writing a flight log: the MCAP file kept readable whenever a chunk is whole, and the
//! messages of every channel appended as they come.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::Path;

use anyhow::{Context, anyhow};
use deckland_flight::phases::PhaseEvent;
use deckland_flight::trace::{EstimatorEvent, GuidanceEvent, TickOutput};
use mcap::records::MessageHeader;
use serde_json::Value;

use super::channels as messages;
use super::channels::{CHANNELS, Num, encode, estimator_message, schema};
use super::contents::{LogHeader, LoggedFault, SupervisionEvent, WorldRow};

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
                    let text = schema(name)
                        .ok_or_else(|| anyhow!("channel {topic}: no schema {name}"))?
                        .to_string();
                    let s = w
                        .add_schema(name, "jsonschema", text.as_bytes())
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
        let config = messages::Header {
            t: Num(0.0),
            program: h.program.to_owned(),
            scenario: h.scenario.clone(),
            seed: h.seed,
            runner: h.runner.clone(),
            flight,
        };
        log.put("/flight_config", 0.0, encode(&config)?)?;
        for f in faults {
            let m = messages::Fault {
                t: Num(f.at),
                end: Num(f.end),
                target: f.target.clone(),
                kind: f.kind.clone(),
                fault: f.fault.clone(),
            };
            log.put("/fault", f.at, encode(&m)?)?;
        }
        Ok(log)
    }

    /// Appends message `v` on `topic`, stamped `t`.
    pub(super) fn put(&mut self, topic: &str, t: f64, v: Value) -> anyhow::Result<()> {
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
        let (topic, t, v) = estimator_message(n, e)?;
        self.put(topic, t, v)
    }

    /// The next input guidance handled.
    pub fn guidance(&mut self, g: &GuidanceEvent) -> anyhow::Result<()> {
        let n = self.guidance_n;
        self.guidance_n += 1;
        let m = messages::GuidanceInput::new(n, g);
        let t = m.t.0;
        self.put("/guidance_input", t, encode(&m)?)
    }

    /// A tick's estimate (if any) and command.
    pub fn tick(&mut self, k: &TickOutput) -> anyhow::Result<()> {
        if let (Some(e), Some(s)) = (&k.estimate, &k.sigma) {
            let m = messages::Estimate {
                t: Num(k.t),
                state: messages::State(*e),
                sigma: messages::State(*s),
            };
            self.put("/estimate", k.t, encode(&m)?)?;
        }
        let m = messages::Command::new(
            Some(k.tick),
            k.t,
            &k.command,
            Some(k.phase),
            k.estimate.is_some(),
        );
        self.put("/command", k.t, encode(&m)?)
    }

    /// A recorded world row: truth, setpoint, positions (and, without a flight stack, the
    /// command the simulated autopilot received).
    pub fn record(&mut self, r: &WorldRow) -> anyhow::Result<()> {
        let t = r.t;
        let truth = messages::RelativeState {
            t: Num(t),
            state: messages::State(*r.truth),
        };
        self.put("/truth", t, encode(&truth)?)?;
        if let Some(s) = r.setpoint {
            self.put("/setpoint", t, encode(&messages::Setpoint::new(t, s))?)?;
        }
        if self.no_flight {
            let m = messages::Command::new(None, t, r.command, Some(r.phase), r.estimate_valid);
            self.put("/autopilot_command", t, encode(&m)?)?;
        }
        for (topic, p) in [("/vehicle", r.vehicle_position), ("/deck", r.deck_position)] {
            let m = messages::Position {
                t: Num(t),
                ned: p.into(),
            };
            self.put(topic, t, encode(&m)?)?;
        }
        Ok(())
    }

    pub fn phase(&mut self, e: &PhaseEvent) -> anyhow::Result<()> {
        self.put("/phase", e.t, encode(&messages::PhaseChange::from(e))?)
    }

    pub fn supervision(&mut self, e: &SupervisionEvent) -> anyhow::Result<()> {
        let m = messages::Supervision {
            t: Num(e.t),
            child: e.child.clone(),
            action: if e.escalate {
                messages::SupervisionAction::Escalate
            } else {
                messages::SupervisionAction::Restart
            },
            reason: e.reason.clone(),
        };
        self.put("/supervision", e.t, encode(&m)?)
    }

    /// The run's summary or report, stamped `t`.
    pub fn summary(&mut self, t: f64, s: &Value) -> anyhow::Result<()> {
        let m = messages::Summary {
            t: Num(t),
            summary: s.clone(),
        };
        self.put("/summary", t, encode(&m)?)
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
pub(super) const CHUNK: u64 = 1 << 20;
/// Chunk size of logs streamed in flight, bytes: a killed process loses about a second.
pub const STREAM_CHUNK: u64 = 1 << 17;
