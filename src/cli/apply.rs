//! `tiepoint apply`: data mapping, every LiDAR point (or track point) to WGS 84 longitude,
//! latitude and ellipsoidal height — or to the local ENU frame or UTM.

use std::io::{BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use nalgebra::Vector3;
use nalgebra::{Matrix4, Point3};
use tiepoint_cloud::formats::las_writer::{LasPoint, LasVlr, LasWriter};
use tiepoint_cloud::formats::push_fixed;
use tiepoint_cloud::{CloudSource, PointCloud};
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::geodesy::{LocalFrame, QuadraticSeries, UtmZone};

use super::cloud_args::open_with_progress;
use super::export::read_calibration;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum OutputCrs {
    /// Longitude, latitude (degrees) and ellipsoidal height (m): EPSG:4979.
    Wgs84,
    /// East, North, Up metres in the calibration's local frame (its origin).
    Enu,
    /// UTM easting/northing (zone of the calibration origin) and ellipsoidal height.
    Utm,
}

#[derive(Args, Debug)]
pub struct ApplyArgs {
    /// The calibration document (`tiepoint fit -o`).
    #[arg(long)]
    pub calib: PathBuf,
    /// A capture, a cloud, or a CSV table with x, y, z columns (object tracks).
    pub input: PathBuf,
    /// Frames of a capture, e.g. 10..20 (end excluded), 5.. or ..3; default all.
    #[arg(long)]
    pub frames: Option<String>,
    /// Output: .csv, .las or .laz.
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    #[arg(long, value_enum, default_value = "wgs84")]
    pub crs: OutputCrs,
}

/// Points mapped and written per step.
const CHUNK: usize = 1 << 18;

/// OGC WKT 2 of EPSG:4979 (as PROJ writes it), for the LAS CRS record.
const EPSG_4979_WKT: &str = r#"GEOGCRS["WGS 84",DATUM["World Geodetic System 1984",ELLIPSOID["WGS 84",6378137,298.257223563,LENGTHUNIT["metre",1]]],PRIMEM["Greenwich",0,ANGLEUNIT["degree",0.0174532925199433]],CS[ellipsoidal,3],AXIS["geodetic latitude (Lat)",north,ORDER[1],ANGLEUNIT["degree",0.0174532925199433]],AXIS["geodetic longitude (Lon)",east,ORDER[2],ANGLEUNIT["degree",0.0174532925199433]],AXIS["ellipsoidal height (h)",up,ORDER[3],LENGTHUNIT["metre",1]],ID["EPSG",4979]]"#;

/// Maps LiDAR coordinates to the chosen output coordinates: LiDAR → ENU by the calibration,
/// then ENU → output by a second-order series near the origin (sub-micrometre, see
/// `QuadraticSeries`) or the exact conversion farther out.
pub struct Mapper {
    crs: OutputCrs,
    enu_from_lidar: Matrix4<f64>,
    frame: LocalFrame,
    utm: UtmZone,
    series: Option<QuadraticSeries>,
}

impl Mapper {
    pub fn new(doc: &CalibrationDocument, crs: OutputCrs) -> Self {
        let frame = LocalFrame::new(doc.origin);
        let utm = UtmZone::of(doc.origin.lat_deg, doc.origin.lon_deg);
        let geo = QuadraticSeries::geodetic_about(&frame);
        let series = match crs {
            OutputCrs::Enu => None,
            OutputCrs::Wgs84 => Some(geo),
            OutputCrs::Utm => Some(QuadraticSeries::fit(
                |p| Self::exact_utm(&frame, &utm, p),
                geo.radius_m(),
            )),
        };
        Self {
            crs,
            enu_from_lidar: doc.enu_from_lidar_matrix(),
            frame,
            utm,
            series,
        }
    }

    fn exact_utm(frame: &LocalFrame, utm: &UtmZone, enu: &Vector3<f64>) -> [f64; 3] {
        let g = frame.reverse(enu);
        let (e, n) = utm.forward(g.lat_deg, g.lon_deg);
        [e, n, g.h_m]
    }

    pub fn columns(&self) -> [&'static str; 3] {
        match self.crs {
            OutputCrs::Wgs84 => ["lon_deg", "lat_deg", "h_m"],
            OutputCrs::Enu => ["e_m", "n_m", "u_m"],
            OutputCrs::Utm => ["easting_m", "northing_m", "h_m"],
        }
    }

    pub fn map(&self, p: [f64; 3]) -> [f64; 3] {
        let enu = self
            .enu_from_lidar
            .transform_point(&Point3::new(p[0], p[1], p[2]))
            .coords;
        match self.crs {
            OutputCrs::Enu => enu.into(),
            OutputCrs::Wgs84 => match self.series.as_ref().and_then(|s| s.eval(&enu)) {
                Some([lat, lon, h]) => [lon, lat, h],
                None => {
                    let g = self.frame.reverse(&enu);
                    [g.lon_deg, g.lat_deg, g.h_m]
                }
            },
            OutputCrs::Utm => self
                .series
                .as_ref()
                .and_then(|s| s.eval(&enu))
                .unwrap_or_else(|| Self::exact_utm(&self.frame, &self.utm, &enu)),
        }
    }

    /// Maps points `range` of a cloud into `out`, on every core.
    pub fn map_range(
        &self,
        cloud: &PointCloud,
        range: std::ops::Range<usize>,
        out: &mut Vec<[f64; 3]>,
    ) {
        let n = range.len();
        out.resize(n, [0.0; 3]);
        let threads = std::thread::available_parallelism()
            .map_or(1, |t| t.get())
            .clamp(1, 8);
        let chunk = n.div_ceil(threads).max(4096);
        std::thread::scope(|s| {
            for (k, part) in out.chunks_mut(chunk).enumerate() {
                let start = range.start + k * chunk;
                s.spawn(move || {
                    for (i, o) in part.iter_mut().enumerate() {
                        *o = self.map(cloud.position_f64(start + i));
                    }
                });
            }
        });
    }

    fn wkt(&self) -> Option<String> {
        match self.crs {
            OutputCrs::Wgs84 => Some(EPSG_4979_WKT.to_string()),
            OutputCrs::Utm => Some(self.utm.wkt()),
            OutputCrs::Enu => None,
        }
    }
}

fn parse_range(s: &str, frames: usize) -> anyhow::Result<std::ops::Range<usize>> {
    let bad = || anyhow::anyhow!("--frames `{s}`: write A..B (B excluded), A.. or ..B");
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let a: usize = if a.is_empty() {
        0
    } else {
        a.trim().parse().map_err(|_| bad())?
    };
    let b: usize = if b.is_empty() {
        frames
    } else {
        b.trim().parse().map_err(|_| bad())?
    };
    if a >= b || b > frames {
        bail!("--frames {a}..{b}: the input has frames 0..{frames}");
    }
    Ok(a..b)
}

pub fn run(args: &ApplyArgs) -> anyhow::Result<()> {
    let doc = read_calibration(&args.calib)?;
    let mapper = Mapper::new(&doc, args.crs);
    let ext = args
        .output
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if !matches!(ext.as_str(), "csv" | "las" | "laz") {
        bail!(
            "{}: the output extension must be .csv, .las or .laz",
            args.output.display()
        );
    }
    let in_ext = args
        .input
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if in_ext == "csv" || in_ext == "txt" {
        if ext != "csv" {
            bail!("a CSV table maps to a CSV table: give -o OUT.csv");
        }
        let n = map_table(&args.input, &args.output, &mapper)?;
        eprintln!("{n} rows mapped to {}", args.output.display());
        return Ok(());
    }
    let options = tiepoint_cloud::OpenOptions::default();
    let mut source = open_with_progress(&args.input, &options)?;
    let range = match &args.frames {
        Some(r) => parse_range(r, source.frame_count())?,
        None => 0..source.frame_count(),
    };
    let tmp = partial_path(&args.output);
    let result = (|| -> anyhow::Result<u64> {
        let mut sink = Sink::create(&tmp, &ext, &mapper, &doc)?;
        let many = range.len() > 1;
        let started = std::time::Instant::now();
        let mut total = 0u64;
        for k in range.clone() {
            let cloud = source.frame(k, &options.decode)?;
            // In chunks: a reused buffer instead of a mapped copy of the whole cloud.
            let mut mapped = Vec::new();
            for range in (0..cloud.len())
                .step_by(CHUNK)
                .map(|a| a..(a + CHUNK).min(cloud.len()))
            {
                mapper.map_range(&cloud, range.clone(), &mut mapped);
                sink.write(&cloud, range, &mapped, k, mapper.crs)?;
            }
            total += cloud.len() as u64;
            if many {
                eprint!(
                    "\rmapping frame {k} of {}..{}: {total} points, {:.1} s",
                    range.start,
                    range.end,
                    started.elapsed().as_secs_f64()
                );
            }
        }
        if many {
            eprintln!();
        }
        sink.finish()?;
        Ok(total)
    })();
    match result {
        Ok(total) => {
            std::fs::rename(&tmp, &args.output)
                .with_context(|| format!("cannot write {}", args.output.display()))?;
            let what = if matches!(source, CloudSource::Capture { .. }) {
                format!("{} frames, ", range.len())
            } else {
                String::new()
            };
            eprintln!("{what}{total} points mapped to {}", args.output.display());
            Ok(())
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

fn partial_path(out: &Path) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    out.with_file_name(format!(
        ".{name}.partial.{}",
        out.extension()
            .map(|e| e.to_string_lossy().to_string())
            .unwrap_or_default()
    ))
}

enum Sink {
    Csv(BufWriter<std::fs::File>),
    Las(LasWriter),
    Laz(Box<las::Writer<BufWriter<std::fs::File>>>),
}

impl Sink {
    fn create(
        path: &Path,
        ext: &str,
        mapper: &Mapper,
        doc: &CalibrationDocument,
    ) -> anyhow::Result<Self> {
        let fail = || format!("cannot write {}", path.display());
        if ext == "csv" {
            let mut w = BufWriter::new(std::fs::File::create(path).with_context(fail)?);
            let c = mapper.columns();
            writeln!(
                w,
                "{},{},{},x,y,z,intensity,ring,azimuth_deg,time_us,return,frame",
                c[0], c[1], c[2]
            )?;
            return Ok(Self::Csv(w));
        }
        let (sx, sz) = match mapper.crs {
            OutputCrs::Wgs84 => (1e-7, 1e-3),
            _ => (1e-3, 1e-3),
        };
        let o = mapper.map([0.0; 3]); // the sensor: a good offset
        let off = |v: f64, s: f64| (v / (s * 1e4)).round() * s * 1e4;
        let scale = [sx, sx, sz];
        let offset = [off(o[0], sx), off(o[1], sx), off(o[2], sz)];
        let note = format!(
            "tiepoint {} calibration ({}); origin lat {} lon {} h {}; heights ellipsoidal",
            doc.model.as_str(),
            doc.generator,
            doc.origin.lat_deg,
            doc.origin.lon_deg,
            doc.origin.h_m
        );
        let wkt = mapper.wkt();
        if ext == "las" {
            let mut vlrs = Vec::new();
            if let Some(wkt) = &wkt {
                let mut data = wkt.clone().into_bytes();
                data.push(0);
                vlrs.push(LasVlr {
                    user_id: "LASF_Projection",
                    record_id: 2112,
                    description: "OGC WKT",
                    data,
                });
            }
            vlrs.push(LasVlr {
                user_id: "tiepoint",
                record_id: 1,
                description: "calibration",
                data: note.into_bytes(),
            });
            let w = LasWriter::create(path, scale, offset, vlrs, wkt.is_some(), "tiepoint apply")
                .with_context(fail)?;
            return Ok(Self::Las(w));
        }
        let mut b = las::Builder::from((1, 4));
        b.point_format = las::point::Format::new(6)?;
        b.transforms = las::Vector {
            x: las::Transform {
                scale: scale[0],
                offset: offset[0],
            },
            y: las::Transform {
                scale: scale[1],
                offset: offset[1],
            },
            z: las::Transform {
                scale: scale[2],
                offset: offset[2],
            },
        };
        b.generating_software = "tiepoint apply".into();
        b.system_identifier = "tiepoint".into();
        if let Some(wkt) = wkt {
            let mut data = wkt.into_bytes();
            data.push(0);
            b.vlrs.push(las::Vlr {
                user_id: "LASF_Projection".into(),
                record_id: 2112,
                description: "OGC WKT".into(),
                data,
            });
            b.has_wkt_crs = true;
        }
        b.vlrs.push(las::Vlr {
            user_id: "tiepoint".into(),
            record_id: 1,
            description: "calibration".into(),
            data: note.into_bytes(),
        });
        let header = b.into_header()?;
        // from_path: the .laz extension selects LAZ compression.
        let w = las::Writer::from_path(path, header).with_context(fail)?;
        Ok(Self::Laz(Box::new(w)))
    }

    /// Writes points `range` of `cloud`, whose mapped coordinates are `mapped`.
    fn write(
        &mut self,
        cloud: &PointCloud,
        range: std::ops::Range<usize>,
        mapped: &[[f64; 3]],
        frame: usize,
        self_crs: OutputCrs,
    ) -> anyhow::Result<()> {
        let start = cloud.meta.start_time_us.unwrap_or(0) as f64;
        match self {
            Sink::Csv(w) => {
                let mut line = String::with_capacity(1 << 16);
                let decimals = if matches!(self_crs, OutputCrs::Wgs84) {
                    9
                } else {
                    4
                };
                for (j, m) in mapped.iter().enumerate() {
                    use std::fmt::Write as _;
                    let i = range.start + j;
                    let p = cloud.position_f64(i);
                    push_fixed(&mut line, m[0], decimals);
                    line.push(',');
                    push_fixed(&mut line, m[1], decimals);
                    line.push(',');
                    push_fixed(&mut line, m[2], 4);
                    for v in p {
                        line.push(',');
                        push_fixed(&mut line, v, 4);
                    }
                    line.push(',');
                    if let Some(v) = &cloud.intensity {
                        let _ = write!(line, "{}", v[i]);
                    }
                    line.push(',');
                    if let Some(v) = &cloud.ring {
                        let _ = write!(line, "{}", v[i]);
                    }
                    line.push(',');
                    if let Some(v) = &cloud.azimuth_deg {
                        push_fixed(&mut line, f64::from(v[i]), 3);
                    }
                    line.push(',');
                    if let Some(v) = &cloud.time_offset_us {
                        push_fixed(&mut line, start + f64::from(v[i]), 1);
                    }
                    line.push(',');
                    if let Some(v) = &cloud.return_type {
                        let _ = write!(line, "{}", v[i].code());
                    }
                    let _ = writeln!(line, ",{frame}");
                    if line.len() > (1 << 16) - 256 {
                        w.write_all(line.as_bytes())?;
                        line.clear();
                    }
                }
                w.write_all(line.as_bytes())?;
            }
            Sink::Las(w) => {
                for (j, m) in mapped.iter().enumerate() {
                    let i = range.start + j;
                    w.write(&LasPoint {
                        xyz: *m,
                        intensity: cloud
                            .intensity
                            .as_ref()
                            .map_or(0, |v| v[i].clamp(0.0, 65535.0) as u16),
                        user_data: cloud.ring.as_ref().map_or(0, |r| r[i].min(255) as u8),
                        point_source_id: frame.min(65535) as u16,
                        gps_time: cloud
                            .time_offset_us
                            .as_ref()
                            .map_or(0.0, |t| (start + f64::from(t[i])) * 1e-6),
                    })?;
                }
            }
            Sink::Laz(w) => {
                for (j, m) in mapped.iter().enumerate() {
                    let i = range.start + j;
                    let point = las::Point {
                        x: m[0],
                        y: m[1],
                        z: m[2],
                        intensity: cloud
                            .intensity
                            .as_ref()
                            .map_or(0, |v| v[i].clamp(0.0, 65535.0) as u16),
                        user_data: cloud.ring.as_ref().map_or(0, |r| r[i].min(255) as u8),
                        point_source_id: frame.min(65535) as u16,
                        gps_time: Some(
                            cloud
                                .time_offset_us
                                .as_ref()
                                .map_or(0.0, |t| (start + f64::from(t[i])) * 1e-6),
                        ),
                        return_number: 1,
                        number_of_returns: 1,
                        ..Default::default()
                    };
                    w.write_point(point)?;
                }
            }
        }
        Ok(())
    }

    fn finish(self) -> anyhow::Result<()> {
        match self {
            Sink::Csv(mut w) => w.flush()?,
            Sink::Las(w) => w.finish()?,
            Sink::Laz(mut w) => w.close()?,
        }
        Ok(())
    }
}

/// Tracks and other tables: every row keeps its columns and gains the mapped three; x, y, z
/// (or VeloView's Points:0..2) are the LiDAR coordinates. Streams row by row.
fn map_table(input: &Path, output: &Path, mapper: &Mapper) -> anyhow::Result<u64> {
    let file =
        std::fs::File::open(input).with_context(|| format!("cannot read {}", input.display()))?;
    let mut lines = std::io::BufReader::new(file).lines();
    let header = loop {
        match lines.next() {
            Some(l) => {
                let l = l.with_context(|| format!("cannot read {}", input.display()))?;
                if !l.trim().is_empty() && !l.starts_with('#') {
                    break l;
                }
            }
            None => bail!("{}: the table is empty", input.display()),
        }
    };
    let names: Vec<String> = header
        .split(',')
        .map(|h| h.trim().trim_matches('"').to_ascii_lowercase())
        .collect();
    let col = |c: &[&str]| names.iter().position(|n| c.contains(&n.as_str()));
    let (Some(ix), Some(iy), Some(iz)) = (
        col(&["x", "points:0", "points_m_xyz:0", "x_m"]),
        col(&["y", "points:1", "points_m_xyz:1", "y_m"]),
        col(&["z", "points:2", "points_m_xyz:2", "z_m"]),
    ) else {
        bail!(
            "{}, line 1: no x, y, z columns in `{header}`",
            input.display()
        );
    };
    let tmp = partial_path(output);
    let result = (|| -> anyhow::Result<u64> {
        let mut w = BufWriter::new(
            std::fs::File::create(&tmp)
                .with_context(|| format!("cannot write {}", output.display()))?,
        );
        let c = mapper.columns();
        writeln!(w, "{header},{},{},{}", c[0], c[1], c[2])?;
        let mut n = 0u64;
        for (k, line) in lines.enumerate() {
            let line = line?;
            if line.trim().is_empty() || line.starts_with('#') {
                continue;
            }
            let f: Vec<&str> = line.split(',').collect();
            let num = |i: usize| -> anyhow::Result<f64> {
                let s = f.get(i).map(|s| s.trim().trim_matches('"')).unwrap_or("");
                s.parse().map_err(|_| {
                    anyhow::anyhow!(
                        "{}, line {}: column `{}` must be a number, found `{s}`",
                        input.display(),
                        k + 2,
                        names[i]
                    )
                })
            };
            let m = mapper.map([num(ix)?, num(iy)?, num(iz)?]);
            let mut out = line;
            let decimals = if mapper.crs == OutputCrs::Wgs84 { 9 } else { 4 };
            out.push(',');
            push_fixed(&mut out, m[0], decimals);
            out.push(',');
            push_fixed(&mut out, m[1], decimals);
            out.push(',');
            push_fixed(&mut out, m[2], 4);
            out.push('\n');
            w.write_all(out.as_bytes())?;
            n += 1;
        }
        w.flush()?;
        Ok(n)
    })();
    match result {
        Ok(n) => {
            std::fs::rename(&tmp, output)
                .with_context(|| format!("cannot write {}", output.display()))?;
            Ok(n)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}
