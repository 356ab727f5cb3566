//! Flight-core benchmarks: UKF predict for one IMU step, UKF update with 4 markers (bearings and
//! rates), one full FlightCore tick, the lockstep runner's real-time factor on paper-moving clean
//! and with 10 spurious lights a frame (issue 15: within 2× of clean), and the pose search at its
//! budget's bound (`MAX_INIT_DETECTIONS` detections, four of them lights: the worst per-frame
//! association work).

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use deckland::config::load_scenario;
use deckland_flight::deck_model::{
    FilterMatrix, FilterVector, NF, NW, NoiseVector, ProcessInput, ROTATION_FIRST, StructuredStep,
    predict_markers,
};
use deckland_flight::estimator::MZ;
use deckland_flight::frames::G0;
use deckland_flight::ukf::{Innovation, Ukf, UkfParams};
use deckland_world::runner::{Lockstep, RunOptions};
use nalgebra::{Matrix3, SVector, Vector3};

/// A filter state (the estimator's 15: the paper's 12 with the inertial relative velocity, and
/// the accelerometer bias) and its covariance.
fn state() -> (FilterVector, FilterMatrix) {
    let mut x = FilterVector::zeros();
    x[0] = 0.3;
    x[1] = -0.2;
    x[2] = 1.2;
    x[5] = 0.4;
    let p = FilterMatrix::from_diagonal(&SVector::<f64, NF>::from_column_slice(&[
        1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-3, 1e-3, 1e-3, 2.5e-3, 2.5e-3,
        2.5e-3,
    ]));
    (x, p)
}

const ANGLES: [bool; NF] = [
    false, false, false, true, true, true, false, false, false, false, false, false, false, false,
    false,
];

fn bench_ukf(c: &mut Criterion) {
    let (x, p) = state();
    let u = ProcessInput {
        f: Vector3::new(0.1, -0.05, -G0),
        omega: Vector3::new(0.02, -0.01, 0.03),
        g_body: Vector3::new(0.0, 0.0, G0),
    };
    let q = SVector::<f64, NW>::from_element(0.01 / 0.005);
    let r_hi = Matrix3::identity();
    // The estimator's time update: the structured RK4 step, rotation-first factor order.
    c.bench_function("ukf_predict_one_imu_step", |b| {
        b.iter(|| {
            let mut f =
                Ukf::new(x, p, UkfParams::default(), ANGLES).with_factor_order(ROTATION_FIRST);
            let mut step = StructuredStep::new(&u, &u, &r_hi, 0.005);
            f.predict(&q, |x, w| {
                step.step(x, &NoiseVector::from_column_slice(w.as_slice()))
            })
            .unwrap();
            black_box(f.x)
        })
    });
    let markers = [
        Vector3::new(-0.128, 0.0, 0.0),
        Vector3::new(0.052, 0.0, 0.0),
        Vector3::new(0.0, 0.102, 0.0),
        Vector3::new(0.0, -0.102, 0.0),
    ];
    let s_c = Vector3::new(0.0, 0.0, 0.05);
    let r_ch = deckland_flight::frames::down_looking_r_ch(&Vector3::zeros());
    let mut z = SVector::<f64, MZ>::zeros();
    predict_markers(&x, &u.omega, &markers, &s_c, &r_ch, z.as_mut_slice());
    z.add_scalar_mut(1e-3);
    let mut r = SVector::<f64, MZ>::zeros();
    for i in 0..16 {
        r[i] = if i % 4 < 2 { 4e-6 } else { 6e-3 };
    }
    c.bench_function("ukf_update_4_markers_bearings_and_rates", |b| {
        b.iter(|| {
            let mut f =
                Ukf::new(x, p, UkfParams::default(), ANGLES).with_factor_order(ROTATION_FIRST);
            let inn: Innovation<NF, MZ> = f
                .predict_measurement(16, |x, out: &mut SVector<f64, MZ>| {
                    predict_markers(x, &u.omega, &markers, &s_c, &r_ch, out.as_mut_slice())
                })
                .unwrap();
            black_box(f.correct(&inn, &z, &r).unwrap())
        })
    });
}

fn bench_core(c: &mut Criterion) {
    let sc = load_scenario("paper-moving").expect("built-in scenario");
    // Fly 6 s (tracking, approach under way), then time ticks from that state.
    let mut ls = Lockstep::new(
        &sc,
        RunOptions {
            seed: 1,
            record: false,
            keep_commands: false,
        },
    )
    .unwrap();
    ls.advance(6.0);
    let core = ls.core.clone();
    let t = ls.time();
    // The clone is made, and dropped, outside the timed routine.
    c.bench_function("flightcore_tick", |b| {
        b.iter_batched_ref(
            || core.clone(),
            |core| black_box(core.tick(t).command),
            criterion::BatchSize::SmallInput,
        )
    });
    // A whole FlightCore step as the runners make it: one IMU sample (time update) and the tick.
    let mut next = *core.estimator.last_imu().expect("imu");
    next.t += 0.005;
    c.bench_function("flightcore_imu_sample_and_tick", |b| {
        b.iter_batched_ref(
            || core.clone(),
            |core| {
                core.on_imu(&next).unwrap();
                black_box(core.tick(next.t).command)
            },
            criterion::BatchSize::SmallInput,
        )
    });
    let mut g = c.benchmark_group("runner");
    g.sample_size(10);
    // One whole flight, seed 1.
    let fly = |sc: &deckland_world::scenario::Scenario| {
        let opts = RunOptions {
            seed: 1,
            record: false,
            keep_commands: false,
        };
        let res = deckland_world::runner::run(sc, opts).unwrap();
        black_box(res.summary.sim_time)
    };
    g.bench_function("lockstep_paper_moving_full_run", |b| b.iter(|| fly(&sc)));
    let mut cluttered = sc.clone();
    cluttered.camera.spurious_per_frame = 10.0;
    cluttered.camera.dropout_prob = 0.2;
    g.bench_function("lockstep_paper_moving_10_spurious_full_run", |b| {
        b.iter(|| fly(&cluttered))
    });
    g.finish();
}

fn bench_pose(c: &mut Criterion) {
    use deckland_flight::camera::{Mount, MountConfig};
    use deckland_flight::deck_model::predict_marker;
    use deckland_flight::frames::euler_to_r;
    use deckland_flight::pose::{MAX_INIT_DETECTIONS, PoseProblem, solve};
    let mount = Mount::from(&MountConfig {
        position: [0.0, 0.0, 0.05],
        tilt_deg: [0.0; 3],
    });
    // The paper's layout (Table 3).
    let markers = [
        Vector3::new(-0.128, 0.0, 0.0),
        Vector3::new(0.052, 0.0, 0.0),
        Vector3::new(0.0, 0.102, 0.0),
        Vector3::new(0.0, -0.102, 0.0),
    ];
    let (x, _) = state();
    let r_ih = euler_to_r(0.02, -0.01, 0.4);
    let mut bearings: Vec<(f64, f64)> = markers
        .iter()
        .map(|b| {
            let z = predict_marker(&x, &Vector3::zeros(), b, &mount.s_c, &mount.r_ch);
            (z[0], z[1])
        })
        .collect();
    // Clutter spread over the view, deterministic.
    let mut k = 0u64;
    while bearings.len() < MAX_INIT_DETECTIONS {
        k += 1;
        let u = ((k * 2654435761) % 1000) as f64 / 1000.0 - 0.5;
        let v = ((k * 40503 + 17) % 1000) as f64 / 1000.0 - 0.5;
        bearings.push((0.8 * u, 0.6 * v));
    }
    let prob = PoseProblem {
        markers: &markers,
        layout_markers: &[],
        bearings: &bearings,
        mount: &mount,
        r_ih: &r_ih,
        sigma_bearing: 0.0017,
        sigma_tilt_prior: 5f64.to_radians(),
        miss_cost: 16.0,
    };
    assert!(solve(&prob, 4).is_ok(), "the bench's frame solves");
    c.bench_function("pose_solve_4_lights_8_clutter", |b| {
        b.iter(|| black_box(solve(&prob, 4).map(|s| s.matched)))
    });
}

criterion_group!(benches, bench_ukf, bench_core, bench_pose);
criterion_main!(benches);
