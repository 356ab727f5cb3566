//! The packaged FMU in fmpy (the ci/ venv): validation, two instances, call order, a forced
//! panic, the state calls and reset (tests/py/fmu_checks.py).

use std::path::PathBuf;
use std::process::Command;

use deckland_models::flight::FlightConfig;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Packs the FMI 2.0 FMU from the cdylib cargo built beside this test (`target/release`), once
/// for all the tests of this process.
fn package(cfg: &FlightConfig) -> PathBuf {
    static FMU: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    FMU.get_or_init(|| package_once(cfg, false)).clone()
}

/// The FMI 3.0 artifact of the same library.
fn package3(cfg: &FlightConfig) -> PathBuf {
    static FMU: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    FMU.get_or_init(|| package_once(cfg, true)).clone()
}

fn package_once(cfg: &FlightConfig, fmi3: bool) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let release = exe.parent().unwrap().parent().unwrap();
    let so = release.join("libdeckland_fmu.so");
    assert!(
        so.exists(),
        "{} missing: `cargo build --release -p deckland-fmu` first (ci/test does)",
        so.display()
    );
    let (platform, xml) = if fmi3 {
        (
            "x86_64-linux",
            deckland_fmu::xml::model_description_fmi3(cfg),
        )
    } else {
        ("linux64", deckland_fmu::xml::model_description(cfg))
    };
    let stage = std::env::temp_dir().join(format!(
        "deckland-fmu-stage-{platform}-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&stage);
    std::fs::create_dir_all(stage.join("binaries").join(platform)).unwrap();
    std::fs::create_dir_all(stage.join("resources")).unwrap();
    std::fs::copy(
        &so,
        stage.join("binaries").join(platform).join("deckland.so"),
    )
    .unwrap();
    std::fs::write(
        stage.join("resources/flight.toml"),
        toml::to_string(cfg).unwrap(),
    )
    .unwrap();
    std::fs::write(stage.join("modelDescription.xml"), xml).unwrap();
    let fmu = stage.with_extension("fmu");
    let py = "import os,sys,zipfile\nstage,out=sys.argv[1],sys.argv[2]\nwith zipfile.ZipFile(out,'w') as z:\n  for r,_,fs in os.walk(stage):\n    for f in fs:\n      p=os.path.join(r,f); z.write(p, os.path.relpath(p, stage))\n";
    let ok = Command::new("python3")
        .args(["-c", py])
        .arg(&stage)
        .arg(&fmu)
        .status()
        .unwrap();
    assert!(ok.success());
    fmu
}

fn flight_config() -> FlightConfig {
    // The FMU's own default: the resources file ci/fmu writes comes from the same loader;
    // here any valid configuration does, the paper layout's.
    let text = include_str!("../../config/paper-base.toml");
    let t: toml::Table = text.parse().unwrap();
    let mut f = toml::Table::new();
    f.insert("vehicle_mass".into(), t["vehicle"]["mass"].clone());
    f.insert("markers".into(), t["markers"].clone());
    f.insert("mount".into(), t["camera"]["mount"].clone());
    for k in ["estimator", "guidance", "control", "phases"] {
        f.insert(k.into(), t[k].clone());
    }
    toml::Value::Table(f)
        .try_into()
        .expect("flight configuration")
}

#[test]
fn fmpy_validates_and_drives_the_fmu() {
    let fmu = package(&flight_config());
    let python = repo().join(".venv/bin/python");
    assert!(
        python.exists(),
        "run ci/deps (the README's test command does)"
    );
    let o = Command::new(python)
        .arg(repo().join("tests/py/fmu_checks.py"))
        .arg(&fmu)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success(),
        "fmpy checks failed:\n{stdout}\n{stderr}"
    );
    let v: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    println!("{v}");
    assert_eq!(
        v["validate"],
        serde_json::json!([]),
        "fmpy validate problems"
    );
    assert_eq!(v["out_of_order"], "error");
    assert_eq!(v["mass"], serde_json::json!([1.5, 2.0]));
    assert_eq!(v["state_calls_ok"], true);
    assert_eq!(v["reset_ok"], true);
    assert_eq!(v["panic"], "error");
    assert_eq!(v["alive_after_panic"], true);
}

/// `fmpy validate` and `fmutool -input X.fmu -check` (fmu-manipulation-toolbox, an
/// independent checker) find no problem in either artifact.
#[test]
fn fmutool_and_fmpy_find_no_problem_in_either_artifact() {
    let cfg = flight_config();
    let tool = repo().join(".venv/bin/fmutool");
    assert!(
        tool.exists(),
        "run ci/deps (the README's test command does)"
    );
    for (fmu, version) in [(package(&cfg), "2.0"), (package3(&cfg), "3.0")] {
        let o = Command::new(&tool)
            .arg("-input")
            .arg(&fmu)
            .arg("-check")
            .output()
            .unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(o.status.success(), "{text}");
        assert!(
            text.contains(&format!("compliant with FMI-{version}")),
            "{text}"
        );
        assert!(text.contains("No semantic error"), "{text}");
        let o = Command::new(repo().join(".venv/bin/fmpy"))
            .arg("validate")
            .arg(&fmu)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "fmpy validate {version}: {}",
            String::from_utf8_lossy(&o.stdout)
        );
    }
}

/// The FMI 3.0 artifact in fmpy (FMU3Slave): the same co-simulated landing, safe, and the same
/// touchdown as the FMI 2.0 artifact to the last digit.
#[test]
fn fmi3_artifact_lands_the_same_in_fmpy() {
    let cfg = flight_config();
    let python = repo().join(".venv/bin/python");
    let run = |fmu: PathBuf| -> serde_json::Value {
        let o = Command::new(&python)
            .arg(repo().join("tests/py/fmu_cosim.py"))
            .arg(&fmu)
            .arg("1")
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(
            o.status.success(),
            "{stdout}\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        serde_json::from_str(stdout.lines().last().unwrap()).unwrap()
    };
    let (v2, v3) = (run(package(&cfg)), run(package3(&cfg)));
    println!("FMI 3.0: {v3}");
    assert_eq!(v3["safe"], true, "{v3}");
    assert_eq!(v2, v3);
}

/// A co-simulation in fmpy with the ship's motion and the vehicle (with IMU and camera) written
/// in Python (tests/py/fmu_cosim.py), not deckland's world: the FMU lands the vehicle safely on
/// the moving deck, for several seeds.
#[test]
fn fmpy_cosimulation_with_python_ship_and_vehicle_lands_safe() {
    let fmu = package(&flight_config());
    let python = repo().join(".venv/bin/python");
    for seed in 1..=3 {
        let o = Command::new(&python)
            .arg(repo().join("tests/py/fmu_cosim.py"))
            .arg(&fmu)
            .arg(seed.to_string())
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(
            o.status.success(),
            "{stdout}\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        let v: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
        println!("seed {seed}: {v}");
        assert_eq!(v["outcome"], "landed", "seed {seed}: {v}");
        assert_eq!(v["safe"], true, "seed {seed}: {v}");
    }
}
