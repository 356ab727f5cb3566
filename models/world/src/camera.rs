//! Geometric camera: projects the deck lights through the mount and the calibrated lens into
//! unlabelled, shuffled pixel centroids with noise, dropouts and spurious lights.
//!
//! A marker at deck point `b` is at `p_h = r_hi·(r_id·b + d − x)` from the vehicle, and
//! `s = r_ch·(p_h − s_c)` in the camera frame (x along the optical axis); its OpenCV normalised
//! coordinates are `(s_y/s_x, s_z/s_x)`.

use arrayvec::ArrayVec;
use nalgebra::Vector3;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Poisson};
use serde::{Deserialize, Serialize};

use super::config_checks::{ConfigError, check, check_non_negative, check_positive};
use super::deck::DeckState;
use super::vehicle::VehicleState;
use deckland_flight::camera::{Intrinsics, Mount, MountConfig};
use deckland_flight::types::{MAX_DETECTIONS, PixelFrame};

/// The simulated camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSimConfig {
    /// Frame rate, Hz.
    #[serde(default = "default_rate_hz")]
    pub rate_hz: f64,
    /// Delay from capture to delivery of a frame, s (applied by the runner).
    #[serde(default)]
    pub latency_s: f64,
    /// Standard deviation of the centroid noise on each pixel axis, px.
    #[serde(default = "default_pixel_noise")]
    pub pixel_noise: f64,
    /// Lens calibration.
    pub intrinsics: Intrinsics,
    /// Camera position and tilt on the vehicle.
    pub mount: MountConfig,
    /// Farthest light detected, m.
    #[serde(default = "default_max_range")]
    pub max_range: f64,
    /// Mean number of false lights per frame (Poisson), uniform over the image.
    #[serde(default)]
    pub spurious_per_frame: f64,
    /// Probability that a visible light is missed.
    #[serde(default)]
    pub dropout_prob: f64,
    /// Probability that a whole frame is lost (never delivered).
    #[serde(default)]
    pub frame_drop_prob: f64,
}

fn default_rate_hz() -> f64 {
    30.0
}
fn default_pixel_noise() -> f64 {
    0.5
}
fn default_max_range() -> f64 {
    50.0
}

impl CameraSimConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_positive("camera.rate_hz", self.rate_hz)?;
        check_non_negative(&[
            ("camera.latency_s", self.latency_s),
            ("camera.pixel_noise", self.pixel_noise),
            ("camera.spurious_per_frame", self.spurious_per_frame),
        ])?;
        check_positive("camera.max_range", self.max_range)?;
        check(
            (0.0..=1.0).contains(&self.dropout_prob),
            "camera.dropout_prob",
            self.dropout_prob,
            "must be in [0, 1]",
        )?;
        check(
            (0.0..1.0).contains(&self.frame_drop_prob),
            "camera.frame_drop_prob",
            self.frame_drop_prob,
            "must be in [0, 1)",
        )?;
        let i = &self.intrinsics;
        check(
            i.width > 0,
            "camera.intrinsics.width",
            i.width as f64,
            "must be positive",
        )?;
        check(
            i.height > 0,
            "camera.intrinsics.height",
            i.height as f64,
            "must be positive",
        )?;
        check_positive("camera.intrinsics.fx", i.fx)?;
        check_positive("camera.intrinsics.fy", i.fy)?;
        super::config_checks::check_finite("camera.intrinsics.cx", &[i.cx, i.cy])?;
        super::config_checks::check_finite("camera.intrinsics.distortion", &i.distortion)?;
        super::config_checks::check_finite("camera.mount.position", &self.mount.position)?;
        super::config_checks::check_finite("camera.mount.tilt_deg", &self.mount.tilt_deg)
    }
}

/// The geometric camera; the config is assumed valid ([`CameraSimConfig::validate`]).
#[derive(Clone, Debug)]
pub struct GeometricCamera {
    cfg: CameraSimConfig,
    mount: Mount,
    /// Largest normalised radius where the radial distortion is still monotonic: beyond it a
    /// point could fold back into the image.
    valid_radius: f64,
    noise: Option<Normal<f64>>,
    spurious: Option<Poisson<f64>>,
    rng: ChaCha8Rng,
}

impl GeometricCamera {
    pub fn new(cfg: CameraSimConfig, seed: u64) -> Self {
        let mount = Mount::from(&cfg.mount);
        let noise = (cfg.pixel_noise > 0.0)
            .then(|| Normal::new(0.0, cfg.pixel_noise).ok())
            .flatten();
        let spurious = (cfg.spurious_per_frame > 0.0)
            .then(|| Poisson::new(cfg.spurious_per_frame).ok())
            .flatten();
        GeometricCamera {
            valid_radius: monotonic_radius(&cfg.intrinsics),
            mount,
            noise,
            spurious,
            cfg,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    pub fn config(&self) -> &CameraSimConfig {
        &self.cfg
    }

    pub fn mount(&self) -> &Mount {
        &self.mount
    }

    /// The marker at deck point `b_d` in the camera frame, `s` of (16), m.
    pub fn marker_in_camera(
        &self,
        vehicle: &VehicleState,
        deck: &DeckState,
        b_d: &Vector3<f64>,
    ) -> Vector3<f64> {
        let p_h = vehicle
            .attitude
            .inverse_transform_vector(&(deck.point_position(b_d) - vehicle.position));
        self.mount.r_ch * (p_h - self.mount.s_c)
    }

    /// Noise-free normalised coordinates of a marker, `None` when it is behind the camera,
    /// beyond range, seen from under the deck, or where the lens model folds over.
    pub fn true_normalized(
        &self,
        vehicle: &VehicleState,
        deck: &DeckState,
        b_d: &Vector3<f64>,
    ) -> Option<[f64; 2]> {
        let s = self.marker_in_camera(vehicle, deck, b_d);
        if s.x <= 1e-3 || s.norm() > self.cfg.max_range {
            return None;
        }
        // The camera must be above the plane of the light (deck axes, z down).
        let camera_ned = vehicle.position + vehicle.attitude * self.mount.s_c;
        let camera_deck = deck.r_id.tr_mul(&(camera_ned - deck.position));
        if camera_deck.z >= b_d.z {
            return None;
        }
        let n = [s.y / s.x, s.z / s.x];
        (n[0].hypot(n[1]) <= self.valid_radius).then_some(n)
    }

    /// Noise-free pixel of a marker, `None` when not visible or outside the image.
    pub fn true_pixel(
        &self,
        vehicle: &VehicleState,
        deck: &DeckState,
        b_d: &Vector3<f64>,
    ) -> Option<[f64; 2]> {
        let [x, y] = self.true_normalized(vehicle, deck, b_d)?;
        let p = self.cfg.intrinsics.project_normalized(x, y);
        self.cfg.intrinsics.in_image(&p).then_some(p)
    }

    /// One frame captured at `t`: the visible markers with noise, minus dropouts, plus spurious
    /// lights, in random order. At most [`MAX_DETECTIONS`] points.
    pub fn capture(
        &mut self,
        t: f64,
        seq: u64,
        vehicle: &VehicleState,
        deck: &DeckState,
        markers_deck: &[Vector3<f64>],
    ) -> PixelFrame {
        let mut points = ArrayVec::<[f64; 2], MAX_DETECTIONS>::new();
        let intr = self.cfg.intrinsics;
        for b in markers_deck {
            let Some([x, y]) = self.true_normalized(vehicle, deck, b) else {
                continue;
            };
            if self.cfg.dropout_prob > 0.0 && self.rng.random_bool(self.cfg.dropout_prob) {
                continue;
            }
            let mut p = intr.project_normalized(x, y);
            if let Some(noise) = &self.noise {
                p[0] += noise.sample(&mut self.rng);
                p[1] += noise.sample(&mut self.rng);
            }
            if intr.in_image(&p) && points.try_push(p).is_err() {
                break;
            }
        }
        if let Some(poisson) = &self.spurious {
            let count = poisson.sample(&mut self.rng) as usize;
            let (w, h) = (intr.width as f64 - 1.0, intr.height as f64 - 1.0);
            for _ in 0..count {
                let p = [self.rng.random::<f64>() * w, self.rng.random::<f64>() * h];
                if points.try_push(p).is_err() {
                    break;
                }
            }
        }
        points.shuffle(&mut self.rng);
        PixelFrame {
            t_capture: t,
            seq,
            points,
        }
    }
}

/// First normalised radius where `r·(1 + k1 r² + k2 r⁴ + k3 r⁶)` stops increasing (searched to
/// r = 10, i.e. 84° off axis); tangential terms are small and ignored.
fn monotonic_radius(intr: &Intrinsics) -> f64 {
    let [k1, k2, _, _, k3] = intr.distortion;
    let slope = |r: f64| {
        let r2 = r * r;
        1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2 + 7.0 * k3 * r2 * r2 * r2
    };
    let step = 1e-3;
    let mut r = 0.0;
    while r < 10.0 {
        if slope(r + step) <= 0.0 {
            return r;
        }
        r += step;
    }
    f64::INFINITY
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{still_deck, table3_markers as markers};
    use deckland_flight::camera::bearings_of_normalized;
    use deckland_flight::frames::euler_to_r;
    use nalgebra::UnitQuaternion;

    fn config() -> CameraSimConfig {
        CameraSimConfig {
            rate_hz: 30.0,
            latency_s: 0.03,
            pixel_noise: 0.0,
            intrinsics: Intrinsics {
                width: 752,
                height: 480,
                fx: 300.0,
                fy: 300.0,
                cx: 375.5,
                cy: 239.5,
                distortion: [-0.28, 0.09, 0.001, -0.0005, -0.012],
            },
            mount: MountConfig {
                position: [0.05, 0.0, 0.08],
                tilt_deg: [0.0; 3],
            },
            max_range: 30.0,
            spurious_per_frame: 0.0,
            dropout_prob: 0.0,
            frame_drop_prob: 0.0,
        }
    }

    #[test]
    fn marker_below_the_camera_is_at_the_principal_point() {
        let cfg = config();
        cfg.validate().unwrap();
        let cam = GeometricCamera::new(cfg.clone(), 0);
        let s_c = Vector3::from(cfg.mount.position);
        // Vehicle level, 2 m above the deck, camera right above the deck point b.
        let b = Vector3::new(0.3, -0.2, 0.0);
        let vehicle = VehicleState::at_rest(b - s_c + Vector3::new(0.0, 0.0, -2.0), 0.0);
        let p = cam.true_pixel(&vehicle, &still_deck(), &b).unwrap();
        assert!(
            (p[0] - 375.5).abs() < 1e-9 && (p[1] - 239.5).abs() < 1e-9,
            "{p:?}"
        );
    }

    /// Bearings computed by hand for a rolled, yawed vehicle over a rolled deck.
    #[test]
    fn projection_agrees_with_bearings_by_hand() {
        let mut cfg = config();
        cfg.intrinsics.distortion = [0.0; 5];
        cfg.mount.tilt_deg = [0.0, 0.0, 0.0];
        let cam = GeometricCamera::new(cfg.clone(), 0);
        let (roll, yaw) = (0.1, 0.5);
        let vehicle = VehicleState {
            position: Vector3::new(0.4, 0.1, -3.0),
            attitude: UnitQuaternion::from_euler_angles(roll, 0.0, yaw),
            ..VehicleState::at_rest(Vector3::zeros(), 0.0)
        };
        let mut deck = still_deck();
        deck.r_id = euler_to_r(0.05, -0.03, 0.2);
        for b in markers() {
            // By hand: relative position in NED, rotate into body (Rx(−φ)·Rz(−ψ)), remove the
            // camera offset, then the down-looking camera has x = body z, y = body y, z = −body x.
            let d = deck.r_id * b - vehicle.position;
            let (sy, cy) = yaw.sin_cos();
            let d1 = Vector3::new(cy * d.x + sy * d.y, -sy * d.x + cy * d.y, d.z);
            let (sr, cr) = roll.sin_cos();
            let p_h = Vector3::new(d1.x, cr * d1.y + sr * d1.z, -sr * d1.y + cr * d1.z)
                - Vector3::from(cfg.mount.position);
            let s = Vector3::new(p_h.z, p_h.y, -p_h.x);
            let az = (s.y / s.x).atan();
            let dep = (s.z / s.x).atan();
            let [x, y] = cam.true_normalized(&vehicle, &deck, &b).unwrap();
            let (az2, dep2) = bearings_of_normalized(x, y);
            assert!((az - az2).abs() < 1e-12 && (dep - dep2).abs() < 1e-12);
            let p = cam.true_pixel(&vehicle, &deck, &b).unwrap();
            assert!((p[0] - (375.5 + 300.0 * s.y / s.x)).abs() < 1e-9);
            assert!((p[1] - (239.5 + 300.0 * s.z / s.x)).abs() < 1e-9);
        }
    }

    #[test]
    fn invisible_markers_are_dropped() {
        let mut cam = GeometricCamera::new(config(), 0);
        let deck = still_deck();
        let b = Vector3::zeros();
        // Behind: camera looking up (vehicle upside down) above the deck.
        let upside_down = VehicleState {
            attitude: UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
            ..VehicleState::at_rest(Vector3::new(0.0, 0.0, -2.0), 0.0)
        };
        assert!(cam.true_normalized(&upside_down, &deck, &b).is_none());
        // Under the deck, looking at it from below (camera looks down, so flip it up).
        let below = VehicleState {
            attitude: UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
            ..VehicleState::at_rest(Vector3::new(0.0, 0.0, 2.0), 0.0)
        };
        assert!(cam.marker_in_camera(&below, &deck, &b).x > 0.0);
        assert!(cam.true_normalized(&below, &deck, &b).is_none());
        // Out of range.
        let far = VehicleState::at_rest(Vector3::new(0.0, 0.0, -40.0), 0.0);
        assert!(cam.true_normalized(&far, &deck, &b).is_none());
        // Outside the image: far to the side at low height.
        let side = VehicleState::at_rest(Vector3::new(0.0, 3.0, -1.0), 0.0);
        assert!(cam.true_pixel(&side, &deck, &b).is_none());
        let f = cam.capture(1.0, 3, &side, &deck, &markers());
        assert!(f.points.is_empty());
        assert_eq!((f.t_capture, f.seq), (1.0, 3));
    }

    /// A strongly barrel-distorted lens folds far off-axis points back into the image; those
    /// are rejected.
    #[test]
    fn lens_fold_over_is_rejected() {
        let cfg = config();
        let cam = GeometricCamera::new(cfg.clone(), 0);
        let r = cam.valid_radius;
        assert!(r.is_finite() && r > 1.0, "{r}");
        let intr = cfg.intrinsics;
        // Beyond the radius, the projected pixel moves back toward the centre.
        let (a, b) = (
            intr.project_normalized(r, 0.0),
            intr.project_normalized(r + 0.5, 0.0),
        );
        assert!(b[0] < a[0]);
    }

    #[test]
    fn output_is_shuffled_but_the_set_is_right() {
        let mut cfg = config();
        cfg.pixel_noise = 0.0;
        let mut cam = GeometricCamera::new(cfg, 4);
        let deck = still_deck();
        let vehicle = VehicleState::at_rest(Vector3::new(0.0, 0.0, -1.5), 0.0);
        let mut truth: Vec<[f64; 2]> = markers()
            .iter()
            .map(|b| cam.true_pixel(&vehicle, &deck, b).unwrap())
            .collect();
        let mut first_seen = std::collections::HashSet::new();
        for seq in 0..50 {
            let f = cam.capture(seq as f64 / 30.0, seq, &vehicle, &deck, &markers());
            assert_eq!(f.points.len(), 4);
            let i = truth.iter().position(|p| *p == f.points[0]).unwrap();
            first_seen.insert(i);
            let mut got: Vec<[f64; 2]> = f.points.to_vec();
            got.sort_by(|a, b| a.partial_cmp(b).unwrap());
            truth.sort_by(|a, b| a.partial_cmp(b).unwrap());
            assert_eq!(got, truth);
        }
        assert_eq!(first_seen.len(), 4, "every marker comes first sometimes");
    }

    #[test]
    fn noise_dropouts_and_spurious_lights() {
        let mut cfg = config();
        cfg.pixel_noise = 0.8;
        cfg.dropout_prob = 0.25;
        cfg.spurious_per_frame = 1.5;
        let mut cam = GeometricCamera::new(cfg.clone(), 8);
        let deck = still_deck();
        let vehicle = VehicleState::at_rest(Vector3::new(0.0, 0.0, -1.5), 0.0);
        let truth: Vec<[f64; 2]> = markers()
            .iter()
            .map(|b| cam.true_pixel(&vehicle, &deck, b).unwrap())
            .collect();
        let frames = 4000;
        let (mut near, mut far, mut err2) = (0usize, 0usize, 0.0);
        for seq in 0..frames {
            let f = cam.capture(0.0, seq, &vehicle, &deck, &markers());
            for p in &f.points {
                let d2 = truth
                    .iter()
                    .map(|q| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2))
                    .fold(f64::INFINITY, f64::min);
                // A spurious light lands within 5 px of a marker with probability ~4e-4.
                if d2 < 25.0 {
                    near += 1;
                    err2 += d2;
                } else {
                    far += 1;
                }
            }
        }
        let nf = frames as f64;
        let kept = near as f64 / (4.0 * nf);
        assert!((kept - 0.75).abs() < 0.02, "kept {kept}");
        assert!(
            (far as f64 / nf - 1.5).abs() < 0.1,
            "spurious {}",
            far as f64 / nf
        );
        let sigma = (err2 / (2.0 * near as f64)).sqrt();
        assert!((sigma / 0.8 - 1.0).abs() < 0.05, "sigma {sigma}");
        // Same seed, same frames.
        let mut a = GeometricCamera::new(cfg.clone(), 2);
        let mut b = GeometricCamera::new(cfg, 2);
        assert_eq!(
            a.capture(0.0, 0, &vehicle, &deck, &markers()),
            b.capture(0.0, 0, &vehicle, &deck, &markers())
        );
    }
}
