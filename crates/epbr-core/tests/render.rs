//! The glTF dev scenes (`assets/gltf`) rendered through `GltfSource` against their Cycles
//! ground truth: the composite keeps its measured accuracy and beats the standard
//! deferred renderer on the same G-buffer (docs/render.md has the full table).

#[path = "../../../tests/common/mod.rs"]
mod common;

use epbr_core::io::{read_layer_rgb, read_rgb_exr};
use epbr_core::lighting::Environment;
use epbr_core::metrics::psnr_tonemapped;
use epbr_core::probe::ProbeImage;
use epbr_core::render::{deferred_baseline, GltfSource, RenderOptions};
use epbr_core::{LoadOptions, Settings};

/// (PSNR of the composite, PSNR of the baseline) against Cycles' Combined.
fn scores(name: &str) -> (f64, f64) {
    let dir = common::repo(&format!("assets/gltf/{name}"));
    let (w, h, beauty) = read_layer_rgb(&dir.join("cycles.exr"), "Combined", 1 << 20).expect("cycles.exr");
    let (ew, eh, texels) = read_rgb_exr(&dir.join("environment.exr"), 1 << 20).expect("environment");
    let environment = Environment::Image(ProbeImage { width: ew, height: eh, texels });
    let options = RenderOptions { size: Some((w, h)), environment: environment.clone(), ..Default::default() };
    let rendered = GltfSource::new(dir.join("scene.glb"), options).render(&LoadOptions::default()).expect("render");
    let settings = Settings::default();
    let image =
        epbr_core::reference::composite_scene(&rendered.loaded.scene, &settings).expect("composite").layers.image;
    let baseline = deferred_baseline(&rendered.loaded.scene, &environment, &settings);
    (psnr_tonemapped(&image, &beauty), psnr_tonemapped(&baseline, &beauty))
}

#[test]
fn the_dev_scenes_keep_their_accuracy_against_cycles_and_beat_the_deferred_baseline() {
    // Measured 27.10 / 21.77 and 29.29 / 19.20 dB (docs/render.md); 0.3 dB of slack.
    for (name, epbr_min, margin) in [("gallery", 26.8, 5.0), ("vitrine", 29.0, 9.5)] {
        let (epbr, baseline) = scores(name);
        println!("{name}: ePBR {epbr:.2} dB, deferred baseline {baseline:.2} dB");
        assert!(epbr >= epbr_min, "{name}: {epbr:.2} dB against Cycles, below {epbr_min}");
        assert!(
            epbr >= baseline + margin,
            "{name}: {epbr:.2} dB is not {margin} dB above the baseline's {baseline:.2}"
        );
    }
}
