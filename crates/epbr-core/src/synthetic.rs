//! A procedural scene at any resolution (tests and benchmarks): a floor with roughness
//! bands, a metallic sphere, a rough glass pane and a back wall, ray-traced analytically,
//! with procedural mirror, background and irradiance channels; and a chrome sphere before
//! a plane mirror that faces the camera, traced exactly ([`facing_mirror`]).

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
