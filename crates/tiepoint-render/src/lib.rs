//! The 3-D point view of tiepoint, without the UI: camera, colour maps, GPU rendering
//! (wgpu) and picking. The app connects it to egui through one
//! paint callback; tests and benchmarks render offscreen on a CPU adapter.
//!
//! Render draws with wgpu only: it must not import egui (or any other UI toolkit), so the
//! app owns windows and input and hands this crate a render pass. It draws the points
//! `tiepoint-pick` packs (and snaps) and does no fitting (no `tiepoint-core`). Coordinates are in the
//! LiDAR frame, metres, packed relative to a cloud origin as f32.
//!
//! - [`camera`]: the orbit camera (perspective or orthographic) and viewport.
//! - [`colour`]: colour maps (height, intensity, ring, RGB, …).
//! - [`gpu`]: the wgpu pipelines for points and lines.
//! - [`overlay`]: lines and labels drawn over the points (zone rings, pairs, residuals).
//! - [`offscreen`]: rendering to a texture without a window.
//! - [`pick`](mod@pick): the point under the cursor.

#![warn(missing_docs)]

pub mod camera;
pub mod colour;
pub mod gpu;
pub mod offscreen;
pub mod overlay;
pub mod pick;

pub use camera::{Camera, Projection, Viewport};
pub use colour::ColourMode;
pub use gpu::{
    GpuLines, GpuPoints, LineVertex, PointStyle, Renderer, RendererUnsupported, Targets,
};
pub use offscreen::{AdapterChoice, AdapterError, Offscreen};
pub use overlay::Overlay;
pub use pick::{Pick, pick};
