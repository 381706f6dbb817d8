//! Every knob of the compositor: meaning, unit, range, cost and default.

use crate::bsdf::{DiffuseModel, ThinSlab};
use crate::lut::LutSettings;
use glam::Vec3;

/// Shape of the screen-space filter K.
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum KernelShape {
    /// Gaussian with the GGX lobe's median radius: w = exp(−q/(2κ²)), κ = 0.8493
    /// (the GGX slope distribution P₂₂ has half its mass within q = 1; a 2D Gaussian
    /// has it within √(2 ln 2)·σ).
    Gaussian,
    /// The GGX slope profile itself, heavy-tailed: w = (1 + q)⁻² in 2D, and its
    /// marginal (1 + x²)^(−3/2) for the separable passes.
    Ggx,
}

/// How the 2D kernel is applied.
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum KernelMode {
    /// Horizontal then vertical 1D passes (2·(2·taps+1) taps per pixel), ignoring the
    /// ellipse's tilt (its xy covariance). Default.
    Separable,
    /// The exact, oriented 2D kernel over every pixel within the radius
    /// ((2R+1)² taps per pixel): the accuracy reference, 10–100× slower.
    Exact2d,
}

/// The transmission lobe of the thin surface.
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum TransmissionLobe {
    /// The paper: K with the surface roughness applied twice (two rough interfaces).
    /// Two more blur passes.
    #[cfg_attr(feature = "clap", value(name = "double", alias = "double-interface"))]
    DoubleInterface,
    /// Disney's thin surface (Burley 2015; Mitsuba `principledthin`, Blender): one lobe
    /// with roughness scaled by (0.65·η − 0.35) = 0.625 at η = 1.5. One blur.
    #[cfg_attr(feature = "clap", value(name = "disney", alias = "disney-thin"))]
    DisneyThin,
}

impl TransmissionLobe {
    /// Roughness of one transmission blur for surface roughness `r`.
    pub fn lobe_roughness(self, r: f32) -> f32 {
        match self {
            TransmissionLobe::DoubleInterface => r,
            TransmissionLobe::DisneyThin => r * (0.65 * crate::bsdf::DIELECTRIC_ETA - 0.35),
        }
    }

    /// How many times the kernel is applied.
    pub fn blur_count(self) -> usize {
        match self {
            TransmissionLobe::DoubleInterface => 2,
            TransmissionLobe::DisneyThin => 1,
        }
    }
}

/// What fills the part of a reflection lobe that finds no data on the pixel's own surface
/// (taps on other surfaces, on empty pixels, or, with [`Settings::coverage_edges`], off
/// the image). The blur carries the covered fraction a of the kernel's weight in alpha.
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum CoverageFill {
    /// Renormalize over the taps that found data (the lobe shrinks to what is visible).
    Renormalize,
    /// Fill the uncovered fraction with the pixel's irradiance E (the cosine-weighted
    /// hemisphere mean): right for lobes as wide as the cosine lobe, too bright for
    /// narrow lobes under a sun.
    Irradiance,
    /// Fill the uncovered fraction with mix(visible lobe mean, E, w), w = sin²(2·atan α):
    /// the GGX slope distribution holds half its mass within slope α, so half the
    /// reflected lobe lies within 2·atan α of the mirror direction, and a cone of
    /// half-angle θ holds sin²θ of the cosine-weighted hemisphere E averages. A narrow
    /// lobe's missing part looks like its visible part; a wide one's like E. No fitted
    /// constant.
    LobeIrradiance,
    /// As [`CoverageFill::LobeIrradiance`], with the visible part taken at its power mean
    /// of order ½ instead of its mean: its colour scaled to the luminance (Σ w·√Y / Σ w)²
    /// over the core's covered taps, never above the mean's. A small bright source in the
    /// visible part (a highlight beside an occluder or the frame's edge) is not extrapolated
    /// into the part without data; a uniform visible part fills as before. Scale-covariant,
    /// so pre-exposure does not change it. Costs one more channel through the separable
    /// pair (two full-resolution `R32Float` images).
    LobeIrradianceRobust,
}

/// How a tap of the lobe's tail reads its pyramid level (`Settings::tail_reads`).
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum TailReads {
    /// Bilinear between the four nearest cells of the level nearest to the taps' spacing:
    /// as the pixel moves, a small bright source passes smoothly from tap to tap. Four
    /// cells a tap.
    Bilinear,
    /// The one cell under the tap, from the level whose cells are at least as wide as the
    /// taps' spacing (no source falls between taps): a quarter of the reads, but a small
    /// source is seen by one tap or two as the pixel moves, and the highlight's flanks
    /// come out blocky.
    Nearest,
}

/// Hole filling of the mirror layer before it is blurred. Where a nearer object hides part
/// of a glossy surface, the surface's own mirror image has a hole exactly where its
/// blurred reflection needs data; the bilateral weights reject those taps, and
/// [`CoverageFill`] then guesses the missing lobe part. Pull-push instead extrapolates
/// the hidden surface into the hole.
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum HoleFill {
    /// No hole filling: rejected taps are left to [`CoverageFill`].
    Off,
    /// Pull-push on a farther-surface pyramid (`fill_pull`, `fill_push`): each level keeps
    /// the farthest surface of its 2×2 cell (children on that surface's tangent plane, by
    /// the bilateral weight); every pixel then takes the finest level's bilinear estimate
    /// of a surface at least `ssrt.thickness` behind it. A blur tap rejected as another
    /// surface uses that estimate when its position lies on the centre's tangent plane
    /// (bilateral plane weight), so the fill stays per surface without object IDs. Cost:
    /// ⌈log₂ max_radius_px⌉ + 1 (7) or fewer small pull passes, one full-resolution push, two extra texture reads
    /// per rejected tap; memory 2 full-resolution RGBA32F images plus a pyramid of 3 at
    /// ≤ 4/3 of the padded half-resolution size.
    PullPush,
}

/// What a traced mirror ray that finds no on-screen hit returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum MissFallback {
    /// The environment colour of [`Settings::environment`].
    Environment,
    /// The pixel's own irradiance E: the cosine-weighted mean radiance arriving at the
    /// surface, which the channels already carry — the best estimate of an unseen
    /// direction without an environment map.
    Irradiance,
}

/// What a traced mirror ray returns where SSRT's hit pixel faces away from the ray (the
/// ray passed behind an object and met the pixels of its front: a mirror that faces the
/// camera sees the backs of what stands before it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum BackFaceHit {
    /// Keep the hit and re-shade it as the object's back: the normal mirrored across the
    /// plane normal to the view (n − 2(n·v)v: exact for a sphere seen from afar, the
    /// convex-object estimate). Its diffuse part is the front's.
    MirroredNormal,
    /// Not a hit: the march goes on past the pixel (and may end in the probe).
    MarchOn,
}

/// What a probe-marched ray returns where it ends hidden: it went behind a surface the
/// probe sees (passed beside it, not into it, by the thickness rule) and never came out, so
/// the probe has no radiance for where it goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum HiddenRay {
    /// The far side of the silhouette it went behind: the probe along the ray's last march
    /// step before the crossing (nearer the crossing once that is two texels off the
    /// silhouette), where the probe saw past the nearer surface. What lies behind an edge is
    /// taken to continue what lies beside it (the background side of a disocclusion).
    FarSide,
    /// The nearer surface at the crossing: the silhouette's own texels.
    Occluder,
}

/// How an SSRT hit reads the radiance of the surface it met.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum HitFilter {
    /// The hit pixel's value.
    Nearest,
    /// Bilinear at the point where the ray met the surface, over the neighbouring pixels on
    /// the hit's tangent plane (within the thickness), renormalized: a reflection keeps
    /// sub-pixel detail instead of repeating whole pixels.
    Bilinear,
}

/// Rays of the trace that measures a given mirror's travel distances
/// ([`Settings::trace_missing_distance`]); a distance only sizes a pixel's blur footprint,
/// which changes slowly across a surface.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum DistanceResolution {
    /// Every surface pixel casts its ray.
    Full,
    /// One ray per 2×2 cell, cast from the cell's first surface pixel in row order; a
    /// pixel interpolates the distances of the four cells around it that cast their ray
    /// from its own surface, else takes the cell cast from the depth nearest its own
    /// (`trace_distance_cells`, then `footprint`; `reference::cell_distance`). A quarter
    /// of the rays and a half-resolution `Rg32Float` image instead of four full-resolution
    /// `Rgba32Float` ones. The cells' rays march linearly whatever `ssrt.hiz` says (a
    /// quarter of the rays needs no pyramid).
    Half,
}

/// Screen-space ray tracing of the mirror channel.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SsrtSettings {
    /// Maximum march steps per ray. Range 1–1024; default 64. Cost linear in steps.
    pub max_steps: u32,
    /// Pixels advanced per step before refinement. Range 0.5–64; default 2.
    pub stride_px: f32,
    /// Depth thickness of a surface, as a fraction of its depth. Range 0.001–1;
    /// default 0.03. Larger hides gaps behind thin objects but makes false hits.
    pub thickness: f32,
    /// Binary refinement steps after a hit. Range 0–16; default 5.
    pub refine_steps: u32,
    /// Compare the ray with each pixel's tangent plane (its position and normal) at the
    /// ray's own screen position instead of the pixel's one depth: the depth buffer as
    /// planes, not steps, so a ray leaving a plane at a grazing angle does not hit its own
    /// plane's stair-steps, and a floor's reflection in a mirror keeps its lines. Cost: a
    /// normal read and a division per tested pixel. Default true.
    pub tangent_planes: bool,
    /// What a hit on a pixel facing away from the ray returns. Default
    /// [`BackFaceHit::MirroredNormal`].
    pub back_faces: BackFaceHit,
    /// How a hit reads the radiance it met (in `trace_mirror` and `gather_bounce`). Cost of
    /// [`HitFilter::Bilinear`]: three more radiance, depth and normal reads per hit.
    /// Default bilinear.
    pub hit_filter: HitFilter,
    /// Longest ray, in units of the farthest depth in the frame. Default 2.
    pub max_distance_scale: f32,
    /// What misses return. Default irradiance.
    pub miss: MissFallback,
    /// Trace through a hierarchical min-depth pyramid (Hi-Z) instead of marching
    /// linearly: skips empty space, so long rays cost O(log) cells; `max_steps` then
    /// bounds cell visits. Costs one `build_hiz` pass per level. Off, the march is linear
    /// (`stride_px` per step), which also detects a ray leaving a surface it went behind
    /// (`back_faces`) and a ray going in within one stride. Default true: at 64 steps it
    /// scores better on every traced scene measured (docs/accuracy.md).
    pub hiz: bool,
    /// Light bounces through the traced mirror: 1 traces over the composite without its
    /// specular term; each further bounce re-gathers the previous bounce's full composite
    /// (diffuse, specular, transmission, emission) at the same hit pixels, so mirrors see
    /// mirrors, glass and metal. Range 1–8; default 2. Cost per further bounce: one
    /// `gather_bounce` pass, one mirror blur and one composite (the hits are traced once:
    /// the geometry does not change between bounces).
    pub bounces: u32,
}

impl Default for SsrtSettings {
    fn default() -> Self {
        Self {
            max_steps: 64,
            stride_px: 2.0,
            thickness: 0.03,
            refine_steps: 5,
            tangent_planes: true,
            back_faces: BackFaceHit::MirroredNormal,
            hit_filter: HitFilter::Bilinear,
            max_distance_scale: 2.0,
            miss: MissFallback::Irradiance,
            hiz: true,
            bounces: 2,
        }
    }
}

/// The radiance probe (`environment.*`): what mirror rays that leave the screen return.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProbeSettings {
    /// Steps of the distance-impostor march through the probe's distance map (parallax
    /// correction). 0 puts the probe at infinity. Range 0–1024; default 64. Cost: one
    /// distance lookup per step for every surface pixel, in `trace_mirror`.
    pub march_steps: u32,
    /// Bisection steps after a crossing. Range 0–16; default 5.
    pub refine_steps: u32,
    /// GGX-prefiltered probe levels over roughness k/(levels − 1) (split-sum's
    /// prefiltered environment): the part of a lobe the screen has no data for is taken
    /// from them, normalized by the pixel's irradiance, instead of the irradiance, and
    /// re-shaded hits read them at the hit's roughness. 1 disables them. Range 1–16 (at
    /// most one per mip); default 1: on the shared scenes 6 levels measured +0.09 / −0.11 /
    /// −0.17 dB (hall / shopfront / table) and a worse FLIP on all three, since a pixel's
    /// own irradiance E is path-traced at the pixel while the probe is seen from the camera.
    /// Cost: one `prefilter_probe` pass per level and one `irradiance_probe`, once per
    /// probe, and a lookup per pixel.
    pub prefilter_levels: u32,
    /// GGX samples per prefiltered texel (filtered importance sampling reads box mips, so
    /// few samples do not alias). Range 1–4096; default 64. Cost linear, once per probe.
    pub prefilter_samples: u32,
    /// Re-shade SSRT hits for the ray's direction: a hit pixel's radiance as the camera
    /// sees it holds its specular term for the camera's view, not for the ray's. With a
    /// probe, a hit returns its view-independent part (diffuse, transmission, emission)
    /// plus (A_lut·F0 + B_lut)(n·v′)·P_r(reflect(−v′, n)) with v′ = −ray, P_r the probe
    /// parallax-marched from the hit and prefiltered at the hit's roughness. The probe
    /// holds all light transport, so no further bounce is planned. Only when SSRT traces
    /// over the composite's view-independent part (no `radiance.exr`, which may already
    /// hold the camera's specular). Default true. Cost: a second probe march for every
    /// pixel with an SSRT hit; saves the bounces' blurs.
    pub reshade_hits: bool,
    /// What a ray returns where its march ends hidden behind a surface the probe sees
    /// ([`HiddenRay`]). Default [`HiddenRay::FarSide`]. Cost: none measurable (one more
    /// direction per hidden ray; at most
    /// [`crate::probe::FAR_SIDE_HALF_STEPS`] half-step tests).
    #[serde(default = "default_hidden_rays")]
    pub hidden_rays: HiddenRay,
}

fn default_hidden_rays() -> HiddenRay {
    HiddenRay::FarSide
}

impl Default for ProbeSettings {
    fn default() -> Self {
        Self {
            march_steps: 64,
            refine_steps: 5,
            prefilter_levels: 1,
            prefilter_samples: 64,
            reshade_hits: true,
            hidden_rays: default_hidden_rays(),
        }
    }
}

/// The Fresnel reflectance of dielectrics (index 1.5; metals take Schlick's with F0 =
/// albedo either way) in the specular weight, the transmission's cap and the diffuse's
/// energy conservation.
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum Fresnel {
    /// Schlick's approximation F0 + (1 − F0)(1 − v·h)⁵ with F0 = 0.04, split into the
    /// tables' A·F0 + B.
    Schlick,
    /// The exact dielectric Fresnel at η = 1.5 (`bsdf::fresnel_dielectric`), integrated
    /// over the GGX lobe into its own table channel: what path tracers' dielectric and
    /// principled BSDFs reflect.
    #[default]
    Exact,
}

/// The 1D profile of the separable core's two passes (GGX kernels; the Gaussian's product
/// of marginals is the 2D Gaussian, so it has no choice to make).
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum SeparableProfile {
    /// The 2D profile's marginal (1 + u²)^(−3/2) at the lobe's scale c: a straight edge
    /// along an image axis comes out as the 2D lobe blurs it, but a small source's peak
    /// comes out at π/4 of the 2D lobe's (0.80 within the core's 3c) with its energy
    /// pushed into a cross along the axes.
    Marginal,
    /// The same marginal at scale (√π/2)·c ([`crate::kernel::PEAK_MATCHED_PROFILE_SCALE`]):
    /// the product of the two passes has the 2D lobe's peak density 1/(π·c_x·c_y), and
    /// within the core it is about half as far from the 2D profile (L2) as the marginal's
    /// product. Edges come out 11 % sharper than the 2D lobe blurs them.
    #[default]
    PeakMatched,
}

/// All compositor settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Settings {
    /// Diffuse model. Default Burley (what renderers producing channel folders use).
    pub diffuse: DiffuseModel,
    /// Weight the diffuse by (1 − E_spec(n·v, r)) of the dielectric coat, so that diffuse
    /// plus specular never exceeds the white furnace. Default false (renderers' principled
    /// BSDFs do not). Cost: none.
    pub diffuse_energy_conservation: bool,
    /// The dielectric Fresnel reflectance. Default exact (what path tracers' dielectrics
    /// reflect); Schlick's approximation is measured against it in docs/settings.md and
    /// docs/accuracy.md. Cost: none (one more table channel, read with the others).
    #[serde(default)]
    pub fresnel: Fresnel,
    /// Thin-slab model for W_t. Default single interface (see [`ThinSlab`]).
    pub thin_slab: ThinSlab,
    /// Transmission lobe. Default Disney thin (one blur).
    pub transmission_lobe: TransmissionLobe,
    /// Kernel profile. Default GGX.
    pub kernel_shape: KernelShape,
    /// Separable or exact 2D. Default separable.
    pub kernel_mode: KernelMode,
    /// The separable core's 1D profile ([`SeparableProfile`]): the GGX marginal narrowed
    /// by √π/2 so that a small source's peak comes out right (default), or the marginal.
    /// Measured in docs/accuracy.md (`glossy_plane` example against the exact BRDF, and the
    /// scenes). Cost: none.
    #[serde(default)]
    pub separable_profile: SeparableProfile,
    /// Taps per side of a separable pass (2·taps+1 in all). Range 1–256; default 16.
    /// Kernels wider than `taps` pixels are sampled with a stride. Cost linear.
    pub taps: u32,
    /// Kernel radius in units of the lobe's screen-space scale c (√ of the ellipse's
    /// variance along the axis). Range 1–10; default 3 (a Gaussian's 3.5σ; 90% of GGX).
    pub radius_scale: f32,
    /// Largest kernel radius, pixels. Range 1–1024; default 64. Caps cost at grazing
    /// and for distant reflections.
    pub max_radius_px: f32,
    /// Levels of the multi-scale pyramids the lobes' tails beyond the core (`radius_scale`,
    /// and `taps` pixels) are gathered from, for the mirror and (with `tail_background`)
    /// the background layer, in rings of 8 bilinear taps at coarser levels
    /// (`reference::tail`): the kernel then integrates the lobe's full energy, with no cap
    /// short of the frame. 0 turns it off
    /// (the core is renormalized: its missing mass, 10 % at `radius_scale` 3 and more where
    /// `max_radius_px` cuts a wide lobe, goes into the core, and footprints are capped at
    /// `max_radius_px`). Range 0–16; default 8 (cells up to 256 px). Cost: one pyramid pass
    /// per level and one tail pass per blur, at most `tail_rings` rings of 8 taps per pixel.
    /// Measured (docs/accuracy.md, given mirror): PSNR +2.65 / +0.43 / +0.03 / +0.07 dB on
    /// hall / table / shopfront / studio; FLIP better on three, +0.0009 on shopfront.
    #[serde(default)]
    pub tail_levels: u32,
    /// Most rings of the tail. Rings of ratio √2 span the lobe from the core out to where
    /// 1 % of its mass is left (ρ ≈ 10) or the frame ends; where that takes more rings
    /// (≈ 2·log₂ of the lobe's reach over the core: up to 20 on a 4K frame), their ratio
    /// widens so that this many cover the same span, and each reads a coarser level. The
    /// cost per pixel is then bounded (8 bilinear taps a ring) however wide the lobe and
    /// however large the frame. Range 1–24; default 4: on the analytic emitter test
    /// (`tests/kernel_energy.rs`) 4 rings hold the energy within −3.7 % / +0.2 % at
    /// footprints of 250 / 1000 px (8 rings: +5.3 % / +12.5 %), profile 0.67 / 0.87 of
    /// the peak (8: 0.69 / 0.80); 2 rings lose half the energy there.
    #[serde(default = "default_tail_rings")]
    pub tail_rings: u32,
    /// How the tail's taps read the pyramid: bilinear (default) or the nearest cell. Cost:
    /// bilinear reads four cells a tap. Measured: the emitter test's profile error, and time
    /// and PSNR in the trade study (`tail nearest`).
    #[serde(default = "default_tail_reads")]
    pub tail_reads: TailReads,
    /// The finest pyramid level the tail's taps read. A ring whose taps' spacing would read
    /// a finer level lies within the core's reach (its taps are closer than 2^level
    /// pixels): its taps take the pixel's core instead of a read, so a mirror's innermost
    /// tail stays as sharp as its core. 0 reads full resolution there, rebuilding each
    /// pixel's cell from the layer, its depth and normal. Range 0–16; default 2 (rings whose
    /// taps are closer than 2.8 px, within about 3.6 px of the pixel, take the core; with
    /// `tail_stride` 4 no ring is then gathered at every pixel). Cost: on lavapipe the
    /// full-resolution path doubles every tap's cost, not only its own taps' (lanes that
    /// split on a branch run both sides); the core's taps read nothing. Measured
    /// (docs/settings.md): time and PSNR in the trade study (`tail full resolution`,
    /// `tail finest level 1`), `traced_scenes`' given-mirror variants.
    #[serde(default = "default_tail_finest_level")]
    pub tail_finest_level: u32,
    /// Pixels between the pixels the tail is gathered at, in each axis: 1 gathers every
    /// pixel's; s > 1 gathers it at one pixel of each s×s cell (`blur_tail_coarse`) and
    /// spreads it to the cell's pixels (`blur_tail_upsample`: bilinear between the four
    /// nearest gathered pixels on the pixel's own surface, by plane and normal weights on
    /// the mirror layer, scaled by each pixel's own tail mass), and a pixel with none on
    /// its surface gathers all its rings (`blur_tail_fallback`, over the pixels the
    /// upsample lists). The tail's rings read pyramid levels about as coarse as the ring is
    /// wide, so they vary slowly from pixel to pixel. Range 1–8; default 4. Cost: the
    /// tail's gathers fall by s², plus one full-resolution pass reading four gathered cells
    /// and 4 bytes a pixel for the fallback's list. Measured (docs/settings.md): hall frame 55.7 against 105.2 ms at 1
    /// on lavapipe; against the exact reference −0.20 dB and against beauty +0.07 dB (means
    /// of the shared scenes); time and PSNR in the trade study (`tail stride`).
    #[serde(default = "default_tail_stride")]
    pub tail_stride: u32,
    /// Gather the background layer's tail too: the transmitted lobe beyond the core, behind
    /// glass (with `tail_levels` > 0; the mirror layer's tail is gathered either way). Off,
    /// the background's core is renormalized as with `tail_levels` 0. Cost: one pyramid
    /// pull and one tail gather per background blur, over the whole frame. Default true.
    /// Measured (docs/settings.md): time and PSNR in the trade study (`tail mirror only`).
    #[serde(default = "default_true")]
    pub tail_background: bool,
    /// What fills the uncovered part of a reflection lobe. Default lobe-weighted
    /// irradiance, robust (the visible part at its square-root mean; `draft` takes the
    /// mean). Cost: the robust fill two `R32Float` images (8 B/px) and a square root a
    /// tap; the others none (the coverage rides in the blur's alpha). Measured in
    /// docs/accuracy.md (`shared_scenes` and `traced_scenes`' fill variants).
    pub coverage_fill: CoverageFill,
    /// Hole filling of the mirror layer before the blur. Default off (see [`HoleFill`]
    /// for the measured effect).
    pub hole_fill: HoleFill,
    /// Off-image taps count as missing coverage (else they are skipped and renormalized).
    /// Default true: +0.01 to +0.1 dB on the shared scenes. Cost: none.
    pub coverage_edges: bool,
    /// Bilateral plane-distance tolerance, fraction of depth. Range 0.001–1; default
    /// 0.02. Taps farther from the pixel's tangent plane are rejected (other surfaces).
    pub depth_tolerance: f32,
    /// Bilateral normal exponent: weight × max(0, n·n')^p. Range 0–256; default 8.
    pub normal_power: f32,
    /// Where nothing is known of a reflected ray's travel (no distance channel, an SSRT
    /// miss), it is assumed to travel this multiple of the farthest depth in the frame.
    /// Default 2.
    pub fallback_distance_scale: f32,
    /// Where no `background_distance` is given, the background is assumed this multiple
    /// of the view distance behind the glass. Default 1.
    pub background_distance_fallback: f32,
    /// Trace the mirror direction by SSRT to estimate the travel distance when the
    /// folder gives a mirror image but no `mirror_distance`. Default true.
    pub trace_missing_distance: bool,
    /// How many rays that distance trace casts ([`DistanceResolution`]). Default half.
    pub distance_resolution: DistanceResolution,
    /// SSRT parameters.
    pub ssrt: SsrtSettings,
    /// Radiance-probe parameters.
    pub probe: ProbeSettings,
    /// Radiance of rays that leave the screen and of sky pixels without a background.
    /// Linear RGB; default 0.
    pub environment: Vec3,
    /// Split-sum table resolution.
    pub lut: LutSettings,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            diffuse: DiffuseModel::Burley,
            diffuse_energy_conservation: false,
            fresnel: Fresnel::Exact,
            thin_slab: ThinSlab::SingleInterface,
            transmission_lobe: TransmissionLobe::DisneyThin,
            kernel_shape: KernelShape::Ggx,
            separable_profile: SeparableProfile::PeakMatched,
            kernel_mode: KernelMode::Separable,
            taps: 16,
            radius_scale: 3.0,
            max_radius_px: 64.0,
            tail_levels: 8,
            tail_rings: default_tail_rings(),
            tail_reads: default_tail_reads(),
            tail_finest_level: default_tail_finest_level(),
            tail_stride: default_tail_stride(),
            tail_background: true,
            coverage_fill: CoverageFill::LobeIrradianceRobust,
            hole_fill: HoleFill::Off,
            coverage_edges: true,
            depth_tolerance: 0.02,
            normal_power: 8.0,
            fallback_distance_scale: 2.0,
            background_distance_fallback: 1.0,
            trace_missing_distance: true,
            distance_resolution: DistanceResolution::Half,
            ssrt: SsrtSettings::default(),
            probe: ProbeSettings::default(),
            environment: Vec3::ZERO,
            lut: LutSettings::default(),
        }
    }
}

/// Default of [`Settings::tail_rings`] (also for settings files written before it).
fn default_tail_rings() -> u32 {
    4
}

/// Default of [`Settings::tail_finest_level`] (also for settings files written before it).
fn default_tail_finest_level() -> u32 {
    2
}

/// Default of [`Settings::tail_reads`].
fn default_tail_reads() -> TailReads {
    TailReads::Bilinear
}

fn default_tail_stride() -> u32 {
    4
}

/// Default of the switches that are on (also for settings files written before them).
fn default_true() -> bool {
    true
}

impl Settings {
    /// The core kernel's largest radius, px: `max_radius_px`; with the tail
    /// (`tail_levels` > 0) also at most `taps`, so that the core reads full resolution
    /// (stride 1) and the rest of the lobe is the tail's, from prefiltered levels.
    pub fn core_max_radius_px(&self) -> f32 {
        if self.tail_levels > 0 {
            self.max_radius_px.min(self.taps as f32)
        } else {
            self.max_radius_px
        }
    }

    /// The radius, px, that a pixel's footprint is regularized to where the screen-space
    /// Jacobian is singular (C = (JᵀS⁻¹J + I·radius_scale²/cap²)⁻¹): `max_radius_px`, or with
    /// the tail 64 frame diagonals: no cap short of the frame (a lobe far wider than the
    /// frame is flat across it, and its in-frame share of energy falls as 1/c² up to there).
    pub fn footprint_max_px(&self, width: usize, height: usize) -> f32 {
        if self.tail_levels > 0 {
            (64.0 * ((width * width + height * height) as f32).sqrt()).max(self.max_radius_px)
        } else {
            self.max_radius_px
        }
    }

    /// Check ranges; the error names the setting.
    pub fn validate(&self) -> crate::Result<()> {
        let bad = |what: &str| Err(crate::Error::InvalidSetting(what.to_string()));
        if self.tail_levels > 16 {
            return bad("tail_levels must be in 0..=16");
        }
        if !(1..=crate::pyramid::TAIL_MAX_RINGS as u32).contains(&self.tail_rings) {
            return bad("tail_rings must be in 1..=24");
        }
        if self.tail_finest_level > 16 {
            return bad("tail_finest_level must be in 0..=16");
        }
        if !(1..=8).contains(&self.tail_stride) {
            return bad("tail_stride must be in 1..=8");
        }
        if !(1..=256).contains(&self.taps) {
            return bad("taps must be in 1..=256");
        }
        if !(self.radius_scale >= 1.0 && self.radius_scale <= 10.0) {
            return bad("radius_scale must be in [1, 10]");
        }
        if !(self.max_radius_px >= 1.0 && self.max_radius_px <= 1024.0) {
            return bad("max_radius_px must be in [1, 1024]");
        }
        if !(self.ssrt.max_steps >= 1 && self.ssrt.max_steps <= 1024) {
            return bad("ssrt.max_steps must be in 1..=1024");
        }
        if !(self.ssrt.stride_px >= 0.5 && self.ssrt.stride_px <= 64.0) {
            return bad("ssrt.stride_px must be in [0.5, 64]");
        }
        if !(1..=8).contains(&self.ssrt.bounces) {
            return bad("ssrt.bounces must be in 1..=8");
        }
        if self.probe.march_steps > 1024 || self.probe.refine_steps > 16 {
            return bad("probe.march_steps must be in 0..=1024 and probe.refine_steps in 0..=16");
        }
        if !(1..=16).contains(&self.probe.prefilter_levels) || !(1..=4096).contains(&self.probe.prefilter_samples) {
            return bad("probe.prefilter_levels must be in 1..=16 and probe.prefilter_samples in 1..=4096");
        }
        if !(2..=256).contains(&self.lut.size) {
            return bad("lut.size must be in 2..=256");
        }
        if !self.environment.is_finite() {
            return bad("environment must be finite");
        }
        Ok(())
    }
}

/// Quality presets: documented bundles of settings, checked against the Pareto front of
/// the trade study (`docs/benchmarks.md`: `draft` and `reference` are on it; `balanced` is
/// dominated by `taps 2` against the exact reference, because a smaller separable core
/// leaves more of the lobe to the tail, which follows the ellipse's tilt, while against
/// the path-traced beauty 16 taps are +0.24 dB).
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// 6 taps a side, Gaussian profile, 24 SSRT steps of 4 px, 16² tables, one bounce,
    /// 16 probe-march steps, no tail, the mean coverage fill, f16 layers.
    Draft,
    /// 16 taps a side, GGX profile, 64 SSRT steps of 2 px, 32² tables, f16 layers
    /// (default; f16 matched f32 to 0.01 dB and was faster).
    #[default]
    Balanced,
    /// Exact 2D kernel, GGX profile, 256 SSRT steps of 1 px, 64² tables × 4096 samples,
    /// 3 bounces, 256 probe-march steps, every pixel's distance ray, f32 layers.
    Reference,
}

impl Preset {
    /// Whether the GPU keeps this preset's intermediate layers in f16.
    pub fn f16_layers(self) -> bool {
        self != Preset::Reference
    }

    /// The settings of this preset.
    pub fn settings(self) -> Settings {
        let mut s = Settings::default();
        match self {
            Preset::Draft => {
                s.taps = 6;
                s.kernel_shape = KernelShape::Gaussian;
                s.ssrt.max_steps = 24;
                s.ssrt.stride_px = 4.0;
                // Below about 32 steps the linear march scores better (trade study).
                s.ssrt.hiz = false;
                s.lut.size = 16;
                s.lut.samples = 256;
                s.ssrt.bounces = 1;
                s.probe.march_steps = 16;
                // The core alone: the tail is the largest cost beyond it (trade study).
                s.tail_levels = 0;
                // The mean fill: no root images (8 B/px) and no square root a tap.
                s.coverage_fill = CoverageFill::LobeIrradiance;
            }
            Preset::Balanced => {}
            Preset::Reference => {
                s.kernel_mode = KernelMode::Exact2d;
                s.ssrt.max_steps = 256;
                s.ssrt.stride_px = 1.0;
                // Every pixel along the ray, each one tested.
                s.ssrt.hiz = false;
                s.lut.size = 64;
                s.lut.samples = 4096;
                s.ssrt.bounces = 3;
                s.probe.march_steps = 256;
                s.tail_finest_level = 0;
                s.tail_stride = 1;
                s.distance_resolution = DistanceResolution::Full;
            }
        }
        s
    }
}
