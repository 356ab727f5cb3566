//! Camera calibration and mount: the pinhole + OpenCV distortion model (k1, k2, p1, p2, k3), its
//! inverse, and the conversion of pixels to the bearings of (15).
//!
//! Normalised image coordinates `(x_n, y_n) = (X/Z, Y/Z)` are OpenCV's. In the camera frame of
//! (15) (x along the optical axis), `s = (Z, X, Y)`, so with `f = 1` the azimuth is
//! `atan(x_n)` and the depression `atan(y_n)`.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::frames::down_looking_r_ch;
use super::types::{Detection, Frame, MAX_DETECTIONS, PixelFrame};

/// Intrinsic calibration, in OpenCV's conventions.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// `[k1, k2, p1, p2, k3]`.
    #[serde(default)]
    pub distortion: [f64; 5],
}

impl Intrinsics {
    /// Whether the radial lens model is one-to-one over the image's inscribed circle (about the
    /// principal point, to the nearest edge): the distorted radius grows with the undistorted one
    /// out to it (a model that turns back folds two directions onto one pixel and cannot be
    /// undistorted), and scales it by between 0.2 and 5. The corners are not required: a
    /// polynomial model fitted to a lens often turns back beyond its calibrated field (the
    /// built-in one does past 1.2 of the corners' 1.48), and their pixels are then rejected.
    pub fn is_monotonic_over_image(&self) -> bool {
        let [k1, k2, _, _, k3] = self.distortion;
        let corner = [
            self.cx / self.fx,
            (self.width as f64 - self.cx) / self.fx,
            self.cy / self.fy,
            (self.height as f64 - self.cy) / self.fy,
        ]
        .into_iter()
        .fold(f64::INFINITY, f64::min)
        .max(0.0);
        let radial = |r: f64| {
            let r2 = r * r;
            r * (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)))
        };
        // Undistorted radii up to 10 (84° off the axis) in steps of 0.005.
        let mut last = 0.0;
        for i in 1..=2000 {
            let rd = radial(i as f64 * 0.005);
            if !(rd.is_finite() && rd > last) {
                return false;
            }
            if rd >= corner {
                // The edge magnified or shrunk more than 5× is beyond what the five-coefficient
                // model describes (a coefficient of 10¹⁰ was accepted).
                let ratio = rd / (i as f64 * 0.005);
                return (0.2..=5.0).contains(&ratio);
            }
            last = rd;
        }
        true
    }

    /// Applies the distortion to normalised coordinates.
    pub fn distort_normalized(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        (xd, yd)
    }

    /// Normalised (undistorted) coordinates to pixels.
    pub fn project_normalized(&self, x: f64, y: f64) -> [f64; 2] {
        let (xd, yd) = self.distort_normalized(x, y);
        [self.fx * xd + self.cx, self.fy * yd + self.cy]
    }

    /// Pixels to normalised undistorted coordinates, by fixed-point iteration as OpenCV's
    /// `undistortPoints` does, run to convergence. `None` when it does not converge.
    pub fn undistort_pixel(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let xd = (u - self.cx) / self.fx;
        let yd = (v - self.cy) / self.fy;
        if !(xd.is_finite() && yd.is_finite()) {
            return None;
        }
        let [k1, k2, p1, p2, k3] = self.distortion;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            if radial <= 0.0 {
                return None;
            }
            let nx = (xd - dx) / radial;
            let ny = (yd - dy) / radial;
            let step = (nx - x).abs() + (ny - y).abs();
            x = nx;
            y = ny;
            if step < 1e-13 {
                return Some((x, y));
            }
        }
        let (cx, cy) = self.distort_normalized(x, y);
        ((cx - xd).abs() + (cy - yd).abs() < 1e-9).then_some((x, y))
    }

    pub fn in_image(&self, p: &[f64; 2]) -> bool {
        p[0] >= 0.0
            && p[1] >= 0.0
            && p[0] <= self.width as f64 - 1.0
            && p[1] <= self.height as f64 - 1.0
    }
}

/// Where the camera sits on the vehicle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MountConfig {
    /// Camera position `s_c` in helicopter axes, m.
    pub position: [f64; 3],
    /// Tilt of the camera from straight down, camera-frame Euler angles `[roll, pitch, yaw]`, deg.
    #[serde(default)]
    pub tilt_deg: [f64; 3],
}

/// The mount as used by the models: `s_c` and `r_ch` (`T_cam` of (16)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mount {
    pub s_c: Vector3<f64>,
    pub r_ch: Matrix3<f64>,
}

impl From<&MountConfig> for Mount {
    fn from(c: &MountConfig) -> Self {
        let t = Vector3::from(c.tilt_deg).map(f64::to_radians);
        Mount {
            s_c: Vector3::from(c.position),
            r_ch: down_looking_r_ch(&t),
        }
    }
}

/// Bearings `(azimuth, depression)` of (15) with `f = 1` from normalised coordinates.
pub fn bearings_of_normalized(x: f64, y: f64) -> (f64, f64) {
    (x.atan(), y.atan())
}

/// Turns pixel centroids into bearings and tracks each light from the previous frame to give
/// bearing rates (17) by finite difference, the means over the frame interval (which the frame
/// carries). The tracker is nearest neighbour in bearing space with a gate, so a light is paired
/// only when it is unambiguous.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BearingTracker {
    /// Largest bearing change between consecutive frames still paired, rad.
    pub gate: f64,
    /// Longest gap between frames over which rates are formed, s.
    pub max_dt: f64,
    prev: Option<(f64, ArrayBearings)>,
    /// Pixels that failed to undistort (outside the model's valid region).
    pub rejected_pixels: u64,
}

type ArrayBearings = arrayvec::ArrayVec<(f64, f64), MAX_DETECTIONS>;

impl BearingTracker {
    pub fn new(gate: f64, max_dt: f64) -> Self {
        BearingTracker {
            gate,
            max_dt,
            prev: None,
            rejected_pixels: 0,
        }
    }

    pub fn reset(&mut self) {
        self.prev = None;
    }

    pub fn process(&mut self, intr: &Intrinsics, px: &PixelFrame) -> Frame {
        let mut now = ArrayBearings::new();
        for p in &px.points {
            match intr.undistort_pixel(p[0], p[1]) {
                Some((x, y)) => now.push(bearings_of_normalized(x, y)),
                None => self.rejected_pixels += 1,
            }
        }
        self.process_bearings(px.t_capture, px.seq, &now)
    }

    /// Bearings already computed (e.g. by OpenCV's `undistortPoints`).
    pub fn process_bearings(&mut self, t: f64, seq: u64, now: &[(f64, f64)]) -> Frame {
        let prev = self
            .prev
            .as_ref()
            .filter(|(tp, _)| t > *tp && t - *tp <= self.max_dt);
        let mut frame = Frame {
            t_capture: t,
            seq,
            detections: Default::default(),
            rate_interval: prev.map(|(tp, _)| t - tp),
        };
        for (i, &(az, dep)) in now.iter().enumerate() {
            let mut rate = None;
            if let Some((tp, pb)) = prev {
                let dt = t - tp;
                let dist = |b: &(f64, f64)| ((b.0 - az).powi(2) + (b.1 - dep).powi(2)).sqrt();
                // Nearest previous light, and it must be mutual and unambiguous.
                let mut best = (f64::INFINITY, usize::MAX);
                let mut second = f64::INFINITY;
                for (j, b) in pb.iter().enumerate() {
                    let d = dist(b);
                    if d < best.0 {
                        second = best.0;
                        best = (d, j);
                    } else if d < second {
                        second = d;
                    }
                }
                if best.0 < self.gate && second > 2.0 * best.0 {
                    let b = pb[best.1];
                    let back = now
                        .iter()
                        .enumerate()
                        .map(|(k, c)| (((c.0 - b.0).powi(2) + (c.1 - b.1).powi(2)).sqrt(), k))
                        .fold(
                            (f64::INFINITY, usize::MAX),
                            |a, c| if c.0 < a.0 { c } else { a },
                        );
                    if back.1 == i {
                        rate = Some([(az - b.0) / dt, (dep - b.1) / dt]);
                    }
                }
            }
            frame.detections.push(Detection {
                azimuth: az,
                depression: dep,
                rate,
                size_rad: None,
            });
        }
        self.prev = Some((t, now.iter().copied().collect()));
        frame
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn intr() -> Intrinsics {
        Intrinsics {
            width: 752,
            height: 480,
            fx: 300.0,
            fy: 300.0,
            cx: 375.5,
            cy: 239.5,
            distortion: [-0.28, 0.09, 0.001, -0.0005, -0.012],
        }
    }

    #[test]
    fn undistort_inverts_distort() {
        let c = intr();
        for &(x, y) in &[(0.0, 0.0), (0.5, -0.3), (-1.0, 0.6), (0.9, 0.7)] {
            let p = c.project_normalized(x, y);
            let (ux, uy) = c.undistort_pixel(p[0], p[1]).unwrap();
            assert!(
                (ux - x).abs() < 1e-10 && (uy - y).abs() < 1e-10,
                "{x},{y} -> {ux},{uy}"
            );
        }
    }

    #[test]
    fn tracker_forms_rates() {
        let mut t = BearingTracker::new(0.1, 0.1);
        let f1 = t.process_bearings(0.0, 0, &[(0.1, 0.2), (-0.3, 0.0)]);
        assert!(f1.detections.iter().all(|d| d.rate.is_none()));
        let f2 = t.process_bearings(0.02, 1, &[(-0.29, 0.0), (0.11, 0.19)]);
        let r = f2.detections[1].rate.unwrap();
        assert!((r[0] - 0.5).abs() < 1e-9 && (r[1] + 0.5).abs() < 1e-9);
        assert!((f2.detections[0].rate.unwrap()[0] - 0.5).abs() < 1e-9);
    }
}
