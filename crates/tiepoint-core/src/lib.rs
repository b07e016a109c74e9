//! The headless core of tiepoint: everything numeric, nothing graphical.
//!
//! - [`geodesy`]: WGS 84 geodetic ⇄ ECEF ⇄ local ENU ⇄ Web Mercator, distances.
//! - [`pairs`]: reference pairs (a LiDAR point and the same feature on the Earth) and their CSV.
//! - [`fit`]: the LiDAR → ENU transform models (rigid, similarity, affine, horizontal).
//! - [`calibrate`]: a fit with residuals, leave-one-out, outliers and the sensor pose.
//! - [`calibration`]: the calibration document (versioned JSON) other tools read.
//! - [`export`]: the document for PDAL, CloudCompare, ROS 2, URDF, Autoware, GIS, V2X.
//! - [`mapping`]: LiDAR points to WGS 84, ENU or UTM.

pub mod calibrate;
pub mod calibration;
pub mod export;
pub mod fit;
pub mod geodesy;
pub mod icp;
pub mod io;
pub mod mapping;
pub mod pairs;
pub mod pose;
pub mod quality;
pub mod report;
