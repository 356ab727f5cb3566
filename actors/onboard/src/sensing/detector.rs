//! The OpenCV light detector: threshold, external contours, binary moments for the area and
//! shape filters, background-subtracted intensity moments for the sub-pixel centroid, and
//! `undistortPointsIter` to normalised coordinates. Threshold and contours run on the regions
//! of the frame that hold a pixel above the threshold (found by a max over each row, then over
//! each column of a band of bright rows), not on the whole, mostly dark, frame.
//!
//! Blobs touching the image border are rejected (cut off, their centroid would be biased).
//! Per blob, a first centroid and size are the moments of `I − background` over the contour's
//! bounding box grown by one pixel, the background the mean of a ring `background_ring_px` wide
//! around it. That window cuts the blob's wings unevenly (a bias up to 0.06 px on a clean
//! spot), so the centroid is then refined as a Gaussian-windowed centroid (SExtractor's
//! `XWIN_IMAGE`, Bertin & Arnouts 1996; the iteration of Bertin's SExtractor manual, §
//! "Windowed positional parameters"): weights `exp(−r²/2σ²)` of the blob's own size about the
//! current estimate, over a window ±(4σ + 1) px, until the step is below 10⁻⁴ px. Its fixed
//! point is the centre of any symmetric spot (Gaussian, disc, saturated, blurred along a line),
//! whatever the truncation, and it weights noise down where the light is faint. The background
//! and noise there are the mean and σ of the ring around that window clipped at 3σ about its
//! median (robust to a neighbouring light in the ring); the blob's significance is its weighted
//! flux over that noise (`min_snr`).

use arrayvec::ArrayVec;
use opencv::core::{self, Mat, Point, Point2d, Rect, TermCriteria, Vector};
use opencv::prelude::*;
use opencv::{calib3d, imgproc};

use deckland_flight::camera::Intrinsics;
use deckland_flight::types::MAX_DETECTIONS;
use deckland_flight::vision::{Blob, BlobCounts, DetectorConfig, Image, ImageError, LightDetector};

/// Undistortion iterations and pixel tolerance (OpenCV's default, 5 iterations, leaves
/// 0.1 px errors in the corners of a wide lens).
const UNDISTORT_ITERATIONS: i32 = 100;
const UNDISTORT_EPS_PX: f64 = 1e-9;

/// The windowed centroid: its weights are never narrower than this, px (a blob this small is
/// a pixel or two, where the weights only need to cover it).
const WINDOW_SIGMA_MIN_PX: f64 = 0.8;
/// … nor wider (a big saturated blob: its window then spans ±(4·16 + 1) px).
const WINDOW_SIGMA_MAX_PX: f64 = 16.0;
/// Most pixels a refinement window spans on an axis: `2·(4·16 + 1) + 1`.
const WINDOW_SPAN_MAX: usize = 131;
const WINDOW_ITERATIONS: usize = 20;
const WINDOW_TOLERANCE_PX: f64 = 1e-4;
/// The noise measured in a ring is at least this, DN (8-bit quantisation is 0.29 DN RMS).
const NOISE_FLOOR_DN: f64 = 0.3;

fn cv(e: opencv::Error) -> ImageError {
    ImageError::Pipeline(e.to_string())
}

/// A light before undistortion.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    pixel: [f64; 2],
    area_px: f64,
    flux: f64,
    half_max_radius_px: f64,
}

/// The OpenCV pipeline; buffers are kept from frame to frame.
pub struct OpenCvDetector {
    cfg: DetectorConfig,
    camera_matrix: Mat,
    dist_coeffs: Mat,
    binary: Mat,
    window: Mat,
    contours: Vector<Vector<Point>>,
    boxes: Vec<Rect>,
    regions: Vec<Rect>,
    column_max: Vec<u8>,
    candidates: Vec<Candidate>,
    distorted: Vector<Point2d>,
    undistorted: Vector<Point2d>,
}

// SAFETY: the detector owns its Mats (no views into shared buffers) and is used by one thread
// at a time; OpenCV Mats may move between threads.
unsafe impl Send for OpenCvDetector {}

impl OpenCvDetector {
    /// The detector for one calibration. The pipeline runs on the calling thread: OpenCV's own
    /// thread pool is switched off (process-wide) so frames cost one core, deterministically.
    pub fn new(cfg: DetectorConfig, intrinsics: &Intrinsics) -> Result<Self, String> {
        cfg.validate()?;
        core::set_num_threads(1).map_err(|e| e.to_string())?;
        let i = intrinsics;
        let camera_matrix =
            Mat::from_slice_2d(&[[i.fx, 0.0, i.cx], [0.0, i.fy, i.cy], [0.0, 0.0, 1.0]])
                .map_err(|e| e.to_string())?;
        let dist_coeffs = Mat::from_slice(&i.distortion)
            .and_then(|m| m.try_clone())
            .map_err(|e| e.to_string())?;
        Ok(OpenCvDetector {
            cfg,
            camera_matrix,
            dist_coeffs,
            binary: Mat::default(),
            window: Mat::default(),
            contours: Vector::new(),
            boxes: Vec::with_capacity(4 * MAX_DETECTIONS),
            regions: Vec::with_capacity(4 * MAX_DETECTIONS),
            column_max: Vec::new(),
            candidates: Vec::with_capacity(4 * MAX_DETECTIONS),
            distorted: Vector::new(),
            undistorted: Vector::new(),
        })
    }

    pub fn config(&self) -> &DetectorConfig {
        &self.cfg
    }

    /// Runs the pipeline on an 8-bit single-channel Mat.
    pub fn detect_mat<M: MatTraitConst + core::ToInputArray>(
        &mut self,
        gray: &M,
        out: &mut ArrayVec<Blob, MAX_DETECTIONS>,
    ) -> Result<BlobCounts, ImageError> {
        out.clear();
        if gray.typ() != core::CV_8UC1 {
            return Err(ImageError::WrongType(
                core::type_to_string(gray.typ()).unwrap_or_else(|_| format!("{}", gray.typ())),
            ));
        }
        let (w, h) = (gray.cols(), gray.rows());
        let mut counts = BlobCounts::default();
        if w == 0 || h == 0 {
            return Ok(counts);
        }
        // Regions of interest: bands of rows holding a pixel above the threshold, cut into runs
        // of such columns. Threshold and contours then run on these regions only: the dark rest
        // of the frame (almost all of it) costs one vectorised max per row.
        let thr = self.cfg.threshold_dn;
        self.regions.clear();
        if self.binary.rows() != h || self.binary.cols() != w || self.binary.typ() != core::CV_8UC1
        {
            self.binary =
                Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, core::Scalar::all(0.0))
                    .map_err(cv)?;
        }
        self.column_max.clear();
        self.column_max.resize(w as usize, 0);
        let mut band_start: Option<i32> = None;
        if !gray.is_continuous() {
            // A view into a larger image: copy it once into a contiguous buffer.
            let copy = gray.try_clone().map_err(cv)?;
            return self.detect_mat(&copy, out);
        }
        let all = gray.data_bytes().map_err(cv)?;
        let row = |y: i32| -> Result<&[u8], ImageError> {
            let (w, y) = (w as usize, y as usize);
            Ok(&all[y * w..(y + 1) * w])
        };
        for y in 0..=h {
            let bright = y < h && row_max(row(y)?) > thr;
            match (bright, band_start) {
                (true, None) => {
                    band_start = Some(y);
                    self.column_max.fill(0);
                }
                (false, Some(y0)) => {
                    band_start = None;
                    push_runs(&self.column_max, thr, y0, y, &mut self.regions);
                }
                _ => {}
            }
            if bright {
                for (m, &v) in self.column_max.iter_mut().zip(row(y)?) {
                    *m = (*m).max(v);
                }
            }
        }
        // Saturation: the bright regions cover too much of the frame.
        let covered: i64 = self.regions.iter().map(|r| r.area() as i64).sum();
        let fraction = covered as f64 / (w as f64 * h as f64);
        if fraction > self.cfg.max_bright_fraction {
            return Err(ImageError::Saturated { fraction });
        }
        for r in &self.regions {
            let src = Mat::roi(gray, *r).map_err(cv)?;
            let mut dst = Mat::roi_mut(&mut self.binary, *r).map_err(cv)?;
            imgproc::threshold(&src, &mut dst, thr as f64, 255.0, imgproc::THRESH_BINARY)
                .map_err(cv)?;
        }
        self.candidates.clear();
        self.boxes.clear();
        for k in 0..self.regions.len() {
            let r = self.regions[k];
            let bin = Mat::roi(&self.binary, r).map_err(cv)?;
            imgproc::find_contours(
                &bin,
                &mut self.contours,
                imgproc::RETR_EXTERNAL,
                imgproc::CHAIN_APPROX_SIMPLE,
                Point::new(r.x, r.y),
            )
            .map_err(cv)?;
            for contour in self.contours.iter() {
                self.boxes.push(bounding_box(contour.as_slice()));
            }
        }
        counts.contours = self.boxes.len() as u64;
        for k in 0..self.boxes.len() {
            let bbox = self.boxes[k];
            let Some(c) = self.measure(gray, all, bbox, &mut counts)? else {
                continue;
            };
            self.candidates.push(c);
        }
        // Brightest first; beyond the cap the faintest are dropped.
        self.candidates.sort_by(|a, b| {
            b.flux
                .total_cmp(&a.flux)
                .then(a.pixel[0].total_cmp(&b.pixel[0]))
        });
        if self.candidates.len() > MAX_DETECTIONS {
            counts.dropped_over_cap += (self.candidates.len() - MAX_DETECTIONS) as u64;
            self.candidates.truncate(MAX_DETECTIONS);
        }
        if self.candidates.is_empty() {
            return Ok(counts);
        }
        self.distorted.clear();
        for c in &self.candidates {
            self.distorted.push(Point2d::new(c.pixel[0], c.pixel[1]));
        }
        calib3d::undistort_points_iter(
            &self.distorted,
            &mut self.undistorted,
            &self.camera_matrix,
            &self.dist_coeffs,
            &core::no_array(),
            &core::no_array(),
            TermCriteria::new(
                core::TermCriteria_COUNT + core::TermCriteria_EPS,
                UNDISTORT_ITERATIONS,
                UNDISTORT_EPS_PX,
            )
            .map_err(cv)?,
        )
        .map_err(cv)?;
        for (c, n) in self.candidates.iter().zip(self.undistorted.iter()) {
            if !(n.x.is_finite() && n.y.is_finite()) {
                counts.rejected_undistort += 1;
                continue;
            }
            out.push(Blob {
                pixel: c.pixel,
                normalized: [n.x, n.y],
                area_px: c.area_px,
                flux: c.flux,
                half_max_radius_px: c.half_max_radius_px,
            });
        }
        Ok(counts)
    }

    /// Area and shape filters, then the centroid; `None` (counted) when the blob is rejected.
    fn measure<M: MatTraitConst>(
        &mut self,
        gray: &M,
        pixels: &[u8],
        bbox: Rect,
        counts: &mut BlobCounts,
    ) -> Result<Option<Candidate>, ImageError> {
        let cfg = &self.cfg;
        let (w, h) = (gray.cols(), gray.rows());
        if bbox.x == 0 || bbox.y == 0 || bbox.x + bbox.width == w || bbox.y + bbox.height == h {
            counts.rejected_border += 1;
            return Ok(None);
        }
        let bin = Mat::roi(&self.binary, bbox).map_err(cv)?;
        let m = imgproc::moments(&bin, true).map_err(cv)?;
        let area = m.m00;
        if area < cfg.min_area_px || area > cfg.max_area_px {
            counts.rejected_area += 1;
            return Ok(None);
        }
        // Principal deviations of the blob's pixels, each pixel a unit square (variance 1/12).
        let (cxx, cyy, cxy) = (
            m.mu20 / area + 1.0 / 12.0,
            m.mu02 / area + 1.0 / 12.0,
            m.mu11 / area,
        );
        let half_trace = 0.5 * (cxx + cyy);
        let disc = (0.25 * (cxx - cyy).powi(2) + cxy * cxy).sqrt();
        let elongation = ((half_trace + disc) / (half_trace - disc).max(1e-12)).sqrt();
        let fill = area / (bbox.width as f64 * bbox.height as f64);
        if elongation > cfg.max_elongation || fill < cfg.min_fill {
            counts.rejected_shape += 1;
            return Ok(None);
        }

        let grow = |r: Rect, k: i32| {
            let x0 = (r.x - k).max(0);
            let y0 = (r.y - k).max(0);
            let x1 = (r.x + r.width + k).min(w);
            let y1 = (r.y + r.height + k).min(h);
            Rect::new(x0, y0, x1 - x0, y1 - y0)
        };
        let win = grow(bbox, 1);
        let outer = grow(win, cfg.background_ring_px as i32);
        let background = ring_mean(pixels, w as usize, outer, win);
        let roi = Mat::roi(gray, win).map_err(cv)?;
        roi.convert_to(&mut self.window, core::CV_32F, 1.0, -background)
            .map_err(cv)?;
        let mi = imgproc::moments(&self.window, false).map_err(cv)?;
        if mi.m00.is_nan() || mi.m00 <= 0.0 {
            counts.rejected_area += 1;
            return Ok(None);
        }
        let first = [
            win.x as f64 + mi.m10 / mi.m00,
            win.y as f64 + mi.m01 / mi.m00,
        ];
        let sigma = (0.5 * (mi.mu20 + mi.mu02) / mi.m00).max(0.0).sqrt();
        let image = GrayView {
            pixels,
            width: w as usize,
            height: h as usize,
        };
        let Some(r) = refine(&image, first, sigma, cfg.background_ring_px as usize) else {
            counts.rejected_area += 1;
            return Ok(None);
        };
        if r.snr < cfg.min_snr {
            counts.rejected_faint += 1;
            return Ok(None);
        }
        Ok(Some(Candidate {
            pixel: r.pixel,
            area_px: area,
            flux: mi.m00,
            half_max_radius_px: r.half_max_radius_px,
        }))
    }
}

/// A row-major 8-bit image borrowed from the frame.
struct GrayView<'a> {
    pixels: &'a [u8],
    width: usize,
    height: usize,
}

impl GrayView<'_> {
    fn row(&self, y: usize, x0: usize, x1: usize) -> &[u8] {
        &self.pixels[y * self.width + x0..y * self.width + x1]
    }
}

/// A blob's refined centroid, significance and size.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Refined {
    pixel: [f64; 2],
    snr: f64,
    half_max_radius_px: f64,
}

/// Half-open pixel ranges `[x0, x1) × [y0, y1)`.
#[derive(Clone, Copy, Debug)]
struct Span {
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
}

impl Span {
    /// `±half` about pixel `(cx, cy)`, clipped to the image.
    fn around(cx: i64, cy: i64, half: i64, img: &GrayView) -> Span {
        let clip = |v: i64, n: usize| v.clamp(0, n as i64) as usize;
        Span {
            x0: clip(cx - half, img.width),
            x1: clip(cx + half + 1, img.width),
            y0: clip(cy - half, img.height),
            y1: clip(cy + half + 1, img.height),
        }
    }
    fn contains(&self, x: usize, y: usize) -> bool {
        (self.x0..self.x1).contains(&x) && (self.y0..self.y1).contains(&y)
    }
}

/// Background and noise of the pixels of `outer` outside `inner`, robustly (a neighbouring
/// light or a speck in the ring must not move them): the mean and σ of the pixels within 3σ of
/// the median, σ first from the MAD (`1.4826·MAD`), the clipped σ corrected for the clipping
/// (a normal's σ within ±3σ is 0.9866σ). From a histogram, with no allocation; `None` when the
/// ring is empty.
fn ring_background_noise(img: &GrayView, outer: Span, inner: Span) -> Option<(f64, f64)> {
    let mut hist = [0u32; 256];
    let mut n = 0u32;
    for y in outer.y0..outer.y1 {
        for (i, &v) in img.row(y, outer.x0, outer.x1).iter().enumerate() {
            if !inner.contains(outer.x0 + i, y) {
                hist[v as usize] += 1;
                n += 1;
            }
        }
    }
    if n == 0 {
        return None;
    }
    let median_of = |h: &[u32; 256]| {
        let mut acc = 0u32;
        let half = n.div_ceil(2);
        h.iter()
            .position(|&c| {
                acc += c;
                acc >= half
            })
            .unwrap_or(0)
    };
    let med = median_of(&hist);
    let mut dev = [0u32; 256];
    for (v, &c) in hist.iter().enumerate() {
        dev[v.abs_diff(med)] += c;
    }
    let k = (3.0 * 1.4826 * median_of(&dev) as f64).max(2.0);
    let (mut m, mut s0, mut s2) = (0.0, 0.0, 0.0);
    for (v, &c) in hist.iter().enumerate() {
        if (v as f64 - med as f64).abs() <= k {
            let c = c as f64;
            m += c;
            s0 += c * v as f64;
            s2 += c * (v as f64).powi(2);
        }
    }
    let mean = s0 / m;
    let var = (s2 / m - mean * mean).max(0.0);
    Some((mean, var.sqrt() / 0.9866))
}

/// The Gaussian-windowed centroid of the blob first found at `first` with moment size `sigma`
/// (see the module doc), its significance and half-maximum radius; `None` when the window holds
/// no flux above the background or the iteration leaves the window.
fn refine(img: &GrayView, first: [f64; 2], sigma: f64, ring: usize) -> Option<Refined> {
    let s = sigma.clamp(WINDOW_SIGMA_MIN_PX, WINDOW_SIGMA_MAX_PX);
    let half = (4.0 * s).ceil() as i64 + 1;
    let (cx0, cy0) = (first[0].round() as i64, first[1].round() as i64);
    let win = Span::around(cx0, cy0, half, img);
    let outer = Span::around(cx0, cy0, half + ring.max(1) as i64, img);
    let (background, noise) = ring_background_noise(img, outer, win)?;
    let noise = noise.max(NOISE_FLOOR_DN);
    let inv_2s2 = 1.0 / (2.0 * s * s);
    let (mut wx, mut wy) = ([0.0f64; WINDOW_SPAN_MAX], [0.0f64; WINDOW_SPAN_MAX]);
    let mut c = first;
    let mut weighted = (0.0, 0.0);
    for _ in 0..WINDOW_ITERATIONS {
        for (k, x) in (win.x0..win.x1).enumerate() {
            wx[k] = (-(x as f64 - c[0]).powi(2) * inv_2s2).exp();
        }
        for (k, y) in (win.y0..win.y1).enumerate() {
            wy[k] = (-(y as f64 - c[1]).powi(2) * inv_2s2).exp();
        }
        let (mut s0, mut sx, mut sy, mut w2) = (0.0, 0.0, 0.0, 0.0);
        for (ky, y) in (win.y0..win.y1).enumerate() {
            let (mut r0, mut rx, mut r2) = (0.0, 0.0, 0.0);
            for (kx, &v) in img.row(y, win.x0, win.x1).iter().enumerate() {
                let wv = wx[kx] * (v as f64 - background);
                r0 += wv;
                rx += wv * ((win.x0 + kx) as f64 - c[0]);
                r2 += wx[kx] * wx[kx];
            }
            s0 += wy[ky] * r0;
            sx += wy[ky] * rx;
            sy += wy[ky] * r0 * (y as f64 - c[1]);
            w2 += wy[ky] * wy[ky] * r2;
        }
        if s0.is_nan() || s0 <= 0.0 {
            return None;
        }
        weighted = (s0, w2);
        // The step of a window matched to a Gaussian spot is twice the windowed mean offset.
        let step = [
            (2.0 * sx / s0).clamp(-1.0, 1.0),
            (2.0 * sy / s0).clamp(-1.0, 1.0),
        ];
        c = [c[0] + step[0], c[1] + step[1]];
        if (c[0] - first[0]).abs() > half as f64 || (c[1] - first[1]).abs() > half as f64 {
            return None;
        }
        if step[0].abs().max(step[1].abs()) < WINDOW_TOLERANCE_PX {
            break;
        }
    }
    let (s0, w2) = weighted;
    // The peak and the pixels above half of it, within 2σ + 1 px of the centroid (a Gaussian
    // spot's half maximum is at 1.18σ): a neighbour further out in the window, brighter, must
    // not raise the half-peak level and shrink this blob.
    let near = (2.0 * s + 1.0).powi(2);
    let in_reach =
        |x: usize, y: usize| (x as f64 - c[0]).powi(2) + (y as f64 - c[1]).powi(2) <= near;
    let mut peak = 0.0f64;
    for y in win.y0..win.y1 {
        for (kx, &v) in img.row(y, win.x0, win.x1).iter().enumerate() {
            if in_reach(win.x0 + kx, y) {
                peak = peak.max(v as f64 - background);
            }
        }
    }
    let mut above = 0usize;
    for y in win.y0..win.y1 {
        for (kx, &v) in img.row(y, win.x0, win.x1).iter().enumerate() {
            if in_reach(win.x0 + kx, y) && v as f64 - background >= 0.5 * peak {
                above += 1;
            }
        }
    }
    Some(Refined {
        pixel: c,
        snr: s0 / (noise * w2.sqrt()),
        half_max_radius_px: (above as f64 / std::f64::consts::PI).sqrt(),
    })
}

/// The largest value of a row (vectorised: with AVX2 when the CPU has it).
fn row_max(r: &[u8]) -> u8 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { row_max_avx2(r) };
    }
    row_max_portable(r)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn row_max_avx2(r: &[u8]) -> u8 {
    use std::arch::x86_64::{
        __m256i, _mm256_loadu_si256, _mm256_max_epu8, _mm256_setzero_si256, _mm256_storeu_si256,
    };
    let mut acc = _mm256_setzero_si256();
    let mut chunks = r.chunks_exact(32);
    for c in &mut chunks {
        // SAFETY: `c` is 32 readable bytes; the load is unaligned.
        let v = unsafe { _mm256_loadu_si256(c.as_ptr().cast::<__m256i>()) };
        acc = _mm256_max_epu8(acc, v);
    }
    let mut lanes = [0u8; 32];
    // SAFETY: `lanes` is 32 writable bytes; the store is unaligned.
    unsafe { _mm256_storeu_si256(lanes.as_mut_ptr().cast::<__m256i>(), acc) };
    let tail = chunks.remainder().iter().copied().max().unwrap_or(0);
    lanes.iter().copied().max().unwrap_or(0).max(tail)
}

#[inline(always)]
fn row_max_portable(r: &[u8]) -> u8 {
    let mut lanes = [0u8; 32];
    let mut chunks = r.chunks_exact(32);
    for c in &mut chunks {
        for (l, &v) in lanes.iter_mut().zip(c) {
            *l = (*l).max(v);
        }
    }
    let tail = chunks.remainder().iter().copied().max().unwrap_or(0);
    lanes.iter().copied().max().unwrap_or(0).max(tail)
}

/// The runs of columns whose maximum over rows `y0..y1` is above `thr`, as regions.
fn push_runs(column_max: &[u8], thr: u8, y0: i32, y1: i32, out: &mut Vec<Rect>) {
    let mut start: Option<usize> = None;
    for x in 0..=column_max.len() {
        let bright = x < column_max.len() && column_max[x] > thr;
        match (bright, start) {
            (true, None) => start = Some(x),
            (false, Some(x0)) => {
                start = None;
                out.push(Rect::new(x0 as i32, y0, (x - x0) as i32, y1 - y0));
            }
            _ => {}
        }
    }
}

/// The smallest rectangle holding the points (as `boundingRect`).
fn bounding_box(points: &[Point]) -> Rect {
    let Some(first) = points.first() else {
        return Rect::new(0, 0, 0, 0);
    };
    let (mut x0, mut y0, mut x1, mut y1) = (first.x, first.y, first.x, first.y);
    for p in points {
        x0 = x0.min(p.x);
        y0 = y0.min(p.y);
        x1 = x1.max(p.x);
        y1 = y1.max(p.y);
    }
    Rect::new(x0, y0, x1 - x0 + 1, y1 - y0 + 1)
}

/// Sum of the pixels of a rectangle of a row-major image `width` wide.
fn rect_sum(pixels: &[u8], width: usize, r: Rect) -> u64 {
    let (x0, x1) = (r.x as usize, (r.x + r.width) as usize);
    let mut sum = 0u64;
    for y in r.y as usize..(r.y + r.height) as usize {
        let row = &pixels[y * width + x0..y * width + x1];
        sum += row.iter().map(|&v| v as u32).sum::<u32>() as u64;
    }
    sum
}

/// Mean of the pixels of `outer` that are not in `inner` (which it contains); with no such
/// pixels (the blob fills the image) the mean of `inner`.
fn ring_mean(pixels: &[u8], width: usize, outer: Rect, inner: Rect) -> f64 {
    let s_in = rect_sum(pixels, width, inner);
    let n = outer.area() as i64 - inner.area() as i64;
    if n <= 0 {
        return s_in as f64 / inner.area().max(1) as f64;
    }
    let s_out = rect_sum(pixels, width, outer);
    (s_out - s_in) as f64 / n as f64
}

impl LightDetector for OpenCvDetector {
    fn detect(
        &mut self,
        image: &Image,
        out: &mut ArrayVec<Blob, MAX_DETECTIONS>,
    ) -> Result<BlobCounts, ImageError> {
        if !image.is_consistent() {
            return Err(ImageError::Inconsistent {
                width: image.width,
                height: image.height,
                len: image.data.len(),
            });
        }
        if image.width == 0 || image.height == 0 {
            out.clear();
            return Ok(BlobCounts::default());
        }
        let mat =
            Mat::new_rows_cols_with_data(image.height as i32, image.width as i32, &image.data)
                .map_err(cv)?;
        self.detect_mat(&mat, out)
    }
}
