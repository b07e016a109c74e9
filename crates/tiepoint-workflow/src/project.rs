//! The project: what an engineer saves and reopens — sensors with their captures, pairs and
//! model, the imported survey, the basemap and where the views were. One JSON file,
//! versioned, with data paths relative to the file so a project folder can move. Writes are
//! atomic; every change is also autosaved beside the project, and an autosave newer than
//! the project is offered back at the next start (a crash loses nothing).
//!
//! No UI here: the app edits a `Project` through `History`, which keeps undo and redo.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use tiepoint_core::fit::Model;
use tiepoint_core::pairs::{Pair, read_pairs_csv};
use tiepoint_tiles::TileSource;

/// The `format` field of a project file.
pub const FORMAT: &str = "tiepoint-project";
/// The version this build writes (version 1, with pairs in CSV files, still opens).
pub const VERSION: u32 = 2;

/// One sensor of the site: its capture, its pairs and how they are fitted.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sensor {
    /// Its name in the window and the exports ("NE").
    pub name: String,
    /// The capture or point cloud, relative to the project file when saved.
    pub capture: Option<PathBuf>,
    /// Its reference pairs (LiDAR point ↔ WGS 84 reference).
    pub pairs: Vec<Pair>,
    /// The model its pairs are fitted with.
    pub model: Model,
    /// This sensor's clock minus the first sensor's, µs (frame matching across sensors).
    #[serde(default)]
    pub clock_offset_us: f64,
    /// The LiDAR's height above the ground, m: the vertical of a horizontal fit whose pairs
    /// have no heights (map clicks).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_height_m: Option<f64>,
    /// The ground's height above sea level (EGM96) at the site, m: the height of pairs
    /// without one (map clicks), so that the sensor's comes out above the ellipsoid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_orthometric_m: Option<f64>,
    /// The horizontal model fits a scale too.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub horizontal_scale: bool,
    /// The pair fit corrected by ICP against another sensor; the pair fit stays the original.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refined: Option<Refinement>,
    /// The horizontal model's level, found from the sensor's ground; None: taken as level.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub level: Option<tiepoint_core::level::Level>,
}

/// An ICP refinement of a sensor's calibration, with where it came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
/// Built by [`crate::refine::refine_sensor`].
pub struct Refinement {
    /// The corrected transform, 4×4 row-major: [X Y Z 1]ᵀ (EPSG:4978) = M·[x y z 1]ᵀ.
    pub ecef_from_lidar: [[f64; 4]; 4],
    /// The sensor it was registered against.
    pub against: String,
    /// The method, in words.
    pub method: String,
    /// RMS point-to-plane distance before the correction, m.
    pub rms_before_m: f64,
    /// RMS point-to-plane distance after the correction, m.
    pub rms_after_m: f64,
    /// Share of the source points with a target neighbour, 0–1.
    pub inlier_fraction: f64,
    /// ICP iterations run.
    pub iterations: usize,
    /// Whether the ICP converged.
    pub converged: bool,
}

/// Where the views were, so a reopened project looks as it was left.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ViewState {
    /// The map's centre, (lat, lon) in degrees.
    pub map_centre: Option<(f64, f64)>,
    /// The map's zoom level.
    pub map_zoom: Option<f64>,
    /// The first frame shown (0-based).
    pub frame: usize,
    /// Frames accumulated from it.
    pub accumulate: usize,
    /// The map's share of the width beside the 3-D view.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub map_share: Option<f32>,
}

/// What an engineer saves and reopens.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Project {
    /// Always [`FORMAT`].
    pub format: String,
    /// The file's version ([`VERSION`] when written by this build).
    pub version: u32,
    /// The site's name.
    pub name: String,
    /// The site's sensors, in the order the window lists them.
    pub sensors: Vec<Sensor>,
    /// Surveyed points (GNSS) waiting to be paired, or already paired.
    pub survey: Vec<Pair>,
    /// The basemap chosen for the site.
    pub basemap: Option<TileSource>,
    /// The site's elevation layer (terrain tiles): the ground under a map-click fit's sensor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elevation: Option<tiepoint_tiles::ElevationSource>,
    /// Where the views were.
    #[serde(default)]
    pub view: ViewState,
    /// The origin of the site's `map` frame (local ENU) that every sensor's exports use, so
    /// several sensors share one frame; `None`: the first sensor's calibration origin.
    /// Projects written before it existed read as `None`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub origin: Option<tiepoint_core::geodesy::Geodetic>,
    /// What opening it changed or noticed (pairs off the Earth turned off), for the window.
    #[serde(skip)]
    pub load_warnings: Vec<String>,
}

impl Project {
    /// An empty project called `name`.
    pub fn new(name: &str) -> Self {
        Self {
            format: FORMAT.into(),
            version: VERSION,
            name: name.into(),
            sensors: Vec::new(),
            survey: Vec::new(),
            basemap: None,
            elevation: None,
            view: ViewState {
                accumulate: 3,
                ..ViewState::default()
            },
            origin: None,
            load_warnings: Vec::new(),
        }
    }

    /// A project around one capture or cloud (`tiepoint CAPTURE.pcap`).
    pub fn for_capture(path: &Path) -> Self {
        let name = path
            .file_stem()
            .map_or("capture".into(), |s| s.to_string_lossy().to_string());
        let mut p = Self::new(&name);
        p.sensors.push(Sensor {
            name,
            capture: Some(path.to_path_buf()),
            pairs: Vec::new(),
            model: Model::Rigid,
            clock_offset_us: 0.0,
            refined: None,
            sensor_height_m: None,
            ground_orthometric_m: None,
            horizontal_scale: false,
            level: None,
        });
        p
    }

    /// Reads a project (this version, or the first one with pairs in CSV files). Paths in
    /// the result are absolute.
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the project {}", path.display()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut p = Self::from_json(&text, dir)
            .with_context(|| format!("{} is not a tiepoint project", path.display()))?;
        p.resolve(dir);
        Ok(p)
    }

    fn from_json(text: &str, dir: &Path) -> anyhow::Result<Self> {
        let v: serde_json::Value = serde_json::from_str(text)?;
        if v["format"].as_str() != Some(FORMAT) {
            bail!("its \"format\" is not \"{FORMAT}\"");
        }
        let mut project: Self = match v["version"].as_u64() {
            Some(1) => from_version_1(&v, dir)?,
            Some(2) => serde_json::from_value(v)?,
            Some(n) => bail!(
                "it is version {n}; this tiepoint reads versions 1 and {VERSION} (a newer tiepoint wrote it?)"
            ),
            None => bail!("it has no \"version\""),
        };
        project.validate()?;
        Ok(project)
    }

    /// Refuses what no edit can mean (non-finite LiDAR points, clock offsets, refined
    /// matrices) and turns off pairs whose reference is off the Earth (a hand edit, or an
    /// older tiepoint that took longitudes up to 360°), saying which in `load_warnings`:
    /// the project still opens, so they can be corrected in the pair editor.
    fn validate(&mut self) -> anyhow::Result<()> {
        let mut warnings = Vec::new();
        let mut check_pair = |p: &mut Pair, whose: &str| -> anyhow::Result<()> {
            if !p.point_in_lidar.iter().flatten().all(|v| v.is_finite()) {
                bail!("{whose} pair `{}`: its LiDAR point is not finite", p.id);
            }
            // Finite but beyond any sensor's range (1e308 overflows the fit): kept, off.
            if let Some(v) = p
                .point_in_lidar
                .iter()
                .flatten()
                .find(|v| v.abs() > tiepoint_core::pairs::MAX_LIDAR_RANGE_M)
                && p.enabled
            {
                p.enabled = false;
                warnings.push(format!(
                    "{whose} pair `{}`: its LiDAR coordinate {v:e} m is beyond any sensor's range ({} m); it was turned off: correct it in the pair editor",
                    p.id,
                    tiepoint_core::pairs::MAX_LIDAR_RANGE_M
                ));
            }
            // A height set aside comes back when h is ticked: it must be one too.
            if let Some(h) = p.held_h_m
                && let Err(m) = tiepoint_core::geodesy::check_lat_lon_h(0.0, 0.0, Some(h))
            {
                p.held_h_m = None;
                warnings.push(format!(
                    "{whose} pair `{}`: its height set aside is refused ({m}); it was dropped",
                    p.id
                ));
            }
            if let Err(m) = tiepoint_core::geodesy::check_lat_lon_h(p.lat_deg, p.lon_deg, p.h_m) {
                if !(p.lat_deg.is_finite() && p.lon_deg.is_finite()) {
                    bail!("{whose} pair `{}`: {m}", p.id);
                }
                if p.enabled {
                    p.enabled = false;
                    warnings.push(format!(
                        "{whose} pair `{}`: {m}; it was turned off: correct it in the pair editor",
                        p.id
                    ));
                }
            }
            Ok(())
        };
        for s in &mut self.sensors {
            let whose = format!("sensor `{}`,", s.name);
            for p in &mut s.pairs {
                check_pair(p, &whose)?;
            }
            if !s.clock_offset_us.is_finite() {
                bail!(
                    "sensor `{}`: its clock offset is not a finite number",
                    s.name
                );
            }
        }
        for p in &mut self.survey {
            check_pair(p, "survey")?;
        }
        for s in &mut self.sensors {
            // Derived data: one that is not a rigid placement on the Earth is dropped, said,
            // and made again by refining.
            if let Some(r) = &s.refined
                && let Err(m) = check_refinement(&r.ecef_from_lidar)
            {
                s.refined = None;
                warnings.push(format!(
                    "sensor `{}`: its ICP refinement {m}; it was dropped: refine again",
                    s.name
                ));
            }
            if let Some(l) = &s.level
                && let Err(m) = check_level(l)
            {
                s.level = None;
                warnings.push(format!(
                    "sensor `{}`: its level from the ground {m}; it was dropped: level it again",
                    s.name
                ));
            }
            if let Some(h) = s.sensor_height_m
                && let Err(m) = check_sensor_height(h)
            {
                s.sensor_height_m = None;
                warnings.push(format!(
                    "sensor `{}`: its height above the ground is refused ({m}); give it again",
                    s.name
                ));
            }
            if let Some(h) = s.ground_orthometric_m
                && let Err(m) = check_ground_height(h)
            {
                s.ground_orthometric_m = None;
                warnings.push(format!(
                    "sensor `{}`: its ground height is refused ({m}); give it again",
                    s.name
                ));
            }
        }
        // A hand-edited origin off the Earth: the project opens with the default origin.
        if let Some(o) = self.origin
            && let Err(m) =
                tiepoint_core::geodesy::check_lat_lon_h(o.lat_deg, o.lon_deg, Some(o.h_m))
        {
            self.origin = None;
            warnings.push(format!(
                "the map origin: {m}; the first sensor's origin is used instead"
            ));
        }
        self.load_warnings = warnings;
        Ok(())
    }

    fn resolve(&mut self, dir: &Path) {
        for s in &mut self.sensors {
            if let Some(c) = &mut s.capture
                && c.is_relative()
            {
                *c = dir.join(&*c);
            }
        }
        if let Some(b) = &self.basemap {
            self.basemap = Some(b.resolved(dir));
        }
        if let Some(e) = &mut self.elevation {
            e.source = e.source.resolved(dir);
        }
    }

    /// The JSON to write at `path`: data paths relative to its folder where they can be.
    pub fn to_json(&self, path: &Path) -> String {
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut p = self.clone();
        p.format = FORMAT.into();
        p.version = VERSION;
        for s in &mut p.sensors {
            if let Some(c) = &mut s.capture {
                *c = relative_to(c, dir);
            }
        }
        for source in [
            p.basemap.as_mut(),
            p.elevation.as_mut().map(|e| &mut e.source),
        ]
        .into_iter()
        .flatten()
        {
            if let TileSource::Folder { path, .. } | TileSource::Mbtiles { path, .. } = source {
                *path = relative_to(path, dir);
            }
        }
        serde_json::to_string_pretty(&p).unwrap_or_default()
    }

    /// Writes the project atomically and removes its autosave.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        tiepoint_core::io::write_atomically(path, self.to_json(path).as_bytes())
            .with_context(|| format!("cannot write the project {}", path.display()))?;
        let _ = std::fs::remove_file(autosave_path(Some(path)));
        Ok(())
    }
}

fn from_version_1(v: &serde_json::Value, dir: &Path) -> anyhow::Result<Project> {
    let mut p = Project::new(v["name"].as_str().unwrap_or("project"));
    for s in v["sensors"].as_array().into_iter().flatten() {
        let pairs = match s["pairs"].as_str() {
            Some(f) => read_pairs_csv(&dir.join(f))?,
            None => Vec::new(),
        };
        p.sensors.push(Sensor {
            name: s["name"].as_str().unwrap_or("sensor").to_string(),
            capture: s["capture"].as_str().map(PathBuf::from),
            pairs,
            model: Model::Rigid,
            clock_offset_us: 0.0,
            refined: None,
            sensor_height_m: None,
            ground_orthometric_m: None,
            horizontal_scale: false,
            level: None,
        });
    }
    if let Some(f) = v["survey"].as_str() {
        p.survey = read_pairs_csv(&dir.join(f))?;
    }
    p.basemap = basemap_version_1(&v["basemap"]);
    Ok(p)
}

/// Version 1's `basemap`: a folder of tiles named by a template, `tiles/{z}/{x}/{y}.jpg`.
fn basemap_version_1(v: &serde_json::Value) -> Option<TileSource> {
    let template = v["template"].as_str()?;
    let folder = template.split("{z}").next()?.trim_end_matches('/');
    let zoom = |k: &str, d: u8| v[k].as_u64().map_or(d, |z| z.min(24) as u8);
    Some(TileSource::Folder {
        name: v["name"].as_str().unwrap_or("Site imagery").to_string(),
        path: PathBuf::from(folder),
        tms: v["tms"].as_bool().unwrap_or(false),
        min_zoom: zoom("min_zoom", 0),
        max_zoom: zoom("max_zoom", 21),
        attribution: v["attribution"].as_str().unwrap_or("").to_string(),
    })
}

/// `path` relative to `dir` when it lies below it (else as it is).
fn relative_to(path: &Path, dir: &Path) -> PathBuf {
    let (Ok(p), Ok(d)) = (path.canonicalize(), dir.canonicalize()) else {
        return path.to_path_buf();
    };
    p.strip_prefix(&d)
        .map_or_else(|_| path.to_path_buf(), Path::to_path_buf)
}

/// Beside the project (`site.json` → `site.autosave.json`); for a project never saved, in
/// the user's data folder.
pub fn autosave_path(project: Option<&Path>) -> PathBuf {
    match project {
        Some(p) => p.with_extension("autosave.json"),
        None => tiepoint_core::dirs::data_dir()
            .unwrap_or_else(|| std::env::temp_dir().join("tiepoint"))
            .join("unsaved.autosave.json"),
    }
}

/// Where a template named `name` (the sample site) autosaves until it is saved, given as the
/// project file it stands for: `NAME.json` in the user's data folder, so its autosave is
/// `NAME.autosave.json` there.
pub fn template_slot(name: &str) -> PathBuf {
    autosave_path(None).with_file_name(format!("{name}.json"))
}

/// Writes the autosave (atomically: a crash mid-write leaves the previous one).
pub fn autosave(project: &Project, project_path: Option<&Path>) -> anyhow::Result<PathBuf> {
    let path = autosave_path(project_path);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    // Paths relative to the project's folder, as a save would write them.
    let json = project.to_json(project_path.unwrap_or(&path));
    tiepoint_core::io::write_atomically(&path, json.as_bytes())?;
    Ok(path)
}

/// An autosave left by a session that did not save: newer than the project and different.
pub fn recoverable(project_path: Option<&Path>) -> Option<(PathBuf, Project)> {
    let auto = autosave_path(project_path);
    let auto_time = std::fs::metadata(&auto).and_then(|m| m.modified()).ok()?;
    if let Some(p) = project_path
        && let Ok(t) = std::fs::metadata(p).and_then(|m| m.modified())
        && t > auto_time
    {
        return None;
    }
    // An autosave beside the project has the project's relative paths.
    let recovered = Project::open_as(&auto, project_path.unwrap_or(&auto)).ok()?;
    if let Some(p) = project_path
        && Project::open(p).is_ok_and(|saved| saved == recovered)
    {
        return None;
    }
    Some((auto, recovered))
}

impl Project {
    /// Reads `file` as if it were saved at `as_path` (relative paths resolve there).
    fn open_as(file: &Path, as_path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(file)?;
        let dir = as_path.parent().unwrap_or(Path::new("."));
        let mut p = Self::from_json(&text, dir)?;
        p.resolve(dir);
        Ok(p)
    }
}

/// Undo and redo over whole snapshots of what is edited (a few hundred pairs at most:
/// copying is cheaper than getting inverse edits right).
pub struct History<T: Clone> {
    past: Vec<(T, String)>,
    future: Vec<(T, String)>,
    limit: usize,
}

impl<T: Clone + PartialEq> History<T> {
    /// A history keeping at most `limit` steps to undo.
    pub fn new(limit: usize) -> Self {
        Self {
            past: Vec::new(),
            future: Vec::new(),
            limit: limit.max(1),
        }
    }

    /// Applies `f` to `state` as one undoable step named `what`; nothing is recorded when it
    /// changed nothing. Returns whether it changed.
    pub fn edit(&mut self, state: &mut T, what: &str, f: impl FnOnce(&mut T)) -> bool {
        let before = state.clone();
        f(state);
        if *state == before {
            return false;
        }
        self.past.push((before, what.to_string()));
        if self.past.len() > self.limit {
            self.past.remove(0);
        }
        self.future.clear();
        true
    }

    /// Changes `state` as part of the last step (a drag that moves a marker many times is
    /// one step).
    pub fn amend(&mut self, state: &mut T, f: impl FnOnce(&mut T)) {
        f(state);
        self.future.clear();
    }

    /// Undoes the last step; returns its name.
    pub fn undo(&mut self, state: &mut T) -> Option<String> {
        let (before, what) = self.past.pop()?;
        self.future
            .push((std::mem::replace(state, before), what.clone()));
        Some(what)
    }

    /// Redoes the last undone step; returns its name.
    pub fn redo(&mut self, state: &mut T) -> Option<String> {
        let (after, what) = self.future.pop()?;
        self.past
            .push((std::mem::replace(state, after), what.clone()));
        Some(what)
    }

    /// The name of the step `undo` would undo.
    pub fn can_undo(&self) -> Option<&str> {
        self.past.last().map(|(_, w)| w.as_str())
    }

    /// The name of the step `redo` would redo.
    pub fn can_redo(&self) -> Option<&str> {
        self.future.last().map(|(_, w)| w.as_str())
    }

    /// (steps to undo, steps to redo) kept.
    pub fn depth(&self) -> (usize, usize) {
        (self.past.len(), self.future.len())
    }

    /// Forgets every step (a new document).
    pub fn clear(&mut self) {
        self.past.clear();
        self.future.clear();
    }
}

impl Sensor {
    /// The axes its pairs' LiDAR points are in: a Velodyne capture's convention, or a
    /// point-cloud file's own axes (a sensor without a capture: Velodyne's, as imported
    /// pairs are written by default).
    pub fn lidar_frame(&self) -> tiepoint_core::calibration::LidarFrame {
        use tiepoint_core::calibration::LidarFrame;
        let ext = self
            .capture
            .as_ref()
            .and_then(|p| p.extension())
            .map(|e| e.to_string_lossy().to_ascii_lowercase());
        match ext.as_deref() {
            None | Some("pcap" | "pcapng") => LidarFrame::Velodyne,
            Some(_) => LidarFrame::Cloud,
        }
    }
}

/// A refinement's ECEF ← LiDAR matrix is a rigid placement on the Earth: a rotation (to
/// 1e-6, not a mirror), last row 0 0 0 1, the sensor within 100 km of the ellipsoid's
/// surface; else what is wrong, as the end of a sentence.
fn check_refinement(m: &[[f64; 4]; 4]) -> Result<(), String> {
    if !m.iter().flatten().all(|v| v.is_finite()) {
        return Err("holds a number that is not finite".into());
    }
    let r = nalgebra::Matrix3::from_fn(|i, j| m[i][j]);
    let off = (r.transpose() * r - nalgebra::Matrix3::identity())
        .abs()
        .max();
    if off > 1e-6 || r.determinant() < 0.0 {
        return Err(format!(
            "is not a rotation and a shift (its 3 × 3 part is {off:.1e} from orthonormal)"
        ));
    }
    if m[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err("does not end in the row 0 0 0 1".into());
    }
    let t = nalgebra::Vector3::new(m[0][3], m[1][3], m[2][3]).norm();
    if !(6_256_000.0..=6_479_000.0).contains(&t) {
        return Err(format!(
            "puts the sensor {:.0} km from the Earth's centre, not on the Earth",
            t / 1e3
        ));
    }
    Ok(())
}

/// A level is a tilt a roadside mount can have (within 45°) with a finite σ and height.
fn check_level(l: &tiepoint_core::level::Level) -> Result<(), String> {
    let tilt_ok = |d: f64| d.is_finite() && d.abs() <= 45.0;
    if !(tilt_ok(l.roll_deg) && tilt_ok(l.pitch_deg)) {
        return Err(format!(
            "has roll {} and pitch {}; a level is within 45° of the ground",
            l.roll_deg, l.pitch_deg
        ));
    }
    if !(l.sigma_deg.is_finite() && l.sigma_deg >= 0.0 && l.above_ground_m.is_finite()) {
        return Err("holds a number that is not finite".into());
    }
    check_sensor_height(l.above_ground_m).map(|_| ())
}

/// The ground's height above sea level as a fit takes it: the Dead Sea shore to the highest
/// roads; beyond is a typing error (or feet).
pub fn check_ground_height(h_m: f64) -> Result<f64, String> {
    if h_m.is_finite() && (-500.0..=9000.0).contains(&h_m) {
        Ok(h_m)
    } else {
        Err(format!(
            "{h_m} m is not a height of the ground above sea level (−500 to 9000 m)"
        ))
    }
}

/// A LiDAR's height above the ground as a horizontal fit takes it: street furniture, a mast
/// or a gantry, up to 200 m; below the ground or beyond is a typing error.
pub fn check_sensor_height(h_m: f64) -> Result<f64, String> {
    if h_m.is_finite() && (0.0..=200.0).contains(&h_m) {
        Ok(h_m)
    } else {
        Err(format!(
            "{h_m} m is not a sensor's height above the ground (0 to 200 m)"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undo_and_redo_walk_the_steps() {
        let mut h = History::new(10);
        let mut v = vec![1];
        assert!(h.edit(&mut v, "add 2", |v| v.push(2)));
        assert!(!h.edit(&mut v, "nothing", |_| {}));
        assert!(h.edit(&mut v, "add 3", |v| v.push(3)));
        assert_eq!(h.undo(&mut v).as_deref(), Some("add 3"));
        assert_eq!(v, [1, 2]);
        assert_eq!(h.undo(&mut v).as_deref(), Some("add 2"));
        assert_eq!(h.undo(&mut v), None);
        assert_eq!(h.redo(&mut v).as_deref(), Some("add 2"));
        assert_eq!(v, [1, 2]);
        h.edit(&mut v, "add 4", |v| v.push(4));
        assert_eq!(h.redo(&mut v), None, "a new edit ends the redo chain");
        assert_eq!(v, [1, 2, 4]);
    }

    #[test]
    fn the_sample_site_opens_saves_with_relative_paths_and_reopens_the_same() {
        let site = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sample_data/site");
        let p = Project::open(&site.join("project.json")).unwrap();
        assert_eq!(p.sensors.len(), 2);
        assert!(!p.sensors[0].pairs.is_empty());
        assert!(p.sensors[0].capture.as_ref().unwrap().is_file());
        assert!(p.survey.len() > 10);
        // Saved beside the data: paths come out relative and read back to the same files.
        let dir = tempfile::tempdir().unwrap();
        let copy = dir.path().join("site.json");
        let mut moved = p.clone();
        let capture = dir.path().join("ne.pcap");
        std::fs::copy(p.sensors[0].capture.as_ref().unwrap(), &capture).unwrap();
        moved.sensors[0].capture = Some(capture.clone());
        moved.save(&copy).unwrap();
        let text = std::fs::read_to_string(&copy).unwrap();
        assert!(text.contains("\"capture\": \"ne.pcap\""), "{text}");
        let back = Project::open(&copy).unwrap();
        assert_eq!(back.sensors[0].pairs, p.sensors[0].pairs);
        assert_eq!(back.sensors[0].capture.as_deref(), Some(capture.as_path()));
        assert_eq!(back.survey, p.survey);
    }

    #[test]
    fn a_pair_off_the_earth_in_a_project_is_turned_off_and_named() {
        let site = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sample_data/site");
        let p = Project::open(&site.join("project.json")).unwrap();
        assert!(p.load_warnings.is_empty(), "{:?}", p.load_warnings);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.json");
        let mut bad = p.clone();
        bad.sensors[0].pairs[0].lon_deg = 200.0;
        bad.survey[0].h_m = Some(1e9);
        bad.sensors[1].sensor_height_m = Some(-6.0);
        bad.sensors[0].sensor_height_m = Some(6.5);
        std::fs::write(&path, bad.to_json(&path)).unwrap();
        let back = Project::open(&path).unwrap();
        // A sensor height below the ground is dropped with a sentence; a real one is kept.
        assert_eq!(back.sensors[1].sensor_height_m, None);
        assert_eq!(back.sensors[0].sensor_height_m, Some(6.5));
        assert!(
            back.load_warnings
                .iter()
                .any(|w| w.contains("-6 m is not a sensor's height")),
            "{:?}",
            back.load_warnings
        );
        assert!(!back.sensors[0].pairs[0].enabled);
        assert!(!back.survey[0].enabled);
        let said = back.load_warnings.join("\n");
        assert!(
            said.contains(&p.sensors[0].pairs[0].id) && said.contains("longitude 200"),
            "{said}"
        );
        assert!(
            said.contains(&p.survey[0].id) && said.contains("height"),
            "{said}"
        );
        // A LiDAR point that is not a number cannot be corrected: the file is refused.
        let text =
            bad.to_json(&path)
                .replacen("\"point_in_lidar\": [", "\"point_in_lidar\": [1e999, ", 1);
        std::fs::write(&path, text).unwrap();
        assert!(Project::open(&path).is_err());
    }

    /// Numbers JSON allows but no project can hold (issue 39): a LiDAR x of 1e308 (the fit
    /// overflowed to `"rmse_m": null`), a level's roll of 1e308 (exported as a roll of
    /// 103.84°), an ICP matrix that is no placement on the Earth. Each is turned off or
    /// dropped, and said; the rest of the project opens.
    #[test]
    fn numbers_no_project_can_hold_are_turned_off_or_dropped_and_said() {
        let site = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sample_data/site");
        let p = Project::open(&site.join("project.json")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.json");
        let mut bad = p.clone();
        bad.sensors[0].pairs[1].point_in_lidar = Some([1e308, 0.0, 0.0]);
        bad.sensors[0].level = Some(tiepoint_core::level::Level {
            from: "ne.pcap".into(),
            roll_deg: 1e308,
            pitch_deg: 0.5,
            sigma_deg: 0.1,
            above_ground_m: 2.9,
            cells: 300,
            spread_m: 0.02,
            reach_m: 40.0,
        });
        let mut m = [[0.0; 4]; 4];
        for (i, row) in m.iter_mut().enumerate() {
            row[i] = 1e5; // a scale of 100,000
        }
        m[3][3] = 1.0;
        bad.sensors[1].refined = Some(Refinement {
            ecef_from_lidar: m,
            against: "NE".into(),
            method: "ICP".into(),
            rms_before_m: 0.1,
            rms_after_m: 0.05,
            inlier_fraction: 0.9,
            iterations: 10,
            converged: true,
        });
        std::fs::write(&path, bad.to_json(&path)).unwrap();
        let back = Project::open(&path).unwrap();
        let said = back.load_warnings.join("\n");
        assert!(!back.sensors[0].pairs[1].enabled, "{said}");
        assert!(back.sensors[0].pairs[0].enabled);
        assert!(
            said.contains(&p.sensors[0].pairs[1].id) && said.contains("beyond any sensor's range"),
            "{said}"
        );
        assert_eq!(back.sensors[0].level, None);
        assert!(said.contains("level from the ground has roll"), "{said}");
        assert_eq!(back.sensors[1].refined, None);
        assert!(said.contains("ICP refinement is not a rotation"), "{said}");
        // A level and a refinement that are real are kept.
        let mut good = p.clone();
        good.sensors[0].level = bad.sensors[0].level.clone().map(|mut l| {
            l.roll_deg = 0.8;
            l
        });
        std::fs::write(&path, good.to_json(&path)).unwrap();
        let back = Project::open(&path).unwrap();
        assert!(back.sensors[0].level.is_some(), "{:?}", back.load_warnings);
    }

    #[test]
    fn the_map_origin_survives_save_and_load_and_old_files_read_without_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.json");
        let mut p = Project::new("site");
        p.save(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(
            !text.contains("\"origin\""),
            "no origin written by default: {text}"
        );
        assert_eq!(Project::open(&path).unwrap().origin, None);
        let o = tiepoint_core::geodesy::Geodetic::lat_lon_h(39.5446, -119.8089, 1370.25);
        p.origin = Some(o);
        p.save(&path).unwrap();
        let back = Project::open(&path).unwrap();
        assert_eq!(back.origin, Some(o), "bit for bit");
        // The bundled site (written before the field existed) opens with none.
        let site = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sample_data/site");
        assert_eq!(
            Project::open(&site.join("project.json")).unwrap().origin,
            None
        );
        // An origin off the Earth: opened with the default, and said.
        let text = p.to_json(&path).replace("1370.25", "1e9");
        std::fs::write(&path, text).unwrap();
        let back = Project::open(&path).unwrap();
        assert_eq!(back.origin, None);
        assert!(
            back.load_warnings.join(" ").contains("map origin"),
            "{:?}",
            back.load_warnings
        );
    }

    #[test]
    fn an_autosave_newer_than_the_project_is_offered_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.json");
        let mut p = Project::new("test");
        p.save(&path).unwrap();
        assert!(recoverable(Some(&path)).is_none());
        std::thread::sleep(std::time::Duration::from_millis(20));
        p.name = "changed".into();
        autosave(&p, Some(&path)).unwrap();
        let (auto, got) = recoverable(Some(&path)).unwrap();
        assert_eq!(got.name, "changed");
        assert_eq!(auto, dir.path().join("p.autosave.json"));
        // Saving takes the autosave away.
        p.save(&path).unwrap();
        assert!(recoverable(Some(&path)).is_none());
        // Bad files are sentences, not panics.
        std::fs::write(&path, "{\"format\": \"tiepoint-project\", \"version\": 9}").unwrap();
        let e = format!("{:#}", Project::open(&path).unwrap_err());
        assert!(e.contains("version 9"), "{e}");
        std::fs::write(&path, "not json").unwrap();
        assert!(
            format!("{:#}", Project::open(&path).unwrap_err()).contains("not a tiepoint project")
        );
    }
}
