//! The app opens a real window on a CPU adapter (lavapipe under Xvfb) and keeps running.
//! On CI (`CI=true`) a missing Xvfb is a failure, not a skip.

use std::process::Command;

#[test]
fn window_opens_under_xvfb_and_stays_up() {
    let have_xvfb = Command::new("sh")
        .args(["-c", "command -v xvfb-run"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !have_xvfb {
        assert!(
            std::env::var("CI").is_err(),
            "xvfb-run is missing on CI: .ci/run must install xvfb"
        );
        eprintln!(
            "skipping: xvfb-run is not installed (apt-get install xvfb xauth mesa-vulkan-drivers)"
        );
        return;
    }
    let runtime = tempfile::tempdir().unwrap();
    let script = r#"
        "$1" > "$2/app.log" 2>&1 & pid=$!
        sleep 6
        if kill -0 $pid 2>/dev/null; then echo ALIVE; kill $pid; wait $pid 2>/dev/null; exit 0; fi
        echo EXITED; cat "$2/app.log"; exit 1
    "#;
    let out = Command::new("xvfb-run")
        .args([
            "-a",
            "-s",
            "-screen 0 1280x800x24",
            "sh",
            "-c",
            script,
            "sh",
        ])
        .arg(env!("CARGO_BIN_EXE_tiepoint"))
        .arg(runtime.path())
        .env("XDG_RUNTIME_DIR", runtime.path())
        .output()
        .expect("run xvfb-run");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("ALIVE"),
        "the app did not stay up:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
