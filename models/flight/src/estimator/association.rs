//! Associating unlabelled detections with the known markers.

use arrayvec::ArrayVec;

use crate::types::{MAX_DETECTIONS, MAX_MARKERS};

/// Global nearest-neighbour assignment of detections to markers: each marker takes at most one
/// gated detection and each detection at most one marker; the assignment with the most matches
/// and then the smallest total distance wins (an unmatched marker costs the gate).
pub fn associate(
    d2: &[[f64; MAX_DETECTIONS]; MAX_MARKERS],
    nm: usize,
    nd: usize,
    gate: f64,
) -> [Option<usize>; MAX_MARKERS] {
    // Candidates per marker, nearest first, at most 4.
    let mut cands = [[usize::MAX; 4]; MAX_MARKERS];
    for i in 0..nm {
        let mut list: ArrayVec<(f64, usize), MAX_DETECTIONS> = (0..nd)
            .filter(|&j| d2[i][j].is_finite())
            .map(|j| (d2[i][j], j))
            .collect();
        list.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (k, c) in list.iter().take(4).enumerate() {
            cands[i][k] = c.1;
        }
    }
    let mut best = ([None; MAX_MARKERS], f64::INFINITY);
    let mut cur = [None; MAX_MARKERS];
    let mut used = [false; MAX_DETECTIONS];
    #[allow(clippy::too_many_arguments)]
    fn dfs(
        i: usize,
        nm: usize,
        cost: f64,
        d2: &[[f64; MAX_DETECTIONS]; MAX_MARKERS],
        cands: &[[usize; 4]; MAX_MARKERS],
        gate: f64,
        cur: &mut [Option<usize>; MAX_MARKERS],
        used: &mut [bool; MAX_DETECTIONS],
        best: &mut ([Option<usize>; MAX_MARKERS], f64),
    ) {
        if cost >= best.1 {
            return;
        }
        if i == nm {
            *best = (*cur, cost);
            return;
        }
        for &j in cands[i].iter().filter(|&&j| j != usize::MAX) {
            if !used[j] {
                used[j] = true;
                cur[i] = Some(j);
                dfs(i + 1, nm, cost + d2[i][j], d2, cands, gate, cur, used, best);
                used[j] = false;
                cur[i] = None;
            }
        }
        dfs(i + 1, nm, cost + gate, d2, cands, gate, cur, used, best);
    }
    dfs(0, nm, 0.0, d2, &cands, gate, &mut cur, &mut used, &mut best);
    best.0
}
