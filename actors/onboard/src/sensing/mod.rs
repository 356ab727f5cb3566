//! Sensing with OpenCV: the light detector that turns images into unlabelled bearings
//! ([`detector`]), camera calibration files ([`calibration`]), camera sources ([`video`]), and
//! `deckland detect`, which runs the pipeline on one image or video for tuning
//! ([`detect_file`]).

pub mod calibration;
pub mod detector;
pub mod video;

use std::path::Path;

use anyhow::{Context, bail};
use arrayvec::ArrayVec;
use opencv::core::{Mat, Point, Scalar};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use serde::Serialize;

use deckland_flight::camera::{BearingTracker, Intrinsics, bearings_of_normalized};
use deckland_flight::types::MAX_DETECTIONS;
use deckland_flight::vision::{Blob, BlobCounts, DetectorConfig, Image, LightDetector, Vision};

pub use detector::OpenCvDetector;
pub use video::{VideoSource, image_from_mat};

/// The vision step: with a detector configuration, images through the OpenCV detector;
/// without, pixel centroids only (a geometric camera).
pub fn vision(
    intrinsics: Intrinsics,
    tracker: BearingTracker,
    detector: Option<DetectorConfig>,
) -> anyhow::Result<Vision> {
    let detector: Option<Box<dyn LightDetector>> = match detector {
        None => None,
        Some(cfg) => Some(Box::new(
            OpenCvDetector::new(cfg, &intrinsics).map_err(|e| anyhow::anyhow!("vision: {e}"))?,
        )),
    };
    Ok(Vision::new(intrinsics, tracker, detector))
}

/// One light as `deckland detect` reports it.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct DetectedLight {
    pub pixel: [f64; 2],
    pub normalized: [f64; 2],
    /// Azimuth and depression of (15), deg.
    pub bearing_deg: [f64; 2],
    pub area_px: f64,
    pub flux: f64,
    pub half_max_radius_px: f64,
}

impl From<&Blob> for DetectedLight {
    fn from(b: &Blob) -> Self {
        let (az, dep) = bearings_of_normalized(b.normalized[0], b.normalized[1]);
        DetectedLight {
            pixel: b.pixel,
            normalized: b.normalized,
            bearing_deg: [az.to_degrees(), dep.to_degrees()],
            area_px: b.area_px,
            flux: b.flux,
            half_max_radius_px: b.half_max_radius_px,
        }
    }
}

/// The pipeline's answer for one image.
#[derive(Clone, Debug, Serialize)]
pub struct Detection {
    pub frame: u64,
    pub t_capture: f64,
    pub width: u32,
    pub height: u32,
    pub lights: Vec<DetectedLight>,
    pub counts: BlobCounts,
    /// Why the frame was rejected whole, if it was.
    pub rejected: Option<String>,
}

/// Runs the detector on one image and reports it.
pub fn detect_image(
    detector: &mut OpenCvDetector,
    intrinsics: &Intrinsics,
    image: &Image,
    frame: u64,
    t_capture: f64,
) -> Detection {
    let mut blobs = ArrayVec::<Blob, MAX_DETECTIONS>::new();
    let mut d = Detection {
        frame,
        t_capture,
        width: image.width,
        height: image.height,
        lights: Vec::new(),
        counts: BlobCounts::default(),
        rejected: None,
    };
    if (image.width, image.height) != (intrinsics.width, intrinsics.height) {
        d.rejected = Some(format!(
            "image is {}×{}, the calibration is for {}×{}",
            image.width, image.height, intrinsics.width, intrinsics.height
        ));
        return d;
    }
    match detector.detect(image, &mut blobs) {
        Ok(c) => {
            d.counts = c;
            d.lights = blobs.iter().map(DetectedLight::from).collect();
        }
        Err(e) => d.rejected = Some(e.to_string()),
    }
    d
}

/// The image with each light circled and numbered (brightest first), as BGR.
pub fn annotate(image: &Image, d: &Detection) -> anyhow::Result<Mat> {
    let gray = Mat::new_rows_cols_with_data(image.height as i32, image.width as i32, &image.data)?;
    let mut bgr = Mat::default();
    imgproc::cvt_color_def(&gray, &mut bgr, imgproc::COLOR_GRAY2BGR)?;
    let green = Scalar::new(0.0, 255.0, 0.0, 0.0);
    for (k, l) in d.lights.iter().enumerate() {
        let c = Point::new(l.pixel[0].round() as i32, l.pixel[1].round() as i32);
        let r = (l.area_px.sqrt() as i32 + 4).max(6);
        imgproc::circle(&mut bgr, c, r, green, 1, imgproc::LINE_AA, 0)?;
        imgproc::put_text(
            &mut bgr,
            &k.to_string(),
            Point::new(c.x + r + 2, c.y - r),
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.4,
            green,
            1,
            imgproc::LINE_AA,
            false,
        )?;
    }
    if let Some(reason) = &d.rejected {
        imgproc::put_text(
            &mut bgr,
            &format!("rejected: {reason}"),
            Point::new(4, 14),
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.4,
            Scalar::new(0.0, 0.0, 255.0, 0.0),
            1,
            imgproc::LINE_AA,
            false,
        )?;
    }
    Ok(bgr)
}

/// Reads an image file (any format OpenCV reads) as 8-bit grayscale.
pub fn read_image(path: &Path) -> anyhow::Result<Image> {
    if !path.is_file() {
        bail!("{}: no such file", path.display());
    }
    let m = imgcodecs::imread(path, imgcodecs::IMREAD_UNCHANGED)
        .with_context(|| format!("{}: reading", path.display()))?;
    if m.empty() {
        bail!(
            "{}: OpenCV cannot decode it as an image (for a video, pass a video file)",
            path.display()
        );
    }
    image_from_mat(&m).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Writes an image (the format from the extension).
pub fn write_image(path: &Path, m: &Mat) -> anyhow::Result<()> {
    let ok =
        imgcodecs::imwrite_def(path, m).with_context(|| format!("{}: writing", path.display()))?;
    if !ok {
        bail!("{}: OpenCV could not write it (extension?)", path.display());
    }
    Ok(())
}

/// Whether a path names a video rather than a still image (by extension).
pub fn is_video(path: &Path) -> bool {
    matches!(
        path.extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref(),
        Some("avi" | "mp4" | "mkv" | "mov" | "webm" | "mjpg" | "mjpeg")
    )
}

/// `deckland detect`: runs the pipeline on an image (one detection) or a video (one per
/// frame). With `annotated`, writes the annotated image (for a video, its last frame).
pub fn detect_file(
    input: &Path,
    intrinsics: Option<Intrinsics>,
    cfg: DetectorConfig,
    annotated: Option<&Path>,
) -> anyhow::Result<Vec<Detection>> {
    let mut out = Vec::new();
    let mut last: Option<(Image, usize)> = None;
    let mut detector: Option<(OpenCvDetector, Intrinsics)> = None;
    // Without a calibration, an ideal pinhole with a 60° horizontal field of view.
    let make = |w: u32, h: u32| -> anyhow::Result<(OpenCvDetector, Intrinsics)> {
        let i = intrinsics.unwrap_or_else(|| {
            let f = 0.5 * w as f64 / 30f64.to_radians().tan();
            Intrinsics {
                width: w,
                height: h,
                fx: f,
                fy: f,
                cx: 0.5 * (w as f64 - 1.0),
                cy: 0.5 * (h as f64 - 1.0),
                distortion: [0.0; 5],
            }
        });
        Ok((OpenCvDetector::new(cfg, &i).map_err(anyhow::Error::msg)?, i))
    };
    if is_video(input) {
        let mut src = VideoSource::open(
            &input.to_string_lossy(),
            0.0,
            std::time::Instant::now(),
            0.0,
        )?;
        loop {
            match src.next_frame() {
                Ok(Some(f)) => {
                    if detector.is_none() {
                        detector = Some(make(f.image.width, f.image.height)?);
                    }
                    let (det, i) = detector.as_mut().expect("set above");
                    let d = detect_image(det, i, &f.image, f.seq, f.t_capture);
                    last = Some(((*f.image).clone(), out.len()));
                    out.push(d);
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("{e}");
                    if src.bad_frames > 100 {
                        bail!("{}: more than 100 bad frames", input.display());
                    }
                }
            }
        }
        if out.is_empty() {
            bail!("{}: no frame could be read", input.display());
        }
    } else {
        let image = read_image(input)?;
        let (mut det, i) = make(image.width, image.height)?;
        out.push(detect_image(&mut det, &i, &image, 0, 0.0));
        last = Some((image, 0));
    }
    if let (Some(path), Some((image, k))) = (annotated, last) {
        write_image(path, &annotate(&image, &out[k])?)?;
    }
    Ok(out)
}
