//! The OpenCV light detector: threshold, external contours, binary moments for the area and
//! shape filters, background-subtracted intensity moments for the sub-pixel centroid, and
//! `undistortPointsIter` to normalised coordinates.
//!
//! Blobs touching the image border are rejected (cut off, their centroid would be biased).
//! Per blob: the contour's bounding box grown by one pixel (the blob's wings below the
//! threshold) is the centroid window; the local background is the mean of a ring
//! `background_ring_px` wide around it. The centroid is the first moment of `I − background`
//! over the window, in floating point so that noise averages out instead of being clipped.

use arrayvec::ArrayVec;
use opencv::core::{self, Mat, Point, Point2d, Rect, TermCriteria, Vector};
use opencv::prelude::*;
use opencv::{calib3d, imgproc};

use deckland_models::flight::camera::Intrinsics;
use deckland_models::flight::types::MAX_DETECTIONS;
use deckland_models::flight::vision::{
    Blob, BlobCounts, DetectorConfig, Image, ImageError, LightDetector,
};

/// Undistortion iterations and pixel tolerance (OpenCV's default, 5 iterations, leaves
/// 0.1 px errors in the corners of a wide lens).
const UNDISTORT_ITERATIONS: i32 = 100;
const UNDISTORT_EPS_PX: f64 = 1e-9;

fn cv(e: opencv::Error) -> ImageError {
    ImageError::Pipeline(e.to_string())
}

/// A light before undistortion.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    pixel: [f64; 2],
    area_px: f64,
    flux: f64,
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
        imgproc::threshold(
            gray,
            &mut self.binary,
            self.cfg.threshold_dn as f64,
            255.0,
            imgproc::THRESH_BINARY,
        )
        .map_err(cv)?;
        let bright = core::count_non_zero(&self.binary).map_err(cv)? as f64;
        let fraction = bright / (w as f64 * h as f64);
        if fraction > self.cfg.max_bright_fraction {
            return Err(ImageError::Saturated { fraction });
        }
        imgproc::find_contours_def(
            &self.binary,
            &mut self.contours,
            imgproc::RETR_EXTERNAL,
            imgproc::CHAIN_APPROX_SIMPLE,
        )
        .map_err(cv)?;
        self.candidates.clear();
        counts.contours = self.contours.len() as u64;
        self.boxes.clear();
        for contour in self.contours.iter() {
            self.boxes
                .push(imgproc::bounding_rect(&contour).map_err(cv)?);
        }
        for k in 0..self.boxes.len() {
            let bbox = self.boxes[k];
            let Some(c) = self.measure(gray, bbox, &mut counts)? else {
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
            });
        }
        Ok(counts)
    }

    /// Area and shape filters, then the centroid; `None` (counted) when the blob is rejected.
    fn measure<M: MatTraitConst>(
        &mut self,
        gray: &M,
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
        let background = ring_mean(gray, outer, win).map_err(cv)?;
        let roi = Mat::roi(gray, win).map_err(cv)?;
        roi.convert_to(&mut self.window, core::CV_32F, 1.0, -background)
            .map_err(cv)?;
        let mi = imgproc::moments(&self.window, false).map_err(cv)?;
        if mi.m00.is_nan() || mi.m00 <= 0.0 {
            counts.rejected_area += 1;
            return Ok(None);
        }
        Ok(Some(Candidate {
            pixel: [
                win.x as f64 + mi.m10 / mi.m00,
                win.y as f64 + mi.m01 / mi.m00,
            ],
            area_px: area,
            flux: mi.m00,
        }))
    }
}

/// Mean of the pixels of `outer` that are not in `inner`; with no such pixels (the blob fills
/// the image) the minimum of `inner`.
fn ring_mean(gray: &impl MatTraitConst, outer: Rect, inner: Rect) -> opencv::Result<f64> {
    let (mut sum, mut n) = (0u64, 0u64);
    let mut min = u8::MAX;
    for y in outer.y..outer.y + outer.height {
        let row = gray.at_row::<u8>(y)?;
        for x in outer.x..outer.x + outer.width {
            let v = row[x as usize];
            if inner.contains(Point::new(x, y)) {
                min = min.min(v);
            } else {
                sum += v as u64;
                n += 1;
            }
        }
    }
    Ok(if n > 0 {
        sum as f64 / n as f64
    } else {
        min as f64
    })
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
