//! Aligning a cloud to aerial imagery: the sensor's east, north and yaw found by matching the
//! cloud's ground, seen from above, to a basemap's photo, so that a map-only job needs no
//! hand-clicked pair to start (and none at all where the photo is sharp).
//!
//! What is compared is what the photo shows where it is: the ground and the low returns on it
//! (markings, kerbs, paths, verge edges), each point's intensity or colour; what stands high
//! (roofs and crowns lean in a photo that is not a true orthophoto) is left out, and what
//! moved between frames was left out before (see [`crate::levelling::static_points`]).
//! Intensity and photo brightness are not linearly related, so both are rank-transformed
//! (a monotone relation becomes a straight line) before a normalised cross-correlation.
//!
//! The search is coarse to fine:
//! 1. every heading (or those near a prior fit) at a coarse resolution, the near ground only,
//!    each heading's shifts at once as FFT correlations (masked NCC);
//! 2. around the best few peaks, ever more of the cloud at ever finer steps, each point
//!    sampled in the photo (bilinear) at the candidate pose;
//! 3. a parabola through the last grid gives the sub-step pose and the peak's curvature, the
//!    σ of east, north and yaw.
//!
//! A peak that is not clearly above every other pose (a wrong place, featureless grass, a
//! basemap of somewhere else) is refused with a sentence, never answered.

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::sync::Arc;

use nalgebra::Vector3;
use rayon::prelude::*;
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};
use tiepoint_core::geodesy::{Geodetic, LocalFrame, TILE_SIZE_PX, TileId, WorldPixel};
use tiepoint_tiles::TileReader;

/// Returns nearer than this to the sensor are its own pole and mount, m.
const MIN_RANGE_M: f64 = 2.0;
/// A return this far above the local ground (the lowest return of the cells around it) is
/// not ground: what stands high leans in a photo, m.
pub const LOW_M: f64 = 0.35;
/// Side of the cells the local ground is taken from, m.
const GROUND_CELL_M: f64 = 3.0;
/// Ground samples the coarse search wants within its reach.
const COARSE_SAMPLES: usize = 4_000;
/// The peak must take this share of the correlation the best other candidate leaves,
/// (s − s₂)/(1 − s₂). Measured here: 0.30–0.72 on the sample site and the Autzen cases, 0.18
/// on the blurrier colours of `autzen_trim`, 0.06 for a cloud on the imagery of another place.
pub const MIN_SEPARATION: f64 = 0.12;
/// The coarse best peak's score must keep this share of itself at the fine scale. Measured
/// here: 0.72–0.99 on the sample site and the thin Autzen cloud, 0.31 on `autzen_trim`'s
/// blurrier colours, 0.02 on its intensities alone.
const HOLD: f64 = 0.5;
/// The lowest correlation taken as a match at all.
const MIN_SCORE: f64 = 0.2;
/// Where the fine scale does not hold, the coarse match is still taken (placed to its own
/// cells) when its best peak takes this share of the correlation that the best pose placing
/// the cloud elsewhere leaves, and scores at least [`COARSE_ONLY_SCORE`]. Measured here: 0.38
/// and 0.72 for `autzen_trim`'s colours (taken from other imagery than the basemap's), 0.02
/// for its intensities, which the photo does not show.
pub const COARSE_ONLY_SEPARATION: f64 = 0.25;
/// See [`COARSE_ONLY_SEPARATION`].
pub const COARSE_ONLY_SCORE: f64 = 0.4;
/// The coarse search's photo window is at most this many pixels a side.
const MAX_COARSE_PX: usize = 1_500;
/// The last stage compares the ground within this range of the sensor, m.
const FINE_REACH_M: f64 = 400.0;
/// Points each fine stage samples the photo at (the cloud is thinned to this).
const FINE_POINTS: usize = 60_000;

/// Where and how widely to search.
#[derive(Clone, Debug)]
pub struct AlignOptions {
    /// Roughly where the sensor is (latitude, longitude, degrees).
    pub near: (f64, f64),
    /// How far from `near` the sensor may be, m.
    pub radius_m: f64,
    /// A pose to search around instead of every heading (a fit of the user's pairs).
    pub prior: Option<Prior>,
    /// The ground's ellipsoidal height, m (the ENU frame's height; 0 when unknown: it moves
    /// the horizontal answer by a few millimetres per 100 m).
    pub ground_h_m: f64,
}

/// A pose to search around: from a fit of a few pairs.
#[derive(Clone, Copy, Debug)]
pub struct Prior {
    /// The sensor's latitude, degrees.
    pub lat_deg: f64,
    /// The sensor's longitude, degrees.
    pub lon_deg: f64,
    /// Yaw: the LiDAR's +x axis from east, counter-clockwise, degrees (tiepoint's pose).
    pub yaw_deg: f64,
    /// How far the truth may be from it, m.
    pub within_m: f64,
    /// How far the truth's yaw may be from it, degrees.
    pub within_deg: f64,
}

/// What the search found.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Alignment {
    /// The sensor's latitude, WGS 84 degrees.
    pub lat_deg: f64,
    /// The sensor's longitude, WGS 84 degrees.
    pub lon_deg: f64,
    /// The sensor's east in the ENU frame at `near` (at the ground's height), m.
    pub east_m: f64,
    /// The sensor's north in that frame, m.
    pub north_m: f64,
    /// The LiDAR's +x axis from east, counter-clockwise, degrees.
    pub yaw_deg: f64,
    /// One-sigma of `east_m` from the score's peak, m.
    pub sigma_east_m: f64,
    /// One-sigma of `north_m`, m.
    pub sigma_north_m: f64,
    /// One-sigma of `yaw_deg`, degrees.
    pub sigma_yaw_deg: f64,
    /// The normalised cross-correlation at the peak (−1..1).
    pub score: f64,
    /// The score of the best pose elsewhere (another place or heading).
    pub runner_up: f64,
    /// How far the peak stands above the runner-up: (s − s₂)/(1 − s₂), the share of the
    /// correlation the runner-up leaves that the peak takes (≥ [`MIN_SEPARATION`] is taken
    /// at the fine scale, ≥ [`COARSE_ONLY_SEPARATION`] at the coarse one; the search refuses
    /// below). Score, runner-up and separation are of the scale matched at.
    pub separation: f64,
    /// Ground samples compared at the last stage.
    pub samples: usize,
    /// The photo's zoom level at the last stage.
    pub zoom: u8,
    /// The photo's pixel there, m.
    pub pixel_m: f64,
    /// The cells the cloud was matched at, m: the photo's pixel when the match holds at the
    /// fine scale, the coarse search's cell when only the coarse match holds (a cloud
    /// coloured from other imagery); then σ is no better than half of it.
    pub matched_cell_m: f64,
    /// Whether only the coarse search's match held (see [`Alignment::matched_cell_m`]).
    pub coarse_only: bool,
}

/// Why there is no alignment; each a sentence.
#[derive(Debug, thiserror::Error)]
pub enum AlignError {
    /// The cloud or the options cannot be aligned.
    #[error("{0}")]
    Input(String),
    /// The basemap cannot be read, or does not cover the place.
    #[error("{0}")]
    Imagery(String),
    /// No pose stands out: the answer would be a guess.
    #[error(
        "the cloud does not match the imagery clearly enough to place it: the best pose scores {score:.3}, and another {away} scores {runner_up:.3} (the peak takes {separation:.2} of the correlation the other leaves; 0.12 is needed). Check that --near is within {radius_m:.0} m of the sensor and that the basemap shows this place, or give two map pairs"
    )]
    Ambiguous {
        /// The best pose's score.
        score: f64,
        /// The best other pose's.
        runner_up: f64,
        /// (score − runner_up)/(1 − runner_up).
        separation: f64,
        /// Where the other pose is, in words.
        away: String,
        /// The search radius.
        radius_m: f64,
    },
    /// Cancelled by the caller.
    #[error("cancelled")]
    Cancelled,
}

/// One ground sample: its place in the levelled sensor frame and its value (rank, 0–1).
#[derive(Clone, Copy, Debug)]
pub struct GroundSample {
    /// East-ish and north-ish in the levelled sensor frame, m.
    pub xy: [f64; 2],
    /// The sample's height in the levelled frame (for pairs made from it), m.
    pub z: f64,
    /// The intensity or luminance, as a rank (0–1).
    pub value: f32,
}

/// The ground samples of a levelled cloud: low returns (within [`LOW_M`] of the lowest return
/// of the cells around them), beyond the sensor's own pole, with `values` rank-transformed.
/// `values` is the intensity, or the colour's luminance; `None` where a point has neither.
pub fn ground_samples(levelled: &[[f64; 3]], values: &[f32]) -> Vec<GroundSample> {
    let cell = |p: &[f64; 3]| {
        (
            (p[0] / GROUND_CELL_M).floor() as i64,
            (p[1] / GROUND_CELL_M).floor() as i64,
        )
    };
    let mut lowest: HashMap<(i64, i64), f64> = HashMap::new();
    for p in levelled {
        if !(p.iter().all(|v| v.is_finite())) {
            continue;
        }
        let e = lowest.entry(cell(p)).or_insert(f64::INFINITY);
        *e = e.min(p[2]);
    }
    let mut out = Vec::new();
    for (p, &v) in levelled.iter().zip(values) {
        if !(p.iter().all(|v| v.is_finite()) && v.is_finite()) {
            continue;
        }
        if p[0].hypot(p[1]) < MIN_RANGE_M {
            continue;
        }
        let (i, j) = cell(p);
        let mut ground = f64::INFINITY;
        for di in -1..=1 {
            for dj in -1..=1 {
                if let Some(&z) = lowest.get(&(i + di, j + dj)) {
                    ground = ground.min(z);
                }
            }
        }
        if p[2] - ground <= LOW_M {
            out.push(GroundSample {
                xy: [p[0], p[1]],
                z: p[2],
                value: v,
            });
        }
    }
    let mut values: Vec<f32> = out.iter().map(|s| s.value).collect();
    rank_transform(&mut values);
    for (s, v) in out.iter_mut().zip(values) {
        s.value = v;
    }
    out
}

/// Replaces each value by its rank in 0..1 (ties share their mean rank), so that any
/// monotone relation between two signals becomes a straight line.
fn rank_transform(values: &mut [f32]) {
    let n = values.len();
    if n < 2 {
        return;
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_unstable_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut ranks = vec![0f32; n];
    let mut i = 0;
    while i < n {
        let mut j = i;
        while j + 1 < n && values[order[j + 1]] == values[order[i]] {
            j += 1;
        }
        let r = ((i + j) as f32 / 2.0) / (n - 1) as f32;
        for &k in &order[i..=j] {
            ranks[k] = r;
        }
        i = j + 1;
    }
    values.copy_from_slice(&ranks);
}

/// The basemap's tiles, decoded to luminance on demand and kept.
pub struct Imagery {
    reader: Box<dyn TileReader>,
    max_zoom: u8,
    name: String,
    tiles: std::sync::Mutex<HashMap<TileId, Option<Arc<Vec<f32>>>>>,
}

impl Imagery {
    /// `reader`'s tiles up to `max_zoom`; `name` names the basemap in sentences.
    pub fn new(reader: Box<dyn TileReader>, max_zoom: u8, name: &str) -> Self {
        Self {
            reader,
            // A file's metadata may say anything; no imagery is finer than zoom 24 (1 cm).
            max_zoom: max_zoom.min(24),
            name: name.to_string(),
            tiles: std::sync::Mutex::new(HashMap::new()),
        }
    }

    fn tile(&self, t: TileId) -> Result<Option<Arc<Vec<f32>>>, AlignError> {
        if let Some(hit) = self.tiles.lock().ok().and_then(|m| m.get(&t).cloned()) {
            return Ok(hit);
        }
        let bytes = self.reader.read(t).map_err(|e| {
            AlignError::Imagery(format!("{}: tile {}/{}/{}: {e}", self.name, t.z, t.x, t.y))
        })?;
        let decoded = match bytes {
            None => None,
            Some(b) => {
                let img = image::load_from_memory(&b).map_err(|e| {
                    AlignError::Imagery(format!(
                        "{}: tile {}/{}/{} is not an image: {e}",
                        self.name, t.z, t.x, t.y
                    ))
                })?;
                let rgb = img.to_rgb8();
                if rgb.width() != 256 || rgb.height() != 256 {
                    return Err(AlignError::Imagery(format!(
                        "{}: tile {}/{}/{} is {}×{} pixels, not 256×256",
                        self.name,
                        t.z,
                        t.x,
                        t.y,
                        rgb.width(),
                        rgb.height()
                    )));
                }
                Some(Arc::new(
                    rgb.pixels()
                        .map(|p| {
                            0.299 * f32::from(p[0])
                                + 0.587 * f32::from(p[1])
                                + 0.114 * f32::from(p[2])
                        })
                        .collect(),
                ))
            }
        };
        if let Ok(mut m) = self.tiles.lock() {
            m.insert(t, decoded.clone());
        }
        Ok(decoded)
    }

    /// The zoom whose pixel is no larger than `pixel_m` at `lat_deg` (or the finest held).
    fn zoom_for(&self, pixel_m: f64, lat_deg: f64) -> u8 {
        let at0 = 156_543.033_928 * lat_deg.to_radians().cos();
        let mut z = 0u8;
        while z < self.max_zoom && at0 / f64::from(1u32 << z) > pixel_m {
            z += 1;
        }
        z
    }

    /// The photo's luminance on a north-up ENU grid of `frame`: `w`×`h` pixels of `res` m, the
    /// first centred at (`e0`, `n0`) (row 0 north). Each pixel averages the photo over it.
    fn raster(
        &self,
        frame: &LocalFrame,
        e0: f64,
        n0: f64,
        (w, h): (usize, usize),
        res: f64,
    ) -> Result<Raster, AlignError> {
        let lat = frame.origin().lat_deg;
        let z = self.zoom_for(res, lat);
        let px_m = 156_543.033_928 * lat.to_radians().cos() / f64::from(1u32 << z);
        let sub = ((res / px_m).ceil() as usize).clamp(1, 4);
        // World pixels at the grid's corners of a coarse lattice, exact; bilinear between.
        let step = 16usize;
        let (gw, gh) = (w / step + 2, h / step + 2);
        let mut lattice = vec![[0f64; 2]; gw * gh];
        for gj in 0..gh {
            for gi in 0..gw {
                let e = e0 + (gi * step) as f64 * res;
                let n = n0 - (gj * step) as f64 * res;
                let g = frame.reverse(&Vector3::new(e, n, 0.0));
                let wp = WorldPixel::from_lat_lon(g.lat_deg, g.lon_deg, f64::from(z));
                lattice[gj * gw + gi] = [wp.x, wp.y];
            }
        }
        let world = |fi: f64, fj: f64| -> [f64; 2] {
            let (gi, gj) = (fi / step as f64, fj / step as f64);
            let (i0, j0) = (
                (gi.floor() as usize).min(gw - 2),
                (gj.floor() as usize).min(gh - 2),
            );
            let (ti, tj) = (gi - i0 as f64, gj - j0 as f64);
            let at = |i: usize, j: usize| lattice[j * gw + i];
            let mut out = [0.0; 2];
            for (k, o) in out.iter_mut().enumerate() {
                *o = (1.0 - ti) * (1.0 - tj) * at(i0, j0)[k]
                    + ti * (1.0 - tj) * at(i0 + 1, j0)[k]
                    + (1.0 - ti) * tj * at(i0, j0 + 1)[k]
                    + ti * tj * at(i0 + 1, j0 + 1)[k];
            }
            out
        };
        // The tiles the grid touches, read first (a URL's are fetched here).
        let (a, b) = (world(0.0, 0.0), world(w as f64, h as f64));
        let (c, d) = (world(w as f64, 0.0), world(0.0, h as f64));
        let xs = [a[0], b[0], c[0], d[0]];
        let ys = [a[1], b[1], c[1], d[1]];
        let fmin = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
        let fmax = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (tx0, tx1) = (
            (fmin(&xs) / TILE_SIZE_PX).floor() as i64 - 1,
            (fmax(&xs) / TILE_SIZE_PX).floor() as i64 + 1,
        );
        let (ty0, ty1) = (
            (fmin(&ys) / TILE_SIZE_PX).floor() as i64 - 1,
            (fmax(&ys) / TILE_SIZE_PX).floor() as i64 + 1,
        );
        if (tx1 - tx0 + 1) * (ty1 - ty0 + 1) > 4_096 {
            return Err(AlignError::Input(format!(
                "the area to search needs more than 4,096 tiles of {} at zoom {z}: give a smaller --radius-m",
                self.name
            )));
        }
        let n = 1i64 << z;
        let mut tiles: HashMap<(i64, i64), Arc<Vec<f32>>> = HashMap::new();
        for ty in ty0..=ty1 {
            for tx in tx0..=tx1 {
                if tx < 0 || ty < 0 || tx >= n || ty >= n {
                    continue;
                }
                let id = TileId {
                    z,
                    x: tx as u32,
                    y: ty as u32,
                };
                if let Some(t) = self.tile(id)? {
                    tiles.insert((tx, ty), t);
                }
            }
        }
        let sample = |x: f64, y: f64| -> Option<f32> {
            let (x, y) = (x - 0.5, y - 0.5);
            let (x0, y0) = (x.floor(), y.floor());
            let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
            let mut acc = 0f32;
            for (dx, dy, wgt) in [
                (0.0, 0.0, (1.0 - fx) * (1.0 - fy)),
                (1.0, 0.0, fx * (1.0 - fy)),
                (0.0, 1.0, (1.0 - fx) * fy),
                (1.0, 1.0, fx * fy),
            ] {
                let (px, py) = ((x0 + dx) as i64, (y0 + dy) as i64);
                let t = tiles.get(&(px.div_euclid(256), py.div_euclid(256)))?;
                acc += wgt * t[(py.rem_euclid(256) * 256 + px.rem_euclid(256)) as usize];
            }
            Some(acc)
        };
        let rows: Vec<(Vec<f32>, Vec<bool>)> = (0..h)
            .into_par_iter()
            .map(|j| {
                let mut vals = vec![0f32; w];
                let mut valid = vec![false; w];
                for i in 0..w {
                    let mut acc = 0f32;
                    let mut ok = true;
                    for sj in 0..sub {
                        for si in 0..sub {
                            let fi = i as f64 + (si as f64 + 0.5) / sub as f64 - 0.5;
                            let fj = j as f64 + (sj as f64 + 0.5) / sub as f64 - 0.5;
                            let [x, y] = world(fi, fj);
                            match sample(x, y) {
                                Some(v) => acc += v,
                                None => ok = false,
                            }
                        }
                    }
                    vals[i] = acc / (sub * sub) as f32;
                    valid[i] = ok;
                }
                (vals, valid)
            })
            .collect();
        let mut values = Vec::with_capacity(w * h);
        let mut valid = Vec::with_capacity(w * h);
        for (v, ok) in rows {
            values.extend(v);
            valid.extend(ok);
        }
        let covered = valid.iter().filter(|&&v| v).count() as f64 / (w * h).max(1) as f64;
        // Missing pixels are NaN (the FFT search reads them as the median); everything else
        // is ranked as the cloud is.
        let mut known: Vec<f32> = values
            .iter()
            .zip(&valid)
            .filter(|&(_, &ok)| ok)
            .map(|(&v, _)| v)
            .collect();
        rank_transform(&mut known);
        let mut it = known.into_iter();
        for (v, &ok) in values.iter_mut().zip(&valid) {
            *v = if ok {
                it.next().unwrap_or(0.5)
            } else {
                f32::NAN
            };
        }
        Ok(Raster {
            covered,
            e0,
            n0,
            w,
            h,
            res,
            values,
            zoom: z,
            pixel_m: px_m,
        })
    }
}

/// A north-up grid over the ENU frame: pixel (i, j) centred at (e0 + i·res, n0 − j·res).
struct Raster {
    e0: f64,
    n0: f64,
    w: usize,
    h: usize,
    res: f64,
    /// NaN where the basemap has no imagery.
    values: Vec<f32>,
    /// The share of pixels with imagery.
    covered: f64,
    zoom: u8,
    pixel_m: f64,
}

impl Raster {
    fn bilinear(&self, e: f64, n: f64) -> Option<f32> {
        let fi = (e - self.e0) / self.res;
        let fj = (self.n0 - n) / self.res;
        if !(fi >= 0.0 && fj >= 0.0 && fi < (self.w - 1) as f64 && fj < (self.h - 1) as f64) {
            return None;
        }
        let (i, j) = (fi as usize, fj as usize);
        let (ti, tj) = ((fi - i as f64) as f32, (fj - j as f64) as f32);
        let at = |i: usize, j: usize| self.values[j * self.w + i];
        let v = (1.0 - ti) * (1.0 - tj) * at(i, j)
            + ti * (1.0 - tj) * at(i + 1, j)
            + (1.0 - ti) * tj * at(i, j + 1)
            + ti * tj * at(i + 1, j + 1);
        v.is_finite().then_some(v)
    }
}

/// A candidate pose: yaw (radians) and the sensor's east, north in the frame.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Pose {
    yaw: f64,
    e: f64,
    n: f64,
}

/// Pearson correlation of the samples' values with the photo at `pose`; `None` when fewer
/// than a tenth of the samples (or 20) fall on the photo.
fn point_score(samples: &[GroundSample], map: &Raster, pose: Pose) -> Option<f64> {
    let (s, c) = pose.yaw.sin_cos();
    let (mut n, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0f64, 0f64, 0f64, 0f64, 0f64, 0f64);
    for p in samples {
        let e = c * p.xy[0] - s * p.xy[1] + pose.e;
        let nn = s * p.xy[0] + c * p.xy[1] + pose.n;
        if let Some(m) = map.bilinear(e, nn) {
            let (x, y) = (f64::from(p.value), f64::from(m));
            n += 1.0;
            sx += x;
            sy += y;
            sxx += x * x;
            syy += y * y;
            sxy += x * y;
        }
    }
    if n * 10.0 < samples.len() as f64 || n < 20.0 {
        return None;
    }
    let cov = sxy - sx * sy / n;
    let var = (sxx - sx * sx / n) * (syy - sy * sy / n);
    (var > 0.0).then(|| cov / var.sqrt())
}

/// The samples averaged over square cells of `cell` m: one per occupied cell, at the mean
/// place of its returns with their mean value — the scale the photo is compared at.
fn aggregate(samples: &[GroundSample], cell: f64) -> Vec<GroundSample> {
    let mut cells: HashMap<(i64, i64), ([f64; 3], f64, usize)> = HashMap::new();
    for s in samples {
        let key = (
            (s.xy[0] / cell).floor() as i64,
            (s.xy[1] / cell).floor() as i64,
        );
        let e = cells.entry(key).or_insert(([0.0; 3], 0.0, 0));
        e.0[0] += s.xy[0];
        e.0[1] += s.xy[1];
        e.0[2] += s.z;
        e.1 += f64::from(s.value);
        e.2 += 1;
    }
    let mut out: Vec<((i64, i64), GroundSample)> = cells
        .into_iter()
        .map(|(k, (p, v, n))| {
            let n = n as f64;
            (
                k,
                GroundSample {
                    xy: [p[0] / n, p[1] / n],
                    z: p[2] / n,
                    value: (v / n) as f32,
                },
            )
        })
        .collect();
    // Hash order is arbitrary; a fixed order keeps the result the same run to run.
    out.sort_unstable_by_key(|(k, _)| *k);
    out.into_iter().map(|(_, s)| s).collect()
}

/// Every `k`-th sample so that at most `max` are left (all when fewer).
fn thinned(samples: &[GroundSample], max: usize) -> Vec<GroundSample> {
    let k = samples.len().div_ceil(max.max(1)).max(1);
    samples.iter().step_by(k).copied().collect()
}

/// Samples within `reach` m of the sensor.
fn within(samples: &[GroundSample], reach: f64) -> Vec<GroundSample> {
    samples
        .iter()
        .filter(|s| s.xy[0].hypot(s.xy[1]) <= reach)
        .copied()
        .collect()
}

/// The reach holding about [`COARSE_SAMPLES`] samples, between 40 m and 400 m.
fn coarse_reach(samples: &[GroundSample]) -> f64 {
    let mut d: Vec<f64> = samples.iter().map(|s| s.xy[0].hypot(s.xy[1])).collect();
    d.sort_unstable_by(f64::total_cmp);
    let at = d
        .get(COARSE_SAMPLES.min(d.len().saturating_sub(1)))
        .copied()
        .unwrap_or(40.0);
    at.clamp(40.0, 400.0)
}

/// A peak of the coarse search.
#[derive(Clone, Copy, Debug)]
struct Peak {
    pose: Pose,
    score: f64,
}

/// FFT sizes with small factors only.
fn fast_size(n: usize) -> usize {
    let mut m = n.max(8);
    loop {
        let mut k = m;
        for f in [2, 3, 5] {
            while k.is_multiple_of(f) {
                k /= f;
            }
        }
        if k == 1 {
            return m;
        }
        m += 1;
    }
}

/// 2-D FFT in place (rows, then columns), `n`×`n`.
fn fft2(data: &mut [Complex32], n: usize, fft: &Arc<dyn Fft<f32>>, scratch: &mut Vec<Complex32>) {
    let need = fft.get_inplace_scratch_len();
    if scratch.len() < need {
        scratch.resize(need, Complex32::default());
    }
    for row in data.chunks_exact_mut(n) {
        fft.process_with_scratch(row, scratch);
    }
    let mut col = vec![Complex32::default(); n];
    for i in 0..n {
        for j in 0..n {
            col[j] = data[j * n + i];
        }
        fft.process_with_scratch(&mut col, scratch);
        for j in 0..n {
            data[j * n + i] = col[j];
        }
    }
}

/// The spectra of two real `n`×`n` images, packed in one complex FFT (`a + i·b`).
fn two_spectra(
    a: &[f32],
    b: &[f32],
    n: usize,
    fft: &Arc<dyn Fft<f32>>,
    scratch: &mut Vec<Complex32>,
) -> (Vec<Complex32>, Vec<Complex32>) {
    let mut z: Vec<Complex32> = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| Complex32::new(x, y))
        .collect();
    fft2(&mut z, n, fft, scratch);
    let mut fa = vec![Complex32::default(); n * n];
    let mut fb = vec![Complex32::default(); n * n];
    for j in 0..n {
        for i in 0..n {
            let k = j * n + i;
            let kn = ((n - j) % n) * n + (n - i) % n;
            let (zk, zn) = (z[k], z[kn].conj());
            fa[k] = (zk + zn) * 0.5;
            fb[k] = (zk - zn) * Complex32::new(0.0, -0.5);
        }
    }
    (fa, fb)
}

/// Two real correlations from their spectra in one inverse transform: `(a, b)`, unscaled.
fn two_inverse(
    a: Vec<Complex32>,
    b: &[Complex32],
    n: usize,
    ifft: &Arc<dyn Fft<f32>>,
    scratch: &mut Vec<Complex32>,
) -> Vec<Complex32> {
    let mut d = a;
    for (x, y) in d.iter_mut().zip(b) {
        *x += Complex32::new(0.0, 1.0) * y;
    }
    fft2(&mut d, n, ifft, scratch);
    d
}

/// The coarse search: for each heading in `yaws` (radians), the NCC of the cloud's raster
/// with `map` at every shift, over the pixels where both have data (a masked NCC: the
/// cloud's occupied pixels and the photo's covered ones, six correlations by FFT), at least
/// half the cloud's pixels on the photo; the best peaks (non-maximum suppressed), and the
/// robust spread of all scores (the surface's noise).
fn coarse_search(
    samples: &[GroundSample],
    reach: f64,
    map: &Raster,
    yaws: &[f64],
    progress: &(dyn Fn(usize, usize) -> ControlFlow<()> + Sync),
) -> Result<Vec<Peak>, AlignError> {
    let res = map.res;
    let wt = (2.0 * reach / res).ceil() as usize + 2;
    let n = fast_size(map.w.max(map.h));
    let fft = FftPlanner::<f32>::new().plan_fft_forward(n);
    let ifft = FftPlanner::<f32>::new().plan_fft_inverse(n);
    // The photo's spectra: its mask M, M·F and M·F².
    let mut mf = vec![0f32; n * n];
    let mut ff = vec![0f32; n * n];
    let mut ff2 = vec![0f32; n * n];
    for j in 0..map.h {
        for i in 0..map.w {
            let v = map.values[j * map.w + i];
            if v.is_finite() {
                mf[j * n + i] = 1.0;
                ff[j * n + i] = v;
                ff2[j * n + i] = v * v;
            }
        }
    }
    let mut scratch = Vec::new();
    let (s_mf, s_ff) = two_spectra(&mf, &ff, n, &fft, &mut scratch);
    let (s_ff2, _) = two_spectra(&ff2, &vec![0f32; n * n], n, &fft, &mut scratch);
    let shifts = (map.w.saturating_sub(wt) + 1, map.h.saturating_sub(wt) + 1);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let cancelled = std::sync::atomic::AtomicBool::new(false);
    let per_yaw: Vec<Vec<Peak>> = yaws
        .par_iter()
        .map_init(Vec::new, |scratch, &yaw| {
            if cancelled.load(std::sync::atomic::Ordering::Relaxed) {
                return Vec::new();
            }
            let (s, c) = yaw.sin_cos();
            // The template: mean value and mask per pixel, centred on the sensor.
            let half = (wt / 2) as f64;
            let mut sum = vec![0f32; wt * wt];
            let mut count = vec![0u32; wt * wt];
            for p in samples {
                let u = c * p.xy[0] - s * p.xy[1];
                let v = s * p.xy[0] + c * p.xy[1];
                let a = (u / res + half).round();
                let b = (half - v / res).round();
                if a >= 0.0 && b >= 0.0 && (a as usize) < wt && (b as usize) < wt {
                    let k = b as usize * wt + a as usize;
                    sum[k] += p.value;
                    count[k] += 1;
                }
            }
            let mut mt = vec![0f32; n * n];
            let mut tt = vec![0f32; n * n];
            let mut tt2 = vec![0f32; n * n];
            let mut m = 0f64;
            for b in 0..wt {
                for a in 0..wt {
                    let k = b * wt + a;
                    if count[k] > 0 {
                        let t = sum[k] / count[k] as f32;
                        mt[b * n + a] = 1.0;
                        tt[b * n + a] = t;
                        tt2[b * n + a] = t * t;
                        m += 1.0;
                    }
                }
            }
            let (s_mt, s_tt) = two_spectra(&mt, &tt, n, &fft, scratch);
            let (s_tt2, _) = two_spectra(&tt2, &vec![0f32; n * n], n, &fft, scratch);
            // corr(X, Y)(s) = Σ X(p)·Y(p + s): spectrum conj(X̂)·Ŷ.
            let prod = |x: &[Complex32], y: &[Complex32]| -> Vec<Complex32> {
                x.iter().zip(y).map(|(a, b)| a.conj() * b).collect()
            };
            let n_ab = two_inverse(prod(&s_mt, &s_mf), &prod(&s_tt, &s_mf), n, &ifft, scratch);
            let tf_ab = two_inverse(prod(&s_tt2, &s_mf), &prod(&s_mt, &s_ff), n, &ifft, scratch);
            let ff_ab = two_inverse(prod(&s_mt, &s_ff2), &prod(&s_tt, &s_ff), n, &ifft, scratch);
            let norm = 1.0 / (n * n) as f64;
            let mut scores = vec![f32::NAN; shifts.0 * shifts.1];
            for dy in 0..shifts.1 {
                for dx in 0..shifts.0 {
                    let k = dy * n + dx;
                    let count = f64::from(n_ab[k].re) * norm;
                    if count < 0.5 * m || count < 20.0 {
                        continue;
                    }
                    let st = f64::from(n_ab[k].im) * norm;
                    let stt = f64::from(tf_ab[k].re) * norm;
                    let sf = f64::from(tf_ab[k].im) * norm;
                    let sff = f64::from(ff_ab[k].re) * norm;
                    let stf = f64::from(ff_ab[k].im) * norm;
                    let var_t = stt - st * st / count;
                    let var_f = sff - sf * sf / count;
                    let cov = stf - st * sf / count;
                    if var_t > 1e-6 * count && var_f > 1e-6 * count {
                        scores[dy * shifts.0 + dx] = (cov / (var_t * var_f).sqrt()) as f32;
                    }
                }
            }
            // Local maxima (3 px apart), the best few.
            let mut peaks = Vec::new();
            for dy in 0..shifts.1 {
                for dx in 0..shifts.0 {
                    let v = scores[dy * shifts.0 + dx];
                    if !v.is_finite() {
                        continue;
                    }
                    let mut best = true;
                    'n: for ny in dy.saturating_sub(3)..=(dy + 3).min(shifts.1 - 1) {
                        for nx in dx.saturating_sub(3)..=(dx + 3).min(shifts.0 - 1) {
                            let o = scores[ny * shifts.0 + nx];
                            if o > v || (o == v && (ny, nx) < (dy, dx)) {
                                best = false;
                                break 'n;
                            }
                        }
                    }
                    if best {
                        // The sensor (template centre) lands at map pixel (dx + half, dy + half).
                        let e = map.e0 + (dx as f64 + half) * res;
                        let nn = map.n0 - (dy as f64 + half) * res;
                        peaks.push(Peak {
                            pose: Pose { yaw, e, n: nn },
                            score: f64::from(v),
                        });
                    }
                }
            }
            peaks.sort_by(|a, b| b.score.total_cmp(&a.score));
            peaks.truncate(4);
            let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            if progress(k, yaws.len()).is_break() {
                cancelled.store(true, std::sync::atomic::Ordering::Relaxed);
            }
            peaks
        })
        .collect();
    if cancelled.load(std::sync::atomic::Ordering::Relaxed) {
        return Err(AlignError::Cancelled);
    }
    let mut peaks: Vec<Peak> = per_yaw.iter().flat_map(|p| p.iter().copied()).collect();
    peaks.sort_by(|a, b| b.score.total_cmp(&a.score));
    Ok(peaks)
}

/// Grid search around `centre` (±`k` steps of `dyaw` radians and `dt` m), then a parabola
/// per axis through the best node: the refined pose, its score and the curvatures
/// (per rad², per m², per m²).
fn refine(
    samples: &[GroundSample],
    map: &Raster,
    centre: Pose,
    dyaw: f64,
    dt: f64,
    k: i32,
) -> Option<(Pose, f64, [f64; 3])> {
    let steps: Vec<(i32, i32, i32)> = (-k..=k)
        .flat_map(|a| (-k..=k).flat_map(move |b| (-k..=k).map(move |c| (a, b, c))))
        .collect();
    let at = |a: i32, b: i32, c: i32| Pose {
        yaw: centre.yaw + f64::from(a) * dyaw,
        e: centre.e + f64::from(b) * dt,
        n: centre.n + f64::from(c) * dt,
    };
    let scored: Vec<((i32, i32, i32), f64)> = steps
        .par_iter()
        .filter_map(|&(a, b, c)| point_score(samples, map, at(a, b, c)).map(|s| ((a, b, c), s)))
        .collect();
    let &((a, b, c), best) = scored.iter().max_by(|x, y| x.1.total_cmp(&y.1))?;
    let score_at = |a: i32, b: i32, c: i32| point_score(samples, map, at(a, b, c));
    let mut pose = at(a, b, c);
    let mut curv = [0.0; 3];
    for (axis, h) in [(0usize, dyaw), (1, dt), (2, dt)] {
        let d = |s: i32| match axis {
            0 => (a + s, b, c),
            1 => (a, b + s, c),
            _ => (a, b, c + s),
        };
        let (m, p) = (d(-1), d(1));
        let (Some(fm), Some(fp)) = (score_at(m.0, m.1, m.2), score_at(p.0, p.1, p.2)) else {
            continue;
        };
        let second = fm - 2.0 * best + fp;
        curv[axis] = -second / (h * h);
        if second < 0.0 {
            let off = (0.5 * (fm - fp) / second * h).clamp(-h, h);
            match axis {
                0 => pose.yaw += off,
                1 => pose.e += off,
                _ => pose.n += off,
            }
        }
    }
    Some((pose, best, curv))
}

/// Aligns `samples` (the levelled cloud's [`ground_samples`]) to `imagery`.
pub fn align(
    samples: &[GroundSample],
    imagery: &Imagery,
    options: &AlignOptions,
    progress: &(dyn Fn(usize, usize) -> ControlFlow<()> + Sync),
) -> Result<Alignment, AlignError> {
    if samples.len() < 200 {
        return Err(AlignError::Input(format!(
            "the cloud has {} ground returns with an intensity or colour; aligning it to imagery needs at least 200",
            samples.len()
        )));
    }
    if !(options.radius_m.is_finite() && options.radius_m > 0.0 && options.radius_m <= 2_000.0) {
        return Err(AlignError::Input(format!(
            "--radius-m {} is not a search radius (0 to 2,000 m)",
            options.radius_m
        )));
    }
    let (lat, lon) = options.near;
    tiepoint_core::geodesy::check_lat_lon_h(lat, lon, Some(options.ground_h_m))
        .map_err(|m| AlignError::Input(format!("the place to search near: {m}")))?;
    let frame = LocalFrame::new(Geodetic::lat_lon_h(lat, lon, options.ground_h_m));
    // Where to look and which headings: everywhere within the radius, or near a prior.
    let (centre, radius, yaws): ((f64, f64), f64, Vec<f64>) = match options.prior {
        None => {
            let step = 1.5f64.to_radians();
            let count = (std::f64::consts::TAU / step).round() as usize;
            (
                (0.0, 0.0),
                options.radius_m,
                (0..count)
                    .map(|k| k as f64 * std::f64::consts::TAU / count as f64)
                    .collect(),
            )
        }
        Some(p) => {
            let at = frame.forward(&Geodetic::lat_lon_h(
                p.lat_deg,
                p.lon_deg,
                options.ground_h_m,
            ));
            let step = 0.5f64.to_radians();
            let half = (p.within_deg.to_radians() / step).ceil() as i64;
            (
                (at.x, at.y),
                p.within_m.max(2.0),
                (-half..=half)
                    .map(|k| p.yaw_deg.to_radians() + k as f64 * step)
                    .collect(),
            )
        }
    };
    let reach = coarse_reach(samples);
    let near_samples = within(samples, reach);
    // Coarse enough that the photo's window stays within MAX_COARSE_PX pixels a side (the
    // FFTs' memory grows with its square).
    let res0 = (reach / 60.0)
        .clamp(0.5, 4.0)
        .max(2.0 * (reach + radius) / MAX_COARSE_PX as f64);
    let wt = (2.0 * reach / res0).ceil() as usize + 2;
    let wm = wt + (2.0 * radius / res0).ceil() as usize;
    let half = (wm / 2) as f64 * res0;
    let map0 = imagery.raster(&frame, centre.0 - half, centre.1 + half, (wm, wm), res0)?;
    if map0.covered < 0.5 {
        return Err(AlignError::Imagery(format!(
            "{} has imagery for {:.0} % of the area to search around --near (zoom {}): check --near and that the basemap shows this place",
            imagery.name,
            100.0 * map0.covered,
            map0.zoom
        )));
    }
    let peaks = coarse_search(&near_samples, reach, &map0, &yaws, &|d, t| {
        progress(d, 2 * t)
    })?;
    if peaks.is_empty() {
        return Err(AlignError::Input(
            "the cloud's ground does not overlap the imagery at any pose".into(),
        ));
    };
    let apart = |a: &Pose, b: &Pose| {
        let dyaw = (a.yaw - b.yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        (a.e - b.e).hypot(a.n - b.n) > (4.0 * res0).max(6.0) || dyaw.abs() > 8f64.to_radians()
    };
    // Refine the best few distinct peaks: the coarse grid can rank a true peak second.
    let mut candidates: Vec<Peak> = Vec::new();
    for p in &peaks {
        if candidates.iter().all(|c| apart(&c.pose, &p.pose)) {
            candidates.push(*p);
        }
        if candidates.len() == 3 {
            break;
        }
    }
    let res1 = (res0 / 2.0).clamp(0.25, 1.0);
    let reach1 = (2.0 * reach).min(reach + 200.0);
    let mid = within(samples, reach1);
    // The last stage reaches FINE_REACH_M: a longer lever arm adds little to the yaw, and the
    // photo it needs grows with its square.
    let last = within(samples, FINE_REACH_M);
    let far = last
        .iter()
        .map(|s| s.xy[0].hypot(s.xy[1]))
        .fold(0.0, f64::max);
    // The first stages compare cells of the cloud (a single return's colour or intensity is
    // noisy), the last every return (thinned) on the finest photo held, no finer than 0.1 m.
    let fine = imagery_pixel(imagery, &frame, res1).max(0.1);
    let stage_a = aggregate(&mid, res0 / 2.0);
    let stage_b = aggregate(&mid, res1);
    let stage_c = thinned(&last, FINE_POINTS);
    let mut refined: Vec<(usize, Pose, f64, [f64; 3], Raster)> = Vec::new();
    for (k, c) in candidates.iter().enumerate() {
        if progress(yaws.len() + k, 2 * yaws.len()).is_break() {
            return Err(AlignError::Cancelled);
        }
        let pad = reach1 + 4.0 * res0 + 2.0;
        let wa = (2.0 * pad / (res0 / 2.0)).ceil() as usize;
        let map_a = imagery.raster(&frame, c.pose.e - pad, c.pose.n + pad, (wa, wa), res0 / 2.0)?;
        let Some((p1, _, _)) = refine(
            &stage_a,
            &map_a,
            c.pose,
            0.35f64.to_radians(),
            res0 / 2.0,
            4,
        ) else {
            continue;
        };
        if progress(yaws.len() + k, 2 * yaws.len()).is_break() {
            return Err(AlignError::Cancelled);
        }
        let wb = (2.0 * pad / res1).ceil() as usize;
        let map_b = imagery.raster(&frame, c.pose.e - pad, c.pose.n + pad, (wb, wb), res1)?;
        let Some((p1, _, _)) = refine(&stage_b, &map_b, p1, 0.1f64.to_radians(), res1 / 2.0, 3)
        else {
            continue;
        };
        if progress(yaws.len() + k, 2 * yaws.len()).is_break() {
            return Err(AlignError::Cancelled);
        }
        // The whole cloud at the finest scale it supports.
        let pad2 = far + 2.0;
        let res2 = fine.max(2.0 * pad2 / 6_000.0);
        let w2 = (2.0 * pad2 / res2).ceil() as usize;
        // On a lattice fixed in the frame, so that two starts sample the photo at the same
        // places (a raster shifted by part of a pixel resamples it differently: ~1 cm here).
        let (e2, n2) = (
            ((p1.e - pad2) / res2).floor() * res2,
            ((p1.n + pad2) / res2).ceil() * res2,
        );
        let map2 = imagery.raster(&frame, e2, n2, (w2 + 1, w2 + 1), res2)?;
        let step_yaw = (0.3 * map2.res / far.max(10.0))
            .atan()
            .max(0.005f64.to_radians());
        let Some((p2, _, _)) = refine(&stage_c, &map2, p1, 3.0 * step_yaw, map2.res, 3) else {
            continue;
        };
        let Some((p3, s3, curv)) = refine(&stage_c, &map2, p2, step_yaw, map2.res / 3.0, 2) else {
            continue;
        };
        refined.push((k, p3, s3, curv, map2));
    }
    refined.sort_by(|a, b| b.2.total_cmp(&a.2));
    if std::env::var_os("TIEPOINT_ALIGN_DEBUG").is_some() {
        eprintln!(
            "coarse: reach {reach:.0} m, res {res0:.2} m; fine {fine:.2} m ({} samples)",
            stage_c.len()
        );
        for p in peaks.iter().take(8) {
            eprintln!(
                "  coarse {:.3} at e {:.1} n {:.1} yaw {:.1}",
                p.score,
                p.pose.e,
                p.pose.n,
                p.pose.yaw.to_degrees()
            );
        }
        for r in &refined {
            eprintln!(
                "  refined (candidate {}) {:.4} at e {:.3} n {:.3} yaw {:.3} curv {:?}",
                r.0,
                r.2,
                r.1.e,
                r.1.n,
                r.1.yaw.to_degrees(),
                r.3
            );
        }
    }
    // The coarse search's best peak must hold at the fine scale: where it collapses, the
    // coarse surface was shaped by blur, not by the place (colours taken from other imagery,
    // intensities the photo does not show). Then only a coarse peak that stands out from
    // every pose placing the cloud elsewhere is taken, to its own cells' precision.
    let held = refined.iter().find(|r| r.0 == 0).map_or(0.0, |r| r.2);
    let probes = thinned(&near_samples, 400);
    let elsewhere = (5.0 * res0).max(8.0);
    let away = |p: &Pose| cloud_displacement(&probes, p, &candidates[0].pose) > elsewhere;
    // The best coarse pose placing the cloud elsewhere; with none among the peaks kept (a
    // search narrowed by pairs) there is nothing to judge the coarse peak against.
    let other = peaks
        .iter()
        .find(|p| away(&p.pose))
        .map(|p| p.score.max(0.0));
    let best = candidates[0].score;
    let coarse_separation = other.map_or(0.0, |o| (best - o) / (1.0 - o).max(1e-6));
    // Evidence from the fine scale against the coarse best: another place whose match holds.
    let elsewhere_holds = refined
        .iter()
        .any(|r| r.0 != 0 && away(&candidates[r.0].pose) && r.2 >= HOLD * candidates[r.0].score);
    let coarse_is_clear = other.is_some()
        && !elsewhere_holds
        && coarse_separation >= COARSE_ONLY_SEPARATION
        && best >= COARSE_ONLY_SCORE;
    let other = other.unwrap_or(0.0);
    let fall_back = || {
        coarse_only(
            &near_samples,
            &map0,
            candidates[0].pose,
            (other, coarse_separation),
            &frame,
        )
    };
    if held < HOLD * candidates[0].score {
        if coarse_is_clear {
            return fall_back();
        }
        return Err(AlignError::Input(format!(
            "the cloud matches the imagery only when blurred: the best coarse match (score {best:.2} at {res0:.1} m cells) falls to {held:.2} at the photo's {fine:.2} m pixels, and another place scores {other:.2} (the best takes {coarse_separation:.2} of the correlation it leaves; {COARSE_ONLY_SEPARATION} is needed), so the place cannot be told from others — the cloud's colours may come from other imagery, or its intensities may not show what the photo does; give two map pairs"
        )));
    }
    let mut refined = refined.into_iter();
    let Some((from, pose, score, curv, map)) = refined.next() else {
        return Err(AlignError::Input(
            "the cloud's ground does not overlap the imagery at any pose".into(),
        ));
    };
    // The peak must stand out among the candidates refined the same way: (s − s₂)/(1 − s₂)
    // of the remaining correlation, where a place the photo does not show gives several
    // peaks of about the same score. And it must have been a peak of the coarse search near
    // its best, not a weak one that refining happened to lift.
    let runner = refined.next();
    // No other candidate refined: the best coarse peak away from the answer stands in (a
    // coarse score runs higher than a refined one, so this errs towards refusing).
    let runner_up = runner.as_ref().map_or_else(
        || {
            peaks
                .iter()
                .find(|p| apart(&p.pose, &pose))
                .map_or(0.0, |p| p.score.max(0.0))
        },
        |r| r.2.max(0.0),
    );
    let separation = (score - runner_up) / (1.0 - runner_up).max(1e-6);
    let coarse_best = candidates[0].score;
    let coarse_ok = candidates[from].score >= coarse_best - 0.1 * (1.0 - coarse_best).max(0.1);
    if separation < MIN_SEPARATION || score < MIN_SCORE || !coarse_ok {
        // Fine peaks of about one score around the coarse best, which is clear: the detail
        // differs (other imagery), the place does not — so the best fine candidate must be
        // of the coarse best's place, not one elsewhere.
        if coarse_is_clear && !away(&candidates[from].pose) {
            return fall_back();
        }
        let away = runner.as_ref().map_or_else(String::new, |r| {
            let dyaw = ((r.1.yaw - pose.yaw).to_degrees() + 180.0).rem_euclid(360.0) - 180.0;
            format!(
                "{:.0} m away, turned {dyaw:.0}°,",
                (r.1.e - pose.e).hypot(r.1.n - pose.n)
            )
        });
        return Err(AlignError::Ambiguous {
            score,
            runner_up,
            separation,
            away,
            radius_m: options.radius_m,
        });
    }
    let all = stage_c;
    // No better than half the photo's pixel: the photo's own drawing (its resampling, what
    // leans) is not in the score's noise. Measured errors are 0.5–1 of this σ on the cases
    // of benches/align.rs.
    let (se, sn, sy) = peak_sigmas(&all, &map, score, curv, map.pixel_m / 2.0);
    finish(
        &frame,
        pose,
        (se, sn, sy),
        (score, runner_up, separation),
        all.len(),
        &map,
        (map.pixel_m, false),
    )
}

/// σ of (east m, north m, yaw °) from the peak's curvatures: the pose at which the score
/// falls by its own noise level, (1 − r²)/√n_eff for n_eff independent photo pixels; no
/// better than `floor_m` horizontally.
fn peak_sigmas(
    samples: &[GroundSample],
    map: &Raster,
    score: f64,
    curv: [f64; 3],
    floor_m: f64,
) -> (f64, f64, f64) {
    let n_eff = (samples.len() as f64)
        .min(area_pixels(samples, map.pixel_m.max(map.res)))
        .max(1.0);
    let delta = (1.0 - score * score).max(0.01) / n_eff.sqrt();
    let sigma = |k: f64, floor: f64| {
        if k > 0.0 {
            (delta / k).sqrt().max(floor)
        } else {
            f64::INFINITY
        }
    };
    (
        sigma(curv[1], floor_m),
        sigma(curv[2], floor_m),
        sigma(curv[0], 1e-4).to_degrees(),
    )
}

/// The mean distance between where two poses put the cloud's `probes`, m: poses that turn
/// about a point of the cloud place it alike though the sensors lie metres apart.
fn cloud_displacement(probes: &[GroundSample], a: &Pose, b: &Pose) -> f64 {
    let (sa, ca) = a.yaw.sin_cos();
    let (sb, cb) = b.yaw.sin_cos();
    let total: f64 = probes
        .iter()
        .map(|p| {
            let (x, y) = (p.xy[0], p.xy[1]);
            let de = (ca * x - sa * y + a.e) - (cb * x - sb * y + b.e);
            let dn = (sa * x + ca * y + a.n) - (sb * x + cb * y + b.n);
            de.hypot(dn)
        })
        .sum();
    total / probes.len().max(1) as f64
}

/// The coarse match, refined on the coarse search's own cells (a parabola gives the
/// sub-cell place), with σ no better than half a cell.
fn coarse_only(
    samples: &[GroundSample],
    map: &Raster,
    start: Pose,
    (runner_up, separation): (f64, f64),
    frame: &LocalFrame,
) -> Result<Alignment, AlignError> {
    let cells = aggregate(samples, map.res);
    let flat = || {
        AlignError::Input(
            "the match with the imagery has no peak at the coarse scale either: give two map pairs"
                .into(),
        )
    };
    let (p1, _, _) =
        refine(&cells, map, start, 0.5f64.to_radians(), map.res / 2.0, 3).ok_or_else(flat)?;
    let (pose, score, curv) =
        refine(&cells, map, p1, 0.2f64.to_radians(), map.res / 4.0, 2).ok_or_else(flat)?;
    let sigmas = peak_sigmas(&cells, map, score, curv, map.res / 2.0);
    finish(
        frame,
        pose,
        sigmas,
        (score, runner_up, separation),
        cells.len(),
        map,
        (map.res, true),
    )
}

/// The alignment from a refined pose and its σ; refused where the score has no peak.
fn finish(
    frame: &LocalFrame,
    pose: Pose,
    (se, sn, sy): (f64, f64, f64),
    (score, runner_up, separation): (f64, f64, f64),
    samples: usize,
    map: &Raster,
    matched_cell_m: (f64, bool),
) -> Result<Alignment, AlignError> {
    if !(se.is_finite() && sn.is_finite() && sy.is_finite()) {
        return Err(AlignError::Input(format!(
            "the match with the imagery has no peak along {}: the score is flat there (a featureless place, or not the place the basemap shows); give two map pairs",
            if !sy.is_finite() {
                "the heading"
            } else {
                "east or north"
            }
        )));
    }
    let g = frame.reverse(&Vector3::new(pose.e, pose.n, 0.0));
    Ok(Alignment {
        lat_deg: g.lat_deg,
        lon_deg: g.lon_deg,
        east_m: pose.e,
        north_m: pose.n,
        yaw_deg: pose.yaw.to_degrees().rem_euclid(360.0),
        sigma_east_m: se,
        sigma_north_m: sn,
        sigma_yaw_deg: sy,
        score,
        runner_up,
        separation,
        samples,
        zoom: map.zoom,
        pixel_m: map.pixel_m,
        matched_cell_m: matched_cell_m.0,
        coarse_only: matched_cell_m.1,
    })
}

/// The pixel of the finest zoom held, at the frame's latitude, m (not above `at_most`).
fn imagery_pixel(imagery: &Imagery, frame: &LocalFrame, at_most: f64) -> f64 {
    let lat = frame.origin().lat_deg;
    let z = imagery.zoom_for(0.0, lat);
    (156_543.033_928 * lat.to_radians().cos() / f64::from(1u32 << z)).min(at_most)
}

/// Distinct photo pixels of side `px` the samples fall on (at the sensor's own frame).
fn area_pixels(samples: &[GroundSample], px: f64) -> f64 {
    let mut cells: std::collections::HashSet<(i64, i64)> = std::collections::HashSet::new();
    for s in samples {
        cells.insert(((s.xy[0] / px).floor() as i64, (s.xy[1] / px).floor() as i64));
    }
    cells.len() as f64
}

/// Everything an alignment job needs besides the cloud and the imagery.
#[derive(Clone, Debug)]
pub struct AlignJob {
    /// Roughly where the sensor is (latitude, longitude, degrees).
    pub near: (f64, f64),
    /// How far from `near` the sensor may be, m.
    pub radius_m: f64,
    /// The user's pairs so far: with two or more, the search goes around their fit; all are
    /// fitted with the image pairs.
    pub pairs: Vec<tiepoint_core::pairs::Pair>,
    /// The LiDAR origin's height above the ground, m, as typed (checked against the
    /// levelling's plane).
    pub sensor_height_m: Option<f64>,
    /// The ground's height at the site.
    pub ground: Option<tiepoint_core::calibrate::GroundHeight>,
    /// Level the sensor from its ground (else it is taken as level).
    pub level: bool,
    /// What the cloud is called in sentences and the document ("ne.pcap").
    pub name: String,
}

/// What an alignment job made: the alignment, the level, the pairs (the user's and the
/// image pairs) and their fit.
pub struct AlignResult {
    /// The search's answer.
    pub alignment: Alignment,
    /// The level found from the ground (when asked for).
    pub level: Option<tiepoint_core::level::Level>,
    /// The user's pairs (less any earlier alignment's image pairs) followed by the new
    /// image pairs.
    pub pairs: Vec<tiepoint_core::pairs::Pair>,
    /// The horizontal model's fit of `pairs`.
    pub fitted: crate::table_fit::TableFitted,
    /// The fit's sentences about doubtful results (a typed height the ground contradicts).
    pub warnings: Vec<String>,
}

/// Image pairs made per alignment.
pub const IMAGE_PAIRS: usize = 12;

/// Each point's value for the comparison: the colour's luminance where the cloud has colour,
/// else its intensity, for the points [`crate::levelling::static_points`] keeps; `None` when
/// the cloud has neither (or only a constant).
pub fn static_values(clouds: &[tiepoint_cloud::PointCloud]) -> Option<Vec<f32>> {
    use tiepoint_cloud::background::{STATIC_SHARE, VOXEL_M, moving_mask};
    let refs: Vec<&tiepoint_cloud::PointCloud> = clouds.iter().collect();
    let moving = moving_mask(&refs, VOXEL_M, STATIC_SHARE);
    let mut out = Vec::new();
    for (c, m) in clouds.iter().zip(&moving) {
        for i in 0..c.len() {
            if m.get(i).copied().unwrap_or(false) {
                continue;
            }
            out.push(match (&c.rgb, &c.intensity) {
                (Some(rgb), _) => {
                    let [r, g, b] = rgb[i];
                    0.299 * f32::from(r) + 0.587 * f32::from(g) + 0.114 * f32::from(b)
                }
                (None, Some(int)) => int[i],
                (None, None) => return None,
            });
        }
    }
    let first = *out.first()?;
    out.iter().any(|&v| v != first).then_some(out)
}

/// The whole job on frames of one sensor (its origin at 0): level, ground samples, the
/// search, image pairs, and the horizontal model's fit of them with the user's pairs.
pub fn align_clouds(
    clouds: &[tiepoint_cloud::PointCloud],
    imagery: &Imagery,
    job: &AlignJob,
    progress: &(dyn Fn(usize, usize) -> ControlFlow<()> + Sync),
) -> anyhow::Result<AlignResult> {
    use tiepoint_core::calibration::LidarFrame;
    use tiepoint_core::fit::Model;
    let name = &job.name;
    let points = crate::levelling::static_points(clouds);
    let values = static_values(clouds).ok_or_else(|| {
        anyhow::anyhow!(
            "{name} has neither intensity nor colour: aligning it to imagery needs one of them"
        )
    })?;
    let level = if job.level {
        let mut l = tiepoint_core::level::level_from_ground(&points)
            .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        l.from = name.clone();
        Some(l)
    } else {
        None
    };
    let rotation = level
        .as_ref()
        .map_or_else(nalgebra::Matrix3::identity, |l| l.rotation());
    let levelled: Vec<[f64; 3]> = points
        .iter()
        .map(|p| {
            let q = rotation * Vector3::new(p[0], p[1], p[2]);
            [q.x, q.y, q.z]
        })
        .collect();
    let samples = ground_samples(&levelled, &values);
    let ground_h = job
        .ground
        .and_then(|g| g.ellipsoidal_at(job.near.0, job.near.1))
        .unwrap_or(0.0);
    // An earlier alignment's image pairs are neither evidence for this one nor a place to
    // search around: they are replaced.
    let given: Vec<tiepoint_core::pairs::Pair> = job
        .pairs
        .iter()
        .filter(|p| p.source != tiepoint_core::pairs::Source::Image)
        .cloned()
        .collect();
    let options = AlignOptions {
        near: job.near,
        radius_m: job.radius_m,
        prior: prior_from(&given, level.clone()),
        ground_h_m: ground_h,
    };
    let alignment = align(&samples, imagery, &options, progress)
        .map_err(|e| anyhow::anyhow!("{name} on {}: {e}", imagery.name))?;
    let mut pairs = given;
    pairs.extend(image_pairs(
        &alignment,
        &samples,
        &rotation,
        &options,
        IMAGE_PAIRS,
    ));
    // A typed height the levelling's ground contradicts is said by the fit's warnings.
    let sensor_height = job
        .sensor_height_m
        .or(level.as_ref().map(|l| l.above_ground_m));
    let table = crate::table_fit::TableFit {
        model: Model::Horizontal,
        origin: None,
        sensor_height_m: sensor_height,
        ground: job.ground,
        horizontal_scale: false,
        lidar_frame: LidarFrame::Velodyne,
        level: level.clone(),
    };
    let fit_options = table.options(|n| format!("--{n}"))?;
    let lines: Vec<u64> = (0..pairs.len() as u64).map(|i| i + 2).collect();
    let fitted = crate::table_fit::fit_table(
        "the image pairs",
        &pairs,
        &lines,
        &fit_options,
        LidarFrame::Velodyne,
        &mut |_, _| ControlFlow::Continue(()),
    )
    .map_err(|e| anyhow::anyhow!("{}", e.sentence))?;
    let mut fitted = fitted;
    if alignment.coarse_only {
        fitted.document.warnings.push(format!(
            "the cloud matched the photo only at {:.1} m cells, not pixel by pixel (its colours or intensities differ from the photo in detail, as when taken from other imagery): it is placed to about ±{:.1} m; add two map pairs on sharp features to tighten it",
            alignment.matched_cell_m,
            2.0 * alignment.sigma_east_m.max(alignment.sigma_north_m)
        ));
    }
    Ok(AlignResult {
        alignment,
        level,
        pairs,
        warnings: fitted.document.warnings.clone(),
        fitted,
    })
}

/// A pose to search around from the user's pairs (two or more with a LiDAR point).
fn prior_from(
    pairs: &[tiepoint_core::pairs::Pair],
    level: Option<tiepoint_core::level::Level>,
) -> Option<Prior> {
    use tiepoint_core::fit::Model;
    let usable = pairs
        .iter()
        .filter(|p| p.enabled && p.point_in_lidar.is_some())
        .count();
    if usable < 2 {
        return None;
    }
    let mut options = tiepoint_core::calibrate::CalibrateOptions::new(Model::Horizontal);
    options.sensor_height_m = Some(0.0);
    options.level = level;
    let cal = tiepoint_core::calibrate::calibrate(pairs, &options).ok()?;
    let m = cal.transform.enu_from_lidar;
    // The LiDAR's +x axis in ENU: the yaw, as the alignment counts it.
    let yaw = m[(1, 0)].atan2(m[(0, 0)]).to_degrees();
    Some(Prior {
        lat_deg: cal.sensor.lat_deg,
        lon_deg: cal.sensor.lon_deg,
        yaw_deg: yaw,
        within_m: (4.0 * cal.rmse.horizontal).clamp(3.0, 15.0),
        within_deg: if usable == 2 { 12.0 } else { 6.0 },
    })
}

impl Imagery {
    /// The basemap named as everywhere else (an .mbtiles file, a folder of z/x/y tiles or a
    /// URL template), refused when `near` is outside the area it declares.
    pub fn open(text: &str, near: (f64, f64)) -> anyhow::Result<Self> {
        let source =
            tiepoint_tiles::TileSource::from_text(text, "a basemap").map_err(anyhow::Error::msg)?;
        Self::from_source(&source, text, near)
    }

    /// As [`Self::open`], for a source already made (paths resolved); `text` names it.
    /// Blocking (a folder is listed, a file queried): call it on a worker.
    pub fn from_source(
        source: &tiepoint_tiles::TileSource,
        text: &str,
        near: (f64, f64),
    ) -> anyhow::Result<Self> {
        let coverage = tiepoint_tiles::readers::coverage_of(source);
        if let Some(b) = coverage.bounds
            && !b.contains(near.0, near.1)
        {
            anyhow::bail!(
                "{text}: {:.6}, {:.6} is outside the basemap's area ({:.5}..{:.5}° N, {:.5}..{:.5}° E): choose the basemap of this place",
                near.0,
                near.1,
                b.south,
                b.north,
                b.west,
                b.east
            );
        }
        let reader =
            tiepoint_tiles::open_reader(source).map_err(|e| anyhow::anyhow!("{text}: {e}"))?;
        Ok(Self::new(reader, coverage.zoom_range().1, text))
    }

    /// The basemap's name in sentences.
    pub fn name(&self) -> &str {
        &self.name
    }
}

/// The alignment as pairs a fit (and a person) can use: `count` ground samples spread around
/// the sensor, each with where the alignment puts it (no height), `source: image`, the
/// alignment's σ at its range and its confidence. `level` turns the levelled samples back
/// into the LiDAR frame. The pairs share one alignment: they are not independent evidence,
/// and the fit's RMSE over them says nothing of its error (their σ does).
pub fn image_pairs(
    alignment: &Alignment,
    samples: &[GroundSample],
    level: &nalgebra::Matrix3<f64>,
    options: &AlignOptions,
    count: usize,
) -> Vec<tiepoint_core::pairs::Pair> {
    use tiepoint_core::pairs::{Pair, Role, Source};
    let frame = LocalFrame::new(Geodetic::lat_lon_h(
        options.near.0,
        options.near.1,
        options.ground_h_m,
    ));
    let far = samples
        .iter()
        .map(|s| s.xy[0].hypot(s.xy[1]))
        .fold(0.0, f64::max);
    // Near enough to see on both views (and within the imagery of a small site).
    let ring = (0.4 * far).clamp(5.0, 40.0);
    let sectors = count.max(3);
    let mut best: Vec<Option<(f64, GroundSample)>> = vec![None; sectors];
    for s in samples {
        let a = s.xy[1].atan2(s.xy[0]).rem_euclid(std::f64::consts::TAU);
        let k = ((a / std::f64::consts::TAU * sectors as f64) as usize).min(sectors - 1);
        let d = (s.xy[0].hypot(s.xy[1]) - ring).abs();
        if best[k].is_none_or(|(b, _)| d < b) {
            best[k] = Some((d, *s));
        }
    }
    let (sy, cy) = alignment.yaw_deg.to_radians().sin_cos();
    let back = level.transpose();
    let confidence = (alignment.separation / (2.0 * MIN_SEPARATION)).clamp(0.0, 1.0);
    best.into_iter()
        .flatten()
        .enumerate()
        .map(|(i, (_, s))| {
            let (x, y) = (s.xy[0], s.xy[1]);
            let e = cy * x - sy * y + alignment.east_m;
            let n = sy * x + cy * y + alignment.north_m;
            let g = frame.reverse(&Vector3::new(e, n, 0.0));
            let lidar = back * Vector3::new(x, y, s.z);
            let r = x.hypot(y);
            let sigma = (0.5 * (alignment.sigma_east_m.powi(2) + alignment.sigma_north_m.powi(2))
                + (r * alignment.sigma_yaw_deg.to_radians()).powi(2))
            .sqrt();
            Pair {
                id: format!("I{}", i + 1),
                label: format!("image match {:.0} m from the sensor", r),
                point_in_lidar: Some([lidar.x, lidar.y, lidar.z]),
                lat_deg: g.lat_deg,
                lon_deg: g.lon_deg,
                h_m: None,
                held_h_m: None,
                source: Source::Image,
                sigma_h_m: Some(sigma),
                sigma_v_m: None,
                enabled: true,
                role: Role::Fit,
                confidence: Some(confidence),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_are_spread_over_0_to_1_and_ties_share_theirs() {
        let mut v = vec![10.0, 30.0, 20.0, 20.0];
        rank_transform(&mut v);
        assert_eq!(v, vec![0.0, 1.0, 0.5, 0.5]);
    }

    #[test]
    fn fft_sizes_have_small_factors() {
        assert_eq!(fast_size(7), 8);
        assert_eq!(fast_size(97), 100);
        assert_eq!(fast_size(121), 125);
    }
}
