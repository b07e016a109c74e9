//! The persistent tile cache: one file per fetched tile under the cache folder, written
//! atomically, and an empty marker for tiles the server does not have. A tile older than
//! `max_age` is fetched again when the network answers and used as it is when it does not.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use tiepoint_core::geodesy::TileId;

use crate::source::TileSource;

/// Re-fetch after a month; the OSM policy asks for at least a week of caching.
pub const DEFAULT_MAX_AGE: Duration = Duration::from_secs(30 * 24 * 3600);

/// The whole cache (every source) is trimmed to this: some 40,000 street tiles or 20,000
/// imagery tiles, a few cities' worth of zoom 19.
pub const DEFAULT_MAX_BYTES: u64 = 1 << 30;

/// A temporary file older than this is left from a crash mid-write.
const STALE_TEMP: Duration = Duration::from_secs(3600);

/// One source's tiles on disk, `{z}/{x}/{y}.tile` (or `.none` for a missing tile).
#[derive(Clone, Debug)]
pub struct DiskCache {
    dir: PathBuf,
    max_age: Duration,
}

/// What the cache holds for a tile.
#[derive(Clone, Debug, PartialEq)]
pub enum Cached {
    /// The tile's bytes (PNG, JPEG, … as the source sent them).
    Tile {
        /// The bytes.
        bytes: Vec<u8>,
        /// Younger than the cache's maximum age.
        fresh: bool,
    },
    /// The server said it has no such tile.
    Missing {
        /// Younger than the cache's maximum age.
        fresh: bool,
    },
}

impl DiskCache {
    /// The cache of `source` under `root`.
    pub fn new(root: &Path, source: &TileSource) -> Self {
        Self {
            dir: root.join(source.cache_key()),
            max_age: DEFAULT_MAX_AGE,
        }
    }

    /// Tiles older than `max_age` count as stale (default [`DEFAULT_MAX_AGE`]).
    pub fn with_max_age(mut self, max_age: Duration) -> Self {
        self.max_age = max_age;
        self
    }

    /// `tiles` in the user's cache folder ([`tiepoint_core::dirs::cache_dir`]).
    pub fn default_root() -> Option<PathBuf> {
        tiepoint_core::dirs::cache_dir().map(|c| c.join("tiles"))
    }

    /// This source's cache folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn path(&self, t: TileId, ext: &str) -> PathBuf {
        self.dir
            .join(t.z.to_string())
            .join(t.x.to_string())
            .join(format!("{}.{ext}", t.y))
    }

    fn fresh(&self, path: &Path) -> bool {
        std::fs::metadata(path)
            .and_then(|m| m.modified())
            .ok()
            .and_then(|m| SystemTime::now().duration_since(m).ok())
            .is_some_and(|age| age <= self.max_age)
    }

    /// The cached tile or missing marker; `None` when nothing is cached.
    pub fn get(&self, t: TileId) -> Option<Cached> {
        let tile = self.path(t, "tile");
        if let Ok(bytes) = std::fs::read(&tile) {
            return Some(Cached::Tile {
                fresh: self.fresh(&tile),
                bytes,
            });
        }
        let none = self.path(t, "none");
        none.is_file().then(|| Cached::Missing {
            fresh: self.fresh(&none),
        })
    }

    /// Stores a tile's bytes atomically (and drops a missing marker).
    pub fn put(&self, t: TileId, bytes: &[u8]) -> std::io::Result<()> {
        let path = self.path(t, "tile");
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
        tiepoint_core::io::write_atomically(&path, bytes)?;
        let _ = std::fs::remove_file(self.path(t, "none"));
        Ok(())
    }

    /// Records that the source has no such tile.
    pub fn put_missing(&self, t: TileId) -> std::io::Result<()> {
        let path = self.path(t, "none");
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
        tiepoint_core::io::write_atomically(&path, b"")
    }
}

/// What [`trim`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrimReport {
    /// Files kept.
    pub kept_files: usize,
    /// Bytes kept.
    pub kept_bytes: u64,
    /// Files removed (oldest first).
    pub removed_files: usize,
    /// Bytes removed.
    pub removed_bytes: u64,
}

/// Keeps everything cached under `root` (all sources) within `max_bytes` by deleting the
/// tiles fetched longest ago first, and removes temporary files a crash left behind. Safe to
/// run while loaders write: a tile deleted under a reader is fetched again.
pub fn trim(root: &Path, max_bytes: u64) -> std::io::Result<TrimReport> {
    let mut files = Vec::new();
    let mut dirs = Vec::new();
    collect(root, 0, &mut files, &mut dirs)?;
    let now = SystemTime::now();
    let age = |t: SystemTime| now.duration_since(t).unwrap_or_default();
    let mut report = TrimReport::default();
    let (temps, mut kept): (Vec<_>, Vec<_>) = files.into_iter().partition(|(p, _, _)| {
        p.file_name()
            .is_some_and(|n| n.to_string_lossy().contains(".tmp-"))
    });
    for (path, bytes, modified) in temps {
        if age(modified) > STALE_TEMP && std::fs::remove_file(&path).is_ok() {
            report.removed_files += 1;
            report.removed_bytes += bytes;
        }
    }
    // Oldest first; what is left after the cut is the newest `max_bytes`.
    kept.sort_by_key(|(_, _, modified)| *modified);
    let mut total: u64 = kept.iter().map(|(_, b, _)| b).sum();
    for (path, bytes, _) in &kept {
        if total <= max_bytes {
            break;
        }
        if std::fs::remove_file(path).is_ok() {
            total -= bytes;
            report.removed_files += 1;
            report.removed_bytes += bytes;
        }
    }
    report.kept_bytes = total;
    report.kept_files = kept.iter().filter(|(p, _, _)| p.exists()).count();
    // Emptied z/x folders, deepest first; a folder still in use is not empty and stays.
    for d in dirs.iter().rev() {
        let _ = std::fs::remove_dir(d);
    }
    Ok(report)
}

/// Files (path, size, modified) below `dir`, to the cache's depth (source/z/x/file).
fn collect(
    dir: &Path,
    depth: usize,
    files: &mut Vec<(PathBuf, u64, SystemTime)>,
    dirs: &mut Vec<PathBuf>,
) -> std::io::Result<()> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e),
    };
    for entry in entries.flatten() {
        let Ok(kind) = entry.file_type() else {
            continue;
        };
        let path = entry.path();
        if kind.is_dir() && depth < 3 {
            collect(&path, depth + 1, files, dirs)?;
            if depth > 0 {
                dirs.push(path);
            }
        } else if kind.is_file()
            && let Ok(meta) = entry.metadata()
        {
            let modified = meta.modified().unwrap_or(SystemTime::UNIX_EPOCH);
            files.push((path, meta.len(), modified));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stores_tiles_and_missing_markers_and_ages_them() {
        let dir = tempfile::tempdir().unwrap();
        let cache = DiskCache::new(dir.path(), &TileSource::openstreetmap());
        let t = TileId { z: 5, x: 3, y: 9 };
        assert_eq!(cache.get(t), None);
        cache.put_missing(t).unwrap();
        assert_eq!(cache.get(t), Some(Cached::Missing { fresh: true }));
        cache.put(t, b"png").unwrap();
        assert_eq!(
            cache.get(t),
            Some(Cached::Tile {
                bytes: b"png".to_vec(),
                fresh: true
            })
        );
        let old = cache.clone().with_max_age(Duration::ZERO);
        std::thread::sleep(Duration::from_millis(20));
        assert!(matches!(
            old.get(t),
            Some(Cached::Tile { fresh: false, .. })
        ));
    }

    #[test]
    fn trimming_keeps_the_newest_tiles_within_the_limit_and_clears_crash_leftovers() {
        let root = tempfile::tempdir().unwrap();
        let osm = DiskCache::new(root.path(), &TileSource::openstreetmap());
        let other = DiskCache::new(root.path(), &TileSource::esri_world_imagery());
        let base = SystemTime::now() - Duration::from_secs(10 * 24 * 3600);
        let mut tiles = Vec::new();
        for k in 0..10u32 {
            let cache = if k % 2 == 0 { &osm } else { &other };
            let t = TileId { z: 17, x: k, y: 7 };
            cache.put(t, &vec![k as u8; 1000]).unwrap();
            // Fetched k hours after `base`: tile 0 is the oldest.
            let f = std::fs::File::options()
                .write(true)
                .open(cache.path(t, "tile"))
                .unwrap();
            f.set_modified(base + Duration::from_secs(3600 * k as u64))
                .unwrap();
            tiles.push((cache.clone(), t));
        }
        // A temporary file from a crash two hours ago, and one being written now.
        let dead = osm.dir().join(".3.tile.tmp-999");
        std::fs::write(&dead, [0u8; 500]).unwrap();
        std::fs::File::options()
            .write(true)
            .open(&dead)
            .unwrap()
            .set_modified(SystemTime::now() - Duration::from_secs(7200))
            .unwrap();
        let live = osm.dir().join(".4.tile.tmp-1000");
        std::fs::write(&live, [0u8; 500]).unwrap();

        let r = trim(root.path(), 6500).unwrap();
        assert_eq!(r.removed_files, 5, "{r:?}"); // 4 oldest tiles and the dead temp file
        assert_eq!(r.removed_bytes, 4500);
        assert!(r.kept_bytes <= 6500, "{r:?}");
        for (k, (cache, t)) in tiles.iter().enumerate() {
            assert_eq!(cache.get(*t).is_some(), k >= 4, "tile {k}");
        }
        assert!(!dead.exists() && live.exists());
        // The emptied column folders are gone; a second trim has nothing to do.
        assert!(!osm.dir().join("17/0").exists());
        assert!(osm.dir().join("17/4").exists());
        let again = trim(root.path(), 6500).unwrap();
        assert_eq!(again.removed_files, 0);
        // A cache that was never made is nothing to trim.
        assert_eq!(
            trim(&root.path().join("nope"), 1).unwrap(),
            TrimReport::default()
        );
    }
}
