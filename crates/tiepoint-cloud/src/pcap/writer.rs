//! A classic pcap writer (little-endian, µs or ns, Ethernet): what tiepoint records and
//! simulates, readable by every tool.

use std::io::{self, Write};

use super::net::ethernet_udp_frame;

/// Writes a classic pcap (Ethernet link type) record by record.
pub struct PcapWriter<W: Write> {
    out: W,
    nanosecond: bool,
}

impl<W: Write> PcapWriter<W> {
    /// A writer whose file header gives a snapshot length of 65,535 bytes (what the
    /// simulator writes: the bundled sample site regenerates byte for byte).
    pub fn new(out: W, nanosecond: bool) -> io::Result<Self> {
        Self::with_snaplen(out, nanosecond, 65_535)
    }

    /// A writer whose file header gives `snaplen`, the largest record it will hold (a
    /// recorder of whole datagrams needs more than 65,535 with the headers).
    pub fn with_snaplen(mut out: W, nanosecond: bool, snaplen: u32) -> io::Result<Self> {
        let magic: u32 = if nanosecond { 0xa1b2_3c4d } else { 0xa1b2_c3d4 };
        out.write_all(&magic.to_le_bytes())?;
        out.write_all(&2u16.to_le_bytes())?;
        out.write_all(&4u16.to_le_bytes())?;
        out.write_all(&0i32.to_le_bytes())?;
        out.write_all(&0u32.to_le_bytes())?;
        out.write_all(&snaplen.to_le_bytes())?;
        out.write_all(&1u32.to_le_bytes())?; // Ethernet
        Ok(Self { out, nanosecond })
    }

    /// Writes one link-layer frame captured at `timestamp_ns` (ns since the Unix epoch).
    pub fn write_frame(&mut self, timestamp_ns: i64, frame: &[u8]) -> io::Result<()> {
        self.write_captured(timestamp_ns, frame, frame.len())
    }

    /// Writes the captured start of a frame that was `original_len` bytes long: the record
    /// header keeps both lengths, as pcap does for a packet cut short.
    pub fn write_captured(
        &mut self,
        timestamp_ns: i64,
        frame: &[u8],
        original_len: usize,
    ) -> io::Result<()> {
        let ts = timestamp_ns.max(0);
        let secs = (ts / 1_000_000_000) as u32;
        let sub = ts % 1_000_000_000;
        let frac = if self.nanosecond { sub } else { sub / 1000 } as u32;
        self.out.write_all(&secs.to_le_bytes())?;
        self.out.write_all(&frac.to_le_bytes())?;
        let original = u32::try_from(original_len.max(frame.len())).unwrap_or(u32::MAX);
        self.out.write_all(&(frame.len() as u32).to_le_bytes())?;
        self.out.write_all(&original.to_le_bytes())?;
        self.out.write_all(frame)
    }

    /// Writes a UDP payload as a broadcast from the sensor's default address.
    pub fn write_udp(
        &mut self,
        timestamp_ns: i64,
        src_ip: [u8; 4],
        port: u16,
        payload: &[u8],
    ) -> io::Result<()> {
        let frame = ethernet_udp_frame(src_ip, [255, 255, 255, 255], port, port, payload);
        self.write_frame(timestamp_ns, &frame)
    }

    /// The underlying writer (flushing is the caller's).
    pub fn into_inner(self) -> W {
        self.out
    }
}
