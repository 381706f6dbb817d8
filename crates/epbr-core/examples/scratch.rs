use epbr_core::io::FolderSource;
use epbr_core::reference::composite_scene;
use epbr_core::{ChannelSource, LoadOptions, Settings};
fn main() {
    let dir = std::path::Path::new("../shared/scenes").join("shopfront");
    let loaded = FolderSource::new(&dir).load(&LoadOptions::default()).unwrap();
    let mut tr = loaded.scene.clone();
    let gm = tr.channels.mirror.take().unwrap();
    let gd = tr.channels.mirror_distance.take().unwrap();
    let o = composite_scene(&tr, &Settings::default()).unwrap();
    let t = o.traced.as_ref().unwrap();
    let w = tr.channels.width;
    for x in 255..275 {
        let i = 150 * w + x;
        println!(
            "x {x}: conf {:.2} dist {:8.3} (given {:8.3}) fallback {:?} given {:?} r {:.2}",
            t.confidence[i], t.distance[i], gd[i], t.fallback[i], gm[i], tr.channels.roughness[i]
        );
    }
}
