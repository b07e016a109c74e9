//! One way to run work off the caller's thread: a [`Job`] runs a closure on its own named
//! thread, which reports progress and checks for cancellation through [`Progress`]; the
//! caller polls for the result once per frame. A worker that cannot start, or that panics,
//! is a result too (an error sentence), never a job that waits forever.

use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, TryRecvError, channel};

/// Called from the worker when there is something new to show (progress or the result):
/// the app passes egui's `request_repaint`, headless callers nothing.
pub type Waker = Arc<dyn Fn() + Send + Sync>;

/// A waker that does nothing (for callers that poll on their own).
pub fn no_waker() -> Waker {
    Arc::new(|| {})
}

/// The worker's side of a job: progress to report and a cancel flag to check.
pub struct Progress {
    done: AtomicUsize,
    total: AtomicUsize,
    cancelled: AtomicBool,
    waker: Waker,
}

impl Progress {
    fn new(waker: Waker) -> Self {
        Self {
            done: AtomicUsize::new(0),
            total: AtomicUsize::new(0),
            cancelled: AtomicBool::new(false),
            waker,
        }
    }

    /// Reports `done` of `total` steps; `Break` when the job was cancelled.
    pub fn report(&self, done: usize, total: usize) -> ControlFlow<()> {
        self.done.store(done, Ordering::Relaxed);
        self.total.store(total, Ordering::Relaxed);
        (self.waker)();
        if self.is_cancelled() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }

    /// Whether the caller gave up on the job (dropped it or called [`Job::cancel`]).
    pub fn is_cancelled(&self) -> bool {
        self.cancelled.load(Ordering::Relaxed)
    }

    /// `(done, total)` as last reported; `total` 0 until the worker said.
    pub fn fraction(&self) -> (usize, usize) {
        (
            self.done.load(Ordering::Relaxed),
            self.total.load(Ordering::Relaxed),
        )
    }
}

/// Work running on its own thread, with its result to poll for.
pub struct Job<T> {
    name: String,
    progress: Arc<Progress>,
    result: Option<Receiver<Result<T, String>>>,
}

impl<T: Send + 'static> Job<T> {
    /// Starts `work` on a thread named `tiepoint-NAME`. `name` says what the job does in
    /// sentences ("the ICP refinement"); its errors come back as sentences.
    pub fn spawn(
        name: &str,
        waker: Waker,
        work: impl FnOnce(&Progress) -> Result<T, String> + Send + 'static,
    ) -> Self {
        let progress = Arc::new(Progress::new(waker));
        let (tx, rx) = channel();
        let worker_progress = Arc::clone(&progress);
        let spawned = std::thread::Builder::new()
            .name(format!("tiepoint-{}", name.replace(' ', "-")))
            .spawn(move || {
                let r = work(&worker_progress);
                let _ = tx.send(r);
                (worker_progress.waker)();
            });
        let result = match spawned {
            Ok(_) => rx,
            Err(e) => {
                let (tx, rx) = channel();
                let _ = tx.send(Err(format!("Cannot start {name}: {e}.")));
                rx
            }
        };
        Self {
            name: name.to_string(),
            progress,
            result: Some(result),
        }
    }

    /// The result once the worker is done (then `None` again, and `is_running` false).
    pub fn poll(&mut self) -> Option<Result<T, String>> {
        let rx = self.result.as_ref()?;
        let r = match rx.try_recv() {
            Ok(r) => r,
            Err(TryRecvError::Empty) => return None,
            Err(TryRecvError::Disconnected) => Err(format!(
                "{} stopped unexpectedly (an internal error; please report it).",
                capitalised(&self.name)
            )),
        };
        self.result = None;
        Some(r)
    }

    /// Waits for the result (tests, headless callers); `None` if it was taken already.
    pub fn wait(&mut self) -> Option<Result<T, String>> {
        let rx = self.result.take()?;
        Some(rx.recv().unwrap_or_else(|_| {
            Err(format!(
                "{} stopped unexpectedly (an internal error; please report it).",
                capitalised(&self.name)
            ))
        }))
    }

    /// Still working (its result not yet taken).
    pub fn is_running(&self) -> bool {
        self.result.is_some()
    }

    /// Asks the worker to stop at its next progress report.
    pub fn cancel(&self) {
        self.progress.cancelled.store(true, Ordering::Relaxed);
    }

    /// `(done, total)` as the worker last reported it.
    pub fn progress(&self) -> (usize, usize) {
        self.progress.fraction()
    }
}

impl<T> Drop for Job<T> {
    /// A job nobody waits for any more stops at its next progress report.
    fn drop(&mut self) {
        self.progress.cancelled.store(true, Ordering::Relaxed);
    }
}

fn capitalised(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_job_returns_its_result_and_its_progress() {
        let mut job = Job::spawn("the sum", no_waker(), |p| {
            let _ = p.report(3, 3);
            Ok(1 + 2)
        });
        assert_eq!(job.wait(), Some(Ok(3)));
        assert_eq!(job.progress(), (3, 3));
        assert!(!job.is_running());
    }

    #[test]
    fn a_cancelled_job_sees_it_at_its_next_report() {
        let (go, wait) = channel::<()>();
        let mut job = Job::spawn("the loop", no_waker(), move |p| {
            let _ = wait.recv();
            match p.report(1, 2) {
                ControlFlow::Break(()) => Err("cancelled".into()),
                ControlFlow::Continue(()) => Ok(()),
            }
        });
        job.cancel();
        go.send(()).unwrap();
        assert_eq!(job.wait(), Some(Err("cancelled".into())));
    }

    #[test]
    fn a_worker_that_panics_is_an_error_sentence() {
        let mut job: Job<()> = Job::spawn("the broken job", no_waker(), |_| panic!("boom"));
        let e = job.wait().unwrap().unwrap_err();
        assert!(e.starts_with("The broken job stopped unexpectedly"), "{e}");
    }
}
