//! A sensor on the network: data packets (UDP 2368 by default) and position packets (8308)
//! received on a thread, split into frames by the same decoder as files, the newest frames
//! kept for the UI, the stream optionally recorded to pcap (rotating by size), and the
//! health of the stream counted — rate, lost packets, wrong sizes, last packet — so a silent
//! or lossy sensor shows instead of freezing anything.
//!
//! Losses are counted twice and the larger count is reported: from the kernel's own count of
//! the datagrams it dropped because the socket's receive buffer was full (Linux: the
//! `SO_RXQ_OVFL` counter that comes with each datagram, and `SO_MEMINFO` when asked), and
//! from gaps in the sensor's clock (packets lost before they reached this computer, and the
//! only count on other systems). Datagrams are received whole (64 KiB) and recorded whole.

use std::collections::VecDeque;
use std::fs::File;
use std::io::BufWriter;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use super::splitter::FrameSplitter;
use crate::cloud::PointCloud;
use crate::hesai::{HesaiCalibration, HesaiModel, HesaiSplitter};
use crate::ouster::{OusterMetadata, OusterSplitter};
use crate::pcap::{MAX_RECORD_BYTES, PcapWriter, ethernet_udp_frame};
use crate::velodyne::packet::DataPacket;
use crate::velodyne::{
    DATA_PACKET_BYTES, DecodeOptions, POSITION_PACKET_BYTES, PositionPacket, parse_nmea,
};

/// Frames kept for the consumer; older ones are dropped (the UI shows the newest).
const KEEP_FRAMES: usize = 4;
/// The receive buffer for one datagram: the largest a UDP datagram can be.
const DATAGRAM_BYTES: usize = 1 << 16;
/// The largest UDP payload an IPv4 packet (what the recording's frames are) can carry.
const MAX_IPV4_PAYLOAD: usize = 65_535 - 28;

/// Where to listen for a sensor and what to do with its packets.
#[derive(Clone, Debug)]
pub struct ListenOptions {
    /// Where data packets arrive (e.g. 0.0.0.0:2368).
    pub data: SocketAddr,
    /// Where position packets arrive (e.g. 0.0.0.0:8308); None to ignore them.
    pub position: Option<SocketAddr>,
    /// How frames are decoded.
    pub decode: DecodeOptions,
    /// Record every packet to this pcap file (`name.pcap`, then `name-2.pcap`… past `rotate_bytes`).
    pub record: Option<PathBuf>,
    /// Start a new file after this many bytes (default 1 GiB).
    pub rotate_bytes: u64,
    /// The receive buffer asked of the kernel for the data socket, bytes (it grants at most
    /// its limit: `net.core.rmem_max` on Linux).
    pub receive_buffer: usize,
    /// An Ouster sensor's metadata: its lidar packets (port 7502) are decoded with it.
    pub ouster_metadata: Option<OusterMetadata>,
    /// A Hesai sensor's own angle table (else the one built in for its model).
    pub hesai_calibration: Option<HesaiCalibration>,
}

impl ListenOptions {
    /// Listening on all interfaces, data on `data_port`, no position port, no recording.
    pub fn on_port(data_port: u16) -> Self {
        Self {
            data: SocketAddr::from(([0, 0, 0, 0], data_port)),
            position: None,
            decode: DecodeOptions::default(),
            record: None,
            rotate_bytes: 1 << 30,
            receive_buffer: WANTED_RECEIVE_BUFFER,
            ouster_metadata: None,
            hesai_calibration: None,
        }
    }
}

/// What the listener has received and lost so far.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StreamHealth {
    /// Data packets received (Velodyne, Hesai or Ouster lidar packets).
    pub data_packets: u64,
    /// The sensor the packets are from, once one was recognised ("VLP-32C", "PandarXT32").
    pub sensor: Option<String>,
    /// Position (GPS) packets received.
    pub position_packets: u64,
    /// Datagrams of neither size (another device on the port?).
    pub wrong_size: u64,
    /// Datagrams of a data packet's size that are not Velodyne data packets (block flags,
    /// return mode): another device, or garbage.
    pub not_velodyne: u64,
    /// Data packets lost: the larger of `dropped_here` and `clock_gaps`.
    pub lost: u64,
    /// Datagrams the kernel dropped on the data socket because its receive buffer was full
    /// (this computer did not keep up); None where the system does not say (not Linux).
    pub dropped_here: Option<u64>,
    /// Data packets missing from the sensor's own clock (lost anywhere on the way).
    pub clock_gaps: u64,
    /// Frames completed.
    pub frames: u64,
    /// Frames dropped because the consumer did not take them in time.
    pub frames_dropped: u64,
    /// Data packets per second over the last second.
    pub rate_per_s: f64,
    /// When the last datagram arrived.
    pub last_packet: Option<Instant>,
    /// The last NMEA sentence from a position packet.
    pub last_nmea: Option<String>,
    /// Position packets whose NMEA could not be parsed.
    pub nmea_errors: u64,
    /// Bytes written to the recording.
    pub recorded_bytes: u64,
    /// The file being recorded to.
    pub recording: Option<PathBuf>,
    /// The last error of the receiving thread (the listener stops on it).
    pub error: Option<String>,
    /// The data socket's receive buffer as the kernel granted it, bytes.
    pub receive_buffer: Option<usize>,
    /// The receive buffer that was asked for, bytes.
    pub receive_buffer_asked: usize,
}

impl StreamHealth {
    /// One line for a status bar.
    pub fn summary(&self, silent_after: Duration) -> String {
        let silent = self.last_packet.is_none_or(|t| t.elapsed() > silent_after);
        if let Some(e) = &self.error {
            return e.clone();
        }
        if silent {
            return match self.last_packet {
                None => {
                    "no packets yet: is the sensor on this network and sending to this port?".into()
                }
                Some(t) => format!(
                    "no packets for {:.0} s: the sensor stopped sending (power, cable, or its destination address changed)",
                    t.elapsed().as_secs_f64()
                ),
            };
        }
        format!(
            "{:.0} packets/s · {} frames · {} lost{}{}",
            self.rate_per_s,
            self.frames,
            self.lost,
            self.strays(" · "),
            self.buffer_hint()
                .map_or(String::new(), |h| format!(" ({h})"))
        )
    }

    /// The losses and where they were counted, e.g. "1200 lost: 1200 dropped by this
    /// computer, 37 missing in the sensor's clock".
    pub fn losses(&self) -> String {
        match self.dropped_here {
            Some(d) if self.lost > 0 => format!(
                "{} lost: {d} dropped by this computer, {} missing in the sensor's clock",
                self.lost, self.clock_gaps
            ),
            _ => format!("{} lost", self.lost),
        }
    }

    /// Datagrams that were not Velodyne packets, each kind after `sep`; empty when none.
    pub fn strays(&self, sep: &str) -> String {
        let mut out = String::new();
        if self.wrong_size > 0 {
            out += &format!(
                "{sep}{} datagram{} of the wrong size",
                self.wrong_size,
                if self.wrong_size == 1 { "" } else { "s" }
            );
        }
        if self.not_velodyne > 0 {
            out += &format!(
                "{sep}{} of a data packet's size but not Velodyne data",
                self.not_velodyne
            );
        }
        out
    }

    /// With losses and a receive buffer smaller than asked: what it is and the cure.
    pub fn buffer_hint(&self) -> Option<String> {
        let granted = self.receive_buffer?;
        let asked = self.receive_buffer_asked;
        (self.lost > 0 && granted < asked).then(|| {
            format!(
                "the system buffers only {} KB of packets of the {} KB asked: {} and listen again",
                granted / 1024,
                asked / 1024,
                raise_buffer_command(asked)
            )
        })
    }
}

/// How to let a socket buffer `bytes` on this system.
fn raise_buffer_command(bytes: usize) -> String {
    if cfg!(target_os = "linux") {
        format!("`sudo sysctl -w net.core.rmem_max={bytes}`")
    } else if cfg!(target_os = "macos") || cfg!(target_os = "freebsd") {
        // The limit counts the kernel's bookkeeping too.
        format!("`sudo sysctl -w kern.ipc.maxsockbuf={}`", bytes * 2)
    } else {
        "raise the system's limit on UDP receive buffers".into()
    }
}

/// Why listening or recording could not start.
#[derive(Debug, thiserror::Error)]
pub enum ListenError {
    /// Another program holds the UDP port.
    #[error(
        "UDP port {port} on {ip} is in use (another Velodyne viewer, a ROS driver or a second tiepoint?); close it or listen on another port"
    )]
    PortInUse {
        /// The address asked for.
        ip: String,
        /// The port asked for.
        port: u16,
    },
    /// The socket could not be bound.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: SocketAddr,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The recording file could not be created.
    #[error("cannot record to {path}: {source}")]
    Record {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

struct Shared {
    frames: Mutex<VecDeque<PointCloud>>,
    health: Mutex<StreamHealth>,
    stop: AtomicBool,
    /// The kernel's drop counter of the data socket (locked after `health`).
    drops: Mutex<DropCounter>,
}

/// The kernel's drop counter (a wrapping u32, read from each datagram and when asked),
/// made a running total.
#[derive(Debug, Default)]
struct DropCounter {
    last: u32,
    total: u64,
}

impl DropCounter {
    /// Takes a reading; one older than the last (it came with a datagram queued before the
    /// last drops) changes nothing.
    fn update(&mut self, reading: u32) -> u64 {
        let d = reading.wrapping_sub(self.last);
        if d < 1 << 31 {
            self.total += u64::from(d);
            self.last = reading;
        }
        self.total
    }
}

impl Shared {
    /// Takes a reading of the kernel's drop counter into `h`.
    fn count_drops(&self, h: &mut StreamHealth, reading: u32) {
        if let Ok(mut c) = self.drops.lock() {
            h.dropped_here = Some(c.update(reading));
        }
        h.lost = h.clock_gaps.max(h.dropped_here.unwrap_or(0));
    }
}

/// A sensor received live on a background thread: frames and health to poll.
pub struct Listener {
    shared: Arc<Shared>,
    recorder: Arc<Mutex<Option<Recorder>>>,
    /// The data socket again, to ask the kernel for its drop count.
    query: Option<UdpSocket>,
    /// The address the data socket is bound to (the actual port when 0 was asked).
    pub data_addr: SocketAddr,
}

fn bind(addr: SocketAddr) -> Result<UdpSocket, ListenError> {
    let s = UdpSocket::bind(addr).map_err(|e| {
        if e.kind() == std::io::ErrorKind::AddrInUse {
            ListenError::PortInUse {
                ip: addr.ip().to_string(),
                port: addr.port(),
            }
        } else {
            ListenError::Bind { addr, source: e }
        }
    })?;
    s.set_read_timeout(Some(Duration::from_millis(100)))
        .map_err(|e| ListenError::Bind { addr, source: e })?;
    Ok(s)
}

/// What the data socket asks the kernel to buffer: ~2.5 s of a dual-return VLP-32C, so a busy
/// laptop does not drop packets while the receiving thread waits for a core.
pub const WANTED_RECEIVE_BUFFER: usize = 8 << 20;

/// Asks for a receive buffer of `want` bytes and returns what the kernel granted (it caps
/// the ask at `net.core.rmem_max`), when it says.
#[cfg(unix)]
fn enlarge_receive_buffer(s: &UdpSocket, want: usize) -> Option<usize> {
    use std::os::fd::AsRawFd;
    let fd = s.as_raw_fd();
    let len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    let want = libc::c_int::try_from(want).unwrap_or(libc::c_int::MAX);
    // SAFETY: setsockopt/getsockopt with a c_int option value on a socket we own.
    unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&want as *const libc::c_int).cast(),
            len,
        );
        let mut got: libc::c_int = 0;
        let mut got_len = len;
        let ok = libc::getsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&mut got as *mut libc::c_int).cast(),
            &mut got_len,
        ) == 0;
        // Linux reports twice the usable size (it counts its bookkeeping).
        ok.then(|| {
            usize::try_from(got).unwrap_or(0) / if cfg!(target_os = "linux") { 2 } else { 1 }
        })
    }
}

#[cfg(not(unix))]
fn enlarge_receive_buffer(_: &UdpSocket, _: usize) -> Option<usize> {
    None
}

/// One datagram taken off a socket.
struct Received {
    /// Its length (more than was stored when it was `truncated`).
    len: usize,
    from: SocketAddr,
    truncated: bool,
    /// The kernel's drop counter when it was queued, where the system says.
    drops: Option<u32>,
}

/// The kernel's count of datagrams dropped on a socket (Linux), and a receive that reads it.
#[cfg(target_os = "linux")]
mod kernel {
    use std::io;
    use std::mem::{size_of, size_of_val, zeroed};
    use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6, UdpSocket};
    use std::os::fd::AsRawFd;

    use super::Received;

    /// Asks the kernel to hand its drop counter over with every datagram (SO_RXQ_OVFL);
    /// false when it will not.
    pub fn count_drops(s: &UdpSocket) -> bool {
        let on: libc::c_int = 1;
        // SAFETY: setsockopt with a c_int option value on a socket we own.
        unsafe {
            libc::setsockopt(
                s.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RXQ_OVFL,
                (&on as *const libc::c_int).cast(),
                size_of::<libc::c_int>() as libc::socklen_t,
            ) == 0
        }
    }

    /// The drop counter now (SO_MEMINFO, Linux 4.6 on), None where the kernel does not say.
    pub fn drops_now(s: &UdpSocket) -> Option<u32> {
        let mut info = [0u32; 16];
        let mut len = size_of_val(&info) as libc::socklen_t;
        // SAFETY: getsockopt into a u32 array of the length given; the kernel writes at most
        // that many bytes and says how many.
        let ok = unsafe {
            libc::getsockopt(
                s.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_MEMINFO,
                info.as_mut_ptr().cast(),
                &mut len,
            )
        } == 0;
        let at = libc::SK_MEMINFO_DROPS as usize;
        (ok && len as usize >= (at + 1) * 4).then(|| info[at])
    }

    /// recvmsg: the datagram into `buf`, its sender, its true length, and the drop counter.
    pub fn receive(s: &UdpSocket, buf: &mut [u8]) -> io::Result<Received> {
        // SAFETY: all-zero is a valid sockaddr_storage and msghdr.
        let mut addr: libc::sockaddr_storage = unsafe { zeroed() };
        let mut iov = libc::iovec {
            iov_base: buf.as_mut_ptr().cast(),
            iov_len: buf.len(),
        };
        // Room for the SO_RXQ_OVFL message (a u32), aligned as a cmsghdr must be.
        let mut control = [0u64; 8];
        let mut msg: libc::msghdr = unsafe { zeroed() };
        msg.msg_name = (&mut addr as *mut libc::sockaddr_storage).cast();
        msg.msg_namelen = size_of::<libc::sockaddr_storage>() as libc::socklen_t;
        msg.msg_iov = &mut iov;
        msg.msg_iovlen = 1;
        msg.msg_control = control.as_mut_ptr().cast();
        msg.msg_controllen = size_of_val(&control) as _;
        // SAFETY: msg points at live buffers of the lengths it states. MSG_TRUNC: the
        // result is the datagram's true length even when it did not fit.
        let n = unsafe { libc::recvmsg(s.as_raw_fd(), &mut msg, libc::MSG_TRUNC) };
        if n < 0 {
            return Err(io::Error::last_os_error());
        }
        let mut drops = None;
        // SAFETY: walks the control messages the kernel wrote within msg_controllen.
        unsafe {
            let mut c = libc::CMSG_FIRSTHDR(&msg);
            while !c.is_null() {
                if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SO_RXQ_OVFL {
                    drops = Some(std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<u32>()));
                }
                c = libc::CMSG_NXTHDR(&msg, c);
            }
        }
        let from = match i32::from(addr.ss_family) {
            libc::AF_INET => {
                // SAFETY: the kernel wrote a sockaddr_in for an AF_INET sender.
                let a = unsafe {
                    &*(&addr as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>()
                };
                SocketAddr::V4(SocketAddrV4::new(
                    Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr)),
                    u16::from_be(a.sin_port),
                ))
            }
            libc::AF_INET6 => {
                // SAFETY: the kernel wrote a sockaddr_in6 for an AF_INET6 sender.
                let a = unsafe {
                    &*(&addr as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>()
                };
                SocketAddr::V6(SocketAddrV6::new(
                    Ipv6Addr::from(a.sin6_addr.s6_addr),
                    u16::from_be(a.sin6_port),
                    a.sin6_flowinfo,
                    a.sin6_scope_id,
                ))
            }
            _ => SocketAddr::from(([0, 0, 0, 0], 0)),
        };
        let len = n as usize;
        Ok(Received {
            len,
            from,
            truncated: msg.msg_flags & libc::MSG_TRUNC != 0 || len > buf.len(),
            drops,
        })
    }
}

/// Elsewhere: no kernel count (losses come from the sensor's clock alone).
#[cfg(not(target_os = "linux"))]
mod kernel {
    use std::io;
    use std::net::UdpSocket;

    use super::Received;

    pub fn count_drops(_: &UdpSocket) -> bool {
        false
    }

    pub fn drops_now(_: &UdpSocket) -> Option<u32> {
        None
    }

    pub fn receive(s: &UdpSocket, buf: &mut [u8]) -> io::Result<Received> {
        let (len, from) = s.recv_from(buf)?;
        Ok(Received {
            len,
            from,
            truncated: false,
            drops: None,
        })
    }
}

struct Recorder {
    base: PathBuf,
    part: u32,
    writer: PcapWriter<BufWriter<File>>,
    bytes: u64,
    rotate: u64,
}

impl Recorder {
    fn part_path(base: &Path, part: u32) -> PathBuf {
        if part == 1 {
            return base.to_path_buf();
        }
        let stem = base
            .file_stem()
            .map_or("capture".into(), |s| s.to_string_lossy().to_string());
        base.with_file_name(format!("{stem}-{part}.pcap"))
    }

    fn open(base: &Path, part: u32, rotate: u64) -> std::io::Result<Self> {
        let f = File::create(Self::part_path(base, part))?;
        Ok(Self {
            base: base.to_path_buf(),
            part,
            // The snapshot length: room for a whole 64 KiB datagram with its headers.
            writer: PcapWriter::with_snaplen(BufWriter::new(f), true, MAX_RECORD_BYTES as u32)?,
            bytes: 24,
            rotate,
        })
    }

    /// Writes a datagram of `original_len` bytes (`payload` is what was received of it).
    fn write(
        &mut self,
        from: SocketAddr,
        to_port: u16,
        payload: &[u8],
        original_len: usize,
    ) -> std::io::Result<()> {
        if self.bytes > self.rotate {
            *self = Self::open(&self.base, self.part + 1, self.rotate)?;
        }
        let ip = match from {
            SocketAddr::V4(a) => a.ip().octets(),
            SocketAddr::V6(_) => [0, 0, 0, 0],
        };
        // Whole, unless it does not fit an IPv4 frame (an IPv6 jumbo): then its start, with
        // its true length in the record header.
        let kept = &payload[..payload.len().min(MAX_IPV4_PAYLOAD)];
        let frame = ethernet_udp_frame(ip, [255, 255, 255, 255], from.port(), to_port, kept);
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i64);
        let whole = frame.len() - kept.len() + original_len.max(kept.len());
        self.writer.write_captured(now, &frame, whole)?;
        self.bytes += 16 + frame.len() as u64;
        Ok(())
    }

    fn path(&self) -> PathBuf {
        Self::part_path(&self.base, self.part)
    }
}

impl Listener {
    /// Binds the sockets and starts receiving.
    pub fn start(options: ListenOptions) -> Result<Self, ListenError> {
        let data = bind(options.data)?;
        let receive_buffer = enlarge_receive_buffer(&data, options.receive_buffer);
        let counting_drops = kernel::count_drops(&data);
        let query = data.try_clone().ok();
        let data_addr = data.local_addr().map_err(|e| ListenError::Bind {
            addr: options.data,
            source: e,
        })?;
        let position = options.position.map(bind).transpose()?;
        let recorder = options
            .record
            .as_ref()
            .map(|p| {
                Recorder::open(p, 1, options.rotate_bytes).map_err(|e| ListenError::Record {
                    path: p.clone(),
                    source: e,
                })
            })
            .transpose()?;
        let shared = Arc::new(Shared {
            frames: Mutex::new(VecDeque::new()),
            health: Mutex::new(StreamHealth {
                receive_buffer,
                receive_buffer_asked: options.receive_buffer,
                dropped_here: counting_drops.then_some(0),
                ..StreamHealth::default()
            }),
            stop: AtomicBool::new(false),
            drops: Mutex::new(DropCounter::default()),
        });
        let recorder = Arc::new(Mutex::new(recorder));
        if let Some(pos) = position {
            let (shared, recorder) = (shared.clone(), recorder.clone());
            let port = pos.local_addr().map_or(8308, |a| a.port());
            let _ = std::thread::Builder::new()
                .name("live-position".into())
                .spawn(move || position_loop(&pos, port, &shared, &recorder));
        }
        let s = shared.clone();
        let port = data_addr.port();
        let vendors = Vendors {
            decode: options.decode.clone(),
            ouster: options
                .ouster_metadata
                .map(|m| OusterSplitter::new(m, options.decode.clone())),
            hesai_table: options.hesai_calibration.clone(),
            hesai: None,
        };
        let _ = std::thread::Builder::new().name("live-data".into()).spawn({
            let recorder = recorder.clone();
            move || data_loop(&data, port, vendors, &s, &recorder)
        });
        Ok(Self {
            shared,
            recorder,
            query,
            data_addr,
        })
    }

    /// Frames completed since the last call, oldest first (at most the newest few).
    pub fn take_frames(&self) -> Vec<PointCloud> {
        self.shared
            .frames
            .lock()
            .map(|mut f| f.drain(..).collect())
            .unwrap_or_default()
    }

    /// The stream's health now (with the kernel's latest drop count, where it says).
    pub fn health(&self) -> StreamHealth {
        let Ok(mut h) = self.shared.health.lock() else {
            return StreamHealth::default();
        };
        if h.dropped_here.is_some()
            && let Some(reading) = self.query.as_ref().and_then(kernel::drops_now)
        {
            self.shared.count_drops(&mut h, reading);
        }
        h.clone()
    }

    /// Asks the receiving thread to stop (it ends at its next timeout).
    pub fn stop(&self) {
        self.shared.stop.store(true, Ordering::SeqCst);
    }

    /// Starts recording every packet from now on (`path`, then `path-2.pcap`… past
    /// `rotate_bytes`).
    pub fn start_recording(&self, path: &Path, rotate_bytes: u64) -> Result<(), ListenError> {
        let rec = Recorder::open(path, 1, rotate_bytes).map_err(|e| ListenError::Record {
            path: path.to_path_buf(),
            source: e,
        })?;
        if let Ok(mut r) = self.recorder.lock() {
            *r = Some(rec);
        }
        Ok(())
    }

    /// Whether packets are being recorded.
    pub fn is_recording(&self) -> bool {
        self.recorder.lock().is_ok_and(|r| r.is_some())
    }

    /// Ends the recording (the file is complete and can be opened); listening goes on.
    pub fn finish_recording(&self) -> Option<PathBuf> {
        let rec = self.recorder.lock().ok()?.take()?;
        let path = rec.path();
        drop(rec);
        Some(path)
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The decoders of the sensors other than Velodyne that packets on the port may come from.
struct Vendors {
    decode: DecodeOptions,
    ouster: Option<OusterSplitter>,
    hesai_table: Option<HesaiCalibration>,
    hesai: Option<HesaiSplitter>,
}

impl Vendors {
    /// Frames completed by a packet that is not Velodyne's; `None` when no decoder takes it.
    fn push(&mut self, payload: &[u8], h: &mut StreamHealth) -> Option<Vec<PointCloud>> {
        let now_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i64);
        if let Some(o) = self.ouster.as_mut()
            && o.accepts(payload)
        {
            return o.push(payload, now_ns);
        }
        let model = HesaiModel::detect(payload)?;
        if self.hesai.as_ref().is_none_or(|s| s.model() != model) {
            match HesaiSplitter::new(model, self.hesai_table.as_ref(), self.decode.clone()) {
                Ok(s) => {
                    h.sensor = Some(model.name().to_string());
                    self.hesai = Some(s);
                }
                Err(e) => {
                    h.error = Some(e.to_string());
                    return None;
                }
            }
        }
        self.hesai.as_mut()?.push(payload, now_ns)
    }
}

fn data_loop(
    socket: &UdpSocket,
    port: u16,
    mut vendors: Vendors,
    shared: &Shared,
    recorder: &Mutex<Option<Recorder>>,
) {
    let mut splitter = FrameSplitter::new(vendors.decode.clone(), 0);
    let mut buf = vec![0u8; DATAGRAM_BYTES];
    let mut window: VecDeque<Instant> = VecDeque::new();
    let mut prev_ts: Option<u32> = None;
    while !shared.stop.load(Ordering::SeqCst) {
        let got = match kernel::receive(socket, &mut buf) {
            Ok(r) => r,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                continue;
            }
            Err(e) => {
                if let Ok(mut h) = shared.health.lock() {
                    h.error = Some(format!("receiving on port {port} failed: {e}"));
                }
                return;
            }
        };
        let now = Instant::now();
        let payload = &buf[..got.len.min(buf.len())];
        record(recorder, shared, got.from, port, payload, got.len);
        let mut h = match shared.health.lock() {
            Ok(h) => h,
            Err(_) => return,
        };
        h.last_packet = Some(now);
        if let Some(reading) = got.drops {
            shared.count_drops(&mut h, reading);
        }
        if got.truncated {
            h.wrong_size += 1;
            continue;
        }
        if got.len != DATA_PACKET_BYTES {
            // Not Velodyne's size: an Ouster or Hesai sensor's, or a stray.
            let Some(done) = vendors.push(payload, &mut h) else {
                h.wrong_size += 1;
                continue;
            };
            if h.sensor.is_none()
                && let Some(o) = &vendors.ouster
            {
                h.sensor = Some(o.model_name().to_string());
            }
            h.data_packets += 1;
            window.push_back(now);
            while window
                .front()
                .is_some_and(|t| now - *t > Duration::from_secs(1))
            {
                window.pop_front();
            }
            h.rate_per_s = window.len() as f64;
            drop(h);
            if !done.is_empty() {
                let (Ok(mut frames), Ok(mut h)) = (shared.frames.lock(), shared.health.lock())
                else {
                    return;
                };
                for f in done {
                    h.frames += 1;
                    frames.push_back(f);
                    if frames.len() > KEEP_FRAMES {
                        frames.pop_front();
                        h.frames_dropped += 1;
                    }
                }
            }
            continue;
        }
        let Some(p) = DataPacket::parse(payload).filter(DataPacket::is_well_formed) else {
            h.not_velodyne += 1;
            continue;
        };
        h.data_packets += 1;
        window.push_back(now);
        while window
            .front()
            .is_some_and(|t| now - *t > Duration::from_secs(1))
        {
            window.pop_front();
        }
        h.rate_per_s = window.len() as f64;
        if let Some((model, mode)) = splitter.model() {
            let ts = p.timestamp_us();
            if let Some(prev) = prev_ts {
                let d = f64::from(ts.wrapping_sub(prev));
                let period = model.packet_period_us(mode);
                if d > 1.5 * period && d < 1e6 {
                    h.clock_gaps += ((d / period).round() as u64).saturating_sub(1);
                    h.lost = h.clock_gaps.max(h.dropped_here.unwrap_or(0));
                }
            }
            prev_ts = Some(ts);
        }
        drop(h);
        let done = splitter.push(payload);
        if let Some(e) = splitter.error.take()
            && let Ok(mut h) = shared.health.lock()
        {
            h.error = Some(e);
        }
        if done.is_empty() {
            continue;
        }
        let (Ok(mut frames), Ok(mut h)) = (shared.frames.lock(), shared.health.lock()) else {
            return;
        };
        for f in done {
            h.frames += 1;
            frames.push_back(f);
            if frames.len() > KEEP_FRAMES {
                frames.pop_front();
                h.frames_dropped += 1;
            }
        }
    }
}

fn position_loop(
    socket: &UdpSocket,
    port: u16,
    shared: &Shared,
    recorder: &Mutex<Option<Recorder>>,
) {
    let mut buf = vec![0u8; DATAGRAM_BYTES];
    while !shared.stop.load(Ordering::SeqCst) {
        let Ok(got) = kernel::receive(socket, &mut buf) else {
            continue;
        };
        let payload = &buf[..got.len.min(buf.len())];
        record(recorder, shared, got.from, port, payload, got.len);
        let Ok(mut h) = shared.health.lock() else {
            return;
        };
        if got.truncated || got.len != POSITION_PACKET_BYTES {
            h.wrong_size += 1;
            continue;
        }
        h.position_packets += 1;
        if let Some(s) = PositionPacket::parse(payload).and_then(|p| p.nmea()) {
            match parse_nmea(s) {
                Ok(_) => h.last_nmea = Some(s.trim().to_string()),
                Err(_) => h.nmea_errors += 1,
            }
        }
    }
}

fn record(
    recorder: &Mutex<Option<Recorder>>,
    shared: &Shared,
    from: SocketAddr,
    port: u16,
    payload: &[u8],
    original_len: usize,
) {
    let Ok(mut r) = recorder.lock() else { return };
    let Some(rec) = r.as_mut() else { return };
    let result = rec.write(from, port, payload, original_len);
    if let Ok(mut h) = shared.health.lock() {
        match result {
            Ok(()) => {
                h.recorded_bytes += payload.len() as u64;
                h.recording = Some(rec.path());
            }
            Err(e) => {
                h.error = Some(format!(
                    "recording to {} stopped: {e}",
                    rec.path().display()
                ));
                *r = None;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_data_socket_asks_for_a_large_buffer_and_losses_with_a_small_one_say_the_cure() {
        let l = Listener::start(ListenOptions {
            data: "127.0.0.1:0".parse().unwrap(),
            ..ListenOptions::on_port(0)
        })
        .unwrap();
        let granted = l.health().receive_buffer;
        #[cfg(target_os = "linux")]
        {
            // At least the kernel's default, at most what was asked.
            let b = granted.expect("the kernel says what it granted");
            assert!((100_000..=WANTED_RECEIVE_BUFFER).contains(&b), "{b}");
        }
        let _ = granted;
        // The kernel's default buffer, and half the ask (rmem_max 4 MiB): both say the cure.
        for granted in [212_992 / 2, WANTED_RECEIVE_BUFFER / 2] {
            let h = StreamHealth {
                data_packets: 1000,
                lost: 12,
                last_packet: Some(Instant::now()),
                receive_buffer: Some(granted),
                receive_buffer_asked: WANTED_RECEIVE_BUFFER,
                ..StreamHealth::default()
            };
            let text = h.summary(Duration::from_secs(2));
            assert!(
                text.contains("12 lost")
                    && text.contains(&format!("only {} KB", granted / 1024))
                    && text.contains("8192 KB asked"),
                "{text}"
            );
            #[cfg(target_os = "linux")]
            assert!(text.contains("net.core.rmem_max=8388608"), "{text}");
            let fine = StreamHealth {
                lost: 0,
                ..h.clone()
            };
            assert!(fine.buffer_hint().is_none());
            assert!(
                !fine
                    .summary(Duration::from_secs(2))
                    .contains("buffers only")
            );
            // All that was asked, granted: losses are not the buffer's fault.
            let granted_all = StreamHealth {
                receive_buffer: Some(WANTED_RECEIVE_BUFFER),
                ..h.clone()
            };
            assert!(granted_all.buffer_hint().is_none());
        }
    }

    #[test]
    fn the_kernel_drop_counter_becomes_a_running_total() {
        let mut c = DropCounter::default();
        assert_eq!(c.update(0), 0);
        assert_eq!(c.update(10), 10);
        // A reading from a datagram queued before the last drops: no change.
        assert_eq!(c.update(7), 10);
        assert_eq!(c.update(25), 25);
        // The u32 wraps.
        let mut w = DropCounter {
            last: u32::MAX - 4,
            total: u64::from(u32::MAX - 4),
        };
        assert_eq!(w.update(5), u64::from(u32::MAX) + 6);
    }
}
