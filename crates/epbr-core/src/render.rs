//! glTF scenes through the channel seam: rasterize one camera's view, light it, and hand
//! the compositor its channels, the view behind its transmissive surfaces and the
//! environment as the radiance probe.
//!
//! What the compositor receives: the rasterized channels with E from
//! [`crate::lighting::light_view`]; `emission` = the materials' emission plus the
//! punctual lights' GGX reflection (delta lights are in no radiance image, so the
//! compositor's mirror layer cannot hold them; the sum is additive as emission is);
//! `background` = the frame rasterized without its transmissive primitives and shaded
//! (diffuse, emission, the lights' reflection and the environment's GGX-prefiltered
//! reflection) where the frame has transmissive pixels, the environment along the view
//! ray elsewhere; `background_distance` from the two views' depths; no mirror channel (it
//! is traced: SSRT over the composite, then the probe); the environment as a probe at
//! infinity.

use crate::bsdf::{clamp_cos, mirror_direction};
use crate::error::{Error, Result};
use crate::io::gltf::{CameraNode, GltfScene};
use crate::lighting::{light_view, Environment, LightingSettings, Lit, SceneLights};
use crate::lut::SplitSumLut;
use crate::raster::{rasterize, rasterize_where, Rasterized};
use crate::reference::lighting::{environment_background, shade_behind};
use crate::scene::{ChannelOrigin, ChannelSource, LoadOptions, LoadedScene, Scene};
use glam::{Mat3, Mat4, Vec3};
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

/// Width of a rendered frame when no size is asked for.
pub const DEFAULT_WIDTH: usize = 1280;

/// Which of the file's cameras to look through.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum CameraChoice {
    /// The first camera in node order (a framing view of the scene's bounds if it has none).
    #[default]
    First,
    /// By index among the file's cameras.
    Index(usize),
    /// By node or camera name.
    Name(String),
}

/// How a glTF scene becomes a frame.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    /// The camera.
    pub camera: CameraChoice,
    /// Frame size; `None`: [`DEFAULT_WIDTH`] wide at the camera's aspect (16:9 when the
    /// camera states none).
    pub size: Option<(usize, usize)>,
    /// The environment (light from infinitely far; black by default).
    pub environment: Environment,
    /// Where the environment came from (for messages).
    pub environment_origin: String,
    /// Shadow maps and the bounce.
    pub lighting: LightingSettings,
    /// A local reflection probe rasterized at the camera, this many texels along each of
    /// its six 90° faces (16–2048), resampled to a 4N×2N equirect with its distance map:
    /// mirror rays that leave the screen see the scene behind the camera, parallax-
    /// corrected, instead of the bare environment. `None` (default): the environment at
    /// infinity. Cost: six N×N rasters lit as the frame is (without the bounce), once per
    /// frame; memory 16 bytes a texel of the 8N² equirect. Default 64 (on the dev scenes
    /// +0.2 and +1.7 dB against Cycles, `examples/gltf_vs_cycles.rs`).
    pub camera_probe: Option<u32>,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            camera: CameraChoice::First,
            size: None,
            environment: Environment::Constant(Vec3::ZERO),
            environment_origin: "black (no environment)".into(),
            lighting: LightingSettings::default(),
            camera_probe: Some(64),
        }
    }
}

/// A glTF file as a channel source.
#[derive(Clone, Debug)]
pub struct GltfSource {
    /// The `.gltf` or `.glb`.
    pub path: PathBuf,
    /// How it is rendered.
    pub options: RenderOptions,
}

/// What [`GltfSource::render`] produced, beside the scene.
#[derive(Debug)]
pub struct Rendered {
    /// The scene for the compositor, with provenance.
    pub loaded: LoadedScene,
    /// The lighting of the camera's view, by part.
    pub lit: Lit,
    /// Wall time of each stage (load, shadow maps, raster, lighting, background), ms.
    pub stages: Vec<(&'static str, f64)>,
    /// Bytes of shadow maps.
    pub shadow_bytes: usize,
    /// The camera looked through (name).
    pub camera_name: String,
}

/// A view of the whole scene for a file without cameras: its bounding sphere filling a
/// 45° field of view, seen from +Z and a little above.
pub fn framing_camera(scene: &GltfScene) -> CameraNode {
    let (lo, hi) = scene.bounds().unwrap_or((Vec3::splat(-1.0), Vec3::splat(1.0)));
    let centre = (lo + hi) * 0.5;
    let radius = ((hi - lo).length() * 0.5).max(1e-3);
    let yfov = 45f32.to_radians();
    let eye = centre + Vec3::new(0.0, 0.35, 1.0).normalize() * (radius / (yfov * 0.5).sin());
    CameraNode {
        name: "framing view".into(),
        yfov,
        aspect: None,
        znear: radius * 1e-3,
        zfar: None,
        camera_to_world: Mat4::look_at_rh(eye, centre, Vec3::Y).inverse(),
    }
}

/// The frame size for `camera` when `size` is not given.
pub fn default_size(camera: &CameraNode) -> (usize, usize) {
    let aspect = camera.aspect.filter(|a| a.is_finite() && *a > 0.0).unwrap_or(16.0 / 9.0);
    (DEFAULT_WIDTH, ((DEFAULT_WIDTH as f32 / aspect).round() as usize).max(1))
}

impl GltfSource {
    /// A source with `options`.
    pub fn new(path: impl Into<PathBuf>, options: RenderOptions) -> Self {
        Self { path: path.into(), options }
    }

    /// The camera the options choose in `scene`, and whether it is the framing view (the
    /// file has no camera).
    pub fn pick_camera(&self, scene: &GltfScene) -> Result<(CameraNode, bool)> {
        let bad = |message: String| Error::Gltf { path: self.path.clone(), message };
        let names = || scene.cameras.iter().map(|c| format!("'{}'", c.name)).collect::<Vec<_>>().join(", ");
        match &self.options.camera {
            CameraChoice::First => {
                Ok(scene.cameras.first().cloned().map_or_else(|| (framing_camera(scene), true), |c| (c, false)))
            }
            CameraChoice::Index(k) => scene
                .cameras
                .get(*k)
                .cloned()
                .map(|c| (c, false))
                .ok_or_else(|| bad(format!("no camera {k}: the file has {} ({})", scene.cameras.len(), names()))),
            CameraChoice::Name(n) => {
                scene.cameras.iter().find(|c| c.name == *n).cloned().map(|c| (c, false)).ok_or_else(|| {
                    bad(format!(
                        "no camera named '{n}' (cameras: {})",
                        if scene.cameras.is_empty() { "none".into() } else { names() }
                    ))
                })
            }
        }
    }

    /// Load, rasterize and light the scene.
    pub fn render(&self, load: &LoadOptions) -> Result<Rendered> {
        let mut stages = Vec::new();
        let mut clock = Instant::now();
        let mut lap = |name: &'static str, stages: &mut Vec<(&'static str, f64)>| {
            stages.push((name, clock.elapsed().as_secs_f64() * 1e3));
            clock = Instant::now();
        };
        let scene = GltfScene::load(&self.path)?;
        lap("load", &mut stages);
        let (view, framed) = self.pick_camera(&scene)?;
        let (width, height) = self.options.size.unwrap_or_else(|| default_size(&view));
        let pixels = width as u64 * height as u64;
        if width == 0 || height == 0 || pixels > load.max_pixels {
            return Err(Error::TooLarge { path: self.path.clone(), width, height, pixels, max: load.max_pixels });
        }
        let o = &self.options;
        let lights = SceneLights::new(&scene, &o.environment, &o.lighting.shadows);
        lap("shadow maps", &mut stages);
        let mut main = rasterize(&scene, &view, width, height);
        lap("raster", &mut stages);
        let lit = light_view(&main, &lights, &o.lighting.bounce);
        lap("lighting", &mut stages);
        let c = &mut main.channels;
        c.irradiance = lit.irradiance.clone();
        let emitted: Vec<Vec3> =
            (0..c.len()).map(|k| c.emission.as_ref().map_or(Vec3::ZERO, |e| e[k]) + lit.specular[k]).collect();
        c.emission = emitted.iter().any(|e| *e != Vec3::ZERO).then_some(emitted);
        let transmissive = c.transparency.iter().any(|t| *t > 0.0);
        let prefiltered = (transmissive || o.camera_probe.is_some())
            .then(|| Prefiltered::new(&o.environment, crate::Settings::default().probe.prefilter_samples));
        if let (true, Some(env)) = (transmissive, &prefiltered) {
            let behind = rasterize_where(&scene, &view, width, height, |m| m.transmission <= 0.0);
            let lit_behind = light_view(&behind, &lights, &o.lighting.bounce);
            let shaded = shade_behind(&behind, &lit_behind, env);
            let bc = &behind.channels;
            let c = &mut main.channels;
            c.background_distance = Some(
                (0..c.len())
                    .map(|k| {
                        if c.is_surface(k) && bc.is_surface(k) {
                            (bc.depth[k] - c.depth[k]).max(0.0)
                        } else {
                            f32::INFINITY
                        }
                    })
                    .collect(),
            );
            c.background = Some(shaded);
            lap("background", &mut stages);
        } else {
            let cam = main.camera;
            main.channels.background =
                Some((0..main.channels.len()).map(|k| environment_background(&cam, &o.environment, k)).collect());
        }
        let position = main.camera.camera_to_world.w_axis.truncate();
        let probe = match (o.camera_probe, &prefiltered) {
            (Some(size), Some(env)) => {
                let probe = camera_probe(&scene, &lights, env, position, size.clamp(16, 2048) as usize, view.znear);
                lap("camera probe", &mut stages);
                probe
            }
            _ => o.environment.probe(position),
        };
        let file = self.path.display();
        let camera_name = view.name.clone();
        let mut origins = vec![ChannelOrigin {
            channel: "camera",
            origin: if framed {
                format!("{file}: no camera in the file: a 45° view framing the scene's bounds, {width}x{height}")
            } else {
                format!("{file}: camera '{camera_name}', {width}x{height}")
            },
            defaulted: framed,
        }];
        origins.push(ChannelOrigin {
            channel: "irradiance",
            origin: format!(
                "{} punctual light(s) with {} shadow maps ({}²), environment SH9 × screen-space occlusion, {} bounce ray(s) a pixel",
                scene.lights.len(),
                format!("{:?}", o.lighting.shadows.filter).to_lowercase(),
                o.lighting.shadows.resolution,
                o.lighting.bounce.rays
            ),
            defaulted: false,
        });
        origins.push(ChannelOrigin { channel: "environment", origin: o.environment_origin.clone(), defaulted: false });
        if let Some(size) = o.camera_probe {
            origins.push(ChannelOrigin {
                channel: "probe",
                origin: format!("rasterized at the camera: six {size}² faces, with distances"),
                defaulted: false,
            });
        }
        origins.extend(scene.notes.iter().map(|n| ChannelOrigin {
            channel: "scene",
            origin: format!("{file}: {n}"),
            defaulted: true,
        }));
        let shadow_bytes = lights.shadow_bytes();
        let (scene_out, sanitized) = Scene::new(main.camera, main.channels);
        Ok(Rendered {
            loaded: LoadedScene { scene: scene_out.with_probe(probe), origins, sanitized },
            lit,
            stages,
            shadow_bytes,
            camera_name,
        })
    }
}

impl ChannelSource for GltfSource {
    fn describe(&self) -> String {
        format!("glTF scene {}", self.path.display())
    }

    fn load(&self, options: &LoadOptions) -> Result<LoadedScene> {
        Ok(self.render(options)?.loaded)
    }
}

/// The environment with its GGX-prefiltered levels (built once per frame where a view
/// behind glass or a camera probe shades reflections from it).
pub struct Prefiltered<'a> {
    /// The environment.
    pub environment: &'a Environment,
    pyramid: Option<crate::probe::ProbePyramid>,
}

impl<'a> Prefiltered<'a> {
    /// Prefilter `environment` at [`BASELINE_PREFILTER_LEVELS`] roughness levels (`samples`
    /// GGX samples a texel); a constant needs none.
    pub fn new(environment: &'a Environment, samples: u32) -> Self {
        let pyramid = match environment {
            Environment::Image(_) => Some(crate::reference::probe::build_pyramid(
                &environment.probe(Vec3::ZERO),
                BASELINE_PREFILTER_LEVELS,
                samples,
            )),
            Environment::Constant(_) => None,
        };
        Self { environment, pyramid }
    }

    /// The GGX-prefiltered levels (roughness k/(L−1) at level k, each half the last's
    /// size), or `None` for a constant environment (every level is the constant).
    pub fn levels(&self) -> Option<&[crate::probe::ProbeImage]> {
        self.pyramid.as_ref().map(|p| p.prefiltered.as_slice())
    }

    /// Prefiltered radiance from world direction `dir` for perceptual roughness `r`.
    pub fn sample(&self, dir: Vec3, r: f32) -> Vec3 {
        match &self.pyramid {
            Some(p) => p.sample_rough(dir, r),
            None => self.environment.radiance(dir),
        }
    }
}

/// A radiance probe with its distance map rasterized at `position`: six 90° views along
/// ±X, ±Y, ±Z, each `size`² (transmissive primitives left out, as behind glass), lit
/// without the bounce and shaded as [`shade_behind`] does, resampled (nearest) to a
/// 4·size × 2·size equirect in world axes; the environment at +∞ where a view hits nothing.
pub fn camera_probe(
    scene: &GltfScene,
    lights: &SceneLights,
    environment: &Prefiltered,
    position: Vec3,
    size: usize,
    znear: f32,
) -> crate::probe::Probe {
    let axes = [Vec3::X, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Y, Vec3::Z, Vec3::NEG_Z];
    let bounce = crate::lighting::BounceSettings { rays: 0, ..Default::default() };
    let faces: Vec<(Mat4, Rasterized, Vec<Vec3>)> = axes
        .iter()
        .map(|&axis| {
            let world_to_face = crate::lighting::shadow::look_along(position, axis);
            let node = CameraNode {
                name: "probe face".into(),
                yfov: std::f32::consts::FRAC_PI_2,
                aspect: Some(1.0),
                znear,
                zfar: None,
                camera_to_world: world_to_face.inverse(),
            };
            let face = rasterize_where(scene, &node, size, size, |m| m.transmission <= 0.0);
            let lit = light_view(&face, lights, &bounce);
            let radiance = shade_behind(&face, &lit, environment);
            (world_to_face, face, radiance)
        })
        .collect();
    let (w, h) = (4 * size, 2 * size);
    let (texels, distance): (Vec<Vec3>, Vec<f32>) = (0..w * h)
        .into_par_iter()
        .map(|k| {
            let d = crate::probe::equirect_dir(((k % w) as f32 + 0.5) / w as f32, ((k / w) as f32 + 0.5) / h as f32);
            let f = (0..6).max_by(|a, b| d.dot(axes[*a]).total_cmp(&d.dot(axes[*b]))).unwrap_or(0);
            let (to_face, face, radiance) = &faces[f];
            let q = to_face.transform_vector3(d);
            let Some((x, y)) = face.camera.project(q) else {
                return (environment.environment.radiance(d), f32::INFINITY);
            };
            let idx = (y.floor().clamp(0.0, size as f32 - 1.0) as usize) * size
                + x.floor().clamp(0.0, size as f32 - 1.0) as usize;
            let depth = face.channels.depth[idx];
            (radiance[idx], if face.channels.is_surface(idx) { depth } else { f32::INFINITY })
        })
        .unzip();
    crate::probe::Probe::new(w, h, texels, Some(distance), position, Mat3::IDENTITY).0
}

/// The standard deferred renderer on the same G-buffer — the engine's "off" switch and
/// the baseline ePBR is measured against: diffuse A·E, specular from the split-sum
/// (A_lut·F0 + B_lut) times the environment prefiltered for GGX at the pixel's roughness
/// along the reflected ray (no screen-space reflections), transmission as the environment
/// seen straight through (prefiltered at the transmission lobe's roughness), emission
/// (with the lights' reflection, as the scene carries it), and the background where no
/// surface is. The diffuse model, thin slab and transmission lobe are `settings`'.
pub fn deferred_baseline(scene: &Scene, environment: &Environment, settings: &crate::Settings) -> Vec<Vec3> {
    use crate::reference::composite::{diffuse_term, transmission_term};
    let c = &scene.channels;
    let cam = &scene.camera;
    let rot = Mat3::from_mat4(cam.camera_to_world);
    let lut = SplitSumLut::cached(settings.lut);
    let env = Prefiltered::new(environment, settings.probe.prefilter_samples);
    let prefiltered = |dir: Vec3, r: f32| env.sample(dir, r);
    (0..c.len())
        .into_par_iter()
        .map(|idx| {
            let sky = c.background.as_ref().map_or(Vec3::ZERO, |b| b[idx]);
            if !c.is_surface(idx) {
                return sky;
            }
            let ray = cam.ray_dir((idx % c.width) as f32, (idx / c.width) as f32);
            let (n, v) = (c.normal[idx], -ray);
            let n_dot_v = clamp_cos(n.dot(v));
            let (t, r, a) = (c.transparency[idx], c.roughness[idx], c.albedo[idx]);
            let m = if t > 0.0 { 0.0 } else { c.metallic[idx] };
            let e = lut.sample(n_dot_v, r);
            let diffuse = diffuse_term(scene, settings, idx, &e);
            let specular = e.specular_weight(a, m, settings.fresnel) * prefiltered(rot * mirror_direction(n, v), r);
            // What shows through: the environment straight behind, at the lobe's roughness.
            let behind = if t > 0.0 {
                prefiltered(rot * ray, settings.transmission_lobe.lobe_roughness(r).min(1.0))
            } else {
                Vec3::ZERO
            };
            let transmission = transmission_term(scene, &lut, settings, idx, n_dot_v, &e, behind);
            let cov = c.coverage.as_ref().map_or(1.0, |x| x[idx]);
            (diffuse + specular + transmission + scene.emission(idx)) * cov + sky * (1.0 - cov)
        })
        .collect()
}

/// Roughness levels of the baseline's prefiltered environment (0, 0.2, …, 1).
pub const BASELINE_PREFILTER_LEVELS: u32 = 6;
