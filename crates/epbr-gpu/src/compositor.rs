//! The compositor: pipelines built for the passes a scene needs, resources reused across
//! frames of the same size, passes recorded into the caller's command encoder.

use crate::error::{GpuError, Result};
use crate::params::{self, GpuParams};
use crate::shaders::{self, StorageFormat};
use epbr_core::lut::SplitSumLut;
use epbr_core::plan::{Pass, Plan, SceneFeatures};
use epbr_core::Settings;
use std::collections::HashMap;
use std::sync::Arc;
use wgpu::util::DeviceExt;

/// Precision of intermediate layers (blurred mirror and background).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize)]
pub enum Precision {
    /// 32-bit float intermediates. Default.
    #[default]
    F32,
    /// 16-bit float intermediates: half the memory traffic of the blur passes; values are
    /// clamped to 65504 (f16's largest finite) before each store, so HDR input saturates
    /// instead of overflowing; relative rounding error 2⁻¹¹ per pass.
    F16,
    /// As [`Precision::F16`], and the separable blur passes also accumulate in f16 (WGSL `f16`,
    /// device feature `SHADER_F16`; [`Compositor::with_precision`] returns
    /// [`GpuError::MissingFeature`] without it). Profile weights are normalized to sum to
    /// ½ so the sums cannot overflow; each tap adds up to 2⁻¹¹ relative rounding. The
    /// exact 2D kernel keeps f32 accumulators (f16 sums over its (2R+1)² taps lose 1e-2).
    F16Arithmetic,
}

impl Precision {
    fn storage(self) -> StorageFormat {
        match self {
            Precision::F32 => StorageFormat::Rgba32Float,
            Precision::F16 | Precision::F16Arithmetic => StorageFormat::Rgba16Float,
        }
    }
    fn texture_format(self) -> wgpu::TextureFormat {
        match self {
            Precision::F32 => wgpu::TextureFormat::Rgba32Float,
            Precision::F16 | Precision::F16Arithmetic => wgpu::TextureFormat::Rgba16Float,
        }
    }
}

/// What the compositor needs to know of a frame besides its textures.
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Vertical field of view, radians.
    pub fov_y: f32,
    /// Farthest surface distance in the frame (an engine passes its scene extent): scales
    /// SSRT rays and the fallback travel distance.
    pub max_depth: f32,
    /// What the scene contains: selects the passes (see [`epbr_core::plan`]).
    pub features: SceneFeatures,
    /// Camera-to-world transform (column 3 = position): places the radiance probe of
    /// [`Compositor::set_probe`] relative to the camera.
    pub camera_to_world: glam::Mat4,
}

impl Frame {
    /// Focal length in pixels, as [`epbr_core::Camera::focal_px`].
    pub fn focal_px(&self) -> f32 {
        epbr_core::camera::focal_length_px(self.height as usize, self.fov_y)
    }
}

/// The caller's input textures.
#[derive(Clone, Copy)]
pub struct FrameInputs<'a> {
    /// Albedo A (rgb).
    pub albedo: &'a wgpu::TextureView,
    /// Unit camera-space normal (xyz); zero where nothing was hit.
    pub normal: &'a wgpu::TextureView,
    /// Euclidean distance (r); 0 where nothing was hit.
    pub depth: &'a wgpu::TextureView,
    /// (roughness, metallic, transparency, _).
    pub material: &'a wgpu::TextureView,
    /// Diffuse irradiance E (rgb).
    pub irradiance: &'a wgpu::TextureView,
    /// Mirror reflectance A_mr (rgb); `None` → traced (needs `features.mirror_given = false`).
    pub mirror: Option<&'a wgpu::TextureView>,
    /// Background radiance A_bg (rgb).
    pub background: Option<&'a wgpu::TextureView>,
    /// (mirror distance, background distance, _, _); which are valid is told by
    /// `features.mirror_distance_given` / `background_distance_given`.
    pub distances: Option<&'a wgpu::TextureView>,
    /// Radiance image to trace over.
    pub radiance: Option<&'a wgpu::TextureView>,
    /// Emitted radiance (rgb), added to the image and to what SSRT traces.
    pub emission: Option<&'a wgpu::TextureView>,
}

/// A radiance probe on the caller's device, for mirror rays that leave the screen.
#[derive(Clone, Copy)]
pub struct ProbeInput<'a> {
    /// Radiance: an equirect 2D view (layout in `shared/README.md`) or a cube view
    /// (`TextureViewDimension::Cube`, faces +X, −X, +Y, −Y, +Z, −Z in the probe's frame).
    pub radiance: &'a wgpu::TextureView,
    /// Distance from `position` to the first surface (r), the same kind of view; ≥ 1e9 =
    /// escapes. `None` puts the probe at infinity.
    pub distance: Option<&'a wgpu::TextureView>,
    /// Largest finite value of `distance` (bounds the parallax march; an engine passes its
    /// scene extent).
    pub max_distance: f32,
    /// Equirect or cube views.
    pub layout: ProbeLayout,
    /// Where the probe was captured (world space).
    pub position: glam::Vec3,
    /// Columns: the probe's local axes in world space.
    pub to_world: glam::Mat3,
}

/// How a [`ProbeInput`]'s views are laid out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProbeLayout {
    /// 2D equirect views (W×H, u over 2π, v over π).
    Equirect,
    /// Cube views of face size S: resampled to a 4S×2S equirect (nearest texel).
    Cube,
}

/// The compositor's copy of the probe: box mips, distance map, prefiltered levels.
struct ProbeTextures {
    mips: wgpu::Texture,
    distance: wgpu::Texture,
    prefiltered: wgpu::Texture,
    irradiance: wgpu::Texture,
    has_distance: bool,
    max_distance: f32,
    start_cos: f32,
    position: glam::Vec3,
    to_world: glam::Mat3,
    tag: u64,
}

/// The caller's output textures (`Rgba32Float`, `STORAGE_BINDING`).
#[derive(Clone, Copy)]
pub struct FrameOutputs<'a> {
    /// The composited image.
    pub image: &'a wgpu::TextureView,
    /// Diffuse, specular and transmission layers, when wanted.
    pub layers: Option<[&'a wgpu::TextureView; 3]>,
}

/// GPU time of one pass of the last frame.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PassTiming {
    /// Pass name (the shader entry point).
    pub pass: &'static str,
    /// Milliseconds between the pass's begin and end timestamps.
    pub ms: f64,
}

/// The probe code `trace_mirror` is specialized with (WGSL overrides `PROBE`, `RESHADE`,
/// `PROBE_FILL`, mirroring `FLAG_PROBE`, `FLAG_RESHADE`, `FLAG_PROBE_FILL`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
struct ProbeVariant {
    probe: bool,
    reshade: bool,
    fill: bool,
}

impl ProbeVariant {
    fn of_flags(flags: u32) -> Self {
        Self {
            probe: flags & params::FLAG_PROBE != 0,
            reshade: flags & params::FLAG_RESHADE != 0,
            fill: flags & params::FLAG_PROBE_FILL != 0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum PipelineKey {
    TraceMirror {
        hiz: bool,
        probe: ProbeVariant,
    },
    BuildHiz,
    BuildHizLevel,
    Footprint,
    FillPullBase,
    FillPull,
    FillPush,
    Blur {
        horizontal: bool,
        bilateral: bool,
        first: bool,
        edges_missing: bool,
        hole_fill: bool,
        storage: StorageFormat,
        f16_accumulator: bool,
    },
    BlurExact {
        bilateral: bool,
        edges_missing: bool,
        hole_fill: bool,
        storage: StorageFormat,
        f16_accumulator: bool,
    },
    Composite {
        layers: bool,
    },
    EstimateRadiance,
    GatherBounce,
    ProbeImport,
    ProbeImportCube,
    ProbeDownsample,
    PrefilterProbe,
    IrradianceProbe,
}

struct Intermediate {
    width: u32,
    height: u32,
    precision: Precision,
    traced: wgpu::Texture,
    diffuse: wgpu::Texture,
    ellipse_mirror: wgpu::Texture,
    ellipse_background: wgpu::Texture,
    temp: wgpu::Texture,
    mirror_blurred: wgpu::Texture,
    background_a: wgpu::Texture,
    background_b: wgpu::Texture,
    environment: Option<wgpu::Texture>,
    hiz: Option<wgpu::Texture>,
    hole_fill: Option<HoleFillTextures>,
    /// (hit, fallback, prefiltered fill) of `trace_mirror`.
    trace_aux: Option<[wgpu::Texture; 3]>,
    /// (previous bounce's composite, next bounce's mirror) for `gather_bounce`.
    bounce: Option<[wgpu::Texture; 2]>,
}

/// Pull-push hole filling: the farther-surface pyramid (mip m = level m+1) and the
/// per-pixel fill.
struct HoleFillTextures {
    pyramid_color: wgpu::Texture,
    pyramid_position: wgpu::Texture,
    pyramid_normal: wgpu::Texture,
    fill: wgpu::Texture,
    fill_position: wgpu::Texture,
}

/// Which optional intermediates a frame needs.
#[derive(Clone, Copy)]
struct Needs {
    environment: bool,
    hiz: bool,
    hole_fill: bool,
    trace: bool,
    bounce: bool,
}

const MAX_PASSES: u32 = 64;

struct Timestamps {
    query_set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    readback: wgpu::Buffer,
    period_ns: f32,
}

/// The ePBR compositor on the caller's device.
pub struct Compositor {
    device: wgpu::Device,
    queue: wgpu::Queue,
    settings: Settings,
    precision: Precision,
    lut: Arc<SplitSumLut>,
    lut_texture: wgpu::Texture,
    burley_texture: wgpu::Texture,
    dummy: wgpu::Texture,
    layouts: HashMap<&'static str, wgpu::BindGroupLayout>,
    pipelines: HashMap<PipelineKey, wgpu::ComputePipeline>,
    intermediate: Option<Intermediate>,
    params: wgpu::Buffer,
    timestamps: Option<Timestamps>,
    dispatched: Vec<&'static str>,
    probe: Option<ProbeTextures>,
    probe_params: wgpu::Buffer,
    dummy_r32: wgpu::Texture,
    dummy_cube: wgpu::Texture,
    nearest: wgpu::Sampler,
}

fn cube_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    texture_entry(binding, wgpu::TextureViewDimension::Cube)
}

fn tex_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    texture_entry(binding, wgpu::TextureViewDimension::D2)
}

/// A non-filterable float texture read by a compute pass.
fn texture_entry(binding: u32, view_dimension: wgpu::TextureViewDimension) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Float { filterable: false },
            view_dimension,
            multisampled: false,
        },
        count: None,
    }
}

fn storage_entry(binding: u32, format: wgpu::TextureFormat) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::StorageTexture {
            access: wgpu::StorageTextureAccess::WriteOnly,
            format,
            view_dimension: wgpu::TextureViewDimension::D2,
        },
        count: None,
    }
}

fn uniform_entry() -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding: 0,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

fn float_texture(device: &wgpu::Device, label: &str, w: u32, h: u32, format: wgpu::TextureFormat) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d { width: w.max(1), height: h.max(1), depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::STORAGE_BINDING
            | wgpu::TextureUsages::TEXTURE_BINDING
            | wgpu::TextureUsages::COPY_SRC
            | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    })
}

/// A pass module with f32 storage and no layer outputs (every pass but the blurs and the
/// layered composite).
fn f32_source(pass: &str) -> String {
    shaders::source(pass, StorageFormat::Rgba32Float, false)
}

/// The blur module: f32 accumulators, or f16 ones for [`Precision::F16Arithmetic`].
fn blur_source(storage: StorageFormat, f16_accumulator: bool) -> String {
    if f16_accumulator {
        shaders::source_f16_accumulator(shaders::GGX_BLUR, storage)
    } else {
        shaders::source(shaders::GGX_BLUR, storage, false)
    }
}

/// The largest value a blur stores into a layer of `storage` (WGSL override `STORE_MAX`):
/// f16's largest finite for f16 layers, else f32's (no clamp, as the CPU reference).
fn store_max(storage: StorageFormat) -> f64 {
    match storage {
        StorageFormat::Rgba16Float => 65504.0,
        StorageFormat::Rgba32Float => f64::from(f32::MAX),
    }
}

fn view(t: &wgpu::Texture) -> wgpu::TextureView {
    t.create_view(&wgpu::TextureViewDescriptor::default())
}

impl Compositor {
    /// A compositor on the caller's device and queue. Builds the split-sum tables (cached
    /// per process) and uploads them; pipelines are built on first use by a frame whose
    /// plan needs them.
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue, settings: Settings) -> Result<Self> {
        Self::with_precision(device, queue, settings, Precision::F32)
    }

    /// As [`Compositor::new`] with the intermediate precision.
    pub fn with_precision(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        settings: Settings,
        precision: Precision,
    ) -> Result<Self> {
        settings.validate()?;
        if precision == Precision::F16Arithmetic && !device.features().contains(wgpu::Features::SHADER_F16) {
            return Err(GpuError::MissingFeature("SHADER_F16 (needed by Precision::F16Arithmetic)"));
        }
        let lut = SplitSumLut::cached(settings.lut);
        let size = lut.settings.size;
        let (rgba, burley) = lut.texels();
        let extent = wgpu::Extent3d { width: size, height: size, depth_or_array_layers: 1 };
        let lut_texture = device.create_texture_with_data(
            queue,
            &wgpu::TextureDescriptor {
                label: Some("epbr split-sum table"),
                size: extent,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::Rgba32Float,
                usage: wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            },
            wgpu::util::TextureDataOrder::LayerMajor,
            bytemuck::cast_slice(&rgba),
        );
        let burley_texture = device.create_texture_with_data(
            queue,
            &wgpu::TextureDescriptor {
                label: Some("epbr Burley table"),
                size: extent,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::R32Float,
                usage: wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            },
            wgpu::util::TextureDataOrder::LayerMajor,
            bytemuck::cast_slice(&burley),
        );
        let dummy = float_texture(device, "epbr unused binding", 1, 1, wgpu::TextureFormat::Rgba32Float);
        let params = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("epbr params"),
            size: std::mem::size_of::<GpuParams>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let timestamps = device.features().contains(wgpu::Features::TIMESTAMP_QUERY).then(|| {
            let count = MAX_PASSES * 2;
            Timestamps {
                query_set: device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("epbr pass timestamps"),
                    ty: wgpu::QueryType::Timestamp,
                    count,
                }),
                resolve: device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("epbr timestamp resolve"),
                    size: count as u64 * 8,
                    usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                    mapped_at_creation: false,
                }),
                readback: device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("epbr timestamp readback"),
                    size: count as u64 * 8,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                }),
                period_ns: queue.get_timestamp_period(),
            }
        });
        let f32s = wgpu::TextureFormat::Rgba32Float;
        let storage = precision.texture_format();
        let mut layouts = HashMap::new();
        let mut layout = |name: &'static str, entries: Vec<wgpu::BindGroupLayoutEntry>| {
            layouts.insert(
                name,
                device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                    label: Some(name),
                    entries: &entries,
                }),
            );
        };
        let r32 = wgpu::TextureFormat::R32Float;
        let mut ssrt =
            vec![uniform_entry(), tex_entry(1), tex_entry(2), tex_entry(3), storage_entry(4, f32s), tex_entry(5)];
        ssrt.extend([tex_entry(9), tex_entry(10), tex_entry(11), tex_entry(18), tex_entry(19)]);
        ssrt.extend([tex_entry(20), tex_entry(21), tex_entry(22)]);
        ssrt.extend([storage_entry(12, f32s), storage_entry(13, f32s), storage_entry(14, f32s)]);
        layout("ssrt", ssrt.clone());
        ssrt.push(tex_entry(6));
        layout("ssrt_hiz", ssrt);
        layout(
            "gather_bounce",
            vec![uniform_entry(), tex_entry(3), storage_entry(4, f32s), tex_entry(15), tex_entry(16), tex_entry(17)],
        );
        layout(
            "probe_import",
            vec![uniform_entry(), tex_entry(1), tex_entry(2), storage_entry(7, f32s), storage_entry(8, r32)],
        );
        layout(
            "probe_import_cube",
            vec![
                uniform_entry(),
                cube_entry(3),
                cube_entry(4),
                wgpu::BindGroupLayoutEntry {
                    binding: 5,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::NonFiltering),
                    count: None,
                },
                storage_entry(7, f32s),
                storage_entry(8, r32),
            ],
        );
        layout("probe_downsample", vec![uniform_entry(), tex_entry(1), storage_entry(7, f32s)]);
        layout("prefilter_probe", vec![uniform_entry(), tex_entry(6), storage_entry(7, f32s)]);
        layout("hiz_base", vec![uniform_entry(), tex_entry(1), tex_entry(2), storage_entry(8, r32)]);
        layout("hiz_level", vec![uniform_entry(), tex_entry(7), storage_entry(8, r32)]);
        layout(
            "footprint",
            vec![
                uniform_entry(),
                tex_entry(1),
                tex_entry(2),
                tex_entry(3),
                tex_entry(4),
                tex_entry(5),
                storage_entry(6, f32s),
                storage_entry(7, f32s),
            ],
        );
        layout(
            "blur",
            vec![
                uniform_entry(),
                tex_entry(1),
                tex_entry(2),
                tex_entry(3),
                tex_entry(4),
                storage_entry(5, storage),
                tex_entry(6),
                tex_entry(7),
                tex_entry(8),
                tex_entry(9),
            ],
        );
        let fill_out = [storage_entry(7, f32s), storage_entry(8, f32s), storage_entry(9, f32s)];
        let mut fill_base = vec![uniform_entry(), tex_entry(1), tex_entry(2), tex_entry(3)];
        fill_base.extend(fill_out);
        layout("fill_pull_base", fill_base);
        let mut fill_level = vec![uniform_entry(), tex_entry(4), tex_entry(5), tex_entry(6)];
        fill_level.extend(fill_out);
        layout("fill_pull", fill_level);
        layout(
            "fill_push",
            vec![uniform_entry(), tex_entry(2), tex_entry(4), tex_entry(5), tex_entry(6), fill_out[0], fill_out[1]],
        );
        let mut composite: Vec<_> = (1..=10).map(tex_entry).collect();
        composite.insert(0, uniform_entry());
        composite.push(storage_entry(11, f32s));
        composite.extend([tex_entry(15), tex_entry(16)]);
        layout("composite", composite.clone());
        composite.extend([storage_entry(12, f32s), storage_entry(13, f32s), storage_entry(14, f32s)]);
        layout("composite_layers", composite);
        Ok(Self {
            device: device.clone(),
            queue: queue.clone(),
            settings,
            precision,
            lut,
            lut_texture,
            burley_texture,
            dummy,
            layouts,
            pipelines: HashMap::new(),
            intermediate: None,
            params,
            timestamps,
            dispatched: Vec::new(),
            probe: None,
            probe_params: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("epbr probe params"),
                size: std::mem::size_of::<GpuParams>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            dummy_r32: float_texture(device, "epbr unused r32 binding", 1, 1, wgpu::TextureFormat::R32Float),
            dummy_cube: device.create_texture(&wgpu::TextureDescriptor {
                label: Some("epbr unused cube binding"),
                size: wgpu::Extent3d { width: 1, height: 1, depth_or_array_layers: 6 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::Rgba32Float,
                usage: wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            }),
            nearest: device.create_sampler(&wgpu::SamplerDescriptor {
                label: Some("epbr probe cube sampler"),
                ..Default::default()
            }),
        })
    }

    /// The settings in use.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The passes dispatched by the last [`Compositor::encode`], in order.
    pub fn dispatched(&self) -> &[&'static str] {
        &self.dispatched
    }

    /// Number of pipelines built so far (only the passes some frame needed).
    pub fn pipelines_built(&self) -> usize {
        self.pipelines.len()
    }

    /// Bytes of GPU memory held by the compositor's own textures and buffers.
    pub fn allocated_bytes(&self) -> u64 {
        let lut = self.lut.settings.size as u64;
        let mut total = lut * lut * (16 + 4) + 16 + std::mem::size_of::<GpuParams>() as u64;
        if let Some(i) = &self.intermediate {
            let px = i.width as u64 * i.height as u64;
            let inter = match i.precision {
                Precision::F32 => 16,
                Precision::F16 | Precision::F16Arithmetic => 8,
            };
            total += px * (16 * 4 + inter * 4) + i.environment.as_ref().map_or(0, |_| px * 16);
            total += i.trace_aux.as_ref().map_or(0, |_| px * 16 * 3) + i.bounce.as_ref().map_or(0, |_| px * 16 * 2);
            // The Hi-Z chain: 4 bytes a texel, 4/3 of level 0 over all mips.
            total += i.hiz.as_ref().map_or(0, |t| t.width() as u64 * t.height() as u64 * 4 * 4 / 3);
            // Pull-push: three RGBA32F chains and two full-resolution RGBA32F images.
            total += i.hole_fill.as_ref().map_or(0, |f| {
                let (w, h) = (f.pyramid_color.width() as u64, f.pyramid_color.height() as u64);
                w * h * 16 * 3 * 4 / 3 + px * 16 * 2
            });
        }
        if self.timestamps.is_some() {
            total += MAX_PASSES as u64 * 2 * 8 * 2;
        }
        if let Some(p) = &self.probe {
            let texels = |t: &wgpu::Texture| {
                (0..t.mip_level_count())
                    .map(|l| ((t.width() >> l).max(1) * (t.height() >> l).max(1)) as u64)
                    .sum::<u64>()
            };
            total += texels(&p.mips) * 16 + texels(&p.prefiltered) * 16 + texels(&p.distance) * 4;
        }
        total
    }

    fn pipeline(&mut self, key: PipelineKey) -> &wgpu::ComputePipeline {
        let device = &self.device;
        let layouts = &self.layouts;
        self.pipelines.entry(key).or_insert_with(|| {
            let (src, entry, layout, label): (String, &str, &str, &str) = match key {
                PipelineKey::TraceMirror { hiz: false, .. } => {
                    (f32_source(shaders::SSRT), "trace_mirror", "ssrt", "ssrt")
                }
                PipelineKey::TraceMirror { hiz: true, .. } => {
                    (f32_source(shaders::SSRT), "trace_mirror_hiz", "ssrt_hiz", "ssrt")
                }
                PipelineKey::BuildHiz => (f32_source(shaders::SSRT), "build_hiz", "hiz_base", "ssrt"),
                PipelineKey::BuildHizLevel => (f32_source(shaders::SSRT), "build_hiz_level", "hiz_level", "ssrt"),
                PipelineKey::Footprint => (f32_source(shaders::FOOTPRINT), "footprint", "footprint", "footprint"),
                PipelineKey::FillPullBase => {
                    (f32_source(shaders::HOLE_FILL), "fill_pull_base", "fill_pull_base", "hole_fill")
                }
                PipelineKey::FillPull => (f32_source(shaders::HOLE_FILL), "fill_pull", "fill_pull", "hole_fill"),
                PipelineKey::FillPush => (f32_source(shaders::HOLE_FILL), "fill_push", "fill_push", "hole_fill"),
                PipelineKey::Blur { horizontal, storage, f16_accumulator, .. } => (
                    blur_source(storage, f16_accumulator),
                    if horizontal { "blur_horizontal" } else { "blur_vertical" },
                    "blur",
                    "ggx_blur",
                ),
                PipelineKey::BlurExact { storage, f16_accumulator, .. } => {
                    (blur_source(storage, f16_accumulator), "blur_exact_2d", "blur", "ggx_blur")
                }
                PipelineKey::Composite { layers } => (
                    shaders::source(shaders::COMPOSITE, StorageFormat::Rgba32Float, layers),
                    "composite",
                    if layers { "composite_layers" } else { "composite" },
                    "composite",
                ),
                PipelineKey::EstimateRadiance => {
                    (f32_source(shaders::COMPOSITE), "estimate_radiance", "composite", "composite")
                }
                PipelineKey::GatherBounce => (f32_source(shaders::SSRT), "gather_bounce", "gather_bounce", "ssrt"),
                PipelineKey::ProbeImport => (f32_source(shaders::PROBE), "probe_import", "probe_import", "probe"),
                PipelineKey::ProbeImportCube => {
                    (f32_source(shaders::PROBE), "probe_import_cube", "probe_import_cube", "probe")
                }
                PipelineKey::ProbeDownsample => {
                    (f32_source(shaders::PROBE), "probe_downsample", "probe_downsample", "probe")
                }
                PipelineKey::PrefilterProbe => {
                    (f32_source(shaders::PROBE), "prefilter_probe", "prefilter_probe", "probe")
                }
                PipelineKey::IrradianceProbe => {
                    (f32_source(shaders::PROBE), "irradiance_probe", "prefilter_probe", "probe")
                }
            };
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            });
            let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(label),
                bind_group_layouts: &[Some(&layouts[layout])],
                immediate_size: 0,
            });
            let constants: Vec<(&str, f64)> = match key {
                PipelineKey::Blur { bilateral, first, edges_missing, hole_fill, f16_accumulator, storage, .. } => vec![
                    ("STORE_MAX", store_max(storage)),
                    ("BILATERAL", f64::from(u8::from(bilateral))),
                    ("FIRST_PASS", f64::from(u8::from(first))),
                    ("EDGES_MISSING", f64::from(u8::from(edges_missing))),
                    ("HOLE_FILL", f64::from(u8::from(hole_fill))),
                    ("F16_ACCUMULATOR", f64::from(u8::from(f16_accumulator))),
                ],
                PipelineKey::BlurExact { bilateral, edges_missing, hole_fill, f16_accumulator, storage } => vec![
                    ("STORE_MAX", store_max(storage)),
                    ("BILATERAL", f64::from(u8::from(bilateral))),
                    ("FIRST_PASS", 1.0),
                    ("EDGES_MISSING", f64::from(u8::from(edges_missing))),
                    ("HOLE_FILL", f64::from(u8::from(hole_fill))),
                    ("F16_ACCUMULATOR", f64::from(u8::from(f16_accumulator))),
                ],
                PipelineKey::TraceMirror { probe, .. } => vec![
                    ("PROBE", f64::from(u8::from(probe.probe))),
                    ("RESHADE", f64::from(u8::from(probe.reshade))),
                    ("PROBE_FILL", f64::from(u8::from(probe.fill))),
                ],
                _ => Vec::new(),
            };
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pipeline_layout),
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions { constants: &constants, ..Default::default() },
                cache: None,
            })
        })
    }

    fn ensure_intermediate(&mut self, width: u32, height: u32, needs: Needs) {
        let Needs {
            environment: needs_environment,
            hiz: needs_hiz,
            hole_fill: needs_hole_fill,
            trace: needs_trace,
            bounce: needs_bounce,
        } = needs;
        let fresh = match &self.intermediate {
            Some(i) => i.width != width || i.height != height || i.precision != self.precision,
            None => true,
        };
        if fresh {
            let d = &self.device;
            let f32s = wgpu::TextureFormat::Rgba32Float;
            let inter = self.precision.texture_format();
            self.intermediate = Some(Intermediate {
                width,
                height,
                precision: self.precision,
                traced: float_texture(d, "epbr traced mirror", width, height, f32s),
                diffuse: float_texture(d, "epbr diffuse radiance", width, height, f32s),
                ellipse_mirror: float_texture(d, "epbr mirror kernels", width, height, f32s),
                ellipse_background: float_texture(d, "epbr background kernels", width, height, f32s),
                temp: float_texture(d, "epbr blur temp", width, height, inter),
                mirror_blurred: float_texture(d, "epbr blurred mirror", width, height, inter),
                background_a: float_texture(d, "epbr blurred background a", width, height, inter),
                background_b: float_texture(d, "epbr blurred background b", width, height, inter),
                environment: None,
                hiz: None,
                hole_fill: None,
                trace_aux: None,
                bounce: None,
            });
        }
        if needs_trace {
            if let Some(i) = self.intermediate.as_mut().filter(|i| i.trace_aux.is_none()) {
                let t = |label| float_texture(&self.device, label, width, height, wgpu::TextureFormat::Rgba32Float);
                i.trace_aux = Some([t("epbr traced hits"), t("epbr traced fallback"), t("epbr probe fill")]);
            }
        }
        if needs_bounce {
            if let Some(i) = self.intermediate.as_mut().filter(|i| i.bounce.is_none()) {
                let t = |label| float_texture(&self.device, label, width, height, wgpu::TextureFormat::Rgba32Float);
                i.bounce = Some([t("epbr bounce radiance"), t("epbr bounce mirror")]);
            }
        }
        if needs_hole_fill {
            if let Some(i) = self.intermediate.as_mut().filter(|i| i.hole_fill.is_none()) {
                // Level 1 over the power-of-two padded extent: mip m holds cells of
                // 2^(m+1) pixels (as epbr_core::reference::fill_pull).
                let (pw, ph) = (width.next_power_of_two(), height.next_power_of_two());
                let levels = epbr_core::reference::fill_levels(width as usize, height as usize, &self.settings) as u32;
                let chain = |label: &str| {
                    self.device.create_texture(&wgpu::TextureDescriptor {
                        label: Some(label),
                        size: wgpu::Extent3d {
                            width: (pw / 2).max(1),
                            height: (ph / 2).max(1),
                            depth_or_array_layers: 1,
                        },
                        mip_level_count: levels,
                        sample_count: 1,
                        dimension: wgpu::TextureDimension::D2,
                        format: wgpu::TextureFormat::Rgba32Float,
                        usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::TEXTURE_BINDING,
                        view_formats: &[],
                    })
                };
                let f32s = wgpu::TextureFormat::Rgba32Float;
                i.hole_fill = Some(HoleFillTextures {
                    pyramid_color: chain("epbr fill pyramid colour"),
                    pyramid_position: chain("epbr fill pyramid position"),
                    pyramid_normal: chain("epbr fill pyramid normal"),
                    fill: float_texture(&self.device, "epbr hole fill", width, height, f32s),
                    fill_position: float_texture(&self.device, "epbr hole fill position", width, height, f32s),
                });
            }
        }
        if needs_hiz {
            if let Some(i) = self.intermediate.as_mut().filter(|i| i.hiz.is_none()) {
                // Power-of-two padding keeps every level-L cell 2^L pixels wide.
                let (pw, ph) = (width.next_power_of_two(), height.next_power_of_two());
                let levels = 32 - pw.max(ph).leading_zeros();
                i.hiz = Some(self.device.create_texture(&wgpu::TextureDescriptor {
                    label: Some("epbr hi-z"),
                    size: wgpu::Extent3d { width: pw, height: ph, depth_or_array_layers: 1 },
                    mip_level_count: levels,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format: wgpu::TextureFormat::R32Float,
                    usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::TEXTURE_BINDING,
                    view_formats: &[],
                }));
            }
        }
        if needs_environment {
            let e = self.settings.environment;
            if let Some(i) = self.intermediate.as_mut().filter(|i| i.environment.is_none()) {
                let tex =
                    float_texture(&self.device, "epbr environment", width, height, wgpu::TextureFormat::Rgba32Float);
                let data: Vec<[f32; 4]> = vec![[e.x, e.y, e.z, 1.0]; (width * height) as usize];
                self.queue.write_texture(
                    tex.as_image_copy(),
                    bytemuck::cast_slice(&data),
                    wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(width * 16),
                        rows_per_image: Some(height),
                    },
                    wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
                );
                i.environment = Some(tex);
            }
        }
    }

    fn bind(&self, layout: &'static str, views: &[(u32, &wgpu::TextureView)]) -> wgpu::BindGroup {
        self.bind_with(&self.params, layout, views, None)
    }

    fn bind_with(
        &self,
        params: &wgpu::Buffer,
        layout: &'static str,
        views: &[(u32, &wgpu::TextureView)],
        sampler: Option<(u32, &wgpu::Sampler)>,
    ) -> wgpu::BindGroup {
        let mut entries = vec![wgpu::BindGroupEntry { binding: 0, resource: params.as_entire_binding() }];
        if let Some((b, s)) = sampler {
            entries.push(wgpu::BindGroupEntry { binding: b, resource: wgpu::BindingResource::Sampler(s) });
        }
        entries.extend(
            views
                .iter()
                .map(|(b, v)| wgpu::BindGroupEntry { binding: *b, resource: wgpu::BindingResource::TextureView(v) }),
        );
        self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(layout),
            layout: &self.layouts[layout],
            entries: &entries,
        })
    }

    fn dispatch(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        key: PipelineKey,
        name: &'static str,
        group: &wgpu::BindGroup,
        w: u32,
        h: u32,
    ) {
        let index = self.dispatched.len() as u32;
        self.pipeline(key);
        let pipeline = &self.pipelines[&key];
        let timestamp_writes =
            self.timestamps.as_ref().filter(|_| index < MAX_PASSES).map(|t| wgpu::ComputePassTimestampWrites {
                query_set: &t.query_set,
                beginning_of_pass_write_index: Some(2 * index),
                end_of_pass_write_index: Some(2 * index + 1),
            });
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(name), timestamp_writes });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, group, &[]);
        pass.dispatch_workgroups(w.div_ceil(8), h.div_ceil(8), 1);
        drop(pass);
        self.dispatched.push(name);
    }

    /// Give the compositor a radiance probe for mirror rays that leave the screen (used by
    /// frames whose `features.probe_given` is set). Records into `encoder`, once per probe:
    /// `probe_import` (or `probe_import_cube`, resampling a cube to a 4S×2S equirect), one
    /// `probe_downsample` per mip and, with `probe.prefilter_levels` > 1, one
    /// `prefilter_probe` per level. Submit it before or with the frames that use the probe;
    /// call again whenever the probe's content changes.
    pub fn set_probe(&mut self, encoder: &mut wgpu::CommandEncoder, probe: &ProbeInput) -> Result<()> {
        self.set_probe_tagged(encoder, probe, 0)
    }

    /// As [`Compositor::set_probe`], remembering `tag` (see [`Compositor::probe_tag`]).
    pub fn set_probe_tagged(&mut self, encoder: &mut wgpu::CommandEncoder, probe: &ProbeInput, tag: u64) -> Result<()> {
        let t = probe.radiance.texture();
        let check = |name: &'static str, t: &wgpu::Texture| -> Result<()> {
            if !t.usage().contains(wgpu::TextureUsages::TEXTURE_BINDING) {
                return Err(GpuError::InvalidTexture { name, reason: "lacks TEXTURE_BINDING usage".into() });
            }
            if !matches!(t.format().sample_type(None, None), Some(wgpu::TextureSampleType::Float { .. })) {
                return Err(GpuError::InvalidTexture {
                    name,
                    reason: format!("format {:?} is not a float format", t.format()),
                });
            }
            if probe.layout == ProbeLayout::Cube && t.depth_or_array_layers() < 6 {
                return Err(GpuError::InvalidTexture { name, reason: "a cube probe needs 6 layers".into() });
            }
            Ok(())
        };
        check("probe radiance", t)?;
        if let Some(d) = probe.distance {
            check("probe distance", d.texture())?;
        }
        if !(probe.max_distance.is_finite() && probe.max_distance >= 0.0) {
            return Err(GpuError::InvalidTexture {
                name: "probe",
                reason: "max_distance must be finite and ≥ 0".into(),
            });
        }
        let (w, h) = match probe.layout {
            ProbeLayout::Equirect => (t.width(), t.height()),
            ProbeLayout::Cube => (4 * t.width(), 2 * t.width()),
        };
        let limit = self.device.limits().max_texture_dimension_2d;
        if w > limit || h > limit {
            return Err(GpuError::LimitsExceeded { what: "probe width", value: w.max(h) as u64, limit: limit as u64 });
        }
        let mip_count = 32 - w.max(h).leading_zeros();
        let levels =
            epbr_core::reference::probe::probe_levels(w as usize, h as usize, self.settings.probe.prefilter_levels)
                as u32;
        let chain = |label: &str, format, mips, usage| {
            self.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
                mip_level_count: mips,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::TEXTURE_BINDING | usage,
                view_formats: &[],
            })
        };
        let f32s = wgpu::TextureFormat::Rgba32Float;
        let mips = chain("epbr probe mips", f32s, mip_count, wgpu::TextureUsages::COPY_SRC);
        let distance = chain("epbr probe distance", wgpu::TextureFormat::R32Float, 1, wgpu::TextureUsages::empty());
        let prefiltered = chain(
            "epbr probe prefiltered",
            f32s,
            levels,
            wgpu::TextureUsages::COPY_DST | wgpu::TextureUsages::COPY_SRC,
        );
        let mut flags = 0;
        if probe.distance.is_some() {
            flags |= params::FLAG_PROBE_DISTANCE;
        }
        let p = GpuParams::new(&self.settings, w, h, 1.0, 0.0, flags, self.lut.settings.size);
        self.queue.write_buffer(&self.probe_params, 0, bytemuck::bytes_of(&p));
        let level_view = |t: &wgpu::Texture, l: u32| {
            t.create_view(&wgpu::TextureViewDescriptor {
                base_mip_level: l,
                mip_level_count: Some(1),
                ..Default::default()
            })
        };
        self.dispatched.clear();
        // Probe passes are not timed: encode() reuses the query slots.
        let timestamps = self.timestamps.take();
        let (m0, dist_view) = (level_view(&mips, 0), view(&distance));
        match probe.layout {
            ProbeLayout::Equirect => {
                let dummy = view(&self.dummy_r32);
                let g = self.bind_with(
                    &self.probe_params,
                    "probe_import",
                    &[(1, probe.radiance), (2, probe.distance.unwrap_or(&dummy)), (7, &m0), (8, &dist_view)],
                    None,
                );
                self.dispatch(encoder, PipelineKey::ProbeImport, "probe_import", &g, w, h);
            }
            ProbeLayout::Cube => {
                let dummy = self.dummy_cube.create_view(&wgpu::TextureViewDescriptor {
                    dimension: Some(wgpu::TextureViewDimension::Cube),
                    ..Default::default()
                });
                let g = self.bind_with(
                    &self.probe_params,
                    "probe_import_cube",
                    &[(3, probe.radiance), (4, probe.distance.unwrap_or(&dummy)), (7, &m0), (8, &dist_view)],
                    Some((5, &self.nearest)),
                );
                self.dispatch(encoder, PipelineKey::ProbeImportCube, "probe_import_cube", &g, w, h);
            }
        }
        for l in 1..mip_count {
            let (src, dst) = (level_view(&mips, l - 1), level_view(&mips, l));
            let g = self.bind_with(&self.probe_params, "probe_downsample", &[(1, &src), (7, &dst)], None);
            self.dispatch(
                encoder,
                PipelineKey::ProbeDownsample,
                "probe_downsample",
                &g,
                (w >> l).max(1),
                (h >> l).max(1),
            );
        }
        encoder.copy_texture_to_texture(
            mips.as_image_copy(),
            prefiltered.as_image_copy(),
            wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        );
        let all_mips = view(&mips);
        for l in 1..levels {
            let dst = level_view(&prefiltered, l);
            let g = self.bind_with(&self.probe_params, "prefilter_probe", &[(6, &all_mips), (7, &dst)], None);
            self.dispatch(
                encoder,
                PipelineKey::PrefilterProbe,
                "prefilter_probe",
                &g,
                (w >> l).max(1),
                (h >> l).max(1),
            );
        }
        let irradiance_mip = (epbr_core::reference::probe::IRRADIANCE_MIP as u32).min(mip_count - 1);
        let (iw, ih) = ((w >> irradiance_mip).max(1), (h >> irradiance_mip).max(1));
        let irradiance = self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("epbr probe irradiance"),
            size: wgpu::Extent3d { width: iw, height: ih, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: f32s,
            usage: wgpu::TextureUsages::STORAGE_BINDING
                | wgpu::TextureUsages::TEXTURE_BINDING
                | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        if self.settings.probe.prefilter_levels > 1 {
            let dst = view(&irradiance);
            let g = self.bind_with(&self.probe_params, "prefilter_probe", &[(6, &all_mips), (7, &dst)], None);
            self.dispatch(encoder, PipelineKey::IrradianceProbe, "irradiance_probe", &g, iw, ih);
        }
        self.timestamps = timestamps;
        let texel = {
            let (du, dv) = (2.0 * std::f32::consts::PI / w as f32, std::f32::consts::PI / h as f32);
            (du * du + dv * dv).sqrt().min(std::f32::consts::PI)
        };
        self.probe = Some(ProbeTextures {
            mips,
            distance,
            prefiltered,
            irradiance,
            has_distance: probe.distance.is_some(),
            max_distance: probe.max_distance,
            start_cos: texel.cos(),
            position: probe.position,
            to_world: probe.to_world,
            tag,
        });
        Ok(())
    }

    /// The tag of the installed probe (`None` without one): lets a caller that switches
    /// between probes skip re-installing the one already there.
    pub fn probe_tag(&self) -> Option<u64> {
        self.probe.as_ref().map(|p| p.tag)
    }

    /// The installed probe's box mips, distance map and prefiltered levels (tests compare
    /// them with `epbr_core::reference::probe`).
    pub fn probe_textures(&self) -> Option<[&wgpu::Texture; 4]> {
        self.probe.as_ref().map(|p| [&p.mips, &p.distance, &p.prefiltered, &p.irradiance])
    }

    /// The last trace's (hit, fallback, prefiltered fill) textures, when a frame traced.
    pub fn trace_textures(&self) -> Option<[&wgpu::Texture; 3]> {
        self.intermediate.as_ref()?.trace_aux.as_ref().map(|a| a.each_ref())
    }

    /// Forget the probe of [`Compositor::set_probe`].
    pub fn clear_probe(&mut self) {
        self.probe = None;
    }

    /// Check the caller's textures before anything is recorded, so a wrong format, usage
    /// or size is a typed error instead of a wgpu validation panic.
    fn validate_textures(frame: &Frame, inputs: &FrameInputs, outputs: &FrameOutputs) -> Result<()> {
        let check_size = |name: &'static str, t: &wgpu::Texture| -> Result<()> {
            if t.width() < frame.width || t.height() < frame.height {
                return Err(GpuError::InvalidTexture {
                    name,
                    reason: format!("is {}x{}, the frame is {}x{}", t.width(), t.height(), frame.width, frame.height),
                });
            }
            Ok(())
        };
        let mut named: Vec<(&'static str, &wgpu::TextureView)> = vec![
            ("albedo", inputs.albedo),
            ("normal", inputs.normal),
            ("depth", inputs.depth),
            ("material", inputs.material),
            ("irradiance", inputs.irradiance),
        ];
        for (name, v) in [
            ("mirror", inputs.mirror),
            ("background", inputs.background),
            ("distances", inputs.distances),
            ("radiance", inputs.radiance),
        ] {
            if let Some(v) = v {
                named.push((name, v));
            }
        }
        for (name, v) in named {
            let t = v.texture();
            check_size(name, t)?;
            if !t.usage().contains(wgpu::TextureUsages::TEXTURE_BINDING) {
                return Err(GpuError::InvalidTexture { name, reason: "lacks TEXTURE_BINDING usage".into() });
            }
            match t.format().sample_type(None, None) {
                Some(wgpu::TextureSampleType::Float { .. }) => {}
                other => {
                    return Err(GpuError::InvalidTexture {
                        name,
                        reason: format!("format {:?} is not a float format (sample type {other:?})", t.format()),
                    })
                }
            }
        }
        let mut outs = vec![("image", outputs.image)];
        if let Some([d, s, t]) = outputs.layers {
            outs.extend([("diffuse layer", d), ("specular layer", s), ("transmission layer", t)]);
        }
        for (name, v) in outs {
            let t = v.texture();
            check_size(name, t)?;
            if t.format() != wgpu::TextureFormat::Rgba32Float {
                return Err(GpuError::InvalidTexture {
                    name,
                    reason: format!("format {:?}, expected Rgba32Float", t.format()),
                });
            }
            if !t.usage().contains(wgpu::TextureUsages::STORAGE_BINDING) {
                return Err(GpuError::InvalidTexture { name, reason: "lacks STORAGE_BINDING usage".into() });
            }
        }
        Ok(())
    }

    /// Record the passes of one frame into `encoder`. Only the passes the frame's plan
    /// needs are built and dispatched. Submit the encoder with your frame.
    pub fn encode(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        frame: &Frame,
        inputs: &FrameInputs,
        outputs: &FrameOutputs,
    ) -> Result<()> {
        let limit = self.device.limits().max_texture_dimension_2d;
        for (what, v) in [("image width", frame.width), ("image height", frame.height)] {
            if v > limit {
                return Err(GpuError::LimitsExceeded { what, value: v as u64, limit: limit as u64 });
            }
        }
        self.dispatched.clear();
        let (w, h) = (frame.width, frame.height);
        if w == 0 || h == 0 {
            return Ok(());
        }
        Self::validate_textures(frame, inputs, outputs)?;
        let plan = Plan::new(frame.features, &self.settings);
        let f = &frame.features;
        if f.mirror_given && inputs.mirror.is_none() {
            return Err(GpuError::MissingInput("mirror (features say it is given)"));
        }
        if f.background_given && inputs.background.is_none() {
            return Err(GpuError::MissingInput("background (features say it is given)"));
        }
        if (f.mirror_distance_given || f.background_distance_given) && inputs.distances.is_none() {
            return Err(GpuError::MissingInput("distances (features say they are given)"));
        }
        if f.emission_given && inputs.emission.is_none() {
            return Err(GpuError::MissingInput("emission (features say it is given)"));
        }
        // The probe is read by a radiance trace, and by a distance-only trace for its
        // distance map.
        let reads_probe = plan.trace_radiance || (plan.trace_distance_only && f.probe_distance_given);
        if f.probe_given && self.probe.is_none() && reads_probe {
            return Err(GpuError::MissingInput("probe (features say it is given: call Compositor::set_probe)"));
        }
        // Transparent pixels with nothing to show through them show the environment.
        let needs_environment = f.transparent_pixels > 0 && inputs.background.is_none() && inputs.radiance.is_none();
        let needs_hiz = plan.runs(Pass::BuildHiz);
        let hole_fill = plan.runs(Pass::FillPush);
        let tracing = plan.trace_radiance || plan.trace_distance_only;
        let needs = Needs {
            environment: needs_environment,
            hiz: needs_hiz,
            hole_fill,
            trace: tracing,
            bounce: plan.bounces > 1,
        };
        self.ensure_intermediate(w, h, needs);

        let mut flags = 0;
        if f.mirror_distance_given {
            flags |= params::FLAG_MIRROR_DISTANCE;
        }
        if f.background_distance_given {
            flags |= params::FLAG_BACKGROUND_DISTANCE;
        }
        if plan.trace_radiance || plan.trace_distance_only {
            flags |= params::FLAG_TRACED_DISTANCE;
        }
        if inputs.background.is_some() {
            flags |= params::FLAG_BACKGROUND_GIVEN;
        }
        if f.emission_given {
            flags |= params::FLAG_EMISSION;
        }
        let probe =
            self.probe.as_ref().filter(|p| f.probe_given && reads_probe && (plan.trace_radiance || p.has_distance));
        if let Some(pr) = probe {
            flags |= params::FLAG_PROBE;
            if pr.has_distance {
                flags |= params::FLAG_PROBE_DISTANCE;
            }
            if plan.trace_radiance && self.settings.probe.prefilter_levels > 1 {
                flags |= params::FLAG_PROBE_FILL;
            }
            if plan.trace_radiance && self.settings.probe.reshade_hits && inputs.radiance.is_none() {
                flags |= params::FLAG_RESHADE;
            }
        }
        let coverage_edges = self.settings.coverage_edges;
        if plan.blur_mirror {
            flags |= match self.settings.coverage_fill {
                epbr_core::settings::CoverageFill::Irradiance => params::FLAG_FILL_IRRADIANCE,
                epbr_core::settings::CoverageFill::LobeIrradiance => params::FLAG_FILL_LOBE,
                _ => 0,
            };
        }
        let mut p =
            GpuParams::new(&self.settings, w, h, frame.focal_px(), frame.max_depth, flags, self.lut.settings.size);
        if let Some(pr) = probe {
            let pf = epbr_core::reference::probe::ProbeFrame::from_transforms(
                frame.camera_to_world,
                pr.position,
                pr.to_world,
            );
            p = p.with_probe(&pf, pr.max_distance, pr.start_cos);
            p.probe_levels = pr.prefiltered.mip_level_count();
        }
        self.queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&p));

        let Some(inter) = self.intermediate.as_ref() else {
            return Err(GpuError::DeviceLost("no intermediate".into()));
        };
        let traced = view(&inter.traced);
        let diffuse = view(&inter.diffuse);
        let ellipse_m = view(&inter.ellipse_mirror);
        let ellipse_b = view(&inter.ellipse_background);
        let temp = view(&inter.temp);
        let mirror_blurred = view(&inter.mirror_blurred);
        let bg = [view(&inter.background_a), view(&inter.background_b)];
        let environment = inter.environment.as_ref().map(view);
        let hiz_texture = if needs_hiz { inter.hiz.clone() } else { None };
        let fill_textures = if hole_fill {
            inter.hole_fill.as_ref().map(|f| {
                (
                    [f.pyramid_color.clone(), f.pyramid_position.clone(), f.pyramid_normal.clone()],
                    view(&f.fill),
                    view(&f.fill_position),
                )
            })
        } else {
            None
        };
        let dummy = view(&self.dummy);
        let dummy_r32 = view(&self.dummy_r32);
        let probe_views =
            probe.map(|pr| (view(&pr.mips), view(&pr.distance), view(&pr.prefiltered), view(&pr.irradiance)));
        let aux = inter.trace_aux.as_ref().map(|a| a.each_ref().map(view));
        let bounce = if plan.bounces > 1 { inter.bounce.as_ref().map(|b| b.each_ref().map(view)) } else { None };
        let emission = inputs.emission.unwrap_or(&dummy);
        let lut = view(&self.lut_texture);
        let burley = view(&self.burley_texture);

        // Radiance for SSRT: given, else the diffuse layer (computed only when tracing
        // radiance; a distance-only trace ignores it).
        if plan.trace_radiance || plan.trace_distance_only {
            let radiance_view = match (inputs.radiance, plan.trace_radiance) {
                (Some(r), _) => r,
                (None, false) => inputs.mirror.unwrap_or(&dummy),
                (None, true) => {
                    let g = self.bind(
                        "composite",
                        &[
                            (1, inputs.albedo),
                            (2, inputs.normal),
                            (3, inputs.depth),
                            (4, inputs.material),
                            (5, inputs.irradiance),
                            (6, &dummy),
                            (7, inputs.background.or(environment.as_ref()).unwrap_or(&dummy)),
                            (8, inputs.background.unwrap_or(&dummy)),
                            (9, &lut),
                            (10, &burley),
                            (11, &diffuse),
                            (15, emission),
                            (16, &dummy),
                        ],
                    );
                    self.dispatch(encoder, PipelineKey::EstimateRadiance, "estimate_radiance", &g, w, h);
                    &diffuse
                }
            };
            let Some(aux) = aux.as_ref() else {
                return Err(GpuError::DeviceLost("no trace outputs".into()));
            };
            let (probe_mips, probe_distance, probe_prefiltered, probe_irradiance) = match &probe_views {
                Some((m, d, p, i)) => (m, d, p, i),
                None => (&dummy, &dummy_r32, &dummy, &dummy),
            };
            let trace_views: Vec<(u32, &wgpu::TextureView)> = vec![
                (1, inputs.depth),
                (2, inputs.normal),
                (3, radiance_view),
                (4, &traced),
                (5, inputs.irradiance),
                (9, probe_mips),
                (10, probe_distance),
                (11, probe_prefiltered),
                (12, &aux[0]),
                (13, &aux[1]),
                (14, &aux[2]),
                (18, inputs.material),
                (19, probe_irradiance),
                (20, inputs.albedo),
                (21, &lut),
                (22, &burley),
            ];
            if let Some(hiz) = hiz_texture.as_ref() {
                // Level 0 covers the padded power-of-two extent (padding = +∞).
                let level_view = |l: u32| {
                    hiz.create_view(&wgpu::TextureViewDescriptor {
                        base_mip_level: l,
                        mip_level_count: Some(1),
                        ..Default::default()
                    })
                };
                let v0 = level_view(0);
                let g = self.bind("hiz_base", &[(1, inputs.depth), (2, inputs.normal), (8, &v0)]);
                self.dispatch(encoder, PipelineKey::BuildHiz, "build_hiz", &g, hiz.width(), hiz.height());
                for l in 1..hiz.mip_level_count() {
                    let (src, dst) = (level_view(l - 1), level_view(l));
                    let g = self.bind("hiz_level", &[(7, &src), (8, &dst)]);
                    let (lw, lh) = ((hiz.width() >> l).max(1), (hiz.height() >> l).max(1));
                    self.dispatch(encoder, PipelineKey::BuildHizLevel, "build_hiz_level", &g, lw, lh);
                }
                let all = view(hiz);
                let mut views = trace_views.clone();
                views.push((6, &all));
                let g = self.bind("ssrt_hiz", &views);
                let key = PipelineKey::TraceMirror { hiz: true, probe: ProbeVariant::of_flags(flags) };
                self.dispatch(encoder, key, "trace_mirror", &g, w, h);
            } else {
                let g = self.bind("ssrt", &trace_views);
                let key = PipelineKey::TraceMirror { hiz: false, probe: ProbeVariant::of_flags(flags) };
                self.dispatch(encoder, key, "trace_mirror", &g, w, h);
            }
        }
        let mirror_src: &wgpu::TextureView = match inputs.mirror {
            Some(m) if !plan.trace_radiance => m,
            _ => &traced,
        };
        if plan.runs(Pass::Footprint) {
            let g = self.bind(
                "footprint",
                &[
                    (1, inputs.depth),
                    (2, inputs.normal),
                    (3, inputs.material),
                    (4, inputs.distances.unwrap_or(&dummy)),
                    (5, if flags & params::FLAG_TRACED_DISTANCE != 0 { &traced } else { &dummy }),
                    (6, &ellipse_m),
                    (7, &ellipse_b),
                ],
            );
            self.dispatch(encoder, PipelineKey::Footprint, "footprint", &g, w, h);
        }
        let run_fill = |this: &mut Self, encoder: &mut wgpu::CommandEncoder, mirror_src: &wgpu::TextureView| {
            if let Some((chains, fill, fill_position)) = fill_textures.as_ref() {
                let level_views = |l: u32| {
                    chains.each_ref().map(|t| {
                        t.create_view(&wgpu::TextureViewDescriptor {
                            base_mip_level: l,
                            mip_level_count: Some(1),
                            ..Default::default()
                        })
                    })
                };
                let [c0, p0, n0] = level_views(0);
                let g = this.bind(
                    "fill_pull_base",
                    &[(1, mirror_src), (2, inputs.depth), (3, inputs.normal), (7, &c0), (8, &p0), (9, &n0)],
                );
                let (cw, ch) = (chains[0].width(), chains[0].height());
                this.dispatch(encoder, PipelineKey::FillPullBase, "fill_pull_base", &g, cw, ch);
                for l in 1..chains[0].mip_level_count() {
                    let [cb, pb, nb] = level_views(l - 1);
                    let [cl, pl, nl] = level_views(l);
                    let g = this.bind("fill_pull", &[(4, &cb), (5, &pb), (6, &nb), (7, &cl), (8, &pl), (9, &nl)]);
                    this.dispatch(encoder, PipelineKey::FillPull, "fill_pull", &g, (cw >> l).max(1), (ch >> l).max(1));
                }
                let [ca, pa, na] = chains.each_ref().map(view);
                let g = this.bind(
                    "fill_push",
                    &[(2, inputs.depth), (4, &ca), (5, &pa), (6, &na), (7, fill), (8, fill_position)],
                );
                this.dispatch(encoder, PipelineKey::FillPush, "fill_push", &g, w, h);
            }
        };
        run_fill(self, encoder, mirror_src);
        let storage = self.precision.storage();
        let f16_accumulator = self.precision == Precision::F16Arithmetic;
        let exact = self.settings.kernel_mode == epbr_core::settings::KernelMode::Exact2d;
        let blur_pair = |this: &mut Self,
                         encoder: &mut wgpu::CommandEncoder,
                         src: &wgpu::TextureView,
                         dst: &wgpu::TextureView,
                         ellipse: &wgpu::TextureView,
                         bilateral: bool| {
            // Vertical first: see epbr_core::reference::convolve. Only the mirror blur
            // counts off-image taps as missing coverage (as the reference).
            let edges_missing = bilateral && coverage_edges;
            // Only the mirror blur fills holes (the background has no bilateral weights).
            let fill = fill_textures.as_ref().filter(|_| bilateral);
            let hole_fill = fill.is_some();
            let (fill_view, fill_position_view) = fill.map_or((&dummy, &dummy), |f| (&f.1, &f.2));
            let views = |src, dst| {
                [
                    (1, src),
                    (2, ellipse),
                    (3, inputs.depth),
                    (4, inputs.normal),
                    (5, dst),
                    (6, fill_view),
                    (7, fill_position_view),
                    (8, inputs.irradiance),
                    (9, inputs.material),
                ]
            };
            if exact {
                let g = this.bind("blur", &views(src, dst));
                // f16 sums over (2R+1)² taps lose ~1e-2 (measured p99.9 8.8e-3 at R = 16):
                // the exact kernel keeps f32 accumulators in every precision.
                let key =
                    PipelineKey::BlurExact { bilateral, edges_missing, hole_fill, storage, f16_accumulator: false };
                this.dispatch(encoder, key, "blur_exact_2d", &g, w, h);
                return;
            }
            let g = this.bind("blur", &views(src, &temp));
            let key = PipelineKey::Blur {
                horizontal: false,
                bilateral,
                first: true,
                edges_missing,
                hole_fill,
                storage,
                f16_accumulator,
            };
            this.dispatch(encoder, key, "blur_vertical", &g, w, h);
            let g = this.bind("blur", &views(&temp, dst));
            let key = PipelineKey::Blur {
                horizontal: true,
                bilateral,
                first: false,
                edges_missing,
                hole_fill,
                storage,
                f16_accumulator,
            };
            this.dispatch(encoder, key, "blur_horizontal", &g, w, h);
        };
        let background_src: &wgpu::TextureView =
            inputs.background.or(inputs.radiance).or(environment.as_ref()).unwrap_or(&dummy);
        let mut background_final = background_src;
        for k in 0..plan.background_blurs {
            blur_pair(self, encoder, background_final, &bg[k % 2], &ellipse_b, false);
            background_final = &bg[k % 2];
        }
        let fill_view = match (&aux, flags & params::FLAG_PROBE_FILL != 0) {
            (Some(a), true) => &a[2],
            _ => &dummy,
        };
        fn composite_views<'v>(
            common: &[(u32, &'v wgpu::TextureView)],
            mirror: &'v wgpu::TextureView,
            out: &'v wgpu::TextureView,
        ) -> Vec<(u32, &'v wgpu::TextureView)> {
            let mut v = common.to_vec();
            v.extend([(6, mirror), (11, out)]);
            v
        }
        let common_views: Vec<(u32, &wgpu::TextureView)> = vec![
            (1, inputs.albedo),
            (2, inputs.normal),
            (3, inputs.depth),
            (4, inputs.material),
            (5, inputs.irradiance),
            (7, background_final),
            (8, inputs.background.unwrap_or(&dummy)),
            (9, &lut),
            (10, &burley),
            (15, emission),
            (16, fill_view),
        ];
        // Bounce b ≥ 2 re-gathers bounce b−1's composite at the traced hits (the geometry,
        // and so the hits, do not change), then blurs and composites again.
        let mut mirror_now: &wgpu::TextureView = mirror_src;
        for b in 1..=plan.bounces {
            if b > 1 {
                let Some([radiance_prev, mirror_next]) = bounce.as_ref() else {
                    return Err(GpuError::DeviceLost("no bounce textures".into()));
                };
                let Some(a) = aux.as_ref() else {
                    return Err(GpuError::DeviceLost("no trace outputs".into()));
                };
                let g = self.bind(
                    "gather_bounce",
                    &[(3, radiance_prev), (4, mirror_next), (15, &traced), (16, &a[0]), (17, &a[1])],
                );
                self.dispatch(encoder, PipelineKey::GatherBounce, "gather_bounce", &g, w, h);
                mirror_now = mirror_next;
                run_fill(self, encoder, mirror_now);
            }
            let mirror_final: &wgpu::TextureView = if plan.blur_mirror {
                blur_pair(self, encoder, mirror_now, &mirror_blurred, &ellipse_m, true);
                &mirror_blurred
            } else {
                mirror_now
            };
            if b < plan.bounces {
                let Some([radiance_prev, _]) = bounce.as_ref() else {
                    return Err(GpuError::DeviceLost("no bounce textures".into()));
                };
                let g = self.bind("composite", &composite_views(&common_views, mirror_final, radiance_prev));
                self.dispatch(encoder, PipelineKey::Composite { layers: false }, "composite", &g, w, h);
                continue;
            }
            let mut views = composite_views(&common_views, mirror_final, outputs.image);
            let layers = outputs.layers.is_some();
            if let Some([d, s, t]) = outputs.layers {
                views.extend([(12, d), (13, s), (14, t)]);
            }
            let g = self.bind(if layers { "composite_layers" } else { "composite" }, &views);
            self.dispatch(encoder, PipelineKey::Composite { layers }, "composite", &g, w, h);
        }
        if let Some(t) = &self.timestamps {
            let n = self.dispatched.len().min(MAX_PASSES as usize) as u32 * 2;
            encoder.resolve_query_set(&t.query_set, 0..n, &t.resolve, 0);
            encoder.copy_buffer_to_buffer(&t.resolve, 0, &t.readback, 0, n as u64 * 8);
        }
        Ok(())
    }

    /// GPU time per pass of the last submitted frame (waits for the GPU). Empty when the
    /// device lacks `TIMESTAMP_QUERY`.
    pub fn read_timings(&self) -> Result<Vec<PassTiming>> {
        let Some(t) = &self.timestamps else { return Ok(Vec::new()) };
        let n = self.dispatched.len().min(MAX_PASSES as usize);
        if n == 0 {
            return Ok(Vec::new());
        }
        let slice = t.readback.slice(0..n as u64 * 16);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| GpuError::DeviceLost(e.to_string()))?;
        rx.recv().map_err(|e| GpuError::DeviceLost(e.to_string()))?.map_err(|e| GpuError::DeviceLost(e.to_string()))?;
        let ticks: Vec<u64> = {
            let range = slice.get_mapped_range().map_err(|e| GpuError::DeviceLost(e.to_string()))?;
            bytemuck::cast_slice(&range).to_vec()
        };
        t.readback.unmap();
        Ok(self
            .dispatched
            .iter()
            .take(n)
            .enumerate()
            .map(|(k, name)| PassTiming {
                pass: name,
                ms: ticks[2 * k + 1].saturating_sub(ticks[2 * k]) as f64 * t.period_ns as f64 * 1e-6,
            })
            .collect())
    }
}
