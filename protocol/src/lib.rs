//! Everything that crosses a process boundary in Slimdog, defined once.
//!
//! - [`wire`]: the serial frames between the PC and the robot's microcontroller (or the
//!   simulator standing in for it), specified in `docs/PROTOCOL.md`;
//! - [`link`]: whether a baud rate can carry the control loop;
//! - [`shm`] (feature `shm`, on by default): the iceoryx2 payloads and service names;
//! - [`exit_code`]: the exit codes a parent reads from its children.

pub mod exit_code;
pub mod link;
#[cfg(feature = "shm")]
pub mod shm;
pub mod wire;

pub use link::LinkBudget;

/// Most lines a support rig may have: the ground truth carries one tension per line
/// ([`shm::GroundTruth::rope_line_tension_n`]), and the robot description is refused beyond it.
pub const MAX_ROPE_LINES: usize = 8;
