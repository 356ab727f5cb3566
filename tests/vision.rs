//! The vision pipeline on rendered frames: centroid and bearing accuracy, calibration files, bad
//! frames and videos, and landings flown on rendered images against the geometric camera.

mod common;

use std::sync::Arc;

use arrayvec::ArrayVec;
use nalgebra::{UnitQuaternion, Vector3};
use opencv::core::{self, Mat, Scalar, Size};
use opencv::prelude::*;
use opencv::videoio;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use common::*;
use deckland::simulated::lockstep;
use deckland_flight::camera::{BearingTracker, Intrinsics, bearings_of_normalized};
use deckland_flight::types::MAX_DETECTIONS;
use deckland_flight::vision::{
    Blob, BlobCounts, CameraFrame, Image, ImageError, ImageFrame, LightDetector, Vision,
};
use deckland_onboard::actor::ActorId;
use deckland_onboard::sensing::{OpenCvDetector, VideoSource, calibration, image_from_mat};
use deckland_world::camera::GeometricCamera;
use deckland_world::deck::{DeckMotion, DeckMotionConfig};
use deckland_world::faults::FaultPlan;
use deckland_world::render::{LightView, RenderConfig, Renderer, light_views};
use deckland_world::runner::{RunOptions, Summary};
use deckland_world::scenario::{CameraModel, Scenario};
use deckland_world::vehicle::VehicleState;

fn paper() -> Scenario {
    scenario("paper-stationary")
}

fn detector(sc: &Scenario) -> OpenCvDetector {
    OpenCvDetector::new(sc.vision, &sc.intrinsics()).expect("detector")
}

fn detect(d: &mut OpenCvDetector, img: &Image) -> (Result<BlobCounts, ImageError>, Vec<Blob>) {
    let mut out = ArrayVec::<Blob, MAX_DETECTIONS>::new();
    let r = d.detect(img, &mut out);
    (r, out.to_vec())
}

/// The blob nearest to `p`, and its distance, px.
fn nearest(blobs: &[Blob], p: [f64; 2]) -> Option<(Blob, f64)> {
    blobs
        .iter()
        .map(|b| (*b, (b.pixel[0] - p[0]).hypot(b.pixel[1] - p[1])))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("deckland-vision-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// `n` lights at random places over the image, at least `apart` px from each other and
/// `apart / 2` from the border, at ranges 1–1.5 m: with [`moderate_render`], peaks 89–200 DN
/// above the background (the brightest pixel about two thirds of that), noise 3 DN, blob radius
/// 1.6–2.4 px.
fn scene(rng: &mut ChaCha8Rng, intr: &Intrinsics, n: usize, apart: f64) -> Vec<LightView> {
    let mut lights: Vec<LightView> = Vec::new();
    while lights.len() < n {
        let m = 0.5 * apart;
        let p = [
            rng.random_range(m..intr.width as f64 - m),
            rng.random_range(m..intr.height as f64 - m),
        ];
        // Keep blobs apart so they never merge.
        if lights
            .iter()
            .any(|l| (l.pixel[0] - p[0]).hypot(l.pixel[1] - p[1]) < apart)
        {
            continue;
        }
        lights.push(LightView {
            pixel: p,
            range_m: rng.random_range(1.0..1.5),
            velocity_px: [0.0; 2],
            gain: 1.0,
        });
    }
    lights
}

fn moderate_render() -> RenderConfig {
    RenderConfig {
        light_intensity: 200.0,
        light_radius_m: 0.008,
        min_blob_radius_px: 0.8,
        background_dn: 10.0,
        noise_sigma_dn: 3.0,
        ..RenderConfig::default()
    }
}

/// At moderate SNR the centroids are within 0.2 px RMS of the projected truth (lens distortion
/// on: the truth is the distorted pixel of each light's centre).
#[test]
fn centroids_within_a_fifth_of_a_pixel_rms_at_moderate_snr() {
    let sc = paper();
    let intr = sc.intrinsics();
    let mut renderer = Renderer::new(moderate_render(), intr, 11);
    let mut det = detector(&sc);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (mut sq, mut n, mut worst) = (0.0, 0usize, 0.0f64);
    for _ in 0..100 {
        let lights = scene(&mut rng, &intr, 6, 25.0);
        let img = renderer.render(&lights).clone();
        let (r, blobs) = detect(&mut det, &img);
        r.expect("detects");
        assert_eq!(blobs.len(), lights.len(), "one blob per light");
        for l in &lights {
            let (_, e) = nearest(&blobs, l.pixel).expect("a blob");
            sq += e * e;
            n += 1;
            worst = worst.max(e);
        }
    }
    let rms = (sq / n as f64).sqrt();
    println!("centroid error over {n} lights: RMS {rms:.4} px, worst {worst:.4} px");
    assert!(rms < 0.2, "RMS {rms} px");
}

/// Saturated close lights (flat-topped blobs) still centroid well.
#[test]
fn saturated_lights_centroid_on_their_centre() {
    let sc = paper();
    let intr = sc.intrinsics();
    let mut renderer = Renderer::new(sc.render, intr, 3);
    let mut det = detector(&sc);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let (mut sq, mut n) = (0.0, 0usize);
    for _ in 0..50 {
        let mut lights = scene(&mut rng, &intr, 4, 80.0);
        for l in &mut lights {
            l.range_m = rng.random_range(0.3..0.8);
        }
        let img = renderer.render(&lights).clone();
        assert!(img.data.contains(&255), "saturated");
        let (r, blobs) = detect(&mut det, &img);
        r.unwrap();
        for l in &lights {
            let (_, e) = nearest(&blobs, l.pixel).unwrap();
            sq += e * e;
            n += 1;
        }
    }
    let rms = (sq / n as f64).sqrt();
    println!("saturated centroid RMS {rms:.4} px over {n}");
    assert!(rms < 0.2, "RMS {rms} px");
}

/// A hovering vehicle over a tilted deck: the pipeline's bearings are within the geometric
/// camera's configured noise of the true bearings, and OpenCV's undistortion agrees with the
/// flight model's own inverse of the lens model.
#[test]
fn bearings_within_the_configured_noise_of_the_geometric_truth() {
    let sc = paper();
    let intr = sc.intrinsics();
    let camera = GeometricCamera::new(sc.camera.clone(), 1);
    let deck = DeckMotion::new(&DeckMotionConfig::stationary([0.0; 3], 0.0), 0)
        .unwrap()
        .state(0.0);
    let markers: Vec<Vector3<f64>> = sc.markers.iter().map(|m| Vector3::from(*m)).collect();
    let mut renderer = Renderer::new(sc.render, intr, 2);
    let mut det = detector(&sc);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (mut sq, mut n, mut undistort_gap) = (0.0, 0usize, 0.0f64);
    for _ in 0..200 {
        let vehicle = VehicleState {
            position: Vector3::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                -rng.random_range(0.4..1.5),
            ),
            velocity: Vector3::zeros(),
            attitude: UnitQuaternion::from_euler_angles(
                rng.random_range(-0.15..0.15),
                rng.random_range(-0.15..0.15),
                rng.random_range(-3.1..3.1),
            ),
            omega: Vector3::zeros(),
            thrust: 0.0,
        };
        let views = light_views(&camera, &vehicle, &deck, &markers, None, 0.0);
        let inside: Vec<_> = views
            .iter()
            .filter(|v| {
                v.pixel[0] > 15.0
                    && v.pixel[1] > 15.0
                    && v.pixel[0] < intr.width as f64 - 15.0
                    && v.pixel[1] < intr.height as f64 - 15.0
            })
            .copied()
            .collect();
        let img = renderer.render(&inside).clone();
        let (r, blobs) = detect(&mut det, &img);
        r.unwrap();
        for v in &inside {
            let Some((b, e)) = nearest(&blobs, v.pixel) else {
                panic!("light at {:?} not found", v.pixel)
            };
            assert!(e < 1.0, "matched blob {e} px away");
            let (ux, uy) = intr.undistort_pixel(b.pixel[0], b.pixel[1]).unwrap();
            undistort_gap = undistort_gap
                .max((ux - b.normalized[0]).abs())
                .max((uy - b.normalized[1]).abs());
            // Truth: the bearing of the undistorted true point.
            let (tx, ty) = intr.undistort_pixel(v.pixel[0], v.pixel[1]).unwrap();
            let (az, dep) = bearings_of_normalized(b.normalized[0], b.normalized[1]);
            let (taz, tdep) = bearings_of_normalized(tx, ty);
            sq += (az - taz).powi(2) + (dep - tdep).powi(2);
            n += 2;
        }
    }
    let rms = (sq / n as f64).sqrt();
    // The geometric camera's noise in bearing: pixel_noise / f (at the image centre; the
    // distortion only shrinks it off axis).
    let noise = sc.camera.pixel_noise / intr.fx;
    println!(
        "bearing error RMS {:.3} mrad over {n} axes (configured noise {:.3} mrad); \
         OpenCV vs model undistortion ≤ {undistort_gap:.2e}",
        rms * 1e3,
        noise * 1e3
    );
    assert!(n > 400);
    assert!(rms < noise, "bearing RMS {rms} rad ≥ noise {noise} rad");
    assert!(undistort_gap < 1e-9);
}

#[test]
fn calibration_round_trips_through_opencv_yaml_and_xml() {
    let intr = paper().intrinsics();
    for ext in ["yml", "yaml", "xml"] {
        let p = tmp(&format!("cal.{ext}"));
        calibration::write(&p, &intr).unwrap();
        let back = calibration::read(&p).unwrap();
        assert_eq!(back, intr, "{ext}");
    }
    let text = std::fs::read_to_string(tmp("cal.yml")).unwrap();
    assert!(text.starts_with("%YAML:1.0"), "{text}");
    assert!(text.contains("camera_matrix: !!opencv-matrix"), "{text}");
}

/// A file as OpenCV's calibration sample writes it (extra keys, 5 coefficients as a column).
#[test]
fn calibration_reads_opencv_sample_output_and_names_bad_keys() {
    let sample = r#"%YAML:1.0
---
calibration_time: "Sat Dec 12 10:00:00 2026"
nr_of_frames: 25
image_width: 752
image_height: 480
board_width: 9
board_height: 6
square_size: 2.5e-02
flags: 0
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 3.0e+02, 0., 3.755e+02, 0., 3.01e+02, 2.395e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -2.5e-01, 7.0e-02, 5.0e-04, -3.0e-04, -8.0e-03 ]
avg_reprojection_error: 0.21
"#;
    let p = tmp("sample.yml");
    std::fs::write(&p, sample).unwrap();
    let i = calibration::read(&p).unwrap();
    assert_eq!((i.width, i.height), (752, 480));
    assert_eq!((i.fx, i.fy, i.cx, i.cy), (300.0, 301.0, 375.5, 239.5));
    assert_eq!(i.distortion, [-0.25, 0.07, 0.0005, -0.0003, -0.008]);

    let missing = sample.replace("image_height: 480\n", "");
    std::fs::write(&p, missing).unwrap();
    let e = calibration::read(&p).unwrap_err().to_string();
    assert!(e.contains("image_height") && e.contains("missing"), "{e}");

    let rational = sample.replace(
        "rows: 5\n   cols: 1\n   dt: d\n   data: [ -2.5e-01, 7.0e-02, 5.0e-04, -3.0e-04, -8.0e-03 ]",
        "rows: 8\n   cols: 1\n   dt: d\n   data: [ -0.25, 0.07, 0.0005, -0.0003, -0.008, 0.1, 0., 0. ]",
    );
    std::fs::write(&p, rational).unwrap();
    let e = calibration::read(&p).unwrap_err().to_string();
    assert!(
        e.contains("distortion_coefficients") && e.contains("not supported"),
        "{e}"
    );

    let e = calibration::read(&tmp("nope.yml")).unwrap_err().to_string();
    assert!(e.contains("no such file"), "{e}");
    std::fs::write(&p, "not: [a calibration").unwrap();
    assert!(calibration::read(&p).is_err());
}

/// Black, saturated, wrong size, wrong type, heavy glint and lights cut by the image border: no
/// panic, and each is rejected whole or its bad blobs are rejected and counted.
#[test]
fn bad_frames_are_rejected_or_flagged() {
    let sc = paper();
    let intr = sc.intrinsics();
    let mut det = detector(&sc);
    let (w, h) = (intr.width, intr.height);

    let (r, blobs) = detect(&mut det, &Image::filled(w, h, 0));
    assert_eq!(r.unwrap().contours, 0);
    assert!(blobs.is_empty());

    let (r, blobs) = detect(&mut det, &Image::filled(w, h, 255));
    assert!(matches!(r, Err(ImageError::Saturated { .. })), "{r:?}");
    assert!(blobs.is_empty());

    // Wrong size and inconsistent buffers, through the vision step.
    let mut vision = Vision::new(
        intr,
        BearingTracker::new(0.05, 0.1),
        Some(Box::new(detector(&sc))),
    );
    let frame = |t: f64, image: Image| {
        CameraFrame::Image(ImageFrame {
            t_capture: t,
            seq: 0,
            image: Arc::new(image),
        })
    };
    assert!(
        vision
            .process(&frame(0.0, Image::filled(640, 480, 0)))
            .is_none()
    );
    assert!(matches!(
        vision.last_error(),
        Some(ImageError::WrongSize { got_w: 640, .. })
    ));
    let broken = Image {
        width: w,
        height: h,
        data: vec![0; 100],
    };
    assert!(vision.process(&frame(0.1, broken)).is_none());
    assert_eq!(vision.stats().rejected_frames, 2);

    // Pixel types: 16-bit and float are refused by name, BGR is converted.
    let m16 = Mat::new_rows_cols_with_default(h as i32, w as i32, core::CV_16UC1, Scalar::all(0.0))
        .unwrap();
    let mut out = ArrayVec::<Blob, MAX_DETECTIONS>::new();
    let e = det.detect_mat(&m16, &mut out).unwrap_err();
    assert!(
        matches!(&e, ImageError::WrongType(t) if t.contains("16U")),
        "{e}"
    );
    let mf = Mat::new_rows_cols_with_default(4, 4, core::CV_32FC1, Scalar::all(0.5)).unwrap();
    assert!(matches!(image_from_mat(&mf), Err(ImageError::WrongType(_))));
    let bgr =
        Mat::new_rows_cols_with_default(4, 6, core::CV_8UC3, Scalar::new(10.0, 20.0, 30.0, 0.0))
            .unwrap();
    let g = image_from_mat(&bgr).unwrap();
    assert_eq!((g.width, g.height, g.data.len()), (6, 4, 24));
    assert!(g.data.iter().all(|v| *v == 22), "{:?}", g.data);

    // 30 glint specks (and more) around 4 bright lights: no panic, never more than the cap,
    // and the lights are still found.
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let cfg = RenderConfig {
        glint_specks: 30.0,
        ..sc.render
    };
    let mut renderer = Renderer::new(cfg, intr, 6);
    let mut found = 0;
    let mut total = 0;
    for _ in 0..20 {
        let mut lights = scene(&mut rng, &intr, 4, 25.0);
        for l in &mut lights {
            l.range_m = 1.2;
        }
        let img = renderer.render(&lights).clone();
        assert!(renderer.last_glints() > 10);
        let (r, blobs) = detect(&mut det, &img);
        let counts = r.unwrap();
        assert!(blobs.len() <= MAX_DETECTIONS);
        assert!(counts.contours as usize >= blobs.len());
        for l in &lights {
            total += 1;
            if nearest(&blobs, l.pixel).is_some_and(|(_, e)| e < 0.5) {
                found += 1;
            }
        }
    }
    println!("with 30 glint specks: {found}/{total} lights found");
    assert!(found * 10 >= total * 9, "{found}/{total}");

    // Lights cut by the image border are rejected and counted; one inside is kept.
    let mut renderer = Renderer::new(sc.render, intr, 7);
    let edge = |x: f64, y: f64| LightView {
        pixel: [x, y],
        range_m: 0.5,
        velocity_px: [0.0; 2],
        gain: 1.0,
    };
    let lights = [
        edge(-2.0, 100.0),
        edge(w as f64 + 1.0, 200.0),
        edge(300.0, 0.5),
        edge(400.0, 250.0),
    ];
    let img = renderer.render(&lights).clone();
    let (r, blobs) = detect(&mut det, &img);
    let counts = r.unwrap();
    assert_eq!(counts.rejected_border, 3, "{counts:?}");
    assert_eq!(blobs.len(), 1);
    assert!(nearest(&blobs, [400.0, 250.0]).unwrap().1 < 0.1);
}

fn write_video(path: &std::path::Path, frames: &[Image]) {
    let (w, h) = (frames[0].width as i32, frames[0].height as i32);
    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let mut wr = videoio::VideoWriter::new(path, fourcc, 30.0, Size::new(w, h), false).unwrap();
    assert!(
        wr.is_opened().unwrap(),
        "VideoWriter (MJPG/AVI) not available"
    );
    for f in frames {
        let m = Mat::new_rows_cols_with_data(h, w, &f.data).unwrap();
        wr.write(&m).unwrap();
    }
    wr.release().unwrap();
}

/// A video file through `VideoCapture`: every frame read with its stream time, the lights found;
/// the same file truncated: no panic, fewer frames, the source ends cleanly.
#[test]
fn video_files_and_truncated_video_files() {
    let sc = paper();
    let intr = sc.intrinsics();
    let mut renderer = Renderer::new(sc.render, intr, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let scenes: Vec<Vec<LightView>> = (0..30)
        .map(|_| {
            let mut l = scene(&mut rng, &intr, 4, 25.0);
            l.iter_mut().for_each(|v| v.range_m = 1.0);
            l
        })
        .collect();
    let frames: Vec<Image> = scenes.iter().map(|l| renderer.render(l).clone()).collect();
    let path = tmp("flight.avi");
    write_video(&path, &frames);

    let read_all = |p: &std::path::Path| {
        let mut src =
            VideoSource::open(&p.to_string_lossy(), 10.0, std::time::Instant::now(), 0.0).unwrap();
        let mut got = Vec::new();
        let mut errors = 0;
        for _ in 0..1000 {
            match src.next_frame() {
                Ok(Some(f)) => got.push(f),
                Ok(None) => break,
                Err(e) => {
                    println!("{e}");
                    errors += 1;
                }
            }
        }
        (got, errors)
    };
    let (got, errors) = read_all(&path);
    assert_eq!((got.len(), errors), (30, 0));
    let mut det = detector(&sc);
    for (k, f) in got.iter().enumerate() {
        assert!(
            (f.t_capture - (10.0 + k as f64 / 30.0)).abs() < 1e-6,
            "{}",
            f.t_capture
        );
        let (r, blobs) = detect(&mut det, &f.image);
        r.unwrap();
        assert_eq!(blobs.len(), 4, "frame {k}");
        for l in &scenes[k] {
            // JPEG compression costs some accuracy.
            assert!(nearest(&blobs, l.pixel).unwrap().1 < 0.5);
        }
    }

    let bytes = std::fs::read(&path).unwrap();
    let cut = tmp("truncated.avi");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 5]).unwrap();
    let (got, errors) = read_all(&cut);
    println!(
        "truncated to 60 %: {} frames, {errors} bad frames",
        got.len()
    );
    assert!(got.len() < 30);
    for f in &got {
        let _ = detect(&mut det, &f.image);
    }
    let header_only = tmp("header.avi");
    std::fs::write(&header_only, &bytes[..200]).unwrap();
    match VideoSource::open(
        &header_only.to_string_lossy(),
        0.0,
        std::time::Instant::now(),
        0.0,
    ) {
        Ok(mut s) => {
            for _ in 0..10 {
                let _ = s.next_frame();
            }
        }
        Err(e) => assert!(e.to_string().contains("cannot open"), "{e}"),
    }
    let e = VideoSource::open("/nonexistent.avi", 0.0, std::time::Instant::now(), 0.0)
        .err()
        .unwrap();
    assert!(e.to_string().contains("no such file"));
}

/// Wraps the OpenCV detector and corrupts frames: black, saturated, noise, half-blank.
struct Corrupting {
    inner: OpenCvDetector,
    n: u64,
    rng: ChaCha8Rng,
}

impl LightDetector for Corrupting {
    fn detect(
        &mut self,
        image: &Image,
        out: &mut ArrayVec<Blob, MAX_DETECTIONS>,
    ) -> Result<BlobCounts, ImageError> {
        self.n += 1;
        let mut img = image.clone();
        match self.n % 10 {
            1 => img.data.fill(0),
            3 => img.data.fill(255),
            5 => img.data.iter_mut().for_each(|v| *v = self.rng.random()),
            7 => {
                let half = img.data.len() / 2;
                img.data[..half].fill(0)
            }
            _ => {}
        }
        self.inner.detect(&img, out)
    }
}

/// A rendered flight with 30 glint specks a frame and 4 frames in 10 corrupted: no panic, bad
/// frames rejected and counted, the estimate finite throughout.
#[test]
fn the_estimator_stays_finite_through_bad_frames_and_glint() {
    let mut sc = paper();
    sc.sim.camera = CameraModel::Rendered;
    sc.render.glint_specks = 30.0;
    sc.sim.duration = 20.0;
    let opts = RunOptions {
        seed: 3,
        record: true,
        keep_commands: false,
    };
    let mut ls = lockstep(&sc, opts, &FaultPlan::default()).unwrap();
    ls.vision.set_detector(Box::new(Corrupting {
        inner: detector(&sc),
        n: 0,
        rng: ChaCha8Rng::seed_from_u64(1),
    }));
    while ls.step() {}
    let stats = *ls.vision.stats();
    let r = ls.finish();
    let s = &r.summary;
    println!("{}", describe(s));
    println!("{stats:?}");
    assert!(stats.rejected_frames > 0, "saturated frames rejected");
    assert!(stats.blobs.contours > 0);
    let estimates: Vec<_> = r.series.iter().filter_map(|x| x.estimate).collect();
    assert!(!estimates.is_empty());
    assert!(
        estimates.iter().all(|e| e.iter().all(|v| v.is_finite())),
        "non-finite estimate"
    );
    assert!(
        r.series
            .iter()
            .filter_map(|x| x.sigma)
            .all(|e| e.iter().all(|v| v.is_finite()))
    );
}

/// Flies `sc` with both cameras for each seed (lockstep, rendered frames through OpenCV).
fn fly_both(sc: &Scenario, seeds: std::ops::RangeInclusive<u64>) -> (Vec<Summary>, Vec<Summary>) {
    let fly = |camera: CameraModel| -> Vec<Summary> {
        let mut sc = sc.clone();
        sc.sim.camera = camera;
        fly_seeds_with(&sc, seeds.clone(), &FaultPlan::default())
    };
    (fly(CameraModel::Geometric), fly(CameraModel::Rendered))
}

fn mean_rms(runs: &[Summary]) -> [f64; 2] {
    let n = runs.len() as f64;
    let e: Vec<_> = runs
        .iter()
        .map(|s| s.estimate_rms.expect("estimate"))
        .collect();
    [
        e.iter().map(|e| e.position).sum::<f64>() / n,
        e.iter().map(|e| e.attitude).sum::<f64>() / n,
    ]
}

fn rendered_lands_like_geometric(name: &str) {
    let sc = scenario(name);
    let (geo, ren) = fly_both(&sc, 1..=6);
    for s in &ren {
        println!("rendered {}", describe(s));
        assert!(s.vision.image_frames > 0 && s.vision.detections > 0);
    }
    let unsafe_runs: Vec<_> = ren.iter().filter(|s| !s.safe).map(|s| s.seed).collect();
    assert!(
        unsafe_runs.is_empty(),
        "{name}: unsafe rendered landings {unsafe_runs:?}"
    );
    let (g, r) = (mean_rms(&geo), mean_rms(&ren));
    println!(
        "{name}: mean RMS estimate error, geometric pos {:.2} mm att {:.3}°, rendered pos {:.2} mm \
         att {:.3}° (ratios {:.2}, {:.2})",
        g[0] * 1e3,
        g[1].to_degrees(),
        r[0] * 1e3,
        r[1].to_degrees(),
        r[0] / g[0],
        r[1] / g[1]
    );
    assert!(
        r[0] <= 1.5 * g[0],
        "position: rendered {} vs geometric {}",
        r[0],
        g[0]
    );
    assert!(
        r[1] <= 1.5 * g[1],
        "attitude: rendered {} vs geometric {}",
        r[1],
        g[1]
    );
}

#[test]
fn paper_stationary_lands_safe_on_rendered_frames() {
    rendered_lands_like_geometric("paper-stationary");
}

#[test]
fn paper_moving_lands_safe_on_rendered_frames() {
    rendered_lands_like_geometric("paper-moving");
}

/// A video file through a capture thread into the actor application's camera source and vision
/// actors: every frame reaches the estimator's mailbox as bearings of four lights, in order.
#[test]
fn video_capture_feeds_the_camera_source_and_vision_actors() {
    use actix::prelude::*;
    use deckland_onboard::app::child::{Child, Clock};
    use deckland_onboard::app::flight::{CameraSourceActor, VisionActor};
    use deckland_onboard::app::messages::{CameraFrameMsg, FrameMsg};
    use deckland_onboard::app::supervision::SupervisionConfig;
    use deckland_onboard::sensing::video::spawn_capture;
    use std::sync::atomic::AtomicBool;

    struct Sink(std::rc::Rc<std::cell::RefCell<Vec<FrameMsg>>>);
    impl Actor for Sink {
        type Context = Context<Self>;
    }
    impl Handler<FrameMsg> for Sink {
        type Result = ();
        fn handle(&mut self, m: FrameMsg, _: &mut Context<Self>) {
            self.0.borrow_mut().push(m);
        }
    }

    let sc = paper();
    let intr = sc.intrinsics();
    let mut renderer = Renderer::new(sc.render, intr, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let frames: Vec<Image> = (0..20)
        .map(|_| {
            let mut l = scene(&mut rng, &intr, 4, 40.0);
            l.iter_mut().for_each(|v| v.range_m = 1.0);
            renderer.render(&l).clone()
        })
        .collect();
    let path = tmp("capture.avi");
    write_video(&path, &frames);

    let got = std::rc::Rc::new(std::cell::RefCell::new(Vec::new()));
    let sys = actix::System::new();
    let got2 = got.clone();
    let stats = sys.block_on(async move {
        let sup = SupervisionConfig::default();
        let clock = Clock::start(0.0);
        let child = |a: ActorId| Child::new(a, &sup, None, clock);
        let sink = Sink(got2).start();
        let mut vision = VisionActor::new(
            child(ActorId::Vision),
            deckland::simulated::vision_for(&{
                let mut s = sc.clone();
                s.sim.camera = CameraModel::Rendered;
                s
            })
            .unwrap(),
        );
        vision.node.estimator = Some(sink.recipient());
        let vision = vision.start();
        let mut cam = CameraSourceActor::new(child(ActorId::CameraSource));
        cam.node.out = Some(vision.recipient());
        let cam = cam.start();
        let src = VideoSource::open(&path.to_string_lossy(), 0.0, std::time::Instant::now(), 0.0)
            .unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let h = spawn_capture(src, stop, 5, move |f| {
            cam.try_send(CameraFrameMsg(CameraFrame::Image(f), None))
                .is_ok()
        });
        while !h.is_finished() {
            actix::clock::sleep(std::time::Duration::from_millis(5)).await;
        }
        actix::clock::sleep(std::time::Duration::from_millis(200)).await;
        h.join().unwrap()
    });
    assert_eq!(stats.frames, 20);
    assert!(stats.ended);
    let got = got.borrow();
    assert_eq!(got.len(), 20);
    for (k, m) in got.iter().enumerate() {
        assert_eq!(m.0.seq, k as u64);
        assert_eq!(m.0.detections.len(), 4, "frame {k}");
    }
    // Lights are tracked from the second frame on only where they stay put; these scenes jump.
    assert!(got[0].0.detections.iter().all(|d| d.rate.is_none()));
}

/// Motion blur and a bright horizon band: a blurred light still centroids on its mid-exposure
/// pixel; the band (touching the border, too large) is rejected and the lights below it kept.
#[test]
fn motion_blur_and_horizon_band() {
    use deckland_world::render::HorizonBand;
    let sc = paper();
    let intr = sc.intrinsics();
    let mut det = detector(&sc);
    let cfg = RenderConfig {
        motion_blur_px: Some(8.0),
        horizon_band: Some(HorizonBand {
            rows: 60,
            brightness_dn: 120.0,
        }),
        ..sc.render
    };
    let mut renderer = Renderer::new(cfg, intr, 4);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let (mut sq, mut n) = (0.0, 0);
    for _ in 0..30 {
        let mut lights = scene(&mut rng, &intr, 4, 60.0);
        for l in &mut lights {
            l.pixel[1] = l.pixel[1].max(120.0);
            l.range_m = 1.5;
            l.velocity_px = [rng.random_range(-6.0..6.0), rng.random_range(-6.0..6.0)];
        }
        let img = renderer.render(&lights).clone();
        let (r, blobs) = detect(&mut det, &img);
        let counts = r.unwrap();
        assert!(
            counts.rejected_border + counts.rejected_area >= 1,
            "{counts:?}"
        );
        assert!(
            blobs.iter().all(|b| b.pixel[1] > 60.0),
            "the band is not a light"
        );
        for l in &lights {
            let (_, e) = nearest(&blobs, l.pixel).expect("blurred light found");
            sq += e * e;
            n += 1;
        }
    }
    let rms = (sq / n as f64).sqrt();
    println!("blurred centroid RMS {rms:.4} px over {n}");
    assert!(rms < 0.2, "{rms}");
}

/// Why: a sun glint or a hot pixel is a blob smaller than a landing light seen from close by;
/// handed to the association it costs work and invites a wrong pairing. What: on rendered
/// paper-moving frames with 10 glints a frame, the estimator's size gate (`light_radius_m`, the
/// blob's half-maximum radius against a light's image at the farthest a light can be) rejects
/// glints as the vehicle comes close, and every seed associates no fewer lights than with the gate
/// off (the flights diverge once a glint is rejected, so this bounds, rather than proves, that no
/// landing light was rejected) and lands safe.
#[test]
fn glints_smaller_than_a_light_at_its_range_are_rejected_and_no_light_is() {
    let mut sc = scenario("paper-moving");
    sc.sim.camera = CameraModel::Rendered;
    sc.render.glint_specks = 10.0;
    assert!(sc.estimator.light_radius_m.is_some(), "the built-in gates");
    let mut off = sc.clone();
    off.estimator.light_radius_m = None;
    let on_runs = fly_seeds_with(&sc, 1..=4u64, &FaultPlan::default());
    let off_runs = fly_seeds_with(&off, 1..=4u64, &FaultPlan::default());
    let mut rejected = 0;
    for (a, b) in on_runs.iter().zip(&off_runs) {
        println!(
            "seed {}: gate on {} too small, {} associated, {} unassociated; off {} associated, \
             {} unassociated ({})",
            a.seed,
            a.estimator.detections_too_small,
            a.estimator.detections_associated,
            a.estimator.detections_unassociated,
            b.estimator.detections_associated,
            b.estimator.detections_unassociated,
            describe(a)
        );
        assert!(a.safe, "{}", describe(a));
        assert_eq!(b.estimator.detections_too_small, 0, "no gate, no rejection");
        assert!(
            a.estimator.detections_associated >= b.estimator.detections_associated,
            "a landing light was rejected as too small"
        );
        rejected += a.estimator.detections_too_small;
    }
    assert!(rejected > 1000, "glints rejected: {rejected}");
}
