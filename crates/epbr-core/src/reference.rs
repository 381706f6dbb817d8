//! The CPU reference compositor: one function per GPU pass, with the shader's names
//! (`trace_mirror`, `footprint`, `blur_horizontal`, `blur_vertical`, `composite`), plus
//! the exact non-separable 2D convolution used as the accuracy reference. It is the
//! oracle the GPU tests compare against.
//!
//! Edge handling of the blurs: taps outside the image are skipped and the weights
//! renormalized (no clamp-to-edge smearing). Depth discontinuities: mirror-layer taps are
//! weighted by exp(−(plane distance / (tol·depth))²)·max(0, n·n′)^p, so a pixel never
//! gathers another surface's mirror radiance; sky taps get weight 0. The background layer
//! is radiance along view rays and is gathered without geometric weights.

use crate::bsdf::{clamp_cos, f0_from_metallic, mirror_direction, DiffuseModel, DIELECTRIC_F0};
use crate::kernel::{self, radius_px, weight_1d, weight_2d, Ellipse, Footprint};
use crate::lut::{LutEntry, SplitSumLut};
use crate::plan::{Pass, Plan, SceneFeatures};
use crate::scene::Scene;
use crate::settings::{CoverageFill, KernelMode, MissFallback, Settings, SsrtSettings};
use glam::{Vec2, Vec3, Vec4};
use probe::{probe_march, MarchParams, Probe, ProbeFrame, ProbePyramid};
use rayon::prelude::*;

pub mod probe;

/// Per-pixel camera-space geometry for the bilateral weights.
#[derive(Clone, Debug)]
pub struct Geometry {
    /// Position (camera space); zero where no surface.
    pub position: Vec<Vec3>,
    /// Unit normal; zero where no surface.
    pub normal: Vec<Vec3>,
    /// Distance; 0 where no surface.
    pub depth: Vec<f32>,
}

impl Geometry {
    /// Geometry of a normalized scene.
    pub fn of(scene: &Scene) -> Self {
        let c = &scene.channels;
        let position = (0..c.len())
            .map(|idx| {
                let (i, j) = (idx % c.width, idx / c.width);
                scene.camera.ray_dir(i as f32, j as f32) * c.depth[idx]
            })
            .collect();
        Self { position, normal: c.normal.clone(), depth: c.depth.clone() }
    }

    /// Plane weight exp(−(|n_c·(x − p_c)| / (tol·d_c))²) of a camera-space point `x` for
    /// centre `c`: 1 on the centre's tangent plane.
    #[inline]
    pub fn plane_weight(&self, c: usize, x: Vec3, settings: &Settings) -> f32 {
        let plane = self.normal[c].dot(x - self.position[c]).abs() / (settings.depth_tolerance * self.depth[c]);
        (-plane * plane).exp()
    }

    /// Whether tap `t` lies in front of the centre's tangent plane by more than the plane
    /// tolerance: a nearer object hiding the centre's surface there.
    #[inline]
    pub fn occludes(&self, c: usize, t: usize, settings: &Settings) -> bool {
        self.depth[t] > 0.0
            && self.normal[c].dot(self.position[t] - self.position[c]) > settings.depth_tolerance * self.depth[c]
    }

    /// Bilateral weight of tap `t` for centre `c`.
    #[inline]
    pub fn bilateral(&self, c: usize, t: usize, settings: &Settings) -> f32 {
        if self.depth[t] <= 0.0 {
            return 0.0;
        }
        let facing = self.normal[c].dot(self.normal[t]).max(0.0);
        self.plane_weight(c, self.position[t], settings) * facing.powf(settings.normal_power)
    }
}

/// Output of [`trace_mirror`].
#[derive(Clone, Debug)]
pub struct Traced {
    /// Mirror radiance: conf·hit radiance + (1−conf)·fallback.
    pub radiance: Vec<Vec3>,
    /// Travel distance of the mirror ray: the SSRT hit's, else the probe hit's; +∞ when
    /// nothing is known (escaped, or no probe distances).
    pub distance: Vec<f32>,
    /// Confidence in [0,1]: 1 for a clean hit, fading to 0 near the screen border; 0 miss.
    pub confidence: Vec<f32>,
    /// The pixel an SSRT hit landed on ([`NO_HIT`] for none): later bounces re-gather
    /// there.
    pub hit: Vec<u32>,
    /// What the ray returns where SSRT has no (or a faded) hit: the fallback chain of
    /// [`trace_mirror`].
    pub fallback: Vec<Vec3>,
    /// The GGX-prefiltered probe at the pixel's roughness, along the parallax-corrected
    /// mirror direction: fills the part of the lobe the screen has no data for. `None`
    /// without a probe or with `probe.prefilter_levels` = 1.
    pub probe_fill: Option<Vec<Vec3>>,
}

/// What mirror rays that leave the screen return for a scene: the fallback chain of
/// [`trace_mirror`], resolved.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[non_exhaustive]
pub enum MissSource {
    /// The mirror is given: nothing is traced for radiance.
    NotTraced,
    /// The radiance probe, parallax-corrected by its distance map.
    ProbeParallax,
    /// The radiance probe at infinity (no distance map, or `probe.march_steps` = 0).
    ProbeAtInfinity,
    /// The constant environment colour.
    Environment([f32; 3]),
    /// The pixel's own irradiance.
    Irradiance,
}

impl MissSource {
    /// The source `scene` uses under `settings`.
    pub fn of(scene: &Scene, settings: &Settings) -> Self {
        if scene.channels.mirror.is_some() {
            return MissSource::NotTraced;
        }
        match (&scene.probe, settings.ssrt.miss) {
            (Some(p), _) if p.distance.is_some() && settings.probe.march_steps > 0 => MissSource::ProbeParallax,
            (Some(_), _) => MissSource::ProbeAtInfinity,
            (None, MissFallback::Environment) => MissSource::Environment(settings.environment.to_array()),
            (None, _) => MissSource::Irradiance,
        }
    }

    /// One line for `epbr info`.
    pub fn describe(&self) -> String {
        match self {
            MissSource::NotTraced => "mirror given: no rays are traced for radiance".into(),
            MissSource::ProbeParallax => {
                "SSRT hit, else the radiance probe parallax-corrected by its distance map".into()
            }
            MissSource::ProbeAtInfinity => "SSRT hit, else the radiance probe at infinity".into(),
            MissSource::Environment(e) => {
                format!("SSRT hit, else the constant environment {:.3},{:.3},{:.3}", e[0], e[1], e[2])
            }
            MissSource::Irradiance => "SSRT hit, else the pixel's irradiance (no probe, no --environment)".into(),
        }
    }
}

/// [`Traced::hit`] of a pixel whose ray has no SSRT hit.
pub const NO_HIT: u32 = u32::MAX;

/// A probe ready for lookups from one camera: its frame, march parameters and (when
/// prefiltering is on) its pyramid.
#[derive(Clone, Debug)]
pub struct ProbeLookup<'a> {
    /// The probe.
    pub probe: &'a Probe,
    /// Camera space → probe space.
    pub frame: ProbeFrame,
    /// The distance-impostor march.
    pub march: MarchParams,
    /// Box mips and prefiltered levels; `None` when `probe.prefilter_levels` = 1.
    pub pyramid: Option<ProbePyramid>,
}

impl<'a> ProbeLookup<'a> {
    /// The lookup for the scene's probe (`None` without one). Builds the pyramid
    /// (`probe_downsample`, `prefilter_probe`, `irradiance_probe`) when prefiltering is on.
    pub fn new(scene: &'a Scene, settings: &Settings) -> Option<Self> {
        Self::with_pyramid(scene, settings, true)
    }

    /// As [`ProbeLookup::new`]; `pyramid` = false skips the pyramid (a trace for travel
    /// distances only reads the distance map).
    pub fn with_pyramid(scene: &'a Scene, settings: &Settings, pyramid: bool) -> Option<Self> {
        let probe = scene.probe.as_ref()?;
        let p = &settings.probe;
        let march = MarchParams {
            steps: p.march_steps,
            refine: p.refine_steps,
            max_distance: probe.max_distance(),
            start_cos: probe.texel_angle().min(std::f32::consts::PI).cos(),
            thickness: settings.ssrt.thickness,
        };
        let pyramid = (pyramid && p.prefilter_levels > 1)
            .then(|| probe::build_pyramid(probe, p.prefilter_levels, p.prefilter_samples));
        Some(Self { probe, frame: ProbeFrame::new(probe, &scene.camera), march, pyramid })
    }
}

/// The `trace_mirror` pass: screen-space ray tracing along reflect(−v, n), then the
/// fallback chain for what SSRT does not find.
///
/// Linear march in screen space with perspective-correct depth (McGuire & Mara 2014),
/// `stride_px` pixels a step, at most `max_steps`; a step whose ray depth passes behind
/// the depth buffer by less than `thickness·depth` is a hit, refined by `refine_steps`
/// bisections. Hits near the screen border fade (confidence) towards the fallback:
/// 1. with a probe, the probe along the ray, parallax-corrected by its distance map
///    ([`probe::probe_march`]), else along r at infinity;
/// 2. else the constant environment ([`MissFallback::Environment`]);
/// 3. else the pixel's irradiance ([`MissFallback::Irradiance`]).
///
/// With a probe and [`crate::settings::ProbeSettings::reshade_hits`], a hit's radiance is
/// re-shaded for the ray's direction ([`reshade_hit`]).
pub fn trace_mirror(scene: &Scene, radiance: &[Vec3], settings: &Settings, probe: Option<&ProbeLookup>) -> Traced {
    let c = &scene.channels;
    let (w, h) = (c.width, c.height);
    let max_depth = c.depth.iter().copied().fold(0.0f32, f32::max);
    let geometry = Geometry::of(scene);
    let hiz = settings.ssrt.hiz.then(|| build_hiz_from(scene, &geometry));
    let with_fill = probe.is_some_and(|p| p.pyramid.is_some());
    type Row = (Vec<Vec3>, Vec<f32>, Vec<f32>, Vec<u32>, Vec<Vec3>, Vec<Vec3>);
    let rows: Vec<Row> = (0..h)
        .into_par_iter()
        .map(|j| {
            let mut rad = vec![settings.environment; w];
            let mut dist = vec![f32::INFINITY; w];
            let mut conf = vec![0.0; w];
            let mut hits = vec![NO_HIT; w];
            let mut fallback = vec![settings.environment; w];
            let mut fill = vec![Vec3::ZERO; if with_fill { w } else { 0 }];
            for i in 0..w {
                let idx = j * w + i;
                if !c.is_surface(idx) {
                    continue;
                }
                let p = geometry.position[idx];
                let n = geometry.normal[idx];
                let v = -scene.camera.ray_dir(i as f32, j as f32);
                let r = mirror_direction(n, v).normalize_or(n);
                let (miss, miss_distance) = match probe {
                    Some(pl) => {
                        let origin = p + n * (1e-3 * (-p.z).max(1e-3));
                        let hit = probe_march(pl.probe, &pl.march, pl.frame.point(origin), pl.frame.rotation * r);
                        if let Some(pyr) = &pl.pyramid {
                            let lobe = pyr.sample_rough(hit.dir, c.roughness[idx]);
                            let predicted = pyr.irradiance.sample(pl.frame.rotation * n);
                            fill[i] = probe::normalized_fill(lobe, c.irradiance[idx], predicted);
                        }
                        (pl.probe.radiance.sample(hit.dir), hit.distance)
                    }
                    None => match settings.ssrt.miss {
                        MissFallback::Irradiance => (c.irradiance[idx], f32::INFINITY),
                        _ => (settings.environment, f32::INFINITY),
                    },
                };
                rad[i] = miss;
                dist[i] = miss_distance;
                fallback[i] = miss;
                let hit = ScreenRay::new(scene, p, n, r, max_depth, &settings.ssrt).and_then(|ray| match &hiz {
                    Some(hz) => march_hiz(scene, &geometry, hz, &ray, &settings.ssrt),
                    None => march(scene, &geometry, &ray, &settings.ssrt),
                });
                if let Some((hit_idx, t, fade)) = hit {
                    let reshade = settings.probe.reshade_hits && c.radiance.is_none();
                    let hit_radiance = match probe.filter(|_| reshade) {
                        Some(pl) => radiance[hit_idx] + reshade_hit(scene, &geometry, pl, settings, hit_idx, r),
                        None => radiance[hit_idx],
                    };
                    rad[i] = hit_radiance * fade + miss * (1.0 - fade);
                    dist[i] = t;
                    conf[i] = fade;
                    hits[i] = hit_idx as u32;
                }
            }
            (rad, dist, conf, hits, fallback, fill)
        })
        .collect();
    let mut out = Traced {
        radiance: Vec::with_capacity(w * h),
        distance: Vec::with_capacity(w * h),
        confidence: Vec::with_capacity(w * h),
        hit: Vec::with_capacity(w * h),
        fallback: Vec::with_capacity(w * h),
        probe_fill: with_fill.then(|| Vec::with_capacity(w * h)),
    };
    for (rad, dist, conf, hits, fallback, fill) in rows {
        out.radiance.extend(rad);
        out.distance.extend(dist);
        out.confidence.extend(conf);
        out.hit.extend(hits);
        out.fallback.extend(fallback);
        if let Some(f) = out.probe_fill.as_mut() {
            f.extend(fill);
        }
    }
    out
}

/// The specular term of hit pixel `q` for the view along the ray `r` that hit it:
/// (A_lut·F0 + B_lut)(n·v′, R)·P_R(d) with v′ = −r, d the probe direction found by marching
/// from the hit along reflect(−v′, n), P_R the probe prefiltered at the hit's roughness (the
/// sharp probe without a pyramid). 0 for a back-facing hit. Mirrors `reshade_hit` in
/// ssrt.wgsl.
pub fn reshade_hit(
    scene: &Scene,
    geometry: &Geometry,
    pl: &ProbeLookup,
    settings: &Settings,
    q: usize,
    r: Vec3,
) -> Vec3 {
    let c = &scene.channels;
    let n = geometry.normal[q];
    let v = -r;
    let n_dot_v = n.dot(v);
    if n_dot_v <= 0.0 {
        return Vec3::ZERO;
    }
    let roughness = c.roughness[q];
    let e = SplitSumLut::cached(settings.lut).sample(clamp_cos(n_dot_v), roughness);
    let metallic = if c.transparency[q] > 0.0 { 0.0 } else { c.metallic[q] };
    let weight = f0_from_metallic(c.albedo[q], metallic) * e.a + Vec3::splat(e.b);
    let mirrored = mirror_direction(n, v).normalize_or(n);
    let p = geometry.position[q];
    let origin = p + n * (1e-3 * (-p.z).max(1e-3));
    let hit = probe_march(pl.probe, &pl.march, pl.frame.point(origin), pl.frame.rotation * mirrored);
    let radiance = match &pl.pyramid {
        Some(pyr) => pyr.sample_rough(hit.dir, roughness),
        None => pl.probe.radiance.sample(hit.dir),
    };
    weight * radiance
}

/// The `gather_bounce` pass: the next bounce's mirror radiance from the previous
/// bounce's full composite `radiance`, at the hit pixels the trace found:
/// conf·radiance[hit] + (1 − conf)·fallback (the fallback does not change between
/// bounces).
pub fn gather_bounce(traced: &Traced, radiance: &[Vec3]) -> Vec<Vec3> {
    (0..traced.hit.len())
        .into_par_iter()
        .map(|idx| match traced.hit[idx] {
            NO_HIT => traced.radiance[idx],
            hit => {
                let conf = traced.confidence[idx];
                radiance[hit as usize] * conf + traced.fallback[idx] * (1.0 - conf)
            }
        })
        .collect()
}

/// Planar (−z) depth of the surface at pixel `idx`; 0 where no surface.
#[inline]
fn planar_depth(geometry: &Geometry, idx: usize) -> f32 {
    -geometry.position[idx].z
}

/// A hierarchical min-depth pyramid (Hi-Z) of planar depth: level 0 is the depth buffer
/// padded to powers of two (+∞ where nothing was hit and in the padding, so empty
/// pixels never block a ray), level L+1 holds the minimum of each 2×2 block of level L.
/// Power-of-two sizes keep every cell of level L exactly 2^L pixels wide, on the CPU
/// and in a GPU mip chain alike.
#[derive(Clone, Debug)]
pub struct HiZ {
    /// (width, height, minimum planar depth) per level, finest first.
    pub levels: Vec<(usize, usize, Vec<f32>)>,
}

/// The `build_hiz` pass: the min-depth pyramid SSRT's Hi-Z variant skips empty space with.
pub fn build_hiz(scene: &Scene) -> HiZ {
    build_hiz_from(scene, &Geometry::of(scene))
}

/// [`build_hiz`] from geometry already at hand.
fn build_hiz_from(scene: &Scene, g: &Geometry) -> HiZ {
    let c = &scene.channels;
    let (pw, ph) = (c.width.max(1).next_power_of_two(), c.height.max(1).next_power_of_two());
    let mut base = vec![f32::INFINITY; pw * ph];
    for j in 0..c.height {
        for i in 0..c.width {
            let idx = j * c.width + i;
            if c.is_surface(idx) {
                base[j * pw + i] = planar_depth(g, idx);
            }
        }
    }
    let mut levels = vec![(pw, ph, base)];
    while let Some((w, h, prev)) = levels.last().filter(|(w, h, _)| *w > 1 || *h > 1) {
        let (nw, nh) = (w.div_ceil(2), h.div_ceil(2));
        let mut next = vec![f32::INFINITY; nw * nh];
        for y in 0..nh {
            for x in 0..nw {
                let mut m = f32::INFINITY;
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let (px, py) = (2 * x + dx, 2 * y + dy);
                    if px < *w && py < *h {
                        m = m.min(prev[py * w + px]);
                    }
                }
                next[y * nw + x] = m;
            }
        }
        levels.push((nw, nh, next));
    }
    HiZ { levels }
}

/// A mirror ray projected to the screen.
struct ScreenRay {
    origin: Vec3,
    h0: Vec2,
    delta: Vec2,
    k0: f32,
    k1: f32,
    screen_len: f32,
}

impl ScreenRay {
    /// Project the ray from `p` (offset along `n`) along `r`, clipped to a near plane.
    fn new(scene: &Scene, p: Vec3, n: Vec3, r: Vec3, max_depth: f32, s: &SsrtSettings) -> Option<Self> {
        let cam = &scene.camera;
        let origin = p + n * (1e-3 * (-p.z).max(1e-3));
        let mut length = s.max_distance_scale * max_depth.max(1e-3);
        let near = -1e-3 * max_depth.max(1e-3);
        if origin.z + r.z * length > near {
            if r.z.abs() < 1e-12 {
                return None;
            }
            length = (near - origin.z) / r.z;
            if length <= 0.0 {
                return None;
            }
        }
        let end = origin + r * length;
        let (h0, h1) = (cam.project(origin)?, cam.project(end)?);
        let delta = Vec2::new(h1.0 - h0.0, h1.1 - h0.1);
        let screen_len = delta.length();
        (screen_len >= 1e-6).then_some(Self {
            origin,
            h0: Vec2::new(h0.0, h0.1),
            delta,
            k0: 1.0 / -origin.z,
            k1: 1.0 / -end.z,
            screen_len,
        })
    }

    /// Ray depth at parameter t (screen-linear), perspective-correct.
    #[inline]
    fn depth(&self, t: f32) -> f32 {
        1.0 / (self.k0 + (self.k1 - self.k0) * t)
    }

    /// Continuous pixel position at t.
    #[inline]
    fn at(&self, t: f32) -> Vec2 {
        self.h0 + self.delta * t
    }

    /// Pixel index at t, None off-image.
    #[inline]
    fn pixel(&self, t: f32, w: usize, h: usize) -> Option<usize> {
        let q = self.at(t);
        if q.x < 0.0 || q.y < 0.0 || q.x >= w as f32 || q.y >= h as f32 {
            return None;
        }
        Some(q.y as usize * w + q.x as usize)
    }

    /// Bisection between `lo` (in front) and `hi` (behind), then the hit's distance and
    /// border-fade confidence.
    fn refine(
        &self,
        g: &Geometry,
        (w, h): (usize, usize),
        (mut lo, mut hi): (f32, f32),
        idx: usize,
        s: &SsrtSettings,
    ) -> Option<(usize, f32, f32)> {
        for _ in 0..s.refine_steps {
            let mid = 0.5 * (lo + hi);
            let Some(mi) = self.pixel(mid, w, h) else { break };
            if g.depth[mi] > 0.0 && self.depth(mid) >= planar_depth(g, mi) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let hit = self.pixel(hi, w, h).unwrap_or(idx);
        if g.depth[hit] <= 0.0 {
            return None;
        }
        let dist = (g.position[hit] - self.origin).length();
        // Fade hits near the screen border, where the traced data ends.
        let (hx, hy) = ((hit % w) as f32, (hit / w) as f32);
        let (wf, hf) = (w as f32, h as f32);
        let border = hx.min(wf - 1.0 - hx).min(hy).min(hf - 1.0 - hy);
        let fade = (border / (0.05 * wf.min(hf)).max(1.0)).clamp(0.0, 1.0);
        Some((hit, dist, fade))
    }
}

/// Whether the ray at depth `rz` is behind the surface at `idx` by less than the thickness.
#[inline]
fn is_hit(g: &Geometry, idx: usize, rz: f32, s: &SsrtSettings) -> bool {
    let z = planar_depth(g, idx);
    g.depth[idx] > 0.0 && rz >= z && rz <= z * (1.0 + s.thickness)
}

/// March one ray linearly; returns (hit pixel, distance, confidence).
fn march(scene: &Scene, g: &Geometry, ray: &ScreenRay, s: &SsrtSettings) -> Option<(usize, f32, f32)> {
    let (w, h) = (scene.channels.width, scene.channels.height);
    let steps_needed = (ray.screen_len / s.stride_px).ceil().max(1.0);
    let steps = steps_needed.min(s.max_steps as f32) as u32;
    let dt = 1.0 / steps_needed;
    let start_idx = ray.pixel(0.0, w, h);
    let mut t_prev = 0.0f32;
    for step in 1..=steps {
        let t = (step as f32 * dt).min(1.0);
        let idx = ray.pixel(t, w, h)?;
        if Some(idx) == start_idx {
            t_prev = t;
            continue;
        }
        if is_hit(g, idx, ray.depth(t), s) {
            return ray.refine(g, (w, h), (t_prev, t), idx, s);
        }
        t_prev = t;
    }
    None
}

/// Parameter at which the ray leaves the `size`-pixel cell `cell` (> t).
#[inline]
fn cell_exit(ray: &ScreenRay, cell: (usize, usize), size: f32) -> f32 {
    let axis = |h0: f32, d: f32, c: usize| {
        if d > 0.0 {
            ((c as f32 + 1.0) * size - h0) / d
        } else if d < 0.0 {
            (c as f32 * size - h0) / d
        } else {
            f32::INFINITY
        }
    };
    axis(ray.h0.x, ray.delta.x, cell.0).min(axis(ray.h0.y, ray.delta.y, cell.1))
}

/// March one ray through the Hi-Z pyramid: a cell whose nearest surface lies behind the
/// ray's whole segment through it is skipped and the walk climbs a level; otherwise it
/// descends, and at level 0 tests the pixel as the linear march does. `max_steps`
/// bounds the iterations (each climb, descent or pixel test is one).
fn march_hiz(scene: &Scene, g: &Geometry, hiz: &HiZ, ray: &ScreenRay, s: &SsrtSettings) -> Option<(usize, f32, f32)> {
    let (w, h) = (scene.channels.width, scene.channels.height);
    let nudge = 1e-3 / ray.screen_len;
    let top = hiz.levels.len() - 1;
    let start = ray.at(0.0);
    let mut t = cell_exit(ray, (start.x.max(0.0) as usize, start.y.max(0.0) as usize), 1.0) + nudge;
    let mut level = 0usize;
    for _ in 0..s.max_steps {
        if t > 1.0 {
            return None;
        }
        let q = ray.at(t);
        if q.x < 0.0 || q.y < 0.0 || q.x >= w as f32 || q.y >= h as f32 {
            return None;
        }
        let size = (1usize << level) as f32;
        let cell = ((q.x / size) as usize, (q.y / size) as usize);
        let (lw, _, mins) = &hiz.levels[level];
        let t_exit = cell_exit(ray, cell, size).min(1.0);
        let (z_in, z_out) = (ray.depth(t), ray.depth(t_exit));
        if z_in.max(z_out) < mins[cell.1 * lw + cell.0] {
            // The whole segment is in front of everything in the cell: skip it.
            t = t_exit + nudge;
            level = (level + 1).min(top);
        } else if level > 0 {
            level -= 1;
        } else {
            let idx = cell.1 * w + cell.0;
            let z = planar_depth(g, idx);
            if g.depth[idx] > 0.0 && z_in.max(z_out) >= z && z_in.min(z_out) <= z * (1.0 + s.thickness) {
                return ray.refine(g, (w, h), (t - nudge, t_exit), idx, s);
            }
            t = t_exit + nudge;
        }
    }
    None
}

/// Travel distances for the kernels: the channels when given, else SSRT hit distances
/// (when `traced` is given), else the documented fallbacks of [`Settings`].
pub fn travel_distances(scene: &Scene, settings: &Settings, traced: Option<&Traced>) -> (Vec<f32>, Vec<f32>) {
    let c = &scene.channels;
    let max_depth = c.depth.iter().copied().fold(0.0f32, f32::max);
    let far = settings.fallback_distance_scale * max_depth;
    let mirror = match (&c.mirror_distance, traced) {
        (Some(d), _) => d.iter().map(|&x| if x.is_infinite() { f32::INFINITY } else { x }).collect(),
        (None, Some(t)) => t.distance.iter().map(|&x| if x.is_finite() { x } else { far }).collect(),
        (None, None) => vec![far; c.len()],
    };
    let background = match &c.background_distance {
        Some(d) => d
            .iter()
            .zip(&c.depth)
            .map(|(&x, &dv)| if x > 0.0 { x } else { settings.background_distance_fallback * dv })
            .collect(),
        None => c.depth.iter().map(|&dv| settings.background_distance_fallback * dv).collect(),
    };
    (mirror, background)
}

/// The `footprint` pass (see [`kernel::footprint`]).
pub fn footprint(
    scene: &Scene,
    settings: &Settings,
    mirror_distance: &[f32],
    background_distance: &[f32],
) -> Vec<Footprint> {
    kernel::footprint(scene, settings, mirror_distance, background_distance)
}

/// Weighted gather of one output pixel with coverage accounting (shared by the
/// separable and the exact kernels).
struct Gather<'a> {
    src: &'a [Vec4],
    geometry: Option<&'a Geometry>,
    fill: Option<&'a HoleFillImage>,
    settings: &'a Settings,
    centre: usize,
    /// What a filled tap contributes: mix(F, E_c, w_c) = F + (E_c − F)·w_c.
    fill_irradiance: Vec3,
    fill_irradiance_weight: f32,
    sum: Vec3,
    wsum: f32,
    wall: f32,
}

impl<'a> Gather<'a> {
    fn new(
        scene: &Scene,
        src: &'a [Vec4],
        geometry: Option<&'a Geometry>,
        fill: Option<&'a HoleFillImage>,
        settings: &'a Settings,
        centre: usize,
    ) -> Self {
        let c = &scene.channels;
        let (fill_irradiance, fill_irradiance_weight) = match fill {
            Some(_) => (c.irradiance[centre], uncovered_irradiance_weight(settings, c.roughness[centre])),
            None => (Vec3::ZERO, 0.0),
        };
        Self {
            src,
            geometry,
            fill,
            settings,
            centre,
            fill_irradiance,
            fill_irradiance_weight,
            sum: Vec3::ZERO,
            wsum: 0.0,
            wall: 0.0,
        }
    }

    /// A tap at pixel `tap` (None = off the image) with profile weight `weight`.
    #[inline]
    fn add(&mut self, tap: Option<usize>, weight: f32) {
        let Some(t) = tap else {
            if self.settings.coverage_edges {
                self.wall += weight;
            }
            return;
        };
        self.wall += weight;
        let mut w = weight * self.src[t].w;
        if let Some(g) = self.geometry {
            if t != self.centre {
                let b = g.bilateral(self.centre, t, self.settings);
                w *= b;
                // The rejected part of the tap takes the hidden surface's extrapolated
                // value where that lies on the centre's tangent plane.
                if let Some(f) = self.fill.filter(|f| f.color[t].w > 0.0 && g.occludes(self.centre, t, self.settings)) {
                    let wf = weight * (1.0 - b) * g.plane_weight(self.centre, f.position[t], self.settings);
                    let v = f.color[t].truncate();
                    self.sum += (v + (self.fill_irradiance - v) * self.fill_irradiance_weight) * wf;
                    self.wsum += wf;
                }
            }
        }
        self.sum += self.src[t].truncate() * w;
        self.wsum += w;
    }

    /// rgb = Σ w·b·a·rgb / Σ w·b·a, alpha = coverage Σ w·b·a / Σ w; None when nothing
    /// was gathered.
    fn finish(&self) -> Option<Vec4> {
        (self.wsum > 0.0).then(|| (self.sum / self.wsum).extend(self.wsum / self.wall))
    }
}

/// One separable 1D pass along `axis` (0 = x, 1 = y) with per-pixel kernels.
///
/// Alpha carries coverage: the fraction of the kernel's weight that found data on the
/// pixel's own surface. out.rgb = Σ w·b·a·rgb / Σ w·b·a, out.a = Σ w·b·a / Σ w, where w is
/// the profile, b the bilateral weight and the sums in the denominator of a run over all
/// taps the kernel asks for (off-image taps count as missing when `edges_missing`).
fn blur_axis(
    scene: &Scene,
    geometry: Option<&Geometry>,
    fill: Option<&HoleFillImage>,
    src: &[Vec4],
    kernels: &[Ellipse],
    settings: &Settings,
    axis: usize,
) -> Vec<Vec4> {
    let (w, h) = (scene.channels.width, scene.channels.height);
    let mut out = src.to_vec();
    out.par_chunks_mut(w.max(1)).enumerate().for_each(|(j, row)| {
        for (i, px) in row.iter_mut().enumerate() {
            let idx = j * w + i;
            let k = kernels[idx];
            let c = if axis == 0 { k.scale_x() } else { k.scale_y() };
            let radius = radius_px(c, settings);
            if radius < 0.5 || c <= 0.0 {
                continue;
            }
            let stride = (radius / settings.taps as f32).max(1.0);
            let n = (radius / stride).floor() as i32;
            let mut gather = Gather::new(scene, src, geometry, fill, settings, idx);
            for t in -n..=n {
                // floor(x + ½), not round(): the shader's round() is half-to-even.
                let off = (t as f32 * stride + 0.5).floor() as isize;
                let (ti, tj) = if axis == 0 { (i as isize + off, j as isize) } else { (i as isize, j as isize + off) };
                let inside = ti >= 0 && tj >= 0 && ti < w as isize && tj < h as isize;
                gather.add(
                    inside.then(|| tj as usize * w + ti as usize),
                    weight_1d(settings.kernel_shape, t as f32 * stride / c),
                );
            }
            if let Some(v) = gather.finish() {
                *px = v;
            }
        }
    });
    out
}

/// The `blur_horizontal` pass: 1D blur along x with each pixel's kernel scale √C_xx.
/// `geometry` enables the bilateral weights (mirror layer); `None` gathers freely.
pub fn blur_horizontal(
    scene: &Scene,
    geometry: Option<&Geometry>,
    fill: Option<&HoleFillImage>,
    src: &[Vec4],
    kernels: &[Ellipse],
    settings: &Settings,
) -> Vec<Vec4> {
    blur_axis(scene, geometry, fill, src, kernels, settings, 0)
}

/// The `blur_vertical` pass: 1D blur along y with each pixel's kernel scale √C_yy.
pub fn blur_vertical(
    scene: &Scene,
    geometry: Option<&Geometry>,
    fill: Option<&HoleFillImage>,
    src: &[Vec4],
    kernels: &[Ellipse],
    settings: &Settings,
) -> Vec<Vec4> {
    blur_axis(scene, geometry, fill, src, kernels, settings, 1)
}

/// The exact, oriented, non-separable 2D convolution: every pixel within the radius,
/// weight = profile(Δᵀ C⁻¹ Δ) × bilateral. The accuracy reference of the separable pair.
pub fn blur_exact_2d(
    scene: &Scene,
    geometry: Option<&Geometry>,
    fill: Option<&HoleFillImage>,
    src: &[Vec4],
    kernels: &[Ellipse],
    settings: &Settings,
) -> Vec<Vec4> {
    let (w, h) = (scene.channels.width, scene.channels.height);
    let mut out = src.to_vec();
    out.par_chunks_mut(w.max(1)).enumerate().for_each(|(j, row)| {
        for (i, px) in row.iter_mut().enumerate() {
            let idx = j * w + i;
            let k = kernels[idx];
            let rx = radius_px(k.scale_x(), settings);
            let ry = radius_px(k.scale_y(), settings);
            if rx < 0.5 && ry < 0.5 {
                continue;
            }
            let (rx, ry) = (rx.floor() as isize, ry.floor() as isize);
            let mut gather = Gather::new(scene, src, geometry, fill, settings, idx);
            for dy in -ry..=ry {
                let tj = j as isize + dy;
                for dx in -rx..=rx {
                    let ti = i as isize + dx;
                    let inside = ti >= 0 && tj >= 0 && ti < w as isize && tj < h as isize;
                    let q = k.mahalanobis2(Vec2::new(dx as f32, dy as f32));
                    gather.add(inside.then(|| tj as usize * w + ti as usize), weight_2d(settings.kernel_shape, q));
                }
            }
            if let Some(v) = gather.finish() {
                *px = v;
            }
        }
    });
    out
}

/// One level of the farther-surface pyramid of [`fill_pull`].
#[derive(Clone, Debug)]
pub struct FillLevel {
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// rgb = mean mirror radiance of the cell's farthest surface, a = the fraction of the
    /// cell it covers (0 = no surface).
    pub color: Vec<Vec4>,
    /// Mean camera-space position of that surface.
    pub position: Vec<Vec3>,
    /// Its mean unit normal.
    pub normal: Vec<Vec3>,
}

/// The farther-surface pyramid: level ℓ (ℓ = 1…L, `levels[ℓ−1]`) has cells of 2^ℓ pixels
/// over the image padded to powers of two (padding = no surface), as the GPU's mip chain.
#[derive(Clone, Debug)]
pub struct FillPyramid {
    /// Levels 1…L.
    pub levels: Vec<FillLevel>,
}

/// Output of [`fill_push`]: per pixel, the estimate of a surface hidden behind it.
#[derive(Clone, Debug)]
pub struct HoleFillImage {
    /// rgb = extrapolated mirror radiance of the hidden surface, a = 1 where one was
    /// found, 0 else.
    pub color: Vec<Vec4>,
    /// Its camera-space position at this pixel.
    pub position: Vec<Vec3>,
}

/// Number of pyramid levels above the image: log₂ of the padded extent, at most
/// ⌈log₂ max_radius_px⌉ + 1, at least 1. A fill at pixel q is only gathered by pixels
/// within a kernel radius of q, so the hidden surface's visible part lies within
/// `max_radius_px` of it: cells of twice that size bring in nothing a blur can use.
pub fn fill_levels(width: usize, height: usize, settings: &Settings) -> usize {
    let p = width.max(height).max(1).next_power_of_two();
    let reach = settings.max_radius_px.max(1.0).log2().ceil() as usize + 1;
    (p.trailing_zeros() as usize).min(reach).max(1)
}

/// Merge up to four children (colour with coverage, position, normal) into one cell:
/// keep the farthest child's surface f and the children on its tangent plane, weighted
/// by coverage × exp(−(|n_f·(x_k − x_f)| / (tol·d_f))²)·max(0, n_f·n_k)^p (the blur's
/// bilateral weight), coverage = Σ weights / 4. Mirrors `merge` in hole_fill.wgsl.
fn merge(children: &[(Vec4, Vec3, Vec3)], settings: &Settings) -> (Vec4, Vec3, Vec3) {
    let mut far: Option<usize> = None;
    for (k, c) in children.iter().enumerate() {
        if c.0.w > 0.0 && far.is_none_or(|f| c.1.length() > children[f].1.length()) {
            far = Some(k);
        }
    }
    let Some(f) = far else { return (Vec4::ZERO, Vec3::ZERO, Vec3::ZERO) };
    let (xf, nf) = (children[f].1, children[f].2);
    let tol = settings.depth_tolerance * xf.length();
    let (mut rgb, mut pos, mut nrm, mut wsum) = (Vec3::ZERO, Vec3::ZERO, Vec3::ZERO, 0.0);
    for c in children.iter().filter(|c| c.0.w > 0.0) {
        let plane = nf.dot(c.1 - xf).abs() / tol;
        let w = c.0.w * (-plane * plane).exp() * nf.dot(c.2).max(0.0).powf(settings.normal_power);
        rgb += c.0.truncate() * w;
        pos += c.1 * w;
        nrm += c.2 * w;
        wsum += w;
    }
    // wsum ≥ the far child's own coverage > 0.
    (((rgb / wsum).extend(wsum / 4.0)), pos / wsum, nrm.normalize_or(nf))
}

/// The `fill_pull` pass (one GPU dispatch per level): build the farther-surface pyramid of
/// the mirror layer. Level 1 merges 2×2 pixels (sky pixels have no surface), each further
/// level 2×2 cells of the one below, by `merge`: a cell keeps the farthest surface among
/// its children, so a nearer occluder gives way to the surface it hides.
pub fn fill_pull(scene: &Scene, geometry: &Geometry, mirror: &[Vec3], settings: &Settings) -> FillPyramid {
    let c = &scene.channels;
    let (w, h) = (c.width, c.height);
    let levels = fill_levels(w, h, settings);
    let (pw, ph) = (w.max(1).next_power_of_two(), h.max(1).next_power_of_two());
    let mut out: Vec<FillLevel> = Vec::with_capacity(levels);
    for l in 1..=levels {
        let (lw, lh) = ((pw >> l).max(1), (ph >> l).max(1));
        let cells: Vec<(Vec4, Vec3, Vec3)> = (0..lw * lh)
            .into_par_iter()
            .map(|cell| {
                let (ci, cj) = (cell % lw, cell / lw);
                let mut children = Vec::with_capacity(4);
                for (a, b) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let (i, j) = (2 * ci + a, 2 * cj + b);
                    if l == 1 {
                        if i < w && j < h {
                            let idx = j * w + i;
                            let cover = if geometry.depth[idx] > 0.0 { 1.0 } else { 0.0 };
                            children.push((mirror[idx].extend(cover), geometry.position[idx], geometry.normal[idx]));
                        }
                    } else {
                        let below = &out[l - 2];
                        if i < below.width && j < below.height {
                            let k = j * below.width + i;
                            children.push((below.color[k], below.position[k], below.normal[k]));
                        }
                    }
                }
                merge(&children, settings)
            })
            .collect();
        out.push(FillLevel {
            width: lw,
            height: lh,
            color: cells.iter().map(|c| c.0).collect(),
            position: cells.iter().map(|c| c.1).collect(),
            normal: cells.iter().map(|c| c.2).collect(),
        });
    }
    FillPyramid { levels: out }
}

/// The `fill_push` pass: for every surface pixel, walk the pyramid from the finest level
/// up and take the first level whose bilinear neighbourhood holds a surface this pixel
/// hides: a cell whose tangent plane (mean position x_c, normal n_c) meets the pixel's
/// view ray r at t = n_c·x_c / n_c·r > d·(1 + `ssrt.thickness`). The fill is the
/// coverage- and bilinear-weighted mean of those cells' colour and of the points r·t on
/// their planes. Sky pixels and pixels that hide nothing get coverage 0.
pub fn fill_push(scene: &Scene, pyramid: &FillPyramid, settings: &Settings) -> HoleFillImage {
    let c = &scene.channels;
    let w = c.width;
    let px: Vec<(Vec4, Vec3)> = (0..c.len())
        .into_par_iter()
        .map(|idx| {
            let d = c.depth[idx];
            if d <= 0.0 {
                return (Vec4::ZERO, Vec3::ZERO);
            }
            let (i, j) = ((idx % w) as f32, (idx / w) as f32);
            let ray = scene.camera.ray_dir(i, j);
            let behind = d * (1.0 + settings.ssrt.thickness);
            for (k, level) in pyramid.levels.iter().enumerate() {
                let scale = (1u32 << (k + 1)) as f32;
                let (u, v) = ((i + 0.5) / scale - 0.5, (j + 0.5) / scale - 0.5);
                let (x0, y0) = (u.floor(), v.floor());
                let (fx, fy) = (u - x0, v - y0);
                let (mut rgb, mut t_sum, mut wsum) = (Vec3::ZERO, 0.0, 0.0);
                for (dx, dy, bw) in
                    [(0, 0, (1.0 - fx) * (1.0 - fy)), (1, 0, fx * (1.0 - fy)), (0, 1, (1.0 - fx) * fy), (1, 1, fx * fy)]
                {
                    let cx = (x0 as i64 + dx).clamp(0, level.width as i64 - 1) as usize;
                    let cy = (y0 as i64 + dy).clamp(0, level.height as i64 - 1) as usize;
                    let cell = cy * level.width + cx;
                    let col = level.color[cell];
                    let n = level.normal[cell];
                    let facing = n.dot(ray);
                    if col.w <= 0.0 || facing > -crate::bsdf::COS_MIN {
                        continue;
                    }
                    let t = n.dot(level.position[cell]) / facing;
                    if t > behind && t.is_finite() {
                        let a = bw * col.w;
                        rgb += col.truncate() * a;
                        t_sum += t * a;
                        wsum += a;
                    }
                }
                if wsum > 0.0 {
                    return ((rgb / wsum).extend(1.0), ray * (t_sum / wsum));
                }
            }
            (Vec4::ZERO, Vec3::ZERO)
        })
        .collect();
    HoleFillImage { color: px.iter().map(|p| p.0).collect(), position: px.iter().map(|p| p.1).collect() }
}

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
/// [`CoverageFill::Renormalize`].
pub fn fill_uncovered(scene: &Scene, blurred: &[Vec4], settings: &Settings, probe_fill: Option<&[Vec3]>) -> Vec<Vec3> {
    let c = &scene.channels;
    let renormalize = settings.coverage_fill == CoverageFill::Renormalize;
    blurred
        .iter()
        .enumerate()
        .map(|(idx, v)| {
            let a = v.w.clamp(0.0, 1.0);
            let (target, weight) = match probe_fill {
                Some(f) if !renormalize => (f[idx], 1.0),
                _ => (c.irradiance[idx], uncovered_irradiance_weight(settings, c.roughness[idx])),
            };
            v.truncate() + (target - v.truncate()) * ((1.0 - a) * weight)
        })
        .collect()
}

/// Apply the configured kernel (separable pair or exact 2D).
pub fn convolve(
    scene: &Scene,
    geometry: Option<&Geometry>,
    fill: Option<&HoleFillImage>,
    src: &[Vec4],
    kernels: &[Ellipse],
    settings: &Settings,
) -> Vec<Vec4> {
    match settings.kernel_mode {
        // Vertical first: the second pass gathers along rows, where kernels vary least
        // (depth and hence footprint change mostly with the image row on floors and
        // walls), so its inputs were blurred with nearly the centre pixel's own kernel.
        KernelMode::Separable => {
            let tmp = blur_vertical(scene, geometry, fill, src, kernels, settings);
            blur_horizontal(scene, geometry, fill, &tmp, kernels, settings)
        }
        KernelMode::Exact2d => blur_exact_2d(scene, geometry, fill, src, kernels, settings),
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

/// The `estimate_radiance` pass: SSRT's first-bounce radiance when the folder has none —
/// the composite without its specular term, with the background unblurred:
/// (1−T)(1−M)·A·E·B_d + T·W_t·A_bg·A + emission, and the background (else the
/// environment) where nothing was hit. Transparent pixels must carry what shows through them, or a mirror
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
            let (i, j) = (idx % c.width, idx / c.width);
            let v = -scene.camera.ray_dir(i as f32, j as f32);
            let n_dot_v = clamp_cos(c.normal[idx].dot(v));
            let e = lut.sample(n_dot_v, c.roughness[idx]);
            diffuse_term(scene, settings, idx, &e)
                + transmission_term(scene, lut, settings, idx, n_dot_v, &e, background)
                + scene.emission(idx)
        })
        .collect()
}

/// T·W_t·A·background for pixel `idx`, W_t capped by 1 − E_s: what is not reflected
/// passes, at most (the transmission lobe may be narrower than the reflection lobe).
#[inline]
/// `e` is the table entry at the pixel's (n·v, roughness).
fn transmission_term(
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
    let reflected = e.a * DIELECTRIC_F0 + e.b;
    let wt = lut
        .transmittance(n_dot_v, settings.transmission_lobe.lobe_roughness(r), settings.thin_slab)
        .min((1.0 - reflected).max(0.0));
    background * c.albedo[idx] * (t * wt)
}

/// (1−T)(1−M)·A·E·B_d for pixel `idx`; `e` is the table entry at its (n·v, roughness).
#[inline]
fn diffuse_term(scene: &Scene, settings: &Settings, idx: usize, e: &LutEntry) -> Vec3 {
    let c = &scene.channels;
    let t = c.transparency[idx];
    let m = if t > 0.0 { 0.0 } else { c.metallic[idx] };
    let mut factor = match settings.diffuse {
        DiffuseModel::Burley => e.burley,
        _ => 1.0,
    };
    if settings.diffuse_energy_conservation {
        factor *= (1.0 - (e.a * DIELECTRIC_F0 + e.b)).max(0.0);
    }
    c.albedo[idx] * c.irradiance[idx] * ((1.0 - t) * (1.0 - m) * factor)
}

/// The `composite` pass: I = diffuse + specular + transmission + emission; pixels without
/// a surface show the background (else the environment).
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
            let (i, j) = (idx % c.width, idx / c.width);
            let v = -scene.camera.ray_dir(i as f32, j as f32);
            let n_dot_v = clamp_cos(c.normal[idx].dot(v));
            let t = c.transparency[idx];
            let m = if t > 0.0 { 0.0 } else { c.metallic[idx] };
            let a = c.albedo[idx];
            let r = c.roughness[idx];
            let e = lut.sample(n_dot_v, r);
            let diffuse = diffuse_term(scene, settings, idx, &e);
            let f0 = f0_from_metallic(a, m);
            let specular = (f0 * e.a + Vec3::splat(e.b)) * mirror[idx];
            let transmission = transmission_term(scene, lut, settings, idx, n_dot_v, &e, background[idx]);
            [diffuse + specular + transmission + scene.emission(idx), diffuse, specular, transmission]
        })
        .collect();
    let pick = |k: usize| px.iter().map(|p| p[k]).collect::<Vec<_>>();
    Layers { image: pick(0), diffuse: pick(1), specular: pick(2), transmission: pick(3) }
}

/// Everything a full CPU composite produced.
#[derive(Clone, Debug)]
pub struct Output {
    /// The image and layers.
    pub layers: Layers,
    /// The plan that was run.
    pub plan: Plan,
    /// Mirror radiance before blurring (given or traced).
    pub mirror: Vec<Vec3>,
    /// SSRT result, when traced.
    pub traced: Option<Traced>,
}

/// Composite a scene on the CPU, running only the passes its [`Plan`] schedules.
pub fn composite_scene(scene: &Scene, settings: &Settings) -> crate::Result<Output> {
    settings.validate()?;
    let c = &scene.channels;
    let lut = SplitSumLut::cached(settings.lut);
    let plan = Plan::new(SceneFeatures::of_scene(scene), settings);
    let geometry = Geometry::of(scene);
    // A radiance trace reads the probe; a distance-only trace only its distance map.
    let f = &plan.features;
    let reads_probe = plan.trace_radiance || (plan.trace_distance_only && f.probe_distance_given);
    let probe = if reads_probe { ProbeLookup::with_pyramid(scene, settings, plan.trace_radiance) } else { None };
    let traced = if plan.trace_radiance || plan.trace_distance_only {
        let radiance = match &c.radiance {
            Some(r) => r.clone(),
            None => estimate_radiance(scene, &lut, settings),
        };
        Some(trace_mirror(scene, &radiance, settings, probe.as_ref()))
    } else {
        None
    };
    let mut mirror = match (&c.mirror, &traced) {
        (Some(m), _) => m.clone(),
        (None, Some(t)) => t.radiance.clone(),
        (None, None) => vec![settings.environment; c.len()],
    };
    let background_src = match (&c.background, &c.radiance) {
        (Some(b), _) => b.clone(),
        (None, Some(r)) => r.clone(),
        (None, None) => vec![settings.environment; c.len()],
    };
    let (dm, db) = travel_distances(scene, settings, traced.as_ref());
    let fp =
        if plan.blur_mirror || plan.background_blurs > 0 { footprint(scene, settings, &dm, &db) } else { Vec::new() };
    let probe_fill = traced.as_ref().filter(|_| plan.trace_radiance).and_then(|t| t.probe_fill.as_deref());
    let blur_mirror = |mirror: &[Vec3]| {
        if !plan.blur_mirror {
            return mirror.to_vec();
        }
        let k: Vec<Ellipse> = fp.iter().map(|f| f.mirror).collect();
        let src: Vec<Vec4> = mirror.iter().map(|m| m.extend(1.0)).collect();
        let fill = plan
            .runs(Pass::FillPush)
            .then(|| fill_push(scene, &fill_pull(scene, &geometry, mirror, settings), settings));
        let blurred = convolve(scene, Some(&geometry), fill.as_ref(), &src, &k, settings);
        fill_uncovered(scene, &blurred, settings, probe_fill)
    };
    let mut blurred_background = background_src;
    if plan.background_blurs > 0 {
        let k: Vec<Ellipse> = fp.iter().map(|f| f.background).collect();
        let free = Settings { coverage_fill: CoverageFill::Renormalize, coverage_edges: false, ..*settings };
        for _ in 0..plan.background_blurs {
            let src: Vec<Vec4> = blurred_background.iter().map(|m| m.extend(1.0)).collect();
            blurred_background = convolve(scene, None, None, &src, &k, &free).iter().map(|v| v.truncate()).collect();
        }
    }
    let mut layers = composite(scene, &lut, settings, &blur_mirror(&mirror), &blurred_background);
    if let Some(t) = traced.as_ref().filter(|_| plan.trace_radiance) {
        for _ in 1..plan.bounces {
            mirror = gather_bounce(t, &layers.image);
            layers = composite(scene, &lut, settings, &blur_mirror(&mirror), &blurred_background);
        }
    }
    Ok(Output { layers, plan, mirror, traced })
}
