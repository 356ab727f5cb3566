//! MAVLink 2 framing for the links: each datagram (or serial chunk) decoded on its own with a
//! fresh reader, so a fragment never holds back the next frame; signing and its checks.
//!
//! Signing (<https://mavlink.io/en/guide/message_signing.html>) is checked here rather than by
//! the `mavlink` crate, because the crate takes its timestamps from the wall clock. A companion
//! computer without a real-time clock boots with a wrong one (often 1970, sometimes far ahead).
//! Here two high-water marks, persisted to disk, replace it:
//! - sending: the largest of the wall clock when it is plausible (not before 2026), the last
//!   timestamp sent and the value persisted, plus one per frame, so a reboot with a clock in
//!   1970 never reuses a timestamp;
//! - receiving: the last timestamp of each stream (link id, system, component), and the largest
//!   of all, persisted as each frame is accepted: a frame no newer than its stream's last is a
//!   replay, also after a restart; a new stream is rejected as stale when more than a minute
//!   older than the largest. Our own wall clock is never used to judge incoming frames, so a
//!   clock far ahead cannot lock a correct ground station out.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use arrayvec::ArrayVec;
use mavlink::dialects::common::{COMMAND_ACK_DATA, MavCmd, MavMessage, MavResult};
use mavlink::{MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};
use serde::Serialize;

/// One decoded message.
#[derive(Clone, Debug, PartialEq)]
pub struct Received {
    pub header: MavHeader,
    pub message: MavMessage,
    /// The frame carried a valid signature.
    pub signed: bool,
}

/// A COMMAND_LONG whose command id the common dialect does not define (42000, 0, 65535): the
/// `mavlink` crate's `MavCmd` cannot hold it, so the decoder keeps the fields an answer needs;
/// the command protocol answers it `MAV_RESULT_UNSUPPORTED`
/// (<https://mavlink.io/en/services/command.html>).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnknownCommand {
    pub header: MavHeader,
    pub command: u16,
    pub target_system: u8,
    pub target_component: u8,
    /// The frame carried a valid signature.
    pub signed: bool,
}

/// COMMAND_LONG's message id and the offsets of its command, target system and target component
/// in the payload (fields in MAVLink wire order: seven `f32` params first).
const COMMAND_LONG_ID: u32 = 76;
const COMMAND_LONG_FIELDS: (usize, usize, usize) = (28, 30, 31);
/// Unknown commands kept until the decoder's user takes them; more are counted as `bad_payloads`.
const MAX_UNKNOWN_COMMANDS: usize = 16;

/// Counters of a decoder; nothing it drops goes uncounted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct CodecStats {
    pub datagrams: u64,
    pub bytes: u64,
    pub frames: u64,
    /// Datagrams that held no valid frame and no frame failing its CRC (garbage, fragments,
    /// unknown ids).
    pub empty_datagrams: u64,
    /// Whole MAVLink 2 frames of a known message whose CRC failed (in datagrams that gave no
    /// valid frame).
    pub bad_crc: u64,
    /// MAVLink 1 frames (the links speak MAVLink 2 only).
    pub v1_frames: u64,
    /// Frames whose payload did not parse.
    pub bad_payloads: u64,
    /// COMMAND_LONG frames with a command id outside the common dialect, handed on as
    /// [`UnknownCommand`]s.
    pub unknown_commands: u64,
    pub unsigned_rejected: u64,
    pub bad_signature: u64,
    /// Signed frames whose timestamp was not newer than the last of their stream.
    pub replayed: u64,
    /// Signed frames of a new stream more than a minute older than the signing clock.
    pub stale: u64,
    /// Signed frames dated more than an hour ahead of a plausible wall clock (accepted by their
    /// stream; the newest-received mark is raised only to an hour ahead).
    pub future: u64,
}

/// 10 µs ticks since 2015-01-01 00:00:00 UTC, the signing timestamp unit.
const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;
const ONE_MINUTE_TICKS: u64 = 60 * 100_000;
/// Earliest plausible wall clock: 2026-01-01 (a clock before it is wrong).
const PLAUSIBLE_UNIX_S: u64 = 1_767_225_600;

/// The wall clock in signing ticks, when plausible: not before 2026, and within the 48-bit
/// timestamp (a clock past 2104 would wrap it).
fn wall_ticks() -> Option<u64> {
    let s = SystemTime::now().duration_since(UNIX_EPOCH).ok()?;
    (s.as_secs() >= PLAUSIBLE_UNIX_S)
        .then(|| (s.as_micros() as u64 / 10).saturating_sub(SIGNING_EPOCH_UNIX_S * 100_000))
        .filter(|t| *t < TIMESTAMP_LIMIT)
}

/// A frame dated further than this ahead of a plausible wall clock is counted as `future`. No
/// frame raises the newest-received mark past a plausible wall clock (the frame itself is judged
/// by its stream as any): one frame dated a year ahead would otherwise raise the mark so far that
/// every new stream of a correct ground station looks stale for the rest of the flight. The frame
/// is not refused: a companion computer's clock can be hours behind (no RTC, no NTP at sea).
const FUTURE_LIMIT_TICKS: u64 = 3600 * 100_000;

/// The sending mark is persisted about this often (signing ticks); a reboot starts past it.
const PERSIST_EVERY_TICKS: u64 = 1_000_000;

/// One writer of `.clock` files at a time in the process: the sending and the receiving side of
/// a link run on different threads and each reads, merges and writes the same file.
static CLOCK_FILE_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Most streams kept in a `.clock` file.
const MAX_PERSISTED_STREAMS: usize = 64;
/// Signing timestamps are 48-bit.
const TIMESTAMP_LIMIT: u64 = 1 << 48;

/// What a `.clock` file holds.
#[derive(Debug, Default)]
struct Marks {
    tx: u64,
    rx: u64,
    streams: HashMap<(u8, u32, u8), u64>,
}

/// Reads a `.clock` file (see [`Signing::with_persistence`]); `None` when there is none.
/// Unreadable lines and values beyond 48 bits are skipped, with a warning.
fn read_marks(path: &Path) -> Option<Marks> {
    let text = std::fs::read_to_string(path).ok()?;
    let mut m = Marks::default();
    let stamp = |v: &str| v.parse::<u64>().ok().filter(|t| *t < TIMESTAMP_LIMIT);
    let mut lines = text.lines();
    let mut bad = 0;
    if let Some(first) = lines.next() {
        let v: Vec<_> = first.split_whitespace().collect();
        match (
            v.first().and_then(|x| stamp(x)),
            v.get(1).and_then(|x| stamp(x)),
        ) {
            (Some(tx), Some(rx)) if v.len() == 2 => (m.tx, m.rx) = (tx, rx),
            _ => bad += 1,
        }
    }
    for line in lines {
        let v: Vec<_> = line.split_whitespace().collect();
        let parsed = (v.len() == 4)
            .then(|| {
                Some((
                    (v[0].parse().ok()?, v[1].parse().ok()?, v[2].parse().ok()?),
                    stamp(v[3])?,
                ))
            })
            .flatten();
        match parsed {
            Some((k, t)) => {
                m.streams.insert(k, t);
            }
            None => bad += 1,
        }
    }
    if bad > 0 {
        tracing::warn!(file = %path.display(), lines = bad, "signing clock: unreadable lines ignored");
    }
    Some(m)
}

/// The signing key and clock of one link.
pub struct Signing {
    key: [u8; 32],
    link_id: u8,
    /// Accept unsigned frames (only for a link where signing is optional).
    pub allow_unsigned: bool,
    tx_mark: u64,
    rx_mark: u64,
    streams: HashMap<(u8, u32, u8), u64>,
    persist: Option<PathBuf>,
    persisted: (u64, u64),
}

impl Signing {
    pub fn new(key: [u8; 32], link_id: u8) -> Self {
        Signing {
            key,
            link_id,
            allow_unsigned: false,
            tx_mark: 0,
            rx_mark: 0,
            streams: HashMap::new(),
            persist: None,
            persisted: (0, 0),
        }
    }

    /// Reads a key file: 32 bytes raw, or 64 hex digits, or a passphrase line whose SHA-256 is
    /// the key (as MAVProxy's `signing setup PASSPHRASE` and pymavlink do).
    pub fn key_from_file(path: &Path) -> Result<[u8; 32], String> {
        let bytes =
            std::fs::read(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        if bytes.len() == 32 {
            let mut k = [0u8; 32];
            k.copy_from_slice(&bytes);
            return Ok(k);
        }
        let text = String::from_utf8(bytes)
            .map_err(|_| format!("{}: not 32 raw bytes, hex or a passphrase", path.display()))?;
        let t = text.trim();
        if t.is_empty() {
            return Err(format!("{}: empty key file", path.display()));
        }
        if t.len() == 64 && t.chars().all(|c| c.is_ascii_hexdigit()) {
            let mut k = [0u8; 32];
            for (i, b) in k.iter_mut().enumerate() {
                *b = u8::from_str_radix(&t[2 * i..2 * i + 2], 16).expect("hex digit");
            }
            return Ok(k);
        }
        Ok(sha256(t.as_bytes()))
    }

    /// Keeps the marks in `path` (read now, written as they advance), so that a reboot with a
    /// wrong wall clock never reuses a timestamp and a frame captured before it is refused after
    /// it: the first line "TX RX", then a line "LINK SYSTEM COMPONENT LAST" per stream received.
    /// The sending and the receiving side of a link keep their own `Signing` on the same file:
    /// each merges what the file holds (the larger of each mark, every stream) before it writes,
    /// so neither undoes the other's marks. A value that is not a 48-bit timestamp is ignored.
    pub fn with_persistence(mut self, path: PathBuf) -> Self {
        if let Some(m) = read_marks(&path) {
            self.merge(&m);
            self.persisted = (self.tx_mark, self.rx_mark);
            // The sending mark on disk may be up to one persist interval behind what was sent.
            self.tx_mark = (self.tx_mark + PERSIST_EVERY_TICKS).min(TIMESTAMP_LIMIT - 1);
        }
        self.persist = Some(path);
        self
    }

    /// The sending and the receiving side of one signed link (link ids 1 and 0) whose marks
    /// persist in `clock_file`, as `deckland fly` keeps its ground-station link.
    pub fn persistent_pair(key: [u8; 32], clock_file: &Path) -> (Signing, Signing) {
        (
            Signing::new(key, 1).with_persistence(clock_file.to_path_buf()),
            Signing::new(key, 0).with_persistence(clock_file.to_path_buf()),
        )
    }

    fn merge(&mut self, m: &Marks) {
        self.tx_mark = self.tx_mark.max(m.tx);
        self.rx_mark = self.rx_mark.max(m.rx);
        for (k, &t) in &m.streams {
            let e = self.streams.entry(*k).or_insert(t);
            *e = (*e).max(t);
        }
    }

    /// The sending clock now, 10 µs ticks since 2015.
    pub fn clock(&self) -> u64 {
        self.tx_mark.max(wall_ticks().unwrap_or(0))
    }

    /// Persists the marks: the sending mark about every 10 s of signing time, every frame
    /// received at once (a frame accepted and not yet on disk could be replayed after a
    /// restart). Best effort: a failure is logged.
    fn persist(&mut self, received: bool) {
        let Some(p) = self.persist.clone() else {
            return;
        };
        let (tx, rx) = self.persisted;
        if !received && self.tx_mark <= tx + PERSIST_EVERY_TICKS && self.rx_mark <= rx {
            return;
        }
        let _one_writer = CLOCK_FILE_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(m) = read_marks(&p) {
            self.merge(&m);
        }
        let mut text = format!("{} {}\n", self.tx_mark, self.rx_mark);
        // The newest streams, if a hostile peer invented many.
        let mut streams: Vec<_> = self.streams.iter().collect();
        streams.sort_by_key(|(_, t)| std::cmp::Reverse(**t));
        for ((link, sys, comp), t) in streams.into_iter().take(MAX_PERSISTED_STREAMS) {
            text.push_str(&format!("{link} {sys} {comp} {t}\n"));
        }
        let tmp = p.with_extension(format!("tmp{}", self.link_id));
        let ok = std::fs::File::create(&tmp)
            .and_then(|mut f| f.write_all(text.as_bytes()).and_then(|()| f.sync_all()))
            .and_then(|()| std::fs::rename(&tmp, &p));
        match ok {
            Ok(()) => self.persisted = (self.tx_mark, self.rx_mark),
            Err(e) => tracing::warn!(file = %p.display(), "cannot persist the signing clock: {e}"),
        }
    }

    fn sign(&mut self, raw: &mut MAVLinkV2MessageRaw) {
        // At the top of the 48-bit range (only a corrupt mark gets there) the timestamp stops
        // rather than wraps to 0, which every peer would refuse.
        let t = (self.clock() + 1).min(TIMESTAMP_LIMIT - 1);
        self.tx_mark = t;
        self.persist(false);
        raw.signature_timestamp_bytes_mut()
            .copy_from_slice(&t.to_le_bytes()[..6]);
        *raw.signature_link_id_mut() = self.link_id;
        let mut sig = [0u8; 6];
        raw.calculate_signature(&self.key, &mut sig);
        raw.signature_value_mut().copy_from_slice(&sig);
    }

    /// Checks a frame; counts why it is rejected.
    fn verify(&mut self, raw: &MAVLinkV2MessageRaw, stats: &mut CodecStats) -> Option<bool> {
        if raw.incompatibility_flags() & mavlink::consts::v2::IFLAG_SIGNED == 0 {
            if self.allow_unsigned {
                return Some(false);
            }
            stats.unsigned_rejected += 1;
            return None;
        }
        let mut sig = [0u8; 6];
        raw.calculate_signature(&self.key, &mut sig);
        if sig != raw.signature_value() {
            stats.bad_signature += 1;
            return None;
        }
        let t = raw.signature_timestamp();
        // The newest-received mark never runs ahead of a plausible wall clock.
        let mark_cap = match wall_ticks() {
            Some(now) => {
                if t > now + FUTURE_LIMIT_TICKS {
                    stats.future += 1;
                }
                t.min(now)
            }
            None => t,
        };
        let stream = (raw.signature_link_id(), raw.system_id(), raw.component_id());
        match self.streams.get(&stream) {
            Some(&last) if t <= last => {
                stats.replayed += 1;
                return None;
            }
            None if t + ONE_MINUTE_TICKS < self.rx_mark => {
                stats.stale += 1;
                return None;
            }
            _ => {}
        }
        self.streams.insert(stream, t);
        self.rx_mark = self.rx_mark.max(mark_cap);
        self.persist(true);
        Some(true)
    }
}

/// Decodes datagrams: each on its own, so a fragment or garbage costs only its own datagram.
#[derive(Default)]
pub struct Decoder {
    pub signing: Option<Signing>,
    pub stats: CodecStats,
    unknown_commands: ArrayVec<UnknownCommand, MAX_UNKNOWN_COMMANDS>,
}

impl Decoder {
    pub fn new(signing: Option<Signing>) -> Self {
        Decoder {
            signing,
            stats: CodecStats::default(),
            unknown_commands: ArrayVec::new(),
        }
    }

    /// The COMMAND_LONGs of unknown command ids decoded since the last call.
    pub fn take_unknown_commands(&mut self) -> ArrayVec<UnknownCommand, MAX_UNKNOWN_COMMANDS> {
        std::mem::take(&mut self.unknown_commands)
    }

    /// Appends the valid messages of one datagram to `out`; counts the rest.
    pub fn decode(&mut self, datagram: &[u8], out: &mut Vec<Received>) {
        self.stats.datagrams += 1;
        self.stats.bytes += datagram.len() as u64;
        let before = out.len();
        let unknown_before = self.unknown_commands.len();
        let mut reader = mavlink::MavlinkReader::new(datagram);
        // The reader makes progress on every frame it returns and stops at the end of the
        // datagram; the bound is a guard only.
        for _ in 0..datagram.len() / 12 + 1 {
            let raw = match reader.read_any_raw_message::<MavMessage>() {
                Ok(r) => r,
                Err(_) => break,
            };
            let raw = match raw {
                MAVLinkMessageRaw::V2(r) => r,
                MAVLinkMessageRaw::V1(_) => {
                    self.stats.v1_frames += 1;
                    continue;
                }
            };
            let signed = match self.signing.as_mut() {
                None => raw.incompatibility_flags() & mavlink::consts::v2::IFLAG_SIGNED != 0,
                Some(s) => match s.verify(&raw, &mut self.stats) {
                    Some(signed) => signed,
                    None => continue,
                },
            };
            let header = MavHeader {
                system_id: raw.system_id(),
                component_id: raw.component_id(),
                sequence: raw.sequence(),
            };
            match MavMessage::parse(MavlinkVersion::V2, raw.message_id(), raw.payload()) {
                Ok(message) => {
                    self.stats.frames += 1;
                    out.push(Received {
                        header,
                        message,
                        signed,
                    });
                }
                // Every other field of COMMAND_LONG is a float or a byte: only the command id
                // can fail to parse.
                Err(_) if raw.message_id() == COMMAND_LONG_ID => {
                    let mut p = [0u8; 33]; // MAVLink 2 trims trailing zero bytes
                    let n = raw.payload().len().min(p.len());
                    p[..n].copy_from_slice(&raw.payload()[..n]);
                    let (c, ts, tc) = COMMAND_LONG_FIELDS;
                    let cmd = UnknownCommand {
                        header,
                        command: u16::from_le_bytes([p[c], p[c + 1]]),
                        target_system: p[ts],
                        target_component: p[tc],
                        signed,
                    };
                    match self.unknown_commands.try_push(cmd) {
                        Ok(()) => self.stats.unknown_commands += 1,
                        Err(_) => self.stats.bad_payloads += 1,
                    }
                }
                Err(_) => self.stats.bad_payloads += 1,
            }
        }
        if out.len() == before && self.unknown_commands.len() == unknown_before {
            match crc_failures(datagram) {
                0 => self.stats.empty_datagrams += 1,
                n => self.stats.bad_crc += n,
            }
        }
    }
}

/// MAVLink's CRC (CRC-16/MCRF4XX, X.25), one byte at a time.
fn crc_accumulate(crc: u16, b: u8) -> u16 {
    let mut t = b ^ (crc & 0xff) as u8;
    t ^= t << 4;
    let t = t as u16;
    (crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)
}

/// Whole MAVLink 2 frames of a known message in `d` whose checksum fails (the reader drops them
/// without saying why): header, payload and the message's CRC extra, against the two bytes
/// after the payload.
fn crc_failures(d: &[u8]) -> u64 {
    let mut n = 0;
    let mut i = 0;
    while i + 12 <= d.len() {
        if d[i] != mavlink::MAV_STX_V2 {
            i += 1;
            continue;
        }
        let len = d[i + 1] as usize;
        let end = i + 10 + len + 2;
        let id = u32::from_le_bytes([d[i + 7], d[i + 8], d[i + 9], 0]);
        if end > d.len() || MavMessage::default_message_from_id(id).is_none() {
            i += 1;
            continue;
        }
        let crc = d[i + 1..i + 10 + len]
            .iter()
            .chain(std::iter::once(&MavMessage::extra_crc(id)))
            .fold(0xffff, |c, b| crc_accumulate(c, *b));
        if crc.to_le_bytes() != [d[end - 2], d[end - 1]] {
            n += 1;
        }
        i = end;
    }
    n
}

/// Decodes a byte stream (a serial port), where reads split frames anywhere: complete frames
/// are cut out of a buffer and decoded one at a time; garbage before a frame is skipped a byte
/// at a time; an incomplete frame waits for the next read.
pub struct StreamDecoder {
    pub decoder: Decoder,
    pending: Vec<u8>,
    /// Bytes skipped while looking for a frame start.
    pub skipped: u64,
}

/// Largest MAVLink 2 frame: 10 header, 255 payload, 2 CRC, 13 signature.
const MAX_FRAME: usize = 280;

impl StreamDecoder {
    pub fn new(signing: Option<Signing>) -> Self {
        StreamDecoder {
            decoder: Decoder::new(signing),
            pending: Vec::with_capacity(4 * MAX_FRAME),
            skipped: 0,
        }
    }

    /// Appends the messages completed by `chunk` to `out`.
    pub fn push(&mut self, chunk: &[u8], out: &mut Vec<Received>) {
        self.pending.extend_from_slice(chunk);
        let mut at = 0;
        while at < self.pending.len() {
            let rest = &self.pending[at..];
            let len = match rest[0] {
                0xFD if rest.len() >= 3 => {
                    let signed = rest[2] & mavlink::consts::v2::IFLAG_SIGNED != 0;
                    12 + rest[1] as usize + if signed { 13 } else { 0 }
                }
                0xFE if rest.len() >= 2 => 8 + rest[1] as usize,
                0xFD | 0xFE => break, // header not complete yet
                _ => {
                    at += 1;
                    self.skipped += 1;
                    continue;
                }
            };
            if rest.len() < len {
                break;
            }
            if frame_crc_ok(&rest[..len]) {
                self.decoder.decode(&rest[..len], out);
                at += len;
            } else {
                // Not a frame (bad CRC): the magic byte was data; look further.
                at += 1;
                self.skipped += 1;
            }
        }
        // What is left is one incomplete frame at most (shorter than its declared length).
        self.pending.drain(..at);
    }
}

/// Whether `f` is one whole MAVLink frame with a valid CRC (v2 or v1).
fn frame_crc_ok(f: &[u8]) -> bool {
    let (crc_end, msgid) = match f.first() {
        Some(0xFD) if f.len() >= 12 => {
            let n = f[1] as usize;
            (10 + n, u32::from_le_bytes([f[7], f[8], f[9], 0]))
        }
        Some(0xFE) if f.len() >= 8 => (6 + f[1] as usize, f[5] as u32),
        _ => return false,
    };
    if f.len() < crc_end + 2 {
        return false;
    }
    let extra = MavMessage::extra_crc(msgid);
    let crc = mavlink::calculate_crc(&f[1..crc_end], extra);
    crc == u16::from_le_bytes([f[crc_end], f[crc_end + 1]])
}

/// Encodes messages as MAVLink 2 frames from one system and component, signed when the link has
/// a key.
pub struct Encoder {
    pub system_id: u32,
    pub component_id: u8,
    sequence: u8,
    pub signing: Option<Signing>,
}

impl Encoder {
    pub fn new(system_id: u32, component_id: u8, signing: Option<Signing>) -> Self {
        Encoder {
            system_id,
            component_id,
            sequence: 0,
            signing,
        }
    }

    /// One frame, into `buf` (cleared first).
    pub fn encode(&mut self, message: &MavMessage, buf: &mut Vec<u8>) {
        self.encode_with_first_field(message, None, buf);
    }

    /// The COMMAND_ACK answering `to` with `result`. The command id is written into the frame's
    /// payload (its first field) by hand, so that an id outside the common dialect is answered
    /// too: the message is encoded with a stand-in id, then its first two payload bytes are
    /// replaced and the checksum is computed again, before signing.
    pub fn encode_command_ack(
        &mut self,
        to: &UnknownCommand,
        result: MavResult,
        buf: &mut Vec<u8>,
    ) {
        let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            // Both bytes nonzero (0x7922), so MAVLink 2's trimming of trailing zeros never
            // shortens the payload below the field replaced.
            command: MavCmd::MAV_CMD_USER_1,
            result,
            progress: 0,
            result_param2: 0,
            target_system: to.header.system_id as u8,
            target_component: to.header.component_id,
        });
        self.encode_with_first_field(&ack, Some(to.command.to_le_bytes()), buf);
    }

    fn encode_with_first_field(
        &mut self,
        message: &MavMessage,
        first_field: Option<[u8; 2]>,
        buf: &mut Vec<u8>,
    ) {
        let header = MavHeader {
            system_id: self.system_id,
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut raw = MAVLinkV2MessageRaw::new();
        match self.signing {
            Some(_) => raw.serialize_message_for_signing(header, message),
            None => raw.serialize_message(header, message),
        }
        if let Some(bytes) = first_field {
            let at = 1 + raw.header().len();
            let crc_at = at + raw.payload_length() as usize;
            let f = raw.as_mut_slice();
            f[at..at + 2].copy_from_slice(&bytes);
            let crc =
                mavlink::calculate_crc(&f[1..crc_at], MavMessage::extra_crc(message.message_id()));
            f[crc_at..crc_at + 2].copy_from_slice(&crc.to_le_bytes());
        }
        if let Some(s) = self.signing.as_mut() {
            s.sign(&mut raw);
        }
        buf.clear();
        buf.extend_from_slice(raw.raw_bytes());
    }
}

/// SHA-256 (FIPS 180-4), for passphrase keys.
pub fn sha256(data: &[u8]) -> [u8; 32] {
    const K: [u32; 64] = [
        0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4,
        0xab1c5ed5, 0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe,
        0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f,
        0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7,
        0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc,
        0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b,
        0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116,
        0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
        0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
        0xc67178f2,
    ];
    let mut h: [u32; 8] = [
        0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab,
        0x5be0cd19,
    ];
    let mut msg = data.to_vec();
    let bits = (data.len() as u64).wrapping_mul(8);
    msg.push(0x80);
    while msg.len() % 64 != 56 {
        msg.push(0);
    }
    msg.extend_from_slice(&bits.to_be_bytes());
    for block in msg.chunks_exact(64) {
        let mut w = [0u32; 64];
        for (i, c) in block.chunks_exact(4).enumerate() {
            w[i] = u32::from_be_bytes([c[0], c[1], c[2], c[3]]);
        }
        for i in 16..64 {
            let s0 = w[i - 15].rotate_right(7) ^ w[i - 15].rotate_right(18) ^ (w[i - 15] >> 3);
            let s1 = w[i - 2].rotate_right(17) ^ w[i - 2].rotate_right(19) ^ (w[i - 2] >> 10);
            w[i] = w[i - 16]
                .wrapping_add(s0)
                .wrapping_add(w[i - 7])
                .wrapping_add(s1);
        }
        let mut v = h;
        for i in 0..64 {
            let s1 = v[4].rotate_right(6) ^ v[4].rotate_right(11) ^ v[4].rotate_right(25);
            let ch = (v[4] & v[5]) ^ (!v[4] & v[6]);
            let t1 = v[7]
                .wrapping_add(s1)
                .wrapping_add(ch)
                .wrapping_add(K[i])
                .wrapping_add(w[i]);
            let s0 = v[0].rotate_right(2) ^ v[0].rotate_right(13) ^ v[0].rotate_right(22);
            let maj = (v[0] & v[1]) ^ (v[0] & v[2]) ^ (v[1] & v[2]);
            let t2 = s0.wrapping_add(maj);
            v = [
                t1.wrapping_add(t2),
                v[0],
                v[1],
                v[2],
                v[3].wrapping_add(t1),
                v[4],
                v[5],
                v[6],
            ];
        }
        for (a, b) in h.iter_mut().zip(v) {
            *a = a.wrapping_add(b);
        }
    }
    let mut out = [0u8; 32];
    for (i, x) in h.iter().enumerate() {
        out[4 * i..4 * i + 4].copy_from_slice(&x.to_be_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{HEARTBEAT_DATA, MavModeFlag};

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            base_mode: MavModeFlag::empty(),
            ..Default::default()
        })
    }

    #[test]
    fn sha256_matches_known_vectors() {
        let hex = |b: [u8; 32]| b.iter().map(|x| format!("{x:02x}")).collect::<String>();
        assert_eq!(
            hex(sha256(b"")),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
        assert_eq!(
            hex(sha256(b"abc")),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        let long = vec![b'a'; 1000];
        assert_eq!(
            hex(sha256(&long)),
            "41edece42d63e8d9bf515a9ba6932e1c20cbc9f5a5d134645adb5db1b9737ea3"
        );
    }

    #[test]
    fn signed_frames_round_trip_and_replays_are_rejected() {
        let key = sha256(b"deck");
        let mut enc = Encoder::new(255, 190, Some(Signing::new(key, 1)));
        let mut dec = Decoder::new(Some(Signing::new(key, 0)));
        let mut buf = Vec::new();
        enc.encode(&heartbeat(), &mut buf);
        let mut out = Vec::new();
        dec.decode(&buf, &mut out);
        assert_eq!(out.len(), 1);
        assert!(out[0].signed);
        // The same frame again: a replay.
        dec.decode(&buf, &mut out);
        assert_eq!((out.len(), dec.stats.replayed), (1, 1));
        // Tampered payload.
        enc.encode(&heartbeat(), &mut buf);
        buf[12] ^= 1;
        dec.decode(&buf, &mut out);
        assert_eq!(out.len(), 1);
        // Wrong key.
        let mut other = Encoder::new(255, 190, Some(Signing::new(sha256(b"other"), 1)));
        other.encode(&heartbeat(), &mut buf);
        dec.decode(&buf, &mut out);
        assert_eq!(dec.stats.bad_signature, 1);
        // Unsigned.
        let mut plain = Encoder::new(255, 190, None);
        plain.encode(&heartbeat(), &mut buf);
        dec.decode(&buf, &mut out);
        assert_eq!(dec.stats.unsigned_rejected, 1);
        assert_eq!(out.len(), 1);
    }

    /// A COMMAND_LONG from (255, 190) to (1, 191) with any command id: encoded with a stand-in,
    /// its command bytes replaced, the checksum recomputed and the frame signed when asked.
    fn command_long_with_id(id: u16, signing: Option<&mut Signing>) -> Vec<u8> {
        use mavlink::dialects::common::COMMAND_LONG_DATA;
        let m = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_USER_1,
            target_system: 1,
            target_component: 191,
            param1: 2.5,
            ..Default::default()
        });
        let header = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 7,
        };
        let mut raw = MAVLinkV2MessageRaw::new();
        match signing {
            Some(_) => raw.serialize_message_for_signing(header, &m),
            None => raw.serialize_message(header, &m),
        }
        let len = raw.payload_length() as usize;
        let f = raw.as_mut_slice();
        f[10 + 28..10 + 30].copy_from_slice(&id.to_le_bytes());
        let crc = mavlink::calculate_crc(&f[1..10 + len], MavMessage::extra_crc(76));
        f[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
        if let Some(s) = signing {
            s.sign(&mut raw);
        }
        raw.raw_bytes().to_vec()
    }

    /// Why: the command protocol answers every command, and a ground station sending an id our
    /// dialect does not know (42000, 0, 65535) otherwise waits for an ACK that never comes,
    /// retrying. What: the decoder hands such a signed COMMAND_LONG on with its id, targets and
    /// sender; the ACK the encoder writes for it carries that id and `MAV_RESULT_UNSUPPORTED`,
    /// with a valid checksum and signature (our decoder checks both before it fails to parse
    /// the id, counting a bad payload and no bad signature); unsigned, it is refused as any.
    #[test]
    fn commands_of_unknown_ids_are_decoded_raw_and_answered_with_their_id() {
        let key = sha256(b"deck");
        let mut gcs_signing = Signing::new(key, 4);
        let mut dec = Decoder::new(Some(Signing::new(key, 0)));
        let mut out = Vec::new();
        for id in [42000u16, 0, 65535] {
            dec.decode(&command_long_with_id(id, Some(&mut gcs_signing)), &mut out);
            let got = dec.take_unknown_commands();
            assert_eq!(got.len(), 1, "{id}: {:?}", dec.stats);
            let c = got[0];
            assert_eq!(
                (c.command, c.target_system, c.target_component, c.signed),
                (id, 1, 191, true)
            );
            assert_eq!((c.header.system_id, c.header.component_id), (255, 190));

            let mut enc = Encoder::new(1, 191, Some(Signing::new(key, 5)));
            let mut buf = Vec::new();
            enc.encode_command_ack(&c, MavResult::MAV_RESULT_UNSUPPORTED, &mut buf);
            assert_eq!(buf[7..10], [77, 0, 0], "COMMAND_ACK");
            assert_eq!(u16::from_le_bytes([buf[10], buf[11]]), id);
            assert_eq!(buf[12], MavResult::MAV_RESULT_UNSUPPORTED as u8);
            assert!(frame_crc_ok(&buf));
            let mut gcs_dec = Decoder::new(Some(Signing::new(key, 0)));
            gcs_dec.decode(&buf, &mut out);
            let s = gcs_dec.stats;
            let known = MavCmd::MAV_CMD_USER_1 as u16;
            // Our own dialect cannot hold the id either, except for a known one.
            assert_eq!(
                (s.bad_signature, s.bad_payloads),
                (0, u64::from(id != known))
            );
        }
        assert!(out.is_empty());
        assert_eq!(dec.stats.unknown_commands, 3);
        dec.decode(&command_long_with_id(42000, None), &mut out);
        assert!(dec.take_unknown_commands().is_empty());
        assert_eq!(dec.stats.unsigned_rejected, 1);
    }

    #[test]
    fn a_wrong_wall_clock_never_reuses_a_timestamp() {
        let dir = std::env::temp_dir().join(format!("deckland-signing-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("clock");
        // A previous boot signed up to far in the future of this wall clock.
        let far = wall_ticks().unwrap() + 10_000_000_000;
        std::fs::write(&p, format!("{far} 0\n")).unwrap();
        let key = sha256(b"k");
        let mut enc = Encoder::new(
            1,
            191,
            Some(Signing::new(key, 2).with_persistence(p.clone())),
        );
        let mut buf = Vec::new();
        enc.encode(&heartbeat(), &mut buf);
        // Signature block after header (10), payload and CRC (2): link id, 6-byte timestamp.
        let at = 10 + buf[1] as usize + 2 + 1;
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&buf[at..at + 6]);
        let raw_ts = u64::from_le_bytes(ts);
        assert!(raw_ts > far, "{raw_ts} ≤ {far}");
    }

    /// Why: the signing timestamp is 48 bits; a `.clock` holding 2⁴⁸ or more (hand-edited, or
    /// written by a wall clock past 2104) would wrap every timestamp sent. What: such a value is
    /// ignored (with a warning), and what is signed next is dated by the wall clock, in range.
    #[test]
    fn a_clock_file_beyond_48_bits_is_ignored() {
        let dir = std::env::temp_dir().join(format!("deckland-signing48-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("clock");
        std::fs::write(&p, format!("{} {}\n1 2 3 {}\n", 1u64 << 48, 5, u64::MAX)).unwrap();
        let s = Signing::new(sha256(b"k"), 2).with_persistence(p.clone());
        assert!(s.tx_mark < TIMESTAMP_LIMIT && s.streams.is_empty());
        let now = wall_ticks().unwrap();
        assert!(s.clock() >= now && s.clock() < now + 100_000_000);
    }

    /// Why (issue 16, item 9): one validly signed frame dated a year ahead (a ground station
    /// whose clock was wrong, then corrected) raised the newest-received mark so far that every
    /// new stream of the correct ground station was "stale" for the rest of the flight. What: a
    /// frame more than an hour ahead of a plausible wall clock is accepted by its stream but
    /// counted (`future`), and no frame raises the mark past the wall clock; the correct
    /// station's next stream is accepted.
    #[test]
    fn a_frame_dated_far_ahead_locks_no_ground_station_out() {
        let dir = std::env::temp_dir().join(format!("deckland-future-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("clock");
        let year = 365 * 24 * 3600 * 100_000u64;
        std::fs::write(&p, format!("{} 0\n", wall_ticks().unwrap() + year)).unwrap();
        let key = sha256(b"k");
        let mut ahead = Encoder::new(255, 190, Some(Signing::new(key, 7).with_persistence(p)));
        let mut dec = Decoder::new(Some(Signing::new(key, 0)));
        let (mut buf, mut out) = (Vec::new(), Vec::new());
        ahead.encode(&heartbeat(), &mut buf);
        dec.decode(&buf, &mut out);
        assert_eq!(out.len(), 1, "{:?}", dec.stats);
        assert_eq!(dec.stats.future, 1);
        out.clear();
        // The correct ground station, on another link id (a new stream).
        let mut correct = Encoder::new(255, 190, Some(Signing::new(key, 8)));
        correct.encode(&heartbeat(), &mut buf);
        dec.decode(&buf, &mut out);
        assert_eq!(out.len(), 1, "{:?}", dec.stats);
        assert_eq!(dec.stats.stale, 0);
    }

    /// Why (issue 16, item 13): a datagram whose frame failed its CRC was counted as an empty
    /// datagram, hiding a noisy link among garbage. What: our CRC of a valid frame matches the
    /// encoder's (none counted), a frame with a payload byte flipped counts as `bad_crc` and not
    /// as an empty datagram, and garbage still counts as empty.
    #[test]
    fn crc_failures_are_counted_as_such() {
        let mut enc = Encoder::new(1, 1, None);
        let mut dec = Decoder::new(None);
        let (mut buf, mut out) = (Vec::new(), Vec::new());
        enc.encode(&heartbeat(), &mut buf);
        assert_eq!(crc_failures(&buf), 0);
        dec.decode(&buf, &mut out);
        assert_eq!(out.len(), 1);
        buf[12] ^= 0x40;
        dec.decode(&buf, &mut out);
        assert_eq!(
            (dec.stats.bad_crc, dec.stats.empty_datagrams),
            (1, 0),
            "{:?}",
            dec.stats
        );
        dec.decode(b"not mavlink at all", &mut out);
        assert_eq!((dec.stats.bad_crc, dec.stats.empty_datagrams), (1, 1));
    }

    #[test]
    fn a_stream_split_anywhere_yields_every_frame() {
        let mut enc = Encoder::new(1, 1, None);
        let mut stream = Vec::new();
        let mut buf = Vec::new();
        for k in 0..50u8 {
            stream.extend_from_slice(&[k, 0xFD, 0xFE]); // garbage, with magic bytes
            enc.encode(&heartbeat(), &mut buf);
            stream.extend_from_slice(&buf);
        }
        // A magic byte in garbage declares a length that is waited for: traffic that follows
        // (a serial link keeps streaming) releases the frames behind it.
        for _ in 0..30 {
            enc.encode(&heartbeat(), &mut buf);
            stream.extend_from_slice(&buf);
        }
        for chunk in [1, 2, 7, 64, 1000] {
            let mut d = StreamDecoder::new(None);
            let mut out = Vec::new();
            for c in stream.chunks(chunk) {
                d.push(c, &mut out);
            }
            assert!(out.len() >= 50, "chunks of {chunk}: {}", out.len());
            assert!(d.skipped >= 100);
        }
    }

    #[test]
    fn garbage_and_fragments_cost_only_their_datagram() {
        let mut enc = Encoder::new(1, 1, None);
        let mut dec = Decoder::new(None);
        let mut buf = Vec::new();
        enc.encode(&heartbeat(), &mut buf);
        let mut out = Vec::new();
        dec.decode(&buf[..3], &mut out);
        dec.decode(&[0xfd, 0xff, 0, 0, 0, 1], &mut out);
        dec.decode(&[], &mut out);
        dec.decode(&buf, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(dec.stats.empty_datagrams, 3);
        // Two frames in one datagram, garbage between.
        let mut two = buf.clone();
        two.extend_from_slice(&[1, 2, 3, 0xfd]);
        two.extend_from_slice(&buf);
        dec.decode(&two, &mut out);
        assert_eq!(out.len(), 3);
    }
}
