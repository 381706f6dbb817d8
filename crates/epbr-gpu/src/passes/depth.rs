//! `shaders/depth.wgsl`: an engine's hardware depth buffer to distances (`linearize_depth`).

use super::{FramePass, Module, PassDesc, PipelineKey, Recorder, Uniforms};
use crate::error::Result;
use crate::shaders;
use epbr_core::plan::Pass;

pub(crate) fn describe() -> PassDesc {
    PassDesc {
        entry: "linearize_depth",
        pass: Some(Pass::LinearizeDepth),
        module: Module::f32(shaders::DEPTH),
        constants: Vec::new(),
    }
}

/// The R32F distances the frame's other passes read.
pub(crate) fn texture(device: &wgpu::Device, width: u32, height: u32) -> wgpu::Texture {
    crate::resources::float_texture(device, "epbr distances from depth", width, height, wgpu::TextureFormat::R32Float)
}

/// `Pass::LinearizeDepth`: `hardware` (the caller's depth buffer) into `distances`.
pub(crate) fn record(
    rec: &mut Recorder,
    encoder: &mut wgpu::CommandEncoder,
    fp: &FramePass,
    hardware: &wgpu::TextureView,
    distances: &wgpu::TextureView,
) -> Result<()> {
    let r = [("hardware_depth_tex", hardware), ("depth_out", distances)];
    rec.record(encoder, PipelineKey::Depth, Uniforms::Frame, &r, fp.size)
}
