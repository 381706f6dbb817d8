//! `shaders/composite.wgsl`: the layers summed into the image (`composite`), and the
//! diffuse estimate SSRT traces without a radiance image (`estimate_radiance`).

use super::{store_max, FramePass, Module, PassDesc, PipelineKey, Recorder, Uniforms};
use crate::error::Result;
use crate::shaders::{self, StorageFormat};
use epbr_core::plan::Pass;

/// The pipelines of `composite.wgsl`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum Key {
    /// `layers`: also write the diffuse, specular and transmission layers; `output`: the
    /// format of the textures it writes.
    Composite {
        layers: bool,
        output: StorageFormat,
    },
    EstimateRadiance,
}

impl Key {
    pub fn describe(self) -> PassDesc {
        match self {
            Key::Composite { layers, output } => PassDesc {
                entry: "composite",
                pass: Some(Pass::Composite),
                module: Module { layers, storage: output, ..Module::f32(shaders::COMPOSITE) },
                constants: vec![("STORE_MAX", store_max(output))],
            },
            Key::EstimateRadiance => PassDesc {
                entry: "estimate_radiance",
                pass: Some(Pass::EstimateRadiance),
                module: Module::f32(shaders::COMPOSITE),
                constants: Vec::new(),
            },
        }
    }
}

/// The bindings of `composite.wgsl` with the given mirror and background layers, into `out`.
fn resources<'a>(
    fp: &'a FramePass,
    background: &'a wgpu::TextureView,
    mirror: &'a wgpu::TextureView,
    probe_fill: &'a wgpu::TextureView,
    out: &'a wgpu::TextureView,
) -> Vec<(&'static str, &'a wgpu::TextureView)> {
    let (inputs, fv) = (fp.inputs, fp.fv);
    vec![
        ("albedo_tex", inputs.albedo),
        ("normal_tex", inputs.normal),
        ("depth_tex", inputs.depth),
        ("material_tex", inputs.material),
        ("irradiance_tex", inputs.irradiance),
        ("mirror_tex", mirror),
        ("background_tex", background),
        ("sky_tex", inputs.background.unwrap_or(&fv.dummy)),
        ("lut_tex", &fp.lut),
        ("burley_tex", &fp.burley),
        ("image_out", out),
        ("emission_tex", inputs.emission.unwrap_or(&fv.dummy)),
        ("probe_fill_tex", probe_fill),
        ("mirror_root_tex", &fv.root_horizontal),
    ]
}

/// `Pass::EstimateRadiance`: the frame's diffuse estimate, into `FrameViews::diffuse`.
pub(crate) fn record_estimate_radiance(
    rec: &mut Recorder,
    encoder: &mut wgpu::CommandEncoder,
    fp: &FramePass,
    background: &wgpu::TextureView,
) -> Result<()> {
    let fv = fp.fv;
    let r = resources(fp, background, &fv.dummy, &fv.dummy, &fv.diffuse);
    rec.record(encoder, PipelineKey::Composite(Key::EstimateRadiance), Uniforms::Frame, &r, fp.size)
}

/// `Pass::Composite` into `out`, and into `layers` (diffuse, specular, transmission) when
/// given; `probe_fill`: the trace's prefiltered fill (or the unused binding).
#[allow(clippy::too_many_arguments)]
pub(crate) fn record(
    rec: &mut Recorder,
    encoder: &mut wgpu::CommandEncoder,
    fp: &FramePass,
    background: &wgpu::TextureView,
    mirror: &wgpu::TextureView,
    probe_fill: &wgpu::TextureView,
    out: &wgpu::TextureView,
    layers: Option<[&wgpu::TextureView; 3]>,
) -> Result<()> {
    let mut r = resources(fp, background, mirror, probe_fill, out);
    if let Some([d, s, t]) = layers {
        r.extend([("diffuse_out", d), ("specular_out", s), ("transmission_out", t)]);
    }
    let output = match out.texture().format() {
        wgpu::TextureFormat::Rgba16Float => StorageFormat::Rgba16Float,
        _ => StorageFormat::Rgba32Float,
    };
    let key = Key::Composite { layers: layers.is_some(), output };
    rec.record(encoder, PipelineKey::Composite(key), Uniforms::Frame, &r, fp.size)
}
