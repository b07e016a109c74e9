//! The horizontal model for basemap pairs: E, N = s·R(yaw)·(x', y') + t; U = z' + t_U, where
//! (x', y', z') = L·(x, y, z) is the point levelled by the sensor's roll and pitch found from
//! its ground ([`crate::level`]), or the point itself when the sensor is taken as level.

use nalgebra::{Matrix3, Vector3};

use super::{FitError, Observation, SolveOptions, Transform, check_spread, principal_spreads};

pub(super) fn solve(obs: &[Observation], options: &SolveOptions) -> Result<Transform, FitError> {
    let level = options.level.unwrap_or_else(Matrix3::identity);
    let levelled: Vec<Observation> = obs
        .iter()
        .map(|o| Observation {
            point_in_lidar: level * o.point_in_lidar,
            ..*o
        })
        .collect();
    let obs = &levelled[..];
    let flat: Vec<Observation> = obs
        .iter()
        .map(|o| Observation {
            point_in_lidar: Vector3::new(o.point_in_lidar.x, o.point_in_lidar.y, 0.0),
            ..*o
        })
        .collect();
    let spreads = principal_spreads(&flat, |o| o.weight_h)?;
    check_spread(&spreads, 1, |spread_m| FitError::Coincident { spread_m })?;
    // Yaw and the shift need spread along one direction only: pairs along one kerb fit
    // as well as pairs all around, so the 2-D ratio (infinite for two pairs) says nothing.
    let condition = 1.0;

    let total: f64 = obs.iter().map(|o| o.weight_h).sum();
    let mean = |f: &dyn Fn(&Observation) -> (f64, f64)| {
        obs.iter().fold((0.0, 0.0), |acc, o| {
            let (a, b) = f(o);
            (
                acc.0 + o.weight_h * a / total,
                acc.1 + o.weight_h * b / total,
            )
        })
    };
    let mu_x = mean(&|o| (o.point_in_lidar.x, o.point_in_lidar.y));
    let mu_y = mean(&|o| (o.point_in_enu.x, o.point_in_enu.y));

    // Closed-form 2-D Procrustes: the angle from the summed dot and cross products.
    let (mut dot, mut cross, mut var) = (0.0, 0.0, 0.0);
    for o in obs {
        let (xa, xb) = (o.point_in_lidar.x - mu_x.0, o.point_in_lidar.y - mu_x.1);
        let (ya, yb) = (o.point_in_enu.x - mu_y.0, o.point_in_enu.y - mu_y.1);
        dot += o.weight_h * (xa * ya + xb * yb);
        cross += o.weight_h * (xa * yb - xb * ya);
        var += o.weight_h * (xa * xa + xb * xb);
    }
    let yaw = cross.atan2(dot);
    let scale = if options.horizontal_scale {
        dot.hypot(cross) / var
    } else {
        1.0
    };
    let (sin, cos) = yaw.sin_cos();
    let te = mu_y.0 - scale * (cos * mu_x.0 - sin * mu_x.1);
    let tn = mu_y.1 - scale * (sin * mu_x.0 + cos * mu_x.1);

    let with_height: Vec<&Observation> = obs.iter().filter(|o| o.has_height).collect();
    let tu = if with_height.is_empty() {
        options.sensor_up_m.ok_or(FitError::NoVertical)?
    } else {
        let w: f64 = with_height.iter().map(|o| o.weight_v).sum();
        with_height
            .iter()
            .map(|o| o.weight_v * (o.point_in_enu.z - o.point_in_lidar.z))
            .sum::<f64>()
            / w
    };

    #[rustfmt::skip]
    let linear = Matrix3::new(
        scale * cos, -scale * sin, 0.0,
        scale * sin,  scale * cos, 0.0,
        0.0,          0.0,         1.0,
    );
    Ok(Transform {
        enu_from_lidar: Transform::from_parts(linear * level, Vector3::new(te, tn, tu)),
        scale,
        condition_number: condition,
    })
}
