//! CPU twin of `shaders/ssrt.wgsl`: `trace_mirror` (linear and Hi-Z marches, the
//! fallback chain, re-shaded hits), `build_hiz`, `gather_bounce`.

use super::*;

/// Output of [`trace_mirror`].
#[derive(Clone, Debug)]
pub struct Traced {
    /// Mirror radiance: conf·hit radiance + (1−conf)·fallback.
    pub radiance: Vec<Vec3>,
    /// Travel distance of the mirror ray: the SSRT hit's, else the probe hit's; +∞ when
    /// nothing is known (escaped, or no probe distances).
    pub distance: Vec<f32>,
    /// Confidence in [0, 1]: 1 for a clean hit, fading to 0 near the screen border; 0 miss.
    pub confidence: Vec<f32>,
    /// The pixel an SSRT hit landed on ([`NO_HIT`] for none): later bounces re-gather
    /// there.
    pub hit: Vec<u32>,
    /// Where in the image the ray met the surface of its hit: continuous pixel coordinates
    /// (pixel centres at +0.5); (−1, −1) without a hit.
    pub hit_position: Vec<Vec2>,
    /// What the ray returns where SSRT has no (or a faded) hit: the fallback chain of
    /// [`trace_mirror`]. With a probe, a full-confidence hit (whose fallback has weight 0)
    /// is not marched for it and holds the environment colour.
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
    /// Box mips and prefiltered levels; `None` without [`Plan::probe_fill`].
    pub pyramid: Option<ProbePyramid>,
    /// Hits are re-shaded for the ray's view from the probe ([`Plan::reshade_hits`]).
    pub reshade: bool,
    /// The dielectric Fresnel re-shaded hits reflect with ([`Settings::fresnel`]).
    pub fresnel: crate::settings::Fresnel,
}

impl<'a> ProbeLookup<'a> {
    /// The lookup for the scene's probe (`None` without one) as a radiance trace of the
    /// scene reads it, whether or not its mirror is given ([`ProbeLookup::for_plan`]).
    pub fn new(scene: &'a Scene, settings: &Settings) -> Option<Self> {
        let traced = SceneFeatures { mirror_given: false, ..SceneFeatures::of_scene(scene) };
        Self::for_plan(scene, settings, &Plan::new(traced, settings))
    }

    /// The lookup for the scene's probe as `plan` reads it: the pyramid
    /// (`probe_downsample`, `prefilter_probe`, `irradiance_probe`) only with
    /// [`Plan::probe_fill`] (a trace for travel distances only reads the distance map),
    /// re-shaded hits with [`Plan::reshade_hits`].
    pub fn for_plan(scene: &'a Scene, settings: &Settings, plan: &Plan) -> Option<Self> {
        let probe = scene.probe.as_ref()?;
        let p = &settings.probe;
        let march = MarchParams {
            steps: p.march_steps,
            refine: p.refine_steps,
            max_distance: probe.max_distance(),
            start_cos: probe.texel_angle().min(std::f32::consts::PI).cos(),
            thickness: settings.ssrt.thickness,
            far_side: p.hidden_rays == crate::settings::HiddenRay::FarSide,
        };
        let pyramid = plan.probe_fill.then(|| probe::build_pyramid(probe, p.prefilter_levels, p.prefilter_samples));
        Some(Self {
            probe,
            frame: ProbeFrame::new(probe, &scene.camera),
            march,
            pyramid,
            reshade: plan.reshade_hits,
            fresnel: settings.fresnel,
        })
    }

    /// The parallax march of a camera-space ray from surface point `p` (normal `n`, offset
    /// off the surface as every traced ray is) along `r`.
    pub fn march_from(&self, p: Vec3, n: Vec3, r: Vec3) -> crate::probe::ProbeHit {
        probe_march(self.probe, &self.march, self.frame.point(ray_origin(p, n)), self.frame.rotation * r)
    }
}

/// Where a ray leaving surface point `p` with normal `n` starts: 1e-3 of its planar depth
/// off the surface, so it does not hit its own pixel. Mirrors `ray_origin` in ssrt.wgsl.
#[inline]
pub fn ray_origin(p: Vec3, n: Vec3) -> Vec3 {
    p + n * (1e-3 * (-p.z).max(1e-3))
}

/// The `trace_mirror` pass: screen-space ray tracing along reflect(−v, n), then the
/// fallback chain for what SSRT does not find.
///
/// Linear march in screen space with perspective-correct depth (McGuire & Mara 2014),
/// `stride_px` pixels a step, at most `max_steps`; a step whose ray depth passes behind
/// the depth buffer by less than `thickness·depth` is a hit (so is a deeper one over the
/// surface the previous step was in front of, and, with [`BackFaceHit::MirroredNormal`], a
/// ray leaving a surface from behind: see `march`), refined by `refine_steps` bisections;
/// with [`SsrtSettings::tangent_planes`] each pixel is compared as its tangent plane. A hit
/// reads the radiance as [`SsrtSettings::hit_filter`] says ([`hit_radiance`]). Hits near
/// the screen border fade (confidence) towards the fallback:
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
    let reshade = probe.filter(|p| p.reshade);
    let lut = SplitSumLut::cached(settings.lut);
    type Row = (Vec<Vec3>, Vec<f32>, Vec<f32>, Vec<u32>, Vec<Vec2>, Vec<Vec3>, Vec<Vec3>);
    let rows: Vec<Row> = (0..h)
        .into_par_iter()
        .map(|j| {
            let mut rad = vec![settings.environment; w];
            let mut dist = vec![f32::INFINITY; w];
            let mut conf = vec![0.0; w];
            let mut hits = vec![NO_HIT; w];
            let mut hit_at = vec![Vec2::splat(-1.0); w];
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
                let hit = ScreenRay::new(scene, p, n, r, max_depth, &settings.ssrt).and_then(|ray| match &hiz {
                    Some(hz) => march_hiz(scene, &geometry, hz, &ray, &settings.ssrt),
                    None => march(scene, &geometry, &ray, &settings.ssrt),
                });
                // The fallback is read only where the hit is missing or faded, the fill
                // everywhere: march the probe only then.
                let faded = hit.as_ref().is_none_or(|h| h.fade < 1.0);
                let probe_hit = probe.filter(|_| faded || with_fill).map(|pl| (pl, pl.march_from(p, n, r)));
                if let Some((pl, ph)) = &probe_hit {
                    if let Some(pyr) = &pl.pyramid {
                        let lobe = pyr.sample_rough(ph.dir, c.roughness[idx]);
                        let predicted = pyr.irradiance.sample(pl.frame.rotation * n);
                        fill[i] = probe::normalized_fill(lobe, c.irradiance[idx], predicted);
                    }
                }
                let (miss, miss_distance) = match (probe, &probe_hit) {
                    (Some(_), Some((pl, ph))) if faded => (pl.probe.radiance.sample(ph.dir), ph.distance),
                    // A full-confidence hit: the fallback has weight 0.
                    (Some(_), _) => (settings.environment, f32::INFINITY),
                    (None, _) => match settings.ssrt.miss {
                        MissFallback::Irradiance => (c.irradiance[idx], f32::INFINITY),
                        _ => (settings.environment, f32::INFINITY),
                    },
                };
                rad[i] = miss;
                dist[i] = miss_distance;
                fallback[i] = miss;
                if let Some(ScreenHit { pixel, distance, fade, at }) = hit {
                    let met = hit_radiance(scene, &geometry, radiance, pixel, at, &settings.ssrt);
                    let hit_radiance = match reshade {
                        Some(pl) => met + reshade_hit(scene, &geometry, pl, &lut, pixel, r),
                        None => met,
                    };
                    rad[i] = hit_radiance * fade + miss * (1.0 - fade);
                    dist[i] = distance;
                    conf[i] = fade;
                    hits[i] = pixel as u32;
                    hit_at[i] = at;
                }
            }
            (rad, dist, conf, hits, hit_at, fallback, fill)
        })
        .collect();
    let mut out = Traced {
        radiance: Vec::with_capacity(w * h),
        distance: Vec::with_capacity(w * h),
        confidence: Vec::with_capacity(w * h),
        hit: Vec::with_capacity(w * h),
        hit_position: Vec::with_capacity(w * h),
        fallback: Vec::with_capacity(w * h),
        probe_fill: with_fill.then(|| Vec::with_capacity(w * h)),
    };
    for (rad, dist, conf, hits, hit_at, fallback, fill) in rows {
        out.radiance.extend(rad);
        out.distance.extend(dist);
        out.confidence.extend(conf);
        out.hit.extend(hits);
        out.hit_position.extend(hit_at);
        out.fallback.extend(fallback);
        if let Some(f) = out.probe_fill.as_mut() {
            f.extend(fill);
        }
    }
    out
}

/// A given mirror's travel distances, one ray per 2×2 cell ([`DistanceResolution::Half`]).
///
/// [`DistanceResolution::Half`]: crate::settings::DistanceResolution::Half
#[derive(Clone, Debug, PartialEq)]
pub struct DistanceCells {
    /// Cells per row, ⌈width / 2⌉.
    pub width: usize,
    /// Rows of cells, ⌈height / 2⌉.
    pub height: usize,
    /// Per cell: its ray's travel distance (+∞ where nothing was found).
    pub distance: Vec<f32>,
    /// Per cell: the depth of the pixel that cast its ray (0: the cell holds no surface).
    pub depth: Vec<f32>,
}

/// The pixel that casts cell (ci, cj)'s ray: the cell's first surface pixel in row order.
pub fn cell_pixel(scene: &Scene, ci: usize, cj: usize) -> Option<usize> {
    let c = &scene.channels;
    [(0, 0), (1, 0), (0, 1), (1, 1)]
        .into_iter()
        .map(|(dx, dy)| (2 * ci + dx, 2 * cj + dy))
        .filter(|&(x, y)| x < c.width && y < c.height)
        .map(|(x, y)| y * c.width + x)
        .find(|&idx| c.is_surface(idx))
}

/// The `trace_distance_cells` pass: [`trace_mirror`]'s linear march for travel distances
/// only, from each 2×2 cell's [`cell_pixel`]; a ray that finds nothing takes the probe's
/// distance along it where a probe is read, else +∞. Pixels take a cell's distance in
/// `footprint` ([`crate::reference::footprint::cell_distance`]).
pub fn trace_distance_cells(scene: &Scene, settings: &Settings, probe: Option<&ProbeLookup>) -> DistanceCells {
    let c = &scene.channels;
    let (width, height) = (c.width.div_ceil(2), c.height.div_ceil(2));
    let max_depth = c.depth.iter().copied().fold(0.0f32, f32::max);
    let geometry = Geometry::of(scene);
    let cells: Vec<(f32, f32)> = (0..width * height)
        .into_par_iter()
        .map(|k| {
            let Some(idx) = cell_pixel(scene, k % width, k / width) else {
                return (f32::INFINITY, 0.0);
            };
            let (p, n) = (geometry.position[idx], geometry.normal[idx]);
            let v = -scene.camera.ray_dir((idx % c.width) as f32, (idx / c.width) as f32);
            let r = mirror_direction(n, v).normalize_or(n);
            let hit = ScreenRay::new(scene, p, n, r, max_depth, &settings.ssrt)
                .and_then(|ray| march(scene, &geometry, &ray, &settings.ssrt));
            let distance = match (hit, probe) {
                (Some(hit), _) => hit.distance,
                (None, Some(pl)) => pl.march_from(p, n, r).distance,
                (None, None) => f32::INFINITY,
            };
            (distance, c.depth[idx])
        })
        .collect();
    let (distance, depth) = cells.into_iter().unzip();
    DistanceCells { width, height, distance, depth }
}

/// The specular term of hit pixel `q` for the view along the ray `r` that hit it:
/// W(n·v′, R)·P_R(d) with v′ = −r, W the specular weight
/// ([`crate::lut::LutEntry::specular_weight`]), d the probe direction found by marching
/// from the hit along reflect(−v′, n), P_R the probe prefiltered at the hit's roughness
/// (the sharp probe without a pyramid). A hit facing away from the ray is re-shaded as
/// the object's back ([`back_normal`]). Mirrors `reshade_hit` in ssrt.wgsl.
pub fn reshade_hit(scene: &Scene, geometry: &Geometry, pl: &ProbeLookup, lut: &SplitSumLut, q: usize, r: Vec3) -> Vec3 {
    let c = &scene.channels;
    let v = -r;
    let n = back_normal(geometry.normal[q], geometry.position[q], v);
    let n_dot_v = n.dot(v);
    let roughness = c.roughness[q];
    let e = lut.sample(clamp_cos(n_dot_v), roughness);
    let metallic = if c.transparency[q] > 0.0 { 0.0 } else { c.metallic[q] };
    let weight = e.specular_weight(c.albedo[q], metallic, pl.fresnel);
    let mirrored = mirror_direction(n, v).normalize_or(n);
    let hit = pl.march_from(geometry.position[q], n, mirrored);
    let radiance = match &pl.pyramid {
        Some(pyr) => pyr.sample_rough(hit.dir, roughness),
        None => pl.probe.radiance.sample(hit.dir),
    };
    weight * radiance
}

/// The normal a hit at camera-space point `p` with normal `n` is shaded with for the view
/// `v` (towards where the ray came from): `n` where it faces `v`; else the back of the
/// object the ray met behind its visible front, estimated as `n` mirrored across the plane
/// normal to the camera's view of `p` (n − 2(n·v_c)v_c, v_c = −p/|p|: a sphere's back
/// behind each of its pixels, seen from afar); `v` itself if that still faces away.
/// Mirrors `back_normal` in ssrt.wgsl.
#[inline]
pub fn back_normal(n: Vec3, p: Vec3, v: Vec3) -> Vec3 {
    if n.dot(v) > 0.0 {
        return n;
    }
    let vc = (-p).normalize_or(Vec3::Z);
    let back = (n - 2.0 * n.dot(vc) * vc).normalize_or(v);
    if back.dot(v) > 0.0 {
        back
    } else {
        v
    }
}

/// The `build_hiz` pass: the min-depth pyramid SSRT's Hi-Z variant skips empty space with.
pub fn build_hiz(scene: &Scene) -> HiZ {
    build_hiz_from(scene, &Geometry::of(scene))
}

/// Planar (−z) depth of the surface at pixel `idx`; 0 where no surface.
#[inline]
fn planar_depth(geometry: &Geometry, idx: usize) -> f32 {
    -geometry.position[idx].z
}

/// Planar depth of pixel `idx`'s surface at the continuous pixel position `q` (inside the
/// pixel): its tangent plane's ([`plane_depth`]) with [`SsrtSettings::tangent_planes`],
/// else the pixel's one depth. Mirrors `surface_depth` in ssrt.wgsl.
#[inline]
fn surface_depth(camera: &Camera, g: &Geometry, idx: usize, q: Vec2, s: &SsrtSettings) -> f32 {
    if s.tangent_planes {
        plane_depth(camera, g, idx, q)
    } else {
        planar_depth(g, idx)
    }
}

/// Planar depth at the continuous pixel position `q` of pixel `idx`'s tangent plane: where
/// the camera ray through `q` meets it, if within a factor 2 of the pixel's depth, else the
/// pixel's depth. Mirrors `plane_depth` in ssrt.wgsl.
#[inline]
fn plane_depth(camera: &Camera, g: &Geometry, idx: usize, q: Vec2) -> f32 {
    let z = planar_depth(g, idx);
    let (p, n) = (g.position[idx], g.normal[idx]);
    // The camera ray through q, scaled to planar depth 1.
    let ray = camera.ray_dir(q.x - 0.5, q.y - 0.5);
    let along = n.dot(ray / -ray.z);
    let on_plane = n.dot(p) / along;
    if along.abs() > 1e-6 && on_plane > 0.5 * z && on_plane < 2.0 * z {
        on_plane
    } else {
        z
    }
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

/// The `gather_bounce` pass: the next bounce's mirror radiance from the previous
/// bounce's full composite `radiance`, at the hits the trace found (read as
/// [`SsrtSettings::hit_filter`] says): conf·radiance(hit) + (1 − conf)·fallback (the
/// fallback does not change between bounces).
pub fn gather_bounce(
    scene: &Scene,
    geometry: &Geometry,
    traced: &Traced,
    radiance: &[Vec3],
    settings: &Settings,
) -> Vec<Vec3> {
    (0..traced.hit.len())
        .into_par_iter()
        .map(|idx| match traced.hit[idx] {
            NO_HIT => traced.radiance[idx],
            hit => {
                let conf = traced.confidence[idx];
                let at = traced.hit_position[idx];
                let met = hit_radiance(scene, geometry, radiance, hit as usize, at, &settings.ssrt);
                met * conf + traced.fallback[idx] * (1.0 - conf)
            }
        })
        .collect()
}

/// The radiance an SSRT hit on pixel `pixel` reads where the ray met it (`at`, continuous
/// pixel coordinates): [`HitFilter::Bilinear`] over the 2×2 pixels around `at` that lie on
/// the hit's tangent plane within [`SsrtSettings::thickness`] of its depth, renormalized;
/// else the pixel's own. Mirrors `hit_radiance` in ssrt.wgsl.
pub fn hit_radiance(scene: &Scene, g: &Geometry, radiance: &[Vec3], pixel: usize, at: Vec2, s: &SsrtSettings) -> Vec3 {
    if s.hit_filter != HitFilter::Bilinear {
        return radiance[pixel];
    }
    let (w, h) = (scene.channels.width as i64, scene.channels.height as i64);
    let q = at - Vec2::splat(0.5);
    let (x0, y0) = (q.x.floor(), q.y.floor());
    let (fx, fy) = (q.x - x0, q.y - y0);
    let (p, n) = (g.position[pixel], g.normal[pixel]);
    let tolerance = s.thickness * planar_depth(g, pixel);
    let (mut sum, mut weight) = (Vec3::ZERO, 0.0f32);
    for (dx, dy, wt) in
        [(0, 0, (1.0 - fx) * (1.0 - fy)), (1, 0, fx * (1.0 - fy)), (0, 1, (1.0 - fx) * fy), (1, 1, fx * fy)]
    {
        let (x, y) = (x0 as i64 + dx, y0 as i64 + dy);
        if x < 0 || y < 0 || x >= w || y >= h {
            continue;
        }
        let k = (y * w + x) as usize;
        if g.depth[k] <= 0.0 || n.dot(g.position[k] - p).abs() > tolerance {
            continue;
        }
        sum += radiance[k] * wt;
        weight += wt;
    }
    if weight > 0.0 {
        sum / weight
    } else {
        radiance[pixel]
    }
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

/// Where a march met a surface.
struct ScreenHit {
    /// The pixel it hit.
    pixel: usize,
    /// Travel distance from the ray's origin to the pixel's surface point.
    distance: f32,
    /// Confidence: 1, fading to 0 at the screen border.
    fade: f32,
    /// Where it crossed the surface, in continuous pixel coordinates.
    at: Vec2,
}

/// A mirror ray projected to the screen.
struct ScreenRay {
    origin: Vec3,
    dir: Vec3,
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
        let origin = ray_origin(p, n);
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
            dir: r,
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

    /// Bisection between the parameters `front` (the ray in front of the depth buffer) and
    /// `behind` (behind it; past `front` for a ray entering a surface, before it for one
    /// leaving a surface from behind), then the hit (the pixel at `behind`), its distance
    /// and border-fade confidence.
    fn refine(
        &self,
        camera: &Camera,
        g: &Geometry,
        (w, h): (usize, usize),
        (mut front, mut behind): (f32, f32),
        idx: usize,
        s: &SsrtSettings,
    ) -> Option<ScreenHit> {
        for _ in 0..s.refine_steps {
            let mid = 0.5 * (front + behind);
            let Some(mi) = self.pixel(mid, w, h) else { break };
            if g.depth[mi] > 0.0 && self.depth(mid) >= surface_depth(camera, g, mi, self.at(mid), s) {
                behind = mid;
            } else {
                front = mid;
            }
        }
        let (hit, at) = match self.pixel(behind, w, h) {
            Some(p) => (p, self.at(behind)),
            None => (idx, Vec2::new((idx % w) as f32 + 0.5, (idx / w) as f32 + 0.5)),
        };
        if g.depth[hit] <= 0.0 {
            return None;
        }
        let dist = (g.position[hit] - self.origin).length();
        // Fade hits near the screen border, where the traced data ends.
        let (hx, hy) = ((hit % w) as f32, (hit / w) as f32);
        let (wf, hf) = (w as f32, h as f32);
        let border = hx.min(wf - 1.0 - hx).min(hy).min(hf - 1.0 - hy);
        let fade = (border / (0.05 * wf.min(hf)).max(1.0)).clamp(0.0, 1.0);
        Some(ScreenHit { pixel: hit, distance: dist, fade, at })
    }
}

/// Whether a ray along `r` may hit pixel `idx` at all: a surface, and with
/// [`BackFaceHit::MarchOn`] one that faces the ray.
#[inline]
fn may_hit(g: &Geometry, idx: usize, r: Vec3, s: &SsrtSettings) -> bool {
    g.depth[idx] > 0.0 && (s.back_faces != BackFaceHit::MarchOn || g.normal[idx].dot(r) < 0.0)
}

/// Whether the surfaces of pixels `a` and `b` are one: `a`'s tangent plane meets the camera
/// ray through `q` (inside `b`) within the thickness of `b`'s depth there.
#[inline]
fn same_surface(camera: &Camera, g: &Geometry, a: usize, b: usize, q: Vec2, s: &SsrtSettings) -> bool {
    let zb = surface_depth(camera, g, b, q, s);
    (plane_depth(camera, g, a, q) - zb).abs() <= s.thickness * zb
}

/// March one ray linearly.
///
/// A step behind a surface by less than the thickness is a hit, and so is a step deeper
/// than that over the surface the previous step was in front of (the ray went into it
/// between the two: a steep ray crosses more than the thickness in one stride). With
/// [`BackFaceHit::MirroredNormal`], so is a ray that comes out in front of a surface it
/// was deep behind at the step before (the same surface: it went through it from behind,
/// so it met the object's back): the hit is where it crossed.
fn march(scene: &Scene, g: &Geometry, ray: &ScreenRay, s: &SsrtSettings) -> Option<ScreenHit> {
    let (w, h) = (scene.channels.width, scene.channels.height);
    let cam = &scene.camera;
    let steps_needed = (ray.screen_len / s.stride_px).ceil().max(1.0);
    let steps = steps_needed.min(s.max_steps as f32) as u32;
    let dt = 1.0 / steps_needed;
    let start_idx = ray.pixel(0.0, w, h);
    let exits = s.back_faces == BackFaceHit::MirroredNormal;
    let mut t_prev = 0.0f32;
    // The pixel the previous step was deep behind (by more than the thickness), and the
    // one it was in front of.
    let (mut deep, mut front): (Option<usize>, Option<usize>) = (None, None);
    for step in 1..=steps {
        let t = (step as f32 * dt).min(1.0);
        let idx = ray.pixel(t, w, h)?;
        if Some(idx) == start_idx {
            t_prev = t;
            continue;
        }
        let (was_deep, was_front) = (deep.take(), front.take());
        if g.depth[idx] > 0.0 {
            let (q, rz) = (ray.at(t), ray.depth(t));
            let z = surface_depth(cam, g, idx, q, s);
            if rz >= z {
                let within = rz <= z * (1.0 + s.thickness);
                let went_in = !within && was_front.is_some_and(|f| same_surface(cam, g, f, idx, q, s));
                if within || went_in {
                    if may_hit(g, idx, ray.dir, s) {
                        return ray.refine(cam, g, (w, h), (t_prev, t), idx, s);
                    }
                } else {
                    deep = Some(idx);
                }
            } else {
                if let Some(d) = was_deep.filter(|&d| exits && same_surface(cam, g, d, idx, q, s)) {
                    return ray.refine(cam, g, (w, h), (t, t_prev), d, s);
                }
                front = Some(idx);
            }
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
fn march_hiz(scene: &Scene, g: &Geometry, hiz: &HiZ, ray: &ScreenRay, s: &SsrtSettings) -> Option<ScreenHit> {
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
            if may_hit(g, idx, ray.dir, s) {
                let z_at_in = surface_depth(&scene.camera, g, idx, q, s);
                let z_at_out = surface_depth(&scene.camera, g, idx, ray.at(t_exit), s);
                let (behind_in, behind_out) = (z_in - z_at_in, z_out - z_at_out);
                let (deep_in, deep_out) =
                    (z_in - z_at_in * (1.0 + s.thickness), z_out - z_at_out * (1.0 + s.thickness));
                if behind_in.max(behind_out) >= 0.0 && deep_in.min(deep_out) <= 0.0 {
                    return ray.refine(&scene.camera, g, (w, h), (t - nudge, t_exit), idx, s);
                }
            }
            t = t_exit + nudge;
        }
    }
    None
}
