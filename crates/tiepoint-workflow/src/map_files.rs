//! Writing mapped points: chunked, parallel mapping of clouds and captures into CSV, LAS,
//! LAZ or GeoParquet, and row-by-row mapping of track tables. Shared by `tiepoint apply` and the app.

use std::io::{BufRead, BufWriter, Write};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use tiepoint_cloud::formats::las::{LasFile, close_las_writer, create_las_writer};
use tiepoint_cloud::formats::las_writer::{LasEncoder, LasPoint, LasRecords, LasVlr, LasWriter};
use tiepoint_cloud::formats::push_fixed;
use tiepoint_cloud::live::interrupt;
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{CloudSource, PointCloud};
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::io::{PendingFile, PublishError, remove_stale_temps};
use tiepoint_core::mapping::{Mapper, OutputCrs};

use crate::geoparquet::{GeoParquetWriter, ParquetPart};

/// Points mapped and written per step.
const CHUNK: usize = 1 << 18;

/// Bytes written between syncs of a big output, made while writing goes on.
const SYNC_EVERY_BYTES: usize = 16 << 20;

/// Points a worker maps and encodes at a time (a chunk is split into these).
const PART: usize = 1 << 14;

/// Decimals of mapped longitude and latitude: 1e-9° (0.1 mm on the ground), below what
/// the PROJ check in `tests/consumers` tolerates (2e-9°).
pub const DEGREE_DECIMALS: u32 = 9;
/// Decimals of mapped metres (heights, ENU and UTM coordinates): 0.1 mm.
pub const METRE_DECIMALS: u32 = 4;

/// Appends one mapped point as CSV fields, `A,B,C` (no separator before or after): in
/// WGS 84 longitude and latitude to [`DEGREE_DECIMALS`] and the height to
/// [`METRE_DECIMALS`]; in ENU or UTM all three in metres to [`METRE_DECIMALS`]. The one
/// format of every mapped CSV, clouds, captures and track tables alike.
pub fn push_mapped(line: &mut String, mapped: [f64; 3], crs: OutputCrs) {
    let horizontal = if crs == OutputCrs::Wgs84 {
        DEGREE_DECIMALS
    } else {
        METRE_DECIMALS
    };
    push_fixed(line, mapped[0], horizontal);
    line.push(',');
    push_fixed(line, mapped[1], horizontal);
    line.push(',');
    push_fixed(line, mapped[2], METRE_DECIMALS);
}

/// The tag of `apply`'s partial files: `.NAME.partial-PID-N-NONCE.EXT` beside the output.
const PARTIAL: &str = "partial";

/// How long a partial file must have been left alone before it is removed where the system
/// cannot tell whether its writer (the pid in its name) still runs, and for the unnamed
/// partial files older versions left; where it can tell, a dead writer's file goes at once.
const STALE_PARTIAL: std::time::Duration = std::time::Duration::from_secs(60);

/// Runs `write(partial)` on a partial file beside `output` (a name no other run or call has)
/// and publishes it as `output` when it succeeds; on any error, interruption (SIGINT, SIGTERM,
/// SIGHUP, a closed pipe) or cancel the partial file is removed and `output` is left as it
/// was. If another process wrote `output` while this one was writing, this run's result is
/// not published and the error says so: of two runs to one output, the first to finish
/// wins and the other fails. First removes partial files beside `output` that runs killed
/// before (their pid no longer running), with a note on stderr.
pub fn via_partial<T>(
    output: &Path,
    write: impl FnOnce(&Path) -> anyhow::Result<T>,
) -> anyhow::Result<T> {
    remove_stale_partials(output);
    let (pending, file) = PendingFile::beside(output, PARTIAL)
        .with_context(|| format!("cannot write {}", output.display()))?;
    drop(file); // the writers open it by name
    let v = write(pending.temp_path()).with_context(|| {
        format!(
            "{} was not written (its partial file was removed)",
            output.display()
        )
    })?;
    pending.publish().map_err(|e| match e {
        PublishError::Replaced { .. } => anyhow::Error::new(e),
        PublishError::Io(e) => {
            anyhow::Error::new(e).context(format!("cannot write {}", output.display()))
        }
    })?;
    Ok(v)
}

/// Removes the partial files of runs that were killed (`kill -9`, a crash, a power cut)
/// beside `output`, and the unnamed ones older versions left, saying so on stderr.
fn remove_stale_partials(output: &Path) {
    let mut stderr = std::io::stderr();
    for s in remove_stale_temps(output, PARTIAL, STALE_PARTIAL) {
        let _ = writeln!(
            stderr,
            "note: removed {} ({:.1} MB), a partial output of process {} that is no longer \
             running",
            s.path.display(),
            s.bytes as f64 / 1e6,
            s.pid
        );
    }
    // Before names carried the pid: `.NAME.partial.EXT`, removed when untouched for a minute.
    let legacy = legacy_partial_path(output);
    if let Ok(meta) = std::fs::metadata(&legacy) {
        let idle = meta
            .modified()
            .ok()
            .and_then(|m| m.elapsed().ok())
            .unwrap_or_default();
        if meta.is_file() && idle >= STALE_PARTIAL && std::fs::remove_file(&legacy).is_ok() {
            let _ = writeln!(
                stderr,
                "note: removed {} ({:.1} MB), a partial output an earlier run left",
                legacy.display(),
                meta.len() as f64 / 1e6
            );
        }
    }
}

/// The output's extension, if it is one `apply` writes.
pub fn output_extension(output: &Path) -> anyhow::Result<String> {
    let ext = output
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if !matches!(ext.as_str(), "csv" | "las" | "laz" | "parquet") {
        bail!(
            "{}: the output extension must be .csv, .las, .laz or .parquet",
            output.display()
        );
    }
    Ok(ext)
}

/// Point `i` of a cloud as a LAS record: mapped coordinates, intensity, ring in user data,
/// frame in point source id, UTC time in seconds as GPS time.
#[inline(always)]
fn las_point(
    cloud: &PointCloud,
    i: usize,
    mapped: [f64; 3],
    frame: usize,
    start_us: f64,
) -> LasPoint {
    LasPoint {
        xyz: mapped,
        intensity: cloud
            .intensity
            .as_ref()
            .map_or(0, |v| v[i].clamp(0.0, 65535.0) as u16),
        user_data: cloud.ring.as_ref().map_or(0, |r| r[i].min(255) as u8),
        point_source_id: frame.min(65535) as u16,
        gps_time: cloud
            .time_offset_us
            .as_ref()
            .map_or(0.0, |t| (start_us + f64::from(t[i])) * 1e-6),
    }
}

/// Maps frames `range` of `source` into `output` (.csv, .las, .laz or .parquet), atomically: a partial
/// file beside it, renamed when complete, removed on error or cancel. `progress(frame,
/// points so far)` is called after each chunk and each frame; `Break` cancels.
///
/// Three stages overlap: a thread reads (and decodes) chunks, the calling thread maps and
/// encodes each chunk on every core, a thread writes the encoded bytes in order. Memory
/// stays bounded by a few chunks.
pub fn map_frames_to_file(
    source: &mut CloudSource,
    range: std::ops::Range<usize>,
    decode: &DecodeOptions,
    mapper: &Mapper,
    doc: &CalibrationDocument,
    output: &Path,
    progress: &mut dyn FnMut(usize, u64) -> ControlFlow<()>,
) -> anyhow::Result<u64> {
    let ext = output_extension(output)?;
    via_partial(output, |tmp| {
        let sink = Sink::create(tmp, &ext, mapper, doc)?;
        let encoder = sink.encoder(mapper.crs);
        std::thread::scope(|s| {
            let (chunk_tx, chunks) = std::sync::mpsc::sync_channel::<Read>(1);
            let (encoded_tx, encoded) = std::sync::mpsc::sync_channel::<Vec<Encoded>>(2);
            let reader = s.spawn(move || read_chunks(source, range, decode, &chunk_tx));
            // The disk writes while the rest is mapped: another thread syncs what has been
            // written every SYNC_EVERY_BYTES, so the final sync has little left to wait for.
            let (sync_tx, sync_rx) = std::sync::mpsc::sync_channel::<()>(1);
            let handle = sink.file_handle()?;
            let syncer = s.spawn(move || -> std::io::Result<()> {
                if let Some(file) = handle {
                    for () in sync_rx {
                        file.sync_data()?;
                    }
                }
                Ok(())
            });
            let writer = s.spawn(move || -> anyhow::Result<Sink> {
                let mut sink = sink;
                let mut unsynced = 0;
                for parts in encoded {
                    for part in parts {
                        unsynced += sink.append(part)?;
                    }
                    if unsynced >= SYNC_EVERY_BYTES {
                        sink.flush()?;
                        // A sync still running takes these bytes too: no need to queue one.
                        let _ = sync_tx.try_send(());
                        unsynced = 0;
                    }
                }
                Ok(sink)
            });
            let mapped = map_chunks(&chunks, &encoded_tx, &encoder, mapper, progress);
            // Hung up on, the reader stops at its next chunk and the writer after the last.
            drop(chunks);
            drop(encoded_tx);
            let sink = writer
                .join()
                .unwrap_or_else(|_| Err(anyhow::anyhow!("the writing thread failed")));
            // The writer is done, so the syncer's channel is closed and it ends.
            syncer
                .join()
                .unwrap_or_else(|_| Err(std::io::Error::other("the syncing thread failed")))
                .context("cannot write the output to the disk")?;
            // A reader that panicked closed its channel as if it were done: not a result.
            let read = reader.join();
            // A write error is the cause when mapping stopped because the writer hung up;
            // a failed or cancelled run is not finished (no header, no fsync) but removed.
            let sink = sink?;
            let total = mapped?;
            if read.is_err() {
                bail!("reading the input failed unexpectedly (an internal error)");
            }
            sink.finish()?;
            Ok(total)
        })
    })
}

/// What the reading thread hands on: a chunk of frame `k`, the end of frame `k`, or why
/// reading stopped.
enum Read {
    Chunk(usize, Box<PointCloud>),
    FrameEnd(usize),
    Failed(anyhow::Error),
}

/// Reads frames `range` chunk by chunk into `out` until done, failed or hung up on.
fn read_chunks(
    source: &mut CloudSource,
    range: std::ops::Range<usize>,
    decode: &DecodeOptions,
    out: &std::sync::mpsc::SyncSender<Read>,
) {
    for k in range {
        // A cloud file is streamed from its reader chunk by chunk (a capture's frame is
        // one chunk).
        let mut chunks = match source.chunks(k, decode, CHUNK) {
            Ok(c) => c,
            Err(e) => {
                let _ = out.send(Read::Failed(e.into()));
                return;
            }
        };
        loop {
            let item = match chunks.next_chunk() {
                Ok(Some(cloud)) => Read::Chunk(k, Box::new(cloud)),
                Ok(None) => break,
                Err(e) => Read::Failed(e.into()),
            };
            let failed = matches!(item, Read::Failed(_));
            if out.send(item).is_err() || failed {
                return;
            }
        }
        if out.send(Read::FrameEnd(k)).is_err() {
            return;
        }
    }
}

/// Maps and encodes the chunks read, in parts on every core, handing them to the writer in
/// order; the points mapped.
fn map_chunks(
    chunks: &std::sync::mpsc::Receiver<Read>,
    out: &std::sync::mpsc::SyncSender<Vec<Encoded>>,
    encoder: &Encoder,
    mapper: &Mapper,
    progress: &mut dyn FnMut(usize, u64) -> ControlFlow<()>,
) -> anyhow::Result<u64> {
    use rayon::prelude::*;
    let mut total = 0u64;
    for item in chunks {
        let k = match item {
            Read::Chunk(k, cloud) => {
                interrupt::check()?;
                let parts: Vec<std::ops::Range<usize>> = (0..cloud.len())
                    .step_by(PART)
                    .map(|a| a..(a + PART).min(cloud.len()))
                    .collect();
                let encoded: Vec<Encoded> = parts
                    .into_par_iter()
                    .map(|part| encoder.encode(&cloud, part, mapper, k))
                    .collect();
                if out.send(encoded).is_err() {
                    bail!("the writing thread stopped");
                }
                total += cloud.len() as u64;
                k
            }
            Read::FrameEnd(k) => k,
            Read::Failed(e) => return Err(e),
        };
        // Per chunk too: a single big cloud is one frame, and the window's Cancel and
        // progress must not wait for all of it.
        if progress(k, total).is_break() {
            bail!("the mapping was cancelled");
        }
    }
    Ok(total)
}

/// How a worker turns mapped points into what the output holds.
enum Encoder {
    Csv(OutputCrs),
    Las(LasEncoder),
    Laz,
    Parquet,
}

/// One part of a chunk, ready for the writer.
enum Encoded {
    Bytes(Vec<u8>),
    Las(LasRecords),
    Laz(Vec<las::Point>),
    Parquet(ParquetPart),
}

impl Encoder {
    /// Maps points `range` of frame `frame`'s chunk `cloud` and encodes them.
    fn encode(
        &self,
        cloud: &PointCloud,
        range: std::ops::Range<usize>,
        mapper: &Mapper,
        frame: usize,
    ) -> Encoded {
        let start = cloud.meta.start_time_us.unwrap_or(0) as f64;
        let map = |i: usize| mapper.map(cloud.position_f64(i));
        match self {
            Encoder::Csv(crs) => {
                let mut line = String::with_capacity(range.len() * 96);
                for i in range {
                    push_csv_row(&mut line, cloud, i, map(i), *crs, start, frame);
                }
                Encoded::Bytes(line.into_bytes())
            }
            Encoder::Las(e) => {
                let mut records = LasRecords::with_capacity(range.len());
                for i in range {
                    e.encode(&las_point(cloud, i, map(i), frame, start), &mut records);
                }
                Encoded::Las(records)
            }
            Encoder::Laz => Encoded::Laz(
                range
                    .map(|i| {
                        let p = las_point(cloud, i, map(i), frame, start);
                        las::Point {
                            x: p.xyz[0],
                            y: p.xyz[1],
                            z: p.xyz[2],
                            intensity: p.intensity,
                            user_data: p.user_data,
                            point_source_id: p.point_source_id,
                            gps_time: Some(p.gps_time),
                            return_number: 1,
                            number_of_returns: 1,
                            ..Default::default()
                        }
                    })
                    .collect(),
            ),
            Encoder::Parquet => Encoded::Parquet(ParquetPart::encode(cloud, range, mapper, frame)),
        }
    }
}

/// One CSV row of a mapped point: the mapped three, the LiDAR x, y, z and the attributes.
fn push_csv_row(
    line: &mut String,
    cloud: &PointCloud,
    i: usize,
    mapped: [f64; 3],
    crs: OutputCrs,
    start_us: f64,
    frame: usize,
) {
    use std::fmt::Write as _;
    push_mapped(line, mapped, crs);
    for v in cloud.position_f64(i) {
        line.push(',');
        push_fixed(line, v, 4);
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
        push_fixed(line, f64::from(v[i]), 3);
    }
    line.push(',');
    if let Some(v) = &cloud.time_offset_us {
        push_fixed(line, start_us + f64::from(v[i]), 1);
    }
    line.push(',');
    if let Some(v) = &cloud.return_type {
        let _ = write!(line, "{}", v[i].code());
    }
    let _ = writeln!(line, ",{frame}");
}

/// The one partial file name earlier versions used for every run.
fn legacy_partial_path(out: &Path) -> PathBuf {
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
    Las(Box<LasWriter>),
    Laz(Box<las::Writer<LasFile>>, std::path::PathBuf),
    Parquet(Box<GeoParquetWriter>),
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
        if ext == "parquet" {
            let w = GeoParquetWriter::create(path, mapper, doc).with_context(fail)?;
            return Ok(Self::Parquet(Box::new(w)));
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
            return Ok(Self::Las(Box::new(w)));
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
        // The .laz extension selects LAZ compression.
        let w = create_las_writer(path, b)?;
        Ok(Self::Laz(Box::new(w), path.to_path_buf()))
    }

    /// The encoder for this output's parts.
    fn encoder(&self, crs: OutputCrs) -> Encoder {
        match self {
            Sink::Csv(_) => Encoder::Csv(crs),
            Sink::Las(w) => Encoder::Las(w.encoder()),
            Sink::Laz(..) => Encoder::Laz,
            Sink::Parquet(_) => Encoder::Parquet,
        }
    }

    /// Writes an encoded part (made by [`Self::encoder`]'s encoder); the bytes written that
    /// [`Self::file_handle`] can sync (none for LAZ).
    fn append(&mut self, part: Encoded) -> anyhow::Result<usize> {
        Ok(match (self, part) {
            (Sink::Csv(w), Encoded::Bytes(b)) => {
                w.write_all(&b)?;
                b.len()
            }
            (Sink::Las(w), Encoded::Las(r)) => {
                w.append(&r)?;
                r.byte_len()
            }
            (Sink::Laz(w, _), Encoded::Laz(points)) => {
                for p in points {
                    w.write_point(p)?;
                }
                0
            }
            (Sink::Parquet(w), Encoded::Parquet(part)) => w.append(part)?,
            _ => bail!("an encoded part does not fit the output's format"),
        })
    }

    /// Hands what has been appended to the system (see [`LasWriter::flush`]).
    fn flush(&mut self) -> anyhow::Result<()> {
        match self {
            Sink::Csv(w) => w.flush()?,
            Sink::Las(w) => w.flush()?,
            Sink::Laz(..) => {}
            Sink::Parquet(w) => w.flush()?,
        }
        Ok(())
    }

    /// Another handle to the output file, to sync it while writing goes on; `None` for LAZ,
    /// whose writer the `las` crate owns (nothing is appended there as bytes anyway).
    fn file_handle(&self) -> anyhow::Result<Option<std::fs::File>> {
        Ok(match self {
            Sink::Csv(w) => Some(w.get_ref().try_clone()?),
            Sink::Las(w) => Some(w.file_handle()?),
            Sink::Laz(..) => None,
            Sink::Parquet(w) => Some(w.file_handle()?),
        })
    }

    fn finish(self) -> anyhow::Result<()> {
        match self {
            Sink::Csv(mut w) => w.flush()?,
            Sink::Las(w) => w.finish()?,
            Sink::Laz(w, path) => close_las_writer(*w, &path)?,
            Sink::Parquet(w) => {
                w.finish()?;
            }
        }
        Ok(())
    }
}

/// What [`map_table`] did: rows mapped, and rows left out because their x, y or z is not a
/// finite number within ±1e10 (with the first such line).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TableMapped {
    /// Rows mapped and written.
    pub rows: u64,
    /// Rows left out.
    pub skipped: u64,
    /// The first left-out row's line number (1-based, the header is line 1).
    pub first_skipped_line: Option<usize>,
}

impl TableMapped {
    /// The warning about rows left out, naming the first; `None` when none was.
    pub fn skipped_sentence(&self, input: &Path) -> Option<String> {
        let line = self.first_skipped_line.filter(|_| self.skipped > 0)?;
        Some(format!(
            "{}: {} rows (the first on line {line}) have an x, y or z that is not a finite number and were left out",
            input.display(),
            self.skipped
        ))
    }
}

/// Tracks and other tables: every row keeps its columns and gains the mapped three; x, y, z
/// (or VeloView's Points:0..2) are the LiDAR coordinates. Streams row by row. A row whose
/// x, y or z is not finite (NaN, inf) or absurd is left out and counted: no non-finite
/// coordinate is ever written.
pub fn map_table(input: &Path, output: &Path, mapper: &Mapper) -> anyhow::Result<TableMapped> {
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
    via_partial(output, |tmp| {
        let mut w = BufWriter::new(
            std::fs::File::create(tmp)
                .with_context(|| format!("cannot write {}", output.display()))?,
        );
        let c = mapper.columns();
        writeln!(w, "{header},{},{},{}", c[0], c[1], c[2])?;
        let mut n = 0u64;
        let (mut skipped, mut first_skipped_line) = (0u64, None);
        for (k, line) in lines.enumerate() {
            interrupt::check()?;
            let line = line?;
            if line.trim().is_empty() || line.starts_with('#') {
                continue;
            }
            let f: Vec<&str> = line.split(',').collect();
            let num = |i: usize| -> anyhow::Result<f64> {
                let s = f.get(i).map(|s| s.trim().trim_matches('"')).unwrap_or("");
                // Text that is not a number is refused; NaN or inf parse and are left out
                // below, counted.
                s.parse().map_err(|_| {
                    anyhow::anyhow!(
                        "{}, line {}: column `{}` must be a number, found `{s}`",
                        input.display(),
                        k + 2,
                        names[i]
                    )
                })
            };
            let p = [num(ix)?, num(iy)?, num(iz)?];
            let m = mapper.map(p);
            let usable = |v: &[f64; 3]| {
                v.iter()
                    .all(|c| c.is_finite() && c.abs() <= tiepoint_cloud::formats::MAX_ABS_COORD)
            };
            if !usable(&p) || !m.iter().all(|c| c.is_finite()) {
                skipped += 1;
                first_skipped_line.get_or_insert(k + 2);
                continue;
            }
            let mut out = line;
            out.push(',');
            push_mapped(&mut out, m, mapper.crs);
            out.push('\n');
            w.write_all(out.as_bytes())?;
            n += 1;
        }
        w.flush()?;
        Ok(TableMapped {
            rows: n,
            skipped,
            first_skipped_line,
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mapped_points_are_written_to_a_billionth_of_a_degree_and_a_tenth_of_a_millimetre() {
        let mut line = String::new();
        push_mapped(
            &mut line,
            [-119.123456789012, 34.5, 12.34567],
            OutputCrs::Wgs84,
        );
        assert_eq!(line, "-119.123456789,34.500000000,12.3457");
        line.clear();
        push_mapped(&mut line, [512345.678912, 3801234.5, -1.0], OutputCrs::Utm);
        assert_eq!(line, "512345.6789,3801234.5000,-1.0000");
    }
}
