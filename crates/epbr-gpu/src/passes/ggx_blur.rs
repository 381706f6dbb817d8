//! `shaders/ggx_blur.wgsl`: the blur's core, the separable pair (`blur_vertical`,
//! `blur_horizontal`) or the exact 2D kernel (`blur_exact_2d`), over the mirror layer
//! (bilateral) or the background layer.

use super::{flag, hole_fill, kernel_shape, store_max, FramePass, Module, PassDesc, PipelineKey, Recorder, Uniforms};
use crate::error::Result;
use crate::frame::Precision;
use crate::resources::view;
use crate::shaders::{self, StorageFormat};
use epbr_core::plan::Pass;
use epbr_core::settings::KernelShape;

/// Which blur entry point.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum Direction {
    Vertical,
    Horizontal,
    Exact2d,
}

/// A blur pipeline: `bilateral` for the mirror layer (depth/normal weights, coverage edges,
/// hole fill), else the background layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) struct Key {
    direction: Direction,
    bilateral: bool,
    edges_missing: bool,
    hole_fill: bool,
    storage: StorageFormat,
    f16_accumulator: bool,
    shape: KernelShape,
    /// The normal's alpha holds the distances: the bilateral taps read no depth texture.
    depth_in_normal: bool,
    /// The mirror blur also keeps its square-root means (`CoverageFill::LobeIrradianceRobust`).
    robust_fill: bool,
}

impl Key {
    pub fn describe(self) -> PassDesc {
        let Key {
            direction,
            bilateral,
            edges_missing,
            hole_fill,
            storage,
            f16_accumulator,
            shape,
            depth_in_normal,
            robust_fill,
        } = self;
        let (entry, pass) = match (direction, bilateral) {
            (Direction::Vertical, true) => ("blur_vertical", Pass::BlurMirrorVertical),
            (Direction::Horizontal, true) => ("blur_horizontal", Pass::BlurMirrorHorizontal),
            (Direction::Exact2d, true) => ("blur_exact_2d", Pass::BlurMirrorExact2d),
            (Direction::Vertical, false) => ("blur_vertical", Pass::BlurBackgroundVertical),
            (Direction::Horizontal, false) => ("blur_horizontal", Pass::BlurBackgroundHorizontal),
            (Direction::Exact2d, false) => ("blur_exact_2d", Pass::BlurBackgroundExact2d),
        };
        PassDesc {
            entry,
            pass: Some(pass),
            module: Module { storage, f16_accumulator, ..Module::f32(shaders::GGX_BLUR) },
            constants: vec![
                ("STORE_MAX", store_max(storage)),
                ("BILATERAL", flag(bilateral)),
                // Vertical runs first: see epbr_core::reference::convolve.
                ("FIRST_PASS", flag(direction != Direction::Horizontal)),
                ("EDGES_MISSING", flag(edges_missing)),
                ("HOLE_FILL", flag(hole_fill)),
                ("F16_ACCUMULATOR", flag(f16_accumulator)),
                ("KERNEL_SHAPE", kernel_shape(shape)),
                ("DEPTH_IN_NORMAL", flag(depth_in_normal)),
                ("ROBUST_FILL", flag(robust_fill)),
            ],
        }
    }
}

/// One blur pass of the mirror (`bilateral`: depth/normal weights, coverage edges and,
/// with `fill`, hole fill; with the robust fill also the square-root means, from
/// `FrameViews::root_vertical` in the second pass, into it in the first and into
/// `root_horizontal` in the last) or of the background layer, `src` → `dst`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn record(
    rec: &mut Recorder,
    encoder: &mut wgpu::CommandEncoder,
    fp: &FramePass,
    direction: Direction,
    bilateral: bool,
    fill: Option<&hole_fill::Textures>,
    src: &wgpu::TextureView,
    dst: &wgpu::TextureView,
) -> Result<()> {
    let fv = fp.fv;
    let robust_fill = bilateral && fp.robust_fill;
    // Unused root bindings read the 1×1 binding and write the root sink.
    let (root_src, root_dst) = match (robust_fill, direction) {
        (false, _) => (&fv.dummy, &fv.root_sink),
        (true, Direction::Vertical) => (&fv.dummy, &fv.root_vertical),
        (true, Direction::Horizontal) => (&fv.root_vertical, &fv.root_horizontal),
        (true, Direction::Exact2d) => (&fv.dummy, &fv.root_horizontal),
    };
    // Only the mirror blur fills holes (the background has no bilateral weights).
    let fill = fill.filter(|_| bilateral).map(|f| (view(&f.fill), view(&f.fill_position)));
    let hole_fill = fill.is_some();
    let (fill_view, fill_position_view) = fill.as_ref().map_or((&fv.dummy, &fv.dummy), |(a, b)| (a, b));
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
        ("root_src_tex", root_src),
        ("root_dst", root_dst),
    ];
    let key = Key {
        direction,
        bilateral,
        edges_missing: fp.edges_missing(bilateral),
        hole_fill,
        storage: fp.precision.storage(),
        // f16 sums over (2R+1)² taps lose ~1e-2 (measured p99.9 8.8e-3 at R = 16): the
        // exact kernel keeps f32 accumulators in every precision.
        f16_accumulator: fp.precision == Precision::F16Arithmetic && direction != Direction::Exact2d,
        shape: fp.settings.kernel_shape,
        // Only the mirror's blur reads depth and normal at its taps.
        depth_in_normal: bilateral && fp.depth_in_normal,
        robust_fill,
    };
    rec.record(encoder, PipelineKey::Blur(key), Uniforms::Frame, &r, fp.size)
}
