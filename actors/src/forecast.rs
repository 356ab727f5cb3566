//! `deckland forecast`: the deck-motion forecast against the simulated truth, per sea state and
//! horizon (`models::world::forecast_check`), written to `forecast.json` for `deckland report`.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use deckland_flight::deck_prediction::PredictionConfig;
use deckland_world::DeckMotionConfig;
use deckland_world::forecast_check::{self, CHANNEL_NAMES, CheckPlan, Scores};
use deckland_world::scenario::Scenario;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::campaign::PM_TP_PER_ROOT_HS;

/// One sea's scores.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeaScores {
    pub hs: f64,
    pub tp: f64,
    pub scores: Scores,
}

/// What `forecast.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForecastReport {
    pub scenario: String,
    pub prediction: PredictionConfig,
    pub seeds: Vec<u64>,
    pub start_s: f64,
    pub duration_s: f64,
    pub every_s: f64,
    pub seas: Vec<SeaScores>,
}

/// What to run.
pub struct ForecastSpec<'a> {
    pub scenario: &'a Scenario,
    /// Significant wave heights, m (the scenario's if empty).
    pub hs: &'a [f64],
    pub tp_from_hs: bool,
    pub seeds: u64,
    pub seed: u64,
    pub plan: CheckPlan,
}

pub fn run(spec: &ForecastSpec) -> anyhow::Result<ForecastReport> {
    let Some(commit) = &spec.scenario.phases.commit else {
        bail!(
            "scenario `{}` has no [phases.commit]: the forecast checked is the commit decision's \
             (the built-in `full-scale-commit` is full scale with one)",
            spec.scenario.name
        );
    };
    let DeckMotionConfig::IrregularSea(base) = &spec.scenario.deck else {
        bail!(
            "scenario `{}`: the forecast check sweeps sea states and needs an irregular-sea deck",
            spec.scenario.name
        );
    };
    if spec.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    let p = &spec.plan;
    if p.horizons.is_empty() || p.horizons.iter().any(|h| !(h.is_finite() && *h > 0.0)) {
        bail!("--horizons must be a list of times > 0 s");
    }
    if !(p.every > 0.0 && p.start >= 0.0 && p.duration > p.start + p.horizons[0]) {
        bail!(
            "--every must be > 0 and --duration longer than --start ({} s) plus a horizon",
            p.start
        );
    }
    let hs: Vec<f64> = if spec.hs.is_empty() {
        vec![base.hs]
    } else {
        spec.hs.to_vec()
    };
    if hs.iter().any(|h| !(h.is_finite() && *h > 0.0)) {
        bail!("--hs must be > 0 m");
    }
    let seeds: Vec<u64> = (0..spec.seeds).map(|k| spec.seed * 100_000 + k).collect();
    let mut seas = Vec::new();
    for &h in &hs {
        let mut sea = base.clone();
        sea.hs = h;
        if spec.tp_from_hs {
            sea.tp = PM_TP_PER_ROOT_HS * h.sqrt();
        }
        let tp = sea.tp;
        let mut sc = spec.scenario.clone();
        sc.deck = DeckMotionConfig::IrregularSea(sea);
        let runs: Vec<Scores> = seeds
            .par_iter()
            .map(|&s| forecast_check::check(&sc, s, p))
            .collect::<Result<_, _>>()
            .with_context(|| format!("Hs {h} m"))?;
        let scores = Scores::merge(&runs).expect("at least one seed");
        seas.push(SeaScores { hs: h, tp, scores });
    }
    Ok(ForecastReport {
        scenario: spec.scenario.name.clone(),
        prediction: commit.prediction.clone(),
        seeds,
        start_s: p.start,
        duration_s: p.duration,
        every_s: p.every,
        seas,
    })
}

/// Writes `dir/forecast.json` (whole or not at all: a temporary name renamed).
pub fn write(dir: &Path, r: &ForecastReport) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join("forecast.json");
    let tmp = dir.join(".forecast.json.partial");
    std::fs::write(&tmp, serde_json::to_string_pretty(r)?)
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(path)
}

pub fn read(path: &Path) -> anyhow::Result<ForecastReport> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a forecast.json", path.display()))
}

/// The table: per sea and channel, the RMS error at each horizon as a share of the channel's
/// RMS (and, in brackets, of assuming no motion).
pub fn table(r: &ForecastReport) -> String {
    let mut s = String::from("| Hs m | Tp s | channel | RMS |");
    let hz = &r
        .seas
        .first()
        .map(|x| x.scores.horizons.clone())
        .unwrap_or_default();
    for h in hz {
        s += &format!(" {h} s |");
    }
    s += "\n|---|---|---|---|";
    for _ in hz {
        s += "---|";
    }
    s += "\n";
    for sea in &r.seas {
        for (c, name) in CHANNEL_NAMES.iter().enumerate() {
            let (k, unit) = if c == 0 {
                (1.0, "m")
            } else {
                (1f64.to_degrees(), "°")
            };
            s += &format!(
                "| {} | {:.1} | {} | {:.3} {unit} |",
                sea.hs,
                sea.tp,
                name,
                sea.scores.rms(c) * k
            );
            for x in &sea.scores.sums[c] {
                if x.n == 0 {
                    s += " – |";
                } else {
                    s += &format!(
                        " {:.0} % ({:.0} %) |",
                        100.0 * x.rms_error() / sea.scores.rms(c),
                        100.0 * x.rms_error() / x.rms_no_motion()
                    );
                }
            }
            s += "\n";
        }
    }
    s
}
