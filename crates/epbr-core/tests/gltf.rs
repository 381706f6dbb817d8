//! glTF loading: the fixture (`tests/fixtures/gltf/make_fixtures.py`) read whole, and
//! broken files refused with a message naming the file and the problem.

#[path = "../../../tests/common/mod.rs"]
mod common;

use epbr_core::io::gltf::{AlphaMode, GltfScene, LightKind, Wrap};
use glam::Vec3;
use std::path::{Path, PathBuf};

fn fixture() -> PathBuf {
    common::repo("tests/fixtures/gltf/scene.gltf")
}

fn close(a: Vec3, b: Vec3) -> bool {
    (a - b).abs().max_element() < 1e-5
}

#[test]
fn the_fixture_loads_with_its_materials_lights_and_camera() {
    let s = GltfScene::load(&fixture()).expect("fixture");
    assert_eq!(s.primitives.len(), 4);
    assert_eq!(s.triangles(), 2 + 12 + 2 + 2);
    // The cube: no NORMAL, so flat normals on unshared vertices; under a parent scaled 2×
    // and raised 1, itself raised 0.25: world centre (0, 1.5, 0), side 2.
    let cube = s.primitives.iter().find(|p| p.mesh == "cube").expect("cube");
    assert!(cube.flat_normals);
    assert_eq!((cube.positions.len(), cube.indices.len()), (36, 36));
    let (lo, hi) =
        cube.positions.iter().fold((Vec3::splat(1e9), Vec3::splat(-1e9)), |(l, h), p| (l.min(*p), h.max(*p)));
    assert!(close(lo, Vec3::new(-1.0, 0.5, -1.0)) && close(hi, Vec3::new(1.0, 2.5, 1.0)), "{lo} {hi}");
    // Flat normals point out of the cube (the winding is counter-clockwise outside).
    for (tri, n) in cube.positions.chunks_exact(3).zip(cube.normals.chunks_exact(3)) {
        let centre = (tri[0] + tri[1] + tri[2]) / 3.0;
        assert!(n[0].dot(centre - Vec3::new(0.0, 1.5, 0.0)) > 0.0, "inward normal {n:?} at {centre}");
    }
    // The pane, rotated 90° about X: its +Y normals become +Z.
    let pane = s.primitives.iter().find(|p| p.mesh == "pane").expect("pane");
    assert!(pane.normals.iter().all(|n| close(*n, Vec3::Z)), "{:?}", pane.normals);
    // The floor has a normal map and no TANGENT: MikkTSpace tangents on unwelded corners,
    // along +u (world +X here), perpendicular to the normal.
    let floor = s.primitives.iter().find(|p| p.mesh == "floor").expect("floor");
    let tangents = floor.tangents.as_ref().expect("generated tangents");
    assert_eq!((tangents.len(), floor.positions.len(), floor.indices.len()), (6, 6, 6));
    for (t, n) in tangents.iter().zip(&floor.normals) {
        assert!(close(t.truncate(), Vec3::X) && t.w.abs() == 1.0 && t.truncate().dot(*n).abs() < 1e-5, "{t}");
    }
    // Materials.
    let m = |name: &str| s.materials.iter().find(|m| m.name == name).expect(name).clone();
    let floor_material = m("checker floor");
    assert_eq!(floor_material.normal_texture.map(|(_, scale)| scale), Some(0.5));
    let t = floor_material.base_color_texture.expect("texture");
    let tt = t.transform.expect("transform");
    assert_eq!((tt.scale.x, tt.rotation), (4.0, 0.5));
    let tex = s.textures[t.texture];
    assert_eq!(
        (tex.wrap_u, tex.wrap_v, tex.mag_nearest, tex.mipmaps),
        (Wrap::MirroredRepeat, Wrap::ClampToEdge, true, true)
    );
    let img = &s.images[tex.image];
    assert_eq!((img.width, img.height), (2, 2));
    assert_eq!((img.rgba8[0], img.rgba8[1]), ([255, 255, 255, 255], [0, 0, 0, 255]));
    assert_eq!(m("steel").alpha, AlphaMode::Mask(0.3));
    let glass = m("glass");
    assert_eq!((glass.transmission, glass.ior, glass.double_sided), (1.0, 1.45, true));
    assert!((glass.f0() - 0.0337).abs() < 1e-3, "{}", glass.f0());
    assert!(close(m("glow").emissive, Vec3::new(8.0, 4.0, 2.0)));
    // Camera and lights in world space.
    assert_eq!(s.cameras.len(), 1);
    let cam = &s.cameras[0];
    assert_eq!((cam.name.as_str(), cam.yfov, cam.aspect), ("main camera", 0.8, Some(1.5)));
    assert!(close(cam.camera_to_world.transform_point3(Vec3::ZERO), Vec3::new(0.0, 1.5, 4.0)));
    assert_eq!(s.lights.len(), 3);
    let spot = s.lights.iter().find(|l| l.name == "spot").expect("spot");
    assert_eq!(spot.kind, LightKind::Spot { inner: 0.2, outer: 0.6 });
    assert!(close(spot.direction, Vec3::NEG_Y) && close(spot.position, Vec3::new(0.0, 3.0, 0.0)), "{spot:?}");
    let bulb = s.lights.iter().find(|l| l.name == "bulb").expect("bulb");
    assert_eq!((bulb.kind, bulb.range), (LightKind::Point, Some(10.0)));
    // What the fixture holds that is approximated: its glass's IOR. Its mipmapped sampler's
    // image gets its chain at load.
    assert_eq!(s.notes.len(), 1, "{:?}", s.notes);
    assert!(s.notes[0].contains("'glass': ior 1.45 (F0 0.034)"), "{:?}", s.notes);
    let mipmapped = s.textures.iter().find(|t| t.mipmaps).expect("a mipmapped sampler");
    let img = &s.images[mipmapped.image];
    assert_eq!(img.level_count() as u32, 1 + img.width.max(img.height).ilog2(), "{}x{}", img.width, img.height);
    let (lo, hi) = s.bounds().expect("bounds");
    assert!(lo.y <= 0.0 && hi.y >= 2.5);
}

/// The fixture's JSON with `edit` applied, written beside a temporary folder.
fn broken(dir: &Path, name: &str, edit: impl Fn(&mut serde_json::Value)) -> PathBuf {
    let mut j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture()).expect("fixture")).expect("json");
    edit(&mut j);
    let path = dir.join(name);
    std::fs::write(&path, serde_json::to_string(&j).expect("json")).expect("write");
    path
}

#[test]
fn broken_files_are_refused_naming_the_file_and_the_problem() {
    let tmp = tempfile_dir();
    let cases: Vec<(PathBuf, &str)> = vec![
        (
            broken(&tmp, "draco.gltf", |j| {
                j["extensionsRequired"] = serde_json::json!(["KHR_draco_mesh_compression", "KHR_lights_punctual"]);
            }),
            "requires KHR_draco_mesh_compression which epbr does not read",
        ),
        (broken(&tmp, "no_buffer.gltf", |j| j["buffers"][0]["uri"] = "missing.bin".into()), "missing.bin"),
        (
            broken(&tmp, "accessor.gltf", |j| j["accessors"][0]["count"] = 100000.into()),
            "POSITION (accessor 0) cannot be read",
        ),
        (broken(&tmp, "image.gltf", |j| j["images"][0]["uri"] = "data:image/png;base64,AAAA".into()), "image"),
        (
            broken(&tmp, "index.gltf", |j| j["meshes"][0]["primitives"][0]["indices"] = 0.into()),
            "indices (accessor 0) are F32 Vec3, not unsigned integer scalars",
        ),
        // Values the fuzzer carried to the renderers: a camera without a field of view, a
        // light of infinite colour, a node that places its mesh beyond f32.
        (broken(&tmp, "yfov.gltf", |j| j["cameras"][0]["perspective"]["yfov"] = 0.into()), "yfov 0 is not in (0, π)"),
        (
            broken(&tmp, "light.gltf", |j| {
                j["extensions"]["KHR_lights_punctual"]["lights"][0]["color"][1] = 1e300.into()
            }),
            "colour, intensity, range, cone angles and transform must be finite",
        ),
        (
            broken(&tmp, "far_node.gltf", |j| j["nodes"][0]["scale"] = serde_json::json!([1e300, 1, 1])),
            "vertex positions are not finite",
        ),
        (
            broken(&tmp, "transform.gltf", |j| {
                j["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["extensions"]["KHR_texture_transform"]
                    ["scale"][0] = 1e300.into()
            }),
            "its factors and texture transforms must be finite",
        ),
    ];
    for (path, says) in cases {
        let err = GltfScene::load(&path).expect_err(&path.display().to_string()).to_string();
        assert!(err.contains(&path.display().to_string()), "{err}");
        assert!(err.contains(says), "{}: {err}", path.display());
    }
    // What the fuzzer (`examples/fuzz_gltf.rs`) found the gltf crate panicking on.
    let sourceless = broken(&tmp, "sourceless.gltf", |j| j["images"][0]["uri"] = serde_json::Value::Null);
    let err = GltfScene::load(&sourceless).expect_err("no image source").to_string();
    assert!(err.contains("images[0]: neither a uri nor a bufferView"), "{err}");
    let far = broken(&tmp, "far.gltf", |j| j["meshes"][3]["primitives"][0]["attributes"]["POSITION"] = 40.into());
    let err = GltfScene::load(&far).expect_err("accessor out of range").to_string();
    assert!(err.contains("meshes[3].primitives[0]: accessor 40 does not exist"), "{err}");
    // A normal accessor of the wrong type.
    let normals = broken(&tmp, "normals.gltf", |j| j["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = 2.into());
    let err = GltfScene::load(&normals).expect_err("normals").to_string();
    assert!(err.contains("Normals (accessor 2) is F32 Vec2"), "{err}");
    let not_gltf = tmp.join("text.gltf");
    std::fs::write(&not_gltf, "not json").expect("write");
    assert!(GltfScene::load(&not_gltf).is_err());
    assert!(GltfScene::load(&tmp.join("absent.glb")).is_err());
    // Extensions used but not read are noted, not refused.
    let used = broken(&tmp, "volume.gltf", |j| {
        j["extensionsUsed"].as_array_mut().expect("used").push("KHR_materials_volume".into());
    });
    let s = GltfScene::load(&used).expect("loads");
    assert!(s.notes.iter().any(|n| n.contains("KHR_materials_volume")), "{:?}", s.notes);
}

fn tempfile_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("epbr-gltf-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    dir
}

#[test]
fn a_normal_texture_reads_its_texture_transform() {
    use epbr_core::io::gltf::TextureTransform;
    let tmp = tempfile_dir();
    let path = broken(&tmp, "normal_transform.gltf", |j| {
        j["materials"][0]["normalTexture"]["extensions"] = serde_json::json!({
            "KHR_texture_transform": {"offset": [0.25, 0.5], "rotation": 0.3, "scale": [2.0, 3.0], "texCoord": 1}
        });
        j["extensionsUsed"].as_array_mut().expect("extensionsUsed").push("KHR_texture_transform".into());
    });
    let scene = GltfScene::load(&path).expect("loads");
    let (normal, _) = scene.materials[0].normal_texture.expect("a normal texture");
    assert_eq!(
        normal.transform,
        Some(TextureTransform {
            offset: glam::Vec2::new(0.25, 0.5),
            rotation: 0.3,
            scale: glam::Vec2::new(2.0, 3.0),
            texcoord: Some(1)
        })
    );
    // Absent members take the extension's defaults.
    let path = broken(&tmp, "normal_transform_defaults.gltf", |j| {
        j["materials"][0]["normalTexture"]["extensions"] = serde_json::json!({"KHR_texture_transform": {}});
    });
    let (normal, _) = GltfScene::load(&path).expect("loads").materials[0].normal_texture.expect("normal texture");
    assert_eq!(
        normal.transform,
        Some(TextureTransform { offset: glam::Vec2::ZERO, rotation: 0.0, scale: glam::Vec2::ONE, texcoord: None })
    );
}
