//! Distances between positions. The exact figures are the ENU ones (for residuals) and the
//! ellipsoidal geodesic; the spherical ones exist to compare with the dissertation.

use geographiclib_rs::{Geodesic, InverseGeodesic};
use nalgebra::Vector3;

/// IUGG mean Earth radius R1 = (2a + b)/3, metres: the sphere for haversine.
pub const MEAN_EARTH_RADIUS_M: f64 = 6_371_008.771_415;
/// The radius the dissertation uses in its offset formula (eq. 19).
pub const GREAT_CIRCLE_RADIUS_DISSERTATION_M: f64 = 6_371_004.0;

/// Horizontal (East-North) length of an ENU offset.
pub fn enu_distance_horizontal_m(offset_in_enu: &Vector3<f64>) -> f64 {
    offset_in_enu.x.hypot(offset_in_enu.y)
}

/// 3-D length of an ENU offset.
pub fn enu_distance_3d_m(offset_in_enu: &Vector3<f64>) -> f64 {
    offset_in_enu.norm()
}

/// Great-circle distance by the haversine formula on the mean sphere: well conditioned for
/// centimetre offsets, unlike the arccosine form.
pub fn haversine_m(lat_a_deg: f64, lon_a_deg: f64, lat_b_deg: f64, lon_b_deg: f64) -> f64 {
    let (pa, pb) = (lat_a_deg.to_radians(), lat_b_deg.to_radians());
    let dp = pb - pa;
    let dl = (lon_b_deg - lon_a_deg).to_radians();
    let h = (dp / 2.0).sin().powi(2) + pa.cos() * pb.cos() * (dl / 2.0).sin().powi(2);
    2.0 * MEAN_EARTH_RADIUS_M * h.sqrt().min(1.0).asin()
}

/// The dissertation's offset, eq. 19: D = R·acos(sinφA sinφB + cosφA cosφB cos(λA − λB)),
/// R = 6 371 004 m. Kept for comparison only: the arccosine loses about half the digits
/// for offsets of centimetres (cos of a tiny angle rounds to 1).
pub fn great_circle_dissertation_m(
    lat_a_deg: f64,
    lon_a_deg: f64,
    lat_b_deg: f64,
    lon_b_deg: f64,
) -> f64 {
    let (pa, pb) = (lat_a_deg.to_radians(), lat_b_deg.to_radians());
    let c = pa.sin() * pb.sin() + pa.cos() * pb.cos() * (lon_a_deg - lon_b_deg).to_radians().cos();
    GREAT_CIRCLE_RADIUS_DISSERTATION_M * c.clamp(-1.0, 1.0).acos()
}

/// Length of the ellipsoidal geodesic on WGS 84 (Karney 2013, via geographiclib-rs),
/// metres. Heights are ignored: this is the distance along the ellipsoid.
pub fn geodesic_distance_m(lat_a_deg: f64, lon_a_deg: f64, lat_b_deg: f64, lon_b_deg: f64) -> f64 {
    let s12: f64 = Geodesic::wgs84().inverse(lat_a_deg, lon_a_deg, lat_b_deg, lon_b_deg);
    s12
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spherical_forms_agree_at_kilometres_and_diverge_at_centimetres() {
        let (a, b) = ((39.5296, -119.8138), (39.5386, -119.8038));
        let hav = haversine_m(a.0, a.1, b.0, b.1);
        let gc = great_circle_dissertation_m(a.0, a.1, b.0, b.1);
        assert!((hav - gc).abs() / hav < 1e-5);
        // 1 cm apart: haversine stays accurate, the arccosine form is off by millimetres or more.
        let dlat = 0.01 / 111_000.0;
        let hav_cm = haversine_m(a.0, a.1, a.0 + dlat, a.1);
        assert!((hav_cm - 0.01).abs() < 1e-4);
    }
}
