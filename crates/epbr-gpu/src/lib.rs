//! epbr-gpu: the ePBR composite on wgpu compute shaders, embeddable on the caller's
//! device and queue, with the caller's textures and no CPU round trip.
//!
//! ```no_run
//! # fn demo(device: &wgpu::Device, queue: &wgpu::Queue, inputs: &epbr_gpu::FrameInputs,
//! #         outputs: &epbr_gpu::FrameOutputs, frame: &epbr_gpu::Frame) -> epbr_gpu::Result<()> {
//! let mut compositor = epbr_gpu::Compositor::new(device, queue, epbr_core::Settings::default())?;
//! let mut encoder = device.create_command_encoder(&Default::default());
//! compositor.encode(&mut encoder, frame, inputs, outputs)?;
//! queue.submit([encoder.finish()]);
//! # Ok(()) }
//! ```
//!
//! Input textures are read with `textureLoad` as unfilterable floats: any float format
//! (`Rgba32Float`, `Rgba16Float`, `R32Float`, `Rgba8Unorm`...) with `TEXTURE_BINDING`.
//! Normals are unit camera-space vectors (−Z forward, +Y up), depth is the Euclidean
//! distance (0 = nothing hit), `material` is (roughness, metallic, transparency, _),
//! `distances` is (mirror distance, background distance, _, _) with ≥ 1e9 meaning
//! escaped. Outputs are `Rgba32Float` with `STORAGE_BINDING`.

mod compositor;
pub mod context;
mod error;
mod frame;
pub mod params;
mod passes;
mod probe;
pub mod reflect;
mod render;
mod resources;
pub mod shaders;

pub use compositor::Compositor;
pub use context::{composite_scene, Context, GpuOutput};
pub use epbr_core::plan::{MeasuredFeatures, SceneFeatures};
pub use epbr_core::settings::{Preset, Settings};
pub use error::{GpuError, Result};
pub use frame::{
    FeatureWarning, Frame, FrameInputs, FrameOutputs, HardwareDepth, MaterialChannels, PassTiming, PassTraffic,
    Precision,
};
/// The glam `Frame` and `ProbeInput` take (`Mat4`, `Mat3`, `Vec3`): name them through this
/// re-export to stay on the same version.
pub use glam;
pub use probe::{ProbeInput, ProbeLayout};
pub use render::gbuffer::{GBufferTargets, GBUFFER_FORMATS};
pub use render::{FrameTargets, SceneRenderer};
/// The wgpu this crate is built against (30.0.2): name its types through this re-export to
/// stay on the same version.
pub use wgpu;
