//! Rendering without a window: a device on a chosen adapter, a view rendered and composited
//! into an RGBA image read back to the CPU. Used by the render tests, the benchmark and
//! snapshot images.

use crate::camera::Camera;
use crate::gpu::{GpuLines, GpuPoints, PointStyle, Renderer, Targets};

/// Destination format of offscreen images.
pub const IMAGE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;

/// Why no offscreen device could be made.
#[derive(Debug, thiserror::Error)]
pub enum AdapterError {
    /// No adapter of the kind asked for.
    #[error(
        "no graphics adapter{}: install Mesa's software Vulkan driver (Debian: mesa-vulkan-drivers) or a GPU driver; WGPU_BACKEND={}",
        if *.cpu_only { " running on the CPU" } else { "" },
        std::env::var("WGPU_BACKEND").unwrap_or_else(|_| "(not set)".into())
    )]
    None {
        /// Only a CPU adapter was acceptable.
        cpu_only: bool,
    },
    /// The adapter cannot run the view's pipelines.
    #[error(transparent)]
    Unsupported(#[from] crate::gpu::RendererUnsupported),
    /// The adapter would not give a device.
    #[error("the adapter {adapter} refused a device: {message}")]
    Device {
        /// The adapter's name.
        adapter: String,
        /// wgpu's error.
        message: String,
    },
}

/// Which adapter [`Offscreen::new`] takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AdapterChoice {
    /// A CPU adapter (lavapipe, llvmpipe): deterministic, what tests use.
    Cpu,
    /// The best there is: a discrete or integrated GPU, else the CPU.
    Any,
}

/// A wgpu device and renderer without a window.
pub struct Offscreen {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter chosen (name, backend, type).
    pub adapter: wgpu::AdapterInfo,
    /// A renderer for [`IMAGE_FORMAT`].
    pub renderer: Renderer,
}

/// An image read back from the GPU.
pub struct Image {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// RGBA8, rows top to bottom.
    pub rgba: Vec<u8>,
}

impl Image {
    /// The RGBA of pixel (x, y), y down (panics outside the image).
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 4] {
        let i = ((y * self.width + x) * 4) as usize;
        [
            self.rgba[i],
            self.rgba[i + 1],
            self.rgba[i + 2],
            self.rgba[i + 3],
        ]
    }
}

fn rank(info: &wgpu::AdapterInfo, choice: AdapterChoice) -> Option<u8> {
    use wgpu::DeviceType::*;
    match (choice, info.device_type) {
        (AdapterChoice::Cpu, Cpu) => Some(0),
        (AdapterChoice::Cpu, _) => None,
        (AdapterChoice::Any, DiscreteGpu) => Some(0),
        (AdapterChoice::Any, IntegratedGpu) => Some(1),
        (AdapterChoice::Any, VirtualGpu | Other) => Some(2),
        (AdapterChoice::Any, Cpu) => Some(3),
    }
}

impl Offscreen {
    /// A device on the best adapter of `choice` and a renderer on it.
    pub fn new(choice: AdapterChoice) -> Result<Self, AdapterError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::all());
        let mut adapters: Vec<(u8, wgpu::Adapter)> =
            pollster::block_on(instance.enumerate_adapters(backends))
                .into_iter()
                .filter_map(|a| rank(&a.get_info(), choice).map(|r| (r, a)))
                .collect();
        // Prefer Vulkan among equals: GL (llvmpipe) and Vulkan images differ slightly.
        adapters.sort_by_key(|(r, a)| (*r, a.get_info().backend != wgpu::Backend::Vulkan));
        let (_, adapter) = adapters.into_iter().next().ok_or(AdapterError::None {
            cpu_only: choice == AdapterChoice::Cpu,
        })?;
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("tiepoint offscreen"),
            required_features: wgpu::Features::empty(),
            required_limits: wgpu::Limits::default().using_resolution(adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| AdapterError::Device {
            adapter: info.name.clone(),
            message: e.to_string(),
        })?;
        let renderer = Renderer::new(&adapter, &device, IMAGE_FORMAT)?;
        Ok(Self {
            device,
            queue,
            adapter: info,
            renderer,
        })
    }

    /// A destination texture for images of `size`.
    pub fn image_target(&self, size: [u32; 2]) -> wgpu::Texture {
        self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("tiepoint image"),
            size: wgpu::Extent3d {
                width: size[0],
                height: size[1],
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: IMAGE_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        })
    }

    /// Renders and composites into `image` and waits for the GPU.
    pub fn draw(
        &self,
        targets: &Targets,
        image: &wgpu::Texture,
        points: Option<&GpuPoints>,
        lines: &GpuLines,
        camera: &Camera,
        style: &PointStyle,
    ) {
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor::default());
        self.renderer.render(
            &self.queue,
            &mut encoder,
            targets,
            points,
            lines,
            camera,
            style,
            1.0,
            [0.0, 0.0],
        );
        self.composite_pass(&mut encoder, targets, image);
        self.queue.submit([encoder.finish()]);
        self.wait();
    }

    /// Copies the targets' finished image into `image` again (as a repaint of the window
    /// does when the view has not changed) and waits for the GPU.
    pub fn copy(&self, targets: &Targets, image: &wgpu::Texture) {
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor::default());
        self.composite_pass(&mut encoder, targets, image);
        self.queue.submit([encoder.finish()]);
        self.wait();
    }

    fn composite_pass(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        targets: &Targets,
        image: &wgpu::Texture,
    ) {
        let view = image.create_view(&wgpu::TextureViewDescriptor::default());
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("tiepoint composite"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: None,
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        self.renderer.composite(&mut pass, targets);
    }

    /// Blocks until the GPU has finished the submitted work.
    pub fn wait(&self) {
        let _ = self.device.poll(wgpu::PollType::Wait {
            submission_index: None,
            timeout: None,
        });
    }

    /// Copies `image` back to the CPU.
    pub fn read(&self, image: &wgpu::Texture) -> Image {
        let (w, h) = (image.width(), image.height());
        let row = (w * 4).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
            * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("tiepoint readback"),
            size: u64::from(row * h),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor::default());
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: image,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(row),
                    rows_per_image: Some(h),
                },
            },
            image.size(),
        );
        self.queue.submit([encoder.finish()]);
        let slice = buffer.slice(..);
        slice.map_async(wgpu::MapMode::Read, |_| {});
        self.wait();
        let mut rgba = Vec::with_capacity((w * h * 4) as usize);
        if let Ok(data) = slice.get_mapped_range() {
            for y in 0..h {
                let start = (y * row) as usize;
                rgba.extend_from_slice(&data[start..start + (w * 4) as usize]);
            }
        }
        buffer.unmap();
        Image {
            width: w,
            height: h,
            rgba,
        }
    }

    /// One call: targets, image, render, read back.
    pub fn render_image(
        &self,
        size: [u32; 2],
        points: Option<&GpuPoints>,
        lines: &GpuLines,
        camera: &Camera,
        style: &PointStyle,
    ) -> Image {
        let targets = self.renderer.targets(&self.device, size);
        let image = self.image_target(size);
        self.draw(&targets, &image, points, lines, camera, style);
        self.read(&image)
    }
}
