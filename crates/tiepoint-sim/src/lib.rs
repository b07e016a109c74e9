//! The simulated sample site: a signalised intersection modelled on the dissertation's case
//! study (N McCarran Blvd & Evans Ave, Reno NV), captured by two VLP-32C sensors through the
//! real packet format, an orthophoto as XYZ tiles, a GNSS survey and the ground truth.
//!
//! Everything is deterministic for a seed: the same options write the same bytes.
//!
//! Sim builds the sample site only from the formats and types of `tiepoint-core` (geodesy,
//! pairs, calibrations) and `tiepoint-cloud` (Velodyne packets, pcap): what it writes is read
//! back by the same code as real data. It must not import the app, the workflow crate, a UI
//! or the renderer.

#![warn(missing_docs)]

mod lidar;
mod ortho;
mod rng;
pub mod scene;
mod site;

pub use lidar::{Sensor, gprmc};
pub use site::{SimError, SimulateOptions, Summary, Truth, simulate, site_frame};
