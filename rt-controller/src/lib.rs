//! The 200 Hz controller: a fixed-rate loop on the PC that closes the loop through the serial
//! port. The control law ([`law`]) and the estimator ([`estimator`]) are plain structs with pure
//! steps, and so are the [`sensors`] checks; the [`runtime`] owns the [`clock`], the [`device`] and the loop; [`ipc`] connects it
//! to the other processes over iceoryx2 from a worker thread; [`rt`] sets up real-time scheduling.
//! The feature `mock` adds `mock`: a scripted clock, device and bus for timing and fault tests.

pub mod clock;
pub mod device;
pub mod episode;
pub mod estimator;
pub mod falls;
pub mod ipc;
pub mod law;
#[cfg(any(test, feature = "mock"))]
pub mod mock;
pub mod report;
pub mod rt;
pub mod runtime;
pub mod sensors;
pub mod stalls;
