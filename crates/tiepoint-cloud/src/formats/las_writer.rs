//! A streaming LAS 1.4 writer (point format 6, 30-byte records) for big outputs: records are
//! packed straight into a buffer, and the header (counts, bounds) is written last. About ten
//! times faster than going through `las::Point`; LAZ output goes through the `las` crate.

use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::Path;

const HEADER_BYTES: u16 = 375;
const RECORD_BYTES: u16 = 30;
/// Points given one by one that are packed before they are written (1 MB).
const PENDING_POINTS: usize = 35_000;

/// One variable-length record (CRS, notes).
pub struct LasVlr {
    /// The VLR's user id, e.g. "LASF_Projection".
    pub user_id: &'static str,
    /// The record id within the user id (2112: OGC WKT).
    pub record_id: u16,
    /// Free text, at most 32 bytes.
    pub description: &'static str,
    /// The record's payload.
    pub data: Vec<u8>,
}

/// Writes a LAS 1.4 file point by point, or in batches of records packed elsewhere (by a
/// [`LasEncoder`], on other threads); the header is completed by [`Self::finish`].
pub struct LasWriter {
    out: BufWriter<std::fs::File>,
    encoder: LasEncoder,
    /// What has been written: counts and bounds for the header.
    written: LasRecords,
    vlrs: Vec<LasVlr>,
    wkt: bool,
    software: String,
    /// Points given one by one, packed here until a batch is full.
    pending: LasRecords,
}

/// Packs points into a file's records (its scale and offset); any thread can run one.
#[derive(Clone, Copy, Debug)]
pub struct LasEncoder {
    scale: [f64; 3],
    offset: [f64; 3],
}

/// Packed records and what the header needs of them: their count and bounds.
#[derive(Clone, Debug)]
pub struct LasRecords {
    bytes: Vec<u8>,
    count: u64,
    min: [f64; 3],
    max: [f64; 3],
}

impl Default for LasRecords {
    fn default() -> Self {
        Self {
            bytes: Vec::new(),
            count: 0,
            min: [f64::INFINITY; 3],
            max: [f64::NEG_INFINITY; 3],
        }
    }
}

impl LasRecords {
    /// Room for `points` records.
    pub fn with_capacity(points: usize) -> Self {
        Self {
            bytes: Vec::with_capacity(points * usize::from(RECORD_BYTES)),
            ..Self::default()
        }
    }

    /// Records packed.
    pub fn len(&self) -> u64 {
        self.count
    }

    /// Bytes of the packed records.
    pub fn byte_len(&self) -> usize {
        self.bytes.len()
    }

    /// Whether no record is packed.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    fn take_counts(&mut self, other: &LasRecords) {
        self.count += other.count;
        for k in 0..3 {
            self.min[k] = self.min[k].min(other.min[k]);
            self.max[k] = self.max[k].max(other.max[k]);
        }
    }
}

/// `v` rounded half away from zero, as `f64::round`, within i32 (clamped; NaN gives 0).
/// `round` is a library call on x86-64 without SSE4.1; this is a few instructions.
#[inline]
fn quantize(v: f64) -> i32 {
    let c = v.clamp(f64::from(i32::MIN), f64::from(i32::MAX));
    let t = c as i64; // truncates towards zero; NaN → 0
    let frac = c - t as f64;
    (t + i64::from(frac >= 0.5) - i64::from(frac <= -0.5)) as i32
}

impl LasEncoder {
    /// Appends one point's record (a point outside i32 at the scale and offset is clamped).
    #[inline(always)]
    pub fn encode(&self, p: &LasPoint, into: &mut LasRecords) {
        let mut rec = [0u8; RECORD_BYTES as usize];
        for k in 0..3 {
            let q = quantize((p.xyz[k] - self.offset[k]) / self.scale[k]);
            rec[4 * k..4 * k + 4].copy_from_slice(&q.to_le_bytes());
            let v = self.offset[k] + f64::from(q) * self.scale[k];
            into.min[k] = into.min[k].min(v);
            into.max[k] = into.max[k].max(v);
        }
        rec[12..14].copy_from_slice(&p.intensity.to_le_bytes());
        rec[14] = 0x11; // return 1 of 1
        rec[15] = 0; // flags, channel, scan direction, edge
        rec[16] = 1; // classification: unclassified
        rec[17] = p.user_data;
        // 18..20: scan angle 0
        rec[20..22].copy_from_slice(&p.point_source_id.to_le_bytes());
        rec[22..30].copy_from_slice(&p.gps_time.to_le_bytes());
        into.bytes.extend_from_slice(&rec);
        into.count += 1;
    }
}

/// One point: coordinates in the output CRS and the attributes format 6 keeps.
#[derive(Clone, Copy, Debug, Default)]
pub struct LasPoint {
    /// Coordinates in the output CRS (m, or degrees for geographic).
    pub xyz: [f64; 3],
    /// Intensity, 0–65535.
    pub intensity: u16,
    /// LAS user data byte.
    pub user_data: u8,
    /// LAS point source id.
    pub point_source_id: u16,
    /// GPS time (LAS adjusted standard time, s).
    pub gps_time: f64,
}

fn fixed<const N: usize>(s: &str) -> [u8; N] {
    let mut a = [0u8; N];
    for (d, b) in a.iter_mut().zip(s.bytes().take(N)) {
        *d = b;
    }
    a
}

impl LasWriter {
    /// `wkt`: the VLRs hold an OGC WKT CRS (sets the global-encoding bit).
    pub fn create(
        path: &Path,
        scale: [f64; 3],
        offset: [f64; 3],
        vlrs: Vec<LasVlr>,
        wkt: bool,
        software: &str,
    ) -> std::io::Result<Self> {
        let mut w = Self {
            out: BufWriter::with_capacity(1 << 20, std::fs::File::create(path)?),
            // Divided by the scale, not multiplied by its inverse: the same integers as the
            // `las` crate's LAZ path and earlier versions, ties included.
            encoder: LasEncoder { scale, offset },
            written: LasRecords::default(),
            vlrs,
            wkt,
            software: software.to_string(),
            pending: LasRecords::with_capacity(PENDING_POINTS),
        };
        w.write_head()?;
        Ok(w)
    }

    fn vlr_bytes(&self) -> usize {
        self.vlrs.iter().map(|v| 54 + v.data.len()).sum()
    }

    fn write_head(&mut self) -> std::io::Result<()> {
        let mut h: Vec<u8> = Vec::with_capacity(usize::from(HEADER_BYTES));
        h.extend_from_slice(b"LASF");
        h.extend_from_slice(&0u16.to_le_bytes()); // file source id
        h.extend_from_slice(&(if self.wkt { 16u16 } else { 0 }).to_le_bytes());
        h.extend_from_slice(&[0u8; 16]); // GUID
        h.extend_from_slice(&[1, 4]);
        h.extend_from_slice(&fixed::<32>("tiepoint"));
        h.extend_from_slice(&fixed::<32>(&self.software));
        h.extend_from_slice(&0u16.to_le_bytes()); // creation day
        h.extend_from_slice(&0u16.to_le_bytes()); // year
        h.extend_from_slice(&HEADER_BYTES.to_le_bytes());
        let offset_to_points = u32::from(HEADER_BYTES) + self.vlr_bytes() as u32;
        h.extend_from_slice(&offset_to_points.to_le_bytes());
        h.extend_from_slice(&(self.vlrs.len() as u32).to_le_bytes());
        h.push(6);
        h.extend_from_slice(&RECORD_BYTES.to_le_bytes());
        h.extend_from_slice(&[0u8; 4 + 20]); // legacy counts: 0 for format 6
        let e = self.encoder;
        for v in e.scale.iter().chain(&e.offset) {
            h.extend_from_slice(&v.to_le_bytes());
        }
        let w = &self.written;
        for k in 0..3 {
            let (lo, hi) = if w.count == 0 {
                (0.0, 0.0)
            } else {
                (w.min[k], w.max[k])
            };
            h.extend_from_slice(&hi.to_le_bytes());
            h.extend_from_slice(&lo.to_le_bytes());
        }
        h.extend_from_slice(&0u64.to_le_bytes()); // waveform
        h.extend_from_slice(&0u64.to_le_bytes()); // first EVLR
        h.extend_from_slice(&0u32.to_le_bytes());
        h.extend_from_slice(&w.count.to_le_bytes());
        h.extend_from_slice(&w.count.to_le_bytes()); // all points are first returns
        h.extend_from_slice(&[0u8; 14 * 8]);
        debug_assert_eq!(h.len(), usize::from(HEADER_BYTES));
        self.out.write_all(&h)?;
        for v in &self.vlrs {
            let mut r = Vec::with_capacity(54 + v.data.len());
            r.extend_from_slice(&0u16.to_le_bytes());
            r.extend_from_slice(&fixed::<16>(v.user_id));
            r.extend_from_slice(&v.record_id.to_le_bytes());
            r.extend_from_slice(&(v.data.len() as u16).to_le_bytes());
            r.extend_from_slice(&fixed::<32>(v.description));
            r.extend_from_slice(&v.data);
            self.out.write_all(&r)?;
        }
        Ok(())
    }

    /// The encoder of this file's records, for packing batches on other threads.
    pub fn encoder(&self) -> LasEncoder {
        self.encoder
    }

    /// Appends one point (a point outside i32 at the file's scale and offset is clamped).
    pub fn write(&mut self, p: &LasPoint) -> std::io::Result<()> {
        self.encoder.encode(p, &mut self.pending);
        if self.pending.count as usize >= PENDING_POINTS {
            self.flush_pending()?;
        }
        Ok(())
    }

    /// Appends records packed by this file's [`Self::encoder`], after the points given one
    /// by one so far.
    pub fn append(&mut self, records: &LasRecords) -> std::io::Result<()> {
        self.flush_pending()?;
        self.out.write_all(&records.bytes)?;
        self.written.take_counts(records);
        Ok(())
    }

    /// Hands what has been given to the system (the header still waits for
    /// [`Self::finish`]), e.g. before syncing it from another handle.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.flush_pending()?;
        self.out.flush()
    }

    /// Another handle to the file being written (to sync it from another thread while this
    /// one goes on writing).
    pub fn file_handle(&self) -> std::io::Result<std::fs::File> {
        self.out.get_ref().try_clone()
    }

    fn flush_pending(&mut self) -> std::io::Result<()> {
        self.out.write_all(&self.pending.bytes)?;
        self.written.take_counts(&self.pending);
        self.pending.bytes.clear();
        self.pending = LasRecords {
            bytes: std::mem::take(&mut self.pending.bytes),
            ..LasRecords::default()
        };
        Ok(())
    }

    /// Flushes the points and rewrites the header with the counts and bounds.
    pub fn finish(mut self) -> std::io::Result<()> {
        self.flush_pending()?;
        self.out.seek(SeekFrom::Start(0))?;
        self.write_head()?;
        self.out.flush()?;
        self.out.get_ref().sync_all()
    }
}

#[cfg(test)]
mod tests {
    use super::quantize;

    #[test]
    fn quantize_rounds_as_the_library_does() {
        let mut x = 0.123_456_789_f64;
        for _ in 0..200_000 {
            x = (x * 7919.0 + 0.271).fract();
            for v in [x * 1e6 - 5e5, x * 3e9 - 1.5e9, x * 10.0 - 5.0] {
                let want = v.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
                assert_eq!(quantize(v), want, "{v}");
            }
        }
        for v in [
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            0.499_999_999_999_999_94,
            -0.499_999_999_999_999_94,
            2147483647.4,
            2147483647.6,
            -2147483648.6,
            1e300,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ] {
            let want = v.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
            assert_eq!(quantize(v), want, "{v}");
        }
    }
}
