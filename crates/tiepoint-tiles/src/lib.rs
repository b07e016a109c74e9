//! Map tiles for tiepoint's basemap, without the UI: where tiles come from (an XYZ server,
//! a folder, an MBTiles file), the persistent cache, a loader that fetches and decodes on
//! worker threads with retries, and the map camera's f64 Web Mercator arithmetic.

pub mod cache;
pub mod loader;
pub mod readers;
pub mod source;
pub mod view;

pub use cache::{DiskCache, TrimReport, trim};
pub use loader::{LoaderOptions, TileImage, TileLoader, TileState};
pub use readers::{TileError, TileReader, open_reader, user_agent};
pub use source::TileSource;
pub use tiepoint_core::geodesy::TileId;
pub use view::{MapCamera, scale_bar};
