//! The `deckland` binary end to end.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn deckland(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_deckland"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run deckland")
}

fn tmp(name: &str) -> PathBuf {
    let d =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A JSON file the command wrote.
fn json(path: &Path) -> serde_json::Value {
    let s = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&s).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn text(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn sim(out: &Path) -> Output {
    deckland(&[
        "sim",
        "--scenario",
        "paper-stationary",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
    ])
}

#[test]
fn sim_writes_summary_and_timeseries_deterministically() {
    let a = tmp("sim-a");
    let o = sim(&a);
    assert!(o.status.success(), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("outcome:"), "{stdout}");

    let summary = std::fs::read_to_string(a.join("summary.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&summary).unwrap();
    for key in [
        "outcome",
        "safe",
        "touchdown",
        "time_to_touchdown",
        "error_at_touchdown",
        "nees_mean",
    ] {
        assert!(
            v.get(key).is_some(),
            "summary.json lacks `{key}`:\n{summary}"
        );
    }
    assert!(
        v["outcome"].is_string() && v["safe"].is_boolean(),
        "{summary}"
    );
    // A stationary deck from a hover above it must touch down.
    let td = &v["touchdown"];
    assert!(td.is_object(), "no touchdown:\n{summary}");
    for key in ["rel_velocity", "miss", "tilt"] {
        assert!(td.get(key).is_some(), "touchdown lacks `{key}`");
    }
    let e = &v["error_at_touchdown"];
    if !e.is_null() {
        assert!(
            e.get("position").is_some() && e.get("attitude").is_some(),
            "{summary}"
        );
    }

    let csv = std::fs::read_to_string(a.join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 2 + 36 + 9 + 5 + 6);
    for col in [
        "t",
        "phase",
        "truth_x",
        "est_psi",
        "sigma_r",
        "sp_acc_z",
        "cmd_mode",
        "vehicle_d",
        "deck_n",
    ] {
        assert!(header.contains(&col), "header lacks {col}: {header:?}");
    }
    let mut rows = 0;
    for l in lines {
        assert_eq!(l.split(',').count(), header.len(), "{l}");
        rows += 1;
    }
    assert!(rows > 10, "{rows} rows");

    // The same scenario and seed give byte-identical files.
    let b = tmp("sim-b");
    let o = sim(&b);
    assert!(o.status.success(), "{}", text(&o));
    for f in ["summary.json", "timeseries.csv"] {
        assert!(
            std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
            "{f} differs between two identical runs"
        );
    }
}

#[test]
fn bad_config_fails_with_file_and_key() {
    let d = tmp("bad");
    let f = d.join("bad.toml");
    std::fs::write(&f, "base = \"paper-moving\"\n[estimator]\nsigam = 0.01\n").unwrap();
    let f = f.to_str().unwrap();
    for args in [
        vec!["check-config", f],
        vec!["sim", "--scenario", f, "--out", d.to_str().unwrap()],
    ] {
        let o = deckland(&args);
        assert!(!o.status.success(), "{}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(f) && err.contains("estimator.sigam") && err.contains("unknown field"),
            "{err}"
        );
    }
    assert!(!d.join("summary.json").exists());
}

#[test]
fn check_config_and_scenarios() {
    let o = deckland(&["check-config", "paper-moving"]);
    assert!(o.status.success(), "{}", text(&o));
    let o = deckland(&["scenarios"]);
    assert!(o.status.success(), "{}", text(&o));
    let s = String::from_utf8_lossy(&o.stdout);
    for name in ["paper-stationary", "paper-moving", "full-scale-ss4"] {
        assert!(s.contains(name), "{s}");
    }
    let o = deckland(&["sim", "--scenario", "no-such-scenario"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no-such-scenario"));
}

/// `deckland detect` on a rendered frame with its OpenCV calibration file: the four lights,
/// printed and drawn; JSON lines on request; clear errors on bad input.
#[test]
fn detect_reports_the_lights_of_an_image_and_annotates_it() {
    use deckland_world::render::{LightView, Renderer};
    let d = tmp("detect");
    let sc = deckland::config::load_scenario("paper-stationary").unwrap();
    let intr = sc.intrinsics();
    let mut r = Renderer::new(sc.render, intr, 1);
    let lights: Vec<LightView> = [
        [100.0, 100.0],
        [400.25, 240.5],
        [600.0, 300.0],
        [300.0, 400.0],
    ]
    .iter()
    .map(|&pixel| LightView {
        pixel,
        range_m: 1.0,
        velocity_px: [0.0; 2],
        gain: 1.0,
    })
    .collect();
    let img = d.join("frame.pgm");
    std::fs::write(&img, r.render(&lights).to_pgm()).unwrap();
    let cal = d.join("camera.yml");
    deckland_onboard::sensing::calibration::write(&cal, &intr).unwrap();
    let ann = d.join("annotated.png");
    let o = deckland(&[
        "detect",
        img.to_str().unwrap(),
        "--calibration",
        cal.to_str().unwrap(),
        "--out",
        ann.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("752x480: 4 lights"), "{stdout}");
    // The light drawn at (400.25, 240.5), as printed: `px ( x,  y)`; at 1 m the paper's lights
    // saturate (a clipped top of 38 pixels), whose edges cost a few hundredths of a pixel.
    let printed: Vec<f64> = stdout
        .lines()
        .find(|l| l.contains("( 400."))
        .and_then(|l| l.split_once("px (")?.1.split_once(')'))
        .map(|(xy, _)| xy.split(',').map(|v| v.trim().parse().unwrap()).collect())
        .unwrap_or_else(|| panic!("no light near x = 400: {stdout}"));
    assert!(
        (printed[0] - 400.25).abs() < 0.05 && (printed[1] - 240.5).abs() < 0.05,
        "{stdout}"
    );
    let png = std::fs::read(&ann).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");

    let o = deckland(&[
        "detect",
        img.to_str().unwrap(),
        "--json",
        "--threshold",
        "250",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let line = String::from_utf8_lossy(&o.stdout);
    let v: serde_json::Value = serde_json::from_str(line.lines().next().unwrap()).unwrap();
    assert!(v["lights"].is_array());

    let o = deckland(&["detect", d.join("missing.png").to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(text(&o).contains("no such file"), "{}", text(&o));
    let small = deckland_flight::vision::Image::filled(320, 240, 0);
    let small_p = d.join("small.pgm");
    std::fs::write(&small_p, small.to_pgm()).unwrap();
    let o = deckland(&[
        "detect",
        small_p.to_str().unwrap(),
        "--calibration",
        cal.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("the calibration is for 752×480"),
        "{}",
        text(&o)
    );
}

/// A campaign split into shards (`--shard I/N`, as cluster array jobs run it) and merged
/// (`deckland campaign merge`) writes what the whole campaign writes: the same campaign.json
/// but for the wall time, and the same runs.csv. Parts of another campaign, overlaps and missing
/// shards are refused with the reason.
#[test]
fn campaign_shards_merged_equal_the_whole_campaign() {
    let base = tmp("campaign-shards");
    let dir = |n: &str| base.join(n).to_string_lossy().into_owned();
    let fly = |out: &str, extra: &[&str]| {
        let mut args = vec![
            "campaign",
            "--scenario",
            "paper-moving",
            "--runner",
            "lockstep",
            "--runs",
            "7",
            "--seed",
            "3",
            "--jobs",
            "2",
            "--out",
            out,
        ];
        args.extend_from_slice(extra);
        let o = deckland(&args);
        assert!(o.status.success(), "{}", text(&o));
    };
    fly(&dir("whole"), &[]);
    for i in 1..=3 {
        fly(&dir(&format!("s{i}")), &["--shard", &format!("{i}/3")]);
    }
    let o = deckland(&[
        "campaign",
        "merge",
        &dir("s2"),
        &dir("s1"),
        &dir("s3"),
        "--out",
        &dir("merged"),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let json = |n: &str| -> serde_json::Value {
        let mut v: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(base.join(n).join("campaign.json")).unwrap(),
        )
        .unwrap();
        v.as_object_mut().unwrap().remove("wall_s");
        v
    };
    let whole = json("whole");
    assert_eq!(whole["runs"], 7);
    assert_eq!(json("merged"), whole);
    assert_eq!(json("s2")["shard"], "2/3");
    assert_eq!(json("s2")["indices"], serde_json::json!([2, 4]));
    let csv = |n: &str| std::fs::read_to_string(base.join(n).join("runs.csv")).unwrap();
    assert_eq!(csv("merged"), csv("whole"));
    assert_eq!(csv("whole").lines().count(), 8);
    // A missing shard, an overlap, another campaign.
    let o = deckland(&[
        "campaign",
        "merge",
        &dir("s1"),
        &dir("s3"),
        "--out",
        &dir("bad"),
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("a shard is missing"), "{}", text(&o));
    let o = deckland(&[
        "campaign",
        "merge",
        &dir("s1"),
        &dir("whole"),
        "--out",
        &dir("bad"),
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("appears twice"), "{}", text(&o));
    fly(
        &dir("other"),
        &["--shard", "1/3", "--first", "0", "--camera", "rendered"],
    );
    let o = deckland(&[
        "campaign",
        "merge",
        &dir("other"),
        &dir("s2"),
        &dir("s3"),
        "--out",
        &dir("bad"),
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("different campaigns"), "{}", text(&o));
}

/// `campaign --sweep` flies every cell of amplitude × period × wind and writes the table.
#[test]
fn campaign_sweep_writes_a_row_per_cell() {
    let out = tmp("sweep");
    let o = deckland(&[
        "campaign",
        "--scenario",
        "paper-moving",
        "--runner",
        "lockstep",
        "--runs",
        "2",
        "--sweep",
        "--amplitudes",
        "0,1",
        "--periods",
        "1",
        "--winds",
        "0,0.5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = json(&out.join("sweep.json"));
    let cells = v["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 4);
    assert_eq!(cells[0]["amplitude"], 0.0);
    assert_eq!(cells[1]["wind"], 0.5);
    assert!(cells.iter().all(|c| c["runs"] == 2));
    // Without deck motion or wind the landings are the calm ones: safe.
    assert_eq!(cells[0]["success_rate"], 1.0, "{}", cells[0]);
    let md = std::fs::read_to_string(out.join("sweep.md")).unwrap();
    assert_eq!(
        md.lines()
            .filter(|l| l.starts_with("| 0 |") || l.starts_with("| 1 |"))
            .count(),
        4
    );
    let o = deckland(&[
        "campaign",
        "--sweep",
        "--periods",
        "0",
        "--runs",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("--periods > 0"), "{}", text(&o));
}

/// `campaign --sweep` over the sea (irregular-sea decks): wave directions × ship speeds, the
/// peak period from the significant height (Pierson–Moskowitz), each cell recording the sea it
/// flew and its time to touchdown; on another deck the sea axes are refused by name.
#[test]
fn campaign_sweep_over_the_sea() {
    let out = tmp("sweep-sea");
    let o = deckland(&[
        "campaign",
        "--scenario",
        "full-scale-ss4",
        "--runner",
        "lockstep",
        "--runs",
        "1",
        "--sweep",
        "--amplitudes",
        "0.5",
        "--tp-from-hs",
        "--wave-directions",
        "0,90",
        "--ship-speeds",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = json(&out.join("sweep.json"));
    let cells = v["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 2);
    for (c, dir) in cells.iter().zip([0.0, 90.0]) {
        let sea = &c["sea"];
        assert_eq!(sea["wave_direction_deg"], dir, "{c}");
        assert_eq!(sea["ship_speed"], 2.0);
        // Hs 0.95 m (0.5 × 1.9): Tp = 5·√0.95.
        assert!((sea["hs"].as_f64().unwrap() - 0.95).abs() < 1e-12);
        assert!((sea["tp"].as_f64().unwrap() - 5.0 * 0.95f64.sqrt()).abs() < 1e-12);
        assert!(
            c["time_to_touchdown_mean"].is_null()
                || c["time_to_touchdown_mean"].as_f64().unwrap() > 0.0
        );
    }
    let md = std::fs::read_to_string(out.join("sweep.md")).unwrap();
    assert!(md.contains("waves 90°, ship 2 m/s"), "{md}");
    let o = deckland(&[
        "campaign",
        "--scenario",
        "paper-moving",
        "--sweep",
        "--wave-directions",
        "90",
        "--runs",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("need an irregular-sea deck"),
        "{}",
        text(&o)
    );
}

/// `campaign --sweep` over the vehicle's inner loop: a cell per inner loop × attitude time
/// constant × delay, each flying that vehicle; a bad value names the axis.
#[test]
fn campaign_sweep_over_the_inner_loop() {
    let out = tmp("sweep-vehicle");
    let o = deckland(&[
        "campaign",
        "--scenario",
        "paper-moving",
        "--runner",
        "lockstep",
        "--runs",
        "2",
        "--sweep",
        "--inner-loops",
        "rate-loop,attitude-lag",
        "--tau-attitudes",
        "0.04,0.25",
        "--delays",
        "0.02",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = json(&out.join("sweep.json"));
    let cells = v["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 4);
    assert_eq!(cells[2]["vehicle"]["inner_loop"], "attitude-lag");
    assert_eq!(cells[3]["vehicle"]["tau_attitude"], 0.25);
    assert!(
        cells
            .iter()
            .all(|c| c["vehicle"]["command_delay_s"] == 0.02)
    );
    assert!(cells.iter().all(|c| c["success_rate"] == 1.0), "{cells:?}");
    let md = std::fs::read_to_string(out.join("sweep.md")).unwrap();
    assert!(md.contains("attitude-lag τ 0.04 s, delay 20 ms"), "{md}");
    let o = deckland(&[
        "campaign",
        "--sweep",
        "--inner-loops",
        "rate-lop",
        "--runs",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("rate-lop"), "{}", text(&o));
    let o = deckland(&[
        "campaign",
        "--sweep",
        "--delays=-1",
        "--runs",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("vehicle.command_delay_s"), "{}", text(&o));
}

fn venv_python() -> PathBuf {
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    assert!(
        python.exists(),
        "run ci/deps (the README's test command does)"
    );
    python
}

fn py_script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../tests/py/{name}"))
}

/// `deckland sim` (the actors, with an estimator panic injected) writes an MCAP flight log that
/// the independent Python `mcap` package reads back: every channel declared, every message JSON
/// with its schema's required fields; one IMU sample, guidance input and command per tick; the
/// restart and the fault on their channels. `deckland replay` then reproduces it bit for bit.
#[test]
fn sim_flight_log_reads_back_in_python_mcap_and_replays() {
    let out = tmp("mcap");
    let plan = out.join("faults.toml");
    std::fs::write(
        &plan,
        "[[faults]]\nat = 6.0\ntarget = \"estimator\"\nkind = \"panic\"\n\
         [[faults]]\nat = 7.0\ntarget = \"imu\"\nkind = \"imu-nan\"\nduration = 0.05\n",
    )
    .unwrap();
    let o = deckland(&[
        "sim",
        "--runner",
        "actors",
        "--camera",
        "geometric",
        "--scenario",
        "paper-moving",
        "--faults",
        plan.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let log = out.join("flight.mcap");
    let r = Command::new(venv_python())
        .arg(py_script("mcap_read.py"))
        .arg(&log)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", text(&r));
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&r.stdout).lines().last().unwrap()).unwrap();
    assert_eq!(v["problems"], serde_json::json!([]), "{v}");
    let mut topics: Vec<&str> = deckland_onboard::flightlog::CHANNELS
        .iter()
        .map(|c| c.0)
        .collect();
    topics.sort();
    assert_eq!(
        v["declared"],
        serde_json::json!(topics),
        "declared channels"
    );
    let rows = std::fs::read_to_string(out.join("timeseries.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    let count = |topic: &str| v["topics"][topic]["count"].as_u64().unwrap_or(0);
    for (topic, _) in deckland_onboard::flightlog::CHANNELS {
        // No reset and no sitl in this flight.
        if !["/estimator_reset", "/autopilot_command"].contains(&topic) {
            assert!(count(topic) > 0, "{topic} empty: {v}");
        }
    }
    for topic in ["/truth", "/vehicle", "/deck"] {
        assert_eq!(count(topic) as usize, rows, "{topic}");
    }
    assert_eq!(count("/imu"), count("/command"), "a command per IMU sample");
    assert_eq!(count("/fault"), 2);
    assert_eq!(count("/supervision"), 1, "the estimator's restart");
    println!("{v}");

    let o = deckland(&["replay", log.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("reproduced bit for bit"), "{}", text(&o));
    println!("{}", String::from_utf8_lossy(&o.stdout));

    // One command changed by a micro-newton: replay finds that tick.
    let bad = out.join("tampered.mcap");
    let r = Command::new(venv_python())
        .arg(py_script("mcap_tamper.py"))
        .args([
            log.to_str().unwrap(),
            bad.to_str().unwrap(),
            "/command",
            "1500",
            "thrust",
            "1e-6",
        ])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", text(&r));
    let o = deckland(&["replay", bad.to_str().unwrap()]);
    assert!(!o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("tick 1500") && text(&o).contains("command differs"),
        "{}",
        text(&o)
    );
    // Cut off anywhere past the first ticks (as when the process dies): what is whole replays.
    let bytes = std::fs::read(&log).unwrap();
    for share in [0.6, 0.75, 0.9] {
        let cut = out.join("cut.mcap");
        std::fs::write(&cut, &bytes[..(bytes.len() as f64 * share) as usize]).unwrap();
        let o = deckland(&["replay", cut.to_str().unwrap()]);
        assert!(o.status.success(), "cut at {share}: {}", text(&o));
        assert!(text(&o).contains("cut off"), "{}", text(&o));
    }
    // Not a log at all.
    let o = deckland(&["replay", out.join("summary.json").to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(text(&o).contains("not MCAP"), "{}", text(&o));
}

/// Checks that `path` is a PNG that decodes, is at least `min` pixels each way and is not
/// (nearly) one colour: a drawn figure.
/// Runs `deckland report DIR --out OUT`; checks each figure and its link in `report.md`, which
/// it returns.
fn report_with_figures(dir: &Path, out: &Path, figures: &[&str]) -> String {
    let o = deckland(&[
        "report",
        dir.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for f in figures {
        assert_figure(&out.join(f), (800, 500));
        assert!(
            md.contains(&format!("]({f})")),
            "report.md lacks {f}:\n{md}"
        );
    }
    md
}

fn assert_figure(path: &Path, min: (u32, u32)) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap_or_else(|e| panic!("{}: not a PNG: {e}", path.display()));
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader
        .next_frame(&mut buf)
        .unwrap_or_else(|e| panic!("{}: does not decode: {e}", path.display()));
    assert!(
        info.width >= min.0 && info.height >= min.1,
        "{}: {}×{}",
        path.display(),
        info.width,
        info.height
    );
    let px = info.color_type.samples();
    let pixels: Vec<&[u8]> = buf[..info.buffer_size()].chunks(px).collect();
    let background = pixels[0];
    let drawn = pixels.iter().filter(|p| **p != background).count();
    let colours: std::collections::HashSet<&[u8]> = pixels.iter().copied().collect();
    assert!(
        drawn > pixels.len() / 100 && colours.len() > 16,
        "{}: {drawn} of {} pixels drawn, {} colours",
        path.display(),
        pixels.len(),
        colours.len()
    );
}

const RUN_FIGURES: [&str; 5] = [
    "approach.png",
    "error_vs_range.png",
    "estimate.png",
    "estimate_error.png",
    "deck_motion.png",
];

/// `deckland report` on a `sim` directory: every figure drawn, report.md embeds each with the
/// summary table; bad input fails with the file and the reason.
#[test]
fn report_renders_a_single_run() {
    let d = tmp("report-run");
    let run = d.join("run");
    let o = deckland(&[
        "sim",
        "--scenario",
        "paper-moving",
        "--runner",
        "lockstep",
        "--camera",
        "geometric",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let out = d.join("report");
    let md = report_with_figures(&run, &out, &RUN_FIGURES);
    for row in [
        "outcome",
        "vertical speed at contact",
        "miss, cm",
        "RMS position",
    ] {
        assert!(md.contains(row), "report.md lacks `{row}`:\n{md}");
    }
    // The default output directory is DIR/report.
    let o = deckland(&["report", run.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(run.join("report/report.md").exists());

    // A column missing, a bad number, a truncated row, not a run at all.
    let csv = std::fs::read_to_string(run.join("timeseries.csv")).unwrap();
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    let bad = |name: &str, lines: &[String]| {
        let b = d.join(name);
        std::fs::create_dir_all(&b).unwrap();
        std::fs::copy(run.join("summary.json"), b.join("summary.json")).unwrap();
        std::fs::write(b.join("timeseries.csv"), lines.join("\n")).unwrap();
        let o = deckland(&["report", b.to_str().unwrap()]);
        assert!(!o.status.success(), "{}", text(&o));
        assert!(!text(&o).contains("panicked"), "{}", text(&o));
        (text(&o), b.join("timeseries.csv").display().to_string())
    };
    let mut no_col = lines.clone();
    no_col[0] = no_col[0].replacen("truth_z", "truth_zz", 1);
    let (e, f) = bad("no-col", &no_col);
    assert!(e.contains(&f) && e.contains("no column `truth_z`"), "{e}");
    let mut nan = lines.clone();
    let mut fields: Vec<&str> = lines[5].split(',').collect();
    fields[2] = "oops";
    nan[5] = fields.join(",");
    let (e, f) = bad("bad-number", &nan);
    assert!(
        e.contains(&f) && e.contains("line 6") && e.contains("`truth_x`: `oops`"),
        "{e}"
    );
    lines[7].truncate(20);
    let (e, f) = bad("short", &lines);
    assert!(
        e.contains(&f) && e.contains("line 8") && e.contains("fields"),
        "{e}"
    );
    let o = deckland(&["report", d.join("no-such-dir").to_str().unwrap()]);
    assert!(
        !o.status.success() && text(&o).contains("no such directory"),
        "{}",
        text(&o)
    );
    let o = deckland(&["report", d.to_str().unwrap()]);
    assert!(
        !o.status.success() && text(&o).contains("neither a run directory"),
        "{}",
        text(&o)
    );
}

/// `campaign --series` writes each run's thinned series; `deckland report` on the campaign draws
/// one line per run, the touchdowns and a representative run, also after a merge of shards.
/// Without `--series` the report is the table and the touchdown figure, and says why.
#[test]
fn report_renders_a_campaign() {
    let d = tmp("report-campaign");
    let fly = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "campaign",
            "--scenario",
            "paper-moving",
            "--runner",
            "lockstep",
            "--runs",
            "6",
            "--seed",
            "5",
            "--jobs",
            "2",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = deckland(&args);
        assert!(o.status.success(), "{}", text(&o));
    };
    let c = d.join("campaign");
    fly(&c, &["--series"]);
    let v: serde_json::Value = json(&c.join("campaign.json"));
    assert_eq!(v["series"], true);
    for i in 0..6 {
        let f = c.join(format!("series/run-{i:06}.csv"));
        let csv = std::fs::read_to_string(&f).unwrap();
        let mut lines = csv.lines();
        let header = lines.next().unwrap();
        assert_eq!(header.split(',').count(), 2 + 36 + 9 + 5 + 6, "{header}");
        let t: Vec<f64> = lines
            .map(|l| l.split(',').next().unwrap().parse().unwrap())
            .collect();
        // Thinned to 10 Hz (the last row is contact).
        assert!(t.len() > 20, "{} rows", t.len());
        for w in t[..t.len() - 1].windows(2) {
            assert!((w[1] - w[0] - 0.1).abs() < 0.011, "{:?}", w);
        }
    }
    let out = d.join("report");
    let figures: Vec<&str> = RUN_FIGURES
        .iter()
        .copied()
        .chain(["touchdown.png"])
        .collect();
    let md = report_with_figures(&c, &out, &figures);
    assert!(md.contains("| 6 | 6 |") || md.contains("| 6 |"), "{md}");
    assert!(md.contains("median RMS position error"), "{md}");

    // Shards with series merge into a campaign the report reads.
    for i in 1..=2 {
        fly(
            &d.join(format!("s{i}")),
            &["--series", "--shard", &format!("{i}/2")],
        );
    }
    let merged = d.join("merged");
    let o = deckland(&[
        "campaign",
        "merge",
        d.join("s1").to_str().unwrap(),
        d.join("s2").to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    for i in 0..6 {
        let name = format!("series/run-{i:06}.csv");
        assert_eq!(
            std::fs::read(merged.join(&name)).unwrap(),
            std::fs::read(c.join(&name)).unwrap(),
            "{name}"
        );
    }
    let o = deckland(&["report", merged.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    // A series file gone: the report names it.
    std::fs::remove_file(merged.join("series/run-000003.csv")).unwrap();
    let o = deckland(&["report", merged.to_str().unwrap()]);
    assert!(!o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("run-000003.csv"), "{}", text(&o));

    // Without --series: the table and the touchdowns, and the reason for the rest.
    let plain = d.join("plain");
    fly(&plain, &[]);
    assert!(!plain.join("series").exists());
    let o = deckland(&["report", plain.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("--series"), "{}", text(&o));
    assert_figure(&plain.join("report/touchdown.png"), (800, 500));
    assert!(!plain.join("report/approach.png").exists());
    // Shards with and without series do not merge.
    let o = deckland(&[
        "campaign",
        "merge",
        d.join("s1").to_str().unwrap(),
        plain.to_str().unwrap(),
        "--out",
        d.join("bad").to_str().unwrap(),
    ]);
    assert!(!o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("recorded with --series"), "{}", text(&o));
}

/// Why: the commit decision rests on the deck-motion forecast, and a user judging it for their
/// sea needs its error against the horizon measured against the truth, not a self-reported σ.
/// What: `deckland forecast` on two sea states writes forecast.json with a score per sea,
/// channel and horizon; `deckland report` draws it. Claim: a short-horizon heave forecast beats
/// assuming no motion, the error grows from 1 s to 4 s, and a scenario without a predictor is
/// refused by name.
#[test]
fn forecast_check_scores_the_predictor_and_report_draws_it() {
    let d = tmp("forecast");
    let o = deckland(&[
        "forecast",
        "--hs",
        "0.95,1.9",
        "--tp-from-hs",
        "--seeds",
        "2",
        "--horizons",
        "1,4",
        "--duration",
        "200",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let j = json(&d.join("forecast.json"));
    let seas = j["seas"].as_array().unwrap();
    assert_eq!(seas.len(), 2);
    for sea in seas {
        let tp = sea["tp"].as_f64().unwrap();
        let hs = sea["hs"].as_f64().unwrap();
        assert!((tp - 5.0 * hs.sqrt()).abs() < 1e-9, "Tp {tp} for Hs {hs}");
        let heave = &sea["scores"]["sums"][0];
        let rms = |k: usize, key: &str| {
            let n = heave[k]["n"].as_f64().unwrap();
            assert!(n > 100.0, "{n} forecasts");
            (heave[k][key].as_f64().unwrap() / n).sqrt()
        };
        let (e1, e4) = (rms(0, "err2"), rms(1, "err2"));
        assert!(e1 < 0.8 * rms(0, "still2"), "Hs {hs}: 1 s error {e1:.3} m");
        assert!(e4 > e1, "Hs {hs}: error 1 s {e1:.3} m, 4 s {e4:.3} m");
    }
    let md = report_with_figures(&d, &d.join("report"), &["forecast_error.png"]);
    assert!(md.contains("| 1.9 | 6.9 | heave |"), "{md}");

    let o = deckland(&[
        "forecast",
        "--scenario",
        "full-scale-ss4",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("full-scale-ss4") && e.contains("[phases.commit]"),
        "{e}"
    );
}

/// Why: a symmetric light layout gives the same image from two poses (no estimator can tell
/// them apart), and a user drawing their own deck should hear it before flying. What:
/// `check-config` on a square layout names the rotation; on the paper's layout it is silent.
#[test]
fn check_config_warns_of_a_symmetric_layout() {
    let d = tmp("symmetric");
    let f = d.join("square.toml");
    std::fs::write(
        &f,
        "base = \"paper-moving\"\nname = \"square\"\nmarkers = [[0.1, 0.1, 0.0], [-0.1, 0.1, 0.0], \
         [-0.1, -0.1, 0.0], [0.1, -0.1, 0.0]]\n",
    )
    .unwrap();
    let o = deckland(&["check-config", f.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("warning: markers: the light layout is symmetric under a rotation of"),
        "{out}"
    );
    let o = deckland(&["check-config", "paper-moving"]);
    assert!(
        !String::from_utf8_lossy(&o.stdout).contains("warning"),
        "{}",
        text(&o)
    );
}

/// Runs `ci/vision_accuracy.py` (frames drawn there, independently of deckland's renderer,
/// with LEDs of known centres) on `deckland detect` and OpenCV's SimpleBlobDetector.
fn vision_accuracy(name: &str, args: &[&str]) -> serde_json::Value {
    let out = tmp(name);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../ci/vision_accuracy.py");
    let r = Command::new(venv_python())
        .arg(script)
        .arg(env!("CARGO_BIN_EXE_deckland"))
        .arg(&out)
        .args(args)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", text(&r));
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&r.stdout).trim()).unwrap();
    println!("{v}");
    v
}

/// Why: the bearings are only as good as the centroids, and a noise speck taken for a light is
/// clutter the association must fight. What: on 20 clean frames (noise 2 DN) of four LEDs drawn
/// independently, `deckland detect` finds every LED within 0.05 px (the windowed centroid;
/// SimpleBlobDetector is printed beside it) and nothing else; on 20 noisy frames (background 20,
/// noise 5 DN: the threshold 40 is 4σ, about 11 specks a frame cross it) it takes none of the
/// specks for a light (`min_snr`) and still finds every LED within 0.15 px.
#[test]
fn detect_centroids_independent_leds_within_five_hundredths_of_a_pixel_and_ignores_specks() {
    let clean = vision_accuracy("accuracy-clean", &["--noise", "2", "--frames", "20"]);
    let d = &clean["deckland"];
    assert_eq!(d["missed"], 0, "{d}");
    assert_eq!(d["false_lights"], 0, "{d}");
    assert!(d["worst_error_px"].as_f64().unwrap() <= 0.05, "{d}");
    let noisy = vision_accuracy(
        "accuracy-noisy",
        &["--noise", "5", "--background", "20", "--frames", "20"],
    );
    let d = &noisy["deckland"];
    assert_eq!(d["missed"], 0, "{d}");
    assert_eq!(d["false_lights"], 0, "{d}");
    assert!(d["worst_error_px"].as_f64().unwrap() <= 0.15, "{d}");
}

/// Why (issue 16, item 4): a `sim` that failed to write its flight log had already written a
/// `summary.json` reading `landed`, which a script (or `report`) takes for a good run. What: with
/// `flight.mcap` taken by a directory, `sim` exits non-zero, leaves no `summary.json` (not even
/// one from an earlier run in the directory) and no partial file; the same directory, freed,
/// then takes a whole run.
#[test]
fn a_failed_sim_leaves_no_summary_that_says_it_landed() {
    let out = tmp("sim-fails");
    let args = [
        "sim",
        "--runner",
        "lockstep",
        "--camera",
        "geometric",
        "--scenario",
        "paper-stationary",
        "--out",
        out.to_str().unwrap(),
    ];
    let o = deckland(&args);
    assert!(o.status.success(), "{}", text(&o));
    assert!(out.join("summary.json").exists());
    std::fs::remove_file(out.join("flight.mcap")).unwrap();
    std::fs::create_dir(out.join("flight.mcap")).unwrap();
    let o = deckland(&args);
    assert!(!o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("flight.mcap"), "{}", text(&o));
    let left: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!left.iter().any(|f| f == "summary.json"), "{left:?}");
    assert!(!left.iter().any(|f| f.ends_with(".partial")), "{left:?}");
    std::fs::remove_dir(out.join("flight.mcap")).unwrap();
    let o = deckland(&args);
    assert!(o.status.success(), "{}", text(&o));
    for f in ["summary.json", "timeseries.csv", "flight.mcap"] {
        assert!(out.join(f).is_file(), "{f}");
    }
}

/// Why (issue 16, items 6, 7, 13): `campaign --runs 10¹²` aborted the process allocating 216 TB,
/// `--runs 0` and `--first` at the top of u64 exited 0 with "0.0 % safe", and `--jobs 100000`
/// spent 82 s starting threads for 2 runs. What: each is refused at once with a message that
/// names the option and what to do instead.
#[test]
fn campaign_refuses_what_it_cannot_fly() {
    let out = tmp("campaign-refuses");
    let o_dir = out.to_str().unwrap();
    for (args, says) in [
        (vec!["--runs", "1000000000000"], "--shard"),
        (vec!["--runs", "0"], "--runs 0"),
        (
            vec!["--first", "18446744073709551615", "--runs", "2"],
            "overflow",
        ),
        (
            vec!["--seed", "18446744073709551615", "--runs", "2"],
            "overflow",
        ),
        (vec!["--jobs", "100000", "--runs", "2"], "--jobs 100000"),
        (vec!["--jobs", "0", "--runs", "2"], "--jobs 0"),
    ] {
        let started = std::time::Instant::now();
        let mut all = vec!["campaign", "--runner", "lockstep", "--out", o_dir];
        all.extend(args.iter().copied());
        let o = deckland(&all);
        assert!(!o.status.success(), "{args:?}: {}", text(&o));
        assert!(text(&o).contains(says), "{args:?}: {}", text(&o));
        assert!(!out.join("campaign.json").exists(), "{args:?}");
        println!(
            "{args:?}: refused in {:.2} s",
            started.elapsed().as_secs_f64()
        );
    }
}

/// Why (issue 16, items 6, 12, 13): `fly --camera /nonexistent.avi` (or `/dev/video9`) panicked
/// twice inside actix before its error; `fly` took `udpout:…:0` and `--duration nan`, and
/// `sitl --hover-thrust nan`. What: each exits non-zero with one clean error naming the option,
/// and nothing panics.
#[test]
fn fly_and_sitl_refuse_bad_options_cleanly() {
    let d = tmp("fly-refuses");
    let text_file = d.join("not-a-video.txt");
    std::fs::write(&text_file, "hello\n").unwrap();
    let log = d.join("f.mcap");
    let log = log.to_str().unwrap();
    let gcs = "udpin:127.0.0.1:0";
    for (args, says) in [
        (
            vec![
                "fly",
                "--camera",
                "/nonexistent.avi",
                "--gcs",
                gcs,
                "--log",
                log,
            ],
            "no such file",
        ),
        (
            vec!["fly", "--camera", "/dev/video9", "--gcs", gcs, "--log", log],
            "/dev/video9",
        ),
        (
            vec![
                "fly",
                "--camera",
                text_file.to_str().unwrap(),
                "--gcs",
                gcs,
                "--log",
                log,
            ],
            "could not open",
        ),
        (
            vec![
                "fly",
                "--autopilot",
                "udpout:127.0.0.1:0",
                "--gcs",
                gcs,
                "--log",
                log,
            ],
            "not 0",
        ),
        (
            vec!["fly", "--duration", "nan", "--gcs", gcs, "--log", log],
            "--duration",
        ),
        (vec!["sitl", "--hover-thrust", "nan"], "--hover-thrust"),
    ] {
        let o = deckland(&args);
        assert!(!o.status.success(), "{args:?}: {}", text(&o));
        assert!(text(&o).contains(says), "{args:?}: {}", text(&o));
        assert!(!text(&o).contains("panicked"), "{args:?}: {}", text(&o));
    }
}

/// Why (issue 16, items 6 and 11): check-config said "ok" to scenarios that `sim` then refused,
/// mis-flew or never finished: a physics step of 0 or 10⁻⁹ s, a negative duration, an IMU faster
/// than the physics, no time-series rows, a start below the deck, a wind of 10³⁰⁸ m/s, two
/// markers in one place, a negative start spread or miss criterion, a lens coefficient of 10¹⁰,
/// a watchdog ticking every 10⁻¹² s; and fault plans that hang for 10⁶ s. What: each is refused,
/// the error naming the file and the key.
#[test]
fn check_config_refuses_what_sim_would_refuse_or_mis_fly() {
    let d = tmp("check-config-refuses");
    let cases = [
        ("[sim]\nphysics_dt = 0.0\n", "sim.physics_dt"),
        ("[sim]\nphysics_dt = 1e-9\n", "sim.physics_dt"),
        ("[sim]\nduration = -1.0\n", "sim.duration"),
        ("[imu]\nrate_hz = 5000.0\n", "imu.rate_hz"),
        ("[sim]\nrecord_rate_hz = 0.0\n", "sim.record_rate_hz"),
        ("[start]\nposition = [0.0, 0.0, 0.5]\n", "start.position"),
        ("[wind]\nmean = [1e308, 0.0, 0.0]\n", "wind.mean"),
        (
            "markers = [[-0.128, 0.0, 0.0], [-0.128, 0.0, 0.0], [0.0, 0.102, 0.0], [0.0, -0.102, 0.0]]\n",
            "markers",
        ),
        (
            "[start]\nposition_sigma = [-1.0, 0.0, 0.0]\n",
            "start.position_sigma",
        ),
        ("[criteria]\nmax_miss = -0.1\n", "criteria.max_miss"),
        (
            "[camera.intrinsics]\ndistortion = [1e10, 0.0, 0.0, 0.0, 0.0]\n",
            "camera.intrinsics.distortion",
        ),
        (
            "[supervision]\nwatchdog_period_s = 1e-12\n",
            "watchdog_period_s",
        ),
    ];
    for (k, (body, key)) in cases.iter().enumerate() {
        let f = d.join(format!("bad-{k}.toml"));
        // `markers` is a top-level key: it must come before any table.
        std::fs::write(&f, format!("base = \"paper-moving\"\n{body}")).unwrap();
        let o = deckland(&["check-config", f.to_str().unwrap()]);
        assert!(!o.status.success(), "{body}: {}", text(&o));
        assert!(
            text(&o).contains(key) && text(&o).contains(&format!("bad-{k}.toml")),
            "{body}: {}",
            text(&o)
        );
    }
    for (plan, says) in [
        (
            "[[faults]]\nat = 6.0\ntarget = \"control\"\nkind = \"hang\"\nduration = 1e6\n",
            "duration",
        ),
        (
            "[[faults]]\nat = 6.0\ntarget = \"control\"\nkind = \"slow\"\nduration = 1.0\nper_message_s = 1e9\n",
            "per_message_s",
        ),
    ] {
        let f = d.join("plan.toml");
        std::fs::write(&f, plan).unwrap();
        let o = deckland(&[
            "sim",
            "--runner",
            "actors",
            "--camera",
            "geometric",
            "--faults",
            f.to_str().unwrap(),
            "--out",
            d.join("out").to_str().unwrap(),
        ]);
        assert!(!o.status.success(), "{plan}: {}", text(&o));
        assert!(text(&o).contains(says), "{plan}: {}", text(&o));
    }
}

/// Why (issue 16, item 5): `replay` took any damage for a cut log: a flipped bit inside a chunk
/// gave a mismatch at some tick, and a chunk's length set to 2⁶² read as a cut after which 1148
/// ticks were never checked, exit 0. What: a flipped bit is a corrupt chunk, named with its
/// offset (its CRC fails); a length longer than any record is corruption, named; a file that
/// merely stops is still a cut log, replayed up to its last whole chunk.
#[test]
fn replay_names_a_corrupt_chunk_and_tells_it_from_a_cut_log() {
    let out = tmp("replay-corrupt");
    let o = deckland(&[
        "sim",
        "--runner",
        "lockstep",
        "--camera",
        "geometric",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let bytes = std::fs::read(out.join("flight.mcap")).unwrap();
    // The chunk records (opcode 6) of the data section.
    let mut chunks = Vec::new();
    let mut at = 8;
    while at + 9 <= bytes.len() && bytes[at] != 0x02 {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if bytes[at] == 0x06 {
            chunks.push(at);
        }
        at += 9 + len;
    }
    assert!(chunks.len() >= 3, "{chunks:?}");
    let c = chunks[2];
    let replay = |name: &str, b: &[u8]| {
        let p = out.join(name);
        std::fs::write(&p, b).unwrap();
        deckland(&["replay", p.to_str().unwrap()])
    };
    let mut flipped = bytes.clone();
    flipped[c + 9 + 44 + 500] ^= 0x10;
    let o = replay("flipped.mcap", &flipped);
    assert!(!o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains(&format!("chunk 2 at byte {c} is corrupt")),
        "{}",
        text(&o)
    );
    let mut long = bytes.clone();
    long[c + 1..c + 9].copy_from_slice(&(1u64 << 62).to_le_bytes());
    let o = replay("long.mcap", &long);
    assert!(!o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains(&format!("at byte {c}")) && text(&o).contains("corrupt"),
        "{}",
        text(&o)
    );
    let o = replay("cut.mcap", &bytes[..c + 5000]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("past the cut"), "{}", text(&o));
}
