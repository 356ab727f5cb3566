//! `deckland sim`: one simulated landing through the runner asked for (the lockstep loop, the
//! actors, or the actors in real time), its human summary, `summary.json`, `timeseries.csv` and
//! the flight log `flight.mcap`.

use std::fmt::Write as _;
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use deckland_flight::types::NX;
use deckland_world::faults::FaultPlan;
use deckland_world::runner::{Record, RunOptions, RunResult, Summary};
use deckland_world::scenario::Scenario;

use crate::simulated::{ActorRunOptions, run_actors};
use deckland_onboard::app::supervision::SupervisionConfig;
use deckland_onboard::flightlog::{FlightLog, LogHeader, SupervisionEvent, WorldRow, tag};

/// Where a run's files went.
#[derive(Clone, Debug)]
pub struct Written {
    pub summary: PathBuf,
    pub timeseries: PathBuf,
    pub rows: usize,
    /// The MCAP flight log and its message count.
    pub log: PathBuf,
    pub log_messages: u64,
}

/// Which runner flies the scenario.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Runner {
    /// The actix application in virtual time.
    Actors,
    /// The actix application in real time (as it flies).
    Realtime,
    /// The single-threaded lockstep loop.
    Lockstep,
}

/// A flight and what supervision did in it (none on the lockstep loop).
pub struct Flown {
    pub result: RunResult,
    pub restarts: u64,
    pub lost_messages: u64,
    /// Clock seconds from each failure to the failed actor's next handled message.
    pub restart_latencies: Vec<f64>,
    /// Each failure and what supervision made of it.
    pub supervision: Vec<SupervisionEvent>,
}

/// Flies one landing with `opts` through `runner`, with a fault plan.
pub fn fly_runner(
    scenario: &Scenario,
    opts: RunOptions,
    runner: Runner,
    faults: &FaultPlan,
    supervision: &SupervisionConfig,
) -> anyhow::Result<Flown> {
    match runner {
        Runner::Lockstep => {
            if faults.faults.iter().any(|f| f.target.is_actor()) {
                anyhow::bail!("actor faults need `--runner actors`");
            }
            let result = crate::simulated::lockstep(scenario, opts, faults)
                .with_context(|| format!("scenario `{}` cannot be flown", scenario.name))?
                .run();
            Ok(Flown {
                result,
                restarts: 0,
                lost_messages: 0,
                restart_latencies: Vec::new(),
                supervision: Vec::new(),
            })
        }
        Runner::Actors | Runner::Realtime => {
            let o = ActorRunOptions {
                run: opts,
                faults: faults.clone(),
                supervision: supervision.clone(),
                realtime: runner == Runner::Realtime,
            };
            let r = run_actors(scenario, &o)
                .with_context(|| format!("scenario `{}` cannot be flown", scenario.name))?;
            Ok(Flown {
                result: r.result,
                restarts: r.restarts,
                lost_messages: r.lost_messages,
                restart_latencies: r.restart_latencies,
                supervision: r.failures.iter().map(SupervisionEvent::from).collect(),
            })
        }
    }
}

/// Reads a fault plan from a TOML file.
pub fn load_faults(path: &Path) -> anyhow::Result<FaultPlan> {
    let text =
        fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let plan: FaultPlan =
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    plan.validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(plan)
}

/// A recorded row as the flight log's world channels carry it.
pub fn world_row(r: &Record) -> WorldRow<'_> {
    WorldRow {
        t: r.t,
        phase: r.phase,
        truth: &r.truth,
        estimate_valid: r.estimate.is_some(),
        setpoint: r.setpoint.as_ref(),
        command: &r.command,
        vehicle_position: &r.vehicle_position,
        deck_position: &r.deck_position,
    }
}

/// Writes `summary.json`, `timeseries.csv` and the flight log `flight.mcap` into `dir` (created
/// if missing).
pub fn write_outputs(
    dir: &Path,
    result: &RunResult,
    header: LogHeader,
    faults: &FaultPlan,
    supervision: &[SupervisionEvent],
) -> anyhow::Result<Written> {
    fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let summary = dir.join("summary.json");
    let timeseries = dir.join("timeseries.csv");
    let log = dir.join("flight.mcap");
    // A summary from an earlier run in this directory must not outlive a failure of this one.
    match fs::remove_file(&summary) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e).with_context(|| format!("cannot replace {}", summary.display())),
    }
    let partial = |p: &Path| {
        p.with_extension(format!(
            "{}.partial",
            p.extension().and_then(|e| e.to_str()).unwrap_or("")
        ))
    };
    let (summary_tmp, timeseries_tmp, log_tmp) =
        (partial(&summary), partial(&timeseries), partial(&log));
    let written = (|| -> anyhow::Result<u64> {
        let mut json = serde_json::to_string_pretty(&result.summary)
            .context("cannot serialize the summary")?;
        json.push('\n');
        let mut f = File::create(&summary_tmp)
            .with_context(|| format!("cannot create {}", summary_tmp.display()))?;
        f.write_all(json.as_bytes())
            .and_then(|()| f.sync_all())
            .with_context(|| format!("cannot write {}", summary_tmp.display()))?;
        let file = File::create(&timeseries_tmp)
            .with_context(|| format!("cannot create {}", timeseries_tmp.display()))?;
        let mut w = BufWriter::new(file);
        crate::timeseries::write_csv(&mut w, &result.series)
            .and_then(|()| w.flush())
            .and_then(|()| w.get_ref().sync_all())
            .with_context(|| format!("cannot write {}", timeseries_tmp.display()))?;
        let n = deckland_onboard::flightlog::write(
            &log_tmp,
            &FlightLog {
                header,
                series: &result.series.iter().map(world_row).collect::<Vec<_>>(),
                trace: &result.trace,
                phase_events: &result.summary.phase_events,
                supervision,
                faults: &crate::simulated::faults::logged(faults),
                summary: serde_json::to_value(&result.summary).ok(),
            },
        )?;
        // Whole: in place, the summary last, so that a summary means every output is there.
        for (tmp, path) in [
            (&timeseries_tmp, &timeseries),
            (&log_tmp, &log),
            (&summary_tmp, &summary),
        ] {
            fs::rename(tmp, path).with_context(|| format!("cannot write {}", path.display()))?;
        }
        Ok(n)
    })();
    let log_messages = match written {
        Ok(n) => n,
        Err(e) => {
            for tmp in [&summary_tmp, &timeseries_tmp, &log_tmp] {
                let _ = fs::remove_file(tmp);
            }
            return Err(e);
        }
    };
    Ok(Written {
        summary,
        timeseries,
        rows: result.series.len(),
        log,
        log_messages,
    })
}

/// The short human summary `deckland sim` prints.
pub fn human_summary(s: &Summary) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "scenario {} (seed {}), {:.2} s simulated",
        s.scenario, s.seed, s.sim_time
    );
    let _ = writeln!(
        o,
        "outcome: {} ({}), {} retries, {} actor restarts, {} messages lost",
        tag(&s.outcome),
        if s.safe { "safe" } else { "NOT safe" },
        s.retries,
        s.restarts,
        s.lost_messages
    );
    match &s.touchdown {
        Some(td) => {
            let v = td.rel_velocity;
            let _ = writeln!(
                o,
                "touchdown at t = {:.2} s{}: velocity relative to deck [{:+.3}, {:+.3}, {:+.3}] m/s \
                 (vertical {:.3}, horizontal {:.3}), miss {:.1} cm, tilt {:.2} deg{}",
                td.t,
                s.time_to_touchdown
                    .map_or(String::new(), |t| format!(" ({t:.2} s after autonomy on)")),
                v[0],
                v[1],
                v[2],
                v[2].abs(),
                v[0].hypot(v[1]),
                td.miss * 100.0,
                td.tilt.to_degrees(),
                if td.on_deck { "" } else { ", OFF the deck" }
            );
        }
        None => {
            let _ = writeln!(o, "no touchdown");
        }
    }
    if let Some(e) = &s.error_at_touchdown {
        let _ = writeln!(
            o,
            "estimate error at touchdown: position {:.2} cm, attitude {:.3} deg",
            e.position * 100.0,
            e.attitude.to_degrees()
        );
    }
    if let Some(e) = &s.estimate_rms {
        let _ = writeln!(
            o,
            "RMS estimate error while tracking: position {:.2} cm, attitude {:.3} deg",
            e.position * 100.0,
            e.attitude.to_degrees()
        );
    }
    let v = &s.vision;
    if v.image_frames > 0 {
        let b = &v.blobs;
        let _ = writeln!(
            o,
            "vision: {} images, {} rejected whole; {} blobs: {} kept, {} rejected (area {}, shape {}, \
             border {}), {} over the cap",
            v.image_frames,
            v.rejected_frames,
            b.contours,
            v.detections,
            b.rejected_area + b.rejected_shape + b.rejected_border,
            b.rejected_area,
            b.rejected_shape,
            b.rejected_border,
            b.dropped_over_cap
        );
    }
    match s.nees_mean {
        Some(n) => {
            let _ = writeln!(
                o,
                "NEES mean {n:.2} over {} samples ({NX} states)",
                s.nees_samples
            );
        }
        None => {
            let _ = writeln!(o, "NEES mean: no samples");
        }
    }
    let _ = writeln!(o, "phase events:");
    if s.phase_events.is_empty() {
        let _ = writeln!(o, "  (none)");
    }
    for e in &s.phase_events {
        let _ = writeln!(
            o,
            "  {:8.3} s  {} -> {} ({})",
            e.t,
            e.from.name(),
            e.to.name(),
            tag(&e.reason)
        );
    }
    o
}
