// Deferred lighting of a G-buffer (the engine path): punctual lights through their shadow
// maps and the environment's SH irradiance (light_direct), screen-space bounce rays with
// their occlusion (trace_bounce), the 5×5 same-surface filter that sums E (filter_bounce),
// and the radiance behind transmissive surfaces (shade_behind) or the environment along
// the view rays (environment_background). CPU twin: epbr_core::reference::lighting.
// #import shared/common.wgsl
// #import shared/lut.wgsl
// #import shared/probe.wgsl

struct LightingView {
    camera_to_world: mat4x4<f32>,
    // (light count, shadow-map count, bounce rays, bounce steps)
    counts: vec4<u32>,
    // (bounce max distance scale, bounce thickness, shadow filter: 0 off, 1 hard, 2 pcf3, _)
    bounce: vec4<f32>,
    // The environment's SH9 coefficients times each band's cosine-lobe factor / π.
    sh: array<vec4<f32>, 9>,
}

// A punctual light, KHR_lights_punctual: (colour, intensity), (position, kind: 0 sun,
// 1 point, 2 spot), (unit axis: toward a sun, along a spot, range: ≤ 0 none),
// (spot cos outer, 1 / (cos inner − cos outer), first shadow map, shadow-map count).
struct PunctualLight {
    color_intensity: vec4<f32>,
    position_kind: vec4<f32>,
    axis_range: vec4<f32>,
    cone_maps: vec4<f32>,
}

// One shadow map: world → light, (1 ortho / 0 perspective, half.x or tan(half fov),
// half.y, near), (size, _, _, _).
struct ShadowMapInfo {
    world_to_light: mat4x4<f32>,
    projection: vec4<f32>,
    size: vec4<f32>,
}

@group(0) @binding(1) var<uniform> view: LightingView;
@group(0) @binding(2) var<storage, read> lights: array<PunctualLight>;
@group(0) @binding(3) var<storage, read> shadow_maps: array<ShadowMapInfo>;
@group(0) @binding(4) var shadow_depth: texture_2d_array<f32>;
@group(0) @binding(5) var albedo_tex: texture_2d<f32>;
@group(0) @binding(6) var normal_tex: texture_2d<f32>;
@group(0) @binding(7) var distance_tex: texture_2d<f32>;
@group(0) @binding(8) var material_tex: texture_2d<f32>;
@group(0) @binding(9) var emission_tex: texture_2d<f32>;
@group(0) @binding(10) var direct_out: texture_storage_2d<rgba16float, write>;
@group(0) @binding(11) var ambient_out: texture_storage_2d<rgba16float, write>;
@group(0) @binding(12) var exitant_out: texture_storage_2d<rgba16float, write>;
@group(0) @binding(13) var emission_out: texture_storage_2d<rgba32float, write>;
@group(0) @binding(14) var exitant_tex: texture_2d<f32>;
@group(0) @binding(15) var bounce_out: texture_storage_2d<rgba16float, write>;
@group(0) @binding(16) var bounce_tex: texture_2d<f32>;
@group(0) @binding(17) var direct_tex: texture_2d<f32>;
@group(0) @binding(18) var ambient_tex: texture_2d<f32>;
@group(0) @binding(19) var irradiance_out: texture_storage_2d<rgba32float, write>;
@group(0) @binding(20) var irradiance_tex: texture_2d<f32>;
@group(0) @binding(21) var environment_tex: texture_2d<f32>;
@group(0) @binding(22) var lut_tex: texture_2d<f32>;
@group(0) @binding(23) var burley_tex: texture_2d<f32>;
@group(0) @binding(24) var front_distance_tex: texture_2d<f32>;
@group(0) @binding(25) var background_out: texture_storage_2d<rgba32float, write>;
@group(0) @binding(26) var distances_out: texture_storage_2d<rgba32float, write>;


fn f16_safe(c: vec3<f32>) -> vec4<f32> {
    return vec4<f32>(min(c, vec3<f32>(F16_MAX)), 0.0);
}

fn is_surface(p: vec2<i32>) -> bool {
    return textureLoad(distance_tex, p, 0).r > 0.0 && any(textureLoad(normal_tex, p, 0).xyz != vec3<f32>(0.0));
}

fn to_world_rotation() -> mat3x3<f32> {
    return mat3x3<f32>(view.camera_to_world[0].xyz, view.camera_to_world[1].xyz, view.camera_to_world[2].xyz);
}

// Camera-space point → continuous pixel coordinates (Camera::project); x < 0 when behind.
fn project_in_front(p: vec3<f32>) -> vec2<f32> {
    if (p.z >= -1e-6) {
        return vec2<f32>(-1.0);
    }
    return project(p);
}

fn sh_irradiance(n: vec3<f32>) -> vec3<f32> {
    var y = array<f32, 9>(
        0.2820948,
        0.4886025 * n.y,
        0.4886025 * n.z,
        0.4886025 * n.x,
        1.0925484 * n.x * n.y,
        1.0925484 * n.y * n.z,
        0.31539157 * (3.0 * n.z * n.z - 1.0),
        1.0925484 * n.x * n.z,
        0.5462742 * (n.x * n.x - n.y * n.y),
    );
    var e = vec3<f32>(0.0);
    for (var k = 0; k < 9; k++) {
        e += view.sh[k].xyz * y[k];
    }
    return max(e, vec3<f32>(0.0));
}

fn ggx_specular(n: vec3<f32>, v: vec3<f32>, l: vec3<f32>, f0: vec3<f32>, alpha: f32) -> vec3<f32> {
    let nl0 = dot(n, l);
    let nv0 = dot(n, v);
    if (nl0 <= 0.0 || nv0 <= 0.0) {
        return vec3<f32>(0.0);
    }
    let hh = v + l;
    if (dot(hh, hh) == 0.0) {
        return vec3<f32>(0.0);
    }
    let h = normalize(hh);
    let nv = clamp_cos(nv0);
    let nl = clamp_cos(nl0);
    let a2 = alpha * alpha;
    let d = ggx_d(dot(n, h), alpha);
    let g = 2.0 * nv / (nv + sqrt(a2 + (1.0 - a2) * nv * nv)) * (2.0 * nl / (nl + sqrt(a2 + (1.0 - a2) * nl * nl)));
    let m = clamp(1.0 - clamp(dot(v, h), 0.0, 1.0), 0.0, 1.0);
    let f = f0 + (vec3<f32>(1.0) - f0) * (m * m * m * m * m);
    return f * (d * g / (4.0 * nv * nl));
}

// Continuous texel coordinates (xy) and depth (z) of light-space point q; z < 0: behind a
// perspective map's near plane.
fn shadow_project(m: ShadowMapInfo, q: vec3<f32>) -> vec3<f32> {
    let d = -q.z;
    var ndc: vec2<f32>;
    if (m.projection.x > 0.5) {
        ndc = q.xy / m.projection.yz;
    } else {
        if (d <= m.projection.w * 0.5) {
            return vec3<f32>(0.0, 0.0, -1.0);
        }
        ndc = q.xy / (d * m.projection.y);
    }
    let s = m.size.x;
    return vec3<f32>((ndc.x * 0.5 + 0.5) * s, (0.5 - ndc.y * 0.5) * s, d);
}

fn texel_world(m: ShadowMapInfo, d: f32) -> f32 {
    if (m.projection.x > 0.5) {
        return 2.0 * max(m.projection.y, m.projection.z) / m.size.x;
    }
    return 2.0 * d * m.projection.y / m.size.x;
}

fn shadow_covers(m: ShadowMapInfo, p: vec3<f32>) -> bool {
    let t = shadow_project(m, (m.world_to_light * vec4<f32>(p, 1.0)).xyz);
    let s = m.size.x;
    return t.z >= 0.0 && t.x >= 0.0 && t.x <= s && t.y >= 0.0 && t.y <= s;
}

fn shadow_lit(layer: u32, size: i32, i: i32, j: i32, d: f32, bias: f32) -> f32 {
    let c = vec2<i32>(clamp(i, 0, size - 1), clamp(j, 0, size - 1));
    return select(0.0, 1.0, d <= textureLoad(shadow_depth, c, i32(layer), 0).r + bias);
}

// ShadowMap::visibility.
fn map_visibility(layer: u32, p0: vec3<f32>, n: vec3<f32>, l: vec3<f32>) -> f32 {
    let m = shadow_maps[layer];
    let d0 = -(m.world_to_light * vec4<f32>(p0, 1.0)).z;
    let texel = texel_world(m, max(d0, m.projection.w));
    let cos = clamp(dot(n, l), 0.05, 1.0);
    let sin = sqrt(1.0 - cos * cos);
    let p = p0 + n * (1.5 * texel * sin);
    let t = shadow_project(m, (m.world_to_light * vec4<f32>(p, 1.0)).xyz);
    if (t.z < 0.0) {
        return 1.0;
    }
    let bias = texel * (1.0 + min(sin / cos, 10.0));
    let size = i32(m.size.x);
    let ci = i32(floor(t.x));
    let cj = i32(floor(t.y));
    if (view.bounce.z < 1.5) {
        return shadow_lit(layer, size, ci, cj, t.z, bias);
    }
    var sum = 0.0;
    for (var dj = -1; dj <= 1; dj++) {
        for (var di = -1; di <= 1; di++) {
            sum += shadow_lit(layer, size, ci + di, cj + dj, t.z, bias);
        }
    }
    return sum / 9.0;
}

// LightShadow::visibility: the cube face nearest the direction from the light, else the
// first map covering p; 1 where none does.
fn light_visibility(light: PunctualLight, p: vec3<f32>, n: vec3<f32>, l: vec3<f32>) -> f32 {
    let first = u32(light.cone_maps.z);
    let count = u32(light.cone_maps.w);
    if (count == 6u) {
        let d = -l;
        var axis = array<f32, 6>(d.x, -d.x, d.y, -d.y, d.z, -d.z);
        var face = 0u;
        for (var k = 1u; k < 6u; k++) {
            if (axis[k] >= axis[face]) {
                face = k;
            }
        }
        return map_visibility(first + face, p, n, l);
    }
    for (var k = 0u; k < count; k++) {
        if (shadow_covers(shadow_maps[first + k], p)) {
            return map_visibility(first + k, p, n, l);
        }
    }
    return 1.0;
}

@compute @workgroup_size(8, 8)
fn light_direct(@builtin(global_invocation_id) gid: vec3<u32>) {
    let px = vec2<i32>(gid.xy);
    if (!in_image(px)) {
        return;
    }
    let emitted = textureLoad(emission_tex, px, 0).rgb;
    if (!is_surface(px)) {
        textureStore(direct_out, px, vec4<f32>(0.0));
        textureStore(ambient_out, px, vec4<f32>(0.0));
        textureStore(exitant_out, px, vec4<f32>(0.0));
        textureStore(emission_out, px, vec4<f32>(emitted, 0.0));
        return;
    }
    let rot = to_world_rotation();
    let ray = ray_dir(f32(px.x), f32(px.y));
    let p = (view.camera_to_world * vec4<f32>(ray * textureLoad(distance_tex, px, 0).r, 1.0)).xyz;
    let nw = normalize(rot * textureLoad(normal_tex, px, 0).xyz);
    let v = -(rot * ray);
    let albedo = textureLoad(albedo_tex, px, 0).rgb;
    let mat = textureLoad(material_tex, px, 0);
    var f0 = mix(vec3<f32>(0.04), albedo, clamp(mat.y, 0.0, 1.0));
    if (mat.z > 0.0) {
        f0 = vec3<f32>(0.04);
    }
    let alpha = alpha_from_roughness(mat.x);
    var e = vec3<f32>(0.0);
    var specular = vec3<f32>(0.0);
    for (var k = 0u; k < view.counts.x; k++) {
        let light = lights[k];
        let kind = u32(light.position_kind.w);
        var l = light.axis_range.xyz;
        var irradiance = light.color_intensity.w;
        if (kind != 0u) {
            let to = light.position_kind.xyz - p;
            let d2 = max(dot(to, to), 1e-12);
            let d = sqrt(d2);
            l = to / d;
            var window = 1.0;
            if (light.axis_range.w > 0.0) {
                let q = d / light.axis_range.w;
                window = clamp(1.0 - q * q * q * q, 0.0, 1.0);
            }
            var cone = 1.0;
            if (kind == 2u) {
                let t = clamp((dot(light.axis_range.xyz, -l) - light.cone_maps.x) * light.cone_maps.y, 0.0, 1.0);
                cone = t * t;
            }
            irradiance = light.color_intensity.w * window * cone / d2;
        }
        let cos = dot(nw, l);
        if (cos <= 0.0 || irradiance <= 0.0) {
            continue;
        }
        let arriving = light.color_intensity.xyz * (irradiance * cos * light_visibility(light, p, nw, l));
        e += arriving / PI;
        specular += arriving * ggx_specular(nw, v, l, f0, alpha);
    }
    let ambient = sh_irradiance(nw);
    let diffuse = albedo * (1.0 - mat.y) * (1.0 - mat.z);
    textureStore(direct_out, px, f16_safe(e));
    textureStore(ambient_out, px, f16_safe(ambient));
    textureStore(exitant_out, px, f16_safe(diffuse * (e + ambient) + emitted));
    textureStore(emission_out, px, vec4<f32>(emitted + specular, 0.0));
}

// 16 offsets over a 4×4 tile in Bayer order.
fn tile_offset(i: u32, j: u32) -> f32 {
    var bayer = array<f32, 16>(0.0, 8.0, 2.0, 10.0, 12.0, 4.0, 14.0, 6.0, 3.0, 11.0, 1.0, 9.0, 15.0, 7.0, 13.0, 5.0);
    return (bayer[(j % 4u) * 4u + i % 4u] + 0.5) / 16.0;
}

@compute @workgroup_size(8, 8)
fn trace_bounce(@builtin(global_invocation_id) gid: vec3<u32>) {
    let px = vec2<i32>(gid.xy);
    if (!in_image(px)) {
        return;
    }
    if (!is_surface(px)) {
        textureStore(bounce_out, px, vec4<f32>(0.0, 0.0, 0.0, 1.0));
        return;
    }
    let depth = textureLoad(distance_tex, px, 0).r;
    let p = ray_dir(f32(px.x), f32(px.y)) * depth;
    let nrm = textureLoad(normal_tex, px, 0).xyz;
    let footprint = depth / params.focal_px;
    let origin = p + nrm * (2.0 * footprint);
    let t_min = 2.0 * footprint;
    let t_max = max(clamp(view.bounce.x, 0.01, 100.0) * depth, 4.0 * footprint);
    let steps = clamp(view.counts.w, 4u, 256u);
    let growth = pow(t_max / t_min, 1.0 / f32(steps - 1u));
    var helper = vec3<f32>(1.0, 0.0, 0.0);
    if (abs(nrm.z) < 0.9) {
        helper = vec3<f32>(0.0, 0.0, 1.0);
    }
    let tangent = normalize(cross(helper, nrm));
    let bitangent = cross(nrm, tangent);
    let rays = clamp(view.counts.z, 1u, 64u);
    let offset = tile_offset(gid.x, gid.y);
    let thickness = clamp(view.bounce.y, 0.001, 1.0);
    var open = 0.0;
    var gathered = vec3<f32>(0.0);
    for (var k = 0u; k < rays; k++) {
        let u1 = (f32(k) + 0.5) / f32(rays);
        let u2 = fract(f32(k) * 0.618034 + offset);
        let r = sqrt(u1);
        let phi = 2.0 * PI * u2;
        let local = vec3<f32>(r * cos(phi), r * sin(phi), sqrt(max(1.0 - u1, 0.0)));
        let d = tangent * local.x + bitangent * local.y + nrm * local.z;
        var t = t_min;
        var prev = 0.0;
        var hit = false;
        var hit_at = vec2<i32>(0);
        for (var s = 0u; s < steps; s++) {
            let q = origin + d * t;
            let xy = project_in_front(q);
            if (xy.x < 0.0 || xy.y < 0.0 || xy.x >= f32(params.size.x) || xy.y >= f32(params.size.y)) {
                break;
            }
            let at = vec2<i32>(xy);
            if (any(at != px) && is_surface(at)) {
                let there = textureLoad(distance_tex, at, 0).r;
                let behind = length(q) - there;
                if (behind > 0.0 && behind < max(thickness * there, t - prev)) {
                    hit = true;
                    hit_at = at;
                    break;
                }
            }
            prev = t;
            t *= growth;
        }
        if (hit) {
            gathered += textureLoad(exitant_tex, hit_at, 0).rgb;
        } else {
            open += 1.0;
        }
    }
    textureStore(bounce_out, px, vec4<f32>(min(gathered / f32(rays), vec3<f32>(F16_MAX)), open / f32(rays)));
}

@compute @workgroup_size(8, 8)
fn filter_bounce(@builtin(global_invocation_id) gid: vec3<u32>) {
    let px = vec2<i32>(gid.xy);
    if (!in_image(px)) {
        return;
    }
    let direct = textureLoad(direct_tex, px, 0).rgb;
    let ambient = textureLoad(ambient_tex, px, 0).rgb;
    if (view.counts.z == 0u || !is_surface(px)) {
        textureStore(irradiance_out, px, vec4<f32>(direct + ambient, 0.0));
        return;
    }
    let d0 = textureLoad(distance_tex, px, 0).r;
    let n0 = textureLoad(normal_tex, px, 0).xyz;
    var sum = vec4<f32>(0.0);
    var weight = 0.0;
    let size = vec2<i32>(params.size);
    for (var y = max(px.y - 2, 0); y <= min(px.y + 2, size.y - 1); y++) {
        for (var x = max(px.x - 2, 0); x <= min(px.x + 2, size.x - 1); x++) {
            let k = vec2<i32>(x, y);
            if (!is_surface(k) || abs(textureLoad(distance_tex, k, 0).r - d0) > 0.05 * d0
                || dot(textureLoad(normal_tex, k, 0).xyz, n0) < 0.8) {
                continue;
            }
            sum += textureLoad(bounce_tex, k, 0);
            weight += 1.0;
        }
    }
    let raw = sum / weight;
    textureStore(irradiance_out, px, vec4<f32>(direct + ambient * raw.w + raw.rgb, 0.0));
}

// The environment prefiltered for roughness r (Prefiltered::sample), level 0 unfiltered.
fn environment_rough(dir: vec3<f32>, roughness: f32) -> vec3<f32> {
    return probe_rough(environment_tex, dir, roughness);
}

@compute @workgroup_size(8, 8)
fn shade_behind(@builtin(global_invocation_id) gid: vec3<u32>) {
    let px = vec2<i32>(gid.xy);
    if (!in_image(px)) {
        return;
    }
    let rot = to_world_rotation();
    let ray = ray_dir(f32(px.x), f32(px.y));
    let front = textureLoad(front_distance_tex, px, 0).r;
    if (!is_surface(px)) {
        textureStore(background_out, px, vec4<f32>(probe_sample(environment_tex, 0, rot * ray), 0.0));
        textureStore(distances_out, px, vec4<f32>(0.0, FAR, 0.0, 0.0));
        return;
    }
    let n = textureLoad(normal_tex, px, 0).xyz;
    let v = -ray;
    let mat = textureLoad(material_tex, px, 0);
    let a = textureLoad(albedo_tex, px, 0).rgb;
    let e = sample_lut(clamp_cos(dot(n, v)), mat.x);
    let f0 = mix(vec3<f32>(0.04), a, clamp(mat.y, 0.0, 1.0));
    let env = environment_rough(rot * mirror_direction(n, v), mat.x);
    let radiance = a * (1.0 - mat.y) * textureLoad(irradiance_tex, px, 0).rgb + textureLoad(emission_tex, px, 0).rgb
        + (f0 * e.a + vec3<f32>(e.b)) * env;
    var gap = FAR;
    if (front > 0.0) {
        gap = max(textureLoad(distance_tex, px, 0).r - front, 0.0);
    }
    textureStore(background_out, px, vec4<f32>(radiance, 0.0));
    textureStore(distances_out, px, vec4<f32>(0.0, gap, 0.0, 0.0));
}

@compute @workgroup_size(8, 8)
fn environment_background(@builtin(global_invocation_id) gid: vec3<u32>) {
    let px = vec2<i32>(gid.xy);
    if (!in_image(px)) {
        return;
    }
    let ray = to_world_rotation() * ray_dir(f32(px.x), f32(px.y));
    textureStore(background_out, px, vec4<f32>(probe_sample(environment_tex, 0, ray), 0.0));
}
