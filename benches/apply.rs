//! `tiepoint apply` on 10 M points against numpy + pyproj doing the same mapping (LiDAR →
//! EPSG:4978 → EPSG:4979) on the same input, in the same run.
//!
//! `cargo bench --bench apply` writes target/bench-data/apply_10M.pcd (the sample site's
//! frames repeated) and a calibration, then times both end to end (read, map, write: LAS for
//! tiepoint, .npy for numpy) and prints the ratio. The peer needs `pip install pyproj numpy`.

use std::ops::ControlFlow;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{OpenOptions, open_path};

const POINTS: usize = 10_000_000;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let data = root.join("target/bench-data");
    std::fs::create_dir_all(&data).expect("bench-data folder");
    let pcd = data.join("apply_10M.pcd");
    if !pcd.exists() {
        let mut source = open_path(
            &root.join("sample_data/site/ne.pcap"),
            &OpenOptions::default(),
            &mut |_| ControlFlow::Continue(()),
        )
        .expect("sample capture");
        let mut xyz: Vec<u8> = Vec::with_capacity(POINTS * 12);
        'fill: loop {
            for k in 1..source.frame_count() - 1 {
                let c = source.frame(k, &DecodeOptions::default()).expect("frame");
                for p in &c.positions {
                    for v in p {
                        xyz.extend_from_slice(&v.to_le_bytes());
                    }
                    if xyz.len() >= POINTS * 12 {
                        break 'fill;
                    }
                }
            }
        }
        let header = format!(
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {POINTS}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {POINTS}\nDATA binary\n"
        );
        let mut bytes = header.into_bytes();
        bytes.extend_from_slice(&xyz);
        std::fs::write(&pcd, bytes).expect("write pcd");
    }
    let exe = env!("CARGO_BIN_EXE_tiepoint");
    let calib = data.join("apply_calib.json");
    let ok = Command::new(exe)
        .args(["fit", "--pairs"])
        .arg(root.join("sample_data/site/ne_starter_pairs.csv"))
        .arg("-o")
        .arg(&calib)
        .output()
        .expect("fit");
    assert!(ok.status.success());

    let t = Instant::now();
    let out = Command::new(exe)
        .args(["apply", "--calib"])
        .arg(&calib)
        .arg(&pcd)
        .arg("-o")
        .arg(data.join("apply_10M.las"))
        .output()
        .expect("apply");
    let ours = t.elapsed().as_secs_f64();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    println!(
        "tiepoint apply: {POINTS} points in {ours:.2} s ({:.1} M points/s), PCD → LAS EPSG:4979",
        POINTS as f64 / ours / 1e6
    );

    let peer = Command::new("python3")
        .arg(root.join("benches/apply_numpy_pyproj.py"))
        .arg(&pcd)
        .arg(&calib)
        .arg(data.join("apply_10M.npy"))
        .output();
    match peer {
        Ok(o) if o.status.success() => {
            let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or_default();
            let secs = v["seconds"].as_f64().unwrap_or(f64::NAN);
            println!(
                "numpy + pyproj: {POINTS} points in {secs:.2} s ({:.1} M points/s), PCD → .npy",
                POINTS as f64 / secs / 1e6
            );
            println!(
                "tiepoint apply is {:.2}× the speed of numpy + pyproj",
                secs / ours
            );
        }
        Ok(o) => println!(
            "numpy + pyproj did not run: {}",
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("")
        ),
        Err(e) => println!("numpy + pyproj did not run: {e}"),
    }
}
