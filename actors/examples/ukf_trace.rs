//! Writes a trace of the deck UKF for the filterpy comparison of `ci/bench_ukf.py`:
//! `cargo run --release -p deckland --example ukf_trace -- OUT.json [STEPS]`.
//!
//! The filter is the estimator's: `Ukf<15>` (the paper's 12 states with the inertial relative
//! velocity `v` for `ṙ`, and the accelerometer bias; `deck_model`) with the paper-moving scenario's sigma-point
//! parameters, process noise densities, bearing and bearing-rate noise, deck lights and camera
//! mount, the [`ROTATION_FIRST`] factor order and the structured RK4 step of the deck model,
//! driven at 200 Hz by synthetic IMU inputs, with an update of the 4 lights' bearings and
//! bearing rates (16 rows) every 7th step (about the 30 fps camera). The truth is the same model
//! integrated with a sampled deck acceleration; the measurements are its bearings plus noise.
//! The JSON holds the parameters, the initial estimate, and for each step its inputs, the
//! measurement (or null) and the Rust filter's state and covariance after it, so that another
//! implementation can run on exactly the same inputs.

use deckland::config::load_scenario;
use deckland_flight::camera::Mount;
use deckland_flight::deck_model::{
    FilterMatrix, FilterVector, NF, NW, NoiseVector, ProcessInput, ROTATION_FIRST, StructuredStep,
    predict_markers, rk4_step,
};
use deckland_flight::estimator::MZ;
use deckland_flight::frames::{G0, euler_to_r};
use deckland_flight::ukf::Ukf;
use nalgebra::{Matrix3, SVector, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};

const DT: f64 = 0.005;
const UPDATE_EVERY: usize = 7;
const ANGLES: [bool; NF] = [
    false, false, false, true, true, true, false, false, false, false, false, false, false, false,
    false,
];

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller.
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The vehicle attitude `r_ih` and the IMU inputs at time `t` of a gently manoeuvring vehicle.
fn inputs(t: f64) -> (ProcessInput, Matrix3<f64>) {
    let omega = Vector3::new(
        0.10 * (1.3 * t).sin(),
        0.08 * (0.9 * t).cos(),
        0.05 * (0.5 * t).sin(),
    );
    let r_ih = euler_to_r(0.05 * (0.7 * t).sin(), 0.04 * (0.6 * t).cos(), 0.2 * t);
    let r_hi = r_ih.transpose();
    let g_body = r_hi * Vector3::new(0.0, 0.0, G0);
    let a_body = Vector3::new(0.2 * t.sin(), 0.1 * t.cos(), 0.1 * (2.0 * t).sin());
    let u = ProcessInput {
        f: a_body - g_body,
        omega,
        g_body,
    };
    (u, r_hi)
}

fn input_json(u: &ProcessInput) -> Value {
    json!({
        "f": u.f.as_slice(),
        "omega": u.omega.as_slice(),
        "g_body": u.g_body.as_slice(),
    })
}

/// Row-major elements of a matrix.
fn rows<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Vec<f64> {
    m.transpose().as_slice().to_vec()
}

fn main() {
    let mut args = std::env::args().skip(1);
    let out = args.next().expect("usage: ukf_trace OUT.json [STEPS]");
    let steps: usize = args.next().map_or(420, |s| s.parse().expect("STEPS"));
    let sc = load_scenario("paper-moving").expect("built-in scenario");
    let cfg = &sc.estimator;
    let mount = Mount::from(&sc.camera.mount);
    let markers: Vec<Vector3<f64>> = sc.markers.iter().map(|m| Vector3::from(*m)).collect();
    let m = 4 * markers.len();
    assert!(m <= MZ);
    let q_density = [
        cfg.q_trans[0],
        cfg.q_trans[1],
        cfg.q_trans[2],
        cfg.q_rot[0],
        cfg.q_rot[1],
        cfg.q_rot[2],
    ];
    // White noise of density q held over dt has variance q/dt (the estimator's noise_variance).
    let q = SVector::<f64, NW>::from_iterator(q_density.iter().map(|v| v / DT));
    let mut r = SVector::<f64, MZ>::zeros();
    for i in 0..m {
        r[i] = if i % 4 < 2 {
            cfg.sigma_bearing.powi(2)
        } else {
            cfg.sigma_bearing_rate.powi(2)
        };
    }

    let mut rng = ChaCha8Rng::seed_from_u64(7);
    // The truth's accelerometer bias is a state like the others (constant: no walk here).
    let mut truth = FilterVector::from_column_slice(&[
        0.3, -0.2, 1.2, 0.03, -0.02, 0.1, 0.05, -0.03, 0.02, 0.01, -0.02, 0.005, 0.04, -0.03, 0.05,
    ]);
    let x0 = truth
        + FilterVector::from_column_slice(&[
            0.04, -0.03, 0.05, 0.02, -0.015, 0.03, -0.1, 0.08, 0.05, 0.01, -0.01, 0.02, -0.04,
            0.03, -0.05,
        ]);
    let sig0 = [
        0.05, 0.05, 0.05, 0.03, 0.03, 0.05, 0.3, 0.3, 0.3, 0.03, 0.03, 0.03, 0.05, 0.05, 0.05,
    ];
    let p0 = FilterMatrix::from_diagonal(&FilterVector::from_iterator(sig0.iter().map(|s| s * s)));
    let mut f = Ukf::new(x0, p0, cfg.ukf, ANGLES).with_factor_order(ROTATION_FIRST);

    let mut trace = Vec::with_capacity(steps);
    for k in 0..steps {
        let t0 = k as f64 * DT;
        let (u0, r_hi) = inputs(t0);
        let (u1, _) = inputs(t0 + DT);
        let w_true = NoiseVector::from_iterator((0..NW).map(|j| q[j].sqrt() * gauss(&mut rng)));
        truth = rk4_step(&truth, &u0, &u1, &r_hi, &w_true, DT);
        let mut step = StructuredStep::new(&u0, &u1, &r_hi, DT);
        f.predict(&q, |x, w| {
            step.step(x, &NoiseVector::from_column_slice(w.as_slice()))
        })
        .expect("predict");
        let z = if (k + 1) % UPDATE_EVERY == 0 {
            let mut z = SVector::<f64, MZ>::zeros();
            predict_markers(
                &truth,
                &u1.omega,
                &markers,
                &mount.s_c,
                &mount.r_ch,
                z.as_mut_slice(),
            );
            for i in 0..m {
                z[i] += r[i].sqrt() * gauss(&mut rng);
            }
            let inn = f
                .predict_measurement(m, |x, out: &mut SVector<f64, MZ>| {
                    predict_markers(
                        x,
                        &u1.omega,
                        &markers,
                        &mount.s_c,
                        &mount.r_ch,
                        out.as_mut_slice(),
                    )
                })
                .expect("measurement prediction");
            f.correct(&inn, &z, &r).expect("correct");
            Some(z.as_slice()[..m].to_vec())
        } else {
            None
        };
        trace.push(json!({
            "dt": DT,
            "u0": input_json(&u0),
            "u1": input_json(&u1),
            "r_hi": rows(&r_hi),
            "z": z,
            "x": f.x.as_slice(),
            "p": rows(&f.p),
            "truth": truth.as_slice(),
        }));
    }
    let doc = json!({
        "scenario": sc.name,
        "ukf": { "alpha": cfg.ukf.alpha, "beta": cfg.ukf.beta, "kappa": cfg.ukf.kappa },
        "q_density": q_density,
        "sigma_bearing": cfg.sigma_bearing,
        "sigma_bearing_rate": cfg.sigma_bearing_rate,
        "markers": sc.markers,
        "s_c": mount.s_c.as_slice(),
        "r_ch": rows(&mount.r_ch),
        "factor_order": ROTATION_FIRST,
        "angles": ANGLES,
        "x0": x0.as_slice(),
        "p0": rows(&p0),
        "steps": trace,
        "stats": {
            "predictions": f.stats.predictions,
            "updates": f.stats.updates,
            "cholesky_failures": f.stats.cholesky_failures,
        },
    });
    std::fs::write(&out, serde_json::to_string(&doc).expect("json")).expect("write trace");
    eprintln!(
        "ukf_trace: {steps} steps, {} updates, written to {out}",
        f.stats.updates
    );
}
