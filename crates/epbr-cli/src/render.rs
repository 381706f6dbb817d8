//! `epbr render`: a glTF scene rasterized, lit and composited in one run.

use crate::output::{self, Transaction};
use crate::run::{image_format, write_image, Backend, Engine};
use crate::usage::usage_bail;
use anyhow::{bail, Context, Result};
use clap::Args;
use epbr_core::io::gltf::GltfScene;
use epbr_core::lighting::shadow::ShadowFilter;
use epbr_core::lighting::Environment;
use epbr_core::probe::ProbeImage;
use epbr_core::render::{CameraChoice, GltfSource, RenderOptions};
use epbr_core::settings::Preset;
use epbr_core::LoadOptions;
use glam::Vec3;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `epbr render`.
#[derive(Args, Debug)]
#[command(after_help = "Examples:
  epbr render scene.glb -o frame.png
  epbr render scene.gltf -o frame.exr --size 1920x1080 --camera hall --environment sky.exr
  epbr render scene.glb -o frame.png --environment 0.2,0.25,0.3 --channels frame_channels/
  epbr render scene.glb -o frame.exr --stats frame.json --shadow-resolution 4096
  epbr render scene.glb -o frame.exr --raster device --size 1920x1080 --stats frame.json

Exit codes: 0 success, 1 the scene or an output failed (message names the file), 2 usage error.")]
pub struct RenderArgs {
    /// The scene (.gltf with its buffers and images, or .glb).
    pub scene: PathBuf,
    /// Output image (.exr or .png).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Frame size WxH (default: 1280 wide at the camera's aspect, 16:9 without one).
    #[arg(long, value_parser = parse_size, value_name = "WxH")]
    pub size: Option<(usize, usize)>,
    /// Camera by index (0 = the first in node order) or by name (default: the first; a
    /// view framing the scene's bounds when the file has none, said on stderr).
    #[arg(long, value_name = "INDEX|NAME")]
    pub camera: Option<String>,
    /// Environment: an equirect HDR EXR (world Y up, u = 0.5 + atan2(x, −z)/2π,
    /// v = acos(y)/π), or a constant radiance R,G,B. Default black.
    #[arg(long, value_name = "ENV.exr|R,G,B", allow_hyphen_values = true)]
    pub environment: Option<String>,
    /// Also write the rasterized, lit channels as a channel folder (with camera.json and the
    /// environment as the probe): `epbr composite DIR` gives the same image. DIR must not
    /// exist, or be empty (or --force).
    #[arg(long, value_name = "DIR")]
    pub channels: Option<PathBuf>,
    /// Compositing preset.
    #[arg(long, value_enum, default_value_t = Preset::Balanced)]
    pub quality: Preset,
    /// Shadow-map texels along a side (16–16384; 4 bytes a texel, ×6 for a point light).
    #[arg(long, default_value_t = 2048, value_name = "N")]
    pub shadow_resolution: u32,
    /// Shadow-map lookup: off, hard (1 read) or pcf3 (3×3, 9 reads).
    #[arg(long, value_enum, default_value_t = ShadowFilter::Pcf3)]
    pub shadow_filter: ShadowFilter,
    /// Screen-space bounce rays a pixel (0–64; 0 = no bounce and no ambient occlusion):
    /// cost linear in it.
    #[arg(long, default_value_t = 8, value_name = "N")]
    pub bounce_rays: u32,
    /// Rasterize a local reflection probe at the camera, N texels along each of its six
    /// faces (16–2048; 0 = none: the environment at infinity), with its distance map:
    /// reflections that leave the screen see the scene behind the camera instead of the
    /// bare environment. Cost: six N×N lit rasters a frame. Default 64 with --raster cpu;
    /// --raster device has none.
    #[arg(long, value_name = "N")]
    pub camera_probe: Option<u32>,
    /// Where the G-buffer, shadow maps and lighting are made: cpu (default: the reference
    /// rasterizer and lighting, then the composite on --backend) or device (the engine
    /// path: raster, lighting and composite recorded into one GPU encoder, the first
    /// frame's shadow maps included; no camera probe, no --channels, f32 layers unless
    /// --precision says otherwise). Both give the same image within the engine-path test's
    /// tolerance (40 dB on the gallery dev scene).
    #[arg(long, value_enum, default_value_t = Raster::Cpu)]
    pub raster: Raster,
    /// Shade with the standard deferred renderer instead of compositing (the baseline: the
    /// split-sum prefiltered environment for specular, no screen-space reflections, the
    /// environment seen straight through glass), on the CPU.
    #[arg(long)]
    pub deferred: bool,
    /// Append one JSON object to FILE: the composite's figures (adapter, size, frame_ms,
    /// gpu_bytes_peak, passes) and the render's stages in ms and shadow-map bytes.
    #[arg(long, value_name = "FILE.json")]
    pub stats: Option<PathBuf>,
    /// Backend of the composite: gpu (default; cpu with a warning when no adapter exists)
    /// or cpu.
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
    /// Precision of the GPU's intermediate layers (default: the preset's).
    #[arg(long, value_enum)]
    pub precision: Option<epbr_gpu::Precision>,
    /// Largest frame in pixels.
    #[arg(long, default_value_t = 1 << 26, value_name = "N")]
    pub max_pixels: u64,
    /// Write EXR as half floats.
    #[arg(long)]
    pub half: bool,
    /// PNG exposure in stops (pixel × 2^EV before sRGB).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub exposure: f32,
    /// Overwrite an existing output (regular files; a --channels folder's files).
    #[arg(long)]
    pub force: bool,
}

/// Where `epbr render` rasterizes and lights.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Raster {
    /// The CPU reference rasterizer and lighting.
    Cpu,
    /// The GPU engine path (`epbr_gpu::SceneRenderer`).
    Device,
}

fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("'{s}': expected WxH, e.g. 1920x1080"))?;
    let parse = |v: &str| v.trim().parse::<usize>().map_err(|e| format!("'{v}': {e}"));
    let (w, h) = (parse(w)?, parse(h)?);
    if w == 0 || h == 0 || w > 16384 || h > 16384 {
        return Err(format!("{w}x{h}: each side must be 1–16384"));
    }
    Ok((w, h))
}

/// The environment a `--environment` value names: R,G,B (three numbers) or an EXR file.
fn environment(value: Option<&str>, max_pixels: u64) -> Result<(Environment, String)> {
    let Some(v) = value else {
        return Ok((Environment::Constant(Vec3::ZERO), "black (no --environment)".into()));
    };
    let parts: Vec<&str> = v.split(',').collect();
    if parts.len() == 3 && parts.iter().all(|p| p.trim().parse::<f32>().is_ok()) {
        let c: Vec<f32> = parts.iter().map(|p| p.trim().parse::<f32>().unwrap_or(0.0)).collect();
        if c.iter().any(|x| !x.is_finite() || *x < 0.0) {
            usage_bail!("--environment {v}: radiance must be finite and ≥ 0");
        }
        return Ok((Environment::Constant(Vec3::new(c[0], c[1], c[2])), format!("constant {v}")));
    }
    let path = Path::new(v);
    let (w, h, texels) = epbr_core::io::read_rgb_exr(path, max_pixels).with_context(|| format!("--environment {v}"))?;
    if let Some(bad) = texels.iter().position(|t| !t.is_finite() || t.min_element() < 0.0) {
        bail!("{}: texel {bad} is {:?}: an environment's radiance must be finite and ≥ 0", path.display(), texels[bad]);
    }
    let mut origin = format!("{} (equirect, {w}x{h})", path.display());
    if w != 2 * h {
        origin.push_str(&format!("; not 2:1, so texels are not square in angle ({w}x{h})"));
    }
    Ok((Environment::Image(ProbeImage { width: w, height: h, texels }), origin))
}

/// Move a finished channel folder from `staged` into `dir` (replacing what `--force`
/// allows), so that a failed run leaves no half-written folder.
fn commit_folder(staged: &Path, dir: &Path) -> Result<()> {
    if dir.is_dir() {
        let old = dir.with_file_name(format!(
            ".{}.epbr-{}.old",
            dir.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default(),
            std::process::id()
        ));
        std::fs::rename(dir, &old).with_context(|| format!("{}: cannot replace", dir.display()))?;
        std::fs::rename(staged, dir).with_context(|| format!("{}: cannot move the channels in", dir.display()))?;
        let _ = std::fs::remove_dir_all(&old);
    } else {
        std::fs::rename(staged, dir).with_context(|| format!("{}: cannot move the channels in", dir.display()))?;
    }
    Ok(())
}

/// Run `epbr render`.
pub fn render(args: RenderArgs) -> Result<ExitCode> {
    if !crate::info::is_gltf(&args.scene) {
        usage_bail!(
            "{}: not a glTF scene (.gltf or .glb); channel folders are composited with `epbr composite`",
            args.scene.display()
        );
    }
    if !args.exposure.is_finite() {
        usage_bail!("--exposure {}: must be a finite number of stops", args.exposure);
    }
    if !(16..=16384).contains(&args.shadow_resolution) {
        usage_bail!("--shadow-resolution {}: must be 16–16384", args.shadow_resolution);
    }
    if let Some(n) = args.camera_probe.filter(|n| *n != 0 && !(16..=2048).contains(n)) {
        usage_bail!("--camera-probe {n}: must be 0 (none) or 16–2048");
    }
    if args.raster == Raster::Device {
        let conflict = [
            (args.channels.is_some(), "--channels"),
            (args.deferred, "--deferred"),
            (args.backend == Some(Backend::Cpu), "--backend cpu"),
            (args.camera_probe.is_some_and(|n| n > 0), "--camera-probe"),
        ];
        if let Some((_, what)) = conflict.iter().find(|(c, _)| *c) {
            usage_bail!("{what} needs --raster cpu (the device path writes the frame only, composites on the GPU and has no camera probe)");
        }
    }
    if args.bounce_rays > 64 {
        usage_bail!("--bounce-rays {}: must be 0–64", args.bounce_rays);
    }
    image_format(&args.output)?;
    let inputs = vec![output::normalized(&args.scene)];
    output::check_all(std::slice::from_ref(&args.output), &[], &inputs, args.force)?;
    if let Some(dir) = &args.channels {
        if dir.exists() && !dir.is_dir() {
            bail!("{}: exists and is not a folder", dir.display());
        }
        let occupied = dir.is_dir() && std::fs::read_dir(dir).map(|mut d| d.next().is_some()).unwrap_or(true);
        if occupied && !args.force {
            bail!("{}: exists and is not empty (use --force to replace it)", dir.display());
        }
        if !output::folder_of(dir).is_dir() {
            bail!("{}: its folder {} does not exist", dir.display(), output::folder_of(dir).display());
        }
    }
    if let Some(stats) = &args.stats {
        crate::batch::JsonLines::check("--stats", stats, &inputs, std::slice::from_ref(&args.output))?;
    }
    let (env, env_origin) = environment(args.environment.as_deref(), args.max_pixels)?;
    let camera = match &args.camera {
        None => CameraChoice::First,
        Some(c) => c.parse::<usize>().map_or_else(|_| CameraChoice::Name(c.clone()), CameraChoice::Index),
    };
    let mut options = RenderOptions {
        camera,
        size: args.size,
        environment: env,
        environment_origin: env_origin,
        ..Default::default()
    };
    options.lighting.shadows.resolution = args.shadow_resolution;
    options.lighting.shadows.filter = args.shadow_filter;
    options.lighting.bounce.rays = args.bounce_rays;
    options.camera_probe = match args.camera_probe {
        Some(0) => None,
        n => Some(n.unwrap_or(64)),
    };
    let source = GltfSource::new(&args.scene, options);
    let load = LoadOptions { max_pixels: args.max_pixels, ..Default::default() };
    if args.raster == Raster::Device {
        return render_on_device(&args, &source, &load);
    }
    let rendered = source.render(&load).with_context(|| format!("rendering {}", args.scene.display()))?;
    for o in rendered.loaded.origins.iter().filter(|o| o.defaulted) {
        eprintln!("{}", o.origin);
    }
    output::remove_staging_on_signals();
    let settings = args.quality.settings();
    let precision = args.precision.unwrap_or(epbr_gpu::Precision::of_preset(args.quality));
    let composited = if args.deferred {
        let t = std::time::Instant::now();
        let image =
            epbr_core::render::deferred_baseline(&rendered.loaded.scene, &source.options.environment, &settings);
        let (width, height) = (rendered.loaded.scene.channels.width, rendered.loaded.scene.channels.height);
        let n = image.len();
        crate::run::Composited {
            layers: epbr_core::reference::Layers {
                image,
                diffuse: vec![Vec3::ZERO; n],
                specular: vec![Vec3::ZERO; n],
                transmission: vec![Vec3::ZERO; n],
            },
            stats: crate::batch::FrameStats::cpu(
                "deferred baseline (CPU)",
                width,
                height,
                t.elapsed().as_secs_f64() * 1e3,
            ),
        }
    } else {
        Engine::open(args.backend, settings, precision)?.composite(&rendered.loaded.scene, &args.scene, false)?
    };
    let scene = &rendered.loaded.scene;
    let (w, h) = (scene.channels.width, scene.channels.height);
    let staged_channels = match &args.channels {
        Some(dir) => {
            let staged = output::staging_name(dir);
            let _ = std::fs::remove_dir_all(&staged);
            let written = epbr_core::io::write_folder(&staged, &scene.camera, &scene.channels)
                .and_then(|()| scene.probe.as_ref().map_or(Ok(()), |p| epbr_core::io::write_probe(&staged, p)));
            if let Err(e) = written {
                let _ = std::fs::remove_dir_all(&staged);
                return Err(anyhow::Error::new(e).context(format!("{}: cannot write the channels", dir.display())));
            }
            Some((staged, dir.clone()))
        }
        None => None,
    };
    if let Err(e) = write_frame(&args, w, h, &composited.layers.image) {
        if let Some((staged, _)) = &staged_channels {
            let _ = std::fs::remove_dir_all(staged);
        }
        return Err(e);
    }
    if let Some((staged, dir)) = &staged_channels {
        commit_folder(staged, dir)?;
        eprintln!("wrote {} (channels)", dir.display());
    }
    if let Some(path) = &args.stats {
        let render_ms = serde_json::Value::Object(
            rendered.stages.iter().map(|(k, v)| (k.to_string(), serde_json::json!(v))).collect(),
        );
        let extra = [("shadow_map_bytes", rendered.shadow_bytes.into())];
        append_stats(path, &composited.stats, &args, &rendered.camera_name, render_ms, extra)?;
    }
    let stages: Vec<String> = rendered.stages.iter().map(|(k, v)| format!("{k} {v:.0} ms")).collect();
    eprintln!(
        "wrote {} ({w}x{h}, camera '{}'; {}; composite {:.0} ms on {})",
        args.output.display(),
        rendered.camera_name,
        stages.join(", "),
        composited.stats.frame_ms,
        composited.stats.adapter
    );
    Ok(ExitCode::SUCCESS)
}

/// Append one `--stats` line: the frame's figures with the scene, the camera, the render's
/// stages (`render_ms`) and `extra`.
fn append_stats<const N: usize>(
    path: &Path,
    stats: &crate::batch::FrameStats,
    args: &RenderArgs,
    camera: &str,
    render_ms: serde_json::Value,
    extra: [(&str, serde_json::Value); N],
) -> Result<()> {
    let mut value = serde_json::to_value(stats)?;
    if let Some(obj) = value.as_object_mut() {
        obj.insert("scene".into(), args.scene.display().to_string().into());
        obj.insert("camera".into(), camera.into());
        obj.insert("render_ms".into(), render_ms);
        obj.extend(extra.into_iter().map(|(k, v)| (k.to_string(), v)));
    }
    crate::batch::JsonLines::open("--stats", path)?.append(&value)
}

/// Write the frame to `--output` (staged, then moved).
fn write_frame(args: &RenderArgs, w: usize, h: usize, image: &[Vec3]) -> Result<()> {
    let mut tx = Transaction::new(args.force);
    tx.write(&args.output, |tmp| write_image(&args.output, tmp, w, h, image, args.half, args.exposure))
        .and_then(|()| tx.commit())
}

/// `--raster device`: the scene uploaded to the GPU and one frame recorded by
/// `epbr_gpu::SceneRenderer` (G-buffer, shadow maps, lighting, composite in one encoder).
fn render_on_device(args: &RenderArgs, source: &GltfSource, load: &LoadOptions) -> Result<ExitCode> {
    let t = std::time::Instant::now();
    let scene = GltfScene::load(&args.scene).with_context(|| format!("rendering {}", args.scene.display()))?;
    let load_ms = t.elapsed().as_secs_f64() * 1e3;
    let (camera, framed) = source.pick_camera(&scene).with_context(|| format!("rendering {}", args.scene.display()))?;
    let (w, h) = source.options.size.unwrap_or_else(|| epbr_core::render::default_size(&camera));
    let pixels = w as u64 * h as u64;
    if pixels > load.max_pixels {
        bail!(
            "{}: a {w}x{h} frame has {pixels} pixels, more than --max-pixels {}",
            args.scene.display(),
            load.max_pixels
        );
    }
    if framed {
        eprintln!("{}: no camera in the file: a 45° view framing the scene's bounds, {w}x{h}", args.scene.display());
    }
    for note in &scene.notes {
        eprintln!("{}: {note}", args.scene.display());
    }
    let ctx = epbr_gpu::Context::headless().context("--raster device")?;
    let settings = args.quality.settings();
    let t = std::time::Instant::now();
    let cache = crate::run::pipeline_cache(&ctx);
    let mut renderer = epbr_gpu::SceneRenderer::with_pipeline_cache(
        &ctx.device,
        &ctx.queue,
        &scene,
        &source.options.environment,
        source.options.lighting,
        settings,
        cache.as_ref().map(|c| &c.cache),
    )
    .context("uploading the scene to the GPU")?;
    if let Some(p) = args.precision {
        renderer.compositor().set_precision(p).context("--precision")?;
    }
    let upload_ms = t.elapsed().as_secs_f64() * 1e3;
    let output = epbr_gpu::context::output_texture(&ctx, "epbr render frame", w as u32, h as u32);
    let t = std::time::Instant::now();
    let frame = ctx.checked(
        "render",
        (|| {
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            renderer.encode(&mut encoder, &camera, w as u32, h as u32, &output.create_view(&Default::default()))?;
            ctx.queue.submit([encoder.finish()]);
            ctx.device
                .poll(epbr_gpu::wgpu::PollType::wait_indefinitely())
                .map_err(|e| epbr_gpu::GpuError::DeviceLost(e.to_string()))?;
            Ok(())
        })(),
    );
    frame.with_context(|| format!("rendering {} on {}", args.scene.display(), ctx.adapter))?;
    let frame_ms = t.elapsed().as_secs_f64() * 1e3;
    let image = epbr_gpu::context::download(&ctx, &output).context("downloading the frame")?;
    if let Some(cache) = &cache {
        crate::run::save_pipeline_cache(cache);
    }
    output::remove_staging_on_signals();
    write_frame(args, w, h, &image)?;
    let gpu_bytes = renderer.allocated_bytes();
    if let Some(path) = &args.stats {
        let compositor = renderer.compositor();
        let passes: Vec<crate::batch::PassStats> =
            compositor.traffic().iter().map(|t| crate::batch::PassStats::of(t, None)).collect();
        let stats = crate::batch::FrameStats {
            adapter: ctx.adapter.clone(),
            width: w,
            height: h,
            frame_ms,
            frame_ms_from: "wall clock",
            gpu_bytes_peak: Some(gpu_bytes),
            compositor_bytes: Some(compositor.allocated_bytes()),
            compositor_memory: crate::batch::MemoryStats::of(&compositor.allocated_by_use()),
            precision: Some(format!("{:?}", compositor.precision())),
            f32_fallback: false,
            pre_exposure: Some(1.0),
            radiance_range: None,
            bytes_moved: passes.iter().map(|p| p.bytes_read + p.bytes_written).sum(),
            floor_bytes: compositor.traffic_floor(),
            passes,
        };
        let render_ms = serde_json::json!({ "load": load_ms, "upload and pipelines": upload_ms, "frame": frame_ms });
        append_stats(path, &stats, args, &camera.name, render_ms, [("raster", "device".into())])?;
    }
    eprintln!(
        "wrote {} ({w}x{h}, camera '{}'; load {load_ms:.0} ms, upload and pipelines {upload_ms:.0} ms, frame {frame_ms:.0} ms on {} (shadow maps, G-buffer, lighting, composite), {:.0} MB of GPU memory)",
        args.output.display(),
        camera.name,
        ctx.adapter,
        gpu_bytes as f64 / 1e6
    );
    Ok(ExitCode::SUCCESS)
}
