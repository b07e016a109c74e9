//! The sensor's level from a capture or a cloud file: a few frames spread over the capture,
//! what moved between them left out, the rest to [`tiepoint_core::level`]. The CLI's
//! `--level-from`, `autopair` and the app's *Level from the ground* all come here.

use std::ops::Range;

use tiepoint_cloud::background::{STATIC_SHARE, VOXEL_M, moving_mask};
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{CloudSource, PointCloud};
use tiepoint_core::level::{Level, level_from_ground};

/// Frames of a capture the ground is taken from: enough for every lane to be clear of
/// traffic in most of them, few enough to read in a second.
pub const LEVEL_FRAMES: usize = 10;
/// Points of a cloud file read for the level (a file is thinned to this).
const CLOUD_BUDGET: usize = 4_000_000;

/// At most `n` frames spread evenly over `range` (all of them when it holds fewer).
pub fn spread_frames(range: Range<usize>, n: usize) -> Vec<usize> {
    let len = range.len();
    if len <= n {
        return range.collect();
    }
    (0..n)
        .map(|k| range.start + k * (len - 1) / (n - 1).max(1))
        .collect()
}

/// The points of `clouds` (frames of one sensor, its origin at 0) that did not move between
/// them, in the sensor's frame, m.
pub fn static_points(clouds: &[PointCloud]) -> Vec<[f64; 3]> {
    let refs: Vec<&PointCloud> = clouds.iter().collect();
    let moving = moving_mask(&refs, VOXEL_M, STATIC_SHARE);
    clouds
        .iter()
        .zip(&moving)
        .flat_map(|(c, m)| {
            (0..c.len())
                .filter(|&i| !m.get(i).copied().unwrap_or(false))
                .map(|i| c.position_f64(i))
        })
        .collect()
}

/// Reads up to [`LEVEL_FRAMES`] frames of `range` (a cloud file: its one frame, thinned) and
/// levels the sensor from their ground; `name` says where the level came from in the
/// document ("ne.pcap").
pub fn level_from_source(
    source: &mut CloudSource,
    range: Range<usize>,
    options: &DecodeOptions,
    name: &str,
) -> anyhow::Result<Level> {
    let frames = spread_frames(range, LEVEL_FRAMES);
    if frames.is_empty() {
        anyhow::bail!("{name} has no frames to level the sensor from");
    }
    let mut clouds = Vec::with_capacity(frames.len());
    for &k in &frames {
        let (cloud, _) = source
            .frame_view(k, options, CLOUD_BUDGET)
            .map_err(|e| anyhow::anyhow!("{name}, frame {k}: {e}"))?;
        clouds.push(cloud);
    }
    let points = static_points(&clouds);
    let mut level = level_from_ground(&points).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    level.from = match frames.as_slice() {
        _ if !source.is_capture() => name.to_string(),
        [first, .., last] => format!("{name}, {} frames of {first}..={last}", frames.len()),
        _ => format!("{name}, frame {}", frames[0]),
    };
    Ok(level)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_spread_over_the_range() {
        assert_eq!(spread_frames(0..4, 10), vec![0, 1, 2, 3]);
        assert_eq!(spread_frames(0..100, 3), vec![0, 49, 99]);
        assert_eq!(spread_frames(5..25, 10).len(), 10);
        assert_eq!(spread_frames(5..25, 10)[9], 24);
        assert!(spread_frames(3..3, 10).is_empty());
    }
}
