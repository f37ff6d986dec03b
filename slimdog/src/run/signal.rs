//! The stop flag of `slimdog run` (and of `drive` and `sweep`): SIGINT, SIGTERM and SIGHUP set
//! it, the loops watching the children read it.

use std::sync::atomic::{AtomicBool, Ordering};

/// Set by SIGINT, SIGTERM and SIGHUP (a closed terminal is a stop, not a crash).
static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

pub(crate) fn install_signal_handlers() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe; sigaction with
    // a zeroed struct, an empty mask and no SA_RESTART (a blocked read returns EINTR, so a
    // prompt stops at once).
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_signal as *const () as libc::sighandler_t;
        libc::sigemptyset(&mut action.sa_mask);
        for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            libc::sigaction(sig, &action, std::ptr::null_mut());
        }
    }
}

/// Whether SIGINT, SIGTERM or SIGHUP came (after [`install_signal_handlers`]), or the
/// operator asked to stop ([`request_stop`]).
pub(crate) fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// Stop as a signal would (the operator answered a prompt with `q`).
pub(super) fn request_stop() {
    STOP.store(true, Ordering::SeqCst);
}
