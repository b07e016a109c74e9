//! Circle and line fits shared by the feature snaps: least squares, RANSAC.

use super::*;

/// Fit, drop what is far off the circle (signs, arms, a passer-by), refit until the kept
/// set settles. Returns the circle and how many points it kept.
pub(super) fn robust_circle(xy: &[[f64; 2]]) -> Option<(Circle, usize)> {
    // Seeded RANSAC over pole-sized circles picks the points of one pole among signs and
    // neighbours; least squares on those, trimmed until the kept set settles.
    let inliers = ransac_circle_inliers(xy).unwrap_or_else(|| xy.to_vec());
    let mut c = fit_circle(&inliers)?;
    let mut kept_n = inliers.len();
    for _ in 0..6 {
        let r: Vec<f64> = xy.iter().map(|q| c.residual(q).abs()).collect();
        let cut = (2.5 * percentile(r, 0.5).unwrap_or(0.0) * 1.4826).clamp(0.025, 0.06);
        let kept: Vec<[f64; 2]> = xy
            .iter()
            .copied()
            .filter(|q| c.residual(q).abs() <= cut)
            .collect();
        if kept.len() < MIN_POLE_POINTS || kept.len() == kept_n {
            break;
        }
        kept_n = kept.len();
        c = fit_circle(&kept)?;
    }
    Some((c, kept_n))
}

const CIRCLE_TOLERANCE_M: f64 = 0.03;

fn ransac_circle_inliers(xy: &[[f64; 2]]) -> Option<Vec<[f64; 2]>> {
    if xy.len() < MIN_POLE_POINTS {
        return None;
    }
    let mut rng = 0x2545_f491_4f6c_dd1du64;
    let mut best: Option<(usize, Circle)> = None;
    for _ in 0..400 {
        let pick = |rng: &mut u64| xy[(next(rng) % xy.len() as u64) as usize];
        let (a, b, c) = (pick(&mut rng), pick(&mut rng), pick(&mut rng));
        let Some(circle) = fit_circle(&[a, b, c]) else {
            continue;
        };
        if !(0.015..=0.5).contains(&circle.r) {
            continue;
        }
        let n = xy
            .iter()
            .filter(|q| circle.residual(q).abs() <= CIRCLE_TOLERANCE_M)
            .count();
        if best.as_ref().is_none_or(|(m, _)| n > *m) {
            best = Some((n, circle));
        }
    }
    let (n, circle) = best?;
    (n >= MIN_POLE_POINTS).then(|| {
        xy.iter()
            .copied()
            .filter(|q| circle.residual(q).abs() <= CIRCLE_TOLERANCE_M)
            .collect()
    })
}

/// Least-squares line x = cx + ax (z - zm), y = cy + ay (z - zm): (cx, cy, ax, ay, zm).
pub(super) fn fit_line_z(q: &[Vector3<f64>]) -> Option<(f64, f64, f64, f64, f64)> {
    let n = q.len() as f64;
    let m = q.iter().sum::<Vector3<f64>>() / n;
    let szz: f64 = q.iter().map(|p| (p.z - m.z).powi(2)).sum();
    // Too short to tell a lean: upright.
    let (ax, ay) = if szz / n > 0.05 {
        (
            q.iter().map(|p| (p.x - m.x) * (p.z - m.z)).sum::<f64>() / szz,
            q.iter().map(|p| (p.y - m.y) * (p.z - m.z)).sum::<f64>() / szz,
        )
    } else {
        (0.0, 0.0)
    };
    // A lean beyond a pole's (6°) is noise or clutter.
    let (ax, ay) = if ax.hypot(ay) < 0.1 {
        (ax, ay)
    } else {
        (0.0, 0.0)
    };
    m.iter()
        .all(|v| v.is_finite())
        .then_some((m.x, m.y, ax, ay, m.z))
}

#[derive(Clone, Copy, Debug)]
pub(super) struct Circle {
    pub(super) cx: f64,
    pub(super) cy: f64,
    pub(super) r: f64,
    pub(super) rms: f64,
    pub(super) sigma_centre: f64,
}

impl Circle {
    pub(super) fn residual(&self, q: &[f64; 2]) -> f64 {
        (q[0] - self.cx).hypot(q[1] - self.cy) - self.r
    }
}

/// Geometric circle fit: algebraic (Kåsa) start, then Gauss-Newton on the distances.
pub(super) fn fit_circle(xy: &[[f64; 2]]) -> Option<Circle> {
    let n = xy.len();
    if n < 3 {
        return None;
    }
    let (mx, my) = (
        xy.iter().map(|q| q[0]).sum::<f64>() / n as f64,
        xy.iter().map(|q| q[1]).sum::<f64>() / n as f64,
    );
    // Kåsa on centred coordinates: x² + y² + D x + E y + F = 0.
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for q in xy {
        let (x, y) = (q[0] - mx, q[1] - my);
        let row = Vector3::new(x, y, 1.0);
        a += row * row.transpose();
        b -= row * (x * x + y * y);
    }
    let s = a.lu().solve(&b)?;
    let (mut cx, mut cy) = (-s.x / 2.0, -s.y / 2.0);
    let mut r = (cx * cx + cy * cy - s.z).max(0.0).sqrt();
    let mut cov = Matrix3::identity();
    let mut rms = 0.0;
    for _ in 0..30 {
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        let mut ss = 0.0;
        for q in xy {
            let (dx, dy) = (q[0] - mx - cx, q[1] - my - cy);
            let d = dx.hypot(dy).max(1e-12);
            let res = d - r;
            let j = Vector3::new(-dx / d, -dy / d, -1.0);
            jtj += j * j.transpose();
            jtr += j * res;
            ss += res * res;
        }
        rms = (ss / n as f64).sqrt();
        cov = jtj.try_inverse()?;
        let step = -(cov * jtr);
        cx += step.x;
        cy += step.y;
        r += step.z;
        if step.norm() < 1e-10 {
            break;
        }
    }
    let dof = (n as f64 - 3.0).max(1.0);
    let s2 = rms * rms * n as f64 / dof;
    let sigma_centre = ((cov[(0, 0)] + cov[(1, 1)]) * s2).sqrt();
    (r.is_finite() && cx.is_finite() && cy.is_finite()).then_some(Circle {
        cx: cx + mx,
        cy: cy + my,
        r: r.abs(),
        rms,
        sigma_centre,
    })
}

/// Where two lines meet (the caller checks they are not parallel).
pub(super) fn intersect(a: &Line, b: &Line) -> [f64; 2] {
    let (d1, d2) = (a.dir, b.dir);
    let w = [b.point[0] - a.point[0], b.point[1] - a.point[1]];
    let den = d1[0] * d2[1] - d1[1] * d2[0];
    let t = (w[0] * d2[1] - w[1] * d2[0]) / den;
    [a.point[0] + t * d1[0], a.point[1] + t * d1[1]]
}

#[cfg(test)]
const LINE_TOLERANCE_M: f64 = 0.04;

#[derive(Clone, Copy, Debug)]
pub(super) struct Line {
    pub(super) point: [f64; 2],
    pub(super) dir: [f64; 2],
    pub(super) inliers: usize,
    /// One-sigma uncertainty of the line's offset near its centre, metres.
    pub(super) sigma_offset: f64,
}

impl Line {
    pub(super) fn distance(&self, q: &[f64; 2]) -> f64 {
        ((q[0] - self.point[0]) * self.dir[1] - (q[1] - self.point[1]) * self.dir[0]).abs()
    }
}

pub(super) fn next(rng: &mut u64) -> u64 {
    *rng ^= *rng << 13;
    *rng ^= *rng >> 7;
    *rng ^= *rng << 17;
    *rng
}

/// The line with most points within the tolerance (seeded RANSAC), refined by total least
/// squares on its inliers.
#[cfg(test)]
pub(super) fn ransac_line(xy: &[[f64; 2]], rng: &mut u64) -> Option<Line> {
    ransac_line_n(xy, rng, MIN_WALL_POINTS, LINE_TOLERANCE_M)
}

/// `ransac_line` with its least number of inliers and tolerance.
pub(super) fn ransac_line_n(
    xy: &[[f64; 2]],
    rng: &mut u64,
    min: usize,
    tolerance: f64,
) -> Option<Line> {
    if xy.len() < min {
        return None;
    }
    let mut best: Option<(usize, Line)> = None;
    for _ in 0..300 {
        let a = xy[(next(rng) % xy.len() as u64) as usize];
        let b = xy[(next(rng) % xy.len() as u64) as usize];
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if len < 0.1 {
            continue;
        }
        let l = Line {
            point: a,
            dir: [(b[0] - a[0]) / len, (b[1] - a[1]) / len],
            inliers: 0,
            sigma_offset: 0.0,
        };
        let n = xy.iter().filter(|q| l.distance(q) <= tolerance).count();
        if best.as_ref().is_none_or(|(m, _)| n > *m) {
            best = Some((n, l));
        }
    }
    let (_, l) = best?;
    let inl: Vec<[f64; 2]> = xy
        .iter()
        .copied()
        .filter(|q| l.distance(q) <= tolerance)
        .collect();
    if inl.len() < min {
        return None;
    }
    let n = inl.len() as f64;
    let m = [
        inl.iter().map(|q| q[0]).sum::<f64>() / n,
        inl.iter().map(|q| q[1]).sum::<f64>() / n,
    ];
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for q in &inl {
        let (x, y) = (q[0] - m[0], q[1] - m[1]);
        sxx += x * x;
        sxy += x * y;
        syy += y * y;
    }
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let dir = [theta.cos(), theta.sin()];
    let mut line = Line {
        point: m,
        dir,
        inliers: inl.len(),
        sigma_offset: 0.0,
    };
    let ss: f64 = inl.iter().map(|q| line.distance(q).powi(2)).sum();
    // With a handful of points their scatter says little (two fit exactly): no point is
    // taken as better placed than the tolerance allows, a uniform spread over ±tolerance.
    let per_point = if n > 4.0 {
        (ss / (n - 2.0)).sqrt()
    } else {
        tolerance / 3f64.sqrt()
    };
    line.sigma_offset = per_point / n.sqrt();
    Some(line)
}
