//! Everything that crosses a process boundary in Slimdog, defined once.
//!
//! - [`wire`]: the serial frames between the PC and the robot's microcontroller (or the
//!   simulator standing in for it), specified in `docs/PROTOCOL.md`;
//! - [`identity`]: what a device says of itself at the hello: the robot numbers its firmware
//!   was built with (one hash per key group) and why it last reset;
//! - [`crc`]: the one CRC of the frames and the fingerprint;
//! - [`files`]: how the files between processes are written (atomically);
//! - [`link`]: whether a baud rate can carry the control loop;
//! - [`shm`] (feature `shm`, off by default): the iceoryx2 payloads and service names;
//! - [`wear`] (feature `shm`): the wear ledger's ground-truth part, cut from the simulator's
//!   ground truth;
//! - [`exit`]: the exit codes a parent reads from its children.

pub mod crc;
pub mod files;
pub mod identity;
pub mod link;
#[cfg(feature = "shm")]
pub mod shm;
#[cfg(feature = "shm")]
pub mod wear;
pub mod wire;

pub use link::LinkBudget;

/// Number of controller parameters the optimiser tunes and a plan carries (x0..x4 of the
/// paper's Table 1: h, kp1, kv1, kp2, kv2).
pub const PARAM_COUNT: usize = 5;

/// One parameter of Table 1 as every file, log, series and view names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ParamSpec {
    /// Its name in files, logs and series (`h_mm`, `kp1`, ...).
    pub name: &'static str,
    /// Its symbol, as the paper and the views write it (`h`, `kp1`, ...).
    pub symbol: &'static str,
    /// Its unit as it is carried (a plan, a file): the hopping height in mm, the gains in
    /// rad per rad and rad per rad/s.
    pub unit: &'static str,
    /// What it is.
    pub meaning: &'static str,
}

/// The parameters x0..x4 in order, with their names and units: the one table of them.
pub const PARAMS: [ParamSpec; PARAM_COUNT] = [
    ParamSpec {
        name: "h_mm",
        symbol: "h",
        unit: "mm",
        meaning: "hopping height",
    },
    ParamSpec {
        name: "kp1",
        symbol: "kp1",
        unit: "rad/rad",
        meaning: "pitch position gain",
    },
    ParamSpec {
        name: "kv1",
        symbol: "kv1",
        unit: "rad s/rad",
        meaning: "pitch rate gain",
    },
    ParamSpec {
        name: "kp2",
        symbol: "kp2",
        unit: "rad/rad",
        meaning: "roll position gain",
    },
    ParamSpec {
        name: "kv2",
        symbol: "kv2",
        unit: "rad s/rad",
        meaning: "roll rate gain",
    },
];

/// The names of the parameters, in order (from [`PARAMS`]): the one list every file, log and
/// series uses.
pub const PARAM_NAMES: [&str; PARAM_COUNT] = {
    let mut names = [""; PARAM_COUNT];
    let mut i = 0;
    while i < PARAM_COUNT {
        names[i] = PARAMS[i].name;
        i += 1;
    }
    names
};

/// Exit codes that one slimdog process gives another to act on.
pub mod exit {
    /// "Do not retry": the process refused what it was asked (a run directory of another run,
    /// a journal of a newer format, a bad config, a directory held by another process) and
    /// starting it again with the same arguments would only refuse again. 78 is sysexits'
    /// `EX_CONFIG`. `slimdog run` does not restart an optimizer that exits with it.
    pub const DO_NOT_RETRY: i32 = 78;
    /// `viewer-bridge`: the recording could not be written (a full disk, the file sink's
    /// writer gone); the bridge said so on stderr and stopped, and `slimdog run` marks the
    /// recording lost and goes on without it. 74 is sysexits' `EX_IOERR`.
    pub const RECORDING_LOST: i32 = 74;
}

/// Most lines a support rig may have: the ground truth carries one tension per line
/// ([`shm::GroundTruth::rope_line_tension_n`]), and the robot description is refused beyond it.
pub const MAX_ROPE_LINES: usize = 8;

/// Most contacts of one rope line's path with the robot (the ground truth carries them:
/// [`shm::GroundTruth::rope_line_contacts_m`]).
pub const MAX_LINE_CONTACTS: usize = 4;
