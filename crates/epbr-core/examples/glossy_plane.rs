//! The kernel K against the GGX BRDF itself: a white metal plane under two small distant
//! lights (`synthetic::glossy_plane`, 192², 60°, camera pitched 30°), its specular layer
//! against the exact reflection ∫ f_r·L·(n·l) dω. For each roughness and kernel setting
//! it prints the PSNR over the plane (peak-normalized), each light's peak as a fraction of
//! the exact one, and the plane's energy against the exact one. No renderer is involved:
//! what is left is the kernel's shape and how it is gathered. Every row but the last fills
//! uncovered lobe parts at the visible mean (`CoverageFill::LobeIrradiance`).
//!
//! ```text
//! cargo run --release -p epbr-core --example glossy_plane
//! ```

use epbr_core::settings::{CoverageFill, KernelMode, SeparableProfile};
use epbr_core::synthetic::glossy_plane;
use epbr_core::Settings;

const SIZE: usize = 192;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // The mean coverage fill, so that the kernel's shape is what is measured; the default
    // robust fill is the last row.
    let base = Settings { coverage_fill: CoverageFill::LobeIrradiance, ..Settings::default() };
    let marginal = Settings { separable_profile: SeparableProfile::Marginal, ..base };
    let variants: Vec<(&str, Settings)> = vec![
        ("marginal profile", marginal),
        ("peak-matched profile (default: 16 taps, tail)", base),
        ("64 taps, marginal profile", Settings { taps: 64, ..marginal }),
        ("64 taps, peak-matched profile", Settings { taps: 64, ..base }),
        ("exact 2D", Settings { kernel_mode: KernelMode::Exact2d, ..base }),
        ("exact 2D, 64 taps", Settings { kernel_mode: KernelMode::Exact2d, taps: 64, ..base }),
        ("tail off", Settings { tail_levels: 0, ..base }),
        ("defaults (robust fill)", Settings::default()),
    ];
    println!("specular layer against the exact GGX reflection, {SIZE}x{SIZE}");
    println!("| roughness | kernel | PSNR (dB) | peak, light 1 | peak, light 2 | energy |\n|---|---|---|---|---|---|");
    for roughness in [0.1f32, 0.15, 0.2, 0.25] {
        let plane = glossy_plane(SIZE, SIZE, roughness);
        for (name, settings) in &variants {
            let specular = epbr_core::reference::composite_scene(&plane.scene, settings)?.layers.specular;
            let score = plane.score(&specular);
            println!(
                "| {roughness} | {name} | {:.2} | {:.3} | {:.3} | {:.3} |",
                score.psnr, score.peaks[0], score.peaks[1], score.energy
            );
        }
    }
    Ok(())
}
