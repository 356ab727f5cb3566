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

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{Context, bail};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::campaign::{Campaign, RunLine};
use crate::timeseries::{Row, read_series};
use deckland_flight::types::STATE_NAMES;
use deckland_onboard::stats::percentile;

/// What `report` wrote.
#[derive(Clone, Debug)]
pub struct Written {
    pub markdown: PathBuf,
    pub figures: Vec<PathBuf>,
}

/// One run's series with what names it in the figures.
#[derive(Clone, Debug)]
pub struct RunSeries {
    pub label: String,
    pub rows: Vec<Row>,
}

impl RunSeries {
    /// The rows from autonomy on (the first approach row) to the end; empty if the run never
    /// approached.
    fn autonomous(&self) -> &[Row] {
        match self.rows.iter().position(|r| r.phase == "approach") {
            Some(i) => &self.rows[i..],
            None => &[],
        }
    }

    fn autonomy_on(&self) -> Option<f64> {
        self.autonomous().first().map(|r| r.t)
    }
}

// ---------------------------------------------------------------------------------------------
// Fonts

const FONT_CANDIDATES: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Registers a TTF font as plotters' `sans-serif` (once per process).
fn fonts() -> anyhow::Result<()> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        let mut tried = Vec::new();
        let env = std::env::var_os("DECKLAND_FONT").map(PathBuf::from);
        let paths: Vec<PathBuf> = env
            .into_iter()
            .chain(FONT_CANDIDATES.iter().map(PathBuf::from))
            .collect();
        for p in paths {
            match std::fs::read(&p) {
                Ok(bytes) => {
                    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                    for style in [FontStyle::Normal, FontStyle::Bold] {
                        if plotters::style::register_font("sans-serif", style, bytes).is_err() {
                            return Err(format!("{}: not a TrueType font", p.display()));
                        }
                    }
                    return Ok(());
                }
                Err(e) => tried.push(format!("{} ({e})", p.display())),
            }
        }
        Err(format!(
            "no TTF font for the figures' text; tried {}: install fonts-dejavu-core, or set \
             DECKLAND_FONT to a .ttf file",
            tried.join(", ")
        ))
    })
    .clone()
    .map_err(anyhow::Error::msg)
}

// ---------------------------------------------------------------------------------------------
// Panels: a small declarative layer over plotters

type DynErr = Box<dyn std::error::Error>;
/// A quantity of a series row or of a campaign's run, for a panel or a table row.
type RowValue = fn(&Row) -> Option<f64>;
type RunValue = fn(&RunLine) -> Option<f64>;

const FONT: &str = "sans-serif";
const GREY: RGBColor = RGBColor(140, 140, 140);
const BAND: RGBColor = RGBColor(70, 130, 220);

/// A polyline; non-finite points split it.
struct Line {
    pts: Vec<(f64, f64)>,
    style: ShapeStyle,
    label: Option<String>,
}

/// A filled band between `lower` and `upper` over `x`.
struct Band {
    x: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    color: RGBAColor,
    label: Option<String>,
}

/// Markers at points.
struct Dots {
    pts: Vec<(f64, f64)>,
    style: ShapeStyle,
    size: i32,
    label: Option<String>,
}

#[derive(Default)]
struct Panel {
    title: String,
    x_desc: String,
    y_desc: String,
    lines: Vec<Line>,
    bands: Vec<Band>,
    dots: Vec<Dots>,
    log_y: bool,
    /// The same scale on both axes (plan views).
    equal: bool,
}

/// Splits a polyline at non-finite points.
fn segments(pts: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut out = vec![Vec::new()];
    for &(x, y) in pts {
        if x.is_finite() && y.is_finite() {
            if let Some(s) = out.last_mut() {
                s.push((x, y));
            }
        } else if !out.last().is_some_and(Vec::is_empty) {
            out.push(Vec::new());
        }
    }
    out.retain(|s| !s.is_empty());
    out
}

fn padded(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        let d = 0.5 * lo.abs().max(1e-3);
        return (lo - d, hi + d);
    }
    let d = 0.05 * (hi - lo);
    (lo - d, hi + d)
}

impl Panel {
    fn extent(&self) -> ((f64, f64), (f64, f64)) {
        let mut x = (f64::INFINITY, f64::NEG_INFINITY);
        let mut y = (f64::INFINITY, f64::NEG_INFINITY);
        let mut add = |px: f64, py: f64| {
            if px.is_finite() && py.is_finite() && (!self.log_y || py > 0.0) {
                x = (x.0.min(px), x.1.max(px));
                y = (y.0.min(py), y.1.max(py));
            }
        };
        for l in &self.lines {
            l.pts.iter().for_each(|&(a, b)| add(a, b));
        }
        for d in &self.dots {
            d.pts.iter().for_each(|&(a, b)| add(a, b));
        }
        for b in &self.bands {
            for i in 0..b.x.len() {
                add(b.x[i], b.lower[i]);
                add(b.x[i], b.upper[i]);
            }
        }
        let (mut xr, mut yr) = (padded(x.0, x.1), padded(y.0, y.1));
        if self.log_y {
            let hi = if y.1.is_finite() { y.1 * 2.0 } else { 1.0 };
            let lo = if y.0.is_finite() { y.0 } else { hi * 1e-3 };
            yr = (lo.max(hi * 1e-5) * 0.7, hi);
        }
        if self.equal {
            let half = 0.5 * (xr.1 - xr.0).max(yr.1 - yr.0);
            let (cx, cy) = (0.5 * (xr.0 + xr.1), 0.5 * (yr.0 + yr.1));
            xr = (cx - half, cx + half);
            yr = (cy - half, cy + half);
        }
        (xr, yr)
    }

    fn draw(&self, area: &DrawingArea<BitMapBackend, Shift>) -> Result<(), DynErr> {
        let ((x0, x1), (y0, y1)) = self.extent();
        let mut b = ChartBuilder::on(area);
        b.caption(&self.title, (FONT, 20))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(70);
        if self.log_y {
            let chart = b.build_cartesian_2d(x0..x1, (y0..y1).log_scale())?;
            self.fill(chart, y0)
        } else {
            let chart = b.build_cartesian_2d(x0..x1, y0..y1)?;
            self.fill(chart, f64::NEG_INFINITY)
        }
    }

    fn fill<'a, Y>(
        &self,
        mut chart: ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, Y>>,
        floor: f64,
    ) -> Result<(), DynErr>
    where
        Y: Ranged<ValueType = f64> + plotters::coord::ranged1d::ValueFormatter<f64>,
    {
        chart
            .configure_mesh()
            .x_desc(&self.x_desc)
            .y_desc(&self.y_desc)
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .light_line_style(WHITE.mix(0.0))
            .bold_line_style(BLACK.mix(0.12))
            .draw()?;
        let clamp = |(x, y): (f64, f64)| (x, if y.is_finite() { y.max(floor) } else { y });
        let mut labelled = false;
        for band in &self.bands {
            let mut first = true;
            let mut run: Vec<usize> = Vec::new();
            let finite = |i: usize| {
                band.x[i].is_finite() && band.lower[i].is_finite() && band.upper[i].is_finite()
            };
            let mut runs = Vec::new();
            for i in 0..band.x.len() {
                if finite(i) {
                    run.push(i);
                } else if !run.is_empty() {
                    runs.push(std::mem::take(&mut run));
                }
            }
            if !run.is_empty() {
                runs.push(run);
            }
            for r in runs {
                let mut poly: Vec<(f64, f64)> = r
                    .iter()
                    .map(|&i| clamp((band.x[i], band.upper[i])))
                    .collect();
                poly.extend(r.iter().rev().map(|&i| clamp((band.x[i], band.lower[i]))));
                let color = band.color;
                let anno =
                    chart.draw_series(std::iter::once(Polygon::new(poly, color.filled())))?;
                if first && let Some(l) = &band.label {
                    anno.label(l.as_str()).legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 20, y + 5)], color.filled())
                    });
                    labelled = true;
                }
                first = false;
            }
        }
        for line in &self.lines {
            let mut first = true;
            let style = line.style;
            for seg in segments(&line.pts) {
                let anno = chart.draw_series(LineSeries::new(seg.into_iter().map(clamp), style))?;
                if first && let Some(l) = &line.label {
                    anno.label(l.as_str())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
                    labelled = true;
                }
                first = false;
            }
        }
        for d in &self.dots {
            let (style, size) = (d.style, d.size);
            let anno = chart.draw_series(
                d.pts
                    .iter()
                    .filter(|(x, y)| x.is_finite() && y.is_finite())
                    .map(|&p| Circle::new(clamp(p), size, style)),
            )?;
            if let Some(l) = &d.label {
                anno.label(l.as_str())
                    .legend(move |(x, y)| Circle::new((x + 10, y), size, style));
                labelled = true;
            }
        }
        if labelled {
            chart
                .configure_series_labels()
                .label_font((FONT, 14))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.5))
                .position(SeriesLabelPosition::UpperRight)
                .draw()?;
        }
        Ok(())
    }
}

/// Draws `panels` in a `rows × cols` grid into a PNG at `path`.
fn figure(
    path: &Path,
    size: (u32, u32),
    title: &str,
    (rows, cols): (usize, usize),
    panels: &[Panel],
) -> anyhow::Result<()> {
    fonts()?;
    let mut rgb = vec![0u8; size.0 as usize * size.1 as usize * 3];
    let draw = |rgb: &mut [u8]| -> Result<(), DynErr> {
        let root = BitMapBackend::with_buffer(rgb, size).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, (FONT, 24))?;
        for (area, p) in root.split_evenly((rows, cols)).iter().zip(panels) {
            p.draw(area)?;
        }
        root.present()?;
        Ok(())
    };
    draw(&mut rgb).map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", path.display()))?;
    write_png(path, size, &rgb).with_context(|| format!("cannot write {}", path.display()))
}

/// Encodes 8-bit RGB as a PNG, compressed hard (the figures go into the repository's docs).
fn write_png(path: &Path, (w, h): (u32, u32), rgb: &[u8]) -> anyhow::Result<()> {
    let file = std::fs::File::create(path)?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Best);
    enc.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
    let mut writer = enc.write_header()?;
    writer.write_image_data(rgb)?;
    writer.finish()?;
    Ok(())
}

fn run_color(i: usize, n: usize) -> RGBColor {
    if n <= 1 {
        return RGBColor(30, 90, 200);
    }
    let c = Palette99::pick(i).to_rgba();
    RGBColor(c.0, c.1, c.2)
}

// ---------------------------------------------------------------------------------------------
// The figures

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

fn touchdown_figure(path: &Path, runs: &[RunLine]) -> anyhow::Result<()> {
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

// ---------------------------------------------------------------------------------------------
// Tables

fn o(v: Option<f64>, k: f64, digits: usize) -> String {
    v.filter(|x| x.is_finite())
        .map_or("–".into(), |x| format!("{:.*}", digits, x * k))
}

fn stats_row(name: &str, v: &mut [f64], k: f64, digits: usize) -> String {
    if v.is_empty() {
        return format!("| {name} | 0 | – | – | – | – |\n");
    }
    // The percentiles sort `v`: the mean sums it in ascending order.
    let (median, p95) = (percentile(v, 0.5), percentile(v, 0.95));
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    format!(
        "| {name} | {} | {} | {} | {} | {} |\n",
        v.len(),
        o(Some(mean), k, digits),
        o(median, k, digits),
        o(p95, k, digits),
        o(v.last().copied(), k, digits)
    )
}

/// The Markdown table of a campaign's touchdowns and estimate errors.
pub fn campaign_table(c: &Campaign) -> String {
    let p = &c.per_run;
    let mut s = format!(
        "| runs | landed | aborted | crashed | timeout | unsafe | safe |\n\
         |---|---|---|---|---|---|---|\n\
         | {} | {} | {} | {} | {} | {} | {:.1} % |\n\n\
         | over the runs that touched down | n | mean | median | p95 | max |\n\
         |---|---|---|---|---|---|\n",
        c.runs,
        c.landed,
        c.aborted,
        c.crashed,
        c.timeout,
        c.unsafe_runs,
        100.0 * c.success_rate
    );
    let col = |f: fn(&RunLine) -> Option<f64>| -> Vec<f64> {
        p.iter().filter_map(f).filter(|v| v.is_finite()).collect()
    };
    let rows: [(&str, RunValue, f64, usize); 9] = [
        ("time to touchdown, s", |r| r.time_to_touchdown, 1.0, 2),
        (
            "vertical speed at contact, m/s",
            |r| r.vertical_speed.map(f64::abs),
            1.0,
            3,
        ),
        (
            "horizontal speed at contact, m/s",
            |r| r.horizontal_speed,
            1.0,
            3,
        ),
        ("miss, cm", |r| r.miss, 100.0, 1),
        ("tilt at contact, deg", |r| r.tilt_deg, 1.0, 2),
        (
            "position estimate error at touchdown, cm",
            |r| r.error_at_touchdown_position,
            100.0,
            2,
        ),
        (
            "attitude estimate error at touchdown, deg",
            |r| r.error_at_touchdown_attitude.map(f64::to_degrees),
            1.0,
            2,
        ),
        (
            "RMS position estimate error, cm",
            |r| r.estimate_rms_position,
            100.0,
            2,
        ),
        (
            "RMS attitude estimate error, deg",
            |r| r.estimate_rms_attitude.map(f64::to_degrees),
            1.0,
            2,
        ),
    ];
    for (name, f, k, d) in rows {
        s += &stats_row(name, &mut col(f), k, d);
    }
    s
}

/// The Markdown table of one run's `summary.json`.
fn run_table(v: &serde_json::Value) -> String {
    let f = |path: &[&str]| -> Option<f64> {
        let mut x = v;
        for k in path {
            x = x.get(k)?;
        }
        x.as_f64()
    };
    let vel =
        |i: usize| -> Option<f64> { v.get("touchdown")?.get("rel_velocity")?.get(i)?.as_f64() };
    let horizontal = vel(0).zip(vel(1)).map(|(a, b)| a.hypot(b));
    let mut s = String::from("| quantity | value |\n|---|---|\n");
    let mut row = |k: &str, val: String| {
        let _ = writeln!(s, "| {k} | {val} |");
    };
    row(
        "outcome",
        format!(
            "{} ({})",
            v.get("outcome").and_then(|x| x.as_str()).unwrap_or("?"),
            if v.get("safe").and_then(|x| x.as_bool()) == Some(true) {
                "safe"
            } else {
                "NOT safe"
            }
        ),
    );
    row("time to touchdown, s", o(f(&["time_to_touchdown"]), 1.0, 2));
    row(
        "vertical speed at contact, m/s",
        o(vel(2).map(f64::abs), 1.0, 3),
    );
    row("horizontal speed at contact, m/s", o(horizontal, 1.0, 3));
    row("miss, cm", o(f(&["touchdown", "miss"]), 100.0, 1));
    row(
        "tilt at contact, deg",
        o(f(&["touchdown", "tilt"]), 180.0 / std::f64::consts::PI, 2),
    );
    row(
        "position estimate error at touchdown, cm",
        o(f(&["error_at_touchdown", "position"]), 100.0, 2),
    );
    row(
        "attitude estimate error at touchdown, deg",
        o(
            f(&["error_at_touchdown", "attitude"]),
            180.0 / std::f64::consts::PI,
            2,
        ),
    );
    row(
        "RMS position estimate error, cm",
        o(f(&["estimate_rms", "position"]), 100.0, 2),
    );
    row(
        "RMS attitude estimate error, deg",
        o(
            f(&["estimate_rms", "attitude"]),
            180.0 / std::f64::consts::PI,
            2,
        ),
    );
    row("NEES mean (12 states)", o(f(&["nees_mean"]), 1.0, 2));
    s
}

// ---------------------------------------------------------------------------------------------
// The report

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

fn figures_markdown(md: &mut String, figs: &[(&str, &str, &str)]) {
    for (file, heading, text) in figs {
        let _ = write!(md, "### {heading}\n\n{text}\n\n![{heading}]({file})\n\n");
    }
}

fn series_figures(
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

fn report_run(dir: &Path, out: &Path) -> anyhow::Result<Written> {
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
    let run = RunSeries { label, rows };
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
    let sdir = dir.join("series");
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

fn forecast_figure(path: &Path, r: &crate::forecast::ForecastReport) -> anyhow::Result<()> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binned_means_and_segments() {
        let m = binned_mean(
            &[(0.05, 1.0), (0.07, 3.0), (0.25, 5.0), (f64::NAN, 1.0)],
            0.1,
        );
        assert_eq!(m, vec![(0.05, 2.0), (0.25, 5.0)]);
        let s = segments(&[(0.0, 1.0), (1.0, f64::NAN), (2.0, 2.0), (3.0, 3.0)]);
        assert_eq!(s, vec![vec![(0.0, 1.0)], vec![(2.0, 2.0), (3.0, 3.0)]]);
    }
}
