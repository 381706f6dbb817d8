//! The extremes matrix and the white furnace, shared by the tests and the benchmark
//! harness's stability report.

use crate::bsdf::DiffuseModel;
use crate::camera::Camera;
use crate::reference::composite_scene;
use crate::scene::{Channels, Scene};
use crate::settings::Settings;
use glam::Vec3;

/// Roughness values of the matrix: 0, just above 0, the α clamp, and the usual range.
pub const ROUGHNESS: [f32; 6] = [0.0, 1e-7, 1e-4, 0.01, 0.5, 1.0];
/// n·v values: grazing to normal.
pub const N_DOT_V: [f32; 5] = [0.0, 1e-7, 1e-3, 0.5, 1.0];
/// Metallic and transparency values.
pub const FACTORS: [f32; 3] = [0.0, 0.5, 1.0];
/// Radiance values: black, denormal-ish, unit, f16's largest finite, HDR.
pub const RADIANCE: [f32; 5] = [0.0, 1e-30, 1.0, 65504.0, 1e30];

/// One case of the matrix.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Case {
    /// Roughness.
    pub roughness: f32,
    /// n·v of the centre pixel.
    pub n_dot_v: f32,
    /// Metallic.
    pub metallic: f32,
    /// Transparency.
    pub transparency: f32,
    /// Every radiance input (E, A_mr, A_bg).
    pub radiance: f32,
}

/// All 6 × 5 × 3 × 3 × 5 = 1350 cases.
pub fn cases() -> Vec<Case> {
    let mut v = Vec::new();
    for &roughness in &ROUGHNESS {
        for &n_dot_v in &N_DOT_V {
            for &metallic in &FACTORS {
                for &transparency in &FACTORS {
                    for &radiance in &RADIANCE {
                        v.push(Case { roughness, n_dot_v, metallic, transparency, radiance });
                    }
                }
            }
        }
    }
    v
}

/// A `w`×`h` frame of one case's material, normal tilted so that n·v = `case.n_dot_v`
/// for the view ray of the image centre, albedo 0.8.
pub fn case_scene(case: Case, w: usize, h: usize) -> Scene {
    let mut c = Channels::uniform(w, h, Vec3::splat(0.8), case.roughness, 2.0);
    let s = (1.0 - case.n_dot_v * case.n_dot_v).max(0.0).sqrt();
    c.normal = vec![Vec3::new(s, 0.0, case.n_dot_v); w * h];
    c.metallic = vec![case.metallic; w * h];
    c.transparency = vec![case.transparency; w * h];
    c.irradiance = vec![Vec3::splat(case.radiance); w * h];
    c.mirror = Some(vec![Vec3::splat(case.radiance); w * h]);
    c.background = Some(vec![Vec3::splat(case.radiance); w * h]);
    c.mirror_distance = Some(vec![1.0; w * h]);
    Scene::new(Camera::looking_down_z(w, h, 40.0), c).0
}

/// What the matrix found.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct StabilityReport {
    /// Cases × settings run.
    pub cases: usize,
    /// Output pixels that were NaN or ±Inf.
    pub non_finite: usize,
    /// Output pixels with a negative channel.
    pub negative: usize,
    /// Cases whose output exceeded 1.5 × the sum of its three radiance terms (a bound
    /// that only a formula error can break: every weight is ≤ 1).
    pub over_bound: usize,
    /// White furnace maximum of the energy-conserving Lambert model (≤ 1 + 1e-4).
    pub furnace_conserving: f32,
    /// White furnace maximum of the default settings (Burley retro-reflection and an
    /// unweighted coat exceed 1 by design; bounded by the tables).
    pub furnace_default: f32,
}

/// Run every case on a 3×3 frame under each of `settings`.
pub fn run_matrix(settings: &[Settings]) -> StabilityReport {
    let mut r = StabilityReport::default();
    for case in cases() {
        let scene = case_scene(case, 3, 3);
        for s in settings {
            r.cases += 1;
            let Ok(out) = composite_scene(&scene, s) else {
                r.non_finite += 9;
                continue;
            };
            r.non_finite += out.layers.image.iter().filter(|p| !p.is_finite()).count();
            r.negative += out.layers.image.iter().filter(|p| p.min_element() < 0.0).count();
            let bound = 3.0 * case.radiance.max(1e-30) * 1.5;
            if out.layers.image.iter().any(|p| p.max_element() > bound) {
                r.over_bound += 1;
            }
        }
    }
    // A furnace that cannot composite reports +∞: it fails every bound.
    r.furnace_conserving =
        furnace(&Settings { diffuse: DiffuseModel::Lambert, diffuse_energy_conservation: true, ..Settings::default() })
            .unwrap_or(f32::INFINITY);
    r.furnace_default = furnace(&Settings::default()).unwrap_or(f32::INFINITY);
    r
}

/// White furnace: E = A_mr = A_bg = 1, albedo 1; the largest composited value over a
/// 21×21 grid of (roughness, n·v) and M, T ∈ {0, ½, 1}. A composite error is returned; a
/// non-finite pixel makes the result +∞ (so it fails any bound instead of vanishing in
/// `max`).
pub fn furnace(settings: &Settings) -> crate::Result<f32> {
    let mut worst: f32 = 0.0;
    for ri in 0..=20 {
        for ni in 0..=20 {
            for &metallic in &FACTORS {
                for &transparency in &FACTORS {
                    let case = Case {
                        roughness: ri as f32 / 20.0,
                        n_dot_v: ni as f32 / 20.0,
                        metallic,
                        transparency,
                        radiance: 1.0,
                    };
                    let mut scene = case_scene(case, 1, 1);
                    scene.channels.albedo = vec![Vec3::ONE];
                    let out = composite_scene(&scene, settings)?;
                    let v = out.layers.image[0];
                    worst = if v.is_finite() { worst.max(v.max_element()) } else { f32::INFINITY };
                }
            }
        }
    }
    Ok(worst)
}

/// Unit normal with n·v = `n_dot_v` for the view ray of pixel (`i`, `j`), tilted toward +X
/// of the view's tangent frame.
fn normal_at(camera: &Camera, i: usize, j: usize, n_dot_v: f32) -> Vec3 {
    let v = -camera.ray_dir(i as f32, j as f32);
    let t = v.cross(Vec3::Y).normalize_or(Vec3::X);
    let s = (1.0 - n_dot_v * n_dot_v).max(0.0).sqrt();
    (v * n_dot_v + t * s).normalize_or(v)
}

/// One frame holding every material case of the matrix (6 roughness × 5 n·v × 3 metallic
/// × 3 transparency = 270) as 3×3 blocks, each pixel's n·v exact for its own view ray, with
/// every radiance input at `radiance`: E, A_mr, A_bg, emission (¼ of it) and a probe; the
/// blocks of every other case cover ¾ of their pixels (a coverage channel). For comparing
/// the GPU with the CPU at one radiance scale.
pub fn matrix_frame(radiance: f32) -> Scene {
    let mut materials = Vec::new();
    for &roughness in &ROUGHNESS {
        for &n_dot_v in &N_DOT_V {
            for &metallic in &FACTORS {
                for &transparency in &FACTORS {
                    materials.push((roughness, n_dot_v, metallic, transparency));
                }
            }
        }
    }
    let cols = 30;
    let (w, h) = (cols * 3, materials.len().div_ceil(cols) * 3);
    let camera = Camera::looking_down_z(w, h, 40.0);
    let l = Vec3::splat(radiance);
    let mut c = Channels::uniform(w, h, Vec3::splat(0.8), 0.5, 2.0);
    c.irradiance = vec![l; w * h];
    c.mirror = Some(vec![l; w * h]);
    c.background = Some(vec![l; w * h]);
    c.emission = Some(vec![l * 0.25; w * h]);
    c.mirror_distance = Some(vec![1.0; w * h]);
    let mut coverage = vec![1.0; w * h];
    for (k, &(r, nv, m, t)) in materials.iter().enumerate() {
        let (bx, by) = ((k % cols) * 3, (k / cols) * 3);
        for j in by..(by + 3).min(h) {
            for i in bx..bx + 3 {
                let idx = j * w + i;
                c.roughness[idx] = r;
                c.normal[idx] = normal_at(&camera, i, j, nv);
                c.metallic[idx] = m;
                c.transparency[idx] = t;
                coverage[idx] = if k % 2 == 1 { 0.75 } else { 1.0 };
            }
        }
    }
    c.coverage = Some(coverage);
    let probe = crate::probe::Probe::new(8, 4, vec![l; 32], None, Vec3::ZERO, glam::Mat3::IDENTITY).0;
    Scene::new(camera, c).0.with_probe(probe)
}

/// The white furnace as one frame: every case of [`furnace`] (21 roughness × 21 n·v × 3
/// metallic × 3 transparency) as one pixel, n·v exact for the pixel's own view ray, E =
/// A_mr = A_bg = 1 and albedo 1 everywhere (the blurs of a constant image are constant, so
/// neighbours do not mix cases). Its largest composited value is the furnace's.
pub fn furnace_frame() -> Scene {
    let (w, h) = (63, 63);
    let camera = Camera::looking_down_z(w, h, 40.0);
    let mut c = Channels::uniform(w, h, Vec3::ONE, 0.5, 2.0);
    c.mirror = Some(vec![Vec3::ONE; w * h]);
    c.background = Some(vec![Vec3::ONE; w * h]);
    c.mirror_distance = Some(vec![1.0; w * h]);
    for j in 0..h {
        for i in 0..w {
            let idx = j * w + i;
            let (ri, ni) = (i % 21, j % 21);
            c.roughness[idx] = ri as f32 / 20.0;
            c.normal[idx] = normal_at(&camera, i, j, ni as f32 / 20.0);
            c.metallic[idx] = FACTORS[i / 21];
            c.transparency[idx] = FACTORS[j / 21];
        }
    }
    Scene::new(camera, c).0
}
