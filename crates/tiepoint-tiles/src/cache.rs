//! The persistent tile cache: one file per fetched tile under the cache folder, written
//! atomically, and an empty marker for tiles the server does not have. A tile older than
//! `max_age` is fetched again when the network answers and used as it is when it does not.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use tiepoint_core::geodesy::TileId;

use crate::source::TileSource;

/// Re-fetch after a month; the OSM policy asks for at least a week of caching.
pub const DEFAULT_MAX_AGE: Duration = Duration::from_secs(30 * 24 * 3600);

#[derive(Clone, Debug)]
pub struct DiskCache {
    dir: PathBuf,
    max_age: Duration,
}

/// What the cache holds for a tile.
#[derive(Clone, Debug, PartialEq)]
pub enum Cached {
    Tile {
        bytes: Vec<u8>,
        fresh: bool,
    },
    /// The server said it has no such tile.
    Missing {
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

    pub fn with_max_age(mut self, max_age: Duration) -> Self {
        self.max_age = max_age;
        self
    }

    /// `$XDG_CACHE_HOME/tiepoint/tiles`, else `~/.cache/tiepoint/tiles`.
    pub fn default_root() -> Option<PathBuf> {
        std::env::var_os("XDG_CACHE_HOME")
            .map(PathBuf::from)
            .filter(|p| p.is_absolute())
            .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
            .map(|c| c.join("tiepoint").join("tiles"))
    }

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

    pub fn put(&self, t: TileId, bytes: &[u8]) -> std::io::Result<()> {
        let path = self.path(t, "tile");
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
        tiepoint_core::io::write_atomically(&path, bytes)?;
        let _ = std::fs::remove_file(self.path(t, "none"));
        Ok(())
    }

    pub fn put_missing(&self, t: TileId) -> std::io::Result<()> {
        let path = self.path(t, "none");
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
        tiepoint_core::io::write_atomically(&path, b"")
    }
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
}
