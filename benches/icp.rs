//! Point-to-plane ICP on 2 × 100 k points: `cargo bench --bench icp`.
//!
//! A synthetic street corner (ground, two walls) sampled twice with 1 cm noise, the second
//! copy moved by 0.36 m and 0.5°. Times the KD-tree, and the normals (of the target points ICP
//! pairs with, computed as it goes) with ICP (median of 5 runs),
//! and the same job in Open3D (`pip install open3d-cpu==0.20.0`; it needs Debian's
//! `libusb-1.0-0` and `libgomp1`) through `benches/icp_open3d_peer.py` in the same run, with
//! each one's error against the known motion. Last line: `RATIO icp open3d <peer s / our s>`.

use std::process::Command;
use std::time::Instant;

use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3};
use tiepoint_core::icp::{IcpOptions, KdTree, TargetNormals, point_to_plane};

const RUNS: usize = 5;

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

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// How far a correction (rotation, translation) is from the true one: metres, degrees.
fn error(r: &Matrix3<f64>, t: &Vector3<f64>, truth: &Matrix4<f64>) -> (f64, f64) {
    let tr = truth.fixed_view::<3, 3>(0, 0).into_owned();
    let tt = truth.fixed_view::<3, 1>(0, 3).into_owned();
    let angle = Rotation3::from_matrix_unchecked(r * tr.transpose())
        .angle()
        .to_degrees();
    ((t - tt).norm(), angle)
}

fn write_xyz(path: &std::path::Path, points: &[Vector3<f64>]) -> std::io::Result<()> {
    let bytes: Vec<u8> = points
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .flat_map(f64::to_le_bytes)
        .collect();
    std::fs::write(path, bytes)
}

fn main() {
    let n = 100_000;
    let target = scene(n, 1);
    let rot = Rotation3::from_euler_angles(0.0, 0.0, 0.5f64.to_radians());
    let shift = Vector3::new(0.3, -0.2, 0.05);
    let source: Vec<Vector3<f64>> = scene(n, 2).iter().map(|p| rot * p + shift).collect();
    // The correction maps the moved copy back: p = R⁻¹ (s − shift).
    let inverse = rot.inverse();
    let mut truth = Matrix4::identity();
    truth
        .fixed_view_mut::<3, 3>(0, 0)
        .copy_from(inverse.matrix());
    truth
        .fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&(inverse * -shift));

    let (mut t_tree, mut t_icp, mut t_all) = (vec![], vec![], vec![]);
    let mut report = None;
    let mut computed = 0;
    for _ in 0..RUNS {
        let t0 = Instant::now();
        let tree = KdTree::new(&target);
        let a = t0.elapsed().as_secs_f64();
        let tn = TargetNormals::on_demand(&tree, 12, 1.0);
        let r = point_to_plane(&source, &target, &tn, &tree, &IcpOptions::default()).expect("ICP");
        let c = t0.elapsed().as_secs_f64();
        computed = tn.computed();
        t_tree.push(a);
        t_icp.push(c - a);
        t_all.push(c);
        report = Some(r);
    }
    let r = report.expect("ran");
    let (et, ea) = error(
        &Matrix3::from_fn(|i, j| r.rotation[i][j]),
        &Vector3::from(r.translation_m),
        &truth,
    );
    let ours = median(t_all);
    println!(
        "tiepoint, ICP 2 × {n} points (median of {RUNS}): KD-tree {:.0} ms, normals (the {computed} paired target points', KNN 12 within 1 m) + ICP {:.0} ms ({} iterations, {}, RMS {:.4} → {:.4} m); total {:.3} s; off the true motion by {:.2} mm, {:.4}°",
        median(t_tree) * 1e3,
        median(t_icp) * 1e3,
        r.iterations,
        if r.converged {
            "converged"
        } else {
            "not converged"
        },
        r.rms_before_m,
        r.rms_after_m,
        ours,
        et * 1e3,
        ea
    );

    let dir = std::env::temp_dir().join(format!("tiepoint-icp-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temporary folder");
    let (sp, tp) = (dir.join("source.f64"), dir.join("target.f64"));
    write_xyz(&sp, &source).expect("write source");
    write_xyz(&tp, &target).expect("write target");
    let peer = Command::new("python3")
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/benches/icp_open3d_peer.py"
        ))
        .arg(&sp)
        .arg(&tp)
        .arg(RUNS.to_string())
        .output();
    let _ = std::fs::remove_dir_all(&dir);
    let v: Option<serde_json::Value> = match peer {
        Ok(out) if out.status.success() => serde_json::from_slice(&out.stdout).ok(),
        Ok(out) => {
            eprintln!(
                "Open3D did not run: {}",
                String::from_utf8_lossy(&out.stderr)
                    .lines()
                    .last()
                    .unwrap_or("")
            );
            None
        }
        Err(e) => {
            eprintln!("Open3D did not run: python3: {e}");
            None
        }
    };
    let Some(v) = v else {
        println!("(no peer: our figure alone)");
        return;
    };
    let (Some(secs), Some(m)) = (v["seconds"].as_f64(), v["matrix"].as_array()) else {
        println!("(the peer's answer was not understood: our figure alone)");
        return;
    };
    let m = Matrix4::from_fn(|i, j| m[i][j].as_f64().unwrap_or(f64::NAN));
    let (pt, pa) = error(
        &m.fixed_view::<3, 3>(0, 0).into_owned(),
        &m.fixed_view::<3, 1>(0, 3).into_owned(),
        &truth,
    );
    println!(
        "Open3D 0.20, normals (KNN 12, 1 m) + point-to-plane ICP (Huber 0.05 m, 1 m gate), median of {RUNS}: {secs:.3} s; off the true motion by {:.2} mm, {:.4}°",
        pt * 1e3,
        pa
    );
    println!("RATIO icp open3d {:.2}", secs / ours);
}
