//! A headless device for the CLI and tests, and helpers that upload CPU channels and
//! download results. Engines use [`crate::Compositor`] on their own device instead.

use crate::error::{GpuError, Result};
use crate::{Compositor, Frame, FrameInputs, FrameOutputs, PassTiming, Precision};
use epbr_core::exposure::RadianceRange;
use epbr_core::plan::SceneFeatures;
use epbr_core::reference::Layers;
use epbr_core::{Scene, Settings};
use glam::Vec3;
use rayon::prelude::*;
use wgpu::util::DeviceExt;

/// A headless wgpu device and queue.
pub struct Context {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// Adapter name and backend, for reports.
    pub adapter: String,
    /// A CPU implementation (lavapipe, WARP): its timestamps do not time passes
    /// (llvmpipe runs a command buffer's passes as one batch), so time it by wall clock.
    pub software: bool,
    events: std::sync::Arc<std::sync::Mutex<DeviceEvents>>,
    /// `wgpu::util::pipeline_cache_key` of the adapter, where the device has
    /// `PIPELINE_CACHE`.
    cache_key: Option<String>,
}

/// A pipeline cache kept on disk across runs: wgpu's [`wgpu::PipelineCache`] where the
/// backend has one (Vulkan), so that a later process builds its pipelines from what an
/// earlier one compiled.
pub struct PipelineCacheFile {
    /// The cache: give it to [`crate::Compositor::set_pipeline_cache`].
    pub cache: wgpu::PipelineCache,
    /// Its file.
    pub path: std::path::PathBuf,
    /// Bytes read from the file (0: a new cache).
    pub loaded_bytes: usize,
}

impl PipelineCacheFile {
    /// Write the cache's data to its file (a temporary file renamed over the old one);
    /// returns the bytes written (0 where the driver gives none).
    pub fn save(&self) -> std::io::Result<usize> {
        let Some(data) = self.cache.get_data() else { return Ok(0) };
        if let Some(dir) = self.path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let tmp = self.path.with_extension(format!("tmp{}", std::process::id()));
        std::fs::write(&tmp, &data)?;
        std::fs::rename(&tmp, &self.path)?;
        Ok(data.len())
    }
}

/// Where the CLI keeps pipeline caches: `$XDG_CACHE_HOME/epbr`, else `~/.cache/epbr`.
pub fn default_cache_dir() -> Option<std::path::PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .filter(|v| !v.is_empty())
        .map(std::path::PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| std::path::PathBuf::from(h).join(".cache")))?;
    Some(base.join("epbr"))
}

/// What the headless device reported outside error scopes.
#[derive(Default)]
struct DeviceEvents {
    /// Why the device was lost, once it is.
    lost: Option<String>,
    /// Errors wgpu raised outside the compositor's error scopes (an upload or readback).
    errors: Vec<wgpu::Error>,
}

impl Context {
    /// Open the first adapter wgpu finds (respects `WGPU_BACKEND` and
    /// `WGPU_ADAPTER_NAME`), with `TIMESTAMP_QUERY` and `SHADER_F16` when the adapter has them and the
    /// adapter's own texture-size limits.
    pub fn headless() -> Result<Self> {
        Self::headless_with_limits(|adapter| wgpu::Limits::default().using_resolution(adapter.clone()))
    }

    /// As [`Context::headless`], with the device limits `limits(adapter's)` (a test can ask
    /// for less than the adapter has, to reach its limits with small inputs).
    pub fn headless_with_limits(limits: impl FnOnce(&wgpu::Limits) -> wgpu::Limits) -> Result<Self> {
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
        // Timestamps for per-pass timing; f16 shader arithmetic for Precision::F16Arithmetic;
        // a pipeline cache for start-up.
        let features = adapter.features()
            & (wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::SHADER_F16 | wgpu::Features::PIPELINE_CACHE);
        let cache_key =
            features.contains(wgpu::Features::PIPELINE_CACHE).then(|| wgpu::util::pipeline_cache_key(&info)).flatten();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("epbr"),
            required_features: features,
            required_limits: limits(&adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| GpuError::RequestDevice { adapter: name.clone(), message: e.to_string() })?;
        // This device is ours: its loss and its uncaptured errors become typed errors of
        // the next call, instead of wgpu's default handler (a panic).
        let events = std::sync::Arc::new(std::sync::Mutex::new(DeviceEvents::default()));
        let on_lost = events.clone();
        device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut e) = on_lost.lock() {
                e.lost = Some(format!("{reason:?}: {message}"));
            }
        });
        let on_error = events.clone();
        device.on_uncaptured_error(std::sync::Arc::new(move |error| {
            if let Ok(mut e) = on_error.lock() {
                e.errors.push(error);
            }
        }));
        Ok(Self {
            device,
            queue,
            adapter: name,
            software: info.device_type == wgpu::DeviceType::Cpu,
            events,
            cache_key,
        })
    }

    /// This adapter's pipeline cache in `dir`, read from its file when an earlier run saved
    /// one (a file that does not match the adapter or driver is ignored: an empty cache);
    /// `None` where the device has no pipeline cache.
    pub fn pipeline_cache(&self, dir: &std::path::Path) -> Option<PipelineCacheFile> {
        let path = dir.join(self.cache_key.as_ref()?);
        let data = std::fs::read(&path).ok();
        #[allow(unsafe_code)]
        // SAFETY: the file is what `PipelineCacheFile::save` wrote from
        // `PipelineCache::get_data` on an adapter with this `pipeline_cache_key` (its
        // name); wgpu checks its header against the adapter and driver, and `fallback`
        // makes any mismatch an empty cache.
        let cache = unsafe {
            self.device.create_pipeline_cache(&wgpu::PipelineCacheDescriptor {
                label: Some("epbr pipelines"),
                data: data.as_deref(),
                fallback: true,
            })
        };
        Some(PipelineCacheFile { cache, path, loaded_bytes: data.map_or(0, |d| d.len()) })
    }

    /// `result`, or the device's loss or first uncaptured error since the last call, as a
    /// typed error: a lost device is [`GpuError::DeviceLost`] (whatever error its invalid
    /// resources caused), an allocation failure [`GpuError::OutOfMemory`].
    pub fn checked<T>(&self, during: &'static str, result: Result<T>) -> Result<T> {
        // Device-lost callbacks run from poll.
        let _ = self.device.poll(wgpu::PollType::Poll);
        let Ok(mut events) = self.events.lock() else {
            return Err(GpuError::DeviceLost("device event log poisoned".into()));
        };
        if let Some(why) = events.lost.clone() {
            events.errors.clear();
            return Err(GpuError::DeviceLost(why));
        }
        let first = events.errors.drain(..).next();
        match (result, first) {
            (Err(e), _) => Err(e),
            (Ok(_), Some(wgpu::Error::OutOfMemory { .. })) => Err(GpuError::OutOfMemory { what: during, bytes: 0 }),
            (Ok(_), Some(e)) => Err(GpuError::Validation { during, message: e.to_string() }),
            (Ok(v), None) => Ok(v),
        }
    }
}

/// Textures of one uploaded scene.
pub struct GpuScene {
    /// Frame description.
    pub frame: Frame,
    /// The range of the scene's radiance inputs; `frame.pre_exposure` is its
    /// [`RadianceRange::pre_exposure`], which the uploaded radiance carries.
    pub range: RadianceRange,
    textures: Vec<(&'static str, wgpu::Texture)>,
    probe: Option<UploadedProbe>,
    /// The colour channels (albedo and the radiance inputs) are `Rgba16Float`
    /// ([`GpuScene::upload`]).
    narrow: bool,
}

/// A scene's radiance probe on the GPU.
struct UploadedProbe {
    radiance: wgpu::Texture,
    distance: Option<wgpu::Texture>,
    max_distance: f32,
    position: Vec3,
    to_world: glam::Mat3,
    tag: u64,
}

static NEXT_PROBE_TAG: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

/// A `w`×`h` texture descriptor of `format` with `usage`.
fn texture_desc(
    label: &str,
    w: u32,
    h: u32,
    format: wgpu::TextureFormat,
    usage: wgpu::TextureUsages,
) -> wgpu::TextureDescriptor<'_> {
    wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
    }
}

/// A `w`×`h` `Rgba32Float` texture holding `data` (row-major from the top row).
pub fn upload(ctx: &Context, label: &'static str, w: u32, h: u32, data: &[[f32; 4]]) -> wgpu::Texture {
    upload_as(ctx, label, w, h, wgpu::TextureFormat::Rgba32Float, bytemuck::cast_slice(data))
}

/// A `w`×`h` texture holding `data`: `Rgba16Float` (rounded to nearest, saturated at
/// ±65504, never ±Inf) when `narrow`, else `Rgba32Float`.
fn upload_rgba(ctx: &Context, label: &'static str, w: u32, h: u32, data: &[[f32; 4]], narrow: bool) -> wgpu::Texture {
    if !narrow {
        return upload(ctx, label, w, h, data);
    }
    let max = epbr_core::exposure::F16_MAX;
    let halves: Vec<u16> = data.iter().flatten().map(|v| half::f16::from_f32(v.clamp(-max, max)).to_bits()).collect();
    upload_as(ctx, label, w, h, wgpu::TextureFormat::Rgba16Float, bytemuck::cast_slice(&halves))
}

/// A `w`×`h` texture of `format` holding `bytes` (its texels, row-major from the top row):
/// a channel of one or two numbers takes `R32Float` or `Rg32Float`, as exact as
/// `Rgba32Float` at a quarter or half of its memory and traffic.
pub fn upload_as(
    ctx: &Context,
    label: &'static str,
    w: u32,
    h: u32,
    format: wgpu::TextureFormat,
    bytes: &[u8],
) -> wgpu::Texture {
    let usage = wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST;
    ctx.device.create_texture_with_data(
        &ctx.queue,
        &texture_desc(label, w, h, format, usage),
        wgpu::util::TextureDataOrder::LayerMajor,
        bytes,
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
    /// Upload a normalized scene's channels for a compositor of `precision`, its radiance
    /// inputs and probe pre-exposed ([`RadianceRange::pre_exposure`] of what the frame
    /// reads, [`RadianceRange::of_scene`]; exact: a power of two). Depth is `R32Float`,
    /// the travel distances `Rg32Float` (mirror, background), `R32Float` where only the
    /// mirror's are read, normal and material `Rgba32Float`; the colour channels (albedo,
    /// irradiance, mirror, background, radiance, emission) are `Rgba16Float` where the frame keeps f16 layers
    /// (`precision.for_range` of the scene's range: the pre-exposed radiance fits f16 at
    /// full precision), else `Rgba32Float`. The probe stays f32. A background image or
    /// background distances nothing reads ([`SceneFeatures::background_read`],
    /// [`SceneFeatures::background_distance_read`]) are not uploaded, and the frame's
    /// features say they are not given.
    pub fn upload(ctx: &Context, scene: &Scene, settings: &Settings, precision: Precision) -> Result<Self> {
        ctx.checked("upload", Self::upload_unchecked(ctx, scene, settings, precision))
    }

    fn upload_unchecked(ctx: &Context, scene: &Scene, settings: &Settings, precision: Precision) -> Result<Self> {
        let c = &scene.channels;
        let (w, h) = (c.width as u32, c.height as u32);
        let limit = ctx.device.limits().max_texture_dimension_2d;
        for (what, v) in [("image width", w), ("image height", h)] {
            if v > limit {
                return Err(GpuError::LimitsExceeded { what, value: v as u64, limit: limit as u64 });
            }
        }
        let mut features = SceneFeatures::of_scene(scene);
        let range = RadianceRange::of_scene(scene, &features, settings);
        let narrow = precision.for_range(&range).f16_layers();
        // What nothing reads is not uploaded, and the frame's features say it is not given.
        let background = c.background.as_ref().filter(|_| features.background_read());
        let background_distance = c.background_distance.as_ref().filter(|_| features.background_distance_read());
        features.background_given = background.is_some();
        features.background_distance_given = background_distance.is_some();
        let s = range.pre_exposure();
        let rgb = |v: &[Vec3]| v.iter().map(|x| [x.x, x.y, x.z, 1.0]).collect::<Vec<_>>();
        let radiance = |v: &[Vec3]| v.iter().map(|x| [x.x * s, x.y * s, x.z * s, 1.0]).collect::<Vec<_>>();
        // Each texture is converted and created on its own job, side by side: at 1920×1080
        // the conversions and the copies are most of an upload. Errors from any thread reach
        // the device's log, which `checked` reads.
        type Job<'a> = Box<dyn Fn() -> (&'static str, wgpu::Texture) + Send + Sync + 'a>;
        let mut jobs: Vec<Job> = Vec::new();
        if w > 0 && h > 0 {
            jobs.push(Box::new(|| ("albedo", upload_rgba(ctx, "albedo", w, h, &rgb(&c.albedo), narrow))));
            // Normals stay f32: f16's 2⁻¹¹ moves n·v at grazing angles, and traced rays there.
            // The normal's alpha carries the distance, so that the mirror blur's taps read
            // one texture for both (`Frame::depth_in_normal_w`).
            jobs.push(Box::new(|| {
                let normal: Vec<[f32; 4]> = c.normal.iter().zip(&c.depth).map(|(n, d)| [n.x, n.y, n.z, *d]).collect();
                ("normal", upload(ctx, "normal", w, h, &normal))
            }));
            jobs.push(Box::new(|| {
                ("depth", upload_as(ctx, "depth", w, h, wgpu::TextureFormat::R32Float, bytemuck::cast_slice(&c.depth)))
            }));
            // Material stays f32 too: its roughness decides tap counts and radii, and f16's
            // steps move those decisions off the CPU reference's (1.6e-2 at single pixels).
            jobs.push(Box::new(|| {
                let material: Vec<[f32; 4]> = (0..c.len())
                    .map(|i| {
                        let coverage = c.coverage.as_ref().map_or(1.0, |v| v[i]);
                        [c.roughness[i], c.metallic[i], c.transparency[i], coverage]
                    })
                    .collect();
                ("material", upload(ctx, "material", w, h, &material))
            }));
            jobs.push(Box::new(|| {
                ("irradiance", upload_rgba(ctx, "irradiance", w, h, &radiance(&c.irradiance), narrow))
            }));
            for (name, img) in [
                ("mirror", c.mirror.as_ref()),
                ("background", background),
                ("radiance", c.radiance.as_ref()),
                ("emission", c.emission.as_ref()),
            ] {
                if let Some(i) = img {
                    jobs.push(Box::new(move || (name, upload_rgba(ctx, name, w, h, &radiance(i), narrow))));
                }
            }
            // Mirror distances alone are R32Float (the background's, in g, then read as 0).
            let mirror = c.mirror_distance.as_ref();
            if mirror.is_some() || background_distance.is_some() {
                jobs.push(Box::new(move || {
                    let at = |d: Option<&Vec<f32>>, i: usize| d.map_or(0.0, |d| finite_distance(d[i]));
                    let (format, d): (_, Vec<f32>) = match background_distance {
                        None => (wgpu::TextureFormat::R32Float, (0..c.len()).map(|i| at(mirror, i)).collect()),
                        b => (
                            wgpu::TextureFormat::Rg32Float,
                            (0..c.len()).flat_map(|i| [at(mirror, i), at(b, i)]).collect(),
                        ),
                    };
                    ("distances", upload_as(ctx, "distances", w, h, format, bytemuck::cast_slice(&d)))
                }));
            }
        }
        let textures: Vec<(&'static str, wgpu::Texture)> = jobs.par_iter().map(|job| job()).collect();
        let probe_limit = |p: &epbr_core::probe::Probe| {
            let (pw, ph) = (p.radiance.width as u32, p.radiance.height as u32);
            match pw.max(ph) {
                v if v > limit => {
                    Err(GpuError::LimitsExceeded { what: "probe width", value: v as u64, limit: limit as u64 })
                }
                _ => Ok(()),
            }
        };
        if let Some(p) = scene.probe.as_ref() {
            probe_limit(p)?;
        }
        let probe = scene.probe.as_ref().map(|p| {
            let (pw, ph) = (p.radiance.width as u32, p.radiance.height as u32);
            let radiance = upload(ctx, "probe", pw, ph, &radiance(&p.radiance.texels));
            let distance = p.distance.as_ref().map(|d| {
                let d: Vec<f32> = d.iter().map(|x| finite_distance(*x)).collect();
                upload_as(ctx, "probe distance", pw, ph, wgpu::TextureFormat::R32Float, bytemuck::cast_slice(&d))
            });
            UploadedProbe {
                radiance,
                distance,
                max_distance: p.max_distance(),
                position: p.position,
                to_world: p.to_world,
                tag: NEXT_PROBE_TAG.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            }
        });
        let max_depth = c.depth.iter().copied().fold(0.0f32, f32::max);
        let frame = Frame {
            width: w,
            height: h,
            fov_y: scene.camera.fov_y,
            max_depth,
            features,
            camera_to_world: scene.camera.camera_to_world,
            hardware_depth: None,
            // The normal's alpha carries the distances (uploaded above).
            depth_in_normal_w: true,
            pre_exposure: s,
        };
        Ok(Self { frame, range, textures, probe, narrow })
    }

    /// Install this scene's probe in `compositor` (a no-op without one, or when it is
    /// installed already): records and submits `set_probe`.
    pub fn install_probe(&self, ctx: &Context, compositor: &mut Compositor) -> Result<()> {
        let Some(p) = &self.probe else { return Ok(()) };
        if compositor.probe_tag() == Some(p.tag) {
            return Ok(());
        }
        let radiance = p.radiance.create_view(&Default::default());
        let distance = p.distance.as_ref().map(|d| d.create_view(&Default::default()));
        let input = crate::ProbeInput {
            radiance: &radiance,
            distance: distance.as_ref(),
            max_distance: p.max_distance,
            layout: crate::ProbeLayout::Equirect,
            position: p.position,
            to_world: p.to_world,
        };
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        ctx.checked("probe", compositor.set_probe_tagged(&mut encoder, &input, p.tag))?;
        ctx.queue.submit([encoder.finish()]);
        ctx.checked("probe", Ok(()))
    }

    fn view(&self, name: &str) -> Option<wgpu::TextureView> {
        self.textures.iter().find(|(n, _)| *n == name).map(|(_, t)| t.create_view(&Default::default()))
    }
}

/// What a GPU composite returns to the CPU.
pub struct GpuOutput {
    /// Image and layers, in the scene's units.
    pub layers: Layers,
    /// The range of the scene's radiance inputs.
    pub range: RadianceRange,
    /// The pre-exposure the frame was composited at ([`Frame::pre_exposure`]).
    pub pre_exposure: f32,
    /// The precision the frame was composited with: the compositor's, or
    /// [`Precision::F32`] where its f16 layers could not hold the frame.
    pub precision: Precision,
    /// Milliseconds from encoding the frame to the GPU going idle (wall clock).
    pub wall_ms: f64,
    /// What each dispatch moved ([`crate::PassTraffic`]), in dispatch order.
    pub traffic: Vec<crate::PassTraffic>,
    /// The frame's traffic floor in bytes ([`Compositor::traffic_floor`]).
    pub traffic_floor: u64,
    /// GPU memory the frame held: the compositor's ([`Compositor::allocated_bytes`]) and
    /// the uploaded scene's with its outputs ([`PreparedFrame::allocated_bytes`]).
    pub gpu_bytes: u64,
    /// The compositor's part of `gpu_bytes`: its tables and the frame's intermediates.
    pub compositor_bytes: u64,
    /// `compositor_bytes` by use ([`Compositor::allocated_by_use`]).
    pub compositor_memory: Vec<(&'static str, u64)>,
    /// Passes dispatched, in order.
    pub dispatched: Vec<&'static str>,
    /// GPU time per pass (empty without timestamp queries).
    pub timings: Vec<PassTiming>,
}

/// A `w`×`h` `Rgba32Float` output a frame can be composited into and downloaded from
/// (`STORAGE_BINDING | COPY_SRC`).
pub fn output_texture(ctx: &Context, label: &str, w: u32, h: u32) -> wgpu::Texture {
    output_texture_as(ctx, label, w, h, wgpu::TextureFormat::Rgba32Float)
}

/// As [`output_texture`], of `format` (`Rgba32Float` or `Rgba16Float`).
fn output_texture_as(ctx: &Context, label: &str, w: u32, h: u32, format: wgpu::TextureFormat) -> wgpu::Texture {
    let usage = wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::COPY_SRC;
    ctx.device.create_texture(&texture_desc(label, w, h, format, usage))
}

/// Read an `Rgba32Float` texture back to the CPU (rgb).
pub fn download(ctx: &Context, texture: &wgpu::Texture) -> Result<Vec<Vec3>> {
    download_level(ctx, texture, 0)
}

/// Read mip `level` of an `Rgba32Float` or `Rgba16Float` texture back to the CPU (rgb).
pub fn download_level(ctx: &Context, texture: &wgpu::Texture, level: u32) -> Result<Vec<Vec3>> {
    Ok(ctx.checked("download", download_unchecked(ctx, texture, level))?.into_iter().map(|p| p.truncate()).collect())
}

/// Read a texture back to the CPU as RGBA (`Rgba32Float`, `Rgba16Float`, `R32Float` as
/// (r, 0, 0, 1), `Rgba8Unorm` as bytes / 255): what the engine path's G-buffer holds.
pub fn download_rgba(ctx: &Context, texture: &wgpu::Texture) -> Result<Vec<glam::Vec4>> {
    ctx.checked("download", download_unchecked(ctx, texture, 0))
}

fn download_unchecked(ctx: &Context, texture: &wgpu::Texture, level: u32) -> Result<Vec<glam::Vec4>> {
    use wgpu::TextureFormat as F;
    let (w, h) = ((texture.width() >> level).max(1), (texture.height() >> level).max(1));
    let format = texture.format();
    let texel = match format {
        F::Rgba32Float => 16,
        F::Rgba16Float => 8,
        F::R32Float | F::Rgba8Unorm => 4,
        other => return Err(GpuError::InvalidTexture { name: "download", reason: format!("format {other:?}") }),
    };
    let row = (w * texel).div_ceil(256) * 256;
    let size = row as u64 * h as u64;
    let limit = ctx.device.limits().max_buffer_size;
    if size > limit {
        return Err(GpuError::LimitsExceeded { what: "readback buffer bytes", value: size, limit });
    }
    let buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("epbr readback"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    encoder.copy_texture_to_buffer(
        wgpu::TexelCopyTextureInfo { mip_level: level, ..texture.as_image_copy() },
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
        let bytes = &data[j * row as usize..j * row as usize + (w * texel) as usize];
        match format {
            F::Rgba16Float => {
                let px: &[u16] = bytemuck::cast_slice(bytes);
                let f = |bits: u16| half::f16::from_bits(bits).to_f32();
                out.extend(px.chunks_exact(4).map(|p| glam::Vec4::new(f(p[0]), f(p[1]), f(p[2]), f(p[3]))));
            }
            F::Rgba8Unorm => out.extend(
                bytes
                    .chunks_exact(4)
                    .map(|p| glam::Vec4::new(p[0] as f32, p[1] as f32, p[2] as f32, p[3] as f32) / 255.0),
            ),
            F::R32Float => {
                let px: &[f32] = bytemuck::cast_slice(bytes);
                out.extend(px.iter().map(|r| glam::Vec4::new(*r, 0.0, 0.0, 1.0)));
            }
            _ => {
                let px: &[f32] = bytemuck::cast_slice(bytes);
                out.extend(px.chunks_exact(4).map(|p| glam::Vec4::new(p[0], p[1], p[2], p[3])));
            }
        }
    }
    drop(data);
    buffer.unmap();
    Ok(out)
}

/// A scene uploaded once with its output textures, ready to be composited repeatedly
/// (benchmarks time [`PreparedFrame::run`] without the upload).
pub struct PreparedFrame {
    gpu: GpuScene,
    views: Vec<Option<wgpu::TextureView>>,
    material_channels: crate::MaterialChannels,
    /// The image output.
    image: (wgpu::Texture, wgpu::TextureView),
    /// The diffuse, specular and transmission outputs, made by the first run that writes
    /// the layers.
    layer_outputs: std::sync::OnceLock<[(wgpu::Texture, wgpu::TextureView); 3]>,
}

const INPUTS: [&str; 10] = [
    "albedo",
    "normal",
    "depth",
    "material",
    "irradiance",
    "mirror",
    "background",
    "distances",
    "radiance",
    "emission",
];

impl PreparedFrame {
    /// Upload `scene` for compositors of `precision` (pre-exposed for
    /// `settings.environment`, its colour channels f16 where the frame keeps f16 layers:
    /// see [`GpuScene::upload`]) and create the image output: `Rgba16Float` with f16
    /// inputs (stores round to nearest), else `Rgba32Float` (the layer outputs, of the same
    /// format, are made by the first run that writes them). A frame with f16 inputs runs
    /// only at f16 precision.
    pub fn new(ctx: &Context, scene: &Scene, settings: &Settings, precision: Precision) -> Result<Self> {
        let gpu = GpuScene::upload(ctx, scene, settings, precision)?;
        let prepared = Self::with_outputs(ctx, gpu);
        ctx.checked("output textures", Ok(prepared))
    }

    fn with_outputs(ctx: &Context, gpu: GpuScene) -> Self {
        let views = INPUTS.iter().map(|n| gpu.view(n)).collect();
        let image = Self::output_texture(ctx, &gpu, "image");
        Self {
            gpu,
            views,
            material_channels: crate::MaterialChannels::RGBA,
            image,
            layer_outputs: std::sync::OnceLock::new(),
        }
    }

    fn output_texture(ctx: &Context, gpu: &GpuScene, label: &str) -> (wgpu::Texture, wgpu::TextureView) {
        let format = if gpu.narrow { wgpu::TextureFormat::Rgba16Float } else { wgpu::TextureFormat::Rgba32Float };
        let t = output_texture_as(ctx, label, gpu.frame.width.max(1), gpu.frame.height.max(1), format);
        let v = t.create_view(&Default::default());
        (t, v)
    }

    fn layer_outputs(&self, ctx: &Context) -> &[(wgpu::Texture, wgpu::TextureView); 3] {
        self.layer_outputs
            .get_or_init(|| ["diffuse", "specular", "transmission"].map(|l| Self::output_texture(ctx, &self.gpu, l)))
    }

    /// The format of the image output (and of the layer outputs): what
    /// [`crate::Compositor::prepare`] is given to build this frame's pipelines ahead.
    pub fn output_format(&self) -> wgpu::TextureFormat {
        self.image.0.format()
    }

    /// The frame description.
    pub fn frame(&self) -> &Frame {
        &self.gpu.frame
    }

    /// GPU memory of the uploaded scene, its probe and its outputs (the layers' once a run
    /// wrote them), in bytes.
    pub fn allocated_bytes(&self) -> u64 {
        let bytes = crate::resources::texture_bytes;
        let probe = self.gpu.probe.as_ref().map_or(0, |p| bytes(&p.radiance) + p.distance.as_ref().map_or(0, bytes));
        self.gpu.textures.iter().map(|(_, t)| bytes(t)).sum::<u64>()
            + probe
            + bytes(&self.image.0)
            + self.layer_outputs.get().map_or(0, |l| l.iter().map(|(t, _)| bytes(t)).sum::<u64>())
    }

    /// The range of the scene's radiance inputs.
    pub fn range(&self) -> &RadianceRange {
        &self.gpu.range
    }

    /// The precision this frame is composited with by a compositor of `asked`:
    /// [`Precision::for_range`] of its radiance range.
    pub fn precision(&self, asked: Precision) -> Precision {
        asked.for_range(&self.gpu.range)
    }

    /// Run `f` with the compositor at this frame's precision and without the feature
    /// check (the features were counted from the scene's pixels), then restore both.
    fn at_frame_precision<T>(
        &self,
        compositor: &mut Compositor,
        f: impl FnOnce(&mut Compositor) -> Result<T>,
    ) -> Result<T> {
        let (asked, check) = (compositor.precision(), compositor.feature_check());
        let used = self.precision(asked);
        if self.gpu.narrow && !used.f16_layers() {
            return Err(GpuError::InvalidTexture {
                name: "inputs",
                reason: format!(
                    "uploaded in f16 for a compositor of f16 layers, composited at {used:?}: prepare the frame with the compositor's precision"
                ),
            });
        }
        compositor.set_feature_check(false);
        if used != asked {
            compositor.set_precision(used)?;
        }
        let result = f(compositor);
        compositor.set_feature_check(check);
        if used != asked {
            compositor.set_precision(asked)?;
        }
        result
    }

    /// Read the depth from `view` (with [`Frame::hardware_depth`], an engine's depth
    /// buffer) instead of the uploaded distances.
    pub fn set_depth(&mut self, view: wgpu::TextureView) {
        self.views[2] = Some(view);
        self.gpu.frame.depth_in_normal_w = false;
    }

    /// Read the material from `view`, packed as `channels` say (an engine's own packing),
    /// instead of the uploaded (roughness, metallic, transparency, coverage) texture.
    pub fn set_material(&mut self, view: wgpu::TextureView, channels: crate::MaterialChannels) {
        self.views[3] = Some(view);
        self.material_channels = channels;
    }

    /// The frame description (size, camera, features) the frame is encoded with: state
    /// other features here as an engine would.
    pub fn frame_mut(&mut self) -> &mut Frame {
        &mut self.gpu.frame
    }

    /// Encode, submit and wait for one composite (at [`PreparedFrame::precision`]); returns
    /// the wall time in milliseconds (encode to GPU idle) and the per-pass GPU timings.
    pub fn run(&self, ctx: &Context, compositor: &mut Compositor, layers: bool) -> Result<(f64, Vec<PassTiming>)> {
        let result = self.at_frame_precision(compositor, |c| self.run_unchecked(ctx, c, layers));
        ctx.checked("composite", result)
    }

    fn run_unchecked(
        &self,
        ctx: &Context,
        compositor: &mut Compositor,
        layers: bool,
    ) -> Result<(f64, Vec<PassTiming>)> {
        if self.gpu.frame.width == 0 || self.gpu.frame.height == 0 {
            return Ok((0.0, Vec::new()));
        }
        // The probe is installed (once) outside the timed frame.
        self.install_probe_if_read(ctx, compositor)?;
        let layer_views = layers.then(|| {
            let l = self.layer_outputs(ctx);
            [&l[0].1, &l[1].1, &l[2].1]
        });
        let outputs = FrameOutputs { image: &self.image.1, layers: layer_views };
        let start = std::time::Instant::now();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        self.encode_unchecked(ctx, &mut encoder, compositor, &outputs)?;
        ctx.queue.submit([encoder.finish()]);
        ctx.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| GpuError::DeviceLost(e.to_string()))?;
        let wall = start.elapsed().as_secs_f64() * 1e3;
        Ok((wall, compositor.read_timings()?))
    }

    /// Install the scene's probe (a no-op when it is installed already), for frames that
    /// read it: only traced frames do.
    fn install_probe_if_read(&self, ctx: &Context, compositor: &mut Compositor) -> Result<()> {
        let plan = epbr_core::plan::Plan::new(self.gpu.frame.features, compositor.settings());
        if plan.reads_probe {
            self.gpu.install_probe(ctx, compositor)?;
        }
        Ok(())
    }

    /// Record the frame into `encoder` (an engine's, shared with its own passes) with the
    /// caller's `outputs`, at [`PreparedFrame::precision`]; installs the scene's probe first
    /// (submitted on its own) when the frame reads it. The outputs carry the frame's
    /// pre-exposure ([`Frame::pre_exposure`]).
    pub fn encode_into(
        &self,
        ctx: &Context,
        encoder: &mut wgpu::CommandEncoder,
        compositor: &mut Compositor,
        outputs: &FrameOutputs,
    ) -> Result<()> {
        self.at_frame_precision(compositor, |c| self.encode_unchecked(ctx, encoder, c, outputs))
    }

    fn encode_unchecked(
        &self,
        ctx: &Context,
        encoder: &mut wgpu::CommandEncoder,
        compositor: &mut Compositor,
        outputs: &FrameOutputs,
    ) -> Result<()> {
        self.install_probe_if_read(ctx, compositor)?;
        compositor.encode(encoder, &self.gpu.frame, &self.inputs()?, outputs)
    }

    /// The uploaded channels as the [`FrameInputs`] of [`Compositor::encode`] (pre-exposed
    /// by [`Frame::pre_exposure`]): for driving the compositor the way an engine does.
    pub fn inputs(&self) -> Result<FrameInputs<'_>> {
        let v = |k: usize| self.views[k].as_ref();
        let need = |k: usize| v(k).ok_or(GpuError::MissingInput(INPUTS[k]));
        Ok(FrameInputs {
            albedo: need(0)?,
            normal: need(1)?,
            depth: need(2)?,
            material: need(3)?,
            material_channels: self.material_channels,
            irradiance: need(4)?,
            mirror: v(5),
            background: v(6),
            distances: v(7),
            radiance: v(8),
            emission: v(9),
        })
    }

    /// Download the image and layers of the last run, in the scene's units (the
    /// pre-exposure undone: exact, a power of two); layers no run wrote read as zeros.
    pub fn layers(&self, ctx: &Context) -> Result<Layers> {
        let l = self.layer_outputs(ctx);
        Ok(Layers {
            image: self.output(ctx, &self.image.0)?,
            diffuse: self.output(ctx, &l[0].0)?,
            specular: self.output(ctx, &l[1].0)?,
            transmission: self.output(ctx, &l[2].0)?,
        })
    }

    /// Download the image of the last run, in the scene's units.
    pub fn image(&self, ctx: &Context) -> Result<Vec<Vec3>> {
        self.output(ctx, &self.image.0)
    }

    fn output(&self, ctx: &Context, texture: &wgpu::Texture) -> Result<Vec<Vec3>> {
        if self.gpu.frame.width == 0 || self.gpu.frame.height == 0 {
            return Ok(Vec::new());
        }
        let unexposed = 1.0 / self.gpu.frame.pre_exposure;
        let mut px = download(ctx, texture)?;
        px.iter_mut().for_each(|p| *p *= unexposed);
        Ok(px)
    }
}

/// Upload a scene, composite it on the GPU with `compositor`, and download image and
/// layers. The compositor's resources are reused across calls of the same size.
pub fn composite_with(ctx: &Context, compositor: &mut Compositor, scene: &Scene) -> Result<GpuOutput> {
    composite_outputs(ctx, compositor, scene, true)
}

/// As [`composite_with`], writing and downloading the image only (the layers of the output
/// are empty): what a batch that does not keep the layers needs.
pub fn composite_image_with(ctx: &Context, compositor: &mut Compositor, scene: &Scene) -> Result<GpuOutput> {
    composite_outputs(ctx, compositor, scene, false)
}

fn composite_outputs(ctx: &Context, compositor: &mut Compositor, scene: &Scene, layers: bool) -> Result<GpuOutput> {
    let prepared = PreparedFrame::new(ctx, scene, compositor.settings(), compositor.precision())?;
    let (wall_ms, timings) = prepared.run(ctx, compositor, layers)?;
    let layers = if layers {
        prepared.layers(ctx)?
    } else {
        Layers { image: prepared.image(ctx)?, diffuse: vec![], specular: vec![], transmission: vec![] }
    };
    Ok(GpuOutput {
        layers,
        range: prepared.gpu.range,
        pre_exposure: prepared.gpu.frame.pre_exposure,
        precision: prepared.precision(compositor.precision()),
        dispatched: compositor.dispatched().to_vec(),
        timings,
        wall_ms,
        traffic: compositor.traffic().to_vec(),
        traffic_floor: compositor.traffic_floor(),
        gpu_bytes: compositor.allocated_bytes() + prepared.allocated_bytes(),
        compositor_bytes: compositor.allocated_bytes(),
        compositor_memory: compositor.allocated_by_use(),
    })
}

/// One-shot GPU composite of a CPU scene on `ctx`.
pub fn composite_scene(ctx: &Context, scene: &Scene, settings: &Settings, precision: Precision) -> Result<GpuOutput> {
    let mut compositor = Compositor::with_precision(&ctx.device, &ctx.queue, *settings, precision)?;
    composite_with(ctx, &mut compositor, scene)
}
