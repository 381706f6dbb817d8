// Pass `composite`: I = (1−T)(1−M)·A·E·B_d + (A_lut·F0 + B_lut)·mirror + T·W_t·background·A
// + emission;
// pixels without a surface show the background (else the environment).
// Mirrors epbr_core::reference::composite. Entry point `estimate_radiance` (mirrors
// epbr_core::reference::estimate_radiance) writes the composite without its specular
// term, background unblurred: SSRT's radiance when the folder has none.
// {{LAYERS}} blocks are compiled only in the variant that writes the layers;
// {{STORAGE_FORMAT}} is the outputs' format (the caller's: rgba32float or rgba16float).
// #import shared/common.wgsl
// #import shared/lut.wgsl

@group(0) @binding(1) var albedo_tex: texture_2d<f32>;
@group(0) @binding(2) var normal_tex: texture_2d<f32>;
@group(0) @binding(3) var depth_tex: texture_2d<f32>;
@group(0) @binding(4) var material_tex: texture_2d<f32>;
@group(0) @binding(5) var irradiance_tex: texture_2d<f32>;
@group(0) @binding(6) var mirror_tex: texture_2d<f32>;
@group(0) @binding(7) var background_tex: texture_2d<f32>;     // blurred
@group(0) @binding(8) var sky_tex: texture_2d<f32>;            // unblurred background
@group(0) @binding(9) var lut_tex: texture_2d<f32>;            // A, B, W_t two, W_t single
@group(0) @binding(10) var burley_tex: texture_2d<f32>;
@group(0) @binding(11) var image_out: texture_storage_2d<{{STORAGE_FORMAT}}, write>;
@group(0) @binding(15) var emission_tex: texture_2d<f32>;       // FLAG_EMISSION
@group(0) @binding(16) var probe_fill_tex: texture_2d<f32>;     // FLAG_PROBE_FILL
@group(0) @binding(17) var mirror_root_tex: texture_2d<f32>;    // FLAG_FILL_ROBUST: Σ w·√Y / Σ w
// #if LAYERS
@group(0) @binding(12) var diffuse_out: texture_storage_2d<{{STORAGE_FORMAT}}, write>;
@group(0) @binding(13) var specular_out: texture_storage_2d<{{STORAGE_FORMAT}}, write>;
@group(0) @binding(14) var transmission_out: texture_storage_2d<{{STORAGE_FORMAT}}, write>;
// #endif

struct Terms {
    diffuse: vec3<f32>,
    specular: vec3<f32>,
    transmission: vec3<f32>,
    emission: vec3<f32>,
    sky: bool,
    sky_value: vec3<f32>,
    // Fraction of the pixel the surface covers (FLAG_COVERAGE, else 1); the rest shows
    // sky_value.
    coverage: f32,
}

fn sky_radiance(c: vec2<i32>) -> vec3<f32> {
    if (has_flag(FLAG_BACKGROUND_GIVEN)) {
        return textureLoad(sky_tex, c, 0).rgb;
    }
    return params.environment.rgb;
}

fn diffuse_term(c: vec2<i32>, lut: Lut, t: f32, m: f32) -> vec3<f32> {
    var factor = 1.0;
    if (has_flag(FLAG_BURLEY)) {
        factor = lut.burley;
    }
    if (has_flag(FLAG_ENERGY_CONSERVATION)) {
        factor = factor * max(1.0 - dielectric_reflectance(lut), 0.0);
    }
    let a = textureLoad(albedo_tex, c, 0).rgb;
    let e = textureLoad(irradiance_tex, c, 0).rgb;
    return a * e * ((1.0 - t) * (1.0 - m) * factor);
}

// As epbr_core::reference::robust_scale: min(1, root²/Y(rgb)), 1 where rgb is black.
fn robust_scale(rgb: vec3<f32>, root: f32) -> f32 {
    let y = luminance(rgb);
    if (y > 0.0) {
        return min(root * root / y, 1.0);
    }
    return 1.0;
}

fn terms(c: vec2<i32>, with_specular: bool) -> Terms {
    var out: Terms;
    out.diffuse = vec3<f32>(0.0);
    out.specular = vec3<f32>(0.0);
    out.transmission = vec3<f32>(0.0);
    out.emission = vec3<f32>(0.0);
    out.sky = false;
    out.coverage = 1.0;
    out.sky_value = vec3<f32>(0.0);
    let d = textureLoad(depth_tex, c, 0).r;
    let n = textureLoad(normal_tex, c, 0).xyz;
    if (!(d > 0.0) || all(n == vec3<f32>(0.0))) {
        out.sky = true;
        out.sky_value = sky_radiance(c);
        return out;
    }
    let v = -ray_dir(f32(c.x), f32(c.y));
    let n_dot_v = clamp_cos(dot(n, v));
    let material = unpack_material(textureLoad(material_tex, c, 0));
    if (has_flag(FLAG_COVERAGE)) {
        out.coverage = material.a;
        out.sky_value = sky_radiance(c);
    }
    let r = material.r;
    let t = material.b;
    let m = select(material.g, 0.0, t > 0.0);
    let lut = sample_lut(n_dot_v, r);
    out.diffuse = diffuse_term(c, lut, t, m);
    if (has_flag(FLAG_EMISSION)) {
        out.emission = textureLoad(emission_tex, c, 0).rgb;
    }
    let a = textureLoad(albedo_tex, c, 0).rgb;
    if (t > 0.0) {
        let lt = sample_lut(n_dot_v, r * params.transmission_roughness_scale);
        let reflected = dielectric_reflectance(lut);
        let w = select(lt.transmit_two, lt.transmit_single, has_flag(FLAG_SINGLE_INTERFACE));
        let wt = min(w, max(1.0 - reflected, 0.0));
        out.transmission = textureLoad(background_tex, c, 0).rgb * a * (t * wt);
    }
    if (!with_specular) {
        return out;
    }
    let mirror = textureLoad(mirror_tex, c, 0);
    var mirror_radiance = mirror.rgb;
    if (has_flag(FLAG_FILL_IRRADIANCE) || has_flag(FLAG_FILL_LOBE)) {
        // As epbr_core::reference::fill_uncovered: the prefiltered probe where there is
        // one, else E weighted by the lobe.
        let covered = clamp(mirror.a, 0.0, 1.0);
        var fill_target = textureLoad(irradiance_tex, c, 0).rgb;
        if (has_flag(FLAG_IRRADIANCE_SHADED)) {
            // The irradiance under uniform light, without the material's Burley response.
            fill_target = fill_target / max(lut.burley, BURLEY_MIN);
        }
        var weight = uncovered_irradiance_weight(r);
        if (has_flag(FLAG_PROBE_FILL)) {
            fill_target = textureLoad(probe_fill_tex, c, 0).rgb;
            weight = 1.0;
        }
        if (has_flag(FLAG_FILL_ROBUST)) {
            // The visible part at its square-root mean's luminance (robust_scale).
            let x = mirror.rgb * robust_scale(mirror.rgb, textureLoad(mirror_root_tex, c, 0).r);
            mirror_radiance = mirror.rgb * covered + (x + (fill_target - x) * weight) * (1.0 - covered);
        } else {
            mirror_radiance = mirror.rgb + (fill_target - mirror.rgb) * ((1.0 - covered) * weight);
        }
    }
    out.specular = specular_weight(lut, a, m) * mirror_radiance;
    return out;
}

@compute @workgroup_size(8, 8, 1)
fn composite(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.size.x || gid.y >= params.size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    let s = terms(c, true);
    let cov = s.coverage;
    var image = (s.diffuse + s.specular + s.transmission + s.emission) * cov + s.sky_value * (1.0 - cov);
    if (s.sky) {
        image = s.sky_value;
    }
    textureStore(image_out, c, vec4<f32>(stored(image), 1.0));
    // #if LAYERS
    textureStore(diffuse_out, c, vec4<f32>(stored(s.diffuse * cov), 1.0));
    textureStore(specular_out, c, vec4<f32>(stored(s.specular * cov), 1.0));
    textureStore(transmission_out, c, vec4<f32>(stored(s.transmission * cov), 1.0));
    // #endif
}

// The largest value the outputs hold: f16's largest finite for an Rgba16Float output
// (the caller's), else no clamp.
override STORE_MAX: f32 = 65504.0;

// What an output keeps of v: saturated and rounded to nearest for an f16 output; an f32
// output keeps v unclamped, as the CPU reference.
fn stored(v: vec3<f32>) -> vec3<f32> {
    if (STORE_MAX < 65505.0) {
        return layer_value(vec4<f32>(v, 0.0), STORE_MAX).rgb;
    }
    return v;
}

@compute @workgroup_size(8, 8, 1)
fn estimate_radiance(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.size.x || gid.y >= params.size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    let s = terms(c, false);
    let surface = (s.diffuse + s.transmission + s.emission) * s.coverage + textureLoad(background_tex, c, 0).rgb * (1.0 - s.coverage);
    textureStore(image_out, c, vec4<f32>(select(surface, s.sky_value, s.sky), 1.0));
}
