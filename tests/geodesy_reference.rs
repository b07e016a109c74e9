//! WGS 84 geodesy against independent references computed once with PROJ 9 (pyproj) and
//! GeographicLib (see tests/fixtures/make_geodesy_fixtures.py).

use nalgebra::Vector3;
use tiepoint_core::geodesy::{
    Geodetic, LocalFrame, WGS84_A, WorldPixel, ecef_from_geodetic, geodesic_distance_m,
    geodetic_from_ecef, haversine_m,
};

fn rows(name: &str) -> Vec<Vec<f64>> {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().expect(v)).collect())
        .collect()
}

/// Metres on the ground per degree of latitude, generously: turns angle errors into metres.
const M_PER_DEG: f64 = 111_700.0;

#[test]
fn geodetic_to_ecef_matches_proj() {
    let rows = rows("geodetic_ecef_proj.csv");
    assert!(rows.len() > 600);
    let mut worst: f64 = 0.0;
    for r in &rows {
        let ours = ecef_from_geodetic(&Geodetic::lat_lon_h(r[0], r[1], r[2]));
        let err = (ours - Vector3::new(r[3], r[4], r[5])).norm();
        worst = worst.max(err);
        assert!(err < 1e-4, "{r:?}: {err} m");
    }
    // PROJ and we agree far below the 0.1 mm the issue asks: at the level of f64 rounding.
    assert!(worst < 1e-8, "worst {worst} m");
}

#[test]
fn ecef_to_geodetic_matches_proj() {
    for r in rows("ecef_geodetic_proj.csv") {
        let ours = geodetic_from_ecef(&Vector3::new(r[0], r[1], r[2]));
        assert!(
            (ours.lat_deg - r[3]).abs() < 1e-9,
            "{r:?}: lat {}",
            ours.lat_deg
        );
        let dlon = ((ours.lon_deg - r[4] + 540.0).rem_euclid(360.0) - 180.0).abs();
        assert!(dlon < 1e-9, "{r:?}: lon {}", ours.lon_deg);
        assert!((ours.h_m - r[5]).abs() < 1e-4, "{r:?}: h {}", ours.h_m);
    }
}

/// Geodetic → ECEF → geodetic over latitudes −90..90 (poles included) and heights
/// −500 m..10 km. Latitude and longitude come back to < 1e-12°. Heights: RMS < 1e-9 m; the
/// worst case is bounded by f64 itself: an ECEF coordinate near the Earth's radius is stored
/// on a 0.93 nm grid (2^-30 m), so a single rounding of X, Y or Z is already ~1e-9 m.
#[test]
fn round_trip_is_exact_everywhere() {
    let (mut worst_h, mut sum_sq, mut n) = (0.0f64, 0.0, 0.0);
    let mut worst_angle_m: f64 = 0.0;
    for i in 0..=1800 {
        let lat = -90.0 + f64::from(i) * 0.1;
        for (j, h) in [-500.0, 0.0, 1370.0, 4321.5, 10_000.0]
            .into_iter()
            .enumerate()
        {
            let lon = -180.0 + (f64::from(i) * 7.3 + j as f64 * 41.0) % 360.0;
            let p = Geodetic::lat_lon_h(lat, lon, h);
            let back = geodetic_from_ecef(&ecef_from_geodetic(&p));
            assert!((back.lat_deg - lat).abs() < 1e-12, "{p:?} -> {back:?}");
            if lat.abs() < 90.0 {
                let dlon = ((back.lon_deg - lon + 540.0).rem_euclid(360.0) - 180.0).abs();
                assert!(dlon < 1e-12, "{p:?} -> {back:?}");
                worst_angle_m = worst_angle_m.max(dlon * M_PER_DEG * lat.to_radians().cos());
            }
            worst_angle_m = worst_angle_m.max((back.lat_deg - lat).abs() * M_PER_DEG);
            let dh = (back.h_m - h).abs();
            worst_h = worst_h.max(dh);
            sum_sq += dh * dh;
            n += 1.0;
        }
    }
    let rms_h = (sum_sq / n).sqrt();
    println!(
        "round trip: height RMS {rms_h:.2e} m, worst {worst_h:.2e} m; angles worst {worst_angle_m:.2e} m"
    );
    assert!(rms_h < 1e-9, "height RMS {rms_h} m");
    assert!(worst_h < 3e-9, "worst height {worst_h} m");
    assert!(worst_angle_m < 4e-9, "worst angle {worst_angle_m} m");
}

#[test]
fn enu_matches_proj_topocentric() {
    for r in rows("enu_proj.csv") {
        let frame = LocalFrame::new(Geodetic::lat_lon_h(r[0], r[1], r[2]));
        let p = Geodetic::lat_lon_h(r[3], r[4], r[5]);
        let enu = frame.forward(&p);
        let err = (enu - Vector3::new(r[6], r[7], r[8])).norm();
        assert!(err < 1e-6, "{r:?}: {enu:?} off by {err} m");
        let back = frame.reverse(&enu);
        assert!((back.lat_deg - p.lat_deg).abs() < 1e-12 && (back.h_m - p.h_m).abs() < 1e-8);
    }
}

#[test]
fn web_mercator_matches_proj() {
    // EPSG:3857 metres → world pixels: x_px = (x_m / (π a) + 1) / 2 · 256 · 2^z.
    let half = std::f64::consts::PI * WGS84_A;
    for r in rows("web_mercator_proj.csv") {
        let z = 21.0;
        let px = WorldPixel::from_lat_lon(r[0], r[1], z);
        let world = 256.0 * 2f64.powf(z);
        let ex = (r[2] / half + 1.0) / 2.0 * world;
        let ey = (1.0 - r[3] / half) / 2.0 * world;
        // A thousandth of a pixel at zoom 21 (≈ 0.07 mm on the ground).
        assert!(
            (px.x - ex).abs() < 1e-3 && (px.y - ey).abs() < 1e-3,
            "{r:?}"
        );
        let (lat, lon) = px.to_lat_lon();
        assert!((lat - r[0]).abs() < 1e-9 && (lon - r[1]).abs() < 1e-9);
    }
}

#[test]
fn geodesic_matches_geographiclib_and_haversine_is_close() {
    for r in rows("geodesic_geographiclib.csv") {
        let s = geodesic_distance_m(r[0], r[1], r[2], r[3]);
        assert!((s - r[4]).abs() < 1e-6_f64.max(r[4] * 1e-12), "{r:?}: {s}");
        // The mean sphere is within 0.6 % of the ellipsoid (the meridian radius at the equator
        // is 0.56 % smaller).
        let hav = haversine_m(r[0], r[1], r[2], r[3]);
        assert!(
            (hav - r[4]).abs() <= 0.006 * r[4] + 1e-6,
            "{r:?}: haversine {hav}"
        );
    }
}

#[test]
fn dissertation_spherical_shortcut_is_21_km_off() {
    // W ≈ 1, N ≈ a, 1 − e² ≈ 1 (a sphere) forward, the exact inverse back: the point at
    // 39.55° N moves ~21 km north and ~8.7 km up (../shared/docs/method.md). We never do this;
    // the test documents why.
    let (lat, lon, h) = (39.55f64, -119.81f64, 1370.0);
    let (sl, cl) = lat.to_radians().sin_cos();
    let (so, co) = lon.to_radians().sin_cos();
    let sphere = Vector3::new(
        (WGS84_A + h) * cl * co,
        (WGS84_A + h) * cl * so,
        (WGS84_A + h) * sl,
    );
    let back = geodetic_from_ecef(&sphere);
    let north_km = (back.lat_deg - lat) * M_PER_DEG / 1000.0;
    let up_km = (back.h_m - h) / 1000.0;
    assert!((20.0..22.5).contains(&north_km), "{north_km} km north");
    assert!((8.0..9.5).contains(&up_km), "{up_km} km up");
    let exact = geodetic_from_ecef(&ecef_from_geodetic(&Geodetic::lat_lon_h(lat, lon, h)));
    assert!((exact.lat_deg - lat).abs() < 1e-12);
}

#[test]
fn utm_matches_proj() {
    for r in rows("utm_proj.csv") {
        let zone = tiepoint_core::geodesy::UtmZone {
            zone: r[0] as u8,
            north: r[1] == 1.0,
        };
        let (e, n) = zone.forward(r[2], r[3]);
        assert!(
            (e - r[4]).abs() < 1e-4 && (n - r[5]).abs() < 1e-4,
            "{r:?}: {e} {n}"
        );
    }
    assert_eq!(
        tiepoint_core::geodesy::UtmZone::of(39.5, -119.8).epsg(),
        32611
    );
}

/// The fast local series that `tiepoint apply` uses agrees with the exact conversion to well
/// under a micrometre within its radius (250 m at Reno), at any latitude.
#[test]
fn local_series_matches_the_exact_conversion_within_its_radius() {
    use tiepoint_core::geodesy::QuadraticSeries;
    let mut worst_m: f64 = 0.0;
    for lat0 in [-80.0, -39.5, 0.0, 39.544_56, 60.0, 85.0] {
        let mut worst_here: f64 = 0.0;
        let frame = LocalFrame::new(Geodetic::lat_lon_h(lat0, -119.809, 1370.0));
        let exact = |p: &Vector3<f64>| {
            let g = frame.reverse(p);
            [g.lat_deg, g.lon_deg, g.h_m]
        };
        let series = QuadraticSeries::geodetic_about(&frame);
        let radius = series.radius_m();
        let m_per_deg_lon = M_PER_DEG * f64::to_radians(lat0).cos();
        for i in 0..2000 {
            let a = f64::from(i) * 2.399_963;
            let r = (radius - 15.0) * ((f64::from(i) + 0.5) / 2000.0).sqrt();
            let p = Vector3::new(r * a.cos(), r * a.sin(), -10.0 + 0.02 * f64::from(i % 1000));
            let s = series.eval(&p).unwrap();
            let e = exact(&p);
            let err = ((s[0] - e[0]) * M_PER_DEG)
                .abs()
                .max(((s[1] - e[1]) * m_per_deg_lon).abs())
                .max((s[2] - e[2]).abs());
            worst_m = worst_m.max(err);
            worst_here = worst_here.max(err);
        }
        assert!(series.eval(&Vector3::new(radius + 1.0, 0.0, 0.0)).is_none());
        println!("lat {lat0}: worst {worst_here:.2e} m");
    }
    println!("local series vs exact within its radius: worst {worst_m:.2e} m");
    assert!(worst_m < 1e-6, "{worst_m} m");
}
