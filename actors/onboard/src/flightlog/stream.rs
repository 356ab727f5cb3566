//! A flight log written as the flight goes (`deckland fly`), on a thread of its own.

use std::path::Path;

use anyhow::{Context, anyhow};
use deckland_flight::phases::PhaseEvent;
use deckland_flight::trace::{EstimatorEvent, GuidanceEvent, TickOutput};
use serde_json::Value;

use super::contents::{LogHeader, LoggedFault, SupervisionEvent};
use super::writer::{LogWriter, STREAM_CHUNK};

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
