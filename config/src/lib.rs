//! Slimdog's configuration.
//!
//! The TOML files beside this crate are the only place where the robot's and the experiments'
//! numbers live. Loading is two steps: serde parses the text into typed structs (wrong types,
//! missing keys and unknown keys are errors), then `validate` checks every rule. Either step's
//! error names the file, the key, the value and the rule:
//!
//! ```text
//! config/experiments/x.toml: schedule[2].support_cm = -3: must be within 0..=63
//! ```
//!
//! The default files are embedded in the binary too, so the programs run from any directory.

mod bench;
#[cfg(feature = "cli")]
pub mod cli;
mod error;
mod experiment;
mod falls;
mod firmware;
#[cfg(feature = "logging")]
pub mod logging;
mod mode;
mod robot;
mod shipped;
mod sweep;
mod validate;

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

pub use bench::{BenchConfig, CalibrationRecord};
pub use error::ConfigError;
pub use experiment::{
    Acquisition, Evaluation, ExperimentConfig, InitialDesign, KappaSchedule, Kernel,
    OptimizerSettings, OutputWarping, PARAM_COUNT, PARAM_NAMES, ParameterBounds, ScheduleBlock,
    Support, SupportParseError, SupportWord, TrialTiming,
};
pub use falls::{FallPolicy, FallsConfig};
pub use mode::{Mode, Physics};
pub use robot::{
    ChecksConfig, ControllerConfig, GRAVITY_M_S2, GaugeConfig, HX711_MAX_COUNTS, ImuConfig, Joint,
    Leg, LegGeometry, MAX_ROPE_LINES, RigConfig, RobotBody, RobotConfig, RopeConfig, RopeLine,
    SERVO_COUNT, SerialConfig, ServoCalibration, ServoModel, SimConfig, StandingRopeLoad,
    Transport, TransportUse, WearConfig,
};

pub use sweep::{
    OverrideOp, RobotOverride, RobotVariant, RunOptions, SchedulerSettings, Sweep, SweepEntry,
    SweepExperiment,
};

use validate::Check;

/// The default robot description, `config/slimdog.toml`, as shipped.
pub const DEFAULT_ROBOT_TOML: &str = include_str!("../slimdog.toml");

/// The rig layouts shipped beside the robot description (`config/rigs/*.toml`, each a `[rig]`
/// table): (name, file text). `slimdog.toml` holds the one in use (`two-ropes-four-lines`); the
/// others are the alternatives that docs/MEASUREMENTS.md ("The rig layouts' self-test") compares it with.
pub const EMBEDDED_RIGS: [(&str, &str); 4] = [
    (
        "two-ropes-four-lines",
        include_str!("../rigs/two-ropes-four-lines.toml"),
    ),
    ("single-belly", include_str!("../rigs/single-belly.toml")),
    (
        "two-lines-centreline",
        include_str!("../rigs/two-lines-centreline.toml"),
    ),
    (
        "two-sliding-slings",
        include_str!("../rigs/two-sliding-slings.toml"),
    ),
];

/// A file holding only a `[rig]` table.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RigFile {
    rig: RigConfig,
}

/// The shipped experiments, by name: (name, file text).
pub const EMBEDDED_EXPERIMENTS: [(&str, &str); 3] = [
    (
        "minimum-support",
        include_str!("../experiments/minimum-support.toml"),
    ),
    (
        "reducing-support",
        include_str!("../experiments/reducing-support.toml"),
    ),
    ("no-support", include_str!("../experiments/no-support.toml")),
];

/// The text of the shipped experiment `name`, if there is one.
pub fn embedded_experiment_text(name: &str) -> Option<&'static str> {
    EMBEDDED_EXPERIMENTS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, text)| *text)
}

/// Parse `text` (from `file`, for messages) into `T`, with the key path and line of any error.
fn parse<T: DeserializeOwned>(file: &Path, text: &str) -> Result<T, ConfigError> {
    let position = |span: Option<std::ops::Range<usize>>| -> (usize, usize) {
        match span {
            Some(span) => {
                let before = &text[..span.start.min(text.len())];
                let line = before.matches('\n').count() + 1;
                let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
                (line, column)
            }
            None => (0, 0),
        }
    };
    let deserializer = match toml::Deserializer::parse(text) {
        Ok(d) => d,
        Err(e) => {
            let (line, column) = position(e.span());
            return Err(ConfigError::Parse {
                file: file.to_path_buf(),
                line,
                column,
                key: ".".to_string(),
                message: e.message().to_string(),
            });
        }
    };
    serde_path_to_error::deserialize(deserializer).map_err(|e| {
        let key = e.path().to_string();
        let inner = e.into_inner();
        let (line, column) = position(inner.span());
        ConfigError::Parse {
            file: file.to_path_buf(),
            line,
            column,
            key,
            message: inner.message().to_string(),
        }
    })
}

fn read(file: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(file).map_err(|source| ConfigError::Read {
        file: file.to_path_buf(),
        source,
    })
}

impl RobotConfig {
    /// Parse and validate a robot description given as text; `file` names it in messages.
    pub fn from_toml_str(file: &Path, text: &str) -> Result<Self, ConfigError> {
        let robot: RobotConfig = parse(file, text)?;
        robot.validate(&Check::new(file))?;
        Ok(robot)
    }

    /// Read, parse and validate a robot description.
    pub fn load(file: &Path) -> Result<Self, ConfigError> {
        Self::from_toml_str(file, &read(file)?)
    }

    /// The shipped `config/slimdog.toml`.
    pub fn embedded_default() -> Result<Self, ConfigError> {
        Self::from_toml_str(Path::new("config/slimdog.toml"), DEFAULT_ROBOT_TOML)
    }

    /// This robot on the rig of `text` (a file holding only a `[rig]` table, as in
    /// `config/rigs/`); `file` names it in messages. The result is validated whole.
    pub fn with_rig_toml_str(&self, file: &Path, text: &str) -> Result<Self, ConfigError> {
        let rig: RigFile = parse(file, text)?;
        let mut robot = self.clone();
        robot.rig = rig.rig;
        robot.validate(&Check::new(file))?;
        Ok(robot)
    }

    /// [`RobotConfig::with_rig_toml_str`] from a file, or a shipped layout by its name.
    pub fn with_rig(&self, file_or_name: &str) -> Result<Self, ConfigError> {
        if let Some((name, text)) = EMBEDDED_RIGS.iter().find(|(n, _)| *n == file_or_name) {
            return self.with_rig_toml_str(Path::new(&format!("config/rigs/{name}.toml")), text);
        }
        let path = Path::new(file_or_name);
        self.with_rig_toml_str(path, &read(path)?)
    }

    /// The description at `path`, or the shipped one when no path is given (the `--robot`
    /// option of every program).
    pub fn load_or_default(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            Some(p) => Self::load(p),
            None => Self::embedded_default(),
        }
    }
}

impl ExperimentConfig {
    /// Parse and validate an experiment given as text, for `robot`; `file` names it in messages.
    pub fn from_toml_str(
        file: &Path,
        text: &str,
        robot: &RobotConfig,
    ) -> Result<Self, ConfigError> {
        let experiment: ExperimentConfig = parse(file, text)?;
        experiment.validate(&Check::new(file), robot)?;
        Ok(experiment)
    }

    /// Read, parse and validate an experiment for `robot`.
    pub fn load(file: &Path, robot: &RobotConfig) -> Result<Self, ConfigError> {
        Self::from_toml_str(file, &read(file)?, robot)
    }

    /// One of the shipped experiments by name (`minimum-support`, `reducing-support`,
    /// `no-support`).
    pub fn embedded(name: &str, robot: &RobotConfig) -> Option<Result<Self, ConfigError>> {
        embedded_experiment_text(name).map(|text| {
            let file = PathBuf::from(format!("config/experiments/{name}.toml"));
            Self::from_toml_str(&file, text, robot)
        })
    }
}
