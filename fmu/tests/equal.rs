//! Through the FMU's own C entry points, driven with the inputs the lockstep runner gave its
//! flight core (IMU samples, the frames its vision step produced, the operator), the FMU's
//! commands equal the native ones.

use std::ffi::{CString, c_void};

use deckland_flight::types::{CommandMode, OperatorCommand};
use deckland_fmu::fmi2::*;
use deckland_fmu::vars::Table;
use deckland_world::runner::{Lockstep, RunOptions};
use deckland_world::scenario::Scenario;

fn scenario() -> Scenario {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/paper-base.toml"
    ))
    .unwrap();
    let mut base: toml::Table = text.parse().unwrap();
    let moving: toml::Table = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/scenarios/paper-moving.toml"
    ))
    .unwrap()
    .parse()
    .unwrap();
    for (k, v) in moving {
        if k == "base" {
            continue;
        }
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(m)) => {
                for (kk, vv) in m {
                    b.insert(kk, vv);
                }
            }
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
    base.remove("supervision");
    toml::Value::Table(base)
        .try_into()
        .expect("paper-moving scenario")
}

/// One recorded call on the FMU.
#[derive(Clone, Copy, Debug)]
enum Op {
    Real(u32, f64),
    Bool(u32, i32),
    Int(u32, i32),
    Step(f64, f64),
    Outputs,
}

impl Op {
    fn apply(&self, c: *mut c_void) {
        // SAFETY: one-element arrays on a live instance.
        let s = unsafe {
            match *self {
                Op::Real(r, v) => fmi2SetReal(c, &r, 1, &v),
                Op::Bool(r, v) => fmi2SetBoolean(c, &r, 1, &v),
                Op::Int(r, v) => fmi2SetInteger(c, &r, 1, &v),
                Op::Step(t, h) => fmi2DoStep(c, t, h, 1),
                Op::Outputs => 0,
            }
        };
        assert_eq!(s, 0, "{self:?}");
    }
}

/// The FMU's commands equal the lockstep runner's, and its state rolls back exactly.
#[test]
fn fmu_commands_equal_the_lockstep_runner() {
    let sc = scenario();
    let dir = std::env::temp_dir().join(format!("deckland-fmu-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("flight.toml"),
        toml::to_string(&sc.flight_config()).unwrap(),
    )
    .unwrap();
    let t = Table::new(&sc.flight_config());
    let vr = |n: &str| t.vr(n);

    let loc = CString::new(format!("file://{}", dir.display())).unwrap();
    let guid = CString::new(deckland_fmu::kind::FLIGHT_GUID).unwrap();
    let name = CString::new("eq").unwrap();
    // SAFETY: the standard's arguments; no callbacks.
    let c = unsafe {
        fmi2Instantiate(
            name.as_ptr(),
            1,
            guid.as_ptr(),
            loc.as_ptr(),
            std::ptr::null(),
            0,
            0,
        )
    };
    assert!(!c.is_null());
    assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), 0);
    assert_eq!(fmi2EnterInitializationMode(c), 0);
    assert_eq!(fmi2ExitInitializationMode(c), 0);

    let opts = RunOptions {
        seed: 3,
        record: false,
        keep_commands: false,
    };
    let mut ls = Lockstep::new(&sc, opts).unwrap();
    let (mut counter, mut autonomy) = (0i32, false);
    let mut pending_frames = Vec::new();
    let mut pending_op: Option<OperatorCommand> = None;
    let mut replay_log: Option<Vec<Op>> = None;
    let (mut compared, mut worst) = (0, 0.0f64);
    // Mid-approach, the FMU state is saved, and the inputs and outputs of the next 200 steps
    // recorded; at the end the state is restored, the inputs replayed, and the outputs must
    // repeat exactly.
    let mut snapshot: *mut c_void = std::ptr::null_mut();
    let mut recording: Option<Vec<Op>> = None;
    let mut recorded_out: Vec<[f64; 4]> = Vec::new();
    while let Some(start) = ls.sim.begin_step() {
        let mut command = None;
        if let Some(imu) = &start.imu {
            // The FMU's step: frames and operator since the last tick, then this sample.
            if compared == 1200 {
                // SAFETY: a writable state pointer.
                assert_eq!(unsafe { fmi2GetFMUstate(c, &mut snapshot) }, 0);
                recording = Some(Vec::new());
            }
            let rec = std::cell::RefCell::new(recording.take());
            let set_r = |n: &str, v: f64| {
                let op = Op::Real(vr(n), v);
                op.apply(c);
                if let Some(r) = rec.borrow_mut().as_mut() {
                    r.push(op);
                }
            };
            let set_b = |n: &str, v: bool| {
                let op = Op::Bool(vr(n), v as i32);
                op.apply(c);
                if let Some(r) = rec.borrow_mut().as_mut() {
                    r.push(op);
                }
            };
            // One frame per step at most here: the lockstep delivers 30 Hz frames between
            // 200 Hz ticks.
            assert!(pending_frames.len() <= 1);
            if let Some(f) = pending_frames.pop() {
                let f: deckland_flight::types::Frame = f;
                counter += 1;
                set_r("frame.t_capture", f.t_capture);
                set_r("frame.rate_interval", f.rate_interval.unwrap_or(0.0));
                for i in 0..8 {
                    let d = f.detections.get(i);
                    set_b(&format!("det{i}.valid"), d.is_some());
                    set_b(
                        &format!("det{i}.rate_valid"),
                        d.is_some_and(|d| d.rate.is_some()),
                    );
                    if let Some(d) = d {
                        set_r(&format!("det{i}.azimuth"), d.azimuth);
                        set_r(&format!("det{i}.depression"), d.depression);
                        let r = d.rate.unwrap_or([0.0; 2]);
                        set_r(&format!("det{i}.azimuth_rate"), r[0]);
                        set_r(&format!("det{i}.depression_rate"), r[1]);
                    }
                }
                let op = Op::Int(vr("frame.counter"), counter);
                op.apply(c);
                if let Some(r) = rec.borrow_mut().as_mut() {
                    r.push(op);
                }
            }
            if let Some(op) = pending_op.take() {
                autonomy = op == OperatorCommand::EnableAutonomy;
                set_b("autonomy.enable", autonomy);
            }
            for (i, a) in ["x", "y", "z"].iter().enumerate() {
                set_r(&format!("imu.specific_force.{a}"), imu.specific_force[i]);
                set_r(&format!("imu.gyro.{a}"), imu.gyro[i]);
            }
            let q = imu.attitude.quaternion();
            for (n, v) in [("qw", q.w), ("qx", q.i), ("qy", q.j), ("qz", q.k)] {
                set_r(&format!("attitude.{n}"), v);
            }
            let step = Op::Step(start.t, ls.sim.physics_dt() * 5.0);
            step.apply(c);
            let mut rec = rec.into_inner();
            if let Some(r) = rec.as_mut() {
                r.push(step);
            }

            // The native step, as the lockstep runner does it.
            let _ = ls.core.on_imu(imu);
            let tick = ls.core.tick(start.t);
            let refs: Vec<u32> = ["thrust", "roll", "pitch", "yaw"]
                .iter()
                .map(|n| vr(&format!("command.{n}")))
                .collect();
            let mut out = [0.0; 4];
            // SAFETY: four-element arrays.
            assert_eq!(
                unsafe { fmi2GetReal(c, refs.as_ptr(), 4, out.as_mut_ptr()) },
                0
            );
            let native = [
                tick.command.thrust,
                tick.command.roll,
                tick.command.pitch,
                tick.command.yaw,
            ];
            for (a, b) in out.iter().zip(native) {
                let d = (a - b).abs();
                assert!(d <= 1e-9, "t={}: FMU {out:?} vs native {native:?}", start.t);
                worst = worst.max(d);
            }
            let mode = [vr("command.mode")];
            let mut m = 0;
            // SAFETY: one-element arrays.
            assert_eq!(unsafe { fmi2GetInteger(c, mode.as_ptr(), 1, &mut m) }, 0);
            let want = match tick.command.mode {
                CommandMode::Hold => 0,
                CommandMode::Attitude => 1,
                CommandMode::Idle => 2,
            };
            assert_eq!(m, want);
            if let Some(r) = rec.as_mut() {
                r.push(Op::Outputs);
                recorded_out.push(out);
                if recorded_out.len() == 200 {
                    replay_log = rec.take();
                }
            }
            recording = rec;
            compared += 1;
            command = Some(tick.command);
        }
        let d = ls.sim.end_step(command.as_ref());
        for f in &d.frames {
            if let Some(frame) = ls.vision.process(f) {
                ls.core.on_frame(&frame);
                pending_frames.push(frame);
            }
        }
        if let Some(op) = d.operator {
            ls.core.on_operator(op);
            pending_op = Some(op);
        }
    }
    let _ = autonomy;
    // Roll back and replay.
    let log = replay_log.expect("recorded 200 steps mid-flight");
    // SAFETY: the snapshot from fmi2GetFMUstate.
    assert_eq!(unsafe { fmi2SetFMUstate(c, snapshot) }, 0);
    let mut k = 0;
    for op in &log {
        if let Op::Outputs = op {
            let refs: Vec<u32> = ["thrust", "roll", "pitch", "yaw"]
                .iter()
                .map(|n| vr(&format!("command.{n}")))
                .collect();
            let mut out = [0.0; 4];
            // SAFETY: four-element arrays.
            assert_eq!(
                unsafe { fmi2GetReal(c, refs.as_ptr(), 4, out.as_mut_ptr()) },
                0
            );
            assert_eq!(out, recorded_out[k], "replayed step {k} differs");
            k += 1;
        } else {
            op.apply(c);
        }
    }
    assert_eq!(k, 200);
    assert!(
        recorded_out.iter().any(|o| o[0] > 0.0),
        "the recorded stretch flew (thrust > 0)"
    );
    // SAFETY: the snapshot, freed once.
    assert_eq!(unsafe { fmi2FreeFMUstate(c, &mut snapshot) }, 0);
    println!(
        "{compared} steps compared, largest difference {worst:e}; {:?}",
        ls.sim.ended()
    );
    assert!(compared > 1000);
    fmi2Terminate(c);
    // SAFETY: ours, freed once.
    unsafe { fmi2FreeInstance(c) };
}
