//! `epbr render` against Cycles on the glTF dev scenes (`assets/gltf/*`, made by
//! `tools/gltf/make_dev_scenes.py`, ground truth `cycles.exr` by
//! `tools/blender/render_gltf.py`): tonemapped PSNR and FLIP of the composite and of the
//! deferred baseline against Cycles' Combined, the lighting's E against Cycles' diffuse
//! light (DiffDir + DiffInd), for each lighting knob, with the time of each stage (CPU
//! reference for the composite).
//!
//! ```text
//! cargo run --release -p epbr-core --features flip --example gltf_vs_cycles -- assets/gltf/gallery assets/gltf/vitrine
//! ```

use epbr_core::io::read_layer_rgb;
use epbr_core::lighting::shadow::ShadowFilter;
use epbr_core::lighting::Environment;
use epbr_core::metrics::{flip_tonemapped, psnr_tonemapped};
use epbr_core::probe::ProbeImage;
use epbr_core::render::{deferred_baseline, GltfSource, RenderOptions};
use epbr_core::{LoadOptions, Settings};
use glam::Vec3;
use std::path::{Path, PathBuf};
use std::time::Instant;

fn layer(path: &Path, name: &str) -> Result<(usize, usize, Vec<Vec3>), Box<dyn std::error::Error>> {
    let max = LoadOptions::default().max_pixels;
    read_layer_rgb(path, name, max)
        .or_else(|_| read_layer_rgb(path, &format!("ViewLayer.{name}"), max))
        .map_err(Into::into)
}

struct Variant {
    name: &'static str,
    edit: fn(&mut RenderOptions, &mut Settings),
}

const VARIANTS: [Variant; 14] = [
    Variant { name: "default (8 rays, 2048² pcf3, probe 64²)", edit: |_, _| {} },
    Variant { name: "no bounce, no occlusion", edit: |o, _| o.lighting.bounce.rays = 0 },
    Variant { name: "32 bounce rays", edit: |o, _| o.lighting.bounce.rays = 32 },
    Variant { name: "shadow maps 512²", edit: |o, _| o.lighting.shadows.resolution = 512 },
    Variant { name: "shadow maps 4096²", edit: |o, _| o.lighting.shadows.resolution = 4096 },
    Variant { name: "hard shadows", edit: |o, _| o.lighting.shadows.filter = ShadowFilter::Hard },
    Variant { name: "no shadows", edit: |o, _| o.lighting.shadows.filter = ShadowFilter::Off },
    Variant { name: "probe prefiltered (6 levels)", edit: |_, s| s.probe.prefilter_levels = 6 },
    Variant { name: "no camera probe (environment only)", edit: |o, _| o.camera_probe = None },
    Variant { name: "camera probe 128²", edit: |o, _| o.camera_probe = Some(128) },
    Variant { name: "Schlick Fresnel", edit: |_, s| s.fresnel = epbr_core::settings::Fresnel::Schlick },
    Variant {
        name: "marginal profile",
        edit: |_, s| s.separable_profile = epbr_core::settings::SeparableProfile::Marginal,
    },
    Variant { name: "mean fill", edit: |_, s| s.coverage_fill = epbr_core::settings::CoverageFill::LobeIrradiance },
    Variant {
        name: "Schlick, marginal, mean fill",
        edit: |_, s| {
            s.fresnel = epbr_core::settings::Fresnel::Schlick;
            s.separable_profile = epbr_core::settings::SeparableProfile::Marginal;
            s.coverage_fill = epbr_core::settings::CoverageFill::LobeIrradiance;
        },
    },
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dirs: Vec<PathBuf> = std::env::args().skip(1).map(PathBuf::from).collect();
    if dirs.is_empty() {
        return Err("usage: gltf_vs_cycles SCENE_DIR... (each with scene.glb, environment.exr, cycles.exr)".into());
    }
    for dir in dirs {
        let cycles = dir.join("cycles.exr");
        let (w, h, beauty) = layer(&cycles, "Combined")?;
        let diff_dir = layer(&cycles, "DiffDir")?.2;
        let diff_ind = layer(&cycles, "DiffInd")?.2;
        let diff_col = layer(&cycles, "DiffCol")?.2;
        let cycles_e: Vec<Vec3> = diff_dir.iter().zip(&diff_ind).map(|(a, b)| *a + *b).collect();
        let (ew, eh, texels) = epbr_core::io::read_rgb_exr(&dir.join("environment.exr"), 1 << 26)?;
        let environment = Environment::Image(ProbeImage { width: ew, height: eh, texels });
        println!("{} ({w}x{h}) against {}", dir.display(), cycles.display());
        println!(
            "  {:38} {:>8} {:>7} {:>8} {:>9} {:>9} {:>9} {:>10}",
            "variant", "PSNR dB", "FLIP", "E dB", "E ratio", "light ms", "bg+probe", "compose ms"
        );
        for v in &VARIANTS {
            let mut options = RenderOptions {
                size: Some((w, h)),
                environment: environment.clone(),
                environment_origin: "environment.exr".into(),
                ..Default::default()
            };
            let mut settings = Settings::default();
            (v.edit)(&mut options, &mut settings);
            let rendered = GltfSource::new(dir.join("scene.glb"), options.clone()).render(&LoadOptions::default())?;
            let scene = &rendered.loaded.scene;
            let t = Instant::now();
            let image = epbr_core::reference::composite_scene(scene, &settings)?.layers.image;
            let compose_ms = t.elapsed().as_secs_f64() * 1e3;
            let stage = |n: &str| {
                rendered
                    .stages
                    .iter()
                    .filter(|s| s.0 == n || (n == "background" && s.0 == "camera probe"))
                    .map(|s| s.1)
                    .sum::<f64>()
            };
            // E where Cycles has a diffuse surface (DiffCol > 0), our Lambert E/π against
            // its DiffDir + DiffInd (which carries its own diffuse model's view dependence).
            let surface: Vec<usize> =
                (0..w * h).filter(|k| diff_col[*k].max_element() > 1e-3 && scene.channels.is_surface(*k)).collect();
            let ours: Vec<Vec3> = surface.iter().map(|k| scene.channels.irradiance[*k]).collect();
            let theirs: Vec<Vec3> = surface.iter().map(|k| cycles_e[*k]).collect();
            let ratio =
                ours.iter().map(|e| e.element_sum()).sum::<f32>() / theirs.iter().map(|e| e.element_sum()).sum::<f32>();
            let show = |name: &str, image: &[Vec3], e: Option<(f64, f32)>, times: (f64, f64, f64)| {
                let f = flip_tonemapped(image, &beauty, w, h);
                let (edb, er) = e.map_or(("".into(), "".into()), |(d, r)| (format!("{d:.2}"), format!("{r:.3}")));
                println!(
                    "  {name:38} {:>8.2} {:>7.4} {edb:>8} {er:>9} {:>9.0} {:>9.0} {:>10.0}",
                    psnr_tonemapped(image, &beauty),
                    f.mean,
                    times.0,
                    times.1,
                    times.2
                );
            };
            show(
                v.name,
                &image,
                Some((psnr_tonemapped(&ours, &theirs), ratio)),
                (stage("lighting"), stage("background"), compose_ms),
            );
            if v.name.starts_with("default") {
                let t = Instant::now();
                let baseline = deferred_baseline(scene, &options.environment, &settings);
                show(
                    "deferred baseline (same G-buffer and E)",
                    &baseline,
                    None,
                    (stage("lighting"), 0.0, t.elapsed().as_secs_f64() * 1e3),
                );
            }
        }
    }
    Ok(())
}
