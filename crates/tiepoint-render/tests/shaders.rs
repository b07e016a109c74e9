//! Every shader module parses and validates with naga (the compiler wgpu uses), and every
//! .wgsl file in shaders/ is part of a module, so none escapes this check.

use tiepoint_render::gpu::shader_sources;

#[test]
fn every_shader_validates() {
    for (name, source) in shader_sources() {
        let module = naga::front::wgsl::parse_str(&source)
            .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(&source)));
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::empty(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(&source)));
        assert!(
            !module.entry_points.is_empty(),
            "{name} has no entry points"
        );
    }
}

#[test]
fn every_shader_file_is_compiled() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let sources: Vec<String> = shader_sources().into_iter().map(|(_, s)| s).collect();
    let mut files = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "wgsl") {
            files += 1;
            let text = std::fs::read_to_string(&path).unwrap();
            assert!(
                sources.iter().any(|s| s.contains(&text)),
                "{} is not part of any shader module",
                path.display()
            );
        }
    }
    assert!(files >= 5);
}
