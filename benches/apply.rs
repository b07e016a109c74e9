//! `tiepoint apply` on 10 M points against numpy + pyproj doing the same mapping (LiDAR →
//! EPSG:4978 → EPSG:4979) on the same input, in the same run.
//!
//! `cargo bench --bench apply` writes target/bench-data/apply_10M.pcd (the sample site's
//! frames repeated) and a calibration, then times both end to end (read, map, write: LAS for
//! tiepoint, .npy for numpy; median of 5 runs each, alternating) and prints, last,
//! `RATIO apply-las numpy-pyproj <peer s / our s>`; CSV, LAZ and GeoParquet outputs are timed
//! once each.
//! tiepoint's time includes its fsync before the rename (the peer does not sync). The peer
//! needs `pip install pyproj numpy`.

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

    // Each run writes a fresh file: removing the last run's output is not the job measured
    // (freeing a 300 MB file's pages takes a tenth of a second), for either side.
    let run_ours = |out: &Path| -> f64 {
        let _ = std::fs::remove_file(out);
        let t = Instant::now();
        let o = Command::new(exe)
            .args(["apply", "--calib"])
            .arg(&calib)
            .arg(&pcd)
            .arg("-o")
            .arg(out)
            .output()
            .expect("apply");
        let secs = t.elapsed().as_secs_f64();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        secs
    };
    let las = data.join("apply_10M.las");
    let npy = data.join("apply_10M.npy");
    // Ours and the peer's runs alternate, so a slower spell of a shared machine falls on
    // both sides alike.
    let mut our_runs = Vec::new();
    let mut peer_runs = Vec::new();
    let mut peer_failed = None;
    for _ in 0..RUNS {
        our_runs.push(run_ours(&las));
        if peer_failed.is_none() {
            match run_peer(root, &pcd, &calib, &npy) {
                Ok(secs) => peer_runs.push(secs),
                Err(why) => peer_failed = Some(why),
            }
        }
    }
    let ours = median(our_runs);
    println!(
        "tiepoint apply: {POINTS} points in {ours:.2} s ({:.1} M points/s), PCD → LAS EPSG:4979, median of {RUNS}",
        POINTS as f64 / ours / 1e6
    );
    for ext in ["csv", "laz", "parquet"] {
        let out = data.join(format!("apply_10M.{ext}"));
        let secs = run_ours(&out);
        let mb = std::fs::metadata(&out).map_or(0.0, |m| m.len() as f64 / 1e6);
        println!(
            "tiepoint apply: {POINTS} points in {secs:.2} s ({:.1} M points/s), PCD → {} ({mb:.0} MB), one run",
            POINTS as f64 / secs / 1e6,
            ext.to_uppercase()
        );
        let _ = std::fs::remove_file(&out);
    }

    if let Some(why) = peer_failed {
        println!("numpy + pyproj did not run: {why}");
        return;
    }
    let secs = median(peer_runs);
    println!(
        "numpy + pyproj: {POINTS} points in {secs:.2} s ({:.1} M points/s), PCD → .npy, median of {RUNS}",
        POINTS as f64 / secs / 1e6
    );
    println!(
        "tiepoint apply is {:.2}× the speed of numpy + pyproj",
        secs / ours
    );
    println!("RATIO apply-las numpy-pyproj {:.2}", secs / ours);
}

/// Runs of each side; the median is reported.
const RUNS: usize = 5;

/// One run of the numpy + pyproj peer: its seconds, or why it did not run.
fn run_peer(root: &Path, pcd: &Path, calib: &Path, npy: &Path) -> Result<f64, String> {
    let _ = std::fs::remove_file(npy);
    let o = Command::new("python3")
        .arg(root.join("benches/apply_numpy_pyproj.py"))
        .arg(pcd)
        .arg(calib)
        .arg(npy)
        .output()
        .map_err(|e| e.to_string())?;
    if !o.status.success() {
        return Err(String::from_utf8_lossy(&o.stderr)
            .lines()
            .last()
            .unwrap_or("")
            .to_string());
    }
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or_default();
    v["seconds"]
        .as_f64()
        .ok_or_else(|| "no seconds in its output".to_string())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
