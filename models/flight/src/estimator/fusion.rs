//! Fusing a frame: its association to the markers, the pose search that initialises (and
//! challenges) the lock, the UKF update with its gates, and the checks of the posterior.

use arrayvec::ArrayVec;
use nalgebra::{Matrix2, Matrix3, SVector, Vector2, Vector3};

use super::association::associate;
use super::config::FusionReport;
use super::history::add_doubt;
use super::{ANGLES, DeckEstimator, MZ};
use crate::deck_model::{
    ACCEL_BIAS, FilterMatrix, FilterVector, NF, ROTATION_FIRST, VEL_INERTIAL, predict_markers,
};
use crate::frames::wrap_pi;
use crate::pose::{self, MAX_INIT_DETECTIONS, PoseProblem};
use crate::types::{ATT, Frame, MAX_DETECTIONS, MAX_MARKERS, POS, RATE};
use crate::ukf::{Innovation, Ukf, UkfError};

impl DeckEstimator {
    pub(super) fn fuse_pending(&mut self) {
        let Some(newest) = self.history.last().map(|e| e.imu.t) else {
            return;
        };
        while let Some(f) = self.pending.first() {
            if f.t_capture > newest {
                break;
            }
            let f = self.pending.remove(0);
            self.fuse(&f);
        }
    }

    fn fuse(&mut self, frame: &Frame) {
        let Some(k) = self.history.index_at(frame.t_capture) else {
            self.stats.frames_rejected_too_old += 1;
            return;
        };
        if frame.t_capture <= self.last_fused_capture {
            self.stats.frames_rejected_order += 1;
            return;
        }
        let entry = *self.history.get(k);
        let next = (k + 1 < self.history.len).then(|| *self.history.get(k + 1));
        // The input over the interval the capture falls in: the next sample's (with none, the
        // capture is at the newest sample and nothing is propagated).
        let (u_c, s_c) = match &next {
            Some(n) => (
                n.input,
                (frame.t_capture - entry.imu.t) / (n.imu.t - entry.imu.t),
            ),
            None => (entry.input, 0.0),
        };
        // Start from the sample before the capture, or from the previous fusion if that is later.
        let start = match (&self.anchor, entry.state) {
            (Some((x, p)), _) if self.last_fused_capture > entry.imu.t => {
                Some((*x, *p, self.last_fused_capture))
            }
            (_, Some((x, p))) => Some((x, p, entry.imu.t)),
            _ => None,
        };
        let smallest = start
            .as_ref()
            .and_then(|(x, p, _)| self.smallest_light_rad(x, p));
        let mut dets: ArrayVec<(f64, f64, Option<[f64; 2]>), MAX_DETECTIONS> = ArrayVec::new();
        for d in &frame.detections {
            if !(d.is_finite() && d.azimuth.abs() < 1.5 && d.depression.abs() < 1.5) {
                self.stats.detections_nonfinite += 1;
            } else if d.size_rad.zip(smallest).is_some_and(|(s, min)| s < min) {
                self.stats.detections_too_small += 1;
            } else {
                dets.push((d.azimuth, d.depression, d.rate));
            }
        }
        // The tracker's rates are means over the frame interval: so is the body rate they are
        // predicted with (the instantaneous one would see a half-interval lag as a velocity).
        let omega_rates = frame
            .rate_interval
            .filter(|dt| dt.is_finite() && *dt > 0.0)
            .and_then(|dt| {
                self.history
                    .mean_gyro(frame.t_capture - dt, frame.t_capture)
            })
            .unwrap_or(u_c.omega);
        // The nearer sample's attitude: the pose search only needs it for its seeds.
        let r_ih_frame = match &next {
            Some(n) if s_c > 0.5 => n.r_hi.transpose(),
            _ => entry.r_hi.transpose(),
        };
        // A lock that fused fewer lights than the pattern has in every one of the last
        // `CHALLENGE_EVERY` frames is challenged: three lights that persist (ship lights moving
        // with the deck) can hold a wrong pose that no fusion contradicts, while the landing
        // lights stand unexplained elsewhere in the frame; and a lock knocked off by an IMU
        // spike fuses nothing at all, its gate too narrow for the lights it now mispredicts. A
        // fresh search that finds a pose within the noise explaining more lights, which the
        // lock cannot be ([`contradicts_lock`]), in `CHALLENGE_WINS` challenges in a row (a
        // coincidence of clutter does not persist) replaces it: an initialisation afresh.
        let mut start = start;
        if let Some((x, p, _)) = &start {
            self.since_challenge += 1;
            if self.since_challenge >= CHALLENGE_EVERY {
                let held = self.held_max;
                self.since_challenge = 0;
                self.held_max = 0;
                let mut won = false;
                // The search matches pattern lights only: a lock holding as many cannot lose.
                let pattern = self.cfg.init_markers.unwrap_or(self.markers.len());
                if held < pattern {
                    self.stats.lock_challenges += 1;
                    if let Ok(sol) = self.search_pose(&dets, &r_ih_frame)
                        && sol.matched > held
                    {
                        won = contradicts_lock(&sol, x, p);
                    }
                }
                self.challenger_wins = if won { self.challenger_wins + 1 } else { 0 };
                if self.challenger_wins >= CHALLENGE_WINS {
                    self.challenger_wins = 0;
                    self.stats.relocks += 1;
                    start = None;
                }
            }
        }
        let result = match start {
            Some((x, p, t0)) => {
                let mut f = Ukf::new(x, p, self.cfg.ukf, ANGLES).with_factor_order(ROTATION_FIRST);
                let dt = frame.t_capture - t0;
                let r = match self.propagate(&mut f, &u_c, &entry.r_hi, dt) {
                    Ok(()) => {
                        // The part of the next sample's doubt that falls before the capture.
                        if let Some(n) = &next
                            && let Some(d) = &n.doubt
                        {
                            add_doubt(&mut f.p, &f.x, d, dt / (n.imu.t - entry.imu.t));
                        }
                        self.update(&mut f, &omega_rates, &dets, frame.t_capture)
                            .map(|fused| (f, fused))
                    }
                    Err(e) => Err(e),
                };
                self.absorb(&mut f);
                r
            }
            None => {
                self.since_challenge = 0;
                self.held_max = 0;
                match self.initialise(&dets, &r_ih_frame) {
                    Some(f) => Ok((f, true)),
                    None => return,
                }
            }
        };
        let (mut f, fused) = match result {
            Ok(v) => v,
            Err(_) => {
                self.stats.filter_errors += 1;
                return;
            }
        };
        if !fused {
            self.stats.frames_without_match += 1;
            return;
        }
        self.anchor = Some((f.x, f.p));
        // Carry the update forward through the stored samples.
        let mut t_prev = frame.t_capture;
        let mut r_prev = entry.r_hi;
        for i in k + 1..self.history.len {
            let e = *self.history.get(i);
            let ok = self
                .propagate(&mut f, &e.input, &r_prev, e.imu.t - t_prev)
                .is_ok();
            self.absorb(&mut f);
            if let Some(d) = &e.doubt {
                // The whole interval, or (the first, split by the capture) its part after it.
                let prev_t = self.history.get(i - 1).imu.t;
                add_doubt(&mut f.p, &f.x, d, (e.imu.t - t_prev) / (e.imu.t - prev_t));
            }
            if !ok {
                self.stats.filter_errors += 1;
                return;
            }
            self.history.get_mut(i).state = Some((f.x, f.p));
            t_prev = e.imu.t;
            r_prev = e.r_hi;
        }
        if k + 1 == self.history.len {
            // The capture time is the newest sample's.
            self.history.get_mut(k).state = Some((f.x, f.p));
        }
        self.last_fused_capture = frame.t_capture;
        self.stats.frames_fused += 1;
    }

    /// The smallest half-maximum radius a deck light's blob can have now, rad, from
    /// `light_radius_m` (none without it): `min_light_size_fraction · R/ρ`, `ρ` the farthest a
    /// light can be (the range to the deck origin, the layout's extent, the camera's lever arm
    /// and 3σ of the position).
    fn smallest_light_rad(&self, x: &FilterVector, p: &FilterMatrix) -> Option<f64> {
        let radius = self.cfg.light_radius_m?;
        let extent = self.markers.iter().map(|b| b.norm()).fold(0.0, f64::max);
        let sigma = p.fixed_view::<3, 3>(POS, POS).trace().max(0.0).sqrt();
        let range = x.fixed_rows::<3>(POS).norm() + extent + self.mount.s_c.norm() + 3.0 * sigma;
        (range.is_finite() && range > 0.0)
            .then(|| self.cfg.min_light_size_fraction * radius / range)
    }

    /// The pose of one frame's detections from the pose search, if it is unambiguous, within
    /// the bearings' noise and the configured limit, with `init_min_markers` lights at least;
    /// else why not (`NoPose::NoFit` for a fit outside those limits).
    fn search_pose(
        &self,
        dets: &[(f64, f64, Option<[f64; 2]>)],
        r_ih: &Matrix3<f64>,
    ) -> Result<pose::PoseSolution, pose::NoPose> {
        // The pose search takes at most MAX_INIT_DETECTIONS lights: those tracked from the
        // previous frame (with rates) first, as clutter rarely persists from frame to frame.
        let bearings: ArrayVec<(f64, f64), MAX_INIT_DETECTIONS> = dets
            .iter()
            .filter(|d| d.2.is_some())
            .chain(dets.iter().filter(|d| d.2.is_none()))
            .take(MAX_INIT_DETECTIONS)
            .map(|d| (d.0, d.1))
            .collect();
        let pattern = self.cfg.init_markers.unwrap_or(self.markers.len());
        let (pattern, layout) = self.markers.split_at(pattern);
        let prob = PoseProblem {
            markers: pattern,
            layout_markers: layout,
            bearings: &bearings,
            mount: &self.mount,
            r_ih,
            sigma_bearing: self.cfg.sigma_bearing,
            sigma_tilt_prior: self.cfg.init_tilt_prior_deg.to_radians(),
            miss_cost: self.cfg.gate_chi2,
        };
        let sol = pose::solve(&prob, self.cfg.init_min_markers)?;
        // The fit must be within the configured limit and the bearings' own noise (the same
        // test as a fusion's: clutter lights in a pattern-like shape fit only loosely).
        if sol.rms > self.cfg.init_max_rms
            || (sol.rms / self.cfg.sigma_bearing).powi(2) > POSTERIOR_FIT_MAX
            || sol.matched < self.cfg.init_min_markers
        {
            return Err(pose::NoPose::NoFit);
        }
        Ok(sol)
    }

    fn initialise(
        &mut self,
        dets: &[(f64, f64, Option<[f64; 2]>)],
        r_ih: &Matrix3<f64>,
    ) -> Option<Ukf<NF>> {
        if dets.len() < self.cfg.init_min_markers {
            return None;
        }
        self.stats.init_attempts += 1;
        let sol = match self.search_pose(dets, r_ih) {
            Ok(s) => s,
            Err(pose::NoPose::Ambiguous) => {
                self.stats.init_ambiguous += 1;
                return None;
            }
            Err(_) => {
                self.stats.init_no_fit += 1;
                return None;
            }
        };
        let mut x = FilterVector::zeros();
        let mut p = FilterMatrix::zeros();
        sol.write_state(&mut x, &mut p);
        for i in 0..6 {
            for j in 0..6 {
                p[(i, j)] *= self.cfg.init_cov_inflation;
            }
        }
        // A hovering vehicle over a deck at rest: v = 0 (whatever the body rate), unknown bias.
        for i in 0..3 {
            p[(VEL_INERTIAL + i, VEL_INERTIAL + i)] = self.cfg.init_sigma_velocity.powi(2);
            p[(RATE + i, RATE + i)] = self.cfg.init_sigma_rate.powi(2);
            p[(ACCEL_BIAS + i, ACCEL_BIAS + i)] = self.cfg.init_sigma_accel_bias.powi(2);
        }
        self.stats.initialisations += 1;
        Some(Ukf::new(x, p, self.cfg.ukf, ANGLES).with_factor_order(ROTATION_FIRST))
    }

    /// Predicts all marker measurements (the rates with the body rate `omega`), associates
    /// detections, fuses the matched rows. Returns whether anything was fused.
    fn update(
        &mut self,
        f: &mut Ukf<NF>,
        omega: &Vector3<f64>,
        dets: &[(f64, f64, Option<[f64; 2]>)],
        t: f64,
    ) -> Result<bool, UkfError> {
        let nm = self.markers.len();
        if dets.is_empty() {
            return Ok(false);
        }
        let markers = self.markers.clone();
        let (s_c, r_ch, omega) = (self.mount.s_c, self.mount.r_ch, *omega);
        let inn: Innovation<NF, MZ> =
            f.predict_measurement(4 * nm, |x, out: &mut SVector<f64, MZ>| {
                predict_markers(x, &omega, &markers, &s_c, &r_ch, out.as_mut_slice());
            })?;
        let r_b = self.cfg.sigma_bearing.powi(2);
        // Squared Mahalanobis distances of each detection's bearings to each marker.
        let mut d2 = [[f64::INFINITY; MAX_DETECTIONS]; MAX_MARKERS];
        for (i, row) in d2.iter_mut().enumerate().take(nm) {
            let Some(s_inv) = pair_s_inv(&inn, 4 * i, r_b) else {
                continue;
            };
            for (j, d) in dets.iter().enumerate() {
                let nu = Vector2::new(d.0 - inn.z_hat[4 * i], d.1 - inn.z_hat[4 * i + 1]);
                let v = (nu.transpose() * s_inv * nu)[0];
                if v <= self.cfg.gate_chi2 {
                    row[j] = v;
                }
            }
        }
        let assignment = associate(&d2, nm, dets.len(), self.cfg.gate_chi2);
        // Each matched light's rates are gated on their own: a tracker pairing a light with a
        // clutter light of the previous frame (the light itself dropped there) gives a rate far
        // off, which would be fused beside a good bearing.
        let r_r = self.cfg.sigma_bearing_rate.powi(2);
        let mut rates_ok = [true; MAX_MARKERS];
        for (i, a) in assignment.iter().enumerate().take(nm) {
            let Some(rate) = a.and_then(|j| dets[j].2) else {
                continue;
            };
            let k = 4 * i + 2;
            let nu = Vector2::new(rate[0] - inn.z_hat[k], rate[1] - inn.z_hat[k + 1]);
            let ok = pair_s_inv(&inn, k, r_r)
                .is_some_and(|s_inv| (nu.transpose() * s_inv * nu)[0] <= self.cfg.gate_chi2);
            if !ok {
                rates_ok[i] = false;
                self.stats.rates_rejected += 1;
            }
        }
        let matched_all = assignment.iter().take(nm).filter(|a| a.is_some()).count();
        self.stats.detections_associated += matched_all as u64;
        self.stats.detections_unassociated += (dets.len() - matched_all) as u64;
        if matched_all == 0 {
            return Ok(false);
        }
        // The whole layout's consistency: the matched lights must be explained by one pose
        // within their noise, judged at the posterior (the prior's gates can be wide enough for
        // clutter to fit one light each). Failing that, each light is left out in turn (bounded:
        // at most 1 + MAX_MARKERS corrections); with nothing consistent the frame is rejected.
        let prior = *f;
        let mut tries = 0;
        let mut fused = None;
        for leave_out in std::iter::once(None).chain((0..nm).map(Some)) {
            if let Some(i) = leave_out
                && (assignment[i].is_none() || matched_all <= LAYOUT_CHECK_MIN_MARKERS)
            {
                continue;
            }
            let (rows, z, r, matched) = self.rows_of(&assignment, &rates_ok, leave_out, dets, nm);
            if matched == 0 {
                continue;
            }
            *f = prior;
            tries += 1;
            let sel = inn.select(&rows)?;
            let c = f.correct(&sel, &z, &r)?;
            if matched < LAYOUT_CHECK_MIN_MARKERS
                || self.posterior_fits(f, &omega, &assignment, leave_out, dets, nm)
            {
                fused = Some((c, matched));
                break;
            }
        }
        let Some((c, matched)) = fused else {
            *f = prior;
            self.stats.frames_rejected_layout += 1;
            return Ok(false);
        };
        if tries > 1 {
            self.stats.associations_pruned += 1;
        }
        self.held_max = self.held_max.max(matched);
        self.last_report = Some(FusionReport {
            initialisation: self.stats.initialisations,
            t_capture: t,
            markers: matched,
            rows: c.m,
            nis: c.nis,
        });
        Ok(true)
    }

    /// The measurement rows of an assignment (bearings, and the rates when used), without
    /// marker `leave_out`: row indices into the predicted measurement, values, variances, and
    /// the markers matched.
    fn rows_of(
        &self,
        assignment: &[Option<usize>; MAX_MARKERS],
        rates_ok: &[bool; MAX_MARKERS],
        leave_out: Option<usize>,
        dets: &[(f64, f64, Option<[f64; 2]>)],
        nm: usize,
    ) -> (
        ArrayVec<usize, MZ>,
        SVector<f64, MZ>,
        SVector<f64, MZ>,
        usize,
    ) {
        let r_b = self.cfg.sigma_bearing.powi(2);
        let r_r = self.cfg.sigma_bearing_rate.powi(2);
        let mut rows: ArrayVec<usize, MZ> = ArrayVec::new();
        let mut z = SVector::<f64, MZ>::zeros();
        let mut r = SVector::<f64, MZ>::zeros();
        let mut matched = 0;
        for (i, a) in assignment.iter().enumerate().take(nm) {
            let Some(j) = *a else { continue };
            if leave_out == Some(i) {
                continue;
            }
            matched += 1;
            let d = &dets[j];
            for (k, (val, var)) in [(d.0, r_b), (d.1, r_b)].into_iter().enumerate() {
                z[rows.len()] = val;
                r[rows.len()] = var;
                rows.push(4 * i + k);
            }
            if let (true, true, Some(rate)) = (self.cfg.use_bearing_rates, rates_ok[i], d.2) {
                for (k, val) in rate.into_iter().enumerate() {
                    z[rows.len()] = val;
                    r[rows.len()] = r_r;
                    rows.push(4 * i + 2 + k);
                }
            }
        }
        (rows, z, r, matched)
    }

    /// Whether the posterior state explains the fused lights' bearings within their noise: the
    /// mean squared normalised residual at most `POSTERIOR_FIT_MAX`.
    fn posterior_fits(
        &self,
        f: &Ukf<NF>,
        omega: &Vector3<f64>,
        assignment: &[Option<usize>; MAX_MARKERS],
        leave_out: Option<usize>,
        dets: &[(f64, f64, Option<[f64; 2]>)],
        nm: usize,
    ) -> bool {
        let mut out = [0.0; MZ];
        predict_markers(
            &f.x,
            omega,
            &self.markers,
            &self.mount.s_c,
            &self.mount.r_ch,
            &mut out[..4 * nm],
        );
        let (mut ss, mut n) = (0.0, 0usize);
        for (i, a) in assignment.iter().enumerate().take(nm) {
            let Some(j) = *a else { continue };
            if leave_out == Some(i) {
                continue;
            }
            let d = &dets[j];
            ss += (wrap_pi(d.0 - out[4 * i]).powi(2) + wrap_pi(d.1 - out[4 * i + 1]).powi(2))
                / self.cfg.sigma_bearing.powi(2);
            n += 2;
        }
        n > 0 && ss / n as f64 <= POSTERIOR_FIT_MAX
    }
}

/// The inverse of the innovation covariance of rows `k`, `k + 1` (a light's bearing pair or its
/// rate pair), each with measurement variance `var`, if it is invertible.
fn pair_s_inv(inn: &Innovation<NF, MZ>, k: usize, var: f64) -> Option<Matrix2<f64>> {
    Matrix2::new(
        inn.s[(k, k)] + var,
        inn.s[(k, k + 1)],
        inn.s[(k + 1, k)],
        inn.s[(k + 1, k + 1)] + var,
    )
    .try_inverse()
}

/// Tracking frames between challenges of a lock held by fewer lights than the pattern has, and
/// the challenges in a row a better pose must win to replace it.
const CHALLENGE_EVERY: u32 = 10;
const CHALLENGE_WINS: u32 = 3;
/// Fewest lights whose fit at the posterior is tested (fewer, any pose fits them).
const LAYOUT_CHECK_MIN_MARKERS: usize = 4;
/// Largest mean squared normalised bearing residual at the posterior for a consistent
/// association: about 3σ RMS per bearing (a wrong light is off by the gate's width, 4σ and more,
/// and the pose cannot follow it without pulling the others off).
const POSTERIOR_FIT_MAX: f64 = 9.0;
/// χ² (6 dof) beyond which a solved pose and a lock's pose are not one pose: 99.9 %.
const LOCK_CONTRADICTED_CHI2: f64 = 22.46;

/// Whether the challenger `sol` and the lock `(x, p)` cannot be the same pose: far apart in
/// space (10 % of the range, or 0.35 rad of heading: a wrong light pattern) or, closer, outside
/// their joint uncertainty (the squared Mahalanobis distance of `[r, Θ]` over the lock's
/// covariance plus the solve's beyond [`LOCK_CONTRADICTED_CHI2`]). The second catches a lock
/// knocked off in attitude alone (an IMU spike tilts it by a few degrees, which moves no light
/// by 10 % of the range, yet puts every light outside the association gate).
fn contradicts_lock(sol: &pose::PoseSolution, x: &FilterVector, p: &FilterMatrix) -> bool {
    let r = x.fixed_rows::<3>(POS).into_owned();
    if (sol.r - r).norm() > 0.1 * r.norm().max(1e-3)
        || wrap_pi(sol.euler.z - x[ATT + 2]).abs() > 0.35
    {
        return true;
    }
    let mut d = SVector::<f64, 6>::zeros();
    d.fixed_rows_mut::<3>(0).copy_from(&(sol.r - r));
    for i in 0..3 {
        d[3 + i] = wrap_pi(sol.euler[i] - x[ATT + i]);
    }
    let s = p.fixed_view::<6, 6>(POS, POS) + sol.cov;
    s.cholesky()
        .is_some_and(|c| d.dot(&c.solve(&d)) > LOCK_CONTRADICTED_CHI2)
}
