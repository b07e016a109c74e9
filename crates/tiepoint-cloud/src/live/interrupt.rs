//! Ctrl+C (SIGINT, and SIGTERM) as a flag, so that a recording or a replay run from the
//! command line ends cleanly — the pcap flushed and complete — instead of being cut.

use std::sync::atomic::{AtomicBool, Ordering};

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// The flag Ctrl+C sets from now on. A second Ctrl+C, once the first was seen and the flag
/// not yet acted on, still stops the process as usual.
pub fn stop_on_interrupt() -> &'static AtomicBool {
    install();
    &INTERRUPTED
}

#[cfg(unix)]
fn install() {
    extern "C" fn on_signal(_: libc::c_int) {
        // Only an atomic store: all a signal handler may safely do here.
        if INTERRUPTED.swap(true, Ordering::SeqCst) {
            // SAFETY: _exit is async-signal-safe.
            unsafe { libc::_exit(130) };
        }
    }
    let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: installs a handler that only touches an atomic (and may _exit).
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
}

#[cfg(not(unix))]
fn install() {
    // Elsewhere Ctrl+C ends the process as it always did.
    let _ = Ordering::SeqCst;
}
