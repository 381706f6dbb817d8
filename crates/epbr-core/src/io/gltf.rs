//! glTF 2.0 scenes (`.gltf` with external or embedded buffers and images, `.glb`): the
//! node hierarchy flattened into world-space triangles, the metallic-roughness materials
//! with the extensions the compositor models, the cameras and the punctual lights, and a
//! list of what the file holds that is ignored or approximated.
//!
//! Read: POSITION, NORMAL (flat normals where missing), TANGENT, TEXCOORD_0/1, indexed and
//! non-indexed triangle lists, strips and fans; pbrMetallicRoughness factors and textures
//! (base colour sRGB; metallicRoughness G = roughness, B = metallic), normalTexture with its
//! scale, emissive with `KHR_materials_emissive_strength`, `KHR_materials_transmission`,
//! `KHR_materials_ior`, `KHR_texture_transform`, samplers, alphaMode, doubleSided, and
//! `KHR_lights_punctual`. A file that requires any other extension is refused naming it.

use crate::error::{Error, Result};
use glam::{Mat4, Vec2, Vec3, Vec4};
use std::path::{Path, PathBuf};

/// The extensions a file may require.
pub const SUPPORTED_EXTENSIONS: &[&str] = &[
    "KHR_lights_punctual",
    "KHR_materials_emissive_strength",
    "KHR_materials_transmission",
    "KHR_materials_ior",
    "KHR_texture_transform",
];

/// A loaded glTF scene (the default scene, else the first).
#[derive(Clone, Debug)]
pub struct GltfScene {
    /// The file.
    pub path: PathBuf,
    /// Triangles in world space, one entry per mesh primitive instance.
    pub primitives: Vec<Primitive>,
    /// Materials, by glTF index (primitives without one use [`Material::default`]).
    pub materials: Vec<Material>,
    /// Decoded images, by glTF image index.
    pub images: Vec<Image>,
    /// Textures (an image and a sampler), by glTF texture index.
    pub textures: Vec<Texture>,
    /// Perspective cameras, in node order.
    pub cameras: Vec<CameraNode>,
    /// Punctual lights, in node order.
    pub lights: Vec<Light>,
    /// `extensionsUsed`.
    pub extensions_used: Vec<String>,
    /// What the file holds that is ignored or approximated, one sentence each.
    pub notes: Vec<String>,
}

/// One primitive instance: world-space vertices and triangle indices.
#[derive(Clone, Debug, Default)]
pub struct Primitive {
    /// The mesh's name (or `mesh <index>`).
    pub mesh: String,
    /// The material index.
    pub material: Option<usize>,
    /// World-space positions.
    pub positions: Vec<Vec3>,
    /// World-space unit normals (flat per triangle, vertices unshared, where the file has
    /// none).
    pub normals: Vec<Vec3>,
    /// World-space tangents with the bitangent sign in w, where the file has them.
    pub tangents: Option<Vec<Vec4>>,
    /// TEXCOORD_0.
    pub uv0: Option<Vec<Vec2>>,
    /// TEXCOORD_1.
    pub uv1: Option<Vec<Vec2>>,
    /// Triangles, three vertex indices each.
    pub indices: Vec<u32>,
    /// Normals were made flat because the file had none.
    pub flat_normals: bool,
}

/// How a material's alpha is used.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AlphaMode {
    /// Alpha ignored.
    Opaque,
    /// Alpha below the cutoff discards the fragment.
    Mask(f32),
    /// Alpha is the surface's coverage of the pixel.
    Blend,
}

/// A texture reference of a material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TextureRef {
    /// The texture index.
    pub texture: usize,
    /// Which TEXCOORD set.
    pub texcoord: u32,
    /// `KHR_texture_transform`: uv' = T·R·S·uv.
    pub transform: Option<TextureTransform>,
}

/// `KHR_texture_transform`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TextureTransform {
    /// Offset.
    pub offset: Vec2,
    /// Rotation, radians (counter-clockwise in uv).
    pub rotation: f32,
    /// Scale.
    pub scale: Vec2,
    /// A TEXCOORD set that overrides the reference's.
    pub texcoord: Option<u32>,
}

/// A metallic-roughness material with the extensions the compositor models.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// Name (or `material <index>`).
    pub name: String,
    /// Linear base colour and alpha factor.
    pub base_color: Vec4,
    /// sRGB base colour texture (rgb) and alpha (a).
    pub base_color_texture: Option<TextureRef>,
    /// Metallic factor.
    pub metallic: f32,
    /// Perceptual roughness factor.
    pub roughness: f32,
    /// Linear texture: G = roughness, B = metallic.
    pub metallic_roughness_texture: Option<TextureRef>,
    /// Tangent-space normal map and its scale.
    pub normal_texture: Option<(TextureRef, f32)>,
    /// Emitted radiance factor, times `KHR_materials_emissive_strength`.
    pub emissive: Vec3,
    /// sRGB emissive texture.
    pub emissive_texture: Option<TextureRef>,
    /// `KHR_materials_transmission` factor.
    pub transmission: f32,
    /// Its texture (R).
    pub transmission_texture: Option<TextureRef>,
    /// `KHR_materials_ior` (1.5 without it): F0 = ((ior − 1)/(ior + 1))².
    pub ior: f32,
    /// Alpha mode.
    pub alpha: AlphaMode,
    /// Back faces are shaded (else culled).
    pub double_sided: bool,
}

impl Default for Material {
    /// glTF's default material: white, metallic 1, roughness 1 (the spec's defaults).
    fn default() -> Self {
        Self {
            name: "default".into(),
            base_color: Vec4::ONE,
            base_color_texture: None,
            metallic: 1.0,
            roughness: 1.0,
            metallic_roughness_texture: None,
            normal_texture: None,
            emissive: Vec3::ZERO,
            emissive_texture: None,
            transmission: 0.0,
            transmission_texture: None,
            ior: 1.5,
            alpha: AlphaMode::Opaque,
            double_sided: false,
        }
    }
}

impl Material {
    /// Dielectric F0 from the index of refraction.
    pub fn f0(&self) -> f32 {
        let r = (self.ior - 1.0) / (self.ior + 1.0);
        r * r
    }
}

/// A decoded image: 8-bit RGBA texels, row-major from the top row.
#[derive(Clone, Debug, Default)]
pub struct Image {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Texels.
    pub rgba8: Vec<[u8; 4]>,
    /// Levels 1, 2, … of its mip chain (each half the last, rounded down, at least 1),
    /// built at load for images a mipmapped sampler reads: 2×2 box filtered, in linear
    /// light for images read as colour (base colour, emissive: sRGB), on the stored values
    /// otherwise. Empty for the others.
    pub mips: Vec<MipLevel>,
}

/// One level of an image's mip chain.
#[derive(Clone, Debug)]
pub struct MipLevel {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Texels.
    pub rgba8: Vec<[u8; 4]>,
}

impl Image {
    /// Levels: 1 + the mip levels.
    pub fn level_count(&self) -> usize {
        1 + self.mips.len()
    }

    /// Level `k` (0 = the image): (width, height, texels).
    pub fn level(&self, k: usize) -> (u32, u32, &[[u8; 4]]) {
        match k.checked_sub(1).and_then(|m| self.mips.get(m)) {
            Some(l) => (l.width, l.height, &l.rgba8),
            None => (self.width, self.height, &self.rgba8),
        }
    }

    /// Build the mip chain (`srgb`: average in linear light, re-encode).
    fn build_mips(&mut self, srgb: bool) {
        let decode = |c: u8, k: usize| {
            let v = c as f32 / 255.0;
            if srgb && k < 3 {
                crate::raster::srgb_to_linear(v)
            } else {
                v
            }
        };
        let encode = |v: f32, k: usize| {
            let v = if srgb && k < 3 { crate::io::linear_to_srgb(v) } else { v };
            (v.clamp(0.0, 1.0) * 255.0).round() as u8
        };
        self.mips.clear();
        let (mut w, mut h) = (self.width, self.height);
        while w > 1 || h > 1 {
            let (src_w, src_h, src) = self.level(self.mips.len());
            let (nw, nh) = ((w / 2).max(1), (h / 2).max(1));
            let mut texels = Vec::with_capacity((nw * nh) as usize);
            for j in 0..nh {
                for i in 0..nw {
                    let mut sum = [0.0f32; 4];
                    for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let (x, y) = ((2 * i + di).min(src_w - 1), (2 * j + dj).min(src_h - 1));
                        let t = src[(y * src_w + x) as usize];
                        for k in 0..4 {
                            sum[k] += decode(t[k], k) * 0.25;
                        }
                    }
                    texels.push(std::array::from_fn(|k| encode(sum[k], k)));
                }
            }
            self.mips.push(MipLevel { width: nw, height: nh, rgba8: texels });
            (w, h) = (nw, nh);
        }
    }
}

/// Texture wrapping along one axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wrap {
    /// Repeat.
    Repeat,
    /// Mirrored repeat.
    MirroredRepeat,
    /// Clamp to edge.
    ClampToEdge,
}

/// A texture: an image and how it is sampled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Texture {
    /// The image index.
    pub image: usize,
    /// Wrap along u.
    pub wrap_u: Wrap,
    /// Wrap along v.
    pub wrap_v: Wrap,
    /// Magnification is nearest (else linear).
    pub mag_nearest: bool,
    /// Minification uses mipmaps.
    pub mipmaps: bool,
}

/// A perspective camera placed in the scene.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraNode {
    /// The camera's (else its node's) name.
    pub name: String,
    /// Vertical field of view, radians.
    pub yfov: f32,
    /// Width / height, where the file states it.
    pub aspect: Option<f32>,
    /// Near plane.
    pub znear: f32,
    /// Far plane (`None`: infinite).
    pub zfar: Option<f32>,
    /// Camera to world (the camera looks down −Z with +Y up, as in glTF).
    pub camera_to_world: Mat4,
}

/// What kind of punctual light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LightKind {
    /// Parallel light along the node's −Z (lux).
    Directional,
    /// From a point (candela).
    Point,
    /// A cone along −Z between the inner and outer angles (radians, candela).
    Spot {
        /// Full intensity inside this angle.
        inner: f32,
        /// No light beyond this angle.
        outer: f32,
    },
}

/// A `KHR_lights_punctual` light placed in the scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Light {
    /// Name (or `light <index>`).
    pub name: String,
    /// Kind.
    pub kind: LightKind,
    /// Linear colour.
    pub color: Vec3,
    /// Intensity (lux for directional lights, candela otherwise).
    pub intensity: f32,
    /// Range beyond which the light is zero (`None`: infinite).
    pub range: Option<f32>,
    /// World position.
    pub position: Vec3,
    /// World direction the light points along (the node's −Z).
    pub direction: Vec3,
}

fn gltf_error(path: &Path, message: impl std::fmt::Display) -> Error {
    Error::Gltf { path: path.to_path_buf(), message: message.to_string() }
}

impl GltfScene {
    /// Load `path` with its buffers and images. A file requiring an extension outside
    /// [`SUPPORTED_EXTENSIONS`] (Draco or meshopt compression, …) is refused naming it;
    /// a missing buffer or image, an accessor out of range or an undecodable image is a
    /// typed error naming the file.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        let raw = gltf::Gltf::from_slice_without_validation(&bytes).map_err(|e| gltf_error(path, e))?;
        let unsupported: Vec<&str> = raw.extensions_required().filter(|e| !SUPPORTED_EXTENSIONS.contains(e)).collect();
        if !unsupported.is_empty() {
            return Err(gltf_error(
                path,
                format!(
                    "requires {} which epbr does not read (it reads {})",
                    unsupported.join(", "),
                    SUPPORTED_EXTENSIONS.join(", ")
                ),
            ));
        }
        references_in_range(path, raw.as_json())?;
        missing_files(path, &raw)?;
        // The gltf crate panics on some malformed files its validation lets through: a
        // panic is this file's error, not the process's.
        let imported = std::panic::catch_unwind(|| gltf::import(path)).map_err(|p| {
            let what = p.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| p.downcast_ref::<String>().cloned());
            gltf_error(
                path,
                format!("malformed glTF (the reader failed: {})", what.unwrap_or_else(|| "no message".into())),
            )
        })?;
        let (document, buffers, images) = imported.map_err(|e| gltf_error(path, e))?;
        let mut scene = GltfScene {
            path: path.to_path_buf(),
            primitives: Vec::new(),
            materials: document.materials().map(|m| material(&m)).collect(),
            images: images.iter().enumerate().map(|(k, i)| image(path, k, i)).collect::<Result<_>>()?,
            textures: document.textures().map(|t| texture(&t)).collect(),
            cameras: Vec::new(),
            lights: Vec::new(),
            extensions_used: document.extensions_used().map(str::to_string).collect(),
            notes: Vec::new(),
        };
        for m in &scene.materials {
            let refs = [
                m.base_color_texture.as_ref(),
                m.metallic_roughness_texture.as_ref(),
                m.normal_texture.as_ref().map(|(t, _)| t),
                m.emissive_texture.as_ref(),
                m.transmission_texture.as_ref(),
            ];
            let transforms = refs.iter().flatten().filter_map(|r| r.transform);
            let cutoff = match m.alpha {
                AlphaMode::Mask(c) => c,
                _ => 0.0,
            };
            let scale = m.normal_texture.map_or(1.0, |(_, s)| s);
            let finite = m.base_color.is_finite()
                && m.emissive.is_finite()
                && [m.metallic, m.roughness, m.transmission, m.ior, cutoff, scale].iter().all(|v| v.is_finite())
                && transforms.clone().all(|t| t.offset.is_finite() && t.scale.is_finite() && t.rotation.is_finite());
            if !finite {
                return Err(gltf_error(
                    path,
                    format!("material '{}': its factors and texture transforms must be finite", m.name),
                ));
            }
        }
        for ext in &scene.extensions_used {
            if !SUPPORTED_EXTENSIONS.contains(&ext.as_str()) {
                scene.notes.push(format!("extension {ext} is used but not read: ignored"));
            }
        }
        for m in scene.materials.iter().filter(|m| (m.ior - 1.5).abs() > 1e-3 && m.metallic < 1.0) {
            scene.notes.push(format!(
                "material '{}': ior {} (F0 {:.3}) is composited with the dielectric F0 {} of ior 1.5",
                m.name,
                m.ior,
                m.f0(),
                crate::bsdf::DIELECTRIC_F0
            ));
        }
        scene.build_mip_chains();
        let Some(root) = document.default_scene().or_else(|| document.scenes().next()) else {
            scene.notes.push("the file has no scene: nothing to draw".into());
            return Ok(scene);
        };
        if document.scenes().count() > 1 {
            scene.notes.push(format!(
                "{} scenes: only scene {} ({}) is read",
                document.scenes().count(),
                root.index(),
                root.name().unwrap_or("unnamed")
            ));
        }
        for node in root.nodes() {
            scene.visit(&node, Mat4::IDENTITY, &buffers, path)?;
        }
        Ok(scene)
    }

    fn visit(&mut self, node: &gltf::Node, parent: Mat4, buffers: &[gltf::buffer::Data], path: &Path) -> Result<()> {
        let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        if let Some(mesh) = node.mesh() {
            if node.skin().is_some() {
                self.notes.push(format!(
                    "node {}: skinned mesh drawn in its bind pose",
                    name(node.name(), "node", node.index())
                ));
            }
            for p in mesh.primitives() {
                if p.morph_targets().next().is_some() {
                    self.notes.push(format!(
                        "mesh {}: morph targets ignored (base shape drawn)",
                        name(mesh.name(), "mesh", mesh.index())
                    ));
                }
                if let Some(mut prim) = primitive(&mesh, &p, world, buffers, path, &mut self.notes)? {
                    let normal_map = prim.material.and_then(|m| self.materials.get(m)).and_then(|m| m.normal_texture);
                    if let (Some((map, _)), None) = (normal_map, &prim.tangents) {
                        let set = map.transform.and_then(|t| t.texcoord).unwrap_or(map.texcoord);
                        if !mikktspace_tangents(&mut prim, set) {
                            self.notes.push(format!(
                                "mesh {}: a normal map without TANGENT or the texture coordinates to make them: the map is not applied",
                                prim.mesh
                            ));
                        }
                    }
                    self.primitives.push(prim);
                }
            }
        }
        if let Some(camera) = node.camera() {
            match camera.projection() {
                gltf::camera::Projection::Perspective(p) => {
                    let label =
                        camera.name().map_or_else(|| format!("camera {}", camera.index()), |n| format!("camera '{n}'"));
                    if !(p.yfov() > 0.0 && p.yfov() < std::f32::consts::PI) {
                        return Err(gltf_error(path, format!("{label}: yfov {} is not in (0, π)", p.yfov())));
                    }
                    if !(p.znear() > 0.0 && p.znear().is_finite()) {
                        return Err(gltf_error(path, format!("{label}: znear {} is not positive", p.znear())));
                    }
                    if !world.is_finite() {
                        return Err(gltf_error(path, format!("{label}: its node's transform is not finite")));
                    }
                    self.cameras.push(CameraNode {
                        name: camera
                            .name()
                            .or(node.name())
                            .map_or_else(|| format!("camera {}", camera.index()), str::to_string),
                        yfov: p.yfov(),
                        aspect: p.aspect_ratio(),
                        znear: p.znear(),
                        zfar: p.zfar(),
                        camera_to_world: world,
                    })
                }
                gltf::camera::Projection::Orthographic(_) => self.notes.push(format!(
                    "camera {}: orthographic cameras are not supported (ignored)",
                    name(camera.name(), "camera", camera.index())
                )),
            }
        }
        if let Some(light) = node.light() {
            use gltf::khr_lights_punctual::Kind;
            let kind = match light.kind() {
                Kind::Directional => LightKind::Directional,
                Kind::Point => LightKind::Point,
                Kind::Spot { inner_cone_angle, outer_cone_angle } => {
                    LightKind::Spot { inner: inner_cone_angle, outer: outer_cone_angle }
                }
            };
            let label = name(light.name(), "light", light.index());
            let angles = match kind {
                LightKind::Spot { inner, outer } => vec![inner, outer],
                _ => Vec::new(),
            };
            let values = [light.color().as_slice(), &[light.intensity()], &angles, light.range().as_slice()].concat();
            if values.iter().any(|v| !v.is_finite()) || !world.is_finite() {
                return Err(gltf_error(
                    path,
                    format!("light {label}: colour, intensity, range, cone angles and transform must be finite"),
                ));
            }
            self.lights.push(Light {
                name: label,
                kind,
                color: Vec3::from(light.color()),
                intensity: light.intensity(),
                range: light.range(),
                position: world.transform_point3(Vec3::ZERO),
                direction: world.transform_vector3(Vec3::NEG_Z).normalize_or(Vec3::NEG_Z),
            });
        }
        for child in node.children() {
            self.visit(&child, world, buffers, path)?;
        }
        Ok(())
    }

    /// Build the mip chains ([`Image::mips`]) of the images mipmapped samplers read, in
    /// linear light where an image is read as colour (done by [`GltfScene::load`]; a scene
    /// built in code calls it once its images, textures and materials are in place).
    pub fn build_mip_chains(&mut self) {
        let colour: Vec<usize> = self
            .materials
            .iter()
            .flat_map(|m| [m.base_color_texture.as_ref(), m.emissive_texture.as_ref()])
            .flatten()
            .filter_map(|r| self.textures.get(r.texture).map(|t| t.image))
            .collect();
        let mipmapped: Vec<usize> = self.textures.iter().filter(|t| t.mipmaps).map(|t| t.image).collect();
        for (k, img) in self.images.iter_mut().enumerate() {
            if mipmapped.contains(&k) {
                img.build_mips(colour.contains(&k));
            } else {
                img.mips.clear();
            }
        }
    }

    /// Triangles over every primitive.
    pub fn triangles(&self) -> usize {
        self.primitives.iter().map(|p| p.indices.len() / 3).sum()
    }

    /// The world-space bounds of every vertex (`None` without geometry).
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let mut it = self.primitives.iter().flat_map(|p| p.positions.iter().copied());
        let first = it.next()?;
        Some(it.fold((first, first), |(lo, hi), p| (lo.min(p), hi.max(p))))
    }
}

/// The references the gltf crate's validation indexes without checking (accessors of mesh
/// primitives) and images without any source: refused before it reads them.
fn references_in_range(path: &Path, root: &gltf::json::Root) -> Result<()> {
    let accessors = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (k, p) in mesh.primitives.iter().enumerate() {
            let refs = p.attributes.values().map(|a| a.value()).chain(p.indices.as_ref().map(|i| i.value()));
            if let Some(bad) = refs.into_iter().find(|&a| a >= accessors) {
                return Err(gltf_error(
                    path,
                    format!("meshes[{m}].primitives[{k}]: accessor {bad} does not exist (the file has {accessors})"),
                ));
            }
        }
    }
    for (k, image) in root.images.iter().enumerate() {
        if image.uri.is_none() && image.buffer_view.is_none() {
            return Err(gltf_error(path, format!("images[{k}]: neither a uri nor a bufferView")));
        }
        if image.buffer_view.is_some() && image.mime_type.is_none() {
            return Err(gltf_error(path, format!("images[{k}]: a bufferView image without a mimeType")));
        }
    }
    Ok(())
}

/// A buffer or image file the glTF names that is not there, named (the importer's own
/// error does not say which).
fn missing_files(path: &Path, doc: &gltf::Gltf) -> Result<()> {
    let base = path.parent().unwrap_or(Path::new("."));
    let uris = doc
        .buffers()
        .filter_map(|b| match b.source() {
            gltf::buffer::Source::Uri(u) => Some(("buffer", b.index(), u)),
            gltf::buffer::Source::Bin => None,
        })
        .chain(doc.images().filter_map(|i| match i.source() {
            gltf::image::Source::Uri { uri, .. } => Some(("image", i.index(), uri)),
            gltf::image::Source::View { .. } => None,
        }));
    for (kind, index, uri) in uris {
        if uri.starts_with("data:") {
            continue;
        }
        let file = base.join(percent_decoded(uri));
        if !file.is_file() {
            return Err(gltf_error(
                path,
                format!("{kind} {index}: {uri} is not there ({} does not exist)", file.display()),
            ));
        }
    }
    Ok(())
}

/// A relative URI's `%XX` escapes decoded.
fn percent_decoded(uri: &str) -> String {
    let bytes = uri.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut k = 0;
    while k < bytes.len() {
        let hex = |c: u8| (c as char).to_digit(16);
        match (bytes[k], bytes.get(k + 1).copied().and_then(hex), bytes.get(k + 2).copied().and_then(hex)) {
            (b'%', Some(h), Some(l)) => {
                out.push((h * 16 + l) as u8);
                k += 3;
            }
            (c, _, _) => {
                out.push(c);
                k += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn name(n: Option<&str>, kind: &str, index: usize) -> String {
    n.map_or_else(|| format!("{kind} {index}"), str::to_string)
}

fn texture_ref(info: &gltf::texture::Info) -> TextureRef {
    TextureRef {
        texture: info.texture().index(),
        texcoord: info.tex_coord(),
        transform: info.texture_transform().map(|t| TextureTransform {
            offset: Vec2::from(t.offset()),
            rotation: t.rotation(),
            scale: Vec2::from(t.scale()),
            texcoord: t.tex_coord(),
        }),
    }
}

fn material(m: &gltf::Material) -> Material {
    let pbr = m.pbr_metallic_roughness();
    let normal = m.normal_texture().map(|n| {
        // The gltf crate parses KHR_texture_transform on texture infos only: a normal
        // texture's is read from its JSON (absent members take the extension's defaults).
        let transform = n.extension_value("KHR_texture_transform").map(|t| {
            let pair = |key: &str, default: f32| {
                let v = &t[key];
                Vec2::new(v[0].as_f64().map_or(default, |x| x as f32), v[1].as_f64().map_or(default, |x| x as f32))
            };
            TextureTransform {
                offset: pair("offset", 0.0),
                rotation: t["rotation"].as_f64().map_or(0.0, |r| r as f32),
                scale: pair("scale", 1.0),
                texcoord: t["texCoord"].as_u64().map(|c| c.min(u64::from(u32::MAX)) as u32),
            }
        });
        let info = TextureRef { texture: n.texture().index(), texcoord: n.tex_coord(), transform };
        (info, n.scale())
    });
    let strength = m.emissive_strength().unwrap_or(1.0);
    Material {
        name: m.index().map_or_else(|| "default".to_string(), |i| name(m.name(), "material", i)),
        base_color: Vec4::from(pbr.base_color_factor()),
        base_color_texture: pbr.base_color_texture().as_ref().map(texture_ref),
        metallic: pbr.metallic_factor(),
        roughness: pbr.roughness_factor(),
        metallic_roughness_texture: pbr.metallic_roughness_texture().as_ref().map(texture_ref),
        normal_texture: normal,
        emissive: Vec3::from(m.emissive_factor()) * strength,
        emissive_texture: m.emissive_texture().as_ref().map(texture_ref),
        transmission: m.transmission().map_or(0.0, |t| t.transmission_factor()),
        transmission_texture: m.transmission().and_then(|t| t.transmission_texture()).as_ref().map(texture_ref),
        ior: m.ior().unwrap_or(1.5),
        alpha: match m.alpha_mode() {
            gltf::material::AlphaMode::Opaque => AlphaMode::Opaque,
            gltf::material::AlphaMode::Mask => AlphaMode::Mask(m.alpha_cutoff().unwrap_or(0.5)),
            gltf::material::AlphaMode::Blend => AlphaMode::Blend,
        },
        double_sided: m.double_sided(),
    }
}

fn texture(t: &gltf::Texture) -> Texture {
    use gltf::texture::{MagFilter, MinFilter, WrappingMode};
    let wrap = |w: WrappingMode| match w {
        WrappingMode::Repeat => Wrap::Repeat,
        WrappingMode::MirroredRepeat => Wrap::MirroredRepeat,
        WrappingMode::ClampToEdge => Wrap::ClampToEdge,
    };
    let s = t.sampler();
    Texture {
        image: t.source().index(),
        wrap_u: wrap(s.wrap_s()),
        wrap_v: wrap(s.wrap_t()),
        mag_nearest: s.mag_filter() == Some(MagFilter::Nearest),
        mipmaps: !matches!(s.min_filter(), Some(MinFilter::Nearest) | Some(MinFilter::Linear)),
    }
}

fn image(path: &Path, index: usize, data: &gltf::image::Data) -> Result<Image> {
    use gltf::image::Format;
    let n = (data.width * data.height) as usize;
    let px = &data.pixels;
    let rgba8: Vec<[u8; 4]> = match data.format {
        Format::R8G8B8A8 => px.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect(),
        Format::R8G8B8 => px.chunks_exact(3).map(|c| [c[0], c[1], c[2], 255]).collect(),
        Format::R8G8 => px.chunks_exact(2).map(|c| [c[0], c[1], 0, 255]).collect(),
        Format::R8 => px.iter().map(|&v| [v, v, v, 255]).collect(),
        // 16-bit images keep their high byte.
        Format::R16G16B16A16 => px.chunks_exact(8).map(|c| [c[1], c[3], c[5], c[7]]).collect(),
        Format::R16G16B16 => px.chunks_exact(6).map(|c| [c[1], c[3], c[5], 255]).collect(),
        other => return Err(gltf_error(path, format!("image {index}: pixel format {other:?} is not read"))),
    };
    if rgba8.len() != n {
        return Err(gltf_error(
            path,
            format!("image {index}: {} texels for {}x{}", rgba8.len(), data.width, data.height),
        ));
    }
    Ok(Image { width: data.width, height: data.height, rgba8, mips: Vec::new() })
}

/// Give every triangle corner its own vertex (attributes copied through the indices).
fn unweld(p: &mut Primitive) {
    let idx = std::mem::take(&mut p.indices);
    let pick3 = |v: &[Vec3]| -> Vec<Vec3> {
        if v.is_empty() {
            Vec::new()
        } else {
            idx.iter().map(|&i| v[i as usize]).collect()
        }
    };
    let pick2 = |v: &Option<Vec<Vec2>>| v.as_ref().map(|v| idx.iter().map(|&i| v[i as usize]).collect());
    p.positions = pick3(&p.positions);
    p.normals = pick3(&p.normals);
    p.uv0 = pick2(&p.uv0);
    p.uv1 = pick2(&p.uv1);
    p.tangents = p.tangents.as_ref().map(|t| idx.iter().map(|&i| t[i as usize]).collect());
    p.indices = (0..idx.len() as u32).collect();
}

/// Triangle corners for MikkTSpace.
struct Corners<'a> {
    p: &'a Primitive,
    uv: &'a [Vec2],
    out: Vec<Vec4>,
}

impl bevy_mikktspace::Geometry for Corners<'_> {
    fn num_faces(&self) -> usize {
        self.p.indices.len() / 3
    }
    fn num_vertices_of_face(&self, _face: usize) -> usize {
        3
    }
    fn position(&self, face: usize, vert: usize) -> [f32; 3] {
        self.p.positions[face * 3 + vert].to_array()
    }
    fn normal(&self, face: usize, vert: usize) -> [f32; 3] {
        self.p.normals[face * 3 + vert].to_array()
    }
    fn tex_coord(&self, face: usize, vert: usize) -> [f32; 2] {
        // glTF's v runs down the image while a normal map's +Y is up it: MikkTSpace gets
        // 1 − v, so that its bitangent, cross(n, t)·w, is the map's +Y (as Blender's
        // importer and Khronos' viewer read it).
        let uv = self.uv[face * 3 + vert];
        [uv.x, 1.0 - uv.y]
    }
    fn set_tangent(&mut self, t: Option<bevy_mikktspace::TangentSpace>, face: usize, vert: usize) {
        // A degenerate face without neighbours gets none: any tangent of the normal.
        let n = self.p.normals[face * 3 + vert];
        self.out[face * 3 + vert] =
            t.map_or(n.any_orthonormal_vector().extend(1.0), |t| Vec4::from(t.tangent_encoded()));
    }
}

/// MikkTSpace tangents (the glTF spec's choice where TANGENT is missing) from texture
/// coordinates `set`, on unwelded corners; false without those coordinates.
fn mikktspace_tangents(p: &mut Primitive, set: u32) -> bool {
    let uv = match set {
        0 => p.uv0.clone(),
        1 => p.uv1.clone(),
        _ => None,
    };
    let Some(_) = uv else { return false };
    if p.indices.is_empty() {
        return false;
    }
    unweld(p);
    let uv = if set == 0 { p.uv0.clone() } else { p.uv1.clone() }.unwrap_or_default();
    let mut corners = Corners { p, uv: &uv, out: vec![Vec4::ZERO; p.indices.len()] };
    if bevy_mikktspace::generate_tangents(&mut corners).is_err() {
        return false;
    }
    let tangents = corners.out;
    p.tangents = Some(tangents);
    true
}

/// The accessor types the readers accept (the gltf crate's readers assume them and would
/// panic on others): refuse anything else as a typed error.
fn check_accessor_types(p: &gltf::Primitive, mesh: &str, path: &Path) -> Result<()> {
    use gltf::accessor::{DataType as T, Dimensions as D};
    let ok = |semantic: &gltf::Semantic, t: T, d: D| match semantic {
        gltf::Semantic::Positions | gltf::Semantic::Normals => (t, d) == (T::F32, D::Vec3),
        gltf::Semantic::Tangents => (t, d) == (T::F32, D::Vec4),
        gltf::Semantic::TexCoords(_) => matches!(t, T::F32 | T::U8 | T::U16) && d == D::Vec2,
        gltf::Semantic::Colors(_) => matches!(t, T::F32 | T::U8 | T::U16) && matches!(d, D::Vec3 | D::Vec4),
        gltf::Semantic::Joints(_) => matches!(t, T::U8 | T::U16) && d == D::Vec4,
        gltf::Semantic::Weights(_) => matches!(t, T::F32 | T::U8 | T::U16) && d == D::Vec4,
    };
    for (semantic, a) in p.attributes() {
        if !ok(&semantic, a.data_type(), a.dimensions()) {
            return Err(gltf_error(
                path,
                format!(
                    "mesh {mesh}: {semantic:?} (accessor {}) is {:?} {:?}, which glTF does not allow",
                    a.index(),
                    a.data_type(),
                    a.dimensions()
                ),
            ));
        }
    }
    if let Some(a) = p.indices() {
        if !matches!(a.data_type(), T::U8 | T::U16 | T::U32) || a.dimensions() != D::Scalar {
            return Err(gltf_error(
                path,
                format!(
                    "mesh {mesh}: indices (accessor {}) are {:?} {:?}, not unsigned integer scalars",
                    a.index(),
                    a.data_type(),
                    a.dimensions()
                ),
            ));
        }
    }
    Ok(())
}

fn primitive(
    mesh: &gltf::Mesh,
    p: &gltf::Primitive,
    world: Mat4,
    buffers: &[gltf::buffer::Data],
    path: &Path,
    notes: &mut Vec<String>,
) -> Result<Option<Primitive>> {
    use gltf::mesh::Mode;
    let mesh_name = name(mesh.name(), "mesh", mesh.index());
    let mode = p.mode();
    if !matches!(mode, Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan) {
        notes.push(format!("mesh {mesh_name}: {mode:?} primitives are not drawn"));
        return Ok(None);
    }
    check_accessor_types(p, &mesh_name, path)?;
    let reader = p.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
    // An attribute the primitive names whose accessor cannot be read (out of its buffer
    // view or buffer) is an error, not a missing attribute.
    let unreadable = |semantic: gltf::Semantic, what: &str| {
        let index = p.get(&semantic).map_or_else(|| "none".to_string(), |a| a.index().to_string());
        gltf_error(
            path,
            format!("mesh {mesh_name}: {what} (accessor {index}) cannot be read: out of its buffer's range"),
        )
    };
    let Some(positions) = reader.read_positions() else {
        return Err(match p.get(&gltf::Semantic::Positions) {
            Some(_) => unreadable(gltf::Semantic::Positions, "POSITION"),
            None => gltf_error(path, format!("mesh {mesh_name}: a primitive without POSITION")),
        });
    };
    let positions: Vec<Vec3> = positions.map(Vec3::from).collect();
    let count = positions.len() as u32;
    let normals: Option<Vec<Vec3>> = reader.read_normals().map(|n| n.map(Vec3::from).collect());
    let tangents: Option<Vec<Vec4>> = reader.read_tangents().map(|t| t.map(Vec4::from).collect());
    let uv = |set| reader.read_tex_coords(set).map(|t| t.into_f32().map(Vec2::from).collect::<Vec<_>>());
    let (uv0, uv1) = (uv(0), uv(1));
    let finite = |v: &Option<Vec<Vec2>>| v.as_ref().is_none_or(|v| v.iter().all(|t| t.is_finite()));
    if !finite(&uv0) || !finite(&uv1) {
        return Err(gltf_error(path, format!("mesh {mesh_name}: texture coordinates are not finite")));
    }
    for (semantic, read, what) in [
        (gltf::Semantic::Normals, normals.is_some(), "NORMAL"),
        (gltf::Semantic::Tangents, tangents.is_some(), "TANGENT"),
        (gltf::Semantic::TexCoords(0), uv0.is_some(), "TEXCOORD_0"),
        (gltf::Semantic::TexCoords(1), uv1.is_some(), "TEXCOORD_1"),
    ] {
        if !read && p.get(&semantic).is_some() {
            return Err(unreadable(semantic, what));
        }
    }
    let list: Vec<u32> = match (reader.read_indices(), p.indices()) {
        (Some(i), _) => i.into_u32().collect(),
        (None, Some(a)) => {
            return Err(gltf_error(
                path,
                format!("mesh {mesh_name}: indices (accessor {}) cannot be read: out of its buffer's range", a.index()),
            ))
        }
        (None, None) => (0..count).collect(),
    };
    let indices = match mode {
        Mode::TriangleStrip => (2..list.len())
            .flat_map(|k| {
                if k % 2 == 0 {
                    [list[k - 2], list[k - 1], list[k]]
                } else {
                    [list[k - 1], list[k - 2], list[k]]
                }
            })
            .collect(),
        Mode::TriangleFan => (2..list.len()).flat_map(|k| [list[0], list[k - 1], list[k]]).collect(),
        _ => list,
    };
    if let Some(bad) = indices.iter().find(|&&i| i >= count) {
        return Err(gltf_error(path, format!("mesh {mesh_name}: index {bad} beyond its {count} vertices")));
    }
    let lengths = [
        normals.as_ref().map(Vec::len),
        tangents.as_ref().map(Vec::len),
        uv0.as_ref().map(Vec::len),
        uv1.as_ref().map(Vec::len),
    ];
    if lengths.iter().flatten().any(|&n| n != count as usize) {
        return Err(gltf_error(path, format!("mesh {mesh_name}: vertex attributes of different lengths")));
    }
    // Normals transform by the inverse transpose; a mirroring transform flips the winding.
    let normal_matrix = glam::Mat3::from_mat4(world).inverse().transpose();
    let mirrored = glam::Mat3::from_mat4(world).determinant() < 0.0;
    let world_positions: Vec<Vec3> = positions.iter().map(|p| world.transform_point3(*p)).collect();
    if world_positions.iter().any(|p| !p.is_finite()) {
        return Err(gltf_error(
            path,
            format!(
                "mesh {mesh_name}: vertex positions are not finite (POSITION, or the node transforms that place it)"
            ),
        ));
    }
    let mut prim = Primitive {
        mesh: mesh_name,
        material: p.material().index(),
        tangents: tangents
            .map(|t| t.iter().map(|v| world.transform_vector3(v.truncate()).normalize_or_zero().extend(v.w)).collect()),
        uv0,
        uv1,
        ..Primitive::default()
    };
    let mut indices = indices;
    if mirrored {
        for tri in indices.chunks_exact_mut(3) {
            tri.swap(1, 2);
        }
    }
    match normals {
        Some(n) => {
            prim.normals = n.iter().map(|v| (normal_matrix * *v).normalize_or_zero()).collect();
            prim.positions = world_positions;
            prim.indices = indices;
        }
        None => {
            // Flat normals: every triangle gets its own three vertices.
            prim.flat_normals = true;
            prim.positions = world_positions;
            prim.indices = indices;
            unweld(&mut prim);
            prim.normals = prim
                .positions
                .chunks_exact(3)
                .flat_map(|t| [(t[1] - t[0]).cross(t[2] - t[0]).normalize_or_zero(); 3])
                .collect();
        }
    }
    Ok(Some(prim))
}
