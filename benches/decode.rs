//! Decode throughput and frame-index cost on big captures.
//!
//! `cargo bench --bench decode` builds, once, captures of ≥ 200 MB (VLP-32C, HDL-32E) and
//! ≥ 1 GiB (VLP-32C) under target/bench-data by repeating the real test captures with
//! advancing timestamps, then prints, measured in this run:
//! - our index + decode of every frame (points/s, MB/s) beside velodyne-decoder 3.1 (PyPI,
//!   C++ core) on the same file, and the ratio (needs `pip install velodyne-decoder==3.1.0`),
//!   each the median of 5 runs (ours and the peer's alternating); last, `RATIO decode-vlp32c velodyne-decoder <peer s / our s>`
//!   and the same for the HDL-32E;
//! - Ouster (OS-2-128 single-return and OS-1-32 legacy profiles): captures of ≥ 100 MB made
//!   from the real one-frame captures (frame ids and timestamps advanced), decoded by us and
//!   by ouster-sdk 1.0.1 (`pip install ouster-sdk==1.0.1`; its `XYZLut` on every scan), with
//!   `RATIO decode-os2-128 ouster-sdk` and `RATIO decode-os1-32 ouster-sdk`;
//!   (`cargo bench --bench decode -- ouster` runs this part alone);
//! - the frame index of the 1 GiB capture: time, MB/s and peak resident memory (measured in
//!   a child process, from /proc/self/status VmHWM).

use std::io::{BufWriter, Cursor};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use tiepoint_cloud::pcap::{LinkType, PcapReader, PcapWriter, udp_datagram};
use tiepoint_cloud::velodyne::{DATA_PACKET_BYTES, DecodeOptions, POSITION_PACKET_BYTES};
use tiepoint_cloud::{OpenOptions, open_path};

const HOUR_US: u64 = 3_600_000_000;
/// Runs of each decoder; the median is reported.
const RUNS: usize = 5;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// Repeats a capture's packets until the file reaches `min_bytes`, shifting host and device
/// clocks by the capture's span each time (device clock modulo the hour).
fn make_capture(source: &str, out: &Path, min_bytes: u64) -> std::io::Result<()> {
    if out.metadata().is_ok_and(|m| m.len() >= min_bytes) {
        return Ok(());
    }
    std::fs::create_dir_all(out.parent().unwrap_or(Path::new(".")))?;
    let bytes = std::fs::read(root().join("tests/fixtures/velodyne").join(source))?;
    let mut reader = PcapReader::new(Cursor::new(bytes)).map_err(std::io::Error::other)?;
    let mut recs = Vec::new();
    while let Ok(Some(r)) = reader.next_record() {
        recs.push((r.timestamp_ns, r.data.to_vec()));
    }
    let first = recs[0].0;
    let span_ns = recs.last().map_or(0, |r| r.0) - first + 1_000_000;
    let span_us = (span_ns / 1000) as u64;
    let tmp = out.with_extension("partial");
    let mut w = PcapWriter::new(BufWriter::new(std::fs::File::create(&tmp)?), false)?;
    let mut written = 24u64;
    let mut round = 0u64;
    while written < min_bytes {
        for (t, frame) in &recs {
            let mut f = frame.clone();
            if let Some(udp) = udp_datagram(LinkType::ETHERNET, frame) {
                let at = frame.len() - udp.payload.len();
                let ts_at = match udp.payload.len() {
                    DATA_PACKET_BYTES => Some(1200),
                    POSITION_PACKET_BYTES => Some(198),
                    _ => None,
                };
                if let Some(o) = ts_at {
                    let ts =
                        u32::from_le_bytes(f[at + o..at + o + 4].try_into().unwrap_or_default());
                    let shifted = ((u64::from(ts) + round * span_us) % HOUR_US) as u32;
                    f[at + o..at + o + 4].copy_from_slice(&shifted.to_le_bytes());
                }
            }
            w.write_frame(t + (round * span_us * 1000) as i64, &f)?;
            written += 16 + f.len() as u64;
        }
        round += 1;
    }
    drop(w.into_inner());
    std::fs::rename(tmp, out)
}

fn peer(path: &Path, model: &str, calibration: &str) -> Option<(f64, u64)> {
    let out = Command::new("python3")
        .arg(root().join("benches/velodyne_decoder_peer.py"))
        .args([path.to_str()?, model, calibration])
        .output()
        .ok()?;
    if !out.status.success() {
        eprintln!(
            "velodyne-decoder did not run: {}",
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        );
        return None;
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).ok()?;
    Some((v["seconds"].as_f64()?, v["points"].as_u64()?))
}

fn ours(path: &Path) -> (f64, f64, u64, usize) {
    let start = Instant::now();
    let mut source = open_path(path, &OpenOptions::default(), &mut |_| {
        ControlFlow::Continue(())
    })
    .expect("open");
    let index_s = start.elapsed().as_secs_f64();
    let mut points = 0u64;
    let options = DecodeOptions::default();
    for k in 0..source.frame_count() {
        points += source.frame(k, &options).expect("frame").len() as u64;
    }
    (
        start.elapsed().as_secs_f64(),
        index_s,
        points,
        source.frame_count(),
    )
}

/// Repeats a one-frame Ouster capture until the file reaches `min_bytes`, advancing the
/// frame id (so that each repeat is a frame of its own) and the column timestamps.
fn make_ouster_capture(stem: &str, out: &Path, min_bytes: u64) -> std::io::Result<()> {
    use tiepoint_cloud::ouster::{OusterMetadata, Profile};
    let meta_out = out.with_extension("json");
    let fixtures = root().join("tests/fixtures/ouster");
    std::fs::create_dir_all(out.parent().unwrap_or(Path::new(".")))?;
    std::fs::copy(fixtures.join(format!("{stem}.json")), &meta_out)?;
    if out.metadata().is_ok_and(|m| m.len() >= min_bytes) {
        return Ok(());
    }
    let m = OusterMetadata::load(&meta_out).map_err(std::io::Error::other)?;
    let bytes = std::fs::read(fixtures.join(format!("{stem}.pcap")))?;
    let mut reader = PcapReader::new(Cursor::new(bytes)).map_err(std::io::Error::other)?;
    let mut recs = Vec::new();
    while let Ok(Some(r)) = reader.next_record() {
        recs.push((r.timestamp_ns, r.data.to_vec()));
    }
    let first = recs[0].0;
    let span_ns = recs.last().map_or(0, |r| r.0) - first + 1_000_000;
    let legacy = m.profile == Profile::Legacy;
    let (header, column) = if legacy {
        (0, 16 + m.pixels_per_column * 12 + 4)
    } else {
        (
            32,
            m.lidar_packet_bytes().saturating_sub(64) / m.columns_per_packet,
        )
    };
    let tmp = out.with_extension("partial");
    let mut w = PcapWriter::new(BufWriter::new(std::fs::File::create(&tmp)?), false)?;
    let mut written = 24u64;
    let mut round = 0u64;
    while written < min_bytes {
        for (t, frame) in &recs {
            let mut f = frame.clone();
            if let Some(udp) = udp_datagram(LinkType::ETHERNET, frame)
                && udp.payload.len() == m.lidar_packet_bytes()
            {
                let at = frame.len() - udp.payload.len();
                let p = &mut f[at..];
                for c in 0..m.columns_per_packet {
                    let o = header + c * column;
                    let ts = u64::from_le_bytes(p[o..o + 8].try_into().unwrap_or_default());
                    p[o..o + 8].copy_from_slice(&(ts + round * span_ns as u64).to_le_bytes());
                    if legacy {
                        let id =
                            u16::from_le_bytes([p[o + 10], p[o + 11]]).wrapping_add(round as u16);
                        p[o + 10..o + 12].copy_from_slice(&id.to_le_bytes());
                    }
                }
                if !legacy {
                    let id = u16::from_le_bytes([p[2], p[3]]).wrapping_add(round as u16);
                    p[2..4].copy_from_slice(&id.to_le_bytes());
                }
            }
            w.write_frame(t + round as i64 * span_ns, &f)?;
            written += 16 + f.len() as u64;
        }
        round += 1;
    }
    drop(w.into_inner());
    std::fs::rename(tmp, out)
}

fn ouster_peer(path: &Path) -> Option<(f64, u64)> {
    let out = Command::new("python3")
        .arg(root().join("benches/ouster_sdk_peer.py"))
        .args([path.to_str()?, path.with_extension("json").to_str()?])
        .output()
        .ok()?;
    if !out.status.success() {
        eprintln!(
            "ouster-sdk did not run: {}",
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        );
        return None;
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).ok()?;
    Some((v["seconds"].as_f64()?, v["points"].as_u64()?))
}

fn vm_hwm_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--index-only") {
        // Child: index one file, report time and peak memory.
        let path = PathBuf::from(&args[i + 1]);
        let before = vm_hwm_kb();
        let start = Instant::now();
        let source = open_path(&path, &OpenOptions::default(), &mut |_| {
            ControlFlow::Continue(())
        })
        .expect("open");
        println!(
            "{} {} {} {}",
            start.elapsed().as_secs_f64(),
            source.frame_count(),
            before,
            vm_hwm_kb()
        );
        return;
    }
    let data = root().join("target/bench-data");
    // `cargo bench --bench decode -- ouster`: the Ouster comparison alone.
    let only_ouster = args.iter().skip(1).any(|a| a == "ouster");
    let cases = [
        (
            "vlp32c_5_half_scans.pcap",
            "vlp32c_200MB.pcap",
            "VLP32C",
            "VLP-32C.yml",
        ),
        (
            "hdl32e_moving_gprmc.pcap",
            "hdl32e_200MB.pcap",
            "HDL32E",
            "HDL-32E.yml",
        ),
    ];
    println!("decode every frame (index + decode), single thread, median of {RUNS} runs:");
    let mut ratios = Vec::new();
    for (src, name, model, cal) in cases.into_iter().filter(|_| !only_ouster) {
        let path = data.join(name);
        make_capture(src, &path, 200 << 20).expect("make capture");
        let mb = path.metadata().map(|m| m.len()).unwrap_or(0) as f64 / 1e6;
        // Ours and the peer's runs alternate, so a slower spell of a shared machine falls on
        // both sides alike.
        let mut runs: Vec<(f64, f64, u64, usize)> = Vec::new();
        let mut peers: Vec<(f64, u64)> = Vec::new();
        for _ in 0..RUNS {
            runs.push(ours(&path));
            peers.extend(peer(&path, model, cal));
        }
        runs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (secs, index_s, points, frames) = runs[RUNS / 2];
        println!(
            "  {name}: {mb:.0} MB, {frames} frames, {points} points: tiepoint {secs:.2} s ({:.1} M points/s, {:.0} MB/s; index {index_s:.2} s)",
            points as f64 / secs / 1e6,
            mb / secs
        );
        peers.sort_by(|a, b| a.0.total_cmp(&b.0));
        if let Some(&(psecs, ppoints)) = peers.get(peers.len() / 2).filter(|_| peers.len() == RUNS)
        {
            println!(
                "  {name}: velodyne-decoder {psecs:.2} s ({:.1} M points/s, {:.0} MB/s, {ppoints} points) → tiepoint is {:.2}× its speed",
                ppoints as f64 / psecs / 1e6,
                mb / psecs,
                psecs / secs
            );
            let job = if model == "VLP32C" {
                "decode-vlp32c"
            } else {
                "decode-hdl32e"
            };
            ratios.push(format!("RATIO {job} velodyne-decoder {:.2}", psecs / secs));
        }
    }
    for (stem, name, job) in [
        (
            "OS-2-128-U1_v2.3.0_1024x10",
            "os2_128_100MB.pcap",
            "decode-os2-128",
        ),
        (
            "OS-1-32-G_v2.1.1_1024x10",
            "os1_32_100MB.pcap",
            "decode-os1-32",
        ),
    ] {
        let path = data.join(name);
        make_ouster_capture(stem, &path, 100 << 20).expect("make Ouster capture");
        let mb = path.metadata().map(|m| m.len()).unwrap_or(0) as f64 / 1e6;
        let mut runs: Vec<(f64, f64, u64, usize)> = Vec::new();
        let mut peers: Vec<(f64, u64)> = Vec::new();
        for _ in 0..RUNS {
            runs.push(ours(&path));
            peers.extend(ouster_peer(&path));
        }
        runs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (secs, index_s, points, frames) = runs[RUNS / 2];
        println!(
            "  {name}: {mb:.0} MB, {frames} frames, {points} points: tiepoint {secs:.2} s ({:.1} M points/s, {:.0} MB/s; index {index_s:.2} s)",
            points as f64 / secs / 1e6,
            mb / secs
        );
        peers.sort_by(|a, b| a.0.total_cmp(&b.0));
        if let Some(&(psecs, ppoints)) = peers.get(peers.len() / 2).filter(|_| peers.len() == RUNS)
        {
            println!(
                "  {name}: ouster-sdk {psecs:.2} s ({:.1} M points/s, {:.0} MB/s, {ppoints} points) → tiepoint is {:.2}× its speed",
                ppoints as f64 / psecs / 1e6,
                mb / psecs,
                psecs / secs
            );
            ratios.push(format!("RATIO {job} ouster-sdk {:.2}", psecs / secs));
        }
    }
    if only_ouster {
        for r in ratios {
            println!("{r}");
        }
        return;
    }
    let big = data.join("vlp32c_1GiB.pcap");
    make_capture("vlp32c_5_half_scans.pcap", &big, 1 << 30).expect("make 1 GiB capture");
    let gb = big.metadata().map(|m| m.len()).unwrap_or(0) as f64 / 1e9;
    let exe = std::env::current_exe().expect("own path");
    let out = Command::new(exe)
        .args(["--index-only", big.to_str().unwrap_or("")])
        .output()
        .expect("child");
    let line = String::from_utf8_lossy(&out.stdout);
    let v: Vec<f64> = line
        .split_whitespace()
        .filter_map(|t| t.parse().ok())
        .collect();
    if v.len() == 4 {
        println!(
            "frame index of {:.2} GB: {:.2} s ({:.0} MB/s), {} frames; peak memory {:.1} MB (before opening {:.1} MB)",
            gb,
            v[0],
            gb * 1e3 / v[0],
            v[1],
            v[3] / 1024.0,
            v[2] / 1024.0
        );
    } else {
        println!(
            "index child failed: {line} {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    for r in ratios {
        println!("{r}");
    }
}
