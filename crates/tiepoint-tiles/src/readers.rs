//! Reading one tile's bytes from a source: HTTP(S), a folder, an MBTiles file. Blocking;
//! the loader calls them on its worker threads.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Duration;

use rusqlite::{Connection, OpenFlags, OptionalExtension};
use tiepoint_core::geodesy::TileId;

use crate::coverage::{Bounds, Coverage};
use crate::source::{TileSource, expand_template};

// Here, not in source.rs, because checking what was typed opens the file with a reader.
impl TileSource {
    /// The source the user typed, or why it cannot be one (`what` names it in the sentences:
    /// "a basemap"): a URL template needs {z}, {x} and {y}; a file must be an `.mbtiles` file that exists; a
    /// folder must exist.
    pub fn from_text(text: &str, what: &str) -> Result<TileSource, String> {
        let text = text.trim();
        if Self::is_url(text) {
            let has = |k: &str| text.contains(k);
            if !(has("{z}") && has("{x}") && (has("{y}") || has("{-y}"))) {
                return Err(format!(
                    "{text}: a tile URL needs {{z}}, {{x}} and {{y}} (or {{-y}}) in it, e.g. https://tiles.example.org/{{z}}/{{x}}/{{y}}.png."
                ));
            }
            return Ok(TileSource::custom(text));
        }
        let path = std::path::Path::new(text);
        if path.is_dir() {
            return Ok(TileSource::custom(text));
        }
        if path.is_file() {
            return if text.to_ascii_lowercase().ends_with(".mbtiles") {
                // A renamed or damaged file is refused here, before the map lets go of its source.
                MbtilesReader::open(path)
                    .map(|_| TileSource::custom(text))
                    .map_err(|e| format!("{e}."))
            } else {
                Err(format!(
                    "{text} is a file, but not an .mbtiles file: {what} is an .mbtiles file, a folder of {{z}}/{{x}}/{{y}} tiles or a tile URL."
                ))
            };
        }
        Err(format!(
            "{text}: no such file or folder ({what} is an .mbtiles file, a folder of {{z}}/{{x}}/{{y}} tiles or a tile URL)."
        ))
    }
}

/// Tiles are small; anything bigger is not a tile.
const MAX_TILE_BYTES: u64 = 8 << 20;

/// Why a tile could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TileError {
    /// Worth trying again later: the server failed, timed out or could not be reached.
    #[error("{0}")]
    Transient(String),
    /// Trying again will not help.
    #[error("{0}")]
    Permanent(String),
}

impl TileError {
    /// Whether trying again later may help.
    pub fn is_transient(&self) -> bool {
        matches!(self, Self::Transient(_))
    }
}

/// One source's tiles. `Ok(None)`: the source has no such tile (404, not in the file).
pub trait TileReader: Send + Sync {
    /// The tile's encoded bytes; `Ok(None)` when the source has no such tile.
    fn read(&self, tile: TileId) -> Result<Option<Vec<u8>>, TileError>;
}

/// What `source` holds: what the file or folder itself says (an MBTiles file's metadata,
/// else its tiles' range; a folder's zoom folders and tiles), else what its settings declare.
/// Blocking (a folder is listed, a large file queried): call it on a worker.
pub fn coverage_of(source: &TileSource) -> Coverage {
    own_coverage(source).or(source.declared_coverage())
}

/// What a folder or MBTiles file itself holds (nothing known for a URL). Blocking.
pub fn own_coverage(source: &TileSource) -> Coverage {
    match source {
        TileSource::Folder { path, tms, .. } => folder_coverage(path, *tms),
        TileSource::Mbtiles { path, .. } => MbtilesReader::open(path).map_or_else(
            |_| Coverage::default(),
            |r| {
                let mut info = r.info.clone();
                if let Ok(c) = r.connection.lock() {
                    fill_from_tiles(&c, &mut info);
                }
                Coverage {
                    zooms: info.min_zoom.zip(info.max_zoom),
                    bounds: info.bounds,
                }
            },
        ),
        TileSource::Xyz { .. } => Coverage::default(),
    }
}

/// `tiepoint/<version>`, with where to find the project, as the OSM tile policy asks.
pub fn user_agent() -> String {
    format!(
        "tiepoint/{} (+https://github.com/tiepoint/tiepoint)",
        env!("CARGO_PKG_VERSION")
    )
}

/// Tiles from an XYZ server over HTTP(S).
pub struct HttpReader {
    agent: ureq::Agent,
    template: String,
    subdomains: Vec<String>,
    tms: bool,
}

impl HttpReader {
    /// A reader for a URL template (see [`crate::TileSource::Xyz`]), each request limited to
    /// `timeout`.
    pub fn new(template: &str, subdomains: &[String], tms: bool, timeout: Duration) -> Self {
        let agent = ureq::Agent::config_builder()
            .timeout_global(Some(timeout))
            .user_agent(user_agent())
            .http_status_as_error(false)
            .max_idle_connections_per_host(2)
            .build()
            .into();
        Self {
            agent,
            template: template.to_string(),
            subdomains: subdomains.to_vec(),
            tms,
        }
    }

    /// The URL of `tile`.
    pub fn url(&self, tile: TileId) -> String {
        expand_template(&self.template, &self.subdomains, self.tms, tile)
    }
}

impl TileReader for HttpReader {
    fn read(&self, tile: TileId) -> Result<Option<Vec<u8>>, TileError> {
        let url = self.url(tile);
        let mut response = self.agent.get(&url).call().map_err(|e| {
            let why = match &e {
                ureq::Error::Timeout(_) => "timed out".to_string(),
                ureq::Error::ConnectionFailed => "the connection was refused".to_string(),
                ureq::Error::HostNotFound => "the host was not found (offline?)".to_string(),
                other => {
                    let text = other.to_string();
                    if text.contains("lookup address") || text.contains("not known") {
                        "the server's name cannot be resolved (offline?)".to_string()
                    } else {
                        text
                    }
                }
            };
            TileError::Transient(format!("{url}: {why}"))
        })?;
        let status = response.status().as_u16();
        match status {
            204 | 404 => Ok(None),
            200..=299 => response
                .body_mut()
                .with_config()
                .limit(MAX_TILE_BYTES)
                .read_to_vec()
                .map(Some)
                .map_err(|e| TileError::Transient(format!("{url}: {e}"))),
            429 | 500..=599 => Err(TileError::Transient(format!(
                "{url}: the server answered {status}"
            ))),
            _ => Err(TileError::Permanent(format!(
                "{url}: the server answered {status}"
            ))),
        }
    }
}

/// Tiles from a folder of `{z}/{x}/{y}.png|jpg|jpeg|webp`.
pub struct FolderReader {
    root: PathBuf,
    tms: bool,
}

const IMAGE_EXTENSIONS: [&str; 4] = ["png", "jpg", "jpeg", "webp"];

impl FolderReader {
    /// A reader of the folder `root` (`tms`: rows counted from the south); an error if it is
    /// not a folder.
    pub fn new(root: &Path, tms: bool) -> Result<Self, TileError> {
        if !root.is_dir() {
            return Err(TileError::Permanent(format!(
                "{}: no such folder; a folder source holds {{z}}/{{x}}/{{y}}.png tiles",
                root.display()
            )));
        }
        Ok(Self {
            root: root.to_path_buf(),
            tms,
        })
    }
}

/// Entries read at most, in all, while finding what a folder holds (a folder of a whole
/// city's tiles must not keep the worker listing for minutes).
const MAX_SCANNED: usize = 50_000;

/// The numeric names in `dir` (zoom levels, columns, rows), taking entries from `budget`.
fn numbered(dir: &Path, budget: &mut usize) -> Vec<u32> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for e in entries.filter_map(Result::ok) {
        if *budget == 0 {
            break;
        }
        *budget -= 1;
        let name = e.file_name();
        if let Some(n) = name
            .to_str()
            .and_then(|n| n.split('.').next()?.parse::<u32>().ok())
        {
            out.push(n);
        }
    }
    out
}

/// The zoom levels a folder holds (its numeric subfolders) and the area of its lowest one.
fn folder_coverage(root: &Path, tms: bool) -> Coverage {
    let mut budget = MAX_SCANNED;
    let zooms: Vec<u8> = numbered(root, &mut budget)
        .into_iter()
        .filter_map(|z| u8::try_from(z).ok().filter(|z| *z <= 30))
        .filter(|z| root.join(z.to_string()).is_dir())
        .collect();
    let (Some(&lo), Some(&hi)) = (zooms.iter().min(), zooms.iter().max()) else {
        return Coverage::default();
    };
    let dir = root.join(lo.to_string());
    let n = 1u64 << lo;
    let columns: Vec<u32> = numbered(&dir, &mut budget)
        .into_iter()
        .filter(|x| u64::from(*x) < n)
        .collect();
    let mut rows = (u32::MAX, 0u32);
    for x in &columns {
        for y in numbered(&dir.join(x.to_string()), &mut budget) {
            if u64::from(y) < n {
                let y = if tms {
                    ((n - 1) - u64::from(y)) as u32
                } else {
                    y
                };
                rows = (rows.0.min(y), rows.1.max(y));
            }
        }
    }
    let bounds = match (columns.iter().min(), columns.iter().max()) {
        (Some(&x0), Some(&x1)) if rows.0 <= rows.1 => Bounds::of_tiles(
            TileId {
                z: lo,
                x: x0,
                y: rows.0,
            },
            TileId {
                z: lo,
                x: x1,
                y: rows.1,
            },
        ),
        _ => None,
    };
    Coverage {
        zooms: Some((lo, hi)),
        bounds,
    }
}

impl TileReader for FolderReader {
    fn read(&self, tile: TileId) -> Result<Option<Vec<u8>>, TileError> {
        let y = if self.tms { tile.tms_y() } else { tile.y };
        let stem = self
            .root
            .join(tile.z.to_string())
            .join(tile.x.to_string())
            .join(y.to_string());
        for ext in IMAGE_EXTENSIONS {
            let path = stem.with_extension(ext);
            let meta = match std::fs::metadata(&path) {
                Ok(m) => m,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
                Err(e) => {
                    return Err(TileError::Permanent(format!("{}: {e}", path.display())));
                }
            };
            return read_tile_file(&path, &meta).map(Some);
        }
        Ok(None)
    }
}

/// A tile file is at most this big: a 256 px PNG is tens of kilobytes, a 512 px one rarely
/// more than a megabyte.
pub const MAX_TILE_FILE_BYTES: u64 = 16 << 20;

/// Reads a tile file `meta` describes (symlinks followed): only a regular file, only up to
/// [`MAX_TILE_FILE_BYTES`] — a link to `/dev/zero` would be read until memory ran out, and a
/// pipe would block the reader for ever.
fn read_tile_file(path: &Path, meta: &std::fs::Metadata) -> Result<Vec<u8>, TileError> {
    use std::io::Read;
    let fail = |why: String| TileError::Permanent(format!("{}: {why}", path.display()));
    if !meta.is_file() {
        return Err(fail(
            "not a regular file (a device, a pipe or a folder): a tile is an image file".into(),
        ));
    }
    if meta.len() > MAX_TILE_FILE_BYTES {
        return Err(fail(format!(
            "{} bytes is no map tile (at most {} MB)",
            meta.len(),
            MAX_TILE_FILE_BYTES >> 20
        )));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_TILE_FILE_BYTES + 1).read_to_end(&mut bytes))
        .map_err(|e| fail(e.to_string()))?;
    if bytes.len() as u64 > MAX_TILE_FILE_BYTES {
        return Err(fail(format!(
            "grew past {} MB while read: no map tile",
            MAX_TILE_FILE_BYTES >> 20
        )));
    }
    Ok(bytes)
}

/// What an MBTiles file says of itself (its `metadata` table).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MbtilesInfo {
    /// The tileset's name.
    pub name: Option<String>,
    /// The tile encoding, e.g. "png" or "jpg".
    pub format: Option<String>,
    /// Lowest zoom level held.
    pub min_zoom: Option<u8>,
    /// Highest zoom level held.
    pub max_zoom: Option<u8>,
    /// Attribution to show with the map.
    pub attribution: Option<String>,
    /// The area held: the metadata's `bounds`, or else the tiles' own range.
    pub bounds: Option<Bounds>,
}

/// Tiles from an MBTiles file (SQLite).
pub struct MbtilesReader {
    path: PathBuf,
    connection: Mutex<Connection>,
    /// What the file's metadata says.
    pub info: MbtilesInfo,
}

impl MbtilesReader {
    /// Opens the file read-only and reads its metadata.
    pub fn open(path: &Path) -> Result<Self, TileError> {
        let fail = |why: String| TileError::Permanent(format!("{}: {why}", path.display()));
        if !path.is_file() {
            return Err(fail("no such file".into()));
        }
        let connection = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(|e| fail(e.to_string()))?;
        let has_tiles: bool = connection
            .query_row(
                "SELECT count(*) FROM sqlite_master WHERE name = 'tiles' AND type IN ('table', 'view')",
                [],
                |r| r.get::<_, i64>(0),
            )
            .map(|n| n > 0)
            .map_err(|e| fail(format!("not an SQLite file ({e})")))?;
        if !has_tiles {
            return Err(fail("not an MBTiles file: it has no `tiles` table".into()));
        }
        let info = read_metadata(&connection);
        if info.format.as_deref().is_some_and(|f| f == "pbf") {
            return Err(fail(
                "holds vector tiles (format pbf); tiepoint draws raster tiles (png, jpg)".into(),
            ));
        }
        Ok(Self {
            path: path.to_path_buf(),
            connection: Mutex::new(connection),
            info,
        })
    }
}

fn read_metadata(c: &Connection) -> MbtilesInfo {
    let get = |key: &str| -> Option<String> {
        c.query_row("SELECT value FROM metadata WHERE name = ?1", [key], |r| {
            r.get::<_, String>(0)
        })
        .ok()
    };
    MbtilesInfo {
        name: get("name"),
        format: get("format"),
        min_zoom: get("minzoom").and_then(|v| v.trim().parse().ok()),
        max_zoom: get("maxzoom").and_then(|v| v.trim().parse().ok()),
        attribution: get("attribution"),
        bounds: get("bounds").and_then(|b| Bounds::parse(&b)),
    }
}

/// What the `tiles` table holds, for a file whose metadata does not say: its zoom levels,
/// and the range of its lowest level (MBTiles rows count from the south).
fn fill_from_tiles(c: &Connection, info: &mut MbtilesInfo) {
    if (info.min_zoom.is_none() || info.max_zoom.is_none())
        && let Ok((Some(lo), Some(hi))) = c.query_row(
            "SELECT min(zoom_level), max(zoom_level) FROM tiles",
            [],
            |r| Ok((r.get::<_, Option<i64>>(0)?, r.get::<_, Option<i64>>(1)?)),
        )
    {
        info.min_zoom = info.min_zoom.or(u8::try_from(lo).ok());
        info.max_zoom = info.max_zoom.or(u8::try_from(hi).ok());
    }
    if info.bounds.is_some() {
        return;
    }
    // The lowest level that holds tiles (a `minzoom` may claim less than the file holds).
    let lowest = c
        .query_row("SELECT min(zoom_level) FROM tiles", [], |r| {
            r.get::<_, Option<i64>>(0)
        })
        .ok()
        .flatten()
        .and_then(|z| u8::try_from(z).ok());
    let Some(z) = lowest.or(info.min_zoom).filter(|z| *z <= 30) else {
        return;
    };
    let n = 1i64 << z;
    let range = c.query_row(
        "SELECT min(tile_column), max(tile_column), min(tile_row), max(tile_row) FROM tiles WHERE zoom_level = ?1",
        [i64::from(z)],
        |r| {
            Ok((
                r.get::<_, Option<i64>>(0)?,
                r.get::<_, Option<i64>>(1)?,
                r.get::<_, Option<i64>>(2)?,
                r.get::<_, Option<i64>>(3)?,
            ))
        },
    );
    if let Ok((Some(x0), Some(x1), Some(r0), Some(r1))) = range
        && [x0, x1, r0, r1].iter().all(|v| (0..n).contains(v))
    {
        // TMS rows: the northern edge is the highest row.
        let tile = |x: i64, row: i64| TileId {
            z,
            x: x as u32,
            y: (n - 1 - row) as u32,
        };
        info.bounds = Bounds::of_tiles(tile(x0, r1), tile(x1, r0));
    }
}

impl TileReader for MbtilesReader {
    fn read(&self, tile: TileId) -> Result<Option<Vec<u8>>, TileError> {
        let c = self
            .connection
            .lock()
            .map_err(|_| TileError::Permanent("the MBTiles reader failed earlier".into()))?;
        // MBTiles rows count from the south (TMS).
        c.query_row(
            "SELECT tile_data FROM tiles WHERE zoom_level = ?1 AND tile_column = ?2 AND tile_row = ?3",
            (i64::from(tile.z), i64::from(tile.x), i64::from(tile.tms_y())),
            |r| r.get::<_, Vec<u8>>(0),
        )
        .optional()
        .map_err(|e| TileError::Permanent(format!("{}: {e}", self.path.display())))
    }
}

/// Opens the reader for `source` (paths already resolved).
pub fn open_reader(source: &TileSource) -> Result<Box<dyn TileReader>, TileError> {
    Ok(match source {
        TileSource::Xyz {
            template,
            subdomains,
            tms,
            ..
        } => Box::new(HttpReader::new(
            template,
            subdomains,
            *tms,
            Duration::from_secs(15),
        )),
        TileSource::Folder { path, tms, .. } => Box::new(FolderReader::new(path, *tms)?),
        TileSource::Mbtiles { path, .. } => Box::new(MbtilesReader::open(path)?),
    })
}
