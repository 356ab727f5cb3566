//! Initial pose of the deck from one frame of unlabelled detections, in a fixed budget whatever
//! the clutter. Hypotheses first: the deck is taken level (the vehicle's attitude is known), so
//! each detection's ray meets the deck plane at a point known up to the unknown height, and two
//! detections matched to two pattern markers fix a 2-D similarity (heading, scale = 1/height,
//! offset), under which every light of the whole layout is predicted and counted if a detection
//! lies near it (the consensus of RANSAC, Fischler & Bolles 1981, over all minimal pairs: at most
//! `MAX_INIT_DETECTIONS²` × `MAX_MARKERS²` hypotheses, each `MAX_MARKERS × MAX_INIT_DETECTIONS`
//! distance tests). Then the `REFINED` assignments with the most support are each seeded with a
//! level-deck hypothesis over a grid of headings (the translation then follows linearly) and
//! refined by Gauss–Newton on the bearings; the best wins, unless another assignment with a
//! different pose fits nearly as well (an ambiguous frame: no pose).

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use super::camera::Mount;
use super::deck_model::bearings;
use super::frames::{euler_to_r, r_to_euler, rz, skew, wrap_pi};
use super::types::{ATT, MAX_MARKERS, POS};

/// Detections a pose is searched over (the caller picks which when a frame has more).
pub const MAX_INIT_DETECTIONS: usize = 12;
/// Assignments refined by Gauss–Newton, the best supported first.
pub const REFINED: usize = 12;
/// A hypothesis's tolerance for a light's predicted ground-plane point, as a share of the
/// layout's smallest spacing at the hypothesis's scale (the level-deck and small-offset
/// approximations: a 10° deck tilt seen from a height of the layout's size is about 18 %).
const SUPPORT_TOLERANCE: f64 = 0.35;
const MAXR: usize = 2 * MAX_MARKERS + 2;

/// A solved pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseSolution {
    /// `r` (deck origin from the vehicle, helicopter axes).
    pub r: Vector3<f64>,
    /// Relative attitude `(φ, θ, ψ)` of the deck.
    pub euler: Vector3<f64>,
    /// RMS bearing residual, rad.
    pub rms: f64,
    /// Sum of squared normalised residuals, prior and missed markers included: the search keeps
    /// the lowest.
    pub score: f64,
    /// Markers matched.
    pub matched: usize,
    /// Covariance of `[r, Θ]` from the Gauss–Newton information with bearing noise `σ`.
    pub cov: SMatrix<f64, 6, 6>,
    /// `assignment[i]` = detection index of marker `i`, if matched.
    pub assignment: [Option<usize>; MAX_MARKERS],
}

impl PoseSolution {
    /// The pose into a state vector (velocities zero) and its covariance block.
    /// Writes `r`, `Θ` and their covariance into the leading rows of a state of the paper's
    /// layout or the filter's.
    pub fn write_state<const N: usize>(&self, x: &mut SVector<f64, N>, p: &mut SMatrix<f64, N, N>) {
        x.fixed_rows_mut::<3>(POS).copy_from(&self.r);
        x.fixed_rows_mut::<3>(ATT).copy_from(&self.euler);
        for i in 0..6 {
            for j in 0..6 {
                p[(i, j)] = self.cov[(i, j)];
            }
        }
    }
}

/// Inputs of a pose solve.
pub struct PoseProblem<'a> {
    pub markers: &'a [Vector3<f64>],
    /// Detections as `(azimuth, depression)`.
    pub bearings: &'a [(f64, f64)],
    pub mount: &'a Mount,
    /// Vehicle attitude `r_ih` at the frame time (for the level-deck seeds).
    pub r_ih: &'a Matrix3<f64>,
    pub sigma_bearing: f64,
    /// Prior σ of the deck's tilt from level, rad: it tells apart the exact three-marker fits.
    pub sigma_tilt_prior: f64,
    /// Cost of leaving a marker unmatched, in units of squared normalised residual.
    pub miss_cost: f64,
    /// The layout's other markers (an inner set of lights): not searched, but a hypothesis that
    /// explains a detection with one of them (within `miss_cost`) scores that much better, so
    /// that a subset of the lights shaped like the pattern at another scale or heading does not
    /// beat the true pose.
    pub layout_markers: &'a [Vector3<f64>],
}

fn ray_of(az: f64, dep: f64, mount: &Mount) -> Vector3<f64> {
    // Camera frame: s = (1, tan az, tan dep) up to scale (f = 1).
    let s = Vector3::new(1.0, az.tan(), dep.tan()).normalize();
    mount.r_ch.tr_mul(&s)
}

/// Residuals of the bearings of matched pairs for parameters `q = [r, Θ]`.
fn residuals(
    prob: &PoseProblem,
    pairs: &[(usize, usize)],
    q: &SVector<f64, 6>,
) -> SVector<f64, MAXR> {
    let r = Vector3::new(q[0], q[1], q[2]);
    let r_hd = euler_to_r(q[3], q[4], q[5]);
    let mut out = SVector::<f64, MAXR>::zeros();
    for (k, &(mi, dj)) in pairs.iter().enumerate() {
        let s = prob.mount.r_ch * (r + r_hd * prob.markers[mi] - prob.mount.s_c);
        let z = bearings(&s, 1.0);
        let (az, dep) = prob.bearings[dj];
        // A marker behind the camera is a gross error.
        let bad = if s.x <= 1e-6 { 10.0 } else { 0.0 };
        out[2 * k] = (wrap_pi(z[0] - az) + bad) / prob.sigma_bearing;
        out[2 * k + 1] = (wrap_pi(z[1] - dep) + bad) / prob.sigma_bearing;
    }
    let tilt = r_to_euler(&(prob.r_ih * r_hd));
    out[2 * pairs.len()] = tilt.x / prob.sigma_tilt_prior;
    out[2 * pairs.len() + 1] = tilt.y / prob.sigma_tilt_prior;
    out
}

/// Gauss–Newton (Levenberg–Marquardt damped) with numeric Jacobian on the normalised residuals;
/// returns the parameters, the cost (sum of squares) and `JᵀJ`.
fn refine(
    prob: &PoseProblem,
    pairs: &[(usize, usize)],
    mut q: SVector<f64, 6>,
) -> (SVector<f64, 6>, f64, SMatrix<f64, 6, 6>) {
    let cost = |q: &SVector<f64, 6>| residuals(prob, pairs, q).norm_squared();
    let mut c = cost(&q);
    let mut jtj = SMatrix::<f64, 6, 6>::zeros();
    let mut lambda = 1e-3;
    for _ in 0..30 {
        let r0 = residuals(prob, pairs, &q);
        let mut jac = SMatrix::<f64, MAXR, 6>::zeros();
        for k in 0..6 {
            let h = 1e-6 * (1.0 + q[k].abs());
            let mut qp = q;
            qp[k] += h;
            let mut qm = q;
            qm[k] -= h;
            let d = (residuals(prob, pairs, &qp) - residuals(prob, pairs, &qm)) / (2.0 * h);
            jac.set_column(k, &d);
        }
        jtj = jac.tr_mul(&jac);
        let g = jac.tr_mul(&r0);
        let mut improved = false;
        for _ in 0..8 {
            let a = jtj
                + SMatrix::<f64, 6, 6>::from_diagonal(&jtj.diagonal()) * lambda
                + SMatrix::<f64, 6, 6>::identity() * 1e-12;
            let Some(ch) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let step = ch.solve(&(-g));
            let qn = q + step;
            let cn = cost(&qn);
            if cn < c {
                q = qn;
                let done = c - cn < 1e-14 * (1.0 + c);
                c = cn;
                lambda = (lambda * 0.3).max(1e-9);
                improved = !done;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (q, c, jtj)
}

/// Seeds for a matched set: level deck at heading `ψ_I` in NED, translation by linear least
/// squares on the rays. Returns `q = [r, Θ]`.
fn level_seed(prob: &PoseProblem, pairs: &[(usize, usize)], psi_i: f64) -> Option<SVector<f64, 6>> {
    let r_hi = prob.r_ih.transpose();
    let r_hd = r_hi * rz(psi_i);
    // Camera centre c = s_c: marker i on ray j: [u]× (r + r_hd b − s_c) = 0.
    let mut a = Matrix3::zeros();
    let mut rhs = Vector3::zeros();
    for &(mi, dj) in pairs {
        let (az, dep) = prob.bearings[dj];
        let u = ray_of(az, dep, prob.mount);
        let k = skew(&u);
        let ktk = k.transpose() * k;
        a += ktk;
        rhs += ktk * (prob.mount.s_c - r_hd * prob.markers[mi]);
    }
    let r = a.try_inverse()? * rhs;
    let e = r_to_euler(&r_hd);
    Some(SVector::<f64, 6>::new(r.x, r.y, r.z, e.x, e.y, e.z))
}

/// The layout's other markers against the detections the hypothesis `q` left unmatched: each
/// marker takes the nearest free detection, and a match inside the gate counts its squared
/// normalised residual less `miss_cost` (≤ 0: one light the pose explains beyond the pattern).
fn layout_credit(prob: &PoseProblem, pairs: &[(usize, usize)], q: &SVector<f64, 6>) -> f64 {
    if prob.layout_markers.is_empty() {
        return 0.0;
    }
    let mut free = [true; MAX_INIT_DETECTIONS];
    for &(_, d) in pairs {
        free[d] = false;
    }
    let r = Vector3::new(q[0], q[1], q[2]);
    let r_hd = euler_to_r(q[3], q[4], q[5]);
    let mut credit = 0.0;
    for b in prob.layout_markers {
        let s = prob.mount.r_ch * (r + r_hd * b - prob.mount.s_c);
        if s.x <= 1e-6 {
            continue;
        }
        let z = bearings(&s, 1.0);
        let nearest = prob
            .bearings
            .iter()
            .enumerate()
            .filter(|(d, _)| free[*d])
            .map(|(d, &(az, dep))| {
                let e = (wrap_pi(z[0] - az).powi(2) + wrap_pi(z[1] - dep).powi(2))
                    / prob.sigma_bearing.powi(2);
                (d, e)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((d, e)) = nearest
            && e < prob.miss_cost
        {
            free[d] = false;
            credit += e - prob.miss_cost;
        }
    }
    credit
}

/// Why `solve` gave no pose, for the estimator's counters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NoPose {
    /// Too few detections, or a problem out of the solver's sizes.
    Unsolvable,
    /// No assignment with enough support fitted.
    NoFit,
    /// Two assignments with different poses fit nearly as well.
    Ambiguous,
}

/// An assignment of detections to the pattern markers with its support (lights of the whole
/// layout explained), the sum of their squared distances in tolerances, and the deck's heading
/// in NED under it.
#[derive(Clone, Copy, Debug)]
struct Hypothesis {
    assign: [Option<usize>; MAX_MARKERS],
    support: usize,
    cost: f64,
    heading: f64,
}

impl Hypothesis {
    fn better_than(&self, o: &Hypothesis) -> bool {
        self.support > o.support || (self.support == o.support && self.cost < o.cost)
    }
}

/// The smallest distance between two lights in the deck's x, y (infinite for fewer than two).
fn smallest_spacing(markers: &[Vector3<f64>]) -> f64 {
    let mut spacing = f64::INFINITY;
    for (i, a) in markers.iter().enumerate() {
        for b in &markers[i + 1..] {
            spacing = spacing.min((a - b).xy().norm());
        }
    }
    spacing
}

/// A 2-D similarity of the deck plane onto the level plane one unit below the camera:
/// `p ↦ (c·x − s·y + t₀, s·x + c·y + t₁)`, its scale `√(c² + s²)` the inverse of the height.
#[derive(Clone, Copy, Debug)]
struct Similarity {
    c: f64,
    s: f64,
    t: (f64, f64),
}

impl Similarity {
    /// The similarity taking deck points `ma`, `mb` onto plane points `qa`, `qb` (as complex
    /// numbers, `c + i·s = (qb − qa) / (mb − ma)`), if it has a finite non-zero scale.
    fn through(
        ma: &Vector3<f64>,
        mb: &Vector3<f64>,
        qa: (f64, f64),
        qb: (f64, f64),
    ) -> Option<Self> {
        let (dx, dy) = (mb.x - ma.x, mb.y - ma.y);
        let n2 = dx * dx + dy * dy;
        if n2 <= 0.0 {
            return None;
        }
        let (ex, ey) = (qb.0 - qa.0, qb.1 - qa.1);
        let (c, s) = ((ex * dx + ey * dy) / n2, (ey * dx - ex * dy) / n2);
        let scale = (c * c + s * s).sqrt();
        (scale.is_finite() && scale > 0.0).then(|| Similarity {
            c,
            s,
            t: (qa.0 - (c * ma.x - s * ma.y), qa.1 - (s * ma.x + c * ma.y)),
        })
    }

    fn apply(&self, m: &Vector3<f64>) -> (f64, f64) {
        (
            self.c * m.x - self.s * m.y + self.t.0,
            self.s * m.x + self.c * m.y + self.t.1,
        )
    }

    fn scale(&self) -> f64 {
        (self.c * self.c + self.s * self.s).sqrt()
    }
}

/// The lights of the whole layout `all` (the pattern's `nm` first) that a similarity puts within
/// `tol2` of a plane point `q`, each light taking the nearest free point: the pattern's
/// assignment, the pattern lights matched, all lights matched, and the sum of their squared
/// distances in tolerances.
fn support(
    all: &[Vector3<f64>],
    nm: usize,
    q: &[(f64, f64)],
    sim: &Similarity,
    tol2: f64,
) -> ([Option<usize>; MAX_MARKERS], usize, usize, f64) {
    let mut used = [false; MAX_INIT_DETECTIONS];
    let mut assign = [None; MAX_MARKERS];
    let (mut matched, mut support, mut cost) = (0usize, 0usize, 0.0);
    for (m, mk) in all.iter().enumerate() {
        let p = sim.apply(mk);
        let mut near: Option<(usize, f64)> = None;
        for (d, qd) in q.iter().enumerate() {
            if used[d] || qd.0.is_nan() {
                continue;
            }
            let e2 = (qd.0 - p.0).powi(2) + (qd.1 - p.1).powi(2);
            if e2 < tol2 && near.is_none_or(|n| e2 < n.1) {
                near = Some((d, e2));
            }
        }
        if let Some((d, e2)) = near {
            used[d] = true;
            support += 1;
            cost += e2 / tol2;
            if m < nm {
                assign[m] = Some(d);
                matched += 1;
            }
        }
    }
    (assign, matched, support, cost)
}

/// Keeps `h` among the `REFINED` best in `out` (one entry an assignment, its best kept).
fn keep_best(out: &mut arrayvec::ArrayVec<Hypothesis, REFINED>, h: Hypothesis) {
    if let Some(e) = out.iter_mut().find(|e| e.assign == h.assign) {
        if h.better_than(e) {
            *e = h;
        }
    } else if !out.is_full() {
        out.push(h);
    } else {
        // The last of the worst.
        let worst = (1..out.len()).fold(0, |w, x| if out[x].better_than(&out[w]) { w } else { x });
        if h.better_than(&out[worst]) {
            out[worst] = h;
        }
    }
}

/// The best-supported assignments of detections to the pattern markers (`REFINED` at most, each
/// with at least `min_matched` markers), from the level-deck similarity hypotheses.
fn hypotheses(prob: &PoseProblem, min_matched: usize) -> arrayvec::ArrayVec<Hypothesis, REFINED> {
    let nm = prob.markers.len();
    let nd = prob.bearings.len();
    let mut out = arrayvec::ArrayVec::<Hypothesis, REFINED>::new();
    // Each detection's ray on the level plane one unit below the camera (NED axes).
    let mut q = [(f64::NAN, f64::NAN); MAX_INIT_DETECTIONS];
    for (j, &(az, dep)) in prob.bearings.iter().enumerate() {
        let u = prob.r_ih * ray_of(az, dep, prob.mount);
        if u.z > 0.05 {
            q[j] = (u.x / u.z, u.y / u.z);
        }
    }
    let q = &q[..nd];
    let all: arrayvec::ArrayVec<Vector3<f64>, { 2 * MAX_MARKERS }> = prob
        .markers
        .iter()
        .chain(prob.layout_markers.iter())
        .take(2 * MAX_MARKERS)
        .copied()
        .collect();
    let spacing = smallest_spacing(&all);
    if !(spacing.is_finite() && spacing > 0.0) {
        return out;
    }
    let pairs = |n: usize| (0..n).flat_map(move |i| (0..n).map(move |k| (i, k)));
    for (j, k) in pairs(nd).filter(|(j, k)| j != k) {
        if q[j].0.is_nan() || q[k].0.is_nan() {
            continue;
        }
        for (a, b) in pairs(nm).filter(|(a, b)| a != b) {
            let Some(sim) = Similarity::through(&prob.markers[a], &prob.markers[b], q[j], q[k])
            else {
                continue;
            };
            let tol2 = (SUPPORT_TOLERANCE * spacing * sim.scale()).powi(2);
            let (assign, matched, support, cost) = support(&all, nm, q, &sim, tol2);
            if matched < min_matched || assign[a] != Some(j) || assign[b] != Some(k) {
                continue;
            }
            let heading = sim.s.atan2(sim.c);
            keep_best(
                &mut out,
                Hypothesis {
                    assign,
                    support,
                    cost,
                    heading,
                },
            );
        }
    }
    out
}

/// The best-fitting pose over the best-supported assignments of detections to markers (each
/// marker to a distinct detection or none, at least `min_matched` matched), or why there is none.
pub fn solve(prob: &PoseProblem, min_matched: usize) -> Result<PoseSolution, NoPose> {
    let nm = prob.markers.len();
    let nd = prob.bearings.len();
    if nm == 0
        || nd < min_matched
        || nd > MAX_INIT_DETECTIONS
        || nm > MAX_MARKERS
        || prob.layout_markers.len() > MAX_MARKERS
        || min_matched < 3
    {
        return Err(NoPose::Unsolvable);
    }
    let sols: arrayvec::ArrayVec<PoseSolution, REFINED> = hypotheses(prob, min_matched)
        .iter()
        .filter_map(|h| evaluate(prob, &h.assign, h.heading))
        .collect();
    let best = sols
        .iter()
        .min_by(|a, b| a.score.total_cmp(&b.score))
        .copied()
        .ok_or(NoPose::NoFit)?;
    // Another assignment that explains as many lights, whose pose differs and whose fit is
    // within one missed light's cost (one that explains fewer is a worse explanation, not a
    // rival: three persistent ship lights fit exactly beside the four landing lights).
    let rival = sols.iter().any(|s| {
        s.assignment != best.assignment
            && s.matched >= best.matched
            && s.score < best.score + prob.miss_cost
            && ((s.r - best.r).norm() > 0.1 * best.r.norm()
                || wrap_pi(s.euler.z - best.euler.z).abs() > 0.35)
    });
    if rival {
        return Err(NoPose::Ambiguous);
    }
    Ok(best)
}

/// Refines the pose of an assignment from a level-deck seed at `heading` (NED) and scores it.
fn evaluate(
    prob: &PoseProblem,
    assign: &[Option<usize>; MAX_MARKERS],
    heading: f64,
) -> Option<PoseSolution> {
    let mut pairs = arrayvec::ArrayVec::<(usize, usize), MAX_MARKERS>::new();
    for (i, a) in assign.iter().take(prob.markers.len()).enumerate() {
        if let Some(d) = a {
            pairs.push((i, *d));
        }
    }
    let seed = level_seed(prob, &pairs, heading)?;
    let (q, cost, jtj) = refine(prob, &pairs, seed);
    let score = cost
        + prob.miss_cost * (prob.markers.len() - pairs.len()) as f64
        + layout_credit(prob, &pairs, &q);
    let res = residuals(prob, &pairs, &q);
    let bearing_ss: f64 = res.iter().take(2 * pairs.len()).map(|v| v * v).sum();
    let rms = (bearing_ss / (2 * pairs.len()) as f64).sqrt() * prob.sigma_bearing;
    // JᵀJ of normalised residuals is the information; the prior rows are in it too.
    let cov = (jtj + SMatrix::<f64, 6, 6>::identity() * 1e-9)
        .try_inverse()
        .unwrap_or_else(SMatrix::<f64, 6, 6>::identity);
    let mut assignment = [None; MAX_MARKERS];
    assignment[..prob.markers.len()].copy_from_slice(&assign[..prob.markers.len()]);
    // The canonical triple (|θ| ≤ π/2) of the solved rotation: Gauss–Newton may end on the
    // equivalent (φ + π, π − θ, ψ + π).
    let euler = r_to_euler(&euler_to_r(q[3], q[4], q[5]));
    Some(PoseSolution {
        r: Vector3::new(q[0], q[1], q[2]),
        euler,
        rms,
        score,
        matched: pairs.len(),
        cov,
        assignment,
    })
}

/// A rotation of the deck that maps its light layout onto itself, or nearly: seen from above,
/// the two poses give (nearly) the same image, so the pose and the heading are ambiguous.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayoutAmbiguity {
    /// The rotation about the deck's z axis, deg.
    pub rotation_deg: f64,
    /// The farthest any light lands from a light of the layout under it, m.
    pub worst_miss: f64,
    /// That distance as a share of the layout's smallest spacing.
    pub share_of_spacing: f64,
}

/// The worst rotational near-symmetry of a planar layout (the deck's x, y): over every rigid
/// motion that takes one pair of lights onto another, the one that brings every light nearest a
/// distinct light; reported when its worst miss is within `share` of the smallest spacing (the
/// pose search's hypotheses tell poses apart only beyond `SUPPORT_TOLERANCE`).
pub fn layout_ambiguity(markers: &[Vector3<f64>], share: f64) -> Option<LayoutAmbiguity> {
    let n = markers.len();
    let spacing = smallest_spacing(markers);
    if n < 2 || !(spacing.is_finite() && spacing > 0.0) {
        return None;
    }
    let pairs = || {
        (0..n)
            .flat_map(move |a| (0..n).map(move |b| (a, b)))
            .filter(|(a, b)| a != b)
    };
    let mut worst_best: Option<LayoutAmbiguity> = None;
    for (a, b) in pairs() {
        for (c, d) in pairs() {
            if a == c && b == d {
                continue;
            }
            let (pa, pb) = (markers[a].xy(), markers[b].xy());
            let (pc, pd) = (markers[c].xy(), markers[d].xy());
            let (u, v) = (pb - pa, pd - pc);
            // A rigid motion only: the pair's lengths must agree.
            if (u.norm() - v.norm()).abs() > share * spacing {
                continue;
            }
            let ang = v.y.atan2(v.x) - u.y.atan2(u.x);
            let (sn, cs) = ang.sin_cos();
            let rot = |p: nalgebra::Vector2<f64>| {
                nalgebra::Vector2::new(cs * p.x - sn * p.y, sn * p.x + cs * p.y)
            };
            let t = pc - rot(pa);
            let mut used = [false; 2 * MAX_MARKERS];
            let mut worst = 0.0f64;
            let mut identity = true;
            for (i, m) in markers.iter().enumerate().take(2 * MAX_MARKERS) {
                let q = rot(m.xy()) + t;
                let near = (0..n.min(2 * MAX_MARKERS))
                    .filter(|&k| !used[k])
                    .map(|k| (k, (markers[k].xy() - q).norm()))
                    .min_by(|x, y| x.1.total_cmp(&y.1));
                let Some((k, e)) = near else {
                    worst = f64::INFINITY;
                    break;
                };
                used[k] = true;
                identity &= k == i;
                worst = worst.max(e);
            }
            if identity || worst > share * spacing {
                continue;
            }
            let cand = LayoutAmbiguity {
                rotation_deg: wrap_pi(ang).to_degrees(),
                worst_miss: worst,
                share_of_spacing: worst / spacing,
            };
            if worst_best.is_none_or(|w| cand.worst_miss < w.worst_miss) {
                worst_best = Some(cand);
            }
        }
    }
    worst_best
}

/// The share of the smallest spacing within which `layout_ambiguity` warns.
pub const AMBIGUITY_SHARE: f64 = SUPPORT_TOLERANCE;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::MountConfig;
    use crate::deck_model::{FilterVector as StateVector, predict_marker};
    use crate::paper::table3_markers as table3;

    #[test]
    fn recovers_pose_from_shuffled_and_cluttered_detections() {
        let mount = Mount::from(&MountConfig {
            position: [0.0, 0.0, 0.05],
            tilt_deg: [0.0; 3],
        });
        let markers = table3();
        let mut x = StateVector::zeros();
        x[0] = 0.3;
        x[1] = -0.2;
        x[2] = 1.2;
        x[3] = 0.05;
        x[4] = -0.08;
        x[5] = 2.0;
        let r_ih = euler_to_r(0.05, -0.02, 0.3);
        // r_hd here implies a deck tilted by a few degrees from level; the search must cope.
        let mut bs: Vec<(f64, f64)> = markers
            .iter()
            .map(|b| {
                let z = predict_marker(&x, &Vector3::zeros(), b, &mount.s_c, &mount.r_ch);
                (z[0], z[1])
            })
            .collect();
        bs.reverse();
        bs.swap(0, 2);
        bs.push((0.4, -0.3)); // a spurious light
        let prob = PoseProblem {
            markers: &markers,
            bearings: &bs,
            mount: &mount,
            r_ih: &r_ih,
            sigma_bearing: 0.002,
            sigma_tilt_prior: 0.2,
            miss_cost: 25.0,
            layout_markers: &[],
        };
        let sol = solve(&prob, 3).expect("solves");
        assert_eq!(sol.matched, 4);
        // The tilt prior pulls the solution slightly off the exact pose.
        assert!(sol.rms < 1e-3, "rms {}", sol.rms);
        assert!(
            (sol.r - Vector3::new(0.3, -0.2, 1.2)).norm() < 0.02,
            "r {}",
            sol.r
        );
        assert!(
            (sol.euler - Vector3::new(0.05, -0.08, 2.0)).norm() < 0.03,
            "e {}",
            sol.euler
        );
        // Detections are [m1, m2, m3, m0, spurious].
        assert_eq!(sol.assignment[..4], [Some(3), Some(0), Some(1), Some(2)]);
    }

    /// Why: with an inner set of lights shaped like the pattern (here the pattern itself at a
    /// fifth of its size, the worst case), the inner four fit the pattern exactly at five times
    /// the range, and with one outer light out of view that wrong fit matches more pattern
    /// markers than the true one. What: scored against the whole layout, the true pose wins.
    #[test]
    fn the_whole_layout_tells_a_pattern_shaped_subset_from_the_pattern() {
        let mount = Mount::from(&MountConfig {
            position: [0.0, 0.0, 0.05],
            tilt_deg: [0.0; 3],
        });
        let markers = table3();
        let inner: Vec<Vector3<f64>> = markers.iter().map(|m| m * 0.2).collect();
        let mut x = StateVector::zeros();
        x[0] = 0.1;
        x[2] = 1.5;
        x[5] = 0.3;
        let r_ih = euler_to_r(0.0, 0.0, 0.3);
        let bs: Vec<(f64, f64)> = markers[1..]
            .iter()
            .chain(inner.iter())
            .map(|b| {
                let z = predict_marker(&x, &Vector3::zeros(), b, &mount.s_c, &mount.r_ch);
                (z[0], z[1])
            })
            .collect();
        let mut prob = PoseProblem {
            markers: &markers,
            bearings: &bs,
            mount: &mount,
            r_ih: &r_ih,
            sigma_bearing: 0.002,
            sigma_tilt_prior: 0.09,
            miss_cost: 16.0,
            layout_markers: &[],
        };
        let wrong = solve(&prob, 3).expect("solves");
        assert!(
            wrong.r.z > 3.0,
            "the pattern alone takes the inner lights: {}",
            wrong.r
        );
        prob.layout_markers = &inner;
        let sol = solve(&prob, 3).expect("solves");
        assert_eq!(sol.matched, 3);
        assert!(
            (sol.r - Vector3::new(0.1, 0.0, 1.5)).norm() < 0.02,
            "r {}",
            sol.r
        );
    }

    /// Three lights only (one out of view): the level-deck prior tells the exact fits apart.
    #[test]
    fn recovers_pose_from_three_markers() {
        let mount = Mount::from(&MountConfig {
            position: [0.0, 0.0, 0.05],
            tilt_deg: [0.0; 3],
        });
        let markers = table3();
        let mut x = StateVector::zeros();
        x[0] = -0.2;
        x[1] = 0.1;
        x[2] = 0.9;
        x[3] = 0.02;
        x[4] = -0.03;
        x[5] = -1.0;
        let r_ih = euler_to_r(0.0, 0.0, 0.4);
        let bs: Vec<(f64, f64)> = markers[1..]
            .iter()
            .map(|b| {
                let z = predict_marker(&x, &Vector3::zeros(), b, &mount.s_c, &mount.r_ch);
                (z[0], z[1])
            })
            .rev()
            .collect();
        let prob = PoseProblem {
            markers: &markers,
            bearings: &bs,
            mount: &mount,
            r_ih: &r_ih,
            sigma_bearing: 0.002,
            sigma_tilt_prior: 0.09,
            miss_cost: 16.0,
            layout_markers: &[],
        };
        let sol = solve(&prob, 3).expect("solves");
        assert_eq!(sol.matched, 3);
        assert_eq!(sol.assignment[..4], [None, Some(2), Some(1), Some(0)]);
        assert!(
            (sol.r - Vector3::new(-0.2, 0.1, 0.9)).norm() < 0.02,
            "r {}",
            sol.r
        );
        assert!((sol.euler.z - -1.0).abs() < 0.02, "heading {}", sol.euler.z);
    }

    /// Why: a symmetric light layout gives the same image from two poses, so no estimator can
    /// tell them apart; `check-config` warns. What: a square is ambiguous under 90°, an
    /// equilateral triangle under 120°, a nearly square layout nearly so, and the paper's
    /// asymmetric layout not at all.
    #[test]
    fn symmetric_layouts_are_named() {
        let v = |x: f64, y: f64| Vector3::new(x, y, 0.0);
        let square = [v(1.0, 1.0), v(-1.0, 1.0), v(-1.0, -1.0), v(1.0, -1.0)];
        let a = layout_ambiguity(&square, AMBIGUITY_SHARE).expect("a square");
        assert!(
            (a.rotation_deg.abs() - 90.0).abs() < 1e-6
                || (a.rotation_deg.abs() - 180.0).abs() < 1e-6,
            "{a:?}"
        );
        assert!(a.worst_miss < 1e-9);
        let h = 3f64.sqrt() / 2.0;
        let tri = [v(1.0, 0.0), v(-0.5, h), v(-0.5, -h)];
        let a = layout_ambiguity(&tri, AMBIGUITY_SHARE).expect("a triangle");
        assert!((a.rotation_deg.abs() - 120.0).abs() < 1e-6, "{a:?}");
        let nearly = [v(1.0, 1.0), v(-1.0, 1.05), v(-1.0, -1.0), v(1.05, -1.0)];
        let a = layout_ambiguity(&nearly, AMBIGUITY_SHARE).expect("nearly a square");
        assert!(
            a.worst_miss > 0.0 && a.share_of_spacing < AMBIGUITY_SHARE,
            "{a:?}"
        );
        assert_eq!(layout_ambiguity(&table3(), AMBIGUITY_SHARE), None);
    }
}
