//! Static against moving: over several frames of one sensor, a voxel that most frames hit
//! is background; points in voxels that only a few frames hit belong to something that moved
//! (a vehicle, a pedestrian). Works in the sensor's own frame, so the sensor must not move.

use std::collections::HashMap;

use crate::cloud::PointCloud;

/// Voxel edge used by the app, metres: coarse enough that a far wall, sampled at different
/// azimuths in each rotation, still hits the same voxels.
pub const VOXEL_M: f64 = 0.5;
/// A voxel hit by at least this share of the frames is static.
pub const STATIC_SHARE: f64 = 0.5;

/// Per frame, per point: true when the point lies in a voxel that fewer than `static_share`
/// of the frames hit. With fewer than three frames nothing can be told apart: all false.
pub fn moving_mask(frames: &[&PointCloud], voxel_m: f64, static_share: f64) -> Vec<Vec<bool>> {
    if frames.len() < 3 {
        return frames.iter().map(|f| vec![false; f.len()]).collect();
    }
    let key = |p: [f64; 3]| p.map(|c| (c / voxel_m).floor() as i32);
    // voxel → (frames that hit it, last frame that did)
    let mut hits: HashMap<[i32; 3], (u32, usize)> = HashMap::new();
    let keys: Vec<Vec<[i32; 3]>> = frames
        .iter()
        .enumerate()
        .map(|(k, f)| {
            (0..f.len())
                .map(|i| {
                    let v = key(f.position_f64(i));
                    let e = hits.entry(v).or_insert((0, usize::MAX));
                    if e.1 != k {
                        e.0 += 1;
                        e.1 = k;
                    }
                    v
                })
                .collect()
        })
        .collect();
    let needed = (static_share * frames.len() as f64).ceil() as u32;
    keys.iter()
        .map(|ks| ks.iter().map(|v| hits[v].0 < needed).collect())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_passing_object_is_moving_and_the_wall_is_not() {
        let frames: Vec<PointCloud> = (0..5)
            .map(|k| {
                // A wall at x = 10 in every frame, and a car moving 3 m a frame along y.
                let mut pts: Vec<[f64; 3]> = (0..20).map(|j| [10.0, j as f64 * 0.3, 1.0]).collect();
                pts.push([5.0, k as f64 * 3.0, 0.5]);
                PointCloud::from_f64_positions(&pts)
            })
            .collect();
        let refs: Vec<&PointCloud> = frames.iter().collect();
        let mask = moving_mask(&refs, VOXEL_M, STATIC_SHARE);
        for m in &mask {
            assert!(m[..20].iter().all(|&x| !x));
            assert!(m[20]);
        }
        assert!(
            moving_mask(&refs[..2], VOXEL_M, STATIC_SHARE)
                .iter()
                .flatten()
                .all(|&x| !x)
        );
    }
}
