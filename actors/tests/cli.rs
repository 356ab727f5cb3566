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
