//! The CPU rasterizer: a glTF scene seen from one of its cameras as the channels epbr
//! composites — albedo, camera-space normal, distance, roughness, metallic, transparency,
//! emission and coverage — the reference a GPU G-buffer pass is to be tested against.
//! Lighting is not computed here: the irradiance is zero until a lighting pass fills it.
//!
//! One sample per pixel at its centre, a z-buffer on view depth, triangles clipped at the
//! camera's near plane, perspective-correct attributes, back faces culled unless the
//! material is double-sided (whose back faces get the flipped normal), alphaMode MASK
//! discarded below its cutoff, BLEND as the pixel's coverage (the nearest surface only).
//! Textures are sampled with their wrap modes and `KHR_texture_transform`, bilinear (or
//! nearest where the sampler says so) when magnified, trilinear over the image's mip chain
//! when a mipmapped sampler minifies them (the footprint from the neighbouring pixels'
//! coordinates on the same triangle); normal maps through the tangent frame.

use crate::camera::{Camera, DepthKind, IrradianceKind, NormalSpace};
use crate::io::gltf::{AlphaMode, CameraNode, GltfScene, Material, Primitive, TextureRef, Wrap};
use crate::scene::Channels;
use glam::{Mat3, Vec2, Vec3, Vec4};

/// A rasterized view: the epbr camera and the channels (irradiance zero).
#[derive(Clone, Debug)]
pub struct Rasterized {
    /// The camera (camera-space normals, Euclidean distances).
    pub camera: Camera,
    /// The channels.
    pub channels: Channels,
}

/// A vertex after near-plane clipping: camera-space position and its barycentric weights
/// on the original triangle.
#[derive(Clone, Copy)]
pub(crate) struct Clipped {
    pub(crate) p: Vec3,
    pub(crate) b: Vec3,
}

/// The polygon of `tri` in front of the plane z = −near (Sutherland–Hodgman).
pub(crate) fn clip_near(tri: [Vec3; 3], near: f32) -> Vec<Clipped> {
    let input = [(tri[0], Vec3::X), (tri[1], Vec3::Y), (tri[2], Vec3::Z)].map(|(p, b)| Clipped { p, b });
    let inside = |v: &Clipped| v.p.z <= -near;
    let mut out = Vec::with_capacity(4);
    for k in 0..3 {
        let (a, c) = (input[k], input[(k + 1) % 3]);
        if inside(&a) {
            out.push(a);
        }
        if inside(&a) != inside(&c) {
            let t = (-near - a.p.z) / (c.p.z - a.p.z);
            out.push(Clipped { p: a.p + (c.p - a.p) * t, b: a.b + (c.b - a.b) * t });
        }
    }
    out
}

/// sRGB to linear.
pub(crate) fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// A pixel's texture coordinates (both sets) at its centre and at the centres of its
/// right and lower neighbours, on the same triangle's plane: the screen-space footprint a
/// mipmapped lookup reads (the GPU's derivatives).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct TexCoords {
    pub(crate) at: [Option<Vec2>; 2],
    pub(crate) right: [Option<Vec2>; 2],
    pub(crate) below: [Option<Vec2>; 2],
}

impl TexCoords {
    /// A point lookup (no footprint: level 0).
    pub(crate) fn point(uv: [Option<Vec2>; 2]) -> Self {
        Self { at: uv, right: uv, below: uv }
    }
}

/// `KHR_texture_transform` of `r` applied to its coordinate set of `uv`
/// (uv' = T·R·S·uv, R = [cos sin; −sin cos] as the extension defines it).
fn transformed(r: &TextureRef, uv: &[Option<Vec2>; 2]) -> Option<Vec2> {
    let set = r.transform.and_then(|t| t.texcoord).unwrap_or(r.texcoord) as usize;
    let uv = (*uv.get(set)?)?;
    Some(match r.transform {
        Some(t) => {
            let s = uv * t.scale;
            let (sin, cos) = t.rotation.sin_cos();
            Vec2::new(cos * s.x + sin * s.y, -sin * s.x + cos * s.y) + t.offset
        }
        None => uv,
    })
}

/// One texture lookup of `r` at a pixel's coordinates (`None`: the coordinates it names
/// are missing): level 0 (bilinear, or nearest where the sampler says so) when the
/// texture is magnified or its sampler has no mipmaps; else trilinear between the levels
/// around λ = log₂ ρ, ρ the longer of the footprint's two sides in level-0 texels (the
/// GPU's rule for `textureSample`).
fn sample(scene: &GltfScene, r: &TextureRef, uv: &TexCoords) -> Option<Vec4> {
    let at = transformed(r, &uv.at)?;
    let tex = scene.textures.get(r.texture)?;
    let img = scene.images.get(tex.image)?;
    let size = Vec2::new(img.width as f32, img.height as f32);
    let lod = if tex.mipmaps && img.level_count() > 1 {
        let side = |p: &[Option<Vec2>; 2]| transformed(r, p).map_or(0.0, |q| ((q - at) * size).length());
        let rho = side(&uv.right).max(side(&uv.below));
        if rho.is_finite() {
            rho.max(1e-30).log2()
        } else {
            f32::INFINITY
        }
    } else {
        0.0
    };
    if lod <= 0.0 {
        return Some(lookup(img, 0, tex, at, tex.mag_nearest));
    }
    let last = (img.level_count() - 1) as f32;
    let lod = lod.min(last);
    let k0 = lod.floor();
    let t = lod - k0;
    let a = lookup(img, k0 as usize, tex, at, false);
    if t == 0.0 {
        return Some(a);
    }
    Some(a.lerp(lookup(img, k0 as usize + 1, tex, at, false), t))
}

/// A bilinear (or nearest) read of level `k` at `uv`, with the texture's wrap modes.
fn lookup(img: &crate::io::gltf::Image, k: usize, tex: &crate::io::gltf::Texture, uv: Vec2, nearest: bool) -> Vec4 {
    let (w, h, texels) = img.level(k);
    let (w, h) = (w as i64, h as i64);
    let wrap = |i: i64, n: i64, mode: Wrap| match mode {
        Wrap::Repeat => i.rem_euclid(n),
        Wrap::ClampToEdge => i.clamp(0, n - 1),
        Wrap::MirroredRepeat => {
            let m = i.rem_euclid(2 * n);
            if m < n {
                m
            } else {
                2 * n - 1 - m
            }
        }
    };
    let texel = |i: i64, j: i64| {
        let c = texels[(wrap(j, h, tex.wrap_v) * w + wrap(i, w, tex.wrap_u)) as usize];
        Vec4::new(c[0] as f32, c[1] as f32, c[2] as f32, c[3] as f32) / 255.0
    };
    // Far coordinates wrap or clamp the same at ±2³⁰ texels; beyond, i64 would overflow.
    let far = (1u32 << 30) as f32;
    let (x, y) = ((uv.x * w as f32 - 0.5).clamp(-far, far), (uv.y * h as f32 - 0.5).clamp(-far, far));
    let (x, y) = (if x.is_nan() { 0.0 } else { x }, if y.is_nan() { 0.0 } else { y });
    if nearest {
        return texel((x + 0.5).floor() as i64, (y + 0.5).floor() as i64);
    }
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (i, j) = (x0 as i64, y0 as i64);
    let top = texel(i, j).lerp(texel(i + 1, j), fx);
    let bottom = texel(i, j + 1).lerp(texel(i + 1, j + 1), fx);
    top.lerp(bottom, fy)
}

/// The base colour's alpha at a point (for MASK and BLEND).
pub(crate) fn alpha(scene: &GltfScene, m: &Material, uv: [Option<Vec2>; 2]) -> f32 {
    let t = m.base_color_texture.as_ref().and_then(|r| sample(scene, r, &TexCoords::point(uv))).map_or(1.0, |c| c.w);
    m.base_color.w * t
}

pub(crate) fn interpolate2(v: &Option<Vec<Vec2>>, tri: [usize; 3], b: Vec3) -> Option<Vec2> {
    v.as_ref().map(|v| v[tri[0]] * b.x + v[tri[1]] * b.y + v[tri[2]] * b.z)
}

/// Call `f(i, j, l)` for every pixel (i, j) of a `width × height` grid whose centre lies
/// in triangle `p` (pixel coordinates, y down, either winding), with the centre's
/// barycentrics `l`; a degenerate or non-finite triangle covers none.
pub(crate) fn covered_pixels(p: [Vec2; 3], width: usize, height: usize, mut f: impl FnMut(usize, usize, Vec3)) {
    let area = (p[1] - p[0]).perp_dot(p[2] - p[0]);
    if area == 0.0 || !area.is_finite() {
        return;
    }
    let (lo, hi) = (p[0].min(p[1]).min(p[2]), p[0].max(p[1]).max(p[2]));
    let i0 = (lo.x - 0.5).ceil().max(0.0) as usize;
    let j0 = (lo.y - 0.5).ceil().max(0.0) as usize;
    let i1 = (hi.x - 0.5).floor().min(width as f32 - 1.0);
    let j1 = (hi.y - 0.5).floor().min(height as f32 - 1.0);
    if i1 < 0.0 || j1 < 0.0 {
        return;
    }
    for j in j0..=j1 as usize {
        for i in i0..=i1 as usize {
            let q = Vec2::new(i as f32 + 0.5, j as f32 + 0.5);
            let l = Vec3::new(
                (p[2] - p[1]).perp_dot(q - p[1]),
                (p[0] - p[2]).perp_dot(q - p[2]),
                (p[1] - p[0]).perp_dot(q - p[0]),
            ) / area;
            if l.min_element() >= 0.0 {
                f(i, j, l);
            }
        }
    }
}

/// Barycentrics, on the camera-space triangle `p`, of where the view ray through pixel
/// (x, y) meets the triangle's plane (outside the triangle too); `None` where the ray is
/// parallel to the plane or meets it behind the camera.
fn plane_barycentrics(camera: &Camera, p: [Vec3; 3], x: f32, y: f32) -> Option<Vec3> {
    let d = camera.ray_dir(x, y);
    let n = (p[1] - p[0]).cross(p[2] - p[0]);
    let t = p[0].dot(n) / d.dot(n);
    if !(t > 0.0 && t.is_finite()) {
        return None;
    }
    let q = d * t;
    let area = n.length_squared();
    let l0 = (p[1] - q).cross(p[2] - q).dot(n) / area;
    let l1 = (p[2] - q).cross(p[0] - q).dot(n) / area;
    let b = Vec3::new(l0, l1, 1.0 - l0 - l1);
    b.is_finite().then_some(b)
}

/// What the nearest surface of a pixel is: primitive, triangle, barycentrics, back face.
#[derive(Clone, Copy)]
struct Hit {
    prim: usize,
    tri: usize,
    b: Vec3,
    back: bool,
}

/// Rasterize `scene` from `view` at `width × height` (the aspect is the image's).
pub fn rasterize(scene: &GltfScene, view: &CameraNode, width: usize, height: usize) -> Rasterized {
    rasterize_where(scene, view, width, height, |_| true)
}

/// [`rasterize`] with only the primitives whose material `include` accepts (the view
/// behind transmissive surfaces leaves them out).
pub fn rasterize_where(
    scene: &GltfScene,
    view: &CameraNode,
    width: usize,
    height: usize,
    include: impl Fn(&Material) -> bool,
) -> Rasterized {
    let camera = Camera {
        width,
        height,
        fov_y: view.yfov,
        camera_to_world: view.camera_to_world,
        normal_space: NormalSpace::Camera,
        depth: DepthKind::Distance,
        irradiance: IrradianceKind::Lambert,
    };
    let to_camera = view.camera_to_world.inverse();
    let rotation: Mat3 = Mat3::from_mat4(to_camera);
    let default_material = Material::default();
    let material = |p: &Primitive| p.material.and_then(|m| scene.materials.get(m)).unwrap_or(&default_material);
    let n = width * height;
    let mut zbuf = vec![f32::INFINITY; n];
    let mut hits: Vec<Option<Hit>> = vec![None; n];
    for (pi, prim) in scene.primitives.iter().enumerate() {
        let m = material(prim);
        if !include(m) {
            continue;
        }
        let cam: Vec<Vec3> = prim.positions.iter().map(|p| to_camera.transform_point3(*p)).collect();
        for (ti, idx) in prim.indices.chunks_exact(3).enumerate() {
            let tri = [idx[0] as usize, idx[1] as usize, idx[2] as usize];
            let poly = clip_near([cam[tri[0]], cam[tri[1]], cam[tri[2]]], view.znear.max(1e-6));
            for k in 1..poly.len().saturating_sub(1) {
                let verts = [poly[0], poly[k], poly[k + 1]];
                let Some(screen) = verts.iter().map(|v| camera.project(v.p)).collect::<Option<Vec<_>>>() else {
                    continue;
                };
                let s = [screen[0], screen[1], screen[2]].map(|(x, y)| Vec2::new(x, y));
                // Signed area with y down: counter-clockwise (glTF's front faces) is negative.
                let area = (s[1] - s[0]).perp_dot(s[2] - s[0]);
                let back = area > 0.0;
                if back && !m.double_sided {
                    continue;
                }
                let inv_w = verts.map(|v| 1.0 / -v.p.z);
                covered_pixels(s, width, height, |i, j, l| {
                    // Perspective-correct: weights over 1/w, then the original triangle's
                    // barycentrics.
                    let lw = l * Vec3::from(inv_w);
                    let sum = lw.x + lw.y + lw.z;
                    let depth = 1.0 / sum;
                    let px = j * width + i;
                    if depth >= zbuf[px] {
                        return;
                    }
                    let b = (verts[0].b * lw.x + verts[1].b * lw.y + verts[2].b * lw.z) / sum;
                    if let AlphaMode::Mask(cutoff) = m.alpha {
                        let uv = [interpolate2(&prim.uv0, tri, b), interpolate2(&prim.uv1, tri, b)];
                        if alpha(scene, m, uv) < cutoff {
                            return;
                        }
                    }
                    zbuf[px] = depth;
                    hits[px] = Some(Hit { prim: pi, tri: ti, b, back });
                });
            }
        }
    }
    let mut c = Channels::uniform(width, height, Vec3::ZERO, 0.0, 0.0);
    c.normal = vec![Vec3::ZERO; n];
    c.irradiance = vec![Vec3::ZERO; n];
    let mut emission = vec![Vec3::ZERO; n];
    let mut coverage = vec![1.0f32; n];
    for (px, hit) in hits.iter().enumerate() {
        let Some(h) = hit else { continue };
        let prim = &scene.primitives[h.prim];
        let m = material(prim);
        let idx = &prim.indices[h.tri * 3..h.tri * 3 + 3];
        let tri = [idx[0] as usize, idx[1] as usize, idx[2] as usize];
        let b = h.b;
        let at = [interpolate2(&prim.uv0, tri, b), interpolate2(&prim.uv1, tri, b)];
        let corners = tri.map(|k| to_camera.transform_point3(prim.positions[k]));
        let (i, j) = ((px % width) as f32, (px / width) as f32);
        let neighbour = |x: f32, y: f32| {
            plane_barycentrics(&camera, corners, x, y)
                .map_or(at, |b| [interpolate2(&prim.uv0, tri, b), interpolate2(&prim.uv1, tri, b)])
        };
        let uv = TexCoords { at, right: neighbour(i + 1.0, j), below: neighbour(i, j + 1.0) };
        let uv = &uv;
        let world = prim.positions[tri[0]] * b.x + prim.positions[tri[1]] * b.y + prim.positions[tri[2]] * b.z;
        let mut normal =
            (prim.normals[tri[0]] * b.x + prim.normals[tri[1]] * b.y + prim.normals[tri[2]] * b.z).normalize_or_zero();
        if let (Some((map, scale)), Some(t)) = (&m.normal_texture, &prim.tangents) {
            if let Some(texel) = sample(scene, map, uv) {
                let t4 = t[tri[0]] * b.x + t[tri[1]] * b.y + t[tri[2]] * b.z;
                let tangent = (t4.truncate() - normal * normal.dot(t4.truncate())).normalize_or_zero();
                let bitangent = normal.cross(tangent) * if t[tri[0]].w < 0.0 { -1.0 } else { 1.0 };
                let tn = Vec3::new((texel.x * 2.0 - 1.0) * scale, (texel.y * 2.0 - 1.0) * scale, texel.z * 2.0 - 1.0);
                normal = (tangent * tn.x + bitangent * tn.y + normal * tn.z).normalize_or(normal);
            }
        }
        if h.back {
            normal = -normal;
        }
        let base = m.base_color
            * m.base_color_texture
                .as_ref()
                .and_then(|r| sample(scene, r, uv))
                .map_or(Vec4::ONE, |t| Vec4::new(srgb_to_linear(t.x), srgb_to_linear(t.y), srgb_to_linear(t.z), t.w));
        let mr = m.metallic_roughness_texture.as_ref().and_then(|r| sample(scene, r, uv)).unwrap_or(Vec4::ONE);
        let emitted = m.emissive
            * m.emissive_texture
                .as_ref()
                .and_then(|r| sample(scene, r, uv))
                .map_or(Vec3::ONE, |t| Vec3::new(srgb_to_linear(t.x), srgb_to_linear(t.y), srgb_to_linear(t.z)));
        let transmission =
            m.transmission * m.transmission_texture.as_ref().and_then(|r| sample(scene, r, uv)).map_or(1.0, |t| t.x);
        let p = to_camera.transform_point3(world);
        c.albedo[px] = base.truncate().clamp(Vec3::ZERO, Vec3::ONE);
        c.normal[px] = (rotation * normal).normalize_or_zero();
        c.depth[px] = p.length();
        c.roughness[px] = (m.roughness * mr.y).clamp(0.0, 1.0);
        c.metallic[px] = (m.metallic * mr.z).clamp(0.0, 1.0);
        c.transparency[px] = transmission.clamp(0.0, 1.0);
        emission[px] = emitted;
        if m.alpha == AlphaMode::Blend {
            coverage[px] = base.w.clamp(0.0, 1.0);
        }
    }
    if emission.iter().any(|e| *e != Vec3::ZERO) {
        c.emission = Some(emission);
    }
    if coverage.iter().any(|v| *v < 1.0) {
        c.coverage = Some(coverage);
    }
    c.mirror = None;
    c.mirror_distance = None;
    Rasterized { camera, channels: c }
}
