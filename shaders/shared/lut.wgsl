// The split-sum tables (A, B, W_t two interfaces, W_t single; Burley), bilinear over
// (n·v, roughness) as epbr_core::lut::SplitSumLut::sample. Imported by the passes that
// declare `lut_tex` and `burley_tex` (composite.wgsl, ssrt.wgsl).
// #import shared/common.wgsl

struct Lut {
    a: f32,
    b: f32,
    transmit_two: f32,
    transmit_single: f32,
    burley: f32,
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
    let b00 = textureLoad(burley_tex, vec2<i32>(i, j), 0).r;
    let b10 = textureLoad(burley_tex, vec2<i32>(i + 1, j), 0).r;
    let b01 = textureLoad(burley_tex, vec2<i32>(i, j + 1), 0).r;
    let b11 = textureLoad(burley_tex, vec2<i32>(i + 1, j + 1), 0).r;
    let e = mix(e00 + (e10 - e00) * tx, e01 + (e11 - e01) * tx, ty);
    let lo = b00 + (b10 - b00) * tx;
    let hi = b01 + (b11 - b01) * tx;
    return Lut(e.x, e.y, e.z, e.w, lo + (hi - lo) * ty);
}

