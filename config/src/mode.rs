//! How the controller and the device share time: the one definition that `slimdog`,
//! `slimdog-sim` and `rt-controller` take on their command lines (`--mode`) and `run.json` and
//! `summary.json` keep.

use serde::{Deserialize, Serialize};

/// How the controller and the device share time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// The simulator steps once per command: as fast as the processes go, repeatable.
    Lockstep,
    /// The 200 Hz wall clock (the only mode of a real robot).
    Realtime,
}

impl Mode {
    /// The name on a command line and in files (`lockstep`, `realtime`).
    pub fn name(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
    }
}
