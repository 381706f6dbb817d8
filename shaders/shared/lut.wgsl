// The split-sum tables (A, B, W_t two interfaces, W_t single; Burley, the exact-Fresnel
// dielectric), bilinear over (n·v, roughness) as epbr_core::lut::SplitSumLut::sample.
// Imported by the passes that declare `lut_tex` and `burley_tex` (composite.wgsl,
// ssrt.wgsl).
// #import shared/common.wgsl

struct Lut {
    a: f32,
    b: f32,
    transmit_two: f32,
    transmit_single: f32,
    burley: f32,
    dielectric: f32,
}

// Bilinear lookup over nodes k/(size−1), as SplitSumLut::sample.
fn sample_lut(n_dot_v: f32, roughness: f32) -> Lut {
    let size = i32(params.lut_size);
    let fx = clamp(n_dot_v, 0.0, 1.0) * f32(size - 1);
    let fy = clamp(roughness, 0.0, 1.0) * f32(size - 1);
    let i = min(i32(floor(fx)), size - 2);
    let j = min(i32(floor(fy)), size - 2);
    let tx = fx - f32(i);
    let ty = fy - f32(j);
    let e00 = textureLoad(lut_tex, vec2<i32>(i, j), 0);
    let e10 = textureLoad(lut_tex, vec2<i32>(i + 1, j), 0);
    let e01 = textureLoad(lut_tex, vec2<i32>(i, j + 1), 0);
    let e11 = textureLoad(lut_tex, vec2<i32>(i + 1, j + 1), 0);
    let b00 = textureLoad(burley_tex, vec2<i32>(i, j), 0).rg;
    let b10 = textureLoad(burley_tex, vec2<i32>(i + 1, j), 0).rg;
    let b01 = textureLoad(burley_tex, vec2<i32>(i, j + 1), 0).rg;
    let b11 = textureLoad(burley_tex, vec2<i32>(i + 1, j + 1), 0).rg;
    let e = mix(e00 + (e10 - e00) * tx, e01 + (e11 - e01) * tx, ty);
    let lo = b00 + (b10 - b00) * tx;
    let hi = b01 + (b11 - b01) * tx;
    let bd = lo + (hi - lo) * ty;
    return Lut(e.x, e.y, e.z, e.w, bd.x, bd.y);
}

// A dielectric's specular weight: A·0.04 + B (Schlick), or the exact-Fresnel channel with
// FLAG_EXACT_FRESNEL (LutEntry::dielectric_reflectance).
fn dielectric_reflectance(lut: Lut) -> f32 {
    if (has_flag(FLAG_EXACT_FRESNEL)) {
        return lut.dielectric;
    }
    return schlick_dielectric_reflectance(lut);
}

// A dielectric's specular weight with Schlick's Fresnel: A·0.04 + B.
fn schlick_dielectric_reflectance(lut: Lut) -> f32 {
    return lut.a * DIELECTRIC_F0 + lut.b;
}

// The metallic workflow's specular weight A·F0 + B, F0 = mix(0.04, albedo, metallic); with
// FLAG_EXACT_FRESNEL the dielectric's share takes the exact-Fresnel channel
// (LutEntry::specular_weight).
fn specular_weight(lut: Lut, albedo: vec3<f32>, metallic: f32) -> vec3<f32> {
    let m = clamp(metallic, 0.0, 1.0);
    let schlick = mix(vec3<f32>(DIELECTRIC_F0), albedo, m) * lut.a + vec3<f32>(lut.b);
    let correction = dielectric_reflectance(lut) - schlick_dielectric_reflectance(lut);
    return schlick + vec3<f32>(correction * (1.0 - m));
}

