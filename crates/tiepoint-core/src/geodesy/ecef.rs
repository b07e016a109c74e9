use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::{WGS84_A, WGS84_E2};

/// A WGS 84 geodetic position: latitude and longitude in degrees, ellipsoidal height in metres.
///
/// Build it with [`Geodetic::lat_lon_h`] so that latitude and longitude cannot be swapped
/// silently at a call site.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Geodetic {
    /// Geodetic latitude, degrees, positive north.
    pub lat_deg: f64,
    /// Longitude, degrees, positive east.
    pub lon_deg: f64,
    /// Height above the WGS 84 ellipsoid, m.
    pub h_m: f64,
}

impl Geodetic {
    /// A position from latitude, longitude (degrees) and ellipsoidal height (m), in that order.
    pub const fn lat_lon_h(lat_deg: f64, lon_deg: f64, h_m: f64) -> Self {
        Self {
            lat_deg,
            lon_deg,
            h_m,
        }
    }

    /// ECEF (EPSG:4978) coordinates, m.
    pub fn to_ecef(&self) -> Vector3<f64> {
        ecef_from_geodetic(self)
    }

    /// The geodetic position of ECEF coordinates (m).
    pub fn from_ecef(point_in_ecef: &Vector3<f64>) -> Self {
        geodetic_from_ecef(point_in_ecef)
    }

    /// Whether all three values are finite.
    pub fn is_finite(&self) -> bool {
        self.lat_deg.is_finite() && self.lon_deg.is_finite() && self.h_m.is_finite()
    }
}

/// Ellipsoidal heights a roadside feature, a sensor or a frame origin can have, metres: the
/// Dead Sea shore is −430 m, the highest roads ~5,800 m; the geoid adds ±110 m.
pub const PLAUSIBLE_HEIGHT_M: std::ops::RangeInclusive<f64> = -1_000.0..=10_000.0;

/// Checks a latitude, longitude and (optional) height typed or read from a file: finite,
/// latitude within ±90°, longitude within ±180°, height within [`PLAUSIBLE_HEIGHT_M`].
/// The error is a sentence (without the file or field, which the caller adds).
pub fn check_lat_lon_h(lat_deg: f64, lon_deg: f64, h_m: Option<f64>) -> Result<(), String> {
    if !(lat_deg.is_finite() && lon_deg.is_finite() && h_m.is_none_or(f64::is_finite)) {
        return Err("a coordinate is not a finite number".into());
    }
    if !(-90.0..=90.0).contains(&lat_deg) {
        let hint = if (-90.0..=90.0).contains(&lon_deg) {
            " (are latitude and longitude swapped?)"
        } else {
            ""
        };
        return Err(format!("latitude {lat_deg}° is outside −90..90°{hint}"));
    }
    if !(-180.0..=180.0).contains(&lon_deg) {
        let hint = if (180.0..=360.0).contains(&lon_deg) {
            format!(" (west is negative: {}°?)", lon_deg - 360.0)
        } else {
            String::new()
        };
        return Err(format!("longitude {lon_deg}° is outside −180..180°{hint}"));
    }
    if let Some(h) = h_m
        && !PLAUSIBLE_HEIGHT_M.contains(&h)
    {
        return Err(format!(
            "ellipsoidal height {h} m is outside {}..{} m: not on or near the Earth's surface (metres, not millimetres or feet?)",
            PLAUSIBLE_HEIGHT_M.start(),
            PLAUSIBLE_HEIGHT_M.end()
        ));
    }
    Ok(())
}

/// sin and cos of an angle in degrees, reduced exactly to ±45° first (as GeographicLib's
/// `sincosd`): `to_radians` on a large angle costs ~1e-9 m on the ground.
pub(crate) fn sin_cos_deg(x_deg: f64) -> (f64, f64) {
    let r = x_deg % 360.0;
    let q = (r / 90.0).round();
    let (s, c) = (r - 90.0 * q).to_radians().sin_cos();
    match (q as i64).rem_euclid(4) {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// Prime vertical radius of curvature N(φ) = a / sqrt(1 − e² sin²φ).
pub(crate) fn prime_vertical_radius_m(sin_lat: f64) -> f64 {
    WGS84_A / (1.0 - WGS84_E2 * sin_lat * sin_lat).sqrt()
}

/// Geodetic → Earth-centred, Earth-fixed (EPSG:4979 → EPSG:4978), exact.
pub fn ecef_from_geodetic(p: &Geodetic) -> Vector3<f64> {
    let (sin_lat, cos_lat) = sin_cos_deg(p.lat_deg);
    let (sin_lon, cos_lon) = sin_cos_deg(p.lon_deg);
    let n = prime_vertical_radius_m(sin_lat);
    Vector3::new(
        (n + p.h_m) * cos_lat * cos_lon,
        (n + p.h_m) * cos_lat * sin_lon,
        (n * (1.0 - WGS84_E2) + p.h_m) * sin_lat,
    )
}

/// ECEF → geodetic with Vermeille's closed form (J. Geodesy 2004), followed by one Newton
/// step on the height so the round trip holds to well below a nanometre. Valid everywhere
/// outside a small region around the Earth's centre (|r| > ~43 km), which covers every
/// height a sensor can have.
pub fn geodetic_from_ecef(point_in_ecef: &Vector3<f64>) -> Geodetic {
    let (x, y, z) = (point_in_ecef.x, point_in_ecef.y, point_in_ecef.z);
    let e4 = WGS84_E2 * WGS84_E2;
    let a2 = WGS84_A * WGS84_A;
    let rho2 = x * x + y * y;
    let rho = rho2.sqrt();

    let p = rho2 / a2;
    let q = (1.0 - WGS84_E2) / a2 * z * z;
    let r = (p + q - e4) / 6.0;
    let s = e4 * p * q / (4.0 * r * r * r);
    let t = (1.0 + s + (s * (2.0 + s)).sqrt()).cbrt();
    let u = r * (1.0 + t + 1.0 / t);
    let v = (u * u + e4 * q).sqrt();
    let w = WGS84_E2 * (u + v - q) / (2.0 * v);
    let k = (u + v + w * w).sqrt() - w;
    let d = k * rho / (k + WGS84_E2);
    let dz = (d * d + z * z).sqrt();

    let lat = 2.0 * z.atan2(d + dz);
    let lon = if rho == 0.0 { 0.0 } else { y.atan2(x) };

    // Height as the distance from the foot point on the ellipsoid along the normal: the
    // differences are taken before the products, which halves the rounding error of the
    // direct ρ·cosφ + z·sinφ − a²/N form (and avoids Vermeille's (k + e² − 1)/k).
    let (sin_lat, cos_lat) = lat.sin_cos();
    let n = prime_vertical_radius_m(sin_lat);
    let h = (rho - n * cos_lat) * cos_lat + (z - n * (1.0 - WGS84_E2) * sin_lat) * sin_lat;

    Geodetic::lat_lon_h(lat.to_degrees(), lon.to_degrees(), h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equator_and_poles() {
        let e = ecef_from_geodetic(&Geodetic::lat_lon_h(0.0, 0.0, 0.0));
        assert!((e - Vector3::new(WGS84_A, 0.0, 0.0)).norm() < 1e-9);
        let n = ecef_from_geodetic(&Geodetic::lat_lon_h(90.0, 0.0, 0.0));
        assert!((n.z - super::super::WGS84_B).abs() < 1e-9);
        let back = geodetic_from_ecef(&n);
        assert!((back.lat_deg - 90.0).abs() < 1e-12);
        assert!(back.h_m.abs() < 1e-9);
        let s = geodetic_from_ecef(&Vector3::new(0.0, 0.0, -super::super::WGS84_B - 100.0));
        assert!((s.lat_deg + 90.0).abs() < 1e-12);
        assert!((s.h_m - 100.0).abs() < 1e-9);
    }
}
