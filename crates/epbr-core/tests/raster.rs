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
