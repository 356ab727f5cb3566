//! The report's Markdown tables: a campaign's outcome counts and the statistics (n, mean, median,
//! p95, max) of its touchdowns and estimate errors over the runs that touched down
//! ([`campaign_table`], public as `crate::report::campaign_table`), and one run's quantities from
//! its `summary.json` ([`run_table`]), with the number formatting they share.

use std::fmt::Write as _;

use crate::campaign::{Campaign, RunLine};
use deckland_onboard::stats::percentile;

/// A quantity of a campaign's run, for a table row.
type RunValue = fn(&RunLine) -> Option<f64>;

fn o(v: Option<f64>, k: f64, digits: usize) -> String {
    v.filter(|x| x.is_finite())
        .map_or("–".into(), |x| format!("{:.*}", digits, x * k))
}

fn stats_row(name: &str, v: &mut [f64], k: f64, digits: usize) -> String {
    if v.is_empty() {
        return format!("| {name} | 0 | – | – | – | – |\n");
    }
    // The percentiles sort `v`: the mean sums it in ascending order.
    let (median, p95) = (percentile(v, 0.5), percentile(v, 0.95));
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    format!(
        "| {name} | {} | {} | {} | {} | {} |\n",
        v.len(),
        o(Some(mean), k, digits),
        o(median, k, digits),
        o(p95, k, digits),
        o(v.last().copied(), k, digits)
    )
}

/// The Markdown table of a campaign's touchdowns and estimate errors.
pub fn campaign_table(c: &Campaign) -> String {
    let p = &c.per_run;
    let mut s = format!(
        "| runs | landed | aborted | crashed | timeout | unsafe | safe |\n\
         |---|---|---|---|---|---|---|\n\
         | {} | {} | {} | {} | {} | {} | {:.1} % |\n\n\
         | over the runs that touched down | n | mean | median | p95 | max |\n\
         |---|---|---|---|---|---|\n",
        c.runs,
        c.landed,
        c.aborted,
        c.crashed,
        c.timeout,
        c.unsafe_runs,
        100.0 * c.success_rate
    );
    let col = |f: fn(&RunLine) -> Option<f64>| -> Vec<f64> {
        p.iter().filter_map(f).filter(|v| v.is_finite()).collect()
    };
    let rows: [(&str, RunValue, f64, usize); 9] = [
        ("time to touchdown, s", |r| r.time_to_touchdown, 1.0, 2),
        (
            "vertical speed at contact, m/s",
            |r| r.vertical_speed.map(f64::abs),
            1.0,
            3,
        ),
        (
            "horizontal speed at contact, m/s",
            |r| r.horizontal_speed,
            1.0,
            3,
        ),
        ("miss, cm", |r| r.miss, 100.0, 1),
        ("tilt at contact, deg", |r| r.tilt_deg, 1.0, 2),
        (
            "position estimate error at touchdown, cm",
            |r| r.error_at_touchdown_position,
            100.0,
            2,
        ),
        (
            "attitude estimate error at touchdown, deg",
            |r| r.error_at_touchdown_attitude.map(f64::to_degrees),
            1.0,
            2,
        ),
        (
            "RMS position estimate error, cm",
            |r| r.estimate_rms_position,
            100.0,
            2,
        ),
        (
            "RMS attitude estimate error, deg",
            |r| r.estimate_rms_attitude.map(f64::to_degrees),
            1.0,
            2,
        ),
    ];
    for (name, f, k, d) in rows {
        s += &stats_row(name, &mut col(f), k, d);
    }
    s
}

/// The Markdown table of one run's `summary.json`.
pub(super) fn run_table(v: &serde_json::Value) -> String {
    let f = |path: &[&str]| -> Option<f64> {
        let mut x = v;
        for k in path {
            x = x.get(k)?;
        }
        x.as_f64()
    };
    let vel =
        |i: usize| -> Option<f64> { v.get("touchdown")?.get("rel_velocity")?.get(i)?.as_f64() };
    let horizontal = vel(0).zip(vel(1)).map(|(a, b)| a.hypot(b));
    let mut s = String::from("| quantity | value |\n|---|---|\n");
    let mut row = |k: &str, val: String| {
        let _ = writeln!(s, "| {k} | {val} |");
    };
    row(
        "outcome",
        format!(
            "{} ({})",
            v.get("outcome").and_then(|x| x.as_str()).unwrap_or("?"),
            if v.get("safe").and_then(|x| x.as_bool()) == Some(true) {
                "safe"
            } else {
                "NOT safe"
            }
        ),
    );
    row("time to touchdown, s", o(f(&["time_to_touchdown"]), 1.0, 2));
    row(
        "vertical speed at contact, m/s",
        o(vel(2).map(f64::abs), 1.0, 3),
    );
    row("horizontal speed at contact, m/s", o(horizontal, 1.0, 3));
    row("miss, cm", o(f(&["touchdown", "miss"]), 100.0, 1));
    row(
        "tilt at contact, deg",
        o(f(&["touchdown", "tilt"]), 180.0 / std::f64::consts::PI, 2),
    );
    row(
        "position estimate error at touchdown, cm",
        o(f(&["error_at_touchdown", "position"]), 100.0, 2),
    );
    row(
        "attitude estimate error at touchdown, deg",
        o(
            f(&["error_at_touchdown", "attitude"]),
            180.0 / std::f64::consts::PI,
            2,
        ),
    );
    row(
        "RMS position estimate error, cm",
        o(f(&["estimate_rms", "position"]), 100.0, 2),
    );
    row(
        "RMS attitude estimate error, deg",
        o(
            f(&["estimate_rms", "attitude"]),
            180.0 / std::f64::consts::PI,
            2,
        ),
    );
    row("NEES mean (12 states)", o(f(&["nees_mean"]), 1.0, 2));
    s
}
