//! Snapping a picked point to what the operator meant: the point itself, the highest point
//! nearby, the axis of a pole, or the corner where two walls meet. Works on the points about
//! the render origin, z up (the sensor's frame). Every result carries its spread.

use nalgebra::{Matrix3, Vector3};

use crate::points::{PackedPoints, sensor_of};

/// What a picked point snaps to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SnapMode {
    /// The picked point itself.
    Nearest,
    /// The highest point within a small radius of the click.
    Highest,
    /// The axis of the vertical cylinder around the click, at the ground or clicked height.
    Pole {
        /// Snap to the pole's foot (the ground) rather than the clicked height.
        at_ground: bool,
    },
    /// Where two vertical planes meet, at the clicked height.
    Corner,
}

impl SnapMode {
    /// Lower-case name for menus, e.g. "pole (at ground)".
    pub fn name(self) -> &'static str {
        match self {
            Self::Nearest => "nearest point",
            Self::Highest => "highest point",
            Self::Pole { at_ground: true } => "pole (at ground)",
            Self::Pole { at_ground: false } => "pole (clicked height)",
            Self::Corner => "corner",
        }
    }
}

/// Where a snap landed, and how sure it is.
#[derive(Clone, Debug, PartialEq)]
pub struct Snapped {
    /// The snapped position, m about the render origin.
    pub position: [f64; 3],
    /// One-sigma horizontal uncertainty of `position`, metres.
    pub spread_m: f64,
    /// Points the result was computed from.
    pub points_used: usize,
    /// Pole radius, metres, when a circle was fitted.
    pub radius_m: Option<f64>,
    /// How it was found, for the status line.
    pub how: String,
}

/// Why a snap found nothing to snap to.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SnapError {
    /// Too few points around the click for the fit.
    #[error(
        "only {found} points within {radius_m} m of the click above the ground; a {what} needs at least {needed}"
    )]
    TooFewPoints {
        /// What was being fitted ("pole", "corner").
        what: &'static str,
        /// Points found.
        found: usize,
        /// Points needed.
        needed: usize,
        /// The search radius, m.
        radius_m: f64,
    },
    /// The points do not fit a vertical cylinder.
    #[error(
        "the points around the click are not a pole: {why}; try 'nearest point' or click the pole's middle"
    )]
    NotAPole {
        /// Why, as a sentence fragment.
        why: String,
    },
    /// The points do not fit two vertical planes.
    #[error("no corner here: {why}; click close to where the two walls meet")]
    NotACorner {
        /// Why, as a sentence fragment.
        why: String,
    },
    /// Too few ground points at the pole's foot to give its height.
    #[error(
        "the ground around the pole is not in the cloud ({found} points within 1 m of its foot; the sensor may not see it, as under its own pole); snap at the clicked height instead"
    )]
    NoGround {
        /// Ground points found within 1 m of the foot.
        found: usize,
    },
}

fn pos(points: &PackedPoints, i: usize) -> Vector3<f64> {
    let p = points.position(i);
    Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

/// Indices of visible points within `radius` (horizontally) of `c`.
fn column(
    points: &PackedPoints,
    c: &Vector3<f64>,
    radius: f64,
    visible: &dyn Fn(u32) -> bool,
) -> Vec<usize> {
    let mut found = points
        .grid()
        .within_xy(&points.points, c.x as f32, c.y as f32, radius as f32);
    found.retain(|&i| visible(points.attributes(i)));
    // Cell order is arbitrary; index order keeps results independent of the grid.
    found.sort_unstable();
    found
}

fn percentile(mut v: Vec<f64>, q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[((v.len() - 1) as f64 * q).round() as usize])
}

/// Ground height near `c`: a low percentile of the heights in a 2.5 m disc.
fn ground_height(points: &PackedPoints, c: &Vector3<f64>, visible: &dyn Fn(u32) -> bool) -> f64 {
    let zs: Vec<f64> = column(points, c, 2.5, visible)
        .into_iter()
        .map(|i| pos(points, i).z)
        .collect();
    percentile(zs, 0.05).unwrap_or(c.z)
}

/// Snaps the point `picked` of `points` by `mode`, using only points whose attribute word
/// `visible` accepts.
pub fn snap(
    points: &PackedPoints,
    picked: usize,
    mode: SnapMode,
    visible: &dyn Fn(u32) -> bool,
) -> Result<Snapped, SnapError> {
    let p = pos(points, picked);
    match mode {
        SnapMode::Nearest => Ok(Snapped {
            position: p.into(),
            spread_m: 0.0,
            points_used: 1,
            radius_m: None,
            how: "the picked point".into(),
        }),
        SnapMode::Highest => {
            let around = column(points, &p, 0.3, visible);
            let top = around
                .iter()
                .copied()
                .max_by(|&a, &b| pos(points, a).z.total_cmp(&pos(points, b).z))
                .unwrap_or(picked);
            Ok(Snapped {
                position: pos(points, top).into(),
                spread_m: 0.0,
                points_used: around.len().max(1),
                radius_m: None,
                how: format!("highest of {} points within 0.3 m", around.len().max(1)),
            })
        }
        SnapMode::Pole { at_ground } => pole(points, picked, at_ground, visible),
        SnapMode::Corner => corner(points, picked, visible),
    }
}

/// Search radius around the click for a pole, metres (poles up to 0.5 m across).
const POLE_SEARCH_M: f64 = 0.8;
const MIN_POLE_POINTS: usize = 8;

fn pole(
    points: &PackedPoints,
    picked: usize,
    at_ground: bool,
    visible: &dyn Fn(u32) -> bool,
) -> Result<Snapped, SnapError> {
    let p = pos(points, picked);
    let ground = ground_height(points, &p, visible);
    // A band of the column around the clicked height, clear of the ground.
    let (lo, hi) = ((p.z - 1.5).max(ground + 0.3), p.z + 1.5);
    let gather = |c: &Vector3<f64>, radius: f64| -> Vec<usize> {
        column(points, c, radius, visible)
            .into_iter()
            .filter(|&i| (lo..=hi).contains(&pos(points, i).z))
            .collect()
    };
    let xy_of = |idx: &[usize]| -> Vec<[f64; 2]> {
        idx.iter()
            .map(|&i| {
                let q = pos(points, i);
                [q.x, q.y]
            })
            .collect()
    };
    let plausible = |c: &Circle| {
        (0.015..=0.5).contains(&c.r)
            && c.sigma_centre < c.r.max(0.02)
            && (c.cx - p.x).hypot(c.cy - p.y) < POLE_SEARCH_M
    };
    let mut used = gather(&p, POLE_SEARCH_M);
    if used.len() < MIN_POLE_POINTS {
        return Err(SnapError::TooFewPoints {
            what: "pole",
            found: used.len(),
            needed: MIN_POLE_POINTS,
            radius_m: POLE_SEARCH_M,
        });
    }
    // Close around the click first (a sign or a neighbour may sit within the wider radius).
    let near = gather(&p, 0.4);
    let mut fit = (near.len() >= MIN_POLE_POINTS)
        .then(|| robust_circle(&xy_of(&near)))
        .flatten()
        .filter(|(c, _)| plausible(c));
    if fit.is_some() {
        used = near;
    } else {
        fit = robust_circle(&xy_of(&used));
    }
    // Once the pole is found, look again around its axis, just wider than the pole, so
    // neighbours within the first search radius drop out.
    if let Some((c, _)) = fit.filter(|(c, _)| plausible(c)) {
        let again = gather(
            &Vector3::new(c.cx, c.cy, p.z),
            (c.r + 0.25).min(POLE_SEARCH_M),
        );
        if again.len() >= MIN_POLE_POINTS
            && let Some(f) = robust_circle(&xy_of(&again)).filter(|(c, _)| plausible(c))
        {
            fit = Some(f);
            used = again;
        }
    }
    let sensor = points
        .sensors
        .get(sensor_of(points.attributes(picked)))
        .map(|s| Vector3::new(f64::from(s[0]), f64::from(s[1]), f64::from(s[2])));
    // The pole stands upright in the world, not necessarily in the sensor's frame (a sensor
    // tilted 2° leans every pole by 2°): the axis is fitted as a line, and evaluated at the
    // height asked for, not at the band's middle.
    let lean = fit
        .filter(|(c, _)| plausible(c))
        .and_then(|(c, _)| leaning_axis(points, &used, &c));
    let mut snapped = match fit {
        Some((c, n)) if plausible(&c) => Snapped {
            position: [c.cx, c.cy, p.z],
            spread_m: c.sigma_centre,
            points_used: n,
            radius_m: Some(c.r),
            how: format!(
                "pole axis from a circle fit to {n} points: radius {:.3} m, RMS {:.3} m",
                c.r, c.rms
            ),
        },
        // Thin posts carry too few points per ring for a circle: the mean of the points moved
        // away from the sensor by half their width across the line of sight.
        _ => thin_post(points, &used, sensor, p.z).ok_or_else(|| SnapError::NotAPole {
            why: match fit {
                Some((c, _)) => format!(
                    "the best circle has radius {:.2} m and centre uncertainty {:.2} m",
                    c.r, c.sigma_centre
                ),
                None => "no circle fits".into(),
            },
        })?,
    };
    let axis_at = |z: f64| -> Option<[f64; 2]> {
        lean.map(|a| [a.cx + a.ax * (z - a.zm), a.cy + a.ay * (z - a.zm)])
    };
    if let Some(xy) = axis_at(p.z) {
        snapped.position[0] = xy[0];
        snapped.position[1] = xy[1];
    }
    if at_ground {
        let [x, y, _] = snapped.position;
        let r = snapped.radius_m.unwrap_or(0.05);
        let (z, far) = foot_height(points, x, y, r, p.z, visible)?;
        snapped.position[2] = z;
        if let Some(xy) = axis_at(z) {
            snapped.position[0] = xy[0];
            snapped.position[1] = xy[1];
        }
        if let Some(d) = far {
            snapped.how += &format!(
                "; its foot is not seen, the ground is taken {d:.1} m away (check the height)"
            );
        }
    }
    Ok(snapped)
}

/// A pole's axis as a line: centre (cx, cy) at height zm, leaning by (ax, ay) metres per metre.
#[derive(Clone, Copy, Debug)]
struct Axis {
    cx: f64,
    cy: f64,
    zm: f64,
    ax: f64,
    ay: f64,
}

/// Fits a leaning cylinder of one radius to the pole's points (Gauss-Newton on the centre at
/// mid-height, the lean and the radius), starting from the upright circle. None when the
/// band is too short to tell a lean, or the lean is not a pole's (over 6°).
fn leaning_axis(points: &PackedPoints, used: &[usize], c: &Circle) -> Option<Axis> {
    let q: Vec<Vector3<f64>> = used.iter().map(|&i| pos(points, i)).collect();
    let (zmin, zmax) = q
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.z), b.max(p.z))
        });
    // Thin posts (radius near the range noise) cannot tell a lean from noise.
    if zmax - zmin < 1.0 || q.len() < 2 * MIN_POLE_POINTS || c.r < 0.06 {
        return None;
    }
    let zm = q.iter().map(|p| p.z).sum::<f64>() / q.len() as f64;
    // Points far off the upright circle (a sign, an arm) stay out of the fit.
    let q: Vec<Vector3<f64>> = q
        .into_iter()
        .filter(|p| ((p.x - c.cx).hypot(p.y - c.cy) - c.r).abs() < 0.1)
        .collect();
    let mut x = nalgebra::SVector::<f64, 5>::new(c.cx, c.cy, 0.0, 0.0, c.r);
    for _ in 0..10 {
        let mut jtj = nalgebra::SMatrix::<f64, 5, 5>::zeros();
        let mut jtr = nalgebra::SVector::<f64, 5>::zeros();
        for p in &q {
            let dz = p.z - zm;
            let (ex, ey) = (p.x - x[0] - x[2] * dz, p.y - x[1] - x[3] * dz);
            let d = ex.hypot(ey).max(1e-9);
            let (ux, uy) = (ex / d, ey / d);
            let j = nalgebra::SVector::<f64, 5>::new(-ux, -uy, -ux * dz, -uy * dz, -1.0);
            let r = d - x[4];
            jtj += j * j.transpose();
            jtr += j * r;
        }
        let step = jtj.lu().solve(&(-jtr))?;
        x += step;
        if step.norm() < 1e-7 {
            break;
        }
    }
    let lean = x[2].hypot(x[3]);
    // Taken only when it fits clearly better than the upright circle.
    let rms = |cx: f64, cy: f64, ax: f64, ay: f64, r: f64| {
        (q.iter()
            .map(|p| {
                let dz = p.z - zm;
                ((p.x - cx - ax * dz).hypot(p.y - cy - ay * dz) - r).powi(2)
            })
            .sum::<f64>()
            / q.len() as f64)
            .sqrt()
    };
    let better = rms(x[0], x[1], x[2], x[3], x[4]) < 0.85 * rms(c.cx, c.cy, 0.0, 0.0, c.r);
    (better && lean < 0.1 && (0.01..=0.5).contains(&x[4])).then_some(Axis {
        cx: x[0],
        cy: x[1],
        zm,
        ax: x[2],
        ay: x[3],
    })
}

/// Height of the ground at a pole's foot: the ground points nearest the pole (the surface it
/// stands on, not the road beyond a kerb), their median. None of the pole's own points count,
/// so a pole whose foot the sensor cannot see is an error rather than a height half-way up.
fn foot_height(
    points: &PackedPoints,
    x: f64,
    y: f64,
    r: f64,
    below: f64,
    visible: &dyn Fn(u32) -> bool,
) -> Result<(f64, Option<f64>), SnapError> {
    let c = Vector3::new(x, y, 0.0);
    // (distance from the axis, height) of everything around but the pole, below the click.
    let around: Vec<(f64, f64)> = column(points, &c, 4.0, visible)
        .into_iter()
        .map(|i| pos(points, i))
        .map(|q| ((q.xy() - c.xy()).norm(), q.z))
        .filter(|&(d, z)| d > r + 0.05 && z < below)
        .collect();
    let found = around.iter().filter(|(d, _)| *d < r + 1.0).count();
    // Ground-like: near the lowest point close by (not a sign, a car, a wall).
    let ground_within = |reach: f64| -> Vec<(f64, f64)> {
        let mut near: Vec<(f64, f64)> = around.iter().copied().filter(|a| a.0 < reach).collect();
        let lowest = near.iter().map(|a| a.1).fold(f64::INFINITY, f64::min);
        near.retain(|a| a.1 < lowest + 0.3);
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        near
    };
    // The surface within 1.5 m is what the pole stands on; far poles fall between rings of
    // ground points, so a wider look is taken (and said) before giving up.
    let mut near = ground_within(r + 1.5);
    let mut far = None;
    if near.len() < 3 {
        near = ground_within(4.0);
        if near.len() < 6 {
            return Err(SnapError::NoGround { found });
        }
        far = Some(near[0].0);
    }
    let nearest: Vec<f64> = near.iter().take(8).map(|a| a.1).collect();
    let z = percentile(nearest, 0.5).unwrap_or(below);
    Ok((z, far))
}

/// Fit, drop what is far off the circle (signs, arms, a passer-by), refit until the kept
/// set settles. Returns the circle and how many points it kept.
fn robust_circle(xy: &[[f64; 2]]) -> Option<(Circle, usize)> {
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

fn thin_post(
    points: &PackedPoints,
    used: &[usize],
    sensor: Option<Vector3<f64>>,
    z: f64,
) -> Option<Snapped> {
    let n = used.len() as f64;
    let mean = used.iter().map(|&i| pos(points, i)).sum::<Vector3<f64>>() / n;
    let sensor = sensor?;
    let los = Vector3::new(mean.x - sensor.x, mean.y - sensor.y, 0.0).try_normalize(1e-9)?;
    let across = Vector3::new(-los.y, los.x, 0.0);
    let lateral: Vec<f64> = used
        .iter()
        .map(|&i| (pos(points, i) - mean).dot(&across))
        .collect();
    let half_width =
        (percentile(lateral.clone(), 0.95)? - percentile(lateral.clone(), 0.05)?) / 2.0;
    if half_width > 0.25 {
        return None; // a wall or a car, not a post
    }
    let sd = (lateral.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
    let c = mean + los * (half_width * std::f64::consts::FRAC_PI_4);
    Some(Snapped {
        position: [c.x, c.y, z],
        spread_m: (sd / n.sqrt()).hypot(half_width * 0.3),
        points_used: used.len(),
        radius_m: Some(half_width),
        how: format!(
            "thin post: mean of {} points set back by its half width {:.3} m",
            used.len(),
            half_width
        ),
    })
}

#[derive(Clone, Copy, Debug)]
struct Circle {
    cx: f64,
    cy: f64,
    r: f64,
    rms: f64,
    sigma_centre: f64,
}

impl Circle {
    fn residual(&self, q: &[f64; 2]) -> f64 {
        (q[0] - self.cx).hypot(q[1] - self.cy) - self.r
    }
}

/// Geometric circle fit: algebraic (Kåsa) start, then Gauss-Newton on the distances.
fn fit_circle(xy: &[[f64; 2]]) -> Option<Circle> {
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

const CORNER_SEARCH_M: f64 = 1.5;
const MIN_WALL_POINTS: usize = 12;

fn corner(
    points: &PackedPoints,
    picked: usize,
    visible: &dyn Fn(u32) -> bool,
) -> Result<Snapped, SnapError> {
    let p = pos(points, picked);
    let ground = ground_height(points, &p, visible);
    let (lo, hi) = ((p.z - 1.0).max(ground + 0.3), p.z + 1.0);
    let xy: Vec<[f64; 2]> = column(points, &p, CORNER_SEARCH_M, visible)
        .into_iter()
        .map(|i| pos(points, i))
        .filter(|q| (lo..=hi).contains(&q.z))
        .map(|q| [q.x, q.y])
        .collect();
    if xy.len() < 2 * MIN_WALL_POINTS {
        return Err(SnapError::TooFewPoints {
            what: "corner",
            found: xy.len(),
            needed: 2 * MIN_WALL_POINTS,
            radius_m: CORNER_SEARCH_M,
        });
    }
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    let first = ransac_line(&xy, &mut rng).ok_or_else(|| SnapError::NotACorner {
        why: "no straight wall".into(),
    })?;
    let rest: Vec<[f64; 2]> = xy
        .iter()
        .copied()
        .filter(|q| first.distance(q) > 2.0 * LINE_TOLERANCE_M)
        .collect();
    let second = ransac_line(&rest, &mut rng).ok_or_else(|| SnapError::NotACorner {
        why: "only one wall".into(),
    })?;
    let sin = (first.dir[0] * second.dir[1] - first.dir[1] * second.dir[0]).abs();
    if sin < 0.42 {
        return Err(SnapError::NotACorner {
            why: format!(
                "the two walls meet at {:.0}°; a corner needs 25° or more",
                sin.asin().to_degrees()
            ),
        });
    }
    // Intersection: first.point + t first.dir = second.point + s second.dir.
    let (d1, d2) = (first.dir, second.dir);
    let w = [
        second.point[0] - first.point[0],
        second.point[1] - first.point[1],
    ];
    let den = d1[0] * d2[1] - d1[1] * d2[0];
    let t = (w[0] * d2[1] - w[1] * d2[0]) / den;
    let c = [first.point[0] + t * d1[0], first.point[1] + t * d1[1]];
    if (c[0] - p.x).hypot(c[1] - p.y) > 1.0 {
        return Err(SnapError::NotACorner {
            why: format!(
                "the walls meet {:.1} m from the click",
                (c[0] - p.x).hypot(c[1] - p.y)
            ),
        });
    }
    let spread = (first.sigma_offset.powi(2) + second.sigma_offset.powi(2)).sqrt() / sin;
    Ok(Snapped {
        position: [c[0], c[1], p.z],
        spread_m: spread,
        points_used: first.inliers + second.inliers,
        radius_m: None,
        how: format!(
            "corner of two walls ({} and {} points, {:.0}° apart)",
            first.inliers,
            second.inliers,
            sin.asin().to_degrees()
        ),
    })
}

const LINE_TOLERANCE_M: f64 = 0.04;

#[derive(Clone, Copy, Debug)]
struct Line {
    point: [f64; 2],
    dir: [f64; 2],
    inliers: usize,
    /// One-sigma uncertainty of the line's offset near its centre, metres.
    sigma_offset: f64,
}

impl Line {
    fn distance(&self, q: &[f64; 2]) -> f64 {
        ((q[0] - self.point[0]) * self.dir[1] - (q[1] - self.point[1]) * self.dir[0]).abs()
    }
}

fn next(rng: &mut u64) -> u64 {
    *rng ^= *rng << 13;
    *rng ^= *rng >> 7;
    *rng ^= *rng << 17;
    *rng
}

/// The line with most points within the tolerance (seeded RANSAC), refined by total least
/// squares on its inliers.
fn ransac_line(xy: &[[f64; 2]], rng: &mut u64) -> Option<Line> {
    if xy.len() < MIN_WALL_POINTS {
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
        let n = xy
            .iter()
            .filter(|q| l.distance(q) <= LINE_TOLERANCE_M)
            .count();
        if best.as_ref().is_none_or(|(m, _)| n > *m) {
            best = Some((n, l));
        }
    }
    let (_, l) = best?;
    let inl: Vec<[f64; 2]> = xy
        .iter()
        .copied()
        .filter(|q| l.distance(q) <= LINE_TOLERANCE_M)
        .collect();
    if inl.len() < MIN_WALL_POINTS {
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
    line.sigma_offset = (ss / (n - 2.0).max(1.0)).sqrt() / n.sqrt();
    Some(line)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 0.12 m pole at (5, 0) seen from the origin (the front half), from z -2 to +2, and
    /// optionally the ground at z -3 around it.
    fn pole_scene(ground: bool) -> PackedPoints {
        leaning_pole_scene(ground, 0.0)
    }

    /// The pole leaning by `lean` m/m along +x from its foot at (5, 0, -3), as a tilted
    /// sensor sees an upright pole.
    fn leaning_pole_scene(ground: bool, lean: f32) -> PackedPoints {
        let mut pts = Vec::new();
        let a = crate::points::pack_attributes(10.0, None, 0, 0, false);
        for k in 0..40 {
            let z = -2.0 + k as f32 * 0.1;
            let cx = 5.0 + lean * (z + 3.0);
            for j in 0..9 {
                let t = std::f32::consts::PI * (0.5 + j as f32 / 8.0);
                pts.push([cx + 0.12 * t.cos(), 0.12 * t.sin(), z, f32::from_bits(a)]);
            }
        }
        if ground {
            for i in 0..40 {
                for j in 0..40 {
                    let (x, y) = (3.0 + i as f32 * 0.1, -2.0 + j as f32 * 0.1);
                    if (x - 5.0).hypot(y) > 0.2 {
                        pts.push([x, y, -3.0, f32::from_bits(a)]);
                    }
                }
            }
        }
        let mut p = PackedPoints::from_points(pts);
        p.sensors = vec![[0.0; 3]];
        p
    }

    #[test]
    fn a_leaning_pole_snaps_to_its_foot_not_below_the_clicked_height() {
        // 2° of sensor tilt: 1.9 cm per metre; the click is 3 m above the foot.
        let s = leaning_pole_scene(true, 0.035);
        let picked = (0..s.len())
            .find(|&i| s.position(i)[2].abs() < 0.05)
            .unwrap();
        let got = snap(&s, picked, SnapMode::Pole { at_ground: true }, &|_| true).unwrap();
        assert!(
            (got.position[0] - 5.0).abs() < 0.01 && got.position[1].abs() < 0.01,
            "foot at {:?}, want (5, 0)",
            got.position
        );
        let at_click = snap(&s, picked, SnapMode::Pole { at_ground: false }, &|_| true).unwrap();
        assert!(
            (at_click.position[0] - (5.0 + 0.035 * 3.0)).abs() < 0.01,
            "{at_click:?}"
        );
    }

    #[test]
    fn a_pole_snaps_to_the_ground_it_stands_on_or_says_it_cannot_see_it() {
        let with = pole_scene(true);
        let picked = (0..with.len())
            .find(|&i| with.position(i)[2].abs() < 0.05)
            .unwrap();
        let s = snap(&with, picked, SnapMode::Pole { at_ground: true }, &|_| true).unwrap();
        assert!(
            (s.position[0] - 5.0).abs() < 0.02 && s.position[1].abs() < 0.02,
            "{s:?}"
        );
        assert!((s.position[2] + 3.0).abs() < 1e-6, "{s:?}");
        let without = pole_scene(false);
        let picked = (0..without.len())
            .find(|&i| without.position(i)[2].abs() < 0.05)
            .unwrap();
        let e = snap(
            &without,
            picked,
            SnapMode::Pole { at_ground: true },
            &|_| true,
        )
        .unwrap_err();
        assert!(matches!(e, SnapError::NoGround { .. }), "{e}");
        assert!(e.to_string().contains("clicked height"));
        let s = snap(
            &without,
            picked,
            SnapMode::Pole { at_ground: false },
            &|_| true,
        )
        .unwrap();
        assert!((s.position[2] - f64::from(without.position(picked)[2])).abs() < 1e-6);
    }

    #[test]
    fn circle_fit_recovers_a_half_arc() {
        let xy: Vec<[f64; 2]> = (0..40)
            .map(|k| {
                let a = -1.4 + 2.8 * k as f64 / 39.0;
                [3.0 + 0.12 * a.cos(), -2.0 + 0.12 * a.sin()]
            })
            .collect();
        let c = fit_circle(&xy).unwrap();
        assert!(
            (c.cx - 3.0).abs() < 1e-9 && (c.cy + 2.0).abs() < 1e-9 && (c.r - 0.12).abs() < 1e-9
        );
        assert!(c.rms < 1e-9);
    }

    #[test]
    fn ransac_finds_the_wall() {
        let mut xy: Vec<[f64; 2]> = (0..50)
            .map(|k| [k as f64 * 0.02, 0.5 + k as f64 * 0.02])
            .collect();
        xy.extend((0..10).map(|k| [k as f64 * 0.1, -3.0]));
        let mut rng = 7u64;
        let l = ransac_line(&xy, &mut rng).unwrap();
        assert_eq!(l.inliers, 50);
        assert!((l.dir[0].abs() - l.dir[1].abs()).abs() < 1e-9);
    }
}
