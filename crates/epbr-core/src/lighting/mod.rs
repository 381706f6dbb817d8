//! Deferred lighting of a rasterized glTF view: the irradiance channel E (the folder's
//! Lambert convention, E/π of a white Lambertian) from the scene's punctual lights with
//! shadow maps, the environment's diffuse irradiance (order-2 spherical harmonics) times
//! screen-space ambient occlusion, and one screen-space diffuse bounce of the lit frame.
//! This is the CPU reference a GPU lighting pass is to be tested against.
//!
//! Units are glTF's: a directional light of I lux gives irradiance I·cos θ, a point or
//! spot light of I cd gives I·cos θ / d² (times the spot's cone and the range window), and
//! the environment is radiance in the same units, so a white Lambertian under a 1-lux sun
//! at normal incidence has radiance 1/π.

pub mod sh;
pub mod shadow;

use crate::bsdf::{
    alpha_from_roughness, f0_from_metallic, sample_cosine_hemisphere, specular_brdf, Masking, DIELECTRIC_F0,
};
use crate::io::gltf::{GltfScene, Light, LightKind};
use crate::probe::{Probe, ProbeImage};
use crate::raster::Rasterized;
use glam::{Mat3, Vec3};
use rayon::prelude::*;
use sh::Sh9;
use shadow::{LightShadow, ShadowSettings};
use std::f32::consts::PI;

/// The environment at infinity: world axes, Y up, the probe convention
/// u = 0.5 + atan2(x, −z)/2π, v = acos(y)/π.
#[derive(Clone, Debug, PartialEq)]
pub enum Environment {
    /// Constant radiance in every direction (black: no environment).
    Constant(Vec3),
    /// An equirect radiance image.
    Image(ProbeImage),
}

impl Environment {
    /// Radiance arriving from world direction `dir`.
    pub fn radiance(&self, dir: Vec3) -> Vec3 {
        match self {
            Environment::Constant(c) => *c,
            Environment::Image(img) => img.sample(dir),
        }
    }

    /// Its projection on nine spherical harmonics.
    pub fn sh(&self) -> Sh9 {
        match self {
            Environment::Constant(c) => Sh9::constant(*c),
            Environment::Image(img) => Sh9::project(img, Mat3::IDENTITY),
        }
    }

    /// As a radiance probe at infinity (what traced mirror rays that leave the screen see).
    pub fn probe(&self, position: Vec3) -> Probe {
        match self {
            Environment::Constant(c) => Probe::new(1, 1, vec![*c], None, position, Mat3::IDENTITY).0,
            Environment::Image(img) => {
                Probe::new(img.width, img.height, img.texels.clone(), None, position, Mat3::IDENTITY).0
            }
        }
    }
}

/// The screen-space diffuse bounce (and the ambient occlusion its rays measure).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BounceSettings {
    /// Cosine-distributed rays per pixel (0–64; 0 = no bounce and no occlusion; default
    /// 8): cost linear in it, noise ∝ 1/√rays before the 5×5 filter.
    pub rays: u32,
    /// March steps per ray, geometrically spaced (4–256; default 24).
    pub steps: u32,
    /// Longest ray, as a multiple of the pixel's distance from the camera (0.01–100;
    /// default 1).
    pub max_distance_scale: f32,
    /// Depth a hit may lie behind the surface it is found under, as a fraction of that
    /// surface's distance (0.001–1; default 0.05): larger finds thin occluders, smaller
    /// lets rays pass behind objects.
    pub thickness: f32,
}

impl Default for BounceSettings {
    fn default() -> Self {
        Self { rays: 8, steps: 24, max_distance_scale: 1.0, thickness: 0.05 }
    }
}

/// Lighting settings.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LightingSettings {
    /// Shadow maps.
    pub shadows: ShadowSettings,
    /// Screen-space bounce and occlusion.
    pub bounce: BounceSettings,
}

/// A lit view: E and its parts (all E/π, the channel's scale), per pixel.
#[derive(Clone, Debug)]
pub struct Lit {
    /// Punctual lights through their shadows.
    pub direct: Vec<Vec3>,
    /// The environment's irradiance times the ambient visibility.
    pub environment: Vec<Vec3>,
    /// Radiance of the frame's own surfaces along the bounce rays.
    pub bounce: Vec<Vec3>,
    /// Ambient visibility in [0, 1] (1 without bounce rays).
    pub visibility: Vec<f32>,
    /// E = direct + environment + bounce.
    pub irradiance: Vec<Vec3>,
    /// The punctual lights' GGX reflection toward the camera (radiance): delta lights are
    /// in no radiance image, so the mirror layer never holds them.
    pub specular: Vec<Vec3>,
}

/// A light with what its shading reads at every pixel, computed once.
struct Punctual {
    light: Light,
    shadow: LightShadow,
    /// Unit direction toward a directional light; a spot's unit axis.
    axis: Vec3,
    /// A spot's cos(outer) and 1 / (cos(inner) − cos(outer)).
    cone: Option<(f32, f32)>,
}

impl Punctual {
    fn new(scene: &GltfScene, light: &Light, settings: &ShadowSettings) -> Self {
        let (axis, cone) = match light.kind {
            LightKind::Directional => (-light.direction.normalize_or(Vec3::NEG_Y), None),
            LightKind::Point => (Vec3::NEG_Z, None),
            LightKind::Spot { inner, outer } => (
                light.direction.normalize_or(Vec3::NEG_Z),
                Some((outer.cos(), 1.0 / (inner.cos() - outer.cos()).max(0.001))),
            ),
        };
        Self { light: light.clone(), shadow: LightShadow::render(scene, light, settings), axis, cone }
    }
}

/// The scene's lights with their shadow maps, rendered once and shared by every view.
pub struct SceneLights {
    lights: Vec<Punctual>,
    sh: Sh9,
}

impl SceneLights {
    /// Render the shadow maps of every light of `scene` and project the environment.
    pub fn new(scene: &GltfScene, environment: &Environment, settings: &ShadowSettings) -> Self {
        let lights = scene.lights.par_iter().map(|l| Punctual::new(scene, l, settings)).collect();
        Self { lights, sh: environment.sh() }
    }

    /// Bytes of shadow maps.
    pub fn shadow_bytes(&self) -> usize {
        self.lights.iter().map(|l| l.shadow.bytes()).sum()
    }

    /// The environment's spherical harmonics.
    pub fn sh(&self) -> &Sh9 {
        &self.sh
    }

    /// What the punctual lights give at world point `p` with world normal `n`, seen from
    /// unit direction `v` (toward the eye) on a surface of specular colour `f0` and GGX
    /// α `alpha`: (E/π, the GGX reflection of the lights as radiance).
    pub fn direct(&self, p: Vec3, n: Vec3, v: Vec3, f0: Vec3, alpha: f32) -> (Vec3, Vec3) {
        let (mut e, mut specular) = (Vec3::ZERO, Vec3::ZERO);
        for Punctual { light, shadow, axis, cone } in &self.lights {
            let (l, irradiance) = match light.kind {
                LightKind::Directional => (*axis, light.intensity),
                LightKind::Point | LightKind::Spot { .. } => {
                    let to = light.position - p;
                    let d2 = to.length_squared().max(1e-12);
                    let d = d2.sqrt();
                    let l = to / d;
                    // KHR_lights_punctual's range window: clamp(1 − (d/range)⁴, 0, 1) / d².
                    let window = light.range.map_or(1.0, |r| (1.0 - (d / r).powi(4)).clamp(0.0, 1.0));
                    let cone = cone.map_or(1.0, |(cos_outer, scale)| {
                        let t = ((axis.dot(-l) - cos_outer) * scale).clamp(0.0, 1.0);
                        t * t
                    });
                    (l, light.intensity * window * cone / d2)
                }
            };
            let cos = n.dot(l);
            if cos <= 0.0 || irradiance <= 0.0 {
                continue;
            }
            let arriving = light.color * (irradiance * cos * shadow.visibility(p, n, l));
            e += arriving / PI;
            specular += arriving * specular_brdf(n, v, l, f0, alpha, Masking::SmithGgx);
        }
        (e, specular)
    }
}

/// A stable per-pixel rotation of the ray pattern: 16 offsets over a 4×4 tile (a 4×4
/// Bayer order), so that the 5×5 filter sees every offset.
fn tile_offset(i: usize, j: usize) -> f32 {
    const BAYER: [u8; 16] = [0, 8, 2, 10, 12, 4, 14, 6, 3, 11, 1, 9, 15, 7, 13, 5];
    (BAYER[(j % 4) * 4 + i % 4] as f32 + 0.5) / 16.0
}

/// Light `view`: direct light, environment × visibility, and the screen-space bounce.
pub fn light_view(view: &Rasterized, lights: &SceneLights, settings: &BounceSettings) -> Lit {
    let c = &view.channels;
    let n = c.len();
    let cam = &view.camera;
    let rot = Mat3::from_mat4(cam.camera_to_world);
    let first: Vec<(Vec3, Vec3, Vec3)> = (0..n)
        .into_par_iter()
        .map(|idx| {
            if !c.is_surface(idx) {
                return (Vec3::ZERO, Vec3::ZERO, Vec3::ZERO);
            }
            let ray = cam.ray_dir((idx % c.width) as f32, (idx / c.width) as f32);
            let p = cam.camera_to_world.transform_point3(ray * c.depth[idx]);
            let nw = (rot * c.normal[idx]).normalize_or_zero();
            let v = -(rot * ray);
            let f0 = if c.transparency[idx] > 0.0 {
                Vec3::splat(DIELECTRIC_F0)
            } else {
                f0_from_metallic(c.albedo[idx], c.metallic[idx])
            };
            let (direct, specular) = lights.direct(p, nw, v, f0, alpha_from_roughness(c.roughness[idx]));
            (direct, lights.sh.irradiance(nw), specular)
        })
        .collect();
    // What a bounce ray that lands on a pixel gathers: its diffuse exit radiance under
    // the direct light and the unoccluded environment, and its emission.
    let exitant: Vec<Vec3> = (0..n)
        .into_par_iter()
        .map(|idx| {
            if !c.is_surface(idx) {
                return Vec3::ZERO;
            }
            let (d, a, _) = first[idx];
            let diffuse = c.albedo[idx] * (1.0 - c.metallic[idx]) * (1.0 - c.transparency[idx]);
            diffuse * (d + a) + c.emission.as_ref().map_or(Vec3::ZERO, |e| e[idx])
        })
        .collect();
    let (visibility, bounce) = if settings.rays == 0 {
        (vec![1.0; n], vec![Vec3::ZERO; n])
    } else {
        let raw: Vec<(f32, Vec3)> =
            (0..n).into_par_iter().map(|idx| trace_bounce(view, &exitant, idx, settings)).collect();
        filter_bounce(view, &raw)
    };
    let environment: Vec<Vec3> = (0..n).map(|k| first[k].1 * visibility[k]).collect();
    let direct: Vec<Vec3> = first.iter().map(|f| f.0).collect();
    let specular = first.iter().map(|f| f.2).collect();
    let irradiance = (0..n).map(|k| direct[k] + environment[k] + bounce[k]).collect();
    Lit { direct, environment, bounce, visibility, irradiance, specular }
}

/// One pixel's bounce rays: (fraction that escape, mean radiance they gather).
fn trace_bounce(view: &Rasterized, exitant: &[Vec3], idx: usize, s: &BounceSettings) -> (f32, Vec3) {
    let c = &view.channels;
    let cam = &view.camera;
    if !c.is_surface(idx) {
        return (1.0, Vec3::ZERO);
    }
    let (i, j) = (idx % c.width, idx / c.width);
    let depth = c.depth[idx];
    let p = cam.ray_dir(i as f32, j as f32) * depth;
    let nrm = c.normal[idx];
    let footprint = depth / cam.focal_px();
    let origin = p + nrm * (2.0 * footprint);
    let (t_min, t_max) = (2.0 * footprint, (s.max_distance_scale.clamp(0.01, 100.0) * depth).max(4.0 * footprint));
    let steps = s.steps.clamp(4, 256);
    let growth = (t_max / t_min).powf(1.0 / (steps - 1) as f32);
    let (tangent, bitangent) = orthonormal(nrm);
    let rays = s.rays.clamp(1, 64);
    let offset = tile_offset(i, j);
    let mut open = 0.0;
    let mut gathered = Vec3::ZERO;
    for k in 0..rays {
        let u1 = (k as f32 + 0.5) / rays as f32;
        let u2 = (k as f32 * 0.618_034 + offset).fract();
        let local = sample_cosine_hemisphere([u1, u2]);
        let d = tangent * local.x + bitangent * local.y + nrm * local.z;
        let mut t = t_min;
        let mut prev = 0.0;
        let mut hit = None;
        for _ in 0..steps {
            let q = origin + d * t;
            let Some((x, y)) = cam.project(q) else { break };
            if x < 0.0 || y < 0.0 || x >= c.width as f32 || y >= c.height as f32 {
                break;
            }
            let k = y as usize * c.width + x as usize;
            if k != idx && c.is_surface(k) {
                let behind = q.length() - c.depth[k];
                if behind > 0.0 && behind < (s.thickness.clamp(0.001, 1.0) * c.depth[k]).max(t - prev) {
                    hit = Some(k);
                    break;
                }
            }
            prev = t;
            t *= growth;
        }
        match hit {
            Some(k) => gathered += exitant[k],
            None => open += 1.0,
        }
    }
    (open / rays as f32, gathered / rays as f32)
}

/// A tangent frame around unit `n`.
fn orthonormal(n: Vec3) -> (Vec3, Vec3) {
    let helper = if n.z.abs() < 0.9 { Vec3::Z } else { Vec3::X };
    let t = helper.cross(n).normalize();
    (t, n.cross(t))
}

/// Average each pixel's (visibility, bounce) over the 5×5 neighbours on the same surface
/// (distance within 5 %, normals within 37°), which span every offset of the 4×4 ray
/// pattern.
fn filter_bounce(view: &Rasterized, raw: &[(f32, Vec3)]) -> (Vec<f32>, Vec<Vec3>) {
    let c = &view.channels;
    let (w, h) = (c.width as i64, c.height as i64);
    let out: Vec<(f32, Vec3)> = (0..c.len())
        .into_par_iter()
        .map(|idx| {
            if !c.is_surface(idx) {
                return raw[idx];
            }
            let (i, j) = ((idx % c.width) as i64, (idx / c.width) as i64);
            let (d0, n0) = (c.depth[idx], c.normal[idx]);
            let (mut v, mut b, mut wsum) = (0.0, Vec3::ZERO, 0.0);
            for y in (j - 2).max(0)..=(j + 2).min(h - 1) {
                for x in (i - 2).max(0)..=(i + 2).min(w - 1) {
                    let k = (y * w + x) as usize;
                    if !c.is_surface(k) || (c.depth[k] - d0).abs() > 0.05 * d0 || c.normal[k].dot(n0) < 0.8 {
                        continue;
                    }
                    v += raw[k].0;
                    b += raw[k].1;
                    wsum += 1.0;
                }
            }
            (v / wsum, b / wsum)
        })
        .collect();
    out.into_iter().unzip()
}
