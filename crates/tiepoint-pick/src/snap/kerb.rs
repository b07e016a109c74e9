//! Kerb corners: two kerb edges traced along the beams, and where they meet.

use super::*;

/// A kerb corner: where the top edges of two kerb lines meet. The edges are found along
/// each ring, where consecutive returns step up by a kerb's height; two lines through them.
pub(super) fn kerb_corner(
    points: &PackedPoints,
    picked: usize,
    height: CornerHeight,
    visible: &dyn Fn(u32) -> bool,
) -> Result<Snapped, SnapError> {
    let p = pos(points, picked);
    let Some(sensor) = sensor_at(points, picked) else {
        return Err(SnapError::NotACorner {
            why: "the sensor's position is unknown".into(),
        });
    };
    // Wider than for walls: the ground rings lie half a metre or more apart.
    let idx = column(points, &p, 2.0 * CORNER_SEARCH_M, visible);
    // (ring, azimuth, position) of the low points around the click.
    let mut rows: Vec<(u32, f64, Vector3<f64>)> = idx
        .iter()
        .map(|&i| (i, pos(points, i)))
        .filter(|(_, q)| (q.z - p.z).abs() < 0.4)
        .map(|(i, q)| {
            let ring = (points.attributes(i) >> 16) & 0xff;
            let d = q - sensor;
            (ring, d.y.atan2(d.x), q)
        })
        .collect();
    rows.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    // Heights tilted back to level (the sensor's tilt is 0.1 m over 3 m, near a kerb's
    // height), then each return is road or raised side by the middle of the two levels.
    let lean = ground_lean(points, Some(sensor)).unwrap_or((0.0, 0.0));
    let level = |q: &Vector3<f64>| q.z + lean.0 * (q.x - p.x) + lean.1 * (q.y - p.y);
    let zs: Vec<f64> = rows.iter().map(|r| level(&r.2)).collect();
    let (lo, hi) = (
        percentile(zs.clone(), 0.05).unwrap_or(p.z),
        percentile(zs, 0.95).unwrap_or(p.z),
    );
    if !(0.08..=0.3).contains(&(hi - lo)) {
        return Err(SnapError::NotACorner {
            why: format!(
                "no kerb step near the click (the ground within {} m spans {:.2} m of height); click on the kerb's corner",
                2.0 * CORNER_SEARCH_M,
                hi - lo
            ),
        });
    }
    let mid = (lo + hi) / 2.0;
    // Top-edge points: where a ring passes from the road (or the kerb's face) to the raised
    // side; the raised side's trace is a circle about the sensor, and the edge crosses it
    // between the two azimuths.
    let mut edges: Vec<[f64; 2]> = Vec::new();
    for w in rows.windows(2) {
        let ((ra, aa, qa), (rb, ab, qb)) = (w[0], w[1]);
        if ra != rb || ra == crate::points::NO_RING || (ab - aa).abs() > 3.0 * AZIMUTH_STEP_RAD {
            continue;
        }
        let (up_a, up_b) = (level(&qa) > mid, level(&qb) > mid);
        if up_a != up_b {
            let top = if up_b { qb } else { qa };
            let r = (top.xy() - sensor.xy()).norm();
            let az = (aa + ab) / 2.0;
            edges.push([sensor.x + r * az.cos(), sensor.y + r * az.sin()]);
        }
    }
    // Each ring crosses each edge once (per frame): a few rings are all there is.
    const MIN_EDGE_POINTS: usize = 2;
    if edges.len() < 2 * MIN_EDGE_POINTS {
        return Err(SnapError::NotACorner {
            why: format!(
                "{} kerb edge returns near the click, a kerb corner needs {} (at {:.0} m the rings lie too far apart to show both kerb edges); pair a kerb corner nearer the sensor, or use 'nearest point' on the kerb top",
                edges.len(),
                2 * MIN_EDGE_POINTS,
                (p.xy() - sensor.xy()).norm()
            ),
        });
    }
    let mut rng = 0x5851_f42d_4c95_7f2du64;
    let first = ransac_line_n(&edges, &mut rng, MIN_EDGE_POINTS, 0.05).ok_or_else(|| {
        SnapError::NotACorner {
            why: "no straight kerb edge".into(),
        }
    })?;
    let rest: Vec<[f64; 2]> = edges
        .iter()
        .copied()
        .filter(|q| first.distance(q) > 0.1)
        .collect();
    let second = ransac_line_n(&rest, &mut rng, MIN_EDGE_POINTS, 0.05).ok_or_else(|| {
        SnapError::NotACorner {
            why: "only one kerb edge; click where two kerb lines meet".into(),
        }
    })?;
    let sin = (first.dir[0] * second.dir[1] - first.dir[1] * second.dir[0]).abs();
    if sin < 0.42 {
        return Err(SnapError::NotACorner {
            why: format!(
                "the kerb edges meet at {:.0}°; a corner needs 25° or more",
                sin.asin().to_degrees()
            ),
        });
    }
    let c = intersect(&first, &second);
    if (c[0] - p.x).hypot(c[1] - p.y) > 1.0 {
        return Err(SnapError::NotACorner {
            why: format!(
                "the kerb edges meet {:.1} m from the click; click on the kerb's corner",
                (c[0] - p.x).hypot(c[1] - p.y)
            ),
        });
    }
    // The kerb top next to the corner (the surveyed point is its top edge): the raised
    // side's returns clear of the kerb's face, levelled, brought back to the corner.
    let near_top: Vec<f64> = rows
        .iter()
        .map(|r| r.2)
        .filter(|q| {
            (q.x - c[0]).hypot(q.y - c[1]) < 1.5
                && level(q) > mid + 0.03
                && first.distance(&[q.x, q.y]) > 0.1
                && second.distance(&[q.x, q.y]) > 0.1
        })
        .map(|q| level(&q))
        .collect();
    let n_top = near_top.len().max(1) as f64;
    let z_top = percentile(near_top, 0.5)
        .map_or(p.z, |l| l - lean.0 * (c[0] - p.x) - lean.1 * (c[1] - p.y));
    let z = match height {
        CornerHeight::Clicked => p.z,
        _ => z_top,
    };
    // Each edge return is only known to within half the beam spacing along its ring.
    let range = (p.xy() - sensor.xy()).norm();
    let spacing = range * AZIMUTH_STEP_RAD;
    let spread = ((first.sigma_offset.powi(2) + second.sigma_offset.powi(2)).sqrt() / sin)
        .hypot(0.5 * spacing / sin)
        .hypot(0.01);
    Ok(Snapped {
        position: [c[0], c[1], z],
        spread_m: spread,
        sigma_v_m: RANGE_NOISE_M.hypot(0.02 / n_top.sqrt()).hypot(0.01),
        points_used: first.inliers + second.inliers,
        radius_m: None,
        how: format!(
            "kerb corner: two kerb edges ({} and {} step returns, {:.0}° apart)",
            first.inliers,
            second.inliers,
            sin.asin().to_degrees()
        ),
    })
}
