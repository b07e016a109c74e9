//! On Windows the program carries its icon and version as resources, so Explorer, the
//! taskbar and the file's properties show them (the window sets its own icon at run time
//! on every system). Built with MinGW's `windres`; elsewhere this does nothing.

use std::path::PathBuf;
use std::process::Command;

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=assets/icons/tiepoint.ico");
    let var = |name: &str| std::env::var(name).unwrap_or_default();
    if var("CARGO_CFG_TARGET_OS") != "windows" {
        return;
    }
    if var("CARGO_CFG_TARGET_ENV") != "gnu" {
        println!(
            "cargo:warning=the program's icon is linked for the GNU target only (MinGW's windres)"
        );
        return;
    }
    let out = PathBuf::from(var("OUT_DIR"));
    let icon = PathBuf::from(var("CARGO_MANIFEST_DIR")).join("assets/icons/tiepoint.ico");
    let version = var("CARGO_PKG_VERSION");
    // FILEVERSION wants four numbers: 0.1.0 → 0,1,0,0.
    let mut numbers: Vec<String> = version
        .split(['.', '-', '+'])
        .take(3)
        .map(|p| p.parse::<u16>().unwrap_or(0).to_string())
        .collect();
    numbers.resize(4, "0".into());
    let numeric = numbers.join(",");
    let rc = format!(
        r#"1 ICON "{icon}"
1 VERSIONINFO
FILEVERSION {numeric}
PRODUCTVERSION {numeric}
BEGIN
  BLOCK "StringFileInfo"
  BEGIN
    BLOCK "040904B0"
    BEGIN
      VALUE "CompanyName", "The tiepoint developers"
      VALUE "FileDescription", "tiepoint: georeference roadside LiDAR sensors"
      VALUE "FileVersion", "{version}"
      VALUE "InternalName", "tiepoint"
      VALUE "LegalCopyright", "MIT OR Apache-2.0"
      VALUE "OriginalFilename", "tiepoint.exe"
      VALUE "ProductName", "tiepoint"
      VALUE "ProductVersion", "{version}"
    END
  END
  BLOCK "VarFileInfo"
  BEGIN
    VALUE "Translation", 0x409, 1200
  END
END
"#,
        icon = icon.display().to_string().replace('\\', "/"),
    );
    let rc_path = out.join("tiepoint.rc");
    let obj = out.join("tiepoint-resources.o");
    std::fs::write(&rc_path, rc).expect("write the resource script to OUT_DIR");
    // Cross builds use the target's windres (Debian: binutils-mingw-w64-x86-64).
    let windres = std::env::var("WINDRES").unwrap_or_else(|_| {
        if var("HOST") == var("TARGET") {
            "windres".into()
        } else {
            format!("{}-w64-mingw32-windres", var("CARGO_CFG_TARGET_ARCH"))
        }
    });
    let status = Command::new(&windres)
        .arg("-i")
        .arg(&rc_path)
        .args(["-O", "coff", "-o"])
        .arg(&obj)
        .status();
    match status {
        Ok(s) if s.success() => {
            println!("cargo:rustc-link-arg-bins={}", obj.display());
        }
        Ok(s) => panic!("{windres} failed on {} ({s})", rc_path.display()),
        Err(e) => panic!(
            "cannot run {windres} to link the program's icon: {e}. Install MinGW-w64's binutils \
             (Debian: binutils-mingw-w64-x86-64) or set WINDRES"
        ),
    }
}
