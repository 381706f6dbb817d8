//! `epbr-bench`: the speed–accuracy trade study.
//!
//! For every preset and a sweep of each knob it measures time (GPU timestamps per pass,
//! wall time per frame: median of repeated runs after a warm-up) and error against the
//! exact CPU reference (approximation error) and against the path-traced `beauty.exr`
//! (model error), draws the Pareto front, measures cost scaling with resolution, compares
//! separable and exact kernels per roughness band, relates the error to Mitsuba's
//! samples per pixel, and summarizes the stability matrix.

use crate::Backend;
use anyhow::{bail, Context as _, Result};
use clap::Parser;
use epbr_core::io::{read_rgb_exr, FolderSource};
use epbr_core::metrics::{flip_tonemapped, psnr, tonemap, tonemap_scale};
use epbr_core::settings::{KernelMode, KernelShape, Preset};
use epbr_core::{ChannelSource, LoadOptions, Scene, Settings};
use epbr_gpu::Precision;
use glam::Vec3;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `epbr-bench`.
#[derive(Parser, Debug)]
#[command(
    name = "epbr-bench",
    version,
    about = "Measure the speed–accuracy trade of epbr: presets, knob sweeps, scaling, stability."
)]
#[command(after_help = "Examples:
  epbr-bench --quick -o report/
  epbr-bench --scenes ../shared/scenes -o docs/bench/cpu-lavapipe

Writes REPORT_DIR/report.md, report.json and pareto.png.")]
pub struct BenchArgs {
    /// A reduced study that ends within two minutes on two CPU cores.
    #[arg(long)]
    pub quick: bool,
    /// Folder of scene folders with `beauty.exr` (default ../shared/scenes, else assets/).
    #[arg(long)]
    pub scenes: Option<PathBuf>,
    /// Report folder (created).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Backend: gpu (default, falls back to cpu) or cpu.
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
    /// Timed runs per measurement (after one warm-up).
    #[arg(long)]
    pub repeats: Option<usize>,
    /// Megapixels of the cost-scaling study (default 0.25 1 2 8; quick 0.25 1); 2 and 8
    /// are run as 1920×1080 and 3840×2160.
    #[arg(long, num_args = 1..)]
    pub megapixels: Vec<f32>,
}

struct SceneData {
    name: String,
    scene: Scene,
    beauty: Option<Vec<Vec3>>,
    halves: Option<(Vec<Vec3>, Vec<Vec3>)>,
    render: Option<(f64, f64)>,
}

#[derive(Clone)]
struct Variant {
    label: String,
    knob: &'static str,
    settings: Settings,
    precision: Precision,
    /// Composite without the mirror channel (SSRT and the fallback chain).
    traced: bool,
    /// What the traced variant keeps of the scene's radiance probe.
    probe: ProbeUse,
}

/// The radiance probe in a traced variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ProbeUse {
    /// As the scene has it (parallax-corrected where it has a distance map).
    Keep,
    /// Without its distance map: at infinity.
    AtInfinity,
    /// Without a probe: misses return the irradiance.
    Drop,
}

impl ProbeUse {
    fn apply(self, scene: &mut Scene) {
        match self {
            ProbeUse::Keep => {}
            ProbeUse::AtInfinity => {
                if let Some(p) = scene.probe.as_mut() {
                    p.distance = None;
                }
            }
            ProbeUse::Drop => scene.probe = None,
        }
    }
}

/// One variant on one scene.
#[derive(Clone, Debug, Serialize)]
struct Measurement {
    variant: String,
    knob: &'static str,
    traced: bool,
    scene: String,
    wall_ms: f64,
    gpu_ms: Option<f64>,
    /// Standard error of the reported time (GPU where timed, else wall), ms.
    ms_se: f64,
    passes: Vec<(String, f64)>,
    psnr_vs_reference: f64,
    psnr_vs_beauty: Option<f64>,
    flip_mean: Option<f32>,
    flip_p95: Option<f32>,
}

/// Per-variant means over scenes.
#[derive(Clone, Debug, Serialize)]
struct Summary {
    variant: String,
    knob: &'static str,
    traced: bool,
    ms: f64,
    /// Standard error of `ms` (the mean over scenes of per-scene medians), ms.
    ms_se: f64,
    psnr_vs_reference: f64,
    psnr_vs_beauty: Option<f64>,
    flip_mean: Option<f32>,
    pareto: bool,
}

enum Timer {
    Gpu(epbr_gpu::Context),
    Cpu,
}

impl Timer {
    fn adapter(&self) -> String {
        match self {
            Timer::Gpu(c) => c.adapter.clone(),
            Timer::Cpu => format!("CPU reference (rayon, {} threads)", rayon_threads()),
        }
    }
}

fn rayon_threads() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// A warm-up slower than this is followed by one timed run instead of `repeats`.
const SLOW_MS: f64 = 1000.0;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

/// One variant's timing on one scene over its timed runs.
struct Timing {
    /// Median wall ms a frame.
    wall_ms: f64,
    /// Standard error of that median, ms (see [`median_error`]).
    wall_se: f64,
    /// Median GPU ms (hardware adapters' timestamps), with its standard error.
    gpu_ms: Option<(f64, f64)>,
    /// Median ms of each pass.
    passes: Vec<(String, f64)>,
    /// The image of the last run.
    image: Vec<Vec3>,
}

impl Timing {
    /// The frame time the study reports (GPU time where the adapter times passes) and
    /// its standard error.
    fn ms(&self) -> (f64, f64) {
        self.gpu_ms.unwrap_or((self.wall_ms, self.wall_se))
    }
}

/// The standard error of the median of `runs` timings: 1.2533·σ/√n, with σ = 1.4826·MAD
/// (the normal-consistent median absolute deviation, robust to the odd descheduled run).
/// A single run gets 10 % of its value: it says nothing of its own spread.
fn median_error(runs: &[f64]) -> f64 {
    let mut v = runs.to_vec();
    let m = median(&mut v);
    if runs.len() < 2 {
        return 0.1 * m;
    }
    let mut dev: Vec<f64> = runs.iter().map(|t| (t - m).abs()).collect();
    let sigma = 1.4826 * median(&mut dev);
    1.2533 * sigma / (runs.len() as f64).sqrt()
}

/// A variant set up on a scene, ready to run repeatedly.
enum Runner {
    Cpu { scene: Box<Scene>, settings: Box<Settings> },
    Gpu { compositor: Box<epbr_gpu::Compositor>, frame: Box<epbr_gpu::context::PreparedFrame> },
}

/// What one run measured: wall ms, per-pass GPU ms.
type Run = (f64, Vec<(&'static str, f64)>);

impl Runner {
    fn new(timer: &Timer, scene: &Scene, v: &Variant) -> Result<Self> {
        Ok(match timer {
            Timer::Cpu => Runner::Cpu { scene: Box::new(scene.clone()), settings: Box::new(v.settings) },
            Timer::Gpu(ctx) => Runner::Gpu {
                compositor: Box::new(epbr_gpu::Compositor::with_precision(
                    &ctx.device,
                    &ctx.queue,
                    v.settings,
                    v.precision,
                )?),
                frame: Box::new(epbr_gpu::context::PreparedFrame::new(ctx, scene, &v.settings, v.precision)?),
            },
        })
    }

    /// One frame; the CPU runner returns its image, the GPU one leaves it on the device.
    fn run(&mut self, timer: &Timer) -> Result<(Run, Option<Vec<Vec3>>)> {
        match (self, timer) {
            (Runner::Cpu { scene, settings }, _) => {
                let t = Instant::now();
                let out = epbr_core::reference::composite_scene(scene, settings)?;
                Ok(((t.elapsed().as_secs_f64() * 1e3, Vec::new()), Some(out.layers.image)))
            }
            (Runner::Gpu { compositor, frame }, Timer::Gpu(ctx)) => {
                let (wall, timings) = frame.run(ctx, compositor, false)?;
                Ok(((wall, timings.iter().map(|t| (t.pass, t.ms)).collect()), None))
            }
            (Runner::Gpu { .. }, Timer::Cpu) => bail!("a GPU runner needs the GPU timer"),
        }
    }

    fn image(&self, timer: &Timer, last: Option<Vec<Vec3>>) -> Result<Vec<Vec3>> {
        match (self, timer, last) {
            (_, _, Some(image)) => Ok(image),
            (Runner::Gpu { frame, .. }, Timer::Gpu(ctx), None) => Ok(frame.layers(ctx)?.image),
            _ => bail!("no image was produced"),
        }
    }
}

/// Time every `(scene, variant)` job: one warm-up each, then `repeats` rounds in which
/// every job runs once, in turn. Interleaving spreads the machine's drift (clocks,
/// caches, other load) over all variants instead of charging it to whichever ran during
/// it. A job whose warm-up is slower than [`SLOW_MS`] is timed once.
fn measure_interleaved(timer: &Timer, jobs: &[(&Scene, &Variant)], repeats: usize) -> Result<Vec<Timing>> {
    let mut runners = Vec::with_capacity(jobs.len());
    let mut runs = Vec::with_capacity(jobs.len());
    let mut last = Vec::with_capacity(jobs.len());
    for (scene, v) in jobs {
        let mut r = Runner::new(timer, scene, v)?;
        let ((warm, _), image) = r.run(timer)?;
        runs.push(if warm > SLOW_MS { 1 } else { repeats.max(1) });
        last.push(image);
        runners.push(r);
    }
    let mut walls: Vec<Vec<f64>> = vec![Vec::new(); jobs.len()];
    let mut gpu_totals: Vec<Vec<f64>> = vec![Vec::new(); jobs.len()];
    let mut per_pass: Vec<BTreeMap<(usize, String), Vec<f64>>> = vec![BTreeMap::new(); jobs.len()];
    for round in 0..runs.iter().copied().max().unwrap_or(0) {
        for (k, r) in runners.iter_mut().enumerate() {
            if round >= runs[k] {
                continue;
            }
            let ((wall, timings), image) = r.run(timer)?;
            walls[k].push(wall);
            if !timings.is_empty() {
                gpu_totals[k].push(timings.iter().map(|t| t.1).sum());
            }
            for (i, (pass, ms)) in timings.iter().enumerate() {
                per_pass[k].entry((i, pass.to_string())).or_default().push(*ms);
            }
            if image.is_some() {
                last[k] = image;
            }
        }
    }
    let software = matches!(timer, Timer::Gpu(c) if c.software);
    let mut out = Vec::with_capacity(jobs.len());
    for (k, r) in runners.iter().enumerate() {
        let passes = std::mem::take(&mut per_pass[k]).into_iter().map(|((_, n), mut v)| (n, median(&mut v))).collect();
        // Software adapters' timestamps do not time passes: report wall time only.
        let gpu = (!gpu_totals[k].is_empty() && !software)
            .then(|| (median(&mut gpu_totals[k].clone()), median_error(&gpu_totals[k])));
        out.push(Timing {
            wall_ms: median(&mut walls[k].clone()),
            wall_se: median_error(&walls[k]),
            gpu_ms: gpu,
            passes,
            image: r.image(timer, last[k].take())?,
        });
    }
    Ok(out)
}

/// Time one variant on one scene (see [`measure_interleaved`]).
fn measure(timer: &Timer, scene: &Scene, v: &Variant, repeats: usize) -> Result<Timing> {
    measure_interleaved(timer, &[(scene, v)], repeats)?.pop().ok_or_else(|| anyhow::anyhow!("no timing"))
}

/// The one exact reference every variant is scored against: each knob the study sweeps
/// set past the largest value any variant uses (exact 2D kernel out to 64 px with the
/// tail beyond from 16 pyramid levels, f32 on the CPU, 128² split-sum tables of 8192
/// samples, 512 linear SSRT steps at a 1 px stride, every pixel's distance ray, 512 probe-march
/// steps with 8 refinements, 4 bounces). No variant, the `reference` preset included,
/// shares its settings, so none is on the front by construction.
fn exact_reference() -> Settings {
    let mut s = Preset::Reference.settings();
    s.kernel_mode = KernelMode::Exact2d;
    s.lut.size = 128;
    s.lut.samples = 8192;
    s.ssrt.max_steps = 512;
    s.ssrt.stride_px = 1.0;
    s.probe.march_steps = 512;
    s.probe.refine_steps = 8;
    s.ssrt.refine_steps = 8;
    s.ssrt.bounces = 4;
    // The exact 2D core out to 64 px (3c), the rest of the lobe from the deepest pyramid.
    s.taps = 64;
    s.tail_levels = 16;
    s.tail_rings = epbr_core::pyramid::TAIL_MAX_RINGS as u32;
    s.tail_finest_level = 0;
    s.tail_stride = 1;
    s
}

/// Presets, then sweeps of one knob at a time around the balanced preset (f16 layers).
fn variants(quick: bool) -> Vec<Variant> {
    let v = |label: String, knob: &'static str, settings: Settings| Variant {
        label,
        knob,
        settings,
        precision: Precision::F16,
        traced: false,
        probe: ProbeUse::Keep,
    };
    let base = Preset::Balanced.settings();
    let preset = |q: Preset, label: &str| Variant {
        label: label.into(),
        knob: "preset",
        settings: q.settings(),
        precision: Precision::of_preset(q),
        traced: false,
        probe: ProbeUse::Keep,
    };
    let mut out = vec![
        preset(Preset::Draft, "preset draft"),
        preset(Preset::Balanced, "preset balanced"),
        preset(Preset::Reference, "preset reference"),
    ];
    let taps: &[u32] = if quick { &[4, 16] } else { &[2, 4, 8, 16, 32] };
    for &t in taps {
        out.push(v(format!("taps {t}"), "taps", Settings { taps: t, ..base }));
    }
    out.push(v("kernel exact 2D".into(), "kernel", Settings { kernel_mode: KernelMode::Exact2d, ..base }));
    // A given mirror's travel distances, where a scene has none (studio): every pixel's ray.
    let full = epbr_core::settings::DistanceResolution::Full;
    out.push(v("distances full resolution".into(), "distance", Settings { distance_resolution: full, ..base }));
    // The energy-complete kernel: the lobe's tail from the multi-scale pyramid (on by
    // default), against the core alone, truncated at 3c and 64 px and renormalized.
    out.push(v("tail off (truncated kernel)".into(), "tail", Settings { tail_levels: 0, ..base }));
    out.push(v("tail mirror only".into(), "tail", Settings { tail_background: false, ..base }));
    out.push(v("tail 4 levels".into(), "tail", Settings { tail_levels: 4, ..base }));
    out.push(v("tail 2 rings".into(), "tail", Settings { tail_rings: 2, ..base }));
    out.push(v("tail 8 rings".into(), "tail", Settings { tail_rings: 8, ..base }));
    out.push(v("tail 16 rings".into(), "tail", Settings { tail_rings: 16, ..base }));
    out.push(v(
        "tail nearest reads".into(),
        "tail",
        Settings { tail_reads: epbr_core::settings::TailReads::Nearest, ..base },
    ));
    for stride in [1, 2, 4].into_iter().filter(|s| *s != base.tail_stride) {
        out.push(v(format!("tail stride {stride}"), "tail", Settings { tail_stride: stride, ..base }));
    }
    out.push(v("tail full resolution".into(), "tail", Settings { tail_finest_level: 0, ..base }));
    out.push(v("tail finest level 1".into(), "tail", Settings { tail_finest_level: 1, ..base }));
    out.push(v("shape gaussian".into(), "shape", Settings { kernel_shape: KernelShape::Gaussian, ..base }));
    out.push(v(
        "fresnel schlick".into(),
        "fresnel",
        Settings { fresnel: epbr_core::settings::Fresnel::Schlick, ..base },
    ));
    out.push(v(
        "profile marginal".into(),
        "profile",
        Settings { separable_profile: epbr_core::settings::SeparableProfile::Marginal, ..base },
    ));
    out.push(v(
        "fill mean".into(),
        "fill",
        Settings { coverage_fill: epbr_core::settings::CoverageFill::LobeIrradiance, ..base },
    ));
    // The defaults before the exact Fresnel, the peak-matched profile and the robust fill.
    out.push(v(
        "fresnel schlick, profile marginal, fill mean".into(),
        "fill",
        Settings {
            fresnel: epbr_core::settings::Fresnel::Schlick,
            separable_profile: epbr_core::settings::SeparableProfile::Marginal,
            coverage_fill: epbr_core::settings::CoverageFill::LobeIrradiance,
            ..base
        },
    ));
    out.push(v(
        "hole fill pull-push".into(),
        "hole fill",
        Settings { hole_fill: epbr_core::settings::HoleFill::PullPush, ..base },
    ));
    out.push(Variant {
        label: "precision f16 arithmetic".into(),
        knob: "precision",
        settings: base,
        precision: Precision::F16Arithmetic,
        traced: false,
        probe: ProbeUse::Keep,
    });
    out.push(Variant {
        label: "precision f32".into(),
        knob: "precision",
        settings: base,
        precision: Precision::F32,
        traced: false,
        probe: ProbeUse::Keep,
    });
    if !quick {
        for size in [8, 16, 64] {
            out.push(v(
                format!("lut {size}"),
                "lut",
                Settings { lut: epbr_core::lut::LutSettings { size, ..base.lut }, ..base },
            ));
        }
    }
    let steps: &[u32] = if quick { &[16, 64] } else { &[8, 16, 32, 64, 128] };
    for &s in steps {
        let mut settings = base;
        settings.ssrt.max_steps = s;
        for hiz in [false, true] {
            settings.ssrt.hiz = hiz;
            out.push(Variant {
                label: ssrt_label(s, hiz),
                knob: "ssrt",
                settings,
                precision: Precision::F16,
                traced: true,
                probe: ProbeUse::Keep,
            });
        }
    }
    // The fallback chain and its knobs (traced, balanced otherwise).
    let traced = |label: &str, knob: &'static str, settings: Settings, probe: ProbeUse| Variant {
        label: format!("{label} (traced)"),
        knob,
        settings,
        precision: Precision::F16,
        traced: true,
        probe,
    };
    out.push(traced("no probe", "probe", base, ProbeUse::Drop));
    out.push(traced("probe at infinity", "probe", base, ProbeUse::AtInfinity));
    let march: &[u32] = if quick { &[16] } else { &[8, 16, 32, 128, 256] };
    for &m in march {
        let mut settings = base;
        settings.probe.march_steps = m;
        out.push(traced(&format!("probe march {m} steps"), "probe", settings, ProbeUse::Keep));
    }
    let mut settings = base;
    settings.probe.prefilter_levels = 6;
    out.push(traced("prefiltered probe 6 levels", "prefilter", settings, ProbeUse::Keep));
    let mut settings = base;
    settings.probe.reshade_hits = false;
    out.push(traced("hits not re-shaded", "reshade", settings, ProbeUse::Keep));
    let mut settings = base;
    settings.ssrt.tangent_planes = false;
    out.push(traced("ssrt depth steps, no tangent planes", "ssrt", settings, ProbeUse::Keep));
    let mut settings = base;
    settings.ssrt.back_faces = epbr_core::settings::BackFaceHit::MarchOn;
    out.push(traced("ssrt back faces marched on", "ssrt", settings, ProbeUse::Keep));
    let mut settings = base;
    settings.ssrt.hit_filter = epbr_core::settings::HitFilter::Nearest;
    out.push(traced("ssrt nearest hit pixel", "ssrt", settings, ProbeUse::Keep));
    let mut settings = base;
    settings.probe.hidden_rays = epbr_core::settings::HiddenRay::Occluder;
    out.push(traced("probe hidden rays at the occluder", "probe", settings, ProbeUse::Keep));
    for b in [1u32, 3] {
        let mut settings = base;
        settings.ssrt.bounces = b;
        out.push(traced(&format!("bounces {b}"), "bounces", settings, ProbeUse::Keep));
    }
    out
}

/// The label of the SSRT sweep's variant with `steps` steps, marched by Hi-Z or linearly.
fn ssrt_label(steps: u32, hiz: bool) -> String {
    format!("ssrt{} {steps} steps (traced)", if hiz { " Hi-Z" } else { "" })
}

/// The screen-space path per scene: the given mirror against the traced one under each
/// part of the fallback chain, and the probe's one-off preparation.
fn screen_space_section(ms: &[Measurement], probe_prep: &[(String, Option<f64>)]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\n## The screen-space path (balanced; PSNR and FLIP against beauty)\n\n| scene | given mirror | traced, probe | traced, probe at infinity | traced, no probe | probe preparation |\n|---|---|---|---|---|---|"
    );
    let cell = |scene: &str, variant: &str| {
        ms.iter().find(|m| m.scene == scene && m.variant == variant).map_or("—".to_string(), |m| {
            format!(
                "{} / {} ({:.1} ms)",
                m.psnr_vs_beauty.map_or("—".into(), |v| format!("{v:.2} dB")),
                m.flip_mean.map_or("—".into(), |v| format!("{v:.4}")),
                m.gpu_ms.unwrap_or(m.wall_ms)
            )
        })
    };
    // The traced default: the sweep's row with the balanced preset's steps and march.
    let ssrt = Preset::Balanced.settings().ssrt;
    let traced_default = ssrt_label(ssrt.max_steps, ssrt.hiz);
    for (scene, prep) in probe_prep {
        let _ = writeln!(
            s,
            "| {scene} | {} | {} | {} | {} | {} |",
            cell(scene, "preset balanced"),
            cell(scene, &traced_default),
            cell(scene, "probe at infinity (traced)"),
            cell(scene, "no probe (traced)"),
            prep.map_or("no probe".into(), |p| format!("{p:.1} ms"))
        );
    }
    let _ = writeln!(
        s,
        "\nScenes without a probe show the same traced value in every traced column. The probe is prepared once per probe (`set_probe`: import, box mips, prefiltered levels, irradiance), not per frame."
    );
    s
}

/// Time to prepare a scene's probe once (import, mips, prefiltered levels, irradiance):
/// GPU wall time of `set_probe` to idle, or the CPU's `ProbeLookup::new`.
fn probe_preparation_ms(timer: &Timer, scene: &Scene, settings: &Settings) -> Result<Option<f64>> {
    if scene.probe.is_none() {
        return Ok(None);
    }
    match timer {
        Timer::Cpu => {
            let t = Instant::now();
            let lookup = epbr_core::reference::ProbeLookup::new(scene, settings);
            let ms = t.elapsed().as_secs_f64() * 1e3;
            drop(lookup);
            Ok(Some(ms))
        }
        Timer::Gpu(ctx) => {
            let uploaded = epbr_gpu::context::GpuScene::upload(ctx, scene, settings, epbr_gpu::Precision::F32)?;
            let mut times = Vec::new();
            for _ in 0..4 {
                let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, *settings)?;
                let t = Instant::now();
                uploaded.install_probe(ctx, &mut compositor)?;
                ctx.device.poll(epbr_gpu::wgpu::PollType::wait_indefinitely()).map_err(|e| anyhow::anyhow!("{e}"))?;
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
            // The first includes pipeline creation.
            Ok(Some(median(&mut times[1..])))
        }
    }
}

fn load_scenes(dir: &Path, quick: bool) -> Result<Vec<SceneData>> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot list scenes", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("beauty.exr").exists())
        .collect();
    dirs.sort();
    if quick {
        dirs.truncate(1);
    }
    if dirs.is_empty() {
        bail!("{}: no scene folder with a beauty.exr", dir.display());
    }
    let mut out = Vec::new();
    for d in dirs {
        let name = d.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        let scene = FolderSource::new(&d).load(&LoadOptions::default())?.scene;
        let read = |f: &str| read_rgb_exr(&d.join(f), 1 << 28).map(|x| x.2).ok();
        let beauty = read("beauty.exr");
        let halves = read("beauty_half0.exr").zip(read("beauty_half1.exr"));
        let render = std::fs::read_to_string(d.join("render_log.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|j| {
                // Mitsuba logs `passes.beauty.spp`; the Blender scene logs `passes.main.samples`.
                let p = &j["passes"];
                let spp = p["beauty"]["spp"].as_f64().or_else(|| p["main"]["samples"].as_f64())?;
                let seconds = p["beauty"]["seconds"].as_f64().or_else(|| p["main"]["seconds"].as_f64())?;
                Some((spp, seconds))
            });
        out.push(SceneData { name, scene, beauty, halves, render });
    }
    Ok(out)
}

fn tm_psnr(a: &[Vec3], b: &[Vec3], k: f32) -> f64 {
    psnr(&tonemap(a, k), &tonemap(b, k))
}

fn without_mirror(scene: &Scene) -> Scene {
    let mut s = scene.clone();
    s.channels.mirror = None;
    s.channels.mirror_distance = None;
    s
}

/// Run `epbr-bench`.
pub fn bench(args: BenchArgs) -> Result<ExitCode> {
    let started = Instant::now();
    let scenes_dir = args.scenes.clone().unwrap_or_else(|| {
        let shared = PathBuf::from("../shared/scenes");
        if shared.is_dir() {
            shared
        } else {
            PathBuf::from("assets")
        }
    });
    std::fs::create_dir_all(&args.output)
        .with_context(|| format!("{}: cannot create report folder", args.output.display()))?;
    let timer = match args.backend.unwrap_or(Backend::Gpu) {
        Backend::Cpu => Timer::Cpu,
        Backend::Gpu => match epbr_gpu::Context::headless() {
            Ok(c) => Timer::Gpu(c),
            Err(e) if args.backend.is_none() => {
                eprintln!("warning: {e}; benchmarking the CPU reference");
                Timer::Cpu
            }
            Err(e) => return Err(e.into()),
        },
    };
    let repeats = args.repeats.unwrap_or(if args.quick { 3 } else { 7 });
    let scenes = load_scenes(&scenes_dir, args.quick)?;
    eprintln!("bench on {}: {} scenes from {}", timer.adapter(), scenes.len(), scenes_dir.display());

    // One fixed exact CPU reference per scene (approximation error), given and traced.
    let reference = exact_reference();
    let mut refs = Vec::new();
    for s in &scenes {
        let given = epbr_core::reference::composite_scene(&s.scene, &reference)?.layers.image;
        let traced = epbr_core::reference::composite_scene(&without_mirror(&s.scene), &reference)?.layers.image;
        refs.push((given, traced));
    }
    eprintln!("  exact references done ({:.0} s)", started.elapsed().as_secs_f64());

    // f16 shader arithmetic only where the device has it (and only on the GPU).
    let has_f16 = matches!(&timer, Timer::Gpu(c) if c.device.features().contains(epbr_gpu::wgpu::Features::SHADER_F16));
    let mut chosen = Vec::new();
    for v in variants(args.quick) {
        if args.quick
            && v.settings.kernel_mode == KernelMode::Exact2d
            && matches!(timer, Timer::Gpu(_))
            && v.knob != "preset"
        {
            continue;
        }
        if v.precision == Precision::F16Arithmetic && !has_f16 {
            eprintln!("  {:28} skipped: no SHADER_F16 on this device", v.label);
            continue;
        }
        chosen.push(v);
    }
    // Per scene, every variant's runs are interleaved.
    let mut by_scene = Vec::new();
    for s in &scenes {
        let inputs: Vec<Scene> = chosen
            .iter()
            .map(|v| {
                let mut scene = if v.traced { without_mirror(&s.scene) } else { s.scene.clone() };
                v.probe.apply(&mut scene);
                scene
            })
            .collect();
        let jobs: Vec<(&Scene, &Variant)> = inputs.iter().zip(&chosen).collect();
        by_scene.push(measure_interleaved(&timer, &jobs, repeats)?);
        eprintln!("  {:28} done ({:.0} s)", s.name, started.elapsed().as_secs_f64());
    }
    let mut measurements = Vec::new();
    for (vi, v) in chosen.iter().enumerate() {
        for ((s, (ref_given, ref_traced)), timings) in scenes.iter().zip(&refs).zip(&by_scene) {
            let t = &timings[vi];
            let k = s.beauty.as_deref().map_or(1.0, tonemap_scale);
            let reference_image = if v.traced { ref_traced } else { ref_given };
            let (w, h) = (s.scene.channels.width, s.scene.channels.height);
            let flip = s.beauty.as_deref().map(|b| flip_tonemapped(&t.image, b, w, h));
            measurements.push(Measurement {
                variant: v.label.clone(),
                knob: v.knob,
                traced: v.traced,
                scene: s.name.clone(),
                wall_ms: t.wall_ms,
                gpu_ms: t.gpu_ms.map(|g| g.0),
                ms_se: t.ms().1,
                passes: t.passes.clone(),
                psnr_vs_reference: tm_psnr(&t.image, reference_image, k),
                psnr_vs_beauty: s.beauty.as_deref().map(|b| tm_psnr(&t.image, b, k)),
                flip_mean: flip.map(|f| f.mean),
                flip_p95: flip.map(|f| f.p95),
            });
        }
    }
    let summaries = summarize(&measurements);
    let scaling = cost_scaling(
        &timer,
        if args.megapixels.is_empty() {
            if args.quick {
                vec![0.25, 1.0]
            } else {
                vec![0.25, 1.0, 2.0, 8.0]
            }
        } else {
            args.megapixels.clone()
        },
        repeats,
    )?;
    let bands = roughness_bands(&scenes, &refs, &timer, repeats.min(3))?;
    let path_tracing = path_tracing_equivalence(&scenes, &measurements);
    let stability = epbr_core::stability::run_matrix(&[Settings::default()]);
    let base = Preset::Balanced.settings();
    let mut probe_prep = Vec::new();
    for sd in &scenes {
        probe_prep.push((sd.name.clone(), probe_preparation_ms(&timer, &without_mirror(&sd.scene), &base)?));
    }
    let pass_profiles = pass_profiles(&timer, &scenes, repeats)?;

    let report = serde_json::json!({
        "adapter": timer.adapter(),
        "machine": machine(),
        "quick": args.quick,
        "repeats": repeats,
        "scenes": scenes.iter().map(|s| s.name.clone()).collect::<Vec<_>>(),
        "measurements": measurements,
        "summaries": summaries,
        "cost_scaling": scaling,
        "roughness_bands": bands,
        "path_tracing": path_tracing,
        "stability": stability,
        "probe_preparation_ms": probe_prep,
        "pass_profiles": pass_profiles,
        "seconds": started.elapsed().as_secs_f64(),
    });
    std::fs::write(args.output.join("report.json"), serde_json::to_string_pretty(&report)?)?;
    plot(&args.output.join("pareto.png"), &summaries, &timer.adapter())?;
    let md = markdown(
        &timer.adapter(),
        &scenes,
        &measurements,
        &summaries,
        &scaling,
        &bands,
        &path_tracing,
        &stability,
        args.quick,
        repeats,
    );
    let md = md + &screen_space_section(&measurements, &probe_prep) + &pass_profile_section(&pass_profiles);
    std::fs::write(args.output.join("report.md"), md)?;
    eprintln!("wrote {} in {:.0} s", args.output.display(), started.elapsed().as_secs_f64());
    Ok(ExitCode::SUCCESS)
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    format!("{cpu}, {} cores", rayon_threads())
}

fn summarize(ms: &[Measurement]) -> Vec<Summary> {
    let mut order: Vec<String> = Vec::new();
    for m in ms {
        if !order.contains(&m.variant) {
            order.push(m.variant.clone());
        }
    }
    let mut out: Vec<Summary> = order
        .iter()
        .map(|v| {
            let rows: Vec<&Measurement> = ms.iter().filter(|m| &m.variant == v).collect();
            let n = rows.len() as f64;
            let mean = |f: &dyn Fn(&Measurement) -> f64| rows.iter().map(|m| f(m)).sum::<f64>() / n;
            let beauty: Vec<f64> = rows.iter().filter_map(|m| m.psnr_vs_beauty).collect();
            let flip: Vec<f32> = rows.iter().filter_map(|m| m.flip_mean).collect();
            Summary {
                variant: v.clone(),
                knob: rows[0].knob,
                traced: rows[0].traced,
                ms: mean(&|m| m.gpu_ms.unwrap_or(m.wall_ms)),
                ms_se: rows.iter().map(|m| m.ms_se * m.ms_se).sum::<f64>().sqrt() / n,
                psnr_vs_reference: mean(&|m| m.psnr_vs_reference.min(100.0)),
                psnr_vs_beauty: (!beauty.is_empty()).then(|| beauty.iter().sum::<f64>() / beauty.len() as f64),
                flip_mean: (!flip.is_empty()).then(|| flip.iter().sum::<f32>() / flip.len() as f32),
                pareto: false,
            }
        })
        .collect();
    // Pareto front over (time ↓, approximation PSNR vs the exact reference ↑), among
    // variants on the same input (traced SSRT variants solve a harder problem and form
    // their own front). Times are medians of interleaved runs with a measured standard
    // error: two times closer than twice their combined error are a tie. A variant is
    // dominated by one that is no slower (or tied) and no less accurate, and is either
    // faster beyond the tie or more accurate by more than 0.05 dB.
    let score = |s: &Summary| s.psnr_vs_reference;
    for i in 0..out.len() {
        let traced = out[i].traced;
        let dominated = out.iter().enumerate().any(|(j, o)| {
            let tie = 2.0 * (o.ms_se * o.ms_se + out[i].ms_se * out[i].ms_se).sqrt();
            j != i
                && o.traced == traced
                && o.ms <= out[i].ms + tie
                && score(o) >= score(&out[i])
                && (o.ms < out[i].ms - tie || score(o) > score(&out[i]) + 0.05)
        });
        out[i].pareto = !dominated;
    }
    out
}

#[derive(Serialize)]
struct Scaling {
    megapixels: f64,
    width: usize,
    height: usize,
    ms: f64,
    ms_per_megapixel: f64,
    passes_ms_per_megapixel: Vec<(String, f64)>,
    gpu_bytes: u64,
}

fn cost_scaling(timer: &Timer, mps: Vec<f32>, repeats: usize) -> Result<Vec<Scaling>> {
    let mut out = Vec::new();
    for mp in mps {
        // 2 and 8 MP are the standard 1920×1080 and 3840×2160 frames; others are 16:9.
        let (w, h) = match mp {
            m if (m - 2.0).abs() < 1e-3 => (1920, 1080),
            m if (m - 8.0).abs() < 1e-3 => (3840, 2160),
            m => {
                let h = ((m as f64 * 1e6 * 9.0 / 16.0).sqrt()).round().max(1.0) as usize;
                ((h * 16 / 9).max(1), h)
            }
        };
        let scene = epbr_core::synthetic::scene(w, h);
        let v = Variant {
            label: "balanced".into(),
            knob: "preset",
            settings: Settings::default(),
            precision: Precision::of_preset(Preset::Balanced),
            traced: false,
            probe: ProbeUse::Keep,
        };
        let t = measure(timer, &scene, &v, repeats)?;
        let real_mp = (w * h) as f64 / 1e6;
        let (ms, _) = t.ms();
        let passes = t.passes;
        // Bytes: the whole frame as `--stats` reports it (the compositor's textures, the
        // uploaded channels and the image); none on the CPU.
        let gpu_bytes = match timer {
            Timer::Gpu(ctx) => {
                let mut c = epbr_gpu::Compositor::with_precision(&ctx.device, &ctx.queue, v.settings, v.precision)?;
                epbr_gpu::context::composite_image_with(ctx, &mut c, &scene)?.gpu_bytes
            }
            Timer::Cpu => 0,
        };
        out.push(Scaling {
            megapixels: real_mp,
            width: w,
            height: h,
            ms,
            ms_per_megapixel: ms / real_mp,
            passes_ms_per_megapixel: passes.into_iter().map(|(n, t)| (n, t / real_mp)).collect(),
            gpu_bytes,
        });
        eprintln!("  scaling {w}x{h}: {ms:.2} ms");
    }
    Ok(out)
}

#[derive(Serialize)]
struct Band {
    band: String,
    pixels: usize,
    separable_psnr: f64,
    exact_psnr: f64,
}

#[derive(Serialize)]
struct Bands {
    separable_ms: f64,
    exact_ms: f64,
    bands: Vec<Band>,
}

/// Error of the separable pair and of the exact 2D kernel (both at balanced otherwise)
/// against the exact reference, per roughness band, with their time ratio.
fn roughness_bands(
    scenes: &[SceneData],
    refs: &[(Vec<Vec3>, Vec<Vec3>)],
    timer: &Timer,
    repeats: usize,
) -> Result<Bands> {
    let edges = [0.0, 0.1, 0.3, 0.6, 1.01];
    let base = Settings::default();
    let sep = Variant {
        label: "separable".into(),
        knob: "kernel",
        settings: base,
        precision: Precision::F32,
        traced: false,
        probe: ProbeUse::Keep,
    };
    let exact = Variant { settings: Settings { kernel_mode: KernelMode::Exact2d, ..base }, ..sep.clone() };
    let mut se = [[0.0f64; 2]; 4];
    let mut count = [0usize; 4];
    let (mut t_sep, mut t_exact) = (0.0, 0.0);
    for (s, (r, _)) in scenes.iter().zip(refs) {
        let mut timed = measure_interleaved(timer, &[(&s.scene, &sep), (&s.scene, &exact)], repeats)?.into_iter();
        let (Some(ts), Some(te)) = (timed.next(), timed.next()) else { bail!("no timing") };
        t_sep += ts.ms().0;
        t_exact += te.ms().0;
        let (a, b) = (ts.image, te.image);
        let k = s.beauty.as_deref().map_or(1.0, tonemap_scale);
        let (ta, tb, tr) = (tonemap(&a, k), tonemap(&b, k), tonemap(r, k));
        for i in 0..r.len() {
            if !s.scene.channels.is_surface(i) {
                continue;
            }
            let rough = s.scene.channels.roughness[i];
            let Some(band) = edges.windows(2).position(|e| rough >= e[0] && rough < e[1]) else { continue };
            se[band][0] += (ta[i] - tr[i]).length_squared() as f64;
            se[band][1] += (tb[i] - tr[i]).length_squared() as f64;
            count[band] += 1;
        }
    }
    let db = |e: f64, n: usize| if e <= 0.0 || n == 0 { f64::INFINITY } else { -10.0 * (e / (3 * n) as f64).log10() };
    Ok(Bands {
        separable_ms: t_sep / scenes.len() as f64,
        exact_ms: t_exact / scenes.len() as f64,
        bands: (0..4)
            .map(|b| Band {
                band: format!("[{:.1}, {:.1})", edges[b], edges[b + 1].min(1.0)),
                pixels: count[b],
                separable_psnr: db(se[b][0], count[b]),
                exact_psnr: db(se[b][1], count[b]),
            })
            .collect(),
    })
}

#[derive(Serialize)]
struct PathTracing {
    scene: String,
    mitsuba_spp: f64,
    mitsuba_seconds: f64,
    noise_psnr_full: f64,
    ours_psnr: f64,
    equal_error_spp: f64,
    equal_error_seconds: f64,
    our_ms: f64,
    time_ratio: f64,
}

/// The spp at which the path tracer's own noise equals our model error, with 1/spp
/// noise variance: σ²(s) = σ²_half·(spp/2)/s, σ²_half = MSE(half0, half1)/2, and our
/// model error MSE(ours, beauty) − σ²(spp).
fn path_tracing_equivalence(scenes: &[SceneData], ms: &[Measurement]) -> Vec<PathTracing> {
    let mut out = Vec::new();
    for s in scenes {
        let (Some(beauty), Some((h0, h1)), Some((spp, seconds))) = (&s.beauty, &s.halves, s.render) else { continue };
        let Some(m) = ms.iter().find(|m| m.scene == s.name && m.variant == "preset balanced") else { continue };
        let k = tonemap_scale(beauty);
        let mse = |a: &[Vec3], b: &[Vec3]| {
            let (ta, tb) = (tonemap(a, k), tonemap(b, k));
            ta.iter().zip(&tb).map(|(x, y)| (*x - *y).length_squared() as f64).sum::<f64>() / (3 * ta.len()) as f64
        };
        let var_half = mse(h0, h1) / 2.0;
        let var_full = var_half / 2.0;
        let ours_mse = 10f64.powf(-m.psnr_vs_beauty.unwrap_or(0.0) / 10.0);
        let model = (ours_mse - var_full).max(1e-12);
        let equal_spp = var_half * (spp / 2.0) / model;
        let equal_seconds = seconds * equal_spp / spp;
        let our_ms = m.gpu_ms.unwrap_or(m.wall_ms);
        out.push(PathTracing {
            scene: s.name.clone(),
            mitsuba_spp: spp,
            mitsuba_seconds: seconds,
            noise_psnr_full: -10.0 * var_full.log10(),
            ours_psnr: m.psnr_vs_beauty.unwrap_or(0.0),
            equal_error_spp: equal_spp,
            equal_error_seconds: equal_seconds,
            our_ms,
            time_ratio: equal_seconds * 1e3 / our_ms.max(1e-9),
        });
    }
    out
}

fn plot(path: &Path, summaries: &[Summary], adapter: &str) -> Result<()> {
    use plotters::prelude::*;
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    let root = BitMapBackend::new(path, (1000, 640)).into_drawing_area();
    let err = |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("plot: {e:?}");
    root.fill(&WHITE).map_err(err)?;
    let score = |s: &Summary| s.psnr_vs_reference;
    // A variant identical to the exact reference (none in the study) would be off the chart.
    let summaries: Vec<&Summary> = summaries.iter().filter(|s| s.psnr_vs_reference < 99.0).collect();
    let xs: Vec<f64> = summaries.iter().map(|s| s.ms.max(1e-3)).collect();
    let ys: Vec<f64> = summaries.iter().map(|s| score(s)).collect();
    let (x0, x1) =
        (xs.iter().copied().fold(f64::INFINITY, f64::min) * 0.7, xs.iter().copied().fold(0.0, f64::max) * 1.4);
    let (y0, y1) = (
        ys.iter().copied().fold(f64::INFINITY, f64::min) - 0.5,
        ys.iter().copied().fold(f64::NEG_INFINITY, f64::max) + 0.5,
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("error vs time ({adapter})"), ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d((x0..x1).log_scale(), y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("ms per frame (log)")
        .y_desc("PSNR vs the exact CPU reference, dB (approximation error)")
        .draw()
        .map_err(err)?;
    for traced in [false, true] {
        let mut front: Vec<(f64, f64)> =
            summaries.iter().filter(|s| s.pareto && s.traced == traced).map(|s| (s.ms.max(1e-3), score(s))).collect();
        front.sort_by(|a, b| a.0.total_cmp(&b.0));
        let colour = if traced { RGBColor(200, 120, 0) } else { RGBColor(30, 90, 200) };
        chart
            .draw_series(LineSeries::new(front, colour.stroke_width(2)))
            .map_err(err)?
            .label(if traced { "Pareto front (traced mirror)" } else { "Pareto front (given mirror)" })
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
    }
    for s in &summaries {
        let p = (s.ms.max(1e-3), score(s));
        let colour = if s.knob == "preset" {
            RED
        } else if s.pareto {
            BLUE
        } else {
            RGBColor(120, 120, 120)
        };
        chart.draw_series(std::iter::once(Circle::new(p, 5, colour.filled()))).map_err(err)?;
        chart
            .draw_series(std::iter::once(Text::new(s.variant.clone(), (p.0 * 1.03, p.1 + 0.05), ("sans-serif", 13))))
            .map_err(err)?;
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn markdown(
    adapter: &str,
    scenes: &[SceneData],
    ms: &[Measurement],
    summaries: &[Summary],
    scaling: &[Scaling],
    bands: &Bands,
    pt: &[PathTracing],
    stability: &epbr_core::stability::StabilityReport,
    quick: bool,
    repeats: usize,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# epbr speed–accuracy report\n");
    let _ = writeln!(s, "- adapter: **{adapter}**\n- machine: {}\n- scenes: {}\n- {} timed runs per point after one warm-up (median; one run where the warm-up took over a second), interleaved: per scene, every variant runs once per round; ± is the standard error of the median (1.2533·1.4826·MAD/√n), and two times closer than twice their combined error are a tie on the Pareto front{}\n- accuracy: against one fixed exact CPU reference per scene (exact 2D kernel out to 64 px and the lobe's tail beyond it from 16 pyramid levels in up to 24 rings, f32, 128² tables of 8192 samples, 512 SSRT and probe-march steps, every pixel's distance ray, 8 refinements, 4 bounces: every swept knob past its largest value in the study), the same for every variant\n- time: GPU timestamps summed over passes on a hardware adapter; wall time per frame (encode → GPU idle) on a software adapter such as lavapipe, whose timestamps do not time individual passes (per-pass columns are then its timestamps, for what they are worth)\n",
        machine(), scenes.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", "), repeats, if quick { "; **quick** study" } else { "" });
    let _ = writeln!(s, "## Presets and knobs (means over scenes)\n");
    let _ = writeln!(s, "| variant | ms | ± ms | PSNR vs exact CPU reference | PSNR vs beauty | FLIP mean | Pareto |\n|---|---|---|---|---|---|---|");
    for m in summaries {
        let _ = writeln!(
            s,
            "| {} | {:.3} | {:.3} | {:.2} | {} | {} | {} |",
            m.variant,
            m.ms,
            m.ms_se,
            m.psnr_vs_reference,
            m.psnr_vs_beauty.map_or("—".into(), |v| format!("{v:.2}")),
            m.flip_mean.map_or("—".into(), |v| format!("{v:.4}")),
            if m.pareto { "yes" } else { "dominated" }
        );
    }
    let off: Vec<&str> =
        summaries.iter().filter(|m| m.knob == "preset" && !m.pareto).map(|m| m.variant.as_str()).collect();
    let _ = writeln!(
        s,
        "\nPresets off the front: {}.\n\n![error vs time](pareto.png)\n",
        if off.is_empty() { "none".to_string() } else { off.join(", ") }
    );
    let _ = writeln!(s, "## Per scene\n\n| variant | scene | ms | PSNR vs reference | PSNR vs beauty | FLIP mean / p95 | slowest pass |\n|---|---|---|---|---|---|---|");
    for m in ms {
        let slowest =
            m.passes.iter().max_by(|a, b| a.1.total_cmp(&b.1)).map_or("—".into(), |(n, t)| format!("{n} {t:.3} ms"));
        let _ = writeln!(
            s,
            "| {} | {} | {:.3} | {:.2} | {} | {} | {} |",
            m.variant,
            m.scene,
            m.gpu_ms.unwrap_or(m.wall_ms),
            m.psnr_vs_reference,
            m.psnr_vs_beauty.map_or("—".into(), |v| format!("{v:.2}")),
            m.flip_mean.zip(m.flip_p95).map_or("—".into(), |(a, b)| format!("{a:.4} / {b:.4}")),
            slowest
        );
    }
    let _ = writeln!(s, "\n## Cost scaling (synthetic scene, balanced)\n\n| size | MP | ms | ms/MP | GPU bytes | per pass ms/MP |\n|---|---|---|---|---|---|");
    for c in scaling {
        let passes =
            c.passes_ms_per_megapixel.iter().map(|(n, t)| format!("{n} {t:.3}")).collect::<Vec<_>>().join(", ");
        let _ = writeln!(
            s,
            "| {}×{} | {:.2} | {:.3} | {:.3} | {:.1} MiB | {} |",
            c.width,
            c.height,
            c.megapixels,
            c.ms,
            c.ms_per_megapixel,
            c.gpu_bytes as f64 / (1 << 20) as f64,
            if passes.is_empty() { "—".into() } else { passes }
        );
    }
    if let (Some(first), Some(last)) = (scaling.first(), scaling.last()) {
        let ratio = last.ms_per_megapixel / first.ms_per_megapixel.max(1e-9);
        let verdict = if (0.85..=1.15).contains(&ratio) {
            "linear within 15%: per-pixel work dominates, and the kernels' taps per pixel are bounded however wide the footprint grows with the frame: the core reads at most `taps` pixels a side (cut there with the tail, strided without it) and the tail at most `tail_rings` rings of 8 taps"
        } else if ratio > 1.0 {
            "super-linear: the kernel's footprint in pixels grows with the focal length in pixels (∝ image height), so until a lobe reaches `taps` pixels (then it is cut or strided) and, with the tail, `tail_rings` rings, larger frames pay more taps per pixel, and larger working sets fall out of cache"
        } else {
            "sub-linear: fixed per-pass overhead (dispatch, bind groups, submission) weighs most at small sizes"
        };
        let _ = writeln!(
            s,
            "\nCost per megapixel changes ×{ratio:.2} from {:.2} to {:.2} MP: {verdict}. GPU bytes are the whole frame (`epbr composite --stats`' `gpu_bytes_peak`), linear in pixels: the uploaded channels (with f16 layers albedo and radiance inputs Rgba16Float, normal and material Rgba32Float, depth R32Float, travel distances Rg32Float), the image (Rgba16Float) and the intermediates the plan allocates.",
            first.megapixels, last.megapixels
        );
    }
    let _ = writeln!(s, "\n## Separable vs exact 2D kernel by roughness band\n\nseparable {:.3} ms, exact {:.3} ms per frame (×{:.1}).\n\n| roughness | pixels | separable PSNR vs reference | exact PSNR vs reference |\n|---|---|---|---|", bands.separable_ms, bands.exact_ms, bands.exact_ms / bands.separable_ms.max(1e-9));
    for b in &bands.bands {
        let _ = writeln!(s, "| {} | {} | {:.2} | {:.2} |", b.band, b.pixels, b.separable_psnr, b.exact_psnr);
    }
    let _ = writeln!(s, "\n(The exact CPU reference: see the top of this report; the same for every row.)\n\n## Against path tracing (balanced preset)\n\n| scene | path tracer spp / s | reference noise PSNR | ours PSNR | equal-error spp | path tracer s at that spp | ours ms | time ratio |\n|---|---|---|---|---|---|---|---|");
    for p in pt {
        let _ = writeln!(
            s,
            "| {} | {:.0} / {:.1} | {:.1} | {:.2} | {:.1} | {:.3} | {:.3} | {:.0}× |",
            p.scene,
            p.mitsuba_spp,
            p.mitsuba_seconds,
            p.noise_psnr_full,
            p.ours_psnr,
            p.equal_error_spp,
            p.equal_error_seconds,
            p.our_ms,
            p.time_ratio
        );
    }
    let _ = writeln!(s, "\nNoise variance is taken as 1/spp (from the two half-sample renders); the path tracers' times (Mitsuba 3; Blender Cycles for studio) are on 2 CPU cores (render_log.json).\n\n## Stability\n\n{} cases of the extremes matrix (roughness × n·v × metallic × transparency × radiance): {} non-finite and {} negative output pixels, {} over the linear bound; white furnace maximum {:.5} (energy-conserving Lambert), {:.4} (default: Burley retro-reflection plus an unweighted coat).",
        stability.cases, stability.non_finite, stability.negative, stability.over_bound, stability.furnace_conserving, stability.furnace_default);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(variant: &str, ms: f64, ms_se: f64, psnr: f64) -> Measurement {
        Measurement {
            variant: variant.into(),
            knob: "taps",
            traced: false,
            scene: "s".into(),
            wall_ms: ms,
            gpu_ms: None,
            ms_se,
            passes: Vec::new(),
            psnr_vs_reference: psnr,
            psnr_vs_beauty: None,
            flip_mean: None,
            flip_p95: None,
        }
    }

    #[test]
    fn median_error_is_the_robust_standard_error() {
        assert_eq!(median_error(&[10.0; 5]), 0.0);
        // MAD of [8, 9, 10, 11, 12] is 1: 1.2533 · 1.4826 / √5.
        let e = median_error(&[12.0, 8.0, 10.0, 9.0, 11.0]);
        assert!((e - 1.2533 * 1.4826 / 5f64.sqrt()).abs() < 1e-9, "{e}");
        // One descheduled run does not widen it.
        assert!((median_error(&[12.0, 8.0, 10.0, 9.0, 11.0, 10.0, 500.0]) - e).abs() < 0.2);
        assert_eq!(median_error(&[40.0]), 4.0, "a single run: 10 %");
    }

    /// Two runs of the same settings tie within their timing error and neither is
    /// dominated; a variant faster beyond the tie and as accurate dominates; one more
    /// accurate by 0.05 dB or less at a tied time does not.
    #[test]
    fn the_front_treats_timing_noise_as_a_tie() {
        let same = summarize(&[row("preset balanced", 55.0, 2.0, 51.02), row("taps 16", 50.0, 2.0, 51.02)]);
        assert!(same.iter().all(|s| s.pareto), "{:?}", same.iter().map(|s| s.pareto).collect::<Vec<_>>());
        let faster = summarize(&[row("a", 55.0, 2.0, 51.0), row("b", 40.0, 2.0, 51.0)]);
        assert_eq!(faster.iter().map(|s| s.pareto).collect::<Vec<_>>(), [false, true]);
        let marginal = summarize(&[row("a", 55.0, 2.0, 51.0), row("b", 54.0, 2.0, 51.04)]);
        assert!(marginal.iter().all(|s| s.pareto));
        let better = summarize(&[row("a", 55.0, 2.0, 51.0), row("b", 56.0, 2.0, 51.5)]);
        assert_eq!(better.iter().map(|s| s.pareto).collect::<Vec<_>>(), [false, true]);
    }
}

/// Where a balanced frame's time goes on one scene, by entry point (prefix differences).
#[derive(Serialize)]
struct PassProfile {
    scene: String,
    /// Median wall ms of the whole frame and of an empty one (submission alone).
    frame_ms: f64,
    empty_ms: f64,
    /// (entry point, summed ms over its dispatches, dispatches).
    passes: Vec<(String, f64, usize)>,
    /// (entry point, bytes read and written per frame pixel, summed over its dispatches):
    /// the compulsory-traffic model of `epbr_gpu::PassTraffic`.
    bytes_per_pixel: Vec<(String, f64)>,
    /// Every input read once and the image written once, bytes per pixel.
    floor_bytes_per_pixel: f64,
}

/// On a software adapter, whose timestamps do not time passes: the balanced frame cut
/// after each of its k dispatches (`Compositor::set_dispatch_limit`), every cut timed in
/// `repeats` interleaved rounds; a dispatch's time is the difference of consecutive cuts'
/// medians, summed per entry point. Nothing on hardware adapters (their timestamps time
/// every pass in the per-scene table) or without a GPU.
fn pass_profiles(timer: &Timer, scenes: &[SceneData], repeats: usize) -> Result<Vec<PassProfile>> {
    let Timer::Gpu(ctx) = timer else { return Ok(Vec::new()) };
    if !ctx.software {
        return Ok(Vec::new());
    }
    let base = Preset::Balanced.settings();
    let mut out = Vec::new();
    for sd in scenes {
        let mut compositor = epbr_gpu::Compositor::with_precision(
            &ctx.device,
            &ctx.queue,
            base,
            Precision::of_preset(Preset::Balanced),
        )?;
        let frame = epbr_gpu::context::PreparedFrame::new(ctx, &sd.scene, &base, compositor.precision())?;
        frame.run(ctx, &mut compositor, false)?;
        let names: Vec<&'static str> = compositor.dispatched().to_vec();
        let pixels = (sd.scene.channels.width * sd.scene.channels.height).max(1) as f64;
        let mut bytes_per_pixel: Vec<(String, f64)> = Vec::new();
        for t in compositor.traffic() {
            let b = (t.bytes_read + t.bytes_written) as f64 / pixels;
            match bytes_per_pixel.iter_mut().find(|p| p.0 == t.pass) {
                Some(p) => p.1 += b,
                None => bytes_per_pixel.push((t.pass.to_string(), b)),
            }
        }
        let floor_bytes_per_pixel = compositor.traffic_floor() as f64 / pixels;
        let mut runs: Vec<Vec<f64>> = vec![Vec::new(); names.len() + 1];
        for _ in 0..repeats.max(1) {
            for (k, r) in runs.iter_mut().enumerate() {
                compositor.set_dispatch_limit(Some(k));
                r.push(frame.run(ctx, &mut compositor, false)?.0);
            }
        }
        compositor.set_dispatch_limit(None);
        let medians: Vec<f64> = runs.iter_mut().map(|r| median(r)).collect();
        let mut passes: Vec<(String, f64, usize)> = Vec::new();
        for (k, name) in names.iter().enumerate() {
            let ms = medians[k + 1] - medians[k];
            match passes.iter_mut().find(|p| p.0 == *name) {
                Some(p) => {
                    p.1 += ms;
                    p.2 += 1;
                }
                None => passes.push((name.to_string(), ms, 1)),
            }
        }
        out.push(PassProfile {
            scene: sd.name.clone(),
            frame_ms: medians[names.len()],
            empty_ms: medians[0],
            passes,
            bytes_per_pixel,
            floor_bytes_per_pixel,
        });
    }
    Ok(out)
}

fn pass_profile_section(profiles: &[PassProfile]) -> String {
    let mut s = String::new();
    if profiles.is_empty() {
        return s;
    }
    let _ = writeln!(s, "\n## Where a balanced frame goes on this software adapter (ms, prefix differences)\n");
    let mut names: Vec<String> = Vec::new();
    for p in profiles {
        for (n, _, _) in &p.passes {
            if !names.contains(n) {
                names.push(n.clone());
            }
        }
    }
    let _ =
        writeln!(s, "| entry point | {} |", profiles.iter().map(|p| p.scene.as_str()).collect::<Vec<_>>().join(" | "));
    let _ = writeln!(s, "|---|{}", "---|".repeat(profiles.len()));
    for n in &names {
        let cells: Vec<String> = profiles
            .iter()
            .map(|p| match p.passes.iter().find(|q| &q.0 == n) {
                Some((_, ms, count)) => {
                    let share = 100.0 * ms / (p.frame_ms - p.empty_ms).max(1e-9);
                    let bytes = p.bytes_per_pixel.iter().find(|q| &q.0 == n).map_or(0.0, |q| q.1);
                    format!("{ms:.1} ({share:.0} %, {count}×) · {bytes:.0} B/px")
                }
                None => "—".into(),
            })
            .collect();
        let _ = writeln!(s, "| {n} | {} |", cells.join(" | "));
    }
    let totals: Vec<String> = profiles
        .iter()
        .map(|p| {
            let moved: f64 = p.bytes_per_pixel.iter().map(|q| q.1).sum();
            format!(
                "{:.1} (empty {:.1}) · {moved:.0} B/px, floor {:.0}, ×{:.1}",
                p.frame_ms,
                p.empty_ms,
                p.floor_bytes_per_pixel,
                moved / p.floor_bytes_per_pixel.max(1e-9)
            )
        })
        .collect();
    let _ = writeln!(s, "| whole frame | {} |", totals.join(" | "));
    let _ = writeln!(
        s,
        "\nThe frame is recorded up to its k-th dispatch (`Compositor::set_dispatch_limit`) for every k, each cut timed in interleaved rounds; a dispatch's time is the difference of consecutive cuts' medians (so it can read slightly negative), summed per entry point (× dispatches). The share is of the frame less an empty one (submission and wait). B/px: bytes read and written per frame pixel by the compulsory-traffic model (every bound texture read once per invocation, every storage texture written once; `epbr_gpu::PassTraffic`), summed over the entry point's dispatches; the floor reads every input once and writes the image once, and × is the frame's traffic over it."
    );
    s
}
