//! SIGINT, SIGTERM and SIGHUP (a closed terminal or ssh session) stop the work cleanly: the first signal sets a flag that the training
//! loops read at every epoch boundary, so the run ends with [`Error::Interrupted`] and every
//! staged output is removed on the way out. A second signal ends the process at once (its
//! staging directories are then removed by the next start, see `report::atomic`).

use std::sync::atomic::{AtomicBool, Ordering};

use crate::error::{Error, Result};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    // Only async-signal-safe calls here: an atomic swap, and _exit on the second signal.
    if STOP.swap(true, Ordering::SeqCst) {
        unsafe { libc::_exit(130) };
    }
}

/// Install the handler for SIGINT, SIGTERM and SIGHUP (the binary does this first thing); each
/// ends the process with exit code 130.
pub fn install() {
    let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only touches an atomic and calls _exit, both async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
        libc::signal(libc::SIGHUP, handler);
    }
}

/// Whether a stop was asked for.
pub fn requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// `Err(Error::Interrupted)` once a stop was asked for: call at every epoch boundary.
pub fn check() -> Result<()> {
    if requested() {
        Err(Error::Interrupted)
    } else {
        Ok(())
    }
}
