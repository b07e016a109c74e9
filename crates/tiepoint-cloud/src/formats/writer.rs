//! Writing a cloud chunk by chunk to CSV, PCD, PLY or LAS, so that a cloud of any size goes
//! from a streamed reader to a file in bounded memory.
//!
//! PCD and PLY headers state the point count first. A cloud that comes as one chunk (a
//! capture's frame, a small file) gets the exact count; one of several chunks gets a
//! fixed-width, zero-padded count (`WIDTH 000001234567`, which every reader parses as the
//! number) patched in place once the last chunk is written.

use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::Path;

use super::{FormatError, Location, csv, las, pcd, ply};
use crate::cloud::PointCloud;

/// Digits of a patched count: up to 10^12 - 1 points.
const COUNT_DIGITS: usize = 12;

enum Out {
    Csv(BufWriter<File>),
    Pcd(BufWriter<File>, Option<bool>),
    Ply(BufWriter<File>),
    Las(Option<Box<::las::Writer<las::LasFile>>>),
}

/// Writes chunks of one cloud to a file (the extension names the format).
pub struct CloudWriter {
    path: std::path::PathBuf,
    out: Out,
    /// The first chunk, held until it is known whether more come.
    pending: Option<PointCloud>,
    header_written: bool,
    /// The header's count is a padded placeholder.
    padded: bool,
    count: u64,
}

fn io(path: &Path, e: std::io::Error) -> FormatError {
    FormatError::new(
        "output",
        Location::None,
        format!("cannot write {}: {e}", path.display()),
    )
}

impl CloudWriter {
    /// Creates `path` (often a partial file beside the output) for `ext`: csv, pcd, ply or
    /// las.
    pub fn create(path: &Path, ext: &str) -> Result<Self, FormatError> {
        let file = || {
            std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(true)
                .open(path)
                .map(|f| BufWriter::with_capacity(1 << 20, f))
                .map_err(|e| io(path, e))
        };
        let out = match ext {
            "csv" => Out::Csv(file()?),
            "pcd" => Out::Pcd(file()?, None),
            "ply" => Out::Ply(file()?),
            "las" => Out::Las(None),
            other => {
                return Err(FormatError::new(
                    "output",
                    Location::None,
                    format!("cannot write .{other}: choose .csv, .pcd, .ply or .las"),
                ));
            }
        };
        Ok(Self {
            path: path.to_path_buf(),
            out,
            pending: None,
            header_written: false,
            padded: false,
            count: 0,
        })
    }

    /// Adds a chunk's points.
    pub fn write(&mut self, chunk: PointCloud) -> Result<(), FormatError> {
        if !self.header_written && self.pending.is_none() {
            self.pending = Some(chunk);
            return Ok(());
        }
        if !self.header_written {
            let first = self.pending.take().unwrap_or_default();
            self.header(&first, None)?;
            self.points(&first)?;
        }
        self.points(&chunk)
    }

    /// Writes what is held, fixes the header's count, flushes; the number of points.
    pub fn finish(mut self) -> Result<u64, FormatError> {
        if !self.header_written {
            let first = self.pending.take().unwrap_or_default();
            self.header(&first, Some(first.len() as u64))?;
            self.points(&first)?;
        }
        let path = self.path.clone();
        let count = self.count;
        let patch = |w: &mut BufWriter<File>, needle: &[&str]| -> std::io::Result<()> {
            w.flush()?;
            let f = w.get_mut();
            // The header is short and at the start: find each padded count and rewrite it.
            let mut head = vec![0u8; 1024];
            f.seek(SeekFrom::Start(0))?;
            let n = std::io::Read::read(f, &mut head)?;
            head.truncate(n);
            let digits = format!("{count:0COUNT_DIGITS$}");
            for key in needle {
                let pad = format!("{key} {}", "0".repeat(COUNT_DIGITS));
                if let Some(at) = head.windows(pad.len()).position(|w| w == pad.as_bytes()) {
                    f.seek(SeekFrom::Start((at + key.len() + 1) as u64))?;
                    f.write_all(digits.as_bytes())?;
                }
            }
            f.seek(SeekFrom::End(0))?;
            f.flush()
        };
        let multi = self.padded;
        match self.out {
            Out::Csv(mut w) => w.flush().map_err(|e| io(&path, e))?,
            Out::Pcd(mut w, _) => {
                if multi {
                    patch(&mut w, &["WIDTH", "POINTS"]).map_err(|e| io(&path, e))?;
                }
                w.flush().map_err(|e| io(&path, e))?;
            }
            Out::Ply(mut w) => {
                if multi {
                    patch(&mut w, &["element vertex"]).map_err(|e| io(&path, e))?;
                }
                w.flush().map_err(|e| io(&path, e))?;
            }
            Out::Las(Some(w)) => las::close_las_writer(*w, &path)?,
            Out::Las(None) => {}
        }
        Ok(count)
    }

    /// The header, with the exact count or (`None`) a padded one to patch.
    fn header(&mut self, first: &PointCloud, count: Option<u64>) -> Result<(), FormatError> {
        self.header_written = true;
        self.padded = count.is_none();
        let digits = count.map_or_else(|| "0".repeat(COUNT_DIGITS), |c| c.to_string());
        let path = self.path.clone();
        match &mut self.out {
            Out::Csv(w) => csv::write_csv_header(w).map_err(|e| io(&path, e)),
            Out::Pcd(w, big) => {
                let b = pcd::needs_f8(first) || count.is_none();
                *big = Some(b);
                pcd::write_pcd_header(w, &digits, b).map_err(|e| io(&path, e))
            }
            Out::Ply(w) => ply::write_ply_header(w, &digits).map_err(|e| io(&path, e)),
            Out::Las(w) => {
                *w = Some(Box::new(las::las_writer(&path, first.origin)?));
                Ok(())
            }
        }
    }

    fn points(&mut self, c: &PointCloud) -> Result<(), FormatError> {
        self.count += c.len() as u64;
        let path = self.path.clone();
        match &mut self.out {
            Out::Csv(w) => csv::write_csv_rows(w, c).map_err(|e| io(&path, e)),
            Out::Pcd(w, big) => {
                pcd::write_pcd_points(w, c, big.unwrap_or(true)).map_err(|e| io(&path, e))
            }
            Out::Ply(w) => ply::write_ply_points(w, c).map_err(|e| io(&path, e)),
            Out::Las(Some(w)) => las::write_las_points(w, c),
            Out::Las(None) => Ok(()),
        }
    }
}
