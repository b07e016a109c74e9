//! The 3-D point view of tiepoint, without the UI: camera, colour maps, point packing,
//! GPU rendering (wgpu), picking and snapping. The app connects it to egui through one
//! paint callback; tests and benchmarks render offscreen on a CPU adapter.

pub mod camera;
pub mod colour;
pub mod gpu;
pub mod offscreen;
pub mod overlay;
pub mod pick;
pub mod points;
pub mod snap;
pub mod spatial;

pub use camera::{Camera, Projection, Viewport};
pub use colour::ColourMode;
pub use gpu::{GpuLines, GpuPoints, LineVertex, PointStyle, Renderer, Targets};
pub use offscreen::{AdapterChoice, AdapterError, Offscreen};
pub use overlay::Overlay;
pub use pick::{Pick, pick};
pub use points::{Layer, PackedPoints};
pub use snap::{SnapError, SnapMode, Snapped, snap};
