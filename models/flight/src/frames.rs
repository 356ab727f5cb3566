//! Frames and rotations: the one place the convention is written.
//!
//! * `I`: inertial, north-east-down (NED). Gravity is `+g` along `z`.
//! * `H`: helicopter body, forward-right-down (FRD), origin at the centre of gravity (and the IMU).
//! * `D`: deck, forward-right-down fixed to the deck, origin at the deck reference point; the deck
//!   surface is the plane `z_D = 0`, "above the deck" is `z_D < 0`.
//! * `C`: camera, `x` along the optical axis, `y` to the right of the image (OpenCV `x`), `z` down
//!   the image (OpenCV `y`), as in the paper's (15).
//!
//! A rotation matrix is named by what it maps: `r_hd` maps deck-axis vectors into helicopter axes,
//! `v_h = r_hd · v_d`. Euler angles are aerospace ZYX: `r_ab = Rz(ψ)·Ry(θ)·Rx(φ)` for the attitude
//! of frame `b` relative to frame `a`. The relative deck attitude `(φ, θ, ψ)` in the state is the
//! attitude of `D` relative to `H`, so `r_hd = euler_to_r(φ, θ, ψ)` and the paper's
//! `T_d = r_dh = r_hdᵀ`.
//!
//! The accelerometer measures specific force `f = a − g` in body axes (erratum 5): at rest, level,
//! it reads `(0, 0, −9.81)`.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// Standard gravity, m/s².
pub const G0: f64 = 9.80665;

/// Gravity in NED.
pub fn gravity_ned() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, G0)
}

/// Cross-product matrix: `skew(a)·b = a × b`.
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// `r_ab = Rz(ψ)·Ry(θ)·Rx(φ)`: maps `b`-axis vectors into `a` axes for a `b` attitude
/// `(φ, θ, ψ)` relative to `a`.
pub fn euler_to_r(phi: f64, theta: f64, psi: f64) -> Matrix3<f64> {
    let (sf, cf) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = psi.sin_cos();
    Matrix3::new(
        ct * cp,
        sf * st * cp - cf * sp,
        cf * st * cp + sf * sp,
        ct * sp,
        sf * st * sp + cf * cp,
        cf * st * sp - sf * cp,
        -st,
        sf * ct,
        cf * ct,
    )
}

/// Inverse of [`euler_to_r`]: `(φ, θ, ψ)` of a rotation `r_ab`.
pub fn r_to_euler(r: &Matrix3<f64>) -> Vector3<f64> {
    let theta = (-r[(2, 0)]).clamp(-1.0, 1.0).asin();
    let phi = r[(2, 1)].atan2(r[(2, 2)]);
    let psi = r[(1, 0)].atan2(r[(0, 0)]);
    Vector3::new(phi, theta, psi)
}

/// Euler kinematic matrix of (13): `Θ̇ = E(φ, θ)·ω`, with `ω` the angular velocity of `b`
/// relative to `a` expressed in `b` axes.
pub fn euler_rates_matrix(phi: f64, theta: f64) -> Matrix3<f64> {
    let (sf, cf) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    let tt = st / ct;
    Matrix3::new(1.0, sf * tt, cf * tt, 0.0, cf, -sf, 0.0, sf / ct, cf / ct)
}

/// Yaw-only rotation `Rz(ψ)`.
pub fn rz(psi: f64) -> Matrix3<f64> {
    let (s, c) = psi.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Wraps an angle into `(−π, π]`.
pub fn wrap_pi(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if a.is_finite() && (-PI..=PI).contains(&a) {
        return a;
    }
    let w = a.rem_euclid(TAU);
    if w > PI { w - TAU } else { w }
}

/// Rotation matrix of a unit quaternion mapping `b` into `a` (`q_ab`).
pub fn quat_to_r(q: &UnitQuaternion<f64>) -> Matrix3<f64> {
    *q.to_rotation_matrix().matrix()
}

/// Yaw of a body attitude `r_ib` (heading of the body `x` axis in the horizontal plane).
pub fn heading_of(r_ib: &Matrix3<f64>) -> f64 {
    r_ib[(1, 0)].atan2(r_ib[(0, 0)])
}

/// `r_ch` for a camera whose optical axis is body `+z` (looking down), image right = body `+y`,
/// image down = body `−x`, then tilted by `(roll, pitch, yaw)` mount angles of the camera
/// relative to that nominal down-looking orientation (camera-frame Euler angles).
pub fn down_looking_r_ch(mount_euler: &Vector3<f64>) -> Matrix3<f64> {
    // Columns of r_hc (camera axes in body axes) for the nominal mount.
    let r_hc_nominal = Matrix3::from_columns(&[
        Vector3::new(0.0, 0.0, 1.0),
        Vector3::new(0.0, 1.0, 0.0),
        Vector3::new(-1.0, 0.0, 0.0),
    ]);
    let r_hc = r_hc_nominal * euler_to_r(mount_euler.x, mount_euler.y, mount_euler.z);
    r_hc.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_round_trip_and_orthonormal() {
        for &(f, t, p) in &[(0.1, -0.2, 0.3), (-1.0, 0.5, 2.9), (0.0, 0.0, -3.0)] {
            let r = euler_to_r(f, t, p);
            assert!((r * r.transpose() - Matrix3::identity()).norm() < 1e-12);
            assert!((r.determinant() - 1.0).abs() < 1e-12);
            let e = r_to_euler(&r);
            assert!((e - Vector3::new(f, t, p)).norm() < 1e-12);
            let q = UnitQuaternion::from_euler_angles(f, t, p);
            assert!(
                (quat_to_r(&q) - r).norm() < 1e-12,
                "nalgebra agrees with ZYX"
            );
        }
    }

    /// Euler kinematics checked by finite differences: rotate by a small body-axis rotation and
    /// compare the change of angles with `E·ω·dt`.
    #[test]
    fn euler_kinematics_finite_difference() {
        let (f, t, p) = (0.3, -0.4, 1.2);
        let w = Vector3::new(0.7, -0.2, 0.5);
        let h = 1e-6;
        let r0 = euler_to_r(f, t, p);
        // ṙ_ab = r_ab [ω]× for ω of b relative to a in b axes.
        let rot = UnitQuaternion::from_scaled_axis(w * h);
        let r1 = r0 * quat_to_r(&rot);
        let rot_m = UnitQuaternion::from_scaled_axis(-w * h);
        let r_1 = r0 * quat_to_r(&rot_m);
        let fd = (r_to_euler(&r1) - r_to_euler(&r_1)) / (2.0 * h);
        let an = euler_rates_matrix(f, t) * w;
        assert!((fd - an).norm() < 1e-7, "fd {fd} analytic {an}");
    }

    #[test]
    fn down_camera_axes() {
        let r_ch = down_looking_r_ch(&Vector3::zeros());
        // Body down is the optical axis.
        assert!((r_ch * Vector3::z() - Vector3::x()).norm() < 1e-15);
        assert!((r_ch * Vector3::y() - Vector3::y()).norm() < 1e-15);
        assert!((r_ch.determinant() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn wrap() {
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_pi(7.0) - (7.0 - std::f64::consts::TAU)).abs() < 1e-12);
    }
}
