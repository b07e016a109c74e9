//! The app opens a real window on a CPU adapter (lavapipe under Xvfb), keeps running, and with
//! no file named opens the sample site (the window's title says so). On CI (`CI=true`) a
//! missing Xvfb or xwininfo is a failure, not a skip.
//!
//! `TIEPOINT_BIN` runs another build of the program instead of this one: CI runs this test
//! against the installed Debian package (`/usr/bin/tiepoint`, its site in `/usr/share`).

use std::process::Command;

fn have(tool: &str) -> bool {
    let found = Command::new("sh")
        .args(["-c", &format!("command -v {tool}")])
        .output()
        .is_ok_and(|o| o.status.success());
    if !found {
        assert!(
            std::env::var("CI").is_err(),
            "{tool} is missing on CI: .ci/run must install xvfb, xauth and x11-utils"
        );
        eprintln!(
            "skipping: {tool} is not installed (apt-get install xvfb xauth x11-utils mesa-vulkan-drivers)"
        );
    }
    found
}

#[test]
fn window_opens_under_xvfb_on_the_sample_site_and_stays_up() {
    if !have("xvfb-run") || !have("xwininfo") {
        return;
    }
    let program =
        std::env::var_os("TIEPOINT_BIN").unwrap_or_else(|| env!("CARGO_BIN_EXE_tiepoint").into());
    let runtime = tempfile::tempdir().unwrap();
    // Up after 6 s, and its title then names what it opened.
    let script = r#"
        "$1" > "$2/app.log" 2>&1 & pid=$!
        sleep 6
        if kill -0 $pid 2>/dev/null; then
            echo ALIVE; xwininfo -root -tree | grep -o '"tiepoint[^"]*"'
            kill $pid; wait $pid 2>/dev/null; exit 0
        fi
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
        .arg(&program)
        .arg(runtime.path())
        // Not the source tree's folder: the program finds its site where it is installed.
        .current_dir(runtime.path())
        .env("XDG_RUNTIME_DIR", runtime.path())
        .env("XDG_DATA_HOME", runtime.path().join("data"))
        .env("XDG_CONFIG_HOME", runtime.path().join("config"))
        .env("XDG_CACHE_HOME", runtime.path().join("cache"))
        .output()
        .expect("run xvfb-run");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("ALIVE"),
        "{} did not stay up:\n{stdout}\n{}",
        program.to_string_lossy(),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("tiepoint — Sample site") && stdout.contains("(not saved)"),
        "{} did not open the sample site as a new project; its windows:\n{stdout}",
        program.to_string_lossy()
    );
}
