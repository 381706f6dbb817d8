//! Channel buffers, their normalization to camera space, and the input-sanitizing rule.
//!
//! The seam for channel producers is [`ChannelSource`]: the EXR folder reader implements
//! it today; a glTF rasterizer will implement it later and nothing downstream changes.

use crate::camera::{Camera, DepthKind, NormalSpace};
use crate::error::Result;
use crate::probe::{equirect_uv, Probe};
pub use crate::sanitize::{sanitize_distance, sanitize_radiance, sanitize_unit, DISTANCE_ESCAPE, RADIANCE_MAX};
use glam::{Mat3, Vec3};
use std::f32::consts::PI;

/// All channels of one frame, at image resolution, row-major from the top row.
///
/// After [`Channels::normalize`]: normals are unit camera-space vectors (or zero where no
/// surface was hit), depth is Euclidean distance (0 = no surface), every value is finite
/// and in range, and distances are ≥ 0 with `f32::INFINITY` for "escaped".
#[derive(Clone, Debug, Default)]
pub struct Channels {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Base colour A, [0, 1].
    pub albedo: Vec<Vec3>,
    /// Shading normal N.
    pub normal: Vec<Vec3>,
    /// Depth D (see [`DepthKind`] before normalization; distance after).
    pub depth: Vec<f32>,
    /// Perceptual roughness R, [0, 1].
    pub roughness: Vec<f32>,
    /// Metallic M, [0, 1].
    pub metallic: Vec<f32>,
    /// Transparency T, [0, 1].
    pub transparency: Vec<f32>,
    /// Diffuse irradiance E, scaled so diffuse = A·E (radiance units).
    pub irradiance: Vec<Vec3>,
    /// Mirror reflectance A_mr: radiance along reflect(−v, n). `None` → traced.
    pub mirror: Option<Vec<Vec3>>,
    /// Background radiance A_bg (scene without transparent objects).
    pub background: Option<Vec<Vec3>>,
    /// Distance from the hit to the next surface along the mirror direction.
    pub mirror_distance: Option<Vec<f32>>,
    /// Distance from glass to the next opaque surface along the view ray.
    pub background_distance: Option<Vec<f32>>,
    /// Radiance image SSRT traces over (else the composited opaque layer).
    pub radiance: Option<Vec<Vec3>>,
    /// Emitted radiance at the first hit (lights in view): added to the image and to what
    /// SSRT traces.
    pub emission: Option<Vec<Vec3>>,
    /// Fraction of the pixel a surface covers, [0, 1] (silhouettes against the sky); the
    /// other channels then hold the surface's own values, and the pixel composites to
    /// coverage·surface + (1 − coverage)·what shows where nothing is hit. `None`: 1.
    pub coverage: Option<Vec<f32>>,
}

/// What sanitizing changed, per channel: values that were NaN or ±Inf.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct SanitizeReport {
    /// (channel name, count of non-finite values replaced).
    pub non_finite: Vec<(&'static str, u64)>,
    /// (channel name, count of finite values outside the channel's range, clamped into
    /// it: factors to [0, 1], radiance to [0, 1e30]).
    pub out_of_range: Vec<(&'static str, u64)>,
    /// Pixels that are not surfaces (depth 0/non-finite or zero normal).
    pub sky_pixels: u64,
}

impl SanitizeReport {
    /// Total non-finite values replaced.
    pub fn total_non_finite(&self) -> u64 {
        self.non_finite.iter().map(|(_, n)| n).sum()
    }
}

fn count_non_finite_f(v: &[f32]) -> u64 {
    v.iter().filter(|x| !x.is_finite()).count() as u64
}

fn count_non_finite_v(v: &[Vec3]) -> u64 {
    v.iter().filter(|x| !x.is_finite()).count() as u64
}

impl Channels {
    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    /// True for a 0×0 frame.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A constant-material frame of `width`×`height` facing the camera (tests, examples).
    pub fn uniform(width: usize, height: usize, albedo: Vec3, roughness: f32, depth: f32) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            albedo: vec![albedo; n],
            normal: vec![Vec3::Z; n],
            depth: vec![depth; n],
            roughness: vec![roughness; n],
            metallic: vec![0.0; n],
            transparency: vec![0.0; n],
            irradiance: vec![Vec3::ONE; n],
            mirror: Some(vec![Vec3::ONE; n]),
            background: None,
            mirror_distance: None,
            background_distance: None,
            radiance: None,
            emission: None,
            coverage: None,
        }
    }

    /// True where a surface was hit.
    #[inline]
    pub fn is_surface(&self, idx: usize) -> bool {
        self.depth[idx] > 0.0 && self.normal[idx] != Vec3::ZERO
    }

    /// Bring the channels to the canonical form (camera-space unit normals, Euclidean
    /// depth, finite in-range values) and count what the sanitizing rule replaced.
    ///
    /// The rule: NaN → 0 everywhere; factors clamp to [0, 1]; radiance clamps to
    /// [0, 1e30]; a pixel whose depth is ≤ 0 or non-finite, or whose normal is non-finite
    /// or shorter than 1e-6, is "no surface" (depth 0, normal 0) and shows what lies
    /// behind; distances follow [`sanitize_distance`]. `camera` is updated to say the
    /// channels are now camera-space normals and distance depth.
    pub fn normalize(&mut self, camera: &mut Camera) -> SanitizeReport {
        let mut report = SanitizeReport::default();
        let mut note = |name: &'static str, n: u64| {
            if n > 0 {
                report.non_finite.push((name, n));
            }
        };
        note("albedo", count_non_finite_v(&self.albedo));
        note("normal", count_non_finite_v(&self.normal));
        note("depth", self.depth.iter().filter(|x| x.is_nan() || **x == f32::NEG_INFINITY).count() as u64);
        note("roughness", count_non_finite_f(&self.roughness));
        note("metallic", count_non_finite_f(&self.metallic));
        note("transparency", count_non_finite_f(&self.transparency));
        note("irradiance", count_non_finite_v(&self.irradiance));
        if let Some(m) = &self.mirror {
            note("mirror", count_non_finite_v(m));
        }
        if let Some(b) = &self.background {
            note("background", count_non_finite_v(b));
        }
        if let Some(r) = &self.radiance {
            note("radiance", count_non_finite_v(r));
        }
        if let Some(e) = &self.emission {
            note("emission", count_non_finite_v(e));
        }
        if let Some(c) = &self.coverage {
            note("coverage", count_non_finite_f(c));
        }
        if let Some(d) = &self.mirror_distance {
            note("mirror_distance", d.iter().filter(|x| x.is_nan()).count() as u64);
        }
        if let Some(d) = &self.background_distance {
            note("background_distance", d.iter().filter(|x| x.is_nan()).count() as u64);
        }
        let factor_out = |x: f32| x.is_finite() && !(0.0..=1.0).contains(&x);
        let radiance_out = |x: f32| x.is_finite() && !(0.0..=RADIANCE_MAX).contains(&x);
        let count3 = |v: &[Vec3], out: &dyn Fn(f32) -> bool| {
            v.iter().map(|p| p.to_array().iter().filter(|c| out(**c)).count() as u64).sum::<u64>()
        };
        let count1 = |v: &[f32]| v.iter().filter(|x| factor_out(**x)).count() as u64;
        let mut clamped = |name: &'static str, n: u64| {
            if n > 0 {
                report.out_of_range.push((name, n));
            }
        };
        clamped("albedo", count3(&self.albedo, &factor_out));
        clamped("roughness", count1(&self.roughness));
        clamped("metallic", count1(&self.metallic));
        clamped("transparency", count1(&self.transparency));
        if let Some(c) = &self.coverage {
            clamped("coverage", count1(c));
        }
        clamped("irradiance", count3(&self.irradiance, &radiance_out));
        for (name, img) in [
            ("mirror", &self.mirror),
            ("background", &self.background),
            ("radiance", &self.radiance),
            ("emission", &self.emission),
        ] {
            if let Some(v) = img {
                clamped(name, count3(v, &radiance_out));
            }
        }

        let unit3 = |v: Vec3| Vec3::new(sanitize_unit(v.x), sanitize_unit(v.y), sanitize_unit(v.z));
        let rad3 = |v: Vec3| Vec3::new(sanitize_radiance(v.x), sanitize_radiance(v.y), sanitize_radiance(v.z));
        self.albedo.iter_mut().for_each(|a| *a = unit3(*a));
        for x in self.roughness.iter_mut().chain(self.metallic.iter_mut()).chain(self.transparency.iter_mut()) {
            *x = sanitize_unit(*x);
        }
        if let Some(c) = &mut self.coverage {
            c.iter_mut().for_each(|x| *x = sanitize_unit(*x));
        }
        self.irradiance.iter_mut().for_each(|e| *e = rad3(*e));
        for img in
            [&mut self.mirror, &mut self.background, &mut self.radiance, &mut self.emission].into_iter().flatten()
        {
            img.iter_mut().for_each(|e| *e = rad3(*e));
        }
        for d in [&mut self.mirror_distance, &mut self.background_distance].into_iter().flatten() {
            d.iter_mut().for_each(|x| *x = sanitize_distance(*x));
        }

        let to_camera = camera.world_to_camera_rotation();
        let (w, h) = (self.width, self.height);
        for j in 0..h {
            for i in 0..w {
                let idx = j * w + i;
                let ray = camera.ray_dir(i as f32, j as f32);
                let mut d = self.depth[idx];
                if d.is_finite() && d > 0.0 && camera.depth == DepthKind::Z {
                    d /= (-ray.z).max(1e-6);
                }
                let mut n = self.normal[idx];
                if camera.normal_space == NormalSpace::World {
                    n = to_camera * n;
                }
                let len = n.length();
                let surface = d.is_finite() && d > 0.0 && len.is_finite() && len > 1e-6;
                if surface {
                    self.depth[idx] = d;
                    self.normal[idx] = n / len;
                } else {
                    self.depth[idx] = 0.0;
                    self.normal[idx] = Vec3::ZERO;
                    report.sky_pixels += 1;
                }
            }
        }
        camera.normal_space = NormalSpace::Camera;
        camera.depth = DepthKind::Distance;
        report
    }

    /// Zero-based index of pixel (i, j).
    #[inline]
    pub fn index(&self, i: usize, j: usize) -> usize {
        j * self.width + i
    }
}

/// A frame ready to composite: camera plus normalized channels.
#[derive(Clone, Debug)]
pub struct Scene {
    /// The camera (after normalization: camera-space normals, distance depth).
    pub camera: Camera,
    /// The channels.
    pub channels: Channels,
    /// The radiance probe for rays that leave the screen (`environment.*`), if any.
    pub probe: Option<Probe>,
}

impl Scene {
    /// Normalize `channels` for `camera` and wrap them (no probe).
    pub fn new(mut camera: Camera, mut channels: Channels) -> (Self, SanitizeReport) {
        let report = channels.normalize(&mut camera);
        (Self { camera, channels, probe: None }, report)
    }

    /// The same scene with a radiance probe.
    pub fn with_probe(mut self, probe: Probe) -> Self {
        self.probe = Some(probe);
        self
    }

    /// Emitted radiance at pixel `idx` (0 without an emission channel).
    #[inline]
    pub fn emission(&self, idx: usize) -> Vec3 {
        self.channels.emission.as_ref().map_or(Vec3::ZERO, |e| e[idx])
    }
}

/// Where one channel came from.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct ChannelOrigin {
    /// Canonical channel name (`albedo`, `normal`...).
    pub channel: &'static str,
    /// Where it was read ("scene/basecolor.exr"), or how it was defaulted.
    pub origin: String,
    /// True when no file provided it and a documented default was used.
    pub defaulted: bool,
}

/// What a [`ChannelSource`] produced, with the provenance of every channel.
#[derive(Clone, Debug)]
pub struct LoadedScene {
    /// The normalized scene.
    pub scene: Scene,
    /// Per-channel provenance.
    pub origins: Vec<ChannelOrigin>,
    /// What sanitizing replaced.
    pub sanitized: SanitizeReport,
}

/// Options every channel source honours.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// Refuse images with more pixels than this before allocating, and files whose
    /// channels hold more than 16 values per allowed pixel (every channel of a file is
    /// decoded). Default 2²⁶ (67 M pixels, 8192×8192; at most 4 GiB of decoded f32 a file).
    pub max_pixels: u64,
    /// Refuse NaN/Inf input instead of sanitizing it.
    pub strict: bool,
    /// The camera file; `None`: `camera.json` beside the channels (in the folder, or beside
    /// the multi-layer EXR). Conventions are never guessed without one.
    pub camera: Option<std::path::PathBuf>,
    /// The Blender view layer to read from a multilayer EXR; `None`: the one that holds
    /// the ePBR passes (a file with two such layers is refused rather than guessed).
    pub view_layer: Option<String>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self { max_pixels: 1 << 26, strict: false, camera: None, view_layer: None }
    }
}

/// The seam between channel producers (EXR folders today, a glTF rasterizer later) and
/// everything downstream.
pub trait ChannelSource {
    /// A human-readable name for messages ("folder scenes/hall").
    fn describe(&self) -> String;
    /// Produce the normalized scene.
    fn load(&self, options: &LoadOptions) -> Result<LoadedScene>;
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
pub fn sky_probe(scene: &Scene, fill: Option<Vec3>) -> Option<Probe> {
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
