//! The calibration document: versioned JSON that the exporters, the CLI and other tools
//! read. Field names are part of the format (see docs/reference.md); numbers are written in their
//! shortest exact form and read back bit for bit.

use serde::{Deserialize, Serialize};

use crate::accuracy::{CheckStats, Rmse, Vertical, VerticalSource};
use crate::fit::Model;
use crate::geodesy::Geodetic;
use crate::pairs::{Role, Source};
use crate::pose::SensorPose;

/// The document's `format` value.
pub const FORMAT: &str = "tiepoint-calibration";
/// The newest document version this build reads and the one it writes.
pub const VERSION: u32 = 1;

/// A 4×4 matrix as JSON writes it: rows of columns.
pub type Matrix4Rows = [[f64; 4]; 4];

/// How the LiDAR coordinates of the pairs are oriented.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LidarFrame {
    /// Velodyne manual, VeloView, the dissertation: +y away from the cable, +x right, +z up.
    #[default]
    Velodyne,
    /// ROS REP 103: +x forward (azimuth 0), +y left, +z up.
    Ros,
    /// A point-cloud file's own axes, as read (PCD, LAS, PLY, CSV): no sensor convention is
    /// known. ROS exports take them as REP 103, which clouds recorded in ROS are.
    Cloud,
}

impl LidarFrame {
    /// The rotation taking ROS-frame coordinates of the sensor to this frame's coordinates.
    pub fn from_ros(&self) -> nalgebra::Matrix3<f64> {
        match self {
            // x_vel = −y_ros, y_vel = x_ros: +90° about z.
            LidarFrame::Velodyne => {
                nalgebra::Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
            }
            LidarFrame::Ros | LidarFrame::Cloud => nalgebra::Matrix3::identity(),
        }
    }
}

/// The calibration document, version [`VERSION`]: what `tiepoint` writes and the exporters read.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationDocument {
    /// Always "tiepoint-calibration".
    pub format: String,
    /// The document version; newer than [`VERSION`] is refused.
    pub version: u32,
    /// The program that wrote it, e.g. "tiepoint 0.1.0".
    pub generator: String,
    /// The sensor it calibrates, as the project names it ("NE"); absent when none was named
    /// (`tiepoint fit` on a pair table). A project's sensors each export their own document,
    /// so the name is what tells two of them apart once they are files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_name: Option<String>,
    /// The fitted model.
    pub model: Model,
    /// The convention of the LiDAR coordinates: `velodyne` (+y forward, the manual's and
    /// VeloView's) or `ros` (+x forward, REP 103). Older documents without it: velodyne.
    #[serde(default)]
    pub lidar_frame: LidarFrame,
    /// Origin of the local ENU frame `enu_from_lidar` maps into.
    pub origin: Geodetic,
    /// 4×4, row-major, column vectors: [X Y Z 1]ᵀ (EPSG:4978) = M·[x y z 1]ᵀ.
    pub ecef_from_lidar: Matrix4Rows,
    /// 4×4, row-major, column vectors: [E N U 1]ᵀ at `origin` = M·[x y z 1]ᵀ.
    pub enu_from_lidar: Matrix4Rows,
    /// The sensor's position (WGS 84) and attitude.
    pub sensor: SensorPose,
    /// The transform's scale (1 for rigid).
    pub scale: f64,
    /// Conditioning of the fit ([`crate::fit::Transform::condition_number`]); 1 is ideal.
    pub condition_number: f64,
    /// Whether σ-derived weights were used.
    pub weighted: bool,
    /// RMSE of the fit pairs, m.
    pub rmse_m: Rmse,
    /// Leave-one-out RMSE of the fit pairs, m; null when it could not be computed.
    pub loo_rmse_m: Option<Rmse>,
    /// Offsets of the check pairs, m; null without check pairs.
    pub check_m: Option<CheckStats>,
    /// Sentences about doubtful results, as the fit reported them.
    pub warnings: Vec<String>,
    /// Every pair, picked or not, with its residuals.
    pub pairs: Vec<PairRecord>,
    /// Set when the transform was refined against another sensor (tiepoint refine); the
    /// pairs' residuals are those of the pair fit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refinement: Option<Refinement>,
    /// Set when the document was re-expressed at another `origin` (a project's map origin,
    /// [`Self::at_origin`]): the origin of the frame it was fitted in, where the pairs'
    /// residuals and the fit's RMSE were computed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit_origin: Option<Geodetic>,
    /// Where the heights come from (written by every new document; absent in older ones).
    /// `"unknown"`: no height was given at all, and every height the document gives is off by
    /// the site's height.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vertical: Option<VerticalRecord>,
    /// The horizontal model's levelling: the roll and pitch found from the sensor's ground,
    /// applied before the yaw (absent when the sensor was taken as level).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub levelling: Option<crate::level::Level>,
}

/// The document's `vertical`: where its heights come from, and the vertical datum of any
/// height the user gave.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VerticalRecord {
    /// `pairs` (their ellipsoidal heights), `origin` (the origin's, as given), `ground` (the
    /// ground's height as given plus the sensor's height above it) or `unknown`.
    pub source: String,
    /// The ground's ellipsoidal (WGS 84) height used, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_ellipsoidal_m: Option<f64>,
    /// The ground's height above the geoid as given, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_orthometric_m: Option<f64>,
    /// The geoid model of `ground_orthometric_m` (`egm96`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geoid: Option<String>,
    /// The sensor's height above the ground, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_height_m: Option<f64>,
}

impl CalibrationDocument {
    /// Whether the document's heights rest on something: its `vertical` says so; a document
    /// of an older tiepoint (none) only when some pair has a height (a fit without any, and
    /// without an origin, put the site at h = 0 m).
    pub fn heights_known(&self) -> bool {
        match &self.vertical {
            Some(v) => !v.is_unknown(),
            None => self.pairs.iter().any(|p| p.h_m.is_some()),
        }
    }
}

impl VerticalRecord {
    /// The record of a fit's [`Vertical`].
    pub fn of(v: &Vertical) -> Self {
        Self {
            source: v.source.name().to_string(),
            ground_ellipsoidal_m: v.ground_ellipsoidal_m,
            ground_orthometric_m: v.ground_orthometric_m,
            geoid: v.geoid.map(|g| g.name().to_string()),
            sensor_height_m: v.sensor_height_m,
        }
    }

    /// True when the document's heights rest on nothing (`"unknown"`).
    pub fn is_unknown(&self) -> bool {
        self.source == VerticalSource::Unknown.name()
    }

    fn validate(&self) -> Result<(), (String, String)> {
        let bad = |field: &str, message: String| Err((format!("vertical.{field}"), message));
        if VerticalSource::parse(&self.source).is_none() {
            return bad(
                "source",
                format!(
                    "is `{}`; it must be pairs, origin, ground or unknown",
                    self.source
                ),
            );
        }
        for (field, v) in [
            ("ground_ellipsoidal_m", self.ground_ellipsoidal_m),
            ("ground_orthometric_m", self.ground_orthometric_m),
            ("sensor_height_m", self.sensor_height_m),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v.abs() < 20_000.0)
            {
                return bad(field, format!("is {v}; it must be a height in metres"));
            }
        }
        if let Some(g) = &self.geoid
            && let Err(message) = crate::geodesy::GeoidModel::parse(g)
        {
            return bad("geoid", message);
        }
        Ok(())
    }
}

/// How a calibration was refined against another sensor, and what it was before: the
/// document's `refinement`. ICP on the static background records `frames`, `voxel_m` and
/// the `icp` report; the key-point alignment records `matched_key_points` and its RMS
/// figures. Fields a method does not record are left out of the JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Refinement {
    /// The method, in words.
    pub method: String,
    /// The program that wrote the target's calibration.
    pub target_generator: String,
    /// The origin of the target's ENU frame, where the correction was computed.
    pub target_origin: Geodetic,
    /// Frames of each capture accumulated into the static background (ICP).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames: Option<usize>,
    /// Voxel size of the static background, m (ICP).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub voxel_m: Option<f64>,
    /// The ICP's correction and convergence (ICP).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub icp: Option<crate::icp::IcpReport>,
    /// Key points matched between the sensors (key-point alignment).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub matched_key_points: Option<usize>,
    /// RMS distance of the matched key points before the correction, m (key-point alignment).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms_before_m: Option<f64>,
    /// RMS distance of the matched key points after the correction, m (key-point alignment).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms_after_m: Option<f64>,
    /// The pair fit's `ecef_from_lidar`, before the correction.
    pub original_ecef_from_lidar: Matrix4Rows,
    /// The pair fit's sensor pose, before the correction.
    pub original_sensor: SensorPose,
}

/// One pair as the document records it, with the fit's residuals.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairRecord {
    /// The pair's id, unique in the document.
    pub id: String,
    /// Free text naming the feature.
    pub label: String,
    /// Disabled pairs are kept but not fitted or checked.
    pub enabled: bool,
    /// Fit or check pair.
    pub role: Role,
    /// Where the reference came from.
    pub source: Source,
    /// The LiDAR half, metres; null for a surveyed point not yet picked in the cloud.
    pub lidar_m: Option<[f64; 3]>,
    /// Reference latitude, WGS 84 degrees.
    pub lat_deg: f64,
    /// Reference longitude, WGS 84 degrees.
    pub lon_deg: f64,
    /// Reference ellipsoidal height, m; null for basemap clicks.
    pub h_m: Option<f64>,
    /// 1-σ horizontal uncertainty of the reference, m.
    pub sigma_h_m: Option<f64>,
    /// 1-σ vertical uncertainty of the reference, m.
    pub sigma_v_m: Option<f64>,
    /// Transformed LiDAR point minus reference, [dE, dN, dU] metres; dU null without height;
    /// null for an unpicked point.
    pub residual_enu_m: Option<[Option<f64>; 3]>,
    /// Residual of a fit without this pair, [dE, dN, dU] m; null when it could not be computed.
    pub loo_residual_enu_m: Option<[Option<f64>; 3]>,
    /// Flagged by the outlier rule.
    pub outlier: bool,
}

/// Why a calibration document could not be read.
#[derive(Debug, thiserror::Error)]
pub enum DocumentError {
    /// The text is not JSON of a calibration document.
    #[error("{origin}: not a calibration document: {source}")]
    Json {
        /// Where the text came from (a path, or a name the caller gave).
        origin: String,
        /// The JSON error, with its line and column.
        source: serde_json::Error,
    },
    /// `format` is not [`FORMAT`]: another kind of JSON.
    #[error("{origin}: `format` is \"{found}\", expected \"{FORMAT}\"")]
    WrongFormat {
        /// Where the text came from.
        origin: String,
        /// The `format` value found.
        found: String,
    },
    /// Written by a newer tiepoint than this one reads.
    #[error(
        "{origin}: calibration version {found} is newer than this tiepoint reads ({VERSION}); update tiepoint"
    )]
    NewerVersion {
        /// Where the text came from.
        origin: String,
        /// The document's version.
        found: u32,
    },
    /// A field is out of range, or the matrices, origin and pose disagree.
    #[error("{origin}: `{field}` {message}")]
    Invalid {
        /// Where the text came from.
        origin: String,
        /// The field's name.
        field: String,
        /// What is wrong with it, as a sentence fragment.
        message: String,
    },
    /// The file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// How far the document's two matrices, its origin and its sensor pose may disagree.
const CONSISTENCY_M: f64 = 1e-3;
/// The largest number a document's matrix may hold (m, or a unitless linear part).
const MAX_ELEMENT: f64 = 1e8;
/// How far (relative) `scale` may be from the scale of the document's matrices.
const SCALE_TOLERANCE: f64 = 1e-6;

pub(crate) fn rows(m: &nalgebra::Matrix4<f64>) -> Matrix4Rows {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

impl CalibrationDocument {
    /// The same document naming the sensor it calibrates.
    pub fn named(mut self, sensor: &str) -> Self {
        self.sensor_name = (!sensor.trim().is_empty()).then(|| sensor.to_string());
        self
    }

    /// Pretty-printed JSON, numbers in their shortest exact form.
    pub fn to_json(&self) -> String {
        // Serialising plain structs of finite numbers cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default() + "\n"
    }

    /// Reads and validates the document at `path`: the one reader every command and the
    /// app use.
    pub fn load(path: &std::path::Path) -> Result<Self, DocumentError> {
        let text = std::fs::read_to_string(path).map_err(|source| DocumentError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json(&text, &path.display().to_string())
    }

    /// Parses and validates a document ([`Self::validate`]); `origin` names the file in
    /// messages.
    pub fn from_json(text: &str, origin: &str) -> Result<Self, DocumentError> {
        let doc = Self::parse_unchecked(text, origin)?;
        doc.validate()
            .map_err(|(field, message)| DocumentError::Invalid {
                origin: origin.to_string(),
                field,
                message,
            })?;
        Ok(doc)
    }

    fn parse_unchecked(text: &str, origin: &str) -> Result<Self, DocumentError> {
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|source| DocumentError::Json {
                origin: origin.to_string(),
                source,
            })?;
        let found = value.get("format").and_then(|f| f.as_str()).unwrap_or("");
        if found != FORMAT {
            return Err(DocumentError::WrongFormat {
                origin: origin.to_string(),
                found: found.to_string(),
            });
        }
        if let Some(v) = value.get("version").and_then(|v| v.as_u64())
            && v > u64::from(VERSION)
        {
            return Err(DocumentError::NewerVersion {
                origin: origin.to_string(),
                found: v as u32,
            });
        }
        serde_json::from_value(value).map_err(|source| DocumentError::Json {
            origin: origin.to_string(),
            source,
        })
    }

    /// Checks that the document means one transform: finite numbers, proper 4×4 matrices,
    /// a linear part the model allows (a rotation for rigid; a rotation times a plausible
    /// scale for similarity and horizontal; an invertible, plausibly scaled matrix for
    /// affine), `enu_from_lidar` and `ecef_from_lidar` agreeing through `origin` to 1 mm,
    /// and the sensor pose agreeing with them. Returns the field at fault and a sentence.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let bad = |field: &str, message: String| Err((field.to_string(), message));
        if self.version == 0 || self.version > VERSION {
            return bad(
                "version",
                format!(
                    "is {}; this tiepoint reads calibration versions 1 to {VERSION}",
                    self.version
                ),
            );
        }
        check_place("origin", &self.origin)?;
        if let Some(v) = &self.vertical {
            v.validate()?;
        }
        let enu = self.enu_from_lidar_matrix();
        let ecef = self.ecef_from_lidar_matrix();
        for (field, m) in [("enu_from_lidar", &enu), ("ecef_from_lidar", &ecef)] {
            if !m.iter().all(|v| v.is_finite()) {
                return bad(field, "has a number that is not finite".into());
            }
            // ECEF coordinates are at most ~6.4e6 m and a linear part near 1: beyond 1e8
            // nothing is a calibration (and the checks below would overflow to infinity).
            if let Some(k) = m.iter().position(|v| v.abs() > MAX_ELEMENT) {
                let (r, c) = (k % 4, k / 4);
                return bad(
                    field,
                    format!(
                        "has {:e} at row {}, column {}: its numbers are too large to be a calibration (a LiDAR → Earth matrix holds rotations near 1 and metres up to the Earth's radius)",
                        m[(r, c)],
                        r + 1,
                        c + 1
                    ),
                );
            }
            let last = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
            if last != [0.0, 0.0, 0.0, 1.0] {
                return bad(
                    field,
                    format!(
                        "has last row {last:?}; a rigid-body or affine 4×4 matrix ends in 0 0 0 1"
                    ),
                );
            }
        }
        let linear: nalgebra::Matrix3<f64> = enu.fixed_view::<3, 3>(0, 0).into();
        let translation: nalgebra::Vector3<f64> = enu.fixed_view::<3, 1>(0, 3).into();
        if translation.norm() > 1e6 {
            return bad(
                "enu_from_lidar",
                format!(
                    "puts the sensor {:.0} km from the origin; a calibration's origin is at the site",
                    translation.norm() / 1e3
                ),
            );
        }
        let matrix_scale = match crate::fit::linear_part_scale(self.model, &linear) {
            Ok(s) => s,
            Err(message) => return bad("enu_from_lidar", message),
        };
        if let Some(scale) = crate::fit::implausible_scale(self.model, &linear) {
            return bad(
                "enu_from_lidar",
                format!(
                    "scales the LiDAR by {scale}: {}",
                    crate::fit::SCALE_RANGE_SENTENCE
                ),
            );
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return bad(
                "scale",
                format!("is {}; it must be a positive number", self.scale),
            );
        }
        // `scale` says what the matrices do: 1 for a rigid document, their one scale for
        // similarity and horizontal, the cube root of the determinant for affine.
        if (self.scale - matrix_scale).abs() > SCALE_TOLERANCE * matrix_scale {
            return bad(
                "scale",
                if self.model == Model::Rigid {
                    format!(
                        "is {:.6}, but the model is rigid: a rigid calibration's scale is 1; fix it or write the document again with tiepoint fit",
                        self.scale
                    )
                } else {
                    format!(
                        "is {:.6}, but `enu_from_lidar` scales the LiDAR by {matrix_scale:.6}: one of them was edited; fix it or write the document again with tiepoint fit",
                        self.scale
                    )
                },
            );
        }
        if !(self.condition_number.is_finite() && self.condition_number >= 0.0) {
            return bad(
                "condition_number",
                format!("is {}; it must be a number ≥ 0", self.condition_number),
            );
        }
        // The two matrices through the origin's frame: probe points over a 200 m box.
        let frame = crate::geodesy::LocalFrame::new(self.origin);
        let via_enu = frame.ecef_from_enu_matrix() * enu;
        let mut worst: f64 = 0.0;
        for x in [-100.0, 100.0] {
            for y in [-100.0, 100.0] {
                for z in [-20.0, 20.0] {
                    let p = nalgebra::Point3::new(x, y, z);
                    worst =
                        worst.max((via_enu.transform_point(&p) - ecef.transform_point(&p)).norm());
                }
            }
        }
        if !worst.is_finite() {
            return bad(
                "ecef_from_lidar",
                "cannot be compared with `enu_from_lidar`: its numbers are too large to be a calibration".into(),
            );
        }
        if worst > CONSISTENCY_M {
            return bad(
                "ecef_from_lidar",
                format!(
                    "disagrees with `enu_from_lidar` at `origin` by up to {worst:.3} m (more than 1 mm): one of them was edited; fix it or write the document again with tiepoint fit"
                ),
            );
        }
        check_place("sensor", &self.sensor.position())?;
        let pose = SensorPose::from_enu_from_lidar(&frame, &enu);
        let apart = (pose.position().to_ecef() - self.sensor.position().to_ecef()).norm();
        if apart.is_nan() || apart > CONSISTENCY_M {
            return bad(
                "sensor",
                format!(
                    "is {apart:.3} m from where `enu_from_lidar` puts the sensor: one of them was edited"
                ),
            );
        }
        let angle_off = |a: f64, b: f64| ((a - b + 180.0).rem_euclid(360.0) - 180.0).abs();
        for (name, ours, theirs) in [
            ("sensor.roll_deg", pose.roll_deg, self.sensor.roll_deg),
            ("sensor.pitch_deg", pose.pitch_deg, self.sensor.pitch_deg),
            ("sensor.yaw_deg", pose.yaw_deg, self.sensor.yaw_deg),
            (
                "sensor.heading_deg",
                pose.heading_deg,
                self.sensor.heading_deg,
            ),
        ] {
            let off = angle_off(ours, theirs);
            if off.is_nan() || off > 1e-6 {
                return bad(
                    name,
                    format!(
                        "is {theirs}°, but `enu_from_lidar` gives {ours}°: one of them was edited"
                    ),
                );
            }
        }
        // The pair records are the fit's provenance, not the transform: only numbers that
        // cannot be printed are refused (older versions wrote longitudes up to 360°).
        for (i, p) in self.pairs.iter().enumerate() {
            let lat_lon = [p.lat_deg, p.lon_deg];
            let mut numbers = p.lidar_m.iter().flatten().chain(&p.h_m).chain(&lat_lon);
            if !numbers.all(|v| v.is_finite()) {
                return Err((
                    format!("pairs[{i}] ({})", p.id),
                    "has a number that is not finite".into(),
                ));
            }
        }
        Ok(())
    }

    /// `ecef_from_lidar` as a matrix: LiDAR → ECEF (EPSG:4978), m.
    pub fn ecef_from_lidar_matrix(&self) -> nalgebra::Matrix4<f64> {
        nalgebra::Matrix4::from_fn(|r, c| self.ecef_from_lidar[r][c])
    }

    /// `enu_from_lidar` as a matrix: LiDAR → ENU at `origin`, m.
    pub fn enu_from_lidar_matrix(&self) -> nalgebra::Matrix4<f64> {
        nalgebra::Matrix4::from_fn(|r, c| self.enu_from_lidar[r][c])
    }

    /// The same calibration with a new `ecef_from_lidar` (e.g. after refinement): the ENU
    /// matrix, the sensor pose and the scale follow; pairs and quality figures are kept.
    pub fn with_ecef_from_lidar(&self, ecef_from_lidar: &nalgebra::Matrix4<f64>) -> Self {
        let frame = crate::geodesy::LocalFrame::new(self.origin);
        let enu = frame.enu_from_ecef_matrix() * ecef_from_lidar;
        let mut d = self.clone();
        d.ecef_from_lidar = rows(ecef_from_lidar);
        d.enu_from_lidar = rows(&enu);
        d.sensor = SensorPose::from_enu_from_lidar(&frame, &enu);
        d
    }

    /// The same calibration in the ENU frame at `origin` (several sensors sharing one `map`
    /// frame): `ecef_from_lidar` is kept bit for bit, `enu_from_lidar` becomes
    /// enu_from_ecef(`origin`) · `ecef_from_lidar` and the sensor pose follows. The pairs'
    /// residuals and the RMSE stay those of the fit; `fit_origin` records the frame they were
    /// computed in. Refuses an origin that is not a place on the Earth, or one farther than
    /// [`MAX_ORIGIN_DISTANCE_M`] from the sensor (a typing error, not a site).
    pub fn at_origin(&self, origin: Geodetic) -> Result<Self, String> {
        crate::geodesy::check_lat_lon_h(origin.lat_deg, origin.lon_deg, Some(origin.h_m))
            .map_err(|m| format!("the origin is wrong: {m}"))?;
        let apart = (origin.to_ecef() - self.sensor.position().to_ecef()).norm();
        // NaN (a non-finite sensor) is refused too.
        if apart.is_nan() || apart > MAX_ORIGIN_DISTANCE_M {
            return Err(format!(
                "the origin is {:.0} km from the sensor; a map origin is at the site (within {:.0} km)",
                apart / 1e3,
                MAX_ORIGIN_DISTANCE_M / 1e3
            ));
        }
        if origin == self.origin {
            return Ok(self.clone());
        }
        let fit_origin = self.fit_origin.unwrap_or(self.origin);
        let mut d = self.clone();
        d.origin = origin;
        let mut d = d.with_ecef_from_lidar(&self.ecef_from_lidar_matrix());
        // Back at the fit's own origin there is nothing to record.
        d.fit_origin = (fit_origin != origin).then_some(fit_origin);
        Ok(d)
    }
}

/// How far a map origin may be from a sensor ([`CalibrationDocument::at_origin`]): a city's
/// roadside sensors can share one frame; an origin beyond this is a typing error.
pub const MAX_ORIGIN_DISTANCE_M: f64 = 100e3;

/// A latitude, longitude and height that are a place on or near the Earth.
fn check_place(field: &str, g: &Geodetic) -> Result<(), (String, String)> {
    crate::geodesy::check_lat_lon_h(g.lat_deg, g.lon_deg, Some(g.h_m))
        .map_err(|message| (field.to_string(), format!("is wrong: {message}")))
}

/// JSON has no infinity: a degenerate-looking condition number is written as f64::MAX.
pub(crate) fn finite_or_max(v: f64) -> f64 {
    if v.is_finite() { v } else { f64::MAX }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The `refinement` objects earlier versions wrote (untyped JSON), one per method.
    fn written_before() -> [serde_json::Value; 2] {
        let origin = serde_json::json!({"lat_deg": 34.5, "lon_deg": -119.7, "h_m": 10.0});
        let sensor = serde_json::json!({
            "lat_deg": 34.5, "lon_deg": -119.7, "h_m": 15.0,
            "roll_deg": 0.1, "pitch_deg": -0.2, "yaw_deg": 30.0, "heading_deg": 60.0
        });
        let m = serde_json::json!([
            [1.0, 0.0, 0.0, 1.0],
            [0.0, 1.0, 0.0, 2.0],
            [0.0, 0.0, 1.0, 3.0],
            [0.0, 0.0, 0.0, 1.0]
        ]);
        [
            serde_json::json!({
                "method": "point-to-plane ICP (Huber kernel) on the static background of accumulated frames",
                "target_generator": "tiepoint 0.1.0",
                "target_origin": origin,
                "frames": 10,
                "voxel_m": 0.2,
                "icp": {
                    "rotation": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                    "translation_m": [0.1, -0.2, 0.0],
                    "rotation_deg": 0.3,
                    "rms_before_m": 0.25,
                    "rms_after_m": 0.04,
                    "inlier_fraction": 0.9,
                    "iterations": 12,
                    "converged": true
                },
                "original_ecef_from_lidar": m,
                "original_sensor": sensor,
            }),
            serde_json::json!({
                "method": "simplified ICP on key points (dissertation 3.5): nearest neighbours, one rigid fit",
                "target_generator": "tiepoint 0.1.0",
                "target_origin": origin,
                "matched_key_points": 6,
                "rms_before_m": 0.3,
                "rms_after_m": 0.05,
                "original_ecef_from_lidar": m,
                "original_sensor": sensor,
            }),
        ]
    }

    #[test]
    fn refinements_written_before_read_back_and_write_the_same_fields() {
        for old in written_before() {
            let r: Refinement = serde_json::from_value(old.clone()).unwrap();
            assert_eq!(r.original_ecef_from_lidar[1][3], 2.0);
            assert_eq!(serde_json::to_value(&r).unwrap(), old);
        }
    }
}
