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

use crate::bsdf::{specular_brdf, Masking};
use crate::io::gltf::{GltfScene, Light, LightKind};
use crate::probe::{Probe, ProbeImage};
use crate::raster::Rasterized;
use crate::reference::lighting;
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
        let (axis, cone) = light_axis_and_cone(light);
        Self { light: light.clone(), shadow: LightShadow::render(scene, light, settings), axis, cone }
    }
}

/// What shading reads of a light: the unit direction toward a directional light or a
/// spot's unit axis (−Z for a point light), and a spot's cos(outer) with
/// 1 / (cos(inner) − cos(outer)).
pub fn light_axis_and_cone(light: &Light) -> (Vec3, Option<(f32, f32)>) {
    match light.kind {
        LightKind::Directional => (-light.direction.normalize_or(Vec3::NEG_Y), None),
        LightKind::Point => (Vec3::NEG_Z, None),
        LightKind::Spot { inner, outer } => (
            light.direction.normalize_or(Vec3::NEG_Z),
            Some((outer.cos(), 1.0 / (inner.cos() - outer.cos()).max(0.001))),
        ),
    }
}

/// The scene's lights with their shadow maps, rendered once and shared by every view.
pub struct SceneLights {
    lights: Vec<Punctual>,
    pub(crate) sh: Sh9,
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

/// Light `view`: direct light, environment × visibility, and the screen-space bounce.
pub fn light_view(view: &Rasterized, lights: &SceneLights, settings: &BounceSettings) -> Lit {
    let c = &view.channels;
    let n = c.len();
    let first: Vec<(Vec3, Vec3, Vec3)> =
        (0..n).into_par_iter().map(|idx| lighting::light_direct(view, lights, idx)).collect();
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
            (0..n).into_par_iter().map(|idx| lighting::trace_bounce(view, &exitant, idx, settings)).collect();
        lighting::filter_bounce(view, &raw)
    };
    let environment: Vec<Vec3> = (0..n).map(|k| first[k].1 * visibility[k]).collect();
    let direct: Vec<Vec3> = first.iter().map(|f| f.0).collect();
    let specular = first.iter().map(|f| f.2).collect();
    let irradiance = (0..n).map(|k| direct[k] + environment[k] + bounce[k]).collect();
    Lit { direct, environment, bounce, visibility, irradiance, specular }
}
