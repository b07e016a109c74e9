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
/// each names through `crate::` or `super::` outside comments and its test module. A name a
/// `mod.rs` re-exports (`pub use child::{A, B}`) counts as the child that defines it; a
/// module and its own ancestors (a child using its parent's items, a `mod.rs` its children's)
/// are not counted: that is how a Rust module is built.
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
    let ident = |c: char| c.is_ascii_alphanumeric() || c == '_';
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
    // Code only: comments and the test module cut.
    let modules: Vec<(String, String)> = files
        .iter()
        .map(|p| {
            let text = std::fs::read_to_string(p).unwrap();
            let code = text
                .split("#[cfg(test)]\nmod tests")
                .next()
                .unwrap()
                .lines()
                .map(|l| l.split("//").next().unwrap())
                .collect::<Vec<_>>()
                .join("\n");
            (name(p), code)
        })
        .collect();
    let known: std::collections::BTreeSet<&str> = modules.iter().map(|(m, _)| m.as_str()).collect();
    let join = |parent: &str, child: &str| {
        if parent.is_empty() {
            child.to_string()
        } else {
            format!("{parent}/{child}")
        }
    };
    // (module, name) → the child module a `pub use child::…` takes the name from.
    let mut reexports: BTreeMap<(String, String), String> = BTreeMap::new();
    for (m, code) in &modules {
        for (at, _) in code.match_indices("pub use ") {
            let rest = &code[at + 8..];
            let child: String = rest.chars().take_while(|&c| ident(c)).collect();
            let full = join(m, &child);
            if !known.contains(full.as_str()) {
                continue;
            }
            let after = &rest[child.len()..];
            let Some(after) = after.strip_prefix("::") else {
                continue;
            };
            let names: Vec<String> = if let Some(group) = after.strip_prefix('{') {
                group
                    .split('}')
                    .next()
                    .unwrap()
                    .split(',')
                    .map(|n| n.trim().chars().take_while(|&c| ident(c)).collect())
                    .collect()
            } else {
                vec![after.chars().take_while(|&c| ident(c)).collect()]
            };
            for n in names.into_iter().filter(|n: &String| !n.is_empty()) {
                reexports.insert((m.clone(), n), full.clone());
            }
        }
    }
    let related = |a: &str, b: &str| {
        a.is_empty()
            || b.is_empty()
            || a.starts_with(&format!("{b}/"))
            || b.starts_with(&format!("{a}/"))
    };
    let mut graph = BTreeMap::new();
    for (m, code) in &modules {
        let mut refs: Vec<String> = Vec::new();
        let parent = m.rsplit_once('/').map_or("", |(p, _)| p).to_string();
        for (prefix, base) in [("crate::", String::new()), ("super::", parent)] {
            for (at, _) in code.match_indices(prefix) {
                if at > 0 && code[..at].ends_with(|c: char| ident(c) || c == '$') {
                    continue; // `tiepoint_crate::`, `$crate::`
                }
                let rest = &code[at + prefix.len()..];
                let path: String = rest.chars().take_while(|&c| ident(c) || c == ':').collect();
                let mut segments: Vec<&str> = path.split("::").filter(|s| !s.is_empty()).collect();
                // A group `…::{A, B}`: each of its names is a last segment of its own.
                let group: Vec<String> = match rest[path.len()..].strip_prefix('{') {
                    Some(g) => g
                        .split('}')
                        .next()
                        .unwrap()
                        .split(',')
                        .map(|n| n.trim().chars().take_while(|&c| ident(c)).collect())
                        .collect(),
                    None => vec![segments.pop().unwrap_or_default().to_string()],
                };
                for last in &group {
                    let mut module = base.clone();
                    let mut parts: Vec<&str> = segments.clone();
                    parts.push(last);
                    // Walk down the modules the path names, then through a re-export.
                    for part in parts {
                        let next = join(&module, part);
                        if known.contains(next.as_str()) {
                            module = next;
                        } else if let Some(child) =
                            reexports.get(&(module.clone(), part.to_string()))
                        {
                            module = child.clone();
                            break;
                        } else {
                            break;
                        }
                    }
                    if !related(&module, m) && &module != m && !refs.contains(&module) {
                        refs.push(module);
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
