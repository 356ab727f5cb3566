//! Camera sources through OpenCV `VideoCapture`: V4L2 devices (`/dev/video0`) and video files.
//!
//! Capture times: for a file, the frame's position in the stream (`CAP_PROP_POS_MSEC`) from the
//! source's `t0`; for a device, the clock when the frame was grabbed, less the configured
//! sensor-to-grab latency. Frames are converted to 8-bit grayscale; other pixel types are
//! rejected with the type named.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use opencv::core::{self, Mat};
use opencv::prelude::*;
use opencv::{imgproc, videoio};

use deckland_flight::vision::{Image, ImageError, ImageFrame};

#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    #[error("{source_name}: cannot open: {reason}")]
    Open { source_name: String, reason: String },
    #[error("{source_name}: frame {seq}: {reason}")]
    Read {
        source_name: String,
        seq: u64,
        reason: String,
    },
    #[error("{source_name}: frame {seq}: {error}")]
    Frame {
        source_name: String,
        seq: u64,
        error: ImageError,
    },
}

/// Where frames come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SourceKind {
    Device,
    File,
}

/// An 8-bit grayscale copy of an OpenCV image: 1 channel as is, 3 (BGR) or 4 (BGRA) channels
/// converted; other types are an error.
pub fn image_from_mat(m: &Mat) -> Result<Image, ImageError> {
    let pipeline = |e: opencv::Error| ImageError::Pipeline(e.to_string());
    let mut gray = Mat::default();
    let src = match m.typ() {
        core::CV_8UC1 => m,
        core::CV_8UC3 => {
            imgproc::cvt_color_def(m, &mut gray, imgproc::COLOR_BGR2GRAY).map_err(pipeline)?;
            &gray
        }
        core::CV_8UC4 => {
            imgproc::cvt_color_def(m, &mut gray, imgproc::COLOR_BGRA2GRAY).map_err(pipeline)?;
            &gray
        }
        t => {
            return Err(ImageError::WrongType(format!(
                "{} (expected 8-bit gray, BGR or BGRA)",
                core::type_to_string(t).unwrap_or_else(|_| t.to_string())
            )));
        }
    };
    let (w, h) = (src.cols().max(0) as u32, src.rows().max(0) as u32);
    let mut data = Vec::with_capacity(w as usize * h as usize);
    for y in 0..h as i32 {
        data.extend_from_slice(src.at_row::<u8>(y).map_err(pipeline)?);
    }
    Ok(Image {
        width: w,
        height: h,
        data,
    })
}

/// An OpenCV capture: a device or a file.
pub struct VideoSource {
    name: String,
    kind: SourceKind,
    cap: videoio::VideoCapture,
    frame: Mat,
    seq: u64,
    t0: f64,
    epoch: Instant,
    latency_s: f64,
    /// Frames that could not be decoded or converted.
    pub bad_frames: u64,
}

// SAFETY: the capture and its Mat are owned and used by one thread at a time.
unsafe impl Send for VideoSource {}

impl VideoSource {
    /// Opens `spec`: a path under `/dev/` is a V4L2 device, anything else a video file.
    /// `t0` is the capture time of the first frame of a file, or the clock reading at
    /// `epoch` for a device; `latency_s` is subtracted from a device frame's grab time.
    pub fn open(spec: &str, t0: f64, epoch: Instant, latency_s: f64) -> Result<Self, VideoError> {
        let open_err = |reason: String| VideoError::Open {
            source_name: spec.into(),
            reason,
        };
        let kind = if spec.starts_with("/dev/") {
            SourceKind::Device
        } else {
            SourceKind::File
        };
        if kind == SourceKind::File && !Path::new(spec).is_file() {
            return Err(open_err("no such file".into()));
        }
        let api = match kind {
            SourceKind::Device => videoio::CAP_V4L2,
            SourceKind::File => videoio::CAP_ANY,
        };
        let cap =
            videoio::VideoCapture::from_file(spec, api).map_err(|e| open_err(e.to_string()))?;
        if !cap.is_opened().map_err(|e| open_err(e.to_string()))? {
            return Err(open_err(
                "OpenCV could not open it (no backend or codec?)".into(),
            ));
        }
        Ok(VideoSource {
            name: spec.into(),
            kind,
            cap,
            frame: Mat::default(),
            seq: 0,
            t0,
            epoch,
            latency_s,
            bad_frames: 0,
        })
    }

    /// The next frame; `Ok(None)` at the end of a file (or a truncated one). A frame that
    /// decodes but cannot be converted is an error for that frame only: the next call goes on.
    pub fn next_frame(&mut self) -> Result<Option<ImageFrame>, VideoError> {
        let seq = self.seq;
        let read_err = |reason: String| VideoError::Read {
            source_name: self.name.clone(),
            seq,
            reason,
        };
        let grabbed = self
            .cap
            .read(&mut self.frame)
            .map_err(|e| read_err(e.to_string()))?;
        let grab_t = self.t0 + self.epoch.elapsed().as_secs_f64();
        if !grabbed || self.frame.empty() {
            return Ok(None);
        }
        self.seq += 1;
        let t_capture = match self.kind {
            SourceKind::File => {
                let ms = self.cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(f64::NAN);
                let fps = self.cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
                if ms.is_finite() && ms >= 0.0 && (ms > 0.0 || seq == 0) {
                    self.t0 + ms / 1000.0
                } else if fps > 0.0 {
                    self.t0 + seq as f64 / fps
                } else {
                    self.t0 + seq as f64 / 30.0
                }
            }
            SourceKind::Device => grab_t - self.latency_s,
        };
        match image_from_mat(&self.frame) {
            Ok(image) => Ok(Some(ImageFrame {
                t_capture,
                seq,
                image: Arc::new(image),
            })),
            Err(error) => {
                self.bad_frames += 1;
                Err(VideoError::Frame {
                    source_name: self.name.clone(),
                    seq,
                    error,
                })
            }
        }
    }
}

/// What a capture thread did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CaptureStats {
    pub frames: u64,
    pub bad_frames: u64,
    /// The source ended (end of file, device gone).
    pub ended: bool,
}

/// Reads `source` on its own thread (capture blocks) and hands each frame to `deliver` until
/// `stop` is set, the source ends, or `deliver` returns false (its receiver is gone). Bad
/// frames are logged and counted, and capture goes on; more than `max_consecutive_errors` in a
/// row end it.
pub fn spawn_capture(
    mut source: VideoSource,
    stop: Arc<std::sync::atomic::AtomicBool>,
    max_consecutive_errors: u32,
    mut deliver: impl FnMut(ImageFrame) -> bool + Send + 'static,
) -> std::thread::JoinHandle<CaptureStats> {
    use std::sync::atomic::Ordering;
    std::thread::Builder::new()
        .name("camera-capture".into())
        .spawn(move || {
            let mut stats = CaptureStats::default();
            let mut errors = 0;
            while !stop.load(Ordering::Relaxed) {
                match source.next_frame() {
                    Ok(Some(f)) => {
                        errors = 0;
                        stats.frames += 1;
                        if !deliver(f) {
                            break;
                        }
                    }
                    Ok(None) => {
                        stats.ended = true;
                        break;
                    }
                    Err(e) => {
                        stats.bad_frames += 1;
                        errors += 1;
                        tracing::warn!("{e}");
                        if errors > max_consecutive_errors {
                            stats.ended = true;
                            break;
                        }
                    }
                }
            }
            stats
        })
        .expect("spawn the capture thread")
}
