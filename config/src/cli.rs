//! Command-line arguments the processes share (feature `cli`): `--robot`, the robot description,
//! flattened into `rt-controller`'s, `slimdog-sim`'s and `optimizer`'s own arguments.

use std::path::{Path, PathBuf};

use crate::{ConfigError, RobotConfig};

/// `--robot FILE`.
#[derive(Debug, Clone, Default, PartialEq, Eq, clap::Args)]
pub struct RobotArg {
    /// The robot description (default: the shipped config/slimdog.toml).
    #[arg(long = "robot", value_name = "ROBOT", global = true)]
    pub file: Option<PathBuf>,
}

impl RobotArg {
    /// The file given, if one was.
    pub fn path(&self) -> Option<&Path> {
        self.file.as_deref()
    }

    /// The description it names, or the shipped one: read, parsed and validated.
    pub fn load(&self) -> Result<RobotConfig, ConfigError> {
        RobotConfig::load_or_default(self.path())
    }
}
