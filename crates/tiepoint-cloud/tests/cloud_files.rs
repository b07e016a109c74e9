//! Cloud files that lie or are damaged (issue 15, item 5) and streamed reading (item 13):
//! headers that make every coordinate nonsense are refused naming the field, non-finite
//! points are left out and counted, counts that disagree with the data are reported with
//! the numbers, no reader ever returns a non-finite coordinate, and the chunked readers
//! return exactly the points of a whole-file read.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use tiepoint_cloud::formats::writer::CloudWriter;
use tiepoint_cloud::formats::{csv, las, pcd, ply};
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{
    ChunkReader, CloudSource, Format, OpenOptions, PointCloud, ReturnType, open_path,
};

fn go(_: tiepoint_cloud::Progress) -> ControlFlow<()> {
    ControlFlow::Continue(())
}

fn open(path: &Path) -> Result<CloudSource, String> {
    open_path(path, &OpenOptions::default(), &mut go).map_err(|e| e.to_string())
}

/// Opens and reads the whole cloud; the error as text.
fn read(path: &Path) -> Result<(PointCloud, Vec<String>), String> {
    let mut s = open(path)?;
    let c = s
        .frame(0, &DecodeOptions::default())
        .map_err(|e| e.to_string())?;
    Ok((c, s.read_warnings().to_vec()))
}

/// A small cloud with every attribute, at coordinates f32 and f64 both hold exactly.
fn sample_cloud(n: usize, far: bool) -> PointCloud {
    let base = if far { 1000.0 } else { 0.0 };
    let pts: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            let f = i as f64;
            [
                base + (f * 0.25) % 40.0 - 20.0,
                base + (f * 0.5) % 30.0 - 15.0,
                (f * 0.125) % 4.0 - 2.0,
            ]
        })
        .collect();
    let mut c = PointCloud::from_f64_positions(&pts);
    c.intensity = Some((0..n).map(|i| (i % 200) as f32).collect());
    c.ring = Some((0..n).map(|i| (i % 32) as u16).collect());
    c.azimuth_deg = Some((0..n).map(|i| (i % 360) as f32).collect());
    c.time_offset_us = Some((0..n).map(|i| (i * 10) as f32).collect());
    c.return_type = Some(
        (0..n)
            .map(|i| ReturnType::from_code((i % 3) as u8))
            .collect(),
    );
    c.meta.start_time_us = Some(1_000_000);
    c
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn pcd_ascii(header_extra: &str, rows: &str, points: usize, width: usize, height: usize) -> String {
    format!(
        "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {width}\nHEIGHT {height}\n{header_extra}POINTS {points}\nDATA ascii\n{rows}"
    )
}

fn pcd_binary(points_in_header: usize, pts: &[[f32; 3]]) -> Vec<u8> {
    let mut b = format!(
        "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {points_in_header}\nHEIGHT 1\nPOINTS {points_in_header}\nDATA binary\n"
    )
    .into_bytes();
    for p in pts {
        for v in p {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    b
}

fn ply_binary(vertices_in_header: usize, pts: &[[f32; 3]]) -> Vec<u8> {
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {vertices_in_header}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    .into_bytes();
    for p in pts {
        for v in p {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    b
}

fn las_file(dir: &Path, name: &str, n: usize) -> PathBuf {
    let p = dir.join(name);
    las::write_las(&p, &sample_cloud(n, true)).unwrap();
    p
}

fn patch_f64(path: &Path, at: usize, v: f64) {
    let mut b = std::fs::read(path).unwrap();
    b[at..at + 8].copy_from_slice(&v.to_le_bytes());
    std::fs::write(path, b).unwrap();
}

fn all_finite(c: &PointCloud) -> bool {
    c.origin.iter().all(|v| v.is_finite())
        && c.positions.iter().flatten().all(|v| v.is_finite())
        && (0..c.len()).all(|i| c.position_f64(i).iter().all(|v| v.is_finite()))
}

#[test]
fn las_headers_that_make_every_coordinate_nonsense_are_refused_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    // x scale at byte 131, y 139, z 147; x offset 155, y 163, z 171.
    for (at, v, field) in [
        (131, f64::NAN, "x scale factor is NaN"),
        (139, 1e308, "y scale factor is 1e308"),
        (147, 0.0, "z scale factor is 0"),
        (131, f64::INFINITY, "x scale factor is inf"),
        (155, f64::NAN, "x offset is NaN"),
        (163, 1e308, "y offset is 1e308"),
        (171, f64::NEG_INFINITY, "z offset is -inf"),
    ] {
        let p = las_file(dir.path(), "bad.las", 10);
        patch_f64(&p, at, v);
        let e = read(&p).unwrap_err();
        assert!(
            e.contains("bad.las") && e.contains(field) && e.contains(&format!("byte {at}")),
            "{field}: {e}"
        );
    }
    // A sane file reads, with finite coordinates.
    let p = las_file(dir.path(), "good.las", 10);
    let (c, w) = read(&p).unwrap();
    assert_eq!(c.len(), 10);
    assert!(all_finite(&c) && w.is_empty(), "{w:?}");
}

#[test]
fn a_las_header_claiming_billions_of_points_is_refused_before_any_allocation() {
    let dir = tempfile::tempdir().unwrap();
    let p = las_file(dir.path(), "hostile.las", 5);
    let mut b = std::fs::read(&p).unwrap();
    b[107..111].copy_from_slice(&4_000_000_000u32.to_le_bytes());
    std::fs::write(&p, b).unwrap();
    // Opening (what `info` does) and reading both refuse with the numbers; neither
    // reserves room for 4e9 points (which would abort the test process).
    let e = open(&p).err().expect("refused");
    assert!(
        e.contains("hostile.las")
            && e.contains("claims 4000000000 points")
            && e.contains("room for 5"),
        "{e}"
    );
    // A valid file's count and bounds come from its header alone.
    let p = las_file(dir.path(), "ok.las", 50);
    let mut s = open(&p).unwrap();
    let st = s.stats(0, &DecodeOptions::default()).unwrap();
    assert!(st.from_header);
    assert_eq!(st.points, 50);
    let (lo, hi) = st.bounds.unwrap();
    assert!(
        (lo[0] - 980.0).abs() < 1e-3 && hi[0] <= 1020.0,
        "{lo:?} {hi:?}"
    );
}

#[test]
fn pcd_counts_that_disagree_with_the_data_are_reported_with_the_numbers() {
    let dir = tempfile::tempdir().unwrap();
    // WIDTH × HEIGHT ≠ POINTS: refused.
    let p = write(
        dir.path(),
        "wh.pcd",
        pcd_ascii("", "1 2 3\n4 5 6\n", 2, 3, 1).as_bytes(),
    );
    let e = read(&p).unwrap_err();
    assert!(
        e.contains("wh.pcd") && e.contains("WIDTH 3 × HEIGHT 1 = 3 points, but POINTS says 2"),
        "{e}"
    );
    // POINTS below the data (binary): read, with a warning counting what was ignored.
    let pts = [[1f32, 2., 3.], [4., 5., 6.], [7., 8., 9.]];
    let p = write(dir.path(), "short.pcd", &pcd_binary(2, &pts));
    let (c, w) = read(&p).unwrap();
    assert_eq!(c.len(), 2);
    assert!(
        w.iter()
            .any(|w| w.contains("12 bytes follow the 2 points") && w.contains("room for 1 more")),
        "{w:?}"
    );
    // Trailing bytes that are not a whole point.
    let mut b = pcd_binary(3, &pts);
    b.extend_from_slice(b"junk");
    let p = write(dir.path(), "trail.pcd", &b);
    let (c, w) = read(&p).unwrap();
    assert_eq!(c.len(), 3);
    assert!(
        w.iter().any(|w| w.contains("4 bytes follow the 3 points")),
        "{w:?}"
    );
    // POINTS below the data (ascii).
    let p = write(
        dir.path(),
        "ascii.pcd",
        pcd_ascii("", "1 2 3\n4 5 6\n7 8 9\n10 11 12\n", 2, 2, 1).as_bytes(),
    );
    let (c, w) = read(&p).unwrap();
    assert_eq!(c.len(), 2);
    assert!(
        w.iter().any(|w| w.contains("2 data lines from line 12 on")),
        "{w:?}"
    );
    // POINTS above the data: refused.
    let p = write(dir.path(), "long.pcd", &pcd_binary(5, &pts));
    let e = read(&p).unwrap_err();
    assert!(e.contains("ends after 3 of 5 points"), "{e}");
}

#[test]
fn non_finite_points_are_left_out_and_counted_in_every_format() {
    let dir = tempfile::tempdir().unwrap();
    // An organised PCD (HEIGHT 2) marks pixels without a return with NaN: said so.
    let p = write(
        dir.path(),
        "organised.pcd",
        pcd_ascii("", "1 2 3\nnan nan nan\n4 5 6\nnan nan nan\n", 4, 2, 2).as_bytes(),
    );
    let (c, w) = read(&p).unwrap();
    assert_eq!(c.len(), 2);
    assert!(all_finite(&c));
    assert!(
        w.iter().any(|w| w.contains("2 of 4 points have no return")),
        "{w:?}"
    );
    // An unorganised PCD with inf and an absurd coordinate.
    let pts = [
        [1f32, 2., 3.],
        [f32::INFINITY, 0., 0.],
        [0., 3e38, 0.],
        [4., 5., 6.],
    ];
    let p = write(dir.path(), "inf.pcd", &pcd_binary(4, &pts));
    let (c, w) = read(&p).unwrap();
    assert_eq!(c.len(), 2);
    assert!(all_finite(&c));
    assert!(
        w.iter()
            .any(|w| w.contains("2 of 4 points have a coordinate that is not a finite number")),
        "{w:?}"
    );
    // PLY, binary and ascii.
    let pts = [[1f32, 2., 3.], [f32::NAN, 0., 0.], [4., 5., 6.]];
    let p = write(dir.path(), "nan.ply", &ply_binary(3, &pts));
    let (c, w) = read(&p).unwrap();
    assert_eq!(c.len(), 2);
    assert!(w.iter().any(|w| w.contains("1 of 3 points")), "{w:?}");
    let a = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\nnan 1 1\n1 inf 1\n";
    let p = write(dir.path(), "nan_ascii.ply", a.as_bytes());
    let (c, w) = read(&p).unwrap();
    assert_eq!(c.len(), 1);
    assert!(w.iter().any(|w| w.contains("2 of 3 points")), "{w:?}");
    // CSV rows with NaN, inf and 1e308.
    let p = write(
        dir.path(),
        "nan.csv",
        b"x,y,z\n1,2,3\nNaN,1,1\n1,inf,1\n1,1,1e308\n4,5,6\n",
    );
    let (c, w) = read(&p).unwrap();
    assert_eq!(c.len(), 2);
    assert!(all_finite(&c));
    assert!(w.iter().any(|w| w.contains("3 of 5 points")), "{w:?}");
}

#[test]
fn ply_counts_that_disagree_with_the_data_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let pts = [[1f32, 2., 3.], [4., 5., 6.], [7., 8., 9.]];
    // More vertices announced than the data holds: refused.
    let p = write(dir.path(), "long.ply", &ply_binary(4, &pts));
    let e = read(&p).unwrap_err();
    assert!(
        e.contains("long.ply") && e.contains("ends before the 4 vertex items"),
        "{e}"
    );
    // Fewer: the rest reported.
    let p = write(dir.path(), "short.ply", &ply_binary(2, &pts));
    let (c, w) = read(&p).unwrap();
    assert_eq!(c.len(), 2);
    assert!(w.iter().any(|w| w.contains("12 bytes from byte")), "{w:?}");
    let a = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5 6\n";
    let p = write(dir.path(), "short_ascii.ply", a.as_bytes());
    let (c, w) = read(&p).unwrap();
    assert_eq!(c.len(), 1);
    assert!(w.iter().any(|w| w.contains("3 values from line")), "{w:?}");
    // A face list that runs past the end.
    let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
    for v in [1f32, 2., 3.] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b.push(200);
    let p = write(dir.path(), "faces.ply", &b);
    let e = read(&p).unwrap_err();
    assert!(e.contains("the file ends in face item 0"), "{e}");
}

/// Every format written from the same cloud, as (name, bytes or a path written).
fn files_of_every_format(dir: &Path, c: &PointCloud) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut b = Vec::new();
    csv::write_csv(&mut b, c).unwrap();
    out.push(write(dir, "c.csv", &b));
    b.clear();
    pcd::write_pcd(&mut b, c).unwrap();
    out.push(write(dir, "c.pcd", &b));
    // Ascii PCD and PLY by hand.
    let mut t = String::from(
        "VERSION .7\nFIELDS x y z intensity ring\nSIZE 4 4 4 4 2\nTYPE F F F F U\nCOUNT 1 1 1 1 1\n",
    );
    t.push_str(&format!(
        "WIDTH {0}\nHEIGHT 1\nPOINTS {0}\nDATA ascii\n",
        c.len()
    ));
    let mut ply_t = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty float intensity\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n",
        c.len()
    );
    for i in 0..c.len() {
        let p = c.position_f64(i);
        let inten = c.intensity.as_ref().unwrap()[i];
        t.push_str(&format!(
            "{} {} {} {} {}\n",
            p[0],
            p[1],
            p[2],
            inten,
            c.ring.as_ref().unwrap()[i]
        ));
        ply_t.push_str(&format!("{} {} {} {}\n", p[0], p[1], p[2], inten));
    }
    ply_t.push_str("3 0 1 2\n3 1 2 3\n");
    out.push(write(dir, "a.pcd", t.as_bytes()));
    out.push(write(dir, "a.ply", ply_t.as_bytes()));
    b.clear();
    ply::write_ply(&mut b, c).unwrap();
    out.push(write(dir, "c.ply", &b));
    let p = dir.join("c.las");
    las::write_las(&p, c).unwrap();
    out.push(p);
    out
}

fn same_points(a: &PointCloud, b: &PointCloud, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}");
    for i in 0..a.len() {
        assert_eq!(a.position_f64(i), b.position_f64(i), "{what} point {i}");
    }
    assert_eq!(a.intensity, b.intensity, "{what}");
    assert_eq!(a.ring, b.ring, "{what}");
    assert_eq!(a.azimuth_deg, b.azimuth_deg, "{what}");
    assert_eq!(a.return_type, b.return_type, "{what}");
    assert_eq!(a.rgb, b.rgb, "{what}");
    let abs = |c: &PointCloud| -> Option<Vec<f64>> {
        let s = c.meta.start_time_us.unwrap_or(0) as f64;
        c.time_offset_us
            .as_ref()
            .map(|t| t.iter().map(|&t| s + f64::from(t)).collect())
    };
    assert_eq!(abs(a), abs(b), "{what} times");
}

#[test]
fn chunked_readers_return_exactly_the_points_of_a_whole_read() {
    let dir = tempfile::tempdir().unwrap();
    for far in [false, true] {
        let c = sample_cloud(1000, far);
        for path in files_of_every_format(dir.path(), &c) {
            let what = format!("{} (far {far})", path.display());
            let (whole, _) = read(&path).unwrap();
            assert_eq!(whole.len(), 1000, "{what}");
            let format = open(&path).unwrap().format();
            for chunk in [1, 7, 333, 1000, 5000] {
                let mut r = ChunkReader::open(&path, format).unwrap();
                let mut parts = Vec::new();
                while let Some(part) = r.read_chunk(chunk).unwrap() {
                    assert!(part.len() <= chunk, "{what}: chunk of {}", part.len());
                    parts.push(part);
                }
                // Gathered without re-basing: each point from its own chunk.
                let mut i = 0;
                for part in &parts {
                    for j in 0..part.len() {
                        assert_eq!(
                            part.position_f64(j),
                            whole.position_f64(i),
                            "{what} chunk {chunk} point {i}"
                        );
                        i += 1;
                    }
                }
                assert_eq!(i, 1000, "{what} chunk {chunk}");
                // And the same attributes, chunk after chunk.
                let mut gathered = PointCloud::default();
                for part in parts {
                    gathered = if gathered.is_empty() {
                        part
                    } else {
                        let mut all =
                            PointCloud::from_position_fn(gathered.len() + part.len(), |k| {
                                if k < gathered.len() {
                                    gathered.position_f64(k)
                                } else {
                                    part.position_f64(k - gathered.len())
                                }
                            });
                        fn cat<T: Clone>(a: &Option<Vec<T>>, b: &Option<Vec<T>>) -> Option<Vec<T>> {
                            a.as_ref()
                                .zip(b.as_ref())
                                .map(|(a, b)| [a.clone(), b.clone()].concat())
                        }
                        all.intensity = cat(&gathered.intensity, &part.intensity);
                        all.ring = cat(&gathered.ring, &part.ring);
                        all.azimuth_deg = cat(&gathered.azimuth_deg, &part.azimuth_deg);
                        all.return_type = cat(&gathered.return_type, &part.return_type);
                        all.rgb = cat(&gathered.rgb, &part.rgb);
                        let (sa, sb) = (
                            gathered.meta.start_time_us.unwrap_or(0),
                            part.meta.start_time_us.unwrap_or(0),
                        );
                        all.meta.start_time_us = gathered.meta.start_time_us;
                        all.time_offset_us = gathered
                            .time_offset_us
                            .as_ref()
                            .zip(part.time_offset_us.as_ref())
                            .map(|(a, b)| {
                                a.iter()
                                    .copied()
                                    .chain(
                                        b.iter().map(|&t| (f64::from(t) + (sb - sa) as f64) as f32),
                                    )
                                    .collect()
                            });
                        all
                    };
                }
                same_points(&gathered, &whole, &format!("{what} chunk {chunk}"));
            }
        }
    }
}

#[test]
fn the_view_of_a_big_cloud_keeps_every_kth_point_within_the_budget() {
    let dir = tempfile::tempdir().unwrap();
    let c = sample_cloud(1000, false);
    for path in files_of_every_format(dir.path(), &c) {
        let mut s = open(&path).unwrap();
        let (whole, none) = s.frame_view(0, &DecodeOptions::default(), 5000).unwrap();
        assert!(none.is_none());
        let (view, d) = s.frame_view(0, &DecodeOptions::default(), 300).unwrap();
        let d = d.expect("thinned");
        assert_eq!((d.every, d.total), (4, 1000), "{}", path.display());
        assert_eq!(view.len(), 250);
        for (k, i) in (0..1000).step_by(4).enumerate() {
            assert_eq!(
                view.position_f64(k),
                whole.position_f64(i),
                "{}",
                path.display()
            );
        }
        assert_eq!(
            view.intensity.as_ref().map(|v| v[10]),
            whole.intensity.as_ref().map(|v| v[40])
        );
    }
}

#[test]
fn a_cloud_written_chunk_by_chunk_reads_back_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let c = sample_cloud(1000, true);
    for ext in ["csv", "pcd", "ply", "las"] {
        for chunk in [usize::MAX, 64] {
            let src = dir.path().join("src.csv");
            let mut b = Vec::new();
            csv::write_csv(&mut b, &c).unwrap();
            std::fs::write(&src, b).unwrap();
            let mut r = ChunkReader::open(&src, Format::Csv).unwrap();
            let out = dir.path().join(format!("out.{ext}"));
            let mut w = CloudWriter::create(&out, ext).unwrap();
            while let Some(part) = r.read_chunk(chunk).unwrap() {
                w.write(part).unwrap();
            }
            assert_eq!(w.finish().unwrap(), 1000);
            let (back, warnings) = read(&out).unwrap();
            assert!(warnings.is_empty(), "{ext}: {warnings:?}");
            assert_eq!(back.len(), 1000, "{ext} chunk {chunk}");
            for i in 0..1000 {
                let (a, b) = (back.position_f64(i), c.position_f64(i));
                assert!(
                    (0..3).all(|k| (a[k] - b[k]).abs() < 1e-3),
                    "{ext} {i}: {a:?} {b:?}"
                );
            }
        }
    }
}

/// A tiny deterministic generator (xorshift64*), so failures reproduce.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// One random damage: flipped bytes, a cut, an inserted or overwritten token, a number made
/// huge, NaN or inf.
fn damage(bytes: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = bytes.to_vec();
    for _ in 0..1 + rng.below(3) {
        match rng.below(7) {
            0 => {
                let at = rng.below(b.len());
                b[at] = rng.next() as u8;
            }
            1 => {
                let at = rng.below(b.len());
                b.truncate(at);
            }
            2 => {
                let at = rng.below(b.len() + 1);
                let tok = [
                    "nan",
                    "inf",
                    "-inf",
                    "1e308",
                    "NaN",
                    " ",
                    "\n",
                    "99999999999",
                ][rng.below(8)];
                b.splice(at..at, tok.bytes());
            }
            3 => {
                // A non-finite or huge binary float over 4 or 8 bytes.
                if b.len() > 8 {
                    let at = rng.below(b.len() - 8);
                    let v = [f64::NAN, f64::INFINITY, 1e308, -1e308][rng.below(4)];
                    if rng.below(2) == 0 {
                        b[at..at + 8].copy_from_slice(&v.to_le_bytes());
                    } else {
                        b[at..at + 4].copy_from_slice(&(v as f32).to_le_bytes());
                    }
                }
            }
            4 => {
                // Change a digit in the header (counts, sizes).
                let head = b.len().min(400);
                let digits: Vec<usize> = (0..head).filter(|&i| b[i].is_ascii_digit()).collect();
                if !digits.is_empty() {
                    let at = digits[rng.below(digits.len())];
                    b[at] = b'0' + rng.below(10) as u8;
                }
            }
            5 => {
                let at = rng.below(b.len());
                let n = rng.below(64).min(b.len() - at);
                b.drain(at..at + n);
            }
            _ => {
                let extra: Vec<u8> = (0..rng.below(40)).map(|_| rng.next() as u8).collect();
                b.extend(extra);
            }
        }
        if b.is_empty() {
            b.push(b'x');
        }
    }
    b
}

#[test]
fn no_reader_panics_or_returns_a_non_finite_coordinate_on_damaged_files() {
    let dir = tempfile::tempdir().unwrap();
    let c = sample_cloud(40, true);
    let mut originals: Vec<(String, Vec<u8>)> = files_of_every_format(dir.path(), &c)
        .into_iter()
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    // A LAZ too.
    let laz = dir.path().join("c.laz");
    las::write_las(&laz, &c).unwrap();
    originals.push(("c.laz".into(), std::fs::read(&laz).unwrap()));
    let mut rng = Rng(0x5eed_1234_abcd_ef01);
    let (mut ok, mut refused) = (0, 0);
    for round in 0..250 {
        for (name, bytes) in &originals {
            let damaged = damage(bytes, &mut rng);
            let path = dir.path().join(format!("damaged_{name}"));
            std::fs::write(&path, &damaged).unwrap();
            let Ok(mut s) = open(&path) else {
                refused += 1;
                continue;
            };
            // Whole, chunked and thinned reads.
            match s.frame(0, &DecodeOptions::default()) {
                Ok(cloud) => {
                    assert!(all_finite(&cloud), "round {round} {name}: non-finite");
                    ok += 1;
                }
                Err(e) => {
                    let e = e.to_string();
                    assert!(e.contains(&format!("damaged_{name}")), "{e}");
                    refused += 1;
                }
            }
            if let Ok(mut ch) = s.chunks(0, &DecodeOptions::default(), 7) {
                while let Ok(Some(part)) = ch.next_chunk() {
                    assert!(all_finite(&part), "round {round} {name}: non-finite chunk");
                }
            }
            if let Ok((v, _)) = s.frame_view(0, &DecodeOptions::default(), 10) {
                assert!(all_finite(&v) && v.len() <= 10, "round {round} {name}");
            }
            if let Ok(st) = s.stats(0, &DecodeOptions::default())
                && let Some((lo, hi)) = st.bounds
            {
                assert!(
                    lo.iter().chain(&hi).all(|v| v.is_finite()),
                    "round {round} {name}"
                );
            }
        }
    }
    // The damage is real: some files are refused, some still read.
    assert!(ok > 100 && refused > 100, "{ok} read, {refused} refused");
}
