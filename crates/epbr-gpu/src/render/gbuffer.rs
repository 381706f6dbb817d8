//! `shaders/gbuffer.wgsl`: the scene on the device (vertex and index buffers, textures,
//! one bind group per material) and the raster pipelines that draw it, into a G-buffer
//! (`gbuffer_vertex` + `gbuffer_fragment`) or a shadow map (`gbuffer_vertex` +
//! `shadow_fragment`).

use crate::error::Result;
use crate::shaders::{self, StorageFormat};
use bytemuck::{Pod, Zeroable};
use epbr_core::io::gltf::{AlphaMode, GltfScene, Material, TextureRef, Wrap};
use glam::Mat4;
use wgpu::util::DeviceExt;

/// The G-buffer's formats: albedo, camera-space normal, distance,
/// roughness/metallic/transmission/coverage (what `gbuffer_fragment` writes, in location
/// order: 28 of the default 32-byte colour budget per sample), then emission (what
/// `emission_fragment` writes in a second pass over the same depth, drawing the emissive
/// primitives only). Albedo and material are 8-bit (1/255 steps), as an engine's are.
pub const GBUFFER_FORMATS: [wgpu::TextureFormat; 5] = [
    wgpu::TextureFormat::Rgba8Unorm,
    wgpu::TextureFormat::Rgba16Float,
    wgpu::TextureFormat::R32Float,
    wgpu::TextureFormat::Rgba8Unorm,
    wgpu::TextureFormat::Rgba16Float,
];

/// Hardware depth of the G-buffer pass (reversed Z: cleared to 0, nearer is greater).
pub(crate) const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Format of a shadow map's light-space depth.
pub(crate) const SHADOW_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Float;

/// WGSL `RasterView`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub(crate) struct RasterView {
    pub world_to_clip: [f32; 16],
    pub world_to_view: [f32; 16],
}

impl RasterView {
    pub fn new(world_to_clip: Mat4, world_to_view: Mat4) -> Self {
        Self { world_to_clip: world_to_clip.to_cols_array(), world_to_view: world_to_view.to_cols_array() }
    }
}

/// WGSL `TextureSlot`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
struct TextureSlot {
    offset_scale: [f32; 4],
    rotation_set: [f32; 4],
}

/// WGSL `RasterMaterial`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
struct RasterMaterial {
    base_color: [f32; 4],
    emissive_normal_scale: [f32; 4],
    factors: [f32; 4],
    modes: [f32; 4],
    slots: [TextureSlot; 5],
}

/// The vertex layout: position, normal, tangent, uv0, uv1 (56 bytes).
const VERTEX_FLOATS: usize = 14;

/// One primitive on the device.
pub(crate) struct GpuPrimitive {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    count: u32,
    material: usize,
    double_sided: bool,
    emissive: bool,
    /// Left out of the view behind transmissive surfaces.
    pub transmissive: bool,
}

/// The scene's geometry, textures and materials on the device, with the raster pipelines.
pub(crate) struct SceneGeometry {
    pub primitives: Vec<GpuPrimitive>,
    materials: Vec<wgpu::BindGroup>,
    pub view_layout: wgpu::BindGroupLayout,
    gbuffer_culled: wgpu::RenderPipeline,
    gbuffer_two_sided: wgpu::RenderPipeline,
    emission_culled: wgpu::RenderPipeline,
    emission_two_sided: wgpu::RenderPipeline,
    shadow: wgpu::RenderPipeline,
    /// Bytes of vertex, index and texture data uploaded.
    pub bytes: u64,
}

fn address(w: Wrap) -> wgpu::AddressMode {
    match w {
        Wrap::Repeat => wgpu::AddressMode::Repeat,
        Wrap::ClampToEdge => wgpu::AddressMode::ClampToEdge,
        Wrap::MirroredRepeat => wgpu::AddressMode::MirrorRepeat,
    }
}

impl SceneGeometry {
    pub fn new(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &GltfScene,
        cache: Option<&wgpu::PipelineCache>,
    ) -> Result<Self> {
        let mut bytes = 0u64;
        // Linear bytes: the shader decodes sRGB after filtering, as the CPU rasterizer does.
        let rgba8 = |label, width, height, levels, data: &[u8]| {
            device.create_texture_with_data(
                queue,
                &wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
                    mip_level_count: levels,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format: wgpu::TextureFormat::Rgba8Unorm,
                    usage: wgpu::TextureUsages::TEXTURE_BINDING,
                    view_formats: &[],
                },
                wgpu::util::TextureDataOrder::LayerMajor,
                data,
            )
        };
        let images: Vec<wgpu::Texture> = scene
            .images
            .iter()
            .map(|img| {
                // Every level of the image's chain (the CPU's own, so both read the same texels).
                let mut data = Vec::new();
                for k in 0..img.level_count() {
                    data.extend(img.level(k).2.iter().flatten());
                }
                bytes += data.len() as u64;
                rgba8("epbr glTF image", img.width, img.height, img.level_count() as u32, &data)
            })
            .collect();
        let white = rgba8("epbr absent texture", 1, 1, 1, &[255; 4]);
        let white_view = white.create_view(&Default::default());
        let plain_sampler = device.create_sampler(&Default::default());
        let image_views: Vec<wgpu::TextureView> = images.iter().map(|t| t.create_view(&Default::default())).collect();
        let samplers: Vec<wgpu::Sampler> = scene
            .textures
            .iter()
            .map(|t| {
                let filter = if t.mag_nearest { wgpu::FilterMode::Nearest } else { wgpu::FilterMode::Linear };
                // Mipmapped: trilinear minification (the CPU's rule); else level 0 only.
                let (min_filter, mipmap_filter, lod_max_clamp) = if t.mipmaps {
                    (wgpu::FilterMode::Linear, wgpu::MipmapFilterMode::Linear, 32.0)
                } else {
                    (filter, wgpu::MipmapFilterMode::Nearest, 0.0)
                };
                device.create_sampler(&wgpu::SamplerDescriptor {
                    label: Some("epbr glTF sampler"),
                    address_mode_u: address(t.wrap_u),
                    address_mode_v: address(t.wrap_v),
                    mag_filter: filter,
                    min_filter,
                    mipmap_filter,
                    lod_max_clamp,
                    ..Default::default()
                })
            })
            .collect();
        let material_layout = material_layout(device);
        let view_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("epbr raster view"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 1,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: wgpu::BufferSize::new(std::mem::size_of::<RasterView>() as u64),
                },
                count: None,
            }],
        });
        let default_material = Material::default();
        let mut all: Vec<&Material> = scene.materials.iter().collect();
        all.push(&default_material);
        let materials = all
            .iter()
            .map(|m| {
                let uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("epbr material"),
                    contents: bytemuck::bytes_of(&raster_material(m)),
                    usage: wgpu::BufferUsages::UNIFORM,
                });
                let slots = [
                    m.base_color_texture.as_ref(),
                    m.metallic_roughness_texture.as_ref(),
                    m.normal_texture.as_ref().map(|(t, _)| t),
                    m.emissive_texture.as_ref(),
                    m.transmission_texture.as_ref(),
                ];
                let bound: Vec<(&wgpu::TextureView, &wgpu::Sampler)> = slots
                    .iter()
                    .map(|slot| {
                        slot.and_then(|r| {
                            let t = scene.textures.get(r.texture)?;
                            Some((image_views.get(t.image)?, &samplers[r.texture]))
                        })
                        .unwrap_or((&white_view, &plain_sampler))
                    })
                    .collect();
                let mut entries = vec![wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() }];
                for (k, (v, s)) in bound.iter().enumerate() {
                    entries.push(wgpu::BindGroupEntry {
                        binding: 1 + 2 * k as u32,
                        resource: wgpu::BindingResource::TextureView(v),
                    });
                    entries.push(wgpu::BindGroupEntry {
                        binding: 2 + 2 * k as u32,
                        resource: wgpu::BindingResource::Sampler(s),
                    });
                }
                device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("epbr material"),
                    layout: &material_layout,
                    entries: &entries,
                })
            })
            .collect();
        let default_index = scene.materials.len();
        let primitives = scene
            .primitives
            .iter()
            .filter(|p| !p.indices.is_empty())
            .map(|p| {
                let material = p.material.filter(|k| *k < scene.materials.len()).unwrap_or(default_index);
                let m = all[material];
                let mut v = Vec::with_capacity(p.positions.len() * VERTEX_FLOATS);
                for k in 0..p.positions.len() {
                    v.extend(p.positions[k].to_array());
                    v.extend(p.normals.get(k).copied().unwrap_or_default().to_array());
                    v.extend(p.tangents.as_ref().and_then(|t| t.get(k).copied()).unwrap_or_default().to_array());
                    for set in [&p.uv0, &p.uv1] {
                        v.extend(set.as_ref().and_then(|u| u.get(k).copied()).unwrap_or_default().to_array());
                    }
                }
                bytes += (v.len() * 4 + p.indices.len() * 4) as u64;
                GpuPrimitive {
                    vertices: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                        label: Some("epbr vertices"),
                        contents: bytemuck::cast_slice(&v),
                        usage: wgpu::BufferUsages::VERTEX,
                    }),
                    indices: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                        label: Some("epbr indices"),
                        contents: bytemuck::cast_slice(&p.indices),
                        usage: wgpu::BufferUsages::INDEX,
                    }),
                    count: p.indices.len() as u32,
                    material,
                    double_sided: m.double_sided,
                    emissive: m.emissive != glam::Vec3::ZERO,
                    transmissive: m.transmission > 0.0,
                }
            })
            .collect();
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("epbr gbuffer.wgsl"),
            source: wgpu::ShaderSource::Wgsl(
                shaders::source(shaders::GBUFFER, StorageFormat::Rgba32Float, false).into(),
            ),
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("epbr raster"),
            bind_group_layouts: &[Some(&view_layout), Some(&material_layout)],
            immediate_size: 0,
        });
        let targets: Vec<Option<wgpu::ColorTargetState>> =
            GBUFFER_FORMATS[..4].iter().map(|f| Some((*f).into())).collect();
        let pipeline = |label, fragment: &str, targets: &[Option<wgpu::ColorTargetState>], cull, compare, write| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(&layout),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some("gbuffer_vertex"),
                    compilation_options: Default::default(),
                    buffers: &[Some(wgpu::VertexBufferLayout {
                        array_stride: (VERTEX_FLOATS * 4) as u64,
                        step_mode: wgpu::VertexStepMode::Vertex,
                        attributes: &wgpu::vertex_attr_array![
                            0 => Float32x3, 1 => Float32x3, 2 => Float32x4, 3 => Float32x2, 4 => Float32x2
                        ],
                    })],
                },
                primitive: wgpu::PrimitiveState {
                    front_face: wgpu::FrontFace::Ccw,
                    cull_mode: cull,
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(write),
                    depth_compare: Some(compare),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &module,
                    entry_point: Some(fragment),
                    compilation_options: Default::default(),
                    targets,
                }),
                multiview_mask: None,
                cache,
            })
        };
        use wgpu::CompareFunction::{Equal, Greater, Less};
        let back = Some(wgpu::Face::Back);
        let gbuffer_culled = pipeline("epbr gbuffer", "gbuffer_fragment", &targets, back, Greater, true);
        let gbuffer_two_sided = pipeline("epbr gbuffer two-sided", "gbuffer_fragment", &targets, None, Greater, true);
        let emission_target = [Some(GBUFFER_FORMATS[4].into())];
        let emission_culled = pipeline("epbr emission", "emission_fragment", &emission_target, back, Equal, false);
        let emission_two_sided =
            pipeline("epbr emission two-sided", "emission_fragment", &emission_target, None, Equal, false);
        // Shadow maps: no culling (a thin pane casts from both sides), standard depth.
        let shadow = pipeline("epbr shadow map", "shadow_fragment", &[Some(SHADOW_FORMAT.into())], None, Less, true);
        Ok(Self {
            primitives,
            materials,
            view_layout,
            gbuffer_culled,
            gbuffer_two_sided,
            emission_culled,
            emission_two_sided,
            shadow,
            bytes,
        })
    }

    /// A view uniform and its bind group.
    pub fn view_binding(&self, device: &wgpu::Device, label: &str) -> (wgpu::Buffer, wgpu::BindGroup) {
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: std::mem::size_of::<RasterView>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(label),
            layout: &self.view_layout,
            entries: &[wgpu::BindGroupEntry { binding: 1, resource: buffer.as_entire_binding() }],
        });
        (buffer, group)
    }

    /// Record a G-buffer of the primitives `include` accepts into `targets`: the first
    /// four targets, then emission over the same depth (emissive primitives only; a clear
    /// where the scene has none).
    pub fn record_gbuffer(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        targets: &GBufferTargets,
        view: &wgpu::BindGroup,
        include: impl Fn(&GpuPrimitive) -> bool,
    ) {
        let attachment = |v| {
            Some(wgpu::RenderPassColorAttachment {
                view: v,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                    store: wgpu::StoreOp::Store,
                },
            })
        };
        for emission in [false, true] {
            let color: Vec<_> = if emission {
                vec![attachment(&targets.views[4])]
            } else {
                targets.views[..4].iter().map(attachment).collect()
            };
            let load = if emission { wgpu::LoadOp::Load } else { wgpu::LoadOp::Clear(0.0) };
            let store = if emission { wgpu::StoreOp::Discard } else { wgpu::StoreOp::Store };
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some(if emission { "epbr emission" } else { "epbr gbuffer" }),
                color_attachments: &color,
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &targets.depth_view,
                    depth_ops: Some(wgpu::Operations { load, store }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_bind_group(0, view, &[]);
            for two_sided in [false, true] {
                let pipeline = match (emission, two_sided) {
                    (false, false) => &self.gbuffer_culled,
                    (false, true) => &self.gbuffer_two_sided,
                    (true, false) => &self.emission_culled,
                    (true, true) => &self.emission_two_sided,
                };
                pass.set_pipeline(pipeline);
                for p in self
                    .primitives
                    .iter()
                    .filter(|p| p.double_sided == two_sided && (!emission || p.emissive) && include(p))
                {
                    self.draw(&mut pass, p);
                }
            }
        }
    }

    /// Record one shadow map's depth into `target` (a layer view), `depth` the z-test.
    pub fn record_shadow(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        target: &wgpu::TextureView,
        depth: &wgpu::TextureView,
        view: &wgpu::BindGroup,
    ) {
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("epbr shadow map"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: target,
                depth_slice: None,
                resolve_target: None,
                // Where nothing casts: the largest float (the CPU map's +∞).
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color { r: f32::MAX as f64, g: 0.0, b: 0.0, a: 0.0 }),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: depth,
                depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_pipeline(&self.shadow);
        pass.set_bind_group(0, view, &[]);
        for p in &self.primitives {
            self.draw(&mut pass, p);
        }
    }

    fn draw(&self, pass: &mut wgpu::RenderPass<'_>, p: &GpuPrimitive) {
        pass.set_bind_group(1, &self.materials[p.material], &[]);
        pass.set_vertex_buffer(0, p.vertices.slice(..));
        pass.set_index_buffer(p.indices.slice(..), wgpu::IndexFormat::Uint32);
        pass.draw_indexed(0..p.count, 0, 0..1);
    }
}

/// The material bind group: the uniform, then (texture, sampler) per slot.
fn material_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    let mut entries = vec![wgpu::BindGroupLayoutEntry {
        binding: 0,
        visibility: wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: false,
            min_binding_size: wgpu::BufferSize::new(std::mem::size_of::<RasterMaterial>() as u64),
        },
        count: None,
    }];
    for k in 0..5u32 {
        entries.push(wgpu::BindGroupLayoutEntry {
            binding: 1 + 2 * k,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Texture {
                sample_type: wgpu::TextureSampleType::Float { filterable: true },
                view_dimension: wgpu::TextureViewDimension::D2,
                multisampled: false,
            },
            count: None,
        });
        entries.push(wgpu::BindGroupLayoutEntry {
            binding: 2 + 2 * k,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
            count: None,
        });
    }
    device
        .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some("epbr material"), entries: &entries })
}

fn slot(r: Option<&TextureRef>) -> TextureSlot {
    let Some(r) = r else { return TextureSlot::default() };
    let set = r.transform.and_then(|t| t.texcoord).unwrap_or(r.texcoord);
    let (offset, rotation, scale) =
        r.transform.map_or((glam::Vec2::ZERO, 0.0, glam::Vec2::ONE), |t| (t.offset, t.rotation, t.scale));
    TextureSlot {
        offset_scale: [offset.x, offset.y, scale.x, scale.y],
        // Sets beyond TEXCOORD_1 are not loaded: the CPU rasterizer then skips the texture.
        rotation_set: [rotation, set as f32, if set <= 1 { 1.0 } else { 0.0 }, 0.0],
    }
}

fn raster_material(m: &Material) -> RasterMaterial {
    let cutoff = match m.alpha {
        AlphaMode::Mask(c) => c,
        _ => -1.0,
    };
    RasterMaterial {
        base_color: m.base_color.to_array(),
        emissive_normal_scale: [m.emissive.x, m.emissive.y, m.emissive.z, m.normal_texture.map_or(1.0, |(_, s)| s)],
        factors: [m.metallic, m.roughness, m.transmission, cutoff],
        modes: [if m.alpha == AlphaMode::Blend { 1.0 } else { 0.0 }, 0.0, 0.0, 0.0],
        slots: [
            slot(m.base_color_texture.as_ref()),
            slot(m.metallic_roughness_texture.as_ref()),
            slot(m.normal_texture.as_ref().map(|(t, _)| t)),
            slot(m.emissive_texture.as_ref()),
            slot(m.transmission_texture.as_ref()),
        ],
    }
}

/// One G-buffer: the five targets of [`GBUFFER_FORMATS`] and the depth buffer.
pub struct GBufferTargets {
    /// Albedo, normal, distance, material, emission.
    pub textures: Vec<wgpu::Texture>,
    views: Vec<wgpu::TextureView>,
    depth_view: wgpu::TextureView,
    _depth: wgpu::Texture,
}

impl GBufferTargets {
    pub(crate) fn new(device: &wgpu::Device, width: u32, height: u32, label: &str) -> Self {
        let make = |format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let usage = wgpu::TextureUsages::RENDER_ATTACHMENT
            | wgpu::TextureUsages::TEXTURE_BINDING
            | wgpu::TextureUsages::COPY_SRC;
        let textures: Vec<wgpu::Texture> = GBUFFER_FORMATS.iter().map(|f| make(*f, usage)).collect();
        let views = textures.iter().map(|t| t.create_view(&Default::default())).collect();
        let depth = make(DEPTH_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT);
        Self { textures, views, depth_view: depth.create_view(&Default::default()), _depth: depth }
    }

    /// View of target `k` (0 albedo, 1 normal, 2 distance, 3 material, 4 emission).
    pub fn view(&self, k: usize) -> &wgpu::TextureView {
        &self.views[k]
    }

    /// Bytes of the targets and the depth buffer.
    pub fn bytes(&self) -> u64 {
        let (w, h) = (u64::from(self.textures[0].width()), u64::from(self.textures[0].height()));
        w * h * (GBUFFER_FORMATS.iter().map(|f| crate::passes::texel_bytes(*f)).sum::<u64>() + 4)
    }
}
