//! What a scene requires, derived from its data, and the passes that follow from it.
//! Passes a scene does not need are never run (CPU) nor built or dispatched (GPU).

use crate::bsdf::ALPHA_MIN;
use crate::scene::Channels;
use crate::settings::{CoverageFill, Settings};

/// Roughness at and below which α is clamped to [`ALPHA_MIN`]: such lobes are narrower
/// than 0.05 px at any sane focal length, so no blur is needed.
pub fn blur_roughness_min() -> f32 {
    ALPHA_MIN.sqrt()
}

/// The facts about a scene that select passes. Derived from channels with
/// [`SceneFeatures::from_channels`], or stated by an engine that knows its materials.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SceneFeatures {
    /// Pixels that hit a surface.
    pub surface_pixels: u64,
    /// Pixels that hit nothing (shown from the background or environment).
    pub sky_pixels: u64,
    /// Pixels with T > 0.
    pub transparent_pixels: u64,
    /// Largest roughness over surface pixels.
    pub max_roughness: f32,
    /// Largest roughness over transparent pixels.
    pub max_transparent_roughness: f32,
    /// The mirror image is given (else traced).
    pub mirror_given: bool,
    /// Mirror travel distances are given.
    pub mirror_distance_given: bool,
    /// Background travel distances are given.
    pub background_distance_given: bool,
    /// A background image is given.
    pub background_given: bool,
    /// A radiance image to trace over is given.
    pub radiance_given: bool,
    /// An emission image is given.
    pub emission_given: bool,
    /// A radiance probe (`environment.*`) is given for rays that leave the screen.
    pub probe_given: bool,
    /// The probe has a distance map (parallax-corrected lookups; else at infinity).
    pub probe_distance_given: bool,
    /// The irradiance holds the material's own diffuse response (Cycles' DiffDir +
    /// DiffInd, `camera.json` `"irradiance": "shaded"`): no diffuse model is applied.
    pub irradiance_shaded: bool,
    /// A coverage channel is given (partly covered pixels mix in what shows behind).
    pub coverage_given: bool,
    /// The depth is an engine's hardware depth buffer (z/w), turned into distances first
    /// (`Pass::LinearizeDepth`); channel folders always hold distances.
    pub hardware_depth: bool,
}

impl SceneFeatures {
    /// The safe statement for a frame of `pixels` pixels whose contents an engine does not
    /// count: every pixel may be a surface, be transparent and be fully rough, nothing is
    /// given but the channels every frame has. Every pass a frame could need is planned
    /// (correct, at the cost of the passes the frame turns out not to need); narrow it
    /// with what the engine knows — `transparent_pixels = 0` for a scene without glass
    /// (no background blur), `max_roughness` from its materials (no mirror blur below
    /// √ALPHA_MIN), `probe_given` when it installs a probe, `mirror_given` when it has
    /// a mirror image (no trace). What selects which pass is [`Plan::new`].
    pub fn conservative(pixels: u64) -> Self {
        SceneFeatures {
            surface_pixels: pixels,
            sky_pixels: pixels,
            transparent_pixels: pixels,
            max_roughness: 1.0,
            max_transparent_roughness: 1.0,
            mirror_given: false,
            mirror_distance_given: false,
            background_distance_given: false,
            background_given: false,
            radiance_given: false,
            emission_given: false,
            probe_given: false,
            probe_distance_given: false,
            irradiance_shaded: false,
            coverage_given: false,
            hardware_depth: false,
        }
    }

    /// Derive the features from normalized channels.
    pub fn from_channels(c: &Channels) -> Self {
        let mut f = SceneFeatures {
            surface_pixels: 0,
            sky_pixels: 0,
            transparent_pixels: 0,
            max_roughness: 0.0,
            max_transparent_roughness: 0.0,
            mirror_given: c.mirror.is_some(),
            mirror_distance_given: c.mirror_distance.is_some(),
            background_distance_given: c.background_distance.is_some(),
            background_given: c.background.is_some(),
            radiance_given: c.radiance.is_some(),
            emission_given: c.emission.is_some(),
            probe_given: false,
            probe_distance_given: false,
            irradiance_shaded: false,
            coverage_given: c.coverage.is_some(),
            hardware_depth: false,
        };
        let m = MeasuredFeatures::of_channels(c);
        f.surface_pixels = m.surface_pixels;
        f.sky_pixels = m.sky_pixels;
        f.transparent_pixels = m.transparent_pixels;
        f.max_roughness = m.max_roughness;
        f.max_transparent_roughness = m.max_transparent_roughness;
        f
    }

    /// The settings a scene with these features is composited with: an irradiance that
    /// already holds the material's diffuse response (`irradiance_shaded`) gets no diffuse
    /// model on top (Lambert's factor 1), whatever `diffuse` says.
    pub fn settings(&self, settings: &Settings) -> Settings {
        let mut s = *settings;
        if self.irradiance_shaded {
            s.diffuse = crate::bsdf::DiffuseModel::Lambert;
        }
        s
    }

    /// Whether compositing reads the given background image: transparent pixels show it
    /// through their surface, pixels without a surface show it, and partly covered pixels
    /// show it past their surface. A scene with none of those never reads it.
    pub fn background_read(&self) -> bool {
        self.background_given && (self.transparent_pixels > 0 || self.sky_pixels > 0 || self.coverage_given)
    }

    /// Whether compositing reads the given background distances: only the background
    /// blur of transparent pixels does.
    pub fn background_distance_read(&self) -> bool {
        self.background_distance_given && self.transparent_pixels > 0
    }

    /// Derive the features of a scene: its channels and its probe.
    pub fn of_scene(scene: &crate::Scene) -> Self {
        let mut f = Self::from_channels(&scene.channels);
        f.probe_given = scene.probe.is_some();
        f.probe_distance_given = scene.probe.as_ref().is_some_and(|p| p.distance.is_some());
        f.irradiance_shaded = scene.camera.irradiance == crate::camera::IrradianceKind::Shaded;
        f
    }
}

/// A compositor pass. The names are the shader entry points and the `reference` functions.
/// Exhaustive on purpose: a new pass does not compile until every backend records it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
pub enum Pass {
    /// An engine's hardware depth buffer to the distances every other pass reads
    /// (`depth.wgsl`'s `linearize_depth`).
    LinearizeDepth,
    /// Box mip chain of the radiance probe (one dispatch per mip on the GPU).
    ProbeDownsample,
    /// GGX-prefiltered probe levels (one dispatch per level on the GPU).
    PrefilterProbe,
    /// Min-depth pyramid for the Hi-Z SSRT variant (one dispatch per level on the GPU).
    BuildHiz,
    /// SSRT of the mirror direction (radiance and/or travel distance).
    TraceMirror,
    /// SSRT of the mirror direction for travel distances only, one ray per 2×2 cell
    /// ([`crate::settings::DistanceResolution::Half`]).
    TraceDistanceCells,
    /// Per-pixel kernel ellipses.
    Footprint,
    /// Farther-surface pyramid of the mirror layer (one dispatch per level on the GPU).
    FillPull,
    /// Per-pixel estimate of the surface hidden behind each pixel, from the pyramid.
    FillPush,
    /// The diffuse estimate of the frame's radiance that SSRT traces when no `radiance`
    /// image is given (`composite.wgsl`'s `estimate_radiance`).
    EstimateRadiance,
    /// Vertical blur of the mirror layer (the separable pair runs vertical first).
    BlurMirrorVertical,
    /// Horizontal blur of the mirror layer.
    BlurMirrorHorizontal,
    /// The exact 2D kernel over the mirror layer (`kernel_mode = exact-2d`, in place of the
    /// separable pair).
    BlurMirrorExact2d,
    /// The multi-scale pyramid of the mirror layer the lobe's tail is gathered from (one
    /// dispatch per level on the GPU: `tail_pull_base`, `tail_pull`).
    TailPull,
    /// The mirror lobe beyond the core, from the pyramid, combined with the core.
    BlurMirrorTail,
    /// Vertical blur of the background layer (one pair per transmission blur).
    BlurBackgroundVertical,
    /// Horizontal blur of the background layer.
    BlurBackgroundHorizontal,
    /// The exact 2D kernel over the background layer.
    BlurBackgroundExact2d,
    /// The multi-scale pyramid of the background layer its blur's tail is gathered from
    /// (one per transmission blur; one dispatch per level on the GPU).
    TailPullBackground,
    /// The background lobe beyond the core, from its pyramid, combined with the core.
    BlurBackgroundTail,
    /// Layer compositing.
    Composite,
    /// A further light bounce: the previous composite re-gathered at the traced hits
    /// (then the mirror blur and the composite run again).
    GatherBounce,
}

/// One scheduled pass and why it is needed.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Step {
    /// The pass.
    pub pass: Pass,
    /// Why the scene needs it.
    pub reason: String,
}

/// The passes a scene needs, in order.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Plan {
    /// What was derived from the data.
    pub features: SceneFeatures,
    /// The mirror must be traced (no mirror image).
    pub trace_radiance: bool,
    /// SSRT runs only to measure travel distances (mirror given, distance not).
    pub trace_distance_only: bool,
    /// The mirror layer is blurred.
    pub blur_mirror: bool,
    /// Number of background blurs (0, 1 or 2).
    pub background_blurs: usize,
    /// Light bounces through the traced mirror (1 when the mirror is given).
    pub bounces: usize,
    /// The frame reads the radiance probe: a radiance trace does, and a distance-only
    /// trace for the probe's distance map.
    pub reads_probe: bool,
    /// Traced hits are re-shaded for the ray's view from the probe (a radiance trace with a
    /// probe, `probe.reshade_hits`, and no radiance image: a given one is already lit).
    pub reshade_hits: bool,
    /// Lobe parts the screen has no data for take the GGX-prefiltered probe (a radiance
    /// trace with a probe and `probe.prefilter_levels` > 1).
    pub probe_fill: bool,
    /// What fills the uncovered part of the mirror layer's lobe ([`CoverageFill`]); the
    /// background layer always renormalizes. `Renormalize` when the mirror is not blurred;
    /// `LobeIrradianceRobust` becomes `LobeIrradiance` where the probe fills (the mirror
    /// blur then keeps no square-root means).
    pub coverage_fill: CoverageFill,
    /// The scheduled passes.
    pub steps: Vec<Step>,
}

impl Plan {
    /// Plan the passes of a scene with `features` under `settings`.
    pub fn new(features: SceneFeatures, settings: &Settings) -> Self {
        let rmin = blur_roughness_min();
        let any_surface = features.surface_pixels > 0;
        let blur_mirror = any_surface && features.max_roughness > rmin;
        let trace_radiance = any_surface && !features.mirror_given;
        let trace_distance_only =
            !trace_radiance && blur_mirror && !features.mirror_distance_given && settings.trace_missing_distance;
        let trace_distance_cells =
            trace_distance_only && settings.distance_resolution == crate::settings::DistanceResolution::Half;
        let background_blurs = if features.transparent_pixels > 0
            && settings.transmission_lobe.lobe_roughness(features.max_transparent_roughness) > rmin
        {
            settings.transmission_lobe.blur_count()
        } else {
            0
        };
        let mut steps = Vec::new();
        let mut add = |pass, reason: String| steps.push(Step { pass, reason });
        if features.hardware_depth {
            add(Pass::LinearizeDepth, "the depth is a hardware depth buffer: distances through the projection".into());
        }
        let reads_probe = trace_radiance || (trace_distance_only && features.probe_distance_given);
        let probe_fill = trace_radiance && features.probe_given && settings.probe.prefilter_levels > 1;
        let reshade_hits =
            trace_radiance && features.probe_given && !features.radiance_given && settings.probe.reshade_hits;
        let coverage_fill = match settings.coverage_fill {
            _ if !blur_mirror => CoverageFill::Renormalize,
            // The probe fills what the screen lacks: the visible part's estimate is not read.
            CoverageFill::LobeIrradianceRobust if probe_fill => CoverageFill::LobeIrradiance,
            fill => fill,
        };
        if probe_fill {
            let why = format!(
                "traced mirror with a probe: GGX-prefiltered probe ({} levels) fills lobe parts off screen",
                settings.probe.prefilter_levels
            );
            add(Pass::ProbeDownsample, why.clone());
            add(Pass::PrefilterProbe, why);
        }
        if (trace_radiance || (trace_distance_only && !trace_distance_cells)) && settings.ssrt.hiz {
            add(Pass::BuildHiz, "SSRT traces through a min-depth pyramid (ssrt.hiz)".into());
        }
        if trace_radiance && !features.radiance_given {
            add(Pass::EstimateRadiance, "no radiance image: SSRT traces the frame's diffuse estimate".into());
        }
        if trace_radiance {
            add(Pass::TraceMirror, "no mirror image: trace mirror reflectance by SSRT".into());
        } else if trace_distance_cells {
            let why = "mirror image given without mirror_distance: trace travel distances, a ray per 2×2 cell";
            add(Pass::TraceDistanceCells, why.into());
        } else if trace_distance_only {
            add(Pass::TraceMirror, "mirror image given without mirror_distance: trace for travel distance".into());
        }
        if blur_mirror || background_blurs > 0 {
            add(Pass::Footprint, "some lobe is wider than a pixel".into());
        }
        let hole_fill = blur_mirror && settings.hole_fill == crate::settings::HoleFill::PullPush;
        let exact = settings.kernel_mode == crate::settings::KernelMode::Exact2d;
        let tail = settings.tail_levels > 0;
        let tail_why = |why: &str| format!("tail_levels = {}: the lobe beyond the core ({why})", settings.tail_levels);
        // The mirror blur, with its hole fill: once per bounce.
        let blur_mirror_steps = |add: &mut dyn FnMut(Pass, String), why: &str| {
            if hole_fill {
                let fill_why = format!("hole_fill = pull-push: extrapolate occluded glossy surfaces ({why})");
                add(Pass::FillPull, fill_why.clone());
                add(Pass::FillPush, fill_why);
            }
            if blur_mirror && tail {
                add(Pass::TailPull, tail_why(why));
            }
            if blur_mirror && exact {
                add(Pass::BlurMirrorExact2d, why.to_string());
            } else if blur_mirror {
                add(Pass::BlurMirrorVertical, why.to_string());
                add(Pass::BlurMirrorHorizontal, why.to_string());
            }
            if blur_mirror && tail {
                add(Pass::BlurMirrorTail, format!("tail_levels = {}: the lobe beyond the core", settings.tail_levels));
            }
        };
        blur_mirror_steps(&mut add, &format!("roughness up to {:.3} > {:.3}", features.max_roughness, rmin));
        let background_tail = tail && settings.tail_background;
        for k in 0..background_blurs {
            let why = format!(
                "{} transparent pixels, roughness up to {:.3} (blur {} of {})",
                features.transparent_pixels,
                features.max_transparent_roughness,
                k + 1,
                background_blurs
            );
            if background_tail {
                add(Pass::TailPullBackground, tail_why(&why));
            }
            if exact {
                add(Pass::BlurBackgroundExact2d, why.clone());
            } else {
                add(Pass::BlurBackgroundVertical, why.clone());
                add(Pass::BlurBackgroundHorizontal, why.clone());
            }
            if background_tail {
                add(Pass::BlurBackgroundTail, tail_why(&why));
            }
        }
        add(Pass::Composite, "always".into());
        // A further bounce re-gathers the composite at the traced hits; it adds the
        // specular term of the pixels hits land on, which every surface has (F0 ≥ 0.04), so
        // it is planned whenever the mirror is traced without a probe, and never when it is
        // given. With a probe and re-shaded hits, the hits' specular comes from the probe,
        // which holds all light transport: no further bounce.
        let bounces = if trace_radiance && !reshade_hits { settings.ssrt.bounces.max(1) as usize } else { 1 };
        for b in 2..=bounces {
            let why = format!("ssrt.bounces = {bounces}: bounce {b} sees the specular term of the pixels hits land on");
            add(Pass::GatherBounce, why.clone());
            blur_mirror_steps(&mut add, &why);
            add(Pass::Composite, why);
        }
        Plan {
            features,
            trace_radiance,
            trace_distance_only,
            blur_mirror,
            background_blurs,
            bounces,
            reads_probe,
            reshade_hits,
            probe_fill,
            coverage_fill,
            steps,
        }
    }

    /// The plan of a scene (its features from its channels and probe) under `settings`.
    pub fn of_scene(scene: &crate::Scene, settings: &Settings) -> Self {
        Self::new(SceneFeatures::of_scene(scene), settings)
    }

    /// Whether `other` does the same work: the same passes in the same order with the same
    /// switches (the features it was planned from and the steps' wording may differ).
    pub fn same_work(&self, other: &Plan) -> bool {
        let passes = |p: &Plan| p.steps.iter().map(|s| s.pass).collect::<Vec<_>>();
        passes(self) == passes(other)
            && (self.trace_radiance, self.trace_distance_only, self.blur_mirror, self.background_blurs)
                == (other.trace_radiance, other.trace_distance_only, other.blur_mirror, other.background_blurs)
            && (self.bounces, self.reads_probe, self.reshade_hits, self.probe_fill, self.coverage_fill)
                == (other.bounces, other.reads_probe, other.reshade_hits, other.probe_fill, other.coverage_fill)
    }

    /// The mirror blur keeps its square-root means for the composite's robust fill
    /// ([`CoverageFill::LobeIrradianceRobust`]).
    pub fn robust_fill(&self) -> bool {
        self.coverage_fill == CoverageFill::LobeIrradianceRobust
    }

    /// Whether `pass` is scheduled.
    pub fn runs(&self, pass: Pass) -> bool {
        self.steps.iter().any(|s| s.pass == pass)
    }
}

/// What a frame's pixels hold.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct MeasuredFeatures {
    /// Pixels that hit a surface (depth > 0 and a non-zero normal).
    pub surface_pixels: u64,
    /// Pixels that hit nothing.
    pub sky_pixels: u64,
    /// Surface pixels with T > 0.
    pub transparent_pixels: u64,
    /// Largest roughness over surface pixels (a NaN roughness counts as 1).
    pub max_roughness: f32,
    /// Largest roughness over transparent pixels.
    pub max_transparent_roughness: f32,
}

impl MeasuredFeatures {
    /// Count surface, sky and transparent pixels and the largest roughness of each kind
    /// (`features.wgsl`'s `measure_features` counts alike).
    pub fn of_channels(c: &Channels) -> Self {
        let mut m = MeasuredFeatures::default();
        for idx in 0..c.len() {
            if !c.is_surface(idx) {
                m.sky_pixels += 1;
                continue;
            }
            m.surface_pixels += 1;
            let r = measured_roughness(c.roughness[idx]);
            m.max_roughness = m.max_roughness.max(r);
            if c.transparency[idx] > 0.0 {
                m.transparent_pixels += 1;
                m.max_transparent_roughness = m.max_transparent_roughness.max(r);
            }
        }
        m
    }

    /// `stated` with every pixel-derived field raised to what was measured (never lowered:
    /// an overstated feature only costs passes).
    pub fn widen(&self, stated: SceneFeatures) -> SceneFeatures {
        SceneFeatures {
            surface_pixels: stated.surface_pixels.max(self.surface_pixels),
            sky_pixels: stated.sky_pixels.max(self.sky_pixels),
            transparent_pixels: stated.transparent_pixels.max(self.transparent_pixels),
            max_roughness: stated.max_roughness.max(self.max_roughness),
            max_transparent_roughness: stated.max_transparent_roughness.max(self.max_transparent_roughness),
            ..stated
        }
    }

    /// Both measurements' largest values (what a run of frames held).
    pub fn union(&self, other: &MeasuredFeatures) -> MeasuredFeatures {
        MeasuredFeatures {
            surface_pixels: self.surface_pixels.max(other.surface_pixels),
            sky_pixels: self.sky_pixels.max(other.sky_pixels),
            transparent_pixels: self.transparent_pixels.max(other.transparent_pixels),
            max_roughness: self.max_roughness.max(other.max_roughness),
            max_transparent_roughness: self.max_transparent_roughness.max(other.max_transparent_roughness),
        }
    }

    /// The fields `stated` understates in a way that changes the frame's plan under
    /// `settings` (an understatement that plans the same passes gives the same image), each
    /// as (name, stated, measured).
    pub fn understated(&self, stated: &SceneFeatures, settings: &Settings) -> Vec<(&'static str, f64, f64)> {
        let widened = self.widen(*stated);
        if Plan::new(widened, settings).same_work(&Plan::new(*stated, settings)) {
            return Vec::new();
        }
        let mut fields = Vec::new();
        let mut check = |name, s: f64, m: f64| {
            if m > s {
                fields.push((name, s, m));
            }
        };
        check("surface_pixels", stated.surface_pixels as f64, self.surface_pixels as f64);
        check("sky_pixels", stated.sky_pixels as f64, self.sky_pixels as f64);
        check("transparent_pixels", stated.transparent_pixels as f64, self.transparent_pixels as f64);
        check("max_roughness", f64::from(stated.max_roughness), f64::from(self.max_roughness));
        check(
            "max_transparent_roughness",
            f64::from(stated.max_transparent_roughness),
            f64::from(self.max_transparent_roughness),
        );
        fields
    }
}

/// Roughness as the measurement reads it: clamped to [0, 1], NaN as 1 (the widest lobe).
#[inline]
pub fn measured_roughness(r: f32) -> f32 {
    if r.is_nan() {
        1.0
    } else {
        r.clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measured_features_widen_and_report_only_what_changes_the_plan() {
        let scene = crate::synthetic::scene(24, 16);
        let exact = SceneFeatures::of_scene(&scene);
        let measured = MeasuredFeatures::of_channels(&scene.channels);
        assert_eq!(measured.transparent_pixels, exact.transparent_pixels);
        assert!(measured.transparent_pixels > 0);
        let settings = Settings::default();
        // Glass stated away: the plan loses its background blur, so it is reported.
        let no_glass = SceneFeatures { transparent_pixels: 0, max_transparent_roughness: 0.0, ..exact };
        let fields = measured.understated(&no_glass, &settings);
        assert!(fields.iter().any(|f| f.0 == "transparent_pixels"), "{fields:?}");
        let widened = measured.widen(no_glass);
        assert!(Plan::new(widened, &settings).same_work(&Plan::new(exact, &settings)));
        // Fewer glass pixels than there are, but some: the same plan, nothing to report.
        let fewer = SceneFeatures { transparent_pixels: 1, ..exact };
        assert!(measured.understated(&fewer, &settings).is_empty());
        // Overstating is never lowered.
        let conservative = SceneFeatures::conservative(384);
        assert_eq!(measured.widen(conservative).transparent_pixels, 384);
        assert!(measured.understated(&conservative, &settings).is_empty());
        assert_eq!(measured_roughness(f32::NAN), 1.0);
        assert_eq!(measured_roughness(-2.0), 0.0);
    }

    #[test]
    fn the_background_tail_is_planned_only_for_glass_and_when_asked() {
        let glass = SceneFeatures::of_scene(&crate::synthetic::scene(24, 16));
        assert!(glass.transparent_pixels > 0);
        let background_tail = |p: &Plan| [Pass::TailPullBackground, Pass::BlurBackgroundTail].map(|pass| p.runs(pass));
        let both = Plan::new(glass, &Settings::default());
        assert_eq!(background_tail(&both), [true, true]);
        let mirror_only = Plan::new(glass, &Settings { tail_background: false, ..Settings::default() });
        assert_eq!(background_tail(&mirror_only), [false, false]);
        // The mirror's tail stays, and so does the background's core.
        assert!(mirror_only.runs(Pass::BlurMirrorTail) && mirror_only.runs(Pass::BlurBackgroundVertical));
        let opaque = SceneFeatures { transparent_pixels: 0, max_transparent_roughness: 0.0, ..glass };
        assert_eq!(background_tail(&Plan::new(opaque, &Settings::default())), [false, false]);
    }
}
