//! The wgpu side: pipelines, the point and line buffers, the per-view targets. A view renders
//! into its own colour + Depth32Float target and finishes it there (splats grown, eye-dome
//! lighting: `render`, when the view changes); one full-screen triangle then copies it onto
//! the destination (`composite`, on every repaint) — egui's own pass has no depth buffer.

use wgpu::util::DeviceExt;

use crate::camera::{Camera, Projection, Viewport, to_gpu};
use crate::colour::ColourMode;
use tiepoint_pick::points::PackedPoints;

/// Colour target of a view. Colours are in display (gamma) space end to end, like egui's.
pub const COLOUR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
/// The grown (splatted) depth that eye-dome lighting reads: a colour target, since a depth
/// target cannot be written by a full-screen pass's colour output. R32Float where the adapter
/// can render to it, else R16Float (OpenGL ES drivers such as llvmpipe's GL without
/// `EXT_color_buffer_float`: there R32Float is no render target, and the window used to
/// abort on the first frame).
fn grown_depth_format(adapter: &wgpu::Adapter) -> wgpu::TextureFormat {
    let renderable = |f: wgpu::TextureFormat| {
        adapter
            .get_texture_format_features(f)
            .allowed_usages
            .contains(wgpu::TextureUsages::RENDER_ATTACHMENT)
    };
    [wgpu::TextureFormat::R32Float, wgpu::TextureFormat::R16Float]
        .into_iter()
        .find(|&f| renderable(f))
        // Neither: the pipelines fail inside Renderer::new's error scope and say why.
        .unwrap_or(wgpu::TextureFormat::R32Float)
}
/// Depth target of a view (reverse Z: cleared to 0, greater is nearer).
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Points per storage buffer (64 MiB): under every adapter's default binding limit.
pub const POINTS_PER_CHUNK: usize = 4 << 20;

/// Every shader module, as compiled: (name, WGSL). The naga test validates each.
pub fn shader_sources() -> [(&'static str, String); 6] {
    let common = include_str!("../shaders/common.wgsl");
    [
        (
            "points",
            format!("{common}\n{}", include_str!("../shaders/points.wgsl")),
        ),
        (
            "lines",
            format!("{common}\n{}", include_str!("../shaders/lines.wgsl")),
        ),
        (
            "composite",
            include_str!("../shaders/composite.wgsl").to_string(),
        ),
        ("edl", include_str!("../shaders/edl.wgsl").to_string()),
        ("blit", include_str!("../shaders/blit.wgsl").to_string()),
        (
            "baseline",
            include_str!("../shaders/baseline.wgsl").to_string(),
        ),
    ]
}

/// How points look. Sizes are in logical pixels (scaled by the display's pixels per point).
#[derive(Clone, Debug, PartialEq)]
pub struct PointStyle {
    /// What colours the points.
    pub mode: ColourMode,
    /// Pixels, or metres when `size_in_metres` (then shrinking with distance).
    pub size: f32,
    /// `size` is in metres (points shrink with distance) rather than pixels.
    pub size_in_metres: bool,
    /// Smallest point size, pixels.
    pub min_px: f32,
    /// Largest point size, pixels.
    pub max_px: f32,
    /// Round points instead of squares.
    pub round: bool,
    /// Ramp limits (intensity, height in m, distance in m).
    pub range: (f32, f32),
    /// The colour of [`ColourMode::Solid`], RGB 0–1.
    pub solid: [f32; 3],
    /// Hide points flagged as moving.
    pub hide_moving: bool,
    /// Bit k set: sensor k hidden.
    pub hidden_sensors: u32,
    /// Sensor whose origin the distance ramp measures from (render-origin coordinates).
    pub sensor_position: [f32; 3],
    /// Eye-dome lighting strength; 0 turns it off.
    pub edl_strength: f32,
    /// Eye-dome lighting radius, pixels.
    pub edl_radius_px: f32,
    /// Clear colour, RGB 0–1 (display space).
    pub background: [f32; 3],
}

impl Default for PointStyle {
    fn default() -> Self {
        Self {
            mode: ColourMode::Intensity,
            size: 2.0,
            size_in_metres: false,
            min_px: 1.0,
            max_px: 32.0,
            round: false,
            range: (0.0, 100.0),
            solid: [0.9, 0.9, 0.9],
            hide_moving: false,
            hidden_sensors: 0,
            sensor_position: [0.0; 3],
            edl_strength: 0.0,
            edl_radius_px: 1.0,
            background: [0.07, 0.08, 0.09],
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct FrameUniform {
    view_proj: [[f32; 4]; 4],
    viewport: [f32; 4],
    sensor: [f32; 4],
    point: [f32; 4],
    mode: [u32; 4],
    range: [f32; 4],
    solid: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct CompositeUniform {
    params: [f32; 4],
    background: [f32; 4],
    dilate: [f32; 4],
}

/// Points up to this size in pixels are drawn as 1 px points and grown in the composite;
/// larger ones (and sizes in metres) as two triangles each.
pub const MAX_SPLAT_PX: f32 = 5.0;

/// One vertex of a line segment (pairs make segments), about the render origin.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct LineVertex {
    /// Position about the render origin, m.
    pub position: [f32; 3],
    /// RGBA8 colour.
    pub colour: [u8; 4],
}

/// Room a point buffer is made with beyond the points it is made for, in 1/4 (5/4: a
/// quarter more), so frames of a capture — a few percent apart in size — are all written
/// into the same buffers.
const HEADROOM_QUARTERS: usize = 5;

/// A buffer at least this many times larger than what it holds is made again at the right
/// size (after a large cloud, its memory goes back).
const SHRINK_BELOW: usize = 4;

/// Points on the GPU: one storage buffer (and bind group) per chunk. A view keeps one and
/// writes each new frame into it ([`Renderer::update_points`]): the buffers are made again
/// only when a frame does not fit, so stepping through frames does not make (and leave the
/// driver to free) a buffer per frame. GPU memory for a view's points is bounded by
/// `HEADROOM_QUARTERS`/4 of the largest frame shown (at most [`POINTS_PER_CHUNK`] per
/// chunk).
pub struct GpuPoints {
    chunks: Vec<Chunk>,
    len: usize,
}

struct Chunk {
    bind_group: wgpu::BindGroup,
    points: wgpu::Buffer,
    rgb: Option<wgpu::Buffer>,
    count: u32,
    /// Points the buffers have room for.
    capacity: usize,
}

impl GpuPoints {
    /// Points uploaded.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no points were uploaded.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The point buffers, also usable as vertex buffers (x, y, z at offset 0, stride 16).
    pub fn buffers(&self) -> impl Iterator<Item = (&wgpu::Buffer, u32)> {
        self.chunks.iter().map(|c| (&c.points, c.count))
    }

    /// Bytes of GPU memory the buffers hold (room included).
    pub fn allocated_bytes(&self) -> u64 {
        self.chunks
            .iter()
            .map(|c| c.points.size() + c.rgb.as_ref().map_or(0, wgpu::Buffer::size))
            .sum()
    }
}

/// Line segments on the GPU (two vertices each).
#[derive(Default)]
pub struct GpuLines {
    buffer: Option<wgpu::Buffer>,
    count: u32,
}

/// A view's own render targets and uniforms, sized to the view in physical pixels.
pub struct Targets {
    /// Size of the targets, physical pixels.
    pub size: [u32; 2],
    colour_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    frame_buffer: wgpu::Buffer,
    frame_bind_group: wgpu::BindGroup,
    composite_buffer: wgpu::Buffer,
    composite_bind_group: wgpu::BindGroup,
    /// Points grown to their splat size (colour, and the depth EDL reads), from
    /// `composite.wgsl`'s first pass.
    grown_colour_view: wgpu::TextureView,
    grown_depth_view: wgpu::TextureView,
    edl_bind_group: wgpu::BindGroup,
    /// The view's finished image (splats grown, eye-dome lighting applied), in the
    /// destination's format: made when the view changes, copied out on every repaint (an
    /// 8-bit value, sRGB or not, reads back as itself, so the copy writes what the finish
    /// wrote). A repaint for a hover or a spinner need not grow and shade the image again.
    finished_view: wgpu::TextureView,
    blit_buffer: wgpu::Buffer,
    blit_bind_group: wgpu::BindGroup,
}

impl Targets {
    /// The colour target (before compositing).
    pub fn colour_view(&self) -> &wgpu::TextureView {
        &self.colour_view
    }

    /// The depth target.
    pub fn depth_view(&self) -> &wgpu::TextureView {
        &self.depth_view
    }
}

/// Pipelines and layouts for one device and one destination format.
pub struct Renderer {
    frame_layout: wgpu::BindGroupLayout,
    points_layout: wgpu::BindGroupLayout,
    composite_layout: wgpu::BindGroupLayout,
    edl_layout: wgpu::BindGroupLayout,
    blit_layout: wgpu::BindGroupLayout,
    quads: wgpu::RenderPipeline,
    dots: wgpu::RenderPipeline,
    lines: wgpu::RenderPipeline,
    /// Small points grown to their splat size (colour and depth), for eye-dome lighting.
    splat: wgpu::RenderPipeline,
    /// The same, straight into the finished image when there is no eye-dome lighting.
    splat_finished: wgpu::RenderPipeline,
    /// Eye-dome lighting of the grown image into the finished image.
    finish: wgpu::RenderPipeline,
    /// The finished image onto the destination.
    blit: wgpu::RenderPipeline,
    /// Bound where a cloud has no colours.
    no_rgb: wgpu::Buffer,
    /// What `composite` draws into, and the format of the finished image.
    output_format: wgpu::TextureFormat,
    /// See [`grown_depth_format`].
    grown_depth_format: wgpu::TextureFormat,
}

fn uniform_entry(binding: u32, visibility: wgpu::ShaderStages) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

fn texture_entry(binding: u32, sample_type: wgpu::TextureSampleType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Texture {
            sample_type,
            view_dimension: wgpu::TextureViewDimension::D2,
            multisampled: false,
        },
        count: None,
    }
}

fn storage_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::VERTEX,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only: true },
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// The colours of chunk `k` of `points` (`len` points), if it has colours.
fn rgb_part(points: &PackedPoints, k: usize, len: usize) -> Option<&[u32]> {
    let from = k * POINTS_PER_CHUNK;
    points.rgb.as_ref().map(|rgb| &rgb[from..from + len])
}

/// Reverse Z: nearer is greater; cleared to 0.
fn depth_state(write: bool) -> Option<wgpu::DepthStencilState> {
    Some(wgpu::DepthStencilState {
        format: DEPTH_FORMAT,
        depth_write_enabled: Some(write),
        depth_compare: Some(wgpu::CompareFunction::GreaterEqual),
        stencil: wgpu::StencilState::default(),
        bias: wgpu::DepthBiasState::default(),
    })
}

/// The compiled module of one of [`shader_sources`] by name (panics for an unknown name).
pub fn shader_module(device: &wgpu::Device, name: &str) -> wgpu::ShaderModule {
    let source = shader_sources()
        .into_iter()
        .find(|(n, _)| *n == name)
        .map(|(_, s)| s)
        .unwrap_or_default();
    device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(name),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    })
}

/// The graphics adapter cannot run the 3-D view's pipelines.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "The 3-D view cannot draw on this graphics adapter, {adapter}: {cause}. Everything else works; to see the cloud, install a Vulkan driver (Debian and Ubuntu: mesa-vulkan-drivers) or the GPU maker's current driver."
)]
pub struct RendererUnsupported {
    /// The adapter's name and backend.
    pub adapter: String,
    /// wgpu's reason.
    pub cause: String,
}

impl Renderer {
    /// `output_format` is what `composite` draws into (egui's target, or an image); the
    /// adapter says which formats the device can render to. An adapter that cannot run the
    /// view's pipelines (OpenGL drivers without storage buffers in vertex shaders, which the
    /// points are read from) is an error that says so, not a validation abort.
    pub fn new(
        adapter: &wgpu::Adapter,
        device: &wgpu::Device,
        output_format: wgpu::TextureFormat,
    ) -> Result<Self, RendererUnsupported> {
        // Validation (a missing limit or format), internal (a shader the backend cannot
        // translate or link) and out-of-memory errors: any of them would abort otherwise.
        let scopes = [
            wgpu::ErrorFilter::Validation,
            wgpu::ErrorFilter::Internal,
            wgpu::ErrorFilter::OutOfMemory,
        ]
        .map(|f| device.push_error_scope(f));
        let renderer = Self::build(adapter, device, output_format);
        // All popped, innermost first (scopes must be popped in that order); each holds only
        // its kind of error, and the first found is reported.
        let errors: Vec<Option<wgpu::Error>> = scopes
            .into_iter()
            .rev()
            .map(|scope| pollster::block_on(scope.pop()))
            .collect();
        let error = errors.into_iter().flatten().next();
        match error {
            None => Ok(renderer),
            Some(e) => {
                let info = adapter.get_info();
                let text = e.to_string();
                // wgpu's message ends with the cause (the lines before it name the call),
                // whose first sentence says what is missing; the rest is advice to
                // programmers.
                let last = text.lines().map(str::trim).rfind(|l| !l.is_empty());
                let cause = last
                    .unwrap_or("")
                    .split(". ")
                    .next()
                    .unwrap_or("")
                    .trim_end_matches('.')
                    .to_string();
                Err(RendererUnsupported {
                    adapter: format!("{} ({:?})", info.name, info.backend),
                    cause,
                })
            }
        }
    }

    fn build(
        adapter: &wgpu::Adapter,
        device: &wgpu::Device,
        output_format: wgpu::TextureFormat,
    ) -> Self {
        let grown_depth_format = grown_depth_format(adapter);
        let frame_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("tiepoint frame"),
            entries: &[uniform_entry(
                0,
                wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT,
            )],
        });
        let points_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("tiepoint points"),
            entries: &[storage_entry(0), storage_entry(1)],
        });
        let float_texture = wgpu::TextureSampleType::Float { filterable: false };
        let composite_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("tiepoint composite"),
            entries: &[
                texture_entry(0, float_texture),
                // Depth read as unfilterable float: see composite.wgsl.
                texture_entry(1, float_texture),
                uniform_entry(2, wgpu::ShaderStages::FRAGMENT),
            ],
        });
        let edl_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("tiepoint edl"),
            entries: &[
                texture_entry(0, float_texture),
                texture_entry(1, float_texture),
                uniform_entry(2, wgpu::ShaderStages::FRAGMENT),
            ],
        });
        let blit_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("tiepoint blit"),
            entries: &[
                texture_entry(0, float_texture),
                uniform_entry(1, wgpu::ShaderStages::FRAGMENT),
            ],
        });
        let points_module = shader_module(device, "points");
        let lines_module = shader_module(device, "lines");
        let composite_module = shader_module(device, "composite");
        let points_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("tiepoint points"),
            bind_group_layouts: &[Some(&frame_layout), Some(&points_layout)],
            immediate_size: 0,
        });
        let lines_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("tiepoint lines"),
            bind_group_layouts: &[Some(&frame_layout)],
            immediate_size: 0,
        });
        let composite_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("tiepoint composite"),
            bind_group_layouts: &[Some(&composite_layout)],
            immediate_size: 0,
        });
        let edl_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("tiepoint edl"),
            bind_group_layouts: &[Some(&edl_layout)],
            immediate_size: 0,
        });
        let colour_target = [Some(wgpu::ColorTargetState {
            format: COLOUR_FORMAT,
            blend: None,
            write_mask: wgpu::ColorWrites::ALL,
        })];
        let point_pipeline = |entry: &str, topology| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(entry),
                layout: Some(&points_pl),
                vertex: wgpu::VertexState {
                    module: &points_module,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    buffers: &[],
                },
                primitive: wgpu::PrimitiveState {
                    topology,
                    ..Default::default()
                },
                depth_stencil: depth_state(true),
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &points_module,
                    entry_point: Some("fs_main"),
                    compilation_options: Default::default(),
                    targets: &colour_target,
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let quads = point_pipeline("vs_quad", wgpu::PrimitiveTopology::TriangleList);
        let dots = point_pipeline("vs_point", wgpu::PrimitiveTopology::PointList);
        let lines = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("tiepoint lines"),
            layout: Some(&lines_pl),
            vertex: wgpu::VertexState {
                module: &lines_module,
                entry_point: Some("vs_line"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<LineVertex>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Unorm8x4],
                })],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::LineList,
                ..Default::default()
            },
            depth_stencil: depth_state(false),
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &lines_module,
                entry_point: Some("fs_line"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: COLOUR_FORMAT,
                    blend: Some(wgpu::BlendState::ALPHA_BLENDING),
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        let target = |format| {
            Some(wgpu::ColorTargetState {
                format,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })
        };
        let fullscreen = |label: &str,
                          layout: &wgpu::PipelineLayout,
                          module: &wgpu::ShaderModule,
                          fragment: &str,
                          targets: &[Option<wgpu::ColorTargetState>]| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(layout),
                vertex: wgpu::VertexState {
                    module,
                    entry_point: Some("vs_fullscreen"),
                    compilation_options: Default::default(),
                    buffers: &[],
                },
                primitive: wgpu::PrimitiveState::default(),
                depth_stencil: None,
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module,
                    entry_point: Some(fragment),
                    compilation_options: Default::default(),
                    targets,
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let splat = fullscreen(
            "tiepoint splat",
            &composite_pl,
            &composite_module,
            "fs_splat",
            &[target(COLOUR_FORMAT), target(grown_depth_format)],
        );
        let splat_finished = fullscreen(
            "tiepoint splat (finished)",
            &composite_pl,
            &composite_module,
            "fs_splat",
            &[target(output_format), target(grown_depth_format)],
        );
        let finish = fullscreen(
            "tiepoint finish",
            &edl_pl,
            &shader_module(device, "edl"),
            "fs_edl",
            &[target(output_format)],
        );
        let blit_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("tiepoint blit"),
            bind_group_layouts: &[Some(&blit_layout)],
            immediate_size: 0,
        });
        let blit = fullscreen(
            "tiepoint blit",
            &blit_pl,
            &shader_module(device, "blit"),
            "fs_blit",
            &[target(output_format)],
        );
        let no_rgb = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("tiepoint no rgb"),
            contents: &[255; 4],
            usage: wgpu::BufferUsages::STORAGE,
        });
        Self {
            frame_layout,
            points_layout,
            composite_layout,
            edl_layout,
            blit_layout,
            quads,
            dots,
            lines,
            splat,
            splat_finished,
            finish,
            blit,
            no_rgb,
            output_format,
            grown_depth_format,
        }
    }

    /// Uploads points into new buffers of just their size.
    pub fn upload_points(&self, device: &wgpu::Device, points: &PackedPoints) -> GpuPoints {
        let chunks = points
            .points
            .chunks(POINTS_PER_CHUNK)
            .enumerate()
            .map(|(k, part)| {
                let rgb = rgb_part(points, k, part.len());
                self.new_chunk(device, part, rgb, part.len(), true)
            })
            .collect();
        GpuPoints {
            chunks,
            len: points.len(),
        }
    }

    /// Shows `points` in `gpu`: written into its buffers where they have room, new buffers
    /// (with `HEADROOM_QUARTERS` room) only where they do not, or are far too large. Once
    /// per loaded frame (not per UI frame).
    pub fn update_points(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        gpu: &mut Option<GpuPoints>,
        points: &PackedPoints,
    ) {
        let Some(gpu) = gpu else {
            let mut fresh = GpuPoints {
                chunks: Vec::new(),
                len: 0,
            };
            self.refill(device, queue, &mut fresh, points);
            *gpu = Some(fresh);
            return;
        };
        self.refill(device, queue, gpu, points);
    }

    fn refill(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        gpu: &mut GpuPoints,
        points: &PackedPoints,
    ) {
        let parts: Vec<&[[f32; 4]]> = points.points.chunks(POINTS_PER_CHUNK).collect();
        gpu.chunks.truncate(parts.len());
        for (k, part) in parts.iter().enumerate() {
            let rgb = rgb_part(points, k, part.len());
            let fits = gpu.chunks.get(k).is_some_and(|c| {
                c.capacity >= part.len()
                    && c.capacity <= part.len().max(1) * SHRINK_BELOW
                    && c.rgb.is_some() == rgb.is_some()
            });
            if fits {
                let c = &mut gpu.chunks[k];
                queue.write_buffer(&c.points, 0, bytemuck::cast_slice(part));
                if let (Some(buffer), Some(rgb)) = (&c.rgb, rgb) {
                    queue.write_buffer(buffer, 0, bytemuck::cast_slice(rgb));
                }
                c.count = part.len() as u32;
            } else {
                let room = (part.len() * HEADROOM_QUARTERS / 4).clamp(part.len(), POINTS_PER_CHUNK);
                let chunk = self.new_chunk(device, part, rgb, room, false);
                queue.write_buffer(&chunk.points, 0, bytemuck::cast_slice(part));
                if let (Some(buffer), Some(rgb)) = (&chunk.rgb, rgb) {
                    queue.write_buffer(buffer, 0, bytemuck::cast_slice(rgb));
                }
                if k < gpu.chunks.len() {
                    gpu.chunks[k] = chunk;
                } else {
                    gpu.chunks.push(chunk);
                }
            }
        }
        gpu.len = points.len();
    }

    /// A chunk with room for `capacity` points; `part` (and `rgb`) written at creation when
    /// `init`, else left for the caller to write.
    fn new_chunk(
        &self,
        device: &wgpu::Device,
        part: &[[f32; 4]],
        rgb: Option<&[u32]>,
        capacity: usize,
        init: bool,
    ) -> Chunk {
        let capacity = capacity.max(part.len()).max(1);
        let buffer = |label, bytes: &[u8], size: usize, usage| {
            if init {
                device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents: bytes,
                    usage,
                })
            } else {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size: size as u64,
                    usage: usage | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                })
            }
        };
        let points = buffer(
            "tiepoint points",
            bytemuck::cast_slice(part),
            capacity * std::mem::size_of::<[f32; 4]>(),
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::VERTEX,
        );
        let rgb = rgb.map(|rgb| {
            buffer(
                "tiepoint rgb",
                bytemuck::cast_slice(rgb),
                capacity * std::mem::size_of::<u32>(),
                wgpu::BufferUsages::STORAGE,
            )
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("tiepoint points"),
            layout: &self.points_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: points.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: rgb.as_ref().unwrap_or(&self.no_rgb).as_entire_binding(),
                },
            ],
        });
        Chunk {
            bind_group,
            points,
            rgb,
            count: part.len() as u32,
            capacity,
        }
    }

    /// Uploads line vertices (two per segment).
    pub fn upload_lines(&self, device: &wgpu::Device, lines: &[LineVertex]) -> GpuLines {
        if lines.is_empty() {
            return GpuLines::default();
        }
        GpuLines {
            buffer: Some(
                device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("tiepoint lines"),
                    contents: bytemuck::cast_slice(lines),
                    usage: wgpu::BufferUsages::VERTEX,
                }),
            ),
            count: lines.len() as u32,
        }
    }

    /// Targets for a view of `size` physical pixels; reuse them while the size holds.
    pub fn targets(&self, device: &wgpu::Device, size: [u32; 2]) -> Targets {
        let size = [size[0].max(1), size[1].max(1)];
        let texture = |format, label| {
            device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d {
                        width: size[0],
                        height: size[1],
                        depth_or_array_layers: 1,
                    },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage: wgpu::TextureUsages::RENDER_ATTACHMENT
                        | wgpu::TextureUsages::TEXTURE_BINDING,
                    view_formats: &[],
                })
                .create_view(&wgpu::TextureViewDescriptor::default())
        };
        let colour_view = texture(COLOUR_FORMAT, "tiepoint colour");
        let depth_view = texture(DEPTH_FORMAT, "tiepoint depth");
        let frame_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("tiepoint frame"),
            size: std::mem::size_of::<FrameUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let frame_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("tiepoint frame"),
            layout: &self.frame_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: frame_buffer.as_entire_binding(),
            }],
        });
        let composite_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("tiepoint composite"),
            size: std::mem::size_of::<CompositeUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let composite_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("tiepoint composite"),
            layout: &self.composite_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(&colour_view),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&depth_view),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: composite_buffer.as_entire_binding(),
                },
            ],
        });
        let grown_colour_view = texture(COLOUR_FORMAT, "tiepoint grown colour");
        let grown_depth_view = texture(self.grown_depth_format, "tiepoint grown depth");
        let edl_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("tiepoint edl"),
            layout: &self.edl_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(&grown_colour_view),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&grown_depth_view),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: composite_buffer.as_entire_binding(),
                },
            ],
        });
        let finished_view = texture(self.output_format, "tiepoint finished");
        let blit_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("tiepoint blit"),
            size: 16,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let blit_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("tiepoint blit"),
            layout: &self.blit_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(&finished_view),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: blit_buffer.as_entire_binding(),
                },
            ],
        });
        Targets {
            size,
            colour_view,
            depth_view,
            frame_buffer,
            frame_bind_group,
            composite_buffer,
            composite_bind_group,
            grown_colour_view,
            grown_depth_view,
            edl_bind_group,
            finished_view,
            blit_buffer,
            blit_bind_group,
        }
    }

    /// Renders points and lines into the view's targets. `pixels_per_point` scales the
    /// style's logical-pixel sizes to the target's physical pixels; `origin_px` is where the
    /// view's top-left corner will be in the destination of `composite`, physical pixels.
    #[allow(clippy::too_many_arguments)]
    pub fn render(
        &self,
        queue: &wgpu::Queue,
        encoder: &mut wgpu::CommandEncoder,
        targets: &Targets,
        points: Option<&GpuPoints>,
        lines: &GpuLines,
        camera: &Camera,
        style: &PointStyle,
        pixels_per_point: f32,
        origin_px: [f32; 2],
    ) {
        let [w, h] = targets.size;
        let viewport = Viewport::new(f64::from(w), f64::from(h));
        let ppp = pixels_per_point.max(0.1);
        let flags = u32::from(style.round)
            | if style.mode == ColourMode::Rgb { 2 } else { 0 }
            | if style.hide_moving { 4 } else { 0 };
        let uniform = FrameUniform {
            view_proj: to_gpu(&camera.view_projection(&viewport)),
            viewport: [w as f32, h as f32, 1.0 / w as f32, 1.0 / h as f32],
            sensor: {
                let s = style.sensor_position;
                [
                    s[0],
                    s[1],
                    s[2],
                    camera.pixels_per_metre_at_unit_w(&viewport) as f32,
                ]
            },
            point: [
                if style.size_in_metres {
                    style.size
                } else {
                    style.size * ppp
                },
                if style.size_in_metres { 1.0 } else { 0.0 },
                style.min_px * ppp,
                style.max_px.max(style.min_px) * ppp,
            ],
            mode: [style.mode as u32, flags, style.hidden_sensors, 0],
            range: [style.range.0, style.range.1, 0.0, 0.0],
            solid: [style.solid[0], style.solid[1], style.solid[2], 1.0],
        };
        queue.write_buffer(&targets.frame_buffer, 0, bytemuck::bytes_of(&uniform));
        let splat_px = (style.size * ppp).round().max(1.0);
        let splat = !style.size_in_metres && splat_px <= MAX_SPLAT_PX;
        let composite = CompositeUniform {
            dilate: [
                if splat { splat_px } else { 1.0 },
                if style.round { 1.0 } else { 0.0 },
                0.0,
                0.0,
            ],
            // The finished image is the view's own size: no offset into it.
            params: [0.0, 0.0, style.edl_strength, style.edl_radius_px * ppp],
            background: [
                style.background[0],
                style.background[1],
                style.background[2],
                if camera.projection == Projection::Orthographic {
                    1.0
                } else {
                    0.0
                },
            ],
        };
        queue.write_buffer(&targets.composite_buffer, 0, bytemuck::bytes_of(&composite));
        let blit: [f32; 4] = [origin_px[0], origin_px[1], 0.0, 0.0];
        queue.write_buffer(&targets.blit_buffer, 0, bytemuck::cast_slice(&blit));
        let bg = style.background.map(f64::from);
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("tiepoint view"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &targets.colour_view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color {
                        r: bg[0],
                        g: bg[1],
                        b: bg[2],
                        a: 1.0,
                    }),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &targets.depth_view,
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
        pass.set_bind_group(0, &targets.frame_bind_group, &[]);
        if let Some(points) = points {
            pass.set_pipeline(if splat { &self.dots } else { &self.quads });
            for c in &points.chunks {
                pass.set_bind_group(1, &c.bind_group, &[]);
                pass.draw(0..if splat { c.count } else { c.count * 6 }, 0..1);
            }
        }
        if let Some(buffer) = &lines.buffer {
            pass.set_pipeline(&self.lines);
            pass.set_vertex_buffer(0, buffer.slice(..));
            pass.draw(0..lines.count, 0..1);
        }
        drop(pass);
        let attachment = |view| {
            Some(wgpu::RenderPassColorAttachment {
                view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                    store: wgpu::StoreOp::Store,
                },
            })
        };
        // Without eye-dome lighting the grown image is the finished one: one pass, not two.
        let edl = style.edl_strength > 0.0;
        let mut grow = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("tiepoint splat"),
            color_attachments: &[
                attachment(if edl {
                    &targets.grown_colour_view
                } else {
                    &targets.finished_view
                }),
                attachment(&targets.grown_depth_view),
            ],
            depth_stencil_attachment: None,
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        grow.set_pipeline(if edl {
            &self.splat
        } else {
            &self.splat_finished
        });
        grow.set_bind_group(0, &targets.composite_bind_group, &[]);
        grow.draw(0..3, 0..1);
        drop(grow);
        if !edl {
            return;
        }
        let mut finish = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("tiepoint finish"),
            color_attachments: &[attachment(&targets.finished_view)],
            depth_stencil_attachment: None,
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        finish.set_pipeline(&self.finish);
        finish.set_bind_group(0, &targets.edl_bind_group, &[]);
        finish.draw(0..3, 0..1);
    }

    /// Copies the view's finished image (made by `render`) into the current pass, whose
    /// viewport covers the view: cheap, for every repaint.
    pub fn composite(&self, pass: &mut wgpu::RenderPass<'_>, targets: &Targets) {
        pass.set_pipeline(&self.blit);
        pass.set_bind_group(0, &targets.blit_bind_group, &[]);
        pass.draw(0..3, 0..1);
    }
}
