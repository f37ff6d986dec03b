//! The run-directory lock: one daemon per run directory, `optimizer.lock` held (flock) for
//! the daemon's life.

use std::path::Path;

use slimdog_rundir::RunDir;

use super::DaemonError;
use super::error::io_err;

/// Hold `optimizer.lock` in the run directory for the daemon's life (flock, released by the
/// kernel when the process dies).
pub(super) fn lock_run_dir(dir: &Path) -> Result<std::fs::File, DaemonError> {
    let lock = RunDir::new(dir).optimizer_lock();
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&lock)
        .map_err(io_err(&lock))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => Err(DaemonError::Locked {
            path: dir.to_path_buf(),
            lock,
        }),
        Err(std::fs::TryLockError::Error(e)) => Err(DaemonError::Io {
            path: lock,
            source: e,
        }),
    }
}
