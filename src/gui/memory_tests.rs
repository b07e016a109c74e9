//! Memory over a long session (issue 24, item 10): a scripted session does what a user does
//! in twenty minutes, compressed — frames stepped, the 3-D view orbited and zoomed, the map
//! panned and zoomed across levels over a basemap of thousands of tiles, the sensors switched,
//! pairs toggled, dragged, undone and redone, the export dialog opened with each format, the
//! quality report written — and the process's memory (RSS) and the app's caches are sampled
//! as it goes.
//!
//! `memory_stays_bounded_over_a_short_session` is the CI check (about a minute on
//! lavapipe): every cache stays within its stated budget and RSS stops growing once the
//! caches are full. `a_twenty_minute_session_reports_its_memory` (ignored: 600 rounds, some
//! twenty minutes on lavapipe) prints the figures of the full session:
//!
//! ```text
//! cargo test --release --bin tiepoint gui::tests::memory -- --ignored --nocapture
//! ```
//!
//! `TIEPOINT_MEMORY_ROUNDS`, `TIEPOINT_MEMORY_EVERY` (samples), `TIEPOINT_MEMORY_RENDER_EVERY`
//! (rounds drawn) and `TIEPOINT_MEMORY_SKIP` (see `doing`) change the session; `TIEPOINT_MEMORY_FORGET=1` keeps the window alive at the end
//! so that a heap profiler (`heaptrack`) shows what it holds as leaked.
//!
//! What was found (issue 24): the tile loader kept a state for every tile ever looked at
//! (missing and failed ones included) — now at most `MAX_TRACKED_TILES`; the map's textures
//! were bounded by count only (a 512 px tile is 1 MiB) — now by `MAX_TILE_BYTES` too, never
//! evicting what the frame draws; the 3-D view made new GPU buffers for every frame stepped
//! to — now it writes each frame into the last one's (`Renderer::update_points`). Drawn on
//! lavapipe, RSS grew with every frame drawn, in the software driver's own memory: the 3-D
//! view now draws its points and finishes its image (splats, EDL) only when the view changes,
//! and a repaint only copies that image, which grows nothing (a hover in a real window: 40 s,
//! 272 → 526 MB before, 264 → 279 MB after). A frame that did change (a capture playing)
//! still grew Mesa 22.3's memory by ~1 MB a draw: its llvmpipe leaks when a shader holds much
//! code under a branch, so the point shader colours branch-free and the finish is two passes
//! (`tiepoint-render`'s `software_memory` example; playing in a real window, 180 s: 286 →
//! 2075 MB before, 289 → 305 MB after). The short session now draws every round.

use std::path::Path;

use eframe::egui::{self, Pos2, Vec2};
use egui_kittest::Harness;
use egui_kittest::kittest::{By, Queryable};
use tiepoint_core::export::ExportFormat;
use tiepoint_tiles::{MapCamera, TileSource};

use super::super::commands::Command;
use super::{App, Settled, Start, harness, site_copy, wait};

/// This process's resident set, KiB (`VmRSS` of /proc/self/status); 0 where there is none.
fn rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmRSS:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        })
        .unwrap_or(0)
}

/// Bytes the allocator has handed out and not had back, KiB (glibc's `mallinfo2`: every
/// arena and the mmapped blocks); 0 where there is no such count. RSS above it is memory
/// the allocator keeps for reuse, and what drivers map themselves.
fn heap_kib() -> u64 {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallinfo2 only reads the allocator's counters.
        let m = unsafe { libc::mallinfo2() };
        ((m.uordblks + m.hblkhd) / 1024) as u64
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    0
}

/// One look at the memory and at what holds it.
#[derive(Clone, Debug)]
struct Sample {
    round: usize,
    rss_kib: u64,
    heap_kib: u64,
    /// Textures egui has allocated (the font atlas, the map's tiles, …).
    textures: usize,
    /// The map's tile textures and the tiles its loader tracks.
    map_textures: usize,
    map_texture_bytes: usize,
    tile_entries: usize,
    /// Entries in egui's widget memory.
    egui_data: usize,
    /// Undo steps and redo steps kept.
    undo: usize,
    redo: usize,
}

impl std::fmt::Display for Sample {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "MEM round {:>4} rss_mb {:>7.1} heap_mb {:>7.1} textures {:>4} map_textures {:>4} tile_entries {:>5} egui_data {:>5} undo {:>3} redo {:>3}",
            self.round,
            self.rss_kib as f64 / 1024.0,
            self.heap_kib as f64 / 1024.0,
            self.textures,
            self.map_textures,
            self.tile_entries,
            self.egui_data,
            self.undo,
            self.redo
        )
    }
}

fn sample(h: &Harness<'static, App>, round: usize) -> Sample {
    let app = h.state();
    let (map_textures, map_texture_bytes, tile_entries) = app.map_view.tile_counts();
    let (undo, redo) = app.session.history_depth();
    Sample {
        round,
        rss_kib: rss_kib(),
        heap_kib: heap_kib(),
        textures: h.ctx.tex_manager().read().num_allocated(),
        map_textures,
        map_texture_bytes,
        tile_entries,
        egui_data: h.ctx.memory(|m| m.data.len()),
        undo,
        redo,
    }
}

/// A basemap of thousands of tiles around the sample site (z 15–19, each a link to one of
/// the site's own tiles): panning it asks for far more tiles than the map keeps.
fn wide_basemap(dir: &Path, lat: f64, lon: f64) -> TileSource {
    let any_tile =
        std::fs::read_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/site/tiles/21"))
            .unwrap()
            .flatten()
            .find_map(|x| std::fs::read_dir(x.path()).ok()?.flatten().next())
            .unwrap()
            .path();
    let root = dir.join("wide");
    for z in 15u8..=19 {
        let half = 3i64 << (z - 15); // 6 × 6 tiles at z 15 … 96 × 96 at z 19
        let c = tiepoint_core::geodesy::TileId::containing(lat, lon, z);
        for dx in -half..half {
            let x = (i64::from(c.x) + dx) as u32;
            let col = root.join(z.to_string()).join(x.to_string());
            std::fs::create_dir_all(&col).unwrap();
            for dy in -half..half {
                let y = (i64::from(c.y) + dy) as u32;
                let link = col.join(format!("{y}.jpg"));
                #[cfg(unix)]
                std::os::unix::fs::symlink(&any_tile, &link).unwrap();
                #[cfg(not(unix))]
                std::fs::copy(&any_tile, &link).unwrap();
            }
        }
    }
    TileSource::Folder {
        name: "wide test basemap".into(),
        path: root,
        tms: false,
        min_zoom: 15,
        max_zoom: 19,
        attribution: String::new(),
    }
}

/// A drag with the primary button from `from` by `by`, in a few moves.
fn drag(h: &mut Harness<'static, App>, from: Pos2, by: Vec2) {
    h.hover_at(from);
    h.step();
    h.drag_at(from);
    h.step();
    for k in 1..=3 {
        h.hover_at(from + by * (k as f32 / 3.0));
        h.step();
    }
    h.drop_at(from + by);
    h.step();
}

fn push(h: &mut Harness<'static, App>, c: Command) {
    h.state_mut().commands.push(c);
}

/// Waits for the frame (or the sensor) asked for to be shown.
fn wait_frames(h: &mut Harness<'static, App>) {
    wait(h, "the frames asked for", |app| {
        app.loader.as_ref().is_none_or(|l| {
            l.frames > 0
                && !l.busy()
                && l.current
                    .as_ref()
                    .is_some_and(|c| c.request.first == app.frame.min(l.frames - 1))
        })
    });
}

/// The export dialog's format combo box, by the format it shows.
fn format_combo(h: &Harness<'static, App>) -> Option<&'static str> {
    ExportFormat::ALL.iter().map(|f| f.name()).find(|name| {
        h.query_all(By::new().role(egui::Role::ComboBox).value(name))
            .next()
            .is_some()
    })
}

/// The export dialog opened, each format chosen in its combo box (as a user clicks through
/// them, each previewed), closed. Returns how many formats were chosen.
fn export_dialog_round(h: &mut Harness<'static, App>) -> usize {
    push(h, Command::OpenExport);
    // A window's first frame only sizes it.
    h.run_steps_settled(4);
    let mut chosen = 0;
    for f in ExportFormat::ALL {
        let Some(current) = format_combo(h) else {
            break;
        };
        h.query_all(By::new().role(egui::Role::ComboBox).value(current))
            .next()
            .unwrap()
            .click();
        h.run_steps(2);
        if let Some(item) = h.query_all_by_label(f.name()).last() {
            item.click();
        }
        h.run_steps(2);
        chosen += usize::from(format_combo(h) == Some(f.name()));
    }
    push(h, Command::Cancel);
    h.run_steps_settled(2);
    chosen
}

/// What one round does; `round` picks the variations.
fn round(h: &mut Harness<'static, App>, round: usize, site: (f64, f64), render_every: usize) {
    // A frame further on (or back), as the slider or the arrow keys do.
    let frames = h.state().loader.as_ref().map_or(1, |l| l.frames.max(1));
    if doing("frames") {
        let next = if round % 7 == 6 {
            h.state().frame.saturating_sub(3)
        } else {
            (h.state().frame + 1) % frames
        };
        h.state_mut().frame = next;
        h.step();
        wait_frames(h);
    }

    // Orbit the 3-D view and zoom it in and out.
    let map = h.state().map_view.rect().expect("the map is drawn");
    let sign = if round.is_multiple_of(2) { 1.0 } else { -1.0 };
    if doing("orbit") {
        let cloud = Pos2::new(map.left() - 260.0, map.center().y);
        drag(h, cloud, Vec2::new(60.0, 15.0) * sign as f32);
        let zoom = if round % 4 < 2 { 0.8 } else { 1.25 };
        h.state_mut().view.camera.zoom(zoom, None);
    }

    // Pan the map and zoom across its levels; every tenth round somewhere else on the map.
    if doing("map") {
        drag(
            h,
            map.center(),
            Vec2::new(
                [300.0, -220.0, 140.0, -260.0][round % 4],
                [160.0, 90.0, -200.0, -60.0][round % 4],
            ),
        );
        let z = [17.0, 18.0, 19.0, 20.5, 22.0, 16.0, 15.0, 18.5][round % 8];
        let anchor = [
            h.state().map_view.camera.size[0] / 2.0,
            h.state().map_view.camera.size[1] / 2.0,
        ];
        let dz = z - h.state().map_view.camera.zoom;
        h.state_mut().map_view.camera.zoom_by(dz, anchor);
        if round % 10 == 9 {
            let k = (round / 10) as f64;
            let (lat, lon) = (
                site.0 + 0.004 * (k * 1.3).sin(),
                site.1 + 0.006 * (k * 0.7).cos(),
            );
            let size = h.state().map_view.camera.size;
            h.state_mut().map_view.camera = MapCamera::looking_at(lat, lon, 18.0, size);
        }
        h.step();
    }

    // Edit pairs: each toggled off and on again, a reference dragged on the map (SetPair
    // steps merging into one, there and back on alternate rounds), undone and redone.
    let n = h.state().pairs().len();
    if n > 0 && doing("edits") {
        for k in [0, 0, 1, 1] {
            push(h, Command::TogglePair((round + k) % n));
            h.step();
        }
        let sensor = h.state().session.active();
        let i = round % n;
        let mut p = h.state().pairs()[i].clone();
        for step in 0..3 {
            p.lon_deg += sign * 1e-7;
            push(
                h,
                Command::SetPair {
                    sensor,
                    index: i,
                    pair: Box::new(p.clone()),
                    what: format!("move {}", p.id),
                    merging: step > 0,
                },
            );
            h.step();
        }
        for c in [Command::Undo, Command::Undo, Command::Undo] {
            push(h, c);
            h.step();
        }
        for c in [Command::Redo, Command::Redo, Command::Redo] {
            push(h, c);
            h.step();
        }
    }
    h.settle();

    // Switch sensors now and then, and back.
    if round % 12 == 11 && doing("sensors") {
        let sensors = h.state().project().sensors.len();
        let active = h.state().session.active();
        push(h, Command::SetActive((active + 1) % sensors.max(1)));
        h.step_settled();
        wait_frames(h);
    }
    // Draw it: the paint callbacks upload the points, egui its textures.
    if round.is_multiple_of(render_every.max(1)) && doing("render") {
        h.render().expect("render");
    }
}

/// Whether the session does `part` of its rounds: `TIEPOINT_MEMORY_SKIP=frames,edits,…`
/// leaves parts out, to tell which one holds on to memory (frames, orbit, map, edits,
/// sensors, render, export, report).
fn doing(part: &str) -> bool {
    std::env::var("TIEPOINT_MEMORY_SKIP").map_or(true, |skip| !skip.split(',').any(|s| s == part))
}

/// Runs `rounds` rounds and samples every `every`; prints each sample. Every
/// `render_every`-th round is also drawn: the paint callbacks upload the points, and the
/// queue is submitted (until then texture uploads wait in it).
fn session(rounds: usize, every: usize, print: bool, render_every: usize) -> Vec<Sample> {
    let every = std::env::var("TIEPOINT_MEMORY_EVERY")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(every);
    let (dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return Vec::new();
    };
    wait_frames(&mut h);
    h.render().unwrap();
    let survey = h.state().project().survey.first().cloned().unwrap();
    let site = (survey.lat_deg, survey.lon_deg);
    let wide = wide_basemap(dir.path(), site.0, site.1);
    let site_tiles = h.state().project().basemap.clone().unwrap();
    let mut samples = vec![sample(&h, 0)];
    if print {
        println!("{}", samples[0]);
    }
    for r in 0..rounds {
        // Basemaps: the site's own tiles, then a wide one (thousands of tiles), then an
        // online one that cannot be reached from a test, then the site's again.
        let phase = 4 * r / rounds.max(1);
        let want = match phase {
            0 | 3 => site_tiles.clone(),
            1 => wide.clone(),
            _ => TileSource::openstreetmap(),
        };
        if h.state().map_view.source() != Some(&want) {
            // As the map's source menu does: the project's basemap from then on.
            let ctx = h.ctx.clone();
            h.state_mut().map_view.set_source(want.clone(), &ctx);
            h.state_mut().edit("basemap", |p| p.basemap = Some(want));
        }
        round(&mut h, r, site, render_every);
        if r % 25 == 24 && doing("export") {
            let chosen = export_dialog_round(&mut h);
            if print {
                println!("export dialog: {chosen} formats chosen");
            }
        }
        if r % 50 == 49 && doing("report") {
            push(&mut h, Command::WriteReport);
            h.step();
            wait(&mut h, "the report", |app| app.report.is_none());
        }
        if (r + 1) % every == 0 {
            let s = sample(&h, r + 1);
            if print {
                println!("{s}");
            }
            samples.push(s);
        }
    }
    if std::env::var_os("TIEPOINT_MEMORY_FORGET").is_some() {
        // For a heap profiler: what the window holds at the end shows as leaked.
        std::mem::forget(h);
    } else {
        drop(h);
    }
    drop(dir);
    samples
}

/// The budgets the caches keep to, checked on every sample.
fn assert_within_budgets(samples: &[Sample]) {
    for s in samples {
        assert!(
            s.map_textures <= super::super::map_view::MAX_TEXTURES,
            "map textures over their budget: {s}"
        );
        assert!(
            s.map_texture_bytes <= super::super::map_view::MAX_TILE_BYTES,
            "map texture bytes over their budget: {s}"
        );
        assert!(
            s.tile_entries <= tiepoint_tiles::loader::MAX_TRACKED_TILES,
            "tile states over their budget: {s}"
        );
        // The map's tiles, the font atlas, and a few of egui's own.
        assert!(
            s.textures <= super::super::map_view::MAX_TEXTURES + 16,
            "egui textures: {s}"
        );
        assert!(
            s.undo <= tiepoint_workflow::session::HISTORY_LIMIT,
            "undo steps: {s}"
        );
    }
}

/// Growth of `what` (KiB) from the second quarter's samples to the last ones, MiB.
fn late_growth_mib(samples: &[Sample], what: impl Fn(&Sample) -> u64) -> f64 {
    let q = samples.len() / 4;
    let mid = samples[q..2 * q].iter().map(&what).max().unwrap_or(0);
    let end = samples[samples.len() - q..]
        .iter()
        .map(&what)
        .max()
        .unwrap_or(0);
    (end as f64 - mid as f64) / 1024.0
}

/// RSS may grow this much between the second quarter of the short session (the wide
/// basemap's tiles at their fullest) and its end, MiB: once the caches are full, what is
/// left is the allocator's slack. Measured: −16 to 36 MiB; generous for a shared CI machine
/// (the growth this guards against was 150 MiB).
const LATE_GROWTH_BOUND_MIB: f64 = 96.0;

/// The same for the bytes allocated and not freed (glibc's count), MiB. Measured: under 8.
const LATE_HEAP_GROWTH_BOUND_MIB: f64 = 32.0;

/// Runs [`bounded_session_alone`] in a process of its own: RSS and the heap are the
/// process's, and the other window tests (run beside this one on their own threads, each
/// with its own adapter) would count in them.
#[test]
fn memory_stays_bounded_over_a_short_session() {
    let exe = std::env::current_exe().expect("the test binary");
    let out = std::process::Command::new(exe)
        .args([
            "gui::tests::memory::bounded_session_alone",
            "--exact",
            "--ignored",
            "--test-threads=1",
            "--nocapture",
        ])
        .output()
        .expect("the test binary runs again");
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{said}");
    assert!(out.status.success(), "the session alone failed:\n{said}");
    assert!(
        said.contains("1 passed") || said.contains("skipping"),
        "the session did not run:\n{said}"
    );
}

/// The short session with its bounds; alone in its process (see above).
#[test]
#[ignore = "run by memory_stays_bounded_over_a_short_session in a process of its own"]
fn bounded_session_alone() {
    let rounds = std::env::var("TIEPOINT_MEMORY_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64);
    // Drawn every round: drawing grows nothing since the shaders stopped tripping lavapipe's
    // leak (see the module's note; tiepoint-render's `driver_memory` test guards the shaders).
    let samples = session(rounds, 4, true, 1);
    if samples.is_empty() {
        return;
    }
    assert_within_budgets(&samples);
    let growth = late_growth_mib(&samples, |s| s.rss_kib);
    let heap = late_growth_mib(&samples, |s| s.heap_kib);
    println!("late RSS growth {growth:.1} MiB, heap {heap:.1} MiB");
    assert!(
        growth < LATE_GROWTH_BOUND_MIB,
        "RSS grew {growth:.1} MiB after the caches filled: {samples:#?}"
    );
    assert!(
        heap < LATE_HEAP_GROWTH_BOUND_MIB,
        "the heap grew {heap:.1} MiB after the caches filled: {samples:#?}"
    );
}

/// The full scripted session, its memory printed at the start, every 25 rounds and the end.
#[test]
#[ignore = "several minutes: run with --ignored --nocapture for the figures"]
fn a_twenty_minute_session_reports_its_memory() {
    let rounds = std::env::var("TIEPOINT_MEMORY_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(600);
    let started = std::time::Instant::now();
    let every = std::env::var("TIEPOINT_MEMORY_RENDER_EVERY")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let samples = session(rounds, 25, true, every);
    let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
        return;
    };
    println!(
        "MEMORY start_mb {:.1} end_mb {:.1} rounds {rounds} wall_s {:.0} late_growth_mb {:.1}",
        first.rss_kib as f64 / 1024.0,
        last.rss_kib as f64 / 1024.0,
        started.elapsed().as_secs_f64(),
        late_growth_mib(&samples, |s| s.rss_kib)
    );
    assert_within_budgets(&samples);
}
