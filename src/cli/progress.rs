//! Progress of long headless work on the terminal (stderr), and Ctrl+C as a cancel.
//!
//! Nothing is printed for work that ends within a second, so small jobs and scripts see no
//! noise; on a terminal one line is rewritten in place, otherwise a line every five seconds.

use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub struct TerminalProgress {
    what: String,
    started: Instant,
    last: Option<Instant>,
    tty: bool,
    interrupted: &'static AtomicBool,
    printed: bool,
}

impl TerminalProgress {
    /// Starts timing `what` (e.g. "fitting NE_pairs.csv"); Ctrl+C from now on cancels it.
    pub fn new(what: impl Into<String>) -> Self {
        Self {
            what: what.into(),
            started: Instant::now(),
            last: None,
            tty: std::io::stderr().is_terminal(),
            interrupted: tiepoint_cloud::live::interrupt::stop_on_interrupt(),
            printed: false,
        }
    }

    /// Reports `done` of `total` steps of `stage`; `Break` when Ctrl+C was pressed.
    pub fn step(
        &mut self,
        stage: &dyn std::fmt::Display,
        done: usize,
        total: usize,
    ) -> ControlFlow<()> {
        if self.interrupted.load(Ordering::SeqCst) {
            return ControlFlow::Break(());
        }
        let now = Instant::now();
        let every = if self.tty {
            Duration::from_millis(200)
        } else {
            Duration::from_secs(5)
        };
        let due = now.duration_since(self.started) >= Duration::from_secs(1)
            && self.last.is_none_or(|t| now.duration_since(t) >= every);
        if due {
            self.last = Some(now);
            self.printed = true;
            let pct = if total > 0 {
                100.0 * done as f64 / total as f64
            } else {
                0.0
            };
            let line = format!(
                "{}: {stage} {done}/{total} ({pct:.0} %), {:.0} s — Ctrl+C cancels",
                self.what,
                now.duration_since(self.started).as_secs_f64()
            );
            if self.tty {
                eprint!("\r\x1b[2K{line}");
            } else {
                eprintln!("{line}");
            }
        }
        ControlFlow::Continue(())
    }
}

impl Drop for TerminalProgress {
    fn drop(&mut self) {
        if self.printed && self.tty {
            eprintln!();
        }
    }
}
