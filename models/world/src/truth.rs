//! The simulated truth the flight is scored against: the true relative state (1), estimate
//! errors and NEES, and the seeds of a run's independent random streams.

use nalgebra::Vector3;

use deckland_flight::frames::{quat_to_r, r_to_euler, wrap_pi};
use deckland_flight::types::{ATT, NX, StateVector};

use super::deck::DeckState;
use super::vehicle::VehicleState;

/// Seeds of the independent random streams of one run: 1 deck, 2 start, 3 wind, 4 IMU,
/// 5 camera, 6 sensor faults, 7 rendering.
pub fn stream_seed(seed: u64, stream: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(stream.wrapping_mul(0xD1B5_4A32_D192_ED03))
        ^ stream
}

/// The true relative deck state (1) of a vehicle over a deck.
pub fn true_relative_state(v: &VehicleState, d: &DeckState) -> StateVector {
    let r_hi = quat_to_r(&v.attitude).transpose();
    let r = r_hi * (d.position - v.position);
    let att = r_to_euler(&(r_hi * d.r_id));
    let r_dot = -v.omega.cross(&r) + r_hi * (d.velocity - v.velocity);
    let mut x = StateVector::zeros();
    x.fixed_rows_mut::<3>(0).copy_from(&r);
    x.fixed_rows_mut::<3>(3).copy_from(&att);
    x.fixed_rows_mut::<3>(6).copy_from(&r_dot);
    x.fixed_rows_mut::<3>(9).copy_from(&d.omega);
    x
}

/// Estimate minus truth, angles wrapped.
pub fn state_error(est: &StateVector, truth: &StateVector) -> StateVector {
    let mut e = est - truth;
    for i in ATT..ATT + 3 {
        e[i] = wrap_pi(e[i]);
    }
    e
}

/// Rotation angle between two relative attitudes (Euler triples), rad.
pub fn attitude_error(est: &Vector3<f64>, truth: &Vector3<f64>) -> f64 {
    use deckland_flight::frames::euler_to_r;
    let d = euler_to_r(est.x, est.y, est.z).transpose() * euler_to_r(truth.x, truth.y, truth.z);
    ((d.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
}

pub(crate) fn nees(err: &StateVector, p: &nalgebra::SMatrix<f64, NX, NX>) -> Option<f64> {
    let c = p.cholesky()?;
    Some(err.dot(&c.solve(err)))
}
