//! Per-pass micro benchmarks (criterion): the CPU reference passes on the synthetic
//! scene, the split-sum table generation, and the full GPU composite where an adapter
//! exists. `cargo bench -p epbr-gpu`; the trade study is `epbr-bench`.

#![allow(missing_docs)] // criterion_group!/criterion_main! generate undocumented items
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use epbr_core::lut::{LutSettings, SplitSumLut};
use epbr_core::reference::{self, Geometry};
use epbr_core::settings::KernelMode;
use epbr_core::Settings;
use glam::Vec4;

fn cpu_passes(c: &mut Criterion) {
    let scene = epbr_core::synthetic::scene(320, 240);
    let settings = Settings::default();
    let (dm, db) = reference::travel_distances(&scene, &settings, None);
    let fp = reference::footprint(&scene, &settings, &dm, &db);
    let kernels: Vec<_> = fp.iter().map(|f| f.mirror).collect();
    let geometry = Geometry::of(&scene);
    let mirror: Vec<Vec4> =
        scene.channels.mirror.as_ref().map(|m| m.iter().map(|v| v.extend(1.0)).collect()).unwrap_or_default();
    let lut = SplitSumLut::cached(settings.lut);
    let radiance = reference::estimate_radiance(&scene, &lut, &settings);
    let mut g = c.benchmark_group("cpu 320x240");
    g.sample_size(10);
    g.bench_function("footprint", |b| b.iter(|| reference::footprint(&scene, &settings, &dm, &db)));
    g.bench_function("blur_vertical", |b| {
        b.iter(|| reference::blur_vertical(&scene, Some(&geometry), None, &mirror, &kernels, &settings))
    });
    g.bench_function("blur_horizontal", |b| {
        b.iter(|| reference::blur_horizontal(&scene, Some(&geometry), None, &mirror, &kernels, &settings))
    });
    let plain: Vec<_> = mirror.iter().map(|v| v.truncate()).collect();
    g.bench_function("fill_pull", |b| b.iter(|| reference::fill_pull(&scene, &geometry, &plain, &settings)));
    let pyramid = reference::fill_pull(&scene, &geometry, &plain, &settings);
    g.bench_function("fill_push", |b| b.iter(|| reference::fill_push(&scene, &pyramid, &settings)));
    let fill = reference::fill_push(&scene, &pyramid, &settings);
    g.bench_function("blur_vertical pull-push", |b| {
        b.iter(|| reference::blur_vertical(&scene, Some(&geometry), Some(&fill), &mirror, &kernels, &settings))
    });
    g.bench_function("composite", |b| {
        let m: Vec<_> = mirror.iter().map(|v| v.truncate()).collect();
        b.iter(|| reference::composite(&scene, &lut, &settings, &m, &m))
    });
    for hiz in [false, true] {
        let mut s = settings;
        s.ssrt.hiz = hiz;
        g.bench_with_input(BenchmarkId::new("trace_mirror", if hiz { "hiz" } else { "linear" }), &s, |b, s| {
            b.iter(|| reference::trace_mirror(&scene, &radiance, s, None))
        });
    }
    g.finish();

    let small = epbr_core::synthetic::scene(80, 60);
    let mut g = c.benchmark_group("cpu 80x60 kernel");
    g.sample_size(10);
    for mode in [KernelMode::Separable, KernelMode::Exact2d] {
        let s = Settings { kernel_mode: mode, ..Settings::default() };
        g.bench_with_input(BenchmarkId::new("composite_scene", format!("{mode:?}")), &s, |b, s| {
            b.iter(|| reference::composite_scene(&small, s))
        });
    }
    g.finish();

    let mut g = c.benchmark_group("lut");
    g.sample_size(10);
    for size in [16u32, 32] {
        g.bench_with_input(BenchmarkId::new("generate", size), &size, |b, &size| {
            b.iter(|| SplitSumLut::generate(LutSettings { size, ..LutSettings::default() }))
        });
    }
    g.finish();
}

fn gpu_frame(c: &mut Criterion) {
    let Ok(ctx) = epbr_gpu::Context::headless() else {
        eprintln!("no GPU adapter: GPU benchmarks skipped");
        return;
    };
    let mut g = c.benchmark_group(format!("gpu frame ({})", ctx.adapter));
    g.sample_size(10);
    for (w, h) in [(320usize, 240usize), (1280, 720)] {
        let scene = epbr_core::synthetic::scene(w, h);
        let frame = epbr_gpu::context::PreparedFrame::new(&ctx, &scene, &Settings::default()).expect("upload");
        for (label, settings) in [
            ("composite", Settings::default()),
            (
                "composite pull-push",
                Settings { hole_fill: epbr_core::settings::HoleFill::PullPush, ..Settings::default() },
            ),
        ] {
            let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, settings).expect("compositor");
            g.bench_function(BenchmarkId::new(label, format!("{w}x{h}")), |b| {
                b.iter(|| frame.run(&ctx, &mut compositor, false).expect("run"))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, cpu_passes, gpu_frame);
criterion_main!(benches);
