//! GeoParquet 1.1 output of mapped points: the CSV's columns, typed, plus a WKB `Point Z`
//! geometry, one row group per frame (split past [`ROW_GROUP_ROWS`]), Snappy-compressed,
//! with the `geo` metadata (the CRS as PROJJSON, the bounding box) that GeoPandas, DuckDB's
//! spatial extension and GDAL read.
//!
//! Workers build [`ParquetPart`]s (mapping and WKB on every core); one thread appends them
//! to the [`GeoParquetWriter`] in order.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Arc;

use anyhow::Context;
use parquet::basic::{Compression, LogicalType, Repetition, Type as Physical};
use parquet::column::writer::{ColumnCloseResult, ColumnWriter, get_column_writer};
use parquet::data_type::ByteArray;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::file::writer::{SerializedFileWriter, SerializedPageWriter, TrackedWrite};
use parquet::schema::types::{ColumnPath, Type};
use tiepoint_cloud::PointCloud;
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::mapping::Mapper;

/// Rows past which a frame (or a big cloud, which is one frame) starts another row group:
/// readers hold a row group in memory, so it stays within tens of megabytes.
pub const ROW_GROUP_ROWS: usize = 1 << 20;

/// Bytes of one WKB `Point Z`: byte order, type 1001 (ISO), three f64.
const WKB_POINT_Z: usize = 1 + 4 + 24;

/// The points of one part of a frame, mapped, as columns.
#[derive(Default)]
pub struct ParquetPart {
    frame: usize,
    mapped: Vec<[f64; 3]>,
    lidar: Vec<[f64; 3]>,
    intensity: Option<Vec<f32>>,
    ring: Option<Vec<u16>>,
    azimuth_deg: Option<Vec<f32>>,
    time_us: Option<Vec<f64>>,
    return_code: Option<Vec<u8>>,
    /// The WKB geometries, [`WKB_POINT_Z`] bytes each.
    wkb: Vec<u8>,
}

impl ParquetPart {
    /// Maps points `range` of frame `frame`'s chunk `cloud`.
    pub fn encode(
        cloud: &PointCloud,
        range: std::ops::Range<usize>,
        mapper: &Mapper,
        frame: usize,
    ) -> Self {
        let start_us = cloud.meta.start_time_us.unwrap_or(0) as f64;
        let lidar: Vec<[f64; 3]> = range.clone().map(|i| cloud.position_f64(i)).collect();
        let mapped: Vec<[f64; 3]> = lidar.iter().map(|p| mapper.map(*p)).collect();
        let mut wkb = Vec::with_capacity(mapped.len() * WKB_POINT_Z);
        for m in &mapped {
            wkb.push(1); // little-endian
            wkb.extend_from_slice(&1001u32.to_le_bytes());
            for v in m {
                wkb.extend_from_slice(&v.to_le_bytes());
            }
        }
        Self {
            frame,
            intensity: cloud.intensity.as_ref().map(|v| v[range.clone()].to_vec()),
            ring: cloud.ring.as_ref().map(|v| v[range.clone()].to_vec()),
            azimuth_deg: cloud
                .azimuth_deg
                .as_ref()
                .map(|v| v[range.clone()].to_vec()),
            time_us: cloud.time_offset_us.as_ref().map(|t| {
                t[range.clone()]
                    .iter()
                    .map(|&o| start_us + f64::from(o))
                    .collect()
            }),
            return_code: cloud
                .return_type
                .as_ref()
                .map(|r| r[range.clone()].iter().map(|t| t.code()).collect()),
            mapped,
            lidar,
            wkb,
        }
    }

    fn len(&self) -> usize {
        self.mapped.len()
    }
}

/// Writes [`ParquetPart`]s to a GeoParquet file.
pub struct GeoParquetWriter {
    writer: SerializedFileWriter<BufWriter<File>>,
    /// Another handle to the file, to sync it.
    file: File,
    pending: Vec<ParquetPart>,
    pending_rows: usize,
    /// [min x, min y, min z, max x, max y, max z] of every geometry written.
    bbox: [f64; 6],
    rows: u64,
    crs: serde_json::Value,
}

/// The columns, in order: the three mapped (named as the CSV's), the LiDAR x, y, z, the
/// attributes, the frame, the geometry.
fn schema(columns: [&str; 3]) -> anyhow::Result<Type> {
    let field = |name: &str, physical, required: bool, logical: Option<LogicalType>| {
        Type::primitive_type_builder(name, physical)
            .with_repetition(if required {
                Repetition::REQUIRED
            } else {
                Repetition::OPTIONAL
            })
            .with_logical_type(logical)
            .build()
            .map(Arc::new)
    };
    let unsigned = |bits| Some(LogicalType::integer(bits, false));
    let mut fields = Vec::new();
    for name in columns.iter().copied().chain(["x", "y", "z"]) {
        fields.push(field(name, Physical::DOUBLE, true, None)?);
    }
    fields.push(field("intensity", Physical::FLOAT, false, None)?);
    fields.push(field("ring", Physical::INT32, false, unsigned(16))?);
    fields.push(field("azimuth_deg", Physical::FLOAT, false, None)?);
    fields.push(field("time_us", Physical::DOUBLE, false, None)?);
    fields.push(field("return", Physical::INT32, false, unsigned(8))?);
    fields.push(field("frame", Physical::INT32, true, unsigned(32))?);
    fields.push(field("geometry", Physical::BYTE_ARRAY, true, None)?);
    Ok(Type::group_type_builder("tiepoint_points")
        .with_fields(fields)
        .build()?)
}

impl GeoParquetWriter {
    /// Creates `path` for points mapped by `mapper` through `doc`.
    pub fn create(path: &Path, mapper: &Mapper, doc: &CalibrationDocument) -> anyhow::Result<Self> {
        let file =
            File::create(path).with_context(|| format!("cannot write {}", path.display()))?;
        let handle = file.try_clone()?;
        // Coordinates and times differ from point to point: plain-encoded; rings, returns
        // and frames repeat: dictionary-encoded.
        let mut props = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .set_dictionary_enabled(false)
            .set_created_by(crate::GENERATOR.to_string())
            .set_max_row_group_row_count(Some(ROW_GROUP_ROWS));
        for name in ["ring", "return", "frame"] {
            props = props.set_column_dictionary_enabled(ColumnPath::from(name), true);
        }
        // Min and max per row group let readers skip frames by place or time; per page they
        // cost more than they save, and a WKB blob's byte order says nothing.
        props = props
            .set_statistics_enabled(EnabledStatistics::Chunk)
            .set_column_statistics_enabled(ColumnPath::from("geometry"), EnabledStatistics::None);
        let note = serde_json::json!({
            "calibration": {
                "model": doc.model.as_str(),
                "generator": doc.generator,
                "origin": {"lat_deg": doc.origin.lat_deg, "lon_deg": doc.origin.lon_deg,
                    "h_m": doc.origin.h_m},
            },
            "heights": "ellipsoidal (WGS 84)",
            "columns": mapper.columns(),
        });
        let props = props
            .set_key_value_metadata(Some(vec![KeyValue::new(
                "tiepoint".to_string(),
                note.to_string(),
            )]))
            .build();
        let writer = SerializedFileWriter::new(
            BufWriter::with_capacity(1 << 20, file),
            Arc::new(schema(mapper.columns())?),
            Arc::new(props),
        )?;
        Ok(Self {
            writer,
            file: handle,
            pending: Vec::new(),
            pending_rows: 0,
            bbox: [
                f64::INFINITY,
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
            rows: 0,
            crs: mapper.projjson(),
        })
    }

    /// Another handle to the file, to sync what has been written.
    pub fn file_handle(&self) -> std::io::Result<File> {
        self.file.try_clone()
    }

    /// Adds a part; a new frame, or a row group grown to [`ROW_GROUP_ROWS`], writes the
    /// row group held. The bytes handed to the file (an estimate, for syncing).
    pub fn append(&mut self, part: ParquetPart) -> anyhow::Result<usize> {
        let mut written = 0;
        let new_frame = self.pending.first().is_some_and(|p| p.frame != part.frame);
        if new_frame || self.pending_rows + part.len() > ROW_GROUP_ROWS {
            written = self.write_row_group()?;
        }
        for m in &part.mapped {
            for (k, v) in m.iter().enumerate() {
                self.bbox[k] = self.bbox[k].min(*v);
                self.bbox[k + 3] = self.bbox[k + 3].max(*v);
            }
        }
        self.pending_rows += part.len();
        self.pending.push(part);
        Ok(written)
    }

    /// Hands what is written to the system.
    pub fn flush(&mut self) -> anyhow::Result<()> {
        self.writer.flush()?;
        Ok(())
    }

    /// Writes the row group held; the bytes written. Its columns are encoded and compressed
    /// on every core, each into a buffer, then appended in order: Snappy alone would hold
    /// one core as long as the mapping takes both.
    fn write_row_group(&mut self) -> anyhow::Result<usize> {
        use rayon::prelude::*;
        if self.pending_rows == 0 {
            self.pending.clear();
            return Ok(0);
        }
        let mut parts = std::mem::take(&mut self.pending);
        let rows = std::mem::take(&mut self.pending_rows);
        // Moved, not copied: each geometry is a slice of its part's buffer.
        let wkb: Vec<bytes::Bytes> = parts
            .iter_mut()
            .map(|p| bytes::Bytes::from(std::mem::take(&mut p.wkb)))
            .collect();
        let schema = self.writer.schema_descr();
        let props = self.writer.properties().clone();
        let columns: Vec<_> = (0..schema.num_columns())
            .map(|i| schema.column(i))
            .collect();
        let encoded: Vec<anyhow::Result<(bytes::Bytes, ColumnCloseResult)>> = columns
            .into_par_iter()
            .enumerate()
            .map(|(i, descr)| {
                let mut buf = TrackedWrite::new(Vec::new());
                let mut w = get_column_writer(
                    descr,
                    props.clone(),
                    Box::new(SerializedPageWriter::new(&mut buf)),
                );
                write_column(&mut w, i, &parts, &wkb)?;
                let close = w.close()?;
                Ok((bytes::Bytes::from(buf.into_inner()?), close))
            })
            .collect();
        let mut group = self.writer.next_row_group()?;
        let mut written = 0;
        for column in encoded {
            let (chunk, close) = column?;
            written += chunk.len();
            group.append_column(&chunk, close)?;
        }
        group.close()?;
        self.rows += rows as u64;
        Ok(written)
    }

    /// Writes what is held and the `geo` metadata, closes and syncs the file; the rows.
    pub fn finish(mut self) -> anyhow::Result<u64> {
        self.write_row_group()?;
        let mut column = serde_json::json!({
            "encoding": "WKB",
            "geometry_types": ["Point Z"],
            "crs": self.crs,
        });
        if self.rows > 0 {
            column["bbox"] = serde_json::json!(self.bbox);
        }
        let geo = serde_json::json!({
            "version": "1.1.0",
            "primary_column": "geometry",
            "columns": {"geometry": column},
        });
        self.writer
            .append_key_value_metadata(KeyValue::new("geo".to_string(), geo.to_string()));
        let mut out = self.writer.into_inner()?;
        std::io::Write::flush(&mut out)?;
        out.get_ref().sync_all()?;
        Ok(self.rows)
    }
}

/// Writes column `i` (in [`schema`]'s order) of `parts`; `wkb` holds each part's
/// geometries.
fn write_column(
    w: &mut ColumnWriter<'_>,
    i: usize,
    parts: &[ParquetPart],
    wkb: &[bytes::Bytes],
) -> anyhow::Result<()> {
    use ColumnWriter::{
        ByteArrayColumnWriter, DoubleColumnWriter, FloatColumnWriter, Int32ColumnWriter,
    };
    let code = |v: &u8| i32::from(*v);
    match (i, w) {
        (0..=5, DoubleColumnWriter(t)) => {
            let values: Vec<f64> = parts
                .iter()
                .flat_map(|p| {
                    let (src, k) = if i < 3 {
                        (&p.mapped, i)
                    } else {
                        (&p.lidar, i - 3)
                    };
                    src.iter().map(move |v| v[k])
                })
                .collect();
            t.write_batch(&values, None, None)?;
        }
        (6, FloatColumnWriter(t)) => {
            let (v, l) = optional(parts, |p| p.intensity.as_deref(), |v| *v);
            t.write_batch(&v, Some(&l), None)?;
        }
        (7, Int32ColumnWriter(t)) => {
            let (v, l) = optional(parts, |p| p.ring.as_deref(), |v| i32::from(*v));
            t.write_batch(&v, Some(&l), None)?;
        }
        (8, FloatColumnWriter(t)) => {
            let (v, l) = optional(parts, |p| p.azimuth_deg.as_deref(), |v| *v);
            t.write_batch(&v, Some(&l), None)?;
        }
        (9, DoubleColumnWriter(t)) => {
            let (v, l) = optional(parts, |p| p.time_us.as_deref(), |v| *v);
            t.write_batch(&v, Some(&l), None)?;
        }
        (10, Int32ColumnWriter(t)) => {
            let (v, l) = optional(parts, |p| p.return_code.as_deref(), code);
            t.write_batch(&v, Some(&l), None)?;
        }
        (11, Int32ColumnWriter(t)) => {
            let values: Vec<i32> = parts
                .iter()
                .flat_map(|p| {
                    std::iter::repeat_n(i32::try_from(p.frame).unwrap_or(i32::MAX), p.len())
                })
                .collect();
            t.write_batch(&values, None, None)?;
        }
        (12, ByteArrayColumnWriter(t)) => {
            let values: Vec<ByteArray> = wkb
                .iter()
                .flat_map(|bytes| {
                    (0..bytes.len() / WKB_POINT_Z).map(move |i| {
                        ByteArray::from(bytes.slice(i * WKB_POINT_Z..(i + 1) * WKB_POINT_Z))
                    })
                })
                .collect();
            t.write_batch(&values, None, None)?;
        }
        (i, _) => anyhow::bail!("GeoParquet column {i} has another type than its values"),
    }
    Ok(())
}

/// An optional column's values and definition levels: a part without the attribute gives
/// nulls.
fn optional<V, T>(
    parts: &[ParquetPart],
    get: impl Fn(&ParquetPart) -> Option<&[V]>,
    convert: impl Fn(&V) -> T,
) -> (Vec<T>, Vec<i16>) {
    let mut values = Vec::new();
    let mut levels = Vec::new();
    for p in parts {
        match get(p) {
            Some(v) => {
                values.extend(v.iter().map(&convert));
                levels.extend(std::iter::repeat_n(1i16, v.len()));
            }
            None => levels.extend(std::iter::repeat_n(0i16, p.len())),
        }
    }
    (values, levels)
}

#[cfg(test)]
mod tests {
    use super::*;
    use parquet::file::reader::{FileReader, SerializedFileReader};
    use tiepoint_core::mapping::OutputCrs;

    fn sample_doc() -> CalibrationDocument {
        let pairs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sample_data/ne_pairs.csv");
        let (pairs, lines) = tiepoint_core::pairs::read_pairs_csv_with_lines(&pairs).unwrap();
        let fit = crate::table_fit::TableFit::new(tiepoint_core::fit::Model::Rigid);
        let options = fit.options(|n| n.to_string()).unwrap();
        crate::table_fit::fit_table(
            "ne_pairs.csv",
            &pairs,
            &lines,
            &options,
            fit.lidar_frame,
            &mut |_, _| std::ops::ControlFlow::Continue(()),
        )
        .unwrap()
        .document
    }

    fn cloud(n: usize) -> PointCloud {
        PointCloud {
            positions: (0..n).map(|i| [i as f32 * 1e-4, 2.0, -1.5]).collect(),
            ring: Some((0..n).map(|i| (i % 32) as u16).collect()),
            ..Default::default()
        }
    }

    fn geo(path: &Path) -> (SerializedFileReader<File>, serde_json::Value) {
        let reader = SerializedFileReader::new(File::open(path).unwrap()).unwrap();
        let kv = reader
            .metadata()
            .file_metadata()
            .key_value_metadata()
            .unwrap();
        let geo = kv.iter().find(|k| k.key == "geo").unwrap();
        let geo = serde_json::from_str(geo.value.as_deref().unwrap()).unwrap();
        (reader, geo)
    }

    #[test]
    fn frames_start_row_groups_and_big_ones_are_split() {
        let doc = sample_doc();
        let mapper = Mapper::new(&doc, OutputCrs::Wgs84);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.parquet");
        let mut w = GeoParquetWriter::create(&path, &mapper, &doc).unwrap();
        let big = cloud(400_000);
        for _ in 0..3 {
            w.append(ParquetPart::encode(&big, 0..big.len(), &mapper, 0))
                .unwrap();
        }
        let small = cloud(10);
        w.append(ParquetPart::encode(&small, 0..10, &mapper, 1))
            .unwrap();
        assert_eq!(w.finish().unwrap(), 1_200_010);
        let (reader, geo) = geo(&path);
        let rows: Vec<i64> = reader
            .metadata()
            .row_groups()
            .iter()
            .map(|g| g.num_rows())
            .collect();
        assert_eq!(rows, [800_000, 400_000, 10]);
        assert_eq!(geo["version"], "1.1.0");
        // The box is the points' own: the first and last of the line of points span it.
        let bbox: Vec<f64> = geo["columns"]["geometry"]["bbox"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let all: Vec<[f64; 3]> = (0..big.len())
            .map(|i| mapper.map(big.position_f64(i)))
            .collect();
        for k in 0..3 {
            let lo = all.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min);
            let hi = all.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max);
            assert_eq!([bbox[k], bbox[k + 3]], [lo, hi]);
        }
        assert_eq!(geo["columns"]["geometry"]["crs"]["id"]["code"], 4979);
    }

    #[test]
    fn rows_hold_the_mapped_point_its_wkb_and_nulls_where_a_part_lacks_an_attribute() {
        use parquet::record::Field;
        let doc = sample_doc();
        let mapper = Mapper::new(&doc, OutputCrs::Utm);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mixed.parquet");
        let mut w = GeoParquetWriter::create(&path, &mapper, &doc).unwrap();
        let with_ring = cloud(3);
        let mut without = cloud(2);
        without.ring = None;
        w.append(ParquetPart::encode(&with_ring, 0..3, &mapper, 4))
            .unwrap();
        w.append(ParquetPart::encode(&without, 0..2, &mapper, 4))
            .unwrap();
        w.finish().unwrap();
        let reader = SerializedFileReader::new(File::open(&path).unwrap()).unwrap();
        let rows: Vec<_> = reader
            .get_row_iter(None)
            .unwrap()
            .map(|r| r.unwrap())
            .collect();
        assert_eq!(rows.len(), 5);
        for (i, row) in rows.iter().enumerate() {
            let cols: Vec<(&String, &Field)> = row.get_column_iter().collect();
            let source = if i < 3 { &with_ring } else { &without };
            let j = if i < 3 { i } else { i - 3 };
            let m = mapper.map(source.position_f64(j));
            assert_eq!(cols[0].0, "easting_m");
            assert_eq!(cols[0].1, &Field::Double(m[0]));
            assert_eq!(cols[2].1, &Field::Double(m[2]));
            assert_eq!(cols[7].0, "ring");
            if i < 3 {
                assert_eq!(cols[7].1, &Field::UShort(j as u16));
            } else {
                assert_eq!(cols[7].1, &Field::Null);
            }
            assert_eq!(cols[6].1, &Field::Null, "no intensity in either part");
            assert_eq!(cols[11].1, &Field::UInt(4));
            let Field::Bytes(wkb) = cols[12].1 else {
                panic!("geometry is {:?}", cols[12].1)
            };
            let wkb = wkb.data();
            assert_eq!(wkb.len(), WKB_POINT_Z);
            assert_eq!(&wkb[..5], &[1, 0xe9, 0x03, 0, 0]);
            for k in 0..3 {
                let v = f64::from_le_bytes(wkb[5 + 8 * k..13 + 8 * k].try_into().unwrap());
                assert_eq!(v, m[k]);
            }
        }
    }

    #[test]
    fn an_empty_output_is_a_readable_file_without_a_bbox() {
        let doc = sample_doc();
        let mapper = Mapper::new(&doc, OutputCrs::Enu);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.parquet");
        let w = GeoParquetWriter::create(&path, &mapper, &doc).unwrap();
        assert_eq!(w.finish().unwrap(), 0);
        let (reader, geo) = geo(&path);
        assert_eq!(reader.metadata().num_row_groups(), 0);
        assert!(geo["columns"]["geometry"].get("bbox").is_none());
        assert_eq!(geo["columns"]["geometry"]["crs"]["type"], "EngineeringCRS");
    }
}
