//! The 200 Hz controller: a fixed-rate loop on the PC that closes the loop through the serial
//! port. Every decision of the loop is the [`controller`]'s, a plain struct with no clock, port
//! or bus, built of pure parts: the control law ([`law`]), the estimator ([`estimator`]), the
//! [`sensors`] checks, the [`falls`] and [`stalls`] watches, the [`episode`] meters. The
//! [`runtime`] owns the [`clock`], the [`device`], the bus and the loop, and carries out what
//! the controller answers; [`ipc`] connects it to the other processes over iceoryx2 from a
//! worker thread; [`rt`] sets up real-time scheduling.
//! The feature `mock` adds `mock`: a scripted clock, device and bus for timing and fault tests.

pub mod clock;
pub mod controller;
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
