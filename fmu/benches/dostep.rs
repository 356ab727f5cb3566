//! `fmi2DoStep` time (plain harness): a 5 ms step with one IMU sample and one frame of 4
//! markers, hovering 1.2 m over the deck with a converged estimate, called natively through the
//! FMU's C entry points. `DECKLAND_BENCH_PYTHON` (ci/bench sets the ci/ venv) and
//! `DECKLAND_BENCH_FMU` (a packaged deckland.fmu, from ci/fmu) add the same loop from fmpy.

use std::ffi::CString;
use std::time::Instant;

use deckland_flight::FlightConfig;
use deckland_fmu::fmi2::*;
use deckland_fmu::vars::Table;

const STEPS: usize = 4000;

fn flight_config() -> FlightConfig {
    let t: toml::Table = include_str!("../../config/paper-base.toml")
        .parse()
        .unwrap();
    let mut f = toml::Table::new();
    f.insert("vehicle_mass".into(), t["vehicle"]["mass"].clone());
    f.insert("markers".into(), t["markers"].clone());
    f.insert("mount".into(), t["camera"]["mount"].clone());
    for k in ["estimator", "guidance", "control", "phases"] {
        f.insert(k.into(), t[k].clone());
    }
    toml::Value::Table(f).try_into().unwrap()
}

/// Bearings of the markers from 1.2 m above the deck origin, level.
fn bearings(cfg: &FlightConfig) -> Vec<(f64, f64)> {
    cfg.markers
        .iter()
        .map(|b| {
            let p = [
                b[0] - cfg.mount.position[0],
                b[1] - cfg.mount.position[1],
                1.2 + b[2] - cfg.mount.position[2],
            ];
            let (sx, sy, sz) = (p[2], p[1], -p[0]);
            ((sy / sx).atan(), (sz / sx).atan())
        })
        .collect()
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)]
}

fn main() {
    let cfg = flight_config();
    let dir = std::env::temp_dir().join(format!("deckland-fmu-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("flight.toml"), toml::to_string(&cfg).unwrap()).unwrap();
    let t = Table::new(&cfg);
    let loc = CString::new(format!("file://{}", dir.display())).unwrap();
    let guid = CString::new(deckland_fmu::kind::FLIGHT_GUID).unwrap();
    // SAFETY: the standard's arguments.
    let c = unsafe {
        fmi2Instantiate(
            c"bench".as_ptr(),
            1,
            guid.as_ptr(),
            loc.as_ptr(),
            std::ptr::null(),
            0,
            0,
        )
    };
    assert!(!c.is_null());
    fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0);
    fmi2EnterInitializationMode(c);
    assert_eq!(fmi2ExitInitializationMode(c), 0);
    let b = bearings(&cfg);
    let set_r = |n: &str, v: f64| {
        let r = t.vr(n);
        // SAFETY: one-element arrays.
        unsafe { fmi2SetReal(c, &r, 1, &v) };
    };
    let set_b = |n: &str, v: bool| {
        let r = t.vr(n);
        let v = v as i32;
        // SAFETY: one-element arrays.
        unsafe { fmi2SetBoolean(c, &r, 1, &v) };
    };
    set_r("imu.specific_force.z", -9.80665);
    for (i, (az, dep)) in b.iter().enumerate() {
        set_r(&format!("det{i}.azimuth"), *az);
        set_r(&format!("det{i}.depression"), *dep);
        set_b(&format!("det{i}.valid"), true);
        set_b(&format!("det{i}.rate_valid"), true);
    }
    let counter_vr = t.vr("frame.counter");
    let tc_vr = t.vr("frame.t_capture");
    let mut times = Vec::with_capacity(STEPS);
    for k in 0..STEPS + 400 {
        let time = k as f64 * 0.005;
        let n = k as i32 + 1;
        let t0 = Instant::now();
        // SAFETY: one-element arrays.
        unsafe {
            fmi2SetInteger(c, &counter_vr, 1, &n);
            fmi2SetReal(c, &tc_vr, 1, &time);
        }
        assert_eq!(fmi2DoStep(c, time, 0.005, 1), 0);
        if k >= 400 {
            times.push(t0.elapsed().as_secs_f64());
        }
    }
    let valid = t.vr("estimate.valid");
    let mut v = 0;
    // SAFETY: one-element arrays.
    unsafe { fmi2GetBoolean(c, &valid, 1, &mut v) };
    assert_eq!(v, 1, "the estimate converged");
    println!(
        "fmu: fmi2DoStep (5 ms, one IMU sample, one frame of 4 markers), native: p50 {:.1} µs, p90 {:.1} µs (target ≤ 20 µs)",
        pct(&mut times, 0.5) * 1e6,
        pct(&mut times, 0.9) * 1e6
    );
    fmi2Terminate(c);
    // SAFETY: ours, freed once.
    unsafe { fmi2FreeInstance(c) };

    let (Some(py), Some(fmu)) = (
        std::env::var_os("DECKLAND_BENCH_PYTHON"),
        std::env::var_os("DECKLAND_BENCH_FMU"),
    ) else {
        println!("(set DECKLAND_BENCH_PYTHON and DECKLAND_BENCH_FMU for the same loop from fmpy)");
        return;
    };
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../ci/bench_fmu.py");
    let o = std::process::Command::new(py)
        .arg(script)
        .arg(fmu)
        .output()
        .unwrap();
    print!("{}", String::from_utf8_lossy(&o.stdout));
    if !o.status.success() {
        eprintln!("{}", String::from_utf8_lossy(&o.stderr));
        std::process::exit(1);
    }
}
