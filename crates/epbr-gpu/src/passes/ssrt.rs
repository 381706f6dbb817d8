//! `shaders/ssrt.wgsl`: the Hi-Z pyramid (`build_hiz`, `build_hiz_level`), the mirror
//! trace (`trace_mirror`, `trace_mirror_hiz`), the per-cell distance trace
//! (`trace_distance_cells`) and further bounces (`gather_bounce`).

use super::{flag, FramePass, Module, PassDesc, PipelineKey, Recorder, Size, Uniforms};
use crate::error::Result;
use crate::params;
use crate::resources::{float_texture, mip_view, view};
use crate::shaders;
use epbr_core::plan::Pass;

/// The probe code `trace_mirror` is specialized with (WGSL overrides `PROBE`, `RESHADE`,
/// `PROBE_FILL`, mirroring `FLAG_PROBE`, `FLAG_RESHADE`, `FLAG_PROBE_FILL`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) struct ProbeVariant {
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

/// The pipelines of `ssrt.wgsl`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum Key {
    TraceMirror { hiz: bool, probe: ProbeVariant },
    TraceDistanceCells { probe: bool },
    BuildHiz,
    BuildHizLevel,
    GatherBounce,
}

impl Key {
    pub fn describe(self) -> PassDesc {
        let (entry, pass, constants) = match self {
            Key::TraceMirror { hiz, probe } => (
                if hiz { "trace_mirror_hiz" } else { "trace_mirror" },
                Pass::TraceMirror,
                vec![("PROBE", flag(probe.probe)), ("RESHADE", flag(probe.reshade)), ("PROBE_FILL", flag(probe.fill))],
            ),
            Key::TraceDistanceCells { probe } => {
                ("trace_distance_cells", Pass::TraceDistanceCells, vec![("PROBE", flag(probe))])
            }
            Key::BuildHiz => ("build_hiz", Pass::BuildHiz, Vec::new()),
            Key::BuildHizLevel => ("build_hiz_level", Pass::BuildHiz, Vec::new()),
            Key::GatherBounce => ("gather_bounce", Pass::GatherBounce, Vec::new()),
        };
        PassDesc { entry, pass: Some(pass), module: Module::f32(shaders::SSRT), constants }
    }
}

/// `trace_mirror`'s hit, fallback and prefiltered-fill outputs.
#[derive(Clone)]
pub(crate) struct TraceTextures {
    pub hit: wgpu::Texture,
    pub fallback: wgpu::Texture,
    pub fill: wgpu::Texture,
}

impl TraceTextures {
    pub fn new(device: &wgpu::Device, width: u32, height: u32) -> Self {
        let t = |label| float_texture(device, label, width, height, wgpu::TextureFormat::Rgba32Float);
        Self { hit: t("epbr traced hits"), fallback: t("epbr traced fallback"), fill: t("epbr probe fill") }
    }
}

/// The previous bounce's composite and the next bounce's mirror (`gather_bounce`).
#[derive(Clone)]
pub(crate) struct BounceTextures {
    pub radiance: wgpu::Texture,
    pub mirror: wgpu::Texture,
}

impl BounceTextures {
    pub fn new(device: &wgpu::Device, width: u32, height: u32) -> Self {
        let t = |label| float_texture(device, label, width, height, wgpu::TextureFormat::Rgba32Float);
        Self { radiance: t("epbr bounce radiance"), mirror: t("epbr bounce mirror") }
    }
}

/// The min-depth pyramid over the power-of-two padded frame: padding keeps every level-L
/// cell 2^L pixels wide.
pub(crate) fn hiz_texture(device: &wgpu::Device, width: u32, height: u32) -> wgpu::Texture {
    let (pw, ph) = (width.next_power_of_two(), height.next_power_of_two());
    let levels = 32 - pw.max(ph).leading_zeros();
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some("epbr hi-z"),
        size: wgpu::Extent3d { width: pw, height: ph, depth_or_array_layers: 1 },
        mip_level_count: levels,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::R32Float,
        usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::TEXTURE_BINDING,
        view_formats: &[],
    })
}

/// `Pass::BuildHiz`: the min-depth pyramid, one dispatch per level. Level 0 covers the
/// padded power-of-two extent (padding = +∞).
pub(crate) fn record_hiz(
    rec: &mut Recorder,
    encoder: &mut wgpu::CommandEncoder,
    fp: &FramePass,
    hiz: &wgpu::Texture,
) -> Result<()> {
    let v0 = mip_view(hiz, 0);
    let r = [("depth_tex", fp.inputs.depth), ("normal_tex", fp.inputs.normal), ("hiz_dst", &v0)];
    let key = PipelineKey::Ssrt(Key::BuildHiz);
    rec.record(encoder, key, Uniforms::Frame, &r, Size(hiz.width(), hiz.height()))?;
    for l in 1..hiz.mip_level_count() {
        let (src, dst) = (mip_view(hiz, l - 1), mip_view(hiz, l));
        let size = Size((hiz.width() >> l).max(1), (hiz.height() >> l).max(1));
        let key = PipelineKey::Ssrt(Key::BuildHizLevel);
        rec.record(encoder, key, Uniforms::Frame, &[("hiz_src", &src), ("hiz_dst", &dst)], size)?;
    }
    Ok(())
}

/// `Pass::TraceMirror`: SSRT of the mirror direction over the given radiance, else the
/// diffuse estimate (a distance-only trace reads no radiance), through `hiz` when the plan
/// built it.
pub(crate) fn record_trace(
    rec: &mut Recorder,
    encoder: &mut wgpu::CommandEncoder,
    fp: &FramePass,
    trace_radiance: bool,
    aux: &TraceTextures,
    hiz: Option<&wgpu::Texture>,
    probe: &[wgpu::TextureView; 4],
) -> Result<()> {
    let (inputs, fv) = (fp.inputs, fp.fv);
    let radiance = match (inputs.radiance, trace_radiance) {
        (Some(r), _) => r,
        (None, false) => inputs.mirror.unwrap_or(&fv.dummy),
        (None, true) => &fv.diffuse,
    };
    let (hit, fallback, fill) = (view(&aux.hit), view(&aux.fallback), view(&aux.fill));
    let all_hiz = hiz.map(view);
    let mut r = vec![
        ("depth_tex", inputs.depth),
        ("normal_tex", inputs.normal),
        ("radiance_tex", radiance),
        ("traced_out", &fv.traced),
        ("irradiance_tex", inputs.irradiance),
        ("probe_mips", &probe[0]),
        ("probe_distance_tex", &probe[1]),
        ("probe_prefiltered", &probe[2]),
        ("probe_irradiance", &probe[3]),
        ("hit_out", &hit),
        ("fallback_out", &fallback),
        ("fill_out", &fill),
        ("material_tex", inputs.material),
        ("albedo_tex", inputs.albedo),
        ("lut_tex", &fp.lut),
        ("burley_tex", &fp.burley),
    ];
    if let Some(all) = all_hiz.as_ref() {
        r.push(("hiz_tex", all));
    }
    let key = PipelineKey::Ssrt(Key::TraceMirror { hiz: all_hiz.is_some(), probe: ProbeVariant::of_flags(fp.flags) });
    rec.record(encoder, key, Uniforms::Frame, &r, fp.size)
}

/// The per-cell travel distances of `trace_distance_cells`: ⌈w/2⌉ × ⌈h/2⌉, (distance,
/// depth of the pixel that cast the cell's ray).
pub(crate) fn distance_cells_texture(device: &wgpu::Device, width: u32, height: u32) -> wgpu::Texture {
    let format = wgpu::TextureFormat::Rg32Float;
    float_texture(device, "epbr distance cells", width.div_ceil(2), height.div_ceil(2), format)
}

/// `Pass::TraceDistanceCells`: a given mirror's travel distances, one ray per 2×2 cell,
/// into `cells` ([`distance_cells_texture`]); misses read the probe's distance map where
/// the frame reads the probe.
pub(crate) fn record_distance_cells(
    rec: &mut Recorder,
    encoder: &mut wgpu::CommandEncoder,
    fp: &FramePass,
    cells: &wgpu::Texture,
    probe: &[wgpu::TextureView; 4],
) -> Result<()> {
    let inputs = fp.inputs;
    let out = view(cells);
    let r = [
        ("depth_tex", inputs.depth),
        ("normal_tex", inputs.normal),
        ("irradiance_tex", inputs.irradiance),
        ("probe_distance_tex", &probe[1]),
        ("distance_cells_out", &out),
    ];
    let key = PipelineKey::Ssrt(Key::TraceDistanceCells { probe: fp.flags & params::FLAG_PROBE != 0 });
    rec.record(encoder, key, Uniforms::Frame, &r, Size(cells.width(), cells.height()))
}

/// `Pass::GatherBounce`: the previous composite re-gathered at the traced hits, into the
/// next bounce's mirror.
pub(crate) fn record_gather_bounce(
    rec: &mut Recorder,
    encoder: &mut wgpu::CommandEncoder,
    fp: &FramePass,
    bounce: &BounceTextures,
    aux: &TraceTextures,
) -> Result<()> {
    let (radiance_prev, mirror_next) = (view(&bounce.radiance), view(&bounce.mirror));
    let (hit, fallback) = (view(&aux.hit), view(&aux.fallback));
    let r = [
        ("depth_tex", fp.inputs.depth),
        ("normal_tex", fp.inputs.normal),
        ("radiance_tex", &radiance_prev),
        ("traced_out", &mirror_next),
        ("traced_in", &fp.fv.traced),
        ("hit_in", &hit),
        ("fallback_in", &fallback),
    ];
    rec.record(encoder, PipelineKey::Ssrt(Key::GatherBounce), Uniforms::Frame, &r, fp.size)
}
