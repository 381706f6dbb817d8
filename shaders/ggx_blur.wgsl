// Passes `blur_vertical` and `blur_horizontal`: one separable 1D pass of the per-pixel
// GGX kernel. Mirrors epbr_core::reference::{blur_vertical, blur_horizontal}.
// Alpha carries coverage: out.rgb = Σ w·b·a·rgb / Σ w·b·a, out.a = Σ w·b·a / Σ w.
// Taps outside the image are skipped (weights renormalized). With BILATERAL, taps are
// weighted by exp(−(plane distance/(tol·depth))²)·max(0, n·n′)^p and empty pixels get 0,
// so a pixel never gathers another surface's radiance.
// {{STORAGE_FORMAT}} is replaced by rgba32float or rgba16float (the precision setting).
// Precision::F16Arithmetic builds the separable passes with `enable f16;` prepended and
// `acc` = f16: they accumulate in f16 with profile weights normalized to sum to ½, so
// Σ w·v ≤ ½·65504 never overflows (one extra ALU-only loop over the profile). The exact
// pass supports it too but is built with f32 accumulators: f16 sums over (2R+1)² taps
// lose ~1e-2.
// #import shared/common.wgsl
// #import shared/kernel.wgsl
alias acc = f32;
// Set with acc = f16 (the pipeline constant mirrors the source variant).
override F16_ACCUMULATOR: bool = false;

override BILATERAL: bool = true;
// The first pass reads fresh input (coverage 1 whatever the texture's alpha holds); the
// second reads the coverage the first wrote.
override FIRST_PASS: bool = true;
// Off-image taps count as missing coverage (Settings::coverage_edges).
override EDGES_MISSING: bool = false;
// Pull-push hole filling (Settings::hole_fill): a tap in front of the centre's tangent
// plane (an occluder) gives its rejected weight to the hidden surface's estimate from
// fill_push, where that lies on the centre's plane.
override HOLE_FILL: bool = false;
// normal_tex's alpha holds the distances (Frame::depth_in_normal_w): a tap reads one
// texture for its depth and normal instead of two.
override DEPTH_IN_NORMAL: bool = false;
// The robust fill (CoverageFill::LobeIrradianceRobust, mirror layer): also gather
// Σ w·√Y / Σ w into root_dst, Y the luminance of what a tap adds in the first pass (and
// the exact kernel), the first pass's root_src_tex in the second.
override ROBUST_FILL: bool = false;

@group(0) @binding(1) var src_tex: texture_2d<f32>;
@group(0) @binding(2) var ellipse_tex: texture_2d<f32>;
@group(0) @binding(3) var depth_tex: texture_2d<f32>;
@group(0) @binding(4) var normal_tex: texture_2d<f32>;
@group(0) @binding(5) var dst: texture_storage_2d<{{STORAGE_FORMAT}}, write>;
@group(0) @binding(6) var fill_tex: texture_2d<f32>;
@group(0) @binding(7) var fill_position_tex: texture_2d<f32>;
@group(0) @binding(8) var irradiance_tex: texture_2d<f32>;
@group(0) @binding(10) var root_src_tex: texture_2d<f32>;
@group(0) @binding(11) var root_dst: texture_storage_2d<r32float, write>;
@group(0) @binding(9) var material_tex: texture_2d<f32>;

// The largest value a store keeps: 65504 for rgba16float layers (f16's largest finite),
// f32's largest for rgba32float (the CPU reference does not clamp). Set per pipeline.
override STORE_MAX: f32 = 65504.0;

fn weight_1d(u: f32) -> f32 {
    let u2 = u * u;
    if (KERNEL_SHAPE == 0u) {
        return exp(-u2 / (2.0 * GAUSSIAN_KAPPA * GAUSSIAN_KAPPA));
    }
    // The peak-matched profile: the marginal at scale β·c (kernel::separable_profile_scale).
    let beta = select(1.0, PEAK_MATCHED_PROFILE_SCALE, has_flag(FLAG_PEAK_MATCHED_PROFILE));
    let t = 1.0 / (1.0 + u2 / (beta * beta));
    return t * sqrt(t);
}

struct Centre {
    c: vec2<i32>,
    p: vec3<f32>,
    n: vec3<f32>,
    d: f32,
    // What a filled tap contributes: mix(F, E, w) with the centre's irradiance E and
    // w = uncovered_irradiance_weight (HOLE_FILL only).
    e: vec3<f32>,
    ew: f32,
}

fn centre_of(c: vec2<i32>) -> Centre {
    let d = textureLoad(depth_tex, c, 0).r;
    var e = vec3<f32>(0.0);
    var ew = 0.0;
    if (HOLE_FILL) {
        e = textureLoad(irradiance_tex, c, 0).rgb;
        ew = uncovered_irradiance_weight(unpack_material(textureLoad(material_tex, c, 0)).r);
    }
    return Centre(c, ray_dir(f32(c.x), f32(c.y)) * d, textureLoad(normal_tex, c, 0).xyz, d, e, ew);
}

// Signed distance of camera-space point x from the centre's tangent plane, in units of
// tol·depth (as epbr_core::reference::Geometry::plane_weight).
fn plane_distance(ctr: Centre, x: vec3<f32>) -> f32 {
    return dot(ctr.n, x - ctr.p) / (params.depth_tolerance * ctr.d);
}

// Bilateral weight of tap t and its signed plane distance in units of tol·depth
// (> 1: the tap is an occluder in front of the centre's plane).
fn bilateral(ctr: Centre, t: vec2<i32>) -> vec2<f32> {
    var dt: f32;
    var nt: vec3<f32>;
    if (DEPTH_IN_NORMAL) {
        let g = textureLoad(normal_tex, t, 0);
        dt = g.w;
        nt = g.xyz;
        if (dt <= 0.0) {
            return vec2<f32>(0.0, -1.0);
        }
    } else {
        dt = textureLoad(depth_tex, t, 0).r;
        if (dt <= 0.0) {
            return vec2<f32>(0.0, -1.0);
        }
        nt = textureLoad(normal_tex, t, 0).xyz;
    }
    let pt = ray_dir(f32(t.x), f32(t.y)) * dt;
    let signed_plane = plane_distance(ctr, pt);
    let facing = max(dot(ctr.n, nt), 0.0);
    return vec2<f32>(bilateral_weight(1.0, signed_plane, facing), signed_plane);
}

// Weighted gather with coverage accounting, shared by the separable and exact passes
// (as epbr_core::reference's Gather).
// sum and wsum carry the weights × `norm` (1, or 1/(2·Σ profile) when `acc` is f16);
// wall carries the unscaled profile weights.
struct Gather {
    sum: vec3<acc>,
    wsum: acc,
    wall: f32,
    norm: f32,
    // Σ w·√Y with the weights of `sum` (ROBUST_FILL).
    root: f32,
}

// A radiance as an accumulator value: f16 saturates at 65504 (HDR input is not yet
// clamped in the first pass), f32 is left as it is.
fn to_acc(v: vec3<f32>) -> vec3<acc> {
    if (F16_ACCUMULATOR) {
        return vec3<acc>(min(v, vec3<f32>(F16_MAX)));
    }
    return vec3<acc>(v);
}

fn gather_new(norm: f32) -> Gather {
    return Gather(vec3<acc>(0.0), acc(0.0), 0.0, norm, 0.0);
}

// rgb = Σ w·v / Σ w, a = coverage Σ w / Σ w0.
fn gather_result(g: Gather) -> vec4<f32> {
    let wsum = f32(g.wsum);
    return vec4<f32>(vec3<f32>(g.sum) / wsum, wsum / (g.wall * g.norm));
}

fn gather_tap(g_in: Gather, ctr: Centre, t: vec2<i32>, w0: f32) -> Gather {
    var g = g_in;
    if (!in_image(t)) {
        if (EDGES_MISSING) {
            g.wall = g.wall + w0;
        }
        return g;
    }
    g.wall = g.wall + w0;
    let tap = textureLoad(src_tex, t, 0);
    var w = w0;
    if (!FIRST_PASS) {
        w = w * tap.a;
    }
    if (BILATERAL && any(t != ctr.c)) {
        let b = bilateral(ctr, t);
        w = w * b.x;
        if (HOLE_FILL && b.y > 1.0) {
            let f = textureLoad(fill_tex, t, 0);
            if (f.a > 0.0) {
                let plane = plane_distance(ctr, textureLoad(fill_position_tex, t, 0).xyz);
                let wf = acc(w0 * (1.0 - b.x) * exp(-plane * plane) * g.norm);
                let filled = f.rgb + (ctr.e - f.rgb) * ctr.ew;
                g.sum = g.sum + to_acc(filled) * wf;
                g.wsum = g.wsum + wf;
                if (ROBUST_FILL) {
                    g.root = g.root + sqrt(max(luminance(filled), 0.0)) * f32(wf);
                }
            }
        }
    }
    let wn = acc(w * g.norm);
    g.sum = g.sum + to_acc(tap.rgb) * wn;
    g.wsum = g.wsum + wn;
    if (ROBUST_FILL) {
        g.root = g.root + own_root(t, tap.rgb) * f32(wn);
    }
    return g;
}

// A pixel's √Y as the robust fill gathers it: of its radiance `rgb` in the first pass, the
// first pass's square-root mean in the second (as the CPU's own_root and RootSource).
fn own_root(c: vec2<i32>, rgb: vec3<f32>) -> f32 {
    if (FIRST_PASS) {
        return sqrt(max(luminance(rgb), 0.0));
    }
    return textureLoad(root_src_tex, c, 0).r;
}

fn store_root(c: vec2<i32>, r: f32) {
    if (ROBUST_FILL) {
        textureStore(root_dst, c, vec4<f32>(r, 0.0, 0.0, 0.0));
    }
}

// The square-root mean of a gather that found data.
fn gather_root(g: Gather) -> f32 {
    return g.root / f32(g.wsum);
}

fn store(c: vec2<i32>, v: vec4<f32>) {
    textureStore(dst, c, layer_value(v, STORE_MAX));
}

fn blur(gid: vec3<u32>, axis: vec2<i32>) {
    if (gid.x >= params.size.x || gid.y >= params.size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    let centre = textureLoad(src_tex, c, 0);
    let e = textureLoad(ellipse_tex, c, 0);
    let scale = sqrt(max(select(e.z, e.x, axis.x == 1), 0.0));
    let radius = radius_px(scale);
    if (radius < 0.5 || scale <= 0.0) {
        store(c, vec4<f32>(centre.rgb, select(centre.a, 1.0, FIRST_PASS)));
        store_root(c, own_root(c, centre.rgb));
        return;
    }
    let stride = max(radius / f32(params.taps), 1.0);
    let n = i32(floor(radius / stride));
    let ctr = centre_of(c);
    var norm = 1.0;
    if (F16_ACCUMULATOR) {
        var total = 0.0;
        for (var k = -n; k <= n; k = k + 1) {
            total = total + weight_1d(f32(k) * stride / scale);
        }
        norm = 0.5 / total;
    }
    var g = gather_new(norm);
    for (var k = -n; k <= n; k = k + 1) {
        let off = i32(floor(f32(k) * stride + 0.5));
        g = gather_tap(g, ctr, c + axis * off, weight_1d(f32(k) * stride / scale));
    }
    if (g.wsum > acc(0.0)) {
        store(c, gather_result(g));
        store_root(c, gather_root(g));
    } else {
        store(c, vec4<f32>(centre.rgb, select(centre.a, 1.0, FIRST_PASS)));
        store_root(c, own_root(c, centre.rgb));
    }
}

@compute @workgroup_size(8, 8, 1)
fn blur_vertical(@builtin(global_invocation_id) gid: vec3<u32>) {
    blur(gid, vec2<i32>(0, 1));
}

@compute @workgroup_size(8, 8, 1)
fn blur_horizontal(@builtin(global_invocation_id) gid: vec3<u32>) {
    blur(gid, vec2<i32>(1, 0));
}

// Pass `blur_exact_2d`: the exact, oriented 2D kernel over every pixel within the
// radius ((2R+1)² taps). Mirrors epbr_core::reference::blur_exact_2d.
@compute @workgroup_size(8, 8, 1)
fn blur_exact_2d(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.size.x || gid.y >= params.size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    let centre = textureLoad(src_tex, c, 0);
    let e = textureLoad(ellipse_tex, c, 0);
    let rxf = radius_px(sqrt(max(e.x, 0.0)));
    let ryf = radius_px(sqrt(max(e.z, 0.0)));
    if (rxf < 0.5 && ryf < 0.5) {
        store(c, vec4<f32>(centre.rgb, 1.0));
        store_root(c, own_root(c, centre.rgb));
        return;
    }
    let rx = i32(floor(rxf));
    let ry = i32(floor(ryf));
    let ctr = centre_of(c);
    var norm = 1.0;
    if (F16_ACCUMULATOR) {
        var total = 0.0;
        for (var dy = -ry; dy <= ry; dy = dy + 1) {
            for (var dx = -rx; dx <= rx; dx = dx + 1) {
                total = total + weight_2d(mahalanobis2(e, vec2<f32>(f32(dx), f32(dy))));
            }
        }
        norm = 0.5 / total;
    }
    var g = gather_new(norm);
    for (var dy = -ry; dy <= ry; dy = dy + 1) {
        for (var dx = -rx; dx <= rx; dx = dx + 1) {
            let w0 = weight_2d(mahalanobis2(e, vec2<f32>(f32(dx), f32(dy))));
            g = gather_tap(g, ctr, c + vec2<i32>(dx, dy), w0);
        }
    }
    if (g.wsum > acc(0.0)) {
        store(c, gather_result(g));
        store_root(c, gather_root(g));
    } else {
        store(c, vec4<f32>(centre.rgb, 1.0));
        store_root(c, own_root(c, centre.rgb));
    }
}
