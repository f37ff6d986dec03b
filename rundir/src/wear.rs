//! The wear files of a run directory: `wear.csv` ([`WearRow`], one row a journaled trial,
//! written and read through the row's serde type, columns by name), the totals kept in
//! `summary.json` ([`WearTotals`]), the simulator's `wear_truth.jsonl` (its ground truth of each
//! trial, [`TruthWear`]) and `wear_sessions.jsonl` (where each invocation's trials begin).
//! `slimdog run` joins them (`slimdog::wear`).

use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use slimdog_protocol::shm::ProxyWear;
use slimdog_protocol::wear::{Session, TruthWear};

use crate::csv::{self, CsvError, Table};
use crate::journal::TrialRecord;
use crate::{FileError, RunDir};

/// One row of `wear.csv`: a journaled trial's wear.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WearRow {
    /// Trial index, from 0.
    pub trial: u32,
    /// "search" or "replay".
    pub kind: String,
    /// The support height, cm (absent: no rope).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub support_cm: Option<f64>,
    /// The trial's fitness, %.
    pub fitness_pct: f64,
    /// Safe stops in the trial.
    pub safe_stops: u32,
    /// Runs of the trial cut short before it (their wear is in the run's unattributed total).
    pub cut_short: u32,
    /// What the robot's own sensors showed over the trial (its columns are the proxies' names).
    #[serde(flatten)]
    pub proxy: ProxyWear,
    /// From the trot's start to the first fall, s (0: fallen before the trot; absent: no fall,
    /// or no ground truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_to_fall_s: Option<f64>,
    /// How the trial ended (`TrialEnd::name`: "completed", a fall the controller saw, ...;
    /// absent in older files: completed).
    #[serde(default = "completed")]
    pub end_reason: String,
    /// When the controller saw the robot fall, s into the trot (absent: it did not).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller_fall_s: Option<f64>,
    /// The simulator's ground truth of the trial (absent on a real robot). Its columns are
    /// those of [`TruthWear`], written and read through its own serde type.
    #[serde(skip)]
    pub truth: Option<TruthWear>,
}

fn completed() -> String {
    "completed".to_string()
}

/// The columns that lead the file, in this order; the rest follow sorted by name.
const LEADING: [&str; 3] = ["trial", "kind", "support_cm"];

impl WearRow {
    /// The row of a journaled trial and, with the simulator, its ground truth.
    pub fn new(r: &TrialRecord, truth: Option<TruthWear>) -> Self {
        let g = &r.figures;
        let time_to_fall_s = truth.as_ref().and_then(|t| {
            t.first_fall_device_time_us
                .map(|fall| fall.saturating_sub(g.trot_device_time_us[0]) as f64 / 1e6)
        });
        Self {
            trial: r.trial,
            kind: r.kind.clone(),
            support_cm: r.support_m.map(|m| m * 100.0),
            fitness_pct: g.fitness_pct,
            safe_stops: g.safe_stops,
            cut_short: g.cut_short,
            proxy: g.proxy_wear,
            time_to_fall_s,
            end_reason: g.end_reason.clone(),
            controller_fall_s: g.fall_trot_s,
            truth,
        }
    }

    /// The header's columns (every column a row with ground truth has).
    pub fn columns() -> Result<Vec<String>, serde_json::Error> {
        let example = Self {
            trial: 0,
            kind: String::new(),
            support_cm: Some(0.0),
            fitness_pct: 0.0,
            safe_stops: 0,
            cut_short: 0,
            proxy: ProxyWear::default(),
            time_to_fall_s: Some(0.0),
            end_reason: String::new(),
            controller_fall_s: Some(0.0),
            truth: Some(TruthWear {
                first_fall_device_time_us: Some(0),
                ..TruthWear::default()
            }),
        };
        let cells = flat_cells(&example)?;
        let mut names: Vec<String> = cells.keys().cloned().collect();
        names.sort_by_key(|n| {
            (
                LEADING.iter().position(|l| l == n).unwrap_or(LEADING.len()),
                n.clone(),
            )
        });
        Ok(names)
    }

    /// The whole file for `rows` (a cell a row lacks is empty).
    pub fn to_csv(rows: &[WearRow]) -> Result<String, serde_json::Error> {
        let columns = Self::columns()?;
        let mut text = columns.join(",") + "\n";
        for r in rows {
            let cells = flat_cells(r)?;
            let line: Vec<String> = columns
                .iter()
                .map(|c| match cells.get(c) {
                    Some(Value::String(s)) => s.clone(),
                    Some(Value::Null) | None => String::new(),
                    Some(v) => v.to_string(),
                })
                .collect();
            text.push_str(&line.join(","));
            text.push('\n');
        }
        Ok(text)
    }

    /// Parse a file's text through its header (`path` names it in errors).
    pub fn parse(path: &Path, text: &str) -> Result<Vec<WearRow>, CsvError> {
        let table = Table::parse(path, text);
        table.columns(&LEADING[..2])?;
        let truth_cols = truth_columns().map_err(|e| CsvError::BadRow {
            path: path.to_path_buf(),
            line: 1,
            reason: e.to_string(),
        })?;
        let mut rows = Vec::new();
        for line in table.rows() {
            let mut flat = Map::new();
            for (name, cell) in line.named() {
                let v = if let Ok(u) = cell.parse::<u64>() {
                    Value::from(u)
                } else if let Ok(f) = cell.parse::<f64>() {
                    Value::from(f)
                } else {
                    Value::from(cell)
                };
                flat.insert(name.to_string(), v);
            }
            // The ground truth: absent when none of its cells is filled (a real robot), else it
            // must read whole (a damaged cell is an error, not a silently missing truth).
            let mut truth = Map::new();
            for c in &truth_cols {
                if let Some(v) = flat.remove(c) {
                    truth.insert(c.clone(), v);
                }
            }
            let mut row: WearRow = serde_json::from_value(unflatten(flat))
                .map_err(|e| line.error(format!("not a row of the wear ledger ({e})")))?;
            if !truth.is_empty() {
                row.truth = Some(
                    serde_json::from_value(unflatten(truth))
                        .map_err(|e| line.error(format!("its ground truth is damaged ({e})")))?,
                );
            }
            rows.push(row);
        }
        Ok(rows)
    }

    /// Read `dir`'s wear.csv.
    pub fn load(dir: &Path) -> Result<Vec<WearRow>, CsvError> {
        let path = RunDir::new(dir).wear();
        Self::parse(&path, &csv::read(&path)?)
    }
}

/// A value's JSON object as flat cells: arrays become `name_0`, `name_1`, ... (a value that
/// is not an object, which the row types never serialise to, gives no cells).
fn flatten(v: Value, out: &mut Map<String, Value>) {
    let Value::Object(obj) = v else { return };
    for (k, v) in obj {
        match v {
            Value::Array(items) => {
                for (i, item) in items.into_iter().enumerate() {
                    out.insert(format!("{k}_{i}"), item);
                }
            }
            v => {
                out.insert(k, v);
            }
        }
    }
}

/// A row as flat cells: its own columns, then its ground truth's.
fn flat_cells(row: &WearRow) -> Result<Map<String, Value>, serde_json::Error> {
    let mut out = Map::new();
    flatten(serde_json::to_value(row)?, &mut out);
    if let Some(t) = &row.truth {
        flatten(serde_json::to_value(t)?, &mut out);
    }
    Ok(out)
}

/// The columns of the ground truth (a [`TruthWear`]'s flat cells).
fn truth_columns() -> Result<Vec<String>, serde_json::Error> {
    let mut out = Map::new();
    let example = TruthWear {
        first_fall_device_time_us: Some(0),
        ..TruthWear::default()
    };
    flatten(serde_json::to_value(example)?, &mut out);
    Ok(out.keys().cloned().collect())
}

/// The inverse of [`flat_cells`]: `name_0`, `name_1`, ... back into the array `name`.
fn unflatten(flat: Map<String, Value>) -> Value {
    let mut out = Map::new();
    let mut arrays: std::collections::BTreeMap<String, Vec<(usize, Value)>> = Default::default();
    for (k, v) in flat {
        match k.rsplit_once('_') {
            Some((base, idx)) if !idx.is_empty() && idx.bytes().all(|b| b.is_ascii_digit()) => {
                if let Ok(i) = idx.parse::<usize>() {
                    arrays.entry(base.to_string()).or_default().push((i, v));
                }
            }
            _ => {
                out.insert(k, v);
            }
        }
    }
    for (base, mut items) in arrays {
        items.sort_by_key(|(i, _)| *i);
        out.insert(
            base,
            Value::Array(items.into_iter().map(|(_, v)| v).collect()),
        );
    }
    Value::Object(out)
}

/// The run's wear, summed over its trials, in `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct WearTotals {
    /// Trials in the ledger.
    pub trials: usize,
    /// Trials with at least one fall (with ground truth).
    pub trials_fallen: usize,
    /// The ground truth over the journaled trials (absent on a real robot).
    pub truth: Option<TruthWear>,
    /// The ground truth the simulator saw outside any journaled trial: the stand before the
    /// first trial, and the runs of trials cut short and run again. Nothing is left out of the
    /// run's wear.
    pub unattributed: Option<TruthWear>,
    /// The largest accelerometer magnitude of any trial, m/s².
    pub accel_peak_m_s2: f64,
    /// IMU samples at the end of their range.
    pub imu_saturated_samples: u64,
    /// Time at or above the load cell's capacity, s.
    pub gauge_over_capacity_s: f64,
    /// Safe stops.
    pub safe_stops: u64,
    /// Falls the controller's attitude estimate showed.
    #[serde(default)]
    pub attitude_falls: u64,
}

/// The simulator's ground-truth segments in `dir` (none without the file). A line that does not
/// read (a torn line of a killed simulator, a damaged one) is said on stderr, naming it, and
/// skipped: the other trials' wear is kept.
pub fn load_truth(dir: &Path) -> Result<Vec<TruthWear>, FileError> {
    let path = RunDir::new(dir).wear_truth();
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(FileError::io(&path, e)),
    };
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<TruthWear>(line) {
            Ok(w) => out.push(w),
            Err(e) => eprintln!(
                "slimdog: {}:{}: a damaged line skipped ({e})",
                path.display(),
                i + 1
            ),
        }
    }
    Ok(out)
}

/// Note the start of an invocation's session in `dir` (appended, synced).
pub fn note_session(dir: &Path, session: u32, records_before: usize) -> Result<(), FileError> {
    use std::io::Write;
    let path = RunDir::new(dir).wear_sessions();
    let line = serde_json::to_string(&Session {
        session,
        records_before,
    })
    .map_err(|e| FileError::parse(&path, e))?
        + "\n";
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(|e| FileError::io(&path, e))?;
    f.write_all(line.as_bytes())
        .and_then(|()| f.sync_data())
        .map_err(|e| FileError::io(&path, e))
}

/// The sessions noted in `dir` (none without the file; a damaged line is skipped).
pub fn load_sessions(dir: &Path) -> Vec<Session> {
    std::fs::read_to_string(RunDir::new(dir).wear_sessions())
        .map(|t| {
            t.lines()
                .filter_map(|l| serde_json::from_str(l).ok())
                .collect()
        })
        .unwrap_or_default()
}
