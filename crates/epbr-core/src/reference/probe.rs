//! CPU twin of `shaders/probe.wgsl` (`probe_import_cube`, `probe_downsample`,
//! `prefilter_probe`, `irradiance_probe`) and of the lookups in `shaders/shared/probe.wgsl`
//! that `trace_mirror` uses for rays that leave the screen. The probe itself, its layout
//! and its frame are [`crate::probe`].

use crate::bsdf::{alpha_from_roughness, ggx_d, hammersley, orthonormal_basis};
use crate::probe::*;
use crate::pyramid::probe_levels;
use crate::sanitize::{sanitize_radiance, RADIANCE_MAX};
use glam::Vec3;
use rayon::prelude::*;
use std::f32::consts::PI;

/// The distance-impostor march of a ray from local point `p` along unit local direction
/// `r`: the first t where |p + t·r| reaches the probe's distance in the direction of
/// p + t·r. Steps are uniform in s with t = a·s/(1 − s), a = |p| (the direction seen from
/// the probe sweeps nearly uniformly in angle), up to t = a + max_distance, beyond which no
/// crossing is possible. A crossing (from inside the probe's visible space to outside) is
/// bisected `refine` times; it is a hit where |x| ≤ (1 + thickness)·D(x), else the ray went
/// behind a nearer surface and the march goes on until it comes out. A thin surface
/// (negative distance) is hit only through its front: the point before the crossing lies
/// in front of it in its own texels; a ray that went behind its silhouette passed beside it. A ray that ends still
/// hidden returns, with `m.far_side`, the far side of the first silhouette it went behind
/// ([`far_side`]), else that first rejected crossing; rays that end in the open (or a probe without
/// distances) escape: looked up along r, at infinity, or, where the probe sees a surface
/// along r that the ray passed by, along the ray's end point (the open sky it reached).
/// Mirrors `probe_march` in shared/probe.wgsl.
pub fn probe_march(probe: &Probe, m: &MarchParams, p: Vec3, r: Vec3) -> ProbeHit {
    let escape = ProbeHit { dir: r, distance: f32::INFINITY, hidden: false };
    if probe.distance.is_none() || m.max_distance <= 0.0 || m.steps == 0 {
        return escape;
    }
    let a = p.length();
    let scale = a.max(1e-3 * m.max_distance);
    let t_end = a + m.max_distance;
    let s_end = t_end / (scale + t_end);
    let start = p / a.max(1e-30);
    let t_of = |s: f32| scale * s / (1.0 - s);
    let inside = |s: f32| {
        let x = p + r * t_of(s);
        x.length() < probe.distance_along(x)
    };
    let mut s_prev = 0.0f32;
    // The ray starts on a surface the probe sees: inside its visible space.
    let mut was_inside = true;
    // The first crossing rejected by the thickness rule: what the ray returns if it never
    // comes out from behind (its true surface is hidden from the probe; the nearer surface
    // in front of it is the closest known radiance, and a consistent one).
    let mut hidden: Option<ProbeHit> = None;
    let step = s_end / m.steps as f32;
    for k in 1..=m.steps {
        let s = s_end * k as f32 / m.steps as f32;
        let x = p + r * t_of(s);
        if a > 0.0 && x.normalize_or(r).dot(start) > m.start_cos {
            s_prev = s;
            continue;
        }
        let now_inside = inside(s);
        if was_inside && !now_inside {
            let (mut lo, mut hi) = (s_prev, s);
            for _ in 0..m.refine {
                let mid = 0.5 * (lo + hi);
                if inside(mid) {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let t = t_of(hi);
            let hit = p + r * t;
            let found = ProbeHit { dir: hit.normalize_or(r), distance: t, hidden: false };
            let d_hit = probe.signed_distance_along(hit);
            if d_hit < 0.0 {
                // A thin surface (an emitter plane) has no depth: only a ray that passes
                // through it from the front hits it; one that went behind its silhouette
                // passed beside it.
                let before = p + r * t_of(lo);
                let d_before = probe.signed_distance_along(before);
                if d_before < 0.0 && before.length() < -d_before {
                    return found;
                }
            } else if hit.length() <= (1.0 + m.thickness) * d_hit {
                return found;
            } else if hidden.is_none() {
                hidden = Some(if m.far_side {
                    let dir = |s: f32| (p + r * t_of(s)).normalize_or(r);
                    ProbeHit { dir: far_side(m, dir, found.dir, lo, s_prev, step), distance: t, hidden: true }
                } else {
                    ProbeHit { hidden: true, ..found }
                });
            }
        }
        was_inside = now_inside;
        s_prev = s;
    }
    if was_inside {
        // In the open at the end: the sky at infinity along r, unless the probe sees a
        // surface along r that the ray passed by (an area light, an object beside its
        // path): then the sky where the ray ends, which is open (|x_end| ≥ max distance).
        if probe.distance_along(r).is_finite() {
            return ProbeHit { dir: (p + r * t_end).normalize_or(r), distance: f32::INFINITY, hidden: false };
        }
        escape
    } else {
        hidden.unwrap_or(escape)
    }
}

/// The far side of a silhouette a ray went behind between march parameters `s_prev` (the
/// last step, in the open) and `lo` (the refined crossing's open side), seen along `edge`:
/// the direction `dir(s)` from `lo` back in half steps until it is two texels off the
/// silhouette (its texels blend both surfaces), at most back to `s_prev`. Mirrors
/// `probe_far_side` in shared/probe.wgsl.
pub fn far_side(m: &MarchParams, dir: impl Fn(f32) -> Vec3, edge: Vec3, lo: f32, s_prev: f32, step: f32) -> Vec3 {
    // cos(2θ) from cos θ, θ one texel's diagonal.
    let two_texels = 2.0 * m.start_cos * m.start_cos - 1.0;
    let mut s = lo;
    for _ in 0..FAR_SIDE_HALF_STEPS {
        if s <= s_prev || dir(s).dot(edge) <= two_texels {
            break;
        }
        s = (s - 0.5 * step).max(s_prev);
    }
    dir(s)
}

/// The `probe_import_cube` pass: a cube probe (six `size`×`size` faces, values per face
/// row-major) resampled to a 4·size × 2·size equirect, nearest texel, sanitized as
/// [`Probe::new`] does.
pub fn probe_import_cube(faces: &[Vec<Vec3>; 6], size: usize) -> ProbeImage {
    let (w, h) = (4 * size, 2 * size);
    let texels = (0..w * h)
        .map(|idx| {
            let (i, j) = (idx % w, idx / w);
            let d = equirect_dir((i as f32 + 0.5) / w as f32, (j as f32 + 0.5) / h as f32);
            let (face, u, v) = cube_face_uv(d);
            let x = ((u * size as f32).floor() as usize).min(size - 1);
            let y = ((v * size as f32).floor() as usize).min(size - 1);
            let t = faces[face][y * size + x];
            Vec3::new(sanitize_radiance(t.x), sanitize_radiance(t.y), sanitize_radiance(t.z))
        })
        .collect();
    ProbeImage { width: w, height: h, texels }
}

/// Trilinear lookup in the box mip chain at fractional level `lod`.
fn sample_mips(mips: &[ProbeImage], dir: Vec3, lod: f32) -> Vec3 {
    let top = mips.len() - 1;
    let f = lod.clamp(0.0, top as f32);
    let k0 = (f.floor() as usize).min(top);
    let k1 = (k0 + 1).min(top);
    let t = f - k0 as f32;
    mips[k0].sample(dir) * (1.0 - t) + mips[k1].sample(dir) * t
}

/// The `probe_downsample` pass: mip k+1 texel (i, j) is the mean of the (up to four)
/// texels (2i..2i+1, 2j..2j+1) of mip k that exist.
pub fn probe_downsample(src: &ProbeImage) -> ProbeImage {
    let (w, h) = ((src.width / 2).max(1), (src.height / 2).max(1));
    let mut texels = vec![Vec3::ZERO; w * h];
    for j in 0..h {
        for i in 0..w {
            let mut sum = Vec3::ZERO;
            let mut n = 0.0;
            for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (x, y) = (2 * i + di, 2 * j + dj);
                if x < src.width && y < src.height {
                    sum += src.texels[y * src.width + x];
                    n += 1.0;
                }
            }
            texels[j * w + i] = sum / n;
        }
    }
    ProbeImage { width: w, height: h, texels }
}

/// Filtered importance sampling's mip for a sample of solid-angle pdf `pdf`:
/// ½·log₂(Ω_s/Ω_texel) + 1 with Ω_s = 1/(N·pdf), Ω_texel = 4π/(W·H), at least 0.
fn lod_for(mips: &[ProbeImage], samples: u32) -> impl Fn(f32) -> f32 {
    let omega_texel = 4.0 * PI / (mips[0].width * mips[0].height) as f32;
    let n = samples.max(1) as f32;
    move |pdf: f32| (0.5 * (1.0 / (n * pdf.max(1e-30)) / omega_texel).log2() + 1.0).max(0.0)
}

/// An equirect image whose texel is `f(n, t, b)` for its centre direction n and a tangent
/// frame (t, b) around it.
fn per_texel(width: usize, height: usize, f: impl Fn(Vec3, Vec3, Vec3) -> Vec3 + Sync) -> ProbeImage {
    let texels = (0..width * height)
        .into_par_iter()
        .map(|idx| {
            let (i, j) = (idx % width, idx / width);
            let n = equirect_dir((i as f32 + 0.5) / width as f32, (j as f32 + 0.5) / height as f32);
            let (t, b) = orthonormal_basis(n);
            f(n, t, b)
        })
        .collect();
    ProbeImage { width, height, texels }
}

/// Build the box mips and the prefiltered levels of a probe (`levels` levels, `samples`
/// GGX samples a texel).
pub fn build_pyramid(probe: &Probe, levels: u32, samples: u32) -> ProbePyramid {
    let n = probe_levels(probe.radiance.width, probe.radiance.height, levels);
    let mut mips = vec![probe.radiance.clone()];
    while mips.len() < usize::BITS as usize {
        let last = &mips[mips.len() - 1];
        if last.width == 1 && last.height == 1 {
            break;
        }
        mips.push(probe_downsample(last));
    }
    let mut prefiltered = vec![probe.radiance.clone()];
    for k in 1..n {
        let r = k as f32 / (n - 1) as f32;
        let (w, h) = (mips[k].width, mips[k].height);
        prefiltered.push(prefilter_probe(&mips, r, samples, w, h));
    }
    let small = &mips[IRRADIANCE_MIP.min(mips.len() - 1)];
    let irradiance = irradiance_probe(&mips, samples, small.width, small.height);
    ProbePyramid { mips, prefiltered, irradiance }
}

/// The `prefilter_probe` pass for one level of roughness `roughness`, at `width`×`height`:
/// each texel's direction r is taken as normal and view (n = v = r, the split-sum's
/// assumption), `samples` GGX half-vectors h (Hammersley) give l = reflect(−r, h), and
/// the texel is Σ L(l)·(n·l) / Σ (n·l) (Karis 2013). Each sample reads the box mips at
/// lod = ½·log₂(Ω_s/Ω_texel) + 1, Ω_s = 4/(N·D(h)) its solid angle (pdf = D/4 when
/// n = v), Ω_texel = 4π/(W·H) (Křivánek & Colbert 2008), so few samples do not alias.
pub fn prefilter_probe(mips: &[ProbeImage], roughness: f32, samples: u32, width: usize, height: usize) -> ProbeImage {
    let alpha = alpha_from_roughness(roughness);
    let lod_of = lod_for(mips, samples);
    per_texel(width, height, |n, t, b| {
        let n_samples = samples.max(1);
        let mut sum = Vec3::ZERO;
        let mut weight = 0.0;
        for k in 0..n_samples {
            let [u1, u2] = hammersley(k, n_samples);
            // GGX-distributed half vector: cos²θ = (1 − u)/(1 + (α² − 1)u).
            let cos2 = (1.0 - u1) / (1.0 + (alpha * alpha - 1.0) * u1);
            let cos_h = cos2.max(0.0).sqrt();
            let sin_h = (1.0 - cos2).max(0.0).sqrt();
            let phi = 2.0 * PI * u2;
            let h = t * (sin_h * phi.cos()) + b * (sin_h * phi.sin()) + n * cos_h;
            let l = 2.0 * n.dot(h) * h - n;
            let n_dot_l = n.dot(l);
            if n_dot_l <= 0.0 {
                continue;
            }
            // pdf = D/4 when n = v.
            sum += sample_mips(mips, l, lod_of(ggx_d(cos_h, alpha) / 4.0)) * n_dot_l;
            weight += n_dot_l;
        }
        if weight > 0.0 {
            sum / weight
        } else {
            mips[0].sample(n)
        }
    })
}

/// The lobe fill normalized by the pixel's own irradiance: P_α(dir) · E / P_E(n) per
/// channel (the probe's lobe, relit by the ratio of the irradiance the pixel really gets
/// to what the probe predicts there; Lagarde & de Rousiers 2014, "Moving Frostbite to PBR",
/// §4.9.2). At α = 1 it tends to E itself; where the probe predicts no light it is E;
/// it saturates at 1e30 (the sanitizer's largest radiance).
pub fn normalized_fill(prefiltered: Vec3, irradiance: Vec3, probe_irradiance: Vec3) -> Vec3 {
    // Every product stays finite for inputs in [0, 1e30]: the ratio is formed only below
    // 1e30, and p·ratio is compared with 1e30 as p·(ratio·1e-30) ≥ 1.
    let channel = |p: f32, e: f32, q: f32| {
        // Inputs are sanitized (finite, ≥ 0), so ≤ is the complement of >.
        if q <= e * 1e-30 {
            return e;
        }
        let ratio = e / q;
        if p * (ratio * 1e-30) >= 1.0 {
            RADIANCE_MAX
        } else {
            p * ratio
        }
    };
    Vec3::new(
        channel(prefiltered.x, irradiance.x, probe_irradiance.x),
        channel(prefiltered.y, irradiance.y, probe_irradiance.y),
        channel(prefiltered.z, irradiance.z, probe_irradiance.z),
    )
}

/// The `irradiance_probe` pass: each texel's direction n, `samples` cosine-distributed
/// directions l (Hammersley), the texel = (1/N)·Σ L(l) = E/π as the probe sees it. Samples
/// read the box mips at lod = ½·log₂(Ω_s/Ω_texel) + 1 with Ω_s = π/(N·cos θ).
pub fn irradiance_probe(mips: &[ProbeImage], samples: u32, width: usize, height: usize) -> ProbeImage {
    let lod_of = lod_for(mips, samples);
    per_texel(width, height, |n, t, b| {
        let n_samples = samples.max(1);
        let mut sum = Vec3::ZERO;
        for k in 0..n_samples {
            let l_local = crate::bsdf::sample_cosine_hemisphere(hammersley(k, n_samples));
            let l = t * l_local.x + b * l_local.y + n * l_local.z;
            // pdf = cos θ / π.
            sum += sample_mips(mips, l, lod_of(l_local.z.max(1e-6) / PI));
        }
        sum / n_samples as f32
    })
}
