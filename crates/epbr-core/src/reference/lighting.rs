//! CPU twin of `shaders/lighting.wgsl`, one function per entry point in the shader's
//! order: `light_direct` (punctual lights through their shadow maps, the environment's SH
//! irradiance), `trace_bounce` (screen-space bounce rays and their occlusion),
//! `filter_bounce` (the 5×5 same-surface filter; the sum into E is
//! [`crate::lighting::light_view`]'s), `shade_behind` (radiance behind transmissive
//! surfaces) and `environment_background` (the environment along the view rays). The GPU
//! stores the lighting intermediates in f16 (2⁻¹¹ relative, clamped at 65504).

use crate::bsdf::{
    alpha_from_roughness, clamp_cos, f0_from_metallic, mirror_direction, sample_cosine_hemisphere, DIELECTRIC_F0,
};
use crate::camera::Camera;
use crate::lighting::{BounceSettings, Environment, Lit, SceneLights};
use crate::lut::{LutSettings, SplitSumLut};
use crate::raster::Rasterized;
use crate::render::Prefiltered;
use glam::{Mat3, Vec3};
use rayon::prelude::*;

/// One pixel of `view`: (direct E/π through the shadows, the environment's SH irradiance
/// E/π, the lights' GGX reflection as radiance); zeros off the surfaces.
pub fn light_direct(view: &Rasterized, lights: &SceneLights, idx: usize) -> (Vec3, Vec3, Vec3) {
    let c = &view.channels;
    let cam = &view.camera;
    if !c.is_surface(idx) {
        return (Vec3::ZERO, Vec3::ZERO, Vec3::ZERO);
    }
    let rot = Mat3::from_mat4(cam.camera_to_world);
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
}

/// A stable per-pixel rotation of the ray pattern: 16 offsets over a 4×4 tile (a 4×4
/// Bayer order), so that the 5×5 filter sees every offset.
pub(crate) fn tile_offset(i: usize, j: usize) -> f32 {
    const BAYER: [u8; 16] = [0, 8, 2, 10, 12, 4, 14, 6, 3, 11, 1, 9, 15, 7, 13, 5];
    (BAYER[(j % 4) * 4 + i % 4] as f32 + 0.5) / 16.0
}

/// One pixel's bounce rays: (fraction that escape, mean radiance they gather).
pub fn trace_bounce(view: &Rasterized, exitant: &[Vec3], idx: usize, s: &BounceSettings) -> (f32, Vec3) {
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
pub fn filter_bounce(view: &Rasterized, raw: &[(f32, Vec3)]) -> (Vec<f32>, Vec<Vec3>) {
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

/// The radiance of the view behind transmissive surfaces: diffuse under E, emission, the
/// lights' reflection and the environment's reflection through the split-sum (the
/// environment prefiltered for GGX at the pixel's roughness); the environment where
/// nothing is hit.
pub fn shade_behind(view: &Rasterized, lit: &Lit, environment: &Prefiltered) -> Vec<Vec3> {
    let c = &view.channels;
    let cam = &view.camera;
    let rot = Mat3::from_mat4(cam.camera_to_world);
    let lut = SplitSumLut::cached(LutSettings::default());
    (0..c.len())
        .into_par_iter()
        .map(|idx| {
            if !c.is_surface(idx) {
                return environment_background(cam, environment.environment, idx);
            }
            let ray = cam.ray_dir((idx % c.width) as f32, (idx / c.width) as f32);
            let n = c.normal[idx];
            let v = -ray;
            let (r, m, a) = (c.roughness[idx], c.metallic[idx], c.albedo[idx]);
            let e = lut.sample(clamp_cos(n.dot(v)), r);
            let f0 = f0_from_metallic(a, m);
            let env = environment.sample(rot * mirror_direction(n, v), r);
            a * (1.0 - m) * lit.irradiance[idx]
                + c.emission.as_ref().map_or(Vec3::ZERO, |x| x[idx])
                + lit.specular[idx]
                + (f0 * e.a + Vec3::splat(e.b)) * env
        })
        .collect()
}

/// The environment along pixel `idx`'s view ray.
pub fn environment_background(cam: &Camera, environment: &Environment, idx: usize) -> Vec3 {
    let rot = Mat3::from_mat4(cam.camera_to_world);
    environment.radiance(rot * cam.ray_dir((idx % cam.width) as f32, (idx / cam.width) as f32))
}
