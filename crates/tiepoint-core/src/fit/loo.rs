//! Leave-one-out residuals without n refits.
//!
//! At the weighted least-squares optimum θ̂ of all pairs, the fit without pair i is one
//! Gauss-Newton step away: δᵢ = (H − JᵢᵀWᵢJᵢ)⁻¹ JᵢᵀWᵢrᵢ (H = Σ JᵀWJ, rᵢ the residual, the
//! gradient of the full cost being zero), and pair i's leave-one-out residual is rᵢ + Jᵢδᵢ.
//! For the affine model, linear, that step is exact (the hat-matrix identity
//! rᵢ / (1 − hᵢᵢ) per axis); for rigid and similarity it leaves an error of second order in
//! the pose change one pair makes, far below a millimetre with the pair counts it is used
//! for (a test holds it to the refits). A pair whose removal leaves the others degenerate
//! gets `None`, and the caller refits it.

use nalgebra::{Matrix3, Matrix4, SMatrix, SVector, Vector3};

use super::{FitError, Model, Observation, SCALE_RANGE, Transform, check_spread};

/// Each observation's leave-one-out residual (transformed LiDAR point minus reference, ENU
/// m), or `None` where the step cannot be taken; `None` altogether for models without a
/// closed form here (horizontal).
pub fn leave_one_out_residuals(
    model: Model,
    obs: &[Observation],
    t: &Transform,
) -> Option<Vec<Option<Vector3<f64>>>> {
    match model {
        Model::Rigid => Some(rotation_updates::<6>(obs, t)),
        Model::Similarity => Some(rotation_updates::<7>(obs, t)),
        Model::Affine => Some(affine_updates(obs, t)),
        Model::Horizontal => None,
    }
}

fn residual(t: &Transform, o: &Observation) -> Vector3<f64> {
    t.apply(&o.point_in_lidar) - o.point_in_enu
}

/// Whether the LiDAR points without pair `i` still pass the solver's own spread check
/// (`dims` principal directions, weights `weight`): the others on a line (or, for affine, in
/// a plane) make the refit fail, and the closed form must not answer for it.
struct Spreads {
    centre: Vector3<f64>,
    s0: f64,
    s1: Vector3<f64>,
    s2: Matrix3<f64>,
    dims: usize,
}

impl Spreads {
    fn new(obs: &[Observation], weight: impl Fn(&Observation) -> f64, dims: usize) -> Self {
        let centre = centroid(obs);
        let (mut s0, mut s1, mut s2) = (0.0, Vector3::zeros(), Matrix3::zeros());
        for o in obs {
            let (w, x) = (weight(o), o.point_in_lidar - centre);
            s0 += w;
            s1 += w * x;
            s2 += w * x * x.transpose();
        }
        Self {
            centre,
            s0,
            s1,
            s2,
            dims,
        }
    }

    fn usable_without(&self, o: &Observation, w: f64) -> bool {
        let x = o.point_in_lidar - self.centre;
        let s0 = self.s0 - w;
        if s0.is_nan() || s0 <= 0.0 {
            return false;
        }
        let mean = (self.s1 - w * x) / s0;
        let cov = (self.s2 - w * x * x.transpose()) / s0 - mean * mean.transpose();
        let Some(e) = cov.try_symmetric_eigen(f64::EPSILON, super::MAX_SOLVER_ITERATIONS) else {
            return false;
        };
        let mut s: Vec<f64> = e.eigenvalues.iter().map(|v| v.max(0.0).sqrt()).collect();
        s.sort_by(|a, b| b.total_cmp(a));
        check_spread(&Vector3::new(s[0], s[1], s[2]), self.dims, |spread_m| {
            FitError::Collinear { spread_m }
        })
        .is_ok()
    }
}

fn centroid(obs: &[Observation]) -> Vector3<f64> {
    obs.iter().map(|o| o.point_in_lidar).sum::<Vector3<f64>>() / obs.len().max(1) as f64
}

/// Rigid (N = 6: rotation vector, translation) and similarity (N = 7: and log scale), the
/// translation about the LiDAR centroid so the columns are balanced.
fn rotation_updates<const N: usize>(
    obs: &[Observation],
    t: &Transform,
) -> Vec<Option<Vector3<f64>>> {
    // The closed form's weights are the solver's: Umeyama's mean of the axis weights for its
    // spread check, the axis weights themselves for the step.
    let iso = |o: &Observation| (2.0 * o.weight_h + o.weight_v) / 3.0;
    let linear: Matrix3<f64> = t.enu_from_lidar.fixed_view::<3, 3>(0, 0).into_owned();
    let mu = centroid(obs);
    let jacobian = |o: &Observation| -> SMatrix<f64, 3, N> {
        let srx = linear * (o.point_in_lidar - mu);
        let skew = -srx.cross_matrix();
        let mut j = SMatrix::<f64, 3, N>::zeros();
        for k in 0..3 {
            for c in 0..3 {
                j[(k, c)] = skew[(k, c)];
            }
            j[(k, 3 + k)] = 1.0;
            if N == 7 {
                j[(k, N - 1)] = srx[k];
            }
        }
        j
    };
    let weight =
        |o: &Observation| Matrix3::from_diagonal(&Vector3::new(o.weight_h, o.weight_h, o.weight_v));
    let mut h = SMatrix::<f64, N, N>::zeros();
    for o in obs {
        let j = jacobian(o);
        h += j.transpose() * weight(o) * j;
    }
    let scale = h.diagonal().max();
    let spreads = Spreads::new(obs, iso, 2);
    obs.iter()
        .map(|o| {
            if !spreads.usable_without(o, iso(o)) {
                return None;
            }
            let j = jacobian(o);
            let w = weight(o);
            let r = residual(t, o);
            let without = h - j.transpose() * w * j;
            let chol = without.cholesky()?;
            // Nearly singular without this pair (the others on a line): refit instead.
            let pivots = chol.l_dirty().diagonal();
            if pivots.iter().any(|p| {
                !matches!(
                    (p * p).partial_cmp(&(1e-12 * scale)),
                    Some(std::cmp::Ordering::Greater)
                )
            }) {
                return None;
            }
            let step: SVector<f64, N> = chol.solve(&(j.transpose() * w * r));
            // A similarity whose scale leaves the plausible range without this pair: the
            // refit says so.
            if N == 7 && !SCALE_RANGE.contains(&(t.scale * step[N - 1].exp())) {
                return None;
            }
            let loo = r + j * step;
            loo.iter().all(|v| v.is_finite()).then_some(loo)
        })
        .collect()
}

/// Affine: per ENU axis a weighted linear regression on (x − c, 1); the leave-one-out
/// residual is the residual over 1 − the pair's leverage.
fn affine_updates(obs: &[Observation], t: &Transform) -> Vec<Option<Vector3<f64>>> {
    let c = centroid(obs);
    let row = |o: &Observation| {
        let x = o.point_in_lidar - c;
        nalgebra::Vector4::new(x.x, x.y, x.z, 1.0)
    };
    let weight = |o: &Observation, axis: usize| if axis < 2 { o.weight_h } else { o.weight_v };
    let spreads = Spreads::new(obs, |_| 1.0, 3);
    let inverses: Vec<Option<Matrix4<f64>>> = (0..3)
        .map(|axis| {
            let mut m = Matrix4::zeros();
            for o in obs {
                let d = row(o);
                m += weight(o, axis) * d * d.transpose();
            }
            m.try_inverse()
        })
        .collect();
    obs.iter()
        .map(|o| {
            if !spreads.usable_without(o, 1.0) {
                return None;
            }
            let r = residual(t, o);
            let d = row(o);
            let mut loo = Vector3::zeros();
            for axis in 0..3 {
                let inv = inverses[axis]?;
                let leverage = weight(o, axis) * (d.transpose() * inv * d)[(0, 0)];
                // A pair the fit rests on alone (leverage 1): refit instead.
                if !matches!(
                    (1.0 - leverage).partial_cmp(&1e-9),
                    Some(std::cmp::Ordering::Greater)
                ) {
                    return None;
                }
                loo[axis] = r[axis] / (1.0 - leverage);
            }
            loo.iter().all(|v| v.is_finite()).then_some(loo)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::{SolveOptions, solve};
    use nalgebra::Rotation3;

    /// `n` roadside-like pairs (6–66 m, heights over 2 m) with 1 cm scatter, one 1.5 m blunder.
    fn observations(n: usize, weight_h: f64, weight_v: f64) -> Vec<Observation> {
        let r = Rotation3::from_euler_angles(0.02, -0.03, 2.1);
        let t = Vector3::new(12.0, -7.0, 3.0);
        (0..n)
            .map(|i| {
                let a = i as f64 * 2.399_963;
                let d = 6.0 + 60.0 * ((i as f64 + 0.5) / n as f64).sqrt();
                let x = Vector3::new(d * a.cos(), d * a.sin(), -2.7 + 0.5 * (i % 5) as f64);
                let wobble = Vector3::new((a * 7.0).sin(), (a * 11.0).cos(), (a * 13.0).sin());
                let blunder = if i == 7 {
                    Vector3::new(1.5, -0.4, 0.2)
                } else {
                    Vector3::zeros()
                };
                Observation {
                    point_in_lidar: x,
                    point_in_enu: r * x + t + wobble * 0.01 + blunder,
                    has_height: true,
                    weight_h,
                    weight_v,
                }
            })
            .collect()
    }

    #[test]
    fn closed_form_leave_one_out_matches_the_refits() {
        for model in [Model::Rigid, Model::Similarity, Model::Affine] {
            for (wh, wv) in [(1.0, 1.0), (0.0085f64.powi(-2), 0.012f64.powi(-2))] {
                let obs = observations(40, wh, wv);
                let full = solve(model, &obs, &SolveOptions::default()).unwrap();
                let fast = leave_one_out_residuals(model, &obs, &full).unwrap();
                let mut worst: f64 = 0.0;
                for (k, got) in fast.iter().enumerate() {
                    let others: Vec<Observation> = obs
                        .iter()
                        .enumerate()
                        .filter(|&(j, _)| j != k)
                        .map(|(_, o)| *o)
                        .collect();
                    let refit = solve(model, &others, &SolveOptions::default()).unwrap();
                    let exact = residual(&refit, &obs[k]);
                    let got = got.expect("a closed form for every pair");
                    worst = worst.max((got - exact).norm());
                }
                // With a 1.5 m blunder among 40 pairs the single step stays within 5 µm of the
                // refits (measured); linear affine is exact to rounding.
                let allowed = if model == Model::Affine { 1e-9 } else { 2e-5 };
                assert!(worst < allowed, "{model}: {worst:e} m from the refits");
            }
        }
    }

    #[test]
    fn a_pair_the_others_cannot_do_without_is_left_to_a_refit() {
        // All but one on a line: without it the rotation about the line is unknown.
        let mut obs = observations(40, 1.0, 1.0);
        // 1 mm across the line: under the solver's 5 mm spread, so its refit fails.
        for (i, o) in obs.iter_mut().enumerate().skip(1) {
            let across = 0.001 * (i as f64 * 1.7).sin();
            o.point_in_lidar = Vector3::new(5.0 + i as f64, across, -2.0 + across);
            o.point_in_enu = o.point_in_lidar;
        }
        obs[0].point_in_lidar = Vector3::new(10.0, 8.0, 1.0);
        obs[0].point_in_enu = obs[0].point_in_lidar;
        let full = solve(Model::Rigid, &obs, &SolveOptions::default()).unwrap();
        let fast = leave_one_out_residuals(Model::Rigid, &obs, &full).unwrap();
        assert!(fast[0].is_none());
        assert!(fast[1..].iter().all(Option::is_some));
    }
}
