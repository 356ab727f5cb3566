//! Order statistics of the reports (campaigns, flights, figures).

/// The `p` quantile of `v` by nearest rank (`v` is sorted in place); `None` when empty.
pub fn percentile(v: &mut [f64], p: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)])
}
