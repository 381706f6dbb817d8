//! The screen-space filter K: the GGX lobe D(h)·|ωi·n| mapped to pixels.
//!
//! # The footprint
//! A reflected ray whose direction deviates by δ from the mirror direction r lands, after
//! travelling d_m, a transverse d_m·δ from where the mirror ray lands. A neighbouring
//! pixel Δ away shows the mirror ray of a surface point shifted by d_v·(dr₀/dΔ) (dr₀: the
//! planar-mirror part) with a direction shifted by dr/dΔ (which includes the surface's
//! curvature through the normal buffer). It lands at d_v·dr₀/dΔ + d_m·dr/dΔ. Equating:
//! the lobe seen in screen space is the direction-space lobe pulled back through the
//! Jacobian J = dr/dΔ + (d_v/d_m)·dr₀/dΔ (radians per pixel).
//!
//! * Planar mirror: |J| = (1/f)(1 + d_v/d_m), so a lobe of angular width δ covers
//!   f·δ·d_m/(d_v + d_m) pixels: contact-hardening near contact, f·δ for the far field.
//! * A convex mirror's dr/dΔ is larger (the normal turns from pixel to pixel), so the
//!   same lobe covers fewer pixels: spheres are not overblurred.
//!
//! In direction space the GGX lobe is an ellipse: a microfacet slope s (in units of α)
//! turns the reflected ray by 2α·s in the plane of incidence and 2α·(n·v)·s across it
//! (first order), so S = diag((2α)², (2α·n·v)²): at grazing view the footprint stretches
//! along the plane of incidence by 1/(n·v). The screen-space scale matrix is
//! C = (Jᵀ S⁻¹ J + I/c_max²)⁻¹ (px²); the regularizer caps the kernel at
//! c_max = max_radius/radius_scale where J is singular.
//!
//! Transmission through the thin slab is the mirrored lobe around the straight-through
//! direction −v: no curvature term (a zero-thickness slab does not deflect), travel
//! distance d_b to the background.

use crate::bsdf::{alpha_from_roughness, clamp_cos, mirror_direction};
use crate::scene::Scene;
use crate::settings::{KernelShape, SeparableProfile, Settings};
use glam::{Vec2, Vec3};
use rayon::prelude::*;

/// Scale κ of the Gaussian profile in units of the lobe scale c (median match to GGX).
pub const GAUSSIAN_KAPPA: f32 = 0.849_321_8;

/// A symmetric 2×2 scale matrix C (px²) of one pixel's kernel.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Ellipse {
    /// C_xx, px².
    pub xx: f32,
    /// C_xy, px².
    pub xy: f32,
    /// C_yy, px².
    pub yy: f32,
}

impl Ellipse {
    /// A point kernel (no blur).
    pub const POINT: Ellipse = Ellipse { xx: 0.0, xy: 0.0, yy: 0.0 };

    /// Scale along x for the separable pass, √C_xx (px).
    pub fn scale_x(&self) -> f32 {
        self.xx.max(0.0).sqrt()
    }
    /// Scale along y, √C_yy (px).
    pub fn scale_y(&self) -> f32 {
        self.yy.max(0.0).sqrt()
    }
    /// Squared Mahalanobis radius q = Δᵀ C⁻¹ Δ; infinite for a point kernel off-centre.
    pub fn mahalanobis2(&self, d: Vec2) -> f32 {
        let det = self.xx * self.yy - self.xy * self.xy;
        if det <= 1e-12 {
            // Degenerate: fall back to the axis scales.
            let qx = if self.xx > 1e-12 {
                d.x * d.x / self.xx
            } else if d.x != 0.0 {
                f32::INFINITY
            } else {
                0.0
            };
            let qy = if self.yy > 1e-12 {
                d.y * d.y / self.yy
            } else if d.y != 0.0 {
                f32::INFINITY
            } else {
                0.0
            };
            return qx + qy;
        }
        (self.yy * d.x * d.x - 2.0 * self.xy * d.x * d.y + self.xx * d.y * d.y) / det
    }
    /// The ellipse of two successive convolutions with this kernel (Gaussian: 2C).
    pub fn doubled(&self) -> Ellipse {
        Ellipse { xx: 2.0 * self.xx, xy: 2.0 * self.xy, yy: 2.0 * self.yy }
    }
}

/// 2D kernel weight at squared Mahalanobis radius q.
#[inline]
pub fn weight_2d(shape: KernelShape, q: f32) -> f32 {
    match shape {
        KernelShape::Gaussian => (-q / (2.0 * GAUSSIAN_KAPPA * GAUSSIAN_KAPPA)).exp(),
        KernelShape::Ggx => {
            let t = 1.0 / (1.0 + q);
            t * t
        }
    }
}

/// The scale of [`SeparableProfile::PeakMatched`]'s 1D profile in units of the lobe scale
/// c: √π/2. The GGX marginal at scale β·c peaks at 1/(2β·c); the product of two peaks at
/// 1/(4β²·c_x·c_y), which is the 2D profile's 1/(π·c_x·c_y) at β = √π/2.
pub const PEAK_MATCHED_PROFILE_SCALE: f32 = 0.886_226_9;

/// The separable passes' profile scale in units of c for these settings: β of
/// [`SeparableProfile::PeakMatched`] with the GGX profile, else 1.
#[inline]
pub fn separable_profile_scale(settings: &Settings) -> f32 {
    match (settings.kernel_shape, settings.separable_profile) {
        (KernelShape::Ggx, SeparableProfile::PeakMatched) => PEAK_MATCHED_PROFILE_SCALE,
        _ => 1.0,
    }
}

/// 1D (marginal) kernel weight at offset x/c = `u`.
#[inline]
pub fn weight_1d(shape: KernelShape, u: f32) -> f32 {
    let u2 = u * u;
    match shape {
        KernelShape::Gaussian => (-u2 / (2.0 * GAUSSIAN_KAPPA * GAUSSIAN_KAPPA)).exp(),
        KernelShape::Ggx => {
            let t = 1.0 / (1.0 + u2);
            t * t.sqrt()
        }
    }
}

/// Kernel radius in pixels along an axis of scale `c`.
#[inline]
pub fn radius_px(c: f32, settings: &Settings) -> f32 {
    (settings.radius_scale * c).min(settings.core_max_radius_px())
}

/// Per-pixel kernels for the mirror (reflection) and background (transmission) layers.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Footprint {
    /// Kernel of the reflection lobe.
    pub mirror: Ellipse,
    /// Kernel of one transmission blur.
    pub background: Ellipse,
}

/// Pull a direction-space lobe back to screen space: C = (Jᵀ S⁻¹ J + I/c_max²)⁻¹.
///
/// `dir` is the lobe's centre direction, `n` the normal (fixes the plane of incidence),
/// `jx`, `jy` the Jacobian columns (rad/px), `alpha` the GGX α, `n_dot_v` the cosine.
pub fn pull_back(dir: Vec3, n: Vec3, jx: Vec3, jy: Vec3, alpha: f32, n_dot_v: f32, c_max: f32) -> Ellipse {
    let mut t_par = n - n.dot(dir) * dir;
    if t_par.length_squared() < 1e-12 {
        // Normal incidence: the lobe is round, any tangent will do.
        t_par = dir.any_orthonormal_vector();
    }
    let t_par = t_par.normalize();
    let t_perp = dir.cross(t_par);
    let s_par = 2.0 * alpha;
    let s_perp = (2.0 * alpha * clamp_cos(n_dot_v)).max(1e-12);
    // Rows of S^{-1/2} J.
    let a = Vec2::new(t_par.dot(jx), t_par.dot(jy)) / s_par;
    let b = Vec2::new(t_perp.dot(jx), t_perp.dot(jy)) / s_perp;
    let reg = 1.0 / (c_max * c_max);
    let m_xx = a.x * a.x + b.x * b.x + reg;
    let m_xy = a.x * a.y + b.x * b.y;
    let m_yy = a.y * a.y + b.y * b.y + reg;
    // det(a·aᵀ + b·bᵀ + reg·I) without the cancellation of m_xx·m_yy − m_xy² (at grazing
    // n·v, b ≫ a and that difference is rounding noise).
    let cross = a.x * b.y - a.y * b.x;
    let det = cross * cross + reg * (a.length_squared() + b.length_squared()) + reg * reg;
    if !(det.is_finite() && det > 0.0) {
        return Ellipse::POINT;
    }
    Ellipse { xx: m_yy / det, xy: -m_xy / det, yy: m_xx / det }
}

/// Camera-space geometry of one pixel (None where no surface).
#[inline]
fn position(scene: &Scene, i: usize, j: usize) -> Option<(Vec3, Vec3)> {
    let c = &scene.channels;
    let idx = c.index(i, j);
    c.is_surface(idx).then(|| (scene.camera.ray_dir(i as f32, j as f32) * c.depth[idx], c.normal[idx]))
}

/// Whether a neighbour continues the same smooth surface (for normal derivatives).
#[inline]
fn same_surface(p: Vec3, n: Vec3, q: Vec3, m: Vec3, depth: f32) -> bool {
    n.dot(m) > 0.7 && n.dot(q - p).abs() < 0.05 * depth
}

/// Derivative of the mirror direction along one screen axis from neighbours on the
/// same surface; `None` if neither neighbour qualifies.
fn mirror_derivative(scene: &Scene, i: usize, j: usize, axis: usize, p: Vec3, n: Vec3, depth: f32) -> Option<Vec3> {
    let (w, h) = (scene.channels.width as isize, scene.channels.height as isize);
    let neighbour = |o: isize| -> Option<Vec3> {
        let (ii, jj) = if axis == 0 { (i as isize + o, j as isize) } else { (i as isize, j as isize + o) };
        if ii < 0 || jj < 0 || ii >= w || jj >= h {
            return None;
        }
        let (q, m) = position(scene, ii as usize, jj as usize)?;
        if !same_surface(p, n, q, m, depth) {
            return None;
        }
        let v = -scene.camera.ray_dir(ii as f32, jj as f32);
        Some(mirror_direction(m, v))
    };
    match (neighbour(-1), neighbour(1)) {
        (Some(a), Some(b)) => Some((b - a) * 0.5),
        (None, Some(b)) => Some(b - mirror_direction(n, -scene.camera.ray_dir(i as f32, j as f32))),
        (Some(a), None) => Some(mirror_direction(n, -scene.camera.ray_dir(i as f32, j as f32)) - a),
        (None, None) => None,
    }
}

/// The `footprint` pass: per-pixel kernels from roughness, n·v, the normal buffer's
/// curvature, view depth, travel distances and the camera's focal length.
///
/// `mirror_distance` and `background_distance` are per-pixel travel distances (may be
/// +∞); see [`crate::reference::travel_distances`] for where they come from.
pub fn footprint(
    scene: &Scene,
    settings: &Settings,
    mirror_distance: &[f32],
    background_distance: &[f32],
) -> Vec<Footprint> {
    let c = &scene.channels;
    let (w, h) = (c.width, c.height);
    let c_max = settings.footprint_max_px(w, h) / settings.radius_scale;
    let mut out = vec![Footprint::default(); w * h];
    out.par_chunks_mut(w.max(1)).enumerate().for_each(|(j, row)| {
        for (i, fp) in row.iter_mut().enumerate() {
            let idx = j * w + i;
            let Some((p, n)) = position(scene, i, j) else { continue };
            let d_v = c.depth[idx];
            let ray = scene.camera.ray_dir(i as f32, j as f32);
            let v = -ray;
            let n_dot_v = clamp_cos(n.dot(v));
            // dv/dΔ from the camera (exact, per axis).
            let dvx =
                -(scene.camera.ray_dir(i as f32 + 0.5, j as f32) - scene.camera.ray_dir(i as f32 - 0.5, j as f32));
            let dvy =
                -(scene.camera.ray_dir(i as f32, j as f32 + 0.5) - scene.camera.ray_dir(i as f32, j as f32 - 0.5));
            let refl = |x: Vec3| x - 2.0 * x.dot(n) * n;
            let r = mirror_direction(n, v).normalize_or(n);
            let planar_x = -refl(dvx);
            let planar_y = -refl(dvy);
            let drx = mirror_derivative(scene, i, j, 0, p, n, d_v).unwrap_or(planar_x);
            let dry = mirror_derivative(scene, i, j, 1, p, n, d_v).unwrap_or(planar_y);
            let roughness = c.roughness[idx];
            let alpha = alpha_from_roughness(roughness);
            let parallax = |d: f32| if d.is_infinite() { 0.0 } else { d_v / d.max(1e-4 * d_v).max(1e-12) };
            let pm = parallax(mirror_distance[idx]);
            fp.mirror = pull_back(r, n, drx + planar_x * pm, dry + planar_y * pm, alpha, n_dot_v, c_max);
            if c.transparency[idx] > 0.0 {
                let alpha_t = alpha_from_roughness(settings.transmission_lobe.lobe_roughness(roughness));
                let pb = 1.0 + parallax(background_distance[idx]);
                fp.background = pull_back(ray, n, -dvx * pb, -dvy * pb, alpha_t, n_dot_v, c_max);
            }
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use crate::scene::Channels;

    fn plane_scene(w: usize, h: usize, roughness: f32, depth: f32, fov_deg: f32) -> Scene {
        let ch = Channels::uniform(w, h, Vec3::splat(0.5), roughness, depth);
        Scene::new(Camera::looking_down_z(w, h, fov_deg), ch).0
    }

    #[test]
    fn planar_footprint_follows_distance_and_focal_length() {
        let scene = plane_scene(33, 33, 0.5, 2.0, 40.0);
        let s = Settings { max_radius_px: 1024.0, ..Settings::default() };
        let f = scene.camera.focal_px();
        let alpha = 0.25;
        for &dm in &[f32::INFINITY, 2.0, 0.5] {
            let fp = footprint(&scene, &s, &vec![dm; 33 * 33], &vec![1.0; 33 * 33]);
            let c = fp[16 * 33 + 16].mirror;
            let expect = if dm.is_infinite() { f * 2.0 * alpha } else { f * 2.0 * alpha * dm / (2.0 + dm) };
            assert!((c.scale_x() / expect - 1.0).abs() < 0.02, "dm {dm}: {} vs {expect}", c.scale_x());
            assert!((c.scale_y() / expect - 1.0).abs() < 0.02);
        }
    }

    #[test]
    fn grazing_view_stretches_along_plane_of_incidence() {
        // A floor seen at grazing angle: normal tilted towards +y (screen up).
        let (w, h) = (9, 9);
        let mut ch = Channels::uniform(w, h, Vec3::splat(0.5), 0.3, 2.0);
        let n = Vec3::new(0.0, 0.95, 0.312).normalize();
        ch.normal = vec![n; w * h];
        let scene = Scene::new(Camera::looking_down_z(w, h, 10.0), ch).0;
        let s = Settings { max_radius_px: 1024.0, ..Settings::default() };
        let fp = footprint(&scene, &s, &vec![f32::INFINITY; w * h], &vec![1.0; w * h]);
        let c = fp[4 * w + 4].mirror;
        let ratio = c.scale_y() / c.scale_x();
        let nv = n.dot(Vec3::Z);
        assert!((ratio * nv - 1.0).abs() < 0.05, "ratio {ratio}, 1/nv {}", 1.0 / nv);
    }

    #[test]
    fn convex_mirror_shrinks_footprint() {
        // A sphere of radius 1 at distance 4 filling the frame versus a plane.
        let (w, h) = (41, 41);
        let cam = Camera::looking_down_z(w, h, 30.0);
        let centre = Vec3::new(0.0, 0.0, -4.0);
        let mut ch = Channels::uniform(w, h, Vec3::splat(0.5), 0.4, 1.0);
        for j in 0..h {
            for i in 0..w {
                let d = cam.ray_dir(i as f32, j as f32);
                let b = d.dot(centre);
                let disc = b * b - (centre.length_squared() - 1.0);
                let idx = j * w + i;
                if disc > 0.0 {
                    let t = b - disc.sqrt();
                    ch.depth[idx] = t;
                    ch.normal[idx] = (d * t - centre).normalize();
                } else {
                    ch.depth[idx] = 0.0;
                }
            }
        }
        let sphere = Scene::new(cam, ch).0;
        let plane = plane_scene(w, h, 0.4, 3.0, 30.0);
        let inf = vec![f32::INFINITY; w * h];
        let s = Settings { max_radius_px: 1024.0, ..Settings::default() };
        let a = footprint(&sphere, &s, &inf, &inf)[20 * w + 20].mirror.scale_x();
        let b = footprint(&plane, &s, &inf, &inf)[20 * w + 20].mirror.scale_x();
        // dr/dΔ at the sphere's centre is (1 + 2·d_v/R)/f = 7/f versus 1/f.
        assert!((b / a - 7.0).abs() < 0.5, "plane {b} sphere {a}");
    }

    #[test]
    fn kernel_weights_are_finite_and_monotone() {
        for shape in [KernelShape::Gaussian, KernelShape::Ggx] {
            let mut last = f32::INFINITY;
            for k in 0..100 {
                let q = k as f32 * 0.3;
                let w = weight_2d(shape, q);
                assert!(w.is_finite() && w <= last && w >= 0.0);
                last = w;
                assert!(weight_1d(shape, q).is_finite());
            }
            assert_eq!(weight_2d(shape, f32::INFINITY), 0.0);
        }
        assert_eq!(Ellipse::POINT.mahalanobis2(Vec2::ZERO), 0.0);
        assert!(Ellipse::POINT.mahalanobis2(Vec2::X).is_infinite());
    }
}
