//! What a click on a LiDAR cloud means, without a GPU: the points as the 3-D view holds them,
//! with a spatial index; snapping a picked point to the feature the operator meant (a pole's
//! axis, a post, a building or kerb corner), each result with its one-sigma; and reference
//! pairs found from a few clicked ones. The window, the CLI (`tiepoint autopair`) and Python
//! use it alike; `tiepoint-render` draws these points and picks the one under the cursor.
//!
//! - [`points`]: clouds packed relative to an origin as f32, with attributes in one word.
//! - [`spatial`]: the grid index over packed points.
//! - [`snap`](mod@snap): snapping by feature kind (`snap/pole.rs`, `corner.rs`, `kerb.rs`,
//!   `ground.rs`, and the circle and line fits they share in `fits.rs`).
//! - [`autopair`](mod@autopair): pairs found for a calibration from the surveyed features.

#![warn(missing_docs)]

pub mod autopair;
pub mod points;
pub mod snap;
pub mod spatial;

pub use points::{Layer, PackedPoints};
pub use snap::{CornerHeight, SnapError, SnapMode, Snapped, snap};
