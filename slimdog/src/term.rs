//! The operator's terminal: raw mode while a console runs, and the keys that have arrived
//! (`slimdog drive`, `slimdog calibrate`).

use std::io::Write;

/// The terminal in raw mode (no echo, no line buffering) while the console runs; restored on
/// drop, whatever ends the console.
pub(crate) struct RawTerminal {
    saved: Option<libc::termios>,
}

impl RawTerminal {
    /// Raw mode on stdin, when it is a terminal.
    pub(crate) fn enter() -> Self {
        // SAFETY: tcgetattr/tcsetattr on stdin with a termios we own; isatty first.
        unsafe {
            if libc::isatty(0) != 1 {
                return Self { saved: None };
            }
            let mut t: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(0, &mut t) != 0 {
                return Self { saved: None };
            }
            let saved = t;
            t.c_lflag &= !(libc::ICANON | libc::ECHO);
            t.c_cc[libc::VMIN] = 0;
            t.c_cc[libc::VTIME] = 0;
            libc::tcsetattr(0, libc::TCSANOW, &t);
            Self { saved: Some(saved) }
        }
    }
}

impl Drop for RawTerminal {
    fn drop(&mut self) {
        if let Some(t) = &self.saved {
            // SAFETY: restores the settings read in `enter`.
            unsafe {
                libc::tcsetattr(0, libc::TCSANOW, t);
            }
        }
        print!("\x1b[?25h");
        let _ = std::io::stdout().flush();
    }
}

/// The keys that arrived on stdin (none when nothing did).
pub(crate) fn read_keys(buf: &mut [u8; 64]) -> &[u8] {
    let mut pfd = libc::pollfd {
        fd: 0,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: poll on one pollfd we own, then read into our buffer.
    let n = unsafe {
        if libc::poll(&mut pfd, 1, 0) <= 0 || pfd.revents & libc::POLLIN == 0 {
            return &buf[..0];
        }
        libc::read(0, buf.as_mut_ptr().cast(), buf.len())
    };
    &buf[..n.max(0) as usize]
}
