//! Registration of one sensor's cloud onto another's: a KD-tree, normals by local PCA, and
//! iterative point-to-plane ICP with a robust (Huber) kernel and a convergence report.

use nalgebra::{Matrix3, Matrix6, Rotation3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// A static 3-D KD-tree over points (indices into the caller's slice).
pub struct KdTree<'a> {
    points: &'a [Vector3<f64>],
    nodes: Vec<usize>,
}

impl<'a> KdTree<'a> {
    /// Builds the tree over `points` (O(n log n)); the points are borrowed, not copied.
    pub fn new(points: &'a [Vector3<f64>]) -> Self {
        let mut nodes: Vec<usize> = (0..points.len()).collect();
        fn build(points: &[Vector3<f64>], idx: &mut [usize], depth: usize) {
            if idx.len() <= 1 {
                return;
            }
            let axis = depth % 3;
            let mid = idx.len() / 2;
            idx.select_nth_unstable_by(mid, |&a, &b| points[a][axis].total_cmp(&points[b][axis]));
            let (left, right) = idx.split_at_mut(mid);
            build(points, left, depth + 1);
            build(points, &mut right[1..], depth + 1);
        }
        build(points, &mut nodes, 0);
        Self { points, nodes }
    }

    /// The nearest point within `max_dist`: (index, distance²).
    pub fn nearest(&self, q: &Vector3<f64>, max_dist: f64) -> Option<(usize, f64)> {
        let mut best = (usize::MAX, max_dist * max_dist);
        self.search(
            q,
            0,
            self.nodes.len(),
            0,
            &mut |i, d2, best_d2: &mut f64| {
                let _ = i;
                *best_d2 = d2;
            },
            &mut best,
        );
        (best.0 != usize::MAX).then_some(best)
    }

    fn search(
        &self,
        q: &Vector3<f64>,
        lo: usize,
        hi: usize,
        depth: usize,
        f: &mut dyn FnMut(usize, f64, &mut f64),
        best: &mut (usize, f64),
    ) {
        if lo >= hi {
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let i = self.nodes[mid];
        let p = &self.points[i];
        let d2 = (p - q).norm_squared();
        if d2 < best.1 {
            best.0 = i;
            f(i, d2, &mut best.1);
        }
        let axis = depth % 3;
        let diff = q[axis] - p[axis];
        let (near, far) = if diff < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(q, near.0, near.1, depth + 1, f, best);
        if diff * diff < best.1 {
            self.search(q, far.0, far.1, depth + 1, f, best);
        }
    }

    /// The `k` nearest points within `max_dist` (unsorted).
    pub fn k_nearest(&self, q: &Vector3<f64>, k: usize, max_dist: f64) -> Vec<usize> {
        let mut found: Vec<(f64, usize)> = Vec::with_capacity(k + 1);
        self.knn(
            q,
            0,
            self.nodes.len(),
            0,
            k,
            max_dist * max_dist,
            &mut found,
        );
        found.into_iter().map(|(_, i)| i).collect()
    }

    #[allow(clippy::too_many_arguments)]
    fn knn(
        &self,
        q: &Vector3<f64>,
        lo: usize,
        hi: usize,
        depth: usize,
        k: usize,
        max_d2: f64,
        found: &mut Vec<(f64, usize)>,
    ) {
        if lo >= hi {
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let i = self.nodes[mid];
        let p = &self.points[i];
        let d2 = (p - q).norm_squared();
        let worst = |f: &Vec<(f64, usize)>| {
            if f.len() < k {
                max_d2
            } else {
                f.iter().map(|x| x.0).fold(0.0, f64::max)
            }
        };
        if d2 < worst(found) {
            found.push((d2, i));
            if found.len() > k {
                let (w, _) = found
                    .iter()
                    .enumerate()
                    .max_by(|a, b| a.1.0.total_cmp(&b.1.0))
                    .unwrap_or((0, &(0.0, 0)));
                found.swap_remove(w);
            }
        }
        let axis = depth % 3;
        let diff = q[axis] - p[axis];
        let (near, far) = if diff < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.knn(q, near.0, near.1, depth + 1, k, max_d2, found);
        if diff * diff < worst(found) {
            self.knn(q, far.0, far.1, depth + 1, k, max_d2, found);
        }
    }
}

/// Unit normals by PCA of each point's `k` nearest neighbours (within `radius`); `None`
/// where too few neighbours or no clear plane.
pub fn normals(
    points: &[Vector3<f64>],
    tree: &KdTree<'_>,
    k: usize,
    radius: f64,
) -> Vec<Option<Vector3<f64>>> {
    points
        .iter()
        .map(|p| {
            let nb = tree.k_nearest(p, k, radius);
            if nb.len() < 5 {
                return None;
            }
            let c = nb.iter().map(|&i| points[i]).sum::<Vector3<f64>>() / nb.len() as f64;
            let mut cov = Matrix3::zeros();
            for &i in &nb {
                let d = points[i] - c;
                cov += d * d.transpose();
            }
            // Bounded: a NaN that slipped into a cloud must not spin the eigen solver.
            let e = cov.try_symmetric_eigen(f64::EPSILON, crate::fit::MAX_SOLVER_ITERATIONS)?;
            let (mut lo, mut mid) = (0, 1);
            for j in 0..3 {
                if e.eigenvalues[j] < e.eigenvalues[lo] {
                    lo = j;
                }
            }
            for j in 0..3 {
                if j != lo && (mid == lo || e.eigenvalues[j] < e.eigenvalues[mid]) {
                    mid = j;
                }
            }
            // A plane: the smallest spread well below the middle one.
            (e.eigenvalues[lo] < 0.2 * e.eigenvalues[mid])
                .then(|| e.eigenvectors.column(lo).into_owned().normalize())
        })
        .collect()
}

/// Tuning of [`point_to_plane`]; the defaults suit two roadside sensors calibrated to within ~1 m.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct IcpOptions {
    /// Correspondences farther than this are ignored at the start, metres.
    pub max_distance_m: f64,
    /// … and at the end (the gate shrinks geometrically).
    pub final_distance_m: f64,
    /// Huber threshold, metres.
    pub huber_m: f64,
    /// Gauss-Newton iterations at most.
    pub max_iterations: usize,
}

impl Default for IcpOptions {
    fn default() -> Self {
        Self {
            max_distance_m: 1.0,
            final_distance_m: 0.25,
            huber_m: 0.05,
            max_iterations: 60,
        }
    }
}

/// What [`point_to_plane`] found and how well it converged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IcpReport {
    /// The correction: p_target ≈ rotation·p_source + translation (ENU).
    pub rotation: [[f64; 3]; 3],
    /// The correction's translation, ENU m.
    pub translation_m: [f64; 3],
    /// The correction's rotation angle, degrees.
    pub rotation_deg: f64,
    /// RMS point-to-plane distance before the correction (final gate), m.
    pub rms_before_m: f64,
    /// RMS point-to-plane distance after the correction (final gate), m.
    pub rms_after_m: f64,
    /// Share of the source points with a target neighbour within the final gate, 0–1.
    pub inlier_fraction: f64,
    /// Iterations run.
    pub iterations: usize,
    /// The step became negligible with the gate at its final size.
    pub converged: bool,
}

/// Why [`point_to_plane`] refused to return a correction.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IcpError {
    /// Too few source points near the target: (per cent overlapping, gate in m).
    #[error(
        "the clouds do not overlap: only {0:.1} % of the source points have a target neighbour within {1} m; check that both calibrations are roughly right and that the sensors see a common area"
    )]
    NoOverlap(f64, f64),
    /// The correction is too large to be a refinement: (translation in m, rotation in degrees).
    #[error(
        "ICP diverged: it would move the sensor by {0:.2} m and turn it by {1:.2}°, more than a refinement should; the calibration is kept"
    )]
    Diverged(f64, f64),
}

/// Point-to-plane ICP of `source` onto `target` (with the target's normals), Gauss-Newton on
/// the Huber-weighted plane distances, the correspondence gate shrinking from
/// `max_distance_m` to `final_distance_m`.
pub fn point_to_plane(
    source: &[Vector3<f64>],
    target: &[Vector3<f64>],
    target_normals: &[Option<Vector3<f64>>],
    tree: &KdTree<'_>,
    o: &IcpOptions,
) -> Result<IcpReport, IcpError> {
    let mut rot = Matrix3::identity();
    let mut t = Vector3::zeros();
    // Correspondences on every core: (moved source point, target normal, plane distance).
    let residuals = |rot: &Matrix3<f64>,
                     t: &Vector3<f64>,
                     gate: f64|
     -> Vec<(Vector3<f64>, Vector3<f64>, f64)> {
        let threads = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .clamp(1, 8);
        let chunk = source.len().div_ceil(threads).max(1024);
        std::thread::scope(|sc| {
            let handles: Vec<_> = source
                .chunks(chunk)
                .map(|part| {
                    sc.spawn(move || {
                        part.iter()
                            .filter_map(|s| {
                                let p = rot * s + t;
                                let (j, _) = tree.nearest(&p, gate)?;
                                let n = target_normals[j]?;
                                Some((p, n, n.dot(&(p - target[j]))))
                            })
                            .collect::<Vec<_>>()
                    })
                })
                .collect();
            handles
                .into_iter()
                .flat_map(|h| h.join().unwrap_or_default())
                .collect()
        })
    };
    let rms = |r: &[(Vector3<f64>, Vector3<f64>, f64)]| {
        (r.iter().map(|x| x.2 * x.2).sum::<f64>() / r.len().max(1) as f64).sqrt()
    };
    let first = residuals(&rot, &t, o.final_distance_m);
    let rms_before = rms(&first);
    let mut converged = false;
    let mut iterations = 0;
    for it in 0..o.max_iterations {
        iterations = it + 1;
        let frac = (it as f64 / (o.max_iterations as f64 * 0.5)).min(1.0);
        let gate = o.max_distance_m * (o.final_distance_m / o.max_distance_m).powf(frac);
        let r = residuals(&rot, &t, gate);
        if r.len() < 10 {
            break;
        }
        let (mut h, mut g) = (Matrix6::zeros(), Vector6::zeros());
        for (p, n, d) in &r {
            let w = if d.abs() <= o.huber_m {
                1.0
            } else {
                o.huber_m / d.abs()
            };
            let c = p.cross(n);
            let j = Vector6::new(c.x, c.y, c.z, n.x, n.y, n.z);
            h += w * j * j.transpose();
            g += w * j * *d;
        }
        let Some(step) = h.try_inverse().map(|hi| -(hi * g)) else {
            break;
        };
        let dr = Rotation3::new(Vector3::new(step[0], step[1], step[2])).into_inner();
        rot = dr * rot;
        t = dr * t + Vector3::new(step[3], step[4], step[5]);
        if step.norm() < 1e-7 && frac >= 1.0 {
            converged = true;
            break;
        }
    }
    let last = residuals(&rot, &t, o.final_distance_m);
    let inlier_fraction = last.len() as f64 / source.len().max(1) as f64;
    if inlier_fraction < 0.05 {
        return Err(IcpError::NoOverlap(
            100.0 * inlier_fraction,
            o.final_distance_m,
        ));
    }
    let angle = Rotation3::from_matrix_unchecked(rot).angle().to_degrees();
    if t.norm() > 3.0 || angle > 5.0 {
        return Err(IcpError::Diverged(t.norm(), angle));
    }
    Ok(IcpReport {
        rotation: std::array::from_fn(|r| std::array::from_fn(|c| rot[(r, c)])),
        translation_m: t.into(),
        rotation_deg: angle,
        rms_before_m: rms_before,
        rms_after_m: rms(&last),
        inlier_fraction,
        iterations,
        converged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kd_tree_matches_brute_force() {
        let pts: Vec<Vector3<f64>> = (0..2000)
            .map(|i| {
                let f = f64::from(i);
                Vector3::new(
                    (f * 0.618).fract() * 50.0,
                    (f * 0.414).fract() * 50.0,
                    (f * 0.732).fract() * 5.0,
                )
            })
            .collect();
        let tree = KdTree::new(&pts);
        for k in 0..100 {
            let q = Vector3::new(f64::from(k) * 0.5, 25.0 - f64::from(k) * 0.2, 2.0);
            let brute = pts
                .iter()
                .enumerate()
                .map(|(i, p)| (i, (p - q).norm_squared()))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            let (i, d2) = tree.nearest(&q, 100.0).unwrap();
            assert!((d2 - brute.1).abs() < 1e-12, "{i} vs {}", brute.0);
            let mut knn = tree.k_nearest(&q, 8, 100.0);
            let mut bk: Vec<usize> = {
                let mut v: Vec<(usize, f64)> = pts
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (i, (p - q).norm_squared()))
                    .collect();
                v.sort_by(|a, b| a.1.total_cmp(&b.1));
                v[..8].iter().map(|x| x.0).collect()
            };
            knn.sort_unstable();
            bk.sort_unstable();
            assert_eq!(knn, bk);
        }
    }
}

/// The result of [`key_point_alignment`]: p_target ≈ rotation·p_source + translation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeyPointAlignment {
    /// p_target ≈ rotation·p_source.
    pub rotation: Matrix3<f64>,
    /// … + translation, ENU m.
    pub translation: Vector3<f64>,
    /// Key points matched.
    pub matched: usize,
    /// RMS distance of the matched key points before, m.
    pub rms_before_m: f64,
    /// RMS distance of the matched key points after, m.
    pub rms_after_m: f64,
}

/// The dissertation's simplified ICP (§3.5), without iteration: key points on fixed objects
/// (poles, corners) of the target set, each matched to its nearest key point of the source
/// set (both in the same ENU frame, within `max_distance_m`), then one rigid (Kabsch) fit
/// p_target ≈ R·p_source + t. Returns the correction and the matched pairs' RMS before and after.
pub fn key_point_alignment(
    target: &[Vector3<f64>],
    source: &[Vector3<f64>],
    max_distance_m: f64,
) -> Result<KeyPointAlignment, String> {
    use crate::fit::{Model, Observation, SolveOptions, solve};
    let tree = KdTree::new(source);
    let matched: Vec<(Vector3<f64>, Vector3<f64>)> = target
        .iter()
        .filter_map(|t| {
            tree.nearest(t, max_distance_m)
                .map(|(j, _)| (*t, source[j]))
        })
        .collect();
    if matched.len() < 3 {
        return Err(format!(
            "only {} target key points have a source key point within {max_distance_m} m; at least 3 are needed",
            matched.len()
        ));
    }
    let obs: Vec<Observation> = matched
        .iter()
        .map(|(t, s)| Observation {
            point_in_lidar: *s,
            point_in_enu: *t,
            has_height: true,
            weight_h: 1.0,
            weight_v: 1.0,
        })
        .collect();
    let fit = solve(Model::Rigid, &obs, &SolveOptions::default()).map_err(|e| e.to_string())?;
    let r: Matrix3<f64> = fit.enu_from_lidar.fixed_view::<3, 3>(0, 0).into();
    let t: Vector3<f64> = fit.enu_from_lidar.fixed_view::<3, 1>(0, 3).into();
    let rms = |f: &dyn Fn(&Vector3<f64>) -> Vector3<f64>| {
        (matched
            .iter()
            .map(|(a, b)| (f(b) - a).norm_squared())
            .sum::<f64>()
            / matched.len() as f64)
            .sqrt()
    };
    Ok(KeyPointAlignment {
        rotation: r,
        translation: t,
        matched: matched.len(),
        rms_before_m: rms(&|s| *s),
        rms_after_m: rms(&|s| r * s + t),
    })
}

#[cfg(test)]
mod key_point_tests {
    use super::*;

    #[test]
    fn key_points_recover_a_small_offset() {
        let target: Vec<Vector3<f64>> = (0..12)
            .map(|i| {
                let a = f64::from(i) * 0.52;
                Vector3::new(30.0 * a.cos(), 25.0 * a.sin(), f64::from(i % 3))
            })
            .collect();
        let rot = Rotation3::from_euler_angles(0.0, 0.0, 0.4f64.to_radians());
        let (r0, t0) = (rot.into_inner(), Vector3::new(0.3, -0.2, 0.05));
        // The source is the target seen through the inverse error, plus a stray point.
        let mut source: Vec<Vector3<f64>> =
            target.iter().map(|p| r0.transpose() * (p - t0)).collect();
        source.push(Vector3::new(100.0, 100.0, 0.0));
        let a = key_point_alignment(&target, &source, 1.0).unwrap();
        assert_eq!(a.matched, 12);
        assert!((a.rotation - r0).abs().max() < 1e-9 && (a.translation - t0).norm() < 1e-9);
        assert!(a.rms_before_m > 0.2 && a.rms_after_m < 1e-9);
        assert!(key_point_alignment(&target[..2], &source, 1.0).is_err());
    }
}
