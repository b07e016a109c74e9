//! The tile loader against a real HTTP server on 127.0.0.1 (started here), a real MBTiles
//! file built here with SQLite, and real OpenStreetMap tiles as a folder source.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tiepoint_tiles::readers::{FolderReader, HttpReader, MbtilesReader, coverage_of};
use tiepoint_tiles::{
    DiskCache, LoaderOptions, MapCamera, TileId, TileImage, TileLoader, TileReader, TileSource,
    TileState,
};

/// A 256 × 256 PNG of one colour.
fn png(rgb: [u8; 3]) -> Vec<u8> {
    let img = image::RgbImage::from_pixel(256, 256, image::Rgb(rgb));
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

/// What the server answers for a path on its n-th request of that path (0-based).
type Answer = dyn Fn(&str, usize) -> (u16, Vec<u8>, Duration) + Send + Sync;

struct Server {
    base: String,
    /// (path, User-Agent) of every request.
    log: Arc<Mutex<Vec<(String, String)>>>,
    open: Arc<AtomicUsize>,
    most_open: Arc<AtomicUsize>,
}

impl Server {
    fn start(answer: Arc<Answer>) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let base = format!("http://{}", listener.local_addr().unwrap());
        let log = Arc::new(Mutex::new(Vec::new()));
        let open = Arc::new(AtomicUsize::new(0));
        let most_open = Arc::new(AtomicUsize::new(0));
        let (l, o, m) = (log.clone(), open.clone(), most_open.clone());
        std::thread::spawn(move || {
            for stream in listener.incoming().flatten() {
                let now = o.fetch_add(1, Ordering::SeqCst) + 1;
                m.fetch_max(now, Ordering::SeqCst);
                let (l, o, answer) = (l.clone(), o.clone(), answer.clone());
                std::thread::spawn(move || {
                    serve(stream, &l, &*answer);
                    o.fetch_sub(1, Ordering::SeqCst);
                });
            }
        });
        Self {
            base,
            log,
            open,
            most_open,
        }
    }

    fn count(&self, path: &str) -> usize {
        self.log
            .lock()
            .unwrap()
            .iter()
            .filter(|(p, _)| p == path)
            .count()
    }
}

/// HTTP/1.1 with keep-alive: requests on one connection until the client closes it.
fn serve(stream: TcpStream, log: &Mutex<Vec<(String, String)>>, answer: &Answer) {
    let mut reader = BufReader::new(stream.try_clone().unwrap());
    let mut out = stream;
    loop {
        let mut line = String::new();
        if reader.read_line(&mut line).unwrap_or(0) == 0 {
            return;
        }
        let path = line.split_whitespace().nth(1).unwrap_or("").to_string();
        let mut headers = HashMap::new();
        loop {
            let mut h = String::new();
            if reader.read_line(&mut h).unwrap_or(0) == 0 {
                return;
            }
            let h = h.trim_end();
            if h.is_empty() {
                break;
            }
            if let Some((k, v)) = h.split_once(':') {
                headers.insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
            }
        }
        let nth = {
            let mut l = log.lock().unwrap();
            let n = l.iter().filter(|(p, _)| *p == path).count();
            l.push((
                path.clone(),
                headers.get("user-agent").cloned().unwrap_or_default(),
            ));
            n
        };
        let (status, body, delay) = answer(&path, nth);
        std::thread::sleep(delay);
        let mut reply = format!(
            "HTTP/1.1 {status} X\r\nContent-Length: {}\r\nContent-Type: image/png\r\n\r\n",
            body.len()
        )
        .into_bytes();
        reply.extend_from_slice(&body);
        if out.write_all(&reply).is_err() {
            return;
        }
    }
}

fn xyz(base: &str) -> TileSource {
    TileSource::Xyz {
        name: "test".into(),
        template: format!("{base}/{{z}}/{{x}}/{{y}}.png"),
        subdomains: Vec::new(),
        tms: false,
        min_zoom: 0,
        max_zoom: 19,
        attribution: "test".into(),
        terms: None,
        bounds: None,
    }
}

fn http_loader(base: &str, cache: Option<DiskCache>, backoff: Duration) -> TileLoader {
    let reader = HttpReader::new(
        &format!("{base}/{{z}}/{{x}}/{{y}}.png"),
        &[],
        false,
        Duration::from_millis(800),
    );
    TileLoader::new(
        Box::new(reader),
        LoaderOptions {
            backoff,
            cache,
            ..LoaderOptions::default()
        },
        Box::new(|| {}),
    )
}

/// Polls until every tile is in a final state (or the deadline passes).
fn settle(
    loader: &mut TileLoader,
    tiles: &[TileId],
    until: impl Fn(&TileState) -> bool,
) -> (HashMap<TileId, TileImage>, HashMap<TileId, TileState>) {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut images = HashMap::new();
    loop {
        images.extend(loader.poll());
        let states: HashMap<TileId, TileState> =
            tiles.iter().map(|&t| (t, loader.request(t))).collect();
        if states.values().all(&until) || Instant::now() > deadline {
            return (images, states);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn tiles_at(z: u8, n: u32) -> Vec<TileId> {
    (0..n)
        .map(|k| TileId {
            z,
            x: 100 + k % 4,
            y: 200 + k / 4,
        })
        .collect()
}

#[test]
fn fetches_each_tile_once_with_two_connections_and_our_user_agent_then_serves_from_cache() {
    let red = png([200, 30, 30]);
    let server = Server::start(Arc::new(move |_, _| {
        (200, red.clone(), Duration::from_millis(30))
    }));
    let cache_root = tempfile::tempdir().unwrap();
    let cache = DiskCache::new(cache_root.path(), &xyz(&server.base));
    let tiles = tiles_at(12, 12);
    let mut loader = http_loader(&server.base, Some(cache.clone()), Duration::from_millis(50));
    let (images, states) = settle(&mut loader, &tiles, |s| *s == TileState::Ready);
    assert!(
        states.values().all(|s| *s == TileState::Ready),
        "{states:?}"
    );
    assert_eq!(images.len(), tiles.len());
    let img = &images[&tiles[0]];
    assert_eq!((img.width, img.height), (256, 256));
    assert_eq!(&img.rgba[..4], &[200, 30, 30, 255]);
    for t in &tiles {
        assert_eq!(server.count(&format!("/{}/{}/{}.png", t.z, t.x, t.y)), 1);
    }
    let ua = server.log.lock().unwrap()[0].1.clone();
    assert!(
        ua.starts_with("tiepoint/") && ua.contains(env!("CARGO_PKG_VERSION")),
        "{ua}"
    );
    let most = server.most_open.load(Ordering::SeqCst);
    assert!((1..=2).contains(&most), "{most} connections at once");
    // Asking again costs nothing; a new loader (the app restarted) reads the disk cache.
    for t in &tiles {
        assert_eq!(loader.request(*t), TileState::Ready);
    }
    drop(loader);
    let requests = server.log.lock().unwrap().len();
    let mut again = http_loader(&server.base, Some(cache), Duration::from_millis(50));
    let (images, _) = settle(&mut again, &tiles, |s| *s == TileState::Ready);
    assert_eq!(images.len(), tiles.len());
    assert_eq!(
        server.log.lock().unwrap().len(),
        requests,
        "nothing fetched twice"
    );
    let _ = server.open.load(Ordering::SeqCst);
}

#[test]
fn server_errors_retry_with_backoff_and_404_is_a_missing_tile() {
    let green = png([20, 180, 40]);
    let server = Server::start(Arc::new(move |path: &str, nth| {
        match path {
            // Fails twice, then works.
            "/5/1/1.png" if nth < 2 => (503, Vec::new(), Duration::ZERO),
            "/5/2/2.png" => (404, Vec::new(), Duration::ZERO),
            "/5/3/3.png" => (200, b"<html>not a tile</html>".to_vec(), Duration::ZERO),
            _ => (200, green.clone(), Duration::ZERO),
        }
    }));
    let flaky = TileId { z: 5, x: 1, y: 1 };
    let missing = TileId { z: 5, x: 2, y: 2 };
    let corrupt = TileId { z: 5, x: 3, y: 3 };
    let mut loader = http_loader(&server.base, None, Duration::from_millis(100));
    // The first failure is reported with the next try scheduled.
    let (_, states) = settle(&mut loader, &[flaky], |s| {
        matches!(s, TileState::Failed { .. })
    });
    match &states[&flaky] {
        TileState::Failed { error, retry_in } => {
            assert!(error.contains("503"), "{error}");
            assert!(retry_in.is_some());
        }
        s => panic!("{s:?}"),
    }
    let started = Instant::now();
    let (images, _) = settle(&mut loader, &[flaky], |s| *s == TileState::Ready);
    assert_eq!(images.len(), 1);
    // Two failures: waits of 100 ms then 200 ms before the third try.
    assert!(started.elapsed() >= Duration::from_millis(250));
    assert_eq!(server.count("/5/1/1.png"), 3);
    let (_, states) = settle(&mut loader, &[missing, corrupt], |s| {
        !matches!(s, TileState::Loading)
    });
    assert_eq!(states[&missing], TileState::Missing);
    match &states[&corrupt] {
        TileState::Failed { error, retry_in } => {
            assert!(error.contains("not an image"), "{error}");
            assert_eq!(*retry_in, None, "a broken tile is not retried");
        }
        s => panic!("{s:?}"),
    }
    // Missing and broken tiles are not asked for again.
    std::thread::sleep(Duration::from_millis(300));
    let _ = settle(&mut loader, &[missing, corrupt], |_| true);
    assert_eq!(server.count("/5/2/2.png"), 1);
    assert_eq!(server.count("/5/3/3.png"), 1);
}

#[test]
fn a_dead_or_slow_server_is_a_sentence_and_the_cache_still_serves() {
    // A port nobody listens on.
    let dead = {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        format!("http://{}", l.local_addr().unwrap())
    };
    let t = TileId { z: 3, x: 1, y: 2 };
    let mut loader = http_loader(&dead, None, Duration::from_secs(5));
    let (_, states) = settle(&mut loader, &[t], |s| matches!(s, TileState::Failed { .. }));
    match &states[&t] {
        TileState::Failed { error, retry_in } => {
            assert!(
                error.contains("refused") || error.contains("connect"),
                "{error}"
            );
            assert!(retry_in.is_some_and(|d| d > Duration::from_secs(3)));
        }
        s => panic!("{s:?}"),
    }
    let slow = Server::start(Arc::new(|_, _| {
        (200, png([1, 2, 3]), Duration::from_secs(3))
    }));
    let reader = HttpReader::new(
        &format!("{}/{{z}}/{{x}}/{{y}}.png", slow.base),
        &[],
        false,
        Duration::from_millis(300),
    );
    let err = reader.read(t).unwrap_err();
    assert!(
        err.is_transient() && err.to_string().contains("timed out"),
        "{err}"
    );
    // Offline with a stale cached copy: the copy is shown.
    let root = tempfile::tempdir().unwrap();
    let cache = DiskCache::new(root.path(), &xyz(&dead)).with_max_age(Duration::ZERO);
    cache.put(t, &png([9, 9, 9])).unwrap();
    let mut offline = http_loader(&dead, Some(cache), Duration::from_secs(5));
    let (images, _) = settle(&mut offline, &[t], |s| *s == TileState::Ready);
    assert_eq!(&images[&t].rgba[..3], &[9, 9, 9]);
}

#[test]
fn the_queue_is_bounded_and_takes_the_newest_request_first() {
    let server = Server::start(Arc::new(|_, _| {
        // Slow answers, so that the burst below is queued long before the workers are free
        // again, even on a loaded machine.
        (200, png([5, 5, 5]), Duration::from_millis(200))
    }));
    let reader = HttpReader::new(
        &format!("{}/{{z}}/{{x}}/{{y}}.png", server.base),
        &[],
        false,
        Duration::from_secs(5),
    );
    let mut loader = TileLoader::new(
        Box::new(reader),
        LoaderOptions {
            max_queued: 4,
            ..LoaderOptions::default()
        },
        Box::new(|| {}),
    );
    let many = tiles_at(15, 40);
    for t in &many {
        loader.request(*t);
    }
    let last = *many.last().unwrap();
    let (images, _) = settle(&mut loader, &[last], |s| *s == TileState::Ready);
    assert!(images.contains_key(&last));
    std::thread::sleep(Duration::from_millis(1000));
    loader.poll();
    // 2 in flight at most when the burst came, plus the 4 newest queued.
    let fetched = server.log.lock().unwrap().len();
    assert!(fetched <= 2 + 4 + 2, "{fetched} of 40 fetched");
}

fn fixture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiles/osm_wroclaw_z10")
}

#[test]
fn real_openstreetmap_tiles_from_a_folder() {
    let reader = FolderReader::new(&fixture_dir(), false).unwrap();
    let bytes = reader
        .read(TileId {
            z: 10,
            x: 559,
            y: 341,
        })
        .unwrap()
        .unwrap();
    let img = image::load_from_memory(&bytes).unwrap();
    assert_eq!((img.width(), img.height()), (256, 256));
    assert_eq!(reader.read(TileId { z: 10, x: 1, y: 1 }).unwrap(), None);
    // The four tiles are around Wrocław (51.1° N, 17.0° E).
    let cam = MapCamera::looking_at(51.11, 17.03, 10.0, [512.0, 512.0]);
    let visible = cam.visible_tiles(10);
    let present: Vec<_> = visible
        .iter()
        .filter(|t| reader.read(**t).unwrap().is_some())
        .collect();
    assert!(present.len() >= 2, "{visible:?}");
    let mut loader = TileLoader::new(Box::new(reader), LoaderOptions::default(), Box::new(|| {}));
    let t = TileId {
        z: 10,
        x: 560,
        y: 342,
    };
    let (images, _) = settle(&mut loader, &[t], |s| *s == TileState::Ready);
    assert_eq!(images[&t].rgba.len(), 256 * 256 * 4);
    let err = FolderReader::new(Path::new("/no/such/tiles"), false)
        .err()
        .unwrap();
    assert!(err.to_string().contains("no such folder"), "{err}");
}

#[test]
fn mbtiles_rows_count_from_the_south() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("site.mbtiles");
    {
        let c = rusqlite::Connection::open(&path).unwrap();
        c.execute_batch(
            "CREATE TABLE metadata (name TEXT, value TEXT);
             CREATE TABLE tiles (zoom_level INTEGER, tile_column INTEGER, tile_row INTEGER, tile_data BLOB);
             CREATE UNIQUE INDEX tile_index ON tiles (zoom_level, tile_column, tile_row);
             INSERT INTO metadata VALUES ('name', 'test site'), ('format', 'png'),
               ('minzoom', '1'), ('maxzoom', '2'), ('attribution', 'test imagery');",
        )
        .unwrap();
        // At zoom 2 the XYZ row 0 (north) is TMS row 3.
        for (x, tms_row, rgb) in [(1, 3, [255, 0, 0]), (1, 0, [0, 0, 255])] {
            c.execute(
                "INSERT INTO tiles VALUES (2, ?1, ?2, ?3)",
                (x, tms_row, png(rgb)),
            )
            .unwrap();
        }
    }
    let reader = MbtilesReader::open(&path).unwrap();
    assert_eq!(reader.info.max_zoom, Some(2));
    assert_eq!(reader.info.attribution.as_deref(), Some("test imagery"));
    let north = reader.read(TileId { z: 2, x: 1, y: 0 }).unwrap().unwrap();
    let img = image::load_from_memory(&north).unwrap().to_rgb8();
    assert_eq!(img.get_pixel(0, 0).0, [255, 0, 0]);
    let south = reader.read(TileId { z: 2, x: 1, y: 3 }).unwrap().unwrap();
    assert_eq!(
        image::load_from_memory(&south)
            .unwrap()
            .to_rgb8()
            .get_pixel(9, 9)
            .0,
        [0, 0, 255]
    );
    assert_eq!(reader.read(TileId { z: 2, x: 0, y: 0 }).unwrap(), None);

    // Not MBTiles: an SQLite file without tiles, and a file that is not SQLite.
    let other = dir.path().join("other.sqlite");
    rusqlite::Connection::open(&other)
        .unwrap()
        .execute_batch("CREATE TABLE x (a);")
        .unwrap();
    let e = MbtilesReader::open(&other).err().unwrap().to_string();
    assert!(e.contains("no `tiles` table"), "{e}");
    let text = dir.path().join("notes.mbtiles");
    std::fs::write(&text, "hello, not a database, just some words in a file").unwrap();
    let e = MbtilesReader::open(&text).err().unwrap().to_string();
    assert!(e.contains("notes.mbtiles"), "{e}");
}

#[test]
fn a_marker_round_trips_through_the_screen_within_a_millimetre_at_zoom_21() {
    // Around the sample site and far from it; sub-pixel positions everywhere on the view.
    let mut worst_m: f64 = 0.0;
    for (lat, lon) in [
        (39.5446, -119.8089),
        (-33.86, 151.21),
        (64.1, -21.9),
        (0.0, 0.0),
    ] {
        let cam = MapCamera::looking_at(lat, lon, 21.0, [1920.0, 1080.0]);
        for k in 0..200 {
            let x = (k as f64 * 37.77) % 1920.0;
            let y = (k as f64 * 19.31) % 1080.0;
            let (la, lo) = cam.to_lat_lon(x, y);
            let back = cam.to_screen(la, lo);
            let px = (back[0] - x).hypot(back[1] - y);
            worst_m = worst_m.max(px * cam.metres_per_pixel());
            // And from lat/lon: the screen point maps back to the same place.
            let (la2, lo2) = cam.to_lat_lon(back[0], back[1]);
            let dn = (la2 - la).to_radians() * 6_371_000.0;
            let de = (lo2 - lo).to_radians() * 6_371_000.0 * la.to_radians().cos();
            worst_m = worst_m.max(dn.hypot(de));
        }
    }
    eprintln!("worst lat/lon ⇄ screen round trip at zoom 21: {worst_m:.2e} m");
    assert!(worst_m < 1e-3, "worst round trip {worst_m} m");
}

/// Reads the whole body of a tiny request by hand: the server above must speak HTTP well
/// enough for ureq, so check it with a raw socket too.
#[test]
fn the_test_server_speaks_http() {
    let server = Server::start(Arc::new(|_, _| (200, b"ok".to_vec(), Duration::ZERO)));
    let mut s = TcpStream::connect(server.base.trim_start_matches("http://")).unwrap();
    s.write_all(b"GET /1/2/3.png HTTP/1.1\r\nHost: x\r\nUser-Agent: raw\r\n\r\n")
        .unwrap();
    // TCP may deliver the reply in pieces: read until the announced body is all here.
    let mut got = Vec::new();
    let mut buf = [0u8; 128];
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    while !got.ends_with(b"\r\n\r\nok") {
        let n = s.read(&mut buf).unwrap();
        assert!(n > 0, "closed early: {}", String::from_utf8_lossy(&got));
        got.extend_from_slice(&buf[..n]);
    }
    let text = String::from_utf8_lossy(&got);
    assert!(
        text.starts_with("HTTP/1.1 200") && text.ends_with("ok"),
        "{text}"
    );
    assert_eq!(server.count("/1/2/3.png"), 1);
}

/// A source that has no tiles at all (and an offline server that fails every one): each tile
/// looked at leaves a state, and panning a whole afternoon must not keep them all.
#[test]
fn the_states_of_tiles_panned_past_stay_within_their_budget() {
    struct Nothing;
    impl TileReader for Nothing {
        fn read(&self, tile: TileId) -> Result<Option<Vec<u8>>, tiepoint_tiles::TileError> {
            if tile.x.is_multiple_of(2) {
                Ok(None)
            } else {
                Err(tiepoint_tiles::TileError::Permanent("offline".into()))
            }
        }
    }
    let max = 200;
    let mut loader = TileLoader::new(
        Box::new(Nothing),
        LoaderOptions {
            max_tracked: max,
            ..LoaderOptions::default()
        },
        Box::new(|| {}),
    );
    // A view of 12 tiles panned one column a frame across 500 columns, asked for every frame.
    let mut most = 0;
    for col in 0..500u32 {
        let view: Vec<TileId> = (0..12)
            .map(|k| TileId {
                z: 18,
                x: 1000 + col + k % 4,
                y: 5000 + k / 4,
            })
            .collect();
        for _ in 0..3 {
            loader.poll();
            for t in &view {
                loader.request(*t);
            }
            most = most.max(loader.tracked());
        }
    }
    assert!(most <= max, "{most} states kept (budget {max})");
    // What is in view now keeps its state: missing and failed, not asked for again.
    let last: Vec<TileId> = (0..12)
        .map(|k| TileId {
            z: 18,
            x: 1499 + k % 4,
            y: 5000 + k / 4,
        })
        .collect();
    let (_, states) = settle(&mut loader, &last, |s| *s != TileState::Loading);
    assert!(
        states
            .values()
            .all(|s| matches!(s, TileState::Missing | TileState::Failed { .. })),
        "{states:?}"
    );
    assert!(loader.tracked() <= max);
}

/// The real Autzen orthophoto (PDAL test data, copied under tests/fixtures/autzen): the
/// MBTiles file states its zooms and bounds; the XYZ folder of the same tiles (z17–18) is
/// found to hold the same area from its own file names.
#[test]
fn a_real_mbtiles_file_and_tile_folder_say_what_they_cover() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/autzen");
    let c = coverage_of(&TileSource::Mbtiles {
        name: "autzen".into(),
        path: root.join("autzen_ortho_z14-18.mbtiles"),
    });
    assert_eq!(c.zooms, Some((14, 18)));
    let b = c.bounds.unwrap();
    assert!((b.west + 123.075_39).abs() < 1e-5 && (b.north - 44.062_29).abs() < 1e-5);
    let folder = TileSource::Folder {
        name: "autzen".into(),
        path: root.join("autzen_ortho_xyz"),
        tms: false,
        min_zoom: 0,
        max_zoom: 22,
        attribution: String::new(),
    };
    let f = coverage_of(&folder);
    assert_eq!(f.zooms, Some((17, 18)));
    let fb = f.bounds.unwrap();
    // The folder's z17 tiles cover the file's bounds (tiles are ~230 m at z17 here).
    assert!(fb.west <= b.west && fb.east >= b.east && fb.south <= b.south && fb.north >= b.north);
    assert!(fb.east - fb.west < 0.02, "{fb:?}");
    // The folder's bounds lie on tile edges: a view of them asks for no tile beyond them.
    let cam = tiepoint_tiles::MapCamera::looking_at(44.056, -123.069, 17.0, [4000.0, 4000.0]);
    if let tiepoint_tiles::TilePlan::Draw { tiles, .. } = tiepoint_tiles::plan(&cam, &f) {
        assert_eq!(tiles.len(), 6 * 8, "{tiles:?}");
    } else {
        panic!("no plan");
    }
    // The centre of either is on the stadium.
    for (lat, lon) in [b.centre(), fb.centre()] {
        assert!(b.contains(lat, lon), "{lat},{lon}");
    }
}
