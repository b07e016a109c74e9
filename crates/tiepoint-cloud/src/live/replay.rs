//! Sends a capture's packets over UDP at their recorded timing (or faster, or slower), data
//! packets to one address and position packets to the same host's position port: a sensor
//! for demos, training and the live tests.

use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::pcap::{PcapReader, udp_datagram};
use crate::velodyne::{DATA_PACKET_BYTES, POSITION_PACKET_BYTES};

/// How to replay a capture as a sensor would send it.
#[derive(Clone, Debug)]
pub struct ReplayOptions {
    /// Where data packets go (the sensor's default: port 2368).
    pub to: SocketAddr,
    /// Where position packets go; default: `to`'s host, port 8308.
    pub position_to: Option<SocketAddr>,
    /// 1 is the recorded speed, 2 twice as fast; 0 as fast as possible.
    pub rate: f64,
    /// Start over at the end until stopped.
    pub looping: bool,
}

/// What a replay sent.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReplayStats {
    /// Data packets sent.
    pub data_packets: u64,
    /// Position packets sent.
    pub position_packets: u64,
    /// Records that are not Velodyne-sized UDP datagrams, left out.
    pub skipped: u64,
    /// Passes over the capture (more than 1 when looping).
    pub passes: u32,
}

/// Why a replay stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The capture could not be read.
    #[error("{path}: {message}")]
    Read {
        /// The capture.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// A packet could not be sent.
    #[error("cannot send to {to}: {source}")]
    Send {
        /// The destination.
        to: SocketAddr,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The capture holds no data or position packets.
    #[error("{path} holds no Velodyne packets to replay")]
    Empty {
        /// The capture.
        path: String,
    },
}

/// The port Ouster sensors send lidar packets to unless configured otherwise.
const OUSTER_LIDAR_PORT: u16 = 7502;

/// Replays `path` until it ends (or `stop` is set; with `looping`, until `stop`).
pub fn replay(
    path: &Path,
    options: &ReplayOptions,
    stop: &AtomicBool,
) -> Result<ReplayStats, ReplayError> {
    let fail = |m: String| ReplayError::Read {
        path: path.display().to_string(),
        message: m,
    };
    let socket = UdpSocket::bind(if options.to.is_ipv4() {
        "0.0.0.0:0"
    } else {
        "[::]:0"
    })
    .map_err(|e| ReplayError::Send {
        to: options.to,
        source: e,
    })?;
    let position_to = options
        .position_to
        .unwrap_or_else(|| SocketAddr::new(options.to.ip(), 8308));
    let mut stats = ReplayStats::default();
    loop {
        let file = std::fs::File::open(path).map_err(|e| fail(e.to_string()))?;
        let mut reader =
            PcapReader::new(std::io::BufReader::new(file)).map_err(|e| fail(e.to_string()))?;
        let started = Instant::now();
        let mut first_ns: Option<i64> = None;
        let before = stats.data_packets;
        while let Some(rec) = reader.next_record().map_err(|e| fail(e.to_string()))? {
            if stop.load(Ordering::Relaxed) {
                return Ok(stats);
            }
            let Some(udp) = udp_datagram(rec.link, rec.data) else {
                stats.skipped += 1;
                continue;
            };
            // Velodyne data and position packets by size, Hesai data packets by layout,
            // Ouster lidar packets by their port (7502; its IMU packets on 7503 stay here).
            let to = match udp.payload.len() {
                DATA_PACKET_BYTES => options.to,
                POSITION_PACKET_BYTES => position_to,
                _ if udp.dst_port == OUSTER_LIDAR_PORT
                    || crate::hesai::HesaiModel::detect(udp.payload).is_some() =>
                {
                    options.to
                }
                _ => {
                    stats.skipped += 1;
                    continue;
                }
            };
            let t0 = *first_ns.get_or_insert(rec.timestamp_ns);
            if options.rate > 0.0 {
                let due = Duration::from_secs_f64(
                    ((rec.timestamp_ns - t0).max(0) as f64 / 1e9) / options.rate,
                );
                let now = started.elapsed();
                if due > now {
                    std::thread::sleep(due - now);
                }
            }
            socket
                .send_to(udp.payload, to)
                .map_err(|e| ReplayError::Send { to, source: e })?;
            if to == options.to {
                stats.data_packets += 1;
            } else {
                stats.position_packets += 1;
            }
        }
        stats.passes += 1;
        if stats.data_packets == before {
            return Err(ReplayError::Empty {
                path: path.display().to_string(),
            });
        }
        if !options.looping || stop.load(Ordering::Relaxed) {
            return Ok(stats);
        }
    }
}
