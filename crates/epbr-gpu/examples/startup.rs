//! Where a one-frame GPU process spends its time: adapter and device, the compositor (its
//! split-sum tables), the scene's load and upload, the first frame (which builds its
//! pipelines), a second frame, and the download. With `--prepare` the pipelines are built
//! first on their own (`Compositor::prepare`), so that the first frame shows what its
//! first dispatches cost beyond them.
//!
//! `cargo run --release -p epbr-gpu --example startup -- SCENE_DIR [--pipeline-cache DIR] [--prepare]`

use epbr_core::{ChannelSource, LoadOptions, Settings};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(dir) = args.first() else {
        return Err("usage: startup SCENE_DIR [--pipeline-cache DIR] [--prepare]".into());
    };
    let cache_dir = args.iter().position(|a| a == "--pipeline-cache").and_then(|k| args.get(k + 1));
    let mut t = Instant::now();
    let mut lap = |what: &str| {
        println!("{what:32} {:8.1} ms", t.elapsed().as_secs_f64() * 1e3);
        t = Instant::now();
    };
    let ctx = epbr_gpu::Context::headless()?;
    lap("adapter and device");
    let cache = cache_dir.and_then(|d| ctx.pipeline_cache(std::path::Path::new(d)));
    let settings = Settings::default();
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, settings)?;
    compositor.set_pipeline_cache(cache.as_ref().map(|c| c.cache.clone()));
    lap("compositor (tables)");
    let scene = epbr_core::io::FolderSource::new(dir).load(&LoadOptions::default())?.scene;
    lap("load");
    let prepared = epbr_gpu::context::PreparedFrame::new(&ctx, &scene, compositor.settings(), compositor.precision())?;
    lap("upload");
    let ahead = args.iter().any(|a| a == "--prepare");
    if ahead {
        compositor.prepare(prepared.frame(), prepared.output_format(), false)?;
        lap("pipelines (prepare)");
    }
    prepared.run(&ctx, &mut compositor, false)?;
    lap(if ahead { "first frame" } else { "first frame (pipelines built)" });
    prepared.run(&ctx, &mut compositor, false)?;
    lap("second frame");
    prepared.image(&ctx)?;
    lap("download");
    if let Some(c) = &cache {
        println!("pipeline cache {}: {} bytes read, {} written", c.path.display(), c.loaded_bytes, c.save()?);
    }
    Ok(())
}
