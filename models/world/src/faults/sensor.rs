//! The camera and IMU faults of a plan, applied to samples and frames deterministically for a
//! seed ([`SensorFaults`]), with the counts of what they did.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson};
use serde::Serialize;

use deckland_flight::types::{ImuSample, MAX_DETECTIONS, MAX_MARKERS, PixelFrame};

use super::plan::{FaultKind, FaultPlan};

#[derive(Clone, Debug)]
enum CameraEffect {
    Dropout,
    /// Bit `i` set: marker `i` occluded.
    Occlusion(u8),
    Spurious(Poisson<f64>),
}

#[derive(Clone, Copy, Debug)]
enum ImuEffect {
    Nan,
    Spike(f64),
}

#[derive(Clone, Debug)]
struct Window<E> {
    start: f64,
    end: f64,
    effect: E,
}

impl<E> Window<E> {
    fn active(&self, t: f64) -> bool {
        t >= self.start && t < self.end
    }
}

/// What [`SensorFaults`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct SensorFaultStats {
    /// IMU samples whose specific force was set to NaN.
    pub imu_nan_samples: u64,
    /// IMU samples that got a spike.
    pub imu_spike_samples: u64,
    /// Frames emptied by a camera dropout.
    pub dropout_frames: u64,
    /// Points removed by camera dropouts.
    pub dropout_points: u64,
    /// Frames captured while at least one marker was occluded.
    pub occluded_frames: u64,
    /// False lights added.
    pub spurious_points: u64,
    /// False lights drawn but not added because the frame was full (`MAX_DETECTIONS`).
    pub spurious_truncated: u64,
}

/// The camera and IMU faults of a plan, applied deterministically for a seed.
///
/// The IMU and the camera draw from separate random streams, so the result depends only on the
/// sequence of samples passed to [`apply_imu`](Self::apply_imu) and the sequence of frames passed
/// to [`apply_frame`](Self::apply_frame), not on how the two interleave: the lockstep runner and
/// the actor application get the same corrupted data.
///
/// Occlusion cannot be applied to a captured frame (its points are unlabelled and shuffled), so
/// the camera capture asks [`occluded_mask`](Self::occluded_mask) (or
/// [`occluded_markers`](Self::occluded_markers)) at the capture time and leaves those markers out
/// of the list it projects; the frame then still goes through `apply_frame`, which counts it.
#[derive(Clone, Debug)]
pub struct SensorFaults {
    camera: Vec<Window<CameraEffect>>,
    imu: Vec<Window<ImuEffect>>,
    imu_rng: ChaCha8Rng,
    camera_rng: ChaCha8Rng,
    stats: SensorFaultStats,
}

impl SensorFaults {
    /// The sensor faults of `plan` (actor faults are ignored). The plan is assumed valid
    /// ([`FaultPlan::validate`]); this never panics on an invalid one: windows with non-finite
    /// times are never active and spurious faults with a mean that is not positive and finite add
    /// nothing.
    pub fn new(plan: &FaultPlan, seed: u64) -> Self {
        let mut camera = Vec::new();
        let mut imu = Vec::new();
        for f in &plan.faults {
            let (start, end) = (f.at, f.end());
            let cam = |effect| Window { start, end, effect };
            let imu_w = |effect| Window { start, end, effect };
            match &f.kind {
                FaultKind::CameraDropout { .. } => camera.push(cam(CameraEffect::Dropout)),
                FaultKind::Occlusion { markers, .. } => {
                    let mask = markers
                        .iter()
                        .filter(|&&m| m < MAX_MARKERS)
                        .fold(0u8, |m, &i| m | (1 << i));
                    camera.push(cam(CameraEffect::Occlusion(mask)));
                }
                FaultKind::Spurious { per_frame, .. } => {
                    if let Ok(p) = Poisson::new(*per_frame) {
                        camera.push(cam(CameraEffect::Spurious(p)));
                    }
                }
                FaultKind::ImuNan { .. } => imu.push(imu_w(ImuEffect::Nan)),
                FaultKind::ImuSpike { magnitude, .. } => {
                    imu.push(imu_w(ImuEffect::Spike(*magnitude)))
                }
                FaultKind::Panic {}
                | FaultKind::Hang { .. }
                | FaultKind::Slow { .. }
                | FaultKind::Drop { .. }
                | FaultKind::Delay { .. } => {}
            }
        }
        let mut imu_rng = ChaCha8Rng::seed_from_u64(seed);
        imu_rng.set_stream(1);
        let mut camera_rng = ChaCha8Rng::seed_from_u64(seed);
        camera_rng.set_stream(2);
        SensorFaults {
            camera,
            imu,
            imu_rng,
            camera_rng,
            stats: SensorFaultStats::default(),
        }
    }

    /// No sensor fault in the plan.
    pub fn is_empty(&self) -> bool {
        self.camera.is_empty() && self.imu.is_empty()
    }

    /// What was applied so far.
    pub fn stats(&self) -> &SensorFaultStats {
        &self.stats
    }

    /// Applies the IMU faults active at `s.t`: spikes (each axis of the specific force gets
    /// ±magnitude m/s², each gyro axis ±magnitude rad/s, signs drawn per axis), then NaN (the
    /// specific force becomes NaN, which the estimator must reject).
    pub fn apply_imu(&mut self, s: &mut ImuSample) {
        let t = s.t;
        let mut nan = false;
        let mut spiked = false;
        for w in self.imu.iter().filter(|w| w.active(t)) {
            match w.effect {
                ImuEffect::Nan => nan = true,
                ImuEffect::Spike(m) => {
                    spiked = true;
                    for i in 0..3 {
                        s.specific_force[i] += random_sign(&mut self.imu_rng) * m;
                    }
                    for i in 0..3 {
                        s.gyro[i] += random_sign(&mut self.imu_rng) * m;
                    }
                }
            }
        }
        if spiked {
            self.stats.imu_spike_samples += 1;
        }
        if nan {
            s.specific_force.fill(f64::NAN);
            self.stats.imu_nan_samples += 1;
        }
    }

    /// Markers occluded at `t` (bit `i`: marker `i` of the scenario's marker list). The camera
    /// capture leaves them out before projecting.
    pub fn occluded_mask(&self, t: f64) -> u8 {
        self.camera
            .iter()
            .filter(|w| w.active(t))
            .fold(0, |m, w| match w.effect {
                CameraEffect::Occlusion(o) => m | o,
                _ => m,
            })
    }

    /// The indices of the markers occluded at `t`, ascending; see
    /// [`occluded_mask`](Self::occluded_mask).
    pub fn occluded_markers(&self, t: f64) -> impl Iterator<Item = usize> + use<> {
        let mask = self.occluded_mask(t);
        (0..MAX_MARKERS).filter(move |i| mask & (1 << i) != 0)
    }

    /// Whether a camera dropout is active at `t`.
    pub fn camera_dropout_at(&self, t: f64) -> bool {
        self.camera
            .iter()
            .any(|w| w.active(t) && matches!(w.effect, CameraEffect::Dropout))
    }

    /// Applies the camera faults active at `t_capture` (normally `frame.t_capture`) to a frame of
    /// an image `image_size = (width, height)` px: a dropout empties the frame (and no spurious
    /// light is added); otherwise each active spurious fault adds a Poisson number of lights,
    /// uniform over the image, each at a random position in the point list, never past
    /// `MAX_DETECTIONS` (the excess is counted in `spurious_truncated`). Frames captured during
    /// an occlusion are counted; the occlusion itself is applied at capture, see
    /// [`occluded_mask`](Self::occluded_mask).
    pub fn apply_frame(&mut self, t_capture: f64, frame: &mut PixelFrame, image_size: (u32, u32)) {
        if self.occluded_mask(t_capture) != 0 {
            self.stats.occluded_frames += 1;
        }
        if self.camera_dropout_at(t_capture) {
            self.stats.dropout_frames += 1;
            self.stats.dropout_points += frame.points.len() as u64;
            frame.points.clear();
            return;
        }
        let w = (image_size.0 as f64 - 1.0).max(0.0);
        let h = (image_size.1 as f64 - 1.0).max(0.0);
        for win in self.camera.iter().filter(|win| win.active(t_capture)) {
            let CameraEffect::Spurious(poisson) = &win.effect else {
                continue;
            };
            // Saturating float-to-int conversion.
            let count = poisson.sample(&mut self.camera_rng) as u64;
            for k in 0..count {
                if frame.points.is_full() {
                    self.stats.spurious_truncated += count - k;
                    break;
                }
                let p = [
                    self.camera_rng.random::<f64>() * w,
                    self.camera_rng.random::<f64>() * h,
                ];
                frame.points.push(p);
                let last = frame.points.len() - 1;
                let j = self.camera_rng.random_range(0..=last);
                frame.points.swap(j, last);
                self.stats.spurious_points += 1;
            }
        }
        debug_assert!(frame.points.len() <= MAX_DETECTIONS);
    }
}

fn random_sign(rng: &mut ChaCha8Rng) -> f64 {
    if rng.random::<bool>() { 1.0 } else { -1.0 }
}
