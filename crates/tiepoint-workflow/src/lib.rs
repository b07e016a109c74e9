//! tiepoint's workflow without a window: everything the CLI and the app both do, in one
//! place. The project document and its undo history, the [`session::Session`] that keeps
//! every sensor's fit up to date on a worker, the pairing between a cloud pick and a map
//! click, background [`jobs`], ICP refinement, clock offsets from motion, mapping frames to
//! files and writing exports.
//!
//! Layering: this crate sits on `tiepoint-core`, `tiepoint-cloud` and `tiepoint-tiles` (for
//! the basemap source a project saves). It must not import egui, eframe, wgpu or the
//! renderer: the app's panels read a `Session` and send it commands; tests drive it directly.

#![warn(missing_docs)]

pub mod align;
pub mod clock_offset;
pub mod elevation;
pub mod exports;
pub mod fitting;
pub mod geoparquet;
pub mod jobs;
pub mod levelling;
pub mod map_files;
pub mod pairing;
pub mod project;
pub mod refine;
pub mod session;
pub mod table_fit;

/// Written into every calibration, report and export as the program that made it.
pub const GENERATOR: &str = concat!("tiepoint ", env!("CARGO_PKG_VERSION"));
