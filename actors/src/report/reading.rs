//! The report's inputs read from disk: a run directory's `summary.json` (checked to be a run
//! summary) and `timeseries.csv`, and a campaign's per-run series (`series/run-NNNNNN.csv`, one
//! for each run of `campaign.json`, which `crate::campaign::read` parses), each as a
//! [`RunSeries`]: the rows with the label that names the run in the figures, and the part of them
//! from autonomy on.

use std::path::Path;

use anyhow::{Context, bail};

use crate::campaign::{Campaign, RunLine};
use crate::timeseries::{Row, read_series};

/// One run's series with what names it in the figures.
#[derive(Clone, Debug)]
pub struct RunSeries {
    pub label: String,
    pub rows: Vec<Row>,
}

impl RunSeries {
    /// The rows from autonomy on (the first approach row) to the end; empty if the run never
    /// approached.
    pub(super) fn autonomous(&self) -> &[Row] {
        match self.rows.iter().position(|r| r.phase == "approach") {
            Some(i) => &self.rows[i..],
            None => &[],
        }
    }

    pub(super) fn autonomy_on(&self) -> Option<f64> {
        self.autonomous().first().map(|r| r.t)
    }
}

/// A run directory's `summary.json` and its series, labelled with its scenario and seed.
pub(super) fn read_run(dir: &Path) -> anyhow::Result<(serde_json::Value, RunSeries)> {
    let sp = dir.join("summary.json");
    let text =
        std::fs::read_to_string(&sp).with_context(|| format!("cannot read {}", sp.display()))?;
    let summary: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", sp.display()))?;
    if !summary.is_object() || summary.get("outcome").is_none() {
        bail!("{}: not a run summary (no `outcome`)", sp.display());
    }
    let rows = read_series(&dir.join("timeseries.csv"))?;
    let label = format!(
        "{} seed {}",
        summary
            .get("scenario")
            .and_then(|x| x.as_str())
            .unwrap_or("?"),
        summary.get("seed").map_or("?".into(), |x| x.to_string())
    );
    Ok((summary, RunSeries { label, rows }))
}

/// Each run of the campaign in `dir` (flown with `--series`) with its series, in the order of
/// `c.per_run`; a missing series file is an error that names it.
pub(super) fn read_campaign_series(
    dir: &Path,
    c: &Campaign,
) -> anyhow::Result<Vec<(RunLine, RunSeries)>> {
    let sdir = dir.join("series");
    let mut runs = Vec::new();
    for r in &c.per_run {
        let path = sdir.join(crate::campaign::series_file(r.index));
        if !path.exists() {
            bail!(
                "{}: missing, though {} says the campaign was flown with --series (a merge \
                 of shards copies series/ over; copy it by hand otherwise)",
                path.display(),
                dir.join("campaign.json").display()
            );
        }
        let rows = read_series(&path)?;
        runs.push((
            r.clone(),
            RunSeries {
                label: format!("run {} (seed {})", r.index, r.seed),
                rows,
            },
        ));
    }
    Ok(runs)
}
