//! Camera frames as images, and the vision step that turns them into unlabelled bearings with
//! rates: a [`LightDetector`] finds the lights (the OpenCV pipeline in `actors::sensing`), and
//! [`Vision`] checks each frame, converts normalised coordinates to the bearings of (15) and
//! tracks each light across frames for the bearing rates of (17).
//!
//! Geometric frames (pixel centroids from the simulated camera) take the same path from the
//! pixels on, so both camera models feed the estimator identically.

use std::sync::Arc;

use arrayvec::ArrayVec;
use serde::{Deserialize, Serialize};

use super::camera::{BearingTracker, Intrinsics, bearings_of_normalized};
use super::types::{Frame, MAX_DETECTIONS, PixelFrame};

/// An 8-bit grayscale image, row-major, `data[y·width + x]`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

impl Image {
    /// A `width × height` image filled with `value`.
    pub fn filled(width: u32, height: u32, value: u8) -> Self {
        Image {
            width,
            height,
            data: vec![value; width as usize * height as usize],
        }
    }

    /// The pixel at column `x`, row `y`; `None` outside the image.
    pub fn get(&self, x: u32, y: u32) -> Option<u8> {
        if x >= self.width || y >= self.height {
            return None;
        }
        self.data
            .get(y as usize * self.width as usize + x as usize)
            .copied()
    }

    /// Whether the buffer holds exactly `width × height` pixels.
    pub fn is_consistent(&self) -> bool {
        self.data.len() == self.width as usize * self.height as usize
    }

    /// The image as a binary (P5) PGM file, in memory.
    pub fn to_pgm(&self) -> Vec<u8> {
        let header = format!("P5\n{} {}\n255\n", self.width, self.height);
        let mut out = Vec::with_capacity(header.len() + self.data.len());
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(&self.data);
        out
    }
}

/// One image from the camera, stamped with its capture time (sensor clock, s).
#[derive(Clone, Debug, PartialEq)]
pub struct ImageFrame {
    pub t_capture: f64,
    pub seq: u64,
    /// Shared so that a frame can be queued, retried and logged without copying its pixels.
    pub image: Arc<Image>,
}

/// What a camera delivers: pixel centroids (the geometric camera) or an image.
// Pixel frames stay inline (fixed size, no allocation per frame); images are behind an `Arc`.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum CameraFrame {
    Pixels(PixelFrame),
    Image(ImageFrame),
}

impl CameraFrame {
    pub fn t_capture(&self) -> f64 {
        match self {
            CameraFrame::Pixels(p) => p.t_capture,
            CameraFrame::Image(i) => i.t_capture,
        }
    }
    pub fn seq(&self) -> u64 {
        match self {
            CameraFrame::Pixels(p) => p.seq,
            CameraFrame::Image(i) => i.seq,
        }
    }
}

/// Thresholds and blob filters of the light detector.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    /// Binarisation threshold: pixels above it belong to a blob, DN.
    pub threshold_dn: u8,
    /// Smallest blob kept, pixels above the threshold.
    pub min_area_px: f64,
    /// Largest blob kept, pixels above the threshold (bigger ones are glare, the horizon or the
    /// sun).
    pub max_area_px: f64,
    /// Largest ratio of the blob's principal standard deviations (1 for a round blob; motion blur
    /// elongates it).
    pub max_elongation: f64,
    /// Smallest fraction of the blob's bounding box covered by the blob.
    pub min_fill: f64,
    /// Width of the ring around the blob's box from which the local background is estimated, px.
    pub background_ring_px: u32,
    /// An image whose bright regions (the boxes around the pixels above the threshold) cover
    /// more than this fraction of it is rejected as saturated (sun, glare, a lens cap removed
    /// into daylight).
    pub max_bright_fraction: f64,
    /// Smallest detection significance kept: the blob's matched-filter flux over its noise (the
    /// local background's, measured around it). Noise specks that cross the threshold where the
    /// noise is high score 2–4; a light at the threshold scores far above.
    pub min_snr: f64,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        DetectorConfig {
            threshold_dn: 40,
            min_area_px: 1.0,
            max_area_px: 20000.0,
            max_elongation: 4.0,
            min_fill: 0.3,
            background_ring_px: 2,
            max_bright_fraction: 0.25,
            min_snr: 6.0,
        }
    }
}

impl DetectorConfig {
    /// Errors name the key and the reason.
    pub fn validate(&self) -> Result<(), String> {
        let finite_pos = |k: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("vision.{k} = {v}: must be finite and positive"))
            }
        };
        finite_pos("min_area_px", self.min_area_px)?;
        finite_pos("max_area_px", self.max_area_px)?;
        if self.max_area_px < self.min_area_px {
            return Err(format!(
                "vision.max_area_px = {}: must be at least min_area_px ({})",
                self.max_area_px, self.min_area_px
            ));
        }
        if !(self.max_elongation >= 1.0 && self.max_elongation.is_finite()) {
            return Err(format!(
                "vision.max_elongation = {}: must be finite and at least 1",
                self.max_elongation
            ));
        }
        if !(self.max_bright_fraction > 0.0 && self.max_bright_fraction <= 1.0) {
            return Err(format!(
                "vision.max_bright_fraction = {}: must be in (0, 1]",
                self.max_bright_fraction
            ));
        }
        if !(self.min_snr >= 0.0 && self.min_snr.is_finite()) {
            return Err(format!(
                "vision.min_snr = {}: must be finite and non-negative",
                self.min_snr
            ));
        }
        if !(0.0..=1.0).contains(&self.min_fill) {
            return Err(format!(
                "vision.min_fill = {}: must be in [0, 1]",
                self.min_fill
            ));
        }
        Ok(())
    }
}

/// A light found in an image.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Blob {
    /// Sub-pixel centroid (distorted pixel coordinates, OpenCV convention: integers are pixel
    /// centres).
    pub pixel: [f64; 2],
    /// Undistorted normalised coordinates `(X/Z, Y/Z)`.
    pub normalized: [f64; 2],
    /// Pixels above the threshold.
    pub area_px: f64,
    /// Sum of the pixels above the local background, DN·px².
    pub flux: f64,
    /// Radius of the blob's part above half its peak, `√(area/π)`, px: a size that does not
    /// grow with brightness (the estimator compares it with a light's size at its range).
    #[serde(default)]
    pub half_max_radius_px: f64,
}

/// Blobs one image gave, and those it rejected.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct BlobCounts {
    /// External contours found.
    pub contours: u64,
    /// Rejected by the area filter.
    pub rejected_area: u64,
    /// Rejected by the shape filters (elongation, fill).
    pub rejected_shape: u64,
    /// Touching the image border: cut off by it, so the centroid would be biased.
    pub rejected_border: u64,
    /// Beyond [`MAX_DETECTIONS`]: the faintest were dropped.
    pub dropped_over_cap: u64,
    /// Undistortion gave a non-finite point.
    pub rejected_undistort: u64,
    /// Below `min_snr`: not significant over the local noise.
    #[serde(default)]
    pub rejected_faint: u64,
}

impl BlobCounts {
    pub fn add(&mut self, o: &BlobCounts) {
        self.contours += o.contours;
        self.rejected_area += o.rejected_area;
        self.rejected_shape += o.rejected_shape;
        self.rejected_border += o.rejected_border;
        self.dropped_over_cap += o.dropped_over_cap;
        self.rejected_undistort += o.rejected_undistort;
        self.rejected_faint += o.rejected_faint;
    }
}

/// Why an image was rejected as a whole.
#[derive(Clone, Debug, PartialEq, thiserror::Error, Serialize, Deserialize)]
pub enum ImageError {
    #[error("image is {got_w}×{got_h}, the calibration is for {want_w}×{want_h}")]
    WrongSize {
        got_w: u32,
        got_h: u32,
        want_w: u32,
        want_h: u32,
    },
    #[error("image buffer holds {len} bytes, {width}×{height} needs {}", *width as usize * *height as usize)]
    Inconsistent { width: u32, height: u32, len: usize },
    #[error("unsupported pixel type: {0}")]
    WrongType(String),
    #[error("image saturated: {fraction:.2} of the pixels above the threshold")]
    Saturated { fraction: f64 },
    #[error("image pipeline failed: {0}")]
    Pipeline(String),
}

/// Finds the lights in an image. Implementations keep no state between frames that matters to
/// the result (buffers only), so [`Vision`] can checkpoint and restore without them.
pub trait LightDetector: Send {
    /// The lights in `image` (already checked against the calibration's size), at most
    /// [`MAX_DETECTIONS`], brightest first.
    fn detect(
        &mut self,
        image: &Image,
        out: &mut ArrayVec<Blob, MAX_DETECTIONS>,
    ) -> Result<BlobCounts, ImageError>;
}

/// Counters of the vision step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct VisionStats {
    pub frames: u64,
    pub image_frames: u64,
    /// Images rejected whole (wrong size or type, saturated, pipeline error).
    pub rejected_frames: u64,
    /// Image frames that arrived with no detector configured.
    pub no_detector: u64,
    pub blobs: BlobCounts,
    /// Detections sent to the estimator.
    pub detections: u64,
}

/// The tracker and counters: everything [`Vision`] must restore after a failure.
#[derive(Clone, Debug)]
pub struct VisionState {
    pub tracker: BearingTracker,
    pub stats: VisionStats,
    pub last_error: Option<ImageError>,
}

/// The vision step: camera frames to [`Frame`]s of unlabelled bearings with rates.
pub struct Vision {
    intrinsics: Intrinsics,
    state: VisionState,
    detector: Option<Box<dyn LightDetector>>,
    blobs: ArrayVec<Blob, MAX_DETECTIONS>,
}

impl Vision {
    /// Vision for pixel frames only, or for images too when given a detector.
    pub fn new(
        intrinsics: Intrinsics,
        tracker: BearingTracker,
        detector: Option<Box<dyn LightDetector>>,
    ) -> Self {
        Vision {
            intrinsics,
            state: VisionState {
                tracker,
                stats: VisionStats::default(),
                last_error: None,
            },
            detector,
            blobs: ArrayVec::new(),
        }
    }

    pub fn set_detector(&mut self, detector: Box<dyn LightDetector>) {
        self.detector = Some(detector);
    }

    pub fn stats(&self) -> &VisionStats {
        &self.state.stats
    }

    /// Why the last rejected image was rejected.
    pub fn last_error(&self) -> Option<&ImageError> {
        self.state.last_error.as_ref()
    }

    pub fn snapshot(&self) -> VisionState {
        self.state.clone()
    }

    pub fn restore(&mut self, s: VisionState) {
        self.state = s;
    }

    /// Bearings (with rates from the previous frame) of the lights of one frame; `None` when the
    /// image is rejected whole (counted, and the reason kept in [`Vision::last_error`]).
    pub fn process(&mut self, frame: &CameraFrame) -> Option<Frame> {
        self.state.stats.frames += 1;
        let out = match frame {
            CameraFrame::Pixels(px) => self.state.tracker.process(&self.intrinsics, px),
            CameraFrame::Image(f) => {
                self.state.stats.image_frames += 1;
                match self.detect(&f.image) {
                    Ok(()) => {
                        let mut bearings = ArrayVec::<(f64, f64), MAX_DETECTIONS>::new();
                        for b in &self.blobs {
                            bearings.push(bearings_of_normalized(b.normalized[0], b.normalized[1]));
                        }
                        let mut out =
                            self.state
                                .tracker
                                .process_bearings(f.t_capture, f.seq, &bearings);
                        // One detection per blob, in order.
                        for (d, b) in out.detections.iter_mut().zip(&self.blobs) {
                            d.size_rad = Some(b.half_max_radius_px / self.intrinsics.fx);
                        }
                        out
                    }
                    Err(e) => {
                        self.state.stats.rejected_frames += 1;
                        self.state.last_error = Some(e);
                        return None;
                    }
                }
            }
        };
        self.state.stats.detections += out.detections.len() as u64;
        Some(out)
    }

    fn detect(&mut self, image: &Image) -> Result<(), ImageError> {
        self.blobs.clear();
        let i = &self.intrinsics;
        if !image.is_consistent() {
            return Err(ImageError::Inconsistent {
                width: image.width,
                height: image.height,
                len: image.data.len(),
            });
        }
        if (image.width, image.height) != (i.width, i.height) {
            return Err(ImageError::WrongSize {
                got_w: image.width,
                got_h: image.height,
                want_w: i.width,
                want_h: i.height,
            });
        }
        let Some(d) = self.detector.as_mut() else {
            self.state.stats.no_detector += 1;
            return Err(ImageError::Pipeline("no light detector configured".into()));
        };
        let counts = d.detect(image, &mut self.blobs)?;
        self.state.stats.blobs.add(&counts);
        // A detector must not hand on non-finite points; drop and count any that slip through.
        let before = self.blobs.len();
        self.blobs
            .retain(|b| b.normalized.iter().all(|v| v.is_finite()));
        self.state.stats.blobs.rejected_undistort += (before - self.blobs.len()) as u64;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn intr() -> Intrinsics {
        Intrinsics {
            width: 64,
            height: 48,
            fx: 50.0,
            fy: 50.0,
            cx: 31.5,
            cy: 23.5,
            distortion: [0.0; 5],
        }
    }

    /// Returns the configured blobs, or an error.
    struct Scripted(Result<Vec<Blob>, ImageError>);
    impl LightDetector for Scripted {
        fn detect(
            &mut self,
            _: &Image,
            out: &mut ArrayVec<Blob, MAX_DETECTIONS>,
        ) -> Result<BlobCounts, ImageError> {
            let blobs = self.0.clone()?;
            out.extend(blobs);
            Ok(BlobCounts {
                contours: out.len() as u64,
                ..Default::default()
            })
        }
    }

    fn blob(x: f64, y: f64) -> Blob {
        Blob {
            pixel: [0.0; 2],
            normalized: [x, y],
            area_px: 4.0,
            flux: 100.0,
            half_max_radius_px: 1.0,
        }
    }

    fn image_frame(t: f64, seq: u64, w: u32, h: u32) -> CameraFrame {
        CameraFrame::Image(ImageFrame {
            t_capture: t,
            seq,
            image: Arc::new(Image::filled(w, h, 0)),
        })
    }

    #[test]
    fn images_become_bearings_with_rates() {
        let det = Scripted(Ok(vec![blob(0.1, 0.2), blob(f64::NAN, 0.0)]));
        let mut v = Vision::new(intr(), BearingTracker::new(0.1, 0.1), Some(Box::new(det)));
        let f1 = v.process(&image_frame(0.0, 0, 64, 48)).unwrap();
        assert_eq!(f1.detections.len(), 1);
        assert!((f1.detections[0].azimuth - 0.1f64.atan()).abs() < 1e-15);
        assert!((f1.detections[0].depression - 0.2f64.atan()).abs() < 1e-15);
        let f2 = v.process(&image_frame(0.05, 1, 64, 48)).unwrap();
        assert_eq!(f2.detections[0].rate, Some([0.0, 0.0]));
        assert_eq!(v.stats().blobs.rejected_undistort, 2);
        assert_eq!(v.stats().detections, 2);
    }

    #[test]
    fn bad_images_are_rejected_and_counted() {
        let det = Scripted(Err(ImageError::WrongType("16UC1".into())));
        let mut v = Vision::new(intr(), BearingTracker::new(0.1, 0.1), Some(Box::new(det)));
        assert!(v.process(&image_frame(0.0, 0, 32, 48)).is_none());
        assert!(matches!(v.last_error(), Some(ImageError::WrongSize { .. })));
        assert!(v.process(&image_frame(0.1, 1, 64, 48)).is_none());
        assert!(matches!(v.last_error(), Some(ImageError::WrongType(_))));
        let broken = CameraFrame::Image(ImageFrame {
            t_capture: 0.2,
            seq: 2,
            image: Arc::new(Image {
                width: 64,
                height: 48,
                data: vec![0; 10],
            }),
        });
        assert!(v.process(&broken).is_none());
        assert!(matches!(
            v.last_error(),
            Some(ImageError::Inconsistent { len: 10, .. })
        ));
        assert_eq!(v.stats().rejected_frames, 3);

        let mut none = Vision::new(intr(), BearingTracker::new(0.1, 0.1), None);
        assert!(none.process(&image_frame(0.0, 0, 64, 48)).is_none());
        assert_eq!(none.stats().no_detector, 1);
    }

    #[test]
    fn snapshot_restores_the_tracker() {
        let det = Scripted(Ok(vec![blob(0.1, 0.2)]));
        let mut v = Vision::new(intr(), BearingTracker::new(0.1, 0.1), Some(Box::new(det)));
        v.process(&image_frame(0.0, 0, 64, 48));
        let s = v.snapshot();
        let a = v.process(&image_frame(0.05, 1, 64, 48)).unwrap();
        v.restore(s);
        let b = v.process(&image_frame(0.05, 1, 64, 48)).unwrap();
        assert_eq!(a, b);
        assert_eq!(v.stats().frames, 2);
    }
}
