//! Bind-group layouts read from the shaders with naga: the WGSL declarations are the one
//! source of truth for binding numbers, resource types and storage formats, and Rust binds
//! resources by the WGSL variable name.

use crate::{GpuError, Result};

/// What kind of resource a binding takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BindingKind {
    /// `var<uniform>` of `size` bytes.
    Uniform {
        /// Size of the WGSL type in bytes.
        size: u64,
    },
    /// `texture_2d<f32>` / `texture_cube<f32>` read with `textureLoad` (non-filterable), or
    /// `texture_2d<u32>` (packed values).
    Texture {
        /// View dimension.
        dimension: wgpu::TextureViewDimension,
        /// `texture_2d<u32>`.
        uint: bool,
    },
    /// `texture_storage_2d<format, write>`.
    StorageTexture {
        /// The WGSL storage format.
        format: wgpu::TextureFormat,
    },
    /// `sampler` (non-filtering: every texture the passes read is a float32 texture).
    Sampler,
    /// `var<storage, read_write>` (or `read`) buffer.
    StorageBuffer {
        /// `var<storage, read>`.
        read_only: bool,
    },
}

/// One resource binding of an entry point.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Binding {
    /// The WGSL variable name.
    pub name: String,
    /// `@binding(n)` (every pass uses group 0).
    pub binding: u32,
    /// The resource type.
    pub kind: BindingKind,
}

impl Binding {
    /// The wgpu layout entry for this binding (compute stage).
    pub fn layout_entry(&self) -> wgpu::BindGroupLayoutEntry {
        let ty = match self.kind {
            BindingKind::Uniform { size } => wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: wgpu::BufferSize::new(size),
            },
            BindingKind::Texture { dimension, uint } => wgpu::BindingType::Texture {
                sample_type: if uint {
                    wgpu::TextureSampleType::Uint
                } else {
                    wgpu::TextureSampleType::Float { filterable: false }
                },
                view_dimension: dimension,
                multisampled: false,
            },
            BindingKind::StorageTexture { format } => wgpu::BindingType::StorageTexture {
                access: wgpu::StorageTextureAccess::WriteOnly,
                format,
                view_dimension: wgpu::TextureViewDimension::D2,
            },
            BindingKind::Sampler => wgpu::BindingType::Sampler(wgpu::SamplerBindingType::NonFiltering),
            BindingKind::StorageBuffer { read_only } => wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
        };
        wgpu::BindGroupLayoutEntry { binding: self.binding, visibility: wgpu::ShaderStages::COMPUTE, ty, count: None }
    }
}

/// The bindings of one entry point.
#[derive(Clone, Debug)]
pub struct EntryBindings {
    /// The bindings the entry point uses, by binding number.
    pub used: Vec<Binding>,
    /// Every resource variable the module declares (used by this entry point or not): a
    /// name outside it is a typo and an error, a declared one this entry point ignores is
    /// skipped (one resource list can serve several specializations).
    pub declared: Vec<String>,
    /// The entry point's `@workgroup_size`: a dispatch over a grid runs one workgroup per
    /// block of this many texels.
    pub workgroup_size: [u32; 3],
}

fn reflect_error(entry: &str, why: impl std::fmt::Display) -> GpuError {
    GpuError::Shader(format!("{entry}: {why}"))
}

fn storage_format(f: naga::StorageFormat) -> Option<wgpu::TextureFormat> {
    Some(match f {
        naga::StorageFormat::Rgba32Float => wgpu::TextureFormat::Rgba32Float,
        naga::StorageFormat::Rgba16Float => wgpu::TextureFormat::Rgba16Float,
        naga::StorageFormat::R32Float => wgpu::TextureFormat::R32Float,
        naga::StorageFormat::Rg32Float => wgpu::TextureFormat::Rg32Float,
        naga::StorageFormat::Rgba32Uint => wgpu::TextureFormat::Rgba32Uint,
        _ => return None,
    })
}

/// The resource bindings `entry` of the WGSL `src` uses, read from naga's analysis of the
/// module (a global counts as used when the entry point's call graph touches it).
pub fn entry_point_bindings(src: &str, entry: &str) -> Result<EntryBindings> {
    Reflected::new(src).map_err(|e| reflect_error(entry, e))?.bindings(entry)
}

/// A WGSL module parsed and validated once, for the bindings of each of its entry points
/// (a module serves several pipelines: parsing it once per pipeline cost start-up time).
pub struct Reflected {
    module: naga::Module,
    info: naga::valid::ModuleInfo,
}

impl Reflected {
    /// Parse and validate `src` (the error is naga's message).
    pub fn new(src: &str) -> std::result::Result<Self, String> {
        let module = naga::front::wgsl::parse_str(src).map_err(|e| e.emit_to_string(src))?;
        let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&module)
            .map_err(|e| e.emit_to_string(src))?;
        Ok(Self { module, info })
    }

    /// The resource bindings `entry` uses.
    pub fn bindings(&self, entry: &str) -> Result<EntryBindings> {
        let (module, info) = (&self.module, &self.info);
        let index = module
            .entry_points
            .iter()
            .position(|e| e.name == entry)
            .ok_or_else(|| reflect_error(entry, "no such entry point"))?;
        let function = info.get_entry_point(index);
        let mut used = Vec::new();
        let mut declared = Vec::new();
        for (handle, global) in module.global_variables.iter() {
            let Some(binding) = &global.binding else { continue };
            let name = global.name.clone().ok_or_else(|| reflect_error(entry, "a resource without a name"))?;
            if binding.group != 0 {
                return Err(reflect_error(
                    entry,
                    format!("{name} is in group {}, every pass uses group 0", binding.group),
                ));
            }
            declared.push(name.clone());
            if function[handle].is_empty() {
                continue;
            }
            let ty = &module.types[global.ty].inner;
            let kind = match (global.space, ty) {
                (naga::AddressSpace::Uniform, _) => BindingKind::Uniform { size: u64::from(ty.size(module.to_ctx())) },
                (naga::AddressSpace::Storage { access }, _) => {
                    BindingKind::StorageBuffer { read_only: !access.contains(naga::StorageAccess::STORE) }
                }
                (_, naga::TypeInner::Image { dim, arrayed, class }) => match class {
                    naga::ImageClass::Sampled {
                        kind: kind @ (naga::ScalarKind::Float | naga::ScalarKind::Uint),
                        multi: false,
                    } => BindingKind::Texture {
                        uint: *kind == naga::ScalarKind::Uint,
                        dimension: match (dim, arrayed) {
                            (naga::ImageDimension::D2, false) => wgpu::TextureViewDimension::D2,
                            (naga::ImageDimension::D2, true) => wgpu::TextureViewDimension::D2Array,
                            (naga::ImageDimension::Cube, false) => wgpu::TextureViewDimension::Cube,
                            other => {
                                return Err(reflect_error(entry, format!("{name}: unsupported dimension {other:?}")))
                            }
                        },
                    },
                    naga::ImageClass::Storage { format, access }
                        if *access == naga::StorageAccess::STORE && !arrayed =>
                    {
                        let format = storage_format(*format).ok_or_else(|| {
                            reflect_error(entry, format!("{name}: unsupported storage format {format:?}"))
                        })?;
                        BindingKind::StorageTexture { format }
                    }
                    other => return Err(reflect_error(entry, format!("{name}: unsupported image class {other:?}"))),
                },
                (_, naga::TypeInner::Sampler { comparison: false }) => BindingKind::Sampler,
                (space, other) => {
                    return Err(reflect_error(entry, format!("{name}: unsupported resource {space:?} {other:?}")));
                }
            };
            used.push(Binding { name, binding: binding.binding, kind });
        }
        used.sort_by_key(|b| b.binding);
        Ok(EntryBindings { used, declared, workgroup_size: module.entry_points[index].workgroup_size })
    }
}

/// The compute pipeline of `entry` in `module` (parsed as `reflected`), with a bind-group
/// layout of exactly the bindings the entry point uses, and those bindings.
pub(crate) fn compute_pipeline(
    device: &wgpu::Device,
    cache: Option<&wgpu::PipelineCache>,
    (reflected, module): (&Reflected, &wgpu::ShaderModule),
    entry: &str,
    constants: &[(&str, f64)],
) -> Result<(wgpu::ComputePipeline, wgpu::BindGroupLayout, EntryBindings)> {
    let bindings = reflected.bindings(entry)?;
    let entries: Vec<_> = bindings.used.iter().map(Binding::layout_entry).collect();
    let layout =
        device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some(entry), entries: &entries });
    let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(entry),
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(entry),
        layout: Some(&pipeline_layout),
        module,
        entry_point: Some(entry),
        compilation_options: wgpu::PipelineCompilationOptions { constants, ..Default::default() },
        cache,
    });
    Ok((pipeline, layout, bindings))
}
