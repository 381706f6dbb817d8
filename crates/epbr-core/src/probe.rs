//! The radiance probe an engine's reflection probe holds: an equirect radiance image
//! captured at `position`, optionally with the distance from `position` to the first
//! surface in every direction; its frame relative to the camera, and the pyramids the
//! compositor builds from it (built by `reference::probe`, the twin of `probe.wgsl`).
//!
//! Layout, in the probe's own frame (`to_world` columns are its local axes in world
//! space): a local direction l maps to u = 0.5 + atan2(l.x, −l.z)/(2π), v = acos(l.y)/π,
//! texel (i, j) covering [i/W, (i+1)/W) × [j/H, (j+1)/H), row 0 at +y. Cube probes use the
//! Vulkan/wgpu face convention ([`cube_texel_dir`], [`cube_face_uv`]).

use crate::camera::Camera;
use crate::sanitize::{sanitize_distance, sanitize_radiance};
use glam::{Mat3, Vec3};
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

/// (u, v) ∈ [0, 1]² of a local direction (need not be unit).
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
    /// A ray that ends hidden returns the far side of the silhouette it went behind, else
    /// the nearer surface at its first rejected crossing ([`crate::settings::HiddenRay`]).
    pub far_side: bool,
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
    /// The march ended hidden behind a surface the probe sees and never came out: `dir`
    /// is then what [`crate::settings::HiddenRay`] says (read by the harness's
    /// attribution; the shader returns the same direction and distance).
    pub hidden: bool,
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

/// Half march steps a hidden ray's far side is looked for back from its crossing
/// ([`crate::settings::HiddenRay::FarSide`]): the crossing lies within one step of the
/// step before it, so two half steps reach that step.
pub const FAR_SIDE_HALF_STEPS: u32 = 2;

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

/// The cube face and (u, v) ∈ [0, 1]² a direction reads (major axis, Vulkan's table).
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
