//! Packet captures: classic pcap (µs or ns timestamps, either byte order) and pcapng, read
//! record by record with the byte offset of every record so a frame index can seek back to
//! it; the link, VLAN, IPv4 and UDP layers; and a classic pcap writer.

mod net;
mod reader;
mod writer;

pub use net::{LinkType, UdpDatagram, ethernet_udp_frame, udp_datagram};
pub use reader::{CaptureFormat, PcapError, PcapReader, Record};
pub use writer::PcapWriter;

/// The largest record we accept: 256 KiB covers jumbo frames with room to spare, so a
/// corrupt length field cannot make us allocate gigabytes.
pub const MAX_RECORD_BYTES: usize = 256 * 1024;
