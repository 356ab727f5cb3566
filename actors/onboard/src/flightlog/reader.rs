//! Reading a flight log back: its header, the traced inputs in their handling order, and the
//! ticks, each message decoded through its channel's type; a cut log read up to its last whole
//! chunk, a corrupt one refused with where.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, anyhow, bail};
use deckland_flight::FlightConfig;
use deckland_flight::trace::{EstimatorEvent, FlightTrace, GuidanceEvent};
use deckland_flight::types::StateVector;
use serde_json::Value;

use super::channels as messages;
use super::channels::decode;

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
    let mut commands: Vec<messages::Command> = Vec::new();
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
            "/flight_config" => header = Some(decode::<messages::Header>(v).with_context(at)?),
            "/imu" => {
                let m = decode::<messages::Imu>(v).with_context(at)?;
                estimator.push((m.n, EstimatorEvent::Imu(m.sample().with_context(at)?)));
            }
            "/detections" => {
                let m = decode::<messages::Detections>(v).with_context(at)?;
                let frame = m.frame().with_context(at)?;
                estimator.push((m.n, EstimatorEvent::Frame(Box::new(frame))));
            }
            "/estimator_reset" => {
                let m = decode::<messages::EstimatorReset>(v).with_context(at)?;
                estimator.push((m.n, EstimatorEvent::Reset { t: m.t.0 }));
            }
            "/guidance_input" => {
                let m = decode::<messages::GuidanceInput>(v).with_context(at)?;
                guidance.push((m.n, m.event().with_context(at)?));
            }
            "/estimate" => {
                let m = decode::<messages::Estimate>(v).with_context(at)?;
                estimates.push((m.t.0, m.state.0, m.sigma.0));
            }
            "/command" => commands.push(decode::<messages::Command>(v).with_context(at)?),
            _ => {}
        }
    }
    let h = header.ok_or_else(|| anyhow!("{}: no /flight_config message", path.display()))?;
    let flight = h
        .flight
        .map(serde_json::from_value::<FlightConfig>)
        .transpose()
        .with_context(|| format!("{}: /flight_config: `flight`", path.display()))?;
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
        let t = c.t.0;
        let e = if c.estimate {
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
        ticks.push(c.tick_output(e).with_context(at)?);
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
        program: h.program,
        scenario: h.scenario,
        seed: h.seed,
        runner: h.runner,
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
