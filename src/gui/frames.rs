//! Frames off the UI thread: a worker owns the opened capture, decodes the frames asked for
//! (one, or N accumulated), marks what moved, packs them for the GPU and builds the picking
//! grid. A newer request replaces one not started yet, so scrubbing the slider never queues.
//!
//! Unlike the one-shot `tiepoint_workflow::jobs::Job`s, this worker lives as long as the
//! capture is open and serves a stream of requests (the opened file and its index are kept
//! between frames), like the fit worker in `tiepoint_workflow::fitting`.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::Instant;

use eframe::egui;
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{Decimation, FrameMeta, OpenOptions, PointCloud, open_path};
use tiepoint_pick::PackedPoints;

/// The most points of a cloud file the view holds: above it, every k-th point is shown
/// (k = the smallest power of two that fits), and the frame line says so. About 1.2 GB of
/// memory for the cloud, its GPU copy and the picking grid.
pub const VIEW_BUDGET_POINTS: usize = 20_000_000;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameRequest {
    pub first: usize,
    /// Frames accumulated from `first` on (at least 1).
    pub count: usize,
}

pub struct LoadedFrames {
    pub request: FrameRequest,
    pub points: Arc<PackedPoints>,
    /// The decoded clouds and their moving masks, for merging with other sensors.
    pub clouds: Arc<Vec<PointCloud>>,
    pub moving: Arc<Vec<Vec<bool>>>,
    pub meta: Vec<FrameMeta>,
    pub moving_points: usize,
    /// Height of the ground under the sensor (5th percentile within 15 m), metres.
    pub ground_z: f32,
    pub load_ms: f64,
    /// Set when a cloud above [`VIEW_BUDGET_POINTS`] is shown thinned.
    pub decimation: Option<Decimation>,
    /// What reading the file noticed (points left out, data the header does not count).
    pub warnings: Vec<String>,
}

enum Reply {
    Opened { frames: usize, meta: Vec<FrameMeta> },
    Loaded(Box<LoadedFrames>),
    Failed(String),
}

pub struct FrameLoader {
    pub path: PathBuf,
    /// Known once the worker has opened the file.
    pub frames: usize,
    pub meta: Vec<FrameMeta>,
    pub current: Option<LoadedFrames>,
    pub error: Option<String>,
    pending: Option<FrameRequest>,
    to_worker: Sender<FrameRequest>,
    from_worker: Receiver<Reply>,
    /// Share of the file indexed while opening, in 1/1000.
    progress: Arc<AtomicU32>,
    cancel: Arc<AtomicBool>,
}

impl FrameLoader {
    /// Opens `path` on a worker thread and asks for `first`.
    pub fn open(path: &Path, first: FrameRequest, ctx: &egui::Context) -> Self {
        let (to_worker, requests) = channel::<FrameRequest>();
        let (replies, from_worker) = channel::<Reply>();
        let worker_path = path.to_path_buf();
        let ctx = ctx.clone();
        let progress = Arc::new(AtomicU32::new(0));
        let cancel = Arc::new(AtomicBool::new(false));
        let (p, c) = (progress.clone(), cancel.clone());
        std::thread::Builder::new()
            .name("frames".into())
            .spawn(move || worker(&worker_path, &requests, &replies, &ctx, &p, &c))
            .ok();
        let _ = to_worker.send(first);
        Self {
            path: path.to_path_buf(),
            frames: 0,
            meta: Vec::new(),
            current: None,
            error: None,
            pending: Some(first),
            to_worker,
            from_worker,
            progress,
            cancel,
        }
    }

    /// How far opening (indexing) has got, 0..1, while the frame count is not known yet.
    pub fn opening_progress(&self) -> f32 {
        self.progress.load(Ordering::Relaxed) as f32 / 1000.0
    }

    /// Stops opening the file; the loader then reports that it was cancelled.
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }

    pub fn request(&mut self, r: FrameRequest) {
        let shown = self.current.as_ref().map(|c| c.request);
        if self.pending.or(shown) != Some(r) {
            self.pending = Some(r);
            let _ = self.to_worker.send(r);
        }
    }

    pub fn busy(&self) -> bool {
        self.pending.is_some()
    }

    /// Takes the worker's replies; true when new points arrived.
    pub fn poll(&mut self) -> bool {
        let mut arrived = false;
        while let Ok(reply) = self.from_worker.try_recv() {
            match reply {
                Reply::Opened { frames, meta } => {
                    self.frames = frames;
                    self.meta = meta;
                }
                Reply::Loaded(l) => {
                    if self.pending == Some(l.request) {
                        self.pending = None;
                    }
                    self.error = None;
                    self.current = Some(*l);
                    arrived = true;
                }
                Reply::Failed(e) => {
                    self.pending = None;
                    self.error = Some(e);
                }
            }
        }
        arrived
    }

    /// Seconds between frame starts (the capture rate), from the frame times.
    pub fn frame_period_s(&self) -> f64 {
        let starts: Vec<i64> = self.meta.iter().filter_map(|m| m.start_time_us).collect();
        if starts.len() >= 2 {
            let span = (starts[starts.len() - 1] - starts[0]) as f64 / 1e6;
            (span / (starts.len() - 1) as f64).clamp(0.01, 10.0)
        } else {
            0.1
        }
    }
}

fn worker(
    path: &Path,
    requests: &Receiver<FrameRequest>,
    replies: &Sender<Reply>,
    ctx: &egui::Context,
    progress: &AtomicU32,
    cancel: &AtomicBool,
) {
    let send = |r: Reply| {
        let _ = replies.send(r);
        ctx.request_repaint();
    };
    let opened = open_path(path, &OpenOptions::default(), &mut |p| {
        let share = p.bytes_done as f64 / p.bytes_total.max(1) as f64;
        progress.store((share * 1000.0) as u32, Ordering::Relaxed);
        ctx.request_repaint();
        if cancel.load(Ordering::Relaxed) {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    let mut source = match opened {
        Ok(s) => s,
        Err(_) if cancel.load(Ordering::Relaxed) => {
            send(Reply::Failed("opening was cancelled".into()));
            return;
        }
        Err(e) => {
            send(Reply::Failed(format!("{e}.")));
            return;
        }
    };
    let frames = source.frame_count();
    let meta = (0..frames).filter_map(|k| source.frame_meta(k)).collect();
    send(Reply::Opened { frames, meta });
    while let Ok(mut request) = requests.recv() {
        // Only the newest request matters.
        while let Ok(newer) = requests.try_recv() {
            request = newer;
        }
        let started = Instant::now();
        let first = request.first.min(frames.saturating_sub(1));
        let last = (first + request.count.max(1)).min(frames);
        let mut clouds: Vec<PointCloud> = Vec::new();
        let mut failed = None;
        let mut decimation = None;
        let mut warnings = Vec::new();
        for k in first..last {
            // A capture's frame whole; a cloud file streamed and thinned to the budget.
            match source.frame_view(k, &DecodeOptions::default(), VIEW_BUDGET_POINTS) {
                Ok((c, d)) => {
                    decimation = decimation.or(d);
                    warnings.extend(source.read_warnings().iter().cloned());
                    clouds.push(c);
                }
                Err(e) => {
                    failed = Some(format!("frame {}: {e}.", k + 1));
                    break;
                }
            }
        }
        if let Some(e) = failed {
            send(Reply::Failed(e));
            continue;
        }
        let (points, moving) = PackedPoints::from_frames(&clouds);
        let ground_z = ground_height(&points);
        let meta = clouds.iter().map(|c| c.meta.clone()).collect();
        let moving_points = moving.iter().flatten().filter(|&&m| m).count();
        send(Reply::Loaded(Box::new(LoadedFrames {
            request,
            meta,
            moving_points,
            clouds: Arc::new(clouds),
            moving: Arc::new(moving),
            points: Arc::new(points),
            ground_z,
            load_ms: started.elapsed().as_secs_f64() * 1e3,
            decimation,
            warnings,
        })));
    }
}

/// The 5th percentile of heights within 15 m of the sensor: the road under a pole-mounted
/// sensor (the sensor sits at the origin of the packed points).
pub(super) fn ground_height(points: &PackedPoints) -> f32 {
    let s = points.sensors.first().copied().unwrap_or([0.0; 3]);
    let mut zs: Vec<f32> = points
        .points
        .iter()
        .filter(|p| (p[0] - s[0]).hypot(p[1] - s[1]) < 15.0)
        .map(|p| p[2])
        .collect();
    if zs.is_empty() {
        return points.height.min;
    }
    let k = zs.len() / 20;
    *zs.select_nth_unstable_by(k, f32::total_cmp).1
}
