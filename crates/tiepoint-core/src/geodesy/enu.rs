use nalgebra::{Matrix3, Matrix4, Vector3};

use super::ecef::sin_cos_deg;
use super::{Geodetic, ecef_from_geodetic, geodetic_from_ecef};

/// A local East-North-Up frame tangent to the WGS 84 ellipsoid at an origin, built once
/// (origin ECEF and rotation precomputed), like GeographicLib's `LocalCartesian`.
///
/// Fitting happens here: ECEF coordinates (~6e6 m) are badly conditioned for least squares
/// and meaningless to read, ENU metres are neither.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalFrame {
    origin: Geodetic,
    origin_in_ecef: Vector3<f64>,
    enu_from_ecef: Matrix3<f64>,
}

impl LocalFrame {
    /// The ENU frame tangent at `origin`.
    pub fn new(origin: Geodetic) -> Self {
        let (sin_lat, cos_lat) = sin_cos_deg(origin.lat_deg);
        let (sin_lon, cos_lon) = sin_cos_deg(origin.lon_deg);
        #[rustfmt::skip]
        let enu_from_ecef = Matrix3::new(
            -sin_lon,            cos_lon,           0.0,
            -sin_lat * cos_lon, -sin_lat * sin_lon, cos_lat,
             cos_lat * cos_lon,  cos_lat * sin_lon, sin_lat,
        );
        Self {
            origin,
            origin_in_ecef: ecef_from_geodetic(&origin),
            enu_from_ecef,
        }
    }

    /// The frame's origin.
    pub fn origin(&self) -> Geodetic {
        self.origin
    }

    /// The origin in ECEF, m.
    pub fn origin_in_ecef(&self) -> Vector3<f64> {
        self.origin_in_ecef
    }

    /// The rotation taking ECEF direction vectors to ENU.
    pub fn enu_from_ecef_rotation(&self) -> Matrix3<f64> {
        self.enu_from_ecef
    }

    /// ECEF position → ENU position in this frame.
    pub fn enu_from_ecef(&self, point_in_ecef: &Vector3<f64>) -> Vector3<f64> {
        self.enu_from_ecef * (point_in_ecef - self.origin_in_ecef)
    }

    /// ENU position in this frame → ECEF position.
    pub fn ecef_from_enu(&self, point_in_enu: &Vector3<f64>) -> Vector3<f64> {
        self.enu_from_ecef.transpose() * point_in_enu + self.origin_in_ecef
    }

    /// Geodetic position → ENU in this frame, m.
    pub fn forward(&self, p: &Geodetic) -> Vector3<f64> {
        self.enu_from_ecef(&ecef_from_geodetic(p))
    }

    /// ENU position in this frame (m) → geodetic position.
    pub fn reverse(&self, point_in_enu: &Vector3<f64>) -> Geodetic {
        geodetic_from_ecef(&self.ecef_from_enu(point_in_enu))
    }

    /// The 4×4 homogeneous transform taking ENU positions to ECEF (column vectors).
    pub fn ecef_from_enu_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&self.enu_from_ecef.transpose());
        m.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&self.origin_in_ecef);
        m
    }

    /// The inverse of [`Self::ecef_from_enu_matrix`], in closed form (a rotation and a
    /// translation: no matrix inversion that could fail).
    pub fn enu_from_ecef_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&self.enu_from_ecef);
        m.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&(-self.enu_from_ecef * self.origin_in_ecef));
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn up_is_up_and_round_trip() {
        let frame = LocalFrame::new(Geodetic::lat_lon_h(39.5296, -119.8138, 1370.0));
        let up = frame.forward(&Geodetic::lat_lon_h(39.5296, -119.8138, 1380.0));
        assert!((up - Vector3::new(0.0, 0.0, 10.0)).norm() < 1e-8);
        let p = Vector3::new(31.5, -12.25, 3.0);
        let back = frame.enu_from_ecef(&frame.ecef_from_enu(&p));
        assert!((back - p).norm() < 1e-9);
        let m = frame.ecef_from_enu_matrix();
        let via_matrix = m.transform_point(&p.into()).coords;
        assert!((via_matrix - frame.ecef_from_enu(&p)).norm() < 1e-8);
    }
}
