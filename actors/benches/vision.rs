//! Vision figures (plain harness, one run): per-frame time of the OpenCV light detector on
//! rendered 752×480 frames of the paper's four lights, and rendering time per frame.
//!
//! The frames come from a hovering paper-moving flight and are written as PGM files to
//! `$DECKLAND_BENCH_FRAMES` (default: a directory under the system temp dir). When
//! `$DECKLAND_BENCH_PYTHON` names a Python with cv2 (ci/bench sets the ci/ venv), the baselines of
//! `ci/bench_vision.py` (OpenCV's SimpleBlobDetector, and threshold + contours + moments, from
//! Python) run on the same files in the same run, and the ratios are printed; then the centroid
//! accuracy of `deckland detect` and SimpleBlobDetector on frames of LEDs with known centres that
//! `ci/vision_accuracy.py` draws independently of deckland's renderer.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use arrayvec::ArrayVec;
use deckland::config::load_scenario;
use deckland_flight::types::MAX_DETECTIONS;
use deckland_flight::vision::{CameraFrame, Image, LightDetector};
use deckland_onboard::sensing::OpenCvDetector;
use deckland_world::render::{Renderer, light_views};
use deckland_world::runner::WorldSim;
use deckland_world::scenario::CameraModel;

const FRAMES: usize = 100;
const REPEATS: usize = 50;

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)]
}

fn main() {
    let mut sc = load_scenario("paper-moving").expect("built-in scenario");
    sc.sim.camera = CameraModel::Rendered;
    let intr = sc.intrinsics();
    // Frames of a vehicle holding over the moving deck (no commands: the autopilot holds).
    let mut sim = WorldSim::new(&sc, 1).expect("world");
    let mut frames: Vec<Image> = Vec::new();
    let mut views = Vec::new();
    while frames.len() < FRAMES {
        let Some(start) = sim.begin_step() else { break };
        let d = sim.end_step(None);
        for f in d.frames {
            if let CameraFrame::Image(i) = f {
                frames.push((*i.image).clone());
                views.push(light_views(
                    &sim.world.camera,
                    &start.vehicle,
                    &start.deck,
                    &sim.world.markers,
                    None,
                    sc.render.exposure_s,
                ));
            }
        }
    }
    let dir = std::env::var_os("DECKLAND_BENCH_FRAMES")
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("deckland-bench-frames"));
    std::fs::create_dir_all(&dir).expect("frames dir");
    for (k, f) in frames.iter().enumerate() {
        std::fs::write(dir.join(format!("frame-{k:03}.pgm")), f.to_pgm()).expect("write frame");
    }

    // Rendering.
    let mut renderer = Renderer::new(sc.render, intr, 1);
    let mut render_t = Vec::new();
    for v in views.iter().cycle().take(3 * FRAMES) {
        let t0 = Instant::now();
        std::hint::black_box(renderer.render(v));
        render_t.push(t0.elapsed().as_secs_f64());
    }

    // Detection: each frame REPEATS times, interleaved over the frames.
    let mut det = OpenCvDetector::new(sc.vision, &intr).expect("detector");
    let mut out = ArrayVec::<_, MAX_DETECTIONS>::new();
    let mut lights = 0;
    for f in &frames {
        det.detect(f, &mut out).expect("detects");
        lights += out.len();
    }
    let mut det_t = Vec::with_capacity(FRAMES * REPEATS);
    for _ in 0..REPEATS {
        for f in &frames {
            let t0 = Instant::now();
            det.detect(f, &mut out).expect("detects");
            det_t.push(t0.elapsed().as_secs_f64());
            std::hint::black_box(&out);
        }
    }
    let det_p50 = pct(&mut det_t, 0.5);
    let det_p90 = pct(&mut det_t, 0.9);
    let render_p50 = pct(&mut render_t, 0.5);
    println!(
        "vision: {} frames {}x{}, {:.2} lights per frame; detector (one thread) p50 {:.1} µs, \
         p90 {:.1} µs (target ≤ 60 µs median); rendering p50 {:.2} ms per frame",
        frames.len(),
        intr.width,
        intr.height,
        lights as f64 / frames.len() as f64,
        det_p50 * 1e6,
        det_p90 * 1e6,
        render_p50 * 1e3
    );
    println!("frames written to {}", dir.display());

    let Some(python) = std::env::var_os("DECKLAND_BENCH_PYTHON") else {
        println!("(set DECKLAND_BENCH_PYTHON to a Python with cv2 for the Python baselines)");
        return;
    };
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../ci/bench_vision.py");
    let o = Command::new(&python)
        .arg(script)
        .arg(&dir)
        .arg(sc.vision.threshold_dn.to_string())
        .output()
        .expect("run the Python baseline");
    if !o.status.success() {
        eprintln!(
            "Python baseline failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        std::process::exit(1);
    }
    let text = String::from_utf8_lossy(&o.stdout);
    let v: serde_json::Value = serde_json::from_str(text.trim()).expect("baseline JSON");
    let blob = v["simple_blob_detector_p50_s"].as_f64().unwrap();
    let contours = v["contours_moments_p50_s"].as_f64().unwrap();
    println!(
        "python (cv2 {}, one thread): SimpleBlobDetector p50 {:.1} µs ({:.2} blobs per frame), \
         threshold+contours+moments p50 {:.1} µs",
        v["cv2"].as_str().unwrap_or("?"),
        blob * 1e6,
        v["simple_blob_detector_blobs"].as_f64().unwrap_or(f64::NAN),
        contours * 1e6
    );
    println!(
        "ratio: SimpleBlobDetector / deckland detector = {:.1}x; Python contours / deckland = {:.1}x",
        blob / det_p50,
        contours / det_p50
    );

    // Centroid accuracy beside SimpleBlobDetector's, on frames drawn independently of deckland's
    // renderer (ci/vision_accuracy.py): clean (noise 2 DN) and noisy (noise 5 DN on 20 DN).
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../ci/vision_accuracy.py");
    for (what, args) in [
        ("clean", &["--noise", "2", "--frames", "50"][..]),
        (
            "noisy",
            &["--noise", "5", "--background", "20", "--frames", "50"][..],
        ),
    ] {
        let o = Command::new(&python)
            .arg(script)
            .arg(env!("CARGO_BIN_EXE_deckland"))
            .arg(dir.join(format!("accuracy-{what}")))
            .args(args)
            .output()
            .expect("run the accuracy check");
        if !o.status.success() {
            eprintln!(
                "accuracy check failed: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            std::process::exit(1);
        }
        let v: serde_json::Value =
            serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim()).expect("JSON");
        for who in ["deckland", "simple_blob_detector"] {
            let d = &v[who];
            println!(
                "centroids, {what} frames ({} LEDs): {who} mean {:.4} px, worst {:.4} px, {} missed, \
                 {} false lights",
                v["lights"],
                d["mean_error_px"].as_f64().unwrap_or(f64::NAN),
                d["worst_error_px"].as_f64().unwrap_or(f64::NAN),
                d["missed"],
                d["false_lights"]
            );
        }
    }
}
