//! The run's journal: `journal.jsonl`, one JSON object a line. The first line names the run
//! (experiment, seed, run id); each further line is one told trial, written and fsynced before
//! the next plan goes out. Reopened, it gives back every trial; a torn last line (a write cut
//! short) is reported and dropped; a journal of another run is refused.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The journal format's version.
pub const JOURNAL_VERSION: u32 = 1;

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

/// Episode figures kept with each trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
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
        if text.trim().is_empty() {
            journal.file.set_len(0).map_err(io)?;
            journal.file.seek(SeekFrom::Start(0)).map_err(io)?;
            let line = serde_json::to_string(header).map_err(|e| io(std::io::Error::other(e)))?;
            journal.write_line(&line)?;
            return Ok((
                journal,
                Opened {
                    records: Vec::new(),
                    dropped_torn_line: None,
                },
            ));
        }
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
        let found: Header =
            serde_json::from_str(lines[0].0).map_err(|e| corrupt(1, e.to_string()))?;
        if found.run_id != header.run_id
            || found.experiment != header.experiment
            || found.seed != header.seed
        {
            let describe = |h: &Header| {
                format!(
                    "experiment {:?}, run id {}, seed {}",
                    h.experiment, h.run_id, h.seed
                )
            };
            return Err(JournalError::OtherRun {
                path: path.to_path_buf(),
                found: describe(&found),
                expected: describe(header),
            });
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn header(run: &str) -> Header {
        Header {
            journal: "slimdog-optimizer".into(),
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
}
