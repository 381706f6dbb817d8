//! The engine path on the device: a glTF scene uploaded once, then per frame a G-buffer
//! raster, deferred lighting (shadow maps, SH environment, screen-space bounce), the view
//! behind glass, and the composite, all recorded into the caller's one encoder with no CPU
//! round trip. The CPU twin is [`epbr_core::render::GltfSource`] with the camera probe off
//! (the GPU path reads the environment as the probe at infinity).
//!
//! ```no_run
//! # fn demo(device: &wgpu::Device, queue: &wgpu::Queue, scene: &epbr_core::io::gltf::GltfScene,
//! #         camera: &epbr_core::io::gltf::CameraNode, out: &wgpu::TextureView) -> epbr_gpu::Result<()> {
//! use epbr_core::lighting::{Environment, LightingSettings};
//! let environment = Environment::Constant(glam::Vec3::splat(0.2));
//! let mut renderer = epbr_gpu::SceneRenderer::new(
//!     device, queue, scene, &environment, LightingSettings::default(), epbr_core::Settings::default())?;
//! let mut encoder = device.create_command_encoder(&Default::default());
//! renderer.encode(&mut encoder, camera, 1280, 720, out)?;
//! queue.submit([encoder.finish()]);
//! # Ok(()) }
//! ```

pub(crate) mod gbuffer;
pub(crate) mod lighting;
pub(crate) mod shadow_map;

use crate::compositor::Compositor;
use crate::error::{GpuError, Result};
use crate::frame::{Frame, FrameInputs, FrameOutputs, MaterialChannels};
use crate::params::GpuParams;
use crate::probe::{ProbeInput, ProbeLayout};
use crate::resources::{float_texture as storage_texture, view};
use epbr_core::io::gltf::{AlphaMode, CameraNode, GltfScene};
use epbr_core::lighting::{Environment, LightingSettings};
use epbr_core::plan::SceneFeatures;
use epbr_core::render::Prefiltered;
use epbr_core::Settings;
use gbuffer::{GBufferTargets, RasterView, SceneGeometry};
use glam::{Mat3, Mat4, Vec3};
use lighting::{LightingPasses, LightingView, Resource};
use shadow_map::ShadowMaps;
use wgpu::util::DeviceExt;

/// What a scene's materials allow its frames to hold (the compositor's plan is made from
/// it: a feature no material has is never planned).
#[derive(Clone, Copy, Debug)]
struct MaterialFeatures {
    transmissive: bool,
    blend: bool,
    max_roughness: f32,
    max_transparent_roughness: f32,
}

/// The textures of one frame size.
pub struct FrameTargets {
    /// The camera's G-buffer: albedo, normal, distance, material, emission.
    pub gbuffer: GBufferTargets,
    /// The view without transmissive primitives (scenes with transmissive materials).
    pub behind: Option<GBufferTargets>,
    /// Direct E, environment E, bounce exit radiance, raw bounce (f16).
    intermediates: Vec<wgpu::Texture>,
    /// E (Lambert convention, E/π), the compositor's `irradiance`.
    pub irradiance: wgpu::Texture,
    /// Emission plus the punctual lights' GGX reflection, the compositor's `emission`.
    pub emission: wgpu::Texture,
    /// Radiance behind transmissive surfaces (the environment elsewhere).
    pub background: wgpu::Texture,
    /// (0, background distance, 0, 0) for scenes with transmissive materials.
    pub distances: Option<wgpu::Texture>,
    width: u32,
    height: u32,
}

impl FrameTargets {
    fn new(device: &wgpu::Device, w: u32, h: u32, transmissive: bool) -> Self {
        let half = wgpu::TextureFormat::Rgba16Float;
        let full = wgpu::TextureFormat::Rgba32Float;
        Self {
            gbuffer: GBufferTargets::new(device, w, h, "epbr gbuffer"),
            behind: transmissive.then(|| GBufferTargets::new(device, w, h, "epbr gbuffer behind glass")),
            intermediates: ["direct", "ambient", "exitant", "bounce"]
                .iter()
                .map(|l| storage_texture(device, l, w, h, half))
                .collect(),
            irradiance: storage_texture(device, "epbr irradiance", w, h, full),
            emission: storage_texture(device, "epbr emission", w, h, full),
            background: storage_texture(device, "epbr background", w, h, full),
            distances: transmissive.then(|| storage_texture(device, "epbr distances", w, h, full)),
            width: w,
            height: h,
        }
    }

    /// Bytes of every texture here.
    pub fn bytes(&self) -> u64 {
        let px = u64::from(self.width) * u64::from(self.height);
        let textures = self.intermediates.len() as u64 * 8 + 3 * 16 + self.distances.as_ref().map_or(0, |_| 16);
        self.gbuffer.bytes() + self.behind.as_ref().map_or(0, GBufferTargets::bytes) + px * textures
    }
}

/// A glTF scene on the device, rendered and composited frame after frame.
pub struct SceneRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    lighting_settings: LightingSettings,
    compositor: Compositor,
    geometry: SceneGeometry,
    shadows: ShadowMaps,
    passes: LightingPasses,
    camera_view: (wgpu::Buffer, wgpu::BindGroup),
    environment: wgpu::Texture,
    environment_levels: u32,
    sh: [[f32; 4]; 9],
    features: MaterialFeatures,
    bounds: Option<(Vec3, Vec3)>,
    targets: Option<FrameTargets>,
    probe_installed: bool,
    /// The frame `encode_lit_gbuffer` recorded, for `encode_composite`.
    lit: Option<Frame>,
}

impl SceneRenderer {
    /// Upload `scene` (geometry, textures, materials, lights) and `environment` (with its
    /// GGX-prefiltered levels, computed here once) to the device, and build the raster and
    /// lighting pipelines and a compositor with `settings`.
    pub fn new(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &GltfScene,
        environment: &Environment,
        lighting: LightingSettings,
        settings: Settings,
    ) -> Result<Self> {
        Self::with_pipeline_cache(device, queue, scene, environment, lighting, settings, None)
    }

    /// As [`SceneRenderer::new`], every pipeline (the raster and lighting passes' and the
    /// compositor's) built through `cache` (see [`Compositor::set_pipeline_cache`]).
    pub fn with_pipeline_cache(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &GltfScene,
        environment: &Environment,
        lighting: LightingSettings,
        settings: Settings,
        cache: Option<&wgpu::PipelineCache>,
    ) -> Result<Self> {
        let mut compositor = Compositor::new(device, queue, settings)?;
        compositor.set_pipeline_cache(cache.cloned());
        let geometry = SceneGeometry::new(device, queue, scene, cache)?;
        let shadows = ShadowMaps::new(device, scene, &geometry, &lighting.shadows);
        let passes = LightingPasses::new(device, cache)?;
        let camera_view = geometry.view_binding(device, "epbr camera view");
        let prefiltered = Prefiltered::new(environment, settings.probe.prefilter_samples);
        let (environment, environment_levels) = upload_environment(device, queue, &prefiltered)?;
        let sh = environment_sh(&prefiltered);
        let mut features =
            MaterialFeatures { transmissive: false, blend: false, max_roughness: 0.0, max_transparent_roughness: 0.0 };
        let default_material = epbr_core::io::gltf::Material::default();
        for p in &scene.primitives {
            let m = p.material.and_then(|k| scene.materials.get(k)).unwrap_or(&default_material);
            let r = m.roughness.clamp(0.0, 1.0);
            features.max_roughness = features.max_roughness.max(r);
            features.blend |= m.alpha == AlphaMode::Blend;
            if m.transmission > 0.0 {
                features.transmissive = true;
                features.max_transparent_roughness = features.max_transparent_roughness.max(r);
            }
        }
        Ok(Self {
            device: device.clone(),
            queue: queue.clone(),
            lighting_settings: lighting,
            compositor,
            geometry,
            shadows,
            passes,
            camera_view,
            environment,
            environment_levels,
            sh,
            features,
            bounds: scene.bounds(),
            targets: None,
            probe_installed: false,
            lit: None,
        })
    }

    /// The compositor (its settings, timings, traffic, memory).
    pub fn compositor(&mut self) -> &mut Compositor {
        &mut self.compositor
    }

    /// The textures of the last frame's size (`None` before the first frame).
    pub fn targets(&self) -> Option<&FrameTargets> {
        self.targets.as_ref()
    }

    /// GPU memory this renderer holds: scene data, shadow maps, environment, frame
    /// targets and the compositor's own, in bytes.
    pub fn allocated_bytes(&self) -> u64 {
        let env: u64 = (0..self.environment_levels)
            .map(|k| {
                u64::from((self.environment.width() >> k).max(1))
                    * u64::from((self.environment.height() >> k).max(1))
                    * 16
            })
            .sum();
        self.geometry.bytes
            + self.shadows.bytes()
            + env
            + self.targets.as_ref().map_or(0, FrameTargets::bytes)
            + self.compositor.allocated_bytes()
    }

    /// Record one frame seen through `camera` at `width × height` into `encoder`, the
    /// composited image into `output` (`Rgba32Float` or `Rgba16Float` with
    /// `STORAGE_BINDING`). The first frame also rasterizes the shadow maps and installs
    /// the environment as the compositor's probe. Uniforms are written to the queue: submit
    /// each frame's encoder before recording the next.
    pub fn encode(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        camera: &CameraNode,
        width: u32,
        height: u32,
        output: &wgpu::TextureView,
    ) -> Result<()> {
        self.encode_lit_gbuffer(encoder, camera, width, height)?;
        self.encode_composite(encoder, output)
    }

    /// The first half of [`SceneRenderer::encode`]: the shadow maps (first frame), the
    /// G-buffer, its lighting and the view behind glass, into [`SceneRenderer::targets`]
    /// (an engine may add its own passes over them before
    /// [`SceneRenderer::encode_composite`]).
    pub fn encode_lit_gbuffer(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        camera: &CameraNode,
        width: u32,
        height: u32,
    ) -> Result<()> {
        if width == 0 || height == 0 {
            return Err(GpuError::InvalidFrame(format!("a {width}x{height} frame")));
        }
        let limit = self.device.limits().max_texture_dimension_2d;
        if width.max(height) > limit {
            return Err(GpuError::LimitsExceeded {
                what: "frame side",
                value: u64::from(width.max(height)),
                limit: u64::from(limit),
            });
        }
        let transmissive = self.features.transmissive;
        if self.targets.as_ref().is_none_or(|t| (t.width, t.height) != (width, height)) {
            self.targets = Some(FrameTargets::new(&self.device, width, height, transmissive));
        }
        self.shadows.record(encoder, &self.geometry);
        if !self.probe_installed {
            let radiance = self
                .environment
                .create_view(&wgpu::TextureViewDescriptor { mip_level_count: Some(1), ..Default::default() });
            let probe = ProbeInput {
                radiance: &radiance,
                distance: None,
                max_distance: 0.0,
                layout: ProbeLayout::Equirect,
                position: Vec3::ZERO,
                to_world: Mat3::IDENTITY,
            };
            self.compositor.set_probe(encoder, &probe)?;
            self.probe_installed = true;
        }
        let camera_to_world = camera.camera_to_world;
        let world_to_view = camera_to_world.inverse();
        let aspect = width as f32 / height as f32;
        let projection = Mat4::perspective_infinite_reverse_rh(camera.yfov, aspect, camera.znear.max(1e-6));
        self.queue.write_buffer(
            &self.camera_view.0,
            0,
            bytemuck::bytes_of(&RasterView::new(projection * world_to_view, world_to_view)),
        );
        let focal_px = epbr_core::camera::focal_length_px(height as usize, camera.yfov);
        let params = GpuParams {
            size: [width, height],
            focal_px,
            lut_size: self.compositor.lut.settings.size,
            probe_levels: self.environment_levels,
            ..Default::default()
        };
        self.queue.write_buffer(&self.passes.params, 0, bytemuck::bytes_of(&params));
        let b = &self.lighting_settings.bounce;
        let filter = match self.lighting_settings.shadows.filter {
            epbr_core::lighting::shadow::ShadowFilter::Off => 0.0,
            epbr_core::lighting::shadow::ShadowFilter::Hard => 1.0,
            epbr_core::lighting::shadow::ShadowFilter::Pcf3 => 2.0,
        };
        let lighting_view = LightingView {
            camera_to_world: camera_to_world.to_cols_array(),
            counts: [self.shadows.light_count, self.shadows.map_count, b.rays.min(64), b.steps],
            bounce: [b.max_distance_scale, b.thickness, filter, 0.0],
            sh: self.sh,
        };
        self.queue.write_buffer(&self.passes.view, 0, bytemuck::bytes_of(&lighting_view));

        let Some(t) = self.targets.as_ref() else { return Err(GpuError::MissingInput("frame targets")) };
        let size = (width, height);
        self.geometry.record_gbuffer(encoder, &t.gbuffer, &self.camera_view.1, |_| true);
        let env_view = view(&self.environment);
        let (lut, burley) = self.compositor.lut_views();
        let background = view(&t.background);
        if let (Some(behind), Some(distances)) = (&t.behind, &t.distances) {
            self.geometry.record_gbuffer(encoder, behind, &self.camera_view.1, |p| !p.transmissive);
            self.record_lighting(encoder, t, behind, size)?;
            let (irr, em, dist) = (view(&t.irradiance), view(&t.emission), view(distances));
            self.passes.record(
                &self.device,
                encoder,
                "shade_behind",
                &[
                    &surface_resources(behind)[..],
                    &[
                        ("emission_tex", Resource::Texture(&em)),
                        ("irradiance_tex", Resource::Texture(&irr)),
                        ("environment_tex", Resource::Texture(&env_view)),
                        ("lut_tex", Resource::Texture(&lut)),
                        ("burley_tex", Resource::Texture(&burley)),
                        ("front_distance_tex", Resource::Texture(t.gbuffer.view(2))),
                        ("background_out", Resource::Texture(&background)),
                        ("distances_out", Resource::Texture(&dist)),
                    ],
                ]
                .concat(),
                size,
            )?;
        } else {
            self.passes.record(
                &self.device,
                encoder,
                "environment_background",
                &[
                    ("environment_tex", Resource::Texture(&env_view)),
                    ("background_out", Resource::Texture(&background)),
                ],
                size,
            )?;
        }
        self.record_lighting(encoder, t, &t.gbuffer, size)?;
        let f = &self.features;
        let pixels = u64::from(width) * u64::from(height);
        let features = SceneFeatures {
            transparent_pixels: if f.transmissive { pixels } else { 0 },
            max_roughness: f.max_roughness,
            max_transparent_roughness: f.max_transparent_roughness,
            background_distance_given: f.transmissive,
            background_given: true,
            emission_given: true,
            probe_given: true,
            coverage_given: f.blend,
            ..SceneFeatures::conservative(pixels)
        };
        let frame = Frame {
            width,
            height,
            fov_y: camera.yfov,
            max_depth: self.max_depth(camera_to_world.w_axis.truncate()),
            features,
            camera_to_world,
            hardware_depth: None,
            depth_in_normal_w: false,
            pre_exposure: 1.0,
        };
        self.lit = Some(frame);
        Ok(())
    }

    /// The second half of [`SceneRenderer::encode`]: the composite of the frame the last
    /// [`SceneRenderer::encode_lit_gbuffer`] recorded, into `output`.
    pub fn encode_composite(&mut self, encoder: &mut wgpu::CommandEncoder, output: &wgpu::TextureView) -> Result<()> {
        let (Some(frame), Some(t)) = (self.lit.take(), self.targets.as_ref()) else {
            return Err(GpuError::MissingInput("a lit G-buffer (call encode_lit_gbuffer first)"));
        };
        let background = view(&t.background);
        let (irr, em) = (view(&t.irradiance), view(&t.emission));
        let distances = t.distances.as_ref().map(view);
        let inputs = FrameInputs {
            albedo: t.gbuffer.view(0),
            normal: t.gbuffer.view(1),
            depth: t.gbuffer.view(2),
            material: t.gbuffer.view(3),
            material_channels: MaterialChannels::RGBA,
            irradiance: &irr,
            mirror: None,
            background: Some(&background),
            distances: distances.as_ref(),
            radiance: None,
            emission: Some(&em),
        };
        self.compositor.encode(encoder, &frame, &inputs, &FrameOutputs { image: output, layers: None })
    }

    /// The farthest a surface can be from `eye`: the farthest corner of the scene's bounds.
    fn max_depth(&self, eye: Vec3) -> f32 {
        let Some((lo, hi)) = self.bounds else { return 1.0 };
        epbr_core::lighting::shadow::box_corners(lo, hi)
            .iter()
            // In f64: a scene placed 1e19 away still has a finite extent.
            .map(|c| (c.as_dvec3() - eye.as_dvec3()).length())
            .fold(1e-3, f64::max)
            .min(f64::from(f32::MAX)) as f32
    }

    /// `light_direct`, `trace_bounce` (with bounce rays) and `filter_bounce` over `g`:
    /// E into `t.irradiance`, emission and the lights' reflection into `t.emission`.
    fn record_lighting(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        t: &FrameTargets,
        g: &GBufferTargets,
        size: (u32, u32),
    ) -> Result<()> {
        let [direct, ambient, exitant, bounce] = [0, 1, 2, 3].map(|k| view(&t.intermediates[k]));
        let (irr, em) = (view(&t.irradiance), view(&t.emission));
        let shadow_maps = &self.shadows.array_view;
        self.passes.record(
            &self.device,
            encoder,
            "light_direct",
            &[
                &surface_resources(g)[..],
                &[
                    ("lights", Resource::Buffer(&self.shadows.lights)),
                    ("shadow_maps", Resource::Buffer(&self.shadows.maps)),
                    ("shadow_depth", Resource::Texture(shadow_maps)),
                    ("emission_tex", Resource::Texture(g.view(4))),
                    ("direct_out", Resource::Texture(&direct)),
                    ("ambient_out", Resource::Texture(&ambient)),
                    ("exitant_out", Resource::Texture(&exitant)),
                    ("emission_out", Resource::Texture(&em)),
                ],
            ]
            .concat(),
            size,
        )?;
        if self.lighting_settings.bounce.rays > 0 {
            self.passes.record(
                &self.device,
                encoder,
                "trace_bounce",
                &[
                    ("normal_tex", Resource::Texture(g.view(1))),
                    ("distance_tex", Resource::Texture(g.view(2))),
                    ("exitant_tex", Resource::Texture(&exitant)),
                    ("bounce_out", Resource::Texture(&bounce)),
                ],
                size,
            )?;
        }
        self.passes.record(
            &self.device,
            encoder,
            "filter_bounce",
            &[
                ("normal_tex", Resource::Texture(g.view(1))),
                ("distance_tex", Resource::Texture(g.view(2))),
                ("bounce_tex", Resource::Texture(&bounce)),
                ("direct_tex", Resource::Texture(&direct)),
                ("ambient_tex", Resource::Texture(&ambient)),
                ("irradiance_out", Resource::Texture(&irr)),
            ],
            size,
        )
    }
}

/// A G-buffer's albedo, normal, distance and material under their `lighting.wgsl` names.
fn surface_resources(g: &GBufferTargets) -> [(&'static str, Resource<'_>); 4] {
    [
        ("albedo_tex", Resource::Texture(g.view(0))),
        ("normal_tex", Resource::Texture(g.view(1))),
        ("distance_tex", Resource::Texture(g.view(2))),
        ("material_tex", Resource::Texture(g.view(3))),
    ]
}

/// The environment's prefiltered levels as one mipmapped `Rgba32Float` texture (a 1×1
/// texture for a constant): (texture, levels).
fn upload_environment(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    prefiltered: &Prefiltered,
) -> Result<(wgpu::Texture, u32)> {
    // A constant environment has no pyramid: one texel, which every level equals.
    let constant = [prefiltered.sample(Vec3::Y, 0.0)];
    let levels: Vec<(usize, usize, &[Vec3])> = match prefiltered.levels() {
        Some(levels) => levels.iter().map(|l| (l.width, l.height, l.texels.as_slice())).collect(),
        None => vec![(1, 1, &constant[..])],
    };
    let (w, h) = (levels[0].0 as u32, levels[0].1 as u32);
    for (k, l) in levels.iter().enumerate() {
        if (l.0 as u32, l.1 as u32) != ((w >> k).max(1), (h >> k).max(1)) {
            return Err(GpuError::InvalidTexture {
                name: "environment",
                reason: format!("level {k} is {}x{}", l.0, l.1),
            });
        }
    }
    let mut data = Vec::new();
    for (_, _, texels) in &levels {
        data.extend(texels.iter().flat_map(|t| [t.x, t.y, t.z, 1.0]));
    }
    let texture = device.create_texture_with_data(
        queue,
        &wgpu::TextureDescriptor {
            label: Some("epbr environment"),
            size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
            mip_level_count: levels.len() as u32,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba32Float,
            usage: wgpu::TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        },
        wgpu::util::TextureDataOrder::LayerMajor,
        bytemuck::cast_slice(&data),
    );
    Ok((texture, levels.len() as u32))
}

fn environment_sh(prefiltered: &Prefiltered) -> [[f32; 4]; 9] {
    prefiltered.environment.sh().irradiance_coefficients().map(|c| c.extend(0.0).to_array())
}
