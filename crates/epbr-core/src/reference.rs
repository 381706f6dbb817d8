//! The CPU reference compositor: one module per shader, `reference/<shader>.rs` for
//! `shaders/<shader>.wgsl`, one function per entry point with the shader's names
//! (`ssrt`: `trace_mirror`, `trace_distance_cells`, `build_hiz`, `gather_bounce`; `depth`; `features`; `footprint`; `ggx_blur`:
//! `blur_vertical`, `blur_horizontal`, `blur_exact_2d`; `hole_fill`; `tail`: `tail_pull`,
//! `blur_tail`, `blur_tail_coarse`, `blur_tail_upsample`, `blur_tail_fallback`; `composite`; `probe`), re-exported here. This module holds what they share (`Geometry`) and the
//! orchestration (`convolve`, `composite_scene`). It is the oracle the GPU tests compare
//! against.
//!
//! Edge handling of the blurs: taps outside the image are skipped and the weights
//! renormalized (no clamp-to-edge smearing). Depth discontinuities: mirror-layer taps are
//! weighted by exp(−(plane distance / (tol·depth))²)·max(0, n·n′)^p, so a pixel never
//! gathers another surface's mirror radiance; sky taps get weight 0. The background layer
//! is radiance along view rays and is gathered without geometric weights.

use crate::bsdf::{clamp_cos, mirror_direction, DiffuseModel};
use crate::camera::Camera;
use crate::kernel::{self, radius_px, weight_1d, weight_2d, Ellipse, Footprint};
use crate::lut::{LutEntry, SplitSumLut};
use crate::plan::{Pass, Plan, SceneFeatures};
use crate::probe::{MarchParams, Probe, ProbeFrame, ProbePyramid};
use crate::scene::Scene;
use crate::settings::{BackFaceHit, CoverageFill, HitFilter, KernelMode, MissFallback, Settings, SsrtSettings};
use glam::{Vec2, Vec3, Vec4};
use probe::probe_march;
use rayon::prelude::*;

pub mod composite;
pub mod depth;
pub mod features;
pub mod footprint;
pub mod ggx_blur;
pub mod hole_fill;
pub mod lighting;
pub mod probe;
pub mod ssrt;
pub mod tail;

pub use composite::*;
pub use features::measure_features;
pub use footprint::*;
pub use ggx_blur::*;
pub use hole_fill::*;
pub use ssrt::*;
pub use tail::{
    blur_tail, blur_tail_coarse, blur_tail_fallback, blur_tail_upsample, gather_the_tail, tail_pull, TailPyramid,
    TailShare, TailUpsample,
};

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
        self.bilateral_to(c, (self.depth[t], self.position[t], self.normal[t]), settings)
    }

    /// Bilateral weight for centre `c` of a point at `depth` and `position` with `normal`.
    #[inline]
    pub fn bilateral_to(&self, c: usize, (depth, position, normal): (f32, Vec3, Vec3), settings: &Settings) -> f32 {
        if depth <= 0.0 {
            return 0.0;
        }
        let facing = self.normal[c].dot(normal).max(0.0);
        self.plane_weight(c, position, settings) * facing.powf(settings.normal_power)
    }
}

/// Apply the configured kernel (separable pair or exact 2D).
pub fn convolve(
    scene: &Scene,
    geometry: Option<&Geometry>,
    fill: Option<&HoleFillImage>,
    src: &[Vec4],
    kernels: &[Ellipse],
    settings: &Settings,
) -> Blurred {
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
    let features = SceneFeatures::of_scene(scene);
    let settings = &features.settings(settings);
    let c = &scene.channels;
    let lut = SplitSumLut::cached(settings.lut);
    let plan = Plan::new(features, settings);
    let geometry = Geometry::of(scene);
    let probe = if plan.reads_probe { ProbeLookup::for_plan(scene, settings, &plan) } else { None };
    let cells = plan.runs(Pass::TraceDistanceCells).then(|| trace_distance_cells(scene, settings, probe.as_ref()));
    let traced = if plan.runs(Pass::TraceMirror) {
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
    let (dm, db) = travel_distances(scene, settings, traced.as_ref(), cells.as_ref());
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
        let fill_settings = Settings { coverage_fill: plan.coverage_fill, ..*settings };
        let Blurred { layer: mut blurred, root_mean } =
            convolve(scene, Some(&geometry), fill.as_ref(), &src, &k, &fill_settings);
        if plan.runs(Pass::BlurMirrorTail) {
            let pyramid = tail_pull(scene, Some(&geometry), &src, settings);
            blurred = gather_the_tail(scene, Some(&geometry), &pyramid, &src, &blurred, &k, settings);
        }
        fill_uncovered(
            scene,
            &lut,
            &blurred,
            &fill_settings,
            plan.features.irradiance_shaded,
            probe_fill,
            root_mean.as_deref(),
        )
    };
    let mut blurred_background = background_src;
    if plan.background_blurs > 0 {
        let k: Vec<Ellipse> = fp.iter().map(|f| f.background).collect();
        let free = Settings { coverage_fill: CoverageFill::Renormalize, coverage_edges: false, ..*settings };
        for _ in 0..plan.background_blurs {
            let src: Vec<Vec4> = blurred_background.iter().map(|m| m.extend(1.0)).collect();
            let mut blurred = convolve(scene, None, None, &src, &k, &free).layer;
            if plan.runs(Pass::BlurBackgroundTail) {
                let pyramid = tail_pull(scene, None, &src, &free);
                blurred = gather_the_tail(scene, None, &pyramid, &src, &blurred, &k, &free);
            }
            blurred_background = blurred.iter().map(|v| v.truncate()).collect();
        }
    }
    let mut layers = composite(scene, &lut, settings, &blur_mirror(&mirror), &blurred_background);
    if let Some(t) = traced.as_ref().filter(|_| plan.trace_radiance) {
        for _ in 1..plan.bounces {
            mirror = gather_bounce(scene, &geometry, t, &layers.image, settings);
            layers = composite(scene, &lut, settings, &blur_mirror(&mirror), &blurred_background);
        }
    }
    Ok(Output { layers, plan, mirror, traced })
}
