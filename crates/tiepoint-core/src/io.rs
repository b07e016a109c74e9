//! File writing that never leaves a half-written file behind, and never lets two writers mix.
//!
//! Every file tiepoint writes goes through a temporary file beside it, made by
//! [`PendingFile::beside`]: its name, `.NAME.TAG-PID-N-NONCE.EXT`, is unique to this process
//! (the pid), to the call (a counter) and to the run (a random nonce), and the file is created
//! exclusively, so no two processes or threads ever write the same temporary file. The
//! rename (or, where the target did not exist, a hard link that cannot replace anything) is
//! the only publication: readers see the old file or the complete new one.
//!
//! Two ways to publish:
//! - [`PendingFile::replace`]: last writer wins — right for whole documents written at once
//!   (a project, a calibration, an autosave), each of which is complete.
//! - [`PendingFile::publish`]: only if nobody else published the target since the pending
//!   file was made — for long runs (`tiepoint apply`), so that of two runs to one output
//!   exactly one succeeds and the other says that its result was not published.

use std::ffi::OsStr;
use std::fs::File;
use std::hash::{BuildHasher, Hasher};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, SystemTime};

/// Writes `bytes` to a temporary file in `path`'s folder, syncs it, then renames it over
/// `path`: readers see the old file or the new one, never a torn one. Two writers at once
/// (two threads, two processes) each write their own temporary file; the last rename wins.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let (pending, mut f) = PendingFile::beside(path, "tmp")?;
    f.write_all(bytes)?;
    f.sync_all()?;
    drop(f);
    pending.replace()
}

/// Calls in this process so far: one part of every temporary name.
static COUNTER: AtomicU64 = AtomicU64::new(0);

/// The folder `path` is in (`.` for a bare file name).
fn folder_of(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

fn file_name_of(path: &Path) -> std::io::Result<String> {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("{} is not a file path", path.display()),
            )
        })
}

/// A random 32-bit number, different in every call (std's per-process random hash keys,
/// mixed with the time and the call counter).
fn nonce(n: u64) -> u32 {
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u64(n);
    let t = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap_or_default();
    h.write_u128(t.as_nanos());
    h.finish() as u32
}

/// Target names longer than this (bytes) are shortened in their temporary files' names.
const STEM_BYTES: usize = 100;

/// The part of a temporary file's name that stands for `target_name`: the name itself, or
/// for a long one (a legal 255-byte name would make a temporary name too long for the file
/// system) its first [`STEM_BYTES`] bytes and a hash of the whole.
fn temp_stem(target_name: &str) -> String {
    if target_name.len() <= STEM_BYTES {
        return target_name.to_string();
    }
    let mut end = STEM_BYTES;
    while !target_name.is_char_boundary(end) {
        end -= 1;
    }
    // FNV-1a: the same for the same name in every process (the stale-file sweep of a later
    // run must recognise it).
    let hash = target_name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    format!("{}~{:08x}", &target_name[..end], hash as u32)
}

/// The name of a temporary file for `target_name`: `.NAME.TAG-PID-N-NONCE.EXT`, NAME
/// shortened where long ([`temp_stem`]). The extension stays last (the LAZ writer chooses
/// compression by it).
fn temp_name(target: &Path, target_name: &str, tag: &str) -> String {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let ext = target
        .extension()
        .map(|e| e.to_string_lossy())
        .filter(|e| e.len() <= 16)
        .map(|e| format!(".{e}"))
        .unwrap_or_default();
    format!(
        ".{}.{tag}-{}-{n}-{:08x}{ext}",
        temp_stem(target_name),
        std::process::id(),
        nonce(n)
    )
}

/// The process id a temporary file name made for `target_name` with `tag` carries, if
/// `file_name` is one.
pub fn temp_owner(file_name: &OsStr, target_name: &str, tag: &str) -> Option<u32> {
    let name = file_name.to_str()?;
    let rest = name.strip_prefix(&format!(".{}.{tag}-", temp_stem(target_name)))?;
    let pid = rest.split('-').next()?;
    if pid.is_empty() || !pid.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    pid.parse().ok()
}

/// Whether process `pid` is running on this machine. Where that cannot be told, true: a
/// file of a process that may be running is never removed.
pub fn process_alive(pid: u32) -> bool {
    process_running(pid).unwrap_or(true)
}

/// Whether process `pid` is running on this machine; `None` where that cannot be told
/// (not Unix, or an answer other than "exists" and "no such process").
pub fn process_running(pid: u32) -> Option<bool> {
    if pid == std::process::id() {
        return Some(true);
    }
    #[cfg(unix)]
    {
        let Ok(p) = libc::pid_t::try_from(pid) else {
            return Some(false);
        };
        if p <= 0 {
            return Some(false);
        }
        // SAFETY: signal 0 only asks whether the process exists; nothing is sent.
        if unsafe { libc::kill(p, 0) } == 0 {
            return Some(true);
        }
        match std::io::Error::last_os_error().raw_os_error() {
            Some(libc::ESRCH) => Some(false),
            // EPERM: it exists but belongs to someone else.
            Some(libc::EPERM) => Some(true),
            _ => None,
        }
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// A temporary file removed by [`remove_stale_temps`].
#[derive(Clone, Debug, PartialEq)]
pub struct StaleTemp {
    /// The file removed.
    pub path: PathBuf,
    /// Its size, bytes.
    pub bytes: u64,
    /// The process that made it (no longer running).
    pub pid: u32,
}

/// Removes the temporary files beside `target` made with `tag` by processes that are no
/// longer running (killed, crashed): at once where this system tells that the pid in the
/// name is not running (a rerun right after `kill -9` cleans up), and where it cannot be told
/// (not Unix), once nothing has written the file for `min_age`. A file whose pid is running
/// is kept. Returns what it removed; a file it cannot remove is left as it is.
pub fn remove_stale_temps(target: &Path, tag: &str, min_age: Duration) -> Vec<StaleTemp> {
    let Ok(target_name) = file_name_of(target) else {
        return Vec::new();
    };
    let Ok(entries) = std::fs::read_dir(folder_of(target)) else {
        return Vec::new();
    };
    let now = SystemTime::now();
    let mut removed = Vec::new();
    for entry in entries.flatten() {
        let Some(pid) = temp_owner(&entry.file_name(), &target_name, tag) else {
            continue;
        };
        let Ok(meta) = entry.metadata() else {
            continue;
        };
        let idle = meta
            .modified()
            .ok()
            .and_then(|m| now.duration_since(m).ok())
            .unwrap_or_default();
        let dead = match process_running(pid) {
            Some(running) => !running,
            None => idle >= min_age,
        };
        if !meta.is_file() || !dead {
            continue;
        }
        if std::fs::remove_file(entry.path()).is_ok() {
            removed.push(StaleTemp {
                path: entry.path(),
                bytes: meta.len(),
                pid,
            });
        }
    }
    removed
}

/// What a file is, to tell whether it was replaced: the same name holding another file
/// (another inode), or the same file rewritten (length, modification time).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FileIdentity {
    #[cfg(unix)]
    dev_ino: (u64, u64),
    len: u64,
    modified: Option<SystemTime>,
}

impl FileIdentity {
    fn from_meta(meta: &std::fs::Metadata) -> Self {
        #[cfg(unix)]
        use std::os::unix::fs::MetadataExt;
        Self {
            #[cfg(unix)]
            dev_ino: (meta.dev(), meta.ino()),
            len: meta.len(),
            modified: meta.modified().ok(),
        }
    }

    /// The identity of what is at `path` now; `None` when nothing is.
    pub fn of(path: &Path) -> std::io::Result<Option<Self>> {
        match std::fs::metadata(path) {
            Ok(meta) => Ok(Some(Self::from_meta(&meta))),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(e),
        }
    }
}

/// Why [`PendingFile::publish`] did not publish.
#[derive(Debug)]
pub enum PublishError {
    /// Another process wrote the target after the pending file was made.
    Replaced {
        /// The published file.
        target: PathBuf,
    },
    /// Writing, syncing or renaming failed.
    Io(std::io::Error),
}

impl std::fmt::Display for PublishError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PublishError::Replaced { target } => write!(
                f,
                "{} was written by another process while this run was writing it; this \
                 run's result was not published (the file holds the other run's; run \
                 again to replace it)",
                target.display()
            ),
            PublishError::Io(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for PublishError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            PublishError::Io(e) => Some(e),
            PublishError::Replaced { .. } => None,
        }
    }
}

impl From<std::io::Error> for PublishError {
    fn from(e: std::io::Error) -> Self {
        PublishError::Io(e)
    }
}

/// A temporary file beside a target, removed when dropped unless published.
#[derive(Debug)]
pub struct PendingFile {
    target: PathBuf,
    temp: PathBuf,
    /// What the target was when this file was made.
    before: Option<FileIdentity>,
    done: bool,
}

impl PendingFile {
    /// Creates a new, empty temporary file beside `target` that no other process, thread
    /// or call has (see the module), and notes what `target` is now.
    pub fn beside(target: &Path, tag: &str) -> std::io::Result<(Self, File)> {
        let target_name = file_name_of(target)?;
        let before = FileIdentity::of(target)?;
        let dir = folder_of(target);
        let mut tries = 0;
        loop {
            let temp = dir.join(temp_name(target, &target_name, tag));
            match File::options().write(true).create_new(true).open(&temp) {
                Ok(f) => {
                    let pending = Self {
                        target: target.to_path_buf(),
                        temp,
                        before,
                        done: false,
                    };
                    return Ok((pending, f));
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && tries < 8 => {
                    tries += 1;
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// The temporary file: write here.
    pub fn temp_path(&self) -> &Path {
        &self.temp
    }

    /// The file this will publish to.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Renames the temporary file over the target, whatever is there now.
    pub fn replace(mut self) -> std::io::Result<()> {
        std::fs::rename(&self.temp, &self.target)?;
        self.done = true;
        Ok(())
    }

    /// Publishes the temporary file as the target only if nobody else did since it was
    /// made: if the target is not what it was then, the temporary file is removed and
    /// [`PublishError::Replaced`] says so. On Unix a lock on the target makes the check
    /// and the rename one step for every tiepoint process.
    pub fn publish(mut self) -> Result<(), PublishError> {
        let replaced = || PublishError::Replaced {
            target: self.target.clone(),
        };
        match &self.before {
            None => self.publish_new()?,
            Some(before) => {
                let _lock = lock(&self.target);
                match FileIdentity::of(&self.target)? {
                    Some(now) if &now == before => std::fs::rename(&self.temp, &self.target)?,
                    Some(_) => return Err(replaced()),
                    // Removed meanwhile: nobody else's result is there to keep.
                    None => self.publish_new()?,
                }
            }
        }
        self.done = true;
        Ok(())
    }

    /// Publishes where the target is absent, failing if another file appears there: a hard
    /// link never replaces an existing name. Where links are not supported (FAT, some
    /// network file systems), checks, then renames.
    fn publish_new(&self) -> Result<(), PublishError> {
        match std::fs::hard_link(&self.temp, &self.target) {
            Ok(()) => {
                // Published; the temporary name goes (if that fails, it is a second name
                // of the same complete file, removed as stale by a later run).
                let _ = std::fs::remove_file(&self.temp);
                Ok(())
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                Err(PublishError::Replaced {
                    target: self.target.clone(),
                })
            }
            Err(_) => {
                if FileIdentity::of(&self.target)?.is_some() {
                    return Err(PublishError::Replaced {
                        target: self.target.clone(),
                    });
                }
                Ok(std::fs::rename(&self.temp, &self.target)?)
            }
        }
    }
}

impl Drop for PendingFile {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_file(&self.temp);
        }
    }
}

/// An exclusive lock on the file at `path` (held until dropped), where one can be taken.
#[cfg(unix)]
fn lock(path: &Path) -> Option<File> {
    use std::os::fd::AsRawFd;
    let f = File::open(path).ok()?;
    // SAFETY: flock on a descriptor this function owns; released when `f` is closed.
    (unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) } == 0).then_some(f)
}

#[cfg(not(unix))]
fn lock(_path: &Path) -> Option<File> {
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temp_names_are_unique_per_call_and_carry_the_pid() {
        let dir = std::env::temp_dir().join(format!("tiepoint-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let target = dir.join("out.laz");
        let a = PendingFile::beside(&target, "partial").unwrap().0;
        let b = PendingFile::beside(&target, "partial").unwrap().0;
        assert_ne!(a.temp_path(), b.temp_path());
        for p in [a.temp_path(), b.temp_path()] {
            assert!(p.exists());
            assert_eq!(p.extension().unwrap(), "laz", "{}", p.display());
            assert_eq!(
                temp_owner(p.file_name().unwrap(), "out.laz", "partial"),
                Some(std::process::id())
            );
        }
        let (pa, pb) = (a.temp_path().to_path_buf(), b.temp_path().to_path_buf());
        drop((a, b));
        assert!(
            !pa.exists() && !pb.exists(),
            "dropped pending files are removed"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_name_of_240_bytes_is_written_and_its_temporary_file_recognised() {
        // Issue 39, item 9: a legal 240-character name failed with "File name too long"
        // because of the temporary name beside it.
        let dir = std::env::temp_dir().join(format!("tiepoint-io-long-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let name = format!("{}.json", "n".repeat(235));
        let path = dir.join(&name);
        write_atomically(&path, b"{}").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"{}");
        let temp = temp_name(&path, &name, "tmp");
        assert!(temp.len() < 160, "{temp}");
        assert!(temp.ends_with(".json"));
        assert_eq!(
            temp_owner(OsStr::new(&temp), &name, "tmp"),
            Some(std::process::id())
        );
        // Another long name with the same first 100 bytes is another stem.
        let other = format!("{}x.json", "n".repeat(235));
        assert_eq!(temp_owner(OsStr::new(&temp), &other, "tmp"), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn temp_owner_reads_only_its_own_names() {
        let own = OsStr::new(".a.csv.partial-123-0-0badf00d.csv");
        assert_eq!(temp_owner(own, "a.csv", "partial"), Some(123));
        for other in [
            ".a.csv.partial.csv",
            ".b.csv.partial-123-0-0badf00d.csv",
            ".a.csv.tmp-123-0-1.csv",
            ".a.csv.partial--0-1.csv",
            ".a.csv.partial-12x-0-1.csv",
            "a.csv",
        ] {
            assert_eq!(
                temp_owner(OsStr::new(other), "a.csv", "partial"),
                None,
                "{other}"
            );
        }
    }

    #[test]
    fn threads_writing_one_file_at_once_never_mix() {
        let dir = std::env::temp_dir().join(format!("tiepoint-io-t-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let target = dir.join("project.json");
        let docs: Vec<Vec<u8>> = (0..8u8).map(|k| vec![b'a' + k; 200_000]).collect();
        std::thread::scope(|s| {
            for d in &docs {
                let target = &target;
                s.spawn(move || {
                    for _ in 0..5 {
                        write_atomically(target, d).unwrap();
                    }
                });
            }
        });
        let got = std::fs::read(&target).unwrap();
        assert!(
            docs.contains(&got),
            "the file is one writer's whole document"
        );
        // Nothing but the file itself is left.
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn publish_refuses_a_target_written_meanwhile() {
        let dir = std::env::temp_dir().join(format!("tiepoint-io-p-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // Absent at the start, then written by someone else: not published.
        let target = dir.join("out.csv");
        let (mine, mut f) = PendingFile::beside(&target, "partial").unwrap();
        f.write_all(b"mine").unwrap();
        let temp = mine.temp_path().to_path_buf();
        std::fs::write(&target, b"theirs").unwrap();
        let err = mine.publish().unwrap_err();
        assert!(matches!(err, PublishError::Replaced { .. }), "{err}");
        assert!(err.to_string().contains("another process"), "{err}");
        assert_eq!(std::fs::read(&target).unwrap(), b"theirs");
        assert!(!temp.exists());
        // Present at the start and replaced (another inode): not published either.
        let (mine, _) = PendingFile::beside(&target, "partial").unwrap();
        write_atomically(&target, b"again theirs").unwrap();
        assert!(matches!(mine.publish(), Err(PublishError::Replaced { .. })));
        assert_eq!(std::fs::read(&target).unwrap(), b"again theirs");
        // Unchanged: published.
        let (mine, mut f) = PendingFile::beside(&target, "partial").unwrap();
        f.write_all(b"mine").unwrap();
        mine.publish().unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"mine");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn stale_temps_of_dead_processes_are_removed_and_live_ones_kept() {
        let dir = std::env::temp_dir().join(format!("tiepoint-io-s-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let target = dir.join("out.csv");
        // A process that has exited: its pid is free (until reused, when it is kept).
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let old = SystemTime::now() - Duration::from_secs(3600);
        let make = |name: String, age: SystemTime| {
            let p = dir.join(name);
            std::fs::write(&p, [0u8; 100]).unwrap();
            File::options()
                .write(true)
                .open(&p)
                .unwrap()
                .set_modified(age)
                .unwrap();
            p
        };
        let stale = make(format!(".out.csv.partial-{dead}-0-1.csv"), old);
        let fresh = make(
            format!(".out.csv.partial-{dead}-1-1.csv"),
            SystemTime::now(),
        );
        let live = make(
            format!(".out.csv.partial-{}-0-1.csv", std::process::id()),
            old,
        );
        let other = make(format!(".other.csv.partial-{dead}-0-1.csv"), old);
        let removed = remove_stale_temps(&target, "partial", Duration::from_secs(60));
        if process_alive(dead) {
            assert!(removed.is_empty(), "pid {dead} was reused: nothing goes");
        } else {
            // A dead process's partial goes at once, however recently it was written (a
            // rerun right after `kill -9`).
            let mut removed = removed;
            removed.sort_by(|a, b| a.path.cmp(&b.path));
            assert_eq!(
                removed,
                vec![
                    StaleTemp {
                        path: stale.clone(),
                        bytes: 100,
                        pid: dead
                    },
                    StaleTemp {
                        path: fresh.clone(),
                        bytes: 100,
                        pid: dead
                    }
                ]
            );
            assert!(!stale.exists() && !fresh.exists());
        }
        assert!(live.exists() && other.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
