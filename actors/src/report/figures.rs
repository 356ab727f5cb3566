//! Each figure of the report, built as [`Panel`]s from the data and drawn with
//! [`super::plotting`]: the approach paths, the estimate error against distance to the deck, one
//! run's estimate with ±2σ and its error, the deck motion (all of them from series, written
//! together with their Markdown headings and captions by [`series_figures`]), a campaign's
//! touchdowns, and the forecast check's error against horizon.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::plotting::{BAND, Band, Dots, GREY, Line, Panel, figure, run_color};
use super::reading::RunSeries;
use crate::campaign::RunLine;
use crate::timeseries::Row;
use deckland_flight::types::STATE_NAMES;

/// A quantity of a series row, for a panel.
type RowValue = fn(&Row) -> Option<f64>;

fn approach_figure(path: &Path, runs: &[RunSeries]) -> anyhow::Result<()> {
    let n = runs.len();
    let width = if n > 100 { 1 } else { 2 };
    let mut plan = Panel {
        title: "(a) plan view, from autonomy on".into(),
        x_desc: "east of the deck, m".into(),
        y_desc: "north of the deck, m".into(),
        equal: true,
        ..Default::default()
    };
    let mut side = Panel {
        title: "(b) height against horizontal distance".into(),
        x_desc: "horizontal distance to the deck, m".into(),
        y_desc: "height above the deck, m".into(),
        ..Default::default()
    };
    let mut starts = Vec::new();
    let mut ends = Vec::new();
    for (i, r) in runs.iter().enumerate() {
        let rows = r.autonomous();
        let rel: Vec<[f64; 3]> = rows.iter().map(Row::vehicle_from_deck).collect();
        let style = run_color(i, n)
            .mix(if n > 100 { 0.35 } else { 0.8 })
            .stroke_width(width);
        let label = (n == 1).then(|| r.label.clone());
        plan.lines.push(Line {
            pts: rel.iter().map(|v| (v[1], v[0])).collect(),
            style,
            label: label.clone(),
        });
        side.lines.push(Line {
            pts: rel.iter().map(|v| (v[0].hypot(v[1]), v[2])).collect(),
            style,
            label,
        });
        if let (Some(a), Some(b)) = (rel.first(), rel.last()) {
            starts.push(*a);
            ends.push(*b);
        }
    }
    let dot = |pts: Vec<(f64, f64)>, c: RGBColor, l: &str| Dots {
        pts,
        style: c.filled(),
        size: if n > 100 { 2 } else { 4 },
        label: Some(l.into()),
    };
    plan.dots.push(dot(
        starts.iter().map(|v| (v[1], v[0])).collect(),
        BLACK,
        "autonomy on",
    ));
    plan.dots.push(dot(
        ends.iter().map(|v| (v[1], v[0])).collect(),
        RED,
        "contact",
    ));
    side.dots.push(dot(
        starts.iter().map(|v| (v[0].hypot(v[1]), v[2])).collect(),
        BLACK,
        "autonomy on",
    ));
    side.dots.push(dot(
        ends.iter().map(|v| (v[0].hypot(v[1]), v[2])).collect(),
        RED,
        "contact",
    ));
    figure(
        path,
        (1500, 700),
        &format!(
            "Approach paths relative to the deck ({n} run{}; vehicle CG, NED about the deck origin)",
            if n == 1 { "" } else { "s" }
        ),
        (1, 2),
        &[plan, side],
    )
}

/// The mean of `y` over bins of `x` of width `w` from 0: (bin centre, mean) of non-empty bins.
fn binned_mean(pts: &[(f64, f64)], w: f64) -> Vec<(f64, f64)> {
    let mut bins: std::collections::BTreeMap<i64, (f64, usize)> = Default::default();
    for &(x, y) in pts {
        if x.is_finite() && y.is_finite() {
            let e = bins.entry((x / w).floor() as i64).or_insert((0.0, 0));
            e.0 += y;
            e.1 += 1;
        }
    }
    bins.into_iter()
        .map(|(k, (s, n))| ((k as f64 + 0.5) * w, s / n as f64))
        .collect()
}

fn error_range_figure(path: &Path, runs: &[RunSeries]) -> anyhow::Result<()> {
    let n = runs.len();
    let max_range = runs
        .iter()
        .flat_map(|r| r.rows.iter().map(Row::range))
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    let w = (max_range / 80.0).max(0.01);
    let what: [(&str, &str, RowValue); 3] = [
        (
            "norm of the whole error (m, rad, m/s, rad/s mixed)",
            "|estimate − truth|, mixed units",
            |r| r.error().map(|e| e.norm()),
        ),
        ("position error", "|r_est − r|, cm", |r| {
            r.position_error().map(|e| 100.0 * e)
        }),
        ("attitude error", "rotation angle, deg", |r| {
            r.attitude_error().map(f64::to_degrees)
        }),
    ];
    let grey = GREY.mix(if n > 100 { 0.15 } else { 0.6 }).stroke_width(1);
    let panels: Vec<Panel> = what
        .iter()
        .map(|(title, y_desc, f)| {
            let mut p = Panel {
                title: (*title).into(),
                x_desc: "distance to the deck, m".into(),
                y_desc: (*y_desc).into(),
                log_y: true,
                ..Default::default()
            };
            let mut all = Vec::new();
            for (i, r) in runs.iter().enumerate() {
                let pts: Vec<(f64, f64)> = r
                    .rows
                    .iter()
                    .map(|row| (row.range(), f(row).unwrap_or(f64::NAN)))
                    .collect();
                all.extend(pts.iter().copied());
                p.lines.push(Line {
                    pts,
                    style: grey,
                    label: (i == 0).then(|| {
                        if n == 1 {
                            "the run".into()
                        } else {
                            "each run".into()
                        }
                    }),
                });
            }
            p.dots.push(Dots {
                pts: binned_mean(&all, w),
                style: RED.filled(),
                size: 3,
                label: Some(format!("mean in {:.0} cm bins", 100.0 * w)),
            });
            p
        })
        .collect();
    figure(
        path,
        (1100, 1300),
        &format!(
            "Estimate error against distance to the deck ({n} run{})",
            if n == 1 { "" } else { "s" }
        ),
        (3, 1),
        &panels,
    )
}

/// Unit scale and unit name of each state for the figures.
fn state_unit(i: usize) -> (f64, &'static str) {
    match i {
        0..=2 => (1.0, "m"),
        3..=5 => (180.0 / std::f64::consts::PI, "deg"),
        6..=8 => (1.0, "m/s"),
        _ => (180.0 / std::f64::consts::PI, "deg/s"),
    }
}

fn autonomy_line(p: &mut Panel, t_on: Option<f64>) {
    if let Some(t) = t_on {
        let ((_, _), (y0, y1)) = p.extent();
        p.lines.push(Line {
            pts: vec![(t, y0), (t, y1)],
            style: BLACK.mix(0.5).stroke_width(1),
            label: Some("autonomy on".into()),
        });
    }
}

fn estimate_figure(path: &Path, run: &RunSeries, errors: bool) -> anyhow::Result<()> {
    let t: Vec<f64> = run.rows.iter().map(|r| r.t).collect();
    let t_on = run.autonomy_on();
    let panels: Vec<Panel> = (0..9)
        .map(|i| {
            let (k, unit) = state_unit(i);
            let name = STATE_NAMES[i];
            let mut p = Panel {
                title: if errors {
                    format!("{name}: error and ±2σ")
                } else {
                    format!("{name}: estimate ±2σ and truth")
                },
                x_desc: "t, s".into(),
                y_desc: format!("{name}, {unit}"),
                ..Default::default()
            };
            let sigma: Vec<f64> = run.rows.iter().map(|r| 2.0 * k * r.sigma[i]).collect();
            if errors {
                let e: Vec<f64> = run
                    .rows
                    .iter()
                    .map(|r| r.error().map_or(f64::NAN, |e| k * e[i]))
                    .collect();
                p.bands.push(Band {
                    x: t.clone(),
                    lower: sigma.iter().map(|s| -s).collect(),
                    upper: sigma.clone(),
                    color: BAND.mix(0.25),
                    label: Some("±2σ".into()),
                });
                p.lines.push(Line {
                    pts: t.iter().copied().zip(e).collect(),
                    style: RED.stroke_width(2),
                    label: Some("error".into()),
                });
            } else {
                let est: Vec<f64> = run.rows.iter().map(|r| k * r.est[i]).collect();
                p.bands.push(Band {
                    x: t.clone(),
                    lower: est.iter().zip(&sigma).map(|(e, s)| e - s).collect(),
                    upper: est.iter().zip(&sigma).map(|(e, s)| e + s).collect(),
                    color: BAND.mix(0.25),
                    label: Some("estimate ±2σ".into()),
                });
                p.lines.push(Line {
                    pts: t.iter().copied().zip(est).collect(),
                    style: BAND.stroke_width(2),
                    label: Some("estimate".into()),
                });
                p.lines.push(Line {
                    pts: run.rows.iter().map(|r| (r.t, k * r.truth[i])).collect(),
                    style: BLACK.stroke_width(1),
                    label: Some("truth".into()),
                });
            }
            autonomy_line(&mut p, t_on);
            p
        })
        .collect();
    let title = if errors {
        "Estimate error with ±2σ"
    } else {
        "Relative deck state: estimate, ±2σ and truth"
    };
    figure(
        path,
        (1650, 1150),
        &format!(
            "{title}, {} (deck relative to the vehicle, helicopter axes)",
            run.label
        ),
        (3, 3),
        &panels,
    )
}

fn deck_figure(path: &Path, run: &RunSeries) -> anyhow::Result<()> {
    let rows = &run.rows;
    // About the mean motion: the least-squares line through each axis (a ship's forward speed).
    let n = rows.len() as f64;
    let tm = rows.iter().map(|r| r.t).sum::<f64>() / n;
    let stt = rows.iter().map(|r| (r.t - tm).powi(2)).sum::<f64>();
    let trend = |k: usize| -> (f64, f64) {
        let m = rows.iter().map(|r| r.deck[k]).sum::<f64>() / n;
        let slope = if stt > 0.0 {
            rows.iter()
                .map(|r| (r.t - tm) * (r.deck[k] - m))
                .sum::<f64>()
                / stt
        } else {
            0.0
        };
        (m, slope)
    };
    let m = [trend(0), trend(1), trend(2)];
    let colors = [
        RGBColor(200, 40, 40),
        RGBColor(40, 140, 40),
        RGBColor(30, 90, 200),
    ];
    let mut pos = Panel {
        title: "deck position about its mean motion (NED, linear trend removed)".into(),
        x_desc: "t, s".into(),
        y_desc: "displacement, cm".into(),
        ..Default::default()
    };
    for (k, name) in ["north (surge)", "east (sway)", "down (heave)"]
        .iter()
        .enumerate()
    {
        pos.lines.push(Line {
            pts: rows
                .iter()
                .map(|r| (r.t, 100.0 * (r.deck[k] - m[k].0 - m[k].1 * (r.t - tm))))
                .collect(),
            style: colors[k].stroke_width(2),
            label: Some((*name).into()),
        });
    }
    let mut att = Panel {
        title: "true attitude of the deck relative to the vehicle".into(),
        x_desc: "t, s".into(),
        y_desc: "angle, deg".into(),
        ..Default::default()
    };
    for (k, name) in [(3, "φ (roll)"), (4, "θ (pitch)")] {
        att.lines.push(Line {
            pts: rows
                .iter()
                .map(|r| (r.t, r.truth[k].to_degrees()))
                .collect(),
            style: colors[k - 3].stroke_width(2),
            label: Some(name.into()),
        });
    }
    autonomy_line(&mut att, run.autonomy_on());
    figure(
        path,
        (1300, 1000),
        &format!("Deck motion, {}", run.label),
        (2, 1),
        &[pos, att],
    )
}

pub(super) fn touchdown_figure(path: &Path, runs: &[RunLine]) -> anyhow::Result<()> {
    let pts = |safe: bool| -> Vec<(f64, f64)> {
        runs.iter()
            .filter(|r| r.safe == safe)
            .filter_map(|r| Some((100.0 * r.miss?, r.vertical_speed?.abs())))
            .collect()
    };
    let (ok, bad) = (pts(true), pts(false));
    let mut p = Panel {
        title: String::new(),
        x_desc: "miss (horizontal distance from the deck origin at contact), cm".into(),
        y_desc: "vertical speed relative to the deck, m/s".into(),
        ..Default::default()
    };
    let (nok, nbad) = (ok.len(), bad.len());
    p.dots.push(Dots {
        pts: ok,
        style: RGBColor(30, 90, 200).mix(0.6).filled(),
        size: 3,
        label: Some(format!("safe ({nok})")),
    });
    if nbad > 0 {
        p.dots.push(Dots {
            pts: bad,
            style: RED.filled(),
            size: 4,
            label: Some(format!("not safe ({nbad})")),
        });
    }
    figure(
        path,
        (1000, 750),
        &format!("Touchdowns of {} runs", runs.len()),
        (1, 1),
        &[p],
    )
}

pub(super) fn forecast_figure(
    path: &Path,
    r: &crate::forecast::ForecastReport,
) -> anyhow::Result<()> {
    use deckland_world::forecast_check::CHANNEL_NAMES;
    let n = r.seas.len();
    let panels: Vec<Panel> = CHANNEL_NAMES
        .iter()
        .enumerate()
        .map(|(c, name)| {
            let (k, unit) = if c == 0 {
                (1.0, "m")
            } else {
                (1f64.to_degrees(), "deg")
            };
            let mut p = Panel {
                title: (*name).into(),
                x_desc: "horizon, s".into(),
                y_desc: format!("RMS error, {unit}"),
                log_y: true,
                ..Default::default()
            };
            for (i, sea) in r.seas.iter().enumerate() {
                let hz = &sea.scores.horizons;
                let color = run_color(i, n);
                p.lines.push(Line {
                    pts: hz
                        .iter()
                        .zip(&sea.scores.sums[c])
                        .map(|(&h, x)| (h, if x.n > 0 { k * x.rms_error() } else { f64::NAN }))
                        .collect(),
                    style: color.stroke_width(2),
                    label: Some(format!("Hs {} m, Tp {:.1} s", sea.hs, sea.tp)),
                });
                let rms = k * sea.scores.rms(c);
                p.lines.push(Line {
                    pts: vec![(hz[0], rms), (hz[hz.len() - 1], rms)],
                    style: color.mix(0.7).stroke_width(1),
                    label: None,
                });
            }
            p
        })
        .collect();
    figure(
        path,
        (1500, 550),
        &format!("Deck-motion forecast against the truth: {}", r.scenario),
        (1, CHANNEL_NAMES.len()),
        &panels,
    )
}

pub(super) fn figures_markdown(md: &mut String, figs: &[(&str, &str, &str)]) {
    for (file, heading, text) in figs {
        let _ = write!(md, "### {heading}\n\n{text}\n\n![{heading}]({file})\n\n");
    }
}

pub(super) fn series_figures(
    out: &Path,
    all: &[RunSeries],
    one: &RunSeries,
    md: &mut String,
    written: &mut Vec<PathBuf>,
) -> anyhow::Result<()> {
    let figs: [(&str, &str, &str); 5] = [
        (
            "approach.png",
            "Approach paths (paper Fig. 8)",
            "The vehicle's centre of gravity relative to the deck origin from autonomy on to \
             contact: (a) plan view (north up), (b) height above the deck against horizontal \
             distance. At contact the CG is the landing gear's height above the deck.",
        ),
        (
            "error_vs_range.png",
            "Estimate error against distance to the deck (paper Figs 9, 13)",
            "Grey: each run, from the first estimate to contact; red: the mean in range bins. \
             Logarithmic error axes.",
        ),
        (
            "estimate.png",
            "Estimate with ±2σ against time (paper Figs 11, 14, 15)",
            "Relative position, attitude and velocity of the deck in helicopter axes: estimate \
             with its ±2σ band and the truth; the vertical line is autonomy on.",
        ),
        (
            "estimate_error.png",
            "Estimate error inside ±2σ (paper Figs 11, 14, 15)",
            "The same run's error (estimate − truth) against its ±2σ bound.",
        ),
        (
            "deck_motion.png",
            "Deck motion (paper Fig. 12)",
            "The deck's position about its mean motion in NED (the least-squares line through \
             each axis removed), and the true attitude of the deck relative to the vehicle (the \
             series carry no absolute deck attitude; the relative attitude includes the \
             vehicle's own roll and pitch).",
        ),
    ];
    approach_figure(&out.join(figs[0].0), all)?;
    error_range_figure(&out.join(figs[1].0), all)?;
    estimate_figure(&out.join(figs[2].0), one, false)?;
    estimate_figure(&out.join(figs[3].0), one, true)?;
    deck_figure(&out.join(figs[4].0), one)?;
    written.extend(figs.iter().map(|f| out.join(f.0)));
    figures_markdown(md, &figs);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binned_means() {
        let m = binned_mean(
            &[(0.05, 1.0), (0.07, 3.0), (0.25, 5.0), (f64::NAN, 1.0)],
            0.1,
        );
        assert_eq!(m, vec![(0.05, 2.0), (0.25, 5.0)]);
    }
}
