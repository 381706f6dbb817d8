// Generated from crates/epbr-gpu/src/params.rs by `epbr_gpu::params::interface_wgsl`: do not edit.
// The uniform block, the FLAG_* bits and the constants the shaders share with the CPU reference.

struct Params {
    size: vec2<u32>, // @0: Width, height in pixels.
    focal_px: f32, // @8: Focal length in pixels.
    max_depth: f32, // @12: Farthest surface distance in the frame.
    environment: vec4<f32>, // @16: Environment radiance (rgb, a unused).
    taps: u32, // @32: Taps per side of a separable pass.
    reserved: u32, // @36: Unused (the kernel profile is the blur and tail pipelines' `KERNEL_SHAPE` constant); keeps the vec4 fields 16-byte aligned.
    radius_scale: f32, // @40: Radius in units of the lobe scale.
    max_radius_px: f32, // @44: Largest radius, px.
    depth_tolerance: f32, // @48: Bilateral plane tolerance.
    normal_power: f32, // @52: Bilateral normal exponent.
    fallback_far: f32, // @56: Travel distance where nothing is known.
    background_fallback: f32, // @60: Background distance as a multiple of view distance.
    transmission_roughness_scale: f32, // @64: Transmission roughness / surface roughness.
    flags: u32, // @68: `FLAG_*` bits.
    lut_size: u32, // @72: Split-sum table size.
    ssrt_max_steps: u32, // @76: SSRT steps.
    ssrt_stride: f32, // @80: SSRT stride, px.
    ssrt_thickness: f32, // @84: SSRT thickness, fraction of depth.
    ssrt_refine: u32, // @88: SSRT bisection steps.
    ssrt_max_distance_scale: f32, // @92: SSRT longest ray in units of max depth.
    probe_x: vec4<f32>, // @96: Camera → probe rotation, column 0 (w unused): local = mat3(probe_x, probe_y, probe_z)·x + probe_origin.xyz.
    probe_y: vec4<f32>, // @112: Column 1.
    probe_z: vec4<f32>, // @128: Column 2.
    probe_origin: vec4<f32>, // @144: Camera centre in probe space (xyz); w: largest finite probe distance.
    probe_steps: u32, // @160: Probe march steps.
    probe_refine: u32, // @164: Probe march bisection steps.
    probe_start_cos: f32, // @168: Cosine of one probe texel's diagonal (crossings nearer the start are ignored).
    probe_levels: u32, // @172: Prefiltered probe levels.
    probe_samples: u32, // @176: GGX samples per prefiltered texel.
    footprint_max_px: f32, // @180: The radius, px, footprints are regularized to (`Settings::footprint_max_px`).
    tail_rings: u32, // @184: Most rings of the lobe's tail (`Settings::tail_rings`).
    tail_stride: u32, // @188: Pixels between the pixels the tail is gathered at (`Settings::tail_stride`).
    material_channels: vec4<u32>, // @192: Which channel of the material texture holds roughness, metallic, transparency and coverage (0 = r … 3 = a).
    clip_to_view: mat4x4<f32>, // @208: Clip space → camera space (the inverse projection), for a hardware depth buffer.
    depth_clear: vec4<f32>, // @272: x: the value the hardware depth buffer was cleared to (nothing hit); yzw unused.
}

const FLAG_MIRROR_DISTANCE: u32 = 1u; // `distances.r` holds mirror travel distances.
const FLAG_BACKGROUND_DISTANCE: u32 = 2u; // `distances.g` holds background distances.
const FLAG_TRACED_DISTANCE: u32 = 4u; // The traced texture's alpha holds SSRT hit distances.
const FLAG_BURLEY: u32 = 8u; // Burley diffuse.
const FLAG_ENERGY_CONSERVATION: u32 = 16u; // Diffuse weighted by 1 − E_spec.
const FLAG_SINGLE_INTERFACE: u32 = 32u; // Single-interface thin slab.
const FLAG_BACKGROUND_GIVEN: u32 = 64u; // A background image is bound for empty pixels.
const FLAG_FILL_IRRADIANCE: u32 = 128u; // The blurred mirror's alpha is coverage; fill the rest with irradiance.
const FLAG_MISS_IRRADIANCE: u32 = 256u; // SSRT misses return the pixel's irradiance.
const FLAG_FILL_LOBE: u32 = 512u; // The fill of uncovered lobe parts is weighted by sin²(2·atan α).
const FLAG_PROBE: u32 = 1024u; // Misses read the radiance probe.
const FLAG_PROBE_DISTANCE: u32 = 2048u; // The probe has a distance map (parallax-corrected lookups).
const FLAG_PROBE_FILL: u32 = 4096u; // Uncovered lobe parts take the prefiltered probe.
const FLAG_EMISSION: u32 = 8192u; // An emission image is bound.
const FLAG_RESHADE: u32 = 16384u; // SSRT hits are re-shaded for the ray's view from the probe.
const FLAG_COVERAGE: u32 = 32768u; // The material texture's alpha is the pixel's coverage.
const FLAG_SSRT_TANGENT_PLANES: u32 = 65536u; // SSRT compares rays with each pixel's tangent plane (`ssrt.tangent_planes`).
const FLAG_SSRT_BACK_FACES: u32 = 131072u; // SSRT hits on pixels facing away from the ray are kept and a ray leaving a surface from behind hits it (`BackFaceHit::MirroredNormal`); else both march on.
const FLAG_SSRT_BILINEAR_HITS: u32 = 262144u; // SSRT hits read the radiance bilinearly where the ray met the surface (`HitFilter::Bilinear`).
const FLAG_PROBE_FAR_SIDE: u32 = 524288u; // A probe march that ends hidden returns the far side of the silhouette it went behind (`HiddenRay::FarSide`); else the nearer surface at the crossing.
const FLAG_DISTANCE_CELLS: u32 = 1048576u; // The mirror's travel distances are per 2×2 cell (`trace_distance_cells`, `DistanceResolution::Half`).
const FLAG_EXACT_FRESNEL: u32 = 2097152u; // Dielectrics reflect with the exact Fresnel (the tables' dielectric channel, `Fresnel::Exact`); else Schlick's A·0.04 + B.
const FLAG_PEAK_MATCHED_PROFILE: u32 = 4194304u; // The separable passes' GGX profile is the marginal at scale PEAK_MATCHED_PROFILE_SCALE·c (`SeparableProfile::PeakMatched`); else at c.
const FLAG_FILL_ROBUST: u32 = 8388608u; // Uncovered lobe parts take the visible part at its square-root mean's luminance (`CoverageFill::LobeIrradianceRobust`; `mirror_root_tex`).
const FLAG_IRRADIANCE_SHADED: u32 = 16777216u; // E holds the material's own diffuse response (`SceneFeatures::irradiance_shaded`): the coverage fill takes E / max(B_d, BURLEY_MIN).

const ALPHA_MIN: f32 = 0.001; // epbr_core::bsdf::ALPHA_MIN
const COS_MIN: f32 = 0.0001; // epbr_core::bsdf::COS_MIN
const BURLEY_MIN: f32 = 0.001; // epbr_core::reference::composite::BURLEY_MIN
const DIELECTRIC_F0: f32 = 0.04; // epbr_core::bsdf::DIELECTRIC_F0
const DISTANCE_ESCAPE: f32 = 1000000000.0; // epbr_core::sanitize::DISTANCE_ESCAPE
const GAUSSIAN_KAPPA: f32 = 0.8493218; // epbr_core::kernel::GAUSSIAN_KAPPA
const PEAK_MATCHED_PROFILE_SCALE: f32 = 0.8862269; // epbr_core::kernel::PEAK_MATCHED_PROFILE_SCALE
const F16_MAX: f32 = 65504.0; // epbr_core::exposure::F16_MAX
const TAIL_TAPS: u32 = 8u; // epbr_core::pyramid::TAIL_TAPS
const TAIL_MAX_RINGS: u32 = 24u; // epbr_core::pyramid::TAIL_MAX_RINGS
const TAIL_LAST_MASS: f32 = 0.01; // epbr_core::pyramid::TAIL_LAST_MASS
const TAIL_UPSAMPLE_MIN_WEIGHT: f32 = 0.01; // epbr_core::pyramid::TAIL_UPSAMPLE_MIN_WEIGHT
const RING_STEP: f32 = 0.70710677; // epbr_core::pyramid::RING_STEP
const TAIL_NORMAL_HALF_STEPS: vec3<u32> = vec3<u32>(1023u, 1023u, 511u); // epbr_core::pyramid::TAIL_NORMAL_HALF_STEPS
const FAR_SIDE_HALF_STEPS: u32 = 2u; // epbr_core::probe::FAR_SIDE_HALF_STEPS
const RING_HALF_STEP: vec2<f32> = vec2<f32>(0.9238795, 0.38268343); // epbr_core::pyramid::RING_HALF_STEP
