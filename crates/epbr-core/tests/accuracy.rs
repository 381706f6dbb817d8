//! The defaults against the shared scenes' path-traced beauty (given mirror, CPU
//! reference): each scene holds to 0.1 dB under the figure docs/accuracy.md states for it,
//! and the three settings made default on 2026-12-18 (the exact Fresnel, the peak-matched
//! profile, the robust coverage fill) stay ahead of themselves set back on every scene.

#[path = "../../../tests/common/mod.rs"]
mod common;

use epbr_core::metrics::psnr_tonemapped;
use epbr_core::reference::composite_scene;
use epbr_core::settings::{CoverageFill, Fresnel, SeparableProfile};
use epbr_core::Settings;

#[test]
fn the_defaults_hold_their_accuracy_on_the_shared_scenes() {
    // docs/accuracy.md, "The four scenes": 42.35 / 34.22 / 35.72 / 37.78 dB.
    let floors = [("hall", 42.25), ("shopfront", 34.12), ("studio", 35.62), ("table", 37.68)];
    let set_back = Settings {
        fresnel: Fresnel::Schlick,
        separable_profile: SeparableProfile::Marginal,
        coverage_fill: CoverageFill::LobeIrradiance,
        ..Settings::default()
    };
    for (name, floor) in floors {
        let Some((scene, beauty)) = common::shared_scene_with_beauty(name) else { continue };
        let score = |settings: &Settings| {
            let out = composite_scene(&scene, settings).expect("composites");
            psnr_tonemapped(&out.layers.image, &beauty)
        };
        let (defaults, before) = (score(&Settings::default()), score(&set_back));
        println!("{name}: defaults {defaults:.2} dB, the three set back {before:.2} dB");
        assert!(defaults >= floor, "{name}: {defaults:.2} dB against a floor of {floor}");
        assert!(defaults > before + 0.1, "{name}: {defaults:.2} against {before:.2} dB set back");
    }
}
