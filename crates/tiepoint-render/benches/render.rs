//! The 3-D view's cost, measured in one run on one adapter:
//! - offscreen frame time at 1280×720 for our pipeline (2 px splats grown in the composite,
//!   1 px points, splats with eye-dome lighting, 4 px round splats, 8 px quads) against a
//!   bare point-list
//!   pipeline drawing the same buffer into the same target, and the ratio;
//! - packing and upload time; CPU pick time.
//!
//! `cargo bench -p tiepoint-render --bench render [-- --points N] [--any]`: N points
//! (default 1.2 M, the sample site's accumulated frames, repeated when N is larger); `--any`
//! takes the best adapter (a GPU when there is one) instead of the CPU one.

use std::ops::ControlFlow;
use std::path::Path;
use std::time::Instant;

use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{OpenOptions, PointCloud, open_path};
use tiepoint_pick::{Layer, PackedPoints};
use tiepoint_render::gpu::{COLOUR_FORMAT, DEPTH_FORMAT, GpuPoints, Targets, shader_module};
use tiepoint_render::offscreen::Offscreen;
use tiepoint_render::{AdapterChoice, Camera, ColourMode, GpuLines, PointStyle, Viewport, pick};

const SIZE: [u32; 2] = [1280, 720];

fn site_clouds() -> Vec<PointCloud> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sample_data/site");
    let mut clouds = Vec::new();
    for name in ["ne.pcap", "sw.pcap"] {
        let mut src = open_path(&dir.join(name), &OpenOptions::default(), &mut |_| {
            ControlFlow::Continue(())
        })
        .expect("the bundled sample site (tiepoint simulate --out sample_data/site)");
        for k in 0..src.frame_count() {
            clouds.push(src.frame(k, &DecodeOptions::default()).expect("decodes"));
        }
    }
    clouds
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

struct Baseline {
    pipeline: wgpu::RenderPipeline,
    bind_group: wgpu::BindGroup,
}

fn baseline(gpu: &Offscreen, camera: &Camera) -> Baseline {
    let device = &gpu.device;
    let module = shader_module(device, "baseline");
    let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: None,
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }],
    });
    let vp = tiepoint_render::camera::to_gpu(
        &camera.view_projection(&Viewport::new(SIZE[0] as f64, SIZE[1] as f64)),
    );
    let uniform = wgpu::util::DeviceExt::create_buffer_init(
        device,
        &wgpu::util::BufferInitDescriptor {
            label: None,
            contents: bytemuck::cast_slice(&vp),
            usage: wgpu::BufferUsages::UNIFORM,
        },
    );
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &layout,
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: uniform.as_entire_binding(),
        }],
    });
    let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: None,
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("bare points"),
        layout: Some(&pl),
        vertex: wgpu::VertexState {
            module: &module,
            entry_point: Some("vs_bare"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: 16,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &wgpu::vertex_attr_array![0 => Float32x3],
            })],
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::PointList,
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::GreaterEqual),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: &module,
            entry_point: Some("fs_bare"),
            compilation_options: Default::default(),
            targets: &[Some(COLOUR_FORMAT.into())],
        }),
        multiview_mask: None,
        cache: None,
    });
    Baseline {
        pipeline,
        bind_group,
    }
}

fn draw_baseline(gpu: &Offscreen, b: &Baseline, targets: &Targets, points: &GpuPoints) {
    let mut encoder = gpu
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor::default());
    {
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: None,
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: targets.colour_view(),
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: targets.depth_view(),
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(0.0),
                    store: wgpu::StoreOp::Store,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_pipeline(&b.pipeline);
        pass.set_bind_group(0, &b.bind_group, &[]);
        for (buffer, count) in points.buffers() {
            pass.set_vertex_buffer(0, buffer.slice(..));
            pass.draw(0..count, 0..1);
        }
    }
    gpu.queue.submit([encoder.finish()]);
    gpu.wait();
}

fn time(runs: usize, mut f: impl FnMut()) -> f64 {
    f();
    f();
    median(
        (0..runs)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let want: usize = args
        .iter()
        .position(|a| a == "--points")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_200_000);
    let choice = if args.iter().any(|a| a == "--any") {
        AdapterChoice::Any
    } else {
        AdapterChoice::Cpu
    };
    let gpu = Offscreen::new(choice).unwrap_or_else(|e| panic!("{e}"));
    println!(
        "adapter: {} ({:?}, {:?})",
        gpu.adapter.name, gpu.adapter.device_type, gpu.adapter.backend
    );

    let clouds = site_clouds();
    let layers: Vec<Layer<'_>> = clouds
        .iter()
        .enumerate()
        .map(|(k, c)| Layer {
            cloud: c,
            sensor_position: [0.0; 3],
            sensor: usize::from(k >= clouds.len() / 2),
            moving: None,
        })
        .collect();
    let t = Instant::now();
    let mut packed = PackedPoints::from_layers(&layers);
    let pack_s = t.elapsed().as_secs_f64();
    let per_point_pack = pack_s / packed.len() as f64;
    // Exactly `want` points: cut, or repeat shifted copies for bigger counts.
    let base = packed.points.clone();
    let mut copy = 0;
    while packed.points.len() < want {
        copy += 1;
        let dz = 0.05 * copy as f32;
        packed
            .points
            .extend(base.iter().map(|p| [p[0], p[1], p[2] + dz, p[3]]));
    }
    packed.points.truncate(want);
    let n = packed.len();
    println!("points: {n} (sample site frames, both sensors)");

    let t = Instant::now();
    let points = gpu.renderer.upload_points(&gpu.device, &packed);
    gpu.queue.submit([]);
    gpu.wait();
    let upload_s = t.elapsed().as_secs_f64();
    println!(
        "upload: {:.1} ms ({:.0} MB/s); packing from clouds {:.1} ms per 1.2 M points",
        upload_s * 1e3,
        n as f64 * 16.0 / upload_s / 1e6,
        per_point_pack * 1.2e6 * 1e3
    );

    let (lo, hi) = packed.bounds();
    let mut camera = Camera::default();
    camera.reset(lo.map(f64::from).into(), hi.map(f64::from).into());
    camera.distance_m *= 0.5;
    let targets = gpu.renderer.targets(&gpu.device, SIZE);
    let image = gpu.image_target(SIZE);
    let lines = GpuLines::default();
    let runs = if n > 4_000_000 { 5 } else { 11 };

    let v = Viewport::new(SIZE[0] as f64, SIZE[1] as f64);
    let t = Instant::now();
    packed.grid();
    println!(
        "picking grid: built in {:.1} ms (once per loaded frame set, on the loader thread)",
        t.elapsed().as_secs_f64() * 1e3
    );
    let picks: Vec<f64> = (0..20)
        .map(|k| {
            let (x, y) = (300.0 + 30.0 * k as f64, 200.0 + 15.0 * k as f64);
            let t = Instant::now();
            let _ = pick(&packed, &camera, &v, x, y, 5.0, &|_| true);
            t.elapsed().as_secs_f64()
        })
        .collect();
    println!(
        "pick (CPU, {} threads): median {:.2} ms",
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        median(picks) * 1e3
    );

    let bare = baseline(&gpu, &camera);
    let bare_s = time(runs, || draw_baseline(&gpu, &bare, &targets, &points));
    let styles = [
        (
            "splats 2 px, intensity",
            PointStyle {
                mode: ColourMode::Intensity,
                size: 2.0,
                ..PointStyle::default()
            },
        ),
        (
            "points 1 px, intensity",
            PointStyle {
                mode: ColourMode::Intensity,
                size: 1.0,
                ..PointStyle::default()
            },
        ),
        (
            "splats 2 px, height, EDL",
            PointStyle {
                mode: ColourMode::Height,
                size: 2.0,
                edl_strength: 1.0,
                ..PointStyle::default()
            },
        ),
        (
            "splats 4 px round, intensity",
            PointStyle {
                mode: ColourMode::Intensity,
                size: 4.0,
                round: true,
                ..PointStyle::default()
            },
        ),
        (
            "quads 8 px, intensity",
            PointStyle {
                mode: ColourMode::Intensity,
                size: 8.0,
                ..PointStyle::default()
            },
        ),
    ];
    println!(
        "frame 1280x720, bare point list (baseline): {:.2} ms ({:.1} fps)",
        bare_s * 1e3,
        1.0 / bare_s
    );
    for (name, style) in &styles {
        let s = time(runs, || {
            gpu.draw(&targets, &image, Some(&points), &lines, &camera, style)
        });
        println!(
            "frame 1280x720, {name} + composite: {:.2} ms ({:.1} fps) = {:.2}x baseline",
            s * 1e3,
            1.0 / s,
            s / bare_s
        );
    }
}
