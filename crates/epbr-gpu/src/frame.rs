//! What a frame is: its size and camera, the caller's input and output textures, the
//! precision of the compositor's own layers.

use crate::shaders::StorageFormat;
use epbr_core::exposure::RadianceRange;
use epbr_core::plan::SceneFeatures;

/// Precision of intermediate layers (blurred mirror and background).
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize)]
pub enum Precision {
    /// 32-bit float intermediates. Default.
    #[default]
    F32,
    /// 16-bit float intermediates: half the memory traffic of the blur passes; relative
    /// rounding error 2⁻¹¹ per pass for values in f16's normal range [2⁻¹⁴, 65504] (each
    /// store rounds to nearest in the shader, whatever the device's conversion does). Values
    /// above 65504 are clamped before each store (saturate, never +Inf); below 2⁻¹⁴ they
    /// lose precision (subnormals step by 2⁻²⁴). The frame is kept inside that range by
    /// pre-exposure ([`Frame::pre_exposure`]; the scene path chooses it from the data and
    /// falls back to F32 for a frame wider than 2²⁶, see [`Precision::for_range`]). The
    /// scene path also uploads the colour channels and writes the image in f16
    /// ([`crate::context::PreparedFrame::new`]).
    F16,
    /// As [`Precision::F16`], and the separable blur passes also accumulate in f16 (WGSL `f16`,
    /// device feature `SHADER_F16`; [`crate::Compositor::with_precision`] returns
    /// [`crate::GpuError::MissingFeature`] without it). Profile weights are normalized to sum to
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

    /// Whether intermediate layers are stored in f16.
    pub fn f16_layers(self) -> bool {
        self != Precision::F32
    }

    /// The precision a frame of `range` gets when `self` is asked for: `self`, unless its
    /// f16 layers cannot hold the pre-exposed frame at full precision
    /// ([`RadianceRange::fits_f16`]), then [`Precision::F32`].
    pub fn for_range(self, range: &RadianceRange) -> Precision {
        if self.f16_layers() && !range.fits_f16() {
            Precision::F32
        } else {
            self
        }
    }

    pub(crate) fn storage(self) -> StorageFormat {
        match self {
            Precision::F32 => StorageFormat::Rgba32Float,
            Precision::F16 | Precision::F16Arithmetic => StorageFormat::Rgba16Float,
        }
    }
    pub(crate) fn texture_format(self) -> wgpu::TextureFormat {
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
    /// Vertical field of view, radians, in (0, π) (else [`crate::GpuError::InvalidFrame`]).
    pub fov_y: f32,
    /// Farthest surface distance in the frame, scene units (an engine passes its scene
    /// extent): scales SSRT rays and the fallback travel distance. Finite, ≥ 0.
    pub max_depth: f32,
    /// What the frame contains: selects the passes ([`epbr_core::plan::Plan::new`]).
    /// An engine that does not count pixels states [`SceneFeatures::conservative`] and
    /// narrows it with what it knows (no glass, its materials' largest roughness, a
    /// probe); an overstated feature only costs passes, an understated one is measured on
    /// the GPU and corrected a frame late ([`crate::Compositor::set_feature_check`]).
    pub features: SceneFeatures,
    /// Camera-to-world transform (column 3 = position): places the radiance probe of
    /// [`crate::Compositor::set_probe`] relative to the camera.
    pub camera_to_world: glam::Mat4,
    /// `Some`: [`FrameInputs::depth`] is the engine's hardware depth buffer (`Depth32Float`
    /// or any float format holding z/w), turned into distances first (one
    /// `linearize_depth` pass, 4 bytes a pixel); `None`: it holds distances.
    pub hardware_depth: Option<HardwareDepth>,
    /// `FrameInputs::normal` is `Rgba32Float` and its alpha holds the same distances as
    /// `FrameInputs::depth`: the mirror blur's bilateral taps then read one texture for
    /// both instead of two (their own pipeline variants). Ignored with `hardware_depth`,
    /// whose buffer is not a distance until `linearize_depth`. False: the alpha is not read.
    pub depth_in_normal_w: bool,
    /// The factor the frame's radiance inputs carry (irradiance, mirror, background,
    /// radiance, emission and the installed probe), as an engine's pre-exposed lighting
    /// does; 1 for radiance in scene units. `Settings::environment` (scene units) is
    /// multiplied by it, and the outputs carry it too. With f16 layers, keep the brightest
    /// input × this at most [`epbr_core::exposure::PRE_EXPOSED_MAX`] (2¹²) and the bulk of
    /// the frame above 2⁻¹⁴ ([`epbr_core::exposure::RadianceRange::pre_exposure`] computes
    /// it from CPU data). Finite, > 0 (else [`crate::GpuError::InvalidFrame`]).
    pub pre_exposure: f32,
}

/// How to read an engine's hardware depth buffer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HardwareDepth {
    /// Clip space → camera space: the inverse of the projection the depth was rendered
    /// with (wgpu's clip space: z/w in [0, 1], y up; reversed Z and infinite far planes
    /// work, as the inverse maps them).
    pub clip_to_view: glam::Mat4,
    /// The value the buffer was cleared to, where nothing was drawn: 1 for a standard
    /// projection, 0 for reversed Z.
    pub clear: f32,
}

impl Frame {
    /// Focal length in pixels, as [`epbr_core::Camera::focal_px`].
    pub fn focal_px(&self) -> f32 {
        epbr_core::camera::focal_length_px(self.height as usize, self.fov_y)
    }
}

/// The caller's input textures: views read with `textureLoad` as unfilterable floats, so
/// any float format with `TEXTURE_BINDING` (`Rgba32Float`, `Rgba16Float`, `R32Float`,
/// `Rgba8Unorm`, an sRGB format, which reads linear), at least the frame's size. No view
/// may also be an output. Radiance is in the scene's own units (what the probe and the
/// environment hold) times [`Frame::pre_exposure`]; with f16 layers the pre-exposed frame
/// must fit f16's range (see [`Precision`]).
#[derive(Clone, Copy)]
pub struct FrameInputs<'a> {
    /// Albedo A (rgb, linear, [0, 1]): the base colour.
    pub albedo: &'a wgpu::TextureView,
    /// Unit normal in camera space (xyz; the camera looks down −Z, +Y up, +X right);
    /// zero where nothing was hit.
    pub normal: &'a wgpu::TextureView,
    /// Euclidean distance from the camera centre to the surface (r), scene units; 0 where
    /// nothing was hit. With [`Frame::hardware_depth`], the hardware depth buffer instead.
    pub depth: &'a wgpu::TextureView,
    /// Roughness, metallic, transparency and coverage, each in [0, 1], in the channels
    /// `material_channels` names: perceptual roughness (α = r²), metallic, specular
    /// transmission weight; coverage (the fraction of the pixel its surface covers) is read
    /// only with `features.coverage_given`.
    pub material: &'a wgpu::TextureView,
    /// Which channel of `material` holds each value: an engine's own packing.
    pub material_channels: MaterialChannels,
    /// Diffuse irradiance E (rgb) scaled so that diffuse = albedo × E: E/π of a white
    /// Lambertian. The diffuse model (Burley by default) goes on top unless
    /// `features.irradiance_shaded` says E already holds the material's own response.
    pub irradiance: &'a wgpu::TextureView,
    /// Mirror radiance A_mr (rgb): what arrives along reflect(−v, n); `None` → traced
    /// (needs `features.mirror_given = false`).
    pub mirror: Option<&'a wgpu::TextureView>,
    /// Background radiance A_bg (rgb): what lies behind transparent surfaces along the
    /// view ray. Glass needs it (without it, `radiance`, else the environment, shows
    /// through). Pixels that hit nothing show it too, else `Settings::environment` (not
    /// the probe).
    pub background: Option<&'a wgpu::TextureView>,
    /// (mirror distance, background distance, _, _); which are valid is told by
    /// `features.mirror_distance_given` / `background_distance_given`.
    pub distances: Option<&'a wgpu::TextureView>,
    /// Radiance image to trace over.
    pub radiance: Option<&'a wgpu::TextureView>,
    /// Emitted radiance (rgb), added to the image and to what SSRT traces.
    pub emission: Option<&'a wgpu::TextureView>,
}

/// Which channel (0 = r, 1 = g, 2 = b, 3 = a) of the material texture holds each value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MaterialChannels {
    /// Perceptual roughness.
    pub roughness: u8,
    /// Metallic.
    pub metallic: u8,
    /// Transparency (specular transmission weight).
    pub transparency: u8,
    /// Coverage (read only with `features.coverage_given`).
    pub coverage: u8,
}

impl MaterialChannels {
    /// (roughness, metallic, transparency, coverage) in (r, g, b, a): the channel folders'
    /// packing.
    pub const RGBA: Self = Self { roughness: 0, metallic: 1, transparency: 2, coverage: 3 };

    /// The channel indices, or `None` if one is not 0–3.
    pub(crate) fn indices(self) -> Option<[u32; 4]> {
        let k = [self.roughness, self.metallic, self.transparency, self.coverage];
        k.iter().all(|c| *c < 4).then(|| k.map(u32::from))
    }
}

impl Default for MaterialChannels {
    fn default() -> Self {
        Self::RGBA
    }
}

/// The caller's output textures: `Rgba32Float` or `Rgba16Float` (all of one format; an f16
/// output holds values up to 65504, larger ones are written as 65504), with
/// `STORAGE_BINDING`. Alpha is written 1.
#[derive(Clone, Copy)]
pub struct FrameOutputs<'a> {
    /// The composited image.
    pub image: &'a wgpu::TextureView,
    /// Diffuse, specular and transmission layers, when wanted.
    pub layers: Option<[&'a wgpu::TextureView; 3]>,
}

/// What one dispatch of the last frame moves, by the compulsory-traffic model: every
/// texture it binds read once per invocation (its format's bytes per texel), every storage
/// texture written once, storage buffers read and written whole; uniforms are not counted.
/// Caches make real traffic lower for the blurs' repeated taps and higher where they miss:
/// a roofline figure, derived from the plan and the formats, not a measurement. An indirect
/// dispatch (`blur_tail_fallback`, over the pixels the upsample listed) runs as many
/// invocations as the GPU decides: the model counts none, and only its buffers.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct PassTraffic {
    /// The entry point.
    pub pass: &'static str,
    /// Invocations (the dispatch's width × height; 0 for an indirect dispatch).
    pub invocations: u64,
    /// Bytes read.
    pub bytes_read: u64,
    /// Bytes written.
    pub bytes_written: u64,
}

/// GPU time of one pass of the last frame. On software adapters (lavapipe) timestamps do
/// not time passes: their sum is far below the frame's wall time.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PassTiming {
    /// Pass name (the shader entry point).
    pub pass: &'static str,
    /// Milliseconds between the pass's begin and end timestamps.
    pub ms: f64,
}

/// A frame found, one frame late, to have been composited with features that understate
/// what its pixels held (a plan with fewer passes than they need: the image was wrong).
/// Later frames are planned with what was measured.
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureWarning {
    /// Each understated field: (name, what the frame was planned with, what was measured).
    pub fields: Vec<(&'static str, f64, f64)>,
}

impl std::fmt::Display for FeatureWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let num = |v: f64| if v.fract() == 0.0 { format!("{v}") } else { format!("{v:.3}") };
        let fields: Vec<String> =
            self.fields.iter().map(|(n, s, m)| format!("{n} {} where the pixels held {}", num(*s), num(*m))).collect();
        write!(
            f,
            "a frame was composited with understated features ({}): its plan lacked passes its pixels need; later frames are planned with what was measured",
            fields.join(", ")
        )
    }
}
