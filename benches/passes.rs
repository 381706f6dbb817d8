//! Per-pass micro benchmarks (criterion): the CPU reference passes on the synthetic
//! scene, the split-sum table generation, and the full GPU composite where an adapter
//! exists. `cargo bench -p epbr-gpu`; the trade study is `epbr-bench`.

#![allow(missing_docs)] // criterion_group!/criterion_main! generate undocumented items
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use epbr_core::lut::{LutSettings, SplitSumLut};
use epbr_core::reference::{self, Geometry};
use epbr_core::settings::KernelMode;
use epbr_core::Settings;
use epbr_gpu::wgpu;
use glam::Vec4;

fn cpu_passes(c: &mut Criterion) {
    let scene = epbr_core::synthetic::scene(320, 240);
    let settings = Settings::default();
    let (dm, db) = reference::travel_distances(&scene, &settings, None, None);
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
    let vertical = reference::Blurred { layer: mirror.clone(), root_mean: None };
    g.bench_function("blur_horizontal", |b| {
        b.iter(|| reference::blur_horizontal(&scene, Some(&geometry), None, &vertical, &kernels, &settings))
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
    // The tangent-plane depth test and back-face hits against what they replace.
    let mut steps = settings;
    steps.ssrt.tangent_planes = false;
    let mut march_on = settings;
    march_on.ssrt.back_faces = epbr_core::settings::BackFaceHit::MarchOn;
    for (label, s) in [("linear depth steps", steps), ("linear back faces marched on", march_on)] {
        g.bench_with_input(BenchmarkId::new("trace_mirror", label), &s, |b, s| {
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
        let frame = epbr_gpu::context::PreparedFrame::new(&ctx, &scene, &Settings::default(), epbr_gpu::Precision::F32)
            .expect("upload");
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

/// The cost of the feature check (`Compositor::set_feature_check`): frames driven the way an
/// engine drives them, with the check off and on.
fn gpu_feature_check(c: &mut Criterion) {
    let Ok(ctx) = epbr_gpu::Context::headless() else {
        eprintln!("no GPU adapter: GPU benchmarks skipped");
        return;
    };
    let mut g = c.benchmark_group(format!("gpu feature check ({})", ctx.adapter));
    g.sample_size(10);
    for (w, h) in [(320usize, 240usize), (1280, 720)] {
        let scene = epbr_core::synthetic::scene(w, h);
        let frame = epbr_gpu::context::PreparedFrame::new(&ctx, &scene, &Settings::default(), epbr_gpu::Precision::F32)
            .expect("upload");
        let inputs = frame.inputs().expect("inputs");
        let out = ctx.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("image"),
            size: wgpu::Extent3d { width: w as u32, height: h as u32, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba32Float,
            usage: wgpu::TextureUsages::STORAGE_BINDING,
            view_formats: &[],
        });
        let view = out.create_view(&Default::default());
        let outputs = epbr_gpu::FrameOutputs { image: &view, layers: None };
        for check in [false, true] {
            let mut compositor =
                epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
            compositor.set_feature_check(check);
            let label = if check { "check on" } else { "check off" };
            g.bench_function(BenchmarkId::new(label, format!("{w}x{h}")), |b| {
                b.iter(|| {
                    let mut encoder = ctx.device.create_command_encoder(&Default::default());
                    compositor.encode(&mut encoder, frame.frame(), &inputs, &outputs).expect("encode");
                    ctx.queue.submit([encoder.finish()]);
                    ctx.device.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, cpu_passes, gpu_frame, gpu_feature_check);
criterion_main!(benches);
