//! `tiepoint fit` as a user runs it: the binary, real files, exit codes and messages.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use tiepoint_core::calibration::CalibrationDocument;

fn tiepoint(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args(args)
        .output()
        .expect("run tiepoint")
}

fn sample(name: &str) -> String {
    format!("{}/sample_data/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn fit_prints_a_table_and_writes_the_document() {
    let dir = tempfile::tempdir().unwrap();
    let out_path: PathBuf = dir.path().join("calib.json");
    let out = tiepoint(&[
        "fit",
        "--pairs",
        &sample("ne_pairs.csv"),
        "-o",
        out_path.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    for needle in [
        "dE [m]",
        "RMSE (fit pairs)",
        "leave-one-out RMSE",
        "heading",
        "← outlier",
        "NE09",
    ] {
        assert!(stdout.contains(needle), "missing {needle:?} in\n{stdout}");
    }
    let written = std::fs::read_to_string(&out_path).unwrap();
    let doc = CalibrationDocument::from_json(&written, "calib.json").unwrap();
    assert_eq!(doc.format, "tiepoint-calibration");
    assert_eq!(doc.pairs.len(), 25);
    // No temporary file left beside it.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);

    // --json prints the same document.
    let json = tiepoint(&["fit", "--pairs", &sample("ne_pairs.csv"), "--json"]);
    assert!(json.status.success());
    assert_eq!(text(&json.stdout), written);
}

#[test]
fn document_has_the_documented_fields_and_numbers_round_trip_exactly() {
    let out = tiepoint(&[
        "fit",
        "--pairs",
        &sample("sw_pairs.csv"),
        "--model",
        "similarity",
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let raw = text(&out.stdout);
    let v: serde_json::Value = serde_json::from_str(&raw).unwrap();
    for key in [
        "format",
        "version",
        "model",
        "origin",
        "ecef_from_lidar",
        "enu_from_lidar",
        "sensor",
        "scale",
        "rmse_m",
        "loo_rmse_m",
        "pairs",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    for key in ["lat_deg", "lon_deg", "h_m"] {
        assert!(v["origin"][key].is_f64());
    }
    for key in [
        "lat_deg",
        "lon_deg",
        "h_m",
        "roll_deg",
        "pitch_deg",
        "yaw_deg",
        "heading_deg",
    ] {
        assert!(v["sensor"][key].is_f64(), "sensor.{key}");
    }
    for key in ["horizontal", "vertical", "total"] {
        assert!(v["rmse_m"][key].is_f64() && v["loo_rmse_m"][key].is_f64());
    }
    let p = &v["pairs"][0];
    for key in [
        "id",
        "label",
        "enabled",
        "role",
        "residual_enu_m",
        "loo_residual_enu_m",
        "outlier",
    ] {
        assert!(p.get(key).is_some(), "pairs[0].{key}");
    }
    assert_eq!(
        v["ecef_from_lidar"][3],
        serde_json::json!([0.0, 0.0, 0.0, 1.0])
    );

    // Parse and write again: byte for byte the same, every f64 bit for bit.
    let doc = CalibrationDocument::from_json(&raw, "stdout").unwrap();
    assert_eq!(doc.to_json(), raw);
    let again = CalibrationDocument::from_json(&doc.to_json(), "again").unwrap();
    for r in 0..4 {
        for c in 0..4 {
            assert_eq!(
                doc.ecef_from_lidar[r][c].to_bits(),
                again.ecef_from_lidar[r][c].to_bits()
            );
        }
    }
}

fn write(dir: &Path, name: &str, body: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn bad_input_exits_non_zero_with_a_sentence_naming_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let header = "id,label,x,y,z,lat,lon,h,source,enabled\n";
    let cases = [
        (
            "missing.csv",
            "id,label,x,y,z,lat,lon,source,enabled\n",
            "no `h` column",
        ),
        (
            "nan.csv",
            &format!(
                "{header}1,a,1,2,3,39.5,-119.8,1370,gnss,true\n2,b,1,x2,3,39.5,-119.8,1370,gnss,true\n"
            ) as &str,
            "line 3",
        ),
        (
            "lat.csv",
            &format!("{header}1,a,1,2,3,139.5,-119.8,1370,gnss,true\n"),
            "latitude 139.5",
        ),
        (
            "dup.csv",
            &format!(
                "{header}A,a,1,2,3,39.5,-119.8,1370,gnss,true\nA,b,4,5,6,39.5,-119.8,1370,gnss,true\n"
            ),
            "already used on line 2",
        ),
        (
            "few.csv",
            &format!(
                "{header}1,a,1,2,3,39.5,-119.8,1370,gnss,true\n2,b,9,2,3,39.5001,-119.8,1370,gnss,true\n"
            ),
            "needs at least 3",
        ),
    ];
    for (name, body, needle) in cases {
        let path = write(dir.path(), name, body);
        let out = tiepoint(&["fit", "--pairs", &path]);
        assert!(!out.status.success(), "{name} should fail");
        let err = text(&out.stderr);
        assert!(err.contains(needle) && err.contains(name), "{name}: {err}");
        assert!(!err.contains("panicked"), "{name}: {err}");
    }
    let out = tiepoint(&["fit", "--pairs", "/nonexistent/pairs.csv"]);
    assert!(!out.status.success() && text(&out.stderr).contains("/nonexistent/pairs.csv"));
    let out = tiepoint(&[
        "fit",
        "--pairs",
        &sample("ne_pairs.csv"),
        "--origin",
        "39.5,-119.8",
    ]);
    assert!(!out.status.success() && text(&out.stderr).contains("LAT,LON,H"));
    let out = tiepoint(&[
        "fit",
        "--pairs",
        &sample("ne_pairs.csv"),
        "--model",
        "projective",
    ]);
    assert!(
        !out.status.success()
            && text(&out.stderr).contains("rigid, similarity, affine or horizontal")
    );
}

#[test]
fn horizontal_model_with_origin_and_sensor_height() {
    let dir = tempfile::tempdir().unwrap();
    // Basemap clicks only: no heights.
    let body = "id,label,x,y,z,lat,lon,h,source,enabled\n\
        1,a,10,0,-2.7,39.5446,-119.8090,,map,true\n\
        2,b,0,12,-2.7,39.5447,-119.8089,,map,true\n\
        3,c,-9,-8,-2.7,39.5445,-119.8091,,map,true\n";
    let path = write(dir.path(), "map.csv", body);
    let out = tiepoint(&["fit", "--pairs", &path, "--model", "horizontal"]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("sensor height"),
        "{}",
        text(&out.stderr)
    );
    let out = tiepoint(&[
        "fit",
        "--pairs",
        &path,
        "--model",
        "horizontal",
        "--origin",
        "39.5446,-119.8090,1370",
        "--sensor-height",
        "2.8",
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let doc = CalibrationDocument::from_json(&text(&out.stdout), "stdout").unwrap();
    assert!((doc.sensor.h_m - 1372.8).abs() < 1e-6, "{}", doc.sensor.h_m);
    assert!(doc.rmse_m.vertical.is_none());
    assert_eq!(doc.vertical.as_ref().unwrap().source, "origin");

    // The ground's height above sea level instead: through EGM96 at the pairs' centroid.
    let out = tiepoint(&[
        "fit",
        "--pairs",
        &path,
        "--model",
        "horizontal",
        "--ground-orthometric",
        "1393.5",
        "--sensor-height",
        "2.8",
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let doc = CalibrationDocument::from_json(&text(&out.stdout), "stdout").unwrap();
    let n = tiepoint_core::geodesy::GeoidModel::Egm96
        .undulation_m(39.5446, -119.8090)
        .unwrap();
    assert!((-25.0..-22.0).contains(&n), "{n}");
    // The centroid is within 15 m of that point: the geoid is the same there to < 1 mm.
    assert!(
        (doc.sensor.h_m - (1393.5 + n + 2.8)).abs() < 0.01,
        "{}",
        doc.sensor.h_m
    );
    let v = doc.vertical.as_ref().unwrap();
    assert_eq!(v.source, "ground");
    assert_eq!(v.ground_orthometric_m, Some(1393.5));
    assert_eq!(v.geoid.as_deref(), Some("egm96"));
    assert_eq!(v.sensor_height_m, Some(2.8));
    assert!(
        doc.warnings.iter().all(|w| !w.contains("h = 0 m")),
        "{:?}",
        doc.warnings
    );
    let table = text(
        &tiepoint(&[
            "fit",
            "--pairs",
            &path,
            "--model",
            "horizontal",
            "--ground-orthometric",
            "1393.5",
            "--sensor-height",
            "2.8",
        ])
        .stdout,
    );
    assert!(
        table.contains("heights from:") && table.contains("above sea level (EGM96)"),
        "{table}"
    );

    // A coast where the ground is below the ellipsoid: a negative height is a number.
    let out = tiepoint(&[
        "fit",
        "--pairs",
        &path,
        "--model",
        "horizontal",
        "--sensor-height",
        "2.8",
        "--ground-ellipsoidal",
        "-28.5",
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let doc = CalibrationDocument::from_json(&text(&out.stdout), "stdout").unwrap();
    assert!(
        (doc.sensor.h_m - (-28.5 + 2.8)).abs() < 1e-6,
        "{}",
        doc.sensor.h_m
    );

    // No vertical information at all: said in the document and loudly on the terminal.
    let out = tiepoint(&[
        "fit",
        "--pairs",
        &path,
        "--model",
        "horizontal",
        "--sensor-height",
        "2.8",
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let doc = CalibrationDocument::from_json(&text(&out.stdout), "stdout").unwrap();
    assert!(doc.vertical.as_ref().unwrap().is_unknown());
    // Its exports say so too (a PDAL pipeline writes heights).
    let unknown = dir.path().join("unknown.json");
    std::fs::write(&unknown, text(&out.stdout)).unwrap();
    let exported = tiepoint(&[
        "export",
        "--calib",
        unknown.to_str().unwrap(),
        "--format",
        "pdal",
    ]);
    assert!(exported.status.success(), "{}", text(&exported.stderr));
    assert!(
        text(&exported.stderr).contains("no height information"),
        "{}",
        text(&exported.stderr)
    );
    assert!(
        text(&out.stderr).contains("above sea level"),
        "{}",
        text(&out.stderr)
    );
    // A ground height with an origin is one height too many.
    let out = tiepoint(&[
        "fit",
        "--pairs",
        &path,
        "--model",
        "horizontal",
        "--sensor-height",
        "2.8",
        "--origin",
        "39.5446,-119.8090,1370",
        "--ground-orthometric",
        "1393",
    ]);
    assert!(!out.status.success());
}

#[test]
fn info_describes_captures_and_clouds_as_json() {
    let capture = format!(
        "{}/tests/fixtures/velodyne/vlp32c_5_half_scans.pcap",
        env!("CARGO_MANIFEST_DIR")
    );
    let out = tiepoint(&["info", &capture, "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["format"], "pcap");
    assert_eq!(v["sensor_model"], "VLP-32C");
    assert_eq!(v["return_mode"], "strongest");
    let frames = v["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 6);
    for (k, f) in frames.iter().enumerate() {
        assert_eq!(f["index"], k);
        assert!(f["points"].as_u64().unwrap() > 0);
        assert!(f["end_time_us"].as_i64().unwrap() >= f["start_time_us"].as_i64().unwrap());
    }
    let text_out = tiepoint(&["info", &capture]);
    let t = text(&text_out.stdout);
    assert!(
        t.contains("VLP-32C") && t.contains("2024-04-19 02:10:25"),
        "{t}"
    );

    let laz = format!(
        "{}/tests/fixtures/pointclouds/autzen_trim.laz",
        env!("CARGO_MANIFEST_DIR")
    );
    let out = tiepoint(&["info", &laz, "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["format"], "laz");
    assert_eq!(v["points"], 110_000);
}

#[test]
fn extract_writes_a_frame_and_refuses_what_it_cannot_do() {
    let dir = tempfile::tempdir().unwrap();
    let capture = format!(
        "{}/tests/fixtures/velodyne/hdl32e_moving_gprmc.pcap",
        env!("CARGO_MANIFEST_DIR")
    );
    let csv = dir.path().join("f.csv");
    let out = tiepoint(&[
        "extract",
        &capture,
        "--frame",
        "0",
        "-o",
        csv.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let body = std::fs::read_to_string(&csv).unwrap();
    let mut lines = body.lines();
    assert_eq!(
        lines.next(),
        Some("x,y,z,intensity,ring,azimuth_deg,time_us,return")
    );
    assert_eq!(lines.count(), 30_596);

    let out = tiepoint(&[
        "extract",
        &capture,
        "--frame",
        "9",
        "-o",
        csv.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("frame 9 does not exist: the capture has 1 frames"),
        "{}",
        text(&out.stderr)
    );
    let out = tiepoint(&[
        "extract",
        &capture,
        "-o",
        dir.path().join("f.xyz").to_str().unwrap(),
    ]);
    assert!(!out.status.success() && text(&out.stderr).contains(".csv, .pcd, .ply or .las"));
    let out = tiepoint(&["info", "/nonexistent/capture.pcap"]);
    assert!(!out.status.success() && text(&out.stderr).contains("/nonexistent/capture.pcap"));
}

/// A record length damaged in the middle of a capture (the sample VLP-16 capture, its middle
/// record made to claim more bytes than the file holds): `info` and `extract` read past it,
/// keep every other packet and say at which byte and how much they skipped, instead of
/// calling the capture cut off there.
#[test]
fn info_and_extract_say_where_a_damaged_capture_was_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let original = format!(
        "{}/tests/fixtures/velodyne/vlp16_600rpm.pcap",
        env!("CARGO_MANIFEST_DIR")
    );
    let mut b = std::fs::read(&original).unwrap();
    let mut offsets = Vec::new();
    let mut at = 24;
    while at + 16 <= b.len() {
        offsets.push(at);
        at += 16 + u32::from_le_bytes(b[at + 8..at + 12].try_into().unwrap()) as usize;
    }
    let at = offsets[offsets.len() / 2];
    let past_end = (b.len() - at + 1000) as u32;
    b[at + 8..at + 12].copy_from_slice(&past_end.to_le_bytes());
    let damaged = dir.path().join("damaged.pcap");
    std::fs::write(&damaged, &b).unwrap();
    let damaged = damaged.to_str().unwrap();

    let json = |path: &str| -> serde_json::Value {
        let out = tiepoint(&["info", path, "--json"]);
        assert!(out.status.success(), "{}", text(&out.stderr));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let (sound, v) = (json(&original), json(damaged));
    let packets = |v: &serde_json::Value| {
        v["data_packets"].as_u64().unwrap() + v["position_packets"].as_u64().unwrap()
    };
    assert_eq!(
        packets(&v) + 1,
        packets(&sound),
        "only the damaged record is lost"
    );
    let warnings = v["warnings"].to_string();
    assert!(
        warnings.contains(&format!("byte {at}:"))
            && warnings.contains("skipped")
            && !warnings.contains("cut off"),
        "{warnings}"
    );
    let out = tiepoint(&["info", damaged]);
    assert!(
        text(&out.stdout).contains(&format!("warning:  byte {at}:")),
        "{}",
        text(&out.stdout)
    );

    // The last frame, past the damage, extracts; the damage is said on the way.
    let last = v["frame_count"].as_u64().unwrap() - 1;
    let out = tiepoint(&[
        "extract",
        damaged,
        "--frame",
        &last.to_string(),
        "-o",
        dir.path().join("last.csv").to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains(&format!("byte {at}:")),
        "{}",
        text(&out.stderr)
    );
}

/// `tiepoint record` as an engineer runs it over SSH: it listens, the sensor (the sample
/// site's NE capture replayed) sends, Ctrl+C stops it, and the pcap it leaves is complete:
/// it opens with the same frames as the capture that was sent. A sensor that never sends is
/// a sentence and a failure.
#[cfg(unix)]
#[test]
fn record_writes_a_complete_pcap_and_stops_cleanly_at_ctrl_c() {
    use std::io::BufRead;
    use std::ops::ControlFlow;
    use std::process::Stdio;
    use tiepoint_cloud::velodyne::DecodeOptions;
    use tiepoint_cloud::{OpenOptions, open_path};

    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("site.pcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args(["record", "-o", out_path.to_str().unwrap()])
        .args(["--bind", "127.0.0.1", "--port", "0", "--position-port", "0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut first = String::new();
    stderr.read_line(&mut first).unwrap();
    let addr: std::net::SocketAddr = first
        .split_whitespace()
        .nth(2)
        .and_then(|a| a.parse().ok())
        .unwrap_or_else(|| panic!("no address in {first:?}"));
    let capture = PathBuf::from(sample("site/ne.pcap"));
    let options = tiepoint_cloud::live::ReplayOptions {
        to: addr,
        position_to: Some("127.0.0.1:9".parse().unwrap()),
        // As the sensor sends: UDP gives no second chance to a packet a busy machine misses.
        rate: 1.0,
        looping: false,
    };
    let sent = tiepoint_cloud::live::replay(
        &capture,
        &options,
        &std::sync::atomic::AtomicBool::new(false),
    )
    .unwrap();
    // Another device on the port: a datagram of no Velodyne size, and one of a data
    // packet's size that is not one. Neither is data; both are said at the end.
    let stray = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    stray.send_to(&[0u8; 3000], addr).unwrap();
    stray.send_to(&[0x55u8; 1206], addr).unwrap();
    // Time for the recorder to take the last datagrams off the socket, even on a busy machine.
    std::thread::sleep(std::time::Duration::from_millis(1000));
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "exit {:?}", out.status);
    let said = text(&out.stdout);
    assert!(
        said.contains(&format!("recorded {} data", sent.data_packets))
            && said.contains("1 datagram of the wrong size")
            && said.contains("1 of a data packet's size but not Velodyne data"),
        "{said}"
    );

    let open = |p: &Path| {
        let mut src = open_path(p, &OpenOptions::default(), &mut |_| {
            ControlFlow::Continue(())
        })
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        (0..src.frame_count())
            .map(|k| src.frame(k, &DecodeOptions::default()).unwrap())
            .collect::<Vec<_>>()
    };
    let (recorded, original) = (open(&out_path), open(&capture));
    assert_eq!(recorded.len(), original.len());
    for (k, (a, b)) in recorded.iter().zip(&original).enumerate() {
        assert_eq!(a.positions, b.positions, "frame {k}");
    }

    // Nobody sends: a failure that says where it listened and what to check.
    let out = tiepoint(&[
        "record",
        "-o",
        dir.path().join("empty.pcap").to_str().unwrap(),
        "--bind",
        "127.0.0.1",
        "--port",
        "0",
        "--position-port",
        "0",
        "--seconds",
        "0.5",
    ]);
    assert!(!out.status.success());
    let e = text(&out.stderr);
    assert!(e.contains("no data packets arrived on 127.0.0.1:"), "{e}");
}

/// The sample NE pairs with one pair's reference replaced (`lat`, `lon`), in `dir`.
fn with_blunder(dir: &Path, id: &str, lat: f64, lon: f64) -> PathBuf {
    let text = std::fs::read_to_string(sample("ne_pairs.csv")).unwrap();
    let moved: Vec<String> = text
        .lines()
        .map(|l| {
            if l.starts_with(&format!("{id},")) {
                let mut cols: Vec<String> = l.split(',').map(str::to_string).collect();
                cols[5] = lat.to_string();
                cols[6] = lon.to_string();
                cols.join(",")
            } else {
                l.to_string()
            }
        })
        .collect();
    let path = dir.join(format!("{id}_blunder.csv"));
    std::fs::write(&path, moved.join("\n") + "\n").unwrap();
    path
}

/// One pair ~5,000 km off (NE16 at 64.19° N, 171.01° W): every model's refusal names it with
/// its line, and `analyze` does too. Before, rigid and horizontal said only "the fitted
/// calibration is not usable: `sensor` is wrong: ellipsoidal height −61676 m …".
#[test]
fn fit_and_analyze_name_a_grossly_wrong_pair_with_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let pairs = with_blunder(dir.path(), "NE16", 64.19, -171.01);
    let line = std::fs::read_to_string(&pairs)
        .unwrap()
        .lines()
        .position(|l| l.starts_with("NE16,"))
        .unwrap()
        + 1;
    let named = format!("pair `NE16` (line {line}) looks wrong: ");
    for model in ["rigid", "similarity", "affine", "horizontal"] {
        let out = tiepoint(&["fit", "--pairs", pairs.to_str().unwrap(), "--model", model]);
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{model}: {err}");
        assert!(
            err.contains(&named) && err.contains("without it"),
            "{model}: {err}"
        );
    }
    let out = tiepoint(&["analyze", "--pairs", pairs.to_str().unwrap()]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains(&named), "{err}");
}

/// A pair ~100 km off still gives a rigid fit (flagged): `analyze` says that a leave-one-out
/// RMSE of tens of km is no calibration's and names the pair, instead of recommending rigid
/// on it in silence.
#[test]
fn analyze_does_not_recommend_an_absurd_fit_without_naming_the_pair() {
    let dir = tempfile::tempdir().unwrap();
    let pairs = with_blunder(dir.path(), "NE16", 40.5, -119.8088);
    let out = tiepoint(&["analyze", "--pairs", pairs.to_str().unwrap()]);
    let (said, err) = (text(&out.stdout), text(&out.stderr));
    assert!(out.status.success(), "{err}");
    let recommended = said
        .lines()
        .find(|l| l.starts_with("recommended:"))
        .unwrap_or_else(|| panic!("{said}"));
    assert!(
        recommended.contains("no calibration's") && recommended.contains("pair NE16 looks wrong"),
        "{recommended}"
    );
    assert!(
        said.lines()
            .any(|l| l.starts_with("warning: possible mis-click: pair NE16")),
        "{said}"
    );
}

/// Ctrl+C during a long `fit` or `analyze` cancels it and exits 130, as `apply` does (it
/// exited 1).
#[cfg(unix)]
#[test]
fn a_cancelled_fit_or_analyze_exits_130() {
    use tiepoint_core::geodesy::{Geodetic, LocalFrame};
    use tiepoint_core::pairs::{Pair, write_pairs_csv};
    let dir = tempfile::tempdir().unwrap();
    let frame = LocalFrame::new(Geodetic::lat_lon_h(39.5446, -119.8089, 1370.0));
    let make = |n: usize| {
        let pairs: Vec<Pair> = (0..n)
            .map(|i| {
                let a = i as f64 * 0.37;
                let r = 5.0 + (i % 60) as f64;
                let p = [r * a.cos(), r * a.sin(), -3.0 + 0.01 * (i % 7) as f64];
                let g = frame.reverse(&nalgebra::Vector3::new(p[0], p[1], p[2] + 4.0));
                Pair::surveyed(format!("P{i}"), p, g)
            })
            .collect();
        let path = dir.path().join(format!("pairs{n}.csv"));
        write_pairs_csv(&path, &pairs).unwrap();
        path
    };
    // Big enough to run for seconds on a fast machine; the signal goes once the command
    // reports progress (after its first second), so the test does not race the work. The
    // horizontal model refits per pair for its leave-one-out (the others take it in closed
    // form, 20,000 pairs in well under a second).
    for (command, pairs, model) in [
        ("fit", make(20_000), "horizontal"),
        ("analyze", make(6_000), "rigid"),
    ] {
        use std::io::BufRead;
        let mut child = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
            .args([
                command,
                "--pairs",
                pairs.to_str().unwrap(),
                "--model",
                model,
            ])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = std::io::BufReader::new(child.stderr.take().unwrap()).lines();
        let mut err = String::new();
        for line in lines.by_ref() {
            let line = line.unwrap();
            err.push_str(&line);
            err.push('\n');
            if line.contains("Ctrl+C cancels") {
                break;
            }
        }
        // SAFETY: signals our own child.
        assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
        for line in lines {
            err.push_str(&line.unwrap());
            err.push('\n');
        }
        let status = child.wait().unwrap();
        assert_eq!(status.code(), Some(130), "{command}: {err}");
        assert!(
            err.contains("the calibration was cancelled") && err.contains("Ctrl+C"),
            "{command}: {err}"
        );
    }
}

#[test]
fn height_converts_through_the_geoid_both_ways() {
    // PROJ's EGM96 undulation at the Autzen stadium (tests/fixtures/geoid_egm96_proj.csv).
    let proj_n = -22.392805256423117;
    let out = tiepoint(&[
        "height",
        "44.0565089",
        "-123.06915",
        "--orthometric",
        "120",
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    for key in [
        "lat_deg",
        "lon_deg",
        "ellipsoidal_m",
        "orthometric_m",
        "undulation_m",
    ] {
        assert!(v[key].is_f64(), "{key} in {v}");
    }
    assert_eq!(v["geoid"], "egm96");
    assert!(
        (v["undulation_m"].as_f64().unwrap() - proj_n).abs() < 1e-9,
        "{v}"
    );
    let h = v["ellipsoidal_m"].as_f64().unwrap();
    assert!((h - (120.0 + proj_n)).abs() < 1e-9, "{v}");
    // And back.
    let back = tiepoint(&[
        "height",
        "44.0565089",
        "-123.06915",
        "--ellipsoidal",
        &h.to_string(),
        "--json",
    ]);
    let b: serde_json::Value = serde_json::from_slice(&back.stdout).expect("JSON");
    assert!(
        (b["orthometric_m"].as_f64().unwrap() - 120.0).abs() < 1e-9,
        "{b}"
    );
    // The text form names both datums and gives units.
    let plain =
        text(&tiepoint(&["height", "44.0565089", "-123.06915", "--orthometric", "120"]).stdout);
    assert!(
        plain.contains("ellipsoidal") && plain.contains("EGM96") && plain.contains(" m "),
        "{plain}"
    );
    // Swapped coordinates, no height, an unknown model: each refused with a sentence.
    for (args, needle) in [
        (
            vec!["height", "-123.06915", "44.0565089", "--orthometric", "1"],
            "swapped",
        ),
        (vec!["height", "44", "-123"], "--orthometric"),
        (
            vec![
                "height",
                "44",
                "-123",
                "--orthometric",
                "1",
                "--geoid",
                "egm2008",
            ],
            "not bundled",
        ),
        (
            vec!["height", "44", "-123", "--orthometric", "abc"],
            "not a number",
        ),
    ] {
        let out = tiepoint(&args);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(
            text(&out.stderr).contains(needle),
            "{args:?}: {}",
            text(&out.stderr)
        );
    }
}

/// Issue 18's map-only job on real data: Autzen's orthophoto pairs (no heights), a 6 m pole,
/// and an elevation layer made from the cloud's real LiDAR ground
/// (scripts/make_autzen_elevation.py): the sensor's height comes out within 1 m of the truth.
#[test]
fn a_map_only_fit_takes_the_ground_under_the_sensor_from_an_elevation_layer() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let truth: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixtures.join("autzen_sensor/truth.json")).unwrap(),
    )
    .unwrap();
    let mut body = String::from("id,label,x,y,z,lat,lon,h,source,enabled\n");
    for (k, f) in truth["pairing_features"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        let l = &f["lidar"];
        body += &format!(
            "F{k},feature,{},{},{},{},{},,map,true\n",
            l[0], l[1], l[2], f["lat_deg"], f["lon_deg"]
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let pairs = write(dir.path(), "map_pairs.csv", &body);
    let layer = fixtures.join("autzen_elevation");
    let out = tiepoint(&[
        "fit",
        "--pairs",
        &pairs,
        "--model",
        "horizontal",
        "--sensor-height",
        "6",
        "--elevation",
        layer.to_str().unwrap(),
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("the ground under the sensor"),
        "{}",
        text(&out.stderr)
    );
    let doc = CalibrationDocument::from_json(&text(&out.stdout), "stdout").unwrap();
    let truth_h = truth["sensor"]["h_m"].as_f64().unwrap();
    println!(
        "elevation layer: sensor h {:.3} m, truth {truth_h:.3} m",
        doc.sensor.h_m
    );
    assert!(
        // The bar is 1 m; under the sensor the layer is the pole base's own return.
        (doc.sensor.h_m - truth_h).abs() < 0.05,
        "sensor h {} m, truth {truth_h} m",
        doc.sensor.h_m
    );
    let v = doc.vertical.as_ref().unwrap();
    assert_eq!(
        (v.source.as_str(), v.geoid.as_deref()),
        ("ground", Some("egm96"))
    );
    // `height` reads the same layer at a place; outside it, a sentence.
    let base = &truth["pole_base"];
    let lat = base["lat_deg"].as_f64().unwrap().to_string();
    let lon = base["lon_deg"].as_f64().unwrap().to_string();
    let out = tiepoint(&[
        "height",
        &lat,
        &lon,
        "--elevation",
        layer.to_str().unwrap(),
        "--json",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let h = v["ellipsoidal_m"].as_f64().unwrap();
    assert!((h - base["h_m"].as_f64().unwrap()).abs() < 0.05, "{v}");
    let out = tiepoint(&[
        "height",
        "45",
        "-123",
        "--elevation",
        layer.to_str().unwrap(),
    ]);
    assert!(
        !out.status.success() && text(&out.stderr).contains("does not cover"),
        "{}",
        text(&out.stderr)
    );
    // The wrong encoding reads kilometres: refused, with the likely cause.
    let out = tiepoint(&[
        "height",
        &lat,
        &lon,
        "--elevation",
        layer.to_str().unwrap(),
        "--elevation-encoding",
        "terrain-rgb",
    ]);
    assert!(
        !out.status.success() && text(&out.stderr).contains("encoding"),
        "{}",
        text(&out.stderr)
    );
    // An empty folder is no elevation layer, and says so.
    let out = tiepoint(&[
        "fit",
        "--pairs",
        &pairs,
        "--model",
        "horizontal",
        "--sensor-height",
        "6",
        "--elevation",
        dir.path().to_str().unwrap(),
    ]);
    assert!(
        !out.status.success() && text(&out.stderr).contains("holds no tiles"),
        "{}",
        text(&out.stderr)
    );
}

/// `tiepoint autopair` on the sample site: from NE's five starter pairs, at least 30 of the
/// survey's features, written as pairs with source `auto` and a confidence; bad input is a
/// sentence.
#[test]
fn autopair_finds_the_survey_from_five_starter_pairs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("found.csv");
    let o = tiepoint(&[
        "autopair",
        "--pairs",
        &sample("site/ne_starter_pairs.csv"),
        "--survey",
        &sample("site/survey.csv"),
        &sample("site/ne.pcap"),
        "-o",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let accepted = report["accepted"].as_array().unwrap();
    assert!(accepted.len() >= 30, "{}", accepted.len());
    assert!(
        accepted
            .iter()
            .all(|p| p["confidence"].as_f64().unwrap() >= 0.5)
    );
    let pairs = tiepoint_core::pairs::read_pairs_csv(&out).unwrap();
    let auto: Vec<_> = pairs
        .iter()
        .filter(|p| p.source == tiepoint_core::pairs::Source::Auto)
        .collect();
    assert_eq!(auto.len(), accepted.len());
    assert!(auto.iter().all(|p| p.confidence.is_some() && p.is_fit()));
    assert_eq!(pairs.len(), 5 + auto.len());
    // The found pairs fit: `tiepoint fit` takes the file as it is.
    assert!(
        tiepoint(&["fit", "--pairs", out.to_str().unwrap()])
            .status
            .success()
    );

    let bad = tiepoint(&[
        "autopair",
        "--pairs",
        &sample("site/ne_starter_pairs.csv"),
        "--survey",
        &sample("site/survey.csv"),
        &sample("site/ne.pcap"),
        "-o",
        out.to_str().unwrap(),
        "--min-confidence",
        "1.5",
    ]);
    assert!(!bad.status.success());
    assert!(text(&bad.stderr).contains("--min-confidence 1.5 is not between 0 and 1"));
    let two = write(
        dir.path(),
        "two.csv",
        "id,label,x,y,z,lat,lon,h,source,enabled\nA,a,1,2,-2,39.5446,-119.8088,1370,gnss,true\nB,b,5,2,-2,39.5447,-119.8089,1370,gnss,true\n",
    );
    let few = tiepoint(&[
        "autopair",
        "--pairs",
        &two,
        "--survey",
        &sample("site/survey.csv"),
        &sample("site/ne.pcap"),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!few.status.success());
    assert!(
        text(&few.stderr).contains("cannot be fitted to search from"),
        "{}",
        text(&few.stderr)
    );
}

/// `tiepoint fit --model horizontal --level-from`: map-only pairs of NE with its mounting
/// height; levelled, the GNSS check points' heights are right to decimetres, where the level
/// assumption is off by more than half a metre; the document records the level.
#[test]
fn fit_level_from_a_capture_puts_map_only_heights_right() {
    let dir = tempfile::tempdir().unwrap();
    let mut rows = vec!["id,label,x,y,z,lat,lon,h,source,enabled,sigma_h,sigma_v,role".to_string()];
    for (k, p) in
        tiepoint_core::pairs::read_pairs_csv(Path::new(&sample("site/ne_survey_pairs.csv")))
            .unwrap()
            .iter()
            .enumerate()
    {
        let [x, y, z] = p.point_in_lidar.unwrap();
        let (h, source, role) = if k % 2 == 0 {
            (String::new(), "map", "fit")
        } else {
            (p.h_m.unwrap().to_string(), "gnss", "check")
        };
        rows.push(format!(
            "{},{},{x},{y},{z},{},{},{h},{source},true,,,{role}",
            p.id, p.label, p.lat_deg, p.lon_deg
        ));
    }
    let pairs = write(dir.path(), "map.csv", &(rows.join("\n") + "\n"));
    let worst_vertical = |level: bool| {
        let mut args = vec![
            "fit",
            "--pairs",
            &pairs,
            "--model",
            "horizontal",
            "--sensor-height",
            "2.74",
            "--ground-ellipsoidal",
            "1370.15",
            "--json",
        ];
        let capture = sample("site/ne.pcap");
        if level {
            args.extend(["--level-from", capture.as_str()]);
        }
        let o = tiepoint(&args);
        assert!(o.status.success(), "{}", text(&o.stderr));
        let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let worst = doc["pairs"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|p| p["role"] == "check")
            .map(|p| p["residual_enu_m"][2].as_f64().unwrap().abs())
            .fold(0.0, f64::max);
        (worst, doc)
    };
    let (level_assumed, doc) = worst_vertical(false);
    assert!(doc.get("levelling").is_none());
    let (levelled, doc) = worst_vertical(true);
    println!(
        "check points' worst vertical: {level_assumed:.3} m taken as level, {levelled:.3} m levelled"
    );
    assert!(level_assumed >= 0.5, "{level_assumed}");
    assert!(levelled < 0.2, "{levelled}");
    let l = &doc["levelling"];
    assert!((l["roll_deg"].as_f64().unwrap() - 0.9).abs() < 0.05, "{l}");
    assert!((l["pitch_deg"].as_f64().unwrap() + 1.6).abs() < 0.05, "{l}");
    assert!(l["from"].as_str().unwrap().starts_with("ne.pcap"));
    // Levelling is for the horizontal model; the others fit their own tilt.
    let rigid = tiepoint(&[
        "fit",
        "--pairs",
        &sample("site/ne_survey_pairs.csv"),
        "--level-from",
        &sample("site/ne.pcap"),
    ]);
    assert!(!rigid.status.success());
    assert!(
        text(&rigid.stderr).contains("levels the horizontal model only"),
        "{}",
        text(&rigid.stderr)
    );
}

/// Levelling a real cloud without a survey: the Autzen scenario's aerial LiDAR (PDAL's),
/// moved into a sensor tilted by pitch 1.5°, roll −0.8°: the ground's normal within 0.1°.
#[test]
fn levelling_the_autzen_cloud_finds_the_scenarios_tilt() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/autzen_sensor");
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixtures.join("truth.json")).unwrap())
            .unwrap();
    let mut source = tiepoint_cloud::open_path(
        &fixtures.join("cloud.las"),
        &tiepoint_cloud::OpenOptions::default(),
        &mut |_| std::ops::ControlFlow::Continue(()),
    )
    .unwrap();
    let level = tiepoint_workflow::levelling::level_from_source(
        &mut source,
        0..1,
        &Default::default(),
        "cloud.las",
    )
    .unwrap();
    let (roll, pitch) = (
        truth["sensor"]["roll_deg"].as_f64().unwrap(),
        truth["sensor"]["pitch_deg"].as_f64().unwrap(),
    );
    let want = tiepoint_core::level::Level {
        roll_deg: roll,
        pitch_deg: pitch,
        ..level.clone()
    }
    .normal();
    let off = level.normal().angle(&want).to_degrees();
    println!("autzen: {} — {off:.3}° from the truth", level.sentence());
    assert!(off < 0.1, "{off}° off: {level:?}");
}

/// `tiepoint sample-site` says where the window's sample site is, from any folder; named
/// elsewhere by `TIEPOINT_SAMPLE_SITE`, it says where it looked and how to write one there.
#[test]
fn sample_site_is_found_from_anywhere_and_a_missing_one_is_explained() {
    let elsewhere = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .arg("sample-site")
        .current_dir(elsewhere.path())
        .env_remove("TIEPOINT_SAMPLE_SITE")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let found = PathBuf::from(text(&out.stdout).trim());
    assert!(
        found.is_absolute() && found.join("project.json").is_file(),
        "{found:?}"
    );

    let missing = elsewhere.path().join("no site here");
    let out = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .arg("sample-site")
        .env("TIEPOINT_SAMPLE_SITE", &missing)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = text(&out.stderr);
    assert!(
        err.contains(&missing.display().to_string())
            && err.contains("tiepoint simulate --out")
            && !err.contains("panicked"),
        "{err}"
    );
    // What it says to run writes a site the program then finds.
    let sim = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args(["simulate", "--small", "--frames", "2", "--out"])
        .arg(&missing)
        .output()
        .unwrap();
    assert!(sim.status.success(), "{}", text(&sim.stderr));
    let out = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .arg("sample-site")
        .env("TIEPOINT_SAMPLE_SITE", &missing)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(
        PathBuf::from(text(&out.stdout).trim()),
        missing.canonicalize().unwrap()
    );
}
