//! Map tiles for tiepoint's basemap, without the UI: where tiles come from (an XYZ server,
//! a folder, an MBTiles file), the persistent cache, a loader that fetches and decodes on
//! worker threads with retries, and the map camera's f64 Web Mercator arithmetic.
//!
//! Tiles must not import a UI toolkit (egui, eframe, wgpu): it hands decoded RGBA images
//! ([`TileImage`]) to the app, which uploads and draws them. Tile arithmetic comes from
//! `tiepoint-core`'s geodesy.
//!
//! - [`source`]: where tiles come from.
//! - [`readers`]: reading one tile from a server, a folder or an MBTiles file.
//! - [`coverage`]: what a source covers, and which of its tiles a view asks for.
//! - [`elevation`]: elevation tiles (Terrarium, Terrain-RGB): the ground's height at a place.
//! - [`cache`]: the persistent disk cache and its trimming.
//! - [`loader`]: background fetching and decoding.
//! - [`view`]: the map camera (zoom, centre, scale bar).

#![warn(missing_docs)]

pub mod cache;
pub mod coverage;
pub mod elevation;
pub mod loader;
pub mod readers;
pub mod source;
pub mod view;

pub use cache::{DiskCache, TrimReport, trim};
pub use coverage::{Bounds, Coverage, TilePlan, plan, request_budget};
pub use elevation::{ElevationEncoding, ElevationSampler, ElevationSource};
pub use loader::{LoaderOptions, TileImage, TileLoader, TileState};
pub use readers::{TileError, TileReader, open_reader, user_agent};
pub use source::TileSource;
pub use tiepoint_core::geodesy::TileId;
pub use view::{MapCamera, scale_bar};
