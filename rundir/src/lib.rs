//! The run directory: every file a run writes, by name, with its type and its one reader and
//! writer. Every process that writes a file of the run directory, and every command that reads
//! one, goes through this crate; nothing else names a file of it.
//!
//! | file | written by | type |
//! |---|---|---|
//! | `run.json` | `slimdog run` | [`run_args::RunArgs`] |
//! | `experiment.toml`, `robot.toml` | `slimdog run` (copies) | `slimdog_config` |
//! | `journal.jsonl` | the optimizer | [`journal::Header`], [`journal::TrialRecord`] |
//! | `best.toml` | the optimizer | [`best::BestFile`] |
//! | `summary.json` | `slimdog run` | [`summary::Summary`] |
//! | `trials.csv` | `slimdog run` | [`trials::TrialRow`] |
//! | `wear.csv` | `slimdog run` | [`wear::WearRow`] |
//! | `wear_truth.jsonl`, `wear_sessions.jsonl` | the simulator, `slimdog run` | [`wear`] |
//! | `ground_truth.csv` | the simulator | [`truth::TruthRow`] |
//! | `controller-report.json` | the controller | [`controller_report::ControllerReport`] |
//! | `sweep-entry.json` | `slimdog sweep` | [`sweep_entry::SweepEntryRecord`] |
//! | `recording.rrd` | the viewer bridge | Rerun |
//! | `instance`, `optimizer.lock`, `logs/`, `serial.link` | `slimdog run`, the optimizer | [`RunDir`] |
//! | `recording-<n>.rrd`, `logs/<n>/` | a resumption `n` | [`RunDir`] |
//! | `replays/`, `entry-report/` | `slimdog report`, `slimdog sweep` | [`RunDir`] |
//!
//! The optimizer's request for a new support height on a real robot, a line on its stdout, is
//! [`support::SupportRequest`]. CSV files are read through their headers by [`csv`].

use std::path::{Path, PathBuf};

pub mod best;
pub mod controller_report;
pub mod csv;
pub mod identity;
pub mod journal;
pub mod run_args;
pub mod summary;
pub mod support;
pub mod sweep_entry;
pub mod trials;
pub mod truth;
pub mod wear;

pub use best::{BestFile, Merit};
pub use journal::{Figures, TrialRecord};
pub use summary::Summary;

/// Why a file of the run directory could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file system said no.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file is there but is not what its name says.
    #[error("{path} is damaged: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What the parser said (with the line and column where it knows them).
        reason: String,
    },
}

impl FileError {
    /// An I/O error of `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// A parse error of `path`.
    pub fn parse(path: &Path, reason: impl std::fmt::Display) -> Self {
        Self::Parse {
            path: path.to_path_buf(),
            reason: reason.to_string(),
        }
    }
}

/// Read `path` as text.
pub fn read_text(path: &Path) -> Result<String, FileError> {
    std::fs::read_to_string(path).map_err(|e| FileError::io(path, e))
}

/// Read `path` as one JSON document of type `T`.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, FileError> {
    serde_json::from_str(&read_text(path)?).map_err(|e| FileError::parse(path, e))
}

/// Write `value` to `path` as pretty JSON with a final newline, atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), FileError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| FileError::parse(path, e))? + "\n";
    slimdog_protocol::files::write_atomic(path, text.as_bytes()).map_err(|e| FileError::io(path, e))
}

/// The file names, for the few places that must name one without a [`RunDir`] (a child
/// process's command line is built from [`RunDir`]'s paths instead).
pub mod names {
    /// What `slimdog run` was asked.
    pub const RUN_ARGS: &str = "run.json";
    /// The experiment's copy.
    pub const EXPERIMENT: &str = "experiment.toml";
    /// The robot description's copy.
    pub const ROBOT: &str = "robot.toml";
    /// The optimizer's journal.
    pub const JOURNAL: &str = "journal.jsonl";
    /// P1, P2, P3.
    pub const BEST: &str = "best.toml";
    /// What the run did.
    pub const SUMMARY: &str = "summary.json";
    /// One row a journaled trial.
    pub const TRIALS: &str = "trials.csv";
    /// The wear ledger.
    pub const WEAR: &str = "wear.csv";
    /// The simulator's ground truth of each trial's wear.
    pub const WEAR_TRUTH: &str = slimdog_protocol::wear::TRUTH_FILE;
    /// Each invocation's session start.
    pub const WEAR_SESSIONS: &str = slimdog_protocol::wear::SESSIONS_FILE;
    /// The simulator's truth every control period.
    pub const GROUND_TRUTH: &str = "ground_truth.csv";
    /// The controller's figures when it stops.
    pub const CONTROLLER_REPORT: &str = "controller-report.json";
    /// Which entry of which sweep the run is.
    pub const SWEEP_ENTRY: &str = "sweep-entry.json";
    /// The Rerun recording.
    pub const RECORDING: &str = "recording.rrd";
    /// The iceoryx2 instance name of the run.
    pub const INSTANCE: &str = "instance";
    /// The optimizer's lock (one optimizer a run directory).
    pub const OPTIMIZER_LOCK: &str = "optimizer.lock";
    /// The processes' logs, one folder an invocation.
    pub const LOGS: &str = "logs";
    /// The simulator's link file (the pty it serves and its pid).
    pub const SERIAL_LINK: &str = "serial.link";
    /// `slimdog report`'s replays of the run's parameter sets, one folder each.
    pub const REPLAYS: &str = "replays";
    /// A sweep entry's own report (its replays of P1 and P3).
    pub const ENTRY_REPORT: &str = "entry-report";
}

/// A run directory: the path of every file in it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

macro_rules! paths {
    ($($(#[$doc:meta])* $fn:ident => $name:ident;)*) => {
        impl RunDir {
            $($(#[$doc])* pub fn $fn(&self) -> PathBuf {
                self.root.join(names::$name)
            })*
        }
    };
}

paths! {
    /// `run.json`.
    run_args => RUN_ARGS;
    /// `experiment.toml`.
    experiment => EXPERIMENT;
    /// `robot.toml`.
    robot => ROBOT;
    /// `journal.jsonl`.
    journal => JOURNAL;
    /// `best.toml`.
    best => BEST;
    /// `summary.json`.
    summary => SUMMARY;
    /// `trials.csv`.
    trials => TRIALS;
    /// `wear.csv`.
    wear => WEAR;
    /// `wear_truth.jsonl`.
    wear_truth => WEAR_TRUTH;
    /// `wear_sessions.jsonl`.
    wear_sessions => WEAR_SESSIONS;
    /// `ground_truth.csv`.
    ground_truth => GROUND_TRUTH;
    /// `controller-report.json`.
    controller_report => CONTROLLER_REPORT;
    /// `sweep-entry.json`.
    sweep_entry => SWEEP_ENTRY;
    /// `recording.rrd`.
    recording => RECORDING;
    /// `instance`.
    instance => INSTANCE;
    /// `optimizer.lock`.
    optimizer_lock => OPTIMIZER_LOCK;
    /// `logs/`.
    logs => LOGS;
    /// `serial.link`.
    serial_link => SERIAL_LINK;
    /// `replays/`.
    replays => REPLAYS;
    /// `entry-report/`.
    entry_report => ENTRY_REPORT;
}

impl RunDir {
    /// The run directory at `root`.
    pub fn new(root: impl AsRef<Path>) -> Self {
        Self {
            root: root.as_ref().to_path_buf(),
        }
    }

    /// Its path.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The logs of invocation `n` (`logs/<n>/`).
    pub fn logs_of(&self, n: u32) -> PathBuf {
        self.logs().join(n.to_string())
    }

    /// The recording of resumption `n` (`recording-<n>.rrd`; the first invocation's is
    /// [`RunDir::recording`]).
    pub fn recording_of(&self, n: u32) -> PathBuf {
        self.root.join(format!("recording-{n}.rrd"))
    }
}
