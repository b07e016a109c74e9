//! The headless core of tiepoint: everything numeric, nothing graphical.
//!
//! Core turns reference pairs into a calibration (LiDAR → ENU → WGS 84), judges it and writes
//! it out. It is the bottom of the workspace and must stay importable by every other crate,
//! so it must not import:
//! - point-cloud I/O (captures, PCD/LAS/PLY): that is `tiepoint-cloud`; core sees points only
//!   as coordinates,
//! - a GUI or GPU toolkit (egui, wgpu),
//! - networking (tiles, live sensors): core does no network I/O.
//!
//! The file I/O it does own is for its own documents: pairs CSV, calibration JSON, exports,
//! reports, written atomically through [`io`].
//!
//! - [`geodesy`]: WGS 84 geodetic ⇄ ECEF ⇄ local ENU ⇄ Web Mercator, distances.
//! - [`pairs`]: reference pairs (a LiDAR point and the same feature on the Earth) and their CSV.
//! - [`fit`]: the LiDAR → ENU transform models (rigid, similarity, affine, horizontal).
//! - [`calibrate`]: a fit with residuals, leave-one-out, outliers and the sensor pose.
//! - [`calibration`]: the calibration document (versioned JSON) other tools read.
//! - [`export`]: the document for PDAL, CloudCompare, ROS 2, URDF, Autoware, GIS, V2X.
//! - [`mapping`]: LiDAR points to WGS 84, ENU or UTM.
//! - [`icp`]: point-to-plane ICP between two sensors' clouds.
//! - [`level`]: the sensor's roll and pitch from the ground it sees.
//! - [`pose`]: the sensor's position and attitude read off a fit.
//! - [`quality`]: check-point statistics, the sensitivity study and the zones around the
//!   sensor ([`quality::NEAR_ZONE_M`], [`quality::FAR_ZONE_M`]).
//! - [`report`]: the calibration report (HTML and JSON).
//! - [`io`]: atomic file writing.
//! - [`errors`]: an error and its causes as one sentence.

#![warn(missing_docs)]

pub mod accuracy;
pub mod calibrate;
pub mod calibration;
pub mod dirs;
pub mod errors;
pub mod export;
pub mod fit;
pub mod geodesy;
pub mod icp;
pub mod io;
pub mod level;
pub mod mapping;
pub mod pairs;
pub mod pose;
pub mod quality;
pub mod report;
