//! `deckland replay LOG.mcap`: the flight stack re-run on a flight log's inputs, checked against
//! the log's ticks bit for bit.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, anyhow, bail};
use deckland_flight::trace::{Replay, TickOutput, compare};

use deckland_onboard::flightlog;

/// Replays `log`; with `config`, on that scenario's flight configuration instead of the
/// logged one. Writes the replayed ticks to `out` if given.
pub fn run(log: &Path, config: Option<&str>, out: Option<&Path>) -> anyhow::Result<()> {
    let read = flightlog::read(log)?;
    let (flight, source) = match config {
        Some(c) => (
            crate::config::load_scenario(c)?.flight_config(),
            format!("the flight configuration of `{c}`"),
        ),
        None => (
            read.flight.clone().ok_or_else(|| {
                anyhow!(
                    "{}: written by `{}`, which ran no flight stack: nothing to replay",
                    log.display(),
                    read.program
                )
            })?,
            "the logged flight configuration".into(),
        ),
    };
    let tr = &read.trace;
    if let Some(why) = &read.truncated {
        println!(
            "{}: cut off {why}; replaying the {} ticks logged before",
            log.display(),
            tr.ticks.len()
        );
    }
    if tr.ticks.is_empty() {
        bail!("{}: no ticks logged (/command is empty)", log.display());
    }
    let started = std::time::Instant::now();
    let run = Replay::new(&flight)
        .with_context(|| format!("{}: {source}", log.display()))?
        .run(&tr.estimator, &tr.guidance, &tr.ticks);
    let wall = started.elapsed().as_secs_f64();
    if let Some(p) = out {
        write_ticks(p, &run.ticks)?;
    }
    println!(
        "{}: {} log of `{}` (seed {}, {} runner); replayed {} estimator inputs ({} IMU samples \
         rejected) and {} guidance inputs on {source} in {:.3} s: {} ticks",
        log.display(),
        read.program,
        read.scenario,
        read.seed.map_or("-".into(), |s| s.to_string()),
        read.runner,
        tr.estimator.len(),
        run.imu_rejected,
        tr.guidance.len(),
        wall,
        run.ticks.len()
    );
    if let Some(e) = &run.error {
        bail!("replay stopped: {e}");
    }
    match compare(&tr.ticks, &run.ticks) {
        Ok(a) => {
            println!(
                "{} logged ticks reproduced bit for bit: estimates, σ, phases and commands{}",
                a.equal,
                if a.not_logged > 0 {
                    format!(
                        " ({} replayed ticks are not in the log: {})",
                        a.not_logged,
                        if read.truncated.is_some() {
                            "lost on the way, or past the cut"
                        } else {
                            "lost on the way"
                        }
                    )
                } else {
                    String::new()
                }
            );
            Ok(())
        }
        Err(m) if config.is_some() => {
            println!("differs from the log (expected with --config): {m}");
            Ok(())
        }
        Err(m) => Err(anyhow!("replay differs from the log: {m}")),
    }
}

fn write_ticks(path: &Path, ticks: &[TickOutput]) -> anyhow::Result<()> {
    let mut s = String::from("t,phase,cmd_mode,cmd_thrust,cmd_roll,cmd_pitch,cmd_yaw");
    for n in deckland_flight::types::STATE_NAMES {
        let _ = write!(s, ",est_{n}");
    }
    s.push('\n');
    for k in ticks {
        let c = &k.command;
        let _ = write!(
            s,
            "{},{},{},{},{},{},{}",
            k.t,
            k.phase.name(),
            deckland_onboard::flightlog::tag(&c.mode),
            c.thrust,
            c.roll,
            c.pitch,
            c.yaw
        );
        match &k.estimate {
            Some(e) => e.iter().for_each(|v| {
                let _ = write!(s, ",{v}");
            }),
            None => s.push_str(&",".repeat(12)),
        }
        s.push('\n');
    }
    std::fs::write(path, s).with_context(|| format!("cannot write {}", path.display()))
}
