//! Adapters that cannot run the 3-D view: building the renderer says why in a sentence
//! instead of aborting the program on a validation error. Mesa's OpenGL driver (llvmpipe)
//! is one: OpenGL offers no storage buffers to vertex shaders, which the points are read
//! from.

use tiepoint_render::{Renderer, RendererUnsupported};

#[test]
fn an_opengl_adapter_without_vertex_storage_is_refused_with_a_sentence() {
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::GL));
    let Some(adapter) = adapters.into_iter().next() else {
        // CI installs Mesa's EGL driver (libegl-mesa0): there the test must not skip.
        assert!(
            std::env::var("CI").is_err(),
            "no OpenGL adapter on CI: is libegl-mesa0 installed?"
        );
        eprintln!("no OpenGL adapter here; nothing to check");
        return;
    };
    let (device, _queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("tiepoint adapter test"),
        required_limits:
            wgpu::Limits::downlevel_webgl2_defaults().using_resolution(adapter.limits()),
        ..Default::default()
    }))
    .expect("a GL device");
    let vertex_storage = device.limits().max_storage_buffers_per_shader_stage >= 2
        && adapter
            .get_downlevel_capabilities()
            .flags
            .contains(wgpu::DownlevelFlags::VERTEX_STORAGE);
    match Renderer::new(&adapter, &device, wgpu::TextureFormat::Rgba8Unorm) {
        Ok(_) => assert!(vertex_storage, "built without vertex storage buffers"),
        Err(RendererUnsupported {
            adapter: name,
            cause,
        }) => {
            assert!(!vertex_storage || !cause.is_empty());
            let e = RendererUnsupported {
                adapter: name.clone(),
                cause: cause.clone(),
            }
            .to_string();
            assert!(
                e.starts_with("The 3-D view cannot draw on this graphics adapter, "),
                "{e}"
            );
            assert!(
                e.contains(&name) && e.contains("Gl") && e.contains("mesa-vulkan-drivers"),
                "{e}"
            );
            assert!(!cause.contains('\n') && !cause.is_empty(), "{cause:?}");
        }
    }
}
