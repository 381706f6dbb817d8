// Pass `trace_mirror`: screen-space ray tracing along reflect(−v, n). Mirrors
// epbr_core::reference::trace_mirror: a linear march in screen space with
// perspective-correct depth, `ssrt_stride` px a step, at most `ssrt_max_steps`, hit when
// the ray passes behind the depth buffer by less than thickness·depth, then bisection.
// With FLAG_SSRT_TANGENT_PLANES the depth buffer is compared as each pixel's tangent plane;
// a step deeper than the thickness over the surface the previous step was in front of is a
// hit (the ray went in); with FLAG_SSRT_BACK_FACES a ray that comes out in front of a
// surface it was deep behind hit it from behind (both in the linear march only), and hits
// facing away are re-shaded as the object's back.
// Output rgba: rgb = conf·radiance + (1−conf)·miss, a = travel distance (FAR when unknown).
// miss, the fallback chain: with FLAG_PROBE the probe along the ray (parallax-corrected by
// its distance map with FLAG_PROBE_DISTANCE, else at infinity); else the pixel's
// irradiance with FLAG_MISS_IRRADIANCE; else the environment. Also written: the hit pixel
// and confidence (hit_out), the fallback (fallback_out) and, with FLAG_PROBE_FILL, the
// prefiltered probe at the pixel's roughness (fill_out). Entry point
// `trace_distance_cells` marches the same way for travel distances only, a ray per 2×2
// cell (DistanceResolution::Half). Entry point `gather_bounce`
// (epbr_core::reference::gather_bounce) re-gathers a further bounce at those hits.
// #import shared/common.wgsl
// #import shared/lut.wgsl
// #import shared/probe.wgsl

// Pipeline variants (specialized at pipeline creation, so a frame that does not read the
// probe does not carry its code: CPU drivers such as lavapipe run both sides of a branch
// they cannot prove uniform).
override PROBE: bool = false;        // misses read the radiance probe (FLAG_PROBE)
override RESHADE: bool = false;      // hits are re-shaded from the probe (FLAG_RESHADE)
override PROBE_FILL: bool = false;   // the prefiltered fill is written (FLAG_PROBE_FILL)

@group(0) @binding(1) var depth_tex: texture_2d<f32>;
@group(0) @binding(2) var normal_tex: texture_2d<f32>;
@group(0) @binding(3) var radiance_tex: texture_2d<f32>;
@group(0) @binding(4) var traced_out: texture_storage_2d<rgba32float, write>;
@group(0) @binding(5) var irradiance_tex: texture_2d<f32>;
@group(0) @binding(9) var probe_mips: texture_2d<f32>;          // box mips, level 0 = the probe
@group(0) @binding(10) var probe_distance_tex: texture_2d<f32>;
@group(0) @binding(11) var probe_prefiltered: texture_2d<f32>;
@group(0) @binding(12) var hit_out: texture_storage_2d<rgba32float, write>;       // (x, y where the ray met the surface, conf, _)
@group(0) @binding(13) var fallback_out: texture_storage_2d<rgba32float, write>;
@group(0) @binding(14) var fill_out: texture_storage_2d<rgba32float, write>;
@group(0) @binding(15) var traced_in: texture_2d<f32>;       // gather_bounce
@group(0) @binding(16) var hit_in: texture_2d<f32>;
@group(0) @binding(17) var fallback_in: texture_2d<f32>;
@group(0) @binding(18) var material_tex: texture_2d<f32>;
@group(0) @binding(19) var probe_irradiance: texture_2d<f32>;
@group(0) @binding(20) var albedo_tex: texture_2d<f32>;        // FLAG_RESHADE
@group(0) @binding(21) var lut_tex: texture_2d<f32>;
@group(0) @binding(22) var burley_tex: texture_2d<f32>;
@group(0) @binding(23) var distance_cells_out: texture_storage_2d<rg32float, write>;  // trace_distance_cells: (distance, depth of the casting pixel)

// Camera-space position of pixel p's surface (the origin where nothing was hit).
fn position_at(p: vec2<i32>) -> vec3<f32> {
    return ray_dir(f32(p.x), f32(p.y)) * textureLoad(depth_tex, p, 0).r;
}

fn planar_depth(p: vec2<i32>) -> f32 {
    return -position_at(p).z;
}

fn pixel_at(h0: vec2<f32>, delta: vec2<f32>, t: f32) -> vec2<i32> {
    let q = h0 + delta * t;
    if (q.x < 0.0 || q.y < 0.0 || q.x >= f32(params.size.x) || q.y >= f32(params.size.y)) {
        return vec2<i32>(-1, -1);
    }
    return vec2<i32>(i32(q.x), i32(q.y));
}

fn surface(p: vec2<i32>) -> bool {
    return textureLoad(depth_tex, p, 0).r > 0.0;
}

// Planar depth of pixel p's surface at the continuous pixel position q (inside p): its
// tangent plane's (plane_depth) with FLAG_SSRT_TANGENT_PLANES, else the pixel's one depth
// (epbr_core::reference::ssrt::surface_depth).
fn surface_depth(p: vec2<i32>, q: vec2<f32>) -> f32 {
    if (has_flag(FLAG_SSRT_TANGENT_PLANES)) {
        return plane_depth(p, q);
    }
    return planar_depth(p);
}

// Planar depth at the continuous pixel position q of pixel p's tangent plane: where the
// camera ray through q meets it, if within a factor 2 of the pixel's depth, else the
// pixel's depth (epbr_core::reference::ssrt::plane_depth).
fn plane_depth(p: vec2<i32>, q: vec2<f32>) -> f32 {
    let z = planar_depth(p);
    let n = textureLoad(normal_tex, p, 0).xyz;
    // The camera ray through q, scaled to planar depth 1.
    let ray = ray_dir(q.x - 0.5, q.y - 0.5);
    let along = dot(n, ray / -ray.z);
    let on_plane = dot(n, position_at(p)) / along;
    if (abs(along) > 1e-6 && on_plane > 0.5 * z && on_plane < 2.0 * z) {
        return on_plane;
    }
    return z;
}

// Whether a ray along r may hit pixel p at all: a surface, and without
// FLAG_SSRT_BACK_FACES one that faces the ray (epbr_core::reference::ssrt::may_hit).
fn may_hit(p: vec2<i32>, r: vec3<f32>) -> bool {
    return surface(p) && (has_flag(FLAG_SSRT_BACK_FACES) || dot(textureLoad(normal_tex, p, 0).xyz, r) < 0.0);
}

// Whether the surfaces of pixels a and b are one: a's tangent plane meets the camera ray
// through q (inside b) within the thickness of b's depth there
// (epbr_core::reference::ssrt::same_surface).
fn same_surface(a: vec2<i32>, b: vec2<i32>, q: vec2<f32>) -> bool {
    let zb = surface_depth(b, q);
    return abs(plane_depth(a, q) - zb) <= params.ssrt_thickness * zb;
}

// The mirror ray of pixel c projected to the screen, clipped to a near plane; `valid`
// is false where nothing was hit or the ray is degenerate (then `miss` is the answer).
struct ScreenRay {
    valid: bool,
    surface: bool,
    normal: vec3<f32>,
    miss: vec3<f32>,
    miss_distance: f32,
    fill: vec3<f32>,
    origin: vec3<f32>,
    dir: vec3<f32>,
    h0: vec2<f32>,
    delta: vec2<f32>,
    k0: f32,
    k1: f32,
    screen_len: f32,
}

fn screen_ray(c: vec2<i32>) -> ScreenRay {
    var out: ScreenRay;
    out.valid = false;
    out.surface = false;
    out.miss = params.environment.rgb;
    out.miss_distance = FAR;
    out.fill = vec3<f32>(0.0);
    let d = textureLoad(depth_tex, c, 0).r;
    let n = textureLoad(normal_tex, c, 0).xyz;
    if (!(d > 0.0) || all(n == vec3<f32>(0.0))) {
        return out;
    }
    let ray = ray_dir(f32(c.x), f32(c.y));
    let p = ray * d;
    let r_raw = mirror_direction(n, -ray);
    let r = select(n, normalize(r_raw), dot(r_raw, r_raw) > 0.0);
    let origin = ray_origin(p, n);
    out.surface = true;
    out.normal = n;
    out.origin = origin;
    out.dir = r;
    // With a probe the fallback is marched later, only where it is read (probe_fallback).
    if (!PROBE && has_flag(FLAG_MISS_IRRADIANCE)) {
        out.miss = textureLoad(irradiance_tex, c, 0).rgb;
    }
    let max_depth = max(params.max_depth, 1e-3);
    var ray_len = params.ssrt_max_distance_scale * max_depth;
    let near = -1e-3 * max_depth;
    if (origin.z + r.z * ray_len > near) {
        if (abs(r.z) < 1e-12) {
            return out;
        }
        ray_len = (near - origin.z) / r.z;
        if (ray_len <= 0.0) {
            return out;
        }
    }
    let end = origin + r * ray_len;
    if (origin.z >= -1e-6 || end.z >= -1e-6) {
        return out;
    }
    out.h0 = project(origin);
    out.delta = project(end) - out.h0;
    out.k0 = 1.0 / -origin.z;
    out.k1 = 1.0 / -end.z;
    out.screen_len = length(out.delta);
    out.valid = out.screen_len >= 1e-6;
    return out;
}

// Where a ray leaving surface point p with normal n starts: 1e-3 of its planar depth off
// the surface (epbr_core::reference::ray_origin).
fn ray_origin(p: vec3<f32>, n: vec3<f32>) -> vec3<f32> {
    return p + n * (1e-3 * max(-p.z, 1e-3));
}

// The parallax march of a camera-space ray from `origin` along `r` through the probe
// (ProbeLookup::march_from).
fn probe_march_from(origin: vec3<f32>, r: vec3<f32>) -> vec4<f32> {
    let rotation = mat3x3<f32>(params.probe_x.xyz, params.probe_y.xyz, params.probe_z.xyz);
    return probe_march(probe_distance_tex, rotation * origin + params.probe_origin.xyz, rotation * r);
}

// The probe fallback of pixel c's ray (miss radiance and distance, and the prefiltered
// fill): marched only where it is read, a missing or faded hit (and the fill everywhere).
fn probe_fallback(c: vec2<i32>, ray: ScreenRay, faded: bool) -> ScreenRay {
    var out = ray;
    if (!PROBE || !ray.surface) {
        return out;
    }
    if (!faded && !PROBE_FILL) {
        return out;
    }
    let hit = probe_march_from(ray.origin, ray.dir);
    if (faded) {
        out.miss = probe_sample(probe_mips, 0, hit.xyz);
        out.miss_distance = hit.w;
    }
    if (PROBE_FILL) {
        let rotation = mat3x3<f32>(params.probe_x.xyz, params.probe_y.xyz, params.probe_z.xyz);
        let lobe = probe_rough(probe_prefiltered, hit.xyz, unpack_material(textureLoad(material_tex, c, 0)).r);
        let predicted = probe_sample(probe_irradiance, 0, rotation * ray.normal);
        out.fill = normalized_fill(lobe, textureLoad(irradiance_tex, c, 0).rgb, predicted);
    }
    return out;
}

// Perspective-correct ray depth at screen parameter t.
fn ray_depth(ray: ScreenRay, t: f32) -> f32 {
    return 1.0 / (ray.k0 + (ray.k1 - ray.k0) * t);
}

// Bisection between the parameters front (the ray in front of the depth buffer) and
// behind (behind it: past front for a ray entering a surface, before it for one leaving a
// surface from behind); returns behind.
fn refine(ray: ScreenRay, front_in: f32, behind_in: f32) -> f32 {
    var front = front_in;
    var behind = behind_in;
    for (var k = 0u; k < params.ssrt_refine; k = k + 1u) {
        let mid = 0.5 * (front + behind);
        let mq = pixel_at(ray.h0, ray.delta, mid);
        if (mq.x < 0) {
            break;
        }
        if (surface(mq) && ray_depth(ray, mid) >= surface_depth(mq, ray.h0 + ray.delta * mid)) {
            behind = mid;
        } else {
            front = mid;
        }
    }
    return behind;
}

// The normal a hit at camera-space point p with normal n is shaded with for the view v:
// n where it faces v, else the object's back estimated as n mirrored across the plane
// normal to the camera's view of p; v if that still faces away
// (epbr_core::reference::back_normal).
fn back_normal(n: vec3<f32>, p: vec3<f32>, v: vec3<f32>) -> vec3<f32> {
    if (dot(n, v) > 0.0) {
        return n;
    }
    let vc = select(vec3<f32>(0.0, 0.0, 1.0), normalize(-p), dot(p, p) > 0.0);
    let b_raw = n - 2.0 * dot(n, vc) * vc;
    let back = select(v, normalize(b_raw), dot(b_raw, b_raw) > 0.0);
    return select(v, back, dot(back, v) > 0.0);
}

// The specular term of hit pixel q for the view along the ray r that hit it, from the
// probe (epbr_core::reference::reshade_hit).
fn reshade_hit(q: vec2<i32>, r: vec3<f32>) -> vec3<f32> {
    let v = -r;
    let p = position_at(q);
    let n = back_normal(textureLoad(normal_tex, q, 0).xyz, p, v);
    let n_dot_v = dot(n, v);
    let material = unpack_material(textureLoad(material_tex, q, 0));
    let roughness = material.r;
    let metallic = select(material.g, 0.0, material.b > 0.0);
    let lut = sample_lut(clamp_cos(n_dot_v), roughness);
    let albedo = textureLoad(albedo_tex, q, 0).rgb;
    let weight = specular_weight(lut, albedo, metallic);
    let m_raw = mirror_direction(n, v);
    let mirrored = select(n, normalize(m_raw), dot(m_raw, m_raw) > 0.0);
    let hit = probe_march_from(ray_origin(p, n), mirrored);
    var radiance = probe_sample(probe_mips, 0, hit.xyz);
    if (PROBE_FILL) {
        radiance = probe_rough(probe_prefiltered, hit.xyz, roughness);
    }
    return weight * radiance;
}

// The radiance a hit on pixel p reads where the ray met it (at, continuous pixel
// coordinates): with FLAG_SSRT_BILINEAR_HITS bilinear over the 2×2 pixels around `at` on
// the hit's tangent plane within the thickness of its depth, renormalized; else p's own
// (epbr_core::reference::hit_radiance).
fn hit_radiance(p: vec2<i32>, at: vec2<f32>) -> vec3<f32> {
    if (!has_flag(FLAG_SSRT_BILINEAR_HITS)) {
        return textureLoad(radiance_tex, p, 0).rgb;
    }
    let q = at - vec2<f32>(0.5);
    let base = floor(q);
    let f = q - base;
    let n = textureLoad(normal_tex, p, 0).xyz;
    let position = position_at(p);
    let tolerance = -params.ssrt_thickness * position.z;
    var sum = vec3<f32>(0.0);
    var weight = 0.0;
    for (var k = 0; k < 4; k = k + 1) {
        let d = vec2<i32>(k & 1, k >> 1u);
        let x = vec2<i32>(base) + d;
        if (x.x < 0 || x.y < 0 || x.x >= i32(params.size.x) || x.y >= i32(params.size.y)) {
            continue;
        }
        let depth = textureLoad(depth_tex, x, 0).r;
        let px = ray_dir(f32(x.x), f32(x.y)) * depth;
        if (!(depth > 0.0) || abs(dot(n, px - position)) > tolerance) {
            continue;
        }
        let wx = select(1.0 - f.x, f.x, d.x == 1);
        let wy = select(1.0 - f.y, f.y, d.y == 1);
        sum = sum + textureLoad(radiance_tex, x, 0).rgb * (wx * wy);
        weight = weight + wx * wy;
    }
    if (weight > 0.0) {
        return sum / weight;
    }
    return textureLoad(radiance_tex, p, 0).rgb;
}

// Every output of one pixel: the traced value, the hit (x, y, confidence), the fallback
// and the prefiltered fill.
fn store_result(c: vec2<i32>, ray: ScreenRay, traced: vec4<f32>, hit: vec3<f32>) {
    textureStore(traced_out, c, traced);
    textureStore(hit_out, c, vec4<f32>(hit, 0.0));
    textureStore(fallback_out, c, vec4<f32>(ray.miss, 1.0));
    textureStore(fill_out, c, vec4<f32>(ray.fill, 1.0));
}

// The march's outcome for pixel c: a hit at hit_px (q when refinement left the image),
// or none. Resolves the fallback (marching the probe only where it is read) and stores
// every output. Each entry point calls it once, so its probe code is compiled once (a
// CPU driver runs every inlined copy of a divergent branch).
fn resolve(c: vec2<i32>, ray_in: ScreenRay, found: bool, hit_px: vec2<i32>, q: vec2<i32>, hit_at_in: vec2<f32>) {
    var hit = hit_px;
    var hit_at = hit_at_in;
    if (hit.x < 0) {
        hit = q;
        hit_at = vec2<f32>(q) + vec2<f32>(0.5);
    }
    let have = found && surface(hit);
    var fade = 0.0;
    var dist = FAR;
    if (have) {
        let hp = position_at(hit);
        dist = length(hp - ray_in.origin);
        // Fade hits near the screen border, where the traced data ends.
        let w = f32(params.size.x);
        let h = f32(params.size.y);
        let border = min(min(f32(hit.x), w - 1.0 - f32(hit.x)), min(f32(hit.y), h - 1.0 - f32(hit.y)));
        fade = clamp(border / max(0.05 * min(w, h), 1.0), 0.0, 1.0);
    }
    let ray = probe_fallback(c, ray_in, !have || fade < 1.0);
    if (!have) {
        store_result(c, ray, vec4<f32>(ray.miss, ray.miss_distance), vec3<f32>(-1.0, -1.0, 0.0));
        return;
    }
    var met = hit_radiance(hit, hit_at);
    if (RESHADE) {
        met = met + reshade_hit(hit, ray.dir);
    }
    let rad = met * fade + ray.miss * (1.0 - fade);
    store_result(c, ray, vec4<f32>(rad, dist), vec3<f32>(hit_at, fade));
}

// The linear march's outcome: a hit between the parameters in front of and behind the
// surface, at pixel q (found), or none.
struct LinearMarch {
    found: bool,
    front: f32,
    behind: f32,
    q: vec2<i32>,
}

// The linear march of `ray` (trace_mirror, trace_distance_cells), before refinement.
fn march_linear(ray: ScreenRay) -> LinearMarch {
    var out: LinearMarch;
    out.found = false;
    out.q = vec2<i32>(-1, -1);
    // An invalid ray marches no step (steps = 0).
    let steps_needed = max(ceil(ray.screen_len / params.ssrt_stride), 1.0);
    let steps = select(0u, u32(min(steps_needed, f32(params.ssrt_max_steps))), ray.valid);
    let dt = 1.0 / steps_needed;
    let start = pixel_at(ray.h0, ray.delta, 0.0);
    let exits = has_flag(FLAG_SSRT_BACK_FACES);
    var t_prev = 0.0;
    // The pixel the previous step was deep behind (by more than the thickness), and the one
    // it was in front of; x < 0: none.
    var deep = vec2<i32>(-1, -1);
    var front = vec2<i32>(-1, -1);
    for (var step = 1u; step <= steps; step = step + 1u) {
        let t = min(f32(step) * dt, 1.0);
        let q = pixel_at(ray.h0, ray.delta, t);
        if (q.x < 0) {
            break;
        }
        if (all(q == start)) {
            t_prev = t;
            continue;
        }
        let was_deep = deep;
        let was_front = front;
        deep = vec2<i32>(-1, -1);
        front = vec2<i32>(-1, -1);
        if (surface(q)) {
            let qf = ray.h0 + ray.delta * t;
            let scene_z = surface_depth(q, qf);
            let rz = ray_depth(ray, t);
            if (rz >= scene_z) {
                let within = rz <= scene_z * (1.0 + params.ssrt_thickness);
                // Deeper than the thickness over the surface it was in front of: it went in.
                let went_in = !within && was_front.x >= 0 && same_surface(was_front, q, qf);
                if (within || went_in) {
                    if (may_hit(q, ray.dir)) {
                        out.found = true;
                        out.front = t_prev;
                        out.behind = t;
                        out.q = q;
                        break;
                    }
                } else {
                    deep = q;
                }
            } else {
                if (exits && was_deep.x >= 0 && same_surface(was_deep, q, qf)) {
                    // Out in front of the surface it was deep behind: it went through it.
                    out.found = true;
                    out.front = t;
                    out.behind = t_prev;
                    out.q = was_deep;
                    break;
                }
                front = q;
            }
        }
        t_prev = t;
    }
    return out;
}

@compute @workgroup_size(8, 8, 1)
fn trace_mirror(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.size.x || gid.y >= params.size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    let ray = screen_ray(c);
    let m = march_linear(ray);
    var hit_px = vec2<i32>(-1, -1);
    var hit_at = vec2<f32>(0.0);
    // Refined once, after the loop: one inlined copy of the bisection.
    if (m.found) {
        let behind = refine(ray, m.front, m.behind);
        hit_px = pixel_at(ray.h0, ray.delta, behind);
        hit_at = ray.h0 + ray.delta * behind;
    }
    resolve(c, ray, m.found, hit_px, m.q, hit_at);
}

// Pass `trace_distance_cells` (epbr_core::reference::trace_distance_cells): travel
// distances only, one ray per 2×2 cell, cast from its first surface pixel in row order;
// a ray that finds nothing takes the probe's distance with PROBE, else FAR.
@compute @workgroup_size(8, 8, 1)
fn trace_distance_cells(@builtin(global_invocation_id) gid: vec3<u32>) {
    let cells = (params.size.xy + vec2<u32>(1u)) / 2u;
    if (gid.x >= cells.x || gid.y >= cells.y) {
        return;
    }
    let cell = vec2<i32>(gid.xy);
    var c = vec2<i32>(-1, -1);
    for (var k = 0; k < 4; k = k + 1) {
        let p = 2 * cell + vec2<i32>(k & 1, k >> 1u);
        if (c.x < 0 && p.x < i32(params.size.x) && p.y < i32(params.size.y) && surface(p)) {
            c = p;
        }
    }
    if (c.x < 0) {
        textureStore(distance_cells_out, cell, vec4<f32>(FAR, 0.0, 0.0, 0.0));
        return;
    }
    let ray = screen_ray(c);
    let m = march_linear(ray);
    var have = false;
    var dist = FAR;
    if (m.found) {
        // Where refinement left the image, the hit is the pixel the march stopped at.
        var hit = pixel_at(ray.h0, ray.delta, refine(ray, m.front, m.behind));
        if (hit.x < 0) {
            hit = m.q;
        }
        have = surface(hit);
        if (have) {
            dist = length(position_at(hit) - ray.origin);
        }
    }
    if (!have && PROBE) {
        dist = probe_march_from(ray.origin, ray.dir).w;
    }
    textureStore(distance_cells_out, cell, vec4<f32>(dist, textureLoad(depth_tex, c, 0).r, 0.0, 0.0));
}

// ---- Hi-Z variant -------------------------------------------------------------------
// Mirrors epbr_core::reference::{build_hiz, march_hiz}.

@group(0) @binding(6) var hiz_tex: texture_2d<f32>;          // all mips (trace)
@group(0) @binding(7) var hiz_src: texture_2d<f32>;          // mip L−1 (downsample)
@group(0) @binding(8) var hiz_dst: texture_storage_2d<r32float, write>;

// Pass `build_hiz` (level 0): planar depth, +∞ (FAR) where nothing was hit.
@compute @workgroup_size(8, 8, 1)
fn build_hiz(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.size.x || gid.y >= params.size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    let n = textureLoad(normal_tex, c, 0).xyz;
    var z = FAR;
    if (surface(c) && any(n != vec3<f32>(0.0))) {
        z = planar_depth(c);
    }
    textureStore(hiz_dst, c, vec4<f32>(z, 0.0, 0.0, 0.0));
}

// Pass `build_hiz` (level L > 0): minimum of each 2×2 block of level L−1.
@compute @workgroup_size(8, 8, 1)
fn build_hiz_level(@builtin(global_invocation_id) gid: vec3<u32>) {
    let dst_size = textureDimensions(hiz_dst);
    if (gid.x >= dst_size.x || gid.y >= dst_size.y) {
        return;
    }
    let src_size = vec2<i32>(textureDimensions(hiz_src));
    let c = vec2<i32>(gid.xy);
    var m = FAR;
    for (var k = 0; k < 4; k = k + 1) {
        let p = 2 * c + vec2<i32>(k & 1, k >> 1u);
        if (p.x < src_size.x && p.y < src_size.y) {
            m = min(m, textureLoad(hiz_src, p, 0).r);
        }
    }
    textureStore(hiz_dst, c, vec4<f32>(m, 0.0, 0.0, 0.0));
}

fn cell_exit(h0: vec2<f32>, delta: vec2<f32>, cell: vec2<i32>, size: f32) -> f32 {
    var tx = FAR;
    if (delta.x > 0.0) {
        tx = ((f32(cell.x) + 1.0) * size - h0.x) / delta.x;
    } else if (delta.x < 0.0) {
        tx = (f32(cell.x) * size - h0.x) / delta.x;
    }
    var ty = FAR;
    if (delta.y > 0.0) {
        ty = ((f32(cell.y) + 1.0) * size - h0.y) / delta.y;
    } else if (delta.y < 0.0) {
        ty = (f32(cell.y) * size - h0.y) / delta.y;
    }
    return min(tx, ty);
}

// Pass `trace_mirror` (Hi-Z variant).
@compute @workgroup_size(8, 8, 1)
fn trace_mirror_hiz(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.size.x || gid.y >= params.size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    let ray = screen_ray(c);
    var found = false;
    var hit_px = vec2<i32>(-1, -1);
    var hit_q = vec2<i32>(-1, -1);
    var hit_at = vec2<f32>(0.0);
    let nudge = 1e-3 / ray.screen_len;
    let top = i32(textureNumLevels(hiz_tex)) - 1;
    let w = f32(params.size.x);
    let h = f32(params.size.y);
    var t = cell_exit(ray.h0, ray.delta, vec2<i32>(max(ray.h0, vec2<f32>(0.0))), 1.0) + nudge;
    var level = 0;
    // An invalid ray visits no cell.
    let visits = select(0u, params.ssrt_max_steps, ray.valid);
    for (var it = 0u; it < visits; it = it + 1u) {
        if (t > 1.0) {
            break;
        }
        let q = ray.h0 + ray.delta * t;
        if (q.x < 0.0 || q.y < 0.0 || q.x >= w || q.y >= h) {
            break;
        }
        let size = f32(1 << u32(level));
        let cell = vec2<i32>(q / size);
        let t_exit = min(cell_exit(ray.h0, ray.delta, cell, size), 1.0);
        let z_in = ray_depth(ray, t);
        let z_out = ray_depth(ray, t_exit);
        if (max(z_in, z_out) < textureLoad(hiz_tex, cell, level).r) {
            // The whole segment is in front of everything in the cell: skip it.
            t = t_exit + nudge;
            level = min(level + 1, top);
        } else if (level > 0) {
            level = level - 1;
        } else {
            if (may_hit(cell, ray.dir)) {
                let z_at_in = surface_depth(cell, q);
                let z_at_out = surface_depth(cell, ray.h0 + ray.delta * t_exit);
                let behind_most = max(z_in - z_at_in, z_out - z_at_out);
                let deep_least = min(z_in - z_at_in * (1.0 + params.ssrt_thickness), z_out - z_at_out * (1.0 + params.ssrt_thickness));
                if (behind_most >= 0.0 && deep_least <= 0.0) {
                    let behind = refine(ray, t - nudge, t_exit);
                    found = true;
                    hit_px = pixel_at(ray.h0, ray.delta, behind);
                    hit_at = ray.h0 + ray.delta * behind;
                    hit_q = cell;
                    break;
                }
            }
            t = t_exit + nudge;
        }
    }
    resolve(c, ray, found, hit_px, hit_q, hit_at);
}

// Pass `gather_bounce`: the next bounce's mirror from the previous bounce's composite
// (radiance_tex) at the traced hits (hit_in: where the ray met the surface, its pixel the
// integer part): conf·radiance(hit) + (1 − conf)·fallback; pixels without a hit keep the
// traced value. a = the traced travel distance.
@compute @workgroup_size(8, 8, 1)
fn gather_bounce(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.size.x || gid.y >= params.size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    let traced = textureLoad(traced_in, c, 0);
    let hit = textureLoad(hit_in, c, 0);
    var rgb = traced.rgb;
    if (hit.x >= 0.0) {
        let conf = hit.z;
        rgb = hit_radiance(vec2<i32>(hit.xy), hit.xy) * conf + textureLoad(fallback_in, c, 0).rgb * (1.0 - conf);
    }
    textureStore(traced_out, c, vec4<f32>(rgb, traced.a));
}
