//! `summary.json`: what a run (or a replay) did, written by `slimdog run` when it stops,
//! complete or not, and read by the report, the sweep and the bench ([`Summary`]).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::best::Merit;
use crate::run_args::{FixedRun, Mode};
use crate::wear::WearTotals;
use crate::{FileError, RunDir};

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
    pub wear: Option<WearTotals>,
    /// Whether the run finished.
    pub complete: bool,
    /// Why not.
    pub error: Option<String>,
}

impl Summary {
    /// Read `dir`'s summary.
    pub fn load(dir: &Path) -> Result<Self, FileError> {
        crate::read_json(&RunDir::new(dir).summary())
    }

    /// Whether `dir`'s summary says its run finished. Only `complete` is read, so a summary of
    /// an older slimdog (other fields, nulls) still tells; no summary, or a damaged one, is no.
    pub fn is_complete(dir: &Path) -> bool {
        #[derive(Deserialize)]
        struct Complete {
            #[serde(default)]
            complete: bool,
        }
        crate::read_json::<Complete>(&RunDir::new(dir).summary()).is_ok_and(|c| c.complete)
    }

    /// Write it into `dir`, atomically.
    pub fn write(&self, dir: &Path) -> Result<(), FileError> {
        crate::write_json(&RunDir::new(dir).summary(), self)
    }
}
