//! The files the simulator writes while it serves (the wear ledger, the ground-truth CSV), each
//! written by a thread of its own. The serving thread hands every line to a bounded queue and
//! never waits for the disk: a `write` can be throttled and an `fdatasync` can take seconds on a
//! busy machine, and in lockstep the controller waits for every step's answer. A line that does
//! not fit in the queue is dropped and counted (said once when it happens, and in the count the
//! serve loop reports at the end), never waited for.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;

/// Why a background file failed: its path and the I/O error, as text (the error happened on the
/// writer's thread).
#[derive(Debug, Clone, thiserror::Error)]
#[error("{path}: {message}")]
pub struct WriteFailed {
    /// The file.
    pub path: PathBuf,
    /// What went wrong.
    pub message: String,
}

/// What a background file did, when it is closed.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WriterReport {
    /// Lines written.
    pub written: u64,
    /// Lines dropped because the queue was full (the disk could not keep up).
    pub dropped: u64,
}

struct Line {
    bytes: Vec<u8>,
    /// Make the file durable after this line (`fdatasync`).
    sync: bool,
}

/// A file written on its own thread from a bounded queue of lines.
#[derive(Debug)]
pub struct BackgroundFile {
    path: PathBuf,
    tx: Option<SyncSender<Line>>,
    thread: Option<JoinHandle<u64>>,
    failed: Arc<Mutex<Option<String>>>,
    dropped: u64,
}

impl BackgroundFile {
    /// Write to `file` (already open, positioned where lines go) on a new thread, holding at most
    /// `capacity` lines that are not yet written. `path` names it in errors and warnings.
    pub fn spawn(path: &Path, file: File, capacity: usize) -> std::io::Result<Self> {
        let (tx, rx) = sync_channel::<Line>(capacity.max(1));
        let failed = Arc::new(Mutex::new(None));
        let thread = std::thread::Builder::new()
            .name("sim-file-writer".into())
            .spawn({
                let failed = Arc::clone(&failed);
                move || write_lines(file, &rx, &failed)
            })?;
        Ok(Self {
            path: path.to_path_buf(),
            tx: Some(tx),
            thread: Some(thread),
            failed,
            dropped: 0,
        })
    }

    /// Queue one line (`bytes` with its newline); `sync`: make the file durable after it.
    /// Never blocks. An error once a write on the writer's thread has failed (nothing more is
    /// written then).
    pub fn send(&mut self, bytes: Vec<u8>, sync: bool) -> Result<(), WriteFailed> {
        self.check()?;
        let Some(tx) = &self.tx else {
            return Ok(());
        };
        match tx.try_send(Line { bytes, sync }) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                if self.dropped == 0 {
                    tracing::warn!(
                        "slimdog-sim: {}: the disk does not keep up; lines are dropped (counted) rather than the physics waiting",
                        self.path.display()
                    );
                }
                self.dropped += 1;
            }
            // The writer thread ended: only after a failure, which `check` reports next time.
            Err(TrySendError::Disconnected(_)) => {}
        }
        Ok(())
    }

    /// The writer's failure, if a write failed.
    pub fn check(&self) -> Result<(), WriteFailed> {
        match self
            .failed
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .as_ref()
        {
            Some(message) => Err(WriteFailed {
                path: self.path.clone(),
                message: message.clone(),
            }),
            None => Ok(()),
        }
    }

    /// Lines dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Write what is queued, flush and sync the file, end the thread.
    pub fn close(mut self) -> Result<WriterReport, WriteFailed> {
        self.shut()
    }

    fn shut(&mut self) -> Result<WriterReport, WriteFailed> {
        drop(self.tx.take());
        let written = match self.thread.take() {
            Some(t) => t.join().unwrap_or(0),
            None => 0,
        };
        self.check()?;
        Ok(WriterReport {
            written,
            dropped: self.dropped,
        })
    }
}

impl Drop for BackgroundFile {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.shut();
        }
    }
}

/// The writer's thread: lines from the queue into the file until the queue closes; the count
/// written. After a failure the rest is read and discarded, so the sender never blocks.
fn write_lines(file: File, rx: &Receiver<Line>, failed: &Mutex<Option<String>>) -> u64 {
    let mut w = BufWriter::with_capacity(64 * 1024, file);
    let mut written = 0u64;
    let mut ok = true;
    let fail = |e: std::io::Error| {
        *failed.lock().unwrap_or_else(PoisonError::into_inner) = Some(e.to_string());
    };
    for line in rx {
        if !ok {
            continue;
        }
        let result = w.write_all(&line.bytes).and_then(|()| {
            if line.sync {
                w.flush()?;
                w.get_ref().sync_data()
            } else {
                Ok(())
            }
        });
        match result {
            Ok(()) => written += 1,
            Err(e) => {
                fail(e);
                ok = false;
            }
        }
    }
    if ok && let Err(e) = w.flush().and_then(|()| w.get_ref().sync_data()) {
        fail(e);
    }
    written
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn lines_reach_the_file_in_order_and_a_full_queue_drops_instead_of_waiting() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("lines.txt");
        let mut f = BackgroundFile::spawn(&path, File::create(&path).unwrap(), 4).unwrap();
        for i in 0..100 {
            f.send(format!("{i}\n").into_bytes(), i % 10 == 0).unwrap();
        }
        let report = f.close().unwrap();
        assert_eq!(report.written + report.dropped, 100);
        let text = std::fs::read_to_string(&path).unwrap();
        let got: Vec<u64> = text.lines().map(|l| l.parse().unwrap()).collect();
        assert_eq!(got.len() as u64, report.written);
        assert!(got.windows(2).all(|w| w[0] < w[1]), "in order: {got:?}");
        assert_eq!(got.first(), Some(&0));
    }

    #[test]
    fn a_failed_write_is_an_error_that_names_the_file() {
        // /dev/full: every write fails with ENOSPC.
        let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") else {
            eprintln!("skipped: no /dev/full");
            return;
        };
        let path = Path::new("/dev/full");
        let mut f = BackgroundFile::spawn(path, full, 16).unwrap();
        f.send(b"a line\n".to_vec(), true).unwrap();
        let e = f.close().unwrap_err();
        assert_eq!(e.path, path);
        assert!(e.to_string().starts_with("/dev/full: "), "{e}");
    }
}
