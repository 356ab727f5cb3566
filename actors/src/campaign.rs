//! `deckland campaign`: many landings, each with its own seed (start state, deck-motion phase,
//! sensor noise, gusts and the per-run mean wind of the scenario's spreads) and optionally a
//! random fault plan, in parallel across cores. `campaign.json` sums them up and `runs.csv`
//! lists them. A campaign splits into shards (`--shard I/N`: contiguous blocks of its runs), for
//! the array jobs of a cluster scheduler; `deckland campaign merge` joins the shards' outputs
//! into what the whole campaign would have written. With `--series` every run is recorded and
//! its time series, thinned to [`SERIES_RATE_HZ`], goes to `series/run-NNNNNN.csv` (the columns
//! of `timeseries.csv`), for `deckland report`; `merge` copies the shards' series over.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use deckland_world::deck::DeckMotionConfig;
use deckland_world::faults::{FaultPlan, RandomFaultConfig, random_plan};
use deckland_world::runner::Outcome;
use deckland_world::scenario::Scenario;
use deckland_world::vehicle::{InnerLoop, VehicleConfig};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::sim::Runner;
use deckland_onboard::app::supervision::SupervisionConfig;
use deckland_onboard::stats::percentile;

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

    /// How `campaign.json` names the choice.
    fn label(&self) -> String {
        match self {
            FaultChoice::None => "none".into(),
            FaultChoice::Random(_) => "random".into(),
            FaultChoice::Plan(p) => format!("plan of {} faults", p.faults.len()),
        }
    }
}

/// Shard `index` of `count` (1-based): a contiguous block of the campaign's runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: u64,
    pub count: u64,
}

impl Shard {
    /// `I/N` with 1 ≤ I ≤ N.
    pub fn parse(arg: &str) -> anyhow::Result<Self> {
        let (i, n) = arg
            .split_once('/')
            .with_context(|| format!("--shard {arg}: expected I/N, e.g. 3/16"))?;
        let (index, count): (u64, u64) = (
            i.trim()
                .parse()
                .with_context(|| format!("--shard {arg}: I"))?,
            n.trim()
                .parse()
                .with_context(|| format!("--shard {arg}: N"))?,
        );
        if count == 0 || index == 0 || index > count {
            bail!("--shard {arg}: need 1 <= I <= N");
        }
        Ok(Shard { index, count })
    }

    /// This shard's runs of the runs `first..first + runs`.
    pub fn range(&self, first: u64, runs: u64) -> std::ops::Range<u64> {
        let at = |k: u64| first + (runs as u128 * k as u128 / self.count as u128) as u64;
        at(self.index - 1)..at(self.index)
    }
}

/// What a campaign is: everything but its runs. Shards of one campaign share it.
#[derive(Clone, Debug)]
pub struct CampaignSpec<'a> {
    pub scenario: &'a Scenario,
    pub supervision: &'a SupervisionConfig,
    pub faults: &'a FaultChoice,
    /// Run `i` flies seed `seed·100000 + i`.
    pub seed: u64,
    pub first: u64,
    pub runs: u64,
    pub shard: Option<Shard>,
    pub jobs: Option<usize>,
    pub runner: Runner,
    pub progress: bool,
    /// Record every run and write its thinned time series into this directory
    /// (`run-NNNNNN.csv`); `None` flies unrecorded (fast).
    pub series: Option<&'a Path>,
}

/// The rate the per-run series of `campaign --series` are thinned to, Hz.
pub const SERIES_RATE_HZ: f64 = 10.0;

/// The file name of run `index`'s series in a campaign's `series/` directory.
pub fn series_file(index: u64) -> String {
    format!("run-{index:06}.csv")
}

/// The records kept when thinning to `rate_hz`: the first, every one at least `1/rate_hz`
/// after the last kept, and the last (the touchdown).
pub fn thin(series: &[deckland_world::runner::Record], rate_hz: f64) -> Vec<usize> {
    let dt = 1.0 / rate_hz;
    let mut kept: Vec<usize> = Vec::new();
    let mut last = f64::NEG_INFINITY;
    for (i, r) in series.iter().enumerate() {
        // A little slack so that a 50 Hz series keeps every fifth row.
        if r.t >= last + dt - 1e-6 {
            kept.push(i);
            last = r.t;
        }
    }
    if let Some(end) = series.len().checked_sub(1)
        && kept.last() != Some(&end)
    {
        kept.push(end);
    }
    kept
}

/// Writes run `index`'s thinned series into `dir`.
fn write_series(
    dir: &Path,
    index: u64,
    series: &[deckland_world::runner::Record],
) -> anyhow::Result<()> {
    let path = dir.join(series_file(index));
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(&path)
            .with_context(|| format!("cannot create {}", path.display()))?,
    );
    let mut body = crate::timeseries::csv_header().join(",");
    body.push('\n');
    w.write_all(body.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))?;
    for i in thin(series, SERIES_RATE_HZ) {
        writeln!(w, "{}", crate::timeseries::csv_row(&series[i]))
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    w.flush()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// One run of a campaign.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunLine {
    pub index: u64,
    pub seed: u64,
    pub outcome: Outcome,
    pub safe: bool,
    pub faults: usize,
    pub restarts: u64,
    pub lost_messages: u64,
    pub time_to_touchdown: Option<f64>,
    /// At contact, relative to the deck: vertical and horizontal speed (m/s), miss (m), tilt
    /// (deg).
    pub vertical_speed: Option<f64>,
    pub horizontal_speed: Option<f64>,
    pub miss: Option<f64>,
    pub tilt_deg: Option<f64>,
    /// Estimate error at touchdown (m, rad) and RMS over the flight.
    pub error_at_touchdown_position: Option<f64>,
    pub error_at_touchdown_attitude: Option<f64>,
    pub estimate_rms_position: Option<f64>,
    pub estimate_rms_attitude: Option<f64>,
    /// Failure to the next message handled, for each restart, virtual s.
    pub restart_latencies_s: Vec<f64>,
}

/// `campaign.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Campaign {
    pub scenario: String,
    /// SHA-256 of the scenario as flown (TOML): shards merge only with the same.
    pub scenario_sha256: String,
    pub campaign_seed: u64,
    pub faults: String,
    pub runner: String,
    pub camera: String,
    /// The whole campaign's runs `first..first + total_runs`.
    pub first: u64,
    pub total_runs: u64,
    /// `I/N` when this is one shard.
    pub shard: Option<String>,
    /// The runs here: `[start, end)`.
    pub indices: [u64; 2],
    pub runs: u64,
    pub landed: u64,
    pub aborted: u64,
    pub crashed: u64,
    pub timeout: u64,
    /// Touchdowns outside the safe criteria, and crashes.
    #[serde(rename = "unsafe")]
    pub unsafe_runs: u64,
    /// Safe landings over runs.
    pub success_rate: f64,
    pub vertical_speed_mean: Option<f64>,
    pub vertical_speed_max: Option<f64>,
    pub miss_mean: Option<f64>,
    pub miss_p95: Option<f64>,
    pub restarts: u64,
    /// 99th percentile of the restart latency (failure to the next message handled), virtual s.
    pub restart_latency_p99_s: f64,
    pub restart_latency_p50_s: f64,
    pub lost_messages: u64,
    /// Whether each run's thinned time series is in `series/` (`campaign --series`).
    #[serde(default)]
    pub series: bool,
    /// Wall time of the runs (summed over shards when merged), s.
    pub wall_s: f64,
    pub per_run: Vec<RunLine>,
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Most runs one invocation flies: each keeps its line in memory (about 200 bytes) until the
/// campaign is written, so more would be refused by the allocator, not flown. Split a larger
/// campaign with `--shard` and join it with `campaign merge`.
pub const MAX_RUNS_PER_INVOCATION: u64 = 10_000_000;
/// Most parallel jobs: beyond a few per core they only add threads.
pub const MAX_JOBS_PER_CORE: usize = 4;

impl CampaignSpec<'_> {
    /// Refuses a campaign that cannot be flown as asked, with the reason.
    pub fn validate(&self) -> anyhow::Result<()> {
        if self.runs == 0 {
            anyhow::bail!("--runs 0: a campaign flies at least one run");
        }
        let last = self.first.checked_add(self.runs).ok_or_else(|| {
            anyhow::anyhow!(
                "--first {} with --runs {}: the run indices overflow",
                self.first,
                self.runs
            )
        })?;
        // Run i flies seed `seed·100000 + i`.
        self.seed
            .checked_mul(100_000)
            .and_then(|s| s.checked_add(last))
            .ok_or_else(|| {
                anyhow::anyhow!(
                    "--seed {} with runs up to {last}: the run seeds (seed·100000 + i) overflow",
                    self.seed
                )
            })?;
        let here = self.shard.map_or(self.runs, |s| {
            let r = s.range(self.first, self.runs);
            r.end - r.start
        });
        if here > MAX_RUNS_PER_INVOCATION {
            anyhow::bail!(
                "--runs {}: {here} runs in one invocation, more than {MAX_RUNS_PER_INVOCATION} \
                 (each keeps its result in memory); split it with --shard I/N and join the \
                 shards with `deckland campaign merge`",
                self.runs
            );
        }
        if let Some(j) = self.jobs {
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            if j == 0 || j > MAX_JOBS_PER_CORE * cores {
                anyhow::bail!(
                    "--jobs {j}: must be between 1 and {} ({MAX_JOBS_PER_CORE} per core on this \
                     machine's {cores})",
                    MAX_JOBS_PER_CORE * cores
                );
            }
        }
        Ok(())
    }
}

/// The metadata of a campaign's outputs, before the runs.
fn header(spec: &CampaignSpec) -> anyhow::Result<Campaign> {
    spec.validate()?;
    let sc = spec.scenario;
    let toml = toml::to_string(sc).context("scenario")?;
    let range = spec.shard.map_or(spec.first..spec.first + spec.runs, |s| {
        s.range(spec.first, spec.runs)
    });
    Ok(Campaign {
        scenario: sc.name.clone(),
        scenario_sha256: hex(&deckland_onboard::links::codec::sha256(toml.as_bytes())),
        campaign_seed: spec.seed,
        faults: spec.faults.label(),
        runner: deckland_onboard::flightlog::tag(&spec.runner),
        camera: deckland_onboard::flightlog::tag(&sc.sim.camera),
        first: spec.first,
        total_runs: spec.runs,
        shard: spec.shard.map(|s| format!("{}/{}", s.index, s.count)),
        indices: [range.start, range.end],
        runs: 0,
        landed: 0,
        aborted: 0,
        crashed: 0,
        timeout: 0,
        unsafe_runs: 0,
        success_rate: 0.0,
        vertical_speed_mean: None,
        vertical_speed_max: None,
        miss_mean: None,
        miss_p95: None,
        restarts: 0,
        restart_latency_p99_s: 0.0,
        restart_latency_p50_s: 0.0,
        lost_messages: 0,
        series: spec.series.is_some(),
        wall_s: 0.0,
        per_run: Vec::new(),
    })
}

/// Fills the sums of `c` from its runs (sorted by index).
fn summarize(c: &mut Campaign) {
    c.per_run.sort_by_key(|r| r.index);
    let p = &c.per_run;
    let count = |o: Outcome| p.iter().filter(|r| r.outcome == o).count() as u64;
    c.runs = p.len() as u64;
    c.landed = count(Outcome::Landed);
    c.aborted = count(Outcome::Aborted);
    c.crashed = count(Outcome::Crashed);
    c.timeout = count(Outcome::Timeout);
    c.unsafe_runs = p
        .iter()
        .filter(|r| r.outcome == Outcome::Crashed || (r.outcome == Outcome::Landed && !r.safe))
        .count() as u64;
    let safe = p.iter().filter(|r| r.safe).count();
    c.success_rate = if p.is_empty() {
        0.0
    } else {
        safe as f64 / p.len() as f64
    };
    let vz: Vec<f64> = p
        .iter()
        .filter_map(|r| r.vertical_speed.map(f64::abs))
        .collect();
    let mut miss: Vec<f64> = p.iter().filter_map(|r| r.miss).collect();
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    c.vertical_speed_mean = mean(&vz);
    c.vertical_speed_max = vz.iter().copied().reduce(f64::max);
    c.miss_mean = mean(&miss);
    c.miss_p95 = percentile(&mut miss, 0.95);
    c.restarts = p.iter().map(|r| r.restarts).sum();
    let mut lat: Vec<f64> = p
        .iter()
        .flat_map(|r| r.restart_latencies_s.iter().copied())
        .collect();
    c.restart_latency_p99_s = percentile(&mut lat, 0.99).unwrap_or(0.0);
    c.restart_latency_p50_s = percentile(&mut lat, 0.5).unwrap_or(0.0);
    c.lost_messages = p.iter().map(|r| r.lost_messages).sum();
}

/// Flies one run of the campaign.
fn fly_one(spec: &CampaignSpec, index: u64) -> anyhow::Result<RunLine> {
    let seed = spec.seed * 100_000 + index;
    let plan = spec.faults.plan(seed);
    let opts = deckland_world::runner::RunOptions {
        seed,
        record: spec.series.is_some(),
        keep_commands: false,
    };
    let flown = crate::sim::fly_runner(spec.scenario, opts, spec.runner, &plan, spec.supervision)?;
    if let Some(dir) = spec.series {
        write_series(dir, index, &flown.result.series)?;
    }
    let summary = flown.result.summary;
    let td = summary.touchdown;
    let v = td.map(|t| t.rel_velocity);
    Ok(RunLine {
        index,
        seed,
        outcome: summary.outcome,
        safe: summary.safe,
        faults: plan.faults.len(),
        restarts: flown.restarts,
        lost_messages: flown.lost_messages,
        time_to_touchdown: summary.time_to_touchdown,
        vertical_speed: v.map(|v| v[2]),
        horizontal_speed: v.map(|v| v[0].hypot(v[1])),
        miss: td.map(|t| t.miss),
        tilt_deg: td.map(|t| t.tilt.to_degrees()),
        error_at_touchdown_position: summary.error_at_touchdown.map(|e| e.position),
        error_at_touchdown_attitude: summary.error_at_touchdown.map(|e| e.attitude),
        estimate_rms_position: summary.estimate_rms.map(|e| e.position),
        estimate_rms_attitude: summary.estimate_rms.map(|e| e.attitude),
        restart_latencies_s: flown.restart_latencies,
    })
}

/// Flies the campaign (or its shard).
pub fn run(spec: &CampaignSpec) -> anyhow::Result<Campaign> {
    let mut c = header(spec)?;
    let range = c.indices[0]..c.indices[1];
    if let Some(dir) = spec.series {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let started = std::time::Instant::now();
    let bar = spec.progress.then(|| {
        let b = indicatif::ProgressBar::new(range.end - range.start);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} runs, {elapsed} ({eta} left)",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(spec.jobs.unwrap_or(0))
        .build()
        .context("thread pool")?;
    let results: Vec<anyhow::Result<RunLine>> = pool.install(|| {
        range
            .into_par_iter()
            .map(|i| {
                let r = fly_one(spec, i)
                    .with_context(|| format!("run {i} (seed {})", spec.seed * 100_000 + i));
                if let Some(b) = &bar {
                    b.inc(1);
                }
                r
            })
            .collect()
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    c.per_run = results.into_iter().collect::<anyhow::Result<_>>()?;
    c.wall_s = started.elapsed().as_secs_f64();
    summarize(&mut c);
    Ok(c)
}

/// The header of `runs.csv`.
pub const CSV_HEADER: &str = "index,seed,outcome,safe,faults,restarts,lost_messages,time_to_touchdown_s,vertical_speed_mps,horizontal_speed_mps,miss_m,tilt_deg,error_at_touchdown_position_m,error_at_touchdown_attitude_rad,estimate_rms_position_m,estimate_rms_attitude_rad";

fn csv_line(r: &RunLine) -> String {
    let o = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x}"));
    format!(
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        r.index,
        r.seed,
        deckland_onboard::flightlog::tag(&r.outcome),
        r.safe,
        r.faults,
        r.restarts,
        r.lost_messages,
        o(r.time_to_touchdown),
        o(r.vertical_speed),
        o(r.horizontal_speed),
        o(r.miss),
        o(r.tilt_deg),
        o(r.error_at_touchdown_position),
        o(r.error_at_touchdown_attitude),
        o(r.estimate_rms_position),
        o(r.estimate_rms_attitude)
    )
}

/// Writes `DIR/campaign.json` and `DIR/runs.csv`; the path of the first.
pub fn write(dir: &Path, c: &Campaign) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join("campaign.json");
    std::fs::write(&path, serde_json::to_string_pretty(c)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    let csv = dir.join("runs.csv");
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(&csv).with_context(|| format!("cannot write {}", csv.display()))?,
    );
    writeln!(w, "{CSV_HEADER}")?;
    for r in &c.per_run {
        writeln!(w, "{}", csv_line(r))?;
    }
    w.flush()
        .with_context(|| format!("cannot write {}", csv.display()))?;
    Ok(path)
}

/// Reads `DIR/campaign.json`.
pub fn read(dir: &Path) -> anyhow::Result<Campaign> {
    let path = dir.join("campaign.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a campaign.json", path.display()))
}

/// Joins the outputs of shards (or any disjoint parts) of one campaign into what the whole
/// campaign writes. Parts of different campaigns, overlapping parts and missing runs are errors
/// that name the directories.
pub fn merge(dirs: &[PathBuf]) -> anyhow::Result<Campaign> {
    let Some(first_dir) = dirs.first() else {
        bail!("campaign merge: no directories given");
    };
    let parts: Vec<Campaign> = dirs
        .iter()
        .map(|d| read(d))
        .collect::<anyhow::Result<_>>()?;
    let base = &parts[0];
    for (p, d) in parts.iter().zip(dirs).skip(1) {
        let same = |a: &str, b: &str, what: &str| -> anyhow::Result<()> {
            if a != b {
                bail!(
                    "{} and {}: different campaigns ({what}: `{a}` vs `{b}`)",
                    first_dir.display(),
                    d.display()
                );
            }
            Ok(())
        };
        same(&base.scenario_sha256, &p.scenario_sha256, "scenario")?;
        same(&base.faults, &p.faults, "faults")?;
        same(&base.runner, &p.runner, "runner")?;
        same(&base.camera, &p.camera, "camera")?;
        same(
            &base.series.to_string(),
            &p.series.to_string(),
            "recorded with --series",
        )?;
        same(
            &base.campaign_seed.to_string(),
            &p.campaign_seed.to_string(),
            "seed",
        )?;
        same(
            &format!("{}+{}", base.first, base.total_runs),
            &format!("{}+{}", p.first, p.total_runs),
            "runs",
        )?;
    }
    let mut c = Campaign {
        shard: None,
        indices: [base.first, base.first + base.total_runs],
        wall_s: parts.iter().map(|p| p.wall_s).sum(),
        per_run: parts.iter().flat_map(|p| p.per_run.clone()).collect(),
        ..base.clone()
    };
    c.per_run.sort_by_key(|r| r.index);
    for w in c.per_run.windows(2) {
        if w[0].index == w[1].index {
            bail!(
                "campaign merge: run {} appears twice (overlapping shards)",
                w[0].index
            );
        }
    }
    let have: Vec<u64> = c.per_run.iter().map(|r| r.index).collect();
    let missing: Vec<u64> = (c.indices[0]..c.indices[1])
        .filter(|i| have.binary_search(i).is_err())
        .collect();
    if !missing.is_empty() {
        bail!(
            "campaign merge: {} of {} runs missing (first: {:?}): a shard is missing",
            missing.len(),
            c.total_runs,
            &missing[..missing.len().min(5)]
        );
    }
    summarize(&mut c);
    Ok(c)
}

/// Copies the shards' `series/` files into `out/series` (when the shards were flown with
/// `--series`); the number of files copied. Every run's file must be there.
pub fn merge_series(dirs: &[PathBuf], c: &Campaign, out: &Path) -> anyhow::Result<usize> {
    if !c.series {
        return Ok(0);
    }
    let to = out.join("series");
    std::fs::create_dir_all(&to).with_context(|| format!("cannot create {}", to.display()))?;
    let mut copied = 0;
    for d in dirs {
        let part = read(d)?;
        let from = d.join("series");
        for r in &part.per_run {
            let name = series_file(r.index);
            let src = from.join(&name);
            let dst = to.join(&name);
            if src == dst {
                continue;
            }
            std::fs::copy(&src, &dst).with_context(|| {
                format!(
                    "campaign merge: cannot copy {} to {}",
                    src.display(),
                    dst.display()
                )
            })?;
            copied += 1;
        }
    }
    Ok(copied)
}

pub fn human(c: &Campaign) -> String {
    format!(
        "{} runs of {}{}: {} landed, {} aborted, {} crashed, {} timed out; {} unsafe ({:.1} % safe); {} restarts (latency p50 {:.4} s, p99 {:.4} s); {} messages lost; {:.1} s",
        c.runs,
        c.scenario,
        c.shard
            .as_ref()
            .map_or(String::new(), |s| format!(" (shard {s})")),
        c.landed,
        c.aborted,
        c.crashed,
        c.timeout,
        c.unsafe_runs,
        100.0 * c.success_rate,
        c.restarts,
        c.restart_latency_p50_s,
        c.restart_latency_p99_s,
        c.lost_messages,
        c.wall_s
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_runs() {
        for (runs, n) in [(10, 3), (7, 7), (3, 5), (1000, 16)] {
            let mut all = Vec::new();
            for i in 1..=n {
                all.extend(Shard { index: i, count: n }.range(5, runs));
            }
            assert_eq!(all, (5..5 + runs).collect::<Vec<_>>());
        }
        assert!(Shard::parse("0/3").is_err());
        assert!(Shard::parse("4/3").is_err());
        assert!(Shard::parse("3").is_err());
        assert_eq!(Shard::parse("2/3").unwrap(), Shard { index: 2, count: 3 });
    }
}

/// The axes of an envelope sweep: each cell scales the deck motion's amplitudes and periods
/// ([`DeckMotionConfig::scaled`](deckland_world::deck::DeckMotionConfig::scaled)), sets
/// the mean wind (m/s, from the south: the air moves north; the scenario's gusts and per-run
/// spread stay) and the vehicle's inner loop: its kind, attitude time constant, command delay and
/// gyro vibration (an empty axis keeps the scenario's value).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepAxes {
    pub amplitudes: Vec<f64>,
    pub periods: Vec<f64>,
    pub winds: Vec<f64>,
    #[serde(default)]
    pub inner_loops: Vec<InnerLoop>,
    #[serde(default)]
    pub tau_attitudes: Vec<f64>,
    #[serde(default)]
    pub delays: Vec<f64>,
    #[serde(default)]
    pub vibrations: Vec<f64>,
    /// Irregular-sea decks: wave directions (deg, from the bow, as the scenario's
    /// `wave_direction_deg`) and ship speeds (m/s); the scenario's if none.
    #[serde(default)]
    pub wave_directions: Vec<f64>,
    #[serde(default)]
    pub ship_speeds: Vec<f64>,
    /// Irregular-sea decks: the peak period from the significant height as a fully developed
    /// sea has it, `Tp = 5.0·√Hs` (Pierson–Moskowitz: `ω_p = 0.4·√(g/Hs)`), before `--periods`
    /// scales it.
    #[serde(default)]
    pub tp_from_hs: bool,
}

/// One sea of a sweep's sea axes (irregular-sea decks): what the cell flew.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SweepSea {
    pub hs: f64,
    pub tp: f64,
    pub wave_direction_deg: f64,
    pub ship_speed: f64,
}

/// `PM_TP_PER_ROOT_HS · √Hs` is the Pierson–Moskowitz peak period, s (Hs in m).
pub const PM_TP_PER_ROOT_HS: f64 = 5.0;

/// One vehicle of a sweep's vehicle axes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepVehicle {
    pub inner_loop: InnerLoop,
    pub tau_attitude: f64,
    pub command_delay_s: f64,
    pub gyro_vibration: f64,
}

impl SweepAxes {
    /// The vehicles of the vehicle axes, over `base` (the scenario's vehicle).
    fn vehicles(&self, base: &VehicleConfig) -> Vec<SweepVehicle> {
        let or = |v: &Vec<f64>, d: f64| if v.is_empty() { vec![d] } else { v.clone() };
        let loops = if self.inner_loops.is_empty() {
            vec![base.inner_loop]
        } else {
            self.inner_loops.clone()
        };
        let mut out = Vec::new();
        for &inner_loop in &loops {
            for &tau_attitude in &or(&self.tau_attitudes, base.tau_attitude) {
                for &command_delay_s in &or(&self.delays, base.command_delay_s) {
                    for &gyro_vibration in &or(&self.vibrations, base.gyro_vibration) {
                        out.push(SweepVehicle {
                            inner_loop,
                            tau_attitude,
                            command_delay_s,
                            gyro_vibration,
                        });
                    }
                }
            }
        }
        out
    }
}

/// One cell of the sweep: its runs summed up.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepCell {
    pub amplitude: f64,
    pub period: f64,
    pub wind: f64,
    pub vehicle: SweepVehicle,
    /// The sea the cell flew (irregular-sea decks).
    #[serde(default)]
    pub sea: Option<SweepSea>,
    pub runs: u64,
    pub landed: u64,
    pub aborted: u64,
    pub crashed: u64,
    pub timeout: u64,
    #[serde(rename = "unsafe")]
    pub unsafe_runs: u64,
    pub success_rate: f64,
    pub vertical_speed_mean: Option<f64>,
    pub vertical_speed_max: Option<f64>,
    pub miss_mean: Option<f64>,
    pub miss_p95: Option<f64>,
    /// Mean time from autonomy on to contact over the runs that touched down, s.
    #[serde(default)]
    pub time_to_touchdown_mean: Option<f64>,
}

/// `sweep.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sweep {
    pub scenario: String,
    pub campaign_seed: u64,
    pub runs_per_cell: u64,
    pub axes: SweepAxes,
    pub wall_s: f64,
    pub cells: Vec<SweepCell>,
}

/// Flies `spec`'s runs in every cell of `axes` (cells one after another, the runs of a cell in
/// parallel); every cell flies the same seeds.
pub fn sweep(spec: &CampaignSpec, axes: &SweepAxes) -> anyhow::Result<Sweep> {
    if spec.shard.is_some() {
        bail!("--sweep flies whole campaigns per cell: leave out --shard");
    }
    if spec.series.is_some() {
        bail!("--sweep does not record series: leave out --series (fly a cell as a campaign)");
    }
    for (name, v) in [
        ("--amplitudes", &axes.amplitudes),
        ("--periods", &axes.periods),
        ("--winds", &axes.winds),
    ] {
        if v.is_empty() || v.iter().any(|x| !x.is_finite()) {
            bail!("{name}: give one or more finite values");
        }
    }
    if axes.amplitudes.iter().any(|a| *a < 0.0) || axes.periods.iter().any(|p| *p <= 0.0) {
        bail!("--amplitudes must be >= 0 and --periods > 0");
    }
    let irregular = matches!(spec.scenario.deck, DeckMotionConfig::IrregularSea(_));
    if !irregular
        && (axes.tp_from_hs || !axes.wave_directions.is_empty() || !axes.ship_speeds.is_empty())
    {
        bail!(
            "--wave-directions, --ship-speeds and --tp-from-hs need an irregular-sea deck; \
             `{}` has another",
            spec.scenario.name
        );
    }
    if axes.wave_directions.iter().any(|x| !x.is_finite())
        || axes
            .ship_speeds
            .iter()
            .any(|x| !(x.is_finite() && *x >= 0.0))
    {
        bail!("--wave-directions must be finite and --ship-speeds finite and >= 0");
    }
    let seas: Vec<(Option<f64>, Option<f64>)> = {
        let opt = |v: &Vec<f64>| -> Vec<Option<f64>> {
            if v.is_empty() {
                vec![None]
            } else {
                v.iter().copied().map(Some).collect()
            }
        };
        let mut out = Vec::new();
        for d in opt(&axes.wave_directions) {
            for u in opt(&axes.ship_speeds) {
                out.push((d, u));
            }
        }
        out
    };
    let vehicles = axes.vehicles(&spec.scenario.vehicle);
    for v in &vehicles {
        let mut sc = spec.scenario.clone();
        apply_vehicle(&mut sc.vehicle, v);
        sc.vehicle.validate().map_err(|e| {
            anyhow::anyhow!("vehicle axes (--tau-attitudes, --delays, --vibrations): {e}")
        })?;
    }
    let started = std::time::Instant::now();
    let n = (axes.amplitudes.len()
        * axes.periods.len()
        * axes.winds.len()
        * vehicles.len()
        * seas.len()) as u64;
    let bar = spec.progress.then(|| {
        let b = indicatif::ProgressBar::new(n * spec.runs);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} runs, {elapsed} ({eta} left) {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let mut cells = Vec::new();
    for &amplitude in &axes.amplitudes {
        for &period in &axes.periods {
            for &wind in &axes.winds {
                for (vehicle, &(direction, speed)) in vehicles
                    .iter()
                    .flat_map(|v| seas.iter().map(move |s| (v, s)))
                {
                    let mut sc = spec.scenario.clone();
                    sc.deck = sc.deck.scaled(amplitude, period);
                    let sea = match &mut sc.deck {
                        DeckMotionConfig::IrregularSea(c) => {
                            if axes.tp_from_hs {
                                c.tp = PM_TP_PER_ROOT_HS * c.hs.sqrt() * period;
                            }
                            if let Some(d) = direction {
                                c.wave_direction_deg = d;
                            }
                            if let Some(u) = speed {
                                c.speed = u;
                            }
                            Some(SweepSea {
                                hs: c.hs,
                                tp: c.tp,
                                wave_direction_deg: c.wave_direction_deg,
                                ship_speed: c.speed,
                            })
                        }
                        _ => None,
                    };
                    sc.wind.mean = [wind, 0.0, 0.0];
                    apply_vehicle(&mut sc.vehicle, vehicle);
                    let name = format!(
                        "amplitude ×{amplitude}, period ×{period}, wind {wind} m/s, {}{}",
                        vehicle_label(vehicle),
                        sea.map_or(String::new(), |s| format!(", {}", sea_label(&s)))
                    );
                    if let Some(b) = &bar {
                        b.set_message(name.clone());
                    }
                    let c = run(&CampaignSpec {
                        scenario: &sc,
                        progress: false,
                        ..spec.clone()
                    })
                    .with_context(|| format!("cell {name}"))?;
                    if let Some(b) = &bar {
                        b.inc(spec.runs);
                    }
                    let touchdowns: Vec<f64> = c
                        .per_run
                        .iter()
                        .filter_map(|r| r.time_to_touchdown)
                        .collect();
                    let time_to_touchdown_mean = (!touchdowns.is_empty())
                        .then(|| touchdowns.iter().sum::<f64>() / touchdowns.len() as f64);
                    cells.push(SweepCell {
                        amplitude,
                        period,
                        wind,
                        vehicle: *vehicle,
                        sea,
                        time_to_touchdown_mean,
                        runs: c.runs,
                        landed: c.landed,
                        aborted: c.aborted,
                        crashed: c.crashed,
                        timeout: c.timeout,
                        unsafe_runs: c.unsafe_runs,
                        success_rate: c.success_rate,
                        vertical_speed_mean: c.vertical_speed_mean,
                        vertical_speed_max: c.vertical_speed_max,
                        miss_mean: c.miss_mean,
                        miss_p95: c.miss_p95,
                    });
                }
            }
        }
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    Ok(Sweep {
        scenario: spec.scenario.name.clone(),
        campaign_seed: spec.seed,
        runs_per_cell: spec.runs,
        axes: axes.clone(),
        wall_s: started.elapsed().as_secs_f64(),
        cells,
    })
}

fn apply_vehicle(v: &mut VehicleConfig, s: &SweepVehicle) {
    v.inner_loop = s.inner_loop;
    v.tau_attitude = s.tau_attitude;
    v.command_delay_s = s.command_delay_s;
    v.gyro_vibration = s.gyro_vibration;
}

/// `attitude-lag τ 0.08 s, delay 10 ms, vibration 0.02 rad/s`.
fn vehicle_label(v: &SweepVehicle) -> String {
    format!(
        "{} τ {} s, delay {} ms, vibration {} rad/s",
        v.inner_loop.name(),
        v.tau_attitude,
        1e3 * v.command_delay_s,
        v.gyro_vibration
    )
}

/// `Hs 1.9 m, Tp 8.8 s, waves 60°, ship 5 m/s`.
fn sea_label(s: &SweepSea) -> String {
    format!(
        "Hs {:.3} m, Tp {:.2} s, waves {}°, ship {} m/s",
        s.hs, s.tp, s.wave_direction_deg, s.ship_speed
    )
}

/// The sweep as a Markdown table, a row per cell.
pub fn sweep_table(s: &Sweep) -> String {
    let o = |v: Option<f64>, k: f64| v.map_or("–".into(), |x| format!("{:.3}", x * k));
    let mut t = format!(
        "Envelope of `{}`: {} runs per cell (campaign seed {}).\n\n\
         | amplitude × | period × | wind m/s | vehicle | sea | safe | landed | aborted | crashed | timeout | mean \\|v_z\\| m/s | max \\|v_z\\| m/s | mean miss cm | p95 miss cm | mean time to touchdown s |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
        s.scenario, s.runs_per_cell, s.campaign_seed
    );
    for c in &s.cells {
        t += &format!(
            "| {} | {} | {} | {} | {} | {:.0} % | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            c.amplitude,
            c.period,
            c.wind,
            vehicle_label(&c.vehicle),
            c.sea.map_or("–".into(), |s| sea_label(&s)),
            100.0 * c.success_rate,
            c.landed,
            c.aborted,
            c.crashed,
            c.timeout,
            o(c.vertical_speed_mean, 1.0),
            o(c.vertical_speed_max, 1.0),
            o(c.miss_mean, 100.0),
            o(c.miss_p95, 100.0),
            o(c.time_to_touchdown_mean, 1.0)
        );
    }
    t
}

/// Writes `DIR/sweep.json` and `DIR/sweep.md`; the path of the first.
pub fn write_sweep(dir: &Path, s: &Sweep) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join("sweep.json");
    std::fs::write(&path, serde_json::to_string_pretty(s)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    let md = dir.join("sweep.md");
    std::fs::write(&md, sweep_table(s))
        .with_context(|| format!("cannot write {}", md.display()))?;
    Ok(path)
}
