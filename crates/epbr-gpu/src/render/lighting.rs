//! `shaders/lighting.wgsl`: the lighting passes of a G-buffer (`light_direct`,
//! `trace_bounce`, `filter_bounce`), the view behind glass (`shade_behind`) and the
//! environment along the view rays (`environment_background`). Layouts are reflected from
//! the WGSL and resources bound by their WGSL names, as the compositor's passes are.

use crate::error::{GpuError, Result};
use crate::params::GpuParams;
use crate::reflect;
use crate::shaders::{self, StorageFormat};
use bytemuck::{Pod, Zeroable};

/// WGSL `LightingView`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct LightingView {
    pub camera_to_world: [f32; 16],
    pub counts: [u32; 4],
    pub bounce: [f32; 4],
    pub sh: [[f32; 4]; 9],
}

/// The entry points, in the shader's order.
pub(crate) const ENTRIES: [&str; 5] =
    ["light_direct", "trace_bounce", "filter_bounce", "shade_behind", "environment_background"];

struct Built {
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    bindings: reflect::EntryBindings,
}

/// The lighting pipelines with their uniforms.
pub(crate) struct LightingPasses {
    built: Vec<Built>,
    /// `Params` (size, focal length, split-sum size, environment levels).
    pub params: wgpu::Buffer,
    /// `LightingView`.
    pub view: wgpu::Buffer,
}

/// A resource bound by WGSL name.
#[derive(Clone, Copy)]
pub(crate) enum Resource<'a> {
    Texture(&'a wgpu::TextureView),
    Buffer(&'a wgpu::Buffer),
}

impl LightingPasses {
    /// Build the pipelines of [`ENTRIES`] (each entry point's layout reflected).
    pub fn new(device: &wgpu::Device, cache: Option<&wgpu::PipelineCache>) -> Result<Self> {
        let src = shaders::source(shaders::LIGHTING, StorageFormat::Rgba32Float, false);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("epbr lighting.wgsl"),
            source: wgpu::ShaderSource::Wgsl(src.as_str().into()),
        });
        let reflected = reflect::Reflected::new(&src).map_err(|e| GpuError::Shader(format!("lighting.wgsl: {e}")))?;
        let built = ENTRIES
            .iter()
            .map(|entry| {
                let (pipeline, layout, bindings) =
                    reflect::compute_pipeline(device, cache, (&reflected, &module), entry, &[])?;
                Ok(Built { pipeline, layout, bindings })
            })
            .collect::<Result<Vec<_>>>()?;
        let uniform = |label, size| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        Ok(Self {
            built,
            params: uniform("epbr lighting params", std::mem::size_of::<GpuParams>() as u64),
            view: uniform("epbr lighting view", std::mem::size_of::<LightingView>() as u64),
        })
    }

    /// Record entry point `entry` over `width × height` with `resources` by WGSL name (the
    /// uniforms are bound here).
    pub fn record(
        &self,
        device: &wgpu::Device,
        encoder: &mut wgpu::CommandEncoder,
        entry: &str,
        resources: &[(&str, Resource)],
        (width, height): (u32, u32),
    ) -> Result<()> {
        let k = ENTRIES.iter().position(|e| *e == entry).ok_or_else(|| GpuError::Shader(format!("no pass {entry}")))?;
        let built = &self.built[k];
        let mut entries = Vec::with_capacity(built.bindings.used.len());
        for b in &built.bindings.used {
            let resource = match b.name.as_str() {
                "params" => self.params.as_entire_binding(),
                "view" => self.view.as_entire_binding(),
                name => match resources.iter().find(|(n, _)| *n == name) {
                    Some((_, Resource::Texture(v))) => wgpu::BindingResource::TextureView(v),
                    Some((_, Resource::Buffer(b))) => b.as_entire_binding(),
                    None => return Err(GpuError::Shader(format!("{entry}: no resource for `{name}`"))),
                },
            };
            entries.push(wgpu::BindGroupEntry { binding: b.binding, resource });
        }
        let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(entry),
            layout: &built.layout,
            entries: &entries,
        });
        let mut pass =
            encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(entry), timestamp_writes: None });
        pass.set_pipeline(&built.pipeline);
        pass.set_bind_group(0, &group, &[]);
        pass.dispatch_workgroups(width.div_ceil(8), height.div_ceil(8), 1);
        Ok(())
    }
}
