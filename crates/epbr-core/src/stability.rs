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
