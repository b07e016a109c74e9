//! Calibration exports for the tools that consume them: PDAL, CloudCompare, ROS 2, URDF,
//! Autoware, GeoJSON, KML, a V2X sensor configuration, and the pairs back as CSV.
//!
//! Every exporter takes the calibration document and returns files (name suffix, text); they
//! never refit. Angles follow the conventions of docs/reference.md; frames say where they are.

use std::fmt::Write as _;

use nalgebra::{Matrix3, Matrix4, Vector3};
use serde_json::json;

use crate::calibration::{CalibrationDocument, LidarFrame};
use crate::geodesy::{Geodetic, LocalFrame};
use crate::pose::{nearest_rotation, quaternion_from_rotation, roll_pitch_yaw};

/// A format [`export`] writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExportFormat {
    /// The calibration document itself (JSON).
    Json,
    /// A PDAL pipeline: LiDAR → ECEF → WGS 84 geographic, to LAS.
    Pdal,
    /// CloudCompare `-APPLY_TRANS` matrix, LiDAR → ECEF (float32 there: 0.2–0.8 m off).
    CloudCompare,
    /// CloudCompare `-APPLY_TRANS` matrix, LiDAR → ENU at the origin: the one to use.
    CloudCompareEnu,
    /// A ROS 2 launch file publishing the sensor's static transforms.
    Ros2,
    /// A plain URDF (no xacro) with the sensor's joint.
    Urdf,
    /// Autoware's sensor and map-projector YAMLs.
    Autoware,
    /// GeoJSON of the sensor position and the pairs.
    GeoJson,
    /// KML of the sensor position and the pairs.
    Kml,
    /// A V2X sensor configuration (JSON).
    V2x,
    /// The pairs back as CSV, readable by [`crate::pairs::read_pairs_csv`].
    PairsCsv,
}

impl ExportFormat {
    /// Every format, in the order the UI and the CLI list them.
    pub const ALL: [ExportFormat; 11] = [
        Self::Json,
        Self::Pdal,
        Self::CloudCompare,
        Self::CloudCompareEnu,
        Self::Ros2,
        Self::Urdf,
        Self::Autoware,
        Self::GeoJson,
        Self::Kml,
        Self::V2x,
        Self::PairsCsv,
    ];

    /// The format's name on the command line (`--format`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Json => "json",
            Self::Pdal => "pdal",
            Self::CloudCompare => "cloudcompare",
            Self::CloudCompareEnu => "cloudcompare-enu",
            Self::Ros2 => "ros2",
            Self::Urdf => "urdf",
            Self::Autoware => "autoware",
            Self::GeoJson => "geojson",
            Self::Kml => "kml",
            Self::V2x => "v2x",
            Self::PairsCsv => "pairs-csv",
        }
    }

    /// A format by its [`Self::name`], ignoring case; `None` for an unknown name.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|f| f.name().eq_ignore_ascii_case(s.trim()))
    }

    /// The usual file name extension.
    pub fn extension(&self) -> &'static str {
        match self {
            Self::Json | Self::Pdal | Self::V2x => "json",
            Self::CloudCompare | Self::CloudCompareEnu => "txt",
            Self::Ros2 => "launch.py",
            // Plain URDF: no xacro macros or properties are used, so no `.xacro`.
            Self::Urdf => "urdf",
            Self::Autoware => "yaml",
            Self::GeoJson => "geojson",
            Self::Kml => "kml",
            Self::PairsCsv => "csv",
        }
    }
}

/// One exported file: `name` is empty for the main file, else the file's name in the
/// export's folder (Autoware's YAMLs, one file per sensor).
#[derive(Clone, Debug, PartialEq)]
pub struct ExportFile {
    /// Empty for the main file, else the file's name in the export's folder.
    pub name: String,
    /// The file's contents.
    pub text: String,
}

/// A pose of the sensor in a parent frame, in the forms the exporters write.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FramePose {
    /// The sensor origin in the parent frame, m.
    pub translation: Vector3<f64>,
    /// LiDAR axes → parent axes (a proper rotation, scale removed).
    pub rotation: Matrix3<f64>,
}

impl FramePose {
    /// Unit quaternion [x, y, z, w] of `rotation`, w ≥ 0.
    pub fn quaternion(&self) -> [f64; 4] {
        quaternion_from_rotation(&self.rotation)
    }

    /// (roll, pitch, yaw) in radians, R = Rz(yaw)·Ry(pitch)·Rx(roll) — URDF's and ROS's rpy.
    pub fn rpy(&self) -> (f64, f64, f64) {
        roll_pitch_yaw(&self.rotation)
    }
}

fn matrix(rows: &[[f64; 4]; 4]) -> Matrix4<f64> {
    Matrix4::from_fn(|r, c| rows[r][c])
}

/// The sensor in ROS conventions (child frame `+x` forward) in the local ENU `map` frame and
/// in ECEF (`earth`, REP 105), and the `earth → map` transform. For similarity and affine fits
/// the rotation is the nearest one (ROS transforms have no scale).
pub fn ros_poses(doc: &CalibrationDocument) -> (FramePose, FramePose, FramePose) {
    let to_ros_child = doc.lidar_frame.from_ros();
    let pose = |m: &Matrix4<f64>| FramePose {
        translation: m.fixed_view::<3, 1>(0, 3).into(),
        rotation: nearest_rotation(&m.fixed_view::<3, 3>(0, 0).into()) * to_ros_child,
    };
    let map = pose(&matrix(&doc.enu_from_lidar));
    let earth = pose(&matrix(&doc.ecef_from_lidar));
    let frame = LocalFrame::new(doc.origin);
    let earth_from_map = FramePose {
        translation: frame.origin_in_ecef(),
        rotation: frame.enu_from_ecef_rotation().transpose(),
    };
    (map, earth, earth_from_map)
}

/// 17 significant digits: every f64 written round-trips.
fn f(v: f64) -> String {
    format!("{v:?}")
}

/// The files of `format` for a calibration document: the main file first. Autoware's
/// sensors hang under `map` ([`export_sensors`] chooses).
pub fn export(doc: &CalibrationDocument, format: ExportFormat) -> Vec<ExportFile> {
    let one = [Sensor { name: "", doc }];
    match format {
        ExportFormat::Ros2 => main(ros2(&one)),
        ExportFormat::Urdf => main(urdf(&one)),
        ExportFormat::Autoware => autoware(&one, AutowareParent::Map),
        ExportFormat::V2x => main(v2x(&one)),
        f => main(single(doc, f)),
    }
}

fn main(text: String) -> Vec<ExportFile> {
    vec![ExportFile {
        name: String::new(),
        text,
    }]
}

/// The formats that describe one sensor only.
fn single(doc: &CalibrationDocument, format: ExportFormat) -> String {
    match format {
        ExportFormat::Json => doc.to_json(),
        ExportFormat::Pdal => pdal(doc),
        ExportFormat::CloudCompare => cloudcompare(doc, false),
        ExportFormat::CloudCompareEnu => cloudcompare(doc, true),
        ExportFormat::GeoJson => geojson(doc),
        ExportFormat::Kml => kml(doc),
        ExportFormat::PairsCsv => pairs_csv(doc),
        ExportFormat::Ros2 => ros2(&[Sensor { name: "", doc }]),
        ExportFormat::Urdf => urdf(&[Sensor { name: "", doc }]),
        ExportFormat::V2x => v2x(&[Sensor { name: "", doc }]),
        // Several files: not reached (export and export_sensors handle it).
        ExportFormat::Autoware => String::new(),
    }
}

/// One sensor of a site-wide export: its name (its frame names are made from it, "NE" →
/// `velodyne_ne`) and its calibration. An empty name is the one sensor of a single export
/// (frame `velodyne`).
#[derive(Clone, Copy, Debug)]
pub struct Sensor<'a> {
    /// The sensor's name in the project ("NE").
    pub name: &'a str,
    /// Its calibration, at the shared origin.
    pub doc: &'a CalibrationDocument,
}

/// The frame the Autoware description hangs the LiDARs under.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum AutowareParent {
    /// `sensor_kit_base_link`, as a standard sensor kit description loads them (placed at
    /// the map origin with ENU axes; `base_link` → `sensor_kit_base_link` is the identity).
    #[default]
    SensorKitBaseLink,
    /// `map` directly: for a launch of one's own (a standard sensor kit will not load it).
    Map,
}

impl AutowareParent {
    /// Both, in the order the UI lists them.
    pub const ALL: [AutowareParent; 2] = [Self::SensorKitBaseLink, Self::Map];

    /// The frame's name (and `--parent-frame`'s value).
    pub fn name(&self) -> &'static str {
        match self {
            Self::SensorKitBaseLink => "sensor_kit_base_link",
            Self::Map => "map",
        }
    }

    /// A parent by its [`Self::name`]; `None` for another.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == s.trim())
    }
}

/// Why [`export_sensors`] wrote nothing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExportSensorsError {
    /// No sensor had a calibration.
    #[error("no sensor has a calibration to export")]
    Empty,
    /// The documents are in different ENU frames: their `map` frames would not agree.
    #[error(
        "the sensors' calibrations have different origins ({first} and {other}): re-express them at one map origin first"
    )]
    Origins {
        /// The first sensor's name.
        first: String,
        /// The sensor whose origin differs.
        other: String,
    },
}

/// The files of `format` for several sensors sharing one `map` frame (their documents must
/// have the same origin: [`CalibrationDocument::at_origin`]). ROS 2, URDF, Autoware and
/// V2X describe them all in one file (Autoware: one folder, under `parent`); the other
/// formats give a file per sensor, named after it.
pub fn export_sensors(
    sensors: &[Sensor<'_>],
    format: ExportFormat,
    parent: AutowareParent,
) -> Result<Vec<ExportFile>, ExportSensorsError> {
    let first = sensors.first().ok_or(ExportSensorsError::Empty)?;
    if let Some(other) = sensors.iter().find(|s| s.doc.origin != first.doc.origin) {
        return Err(ExportSensorsError::Origins {
            first: first.name.to_string(),
            other: other.name.to_string(),
        });
    }
    Ok(match format {
        ExportFormat::Ros2 => main(ros2(sensors)),
        ExportFormat::Urdf => main(urdf(sensors)),
        ExportFormat::Autoware => autoware(sensors, parent),
        ExportFormat::V2x => main(v2x(sensors)),
        f => {
            let names = frame_names(sensors);
            let what = match f {
                ExportFormat::Json => "calibration".to_string(),
                f => f.name().replace('-', "_"),
            };
            sensors
                .iter()
                .zip(&names)
                .map(|(s, n)| ExportFile {
                    name: format!("{n}_{what}.{}", f.extension()),
                    text: single(s.doc, f),
                })
                .collect()
        }
    })
}

/// Each sensor's name as a ROS frame-name part: lowercase letters, digits and `_`, unique
/// ("NE" → `ne`, "SW 2" → `sw_2`, a second "NE" → `ne_2`); empty for the one sensor of a
/// single export.
fn frame_names(sensors: &[Sensor<'_>]) -> Vec<String> {
    let mut out: Vec<String> = Vec::with_capacity(sensors.len());
    for (i, s) in sensors.iter().enumerate() {
        if s.name.is_empty() && sensors.len() == 1 {
            out.push(String::new());
            continue;
        }
        let mut n = name_part(s.name);
        if n.is_empty() {
            n = format!("sensor{}", i + 1);
        }
        let base = n.clone();
        let mut k = 2;
        while out.contains(&n) {
            n = format!("{base}_{k}");
            k += 1;
        }
        out.push(n);
    }
    out
}

/// A sensor's name as a frame- or file-name part: lowercase ASCII letters, digits and `_`,
/// at most 64 characters ("NE" → `ne`, "SW 2" → `sw_2`); empty when nothing is left.
pub fn name_part(name: &str) -> String {
    let n: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .take(64)
        .collect();
    n.trim_matches('_').to_string()
}

/// The sensor's ROS frame: `velodyne` alone, `velodyne_<name>` among several.
fn lidar_frame_name(name: &str) -> String {
    if name.is_empty() {
        "velodyne".into()
    } else {
        format!("velodyne_{name}")
    }
}

/// A PDAL pipeline: LiDAR → ECEF (`filters.transformation`, 16 numbers row-major, column
/// vectors, as PDAL documents it) → WGS 84 geographic 3-D (`filters.reprojection` EPSG:4978 →
/// EPSG:4979) → LAS with 1e-7° and 1 mm scales. Replace INPUT and OUTPUT.
fn pdal(doc: &CalibrationDocument) -> String {
    let m: Vec<String> = doc
        .ecef_from_lidar
        .iter()
        .flatten()
        .map(|v| f(*v))
        .collect();
    let pipeline = json!({
        "pipeline": [
            {"type": "readers.las", "filename": "INPUT.las", "tag": "lidar_frame"},
            {"type": "filters.transformation", "matrix": m.join(" ")},
            {"type": "filters.reprojection", "in_srs": "EPSG:4978", "out_srs": "EPSG:4979"},
            {
                "type": "writers.las",
                "filename": "OUTPUT.las",
                "a_srs": "EPSG:4979",
                "minor_version": 4,
                "dataformat_id": 6,
                "scale_x": 1e-7, "scale_y": 1e-7, "scale_z": 0.001,
                "offset_x": "auto", "offset_y": "auto", "offset_z": "auto"
            }
        ],
        "tiepoint": {
            "generator": doc.generator,
            "model": doc.model.as_str(),
            "note": "LiDAR metres -> EPSG:4978 (ECEF) -> EPSG:4979 (lon, lat, ellipsoidal height). Replace INPUT.las and OUTPUT.las; any PDAL reader works in place of readers.las."
        }
    });
    serde_json::to_string_pretty(&pipeline).unwrap_or_default() + "\n"
}

/// CloudCompare's `-APPLY_TRANS` matrix file: 4 rows of 4 numbers. CloudCompare keeps points
/// and the matrix in float32, so an ECEF matrix (translation ~6e6 m) lands points 0.2–0.8 m
/// off: the ENU variant (exact to ~1e-5 m) is the one to use; its origin is in the header.
fn cloudcompare(doc: &CalibrationDocument, enu: bool) -> String {
    let (m, what) = if enu {
        (
            &doc.enu_from_lidar,
            format!(
                "LiDAR -> local ENU at lat {} deg, lon {} deg, h {} m (WGS 84 ellipsoidal)",
                f(doc.origin.lat_deg),
                f(doc.origin.lon_deg),
                f(doc.origin.h_m)
            ),
        )
    } else {
        (&doc.ecef_from_lidar, "LiDAR -> ECEF (EPSG:4978). CloudCompare applies it in float32: expect 0.2-0.8 m errors; prefer the ENU export".to_string())
    };
    // CloudCompare's matrix reader takes plain rows of numbers; the comment goes in a
    // separate first line that it skips only with '//' — write it as a sidecar-style note.
    let mut out = String::new();
    for row in m {
        let _ = writeln!(
            out,
            "{} {} {} {}",
            f(row[0]),
            f(row[1]),
            f(row[2]),
            f(row[3])
        );
    }
    let _ = writeln!(out, "// tiepoint {}: {what}", doc.model.as_str());
    out
}

fn ros2(sensors: &[Sensor<'_>]) -> String {
    let Some(first) = sensors.first() else {
        return String::new();
    };
    let doc = first.doc;
    let (_, _, earth_from_map) = ros_poses(doc);
    let args = |p: &FramePose, parent: &str, child: &str| {
        let q = p.quaternion();
        format!(
            "'--x', '{}', '--y', '{}', '--z', '{}', '--qx', '{}', '--qy', '{}', '--qz', '{}', '--qw', '{}', '--frame-id', '{parent}', '--child-frame-id', '{child}'",
            f(p.translation.x),
            f(p.translation.y),
            f(p.translation.z),
            f(q[0]),
            f(q[1]),
            f(q[2]),
            f(q[3])
        )
    };
    let shell = |p: &FramePose, parent: &str, child: &str| {
        args(p, parent, child).replace('\'', "").replace(", ", " ")
    };
    let names = frame_names(sensors);
    let mut commands = format!(
        "#   ros2 run tf2_ros static_transform_publisher {}\n",
        shell(&earth_from_map, "earth", "map")
    );
    let mut nodes = format!(
        "        Node(package='tf2_ros', executable='static_transform_publisher', name='earth_to_map',\n             arguments=[{}]),\n",
        args(&earth_from_map, "earth", "map")
    );
    let mut what = Vec::new();
    for (s, n) in sensors.iter().zip(&names) {
        let (map, _, _) = ros_poses(s.doc);
        let child = lidar_frame_name(n);
        let _ = writeln!(
            commands,
            "#   ros2 run tf2_ros static_transform_publisher {}",
            shell(&map, "map", &child)
        );
        let _ = writeln!(
            nodes,
            "        Node(package='tf2_ros', executable='static_transform_publisher', name='map_to_{child}',\n             arguments=[{}]),",
            args(&map, "map", &child)
        );
        what.push(if s.name.is_empty() {
            format!("{} fit", s.doc.model.as_str())
        } else {
            // A name is free text: on one line, so the comment stays a comment.
            format!(
                "{child} = {} ({} fit)",
                s.name.replace(['\n', '\r'], " "),
                s.doc.model.as_str()
            )
        });
    }
    let o = &doc.origin;
    let title = if sensors.len() == 1 && first.name.is_empty() {
        format!("a roadside LiDAR ({})", what.join(""))
    } else {
        format!("{} roadside LiDARs: {}", sensors.len(), what.join(", "))
    };
    format!(
        r#"# {gen}: static transforms for {title}.
# Frames (REP 105): earth = ECEF (EPSG:4978); map = local ENU (x East, y North, z Up) at
# lat {lat} deg, lon {lon} deg, h {h} m (WGS 84 ellipsoidal); velodyne* = the sensors, ROS
# convention (REP 103: x forward = azimuth 0, y left, z up).
#
# From a shell (ROS 2 Humble or later):
{commands}from launch import LaunchDescription
from launch_ros.actions import Node


def generate_launch_description():
    return LaunchDescription([
{nodes}    ])
"#,
        gen = doc.generator,
        lat = f(o.lat_deg),
        lon = f(o.lon_deg),
        h = f(o.h_m),
    )
}

/// Plain URDF (no xacro: loads with `robot_state_publisher` or `check_urdf` as it is).
fn urdf(sensors: &[Sensor<'_>]) -> String {
    let Some(first) = sensors.first() else {
        return String::new();
    };
    let doc = first.doc;
    let o = &doc.origin;
    let names = frame_names(sensors);
    let mut body = String::new();
    for (s, n) in sensors.iter().zip(&names) {
        let (map, _, _) = ros_poses(s.doc);
        let (r, p, y) = map.rpy();
        let child = lidar_frame_name(n);
        let _ = write!(
            body,
            r#"  <link name="{child}"/>
  <joint name="map_to_{child}" type="fixed">
    <parent link="map"/>
    <child link="{child}"/>
    <origin xyz="{x} {yy} {z}" rpy="{r} {p} {y}"/>
  </joint>
"#,
            x = f(map.translation.x),
            yy = f(map.translation.y),
            z = f(map.translation.z),
            r = f(r),
            p = f(p),
            y = f(y),
        );
    }
    let robot = if sensors.len() == 1 && first.name.is_empty() {
        "roadside_lidar"
    } else {
        "roadside_lidars"
    };
    format!(
        r#"<?xml version="1.0"?>
<!-- {gen}: roadside LiDARs in the local ENU "map" frame at lat {lat} deg,
     lon {lon} deg, h {h} m (WGS 84 ellipsoidal). The sensor links use the ROS convention
     (x forward). rpy: fixed-axis roll (x), pitch (y), yaw (z), radians. -->
<robot name="{robot}">
  <link name="map"/>
{body}</robot>
"#,
        gen = xml_escape(&doc.generator),
        lat = f(o.lat_deg),
        lon = f(o.lon_deg),
        h = f(o.h_m),
    )
}

/// Autoware's layout: `sensor_kit_calibration.yaml` maps the parent frame to its sensors
/// (`<parent>: {<sensor>_base_link: {x, y, z, roll, pitch, yaw}}`), `sensors_calibration.yaml`
/// maps `base_link` to `sensor_kit_base_link` the same way, and `map_projector_info.yaml`
/// gives the map origin.
fn autoware(sensors: &[Sensor<'_>], parent: AutowareParent) -> Vec<ExportFile> {
    let Some(first) = sensors.first() else {
        return Vec::new();
    };
    let doc = first.doc;
    let o = &doc.origin;
    let names = frame_names(sensors);
    let pose = |x: f64, y: f64, z: f64, r: f64, p: f64, yaw: f64| {
        format!(
            "    x: {}\n    y: {}\n    z: {}\n    roll: {}\n    pitch: {}\n    yaw: {}\n",
            f(x),
            f(y),
            f(z),
            f(r),
            f(p),
            f(yaw)
        )
    };
    let where_ = match parent {
        AutowareParent::Map => "the map frame",
        AutowareParent::SensorKitBaseLink => {
            "sensor_kit_base_link, which sits at the map origin\n# with the map's axes (sensors_calibration.yaml)"
        }
    };
    let mut kit = format!(
        "# {gen}: roadside LiDAR poses in {where_}:\n\
         # x East, y North, z Up, metres; roll about x, pitch about y, yaw about z (fixed\n\
         # axes), radians. The map origin is in map_projector_info.yaml. Sensor frames: ROS\n\
         # convention (x forward).\n{}:\n",
        parent.name(),
        gen = doc.generator,
    );
    for (s, n) in sensors.iter().zip(&names) {
        let (map, _, _) = ros_poses(s.doc);
        let (r, p, y) = map.rpy();
        // The sensor's own name where the frame name had to change it ("NE" → ne).
        if !s.name.is_empty() && s.name != n {
            let _ = writeln!(kit, "  # {}", s.name.replace(['\n', '\r'], " "));
        }
        let _ = write!(
            kit,
            "  {}_base_link:\n{}",
            lidar_frame_name(n),
            pose(
                map.translation.x,
                map.translation.y,
                map.translation.z,
                r,
                p,
                y
            )
        );
    }
    let projector = format!(
        "# {gen}: the LocalCartesian (ENU) origin of the map frame, WGS 84, ellipsoidal height.\n\
         projector_type: LocalCartesian\nvertical_datum: WGS84\nmap_origin:\n  latitude: {lat}\n  longitude: {lon}\n  altitude: {h}\n",
        gen = doc.generator,
        lat = f(o.lat_deg),
        lon = f(o.lon_deg),
        h = f(o.h_m),
    );
    let mut files = vec![ExportFile {
        name: "sensor_kit_calibration.yaml".into(),
        text: kit,
    }];
    if parent == AutowareParent::SensorKitBaseLink {
        files.push(ExportFile {
            name: "sensors_calibration.yaml".into(),
            text: format!(
                "# {gen}: a roadside unit does not move, so its base_link is the map origin\n\
                 # (publish map -> base_link as the identity: ros2 run tf2_ros\n\
                 # static_transform_publisher --frame-id map --child-frame-id base_link), and\n\
                 # sensor_kit_base_link coincides with it.\nbase_link:\n  sensor_kit_base_link:\n{}",
                pose(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                gen = doc.generator,
            ),
        });
    }
    files.push(ExportFile {
        name: "map_projector_info.yaml".into(),
        text: projector,
    });
    files
}

/// Where a pair's LiDAR point lands on the Earth.
fn mapped(doc: &CalibrationDocument, lidar: &[f64; 3]) -> Geodetic {
    let m = matrix(&doc.ecef_from_lidar);
    Geodetic::from_ecef(&m.transform_point(&Vector3::from(*lidar).into()).coords)
}

/// A point 10 m from the sensor along its heading (the compass bearing of its +y / forward).
fn heading_tip(doc: &CalibrationDocument) -> Geodetic {
    let s = &doc.sensor;
    let frame = LocalFrame::new(s.position());
    let b = s.heading_deg.to_radians();
    frame.reverse(&Vector3::new(10.0 * b.sin(), 10.0 * b.cos(), 0.0))
}

fn lonlat(g: &Geodetic, with_h: bool) -> serde_json::Value {
    let r = |v: f64, d: i32| (v * 10f64.powi(d)).round() / 10f64.powi(d);
    if with_h {
        json!([r(g.lon_deg, 9), r(g.lat_deg, 9), r(g.h_m, 4)])
    } else {
        json!([r(g.lon_deg, 9), r(g.lat_deg, 9)])
    }
}

/// RFC 7946: [longitude, latitude, ellipsoidal height] (WGS 84), the sensor, its heading, the
/// references and residual lines from each reference to where its LiDAR point lands.
fn geojson(doc: &CalibrationDocument) -> String {
    let s = &doc.sensor;
    let mut features = vec![
        json!({"type": "Feature", "geometry": {"type": "Point", "coordinates": lonlat(&s.position(), true)},
            "properties": {"kind": "sensor", "model": doc.model.as_str(), "heading_deg": s.heading_deg, "roll_deg": s.roll_deg,
                "pitch_deg": s.pitch_deg, "yaw_deg": s.yaw_deg, "rmse_total_m": doc.rmse_m.total, "loo_rmse_total_m": doc.loo_rmse_m.and_then(|r| r.total)}}),
        json!({"type": "Feature", "geometry": {"type": "LineString", "coordinates": [lonlat(&s.position(), true), lonlat(&heading_tip(doc), true)]},
            "properties": {"kind": "heading", "heading_deg": s.heading_deg, "length_m": 10.0}}),
    ];
    for p in &doc.pairs {
        let reference = Geodetic::lat_lon_h(p.lat_deg, p.lon_deg, p.h_m.unwrap_or(0.0));
        let offset = p
            .residual_enu_m
            .map(|r| r.iter().flatten().map(|v| v * v).sum::<f64>().sqrt());
        features.push(json!({"type": "Feature", "geometry": {"type": "Point", "coordinates": lonlat(&reference, p.h_m.is_some())},
            "properties": {"kind": "reference", "id": p.id, "label": p.label, "source": p.source, "role": p.role, "enabled": p.enabled,
                "outlier": p.outlier, "residual_enu_m": p.residual_enu_m, "residual_m": offset}}));
        if let Some(l) = &p.lidar_m {
            let m = mapped(doc, l);
            features.push(json!({"type": "Feature", "geometry": {"type": "LineString", "coordinates": [lonlat(&reference, p.h_m.is_some()), lonlat(&m, p.h_m.is_some())]},
                "properties": {"kind": "residual", "id": p.id, "residual_m": offset, "outlier": p.outlier}}));
        }
    }
    let fc = json!({"type": "FeatureCollection", "features": features});
    serde_json::to_string_pretty(&fc).unwrap_or_default() + "\n"
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// KML for Google Earth (the dissertation's viewer). KML altitudes are above mean sea level,
/// so the placemarks are `absolute` at their EGM96 heights (what Google Earth's terrain is
/// referred to): the sensor hangs at its height, the references and the residual lines sit
/// where the LiDAR says. A pair without a height, and everything of a document whose heights
/// rest on nothing (`vertical` unknown), is clamped to the ground instead. The ellipsoidal
/// heights are in the descriptions.
fn kml(doc: &CalibrationDocument) -> String {
    let s = &doc.sensor;
    let heights_known = doc.heights_known();
    let geoid = crate::geodesy::GeoidModel::Egm96;
    // (altitude mode, "lon,lat,alt") of a place; `has_height` false clamps it.
    let at = |g: &Geodetic, has_height: bool| -> (&'static str, String) {
        match geoid
            .orthometric_m(g.lat_deg, g.lon_deg, g.h_m)
            .filter(|_| has_height && heights_known)
        {
            Some(h) => (
                "absolute",
                format!("{:.9},{:.9},{h:.3}", g.lon_deg, g.lat_deg),
            ),
            None => (
                "clampToGround",
                format!("{:.9},{:.9},0", g.lon_deg, g.lat_deg),
            ),
        }
    };
    let line = |a: &Geodetic, b: &Geodetic, has_height: bool| {
        let ((mode, from), (_, to)) = (at(a, has_height), at(b, has_height));
        format!(
            "<LineString><altitudeMode>{mode}</altitudeMode><coordinates>{from} {to}</coordinates></LineString>"
        )
    };
    let point = |g: &Geodetic, has_height: bool| {
        let (mode, c) = at(g, has_height);
        format!("<Point><altitudeMode>{mode}</altitudeMode><coordinates>{c}</coordinates></Point>")
    };
    let mut o = String::new();
    let _ = write!(
        o,
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<kml xmlns=\"http://www.opengis.net/kml/2.2\">\n<Document>\n\
         <name>tiepoint calibration</name>\n\
         <description>{gen}, {model} model. {heights}</description>\n\
         <Style id=\"sensor\"><IconStyle><color>ff00ffff</color><scale>1.3</scale></IconStyle></Style>\n\
         <Style id=\"reference\"><IconStyle><color>ff00ff00</color></IconStyle></Style>\n\
         <Style id=\"outlier\"><IconStyle><color>ff0000ff</color></IconStyle></Style>\n\
         <Style id=\"residual\"><LineStyle><color>ff0080ff</color><width>2</width></LineStyle></Style>\n",
        gen = xml_escape(&doc.generator),
        model = doc.model.as_str(),
        heights = if heights_known {
            "Altitudes: above mean sea level (EGM96), as Google Earth takes them; WGS 84 ellipsoidal heights in the descriptions. References without a height are clamped to the ground."
        } else {
            "The calibration's heights rest on nothing (no height was given), so every placemark is clamped to the ground."
        }
    );
    let sensor = s.position();
    let _ = write!(
        o,
        "<Placemark><name>LiDAR</name><styleUrl>#sensor</styleUrl><description>h {:.3} m (ellipsoidal), heading {:.2} deg, roll {:.2} deg, pitch {:.2} deg</description>{}</Placemark>\n\
         <Placemark><name>heading</name><styleUrl>#residual</styleUrl>{}</Placemark>\n",
        s.h_m,
        s.heading_deg,
        s.roll_deg,
        s.pitch_deg,
        point(&sensor, true),
        line(&sensor, &heading_tip(doc), true),
    );
    for p in &doc.pairs {
        let reference = Geodetic::lat_lon_h(p.lat_deg, p.lon_deg, p.h_m.unwrap_or(0.0));
        let style = if p.outlier { "outlier" } else { "reference" };
        let res = p.residual_enu_m.map_or("not picked".to_string(), |r| {
            format!(
                "residual dE {:.3} m, dN {:.3} m, dU {}",
                r[0].unwrap_or(0.0),
                r[1].unwrap_or(0.0),
                r[2].map_or("-".into(), |u| format!("{u:.3} m"))
            )
        });
        let _ = writeln!(
            o,
            "<Placemark><name>{}</name><styleUrl>#{style}</styleUrl><description>{} ({}, {}); h {}; {res}</description>{}</Placemark>",
            xml_escape(&p.id),
            xml_escape(&p.label),
            p.source.as_str(),
            p.role.as_str(),
            p.h_m.map_or("-".into(), |h| format!("{h:.3} m")),
            point(&reference, p.h_m.is_some())
        );
        if let Some(l) = &p.lidar_m {
            let _ = writeln!(
                o,
                "<Placemark><name>{} residual</name><styleUrl>#residual</styleUrl>{}</Placemark>",
                xml_escape(&p.id),
                line(&reference, &mapped(doc, l), p.h_m.is_some())
            );
        }
    }
    o.push_str("</Document>\n</kml>\n");
    o
}

/// A roadside-unit sensor configuration: WGS 84 location (ellipsoidal and the ENU frame it
/// was fitted in) and orientation, as roadside perception stacks (e.g. CARMA Streets'
/// sensor data sharing) take a sensor's reference pose. Yaw here is the compass heading of
/// the sensor's forward axis (clockwise from north), pitch and roll in the local level.
/// Several sensors: one entry each, `sensor_id` from its name.
fn v2x(sensors: &[Sensor<'_>]) -> String {
    let names = frame_names(sensors);
    let entries: Vec<serde_json::Value> = sensors
        .iter()
        .zip(&names)
        .enumerate()
        .map(|(i, (sensor, n))| {
            let doc = sensor.doc;
            let s = &doc.sensor;
            let (map, _, _) = ros_poses(doc);
            let q = map.quaternion();
            let id = if n.is_empty() {
                format!("lidar_{}", i + 1)
            } else {
                format!("lidar_{n}")
            };
            json!({
                "sensor_id": id,
                "type": "lidar",
                "location": {"latitude_deg": s.lat_deg, "longitude_deg": s.lon_deg, "elevation_m": s.h_m, "datum": "WGS84", "height_reference": "ellipsoid"},
                "orientation": {"heading_deg": s.heading_deg, "pitch_deg": s.pitch_deg, "roll_deg": s.roll_deg, "yaw_enu_deg": s.yaw_deg},
                "reference_frame": {
                    "type": "ENU",
                    "origin": {"latitude_deg": doc.origin.lat_deg, "longitude_deg": doc.origin.lon_deg, "elevation_m": doc.origin.h_m},
                    "position_m": [map.translation.x, map.translation.y, map.translation.z],
                    "orientation_xyzw": q,
                    "sensor_axes": "ROS REP 103 (x forward, y left, z up)"
                },
                "accuracy_m": {"rmse_horizontal": doc.rmse_m.horizontal, "rmse_vertical": doc.rmse_m.vertical, "loo_rmse_total": doc.loo_rmse_m.and_then(|r| r.total)}
            })
        })
        .collect();
    let generator = sensors.first().map_or("", |s| s.doc.generator.as_str());
    let v = json!({
        "format": "tiepoint-v2x-sensor",
        "version": 1,
        "sensors": entries,
        "generator": generator
    });
    serde_json::to_string_pretty(&v).unwrap_or_default() + "\n"
}

/// The pairs with their residuals, in the columns `tiepoint fit` reads (the residual columns
/// are ignored on the way back in).
fn pairs_csv(doc: &CalibrationDocument) -> String {
    let mut o = String::from(
        "id,label,x,y,z,lat,lon,h,source,enabled,sigma_h,sigma_v,role,dE_m,dN_m,dU_m,loo_dE_m,loo_dN_m,loo_dU_m,outlier\n",
    );
    let opt = |v: Option<f64>| v.map(f).unwrap_or_default();
    let quote = |s: &str| {
        if s.contains([',', '"', '\n']) {
            format!("\"{}\"", s.replace('"', "\"\""))
        } else {
            s.to_string()
        }
    };
    for p in &doc.pairs {
        let l = p.lidar_m;
        let r = p.residual_enu_m.unwrap_or([None; 3]);
        let lr = p.loo_residual_enu_m.unwrap_or([None; 3]);
        let _ = writeln!(
            o,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            quote(&p.id),
            quote(&p.label),
            opt(l.map(|l| l[0])),
            opt(l.map(|l| l[1])),
            opt(l.map(|l| l[2])),
            f(p.lat_deg),
            f(p.lon_deg),
            opt(p.h_m),
            p.source.as_str(),
            p.enabled,
            opt(p.sigma_h_m),
            opt(p.sigma_v_m),
            p.role.as_str(),
            opt(r[0]),
            opt(r[1]),
            opt(r[2]),
            opt(lr[0]),
            opt(lr[1]),
            opt(lr[2]),
            p.outlier
        );
    }
    o
}

/// The LiDAR frame the ROS exports' child uses, for tests and the GUI preview.
pub fn ros_child_from_lidar(frame: LidarFrame) -> Matrix3<f64> {
    frame.from_ros().transpose()
}
