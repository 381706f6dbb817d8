// Pass `footprint`: per-pixel kernel ellipses C (px²) of the reflection and transmission
// lobes. Mirrors epbr_core::kernel::footprint; see its docs for the derivation.
// #import shared/common.wgsl

@group(0) @binding(1) var depth_tex: texture_2d<f32>;
@group(0) @binding(2) var normal_tex: texture_2d<f32>;
@group(0) @binding(3) var material_tex: texture_2d<f32>;      // r roughness, g metallic, b transparency
@group(0) @binding(4) var distance_tex: texture_2d<f32>;      // r mirror distance, g background distance
@group(0) @binding(5) var traced_tex: texture_2d<f32>;        // a: SSRT hit distance
@group(0) @binding(6) var mirror_out: texture_storage_2d<rgba32float, write>;
@group(0) @binding(7) var background_out: texture_storage_2d<rgba32float, write>;
@group(0) @binding(8) var distance_cells_tex: texture_2d<f32>; // FLAG_DISTANCE_CELLS: (distance, depth of the casting pixel) per 2×2 cell

fn surface_at(p: vec2<i32>) -> bool {
    return textureLoad(depth_tex, p, 0).r > 0.0 && any(textureLoad(normal_tex, p, 0).xyz != vec3<f32>(0.0));
}

fn position_at(p: vec2<i32>) -> vec3<f32> {
    return ray_dir(f32(p.x), f32(p.y)) * textureLoad(depth_tex, p, 0).r;
}

// Mirror direction of a same-surface neighbour at offset `o`, or zero vector when the
// neighbour is off-image, empty or another surface.
fn neighbour_mirror(c: vec2<i32>, o: vec2<i32>, p: vec3<f32>, n: vec3<f32>, depth: f32) -> vec4<f32> {
    let q = c + o;
    if (!in_image(q) || !surface_at(q)) {
        return vec4<f32>(0.0);
    }
    let m = textureLoad(normal_tex, q, 0).xyz;
    let qp = position_at(q);
    if (!(dot(n, m) > 0.7 && abs(dot(n, qp - p)) < 0.05 * depth)) {
        return vec4<f32>(0.0);
    }
    let v = -ray_dir(f32(q.x), f32(q.y));
    return vec4<f32>(mirror_direction(m, v), 1.0);
}

fn mirror_derivative(c: vec2<i32>, axis: vec2<i32>, p: vec3<f32>, n: vec3<f32>, r0: vec3<f32>, depth: f32, planar: vec3<f32>) -> vec3<f32> {
    let a = neighbour_mirror(c, -axis, p, n, depth);
    let b = neighbour_mirror(c, axis, p, n, depth);
    if (a.w > 0.0 && b.w > 0.0) {
        return (b.xyz - a.xyz) * 0.5;
    }
    if (b.w > 0.0) {
        return b.xyz - r0;
    }
    if (a.w > 0.0) {
        return r0 - a.xyz;
    }
    return planar;
}

fn any_orthonormal(v: vec3<f32>) -> vec3<f32> {
    // Same construction as glam's Vec3::any_orthonormal_vector.
    let sign = select(-1.0, 1.0, v.z >= 0.0);
    let a = -1.0 / (sign + v.z);
    let b = v.x * v.y * a;
    return vec3<f32>(b, sign + v.y * v.y * a, -v.y);
}

// C = (Jᵀ S⁻¹ J + I/c_max²)⁻¹ with S = diag((2α)², (2α n·v)²).
fn pull_back(dir: vec3<f32>, n: vec3<f32>, jx: vec3<f32>, jy: vec3<f32>, alpha: f32, n_dot_v: f32, c_max: f32) -> vec4<f32> {
    var t_par = n - dot(n, dir) * dir;
    if (dot(t_par, t_par) < 1e-12) {
        t_par = any_orthonormal(dir);
    }
    t_par = normalize(t_par);
    let t_perp = cross(dir, t_par);
    let s_par = 2.0 * alpha;
    let s_perp = max(2.0 * alpha * clamp_cos(n_dot_v), 1e-12);
    let a = vec2<f32>(dot(t_par, jx), dot(t_par, jy)) / s_par;
    let b = vec2<f32>(dot(t_perp, jx), dot(t_perp, jy)) / s_perp;
    let reg = 1.0 / (c_max * c_max);
    let m_xx = a.x * a.x + b.x * b.x + reg;
    let m_xy = a.x * a.y + b.x * b.y;
    let m_yy = a.y * a.y + b.y * b.y + reg;
    // det(a·aᵀ + b·bᵀ + reg·I) without the cancellation of m_xx·m_yy − m_xy² (at grazing
    // n·v, b ≫ a and that difference is rounding noise).
    let cross = a.x * b.y - a.y * b.x;
    let det = cross * cross + reg * (dot(a, a) + dot(b, b)) + reg * reg;
    if (!(det > 0.0) || det > 3.0e38) {
        return vec4<f32>(0.0);
    }
    return vec4<f32>(m_yy / det, -m_xy / det, m_xx / det, 0.0);
}

fn parallax(d_v: f32, d: f32) -> f32 {
    if (d >= DISTANCE_ESCAPE) {
        return 0.0;
    }
    return d_v / max(max(d, 1e-4 * d_v), 1e-12);
}

// The travel distance surface pixel c (at p, normal n, depth d) takes from the 2×2 cells:
// bilinear between the rays of the cells around it, as if each were cast from its cell's
// first pixel, over the cells whose ray was cast from c's own surface (the casting depth
// within the SSRT thickness of c's tangent plane there), FAR where escaped rays weigh more
// than the rest; without such a cell, that of the cell, its own or the nearest one across
// each of its sides and corner, cast from the depth nearest d
// (epbr_core::reference::footprint::cell_distance).
fn cell_distance(c: vec2<i32>, p: vec3<f32>, n: vec3<f32>, d: f32) -> f32 {
    let cell = c / 2;
    let odd = (c & vec2<i32>(1)) == vec2<i32>(1);
    let f = select(vec2<f32>(0.0), vec2<f32>(0.5), odd);
    let cells = vec2<i32>((params.size.xy + vec2<u32>(1u)) / 2u);
    var sum = 0.0;
    var finite = 0.0;
    var escaped = 0.0;
    for (var k = 0; k < 4; k = k + 1) {
        let o = vec2<i32>(k & 1, k >> 1u);
        let q = cell + o;
        let w2 = select(vec2<f32>(1.0) - f, f, o == vec2<i32>(1));
        let weight = w2.x * w2.y;
        if (weight == 0.0 || any(q >= cells)) {
            continue;
        }
        let cell_ray = textureLoad(distance_cells_tex, q, 0).rg;
        let ray = ray_dir(f32(2 * q.x), f32(2 * q.y));
        let along = dot(n, ray);
        let on_plane = dot(n, p) / along;
        if (!(cell_ray.y > 0.0) || abs(along) <= 1e-6 || abs(cell_ray.y - on_plane) > params.ssrt_thickness * on_plane) {
            continue;
        }
        if (cell_ray.x < DISTANCE_ESCAPE) {
            sum = sum + weight * cell_ray.x;
            finite = finite + weight;
        } else {
            escaped = escaped + weight;
        }
    }
    if (finite > 0.0 && finite >= escaped) {
        return sum / finite;
    }
    if (escaped > 0.0) {
        return FAR;
    }
    let toward = select(vec2<i32>(-1), vec2<i32>(1), odd);
    var best_gap = FAR;
    var best = FAR;
    for (var k = 0; k < 4; k = k + 1) {
        let q = cell + toward * vec2<i32>(k & 1, k >> 1u);
        if (any(q < vec2<i32>(0)) || any(q >= cells)) {
            continue;
        }
        let cell_ray = textureLoad(distance_cells_tex, q, 0).rg;
        let gap = abs(cell_ray.y - d);
        if (cell_ray.y > 0.0 && gap < best_gap) {
            best_gap = gap;
            best = cell_ray.x;
        }
    }
    return best;
}

@compute @workgroup_size(8, 8, 1)
fn footprint(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.size.x || gid.y >= params.size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    if (!surface_at(c)) {
        textureStore(mirror_out, c, vec4<f32>(0.0));
        textureStore(background_out, c, vec4<f32>(0.0));
        return;
    }
    let i = f32(c.x);
    let j = f32(c.y);
    let d_v = textureLoad(depth_tex, c, 0).r;
    let n = textureLoad(normal_tex, c, 0).xyz;
    let ray = ray_dir(i, j);
    let p = ray * d_v;
    let v = -ray;
    let n_dot_v = clamp_cos(dot(n, v));
    let dvx = -(ray_dir(i + 0.5, j) - ray_dir(i - 0.5, j));
    let dvy = -(ray_dir(i, j + 0.5) - ray_dir(i, j - 0.5));
    let planar_x = -(dvx - 2.0 * dot(dvx, n) * n);
    let planar_y = -(dvy - 2.0 * dot(dvy, n) * n);
    let r_raw = mirror_direction(n, v);
    let r = select(n, normalize(r_raw), dot(r_raw, r_raw) > 0.0);
    let r0 = mirror_direction(n, v);
    let drx = mirror_derivative(c, vec2<i32>(1, 0), p, n, r0, d_v, planar_x);
    let dry = mirror_derivative(c, vec2<i32>(0, 1), p, n, r0, d_v, planar_y);
    let material = unpack_material(textureLoad(material_tex, c, 0));
    let roughness = material.r;
    let alpha = alpha_from_roughness(roughness);
    let c_max = params.footprint_max_px / params.radius_scale;

    var d_m = params.fallback_far;
    if (has_flag(FLAG_MIRROR_DISTANCE)) {
        d_m = textureLoad(distance_tex, c, 0).r;
    } else if (has_flag(FLAG_TRACED_DISTANCE)) {
        let t = textureLoad(traced_tex, c, 0).a;
        d_m = select(params.fallback_far, t, t < DISTANCE_ESCAPE);
    } else if (has_flag(FLAG_DISTANCE_CELLS)) {
        let t = cell_distance(c, p, n, d_v);
        d_m = select(params.fallback_far, t, t < DISTANCE_ESCAPE);
    }
    let pm = parallax(d_v, d_m);
    textureStore(mirror_out, c, pull_back(r, n, drx + planar_x * pm, dry + planar_y * pm, alpha, n_dot_v, c_max));

    var background = vec4<f32>(0.0);
    if (material.b > 0.0) {
        let alpha_t = alpha_from_roughness(roughness * params.transmission_roughness_scale);
        var d_b = params.background_fallback * d_v;
        if (has_flag(FLAG_BACKGROUND_DISTANCE)) {
            let g = textureLoad(distance_tex, c, 0).g;
            d_b = select(d_b, g, g > 0.0);
        }
        let pb = 1.0 + parallax(d_v, d_b);
        background = pull_back(ray, n, -dvx * pb, -dvy * pb, alpha_t, n_dot_v, c_max);
    }
    textureStore(background_out, c, background);
}
