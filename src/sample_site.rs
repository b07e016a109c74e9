//! Where the sample site is, wherever tiepoint was installed. First found wins:
//!
//! 1. `$TIEPOINT_SAMPLE_SITE`, when set (and then only there);
//! 2. `sample_data/site` below the working folder (`cargo run` in the source tree);
//! 3. beside the program (the Windows zip: `tiepoint.exe` and `sample_data\site`);
//! 4. the share folder beside the program's (`/usr/bin` → `/usr/share/tiepoint`, the .deb);
//! 5. `tiepoint/sample_data/site` in `$XDG_DATA_DIRS` (`/usr/local/share`, `/usr/share`);
//! 6. the source tree it was built from (`cargo install --path .`);
//! 7. the user's data folder, where `tiepoint simulate` can write it.
//!
//! A site is a folder holding `project.json`.

use std::path::{Path, PathBuf};

/// Names the one folder to use, for tests and unusual installs.
pub const ENV: &str = "TIEPOINT_SAMPLE_SITE";

/// The folders looked in, in order.
pub fn candidates() -> Vec<PathBuf> {
    if let Some(dir) = std::env::var_os(ENV).filter(|v| !v.is_empty()) {
        return vec![PathBuf::from(dir)];
    }
    let site = Path::new("sample_data").join("site");
    let mut dirs = vec![site.clone()];
    // The program itself, links followed on Unix (a /usr/local/bin link to an unpacked
    // folder); on Windows as it is, since canonicalising there gives `\\?\C:\…` paths.
    let exe = std::env::current_exe();
    let exe = if cfg!(windows) {
        exe
    } else {
        exe.and_then(std::fs::canonicalize)
    };
    if let Some(bin) = exe.ok().and_then(|e| e.parent().map(Path::to_path_buf)) {
        dirs.push(bin.join(&site));
        if let Some(prefix) = bin.parent() {
            dirs.push(prefix.join("share").join("tiepoint").join(&site));
        }
    }
    if cfg!(unix) {
        let data_dirs = std::env::var("XDG_DATA_DIRS")
            .ok()
            .filter(|v| !v.is_empty())
            .unwrap_or_else(|| "/usr/local/share:/usr/share".into());
        dirs.extend(
            data_dirs
                .split(':')
                .filter(|d| Path::new(d).is_absolute())
                .map(|d| Path::new(d).join("tiepoint").join(&site)),
        );
    }
    dirs.push(Path::new(env!("CARGO_MANIFEST_DIR")).join(&site));
    dirs.extend(user_copy());
    dirs
}

/// Where `tiepoint simulate` writes a site the app then finds (the user's data folder).
pub fn user_copy() -> Option<PathBuf> {
    tiepoint_core::dirs::data_dir().map(|d| d.join("sample_data").join("site"))
}

/// Where a sample site written by the program is found: the folder `TIEPOINT_SAMPLE_SITE`
/// names, else [`user_copy`].
pub fn write_target() -> Option<PathBuf> {
    std::env::var_os(ENV)
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(user_copy)
}

/// Writes the sample site to [`write_target`] (the user's data folder), where [`find`] then
/// finds it: for a program installed without it. The simulator writes the bundled files
/// byte for byte; it writes into a folder beside the target first, so a site cut short is
/// never found. `step` hears each stage.
pub fn write_user_copy(step: &mut dyn FnMut(&str)) -> anyhow::Result<PathBuf> {
    use anyhow::Context;
    let target = write_target().context("there is no home folder to write the sample site in")?;
    let parent = target
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent)
        .with_context(|| format!("cannot create {}", parent.display()))?;
    let partial = parent.join(format!(".tiepoint-site-partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&partial);
    let options = tiepoint_sim::SimulateOptions::sample_site(partial.clone());
    if let Err(e) = tiepoint_sim::simulate(&options, step) {
        let _ = std::fs::remove_dir_all(&partial);
        return Err(e.into());
    }
    // What was there holds no project (else `find` had found it): a copy cut short by
    // hand, or an empty folder.
    if target.exists() && !target.join("project.json").is_file() {
        let _ = std::fs::remove_dir_all(&target);
    }
    if let Err(e) = std::fs::rename(&partial, &target) {
        let _ = std::fs::remove_dir_all(&partial);
        return Err(e)
            .with_context(|| format!("cannot move the sample site to {}", target.display()));
    }
    Ok(absolute(&target))
}

/// The first folder that holds a sample site, as an absolute path.
pub fn find() -> Option<PathBuf> {
    let dir = candidates()
        .into_iter()
        .find(|d| d.join("project.json").is_file())?;
    Some(absolute(&dir))
}

/// An absolute path to show and save: links and `..` resolved on Unix; on Windows made
/// absolute only (canonicalising there would add the `\\?\` prefix).
fn absolute(dir: &Path) -> PathBuf {
    let resolved = if cfg!(windows) {
        std::path::absolute(dir)
    } else {
        std::fs::canonicalize(dir)
    };
    resolved.unwrap_or_else(|_| dir.to_path_buf())
}

/// The sentence for a program that finds no sample site: where it looked, what to do.
pub fn missing() -> String {
    let looked: Vec<String> = candidates()
        .iter()
        .map(|d| d.display().to_string())
        .collect();
    let make = write_target().map_or_else(
        || "tiepoint simulate --out sample_data/site".to_string(),
        |d| format!("tiepoint simulate --out \"{}\"", d.display()),
    );
    format!(
        "the sample site is not installed with this copy of tiepoint (looked in {}). *Open the \
         sample site* in the File menu writes it in your data folder (10 MB, a few seconds), as \
         `{make}` does, or open a capture of your own",
        looked.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_source_tree_and_the_share_folder_are_looked_in() {
        let dirs = candidates();
        if let Some(named) = std::env::var_os(ENV).filter(|v| !v.is_empty()) {
            // A run that names its own site looks there only.
            assert_eq!(dirs, [PathBuf::from(named)]);
            return;
        }
        assert_eq!(dirs[0], Path::new("sample_data/site"));
        let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/site");
        assert!(dirs.contains(&source), "{dirs:?}");
        if cfg!(unix) && std::env::var_os("XDG_DATA_DIRS").is_none() {
            assert!(dirs.contains(&PathBuf::from("/usr/share/tiepoint/sample_data/site")));
        }
        // This tree has its site, so it is found, absolute.
        let found = find().expect("the source tree's sample site");
        assert!(found.is_absolute() && found.join("project.json").is_file());
    }
}
