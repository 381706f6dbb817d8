//! The compositor: pipelines built for the passes a scene needs, resources reused across
//! frames of the same size, passes recorded into the caller's command encoder.

use crate::error::{GpuError, Result};
use crate::params::{self, GpuParams};
use crate::reflect;
use crate::shaders::{self, StorageFormat};
use epbr_core::lut::SplitSumLut;
use epbr_core::plan::{Pass, Plan, SceneFeatures};
use epbr_core::Settings;
use std::collections::HashMap;
use std::sync::Arc;
use wgpu::util::DeviceExt;

/// Precision of intermediate layers (blurred mirror and background).
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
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
    /// The intermediate precision of a settings preset.
    pub fn of_preset(preset: epbr_core::settings::Preset) -> Self {
        if preset.f16_layers() {
            Precision::F16
        } else {
            Precision::F32
        }
    }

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
    /// (roughness, metallic, transparency, coverage): the alpha is read only when
    /// `features.coverage_given` (the fraction of the pixel its surface covers).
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
    TailPullBase {
        bilateral: bool,
    },
    TailPull {
        bilateral: bool,
    },
    BlurTail {
        bilateral: bool,
        bilinear: bool,
        exact: bool,
        edges_missing: bool,
        storage: StorageFormat,
    },
    EstimateRadiance,
    GatherBounce,
    ProbeImport,
    ProbeImportCube,
    ProbeDownsample,
    PrefilterProbe,
    IrradianceProbe,
}

impl PipelineKey {
    /// The WGSL entry point: also the dispatch's name and the timestamp's.
    fn entry(self) -> &'static str {
        match self {
            PipelineKey::TraceMirror { hiz: false, .. } => "trace_mirror",
            PipelineKey::TraceMirror { hiz: true, .. } => "trace_mirror_hiz",
            PipelineKey::BuildHiz => "build_hiz",
            PipelineKey::BuildHizLevel => "build_hiz_level",
            PipelineKey::Footprint => "footprint",
            PipelineKey::FillPullBase => "fill_pull_base",
            PipelineKey::FillPull => "fill_pull",
            PipelineKey::FillPush => "fill_push",
            PipelineKey::Blur { horizontal: true, .. } => "blur_horizontal",
            PipelineKey::Blur { horizontal: false, .. } => "blur_vertical",
            PipelineKey::BlurExact { .. } => "blur_exact_2d",
            PipelineKey::Composite { .. } => "composite",
            PipelineKey::TailPullBase { .. } => "tail_pull_base",
            PipelineKey::TailPull { .. } => "tail_pull",
            PipelineKey::BlurTail { .. } => "blur_tail",
            PipelineKey::EstimateRadiance => "estimate_radiance",
            PipelineKey::GatherBounce => "gather_bounce",
            PipelineKey::ProbeImport => "probe_import",
            PipelineKey::ProbeImportCube => "probe_import_cube",
            PipelineKey::ProbeDownsample => "probe_downsample",
            PipelineKey::PrefilterProbe => "prefilter_probe",
            PipelineKey::IrradianceProbe => "irradiance_probe",
        }
    }

    /// The plan step this dispatch belongs to (`None`: the probe's import, recorded by
    /// `set_probe` and not planned per frame).
    fn pass(self) -> Option<Pass> {
        Some(match self {
            PipelineKey::TraceMirror { .. } => Pass::TraceMirror,
            PipelineKey::BuildHiz | PipelineKey::BuildHizLevel => Pass::BuildHiz,
            PipelineKey::Footprint => Pass::Footprint,
            PipelineKey::FillPullBase | PipelineKey::FillPull => Pass::FillPull,
            PipelineKey::FillPush => Pass::FillPush,
            PipelineKey::Blur { horizontal: true, bilateral: true, .. } => Pass::BlurMirrorHorizontal,
            PipelineKey::Blur { horizontal: false, bilateral: true, .. } => Pass::BlurMirrorVertical,
            PipelineKey::Blur { horizontal: true, bilateral: false, .. } => Pass::BlurBackgroundHorizontal,
            PipelineKey::Blur { horizontal: false, bilateral: false, .. } => Pass::BlurBackgroundVertical,
            PipelineKey::BlurExact { bilateral: true, .. } => Pass::BlurMirrorExact2d,
            PipelineKey::BlurExact { bilateral: false, .. } => Pass::BlurBackgroundExact2d,
            PipelineKey::Composite { .. } => Pass::Composite,
            PipelineKey::TailPullBase { bilateral: true } | PipelineKey::TailPull { bilateral: true } => Pass::TailPull,
            PipelineKey::TailPullBase { bilateral: false } | PipelineKey::TailPull { bilateral: false } => {
                Pass::TailPullBackground
            }
            PipelineKey::BlurTail { bilateral: true, .. } => Pass::BlurMirrorTail,
            PipelineKey::BlurTail { bilateral: false, .. } => Pass::BlurBackgroundTail,
            PipelineKey::EstimateRadiance => Pass::EstimateRadiance,
            PipelineKey::GatherBounce => Pass::GatherBounce,
            PipelineKey::ProbeDownsample => Pass::ProbeDownsample,
            PipelineKey::PrefilterProbe | PipelineKey::IrradianceProbe => Pass::PrefilterProbe,
            PipelineKey::ProbeImport | PipelineKey::ProbeImportCube => return None,
        })
    }

    /// The shader module (variant switches resolved).
    fn source(self) -> String {
        match self {
            PipelineKey::TraceMirror { .. }
            | PipelineKey::BuildHiz
            | PipelineKey::BuildHizLevel
            | PipelineKey::GatherBounce => f32_source(shaders::SSRT),
            PipelineKey::Footprint => f32_source(shaders::FOOTPRINT),
            PipelineKey::FillPullBase | PipelineKey::FillPull | PipelineKey::FillPush => f32_source(shaders::HOLE_FILL),
            PipelineKey::Blur { storage, f16_accumulator, .. }
            | PipelineKey::BlurExact { storage, f16_accumulator, .. } => blur_source(storage, f16_accumulator),
            PipelineKey::Composite { layers } => {
                shaders::source(shaders::COMPOSITE, StorageFormat::Rgba32Float, layers)
            }
            PipelineKey::EstimateRadiance => f32_source(shaders::COMPOSITE),
            PipelineKey::TailPullBase { .. } | PipelineKey::TailPull { .. } => f32_source(shaders::TAIL),
            PipelineKey::BlurTail { storage, .. } => shaders::source(shaders::TAIL, storage, false),
            PipelineKey::ProbeImport
            | PipelineKey::ProbeImportCube
            | PipelineKey::ProbeDownsample
            | PipelineKey::PrefilterProbe
            | PipelineKey::IrradianceProbe => f32_source(shaders::PROBE),
        }
    }

    /// The WGSL override values of this specialization.
    fn constants(self) -> Vec<(&'static str, f64)> {
        let b = |v: bool| f64::from(u8::from(v));
        match self {
            PipelineKey::Blur { bilateral, first, edges_missing, hole_fill, f16_accumulator, storage, .. } => vec![
                ("STORE_MAX", store_max(storage)),
                ("BILATERAL", b(bilateral)),
                ("FIRST_PASS", b(first)),
                ("EDGES_MISSING", b(edges_missing)),
                ("HOLE_FILL", b(hole_fill)),
                ("F16_ACCUMULATOR", b(f16_accumulator)),
            ],
            PipelineKey::BlurExact { bilateral, edges_missing, hole_fill, f16_accumulator, storage } => vec![
                ("STORE_MAX", store_max(storage)),
                ("BILATERAL", b(bilateral)),
                ("FIRST_PASS", 1.0),
                ("EDGES_MISSING", b(edges_missing)),
                ("HOLE_FILL", b(hole_fill)),
                ("F16_ACCUMULATOR", b(f16_accumulator)),
            ],
            PipelineKey::TraceMirror { probe, .. } => {
                vec![("PROBE", b(probe.probe)), ("RESHADE", b(probe.reshade)), ("PROBE_FILL", b(probe.fill))]
            }
            PipelineKey::BlurTail { bilateral, bilinear, exact, edges_missing, storage } => vec![
                ("STORE_MAX", store_max(storage)),
                ("BILATERAL", b(bilateral)),
                ("BILINEAR", b(bilinear)),
                ("EXACT_CORE", b(exact)),
                ("EDGES_MISSING", b(edges_missing)),
            ],
            PipelineKey::TailPullBase { bilateral } | PipelineKey::TailPull { bilateral } => {
                vec![("BILATERAL", b(bilateral))]
            }
            _ => Vec::new(),
        }
    }
}

/// A built pipeline with the bind-group layout reflected from its entry point.
struct Built {
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    bindings: reflect::EntryBindings,
}

/// Which uniform block a pass reads.
#[derive(Clone, Copy)]
enum Uniforms {
    /// The frame's parameters.
    Frame,
    /// The probe's (`set_probe`).
    Probe,
}

/// The GPU work size of a pass (one invocation per texel of a `width × height` target).
#[derive(Clone, Copy)]
struct Size(u32, u32);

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
    /// The third background buffer, for the background's tail (its source, its core and
    /// its output are three textures).
    background_c: Option<wgpu::Texture>,
    environment: Option<wgpu::Texture>,
    hiz: Option<wgpu::Texture>,
    hole_fill: Option<HoleFillTextures>,
    /// (hit, fallback, prefiltered fill) of `trace_mirror`.
    trace_aux: Option<[wgpu::Texture; 3]>,
    /// (previous bounce's composite, next bounce's mirror) for `gather_bounce`.
    bounce: Option<[wgpu::Texture; 2]>,
    /// The tail's pyramid (colour, position, normal; mip m = level m + 1) and its output.
    tail: Option<([wgpu::Texture; 3], wgpu::Texture)>,
}

/// Pull-push hole filling: the farther-surface pyramid (mip m = level m+1) and the
/// per-pixel fill.
struct HoleFillTextures {
    /// Colour, position, normal.
    pyramid: [wgpu::Texture; 3],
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
    tail: bool,
    background_tail: bool,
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
    pipelines: HashMap<PipelineKey, Built>,
    intermediate: Option<Intermediate>,
    params: wgpu::Buffer,
    timestamps: Option<Timestamps>,
    dispatched: Vec<&'static str>,
    dispatched_passes: Vec<Option<Pass>>,
    /// Record only this many dispatches a frame (`set_dispatch_limit`).
    dispatch_limit: Option<usize>,
    probe: Option<ProbeTextures>,
    probe_params: wgpu::Buffer,
    dummy_r32: wgpu::Texture,
    dummy_cube: wgpu::Texture,
    nearest: wgpu::Sampler,
}

/// The three RGBA32F mip chains (colour, position, normal) of a pyramid over the
/// power-of-two padded frame: level 1 at mip 0, so mip m holds cells of 2^(m+1) pixels (as
/// epbr_core::reference::fill_pull and tail_pull). `what` names them for debuggers.
fn pyramid_chains(device: &wgpu::Device, what: &str, width: u32, height: u32, levels: u32) -> [wgpu::Texture; 3] {
    let (pw, ph) = (width.next_power_of_two(), height.next_power_of_two());
    ["colour", "position", "normal"].map(|part| {
        device.create_texture(&wgpu::TextureDescriptor {
            label: Some(&format!("epbr {what} pyramid {part}")),
            size: wgpu::Extent3d { width: (pw / 2).max(1), height: (ph / 2).max(1), depth_or_array_layers: 1 },
            mip_level_count: levels.max(1),
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba32Float,
            usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        })
    })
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

/// The hole-fill pyramid chains and the per-pixel fill of one frame.
struct FillViews {
    chains: [wgpu::Texture; 3],
    fill: wgpu::TextureView,
    fill_position: wgpu::TextureView,
}

/// Views of one frame's intermediates. They are owned, so that they keep the textures
/// alive without borrowing the compositor while passes are recorded.
struct FrameViews {
    traced: wgpu::TextureView,
    diffuse: wgpu::TextureView,
    ellipse_mirror: wgpu::TextureView,
    ellipse_background: wgpu::TextureView,
    temp: wgpu::TextureView,
    mirror_blurred: wgpu::TextureView,
    background: [wgpu::TextureView; 3],
    environment: Option<wgpu::TextureView>,
    hiz: Option<wgpu::Texture>,
    fill: Option<FillViews>,
    /// (hit, fallback, prefiltered fill) of `trace_mirror`.
    aux: Option<[wgpu::TextureView; 3]>,
    /// (previous bounce's composite, next bounce's mirror).
    bounce: Option<[wgpu::TextureView; 2]>,
    /// The tail's pyramid chains and the tail pass's output.
    tail: Option<([wgpu::Texture; 3], wgpu::TextureView)>,
    /// The probe's (mips, distance, prefiltered, irradiance), or unused bindings.
    probe: [wgpu::TextureView; 4],
    lut: wgpu::TextureView,
    burley: wgpu::TextureView,
    dummy: wgpu::TextureView,
}

/// Where the mirror layer that the next pass reads is.
#[derive(Clone, Copy)]
enum MirrorAt {
    /// The caller's `mirror` texture.
    Input,
    /// The traced mirror.
    Traced,
    /// The mirror gathered for the next bounce.
    BounceNext,
    /// The blurred mirror.
    Blurred,
    /// The blurred mirror with its tail.
    Tail,
}

/// Where the background layer that the next pass reads is.
#[derive(Clone, Copy, PartialEq)]
enum BackgroundAt {
    /// Unblurred: the given background, else the radiance, else the environment.
    Source,
    /// Blurred into `FrameViews::background[k]`.
    Blurred(usize),
}

/// Which blur entry point.
#[derive(Clone, Copy)]
enum BlurPass {
    Vertical,
    Horizontal,
    Exact2d,
}

/// What every pass of one frame reads.
struct FramePass<'a> {
    inputs: &'a FrameInputs<'a>,
    fv: &'a FrameViews,
    size: Size,
    flags: u32,
    coverage_edges: bool,
}

impl<'a> FramePass<'a> {
    fn mirror(&self, at: MirrorAt) -> &'a wgpu::TextureView {
        match at {
            MirrorAt::Input => self.inputs.mirror.unwrap_or(&self.fv.dummy),
            MirrorAt::Traced => &self.fv.traced,
            MirrorAt::BounceNext => self.fv.bounce.as_ref().map_or(&self.fv.dummy, |b| &b[1]),
            MirrorAt::Blurred => &self.fv.mirror_blurred,
            MirrorAt::Tail => self.fv.tail.as_ref().map_or(&self.fv.dummy, |t| &t.1),
        }
    }

    fn background(&self, at: BackgroundAt) -> &'a wgpu::TextureView {
        match at {
            BackgroundAt::Source => self
                .inputs
                .background
                .or(self.inputs.radiance)
                .or(self.fv.environment.as_ref())
                .unwrap_or(&self.fv.dummy),
            BackgroundAt::Blurred(k) => &self.fv.background[k],
        }
    }

    /// The bindings of `composite.wgsl` (`composite`, `estimate_radiance`).
    fn composite_resources(
        &self,
        background: BackgroundAt,
        mirror: &'a wgpu::TextureView,
        out: &'a wgpu::TextureView,
    ) -> Vec<(&'static str, &'a wgpu::TextureView)> {
        let (inputs, fv) = (self.inputs, self.fv);
        let probe_fill = match (&fv.aux, self.flags & params::FLAG_PROBE_FILL != 0) {
            (Some(a), true) => &a[2],
            _ => &fv.dummy,
        };
        let background = self.background(background);
        vec![
            ("albedo_tex", inputs.albedo),
            ("normal_tex", inputs.normal),
            ("depth_tex", inputs.depth),
            ("material_tex", inputs.material),
            ("irradiance_tex", inputs.irradiance),
            ("mirror_tex", mirror),
            ("background_tex", background),
            ("sky_tex", inputs.background.unwrap_or(&fv.dummy)),
            ("lut_tex", &fv.lut),
            ("burley_tex", &fv.burley),
            ("image_out", out),
            ("emission_tex", inputs.emission.unwrap_or(&fv.dummy)),
            ("probe_fill_tex", probe_fill),
        ]
    }
}

fn mip_view(t: &wgpu::Texture, level: u32) -> wgpu::TextureView {
    t.create_view(&wgpu::TextureViewDescriptor {
        base_mip_level: level,
        mip_level_count: Some(1),
        ..Default::default()
    })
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
        Ok(Self {
            device: device.clone(),
            queue: queue.clone(),
            settings,
            precision,
            lut,
            lut_texture,
            burley_texture,
            dummy,
            pipelines: HashMap::new(),
            intermediate: None,
            params,
            timestamps,
            dispatched: Vec::new(),
            dispatched_passes: Vec::new(),
            dispatch_limit: None,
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

    /// Record only the first `limit` dispatches of each frame (`None`, the default: all).
    /// For profiling where timestamps do not time passes (software adapters): the wall
    /// time of a frame cut after pass k, less that of one cut after pass k − 1, is pass
    /// k's (`epbr-bench`). A cut frame's outputs are incomplete.
    pub fn set_dispatch_limit(&mut self, limit: Option<usize>) {
        self.dispatch_limit = limit;
    }

    /// The passes dispatched by the last [`Compositor::encode`], in order.
    pub fn dispatched(&self) -> &[&'static str] {
        &self.dispatched
    }

    /// The plan step of each pass dispatched by the last [`Compositor::encode`] (one entry
    /// per dispatch, parallel to [`Compositor::dispatched`]; `None` for the probe import).
    pub fn dispatched_passes(&self) -> &[Option<Pass>] {
        &self.dispatched_passes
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
            // The tail: three RGBA32F chains of level 1 and below, its output layer.
            total += i.tail.as_ref().map_or(0, |(c, _)| {
                let (w, h) = (c[0].width() as u64, c[0].height() as u64);
                w * h * 16 * 3 * 4 / 3 + px * inter
            });
            // Pull-push: three RGBA32F chains and two full-resolution RGBA32F images.
            total += i.hole_fill.as_ref().map_or(0, |f| {
                let (w, h) = (f.pyramid[0].width() as u64, f.pyramid[0].height() as u64);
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

    /// The pipeline of `key`, built on first use with the bind-group layout that naga
    /// reflects from its entry point.
    fn pipeline(&mut self, key: PipelineKey) -> Result<&Built> {
        if !self.pipelines.contains_key(&key) {
            let (src, entry) = (key.source(), key.entry());
            let bindings = reflect::entry_point_bindings(&src, entry)?;
            let entries: Vec<_> = bindings.used.iter().map(reflect::Binding::layout_entry).collect();
            let layout = self
                .device
                .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some(entry), entries: &entries });
            let module = self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(entry),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            });
            let pipeline_layout = self.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(entry),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
            let constants = key.constants();
            let pipeline = self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pipeline_layout),
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions { constants: &constants, ..Default::default() },
                cache: None,
            });
            self.pipelines.insert(key, Built { pipeline, layout, bindings });
        }
        Ok(&self.pipelines[&key])
    }

    fn ensure_intermediate(&mut self, width: u32, height: u32, needs: Needs) {
        let Needs {
            environment: needs_environment,
            hiz: needs_hiz,
            hole_fill: needs_hole_fill,
            trace: needs_trace,
            bounce: needs_bounce,
            tail: needs_tail,
            background_tail: needs_background_tail,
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
                background_c: None,
                environment: None,
                hiz: None,
                hole_fill: None,
                trace_aux: None,
                bounce: None,
                tail: None,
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
                let levels = epbr_core::reference::fill_levels(width as usize, height as usize, &self.settings) as u32;
                let f32s = wgpu::TextureFormat::Rgba32Float;
                i.hole_fill = Some(HoleFillTextures {
                    pyramid: pyramid_chains(&self.device, "fill", width, height, levels),
                    fill: float_texture(&self.device, "epbr hole fill", width, height, f32s),
                    fill_position: float_texture(&self.device, "epbr hole fill position", width, height, f32s),
                });
            }
        }
        if needs_tail {
            if let Some(i) = self.intermediate.as_mut().filter(|i| i.tail.is_none()) {
                let levels =
                    epbr_core::reference::tail::tail_levels(width as usize, height as usize, &self.settings) as u32;
                let precision = self.precision.texture_format();
                i.tail = Some((
                    pyramid_chains(&self.device, "tail", width, height, levels),
                    float_texture(&self.device, "epbr mirror with its tail", width, height, precision),
                ));
            }
        }
        if needs_background_tail {
            if let Some(i) = self.intermediate.as_mut().filter(|i| i.background_c.is_none()) {
                let format = self.precision.texture_format();
                i.background_c = Some(float_texture(&self.device, "epbr blurred background c", width, height, format));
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

    /// Record one pass: the pipeline of `key`, its bindings by WGSL name (uniform blocks
    /// and samplers are bound implicitly), one invocation per texel of `size`. A name the
    /// module does not declare, or a binding the entry point uses and `resources` lacks,
    /// is an error (a defect of the pass table, caught by the dispatch tests).
    fn record(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        key: PipelineKey,
        uniforms: Uniforms,
        resources: &[(&str, &wgpu::TextureView)],
        Size(w, h): Size,
    ) -> Result<()> {
        if self.dispatch_limit.is_some_and(|limit| self.dispatched.len() >= limit) {
            return Ok(());
        }
        self.pipeline(key)?;
        let built = &self.pipelines[&key];
        let entry = key.entry();
        if let Some((name, _)) = resources.iter().find(|(n, _)| !built.bindings.declared.iter().any(|d| d == n)) {
            return Err(GpuError::Shader(format!("{entry}: the module declares no binding `{name}`")));
        }
        let buffer = match uniforms {
            Uniforms::Frame => &self.params,
            Uniforms::Probe => &self.probe_params,
        };
        let mut entries = Vec::with_capacity(built.bindings.used.len());
        for b in &built.bindings.used {
            let resource = match b.kind {
                reflect::BindingKind::Uniform { .. } => buffer.as_entire_binding(),
                reflect::BindingKind::Sampler => wgpu::BindingResource::Sampler(&self.nearest),
                reflect::BindingKind::Texture { .. } | reflect::BindingKind::StorageTexture { .. } => {
                    match resources.iter().find(|(n, _)| *n == b.name) {
                        Some((_, v)) => wgpu::BindingResource::TextureView(v),
                        None => return Err(GpuError::Shader(format!("{entry}: nothing bound to `{}`", b.name))),
                    }
                }
            };
            entries.push(wgpu::BindGroupEntry { binding: b.binding, resource });
        }
        let group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(entry),
            layout: &built.layout,
            entries: &entries,
        });
        let index = self.dispatched.len() as u32;
        let timestamp_writes =
            self.timestamps.as_ref().filter(|_| index < MAX_PASSES).map(|t| wgpu::ComputePassTimestampWrites {
                query_set: &t.query_set,
                beginning_of_pass_write_index: Some(2 * index),
                end_of_pass_write_index: Some(2 * index + 1),
            });
        let mut pass =
            encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(entry), timestamp_writes });
        pass.set_pipeline(&built.pipeline);
        pass.set_bind_group(0, &group, &[]);
        pass.dispatch_workgroups(w.div_ceil(8), h.div_ceil(8), 1);
        drop(pass);
        self.dispatched.push(entry);
        self.dispatched_passes.push(key.pass());
        Ok(())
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
        // An allocation failure (a probe too large for the adapter) leaves the previous
        // probe installed and the encoder untouched.
        self.scoped("probe", |c| c.install_probe(encoder, probe, tag, w, h))
    }

    fn install_probe(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        probe: &ProbeInput,
        tag: u64,
        w: u32,
        h: u32,
    ) -> Result<()> {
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
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let mips = chain("epbr probe mips", f32s, mip_count, wgpu::TextureUsages::COPY_SRC);
        let distance = chain("epbr probe distance", wgpu::TextureFormat::R32Float, 1, wgpu::TextureUsages::empty());
        let prefiltered = chain(
            "epbr probe prefiltered",
            f32s,
            levels,
            wgpu::TextureUsages::COPY_DST | wgpu::TextureUsages::COPY_SRC,
        );
        let oom = pollster::block_on(oom.pop());
        if oom.is_some() {
            let texels = u64::from(w) * u64::from(h);
            // Box mips and prefiltered levels (≤ 4/3 of level 0 each), the distance map.
            return Err(GpuError::OutOfMemory { what: "probe", bytes: texels * 16 * 8 / 3 + texels * 4 });
        }
        let mut flags = 0;
        if probe.distance.is_some() {
            flags |= params::FLAG_PROBE_DISTANCE;
        }
        let p = GpuParams::new(&self.settings, w, h, 1.0, 0.0, flags, self.lut.settings.size);
        self.queue.write_buffer(&self.probe_params, 0, bytemuck::bytes_of(&p));
        self.dispatched.clear();
        self.dispatched_passes.clear();
        // Probe passes are not timed: encode() reuses the query slots.
        let timestamps = self.timestamps.take();
        let recorded = self.record_probe(encoder, probe, &mips, &distance, &prefiltered, levels, Size(w, h));
        self.timestamps = timestamps;
        let irradiance = recorded?;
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

    /// The probe passes of `set_probe`: import, box mips, prefiltered levels and, when the
    /// prefiltered fill is on, the probe's irradiance; returns the irradiance texture.
    #[allow(clippy::too_many_arguments)]
    fn record_probe(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        probe: &ProbeInput,
        mips: &wgpu::Texture,
        distance: &wgpu::Texture,
        prefiltered: &wgpu::Texture,
        levels: u32,
        Size(w, h): Size,
    ) -> Result<wgpu::Texture> {
        let level_view = |t: &wgpu::Texture, l: u32| {
            t.create_view(&wgpu::TextureViewDescriptor {
                base_mip_level: l,
                mip_level_count: Some(1),
                ..Default::default()
            })
        };
        let mip_count = mips.mip_level_count();
        let (m0, dist_view) = (level_view(mips, 0), view(distance));
        match probe.layout {
            ProbeLayout::Equirect => {
                let dummy = view(&self.dummy_r32);
                let resources = [
                    ("source_tex", probe.radiance),
                    ("source_distance_tex", probe.distance.unwrap_or(&dummy)),
                    ("radiance_out", &m0),
                    ("distance_out", &dist_view),
                ];
                self.record(encoder, PipelineKey::ProbeImport, Uniforms::Probe, &resources, Size(w, h))?;
            }
            ProbeLayout::Cube => {
                let dummy = self.dummy_cube.create_view(&wgpu::TextureViewDescriptor {
                    dimension: Some(wgpu::TextureViewDimension::Cube),
                    ..Default::default()
                });
                let resources = [
                    ("source_cube", probe.radiance),
                    ("source_distance_cube", probe.distance.unwrap_or(&dummy)),
                    ("radiance_out", &m0),
                    ("distance_out", &dist_view),
                ];
                self.record(encoder, PipelineKey::ProbeImportCube, Uniforms::Probe, &resources, Size(w, h))?;
            }
        }
        for l in 1..mip_count {
            let (src, dst) = (level_view(mips, l - 1), level_view(mips, l));
            let size = Size((w >> l).max(1), (h >> l).max(1));
            let resources = [("source_tex", &src), ("radiance_out", &dst)];
            self.record(encoder, PipelineKey::ProbeDownsample, Uniforms::Probe, &resources, size)?;
        }
        encoder.copy_texture_to_texture(
            mips.as_image_copy(),
            prefiltered.as_image_copy(),
            wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        );
        let all_mips = view(mips);
        for l in 1..levels {
            let dst = level_view(prefiltered, l);
            let size = Size((w >> l).max(1), (h >> l).max(1));
            let resources = [("mips_tex", &all_mips), ("radiance_out", &dst)];
            self.record(encoder, PipelineKey::PrefilterProbe, Uniforms::Probe, &resources, size)?;
        }
        let irradiance_mip = (epbr_core::reference::probe::IRRADIANCE_MIP as u32).min(mip_count - 1);
        let (iw, ih) = ((w >> irradiance_mip).max(1), (h >> irradiance_mip).max(1));
        let irradiance = self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("epbr probe irradiance"),
            size: wgpu::Extent3d { width: iw, height: ih, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba32Float,
            usage: wgpu::TextureUsages::STORAGE_BINDING
                | wgpu::TextureUsages::TEXTURE_BINDING
                | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        if self.settings.probe.prefilter_levels > 1 {
            let dst = view(&irradiance);
            let resources = [("mips_tex", &all_mips), ("radiance_out", &dst)];
            self.record(encoder, PipelineKey::IrradianceProbe, Uniforms::Probe, &resources, Size(iw, ih))?;
        }
        Ok(irradiance)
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
        self.dispatched_passes.clear();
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
        let reads_probe = plan.reads_probe();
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
            tail: plan.runs(Pass::TailPull) || plan.runs(Pass::TailPullBackground),
            background_tail: plan.runs(Pass::BlurBackgroundTail),
        };
        // Allocation failures surface here, before anything is recorded into the caller's
        // encoder: an out-of-memory frame leaves the encoder untouched.
        let allocated = self.scoped("frame intermediates", |c| {
            c.ensure_intermediate(w, h, needs);
            Ok(())
        });
        if allocated.is_err() {
            self.intermediate = None;
        }
        allocated?;
        self.scoped("encode", |c| c.encode_steps(encoder, frame, inputs, outputs, &plan, needs))
    }

    /// Run `f` inside wgpu error scopes: an allocation failure becomes
    /// [`GpuError::OutOfMemory`] and a validation error [`GpuError::Validation`] (instead of
    /// the device's uncaptured-error handler, which panics by default). A lost device makes
    /// its resources invalid, so it surfaces as a validation error here; the headless
    /// [`crate::Context`] reports it as [`GpuError::DeviceLost`].
    fn scoped<T>(&mut self, during: &'static str, f: impl FnOnce(&mut Self) -> Result<T>) -> Result<T> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let result = f(self);
        let validation = pollster::block_on(validation.pop());
        let oom = pollster::block_on(oom.pop());
        if oom.is_some() {
            return Err(GpuError::OutOfMemory { what: during, bytes: self.allocated_bytes() });
        }
        if let Some(e) = validation {
            return Err(GpuError::Validation { during, message: e.to_string() });
        }
        result
    }

    fn encode_steps(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        frame: &Frame,
        inputs: &FrameInputs,
        outputs: &FrameOutputs,
        plan: &Plan,
        needs: Needs,
    ) -> Result<()> {
        let (w, h) = (frame.width, frame.height);
        let f = &frame.features;
        let (needs_hiz, hole_fill) = (needs.hiz, needs.hole_fill);
        let reads_probe = plan.reads_probe();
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
        if f.coverage_given {
            flags |= params::FLAG_COVERAGE;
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
        let settings = self.settings.for_features(f);
        let mut p = GpuParams::new(&settings, w, h, frame.focal_px(), frame.max_depth, flags, self.lut.settings.size);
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
        let dummy = view(&self.dummy);
        let probe_views = match probe {
            Some(pr) => [view(&pr.mips), view(&pr.distance), view(&pr.prefiltered), view(&pr.irradiance)],
            None => [view(&self.dummy), view(&self.dummy_r32), view(&self.dummy), view(&self.dummy)],
        };
        let fv = FrameViews {
            traced: view(&inter.traced),
            diffuse: view(&inter.diffuse),
            ellipse_mirror: view(&inter.ellipse_mirror),
            ellipse_background: view(&inter.ellipse_background),
            temp: view(&inter.temp),
            mirror_blurred: view(&inter.mirror_blurred),
            background: [
                view(&inter.background_a),
                view(&inter.background_b),
                view(inter.background_c.as_ref().unwrap_or(&self.dummy)),
            ],
            environment: inter.environment.as_ref().map(view),
            hiz: if needs_hiz { inter.hiz.clone() } else { None },
            fill: if hole_fill {
                inter.hole_fill.as_ref().map(|f| FillViews {
                    chains: f.pyramid.clone(),
                    fill: view(&f.fill),
                    fill_position: view(&f.fill_position),
                })
            } else {
                None
            },
            aux: inter.trace_aux.as_ref().map(|a| a.each_ref().map(view)),
            bounce: if plan.bounces > 1 { inter.bounce.as_ref().map(|b| b.each_ref().map(view)) } else { None },
            tail: if needs.tail { inter.tail.as_ref().map(|(c, out)| (c.clone(), view(out))) } else { None },
            probe: probe_views,
            lut: view(&self.lut_texture),
            burley: view(&self.burley_texture),
            dummy,
        };
        let frame_pass = FramePass { inputs, fv: &fv, size: Size(w, h), flags, coverage_edges };
        // The pass table: each plan step records its dispatches, so the plan, the
        // dispatches and their timings cannot disagree (`dispatched_passes` reports them).
        let mut mirror = match inputs.mirror {
            Some(_) if !plan.trace_radiance => MirrorAt::Input,
            _ => MirrorAt::Traced,
        };
        let mut background = BackgroundAt::Source;
        // The mirror layer the tail's pyramid was pulled from (the blur's source).
        let mut tail_source = mirror;
        let mut background_tail_source = background;
        // The first background buffer that is not `at` (the blur's source), nor `also`.
        let free_slot = |at: BackgroundAt, also: Option<usize>| {
            (0..3).find(|&k| at != BackgroundAt::Blurred(k) && also != Some(k)).unwrap_or(0)
        };
        let composites = plan.steps.iter().filter(|s| s.pass == Pass::Composite).count();
        let mut composited = 0;
        for step in &plan.steps {
            let fp = &frame_pass;
            match step.pass {
                // Recorded by `set_probe`, once per probe.
                Pass::ProbeDownsample | Pass::PrefilterProbe => {}
                Pass::EstimateRadiance => {
                    let mut r = fp.composite_resources(BackgroundAt::Source, &fv.dummy, &fv.diffuse);
                    r.retain(|(n, _)| *n != "probe_fill_tex");
                    r.push(("probe_fill_tex", &fv.dummy));
                    self.record(encoder, PipelineKey::EstimateRadiance, Uniforms::Frame, &r, fp.size)?;
                }
                Pass::BuildHiz => self.record_hiz(encoder, fp)?,
                Pass::TraceMirror => self.record_trace(encoder, fp, plan)?,
                Pass::Footprint => {
                    let traced_distance = flags & params::FLAG_TRACED_DISTANCE != 0;
                    let r = [
                        ("depth_tex", inputs.depth),
                        ("normal_tex", inputs.normal),
                        ("material_tex", inputs.material),
                        ("distance_tex", inputs.distances.unwrap_or(&fv.dummy)),
                        ("traced_tex", if traced_distance { &fv.traced } else { &fv.dummy }),
                        ("mirror_out", &fv.ellipse_mirror),
                        ("background_out", &fv.ellipse_background),
                    ];
                    self.record(encoder, PipelineKey::Footprint, Uniforms::Frame, &r, fp.size)?;
                }
                Pass::FillPull => self.record_fill_pull(encoder, fp, fp.mirror(mirror))?,
                Pass::TailPull => {
                    tail_source = mirror;
                    self.record_tail_pull(encoder, fp, true, fp.mirror(mirror))?;
                }
                Pass::BlurMirrorTail => {
                    let Some((_, out)) = fp.fv.tail.as_ref() else {
                        return Err(GpuError::DeviceLost("no tail textures".into()));
                    };
                    let (src, core) = (fp.mirror(tail_source), fp.mirror(mirror));
                    self.record_blur_tail(encoder, fp, true, src, core, out)?;
                    mirror = MirrorAt::Tail;
                }
                Pass::TailPullBackground => {
                    background_tail_source = background;
                    self.record_tail_pull(encoder, fp, false, fp.background(background))?;
                }
                Pass::BlurBackgroundTail => {
                    let BackgroundAt::Blurred(core) = background else {
                        return Err(GpuError::Shader("the background's tail runs after its core".into()));
                    };
                    let k = free_slot(background_tail_source, Some(core));
                    let (src, core) = (fp.background(background_tail_source), fp.background(background));
                    self.record_blur_tail(encoder, fp, false, src, core, &fv.background[k])?;
                    background = BackgroundAt::Blurred(k);
                }
                Pass::FillPush => self.record_fill_push(encoder, fp)?,
                Pass::BlurMirrorVertical => {
                    self.record_blur(encoder, fp, BlurPass::Vertical, true, fp.mirror(mirror), &fv.temp)?;
                }
                Pass::BlurMirrorHorizontal => {
                    self.record_blur(encoder, fp, BlurPass::Horizontal, true, &fv.temp, &fv.mirror_blurred)?;
                    mirror = MirrorAt::Blurred;
                }
                Pass::BlurMirrorExact2d => {
                    self.record_blur(encoder, fp, BlurPass::Exact2d, true, fp.mirror(mirror), &fv.mirror_blurred)?;
                    mirror = MirrorAt::Blurred;
                }
                Pass::BlurBackgroundVertical => {
                    let src = fp.background(background);
                    self.record_blur(encoder, fp, BlurPass::Vertical, false, src, &fv.temp)?;
                }
                Pass::BlurBackgroundHorizontal | Pass::BlurBackgroundExact2d => {
                    let (kind, src) = match step.pass {
                        Pass::BlurBackgroundHorizontal => (BlurPass::Horizontal, &fv.temp),
                        _ => (BlurPass::Exact2d, fp.background(background)),
                    };
                    let k = free_slot(background, None);
                    self.record_blur(encoder, fp, kind, false, src, &fv.background[k])?;
                    background = BackgroundAt::Blurred(k);
                }
                Pass::GatherBounce => {
                    let (Some([radiance_prev, mirror_next]), Some(aux)) = (fv.bounce.as_ref(), fv.aux.as_ref()) else {
                        return Err(GpuError::DeviceLost("no bounce textures".into()));
                    };
                    let r = [
                        ("radiance_tex", radiance_prev),
                        ("traced_out", mirror_next),
                        ("traced_in", &fv.traced),
                        ("hit_in", &aux[0]),
                        ("fallback_in", &aux[1]),
                    ];
                    self.record(encoder, PipelineKey::GatherBounce, Uniforms::Frame, &r, fp.size)?;
                    mirror = MirrorAt::BounceNext;
                }
                Pass::Composite => {
                    composited += 1;
                    let last = composited == composites;
                    let out = match (last, fv.bounce.as_ref()) {
                        (true, _) => outputs.image,
                        (false, Some([radiance_prev, _])) => radiance_prev,
                        (false, None) => return Err(GpuError::DeviceLost("no bounce textures".into())),
                    };
                    let mut r = fp.composite_resources(background, fp.mirror(mirror), out);
                    let layers = last && outputs.layers.is_some();
                    if let (true, Some([d, s, t])) = (last, outputs.layers) {
                        r.extend([("diffuse_out", d), ("specular_out", s), ("transmission_out", t)]);
                    }
                    self.record(encoder, PipelineKey::Composite { layers }, Uniforms::Frame, &r, fp.size)?;
                }
                other => return Err(GpuError::Shader(format!("the GPU pipeline has no pass {other:?}"))),
            }
        }
        if let Some(t) = &self.timestamps {
            let n = self.dispatched.len().min(MAX_PASSES as usize) as u32 * 2;
            encoder.resolve_query_set(&t.query_set, 0..n, &t.resolve, 0);
            encoder.copy_buffer_to_buffer(&t.resolve, 0, &t.readback, 0, n as u64 * 8);
        }
        Ok(())
    }

    /// `Pass::BuildHiz`: the min-depth pyramid, one dispatch per level. Level 0 covers the
    /// padded power-of-two extent (padding = +∞).
    fn record_hiz(&mut self, encoder: &mut wgpu::CommandEncoder, fp: &FramePass) -> Result<()> {
        let Some(hiz) = fp.fv.hiz.as_ref() else {
            return Err(GpuError::DeviceLost("no hi-z pyramid".into()));
        };
        let v0 = mip_view(hiz, 0);
        let r = [("depth_tex", fp.inputs.depth), ("normal_tex", fp.inputs.normal), ("hiz_dst", &v0)];
        self.record(encoder, PipelineKey::BuildHiz, Uniforms::Frame, &r, Size(hiz.width(), hiz.height()))?;
        for l in 1..hiz.mip_level_count() {
            let (src, dst) = (mip_view(hiz, l - 1), mip_view(hiz, l));
            let size = Size((hiz.width() >> l).max(1), (hiz.height() >> l).max(1));
            self.record(
                encoder,
                PipelineKey::BuildHizLevel,
                Uniforms::Frame,
                &[("hiz_src", &src), ("hiz_dst", &dst)],
                size,
            )?;
        }
        Ok(())
    }

    /// `Pass::TraceMirror`: SSRT of the mirror direction over the given radiance, else the
    /// diffuse estimate (a distance-only trace reads no radiance).
    fn record_trace(&mut self, encoder: &mut wgpu::CommandEncoder, fp: &FramePass, plan: &Plan) -> Result<()> {
        let (inputs, fv) = (fp.inputs, fp.fv);
        let radiance = match (inputs.radiance, plan.trace_radiance) {
            (Some(r), _) => r,
            (None, false) => inputs.mirror.unwrap_or(&fv.dummy),
            (None, true) => &fv.diffuse,
        };
        let Some(aux) = fv.aux.as_ref() else {
            return Err(GpuError::DeviceLost("no trace outputs".into()));
        };
        let all_hiz = fv.hiz.as_ref().map(view);
        let mut r = vec![
            ("depth_tex", inputs.depth),
            ("normal_tex", inputs.normal),
            ("radiance_tex", radiance),
            ("traced_out", &fv.traced),
            ("irradiance_tex", inputs.irradiance),
            ("probe_mips", &fv.probe[0]),
            ("probe_distance_tex", &fv.probe[1]),
            ("probe_prefiltered", &fv.probe[2]),
            ("probe_irradiance", &fv.probe[3]),
            ("hit_out", &aux[0]),
            ("fallback_out", &aux[1]),
            ("fill_out", &aux[2]),
            ("material_tex", inputs.material),
            ("albedo_tex", inputs.albedo),
            ("lut_tex", &fv.lut),
            ("burley_tex", &fv.burley),
        ];
        if let Some(all) = all_hiz.as_ref() {
            r.push(("hiz_tex", all));
        }
        let key = PipelineKey::TraceMirror { hiz: all_hiz.is_some(), probe: ProbeVariant::of_flags(fp.flags) };
        self.record(encoder, key, Uniforms::Frame, &r, fp.size)
    }

    /// `Pass::FillPull`: the farther-surface pyramid of `mirror`, one dispatch per level.
    fn record_fill_pull(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        fp: &FramePass,
        mirror: &wgpu::TextureView,
    ) -> Result<()> {
        let Some(fill) = fp.fv.fill.as_ref() else {
            return Err(GpuError::DeviceLost("no hole-fill textures".into()));
        };
        let (base, level) = (PipelineKey::FillPullBase, PipelineKey::FillPull);
        self.record_pull(encoder, fp, &fill.chains, ("mirror_tex", mirror), base, level)
    }

    /// A pyramid's pull: `base` builds level 1 from the full-resolution `source` (bound
    /// under its WGSL name) and the geometry, `level` each further level from the one
    /// below, one dispatch per level (hole_fill.wgsl and tail.wgsl share the bindings).
    fn record_pull(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        fp: &FramePass,
        chains: &[wgpu::Texture; 3],
        source: (&str, &wgpu::TextureView),
        base: PipelineKey,
        level: PipelineKey,
    ) -> Result<()> {
        let level_views = |l: u32| chains.each_ref().map(|t| mip_view(t, l));
        let [c0, p0, n0] = level_views(0);
        let r = [
            source,
            ("depth_tex", fp.inputs.depth),
            ("normal_tex", fp.inputs.normal),
            ("out_color", &c0),
            ("out_position", &p0),
            ("out_normal", &n0),
        ];
        let (cw, ch) = (chains[0].width(), chains[0].height());
        self.record(encoder, base, Uniforms::Frame, &r, Size(cw, ch))?;
        for l in 1..chains[0].mip_level_count() {
            let [cb, pb, nb] = level_views(l - 1);
            let [cl, pl, nl] = level_views(l);
            let r = [
                ("pyramid_color", &cb),
                ("pyramid_position", &pb),
                ("pyramid_normal", &nb),
                ("out_color", &cl),
                ("out_position", &pl),
                ("out_normal", &nl),
            ];
            let size = Size((cw >> l).max(1), (ch >> l).max(1));
            self.record(encoder, level, Uniforms::Frame, &r, size)?;
        }
        Ok(())
    }

    /// `Pass::TailPull` (`bilateral`: the mirror layer and the geometry) or
    /// `Pass::TailPullBackground`: the tail's pyramid of `layer`, one dispatch per level.
    fn record_tail_pull(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        fp: &FramePass,
        bilateral: bool,
        layer: &wgpu::TextureView,
    ) -> Result<()> {
        let Some((chains, _)) = fp.fv.tail.as_ref() else {
            return Err(GpuError::DeviceLost("no tail textures".into()));
        };
        let (base, level) = (PipelineKey::TailPullBase { bilateral }, PipelineKey::TailPull { bilateral });
        self.record_pull(encoder, fp, chains, ("src_tex", layer), base, level)
    }

    /// `Pass::BlurMirrorTail` (`bilateral`) or `Pass::BlurBackgroundTail`: the core
    /// (`core`) combined with the tail gathered from the pyramid of `src`, into `dst`.
    fn record_blur_tail(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        fp: &FramePass,
        bilateral: bool,
        src: &wgpu::TextureView,
        core: &wgpu::TextureView,
        dst: &wgpu::TextureView,
    ) -> Result<()> {
        let Some((chains, _)) = fp.fv.tail.as_ref() else {
            return Err(GpuError::DeviceLost("no tail textures".into()));
        };
        let [pc, pp, pn] = chains.each_ref().map(view);
        let ellipse = if bilateral { &fp.fv.ellipse_mirror } else { &fp.fv.ellipse_background };
        let r = [
            ("src_tex", src),
            ("depth_tex", fp.inputs.depth),
            ("normal_tex", fp.inputs.normal),
            ("pyramid_color", &pc),
            ("pyramid_position", &pp),
            ("pyramid_normal", &pn),
            ("core_tex", core),
            ("ellipse_tex", ellipse),
            ("dst", dst),
        ];
        let key = PipelineKey::BlurTail {
            bilateral,
            bilinear: self.settings.tail_reads == epbr_core::settings::TailReads::Bilinear,
            exact: self.settings.kernel_mode == epbr_core::settings::KernelMode::Exact2d,
            // Only the mirror counts off-image taps as missing (as its core does).
            edges_missing: bilateral && fp.coverage_edges,
            storage: self.precision.storage(),
        };
        self.record(encoder, key, Uniforms::Frame, &r, fp.size)
    }

    /// `Pass::FillPush`: each pixel's estimate of the surface hidden behind it.
    fn record_fill_push(&mut self, encoder: &mut wgpu::CommandEncoder, fp: &FramePass) -> Result<()> {
        let Some(fill) = fp.fv.fill.as_ref() else {
            return Err(GpuError::DeviceLost("no hole-fill textures".into()));
        };
        let [ca, pa, na] = fill.chains.each_ref().map(view);
        let r = [
            ("depth_tex", fp.inputs.depth),
            ("pyramid_color", &ca),
            ("pyramid_position", &pa),
            ("pyramid_normal", &na),
            ("out_color", &fill.fill),
            ("out_position", &fill.fill_position),
        ];
        self.record(encoder, PipelineKey::FillPush, Uniforms::Frame, &r, fp.size)
    }

    /// One blur pass of the mirror (`bilateral`: depth/normal weights, coverage edges and
    /// hole fill) or of the background layer, `src` → `dst`.
    fn record_blur(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        fp: &FramePass,
        kind: BlurPass,
        bilateral: bool,
        src: &wgpu::TextureView,
        dst: &wgpu::TextureView,
    ) -> Result<()> {
        let fv = fp.fv;
        // Only the mirror blur counts off-image taps as missing coverage (as the
        // reference), and only it fills holes (the background has no bilateral weights).
        let edges_missing = bilateral && fp.coverage_edges;
        let fill = fv.fill.as_ref().filter(|_| bilateral);
        let hole_fill = fill.is_some();
        let (fill_view, fill_position_view) = fill.map_or((&fv.dummy, &fv.dummy), |f| (&f.fill, &f.fill_position));
        let r = [
            ("src_tex", src),
            ("ellipse_tex", if bilateral { &fv.ellipse_mirror } else { &fv.ellipse_background }),
            ("depth_tex", fp.inputs.depth),
            ("normal_tex", fp.inputs.normal),
            ("dst", dst),
            ("fill_tex", fill_view),
            ("fill_position_tex", fill_position_view),
            ("irradiance_tex", fp.inputs.irradiance),
            ("material_tex", fp.inputs.material),
        ];
        let storage = self.precision.storage();
        let f16_accumulator = self.precision == Precision::F16Arithmetic;
        let key = match kind {
            // f16 sums over (2R+1)² taps lose ~1e-2 (measured p99.9 8.8e-3 at R = 16): the
            // exact kernel keeps f32 accumulators in every precision.
            BlurPass::Exact2d => {
                PipelineKey::BlurExact { bilateral, edges_missing, hole_fill, storage, f16_accumulator: false }
            }
            BlurPass::Vertical | BlurPass::Horizontal => PipelineKey::Blur {
                horizontal: matches!(kind, BlurPass::Horizontal),
                bilateral,
                // Vertical runs first: see epbr_core::reference::convolve.
                first: matches!(kind, BlurPass::Vertical),
                edges_missing,
                hole_fill,
                storage,
                f16_accumulator,
            },
        };
        self.record(encoder, key, Uniforms::Frame, &r, fp.size)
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
