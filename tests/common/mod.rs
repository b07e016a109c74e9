//! Helpers shared by the decoder reference tests.
#![allow(dead_code)]

use std::collections::HashMap;

use tiepoint_cloud::PointCloud;

/// Nearest-neighbour distances from every reference point to the decoded cloud (grid hash).
pub fn nn_distances(reference: &PointCloud, ours: &PointCloud) -> Vec<f64> {
    let cell = 0.25;
    let key = |p: [f64; 3]| {
        [
            (p[0] / cell).floor() as i64,
            (p[1] / cell).floor() as i64,
            (p[2] / cell).floor() as i64,
        ]
    };
    let mut grid: HashMap<[i64; 3], Vec<[f64; 3]>> = HashMap::new();
    for i in 0..ours.len() {
        let p = ours.position_f64(i);
        grid.entry(key(p)).or_default().push(p);
    }
    (0..reference.len())
        .map(|i| {
            let p = reference.position_f64(i);
            let k = key(p);
            let mut best = f64::INFINITY;
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        if let Some(v) = grid.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                            for q in v {
                                let d = ((p[0] - q[0]).powi(2)
                                    + (p[1] - q[1]).powi(2)
                                    + (p[2] - q[2]).powi(2))
                                .sqrt();
                                best = best.min(d);
                            }
                        }
                    }
                }
            }
            best
        })
        .collect()
}

pub fn stats(mut d: Vec<f64>) -> (f64, f64, f64) {
    d.sort_by(f64::total_cmp);
    (
        d[d.len() / 2],
        d[(d.len() as f64 * 0.99) as usize],
        d[d.len() - 1],
    )
}
