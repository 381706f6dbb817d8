//! CPU twin of `shaders/tail.wgsl`: `tail_pull` (the multi-scale pyramid of a layer and
//! its geometry) and `blur_tail` (the lobe beyond the separable core, gathered from it).
//!
//! # The energy-complete kernel
//! The separable pair gathers the lobe within R = min(radius_scale·c, max_radius_px) per
//! axis and renormalizes. The GGX marginal keeps m(U) = U/√(1 + U²) of its mass within
//! U = R/c, so the core holds m_core = m(U_x)·m(U_y) of the 2D lobe (0.9 at U = 3; far less
//! where the 64 px cap cuts a wide lobe), and the rest, 1 − m_core, is the tail. The 2D
//! GGX profile (1 + q)⁻² keeps F(ρ) = ρ²/(1 + ρ²) within Mahalanobis radius ρ, so the tail
//! starts at ρ₀ with F(ρ₀) = m_core and ends at ρ_end = min(ρ₉₉ ≈ 9.95, frame diagonal /
//! c_min), where 1 % of the mass is left or the frame ends. Ring k covers [ρ₀·qᵏ, ρ₀·qᵏ⁺¹]
//! with mass F(ρ_{k+1}) − F(ρ_k); the last ring takes all the mass beyond its inner
//! radius. The ratio q is √2, or (ρ_end/ρ₀)^(1/N) where √2 would take more than
//! N = `Settings::tail_rings` rings: the cost per pixel is bounded by N rings of
//! [`TAIL_TAPS`] taps however wide the lobe and however large the frame (wider rings read
//! coarser levels). Each ring is sampled at its mass median, F⁻¹((F(ρ_k) + F(ρ_{k+1}))/2)
//! (√(1 + 2ρ²) for the last), by taps at Δ = ρ·L·(cos θ, sin θ) with C = L·Lᵀ: the
//! ellipse's tilt is followed. A tap reads, bilinearly, the pyramid level whose cells are
//! as wide as the taps' spacing along the ring (2π·ρ·c_min/taps) or across it (the ring's
//! width), to the nearest power of two, so that each tap averages its share of the ring;
//! bilinear reads (not the nearest cell) keep a small bright source from jumping between
//! taps as the pixel moves (the emitter test: profile error at roughness 0.5, 1.57 → 0.69
//! of the peak).
//!
//! With the tail the core is cut at `taps` pixels as well (stride 1: the core reads full
//! resolution), and footprints are no longer capped at `max_radius_px`
//! (`Settings::footprint_max_px`). Both layers have a tail: the mirror's with bilateral
//! weights and coverage (`Pass::BlurMirrorTail`), and the background's, radiance along view
//! rays, with every pixel counted (`Pass::BlurBackgroundTail`, after each of its blurs).
//!
//! The pyramid holds, per cell of 2^ℓ × 2^ℓ pixels (power-of-two padded; padding is empty),
//! the means of (s·rgb, s), (s·x, s) and (s·n, s) with s = 1 on a surface pixel (every
//! pixel for the background layer), the normal's as an 11/11/10-bit code
//! ([`crate::pyramid::tail_normal_code`]: the shader keeps a cell's geometry in one texel): a tap takes rgb = Σ s·rgb / Σ s, weight mass·s̄·bilateral
//! against the cell's mean position and normal (with bilateral weights), or mass·s̄.
//! Off-image taps count as missing coverage with `coverage_edges`, as in the core, so the
//! coverage fill accounts for the lobe's part beyond the frame.

use super::*;
use crate::kernel::GAUSSIAN_KAPPA;
use crate::pyramid::{
    tail_levels, tail_normal_code, tail_normal_of_code, RING_HALF_STEP, RING_STEP, TAIL_LAST_MASS, TAIL_MAX_RINGS,
    TAIL_TAPS, TAIL_UPSAMPLE_MIN_WEIGHT,
};
use crate::settings::{KernelShape, TailReads};

/// The multi-scale pyramid of one layer: `levels[ℓ − 1]` is level ℓ ≥ 1, of
/// `(width >> (ℓ − 1), height >> (ℓ − 1))` cells over the power-of-two padded frame
/// (`width` = padded width / 2), holding (colour, position, normal) means.
#[derive(Clone, Debug, PartialEq)]
pub struct TailPyramid {
    /// Level 1's width (half the padded frame width).
    pub width: usize,
    /// Level 1's height.
    pub height: usize,
    /// Levels 1, 2, …: (s·a·rgb, s·a), (s·x, s), (s·n, s) means per cell.
    pub levels: Vec<[Vec<Vec4>; 3]>,
}

/// Level 0 of the pyramid at pixel `idx`: (s·a·rgb, s·a), (s·x, s), (s·n, s).
#[inline]
fn level0(src: &[Vec4], geometry: Option<&Geometry>, scene: &Scene, idx: usize) -> [Vec4; 3] {
    let c = &scene.channels;
    // The layer's own alpha is not read (a traced mirror's holds hit distances): the
    // pyramid's coverage is the surface's, as the core's first pass takes it.
    let s = if c.is_surface(idx) || geometry.is_none() { 1.0 } else { 0.0 };
    let a = s;
    let (x, n) = match geometry {
        Some(g) => (g.position[idx], g.normal[idx]),
        None => (Vec3::ZERO, Vec3::ZERO),
    };
    [(src[idx].truncate() * a).extend(a), (x * s).extend(s), (n * s).extend(s)]
}

/// The `tail_pull` passes: the pyramid of `src` (rgb with coverage in alpha) and, for a
/// bilateral gather, its geometry; each level the 2×2 mean of the one below (level 1 from
/// the full-resolution pixels, padding empty). Without geometry every pixel counts as
/// surface (the background layer is radiance along view rays).
pub fn tail_pull(scene: &Scene, geometry: Option<&Geometry>, src: &[Vec4], settings: &Settings) -> TailPyramid {
    let c = &scene.channels;
    let (w, h) = (c.width, c.height);
    let levels = tail_levels(w, h, settings.tail_levels);
    let (pw, ph) = (w.max(1).next_power_of_two(), h.max(1).next_power_of_two());
    let mut out = TailPyramid { width: (pw / 2).max(1), height: (ph / 2).max(1), levels: Vec::new() };
    let mut below: Option<(usize, usize, [Vec<Vec4>; 3])> = None;
    for l in 1..=levels {
        let (lw, lh) = ((pw >> l).max(1), (ph >> l).max(1));
        let mut level = [vec![Vec4::ZERO; lw * lh], vec![Vec4::ZERO; lw * lh], vec![Vec4::ZERO; lw * lh]];
        for j in 0..lh {
            for i in 0..lw {
                let mut sum = [Vec4::ZERO; 3];
                for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let (ci, cj) = (2 * i + di, 2 * j + dj);
                    let child = match &below {
                        None if ci < w && cj < h => level0(src, geometry, scene, cj * w + ci),
                        None => [Vec4::ZERO; 3],
                        Some((bw, bh, b)) if ci < *bw && cj < *bh => {
                            let k = cj * bw + ci;
                            [b[0][k], b[1][k], b[2][k]]
                        }
                        Some(_) => [Vec4::ZERO; 3],
                    };
                    for q in 0..3 {
                        sum[q] += child[q];
                    }
                }
                for q in 0..3 {
                    level[q][j * lw + i] = sum[q] * 0.25;
                }
                // The shader stores the mean normal as a code (`pack_geometry`).
                let n = &mut level[2][j * lw + i];
                let [x, y, z] = tail_normal_of_code(tail_normal_code([n.x, n.y, n.z]));
                *n = Vec4::new(x, y, z, n.w);
            }
        }
        out.levels.push(level.clone());
        below = Some((lw, lh, level));
    }
    out
}

/// Mass fraction of the 1D GGX (or Gaussian) marginal within ±u.
#[inline]
pub fn marginal_mass(shape: KernelShape, u: f32) -> f32 {
    match shape {
        KernelShape::Ggx => u / (1.0 + u * u).sqrt(),
        KernelShape::Gaussian => erf(u / (GAUSSIAN_KAPPA * std::f32::consts::SQRT_2)),
    }
}

/// Mass fraction of the 2D profile within Mahalanobis radius ρ: ρ²/(1 + ρ²) (GGX) or
/// 1 − exp(−ρ²/(2κ²)) (Gaussian).
#[inline]
pub fn disk_mass(shape: KernelShape, rho: f32) -> f32 {
    match shape {
        KernelShape::Ggx => {
            if rho.is_infinite() {
                1.0
            } else {
                rho * rho / (1.0 + rho * rho)
            }
        }
        KernelShape::Gaussian => 1.0 - (-rho * rho / (2.0 * GAUSSIAN_KAPPA * GAUSSIAN_KAPPA)).exp(),
    }
}

/// Mahalanobis radius holding `mass` of the 2D profile (the inverse of [`disk_mass`]).
#[inline]
pub fn disk_radius(shape: KernelShape, mass: f32) -> f32 {
    let m = mass.clamp(0.0, 1.0 - 1e-7);
    match shape {
        KernelShape::Ggx => (m / (1.0 - m)).sqrt(),
        KernelShape::Gaussian => GAUSSIAN_KAPPA * (-2.0 * (1.0 - m).ln()).sqrt(),
    }
}

/// erf, Abramowitz–Stegun 7.1.26 (|error| < 1.5e-7).
#[inline]
fn erf(x: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let y = 1.0
        - (((((1.061_405_4 * t - 1.453_152_1) * t) + 1.421_413_7) * t - 0.284_496_74) * t + 0.254_829_6)
            * t
            * (-x * x).exp();
    y.copysign(x)
}

/// The core's share of the lobe for a pixel's ellipse (1 for a point kernel). Separable:
/// m(R_x/c_x)·m(R_y/c_y), each axis cut where the core passes cut it. Exact 2D: the sum of
/// its taps' weights over the profile's integral, π·√det C (GGX) or 2πκ²·√det C (Gaussian).
pub fn core_mass(k: &Ellipse, settings: &Settings) -> f32 {
    let (rx, ry) = (radius_px(k.scale_x(), settings), radius_px(k.scale_y(), settings));
    match settings.kernel_mode {
        KernelMode::Separable => {
            let axis = |c: f32, r: f32| {
                if r < 0.5 || c <= 0.0 {
                    1.0
                } else {
                    marginal_mass(settings.kernel_shape, r / c)
                }
            };
            axis(k.scale_x(), rx) * axis(k.scale_y(), ry)
        }
        KernelMode::Exact2d => {
            let det = k.xx * k.yy - k.xy * k.xy;
            if (rx < 0.5 && ry < 0.5) || det <= 1e-12 {
                return 1.0;
            }
            let (rx, ry) = (rx.floor() as i32, ry.floor() as i32);
            let mut sum = 0.0f64;
            for dy in -ry..=ry {
                for dx in -rx..=rx {
                    sum += weight_2d(settings.kernel_shape, k.mahalanobis2(Vec2::new(dx as f32, dy as f32))) as f64;
                }
            }
            let integral = match settings.kernel_shape {
                KernelShape::Ggx => std::f64::consts::PI,
                KernelShape::Gaussian => 2.0 * std::f64::consts::PI * (GAUSSIAN_KAPPA * GAUSSIAN_KAPPA) as f64,
            } * (det as f64).sqrt();
            (sum / integral).min(1.0) as f32
        }
    }
}

/// One tap of the tail: pixel offset, pyramid level, mass.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TailTap {
    /// Offset from the centre, pixels.
    pub offset: Vec2,
    /// Pyramid level read (0 = full resolution).
    pub level: usize,
    /// Share of the lobe's mass.
    pub mass: f32,
    /// The tap's ring would read a level finer than `Settings::tail_finest_level`: it lies
    /// within the core's reach and takes the core's value instead of a pyramid read.
    pub core: bool,
}

/// The ring ratio for a tail from ρ₀ to ρ_end in at most `max_rings` rings: √2, or wider
/// where √2 would take more rings (the span is then covered in `max_rings`).
#[inline]
pub fn ring_ratio(rho0: f32, rho_end: f32, max_rings: usize) -> f32 {
    let span = rho_end / rho0.max(1e-12);
    let q = std::f32::consts::SQRT_2;
    if span.ln() > max_rings as f32 * q.ln() {
        span.powf(1.0 / max_rings as f32)
    } else {
        q
    }
}

/// The taps of a pixel's tail (see the module docs), into `taps` (cleared first: one
/// buffer serves a row of pixels); none when the core holds the lobe. `reach` is the
/// frame's diagonal in pixels: rings beyond it are off the image, and their mass goes to
/// the last ring that reaches it. At most `settings.tail_rings` rings, read as
/// `settings.tail_reads` says (the level they read depends on it).
pub fn tail_taps(k: &Ellipse, m_core: f32, levels: usize, reach: f32, settings: &Settings, taps: &mut Vec<TailTap>) {
    taps.clear();
    if m_core >= 1.0 - 1e-6 || k.xx <= 0.0 || k.yy <= 0.0 {
        return;
    }
    let shape = settings.kernel_shape;
    let max_rings = (settings.tail_rings as usize).clamp(1, TAIL_MAX_RINGS);
    // C = L·Lᵀ (Cholesky); c_min = √(smallest eigenvalue).
    let l00 = k.xx.sqrt();
    let l10 = k.xy / l00;
    let l11 = (k.yy - l10 * l10).max(0.0).sqrt();
    let half_trace = 0.5 * (k.xx + k.yy);
    let disc = (0.25 * (k.xx - k.yy) * (k.xx - k.yy) + k.xy * k.xy).sqrt();
    let c_min = (half_trace - disc).max(0.0).sqrt();
    let rho0 = disk_radius(shape, m_core);
    let rho_end = disk_radius(shape, 1.0 - TAIL_LAST_MASS).min(reach / c_min.max(1e-12));
    let q = ring_ratio(rho0, rho_end, max_rings);
    let mut lo = rho0;
    for ring in 0..max_rings {
        // The last ring (reaching past the frame, or the last allowed) takes all the
        // mass beyond its inner radius.
        let outer = q * lo;
        let last = ring + 1 == max_rings || outer * c_min > reach || 1.0 - disk_mass(shape, outer) < TAIL_LAST_MASS;
        let hi = if last { f32::INFINITY } else { outer };
        let (mass_lo, mass_hi) = (disk_mass(shape, lo), disk_mass(shape, hi));
        // Sampled at the ring's mass median (√(1 + 2ρ²) for GGX's last ring).
        let rho = disk_radius(shape, 0.5 * (mass_lo + mass_hi));
        // Cells as wide as the taps' spacing along the ring (2π·ρ·c_min / taps) or across
        // it (the ring's width), to the nearest power of two: read bilinearly, every tap
        // averages its share of the ring.
        let along = std::f32::consts::TAU / TAIL_TAPS as f32 * rho * c_min;
        let across = if last { 0.0 } else { (hi - lo) * c_min };
        let spacing = along.max(across).max(1.0);
        // Bilinear reads reach half a cell beyond the nearest level's cells; the nearest
        // cell must itself be as wide as the spacing.
        let level = match settings.tail_reads {
            TailReads::Bilinear => spacing.log2().round(),
            TailReads::Nearest => spacing.log2().ceil(),
        };
        let core = (level as u32) < settings.tail_finest_level;
        let level = (level as usize).max(settings.tail_finest_level as usize).min(levels);
        let mass = (mass_hi - mass_lo) / TAIL_TAPS as f32;
        // Angles 2π·(t + ½·(ring mod 2))/taps by rotation (the shader's recurrence).
        let (mut cos, mut sin) = if ring % 2 == 1 { (RING_HALF_STEP.0, RING_HALF_STEP.1) } else { (1.0, 0.0) };
        for _ in 0..TAIL_TAPS {
            let offset = Vec2::new(l00 * cos, l10 * cos + l11 * sin) * rho;
            taps.push(TailTap { offset, level, mass, core });
            (cos, sin) = (cos * RING_STEP - sin * RING_STEP, sin * RING_STEP + cos * RING_STEP);
        }
        if last {
            break;
        }
        lo = outer;
    }
}

/// The four cells around a bilinear read at fraction (fx, fy) past the first: (di, dj,
/// weight), in the order `tail.wgsl`'s `bilinear_weights` gives them.
fn bilinear_corners(fx: f32, fy: f32) -> [(i64, i64, f32); 4] {
    [(0, 0, (1.0 - fx) * (1.0 - fy)), (1, 0, fx * (1.0 - fy)), (0, 1, (1.0 - fx) * fy), (1, 1, fx * fy)]
}

/// One level of the tail's pyramid as its taps read it (`tail.wgsl`'s `level_size`,
/// `read_cell`, `read_bilinear`): level 0 is the full-resolution layer and its geometry.
struct TailLevel<'a> {
    src: &'a [Vec4],
    geometry: Option<&'a Geometry>,
    scene: &'a Scene,
    pyramid: &'a TailPyramid,
    level: usize,
}

impl TailLevel<'_> {
    /// Cells across and down (the image at level 0).
    fn size(&self) -> (usize, usize) {
        match self.level {
            0 => (self.scene.channels.width, self.scene.channels.height),
            l => ((self.pyramid.width >> (l - 1)).max(1), (self.pyramid.height >> (l - 1)).max(1)),
        }
    }

    /// Cell (i, j), inside the level.
    fn cell(&self, i: usize, j: usize) -> [Vec4; 3] {
        let k = j * self.size().0 + i;
        match self.level {
            0 => level0(self.src, self.geometry, self.scene, k),
            l => {
                let l = &self.pyramid.levels[l - 1];
                [l[0][k], l[1][k], l[2][k]]
            }
        }
    }

    /// The cell under pixel position (x, y), inside the image.
    fn nearest(&self, x: f32, y: f32) -> [Vec4; 3] {
        self.cell((x as usize) >> self.level, (y as usize) >> self.level)
    }

    /// Bilinear read at pixel position (x, y): cells outside the level are empty. The
    /// cells hold premultiplied means, so their blend is the mean over the blended
    /// footprint.
    fn bilinear(&self, x: f32, y: f32) -> [Vec4; 3] {
        let (lw, lh) = self.size();
        let scale = (1u32 << self.level) as f32;
        let (u, v) = (x / scale - 0.5, y / scale - 0.5);
        let (i0, j0) = (u.floor(), v.floor());
        let (fx, fy) = (u - i0, v - j0);
        let (i0, j0) = (i0 as i64, j0 as i64);
        let mut out = [Vec4::ZERO; 3];
        for (di, dj, weight) in bilinear_corners(fx, fy) {
            let (ci, cj) = (i0 + di, j0 + dj);
            if ci < 0 || cj < 0 || ci >= lw as i64 || cj >= lh as i64 {
                continue;
            }
            for (o, c) in out.iter_mut().zip(self.cell(ci as usize, cj as usize)) {
                *o += c * weight;
            }
        }
        out
    }
}

/// What a pixel's taps gathered, accumulated onto what it starts from: Σ w·rgb, Σ w, and
/// the mass of the taps that count toward coverage.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Gathered {
    sum: Vec3,
    weight: f32,
    counted: f32,
}

/// Which of a pixel's rings `gather_tail` takes: all, those whose cells are narrower than
/// `Settings::tail_stride` (taken at the pixel: across the stride their taps move by more
/// than a cell), or the rest (taken at one pixel of each cell and spread).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RingsTaken {
    All,
    Fine,
    Coarse,
}

/// The tap's ring reads cells at least the stride wide (tail.wgsl's `coarse_ring`); a ring
/// that takes the core is fine, taken with the core at the pixel.
fn coarse_ring(tap: &TailTap, stride: usize) -> bool {
    !tap.core && (1usize << tap.level) >= stride
}

/// The mass of a pixel's rings by how they are taken (tail.wgsl's `ring_masses`):
/// (coarse, those that take the core, fine ones that read the pyramid).
fn ring_masses(taps: &[TailTap], stride: usize) -> Vec3 {
    let mut total = Vec3::ZERO;
    for ring in taps.chunks(TAIL_TAPS) {
        let m = ring[0].mass * TAIL_TAPS as f32;
        if coarse_ring(&ring[0], stride) {
            total.x += m;
        } else if ring[0].core {
            total.y += m;
        } else {
            total.z += m;
        }
    }
    total
}

/// `acc` with `mass` of the lobe taking the pixel's `core` (rgb, coverage) (tail.wgsl's
/// `take_core`).
fn take_core(acc: Gathered, core: Vec4, mass: f32) -> Gathered {
    let weight = mass * core.w;
    Gathered { sum: acc.sum + core.truncate() * weight, weight: acc.weight + weight, counted: acc.counted + mass }
}

/// The taps of the pixel (i, j) = `idx` in the rings `taken` says, gathered from the
/// pyramid onto `acc` (tail.wgsl's `gather_tail`); taps that take the core take `core`
/// (the pixel's core: rgb, coverage).
#[allow(clippy::too_many_arguments)]
fn gather_tail(
    scene: &Scene,
    geometry: Option<&Geometry>,
    pyramid: &TailPyramid,
    src: &[Vec4],
    settings: &Settings,
    (taps, taken): (&[TailTap], RingsTaken),
    (i, j, idx, core): (usize, usize, usize, Vec4),
    mut acc: Gathered,
) -> Gathered {
    let c = &scene.channels;
    let (w, h) = (c.width, c.height);
    let stride = settings.tail_stride.max(1) as usize;
    let wanted = |tap: &&TailTap| match taken {
        RingsTaken::All => true,
        RingsTaken::Fine => !coarse_ring(tap, stride),
        RingsTaken::Coarse => coarse_ring(tap, stride),
    };
    for tap in taps.iter().filter(wanted) {
        if tap.core {
            acc = take_core(acc, core, tap.mass);
            continue;
        }
        let x = i as f32 + 0.5 + tap.offset.x;
        let y = j as f32 + 0.5 + tap.offset.y;
        if x < 0.0 || y < 0.0 || x >= w as f32 || y >= h as f32 {
            if settings.coverage_edges {
                acc.counted += tap.mass;
            }
            continue;
        }
        acc.counted += tap.mass;
        let level = TailLevel { src, geometry, scene, pyramid, level: tap.level };
        let [colour, position, normal] = match settings.tail_reads {
            TailReads::Bilinear => level.bilinear(x, y),
            TailReads::Nearest => level.nearest(x, y),
        };
        if colour.w <= 0.0 {
            continue;
        }
        let mut weight = tap.mass * colour.w;
        if let Some(g) = geometry {
            if position.w <= 0.0 {
                continue;
            }
            let x_mean = position.truncate() / position.w;
            let n_mean = normal.truncate().normalize_or_zero();
            let facing = g.normal[idx].dot(n_mean).max(0.0);
            weight *= g.plane_weight(idx, x_mean, settings) * facing.powf(settings.normal_power);
        }
        acc.sum += colour.truncate() / colour.w * weight;
        acc.weight += weight;
    }
    acc
}

/// The core and what the tail gathered, as `blur_tail` stores them; the core alone where
/// nothing was gathered.
fn combine(core: Vec4, all: Gathered) -> Vec4 {
    if all.weight > 0.0 && all.counted > 0.0 {
        (all.sum / all.weight).extend(all.weight / all.counted)
    } else {
        core
    }
}

/// The output of a tail pass over the full-resolution pixels: `gather(pixel, taps, start)`
/// for each pixel with a tail (on the mirror layer a surface, and a lobe the core does not
/// hold; `start` is its core's share: (m_core·a·rgb, m_core·a, m_core)); the core elsewhere
/// and where `gather` returns `None`, which it lists (ascending).
fn per_tail_pixel(
    (scene, geometry, pyramid): (&Scene, Option<&Geometry>, &TailPyramid),
    core: &[Vec4],
    kernels: &[Ellipse],
    settings: &Settings,
    gather: impl Fn((usize, usize, usize), &[TailTap], Gathered) -> Option<Vec4> + Sync,
) -> (Vec<Vec4>, Vec<usize>) {
    let c = &scene.channels;
    let (w, h) = (c.width, c.height);
    let reach = ((w * w + h * h) as f32).sqrt();
    let levels = pyramid.levels.len();
    let mut out = core.to_vec();
    let listed: Vec<Vec<usize>> = out
        .par_chunks_mut(w.max(1))
        .enumerate()
        .map(|(j, row)| {
            let mut listed = Vec::new();
            let mut taps = Vec::with_capacity(TAIL_TAPS * TAIL_MAX_RINGS);
            for (i, px) in row.iter_mut().enumerate() {
                let idx = j * w + i;
                if geometry.is_some() && !c.is_surface(idx) {
                    continue;
                }
                let m_core = taps_of(kernels, idx, (levels, reach), settings, &mut taps);
                if taps.is_empty() {
                    continue;
                }
                match gather((i, j, idx), &taps, core_share(core[idx], m_core)) {
                    Some(v) => *px = v,
                    None => listed.push(idx),
                }
            }
            listed
        })
        .collect();
    (out, listed.concat())
}

/// Pixel `idx`'s core mass, with its tail's taps in `taps` (`tail_taps` of its kernel in a
/// pyramid of `levels` levels and a frame `reach` pixels across).
fn taps_of(
    kernels: &[Ellipse],
    idx: usize,
    (levels, reach): (usize, f32),
    settings: &Settings,
    taps: &mut Vec<TailTap>,
) -> f32 {
    let k = kernels[idx];
    let m_core = core_mass(&k, settings);
    tail_taps(&k, m_core, levels, reach, settings, taps);
    m_core
}

/// The core's share that a pixel's gather starts from: (m_core·a·rgb, m_core·a, m_core).
fn core_share(core: Vec4, m_core: f32) -> Gathered {
    let core_weight = m_core * core.w;
    Gathered { sum: core.truncate() * core_weight, weight: core_weight, counted: m_core }
}

/// Pixel (i, j)'s core combined with all the rings of its tail, as `blur_tail` stores it
/// (`tail.wgsl`'s `whole_tail`).
fn whole_tail(
    (scene, geometry, pyramid, src): (&Scene, Option<&Geometry>, &TailPyramid, &[Vec4]),
    (i, j, idx): (usize, usize, usize),
    core: Vec4,
    taps: &[TailTap],
    start: Gathered,
    settings: &Settings,
) -> Vec4 {
    let taken = (taps, RingsTaken::All);
    combine(core, gather_tail(scene, geometry, pyramid, src, settings, taken, (i, j, idx, core), start))
}

/// The `blur_tail` pass: the core (`core`, the separable pair's output: rgb normalized over
/// the core's taps, alpha its coverage) combined with the tail gathered from `pyramid`
/// (level 0: `src` and the geometry):
/// rgb = (m_core·a_core·rgb_core + Σ w·rgb) / (m_core·a_core + Σ w),
/// alpha = (m_core·a_core + Σ w) / (m_core + Σ mass of the taps that count).
pub fn blur_tail(
    scene: &Scene,
    geometry: Option<&Geometry>,
    pyramid: &TailPyramid,
    src: &[Vec4],
    core: &[Vec4],
    kernels: &[Ellipse],
    settings: &Settings,
) -> Vec<Vec4> {
    let layer = (scene, geometry, pyramid, src);
    per_tail_pixel((scene, geometry, pyramid), core, kernels, settings, |px, taps, start| {
        Some(whole_tail(layer, px, core[px.2], taps, start, settings))
    })
    .0
}

/// A pixel's coarse rings (cells at least `Settings::tail_stride` wide) per unit of their
/// mass, as `blur_tail_coarse` stores it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TailShare {
    /// (Σ w·rgb, Σ w) over the coarse rings' taps, over their mass.
    pub colour: Vec4,
    /// The mass of those taps that count toward coverage, over their mass; < 0: no coarse
    /// ring there (no surface, the core holds the lobe, or every ring is fine).
    pub counted: f32,
    /// The representative pixel's depth, which the upsample weighs the cell by (1 on the
    /// background layer, which is not weighed).
    pub depth: f32,
    /// The representative pixel's normal as its octahedral map ([`oct_encode`]; 0 on the
    /// background layer).
    pub normal: Vec2,
}

/// A unit normal as two numbers, its octahedral map (`tail.wgsl`'s `oct_encode`); 0 stays 0.
pub fn oct_encode(n: Vec3) -> Vec2 {
    let l1 = n.x.abs() + n.y.abs() + n.z.abs();
    // NaN as well as zero maps to zero.
    if l1.is_nan() || l1 <= 0.0 {
        return Vec2::ZERO;
    }
    let p = Vec2::new(n.x, n.y) / l1;
    if n.z >= 0.0 {
        return p;
    }
    (Vec2::ONE - Vec2::new(p.y.abs(), p.x.abs())) * sign_not_zero(p)
}

/// The unit normal of an octahedral map (`tail.wgsl`'s `oct_decode`).
pub fn oct_decode(e: Vec2) -> Vec3 {
    let z = 1.0 - e.x.abs() - e.y.abs();
    let xy = if z < 0.0 { (Vec2::ONE - Vec2::new(e.y.abs(), e.x.abs())) * sign_not_zero(e) } else { e };
    xy.extend(z).normalize()
}

fn sign_not_zero(v: Vec2) -> Vec2 {
    Vec2::new(if v.x >= 0.0 { 1.0 } else { -1.0 }, if v.y >= 0.0 { 1.0 } else { -1.0 })
}

/// The pixel whose tail stands for coarse cell (ci, cj) of `stride` pixels: the cell's
/// centre pixel (rounded down and right), inside the image.
pub fn tail_representative(ci: usize, cj: usize, stride: usize, w: usize, h: usize) -> (usize, usize) {
    ((ci * stride + stride / 2).min(w - 1), (cj * stride + stride / 2).min(h - 1))
}

/// The `blur_tail_coarse` pass (`Settings::tail_stride` > 1): the coarse rings of the tail
/// (cells at least `stride` wide), gathered at one pixel of each `stride`×`stride` cell
/// ([`tail_representative`]), per unit of their mass.
pub fn blur_tail_coarse(
    scene: &Scene,
    geometry: Option<&Geometry>,
    pyramid: &TailPyramid,
    src: &[Vec4],
    kernels: &[Ellipse],
    settings: &Settings,
) -> Vec<TailShare> {
    let c = &scene.channels;
    let (w, h) = (c.width, c.height);
    let stride = settings.tail_stride.max(1) as usize;
    let (cw, ch) = (w.div_ceil(stride), h.div_ceil(stride));
    let reach = ((w * w + h * h) as f32).sqrt();
    let levels = pyramid.levels.len();
    let none = TailShare { colour: Vec4::ZERO, counted: -1.0, depth: 0.0, normal: Vec2::ZERO };
    let mut out = vec![none; cw * ch];
    out.par_chunks_mut(cw.max(1)).enumerate().for_each(|(cj, row)| {
        let mut taps = Vec::with_capacity(TAIL_TAPS * TAIL_MAX_RINGS);
        for (ci, share) in row.iter_mut().enumerate() {
            let (i, j) = tail_representative(ci, cj, stride, w, h);
            let idx = j * w + i;
            if geometry.is_some() && !c.is_surface(idx) {
                continue;
            }
            taps_of(kernels, idx, (levels, reach), settings, &mut taps);
            let mass = ring_masses(&taps, stride).x;
            if mass.is_nan() || mass <= 0.0 {
                continue;
            }
            let zero = Gathered { sum: Vec3::ZERO, weight: 0.0, counted: 0.0 };
            let taken = (&taps[..], RingsTaken::Coarse);
            // Coarse rings never take the core.
            let g = gather_tail(scene, geometry, pyramid, src, settings, taken, (i, j, idx, Vec4::ZERO), zero);
            // The representative's geometry beside it, so that the upsample weighs a cell by one read.
            let (depth, normal) = match geometry {
                Some(_) => (c.depth[idx], oct_encode(c.normal[idx])),
                None => (1.0, Vec2::ZERO),
            };
            *share = TailShare { colour: g.sum.extend(g.weight) / mass, counted: g.counted / mass, depth, normal };
        }
    });
    out
}

/// What `blur_tail_upsample` leaves: the image, and the pixels it lists for
/// `blur_tail_fallback` (ascending linear indices; their core in `image`).
#[derive(Clone, Debug, PartialEq)]
pub struct TailUpsample {
    /// The layer, the listed pixels' core.
    pub image: Vec<Vec4>,
    /// The pixels with coarse rings and no cell on their surface.
    pub fallback: Vec<usize>,
}

/// The `blur_tail_upsample` pass: each pixel's core combined with its fine rings (cells
/// narrower than the stride, gathered at the pixel) and the coarse rings of the cells
/// around it (bilinear in the cells' representative pixels; on the mirror layer also
/// weighted as a tap is, by the representative's distance from the pixel's tangent plane
/// and its normal), scaled by the mass of the pixel's own coarse rings. A pixel with coarse
/// rings and no such cell (at an object's edge) is listed for `blur_tail_fallback`.
#[allow(clippy::too_many_arguments)]
pub fn blur_tail_upsample(
    scene: &Scene,
    geometry: Option<&Geometry>,
    pyramid: &TailPyramid,
    src: &[Vec4],
    core: &[Vec4],
    kernels: &[Ellipse],
    coarse: &[TailShare],
    settings: &Settings,
) -> TailUpsample {
    let (w, h) = (scene.channels.width, scene.channels.height);
    let stride = settings.tail_stride.max(1) as usize;
    let (cw, ch) = (w.div_ceil(stride), h.div_ceil(stride));
    let (image, fallback) =
        per_tail_pixel((scene, geometry, pyramid), core, kernels, settings, |(i, j, idx), taps, start| {
            // The cells' share of the coarse rings, where any cell around is on the pixel's
            // surface; else the pixel is listed to gather all its rings.
            let masses = ring_masses(taps, stride);
            let mass = masses.x;
            let mut cells = Gathered { sum: Vec3::ZERO, weight: 0.0, counted: 0.0 };
            if mass > 0.0 {
                // Cell coordinates of the pixel among the representatives' grid.
                let half = (stride / 2) as f32;
                let u = (i as f32 - half) / stride as f32;
                let v = (j as f32 - half) / stride as f32;
                let (u0, v0) = (u.floor(), v.floor());
                let (fx, fy) = (u - u0, v - v0);
                let mut colour = Vec4::ZERO;
                let mut counted = 0.0;
                let mut wsum = 0.0;
                for (di, dj, bilinear) in bilinear_corners(fx, fy) {
                    let (ci, cj) = (u0 as i64 + di, v0 as i64 + dj);
                    if bilinear <= 0.0 || ci < 0 || cj < 0 || ci >= cw as i64 || cj >= ch as i64 {
                        continue;
                    }
                    let share = coarse[cj as usize * cw + ci as usize];
                    if share.counted < 0.0 {
                        continue;
                    }
                    let mut weight = bilinear;
                    if let Some(g) = geometry {
                        let (ri, rj) = tail_representative(ci as usize, cj as usize, stride, w, h);
                        let position = scene.camera.ray_dir(ri as f32, rj as f32) * share.depth;
                        weight *= g.bilateral_to(idx, (share.depth, position, oct_decode(share.normal)), settings);
                    }
                    colour += share.colour * weight;
                    counted += share.counted * weight;
                    wsum += weight;
                }
                if wsum.is_nan() || wsum <= TAIL_UPSAMPLE_MIN_WEIGHT {
                    // No cell on its surface: listed for blur_tail_fallback.
                    return None;
                }
                let k = mass / wsum;
                cells = Gathered { sum: colour.truncate() * k, weight: colour.w * k, counted: counted * k };
            }
            let own = if masses.z > 0.0 {
                let taken = (taps, RingsTaken::Fine);
                gather_tail(scene, geometry, pyramid, src, settings, taken, (i, j, idx, core[idx]), start)
            } else {
                // The only fine rings take the core: their mass, no ring loop.
                take_core(start, core[idx], masses.y)
            };
            let all = Gathered {
                sum: own.sum + cells.sum,
                weight: own.weight + cells.weight,
                counted: own.counted + cells.counted,
            };
            Some(combine(core[idx], all))
        });
    TailUpsample { image, fallback }
}

/// The `blur_tail_fallback` pass: the pixels `blur_tail_upsample` listed, each its core
/// combined with all the rings of its tail, as `blur_tail`.
#[allow(clippy::too_many_arguments)]
pub fn blur_tail_fallback(
    scene: &Scene,
    geometry: Option<&Geometry>,
    pyramid: &TailPyramid,
    src: &[Vec4],
    core: &[Vec4],
    kernels: &[Ellipse],
    upsampled: TailUpsample,
    settings: &Settings,
) -> Vec<Vec4> {
    let c = &scene.channels;
    let (w, h) = (c.width, c.height);
    let reach = ((w * w + h * h) as f32).sqrt();
    let levels = pyramid.levels.len();
    let TailUpsample { mut image, fallback } = upsampled;
    let layer = (scene, geometry, pyramid, src);
    let mut taps = Vec::with_capacity(TAIL_TAPS * TAIL_MAX_RINGS);
    for idx in fallback {
        let m_core = taps_of(kernels, idx, (levels, reach), settings, &mut taps);
        image[idx] =
            whole_tail(layer, (idx % w, idx / w, idx), core[idx], &taps, core_share(core[idx], m_core), settings);
    }
    image
}

/// The tail's pass of one blur as the plan runs it: `blur_tail`, or with
/// `Settings::tail_stride` > 1 `blur_tail_coarse`, `blur_tail_upsample` and
/// `blur_tail_fallback`.
pub fn gather_the_tail(
    scene: &Scene,
    geometry: Option<&Geometry>,
    pyramid: &TailPyramid,
    src: &[Vec4],
    core: &[Vec4],
    kernels: &[Ellipse],
    settings: &Settings,
) -> Vec<Vec4> {
    if settings.tail_stride <= 1 {
        return blur_tail(scene, geometry, pyramid, src, core, kernels, settings);
    }
    let coarse = blur_tail_coarse(scene, geometry, pyramid, src, kernels, settings);
    let upsampled = blur_tail_upsample(scene, geometry, pyramid, src, core, kernels, &coarse, settings);
    blur_tail_fallback(scene, geometry, pyramid, src, core, kernels, upsampled, settings)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Where no cell is on any pixel's surface, every pixel with a tail is left to the
    /// fallback, which gathers all its rings: the strided tail is then the tail at every
    /// pixel, to rounding (a core-taking ring's mass is added in one sum, not tap by tap).
    /// On the scene with its cells the two differ.
    #[test]
    fn the_fallback_gathers_the_whole_tail() {
        let strided = Settings::default();
        assert!(strided.tail_stride > 1 && strided.tail_levels > 0);
        let every_pixel = Settings { tail_stride: 1, ..strided };
        let image = |scene: &Scene, s: &Settings| composite_scene(scene, s).expect("composite").layers.image;
        // Relative differences above 1e-5: (count, worst).
        let differences = |scene: &Scene| {
            let (a, b) = (image(scene, &strided), image(scene, &every_pixel));
            let relative = |(x, y): (&Vec3, &Vec3)| ((*x - *y).abs() / y.abs().max(Vec3::splat(1e-6))).max_element();
            let d: Vec<f32> = a.iter().zip(&b).map(relative).collect();
            (d.iter().filter(|e| **e > 1e-5).count(), d.iter().copied().fold(0.0f32, f32::max))
        };
        let sieve = crate::synthetic::without_tail_representatives(crate::synthetic::scene(64, 48), 4);
        let (count, worst) = differences(&sieve);
        assert!(count == 0 && worst < 4e-6, "{count} pixels differ, worst {worst}");
        let (count, worst) = differences(&crate::synthetic::scene(64, 48));
        assert!(count > 64 * 48 / 4 && worst > 1e-3, "{count} pixels differ, worst {worst}");
    }

    /// The octahedral map keeps a normal to 1e-6 on every face, the poles, the equator's
    /// seams and axes included; the zero normal stays zero.
    #[test]
    fn octahedral_normals_round_trip() {
        let mut worst = 0.0f32;
        for i in 0..=32 {
            for j in 0..=64 {
                let (theta, phi) = (std::f32::consts::PI * i as f32 / 32.0, std::f32::consts::TAU * j as f32 / 64.0);
                let n = Vec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
                worst = worst.max((oct_decode(oct_encode(n)) - n).length());
            }
        }
        for n in [Vec3::X, -Vec3::X, Vec3::Y, -Vec3::Y, Vec3::Z, -Vec3::Z] {
            worst = worst.max((oct_decode(oct_encode(n)) - n).length());
        }
        assert!(worst < 1e-6, "worst round-trip error {worst}");
        assert_eq!(oct_encode(Vec3::ZERO), Vec2::ZERO);
    }
}
