//! Synthetic reference pairs shared by the benches: a pole-mounted sensor (tilted ~2°,
//! heading ~213°) at the sample site's place, pairs scattered in all directions from 6 to
//! 66 m with ±1 cm deterministic scatter.

use nalgebra::Vector3;
use tiepoint_core::geodesy::{Geodetic, LocalFrame};
use tiepoint_core::pairs::Pair;
use tiepoint_core::pose::rotation_from_roll_pitch_yaw;

/// `n` pairs with heights, all `fit`.
pub fn pairs(n: usize) -> Vec<Pair> {
    let frame = LocalFrame::new(Geodetic::lat_lon_h(39.544_56, -119.809, 1370.0));
    let r = rotation_from_roll_pitch_yaw(0.015, -0.028, 3.72);
    let t = Vector3::new(11.6, 11.9, 2.74);
    (0..n)
        .map(|i| {
            let a = i as f64 * 2.399_963; // golden angle: scattered in all directions
            let d = 6.0 + 60.0 * ((i as f64 + 0.5) / n as f64).sqrt();
            let lidar = Vector3::new(d * a.cos(), d * a.sin(), -2.7 + 0.4 * ((i % 5) as f64));
            // ±1 cm deterministic scatter so the fits are not exact.
            let wobble = Vector3::new((a * 7.0).sin(), (a * 11.0).cos(), (a * 13.0).sin()) * 0.01;
            let g = frame.reverse(&(r * lidar + t + wobble));
            Pair::surveyed(format!("P{i}"), lidar.into(), g)
        })
        .collect()
}

/// [`pairs`] as a GNSS survey gives them: each with its own sigmas (8.5 mm horizontal, 12 mm
/// vertical), so the fits weigh the axes apart.
#[allow(dead_code)]
pub fn surveyed_pairs(n: usize) -> Vec<Pair> {
    pairs(n)
        .into_iter()
        .map(|p| Pair {
            sigma_h_m: Some(0.0085),
            sigma_v_m: Some(0.012),
            ..p
        })
        .collect()
}
