//! A headless device for the CLI and tests, and helpers that upload CPU channels and
//! download results. Engines use [`crate::Compositor`] on their own device instead.

use crate::compositor::{Compositor, Frame, FrameInputs, FrameOutputs, PassTiming, Precision};
use crate::error::{GpuError, Result};
use epbr_core::plan::SceneFeatures;
use epbr_core::reference::Layers;
use epbr_core::{Scene, Settings};
use glam::Vec3;
use wgpu::util::DeviceExt;

/// A headless wgpu device and queue.
pub struct Context {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// Adapter name and backend, for reports.
    pub adapter: String,
}

impl Context {
    /// Open the first adapter wgpu finds (respects `WGPU_BACKEND` and
    /// `WGPU_ADAPTER_NAME`), with `TIMESTAMP_QUERY` when the adapter has it and the
    /// adapter's own texture-size limits.
    pub fn headless() -> Result<Self> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            ..Default::default()
        }))
        .map_err(|e| GpuError::NoAdapter(e.to_string()))?;
        let info = adapter.get_info();
        let name = format!("{} ({:?}, {})", info.name, info.backend, info.driver);
        let features = adapter.features() & wgpu::Features::TIMESTAMP_QUERY;
        let limits = wgpu::Limits::default().using_resolution(adapter.limits());
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("epbr"),
            required_features: features,
            required_limits: limits,
            ..Default::default()
        }))
        .map_err(|e| GpuError::RequestDevice { adapter: name.clone(), message: e.to_string() })?;
        Ok(Self { device, queue, adapter: name })
    }
}

/// Textures of one uploaded scene.
pub struct GpuScene {
    /// Frame description.
    pub frame: Frame,
    textures: Vec<(&'static str, wgpu::Texture)>,
}

fn upload(ctx: &Context, label: &'static str, w: u32, h: u32, data: &[[f32; 4]]) -> wgpu::Texture {
    ctx.device.create_texture_with_data(
        &ctx.queue,
        &wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba32Float,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        },
        wgpu::util::TextureDataOrder::LayerMajor,
        bytemuck::cast_slice(data),
    )
}

/// Distances for the GPU: +∞ becomes 1e30 (the shaders' FAR).
fn finite_distance(d: f32) -> f32 {
    if d.is_finite() {
        d
    } else {
        1e30
    }
}

impl GpuScene {
    /// Upload a normalized scene's channels as `Rgba32Float` textures.
    pub fn upload(ctx: &Context, scene: &Scene) -> Result<Self> {
        let c = &scene.channels;
        let (w, h) = (c.width as u32, c.height as u32);
        let limit = ctx.device.limits().max_texture_dimension_2d;
        for (what, v) in [("image width", w), ("image height", h)] {
            if v > limit {
                return Err(GpuError::LimitsExceeded { what, value: v as u64, limit: limit as u64 });
            }
        }
        let rgb = |v: &[Vec3]| v.iter().map(|x| [x.x, x.y, x.z, 1.0]).collect::<Vec<_>>();
        let mut textures = Vec::new();
        if w > 0 && h > 0 {
            textures.push(("albedo", upload(ctx, "albedo", w, h, &rgb(&c.albedo))));
            textures.push(("normal", upload(ctx, "normal", w, h, &rgb(&c.normal))));
            let depth: Vec<[f32; 4]> = c.depth.iter().map(|d| [*d, 0.0, 0.0, 0.0]).collect();
            textures.push(("depth", upload(ctx, "depth", w, h, &depth)));
            let material: Vec<[f32; 4]> =
                (0..c.len()).map(|i| [c.roughness[i], c.metallic[i], c.transparency[i], 0.0]).collect();
            textures.push(("material", upload(ctx, "material", w, h, &material)));
            textures.push(("irradiance", upload(ctx, "irradiance", w, h, &rgb(&c.irradiance))));
            for (name, img) in [("mirror", &c.mirror), ("background", &c.background), ("radiance", &c.radiance)] {
                if let Some(i) = img {
                    textures.push((name, upload(ctx, name, w, h, &rgb(i))));
                }
            }
            if c.mirror_distance.is_some() || c.background_distance.is_some() {
                let d: Vec<[f32; 4]> = (0..c.len())
                    .map(|i| {
                        let m = c.mirror_distance.as_ref().map_or(0.0, |d| finite_distance(d[i]));
                        let b = c.background_distance.as_ref().map_or(0.0, |d| finite_distance(d[i]));
                        [m, b, 0.0, 0.0]
                    })
                    .collect();
                textures.push(("distances", upload(ctx, "distances", w, h, &d)));
            }
        }
        let max_depth = c.depth.iter().copied().fold(0.0f32, f32::max);
        let frame = Frame {
            width: w,
            height: h,
            fov_y: scene.camera.fov_y,
            max_depth,
            features: SceneFeatures::from_channels(c),
        };
        Ok(Self { frame, textures })
    }

    fn view(&self, name: &str) -> Option<wgpu::TextureView> {
        self.textures.iter().find(|(n, _)| *n == name).map(|(_, t)| t.create_view(&Default::default()))
    }
}

/// What a GPU composite returns to the CPU.
pub struct GpuOutput {
    /// Image and layers.
    pub layers: Layers,
    /// Passes dispatched, in order.
    pub dispatched: Vec<&'static str>,
    /// GPU time per pass (empty without timestamp queries).
    pub timings: Vec<PassTiming>,
}

fn output_texture(ctx: &Context, label: &str, w: u32, h: u32) -> wgpu::Texture {
    ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba32Float,
        usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::COPY_SRC,
        view_formats: &[],
    })
}

/// Read an `Rgba32Float` texture back to the CPU (rgb).
pub fn download(ctx: &Context, texture: &wgpu::Texture) -> Result<Vec<Vec3>> {
    let (w, h) = (texture.width(), texture.height());
    let row = (w * 16).div_ceil(256) * 256;
    let buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("epbr readback"),
        size: row as u64 * h as u64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    encoder.copy_texture_to_buffer(
        texture.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: &buffer,
            layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(row), rows_per_image: Some(h) },
        },
        wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
    );
    ctx.queue.submit([encoder.finish()]);
    let slice = buffer.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    ctx.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| GpuError::DeviceLost(e.to_string()))?;
    rx.recv().map_err(|e| GpuError::DeviceLost(e.to_string()))?.map_err(|e| GpuError::DeviceLost(e.to_string()))?;
    let data = slice.get_mapped_range().map_err(|e| GpuError::DeviceLost(e.to_string()))?;
    let mut out = Vec::with_capacity((w * h) as usize);
    for j in 0..h as usize {
        let px: &[f32] = bytemuck::cast_slice(&data[j * row as usize..j * row as usize + w as usize * 16]);
        out.extend(px.chunks_exact(4).map(|p| Vec3::new(p[0], p[1], p[2])));
    }
    drop(data);
    buffer.unmap();
    Ok(out)
}

/// Upload a scene, composite it on the GPU with `compositor`, and download image and
/// layers. The compositor's resources are reused across calls of the same size.
pub fn composite_with(ctx: &Context, compositor: &mut Compositor, scene: &Scene) -> Result<GpuOutput> {
    let gpu = GpuScene::upload(ctx, scene)?;
    let (w, h) = (gpu.frame.width, gpu.frame.height);
    if w == 0 || h == 0 {
        let empty = Layers { image: vec![], diffuse: vec![], specular: vec![], transmission: vec![] };
        return Ok(GpuOutput { layers: empty, dispatched: vec![], timings: vec![] });
    }
    let need = |n: &str| gpu.view(n).ok_or(GpuError::MissingInput("channel"));
    let (albedo, normal, depth, material, irradiance) =
        (need("albedo")?, need("normal")?, need("depth")?, need("material")?, need("irradiance")?);
    let (mirror, background, distances, radiance) =
        (gpu.view("mirror"), gpu.view("background"), gpu.view("distances"), gpu.view("radiance"));
    let outs: Vec<wgpu::Texture> =
        ["image", "diffuse", "specular", "transmission"].iter().map(|l| output_texture(ctx, l, w, h)).collect();
    let ov: Vec<wgpu::TextureView> = outs.iter().map(|t| t.create_view(&Default::default())).collect();
    let inputs = FrameInputs {
        albedo: &albedo,
        normal: &normal,
        depth: &depth,
        material: &material,
        irradiance: &irradiance,
        mirror: mirror.as_ref(),
        background: background.as_ref(),
        distances: distances.as_ref(),
        radiance: radiance.as_ref(),
    };
    let outputs = FrameOutputs { image: &ov[0], layers: Some([&ov[1], &ov[2], &ov[3]]) };
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    compositor.encode(&mut encoder, &gpu.frame, &inputs, &outputs)?;
    ctx.queue.submit([encoder.finish()]);
    let timings = compositor.read_timings()?;
    let layers = Layers {
        image: download(ctx, &outs[0])?,
        diffuse: download(ctx, &outs[1])?,
        specular: download(ctx, &outs[2])?,
        transmission: download(ctx, &outs[3])?,
    };
    Ok(GpuOutput { layers, dispatched: compositor.dispatched().to_vec(), timings })
}

/// One-shot GPU composite of a CPU scene on `ctx`.
pub fn composite_scene(ctx: &Context, scene: &Scene, settings: &Settings, precision: Precision) -> Result<GpuOutput> {
    let mut compositor = Compositor::with_precision(&ctx.device, &ctx.queue, *settings, precision)?;
    composite_with(ctx, &mut compositor, scene)
}
