// Shared by every epbr pass: frame parameters, camera rays and the BSDF helpers.
// Prepended to each pass file by crates/epbr-gpu/src/shaders.rs.

// Keep in sync with `GpuParams` in crates/epbr-gpu/src/params.rs.
struct Params {
    size: vec2<u32>,
    focal_px: f32,
    max_depth: f32,
    environment: vec4<f32>,
    taps: u32,
    kernel_shape: u32,          // 0 Gaussian, 1 GGX
    radius_scale: f32,
    max_radius_px: f32,
    depth_tolerance: f32,
    normal_power: f32,
    fallback_far: f32,          // travel distance assumed where nothing is known
    background_fallback: f32,   // background distance as a multiple of the view distance
    transmission_roughness_scale: f32,
    flags: u32,
    lut_size: u32,
    ssrt_max_steps: u32,
    ssrt_stride: f32,
    ssrt_thickness: f32,
    ssrt_refine: u32,
    ssrt_max_distance_scale: f32,
    // Camera space → probe space: local = mat3(probe_x, probe_y, probe_z)·x + probe_origin.xyz.
    probe_x: vec4<f32>,
    probe_y: vec4<f32>,
    probe_z: vec4<f32>,
    probe_origin: vec4<f32>,    // w: largest finite probe distance
    probe_steps: u32,
    probe_refine: u32,
    probe_start_cos: f32,
    probe_levels: u32,
    probe_samples: u32,
    footprint_max_px: f32,      // footprints are regularized to this radius
    tail_rings: u32,            // most rings of the lobe's tail
    pad0: u32,
}

const FLAG_MIRROR_DISTANCE: u32 = 1u;      // distances.r is given
const FLAG_BACKGROUND_DISTANCE: u32 = 2u;  // distances.g is given
const FLAG_TRACED_DISTANCE: u32 = 4u;      // traced.a holds SSRT hit distances
const FLAG_BURLEY: u32 = 8u;
const FLAG_ENERGY_CONSERVATION: u32 = 16u;
const FLAG_SINGLE_INTERFACE: u32 = 32u;
const FLAG_BACKGROUND_GIVEN: u32 = 64u;
const FLAG_FILL_IRRADIANCE: u32 = 128u;    // mirror.a is coverage; fill the rest with E
const FLAG_FILL_LOBE: u32 = 512u;          // ... weighted by sin²(2·atan α)
const FLAG_MISS_IRRADIANCE: u32 = 256u;    // SSRT misses return the pixel's irradiance
const FLAG_PROBE: u32 = 1024u;             // misses read the radiance probe
const FLAG_PROBE_DISTANCE: u32 = 2048u;    // ... parallax-corrected by its distance map
const FLAG_PROBE_FILL: u32 = 4096u;        // uncovered lobe parts take the prefiltered probe
const FLAG_EMISSION: u32 = 8192u;          // an emission image is bound
const FLAG_RESHADE: u32 = 16384u;          // SSRT hits are re-shaded for the ray's view
const FLAG_COVERAGE: u32 = 32768u;         // material.a is the pixel's coverage

const PI: f32 = 3.14159265358979;
const ALPHA_MIN: f32 = 1e-3;
const COS_MIN: f32 = 1e-4;
const DIELECTRIC_F0: f32 = 0.04;
// Stands for +infinity (escaped rays): distances at or above it are infinite.
const FAR: f32 = 1e30;
const DISTANCE_ESCAPE: f32 = 1e9;
const GAUSSIAN_KAPPA: f32 = 0.8493218;

@group(0) @binding(0) var<uniform> params: Params;

fn has_flag(f: u32) -> bool {
    return (params.flags & f) != 0u;
}

fn clamp_cos(c: f32) -> f32 {
    return clamp(c, COS_MIN, 1.0);
}

fn alpha_from_roughness(r: f32) -> f32 {
    let c = clamp(r, 0.0, 1.0);
    return max(c * c, ALPHA_MIN);
}

fn mirror_direction(n: vec3<f32>, v: vec3<f32>) -> vec3<f32> {
    return 2.0 * dot(n, v) * n - v;
}

// Unit camera-space view ray through continuous pixel (i, j) (centre at +0.5).
fn ray_dir(i: f32, j: f32) -> vec3<f32> {
    let f = params.focal_px;
    let x = (i + 0.5) - f32(params.size.x) * 0.5;
    let y = f32(params.size.y) * 0.5 - (j + 0.5);
    return normalize(vec3<f32>(x / f, y / f, -1.0));
}

// Weight of E in the estimate of a lobe part without data, as
// epbr_core::reference::uncovered_irradiance_weight: 1 (irradiance fill), sin²(2·atan α)
// (lobe-weighted fill) or 0 (renormalize).
fn uncovered_irradiance_weight(r: f32) -> f32 {
    if (has_flag(FLAG_FILL_LOBE)) {
        let s = sin(2.0 * atan(alpha_from_roughness(r)));
        return s * s;
    }
    return select(0.0, 1.0, has_flag(FLAG_FILL_IRRADIANCE));
}

fn in_image(p: vec2<i32>) -> bool {
    return p.x >= 0 && p.y >= 0 && p.x < i32(params.size.x) && p.y < i32(params.size.y);
}
