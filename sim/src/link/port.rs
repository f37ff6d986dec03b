//! The port as a genuine board's USB link has it: the link file that tells a controller where
//! the pty is, the board's reset when a program opens its port (seen through inotify), and the
//! USB-CDC flush timer that holds the device's answers.

use std::io::ErrorKind;
use std::path::Path;

use super::LinkError;

/// Opens of the pseudo-terminal's serial end by other programs, seen through inotify (a
/// genuine Mega resets when its port is opened: DTR).
pub(super) struct OpenWatch {
    fd: libc::c_int,
}

impl OpenWatch {
    pub(super) fn new(path: &str) -> Result<Self, LinkError> {
        let err = |source| LinkError::Watch {
            path: path.to_string(),
            source,
        };
        let c_path = std::ffi::CString::new(path)
            .map_err(|_| err(std::io::Error::from(ErrorKind::InvalidInput)))?;
        // SAFETY: inotify_init1 takes flags only; inotify_add_watch a valid fd and a
        // NUL-terminated path that outlives the call.
        unsafe {
            let fd = libc::inotify_init1(libc::IN_NONBLOCK | libc::IN_CLOEXEC);
            if fd < 0 {
                return Err(err(std::io::Error::last_os_error()));
            }
            if libc::inotify_add_watch(fd, c_path.as_ptr(), libc::IN_OPEN) < 0 {
                let e = std::io::Error::last_os_error();
                libc::close(fd);
                return Err(err(e));
            }
            Ok(Self { fd })
        }
    }

    /// Whether the port was opened since the last call.
    pub(super) fn opened(&mut self) -> bool {
        let mut buf = [0u8; 1024];
        let mut any = false;
        loop {
            // SAFETY: read into a buffer we own, of its length, from our inotify fd.
            let n = unsafe { libc::read(self.fd, buf.as_mut_ptr().cast(), buf.len()) };
            if n <= 0 {
                return any;
            }
            // Every event in it is an IN_OPEN of the one watched path.
            any = true;
        }
    }
}

impl Drop for OpenWatch {
    fn drop(&mut self) {
        // SAFETY: our own fd, closed once.
        unsafe {
            libc::close(self.fd);
        }
    }
}

/// The device's answers held and released on a USB-CDC flush timer (`--usb-cdc-latency-ms`).
pub(super) struct UsbCdc {
    period_s: f64,
    /// The answers held for the next flush.
    pub(super) held: Vec<u8>,
    next_flush_s: f64,
}

impl UsbCdc {
    /// A flush timer of `latency_ms`, holding nothing yet.
    pub(super) fn new(latency_ms: f64) -> Self {
        Self {
            period_s: latency_ms / 1000.0,
            held: Vec::with_capacity(512),
            next_flush_s: 0.0,
        }
    }

    /// Whether the flush has come at `now_s` (the serve loop's clock); the timer runs free, so
    /// the next one is the first tick of its grid after now.
    pub(super) fn due(&mut self, now_s: f64) -> bool {
        if now_s < self.next_flush_s {
            return false;
        }
        self.next_flush_s = ((now_s / self.period_s).floor() + 1.0) * self.period_s;
        !self.held.is_empty()
    }
}

pub(super) fn write_link_file(path: &Path, pty: &str) -> Result<(), LinkError> {
    slimdog_protocol::files::LinkFile {
        port: pty.to_string(),
        pid: Some(std::process::id()),
    }
    .write(path)
    .map_err(|source| LinkError::LinkFile {
        path: path.to_path_buf(),
        source,
    })
}
