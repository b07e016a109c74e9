//! The robustness matrix: every command on generated nonsense, each run with a wall-clock
//! guard, counted. The goal is zero of each: panics, hangs, non-finite numbers in any output,
//! and nonsense accepted with exit 0.
//!
//! Families: pairs (fit, analyze), calibration documents (export, apply, refine, sync), track
//! tables (apply), point clouds with damaged headers and points and damaged captures (info,
//! extract, apply), clock offsets (sync). Each case says what a user should get: a refusal (exit ≠ 0 with a sentence
//! naming the file), or success (a valid run, with finite outputs).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Far above any case's run time here (milliseconds to a few seconds); a hang is forever.
/// `TIEPOINT_GUARD_S` shortens it (counting an older build's hangs).
fn guard() -> Duration {
    let s = std::env::var("TIEPOINT_GUARD_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(120);
    Duration::from_secs(s)
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Expect {
    /// Nonsense: exit ≠ 0, and stderr is a sentence naming `needle` (the file or field),
    /// from tiepoint (`tiepoint: …`) or its argument parser (`error: …`).
    Refused(&'static str),
    /// A valid input: exit 0, finite outputs.
    Accepted,
    /// Damaged but usable: exit 0 with a warning holding `needle`, finite outputs.
    Warned(&'static str),
    /// Either a result or a refusal is right (a gross blunder in a fit), but it must return.
    Returns,
}

struct Case {
    family: &'static str,
    name: String,
    args: Vec<String>,
    expect: Expect,
    /// Files the run writes, checked for non-finite numbers.
    outputs: Vec<PathBuf>,
}

#[derive(Default)]
struct Counts {
    cases: usize,
    panics: Vec<String>,
    hangs: Vec<String>,
    non_finite: Vec<String>,
    accepted_nonsense: Vec<String>,
    wrong: Vec<String>,
}

fn sample(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("sample_data")
        .join(name)
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// Runs the binary with a guard; `None` when it did not finish in time (it is killed).
/// `TIEPOINT_UNDER_TEST` runs another build instead (to count an older one's faults).
fn run_guarded(args: &[String]) -> Option<(Option<i32>, String, String)> {
    let binary = std::env::var_os("TIEPOINT_UNDER_TEST")
        .unwrap_or_else(|| env!("CARGO_BIN_EXE_tiepoint").into());
    run_binary(&binary, args)
}

/// Makes a case's input with this build (whatever build is under test).
fn run_setup(args: &[String]) -> Option<(Option<i32>, String, String)> {
    run_binary(env!("CARGO_BIN_EXE_tiepoint").as_ref(), args)
}

fn run_binary(binary: &std::ffi::OsStr, args: &[String]) -> Option<(Option<i32>, String, String)> {
    let mut child = Command::new(binary)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start tiepoint");
    // Drain both pipes on threads so a chatty child cannot block on a full pipe.
    let mut out = child.stdout.take().expect("stdout");
    let mut err = child.stderr.take().expect("stderr");
    let t_out = std::thread::spawn(move || {
        let mut b = Vec::new();
        let _ = out.read_to_end(&mut b);
        b
    });
    let t_err = std::thread::spawn(move || {
        let mut b = Vec::new();
        let _ = err.read_to_end(&mut b);
        b
    });
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait") {
            break Some(status);
        }
        if started.elapsed() > guard() {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let stdout = String::from_utf8_lossy(&t_out.join().unwrap_or_default()).into_owned();
    let stderr = String::from_utf8_lossy(&t_err.join().unwrap_or_default()).into_owned();
    status.map(|st| (st.code(), stdout, stderr))
}

/// Whether a text holds a non-finite number token (NaN, inf) — JSON, CSV, YAML, XML outputs.
fn has_non_finite(text: &str) -> bool {
    text.split(|c: char| !(c.is_ascii_alphanumeric() || c == '.' || c == '-' || c == '+'))
        .any(|tok| {
            let t = tok.trim_start_matches(['-', '+']).to_ascii_lowercase();
            t == "nan" || t == "inf" || t == "infinity"
        })
}

fn judge(case: &Case, counts: &mut Counts) {
    counts.cases += 1;
    let id = format!("{} / {}", case.family, case.name);
    for o in &case.outputs {
        let _ = std::fs::remove_file(o);
    }
    let Some((code, stdout, stderr)) = run_guarded(&case.args) else {
        counts.hangs.push(id);
        return;
    };
    if code == Some(101) || stderr.contains("panicked at") {
        counts.panics.push(format!("{id}: {stderr}"));
        return;
    }
    let mut texts = vec![stdout.clone()];
    for o in &case.outputs {
        if let Ok(bytes) = std::fs::read(o) {
            texts.push(String::from_utf8_lossy(&bytes).into_owned());
        }
    }
    if texts.iter().any(|t| has_non_finite(t)) {
        counts.non_finite.push(id.clone());
    }
    let ok = code == Some(0);
    match case.expect {
        Expect::Refused(needle) => {
            if ok {
                counts.accepted_nonsense.push(format!("{id}: {stdout}"));
            } else if !stderr.contains(needle)
                || !(stderr.starts_with("tiepoint") || stderr.starts_with("error:"))
            {
                counts.wrong.push(format!(
                    "{id}: expected a sentence naming {needle:?}, got: {stderr}"
                ));
            }
            for o in &case.outputs {
                if o.exists() {
                    counts
                        .wrong
                        .push(format!("{id}: refused but wrote {}", o.display()));
                }
            }
        }
        Expect::Accepted => {
            if !ok {
                counts
                    .wrong
                    .push(format!("{id}: refused a valid input: {stderr}"));
            }
        }
        Expect::Warned(needle) => {
            // `info` prints its warnings in its report (stdout), the others on stderr.
            if !ok || !(stderr.contains(needle) || stdout.contains(needle)) {
                counts.wrong.push(format!(
                    "{id}: expected exit 0 with a warning naming {needle:?}, got {code:?}: {stderr}"
                ));
            }
        }
        Expect::Returns => {
            if !ok && stderr.trim().is_empty() {
                counts.wrong.push(format!("{id}: failed without a word"));
            }
        }
    }
}

/// The bundled NE pairs with one field of one row replaced.
fn edited_pairs(dir: &Path, name: &str, id: &str, column: &str, value: &str) -> PathBuf {
    let text = std::fs::read_to_string(sample("ne_pairs.csv")).unwrap();
    let header: Vec<&str> = text
        .lines()
        .find(|l| l.starts_with("id,"))
        .unwrap()
        .split(',')
        .collect();
    let col = header.iter().position(|h| *h == column).unwrap();
    let out: Vec<String> = text
        .lines()
        .map(|l| {
            if l.starts_with(&format!("{id},")) {
                let mut f: Vec<&str> = l.split(',').collect();
                f[col] = value;
                f.join(",")
            } else {
                l.to_string()
            }
        })
        .collect();
    let path = dir.join(name);
    std::fs::write(&path, out.join("\n") + "\n").unwrap();
    path
}

fn pair_cases(dir: &Path, cases: &mut Vec<Case>) {
    // Issue 39, item 5: one reference for several LiDAR points: `analyze` said the fit
    // "scales the LiDAR by NaN".
    let one_place = dir.join("one-place.csv");
    std::fs::write(
        &one_place,
        "id,label,x,y,z,lat,lon,h,source,enabled\n\
         A,,1,2,-3,39.5446,-119.8089,1370,gnss,true\n\
         B,,14,5,-3,39.5446,-119.8089,1370,gnss,true\n\
         C,,7,-11,-2,39.5446,-119.8089,1370,gnss,true\n",
    )
    .unwrap();
    cases.push(Case {
        family: "pairs",
        name: "analyze: three LiDAR points, one reference".into(),
        args: vec!["analyze".into(), "--pairs".into(), s(&one_place)],
        expect: Expect::Returns,
        outputs: vec![],
    });
    let nonsense = [
        ("lon 200", "NE03", "lon", "200"),
        ("lon 360", "NE03", "lon", "360"),
        ("lon -181", "NE03", "lon", "-181"),
        ("lat 91", "NE04", "lat", "91"),
        ("lat -90.5", "NE04", "lat", "-90.5"),
        ("lat NaN", "NE04", "lat", "NaN"),
        ("lon inf", "NE04", "lon", "inf"),
        ("h 20000", "NE05", "h", "20000"),
        ("h -5000", "NE05", "h", "-5000"),
        ("h 1e308", "NE05", "h", "1e308"),
        ("x NaN", "NE05", "x", "NaN"),
        ("x 1e6 (millimetres)", "NE05", "x", "12661.2"),
        ("sigma -1", "NE05", "sigma_h", "-1"),
    ];
    for (k, (name, id, column, value)) in nonsense.into_iter().enumerate() {
        let path = edited_pairs(dir, &format!("bad{k}.csv"), id, column, value);
        let out = dir.join(format!("bad{k}.json"));
        cases.push(Case {
            family: "pairs",
            name: format!("fit: {name}"),
            args: vec![
                "fit".into(),
                "--pairs".into(),
                s(&path),
                "-o".into(),
                s(&out),
            ],
            expect: Expect::Refused("line"),
            outputs: vec![out],
        });
        cases.push(Case {
            family: "pairs",
            name: format!("analyze: {name}"),
            args: vec![
                "analyze".into(),
                "--pairs".into(),
                s(&path),
                "--draws".into(),
                "2".into(),
            ],
            expect: Expect::Refused("line"),
            outputs: vec![],
        });
    }
    // Gross typos that are places on Earth: every model returns, fit or sentence.
    let typos = [
        ("NE03 lon -119.7 (the report)", "NE03", "lon", "-119.7"),
        ("NE03 at lon 180", "NE03", "lon", "180"),
        ("NE07 lat 3.5442", "NE07", "lat", "3.5441906139"),
        (
            "NE09 lon 119.8 (sign lost)",
            "NE09",
            "lon",
            "119.8095117311",
        ),
        ("NE10 h 137.0", "NE10", "h", "137.0094"),
        ("NE11 x 314.3", "NE11", "x", "314.314"),
    ];
    for (k, (name, id, column, value)) in typos.into_iter().enumerate() {
        let path = edited_pairs(dir, &format!("typo{k}.csv"), id, column, value);
        for model in ["rigid", "similarity", "affine", "horizontal"] {
            let out = dir.join(format!("typo{k}-{model}.json"));
            cases.push(Case {
                family: "pairs",
                name: format!("fit --model {model}: {name}"),
                args: vec![
                    "fit".into(),
                    "--pairs".into(),
                    s(&path),
                    "--model".into(),
                    model.into(),
                    "-o".into(),
                    s(&out),
                ],
                expect: Expect::Returns,
                outputs: vec![out],
            });
        }
        cases.push(Case {
            family: "pairs",
            name: format!("analyze: {name}"),
            args: vec![
                "analyze".into(),
                "--pairs".into(),
                s(&path),
                "--draws".into(),
                "2".into(),
            ],
            expect: Expect::Returns,
            outputs: vec![],
        });
    }
}

/// A good calibration from the bundled pairs, as JSON.
fn good_document(dir: &Path) -> serde_json::Value {
    let out = dir.join("good.json");
    let args = vec![
        "fit".into(),
        "--pairs".into(),
        s(&sample("ne_pairs.csv")),
        "-o".into(),
        s(&out),
    ];
    let (code, _, stderr) = run_setup(&args).expect("fit returns");
    assert_eq!(code, Some(0), "{stderr}");
    serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
}

fn document_cases(dir: &Path, cases: &mut Vec<Case>) {
    let good = good_document(dir);
    let edit = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut v = good.clone();
        f(&mut v);
        v
    };
    let scaled = |v: &mut serde_json::Value, key: &str, by: f64| {
        for r in 0..3 {
            for c in 0..3 {
                let x = v[key][r][c].as_f64().unwrap();
                v[key][r][c] = (x * by).into();
            }
        }
    };
    let docs: Vec<(&str, serde_json::Value)> = vec![
        (
            "zero matrices",
            edit(&|v| {
                v["enu_from_lidar"] = serde_json::to_value([[0.0f64; 4]; 4]).unwrap();
                v["ecef_from_lidar"] = serde_json::to_value([[0.0f64; 4]; 4]).unwrap();
            }),
        ),
        (
            "singular ENU",
            edit(&|v| v["enu_from_lidar"][2] = serde_json::json!([0.0, 0.0, 0.0, 0.0])),
        ),
        (
            "1e308 in a matrix",
            edit(&|v| v["ecef_from_lidar"][0][0] = 1e308.into()),
        ),
        (
            "rigid but sheared",
            edit(&|v| v["enu_from_lidar"][0][1] = 0.25.into()),
        ),
        (
            "rigid but scaled by 2",
            edit(&|v| {
                scaled(v, "enu_from_lidar", 2.0);
                scaled(v, "ecef_from_lidar", 2.0);
            }),
        ),
        (
            "origin lat 91",
            edit(&|v| v["origin"]["lat_deg"] = 91.0.into()),
        ),
        (
            "origin lon 200",
            edit(&|v| v["origin"]["lon_deg"] = 200.0.into()),
        ),
        ("origin h 1e9", edit(&|v| v["origin"]["h_m"] = 1e9.into())),
        ("version 0", edit(&|v| v["version"] = 0.into())),
        ("version 7", edit(&|v| v["version"] = 7.into())),
        (
            "matrices 1 km apart",
            edit(&|v| {
                let x = v["ecef_from_lidar"][1][3].as_f64().unwrap();
                v["ecef_from_lidar"][1][3] = (x + 1000.0).into();
            }),
        ),
        ("not JSON", serde_json::Value::String("{ not json".into())),
        (
            "other format",
            edit(&|v| v["format"] = "pdal-pipeline".into()),
        ),
    ];
    let cloud = dir.join("cloud.csv");
    std::fs::write(&cloud, "x,y,z\n1,2,-3\n10,-4,-2.5\n30,20,-3.3\n").unwrap();
    let other = dir.join("other.json");
    std::fs::write(&other, good.to_string()).unwrap();
    let keypoints = dir.join("keys.csv");
    std::fs::write(
        &keypoints,
        "x,y,z\n1.7,0.1,-2.8\n19.4,-10.6,-3.1\n12.7,18.3,-3.4\n",
    )
    .unwrap();
    let sw = sample("site/sw.pcap");
    let ne = sample("site/ne.pcap");
    for (k, (name, doc)) in docs.into_iter().enumerate() {
        let path = dir.join(format!("doc{k}.json"));
        let text = match &doc {
            serde_json::Value::String(raw) => raw.clone(),
            v => v.to_string(),
        };
        std::fs::write(&path, text).unwrap();
        let named = Expect::Refused("doc");
        for format in ["pdal", "cloudcompare", "ros2", "v2x"] {
            let out = dir.join(format!("doc{k}.{format}.out"));
            cases.push(Case {
                family: "documents",
                name: format!("export {format}: {name}"),
                args: vec![
                    "export".into(),
                    "--calib".into(),
                    s(&path),
                    "--format".into(),
                    format.into(),
                    "-o".into(),
                    s(&out),
                ],
                expect: named,
                outputs: vec![out],
            });
        }
        let out = dir.join(format!("doc{k}.mapped.csv"));
        cases.push(Case {
            family: "documents",
            name: format!("apply: {name}"),
            args: vec![
                "apply".into(),
                "--calib".into(),
                s(&path),
                s(&cloud),
                "-o".into(),
                s(&out),
            ],
            expect: named,
            outputs: vec![out],
        });
        let out = dir.join(format!("doc{k}.refined.json"));
        cases.push(Case {
            family: "documents",
            name: format!("refine: {name}"),
            args: vec![
                "refine".into(),
                "--target".into(),
                s(&other),
                "--source".into(),
                s(&path),
                "--target-keypoints".into(),
                s(&keypoints),
                "--source-keypoints".into(),
                s(&keypoints),
                "-o".into(),
                s(&out),
            ],
            expect: named,
            outputs: vec![out],
        });
        cases.push(Case {
            family: "documents",
            name: format!("sync --calibrations: {name}"),
            args: vec![
                "sync".into(),
                s(&ne),
                s(&sw),
                "--calibrations".into(),
                s(&other),
                s(&path),
            ],
            expect: named,
            outputs: vec![],
        });
    }
    // And the good document works everywhere (the matrix is not refusing everything).
    let out = dir.join("good.mapped.csv");
    cases.push(Case {
        family: "documents",
        name: "apply: the good document".into(),
        args: vec![
            "apply".into(),
            "--calib".into(),
            s(&other),
            s(&cloud),
            "-o".into(),
            s(&out),
        ],
        expect: Expect::Accepted,
        outputs: vec![out],
    });
    for format in ["pdal", "cloudcompare", "ros2", "v2x"] {
        cases.push(Case {
            family: "documents",
            name: format!("export {format}: the good document"),
            args: vec![
                "export".into(),
                "--calib".into(),
                s(&other),
                "--format".into(),
                format.into(),
            ],
            expect: Expect::Accepted,
            outputs: vec![],
        });
    }
}

/// Track tables (`apply` on a CSV of LiDAR positions): a row whose position is not a number
/// is refused with its line; NaN or inf rows are left out with a warning that counts them,
/// never mapped to NaN.
fn table_cases(dir: &Path, cases: &mut Vec<Case>) {
    let good = good_document(dir);
    let calib = dir.join("tables-calib.json");
    std::fs::write(&calib, good.to_string()).unwrap();
    let rows = [
        ("NaN x", "1,NaN,2,-3", Expect::Warned("left out")),
        ("inf y", "1,5,inf,-3", Expect::Warned("left out")),
        ("empty z", "1,5,2,", Expect::Refused("line 3")),
        ("text", "1,5,two,-3", Expect::Refused("line 3")),
        ("good", "1,5,2,-3", Expect::Accepted),
    ];
    for (k, (name, row, expect)) in rows.into_iter().enumerate() {
        let input = dir.join(format!("tracks{k}.csv"));
        std::fs::write(&input, format!("track,x,y,z\n1,10,4,-2.5\n{row}\n")).unwrap();
        let out = dir.join(format!("tracks{k}.mapped.csv"));
        cases.push(Case {
            family: "tables",
            name: format!("apply tracks: {name}"),
            args: vec![
                "apply".into(),
                "--calib".into(),
                s(&calib),
                s(&input),
                "-o".into(),
                s(&out),
            ],
            expect,
            outputs: vec![out],
        });
    }
}

/// Point clouds with damaged headers or points, through `info`, `extract` and `apply`.
fn cloud_cases(dir: &Path, cases: &mut Vec<Case>) {
    let good = good_document(dir);
    let calib = dir.join("clouds-calib.json");
    std::fs::write(&calib, good.to_string()).unwrap();
    // A small LAS written by tiepoint itself, then damaged in its header.
    let csv = dir.join("small.csv");
    let mut rows = String::from("x,y,z,intensity\n");
    for i in 0..200 {
        let a = f64::from(i) * 0.3;
        rows.push_str(&format!(
            "{:.3},{:.3},{:.3},{}\n",
            20.0 * a.cos(),
            20.0 * a.sin(),
            -3.0 + 0.01 * f64::from(i),
            i % 100
        ));
    }
    std::fs::write(&csv, &rows).unwrap();
    let las = dir.join("small.las");
    let made =
        run_setup(&["extract".into(), s(&csv), "-o".into(), s(&las)]).expect("extract returns");
    assert_eq!(made.0, Some(0), "{}", made.2);
    let las_bytes = std::fs::read(&las).unwrap();
    let patched = |name: &str, at: usize, bytes: &[u8]| -> PathBuf {
        let mut b = las_bytes.clone();
        b[at..at + bytes.len()].copy_from_slice(bytes);
        let p = dir.join(name);
        std::fs::write(&p, b).unwrap();
        p
    };
    // LAS 1.2 header: point count (u32) at 107, scale factors (f64) at 131, offsets at 155.
    let mut inputs: Vec<(String, PathBuf, Expect)> = vec![
        (
            "LAS x scale NaN".into(),
            patched("nan-scale.las", 131, &f64::NAN.to_le_bytes()),
            Expect::Refused("scale"),
        ),
        (
            "LAS z scale 0".into(),
            patched("zero-scale.las", 147, &0f64.to_le_bytes()),
            Expect::Refused("scale"),
        ),
        (
            "LAS y scale 1e308".into(),
            patched("huge-scale.las", 139, &1e308f64.to_le_bytes()),
            Expect::Refused("scale"),
        ),
        (
            "LAS x offset inf".into(),
            patched("inf-offset.las", 155, &f64::INFINITY.to_le_bytes()),
            Expect::Refused("offset"),
        ),
        (
            "LAS 4e9 points claimed".into(),
            patched("many.las", 107, &u32::MAX.to_le_bytes()),
            Expect::Refused("many.las"),
        ),
        // Issue 39, items 5 and 6: a header of 0 bytes was taken; a record length of 65,535
        // made extract allocate 7 GB before failing.
        (
            "LAS header size 0".into(),
            patched("header0.las", 94, &0u16.to_le_bytes()),
            Expect::Refused("bytes long"),
        ),
        (
            "LAS point records of 65535 bytes".into(),
            patched("record65535.las", 105, &u16::MAX.to_le_bytes()),
            Expect::Refused("point records are 65535 bytes"),
        ),
        (
            "LAS point format 42".into(),
            patched("format42.las", 104, &[42u8]),
            Expect::Refused("not a LAS point format"),
        ),
        (
            "LAS cut in half".into(),
            {
                let p = dir.join("half.las");
                std::fs::write(&p, &las_bytes[..las_bytes.len() / 2]).unwrap();
                p
            },
            Expect::Returns,
        ),
    ];
    let text = |name: &str, body: &str| -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, body).unwrap();
        p
    };
    let pcd = |w: usize, h: usize, n: usize, data: &str| {
        format!(
            "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {w}\nHEIGHT {h}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA ascii\n{data}"
        )
    };
    let three = "1 2 -3\n10 4 -2.5\n30 20 -3.3\n";
    inputs.extend([
        ("PCD WIDTH×HEIGHT ≠ POINTS".into(), text("wh.pcd", &pcd(3, 2, 3, three)), Expect::Refused("wh.pcd")),
        ("PCD POINTS above the data".into(), text("short.pcd", &pcd(5, 1, 5, three)), Expect::Refused("short.pcd")),
        ("PCD data beyond POINTS".into(), text("long.pcd", &pcd(2, 1, 2, three)), Expect::Warned("long.pcd")),
        ("PCD NaN points".into(), text("nan.pcd", &pcd(3, 1, 3, "nan nan nan\n10 4 -2.5\n30 20 -3.3\n")), Expect::Warned("left out")),
        ("CSV cloud NaN row".into(), text("nan.xyz", "1 2 -3\nNaN 4 -2.5\n30 20 -3.3\n"), Expect::Warned("left out")),
        ("CSV cloud 1e300 row".into(), text("huge.xyz", "1 2 -3\n1e300 4 -2.5\n30 20 -3.3\n"), Expect::Warned("left out")),
        ("PLY more vertices than data".into(), text("short.ply", "ply\nformat ascii 1.0\nelement vertex 9\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 -3\n10 4 -2.5\n"), Expect::Refused("short.ply")),
        ("PLY inf vertex".into(), text("inf.ply", "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\ninf 2 -3\n10 4 -2.5\n"), Expect::Warned("left out")),
        ("empty file".into(), text("empty.pcd", ""), Expect::Refused("empty.pcd")),
        ("binary garbage".into(), text("garbage.las", "LASF\u{1}\u{2}garbage"), Expect::Refused("garbage.las")),
    ]);
    for (k, (name, input, expect)) in inputs.into_iter().enumerate() {
        let warned_or_returns = |e: Expect| {
            if matches!(e, Expect::Refused(_)) {
                e
            } else {
                Expect::Returns
            }
        };
        cases.push(Case {
            family: "clouds",
            name: format!("info: {name}"),
            args: vec!["info".into(), s(&input)],
            // info reads a LAS header only: it may not see damaged points.
            expect: warned_or_returns(expect),
            outputs: vec![],
        });
        for ext in ["csv", "las"] {
            let out = dir.join(format!("cloud{k}.extract.{ext}"));
            cases.push(Case {
                family: "clouds",
                name: format!("extract to {ext}: {name}"),
                args: vec!["extract".into(), s(&input), "-o".into(), s(&out)],
                expect,
                outputs: vec![out],
            });
        }
        let out = dir.join(format!("cloud{k}.mapped.csv"));
        cases.push(Case {
            family: "clouds",
            name: format!("apply: {name}"),
            args: vec![
                "apply".into(),
                "--calib".into(),
                s(&calib),
                s(&input),
                "-o".into(),
                s(&out),
            ],
            expect,
            outputs: vec![out],
        });
    }
}

/// The sample capture damaged: record lengths broken mid-file, cut ends, flipped bytes.
fn capture_cases(dir: &Path, cases: &mut Vec<Case>) {
    let pcap = std::fs::read(sample("site/ne.pcap")).unwrap();
    let mut damaged: Vec<(String, Vec<u8>, Expect)> = Vec::new();
    // Walk the classic pcap records (24-byte file header, 16-byte record headers).
    let mut records = Vec::new();
    let mut at = 24;
    while at + 16 <= pcap.len() {
        records.push(at);
        let len = u32::from_le_bytes(pcap[at + 8..at + 12].try_into().unwrap()) as usize;
        at += 16 + len;
    }
    for (which, value) in [
        (records.len() / 2, 0xFFFF_FFF0u32),
        (records.len() / 3, 7),
        (records.len() / 4, 1_000_000),
    ] {
        let mut b = pcap.clone();
        b[records[which] + 8..records[which] + 12].copy_from_slice(&value.to_le_bytes());
        damaged.push((
            format!("record {which} length {value}"),
            b,
            Expect::Warned("byte"),
        ));
    }
    for cut in [pcap.len() - 1, pcap.len() / 2 + 3, 24 + 16 + 5, 10] {
        let expect = if cut < 24 {
            Expect::Refused("cut")
        } else {
            Expect::Returns
        };
        damaged.push((format!("cut at byte {cut}"), pcap[..cut].to_vec(), expect));
    }
    let mut seed: u64 = 15;
    for round in 0..6 {
        let mut b = pcap.clone();
        for _ in 0..(20 << round) {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let i = (seed >> 33) as usize % b.len();
            b[i] ^= (seed >> 7) as u8 | 1;
        }
        damaged.push((format!("{} flipped bytes", 20 << round), b, Expect::Returns));
    }
    let good = good_document(dir);
    let calib = dir.join("captures-calib.json");
    std::fs::write(&calib, good.to_string()).unwrap();
    for (k, (name, bytes, expect)) in damaged.into_iter().enumerate() {
        let input = dir.join(format!("damaged{k}.pcap"));
        std::fs::write(&input, bytes).unwrap();
        cases.push(Case {
            family: "captures",
            name: format!("info: {name}"),
            args: vec!["info".into(), s(&input)],
            expect,
            outputs: vec![],
        });
        let out = dir.join(format!("damaged{k}.csv"));
        let lenient = if matches!(expect, Expect::Refused(_)) {
            expect
        } else {
            Expect::Returns
        };
        cases.push(Case {
            family: "captures",
            name: format!("extract frame 1: {name}"),
            args: vec![
                "extract".into(),
                s(&input),
                "--frame".into(),
                "1".into(),
                "-o".into(),
                s(&out),
            ],
            expect: lenient,
            outputs: vec![out],
        });
        let out = dir.join(format!("damaged{k}.mapped.csv"));
        cases.push(Case {
            family: "captures",
            name: format!("apply: {name}"),
            args: vec![
                "apply".into(),
                "--calib".into(),
                s(&calib),
                s(&input),
                "-o".into(),
                s(&out),
            ],
            expect: lenient,
            outputs: vec![out],
        });
    }
}

fn offset_cases(cases: &mut Vec<Case>) {
    let (ne, sw) = (s(&sample("site/ne.pcap")), s(&sample("site/sw.pcap")));
    for bad in ["NaN", "inf", "-inf", "1e300", "abc"] {
        cases.push(Case {
            family: "offsets",
            name: format!("sync --offset-us {bad}"),
            args: vec![
                "sync".into(),
                ne.clone(),
                sw.clone(),
                format!("--offset-us={bad}"),
            ],
            expect: Expect::Refused("offset"),
            outputs: vec![],
        });
    }
    cases.push(Case {
        family: "offsets",
        name: "sync --offset-us 37250".into(),
        args: vec!["sync".into(), ne, sw, "--offset-us".into(), "37250".into()],
        expect: Expect::Accepted,
        outputs: vec![],
    });
}

#[test]
fn no_input_hangs_panics_leaks_non_finite_numbers_or_is_taken_for_sense() {
    let dir = tempfile::tempdir().unwrap();
    let mut cases = Vec::new();
    pair_cases(dir.path(), &mut cases);
    document_cases(dir.path(), &mut cases);
    table_cases(dir.path(), &mut cases);
    cloud_cases(dir.path(), &mut cases);
    capture_cases(dir.path(), &mut cases);
    offset_cases(&mut cases);
    let mut counts = Counts::default();
    for case in &cases {
        judge(case, &mut counts);
    }
    eprintln!(
        "robustness: {} cases: {} panics, {} hangs, {} with non-finite output, {} nonsense accepted, {} other faults",
        counts.cases,
        counts.panics.len(),
        counts.hangs.len(),
        counts.non_finite.len(),
        counts.accepted_nonsense.len(),
        counts.wrong.len()
    );
    let faults: Vec<&String> = counts
        .panics
        .iter()
        .chain(&counts.hangs)
        .chain(&counts.non_finite)
        .chain(&counts.accepted_nonsense)
        .chain(&counts.wrong)
        .collect();
    assert!(faults.is_empty(), "{} faults:\n{:#?}", faults.len(), faults);
}

/// Issue 39, item 1: writers on a full file system. `extract -o FULL/e.las` panicked in the
/// `las` crate's drop, `apply -o FULL/out.laz` in its writing thread. Each run here gets its
/// own 64 KiB tmpfs (a user and mount namespace: no root needed where user namespaces are
/// allowed); every output must fail with exit 1 and a sentence naming the file and the
/// cause, and leave nothing behind.
#[test]
fn a_full_disk_is_a_sentence_naming_the_file_never_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    std::fs::create_dir(&full).unwrap();
    // Can this machine make a small file system? (CI must: it runs as root.)
    let probe = Command::new("unshare")
        .args([
            "-rm",
            "sh",
            "-c",
            "mount -t tmpfs -o size=64k tmpfs \"$0\"",
            &s(&full),
        ])
        .status();
    if !probe.is_ok_and(|s| s.success()) {
        assert!(
            std::env::var_os("CI").is_none(),
            "unshare/mount of a tmpfs is needed for the full-disk test"
        );
        eprintln!("skipped: no user namespace to mount a small tmpfs in");
        return;
    }
    let site = sample("site");
    let calib = dir.path().join("calib.json");
    let made = run_setup(&[
        "fit".into(),
        "--pairs".into(),
        s(&site.join("ne_survey_pairs.csv")),
        "-o".into(),
        s(&calib),
    ])
    .expect("fit returns");
    assert_eq!(made.0, Some(0), "{}", made.2);
    let binary = std::env::var_os("TIEPOINT_UNDER_TEST")
        .unwrap_or_else(|| env!("CARGO_BIN_EXE_tiepoint").into());
    let ne = s(&site.join("ne.pcap"));
    let mut cases: Vec<Vec<String>> = Vec::new();
    for ext in ["las", "pcd", "ply", "csv"] {
        cases.push(vec![
            "extract".into(),
            ne.clone(),
            "-o".into(),
            s(&full.join(format!("e.{ext}"))),
        ]);
    }
    for ext in ["las", "laz", "csv", "parquet"] {
        cases.push(vec![
            "apply".into(),
            "--calib".into(),
            s(&calib),
            ne.clone(),
            "-o".into(),
            s(&full.join(format!("out.{ext}"))),
        ]);
    }
    let mut faults = Vec::new();
    for args in &cases {
        let out = args.last().unwrap().clone();
        let script = "mount -t tmpfs -o size=64k tmpfs \"$0\" && \"$@\"; rc=$?; echo LEFT: $(ls -A \"$0\") >&2; exit $rc";
        let mut all = vec![
            "-rm".to_string(),
            "sh".into(),
            "-c".into(),
            script.into(),
            s(&full),
        ];
        all.push(binary.to_string_lossy().into_owned());
        all.extend(args.iter().cloned());
        let Some((code, _, stderr)) = run_binary("unshare".as_ref(), &all) else {
            faults.push(format!("{out}: hung"));
            continue;
        };
        let said = stderr.to_lowercase();
        if code != Some(1)
            || said.contains("panicked")
            || !said.contains("no space left on device")
            || !stderr.contains(&out)
        {
            faults.push(format!("{}: exit {code:?}: {stderr}", args.join(" ")));
        }
        // What `ls` listed of the file system after the run: nothing may be left there.
        let left = stderr.lines().find_map(|l| l.strip_prefix("LEFT:"));
        if left.is_none_or(|l| !l.trim().is_empty()) {
            faults.push(format!("{out}: left files behind: {left:?}"));
        }
    }
    eprintln!(
        "full disk: {} outputs, {} faults",
        cases.len(),
        faults.len()
    );
    assert!(faults.is_empty(), "{faults:#?}");
}

/// Issue 39, items 5 and 7: elevation tiles that are a link to `/dev/zero` (read until memory
/// ran out), a FIFO (blocked `tiepoint height` for ever), or a greyscale PNG (619 m for
/// 1370 m). Each is refused within the guard, in a sentence naming the tile.
#[cfg(unix)]
#[test]
fn elevation_tiles_that_are_devices_pipes_or_grey_are_refused() {
    let (lat, lon) = (44.0565, -123.0692);
    let tile = tiepoint_core::geodesy::TileId::containing(lat, lon, 17);
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/autzen_elevation");
    let mut faults = Vec::new();
    for kind in ["dev-zero", "fifo", "grey"] {
        let dir = tempfile::tempdir().unwrap();
        let copy = dir.path().join("layer");
        for e in walk(&source) {
            let to = copy.join(e.strip_prefix(&source).unwrap());
            std::fs::create_dir_all(to.parent().unwrap()).unwrap();
            std::fs::copy(&e, &to).unwrap();
        }
        let target = copy.join(format!("17/{}/{}.png", tile.x, tile.y));
        assert!(
            target.is_file(),
            "the fixture has no tile under {lat}, {lon}"
        );
        std::fs::remove_file(&target).unwrap();
        match kind {
            "dev-zero" => std::os::unix::fs::symlink("/dev/zero", &target).unwrap(),
            "fifo" => {
                let made = Command::new("mkfifo").arg(&target).status().unwrap();
                assert!(made.success());
            }
            _ => {
                let grey = image::GrayImage::from_pixel(256, 256, image::Luma([120]));
                grey.save(&target).unwrap();
            }
        }
        let args = vec![
            "height".to_string(),
            lat.to_string(),
            lon.to_string(),
            "--elevation".into(),
            s(&copy),
        ];
        let started = Instant::now();
        match run_guarded(&args) {
            None => faults.push(format!("{kind}: hung")),
            Some((code, _, stderr)) => {
                let named = stderr.contains(&format!("17/{}/{}", tile.x, tile.y));
                if code != Some(1) || !named || stderr.contains("panicked") {
                    faults.push(format!("{kind}: exit {code:?}: {stderr}"));
                }
            }
        }
        assert!(started.elapsed() < guard());
    }
    assert!(faults.is_empty(), "{faults:#?}");
}

/// Every file below `dir`.
#[cfg(unix)]
fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// Issue 39, item 9: a legal 240-character output name failed with "File name too long"
/// (the temporary file beside it was longer still).
#[test]
fn a_240_character_output_name_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let site = sample("site");
    for (args, ext) in [
        (
            vec![
                "fit".to_string(),
                "--pairs".into(),
                s(&site.join("ne_survey_pairs.csv")),
            ],
            "json",
        ),
        (vec!["extract".to_string(), s(&site.join("ne.pcap"))], "las"),
    ] {
        let out = dir
            .path()
            .join(format!("{}.{ext}", "a".repeat(240 - ext.len() - 1)));
        let mut all = args.clone();
        all.extend(["-o".to_string(), s(&out)]);
        let (code, _, stderr) = run_guarded(&all).expect("returns");
        assert_eq!(code, Some(0), "{}: {stderr}", args[0]);
        assert!(out.is_file(), "{}: nothing written", args[0]);
    }
    // Nothing else is left in the folder (no temporary files).
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
}

/// Issue 39, item 5: a CSV of a header and no rows was extracted as an empty cloud, exit 0.
#[test]
fn a_cloud_file_of_a_header_alone_is_not_extracted() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("header-only.csv");
    std::fs::write(&input, "x,y,z,intensity\n").unwrap();
    for ext in ["las", "csv"] {
        let out = dir.path().join(format!("out.{ext}"));
        let (code, _, stderr) =
            run_guarded(&["extract".into(), s(&input), "-o".into(), s(&out)]).expect("returns");
        assert_eq!(code, Some(1), "{stderr}");
        assert!(
            stderr.contains("holds no points") && stderr.contains("header-only.csv"),
            "{stderr}"
        );
        assert!(!out.exists(), "an empty {ext} was written");
    }
}
