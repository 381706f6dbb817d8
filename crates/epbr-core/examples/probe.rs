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
    for p in &args[2..] {
        let (i, j) = p.split_once(',').ok_or("i,j")?;
        let idx = c.index(i.parse()?, j.parse()?);
        println!("{p}: A {:?} N {:?} D {:.3} R {:.3} M {:.3} T {:.3} E {:?} dm {:.3} db {:.3} fp {:?}", c.albedo[idx], c.normal[idx], c.depth[idx], c.roughness[idx], c.metallic[idx], c.transparency[idx], c.irradiance[idx], dm[idx], db[idx], fp[idx]);
        println!("   mirror {:?} bg {:?} out {:?} spec {:?} trans {:?}", c.mirror.as_ref().map(|m| m[idx]), c.background.as_ref().map(|m| m[idx]), out.layers.image[idx], out.layers.specular[idx], out.layers.transmission[idx]);
    }
    println!("{:?}", out.plan.steps);
    Ok(())
}
