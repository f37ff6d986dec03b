//! The files `slimdog run` writes into a run directory for people and for the report:
//! `summary.json` ([`Summary`]) and `trials.csv` ([`TrialRow`]); `wear.csv` is [`crate::wear`]'s. Each is defined once here and
//! read back through its type (the CSV through its header). The others have their types with
//! the process that writes them: `best.toml` (`slimdog_optimizer::daemon::BestFile`),
//! `controller-report.json` (`rt_controller::report::ControllerReport`), `ground_truth.csv`
//! (`slimdog_sim::truth`), `journal.jsonl` (`slimdog_optimizer::journal`).

use std::path::Path;

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use slimdog_optimizer::daemon::Merit;
use slimdog_optimizer::journal::TrialRecord;
use slimdog_protocol::PARAM_NAMES;

use crate::run::{FixedRun, Mode};

/// Wake-up lateness of the control loop, µs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Lateness {
    /// Median.
    pub p50: u32,
    /// 99th percentile.
    pub p99: u32,
    /// Largest.
    pub max: u32,
}

/// `summary.json`: what a run (or a replay) did, written when it stops, complete or not.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The experiment's name.
    pub experiment: String,
    /// The seed.
    pub seed: u64,
    /// Lockstep or real time.
    pub mode: Mode,
    /// A real robot's serial port.
    pub serial: Option<String>,
    /// Whether the processes were pinned to CPUs.
    pub pinned: bool,
    /// A replay's parameter set.
    pub fixed: Option<FixedRun>,
    /// The iceoryx2 instance name.
    pub instance: String,
    /// Trials journaled.
    pub trials: usize,
    /// P1's fitness, %.
    pub best_fitness_pct: Option<f64>,
    /// P1 (kept under this name for readers of older summaries).
    pub best_params: Option<Merit>,
    /// Best of all search trials.
    pub p1: Option<Merit>,
    /// Best of the first `p2_trials`.
    pub p2: Option<Merit>,
    /// P2 re-run at the final support.
    pub p3: Option<Merit>,
    /// Wall time, s.
    pub wall_s: f64,
    /// Simulated (device) time, s.
    pub simulated_s: f64,
    /// Simulated over wall time.
    pub realtime_factor: f64,
    /// Control ticks.
    pub control_ticks: u64,
    /// Overruns.
    pub overruns: u64,
    /// Ticks without a fresh answer.
    pub stale_ticks: u64,
    /// Safe stops.
    pub safe_stops: u64,
    /// The last safe stop's reason.
    pub safe_stop_reason: Option<String>,
    /// Wake-up lateness.
    pub lateness_us: Lateness,
    /// Optimizer restarts from its journal.
    pub optimizer_restarts: u32,
    /// Summaries re-sent for a re-planned trial.
    pub repeated_summaries: u64,
    /// Why the recording was lost (the bridge's exit), if it was.
    pub recording_lost: Option<String>,
    /// The wear ledger's totals (`wear.csv` has each trial's). Absent in older summaries.
    #[serde(default)]
    pub wear: Option<crate::wear::WearTotals>,
    /// Whether the run finished.
    pub complete: bool,
    /// Why not.
    pub error: Option<String>,
}

impl Summary {
    /// The name in a run directory.
    pub const NAME: &'static str = "summary.json";

    /// Read `dir`'s summary.
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let path = dir.join(Self::NAME);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{} is damaged", path.display()))
    }

    /// Write it into `dir`, atomically.
    pub fn write(&self, dir: &Path) -> anyhow::Result<()> {
        let path = dir.join(Self::NAME);
        let text = serde_json::to_string_pretty(self)? + "\n";
        slimdog_protocol::files::write_atomic(&path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))
    }
}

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
    pub x: [f64; 5],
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
    /// The file's name.
    pub const NAME: &'static str = "trials.csv";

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
        let mut x = [0.0; 5];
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
        let mut text = Self::columns().join(",") + "\n";
        for r in rows {
            text.push_str(&r.cells().join(","));
            text.push('\n');
        }
        text
    }

    /// Parse a file's text through its header (`path` names it in errors).
    pub fn parse(path: &Path, text: &str) -> anyhow::Result<Vec<TrialRow>> {
        let mut lines = text.lines();
        let head: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
        let index = |name: &str| -> anyhow::Result<usize> {
            head.iter()
                .position(|h| h.trim() == name)
                .with_context(|| format!("{}: no column {name} in the header", path.display()))
        };
        let cols: Vec<usize> = Self::columns()
            .iter()
            .map(|n| index(n))
            .collect::<anyhow::Result<_>>()?;
        let mut rows = Vec::new();
        for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            let cells: Vec<&str> = line.split(',').collect();
            let cell = |k: usize| cells.get(cols[k]).copied().unwrap_or("").trim();
            let num = |k: usize| -> anyhow::Result<f64> {
                cell(k).parse::<f64>().with_context(|| {
                    format!(
                        "{}:{}: column {}: {:?} is not a number",
                        path.display(),
                        i + 2,
                        Self::columns()[k],
                        cell(k)
                    )
                })
            };
            let kind = cell(1).to_string();
            if kind.is_empty() {
                bail!("{}:{}: no kind", path.display(), i + 2);
            }
            let support_cm = match cell(2) {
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
    pub fn load(dir: &Path) -> anyhow::Result<Vec<TrialRow>> {
        let path = dir.join(Self::NAME);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&path, &text)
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
