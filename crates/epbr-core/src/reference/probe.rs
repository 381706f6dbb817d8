//! The radiance probe: CPU twin of `shaders/probe.wgsl` (`probe_downsample`,
//! `prefilter_probe`) and of the lookups in `shaders/shared/probe.wgsl` that
//! `trace_mirror` uses for rays that leave the screen.
//!
//! A probe is an equirect radiance image captured at `position` (what an engine's
//! reflection probe holds), optionally with the distance from `position` to the first
//! surface in every direction. Layout, in the probe's own frame (`to_world` columns are its
//! local axes in world space): a local direction l maps to
//! u = 0.5 + atan2(l.x, −l.z)/(2π), v = acos(l.y)/π, texel (i, j) covering
//! [i/W, (i+1)/W) × [j/H, (j+1)/H), row 0 at +y.

use crate::bsdf::{alpha_from_roughness, ggx_d, hammersley, orthonormal_basis};
use crate::camera::Camera;
use crate::scene::{sanitize_distance, sanitize_radiance, RADIANCE_MAX};
use glam::{Mat3, Vec3};
use rayon::prelude::*;
use std::f32::consts::PI;

/// One equirect image (a level of a probe pyramid).
#[derive(Clone, Debug, PartialEq)]
pub struct ProbeImage {
    /// Width in texels (the u axis, 2π).
    pub width: usize,
    /// Height in texels (the v axis, π).
    pub height: usize,
    /// Radiance, row-major from the top (+y) row.
    pub texels: Vec<Vec3>,
}

impl ProbeImage {
    /// Bilinear lookup at continuous texel coordinates (x, y) (centres at +0.5): u wraps
    /// around, v clamps at the poles. Mirrors `probe_bilinear` in shared/probe.wgsl.
    pub fn bilinear(&self, x: f32, y: f32) -> Vec3 {
        let (w, h) = (self.width as i64, self.height as i64);
        let fx = x - 0.5;
        let fy = y - 0.5;
        let x0 = fx.floor();
        let y0 = fy.floor();
        let (tx, ty) = (fx - x0, fy - y0);
        let at = |i: i64, j: i64| {
            let i = i.rem_euclid(w);
            let j = j.clamp(0, h - 1);
            self.texels[(j * w + i) as usize]
        };
        let (i0, j0) = (x0 as i64, y0 as i64);
        let top = at(i0, j0) * (1.0 - tx) + at(i0 + 1, j0) * tx;
        let bottom = at(i0, j0 + 1) * (1.0 - tx) + at(i0 + 1, j0 + 1) * tx;
        top * (1.0 - ty) + bottom * ty
    }

    /// Bilinear lookup along a local direction.
    pub fn sample(&self, dir: Vec3) -> Vec3 {
        let (u, v) = equirect_uv(dir);
        self.bilinear(u * self.width as f32, v * self.height as f32)
    }
}

/// (u, v) ∈ [0,1]² of a local direction (need not be unit).
#[inline]
pub fn equirect_uv(dir: Vec3) -> (f32, f32) {
    let l = dir.normalize_or(Vec3::Y);
    // At a pole u is undefined (atan2(±0, ±0) differs between libm and GPU drivers): 0.5.
    let u = if l.x == 0.0 && l.z == 0.0 { 0.5 } else { 0.5 + l.x.atan2(-l.z) / (2.0 * PI) };
    let v = l.y.clamp(-1.0, 1.0).acos() / PI;
    (u, v)
}

/// The unit local direction at (u, v): the inverse of [`equirect_uv`].
#[inline]
pub fn equirect_dir(u: f32, v: f32) -> Vec3 {
    let phi = (u - 0.5) * 2.0 * PI;
    let theta = v * PI;
    Vec3::new(theta.sin() * phi.sin(), theta.cos(), -theta.sin() * phi.cos())
}

/// A radiance probe with its optional distance map (sanitized: radiance in [0, 1e30],
/// distances ≥ 0 with +∞ for "escapes").
#[derive(Clone, Debug, PartialEq)]
pub struct Probe {
    /// Level-0 radiance.
    pub radiance: ProbeImage,
    /// Distance from `position` to the first surface per texel (same layout); `None`
    /// puts the probe at infinity.
    pub distance: Option<Vec<f32>>,
    /// Where the probe was captured (world space).
    pub position: Vec3,
    /// Columns: the probe's local axes in world space.
    pub to_world: Mat3,
}

/// What sanitizing a probe replaced.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ProbeSanitized {
    /// Non-finite radiance values.
    pub radiance: u64,
    /// NaN distances.
    pub distance: u64,
}

impl Probe {
    /// A probe from raw texels, sanitized by the channel rule (NaN → 0, radiance clamps to
    /// [0, 1e30], distances ≤ 0 or NaN → 0, ≥ 1e9 → +∞). A 0-texel image becomes a 1×1
    /// black probe.
    pub fn new(
        width: usize,
        height: usize,
        mut texels: Vec<Vec3>,
        mut distance: Option<Vec<f32>>,
        position: Vec3,
        to_world: Mat3,
    ) -> (Self, ProbeSanitized) {
        let mut report = ProbeSanitized::default();
        let (width, height) = if width == 0 || height == 0 || texels.len() != width * height {
            texels = vec![Vec3::ZERO];
            distance = None;
            (1, 1)
        } else {
            (width, height)
        };
        for t in texels.iter_mut() {
            report.radiance += (!t.is_finite()) as u64;
            *t = Vec3::new(sanitize_radiance(t.x), sanitize_radiance(t.y), sanitize_radiance(t.z));
        }
        if let Some(d) = distance.as_mut() {
            if d.len() != width * height {
                distance = None;
            } else {
                for x in d.iter_mut() {
                    report.distance += x.is_nan() as u64;
                    *x = sanitize_probe_distance(*x);
                }
            }
        }
        (Self { radiance: ProbeImage { width, height, texels }, distance, position, to_world }, report)
    }

    /// A probe of constant radiance (a sky at infinity): tests and `--environment`.
    pub fn constant(value: Vec3) -> Self {
        Self::new(1, 1, vec![value], None, Vec3::ZERO, Mat3::IDENTITY).0
    }

    /// Largest finite distance in the map (0 without one).
    pub fn max_distance(&self) -> f32 {
        self.distance.as_ref().map_or(0.0, |d| d.iter().map(|x| x.abs()).filter(|x| x.is_finite()).fold(0.0, f32::max))
    }

    /// The distance map's texel along a local direction, signed: negative marks a thin
    /// surface (see [`sanitize_probe_distance`]); +∞ where the ray escapes.
    pub fn signed_distance_along(&self, dir: Vec3) -> f32 {
        let Some(d) = &self.distance else { return f32::INFINITY };
        let (w, h) = (self.radiance.width, self.radiance.height);
        let (u, v) = equirect_uv(dir);
        let i = ((u * w as f32).floor() as i64).rem_euclid(w as i64) as usize;
        let j = ((v * h as f32).floor() as i64).clamp(0, h as i64 - 1) as usize;
        d[j * w + i]
    }

    /// Nearest-texel distance along a local direction (+∞ where the ray escapes). Nearest,
    /// not bilinear: a box-filtered silhouette texel already blends two surfaces, and
    /// interpolating it further would invent surfaces between them.
    pub fn distance_along(&self, dir: Vec3) -> f32 {
        self.signed_distance_along(dir).abs()
    }

    /// Angle of one texel's diagonal, radians: crossings closer than this to the ray's
    /// start are the start surface's own texel and are ignored.
    pub fn texel_angle(&self) -> f32 {
        let du = 2.0 * PI / self.radiance.width as f32;
        let dv = PI / self.radiance.height as f32;
        (du * du + dv * dv).sqrt()
    }
}

/// Camera space → probe-local space: local(x) = rotation·x + origin (the camera centre in
/// probe-local coordinates). Lengths are preserved, so travel distances need no scaling.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProbeFrame {
    /// Camera-space directions to probe-local directions: to_worldᵀ · R_camera_to_world.
    pub rotation: Mat3,
    /// The camera centre relative to the probe position, probe-local.
    pub origin: Vec3,
}

impl ProbeFrame {
    /// The frame for a probe seen by `camera`.
    pub fn new(probe: &Probe, camera: &Camera) -> Self {
        Self::from_transforms(camera.camera_to_world, probe.position, probe.to_world)
    }

    /// The frame from a camera-to-world transform and the probe's position and axes.
    pub fn from_transforms(camera_to_world: glam::Mat4, position: Vec3, to_world: Mat3) -> Self {
        let to_local = to_world.transpose();
        let rotation = to_local * Mat3::from_mat4(camera_to_world);
        let origin = to_local * (camera_to_world.w_axis.truncate() - position);
        Self { rotation, origin }
    }

    /// A camera-space point in probe-local coordinates.
    #[inline]
    pub fn point(&self, x: Vec3) -> Vec3 {
        self.rotation * x + self.origin
    }
}

/// Probe-march settings used by `trace_mirror`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarchParams {
    /// March steps along the ray.
    pub steps: u32,
    /// Bisection steps after a crossing.
    pub refine: u32,
    /// Largest finite probe distance.
    pub max_distance: f32,
    /// Cosine of the start texel's angular radius (crossings inside it are ignored).
    pub start_cos: f32,
    /// A crossing is a hit only where the ray is within `thickness`·D of the stored
    /// distance D (the SSRT thickness rule); beyond, the ray passed behind a nearer
    /// surface (as the probe sees it: a pillar, a glass pane) and the march goes on.
    pub thickness: f32,
}

/// Where a reflected ray meets the probe's surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProbeHit {
    /// Local direction from the probe position to look the radiance up along: towards the
    /// hit point (parallax-corrected), or, when the ray escapes, its own direction (towards
    /// its end point where the probe sees a surface along it).
    pub dir: Vec3,
    /// Travel distance from the ray's origin to the hit; +∞ when it escapes.
    pub distance: f32,
}

/// Sanitize a probe distance: as [`sanitize_distance`], except that a negative value −d
/// marks a thin surface at d (an emitter plane, as `tools/blender/epbr_passes.py` writes
/// for area lights): the march's thickness rule does not apply to it.
pub fn sanitize_probe_distance(x: f32) -> f32 {
    if x < 0.0 {
        let d = sanitize_distance(-x);
        if d.is_finite() {
            -d
        } else {
            d
        }
    } else {
        sanitize_distance(x)
    }
}

/// The distance-impostor march of a ray from local point `p` along unit local direction
/// `r`: the first t where |p + t·r| reaches the probe's distance in the direction of
/// p + t·r. Steps are uniform in s with t = a·s/(1 − s), a = |p| (the direction seen from
/// the probe sweeps nearly uniformly in angle), up to t = a + max_distance, beyond which no
/// crossing is possible. A crossing (from inside the probe's visible space to outside) is
/// bisected `refine` times; it is a hit where |x| ≤ (1 + thickness)·D(x), else the ray went
/// behind a nearer surface and the march goes on until it comes out. A thin surface
/// (negative distance) is hit only through its front: the point before the crossing lies
/// in front of it in its own texels; a ray that went behind its silhouette passed beside it. A ray that ends still
/// hidden returns its first rejected crossing; rays that end in the open (or a probe without
/// distances) escape: looked up along r, at infinity, or, where the probe sees a surface
/// along r that the ray passed by, along the ray's end point (the open sky it reached).
/// Mirrors `probe_march` in shared/probe.wgsl.
pub fn probe_march(probe: &Probe, m: &MarchParams, p: Vec3, r: Vec3) -> ProbeHit {
    let escape = ProbeHit { dir: r, distance: f32::INFINITY };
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
            let found = ProbeHit { dir: hit.normalize_or(r), distance: t };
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
            } else {
                hidden = hidden.or(Some(found));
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
            return ProbeHit { dir: (p + r * t_end).normalize_or(r), distance: f32::INFINITY };
        }
        escape
    } else {
        hidden.unwrap_or(escape)
    }
}

/// The probe pyramids the compositor reads: `mips` is the box-filtered chain of the
/// radiance (level k = 2^k × 2^k texel means, sizes max(W >> k, 1)), the source of filtered
/// importance sampling; `prefiltered[k]` is the radiance convolved with the GGX lobe of
/// roughness k/(L − 1) (split-sum's prefiltered environment, n = v = r), at the size of
/// mip k.
#[derive(Clone, Debug, PartialEq)]
pub struct ProbePyramid {
    /// Box-filtered mip chain, level 0 = the probe.
    pub mips: Vec<ProbeImage>,
    /// GGX-prefiltered levels, level 0 = the probe.
    pub prefiltered: Vec<ProbeImage>,
    /// The probe's own prediction of diffuse irradiance: the cosine-weighted mean
    /// radiance around each direction (E/π, the irradiance channel's scale), at the size
    /// of mip [`IRRADIANCE_MIP`].
    pub irradiance: ProbeImage,
}

/// Mip whose size the probe's irradiance image has: irradiance is smooth (a cosine lobe
/// spans π); W/8 texels across (64×32 for a 512×256 probe) keep the top and bottom rows,
/// which bilinear lookups at the poles read, within 3° of the pole.
pub const IRRADIANCE_MIP: usize = 3;

impl ProbePyramid {
    /// Prefiltered radiance along local direction `dir` for perceptual roughness `r`:
    /// linear between the two levels around r·(L − 1), bilinear within each.
    pub fn sample_rough(&self, dir: Vec3, roughness: f32) -> Vec3 {
        let levels = self.prefiltered.len();
        if levels <= 1 {
            return self.prefiltered.first().map_or(Vec3::ZERO, |l| l.sample(dir));
        }
        let f = roughness.clamp(0.0, 1.0) * (levels - 1) as f32;
        let k0 = (f.floor() as usize).min(levels - 2);
        let t = f - k0 as f32;
        self.prefiltered[k0].sample(dir) * (1.0 - t) + self.prefiltered[k0 + 1].sample(dir) * t
    }
}

/// Number of pyramid levels for a `width`×`height` probe: `wanted`, at most one per mip.
pub fn probe_levels(width: usize, height: usize, wanted: u32) -> usize {
    let mips = usize::BITS - width.max(height).max(1).leading_zeros();
    (wanted.max(1) as usize).min(mips as usize)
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

/// Unit direction through the centre of texel (i, j) of cube face `face` (+X, −X, +Y, −Y,
/// +Z, −Z) of size `size` (the Vulkan/wgpu cube convention).
pub fn cube_texel_dir(face: usize, i: usize, j: usize, size: usize) -> Vec3 {
    let sc = 2.0 * (i as f32 + 0.5) / size as f32 - 1.0;
    let tc = 2.0 * (j as f32 + 0.5) / size as f32 - 1.0;
    let d = match face {
        0 => Vec3::new(1.0, -tc, -sc),
        1 => Vec3::new(-1.0, -tc, sc),
        2 => Vec3::new(sc, 1.0, tc),
        3 => Vec3::new(sc, -1.0, -tc),
        4 => Vec3::new(sc, -tc, 1.0),
        _ => Vec3::new(-sc, -tc, -1.0),
    };
    d.normalize()
}

/// The cube face and (u, v) ∈ [0,1]² a direction reads (major axis, Vulkan's table).
pub fn cube_face_uv(d: Vec3) -> (usize, f32, f32) {
    let a = d.abs();
    let (face, sc, tc, ma) = if a.x >= a.y && a.x >= a.z {
        if d.x > 0.0 {
            (0, -d.z, -d.y, a.x)
        } else {
            (1, d.z, -d.y, a.x)
        }
    } else if a.y >= a.z {
        if d.y > 0.0 {
            (2, d.x, d.z, a.y)
        } else {
            (3, d.x, -d.z, a.y)
        }
    } else if d.z > 0.0 {
        (4, d.x, -d.y, a.z)
    } else {
        (5, -d.x, -d.y, a.z)
    };
    let ma = ma.max(1e-30);
    (face, 0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0))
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

/// A partial probe at infinity built from the frame's own sky: every pixel that hits
/// nothing shows the radiance arriving along its view ray from infinitely far away
/// (`background`, else `radiance`, at that pixel), which is exactly what a probe at the
/// camera holds in that direction. The pixels are averaged into an equirect of
/// 2π·f/2 × π·f/2 texels (two screen pixels a texel, at most 2048 wide), in world axes,
/// at the camera position. Directions the frame does not show take `fill` when given (an
/// `--environment` colour), else a pull-push extrapolation of the sky that is shown (each
/// empty texel takes the coverage-weighted mean of the finest 2ᵏ×2ᵏ block around it that
/// holds sky). `None` without sky pixels or without a radiance for them.
pub fn sky_probe(scene: &crate::Scene, fill: Option<Vec3>) -> Option<Probe> {
    let c = &scene.channels;
    let source = c.background.as_ref().or(c.radiance.as_ref())?;
    let cam = &scene.camera;
    let width = ((PI * cam.focal_px()).round() as usize).clamp(16, 2048);
    let height = (width / 2).max(8);
    let rotation = Mat3::from_mat4(cam.camera_to_world);
    let mut sum = vec![Vec3::ZERO; width * height];
    let mut count = vec![0.0f32; width * height];
    let mut any = false;
    for j in 0..c.height {
        for i in 0..c.width {
            let idx = j * c.width + i;
            if c.is_surface(idx) {
                continue;
            }
            let d = rotation * cam.ray_dir(i as f32, j as f32);
            let (u, v) = equirect_uv(d);
            let x = ((u * width as f32).floor() as i64).rem_euclid(width as i64) as usize;
            let y = ((v * height as f32).floor() as i64).clamp(0, height as i64 - 1) as usize;
            sum[y * width + x] += source[idx];
            count[y * width + x] += 1.0;
            any = true;
        }
    }
    if !any {
        return None;
    }
    // Pull: coverage pyramid of (sum, count) over 2×2 blocks (u wraps, so widths stay even
    // until the top); push: empty texels take their finest non-empty ancestor's mean.
    let mut levels = vec![(width, height, sum.clone(), count.clone())];
    while let Some((w, h, s, n)) = levels.last().filter(|(w, h, _, _)| *w > 1 || *h > 1) {
        let (nw, nh) = ((w / 2).max(1), (h / 2).max(1));
        let mut ns = vec![Vec3::ZERO; nw * nh];
        let mut nn = vec![0.0f32; nw * nh];
        for y in 0..*h {
            for x in 0..*w {
                let k = (y / 2).min(nh - 1) * nw + (x / 2).min(nw - 1);
                ns[k] += s[y * w + x];
                nn[k] += n[y * w + x];
            }
        }
        levels.push((nw, nh, ns, nn));
    }
    let texels = (0..width * height)
        .map(|k| {
            if count[k] > 0.0 {
                return sum[k] / count[k];
            }
            if let Some(f) = fill {
                return f;
            }
            let (mut x, mut y) = (k % width, k / width);
            for (w, h, s, n) in &levels[1..] {
                x = (x / 2).min(w - 1);
                y = (y / 2).min(h - 1);
                if n[y * w + x] > 0.0 {
                    return s[y * w + x] / n[y * w + x];
                }
            }
            Vec3::ZERO
        })
        .collect();
    let position = cam.camera_to_world.w_axis.truncate();
    Some(Probe::new(width, height, texels, None, position, Mat3::IDENTITY).0)
}
