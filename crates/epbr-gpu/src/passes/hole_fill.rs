//! `shaders/hole_fill.wgsl`: pull-push hole filling of the mirror layer (`fill_pull_base`,
//! `fill_pull`, `fill_push`).

use super::{FramePass, Module, PassDesc, PipelineKey, Recorder, Size, Uniforms};
use crate::error::Result;
use crate::resources::{float_texture, mip_view, pyramid_chains, view};
use crate::shaders;
use epbr_core::plan::Pass;
use epbr_core::Settings;

/// The pipelines of `hole_fill.wgsl`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum Key {
    PullBase,
    Pull,
    Push,
}

impl Key {
    pub fn describe(self) -> PassDesc {
        let (entry, pass) = match self {
            Key::PullBase => ("fill_pull_base", Pass::FillPull),
            Key::Pull => ("fill_pull", Pass::FillPull),
            Key::Push => ("fill_push", Pass::FillPush),
        };
        PassDesc { entry, pass: Some(pass), module: Module::f32(shaders::HOLE_FILL), constants: Vec::new() }
    }
}

/// The farther-surface pyramid (mip m = level m+1) and the per-pixel fill.
#[derive(Clone)]
pub(crate) struct Textures {
    /// Colour, position, normal.
    pub chains: [wgpu::Texture; 3],
    pub fill: wgpu::Texture,
    pub fill_position: wgpu::Texture,
}

impl Textures {
    pub fn new(device: &wgpu::Device, width: u32, height: u32, settings: &Settings) -> Self {
        let levels = epbr_core::pyramid::fill_levels(width as usize, height as usize, settings.max_radius_px) as u32;
        let f32s = wgpu::TextureFormat::Rgba32Float;
        Self {
            chains: pyramid_chains(device, "fill", width, height, levels),
            fill: float_texture(device, "epbr hole fill", width, height, f32s),
            fill_position: float_texture(device, "epbr hole fill position", width, height, f32s),
        }
    }
}

/// A pyramid's pull: `base` builds level 1 from the full-resolution `source` (bound
/// under its WGSL name) and the geometry, `level` each further level from the one
/// below, one dispatch per level. `chains[k]` is read as `parts[k].0` and written as
/// `parts[k].1` (hole_fill.wgsl's three chains, tail.wgsl's two).
#[allow(clippy::too_many_arguments)]
pub(crate) fn record_pull(
    rec: &mut Recorder,
    encoder: &mut wgpu::CommandEncoder,
    fp: &FramePass,
    chains: &[wgpu::Texture],
    parts: &[(&str, &str)],
    source: (&str, &wgpu::TextureView),
    base: PipelineKey,
    level: PipelineKey,
) -> Result<()> {
    let level_views = |l: u32| chains.iter().map(|t| mip_view(t, l)).collect::<Vec<_>>();
    let first = level_views(0);
    let mut r = vec![source, ("depth_tex", fp.inputs.depth), ("normal_tex", fp.inputs.normal)];
    r.extend(parts.iter().map(|p| p.1).zip(&first));
    let (cw, ch) = (chains[0].width(), chains[0].height());
    rec.record(encoder, base, Uniforms::Frame, &r, Size(cw, ch))?;
    for l in 1..chains[0].mip_level_count() {
        let (below, this) = (level_views(l - 1), level_views(l));
        let inputs = parts.iter().map(|p| p.0).zip(&below);
        let r: Vec<(&str, &wgpu::TextureView)> = inputs.chain(parts.iter().map(|p| p.1).zip(&this)).collect();
        rec.record(encoder, level, Uniforms::Frame, &r, Size((cw >> l).max(1), (ch >> l).max(1)))?;
    }
    Ok(())
}

/// `Pass::FillPull`: the farther-surface pyramid of `mirror`, one dispatch per level.
pub(crate) fn record_fill_pull(
    rec: &mut Recorder,
    encoder: &mut wgpu::CommandEncoder,
    fp: &FramePass,
    fill: &Textures,
    mirror: &wgpu::TextureView,
) -> Result<()> {
    let (base, level) = (PipelineKey::HoleFill(Key::PullBase), PipelineKey::HoleFill(Key::Pull));
    let parts =
        [("pyramid_color", "out_color"), ("pyramid_position", "out_position"), ("pyramid_normal", "out_normal")];
    record_pull(rec, encoder, fp, &fill.chains, &parts, ("mirror_tex", mirror), base, level)
}

/// `Pass::FillPush`: each pixel's estimate of the surface hidden behind it.
pub(crate) fn record_fill_push(
    rec: &mut Recorder,
    encoder: &mut wgpu::CommandEncoder,
    fp: &FramePass,
    fill: &Textures,
) -> Result<()> {
    let [ca, pa, na] = fill.chains.each_ref().map(view);
    let (out_color, out_position) = (view(&fill.fill), view(&fill.fill_position));
    let r = [
        ("depth_tex", fp.inputs.depth),
        ("pyramid_color", &ca),
        ("pyramid_position", &pa),
        ("pyramid_normal", &na),
        ("out_color", &out_color),
        ("out_position", &out_position),
    ];
    rec.record(encoder, PipelineKey::HoleFill(Key::Push), Uniforms::Frame, &r, fp.size)
}
