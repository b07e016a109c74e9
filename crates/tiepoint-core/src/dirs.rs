//! The user's folders for tiepoint's own files: settings (recent files), data (autosaves,
//! a generated sample site) and the tile cache. The XDG variables win where set (absolute
//! paths only, as the spec says); then Windows' `%APPDATA%` / `%LOCALAPPDATA%`; then the
//! XDG defaults below the home folder.

use std::ffi::OsString;
use std::path::PathBuf;

/// The user's home folder: `$HOME`, or `%USERPROFILE%` on Windows.
pub fn home() -> Option<PathBuf> {
    var("HOME").or_else(|| {
        if cfg!(windows) {
            var("USERPROFILE")
        } else {
            None
        }
    })
}

/// Settings: `$XDG_CONFIG_HOME/tiepoint`, `%APPDATA%\tiepoint`, `~/.config/tiepoint`.
pub fn config_dir() -> Option<PathBuf> {
    user_dir("XDG_CONFIG_HOME", "APPDATA", ".config")
}

/// Data the user would miss: `$XDG_DATA_HOME/tiepoint`, `%APPDATA%\tiepoint`,
/// `~/.local/share/tiepoint`.
pub fn data_dir() -> Option<PathBuf> {
    user_dir("XDG_DATA_HOME", "APPDATA", ".local/share")
}

/// What can be fetched again: `$XDG_CACHE_HOME/tiepoint`, `%LOCALAPPDATA%\tiepoint`,
/// `~/.cache/tiepoint`.
pub fn cache_dir() -> Option<PathBuf> {
    user_dir("XDG_CACHE_HOME", "LOCALAPPDATA", ".cache")
}

fn user_dir(xdg: &str, windows: &str, below_home: &str) -> Option<PathBuf> {
    var(xdg)
        .or_else(|| if cfg!(windows) { var(windows) } else { None })
        .or_else(|| home().map(|h| h.join(below_home)))
        .map(|d| d.join("tiepoint"))
}

/// An environment variable naming a folder: set, not empty, absolute.
fn var(name: &str) -> Option<PathBuf> {
    std::env::var_os(name)
        .filter(|v: &OsString| !v.is_empty())
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
}
