//! Every sensor's fit kept up to date on one worker thread. The session sends the pairs and
//! models after each edit, tagged with a generation; the worker waits a moment for a burst
//! of edits to settle (a drag sends one per frame), fits the active sensor first (fit and
//! leave-one-out: what the window shows at once), then the other sensors whose pairs
//! changed, then the quality analysis of the active sensor. A newer request cancels the
//! work in flight at its next leave-one-out step, so the worker never runs behind the user;
//! a result from an older generation is dropped by the receiver.

use std::ops::ControlFlow;
use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, TryRecvError, channel};
use std::time::Duration;

use tiepoint_core::calibrate::{
    CalibrateError, CalibrateOptions, Calibration, ProgressFn, calibrate_with_progress,
};
use tiepoint_core::pairs::Pair;
use tiepoint_core::report::{Analysis, analyze_with_progress};

use crate::jobs::Waker;

/// How long the worker waits for a newer request before it starts fitting: long enough to
/// coalesce the edits of one drag frame, short against the 100 ms a user notices.
pub const SETTLE: Duration = Duration::from_millis(8);

/// What a fit whose solver panicked says (the panic itself goes to stderr).
const INTERNAL_ERROR: &str =
    "the fit stopped on an internal error (please report it with the project file)";

/// Random subsets per pair count in the window's sensitivity study (the CLI's default is
/// larger; the window's is redone after every edit).
pub const WINDOW_DRAWS: usize = 10;

/// The fit the worker runs: [`calibrate_with_progress`] in the app; tests put a solver
/// there that fails or never converges.
pub type FitFn = Arc<
    dyn Fn(&[Pair], &CalibrateOptions, ProgressFn<'_>) -> Result<Calibration, CalibrateError>
        + Send
        + Sync,
>;

/// The real fit.
pub fn default_fit() -> FitFn {
    Arc::new(|pairs, options, progress| calibrate_with_progress(pairs, options, progress))
}

/// How the app fits: as the CLI, except that a fit pair without a height is checked
/// horizontally by a model that needs heights (unticking one height must not remove the
/// whole fit; the fit's warning says so).
pub fn app_options(sensor: &crate::project::Sensor) -> CalibrateOptions {
    CalibrateOptions {
        heightless_as_check: true,
        sensor_height_m: sensor.sensor_height_m,
        ground: sensor.ground_orthometric_m.map(|h_m| {
            tiepoint_core::calibrate::GroundHeight::Orthometric {
                h_m,
                geoid: tiepoint_core::geodesy::GeoidModel::Egm96,
            }
        }),
        horizontal_scale: sensor.horizontal_scale,
        level: sensor.level.clone(),
        ..CalibrateOptions::new(sensor.model)
    }
}

/// One sensor's input to the fit.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorInput {
    /// The sensor's pairs, as in the project.
    pub pairs: Vec<Pair>,
    /// How they are fitted ([`app_options`]).
    pub options: CalibrateOptions,
}

impl SensorInput {
    /// What the fit of `sensor` needs.
    pub fn of(sensor: &crate::project::Sensor) -> Self {
        Self {
            pairs: sensor.pairs.clone(),
            options: app_options(sensor),
        }
    }
}

/// A sensor's calibration (boxed: it is large beside the other replies), or why there is
/// none, as a sentence.
pub type FitResult = Result<Box<Calibration>, String>;

/// What the worker sends back.
#[derive(Debug)]
pub enum FitReply {
    /// A sensor's fit (or why there is none).
    Fit {
        /// The request it answers.
        generation: u64,
        /// Index of the sensor in the project.
        sensor: usize,
        /// The calibration (boxed: it is large beside the other replies), or the reason as
        /// a sentence.
        result: FitResult,
    },
    /// The active sensor's quality analysis (`None`: too few pairs for one).
    Analysis {
        /// The request it answers.
        generation: u64,
        /// The analysis (shared: the worker keeps it to answer unchanged pairs at once).
        analysis: Option<Arc<Analysis>>,
    },
    /// Everything for this generation has been sent.
    Done {
        /// The request it answers.
        generation: u64,
    },
}

struct Request {
    generation: u64,
    sensors: Vec<SensorInput>,
    active: usize,
}

/// The fit worker's handle (the worker stops when it is dropped).
pub struct FitRunner {
    to_worker: Option<Sender<Request>>,
    replies: Receiver<FitReply>,
    latest: Arc<AtomicU64>,
    /// The worker's end was reported (once, not every poll).
    gone_reported: bool,
}

impl FitRunner {
    /// Starts the worker with `fit` as its solver; `waker` is called when a reply is ready.
    pub fn start(fit: FitFn, waker: Waker) -> Self {
        let (to_worker, requests) = channel::<Request>();
        let (replies_tx, replies) = channel();
        let latest = Arc::new(AtomicU64::new(0));
        let worker_latest = Arc::clone(&latest);
        let spawned = std::thread::Builder::new()
            .name("tiepoint-fit".into())
            .spawn(move || worker(&requests, &replies_tx, &worker_latest, &fit, &waker));
        Self {
            to_worker: spawned.ok().map(|_| to_worker),
            replies,
            latest,
            gone_reported: false,
        }
    }

    /// Asks for the fits of `sensors` (the active one first); supersedes earlier requests.
    /// `false` when the worker is gone (nothing will answer).
    pub fn request(&self, generation: u64, sensors: Vec<SensorInput>, active: usize) -> bool {
        self.latest.store(generation, Ordering::Relaxed);
        self.to_worker.as_ref().is_some_and(|tx| {
            tx.send(Request {
                generation,
                sensors,
                active,
            })
            .is_ok()
        })
    }

    /// The replies that arrived, oldest first; an error reply when the worker is gone.
    pub fn poll(&mut self) -> Vec<FitReply> {
        let mut out = Vec::new();
        loop {
            match self.replies.try_recv() {
                Ok(r) => out.push(r),
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    if !std::mem::replace(&mut self.gone_reported, true) {
                        out.push(worker_gone(self.latest.load(Ordering::Relaxed)));
                    }
                    break;
                }
            }
        }
        out
    }

    /// Waits up to `timeout` for one reply (tests and headless callers).
    pub fn wait(&self, timeout: Duration) -> Option<FitReply> {
        match self.replies.recv_timeout(timeout) {
            Ok(r) => Some(r),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => {
                Some(worker_gone(self.latest.load(Ordering::Relaxed)))
            }
        }
    }
}

impl Drop for FitRunner {
    /// Whatever the worker is fitting is superseded: it stops at its next step (a session
    /// replaced while a slow fit runs leaves no thread behind).
    fn drop(&mut self) {
        self.latest.store(u64::MAX, Ordering::Relaxed);
    }
}

/// The reply that stands for every fit when the worker is gone.
pub fn worker_gone(generation: u64) -> FitReply {
    FitReply::Fit {
        generation,
        sensor: usize::MAX,
        result: Err("the fitting worker stopped (an internal error; please report it)".into()),
    }
}

/// Takes requests until the runner is dropped; each newest one is answered in full unless
/// superseded.
fn worker(
    requests: &Receiver<Request>,
    replies: &Sender<FitReply>,
    latest: &AtomicU64,
    fit: &FitFn,
    waker: &Waker,
) {
    // What each sensor was last fitted from and its result, so an edit of one sensor (or of
    // something else in the project) refits only what changed.
    let mut fitted: Vec<Option<(SensorInput, FitResult)>> = Vec::new();
    let mut analysed: Option<(SensorInput, Option<Arc<Analysis>>)> = None;
    while let Ok(mut request) = requests.recv() {
        // Settle: the newest of a burst wins.
        loop {
            match requests.recv_timeout(SETTLE) {
                Ok(newer) => request = newer,
                Err(RecvTimeoutError::Timeout) => break,
                Err(RecvTimeoutError::Disconnected) => return,
            }
        }
        let generation = request.generation;
        let superseded = || latest.load(Ordering::Relaxed) != generation;
        let send = |r: FitReply| {
            let _ = replies.send(r);
            waker();
        };
        fitted.resize(request.sensors.len(), None);
        let Some(active) =
            (!request.sensors.is_empty()).then(|| request.active.min(request.sensors.len() - 1))
        else {
            send(FitReply::Done { generation });
            continue;
        };
        let order =
            std::iter::once(active).chain((0..request.sensors.len()).filter(|&i| i != active));
        let mut cancelled = false;
        for i in order {
            let input = &request.sensors[i];
            let result = match &fitted[i] {
                Some((before, result)) if before == input => result.clone(),
                _ => {
                    let options = &input.options;
                    let mut progress = |_: usize, _: usize| {
                        if superseded() {
                            ControlFlow::Break(())
                        } else {
                            ControlFlow::Continue(())
                        }
                    };
                    // A solver that panics on some input fails that fit, not the worker.
                    let result = std::panic::catch_unwind(AssertUnwindSafe(|| {
                        fit(&input.pairs, options, &mut progress)
                    }));
                    if matches!(result, Ok(Err(CalibrateError::Cancelled))) || superseded() {
                        cancelled = true;
                        break;
                    }
                    let result = match result {
                        Ok(r) => r.map(Box::new).map_err(|e| e.to_string()),
                        Err(_) => Err(INTERNAL_ERROR.to_string()),
                    };
                    fitted[i] = Some((input.clone(), result.clone()));
                    result
                }
            };
            send(FitReply::Fit {
                generation,
                sensor: i,
                result,
            });
        }
        if cancelled {
            continue;
        }
        let input = &request.sensors[active];
        let analysis = match &analysed {
            Some((before, a)) if before == input => a.clone(),
            // No fit, no analysis: it would only repeat the fit's failure.
            _ if fitted[active].as_ref().is_none_or(|(_, r)| r.is_err()) => None,
            _ => {
                let options = &input.options;
                let a = std::panic::catch_unwind(AssertUnwindSafe(|| {
                    analyze_with_progress(
                        &input.pairs,
                        options,
                        WINDOW_DRAWS,
                        crate::GENERATOR,
                        Vec::new(),
                        &mut |_, _, _| {
                            if superseded() {
                                ControlFlow::Break(())
                            } else {
                                ControlFlow::Continue(())
                            }
                        },
                    )
                }));
                if superseded() {
                    continue;
                }
                let a = a.ok().and_then(Result::ok).map(Arc::new);
                analysed = Some((input.clone(), a.clone()));
                a
            }
        };
        send(FitReply::Analysis {
            generation,
            analysis,
        });
        send(FitReply::Done { generation });
    }
}
