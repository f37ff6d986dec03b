//! `trials.csv`: one row a journaled trial ([`TrialRow`]), written by `slimdog run` from the
//! journal for people and spreadsheets, read back by the report through its header.

use std::path::Path;

use slimdog_protocol::{PARAM_COUNT, PARAM_NAMES};

use crate::RunDir;
use crate::csv::{self, CsvError, Table};
use crate::journal::TrialRecord;

/// One row of `trials.csv`: a journaled trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRow {
    /// Trial index, from 0.
    pub trial: u32,
    /// "search" or "replay".
    pub kind: String,
    /// The support height, cm (None: no rope).
    pub support_cm: Option<f64>,
    /// h (mm), kp1, kv1, kp2, kv2.
    pub x: [f64; PARAM_COUNT],
    /// Fitness, %.
    pub fitness_pct: f64,
    /// Mean rope force, N.
    pub mean_force_n: f64,
    /// Peak rope force, N.
    pub peak_force_n: f64,
    /// Σ 1/F, 1/N.
    pub inverse_force_sum: f64,
    /// Gauge samples.
    pub gauge_samples: u32,
    /// Stale ticks.
    pub stale_ticks: u32,
    /// Overruns.
    pub overruns: u32,
    /// Safe stops.
    pub safe_stops: u32,
}

/// The columns after the parameters.
const FIGURE_COLUMNS: [&str; 8] = [
    "fitness_pct",
    "mean_force_n",
    "peak_force_n",
    "inverse_force_sum",
    "gauge_samples",
    "stale_ticks",
    "overruns",
    "safe_stops",
];

impl TrialRow {
    /// The header's columns.
    pub fn columns() -> Vec<&'static str> {
        let mut c = vec!["trial", "kind", "support_cm"];
        c.extend(PARAM_NAMES);
        c.extend(FIGURE_COLUMNS);
        c
    }

    /// The row of a journaled trial.
    pub fn from_record(r: &TrialRecord) -> Self {
        let g = &r.figures;
        let mut x = [0.0; PARAM_COUNT];
        for (d, s) in x.iter_mut().zip(&r.x) {
            *d = *s;
        }
        Self {
            trial: r.trial,
            kind: r.kind.clone(),
            support_cm: r.support_m.map(|m| m * 100.0),
            x,
            fitness_pct: g.fitness_pct,
            mean_force_n: g.mean_force_n,
            peak_force_n: g.peak_force_n,
            inverse_force_sum: g.inverse_force_sum,
            gauge_samples: g.gauge_samples,
            stale_ticks: g.stale_ticks,
            overruns: g.overruns,
            safe_stops: g.safe_stops,
        }
    }

    fn cells(&self) -> Vec<String> {
        let mut c = vec![
            self.trial.to_string(),
            self.kind.clone(),
            self.support_cm
                .map_or("none".to_string(), |cm| format!("{cm:.1}")),
        ];
        c.extend(self.x.iter().map(f64::to_string));
        c.extend([
            self.fitness_pct.to_string(),
            self.mean_force_n.to_string(),
            self.peak_force_n.to_string(),
            self.inverse_force_sum.to_string(),
            self.gauge_samples.to_string(),
            self.stale_ticks.to_string(),
            self.overruns.to_string(),
            self.safe_stops.to_string(),
        ]);
        c
    }

    /// The whole file for `rows`.
    pub fn to_csv(rows: &[TrialRow]) -> String {
        csv::write(&Self::columns(), rows.iter().map(Self::cells))
    }

    /// Parse a file's text through its header (`path` names it in errors).
    pub fn parse(path: &Path, text: &str) -> Result<Vec<TrialRow>, CsvError> {
        let table = Table::parse(path, text);
        let cols = table.columns(&Self::columns())?;
        let mut rows = Vec::new();
        for row in table.rows() {
            let num = |k: usize| row.number(&cols, k);
            let kind = row.text(&cols, 1).to_string();
            if kind.is_empty() {
                return Err(row.error("no kind"));
            }
            let support_cm = match row.text(&cols, 2) {
                "none" => None,
                _ => Some(num(2)?),
            };
            rows.push(TrialRow {
                trial: num(0)? as u32,
                kind,
                support_cm,
                x: [num(3)?, num(4)?, num(5)?, num(6)?, num(7)?],
                fitness_pct: num(8)?,
                mean_force_n: num(9)?,
                peak_force_n: num(10)?,
                inverse_force_sum: num(11)?,
                gauge_samples: num(12)? as u32,
                stale_ticks: num(13)? as u32,
                overruns: num(14)? as u32,
                safe_stops: num(15)? as u32,
            });
        }
        Ok(rows)
    }

    /// Read `dir`'s trials.csv.
    pub fn load(dir: &Path) -> Result<Vec<TrialRow>, CsvError> {
        let path = RunDir::new(dir).trials();
        Self::parse(&path, &csv::read(&path)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trials_csv_reads_back_through_its_header() {
        let rows = vec![
            TrialRow {
                trial: 0,
                kind: "search".into(),
                support_cm: Some(47.5),
                x: [80.0, 0.5, -0.25, 1.0, 0.0],
                fitness_pct: 42.125,
                mean_force_n: 11.5,
                peak_force_n: 20.25,
                inverse_force_sum: 0.5,
                gauge_samples: 1200,
                stale_ticks: 0,
                overruns: 1,
                safe_stops: 0,
            },
            TrialRow {
                trial: 1,
                kind: "replay".into(),
                support_cm: None,
                x: [100.0, 1.0, 1.0, -1.0, -1.0],
                fitness_pct: 100.0,
                mean_force_n: 0.0,
                peak_force_n: 0.0,
                inverse_force_sum: 0.0,
                gauge_samples: 1200,
                stale_ticks: 2,
                overruns: 0,
                safe_stops: 0,
            },
        ];
        let text = TrialRow::to_csv(&rows);
        assert!(text.starts_with("trial,kind,support_cm,h_mm,kp1,kv1,kp2,kv2,fitness_pct,"));
        assert_eq!(TrialRow::parse(Path::new("t.csv"), &text).unwrap(), rows);
        let e = TrialRow::parse(Path::new("t.csv"), &text.replace("kv2", "kv3")).unwrap_err();
        assert_eq!(e.to_string(), "t.csv: no column kv2 in the header");
    }
}
