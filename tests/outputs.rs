//! Output integrity as the binary runs it: two `tiepoint apply` runs to one output never mix,
//! an interrupted or killed run leaves nothing behind (or the next run removes it), and a
//! closed pipe ends a command quietly.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tiepoint"))
}

fn site(name: &str) -> String {
    format!("{}/sample_data/site/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A guard against hangs only: CI machines are slow, so it is generous.
const HANG: Duration = Duration::from_secs(120);

/// Waits for `child`, killing it (and failing) if it runs past [`HANG`].
fn wait(mut child: Child, what: &str) -> Output {
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > HANG {
            let _ = child.kill();
            panic!("{what} ran over {HANG:?}");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    child.wait_with_output().unwrap()
}

fn run<S: AsRef<std::ffi::OsStr> + std::fmt::Debug>(args: &[S]) -> Output {
    let child = bin()
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait(child, &format!("tiepoint {args:?}"))
}

fn ok<S: AsRef<std::ffi::OsStr> + std::fmt::Debug>(args: &[S]) -> Output {
    let out = run(args);
    assert!(
        out.status.success(),
        "tiepoint {args:?}: {}",
        text(&out.stderr)
    );
    out
}

/// A calibration of the sample site's NE sensor (`tiepoint fit` on its survey pairs).
fn calibration(dir: &Path) -> PathBuf {
    let calib = dir.join("calib.json");
    ok(&[
        "fit",
        "--pairs",
        &site("ne_survey_pairs.csv"),
        "-o",
        calib.to_str().unwrap(),
    ]);
    calib
}

fn apply_args(calib: &Path, crs: &str, out: &Path) -> Vec<String> {
    let calib = calib.to_str().unwrap().to_string();
    let out = out.to_str().unwrap().to_string();
    let args = [
        "apply",
        "--calib",
        &calib,
        &site("ne.pcap"),
        "--crs",
        crs,
        "-o",
        &out,
    ];
    args.map(str::to_string).to_vec()
}

/// `tiepoint apply` of `input` (any cloud or capture) into `out`.
fn apply_input(calib: &Path, input: &Path, crs: &str, out: &Path) -> Vec<String> {
    let mut args = apply_args(calib, crs, out);
    args[3] = input.to_str().unwrap().to_string();
    args
}

fn spawn_apply(calib: &Path, crs: &str, out: &Path) -> Child {
    bin()
        .args(apply_args(calib, crs, out))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Every file in `dir` whose name holds `needle`.
fn files_with(dir: &Path, needle: &str) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains(needle))
        .map(|e| e.path())
        .collect()
}

#[test]
fn two_applies_to_one_output_publish_exactly_one_complete_result() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let calib = calibration(d);
    // The two runs write different coordinates, so a mix of them cannot pass for either.
    for ext in ["csv", "las"] {
        let solo_enu = d.join(format!("solo_enu.{ext}"));
        let solo_utm = d.join(format!("solo_utm.{ext}"));
        ok(&apply_args(&calib, "enu", &solo_enu));
        ok(&apply_args(&calib, "utm", &solo_utm));
        let (enu, utm) = (
            std::fs::read(&solo_enu).unwrap(),
            std::fs::read(&solo_utm).unwrap(),
        );
        assert_ne!(enu, utm);
        let rounds = if ext == "csv" { 3 } else { 1 };
        for round in 0..rounds {
            let out = d.join(format!("race.{ext}"));
            let _ = std::fs::remove_file(&out);
            let a = spawn_apply(&calib, "enu", &out);
            let b = spawn_apply(&calib, "utm", &out);
            let (a, b) = (wait(a, "apply enu"), wait(b, "apply utm"));
            let got = std::fs::read(&out).unwrap();
            let what = format!(
                "{ext} round {round}: enu {} `{}`, utm {} `{}`",
                a.status,
                text(&a.stderr),
                b.status,
                text(&b.stderr)
            );
            assert!(!got.is_empty());
            if ext == "csv" {
                assert!(!got.contains(&0), "NUL bytes in the output; {what}");
            }
            let winner = if got == enu {
                &a
            } else if got == utm {
                &b
            } else {
                panic!(
                    "the output ({} bytes) is neither run's result ({} / {} bytes); {what}",
                    got.len(),
                    enu.len(),
                    utm.len()
                );
            };
            assert!(winner.status.success(), "{what}");
            let loser = if std::ptr::eq(winner, &a) { &b } else { &a };
            assert!(!loser.status.success(), "both reported success; {what}");
            let said = text(&loser.stderr);
            assert!(
                said.contains("written by another process") && said.contains("not published"),
                "{what}"
            );
            assert!(files_with(d, "partial").is_empty(), "{what}");
        }
    }
}

/// A big cloud goes through apply's three stages (reading, mapping on every core, writing)
/// in many chunks: every output holds every point in order, and a cloud cut short fails
/// with the file named and leaves no output and no partial file.
#[test]
fn a_big_cloud_is_mapped_in_order_and_a_cut_one_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let calib = calibration(dir.path());
    // 600,000 points (three chunks), x = i mod 1000 cm, y = i / 1000 cm: order is checkable.
    let n = 600_000usize;
    let header = format!(
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    );
    let mut bytes = header.into_bytes();
    for i in 0..n {
        for v in [(i % 1000) as f32 * 0.01, (i / 1000) as f32 * 0.01, -3.0f32] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    let pcd = dir.path().join("big.pcd");
    std::fs::write(&pcd, &bytes).unwrap();
    for ext in ["csv", "las"] {
        let out = dir.path().join(format!("big.{ext}"));
        ok(&apply_input(&calib, &pcd, "enu", &out));
        assert!(out.exists(), "{}", out.display());
    }
    let csv = std::fs::read_to_string(dir.path().join("big.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), n);
    for (i, row) in rows.iter().enumerate().step_by(997) {
        let f: Vec<&str> = row.split(',').collect();
        let x: f64 = f[3].parse().unwrap();
        let y: f64 = f[4].parse().unwrap();
        assert!(
            (x - (i % 1000) as f64 * 0.01).abs() < 1e-4,
            "row {i}: {row}"
        );
        assert!(
            (y - (i / 1000) as f64 * 0.01).abs() < 1e-4,
            "row {i}: {row}"
        );
    }
    let las = std::fs::read(dir.path().join("big.las")).unwrap();
    let count = u64::from_le_bytes(las[247..255].try_into().unwrap());
    assert_eq!(count, n as u64);

    // An ascii cloud whose data ends in the second chunk: found out while mapping.
    let mut ascii = format!(
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA ascii\n"
    );
    for i in 0..400_000 {
        ascii.push_str(&format!("{} {} -3\n", i % 1000, i / 1000));
    }
    let cut = dir.path().join("cut.pcd");
    std::fs::write(&cut, ascii).unwrap();
    for ext in ["csv", "las", "laz"] {
        let out = dir.path().join(format!("cut.{ext}"));
        let o = run(&apply_input(&calib, &cut, "wgs84", &out));
        let err = text(&o.stderr);
        assert!(!o.status.success(), "{ext}: {err}");
        assert!(
            err.contains("cut.pcd") && err.contains("400000") && err.contains("was not written"),
            "{ext}: {err}"
        );
        assert!(!out.exists());
    }
    assert!(files_with(dir.path(), "partial").is_empty());
}

#[cfg(unix)]
mod signals {
    use super::*;
    use std::os::unix::process::ExitStatusExt;
    use std::process::ExitStatus;

    /// Starts an apply of a track table fed through a named pipe to `out`, so that the run
    /// is certainly still going (blocked reading its next row) when it gets `signal` — a
    /// capture could be mapped completely before a loaded machine delivers the signal.
    /// Waits until it writes its partial file, signals it, then sends one more row.
    fn apply_and_signal(calib: &Path, out: &Path, signal: i32) -> (Output, PathBuf) {
        use std::io::Write;
        let dir = out.parent().unwrap();
        let fifo = dir.join("tracks-fifo.csv");
        let _ = std::fs::remove_file(&fifo);
        let c_path = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a NUL-terminated path; mkfifo only creates a file.
        assert_eq!(unsafe { libc::mkfifo(c_path.as_ptr(), 0o600) }, 0);
        let child = bin()
            .args(["apply", "--calib"])
            .arg(calib)
            .arg(&fifo)
            .arg("-o")
            .arg(out)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Opening the pipe's writing end waits for the child to open it for reading.
        let mut rows = std::fs::OpenOptions::new().write(true).open(&fifo).unwrap();
        rows.write_all(b"track,x,y,z\n1,10,4,-2.5\n").unwrap();
        rows.flush().unwrap();
        let start = Instant::now();
        let partial = loop {
            if let Some(p) = files_with(dir, ".partial-").pop() {
                break p;
            }
            assert!(start.elapsed() < HANG, "no partial file appeared");
            std::thread::sleep(Duration::from_millis(1));
        };
        let pid = i32::try_from(child.id()).unwrap();
        // SAFETY: signals the child this test started.
        assert_eq!(unsafe { libc::kill(pid, signal) }, 0);
        std::thread::sleep(Duration::from_millis(200));
        // The next row wakes the reader, which then sees the signal (after SIGKILL nobody
        // reads: the write fails, which is fine).
        let _ = rows.write_all(b"2,11,4,-2.5\n");
        drop(rows);
        let o = wait(child, "apply");
        let _ = std::fs::remove_file(&fifo);
        (o, partial)
    }

    #[test]
    fn an_interrupted_apply_removes_its_partial_file_and_exits_with_the_signal() {
        let dir = tempfile::tempdir().unwrap();
        let calib = calibration(dir.path());
        for (signal, code) in [
            (libc::SIGTERM, 143),
            (libc::SIGINT, 130),
            (libc::SIGHUP, 129),
        ] {
            let out = dir.path().join("mapped.csv");
            let (o, partial) = apply_and_signal(&calib, &out, signal);
            let err = text(&o.stderr);
            // The run is blocked on its input when the signal comes (see apply_and_signal).
            assert_eq!(o.status.code(), Some(code), "signal {signal}: {err}");
            assert!(
                err.contains("interrupted") && err.contains("was not written"),
                "{err}"
            );
            assert!(!partial.exists(), "{} is left", partial.display());
            assert!(!out.exists());
            assert!(files_with(dir.path(), "partial").is_empty());
        }
    }

    /// `kill -9` leaves the partial file; the next run, right away, removes it (its pid is
    /// gone). Before, it was removed only once untouched for a minute, so a rerun at once
    /// left the (tens of MB) file in place.
    #[test]
    fn a_killed_applys_partial_file_is_removed_by_the_next_run_at_once() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let calib = calibration(d);
        let out = d.join("mapped.csv");
        let (o, partial) = apply_and_signal(&calib, &out, libc::SIGKILL);
        assert_eq!(o.status.signal(), Some(libc::SIGKILL));
        assert!(partial.exists(), "kill -9 leaves the partial file");
        // One of a live process (this one), however old, stays.
        let ago = std::time::SystemTime::now() - Duration::from_secs(120);
        let live = d.join(format!(
            ".mapped.csv.partial-{}-0-00000000.csv",
            std::process::id()
        ));
        std::fs::write(&live, b"still being written").unwrap();
        std::fs::File::options()
            .write(true)
            .open(&live)
            .unwrap()
            .set_modified(ago)
            .unwrap();
        // Another output's partial is not this run's business.
        let other = d.join(".other.csv.partial-999999999-0-00000000.csv");
        std::fs::write(&other, b"x").unwrap();

        // Right away: the killed run's file was written a moment ago.
        let o = run(&apply_args(&calib, "enu", &out));
        let err = text(&o.stderr);
        assert!(o.status.success(), "{err}");
        assert!(!partial.exists(), "{err}");
        assert!(
            err.contains("note: removed") && err.contains("no longer running"),
            "{err}"
        );
        assert!(live.exists() && other.exists());
        assert!(out.exists());
    }

    /// A pipe whose reading end is already closed.
    fn closed_pipe() -> std::io::PipeWriter {
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        writer
    }

    fn ended_quietly(status: ExitStatus, stderr: &str) -> bool {
        !stderr.contains("panicked")
            && status.code() != Some(101)
            && (status.success() || status.signal() == Some(libc::SIGPIPE))
    }

    #[test]
    fn a_closed_stdout_ends_every_printing_command_quietly() {
        let dir = tempfile::tempdir().unwrap();
        let calib = calibration(dir.path());
        let c = calib.to_str().unwrap();
        let pcap = site("ne.pcap");
        let pairs = site("ne_survey_pairs.csv");
        for args in [
            vec!["info", "--json", &pcap],
            vec!["info", &pcap],
            vec!["fit", "--pairs", &pairs],
            vec!["fit", "--pairs", &pairs, "--json"],
            vec!["export", "--calib", c, "--format", "pdal"],
            vec!["--help"],
        ] {
            let o = bin()
                .args(&args)
                .stdout(closed_pipe())
                .stderr(Stdio::piped())
                .output()
                .unwrap();
            let err = text(&o.stderr);
            assert!(
                ended_quietly(o.status, &err),
                "{args:?}: {} `{err}`",
                o.status
            );
            assert!(
                !err.contains("Broken pipe") && !err.contains("failed printing"),
                "{args:?}: `{err}`"
            );
        }
    }

    #[test]
    fn apply_with_a_closed_stderr_removes_its_partial_file() {
        let dir = tempfile::tempdir().unwrap();
        let calib = calibration(dir.path());
        let out = dir.path().join("mapped.csv");
        let o = bin()
            .args(apply_args(&calib, "wgs84", &out))
            .stdout(Stdio::null())
            .stderr(closed_pipe())
            .output()
            .unwrap();
        // The progress line hits the closed pipe after the first frame: the run stops, as
        // SIGPIPE would stop it (141), with nothing published.
        assert_eq!(o.status.code(), Some(128 + libc::SIGPIPE), "{}", o.status);
        assert!(!out.exists());
        assert!(files_with(dir.path(), "partial").is_empty());
    }
}
