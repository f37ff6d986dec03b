//! The bridge's error: what every part of it returns.

use slimdog_protocol::shm::ShmError;

/// Why the bridge stopped.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// iceoryx2.
    #[error("viewer-bridge: {0}")]
    Shm(#[from] ShmError),
    /// iceoryx2 node or port.
    #[error("viewer-bridge: iceoryx2: {0}")]
    Ipc(String),
    /// Rerun.
    #[error("viewer-bridge: rerun: {0}")]
    Rerun(String),
    /// The recording file cannot be written (cannot be created, the disk is full, Rerun's file
    /// writer stopped): what was written before stays readable, nothing more goes in.
    #[error("viewer-bridge: the recording {path} is lost: {reason}")]
    RecordingLost {
        /// The .rrd file.
        path: String,
        /// Rerun's reason.
        reason: String,
    },
    /// Nothing to write to.
    #[error("viewer-bridge: give --rrd PATH and/or --connect [ADDR]")]
    NoSink,
}

pub(crate) fn rr<E: std::fmt::Display>(e: E) -> BridgeError {
    BridgeError::Rerun(e.to_string())
}
