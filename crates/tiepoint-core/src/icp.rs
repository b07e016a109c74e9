//! Registration of one sensor's cloud onto another's: a KD-tree, normals by local PCA, and
//! iterative point-to-plane ICP with a robust (Huber) kernel and a convergence report.

use nalgebra::{Matrix3, Matrix6, Rotation3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// A static 3-D KD-tree over points (indices into the caller's slice).
///
/// Flat and cache-friendly: the points are copied in tree order (an implicit balanced tree,
/// the median of each range at its middle), ranges of up to `LEAF` points are scanned
/// without further splitting, and the searches walk it with a small stack instead of
/// recursing through the caller's slice.
pub struct KdTree<'a> {
    points: &'a [Vector3<f64>],
    /// Positions in tree order, and the split axis where the position is a range's median.
    xyz: Vec<[f64; 4]>,
    /// The caller's index of each position in tree order.
    index: Vec<u32>,
}

/// Ranges this short are leaves, scanned point by point.
const LEAF: usize = 8;

/// A range of the tree's arrays to visit: the query's offset from its cell along each axis
/// (0 inside), and their squares' sum, below which none of its points can lie.
#[derive(Clone, Copy)]
struct Visit {
    lo: u32,
    hi: u32,
    off: [f64; 3],
    bound: f64,
}

impl<'a> KdTree<'a> {
    /// Builds the tree over `points` (O(n log n)); at most 2³² − 1 of them (any beyond are
    /// left out: 100 GB of points, more than a machine holds).
    pub fn new(points: &'a [Vector3<f64>]) -> Self {
        let mut order: Vec<u32> = (0..points.len().min(u32::MAX as usize) as u32).collect();
        let mut axes = vec![0u8; order.len()];
        // Each range splits across its widest extent: on a street most points lie on the
        // ground within a few cm of one height, and a split across that height would send
        // every search down both sides.
        fn build(points: &[Vector3<f64>], idx: &mut [u32], axes: &mut [u8]) {
            if idx.len() <= LEAF {
                return;
            }
            let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
            for &i in idx.iter() {
                let p = &points[i as usize];
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
            let axis = (0..3)
                .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
                .unwrap_or(0);
            let mid = idx.len() / 2;
            idx.select_nth_unstable_by(mid, |&a, &b| {
                points[a as usize][axis].total_cmp(&points[b as usize][axis])
            });
            axes[mid] = axis as u8;
            let (left, right) = idx.split_at_mut(mid);
            let (axes_left, axes_right) = axes.split_at_mut(mid);
            build(points, left, axes_left);
            build(points, &mut right[1..], &mut axes_right[1..]);
        }
        build(points, &mut order, &mut axes);
        let xyz = order
            .iter()
            .zip(&axes)
            .map(|(&i, &axis)| {
                let p = &points[i as usize];
                [p.x, p.y, p.z, f64::from(axis)]
            })
            .collect();
        Self {
            points,
            xyz,
            index: order,
        }
    }

    /// The points the tree was built over.
    pub fn points(&self) -> &'a [Vector3<f64>] {
        self.points
    }

    fn d2(&self, k: usize, q: &[f64; 3]) -> f64 {
        let p = &self.xyz[k];
        let (dx, dy, dz) = (p[0] - q[0], p[1] - q[1], p[2] - q[2]);
        dx * dx + dy * dy + dz * dz
    }

    /// Walks the tree nearest-first, calling `visit(k, d2)` for every point that may lie
    /// within `limit()` (squared), which the visitor may shrink as it goes.
    fn walk(&self, q: &[f64; 3], limit: &mut f64, visit: &mut impl FnMut(usize, f64, &mut f64)) {
        let mut stack: [Visit; 64] = [Visit {
            lo: 0,
            hi: 0,
            off: [0.0; 3],
            bound: 0.0,
        }; 64];
        let mut top = 1;
        stack[0] = Visit {
            lo: 0,
            hi: self.xyz.len() as u32,
            off: [0.0; 3],
            bound: 0.0,
        };
        while top > 0 {
            top -= 1;
            let v = stack[top];
            if v.bound >= *limit {
                continue;
            }
            let (lo, hi) = (v.lo as usize, v.hi as usize);
            if hi - lo <= LEAF {
                for k in lo..hi {
                    let d2 = self.d2(k, q);
                    if d2 < *limit {
                        visit(k, d2, limit);
                    }
                }
                continue;
            }
            let mid = lo + (hi - lo) / 2;
            let d2 = self.d2(mid, q);
            if d2 < *limit {
                visit(mid, d2, limit);
            }
            let axis = self.xyz[mid][3] as usize;
            let diff = q[axis] - self.xyz[mid][axis];
            let (near, far) = if diff < 0.0 {
                ((lo, mid), (mid + 1, hi))
            } else {
                ((mid + 1, hi), (lo, mid))
            };
            // Far side first on the stack, so the near side is searched first.
            if far.0 < far.1 {
                // Across the split the offset along its axis is at least the query's distance
                // to the split (nanoflann's incremental distance).
                let mut off = v.off;
                off[axis] = diff;
                stack[top] = Visit {
                    lo: far.0 as u32,
                    hi: far.1 as u32,
                    off,
                    bound: v.bound - v.off[axis] * v.off[axis] + diff * diff,
                };
                top += 1;
            }
            if near.0 < near.1 {
                stack[top] = Visit {
                    lo: near.0 as u32,
                    hi: near.1 as u32,
                    off: v.off,
                    bound: v.bound,
                };
                top += 1;
            }
        }
    }

    /// The nearest point within `max_dist`: (index, distance²).
    pub fn nearest(&self, q: &Vector3<f64>, max_dist: f64) -> Option<(usize, f64)> {
        self.nearest_within(q, max_dist * max_dist)
    }

    /// The nearest point with distance² below `limit`: (index, distance²).
    fn nearest_within(&self, q: &Vector3<f64>, limit: f64) -> Option<(usize, f64)> {
        let q = [q.x, q.y, q.z];
        let mut best = (usize::MAX, limit);
        let mut limit = limit;
        self.walk(&q, &mut limit, &mut |k, d2, limit| {
            best = (k, d2);
            *limit = d2;
        });
        (best.0 != usize::MAX).then(|| (self.index[best.0] as usize, best.1))
    }

    /// The nearest point with distance² below `limit` (index, distance²), and the
    /// distance² of the second nearest (`limit` when there is none below it).
    fn nearest_two_within(&self, q: &Vector3<f64>, limit: f64) -> (Option<(usize, f64)>, f64) {
        let q = [q.x, q.y, q.z];
        let (mut first, mut second) = ((usize::MAX, limit), limit);
        let mut bound = limit;
        self.walk(&q, &mut bound, &mut |k, d2, bound| {
            if d2 < first.1 {
                second = first.1;
                first = (k, d2);
            } else {
                second = d2;
            }
            *bound = second;
        });
        (
            (first.0 != usize::MAX).then(|| (self.index[first.0] as usize, first.1)),
            second,
        )
    }

    /// The `k` nearest points within `max_dist` (nearest first).
    pub fn k_nearest(&self, q: &Vector3<f64>, k: usize, max_dist: f64) -> Vec<usize> {
        if k == 0 {
            return Vec::new();
        }
        let qa = [q.x, q.y, q.z];
        let mut limit = max_dist * max_dist;
        // Up to 16 on the stack (normals ask for 12), sorted by insertion: the worst last.
        let mut small = [(0.0f64, 0u32); 16];
        let mut heap: Vec<(f64, u32)> = Vec::new();
        let mut len = 0usize;
        let found: &mut [(f64, u32)] = if k <= small.len() {
            &mut small[..k]
        } else {
            heap.resize(k, (0.0, 0));
            &mut heap[..]
        };
        self.walk(&qa, &mut limit, &mut |i, d2, limit| {
            let mut at = len.min(k - 1);
            if len < k {
                len += 1;
            }
            // Shift the worse ones up by one (the last falls off when full).
            while at > 0 && found[at - 1].0 > d2 {
                found[at] = found[at - 1];
                at -= 1;
            }
            found[at] = (d2, self.index[i]);
            if len == k {
                *limit = found[k - 1].0;
            }
        });
        found[..len].iter().map(|&(_, i)| i as usize).collect()
    }
}

/// The target's normals for [`point_to_plane`]: computed beforehand, or on demand, each
/// the first time a source point pairs with it (ICP pairs with a part of the target only:
/// the overlap, and of that the points nearest the source's).
pub struct TargetNormals<'t, 'a> {
    tree: &'t KdTree<'a>,
    k: usize,
    radius: f64,
    given: Option<&'t [Option<Vector3<f64>>]>,
    lazy: Vec<std::sync::OnceLock<Option<Vector3<f64>>>>,
}

impl<'t, 'a> TargetNormals<'t, 'a> {
    /// Normals already computed for the tree's points (as [`normals`] gives them).
    pub fn given(tree: &'t KdTree<'a>, normals: &'t [Option<Vector3<f64>>]) -> Self {
        Self {
            tree,
            k: 0,
            radius: 0.0,
            given: Some(normals),
            lazy: Vec::new(),
        }
    }

    /// Normals of the tree's points from their `k` nearest within `radius`, when asked.
    pub fn on_demand(tree: &'t KdTree<'a>, k: usize, radius: f64) -> Self {
        Self {
            tree,
            k,
            radius,
            given: None,
            lazy: (0..tree.points.len())
                .map(|_| std::sync::OnceLock::new())
                .collect(),
        }
    }

    /// The normal of target point `j`, if it has one.
    pub fn get(&self, j: usize) -> Option<Vector3<f64>> {
        match self.given {
            Some(n) => n.get(j).copied().flatten(),
            None => *self
                .lazy
                .get(j)?
                .get_or_init(|| normal_at(self.tree, &self.tree.points[j], self.k, self.radius)),
        }
    }

    /// How many normals were computed on demand (all of them when given).
    pub fn computed(&self) -> usize {
        match self.given {
            Some(n) => n.len(),
            None => self.lazy.iter().filter(|c| c.get().is_some()).count(),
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
    use rayon::prelude::*;
    let mut out = vec![None; points.len()];
    if std::ptr::eq(tree.points, points) {
        // The tree's own points, taken in its (spatial) order, which keeps its branches in
        // cache from one search to the next.
        let found: Vec<Option<Vector3<f64>>> = tree
            .index
            .par_iter()
            .with_min_len(4096)
            .map(|&i| normal_at(tree, &points[i as usize], k, radius))
            .collect();
        for (&i, n) in tree.index.iter().zip(found) {
            out[i as usize] = n;
        }
    } else {
        out = points
            .par_iter()
            .with_min_len(4096)
            .map(|p| normal_at(tree, p, k, radius))
            .collect();
    }
    out
}

/// The unit normal at `p` from its `k` nearest neighbours among the tree's points, or None.
fn normal_at(tree: &KdTree<'_>, p: &Vector3<f64>, k: usize, radius: f64) -> Option<Vector3<f64>> {
    let points = tree.points;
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
    plane_normal(&cov)
}

/// The unit normal of a plane from the covariance of its points: the eigenvector of the
/// smallest eigenvalue, when that is well below the middle one (a plane, not a line or a
/// blob); None otherwise. Closed form (the eigenvalues from the characteristic cubic, the
/// vector from a cross product of two rows of A − λI), an iterative solver only where two
/// eigenvalues meet.
fn plane_normal(a: &Matrix3<f64>) -> Option<Vector3<f64>> {
    if !a.iter().all(|v| v.is_finite()) {
        return None;
    }
    let p1 = a[(0, 1)].powi(2) + a[(0, 2)].powi(2) + a[(1, 2)].powi(2);
    let q = a.trace() / 3.0;
    let p2 = (a[(0, 0)] - q).powi(2) + (a[(1, 1)] - q).powi(2) + (a[(2, 2)] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p.is_nan() || p <= 1e-300 {
        return None; // all three equal: no plane
    }
    let b = (a - Matrix3::identity() * q) / p;
    let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let largest = q + 2.0 * p * phi.cos();
    let smallest = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let middle = 3.0 * q - largest - smallest;
    if !matches!(
        smallest.partial_cmp(&(0.2 * middle)),
        Some(std::cmp::Ordering::Less)
    ) {
        return None;
    }
    let m = a - Matrix3::identity() * smallest;
    let (r0, r1, r2) = (
        m.row(0).transpose(),
        m.row(1).transpose(),
        m.row(2).transpose(),
    );
    let candidates = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
    let best = candidates
        .iter()
        .max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))?;
    let scale = m.norm_squared();
    if best.norm_squared() > 1e-12 * scale * scale {
        return Some(best.normalize());
    }
    // The middle and smallest eigenvalues nearly meet (ruled out above) or the rows are
    // degenerate: the iterative solver, bounded (a NaN must not spin it).
    let e = a.try_symmetric_eigen(f64::EPSILON, crate::fit::MAX_SOLVER_ITERATIONS)?;
    let lo = (0..3).min_by(|&i, &j| e.eigenvalues[i].total_cmp(&e.eigenvalues[j]))?;
    Some(e.eigenvectors.column(lo).into_owned().normalize())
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
    /// RMS point-to-plane distance before the correction (final gate), m; from every 4th
    /// source point when there are 20,000 or more.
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

/// Each iteration the correspondence gate shrinks by this factor until it reaches the final
/// gate (1 m → 0.25 m in 4 iterations), where ICP runs on to convergence.
const GATE_SHRINK: f64 = 0.7;

/// The Gauss-Newton sums of one pass over the correspondences.
#[derive(Clone, Copy)]
struct Sums {
    h: Matrix6<f64>,
    g: Vector6<f64>,
    /// Sum of the squared plane distances, m², and how many correspondences.
    ss: f64,
    n: usize,
}

impl Sums {
    fn zero() -> Self {
        Self {
            h: Matrix6::zeros(),
            g: Vector6::zeros(),
            ss: 0.0,
            n: 0,
        }
    }

    fn add(mut self, o: Self) -> Self {
        self.h += o.h;
        self.g += o.g;
        self.ss += o.ss;
        self.n += o.n;
        self
    }

    fn rms(&self) -> f64 {
        (self.ss / self.n.max(1) as f64).sqrt()
    }
}

/// Point-to-plane ICP of `source` onto `target` (with the target's normals), Gauss-Newton on
/// the Huber-weighted plane distances, the correspondence gate shrinking from
/// `max_distance_m` to `final_distance_m`.
pub fn point_to_plane(
    source: &[Vector3<f64>],
    target: &[Vector3<f64>],
    target_normals: &TargetNormals<'_, '_>,
    tree: &KdTree<'_>,
    o: &IcpOptions,
) -> Result<IcpReport, IcpError> {
    use rayon::prelude::*;
    let mut rot = Matrix3::identity();
    let mut t = Vector3::zeros();
    // The source in a spatial order (its own tree's): consecutive searches walk the same
    // branches of the target's tree, which then stay in cache.
    let order = KdTree::new(source).index;
    // Each source point's last target neighbour, where the point was then, and half the gap
    // to the second nearest: until the point has moved that far, no other target point can
    // have come nearer, and the search is skipped (the same answer, without the search).
    // ICP's last iterations move the points by far less than the spacing of the target.
    #[derive(Clone, Copy)]
    struct Last {
        at: [f64; 3],
        index: u32,
        margin: f64,
    }
    let mut previous: Vec<Last> = vec![
        Last {
            at: [f64::NAN; 3],
            index: u32::MAX,
            margin: 0.0,
        };
        source.len()
    ];
    // `stride`: every so many source points only (a uniform subsample, the order being
    // spatial), for the coarse first steps while the gate shrinks.
    let pass = |rot: &Matrix3<f64>,
                t: &Vector3<f64>,
                gate: f64,
                stride: usize,
                previous: &mut [Last]|
     -> Sums {
        const CHUNK: usize = 4096;
        previous
            .par_chunks_mut(CHUNK)
            .zip(order.par_chunks(CHUNK))
            .map(|(prev, which)| {
                let mut sums = Sums::zero();
                let each = prev.iter_mut().zip(which).step_by(stride);
                for (last, &i) in each {
                    let p = rot * source[i as usize] + t;
                    let moved = (p - Vector3::from(last.at)).norm();
                    let j = if last.index != u32::MAX && moved < last.margin {
                        last.index as usize
                    } else {
                        let (found, second) = tree.nearest_two_within(&p, gate * gate);
                        let Some((j, d2)) = found else {
                            last.index = u32::MAX;
                            continue;
                        };
                        *last = Last {
                            at: p.into(),
                            index: j as u32,
                            margin: (second.sqrt() - d2.sqrt()) / 2.0,
                        };
                        j
                    };
                    if (p - target[j]).norm_squared() >= gate * gate {
                        continue;
                    }
                    let Some(n) = target_normals.get(j) else {
                        continue;
                    };
                    let d = n.dot(&(p - target[j]));
                    let w = if d.abs() <= o.huber_m {
                        1.0
                    } else {
                        o.huber_m / d.abs()
                    };
                    let c = p.cross(&n);
                    let jac = Vector6::new(c.x, c.y, c.z, n.x, n.y, n.z);
                    sums.h += w * jac * jac.transpose();
                    sums.g += w * jac * d;
                    sums.ss += d * d;
                    sums.n += 1;
                }
                sums
            })
            // In chunk order, so a run adds the same numbers in the same order whatever the
            // threads did: the same correction to the last bit, run after run.
            .collect::<Vec<Sums>>()
            .into_iter()
            .fold(Sums::zero(), Sums::add)
    };
    // A quarter of a large source is plenty to steer the coarse steps (and to tell the RMS
    // before, within a per cent); the steps at the final gate, and convergence, use all.
    let coarse = if source.len() >= 20_000 { 4 } else { 1 };
    let rms_before = pass(&rot, &t, o.final_distance_m, coarse, &mut previous).rms();
    let mut converged = false;
    let mut iterations = 0;
    let mut gate = o.max_distance_m.max(o.final_distance_m);
    for it in 0..o.max_iterations {
        iterations = it + 1;
        let stride = if gate > o.final_distance_m { coarse } else { 1 };
        let sums = pass(&rot, &t, gate, stride, &mut previous);
        if sums.n < 10 {
            break;
        }
        let Some(step) = sums.h.try_inverse().map(|hi| -(hi * sums.g)) else {
            break;
        };
        let dr = Rotation3::new(Vector3::new(step[0], step[1], step[2])).into_inner();
        rot = dr * rot;
        t = dr * t + Vector3::new(step[3], step[4], step[5]);
        if step.norm() < 1e-7 && gate <= o.final_distance_m {
            converged = true;
            break;
        }
        gate = (gate * GATE_SHRINK).max(o.final_distance_m);
    }
    let last = pass(&rot, &t, o.final_distance_m, 1, &mut previous);
    let inlier_fraction = last.n as f64 / source.len().max(1) as f64;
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
        rms_after_m: last.rms(),
        inlier_fraction,
        iterations,
        converged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_plane_normal_matches_the_iterative_solver() {
        let mut s = 7u64;
        let mut u = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let (mut planes, mut checked) = (0, 0);
        for k in 0..2000 {
            // Spreads from a plane's (1 : 1 : 0.001) to a line's and a blob's.
            let spread = Vector3::new(1.0, 0.3 + u(), [0.001, 0.05, 0.3, 1.0][k % 4]);
            let r = Rotation3::new(Vector3::new(u(), u(), u()) * 6.0);
            let a = r.matrix() * Matrix3::from_diagonal(&spread) * r.matrix().transpose();
            let e = a.symmetric_eigen();
            let mut ev: Vec<(f64, Vector3<f64>)> = (0..3)
                .map(|j| (e.eigenvalues[j], e.eigenvectors.column(j).into_owned()))
                .collect();
            ev.sort_by(|x, y| x.0.total_cmp(&y.0));
            let expected = (ev[0].0 < 0.2 * ev[1].0).then_some(ev[0].1);
            let got = plane_normal(&a);
            assert_eq!(got.is_some(), expected.is_some(), "{a}");
            if let (Some(g), Some(x)) = (got, expected) {
                assert!(g.dot(&x).abs() > 1.0 - 1e-10, "{g} vs {x}");
                planes += 1;
            }
            checked += 1;
        }
        assert!(planes > 500 && checked == 2000);
        assert_eq!(plane_normal(&Matrix3::identity()), None);
        assert_eq!(plane_normal(&Matrix3::from_element(f64::NAN)), None);
    }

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
