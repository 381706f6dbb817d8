// Shared by every epbr pass: the frame parameters' binding, camera rays and the BSDF
// helpers. The uniform block, flags and shared constants are in interface.wgsl.
// #import shared/interface.wgsl

const PI: f32 = 3.14159265358979;
// Stands for +infinity (escaped rays): distances at or above it are infinite.
const FAR: f32 = 1e30;

@group(0) @binding(0) var<uniform> params: Params;

// (roughness, metallic, transparency, coverage) from a texel of the caller's material
// texture, packed as `params.material_channels` says.
fn unpack_material(m: vec4<f32>) -> vec4<f32> {
    let k = params.material_channels;
    return vec4<f32>(m[k.x], m[k.y], m[k.z], m[k.w]);
}

// v rounded to the nearest f16 value (ties to even), as f32, for |v| ≤ 65504: exactly
// representable, so an f16 store keeps it whatever rounding the device's conversion uses
// (WGSL leaves that open; lavapipe truncates, which biases every f16 store low by about
// 2⁻¹² of the value). Below f16's normal range the step stays 2⁻²⁴, as its subnormals'.
fn f16_nearest(v: vec4<f32>) -> vec4<f32> {
    let step = ldexp(vec4<f32>(1.0), max(frexp(v).exp, vec4<i32>(-13)) - 11);
    return round(v / step) * step;
}

// What a store into a layer whose largest value is `store_max` (a pass's STORE_MAX) keeps
// of v: saturated there, and rounded to the nearest f16 in an f16 layer (store_max ≤ 65504).
fn layer_value(v: vec4<f32>, store_max: f32) -> vec4<f32> {
    let kept = min(v, vec4<f32>(store_max));
    if (store_max < 65505.0) {
        return f16_nearest(kept);
    }
    return kept;
}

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

// Luminance 0.2126R + 0.7152G + 0.0722B (epbr_core::metrics::luminance).
fn luminance(c: vec3<f32>) -> f32 {
    return dot(c, vec3<f32>(0.2126, 0.7152, 0.0722));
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

// Camera-space point → continuous pixel coordinates (centres at +0.5); p in front of the
// camera (p.z < 0).
fn project(p: vec3<f32>) -> vec2<f32> {
    let w = -p.z;
    return vec2<f32>(p.x / w * params.focal_px + f32(params.size.x) * 0.5, f32(params.size.y) * 0.5 - p.y / w * params.focal_px);
}

// The GGX normal distribution D(n·h) (epbr_core::bsdf::ggx_d).
fn ggx_d(n_dot_h: f32, alpha: f32) -> f32 {
    let a2 = alpha * alpha;
    let c = clamp(n_dot_h, 0.0, 1.0);
    let d = c * c * (a2 - 1.0) + 1.0;
    return a2 / (PI * d * d);
}

fn in_image(p: vec2<i32>) -> bool {
    return p.x >= 0 && p.y >= 0 && p.x < i32(params.size.x) && p.y < i32(params.size.y);
}

// w times the bilateral weight of a point `plane` tol·depth units off the centre's tangent
// plane whose normal's cosine to the centre's is `facing` (clamped at 0 by the caller):
// exp(−plane²)·facing^normal_power (epbr_core::reference::Geometry::bilateral).
fn bilateral_weight(w: f32, plane: f32, facing: f32) -> f32 {
    return w * exp(-plane * plane) * pow(facing, params.normal_power);
}
