//! `run.json`: what `slimdog run` was asked ([`RunArgs`]), kept so that a resume runs the same
//! processes with the same arguments.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
pub use slimdog_config::{Mode, Physics};

use crate::{FileError, RunDir};

/// One parameter set run once (`slimdog replay`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FixedRun {
    /// h (mm), kp1, kv1, kp2, kv2.
    pub x: [f64; slimdog_protocol::PARAM_COUNT],
    /// The support, cm, or "none" (None: the experiment's final support).
    pub support: Option<String>,
}

/// What `slimdog run` was asked; kept in the run directory as `run.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunArgs {
    /// The experiment file (a copy inside the run directory).
    pub experiment: PathBuf,
    /// The robot description (None: the shipped one).
    pub robot: Option<PathBuf>,
    /// The run directory.
    pub out: PathBuf,
    /// Seed override.
    pub seed: Option<u64>,
    /// Search trials override.
    pub trials: Option<u32>,
    /// Trot time override, s.
    pub trot_seconds: Option<f64>,
    /// Skip the Rerun recording.
    pub no_viewer: bool,
    /// Lockstep or real time.
    pub mode: Mode,
    /// A real robot's serial port: no simulator; the operator sets each support height.
    pub serial: Option<String>,
    /// One parameter set instead of the search.
    pub fixed: Option<FixedRun>,
    /// Have the simulator write its ground truth to `ground_truth.csv`.
    pub truth_csv: bool,
    /// Pin the simulator and the controller to CPU 0, the optimizer and the bridge to CPU 1.
    #[serde(default)]
    pub pin: bool,
    /// The simulator runs this firmware ELF in an emulated ATmega2560 instead of its Rust
    /// device model (`slimdog-sim --firmware`); kept, so a resume runs it too.
    #[serde(default)]
    pub firmware: Option<PathBuf>,
    /// How the simulator's link behaves (a Mega's own USB link modelled); kept for a resume.
    #[serde(default)]
    pub sim_link: SimLink,
    /// Run a real robot with the shipped placeholder servo table.
    #[serde(default)]
    pub uncalibrated: bool,
    /// The simulator's physics engine (`slimdog-sim --physics`); kept for a resume (runs
    /// before it was kept ran on rapier).
    #[serde(default)]
    pub physics: Physics,
}

/// How the simulator's serial link behaves: as a pseudo-terminal (the default), or like a
/// genuine Mega's own USB port (real time only): `slimdog-sim --usb-cdc-latency-ms`,
/// `--reset-on-open`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SimLink {
    /// Answers released on a USB-CDC flush timer of this period, ms.
    pub usb_cdc_latency_ms: Option<f64>,
    /// The board resets when the port is opened (its bootloader holds it 1.5 s).
    pub reset_on_open: bool,
}

impl RunArgs {
    /// Read the arguments the run directory `dir` was started with.
    pub fn load(dir: &Path) -> Result<Self, FileError> {
        crate::read_json(&RunDir::new(dir).run_args())
    }

    /// Write them into their run directory (`out`), atomically.
    pub fn save(&self) -> Result<(), FileError> {
        crate::write_json(&RunDir::new(&self.out).run_args(), self)
    }
}
