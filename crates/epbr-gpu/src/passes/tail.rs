//! `shaders/tail.wgsl`: the lobe's tail beyond the blur's core, gathered from a
//! multi-scale pyramid (`tail_pull_base`, `tail_pull`, `blur_tail`).

use super::{flag, hole_fill, store_max, FramePass, Module, PassDesc, PipelineKey, Recorder, Size, Uniforms};
use crate::error::Result;
use crate::resources::{float_texture, pyramid_chains, view};
use crate::shaders::{self, StorageFormat};
use epbr_core::plan::Pass;
use epbr_core::settings::{KernelMode, TailReads};
use epbr_core::Settings;

/// The pipelines of `tail.wgsl`; `bilateral`: the mirror layer (depth/normal weights),
/// else the background.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum Key {
    TailPullBase {
        bilateral: bool,
    },
    TailPull {
        bilateral: bool,
    },
    BlurTail {
        gather: Gather,
        bilateral: bool,
        bilinear: bool,
        finest_level: u32,
        exact: bool,
        edges_missing: bool,
        storage: StorageFormat,
    },
}

/// Where the tail is gathered: at every pixel (`blur_tail`), or with `Settings::tail_stride`
/// > 1 at one pixel a cell (`blur_tail_coarse`) and spread to the rest (`blur_tail_upsample`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum Gather {
    Whole,
    Coarse,
    Upsample,
}

impl Key {
    pub fn describe(self) -> PassDesc {
        let pull = |bilateral| if bilateral { Pass::TailPull } else { Pass::TailPullBackground };
        match self {
            Key::TailPullBase { bilateral } | Key::TailPull { bilateral } => PassDesc {
                entry: if matches!(self, Key::TailPullBase { .. }) { "tail_pull_base" } else { "tail_pull" },
                pass: Some(pull(bilateral)),
                module: Module::f32(shaders::TAIL),
                constants: vec![("BILATERAL", flag(bilateral))],
            },
            Key::BlurTail { gather, bilateral, bilinear, finest_level, exact, edges_missing, storage } => PassDesc {
                entry: match gather {
                    Gather::Whole => "blur_tail",
                    Gather::Coarse => "blur_tail_coarse",
                    Gather::Upsample => "blur_tail_upsample",
                },
                pass: Some(if bilateral { Pass::BlurMirrorTail } else { Pass::BlurBackgroundTail }),
                module: Module { storage, ..Module::f32(shaders::TAIL) },
                constants: vec![
                    ("STORE_MAX", store_max(storage)),
                    ("BILATERAL", flag(bilateral)),
                    ("BILINEAR", flag(bilinear)),
                    ("FINEST_LEVEL", f64::from(finest_level)),
                    ("EXACT_CORE", flag(exact)),
                    ("EDGES_MISSING", flag(edges_missing)),
                ],
            },
        }
    }
}

/// The tail's pyramid (colour, position, normal; mip m = level m + 1), and with
/// `Settings::tail_stride` > 1 the coarse cells' tails (`RGBA32F` colour and weight per
/// unit of tail mass; `RGBA32F` counted mass per unit of tail mass, the representative's
/// depth and octahedral normal).
#[derive(Clone)]
pub(crate) struct Textures {
    pub chains: [wgpu::Texture; 3],
    pub coarse: Option<[wgpu::Texture; 2]>,
}

impl Textures {
    pub fn new(device: &wgpu::Device, width: u32, height: u32, settings: &Settings) -> Self {
        let levels = epbr_core::pyramid::tail_levels(width as usize, height as usize, settings.tail_levels) as u32;
        let coarse = (settings.tail_stride > 1).then(|| {
            let (cw, ch) = (width.div_ceil(settings.tail_stride), height.div_ceil(settings.tail_stride));
            [
                float_texture(device, "epbr tail coarse colour", cw, ch, wgpu::TextureFormat::Rgba32Float),
                float_texture(device, "epbr tail coarse geometry", cw, ch, wgpu::TextureFormat::Rgba32Float),
            ]
        });
        Self { chains: pyramid_chains(device, "tail", width, height, levels), coarse }
    }
}

/// `Pass::TailPull` (`bilateral`: the mirror layer and the geometry) or
/// `Pass::TailPullBackground`: the tail's pyramid of `layer`, one dispatch per level.
pub(crate) fn record_tail_pull(
    rec: &mut Recorder,
    encoder: &mut wgpu::CommandEncoder,
    fp: &FramePass,
    tail: &Textures,
    bilateral: bool,
    layer: &wgpu::TextureView,
) -> Result<()> {
    let base = PipelineKey::Tail(Key::TailPullBase { bilateral });
    let level = PipelineKey::Tail(Key::TailPull { bilateral });
    hole_fill::record_pull(rec, encoder, fp, &tail.chains, ("src_tex", layer), base, level)
}

/// `Pass::BlurMirrorTail` (`bilateral`) or `Pass::BlurBackgroundTail`: the core
/// (`core`) combined with the tail gathered from the pyramid of `src`, into `dst`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn record_blur_tail(
    rec: &mut Recorder,
    encoder: &mut wgpu::CommandEncoder,
    fp: &FramePass,
    tail: &Textures,
    bilateral: bool,
    src: &wgpu::TextureView,
    core: &wgpu::TextureView,
    dst: &wgpu::TextureView,
) -> Result<()> {
    let [pc, pp, pn] = tail.chains.each_ref().map(view);
    let ellipse = if bilateral { &fp.fv.ellipse_mirror } else { &fp.fv.ellipse_background };
    let r = vec![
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
    let key = |gather| {
        PipelineKey::Tail(Key::BlurTail {
            gather,
            bilateral,
            bilinear: fp.settings.tail_reads == TailReads::Bilinear,
            finest_level: fp.settings.tail_finest_level,
            exact: fp.settings.kernel_mode == KernelMode::Exact2d,
            edges_missing: fp.edges_missing(bilateral),
            storage: fp.precision.storage(),
        })
    };
    match &tail.coarse {
        Some(coarse) => {
            let [colour, geometry] = coarse.each_ref().map(view);
            let cells = Size(coarse[0].width(), coarse[0].height());
            let out = [r.clone(), vec![("coarse_out", &colour), ("coarse_geometry_out", &geometry)]].concat();
            rec.record(encoder, key(Gather::Coarse), Uniforms::Frame, &out, cells)?;
            let up = [r, vec![("coarse_tex", &colour), ("coarse_geometry_tex", &geometry)]].concat();
            rec.record(encoder, key(Gather::Upsample), Uniforms::Frame, &up, fp.size)
        }
        None => rec.record(encoder, key(Gather::Whole), Uniforms::Frame, &r, fp.size),
    }
}
