//! The wear ledger of a run directory: `wear.csv` ([`WearRow`], one row a journaled trial) and
//! the totals in `summary.json` ([`WearTotals`]), built by `slimdog run` from the journal (the
//! proxies a real robot's sensors give, in every trial's episode summary) and, with the
//! simulator, from its `wear_truth.jsonl` (the ground truth's figures of each trial,
//! [`TruthWear`]). The CSV is written and read through the row's serde type, columns by name.

use std::path::Path;

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use slimdog_optimizer::journal::TrialRecord;
use slimdog_protocol::shm::ProxyWear;
use slimdog_protocol::wear::{SESSIONS_FILE, Session, TRUTH_FILE, TruthWear};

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
    /// The file's name.
    pub const NAME: &'static str = "wear.csv";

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
    pub fn columns() -> anyhow::Result<Vec<String>> {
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
    pub fn to_csv(rows: &[WearRow]) -> anyhow::Result<String> {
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
    pub fn parse(path: &Path, text: &str) -> anyhow::Result<Vec<WearRow>> {
        let mut lines = text.lines();
        let head: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
        for needed in LEADING.iter().take(2) {
            if !head.iter().any(|h| h.trim() == *needed) {
                bail!("{}: no column {needed} in the header", path.display());
            }
        }
        let truth_cols = truth_columns()?;
        let mut rows = Vec::new();
        for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            let mut flat = Map::new();
            for (name, cell) in head.iter().zip(line.split(',')) {
                let cell = cell.trim();
                if cell.is_empty() {
                    continue;
                }
                let v = if let Ok(u) = cell.parse::<u64>() {
                    Value::from(u)
                } else if let Ok(f) = cell.parse::<f64>() {
                    Value::from(f)
                } else {
                    Value::from(cell)
                };
                flat.insert(name.trim().to_string(), v);
            }
            // The ground truth: absent when none of its cells is filled (a real robot), else it
            // must read whole (a damaged cell is an error, not a silently missing truth).
            let mut truth = Map::new();
            for c in &truth_cols {
                if let Some(v) = flat.remove(c) {
                    truth.insert(c.clone(), v);
                }
            }
            let at = || format!("{}:{}", path.display(), i + 2);
            let mut row: WearRow = serde_json::from_value(unflatten(flat))
                .with_context(|| format!("{}: not a row of the wear ledger", at()))?;
            if !truth.is_empty() {
                row.truth = Some(
                    serde_json::from_value(unflatten(truth))
                        .with_context(|| format!("{}: its ground truth is damaged", at()))?,
                );
            }
            rows.push(row);
        }
        Ok(rows)
    }

    /// Read `dir`'s wear.csv.
    pub fn load(dir: &Path) -> anyhow::Result<Vec<WearRow>> {
        let path = dir.join(Self::NAME);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&path, &text)
    }
}

/// A value's JSON object as flat cells: arrays become `name_0`, `name_1`, ...
fn flatten(v: Value, out: &mut Map<String, Value>) -> anyhow::Result<()> {
    let Value::Object(obj) = v else {
        bail!("a wear row is not a JSON object");
    };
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
    Ok(())
}

/// A row as flat cells: its own columns, then its ground truth's.
fn flat_cells(row: &WearRow) -> anyhow::Result<Map<String, Value>> {
    let mut out = Map::new();
    flatten(serde_json::to_value(row)?, &mut out)?;
    if let Some(t) = &row.truth {
        flatten(serde_json::to_value(t)?, &mut out)?;
    }
    Ok(out)
}

/// The columns of the ground truth (a [`TruthWear`]'s flat cells).
fn truth_columns() -> anyhow::Result<Vec<String>> {
    let mut out = Map::new();
    let example = TruthWear {
        first_fall_device_time_us: Some(0),
        ..TruthWear::default()
    };
    flatten(serde_json::to_value(example)?, &mut out)?;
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
/// read (a torn line of a killed simulator, a damaged one) is said, naming it, and skipped: the
/// other trials' wear is kept.
pub fn load_truth(dir: &Path) -> anyhow::Result<Vec<TruthWear>> {
    let path = dir.join(TRUTH_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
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
pub fn note_session(dir: &Path, session: u32, records_before: usize) -> anyhow::Result<()> {
    use std::io::Write;
    let path = dir.join(SESSIONS_FILE);
    let line = serde_json::to_string(&Session {
        session,
        records_before,
    })? + "\n";
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    f.write_all(line.as_bytes())
        .and_then(|()| f.sync_data())
        .with_context(|| format!("writing {}", path.display()))
}

/// The sessions noted in `dir` (none without the file; a damaged line is skipped).
pub fn load_sessions(dir: &Path) -> Vec<Session> {
    std::fs::read_to_string(dir.join(SESSIONS_FILE))
        .map(|t| {
            t.lines()
                .filter_map(|l| serde_json::from_str(l).ok())
                .collect()
        })
        .unwrap_or_default()
}

/// Join the journal's trials with the simulator's segments. Each trial belongs to the session
/// (`slimdog run`'s invocation) it was journaled in, by `sessions`' record counts; it takes the
/// first of that session's segments after the last one taken that holds its trot (segments
/// and trials are in the order they happened). Without sessions (a directory from before
/// them), all are one. The segments no trial takes (the runs of trials cut short and run again,
/// a stand before the first trial, a limp robot after the servos went off) are summed as
/// unattributed. With no segments at all (a real robot), the rows carry the proxies alone.
pub fn join(
    records: &[TrialRecord],
    segments: &[TruthWear],
    sessions: &[Session],
) -> (Vec<WearRow>, WearTotals) {
    // The session of record i: the last one that started at or before it.
    let session_of = |i: usize| -> Option<u32> {
        sessions
            .iter()
            .filter(|s| s.records_before <= i)
            .max_by_key(|s| (s.records_before, s.session))
            .map(|s| s.session)
    };
    let mut rows = Vec::with_capacity(records.len());
    let mut taken = vec![false; segments.len()];
    let mut next = 0;
    for (i, r) in records.iter().enumerate() {
        let [t0, t1] = r.figures.trot_device_time_us;
        let session = session_of(i);
        let same = |k: usize| session.is_none_or(|s| segments[k].session == s);
        let found =
            (next..segments.len()).find(|&k| t1 > 0 && same(k) && segments[k].holds(t0, t1));
        let truth = found.map(|k| {
            taken[k] = true;
            next = k + 1;
            segments[k].clone()
        });
        rows.push(WearRow::new(r, truth));
    }
    let mut unattributed: Option<TruthWear> = None;
    for (s, _) in segments.iter().zip(&taken).filter(|(_, t)| !**t) {
        match &mut unattributed {
            Some(u) => u.absorb(s),
            None => unattributed = Some(s.clone()),
        }
    }
    let totals = totals(&rows, unattributed);
    (rows, totals)
}

/// The totals of `rows`.
pub fn totals(rows: &[WearRow], unattributed: Option<TruthWear>) -> WearTotals {
    let mut t = WearTotals {
        trials: rows.len(),
        unattributed,
        ..WearTotals::default()
    };
    for r in rows {
        if let Some(w) = &r.truth {
            if w.falls > 0 {
                t.trials_fallen += 1;
            }
            match &mut t.truth {
                Some(sum) => sum.absorb(w),
                None => t.truth = Some(w.clone()),
            }
        }
        t.accel_peak_m_s2 = t.accel_peak_m_s2.max(r.proxy.accel_peak_m_s2);
        t.imu_saturated_samples += u64::from(r.proxy.imu_saturated_samples);
        t.gauge_over_capacity_s += r.proxy.gauge_over_capacity_s;
        t.safe_stops += u64::from(r.safe_stops);
        t.attitude_falls += u64::from(r.proxy.attitude_falls);
    }
    t
}

/// Write `dir`'s wear.csv from its journal records and the simulator's segments; the totals.
pub fn write(dir: &Path, records: &[TrialRecord]) -> anyhow::Result<WearTotals> {
    let segments = load_truth(dir)?;
    let (rows, totals) = join(records, &segments, &load_sessions(dir));
    let path = dir.join(WearRow::NAME);
    slimdog_protocol::files::write_atomic(&path, WearRow::to_csv(&rows)?.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(totals)
}

#[cfg(test)]
mod tests {
    use super::*;
    use slimdog_optimizer::journal::Figures;

    fn record(trial: u32, trot: [u64; 2]) -> TrialRecord {
        TrialRecord {
            trial,
            kind: "search".into(),
            x: vec![80.0, 0.5, -0.25, 1.0, 0.0],
            support_m: Some(0.45),
            y: 50.0,
            figures: Figures {
                fitness_pct: 50.0,
                trot_device_time_us: trot,
                proxy_wear: slimdog_protocol::shm::ProxyWear {
                    accel_peak_m_s2: 14.5,
                    accel_rms_m_s2: 1.25,
                    imu_saturated_samples: 2,
                    imu_samples: 3400,
                    gauge_peak_n: 30.5,
                    gauge_over_capacity_s: 0.0125,
                    gauge_samples: 1360,
                    attitude_falls: 1,
                    tilted_s: 0.5,
                },
                ..Figures::default()
            },
        }
    }

    fn segment(segment: u32, span: [u64; 2], falls: u32, work: f64) -> TruthWear {
        TruthWear {
            segment,
            device_time_us: span,
            falls,
            first_fall_device_time_us: (falls > 0).then_some(span[0] + 3_000_000),
            servo_work_j: work,
            servo_saturated_s: std::array::from_fn(|i| i as f64 * 0.5),
            ..TruthWear::default()
        }
    }

    #[test]
    fn trials_take_their_segments_in_order_and_the_rest_is_unattributed() {
        // Segment 0: the stand; 1: trial 0; 2: a run cut short; 3: trial 1 run again; then the
        // simulator restarted (device time from 0): 0 again, and trial 2 in segment 1.
        let segments = vec![
            segment(0, [0, 0], 0, 0.5),
            segment(1, [5000, 20_000_000], 0, 10.0),
            segment(2, [20_005_000, 21_000_000], 1, 2.0),
            segment(3, [21_005_000, 40_000_000], 1, 10.0),
            segment(0, [0, 0], 0, 0.25),
            segment(1, [5000, 20_000_000], 0, 10.0),
        ];
        let records = vec![
            record(0, [2_000_000, 17_000_000]),
            record(1, [23_000_000, 38_000_000]),
            record(2, [2_000_000, 17_000_000]),
        ];
        let (rows, t) = join(&records, &segments, &[]);
        assert_eq!(rows[0].truth.as_ref().unwrap().segment, 1);
        assert_eq!(
            rows[1].truth.as_ref().unwrap().device_time_us[0],
            21_005_000
        );
        assert_eq!(
            rows[1].time_to_fall_s,
            Some(1.005),
            "the fall at 24.005 s, the trot from 23 s"
        );
        assert_eq!(rows[2].truth.as_ref().unwrap().servo_work_j, 10.0);
        assert_eq!(rows[0].time_to_fall_s, None);
        let u = t.unattributed.as_ref().unwrap();
        assert_eq!(
            u.servo_work_j,
            0.5 + 2.0 + 0.25,
            "the stands and the cut run"
        );
        assert_eq!(u.falls, 1);
        assert_eq!(t.truth.as_ref().unwrap().servo_work_j, 30.0);
        assert_eq!(t.trials_fallen, 1);
        assert_eq!(t.imu_saturated_samples, 6);
        assert!((t.gauge_over_capacity_s - 0.0375).abs() < 1e-12);
        // A real robot: no segments, the proxies alone.
        let (rows, t) = join(&records, &[], &[]);
        assert!(rows.iter().all(|r| r.truth.is_none()));
        assert_eq!(t.truth, None);
        assert_eq!(t.accel_peak_m_s2, 14.5);
    }

    #[test]
    fn a_resumed_run_matches_each_trial_within_its_own_session() {
        // Session 1 journaled trials 0 and 1, but the simulator was killed before trial 1's
        // segment was written; session 2 (device time from 0 again, the same windows in
        // lockstep) ran trials 2 and 3.
        let stamp = |session: u32, mut w: TruthWear| {
            w.session = session;
            w
        };
        let segments = vec![
            stamp(1, segment(1, [5000, 20_000_000], 0, 1.0)),
            stamp(2, segment(1, [5000, 20_000_000], 0, 2.0)),
            stamp(2, segment(2, [20_005_000, 40_000_000], 0, 3.0)),
        ];
        let records = vec![
            record(0, [2_000_000, 17_000_000]),
            record(1, [23_000_000, 38_000_000]),
            record(2, [2_000_000, 17_000_000]),
            record(3, [23_000_000, 38_000_000]),
        ];
        let sessions = [
            Session {
                session: 1,
                records_before: 0,
            },
            Session {
                session: 2,
                records_before: 2,
            },
        ];
        let (rows, t) = join(&records, &segments, &sessions);
        let work: Vec<Option<f64>> = rows
            .iter()
            .map(|r| r.truth.as_ref().map(|w| w.servo_work_j))
            .collect();
        assert_eq!(work, [Some(1.0), None, Some(2.0), Some(3.0)]);
        assert_eq!(t.unattributed, None);
        // Without the sessions, trial 1 would take session 2's second segment.
        let (rows, _) = join(&records, &segments, &[]);
        assert_eq!(rows[1].truth.as_ref().unwrap().servo_work_j, 3.0);
    }

    #[test]
    fn wear_csv_reads_back_through_its_serde_type() {
        let records = vec![record(0, [2_000_000, 17_000_000]), record(1, [0, 0])];
        let (mut rows, _) = join(&records, &[segment(1, [5000, 20_000_000], 2, 7.5)], &[]);
        rows[1].support_cm = None;
        let text = WearRow::to_csv(&rows).unwrap();
        assert!(text.starts_with("trial,kind,support_cm,"), "{text}");
        assert!(text.contains(",servo_saturated_s_11,"), "{text}");
        let back = WearRow::parse(Path::new("w.csv"), &text).unwrap();
        assert_eq!(back, rows);
        assert!(back[1].truth.is_none());
        // Columns found by name: reversed, the same rows.
        let rev: String = text
            .lines()
            .map(|l| {
                let mut c: Vec<&str> = l.split(',').collect();
                c.reverse();
                c.join(",") + "\n"
            })
            .collect();
        assert_eq!(WearRow::parse(Path::new("w.csv"), &rev).unwrap(), rows);
        let e = WearRow::parse(Path::new("w.csv"), &text.replacen("kind", "kinds", 1));
        assert_eq!(
            e.unwrap_err().to_string(),
            "w.csv: no column kind in the header"
        );
        let bad = text
            .replacen("search", "search,x", 1)
            .replace(",2,", ",two,");
        assert!(WearRow::parse(Path::new("w.csv"), &bad).is_err());
    }
}
