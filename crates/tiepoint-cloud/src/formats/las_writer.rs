//! A streaming LAS 1.4 writer (point format 6, 30-byte records) for big outputs: records are
//! packed straight into a buffer, and the header (counts, bounds) is written last. About ten
//! times faster than going through `las::Point`; LAZ output goes through the `las` crate.

use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::Path;

const HEADER_BYTES: u16 = 375;
const RECORD_BYTES: u16 = 30;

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

/// Writes a LAS 1.4 file point by point; the header is completed by [`Self::finish`].
pub struct LasWriter {
    out: BufWriter<std::fs::File>,
    scale: [f64; 3],
    offset: [f64; 3],
    min: [f64; 3],
    max: [f64; 3],
    count: u64,
    vlrs: Vec<LasVlr>,
    wkt: bool,
    software: String,
    buf: Vec<u8>,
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
            scale,
            offset,
            min: [f64::INFINITY; 3],
            max: [f64::NEG_INFINITY; 3],
            count: 0,
            vlrs,
            wkt,
            software: software.to_string(),
            buf: Vec::with_capacity(1 << 20),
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
        for v in self.scale.iter().chain(&self.offset) {
            h.extend_from_slice(&v.to_le_bytes());
        }
        for k in 0..3 {
            let (lo, hi) = if self.count == 0 {
                (0.0, 0.0)
            } else {
                (self.min[k], self.max[k])
            };
            h.extend_from_slice(&hi.to_le_bytes());
            h.extend_from_slice(&lo.to_le_bytes());
        }
        h.extend_from_slice(&0u64.to_le_bytes()); // waveform
        h.extend_from_slice(&0u64.to_le_bytes()); // first EVLR
        h.extend_from_slice(&0u32.to_le_bytes());
        h.extend_from_slice(&self.count.to_le_bytes());
        h.extend_from_slice(&self.count.to_le_bytes()); // all points are first returns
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

    /// Appends one point (a point outside i32 at the file's scale and offset is clamped).
    pub fn write(&mut self, p: &LasPoint) -> std::io::Result<()> {
        let mut rec = [0u8; RECORD_BYTES as usize];
        for k in 0..3 {
            let q = ((p.xyz[k] - self.offset[k]) / self.scale[k]).round();
            let q = q.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
            rec[4 * k..4 * k + 4].copy_from_slice(&q.to_le_bytes());
            let v = self.offset[k] + f64::from(q) * self.scale[k];
            self.min[k] = self.min[k].min(v);
            self.max[k] = self.max[k].max(v);
        }
        rec[12..14].copy_from_slice(&p.intensity.to_le_bytes());
        rec[14] = 0x11; // return 1 of 1
        rec[15] = 0; // flags, channel, scan direction, edge
        rec[16] = 1; // classification: unclassified
        rec[17] = p.user_data;
        // 18..20: scan angle 0
        rec[20..22].copy_from_slice(&p.point_source_id.to_le_bytes());
        rec[22..30].copy_from_slice(&p.gps_time.to_le_bytes());
        self.buf.extend_from_slice(&rec);
        self.count += 1;
        if self.buf.len() >= 1 << 20 {
            self.out.write_all(&self.buf)?;
            self.buf.clear();
        }
        Ok(())
    }

    /// Flushes the points and rewrites the header with the counts and bounds.
    pub fn finish(mut self) -> std::io::Result<()> {
        self.out.write_all(&self.buf)?;
        self.buf.clear();
        self.out.seek(SeekFrom::Start(0))?;
        self.write_head()?;
        self.out.flush()?;
        self.out.get_ref().sync_all()
    }
}
