//! Ctrl+C (SIGINT), SIGTERM and SIGHUP as a flag, so that a command run from the command line
//! ends cleanly instead of being cut: a recording or a replay with its pcap flushed and
//! complete, `tiepoint apply` with its partial output removed.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static INTERRUPTED: AtomicBool = AtomicBool::new(false);
/// The first signal caught (0: none).
static SIGNAL: AtomicI32 = AtomicI32::new(0);

/// The flag Ctrl+C, SIGTERM or SIGHUP sets from now on. A second one, once the first was
/// seen and the flag not yet acted on, still stops the process as usual.
pub fn stop_on_interrupt() -> &'static AtomicBool {
    install(false);
    &INTERRUPTED
}

/// As [`stop_on_interrupt`], and a closed pipe on stdout or stderr (SIGPIPE) sets the flag
/// too instead of ending the process at once: for a command that must remove what it was
/// writing before it ends. Its writes to stdout and stderr must then not panic on an error.
pub fn stop_on_interrupt_or_closed_pipe() -> &'static AtomicBool {
    install(true);
    &INTERRUPTED
}

/// `Err` once a signal set the flag: the work in progress stops with it.
pub fn check() -> Result<(), Interrupted> {
    if INTERRUPTED.load(Ordering::Relaxed) {
        Err(Interrupted {
            signal: SIGNAL.load(Ordering::Relaxed),
        })
    } else {
        Ok(())
    }
}

/// Work stopped by a signal.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Interrupted {
    /// The signal's number (2 SIGINT, 15 SIGTERM, 1 SIGHUP, 13 SIGPIPE).
    pub signal: i32,
}

impl Interrupted {
    /// The exit status a shell expects of a process the signal ended: 128 + its number.
    pub fn exit_code(&self) -> u8 {
        u8::try_from(128 + self.signal.clamp(0, 127)).unwrap_or(130)
    }

    /// Whether it was a closed pipe: nobody reads a message then.
    pub fn is_closed_pipe(&self) -> bool {
        self.signal == 13
    }

    /// The signal's name as a user knows it (e.g. "Ctrl+C").
    pub fn name(&self) -> &'static str {
        match self.signal {
            1 => "SIGHUP (the terminal closed)",
            2 => "Ctrl+C",
            13 => "a closed pipe",
            15 => "SIGTERM",
            _ => "a signal",
        }
    }
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "interrupted by {}", self.name())
    }
}

impl std::error::Error for Interrupted {}

#[cfg(unix)]
fn install(closed_pipe: bool) {
    extern "C" fn on_signal(signal: libc::c_int) {
        // Only atomics: all a signal handler may safely do here.
        let _ = SIGNAL.compare_exchange(0, signal, Ordering::SeqCst, Ordering::SeqCst);
        if INTERRUPTED.swap(true, Ordering::SeqCst) && signal != libc::SIGPIPE {
            // SAFETY: _exit is async-signal-safe.
            unsafe { libc::_exit(128 + signal) };
        }
    }
    let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: installs a handler that only touches atomics (and may _exit).
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
        libc::signal(libc::SIGHUP, handler);
        if closed_pipe {
            libc::signal(libc::SIGPIPE, handler);
        }
    }
}

#[cfg(not(unix))]
fn install(_closed_pipe: bool) {
    // Elsewhere Ctrl+C ends the process as it always did.
    let _ = Ordering::SeqCst;
}
