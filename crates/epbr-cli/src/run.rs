//! `epbr composite`.

use crate::edit::{self, Edit};
use crate::output::{self, Transaction};
use crate::usage::usage_bail;
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use epbr_core::bsdf::DiffuseModel;
use epbr_core::io::{write_multilayer_exr, write_png, write_png_bytes, write_rgb_exr, FolderSource, LayerPixels};
use epbr_core::reference::Layers;
use epbr_core::settings::{
    CoverageFill, Fresnel, HoleFill, KernelMode, KernelShape, Preset, SeparableProfile, TransmissionLobe,
};
use epbr_core::{ChannelSource, LoadOptions, LoadedScene, Settings};
use glam::Vec3;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Which implementation composites.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Backend {
    /// wgpu compute shaders (default).
    Gpu,
    /// The CPU reference (rayon).
    Cpu,
}

/// The compositing engine of one run: a GPU compositor reused across items, or the CPU.
pub enum Engine {
    /// GPU context and compositor.
    Gpu(Box<(epbr_gpu::Context, epbr_gpu::Compositor)>, Option<epbr_gpu::context::PipelineCacheFile>),
    /// CPU reference.
    Cpu(Settings),
}

/// The pipeline cache the CLI keeps in `epbr_gpu::context::default_cache_dir()`, unless
/// `EPBR_PIPELINE_CACHE=off` (or the device has none).
pub fn pipeline_cache(ctx: &epbr_gpu::Context) -> Option<epbr_gpu::context::PipelineCacheFile> {
    if std::env::var("EPBR_PIPELINE_CACHE").is_ok_and(|v| v == "off" || v == "0") {
        return None;
    }
    ctx.pipeline_cache(&epbr_gpu::context::default_cache_dir()?)
}

/// Save `cache` (a failure to write it only costs the next run its compile time: said, not
/// fatal).
pub fn save_pipeline_cache(cache: &epbr_gpu::context::PipelineCacheFile) {
    if let Err(e) = cache.save() {
        eprintln!("warning: {}: cannot save the pipeline cache: {e}", cache.path.display());
    }
}

impl Drop for Engine {
    fn drop(&mut self) {
        if let Engine::Gpu(_, Some(cache)) = self {
            save_pipeline_cache(cache);
        }
    }
}

impl Engine {
    /// Open the engine. Without an explicit `--backend`, a machine with no GPU adapter
    /// falls back to the CPU reference with a warning; `--backend gpu` makes it an error.
    pub fn open(backend: Option<Backend>, settings: Settings, precision: epbr_gpu::Precision) -> Result<Self> {
        // Both engines read the split-sum tables. The default ones are committed; others
        // take about as long to integrate as a device takes to open: integrate them
        // meanwhile (the table cache makes a caller that comes first wait for them, not
        // integrate them twice).
        if settings.lut != epbr_core::lut::LutSettings::default() {
            std::thread::spawn(move || epbr_core::lut::SplitSumLut::cached(settings.lut));
        }
        match backend.unwrap_or(Backend::Gpu) {
            Backend::Cpu => Ok(Engine::Cpu(settings)),
            Backend::Gpu => match epbr_gpu::Context::headless() {
                Ok(ctx) => {
                    let mut compositor =
                        epbr_gpu::Compositor::with_precision(&ctx.device, &ctx.queue, settings, precision)
                            .context("creating the GPU compositor")?;
                    let cache = pipeline_cache(&ctx);
                    compositor.set_pipeline_cache(cache.as_ref().map(|c| c.cache.clone()));
                    Ok(Engine::Gpu(Box::new((ctx, compositor)), cache))
                }
                Err(e) if backend.is_none() => {
                    eprintln!("warning: {e}; compositing on the CPU reference instead (--backend cpu to silence)");
                    Ok(Engine::Cpu(settings))
                }
                Err(e) => Err(anyhow::Error::new(e).context("--backend gpu")),
            },
        }
    }

    /// Composite a scene (on the GPU, its layers only when `layers`). On the GPU a frame
    /// wider than the compositor's f16 layers hold is composited with f32 layers, and that
    /// is said once on stderr (naming `input`).
    pub fn composite(&mut self, scene: &epbr_core::Scene, input: &Path, layers: bool) -> Result<Composited> {
        let (width, height) = (scene.channels.width, scene.channels.height);
        match self {
            Engine::Cpu(settings) => {
                let t = std::time::Instant::now();
                let layers = epbr_core::reference::composite_scene(scene, settings)?.layers;
                let stats =
                    crate::batch::FrameStats::cpu("CPU reference", width, height, t.elapsed().as_secs_f64() * 1e3);
                Ok(Composited { layers, stats })
            }
            Engine::Gpu(b, _) => {
                let (ctx, compositor) = &mut **b;
                let out = if layers {
                    epbr_gpu::context::composite_with(ctx, compositor, scene)?
                } else {
                    epbr_gpu::context::composite_image_with(ctx, compositor, scene)?
                };
                let fallback = out.precision != compositor.precision();
                if fallback {
                    eprintln!(
                        "{}: {}; this frame used {:?} instead of {:?}",
                        input.display(),
                        crate::info::describe_range(&out.range),
                        out.precision,
                        compositor.precision()
                    );
                }
                // Timestamps time passes on hardware adapters only.
                let timed = !ctx.software && !out.timings.is_empty();
                let passes: Vec<crate::batch::PassStats> = out
                    .traffic
                    .iter()
                    .enumerate()
                    .map(|(k, t)| crate::batch::PassStats::of(t, out.timings.get(k).filter(|_| timed).map(|p| p.ms)))
                    .collect();
                let stats = crate::batch::FrameStats {
                    adapter: ctx.adapter.clone(),
                    width,
                    height,
                    frame_ms: if timed { out.timings.iter().map(|p| p.ms).sum() } else { out.wall_ms },
                    frame_ms_from: if timed { "gpu timestamps" } else { "wall clock" },
                    gpu_bytes_peak: Some(out.gpu_bytes),
                    compositor_bytes: Some(out.compositor_bytes),
                    compositor_memory: crate::batch::MemoryStats::of(&out.compositor_memory),
                    precision: Some(format!("{:?}", out.precision)),
                    f32_fallback: fallback,
                    pre_exposure: Some(out.pre_exposure),
                    radiance_range: Some(out.range),
                    bytes_moved: passes.iter().map(|p| p.bytes_read + p.bytes_written).sum(),
                    floor_bytes: out.traffic_floor,
                    passes,
                };
                Ok(Composited { layers: out.layers, stats })
            }
        }
    }

    /// Name for messages.
    pub fn describe(&self) -> String {
        match self {
            Engine::Cpu(_) => "CPU reference".into(),
            Engine::Gpu(b, _) => format!("GPU: {}", b.0.adapter),
        }
    }
}

/// One composited frame.
pub struct Composited {
    /// Image and layers, in the scene's units.
    pub layers: Layers,
    /// What it cost (`--stats`; the log takes its precision and pre-exposure).
    pub stats: crate::batch::FrameStats,
}

/// Output format when OUT is a folder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// OpenEXR, linear float.
    Exr,
    /// 8-bit sRGB PNG.
    Png,
}

/// How `epbr composite` and `epbr info` read their inputs.
#[derive(Args, Debug)]
pub struct LoadArgs {
    /// Refuse images larger than this many pixels, and files holding more than 16 values a
    /// pixel at that size (checked from the headers, before decoding).
    #[arg(long, default_value_t = 1 << 26)]
    pub max_pixels: u64,
    /// Refuse NaN/Inf and out-of-range input instead of sanitizing it (folders and
    /// multi-layer EXRs).
    #[arg(long)]
    pub strict: bool,
    /// The camera file (default: camera.json beside the channels: in the folder, or beside
    /// the multi-layer EXR). Blender's tools/blender/epbr_passes.py writes one.
    #[arg(long, value_name = "FILE")]
    pub camera: Option<PathBuf>,
    /// The Blender view layer of a multilayer EXR to read (default: the one holding the
    /// ePBR passes; a file with two is refused).
    #[arg(long, value_name = "NAME")]
    pub view_layer: Option<String>,
}

impl LoadArgs {
    /// The loader's options.
    pub fn options(&self) -> LoadOptions {
        LoadOptions {
            max_pixels: self.max_pixels,
            strict: self.strict,
            camera: self.camera.clone(),
            view_layer: self.view_layer.clone(),
        }
    }
}

/// Arguments of `epbr composite`.
#[derive(Args, Debug)]
#[command(after_help = "Examples:
  epbr composite assets/shopfront -o shopfront.png
  epbr composite scene/ -o out.exr --half --layers layers/
  epbr composite scene/ -o rough.exr --set roughness=0.4 --mask glass_mask.png
  epbr composite scenes/* -o renders/ --format png --quality draft
  epbr composite --manifest frames.txt -o renders/ --shard auto --skip-existing --log shard.jsonl

Exit codes: 0 success, 1 an item failed (message names the file), 2 usage error.")]
pub struct CompositeArgs {
    /// Channel folders (or multi-layer EXR files).
    #[arg(required_unless_present = "manifest")]
    pub inputs: Vec<PathBuf>,
    /// Output file for one input (.exr or .png), output folder for several (created for a
    /// manifest).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Read the inputs from FILE: one channel folder or multi-layer EXR per line, optionally
    /// a TAB and the output's path inside OUT; `#` starts a comment line; relative inputs are
    /// relative to FILE. Outputs without a name take the input's name and the --format
    /// extension; two entries with one output are refused before any work.
    #[arg(long, value_name = "FILE", conflicts_with = "inputs")]
    pub manifest: Option<PathBuf>,
    /// Composite only this process's part of the manifest: I/N (0 ≤ I < N; entry k, counted
    /// from 0 in manifest order, belongs to shard k mod N), or auto: from a Slurm job array
    /// (SLURM_ARRAY_TASK_ID with SLURM_ARRAY_TASK_COUNT or _MIN/_MAX) or a Kubernetes Indexed
    /// Job (JOB_COMPLETION_INDEX with EPBR_SHARD_COUNT).
    #[arg(long, value_name = "I/N|auto")]
    pub shard: Option<String>,
    /// Leave an item whose outputs all exist as it is (a rerun or requeued task resumes;
    /// outputs are written atomically, so one that exists is complete).
    #[arg(long, conflicts_with = "force")]
    pub skip_existing: bool,
    /// Append one JSON line per item to FILE: input, output, status (done, skipped,
    /// failed), error, milliseconds per stage, the GPU's precision and pre-exposure.
    #[arg(long, value_name = "FILE.jsonl")]
    pub log: Option<PathBuf>,
    /// Append one JSON object per composited frame to FILE (one line each): adapter, size,
    /// frame_ms, gpu_bytes_peak, compositor_bytes and its split by use, precision,
    /// pre-exposure, radiance range, and per pass name, ms, invocations, bytes read and
    /// written (the compulsory-traffic model), with the frame's traffic floor.
    #[arg(long, value_name = "FILE.json")]
    pub stats: Option<PathBuf>,
    /// Frames decoded ahead on a worker thread while the device composites, with a writer
    /// thread encoding the results (0: decode, composite and write one after another).
    /// Each costs one decoded frame's memory.
    #[arg(long, default_value_t = 2, value_name = "N")]
    pub prefetch: usize,
    /// Backend: gpu (default; falls back to cpu with a warning when no adapter exists
    /// unless given explicitly) or cpu (the reference).
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
    /// Precision of GPU intermediate layers (default: the preset's). f16 layers hold 26
    /// stops after pre-exposure; a wider frame is composited with f32 layers, said on
    /// stderr.
    #[arg(long, value_enum)]
    pub precision: Option<epbr_gpu::Precision>,
    /// Settings preset; individual knobs below override it.
    #[arg(long, value_enum, default_value_t = Preset::Balanced)]
    pub quality: Preset,
    /// Taps per side of each separable blur pass (1–256).
    #[arg(long)]
    pub taps: Option<u32>,
    /// Maximum SSRT march steps (1–1024).
    #[arg(long)]
    pub ssrt_steps: Option<u32>,
    /// Use the exact 2D kernel instead of the separable pair.
    #[arg(long)]
    pub exact_kernel: bool,
    /// Fill the parts of glossy surfaces hidden by nearer objects before the blur
    /// (pull-push; costs log2(size) small passes, one full-resolution pass and 2
    /// full-resolution RGBA32F images).
    #[arg(long, value_enum)]
    pub hole_fill: Option<HoleFill>,
    /// What fills lobe parts with no data (off the frame, behind a nearer object): the
    /// visible part renormalized, E, their mix weighted by the lobe's width, or that mix
    /// with the visible part at its square-root mean, so that a small bright source is not
    /// extrapolated (8 B/px more; the default, `--preset draft` takes the mix).
    #[arg(long, value_enum)]
    pub coverage_fill: Option<CoverageFill>,
    /// Kernel profile.
    #[arg(long, value_enum)]
    pub kernel_shape: Option<KernelShape>,
    /// The separable core's 1D profile: the GGX marginal narrowed by √π/2 so that a small
    /// source's peak comes out at the 2D lobe's (the default; edges 11 % sharper), or the
    /// marginal itself (no cost either way).
    #[arg(long, value_enum)]
    pub separable_profile: Option<SeparableProfile>,
    /// Diffuse model.
    #[arg(long, value_enum)]
    pub diffuse: Option<DiffuseModel>,
    /// Dielectric Fresnel reflectance: the exact interface at index 1.5 (the default) or
    /// Schlick's approximation (no cost either way).
    #[arg(long, value_enum)]
    pub fresnel: Option<Fresnel>,
    /// Transmission lobe model.
    #[arg(long, value_enum)]
    pub transmission_lobe: Option<TransmissionLobe>,
    /// Constant environment radiance for rays leaving the screen (without a probe) and
    /// for empty pixels without a background: R,G,B.
    #[arg(long, value_parser = parse_rgb, allow_hyphen_values = true)]
    pub environment: Option<Vec3>,
    /// Light bounces through the traced mirror (1–8; default 2): each further bounce
    /// re-gathers the previous composite at the traced hits.
    #[arg(long)]
    pub bounces: Option<u32>,
    /// Steps of the parallax march through the probe's distance map (0–1024; 0 = probe
    /// at infinity; default 64).
    #[arg(long)]
    pub probe_steps: Option<u32>,
    /// GGX-prefiltered probe levels for the lobe parts the screen has no data for (1–16;
    /// 1 = off, the default).
    #[arg(long)]
    pub prefilter_levels: Option<u32>,
    /// Ignore the folder's radiance probe (environment.*).
    #[arg(long)]
    pub no_probe: bool,
    /// Write EXR as half floats.
    #[arg(long)]
    pub half: bool,
    /// PNG exposure in stops (pixel × 2^EV before sRGB).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub exposure: f32,
    /// Output format when OUT is a folder.
    #[arg(long, value_enum, default_value_t = Format::Exr)]
    pub format: Format,
    /// Also write the layers: to a folder (diffuse/specular/transmission EXRs and a PNG
    /// contact sheet), or, for a path ending in .exr, one multi-layer EXR with the layers
    /// diffuse, specular, transmission, emission, background (what pixels without a
    /// surface show) and composite, their sum, as Blender's compositor and Nuke show passes.
    #[arg(long, value_name = "DIR|FILE.exr")]
    pub layers: Option<PathBuf>,
    /// Set a material channel: roughness=0.2, transparency=1, albedo=1,0.5,0 (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
    /// Scale a material channel: roughness=0.5 (repeatable).
    #[arg(long = "scale", value_name = "NAME=FACTOR")]
    pub scale: Vec<String>,
    /// Limit edits to a mask image (grey levels are weights), same size as the scene.
    #[arg(long)]
    pub mask: Option<PathBuf>,
    /// How inputs are read.
    #[command(flatten)]
    pub load: LoadArgs,
    /// Overwrite existing outputs (regular files only, never an input).
    #[arg(long)]
    pub force: bool,
}

fn parse_rgb(s: &str) -> Result<Vec3, String> {
    let v: Vec<f32> =
        s.split(',').map(|p| p.trim().parse::<f32>().map_err(|e| format!("'{p}': {e}"))).collect::<Result<_, _>>()?;
    let rgb = match v.as_slice() {
        [x] => Vec3::splat(*x),
        [r, g, b] => Vec3::new(*r, *g, *b),
        _ => return Err("give one value or R,G,B".into()),
    };
    if !rgb.is_finite() || rgb.min_element() < 0.0 || rgb.max_element() > epbr_core::sanitize::RADIANCE_MAX {
        return Err(format!("radiance must be finite and in [0, {}]", epbr_core::sanitize::RADIANCE_MAX));
    }
    Ok(rgb)
}

impl CompositeArgs {
    /// The settings: preset, then individual knobs.
    pub fn settings(&self) -> Result<Settings> {
        let mut s = self.quality.settings();
        if let Some(t) = self.taps {
            s.taps = t;
        }
        if let Some(n) = self.ssrt_steps {
            s.ssrt.max_steps = n;
        }
        if self.exact_kernel {
            s.kernel_mode = KernelMode::Exact2d;
        }
        if let Some(f) = self.hole_fill {
            s.hole_fill = f;
        }
        if let Some(f) = self.coverage_fill {
            s.coverage_fill = f;
        }
        if let Some(f) = self.fresnel {
            s.fresnel = f;
        }
        if let Some(k) = self.kernel_shape {
            s.kernel_shape = k;
        }
        if let Some(p) = self.separable_profile {
            s.separable_profile = p;
        }
        if let Some(d) = self.diffuse {
            s.diffuse = d;
        }
        if let Some(l) = self.transmission_lobe {
            s.transmission_lobe = l;
        }
        if let Some(e) = self.environment {
            s.environment = e;
            s.ssrt.miss = epbr_core::settings::MissFallback::Environment;
        }
        if let Some(b) = self.bounces {
            s.ssrt.bounces = b;
        }
        if let Some(n) = self.probe_steps {
            s.probe.march_steps = n;
        }
        if let Some(n) = self.prefilter_levels {
            s.probe.prefilter_levels = n;
        }
        if let Err(e) = s.validate() {
            usage_bail!("{e}");
        }
        Ok(s)
    }

    fn edits(&self) -> Result<Vec<Edit>> {
        let mut edits = Vec::new();
        for s in &self.set {
            let (n, v) = edit::parse_assignment(s, false).context("--set")?;
            edits.push(Edit::Set(n, v));
        }
        for s in &self.scale {
            let (n, v) = edit::parse_assignment(s, true).context("--scale")?;
            edits.push(Edit::Scale(n, v));
        }
        Ok(edits)
    }
}

/// Load one input, reporting what was defaulted on stderr.
pub fn load(input: &Path, options: &LoadOptions, quiet: bool) -> Result<LoadedScene> {
    if crate::info::is_gltf(input) {
        bail!(
            "{}: a glTF scene: `epbr render {}` rasterizes, lights and composites it (composite takes channel folders and multilayer EXRs)",
            input.display(),
            input.display()
        );
    }
    let loaded = FolderSource::new(input).load(options).with_context(|| format!("reading {}", input.display()))?;
    if !quiet {
        for o in loaded.origins.iter().filter(|o| o.defaulted) {
            eprintln!("{}: {}", input.display(), o.origin);
        }
        for (name, n) in &loaded.sanitized.non_finite {
            eprintln!("{}: {name}: {n} NaN/Inf values sanitized (see --strict)", input.display());
        }
        for (name, n) in &loaded.sanitized.out_of_range {
            eprintln!(
                "{}: {name}: {n} values outside the channel's range clamped into it (see --strict)",
                input.display()
            );
        }
    }
    Ok(loaded)
}

/// An image's format, from its target's extension (`.exr` or `.png`).
pub(crate) fn image_format(path: &Path) -> Result<Format> {
    match path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).as_deref() {
        Some("png") => Ok(Format::Png),
        Some("exr") => Ok(Format::Exr),
        _ => usage_bail!("{}: output must end in .exr or .png", path.display()),
    }
}

/// Pixels as `--half` writes them: values above f16's largest finite (65504) become
/// 65504, and how many were is said on stderr (never +Inf in the file).
pub(crate) fn for_half<'a>(px: &'a [Vec3], what: &Path, half: bool) -> std::borrow::Cow<'a, [Vec3]> {
    let over =
        px.iter().map(|p| p.to_array().iter().filter(|c| **c > epbr_core::exposure::F16_MAX).count()).sum::<usize>();
    if !half || over == 0 {
        return std::borrow::Cow::Borrowed(px);
    }
    eprintln!("{}: {over} values above 65504 written as 65504 (f16's largest finite; --half)", what.display());
    std::borrow::Cow::Owned(px.iter().map(|p| p.min(Vec3::splat(epbr_core::exposure::F16_MAX))).collect())
}

/// Write an image to `tmp` in the format of its target `path`.
pub(crate) fn write_image(
    path: &Path,
    tmp: &Path,
    w: usize,
    h: usize,
    px: &[Vec3],
    half: bool,
    exposure: f32,
) -> Result<()> {
    match image_format(path)? {
        Format::Png => write_png(tmp, w, h, px, exposure)?,
        Format::Exr => write_rgb_exr(tmp, w, h, &for_half(px, path, half), half)?,
    }
    Ok(())
}

/// The layer files `--layers` writes for an item named `name` (its output's path inside
/// OUT without the extension: the input's name in a batch).
pub(crate) fn layer_outputs(name: &Path, args: &CompositeArgs) -> Vec<PathBuf> {
    match &args.layers {
        Some(file) if is_exr(file) => vec![file.to_path_buf()],
        Some(dir) => {
            let base = dir.join(name);
            let with = |suffix: &str| {
                let mut s = base.clone().into_os_string();
                s.push(suffix);
                PathBuf::from(s)
            };
            let mut v: Vec<PathBuf> = LAYER_FILES.iter().map(|layer| with(&format!("_{layer}.exr"))).collect();
            v.push(with("_contact_sheet.png"));
            v
        }
        None => Vec::new(),
    }
}

/// The per-layer EXRs of `--layers DIR`.
const LAYER_FILES: [&str; 3] = ["diffuse", "specular", "transmission"];

fn is_exr(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("exr"))
}

/// Load one input and apply the run's probe choice and material edits.
pub(crate) fn prepare(input: &Path, args: &CompositeArgs, edits: &[Edit], quiet: bool) -> Result<LoadedScene> {
    let mut loaded = load(input, &args.load.options(), quiet)?;
    if args.no_probe {
        loaded.scene.probe = None;
    } else if let (Some(env), true) =
        (args.environment, loaded.origins.iter().any(|o| o.channel == "environment" && o.defaulted))
    {
        // A probe built from the sky pixels: the constant environment fills what the frame
        // does not show.
        let mut plain = loaded.scene.clone();
        plain.probe = None;
        loaded.scene.probe = epbr_core::scene::sky_probe(&plain, Some(env));
    }
    let (w, h) = (loaded.scene.channels.width, loaded.scene.channels.height);
    if !edits.is_empty() {
        let mask = match &args.mask {
            Some(m) => Some(edit::load_mask(m, w, h)?),
            None => None,
        };
        edit::apply(&mut loaded.scene.channels, edits, mask.as_deref());
    }
    Ok(loaded)
}

/// Write one item's image `out` and its `layer_files` (as [`layer_outputs`] names them), all
/// or nothing.
pub(crate) fn write_outputs(
    out: &Path,
    layer_files: &[PathBuf],
    loaded: &LoadedScene,
    layers: &Layers,
    args: &CompositeArgs,
) -> Result<()> {
    let (w, h) = (loaded.scene.channels.width, loaded.scene.channels.height);
    // Every output is staged, then all are committed: a failure leaves none of them.
    let mut tx = Transaction::new(args.force);
    tx.write(out, |tmp| write_image(out, tmp, w, h, &layers.image, args.half, args.exposure))?;
    match &args.layers {
        Some(file) if is_exr(file) => {
            let c = &loaded.scene.channels;
            let coverage = |i: usize| c.coverage.as_ref().map_or(1.0, |v| v[i]);
            let emission: Vec<Vec3> =
                (0..c.len()).map(|i| c.emission.as_ref().map_or(Vec3::ZERO, |e| e[i]) * coverage(i)).collect();
            // What shows where no surface is (the sky, and its share of partly covered
            // pixels), so that the layers sum to the composite.
            let background: Vec<Vec3> = (0..c.len())
                .map(|i| {
                    if !c.is_surface(i) {
                        return layers.image[i];
                    }
                    let surface = layers.diffuse[i] + layers.specular[i] + layers.transmission[i] + emission[i];
                    (layers.image[i] - surface).max(Vec3::ZERO)
                })
                .collect();
            let half = |px| for_half(px, file, args.half);
            let (d, s, t, e, b, i) = (
                half(&layers.diffuse),
                half(&layers.specular),
                half(&layers.transmission),
                half(&emission),
                half(&background),
                half(&layers.image),
            );
            let passes = [
                ("diffuse", LayerPixels::Rgb(&d)),
                ("specular", LayerPixels::Rgb(&s)),
                ("transmission", LayerPixels::Rgb(&t)),
                ("emission", LayerPixels::Rgb(&e)),
                ("background", LayerPixels::Rgb(&b)),
                ("composite", LayerPixels::Rgb(&i)),
            ];
            tx.write(file, |tmp| {
                write_multilayer_exr(tmp, w, h, &passes, args.half)
                    .with_context(|| format!("{}: cannot write the layers", file.display()))
            })?;
        }
        Some(dir) => write_layers(&mut tx, dir, layer_files, loaded, layers, args)?,
        None => {}
    }
    tx.commit()
}

/// The name an input's outputs take: a folder's whole name (`hall.v1` stays `hall.v1`),
/// a file's stem.
pub(crate) fn stem(input: &Path) -> String {
    let name = if input.is_dir() { input.file_name() } else { input.file_stem() };
    name.map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "scene".into())
}

/// Layers as EXR plus a PNG contact sheet of inputs and layers.
fn write_layers(
    tx: &mut Transaction,
    dir: &Path,
    paths: &[PathBuf],
    loaded: &LoadedScene,
    layers: &Layers,
    args: &CompositeArgs,
) -> Result<()> {
    tx.folder(dir)?;
    for sub in paths.iter().map(|p| crate::output::folder_of(p)).filter(|f| f != dir) {
        tx.folder(&sub)?;
    }
    let c = &loaded.scene.channels;
    let (w, h) = (c.width, c.height);
    for (path, px) in paths.iter().zip([&layers.diffuse, &layers.specular, &layers.transmission]) {
        tx.write(path, |tmp| Ok(write_rgb_exr(tmp, w, h, &for_half(px, path, args.half), args.half)?))?;
    }
    let k = epbr_core::metrics::tonemap_scale(&layers.image);
    let grey = |v: &[f32]| v.iter().map(|x| Vec3::splat(*x)).collect::<Vec<_>>();
    let normal_vis: Vec<Vec3> = c.normal.iter().map(|n| *n * 0.5 + Vec3::splat(0.5)).collect();
    let mut tiles: Vec<(&str, Vec<Vec3>, f32)> = vec![
        ("albedo", c.albedo.clone(), 1.0),
        ("normal (camera)", normal_vis, 1.0),
        ("roughness", grey(&c.roughness), 1.0),
        ("metallic", grey(&c.metallic), 1.0),
        ("transparency", grey(&c.transparency), 1.0),
        ("irradiance", c.irradiance.clone(), k),
    ];
    if let Some(m) = &c.mirror {
        tiles.push(("mirror", m.clone(), k));
    }
    if let Some(b) = &c.background {
        tiles.push(("background", b.clone(), k));
    }
    tiles.extend([
        ("diffuse layer", layers.diffuse.clone(), k),
        ("specular layer", layers.specular.clone(), k),
        ("transmission layer", layers.transmission.clone(), k),
        ("composite", layers.image.clone(), k),
    ]);
    let cols = 4;
    let rows = tiles.len().div_ceil(cols);
    let (sw, sh) = (cols * w, rows * h);
    let mut bytes = vec![0u8; sw * sh * 3];
    for (t, (_, px, scale)) in tiles.iter().enumerate() {
        let srgb = epbr_core::io::to_srgb8(px, *scale);
        let (ox, oy) = ((t % cols) * w, (t / cols) * h);
        for j in 0..h {
            let dst = ((oy + j) * sw + ox) * 3;
            bytes[dst..dst + w * 3].copy_from_slice(&srgb[j * w * 3..(j + 1) * w * 3]);
        }
    }
    label_tiles(&mut bytes, (sw, sh), (w, h), cols, tiles.iter().map(|t| t.0));
    let sheet = &paths[LAYER_FILES.len()];
    tx.write(sheet, |tmp| Ok(write_png_bytes(tmp, sw, sh, bytes)?))
}

/// Write each tile's name in its top-left corner (white on a dark box). Labels are
/// skipped on tiles too small to hold them.
fn label_tiles<'a>(
    bytes: &mut [u8],
    sheet: (usize, usize),
    tile: (usize, usize),
    cols: usize,
    names: impl Iterator<Item = &'a str>,
) {
    use ab_glyph::{point, Font, FontRef, PxScale, ScaleFont};
    if tile.0 < 64 || tile.1 < 24 {
        return;
    }
    let Ok(font) = FontRef::try_from_slice(dejavu::sans::regular()) else { return };
    let size = (tile.1 / 16).clamp(10, 18);
    let scale = PxScale::from(size as f32);
    let scaled = font.as_scaled(scale);
    for (t, name) in names.enumerate() {
        let (x0, y0) = ((t % cols) * tile.0, (t / cols) * tile.1);
        let width = (name.chars().count() * size * 6 / 10 + 8).min(tile.0);
        let (x1, y1) = ((x0 + width).min(sheet.0), (y0 + size + 6).min(sheet.1));
        for y in y0..y1 {
            for v in &mut bytes[(y * sheet.0 + x0) * 3..(y * sheet.0 + x1) * 3] {
                *v = (f32::from(*v) * 0.4).round() as u8;
            }
        }
        let mut caret = x0 as f32 + 4.0;
        let baseline = y0 as f32 + 3.0 + scaled.ascent();
        for ch in name.chars() {
            let id = scaled.glyph_id(ch);
            let glyph = id.with_scale_and_position(scale, point(caret, baseline));
            caret += scaled.h_advance(id);
            let Some(outline) = font.outline_glyph(glyph) else { continue };
            let bounds = outline.px_bounds();
            outline.draw(|gx, gy, coverage| {
                let (x, y) = (bounds.min.x as i64 + i64::from(gx), bounds.min.y as i64 + i64::from(gy));
                if x < x0 as i64 || x >= x1 as i64 || y < y0 as i64 || y >= y1 as i64 {
                    return;
                }
                let at = (y as usize * sheet.0 + x as usize) * 3;
                for v in &mut bytes[at..at + 3] {
                    *v = (f32::from(*v) + (255.0 - f32::from(*v)) * coverage.clamp(0.0, 1.0)).round() as u8;
                }
            });
        }
    }
}

/// Run `epbr composite`.
pub fn composite(args: CompositeArgs) -> Result<ExitCode> {
    let settings = args.settings()?;
    let edits = args.edits()?;
    if args.mask.is_some() && edits.is_empty() {
        usage_bail!("--mask limits --set/--scale edits, but none was given");
    }
    if !args.exposure.is_finite() {
        usage_bail!("--exposure {}: must be a finite number of stops", args.exposure);
    }
    let layers_file =
        args.layers.as_ref().is_some_and(|l| l.extension().is_some_and(|e| e.eq_ignore_ascii_case("exr")));
    if layers_file && args.inputs.len() > 1 {
        usage_bail!("--layers FILE.exr takes one input; give a folder to --layers for several");
    }
    let precision = args.precision.unwrap_or(epbr_gpu::Precision::of_preset(args.quality));
    let ext = match args.format {
        Format::Exr => "exr",
        Format::Png => "png",
    };
    // A folder OUT (a manifest, several inputs, an existing folder, or a name ending in '/')
    // takes one image per input; else OUT is the one image.
    let to_folder = args.manifest.is_some()
        || args.inputs.len() > 1
        || args.output.is_dir()
        || args.output.as_os_str().to_string_lossy().ends_with(std::path::MAIN_SEPARATOR);
    if args.shard.is_some() && args.manifest.is_none() {
        usage_bail!("--shard splits a --manifest; give the inputs as a manifest");
    }
    let mut shard_said = None;
    let items: Vec<Item> = if let Some(manifest) = &args.manifest {
        if layers_file {
            usage_bail!("--layers FILE.exr takes one input; give a folder to --layers with --manifest");
        }
        let entries = crate::manifest::read(manifest, ext)?;
        let shard = match args.shard.as_deref() {
            None => None,
            Some("auto") => {
                let (shard, said) = crate::manifest::Shard::from_env(|k| std::env::var(k).ok())?;
                eprintln!("{}: {said}", manifest.display());
                shard_said = Some(format!("{}/{}", shard.index, shard.count));
                Some(shard)
            }
            Some(spec) => {
                let shard = crate::manifest::Shard::parse(spec)?;
                shard_said = Some(format!("{}/{}", shard.index, shard.count));
                Some(shard)
            }
        };
        let mine = entries.into_iter().filter(|e| shard.is_none_or(|s| s.contains(e.index)));
        let items: Vec<Item> = mine
            .map(|e| {
                let out = args.output.join(&e.output);
                let layers = layer_outputs(&e.output.with_extension(""), &args);
                Item::new(e.input, out, layers, args.skip_existing)
            })
            .collect();
        // Output folders are made before the checks (concurrent shards make them alike).
        for item in items.iter().filter(|i| !i.skip) {
            for file in std::iter::once(&item.out).chain(&item.layers) {
                let dir = output::folder_of(file);
                std::fs::create_dir_all(&dir)
                    .with_context(|| format!("{}: cannot create the folder", dir.display()))?;
            }
        }
        items
    } else if to_folder {
        if !args.output.is_dir() {
            bail!("{}: with several inputs OUT must be an existing folder", args.output.display());
        }
        args.inputs
            .iter()
            .map(|i| {
                let name = stem(i);
                let out = args.output.join(format!("{name}.{ext}"));
                Item::new(i.clone(), out, layer_outputs(Path::new(&name), &args), args.skip_existing)
            })
            .collect()
    } else {
        image_format(&args.output)?;
        let input = &args.inputs[0];
        let layers = layer_outputs(Path::new(&stem(input)), &args);
        vec![Item::new(input.clone(), args.output.clone(), layers, args.skip_existing)]
    };
    // Every output of the run is checked before a device is opened or an input read.
    let mut outputs = Vec::new();
    for item in items.iter().filter(|i| !i.skip) {
        outputs.push(item.out.clone());
        outputs.extend(item.layers.iter().cloned());
    }
    let folders: Vec<PathBuf> = args.layers.iter().filter(|l| !is_exr(l)).cloned().collect();
    let all_inputs: Vec<PathBuf> = items.iter().map(|i| i.input.clone()).collect();
    let mut inputs = output::input_files(&all_inputs, args.load.camera.as_deref());
    inputs.extend(args.manifest.iter().map(|m| output::normalized(m)));
    use crate::batch::JsonLines;
    for (flag, path) in [("--log", &args.log), ("--stats", &args.stats)] {
        if let Some(path) = path {
            JsonLines::check(flag, path, &inputs, &outputs)?;
        }
    }
    if args.log.is_some() && args.log == args.stats {
        usage_bail!("--log and --stats name one file; give each its own");
    }
    output::check_all(&outputs, &folders, &inputs, args.force)?;
    let files = crate::batch::Files {
        log: args.log.as_deref().map(|p| JsonLines::open("--log", p)).transpose()?,
        stats: args.stats.as_deref().map(|p| JsonLines::open("--stats", p)).transpose()?,
        shard: shard_said.clone(),
    };
    output::remove_staging_on_signals();
    let open = || Engine::open(args.backend, settings, precision);
    let (summary, engine) = crate::batch::run(&items, &args, open, &edits, files, !to_folder)?;
    if !to_folder {
        match summary.failed.into_iter().next() {
            Some(e) => return Err(e),
            None if summary.skipped > 0 => eprintln!("{}: exists, skipped (--skip-existing)", args.output.display()),
            None => eprintln!("wrote {}", args.output.display()),
        }
        return Ok(ExitCode::SUCCESS);
    }
    let place = match &shard_said {
        Some(s) => format!("{} (shard {s})", args.output.display()),
        None => args.output.display().to_string(),
    };
    eprintln!(
        "{} of {} composited into {place} ({}); {} skipped, {} failed",
        summary.done,
        items.len(),
        engine.describe(),
        summary.skipped,
        summary.failed.len()
    );
    if summary.done > 0 {
        eprintln!("{}", summary.throughput());
    }
    Ok(if summary.failed.is_empty() { ExitCode::SUCCESS } else { ExitCode::from(1) })
}

/// One input of a run and the outputs it makes.
pub struct Item {
    /// The channel folder or multi-layer EXR.
    pub input: PathBuf,
    /// The image.
    pub out: PathBuf,
    /// The layer files (`--layers`).
    pub layers: Vec<PathBuf>,
    /// `--skip-existing` and every output exists: not redone.
    pub skip: bool,
}

impl Item {
    fn new(input: PathBuf, out: PathBuf, layers: Vec<PathBuf>, skip_existing: bool) -> Self {
        let skip = skip_existing && out.is_file() && layers.iter().all(|l| l.is_file());
        Self { input, out, layers, skip }
    }
}
