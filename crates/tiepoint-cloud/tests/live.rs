//! Live input over loopback: a real capture replayed into the listener gives the frames the
//! file decoder gives; a recording reopens with the same packets; a rover (a TCP server
//! here, writing real-format NMEA) is averaged into the expected point.

use std::io::Write;
use std::net::{SocketAddr, TcpListener, UdpSocket};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use tiepoint_cloud::live::rover::{RTK_FIXED, Rover};
use tiepoint_cloud::live::{
    ListenError, ListenOptions, Listener, ReplayOptions, StreamHealth, replay,
};
use tiepoint_cloud::pcap::{PcapReader, udp_datagram};
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{CloudSource, OpenOptions, PointCloud, open_path};

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

fn listener(record: Option<PathBuf>) -> Listener {
    Listener::start(ListenOptions {
        data: "127.0.0.1:0".parse().unwrap(),
        position: None,
        decode: DecodeOptions::default(),
        record,
        ..ListenOptions::on_port(0)
    })
    .unwrap()
}

/// Waits (at most a minute, for a loaded machine) until `done` holds of the listener's
/// health, or the counts stop changing for two seconds; returns the last health.
fn settle(l: &Listener, done: impl Fn(&StreamHealth) -> bool) -> StreamHealth {
    let guard = Instant::now() + Duration::from_secs(60);
    let mut last = l.health();
    let mut since = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(20));
        let h = l.health();
        if done(&h) || Instant::now() > guard {
            return h;
        }
        let key = |h: &StreamHealth| (h.data_packets, h.dropped_here, h.wrong_size, h.not_velodyne);
        if key(&h) != key(&last) {
            since = Instant::now();
        } else if since.elapsed() > Duration::from_secs(2) {
            return h;
        }
        last = h;
    }
}

/// (captured length, original length, UDP payload) of every record of a classic pcap.
fn raw_records(path: &Path) -> Vec<(u32, u32, Vec<u8>)> {
    let b = std::fs::read(path).unwrap();
    let mut at = 24;
    let mut out = Vec::new();
    while at + 16 <= b.len() {
        let u = |i: usize| u32::from_le_bytes(b[at + i..at + i + 4].try_into().unwrap());
        let (incl, orig) = (u(8), u(12));
        let snaplen = u32::from_le_bytes(b[16..20].try_into().unwrap());
        assert!(
            incl <= snaplen,
            "a {incl}-byte record past the snapshot length {snaplen}"
        );
        let frame = &b[at + 16..at + 16 + incl as usize];
        let udp = udp_datagram(tiepoint_cloud::pcap::LinkType::ETHERNET, frame).unwrap();
        out.push((incl, orig, udp.payload.to_vec()));
        at += 16 + incl as usize;
    }
    assert_eq!(at, b.len(), "{}: the records fill the file", path.display());
    out
}

/// Replays `path` into `l` at `rate`, collecting the frames as they come.
fn replay_into(path: &Path, l: &Listener, rate: f64) -> Vec<PointCloud> {
    // Position packets go to a socket of ours, not to whatever listens on 8308 here.
    let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    let options = ReplayOptions {
        to: l.data_addr,
        position_to: Some(sink.local_addr().unwrap()),
        rate,
        looping: false,
    };
    let stop = AtomicBool::new(false);
    let path = path.to_path_buf();
    let sender = std::thread::spawn(move || replay(&path, &options, &stop).unwrap());
    let mut frames = Vec::new();
    while !sender.is_finished() {
        frames.extend(l.take_frames());
        std::thread::sleep(Duration::from_millis(5));
    }
    let stats = sender.join().unwrap();
    assert!(stats.data_packets > 0);
    let until = Instant::now() + Duration::from_millis(300);
    while Instant::now() < until {
        frames.extend(l.take_frames());
        std::thread::sleep(Duration::from_millis(10));
    }
    frames
}

fn decoded(path: &Path) -> Vec<PointCloud> {
    let mut src = open_path(path, &OpenOptions::default(), &mut |_| {
        ControlFlow::Continue(())
    })
    .unwrap();
    (0..src.frame_count())
        .map(|k| src.frame(k, &DecodeOptions::default()).unwrap())
        .collect()
}

fn assert_same_frames(live: &[PointCloud], file: &[PointCloud], name: &str) {
    // The file's last frame is the partial rotation at its end: live, it never completes.
    let complete = file.len() - 1;
    assert!(
        live.len() >= complete,
        "{name}: {} live frames, {complete} in the file",
        live.len()
    );
    for k in 0..complete {
        assert_eq!(
            live[k].len(),
            file[k].len(),
            "{name} frame {k}: point counts"
        );
        if let Some(i) = (0..live[k].len()).find(|&i| live[k].positions[i] != file[k].positions[i])
        {
            panic!(
                "{name} frame {k}: point {i} of {} differs: live {:?} (t {:?}) file {:?} (t {:?})",
                live[k].len(),
                live[k].positions[i],
                live[k].time_offset_us.as_ref().map(|t| t[i]),
                file[k].positions[i],
                file[k].time_offset_us.as_ref().map(|t| t[i])
            );
        }
        assert_eq!(
            live[k].intensity, file[k].intensity,
            "{name} frame {k}: intensities"
        );
    }
}

#[test]
fn replayed_real_captures_arrive_as_the_frames_the_file_decodes_to() {
    for (rel, rate) in [
        ("tests/fixtures/velodyne/vlp16_dual_4scans.pcap", 1.0),
        ("sample_data/site/ne.pcap", 1.0),
    ] {
        let path = fixture(rel);
        let l = listener(None);
        let live = replay_into(&path, &l, rate);
        let file = decoded(&path);
        let h = l.health();
        assert_eq!((h.lost, h.frames_dropped), (0, 0), "{rel}: {h:?}");
        assert_same_frames(&live, &file, rel);
        assert_eq!(h.wrong_size, 0);
        assert_eq!(h.lost, 0, "{rel}: {h:?}");
        assert!(
            h.summary(Duration::from_secs(5)).contains("packets/s"),
            "{}",
            h.summary(Duration::from_secs(5))
        );
    }
}

/// The UDP payloads of a capture's data packets, in order.
fn payloads(path: &Path) -> Vec<Vec<u8>> {
    let mut r =
        PcapReader::new(std::io::BufReader::new(std::fs::File::open(path).unwrap())).unwrap();
    let mut out = Vec::new();
    while let Some(rec) = r.next_record().unwrap() {
        if let Some(u) = udp_datagram(rec.link, rec.data)
            && u.payload.len() == 1206
        {
            out.push(u.payload.to_vec());
        }
    }
    out
}

#[test]
fn a_recording_reopens_with_the_same_packets_and_frames() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("site.pcap");
    let src = fixture("tests/fixtures/velodyne/vlp16_dual_4scans.pcap");
    let l = listener(Some(out.clone()));
    replay_into(&src, &l, 2.0);
    assert_eq!(l.finish_recording().as_deref(), Some(out.as_path()));
    assert_eq!(payloads(&out), payloads(&src));
    let (a, b) = (decoded(&out), decoded(&src));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.positions, y.positions);
    }
    let CloudSource::Velodyne { capture, .. } =
        open_path(&out, &OpenOptions::default(), &mut |_| {
            ControlFlow::Continue(())
        })
        .unwrap()
    else {
        panic!("not a capture")
    };
    assert_eq!(capture.index.lost_packets, 0);
}

#[test]
fn a_busy_port_a_silent_sensor_and_stray_datagrams_are_sentences() {
    let taken = UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr: SocketAddr = taken.local_addr().unwrap();
    let err = Listener::start(ListenOptions {
        data: addr,
        ..ListenOptions::on_port(addr.port())
    })
    .err()
    .unwrap();
    assert!(matches!(err, ListenError::PortInUse { .. }), "{err}");
    assert!(
        err.to_string().contains(&format!("port {} ", addr.port())),
        "{err}"
    );

    let l = listener(None);
    let h = l.health();
    assert!(
        h.summary(Duration::from_secs(1))
            .starts_with("no packets yet"),
        "{}",
        h.summary(Duration::from_secs(1))
    );
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.send_to(&[0u8; 100], l.data_addr).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let h = l.health();
    assert_eq!(h.wrong_size, 1);
    assert_eq!(h.data_packets, 0);
    std::thread::sleep(Duration::from_millis(300));
    let text = l.health().summary(Duration::from_millis(100));
    assert!(text.starts_with("no packets for"), "{text}");
}

/// Bytes that look like nothing (xorshift).
fn noise(n: usize, seed: u64) -> Vec<u8> {
    let mut x = seed | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect()
}

#[test]
fn datagrams_are_recorded_whole_and_garbage_of_the_right_size_is_not_data() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("strays.pcap");
    let l = listener(Some(out.clone()));
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    let real = payloads(&fixture("sample_data/site/ne.pcap")).swap_remove(0);
    let big = noise(3000, 1);
    let largest = noise(65_507, 2);
    let garbage = noise(1206, 3);
    // The first block's flag right, the rest garbage.
    let mut flagged = noise(1206, 4);
    flagged[..2].copy_from_slice(&[0xff, 0xee]);
    let sent = [&real, &big, &garbage, &largest, &flagged];
    for d in sent {
        s.send_to(d, l.data_addr).unwrap();
    }
    let h = settle(&l, |h| {
        h.data_packets + h.wrong_size + h.not_velodyne == sent.len() as u64
    });
    assert_eq!(
        (h.data_packets, h.wrong_size, h.not_velodyne),
        (1, 2, 2),
        "{h:?}"
    );
    let text = h.summary(Duration::from_secs(60));
    assert!(
        text.contains("2 datagrams of the wrong size")
            && text.contains("2 of a data packet's size but not Velodyne data"),
        "{text}"
    );
    assert_eq!(l.finish_recording().as_deref(), Some(out.as_path()));
    // Every datagram whole, its true length in the record header.
    let recorded = raw_records(&out);
    assert_eq!(recorded.len(), sent.len());
    for ((incl, orig, payload), d) in recorded.iter().zip(sent) {
        assert_eq!(payload.len(), d.len());
        assert!(
            payload == d,
            "a {}-byte datagram was recorded changed",
            d.len()
        );
        assert_eq!((*incl, *orig), (42 + d.len() as u32, 42 + d.len() as u32));
    }
    // And the recording opens: the one data packet is its only frame.
    let CloudSource::Velodyne { capture, .. } =
        open_path(&out, &OpenOptions::default(), &mut |_| {
            ControlFlow::Continue(())
        })
        .unwrap()
    else {
        panic!("not a capture")
    };
    assert_eq!(capture.index.data_packets, 1);
}

/// A listener that cannot keep up: bursts of datagrams into a receive buffer of a packet or
/// two. Every datagram sent is either taken or counted as dropped by the kernel — the loss
/// reported is the kernel's count, not the far smaller one the sensor's clock shows when the
/// same few packets come round again and again (as `tiepoint replay --loop` sends them).
#[cfg(target_os = "linux")]
#[test]
fn an_overloaded_listener_reports_every_datagram_the_kernel_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("overload.pcap");
    let l = Listener::start(ListenOptions {
        data: "127.0.0.1:0".parse().unwrap(),
        record: Some(out.clone()),
        receive_buffer: 1,
        ..ListenOptions::on_port(0)
    })
    .unwrap();
    assert_eq!(l.health().dropped_here, Some(0), "the kernel counts drops");
    // 50 packets, round and round: the sensor's clock goes back every 50.
    let mut data = payloads(&fixture("sample_data/site/ne.pcap"));
    data.truncate(50);
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut sent = 0u64;
    let guard = Instant::now() + Duration::from_secs(60);
    // Short bursts, so that only the listener's socket overflows (nothing on the way).
    while sent < 3000 || l.health().dropped_here == Some(0) {
        for _ in 0..64 {
            // A send the kernel refuses (ENOBUFS on a loaded machine) was not sent.
            if s.send_to(&data[sent as usize % data.len()], l.data_addr)
                .is_ok()
            {
                sent += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(2));
        assert!(
            Instant::now() < guard,
            "nothing was dropped in a minute of bursts"
        );
    }
    let h = settle(&l, |h| h.data_packets + h.dropped_here.unwrap_or(0) == sent);
    let dropped = h.dropped_here.unwrap();
    assert!(dropped > 0);
    assert_eq!(h.data_packets + dropped, sent, "{h:?}");
    assert!(h.lost >= sent - h.data_packets, "{h:?}");
    assert_eq!(h.lost, dropped.max(h.clock_gaps));
    assert_eq!((h.wrong_size, h.not_velodyne), (0, 0));
    assert!(
        h.losses().starts_with(&format!(
            "{} lost: {dropped} dropped by this computer",
            h.lost
        )),
        "{}",
        h.losses()
    );
    // What was not dropped was recorded.
    assert_eq!(l.finish_recording().as_deref(), Some(out.as_path()));
    assert_eq!(payloads(&out).len() as u64, h.data_packets);
}

fn with_checksum(body: &str) -> String {
    let cs = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{cs:02X}\r\n")
}

/// `ddmm.mmmm` / `dddmm.mmmm` fields of an angle.
fn nmea_angle(deg: f64, lat: bool) -> (String, char) {
    let hemi = match (lat, deg >= 0.0) {
        (true, true) => 'N',
        (true, false) => 'S',
        (false, true) => 'E',
        (false, false) => 'W',
    };
    let a = deg.abs();
    let d = a.floor();
    let m = (a - d) * 60.0;
    (
        if lat {
            format!("{:02}{:010.7}", d as u32, m)
        } else {
            format!("{:03}{:010.7}", d as u32, m)
        },
        hemi,
    )
}

fn gga(t: u32, lat: f64, lon: f64, quality: u8, msl: f64, n: f64) -> String {
    let (la, ns) = nmea_angle(lat, true);
    let (lo, ew) = nmea_angle(lon, false);
    with_checksum(&format!(
        "GNGGA,{:02}{:02}{:02}.00,{la},{ns},{lo},{ew},{quality},14,0.7,{msl:.4},M,{n:.4},M,1.0,0001",
        18 + t / 3600,
        (t / 60) % 60,
        t % 60
    ))
}

#[test]
fn a_rover_over_tcp_averages_fixed_solutions_into_an_ellipsoidal_point() {
    let server = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = server.local_addr().unwrap().to_string();
    let (lat0, lon0, msl, n) = (39.5446700, -119.8088400, 1392.512, -22.381);
    // Ten RTK-fixed fixes scattered ±1 cm, one float, one no-fix, one with a bad checksum.
    let mut lines = Vec::new();
    let mut want = (0.0, 0.0, 0.0);
    for k in 0..10 {
        let d = (k as f64 - 4.5) * 1e-8;
        let (lat, lon, h) = (lat0 + d, lon0 - d, msl + d * 1e5);
        want.0 += lat / 10.0;
        want.1 += lon / 10.0;
        want.2 += (h + n) / 10.0;
        lines.push(gga(k, lat, lon, RTK_FIXED, h, n));
        if k == 3 {
            lines.push(gga(k, lat0 + 1e-5, lon0, 5, msl, n)); // float: 1 m off
            lines.push(gga(k, lat0, lon0, 0, msl, n)); // no fix
            let mut bad = gga(k, lat0 - 1e-4, lon0, RTK_FIXED, msl, n);
            bad.replace_range(10..11, "9"); // a flipped digit: the checksum catches it
            lines.push(bad);
            lines.push(with_checksum(
                "GNGST,180003.00,0.010,0.008,0.006,12.0,0.006,0.005,0.011",
            ));
        }
    }
    let feeder = std::thread::spawn(move || {
        let (mut s, _) = server.accept().unwrap();
        std::thread::sleep(Duration::from_millis(150));
        for l in lines {
            s.write_all(l.as_bytes()).unwrap();
            std::thread::sleep(Duration::from_millis(10));
        }
        std::thread::sleep(Duration::from_millis(2500));
    });
    let rover = Rover::connect_tcp(&addr).unwrap();
    // A window well beyond the ~0.3 s the feeder needs, so a loaded machine still fits it.
    rover.record_point(2.0, false);
    let started = rover.averaging().expect("averaging");
    assert!(started.done < 0.5 && started.fixes == 0, "{started:?}");
    let deadline = Instant::now() + Duration::from_secs(10);
    let point = loop {
        if let Some(r) = rover.recorded() {
            break r.unwrap();
        }
        assert!(Instant::now() < deadline, "no point recorded");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(point.fixes, 10);
    assert_eq!(point.rejected, 2, "float and no-fix are left out");
    assert!(rover.averaging().is_none(), "done");
    assert!((point.lat_deg - want.0).abs() < 1e-10 && (point.lon_deg - want.1).abs() < 1e-10);
    let h = point.h_m.unwrap();
    assert!(
        (h - want.2).abs() < 1e-6,
        "ellipsoidal h {h} (MSL + N = {})",
        want.2
    );
    // The receiver's altitude comes along for receivers without a separation; this one has.
    assert!((point.altitude_msl_m.unwrap() - (want.2 - n)).abs() < 1e-6);
    assert!(!point.separation_zero);
    assert!(
        point.sigma_h_m >= 0.0078,
        "the receiver's GST σ counts: {}",
        point.sigma_h_m
    );
    let state = rover.state();
    assert_eq!(state.checksum_errors, 1);
    assert_eq!(state.last.as_ref().unwrap().quality, RTK_FIXED);
    assert!(state.last_at.is_some() && state.connected);
    feeder.join().unwrap();
    // The server closed the connection: said so (not an error), the last fix kept.
    let deadline = Instant::now() + Duration::from_secs(5);
    while rover.state().connected {
        assert!(
            Instant::now() < deadline,
            "the end of the stream went unnoticed"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(rover.state().error.is_none() && rover.state().last.is_some());

    // Nothing but float: refused unless accepted.
    let server = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = server.local_addr().unwrap().to_string();
    let feeder = std::thread::spawn(move || {
        let (mut s, _) = server.accept().unwrap();
        std::thread::sleep(Duration::from_millis(100));
        for k in 0..5 {
            s.write_all(gga(k, lat0, lon0, 5, msl, n).as_bytes())
                .unwrap();
        }
        std::thread::sleep(Duration::from_millis(2000));
    });
    let rover = Rover::connect_tcp(&addr).unwrap();
    rover.record_point(1.5, false);
    let deadline = Instant::now() + Duration::from_secs(10);
    let err = loop {
        if let Some(r) = rover.recorded() {
            break r.unwrap_err();
        }
        assert!(Instant::now() < deadline, "the refusal never came");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(err.to_string().contains("5 rejected"), "{err}");
    feeder.join().unwrap();
    assert!(Rover::connect_tcp("127.0.0.1:1").is_err());
    let e = Rover::open_serial("/dev/ttyNOPE0", Some(115200))
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("/dev/ttyNOPE0") && e.contains("plugged in"),
        "{e}"
    );
    // A log file read like a serial port.
    let log = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(log.path(), gga(1, lat0, lon0, RTK_FIXED, msl, n)).unwrap();
    let r = Rover::open_serial(log.path().to_str().unwrap(), None).unwrap();
    let t = Instant::now();
    while r.state().last.is_none() && t.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(r.state().last.unwrap().quality, RTK_FIXED);
}

/// A pseudo-terminal is a real tty, as a USB-serial adapter is: the rover sets its speed,
/// reads raw bytes, keeps a line cut by a quiet spell, and counts a wrong speed's garbage
/// instead of giving up.
#[cfg(target_os = "linux")]
#[test]
fn a_rover_on_a_serial_port_gets_its_speed_and_survives_quiet_spells_and_garbage() {
    use tiepoint_cloud::live::serial;
    let (mut master, slave) = serial::pseudo_terminal().unwrap();
    let rover = Rover::open_serial(&slave, Some(38400)).unwrap();
    let port = serial::open(&slave, None).unwrap();
    assert!(port.is_terminal);
    assert_eq!(serial::input_baud(&port.file), Some(38400));

    let (lat0, lon0, msl, n) = (39.5446700, -119.8088400, 1392.512, -22.381);
    // What a receiver at another speed looks like: not text, not NMEA.
    master
        .write_all(&[0xff, 0xfe, 0x80, b'\n', 0xc3, b'x', b'\n'])
        .unwrap();
    let line = gga(7, lat0, lon0, RTK_FIXED, msl, n);
    let (head, tail) = line.split_at(30);
    master.write_all(head.as_bytes()).unwrap();
    // Longer than the port's read timeout: the reader wakes with half a line.
    std::thread::sleep(Duration::from_millis(1200));
    assert!(rover.state().last.is_none());
    master.write_all(tail.as_bytes()).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while rover.state().last.is_none() {
        assert!(Instant::now() < deadline, "the fix never arrived");
        std::thread::sleep(Duration::from_millis(10));
    }
    let s = rover.state();
    let fix = s.last.unwrap();
    assert_eq!(fix.quality, RTK_FIXED);
    assert!((fix.lat_deg - lat0).abs() < 1e-9 && (fix.lon_deg - lon0).abs() < 1e-9);
    assert_eq!(s.other_errors, 2, "both garbage lines counted");
    assert!(s.connected && s.error.is_none(), "{:?}", s.error);
}

/// A listener that also decodes Ouster packets with `metadata`.
fn listener_with(ouster: Option<&str>) -> Listener {
    Listener::start(ListenOptions {
        data: "127.0.0.1:0".parse().unwrap(),
        position: None,
        ouster_metadata: ouster
            .map(|m| tiepoint_cloud::ouster::OusterMetadata::load(&fixture(m)).unwrap()),
        ..ListenOptions::on_port(0)
    })
    .unwrap()
}

#[test]
fn ouster_and_hesai_packets_arrive_as_the_frames_the_file_decodes_to() {
    // Ouster: a one-frame capture twice over (frame ids advanced), so that one frame completes.
    let dir = tempfile::tempdir().unwrap();
    let src = fixture("tests/fixtures/ouster/OS-2-128-U1_v2.3.0_1024x10.pcap");
    let mut reader =
        tiepoint_cloud::pcap::PcapReader::new(std::fs::File::open(&src).unwrap()).unwrap();
    let mut recs = Vec::new();
    while let Ok(Some(r)) = reader.next_record() {
        recs.push((r.timestamp_ns, r.data.to_vec()));
    }
    let twice = dir.path().join("os2.pcap");
    std::fs::copy(
        fixture("tests/fixtures/ouster/OS-2-128-U1_v2.3.0_1024x10.json"),
        dir.path().join("os2.json"),
    )
    .unwrap();
    let mut w = tiepoint_cloud::pcap::PcapWriter::new(std::fs::File::create(&twice).unwrap(), true)
        .unwrap();
    for round in 0..2u16 {
        for (t, f) in &recs {
            let mut f = f.clone();
            if f.len() > 42 + 32
                && udp_datagram(tiepoint_cloud::pcap::LinkType::ETHERNET, &f)
                    .is_some_and(|u| u.dst_port == 7502)
            {
                let id = u16::from_le_bytes([f[44], f[45]]).wrapping_add(round);
                f[44..46].copy_from_slice(&id.to_le_bytes());
            }
            w.write_frame(t + i64::from(round) * 100_000_000, &f)
                .unwrap();
        }
    }
    drop(w);
    let l = listener_with(Some(
        "tests/fixtures/ouster/OS-2-128-U1_v2.3.0_1024x10.json",
    ));
    let live = replay_into(&twice, &l, 4.0);
    let file = decoded(&twice);
    assert_eq!(file.len(), 2);
    assert_same_frames(&live, &file, "OS-2-128");
    assert_eq!(l.health().sensor.as_deref(), Some("OS-2-128"));

    // Hesai: the XT32 bag's packets as a pcap.
    let mut bag = open_path(
        &fixture("tests/fixtures/hesai/xt32"),
        &OpenOptions::default(),
        &mut |_| ControlFlow::Continue(()),
    )
    .unwrap();
    let CloudSource::Hesai { capture, .. } = &mut bag else {
        panic!()
    };
    capture.reader.seek_to(24).unwrap();
    let xt32 = dir.path().join("xt32.pcap");
    let mut w =
        tiepoint_cloud::pcap::PcapWriter::new(std::fs::File::create(&xt32).unwrap(), true).unwrap();
    while let Ok(Some(r)) = capture.reader.next_record() {
        w.write_frame(r.timestamp_ns, r.data).unwrap();
    }
    drop(w);
    let l = listener_with(None);
    let live = replay_into(&xt32, &l, 2.0);
    let file = decoded(&xt32);
    assert_same_frames(&live, &file, "PandarXT32");
    let h = l.health();
    assert_eq!(h.sensor.as_deref(), Some("PandarXT32"));
    assert_eq!(h.wrong_size, 0, "{h:?}");
}
