//! `deckland report DIR [--out DIR]`: the figures of the paper's results section (PNG, drawn with
//! `plotters`) and a `report.md` that embeds them beside a table of the outcomes, for a run
//! directory (`deckland sim`: `summary.json`, `timeseries.csv`) or a campaign directory
//! (`deckland campaign`: `campaign.json`, and `series/run-NNNNNN.csv` with `--series`).
//!
//! Figures:
//! - `approach.png`: the vehicle's path relative to the deck from autonomy on, plan view and
//!   height against horizontal distance, one line per run (paper Fig. 8);
//! - `error_vs_range.png`: estimate error (all 12 states, position, attitude) against the
//!   distance to the deck, a grey line per run and the mean in range bins (Figs 9, 13);
//! - `estimate.png` and `estimate_error.png`: one run's estimate with its ±2σ band and the truth,
//!   and its error inside ±2σ, against time (Figs 11, 14, 15);
//! - `deck_motion.png`: the deck's position about its mean, and the true relative attitude
//!   (Fig. 12; the series carry no absolute deck attitude);
//! - `touchdown.png` (campaigns): miss against vertical speed at contact, one point per run.
//!
//! Text is drawn with `ab_glyph` from a TTF file read at run time (DejaVu Sans, Debian's
//! `fonts-dejavu-core`; `DECKLAND_FONT` names another), so no fontconfig is involved.
//!
//! The module by concern, each depending only on those after it: this file (the entry point
//! [`report`], which tells a run, a campaign and a forecast check apart and writes `report.md`),
//! `figures` (each figure built from the data, with its caption), `tables` (the Markdown tables),
//! `plotting` (the panels over `plotters`, fonts, colours, the PNG) and `reading` (the inputs
//! read from disk).

mod figures;
mod plotting;
mod reading;
mod tables;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use crate::campaign::RunLine;
use figures::{figures_markdown, forecast_figure, series_figures, touchdown_figure};
use reading::{read_campaign_series, read_run};
use tables::run_table;

pub use reading::RunSeries;
pub use tables::campaign_table;

/// What `report` wrote.
#[derive(Clone, Debug)]
pub struct Written {
    pub markdown: PathBuf,
    pub figures: Vec<PathBuf>,
}

/// Which run stands for the campaign in the single-run figures: the one with the median RMS
/// position error among the runs with a series.
fn representative(runs: &[(RunLine, RunSeries)]) -> Option<usize> {
    let mut idx: Vec<usize> = (0..runs.len()).collect();
    idx.sort_by(|&a, &b| {
        let k = |i: usize| runs[i].0.estimate_rms_position.unwrap_or(f64::INFINITY);
        k(a).total_cmp(&k(b))
            .then(runs[a].0.index.cmp(&runs[b].0.index))
    });
    idx.get(idx.len() / 2).copied()
}

fn report_run(dir: &Path, out: &Path) -> anyhow::Result<Written> {
    let (summary, run) = read_run(dir)?;
    let mut md = format!(
        "# deckland report: {}\n\nOne run, from `{}` (`deckland report`).\n\n## Summary\n\n{}\n## Figures\n\n",
        run.label,
        dir.display(),
        run_table(&summary)
    );
    let mut figures = Vec::new();
    series_figures(out, std::slice::from_ref(&run), &run, &mut md, &mut figures)?;
    finish(out, md, figures)
}

fn report_campaign(dir: &Path, out: &Path) -> anyhow::Result<Written> {
    let c = crate::campaign::read(dir)?;
    let mut md = format!(
        "# deckland report: campaign of {} runs of `{}`\n\nFrom `{}` (`deckland report`): \
         runner `{}`, camera `{}`, faults `{}`, campaign seed {} (run i flies seed \
         seed·100000 + i){}.\n\n## Summary\n\n{}\n",
        c.runs,
        c.scenario,
        dir.display(),
        c.runner,
        c.camera,
        c.faults,
        c.campaign_seed,
        c.shard
            .as_ref()
            .map_or(String::new(), |s| format!(", shard {s}")),
        campaign_table(&c)
    );
    md += "## Figures\n\n";
    let mut figures = Vec::new();
    let td = "touchdown.png";
    touchdown_figure(&out.join(td), &c.per_run)?;
    figures.push(out.join(td));
    figures_markdown(
        &mut md,
        &[(
            td,
            "Touchdowns",
            "Each run's miss and vertical speed relative to the deck at contact.",
        )],
    );
    if !c.series {
        let _ = write!(
            md,
            "The campaign was flown without `--series`: no per-run time series, so no approach, \
             estimate-error or deck-motion figures.\n\n"
        );
        eprintln!(
            "report: {} has no per-run series (fly the campaign with --series for the approach, \
             error and estimate figures)",
            dir.display()
        );
    } else {
        let runs = read_campaign_series(dir, &c)?;
        let Some(k) = representative(&runs) else {
            bail!("{}: no runs", dir.display());
        };
        let all: Vec<RunSeries> = runs.iter().map(|(_, s)| s.clone()).collect();
        let _ = write!(
            md,
            "Per-run series thinned to {} Hz. The single-run figures show {}, the run with the \
             median RMS position error.\n\n",
            crate::campaign::SERIES_RATE_HZ,
            runs[k].1.label
        );
        series_figures(out, &all, &runs[k].1, &mut md, &mut figures)?;
    }
    finish(out, md, figures)
}

/// The forecast check's report: error against horizon per sea state and channel.
fn report_forecast(dir: &Path, out: &Path) -> anyhow::Result<Written> {
    let r = crate::forecast::read(&dir.join("forecast.json"))?;
    let fig = out.join("forecast_error.png");
    forecast_figure(&fig, &r)?;
    let p = &r.prediction;
    let integrated: Vec<&str> = deckland_world::forecast_check::CHANNEL_NAMES
        .iter()
        .zip(p.integrated)
        .filter_map(|(n, i)| i.then_some(*n))
        .collect();
    let mut model = String::new();
    if !integrated.is_empty() {
        model += &format!(", integrated: {}", integrated.join(", "));
    }
    if let Some(tau) = p.baro_time_constant_s {
        model += &format!(", the heave on a baro-inertial height ({tau} s poles)");
    }
    let md = format!(
        "# deckland report: the deck-motion forecast of `{}`\n\nFrom `{}` (`deckland forecast`): \
         the vehicle hovers, autonomy off, while the commit decision's predictor runs (AR({}) \
         at {} Hz on {} s{}); every {} s from {} s to {} s, each channel's forecast is set beside \
         the truth, as the motion from the newest sample on; {} flights a sea (seeds {:?}).\n\n\
         ## RMS error as a share of the channel's RMS (of assuming no motion)\n\n{}\n\
         ## Figure\n\n![forecast error](forecast_error.png)\n\n*RMS forecast error against \
         horizon (the motion from the newest sample on), one colour a sea; the pale line of \
         each colour is the channel's own RMS.*\n",
        r.scenario,
        dir.display(),
        p.order,
        p.sample_hz,
        p.window_s,
        model,
        r.every_s,
        r.start_s,
        r.duration_s,
        r.seeds.len(),
        r.seeds,
        crate::forecast::table(&r)
    );
    finish(out, md, vec![fig])
}

fn finish(out: &Path, md: String, figures: Vec<PathBuf>) -> anyhow::Result<Written> {
    let markdown = out.join("report.md");
    std::fs::write(&markdown, md)
        .with_context(|| format!("cannot write {}", markdown.display()))?;
    Ok(Written { markdown, figures })
}

/// Writes the report of the run or campaign in `dir` into `out` (created if missing).
pub fn report(dir: &Path, out: &Path) -> anyhow::Result<Written> {
    if !dir.is_dir() {
        bail!("{}: no such directory", dir.display());
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    if dir.join("campaign.json").exists() {
        report_campaign(dir, out)
    } else if dir.join("forecast.json").exists() {
        report_forecast(dir, out)
    } else if dir.join("summary.json").exists() || dir.join("timeseries.csv").exists() {
        report_run(dir, out)
    } else if dir.join("sweep.json").exists() {
        bail!(
            "{}: a sweep (sweep.md is its report); give a run or a campaign directory",
            dir.display()
        )
    } else {
        bail!(
            "{}: neither a run directory (summary.json, timeseries.csv from `deckland sim`) nor a \
             campaign directory (campaign.json from `deckland campaign`) nor a forecast check \
             (forecast.json from `deckland forecast`)",
            dir.display()
        )
    }
}
