//! Composite every scene of a shared-scenes folder with the CPU reference under a few
//! setting variants and print the tonemapped-sRGB PSNR against `beauty.exr`.
//!
//! `cargo run --release -p epbr-core --example shared_scenes -- ../shared/scenes`

use epbr_core::bsdf::{DiffuseModel, ThinSlab};
use epbr_core::io::{read_rgb_exr, FolderSource};
use epbr_core::metrics::psnr_tonemapped;
use epbr_core::reference::composite_scene;
use epbr_core::settings::{KernelMode, KernelShape, TransmissionLobe};
use epbr_core::{ChannelSource, LoadOptions, Settings};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "../shared/scenes".into()));
    let only = std::env::args().nth(2);
    let base = Settings::default();
    let variants: Vec<(&str, Settings)> = vec![
        ("default", base),
        (
            "smith-schlick",
            Settings {
                lut: epbr_core::lut::LutSettings { masking: epbr_core::bsdf::Masking::SmithSchlick, ..base.lut },
                ..base
            },
        ),
        ("lambert", Settings { diffuse: DiffuseModel::Lambert, ..base }),
        ("energy-conserving", Settings { diffuse_energy_conservation: true, ..base }),
        ("schlick-fresnel", Settings { fresnel: epbr_core::settings::Fresnel::Schlick, ..base }),
        ("two-interface slab", Settings { thin_slab: ThinSlab::TwoInterfaces, ..base }),
        ("double-interface lobe", Settings { transmission_lobe: TransmissionLobe::DoubleInterface, ..base }),
        ("gaussian", Settings { kernel_shape: KernelShape::Gaussian, ..base }),
        ("marginal-profile", Settings { separable_profile: epbr_core::settings::SeparableProfile::Marginal, ..base }),
        ("mean-fill", Settings { coverage_fill: epbr_core::settings::CoverageFill::LobeIrradiance, ..base }),
        (
            "schlick-marginal-mean-fill",
            Settings {
                fresnel: epbr_core::settings::Fresnel::Schlick,
                separable_profile: epbr_core::settings::SeparableProfile::Marginal,
                coverage_fill: epbr_core::settings::CoverageFill::LobeIrradiance,
                ..base
            },
        ),
        ("taps64", Settings { taps: 64, ..base }),
        (
            "renormalize",
            Settings { coverage_fill: epbr_core::settings::CoverageFill::Renormalize, coverage_edges: false, ..base },
        ),
        ("irradiance-fill", Settings { coverage_fill: epbr_core::settings::CoverageFill::Irradiance, ..base }),
        ("edges-renormalized", Settings { coverage_edges: false, ..base }),
        ("exact2d", Settings { kernel_mode: KernelMode::Exact2d, ..base }),
        ("tail-off", Settings { tail_levels: 0, ..base }),
        ("tail-nearest", Settings { tail_reads: epbr_core::settings::TailReads::Nearest, ..base }),
        ("tail-8-rings", Settings { tail_rings: 8, ..base }),
        ("tail-stride-1", Settings { tail_stride: 1, ..base }),
        ("tail-stride-2", Settings { tail_stride: 2, ..base }),
        ("tail-full-resolution", Settings { tail_finest_level: 0, ..base }),
        ("tail-finest-level-1", Settings { tail_finest_level: 1, ..base }),
        ("pull-push", Settings { hole_fill: epbr_core::settings::HoleFill::PullPush, ..base }),
        (
            "pull-push-renormalize",
            Settings {
                hole_fill: epbr_core::settings::HoleFill::PullPush,
                coverage_fill: epbr_core::settings::CoverageFill::Renormalize,
                coverage_edges: false,
                ..base
            },
        ),
    ];
    let mut dirs: Vec<PathBuf> =
        std::fs::read_dir(&root)?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()).collect();
    dirs.sort();
    for dir in dirs {
        let name = dir.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        let loaded = FolderSource::new(&dir).load(&LoadOptions::default())?;
        let (_, _, beauty) = read_rgb_exr(&dir.join("beauty.exr"), 1 << 28)?;
        let (_, _, h0) = read_rgb_exr(&dir.join("beauty_half0.exr"), 1 << 28)?;
        let (_, _, h1) = read_rgb_exr(&dir.join("beauty_half1.exr"), 1 << 28)?;
        print!("{name:10} noise floor {:.1} dB |", psnr_tonemapped(&h0, &h1));
        for (label, s) in &variants {
            if only.as_deref().is_some_and(|o| !o.split(',').any(|o| o == *label)) && *label != "default" {
                continue;
            }
            let t = std::time::Instant::now();
            let out = composite_scene(&loaded.scene, s)?;
            let p = psnr_tonemapped(&out.layers.image, &beauty);
            let ms = t.elapsed().as_secs_f64() * 1e3;
            let (w, h) = (loaded.scene.channels.width, loaded.scene.channels.height);
            let f = epbr_core::metrics::flip_tonemapped(&out.layers.image, &beauty, w, h);
            print!(" {label}: {p:.2} dB FLIP {:.4}/{:.4} ({ms:.0} ms) |", f.mean, f.p95);
            if std::env::var("EPBR_BREAKDOWN").is_ok() {
                let k = epbr_core::metrics::tonemap_scale(&beauty);
                let ours = epbr_core::metrics::tonemap(&out.layers.image, k);
                let refi = epbr_core::metrics::tonemap(&beauty, k);
                let c = &loaded.scene.channels;
                let mut bins = std::collections::BTreeMap::<String, (f64, usize, f64, f64)>::new();
                for idx in 0..c.len() {
                    let cat = if !c.is_surface(idx) {
                        "sky".to_string()
                    } else if c.transparency[idx] > 0.0 {
                        format!("glass r{:.1}", c.roughness[idx])
                    } else if c.metallic[idx] > 0.5 {
                        format!("metal r{:.1}", c.roughness[idx])
                    } else {
                        format!("diel r{:.2}", (c.roughness[idx] * 10.0).round() / 10.0)
                    };
                    let d = ours[idx] - refi[idx];
                    let e = bins.entry(cat).or_default();
                    e.0 += d.length_squared() as f64;
                    e.1 += 1;
                    e.2 += epbr_core::metrics::luminance(out.layers.image[idx]) as f64;
                    e.3 += epbr_core::metrics::luminance(beauty[idx]) as f64;
                }
                let total: f64 = bins.values().map(|b| b.0).sum();
                print!("\n   ");
                for (cat, (se, n, lo, lr)) in &bins {
                    if *n > 100 {
                        print!(" [{cat}: {n} px, {:.0}% err, ours/ref {:.3}]", 100.0 * se / total, lo / lr);
                    }
                }
                println!();
            }
            if let Ok(diag) = std::env::var("EPBR_DIAG") {
                let k = epbr_core::metrics::tonemap_scale(&beauty);
                let (w, h) = (loaded.scene.channels.width, loaded.scene.channels.height);
                let d = std::path::Path::new(&diag);
                std::fs::create_dir_all(d)?;
                let ours = epbr_core::metrics::tonemap(&out.layers.image, k);
                let refi = epbr_core::metrics::tonemap(&beauty, k);
                let mut sheet = Vec::new();
                for j in 0..h {
                    for img in [&ours, &refi] {
                        for i in 0..w {
                            let p = img[j * w + i];
                            sheet.extend([p.x, p.y, p.z].map(|c| (c * 255.0) as u8));
                        }
                    }
                    for i in 0..w {
                        let e = (ours[j * w + i] - refi[j * w + i]) * 4.0;
                        let pos = e.max(glam::Vec3::ZERO).length().min(1.0);
                        let neg = (-e).max(glam::Vec3::ZERO).length().min(1.0);
                        sheet.extend([(pos * 255.0) as u8, 0, (neg * 255.0) as u8]);
                    }
                }
                epbr_core::io::write_png_bytes(&d.join(format!("{name}_{label}.png")), 3 * w, h, sheet)?;
            }
        }
        println!();
    }
    Ok(())
}
