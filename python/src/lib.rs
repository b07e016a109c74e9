//! `tiepoint._tiepoint`: the Python face of tiepoint's crates. Thin on purpose: every
//! decision (options, checks, sentences, mapping, file formats) is the crates' own, so the
//! package and the CLI cannot drift apart. The GIL is released for anything that grows
//! with the data (indexing, decoding, mapping, fitting, writing).

use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::Mutex;

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyIndexError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use tiepoint_cloud::velodyne::SensorModel;
use tiepoint_cloud::{CloudSource, OpenChoices, OpenOptions, open_path};
use tiepoint_core::calibrate::GroundHeight;
use tiepoint_core::calibration::{CalibrationDocument, LidarFrame};
use tiepoint_core::fit::Model;
use tiepoint_core::geodesy::{Geodetic, GeoidModel, UtmZone};
use tiepoint_core::mapping::{Mapper, OutputCrs};
use tiepoint_core::pairs::{read_pairs_csv_str_with_lines, read_pairs_csv_with_lines};
use tiepoint_workflow::map_files::{map_frames_to_file, map_table, output_extension};
use tiepoint_workflow::table_fit::{TableFit, fit_table};

create_exception!(
    tiepoint,
    TiepointError,
    PyException,
    "A file, a calibration or an argument tiepoint cannot use; the message says which and why."
);

/// An error of the crates as a Python exception, with the CLI's sentence.
fn error(e: impl Into<anyhow::Error>) -> PyErr {
    TiepointError::new_err(tiepoint_core::errors::sentence(e.into().as_ref()))
}

fn crs_of(name: &str) -> PyResult<OutputCrs> {
    match name.to_ascii_lowercase().as_str() {
        "wgs84" | "epsg:4979" => Ok(OutputCrs::Wgs84),
        "enu" => Ok(OutputCrs::Enu),
        "utm" => Ok(OutputCrs::Utm),
        _ => Err(TiepointError::new_err(format!(
            "crs `{name}`: choose wgs84 (longitude, latitude, ellipsoidal height), utm or enu"
        ))),
    }
}

/// The keyword options of `open` and `apply`, as the CLI's flags.
fn choices(
    model: Option<&str>,
    calibration: Option<PathBuf>,
    port: Option<u16>,
    ros: bool,
    metadata: Option<PathBuf>,
    topic: Option<String>,
) -> PyResult<OpenChoices> {
    let model = match model {
        Some(m) => Some(SensorModel::parse(m).ok_or_else(|| {
            TiepointError::new_err(format!(
                "unknown sensor model `{m}`; choose VLP-16, VLP-32C or HDL-32E"
            ))
        })?),
        None => None,
    };
    Ok(OpenChoices {
        model,
        calibration,
        port,
        ros,
        metadata,
        topic,
    })
}

/// Opens `path` as the CLI does; the warnings (damage skipped, options not used).
fn open_source(
    py: Python<'_>,
    path: &std::path::Path,
    choices: &OpenChoices,
) -> PyResult<(CloudSource, OpenOptions, Vec<String>)> {
    let options = choices.to_options().map_err(error)?;
    let source = py
        .detach(|| open_path(path, &options, &mut |_| ControlFlow::Continue(())))
        .map_err(error)?;
    let mut warnings: Vec<String> = source.index_warnings().to_vec();
    let spell = |k: &str| match k {
        "calibration" => "laser_table=".to_string(),
        other => format!("{other}="),
    };
    warnings.extend(choices.unused(&source, spell));
    Ok((source, options, warnings))
}

/// A capture (Velodyne, Ouster, Hesai pcap; a ROS 2 bag) or a point-cloud file (PCD, LAS,
/// LAZ, PLY, CSV, XYZ), opened and indexed. `len()` is its number of frames (1 for a
/// cloud file); `frame(k)` decodes one.
#[pyclass(name = "Source", module = "tiepoint", frozen)]
struct Source {
    inner: Mutex<CloudSource>,
    options: OpenOptions,
    path: PathBuf,
    warnings: Vec<String>,
    frames: usize,
    format: &'static str,
    is_capture: bool,
}

#[pymethods]
impl Source {
    fn __len__(&self) -> usize {
        self.frames
    }

    fn __repr__(&self) -> String {
        format!(
            "<tiepoint.Source {} ({}, {} frames)>",
            self.path.display(),
            self.format(),
            self.frames
        )
    }

    /// The file.
    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }

    /// The file's format: pcap, pcapng, ros2-bag, pcd, las, laz, ply, csv or xyz.
    #[getter]
    fn format(&self) -> &'static str {
        self.format
    }

    /// Whether it is a sensor capture (frames in time) rather than one cloud.
    #[getter]
    fn is_capture(&self) -> bool {
        self.is_capture
    }

    /// What indexing found (damage skipped, a cut end, a second sensor) and options that were
    /// not for this file, as sentences.
    #[getter]
    fn warnings(&self, py: Python<'_>) -> Vec<String> {
        let mut all = self.warnings.clone();
        let read = py.detach(|| self.lock_anyhow().map(|s| s.read_warnings().to_vec()));
        all.extend(read.unwrap_or_default());
        all
    }

    /// Every frame's metadata: a list of dicts with `index`, `points` (the index's count;
    /// None for a cloud file), `start_time_us` and `end_time_us` (µs since the Unix epoch
    /// when `time_is_utc`, else past the top of the hour; None when unknown), `time_is_utc`
    /// and `sensor`.
    fn frames<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        // Another thread may be decoding: wait for the source without holding the GIL.
        let (points, metas) = py
            .detach(|| {
                let source = self.lock_anyhow()?;
                let metas: Vec<_> = (0..self.frames)
                    .map(|k| source.frame_meta(k).unwrap_or_default())
                    .collect();
                Ok::<_, anyhow::Error>((source.frame_points(), metas))
            })
            .map_err(error)?;
        let list = PyList::empty(py);
        for (k, meta) in metas.into_iter().enumerate() {
            let d = PyDict::new(py);
            d.set_item("index", k)?;
            d.set_item("points", points.as_ref().and_then(|p| p.get(k).copied()))?;
            d.set_item("start_time_us", meta.start_time_us)?;
            d.set_item("end_time_us", meta.end_time_us)?;
            d.set_item("time_is_utc", meta.time_is_utc)?;
            d.set_item("sensor", meta.sensor())?;
            list.append(d)?;
        }
        Ok(list)
    }

    /// Frame `k` (negative counts from the end) as a dict of numpy arrays: `x`, `y`, `z`
    /// (float64, metres, in the sensor's frame — the ROS frame with `ros=True`), and those
    /// the source has of `intensity` (float32), `ring` (uint16), `azimuth_deg` (float32),
    /// `time_us` (float64, µs, as `start_time_us`) and `return` (uint8: 0 single,
    /// 1 strongest, 2 last, 3 strongest and last, 4 second strongest).
    fn frame<'py>(&self, py: Python<'py>, k: isize) -> PyResult<Bound<'py, PyDict>> {
        let n = self.frames as isize;
        let index = if k < 0 { k + n } else { k };
        if !(0..n).contains(&index) {
            return Err(PyIndexError::new_err(format!(
                "frame {k}: {} has frames 0..{n}",
                self.path.display()
            )));
        }
        let cloud = py
            .detach(|| {
                let mut source = self.lock_anyhow()?;
                Ok::<_, anyhow::Error>(source.frame(index as usize, &self.options.decode)?)
            })
            .map_err(error)?;
        let d = PyDict::new(py);
        let (x, y, z) = py.detach(|| {
            let mut x = Vec::with_capacity(cloud.len());
            let mut y = Vec::with_capacity(cloud.len());
            let mut z = Vec::with_capacity(cloud.len());
            for i in 0..cloud.len() {
                let p = cloud.position_f64(i);
                x.push(p[0]);
                y.push(p[1]);
                z.push(p[2]);
            }
            (x, y, z)
        });
        d.set_item("x", PyArray1::from_vec(py, x))?;
        d.set_item("y", PyArray1::from_vec(py, y))?;
        d.set_item("z", PyArray1::from_vec(py, z))?;
        if let Some(v) = cloud.intensity {
            d.set_item("intensity", PyArray1::from_vec(py, v))?;
        }
        if let Some(v) = cloud.ring {
            d.set_item("ring", PyArray1::from_vec(py, v))?;
        }
        if let Some(v) = cloud.azimuth_deg {
            d.set_item("azimuth_deg", PyArray1::from_vec(py, v))?;
        }
        if let Some(v) = cloud.time_offset_us {
            let start = cloud.meta.start_time_us.unwrap_or(0) as f64;
            let t: Vec<f64> = v.iter().map(|o| start + f64::from(*o)).collect();
            d.set_item("time_us", PyArray1::from_vec(py, t))?;
        }
        if let Some(v) = cloud.return_type {
            let codes: Vec<u8> = v.iter().map(|r| r.code()).collect();
            d.set_item("return", PyArray1::from_vec(py, codes))?;
        }
        Ok(d)
    }
}

impl Source {
    fn lock_anyhow(&self) -> anyhow::Result<std::sync::MutexGuard<'_, CloudSource>> {
        self.inner
            .lock()
            .map_err(|_| anyhow::anyhow!("the source failed in another thread"))
    }
}

/// Opens a capture or a cloud file (see `tiepoint.open`).
#[pyfunction]
#[pyo3(signature = (path, *, model=None, laser_table=None, port=None, ros=false, metadata=None, topic=None))]
// The arguments are Python's keywords.
#[allow(clippy::too_many_arguments)]
fn open(
    py: Python<'_>,
    path: PathBuf,
    model: Option<&str>,
    laser_table: Option<PathBuf>,
    port: Option<u16>,
    ros: bool,
    metadata: Option<PathBuf>,
    topic: Option<String>,
) -> PyResult<Source> {
    let choices = choices(model, laser_table, port, ros, metadata, topic)?;
    let (source, options, warnings) = open_source(py, &path, &choices)?;
    Ok(Source {
        frames: source.frame_count(),
        format: source.format().name(),
        is_capture: source.is_capture(),
        inner: Mutex::new(source),
        options,
        path,
        warnings,
    })
}

/// A LiDAR → Earth calibration: the document `tiepoint fit` writes, checked by the
/// validating reader, with its mappings to WGS 84, UTM and the local ENU frame.
#[pyclass(name = "Calibration", module = "tiepoint", frozen)]
struct Calibration {
    doc: CalibrationDocument,
    wgs84: Mapper,
    enu: Mapper,
    utm: Mapper,
}

impl Calibration {
    fn of(doc: CalibrationDocument) -> Self {
        Self {
            wgs84: Mapper::new(&doc, OutputCrs::Wgs84),
            enu: Mapper::new(&doc, OutputCrs::Enu),
            utm: Mapper::new(&doc, OutputCrs::Utm),
            doc,
        }
    }

    /// Maps the rows of an (N, 3) array on every core, the GIL released; a C-ordered float64
    /// or float32 array is read in place (the one copy is the output).
    fn map<'py>(
        &self,
        py: Python<'py>,
        mapper: &Mapper,
        xyz: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        // C-ordered float64 or float32 rows are read in place; anything else (lists,
        // integers, strided or unaligned views, Fortran order) is converted by numpy first.
        let in_place = |a: &Bound<'py, PyAny>| -> PyResult<bool> {
            a.getattr("flags")?.getattr("aligned")?.is_truthy()
        };
        if let Ok(a) = xyz.extract::<PyReadonlyArray2<'py, f64>>()
            && a.is_c_contiguous()
            && in_place(xyz)?
        {
            return map_rows(py, mapper, &a);
        }
        if let Ok(a) = xyz.extract::<PyReadonlyArray2<'py, f32>>()
            && a.is_c_contiguous()
            && in_place(xyz)?
        {
            return map_rows(py, mapper, &a);
        }
        let bad = || {
            TiepointError::new_err(
                "xyz must be an (N, 3) array of numbers (LiDAR x, y, z in metres)",
            )
        };
        let converted = match py
            .import("numpy")?
            .call_method1("ascontiguousarray", (xyz, "float64"))
        {
            Ok(c) => c,
            // numpy's own refusal of the data; an interrupt or lack of memory stays itself.
            Err(e)
                if e.is_instance_of::<pyo3::exceptions::PyValueError>(py)
                    || e.is_instance_of::<pyo3::exceptions::PyTypeError>(py) =>
            {
                return Err(bad());
            }
            Err(e) => return Err(e),
        };
        let a = converted
            .extract::<PyReadonlyArray2<'py, f64>>()
            .map_err(|_| bad())?;
        map_rows(py, mapper, &a)
    }
}

/// Points per task of the parallel mapping.
const MAP_BLOCK: usize = 1 << 14;

fn map_rows<'py, T>(
    py: Python<'py>,
    mapper: &Mapper,
    xyz: &PyReadonlyArray2<'py, T>,
) -> PyResult<Bound<'py, PyArray2<f64>>>
where
    T: numpy::Element + Copy + Into<f64> + Sync,
{
    use rayon::prelude::*;
    let shape = xyz.shape();
    if shape[1] != 3 {
        return Err(TiepointError::new_err(format!(
            "xyz has shape ({}, {}): give an (N, 3) array of x, y, z",
            shape[0], shape[1]
        )));
    }
    let n = shape[0];
    // SAFETY: every element is written below before the array is handed to Python.
    let out = unsafe { PyArray2::<f64>::new(py, [n, 3], false) };
    let mut rw = out.readwrite();
    let dst = rw
        .as_slice_mut()
        .map_err(|_| TiepointError::new_err("the output array is not contiguous"))?;
    let row = |p: [T; 3]| mapper.map([p[0].into(), p[1].into(), p[2].into()]);
    let src = xyz
        .as_slice()
        .map_err(|_| TiepointError::new_err("xyz is not contiguous"))?;
    py.detach(|| {
        dst.par_chunks_mut(3 * MAP_BLOCK)
            .zip(src.par_chunks(3 * MAP_BLOCK))
            .for_each(|(d, s)| {
                for (d, s) in d.chunks_exact_mut(3).zip(s.chunks_exact(3)) {
                    d.copy_from_slice(&row([s[0], s[1], s[2]]));
                }
            });
    });
    drop(rw);
    Ok(out)
}

fn matrix<'py>(py: Python<'py>, m: &[[f64; 4]; 4]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let rows: Vec<Vec<f64>> = m.iter().map(|r| r.to_vec()).collect();
    PyArray2::from_vec2(py, &rows).map_err(|e| TiepointError::new_err(e.to_string()))
}

#[pymethods]
impl Calibration {
    /// Reads and validates a calibration document (`tiepoint fit -o CALIB.json`).
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let doc = py
            .detach(|| CalibrationDocument::load(&path))
            .map_err(error)?;
        Ok(Self::of(doc))
    }

    /// Reads and validates a calibration document from its JSON text.
    #[staticmethod]
    #[pyo3(signature = (text, origin="<string>"))]
    fn from_json(text: &str, origin: &str) -> PyResult<Self> {
        Ok(Self::of(
            CalibrationDocument::from_json(text, origin).map_err(error)?,
        ))
    }

    /// The document as JSON (what `tiepoint fit -o` writes).
    fn to_json(&self) -> String {
        self.doc.to_json()
    }

    fn __repr__(&self) -> String {
        let o = &self.doc.origin;
        format!(
            "<tiepoint.Calibration {} at lat {:.7}°, lon {:.7}°, h {:.3} m; RMSE {:.3} m horizontal>",
            self.doc.model.as_str(),
            o.lat_deg,
            o.lon_deg,
            o.h_m,
            self.doc.rmse_m.horizontal
        )
    }

    /// The fitted model: rigid, similarity, affine or horizontal.
    #[getter]
    fn model(&self) -> &'static str {
        self.doc.model.as_str()
    }

    /// The convention of the LiDAR coordinates: velodyne, ros or cloud.
    #[getter]
    fn lidar_frame(&self) -> &'static str {
        match self.doc.lidar_frame {
            LidarFrame::Velodyne => "velodyne",
            LidarFrame::Ros => "ros",
            LidarFrame::Cloud => "cloud",
        }
    }

    /// The local ENU frame's origin: (lat_deg, lon_deg, h_m), h above the WGS 84 ellipsoid.
    #[getter]
    fn origin(&self) -> (f64, f64, f64) {
        let o = &self.doc.origin;
        (o.lat_deg, o.lon_deg, o.h_m)
    }

    /// The sensor's pose: a dict of lat_deg, lon_deg, h_m (ellipsoidal), roll_deg,
    /// pitch_deg, yaw_deg (local ENU) and heading_deg (compass bearing of +y).
    #[getter]
    fn sensor<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = &self.doc.sensor;
        let d = PyDict::new(py);
        for (k, v) in [
            ("lat_deg", s.lat_deg),
            ("lon_deg", s.lon_deg),
            ("h_m", s.h_m),
            ("roll_deg", s.roll_deg),
            ("pitch_deg", s.pitch_deg),
            ("yaw_deg", s.yaw_deg),
            ("heading_deg", s.heading_deg),
        ] {
            d.set_item(k, v)?;
        }
        Ok(d)
    }

    /// RMSE of the fit pairs, m: a dict of horizontal, vertical and total (None where the
    /// pairs have no heights).
    #[getter]
    fn rmse_m<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let r = &self.doc.rmse_m;
        let d = PyDict::new(py);
        d.set_item("horizontal", r.horizontal)?;
        d.set_item("vertical", r.vertical)?;
        d.set_item("total", r.total)?;
        Ok(d)
    }

    /// Sentences about doubtful results, as the fit reported them.
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.doc.warnings.clone()
    }

    /// 4×4 float64, column vectors: [X Y Z 1]ᵀ (ECEF, EPSG:4978) = M · [x y z 1]ᵀ.
    #[getter]
    fn ecef_from_lidar<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix(py, &self.doc.ecef_from_lidar)
    }

    /// 4×4 float64, column vectors: [E N U 1]ᵀ at `origin` = M · [x y z 1]ᵀ.
    #[getter]
    fn enu_from_lidar<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix(py, &self.doc.enu_from_lidar)
    }

    /// The EPSG code of the UTM zone `to_utm` maps into (the origin's: 326zz, 327zz).
    #[getter]
    fn utm_epsg(&self) -> u32 {
        UtmZone::of(self.doc.origin.lat_deg, self.doc.origin.lon_deg).epsg()
    }

    /// LiDAR points (an (N, 3) array, metres) to WGS 84: columns longitude, latitude
    /// (degrees) and ellipsoidal height (m), EPSG:4979 with x = longitude.
    fn to_geodetic<'py>(
        &self,
        py: Python<'py>,
        xyz: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.map(py, &self.wgs84, xyz)
    }

    /// LiDAR points (an (N, 3) array, metres) to East, North, Up metres at `origin`.
    fn to_enu<'py>(
        &self,
        py: Python<'py>,
        xyz: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.map(py, &self.enu, xyz)
    }

    /// LiDAR points (an (N, 3) array, metres) to UTM easting, northing (zone `utm_epsg`)
    /// and ellipsoidal height, metres.
    fn to_utm<'py>(
        &self,
        py: Python<'py>,
        xyz: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.map(py, &self.utm, xyz)
    }
}

/// Fits pairs (a CSV file's path, or its text) into a calibration (see `tiepoint.fit`).
#[pyfunction]
#[pyo3(signature = (*, path=None, text=None, model="rigid", origin=None, sensor_height=None, ground_orthometric=None, ground_ellipsoidal=None, scale=false, lidar_frame="velodyne", level=None))]
// The arguments are Python's keywords.
#[allow(clippy::too_many_arguments)]
fn fit(
    py: Python<'_>,
    path: Option<PathBuf>,
    text: Option<String>,
    model: &str,
    origin: Option<(f64, f64, f64)>,
    sensor_height: Option<f64>,
    ground_orthometric: Option<f64>,
    ground_ellipsoidal: Option<f64>,
    scale: bool,
    lidar_frame: &str,
    level: Option<PathBuf>,
) -> PyResult<Calibration> {
    let level = match level {
        Some(p) => Some(level_from(py, &p)?),
        None => None,
    };
    let model = Model::parse(model).ok_or_else(|| {
        TiepointError::new_err(format!(
            "unknown model `{model}`; choose rigid, similarity, affine or horizontal"
        ))
    })?;
    let lidar_frame = match lidar_frame {
        "velodyne" => LidarFrame::Velodyne,
        "ros" => LidarFrame::Ros,
        "cloud" => LidarFrame::Cloud,
        other => {
            return Err(TiepointError::new_err(format!(
                "lidar_frame `{other}`: choose velodyne, ros or cloud"
            )));
        }
    };
    if origin.is_some() && (ground_orthometric.is_some() || ground_ellipsoidal.is_some()) {
        return Err(TiepointError::new_err(
            "give origin or a ground height, not both: the origin's height is the frame's",
        ));
    }
    let ground = ground_height(ground_orthometric, ground_ellipsoidal)?;
    let table = TableFit {
        model,
        origin: origin.map(|(lat, lon, h)| Geodetic::lat_lon_h(lat, lon, h)),
        sensor_height_m: sensor_height,
        ground,
        horizontal_scale: scale,
        lidar_frame,
        level,
    };
    let options = table
        .options(|name| format!("{}=", name.replace('-', "_")))
        .map_err(error)?;
    let (file, pairs, lines) = match (path, text) {
        (Some(p), None) => {
            let (pairs, lines) = py.detach(|| read_pairs_csv_with_lines(&p)).map_err(error)?;
            (p.display().to_string(), pairs, lines)
        }
        (None, Some(t)) => {
            let (pairs, lines) =
                read_pairs_csv_str_with_lines(&t, "the pairs table").map_err(error)?;
            ("the pairs table".to_string(), pairs, lines)
        }
        _ => {
            return Err(TiepointError::new_err(
                "give the pairs as a path or as CSV text",
            ));
        }
    };
    // A fit of thousands of pairs takes a while: Ctrl+C stops it between leave-one-out
    // steps.
    let mut interrupted = None;
    let fitted = py.detach(|| {
        fit_table(
            &file,
            &pairs,
            &lines,
            &options,
            lidar_frame,
            &mut |_, _| match Python::attach(|py| py.check_signals()) {
                Ok(()) => ControlFlow::Continue(()),
                Err(e) => {
                    interrupted = Some(e);
                    ControlFlow::Break(())
                }
            },
        )
    });
    if let Some(e) = interrupted {
        return Err(e);
    }
    Ok(Calibration::of(fitted.map_err(error)?.document))
}

/// The ground's height as `fit` and `align` take it: above sea level (EGM96) or above the
/// ellipsoid, not both.
fn ground_height(
    orthometric: Option<f64>,
    ellipsoidal: Option<f64>,
) -> PyResult<Option<GroundHeight>> {
    Ok(match (orthometric, ellipsoidal) {
        (Some(_), Some(_)) => {
            return Err(TiepointError::new_err(
                "give ground_orthometric or ground_ellipsoidal, not both",
            ));
        }
        (Some(h_m), None) => Some(GroundHeight::Orthometric {
            h_m,
            geoid: GeoidModel::Egm96,
        }),
        (None, Some(h)) => Some(GroundHeight::Ellipsoidal(h)),
        (None, None) => None,
    })
}

/// The sensor's level from the ground in a capture's frames (ten spread over it) or a cloud.
fn level_from(py: Python<'_>, path: &std::path::Path) -> PyResult<tiepoint_core::level::Level> {
    let (mut source, options, _) = open_source(py, path, &OpenChoices::default())?;
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let frames = source.frame_count();
    py.detach(|| {
        tiepoint_workflow::levelling::level_from_source(
            &mut source,
            0..frames,
            &options.decode,
            &name,
        )
    })
    .map_err(error)
}

/// Places a capture or a cloud on aerial imagery without pairs (see `tiepoint.align`): the
/// calibration, and what the search found as a dict.
#[pyfunction]
#[pyo3(signature = (path, *, basemap, near, radius_m=50.0, pairs=None, sensor_height=None, ground_orthometric=None, ground_ellipsoidal=None, level=true, start=None, stop=None, model=None, laser_table=None, port=None, ros=false, metadata=None, topic=None))]
// The arguments are Python's keywords.
#[allow(clippy::too_many_arguments)]
fn align<'py>(
    py: Python<'py>,
    path: PathBuf,
    basemap: String,
    near: (f64, f64),
    radius_m: f64,
    pairs: Option<PathBuf>,
    sensor_height: Option<f64>,
    ground_orthometric: Option<f64>,
    ground_ellipsoidal: Option<f64>,
    level: bool,
    start: Option<usize>,
    stop: Option<usize>,
    model: Option<&str>,
    laser_table: Option<PathBuf>,
    port: Option<u16>,
    ros: bool,
    metadata: Option<PathBuf>,
    topic: Option<String>,
) -> PyResult<(Calibration, Bound<'py, PyDict>)> {
    use tiepoint_workflow::align::{AlignJob, Imagery, align_clouds};
    let ground = ground_height(ground_orthometric, ground_ellipsoidal)?;
    let given = match pairs {
        Some(p) => py
            .detach(|| tiepoint_core::pairs::read_pairs_csv(&p))
            .map_err(error)?,
        None => Vec::new(),
    };
    let choices = choices(model, laser_table, port, ros, metadata, topic)?;
    let (mut source, options, _) = open_source(py, &path, &choices)?;
    let count = source.frame_count();
    let range = start.unwrap_or(0).min(count)..stop.unwrap_or(count).min(count);
    let name = path.display().to_string();
    let job = AlignJob {
        near,
        radius_m,
        pairs: given,
        sensor_height_m: sensor_height,
        ground,
        level,
        name: name.clone(),
    };
    let result =
        py.detach(|| -> anyhow::Result<_> {
            let frames = tiepoint_workflow::levelling::spread_frames(
                range,
                tiepoint_workflow::levelling::LEVEL_FRAMES,
            );
            if frames.is_empty() {
                anyhow::bail!("{name} has no frames in the range given");
            }
            let mut clouds = Vec::with_capacity(frames.len());
            for k in frames {
                let (cloud, _) = source
                    .frame_view(k, &options.decode, 4_000_000)
                    .map_err(|e| anyhow::anyhow!("{name}, frame {k}: {e}"))?;
                clouds.push(cloud);
            }
            let imagery = Imagery::open(&basemap, near)?;
            align_clouds(&clouds, &imagery, &job, &|_, _| match Python::attach(|py| {
                py.check_signals()
            }) {
                Ok(()) => ControlFlow::Continue(()),
                Err(_) => ControlFlow::Break(()),
            })
        });
    // Ctrl+C stopped the search: KeyboardInterrupt, not a failure.
    if result.is_err() {
        py.check_signals()?;
    }
    let result = result.map_err(error)?;
    let a = &result.alignment;
    let info = PyDict::new(py);
    info.set_item("lat_deg", a.lat_deg)?;
    info.set_item("lon_deg", a.lon_deg)?;
    info.set_item("east_m", a.east_m)?;
    info.set_item("north_m", a.north_m)?;
    info.set_item("yaw_deg", a.yaw_deg)?;
    info.set_item("sigma_east_m", a.sigma_east_m)?;
    info.set_item("sigma_north_m", a.sigma_north_m)?;
    info.set_item("sigma_yaw_deg", a.sigma_yaw_deg)?;
    info.set_item("score", a.score)?;
    info.set_item("runner_up", a.runner_up)?;
    info.set_item("separation", a.separation)?;
    info.set_item("samples", a.samples)?;
    info.set_item("zoom", a.zoom)?;
    info.set_item("pixel_m", a.pixel_m)?;
    info.set_item("matched_cell_m", a.matched_cell_m)?;
    info.set_item("coarse_only", a.coarse_only)?;
    info.set_item("warnings", PyList::new(py, &result.warnings)?)?;
    let mut csv = Vec::new();
    tiepoint_core::pairs::write_pairs_csv_to(&mut csv, &result.pairs).map_err(error)?;
    info.set_item("pairs_csv", String::from_utf8_lossy(&csv).into_owned())?;
    Ok((Calibration::of(result.fitted.document), info))
}

/// The survey's features found in a capture from a few pairs (see `tiepoint.autopair`): a
/// dict with every pair (given and found) as `pairs_csv` and what was found, as
/// `tiepoint autopair --json` prints it.
#[pyfunction]
#[pyo3(signature = (path, *, pairs, survey, start=None, stop=None, min_confidence=tiepoint_pick::autopair::DEFAULT_MIN_CONFIDENCE, fit_model="rigid", model=None, laser_table=None, port=None, ros=false, metadata=None, topic=None))]
// The arguments are Python's keywords.
#[allow(clippy::too_many_arguments)]
fn autopair<'py>(
    py: Python<'py>,
    path: PathBuf,
    pairs: PathBuf,
    survey: PathBuf,
    start: Option<usize>,
    stop: Option<usize>,
    min_confidence: f64,
    fit_model: &str,
    model: Option<&str>,
    laser_table: Option<PathBuf>,
    port: Option<u16>,
    ros: bool,
    metadata: Option<PathBuf>,
    topic: Option<String>,
) -> PyResult<Bound<'py, PyDict>> {
    use tiepoint_pick::autopair::{MAX_ROUNDS, Proposal, SEARCH_FRAMES, autopair, search_points};
    if !(0.0..=1.0).contains(&min_confidence) {
        return Err(TiepointError::new_err(format!(
            "min_confidence={min_confidence} is not between 0 and 1"
        )));
    }
    let fit_model_parsed = Model::parse(fit_model).ok_or_else(|| {
        TiepointError::new_err(format!(
            "unknown fit_model `{fit_model}`; choose rigid, similarity, affine or horizontal"
        ))
    })?;
    let (given, surveyed) = py
        .detach(|| -> anyhow::Result<_> {
            Ok((
                tiepoint_core::pairs::read_pairs_csv(&pairs)?,
                tiepoint_core::pairs::read_pairs_csv(&survey)?,
            ))
        })
        .map_err(error)?;
    let choices = choices(model, laser_table, port, ros, metadata, topic)?;
    let (mut source, options, _) = open_source(py, &path, &choices)?;
    let count = source.frame_count();
    let name = path.display().to_string();
    // As `tiepoint autopair --frames`: the first ten by default, else the range given,
    // which must lie within the capture.
    let (from, to) = match (start, stop) {
        (None, None) => (0, count.min(SEARCH_FRAMES)),
        (a, b) => (a.unwrap_or(0), b.unwrap_or(count)),
    };
    if from >= to || to > count {
        return Err(TiepointError::new_err(format!(
            "{name}: frames {from}..{to} are not within its {count} frames (0..{count})"
        )));
    }
    let out = py
        .detach(|| -> anyhow::Result<_> {
            let points = search_points(&mut source, from..to, &options.decode)
                .map_err(|e| anyhow::anyhow!("{name}, {e}"))?;
            let fit = tiepoint_core::calibrate::CalibrateOptions::new(fit_model_parsed);
            autopair(&points, &given, &surveyed, &fit, min_confidence, MAX_ROUNDS).map_err(|e| {
                anyhow::anyhow!(
                    "{}: the pairs cannot be fitted to search from: {e}",
                    pairs.display()
                )
            })
        })
        .map_err(error)?;
    let proposal = |p: &Proposal| -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("id", &p.pair.id)?;
        d.set_item("label", &p.pair.label)?;
        d.set_item("lidar_m", p.pair.point_in_lidar)?;
        d.set_item("confidence", p.confidence)?;
        d.set_item("offset_m", p.offset_m)?;
        d.set_item("predicted_sigma_m", p.predicted_sigma_m)?;
        d.set_item("search_radius_m", p.search_radius_m)?;
        d.set_item("rival_offset_m", p.rival_offset_m)?;
        d.set_item("loo_gain_m", p.loo_gain_m)?;
        d.set_item("snap", p.mode.name())?;
        d.set_item("how", &p.how)?;
        Ok(d)
    };
    let list = |ps: &[Proposal]| -> PyResult<Bound<'py, PyList>> {
        PyList::new(py, ps.iter().map(proposal).collect::<PyResult<Vec<_>>>()?)
    };
    let info = PyDict::new(py);
    info.set_item("rounds", out.rounds)?;
    info.set_item("accepted", list(&out.accepted)?)?;
    info.set_item("below_confidence", list(&out.below)?)?;
    let misses = PyList::empty(py);
    for m in &out.misses {
        let d = PyDict::new(py);
        d.set_item("id", &m.id)?;
        d.set_item("why", &m.why)?;
        misses.append(d)?;
    }
    info.set_item("not_found", misses)?;
    let mut csv = Vec::new();
    tiepoint_core::pairs::write_pairs_csv_to(&mut csv, &out.pairs).map_err(error)?;
    info.set_item("pairs_csv", String::from_utf8_lossy(&csv).into_owned())?;
    Ok(info)
}

/// Maps a capture, a cloud or a track table through a calibration into a file (see
/// `tiepoint.apply`); the points (or rows) written.
#[pyfunction]
#[pyo3(signature = (calibration, input, output, *, start=None, stop=None, crs="wgs84", progress=None, model=None, laser_table=None, port=None, ros=false, metadata=None, topic=None))]
// The arguments are Python's keywords.
#[allow(clippy::too_many_arguments)]
fn apply(
    py: Python<'_>,
    calibration: &Calibration,
    input: PathBuf,
    output: PathBuf,
    start: Option<usize>,
    stop: Option<usize>,
    crs: &str,
    progress: Option<Bound<'_, PyAny>>,
    model: Option<&str>,
    laser_table: Option<PathBuf>,
    port: Option<u16>,
    ros: bool,
    metadata: Option<PathBuf>,
    topic: Option<String>,
) -> PyResult<u64> {
    let crs = crs_of(crs)?;
    let mapper = Mapper::new(&calibration.doc, crs);
    let ext = output_extension(&output).map_err(error)?;
    let in_ext = input
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let choices = choices(model, laser_table, port, ros, metadata, topic)?;
    if in_ext == "csv" || in_ext == "txt" {
        if ext != "csv" {
            return Err(TiepointError::new_err(
                "a CSV table maps to a CSV table: give an output ending in .csv",
            ));
        }
        if start.is_some() || stop.is_some() || choices.any() {
            return Err(TiepointError::new_err(format!(
                "{} is a table: frames and capture options (model, laser_table, port, ros, \
                 metadata, topic) are for captures",
                input.display()
            )));
        }
        let t = py
            .detach(|| map_table(&input, &output, &mapper))
            .map_err(error)?;
        if let Some(w) = t.skipped_sentence(&input) {
            warn(py, &w)?;
        }
        return Ok(t.rows);
    }
    let (mut source, options, warnings) = open_source(py, &input, &choices)?;
    for w in &warnings {
        warn(py, &format!("{}: {w}", input.display()))?;
    }
    let frames = source.frame_count();
    let (a, b) = (start.unwrap_or(0), stop.unwrap_or(frames));
    if a >= b || b > frames {
        return Err(TiepointError::new_err(format!(
            "frames {a}..{b}: {} has frames 0..{frames}",
            input.display()
        )));
    }
    let progress = progress.map(|p| p.unbind());
    let mut stopped = None;
    let total = py.detach(|| {
        map_frames_to_file(
            &mut source,
            a..b,
            &options.decode,
            &mapper,
            &calibration.doc,
            &output,
            &mut |k, points| {
                Python::attach(|py| {
                    let result = py.check_signals().and_then(|()| match &progress {
                        Some(f) => f.call1(py, (k, points)).map(|_| ()),
                        None => Ok(()),
                    });
                    match result {
                        Ok(()) => ControlFlow::Continue(()),
                        Err(e) => {
                            stopped = Some(e);
                            ControlFlow::Break(())
                        }
                    }
                })
            },
        )
    });
    if let Some(e) = stopped {
        return Err(e);
    }
    let total = total.map_err(error)?;
    for w in source.read_warnings() {
        warn(py, &format!("{}: {w}", input.display()))?;
    }
    Ok(total)
}

/// A Python `UserWarning` (what indexing found, options not used).
fn warn(py: Python<'_>, message: &str) -> PyResult<()> {
    let warnings = py.import("warnings")?;
    warnings.call_method1("warn", (message,))?;
    Ok(())
}

#[pymodule]
fn _tiepoint(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("TiepointError", m.py().get_type::<TiepointError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<Source>()?;
    m.add_class::<Calibration>()?;
    m.add_function(wrap_pyfunction!(open, m)?)?;
    m.add_function(wrap_pyfunction!(fit, m)?)?;
    m.add_function(wrap_pyfunction!(align, m)?)?;
    m.add_function(wrap_pyfunction!(autopair, m)?)?;
    m.add_function(wrap_pyfunction!(apply, m)?)?;
    Ok(())
}
