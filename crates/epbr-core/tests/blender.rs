//! Blender's multi-layer EXR as it comes: the committed fixture (`tests/fixtures/blender`,
//! 64×48, rendered by `tools/blender/epbr_passes.py` from the scene
//! `tools/blender/make_fixture.py` builds; Blender is not needed to run these tests).

use epbr_core::camera::IrradianceKind;
use epbr_core::io::{read_layer_rgb, write_multilayer_exr, FolderSource, LayerPixels};
use epbr_core::{ChannelSource, Error, LoadOptions, Settings};
use glam::Vec3;
use std::path::{Path, PathBuf};

fn fixture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/blender")
}

fn fixture() -> PathBuf {
    fixture_dir().join("channels.exr")
}

fn layer(name: &str) -> Vec<Vec3> {
    read_layer_rgb(&fixture(), &format!("ViewLayer.{name}"), 1 << 28).expect("layer").2
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("epbr_blender_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

#[test]
fn blender_multilayer_loads_with_every_channel_mapped() {
    let loaded = FolderSource::new(fixture()).load(&LoadOptions::default()).expect("loads");
    let origin = |ch: &str| {
        loaded.origins.iter().find(|o| o.channel == ch).unwrap_or_else(|| panic!("no origin for {ch}")).clone()
    };
    for (ch, pass) in [
        ("albedo", "basecolor AOV"),
        ("normal", "Normal"),
        ("depth", "Depth"),
        ("roughness", "roughness AOV"),
        ("metallic", "metallic AOV"),
        ("transparency", "transmission AOV"),
        ("irradiance", "DiffDir + DiffInd"),
        ("emission", "Emit"),
        ("background", "epbr_background"),
        ("coverage", "basecolor AOV alpha"),
    ] {
        let o = origin(ch);
        assert!(!o.defaulted && o.origin.contains(pass), "{ch}: {}", o.origin);
    }
    assert!(!origin("environment").defaulted, "the probe beside the file is read");
    assert!(origin("mirror").defaulted, "Blender gives no mirror channel: it is traced");
    let cam = &loaded.scene.camera;
    assert_eq!(cam.irradiance, IrradianceKind::Shaded);
    let c = &loaded.scene.channels;
    assert_eq!((c.width, c.height), (64, 48));
    assert!(c.metallic.iter().any(|m| *m > 0.99) && c.transparency.iter().any(|t| *t > 0.99));
    assert!(c.emission.as_ref().is_some_and(|e| e.iter().any(|x| x.max_element() > 1.0)));
    // The sky (Blender's Z of 1e10) is empty, the rest surfaces.
    let sky = (0..c.len()).filter(|&i| !c.is_surface(i)).count();
    assert!(sky > 500 && sky < 1500, "{sky} sky pixels");
    let out = epbr_core::reference::composite_scene(&loaded.scene, &Settings::default()).expect("composites");
    assert!(out.layers.image.iter().all(|p| p.is_finite() && p.min_element() >= 0.0));
}

/// The mapping is Cycles': on the render, DiffCol = basecolor × (1 − metallic) ×
/// (1 − transmission) for the Principled BSDF, so the composite's diffuse
/// (1 − T)(1 − M)·A·E with E = DiffDir + DiffInd is Cycles' DiffCol × (DiffDir + DiffInd).
/// Checked at the pixels one material covers whole (basecolor alpha 1, M and T 0 or 1):
/// elsewhere the box filter averages products.
#[test]
fn cycles_diffuse_is_the_composites_diffuse() {
    let loaded = FolderSource::new(fixture()).load(&LoadOptions::default()).expect("loads");
    let c = &loaded.scene.channels;
    let (diff_col, diff_dir, diff_ind) = (layer("DiffCol"), layer("DiffDir"), layer("DiffInd"));
    let raw = exr::prelude::read_all_flat_layers_from_file(fixture()).expect("exr");
    let alpha: Vec<f32> = raw.layer_data[0]
        .channel_data
        .list
        .iter()
        .find(|ch| ch.name.to_string() == "ViewLayer.basecolor.A")
        .expect("basecolor alpha")
        .sample_data
        .values_as_f32()
        .collect();
    let out = epbr_core::reference::composite_scene(&loaded.scene, &Settings::default()).expect("composites");
    let (mut checked, mut worst_col, mut worst_diffuse) = (0, 0.0f32, 0.0f32);
    for i in 0..c.len() {
        let pure = |v: f32| v == 0.0 || v == 1.0;
        if alpha[i] < 1.0 || !pure(c.metallic[i]) || !pure(c.transparency[i]) || !c.is_surface(i) {
            continue;
        }
        let expected_col = c.albedo[i] * (1.0 - c.metallic[i]) * (1.0 - c.transparency[i]);
        worst_col =
            worst_col.max((diff_col[i] - expected_col).abs().max_element() / diff_col[i].max_element().max(0.05));
        let cycles = diff_col[i] * (diff_dir[i] + diff_ind[i]);
        let ours = out.layers.diffuse[i];
        worst_diffuse = worst_diffuse.max((ours - cycles).abs().max_element() / cycles.max_element().max(0.05));
        checked += 1;
    }
    assert!(checked > 1200, "{checked} pixels checked");
    assert!(worst_col < 1e-4, "DiffCol vs basecolor·(1−M)(1−T): worst relative error {worst_col}");
    assert!(worst_diffuse < 1e-4, "diffuse vs DiffCol·(DiffDir+DiffInd): worst relative error {worst_diffuse}");
}

/// The same channels written as a folder composite to the same image.
#[test]
fn the_multilayer_file_and_the_same_channels_as_a_folder_agree() {
    let loaded = FolderSource::new(fixture()).load(&LoadOptions::default()).expect("loads");
    let dir = scratch("folder");
    epbr_core::io::write_folder(&dir, &loaded.scene.camera, &loaded.scene.channels).expect("write");
    epbr_core::io::write_probe(&dir, loaded.scene.probe.as_ref().expect("probe")).expect("probe");
    let folder = FolderSource::new(&dir).load(&LoadOptions::default()).expect("folder loads");
    let s = Settings::default();
    let a = epbr_core::reference::composite_scene(&loaded.scene, &s).expect("file");
    let b = epbr_core::reference::composite_scene(&folder.scene, &s).expect("folder");
    let db = epbr_core::metrics::psnr(&a.layers.image, &b.layers.image);
    assert!(db > 120.0, "{db} dB");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_blender_file_without_a_camera_fails_and_says_how() {
    let dir = scratch("nocamera");
    std::fs::copy(fixture(), dir.join("channels.exr")).expect("copy");
    let e = FolderSource::new(dir.join("channels.exr")).load(&LoadOptions::default()).expect_err("no camera");
    let msg = e.to_string();
    assert!(matches!(e, Error::Camera { .. }), "{msg}");
    assert!(msg.contains("--camera") && msg.contains("epbr_passes.py") && msg.contains("fov_y_deg"), "{msg}");
    let with = LoadOptions { camera: Some(fixture_dir().join("camera.json")), ..LoadOptions::default() };
    let loaded = FolderSource::new(dir.join("channels.exr")).load(&with).expect("--camera");
    assert_eq!(loaded.scene.camera.irradiance, IrradianceKind::Shaded);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A miss names the view layer, the passes it lacks, the ones expected and the layers found.
#[test]
fn a_blender_file_missing_a_pass_names_what_is_there_and_what_is_expected() {
    let dir = scratch("missing");
    std::fs::copy(fixture_dir().join("camera.json"), dir.join("camera.json")).expect("copy");
    let (normal, diff_dir) = (layer("Normal"), layer("DiffDir"));
    let path = dir.join("partial.exr");
    let layers =
        [("RenderLayer.Normal", LayerPixels::Rgb(&normal)), ("RenderLayer.DiffDir", LayerPixels::Rgb(&diff_dir))];
    write_multilayer_exr(&path, 64, 48, &layers, false).expect("write");
    let msg = FolderSource::new(&path).load(&LoadOptions::default()).expect_err("incomplete").to_string();
    for needle in ["'RenderLayer'", "basecolor", "Depth", "DiffInd", "expected", "RenderLayer.Normal", "epbr_passes.py"]
    {
        assert!(msg.contains(needle), "{needle} not in: {msg}");
    }
    // Not a Blender file at all: the missing channel names layers, not file names.
    let other = dir.join("other.exr");
    write_multilayer_exr(&other, 64, 48, &[("stuff", LayerPixels::Rgb(&normal))], false).expect("write");
    let msg = FolderSource::new(&other).load(&LoadOptions::default()).expect_err("no albedo").to_string();
    assert!(
        msg.contains("layers albedo, basecolor") && msg.contains("the file has stuff") && !msg.contains(".exr,"),
        "{msg}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--strict` refuses NaN in a multi-layer file; without it the NaN is sanitized and counted.
#[test]
fn strict_applies_to_multilayer_files() {
    let dir = scratch("strict");
    std::fs::copy(fixture_dir().join("camera.json"), dir.join("camera.json")).expect("copy");
    let raw = exr::prelude::read_all_flat_layers_from_file(fixture()).expect("exr");
    let mut rgb: Vec<(String, Vec<Vec3>)> = Vec::new();
    let mut scalar: Vec<(String, String, Vec<f32>)> = Vec::new();
    for pass in ["basecolor", "Normal", "DiffDir", "DiffInd"] {
        rgb.push((format!("ViewLayer.{pass}"), layer(pass)));
    }
    for (pass, ch) in [("Depth", "Z"), ("roughness", "X")] {
        let full = format!("ViewLayer.{pass}.{ch}");
        let v: Vec<f32> = raw.layer_data[0]
            .channel_data
            .list
            .iter()
            .find(|c| c.name.to_string() == full)
            .expect("channel")
            .sample_data
            .values_as_f32()
            .collect();
        scalar.push((format!("ViewLayer.{pass}"), ch.to_string(), v));
    }
    scalar[1].2[100] = f32::NAN;
    let mut layers: Vec<(&str, LayerPixels)> = rgb.iter().map(|(n, v)| (n.as_str(), LayerPixels::Rgb(v))).collect();
    layers.extend(scalar.iter().map(|(n, c, v)| (n.as_str(), LayerPixels::Scalar(c, v))));
    let path = dir.join("nan.exr");
    write_multilayer_exr(&path, 64, 48, &layers, false).expect("write");
    let strict = LoadOptions { strict: true, ..LoadOptions::default() };
    match FolderSource::new(&path).load(&strict) {
        Err(Error::NonFinite { count: 1, .. }) => {}
        other => panic!("{:?}", other.map(|_| ())),
    }
    let loaded = FolderSource::new(&path).load(&LoadOptions::default()).expect("sanitized");
    assert!(
        loaded.sanitized.non_finite.iter().any(|(ch, n)| *ch == "roughness" && *n == 1),
        "{:?}",
        loaded.sanitized.non_finite
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The fixture's probe marks its area light thin (negative distances), and that brings
/// the composite closer to Cycles' Combined than the same light as a solid surface
/// (measured 23.52 against 21.6 dB; the bound leaves room for the CPU's thread count).
#[test]
fn the_fixtures_thin_light_beats_a_solid_one_against_combined() {
    let loaded = FolderSource::new(fixture()).load(&LoadOptions::default()).expect("loads");
    let combined = layer("Combined");
    let probe = loaded.scene.probe.as_ref().expect("probe");
    let thin = probe.distance.as_ref().expect("distance map").iter().filter(|d| **d < 0.0).count();
    assert!(thin >= 4, "{thin} thin texels");
    let s = Settings::default();
    let as_is = epbr_core::reference::composite_scene(&loaded.scene, &s).expect("composites");
    let mut solid = loaded.scene.clone();
    if let Some(d) = solid.probe.as_mut().and_then(|p| p.distance.as_mut()) {
        d.iter_mut().for_each(|x| *x = x.abs());
    }
    let solid = epbr_core::reference::composite_scene(&solid, &s).expect("composites");
    let (a, b) = (
        epbr_core::metrics::psnr_tonemapped(&as_is.layers.image, &combined),
        epbr_core::metrics::psnr_tonemapped(&solid.layers.image, &combined),
    );
    assert!(a > 23.0 && a > b + 1.0, "thin {a:.2} dB, solid {b:.2} dB");
}

/// The second fixture (`tests/fixtures/blender_facing_mirror`, 80×60: `facing_mirror.blend`
/// from `tools/blender/make_traced_scenes.py`, rendered with `epbr_passes.py --probe
/// --mirror`).
fn facing_mirror() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/blender_facing_mirror/channels.exr")
}

#[test]
fn the_mirror_layer_is_the_mirror_channel() {
    let path = facing_mirror();
    let loaded = FolderSource::new(&path).load(&LoadOptions::default()).expect("loads");
    let origin = loaded.origins.iter().find(|o| o.channel == "mirror").expect("mirror origin");
    assert!(!origin.defaulted && origin.origin.contains("epbr_mirror"), "{}", origin.origin);
    let direct = read_layer_rgb(&path, "epbr_mirror.GlossDir", 1 << 28).expect("GlossDir").2;
    let indirect = read_layer_rgb(&path, "epbr_mirror.GlossInd", 1 << 28).expect("GlossInd").2;
    let c = &loaded.scene.channels;
    let mirror = c.mirror.as_ref().expect("mirror channel");
    let mut compared = 0;
    for i in (0..c.len()).filter(|&i| c.is_surface(i)) {
        let want = direct[i] + indirect[i];
        assert!((mirror[i] - want).abs().max_element() <= 1e-5 * want.max_element().max(1.0), "pixel {i}");
        compared += 1;
    }
    assert!(compared > 3000, "{compared} surface pixels");
    // Camera-ray hits are perfect mirrors there, so GlossCol is 1 wherever a surface is whole.
    let colour = read_layer_rgb(&path, "epbr_mirror.GlossCol", 1 << 28).expect("GlossCol").2;
    let coverage = c.coverage.as_ref().expect("coverage");
    let whole = (0..c.len()).filter(|&i| coverage[i] >= 1.0);
    assert!(whole.clone().all(|i| (colour[i] - Vec3::ONE).abs().max_element() < 1e-3));
    // The main view layer is still the one holding the ePBR passes.
    let layer = epbr_core::io::blender_view_layer_of(&path, 1 << 28).expect("reads");
    assert_eq!(layer.as_deref(), Some("ViewLayer"));
}

/// Cycles' Depth is not averaged: a silhouette pixel that is partly covered can hold its
/// no-hit 1e10 though its normal and AOVs hold the surface. Taken as it comes, that is a
/// surface ten million kilometres away: the farthest depth, by which SSRT sizes its rays
/// (it traced none on such a frame).
#[test]
fn silhouette_pixels_with_cycles_no_hit_depth_take_a_neighbours() {
    let path = facing_mirror();
    // Depth is one channel (Z): read through the exr crate.
    let raw = exr::prelude::read_all_flat_layers_from_file(&path).expect("exr");
    let layer = &raw.layer_data[0];
    let channel = |name: &str| {
        let k = layer.channel_data.list.iter().position(|c| c.name.to_string() == name).expect(name);
        layer.channel_data.list[k].sample_data.values_as_f32().collect::<Vec<f32>>()
    };
    let (depth, alpha) = (channel("ViewLayer.Depth.Z"), channel("ViewLayer.basecolor.A"));
    let silhouettes = (0..depth.len()).filter(|&i| depth[i] >= 1e9 && alpha[i] > 0.0).count();
    assert!(silhouettes > 20, "{silhouettes} covered pixels with the no-hit depth in the render");
    let loaded = FolderSource::new(&path).load(&LoadOptions::default()).expect("loads");
    let c = &loaded.scene.channels;
    let farthest = (0..c.len()).filter(|&i| c.is_surface(i)).map(|i| c.depth[i]).fold(0.0f32, f32::max);
    assert!(farthest < 20.0, "farthest surface {farthest} m");
    let origin = loaded.origins.iter().find(|o| o.channel == "depth").expect("depth origin");
    assert!(origin.origin.contains(&format!("{silhouettes} partly covered")), "{}", origin.origin);
}
