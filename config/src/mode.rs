//! How the controller and the device share time ([`Mode`]), and which engine moves the simulated
//! robot ([`Physics`]): the one definition that `slimdog`, `slimdog-sim` and `rt-controller` take
//! on their command lines (`--mode`, `--physics`) and `run.json` and `summary.json` keep.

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

/// Which physics engine moves the simulated robot (`slimdog-sim --physics`, `slimdog run
/// --physics`): rapier3d, always built, or MuJoCo (slimdog-sim's feature `mujoco`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Physics {
    /// rapier3d's multibody (`sim/src/model/`).
    #[default]
    Rapier,
    /// MuJoCo 3.17.0, the same robot file as MJCF (`sim/src/mjcf.rs`, `sim/src/mujoco/`).
    Mujoco,
}

impl Physics {
    /// Every engine, the default first.
    pub const ALL: [Physics; 2] = [Physics::Rapier, Physics::Mujoco];

    /// The engine of a name (`rapier`, `mujoco`), as `slimdog-sim engines` prints it.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The name on a command line and in files (`rapier`, `mujoco`).
    pub fn name(self) -> &'static str {
        match self {
            Physics::Rapier => "rapier",
            Physics::Mujoco => "mujoco",
        }
    }
}
