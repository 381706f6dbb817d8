// Passes `tail_pull_base`, `tail_pull` (the multi-scale pyramid of a layer, and for the
// mirror its geometry) and `blur_tail` (the lobe beyond the core, gathered from it in at
// most `params.tail_rings` rings of TAIL_TAPS taps at coarser levels), or with
// `params.tail_stride` > 1 `blur_tail_coarse` (the tail alone at one pixel of each cell),
// `blur_tail_upsample` (spread to the cell's pixels) and `blur_tail_fallback` (the pixels
// with no cell on their surface, listed by the upsample). Mirrors epbr_core::reference::tail,
// whose module docs derive the ring masses and radii.
// {{STORAGE_FORMAT}} is replaced by the intermediate layers' format.
// #import shared/common.wgsl
// #import shared/kernel.wgsl

// The core is the exact 2D kernel (its mass is summed over its taps), else the separable pair.
override EXACT_CORE: bool = false;
// Off-image taps count as missing coverage (Settings::coverage_edges).
override EDGES_MISSING: bool = false;
// Depth/normal weights against the cells' mean geometry (the mirror layer); off for the
// background layer, radiance along view rays, where every pixel counts.
override BILATERAL: bool = true;
// Taps read four cells bilinearly, else the one cell under them (Settings::tail_reads).
override BILINEAR: bool = true;
// The finest level taps read (Settings::tail_finest_level); rings that would read finer
// take the core. The full-resolution path is compiled only at 0, since lavapipe runs both
// sides of a branch its lanes split on.
override FINEST_LEVEL: i32 = 0;
// Some fine ring reads the pyramid (a cell of the finest level read is narrower than the
// stride): the upsample gathers those rings at the pixel. Off, its ring loop is not built:
// lavapipe runs a branch's code even where no lane takes it.
override FINE_READS: bool = true;
override STORE_MAX: f32 = 65504.0;

const SQRT2: f32 = 1.41421356;

@group(0) @binding(1) var src_tex: texture_2d<f32>;           // the layer before the blur
@group(0) @binding(2) var depth_tex: texture_2d<f32>;
@group(0) @binding(3) var normal_tex: texture_2d<f32>;
@group(0) @binding(4) var pyramid_color: texture_2d<f32>;     // level L−1 (pull) or all levels (tail)
// s·x (f32 bits) and the code of s·n (pack_geometry); the weight s is pyramid_color's alpha.
@group(0) @binding(5) var pyramid_geometry: texture_2d<u32>;
@group(0) @binding(7) var out_color: texture_storage_2d<rgba32float, write>;
@group(0) @binding(8) var out_geometry: texture_storage_2d<rgba32uint, write>;
@group(0) @binding(10) var core_tex: texture_2d<f32>;         // the core's result
@group(0) @binding(11) var ellipse_tex: texture_2d<f32>;
@group(0) @binding(12) var dst: texture_storage_2d<{{STORAGE_FORMAT}}, write>;
@group(0) @binding(13) var coarse_out: texture_storage_2d<rgba32float, write>;     // (Σ w·rgb, Σ w) / coarse mass
@group(0) @binding(14) var coarse_geometry_out: texture_storage_2d<rgba32float, write>; // (counted mass / coarse mass, depth, octahedral normal) of the representative
@group(0) @binding(15) var coarse_tex: texture_2d<f32>;
@group(0) @binding(16) var coarse_geometry_tex: texture_2d<f32>;

// The pixels the upsample leaves to `blur_tail_fallback` (linear indices), and that
// dispatch's workgroup counts, which the upsample raises as it lists them.
struct FallbackList {
    count: atomic<u32>,
    pixels: array<u32>,
}
struct DispatchArgs {
    x: atomic<u32>,
    y: u32,
    z: u32,
}
@group(0) @binding(17) var<storage, read_write> fallback_list: FallbackList;
@group(0) @binding(18) var<storage, read_write> fallback_args: DispatchArgs;
const FALLBACK_GROUP: u32 = 64u;
const MAX_GROUPS: u32 = 65535u;

struct Cell {
    color: vec4<f32>,
    position: vec4<f32>,
    normal: vec4<f32>,
}

// Level 0 at pixel p: (s·rgb, s), (s·x, s), (s·n, s); s = 1 on a surface (tail::level0).
fn level0(p: vec2<i32>) -> Cell {
    if (!in_image(p)) {
        return Cell(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    }
    if (!BILATERAL) {
        return Cell(vec4<f32>(textureLoad(src_tex, p, 0).rgb, 1.0), vec4<f32>(0.0), vec4<f32>(0.0));
    }
    let d = textureLoad(depth_tex, p, 0).r;
    let n = textureLoad(normal_tex, p, 0).xyz;
    if (!(d > 0.0) || all(n == vec3<f32>(0.0))) {
        return Cell(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    }
    let x = ray_dir(f32(p.x), f32(p.y)) * d;
    return Cell(vec4<f32>(textureLoad(src_tex, p, 0).rgb, 1.0), vec4<f32>(x, 1.0), vec4<f32>(n, 1.0));
}

// A mean normal (components in [−1, 1]) as one word of 11, 11 and 10 bits
// (epbr_core::pyramid::tail_normal_code).
fn normal_code(n: vec3<f32>) -> u32 {
    let h = vec3<f32>(TAIL_NORMAL_HALF_STEPS);
    let q = vec3<u32>(floor(clamp(n, vec3<f32>(-1.0), vec3<f32>(1.0)) * h + h + 0.5));
    return (q.x << 21u) | (q.y << 10u) | q.z;
}

// The mean normal a code stands for (epbr_core::pyramid::tail_normal_of_code).
fn normal_of_code(code: u32) -> vec3<f32> {
    let h = vec3<f32>(TAIL_NORMAL_HALF_STEPS);
    let q = vec3<f32>(vec3<u32>(code >> 21u, (code >> 10u) & 2047u, code & 1023u));
    return (q - h) / h;
}

// A cell's geometry in one texel: s·x (f32 bits) and the code of s·n.
fn pack_geometry(cell: Cell) -> vec4<u32> {
    return vec4<u32>(bitcast<vec3<u32>>(cell.position.xyz), normal_code(cell.normal.xyz));
}

// The cell of colour `color` (its alpha the weight s) and packed geometry `g`.
fn unpack_cell(color: vec4<f32>, g: vec4<u32>) -> Cell {
    return Cell(color, vec4<f32>(bitcast<vec3<f32>>(g.xyz), color.a), vec4<f32>(normal_of_code(g.w), color.a));
}

fn store_cell(c: vec2<i32>, cell: Cell) {
    textureStore(out_color, c, cell.color);
    if (BILATERAL) {
        textureStore(out_geometry, c, pack_geometry(cell));
    }
}

// Level 1 from the full-resolution pixels (tail::tail_pull).
@compute @workgroup_size(8, 8, 1)
fn tail_pull_base(@builtin(global_invocation_id) gid: vec3<u32>) {
    let size = textureDimensions(out_color);
    if (gid.x >= size.x || gid.y >= size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    var sum = Cell(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    for (var k = 0; k < 4; k = k + 1) {
        let child = level0(2 * c + vec2<i32>(k % 2, k / 2));
        sum = Cell(sum.color + child.color, sum.position + child.position, sum.normal + child.normal);
    }
    store_cell(c, Cell(sum.color * 0.25, sum.position * 0.25, sum.normal * 0.25));
}

// Level L from level L − 1 (tail::tail_pull).
@compute @workgroup_size(8, 8, 1)
fn tail_pull(@builtin(global_invocation_id) gid: vec3<u32>) {
    let size = textureDimensions(out_color);
    if (gid.x >= size.x || gid.y >= size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    let below = vec2<i32>(textureDimensions(pyramid_color, 0));
    var sum = Cell(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    for (var k = 0; k < 4; k = k + 1) {
        let p = 2 * c + vec2<i32>(k % 2, k / 2);
        if (p.x < below.x && p.y < below.y) {
            var child = Cell(textureLoad(pyramid_color, p, 0), vec4<f32>(0.0), vec4<f32>(0.0));
            if (BILATERAL) {
                child = unpack_cell(child.color, textureLoad(pyramid_geometry, p, 0));
            }
            sum = Cell(sum.color + child.color, sum.position + child.position, sum.normal + child.normal);
        }
    }
    store_cell(c, Cell(sum.color * 0.25, sum.position * 0.25, sum.normal * 0.25));
}

// erf, Abramowitz–Stegun 7.1.26 (tail::erf).
fn erf(x: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.3275911 * abs(x));
    let y = 1.0 - (((((1.0614054 * t - 1.4531521) * t) + 1.4214137) * t - 0.28449674) * t + 0.2548296) * t * exp(-x * x);
    return select(-y, y, x >= 0.0);
}

fn marginal_mass(u: f32) -> f32 {
    if (KERNEL_SHAPE == 0u) {
        return erf(u / (GAUSSIAN_KAPPA * 1.41421356));
    }
    return u / sqrt(1.0 + u * u);
}

fn disk_mass(rho: f32) -> f32 {
    if (rho >= FAR) {
        return 1.0;
    }
    if (KERNEL_SHAPE == 0u) {
        return 1.0 - exp(-rho * rho / (2.0 * GAUSSIAN_KAPPA * GAUSSIAN_KAPPA));
    }
    return rho * rho / (1.0 + rho * rho);
}

fn disk_radius(mass: f32) -> f32 {
    let m = clamp(mass, 0.0, 1.0 - 1e-7);
    if (KERNEL_SHAPE == 0u) {
        return GAUSSIAN_KAPPA * sqrt(-2.0 * log(1.0 - m));
    }
    return sqrt(m / (1.0 - m));
}

// The core's share of the lobe (tail::core_mass).
fn core_mass(e: vec4<f32>) -> f32 {
    let cx = sqrt(max(e.x, 0.0));
    let cy = sqrt(max(e.z, 0.0));
    let rx = radius_px(cx);
    let ry = radius_px(cy);
    if (EXACT_CORE) {
        let det = e.x * e.z - e.y * e.y;
        if ((rx < 0.5 && ry < 0.5) || det <= 1e-12) {
            return 1.0;
        }
        let ix = i32(floor(rx));
        let iy = i32(floor(ry));
        var sum = 0.0;
        for (var dy = -iy; dy <= iy; dy = dy + 1) {
            for (var dx = -ix; dx <= ix; dx = dx + 1) {
                sum = sum + weight_2d(mahalanobis2(e, vec2<f32>(f32(dx), f32(dy))));
            }
        }
        var integral = PI;
        if (KERNEL_SHAPE == 0u) {
            integral = 2.0 * PI * GAUSSIAN_KAPPA * GAUSSIAN_KAPPA;
        }
        return min(sum / (integral * sqrt(det)), 1.0);
    }
    var mx = 1.0;
    if (!(rx < 0.5 || cx <= 0.0)) {
        mx = marginal_mass(rx / cx);
    }
    var my = 1.0;
    if (!(ry < 0.5 || cy <= 0.0)) {
        my = marginal_mass(ry / cy);
    }
    return mx * my;
}

fn store(c: vec2<i32>, v: vec4<f32>) {
    textureStore(dst, c, layer_value(v, STORE_MAX));
}

// The ring ratio from ρ₀ to ρ_end in at most `max_rings` rings (tail::ring_ratio).
fn ring_ratio(rho0: f32, rho_end: f32, max_rings: u32) -> f32 {
    let span = rho_end / max(rho0, 1e-12);
    if (log(span) > f32(max_rings) * log(SQRT2)) {
        return pow(span, 1.0 / f32(max_rings));
    }
    return SQRT2;
}

// One cell of level `level` (0: full resolution); empty outside the level.
fn read_cell(level: i32, cell: vec2<i32>, dims: vec2<i32>) -> Cell {
    if (cell.x < 0 || cell.y < 0 || cell.x >= dims.x || cell.y >= dims.y) {
        return Cell(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    }
    if (FINEST_LEVEL == 0) {
        if (level == 0) {
            return level0(cell);
        }
    }
    let mip = level - 1;
    if (!BILATERAL) {
        return Cell(textureLoad(pyramid_color, cell, mip), vec4<f32>(0.0), vec4<f32>(0.0));
    }
    return unpack_cell(textureLoad(pyramid_color, cell, mip), textureLoad(pyramid_geometry, cell, mip));
}

// Cells of level `level` (0: the image). Mip m is max(1, mip 0 >> m): lavapipe's
// textureDimensions with a runtime level returned sizes that rejected every cell of a
// chain of more than 2 mips.
fn level_size(level: i32) -> vec2<i32> {
    if (level == 0) {
        return vec2<i32>(params.size);
    }
    return max(vec2<i32>(textureDimensions(pyramid_color, 0)) >> vec2<u32>(u32(level - 1)), vec2<i32>(1));
}

// The weights of the four cells around a bilinear read at fraction f past the first, in
// the order (0, 0), (1, 0), (0, 1), (1, 1) (tail::bilinear_corners).
fn bilinear_weights(f: vec2<f32>) -> array<f32, 4> {
    return array<f32, 4>((1.0 - f.x) * (1.0 - f.y), f.x * (1.0 - f.y), (1.0 - f.x) * f.y, f.x * f.y);
}

// Bilinear read of level `level` at pixel position xy (tail::read_bilinear).
fn read_bilinear(level: i32, xy: vec2<f32>) -> Cell {
    let dims = level_size(level);
    let uv = xy / f32(1u << u32(level)) - 0.5;
    let base = floor(uv);
    let f = uv - base;
    let b = vec2<i32>(base);
    let w = bilinear_weights(f);
    var out = Cell(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    for (var k = 0; k < 4; k = k + 1) {
        let cell = read_cell(level, b + vec2<i32>(k % 2, k / 2), dims);
        out = Cell(out.color + cell.color * w[k], out.position + cell.position * w[k], out.normal + cell.normal * w[k]);
    }
    return out;
}

// What a pixel's taps gathered onto what it starts from: Σ w·rgb, Σ w, and the mass of the
// taps that count toward coverage (tail::Gathered).
struct Gathered {
    sum: vec3<f32>,
    weight: f32,
    counted: f32,
}

// The tail is there: the core does not hold the lobe (tail::tail_taps' first test).
fn has_tail(e: vec4<f32>, m_core: f32) -> bool {
    return !(m_core >= 1.0 - 1e-6 || e.x <= 0.0 || e.z <= 0.0);
}

// The rings of a pixel's tail (tail::tail_taps): the kernel's Cholesky factor, its
// smallest scale, the first ring's inner radius and the ring ratio.
struct Rings {
    l00: f32,
    l10: f32,
    l11: f32,
    c_min: f32,
    rho0: f32,
    q: f32,
    max_rings: u32,
    reach: f32,
    levels: i32,
}

fn tail_rings(e: vec4<f32>, m_core: f32) -> Rings {
    let reach = sqrt(f32(params.size.x * params.size.x + params.size.y * params.size.y));
    let l00 = sqrt(e.x);
    let l10 = e.y / l00;
    let l11 = sqrt(max(e.z - l10 * l10, 0.0));
    let half_trace = 0.5 * (e.x + e.z);
    let disc = sqrt(0.25 * (e.x - e.z) * (e.x - e.z) + e.y * e.y);
    let c_min = sqrt(max(half_trace - disc, 0.0));
    let rho0 = disk_radius(m_core);
    let rho_end = min(disk_radius(1.0 - TAIL_LAST_MASS), reach / max(c_min, 1e-12));
    let max_rings = clamp(params.tail_rings, 1u, TAIL_MAX_RINGS);
    let q = ring_ratio(rho0, rho_end, max_rings);
    return Rings(l00, l10, l11, c_min, rho0, q, max_rings, reach, i32(textureNumLevels(pyramid_color)));
}

// One ring from inner radius lo: its outer radius (the next ring's inner one), the radius
// its taps sit at, the level they read, each tap's mass, and whether it is the last.
struct Ring {
    outer: f32,
    rho: f32,
    level: i32,
    mass: f32,
    last: bool,
    core: bool,
}

fn ring_at(r: Rings, ring: u32, lo: f32) -> Ring {
    let outer = r.q * lo;
    let last = ring + 1u == r.max_rings || outer * r.c_min > r.reach || 1.0 - disk_mass(outer) < TAIL_LAST_MASS;
    var hi = outer;
    if (last) {
        hi = FAR;
    }
    let mass_lo = disk_mass(lo);
    let mass_hi = disk_mass(hi);
    let rho = disk_radius(0.5 * (mass_lo + mass_hi));
    let along = 6.28318531 / f32(TAIL_TAPS) * rho * r.c_min;
    var across = 0.0;
    if (!last) {
        across = (hi - lo) * r.c_min;
    }
    let spacing = max(max(along, across), 1.0);
    var level = i32(ceil(log2(spacing)));
    if (BILINEAR) {
        level = i32(round(log2(spacing)));
    }
    let core = level < FINEST_LEVEL;
    return Ring(outer, rho, min(max(level, FINEST_LEVEL), r.levels), (mass_hi - mass_lo) / f32(TAIL_TAPS), last, core);
}

// Which of a pixel's rings gather_tail takes (tail::RingsTaken): all, those whose cells
// are narrower than the stride (taken at the pixel), or the rest (taken at one pixel of
// each cell and spread).
const ALL_RINGS: u32 = 0u;
const FINE_RINGS: u32 = 1u;
const COARSE_RINGS: u32 = 2u;

// The ring reads cells at least the stride wide (tail::coarse_ring); a ring that takes
// the core is fine, taken with the core at the pixel.
fn coarse_ring(rg: Ring) -> bool {
    return !rg.core && (1u << u32(max(rg.level, 0))) >= params.tail_stride;
}

// The mass of a pixel's rings by how they are taken (tail::ring_masses): (coarse, those
// that take the core, fine ones that read the pyramid).
fn ring_masses(r: Rings) -> vec3<f32> {
    var total = vec3<f32>(0.0);
    var lo = r.rho0;
    for (var ring = 0u; ring < r.max_rings; ring = ring + 1u) {
        let rg = ring_at(r, ring, lo);
        let m = rg.mass * f32(TAIL_TAPS);
        if (coarse_ring(rg)) {
            total.x = total.x + m;
        } else if (rg.core) {
            total.y = total.y + m;
        } else {
            total.z = total.z + m;
        }
        if (rg.last) {
            break;
        }
        lo = rg.outer;
    }
    return total;
}

// The core's share a pixel's gather starts from: (m_core·a·rgb, m_core·a, m_core)
// (tail::core_share).
fn core_share(core: vec4<f32>, m_core: f32) -> Gathered {
    let core_weight = m_core * core.a;
    return Gathered(core.rgb * core_weight, core_weight, m_core);
}

// acc with `mass` of the lobe taking the pixel's core (rgb, coverage) (tail::take_core).
fn take_core(acc: Gathered, core: vec4<f32>, mass: f32) -> Gathered {
    let w = mass * core.a;
    return Gathered(acc.sum + core.rgb * w, acc.weight + w, acc.counted + mass);
}

// The taps of pixel c (its rings r, its geometry d and n; tail::tail_taps) of the rings
// `taken` says, gathered onto acc (tail::gather_tail); rings that take the core take
// `core` (the pixel's core: rgb, coverage).
fn gather_tail(c: vec2<i32>, r: Rings, d: f32, n: vec3<f32>, core: vec4<f32>, start: Gathered, taken: u32) -> Gathered {
    var acc = start;
    let p = ray_dir(f32(c.x), f32(c.y)) * d;
    let l00 = r.l00;
    let l10 = r.l10;
    let l11 = r.l11;
    var lo = r.rho0;
    for (var ring = 0u; ring < r.max_rings; ring = ring + 1u) {
        let rg = ring_at(r, ring, lo);
        let last = rg.last;
        let outer = rg.outer;
        let rho = rg.rho;
        let level = rg.level;
        let mass = rg.mass;
        var dir = vec2<f32>(1.0, 0.0);
        if (ring % 2u == 1u) {
            dir = RING_HALF_STEP;
        }
        var taps = TAIL_TAPS;
        let coarse = coarse_ring(rg);
        if ((taken == FINE_RINGS && coarse) || (taken == COARSE_RINGS && !coarse)) {
            taps = 0u;
        }
        // Within the core's reach: its taps take the core's value, no reads (a loop, so
        // that lanes outside such a ring skip it).
        var core_taps = 0u;
        if (rg.core) {
            core_taps = taps;
            taps = 0u;
        }
        for (var t = 0u; t < core_taps; t = t + 1u) {
            acc = take_core(acc, core, mass);
        }
        for (var t = 0u; t < taps; t = t + 1u) {
            let offset = vec2<f32>(l00 * dir.x, l10 * dir.x + l11 * dir.y) * rho;
            dir = vec2<f32>(dir.x * RING_STEP - dir.y * RING_STEP, dir.y * RING_STEP + dir.x * RING_STEP);
            let x = f32(c.x) + 0.5 + offset.x;
            let y = f32(c.y) + 0.5 + offset.y;
            if (x < 0.0 || y < 0.0 || x >= f32(params.size.x) || y >= f32(params.size.y)) {
                if (EDGES_MISSING) {
                    acc.counted = acc.counted + mass;
                }
                continue;
            }
            acc.counted = acc.counted + mass;
            var cellv: Cell;
            if (BILINEAR) {
                cellv = read_bilinear(level, vec2<f32>(x, y));
            } else {
                cellv = read_cell(level, vec2<i32>(i32(x), i32(y)) >> vec2<u32>(u32(level)), level_size(level));
            }
            if (cellv.color.a <= 0.0) {
                continue;
            }
            var w = mass * cellv.color.a;
            if (BILATERAL) {
                if (cellv.position.w <= 0.0) {
                    continue;
                }
                let x_mean = cellv.position.xyz / cellv.position.w;
                var n_mean = vec3<f32>(0.0);
                if (dot(cellv.normal.xyz, cellv.normal.xyz) > 0.0) {
                    n_mean = normalize(cellv.normal.xyz);
                }
                let plane = dot(n, x_mean - p) / (params.depth_tolerance * d);
                w = bilateral_weight(w, plane, max(dot(n, n_mean), 0.0));
            }
            acc.sum = acc.sum + cellv.color.rgb / cellv.color.a * w;
            acc.weight = acc.weight + w;
        }
        if (last) {
            break;
        }
        lo = outer;
    }
    return acc;
}

// The core with what the tail gathered; the core alone where nothing was (tail::combine).
fn combine(core: vec4<f32>, all: Gathered) -> vec4<f32> {
    if (all.weight > 0.0 && all.counted > 0.0) {
        return vec4<f32>(all.sum / all.weight, all.weight / all.counted);
    }
    return core;
}

// The geometry the tail weighs by at pixel c: (depth, normal); depth 0 off a surface on
// the mirror layer, 1 on the background layer (no weights).
fn tail_geometry(c: vec2<i32>) -> vec4<f32> {
    if (!BILATERAL) {
        return vec4<f32>(1.0, 0.0, 0.0, 0.0);
    }
    let d = textureLoad(depth_tex, c, 0).r;
    let n = textureLoad(normal_tex, c, 0).xyz;
    if (!(d > 0.0) || all(n == vec3<f32>(0.0))) {
        return vec4<f32>(0.0);
    }
    return vec4<f32>(d, n);
}

// Pixel c's core combined with all the rings of its tail (tail::whole_tail).
fn whole_tail(c: vec2<i32>) -> vec4<f32> {
    let core = textureLoad(core_tex, c, 0);
    let e = textureLoad(ellipse_tex, c, 0);
    let m_core = core_mass(e);
    if (!has_tail(e, m_core)) {
        return core;
    }
    let g = tail_geometry(c);
    if (!(g.x > 0.0)) {
        return core;
    }
    let start = core_share(core, m_core);
    return combine(core, gather_tail(c, tail_rings(e, m_core), g.x, g.yzw, core, start, ALL_RINGS));
}

// The core combined with the rings of the tail at every pixel (tail::blur_tail).
@compute @workgroup_size(8, 8, 1)
fn blur_tail(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.size.x || gid.y >= params.size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    store(c, whole_tail(c));
}

// A unit normal as two numbers, its octahedral map (tail::oct_encode); 0 stays 0.
fn oct_encode(n: vec3<f32>) -> vec2<f32> {
    let l1 = abs(n.x) + abs(n.y) + abs(n.z);
    if (!(l1 > 0.0)) {
        return vec2<f32>(0.0);
    }
    let p = n.xy / l1;
    if (n.z >= 0.0) {
        return p;
    }
    return (vec2<f32>(1.0) - abs(p.yx)) * select(vec2<f32>(-1.0), vec2<f32>(1.0), p >= vec2<f32>(0.0));
}

// The unit normal of an octahedral map (tail::oct_decode).
fn oct_decode(e: vec2<f32>) -> vec3<f32> {
    var v = vec3<f32>(e, 1.0 - abs(e.x) - abs(e.y));
    if (v.z < 0.0) {
        v = vec3<f32>((vec2<f32>(1.0) - abs(e.yx)) * select(vec2<f32>(-1.0), vec2<f32>(1.0), e >= vec2<f32>(0.0)), v.z);
    }
    return normalize(v);
}

// The pixel whose tail stands for coarse cell cell (tail::tail_representative).
fn tail_representative(cell: vec2<i32>) -> vec2<i32> {
    let stride = i32(params.tail_stride);
    return min(cell * stride + vec2<i32>(stride / 2), vec2<i32>(params.size) - vec2<i32>(1));
}

// The coarse rings of the tail at one pixel of each tail_stride² cell, per unit of their
// mass (tail::blur_tail_coarse).
@compute @workgroup_size(8, 8, 1)
fn blur_tail_coarse(@builtin(global_invocation_id) gid: vec3<u32>) {
    let size = textureDimensions(coarse_out);
    if (gid.x >= size.x || gid.y >= size.y) {
        return;
    }
    let cell = vec2<i32>(gid.xy);
    let c = tail_representative(cell);
    let e = textureLoad(ellipse_tex, c, 0);
    let m_core = core_mass(e);
    let g = tail_geometry(c);
    var mass = 0.0;
    var rings: Rings;
    if (has_tail(e, m_core) && g.x > 0.0) {
        rings = tail_rings(e, m_core);
        mass = ring_masses(rings).x;
    }
    if (!(mass > 0.0)) {
        textureStore(coarse_out, cell, vec4<f32>(0.0));
        textureStore(coarse_geometry_out, cell, vec4<f32>(-1.0, 0.0, 0.0, 0.0));
        return;
    }
    // Coarse rings never take the core.
    let gathered = gather_tail(c, rings, g.x, g.yzw, vec4<f32>(0.0), Gathered(vec3<f32>(0.0), 0.0, 0.0), COARSE_RINGS);
    textureStore(coarse_out, cell, vec4<f32>(gathered.sum, gathered.weight) / mass);
    // The representative's geometry beside it, so that the upsample weighs a cell by one read.
    textureStore(coarse_geometry_out, cell, vec4<f32>(gathered.counted / mass, g.x, oct_encode(g.yzw)));
}

// Each pixel's core with its fine rings and the coarse rings of the cells around it on its
// own surface, scaled by its own coarse rings' mass; where none of those cells is on its
// surface, all its rings, as blur_tail (tail::blur_tail_upsample).
@compute @workgroup_size(8, 8, 1)
fn blur_tail_upsample(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.size.x || gid.y >= params.size.y) {
        return;
    }
    let c = vec2<i32>(gid.xy);
    let core = textureLoad(core_tex, c, 0);
    let e = textureLoad(ellipse_tex, c, 0);
    let m_core = core_mass(e);
    let g = tail_geometry(c);
    if (!(g.x > 0.0) || !has_tail(e, m_core)) {
        store(c, core);
        return;
    }
    let start = core_share(core, m_core);
    let rings = tail_rings(e, m_core);
    let masses = ring_masses(rings);
    let mass = masses.x;
    // The cells' share of the coarse rings, if any cell is on the pixel's surface.
    var cells = Gathered(vec3<f32>(0.0), 0.0, 0.0);
    if (mass > 0.0) {
        let stride = f32(params.tail_stride);
        let half = f32(params.tail_stride / 2u);
        let uv = (vec2<f32>(c) - vec2<f32>(half)) / stride;
        let base = floor(uv);
        let f = uv - base;
        let b = vec2<i32>(base);
        let dims = vec2<i32>(textureDimensions(coarse_tex));
        let bw = bilinear_weights(f);
        let p = ray_dir(f32(c.x), f32(c.y)) * g.x;
        var colour = vec4<f32>(0.0);
        var counted = 0.0;
        var wsum = 0.0;
        for (var k = 0; k < 4; k = k + 1) {
            let cell = b + vec2<i32>(k % 2, k / 2);
            if (bw[k] <= 0.0 || cell.x < 0 || cell.y < 0 || cell.x >= dims.x || cell.y >= dims.y) {
                continue;
            }
            let share = textureLoad(coarse_geometry_tex, cell, 0);
            if (share.x < 0.0) {
                continue;
            }
            var w = bw[k];
            if (BILATERAL) {
                let r = tail_representative(cell);
                let plane = dot(g.yzw, ray_dir(f32(r.x), f32(r.y)) * share.y - p) / (params.depth_tolerance * g.x);
                w = bilateral_weight(w, plane, max(dot(g.yzw, oct_decode(share.zw)), 0.0));
            }
            colour = colour + textureLoad(coarse_tex, cell, 0) * w;
            counted = counted + share.x * w;
            wsum = wsum + w;
        }
        if (!(wsum > TAIL_UPSAMPLE_MIN_WEIGHT)) {
            // No cell on its surface: listed for blur_tail_fallback, which gathers all its rings.
            let k = atomicAdd(&fallback_list.count, 1u);
            fallback_list.pixels[k] = u32(c.y) * params.size.x + u32(c.x);
            atomicMax(&fallback_args.x, min(k / FALLBACK_GROUP + 1u, MAX_GROUPS));
            return;
        }
        let k = mass / wsum;
        cells = Gathered(colour.rgb * k, colour.a * k, counted * k);
    }
    var own: Gathered;
    if (FINE_READS && masses.z > 0.0) {
        own = gather_tail(c, rings, g.x, g.yzw, core, start, FINE_RINGS);
    } else {
        // The only fine rings take the core: their mass, no ring loop.
        own = take_core(start, core, masses.y);
    }
    store(c, combine(core, Gathered(own.sum + cells.sum, own.weight + cells.weight, own.counted + cells.counted)));
}

// The pixels blur_tail_upsample listed, each its core with all its rings, as blur_tail
// (tail::blur_tail_fallback). Dispatched indirectly, one workgroup per FALLBACK_GROUP
// listed pixels (at most MAX_GROUPS; the invocations stride over the rest).
@compute @workgroup_size(64, 1, 1)
fn blur_tail_fallback(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let count = atomicLoad(&fallback_list.count);
    for (var k = gid.x; k < count; k = k + groups.x * FALLBACK_GROUP) {
        let i = fallback_list.pixels[k];
        let c = vec2<i32>(i32(i % params.size.x), i32(i / params.size.x));
        store(c, whole_tail(c));
    }
}
