//! The simulated Slimdog: a rapier3d model of the robot on its rope ([`model`]), its sensors
//! ([`sensors`]), its ground-truth file ([`truth`]), its wear meter ([`wear`]), the device side of the serial protocol as a firmware would run it
//! ([`device`]), the rope lines that wrap the robot ([`rope`]), the pseudo-terminal link and its two clocks ([`link`]), the files it writes on
//! threads of their own ([`writer`]), and the self-test ([`selftest`]).

pub mod device;
#[cfg(feature = "firmware")]
pub mod firmware;
pub mod link;
pub mod model;
pub mod operator;
pub mod rope;
pub mod selftest;
pub mod sensors;
pub mod truth;
pub mod wear;
pub mod writer;
