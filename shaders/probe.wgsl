// The radiance probe's passes. Mirrors epbr_core::reference::probe:
// `probe_import` (the caller's equirect probe into the compositor's mip chain and distance
// map, as Probe::new sanitizes it), `probe_import_cube` (a cube probe resampled to equirect,
// nearest texel: probe_import_cube), `probe_downsample` (box mip k → k+1),
// `prefilter_probe` (one GGX-prefiltered level), `irradiance_probe` (the probe's own
// cosine-weighted irradiance, which normalizes the prefiltered fill).
// #import shared/common.wgsl
// #import shared/probe.wgsl

@group(0) @binding(1) var source_tex: texture_2d<f32>;            // caller's radiance / mip k
@group(0) @binding(2) var source_distance_tex: texture_2d<f32>;   // caller's distance map
@group(0) @binding(3) var source_cube: texture_cube<f32>;
@group(0) @binding(4) var source_distance_cube: texture_cube<f32>;
@group(0) @binding(5) var cube_sampler: sampler;
@group(0) @binding(6) var mips_tex: texture_2d<f32>;              // all box mips (prefilter)
@group(0) @binding(7) var radiance_out: texture_storage_2d<rgba32float, write>;
@group(0) @binding(8) var distance_out: texture_storage_2d<r32float, write>;

// Radiance as sanitize_radiance: NaN → 0, clamped to [0, 1e30].
fn sanitize_rgb(v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(sanitize_value(v.x), sanitize_value(v.y), sanitize_value(v.z));
}

fn sanitize_value(x: f32) -> f32 {
    // NaN fails every comparison: select(0, x, x ≥ 0) maps it (and negatives) to 0.
    return min(select(0.0, x, x >= 0.0), 1e30);
}

// Distance as sanitize_distance: NaN or ≤ 0 → 0, ≥ 1e9 → FAR (escapes).
fn sanitize_distance(x: f32) -> f32 {
    if (!(x > 0.0)) {
        return 0.0;
    }
    return select(x, FAR, x >= DISTANCE_ESCAPE);
}

// As reference::probe::sanitize_probe_distance: a negative value −d marks a thin surface
// at d (an emitter plane), kept negative.
fn sanitize_probe_distance(x: f32) -> f32 {
    if (x < 0.0) {
        let d = sanitize_distance(-x);
        return select(-d, d, d >= FAR);
    }
    return sanitize_distance(x);
}

@compute @workgroup_size(8, 8, 1)
fn probe_import(@builtin(global_invocation_id) gid: vec3<u32>) {
    let size = textureDimensions(radiance_out);
    if (gid.x >= size.x || gid.y >= size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    textureStore(radiance_out, c, vec4<f32>(sanitize_rgb(textureLoad(source_tex, c, 0).rgb), 1.0));
    var d = FAR;
    if (has_flag(FLAG_PROBE_DISTANCE)) {
        d = sanitize_probe_distance(textureLoad(source_distance_tex, c, 0).r);
    }
    textureStore(distance_out, c, vec4<f32>(d, 0.0, 0.0, 0.0));
}

@compute @workgroup_size(8, 8, 1)
fn probe_import_cube(@builtin(global_invocation_id) gid: vec3<u32>) {
    let size = textureDimensions(radiance_out);
    if (gid.x >= size.x || gid.y >= size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    let uv = (vec2<f32>(gid.xy) + 0.5) / vec2<f32>(size);
    let dir = equirect_dir(uv);
    let rgb = textureSampleLevel(source_cube, cube_sampler, dir, 0.0).rgb;
    textureStore(radiance_out, c, vec4<f32>(sanitize_rgb(rgb), 1.0));
    var d = FAR;
    if (has_flag(FLAG_PROBE_DISTANCE)) {
        d = sanitize_probe_distance(textureSampleLevel(source_distance_cube, cube_sampler, dir, 0.0).r);
    }
    textureStore(distance_out, c, vec4<f32>(d, 0.0, 0.0, 0.0));
}

@compute @workgroup_size(8, 8, 1)
fn probe_downsample(@builtin(global_invocation_id) gid: vec3<u32>) {
    let size = textureDimensions(radiance_out);
    if (gid.x >= size.x || gid.y >= size.y) {
        return;
    }
    let src_size = vec2<i32>(textureDimensions(source_tex, 0));
    let c = vec2<i32>(gid.xy);
    var sum = vec3<f32>(0.0);
    var n = 0.0;
    for (var k = 0; k < 4; k = k + 1) {
        let p = 2 * c + vec2<i32>(k & 1, k >> 1u);
        if (p.x < src_size.x && p.y < src_size.y) {
            sum = sum + textureLoad(source_tex, p, 0).rgb;
            n = n + 1.0;
        }
    }
    textureStore(radiance_out, c, vec4<f32>(sum / n, 1.0));
}

fn radical_inverse(i: u32) -> f32 {
    return f32(reverseBits(i)) / 4294967296.0;
}

// Trilinear read of the box mips at fractional level `lod`.
fn sample_mips(dir: vec3<f32>, lod: f32) -> vec3<f32> {
    let top = i32(textureNumLevels(mips_tex)) - 1;
    let f = clamp(lod, 0.0, f32(top));
    let k0 = min(i32(floor(f)), top);
    let k1 = min(k0 + 1, top);
    let t = f - f32(k0);
    return probe_sample(mips_tex, k0, dir) * (1.0 - t) + probe_sample(mips_tex, k1, dir) * t;
}

fn basis(n: vec3<f32>) -> mat2x3<f32> {
    let sign = select(-1.0, 1.0, n.z >= 0.0);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    return mat2x3<f32>(vec3<f32>(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x), vec3<f32>(b, sign + n.y * n.y * a, -n.y));
}

// One level k of the prefiltered pyramid, at the size of mip k, roughness k/(L − 1): the
// level follows from the output size (mip k of the largest extent M is M >> k).
@compute @workgroup_size(8, 8, 1)
fn prefilter_probe(@builtin(global_invocation_id) gid: vec3<u32>) {
    let size = textureDimensions(radiance_out);
    if (gid.x >= size.x || gid.y >= size.y) {
        return;
    }
    let base = textureDimensions(mips_tex, 0);
    let level = i32(firstLeadingBit(max(base.x, base.y))) - i32(firstLeadingBit(max(size.x, size.y)));
    let roughness = f32(level) / f32(max(params.probe_levels, 2u) - 1u);
    let alpha = alpha_from_roughness(roughness);
    let omega_texel = 4.0 * PI / f32(base.x * base.y);
    let n_samples = max(params.probe_samples, 1u);
    let n = equirect_dir((vec2<f32>(gid.xy) + 0.5) / vec2<f32>(size));
    let tb = basis(n);
    var sum = vec3<f32>(0.0);
    var weight = 0.0;
    for (var k = 0u; k < n_samples; k = k + 1u) {
        let u1 = (f32(k) + 0.5) / f32(n_samples);
        let u2 = radical_inverse(k);
        let cos2 = (1.0 - u1) / (1.0 + (alpha * alpha - 1.0) * u1);
        let cos_h = sqrt(max(cos2, 0.0));
        let sin_h = sqrt(max(1.0 - cos2, 0.0));
        let phi = 2.0 * PI * u2;
        let h = tb[0] * (sin_h * cos(phi)) + tb[1] * (sin_h * sin(phi)) + n * cos_h;
        let l = 2.0 * dot(n, h) * h - n;
        let n_dot_l = dot(n, l);
        if (n_dot_l <= 0.0) {
            continue;
        }
        let omega_s = 4.0 / (f32(n_samples) * max(ggx_d(cos_h, alpha), 1e-30));
        let lod = max(0.5 * log2(omega_s / omega_texel) + 1.0, 0.0);
        sum = sum + sample_mips(l, lod) * n_dot_l;
        weight = weight + n_dot_l;
    }
    var out = probe_sample(mips_tex, 0, n);
    if (weight > 0.0) {
        out = sum / weight;
    }
    textureStore(radiance_out, vec2<i32>(gid.xy), vec4<f32>(out, 1.0));
}

// Pass `irradiance_probe`: the cosine-weighted mean radiance around each texel's direction
// (E/π as the probe sees it), cosine-distributed Hammersley samples reading the box mips at
// lod = ½·log₂(Ω_s/Ω_texel) + 1, Ω_s = π/(N·cos θ).
@compute @workgroup_size(8, 8, 1)
fn irradiance_probe(@builtin(global_invocation_id) gid: vec3<u32>) {
    let size = textureDimensions(radiance_out);
    if (gid.x >= size.x || gid.y >= size.y) {
        return;
    }
    let base = textureDimensions(mips_tex, 0);
    let omega_texel = 4.0 * PI / f32(base.x * base.y);
    let n_samples = max(params.probe_samples, 1u);
    let n = equirect_dir((vec2<f32>(gid.xy) + 0.5) / vec2<f32>(size));
    let tb = basis(n);
    var sum = vec3<f32>(0.0);
    for (var k = 0u; k < n_samples; k = k + 1u) {
        let u1 = (f32(k) + 0.5) / f32(n_samples);
        let u2 = radical_inverse(k);
        let r = sqrt(u1);
        let phi = 2.0 * PI * u2;
        let z = sqrt(max(1.0 - u1, 0.0));
        let l = tb[0] * (r * cos(phi)) + tb[1] * (r * sin(phi)) + n * z;
        let omega_s = PI / (f32(n_samples) * max(z, 1e-6));
        let lod = max(0.5 * log2(omega_s / omega_texel) + 1.0, 0.0);
        sum = sum + sample_mips(l, lod);
    }
    textureStore(radiance_out, vec2<i32>(gid.xy), vec4<f32>(sum / f32(n_samples), 1.0));
}
