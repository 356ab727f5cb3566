//! The relative deck process model, (11) and (13), and the camera measurement model, (15)–(18),
//! as corrected in PAPER-NOTES, written in the filter's state.
//!
//! The paper's state (1) is `x = [r, Θ, ṙ, ω_d]` (see [`types`](super::types)): `r` is the deck
//! origin relative to the vehicle CG in helicopter axes, `Θ = (φ, θ, ψ)` the attitude of the deck
//! relative to the helicopter (`r_hd = euler_to_r(Θ)`), `ṙ` the rate of the helicopter-axis
//! components of `r`, and `ω_d` the deck's inertial angular velocity in deck axes.
//!
//! The filter carries `x_f = [r, Θ, v, ω_d, b_a]` instead ([`NF`] states), with
//! `v = r_hi·(v_d − v_h)`, the deck's velocity relative to the vehicle in inertial terms resolved
//! in helicopter axes, and `b_a` the accelerometer bias (the accelerometer reads `f + b_a`). The two
//! describe the same motion, `ṙ = v − ω × r`, and in `v` the translation of (11) reads
//!
//! `ṙ = v − ω × r`, `v̇ = −ω × v + r_hi·a_d − (f_meas − b_a) − r_hi·g`,
//!
//! which is (11) with `ṙ` substituted: its `−ω̇ × r` term is the rate of the `−ω × r` above, so the
//! unmeasured helicopter angular acceleration of erratum 6 is not needed, and a body rate that
//! steps (an inner loop with no rate loop, a vibrating gyro) steps nothing in the state. The
//! paper's `ṙ` is formed at the output ([`paper_state`]) with the gyro sample guidance uses, so the
//! velocity relative to the deck that control sees, `−ω_d × p − r_dh·(ṙ + ω × r)`, is
//! `−ω_d × p − r_dh·v` ([`vehicle_in_deck`]): no gyro sample reaches it, and no loop runs from the
//! command through the body rate into that velocity.
//!
//! Process noise `w = [a_d, α_d]`: the deck's inertial acceleration in NED (12) and its angular
//! acceleration in deck axes (14); the bias walks with additive noise ([`ACCEL_BIAS`]).

use nalgebra::{Matrix3, SMatrix, SVector, Vector3, Vector4};

use super::frames::{euler_rates_matrix, euler_to_r, skew};
use super::types::{ATT, NX, POS, RATE, StateMatrix, StateVector, VEL};

/// Filter state dimension: the paper's 12 with `ṙ` replaced by `v`, and the accelerometer bias.
pub const NF: usize = 15;
pub type FilterVector = SVector<f64, NF>;
pub type FilterMatrix = SMatrix<f64, NF, NF>;
/// Index of `v = r_hi·(v_d − v_h)` in the filter state (where the paper's state has `ṙ`).
pub const VEL_INERTIAL: usize = VEL;
/// Index of the accelerometer bias `b_a` (body axes, m/s²) in the filter state.
pub const ACCEL_BIAS: usize = 12;

/// Process noise dimension: deck linear (3, NED) and angular (3, deck axes) acceleration.
pub const NW: usize = 6;
pub type NoiseVector = SVector<f64, NW>;

/// Known inputs of the process model at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProcessInput {
    /// Specific force in body axes as the accelerometer reads it (bias included).
    pub f: Vector3<f64>,
    /// Body rate `ω` (gyro).
    pub omega: Vector3<f64>,
    /// Gravity in body axes, `r_hi·g`.
    pub g_body: Vector3<f64>,
}

impl ProcessInput {
    pub fn lerp(&self, other: &Self, s: f64) -> Self {
        ProcessInput {
            f: self.f.lerp(&other.f, s),
            omega: self.omega.lerp(&other.omega, s),
            g_body: self.g_body.lerp(&other.g_body, s),
        }
    }
}

/// Continuous-time relative deck dynamics `ẋ_f = f(x_f, u, w)`: (11) in `v` (module
/// documentation), (13) with erratum 6 for the attitude, (12) and (14) for the noise. `r_hi`
/// rotates the inertial deck acceleration noise into helicopter axes.
pub fn derivative(
    x: &FilterVector,
    u: &ProcessInput,
    r_hi: &Matrix3<f64>,
    w: &NoiseVector,
) -> FilterVector {
    let r = x.fixed_rows::<3>(POS);
    let att = x.fixed_rows::<3>(ATT);
    let v = x.fixed_rows::<3>(VEL_INERTIAL);
    let omega_d = x.fixed_rows::<3>(RATE);
    let b = x.fixed_rows::<3>(ACCEL_BIAS);
    let r_hd = euler_to_r(att[0], att[1], att[2]);
    let e = euler_rates_matrix(att[0], att[1]);
    // Deck rate relative to the helicopter, deck axes.
    let omega_rel_d = omega_d - r_hd.tr_mul(&u.omega);
    let att_dot = e * omega_rel_d;
    let a_d = Vector3::new(w[0], w[1], w[2]);
    let w_h = &u.omega;
    let r_dot = v - w_h.cross(&r);
    let v_dot = r_hi * a_d - (u.f - b) - u.g_body - w_h.cross(&v);
    let mut dx = FilterVector::zeros();
    dx.fixed_rows_mut::<3>(POS).copy_from(&r_dot);
    dx.fixed_rows_mut::<3>(ATT).copy_from(&att_dot);
    dx.fixed_rows_mut::<3>(VEL_INERTIAL).copy_from(&v_dot);
    dx[RATE] = w[3];
    dx[RATE + 1] = w[4];
    dx[RATE + 2] = w[5];
    dx
}

/// One RK4 step of [`derivative`] over `dt`, inputs interpolated linearly from `u0` to `u1`,
/// noise held constant over the step.
pub fn rk4_step(
    x: &FilterVector,
    u0: &ProcessInput,
    u1: &ProcessInput,
    r_hi: &Matrix3<f64>,
    w: &NoiseVector,
    dt: f64,
) -> FilterVector {
    let um = u0.lerp(u1, 0.5);
    let k1 = derivative(x, u0, r_hi, w);
    let k2 = derivative(&(x + k1 * (0.5 * dt)), &um, r_hi, w);
    let k3 = derivative(&(x + k2 * (0.5 * dt)), &um, r_hi, w);
    let k4 = derivative(&(x + k3 * dt), u1, r_hi, w);
    x + (k1 + 2.0 * (k2 + k3) + k4) * (dt / 6.0)
}

/// The states the translation does not depend on, first: `[Θ, ω_d, r, v, b_a]`. As a UKF factor
/// order it makes the sigma points that spread `r`, `v` or `b_a` leave the attitude at its mean.
pub const ROTATION_FIRST: [usize; NF] = [3, 4, 5, 9, 10, 11, 0, 1, 2, 6, 7, 8, 12, 13, 14];

/// Translation states `[r, v, b_a]` of a filter state.
const TRANSLATION: [usize; 9] = [0, 1, 2, 6, 7, 8, 12, 13, 14];

/// One RK4 step of the translational part. It is affine in `y = [r, v, b_a]` and in the deck
/// acceleration noise, with coefficients that depend only on the inputs, and does not depend on
/// the attitude states, so the step is `y' = M·y + c + N·a_d`: the same RK4 formula as
/// [`rk4_step`], evaluated once on the unit vectors.
#[derive(Clone, Copy, Debug)]
pub struct TranslationStep {
    m: SMatrix<f64, 9, 9>,
    c: SVector<f64, 9>,
    n: SMatrix<f64, 9, 3>,
}

impl TranslationStep {
    pub fn rk4(u0: &ProcessInput, u1: &ProcessInput, r_hi: &Matrix3<f64>, dt: f64) -> Self {
        // ẏ = A·y + b + G·a_d: ṙ = −[ω]×·r + v, v̇ = −[ω]×·v + b_a − f − g, ḃ_a = 0.
        let a_of = |u: &ProcessInput| {
            let w = skew(&u.omega);
            let mut a = SMatrix::<f64, 9, 9>::zeros();
            a.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-w));
            a.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&Matrix3::identity());
            a.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-w));
            a.fixed_view_mut::<3, 3>(3, 6)
                .copy_from(&Matrix3::identity());
            a
        };
        let b_of = |u: &ProcessInput| {
            let mut b = SVector::<f64, 9>::zeros();
            b.fixed_rows_mut::<3>(3).copy_from(&(-u.f - u.g_body));
            b
        };
        let um = u0.lerp(u1, 0.5);
        let (a0, am, a1) = (a_of(u0), a_of(&um), a_of(u1));
        let (b0, bm, b1) = (b_of(u0), b_of(&um), b_of(u1));
        let mut g = SMatrix::<f64, 9, 3>::zeros();
        g.fixed_view_mut::<3, 3>(3, 0).copy_from(r_hi);
        let h2 = 0.5 * dt;
        let i9 = SMatrix::<f64, 9, 9>::identity();
        // Homogeneous part.
        let k1 = a0;
        let k2 = am * (i9 + k1 * h2);
        let k3 = am * (i9 + k2 * h2);
        let k4 = a1 * (i9 + k3 * dt);
        let m = i9 + (k1 + 2.0 * (k2 + k3) + k4) * (dt / 6.0);
        // Response to the known forcing, from y = 0.
        let c1 = b0;
        let c2 = am * (c1 * h2) + bm;
        let c3 = am * (c2 * h2) + bm;
        let c4 = a1 * (c3 * dt) + b1;
        let c = (c1 + 2.0 * (c2 + c3) + c4) * (dt / 6.0);
        // Response to the noise, from y = 0.
        let n1 = g;
        let n2 = am * (n1 * h2) + g;
        let n3 = am * (n2 * h2) + g;
        let n4 = a1 * (n3 * dt) + g;
        let n = (n1 + 2.0 * (n2 + n3) + n4) * (dt / 6.0);
        TranslationStep { m, c, n }
    }

    pub fn apply(&self, y: &SVector<f64, 9>, a_d: &Vector3<f64>) -> SVector<f64, 9> {
        self.m * y + self.c + self.n * a_d
    }
}

/// One RK4 step of the attitude part, (13)–(14): `Θ̇ = E(Θ)·(ω_d − r_dh·ω)`, `ω̇_d = α_d`.
pub fn rotation_rk4(
    att: &Vector3<f64>,
    omega_d: &Vector3<f64>,
    alpha_d: &Vector3<f64>,
    u0: &ProcessInput,
    u1: &ProcessInput,
    dt: f64,
) -> (Vector3<f64>, Vector3<f64>) {
    let f = |att: &Vector3<f64>, omega_d: &Vector3<f64>, omega_h: &Vector3<f64>| {
        let r_hd = euler_to_r(att.x, att.y, att.z);
        euler_rates_matrix(att.x, att.y) * (omega_d - r_hd.tr_mul(omega_h))
    };
    let wm = u0.omega.lerp(&u1.omega, 0.5);
    let h2 = 0.5 * dt;
    let k1 = f(att, omega_d, &u0.omega);
    let k2 = f(&(att + k1 * h2), &(omega_d + alpha_d * h2), &wm);
    let k3 = f(&(att + k2 * h2), &(omega_d + alpha_d * h2), &wm);
    let k4 = f(&(att + k3 * dt), &(omega_d + alpha_d * dt), &u1.omega);
    (
        att + (k1 + 2.0 * (k2 + k3) + k4) * (dt / 6.0),
        omega_d + alpha_d * dt,
    )
}

/// The RK4 step of [`rk4_step`] computed through the model's structure: the translation by one
/// [`TranslationStep`] for every sigma point, the attitude by [`rotation_rk4`], reused for the
/// sigma points whose attitude states and angular noise equal the first point's (with the
/// [`ROTATION_FIRST`] factor order, all those that spread only `r`, `v`, `b_a` or `a_d`).
pub struct StructuredStep {
    u0: ProcessInput,
    u1: ProcessInput,
    dt: f64,
    translation: TranslationStep,
    cached: Option<([f64; 9], Vector3<f64>, Vector3<f64>)>,
}

impl StructuredStep {
    pub fn new(u0: &ProcessInput, u1: &ProcessInput, r_hi: &Matrix3<f64>, dt: f64) -> Self {
        StructuredStep {
            u0: *u0,
            u1: *u1,
            dt,
            translation: TranslationStep::rk4(u0, u1, r_hi, dt),
            cached: None,
        }
    }

    pub fn step(&mut self, x: &FilterVector, w: &NoiseVector) -> FilterVector {
        let att = Vector3::new(x[ATT], x[ATT + 1], x[ATT + 2]);
        let omega_d = Vector3::new(x[RATE], x[RATE + 1], x[RATE + 2]);
        let alpha = Vector3::new(w[3], w[4], w[5]);
        let key = [
            att.x, att.y, att.z, omega_d.x, omega_d.y, omega_d.z, alpha.x, alpha.y, alpha.z,
        ];
        let (att1, omega1) = match &self.cached {
            Some((k, a, o)) if *k == key => (*a, *o),
            _ => {
                let r = rotation_rk4(&att, &omega_d, &alpha, &self.u0, &self.u1, self.dt);
                if self.cached.is_none() {
                    self.cached = Some((key, r.0, r.1));
                }
                r
            }
        };
        let y = SVector::<f64, 9>::from_fn(|i, _| x[TRANSLATION[i]]);
        let y1 = self.translation.apply(&y, &Vector3::new(w[0], w[1], w[2]));
        let mut out = FilterVector::zeros();
        for (i, &k) in TRANSLATION.iter().enumerate() {
            out[k] = y1[i];
        }
        out.fixed_rows_mut::<3>(ATT).copy_from(&att1);
        out.fixed_rows_mut::<3>(RATE).copy_from(&omega1);
        out
    }
}

/// The paper's state (1) of a filter state, with `ṙ = v − ω × r` for the body rate `ω`.
pub fn paper_state(x: &FilterVector, omega_h: &Vector3<f64>) -> StateVector {
    let r = x.fixed_rows::<3>(POS);
    let v = x.fixed_rows::<3>(VEL_INERTIAL);
    let mut out = StateVector::from_fn(|i, _| x[i]);
    out.fixed_rows_mut::<3>(VEL)
        .copy_from(&(v - omega_h.cross(&r)));
    out
}

/// A filter state from the paper's state (1), the body rate `ω` and the accelerometer bias.
pub fn filter_state(x: &StateVector, omega_h: &Vector3<f64>, bias: &Vector3<f64>) -> FilterVector {
    let r = x.fixed_rows::<3>(POS);
    let r_dot = x.fixed_rows::<3>(VEL);
    let mut out = FilterVector::zeros();
    out.fixed_rows_mut::<NX>(0).copy_from(x);
    out.fixed_rows_mut::<3>(VEL_INERTIAL)
        .copy_from(&(r_dot + omega_h.cross(&r)));
    out.fixed_rows_mut::<3>(ACCEL_BIAS).copy_from(bias);
    out
}

/// The covariance of [`paper_state`]: `J·P·Jᵀ` with `∂ṙ/∂r = −[ω]×`, `∂ṙ/∂v = I`, plus the gyro's
/// own white noise `σ_ω` (rad/s) through `ṙ = v − ω × r`: `σ_ω²·(|r|²·I − r·rᵀ)`.
pub fn paper_covariance(
    x: &FilterVector,
    p: &FilterMatrix,
    omega_h: &Vector3<f64>,
    sigma_gyro: f64,
) -> StateMatrix {
    let mut j = SMatrix::<f64, NX, NF>::zeros();
    for i in 0..NX {
        j[(i, i)] = 1.0;
    }
    j.fixed_view_mut::<3, 3>(VEL, POS)
        .copy_from(&(-skew(omega_h)));
    let mut out = j * p * j.transpose();
    let r = x.fixed_rows::<3>(POS).into_owned();
    let gyro = (Matrix3::identity() * r.norm_squared() - r * r.transpose()) * sigma_gyro.powi(2);
    let mut block = out.fixed_view_mut::<3, 3>(VEL, VEL);
    block += gyro;
    (out + out.transpose()) * 0.5
}

/// Marker `b` (deck axes) in helicopter axes, `p = r + r_hd·b`, and its rate seen from the
/// helicopter, `ṗ = ṙ + ω_rel × (r_hd·b)` with `ω_rel = r_hd·ω_d − ω` (erratum 2), that is
/// `ṗ = v − ω × p + (r_hd·ω_d) × (r_hd·b)`.
pub fn marker_in_helicopter(
    x: &FilterVector,
    omega_h: &Vector3<f64>,
    b: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let r = x.fixed_rows::<3>(POS);
    let att = x.fixed_rows::<3>(ATT);
    let v = x.fixed_rows::<3>(VEL_INERTIAL);
    let omega_d = x.fixed_rows::<3>(RATE);
    let r_hd = euler_to_r(att[0], att[1], att[2]);
    let b_h = r_hd * b;
    let p = r + b_h;
    (p, v - omega_h.cross(&p) + (r_hd * omega_d).cross(&b_h))
}

/// Bearings (15): `[atan(f·s_y/s_x), atan(f·s_z/s_x)]`.
pub fn bearings(s: &Vector3<f64>, f: f64) -> [f64; 2] {
    if s.x > 0.0 {
        let inv = f / s.x;
        [(s.y * inv).atan(), (s.z * inv).atan()]
    } else {
        // Behind the camera: the quadrant-aware form keeps sigma points there continuous.
        [(f * s.y).atan2(s.x), (f * s.z).atan2(s.x)]
    }
}

/// Bearing rates (17), corrected (erratum 1): `f·(s_x·ṡ_y − s_y·ṡ_x)/(s_x² + f²·s_y²)` and the
/// same with `s_z`.
pub fn bearing_rates(s: &Vector3<f64>, s_dot: &Vector3<f64>, f: f64) -> [f64; 2] {
    let az = f * (s.x * s_dot.y - s.y * s_dot.x) / (s.x * s.x + f * f * s.y * s.y);
    let dep = f * (s.x * s_dot.z - s.z * s_dot.x) / (s.x * s.x + f * f * s.z * s.z);
    [az, dep]
}

/// Camera-frame vector to a marker and its rate, (16) and (18) corrected:
/// `s = r_ch·(p − s_c)`, `ṡ = r_ch·ṗ`.
pub fn marker_in_camera(
    x: &FilterVector,
    omega_h: &Vector3<f64>,
    b: &Vector3<f64>,
    s_c: &Vector3<f64>,
    r_ch: &Matrix3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let (p, p_dot) = marker_in_helicopter(x, omega_h, b);
    (r_ch * (p - s_c), r_ch * p_dot)
}

/// Predicted `[azimuth, depression, azimuth rate, depression rate]` of marker `b`, with `f = 1`.
pub fn predict_marker(
    x: &FilterVector,
    omega_h: &Vector3<f64>,
    b: &Vector3<f64>,
    s_c: &Vector3<f64>,
    r_ch: &Matrix3<f64>,
) -> Vector4<f64> {
    let (s, s_dot) = marker_in_camera(x, omega_h, b, s_c, r_ch);
    let z = bearings(&s, 1.0);
    let zr = bearing_rates(&s, &s_dot, 1.0);
    Vector4::new(z[0], z[1], zr[0], zr[1])
}

/// [`predict_marker`] for every marker of a layout, four rows each, sharing one `r_hd`.
pub fn predict_markers(
    x: &FilterVector,
    omega_h: &Vector3<f64>,
    markers: &[Vector3<f64>],
    s_c: &Vector3<f64>,
    r_ch: &Matrix3<f64>,
    out: &mut [f64],
) {
    let r = x.fixed_rows::<3>(POS);
    let att = x.fixed_rows::<3>(ATT);
    let v = x.fixed_rows::<3>(VEL_INERTIAL);
    let omega_d = x.fixed_rows::<3>(RATE);
    let r_hd = euler_to_r(att[0], att[1], att[2]);
    let omega_d_h = r_hd * omega_d;
    for (i, b) in markers.iter().enumerate() {
        let b_h = r_hd * b;
        let p = r + b_h;
        let s = r_ch * (p - s_c);
        let s_dot = r_ch * (v - omega_h.cross(&p) + omega_d_h.cross(&b_h));
        let z = bearings(&s, 1.0);
        let zr = bearing_rates(&s, &s_dot, 1.0);
        out[4 * i..4 * i + 4].copy_from_slice(&[z[0], z[1], zr[0], zr[1]]);
    }
}

/// The vehicle CG relative to the deck origin in deck axes, `p = −r_dh·r`, and its rate in the
/// deck frame, `ṗ = −ω_rel,d × p − r_dh·ṙ`, with `ω_rel,d = ω_d − r_dh·ω`, on the paper's state
/// (1). With `ṙ = v − ω × r` formed from the same `ω` ([`paper_state`]) the gyro cancels:
/// `ṗ = −ω_d × p − r_dh·v`.
pub fn vehicle_in_deck(x: &StateVector, omega_h: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let r = x.fixed_rows::<3>(POS);
    let att = x.fixed_rows::<3>(ATT);
    let v = x.fixed_rows::<3>(VEL);
    let omega_d = x.fixed_rows::<3>(RATE);
    let r_hd = euler_to_r(att[0], att[1], att[2]);
    let p = -(r_hd.tr_mul(&r));
    let omega_rel_d = omega_d - r_hd.tr_mul(omega_h);
    let p_dot = -omega_rel_d.cross(&p) - r_hd.tr_mul(&v);
    (p, p_dot)
}

/// Dimension check for the state layouts.
const _: () = assert!(
    NX == 12 && POS + 3 == ATT && ATT + 3 == VEL && VEL + 3 == RATE && RATE + 3 == ACCEL_BIAS
);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::{G0, down_looking_r_ch, quat_to_r, r_to_euler};
    use nalgebra::UnitQuaternion;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// A truth world for the tests: helicopter and deck moving with constant angular velocity and
    /// accelerations, from which the relative state is built by its definition; the
    /// accelerometer reads with a constant bias.
    struct Truth {
        xh: Vector3<f64>,
        vh: Vector3<f64>,
        ah: Vector3<f64>,
        q_ih0: UnitQuaternion<f64>,
        w_h: Vector3<f64>,
        xd: Vector3<f64>,
        vd: Vector3<f64>,
        ad: Vector3<f64>,
        q_id0: UnitQuaternion<f64>,
        w_d: Vector3<f64>,
        bias: Vector3<f64>,
    }

    impl Truth {
        fn new() -> Self {
            Truth {
                xh: Vector3::new(1.0, -2.0, -3.0),
                vh: Vector3::new(0.4, 0.1, -0.3),
                ah: Vector3::new(0.5, -0.2, 0.3),
                q_ih0: UnitQuaternion::from_euler_angles(0.1, -0.05, 0.7),
                w_h: Vector3::new(0.3, -0.2, 0.25),
                xd: Vector3::new(1.5, -1.0, 0.2),
                vd: Vector3::new(-0.2, 0.3, 0.1),
                ad: Vector3::new(0.1, 0.05, -0.2),
                q_id0: UnitQuaternion::from_euler_angles(0.05, 0.08, 0.9),
                w_d: Vector3::new(-0.1, 0.15, 0.05),
                bias: Vector3::new(0.04, -0.03, 0.06),
            }
        }
        fn r_ih(&self, t: f64) -> Matrix3<f64> {
            quat_to_r(&(self.q_ih0 * UnitQuaternion::from_scaled_axis(self.w_h * t)))
        }
        fn r_id(&self, t: f64) -> Matrix3<f64> {
            quat_to_r(&(self.q_id0 * UnitQuaternion::from_scaled_axis(self.w_d * t)))
        }
        fn r_vec(&self, t: f64) -> Vector3<f64> {
            let xh = self.xh + self.vh * t + 0.5 * self.ah * t * t;
            let xd = self.xd + self.vd * t + 0.5 * self.ad * t * t;
            self.r_ih(t).transpose() * (xd - xh)
        }
        /// The paper's relative state at t, with ṙ by finite difference of r.
        fn state(&self, t: f64) -> StateVector {
            let h = 1e-4;
            let r = self.r_vec(t);
            let rd = (self.r_vec(t + h) - self.r_vec(t - h)) / (2.0 * h);
            let r_hd = self.r_ih(t).transpose() * self.r_id(t);
            let e = r_to_euler(&r_hd);
            let mut x = StateVector::zeros();
            x.fixed_rows_mut::<3>(POS).copy_from(&r);
            x.fixed_rows_mut::<3>(ATT).copy_from(&e);
            x.fixed_rows_mut::<3>(VEL).copy_from(&rd);
            x.fixed_rows_mut::<3>(RATE).copy_from(&self.w_d);
            x
        }
        /// The filter state at t, with `v = r_hi·(v_d − v_h)` from its definition.
        fn filter(&self, t: f64) -> FilterVector {
            let mut x = FilterVector::zeros();
            x.fixed_rows_mut::<NX>(0).copy_from(&self.state(t));
            let v = self.r_ih(t).transpose() * (self.vd + self.ad * t - self.vh - self.ah * t);
            x.fixed_rows_mut::<3>(VEL_INERTIAL).copy_from(&v);
            x.fixed_rows_mut::<3>(ACCEL_BIAS).copy_from(&self.bias);
            x
        }
        fn input(&self, t: f64) -> ProcessInput {
            let g = Vector3::new(0.0, 0.0, G0);
            let r_hi = self.r_ih(t).transpose();
            ProcessInput {
                f: r_hi * (self.ah - g) + self.bias,
                omega: self.w_h,
                g_body: r_hi * g,
            }
        }
    }

    /// (11) in `v` and (13): the model derivative equals the finite difference of the true filter
    /// state, with the true deck acceleration as the noise sample and a biased accelerometer.
    #[test]
    fn process_model_matches_finite_difference_of_truth() {
        let tr = Truth::new();
        let t = 0.4;
        let h = 1e-3;
        let fd = (tr.filter(t + h) - tr.filter(t - h)) / (2.0 * h);
        let r_hi = tr.r_ih(t).transpose();
        let w = NoiseVector::new(tr.ad.x, tr.ad.y, tr.ad.z, 0.0, 0.0, 0.0);
        let an = derivative(&tr.filter(t), &tr.input(t), &r_hi, &w);
        for i in 0..NF {
            assert!(
                (fd[i] - an[i]).abs() < 1e-5,
                "state {i}: fd {} analytic {}",
                fd[i],
                an[i]
            );
        }
    }

    /// Erratum 5: hovering over a still deck, the relative acceleration is zero; and a vehicle
    /// spinning in place over it changes `r` by `−ω × r` only, `v` not at all (a body rate that
    /// steps steps nothing in the state).
    #[test]
    fn hover_over_still_deck_has_no_relative_acceleration() {
        let mut x = FilterVector::zeros();
        x[POS + 2] = 1.5;
        x[POS] = 0.3;
        let u = ProcessInput {
            f: Vector3::new(0.0, 0.0, -G0),
            omega: Vector3::zeros(),
            g_body: Vector3::new(0.0, 0.0, G0),
        };
        let dx = derivative(&x, &u, &Matrix3::identity(), &NoiseVector::zeros());
        assert!(dx.norm() < 1e-12);
        let spin = ProcessInput {
            omega: Vector3::new(0.7, -2.0, 0.4),
            ..u
        };
        let dx = derivative(&x, &spin, &Matrix3::identity(), &NoiseVector::zeros());
        let r = Vector3::new(x[0], x[1], x[2]);
        assert!((dx.fixed_rows::<3>(POS) + spin.omega.cross(&r)).norm() < 1e-15);
        assert_eq!(dx.fixed_rows::<3>(VEL_INERTIAL).norm(), 0.0);
    }

    /// The paper's state from the filter's is the truth's (ṙ by finite difference), and back.
    #[test]
    fn paper_state_is_the_truth_and_round_trips() {
        let tr = Truth::new();
        let t = 0.25;
        let xf = tr.filter(t);
        let x = paper_state(&xf, &tr.w_h);
        assert!((x - tr.state(t)).norm() < 1e-7, "{}", x - tr.state(t));
        let back = filter_state(&x, &tr.w_h, &tr.bias);
        assert!((back - xf).norm() < 1e-14);
    }

    /// The paper's covariance is that of the transformed samples: `J·P·Jᵀ` with the gyro noise.
    #[test]
    fn paper_covariance_is_the_covariance_of_the_transformed_state() {
        let tr = Truth::new();
        let xf = tr.filter(0.1);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let a = FilterMatrix::from_fn(|i, j| 0.05 * ((i * 7 + j * 3) % 11) as f64 / 11.0);
        let p = a * a.transpose() + FilterMatrix::identity() * 1e-3;
        let l = p.cholesky().unwrap().l();
        let sigma_gyro = 0.02;
        let n = 100_000;
        let mut sum = StateVector::zeros();
        let mut sum2 = StateMatrix::zeros();
        let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
        for _ in 0..n {
            let z = FilterVector::from_fn(|_, _| normal());
            let w = Vector3::new(normal(), normal(), normal()) * sigma_gyro;
            let y = paper_state(&(xf + l * z), &(tr.w_h + w));
            sum += y;
            sum2 += y * y.transpose();
        }
        let mean = sum / n as f64;
        let cov = sum2 / n as f64 - mean * mean.transpose();
        let want = paper_covariance(&xf, &p, &tr.w_h, sigma_gyro);
        for i in 0..NX {
            let d = want[(i, i)];
            assert!(
                (cov[(i, i)] / d - 1.0).abs() < 0.03,
                "state {i}: {} vs {d}",
                cov[(i, i)]
            );
        }
        assert!((cov - want).norm() < 0.03 * want.norm());
        assert_eq!(want, want.transpose());
    }

    /// (18) corrected: the marker rate equals the finite difference of (16) along the truth.
    #[test]
    fn marker_velocity_matches_finite_difference() {
        let tr = Truth::new();
        let b = Vector3::new(-0.128, 0.05, 0.01);
        let s_c = Vector3::new(0.02, -0.01, 0.05);
        let r_ch = down_looking_r_ch(&Vector3::new(0.02, -0.03, 0.1));
        let t = 0.3;
        let h = 1e-6;
        let s_at = |t: f64| marker_in_camera(&tr.filter(t), &tr.w_h, &b, &s_c, &r_ch).0;
        let fd = (s_at(t + h) - s_at(t - h)) / (2.0 * h);
        let (_, s_dot) = marker_in_camera(&tr.filter(t), &tr.w_h, &b, &s_c, &r_ch);
        assert!((fd - s_dot).norm() < 1e-6, "fd {fd} analytic {s_dot}");
    }

    /// (17) corrected: bearing rates equal the finite difference of (15), for f = 1 and f ≠ 1.
    #[test]
    fn bearing_rate_matches_finite_difference() {
        let s0 = Vector3::new(1.2, 0.3, -0.4);
        let sd = Vector3::new(-0.5, 0.7, 0.2);
        for f in [1.0, 1.7] {
            let h = 1e-7;
            let zp = bearings(&(s0 + sd * h), f);
            let zm = bearings(&(s0 - sd * h), f);
            let an = bearing_rates(&s0, &sd, f);
            for k in 0..2 {
                let fd = (zp[k] - zm[k]) / (2.0 * h);
                assert!(
                    (fd - an[k]).abs() < 1e-7,
                    "f {f} k {k}: fd {fd} an {}",
                    an[k]
                );
            }
        }
    }

    #[test]
    fn predict_markers_equals_predict_marker() {
        let tr = Truth::new();
        let x = tr.filter(0.3);
        let markers = [
            Vector3::new(-0.128, 0.0, 0.0),
            Vector3::new(0.0, 0.102, 0.01),
        ];
        let s_c = Vector3::new(0.0, 0.0, 0.05);
        let r_ch = down_looking_r_ch(&Vector3::zeros());
        let mut out = [0.0; 8];
        predict_markers(&x, &tr.w_h, &markers, &s_c, &r_ch, &mut out);
        for (i, b) in markers.iter().enumerate() {
            let z = predict_marker(&x, &tr.w_h, b, &s_c, &r_ch);
            for k in 0..4 {
                assert!((out[4 * i + k] - z[k]).abs() < 1e-15);
            }
        }
    }

    /// The deck-frame vehicle rate equals the finite difference of the deck-frame position, and
    /// on the paper's state formed from the filter's it does not depend on the gyro sample.
    #[test]
    fn vehicle_in_deck_rate_matches_finite_difference() {
        let tr = Truth::new();
        let t = 0.2;
        let h = 1e-6;
        let p = |t: f64| vehicle_in_deck(&tr.state(t), &tr.w_h).0;
        let fd = (p(t + h) - p(t - h)) / (2.0 * h);
        let (_, pd) = vehicle_in_deck(&tr.state(t), &tr.w_h);
        assert!((fd - pd).norm() < 1e-6, "fd {fd} an {pd}");
        // And the deck-frame position is the truth's.
        let r_id = tr.r_id(t);
        let xh = tr.xh + tr.vh * t + 0.5 * tr.ah * t * t;
        let xd = tr.xd + tr.vd * t + 0.5 * tr.ad * t * t;
        assert!((r_id.transpose() * (xh - xd) - p(t)).norm() < 1e-9);
        // A gyro sample off by a rate step: the paper's ṙ changes, the deck-frame rate does not.
        let xf = tr.filter(t);
        for step in [Vector3::zeros(), Vector3::new(2.0, -1.5, 0.7)] {
            let w = tr.w_h + step;
            let (_, pd_w) = vehicle_in_deck(&paper_state(&xf, &w), &w);
            assert!((pd_w - pd).norm() < 1e-7, "{step}: {}", pd_w - pd);
        }
    }

    /// The structured step is the RK4 step of the whole model, to rounding.
    #[test]
    fn structured_step_equals_rk4_step() {
        let tr = Truth::new();
        let (u0, u1) = (tr.input(0.3), tr.input(0.305));
        let u0 = ProcessInput {
            omega: u0.omega + Vector3::new(0.4, -0.3, 0.2),
            ..u0
        };
        let r_hi = tr.r_ih(0.3).transpose();
        let mut st = StructuredStep::new(&u0, &u1, &r_hi, 0.005);
        let x = tr.filter(0.3);
        let w = NoiseVector::new(0.3, -0.2, 0.1, 0.05, -0.04, 0.02);
        for (x, w) in [
            (x, w),
            (x, NoiseVector::zeros()),
            (x * 1.1, w * -2.0),
            (x, w),
        ] {
            let a = st.step(&x, &w);
            let b = rk4_step(&x, &u0, &u1, &r_hi, &w, 0.005);
            assert!((a - b).norm() < 1e-13, "{}", (a - b).norm());
        }
    }

    /// RK4 over 1 s tracks the truth (the truth has constant accelerations), bias and all.
    #[test]
    fn rk4_tracks_truth() {
        let tr = Truth::new();
        let mut x = tr.filter(0.0);
        let dt = 0.005;
        let w = NoiseVector::new(tr.ad.x, tr.ad.y, tr.ad.z, 0.0, 0.0, 0.0);
        for k in 0..200 {
            let t0 = k as f64 * dt;
            // r_hi changes within the step; use the mid-step value for the deck acceleration.
            let r_hi = tr.r_ih(t0 + 0.5 * dt).transpose();
            x = rk4_step(&x, &tr.input(t0), &tr.input(t0 + dt), &r_hi, &w, dt);
        }
        let e = x - tr.filter(1.0);
        assert!(e.norm() < 1e-4, "error {e}");
    }
}
