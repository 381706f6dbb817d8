//! CPU twin of `shaders/composite.wgsl`: `composite`, `estimate_radiance` and the fill of
//! uncovered lobe parts the composite applies.

use super::*;

/// The least Burley albedo a shaded irradiance is divided by in the coverage fill (the
/// Burley albedo lies within about 0.5–1.6 over every n·v and roughness; the floor keeps a
/// table of zeros from dividing by zero).
pub const BURLEY_MIN: f32 = 1e-3;

/// Weight of E in the fill of [`CoverageFill::LobeIrradiance`]: sin²(2·atan α).
#[inline]
pub fn lobe_irradiance_weight(alpha: f32) -> f32 {
    (2.0 * alpha.atan()).sin().powi(2)
}

/// Weight of E in the estimate of a lobe part without data, per [`CoverageFill`]: 0
/// (renormalize), 1 (irradiance) or [`lobe_irradiance_weight`].
#[inline]
pub fn uncovered_irradiance_weight(settings: &Settings, roughness: f32) -> f32 {
    match settings.coverage_fill {
        CoverageFill::Renormalize => 0.0,
        CoverageFill::Irradiance => 1.0,
        _ => lobe_irradiance_weight(crate::bsdf::alpha_from_roughness(roughness)),
    }
}

/// Resolve coverage: the part of the lobe that found no data on the pixel's surface
/// (alpha < 1) is filled per [`CoverageFill`].
///
/// With a prefiltered probe (`probe_fill`, see [`Traced::probe_fill`]) the uncovered part
/// is the probe's GGX-prefiltered radiance along the pixel's parallax-corrected mirror
/// direction: mirror = rgb + (P_α − rgb)·(1 − a), unless the fill is
/// [`CoverageFill::Renormalize`]. Otherwise mirror = rgb·a + (1 − a)·(X + (E − X)·w), with
/// X the visible part's estimate: rgb itself, or with [`CoverageFill::LobeIrradianceRobust`]
/// and the core's square-root means (`root_mean`) rgb·min(1, R²/Y(rgb)). Where E holds
/// the material's own diffuse response (`irradiance_shaded`: Cycles' DiffDir + DiffInd,
/// Burley's view-dependent retro-reflection included) the fill takes E / B_d, B_d the
/// tables' Burley albedo at the pixel's (n·v, roughness): the irradiance under uniform
/// light, which is what the lobe's missing part is estimated from.
pub fn fill_uncovered(
    scene: &Scene,
    lut: &SplitSumLut,
    blurred: &[Vec4],
    settings: &Settings,
    irradiance_shaded: bool,
    probe_fill: Option<&[Vec3]>,
    root_mean: Option<&[f32]>,
) -> Vec<Vec3> {
    let c = &scene.channels;
    let renormalize = settings.coverage_fill == CoverageFill::Renormalize;
    // The plan keeps the robust fill only where no probe fills (`Plan::coverage_fill`).
    let robust = root_mean.filter(|_| settings.coverage_fill == CoverageFill::LobeIrradianceRobust);
    blurred
        .iter()
        .enumerate()
        .map(|(idx, v)| {
            let a = v.w.clamp(0.0, 1.0);
            let rgb = v.truncate();
            let (target, weight) = match probe_fill {
                Some(f) if !renormalize => (f[idx], 1.0),
                _ => {
                    let mut e = c.irradiance[idx];
                    if irradiance_shaded && c.is_surface(idx) {
                        e /= view_entry(scene, lut, idx).1.burley.max(BURLEY_MIN);
                    }
                    (e, uncovered_irradiance_weight(settings, c.roughness[idx]))
                }
            };
            match robust {
                Some(r) => {
                    let x = rgb * robust_scale(rgb, r[idx]);
                    rgb * a + (x + (target - x) * weight) * (1.0 - a)
                }
                None => rgb + (target - rgb) * ((1.0 - a) * weight),
            }
        })
        .collect()
}

/// Surface pixel `idx`'s n·v (clamped) and the tables' entry at its (n·v, roughness).
#[inline]
fn view_entry(scene: &Scene, lut: &SplitSumLut, idx: usize) -> (f32, LutEntry) {
    let c = &scene.channels;
    let v = -scene.camera.ray_dir((idx % c.width) as f32, (idx / c.width) as f32);
    let n_dot_v = clamp_cos(c.normal[idx].dot(v));
    (n_dot_v, lut.sample(n_dot_v, c.roughness[idx]))
}

/// The robust fill's scale of the visible mean `rgb` with square-root mean `root`:
/// min(1, root²/Y(rgb)), 1 where rgb is black.
#[inline]
pub fn robust_scale(rgb: Vec3, root: f32) -> f32 {
    let y = crate::metrics::luminance(rgb);
    if y > 0.0 {
        (root * root / y).min(1.0)
    } else {
        1.0
    }
}

/// The composited image and its layers.
#[derive(Clone, Debug)]
pub struct Layers {
    /// Final image: diffuse + specular + transmission + emission (+ what sky pixels show).
    pub image: Vec<Vec3>,
    /// (1−T)(1−M)·A·E·B_d.
    pub diffuse: Vec<Vec3>,
    /// (A_lut·F0 + B_lut)·Conv(K, A_mr).
    pub specular: Vec<Vec3>,
    /// T·W_t·Conv(K_t, A_bg)·A.
    pub transmission: Vec<Vec3>,
}

/// The `composite` pass: I = cov·(diffuse + specular + transmission + emission) +
/// (1 − cov)·S, with the layers scaled by the coverage cov (1 without a coverage channel)
/// and S what pixels without a surface show: the background (else the environment).
pub fn composite(
    scene: &Scene,
    lut: &SplitSumLut,
    settings: &Settings,
    mirror: &[Vec3],
    background: &[Vec3],
) -> Layers {
    let c = &scene.channels;
    let n = c.len();
    let px: Vec<[Vec3; 4]> = (0..n)
        .into_par_iter()
        .map(|idx| {
            if !c.is_surface(idx) {
                let sky = c.background.as_ref().map_or(settings.environment, |b| b[idx]);
                return [sky, Vec3::ZERO, Vec3::ZERO, Vec3::ZERO];
            }
            let (n_dot_v, e) = view_entry(scene, lut, idx);
            let t = c.transparency[idx];
            let m = if t > 0.0 { 0.0 } else { c.metallic[idx] };
            let a = c.albedo[idx];
            let diffuse = diffuse_term(scene, settings, idx, &e);
            let specular = e.specular_weight(a, m, settings.fresnel) * mirror[idx];
            let transmission = transmission_term(scene, lut, settings, idx, n_dot_v, &e, background[idx]);
            let cov = c.coverage.as_ref().map_or(1.0, |v| v[idx]);
            let sky = c.background.as_ref().map_or(settings.environment, |b| b[idx]);
            let surface = diffuse + specular + transmission + scene.emission(idx);
            [surface * cov + sky * (1.0 - cov), diffuse * cov, specular * cov, transmission * cov]
        })
        .collect();
    let pick = |k: usize| px.iter().map(|p| p[k]).collect::<Vec<_>>();
    Layers { image: pick(0), diffuse: pick(1), specular: pick(2), transmission: pick(3) }
}

/// T·W_t·A·background for pixel `idx`, W_t capped by 1 − E_s: what is not reflected
/// passes, at most (the transmission lobe may be narrower than the reflection lobe).
#[inline]
/// `e` is the table entry at the pixel's (n·v, roughness).
pub(crate) fn transmission_term(
    scene: &Scene,
    lut: &SplitSumLut,
    settings: &Settings,
    idx: usize,
    n_dot_v: f32,
    e: &LutEntry,
    background: Vec3,
) -> Vec3 {
    let c = &scene.channels;
    let t = c.transparency[idx];
    if t <= 0.0 {
        return Vec3::ZERO;
    }
    let r = c.roughness[idx];
    let reflected = e.dielectric_reflectance(settings.fresnel);
    let wt = lut
        .transmittance(n_dot_v, settings.transmission_lobe.lobe_roughness(r), settings.thin_slab)
        .min((1.0 - reflected).max(0.0));
    background * c.albedo[idx] * (t * wt)
}

/// (1−T)(1−M)·A·E·B_d for pixel `idx`; `e` is the table entry at its (n·v, roughness).
#[inline]
pub(crate) fn diffuse_term(scene: &Scene, settings: &Settings, idx: usize, e: &LutEntry) -> Vec3 {
    let c = &scene.channels;
    let t = c.transparency[idx];
    let m = if t > 0.0 { 0.0 } else { c.metallic[idx] };
    let mut factor = match settings.diffuse {
        DiffuseModel::Burley => e.burley,
        _ => 1.0,
    };
    if settings.diffuse_energy_conservation {
        factor *= (1.0 - e.dielectric_reflectance(settings.fresnel)).max(0.0);
    }
    c.albedo[idx] * c.irradiance[idx] * ((1.0 - t) * (1.0 - m) * factor)
}

/// The `estimate_radiance` pass: SSRT's first-bounce radiance when the folder has none —
/// the composite without its specular term, with the background unblurred:
/// cov·((1−T)(1−M)·A·E·B_d + T·W_t·A_bg·A + emission) + (1 − cov)·A_bg, and the
/// background (else the environment) where nothing was hit. Transparent pixels must carry what shows through them, or a mirror
/// ray that meets a glass pane would return black.
pub fn estimate_radiance(scene: &Scene, lut: &SplitSumLut, settings: &Settings) -> Vec<Vec3> {
    let c = &scene.channels;
    (0..c.len())
        .into_par_iter()
        .map(|idx| {
            let background = c.background.as_ref().map_or(settings.environment, |b| b[idx]);
            if !c.is_surface(idx) {
                return background;
            }
            let (n_dot_v, e) = view_entry(scene, lut, idx);
            let surface = diffuse_term(scene, settings, idx, &e)
                + transmission_term(scene, lut, settings, idx, n_dot_v, &e, background)
                + scene.emission(idx);
            let cov = c.coverage.as_ref().map_or(1.0, |v| v[idx]);
            surface * cov + background * (1.0 - cov)
        })
        .collect()
}
