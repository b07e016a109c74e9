//! The ground under a feature: its height where the foot is hidden, and the lean of the
//! ground plane around the sensor.

use super::*;

/// The ground under a pole or corner: its height, one-sigma and how far from the axis it
/// was taken.
pub(super) struct Foot {
    pub(super) z: f64,
    pub(super) sigma: f64,
    pub(super) distance: f64,
}

/// The ground next to a vertical thing whose axis (or edge) at height z is `axis(z)` and
/// whose lowest seen point is at `z_low`, from the points `keep` accepts (not the thing's
/// own): the surface nearest the axis (not the road beyond a kerb, not a cabinet top or a
/// car roof), the median of its nearest returns, tilted back to the axis with `lean`.
pub(super) fn ground_at(
    points: &PackedPoints,
    axis: impl Fn(f64) -> [f64; 2],
    keep: &dyn Fn(&Vector3<f64>) -> bool,
    z_low: f64,
    lean: Option<(f64, f64)>,
    sensor: Option<Vector3<f64>>,
    visible: &dyn Fn(u32) -> bool,
) -> Option<Foot> {
    let a = axis(z_low);
    let c = Vector3::new(a[0], a[1], 0.0);
    // (horizontal offset from the axis, height) of everything around but the thing itself,
    // tilted back to the axis first: the ground is square to an upright pole, and a 2° tilt
    // over the 6 m looked at is 0.2 m, more than a kerb.
    let around: Vec<(f64, f64, f64)> = column(points, &c, 6.0, visible)
        .into_iter()
        .map(|i| pos(points, i))
        .filter(|q| q.z < z_low + 0.1 && keep(q))
        .map(|q| {
            let (dx, dy) = (q.x - c.x, q.y - c.y);
            (dx, dy, lean.map_or(q.z, |(ax, ay)| q.z + ax * dx + ay * dy))
        })
        .collect();
    if around.len() < 6 {
        return None;
    }
    // The lowest surface around (a low percentile, not the minimum: a stray return below
    // the ground) and what lies up to a kerb or two above it.
    let lowest = percentile(around.iter().map(|a| a.2).collect(), 0.02)?;
    let low: Vec<&(f64, f64, f64)> = around.iter().filter(|a| a.2 < lowest + 0.35).collect();
    // A return with a higher surface just beyond it along the ray is the foot of a step
    // (a kerb's face seen from the road, the road before it), not what stands behind it.
    let los = sensor.and_then(|s| (c.xy() - s.xy()).try_normalize(1e-9));
    let before_step = |a: &(f64, f64, f64)| {
        let Some(l) = los else { return false };
        low.iter().any(|b| {
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            let along = dx * l.x + dy * l.y;
            let across = (dy * l.x - dx * l.y).abs();
            (0.02..3.0).contains(&along) && across < 0.3 && (0.05..0.3).contains(&(b.2 - a.2))
        })
    };
    let low_kept: Vec<(f64, f64, f64)> = low
        .iter()
        .filter(|a| a.0.hypot(a.1) > 3.0 || !before_step(a))
        .map(|&&a| a)
        .collect();
    let mut ground: Vec<(f64, f64)> = low_kept
        .iter()
        .map(|&(dx, dy, z)| (dx.hypot(dy), z))
        .collect();
    ground.sort_by(|a, b| a.0.total_cmp(&b.0));
    if ground.len() < 6 {
        return None;
    }
    // The level of the very nearest returns is the surface it stands on; of the next ones
    // only those on that level count (a kerb 0.15 m down stays out).
    // The level of the nearest returns that lie on a level surface: many returns around
    // share its height, where a kerb's face seen from the road spreads over the kerb's
    // height and would put the foot between road and sidewalk.
    let within: Vec<f64> = ground.iter().filter(|a| a.0 < 2.0).map(|a| a.1).collect();
    let support = |z: f64| within.iter().filter(|w| (*w - z).abs() < 0.02).count();
    let need = (within.len() / 6).max(4);
    let on_level: Vec<f64> = ground
        .iter()
        .map(|a| a.1)
        .filter(|&z| support(z) >= need)
        .take(3)
        .collect();
    let mut z0 = percentile(
        if on_level.is_empty() {
            ground.iter().take(3).map(|a| a.1).collect()
        } else {
            on_level
        },
        0.5,
    )?;
    // Street furniture stands on the raised side of a kerb: where the nearest returns are
    // the road and a kerb-high level shows within 2 m, that level is the one.
    let upper: Vec<f64> = ground
        .iter()
        .filter(|a| a.0 < 2.0 && (0.07..0.3).contains(&(a.1 - z0)) && a.1 < z_low + 0.03)
        .map(|a| a.1)
        .collect();
    let raised = upper.len() >= 3;
    if raised {
        z0 = percentile(upper, 0.5)?;
    }
    let nearest: Vec<(f64, f64)> = ground
        .iter()
        .copied()
        .filter(|a| (a.1 - z0).abs() < 0.07)
        .take(12)
        .collect();
    if nearest.is_empty() {
        return None;
    }
    let zs: Vec<f64> = nearest.iter().map(|a| a.1).collect();
    let mut z = percentile(zs.clone(), 0.5)?;
    let distance = nearest.iter().map(|a| a.0).sum::<f64>() / nearest.len() as f64;
    // Far rings only (a short post at range): the level's returns on both sides of the foot
    // give it by a plane between them, where the nearest ring alone carries the slope and
    // the tilt's error over its distance.
    let between = (distance > 1.0)
        .then(|| level_between(&low_kept, z, distance + 1.5))
        .flatten();
    if let Some((zp, _)) = between {
        z = zp;
    }
    let mad = percentile(zs.iter().map(|v| (v - z).abs()).collect(), 0.5).unwrap_or(0.0);
    // Range noise on the ground returns and their scatter; the surface in between (a slope
    // or the tilt's own sigma, a few cm per metre), and beyond a metre the nearest ground
    // seen may be the other side of a kerb.
    let tilt = if lean.is_some() {
        GROUND_LEAN_SIGMA
    } else {
        UNKNOWN_LEAN
    };
    let kerb = if distance > 1.0 {
        0.08
    } else if raised {
        0.03
    } else {
        0.0
    };
    let sigma = match between {
        // The plane's own sigma, and a surface that bends between the rings (1 cm a metre).
        Some((_, sigma_plane)) => (RANGE_NOISE_M / 4.0)
            .hypot(sigma_plane)
            .hypot(0.01 * distance)
            .hypot(kerb / 2.0),
        None => (RANGE_NOISE_M / 2.0)
            .hypot(1.4826 * mad / (nearest.len() as f64).sqrt())
            .hypot(tilt * distance)
            .hypot(kerb),
    };
    Some(Foot { z, sigma, distance })
}

/// The height at the axis (0, 0) of a plane through the returns of one level (within 7 cm
/// of `z0`, `reach` m around) when they lie on both sides of it, with its sigma: an
/// interpolation, not a reach outward. None when they lie to one side or are too few.
fn level_between(around: &[(f64, f64, f64)], z0: f64, reach: f64) -> Option<(f64, f64)> {
    let on: Vec<&(f64, f64, f64)> = around
        .iter()
        .filter(|a| (a.2 - z0).abs() < 0.07 && a.0.hypot(a.1) < reach)
        .collect();
    if on.len() < 8 {
        return None;
    }
    // On both sides: some of them lie well behind the axis, seen from their mean.
    let n = on.len() as f64;
    let (mx, my) = (
        on.iter().map(|a| a.0).sum::<f64>() / n,
        on.iter().map(|a| a.1).sum::<f64>() / n,
    );
    let dir = nalgebra::Vector2::new(mx, my).try_normalize(1e-6)?;
    let behind = on
        .iter()
        .filter(|a| a.0 * dir.x + a.1 * dir.y < -0.5)
        .count();
    if behind < 3 {
        return None;
    }
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for a in &on {
        let row = Vector3::new(1.0, a.0, a.1);
        ata += row * row.transpose();
        atb += row * a.2;
    }
    let k = ata.lu().solve(&atb)?;
    let ss: f64 = on
        .iter()
        .map(|a| (a.2 - k.x - k.y * a.0 - k.z * a.1).powi(2))
        .sum();
    let s2 = ss / (n - 3.0).max(1.0);
    let var0 = ata.try_inverse()?[(0, 0)] * s2;
    // A plane that tilts more than a ramp's 10% is two surfaces, not one.
    (k.y.hypot(k.z) < 0.1 && k.x.is_finite()).then(|| (k.x, var0.max(0.0).sqrt()))
}

/// One-sigma of the lean taken from the ground plane (roads slope by a percent or two), m/m.
pub(super) const GROUND_LEAN_SIGMA: f64 = 0.02;

/// The lean of an upright pole in the sensor's frame, (ax, ay) metres per metre, from the
/// ground plane around the sensor (the largest level surface within 4–25 m): a tilted sensor
/// leans every pole and wall alike, and a pole's own few points tell it poorly.
pub(super) fn ground_lean(
    points: &PackedPoints,
    sensor: Option<Vector3<f64>>,
) -> Option<(f64, f64)> {
    let s = sensor?;
    let cand: Vec<Vector3<f64>> = points
        .points
        .iter()
        .map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .filter(|q| {
            let d = (q.xy() - s.xy()).norm();
            (4.0..25.0).contains(&d) && q.z < s.z - 1.0
        })
        .collect();
    if cand.len() < 50 {
        return None;
    }
    let step = cand.len().div_ceil(3000);
    let q: Vec<Vector3<f64>> = cand.into_iter().step_by(step).collect();
    let mut rng = 0x2f8b_5c3a_71d4_e069u64;
    let mut best: Option<(usize, Vector3<f64>, Vector3<f64>)> = None;
    for _ in 0..200 {
        let pick = |rng: &mut u64| q[(next(rng) % q.len() as u64) as usize];
        let (a, b, c) = (pick(&mut rng), pick(&mut rng), pick(&mut rng));
        let Some(n) = (b - a).cross(&(c - a)).try_normalize(1e-9) else {
            continue;
        };
        if n.z.abs() < 0.985 {
            continue; // steeper than 10°: not the ground
        }
        let count = q.iter().filter(|p| (*p - a).dot(&n).abs() < 0.03).count();
        if best.as_ref().is_none_or(|(m, _, _)| count > *m) {
            best = Some((count, a, n));
        }
    }
    let (count, a, n) = best?;
    if count < 30 {
        return None;
    }
    // Least squares z = k + b x + c y on the inliers.
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for p in q.iter().filter(|p| (*p - a).dot(&n).abs() < 0.03) {
        let row = Vector3::new(1.0, p.x - s.x, p.y - s.y);
        ata += row * row.transpose();
        atb += row * p.z;
    }
    let k = ata.lu().solve(&atb)?;
    let (ax, ay) = (-k.y, -k.z);
    (ax.hypot(ay) < 0.1 && ax.is_finite() && ay.is_finite()).then_some((ax, ay))
}

/// Combines an object's own lean (with its variance per axis) with the ground's: the
/// weighted mean and its variance.
pub(super) fn combine_lean(
    own: (f64, f64),
    var_own: f64,
    ground: Option<(f64, f64)>,
) -> ((f64, f64), f64) {
    match ground {
        Some(g) => {
            let (wo, wg) = (1.0 / var_own.max(1e-12), 1.0 / GROUND_LEAN_SIGMA.powi(2));
            let w = wo + wg;
            (
                ((own.0 * wo + g.0 * wg) / w, (own.1 * wo + g.1 * wg) / w),
                1.0 / w,
            )
        }
        None => (own, var_own),
    }
}
