// The G-buffer of a glTF view (gbuffer_vertex with gbuffer_fragment, then
// emission_fragment over the same depth for emissive materials: five targets exceed the
// 32-byte colour budget) and the depth of a shadow map (gbuffer_vertex, shadow_fragment):
// the raster passes of the engine path.
// The CPU twin is epbr_core::raster::rasterize_where (coverage is the hardware's: pixel
// centres, top-left rule) and lighting::shadow::ShadowMap::render.
// #import shared/common.wgsl

// One view: the camera of the frame, or a light's view of a shadow map.
struct RasterView {
    world_to_clip: mat4x4<f32>,
    world_to_view: mat4x4<f32>,
}

// One texture reference of a material: (offset.xy, scale.xy), then (rotation, texcoord
// set, present, _) as KHR_texture_transform states them.
struct TextureSlot {
    offset_scale: vec4<f32>,
    rotation_set: vec4<f32>,
}

// A glTF material's factors. Slots: base colour, metallic-roughness, normal, emissive,
// transmission.
struct RasterMaterial {
    base_color: vec4<f32>,
    // (emissive rgb × strength, normal scale)
    emissive_normal_scale: vec4<f32>,
    // (metallic, roughness, transmission, alpha cutoff: < 0 when not MASK)
    factors: vec4<f32>,
    // (1 for BLEND, _, _, _)
    modes: vec4<f32>,
    slots: array<TextureSlot, 5>,
}

@group(0) @binding(1) var<uniform> raster_view: RasterView;
@group(1) @binding(0) var<uniform> material: RasterMaterial;
@group(1) @binding(1) var base_color_tex: texture_2d<f32>;
@group(1) @binding(2) var base_color_sampler: sampler;
@group(1) @binding(3) var metallic_roughness_tex: texture_2d<f32>;
@group(1) @binding(4) var metallic_roughness_sampler: sampler;
@group(1) @binding(5) var normal_tex: texture_2d<f32>;
@group(1) @binding(6) var normal_sampler: sampler;
@group(1) @binding(7) var emissive_tex: texture_2d<f32>;
@group(1) @binding(8) var emissive_sampler: sampler;
@group(1) @binding(9) var transmission_tex: texture_2d<f32>;
@group(1) @binding(10) var transmission_sampler: sampler;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) tangent: vec4<f32>,
    @location(3) uv0: vec2<f32>,
    @location(4) uv1: vec2<f32>,
}

struct Varyings {
    // Invariant: the emission pass must reproduce the G-buffer pass's depth exactly.
    @builtin(position) @invariant clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) tangent: vec4<f32>,
    @location(3) uv0: vec2<f32>,
    @location(4) uv1: vec2<f32>,
}

struct GBuffer {
    @location(0) albedo: vec4<f32>,
    @location(1) normal: vec4<f32>,
    @location(2) distance: f32,
    @location(3) material: vec4<f32>,
}


@vertex
fn gbuffer_vertex(v: VertexIn) -> Varyings {
    var out: Varyings;
    out.clip = raster_view.world_to_clip * vec4<f32>(v.position, 1.0);
    out.world = v.position;
    out.normal = v.normal;
    out.tangent = v.tangent;
    out.uv0 = v.uv0;
    out.uv1 = v.uv1;
    return out;
}

fn srgb_to_linear(c: f32) -> f32 {
    if (c <= 0.04045) {
        return c / 12.92;
    }
    return pow((c + 0.055) / 1.055, 2.4);
}

fn srgb3(c: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(srgb_to_linear(c.x), srgb_to_linear(c.y), srgb_to_linear(c.z));
}

// The coordinates slot `k` reads: its texture-coordinate set, transformed
// (uv' = T·R·S·uv, R = [cos sin; −sin cos]).
fn slot_uv(k: u32, f: Varyings) -> vec2<f32> {
    let s = material.slots[k];
    var uv = f.uv0;
    if (s.rotation_set.y > 0.5) {
        uv = f.uv1;
    }
    let scaled = uv * s.offset_scale.zw;
    let c = cos(s.rotation_set.x);
    let n = sin(s.rotation_set.x);
    return vec2<f32>(c * scaled.x + n * scaled.y, -n * scaled.x + c * scaled.y) + s.offset_scale.xy;
}

fn has_slot(k: u32) -> bool {
    return material.slots[k].rotation_set.z > 0.5;
}

// λ = log₂ ρ, ρ the longer side of the pixel's footprint in level-0 texels (fine
// derivatives), as epbr_core::raster::sample computes it: explicit, so that every adapter
// picks the CPU's level (drivers approximate ρ their own ways).
fn footprint_lod(size: vec2<u32>, dx: vec2<f32>, dy: vec2<f32>) -> f32 {
    let s = vec2<f32>(size);
    return max(log2(max(length(dx * s), length(dy * s))), -16.0);
}

// Slot k at the fragment's coordinates: trilinear over the mip chain where the sampler is
// mipmapped (its lod clamp keeps the others at level 0). Called in uniform control flow
// (the conditions read the material uniform), as derivatives need.
fn slot_sample(k: u32, f: Varyings) -> vec4<f32> {
    let uv = slot_uv(k, f);
    let dx = dpdxFine(uv);
    let dy = dpdyFine(uv);
    switch k {
        case 0u: {
            let lod = footprint_lod(textureDimensions(base_color_tex, 0), dx, dy);
            return textureSampleLevel(base_color_tex, base_color_sampler, uv, lod);
        }
        case 1u: {
            let lod = footprint_lod(textureDimensions(metallic_roughness_tex, 0), dx, dy);
            return textureSampleLevel(metallic_roughness_tex, metallic_roughness_sampler, uv, lod);
        }
        case 2u: {
            let lod = footprint_lod(textureDimensions(normal_tex, 0), dx, dy);
            return textureSampleLevel(normal_tex, normal_sampler, uv, lod);
        }
        case 3u: {
            let lod = footprint_lod(textureDimensions(emissive_tex, 0), dx, dy);
            return textureSampleLevel(emissive_tex, emissive_sampler, uv, lod);
        }
        default: {
            let lod = footprint_lod(textureDimensions(transmission_tex, 0), dx, dy);
            return textureSampleLevel(transmission_tex, transmission_sampler, uv, lod);
        }
    }
}

// The base colour's alpha at level 0, for the MASK test (as the CPU's z-buffer pass and
// shadow maps read it).
fn base_alpha(f: Varyings) -> f32 {
    var a = 1.0;
    if (has_slot(0u)) {
        a = textureSampleLevel(base_color_tex, base_color_sampler, slot_uv(0u, f), 0.0).a;
    }
    return material.base_color.a * a;
}

fn masked(f: Varyings) -> bool {
    let cutoff = material.factors.w;
    return cutoff >= 0.0 && base_alpha(f) < cutoff;
}

@fragment
fn gbuffer_fragment(f: Varyings, @builtin(front_facing) front: bool) -> GBuffer {
    var base = material.base_color;
    if (has_slot(0u)) {
        let texel = slot_sample(0u, f);
        base = base * vec4<f32>(srgb3(texel.rgb), texel.a);
    }
    var mr = vec4<f32>(1.0);
    if (has_slot(1u)) {
        mr = slot_sample(1u, f);
    }
    var normal_texel = vec4<f32>(0.5, 0.5, 1.0, 1.0);
    if (has_slot(2u)) {
        normal_texel = slot_sample(2u, f);
    }
    var transmission = material.factors.z;
    if (has_slot(4u)) {
        transmission = transmission * slot_sample(4u, f).r;
    }
    if (masked(f)) {
        discard;
    }
    var n = normalize(f.normal);
    if (has_slot(2u) && dot(f.tangent.xyz, f.tangent.xyz) > 0.0) {
        let scale = material.emissive_normal_scale.w;
        let t = normalize(f.tangent.xyz - n * dot(n, f.tangent.xyz));
        let b = cross(n, t) * select(1.0, -1.0, f.tangent.w < 0.0);
        let texel = normal_texel;
        let tn = vec3<f32>((texel.x * 2.0 - 1.0) * scale, (texel.y * 2.0 - 1.0) * scale, texel.z * 2.0 - 1.0);
        let mapped = t * tn.x + b * tn.y + n * tn.z;
        if (dot(mapped, mapped) > 0.0) {
            n = normalize(mapped);
        }
    }
    if (!front) {
        n = -n;
    }
    var coverage = 1.0;
    if (material.modes.x > 0.5) {
        coverage = clamp(base.a, 0.0, 1.0);
    }
    let p = (raster_view.world_to_view * vec4<f32>(f.world, 1.0)).xyz;
    let to_view = mat3x3<f32>(raster_view.world_to_view[0].xyz, raster_view.world_to_view[1].xyz, raster_view.world_to_view[2].xyz);
    var out: GBuffer;
    out.albedo = vec4<f32>(clamp(base.rgb, vec3<f32>(0.0), vec3<f32>(1.0)), 1.0);
    out.normal = vec4<f32>(normalize(to_view * n), 0.0);
    out.distance = length(p);
    out.material = vec4<f32>(
        clamp(material.factors.y * mr.y, 0.0, 1.0),
        clamp(material.factors.x * mr.z, 0.0, 1.0),
        clamp(transmission, 0.0, 1.0),
        coverage,
    );
    return out;
}

// The emitted radiance of the surface the G-buffer pass kept (depth test: equal).
@fragment
fn emission_fragment(f: Varyings) -> @location(0) vec4<f32> {
    var emitted = material.emissive_normal_scale.xyz;
    if (has_slot(3u)) {
        emitted = emitted * srgb3(slot_sample(3u, f).rgb);
    }
    if (masked(f)) {
        discard;
    }
    return vec4<f32>(min(emitted, vec3<f32>(F16_MAX)), 0.0);
}

// A shadow map's texel: the light-space depth (−z) of the nearest caster; MASK materials
// cut at their cutoff.
@fragment
fn shadow_fragment(f: Varyings) -> @location(0) f32 {
    if (masked(f)) {
        discard;
    }
    return -(raster_view.world_to_view * vec4<f32>(f.world, 1.0)).z;
}
