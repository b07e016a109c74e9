//! A GNSS rover's NMEA stream (TCP, as NTRIP clients and receivers offer one, or a serial
//! port set to the receiver's speed) turned into survey points: fix quality, satellites, HDOP and the
//! receiver's σ (GST) kept current, and "record point" averaging N seconds of RTK-fixed
//! solutions into latitude, longitude and *ellipsoidal* height (GGA gives height above the
//! geoid plus the geoid separation; the sum is what the fit needs).

use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::serial::{self, SerialError};
use crate::velodyne::{NmeaError, NmeaSentence, parse_nmea};

/// GGA fix quality 4: RTK fixed, the centimetre solution.
pub const RTK_FIXED: u8 = 4;
/// NMEA sentences are at most 82 characters; anything this long without a line end is noise
/// (a wrong baud rate) and is dropped.
const MAX_LINE: usize = 1024;
/// WGS 84 radius for turning degrees of spread into metres (small spreads only).
const R_M: f64 = 6_371_000.0;

/// One GGA fix from the rover.
#[derive(Clone, Debug, PartialEq)]
pub struct RoverFix {
    /// Seconds into the UTC day.
    pub seconds_of_day: f64,
    /// Latitude, WGS 84 degrees.
    pub lat_deg: f64,
    /// Longitude, WGS 84 degrees.
    pub lon_deg: f64,
    /// Ellipsoidal height (altitude above the geoid + geoid separation), when both are given.
    pub h_m: Option<f64>,
    /// The altitude above the geoid ("mean sea level") as the receiver sent it, m.
    pub altitude_msl_m: Option<f64>,
    /// The receiver's geoid separation, m. Exactly 0 from receivers that have no geoid: their
    /// altitude is then either ellipsoidal already or above sea level with nothing to add.
    pub geoid_separation_m: Option<f64>,
    /// GGA fix quality (see [`quality_name`]).
    pub quality: u8,
    /// Satellites in use.
    pub satellites: Option<u8>,
    /// Horizontal dilution of precision.
    pub hdop: Option<f64>,
}

/// A GGA fix quality as words ("RTK fixed", …).
pub fn quality_name(q: u8) -> &'static str {
    match q {
        0 => "no fix",
        1 => "GPS",
        2 => "DGPS",
        4 => "RTK fixed",
        5 => "RTK float",
        6 => "dead reckoning",
        _ => "other",
    }
}

/// What the rover has sent so far.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RoverState {
    /// The newest fix.
    pub last: Option<RoverFix>,
    /// The receiver's 1-σ horizontal and vertical estimate (GST), metres.
    pub sigma_h_m: Option<f64>,
    /// The receiver's 1-σ vertical estimate (GST), m.
    pub sigma_v_m: Option<f64>,
    /// NMEA sentences read.
    pub sentences: u64,
    /// Sentences with a wrong checksum.
    pub checksum_errors: u64,
    /// Sentences that could not be parsed for other reasons.
    pub other_errors: u64,
    /// Whether the connection (TCP or serial) is open.
    pub connected: bool,
    /// Why the connection ended, if it did.
    pub error: Option<String>,
    /// When the last position arrived (its age tells a stale fix).
    pub last_at: Option<Instant>,
}

/// A point averaged from a rover's fixes.
#[derive(Clone, Debug, PartialEq)]
pub struct SurveyPoint {
    /// Averaged latitude, WGS 84 degrees.
    pub lat_deg: f64,
    /// Averaged longitude, WGS 84 degrees.
    pub lon_deg: f64,
    /// Averaged ellipsoidal height, m; `None` without heights.
    pub h_m: Option<f64>,
    /// Averaged altitude above the geoid as the receiver sent it, m (for a receiver that gives
    /// no geoid separation: the app adds its own geoid's).
    pub altitude_msl_m: Option<f64>,
    /// Some fix reported a geoid separation of exactly 0 m (see [`RoverFix`]).
    pub separation_zero: bool,
    /// Fixes averaged.
    pub fixes: usize,
    /// Spread of the averaged fixes (1 σ), or the receiver's σ when larger, metres.
    pub sigma_h_m: f64,
    /// Vertical spread (1 σ), or the receiver's σ when larger, m; `None` without heights.
    pub sigma_v_m: Option<f64>,
    /// Fixes left out (not RTK fixed, unless accepted).
    pub rejected: usize,
}

/// Why a rover could not be used or a point not recorded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RoverError {
    /// The TCP connection failed.
    #[error("cannot connect to the rover at {addr}: {why}")]
    Connect {
        /// The address given.
        addr: String,
        /// The error.
        why: String,
    },
    /// The serial port could not be opened or set up.
    #[error(transparent)]
    Serial(#[from] SerialError),
    /// The averaging time passed without a usable fix.
    #[error(
        "no usable fixes in {seconds:.0} s ({rejected} rejected as not RTK fixed); wait for a fixed solution or accept float"
    )]
    NoFixes {
        /// The averaging time, s.
        seconds: f64,
        /// Fixes left out (not RTK fixed).
        rejected: usize,
    },
}

/// How far a "record point" has got.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AveragingProgress {
    /// Share of the averaging time gone, 0–1.
    pub done: f64,
    /// Fixes taken so far.
    pub fixes: usize,
    /// Fixes left out so far.
    pub rejected: usize,
}

struct Averaging {
    until: Instant,
    seconds: f64,
    accept_float: bool,
    fixes: Vec<RoverFix>,
    rejected: usize,
}

#[derive(Default)]
struct Shared {
    state: RoverState,
    averaging: Option<Averaging>,
    done: Option<Result<SurveyPoint, RoverError>>,
}

/// A GNSS rover streaming NMEA (TCP or serial), read on a background thread.
pub struct Rover {
    shared: Arc<Mutex<Shared>>,
    /// Set when the rover is dropped: the reader thread ends at its next read timeout.
    stop: Arc<AtomicBool>,
}

impl Drop for Rover {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

impl Rover {
    /// Reads NMEA from a TCP server (`host:port`).
    pub fn connect_tcp(addr: &str) -> Result<Self, RoverError> {
        let stream = TcpStream::connect(addr).map_err(|e| RoverError::Connect {
            addr: addr.to_string(),
            why: e.to_string(),
        })?;
        let _ = stream.set_read_timeout(Some(Duration::from_millis(500)));
        Ok(Self::start(BufReader::new(stream), false))
    }

    /// Reads NMEA from a serial port (`/dev/ttyUSB0`, `/dev/ttyACM0`) set to raw 8-N-1 at
    /// `baud` (None keeps the speed the port has), or from a log file at that path.
    pub fn open_serial(path: &str, baud: Option<u32>) -> Result<Self, RoverError> {
        let port = serial::open(path, baud)?;
        Ok(Self::start(BufReader::new(port.file), port.is_terminal))
    }

    /// Reads NMEA from any line source (a log file, a socket) until it ends.
    pub fn from_reader(reader: impl BufRead + Send + 'static) -> Self {
        Self::start(reader, false)
    }

    /// `quiet_is_not_end`: a read of nothing means a quiet terminal, not the end of the stream.
    fn start(reader: impl BufRead + Send + 'static, quiet_is_not_end: bool) -> Self {
        let shared = Arc::new(Mutex::new(Shared::default()));
        if let Ok(mut s) = shared.lock() {
            s.state.connected = true;
        }
        let stop = Arc::new(AtomicBool::new(false));
        let (s, st) = (shared.clone(), stop.clone());
        let _ = std::thread::Builder::new()
            .name("rover".into())
            .spawn(move || read_loop(reader, &s, &st, quiet_is_not_end));
        Self { shared, stop }
    }

    /// A snapshot of what the rover has sent.
    pub fn state(&self) -> RoverState {
        self.shared
            .lock()
            .map(|s| s.state.clone())
            .unwrap_or_default()
    }

    /// Starts averaging the next `seconds` of fixes (RTK fixed only unless `accept_float`).
    pub fn record_point(&self, seconds: f64, accept_float: bool) {
        if let Ok(mut s) = self.shared.lock() {
            s.done = None;
            s.averaging = Some(Averaging {
                until: Instant::now() + Duration::from_secs_f64(seconds.max(0.0)),
                seconds,
                accept_float,
                fixes: Vec::new(),
                rejected: 0,
            });
        }
    }

    /// While a point is being recorded: the share of its time gone (0–1), the fixes kept and
    /// those left out so far.
    pub fn averaging(&self) -> Option<AveragingProgress> {
        let s = self.shared.lock().ok()?;
        let a = s.averaging.as_ref()?;
        let left = a
            .until
            .saturating_duration_since(Instant::now())
            .as_secs_f64();
        Some(AveragingProgress {
            done: if a.seconds > 0.0 {
                (1.0 - left / a.seconds).clamp(0.0, 1.0)
            } else {
                1.0
            },
            fixes: a.fixes.len(),
            rejected: a.rejected,
        })
    }

    /// The averaged point once the time is up (None while averaging or when none asked).
    pub fn recorded(&self) -> Option<Result<SurveyPoint, RoverError>> {
        let mut s = self.shared.lock().ok()?;
        if s.averaging
            .as_ref()
            .is_some_and(|a| Instant::now() >= a.until)
        {
            let a = s.averaging.take()?;
            let sigma = (s.state.sigma_h_m, s.state.sigma_v_m);
            s.done = Some(average(&a, sigma));
        }
        s.done.take()
    }
}

fn read_loop(
    mut reader: impl BufRead,
    shared: &Mutex<Shared>,
    stop: &AtomicBool,
    quiet_is_not_end: bool,
) {
    // Bytes, not text: a wrong baud rate gives garbage that must count as errors, not end
    // the connection. A line cut by a read timeout keeps its start for the next read.
    let mut bytes = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        match reader.read_until(b'\n', &mut bytes) {
            Ok(0) if quiet_is_not_end => continue,
            Ok(0) => break,
            Ok(_) if quiet_is_not_end && !bytes.ends_with(b"\n") && bytes.len() < MAX_LINE => {
                continue;
            }
            Ok(_) => {}
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                if bytes.len() >= MAX_LINE {
                    bytes.clear();
                }
                continue;
            }
            Err(e) => {
                if let Ok(mut s) = shared.lock() {
                    s.state.error = Some(format!("the rover connection failed: {e}"));
                }
                break;
            }
        }
        let line = String::from_utf8_lossy(&bytes).into_owned();
        bytes.clear();
        let Ok(mut s) = shared.lock() else { return };
        if !line.trim_start().starts_with('$') {
            if !line.trim().is_empty() {
                s.state.other_errors += 1;
            }
            continue;
        }
        match parse_nmea(&line) {
            Ok(NmeaSentence::Gga(g)) => {
                s.state.sentences += 1;
                let (Some(lat_deg), Some(lon_deg)) = (g.lat_deg, g.lon_deg) else {
                    continue;
                };
                let fix = RoverFix {
                    seconds_of_day: g.seconds_of_day,
                    lat_deg,
                    lon_deg,
                    h_m: g
                        .altitude_msl_m
                        .zip(g.geoid_separation_m)
                        .map(|(a, n)| a + n),
                    altitude_msl_m: g.altitude_msl_m,
                    geoid_separation_m: g.geoid_separation_m,
                    quality: g.quality,
                    satellites: g.satellites,
                    hdop: g.hdop,
                };
                // Only fixes inside the asked window count, however late `recorded` is asked.
                if let Some(a) = s.averaging.as_mut().filter(|a| Instant::now() < a.until) {
                    let ok = fix.quality == RTK_FIXED
                        || (a.accept_float && matches!(fix.quality, 1 | 2 | 5));
                    if ok {
                        a.fixes.push(fix.clone());
                    } else {
                        a.rejected += 1;
                    }
                }
                s.state.last = Some(fix);
                s.state.last_at = Some(Instant::now());
            }
            Ok(NmeaSentence::Gst(g)) => {
                s.state.sentences += 1;
                s.state.sigma_h_m = g.sigma_lat_m.zip(g.sigma_lon_m).map(|(a, b)| a.hypot(b));
                s.state.sigma_v_m = g.sigma_alt_m;
            }
            Ok(_) => s.state.sentences += 1,
            Err(NmeaError::Checksum { .. }) => s.state.checksum_errors += 1,
            Err(_) => s.state.other_errors += 1,
        }
    }
    if let Ok(mut s) = shared.lock() {
        s.state.connected = false;
    }
}

fn average(
    a: &Averaging,
    receiver_sigma: (Option<f64>, Option<f64>),
) -> Result<SurveyPoint, RoverError> {
    let n = a.fixes.len();
    if n == 0 {
        return Err(RoverError::NoFixes {
            seconds: a.seconds,
            rejected: a.rejected,
        });
    }
    let mean = |f: &dyn Fn(&RoverFix) -> f64| a.fixes.iter().map(f).sum::<f64>() / n as f64;
    let lat = mean(&|f| f.lat_deg);
    let lon = mean(&|f| f.lon_deg);
    let heights: Vec<f64> = a.fixes.iter().filter_map(|f| f.h_m).collect();
    let h = (heights.len() == n).then(|| heights.iter().sum::<f64>() / n as f64);
    let altitudes: Vec<f64> = a.fixes.iter().filter_map(|f| f.altitude_msl_m).collect();
    let altitude = (altitudes.len() == n).then(|| altitudes.iter().sum::<f64>() / n as f64);
    let m_per_deg_lat = R_M * std::f64::consts::PI / 180.0;
    let m_per_deg_lon = m_per_deg_lat * lat.to_radians().cos();
    let spread_h = (a
        .fixes
        .iter()
        .map(|f| {
            let dn = (f.lat_deg - lat) * m_per_deg_lat;
            let de = (f.lon_deg - lon) * m_per_deg_lon;
            dn * dn + de * de
        })
        .sum::<f64>()
        / n as f64)
        .sqrt();
    let spread_v =
        h.map(|h| (heights.iter().map(|x| (x - h) * (x - h)).sum::<f64>() / n as f64).sqrt());
    Ok(SurveyPoint {
        lat_deg: lat,
        lon_deg: lon,
        h_m: h,
        altitude_msl_m: altitude,
        separation_zero: a.fixes.iter().any(|f| f.geoid_separation_m == Some(0.0)),
        fixes: n,
        sigma_h_m: spread_h.max(receiver_sigma.0.unwrap_or(0.0)),
        sigma_v_m: match (spread_v, receiver_sigma.1) {
            (Some(s), Some(r)) => Some(s.max(r)),
            (s, r) => s.or(r),
        },
        rejected: a.rejected,
    })
}
