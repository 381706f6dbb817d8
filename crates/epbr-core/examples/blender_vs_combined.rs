//! A Blender render composited two ways against its own Combined pass: straight from the
//! multi-layer EXR `tools/blender/epbr_passes.py` writes, and from the same channels
//! written out as a channel folder. The two must agree; both are scored against Combined
//! (tonemapped PSNR and FLIP), with the compositing time (CPU reference).
//!
//! ```text
//! cargo run --release -p epbr-core --features flip --example blender_vs_combined -- OUT/channels.exr [--no-tail]
//! ```

use epbr_core::io::{blender_view_layer_of, read_layer_rgb, write_folder, write_probe, FolderSource};
use epbr_core::metrics::{flip_tonemapped, psnr_tonemapped};
use epbr_core::{ChannelSource, LoadOptions, Settings};
use std::path::PathBuf;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = PathBuf::from(std::env::args().nth(1).ok_or("usage: blender_vs_combined OUT/channels.exr")?);
    let options = LoadOptions::default();
    let view_layer = blender_view_layer_of(&path, options.max_pixels)?.ok_or("not a Blender multi-layer EXR")?;
    let (w, h, combined) = read_layer_rgb(&path, &format!("{view_layer}.Combined"), options.max_pixels)?;
    // `--no-tail`: the truncated kernel (tail_levels 0), for the comparison in docs/blender.md.
    let no_tail = std::env::args().nth(2).is_some_and(|a| a == "--no-tail");
    let settings =
        Settings { tail_levels: if no_tail { 0 } else { Settings::default().tail_levels }, ..Settings::default() };

    let loaded = FolderSource::new(&path).load(&options)?;
    let start = Instant::now();
    let from_file = epbr_core::reference::composite_scene(&loaded.scene, &settings)?;
    let ms = start.elapsed().as_secs_f64() * 1e3;

    let dir = std::env::temp_dir().join(format!("epbr_blender_folder_{}", std::process::id()));
    write_folder(&dir, &loaded.scene.camera, &loaded.scene.channels)?;
    if let Some(p) = &loaded.scene.probe {
        write_probe(&dir, p)?;
    }
    let folder = FolderSource::new(&dir).load(&options)?;
    let from_folder = epbr_core::reference::composite_scene(&folder.scene, &settings)?;
    let _ = std::fs::remove_dir_all(&dir);

    let agree = psnr_tonemapped(&from_file.layers.image, &from_folder.layers.image);
    let bits = |v: &[glam::Vec3]| v.iter().flat_map(|p| p.to_array().map(f32::to_bits)).collect::<Vec<_>>();
    let identical = bits(&from_file.layers.image) == bits(&from_folder.layers.image);
    println!("{} ({w}x{h}, view layer '{view_layer}'), CPU reference {ms:.1} ms", path.display());
    for (what, image) in [("multi-layer EXR", &from_file.layers.image), ("channel folder", &from_folder.layers.image)] {
        let f = flip_tonemapped(image, &combined, w, h);
        println!("  {what:16} vs Combined: PSNR {:.2} dB, FLIP mean {:.4}", psnr_tonemapped(image, &combined), f.mean);
    }
    println!("  multi-layer vs folder: {agree:.2} dB (bit-identical: {identical})");
    Ok(())
}
