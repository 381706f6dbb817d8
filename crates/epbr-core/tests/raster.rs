//! The CPU rasterizer on the glTF fixture: every surface where geometry puts it, with its
//! material's channels.

#[path = "../../../tests/common/mod.rs"]
mod common;

use epbr_core::io::gltf::GltfScene;
use epbr_core::raster::rasterize;
use glam::Vec3;

#[test]
fn the_fixture_rasterizes_where_its_geometry_is() {
    let scene = GltfScene::load(&common::repo("tests/fixtures/gltf/scene.gltf")).expect("fixture");
    let (w, h) = (96, 64);
    let r = rasterize(&scene, &scene.cameras[0], w, h);
    let c = &r.channels;
    let cam = &r.camera;
    // Camera at (0, 1.5, 4) looking down −Z: the pane's plane z = 1.5 is 2.5 in front, the
    // floor y = 0 is 1.5 below, the cube's front face z = 1 is 3 in front.
    let (mut pane, mut floor, mut cube, mut sky) = (0, 0, 0, 0);
    for j in 0..h {
        for i in 0..w {
            let idx = j * w + i;
            let p = cam.ray_dir(i as f32, j as f32) * c.depth[idx];
            if c.depth[idx] == 0.0 {
                sky += 1;
                assert_eq!(c.normal[idx], Vec3::ZERO);
                continue;
            }
            assert!((c.normal[idx].length() - 1.0).abs() < 1e-4, "unit normal at {i},{j}");
            if c.transparency[idx] == 1.0 {
                pane += 1;
                assert!((p.z + 2.5).abs() < 1e-4, "pane at {i},{j}: {p}");
                assert!((c.normal[idx] - Vec3::Z).length() < 1e-4 && c.roughness[idx] == 0.05);
            } else if c.metallic[idx] == 1.0 && c.roughness[idx] == 0.2 {
                cube += 1;
                assert!(p.y > -1.0 - 1e-4 && p.y < 1.0 + 1e-4, "cube at {i},{j}: {p}");
                assert!((c.albedo[idx] - Vec3::new(0.6, 0.6, 0.65)).length() < 1e-5);
            } else if (c.normal[idx] - Vec3::Y).length() < 0.2 && c.roughness[idx] == 0.3 {
                floor += 1;
                assert!((p.y + 1.5).abs() < 1e-3, "floor at {i},{j}: {p}");
                assert!(c.albedo[idx].max_element() <= 1.0);
            }
        }
    }
    println!("pane {pane}, cube {cube}, floor {floor}, sky {sky}");
    // The pane hides the whole floor from this camera.
    assert!(pane > 500 && cube > 100 && floor == 0 && sky > 100, "pane {pane}, cube {cube}, floor {floor}, sky {sky}");
    floor_without_the_pane(&scene, w, h);
    assert!(c.irradiance.iter().all(|e| *e == Vec3::ZERO), "not lit here");
}

/// Without the pane: the floor 1.5 below the camera with its checker texture (sRGB 0 and
/// 255 → 0 and 1) and its normal map (the same checker) through the MikkTSpace tangents,
/// and the emissive strip.
fn floor_without_the_pane(scene: &GltfScene, w: usize, h: usize) {
    let mut open = scene.clone();
    open.primitives.retain(|p| p.mesh != "pane");
    let r = rasterize(&open, &open.cameras[0], w, h);
    let c = &r.channels;
    let floor: Vec<usize> = (0..w * h).filter(|&k| c.roughness[k] == 0.3 && c.depth[k] > 0.0).collect();
    assert!(floor.len() > 100, "{} floor pixels", floor.len());
    for &k in &floor {
        let p = r.camera.ray_dir((k % w) as f32, (k / w) as f32) * c.depth[k];
        assert!((p.y + 1.5).abs() < 1e-3, "floor at {p}");
        // The checker is the normal map too, untransformed: uv = ((x+1)/2, (z+1)/2) on the
        // floor, white texels (0.5·scale, 0.5·scale, 1) where u and v are both below 1/4 or
        // both above 3/4 (bilinear weights are pure there), black ones where one is below
        // and one above. White tilts the normal up toward the tangent (+X), black down.
        let world = r.camera.camera_to_world.transform_point3(p);
        let (u, v) = ((world.x + 1.0) / 2.0, (world.z + 1.0) / 2.0);
        let (lo, hi) = (|t: f32| t < 0.24, |t: f32| t > 0.76);
        let n = c.normal[k];
        if (lo(u) && lo(v)) || (hi(u) && hi(v)) {
            assert!((n.y - 0.8165).abs() < 1e-3 && (n.x - 0.4082).abs() < 1e-3, "white texel normal {n} at {u},{v}");
        } else if (lo(u) && hi(v)) || (hi(u) && lo(v)) {
            assert!((n.y + 0.8165).abs() < 1e-3 && (n.x + 0.4082).abs() < 1e-3, "black texel normal {n} at {u},{v}");
        }
    }
    assert!(floor.iter().any(|&k| c.albedo[k].x < 0.1) && floor.iter().any(|&k| c.albedo[k].x > 0.9));
    let e = c.emission.as_ref().expect("emission");
    assert!(e.iter().any(|v| (*v - Vec3::new(8.0, 4.0, 2.0)).length() < 1e-4), "the strip's emission");
}

/// A 2×2 quad facing +Z at z = 0 (uv: u right, v down, glTF's convention) with a 1×1
/// normal map of colour `texel`, written as .gltf + .bin + .png under `dir`.
fn normal_mapped_quad(dir: &std::path::Path, texel: [u8; 3]) -> std::path::PathBuf {
    let positions: [f32; 12] = [-1.0, -1.0, 0.0, 1.0, -1.0, 0.0, 1.0, 1.0, 0.0, -1.0, 1.0, 0.0];
    let normals: [f32; 12] = [0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0];
    let uvs: [f32; 8] = [0.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0];
    let indices: [u16; 6] = [0, 1, 2, 0, 2, 3];
    let mut bin: Vec<u8> = Vec::new();
    for f in positions.iter().chain(&normals).chain(&uvs) {
        bin.extend(f.to_le_bytes());
    }
    for i in indices {
        bin.extend(i.to_le_bytes());
    }
    std::fs::write(dir.join("quad.bin"), &bin).expect("bin");
    image::RgbImage::from_pixel(1, 1, image::Rgb(texel)).save(dir.join("normal.png")).expect("png");
    let doc = serde_json::json!({
        "asset": {"version": "2.0"},
        "scene": 0, "scenes": [{"nodes": [0, 1]}],
        "nodes": [{"mesh": 0}, {"camera": 0, "translation": [0.0, 0.0, 3.0]}],
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.01}}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1, "TEXCOORD_0": 2}, "indices": 3, "material": 0}]}],
        "materials": [{"normalTexture": {"index": 0}, "pbrMetallicRoughness": {"metallicFactor": 0.0}}],
        "textures": [{"source": 0}],
        "images": [{"uri": "normal.png"}],
        "buffers": [{"uri": "quad.bin", "byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": 48},
            {"buffer": 0, "byteOffset": 96, "byteLength": 32},
            {"buffer": 0, "byteOffset": 128, "byteLength": 12}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [-1.0, -1.0, 0.0], "max": [1.0, 1.0, 0.0]},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5126, "count": 4, "type": "VEC2"},
            {"bufferView": 3, "componentType": 5123, "count": 6, "type": "SCALAR"}
        ]
    });
    let path = dir.join("quad.gltf");
    std::fs::write(&path, serde_json::to_string(&doc).expect("json")).expect("gltf");
    path
}

#[test]
fn a_normal_map_tilts_the_normal_the_way_its_texels_say() {
    // Texel +Y (green) is up the image, toward decreasing v: world +Y on this quad, as
    // Blender's importer and Khronos' viewer read it; +X (red) is toward increasing u.
    let dir = std::env::temp_dir().join(format!("epbr_normal_map_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    let cases = [
        ([128u8, 218, 218], Vec3::new(0.0, 1.0, 1.0)),
        ([218, 128, 218], Vec3::new(1.0, 0.0, 1.0)),
        ([128, 38, 218], Vec3::new(0.0, -1.0, 1.0)),
    ];
    for (texel, expected) in cases {
        let scene = GltfScene::load(&normal_mapped_quad(&dir, texel)).expect("load");
        assert!(scene.primitives[0].tangents.is_some(), "MikkTSpace tangents made");
        let view = rasterize(&scene, &scene.cameras[0], 32, 32);
        let centre = 16 * 32 + 16;
        // Camera at +Z looking down −Z: camera-space normals equal world normals.
        let n = view.channels.normal[centre];
        let e = expected.normalize();
        assert!(n.dot(e) > 0.999, "texel {texel:?}: normal {n}, expected {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A quad filling a 32×32 view, textured with a 64×64 black-and-white checker of one-texel
/// squares repeated `repeats` times across (8.37: each pixel spans 16.7 texels, at every
/// phase).
fn checker_quad(mipmaps: bool, repeats: f32) -> GltfScene {
    use epbr_core::io::gltf::{Image, Material, Primitive, Texture, TextureRef, Wrap};
    let rgba8 = (0..64 * 64).map(|k| if (k % 64 + k / 64) % 2 == 0 { [0, 0, 0, 255] } else { [255; 4] }).collect();
    let quad = Primitive {
        mesh: "quad".into(),
        material: Some(0),
        positions: vec![
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(-1.0, 1.0, 0.0),
        ],
        normals: vec![Vec3::Z; 4],
        uv0: Some(vec![
            glam::Vec2::new(0.0, repeats),
            glam::Vec2::new(repeats, repeats),
            glam::Vec2::new(repeats, 0.0),
            glam::Vec2::ZERO,
        ]),
        indices: vec![0, 1, 2, 0, 2, 3],
        ..Primitive::default()
    };
    let material = Material {
        base_color_texture: Some(TextureRef { texture: 0, texcoord: 0, transform: None }),
        ..Material::default()
    };
    let mut scene = GltfScene {
        path: "checker.gltf".into(),
        primitives: vec![quad],
        materials: vec![material],
        images: vec![Image { width: 64, height: 64, rgba8, mips: Vec::new() }],
        textures: vec![Texture { image: 0, wrap_u: Wrap::Repeat, wrap_v: Wrap::Repeat, mag_nearest: false, mipmaps }],
        cameras: Vec::new(),
        lights: Vec::new(),
        extensions_used: Vec::new(),
        notes: Vec::new(),
    };
    scene.build_mip_chains();
    scene
}

#[test]
fn mipmapped_textures_average_what_a_pixel_covers_in_linear_light() {
    // The chain: 64² → 1², each level the linear mean of four texels (black and white: 0.5,
    // sRGB-encoded 188).
    let scene = checker_quad(true, 8.37);
    let img = &scene.images[0];
    assert_eq!(img.level_count(), 7);
    assert_eq!(img.level(6).0, 1);
    assert!(img.level(1).2.iter().all(|t| t[0] == 188 && t[3] == 255), "{:?}", &img.level(1).2[..2]);
    // Seen from where the quad fills the view (2 units across at distance d: tan(fov/2) = 1/d).
    let fov = 0.8f32;
    let camera = epbr_core::io::gltf::CameraNode {
        name: "test".into(),
        yfov: fov,
        aspect: None,
        znear: 0.01,
        zfar: None,
        camera_to_world: glam::Mat4::from_translation(Vec3::new(0.0, 0.0, 0.999 / (fov * 0.5).tan())),
    };
    let range = |s: &GltfScene| {
        let c = rasterize(s, &camera, 32, 32).channels;
        let a: Vec<f32> = (0..c.len()).filter(|k| c.is_surface(*k)).map(|k| c.albedo[k].x).collect();
        assert_eq!(a.len(), 32 * 32);
        (a.iter().copied().fold(f32::INFINITY, f32::min), a.iter().copied().fold(0.0, f32::max))
    };
    let (lo, hi) = range(&scene);
    assert!(lo > 0.45 && hi < 0.55, "mipmapped: albedo {lo}–{hi}, not the linear mean 0.5");
    // Without mipmaps the same view aliases: level-0 texels, black to white.
    let (lo, hi) = range(&checker_quad(false, 8.37));
    assert!(lo < 0.2 && hi > 0.8, "level 0: albedo {lo}–{hi}");
    // Magnified (an eighth of the checker across 32 px: 4 px a texel) it is level 0,
    // bilinear, either way.
    let albedo = |s: &GltfScene| rasterize(s, &camera, 32, 32).channels.albedo;
    assert_eq!(albedo(&checker_quad(true, 0.125)), albedo(&checker_quad(false, 0.125)), "magnified");
}
