//! Rigid and similarity fits: weighted Umeyama (Kabsch with scale) with a reflection guard,
//! refined by Gauss-Newton when horizontal and vertical weights differ (Umeyama is exact
//! only for one weight per pair).

use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Vector3};

use super::{
    FitError, Observation, Transform, check_spread, least_squares, principal_spreads, svd3,
    weighted_centroid,
};

const MAX_ITERATIONS: usize = 50;

pub(super) fn solve(obs: &[Observation], with_scale: bool) -> Result<Transform, FitError> {
    // One weight per pair for the closed form: the mean of its three axis weights.
    let iso = |o: &Observation| (2.0 * o.weight_h + o.weight_v) / 3.0;
    let spreads = principal_spreads(obs, iso)?;
    let condition = check_spread(&spreads, 2, |spread_m| FitError::Collinear { spread_m })?;

    let (mu_lidar, total) = weighted_centroid(obs.iter().map(|o| (o.point_in_lidar, iso(o))));
    let (mu_enu, _) = weighted_centroid(obs.iter().map(|o| (o.point_in_enu, iso(o))));
    let mut cross = Matrix3::zeros();
    let mut var_lidar = 0.0;
    for o in obs {
        let x = o.point_in_lidar - mu_lidar;
        let y = o.point_in_enu - mu_enu;
        cross += iso(o) * y * x.transpose();
        var_lidar += iso(o) * x.norm_squared();
    }
    cross /= total;
    var_lidar /= total;

    let (u, singular_values, v_t) = svd3(&cross, "rotation fit")?;
    // Reflection guard: a proper rotation even when the best orthogonal fit is a mirror.
    let d = (u * v_t).determinant().signum();
    let guard = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d));
    let mut rotation = polish(u * guard * v_t, &cross);
    let mut scale = if with_scale {
        (singular_values.component_mul(&Vector3::new(1.0, 1.0, d))).sum() / var_lidar
    } else {
        1.0
    };
    let mut offset = mu_enu - scale * rotation * mu_lidar;

    let anisotropic = obs
        .iter()
        .any(|o| (o.weight_h - o.weight_v).abs() > 1e-12 * o.weight_h);
    if anisotropic {
        refine(
            obs,
            with_scale,
            mu_lidar,
            &mut rotation,
            &mut scale,
            &mut offset,
        )?;
    }

    Ok(Transform {
        enu_from_lidar: Transform::from_parts(scale * rotation, offset),
        scale,
        condition_number: condition,
    })
}

/// One Newton step on tr(Rᵀ·C) about the SVD's rotation. The iterative SVD leaves Rᵀ·C
/// asymmetric by ~1e-11 (a 1e-9 m pose error 50 m out); at the optimum it is symmetric,
/// and this step restores that to rounding. A step that would not be a small correction
/// (a degenerate or mirrored optimum) is not taken.
fn polish(rotation: Matrix3<f64>, cross: &Matrix3<f64>) -> Matrix3<f64> {
    let k = rotation.transpose() * cross;
    let g = Vector3::new(
        k[(1, 2)] - k[(2, 1)],
        k[(2, 0)] - k[(0, 2)],
        k[(0, 1)] - k[(1, 0)],
    );
    let hessian = 0.5 * (k + k.transpose()) - Matrix3::identity() * k.trace();
    match hessian.try_inverse() {
        Some(inv) => {
            let delta = inv * g;
            if delta.iter().all(|v| v.is_finite()) && delta.norm() < 1e-6 {
                rotation * Rotation3::new(delta).matrix()
            } else {
                rotation
            }
        }
        None => rotation,
    }
}

/// Gauss-Newton on Σ (rᵢᵀ Wᵢ rᵢ), rᵢ = s·R·xᵢ + t − yᵢ, Wᵢ = diag(w_h, w_h, w_v). The step
/// (rotation vector, translation, log scale) is solved by SVD on the weighted Jacobian.
fn refine(
    obs: &[Observation],
    with_scale: bool,
    mu_lidar: Vector3<f64>,
    rotation: &mut Matrix3<f64>,
    scale: &mut f64,
    offset: &mut Vector3<f64>,
) -> Result<(), FitError> {
    let n_params = if with_scale { 7 } else { 6 };
    // Parametrise the translation about the LiDAR centroid so the columns are balanced.
    let mut t_c = *offset + *scale * *rotation * mu_lidar;
    let cost = |rotation: &Matrix3<f64>, scale: f64, t_c: &Vector3<f64>| -> f64 {
        obs.iter()
            .map(|o| {
                let r = scale * rotation * (o.point_in_lidar - mu_lidar) + t_c - o.point_in_enu;
                o.weight_h * (r.x * r.x + r.y * r.y) + o.weight_v * r.z * r.z
            })
            .sum()
    };
    let mut current = cost(rotation, *scale, &t_c);
    for _ in 0..MAX_ITERATIONS {
        // The normal equations JᵀWJ δ = −JᵀWr, accumulated pair by pair (O(n), no 3n × 7
        // matrix), solved by a bounded SVD of the 7 × 7 (or 6 × 6) system.
        let mut jtj = DMatrix::<f64>::zeros(n_params, n_params);
        let mut jtr = DVector::<f64>::zeros(n_params);
        for o in obs {
            let srx = *scale * *rotation * (o.point_in_lidar - mu_lidar);
            let r = srx + t_c - o.point_in_enu;
            let w = [o.weight_h, o.weight_h, o.weight_v];
            // ∂r/∂δθ = −[s·R·x]×
            let skew = -srx.cross_matrix();
            for k in 0..3 {
                let mut row = [0.0; 7];
                for c in 0..3 {
                    row[c] = skew[(k, c)];
                }
                row[3 + k] = 1.0;
                if with_scale {
                    row[6] = srx[k];
                }
                for a in 0..n_params {
                    jtr[a] -= w[k] * row[a] * r[k];
                    for b in 0..n_params {
                        jtj[(a, b)] += w[k] * row[a] * row[b];
                    }
                }
            }
        }
        let step = least_squares(jtj, &jtr, 1e-15, "weighted rotation fit")?;
        // Damped: a step that does not lower the weighted cost is halved, so one wild
        // pair cannot make the iteration run away (to an infinite scale, then NaN).
        let mut accepted = None;
        let mut factor = 1.0;
        for _ in 0..40 {
            let d_theta = factor * Vector3::new(step[0], step[1], step[2]);
            let r_new = Rotation3::new(d_theta).matrix() * *rotation;
            let t_new = t_c + factor * Vector3::new(step[3], step[4], step[5]);
            let s_new = if with_scale {
                *scale * (factor * step[6]).exp()
            } else {
                *scale
            };
            let c = cost(&r_new, s_new, &t_new);
            if c.is_finite() && s_new.is_finite() && s_new > 0.0 && c <= current {
                accepted = Some((r_new, s_new, t_new, c, d_theta));
                break;
            }
            factor *= 0.5;
        }
        let Some((r_new, s_new, t_new, c, d_theta)) = accepted else {
            break; // no step lowers the cost: at the minimum to rounding
        };
        let moved = factor * step.rows(3, 3).norm();
        *rotation = r_new;
        *scale = s_new;
        t_c = t_new;
        current = c;
        if d_theta.norm() < 1e-15 && moved < 1e-12 {
            break;
        }
    }
    // Re-orthonormalise: many small rotation products drift by an ulp or so.
    let (u, _, v_t) = svd3(rotation, "re-orthonormalisation")?;
    *rotation = u * v_t;
    *offset = t_c - *scale * *rotation * mu_lidar;
    Ok(())
}
