// Radiance-probe lookups: equirect mapping, bilinear and nearest reads, the
// distance-impostor march. Mirrors epbr_core::reference::probe. Prepended after
// common.wgsl to the passes that read the probe (ssrt.wgsl, probe.wgsl).
// #import shared/common.wgsl

// (u, v) of a local direction: u = 0.5 + atan2(l.x, −l.z)/(2π), v = acos(l.y)/π.
fn equirect_uv(dir: vec3<f32>) -> vec2<f32> {
    var l = vec3<f32>(0.0, 1.0, 0.0);
    let len2 = dot(dir, dir);
    if (len2 > 0.0 && len2 < FAR) {
        l = dir * inverseSqrt(len2);
    }
    // At a pole u is undefined (atan2(±0, ±0) differs between drivers): 0.5.
    var u = 0.5;
    if (l.x != 0.0 || l.z != 0.0) {
        u = 0.5 + atan2(l.x, -l.z) / (2.0 * PI);
    }
    return vec2<f32>(u, acos(clamp(l.y, -1.0, 1.0)) / PI);
}

// The unit local direction at (u, v).
fn equirect_dir(uv: vec2<f32>) -> vec3<f32> {
    let phi = (uv.x - 0.5) * 2.0 * PI;
    let theta = uv.y * PI;
    return vec3<f32>(sin(theta) * sin(phi), cos(theta), -sin(theta) * cos(phi));
}

fn probe_texel(tex: texture_2d<f32>, level: i32, size: vec2<i32>, i: i32, j: i32) -> vec3<f32> {
    let x = ((i % size.x) + size.x) % size.x;
    let y = clamp(j, 0, size.y - 1);
    return textureLoad(tex, vec2<i32>(x, y), level).rgb;
}

// Size of mip `level`: max(size₀ >> level, 1). (Computed, not queried: lavapipe answered
// textureDimensions(t, level) with 0 for a texture passed as a function argument.)
fn probe_level_size(tex: texture_2d<f32>, level: i32) -> vec2<i32> {
    return max(vec2<i32>(textureDimensions(tex, 0)) >> vec2<u32>(u32(level)), vec2<i32>(1));
}

// Bilinear read at continuous texel coordinates (centres at +0.5): u wraps, v clamps.
fn probe_bilinear(tex: texture_2d<f32>, level: i32, x: f32, y: f32) -> vec3<f32> {
    let size = probe_level_size(tex, level);
    let fx = x - 0.5;
    let fy = y - 0.5;
    let x0 = floor(fx);
    let y0 = floor(fy);
    let tx = fx - x0;
    let ty = fy - y0;
    let i0 = i32(x0);
    let j0 = i32(y0);
    let top = probe_texel(tex, level, size, i0, j0) * (1.0 - tx) + probe_texel(tex, level, size, i0 + 1, j0) * tx;
    let bottom =
        probe_texel(tex, level, size, i0, j0 + 1) * (1.0 - tx) + probe_texel(tex, level, size, i0 + 1, j0 + 1) * tx;
    return top * (1.0 - ty) + bottom * ty;
}

// Bilinear read of mip `level` along a local direction (ProbeImage::sample).
fn probe_sample(tex: texture_2d<f32>, level: i32, dir: vec3<f32>) -> vec3<f32> {
    let uv = equirect_uv(dir);
    let size = vec2<f32>(probe_level_size(tex, level));
    return probe_bilinear(tex, level, uv.x * size.x, uv.y * size.y);
}

// Nearest-texel signed distance along a local direction: negative marks a thin surface;
// FAR where the ray escapes (Probe::signed_distance_along).
fn probe_signed_distance(tex: texture_2d<f32>, dir: vec3<f32>) -> f32 {
    let uv = equirect_uv(dir);
    let size = vec2<i32>(textureDimensions(tex, 0));
    let i = ((i32(floor(uv.x * f32(size.x))) % size.x) + size.x) % size.x;
    let j = clamp(i32(floor(uv.y * f32(size.y))), 0, size.y - 1);
    let d = textureLoad(tex, vec2<i32>(i, j), 0).r;
    return select(d, FAR, d >= DISTANCE_ESCAPE);
}

// Nearest-texel distance along a local direction; FAR where the ray escapes
// (Probe::distance_along).
fn probe_distance(tex: texture_2d<f32>, dir: vec3<f32>) -> f32 {
    return abs(probe_signed_distance(tex, dir));
}

fn probe_inside(tex: texture_2d<f32>, x: vec3<f32>) -> bool {
    return length(x) < probe_distance(tex, x);
}

// x normalized, else fallback where x is zero (glam's Vec3::normalize_or).
fn normalize_or(x: vec3<f32>, fallback: vec3<f32>) -> vec3<f32> {
    if (dot(x, x) > 0.0) {
        return normalize(x);
    }
    return fallback;
}

// Local direction of the march's point at parameter s (t = scale·s/(1 − s)).
fn probe_march_dir(p: vec3<f32>, r: vec3<f32>, scale: f32, s: f32) -> vec3<f32> {
    return normalize_or(p + r * (scale * s / (1.0 - s)), r);
}

// The far side of a silhouette a ray went behind between s_prev (the last step, in the
// open) and lo (the refined crossing's open side), seen along edge: back from lo in half
// steps until two texels off the silhouette, at most to s_prev
// (epbr_core::reference::probe::far_side).
fn probe_far_side(p: vec3<f32>, r: vec3<f32>, scale: f32, edge: vec3<f32>, lo: f32, s_prev: f32, step: f32) -> vec3<f32> {
    let two_texels = 2.0 * params.probe_start_cos * params.probe_start_cos - 1.0;
    var s = lo;
    for (var k = 0u; k < FAR_SIDE_HALF_STEPS; k = k + 1u) {
        if (s <= s_prev || dot(probe_march_dir(p, r, scale, s), edge) <= two_texels) {
            break;
        }
        s = max(s - 0.5 * step, s_prev);
    }
    return probe_march_dir(p, r, scale, s);
}

// The distance-impostor march (epbr_core::reference::probe::probe_march): from local point
// p along unit local direction r, the first t where |p + t·r| reaches the probe's
// distance within the SSRT thickness (else the ray passed behind a nearer surface and the
// march goes on; a ray that ends hidden returns, with FLAG_PROBE_FAR_SIDE, the far side of
// the first silhouette it went behind, else that first rejected crossing); t = a·s/(1 − s)
// with s uniform up to t = a + max distance. Returns the local
// lookup direction (xyz) and the travel distance (w, FAR when the ray escapes: along r, or
// along its end point where the probe sees a surface along r that the ray passed by).
fn probe_march(tex: texture_2d<f32>, p: vec3<f32>, r: vec3<f32>) -> vec4<f32> {
    let escape = vec4<f32>(r, FAR);
    let max_distance = params.probe_origin.w;
    if (!has_flag(FLAG_PROBE_DISTANCE) || max_distance <= 0.0 || params.probe_steps == 0u) {
        return escape;
    }
    let a = length(p);
    let scale = max(a, 1e-3 * max_distance);
    let t_end = a + max_distance;
    let s_end = t_end / (scale + t_end);
    let start = p / max(a, 1e-30);
    var s_prev = 0.0;
    var was_inside = true;
    var hidden = escape;
    var has_hidden = false;
    for (var k = 1u; k <= params.probe_steps; k = k + 1u) {
        let s = s_end * f32(k) / f32(params.probe_steps);
        let x = p + r * (scale * s / (1.0 - s));
        if (a > 0.0 && dot(normalize_or(x, r), start) > params.probe_start_cos) {
            s_prev = s;
            continue;
        }
        let now_inside = probe_inside(tex, x);
        if (was_inside && !now_inside) {
            var lo = s_prev;
            var hi = s;
            for (var b = 0u; b < params.probe_refine; b = b + 1u) {
                let mid = 0.5 * (lo + hi);
                if (probe_inside(tex, p + r * (scale * mid / (1.0 - mid)))) {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let t = scale * hi / (1.0 - hi);
            let hit = p + r * t;
            let dir = normalize_or(hit, r);
            let d_hit = probe_signed_distance(tex, hit);
            if (d_hit < 0.0) {
                // A thin surface is hit only through its front (Probe::probe_march).
                let before = p + r * (scale * lo / (1.0 - lo));
                let d_before = probe_signed_distance(tex, before);
                if (d_before < 0.0 && length(before) < -d_before) {
                    return vec4<f32>(dir, t);
                }
            } else if (length(hit) <= (1.0 + params.ssrt_thickness) * d_hit) {
                return vec4<f32>(dir, t);
            } else if (!has_hidden) {
                if (has_flag(FLAG_PROBE_FAR_SIDE)) {
                    let step = s_end / f32(params.probe_steps);
                    hidden = vec4<f32>(probe_far_side(p, r, scale, dir, lo, s_prev, step), t);
                } else {
                    hidden = vec4<f32>(dir, t);
                }
                has_hidden = true;
            }
        }
        was_inside = now_inside;
        s_prev = s;
    }
    if (was_inside) {
        // In the open at the end: the sky along r, unless the probe sees a surface along r
        // that the ray passed by; then the open sky where the ray ends.
        if (probe_distance(tex, r) < FAR) {
            return vec4<f32>(normalize_or(p + r * t_end, r), FAR);
        }
        return escape;
    }
    return hidden;
}

// Prefiltered radiance along `dir` for roughness r: linear between the levels around
// r·(L − 1) (ProbePyramid::sample_rough).
fn probe_rough(tex: texture_2d<f32>, dir: vec3<f32>, roughness: f32) -> vec3<f32> {
    let levels = i32(params.probe_levels);
    if (levels <= 1) {
        return probe_sample(tex, 0, dir);
    }
    let f = clamp(roughness, 0.0, 1.0) * f32(levels - 1);
    let k0 = min(i32(floor(f)), levels - 2);
    let t = f - f32(k0);
    return probe_sample(tex, k0, dir) * (1.0 - t) + probe_sample(tex, k0 + 1, dir) * t;
}

// The prefiltered lobe relit by the pixel's own irradiance: lobe·E/predicted per channel,
// E where the probe predicts no light, saturating at 1e30; every product stays finite
// (epbr_core::reference::probe::normalized_fill).
fn normalized_channel(p: f32, e: f32, q: f32) -> f32 {
    if (!(q > e * 1e-30)) {
        return e;
    }
    let ratio = e / q;
    if (p * (ratio * 1e-30) >= 1.0) {
        return 1e30;
    }
    return p * ratio;
}

fn normalized_fill(lobe: vec3<f32>, irradiance: vec3<f32>, predicted: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(
        normalized_channel(lobe.x, irradiance.x, predicted.x),
        normalized_channel(lobe.y, irradiance.y, predicted.y),
        normalized_channel(lobe.z, irradiance.z, predicted.z),
    );
}
