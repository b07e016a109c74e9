//! The dissertation's 12-parameter affine model (its eq. 13, T = (AᵀA)⁻¹AᵀB), solved per
//! ENU axis by weighted least squares with SVD about the LiDAR centroid.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use super::{
    FitError, Observation, Transform, check_spread, least_squares, principal_spreads,
    weighted_centroid,
};

pub(super) fn solve(obs: &[Observation]) -> Result<Transform, FitError> {
    let spreads = principal_spreads(obs, |_| 1.0)?;
    let condition = check_spread(&spreads, 3, |spread_m| FitError::Coplanar { spread_m })?;
    let (centroid, _) = weighted_centroid(obs.iter().map(|o| (o.point_in_lidar, 1.0)));

    let mut linear = Matrix3::zeros();
    let mut translation = Vector3::zeros();
    for axis in 0..3 {
        let weight = |o: &Observation| if axis < 2 { o.weight_h } else { o.weight_v };
        let mut design = DMatrix::zeros(obs.len(), 4);
        let mut rhs = DVector::zeros(obs.len());
        for (i, o) in obs.iter().enumerate() {
            let w = weight(o).sqrt();
            let x = o.point_in_lidar - centroid;
            for c in 0..3 {
                design[(i, c)] = w * x[c];
            }
            design[(i, 3)] = w;
            rhs[i] = w * o.point_in_enu[axis];
        }
        let sol = least_squares(design, &rhs, 1e-14, "affine fit")?;
        for c in 0..3 {
            linear[(axis, c)] = sol[c];
        }
        // Undo the centring: enu = A(x − c) + b = A x + (b − A c).
        translation[axis] = sol[3];
    }
    translation -= linear * centroid;
    let det = linear.determinant();
    Ok(Transform {
        enu_from_lidar: Transform::from_parts(linear, translation),
        scale: det.abs().cbrt(),
        condition_number: condition,
    })
}
