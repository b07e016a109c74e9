//! Time synchronisation of two captures (dissertation §3.4): frames matched by their start
//! (and end) times, after the clock offset between the sensors is taken out. Any capture
//! kind takes part (Velodyne, Ouster, Hesai, a bag's clouds): each gives its frames'
//! [`FrameClock`]s ([`crate::CloudSource::frame_clocks`]).
//!
//! The offset is estimated from the data: both captures were recorded by host clocks, and
//! each frame carries the sensor's time of its first firing and the host's time of the packet
//! (or message) that held it. With one recording host (or hosts on NTP) the host clock is
//! common, so median(sensor − host) of B minus that of A is B's clock offset against A's,
//! whatever the sensors' own clocks do (PPS-locked or free-running). Sensors of different
//! makers send a packet at different points of its firings, so across makers the estimate
//! carries up to one packet's duration (≈ 1.5 ms for an Ouster at 1024 × 10) of bias; a given
//! offset, or one from moving objects, overrides it.

use serde::Serialize;

/// A frame's times, as every capture kind gives them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FrameClock {
    /// The frame's first firing, µs (since the Unix epoch when the capture tells the date).
    pub start_time_us: i64,
    /// The frame's last firing, µs (as `start_time_us`).
    pub end_time_us: i64,
    /// The sensor's clock minus the recording host's at the frame's first packet, µs:
    /// the first firing's time against the host's timestamp of the packet holding it.
    pub host_lag_us: f64,
}

impl FrameClock {
    /// A frame whose first firing (at `start_time_us`) came in a packet the host stamped
    /// `start_host_us`.
    pub fn stamped(start_time_us: i64, end_time_us: i64, start_host_us: i64) -> Self {
        Self {
            start_time_us,
            end_time_us,
            host_lag_us: (start_time_us - start_host_us) as f64,
        }
    }
}

/// A frame of capture A and the frame of capture B closest to it in time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FrameMatch {
    /// Frame index in A.
    pub a: usize,
    /// Frame index in B.
    pub b: usize,
    /// B's start minus A's start (B's clock corrected by the offset), µs.
    pub start_dt_us: i64,
    /// B's end minus A's end (offset-corrected), µs.
    pub end_dt_us: i64,
}

/// How two sensors' captures line up in time.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SyncReport {
    /// B's clock minus A's clock, µs.
    pub offset_us: f64,
    /// Where the offset came from: "host clock" or "given".
    pub offset_source: &'static str,
    /// Median absolute deviation of the per-frame estimates, µs (host-clock jitter).
    pub offset_spread_us: Option<f64>,
    /// One match per frame of A that has a frame of B near it.
    pub matches: Vec<FrameMatch>,
}

/// Why two captures could not be synchronised.
#[derive(Debug, thiserror::Error)]
pub enum SyncError {
    /// A capture ("A" or "B") has no frames with times.
    #[error("capture {0} has no frames with times")]
    NoFrames(&'static str),
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// (sensor − host) per frame, µs.
fn lags(frames: &[FrameClock]) -> Vec<f64> {
    frames
        .iter()
        .map(|f| f.host_lag_us)
        .filter(|v| v.is_finite())
        .collect()
}

/// B's clock minus A's from the common host clock, with the spread of the estimate.
pub fn clock_offset_us(a: &[FrameClock], b: &[FrameClock]) -> Result<(f64, f64), SyncError> {
    let (mut la, mut lb) = (lags(a), lags(b));
    if la.is_empty() {
        return Err(SyncError::NoFrames("A"));
    }
    if lb.is_empty() {
        return Err(SyncError::NoFrames("B"));
    }
    let (ma, mb) = (median(&mut la), median(&mut lb));
    let mut dev: Vec<f64> = la
        .iter()
        .map(|v| (v - ma).abs())
        .chain(lb.iter().map(|v| (v - mb).abs()))
        .collect();
    Ok((mb - ma, median(&mut dev)))
}

/// The frame of B whose start (B's clock less `offset_us`) is nearest `start_a_us`.
pub fn nearest_frame(starts_b_us: &[i64], start_a_us: i64, offset_us: f64) -> Option<usize> {
    let shift = offset_us.round() as i64;
    (0..starts_b_us.len()).min_by_key(|&j| (starts_b_us[j] - shift - start_a_us).abs())
}

/// Pairs each frame of `a` with the frame of `b` nearest in time, with B's clock
/// shifted by `offset_us` (B minus A).
pub fn match_frames(a: &[FrameClock], b: &[FrameClock], offset_us: f64) -> Vec<FrameMatch> {
    let shift = offset_us.round() as i64;
    let starts_b: Vec<i64> = b.iter().map(|f| f.start_time_us).collect();
    a.iter()
        .enumerate()
        .filter_map(|(i, fa)| {
            let j = nearest_frame(&starts_b, fa.start_time_us, offset_us)?;
            let fb = &b[j];
            Some(FrameMatch {
                a: i,
                b: j,
                start_dt_us: fb.start_time_us - shift - fa.start_time_us,
                end_dt_us: fb.end_time_us - shift - fa.end_time_us,
            })
        })
        .collect()
}

/// The clock offset between two captures (given, or from the host clocks) and their
/// frame matches.
pub fn synchronise(
    a: &[FrameClock],
    b: &[FrameClock],
    given_offset_us: Option<f64>,
) -> Result<SyncReport, SyncError> {
    let (offset_us, offset_source, offset_spread_us) = match given_offset_us {
        Some(o) => (o, "given", None),
        None => {
            let (o, s) = clock_offset_us(a, b)?;
            (o, "host clock", Some(s))
        }
    };
    Ok(SyncReport {
        offset_us,
        offset_source,
        offset_spread_us,
        matches: match_frames(a, b, offset_us),
    })
}
