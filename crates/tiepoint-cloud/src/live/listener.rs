//! A sensor on the network: data packets (UDP 2368 by default) and position packets (8308)
//! received on a thread, split into frames by the same decoder as files, the newest frames
//! kept for the UI, the stream optionally recorded to pcap (rotating by size), and the
//! health of the stream counted — rate, lost packets, wrong sizes, last packet — so a silent
//! or lossy sensor shows instead of freezing anything.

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
use crate::pcap::{PcapWriter, ethernet_udp_frame};
use crate::velodyne::packet::DataPacket;
use crate::velodyne::{
    DATA_PACKET_BYTES, DecodeOptions, POSITION_PACKET_BYTES, PositionPacket, parse_nmea,
};

/// Frames kept for the consumer; older ones are dropped (the UI shows the newest).
const KEEP_FRAMES: usize = 4;

#[derive(Clone, Debug)]
pub struct ListenOptions {
    /// Where data packets arrive (e.g. 0.0.0.0:2368).
    pub data: SocketAddr,
    /// Where position packets arrive (e.g. 0.0.0.0:8308); None to ignore them.
    pub position: Option<SocketAddr>,
    pub decode: DecodeOptions,
    /// Record every packet to this pcap file (`name.pcap`, then `name-2.pcap`… past `rotate_bytes`).
    pub record: Option<PathBuf>,
    pub rotate_bytes: u64,
}

impl ListenOptions {
    pub fn on_port(data_port: u16) -> Self {
        Self {
            data: SocketAddr::from(([0, 0, 0, 0], data_port)),
            position: None,
            decode: DecodeOptions::default(),
            record: None,
            rotate_bytes: 1 << 30,
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct StreamHealth {
    pub data_packets: u64,
    pub position_packets: u64,
    /// Datagrams of neither size (another device on the port?).
    pub wrong_size: u64,
    /// Data packets missing, from gaps in the packets' own clock.
    pub lost: u64,
    pub frames: u64,
    /// Frames dropped because the consumer did not take them in time.
    pub frames_dropped: u64,
    /// Data packets per second over the last second.
    pub rate_per_s: f64,
    pub last_packet: Option<Instant>,
    pub last_nmea: Option<String>,
    pub nmea_errors: u64,
    pub recorded_bytes: u64,
    pub recording: Option<PathBuf>,
    pub error: Option<String>,
    /// The data socket's receive buffer as the kernel granted it, bytes.
    pub receive_buffer: Option<usize>,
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
            if self.wrong_size > 0 {
                format!(" · {} datagrams of the wrong size", self.wrong_size)
            } else {
                String::new()
            },
            match self.receive_buffer {
                // Losses with a small kernel buffer: the usual cure on Linux.
                Some(b) if self.lost > 0 && b < WANTED_RECEIVE_BUFFER / 2 => format!(
                    " (the system buffers only {} KB of packets: `sudo sysctl -w net.core.rmem_max={WANTED_RECEIVE_BUFFER}` and listen again)",
                    b / 1024
                ),
                _ => String::new(),
            }
        )
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ListenError {
    #[error(
        "UDP port {port} on {ip} is in use (another Velodyne viewer, a ROS driver or a second tiepoint?); close it or listen on another port"
    )]
    PortInUse { ip: String, port: u16 },
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("cannot record to {path}: {source}")]
    Record {
        path: PathBuf,
        source: std::io::Error,
    },
}

struct Shared {
    frames: Mutex<VecDeque<PointCloud>>,
    health: Mutex<StreamHealth>,
    stop: AtomicBool,
}

pub struct Listener {
    shared: Arc<Shared>,
    recorder: Arc<Mutex<Option<Recorder>>>,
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

/// Asks for a [`WANTED_RECEIVE_BUFFER`] and returns what the kernel granted (it caps the ask
/// at `net.core.rmem_max`), when it says.
#[cfg(unix)]
fn enlarge_receive_buffer(s: &UdpSocket) -> Option<usize> {
    use std::os::fd::AsRawFd;
    let fd = s.as_raw_fd();
    let len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    let want = WANTED_RECEIVE_BUFFER as libc::c_int;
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
fn enlarge_receive_buffer(_: &UdpSocket) -> Option<usize> {
    None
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
            writer: PcapWriter::new(BufWriter::new(f), true)?,
            bytes: 24,
            rotate,
        })
    }

    fn write(&mut self, from: SocketAddr, to_port: u16, payload: &[u8]) -> std::io::Result<()> {
        if self.bytes > self.rotate {
            *self = Self::open(&self.base, self.part + 1, self.rotate)?;
        }
        let ip = match from {
            SocketAddr::V4(a) => a.ip().octets(),
            SocketAddr::V6(_) => [0, 0, 0, 0],
        };
        let frame = ethernet_udp_frame(ip, [255, 255, 255, 255], from.port(), to_port, payload);
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i64);
        self.writer.write_frame(now, &frame)?;
        self.bytes += 16 + frame.len() as u64;
        Ok(())
    }

    fn path(&self) -> PathBuf {
        Self::part_path(&self.base, self.part)
    }
}

impl Listener {
    pub fn start(options: ListenOptions) -> Result<Self, ListenError> {
        let data = bind(options.data)?;
        let receive_buffer = enlarge_receive_buffer(&data);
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
                ..StreamHealth::default()
            }),
            stop: AtomicBool::new(false),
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
        let decode = options.decode.clone();
        let _ = std::thread::Builder::new().name("live-data".into()).spawn({
            let recorder = recorder.clone();
            move || data_loop(&data, port, decode, &s, &recorder)
        });
        Ok(Self {
            shared,
            recorder,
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

    pub fn health(&self) -> StreamHealth {
        self.shared
            .health
            .lock()
            .map(|h| h.clone())
            .unwrap_or_default()
    }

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

fn data_loop(
    socket: &UdpSocket,
    port: u16,
    decode: DecodeOptions,
    shared: &Shared,
    recorder: &Mutex<Option<Recorder>>,
) {
    let mut splitter = FrameSplitter::new(decode, 0);
    let mut buf = vec![0u8; 2048];
    let mut window: VecDeque<Instant> = VecDeque::new();
    let mut prev_ts: Option<u32> = None;
    while !shared.stop.load(Ordering::SeqCst) {
        let (n, from) = match socket.recv_from(&mut buf) {
            Ok(r) => r,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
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
        let payload = &buf[..n];
        record(recorder, shared, from, port, payload);
        let mut h = match shared.health.lock() {
            Ok(h) => h,
            Err(_) => return,
        };
        h.last_packet = Some(now);
        if n != DATA_PACKET_BYTES {
            h.wrong_size += 1;
            continue;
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
        if let (Some(p), Some((model, mode))) = (DataPacket::parse(payload), splitter.model()) {
            let ts = p.timestamp_us();
            if let Some(prev) = prev_ts {
                let d = f64::from(ts.wrapping_sub(prev));
                let period = model.packet_period_us(mode);
                if d > 1.5 * period && d < 1e6 {
                    h.lost += ((d / period).round() as u64).saturating_sub(1);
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
    let mut buf = vec![0u8; 2048];
    while !shared.stop.load(Ordering::SeqCst) {
        let Ok((n, from)) = socket.recv_from(&mut buf) else {
            continue;
        };
        record(recorder, shared, from, port, &buf[..n]);
        let Ok(mut h) = shared.health.lock() else {
            return;
        };
        if n != POSITION_PACKET_BYTES {
            h.wrong_size += 1;
            continue;
        }
        h.position_packets += 1;
        if let Some(s) = PositionPacket::parse(&buf[..n]).and_then(|p| p.nmea()) {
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
) {
    let Ok(mut r) = recorder.lock() else { return };
    let Some(rec) = r.as_mut() else { return };
    let result = rec.write(from, port, payload);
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
        let h = StreamHealth {
            data_packets: 1000,
            lost: 12,
            last_packet: Some(Instant::now()),
            receive_buffer: Some(212_992 / 2),
            ..StreamHealth::default()
        };
        let text = h.summary(Duration::from_secs(2));
        assert!(
            text.contains("12 lost") && text.contains("net.core.rmem_max=8388608"),
            "{text}"
        );
        let fine = StreamHealth {
            lost: 0,
            ..h.clone()
        };
        assert!(!fine.summary(Duration::from_secs(2)).contains("rmem_max"));
    }
}
