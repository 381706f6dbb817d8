//! `shaders/probe.wgsl`: the radiance probe's import (`probe_import`,
//! `probe_import_cube`), box mips (`probe_downsample`), GGX-prefiltered levels
//! (`prefilter_probe`) and irradiance (`irradiance_probe`), recorded by `set_probe`.

use super::{Module, PassDesc, PipelineKey, Recorder, Size, Uniforms};
use crate::error::Result;
use crate::probe::{ProbeInput, ProbeLayout};
use crate::resources::{mip_view, view};
use crate::shaders;
use epbr_core::plan::Pass;

/// The pipelines of `probe.wgsl`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum Key {
    ProbeImport,
    ProbeImportCube,
    ProbeDownsample,
    PrefilterProbe,
    IrradianceProbe,
}

impl Key {
    pub fn describe(self) -> PassDesc {
        let (entry, pass) = match self {
            Key::ProbeImport => ("probe_import", None),
            Key::ProbeImportCube => ("probe_import_cube", None),
            Key::ProbeDownsample => ("probe_downsample", Some(Pass::ProbeDownsample)),
            Key::PrefilterProbe => ("prefilter_probe", Some(Pass::PrefilterProbe)),
            Key::IrradianceProbe => ("irradiance_probe", Some(Pass::PrefilterProbe)),
        };
        PassDesc { entry, pass, module: Module::f32(shaders::PROBE), constants: Vec::new() }
    }
}

/// The compositor's copy of a probe being installed.
pub(crate) struct Targets<'a> {
    pub mips: &'a wgpu::Texture,
    pub distance: &'a wgpu::Texture,
    pub prefiltered: &'a wgpu::Texture,
    pub irradiance: &'a wgpu::Texture,
    /// Unused bindings of the import (a 2D R32 texture and a 6-layer cube).
    pub dummy_r32: &'a wgpu::Texture,
    pub dummy_cube: &'a wgpu::Texture,
}

/// The probe passes of `set_probe`: import, box mips, prefiltered levels and, when
/// `irradiance` is set, the probe's irradiance.
pub(crate) fn record(
    rec: &mut Recorder,
    encoder: &mut wgpu::CommandEncoder,
    probe: &ProbeInput,
    t: &Targets,
    irradiance: bool,
    Size(w, h): Size,
) -> Result<()> {
    let key = |k| PipelineKey::Probe(k);
    let mip_count = t.mips.mip_level_count();
    let (m0, dist_view) = (mip_view(t.mips, 0), view(t.distance));
    match probe.layout {
        ProbeLayout::Equirect => {
            let dummy = view(t.dummy_r32);
            let resources = [
                ("source_tex", probe.radiance),
                ("source_distance_tex", probe.distance.unwrap_or(&dummy)),
                ("radiance_out", &m0),
                ("distance_out", &dist_view),
            ];
            rec.record(encoder, key(Key::ProbeImport), Uniforms::Probe, &resources, Size(w, h))?;
        }
        ProbeLayout::Cube => {
            let dummy = t.dummy_cube.create_view(&wgpu::TextureViewDescriptor {
                dimension: Some(wgpu::TextureViewDimension::Cube),
                ..Default::default()
            });
            let resources = [
                ("source_cube", probe.radiance),
                ("source_distance_cube", probe.distance.unwrap_or(&dummy)),
                ("radiance_out", &m0),
                ("distance_out", &dist_view),
            ];
            rec.record(encoder, key(Key::ProbeImportCube), Uniforms::Probe, &resources, Size(w, h))?;
        }
    }
    for l in 1..mip_count {
        let (src, dst) = (mip_view(t.mips, l - 1), mip_view(t.mips, l));
        let size = Size((w >> l).max(1), (h >> l).max(1));
        let resources = [("source_tex", &src), ("radiance_out", &dst)];
        rec.record(encoder, key(Key::ProbeDownsample), Uniforms::Probe, &resources, size)?;
    }
    encoder.copy_texture_to_texture(
        t.mips.as_image_copy(),
        t.prefiltered.as_image_copy(),
        wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
    );
    let all_mips = view(t.mips);
    for l in 1..t.prefiltered.mip_level_count() {
        let dst = mip_view(t.prefiltered, l);
        let size = Size((w >> l).max(1), (h >> l).max(1));
        let resources = [("mips_tex", &all_mips), ("radiance_out", &dst)];
        rec.record(encoder, key(Key::PrefilterProbe), Uniforms::Probe, &resources, size)?;
    }
    if irradiance {
        let dst = view(t.irradiance);
        let resources = [("mips_tex", &all_mips), ("radiance_out", &dst)];
        let size = Size(t.irradiance.width(), t.irradiance.height());
        rec.record(encoder, key(Key::IrradianceProbe), Uniforms::Probe, &resources, size)?;
    }
    Ok(())
}
