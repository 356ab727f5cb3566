//! Unscented Kalman filter over static sizes, with no heap allocation.
//!
//! * Time update: scaled sigma points of the state augmented with the process noise (the noise
//!   enters the transition non-additively), pushed through a transition the caller supplies
//!   (the deck model integrates with RK4).
//! * Measurement update split as a priori → innovation → a posteriori: [`Ukf::predict_measurement`]
//!   gives the predicted measurement, its covariance and the cross covariance for up to `M` rows;
//!   the caller may [`Innovation::select`] the rows it associates, then [`Ukf::correct`] fuses them.
//! * The covariance is kept symmetric; a failed Cholesky factorisation is counted and repaired
//!   (jitter, then eigenvalue clamping), never a panic.

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// Most sigma points any filter here uses (`2L + 1` for an augmented dimension `L ≤ 31`).
pub const MAX_SIGMA: usize = 63;

/// Scaled unscented transform parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UkfParams {
    pub alpha: f64,
    pub beta: f64,
    pub kappa: f64,
}

impl Default for UkfParams {
    fn default() -> Self {
        UkfParams {
            alpha: 0.5,
            beta: 2.0,
            kappa: 0.0,
        }
    }
}

/// Weights of the scaled unscented transform in `l` dimensions.
#[derive(Clone, Copy, Debug)]
pub struct Weights {
    pub gamma: f64,
    pub wm0: f64,
    pub wc0: f64,
    pub wi: f64,
}

impl Weights {
    pub fn new(p: &UkfParams, l: usize) -> Self {
        let l = l as f64;
        let lambda = p.alpha * p.alpha * (l + p.kappa) - l;
        let wm0 = lambda / (l + lambda);
        Weights {
            gamma: (l + lambda).sqrt(),
            wm0,
            wc0: wm0 + 1.0 - p.alpha * p.alpha + p.beta,
            wi: 0.5 / (l + lambda),
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UkfError {
    #[error("non-finite value in the {0}")]
    NonFinite(&'static str),
    #[error("innovation covariance is not positive definite")]
    InnovationNotPd,
    #[error("measurement has {0} rows, more than the filter's {1}")]
    TooManyRows(usize, usize),
    #[error("unscented transform parameters give a non-positive spread (L + λ ≤ 0)")]
    BadParams,
}

/// Counters a flight log reports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct UkfStats {
    pub predictions: u64,
    pub updates: u64,
    /// Cholesky factorisations of the state covariance that failed on the first try.
    pub cholesky_failures: u64,
    /// Of those, the ones that needed an eigenvalue repair (jitter was not enough).
    pub covariance_repairs: u64,
}

/// Which state components are angles (residuals and means wrap at ±π).
pub type AngleMask<const N: usize> = [bool; N];

/// The predicted measurement for the rows `0..m` of an `M`-row buffer.
#[derive(Clone, Copy, Debug)]
pub struct Innovation<const N: usize, const M: usize> {
    pub m: usize,
    pub z_hat: SVector<f64, M>,
    /// Covariance of the predicted measurement (without measurement noise).
    pub s: SMatrix<f64, M, M>,
    pub p_xz: SMatrix<f64, N, M>,
}

impl<const N: usize, const M: usize> Innovation<N, M> {
    /// The rows `rows` of this prediction, compacted to the front, in that order.
    pub fn select(&self, rows: &[usize]) -> Result<Self, UkfError> {
        if rows.len() > M {
            return Err(UkfError::TooManyRows(rows.len(), M));
        }
        let mut out = Innovation {
            m: rows.len(),
            z_hat: SVector::zeros(),
            s: SMatrix::zeros(),
            p_xz: SMatrix::zeros(),
        };
        for (i, &ri) in rows.iter().enumerate() {
            out.z_hat[i] = self.z_hat[ri];
            for (j, &rj) in rows.iter().enumerate() {
                out.s[(i, j)] = self.s[(ri, rj)];
            }
            for r in 0..N {
                out.p_xz[(r, i)] = self.p_xz[(r, ri)];
            }
        }
        Ok(out)
    }
}

/// Result of a fused measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correction {
    pub m: usize,
    /// Normalised innovation squared.
    pub nis: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ukf<const N: usize> {
    pub x: SVector<f64, N>,
    pub p: SMatrix<f64, N, N>,
    pub params: UkfParams,
    #[serde(with = "array_serde")]
    pub angles: AngleMask<N>,
    /// Order in which the covariance is factorised: the sigma-point offsets are the columns of
    /// `Πᵀ·chol(Π·P·Πᵀ)`. A transition that is separable can place the states that the others
    /// do not depend on last, so that their offsets leave the others untouched (any square root
    /// gives a valid unscented transform).
    #[serde(with = "array_serde")]
    pub factor_order: [usize; N],
    pub stats: UkfStats,
}

mod array_serde {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    pub fn serialize<S: Serializer, T: Serialize, const N: usize>(
        m: &[T; N],
        s: S,
    ) -> Result<S::Ok, S::Error> {
        s.collect_seq(m.iter())
    }
    pub fn deserialize<'de, D: Deserializer<'de>, T: Deserialize<'de>, const N: usize>(
        d: D,
    ) -> Result<[T; N], D::Error> {
        let v: Vec<T> = Vec::deserialize(d)?;
        v.try_into()
            .map_err(|_| serde::de::Error::custom("array length"))
    }
}

fn wrap(a: f64) -> f64 {
    super::frames::wrap_pi(a)
}

impl<const N: usize> Ukf<N> {
    pub fn new(
        x: SVector<f64, N>,
        p: SMatrix<f64, N, N>,
        params: UkfParams,
        angles: AngleMask<N>,
    ) -> Self {
        Ukf {
            x,
            p,
            params,
            angles,
            factor_order: std::array::from_fn(|i| i),
            stats: UkfStats::default(),
        }
    }

    fn residual(&self, a: &SVector<f64, N>, b: &SVector<f64, N>) -> SVector<f64, N> {
        let mut d = a - b;
        for i in 0..N {
            if self.angles[i] {
                d[i] = wrap(d[i]);
            }
        }
        d
    }

    fn wrap_state(&mut self) {
        for i in 0..N {
            if self.angles[i] {
                self.x[i] = wrap(self.x[i]);
            }
        }
    }

    /// The factor order of [`Ukf::factor_order`]; must be a permutation of `0..N`.
    pub fn with_factor_order(mut self, order: [usize; N]) -> Self {
        let mut seen = [false; N];
        for &i in &order {
            assert!(i < N && !seen[i], "factor order must be a permutation");
            seen[i] = true;
        }
        self.factor_order = order;
        self
    }

    /// Square root `S` of `P` (`S·Sᵀ = P`) in the factor order, repairing `P` if it has lost
    /// positive definiteness.
    fn sqrt_p(&mut self) -> SMatrix<f64, N, N> {
        let ord = self.factor_order;
        let mut pp = SMatrix::<f64, N, N>::from_fn(|i, j| {
            0.5 * (self.p[(ord[i], ord[j])] + self.p[(ord[j], ord[i])])
        });
        let l = cholesky_repaired(&mut pp, &mut self.stats);
        let mut s = SMatrix::<f64, N, N>::zeros();
        for i in 0..N {
            for j in 0..N {
                self.p[(ord[i], ord[j])] = pp[(i, j)];
                s[(ord[i], j)] = l[(i, j)];
            }
        }
        s
    }

    /// Time update with noise `w` of covariance `diag(q_w)`, augmented into the sigma points.
    /// `transition(x, w)` maps a state and a noise sample to the next state.
    pub fn predict<const W: usize>(
        &mut self,
        q_w: &SVector<f64, W>,
        mut transition: impl FnMut(&SVector<f64, N>, &SVector<f64, W>) -> SVector<f64, N>,
    ) -> Result<(), UkfError> {
        let l = N + W;
        assert!(2 * l < MAX_SIGMA, "filter too large for MAX_SIGMA");
        let wt = Weights::new(&self.params, l);
        if !(wt.gamma.is_finite() && wt.gamma > 0.0) {
            return Err(UkfError::BadParams);
        }
        if !q_w.iter().all(|v| v.is_finite() && *v >= 0.0) {
            return Err(UkfError::NonFinite("process noise"));
        }
        let sp = self.sqrt_p();
        let mut pts = [SVector::<f64, N>::zeros(); MAX_SIGMA];
        let w0 = SVector::<f64, W>::zeros();
        pts[0] = transition(&self.x, &w0);
        for j in 0..N {
            let d = sp.column(j) * wt.gamma;
            pts[1 + 2 * j] = transition(&(self.x + d), &w0);
            pts[2 + 2 * j] = transition(&(self.x - d), &w0);
        }
        for j in 0..W {
            let mut w = w0;
            w[j] = wt.gamma * q_w[j].sqrt();
            pts[1 + 2 * N + 2 * j] = transition(&self.x, &w);
            pts[2 + 2 * N + 2 * j] = transition(&self.x, &(-w));
        }
        let n_pts = 2 * l + 1;
        // Mean relative to the central point so that angles average across ±π.
        let mut mean_dev = SVector::<f64, N>::zeros();
        for p in pts.iter().take(n_pts).skip(1) {
            mean_dev += self.residual(p, &pts[0]);
        }
        let mut x_new = pts[0] + mean_dev * wt.wi;
        for i in 0..N {
            if self.angles[i] {
                x_new[i] = wrap(x_new[i]);
            }
        }
        let d0 = self.residual(&pts[0], &x_new);
        let mut p_new = d0 * d0.transpose() * wt.wc0;
        for p in pts.iter().take(n_pts).skip(1) {
            let d = self.residual(p, &x_new);
            // Lower triangle only; mirrored below.
            p_new.syger(wt.wi, &d, &d, 1.0);
        }
        if !(x_new.iter().all(|v| v.is_finite()) && p_new.iter().all(|v| v.is_finite())) {
            return Err(UkfError::NonFinite("predicted state"));
        }
        self.x = x_new;
        p_new.fill_upper_triangle_with_lower_triangle();
        self.p = p_new;
        self.stats.predictions += 1;
        Ok(())
    }

    /// A priori measurement prediction: `h(x, z)` writes rows `0..m` of `z` for a state `x`.
    pub fn predict_measurement<const M: usize>(
        &mut self,
        m: usize,
        mut h: impl FnMut(&SVector<f64, N>, &mut SVector<f64, M>),
    ) -> Result<Innovation<N, M>, UkfError> {
        if m > M {
            return Err(UkfError::TooManyRows(m, M));
        }
        let wt = Weights::new(&self.params, N);
        let sp = self.sqrt_p();
        let mut xs = [SVector::<f64, N>::zeros(); MAX_SIGMA];
        let mut zs = [SVector::<f64, M>::zeros(); MAX_SIGMA];
        let n_pts = 2 * N + 1;
        xs[0] = self.x;
        for j in 0..N {
            let d = sp.column(j) * wt.gamma;
            xs[1 + 2 * j] = self.x + d;
            xs[2 + 2 * j] = self.x - d;
        }
        for k in 0..n_pts {
            h(&xs[k], &mut zs[k]);
        }
        let mut z_hat = zs[0] * wt.wm0;
        for z in zs.iter().take(n_pts).skip(1) {
            z_hat += z * wt.wi;
        }
        let mut s = SMatrix::<f64, M, M>::zeros();
        let mut p_xz = SMatrix::<f64, N, M>::zeros();
        for k in 0..n_pts {
            let wc = if k == 0 { wt.wc0 } else { wt.wi };
            let dx = self.residual(&xs[k], &self.x);
            let mut dz = SVector::<f64, M>::zeros();
            for i in 0..m {
                dz[i] = zs[k][i] - z_hat[i];
            }
            for j in 0..m {
                let c = wc * dz[j];
                for i in 0..=j {
                    s[(i, j)] += c * dz[i];
                }
                for i in 0..N {
                    p_xz[(i, j)] += c * dx[i];
                }
            }
        }
        for j in 0..m {
            for i in 0..j {
                s[(j, i)] = s[(i, j)];
            }
        }
        for i in m..M {
            z_hat[i] = 0.0;
        }
        if !(z_hat.iter().all(|v| v.is_finite()) && s.iter().all(|v| v.is_finite())) {
            return Err(UkfError::NonFinite("predicted measurement"));
        }
        Ok(Innovation { m, z_hat, s, p_xz })
    }

    /// A posteriori update with measurement `z` (rows `0..inn.m`) of noise variances `r`.
    pub fn correct<const M: usize>(
        &mut self,
        inn: &Innovation<N, M>,
        z: &SVector<f64, M>,
        r: &SVector<f64, M>,
    ) -> Result<Correction, UkfError> {
        let m = inn.m;
        if m == 0 {
            return Ok(Correction { m: 0, nis: 0.0 });
        }
        let mut s = inn.s;
        for i in 0..m {
            s[(i, i)] += r[i];
        }
        let mut l = s;
        if !cholesky_in_place(&mut l, m) {
            return Err(UkfError::InnovationNotPd);
        }
        let mut nu = SVector::<f64, M>::zeros();
        for i in 0..m {
            nu[i] = z[i] - inn.z_hat[i];
        }
        if !nu.iter().all(|v| v.is_finite()) {
            return Err(UkfError::NonFinite("measurement"));
        }
        // a = L⁻¹ν, A = L⁻¹P_xzᵀ: then Kν = Aᵀa, K S Kᵀ = AᵀA, NIS = |a|².
        forward_substitute(&l, m, &mut nu);
        let nis = nu.iter().take(m).map(|v| v * v).sum::<f64>();
        let mut a = SMatrix::<f64, M, N>::zeros();
        for c in 0..N {
            let mut col = SVector::<f64, M>::zeros();
            for i in 0..m {
                col[i] = inn.p_xz[(c, i)];
            }
            forward_substitute(&l, m, &mut col);
            a.set_column(c, &col);
        }
        let mut dx = SVector::<f64, N>::zeros();
        let mut dp = SMatrix::<f64, N, N>::zeros();
        for i in 0..m {
            let row = a.row(i).transpose();
            dx += row * nu[i];
            dp.ger(1.0, &row, &row, 1.0);
        }
        self.x += dx;
        self.wrap_state();
        self.p -= dp;
        self.p = (self.p + self.p.transpose()) * 0.5;
        self.stats.updates += 1;
        Ok(Correction { m, nis })
    }
}

/// Lower Cholesky factor of a symmetric `p`; when `p` has lost positive definiteness it is
/// repaired in place (jitter, then its correlations dropped) and the repair counted.
fn cholesky_repaired<const N: usize>(
    p: &mut SMatrix<f64, N, N>,
    stats: &mut UkfStats,
) -> SMatrix<f64, N, N> {
    if let Some(c) = p.cholesky() {
        return c.l();
    }
    stats.cholesky_failures += 1;
    let scale = p
        .diagonal()
        .iter()
        .fold(0.0f64, |a, v| a.max(v.abs()))
        .max(1e-300);
    for k in [1e-12, 1e-10, 1e-8, 1e-6] {
        let jittered = *p + SMatrix::<f64, N, N>::identity() * (k * scale);
        if let Some(c) = jittered.cholesky() {
            *p = jittered;
            return c.l();
        }
    }
    stats.covariance_repairs += 1;
    let floor = scale * 1e-9;
    *p = SMatrix::from_diagonal(&p.diagonal().map(|v| {
        if v.is_finite() {
            v.abs().max(floor)
        } else {
            scale
        }
    }));
    SMatrix::from_diagonal(&p.diagonal().map(f64::sqrt))
}

/// Cholesky of the leading `m×m` block in place (lower triangle); false if not positive definite.
pub fn cholesky_in_place<const M: usize>(a: &mut SMatrix<f64, M, M>, m: usize) -> bool {
    for j in 0..m {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        a[(j, j)] = d;
        for i in j + 1..m {
            let mut v = a[(i, j)];
            for k in 0..j {
                v -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = v / d;
        }
        for i in 0..j {
            a[(i, j)] = 0.0;
        }
    }
    true
}

/// Solves `L·y = b` in place for the leading `m` rows.
pub fn forward_substitute<const M: usize>(
    l: &SMatrix<f64, M, M>,
    m: usize,
    b: &mut SVector<f64, M>,
) {
    for i in 0..m {
        let mut v = b[i];
        for k in 0..i {
            v -= l[(i, k)] * b[k];
        }
        b[i] = v / l[(i, i)];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Matrix4, Vector2, Vector4};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::StandardNormal;

    /// On a linear-Gaussian system the UKF is the Kalman filter: constant-velocity 2-D target,
    /// noise entering through G (augmented), position measured.
    #[test]
    fn linear_gaussian_matches_kalman_filter() {
        let dt = 0.1;
        let f = Matrix4::new(
            1.0, 0.0, dt, 0.0, //
            0.0, 1.0, 0.0, dt, //
            0.0, 0.0, 1.0, 0.0, //
            0.0, 0.0, 0.0, 1.0,
        );
        let g = SMatrix::<f64, 4, 2>::new(0.5 * dt * dt, 0.0, 0.0, 0.5 * dt * dt, dt, 0.0, 0.0, dt);
        let q = Vector2::new(0.3, 0.2);
        let h = SMatrix::<f64, 2, 4>::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0);
        let r = Vector2::new(0.05, 0.08);
        let x0 = Vector4::new(1.0, -1.0, 0.5, 0.2);
        let p0 = Matrix4::from_diagonal(&Vector4::new(1.0, 2.0, 0.5, 0.3));
        for params in [
            UkfParams::default(),
            UkfParams {
                alpha: 1.0,
                beta: 2.0,
                kappa: 0.0,
            },
        ] {
            let mut ukf = Ukf::new(x0, p0, params, [false; 4]);
            let (mut xk, mut pk) = (x0, p0);
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            for step in 0..200 {
                ukf.predict(&q, |x, w| f * x + g * w).unwrap();
                xk = f * xk;
                pk = f * pk * f.transpose() + g * Matrix2::from_diagonal(&q) * g.transpose();
                let z =
                    Vector2::new(rng.sample(StandardNormal), rng.sample(StandardNormal)) + h * xk;
                let inn = ukf
                    .predict_measurement::<2>(2, |x, out| {
                        let y = h * x;
                        out[0] = y[0];
                        out[1] = y[1];
                    })
                    .unwrap();
                ukf.correct(&inn, &z, &r).unwrap();
                let s = h * pk * h.transpose() + Matrix2::from_diagonal(&r);
                let k = pk * h.transpose() * s.try_inverse().unwrap();
                xk += k * (z - h * xk);
                pk = (Matrix4::identity() - k * h) * pk;
                pk = (pk + pk.transpose()) * 0.5;
                assert!(
                    (ukf.x - xk).norm() < 1e-9,
                    "step {step}: x {}",
                    (ukf.x - xk).norm()
                );
                assert!(
                    (ukf.p - pk).norm() < 1e-9,
                    "step {step}: P {}",
                    (ukf.p - pk).norm()
                );
            }
        }
    }

    /// Any factor order is exact on a linear transition.
    #[test]
    fn factor_order_is_exact_on_linear_systems() {
        let f = Matrix4::new(
            1.0, 0.0, 0.1, 0.0, 0.0, 1.0, 0.0, 0.1, 0.0, 0.0, 1.0, 0.0, 0.3, 0.0, 0.0, 1.0,
        );
        let mut p0 = Matrix4::from_diagonal(&Vector4::new(1.0, 2.0, 0.5, 0.3));
        p0[(0, 2)] = 0.2;
        p0[(2, 0)] = 0.2;
        let mut a = Ukf::new(
            Vector4::new(1.0, 2.0, 3.0, 4.0),
            p0,
            UkfParams::default(),
            [false; 4],
        );
        let mut b = a.with_factor_order([2, 3, 0, 1]);
        let q = Vector2::new(0.1, 0.2);
        let g = SMatrix::<f64, 4, 2>::new(0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0);
        a.predict(&q, |x, w| f * x + g * w).unwrap();
        b.predict(&q, |x, w| f * x + g * w).unwrap();
        assert!((a.x - b.x).norm() < 1e-12 && (a.p - b.p).norm() < 1e-12);
    }

    #[test]
    fn select_compacts_rows() {
        let mut ukf = Ukf::new(
            Vector2::new(1.0, 2.0),
            Matrix2::identity(),
            UkfParams::default(),
            [false; 2],
        );
        let inn = ukf
            .predict_measurement::<3>(3, |x, out| {
                out[0] = x[0];
                out[1] = x[1];
                out[2] = x[0] + x[1];
            })
            .unwrap();
        let sel = inn.select(&[2, 0]).unwrap();
        assert_eq!(sel.m, 2);
        assert!((sel.z_hat[0] - 3.0).abs() < 1e-12 && (sel.z_hat[1] - 1.0).abs() < 1e-12);
        assert!((sel.s[(0, 0)] - 2.0).abs() < 1e-12 && (sel.s[(0, 1)] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn broken_covariance_is_repaired_and_counted() {
        let mut p = Matrix2::new(1.0, 2.0, 2.0, 1.0); // indefinite
        p[(0, 0)] = 1.0;
        let mut ukf = Ukf::new(Vector2::zeros(), p, UkfParams::default(), [false; 2]);
        ukf.predict(&Vector2::new(0.0, 0.0), |x, _w| *x).unwrap();
        assert!(ukf.stats.cholesky_failures >= 1 && ukf.stats.covariance_repairs >= 1);
        assert!(ukf.p.cholesky().is_some());
    }

    #[test]
    fn angle_states_average_across_pi() {
        let x = Vector2::new(std::f64::consts::PI - 0.01, 0.0);
        let mut ukf = Ukf::new(
            x,
            Matrix2::identity() * 0.01,
            UkfParams::default(),
            [true, false],
        );
        ukf.predict(&Vector2::new(0.0, 0.0), |x, _| {
            Vector2::new(x[0] + 0.02, x[1])
        })
        .unwrap();
        assert!(
            (ukf.x[0] - (-std::f64::consts::PI + 0.01)).abs() < 1e-9,
            "{}",
            ukf.x[0]
        );
        assert!((ukf.p[(0, 0)] - 0.01).abs() < 1e-9);
    }
}
