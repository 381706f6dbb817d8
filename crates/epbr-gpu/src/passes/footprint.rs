//! `shaders/footprint.wgsl`: each pixel's kernel ellipses (`footprint`).

use super::{FramePass, Module, PassDesc, PipelineKey, Recorder, Uniforms};
use crate::error::Result;
use crate::params;
use crate::shaders;
use epbr_core::plan::Pass;

pub(crate) fn describe() -> PassDesc {
    PassDesc {
        entry: "footprint",
        pass: Some(Pass::Footprint),
        module: Module::f32(shaders::FOOTPRINT),
        constants: Vec::new(),
    }
}

/// `Pass::Footprint`: the mirror and background kernels of every pixel.
pub(crate) fn record(rec: &mut Recorder, encoder: &mut wgpu::CommandEncoder, fp: &FramePass) -> Result<()> {
    let (inputs, fv) = (fp.inputs, fp.fv);
    let traced_distance = fp.flags & params::FLAG_TRACED_DISTANCE != 0;
    let cells = fp.flags & params::FLAG_DISTANCE_CELLS != 0;
    let r = [
        ("depth_tex", inputs.depth),
        ("normal_tex", inputs.normal),
        ("material_tex", inputs.material),
        ("distance_tex", inputs.distances.unwrap_or(&fv.dummy)),
        ("traced_tex", if traced_distance { &fv.traced } else { &fv.dummy }),
        ("mirror_out", &fv.ellipse_mirror),
        ("background_out", &fv.ellipse_background),
        ("distance_cells_tex", if cells { &fv.distance_cells } else { &fv.dummy }),
    ];
    rec.record(encoder, PipelineKey::Footprint, Uniforms::Frame, &r, fp.size)
}
