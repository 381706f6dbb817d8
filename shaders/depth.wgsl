// Pass `linearize_depth`: an engine's hardware depth buffer (z/w of a wgpu projection) to
// the Euclidean distance every other pass reads, through the inverse projection
// `params.clip_to_view`; the clear value (`params.depth_clear.x`) and points at infinity
// are "nothing hit" (0). Mirrors epbr_core::reference::depth::linearize_depth.
// #import shared/common.wgsl

@group(0) @binding(1) var hardware_depth_tex: texture_2d<f32>;
@group(0) @binding(2) var depth_out: texture_storage_2d<r32float, write>;

// Mirrors epbr_core::reference::depth::distance_from_depth.
fn distance_from_depth(x: f32, y: f32, z: f32) -> f32 {
    if (z == params.depth_clear.x || z != z) {
        return 0.0;
    }
    let p = params.clip_to_view * vec4<f32>(x, y, z, 1.0);
    if (abs(p.w) < 1e-20) {
        return 0.0;
    }
    let d = length(p.xyz / p.w);
    return select(0.0, d, d < DISTANCE_ESCAPE);
}

@compute @workgroup_size(8, 8, 1)
fn linearize_depth(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.size.x || gid.y >= params.size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    let size = vec2<f32>(params.size);
    let x = 2.0 * (f32(gid.x) + 0.5) / size.x - 1.0;
    let y = 1.0 - 2.0 * (f32(gid.y) + 0.5) / size.y;
    let z = textureLoad(hardware_depth_tex, c, 0).r;
    textureStore(depth_out, c, vec4<f32>(distance_from_depth(x, y, z), 0.0, 0.0, 0.0));
}
