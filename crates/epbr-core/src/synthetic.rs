//! A procedural scene at any resolution (tests and benchmarks): a floor with roughness
//! bands, a metallic sphere, a rough glass pane and a back wall, ray-traced analytically,
//! with procedural mirror, background and irradiance channels.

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
            let b = d.dot(sphere_c);
            let disc = b * b - (sphere_c.length_squared() - sphere_r * sphere_r);
            if disc > 0.0 {
                let t = b - disc.sqrt();
                if t > 0.0 && t < best.0 {
                    best = (t, (d * t - sphere_c) / sphere_r, 2);
                }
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
            let b = r.dot(sphere_c - p);
            let disc = b * b - ((sphere_c - p).length_squared() - sphere_r * sphere_r);
            let (mr, md) = if id != 2 && disc > 0.0 && b - disc.sqrt() > 0.0 {
                (Vec3::new(0.9, 0.6, 0.3) * 0.8, b - disc.sqrt())
            } else {
                (environment(p, r), f32::INFINITY)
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
