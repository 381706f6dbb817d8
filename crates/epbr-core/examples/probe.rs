//! Print channel values at a few pixels of a scene folder (debugging aid).
//! `cargo run --release -p epbr-core --example probe -- DIR i,j [i,j...]`
use epbr_core::io::FolderSource;
use epbr_core::{ChannelSource, LoadOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let loaded = FolderSource::new(&args[1]).load(&LoadOptions::default())?;
    let c = &loaded.scene.channels;
    let settings = epbr_core::Settings::default();
    let out = epbr_core::reference::composite_scene(&loaded.scene, &settings)?;
    let (dm, db) = epbr_core::reference::travel_distances(&loaded.scene, &settings, out.traced.as_ref());
    let fp = epbr_core::reference::footprint(&loaded.scene, &settings, &dm, &db);
    for o in &loaded.origins { println!("{} <- {}", o.channel, o.origin); }
    let beauty = epbr_core::io::read_rgb_exr(&std::path::Path::new(&args[1]).join("beauty.exr"), 1 << 28)?.2;
    for p in &args[2..] {
        let (i, j) = p.split_once(',').ok_or("i,j")?;
        let idx = c.index(i.parse()?, j.parse()?);
        println!("{p}: A {:?} N {:?} D {:.3} R {:.3} M {:.3} T {:.3} E {:?} dm {:.3} db {:.3} fp {:?}", c.albedo[idx], c.normal[idx], c.depth[idx], c.roughness[idx], c.metallic[idx], c.transparency[idx], c.irradiance[idx], dm[idx], db[idx], fp[idx]);
        println!("   mirror {:?} bg {:?} out {:?} spec {:?} trans {:?}", c.mirror.as_ref().map(|m| m[idx]), c.background.as_ref().map(|m| m[idx]), out.layers.image[idx], out.layers.specular[idx], out.layers.transmission[idx]);
        println!("   beauty {:?}  ours/beauty {:?}", beauty[idx], out.layers.image[idx] / beauty[idx]);
    }
    // Least squares over transparent pixels: beauty − specular ≈ x·T·A·bg_blurred + y·(1−T)·A·E.
    let (mut s11, mut s12, mut s22, mut b1, mut b2) = (0f64, 0f64, 0f64, 0f64, 0f64);
    for idx in 0..c.len() {
        if !c.is_surface(idx) || c.transparency[idx] <= 0.0 { continue; }
        let t = c.transparency[idx];
        let wt = out.layers.transmission[idx] / t.max(1e-6);
        let f1 = wt * t; let f2 = c.albedo[idx] * c.irradiance[idx] * (1.0 - t);
        let y = beauty[idx] - out.layers.specular[idx];
        for k in 0..3 { let (a, b, yy) = (f1[k] as f64, f2[k] as f64, y[k] as f64); s11 += a*a; s12 += a*b; s22 += b*b; b1 += a*yy; b2 += b*yy; }
    }
    let det = s11 * s22 - s12 * s12;
    println!("glass fit: transmission scale {:.3}, diffuse scale {:.3}", (b1 * s22 - b2 * s12) / det, (s11 * b2 - s12 * b1) / det);
    println!("{:?}", out.plan.steps);
    Ok(())
}
