//! A procedural scene at any resolution (tests and benchmarks): a floor with roughness
//! bands, a metallic sphere, a rough glass pane and a back wall, ray-traced analytically,
//! with procedural mirror, background and irradiance channels; and a chrome sphere before
//! a plane mirror that faces the camera, traced exactly ([`facing_mirror`]); and a glossy
//! metal plane under two small distant lights with its exact reflection ([`glossy_plane`]).

use crate::camera::Camera;
use crate::scene::{Channels, Scene};
use glam::Vec3;

fn checker(p: Vec3, scale: f32) -> f32 {
    let q = (p * scale).floor();
    if (q.x + q.y + q.z) as i32 % 2 == 0 {
        1.0
    } else {
        0.25
    }
}

/// Radiance of the procedural environment along `dir` from `origin`: a bright sky band,
/// a checkered ground, and one small bright light (HDR).
fn environment(origin: Vec3, dir: Vec3) -> Vec3 {
    if dir.y < -1e-3 {
        let t = (-1.0 - origin.y) / dir.y;
        let p = origin + dir * t;
        return Vec3::new(0.6, 0.5, 0.4) * checker(p, 1.5);
    }
    let light = Vec3::new(0.3, 0.8, -0.5).normalize();
    let sky = Vec3::new(0.4, 0.55, 0.9) * (0.5 + 0.5 * dir.y.max(0.0));
    if dir.dot(light) > 0.995 {
        sky + Vec3::splat(40.0)
    } else {
        sky
    }
}

/// The synthetic scene at `width`×`height` (45° vertical field of view).
pub fn scene(width: usize, height: usize) -> Scene {
    let camera = Camera::looking_down_z(width, height, 45.0);
    let n = width * height;
    let mut c = Channels::uniform(width, height, Vec3::splat(0.5), 0.5, 1.0);
    c.mirror = Some(vec![Vec3::ZERO; n]);
    c.background = Some(vec![Vec3::ZERO; n]);
    c.mirror_distance = Some(vec![f32::INFINITY; n]);
    c.background_distance = Some(vec![0.0; n]);
    let sphere_c = Vec3::new(-0.4, -0.3, -4.0);
    let sphere_r = 0.7;
    for j in 0..height {
        for i in 0..width {
            let idx = j * width + i;
            let d = camera.ray_dir(i as f32, j as f32);
            // Opaque hits: floor y = −1, sphere, back wall z = −9.
            let mut best = (f32::INFINITY, Vec3::ZERO, 0u8);
            if d.y < 0.0 {
                best = ((-1.0) / d.y, Vec3::Y, 1);
            }
            if let Some(t) = ray_sphere(Vec3::ZERO, d, sphere_c, sphere_r).filter(|&t| t > 0.0 && t < best.0) {
                best = (t, (d * t - sphere_c) / sphere_r, 2);
            }
            if d.z < 0.0 {
                let t = -9.0 / d.z;
                if t < best.0 {
                    best = (t, Vec3::Z, 3);
                }
            }
            // Glass pane z = −2.5, x ∈ [0.2, 1.4], y ∈ [−1, 0.6].
            let tg = -2.5 / d.z.min(-1e-6);
            let pg = d * tg;
            let glass = tg < best.0 && (0.2..1.4).contains(&pg.x) && (-1.0..0.6).contains(&pg.y);
            let (t, normal, id) = best;
            if id == 0 && !glass {
                c.depth[idx] = 0.0;
                c.normal[idx] = Vec3::ZERO;
                continue;
            }
            let p = d * t;
            let opaque_radiance = match id {
                1 => Vec3::new(0.7, 0.7, 0.65) * checker(p, 2.0),
                2 => Vec3::new(0.9, 0.6, 0.3),
                _ => Vec3::new(0.3, 0.4, 0.5) * checker(p, 1.0),
            };
            let irr = |nrm: Vec3| Vec3::splat(0.3 + 0.7 * nrm.y.max(0.0)) + Vec3::new(0.05, 0.0, 0.0);
            if glass {
                c.depth[idx] = tg;
                c.normal[idx] = Vec3::Z;
                c.albedo[idx] = Vec3::new(0.9, 0.95, 1.0);
                c.roughness[idx] = 0.25 + 0.5 * ((pg.y + 1.0) / 1.6).clamp(0.0, 1.0) * 0.5;
                c.transparency[idx] = 0.9;
                c.irradiance[idx] = irr(Vec3::Z);
                let r = crate::bsdf::mirror_direction(Vec3::Z, -d);
                if let Some(m) = c.mirror.as_mut() {
                    m[idx] = environment(pg, r);
                }
                if let Some(bg) = c.background.as_mut() {
                    bg[idx] = if id == 0 { environment(pg, d) } else { opaque_radiance * irr(normal) };
                }
                if let Some(bd) = c.background_distance.as_mut() {
                    bd[idx] = if id == 0 { f32::INFINITY } else { t - tg };
                }
                continue;
            }
            c.depth[idx] = t;
            c.normal[idx] = normal;
            c.irradiance[idx] = irr(normal);
            match id {
                1 => {
                    c.albedo[idx] = Vec3::new(0.7, 0.7, 0.65) * checker(p, 2.0);
                    // Roughness bands with distance.
                    c.roughness[idx] = [0.05, 0.2, 0.4, 0.7][((-p.z) as usize / 2).min(3)];
                }
                2 => {
                    c.albedo[idx] = Vec3::new(0.95, 0.64, 0.54);
                    c.roughness[idx] = 0.3;
                    c.metallic[idx] = 1.0;
                }
                _ => {
                    c.albedo[idx] = Vec3::new(0.3, 0.4, 0.5) * checker(p, 1.0);
                    c.roughness[idx] = 0.9;
                }
            }
            let r = crate::bsdf::mirror_direction(normal, -d);
            // Mirror: the sphere seen from the floor, else the environment.
            let (mr, md) = match ray_sphere(p, r, sphere_c, sphere_r).filter(|&t| id != 2 && t > 0.0) {
                Some(t) => (Vec3::new(0.9, 0.6, 0.3) * 0.8, t),
                None => (environment(p, r), f32::INFINITY),
            };
            if let Some(m) = c.mirror.as_mut() {
                m[idx] = mr;
            }
            if let Some(md_img) = c.mirror_distance.as_mut() {
                md_img[idx] = md;
            }
            if let Some(bg) = c.background.as_mut() {
                bg[idx] = opaque_radiance * irr(normal);
            }
        }
    }
    let radiance: Vec<Vec3> = (0..n).map(|k| c.albedo[k] * c.irradiance[k]).collect();
    c.radiance = Some(radiance);
    Scene::new(camera, c).0
}

/// `scene` with no glass and a hole (depth and normal 0: no surface) at the representative
/// pixel of every `stride`×`stride` tail cell (`reference::tail::tail_representative`):
/// no cell is then on any pixel's surface, so every pixel with a tail is left to
/// `blur_tail_fallback` (its worst case: most of the frame).
pub fn without_tail_representatives(mut scene: Scene, stride: usize) -> Scene {
    let c = &mut scene.channels;
    let (w, h) = (c.width, c.height);
    c.transparency.iter_mut().for_each(|t| *t = 0.0);
    for cj in 0..h.div_ceil(stride) {
        for ci in 0..w.div_ceil(stride) {
            let (i, j) = crate::reference::tail::tail_representative(ci, cj, stride, w, h);
            c.depth[j * w + i] = 0.0;
            c.normal[j * w + i] = Vec3::ZERO;
        }
    }
    scene
}

/// The procedural environment as a radiance probe at the synthetic camera (the origin):
/// `width`×`height` equirect, each texel sampled at its centre, with the distance to the
/// ground plane y = −1 (+∞ above the horizon).
pub fn probe(width: usize, height: usize) -> crate::probe::Probe {
    use crate::probe::{equirect_dir, Probe};
    let mut radiance = Vec::with_capacity(width * height);
    let mut distance = Vec::with_capacity(width * height);
    for j in 0..height {
        for i in 0..width {
            let d = equirect_dir((i as f32 + 0.5) / width as f32, (j as f32 + 0.5) / height as f32);
            radiance.push(environment(Vec3::ZERO, d));
            distance.push(if d.y < -1e-3 { 1.0 / -d.y } else { f32::INFINITY });
        }
    }
    Probe::new(width, height, radiance, Some(distance), Vec3::ZERO, glam::Mat3::IDENTITY).0
}

// ---- A chrome sphere before a plane mirror that faces the camera ---------------------
//
// Ray-traced exactly, no renderer involved: every surface is a perfect mirror of
// reflectance 1 (F = 1 at every angle), so the exact image is the mirror channel itself,
// and the traced path can be scored against it. The wall mirror's rays come back toward
// the camera and meet the sphere's back, which the camera never sees.

const MIRROR_SPHERE_CENTRE: Vec3 = Vec3::new(-0.2, -0.2, -4.4);
const MIRROR_SPHERE_RADIUS: f32 = 0.7;
/// The mirror plane through (0, 0, MIRROR_WALL) (camera space), facing the camera turned
/// 30° about the vertical: its image of the sphere's back lies beside the sphere.
const MIRROR_WALL: f32 = -6.0;

fn mirror_wall_normal() -> Vec3 {
    let a = 30f32.to_radians();
    Vec3::new(-a.sin(), 0.0, a.cos())
}

/// The sky: smooth, and different in every direction.
fn mirror_sky(d: Vec3) -> Vec3 {
    Vec3::new(0.25 + 0.75 * d.y.max(0.0), 0.35 + 0.3 * (0.5 + 0.5 * d.x), 0.5 + 0.4 * d.z * d.z)
}

/// Where the ray o + t·d (d a unit vector) enters the sphere: the nearer root t of
/// |o + t·d − centre| = radius (negative when the sphere lies behind o); `None` if the
/// line misses it.
fn ray_sphere(o: Vec3, d: Vec3, centre: Vec3, radius: f32) -> Option<f32> {
    let oc = o - centre;
    let b = oc.dot(d);
    let disc = b * b - (oc.length_squared() - radius * radius);
    (disc > 0.0).then(|| -b - disc.sqrt())
}

/// The first surface along o + t·d: (t, normal).
fn mirror_hit(o: Vec3, d: Vec3) -> Option<(f32, Vec3)> {
    let mut best: Option<(f32, Vec3)> = ray_sphere(o, d, MIRROR_SPHERE_CENTRE, MIRROR_SPHERE_RADIUS)
        .filter(|&t| t > 1e-4)
        .map(|t| (t, (o + d * t - MIRROR_SPHERE_CENTRE) / MIRROR_SPHERE_RADIUS));
    let n = mirror_wall_normal();
    let (along, gap) = (n.dot(d), n.dot(Vec3::new(0.0, 0.0, MIRROR_WALL) - o));
    if along < 0.0 && gap < 0.0 {
        let t = gap / along;
        if best.is_none_or(|(tb, _)| t < tb) {
            best = Some((t, n));
        }
    }
    best
}

/// Radiance along o + t·d, with up to `depth` further reflections.
fn mirror_trace(o: Vec3, d: Vec3, depth: u32) -> Vec3 {
    match mirror_hit(o, d) {
        Some((t, n)) if depth > 0 => {
            let p = o + d * t;
            mirror_trace(p + n * 1e-4, crate::bsdf::mirror_direction(n, -d), depth - 1)
        }
        Some(_) => Vec3::ZERO,
        None => mirror_sky(d),
    }
}

/// A chrome sphere before a plane mirror that faces the camera (turned 30°), both perfect
/// mirrors of reflectance 1, under an analytic sky, at `width`×`height` (45° vertical field
/// of view): the scene, with its exact mirror channel, and its exact image (the same
/// values: F = 1).
pub fn facing_mirror(width: usize, height: usize) -> (Scene, Vec<Vec3>) {
    let camera = Camera::looking_down_z(width, height, 45.0);
    let mut c = Channels::uniform(width, height, Vec3::ONE, 0.0, 1.0);
    let mut exact = vec![Vec3::ZERO; width * height];
    for j in 0..height {
        for i in 0..width {
            let idx = j * width + i;
            let d = camera.ray_dir(i as f32, j as f32);
            let (t, n) = mirror_hit(Vec3::ZERO, d).expect("the wall fills the view");
            c.depth[idx] = t;
            c.normal[idx] = n;
            c.metallic[idx] = 1.0;
            c.irradiance[idx] = Vec3::ZERO;
            exact[idx] = mirror_trace(d * t + n * 1e-4, crate::bsdf::mirror_direction(n, -d), 8);
        }
    }
    c.mirror = Some(exact.clone());
    let (scene, _) = Scene::new(camera, c);
    (scene, exact)
}

/// [`facing_mirror`]'s probe at the camera: radiance and first-hit distances, traced.
pub fn facing_mirror_probe(width: usize, height: usize) -> crate::probe::Probe {
    let mut radiance = Vec::with_capacity(width * height);
    let mut distance = Vec::with_capacity(width * height);
    for j in 0..height {
        for i in 0..width {
            let d = crate::probe::equirect_dir((i as f32 + 0.5) / width as f32, (j as f32 + 0.5) / height as f32);
            radiance.push(mirror_trace(Vec3::ZERO, d, 8));
            distance.push(mirror_hit(Vec3::ZERO, d).map_or(f32::INFINITY, |(t, _)| t));
        }
    }
    crate::probe::Probe::new(width, height, radiance, Some(distance), Vec3::ZERO, glam::Mat3::IDENTITY).0
}

/// [`facing_mirror`]'s wall pixels whose mirror ray meets the sphere (its back, seen from the
/// wall).
pub fn facing_mirror_sees_the_sphere(scene: &Scene) -> Vec<usize> {
    let c = &scene.channels;
    (0..c.len())
        .filter(|&idx| {
            let d = scene.camera.ray_dir((idx % c.width) as f32, (idx / c.width) as f32);
            let n = c.normal[idx];
            if n.dot(mirror_wall_normal()) < 0.999 {
                return false;
            }
            let p = d * c.depth[idx];
            mirror_hit(p + n * 1e-4, crate::bsdf::mirror_direction(n, -d))
                .is_some_and(|(_, m)| m.dot(mirror_wall_normal()) < 0.999)
        })
        .collect()
}

/// A glossy plane under two small distant lights with what it truly reflects: the oracle
/// of the kernel K against the GGX BRDF itself ([`glossy_plane`]).
#[derive(Clone, Debug)]
pub struct GlossyPlane {
    /// The channels: a white metal floor (F = 1, so the specular layer is the lobe alone),
    /// no irradiance, the lights in its mirror channel, mirror distances +∞.
    pub scene: Scene,
    /// Per pixel, ∫ f_r·L·(n·l) dω: the GGX BRDF (Smith-GGX masking, F = 1) integrated
    /// over each light by a 21×21 midpoint rule over ±3.5σ (the sky is black).
    pub truth: Vec<Vec3>,
    /// The pixels that see each light's mirror image (its specular peak).
    pub peaks: Vec<(usize, usize)>,
}

/// How a specular layer compares with [`GlossyPlane::truth`] (red channel; the scene is
/// grey).
#[derive(Clone, Debug, PartialEq)]
pub struct GlossyPlaneScore {
    /// PSNR over the plane's pixels, the exact reflection's peak as the signal's peak, dB.
    pub psnr: f64,
    /// At each light's peak pixel, the layer over the exact reflection.
    pub peaks: Vec<f32>,
    /// The layer's sum over the plane against the exact reflection's.
    pub energy: f64,
}

impl GlossyPlane {
    /// Score a specular layer (of [`GlossyPlane::scene`]) against the exact reflection.
    pub fn score(&self, specular: &[Vec3]) -> GlossyPlaneScore {
        let c = &self.scene.channels;
        let on_plane: Vec<usize> = (0..c.len()).filter(|&i| c.is_surface(i)).collect();
        let peak = on_plane.iter().map(|&i| self.truth[i].x).fold(1e-12f32, f32::max) as f64;
        let mse = on_plane.iter().map(|&i| ((specular[i].x - self.truth[i].x) as f64).powi(2)).sum::<f64>()
            / on_plane.len().max(1) as f64;
        let truth: f64 = on_plane.iter().map(|&i| self.truth[i].x as f64).sum();
        let energy = on_plane.iter().map(|&i| specular[i].x as f64).sum::<f64>() / truth;
        let peaks = self
            .peaks
            .iter()
            .map(|&(i, j)| {
                let idx = j * c.width + i;
                specular[idx].x / self.truth[idx].x
            })
            .collect();
        GlossyPlaneScore { psnr: 10.0 * (peak * peak / mse).log10(), peaks, energy }
    }
}

/// Angular radius σ of the glossy plane's lights (Gaussian in angle): 0.4°, about one pixel
/// at 192² and 60°, far below any lobe of roughness ≥ 0.1 there.
pub const GLOSSY_PLANE_LIGHT_SIGMA: f32 = 0.4 * std::f32::consts::PI / 180.0;

/// The glossy plane at `width`×`height` (60° vertical field of view), floor `roughness`,
/// camera pitched 30° down: two lights at elevations 20° and 38°, azimuths ∓10°, whose
/// mirror images lie well inside the frame (their lobes at roughness 0.25 too).
pub fn glossy_plane(width: usize, height: usize, roughness: f32) -> GlossyPlane {
    use crate::bsdf::{specular_brdf, Masking};
    let pitch = 30f32.to_radians();
    let camera = Camera::looking_down_z(width, height, 60.0);
    let n = Vec3::new(0.0, pitch.cos(), pitch.sin());
    let forward = (Vec3::NEG_Z - n * n.dot(Vec3::NEG_Z)).normalize();
    let side = forward.cross(n);
    let light = |elevation: f32, azimuth: f32| {
        let (e, a) = (elevation.to_radians(), azimuth.to_radians());
        (forward * e.cos() * a.cos() + side * e.cos() * a.sin() + n * e.sin()).normalize()
    };
    let lights = [light(20.0, -10.0), light(38.0, 10.0)];
    let peak = 50.0;
    let sigma = GLOSSY_PLANE_LIGHT_SIGMA;
    const QUADRATURE: usize = 21;
    const REACH: f32 = 3.5;
    let cell = 2.0 * REACH * sigma / QUADRATURE as f32;
    let radiance = |d: Vec3| -> Vec3 {
        let l: f32 =
            lights.iter().map(|&c| peak * (-0.5 * (d.dot(c).clamp(-1.0, 1.0).acos() / sigma).powi(2)).exp()).sum();
        Vec3::splat(l)
    };
    let mut c = Channels::uniform(width, height, Vec3::ONE, roughness, 0.0);
    let mut mirror = vec![Vec3::ZERO; c.len()];
    let mut truth = vec![Vec3::ZERO; c.len()];
    let alpha = crate::bsdf::alpha_from_roughness(roughness);
    for j in 0..height {
        for i in 0..width {
            let idx = j * width + i;
            let d = camera.ray_dir(i as f32, j as f32);
            let t = -1.0 / n.dot(d);
            if !(t > 0.0 && t < 1e4) {
                c.normal[idx] = Vec3::ZERO;
                continue;
            }
            c.depth[idx] = t;
            c.normal[idx] = n;
            c.metallic[idx] = 1.0;
            c.irradiance[idx] = Vec3::ZERO;
            mirror[idx] = radiance(d - 2.0 * d.dot(n) * n);
            for &l in &lights {
                let (t1, t2) = crate::bsdf::orthonormal_basis(l);
                for a in 0..QUADRATURE {
                    for b in 0..QUADRATURE {
                        let offset = |k: usize| (k as f32 + 0.5) / QUADRATURE as f32 * 2.0 - 1.0;
                        let (u, v) = (offset(a) * REACH * sigma, offset(b) * REACH * sigma);
                        // Directions on the tangent plane: dω = du·dv·cos³ of the offset.
                        let w = l + t1 * u + t2 * v;
                        let solid_angle = cell * cell / w.length_squared().powf(1.5);
                        let w = w.normalize();
                        let f = specular_brdf(n, -d, w, Vec3::ONE, alpha, Masking::SmithGgx) * n.dot(w).max(0.0);
                        truth[idx] += f * radiance(w).x * solid_angle;
                    }
                }
            }
        }
    }
    c.mirror = Some(mirror);
    c.mirror_distance = Some(vec![f32::INFINITY; c.len()]);
    // The view ray that sees a light's mirror image is the light's direction mirrored in
    // the plane.
    let peaks = lights
        .iter()
        .filter_map(|&l| camera.project(l - 2.0 * l.dot(n) * n))
        .map(|(x, y)| (x as usize, y as usize))
        .collect();
    GlossyPlane { scene: Scene::new(camera, c).0, truth, peaks }
}
