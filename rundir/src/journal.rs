//! The run's journal: `journal.jsonl`, one JSON object a line. The first line names the run
//! (experiment, seed, run id); each further line is one told trial, written and fsynced before
//! the next plan goes out. Reopened, it gives back every trial; a torn last line (a write cut
//! short) is reported and dropped, and so is a torn header (the journal is then begun again); a
//! journal of another run, or of a newer format, is refused.
//!
//! Format versions: 1 had no `end_reason`, `cut_short` or `model` in a record's figures; they
//! read back as "completed", 0 and none. Version 2 readers read both; a newer version is refused
//! with a message naming it.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The journal format's version.
pub const JOURNAL_VERSION: u32 = 2;

/// The journal's name in its header.
pub const JOURNAL_NAME: &str = "slimdog-optimizer";

/// The first line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Header {
    /// Always "slimdog-optimizer".
    pub journal: String,
    /// [`JOURNAL_VERSION`].
    pub version: u32,
    /// The experiment's name.
    pub experiment: String,
    /// The run's identity (experiment, seed, schedule, bounds, settings), hex.
    pub run_id: String,
    /// The seed.
    pub seed: u64,
    /// Trials the run will have (search trials plus P3).
    pub trials: u32,
}

/// `"completed"`: how a trial that ran its full time ended (the default of older journals).
pub fn completed_name() -> String {
    "completed".to_string()
}

/// Episode figures kept with each trial, how the trial ended, and the model that chose it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Figures {
    /// Fitness, % of the weight carried.
    pub fitness_pct: f64,
    /// Σ 1/F over the gauge samples, 1/N.
    pub inverse_force_sum: f64,
    /// Mean rope force, N.
    pub mean_force_n: f64,
    /// Peak rope force, N.
    pub peak_force_n: f64,
    /// Gauge samples.
    pub gauge_samples: u32,
    /// Stale ticks.
    pub stale_ticks: u32,
    /// Overruns.
    pub overruns: u32,
    /// Safe stops.
    pub safe_stops: u32,
    /// 1 when the trot ran its full time.
    pub completed: u8,
    /// Lateness p50, p99, p99.9, max, µs.
    pub lateness_us: [u32; 4],
    /// Device time of the trot's first and last tick, µs (to cut the trot out of the
    /// simulator's ground truth). Absent in journals written before it was kept: 0, 0.
    #[serde(default)]
    pub trot_device_time_us: [u64; 2],
    /// Device time of the trial's first and last tick, µs (to cut the trial out of the
    /// simulator's wear ledger). Absent in older journals: 0, 0.
    #[serde(default)]
    pub trial_device_time_us: [u64; 2],
    /// The wear the robot's own sensors showed over the trial. Absent in older journals.
    #[serde(default)]
    pub proxy_wear: slimdog_protocol::shm::ProxyWear,
    /// How the trial ended (`TrialEnd::name`): "completed", a fall ("fall-tilted", ...: scored
    /// by the fall policy), or for a parameter set told as a failure after `max_cut_short` runs
    /// cut short in a row, the last run's reason.
    #[serde(default = "completed_name")]
    pub end_reason: String,
    /// Runs of this trial cut short before this record (a failure: all of them).
    #[serde(default)]
    pub cut_short: u32,
    /// The fitted model behind the trial's parameters (search trials past the initial design).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelSummary>,
    /// When the robot fell, s into the trot (a fall's `end_reason`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fall_trot_s: Option<f64>,
}

impl Default for Figures {
    fn default() -> Self {
        Self {
            fitness_pct: 0.0,
            inverse_force_sum: 0.0,
            mean_force_n: 0.0,
            peak_force_n: 0.0,
            gauge_samples: 0,
            stale_ticks: 0,
            overruns: 0,
            safe_stops: 0,
            completed: 0,
            lateness_us: [0; 4],
            trot_device_time_us: [0; 2],
            trial_device_time_us: [0; 2],
            proxy_wear: slimdog_protocol::shm::ProxyWear::default(),
            end_reason: completed_name(),
            cut_short: 0,
            model: None,
            fall_trot_s: None,
        }
    }
}

/// One told trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialRecord {
    /// Trial index, 0-based.
    pub trial: u32,
    /// "search" or "replay" (the P3 trial).
    pub kind: String,
    /// The parameters: h (mm), kp1, kv1, kp2, kv2.
    pub x: Vec<f64>,
    /// Support height, m; None: no rope.
    pub support_m: Option<f64>,
    /// The fitness told to the optimiser.
    pub y: f64,
    /// The episode's figures.
    pub figures: Figures,
}

/// The model behind a suggestion: the fitted hyperparameters and how they were found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelSummary {
    /// Lengthscales, unit-cube units (the context's last, when used).
    pub lengthscales: Vec<f64>,
    /// Signal variance, standardised output units.
    pub signal_var: f64,
    /// Noise variance, standardised output units.
    pub noise_var: f64,
    /// Noise standard deviation in output units (of the warped output when warping).
    pub noise_std: f64,
    /// Likelihood evaluations of this fit.
    pub evaluations: u32,
    /// Starts of this fit's search.
    pub starts: u32,
    /// A fresh multi-start (true) or a warm start from the previous fit.
    pub fresh: bool,
    /// The per-observation negative log posterior at the fit.
    pub objective_per_obs: f64,
    /// Parameters the final safety clamp moved (0: none sat at a clamp).
    pub clamped: u32,
    /// The Yeo–Johnson exponent, when warping.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warp_lambda: Option<f64>,
}

/// Why the journal cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    /// I/O.
    #[error("journal {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Another run's journal.
    #[error(
        "journal {path}: belongs to another run ({found}); this run is {expected}: use another run directory"
    )]
    OtherRun {
        /// The file.
        path: PathBuf,
        /// The run the file is of.
        found: String,
        /// This run.
        expected: String,
    },
    /// A newer format than this build reads.
    #[error(
        "journal {path}: format version {found} (this optimizer reads versions 1 to {supported}): use a newer optimizer or another run directory"
    )]
    Version {
        /// The file.
        path: PathBuf,
        /// Its version.
        found: u32,
        /// The newest this build reads.
        supported: u32,
    },
    /// A line other than the last is damaged.
    #[error(
        "journal {path}: line {line} is damaged ({reason}); only a torn last line is dropped, so nothing is run over it"
    )]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// The parser's reason.
        reason: String,
    },
}

/// An open journal.
#[derive(Debug)]
pub struct Journal {
    file: File,
    path: PathBuf,
}

/// What opening found.
#[derive(Debug, Clone, PartialEq)]
pub struct Opened {
    /// Trials already told, in order.
    pub records: Vec<TrialRecord>,
    /// A torn last line that was dropped (its text), if any.
    pub dropped_torn_line: Option<String>,
}

impl Journal {
    /// Open `path` for `header`'s run: create it with the header, or read it back (checking it
    /// is the same run) and drop a torn last line.
    pub fn open(path: &Path, header: &Header) -> Result<(Self, Opened), JournalError> {
        Self::open_accepting(path, header, &[])
    }

    /// [`Journal::open`], also taking a journal whose header has one of `also_ids` for its
    /// run id (the same run's id under an earlier identity scheme).
    pub fn open_accepting(
        path: &Path,
        header: &Header,
        also_ids: &[String],
    ) -> Result<(Self, Opened), JournalError> {
        let io = |source| JournalError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(io)?;
        let mut text = String::new();
        file.read_to_string(&mut text).map_err(io)?;
        let mut journal = Self {
            file,
            path: path.to_path_buf(),
        };
        // Nothing, or only a torn header (a first write cut short: no line end): begin again.
        let torn_header = !text.trim().is_empty() && !text.contains('\n');
        if text.trim().is_empty() || torn_header {
            journal.file.set_len(0).map_err(io)?;
            journal.file.seek(SeekFrom::Start(0)).map_err(io)?;
            let line = serde_json::to_string(header).map_err(|e| io(std::io::Error::other(e)))?;
            journal.write_line(&line)?;
            // The new file's directory entry must reach the disk too.
            sync_dir(path).map_err(io)?;
            return Ok((
                journal,
                Opened {
                    records: Vec::new(),
                    dropped_torn_line: torn_header.then(|| text.clone()),
                },
            ));
        }
        let parsed = parse(path, &text, |found| {
            check_run(path, found, header, also_ids)
        })?;
        let Parsed {
            records,
            good_end,
            dropped,
        } = parsed;
        if dropped.is_some() {
            journal.file.set_len(good_end as u64).map_err(io)?;
            journal.file.sync_all().map_err(io)?;
        }
        journal.file.seek(SeekFrom::End(0)).map_err(io)?;
        Ok((
            journal,
            Opened {
                records,
                dropped_torn_line: dropped,
            },
        ))
    }

    /// The journal's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn write_line(&mut self, line: &str) -> Result<(), JournalError> {
        let io = |source| JournalError::Io {
            path: self.path.clone(),
            source,
        };
        let mut buf = Vec::with_capacity(line.len() + 1);
        buf.extend_from_slice(line.as_bytes());
        buf.push(b'\n');
        self.file.write_all(&buf).map_err(io)?;
        self.file.flush().map_err(io)?;
        self.file.sync_data().map_err(io)
    }

    /// Append one trial and fsync it.
    pub fn append(&mut self, record: &TrialRecord) -> Result<(), JournalError> {
        let line = serde_json::to_string(record).map_err(|e| JournalError::Io {
            path: self.path.clone(),
            source: std::io::Error::other(e),
        })?;
        self.write_line(&line)
    }
}

/// What a journal's text holds.
struct Parsed {
    records: Vec<TrialRecord>,
    /// Where the last good line ends (the file is cut there when a torn line is dropped).
    good_end: usize,
    /// A torn last line, dropped.
    dropped: Option<String>,
}

/// Parse a journal's text (not empty): its header (of a version this build reads, then given
/// to `check`, before any record is read) and its records; a torn last line is dropped, any
/// other bad line refused naming it.
fn parse(
    path: &Path,
    text: &str,
    check: impl FnOnce(&Header) -> Result<(), JournalError>,
) -> Result<Parsed, JournalError> {
    // Lines with their end offsets; the last one may lack its newline (torn).
    let mut lines: Vec<(&str, usize, bool)> = Vec::new();
    let mut start = 0;
    while start < text.len() {
        match text[start..].find('\n') {
            Some(i) => {
                lines.push((&text[start..start + i], start + i + 1, true));
                start += i + 1;
            }
            None => {
                lines.push((&text[start..], text.len(), false));
                start = text.len();
            }
        }
    }
    let corrupt = |line: usize, reason: String| JournalError::Corrupt {
        path: path.to_path_buf(),
        line,
        reason,
    };
    let found: Header = serde_json::from_str(lines[0].0).map_err(|e| corrupt(1, e.to_string()))?;
    if found.journal != JOURNAL_NAME {
        return Err(corrupt(
            1,
            format!("not a {JOURNAL_NAME} journal ({:?})", found.journal),
        ));
    }
    if found.version == 0 || found.version > JOURNAL_VERSION {
        return Err(JournalError::Version {
            path: path.to_path_buf(),
            found: found.version,
            supported: JOURNAL_VERSION,
        });
    }
    check(&found)?;
    let mut records = Vec::new();
    let mut good_end = lines[0].1;
    let mut dropped = None;
    let last = lines.len() - 1;
    for (i, (line, end, complete)) in lines.iter().enumerate().skip(1) {
        match serde_json::from_str::<TrialRecord>(line) {
            Ok(r) if *complete => {
                records.push(r);
                good_end = *end;
            }
            Ok(_) | Err(_) if i == last => {
                dropped = Some((*line).to_string());
            }
            Err(e) => return Err(corrupt(i + 1, e.to_string())),
            Ok(_) => return Err(corrupt(i + 1, "no line end".to_string())),
        }
    }
    Ok(Parsed {
        records,
        good_end,
        dropped,
    })
}

/// Refuse a journal of another run than `header`'s (or of one of `also_ids`).
fn check_run(
    path: &Path,
    found: &Header,
    header: &Header,
    also_ids: &[String],
) -> Result<(), JournalError> {
    let same_id = found.run_id == header.run_id || also_ids.contains(&found.run_id);
    if !same_id || found.experiment != header.experiment || found.seed != header.seed {
        let describe = |h: &Header| {
            format!(
                "experiment {:?}, run id {}, seed {}",
                h.experiment, h.run_id, h.seed
            )
        };
        return Err(JournalError::OtherRun {
            path: path.to_path_buf(),
            found: describe(found),
            expected: describe(header),
        });
    }
    Ok(())
}

/// Read the journal at `path` for a reader (the report, the progress, the sweep): its records,
/// none when there is no journal yet. A torn last line (one being written) is left out; a
/// damaged line before it, a journal of a newer format, or a damaged header is an error.
pub fn read(path: &Path) -> Result<Vec<TrialRecord>, JournalError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(JournalError::Io {
                path: path.to_path_buf(),
                source,
            });
        }
    };
    if !text.contains('\n') {
        // Nothing yet, or a header being written.
        return Ok(Vec::new());
    }
    Ok(parse(path, &text, |_| Ok(()))?.records)
}

/// fsync the directory holding `path` (so a created or renamed entry survives a power cut).
pub fn sync_dir(path: &Path) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    File::open(dir)?.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(run: &str) -> Header {
        Header {
            journal: JOURNAL_NAME.into(),
            version: JOURNAL_VERSION,
            experiment: "x".into(),
            run_id: run.into(),
            seed: 1,
            trials: 3,
        }
    }

    fn record(i: u32) -> TrialRecord {
        TrialRecord {
            trial: i,
            kind: "search".into(),
            x: vec![70.0, 0.1, 0.2, 0.3, 0.4],
            support_m: Some(0.39),
            y: 50.0 + f64::from(i),
            figures: Figures::default(),
        }
    }

    #[test]
    fn records_come_back_and_a_torn_line_is_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.jsonl");
        let (mut j, o) = Journal::open(&path, &header("a")).unwrap();
        assert!(o.records.is_empty());
        j.append(&record(0)).unwrap();
        j.append(&record(1)).unwrap();
        drop(j);
        // A torn write: half a line, no newline.
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(b"{\"trial\":2,\"kind\":\"sea").unwrap();
        drop(f);
        let (mut j, o) = Journal::open(&path, &header("a")).unwrap();
        assert_eq!(o.records, vec![record(0), record(1)]);
        assert_eq!(
            o.dropped_torn_line.as_deref(),
            Some("{\"trial\":2,\"kind\":\"sea")
        );
        j.append(&record(2)).unwrap();
        drop(j);
        let (_, o) = Journal::open(&path, &header("a")).unwrap();
        assert_eq!(o.records.len(), 3);
        assert_eq!(o.dropped_torn_line, None);
    }

    #[test]
    fn a_torn_header_is_recovered_and_a_newer_version_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.jsonl");
        std::fs::write(&path, "{\"journal\":\"slimdog-opt").unwrap();
        let (mut j, o) = Journal::open(&path, &header("a")).unwrap();
        assert_eq!(
            o.dropped_torn_line.as_deref(),
            Some("{\"journal\":\"slimdog-opt")
        );
        assert!(o.records.is_empty());
        j.append(&record(0)).unwrap();
        drop(j);
        let (_, o) = Journal::open(&path, &header("a")).unwrap();
        assert_eq!(o.records, vec![record(0)]);
        // A complete but damaged header is not a torn write: refused.
        std::fs::write(&path, "garbage\n").unwrap();
        let err = Journal::open(&path, &header("a")).unwrap_err();
        assert!(err.to_string().contains("line 1 is damaged"), "{err}");
        // A newer format.
        let mut h = header("a");
        h.version = JOURNAL_VERSION + 1;
        std::fs::write(&path, format!("{}\n", serde_json::to_string(&h).unwrap())).unwrap();
        let err = Journal::open(&path, &header("a")).unwrap_err();
        assert!(err.to_string().contains("format version 3"), "{err}");
        // A version-1 record (no end_reason, cut_short, model) reads back with their defaults.
        let mut h1 = header("a");
        h1.version = 1;
        let v1 = r#"{"trial":0,"kind":"search","x":[70.0,0.1,0.2,0.3,0.4],"support_m":0.39,"y":50.0,"figures":{"fitness_pct":0.0,"inverse_force_sum":0.0,"mean_force_n":0.0,"peak_force_n":0.0,"gauge_samples":0,"stale_ticks":0,"overruns":0,"safe_stops":0,"completed":0,"lateness_us":[0,0,0,0]}}"#;
        std::fs::write(
            &path,
            format!("{}\n{v1}\n", serde_json::to_string(&h1).unwrap()),
        )
        .unwrap();
        let (_, o) = Journal::open(&path, &header("a")).unwrap();
        assert_eq!(o.records, vec![record(0)]);
    }

    #[test]
    fn another_runs_journal_is_refused_and_a_damaged_middle_line_too() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.jsonl");
        let (mut j, _) = Journal::open(&path, &header("a")).unwrap();
        j.append(&record(0)).unwrap();
        drop(j);
        let err = Journal::open(&path, &header("b")).unwrap_err();
        assert!(err.to_string().contains("belongs to another run"), "{err}");
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(
            &path,
            format!(
                "{text}garbage\n{}\n",
                serde_json::to_string(&record(1)).unwrap()
            ),
        )
        .unwrap();
        let err = Journal::open(&path, &header("a")).unwrap_err();
        assert!(err.to_string().contains("line 3 is damaged"), "{err}");
    }

    #[test]
    fn a_reader_gets_the_records_leaves_out_a_torn_line_and_refuses_a_damaged_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.jsonl");
        assert_eq!(read(&path).unwrap(), Vec::new());
        let line = |r: &TrialRecord| serde_json::to_string(r).unwrap();
        let head = serde_json::to_string(&header("a")).unwrap();
        std::fs::write(&path, format!("{head}\n")).unwrap();
        assert_eq!(read(&path).unwrap(), Vec::new());
        let whole = format!("{head}\n{}\n{}\n", line(&record(0)), line(&record(1)));
        std::fs::write(&path, format!("{whole}{{\"trial\": 2, \"ki")).unwrap();
        assert_eq!(read(&path).unwrap(), vec![record(0), record(1)]);
        std::fs::write(&path, format!("{head}\nnot json\n{}\n", line(&record(1)))).unwrap();
        let e = read(&path).unwrap_err();
        assert!(e.to_string().contains("line 2 is damaged"), "{e}");
    }
}
