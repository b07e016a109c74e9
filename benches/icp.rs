//! Point-to-plane ICP on 2 × 100 k points: `cargo bench --bench icp`.
//!
//! A synthetic street corner (ground, two walls, poles) sampled twice with 1 cm noise, the
//! second copy moved by 0.3 m and 0.5°; prints the time of the KD-tree, the normals and ICP.

use std::time::Instant;

use nalgebra::{Rotation3, Vector3};
use tiepoint_core::icp::{IcpOptions, KdTree, normals, point_to_plane};

fn scene(n: usize, seed: u64) -> Vec<Vector3<f64>> {
    let mut s = seed;
    let mut u = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|i| {
            let (a, b, e) = (u() * 60.0 - 30.0, u() * 60.0 - 30.0, (u() - 0.5) * 0.02);
            match i % 4 {
                0 | 1 => Vector3::new(a, b, e),             // ground
                2 => Vector3::new(a, 20.0 + e, u() * 8.0),  // wall facing south
                _ => Vector3::new(-15.0 + e, b, u() * 6.0), // wall facing east
            }
        })
        .collect()
}

fn main() {
    let n = 100_000;
    let target = scene(n, 1);
    let rot = Rotation3::from_euler_angles(0.0, 0.0, 0.5f64.to_radians());
    let source: Vec<Vector3<f64>> = scene(n, 2)
        .iter()
        .map(|p| rot * p + Vector3::new(0.3, -0.2, 0.05))
        .collect();
    let t0 = Instant::now();
    let tree = KdTree::new(&target);
    let t_tree = t0.elapsed();
    let tn = normals(&target, &tree, 12, 1.0);
    let t_normals = t0.elapsed() - t_tree;
    let r = point_to_plane(&source, &target, &tn, &tree, &IcpOptions::default()).expect("ICP");
    let t_icp = t0.elapsed() - t_tree - t_normals;
    println!(
        "ICP 2 × {n} points: KD-tree {:.0} ms, normals {:.0} ms, ICP {:.0} ms ({} iterations, {}, RMS {:.4} → {:.4} m); total {:.2} s",
        t_tree.as_secs_f64() * 1e3,
        t_normals.as_secs_f64() * 1e3,
        t_icp.as_secs_f64() * 1e3,
        r.iterations,
        if r.converged {
            "converged"
        } else {
            "not converged"
        },
        r.rms_before_m,
        r.rms_after_m,
        t0.elapsed().as_secs_f64()
    );
}
