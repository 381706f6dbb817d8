//! `shaders/tail.wgsl`: the lobe's tail beyond the blur's core, gathered from a
//! multi-scale pyramid (`tail_pull_base`, `tail_pull`, `blur_tail`, or `blur_tail_coarse`,
//! `blur_tail_upsample` and `blur_tail_fallback`).

use super::{
    flag, hole_fill, kernel_shape, store_max, FramePass, Module, PassDesc, PipelineKey, Recorder, Size, Uniforms, Work,
};
use crate::error::Result;
use crate::resources::{float_texture, tail_chains, texture_bytes, view};
use crate::shaders::{self, StorageFormat};
use epbr_core::plan::Pass;
use epbr_core::settings::{KernelMode, KernelShape, TailReads};
use epbr_core::Settings;
use wgpu::util::DeviceExt;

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
        fine_reads: bool,
        exact: bool,
        edges_missing: bool,
        storage: StorageFormat,
        shape: KernelShape,
    },
}

/// Where the tail is gathered: at every pixel (`blur_tail`), or with a `Settings::tail_stride`
/// above 1 at one pixel a cell (`blur_tail_coarse`), spread to the rest
/// (`blur_tail_upsample`), and at the pixels the upsample listed (`blur_tail_fallback`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum Gather {
    Whole,
    Coarse,
    Upsample,
    Fallback,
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
            Key::BlurTail {
                gather,
                bilateral,
                bilinear,
                finest_level,
                fine_reads,
                exact,
                edges_missing,
                storage,
                shape,
            } => PassDesc {
                entry: match gather {
                    Gather::Whole => "blur_tail",
                    Gather::Coarse => "blur_tail_coarse",
                    Gather::Upsample => "blur_tail_upsample",
                    Gather::Fallback => "blur_tail_fallback",
                },
                pass: Some(if bilateral { Pass::BlurMirrorTail } else { Pass::BlurBackgroundTail }),
                module: Module { storage, ..Module::f32(shaders::TAIL) },
                constants: vec![
                    ("STORE_MAX", store_max(storage)),
                    ("BILATERAL", flag(bilateral)),
                    ("BILINEAR", flag(bilinear)),
                    ("FINEST_LEVEL", f64::from(finest_level)),
                    ("FINE_READS", flag(fine_reads)),
                    ("EXACT_CORE", flag(exact)),
                    ("EDGES_MISSING", flag(edges_missing)),
                    ("KERNEL_SHAPE", kernel_shape(shape)),
                ],
            },
        }
    }
}

/// The tail's pyramid (colour and weight, packed geometry: [`crate::resources::tail_chains`];
/// mip m = level m + 1), and with
/// `Settings::tail_stride` > 1 the coarse cells' tails (`RGBA32F` colour and weight per
/// unit of tail mass; `RGBA32F` counted mass per unit of tail mass, the representative's
/// depth and octahedral normal) and the fallback's list.
#[derive(Clone)]
pub(crate) struct Textures {
    pub chains: [wgpu::Texture; 2],
    pub coarse: Option<Coarse>,
}

/// What the strided tail adds: the coarse cells' tails, and the pixels the upsample lists
/// for `blur_tail_fallback` (a count and one linear index per pixel, capacity for every
/// pixel) with that dispatch's workgroup counts (x raised by the upsample; y, z = 1).
#[derive(Clone)]
pub(crate) struct Coarse {
    pub cells: [wgpu::Texture; 2],
    pub fallback_list: wgpu::Buffer,
    pub fallback_args: wgpu::Buffer,
}

impl Textures {
    pub fn new(device: &wgpu::Device, width: u32, height: u32, settings: &Settings) -> Self {
        let levels = epbr_core::pyramid::tail_levels(width as usize, height as usize, settings.tail_levels) as u32;
        let coarse = (settings.tail_stride > 1).then(|| {
            let (cw, ch) = (width.div_ceil(settings.tail_stride), height.div_ceil(settings.tail_stride));
            let storage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
            Coarse {
                cells: [
                    float_texture(device, "epbr tail coarse colour", cw, ch, wgpu::TextureFormat::Rgba32Float),
                    float_texture(device, "epbr tail coarse geometry", cw, ch, wgpu::TextureFormat::Rgba32Float),
                ],
                fallback_list: device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("epbr tail fallback list"),
                    size: 4 * (1 + u64::from(width) * u64::from(height)),
                    usage: storage,
                    mapped_at_creation: false,
                }),
                fallback_args: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("epbr tail fallback dispatch"),
                    contents: bytemuck::cast_slice(&[0u32, 1, 1]),
                    usage: storage | wgpu::BufferUsages::INDIRECT,
                }),
            }
        });
        Self { chains: tail_chains(device, width, height, levels), coarse }
    }

    /// Bytes of GPU memory held (every mip and buffer), by part: the pyramid, the coarse
    /// cells' tails and the fallback's list.
    pub fn breakdown(&self) -> [(&'static str, u64); 3] {
        let cells = self.coarse.iter().flat_map(|c| c.cells.iter()).map(texture_bytes).sum();
        let list = self.coarse.iter().map(|c| c.fallback_list.size() + c.fallback_args.size()).sum();
        [
            ("tail pyramid", self.chains.iter().map(texture_bytes).sum()),
            ("tail coarse cells", cells),
            ("tail fallback list", list),
        ]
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
    let parts = [("pyramid_color", "out_color"), ("pyramid_geometry", "out_geometry")];
    hole_fill::record_pull(rec, encoder, fp, &tail.chains, &parts, ("src_tex", layer), base, level)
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
    let [pc, pg] = tail.chains.each_ref().map(view);
    let ellipse = if bilateral { &fp.fv.ellipse_mirror } else { &fp.fv.ellipse_background };
    let r = vec![
        ("src_tex", src),
        ("depth_tex", fp.inputs.depth),
        ("normal_tex", fp.inputs.normal),
        ("pyramid_color", &pc),
        ("pyramid_geometry", &pg),
        ("core_tex", core),
        ("ellipse_tex", ellipse),
        ("dst", dst),
    ];
    let levels = tail.chains[0].mip_level_count();
    let stride = fp.settings.tail_stride;
    let key = |gather| {
        PipelineKey::Tail(Key::BlurTail {
            gather,
            bilateral,
            bilinear: fp.settings.tail_reads == TailReads::Bilinear,
            finest_level: fp.settings.tail_finest_level,
            // A ring that does not take the core reads a level of at least
            // min(finest, levels): narrower than the stride, the upsample gathers it.
            fine_reads: 1u64 << fp.settings.tail_finest_level.min(levels) < u64::from(stride),
            exact: fp.settings.kernel_mode == KernelMode::Exact2d,
            edges_missing: fp.edges_missing(bilateral),
            storage: fp.precision.storage(),
            shape: fp.settings.kernel_shape,
        })
    };
    match &tail.coarse {
        Some(coarse) => {
            let [colour, geometry] = coarse.cells.each_ref().map(view);
            let cells = Size(coarse.cells[0].width(), coarse.cells[0].height());
            let out = [r.clone(), vec![("coarse_out", &colour), ("coarse_geometry_out", &geometry)]].concat();
            rec.record(encoder, key(Gather::Coarse), Uniforms::Frame, &out, cells)?;
            // The list's count and the fallback's workgroups start at 0 for each tail.
            encoder.clear_buffer(&coarse.fallback_list, 0, Some(4));
            encoder.clear_buffer(&coarse.fallback_args, 0, Some(4));
            let list = [("fallback_list", &coarse.fallback_list)];
            let up = [r.clone(), vec![("coarse_tex", &colour), ("coarse_geometry_tex", &geometry)]].concat();
            let buffers = [list[0], ("fallback_args", &coarse.fallback_args)];
            rec.record_with_buffers(
                encoder,
                key(Gather::Upsample),
                Uniforms::Frame,
                &up,
                &buffers,
                Work::Grid(fp.size),
            )?;
            let work = Work::Indirect(&coarse.fallback_args);
            rec.record_with_buffers(encoder, key(Gather::Fallback), Uniforms::Frame, &r, &list, work)
        }
        None => rec.record(encoder, key(Gather::Whole), Uniforms::Frame, &r, fp.size),
    }
}
