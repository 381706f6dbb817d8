// Passes `fill_pull_base`, `fill_pull` and `fill_push`: pull-push hole filling of the
// mirror layer (Settings::hole_fill). Mirrors epbr_core::reference::{fill_pull, fill_push}.
//
// The pyramid is a mip chain over the image padded to powers of two: mip m holds level
// m+1, cells of 2^(m+1) pixels. Each cell keeps the farthest surface of its 2×2 children
// (those on that surface's tangent plane, by the blur's bilateral weight), so a nearer
// occluder gives way to the surface it hides. The push gives every pixel the finest
// level's bilinear estimate of a surface its view ray meets behind it.
// #import shared/common.wgsl

@group(0) @binding(1) var mirror_tex: texture_2d<f32>;
@group(0) @binding(2) var depth_tex: texture_2d<f32>;
@group(0) @binding(3) var normal_tex: texture_2d<f32>;
// The level below (pull) or the whole chain (push).
@group(0) @binding(4) var pyramid_color: texture_2d<f32>;
@group(0) @binding(5) var pyramid_position: texture_2d<f32>;
@group(0) @binding(6) var pyramid_normal: texture_2d<f32>;
@group(0) @binding(7) var out_color: texture_storage_2d<rgba32float, write>;
@group(0) @binding(8) var out_position: texture_storage_2d<rgba32float, write>;
@group(0) @binding(9) var out_normal: texture_storage_2d<rgba32float, write>;

struct Cell {
    color: vec4<f32>,     // rgb mean, a = covered fraction (0 = no surface)
    position: vec3<f32>,  // mean camera-space position
    normal: vec3<f32>,    // mean unit normal
}

// As epbr_core::reference's merge: keep the farthest child's surface f and the children
// on its tangent plane, weight coverage·exp(−(|n_f·(x_k − x_f)|/(tol·d_f))²)·max(0, n_f·n_k)^p.
// Four scalar arguments rather than an array: dynamically indexed private arrays spill
// on some drivers (llvmpipe among them).
fn farther(f: Cell, c: Cell) -> Cell {
    // The first child with coverage, replaced only by a strictly farther one.
    if (c.color.a > 0.0 && (f.color.a <= 0.0 || length(c.position) > length(f.position))) {
        return c;
    }
    return f;
}

struct Acc {
    rgb: vec3<f32>,
    pos: vec3<f32>,
    nrm: vec3<f32>,
    wsum: f32,
}

fn accumulate(acc: Acc, c: Cell, f: Cell, tol: f32) -> Acc {
    if (c.color.a <= 0.0) {
        return acc;
    }
    let plane = abs(dot(f.normal, c.position - f.position)) / tol;
    let w = bilateral_weight(c.color.a, plane, max(dot(f.normal, c.normal), 0.0));
    return Acc(acc.rgb + c.color.rgb * w, acc.pos + c.position * w, acc.nrm + c.normal * w, acc.wsum + w);
}

fn merge(a: Cell, b: Cell, c: Cell, d: Cell) -> Cell {
    let f = farther(farther(farther(a, b), c), d);
    if (f.color.a <= 0.0) {
        return Cell(vec4<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    }
    let tol = params.depth_tolerance * length(f.position);
    var acc = Acc(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0), 0.0);
    acc = accumulate(acc, a, f, tol);
    acc = accumulate(acc, b, f, tol);
    acc = accumulate(acc, c, f, tol);
    acc = accumulate(acc, d, f, tol);
    var n = f.normal;
    if (dot(acc.nrm, acc.nrm) > 0.0) {
        n = normalize(acc.nrm);
    }
    return Cell(vec4<f32>(acc.rgb / acc.wsum, acc.wsum / 4.0), acc.pos / acc.wsum, n);
}

fn store_cell(c: vec2<i32>, cell: Cell) {
    textureStore(out_color, c, cell.color);
    textureStore(out_position, c, vec4<f32>(cell.position, 0.0));
    textureStore(out_normal, c, vec4<f32>(cell.normal, 0.0));
}

const CHILDREN: array<vec2<i32>, 4> = array<vec2<i32>, 4>(vec2<i32>(0, 0), vec2<i32>(1, 0), vec2<i32>(0, 1), vec2<i32>(1, 1));

// A pixel as a level-0 cell; sky pixels and the padding have no surface.
fn pixel_cell(p: vec2<i32>) -> Cell {
    if (!in_image(p)) {
        return Cell(vec4<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    }
    let d = textureLoad(depth_tex, p, 0).r;
    let x = ray_dir(f32(p.x), f32(p.y)) * d;
    return Cell(vec4<f32>(textureLoad(mirror_tex, p, 0).rgb, select(0.0, 1.0, d > 0.0)), x, textureLoad(normal_tex, p, 0).xyz);
}

// A cell of the level below; outside its extent, no surface.
fn level_cell(p: vec2<i32>) -> Cell {
    let below = vec2<i32>(textureDimensions(pyramid_color));
    if (p.x >= below.x || p.y >= below.y) {
        return Cell(vec4<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    }
    return Cell(
        textureLoad(pyramid_color, p, 0),
        textureLoad(pyramid_position, p, 0).xyz,
        textureLoad(pyramid_normal, p, 0).xyz,
    );
}

// Level 1 from the image: 2×2 pixels; sky pixels and the padding have no surface.
@compute @workgroup_size(8, 8, 1)
fn fill_pull_base(@builtin(global_invocation_id) gid: vec3<u32>) {
    let extent = textureDimensions(out_color);
    if (gid.x >= extent.x || gid.y >= extent.y) {
        return;
    }
    let p = 2 * vec2<i32>(gid.xy);
    store_cell(
        vec2<i32>(gid.xy),
        merge(pixel_cell(p), pixel_cell(p + vec2<i32>(1, 0)), pixel_cell(p + vec2<i32>(0, 1)), pixel_cell(p + vec2<i32>(1, 1))),
    );
}

// Level ℓ+1 from level ℓ (bound as a single-mip view).
@compute @workgroup_size(8, 8, 1)
fn fill_pull(@builtin(global_invocation_id) gid: vec3<u32>) {
    let extent = textureDimensions(out_color);
    if (gid.x >= extent.x || gid.y >= extent.y) {
        return;
    }
    let p = 2 * vec2<i32>(gid.xy);
    store_cell(
        vec2<i32>(gid.xy),
        merge(level_cell(p), level_cell(p + vec2<i32>(1, 0)), level_cell(p + vec2<i32>(0, 1)), level_cell(p + vec2<i32>(1, 1))),
    );
}

// Per pixel: the first level (finest first) whose bilinear neighbourhood holds a cell
// whose tangent plane meets the view ray r at t = n·x / n·r > d·(1 + thickness). Result:
// colour (a = 1 found, 0 not) and the point r·t̄ on the hidden surface.
struct Hidden {
    color: vec4<f32>,
    position: vec3<f32>,
}

fn hidden_surface(c: vec2<i32>, d: f32) -> Hidden {
    let none = Hidden(vec4<f32>(0.0), vec3<f32>(0.0));
    if (d <= 0.0) {
        return none;
    }
    let ray = ray_dir(f32(c.x), f32(c.y));
    let behind = d * (1.0 + params.ssrt_thickness);
    let levels = i32(textureNumLevels(pyramid_color));
    for (var m = 0; m < levels; m = m + 1) {
        let scale = f32(2 << u32(m));
        // Computed, not queried (lavapipe answers textureDimensions with a runtime level wrongly).
        let extent = max(vec2<i32>(textureDimensions(pyramid_color, 0)) >> vec2<u32>(u32(m)), vec2<i32>(1));
        let uv = (vec2<f32>(c) + 0.5) / scale - 0.5;
        let base = floor(uv);
        let f = uv - base;
        var rgb = vec3<f32>(0.0);
        var t_sum = 0.0;
        var wsum = 0.0;
        for (var k = 0; k < 4; k = k + 1) {
            let o = CHILDREN[k];
            let bw = select(1.0 - f.x, f.x, o.x == 1) * select(1.0 - f.y, f.y, o.y == 1);
            let cell = clamp(vec2<i32>(base) + o, vec2<i32>(0), extent - 1);
            let col = textureLoad(pyramid_color, cell, m);
            let n = textureLoad(pyramid_normal, cell, m).xyz;
            let facing = dot(n, ray);
            if (col.a <= 0.0 || facing > -COS_MIN) {
                continue;
            }
            let t = dot(n, textureLoad(pyramid_position, cell, m).xyz) / facing;
            if (t > behind && t < FAR) {
                let a = bw * col.a;
                rgb = rgb + col.rgb * a;
                t_sum = t_sum + t * a;
                wsum = wsum + a;
            }
        }
        if (wsum > 0.0) {
            return Hidden(vec4<f32>(rgb / wsum, 1.0), ray * (t_sum / wsum));
        }
    }
    return none;
}

@compute @workgroup_size(8, 8, 1)
fn fill_push(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.size.x || gid.y >= params.size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    let h = hidden_surface(c, textureLoad(depth_tex, c, 0).r);
    textureStore(out_color, c, h.color);
    textureStore(out_position, c, vec4<f32>(h.position, 0.0));
}
