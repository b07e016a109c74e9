//! The crates' layering, read from `cargo metadata` so the rules of docs/architecture.md are
//! enforced, not prose: each crate depends only on the tiepoint crates below it, and no
//! library below the app knows a UI toolkit (render knows wgpu, never egui).

use std::collections::BTreeMap;
use std::process::Command;

/// Each crate's allowed tiepoint dependencies (normal and build; dev-dependencies may
/// reach further down for test data, never up).
const ALLOWED: &[(&str, &[&str])] = &[
    ("tiepoint-core", &[]),
    ("tiepoint-cloud", &[]),
    ("tiepoint-tiles", &["tiepoint-core"]),
    ("tiepoint-sim", &["tiepoint-core", "tiepoint-cloud"]),
    ("tiepoint-pick", &["tiepoint-core", "tiepoint-cloud"]),
    ("tiepoint-render", &["tiepoint-cloud", "tiepoint-pick"]),
    (
        "tiepoint-workflow",
        &["tiepoint-core", "tiepoint-cloud", "tiepoint-tiles"],
    ),
    (
        "tiepoint-python",
        &[
            "tiepoint-core",
            "tiepoint-cloud",
            "tiepoint-workflow",
            "tiepoint-pick",
        ],
    ),
    (
        "tiepoint",
        &[
            "tiepoint-core",
            "tiepoint-cloud",
            "tiepoint-sim",
            "tiepoint-pick",
            "tiepoint-render",
            "tiepoint-tiles",
            "tiepoint-workflow",
        ],
    ),
];

/// External crates a library must not name: the window's toolkits, and for all but render
/// and the app, the GPU.
const UI: &[&str] = &["egui", "eframe", "egui-wgpu", "egui_kittest", "winit"];
const GPU: &[&str] = &["wgpu"];

#[test]
fn every_crate_depends_only_on_the_layers_below_it() {
    let out = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let allowed: BTreeMap<&str, &[&str]> = ALLOWED.iter().copied().collect();
    let mut seen = Vec::new();
    for package in meta["packages"].as_array().unwrap() {
        let name = package["name"].as_str().unwrap();
        let Some(own) = allowed.get(name) else {
            panic!(
                "{name} is a workspace crate tests/layering.rs does not know: give it its layer there and in docs/architecture.md"
            );
        };
        seen.push(name);
        for dep in package["dependencies"].as_array().unwrap() {
            let dep_name = dep["name"].as_str().unwrap();
            let dev = dep["kind"].as_str() == Some("dev");
            if dep_name.starts_with("tiepoint") && !dev {
                assert!(
                    own.contains(&dep_name),
                    "{name} depends on {dep_name}, which is not below it (allowed: {own:?})"
                );
            }
            if dev && dep_name.starts_with("tiepoint") {
                // Test data may come from any crate that does not depend on this one.
                let back = allowed.get(dep_name).copied().unwrap_or(&[]);
                assert!(
                    !back.contains(&name),
                    "{name}'s tests use {dep_name}, which depends on {name}"
                );
            }
            if name != "tiepoint" && !dev {
                assert!(
                    !UI.contains(&dep_name),
                    "{name} depends on {dep_name}: only the app knows the window's toolkit"
                );
                if name != "tiepoint-render" {
                    assert!(
                        !GPU.contains(&dep_name),
                        "{name} depends on {dep_name}: only render and the app know the GPU"
                    );
                }
            }
        }
    }
    assert_eq!(
        seen.len(),
        ALLOWED.len(),
        "crates listed but gone: {seen:?}"
    );
}

/// A crate's modules (by path, `a/b` for `src/a/b.rs` or `src/a/b/mod.rs`) and the modules
/// each names through `crate::` or `super::` outside comments and its test module.
fn module_graph(src: &std::path::Path) -> BTreeMap<String, Vec<String>> {
    fn walk(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    let mut files = Vec::new();
    walk(src, &mut files);
    let name = |p: &std::path::Path| {
        let rel = p.strip_prefix(src).unwrap().with_extension("");
        let mut parts: Vec<String> = rel.iter().map(|s| s.to_string_lossy().into()).collect();
        if matches!(
            parts.last().map(String::as_str),
            Some("mod" | "lib" | "main")
        ) {
            parts.pop();
        }
        parts.join("/")
    };
    let modules: Vec<(String, String)> = files
        .iter()
        .map(|p| (name(p), std::fs::read_to_string(p).unwrap()))
        .collect();
    let known: std::collections::BTreeSet<&str> = modules.iter().map(|(m, _)| m.as_str()).collect();
    let mut graph = BTreeMap::new();
    for (m, text) in &modules {
        let code: String = text
            .split("#[cfg(test)]\nmod tests")
            .next()
            .unwrap()
            .lines()
            .map(|l| l.split("//").next().unwrap())
            .collect::<Vec<_>>()
            .join("\n");
        let mut refs = Vec::new();
        let parent: Vec<&str> = m.split('/').filter(|s| !s.is_empty()).collect();
        let parent = &parent[..parent.len().saturating_sub(1)];
        for (prefix, base) in [("crate::", Vec::new()), ("super::", parent.to_vec())] {
            for (at, _) in code.match_indices(prefix) {
                let path: Vec<&str> = code[at + prefix.len()..]
                    .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == ':'))
                    .next()
                    .unwrap()
                    .split("::")
                    .collect();
                // The longest prefix of the path that is a module.
                for k in (1..=path.len()).rev() {
                    let mut full = base.clone();
                    full.extend(&path[..k]);
                    let target = full.join("/");
                    if known.contains(target.as_str()) {
                        if &target != m && !refs.contains(&target) {
                            refs.push(target);
                        }
                        break;
                    }
                }
            }
        }
        graph.insert(m.clone(), refs);
    }
    graph
}

/// No two files of a crate need each other, directly or round a loop: each cycle found is
/// named (a parent's `mod.rs` and its children count only where one names the other's items).
#[test]
fn no_module_needs_a_module_that_needs_it() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut srcs = vec![root.join("src"), root.join("python/src")];
    for e in std::fs::read_dir(root.join("crates")).unwrap().flatten() {
        srcs.push(e.path().join("src"));
    }
    let mut cycles = Vec::new();
    for src in srcs.iter().filter(|s| s.is_dir()) {
        let graph = module_graph(src);
        // A cycle exists where a module reaches itself; name each once by its smallest member.
        for start in graph.keys() {
            let mut stack = vec![(start.clone(), vec![start.clone()])];
            let mut seen = std::collections::BTreeSet::new();
            while let Some((at, path)) = stack.pop() {
                for next in &graph[&at] {
                    if next == start && path.iter().all(|p| p >= start) {
                        cycles.push(format!("{}: {} → {start}", src.display(), path.join(" → ")));
                    } else if next > start && seen.insert(next.clone()) {
                        let mut longer = path.clone();
                        longer.push(next.clone());
                        stack.push((next.clone(), longer));
                    }
                }
            }
        }
    }
    assert!(cycles.is_empty(), "file cycles:\n{}", cycles.join("\n"));
}
