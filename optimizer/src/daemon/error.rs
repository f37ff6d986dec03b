//! Why the daemon stopped with an error, and whether trying again could help.

use std::path::{Path, PathBuf};

use crate::bo::BoError;
use crate::journal::JournalError;
use slimdog_protocol::shm::ShmError;

/// Why the daemon stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// The journal.
    #[error(transparent)]
    Journal(#[from] Box<JournalError>),
    /// The model.
    #[error(transparent)]
    Bo(#[from] BoError),
    /// iceoryx2.
    #[error("optimizer: {0}")]
    Shm(#[from] ShmError),
    /// iceoryx2 node or port.
    #[error("optimizer: iceoryx2: {0}")]
    Ipc(String),
    /// Files of the run directory.
    #[error("optimizer: {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A file of the run directory (best.toml).
    #[error("optimizer: {0}")]
    File(#[from] slimdog_rundir::FileError),
    /// Another daemon holds the run directory.
    #[error(
        "optimizer: another optimizer is running on {path} (it holds the lock {lock}); stop it first, or use another run directory"
    )]
    Locked {
        /// The run directory.
        path: PathBuf,
        /// The lock file.
        lock: PathBuf,
    },
    /// The journal does not fit the schedule.
    #[error("optimizer: the journal holds trial {found} where trial {expected} was due")]
    Sequence {
        /// Expected index.
        expected: u32,
        /// Found index.
        found: u32,
    },
}

impl DaemonError {
    /// Whether starting the daemon again on the same run directory would only fail again: a
    /// journal of another run or a newer format, a damaged journal, a directory held by
    /// another daemon, a journal out of sequence.
    pub fn is_permanent(&self) -> bool {
        match self {
            DaemonError::Journal(e) => !matches!(**e, JournalError::Io { .. }),
            DaemonError::Locked { .. } | DaemonError::Sequence { .. } => true,
            DaemonError::Bo(_)
            | DaemonError::Shm(_)
            | DaemonError::Ipc(_)
            | DaemonError::Io { .. }
            | DaemonError::File(_) => false,
        }
    }
}

pub(super) fn io_err(path: &Path) -> impl Fn(std::io::Error) -> DaemonError + '_ {
    move |source| DaemonError::Io {
        path: path.to_path_buf(),
        source,
    }
}
