"""The deck UKF in Python on filterpy, as the peer of the Rust filter (models/flight/src/ukf.rs).

Usage:
  bench_ukf.py check TRACE.json   runs filterpy on the inputs of a Rust trace (written by
                                  `cargo run --release -p deckland --example ukf_trace -- TRACE.json`)
                                  and compares the estimates with the Rust filter's, step by step.
  bench_ukf.py time               times one predict (one 200 Hz IMU step) and one update (4 lights,
                                  bearings and bearing rates: 16 rows) in filterpy, from the state of
                                  the Rust Criterion benches ukf_predict_one_imu_step and
                                  ukf_update_4_markers_bearings_and_rates (actors/benches/flight.rs).
Both print one JSON object on stdout.

The model is the Rust one, written again with numpy:
* the filter state x_f = [r, Θ, v, ω_d, b_a] (15): v = r_hi·(v_d − v_h) (the inertial relative
  velocity in helicopter axes, where the paper's state has ṙ) and b_a the accelerometer bias
  (the accelerometer reads f + b_a); noise w = [a_d (NED), α_d (deck axes)] (6), of variance
  q/dt (no bias walk: the trace adds none);
* the inputs are ProcessInput's f (specific force as measured), ω (gyro) and g_body = r_hi·g;
* the dynamics are ṙ = v − ω×r, v̇ = −ω×v + r_hi·a_d − (f − b_a) − g_body,
  Θ̇ = E(Θ)·(ω_d − r_hdᵀ·ω), ω̇_d = α_d, ḃ_a = 0;
* the process model is the structured RK4 step of models/flight/src/deck_model.rs
  (`TranslationStep::rk4` for y = [r, v, b_a], 9-D, affine in y and a_d: ẏ = A(u)·y + b(u) + G·a_d
  with A = [[−[ω]×, I, 0], [0, −[ω]×, I], [0, 0, 0]], b = [0, −f − g_body, 0], G = [0; r_hi; 0];
  `rotation_rk4` for Θ, ω_d), the same arithmetic as `rk4_step`;
* the measurement is `predict_markers`: with b_h = r_hd·b, p = r + b_h, s = r_ch·(p − s_c),
  ṡ = r_ch·(v − ω×p + (r_hd·ω_d)×b_h), per light [azimuth, depression, azimuth rate,
  depression rate] with f = 1;
* alpha, beta, kappa (MerweScaledSigmaPoints), the noise and the lights come from the trace (the
  Rust side reads them from the paper-moving scenario); `check` also reads them from the TOML.

Two filters, both filterpy's UnscentedKalmanFilter and MerweScaledSigmaPoints:
* "filterpy" (stock use): 15-D sigma points (31), the noise additive, Q = G·diag(q/dt)·Gᵀ with
  G = ∂f/∂w by central differences at the mean (12 more transitions); timed.
* "augmented": the Rust scheme, on filterpy's sigma points and unscented_transform: the state
  augmented with the noise (21-D, 43 points), the covariance factored in the Rust factor order
  (ROTATION_FIRST) — the same sigma points as the Rust filter, so it agrees to rounding.
In both, the update redraws the sigma points from the predicted (x, P), as the Rust filter does
(filterpy's `update` would otherwise reuse the propagated points of the last `predict`, which do
not carry Q), and angles are averaged and differenced with wrapping at ±π.
"""
import json
import math
import os
import sys
import time

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter, unscented_transform

G0 = 9.80665
# NX is the filter state's dimension (deck_model.rs NF): [r, Θ, v, ω_d, b_a].
NX, NW = 15, 6
POS, ATT, VEL, RATE, BIAS = 0, 3, 6, 9, 12
ANGLE_IDX = np.array([3, 4, 5])
ROTATION_FIRST = [3, 4, 5, 9, 10, 11, 0, 1, 2, 6, 7, 8, 12, 13, 14]
# The translation states y = [r, v, b_a] (deck_model.rs TRANSLATION).
TRANSLATION = np.array([0, 1, 2, 6, 7, 8, 12, 13, 14])


def euler_to_r(phi, theta, psi):
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    return np.array(
        [
            [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
            [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
            [-st, sf * ct, cf * ct],
        ]
    )


def euler_rates_matrix(phi, theta):
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    tt = st / ct
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])


def skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


class Input:
    """ProcessInput: specific force as the accelerometer reads it (bias included), body rate,
    gravity in body axes."""

    __slots__ = ("f", "omega", "g_body")

    def __init__(self, f, omega, g_body):
        self.f, self.omega = np.asarray(f, float), np.asarray(omega, float)
        self.g_body = np.asarray(g_body, float)

    @staticmethod
    def of(d):
        return Input(d["f"], d["omega"], d["g_body"])

    def lerp(self, o, s):
        return Input(
            self.f + (o.f - self.f) * s,
            self.omega + (o.omega - self.omega) * s,
            self.g_body + (o.g_body - self.g_body) * s,
        )


class Step:
    """One RK4 step of the deck model from u0 to u1 over dt (deck_model.rs StructuredStep)."""

    def __init__(self, u0, u1, r_hi, dt):
        self.u0, self.u1, self.dt = u0, u1, dt
        um = u0.lerp(u1, 0.5)
        self.wm = um.omega

        # y = [r, v, b_a]: ṙ = −[ω]×·r + v, v̇ = −[ω]×·v + b_a − f − g_body, ḃ_a = 0.
        def a_of(u):
            w = skew(u.omega)
            a = np.zeros((9, 9))
            a[0:3, 0:3] = -w
            a[0:3, 3:6] = np.eye(3)
            a[3:6, 3:6] = -w
            a[3:6, 6:9] = np.eye(3)
            return a

        def b_of(u):
            b = np.zeros(9)
            b[3:6] = -u.f - u.g_body
            return b

        a0, am, a1 = a_of(u0), a_of(um), a_of(u1)
        b0, bm, b1 = b_of(u0), b_of(um), b_of(u1)
        g = np.zeros((9, 3))
        g[3:6, :] = r_hi
        h2, i9 = 0.5 * dt, np.eye(9)
        k1 = a0
        k2 = am @ (i9 + k1 * h2)
        k3 = am @ (i9 + k2 * h2)
        k4 = a1 @ (i9 + k3 * dt)
        self.m = i9 + (k1 + 2.0 * (k2 + k3) + k4) * (dt / 6.0)
        c1 = b0
        c2 = am @ (c1 * h2) + bm
        c3 = am @ (c2 * h2) + bm
        c4 = a1 @ (c3 * dt) + b1
        self.c = (c1 + 2.0 * (c2 + c3) + c4) * (dt / 6.0)
        n1 = g
        n2 = am @ (n1 * h2) + g
        n3 = am @ (n2 * h2) + g
        n4 = a1 @ (n3 * dt) + g
        self.n = (n1 + 2.0 * (n2 + n3) + n4) * (dt / 6.0)

    def __call__(self, x, w):
        dt, h2 = self.dt, 0.5 * self.dt
        att, omega_d, alpha = x[3:6], x[9:12], w[3:6]

        def f(att, omega_d, omega_h):
            r_hd = euler_to_r(att[0], att[1], att[2])
            return euler_rates_matrix(att[0], att[1]) @ (omega_d - r_hd.T @ omega_h)

        k1 = f(att, omega_d, self.u0.omega)
        k2 = f(att + k1 * h2, omega_d + alpha * h2, self.wm)
        k3 = f(att + k2 * h2, omega_d + alpha * h2, self.wm)
        k4 = f(att + k3 * dt, omega_d + alpha * dt, self.u1.omega)
        y1 = self.m @ x[TRANSLATION] + self.c + self.n @ w[0:3]
        out = np.empty(NX)
        out[TRANSLATION] = y1
        out[3:6] = att + (k1 + 2.0 * (k2 + k3) + k4) * (dt / 6.0)
        out[9:12] = omega_d + alpha * dt
        return out


def predict_markers(x, omega_h, markers, s_c, r_ch):
    """The 4 rows per light of deck_model.rs predict_markers, f = 1."""
    r, v, omega_d = x[0:3], x[6:9], x[9:12]
    r_hd = euler_to_r(x[3], x[4], x[5])
    omega_d_h = r_hd @ omega_d
    out = np.empty(4 * len(markers))
    for i, b in enumerate(markers):
        b_h = r_hd @ b
        p = r + b_h
        s = r_ch @ (p - s_c)
        s_dot = r_ch @ (v - np.cross(omega_h, p) + np.cross(omega_d_h, b_h))
        if s[0] > 0.0:
            az, dep = math.atan(s[1] / s[0]), math.atan(s[2] / s[0])
        else:
            az, dep = math.atan2(s[1], s[0]), math.atan2(s[2], s[0])
        az_rate = (s[0] * s_dot[1] - s[1] * s_dot[0]) / (s[0] ** 2 + s[1] ** 2)
        dep_rate = (s[0] * s_dot[2] - s[2] * s_dot[0]) / (s[0] ** 2 + s[2] ** 2)
        out[4 * i : 4 * i + 4] = (az, dep, az_rate, dep_rate)
    return out


def residual_x(a, b):
    d = np.subtract(a, b)
    d[ANGLE_IDX] = wrap(d[ANGLE_IDX])
    return d


def make_x_mean():
    """Mean relative to the central point, so that angles average across ±π (as ukf.rs)."""

    def x_mean(sigmas, wm):
        d = sigmas[1:] - sigmas[0]
        d[:, ANGLE_IDX] = wrap(d[:, ANGLE_IDX])
        x = sigmas[0] + wm[1:] @ d
        x[ANGLE_IDX] = wrap(x[ANGLE_IDX])
        return x

    return x_mean


def permuted_cholesky(order):
    """sqrt for MerweScaledSigmaPoints: rows are the columns of Πᵀ·chol(Π·P·Πᵀ) (ukf.rs sqrt_p)."""
    order = np.asarray(order)

    def sqrt(a):
        l = np.linalg.cholesky(a[np.ix_(order, order)])
        s = np.empty_like(l)
        s[order, :] = l
        return s.T

    return sqrt


class DeckUkf:
    """The deck UKF on filterpy. mode: "filterpy" (stock, additive Q) or "augmented"."""

    def __init__(self, params, markers, s_c, r_ch, sigma_bearing, sigma_rate, q_density, x0, p0, mode):
        self.mode = mode
        self.markers, self.s_c, self.r_ch = markers, s_c, r_ch
        self.q_density = np.asarray(q_density, float)
        a, b, k = params["alpha"], params["beta"], params["kappa"]
        self.m = 4 * len(markers)
        pts = MerweScaledSigmaPoints(NX, a, b, k, sqrt_method=permuted_cholesky(ROTATION_FIRST), subtract=residual_x)
        self.ukf = UnscentedKalmanFilter(
            dim_x=NX, dim_z=self.m, dt=None, hx=None, fx=None, points=pts,
            x_mean_fn=make_x_mean(), residual_x=residual_x,
        )
        self.ukf.x = np.array(x0, float)
        self.ukf.P = np.array(p0, float)
        self.ukf.R = np.diag([sigma_bearing**2 if i % 4 < 2 else sigma_rate**2 for i in range(self.m)])
        if mode == "augmented":
            order = ROTATION_FIRST + list(range(NX, NX + NW))
            self.aug = MerweScaledSigmaPoints(NX + NW, a, b, k, sqrt_method=permuted_cholesky(order))
            self.aug_mean = make_x_mean()

    def predict(self, u0, u1, r_hi, dt):
        step = Step(u0, u1, r_hi, dt)
        q = self.q_density / dt
        f = self.ukf
        if self.mode == "filterpy":
            w0 = np.zeros(NW)
            g = np.empty((NX, NW))
            for j in range(NW):
                h = math.sqrt(q[j])
                e = np.zeros(NW)
                e[j] = h
                g[:, j] = residual_x(step(f.x, e), step(f.x, -e)) / (2.0 * h)
            f.Q = (g * q) @ g.T
            f.predict(dt=dt, fx=lambda x, dt: step(x, w0))
        else:
            xa = np.concatenate((f.x, np.zeros(NW)))
            pa = np.zeros((NX + NW, NX + NW))
            pa[:NX, :NX] = f.P
            pa[NX:, NX:] = np.diag(q)
            sig = self.aug.sigma_points(xa, pa)
            out = np.array([step(s[:NX], s[NX:]) for s in sig])
            f.x, f.P = unscented_transform(out, self.aug.Wm, self.aug.Wc, None, self.aug_mean, residual_x)
            f.P = 0.5 * (f.P + f.P.T)

    def update(self, z, omega_h):
        f = self.ukf
        # Redraw the sigma points from the predicted (x, P), as ukf.rs predict_measurement does.
        f.sigmas_f = f.points_fn.sigma_points(f.x, f.P)
        f.update(np.asarray(z, float), hx=lambda x: predict_markers(x, omega_h, self.markers, self.s_c, self.r_ch))
        f.x[ANGLE_IDX] = wrap(f.x[ANGLE_IDX])
        f.P = 0.5 * (f.P + f.P.T)


def toml_params(root):
    import tomllib

    with open(os.path.join(root, "config", "paper-base.toml"), "rb") as fh:
        base = tomllib.load(fh)
    e = base["estimator"]
    return {
        "ukf": e["ukf"],
        "q_density": e["q_trans"] + e["q_rot"],
        "sigma_bearing": e["sigma_bearing"],
        "sigma_bearing_rate": e["sigma_bearing_rate"],
        "markers": base["markers"],
        "mount": base["camera"]["mount"]["position"],
    }


def check(path):
    with open(path) as fh:
        tr = json.load(fh)
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
    tp = toml_params(root)
    same = (
        tp["ukf"] == tr["ukf"]
        and np.array_equal(tp["q_density"], tr["q_density"])
        and tp["sigma_bearing"] == tr["sigma_bearing"]
        and tp["sigma_bearing_rate"] == tr["sigma_bearing_rate"]
        and np.array_equal(tp["markers"], tr["markers"])
        and np.array_equal(tp["mount"], tr["s_c"])
    )
    if not same:
        sys.exit(f"trace parameters differ from config/paper-base.toml: {tp} vs trace")
    markers = [np.array(m, float) for m in tr["markers"]]
    s_c, r_ch = np.array(tr["s_c"]), np.array(tr["r_ch"]).reshape(3, 3)
    p0 = np.array(tr["p0"]).reshape(NX, NX)
    res = {"trace": path, "steps": len(tr["steps"]), "updates": sum(s["z"] is not None for s in tr["steps"])}
    groups = {
        "position_m": slice(0, 3),
        "attitude_rad": slice(3, 6),
        "velocity_mps": slice(6, 9),
        "deck_rate_radps": slice(9, 12),
        "accel_bias_mps2": slice(12, 15),
    }
    xs_rust = np.array([s["x"] for s in tr["steps"]])
    truth = np.array([s["truth"] for s in tr["steps"]])
    err = residual_x_rows(xs_rust, truth)
    late = err[len(err) // 2 :]
    res["rust_rms_error_vs_truth_second_half"] = {g: float(np.sqrt(np.mean(late[:, s] ** 2))) for g, s in groups.items()}
    for mode in ("augmented", "filterpy"):
        flt = DeckUkf(tr["ukf"], markers, s_c, r_ch, tr["sigma_bearing"], tr["sigma_bearing_rate"], tr["q_density"], tr["x0"], p0, mode)
        dx = np.zeros((len(tr["steps"]), NX))
        dsig = np.zeros((len(tr["steps"]), NX))
        for k, s in enumerate(tr["steps"]):
            u0, u1 = Input.of(s["u0"]), Input.of(s["u1"])
            flt.predict(u0, u1, np.array(s["r_hi"]).reshape(3, 3), s["dt"])
            if s["z"] is not None:
                flt.update(s["z"], u1.omega)
            dx[k] = residual_x(flt.ukf.x, np.array(s["x"]))
            sig_r = np.sqrt(np.diag(np.array(s["p"]).reshape(NX, NX)))
            dsig[k] = np.abs(np.sqrt(np.diag(flt.ukf.P)) / sig_r - 1.0)
        res[mode] = {
            "max_abs_state_difference": {g: float(np.max(np.abs(dx[:, sl]))) for g, sl in groups.items()},
            "max_state_difference_in_rust_sigmas": float(
                np.max(np.abs(dx) / np.sqrt(np.array([np.diag(np.array(s["p"]).reshape(NX, NX)) for s in tr["steps"]])))
            ),
            "max_relative_sigma_difference": float(np.max(dsig)),
        }
    print(json.dumps(res))


def residual_x_rows(a, b):
    d = a - b
    d[:, ANGLE_IDX] = wrap(d[:, ANGLE_IDX])
    return d


def timing():
    """One predict and one update from the state of actors/benches/flight.rs bench_ukf."""
    x = np.zeros(NX)
    x[0], x[1], x[2], x[5] = 0.3, -0.2, 1.2, 0.4
    p = np.diag([1e-3] * 6 + [1e-2] * 3 + [1e-3] * 3 + [2.5e-3] * 3)
    u = Input([0.1, -0.05, -G0], [0.02, -0.01, 0.03], [0.0, 0.0, G0])
    markers = [np.array(m) for m in ([-0.128, 0.0, 0.0], [0.052, 0.0, 0.0], [0.0, 0.102, 0.0], [0.0, -0.102, 0.0])]
    s_c = np.array([0.0, 0.0, 0.05])
    r_ch = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    z = predict_markers(x, u.omega, markers, s_c, r_ch) + 1e-3
    params = {"alpha": 0.5, "beta": 2.0, "kappa": 0.0}
    # The bench's noise: q/dt = 0.01/0.005 on all 6, R = 4e-6 (bearings), 6e-3 (rates).
    q_density = [0.01] * 6
    out = {"numpy": np.__version__, "filterpy_version": __import__("filterpy").__version__}
    reps = int(os.environ.get("DECKLAND_BENCH_UKF_REPS", "300"))
    for mode in ("filterpy", "augmented"):
        flt = DeckUkf(params, markers, s_c, r_ch, 2e-3, math.sqrt(6e-3), q_density, x, p, mode)
        tp, tu = [], []
        for _ in range(reps):
            flt.ukf.x, flt.ukf.P = x.copy(), p.copy()
            t0 = time.perf_counter()
            flt.predict(u, u, np.eye(3), 0.005)
            tp.append(time.perf_counter() - t0)
            flt.ukf.x, flt.ukf.P = x.copy(), p.copy()
            t0 = time.perf_counter()
            flt.update(z, u.omega)
            tu.append(time.perf_counter() - t0)
        out[mode] = {"predict_p50_s": float(np.median(tp)), "update_p50_s": float(np.median(tu)), "reps": reps}
    print(json.dumps(out))


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "check":
        check(sys.argv[2])
    elif len(sys.argv) == 2 and sys.argv[1] == "time":
        timing()
    else:
        sys.exit(__doc__)
