//! The time series of a flight (`timeseries.csv`, a campaign's `series/run-NNNNNN.csv`): its
//! columns, defined once here, the writer `deckland sim` and campaigns use, and the reader
//! `deckland report` uses.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::Path;

use anyhow::{Context, bail};
use deckland_flight::types::{CommandMode, NX, STATE_NAMES, StateVector};
use deckland_world::runner::{Record, attitude_error, state_error};
use nalgebra::Vector3;

/// The time column, s.
pub const TIME: &str = "t";
/// The flight phase's name.
pub const PHASE: &str = "phase";
/// The 12-state groups: the truth, the estimate and its σ, each `{group}_{state}` over
/// [`STATE_NAMES`] (estimate and σ empty before there is an estimate).
pub const TRUTH: &str = "truth";
pub const ESTIMATE: &str = "est";
pub const SIGMA: &str = "sigma";
/// The setpoint's position, velocity and acceleration, `sp_{kind}_{axis}` (empty outside an
/// approach).
pub const SETPOINT_KINDS: [&str; 3] = ["pos", "vel", "acc"];
pub const SETPOINT_AXES: [&str; 3] = ["x", "y", "z"];
/// The command to the autopilot.
pub const COMMAND: [&str; 5] = ["cmd_mode", "cmd_thrust", "cmd_roll", "cmd_pitch", "cmd_yaw"];
/// The vehicle's and the deck's NED positions, `{body}_{axis}`.
pub const VEHICLE: &str = "vehicle";
pub const DECK: &str = "deck";
pub const NED_AXES: [&str; 3] = ["n", "e", "d"];

/// The name of column `name` of group `group`.
pub fn column(group: &str, name: &str) -> String {
    format!("{group}_{name}")
}

/// The CSV header, one name per column.
pub fn csv_header() -> Vec<String> {
    let mut h = vec![TIME.to_string(), PHASE.to_string()];
    for group in [TRUTH, ESTIMATE, SIGMA] {
        h.extend(STATE_NAMES.iter().map(|s| column(group, s)));
    }
    for kind in SETPOINT_KINDS {
        h.extend(SETPOINT_AXES.iter().map(|a| column(&column("sp", kind), a)));
    }
    h.extend(COMMAND.map(String::from));
    for body in [VEHICLE, DECK] {
        h.extend(NED_AXES.iter().map(|a| column(body, a)));
    }
    h
}

fn mode_name(m: CommandMode) -> &'static str {
    match m {
        CommandMode::Hold => "hold",
        CommandMode::Attitude => "attitude",
        CommandMode::Idle => "idle",
    }
}

/// Appends `,v` for each value, or `,` for each missing one.
fn cells<'a>(row: &mut String, values: Option<impl IntoIterator<Item = &'a f64>>, n: usize) {
    match values {
        Some(vs) => {
            for v in vs {
                let _ = write!(row, ",{v}");
            }
        }
        None => row.push_str(&",".repeat(n)),
    }
}

/// One CSV row; numbers in Rust's shortest round-trip form, so equal runs give equal bytes.
pub fn csv_row(r: &Record) -> String {
    let mut row = String::with_capacity(1024);
    let _ = write!(row, "{},{}", r.t, r.phase.name());
    cells(&mut row, Some(r.truth.iter()), NX);
    cells(&mut row, r.estimate.as_ref().map(StateVector::iter), NX);
    cells(&mut row, r.sigma.as_ref().map(StateVector::iter), NX);
    let sp = r.setpoint.as_ref();
    for v in [
        sp.map(|s| s.position),
        sp.map(|s| s.velocity),
        sp.map(|s| s.acceleration),
    ] {
        cells(&mut row, v.as_ref().map(|v| v.iter()), 3);
    }
    let c = &r.command;
    let _ = write!(
        row,
        ",{},{},{},{},{}",
        mode_name(c.mode),
        c.thrust,
        c.roll,
        c.pitch,
        c.yaw
    );
    cells(&mut row, Some(r.vehicle_position.iter()), 3);
    cells(&mut row, Some(r.deck_position.iter()), 3);
    row
}

/// Writes the header and one row per record.
pub fn write_csv(w: &mut impl Write, series: &[Record]) -> io::Result<()> {
    writeln!(w, "{}", csv_header().join(","))?;
    for r in series {
        writeln!(w, "{}", csv_row(r))?;
    }
    Ok(())
}

/// One row of a time series, as far as the report reads it. Missing values (no estimate yet)
/// are NaN.
#[derive(Clone, Debug)]
pub struct Row {
    pub t: f64,
    pub phase: String,
    pub truth: [f64; NX],
    pub est: [f64; NX],
    pub sigma: [f64; NX],
    pub vehicle: [f64; 3],
    pub deck: [f64; 3],
}

impl Row {
    /// Distance from the vehicle to the deck origin, m.
    pub fn range(&self) -> f64 {
        Vector3::new(self.truth[0], self.truth[1], self.truth[2]).norm()
    }

    fn has_estimate(&self) -> bool {
        self.est.iter().all(|v| v.is_finite())
    }

    /// Estimate minus truth (angles wrapped), when there is an estimate.
    pub fn error(&self) -> Option<StateVector> {
        self.has_estimate().then(|| {
            state_error(
                &StateVector::from_column_slice(&self.est),
                &StateVector::from_column_slice(&self.truth),
            )
        })
    }

    /// |r̂ − r|, m.
    pub fn position_error(&self) -> Option<f64> {
        self.error().map(|e| e.fixed_rows::<3>(0).norm())
    }

    /// Rotation angle between estimated and true relative attitude, rad.
    pub fn attitude_error(&self) -> Option<f64> {
        self.has_estimate().then(|| {
            attitude_error(
                &Vector3::new(self.est[3], self.est[4], self.est[5]),
                &Vector3::new(self.truth[3], self.truth[4], self.truth[5]),
            )
        })
    }

    /// The vehicle relative to the deck origin in NED: north, east, and height above the deck.
    pub fn vehicle_from_deck(&self) -> [f64; 3] {
        [
            self.vehicle[0] - self.deck[0],
            self.vehicle[1] - self.deck[1],
            self.deck[2] - self.vehicle[2],
        ]
    }
}

/// Reads a time series written by [`write_csv`] (`timeseries.csv`, or a campaign's
/// `series/run-NNNNNN.csv`). Errors name the file, the line and the column.
pub fn read_series(path: &Path) -> anyhow::Result<Vec<Row>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    parse_series(&text).with_context(|| format!("{}: not a deckland time series", path.display()))
}

/// Parses the text of a time series; see [`read_series`].
pub fn parse_series(text: &str) -> anyhow::Result<Vec<Row>> {
    let mut lines = text.lines().enumerate();
    let Some((_, header)) = lines.next() else {
        bail!("empty file (no header line)");
    };
    let header: Vec<&str> = header.trim_end_matches('\r').split(',').collect();
    let index: HashMap<&str, usize> = header.iter().enumerate().map(|(i, h)| (*h, i)).collect();
    let col = |name: &str| -> anyhow::Result<usize> {
        index
            .get(name)
            .copied()
            .with_context(|| format!("no column `{name}` in the header"))
    };
    let cols = |group: &str, names: &[&str]| -> anyhow::Result<Vec<usize>> {
        names.iter().map(|n| col(&column(group, n))).collect()
    };
    let t_col = col(TIME)?;
    let phase_col = col(PHASE)?;
    let truth_cols = cols(TRUTH, &STATE_NAMES)?;
    let est_cols = cols(ESTIMATE, &STATE_NAMES)?;
    let sigma_cols = cols(SIGMA, &STATE_NAMES)?;
    let vehicle_cols = cols(VEHICLE, &NED_AXES)?;
    let deck_cols = cols(DECK, &NED_AXES)?;
    let mut rows = Vec::new();
    for (i, line) in lines {
        let line = line.trim_end_matches('\r');
        if line.is_empty() {
            continue;
        }
        let lineno = i + 1;
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != header.len() {
            bail!(
                "line {lineno}: {} fields, the header has {}",
                f.len(),
                header.len()
            );
        }
        let num = |c: usize, optional: bool| -> anyhow::Result<f64> {
            let s = f[c].trim();
            if s.is_empty() && optional {
                return Ok(f64::NAN);
            }
            match s.parse::<f64>() {
                Ok(v) if v.is_finite() || optional => Ok(v),
                _ => bail!(
                    "line {lineno}: column `{}`: `{s}` is not a number",
                    header[c]
                ),
            }
        };
        let arr = |cs: &[usize], optional: bool| -> anyhow::Result<Vec<f64>> {
            cs.iter().map(|&c| num(c, optional)).collect()
        };
        let to12 = |v: Vec<f64>| -> [f64; NX] {
            let mut a = [f64::NAN; NX];
            a.copy_from_slice(&v);
            a
        };
        let to3 = |v: Vec<f64>| -> [f64; 3] { [v[0], v[1], v[2]] };
        rows.push(Row {
            t: num(t_col, false)?,
            phase: f[phase_col].trim().to_string(),
            truth: to12(arr(&truth_cols, false)?),
            est: to12(arr(&est_cols, true)?),
            sigma: to12(arr(&sigma_cols, true)?),
            vehicle: to3(arr(&vehicle_cols, false)?),
            deck: to3(arr(&deck_cols, false)?),
        });
    }
    if rows.is_empty() {
        bail!("no rows after the header");
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> String {
        csv_header().join(",")
    }

    #[test]
    fn bad_series_give_the_line_and_column() {
        let h = header();
        let n = h.split(',').count();
        let good: Vec<String> = (0..n)
            .map(|i| {
                if i == 1 {
                    "approach".into()
                } else {
                    "0.5".into()
                }
            })
            .collect();
        let ok = format!("{h}\n{}\n", good.join(","));
        assert_eq!(parse_series(&ok).unwrap().len(), 1);
        let e = format!("{:#}", parse_series("").unwrap_err());
        assert!(e.contains("empty"), "{e}");
        let e = format!(
            "{:#}",
            parse_series(&h.replace("truth_z,", "")).unwrap_err()
        );
        assert!(e.contains("`truth_z`"), "{e}");
        let e = format!("{:#}", parse_series(&format!("{h}\n1,2\n")).unwrap_err());
        assert!(e.contains("line 2") && e.contains("2 fields"), "{e}");
        let mut bad = good.clone();
        bad[2] = "abc".into();
        let e = format!(
            "{:#}",
            parse_series(&format!("{h}\n{}\n", bad.join(","))).unwrap_err()
        );
        assert!(
            e.contains("line 2") && e.contains("`truth_x`") && e.contains("abc"),
            "{e}"
        );
        let e = format!("{:#}", parse_series(&format!("{h}\n")).unwrap_err());
        assert!(e.contains("no rows"), "{e}");
        // A missing estimate is allowed, a missing truth is not.
        let mut est = good.clone();
        est[14] = String::new();
        assert!(parse_series(&format!("{h}\n{}\n", est.join(","))).is_ok());
        let mut truth = good;
        truth[3] = String::new();
        assert!(parse_series(&format!("{h}\n{}\n", truth.join(","))).is_err());
    }
}
