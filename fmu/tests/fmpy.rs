//! The packaged FMU in fmpy (the ci/ venv): validation, two instances, call order, a forced
//! panic, the state calls and reset (tests/py/fmu_checks.py).

mod common;

use std::path::PathBuf;
use std::process::Command;
use std::sync::{Mutex, OnceLock};

use common::scenario;
use deckland_fmu::kind::FmuKind;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Runs `tests/py/SCRIPT` in the ci/ venv with `args`; the JSON of its last stdout line.
fn py_json(script: &str, args: &[&std::ffi::OsStr]) -> serde_json::Value {
    let python = repo().join(".venv/bin/python");
    assert!(
        python.exists(),
        "run ci/deps (the README's test command does)"
    );
    let o = Command::new(python)
        .arg(repo().join("tests/py").join(script))
        .args(args)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{script} failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_str(stdout.lines().last().unwrap()).unwrap()
}

/// The package of `kind` (FMI 3.0 if `fmi3`), staged by `deckland_fmu::package` from the
/// cdylib cargo built beside this test (`target/release`) and zipped, once per process.
fn package(kind: FmuKind, fmi3: bool) -> PathBuf {
    type Packaged = Vec<((FmuKind, bool), PathBuf)>;
    static FMUS: OnceLock<Mutex<Packaged>> = OnceLock::new();
    let mut done = FMUS.get_or_init(Default::default).lock().unwrap();
    if let Some((_, p)) = done.iter().find(|(k, _)| *k == (kind, fmi3)) {
        return p.clone();
    }
    let p = package_once(kind, fmi3);
    done.push(((kind, fmi3), p.clone()));
    p
}

fn package_once(kind: FmuKind, fmi3: bool) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let release = exe.parent().unwrap().parent().unwrap();
    let so = release.join("libdeckland_fmu.so");
    assert!(
        so.exists(),
        "{} missing: `cargo build --release -p deckland-fmu` first (ci/test does)",
        so.display()
    );
    let work = std::env::temp_dir().join(format!("deckland-fmu-{}", std::process::id()));
    std::fs::create_dir_all(&work).unwrap();
    let name = deckland_fmu::package::file_name(kind, fmi3);
    let sc = scenario();
    let resource = work.join(format!("{name}.{}", kind.resource_file()));
    let text = match kind {
        FmuKind::Flight => toml::to_string(&sc.flight_config()).unwrap(),
        _ => toml::to_string(&sc).unwrap(),
    };
    std::fs::write(&resource, text).unwrap();
    let stage = work.join(format!("stage-{name}"));
    deckland_fmu::package::stage(kind, fmi3, &resource, &so, None, &stage).unwrap();
    let fmu = work.join(&name);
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

#[test]
fn fmpy_validates_and_drives_the_fmu() {
    let fmu = package(FmuKind::Flight, false);
    let v = py_json("fmu_checks.py", &[fmu.as_os_str()]);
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
/// independent checker) find no problem in any artifact: flight, ship and vehicle, FMI 2.0 and
/// 3.0.
#[test]
fn fmutool_and_fmpy_find_no_problem_in_any_artifact() {
    let tool = repo().join(".venv/bin/fmutool");
    assert!(
        tool.exists(),
        "run ci/deps (the README's test command does)"
    );
    let all = FmuKind::ALL
        .into_iter()
        .flat_map(|k| [(package(k, false), "2.0"), (package(k, true), "3.0")]);
    for (fmu, version) in all {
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
        assert!(o.status.success(), "{}: {text}", fmu.display());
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
    let run = |fmu: PathBuf| py_json("fmu_cosim.py", &[fmu.as_os_str(), "1".as_ref()]);
    let (v2, v3) = (
        run(package(FmuKind::Flight, false)),
        run(package(FmuKind::Flight, true)),
    );
    println!("FMI 3.0: {v3}");
    assert_eq!(v3["safe"], true, "{v3}");
    assert_eq!(v2, v3);
}

/// A co-simulation in fmpy with the ship's motion and the vehicle (with IMU and camera) written
/// in Python (tests/py/fmu_cosim.py), not deckland's world: the FMU lands the vehicle safely on
/// the moving deck, for several seeds.
#[test]
fn fmpy_cosimulation_with_python_ship_and_vehicle_lands_safe() {
    let fmu = package(FmuKind::Flight, false);
    for seed in 1..=3 {
        let v = py_json(
            "fmu_cosim.py",
            &[fmu.as_os_str(), seed.to_string().as_ref()],
        );
        println!("seed {seed}: {v}");
        assert_eq!(v["outcome"], "landed", "seed {seed}: {v}");
        assert_eq!(v["safe"], true, "seed {seed}: {v}");
    }
}

/// Why: a vehicle written independently, whose attitude follows the command through a
/// first-order lag (τ = 0.08 s) with no rate loop, so that the body rate steps when the command
/// steps, once made the loop diverge within 30 ms of autonomy on. What: the same co-simulation on
/// that vehicle lands safely for 10 seeds.
#[test]
fn fmpy_cosimulation_on_an_attitude_lag_vehicle_lands_safe() {
    let fmu = package(FmuKind::Flight, false);
    for seed in 1..=10 {
        let v = py_json(
            "fmu_cosim.py",
            &[
                fmu.as_os_str(),
                seed.to_string().as_ref(),
                "attitude-lag".as_ref(),
            ],
        );
        println!("seed {seed}: {v}");
        assert_eq!(v["outcome"], "landed", "seed {seed}: {v}");
        assert_eq!(v["safe"], true, "seed {seed}: {v}");
    }
}

/// The all-FMU chain: ship FMU → vehicle FMU → deckland FMU, wired by name in `fmucontainer`
/// (fmu-manipulation-toolbox's own C importer) and simulated in fmpy (tests/py/fmu_chain.py):
/// every run lands, safe, and the flight core ends landed, for three ship phases and seeds, with
/// the touchdown of the same models stepped natively the same way.
#[test]
fn all_fmu_chain_in_fmucontainer_lands() {
    let dir = std::env::temp_dir().join(format!("deckland-chain-{}", std::process::id()));
    let (ship, vehicle, flight) = (
        package(FmuKind::Ship, false),
        package(FmuKind::Vehicle, false),
        package(FmuKind::Flight, false),
    );
    let v = py_json(
        "fmu_chain.py",
        &[
            dir.as_os_str(),
            ship.as_os_str(),
            vehicle.as_os_str(),
            flight.as_os_str(),
        ],
    );
    println!("{v}");
    // 18 deck + 10 IMU/attitude + 2 (capture time, rate interval) + 32 + 1 + 16 detection
    // ports + autonomy + landed + 2 barometer (altitude, counter) + 5 command ports.
    assert_eq!(v["links"], 88, "ports the container linked by name");
    for r in v["runs"].as_array().unwrap() {
        assert_eq!(r["outcome"], "landed", "{r}");
        assert_eq!(r["safe"], true, "{r}");
        assert_eq!(r["final_phase"], 4, "the flight core ends landed: {r}");
        assert!(
            r["approach_rms_position_error"].as_f64().unwrap() < 0.05,
            "{r}"
        );
        let native = common::jacobi_chain(
            r["seed"].as_i64().unwrap() as i32,
            r["time_offset"].as_f64().unwrap(),
            25.0,
        );
        for (key, x) in [
            ("touchdown_t", native.touchdown_t),
            ("vertical_speed", native.vertical_speed),
            ("horizontal_speed", native.horizontal_speed),
            ("miss", native.miss),
        ] {
            let c = r[key].as_f64().unwrap();
            assert!((c - x).abs() <= 1e-9, "{key}: container {c}, native {x}");
        }
    }
}

/// The world FMUs' FMI 3.0 artifacts in fmpy give the FMI 2.0 ones' outputs exactly
/// (tests/py/fmu_world3.py): the ship's deck, and the vehicle holding over it with its IMU,
/// camera and truth.
#[test]
fn world_fmi3_artifacts_equal_their_fmi2_ones_in_fmpy() {
    let fmus = [
        package(FmuKind::Ship, false),
        package(FmuKind::Ship, true),
        package(FmuKind::Vehicle, false),
        package(FmuKind::Vehicle, true),
    ];
    let v = py_json("fmu_world3.py", &fmus.each_ref().map(|p| p.as_os_str()));
    println!("{v}");
    for m in ["ship", "vehicle"] {
        assert_eq!(v[m]["samples"], 1001, "{v}");
        assert_eq!(v[m]["max_diff"], 0.0, "{v}");
        assert_eq!(v[m]["moved"], true, "{v}");
    }
}
