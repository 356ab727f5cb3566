//! The estimator on bad input, over a long run, and the determinism of the lockstep runner.

mod common;
use common::*;
use deckland_models::flight::types::{Detection, Frame, ImuSample};
use deckland_models::world::runner::{Lockstep, RunOptions, run, true_relative_state};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};

fn opts(seed: u64) -> RunOptions {
    RunOptions {
        seed,
        record: false,
        keep_commands: false,
    }
}

fn assert_finite_estimate(ls: &Lockstep) {
    let e = ls.core.estimator.estimate().expect("estimate");
    assert!(e.x.iter().all(|v| v.is_finite()) && e.p.iter().all(|v| v.is_finite()));
    assert!(e.p.cholesky().is_some(), "covariance positive definite");
}

/// A NaN IMU sample, a frame with no markers, a frame with 20 spurious lights and out-of-order
/// timestamps, mid-approach: each is rejected and counted, nothing panics, the estimate stays
/// finite and close to the truth, and the landing still completes safely.
#[test]
fn bad_input_is_rejected_and_counted_and_the_landing_completes() {
    let sc = scenario("paper-moving");
    let mut ls = Lockstep::new(&sc, opts(7)).unwrap();
    ls.advance(6.0);
    assert_finite_estimate(&ls);
    let last = *ls.core.estimator.last_imu().expect("imu");
    let before = *ls.core.estimator.stats();

    // NaN IMU sample.
    let mut nan = last;
    nan.t += 0.001;
    nan.specific_force.x = f64::NAN;
    assert!(ls.core.on_imu(&nan).is_err());
    // Spike beyond the sensor range.
    let mut spike = last;
    spike.t += 0.001;
    spike.gyro.z = 1e4;
    assert!(ls.core.on_imu(&spike).is_err());
    // Out-of-order IMU timestamp.
    let old = ImuSample {
        t: last.t - 0.5,
        ..last
    };
    assert!(ls.core.on_imu(&old).is_err());
    let s = *ls.core.estimator.stats();
    assert_eq!(s.imu_rejected_nonfinite, before.imu_rejected_nonfinite + 1);
    assert_eq!(s.imu_rejected_range, before.imu_rejected_range + 1);
    assert_eq!(s.imu_rejected_order, before.imu_rejected_order + 1);
    assert_finite_estimate(&ls);

    // A frame with no markers.
    let t_c = last.t - 0.002;
    ls.core.on_frame(&Frame {
        t_capture: t_c,
        seq: 90_000,
        detections: Default::default(),
    });
    assert_eq!(
        ls.core.estimator.stats().frames_without_match,
        before.frames_without_match + 1
    );

    // The true lights of this instant plus 20 spurious ones, shuffled in among them.
    let vs = *ls.world.vehicle.state();
    let deck = ls.world.deck_state(ls.time());
    let truth = true_relative_state(&vs, &deck);
    let mount = *ls.core.estimator.mount();
    let markers: Vec<Vector3<f64>> = ls.core.estimator.markers().to_vec();
    let mut dets = Vec::new();
    for b in &markers {
        let z = deckland_models::flight::deck_model::predict_marker(
            &truth,
            &last.gyro,
            b,
            &mount.s_c,
            &mount.r_ch,
        );
        dets.push(Detection {
            azimuth: z[0],
            depression: z[1],
            rate: None,
        });
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for _ in 0..20 {
        dets.push(Detection {
            azimuth: rng.random_range(-0.9..0.9),
            depression: rng.random_range(-0.7..0.7),
            rate: None,
        });
    }
    let mut frame = Frame {
        t_capture: last.t - 0.001,
        seq: 90_001,
        detections: Default::default(),
    };
    frame.detections.extend(dets);
    let before_spurious = *ls.core.estimator.stats();
    ls.core.on_frame(&frame);
    let s = *ls.core.estimator.stats();
    assert_eq!(
        s.frames_fused,
        before_spurious.frames_fused + 1,
        "the frame is fused"
    );
    let associated = s.detections_associated - before_spurious.detections_associated;
    let rejected = s.detections_unassociated - before_spurious.detections_unassociated;
    assert!((3..=4).contains(&associated), "associated {associated}");
    assert!(
        rejected >= 20,
        "spurious lights rejected and counted: {rejected}"
    );
    assert_finite_estimate(&ls);
    // A non-finite detection and a frame captured before the last fused one.
    let mut bad = Frame {
        t_capture: last.t - 0.0005,
        seq: 90_002,
        detections: Default::default(),
    };
    bad.detections.push(Detection {
        azimuth: f64::NAN,
        depression: 0.0,
        rate: None,
    });
    ls.core.on_frame(&bad);
    ls.core.on_frame(&Frame {
        t_capture: last.t - 0.2,
        seq: 90_003,
        detections: Default::default(),
    });
    let s2 = *ls.core.estimator.stats();
    assert_eq!(s2.detections_nonfinite, s.detections_nonfinite + 1);
    assert!(s2.frames_rejected_order > s.frames_rejected_order);
    let e = ls.core.estimator.estimate().unwrap();
    assert!(
        (e.r() - truth.fixed_rows::<3>(0)).norm() < 0.05,
        "estimate still near the truth"
    );

    let summary = ls.run().summary;
    println!("{}", describe(&summary));
    assert!(
        summary.safe,
        "landing after bad input: {:?}",
        summary.outcome
    );
}

/// Spurious lights in every frame (a few per frame on average) during a whole flight: the gate
/// rejects them and the landing is safe.
#[test]
fn landing_with_spurious_lights_in_every_frame() {
    let mut sc = scenario("paper-moving");
    sc.camera.spurious_per_frame = 2.0;
    let runs = fly_seeds(&sc, 1..=8u64);
    for s in &runs {
        println!(
            "{} unassociated={}",
            describe(s),
            s.estimator.detections_unassociated
        );
        assert!(s.safe, "seed {}", s.seed);
        assert!(s.estimator.detections_unassociated > 0);
    }
}

/// Ten minutes of tracking a moving deck while hovering: the covariance stays symmetric positive
/// definite and finite at every IMU step, with no Cholesky repair needed.
#[test]
fn covariance_stays_symmetric_positive_definite_over_ten_minutes() {
    let mut sc = scenario("paper-moving");
    sc.sim.duration = 600.0;
    sc.sim.autonomy_at = f64::INFINITY;
    let mut ls = Lockstep::new(&sc, opts(11)).unwrap();
    let mut checked = 0u64;
    let mut last_t = f64::NEG_INFINITY;
    while ls.step() {
        if let Some(e) = ls.core.estimator.estimate()
            && e.t > last_t
        {
            last_t = e.t;
            assert!(e.p.iter().all(|v| v.is_finite()), "finite at {}", e.t);
            assert!(
                (e.p - e.p.transpose()).norm() <= 1e-12 * e.p.norm(),
                "symmetric at {}",
                e.t
            );
            assert!(e.p.cholesky().is_some(), "positive definite at {}", e.t);
            checked += 1;
        }
    }
    assert!(ls.time() > 599.0, "ran ten minutes: {}", ls.time());
    assert!(checked > 110_000, "checked {checked} estimates");
    let u = ls.core.estimator.ukf_stats();
    println!(
        "ukf stats over ten minutes: {u:?}; estimator: {:?}",
        ls.core.estimator.stats()
    );
    assert_eq!(u.covariance_repairs, 0);
    assert_eq!(ls.core.estimator.stats().resets, 0);
}

/// Determinism: the same scenario and seed give the same commands, float for float.
#[test]
fn same_seed_same_commands() {
    let sc = scenario("paper-moving");
    let o = RunOptions {
        seed: 5,
        record: true,
        keep_commands: true,
    };
    let a = run(&sc, o).unwrap();
    let b = run(&sc, o).unwrap();
    assert!(!a.commands.is_empty());
    assert_eq!(a.commands, b.commands);
    assert_eq!(a.series.len(), b.series.len());
    let c = run(&sc, RunOptions { seed: 6, ..o }).unwrap();
    assert_ne!(a.commands, c.commands, "a different seed flies differently");
}
