//! The simulated Slimdog: a rapier3d model of the robot on its rope ([`model`]), the rope lines
//! that wrap it ([`rope`]), its sensors ([`sensors`]), its ground-truth file ([`truth`]), its wear
//! meter ([`wear`]), the device side of the serial protocol as a firmware would run it
//! ([`device`]), the pseudo-terminal link and its two clocks ([`link`]), the files it writes on
//! threads of their own ([`writer`]), the self-test ([`selftest`], with where failure
//! happens in [`selftest::failures`]), and the same robot as an MJCF model for MuJoCo
//! ([`mjcf`]), and, with the feature `mujoco`, that model run in MuJoCo by the same servo model
//! (`mujoco`).

pub mod device;
#[cfg(feature = "firmware")]
pub mod firmware;
pub mod link;
pub mod mjcf;
pub mod model;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod operator;
pub mod physics;
pub mod rope;
pub mod selftest;
pub mod sensors;
pub use slimdog_rundir::truth;
pub mod wear;
pub mod writer;
