//! Tiles off the UI thread. The view asks for the tiles it shows every frame
//! (`request`); workers — two for a tile server, as its policy allows — take the newest
//! requests first, read the cache, fetch, decode to RGBA and hand the images back (`poll`).
//! Failures show as a state with the sentence and the time of the next try (exponential
//! backoff); a 404 is a missing tile, not an error. The queue is bounded: tiles scrolled
//! past are dropped and asked for again if they come back into view.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use tiepoint_core::geodesy::TileId;

use crate::cache::{Cached, DiskCache};
use crate::readers::{TileError, TileReader};

/// Tile states the loader keeps at most (the default of [`LoaderOptions::max_tracked`]).
/// A state is a few dozen bytes, but one is made for every tile ever looked at — missing
/// ones and failures included (an offline server: every tile panned past) — so without a
/// limit they grow for as long as the map is panned. Beyond it the states asked for longest
/// ago go (a tile that comes back into view is asked for again). Well above the textures a
/// view keeps, so a tile with a texture is rarely forgotten.
pub const MAX_TRACKED_TILES: usize = 4096;

/// A decoded tile, RGBA8, row-major from the north-west corner.
#[derive(Clone, Debug, PartialEq)]
pub struct TileImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// RGBA8 pixels, `width × height × 4` bytes.
    pub rgba: Vec<u8>,
}

/// Where a requested tile stands.
#[derive(Clone, Debug, PartialEq)]
pub enum TileState {
    /// Requested, not yet delivered.
    Loading,
    /// Delivered by `poll`; the caller keeps the image.
    Ready,
    /// The source has no such tile.
    Missing,
    /// Fetching or decoding failed.
    Failed {
        /// Why, as a sentence.
        error: String,
        /// When it will be tried again (None: it will not).
        retry_in: Option<Duration>,
    },
}

/// How a [`TileLoader`] fetches.
pub struct LoaderOptions {
    /// Worker threads (the OSM policy allows 2 connections).
    pub threads: usize,
    /// Requests waiting beyond this are dropped, oldest first.
    pub max_queued: usize,
    /// Tile states kept beyond this are dropped, those asked for longest ago first
    /// ([`MAX_TRACKED_TILES`]).
    pub max_tracked: usize,
    /// First retry delay; doubled per failure up to `max_backoff`.
    pub backoff: Duration,
    /// Longest retry delay.
    pub max_backoff: Duration,
    /// Where fetched tiles are kept between runs; `None`: no disk cache.
    pub cache: Option<DiskCache>,
}

impl Default for LoaderOptions {
    fn default() -> Self {
        Self {
            threads: 2,
            max_queued: 256,
            max_tracked: MAX_TRACKED_TILES,
            backoff: Duration::from_secs(1),
            max_backoff: Duration::from_secs(60),
            cache: None,
        }
    }
}

enum Outcome {
    Image(TileImage),
    Missing,
    Failed(TileError),
}

struct Entry {
    state: TileState,
    failures: u32,
    retry_at: Option<Instant>,
    /// The `TileLoader::ticks` of the last `request` (least recently asked for goes first).
    asked: u64,
}

struct Shared {
    queue: Mutex<Vec<TileId>>,
    wake: Condvar,
    stop: AtomicBool,
    reader: Box<dyn TileReader>,
    cache: Option<DiskCache>,
    notify: Box<dyn Fn() + Send + Sync>,
}

/// Fetches and decodes tiles on worker threads, with retries and an optional disk cache.
pub struct TileLoader {
    shared: Arc<Shared>,
    results: Receiver<(TileId, Outcome)>,
    entries: HashMap<TileId, Entry>,
    options: LoaderOptions,
    /// Counts `request`s: the entries' clock.
    ticks: u64,
    /// `ticks` when the view's current frame began asking ([`Self::begin_frame`]).
    frame_start: u64,
}

impl TileLoader {
    /// Starts the workers. `notify` is called from a worker after each finished tile (the
    /// UI asks for a repaint there).
    pub fn new(
        reader: Box<dyn TileReader>,
        mut options: LoaderOptions,
        notify: Box<dyn Fn() + Send + Sync>,
    ) -> Self {
        let shared = Arc::new(Shared {
            queue: Mutex::new(Vec::new()),
            wake: Condvar::new(),
            stop: AtomicBool::new(false),
            reader,
            cache: options.cache.take(),
            notify,
        });
        let (send, results) = channel();
        for k in 0..options.threads.max(1) {
            let shared = shared.clone();
            let send = send.clone();
            let _ = std::thread::Builder::new()
                .name(format!("tiles-{k}"))
                .spawn(move || worker(&shared, &send));
        }
        Self {
            shared,
            results,
            entries: HashMap::new(),
            options,
            ticks: 0,
            frame_start: 0,
        }
    }

    /// The tile's state, asking for it when it is new or due for another try.
    pub fn request(&mut self, tile: TileId) -> TileState {
        let now = Instant::now();
        self.ticks += 1;
        let due = match self.entries.get(&tile) {
            None => true,
            Some(e) => e.retry_at.is_some_and(|t| t <= now),
        };
        if due {
            let failures = self.entries.get(&tile).map_or(0, |e| e.failures);
            self.entries.insert(
                tile,
                Entry {
                    state: TileState::Loading,
                    failures,
                    retry_at: None,
                    asked: self.ticks,
                },
            );
            self.enqueue(tile);
            self.bound_entries();
        }
        let Some(e) = self.entries.get_mut(&tile) else {
            return TileState::Loading; // dropped from a full queue at once
        };
        e.asked = self.ticks;
        match &e.state {
            TileState::Failed { error, .. } => TileState::Failed {
                error: error.clone(),
                retry_in: e.retry_at.map(|t| t.saturating_duration_since(now)),
            },
            s => s.clone(),
        }
    }

    fn enqueue(&mut self, tile: TileId) {
        let dropped: Vec<TileId> = {
            let Ok(mut q) = self.shared.queue.lock() else {
                return;
            };
            q.retain(|t| *t != tile);
            q.push(tile);
            let excess = q.len().saturating_sub(self.options.max_queued.max(1));
            q.drain(..excess).collect()
        };
        for t in dropped {
            self.entries.remove(&t);
        }
        self.shared.wake.notify_one();
    }

    /// Keeps at most `max_tracked` states: beyond it, drops the quarter asked for longest
    /// ago (in one sort, not one per request) and their queued requests.
    fn bound_entries(&mut self) {
        let max = self.options.max_tracked.max(1);
        if self.entries.len() <= max {
            return;
        }
        let mut by_age: Vec<(u64, TileId)> =
            self.entries.iter().map(|(t, e)| (e.asked, *t)).collect();
        by_age.sort_unstable_by_key(|&(asked, _)| asked);
        let excess = self.entries.len() - max + max / 4;
        let gone: Vec<TileId> = by_age.iter().take(excess).map(|&(_, t)| t).collect();
        for t in &gone {
            self.entries.remove(t);
        }
        if let Ok(mut q) = self.shared.queue.lock() {
            q.retain(|t| self.entries.contains_key(t));
        }
    }

    /// Tiles finished since the last call, as images; failures and missing tiles update
    /// their states.
    pub fn poll(&mut self) -> Vec<(TileId, TileImage)> {
        let mut ready = Vec::new();
        while let Ok((tile, outcome)) = self.results.try_recv() {
            let Some(e) = self.entries.get_mut(&tile) else {
                continue; // forgotten meanwhile
            };
            match outcome {
                Outcome::Image(img) => {
                    e.state = TileState::Ready;
                    e.failures = 0;
                    ready.push((tile, img));
                }
                Outcome::Missing => e.state = TileState::Missing,
                Outcome::Failed(err) => {
                    e.failures += 1;
                    e.retry_at = err.is_transient().then(|| {
                        let factor = 2u32.saturating_pow(e.failures.saturating_sub(1).min(16));
                        Instant::now()
                            + (self.options.backoff * factor).min(self.options.max_backoff)
                    });
                    e.state = TileState::Failed {
                        error: err.to_string(),
                        retry_in: None,
                    };
                }
            }
        }
        ready
    }

    /// Lets go of a tile (its texture was evicted): asking again loads it again.
    pub fn forget(&mut self, tile: TileId) {
        self.entries.remove(&tile);
    }

    /// Tiles whose state the loader keeps (loading, ready, missing, failed).
    pub fn tracked(&self) -> usize {
        self.entries.len()
    }

    /// A view's frame of requests begins: what it asks for until [`Self::end_frame`] is all
    /// that stays queued.
    pub fn begin_frame(&mut self) {
        self.frame_start = self.ticks + 1;
    }

    /// Drops the queued requests this frame did not ask for (tiles zoomed or scrolled past),
    /// so the queue never holds more than one screen's tiles. They are asked for again if
    /// they come back into view.
    pub fn end_frame(&mut self) {
        let start = self.frame_start;
        let entries = &mut self.entries;
        if let Ok(mut q) = self.shared.queue.lock() {
            q.retain(|t| {
                let keep = entries.get(t).is_some_and(|e| e.asked >= start);
                if !keep {
                    entries.remove(t);
                }
                keep
            });
        }
    }

    /// Requests waiting for a worker (not yet taken).
    pub fn queued(&self) -> usize {
        self.shared.queue.lock().map_or(0, |q| q.len())
    }

    /// Requests waiting or in flight.
    pub fn loading(&self) -> usize {
        self.entries
            .values()
            .filter(|e| e.state == TileState::Loading)
            .count()
    }
}

impl Drop for TileLoader {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        self.shared.wake.notify_all();
    }
}

fn worker(shared: &Shared, send: &Sender<(TileId, Outcome)>) {
    loop {
        let tile = {
            let Ok(mut q) = shared.queue.lock() else {
                return;
            };
            loop {
                if shared.stop.load(Ordering::SeqCst) {
                    return;
                }
                if let Some(t) = q.pop() {
                    break t;
                }
                q = match shared.wake.wait(q) {
                    Ok(q) => q,
                    Err(_) => return,
                };
            }
        };
        let outcome = load(shared, tile);
        if send.send((tile, outcome)).is_err() {
            return;
        }
        (shared.notify)();
    }
}

fn load(shared: &Shared, tile: TileId) -> Outcome {
    let cached = shared.cache.as_ref().and_then(|c| c.get(tile));
    match &cached {
        Some(Cached::Tile { bytes, fresh: true }) => return decode(tile, bytes),
        Some(Cached::Missing { fresh: true }) => return Outcome::Missing,
        _ => {}
    }
    match shared.reader.read(tile) {
        Ok(Some(bytes)) => {
            let out = decode(tile, &bytes);
            if let (Outcome::Image(_), Some(cache)) = (&out, &shared.cache) {
                // A cache that cannot be written costs a re-fetch later, nothing more.
                let _ = cache.put(tile, &bytes);
            }
            out
        }
        Ok(None) => {
            if let Some(cache) = &shared.cache {
                let _ = cache.put_missing(tile);
            }
            Outcome::Missing
        }
        Err(e) => match cached {
            // Offline with an old copy: better than nothing.
            Some(Cached::Tile { bytes, .. }) => decode(tile, &bytes),
            Some(Cached::Missing { .. }) => Outcome::Missing,
            None => Outcome::Failed(e),
        },
    }
}

fn decode(tile: TileId, bytes: &[u8]) -> Outcome {
    match image::load_from_memory(bytes) {
        Ok(img) => {
            let rgba = img.to_rgba8();
            Outcome::Image(TileImage {
                width: rgba.width(),
                height: rgba.height(),
                rgba: rgba.into_raw(),
            })
        }
        Err(e) => Outcome::Failed(TileError::Permanent(format!(
            "tile {}/{}/{} is not an image ({e})",
            tile.z, tile.x, tile.y
        ))),
    }
}
