//! The sensor's pose read off a fitted `enu_from_lidar`.
//!
//! Conventions (also in docs/reference.md):
//! - The attitude is relative to the local level at the sensor itself: the ENU frame whose
//!   origin is the LiDAR origin (not the fit's frame origin, whose axes differ by the
//!   meridian convergence, ~1e-5° per metre of distance).
//! - roll, pitch, yaw: `R_enu_from_lidar = Rz(yaw)·Ry(pitch)·Rx(roll)`, right-handed, angles
//!   in degrees. yaw is the angle of the LiDAR +x axis from East, counter-clockwise (towards
//!   North), in (−180, 180]; pitch about the rotated y axis, roll about the LiDAR x axis.
//! - heading: compass bearing of the LiDAR +y axis (the Velodyne's 0° azimuth, away from the
//!   cable) projected on the horizontal, clockwise from true North, in [0, 360).

use nalgebra::{Matrix3, Matrix4, Vector3};
use serde::{Deserialize, Serialize};

use crate::geodesy::{Geodetic, LocalFrame};

/// The sensor's position and attitude (conventions in the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorPose {
    /// Latitude of the LiDAR origin, WGS 84 degrees.
    pub lat_deg: f64,
    /// Longitude of the LiDAR origin, WGS 84 degrees.
    pub lon_deg: f64,
    /// Ellipsoidal height of the LiDAR origin, m.
    pub h_m: f64,
    /// Rotation about the LiDAR x axis, degrees.
    pub roll_deg: f64,
    /// Rotation about the rotated y axis, degrees.
    pub pitch_deg: f64,
    /// Angle of the LiDAR +x axis from East, counter-clockwise, degrees in (−180, 180].
    pub yaw_deg: f64,
    /// Compass bearing of the LiDAR +y axis, clockwise from true North, degrees in [0, 360).
    pub heading_deg: f64,
}

impl SensorPose {
    /// Pose of the LiDAR origin and axes; for similarity and affine fits the rotation is the
    /// one nearest to the linear part (polar decomposition).
    pub fn from_enu_from_lidar(frame: &LocalFrame, enu_from_lidar: &Matrix4<f64>) -> Self {
        let origin_in_enu: Vector3<f64> = enu_from_lidar.fixed_view::<3, 1>(0, 3).into();
        let position = frame.reverse(&origin_in_enu);
        let rotation_in_fit_frame =
            nearest_rotation(&enu_from_lidar.fixed_view::<3, 3>(0, 0).into());
        let at_sensor = LocalFrame::new(position);
        let rotation = at_sensor.enu_from_ecef_rotation()
            * frame.enu_from_ecef_rotation().transpose()
            * rotation_in_fit_frame;
        let (roll, pitch, yaw) = roll_pitch_yaw(&rotation);
        let y_axis = rotation.column(1);
        let heading = y_axis.x.atan2(y_axis.y).to_degrees().rem_euclid(360.0);
        Self {
            lat_deg: position.lat_deg,
            lon_deg: position.lon_deg,
            h_m: position.h_m,
            roll_deg: roll.to_degrees(),
            pitch_deg: pitch.to_degrees(),
            yaw_deg: yaw.to_degrees(),
            heading_deg: if heading >= 360.0 { 0.0 } else { heading },
        }
    }

    /// The LiDAR origin as a geodetic position.
    pub fn position(&self) -> Geodetic {
        Geodetic::lat_lon_h(self.lat_deg, self.lon_deg, self.h_m)
    }
}

/// (roll, pitch, yaw) in radians with R = Rz(yaw)·Ry(pitch)·Rx(roll).
pub fn roll_pitch_yaw(r: &Matrix3<f64>) -> (f64, f64, f64) {
    let pitch = (-r[(2, 0)]).clamp(-1.0, 1.0).asin();
    if r[(2, 0)].abs() < 1.0 - 1e-12 {
        (
            r[(2, 1)].atan2(r[(2, 2)]),
            pitch,
            r[(1, 0)].atan2(r[(0, 0)]),
        )
    } else {
        // Gimbal lock (pitch ±90°): only roll ± yaw is defined; put it all in yaw.
        (0.0, pitch, (-r[(0, 1)]).atan2(r[(1, 1)]))
    }
}

/// R = Rz(yaw)·Ry(pitch)·Rx(roll), radians.
pub fn rotation_from_roll_pitch_yaw(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    #[rustfmt::skip]
    let m = Matrix3::new(
        cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
        sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
        -sp,     cp * sr,                cp * cr,
    );
    m
}

/// Unit quaternion [x, y, z, w] of a rotation matrix (Shepperd's method: the largest of the
/// four candidates, so it stays accurate near 180°), with w ≥ 0.
pub fn quaternion_from_rotation(r: &Matrix3<f64>) -> [f64; 4] {
    let t = r.trace();
    let q = if t > r[(0, 0)].max(r[(1, 1)]).max(r[(2, 2)]) {
        let s = (1.0 + t).sqrt() * 2.0;
        [
            (r[(2, 1)] - r[(1, 2)]) / s,
            (r[(0, 2)] - r[(2, 0)]) / s,
            (r[(1, 0)] - r[(0, 1)]) / s,
            0.25 * s,
        ]
    } else if r[(0, 0)] >= r[(1, 1)] && r[(0, 0)] >= r[(2, 2)] {
        let s = (1.0 + r[(0, 0)] - r[(1, 1)] - r[(2, 2)]).sqrt() * 2.0;
        [
            0.25 * s,
            (r[(0, 1)] + r[(1, 0)]) / s,
            (r[(0, 2)] + r[(2, 0)]) / s,
            (r[(2, 1)] - r[(1, 2)]) / s,
        ]
    } else if r[(1, 1)] >= r[(2, 2)] {
        let s = (1.0 + r[(1, 1)] - r[(0, 0)] - r[(2, 2)]).sqrt() * 2.0;
        [
            (r[(0, 1)] + r[(1, 0)]) / s,
            0.25 * s,
            (r[(1, 2)] + r[(2, 1)]) / s,
            (r[(0, 2)] - r[(2, 0)]) / s,
        ]
    } else {
        let s = (1.0 + r[(2, 2)] - r[(0, 0)] - r[(1, 1)]).sqrt() * 2.0;
        [
            (r[(0, 2)] + r[(2, 0)]) / s,
            (r[(1, 2)] + r[(2, 1)]) / s,
            0.25 * s,
            (r[(1, 0)] - r[(0, 1)]) / s,
        ]
    };
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
    q.map(|v| sign * v / n)
}

/// The rotation matrix of a unit quaternion [x, y, z, w].
pub fn rotation_from_quaternion(q: [f64; 4]) -> Matrix3<f64> {
    let [x, y, z, w] = q;
    #[rustfmt::skip]
    let m = Matrix3::new(
        1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w),       2.0 * (x * z + y * w),
        2.0 * (x * y + z * w),       1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w),
        2.0 * (x * z - y * w),       2.0 * (y * z + x * w),       1.0 - 2.0 * (x * x + y * y),
    );
    m
}

/// The proper rotation closest to `m` in the Frobenius norm. The SVD is bounded; a matrix
/// it cannot decompose (non-finite: documents are validated on reading, fits refuse such
/// input) gives the identity.
pub fn nearest_rotation(m: &Matrix3<f64>) -> Matrix3<f64> {
    match crate::fit::svd3(m, "nearest rotation") {
        Ok((u, _, v_t)) => {
            let d = (u * v_t).determinant().signum();
            u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t
        }
        Err(_) => Matrix3::identity(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_round_trip_and_heading_convention() {
        let (roll, pitch, yaw) = (0.03, -0.05, 2.5);
        let r = rotation_from_roll_pitch_yaw(roll, pitch, yaw);
        let (r2, p2, y2) = roll_pitch_yaw(&r);
        assert!(
            (r2 - roll).abs() < 1e-12 && (p2 - pitch).abs() < 1e-12 && (y2 - yaw).abs() < 1e-12
        );

        // yaw 0: +y points North → heading 0; yaw +90° (+x North, +y West) → heading 270.
        let frame = LocalFrame::new(Geodetic::lat_lon_h(39.5, -119.8, 1370.0));
        let level = |yaw_deg: f64| {
            let mut m = Matrix4::identity();
            m.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&rotation_from_roll_pitch_yaw(
                    0.0,
                    0.0,
                    f64::to_radians(yaw_deg),
                ));
            SensorPose::from_enu_from_lidar(&frame, &m)
        };
        assert!(level(0.0).heading_deg.abs() < 1e-9);
        assert!((level(90.0).heading_deg - 270.0).abs() < 1e-9);
        assert!((level(-90.0).heading_deg - 90.0).abs() < 1e-9);
        assert!((level(0.0).h_m - 1370.0).abs() < 1e-9);
    }
}
