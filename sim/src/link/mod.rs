//! The serial link: the simulator opens a pseudo-terminal, keeps its master end, and publishes
//! the path of the other end, which a controller opens with the serialport crate exactly as it
//! would open `/dev/ttyACM0`. Two clocks drive the world: lockstep (one control period per
//! command) and real time (physics paced by the monotonic clock).
//!
//! Here are what a serve run is asked and reports, and its entry points; the loop that serves
//! the pty is in `serve_loop`, the device it serves (the Rust model or the emulated firmware)
//! behind `served`, where the ground truth and the wear ledger go in `records`, the port's
//! behaviours as a genuine board's USB link has them in `port`, and the operator's hands read
//! from standard input in `operator_stdin`.

mod operator_stdin;
mod port;
mod records;
mod serve_loop;
mod served;

use std::path::PathBuf;

use slimdog_config::RobotConfig;
use slimdog_protocol::shm::ShmError;

use crate::device::{Clocking, Device, DeviceError, DeviceStats};

/// The world z component of the body's up axis: 1 upright, 0 on its side, -1 upside down.
/// The columns of the ground-truth CSV: [`crate::truth`] (its one definition).
pub use crate::truth::header as truth_csv_header;

/// Why serving the link failed.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The device could not be built.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// The pseudo-terminal could not be opened.
    #[error("slimdog-sim: cannot open a pseudo-terminal: {0}")]
    Pty(#[source] serialport::Error),
    /// The link file could not be written.
    #[error("slimdog-sim: cannot write the link file {path}: {source}")]
    LinkFile {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Writing to the pseudo-terminal failed.
    #[error("slimdog-sim: cannot write to the pseudo-terminal {path}: {source}")]
    Write {
        /// The pty's path.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The iceoryx2 node could not be created.
    #[error("slimdog-sim: cannot create the iceoryx2 node: {0}")]
    Node(String),
    /// The ground-truth service could not be opened.
    #[error("slimdog-sim: {0}")]
    Shm(#[from] ShmError),
    /// The ground-truth CSV could not be written.
    #[error("slimdog-sim: cannot write the ground-truth file {path}: {source}")]
    TruthCsv {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The wear ledger's file could not be written.
    #[error("slimdog-sim: cannot write the wear ledger {path}: {source}")]
    WearFile {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The ground-truth publisher could not be created.
    #[error("slimdog-sim: cannot create the ground-truth publisher: {0}")]
    Publisher(String),
    /// The options ask for something this device or mode cannot do.
    #[error("slimdog-sim: {0}")]
    Unsupported(&'static str),
    /// The pseudo-terminal's opens cannot be watched (`--reset-on-open`).
    #[error("slimdog-sim: cannot watch {path} for opens (inotify): {source}")]
    Watch {
        /// The pty's path.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// How to serve.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Lockstep or real time.
    pub clocking: Clocking,
    /// The engine that moves the robot.
    pub physics: slimdog_config::Physics,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Write the pty path here (atomically) once the link is up.
    pub link_file: Option<PathBuf>,
    /// Publish ground truth on `slimdog/<instance>/ground-truth`.
    pub instance: Option<String>,
    /// Also write every ground-truth sample (one a control period) to this CSV file.
    pub truth_csv: Option<PathBuf>,
    /// Append the wear ledger's ground truth (one JSON line a segment,
    /// [`slimdog_protocol::wear::TruthWear`]) to this file, each line stamped with this
    /// session number.
    pub wear_file: Option<(PathBuf, u32)>,
    /// Stand the robot up again at every new support height (before each trial).
    pub re_stand_each_trial: bool,
    /// Stop when this flag is set (for running the simulator on a thread, e.g. in tests);
    /// SIGINT/SIGTERM stop it in any case.
    pub stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// Real time: hold the device's answers and release them on a free-running timer of this
    /// period, ms (a genuine Mega's USB link: its ATmega16U2's USB-CDC firmware sends what the
    /// 2560's UART gave it when its buffer fills or its ~4 ms flush timer fires).
    pub usb_cdc_latency_ms: Option<f64>,
    /// Real time: each time a program opens the port, the board resets (DTR, as a genuine
    /// Mega's does) and its bootloader holds it for this long, s (answering nothing, its clock
    /// starting again after).
    pub reset_on_open_s: Option<f64>,
    /// Real time: read the operator's actions on the bench (`hold`, `release`, `hang KG`;
    /// [`crate::operator`]) from standard input, one a line, as `slimdog calibrate` asks for
    /// them.
    pub operator_stdin: bool,
}

/// What a serve run did.
#[derive(Debug, Clone, Copy)]
pub struct ServeReport {
    /// The device's counts.
    pub stats: DeviceStats,
    /// Simulated seconds.
    pub simulated_s: f64,
    /// Wall seconds.
    pub wall_s: f64,
    /// Ground-truth samples published.
    pub truth_published: u64,
    /// Lines of the ground-truth CSV and the wear ledger dropped because the disk did not keep
    /// up (the physics never waits for it).
    pub file_lines_dropped: u64,
}

/// Open the pty, publish its path, and serve the device until a termination signal
/// (SIGINT/SIGTERM, through iceoryx2's handler).
pub fn serve(robot: &RobotConfig, options: &ServeOptions) -> Result<ServeReport, LinkError> {
    match options.physics {
        slimdog_config::Physics::Rapier => serve_on::<crate::model::World>(robot, options),
        #[cfg(feature = "mujoco")]
        slimdog_config::Physics::Mujoco => serve_on::<crate::mujoco::MjWorld>(robot, options),
        #[cfg(not(feature = "mujoco"))]
        slimdog_config::Physics::Mujoco => Err(LinkError::Unsupported(
            "--physics mujoco: this slimdog-sim was built without the `mujoco` feature (pip install mujoco==3.17.0; scripts/mujoco-lib.sh; cargo build --release -p slimdog-sim --features mujoco)",
        )),
    }
}

/// [`serve`] with the Rust device model on the engine `P`.
fn serve_on<P: crate::physics::Physics>(
    robot: &RobotConfig,
    options: &ServeOptions,
) -> Result<ServeReport, LinkError> {
    let mut device = Device::<P>::with_physics(robot, options.clocking, options.seed)?;
    device.set_re_stand_each_trial(options.re_stand_each_trial);
    serve_loop::serve_with(&mut device, robot, options)
}

/// [`serve`] with the firmware `elf` in the emulated ATmega2560 instead of the Rust device
/// model (device-in-the-loop, [`crate::firmware`]).
#[cfg(feature = "firmware")]
pub fn serve_firmware(
    robot: &RobotConfig,
    options: &ServeOptions,
    elf: &std::path::Path,
) -> Result<ServeReport, LinkError> {
    let mut device = crate::firmware::FirmwareDevice::new(robot, elf, options.seed)?;
    device.set_re_stand_each_trial(options.re_stand_each_trial);
    serve_loop::serve_with(&mut device, robot, options)
}
