//! The windowed NIS test of the estimate's consistency, and the quantiles it and the contact
//! check take.

use arrayvec::ArrayVec;
use serde::{Deserialize, Serialize};

/// Windowed NIS test: the sum of the last `n` NIS against the chi-square quantile of the summed
/// degrees of freedom.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct NisMonitor {
    window: ArrayVec<(f64, usize), 64>,
    n: usize,
    false_alarm: f64,
    max_ratio: f64,
    /// The estimator initialisation the window's fusions belong to.
    #[serde(default)]
    initialisation: Option<u64>,
    /// Windows that failed.
    pub failures: u64,
}

impl NisMonitor {
    pub fn new(n: usize, false_alarm: f64, max_ratio: f64) -> Self {
        NisMonitor {
            window: ArrayVec::new(),
            n: n.clamp(1, 64),
            false_alarm,
            max_ratio,
            initialisation: None,
            failures: 0,
        }
    }
    pub fn clear(&mut self) {
        self.window.clear();
        self.initialisation = None;
    }
    /// The estimator initialisation the window's fusions belong to (none since a clear).
    pub fn initialisation(&self) -> Option<u64> {
        self.initialisation
    }
    /// A fusion of the estimate started by `initialisation`: one of a newer start than the
    /// window's clears the window first, so a restarted estimate never inherits the proof of the
    /// one before it.
    pub fn push_fusion(&mut self, initialisation: u64, nis: f64, dof: usize) {
        if self.initialisation != Some(initialisation) {
            self.window.clear();
            self.initialisation = Some(initialisation);
        }
        self.push(nis, dof);
    }
    /// A whole window of fusions since the last clear, consistent: the estimate has proven itself
    /// (a window not yet full can fail no test, so it proves nothing).
    pub fn proven(&self) -> bool {
        self.window.len() >= self.n && self.consistent()
    }
    pub fn push(&mut self, nis: f64, dof: usize) {
        if self.window.len() == self.n {
            self.window.remove(0);
        }
        self.window.push((nis, dof));
    }
    /// Mean NIS per degree of freedom over the window.
    pub fn ratio(&self) -> Option<f64> {
        let dof: usize = self.window.iter().map(|w| w.1).sum();
        (dof > 0).then(|| self.window.iter().map(|w| w.0).sum::<f64>() / dof as f64)
    }
    /// False once the window is full and its NIS sum is beyond both the upper chi-square
    /// quantile and `max_ratio` per degree of freedom.
    pub fn consistent(&self) -> bool {
        if self.window.len() < self.n {
            return true;
        }
        let dof = self.window.iter().map(|w| w.1).sum::<usize>() as f64;
        let sum: f64 = self.window.iter().map(|w| w.0).sum();
        let bound = chi2_quantile(1.0 - self.false_alarm, dof).max(self.max_ratio * dof);
        sum.is_finite() && sum <= bound
    }
}

/// Standard normal quantile (Acklam's rational approximation, |error| < 1.2e-9 after one Newton
/// step is not needed here: < 5e-4 relative).
pub fn normal_quantile(p: f64) -> f64 {
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    const A: [f64; 6] = [
        -3.969683028665376e+01,
        2.209460984245205e+02,
        -2.759285104469687e+02,
        1.383_577_518_672_69e2,
        -3.066479806614716e+01,
        2.506628277459239e+00,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e+01,
        1.615858368580409e+02,
        -1.556989798598866e+02,
        6.680131188771972e+01,
        -1.328068155288572e+01,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-03,
        -3.223964580411365e-01,
        -2.400758277161838e+00,
        -2.549732539343734e+00,
        4.374664141464968e+00,
        2.938163982698783e+00,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-03,
        3.224671290700398e-01,
        2.445134137142996e+00,
        3.754408661907416e+00,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Chi-square quantile by the Wilson–Hilferty transformation (relative error below 5e-3 for
/// `k ≥ 10`, `p ≤ 0.999`, and below 5e-4 for `k ≥ 100`).
pub fn chi2_quantile(p: f64, k: f64) -> f64 {
    let z = normal_quantile(p);
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}
