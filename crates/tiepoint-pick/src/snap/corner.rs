//! Building corners: two walls (RANSAC planes) and where they meet, or where one ends.

use super::*;

const PLANE_TOLERANCE_M: f64 = 0.04;

/// A vertical (within a few degrees) wall: the offset e of a point from it, along the
/// horizontal normal n, is a + b s + c z about the centroid m (s along the wall, t its
/// direction), with the covariance of (a, b, c).
#[derive(Clone, Copy, Debug)]
struct Wall {
    pub(super) m: Vector3<f64>,
    pub(super) n: nalgebra::Vector2<f64>,
    pub(super) t: nalgebra::Vector2<f64>,
    pub(super) abc: Vector3<f64>,
    pub(super) cov: Matrix3<f64>,
    pub(super) inliers: usize,
    /// Extent of the inliers along the wall (s) and in height, about m.
    pub(super) s_range: (f64, f64),
    pub(super) z_max: f64,
}

impl Wall {
    pub(super) fn offset(&self, p: &Vector3<f64>) -> f64 {
        let d = p.xy() - self.m.xy();
        let (s, e, z) = (d.dot(&self.t), d.dot(&self.n), p.z - self.m.z);
        e - (self.abc.x + self.abc.y * s + self.abc.z * z)
    }

    /// The wall's line at height z as (normal, value): normal · xy = value.
    pub(super) fn line_at(&self, z: f64) -> (nalgebra::Vector2<f64>, f64) {
        let k = self.n - self.t * self.abc.y;
        let v = k.dot(&self.m.xy()) + self.abc.x + self.abc.z * (z - self.m.z);
        (k, v)
    }

    /// Weighs the wall's own lean (c) with the ground's component across the wall.
    pub(super) fn lean_with(&mut self, ground: Option<(f64, f64)>) {
        if let Some((ax, ay)) = ground {
            let g = ax * self.n.x + ay * self.n.y;
            let (wo, wg) = (
                1.0 / self.cov[(2, 2)].max(1e-12),
                1.0 / GROUND_LEAN_SIGMA.powi(2),
            );
            self.abc.z = (self.abc.z * wo + g * wg) / (wo + wg);
            let var = 1.0 / (wo + wg);
            for k in 0..2 {
                self.cov[(k, 2)] = 0.0;
                self.cov[(2, k)] = 0.0;
            }
            self.cov[(2, 2)] = var;
        }
    }

    /// One-sigma of the wall's offset at (s along it, height z).
    pub(super) fn sigma_at(&self, xy: &nalgebra::Vector2<f64>, z: f64) -> f64 {
        let s = (xy - self.m.xy()).dot(&self.t);
        let v = Vector3::new(1.0, s, z - self.m.z);
        (v.dot(&(self.cov * v))).max(0.0).sqrt()
    }
}

/// Least squares for a wall through `q` whose rough normal is `n`.
fn fit_wall(q: &[Vector3<f64>], n: nalgebra::Vector2<f64>) -> Option<Wall> {
    let len = q.len() as f64;
    let m = q.iter().sum::<Vector3<f64>>() / len;
    let n = n.try_normalize(1e-12)?;
    let t = nalgebra::Vector2::new(-n.y, n.x);
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    let mut rows = Vec::with_capacity(q.len());
    for p in q {
        let d = p.xy() - m.xy();
        let row = Vector3::new(1.0, d.dot(&t), p.z - m.z);
        let e = d.dot(&n);
        ata += row * row.transpose();
        atb += row * e;
        rows.push((row, e));
    }
    let inv = ata.try_inverse()?;
    let abc = inv * atb;
    let ss: f64 = rows.iter().map(|(r, e)| (e - r.dot(&abc)).powi(2)).sum();
    let s2 = ss / (len - 3.0).max(1.0);
    let (mut s_lo, mut s_hi, mut z_max) = (f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for (r, _) in &rows {
        s_lo = s_lo.min(r.y);
        s_hi = s_hi.max(r.y);
        z_max = z_max.max(r.z + m.z);
    }
    abc.iter().all(|v| v.is_finite()).then_some(Wall {
        m,
        n,
        t,
        abc,
        cov: inv * s2,
        inliers: q.len(),
        s_range: (s_lo, s_hi),
        z_max,
    })
}

/// The vertical plane with most points within the tolerance (seeded RANSAC on pairs of
/// points, the plane through them and up), refined by least squares with its lean.
fn ransac_wall(
    q: &[Vector3<f64>],
    rng: &mut u64,
    lean: Option<(f64, f64)>,
) -> Option<(Wall, Vec<Vector3<f64>>)> {
    if q.len() < MIN_WALL_POINTS {
        return None;
    }
    // Near the vertical plane through a with normal n, leaning as the ground says (within
    // 1 cm per metre of height), or by up to a 2° tilt when the ground is not known: a
    // looser test lets a diagonal through both faces of a small corner win.
    let near_plane = |p: &Vector3<f64>, a: &Vector3<f64>, n: &nalgebra::Vector2<f64>| {
        let dz = p.z - a.z;
        let (shift, slack) = lean.map_or((0.0, UNKNOWN_LEAN), |(ax, ay)| {
            ((ax * n.x + ay * n.y) * dz, 0.01)
        });
        ((p.xy() - a.xy()).dot(n) - shift).abs() <= PLANE_TOLERANCE_M + slack * dz.abs()
    };
    let mut best: Option<(usize, nalgebra::Vector2<f64>, Vector3<f64>)> = None;
    for _ in 0..300 {
        let a = q[(next(rng) % q.len() as u64) as usize];
        let b = q[(next(rng) % q.len() as u64) as usize];
        let d = (b - a).xy();
        if d.norm() < 0.1 {
            continue;
        }
        let n = nalgebra::Vector2::new(-d.y, d.x).normalize();
        let count = q.iter().filter(|p| near_plane(p, &a, &n)).count();
        if best.as_ref().is_none_or(|(m, _, _)| count > *m) {
            best = Some((count, n, a));
        }
    }
    let (_, n, a) = best?;
    let mut inl: Vec<Vector3<f64>> = q
        .iter()
        .copied()
        .filter(|p| near_plane(p, &a, &n))
        .collect();
    if inl.len() < MIN_WALL_POINTS {
        return None;
    }
    let mut wall = fit_wall(&inl, n)?;
    // Refit to the points near the leaning plane until they settle.
    for _ in 0..3 {
        let again: Vec<Vector3<f64>> = q
            .iter()
            .copied()
            .filter(|p| wall.offset(p).abs() <= PLANE_TOLERANCE_M)
            .collect();
        if again.len() < MIN_WALL_POINTS || again.len() == inl.len() {
            break;
        }
        inl = again;
        wall = fit_wall(&inl, wall.n)?;
    }
    Some((wall, inl))
}

pub(super) fn corner(
    points: &PackedPoints,
    picked: usize,
    height: CornerHeight,
    visible: &dyn Fn(u32) -> bool,
) -> Result<Snapped, SnapError> {
    let p = pos(points, picked);
    let ground = ground_height(points, &p, visible);
    // The walls' whole visible height above the ground, not a band at the click: more points,
    // a lean to tell (a tilted sensor leans every wall), and a top-down click on a roof edge
    // still finds the walls below it.
    let (lo, hi) = (ground + 0.3, (p.z + 1.0).max(ground + 2.5));
    let q: Vec<Vector3<f64>> = column(points, &p, CORNER_SEARCH_M, visible)
        .into_iter()
        .map(|i| pos(points, i))
        .filter(|q| (lo..=hi).contains(&q.z))
        .collect();
    // No walls: a kerb corner is a step in the ground.
    let no_walls = |why: String| {
        kerb_corner(points, picked, height, visible).map_err(|e| match e {
            SnapError::NotACorner { why: kerb } => SnapError::NotACorner {
                why: format!("{why}, and no kerb corner: {kerb}"),
            },
            e => e,
        })
    };
    if q.len() < 2 * MIN_WALL_POINTS {
        return no_walls(format!(
            "only {} points stand 0.3 m above the ground within {CORNER_SEARCH_M} m (no walls)",
            q.len()
        ));
    }
    let sensor = sensor_at(points, picked);
    let lean = ground_lean(points, sensor);
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    // A wall runs on (0.4 m at least, a cabinet's face less what the other face's margin
    // takes): a pole, a post or a passer-by near the corner is narrower.
    let find_wall = |q: &[Vector3<f64>], rng: &mut u64| -> Option<(Wall, Vec<Vector3<f64>>)> {
        let mut q = q.to_vec();
        for _ in 0..3 {
            let (mut w, inl) = ransac_wall(&q, rng, lean)?;
            if w.s_range.1 - w.s_range.0 >= 0.4 {
                w.lean_with(lean);
                return Some((w, inl));
            }
            q.retain(|r| w.offset(r).abs() > 2.0 * PLANE_TOLERANCE_M);
        }
        None
    };
    let Some((first, in1)) = find_wall(&q, &mut rng) else {
        return no_walls("no straight wall 0.4 m long near the click".into());
    };
    let rest: Vec<Vector3<f64>> = q
        .iter()
        .copied()
        .filter(|r| first.offset(r).abs() > 2.0 * PLANE_TOLERANCE_M)
        .collect();
    let second = find_wall(&rest, &mut rng)
        .map(|w| w.0)
        .filter(|w| w.n.perp(&first.n).abs() >= 0.42);
    let Some(second) = second else {
        let around = Around {
            ground,
            sensor,
            lean,
        };
        return wall_end(points, &p, (&first, &in1), height, &around, visible);
    };
    let sin = first.n.perp(&second.n).abs();
    let z_at = |z: f64| -> Option<nalgebra::Vector2<f64>> {
        let (k1, v1) = first.line_at(z);
        let (k2, v2) = second.line_at(z);
        nalgebra::Matrix2::new(k1.x, k1.y, k2.x, k2.y)
            .lu()
            .solve(&nalgebra::Vector2::new(v1, v2))
    };
    let at_click = z_at(p.z).ok_or_else(|| SnapError::NotACorner {
        why: "the walls do not meet".into(),
    })?;
    if (at_click - p.xy()).norm() > 1.0 {
        return Err(SnapError::NotACorner {
            why: format!(
                "the walls meet {:.1} m from the click; click close to where the two walls meet",
                (at_click - p.xy()).norm()
            ),
        });
    }
    let edge = |z: f64| -> [f64; 2] { z_at(z).map_or([at_click.x, at_click.y], |c| [c.x, c.y]) };
    // The top: the highest returns on either wall near the edge, whatever the band.
    let top = column(points, &at_click.push(p.z), 0.5, visible)
        .into_iter()
        .map(|i| pos(points, i))
        .filter(|q| first.offset(q).abs() < 0.05 || second.offset(q).abs() < 0.05)
        .map(|q| q.z)
        .fold(first.z_max.min(second.z_max), f64::max);
    let (z, sigma_v, what) = match height {
        CornerHeight::Clicked => (p.z, RANGE_NOISE_M, "at the clicked height"),
        // The highest returns on the walls: the sensor's top beam may stop short of the
        // roof, so one ring spacing (1.5° at range) below it is within the sigma.
        CornerHeight::Top => (
            top,
            RANGE_NOISE_M.hypot(0.026 * range_of(points, picked, &p) / 2.0),
            "at the top of the walls seen",
        ),
        CornerHeight::Ground => {
            let keep =
                |r: &Vector3<f64>| first.offset(r).abs() > 0.1 && second.offset(r).abs() > 0.1;
            let foot = ground_at(points, edge, &keep, lo, lean, sensor, visible)
                .ok_or(SnapError::NoGround { found: 0 })?;
            (foot.z, foot.sigma, "at the ground")
        }
    };
    let c = edge(z);
    let cv = nalgebra::Vector2::new(c[0], c[1]);
    // Each wall's offset sigma at the corner (its lean and direction extrapolated there) and
    // a floor for the range noise common to both walls.
    let spread = (first.sigma_at(&cv, z).hypot(second.sigma_at(&cv, z)) / sin)
        .hypot(0.006)
        .hypot(0.1 * range_of(points, picked, &p) * AZIMUTH_STEP_RAD);
    Ok(Snapped {
        position: [c[0], c[1], z],
        spread_m: spread,
        sigma_v_m: sigma_v,
        points_used: first.inliers + second.inliers,
        radius_m: None,
        how: format!(
            "corner of two walls {what} ({} and {} points, {:.0}° apart)",
            first.inliers,
            second.inliers,
            sin.asin().to_degrees()
        ),
    })
}

/// Horizontal distance of `p` from the sensor that took point `i` (20 m when unknown).
fn range_of(points: &PackedPoints, i: usize, p: &Vector3<f64>) -> f64 {
    sensor_at(points, i).map_or(20.0, |s| (p.xy() - s.xy()).norm())
}

/// What is known around a click: the ground height, the sensor, the ground's lean.
#[derive(Clone, Copy)]
struct Around {
    pub(super) ground: f64,
    pub(super) sensor: Option<Vector3<f64>>,
    pub(super) lean: Option<(f64, f64)>,
}

/// One wall only (the other face turned away from the sensor): the wall's end nearest the
/// click, when it is clear (nothing in front of the wall beyond it that could hide more of
/// it) and the click is near it.
fn wall_end(
    points: &PackedPoints,
    p: &Vector3<f64>,
    (wall, inliers): (&Wall, &[Vector3<f64>]),
    height: CornerHeight,
    around: &Around,
    visible: &dyn Fn(u32) -> bool,
) -> Result<Snapped, SnapError> {
    let Around {
        ground,
        sensor,
        lean,
    } = *around;
    let advice = "only one wall is seen here (the other faces away from the sensor); click on the wall's end, pick the corner in the other sensor's capture, or use 'nearest point'";
    let s_click = (p.xy() - wall.m.xy()).dot(&wall.t);
    let (lo, hi) = wall.s_range;
    let (s_end, out) = if (s_click - lo).abs() < (s_click - hi).abs() {
        (lo, -1.0)
    } else {
        (hi, 1.0)
    };
    if (s_click - s_end).abs() > 0.6 {
        return Err(SnapError::NotACorner { why: advice.into() });
    }
    let Some(sensor) = sensor else {
        return Err(SnapError::NotACorner { why: advice.into() });
    };
    // Which side of the wall the sensor is on.
    let facing = (sensor.xy() - wall.m.xy()).dot(&wall.n).signum();
    let everything: Vec<Vector3<f64>> = column(points, p, 4.0, visible)
        .into_iter()
        .map(|i| pos(points, i))
        .collect();
    // The sensor looked past the end (returns beyond it, the ground at least): else the
    // data stop there (a cropped cloud, a gap), not the wall.
    let seen_past = everything.iter().any(|q| {
        let d = q.xy() - wall.m.xy();
        let s = (d.dot(&wall.t) - s_end) * out;
        (0.1..3.0).contains(&s) && d.dot(&wall.n).abs() < 3.0
    });
    if !seen_past {
        return Err(SnapError::NotACorner {
            why: format!("{advice} (nothing is seen beyond its end, so it may go on)"),
        });
    }
    let wider: Vec<Vector3<f64>> = everything
        .into_iter()
        .filter(|q| q.z > ground + 0.3 && (q.xy() - p.xy()).norm() < CORNER_SEARCH_M + 1.0)
        .collect();
    // The end of what was searched is not the wall's end: it must stop short of it.
    let runs_on = wider.iter().any(|q| {
        let s = (q.xy() - wall.m.xy()).dot(&wall.t);
        wall.offset(q).abs() <= 2.0 * PLANE_TOLERANCE_M && (s - s_end) * out > 0.15
    });
    if runs_on {
        return Err(SnapError::NotACorner {
            why: "one flat wall runs on past the click; click close to where two walls meet, or on a wall's end".into(),
        });
    }
    // Anything beyond the end, on the sensor's side and above the ground, could be hiding
    // the rest of the wall: then the end seen is not the corner.
    let blocked = wider.iter().any(|q| {
        let d = q.xy() - wall.m.xy();
        let (s, e) = (d.dot(&wall.t), d.dot(&wall.n) * facing);
        (s - s_end) * out > 0.05 && e > 0.15
    });
    if blocked {
        return Err(SnapError::NotACorner {
            why: format!("{advice} (something in front of it may hide its end)"),
        });
    }
    // Rays along the wall land `spacing` apart: the true end lies up to one spacing beyond
    // the last return of each ring, less with several rings and frames.
    let range = (p.xy() - sensor.xy()).norm();
    let los = (p.xy() - sensor.xy()).try_normalize(1e-9).unwrap_or(wall.n);
    let cos = los.dot(&wall.n).abs().max(0.1);
    let spacing = range * AZIMUTH_STEP_RAD / cos;
    let ends: Vec<&Vector3<f64>> = inliers
        .iter()
        .filter(|q| ((q.xy() - wall.m.xy()).dot(&wall.t) - s_end).abs() < spacing.max(0.05))
        .collect();
    let rings = ends.len().max(1) as f64;
    let s_corner = s_end + out * spacing / (rings + 1.0);
    // The edge leans with the sensor's tilt along the wall too (the plane fit tells only the
    // lean across it): the ground's lean, about the height of the end's returns.
    let z_ends = ends.iter().map(|q| q.z).sum::<f64>() / rings;
    let lean_t = lean.map_or(0.0, |(ax, ay)| ax * wall.t.x + ay * wall.t.y);
    let edge_at = |z: f64| -> nalgebra::Vector2<f64> {
        let (k, v) = wall.line_at(z);
        let base = wall.m.xy() + wall.t * (s_corner + lean_t * (z - z_ends));
        base + wall.n * ((v - k.dot(&base)) / k.dot(&wall.n).max(1e-6))
    };
    let (z, sigma_v) = match height {
        CornerHeight::Clicked => (p.z, RANGE_NOISE_M),
        CornerHeight::Top => (wall.z_max, RANGE_NOISE_M.hypot(0.026 * range / 2.0)),
        CornerHeight::Ground => {
            let keep = |r: &Vector3<f64>| wall.offset(r).abs() > 0.1;
            let at = |z: f64| {
                let e = edge_at(z);
                [e.x, e.y]
            };
            let foot = ground_at(points, at, &keep, ground + 0.3, lean, Some(sensor), visible)
                .ok_or(SnapError::NoGround { found: 0 })?;
            (foot.z, foot.sigma)
        }
    };
    let xy = edge_at(z);
    // Along the wall: the end's spacing and the edge's lean; across it: the wall's own
    // offset sigma.
    let lean_sigma = if lean.is_some() {
        GROUND_LEAN_SIGMA
    } else {
        UNKNOWN_LEAN
    };
    let along = (spacing / (rings + 1.0))
        .hypot(lean_sigma * (z - z_ends).abs())
        .hypot(0.01);
    let foot_sigma = sigma_v;
    Ok(Snapped {
        position: [xy.x, xy.y, z],
        spread_m: along.hypot(wall.sigma_at(&xy, z)).hypot(0.006),
        sigma_v_m: foot_sigma,
        points_used: wall.inliers,
        radius_m: None,
        how: format!(
            "end of the one wall seen ({} points; the other face is turned away): check it is the corner",
            wall.inliers
        ),
    })
}
