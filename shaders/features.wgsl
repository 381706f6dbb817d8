// Pass `measure_features`: what the frame's pixels hold — surface, sky and transparent
// pixel counts and the largest roughness of surface and of transparent pixels — so that
// the compositor can check the features the caller stated (read back one frame late).
// Mirrors epbr_core::reference::measure_features (epbr_core::plan::MeasuredFeatures).
// Roughness is clamped to [0, 1], NaN counts as 1; the maxima are kept as the bits of
// non-negative floats, whose order is the order of the values.
// #import shared/common.wgsl

@group(0) @binding(1) var normal_tex: texture_2d<f32>;
@group(0) @binding(2) var depth_tex: texture_2d<f32>;
@group(0) @binding(3) var material_tex: texture_2d<f32>;
// surface, sky, transparent, max roughness bits, max transparent roughness bits.
@group(0) @binding(4) var<storage, read_write> measured: array<atomic<u32>, 5>;

var<workgroup> group_counts: array<atomic<u32>, 5>;

@compute @workgroup_size(8, 8, 1)
fn measure_features(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    if (local < 5u) {
        atomicStore(&group_counts[local], 0u);
    }
    workgroupBarrier();
    if (gid.x < params.size.x && gid.y < params.size.y) {
        let c = vec2<i32>(gid.xy);
        let d = textureLoad(depth_tex, c, 0).r;
        let n = textureLoad(normal_tex, c, 0).xyz;
        if (!(d > 0.0) || all(n == vec3<f32>(0.0))) {
            atomicAdd(&group_counts[1], 1u);
        } else {
            atomicAdd(&group_counts[0], 1u);
            let m = unpack_material(textureLoad(material_tex, c, 0));
            let r = select(1.0, clamp(m.r, 0.0, 1.0), m.r == m.r);
            atomicMax(&group_counts[3], bitcast<u32>(r));
            if (m.b > 0.0) {
                atomicAdd(&group_counts[2], 1u);
                atomicMax(&group_counts[4], bitcast<u32>(r));
            }
        }
    }
    workgroupBarrier();
    if (local < 3u) {
        atomicAdd(&measured[local], atomicLoad(&group_counts[local]));
    } else if (local < 5u) {
        atomicMax(&measured[local], atomicLoad(&group_counts[local]));
    }
}
