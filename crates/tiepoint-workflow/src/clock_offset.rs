//! A clock offset between two sensors from what moves in front of both. Each sensor's moving
//! points (voxels few of its frames hit, above the road) are clustered per frame into objects;
//! the first sensor's objects are tracked frame to frame for their velocity. Under a candidate
//! offset, every object the second sensor saw is compared with the first sensor's same object
//! moved along its velocity to the second sensor's moment: the offset that makes the shapes
//! coincide wins. Needed where the captures come from different computers (host clocks say
//! nothing) and the sensors' clocks are not GPS-locked.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::Path;

use anyhow::{Context, bail};
use nalgebra::Matrix4;
use tiepoint_cloud::background::{STATIC_SHARE, VOXEL_M, moving_mask};
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{OpenOptions, PointCloud, open_path};

/// One object in one frame: its points (east, north, µs) and their mean.
struct Blob {
    points: Vec<[f64; 3]>,
    centre: [f64; 3],
}

/// Cells of the clustering grid, metres.
const CELL_M: f64 = 0.6;
const MIN_POINTS: usize = 15;
/// Points compared per object (evenly picked): enough for its shape, fast to search.
const SAMPLE: usize = 40;
/// A point further than this from the other sensor's object counts as this far.
const CAP_M: f64 = 0.5;

fn blobs_of(points: &[[f64; 3]]) -> Vec<Blob> {
    let key = |p: &[f64; 3]| {
        (
            (p[0] / CELL_M).floor() as i64,
            (p[1] / CELL_M).floor() as i64,
        )
    };
    let mut cells: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
    for (i, p) in points.iter().enumerate() {
        cells.entry(key(p)).or_default().push(i);
    }
    let mut seen: BTreeMap<(i64, i64), bool> = BTreeMap::new();
    let mut out = Vec::new();
    for &start in cells.keys() {
        if seen.contains_key(&start) {
            continue;
        }
        let mut stack = vec![start];
        seen.insert(start, true);
        let mut members = Vec::new();
        while let Some(c) = stack.pop() {
            members.extend_from_slice(&cells[&c]);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    let n = (c.0 + dx, c.1 + dy);
                    if cells.contains_key(&n) && !seen.contains_key(&n) {
                        seen.insert(n, true);
                        stack.push(n);
                    }
                }
            }
        }
        if members.len() < MIN_POINTS {
            continue;
        }
        let pts: Vec<[f64; 3]> = members.iter().map(|&i| points[i]).collect();
        let n = pts.len() as f64;
        let centre = [0, 1, 2].map(|k| pts.iter().map(|p| p[k]).sum::<f64>() / n);
        let stride = pts.len().div_ceil(SAMPLE).max(1);
        out.push(Blob {
            points: pts.into_iter().step_by(stride).collect(),
            centre,
        });
    }
    out
}

/// Per frame, the moving objects of up to `frames` frames, in the ENU frame `enu_from_lidar`.
fn objects(
    capture: &Path,
    enu_from_lidar: &Matrix4<f64>,
    frames: usize,
) -> anyhow::Result<Vec<Vec<Blob>>> {
    let mut src = open_path(capture, &OpenOptions::default(), &mut |_| {
        ControlFlow::Continue(())
    })?;
    let n = src.frame_count().min(frames);
    let clouds: Vec<PointCloud> = (0..n)
        .map(|k| src.frame(k, &DecodeOptions::default()))
        .collect::<Result<_, _>>()?;
    let refs: Vec<&PointCloud> = clouds.iter().collect();
    let masks = moving_mask(&refs, VOXEL_M, STATIC_SHARE);
    let mut out = Vec::new();
    for (c, m) in clouds.iter().zip(&masks) {
        let (Some(start), Some(dt)) = (c.meta.start_time_us, c.time_offset_us.as_ref()) else {
            bail!(
                "{}: frames without point times cannot be matched in time",
                capture.display()
            );
        };
        let mut pts = Vec::new();
        for i in (0..c.len()).filter(|&i| m[i]) {
            let l = c.position_f64(i);
            let range = l[0].hypot(l[1]);
            let p = enu_from_lidar.transform_point(&l.into());
            // Traffic: above the road, below the signal heads, away from the blind circle.
            if (3.0..60.0).contains(&range) && (0.3..3.0).contains(&p.z) {
                pts.push([p.x, p.y, start as f64 + f64::from(dt[i])]);
            }
        }
        out.push(blobs_of(&pts));
    }
    Ok(out)
}

/// Frames of each capture the motion estimate reads (from the first; fewer when the capture
/// has fewer): the CLI and the app use the same.
pub const MOTION_FRAMES: usize = 50;

/// The candidate offsets tried, ± µs (0.2 ms steps).
pub const MOTION_RANGE_US: f64 = 150_000.0;

/// How a clock offset was found.
#[derive(Clone, Debug, PartialEq)]
pub enum OffsetSource {
    /// From the traffic both sensors saw.
    Motion {
        /// Moving objects compared.
        objects: usize,
    },
    /// From the recording host's clock, and why motion was not used.
    HostClock {
        /// Why the motion estimate was not possible (a sentence fragment).
        why_not_motion: String,
    },
}

impl std::fmt::Display for OffsetSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Motion { objects } => write!(f, "from {objects} moving objects both sensors saw"),
            Self::HostClock { why_not_motion } => {
                write!(f, "from the recording host's clock ({why_not_motion})")
            }
        }
    }
}

/// B's clock minus A's, µs, and how it was found.
#[derive(Clone, Debug, PartialEq)]
pub struct OffsetEstimate {
    /// B's clock minus A's, µs.
    pub offset_us: f64,
    /// How it was found.
    pub source: OffsetSource,
}

/// B's clock minus A's: from the moving objects both sensors see when both are placed in
/// one ENU frame (`enu_from_lidar` of A and of B), else — or when that fails — from the
/// recording host's clock (one computer recorded both). The error says why neither worked.
pub fn estimate_offset(
    a: &Path,
    b: &Path,
    enu_from_lidar: Option<(Matrix4<f64>, Matrix4<f64>)>,
) -> Result<OffsetEstimate, String> {
    let motion = match enu_from_lidar {
        Some((ma, mb)) => offset_from_motion((a, &ma), (b, &mb), MOTION_FRAMES, MOTION_RANGE_US)
            .map(|(offset_us, objects)| OffsetEstimate {
                offset_us,
                source: OffsetSource::Motion { objects },
            })
            .map_err(|e| format!("{e:#}")),
        None => Err("no fit for both sensors".to_string()),
    };
    motion.or_else(|why_not_motion| {
        host_clock_offset(a, b)
            .map(|offset_us| OffsetEstimate {
                offset_us,
                source: OffsetSource::HostClock {
                    why_not_motion: why_not_motion.clone(),
                },
            })
            .map_err(|e| format!("{why_not_motion}; and the host clock says nothing: {e}"))
    })
}

/// B's clock minus A's from the motion both see, the sensors placed by their calibration
/// documents (in A's ENU frame). Returns (offset µs, objects compared).
pub fn motion_offset_from_documents(
    a: &Path,
    b: &Path,
    doc_a: &tiepoint_core::calibration::CalibrationDocument,
    doc_b: &tiepoint_core::calibration::CalibrationDocument,
) -> anyhow::Result<(f64, usize)> {
    let enu_from_ecef =
        tiepoint_core::geodesy::LocalFrame::new(doc_a.origin).enu_from_ecef_matrix();
    offset_from_motion(
        (a, &(enu_from_ecef * doc_a.ecef_from_lidar_matrix())),
        (b, &(enu_from_ecef * doc_b.ecef_from_lidar_matrix())),
        MOTION_FRAMES,
        MOTION_RANGE_US,
    )
}

/// B's clock minus A's from the host clock both captures were recorded with.
pub fn host_clock_offset(a: &Path, b: &Path) -> Result<f64, String> {
    let index = |p: &Path| match open_path(p, &OpenOptions::default(), &mut |_| {
        ControlFlow::Continue(())
    }) {
        Ok(source) => source.frame_clocks().ok_or_else(|| {
            format!(
                "{} is a point-cloud file, not a capture: it has no frame times",
                p.display()
            )
        }),
        Err(e) => Err(e.to_string()),
    };
    let (ia, ib) = (index(a)?, index(b)?);
    tiepoint_cloud::sync::clock_offset_us(&ia, &ib)
        .map(|(o, _)| o)
        .map_err(|e| e.to_string())
}

/// B's clock minus A's, µs, searched within ±`range_us`; with how many of B's objects took part.
pub fn offset_from_motion(
    a: (&Path, &Matrix4<f64>),
    b: (&Path, &Matrix4<f64>),
    frames: usize,
    range_us: f64,
) -> anyhow::Result<(f64, usize)> {
    let fa = objects(a.0, a.1, frames).with_context(|| format!("{}", a.0.display()))?;
    let fb = objects(b.0, b.1, frames).with_context(|| format!("{}", b.0.display()))?;
    // A's objects with a velocity: linked to the nearest object of the next frame.
    let mut tracked: Vec<(&Blob, [f64; 2])> = Vec::new();
    for k in 0..fa.len().saturating_sub(1) {
        for o in &fa[k] {
            let next = fa[k + 1].iter().min_by(|x, y| {
                let d = |b: &Blob| (b.centre[0] - o.centre[0]).hypot(b.centre[1] - o.centre[1]);
                d(x).total_cmp(&d(y))
            });
            if let Some(nx) = next {
                let dt = nx.centre[2] - o.centre[2];
                let d = [nx.centre[0] - o.centre[0], nx.centre[1] - o.centre[1]];
                // Moved, but not further than 25 m/s allows.
                if dt > 0.0 && d[0].hypot(d[1]) < 25e-6 * dt && d[0].hypot(d[1]) > 0.05 {
                    tracked.push((o, [d[0] / dt, d[1] / dt]));
                }
            }
        }
    }
    let bs: Vec<&Blob> = fb.iter().flatten().collect();
    if tracked.len() < 3 || bs.len() < 3 {
        bail!(
            "too little traffic both sensors see ({} tracked objects, {} seen by the second): the offset needs moving vehicles or people",
            tracked.len(),
            bs.len()
        );
    }
    // Mean capped distance of B's objects to A's, moved to B's moment under `offset`.
    let cost = |offset: f64| -> (f64, usize) {
        let (mut sum, mut n) = (0.0, 0usize);
        for o in &bs {
            let t = o.centre[2] - offset;
            let best = tracked
                .iter()
                .filter(|(a, _)| {
                    (a.centre[2] - t).abs() < 120_000.0
                        && (a.centre[0] - o.centre[0]).hypot(a.centre[1] - o.centre[1]) < 5.0
                })
                .map(|(a, v)| {
                    let s = t - a.centre[2];
                    let moved: Vec<[f64; 2]> = a
                        .points
                        .iter()
                        .map(|p| [p[0] + v[0] * s, p[1] + v[1] * s])
                        .collect();
                    o.points
                        .iter()
                        .map(|p| {
                            moved
                                .iter()
                                .map(|q| (q[0] - p[0]).hypot(q[1] - p[1]))
                                .fold(CAP_M, f64::min)
                        })
                        .sum::<f64>()
                        / o.points.len() as f64
                })
                .fold(f64::INFINITY, f64::min);
            if best.is_finite() {
                sum += best;
                n += 1;
            }
        }
        (
            if n == 0 {
                f64::INFINITY
            } else {
                sum / n as f64
            },
            n,
        )
    };
    let search = |lo: f64, hi: f64, step: f64| {
        let mut best = (lo, f64::INFINITY, 0);
        let mut o = lo;
        while o <= hi {
            let (c, n) = cost(o);
            if c < best.1 {
                best = (o, c, n);
            }
            o += step;
        }
        best
    };
    let coarse = search(-range_us, range_us, 2_000.0);
    let fine = search(coarse.0 - 2_000.0, coarse.0 + 2_000.0, 200.0);
    if fine.2 == 0 {
        bail!(
            "the two sensors' moving objects never meet: do they see the same traffic, and are both calibrations right?"
        );
    }
    Ok((fine.0, fine.2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sample_sites_planted_clock_offset_comes_back_from_its_traffic() {
        let site = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sample_data/site");
        let truth: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(site.join("truth.json")).unwrap())
                .unwrap();
        let m = |k: usize| {
            let v: Vec<Vec<f64>> =
                serde_json::from_value(truth["sensors"][k]["enu_from_lidar"].clone()).unwrap();
            Matrix4::from_fn(|r, c| v[r][c])
        };
        let planted = truth["sensors"][1]["clock_offset_us"].as_f64().unwrap();
        let t = std::time::Instant::now();
        let (offset, n) = offset_from_motion(
            (&site.join("ne.pcap"), &m(0)),
            (&site.join("sw.pcap"), &m(1)),
            22,
            150_000.0,
        )
        .unwrap();
        eprintln!(
            "offset from moving objects: {:.2} ms (planted {:.2} ms) from {n} objects, {:.1} s",
            offset / 1e3,
            planted / 1e3,
            t.elapsed().as_secs_f64()
        );
        assert!(
            (offset - planted).abs() < 2_000.0,
            "{offset} µs against {planted} µs"
        );
        // The other way round, the other sign.
        let (back, _) = offset_from_motion(
            (&site.join("sw.pcap"), &m(1)),
            (&site.join("ne.pcap"), &m(0)),
            22,
            150_000.0,
        )
        .unwrap();
        assert!(
            (back + planted).abs() < 2_000.0,
            "{back} µs against {}",
            -planted
        );
    }
}
