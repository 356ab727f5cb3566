//! The short history of IMU samples and states the estimator fuses late frames into, and the
//! doubt a disturbed IMU adds to it.

use nalgebra::{Matrix3, SMatrix, Vector3};

use crate::deck_model::{FilterMatrix, FilterVector, NF, ProcessInput, VEL_INERTIAL};
use crate::frames::{euler_rates_matrix, euler_to_r, skew};
use crate::types::{ATT, ImuSample, POS};
/// IMU samples kept for latency compensation (0.8 s at 200 Hz).
pub const HISTORY: usize = 160;

#[derive(Clone, Copy, Debug)]
pub(super) struct Entry {
    pub(super) imu: ImuSample,
    pub(super) input: ProcessInput,
    pub(super) r_hi: Matrix3<f64>,
    pub(super) state: Option<(FilterVector, FilterMatrix)>,
    /// How much this sample's interval is doubted (an IMU disturbance), if at all.
    pub(super) doubt: Option<ImuDoubt>,
}

/// The variance a disturbed IMU may have added over one sample's interval: of the rotation the
/// gyro's error integrates to (rad²) and of the velocity the accelerometer's does ((m/s)²).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct ImuDoubt {
    pub(super) gyro_var: f64,
    pub(super) accel_var: f64,
}

/// An IMU disturbance in progress: samples refused as spikes say the sensor is not reading the
/// motion, and the samples accepted between them (each within the step gate of the last) may be
/// off by as much, all the same way (a spike under the gate from the last clean sample is
/// accepted, and becomes the reference the next are judged by). From `since` (the last sample
/// before the first refusal, itself suspect) until `IMU_QUIET_S` after the last refusal, the
/// error is modelled as a constant rate and specific-force offset of σ = half the largest step
/// refused (a spike of ±m steps by 2m), so the rotation and velocity it integrates to grow as
/// σ·t, and the covariance with them: the lights' gate widens to take the lights again.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Disturbance {
    pub(super) since: f64,
    pub(super) last_refusal: f64,
    pub(super) sigma_gyro: f64,
    pub(super) sigma_accel: f64,
    /// The σ (gyro, accelerometer) the accepted samples so far were doubted with.
    pub(super) applied: (f64, f64),
}

/// An IMU disturbance ends this long after its last refused sample, s.
pub(super) const IMU_QUIET_S: f64 = 0.05;

/// A fixed-capacity ring of history entries, oldest first.
#[derive(Clone, Debug)]
pub(super) struct History {
    pub(super) buf: Box<[Option<Entry>; HISTORY]>,
    pub(super) head: usize,
    pub(super) len: usize,
}

impl History {
    pub(super) fn new() -> Self {
        History {
            buf: Box::new([None; HISTORY]),
            head: 0,
            len: 0,
        }
    }
    pub(super) fn get(&self, i: usize) -> &Entry {
        self.buf[(self.head + i) % HISTORY]
            .as_ref()
            .expect("entry within len")
    }
    pub(super) fn get_mut(&mut self, i: usize) -> &mut Entry {
        self.buf[(self.head + i) % HISTORY]
            .as_mut()
            .expect("entry within len")
    }
    pub(super) fn push(&mut self, e: Entry) {
        if self.len == HISTORY {
            self.head = (self.head + 1) % HISTORY;
            self.len -= 1;
        }
        self.buf[(self.head + self.len) % HISTORY] = Some(e);
        self.len += 1;
    }
    pub(super) fn last(&self) -> Option<&Entry> {
        (self.len > 0).then(|| self.get(self.len - 1))
    }
    /// Index of the last entry with `t ≤ time`.
    pub(super) fn index_at(&self, time: f64) -> Option<usize> {
        (0..self.len).rev().find(|&i| self.get(i).imu.t <= time)
    }
    /// The mean gyro over `[t0, t1]`: each sample holds over the interval it is the mean of
    /// (since the previous sample); from as much of `[t0, t1]` as the history covers, `None` if
    /// it covers none of it.
    pub(super) fn mean_gyro(&self, t0: f64, t1: f64) -> Option<Vector3<f64>> {
        let (mut sum, mut span) = (Vector3::zeros(), 0.0);
        for i in 1..self.len {
            let (a, b) = (self.get(i - 1).imu.t, self.get(i).imu.t);
            let overlap = b.min(t1) - a.max(t0);
            if overlap > 0.0 {
                sum += self.get(i).imu.gyro * overlap;
                span += overlap;
            }
        }
        (span > 0.0).then(|| sum / span)
    }

    pub(super) fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    pub(super) fn clear_states(&mut self) {
        for i in 0..self.len {
            self.get_mut(i).state = None;
        }
    }
}

/// Adds `fraction` of a sample interval's doubt to the covariance `p` at the state `x`: a rate
/// error `δω` moves `r` by `r × δω`, `Θ` by `−E·R_hdᵀ·δω` ((13)) and `v` by `v × δω` per unit
/// time, and a specific-force error moves `v` by `−δf` ((11)); each is added with the variance
/// the disturbance grew by over the interval.
pub(super) fn add_doubt(p: &mut FilterMatrix, x: &FilterVector, d: &ImuDoubt, fraction: f64) {
    if !(fraction.is_finite() && fraction > 0.0) {
        return;
    }
    let r = x.fixed_rows::<3>(POS).into_owned();
    let v = x.fixed_rows::<3>(VEL_INERTIAL).into_owned();
    let (phi, theta, psi) = (x[ATT], x[ATT + 1], x[ATT + 2]);
    let mut g = SMatrix::<f64, NF, 3>::zeros();
    g.fixed_view_mut::<3, 3>(POS, 0).copy_from(&skew(&r));
    g.fixed_view_mut::<3, 3>(ATT, 0)
        .copy_from(&-(euler_rates_matrix(phi, theta) * euler_to_r(phi, theta, psi).transpose()));
    g.fixed_view_mut::<3, 3>(VEL_INERTIAL, 0)
        .copy_from(&skew(&v));
    *p += g * g.transpose() * (d.gyro_var * fraction);
    for i in 0..3 {
        p[(VEL_INERTIAL + i, VEL_INERTIAL + i)] += d.accel_var * fraction;
    }
}
