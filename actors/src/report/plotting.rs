//! The drawing layer of the report's figures, a small declarative layer over `plotters`: a
//! [`Panel`] holds its title, axis names and the [`Line`]s, [`Band`]s and [`Dots`] to draw and
//! finds its own extent (padded, logarithmic or equal-scaled as asked); [`figure`] lays panels out
//! in a grid and writes the PNG (compressed hard); the font registration (a TTF file read at run
//! time, no fontconfig), the text font's name, the shared colours and the per-run colour
//! ([`run_color`]) live here too. Nothing here knows what a run or a campaign is.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::Context;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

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

const FONT: &str = "sans-serif";
pub(super) const GREY: RGBColor = RGBColor(140, 140, 140);
pub(super) const BAND: RGBColor = RGBColor(70, 130, 220);

/// A polyline; non-finite points split it.
pub(super) struct Line {
    pub(super) pts: Vec<(f64, f64)>,
    pub(super) style: ShapeStyle,
    pub(super) label: Option<String>,
}

/// A filled band between `lower` and `upper` over `x`.
pub(super) struct Band {
    pub(super) x: Vec<f64>,
    pub(super) lower: Vec<f64>,
    pub(super) upper: Vec<f64>,
    pub(super) color: RGBAColor,
    pub(super) label: Option<String>,
}

/// Markers at points.
pub(super) struct Dots {
    pub(super) pts: Vec<(f64, f64)>,
    pub(super) style: ShapeStyle,
    pub(super) size: i32,
    pub(super) label: Option<String>,
}

#[derive(Default)]
pub(super) struct Panel {
    pub(super) title: String,
    pub(super) x_desc: String,
    pub(super) y_desc: String,
    pub(super) lines: Vec<Line>,
    pub(super) bands: Vec<Band>,
    pub(super) dots: Vec<Dots>,
    pub(super) log_y: bool,
    /// The same scale on both axes (plan views).
    pub(super) equal: bool,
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
    pub(super) fn extent(&self) -> ((f64, f64), (f64, f64)) {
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
pub(super) fn figure(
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

pub(super) fn run_color(i: usize, n: usize) -> RGBColor {
    if n <= 1 {
        return RGBColor(30, 90, 200);
    }
    let c = Palette99::pick(i).to_rgba();
    RGBColor(c.0, c.1, c.2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_split_at_non_finite_points() {
        let s = segments(&[(0.0, 1.0), (1.0, f64::NAN), (2.0, 2.0), (3.0, 3.0)]);
        assert_eq!(s, vec![vec![(0.0, 1.0)], vec![(2.0, 2.0), (3.0, 3.0)]]);
    }
}
