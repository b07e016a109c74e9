//! The commands that read clouds, on damaged and hostile clouds (issue 15, items 5 and 13):
//! `info`, `extract` and `apply` refuse a header that makes every coordinate nonsense, say
//! how many non-finite points they left out, never write a non-finite coordinate, and
//! `info` reads a LAS header without allocating by the count it claims.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use tiepoint_cloud::PointCloud;
use tiepoint_cloud::formats::las;

/// Runs the binary with a generous guard against hangs.
fn tiepoint(args: &[&str]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run tiepoint");
    let started = Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if started.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("tiepoint {args:?} ran over 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("output")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn sample(name: &str) -> String {
    format!("{}/sample_data/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn cloud(n: usize) -> PointCloud {
    let pts: Vec<[f64; 3]> = (0..n)
        .map(|i| [i as f64 * 0.5 - 10.0, (i % 7) as f64, -1.5])
        .collect();
    let mut c = PointCloud::from_f64_positions(&pts);
    c.intensity = Some(vec![5.0; n]);
    c
}

fn patch(path: &Path, at: usize, bytes: &[u8]) {
    let mut b = std::fs::read(path).unwrap();
    b[at..at + bytes.len()].copy_from_slice(bytes);
    std::fs::write(path, b).unwrap();
}

/// The damaged clouds of the family, each with whether it must be refused (else read with
/// a warning).
fn damaged_clouds(dir: &Path) -> Vec<(PathBuf, bool)> {
    let mut out = Vec::new();
    let las_with = |name: &str, at: usize, v: f64| {
        let p = dir.join(name);
        las::write_las(&p, &cloud(20)).unwrap();
        patch(&p, at, &v.to_le_bytes());
        p
    };
    out.push((las_with("nan_scale.las", 131, f64::NAN), true));
    out.push((las_with("huge_scale.las", 139, 1e308), true));
    out.push((las_with("zero_scale.las", 147, 0.0), true));
    out.push((las_with("nan_offset.las", 155, f64::NAN), true));
    out.push((las_with("huge_offset.las", 163, 1e308), true));
    let hostile = dir.join("hostile.las");
    las::write_las(&hostile, &cloud(20)).unwrap();
    patch(&hostile, 107, &3_000_000_000u32.to_le_bytes());
    out.push((hostile, true));
    let write = |name: &str, body: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, body).unwrap();
        p
    };
    out.push((
        write("nan_rows.xyz", b"1 2 3\nnan 1 1\n4 5 inf\n6 7 8\n"),
        false,
    ));
    out.push((
        write(
            "nan.pcd",
            b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n1 2 3\nnan 0 0\n4 5 6\n",
        ),
        false,
    ));
    out.push((
        write(
            "wh.pcd",
            b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 5\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 6\n",
        ),
        true,
    ));
    out.push((
        write(
            "nan.ply",
            b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\nnan nan nan\n4 5 6\n",
        ),
        false,
    ));
    out
}

/// Every number in every data row of a CSV output is finite.
fn all_numbers_finite(csv: &Path) -> bool {
    let body = std::fs::read_to_string(csv).unwrap();
    body.lines().skip(1).all(|l| {
        l.split(',')
            .filter(|t| !t.is_empty())
            .all(|t| t.parse::<f64>().is_ok_and(f64::is_finite))
    })
}

fn calibration(dir: &Path) -> PathBuf {
    let calib = dir.join("calib.json");
    let out = tiepoint(&[
        "fit",
        "--pairs",
        &sample("ne_pairs.csv"),
        "-o",
        calib.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    calib
}

#[test]
fn no_command_writes_a_non_finite_coordinate_from_a_damaged_cloud() {
    let dir = tempfile::tempdir().unwrap();
    let calib = calibration(dir.path());
    for (input, refused) in damaged_clouds(dir.path()) {
        let name = input.file_name().unwrap().to_string_lossy().into_owned();
        let i = input.to_str().unwrap();
        for (cmd, ext) in [
            ("extract", "csv"),
            ("extract", "ply"),
            ("apply", "csv"),
            ("apply", "las"),
        ] {
            let out_path = dir.path().join(format!("out_{name}.{ext}"));
            let o = out_path.to_str().unwrap();
            let run = if cmd == "extract" {
                tiepoint(&["extract", i, "-o", o])
            } else {
                tiepoint(&["apply", "--calib", calib.to_str().unwrap(), i, "-o", o])
            };
            let err = text(&run.stderr);
            if refused {
                assert!(!run.status.success(), "{cmd} {name} exit 0: {err}");
                assert!(err.contains(&name), "{cmd} {name}: {err}");
                assert!(!out_path.exists(), "{cmd} {name} left an output");
            } else {
                assert!(run.status.success(), "{cmd} {name}: {err}");
                assert!(
                    err.contains("warning") && err.contains(&name) && err.contains("left out"),
                    "{cmd} {name}: {err}"
                );
                if ext == "csv" {
                    assert!(
                        all_numbers_finite(&out_path),
                        "{cmd} {name}: non-finite output"
                    );
                } else {
                    let back = tiepoint(&["info", o, "--json"]);
                    assert!(back.status.success(), "{}", text(&back.stderr));
                    let v: serde_json::Value = serde_json::from_slice(&back.stdout).unwrap();
                    assert_eq!(v["points"], 2, "{cmd} {name}: {v}");
                }
            }
        }
        let info = tiepoint(&["info", i]);
        if refused {
            assert!(!info.status.success(), "info {name} exit 0");
        } else {
            assert!(
                info.status.success() && text(&info.stdout).contains("points:   2"),
                "info {name}: {}",
                text(&info.stdout)
            );
        }
    }
}

#[test]
fn apply_leaves_out_table_rows_with_a_non_finite_coordinate() {
    let dir = tempfile::tempdir().unwrap();
    let calib = calibration(dir.path());
    let table = dir.path().join("tracks.csv");
    std::fs::write(
        &table,
        "id,x,y,z\n1,1.0,2.0,0.5\n2,NaN,2.0,0.5\n3,1.0,inf,0.5\n4,3.0,4.0,1e308\n5,2.0,2.0,0.0\n",
    )
    .unwrap();
    let out = dir.path().join("mapped.csv");
    let run = tiepoint(&[
        "apply",
        "--calib",
        calib.to_str().unwrap(),
        table.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    let err = text(&run.stderr);
    assert!(run.status.success(), "{err}");
    assert!(
        err.contains("3 rows (the first on line 3)") && err.contains("tracks.csv"),
        "{err}"
    );
    assert!(all_numbers_finite(&out));
    assert_eq!(std::fs::read_to_string(&out).unwrap().lines().count(), 3);
}

#[test]
fn info_reads_a_las_header_without_reading_or_allocating_its_points() {
    let dir = tempfile::tempdir().unwrap();
    // A header claiming 3e9 points over 20 points of data: refused with the numbers, at
    // once (no 3e9-point allocation: that would abort).
    let p = dir.path().join("claims.las");
    las::write_las(&p, &cloud(20)).unwrap();
    patch(&p, 107, &3_000_000_000u32.to_le_bytes());
    let run = tiepoint(&["info", p.to_str().unwrap()]);
    let err = text(&run.stderr);
    assert!(!run.status.success());
    assert!(
        err.contains("claims.las")
            && err.contains("claims 3000000000 points")
            && err.contains("room for 20"),
        "{err}"
    );
    // A good file: count and bounds from the header.
    let p = dir.path().join("good.las");
    las::write_las(&p, &cloud(20)).unwrap();
    let run = tiepoint(&["info", p.to_str().unwrap()]);
    let out = text(&run.stdout);
    assert!(run.status.success(), "{}", text(&run.stderr));
    assert!(
        out.contains("points:   20 (from the header)") && out.contains("x -10.000..-0.500"),
        "{out}"
    );
}
