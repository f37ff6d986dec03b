//! `sweep-entry.json`: which entry of which sweep a run directory is, written by `slimdog sweep`
//! for each entry ([`SweepEntryRecord`]); the report groups the runs by experiment and variant
//! with it.

use std::path::Path;

use serde::{Deserialize, Serialize};
use slimdog_config::RobotOverride;

use crate::{FileError, RunDir};

/// What `sweep-entry.json` holds: which entry of which sweep a run directory is (the report
/// groups the runs by experiment and variant with it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepEntryRecord {
    /// The sweep's name.
    pub sweep: String,
    /// The entry's index in the sweep's expansion.
    pub index: usize,
    /// The experiment's name.
    pub experiment: String,
    /// The robot variant's name.
    pub variant: String,
    /// The run's seed.
    pub seed: u64,
    /// The variant's overrides of the robot description (the resolved description is the run
    /// directory's robot.toml).
    pub overrides: Vec<RobotOverride>,
    /// The variant's physics engine (records written before there were two: rapier).
    #[serde(default)]
    pub physics: slimdog_config::Physics,
}

impl SweepEntryRecord {
    /// The record of `dir`, if it has one.
    pub fn load(dir: &Path) -> Option<Self> {
        crate::read_json(&RunDir::new(dir).sweep_entry()).ok()
    }

    /// Write it into `dir`, atomically.
    pub fn write(&self, dir: &Path) -> Result<(), FileError> {
        crate::write_json(&RunDir::new(dir).sweep_entry(), self)
    }
}
