//! `deckland campaign`: many landings through the actor application, each with its own seed and
//! (optionally) a random fault plan, in parallel across cores; `campaign.json` sums them up.

use std::path::{Path, PathBuf};

use anyhow::Context;
use deckland_models::world::faults::{FaultPlan, RandomFaultConfig, random_plan};
use deckland_models::world::runner::{Outcome, RunOptions};
use deckland_models::world::scenario::Scenario;
use rayon::prelude::*;
use serde::Serialize;

use crate::app::supervision::SupervisionConfig;
use crate::app::{ActorRunOptions, run_actors};

/// Which faults each run gets.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum FaultChoice {
    None,
    Random(RandomFaultConfig),
    Plan(FaultPlan),
}

impl FaultChoice {
    pub fn parse(arg: &str) -> anyhow::Result<Self> {
        Ok(match arg {
            "none" => FaultChoice::None,
            "random" => FaultChoice::Random(RandomFaultConfig::default()),
            path => FaultChoice::Plan(crate::sim::load_faults(Path::new(path))?),
        })
    }

    fn plan(&self, seed: u64) -> FaultPlan {
        match self {
            FaultChoice::None => FaultPlan::default(),
            FaultChoice::Random(cfg) => random_plan(seed, cfg),
            FaultChoice::Plan(p) => p.clone(),
        }
    }
}

/// One run of a campaign.
#[derive(Clone, Debug, Serialize)]
pub struct RunLine {
    pub seed: u64,
    pub outcome: Outcome,
    pub safe: bool,
    pub faults: usize,
    pub restarts: u64,
    pub lost_messages: u64,
    pub time_to_touchdown: Option<f64>,
}

/// `campaign.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Campaign {
    pub scenario: String,
    pub runs: u64,
    pub landed: u64,
    pub aborted: u64,
    pub crashed: u64,
    pub timeout: u64,
    /// Touchdowns outside the safe criteria, and crashes.
    #[serde(rename = "unsafe")]
    pub unsafe_runs: u64,
    pub restarts: u64,
    /// 99th percentile of the restart latency (failure to the next message handled), virtual s.
    pub restart_latency_p99_s: f64,
    pub restart_latency_p50_s: f64,
    pub lost_messages: u64,
    pub wall_s: f64,
    pub per_run: Vec<RunLine>,
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let i = ((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1);
    v[i]
}

/// Flies the campaign.
pub fn run(
    sc: &Scenario,
    sup: &SupervisionConfig,
    faults: &FaultChoice,
    indices: std::ops::Range<u64>,
    seed: u64,
    jobs: Option<usize>,
    progress: bool,
) -> anyhow::Result<Campaign> {
    let runs = indices.end.saturating_sub(indices.start);
    let started = std::time::Instant::now();
    let bar = progress.then(|| {
        let b = indicatif::ProgressBar::new(runs);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} runs, {elapsed} ({eta} left)",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.unwrap_or(0))
        .build()
        .context("thread pool")?;
    let results: Vec<anyhow::Result<(RunLine, Vec<f64>)>> = pool.install(|| {
        indices
            .into_par_iter()
            .map(|i| {
                let s = seed * 100_000 + i;
                let plan = faults.plan(s);
                let o = ActorRunOptions {
                    run: RunOptions {
                        seed: s,
                        record: false,
                        keep_commands: false,
                    },
                    faults: plan.clone(),
                    supervision: sup.clone(),
                    realtime: false,
                };
                let r = run_actors(sc, &o).with_context(|| format!("run {i} (seed {s})"))?;
                if let Some(b) = &bar {
                    b.inc(1);
                }
                let sm = &r.result.summary;
                Ok((
                    RunLine {
                        seed: s,
                        outcome: sm.outcome,
                        safe: sm.safe,
                        faults: plan.faults.len(),
                        restarts: r.restarts,
                        lost_messages: r.lost_messages,
                        time_to_touchdown: sm.time_to_touchdown,
                    },
                    r.restart_latencies,
                ))
            })
            .collect()
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let mut per_run = Vec::new();
    let mut latencies = Vec::new();
    for r in results {
        let (line, lat) = r?;
        per_run.push(line);
        latencies.extend(lat);
    }
    let count = |o: Outcome| per_run.iter().filter(|r| r.outcome == o).count() as u64;
    Ok(Campaign {
        scenario: sc.name.clone(),
        runs,
        landed: count(Outcome::Landed),
        aborted: count(Outcome::Aborted),
        crashed: count(Outcome::Crashed),
        timeout: count(Outcome::Timeout),
        unsafe_runs: per_run
            .iter()
            .filter(|r| r.outcome == Outcome::Crashed || (r.outcome == Outcome::Landed && !r.safe))
            .count() as u64,
        restarts: per_run.iter().map(|r| r.restarts).sum(),
        restart_latency_p99_s: percentile(&mut latencies, 0.99),
        restart_latency_p50_s: percentile(&mut latencies, 0.5),
        lost_messages: per_run.iter().map(|r| r.lost_messages).sum(),
        wall_s: started.elapsed().as_secs_f64(),
        per_run,
    })
}

/// Writes `DIR/campaign.json`.
pub fn write(dir: &Path, c: &Campaign) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join("campaign.json");
    std::fs::write(&path, serde_json::to_string_pretty(c)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}

pub fn human(c: &Campaign) -> String {
    format!(
        "{} runs of {}: {} landed, {} aborted, {} crashed, {} timed out; {} unsafe; {} restarts (latency p50 {:.4} s, p99 {:.4} s); {} messages lost; {:.1} s",
        c.runs,
        c.scenario,
        c.landed,
        c.aborted,
        c.crashed,
        c.timeout,
        c.unsafe_runs,
        c.restarts,
        c.restart_latency_p50_s,
        c.restart_latency_p99_s,
        c.lost_messages,
        c.wall_s
    )
}
