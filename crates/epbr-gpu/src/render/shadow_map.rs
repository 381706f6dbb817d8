//! Shadow maps on the device: every light's maps (`LightShadow::frusta`, the CPU's own
//! frusta) as layers of one R32F array, rasterized with `shadow_fragment`, and the light
//! and map tables `lighting.wgsl` reads.

use super::gbuffer::{RasterView, SceneGeometry, SHADOW_FORMAT};
use bytemuck::{Pod, Zeroable};
use epbr_core::io::gltf::{GltfScene, LightKind};
use epbr_core::lighting::light_axis_and_cone;
use epbr_core::lighting::shadow::{box_corners, LightShadow, Projection, ShadowSettings};
use glam::{Mat4, Vec3};
use wgpu::util::DeviceExt;

/// WGSL `PunctualLight`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
struct PunctualLight {
    color_intensity: [f32; 4],
    position_kind: [f32; 4],
    axis_range: [f32; 4],
    cone_maps: [f32; 4],
}

/// WGSL `ShadowMapInfo`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
struct ShadowMapInfo {
    world_to_light: [f32; 16],
    projection: [f32; 4],
    size: [f32; 4],
}

/// The lights, their maps and the map array.
pub(crate) struct ShadowMaps {
    pub lights: wgpu::Buffer,
    pub maps: wgpu::Buffer,
    pub light_count: u32,
    pub map_count: u32,
    pub array: wgpu::Texture,
    pub array_view: wgpu::TextureView,
    views: Vec<(wgpu::Buffer, wgpu::BindGroup, wgpu::TextureView)>,
    depth: Option<wgpu::Texture>,
    /// Whether the maps are rasterized (they are once: the scene is static).
    pub rendered: bool,
}

impl ShadowMaps {
    pub fn new(device: &wgpu::Device, scene: &GltfScene, geometry: &SceneGeometry, settings: &ShadowSettings) -> Self {
        let mut lights = Vec::new();
        let mut infos = Vec::new();
        let mut clips = Vec::new();
        let bounds = scene.bounds();
        for light in &scene.lights {
            let (axis, cone) = light_axis_and_cone(light);
            let frusta = LightShadow::frusta(scene, light, settings);
            let kind = match light.kind {
                LightKind::Directional => 0.0,
                LightKind::Point => 1.0,
                LightKind::Spot { .. } => 2.0,
            };
            let (cos_outer, scale) = cone.unwrap_or((0.0, 0.0));
            lights.push(PunctualLight {
                color_intensity: light.color.extend(light.intensity).to_array(),
                position_kind: light.position.extend(kind).to_array(),
                axis_range: axis.extend(light.range.filter(|r| *r > 0.0).unwrap_or(0.0)).to_array(),
                cone_maps: [cos_outer, scale, infos.len() as f32, frusta.len() as f32],
            });
            for f in frusta {
                let (projection, clip) = match f.projection {
                    Projection::Ortho { half } => {
                        // The CPU map clips nothing: take the depth range of the scene's bounds.
                        let (lo, hi) = bounds.unwrap_or((Vec3::splat(-1.0), Vec3::splat(1.0)));
                        let (mut near, mut far) = (f32::INFINITY, f32::NEG_INFINITY);
                        for c in box_corners(lo, hi) {
                            let d = -f.world_to_light.transform_point3(c).z;
                            near = near.min(d);
                            far = far.max(d);
                        }
                        let pad = (far - near).abs().max(1e-3) * 0.01;
                        (
                            [1.0, half.x, half.y, f.near],
                            Mat4::orthographic_rh(-half.x, half.x, -half.y, half.y, near - pad, far + pad),
                        )
                    }
                    Projection::Perspective { tan_half } => (
                        [0.0, tan_half, tan_half, f.near],
                        Mat4::perspective_infinite_rh(2.0 * tan_half.atan(), 1.0, f.near),
                    ),
                };
                infos.push(ShadowMapInfo {
                    world_to_light: f.world_to_light.to_cols_array(),
                    projection,
                    size: [f.size as f32, 0.0, 0.0, 0.0],
                });
                clips.push((clip * f.world_to_light, f.world_to_light, f.size as u32));
            }
        }
        let size = clips.first().map_or(1, |c| c.2);
        let layers = clips.len().max(1) as u32;
        let array = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("epbr shadow maps"),
            size: wgpu::Extent3d { width: size, height: size, depth_or_array_layers: layers },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: SHADOW_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        });
        let array_view = array.create_view(&wgpu::TextureViewDescriptor {
            dimension: Some(wgpu::TextureViewDimension::D2Array),
            ..Default::default()
        });
        let views = clips
            .iter()
            .enumerate()
            .map(|(k, (clip, to_light, _))| {
                let buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("epbr shadow view"),
                    contents: bytemuck::bytes_of(&RasterView::new(*clip, *to_light)),
                    usage: wgpu::BufferUsages::UNIFORM,
                });
                let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("epbr shadow view"),
                    layout: &geometry.view_layout,
                    entries: &[wgpu::BindGroupEntry { binding: 1, resource: buffer.as_entire_binding() }],
                });
                let layer = array.create_view(&wgpu::TextureViewDescriptor {
                    dimension: Some(wgpu::TextureViewDimension::D2),
                    base_array_layer: k as u32,
                    array_layer_count: Some(1),
                    ..Default::default()
                });
                (buffer, group, layer)
            })
            .collect();
        let depth = (!clips.is_empty()).then(|| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some("epbr shadow z-test"),
                size: wgpu::Extent3d { width: size, height: size, depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: super::gbuffer::DEPTH_FORMAT,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
                view_formats: &[],
            })
        });
        let storage = |label, bytes: &[u8]| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytes,
                usage: wgpu::BufferUsages::STORAGE,
            })
        };
        // Bindings may not be empty: one zero entry stands for none (the counts say 0).
        let lights_bytes = if lights.is_empty() { vec![PunctualLight::default()] } else { lights.clone() };
        let infos_bytes = if infos.is_empty() { vec![ShadowMapInfo::default()] } else { infos.clone() };
        Self {
            lights: storage("epbr lights", bytemuck::cast_slice(&lights_bytes)),
            maps: storage("epbr shadow-map table", bytemuck::cast_slice(&infos_bytes)),
            light_count: lights.len() as u32,
            map_count: infos.len() as u32,
            array,
            array_view,
            views,
            depth,
            rendered: false,
        }
    }

    /// Record every map (once).
    pub fn record(&mut self, encoder: &mut wgpu::CommandEncoder, geometry: &SceneGeometry) {
        if self.rendered {
            return;
        }
        if let Some(depth) = &self.depth {
            let depth_view = depth.create_view(&Default::default());
            for (_, group, layer) in &self.views {
                geometry.record_shadow(encoder, layer, &depth_view, group);
            }
        }
        self.rendered = true;
    }

    /// Bytes of the map array and its z-test buffer.
    pub fn bytes(&self) -> u64 {
        let s = u64::from(self.array.width()) * u64::from(self.array.height()) * 4;
        s * u64::from(self.map_count) + self.depth.as_ref().map_or(0, |_| s)
    }
}
