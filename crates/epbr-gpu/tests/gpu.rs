//! The wgpu pipeline against the CPU reference, on lavapipe in CI.
//!
//! With `EPBR_REQUIRE_GPU=1` (set by `.ci/run`) a missing adapter fails the tests;
//! otherwise they skip with a reason. On a mismatch the GPU image, the CPU image and a
//! ×16 difference image are written to `target/test-output/`.

#[path = "../../../tests/common/mod.rs"]
mod common;

use epbr_core::io::FolderSource;
use epbr_core::metrics::psnr;
use epbr_core::plan::Pass;
use epbr_core::plan::SceneFeatures;
use epbr_core::reference::composite_scene;
use epbr_core::settings::{HoleFill, KernelShape, TransmissionLobe};
use epbr_core::{ChannelSource, LoadOptions, Scene, Settings};
use epbr_gpu::{Context, Precision};
use glam::Vec3;
use std::path::PathBuf;
use std::sync::OnceLock;

fn context() -> Option<&'static Context> {
    static CTX: OnceLock<Option<Context>> = OnceLock::new();
    CTX.get_or_init(|| match Context::headless() {
        Ok(c) => {
            eprintln!("GPU tests on {}", c.adapter);
            Some(c)
        }
        Err(e) => {
            if std::env::var("EPBR_REQUIRE_GPU").is_ok_and(|v| v == "1") {
                panic!("EPBR_REQUIRE_GPU=1 but {e}");
            }
            eprintln!("skipping GPU test: {e}");
            None
        }
    })
    .as_ref()
}

fn output_dir() -> PathBuf {
    let d = common::repo("target/test-output");
    let _ = std::fs::create_dir_all(&d);
    d
}

/// Error statistics of `gpu` against `cpu`: (max relative, mean relative, 99.9th
/// percentile relative, PSNR in dB with peak max(cpu)). Relative = |g−c| / (|c| + 1e-3·peak).
fn compare(gpu: &[Vec3], cpu: &[Vec3]) -> (f32, f32, f32, f64) {
    let peak = cpu.iter().map(|p| p.max_element()).fold(1e-6f32, f32::max);
    let mut rel: Vec<f32> = gpu
        .iter()
        .zip(cpu)
        .map(|(g, c)| ((*g - *c).abs() / (c.abs() + Vec3::splat(1e-3 * peak))).max_element())
        .collect();
    let mean = rel.iter().sum::<f32>() / rel.len().max(1) as f32;
    rel.sort_by(f32::total_cmp);
    let max = rel.last().copied().unwrap_or(0.0);
    let p999 = rel.get(((rel.len() as f64 - 1.0) * 0.999) as usize).copied().unwrap_or(0.0);
    let scale = |v: &[Vec3]| v.iter().map(|p| *p / peak).collect::<Vec<_>>();
    (max, mean, p999, psnr(&scale(gpu), &scale(cpu)))
}

fn dump(name: &str, scene: &Scene, gpu: &[Vec3], cpu: &[Vec3]) {
    let (w, h) = (scene.channels.width, scene.channels.height);
    let k = epbr_core::metrics::tonemap_scale(cpu);
    let d = output_dir();
    let diff: Vec<Vec3> = gpu.iter().zip(cpu).map(|(g, c)| (*g - *c).abs() * 16.0).collect();
    let _ = epbr_core::io::write_png(
        &d.join(format!("{name}_gpu.png")),
        w,
        h,
        &gpu.iter().map(|p| *p * k).collect::<Vec<_>>(),
        0.0,
    );
    let _ = epbr_core::io::write_png(
        &d.join(format!("{name}_cpu.png")),
        w,
        h,
        &cpu.iter().map(|p| *p * k).collect::<Vec<_>>(),
        0.0,
    );
    let _ = epbr_core::io::write_png(
        &d.join(format!("{name}_diff.png")),
        w,
        h,
        &diff.iter().map(|p| *p * k).collect::<Vec<_>>(),
        0.0,
    );
}

/// GPU vs CPU reference with the stated tolerance: 99.9% of pixels within 1e-3 relative,
/// mean within 1e-4, max abs error within 1e-3 of the image's peak on 99.9% of pixels,
/// PSNR ≥ 70 dB, FLIP mean ≤ 1e-3 (f16: 4e-3, 1e-3, 55 dB, FLIP 5e-3), the FLIP bound at
/// least twice what one sRGB code in one pixel scores at the frame's size ([`flip_of_one_code`]),
/// times the pixels whose 8-bit code differs (tiny frames). (Isolated pixels
/// may differ more where a float comparison — an SSRT hit, a same-surface test — tips
/// the other way; the max relative error is reported.)
fn check(name: &str, scene: &Scene, settings: &Settings, precision: Precision) -> Option<(f32, f32, f32, f64)> {
    check_within(name, scene, settings, precision, None)
}

/// [`check`] with the 99.9th-percentile bound replaced by `p999_bound` (and the mean bound
/// by a tenth of it): probe-traced frames, where f32 trigonometry that differs in the last
/// bits between the CPU and the GPU moves a few equirect lookups across a texel edge or a
/// distance-map silhouette, and the march then finds another surface.
fn check_within(
    name: &str,
    scene: &Scene,
    settings: &Settings,
    precision: Precision,
    p999_bound: Option<f32>,
) -> Option<(f32, f32, f32, f64)> {
    let ctx = context()?;
    let gpu = epbr_gpu::composite_scene(ctx, scene, settings, precision).expect("gpu composite");
    let cpu = composite_scene(scene, settings).expect("cpu composite");
    let stats = compare(&gpu.layers.image, &cpu.layers.image);
    let (max, mean, p999, db) = stats;
    let (w, h) = (scene.channels.width, scene.channels.height);
    let flip = epbr_core::metrics::flip_tonemapped(&gpu.layers.image, &cpu.layers.image, w, h).mean;
    let peak = cpu.layers.image.iter().map(|p| p.max_element()).fold(1e-6f32, f32::max);
    let mut abs: Vec<f32> =
        gpu.layers.image.iter().zip(&cpu.layers.image).map(|(g, c)| (*g - *c).abs().max_element() / peak).collect();
    abs.sort_by(f32::total_cmp);
    let max_abs = abs.last().copied().unwrap_or(0.0);
    let abs_p999 = abs.get(((abs.len() as f64 - 1.0) * 0.999) as usize).copied().unwrap_or(0.0);
    println!(
        "{name}: max rel {max:.2e}, mean {mean:.2e}, p99.9 {p999:.2e}, max abs {max_abs:.2e} (p99.9 {abs_p999:.2e}) of peak, {db:.1} dB, FLIP {flip:.2e}, passes {:?}",
        gpu.dispatched
    );
    let (mut tol_p, mut tol_mean, tol_db, tol_flip, tol_abs): (f32, f32, f64, f32, f32) = match precision {
        Precision::F32 => (1e-3, 1e-4, 70.0, 1e-3, 1e-3),
        _ => (4e-3, 1e-3, 55.0, 5e-3, 4e-3),
    };
    if let Some(b) = p999_bound {
        tol_p = b;
        tol_mean = f32::max(tol_mean, 0.1 * b);
    }
    // On a tiny frame a code step of 8-bit sRGB in one pixel is already that much: the
    // bound is at least twice what a one-code step scores at each pixel whose code a
    // rounding tips (a difference of more than one code scores more).
    let (tipped, code_steps) = code_steps(&gpu.layers.image, &cpu.layers.image, w, h);
    let tol_flip = tol_flip.max(2.0 * flip_of_one_code(w, h)).max(2.0 * code_steps);
    if !(p999 <= tol_p && mean <= tol_mean && db >= tol_db && flip <= tol_flip && abs_p999 <= tol_abs) {
        dump(name, scene, &gpu.layers.image, &cpu.layers.image);
        panic!("{name}: GPU differs from the CPU reference (p99.9 {p999:.2e}, mean {mean:.2e}, abs p99.9 {abs_p999:.2e} of peak, {db:.1} dB, FLIP {flip:.2e} against {tol_flip:.2e} with {tipped} pixels of another 8-bit code); images in target/test-output");
    }
    Some(stats)
}

#[test]
fn synthetic_scenes_match_reference_at_odd_sizes() {
    for (w, h) in [(1, 1), (7, 3), (17, 9), (160, 90)] {
        let scene = epbr_core::synthetic::scene(w, h);
        for precision in [Precision::F32, Precision::F16] {
            check(&format!("synthetic_{w}x{h}_{precision:?}"), &scene, &Settings::default(), precision);
        }
    }
}

/// FLIP's mean over a `width`×`height` mid-grey image with one pixel one sRGB code
/// brighter: the least mean a frame of that size can score above 0 (at 7×3 it is 2.9e-3,
/// at 160×90 5.4e-6), so a FLIP bound below a small multiple of it cannot be asserted.
fn flip_of_one_code(width: usize, height: usize) -> f32 {
    let reference = vec![Vec3::splat(0.18); width * height];
    flip_of_code_step(&reference, width, height, (height / 2) * width + width / 2, true)
}

/// FLIP's mean of `reference` against itself with pixel `i` scaled until its tonemapped
/// 8-bit sRGB code moves by one (`up`: brighter).
fn flip_of_code_step(reference: &[Vec3], width: usize, height: usize, i: usize, up: bool) -> f32 {
    let k = epbr_core::metrics::tonemap_scale(reference);
    let code = |v: Vec3| epbr_core::io::to_srgb8(&[v], k);
    let step = if up { 1.0005 } else { 1.0 / 1.0005 };
    let mut nudged = reference.to_vec();
    while code(nudged[i]) == code(reference[i]) && nudged[i].max_element() > 0.0 && nudged[i].max_element() < 1e30 {
        nudged[i] *= step;
    }
    epbr_core::metrics::flip_tonemapped(&nudged, reference, width, height).mean
}

/// Frames up to this many pixels are tiny: one code step in one pixel moves FLIP's mean
/// by 2.9e-3 at 7×3 and 5.4e-6 at 160×90 ([`flip_of_one_code`]).
const TINY_FRAME: usize = 4096;

/// The pixels whose tonemapped 8-bit sRGB code differs between `test` and `reference`, and
/// on a tiny frame the FLIP mean that a one-code step at each of them scores on its own
/// (the reference with that pixel scaled until its code moves by one toward `test`'s),
/// summed.
fn code_steps(test: &[Vec3], reference: &[Vec3], width: usize, height: usize) -> (usize, f32) {
    let k = epbr_core::metrics::tonemap_scale(reference);
    let code = |v: Vec3| epbr_core::io::to_srgb8(&[v], k);
    let mut tipped = 0;
    let mut sum = 0.0;
    for (i, (t, r)) in test.iter().zip(reference).enumerate() {
        let (ct, cr) = (code(*t), code(*r));
        if ct == cr {
            continue;
        }
        tipped += 1;
        if width * height > TINY_FRAME {
            continue;
        }
        let sum_of = |c: &[u8]| c.iter().map(|&x| u32::from(x)).sum::<u32>();
        sum += flip_of_code_step(reference, width, height, i, sum_of(&ct) > sum_of(&cr));
    }
    (tipped, sum)
}

#[test]
fn large_frame_matches_reference() {
    let scene = epbr_core::synthetic::scene(1921, 1079);
    check("synthetic_1921x1079", &scene, &Settings::default(), Precision::F32);
}

#[test]
fn setting_variants_match_reference() {
    let scene = epbr_core::synthetic::scene(64, 48);
    let base = Settings::default();
    for (name, s) in [
        ("gaussian", Settings { kernel_shape: KernelShape::Gaussian, ..base }),
        ("double_lobe", Settings { transmission_lobe: TransmissionLobe::DoubleInterface, ..base }),
        (
            "lambert_conserving",
            Settings { diffuse: epbr_core::bsdf::DiffuseModel::Lambert, diffuse_energy_conservation: true, ..base },
        ),
        ("few_taps", Settings { taps: 3, ..base }),
        ("marginal_profile", Settings { separable_profile: epbr_core::settings::SeparableProfile::Marginal, ..base }),
        ("schlick_fresnel", Settings { fresnel: epbr_core::settings::Fresnel::Schlick, ..base }),
        (
            "schlick_fresnel_conserving",
            Settings {
                fresnel: epbr_core::settings::Fresnel::Schlick,
                diffuse: epbr_core::bsdf::DiffuseModel::Lambert,
                diffuse_energy_conservation: true,
                ..base
            },
        ),
        ("exact_2d", Settings { kernel_mode: epbr_core::settings::KernelMode::Exact2d, max_radius_px: 16.0, ..base }),
        ("fill_irradiance", Settings { coverage_fill: epbr_core::settings::CoverageFill::Irradiance, ..base }),
        (
            "fill_renormalize",
            Settings { coverage_fill: epbr_core::settings::CoverageFill::Renormalize, coverage_edges: false, ..base },
        ),
        ("pull_push", Settings { hole_fill: HoleFill::PullPush, ..base }),
        ("fill_mean", Settings { coverage_fill: epbr_core::settings::CoverageFill::LobeIrradiance, ..base }),
        (
            "fill_mean_pull_push",
            Settings {
                coverage_fill: epbr_core::settings::CoverageFill::LobeIrradiance,
                hole_fill: HoleFill::PullPush,
                ..base
            },
        ),
        (
            "fill_mean_exact_2d",
            Settings {
                coverage_fill: epbr_core::settings::CoverageFill::LobeIrradiance,
                kernel_mode: epbr_core::settings::KernelMode::Exact2d,
                max_radius_px: 16.0,
                ..base
            },
        ),
        ("tail", Settings { tail_levels: 8, ..base }),
        ("tail_gaussian", Settings { tail_levels: 8, kernel_shape: KernelShape::Gaussian, ..base }),
        ("tail_capped", Settings { tail_levels: 3, max_radius_px: 6.0, ..base }),
        ("tail_nearest", Settings { tail_levels: 8, tail_reads: epbr_core::settings::TailReads::Nearest, ..base }),
        ("tail_two_rings", Settings { tail_levels: 8, tail_rings: 2, ..base }),
        ("tail_mirror_only", Settings { tail_background: false, ..base }),
        ("tail_full_resolution", Settings { tail_finest_level: 0, ..base }),
        ("tail_finest_level_3", Settings { tail_finest_level: 3, ..base }),
        ("tail_finest_level_1", Settings { tail_finest_level: 1, ..base }),
        (
            "tail_full_resolution_nearest",
            Settings { tail_finest_level: 0, tail_reads: epbr_core::settings::TailReads::Nearest, ..base },
        ),
        ("tail_full_resolution_stride_2", Settings { tail_finest_level: 0, tail_stride: 2, ..base }),
        ("tail_stride_2", Settings { tail_stride: 2, ..base }),
        (
            "tail_stride_4_double_lobe",
            Settings { tail_stride: 4, transmission_lobe: TransmissionLobe::DoubleInterface, ..base },
        ),
        (
            "tail_exact_2d",
            Settings {
                tail_levels: 8,
                kernel_mode: epbr_core::settings::KernelMode::Exact2d,
                max_radius_px: 16.0,
                ..base
            },
        ),
        (
            "pull_push_exact_2d",
            Settings {
                hole_fill: HoleFill::PullPush,
                kernel_mode: epbr_core::settings::KernelMode::Exact2d,
                max_radius_px: 16.0,
                ..base
            },
        ),
    ] {
        check(name, &scene, &s, Precision::F32);
    }
    // A stride that divides neither side: the last cells are cut by the frame's edge.
    let odd = epbr_core::synthetic::scene(61, 37);
    check("tail_stride_3_odd_size", &odd, &Settings { tail_stride: 3, ..base }, Precision::F32);
    check("tail_stride_2_f16", &scene, &Settings { tail_stride: 2, ..base }, Precision::F16);
    // No cell on any pixel's surface: most of the frame takes the upsample's fallback list
    // (many workgroups of the indirect dispatch).
    let sieve = epbr_core::synthetic::without_tail_representatives(epbr_core::synthetic::scene(64, 48), 4);
    check("tail_fallback_everywhere", &sieve, &base, Precision::F32);
    // E as the material's own response (Blender's): the coverage fill divides out Burley's.
    let mut shaded = scene.clone();
    shaded.camera.irradiance = epbr_core::camera::IrradianceKind::Shaded;
    let plain = composite_scene(&scene, &base).expect("cpu");
    let shaded_cpu = composite_scene(&shaded, &base).expect("cpu");
    let moved = plain.layers.specular.iter().zip(&shaded_cpu.layers.specular).filter(|(a, b)| a != b).count();
    println!("irradiance shaded: the specular layer moves on {moved} of {} pixels", plain.layers.specular.len());
    assert!(moved > 100, "the shaded fill moved {moved} pixels");
    check("irradiance_shaded", &shaded, &base, Precision::F32);
    check("f16", &scene, &base, Precision::F16);
    if f16_arithmetic_available() {
        check("f16_arithmetic", &scene, &base, Precision::F16Arithmetic);
        let exact = Settings { kernel_mode: epbr_core::settings::KernelMode::Exact2d, max_radius_px: 16.0, ..base };
        check("f16_arithmetic_exact_2d (f32 accumulators)", &scene, &exact, Precision::F16Arithmetic);
        let pull_push = Settings { hole_fill: HoleFill::PullPush, ..base };
        check("f16_arithmetic_pull_push", &scene, &pull_push, Precision::F16Arithmetic);
    }
}

#[test]
fn f16_arithmetic_without_the_feature_is_a_typed_error() {
    if context().is_none() {
        return;
    }
    // A device created without SHADER_F16 on the same adapter.
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapter =
        pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default())).expect("adapter");
    let (device, queue) =
        pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor::default())).expect("plain device");
    assert!(!device.features().contains(wgpu::Features::SHADER_F16));
    let refused = epbr_gpu::Compositor::with_precision(&device, &queue, Settings::default(), Precision::F16Arithmetic);
    assert!(matches!(refused, Err(epbr_gpu::GpuError::MissingFeature(_))), "expected MissingFeature");
    assert!(epbr_gpu::Compositor::with_precision(&device, &queue, Settings::default(), Precision::F16).is_ok());
}

/// Whether the test device has `SHADER_F16` (lavapipe does); says so when it does not.
fn f16_arithmetic_available() -> bool {
    let Some(ctx) = context() else { return false };
    let has = ctx.device.features().contains(wgpu::Features::SHADER_F16);
    if !has {
        eprintln!("{}: no SHADER_F16, Precision::F16Arithmetic not tested", ctx.adapter);
    }
    has
}

/// A given mirror without travel distances: traced a ray per 2×2 cell (the default) and
/// with every pixel's ray, without a probe and with a probe whose distance map answers the
/// rays that find nothing, at an even and an odd size (partial cells).
#[test]
fn given_mirror_distances_match_reference() {
    use epbr_core::settings::DistanceResolution;
    let full = Settings { distance_resolution: DistanceResolution::Full, ..Settings::default() };
    for (w, h) in [(64, 48), (37, 23)] {
        let mut scene = epbr_core::synthetic::scene(w, h);
        scene.channels.mirror_distance = None;
        let plan = epbr_core::plan::Plan::of_scene(&scene, &Settings::default());
        assert!(plan.runs(epbr_core::plan::Pass::TraceDistanceCells) && !plan.runs(epbr_core::plan::Pass::TraceMirror));
        check(&format!("distance_cells_{w}x{h}"), &scene, &Settings::default(), Precision::F32);
        check(&format!("distances_full_{w}x{h}"), &scene, &full, Precision::F32);
        let probed = scene.clone().with_probe(epbr_core::synthetic::probe(64, 32));
        check(&format!("distance_cells_probe_{w}x{h}"), &probed, &Settings::default(), Precision::F32);
        // The cells march linearly whatever `ssrt.hiz` says: no pyramid is built for them.
        let mut hiz = Settings::default();
        hiz.ssrt.hiz = true;
        let plan = epbr_core::plan::Plan::of_scene(&scene, &hiz);
        assert!(plan.runs(epbr_core::plan::Pass::TraceDistanceCells) && !plan.runs(epbr_core::plan::Pass::BuildHiz));
        check(&format!("distance_cells_hiz_{w}x{h}"), &scene, &hiz, Precision::F32);
    }
}

#[test]
fn traced_mirror_matches_reference() {
    let mut scene = epbr_core::synthetic::scene(96, 64);
    scene.channels.mirror = None;
    scene.channels.mirror_distance = None;
    check("ssrt_96x64", &scene, &Settings::default(), Precision::F32);
    let mut hiz = Settings::default();
    hiz.ssrt.hiz = true;
    check("ssrt_hiz_96x64", &scene, &hiz, Precision::F32);
    let odd = {
        let mut s = epbr_core::synthetic::scene(37, 23);
        s.channels.mirror = None;
        s.channels.mirror_distance = None;
        s
    };
    check("ssrt_hiz_37x23", &odd, &hiz, Precision::F32);
    // The depth buffer as steps, and back faces marched past.
    let mut steps = Settings::default();
    steps.ssrt.tangent_planes = false;
    check("ssrt_depth_steps_96x64", &scene, &steps, Precision::F32);
    let mut march_on = Settings::default();
    march_on.ssrt.back_faces = epbr_core::settings::BackFaceHit::MarchOn;
    check("ssrt_back_faces_march_on_96x64", &scene, &march_on, Precision::F32);
    march_on.ssrt.hiz = true;
    check("ssrt_hiz_back_faces_march_on_96x64", &scene, &march_on, Precision::F32);
    // Hits that read their pixel alone.
    let mut nearest = Settings::default();
    nearest.ssrt.hit_filter = epbr_core::settings::HitFilter::Nearest;
    check("ssrt_nearest_hits_96x64", &scene, &nearest, Precision::F32);
    nearest.ssrt.bounces = 3;
    check("ssrt_nearest_hits_3_bounces_96x64", &scene, &nearest, Precision::F32);
    // Strides long enough to go into surfaces deeper than the thickness in one step.
    let mut long_stride = Settings::default();
    long_stride.ssrt.stride_px = 16.0;
    check("ssrt_stride_16_96x64", &scene, &long_stride, Precision::F32);
    // And tracing over the radiance estimate when no radiance image is given.
    scene.channels.radiance = None;
    check("ssrt_diffuse_96x64", &scene, &Settings::default(), Precision::F32);
}

/// HDR through every blur in f32: mirror and background radiance up to the sanitizer's
/// 1e30 must reach the composite unclamped, as in the CPU reference (f16 layers clamp at
/// 65504 by design; f32 layers must not).
#[test]
fn hdr_passes_every_f32_blur_unclamped() {
    let mut scene = epbr_core::synthetic::scene(48, 32);
    let n = scene.channels.len();
    let hot = |i: usize| match i % 7 {
        0 => 1e30,
        1 => 1e12,
        2 => 7e4,
        _ => 1.0,
    };
    scene.channels.mirror = Some((0..n).map(|i| Vec3::splat(hot(i))).collect());
    scene.channels.background = Some((0..n).map(|i| Vec3::splat(hot(i + 3))).collect());
    let exact = Settings { kernel_mode: epbr_core::settings::KernelMode::Exact2d, ..Settings::default() };
    let double = Settings { transmission_lobe: TransmissionLobe::DoubleInterface, ..Settings::default() };
    let pull_push = Settings { hole_fill: HoleFill::PullPush, ..Settings::default() };
    for (name, s) in
        [("separable", Settings::default()), ("exact", exact), ("double", double), ("pull_push", pull_push)]
    {
        let (_, mean, _, _) = check(&format!("hdr_f32_{name}"), &scene, &s, Precision::F32).unwrap_or_default();
        assert!(mean <= 1e-4, "{name}: mean relative error {mean}");
    }
}

#[test]
fn traced_with_probe_matches_reference() {
    let mut scene = epbr_core::synthetic::scene(96, 64).with_probe(epbr_core::synthetic::probe(64, 32));
    scene.channels.mirror = None;
    scene.channels.mirror_distance = None;
    scene.channels.radiance = None;
    let base = Settings::default();
    check_within("probe_parallax_96x64", &scene, &base, Precision::F32, Some(3e-3));
    let mut prefiltered = base;
    prefiltered.probe.prefilter_levels = 6;
    check_within("probe_prefiltered_96x64", &scene, &prefiltered, Precision::F32, Some(3e-3));
    let mut not_reshaded = base;
    not_reshaded.probe.reshade_hits = false;
    check_within("probe_not_reshaded_96x64", &scene, &not_reshaded, Precision::F32, Some(3e-3));
    let mut three = base;
    three.ssrt.bounces = 3;
    check_within("probe_3_bounces_96x64", &scene, &three, Precision::F32, Some(3e-3));
    let mut hiz = base;
    hiz.ssrt.hiz = true;
    check_within("probe_hiz_96x64", &scene, &hiz, Precision::F32, Some(3e-3));
    // Re-shaded hits reflect with Schlick's Fresnel too.
    let schlick = Settings { fresnel: epbr_core::settings::Fresnel::Schlick, ..base };
    check_within("probe_schlick_fresnel_96x64", &scene, &schlick, Precision::F32, Some(3e-3));
    let mut march_on = base;
    march_on.ssrt.back_faces = epbr_core::settings::BackFaceHit::MarchOn;
    check_within("probe_back_faces_march_on_96x64", &scene, &march_on, Precision::F32, Some(3e-3));

    let mut at_infinity = scene.clone();
    if let Some(p) = at_infinity.probe.as_mut() {
        p.distance = None;
    }
    check_within("probe_infinity_96x64", &at_infinity, &base, Precision::F32, Some(3e-3));
    // Emission: a bright patch, in the image and in what SSRT traces.
    let mut lit = scene.clone();
    let n = lit.channels.len();
    lit.channels.emission =
        Some((0..n).map(|i| if i % 96 < 8 { Vec3::new(5.0, 4.0, 3.0) } else { Vec3::ZERO }).collect());
    check_within("probe_emission_96x64", &lit, &base, Precision::F32, Some(3e-3));
    // Thin surfaces (negative distances, hit only from the front) in a third of the map.
    let mut thin = scene.clone();
    if let Some(d) = thin.probe.as_mut().and_then(|p| p.distance.as_mut()) {
        let negated = d.iter_mut().enumerate().filter(|(i, x)| i % 3 == 0 && x.is_finite() && **x > 0.0);
        let count = negated.map(|(_, x)| *x = -*x).count();
        assert!(count > 100, "{count} thin texels");
    }
    check_within("probe_thin_96x64", &thin, &base, Precision::F32, Some(3e-3));
    let odd = {
        let mut s = epbr_core::synthetic::scene(37, 23).with_probe(epbr_core::synthetic::probe(1, 1));
        s.channels.mirror = None;
        s
    };
    check_within("probe_1x1_37x23", &odd, &base, Precision::F32, Some(3e-3));
}

#[test]
fn shared_scenes_match_reference() {
    for name in ["hall", "table", "shopfront", "studio"] {
        if let Some(scene) = common::shared_scene(name) {
            check(name, &scene, &Settings::default(), Precision::F32);
            // The screen-space path: no mirror channel, the probe where the scene has one.
            let mut traced = scene.clone();
            traced.channels.mirror = None;
            traced.channels.mirror_distance = None;
            check_within(&format!("{name}_traced"), &traced, &Settings::default(), Precision::F32, Some(2e-2));
        }
    }
    // The bundled example is always present.
    let scene =
        FolderSource::new(common::repo("assets/shopfront")).load(&LoadOptions::default()).expect("assets").scene;
    check("assets_shopfront", &scene, &Settings::default(), Precision::F32);
    let pull_push = Settings { hole_fill: HoleFill::PullPush, ..Settings::default() };
    check("assets_shopfront_pull_push", &scene, &pull_push, Precision::F32);
    check("assets_shopfront_pull_push_f16", &scene, &pull_push, Precision::F16);
    if f16_arithmetic_available() {
        check("assets_shopfront_f16_arithmetic", &scene, &Settings::default(), Precision::F16Arithmetic);
    }
    let odd = epbr_core::synthetic::scene(37, 23);
    check("pull_push_37x23", &odd, &pull_push, Precision::F32);
    check("pull_push_1x1", &epbr_core::synthetic::scene(1, 1), &pull_push, Precision::F32);
}

/// The extremes matrix on the GPU against the CPU reference, case by case, at radiance
/// scales from 1e-10 to 1e10 and in every precision: 270 material cases (roughness 0 to 1,
/// n·v 0 to 1, metallic and transparency 0, ½, 1) in one frame whose every radiance input
/// (irradiance, mirror, background, emission, the probe) is the scale, with a coverage
/// channel; given and traced (the probe). Tolerance: the parity check's (99.9 % of pixels
/// within 1e-3 relative in f32, 4e-3 with f16 layers; relative to |cpu| + 1e-3 of the
/// frame's peak), and f16 layers kept: pre-exposure puts every scale inside f16's range.
#[test]
fn extremes_matrix_matches_the_cpu_at_every_radiance_scale() {
    let Some(ctx) = context() else { return };
    for scale in [1e-10f32, 1e-5, 1.0, 1e5, 1e10] {
        let given = epbr_core::stability::matrix_frame(scale);
        let mut traced = given.clone();
        traced.channels.mirror = None;
        traced.channels.mirror_distance = None;
        for (label, scene) in [("given", &given), ("traced", &traced)] {
            let cpu = composite_scene(scene, &Settings::default()).expect("cpu");
            for precision in every_precision() {
                let gpu = epbr_gpu::composite_scene(ctx, scene, &Settings::default(), precision).expect("gpu");
                let bad = gpu.layers.image.iter().filter(|p| !p.is_finite() || p.min_element() < 0.0).count();
                let (max, mean, p999, db) = compare(&gpu.layers.image, &cpu.layers.image);
                println!(
                    "extremes x {scale:e} {label} {precision:?} (ran {:?}, pre-exposure {:e}): max rel {max:.2e}, mean {mean:.2e}, p99.9 {p999:.2e}, {db:.1} dB",
                    gpu.precision, gpu.pre_exposure
                );
                assert_eq!(bad, 0, "{scale:e} {label} {precision:?}: non-finite or negative pixels");
                assert_eq!(gpu.precision, precision, "{scale:e} {label}: the range {:?} should fit", gpu.range);
                let tol = if precision == Precision::F32 { 1e-3 } else { 4e-3 };
                assert!(p999 <= tol, "{scale:e} {label} {precision:?}: p99.9 relative error {p999:.2e} > {tol:e}");
            }
        }
    }
}

/// The white furnace on the GPU (E = A_mr = A_bg = 1, albedo 1; every (roughness, n·v,
/// metallic, transparency) case of `epbr_core::stability::furnace` as a pixel of one frame):
/// the energy-conserving Lambert model stays ≤ 1 + 1e-4 (+ f16 rounding, 2⁻¹¹, with f16
/// layers), and every precision's largest value matches the CPU's within that tolerance.
#[test]
fn white_furnace_on_gpu() {
    let Some(ctx) = context() else { return };
    let frame = epbr_core::stability::furnace_frame();
    let conserving = Settings {
        diffuse: epbr_core::bsdf::DiffuseModel::Lambert,
        diffuse_energy_conservation: true,
        fresnel: epbr_core::settings::Fresnel::Schlick,
        ..Settings::default()
    };
    let exact = Settings { fresnel: epbr_core::settings::Fresnel::Exact, ..conserving };
    for (label, settings) in [
        ("energy-conserving Lambert, Schlick Fresnel", conserving),
        ("energy-conserving Lambert, exact Fresnel", exact),
        ("default", Settings::default()),
    ] {
        let cpu = composite_scene(&frame, &settings).expect("cpu");
        let cpu_max = cpu.layers.image.iter().map(|p| p.max_element()).fold(0.0f32, f32::max);
        for precision in every_precision() {
            let gpu = epbr_gpu::composite_scene(ctx, &frame, &settings, precision).expect("gpu");
            let gpu_max = gpu.layers.image.iter().map(|p| p.max_element()).fold(0.0f32, f32::max);
            let tol = if precision == Precision::F32 { 1e-4 } else { 1e-4 + 2f32.powi(-11) };
            println!("white furnace, {label}, {precision:?}: GPU max {gpu_max:.6}, CPU max {cpu_max:.6}");
            assert!((gpu_max - cpu_max).abs() <= tol * cpu_max.max(1.0), "{label} {precision:?}");
            if label.starts_with("energy") {
                assert!(gpu_max <= 1.0 + tol, "{label} {precision:?}: {gpu_max}");
                assert!(gpu_max >= 0.5, "{label} {precision:?}: {gpu_max}: a furnace that lost its light");
            }
        }
    }
}

/// Hostile input: radiance 0, 1e-30, 1, 65504 and 1e30 side by side, and probes of 1e30 and
/// NaN radiance with distances 0, NaN and escaping: every pixel finite and non-negative in
/// every precision, and a frame that wide falls back from f16 layers to f32.
#[test]
fn extremes_matrix_is_finite_on_gpu() {
    let Some(ctx) = context() else { return };
    // Every case is a 3×3 block of one material in one frame: 6 roughness × 5 n·v ×
    // 3 metallic × 3 transparency × 5 radiance = 1350 cases.
    let cases: Vec<(f32, f32, f32, f32, f32)> = epbr_core::stability::cases()
        .into_iter()
        .map(|c| (c.roughness, c.n_dot_v, c.metallic, c.transparency, c.radiance))
        .collect();
    let cols = 45;
    let rows = cases.len().div_ceil(cols);
    let (w, h) = (cols * 3, rows * 3);
    let mut c = epbr_core::Channels::uniform(w, h, Vec3::splat(0.8), 0.5, 2.0);
    c.mirror_distance = Some(vec![1.0; w * h]);
    c.background = Some(vec![Vec3::ZERO; w * h]);
    for (k, &(r, nv, m, t, l)) in cases.iter().enumerate() {
        let (bx, by) = ((k % cols) * 3, (k / cols) * 3);
        for j in by..by + 3 {
            for i in bx..bx + 3 {
                let idx = j * w + i;
                c.roughness[idx] = r;
                c.normal[idx] = Vec3::new((1.0 - nv * nv).sqrt(), 0.0, nv);
                c.metallic[idx] = m;
                c.transparency[idx] = t;
                c.irradiance[idx] = Vec3::splat(l);
                c.mirror.as_mut().expect("mirror")[idx] = Vec3::splat(l);
                c.background.as_mut().expect("bg")[idx] = Vec3::splat(l);
            }
        }
    }
    let scene = Scene::new(epbr_core::Camera::looking_down_z(w, h, 40.0), c).0;
    let pull_push = Settings { hole_fill: HoleFill::PullPush, ..Settings::default() };
    let mut runs =
        vec![(Precision::F32, Settings::default()), (Precision::F16, Settings::default()), (Precision::F32, pull_push)];
    if f16_arithmetic_available() {
        runs.push((Precision::F16Arithmetic, Settings::default()));
    }
    // Traced against a hostile probe: 1e30 and NaN radiance, distances 0, NaN and escaping.
    let mut rad = vec![Vec3::splat(1e30); 8 * 4];
    rad[3] = Vec3::splat(f32::NAN);
    let mut dist = vec![0.0f32; 8 * 4];
    dist[7] = f32::NAN;
    dist[9] = 1e9;
    let hostile = epbr_core::probe::Probe::new(8, 4, rad, Some(dist), Vec3::ZERO, glam::Mat3::IDENTITY).0;
    let mut traced = scene.clone().with_probe(hostile);
    traced.channels.mirror = None;
    traced.channels.mirror_distance = None;
    let one =
        epbr_core::probe::Probe::new(1, 1, vec![Vec3::splat(1e30)], Some(vec![0.0]), Vec3::ZERO, glam::Mat3::IDENTITY)
            .0;
    let traced_1x1 = traced.clone().with_probe(one);
    let mut scenes = vec![("given", &scene); runs.len()];
    runs.push((Precision::F32, Settings::default()));
    scenes.push(("traced, hostile probe", &traced));
    runs.push((Precision::F16, Settings::default()));
    scenes.push(("traced, hostile probe", &traced));
    runs.push((Precision::F32, Settings::default()));
    scenes.push(("traced, 1x1 probe", &traced_1x1));
    for ((precision, settings), (label, scene)) in runs.into_iter().zip(scenes) {
        let out = epbr_gpu::composite_scene(ctx, scene, &settings, precision).expect("gpu");
        let bad = out.layers.image.iter().filter(|p| !p.is_finite() || p.min_element() < 0.0).count();
        println!(
            "GPU extremes {label} {precision:?} hole fill {:?}: {} cases, {bad} non-finite or negative pixels",
            settings.hole_fill,
            cases.len()
        );
        assert_eq!(bad, 0);
        // Radiance 0 to 1e30 in one frame: wider than f16 layers hold.
        assert_eq!(out.precision, Precision::F32, "{label} {precision:?}: range {:?}", out.range);
    }
}

#[test]
fn runs_are_bitwise_deterministic() {
    let Some(ctx) = context() else { return };
    let scene = epbr_core::synthetic::scene(80, 60);
    let a = epbr_gpu::composite_scene(ctx, &scene, &Settings::default(), Precision::F32).expect("gpu");
    let b = epbr_gpu::composite_scene(ctx, &scene, &Settings::default(), Precision::F32).expect("gpu");
    let bits = |v: &[Vec3]| v.iter().flat_map(|p| p.to_array().map(f32::to_bits)).collect::<Vec<_>>();
    assert_eq!(bits(&a.layers.image), bits(&b.layers.image));
}

#[test]
fn passes_a_scene_does_not_need_are_not_dispatched() {
    let Some(ctx) = context() else { return };
    let mut opaque = epbr_core::synthetic::scene(32, 24);
    opaque.channels.transparency.iter_mut().for_each(|t| *t = 0.0);
    let out = epbr_gpu::composite_scene(ctx, &opaque, &Settings::default(), Precision::F32).expect("gpu");
    // The tail's pyramid: 32×24 pads to 32×32, 5 levels (one base pull, four more).
    let tail_pull = ["tail_pull_base", "tail_pull", "tail_pull", "tail_pull", "tail_pull"];
    // The default gathers the tail at one pixel of each 4×4 cell and spreads it; the
    // pixels with no cell on their surface gather their own (one indirect dispatch).
    let tailed_blur = |v: &mut Vec<&str>| {
        v.extend(tail_pull);
        v.extend(["blur_vertical", "blur_horizontal", "blur_tail_coarse", "blur_tail_upsample", "blur_tail_fallback"]);
    };
    let mut expected = vec!["footprint"];
    tailed_blur(&mut expected);
    expected.push("composite");
    assert_eq!(out.dispatched, expected);
    let every_pixel = Settings { tail_stride: 1, ..Settings::default() };
    let out = epbr_gpu::composite_scene(ctx, &opaque, &every_pixel, Precision::F32).expect("gpu");
    let mut expected = vec!["footprint"];
    expected.extend(tail_pull);
    expected.extend(["blur_vertical", "blur_horizontal", "blur_tail", "composite"]);
    assert_eq!(out.dispatched, expected, "tail at every pixel");
    let untailed = Settings { tail_levels: 0, ..Settings::default() };
    let out = epbr_gpu::composite_scene(ctx, &opaque, &untailed, Precision::F32).expect("gpu");
    assert_eq!(out.dispatched, vec!["footprint", "blur_vertical", "blur_horizontal", "composite"], "tail off");

    let glass = epbr_core::synthetic::scene(32, 24);
    let out = epbr_gpu::composite_scene(ctx, &glass, &Settings::default(), Precision::F32).expect("gpu");
    // The mirror blur with its tail, then the background's blur with its own.
    let mut expected = vec!["footprint"];
    tailed_blur(&mut expected);
    tailed_blur(&mut expected);
    expected.push("composite");
    assert_eq!(out.dispatched, expected);
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    epbr_gpu::context::composite_with(ctx, &mut compositor, &glass).expect("gpu");
    let passes = |p: Pass| compositor.dispatched_passes().iter().filter(|q| **q == Some(p)).count();
    assert_eq!((passes(Pass::TailPullBackground), passes(Pass::BlurBackgroundTail)), (5, 3));
    assert!(!out.dispatched.contains(&"trace_mirror"), "mirror is given: no SSRT");

    let double = Settings { transmission_lobe: TransmissionLobe::DoubleInterface, ..Settings::default() };
    let out = epbr_gpu::composite_scene(ctx, &glass, &double, Precision::F32).expect("gpu");
    // Two transmission blurs, each with its tail.
    let mut expected = vec!["footprint"];
    (0..3).for_each(|_| tailed_blur(&mut expected));
    expected.push("composite");
    assert_eq!(out.dispatched, expected);

    // Pull-push: one pull per pyramid level (32×24 pads to 32×32: 5 levels, the first from
    // the image), one push. Dispatches are named after their entry points.
    let pull_push = Settings { hole_fill: HoleFill::PullPush, ..Settings::default() };
    let out = epbr_gpu::composite_scene(ctx, &opaque, &pull_push, Precision::F32).expect("gpu");
    let mut expected = vec!["footprint"];
    expected.push("fill_pull_base");
    expected.extend(["fill_pull"; 4]);
    expected.push("fill_push");
    tailed_blur(&mut expected);
    expected.push("composite");
    assert_eq!(out.dispatched, expected);

    let mut smooth = opaque.clone();
    smooth.channels.roughness.iter_mut().for_each(|r| *r = 0.0);
    let out = epbr_gpu::composite_scene(ctx, &smooth, &Settings::default(), Precision::F32).expect("gpu");
    assert_eq!(out.dispatched, vec!["composite"], "smooth opaque scene needs no blur");

    let mut traced = opaque.clone();
    traced.channels.mirror = None;
    // The Hi-Z march (the default) first builds its min-depth pyramid: 32×24 pads to
    // 32×32, its base and five more levels.
    let hiz_trace = ["build_hiz", "build_hiz_level", "build_hiz_level", "build_hiz_level", "build_hiz_level"];
    let hiz_trace: Vec<&str> = hiz_trace.into_iter().chain(["build_hiz_level", "trace_mirror_hiz"]).collect();
    let out = epbr_gpu::composite_scene(ctx, &traced, &Settings::default(), Precision::F32).expect("gpu");
    assert_eq!(out.dispatched[..hiz_trace.len()], hiz_trace, "radiance given: no diffuse pre-pass");
    let mut linear = Settings::default();
    linear.ssrt.hiz = false;
    let out = epbr_gpu::composite_scene(ctx, &traced, &linear, Precision::F32).expect("gpu");
    assert_eq!(out.dispatched[0], "trace_mirror", "linear march: no pyramid, no diffuse pre-pass");

    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    epbr_gpu::context::composite_with(ctx, &mut compositor, &smooth).expect("gpu");
    assert_eq!(compositor.pipelines_built(), 1, "only the composite pipeline is built");

    // A probe is prepared once: import, one downsample per mip (64×32: 7 mips), one
    // prefilter per level above 0 (6 levels), the probe's irradiance.
    let with_probe = traced.clone().with_probe(epbr_core::synthetic::probe(64, 32));
    let mut prefiltered = Settings::default();
    prefiltered.probe.prefilter_levels = 6;
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, prefiltered).expect("compositor");
    let uploaded =
        epbr_gpu::context::GpuScene::upload(ctx, &with_probe, &Settings::default(), Precision::F32).expect("upload");
    uploaded.install_probe(ctx, &mut compositor).expect("probe");
    let mut expected = vec!["probe_import"];
    expected.extend(["probe_downsample"; 6]);
    expected.extend(["prefilter_probe"; 5]);
    expected.push("irradiance_probe");
    assert_eq!(compositor.dispatched(), expected.as_slice());
    // Each further bounce is one gather, one mirror blur pair and one composite.
    for bounces in [1u32, 2, 3] {
        let mut s = Settings::default();
        s.ssrt.bounces = bounces;
        let out = epbr_gpu::composite_scene(ctx, &with_probe, &s, Precision::F32).expect("gpu");
        let mut expected = hiz_trace.clone();
        expected.push("footprint");
        tailed_blur(&mut expected);
        expected.push("composite");
        for _ in 1..bounces {
            expected.push("gather_bounce");
            tailed_blur(&mut expected);
            expected.push("composite");
        }
        assert_eq!(out.dispatched, expected, "{bounces} bounces");
    }
    // Prefiltering off (the default): the probe needs only the import and its mips.
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    uploaded.install_probe(ctx, &mut compositor).expect("probe");
    assert!(!compositor.dispatched().iter().any(|p| *p == "prefilter_probe" || *p == "irradiance_probe"));
}

/// The GPU records the plan's steps, in the plan's order: each dispatch belongs to the step
/// that scheduled it (a pyramid's levels collapse into one step), over a matrix of scenes
/// and settings that reaches every GPU pass.
#[test]
fn dispatches_follow_the_plan_step_by_step() {
    let Some(ctx) = context() else { return };
    let glass = epbr_core::synthetic::scene(32, 24);
    let mut traced = glass.clone().with_probe(epbr_core::synthetic::probe(32, 16));
    traced.channels.mirror = None;
    let mut no_radiance = traced.clone();
    no_radiance.channels.radiance = None;
    no_radiance.probe = None;
    let mut cases: Vec<(&str, &epbr_core::Scene, Settings)> = vec![
        ("glass", &glass, Settings::default()),
        ("double", &glass, Settings { transmission_lobe: TransmissionLobe::DoubleInterface, ..Settings::default() }),
        ("exact", &glass, Settings { kernel_mode: epbr_core::settings::KernelMode::Exact2d, ..Settings::default() }),
    ];
    let mut hiz = Settings { hole_fill: HoleFill::PullPush, ..Settings::default() };
    hiz.ssrt.hiz = true;
    hiz.probe.reshade_hits = false;
    hiz.ssrt.bounces = 3;
    cases.push(("traced, hi-z, pull-push, 3 bounces", &traced, hiz));
    cases.push(("traced over the diffuse estimate", &no_radiance, Settings::default()));
    let mut exact_bounces = Settings { kernel_mode: epbr_core::settings::KernelMode::Exact2d, ..Settings::default() };
    exact_bounces.ssrt.bounces = 2;
    cases.push(("traced, exact, 2 bounces", &no_radiance, exact_bounces));
    for (label, scene, settings) in cases {
        let plan = epbr_core::plan::Plan::new(epbr_core::plan::SceneFeatures::of_scene(scene), &settings);
        let planned: Vec<Pass> = plan
            .steps
            .iter()
            .map(|s| s.pass)
            .filter(|p| !matches!(p, Pass::ProbeDownsample | Pass::PrefilterProbe))
            .collect();
        let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, settings).expect("compositor");
        epbr_gpu::context::composite_with(ctx, &mut compositor, scene).expect("gpu");
        let mut recorded: Vec<Pass> = Vec::new();
        for (k, p) in compositor.dispatched_passes().iter().enumerate() {
            let p = p.unwrap_or_else(|| panic!("{label}: dispatch {} has no plan step", compositor.dispatched()[k]));
            // One step, several dispatches: a pyramid's levels, a strided tail's two halves.
            let chain = matches!(
                p,
                Pass::BuildHiz
                    | Pass::FillPull
                    | Pass::TailPull
                    | Pass::TailPullBackground
                    | Pass::BlurMirrorTail
                    | Pass::BlurBackgroundTail
            );
            if !(chain && recorded.last() == Some(&p)) {
                recorded.push(p);
            }
        }
        assert_eq!(recorded, planned, "{label}: {:?}", compositor.dispatched());
    }
}

#[test]
fn timestamps_name_every_pass() {
    let Some(ctx) = context() else { return };
    let scene = epbr_core::synthetic::scene(64, 48);
    let out = epbr_gpu::composite_scene(ctx, &scene, &Settings::default(), Precision::F32).expect("gpu");
    if ctx.device.features().contains(wgpu::Features::TIMESTAMP_QUERY) {
        assert_eq!(out.timings.len(), out.dispatched.len());
        assert!(out.timings.iter().all(|t| t.ms.is_finite() && t.ms >= 0.0));
    }
    // Every dispatch (hence every timing) is named after its shader entry point.
    let entry_points: Vec<String> = epbr_gpu::shaders::all_variants()
        .iter()
        .flat_map(|(_, src)| {
            naga::front::wgsl::parse_str(src).expect("parses").entry_points.into_iter().map(|e| e.name)
        })
        .collect();
    let mut traced = scene.clone().with_probe(epbr_core::synthetic::probe(32, 16));
    traced.channels.mirror = None;
    let mut s = Settings { hole_fill: HoleFill::PullPush, ..Settings::default() };
    s.ssrt.hiz = true;
    s.probe.reshade_hits = false;
    s.probe.prefilter_levels = 4;
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, s).expect("compositor");
    let uploaded =
        epbr_gpu::context::GpuScene::upload(ctx, &traced, &Settings::default(), Precision::F32).expect("upload");
    uploaded.install_probe(ctx, &mut compositor).expect("probe");
    let mut names: Vec<&str> = compositor.dispatched().to_vec();
    let out = epbr_gpu::context::composite_with(ctx, &mut compositor, &traced).expect("gpu");
    names.extend(out.dispatched.iter().copied());
    for n in ["build_hiz", "build_hiz_level", "fill_pull_base", "fill_pull", "gather_bounce", "prefilter_probe"] {
        assert!(names.contains(&n), "{n} not dispatched: {names:?}");
    }
    for n in names {
        assert!(entry_points.iter().any(|e| e == n), "dispatch {n} is no entry point");
    }
}

#[test]
fn too_large_frames_are_refused() {
    let Some(ctx) = context() else { return };
    let limit = ctx.device.limits().max_texture_dimension_2d;
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    let frame = epbr_gpu::Frame {
        width: limit + 1,
        height: 1,
        fov_y: 1.0,
        max_depth: 1.0,
        features: epbr_core::plan::SceneFeatures::from_channels(&epbr_core::Channels::uniform(
            1,
            1,
            Vec3::ONE,
            0.5,
            1.0,
        )),
        camera_to_world: glam::Mat4::IDENTITY,
        hardware_depth: None,
        depth_in_normal_w: false,
        pre_exposure: 1.0,
    };
    let t = plain_texture(
        &ctx.device,
        "test texture",
        (1, 1),
        wgpu::TextureFormat::Rgba32Float,
        wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::STORAGE_BINDING,
    );
    let v = t.create_view(&Default::default());
    let inputs = epbr_gpu::FrameInputs {
        albedo: &v,
        normal: &v,
        depth: &v,
        material: &v,
        material_channels: epbr_gpu::MaterialChannels::RGBA,
        irradiance: &v,
        mirror: Some(&v),
        background: None,
        distances: None,
        radiance: None,
        emission: None,
    };
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    let err = compositor.encode(&mut encoder, &frame, &inputs, &epbr_gpu::FrameOutputs { image: &v, layers: None });
    assert!(matches!(err, Err(epbr_gpu::GpuError::LimitsExceeded { .. })), "{:?}", err.err());
}

#[test]
fn unusable_textures_are_typed_errors() {
    let Some(ctx) = context() else { return };
    let scene = epbr_core::synthetic::scene(8, 6);
    let frame = epbr_gpu::Frame {
        width: 8,
        height: 6,
        fov_y: scene.camera.fov_y,
        max_depth: 10.0,
        features: epbr_core::plan::SceneFeatures::from_channels(&scene.channels),
        camera_to_world: glam::Mat4::IDENTITY,
        hardware_depth: None,
        depth_in_normal_w: false,
        pre_exposure: 1.0,
    };
    let texture = |w: u32, h: u32, format: wgpu::TextureFormat, usage: wgpu::TextureUsages| {
        ctx.device
            .create_texture(&wgpu::TextureDescriptor {
                label: None,
                size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
            .create_view(&Default::default())
    };
    let sampled = wgpu::TextureUsages::TEXTURE_BINDING;
    let good = texture(8, 6, wgpu::TextureFormat::Rgba16Float, sampled);
    let small = texture(4, 6, wgpu::TextureFormat::Rgba16Float, sampled);
    let out_ok = texture(8, 6, wgpu::TextureFormat::Rgba32Float, wgpu::TextureUsages::STORAGE_BINDING);
    let out_bad = texture(8, 6, wgpu::TextureFormat::Rgba8Unorm, wgpu::TextureUsages::STORAGE_BINDING);
    let inputs = |albedo| epbr_gpu::FrameInputs {
        albedo,
        normal: &good,
        depth: &good,
        material: &good,
        material_channels: epbr_gpu::MaterialChannels::RGBA,
        irradiance: &good,
        mirror: Some(&good),
        background: Some(&good),
        distances: Some(&good),
        radiance: None,
        emission: None,
    };
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    let r = compositor.encode(
        &mut encoder,
        &frame,
        &inputs(&small),
        &epbr_gpu::FrameOutputs { image: &out_ok, layers: None },
    );
    assert!(matches!(r, Err(epbr_gpu::GpuError::InvalidTexture { name: "albedo", .. })), "{:?}", r.err());
    let r = compositor.encode(
        &mut encoder,
        &frame,
        &inputs(&good),
        &epbr_gpu::FrameOutputs { image: &out_bad, layers: None },
    );
    assert!(matches!(r, Err(epbr_gpu::GpuError::InvalidTexture { name: "image", .. })), "{:?}", r.err());
    // Distances in an f16 normal's alpha would lose precision: refused.
    let r = compositor.encode(
        &mut encoder,
        &epbr_gpu::Frame { depth_in_normal_w: true, ..frame },
        &inputs(&good),
        &epbr_gpu::FrameOutputs { image: &out_ok, layers: None },
    );
    assert!(matches!(r, Err(epbr_gpu::GpuError::InvalidTexture { name: "normal", .. })), "{:?}", r.err());
    // The same texture as an input and the output: refused before anything is recorded
    // (wgpu would report the usage conflict only when the caller's encoder is finished).
    let both = plain_texture(
        &ctx.device,
        "test texture",
        (8, 6),
        wgpu::TextureFormat::Rgba32Float,
        wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::TEXTURE_BINDING,
    );
    let both_view = both.create_view(&Default::default());
    let mut aliased = inputs(&good);
    aliased.irradiance = &both_view;
    let r =
        compositor.encode(&mut encoder, &frame, &aliased, &epbr_gpu::FrameOutputs { image: &both_view, layers: None });
    assert!(
        matches!(&r, Err(epbr_gpu::GpuError::InvalidTexture { name: "image", reason }) if reason.contains("irradiance")),
        "{:?}",
        r.err()
    );
    // A NaN field of view and a negative scene extent.
    for bad in [epbr_gpu::Frame { fov_y: f32::NAN, ..frame }, epbr_gpu::Frame { max_depth: -1.0, ..frame }] {
        let r = compositor.encode(
            &mut encoder,
            &bad,
            &inputs(&good),
            &epbr_gpu::FrameOutputs { image: &out_ok, layers: None },
        );
        assert!(matches!(r, Err(epbr_gpu::GpuError::InvalidFrame(_))), "{:?}", r.err());
    }
    // Rgba16Float inputs are fine: the same frame encodes, and after every refusal above
    // the caller's encoder still finishes and submits.
    let r = compositor.encode(
        &mut encoder,
        &frame,
        &inputs(&good),
        &epbr_gpu::FrameOutputs { image: &out_ok, layers: None },
    );
    assert!(r.is_ok(), "{:?}", r.err());
    ctx.queue.submit([encoder.finish()]);
}

/// The probe passes (`probe_import`, `probe_downsample`, `prefilter_probe`,
/// `irradiance_probe`) against `epbr_core::reference::probe`, and a cube probe
/// (`probe_import_cube`) against its CPU twin.
#[test]
fn probe_passes_match_reference() {
    use epbr_core::probe::cube_texel_dir;
    use epbr_core::reference::probe::{build_pyramid, probe_import_cube};
    use wgpu::util::DeviceExt;
    let Some(ctx) = context() else { return };
    let mut settings = Settings::default();
    settings.probe.prefilter_levels = 6;
    let probe = epbr_core::synthetic::probe(64, 32);
    let pyramid = build_pyramid(&probe, settings.probe.prefilter_levels, settings.probe.prefilter_samples);
    let scene = {
        let mut s = epbr_core::synthetic::scene(8, 6).with_probe(probe.clone());
        s.channels.mirror = None;
        s
    };
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, settings).expect("compositor");
    let out = epbr_gpu::context::composite_with(ctx, &mut compositor, &scene).expect("composite");
    let [mips, _, prefiltered, irradiance] = compositor.probe_textures().expect("probe installed");
    // The installed probe carries the frame's pre-exposure (a power of two: exact).
    let db = |g: &[Vec3], c: &[Vec3]| compare(&g.iter().map(|v| *v / out.pre_exposure).collect::<Vec<_>>(), c).3;
    for l in 0..mips.mip_level_count() {
        let g = epbr_gpu::context::download_level(ctx, mips, l).expect("download");
        assert!(db(&g, &pyramid.mips[l as usize].texels) > 120.0, "box mip {l}");
    }
    for l in 0..prefiltered.mip_level_count() {
        let g = epbr_gpu::context::download_level(ctx, prefiltered, l).expect("download");
        let d = db(&g, &pyramid.prefiltered[l as usize].texels);
        println!("prefiltered level {l}: {d:.1} dB");
        assert!(d > 80.0, "prefiltered level {l}: {d:.1} dB");
    }
    let g = epbr_gpu::context::download(ctx, irradiance).expect("download");
    let d = db(&g, &pyramid.irradiance.texels);
    println!("irradiance: {d:.1} dB");
    assert!(d > 80.0, "irradiance {d:.1} dB");

    // A cube probe of the same environment: faces sampled from the equirect.
    let size = 16usize;
    let faces: [Vec<Vec3>; 6] = std::array::from_fn(|f| {
        (0..size * size).map(|k| probe.radiance.sample(cube_texel_dir(f, k % size, k / size, size))).collect()
    });
    let cpu = probe_import_cube(&faces, size);
    let data: Vec<[f32; 4]> = faces.iter().flatten().map(|v| [v.x, v.y, v.z, 1.0]).collect();
    let cube = ctx.device.create_texture_with_data(
        &ctx.queue,
        &wgpu::TextureDescriptor {
            label: Some("cube probe"),
            size: wgpu::Extent3d { width: size as u32, height: size as u32, depth_or_array_layers: 6 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba32Float,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        },
        wgpu::util::TextureDataOrder::LayerMajor,
        bytemuck::cast_slice(&data),
    );
    let cube_view = as_cube_view(&cube);
    let input = cube_at_origin(&cube_view);
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    compositor.set_probe(&mut encoder, &input).expect("cube probe");
    ctx.queue.submit([encoder.finish()]);
    let [mips, ..] = compositor.probe_textures().expect("cube installed");
    assert_eq!((mips.width(), mips.height()), (4 * size as u32, 2 * size as u32));
    let gpu = epbr_gpu::context::download(ctx, mips).expect("download");
    // Nearest-texel face selection may tip at a face edge: 99% of texels are exact.
    let exact = gpu.iter().zip(&cpu.texels).filter(|(g, c)| (**g - **c).abs().max_element() <= 1e-5).count();
    println!("cube import: {exact}/{} texels exact", gpu.len());
    assert!(exact as f64 >= 0.99 * gpu.len() as f64, "{exact}/{} texels", gpu.len());
}

/// A lost device becomes `GpuError::DeviceLost` from every call of the headless context,
/// including a frame prepared before the loss (whose encode then meets invalid resources:
/// without the compositor's error scopes wgpu's default handler panicked there).
#[test]
fn a_lost_device_is_a_typed_error() {
    if context().is_none() {
        return;
    }
    let ctx = Context::headless().expect("a second device");
    let scene = epbr_core::synthetic::scene(16, 12);
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    let prepared =
        epbr_gpu::context::PreparedFrame::new(&ctx, &scene, &Settings::default(), Precision::F32).expect("upload");
    prepared.run(&ctx, &mut compositor, true).expect("a frame before the loss");
    ctx.device.destroy();
    let lost = |r: Result<(), epbr_gpu::GpuError>, what: &str| match r {
        Err(epbr_gpu::GpuError::DeviceLost(why)) => assert!(why.contains("Destroyed"), "{what}: {why}"),
        other => panic!("{what}: {other:?}"),
    };
    lost(prepared.run(&ctx, &mut compositor, true).map(|_| ()), "a prepared frame");
    lost(prepared.layers(&ctx).map(|_| ()), "its download");
    lost(epbr_gpu::context::composite_with(&ctx, &mut compositor, &scene).map(|_| ()), "a new frame");
    let mut fresh = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    lost(epbr_gpu::context::composite_with(&ctx, &mut fresh, &scene).map(|_| ()), "a new compositor");
}

/// What the adapter cannot hold is a typed error, not a panic: a frame wider than the
/// device's texture limit, a readback larger than its buffer limit (a device asked for
/// small limits reaches both with small inputs), and a probe whose mip chain is larger
/// than one allocation may be (lavapipe allocates at most 2 GiB at once; a 4096² cube
/// resamples to a 16384×8192 RGBA32F chain of 2.7 GiB).
#[test]
fn allocations_too_large_for_the_adapter_are_typed_errors() {
    let Some(shared) = context() else { return };
    let small = Context::headless_with_limits(|adapter| wgpu::Limits {
        max_texture_dimension_2d: 64,
        max_buffer_size: 32 * 1024,
        max_storage_buffer_binding_size: 32 * 1024,
        max_uniform_buffer_binding_size: 16 * 1024,
        ..wgpu::Limits::default().using_resolution(adapter.clone())
    })
    .expect("a device with small limits");
    let mut compositor =
        epbr_gpu::Compositor::new(&small.device, &small.queue, Settings::default()).expect("compositor");
    match epbr_gpu::context::composite_with(&small, &mut compositor, &epbr_core::synthetic::scene(96, 48)) {
        Err(epbr_gpu::GpuError::LimitsExceeded { what, value: 96, limit: 64 }) => assert_eq!(what, "image width"),
        other => panic!("96×48 on a 64-texel device: {:?}", other.map(|_| ())),
    }
    // 64×48 fits the textures; its 48 KiB readback does not fit 32 KiB buffers.
    match epbr_gpu::context::composite_with(&small, &mut compositor, &epbr_core::synthetic::scene(64, 48)) {
        Err(epbr_gpu::GpuError::LimitsExceeded { what, value, limit }) => {
            assert_eq!((what, value, limit), ("readback buffer bytes", 64 * 16 * 48, 32 * 1024));
        }
        other => panic!("64×48 readback: {:?}", other.map(|_| ())),
    }
    // Still usable after both.
    let fits = epbr_gpu::context::composite_with(&small, &mut compositor, &epbr_core::synthetic::scene(16, 12));
    assert!(fits.is_ok(), "{:?}", fits.err());

    let ctx = shared;
    let cube = ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: Some("a 4096² cube probe"),
        size: wgpu::Extent3d { width: 4096, height: 4096, depth_or_array_layers: 6 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::R16Float,
        usage: wgpu::TextureUsages::TEXTURE_BINDING,
        view_formats: &[],
    });
    let cube_view = as_cube_view(&cube);
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    let result = compositor.set_probe(&mut encoder, &cube_at_origin(&cube_view));
    match result {
        Err(epbr_gpu::GpuError::OutOfMemory { what: "probe", bytes }) => {
            assert!(bytes > 2 << 30, "{bytes}");
            assert!(compositor.probe_textures().is_none(), "no probe is installed");
            assert!(compositor.dispatched().is_empty(), "nothing was recorded");
        }
        // A GPU with more memory per allocation holds it.
        Ok(()) if !ctx.software => {}
        other => panic!("4096² cube probe on {}: {other:?}", ctx.adapter),
    }
    ctx.queue.submit([encoder.finish()]);
    drop((cube_view, cube));
    let after = epbr_gpu::context::composite_with(ctx, &mut compositor, &epbr_core::synthetic::scene(16, 12));
    assert!(after.is_ok(), "the compositor works after a failed probe: {:?}", after.err());
}

/// A coverage channel (silhouettes against the sky) mixes each pixel's surface with what
/// shows where nothing is hit, on the GPU as on the CPU: given mirror, traced, and with
/// a shaded (Cycles) irradiance.
#[test]
fn coverage_matches_reference() {
    let mut scene = epbr_core::synthetic::scene(64, 48);
    let (w, h) = (scene.channels.width, scene.channels.height);
    scene.channels.coverage = Some((0..w * h).map(|i| ((i % w) * 7 + (i / w) * 3) as f32 % 5.0 / 4.0).collect());
    if let Some((max, _, p999, db)) = check("coverage", &scene, &Settings::default(), Precision::F32) {
        eprintln!("coverage: max {max:.2e} p99.9 {p999:.2e} {db:.1} dB");
    }
    let mut traced = scene.clone();
    traced.channels.mirror = None;
    traced.channels.radiance = None;
    traced.camera.irradiance = epbr_core::camera::IrradianceKind::Shaded;
    if let Some((max, _, p999, db)) = check("coverage_traced_shaded", &traced, &Settings::default(), Precision::F32) {
        eprintln!("coverage traced: max {max:.2e} p99.9 {p999:.2e} {db:.1} dB");
    }
    // The mix itself: a half-covered pixel is halfway between its surface and the sky.
    let full = composite_scene(&scene_with_coverage(&scene, 1.0), &Settings::default()).expect("cpu").layers.image;
    let half = composite_scene(&scene_with_coverage(&scene, 0.5), &Settings::default()).expect("cpu").layers.image;
    let sky = scene.channels.background.as_ref().expect("background");
    let i = (h / 2) * w + w / 2;
    assert!(scene.channels.is_surface(i));
    let expected = full[i] * 0.5 + sky[i] * 0.5;
    assert!(
        (half[i] - expected).abs().max_element() < 1e-4 * expected.max_element().max(1.0),
        "{:?} vs {expected:?}",
        half[i]
    );
}

fn scene_with_coverage(scene: &Scene, coverage: f32) -> Scene {
    let mut s = scene.clone();
    s.channels.coverage = Some(vec![coverage; s.channels.len()]);
    s
}

/// The profiling cut (`Compositor::set_dispatch_limit`) records a prefix of the pass
/// table, and lifting it records the whole frame again.
#[test]
fn a_dispatch_limit_records_a_prefix_of_the_frame() {
    let Some(ctx) = context() else { return };
    let scene = epbr_core::synthetic::scene(32, 24);
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    epbr_gpu::context::composite_with(ctx, &mut compositor, &scene).expect("gpu");
    let full = compositor.dispatched().to_vec();
    assert!(full.len() > 3, "{full:?}");
    for limit in [0, 3, full.len() - 1] {
        compositor.set_dispatch_limit(Some(limit));
        epbr_gpu::context::composite_with(ctx, &mut compositor, &scene).expect("gpu");
        assert_eq!(compositor.dispatched(), &full[..limit], "limit {limit}");
    }
    compositor.set_dispatch_limit(None);
    let out = epbr_gpu::context::composite_with(ctx, &mut compositor, &scene).expect("gpu");
    assert_eq!(out.dispatched, full);
    let cpu = composite_scene(&scene, &Settings::default()).expect("cpu");
    assert!(psnr(&out.layers.image, &cpu.layers.image) > 100.0, "the whole frame again after the cut");
}

/// A cube view of a six-layer texture.
/// A one-layer, one-mip 2D texture of `w × h`.
fn plain_texture(
    device: &wgpu::Device,
    label: &str,
    (w, h): (u32, u32),
    format: wgpu::TextureFormat,
    usage: wgpu::TextureUsages,
) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
    })
}

fn as_cube_view(cube: &wgpu::Texture) -> wgpu::TextureView {
    cube.create_view(&wgpu::TextureViewDescriptor {
        dimension: Some(wgpu::TextureViewDimension::Cube),
        ..Default::default()
    })
}

/// A cube probe without distances at the world origin, axes aligned.
fn cube_at_origin(radiance: &wgpu::TextureView) -> epbr_gpu::ProbeInput<'_> {
    epbr_gpu::ProbeInput {
        radiance,
        distance: None,
        max_distance: 0.0,
        layout: epbr_gpu::ProbeLayout::Cube,
        position: Vec3::ZERO,
        to_world: glam::Mat3::IDENTITY,
    }
}

/// The project's Blender fixture with its probe (a thin area light in the distance map),
/// GPU against the CPU reference, in f32. The probe march decides hits on nearest-texel
/// distance lookups, so a ray that grazes a texel edge of the light's silhouette can be
/// decided the other way by the last bits of the GPU's trigonometry, and the light is 28×
/// the sky: a few pixels differ a lot (the blur spreads them over their neighbours), the
/// rest agree to rounding. Stated tolerance: at most 2 % of pixels differ by more than 1e-2
/// of the peak, the median pixel agrees to 1e-5 relative (a systematic difference would
/// move it), and without the probe the frame passes the strict parity check.
#[test]
fn blender_fixture_with_its_probe_matches_reference() {
    let Some(ctx) = context() else { return };
    let loaded = FolderSource::new(common::repo("tests/fixtures/blender/channels.exr"))
        .load(&LoadOptions::default())
        .expect("fixture");
    let scene = loaded.scene;
    assert!(scene.probe.as_ref().is_some_and(|p| p.distance.is_some()), "the fixture has a probe with distances");
    probe_fixture_parity(ctx, "blender fixture", &scene);
    // The mirror facing the camera, traced: hits on back faces and rays leaving surfaces
    // from behind.
    let facing = FolderSource::new(common::repo("tests/fixtures/blender_facing_mirror/channels.exr"))
        .load(&LoadOptions::default())
        .expect("facing-mirror fixture");
    let mut traced = facing.scene;
    traced.channels.mirror = None;
    probe_fixture_parity(ctx, "facing mirror, traced", &traced);
    // Its analytic twin: perfect mirrors, nothing blurred, so every pixel shows its probe
    // lookup's last-bit trigonometry and a hit decided the other way shows whole. Stated
    // tolerance: mean relative error 3e-4, at most 0.5 % of pixels off by 1e-2 of the peak,
    // 80 dB (measured 9.7e-5, 0.01 %, 87.5 dB).
    let (analytic, _) = epbr_core::synthetic::facing_mirror(96, 72);
    let mut analytic = analytic.with_probe(epbr_core::synthetic::facing_mirror_probe(256, 128));
    analytic.channels.mirror = None;
    for (label, settings) in [
        ("mirrored normal", Settings::default()),
        ("march on", {
            let mut s = Settings::default();
            s.ssrt.back_faces = epbr_core::settings::BackFaceHit::MarchOn;
            s
        }),
    ] {
        let gpu = epbr_gpu::composite_scene(ctx, &analytic, &settings, Precision::F32).expect("gpu");
        let cpu = composite_scene(&analytic, &settings).expect("cpu");
        let (_, mean, _, db) = compare(&gpu.layers.image, &cpu.layers.image);
        let peak = cpu.layers.image.iter().map(|p| p.max_element()).fold(1e-6f32, f32::max);
        let off = gpu
            .layers
            .image
            .iter()
            .zip(&cpu.layers.image)
            .filter(|(g, c)| (**g - **c).abs().max_element() > 1e-2 * peak)
            .count();
        let share = off as f64 / cpu.layers.image.len() as f64;
        println!(
            "analytic facing mirror, {label}: mean rel {mean:.2e}, {:.2} % off by 1e-2 of the peak, {db:.1} dB",
            100.0 * share
        );
        assert!(
            mean <= 3e-4 && share <= 0.005 && db >= 80.0,
            "analytic facing mirror, {label}: mean {mean:.2e}, {share}, {db:.1} dB"
        );
    }
    let mut without = scene.clone();
    without.probe = None;
    check("blender_fixture_without_probe", &without, &Settings::default(), Precision::F32);
}

/// Draft and balanced on a fixture with a probe: the statistics of
/// [`blender_fixture_with_its_probe_matches_reference`].
fn probe_fixture_parity(ctx: &Context, label: &str, scene: &epbr_core::Scene) {
    for preset in [epbr_core::settings::Preset::Draft, epbr_core::settings::Preset::Balanced] {
        let settings = preset.settings();
        let gpu = epbr_gpu::composite_scene(ctx, scene, &settings, Precision::F32).expect("gpu");
        let cpu = composite_scene(scene, &settings).expect("cpu");
        let peak = cpu.layers.image.iter().map(|p| p.max_element()).fold(1e-6f32, f32::max);
        let abs: Vec<f32> =
            gpu.layers.image.iter().zip(&cpu.layers.image).map(|(g, c)| (*g - *c).abs().max_element() / peak).collect();
        let share = |bound: f32| abs.iter().filter(|d| **d > bound).count() as f64 / abs.len() as f64;
        let differing = share(1e-2);
        let mut rel: Vec<f32> = gpu
            .layers
            .image
            .iter()
            .zip(&cpu.layers.image)
            .map(|(g, c)| ((*g - *c).abs() / (c.abs() + Vec3::splat(1e-3 * peak))).max_element())
            .collect();
        rel.sort_by(f32::total_cmp);
        let median = rel[rel.len() / 2];
        println!(
            "{label} {preset:?}: {:.2} % / {:.2} % of pixels differ by > 1e-3 / 1e-2 of the peak, max {:.3}, median rel {median:.1e}",
            100.0 * share(1e-3),
            100.0 * differing,
            abs.iter().copied().fold(0.0f32, f32::max)
        );
        assert!(differing <= 0.02, "{label} {preset:?}: {:.2} % of pixels differ", 100.0 * differing);
        assert!(median <= 1e-5, "{label} {preset:?}: median relative error {median:.1e}");
    }
}

/// An engine that states the conservative features (it counts no pixels) gets the image
/// the exact features give, and `prepare` builds every pipeline before the first frame.
#[test]
fn conservative_features_are_safe_and_prepare_builds_the_pipelines() {
    let Some(ctx) = context() else { return };
    // No glass: the exact plan blurs no background, the conservative one does.
    let mut scene = epbr_core::synthetic::scene(48, 32);
    scene.channels.mirror = None;
    scene.channels.mirror_distance = None;
    scene.channels.transparency.iter_mut().for_each(|t| *t = 0.0);
    let settings = Settings::default();
    let exact = epbr_gpu::composite_scene(ctx, &scene, &settings, Precision::F32).expect("exact features");
    let mut prepared = epbr_gpu::context::PreparedFrame::new(ctx, &scene, &Settings::default(), Precision::F32)
        .expect("prepare frame");
    let given = prepared.frame_mut().features;
    let stated = epbr_gpu::SceneFeatures {
        background_given: given.background_given,
        radiance_given: given.radiance_given,
        background_distance_given: given.background_distance_given,
        ..epbr_gpu::SceneFeatures::conservative(48 * 32)
    };
    prepared.frame_mut().features = stated;
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, settings).expect("compositor");
    let built = compositor.prepare(prepared.frame(), wgpu::TextureFormat::Rgba32Float, true).expect("prepare");
    assert!(built > 0);
    prepared.run(ctx, &mut compositor, true).expect("frame");
    assert_eq!(compositor.pipelines_built(), built, "the frame built pipelines prepare did not");
    assert!(compositor.dispatched().len() > exact.dispatched.len(), "the conservative plan runs more passes");
    let image = prepared.layers(ctx).expect("layers").image;
    let (max, _, _, db) = compare(&image, &exact.layers.image);
    println!("conservative against exact features: {db:.1} dB, max rel {max:.1e}");
    assert!(db >= 70.0, "{db:.1} dB");
}

/// A cube view declared as an equirect probe is refused before anything is recorded: the
/// caller's encoder still finishes and submits.
#[test]
fn a_cube_declared_as_equirect_is_refused_and_records_nothing() {
    let Some(ctx) = context() else { return };
    let cube = ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: Some("a cube"),
        size: wgpu::Extent3d { width: 8, height: 8, depth_or_array_layers: 6 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba16Float,
        usage: wgpu::TextureUsages::TEXTURE_BINDING,
        view_formats: &[],
    });
    let view = as_cube_view(&cube);
    let probe = epbr_gpu::ProbeInput { layout: epbr_gpu::ProbeLayout::Equirect, ..cube_at_origin(&view) };
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    let r = compositor.set_probe(&mut encoder, &probe);
    assert!(
        matches!(&r, Err(epbr_gpu::GpuError::InvalidTexture { reason, .. }) if reason.contains("ProbeLayout::Cube")),
        "{:?}",
        r.err()
    );
    assert!(compositor.dispatched().is_empty());
    ctx.queue.submit([encoder.finish()]);
    // Declared as what it is, the same cube installs.
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    compositor.set_probe(&mut encoder, &cube_at_origin(&view)).expect("the cube as a cube");
    ctx.queue.submit([encoder.finish()]);
}

/// An engine's Rgba16Float output: the Rgba32Float image rounded to the nearest f16 at
/// every texel (lavapipe's own conversion truncates), values above 65504 written as 65504,
/// never +Inf.
#[test]
fn rgba16float_outputs_hold_the_image_to_f16_rounding() {
    let Some(ctx) = context() else { return };
    let mut scene = epbr_core::synthetic::scene(24, 16);
    // A row lit 1e7: beyond f16's range in scene units.
    scene.channels.irradiance[24 * 8..24 * 9].iter_mut().for_each(|e| *e = Vec3::splat(1e7));
    let prepared =
        epbr_gpu::context::PreparedFrame::new(ctx, &scene, &Settings::default(), Precision::F32).expect("frame");
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    prepared.run(ctx, &mut compositor, false).expect("f32 frame");
    let f32_image = prepared.layers(ctx).expect("layers").image;
    let mut f16_frame = |frame: &epbr_gpu::Frame, inputs: Option<&epbr_gpu::FrameInputs>| {
        let out = plain_texture(
            &ctx.device,
            "f16 output",
            (24, 16),
            wgpu::TextureFormat::Rgba16Float,
            wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::COPY_SRC,
        );
        let out_view = out.create_view(&Default::default());
        let outputs = epbr_gpu::FrameOutputs { image: &out_view, layers: None };
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        match inputs {
            Some(i) => compositor.encode(&mut encoder, frame, i, &outputs).expect("f16 frame"),
            None => prepared.encode_into(ctx, &mut encoder, &mut compositor, &outputs).expect("f16 frame"),
        }
        ctx.queue.submit([encoder.finish()]);
        epbr_gpu::context::download(ctx, &out).expect("download")
    };
    // The scene path pre-exposes the frame into f16's range: the f16 output holds the
    // image × pre-exposure to f16 rounding, nothing saturates.
    // Each texel is the f32 frame's value rounded to the nearest f16, ties to even (the
    // shader rounds before the store, whatever the device's conversion does).
    let s = prepared.frame().pre_exposure;
    let exposed = f16_frame(prepared.frame(), None);
    let mut worst = 0.0f32;
    for (h, f) in exposed.iter().zip(&f32_image) {
        assert!(h.is_finite() && h.max_element() < 65504.0, "{h:?}");
        let expect = *f * s;
        let nearest = expect.to_array().map(|v| half::f16::from_f32(v).to_f32());
        assert_eq!(h.to_array(), nearest, "f32 {expect:?}");
        worst = worst.max(((*h - expect).abs() / expect.abs().max(Vec3::splat(1e-4))).max_element());
    }
    assert!(worst <= 1.0 / 2048.0, "worst relative difference {worst:.2e}");
    // An engine that states its frame in scene units (pre-exposure 1): the highlight
    // saturates at 65504 instead of overflowing to +Inf.
    let engine = EngineTextures::upload(ctx, &scene);
    let inputs = engine.inputs();
    let mut stated = *prepared.frame();
    stated.pre_exposure = 1.0;
    stated.features.mirror_distance_given = false;
    stated.features.background_distance_given = false;
    let unexposed = f16_frame(&stated, Some(&inputs));
    assert!(unexposed.iter().all(|p| p.is_finite() && p.max_element() <= 65504.0));
    assert!(unexposed.iter().any(|p| p.max_element() == 65504.0), "the highlight saturates");
}

/// The compositor's memory by use sums to its total, names each use once, and sizes what
/// a frame allocates as the formats say: the tail's pyramid two 16-byte chains (colour,
/// packed geometry) over the padded half-resolution frame, the robust fill's two
/// `R32Float` images, the kernels one `Rgba32Float`, the fallback's list an index a pixel.
#[test]
fn memory_by_use_sums_to_the_total_and_follows_the_formats() {
    use epbr_gpu::context::PreparedFrame;
    let Some(ctx) = context() else { return };
    let settings = Settings::default();
    let (w, h) = (40u64, 30u64);
    let scene = epbr_core::synthetic::scene(w as usize, h as usize);
    let px = w * h;
    let mut compositor =
        epbr_gpu::Compositor::with_precision(&ctx.device, &ctx.queue, settings, Precision::F16).expect("compositor");
    let frame = PreparedFrame::new(ctx, &scene, &settings, Precision::F16).expect("upload");
    frame.run(ctx, &mut compositor, false).expect("frame");
    let by_use = compositor.allocated_by_use();
    let total: u64 = by_use.iter().map(|(_, b)| b).sum();
    assert_eq!(total, compositor.allocated_bytes());
    let names: std::collections::HashSet<&str> = by_use.iter().map(|(n, _)| *n).collect();
    assert_eq!(names.len(), by_use.len(), "{by_use:?}");
    let of = |name: &str| by_use.iter().find(|(n, _)| *n == name).map(|(_, b)| *b);
    // 6 levels over 64×64 padded pixels: mips of 32², 16², … 1² cells.
    let levels = epbr_core::pyramid::tail_levels(w as usize, h as usize, settings.tail_levels);
    assert_eq!(levels, 6);
    let cells: u64 = (0..levels).map(|m| (32u64 >> m).max(1).pow(2)).sum();
    assert_eq!(of("tail pyramid"), Some(cells * (16 + 16)), "{by_use:?}");
    assert_eq!(of("robust fill roots"), Some(px * 4 * 2));
    assert_eq!(of("mirror kernels"), Some(px * 16));
    let stride = u64::from(settings.tail_stride);
    assert_eq!(of("tail coarse cells"), Some(w.div_ceil(stride) * h.div_ceil(stride) * 16 * 2));
    assert_eq!(of("tail fallback list"), Some(4 * (1 + px) + 12));
    let layers = of("layers").expect("layers");
    assert!(layers % (px * 8) == 0 && layers / (px * 8) >= 2, "f16 layers: {layers} bytes");
    assert!(of("split-sum tables").is_some_and(|b| b > 0));
}

/// A frame prepared for f16 layers uploads its colour channels (albedo and the radiance
/// inputs) as `Rgba16Float`, normal, material and depth staying f32, and writes an
/// `Rgba16Float` image: 8 bytes a pixel less each, its image within f16 rounding of the
/// frame uploaded in f32, and a compositor of f32 layers is refused. A frame f16 cannot hold is uploaded in f32 whatever was asked. A
/// background nothing reads (no glass, no sky, no coverage) is not uploaded, nor are
/// background distances without glass.
#[test]
fn f16_frames_upload_narrow_channels_and_only_what_is_read() {
    use epbr_gpu::context::PreparedFrame;
    let Some(ctx) = context() else { return };
    let settings = Settings::default();
    let scene = epbr_core::synthetic::scene(32, 24);
    let px = 32 * 24u64;
    let wide = PreparedFrame::new(ctx, &scene, &settings, Precision::F32).expect("f32 upload");
    let narrow = PreparedFrame::new(ctx, &scene, &settings, Precision::F16).expect("f16 upload");
    let c = &scene.channels;
    let given = [c.mirror.is_some(), c.background.is_some(), c.radiance.is_some(), c.emission.is_some()];
    let colour = 2 + given.iter().filter(|b| **b).count() as u64;
    assert_eq!(
        wide.allocated_bytes() - narrow.allocated_bytes(),
        px * 8 * (colour + 1),
        "{colour} channels, the image"
    );
    let mut f16 =
        epbr_gpu::Compositor::with_precision(&ctx.device, &ctx.queue, settings, Precision::F16).expect("compositor");
    wide.run(ctx, &mut f16, false).expect("f32 inputs");
    let from_wide = wide.image(ctx).expect("image");
    narrow.run(ctx, &mut f16, false).expect("f16 inputs");
    let from_narrow = narrow.image(ctx).expect("image");
    let (max, mean, p999, db) = compare(&from_narrow, &from_wide);
    println!(
        "f16 inputs against f32 inputs, f16 layers: max rel {max:.2e}, mean {mean:.2e}, p99.9 {p999:.2e}, {db:.1} dB"
    );
    // Both frames share their f16 layers; the narrow one also rounds its albedo, its
    // radiance inputs and its image, each to 2⁻¹¹ relative at most.
    let step = 2f32.powi(-11);
    assert!(p999 <= 4.0 * step && mean <= 2.0 * step, "p99.9 {p999:.2e}, mean {mean:.2e}");
    let mut f32 = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, settings).expect("compositor");
    match narrow.run(ctx, &mut f32, false) {
        Err(epbr_gpu::GpuError::InvalidTexture { name: "inputs", .. }) => {}
        other => panic!("f16 inputs at f32 layers: {:?}", other.map(|_| ())),
    }
    // 5 % of the irradiance 2^-40 of the rest: beyond f16 after pre-exposure.
    let mut span = scene.clone();
    span.channels.irradiance.iter_mut().step_by(20).for_each(|e| *e = Vec3::splat(1e-12));
    let asked_f16 = PreparedFrame::new(ctx, &span, &settings, Precision::F16).expect("upload");
    let asked_f32 = PreparedFrame::new(ctx, &span, &settings, Precision::F32).expect("upload");
    assert_eq!(asked_f16.precision(Precision::F16), Precision::F32);
    assert_eq!(asked_f16.allocated_bytes(), asked_f32.allocated_bytes());
    asked_f16.run(ctx, &mut f16, false).expect("falls back to f32 layers");

    let mut opaque = scene.clone();
    opaque.channels.transparency.iter_mut().for_each(|t| *t = 0.0);
    let stated = SceneFeatures::of_scene(&opaque);
    assert!(stated.background_given && stated.sky_pixels == 0 && !stated.background_read());
    assert!(stated.background_distance_given && !stated.background_distance_read());
    let frame = PreparedFrame::new(ctx, &opaque, &settings, Precision::F32).expect("upload");
    let f = frame.frame().features;
    assert!(!f.background_given && !f.background_distance_given);
    let mut without = opaque.clone();
    without.channels.background = None;
    without.channels.background_distance = None;
    let frame_without = PreparedFrame::new(ctx, &without, &settings, Precision::F32).expect("upload");
    assert_eq!(frame.allocated_bytes(), frame_without.allocated_bytes());
    // The mirror's distances alone: R32Float, 4 bytes a pixel less than the pair.
    assert_eq!(wide.allocated_bytes() - frame.allocated_bytes(), px * (16 + 4));
    frame.run(ctx, &mut f32, false).expect("opaque frame");
    let cpu = composite_scene(&opaque, &settings).expect("cpu");
    let (max, _, p999, db) = compare(&frame.image(ctx).expect("image"), &cpu.layers.image);
    assert!(p999 <= 1e-3 && db >= 70.0, "opaque frame against the CPU: max {max:.2e}, p99.9 {p999:.2e}, {db:.1} dB");
    // With sky pixels the background is read.
    let mut open = opaque.clone();
    open.channels.depth[0] = 0.0;
    open.channels.normal[0] = Vec3::ZERO;
    let frame_open = PreparedFrame::new(ctx, &open, &settings, Precision::F32).expect("upload");
    assert!(frame_open.frame().features.background_given);
}

/// An engine's own material packing — (metallic, transparency, coverage, roughness) in
/// (r, g, b, a) — read through `MaterialChannels` gives the image of the channel folders'
/// packing, bit for bit; a channel beyond `a` is a typed error.
#[test]
fn an_engines_material_packing_is_read_as_declared() {
    let Some(ctx) = context() else { return };
    let scene = epbr_core::synthetic::scene(24, 16);
    let reference = epbr_gpu::composite_scene(ctx, &scene, &Settings::default(), Precision::F32).expect("rgba");
    let c = &scene.channels;
    let texels: Vec<[f32; 4]> = (0..c.len()).map(|i| [c.metallic[i], c.transparency[i], 1.0, c.roughness[i]]).collect();
    let packed = epbr_gpu::context::upload(ctx, "engine material", 24, 16, &texels);
    let channels = epbr_gpu::MaterialChannels { roughness: 3, metallic: 0, transparency: 1, coverage: 2 };
    let mut prepared =
        epbr_gpu::context::PreparedFrame::new(ctx, &scene, &Settings::default(), Precision::F32).expect("frame");
    prepared.set_material(packed.create_view(&Default::default()), channels);
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    prepared.run(ctx, &mut compositor, false).expect("packed");
    assert_eq!(prepared.layers(ctx).expect("layers").image, reference.layers.image);
    prepared
        .set_material(packed.create_view(&Default::default()), epbr_gpu::MaterialChannels { roughness: 4, ..channels });
    let r = prepared.run(ctx, &mut compositor, false);
    assert!(matches!(r, Err(epbr_gpu::GpuError::InvalidTexture { name: "material", .. })), "{:?}", r.err());
}

/// The scene path's normal carries the distance in its alpha (`Frame::depth_in_normal_w`),
/// which the mirror blur's taps read instead of the depth texture: the image is the one
/// separate textures give, bit for bit, on the synthetic scene (glass, a mirror, a tail).
#[test]
fn distances_in_the_normals_alpha_give_the_image_the_depth_texture_gives() {
    let Some(ctx) = context() else { return };
    let scene = epbr_core::synthetic::scene(24, 16);
    let mut prepared =
        epbr_gpu::context::PreparedFrame::new(ctx, &scene, &Settings::default(), Precision::F32).expect("frame");
    assert!(prepared.frame().depth_in_normal_w);
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    prepared.run(ctx, &mut compositor, false).expect("packed");
    let packed = prepared.image(ctx).expect("image");
    let texels: Vec<[f32; 4]> = scene.channels.depth.iter().map(|d| [*d, 0.0, 0.0, 0.0]).collect();
    let depth = epbr_gpu::context::upload(ctx, "depth", 24, 16, &texels);
    prepared.set_depth(depth.create_view(&Default::default()));
    assert!(!prepared.frame().depth_in_normal_w, "a depth of its own unpacks the normal");
    let built = compositor.pipelines_built();
    prepared.run(ctx, &mut compositor, false).expect("separate");
    assert_eq!(compositor.pipelines_built(), built + 2, "the two blur directions' unpacked variants");
    assert_eq!(prepared.image(ctx).expect("image"), packed);
}

/// An engine's hardware depth (z/w of its projection, standard or reversed Z with an
/// infinite far plane) gives the image the distances give; the CPU twin inverts the same
/// projection to 1e-4; a `Depth32Float` buffer binds as it is.
#[test]
fn hardware_depth_buffers_give_the_image_distances_give() {
    use epbr_core::reference::depth::linearize_depth;
    let Some(ctx) = context() else { return };
    let scene = epbr_core::synthetic::scene(32, 24);
    let c = &scene.channels;
    let (w, h) = (32u32, 24u32);
    let exact = epbr_gpu::composite_scene(ctx, &scene, &Settings::default(), Precision::F32).expect("distances");
    let aspect = w as f32 / h as f32;
    for (name, projection, clear) in [
        ("standard", glam::Mat4::perspective_rh(scene.camera.fov_y, aspect, 0.1, 100.0), 1.0f32),
        ("reversed, infinite", glam::Mat4::perspective_infinite_reverse_rh(scene.camera.fov_y, aspect, 0.1), 0.0),
    ] {
        let z: Vec<f32> = (0..c.len())
            .map(|idx| {
                if c.depth[idx] <= 0.0 {
                    return clear;
                }
                let (i, j) = ((idx % w as usize) as f32, (idx / w as usize) as f32);
                let p = scene.camera.ray_dir(i, j) * c.depth[idx];
                let q = projection * p.extend(1.0);
                q.z / q.w
            })
            .collect();
        let back = linearize_depth(&z, w as usize, h as usize, projection.inverse(), clear);
        for (b, d) in back.iter().zip(&c.depth) {
            assert!((b - d).abs() <= 1e-4 * d.max(1.0), "{name}: CPU twin {b} against {d}");
        }
        let texels: Vec<[f32; 4]> = z.iter().map(|z| [*z, 0.0, 0.0, 0.0]).collect();
        let hardware = epbr_gpu::context::upload(ctx, "hardware depth (z/w)", w, h, &texels);
        let mut prepared =
            epbr_gpu::context::PreparedFrame::new(ctx, &scene, &Settings::default(), Precision::F32).expect("frame");
        prepared.set_depth(hardware.create_view(&Default::default()));
        prepared.frame_mut().hardware_depth =
            Some(epbr_gpu::HardwareDepth { clip_to_view: projection.inverse(), clear });
        let mut compositor =
            epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
        prepared.run(ctx, &mut compositor, false).expect("hardware depth frame");
        assert_eq!(compositor.dispatched()[0], "linearize_depth");
        let image = prepared.layers(ctx).expect("layers").image;
        let (max, _, p999, db) = compare(&image, &exact.layers.image);
        println!("hardware depth, {name}: {db:.1} dB against distances, max rel {max:.1e}, p99.9 {p999:.1e}");
        assert!(db >= 70.0 && p999 <= 1e-3, "{name}: {db:.1} dB, p99.9 {p999:.1e}");
    }
    // A real Depth32Float buffer, cleared to 1 (nothing drawn): every pixel is sky.
    let depth = plain_texture(
        &ctx.device,
        "a depth buffer",
        (w, h),
        wgpu::TextureFormat::Depth32Float,
        wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
    );
    let depth_view = depth.create_view(&Default::default());
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    drop(encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some("clear depth"),
        color_attachments: &[],
        depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
            view: &depth_view,
            depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Store }),
            stencil_ops: None,
        }),
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    }));
    ctx.queue.submit([encoder.finish()]);
    let mut prepared =
        epbr_gpu::context::PreparedFrame::new(ctx, &scene, &Settings::default(), Precision::F32).expect("frame");
    prepared.set_depth(depth_view);
    let projection = glam::Mat4::perspective_rh(scene.camera.fov_y, aspect, 0.1, 100.0);
    prepared.frame_mut().hardware_depth =
        Some(epbr_gpu::HardwareDepth { clip_to_view: projection.inverse(), clear: 1.0 });
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    prepared.run(ctx, &mut compositor, false).expect("Depth32Float frame");
    let sky = {
        let mut s = scene.clone();
        s.channels.depth.iter_mut().for_each(|d| *d = 0.0);
        s.channels.normal.iter_mut().for_each(|n| *n = Vec3::ZERO);
        epbr_gpu::composite_scene(ctx, &s, &Settings::default(), Precision::F32).expect("sky")
    };
    let (_, _, _, db) = compare(&prepared.layers(ctx).expect("layers").image, &sky.layers.image);
    assert!(db >= 70.0, "a cleared Depth32Float buffer: {db:.1} dB against an all-sky frame");
}

/// The Compositor driven as an engine drives it: its own device, a hardware depth buffer
/// (z/w), its own material packing, an Rgba16Float output, the features it can state
/// without counting pixels, pipelines prepared ahead, and one encoder per frame shared
/// with its own passes before and after. The frame equals the channel-folder composite
/// to f16's rounding.
#[test]
fn an_engine_frame_end_to_end() {
    if context().is_none() {
        return;
    }
    let engine = Context::headless().expect("the engine's own device");
    let (device, queue) = (&engine.device, &engine.queue);
    // What an engine's G-buffer holds: no travel distances, no separate radiance image.
    let mut scene = epbr_core::synthetic::scene(40, 24);
    scene.channels.mirror_distance = None;
    scene.channels.background_distance = None;
    scene.channels.radiance = None;
    scene.channels.emission = None;
    scene.channels.coverage = None;
    let c = &scene.channels;
    let (w, h) = (40u32, 24u32);
    let reference =
        epbr_gpu::composite_scene(&engine, &scene, &Settings::default(), Precision::F32).expect("reference");
    let texture = |label, texels: &[[f32; 4]]| epbr_gpu::context::upload(&engine, label, w, h, texels);
    let rgb = |v: &[Vec3]| v.iter().map(|p| [p.x, p.y, p.z, 1.0]).collect::<Vec<_>>();
    let projection = glam::Mat4::perspective_infinite_reverse_rh(scene.camera.fov_y, w as f32 / h as f32, 0.05);
    let z: Vec<[f32; 4]> = (0..c.len())
        .map(|idx| {
            if c.depth[idx] <= 0.0 {
                return [0.0; 4];
            }
            let p = scene.camera.ray_dir((idx % w as usize) as f32, (idx / w as usize) as f32) * c.depth[idx];
            let q = projection * p.extend(1.0);
            [q.z / q.w, 0.0, 0.0, 0.0]
        })
        .collect();
    let packed: Vec<[f32; 4]> = (0..c.len()).map(|i| [c.transparency[i], 0.0, c.roughness[i], c.metallic[i]]).collect();
    let f16 = wgpu::TextureFormat::Rgba16Float;
    let albedo = texture("albedo", &rgb(&c.albedo));
    let normal = texture("normal", &rgb(&c.normal));
    let depth = texture("depth", &z);
    let material = texture("material", &packed);
    let irradiance = texture("irradiance", &rgb(&c.irradiance));
    let mirror = texture("mirror", &rgb(c.mirror.as_deref().expect("mirror")));
    let background = texture("background", &rgb(c.background.as_deref().expect("background")));
    let output = plain_texture(
        device,
        "the engine's HDR target",
        (w, h),
        f16,
        wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::COPY_SRC | wgpu::TextureUsages::RENDER_ATTACHMENT,
    );
    let copy = plain_texture(
        device,
        "the engine's next pass",
        (w, h),
        f16,
        wgpu::TextureUsages::COPY_DST | wgpu::TextureUsages::COPY_SRC,
    );
    let v = |t: &wgpu::Texture| t.create_view(&Default::default());
    let (albedo, normal, depth, material, irradiance, mirror, background, out) =
        (v(&albedo), v(&normal), v(&depth), v(&material), v(&irradiance), v(&mirror), v(&background), v(&output));
    let features = epbr_gpu::SceneFeatures {
        mirror_given: true,
        background_given: true,
        ..epbr_gpu::SceneFeatures::conservative(u64::from(w * h))
    };
    let frame = epbr_gpu::Frame {
        width: w,
        height: h,
        fov_y: scene.camera.fov_y,
        max_depth: c.depth.iter().copied().fold(0.0, f32::max),
        features,
        camera_to_world: scene.camera.camera_to_world,
        hardware_depth: Some(epbr_gpu::HardwareDepth { clip_to_view: projection.inverse(), clear: 0.0 }),
        depth_in_normal_w: false,
        pre_exposure: 1.0,
    };
    let mut compositor = epbr_gpu::Compositor::new(device, queue, Settings::default()).expect("compositor");
    let prepared = compositor.prepare(&frame, f16, false).expect("prepare");
    let mut encoder = device.create_command_encoder(&Default::default());
    // The engine's own pass before: clear its target.
    drop(encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some("engine clear"),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view: &out,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations { load: wgpu::LoadOp::Clear(wgpu::Color::RED), store: wgpu::StoreOp::Store },
        })],
        depth_stencil_attachment: None,
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    }));
    let inputs = epbr_gpu::FrameInputs {
        albedo: &albedo,
        normal: &normal,
        depth: &depth,
        material: &material,
        material_channels: epbr_gpu::MaterialChannels { roughness: 2, metallic: 3, transparency: 0, coverage: 1 },
        irradiance: &irradiance,
        mirror: Some(&mirror),
        background: Some(&background),
        distances: None,
        radiance: None,
        emission: None,
    };
    compositor
        .encode(&mut encoder, &frame, &inputs, &epbr_gpu::FrameOutputs { image: &out, layers: None })
        .expect("encode");
    // The engine's own pass after: copy the composite on.
    encoder.copy_texture_to_texture(
        output.as_image_copy(),
        copy.as_image_copy(),
        wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
    );
    queue.submit([encoder.finish()]);
    assert_eq!(compositor.pipelines_built(), prepared, "the frame built no pipeline of its own");
    let image = epbr_gpu::context::download(&engine, &copy).expect("download");
    let mut worst = 0.0f32;
    for (g, r) in image.iter().zip(&reference.layers.image) {
        worst = worst.max(((*g - *r).abs() / (r.abs() + Vec3::splat(1e-3))).max_element());
    }
    println!("engine frame against the channel-folder composite: worst relative {worst:.1e}");
    assert!(worst <= 2e-3, "worst relative difference {worst:.1e}");
}

/// Every radiance input of `scene` (irradiance, mirror, background, radiance, emission, the
/// probe) multiplied by `k`.
fn scaled_radiance(scene: &Scene, k: f32) -> Scene {
    let mut s = scene.clone();
    let c = &mut s.channels;
    c.irradiance.iter_mut().for_each(|v| *v *= k);
    for img in [&mut c.mirror, &mut c.background, &mut c.radiance, &mut c.emission].into_iter().flatten() {
        img.iter_mut().for_each(|v| *v *= k);
    }
    if let Some(p) = &mut s.probe {
        p.radiance.texels.iter_mut().for_each(|v| *v *= k);
    }
    s
}

/// The precisions the test device runs: F32, F16 and, with `SHADER_F16`, F16Arithmetic.
fn every_precision() -> Vec<Precision> {
    let mut v = vec![Precision::F32, Precision::F16];
    if f16_arithmetic_available() {
        v.push(Precision::F16Arithmetic);
    }
    v
}

/// The numeric-range table (docs/settings.md, "Numeric range"): the bundled shopfront with
/// its materials pushed to the extremes and its radiance in physical and in tiny units,
/// GPU against the CPU reference in every precision, PSNR of the tonemapped images
/// ≥ 60 dB. Uniformly scaled radiance keeps f16 layers (pre-exposure); a frame wider than
/// f16 holds falls back to f32 and says so in the output.
#[test]
fn hdr_and_dark_frames_match_the_cpu_in_every_precision() {
    let Some(ctx) = context() else { return };
    let base = FolderSource::new(common::repo("assets/shopfront")).load(&LoadOptions::default()).expect("assets").scene;
    let edit = |f: &dyn Fn(&mut Scene)| {
        let mut s = base.clone();
        f(&mut s);
        s
    };
    let grazing = edit(&|s: &mut Scene| {
        let (w, cam) = (s.channels.width, s.camera);
        for (idx, n) in s.channels.normal.iter_mut().enumerate() {
            if *n != Vec3::ZERO {
                let v = -cam.ray_dir((idx % w) as f32, (idx / w) as f32);
                *n = (*n - v * n.dot(v)).normalize_or_zero() + v * 0.1;
                *n = n.normalize_or(v);
            }
        }
    });
    let physical = edit(&|s: &mut Scene| {
        let c = &mut s.channels;
        for img in [&mut c.mirror, &mut c.background].into_iter().flatten() {
            img.iter_mut().for_each(|v| *v *= 1e6);
        }
    });
    let tiny = edit(&|s: &mut Scene| *s = scaled_radiance(s, 1e-8));
    // A sun: one 3×3 block 1e9 times the frame's brightest value; most pixels sit more than
    // 2^26 below it.
    let sun = edit(&|s: &mut Scene| {
        let w = s.channels.width;
        let peak = s.channels.mirror.as_ref().expect("mirror").iter().map(|v| v.max_element()).fold(0.0, f32::max);
        let m = s.channels.mirror.as_mut().expect("mirror");
        for j in 10..13 {
            for i in 10..13 {
                m[j * w + i] = Vec3::splat(peak * 1e9);
            }
        }
    });
    let mut rows: Vec<(String, Scene, bool)> = vec![
        ("roughness 0 everywhere".into(), edit(&|s: &mut Scene| s.channels.roughness.fill(0.0)), true),
        ("roughness 1 everywhere".into(), edit(&|s: &mut Scene| s.channels.roughness.fill(1.0)), true),
        (
            "metallic 1 and transparency 1".into(),
            edit(&|s: &mut Scene| {
                s.channels.metallic.fill(1.0);
                s.channels.transparency.fill(1.0);
            }),
            true,
        ),
        ("normals tilted to n·v = 0.1".into(), grazing, true),
        ("mirror, background x 1e6".into(), physical, true),
        ("irradiance, mirror, background x 1e-8".into(), tiny, true),
        ("a sun 1e9 x the brightest value".into(), sun, false),
    ];
    for k in [1e-10f32, 1e-5, 1e5, 1e10] {
        rows.push((format!("every radiance input x {k:e}"), scaled_radiance(&base, k), true));
    }
    let mut worst = f64::INFINITY;
    println!("| variant | {} |", every_precision().iter().map(|p| format!("{p:?}")).collect::<Vec<_>>().join(" | "));
    for (label, scene, fits) in &rows {
        let cpu = composite_scene(scene, &Settings::default()).expect("cpu");
        let mut cells = Vec::new();
        for precision in every_precision() {
            let gpu = epbr_gpu::composite_scene(ctx, scene, &Settings::default(), precision).expect("gpu");
            let db = epbr_core::metrics::psnr_tonemapped(&gpu.layers.image, &cpu.layers.image);
            let expected = if *fits { precision } else { Precision::F32 };
            assert_eq!(gpu.precision, expected, "{label} {precision:?}: range {:?}", gpu.range);
            assert!(db >= 60.0, "{label} {precision:?}: {db:.1} dB against the CPU reference");
            worst = worst.min(db);
            let note = if gpu.precision != precision { " (f32: range)" } else { "" };
            cells.push(format!("{db:.1} dB{note}"));
        }
        println!("| {label} | {} |", cells.join(" | "));
    }
    println!("worst {worst:.1} dB");
}

/// A scene's channels uploaded as an engine would hold them (scene units, no pre-exposure):
/// albedo, normal, depth, material, irradiance, mirror and background.
struct EngineTextures {
    views: Vec<wgpu::TextureView>,
}

impl EngineTextures {
    fn upload(ctx: &Context, scene: &Scene) -> Self {
        let c = &scene.channels;
        let (w, h) = (c.width as u32, c.height as u32);
        let rgb = |v: &[Vec3]| v.iter().map(|x| [x.x, x.y, x.z, 1.0]).collect::<Vec<_>>();
        let material: Vec<[f32; 4]> =
            (0..c.len()).map(|i| [c.roughness[i], c.metallic[i], c.transparency[i], 1.0]).collect();
        let depth: Vec<[f32; 4]> = c.depth.iter().map(|d| [*d, 0.0, 0.0, 0.0]).collect();
        let up = |label, texels: &[[f32; 4]]| epbr_gpu::context::upload(ctx, label, w, h, texels);
        let textures = [
            up("albedo", &rgb(&c.albedo)),
            up("normal", &rgb(&c.normal)),
            up("depth", &depth),
            up("material", &material),
            up("irradiance", &rgb(&c.irradiance)),
            up("mirror", &rgb(c.mirror.as_ref().expect("mirror"))),
            up("background", &rgb(c.background.as_ref().expect("background"))),
        ];
        Self { views: textures.iter().map(|t| t.create_view(&Default::default())).collect() }
    }

    fn inputs(&self) -> epbr_gpu::FrameInputs<'_> {
        let v = &self.views;
        epbr_gpu::FrameInputs {
            albedo: &v[0],
            normal: &v[1],
            depth: &v[2],
            material: &v[3],
            material_channels: epbr_gpu::MaterialChannels::RGBA,
            irradiance: &v[4],
            mirror: Some(&v[5]),
            background: Some(&v[6]),
            distances: None,
            radiance: None,
            emission: None,
        }
    }
}

/// An engine's frame stated without its glass (`transparent_pixels = 0`): the GPU's
/// measurement (equal to the CPU twin's) is read back one frame late, the frame is reported
/// as composited with understated features, and the next frame is planned with what the
/// pixels held and gives the image of the exact features; `prepare` leaves no measurement
/// pending; with the check off, the understated frame stays wrong and nothing is reported.
#[test]
fn understated_features_are_measured_reported_and_widened() {
    let Some(ctx) = context() else { return };
    let scene = epbr_core::synthetic::scene(40, 30);
    let exact_features = SceneFeatures::of_scene(&scene);
    assert!(exact_features.transparent_pixels > 0, "the synthetic scene has glass");
    let engine = EngineTextures::upload(ctx, &scene);
    let inputs = engine.inputs();
    let frame = |features: SceneFeatures| epbr_gpu::Frame {
        width: 40,
        height: 30,
        fov_y: scene.camera.fov_y,
        max_depth: scene.channels.depth.iter().copied().fold(0.0, f32::max),
        features: SceneFeatures { mirror_distance_given: false, background_distance_given: false, ..features },
        camera_to_world: scene.camera.camera_to_world,
        hardware_depth: None,
        depth_in_normal_w: false,
        pre_exposure: 1.0,
    };
    let understated = SceneFeatures { transparent_pixels: 0, max_transparent_roughness: 0.0, ..exact_features };
    let out = plain_texture(
        &ctx.device,
        "image",
        (40, 30),
        wgpu::TextureFormat::Rgba32Float,
        wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::COPY_SRC,
    );
    let out_view = out.create_view(&Default::default());
    let outputs = epbr_gpu::FrameOutputs { image: &out_view, layers: None };
    let run = |compositor: &mut epbr_gpu::Compositor, features: SceneFeatures| {
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        compositor.encode(&mut encoder, &frame(features), &inputs, &outputs).expect("encode");
        ctx.queue.submit([encoder.finish()]);
        ctx.device.poll(wgpu::PollType::wait_indefinitely()).expect("poll");
        epbr_gpu::context::download(ctx, &out).expect("download")
    };
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    assert!(compositor.feature_check(), "on by default");
    let right = run(&mut compositor, exact_features);
    assert!(compositor.take_feature_warnings().is_empty());
    let mut compositor = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    compositor.prepare(&frame(understated), wgpu::TextureFormat::Rgba32Float, false).expect("prepare");
    let first = run(&mut compositor, understated);
    assert!(compositor.measured_features().is_none(), "read one frame late");
    let second = run(&mut compositor, understated);
    let measured = compositor.measured_features().expect("the first frame's measurement");
    assert_eq!(measured, epbr_core::reference::measure_features(&scene.channels), "GPU against the CPU twin");
    let warnings = compositor.take_feature_warnings();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0]
        .fields
        .iter()
        .any(|(name, stated, held)| *name == "transparent_pixels" && *stated == 0.0 && *held > 0.0));
    println!("{}", warnings[0]);
    let diff =
        |a: &[Vec3], b: &[Vec3]| a.iter().zip(b).map(|(x, y)| (*x - *y).abs().max_element()).fold(0.0f32, f32::max);
    assert!(diff(&first, &right) > 1e-3, "the understated frame is wrong: {}", diff(&first, &right));
    assert_eq!(diff(&second, &right), 0.0, "the next frame is planned with what was measured");
    // Without the check the understated frames stay wrong, silently.
    let mut unchecked = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
    unchecked.set_feature_check(false);
    run(&mut unchecked, understated);
    let still = run(&mut unchecked, understated);
    assert!(diff(&still, &right) > 1e-3);
    assert!(unchecked.take_feature_warnings().is_empty() && unchecked.measured_features().is_none());
    // Forgetting the measurements plans with the stated features again.
    compositor.forget_measured_features();
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    compositor.encode(&mut encoder, &frame(understated), &inputs, &outputs).expect("encode");
    drop(encoder);
}

/// The traffic model: one entry per dispatch, in dispatch order, invocations the dispatch
/// size; the composite of an image-only frame writes one Rgba32Float texel per pixel and
/// reads its bound textures once; the floor is every input and output once.
#[test]
fn traffic_follows_the_dispatches_and_the_formats() {
    let Some(ctx) = context() else { return };
    let scene = epbr_core::synthetic::scene(32, 24);
    let out = epbr_gpu::context::composite_image_with(
        ctx,
        &mut epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor"),
        &scene,
    )
    .expect("gpu");
    let names: Vec<&str> = out.traffic.iter().map(|t| t.pass).collect();
    assert_eq!(names, out.dispatched);
    let px = 32 * 24;
    let composite = out.traffic.iter().find(|t| t.pass == "composite").expect("composite");
    assert_eq!((composite.invocations, composite.bytes_written), (px, px * 16));
    // Rgba32Float inputs (albedo, normal, material, irradiance and the optional images the
    // scene has), the R32Float depth, the Rg32Float distances where given, and the image.
    let c = &scene.channels;
    let optional = [c.mirror.is_some(), c.background.is_some(), c.radiance.is_some(), c.emission.is_some()];
    let rgba = 4 + optional.iter().filter(|b| **b).count() as u64;
    let distances = if c.mirror_distance.is_some() || c.background_distance.is_some() { 8 } else { 0 };
    assert_eq!(out.traffic_floor, px * (16 * rgba + 4 + distances + 16), "{rgba} RGBA inputs");
    assert!(out.traffic.iter().all(|t| t.bytes_read > 0 && t.bytes_written > 0), "{:?}", out.traffic);
}

/// The gallery dev scene through the engine path on the device and through its CPU twin
/// (`GltfSource` with the camera probe off, the GPU path's probe): its G-buffer, its E and
/// its composite.
#[test]
fn the_engine_path_on_the_device_matches_its_cpu_twin() {
    use epbr_core::io::gltf::GltfScene;
    use epbr_core::lighting::Environment;
    use epbr_core::probe::ProbeImage;
    use epbr_core::render::{GltfSource, RenderOptions};
    let Some(ctx) = context() else { return };
    let dir = common::repo("assets/gltf/gallery");
    let path = dir.join("scene.glb");
    let scene = GltfScene::load(&path).expect("gallery loads");
    let (ew, eh, texels) = epbr_core::io::read_rgb_exr(&dir.join("environment.exr"), 1 << 26).expect("environment");
    let environment = Environment::Image(ProbeImage { width: ew, height: eh, texels });
    let (w, h) = (160usize, 120usize);
    let options = RenderOptions {
        size: Some((w, h)),
        environment: environment.clone(),
        camera_probe: None,
        ..Default::default()
    };
    let rendered = GltfSource::new(&path, options.clone()).render(&LoadOptions::default()).expect("CPU render");
    let cpu = &rendered.loaded.scene.channels;
    let settings = Settings::default();
    let mut renderer =
        epbr_gpu::SceneRenderer::new(&ctx.device, &ctx.queue, &scene, &environment, options.lighting, settings)
            .expect("upload");
    let output = epbr_gpu::context::output_texture(ctx, "engine frame", w as u32, h as u32);
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    renderer
        .encode(&mut encoder, &scene.cameras[0], w as u32, h as u32, &output.create_view(&Default::default()))
        .expect("encode");
    ctx.queue.submit([encoder.finish()]);
    let t = renderer.targets().expect("targets");
    let get = |tex: &wgpu::Texture| epbr_gpu::context::download_rgba(ctx, tex).expect("download");
    let g: Vec<Vec<glam::Vec4>> = t.gbuffer.textures.iter().map(get).collect();
    let n = w * h;
    let coverage_differs = (0..n).filter(|k| (g[2][*k].x > 0.0) != cpu.is_surface(*k)).count();
    // Pixels both rasterizers give the same surface (distances within 0.1 %).
    let same: Vec<usize> =
        (0..n).filter(|k| cpu.is_surface(*k) && (g[2][*k].x - cpu.depth[*k]).abs() < 1e-3 * cpu.depth[*k]).collect();
    let share = |f: &dyn Fn(usize) -> bool| same.iter().filter(|k| f(**k)).count() as f64 / same.len() as f64;
    // Albedo within 4/255: the 8-bit target, and trilinear reads of the mip chain, which
    // adapters blend at their own precision (lavapipe: 95 % of pixels within 1.5/255).
    let albedo_ok = share(&|k| (g[0][k].truncate() - cpu.albedo[k]).abs().max_element() <= 4.0 / 255.0);
    let normal_ok = share(&|k| g[1][k].truncate().dot(cpu.normal[k]) >= 0.999);
    let material_ok = share(&|k| {
        let m = g[3][k];
        (m.x - cpu.roughness[k]).abs().max((m.y - cpu.metallic[k]).abs()).max((m.z - cpu.transparency[k]).abs())
            <= 1.5 / 255.0
    });
    let e_gpu: Vec<Vec3> = epbr_gpu::context::download(ctx, &t.irradiance).expect("E");
    let e_same: Vec<(Vec3, Vec3)> = same.iter().map(|k| (e_gpu[*k], cpu.irradiance[*k])).collect();
    let e_psnr = psnr(&e_same.iter().map(|p| p.0).collect::<Vec<_>>(), &e_same.iter().map(|p| p.1).collect::<Vec<_>>());
    let image = epbr_gpu::context::download(ctx, &output).expect("image");
    let cpu_image = composite_scene(&rendered.loaded.scene, &settings).expect("CPU composite").layers.image;
    let image_psnr = epbr_core::metrics::psnr_tonemapped(&image, &cpu_image);
    eprintln!(
        "engine path vs CPU twin: coverage differs at {coverage_differs}/{n} px; on {} same-surface px albedo {albedo_ok:.4}, normal {normal_ok:.4}, material {material_ok:.4} within tolerance; E {e_psnr:.2} dB; image {image_psnr:.2} dB (tone-mapped)",
        same.len()
    );
    assert!(coverage_differs * 100 <= n, "coverage differs at {coverage_differs} px");
    assert!(same.len() * 10 >= n * 8, "{} same-surface px", same.len());
    assert!(albedo_ok >= 0.99 && normal_ok >= 0.99 && material_ok >= 0.99);
    assert!(e_psnr >= 42.0, "E {e_psnr} dB");
    assert!(image_psnr >= 37.0, "image {image_psnr} dB");
}

/// Every glTF of the fuzz corpus that loads (extreme factors, transforms, lights, texture
/// references) renders through the engine path on the device without a device error, and
/// the frame it composites is finite.
#[test]
fn the_engine_path_renders_the_loadable_fuzz_corpus() {
    use epbr_core::io::gltf::GltfScene;
    use epbr_core::lighting::shadow::ShadowSettings;
    use epbr_core::lighting::{Environment, LightingSettings};
    let Some(ctx) = context() else { return };
    let root = common::repo("tests/fuzz/gltf");
    let mut cases: Vec<PathBuf> =
        std::fs::read_dir(&root).expect("corpus").filter_map(|e| e.ok().map(|e| e.path())).collect();
    cases.sort();
    let lighting =
        LightingSettings { shadows: ShadowSettings { resolution: 32, ..Default::default() }, ..Default::default() };
    let environment = Environment::Constant(Vec3::splat(0.5));
    let output = epbr_gpu::context::output_texture(ctx, "corpus frame", 24, 16);
    let out = output.create_view(&Default::default());
    let mut rendered = 0;
    for case in &cases {
        let Ok(scene) = GltfScene::load(case) else { continue };
        let camera = scene.cameras.first().cloned().unwrap_or_else(|| epbr_core::render::framing_camera(&scene));
        let frame = ctx.checked(
            "corpus frame",
            (|| {
                let mut r = epbr_gpu::SceneRenderer::new(
                    &ctx.device,
                    &ctx.queue,
                    &scene,
                    &environment,
                    lighting,
                    Settings::default(),
                )?;
                let mut encoder = ctx.device.create_command_encoder(&Default::default());
                r.encode(&mut encoder, &camera, 24, 16, &out)?;
                ctx.queue.submit([encoder.finish()]);
                epbr_gpu::context::download(ctx, &output)
            })(),
        );
        match frame {
            Ok(image) => {
                assert!(image.iter().all(|p| p.is_finite()), "{}: a non-finite pixel", case.display());
                rendered += 1;
            }
            // A typed refusal (a camera or frame the device cannot take) is an answer too.
            Err(e @ (epbr_gpu::GpuError::InvalidFrame(_) | epbr_gpu::GpuError::LimitsExceeded { .. })) => {
                eprintln!("{}: {e}", case.display());
            }
            Err(e) => panic!("{}: {e}", case.display()),
        }
    }
    eprintln!("{rendered} corpus scenes rendered on the device");
    assert!(rendered >= 50, "{rendered} rendered");
}

/// The pipeline cache on disk: saved after a composite, read back by the next run, and a
/// file that is not a cache (garbage, truncated) is ignored — the composite is the same.
#[test]
fn a_pipeline_cache_file_round_trips_and_a_bad_one_is_ignored() {
    let Some(ctx) = context() else { return };
    let dir = std::env::temp_dir().join(format!("epbr-pipeline-cache-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let Some(first) = ctx.pipeline_cache(&dir) else {
        // Only Vulkan has pipeline caches; lavapipe (CI) is Vulkan.
        assert!(!ctx.adapter.contains("Vulkan"), "a Vulkan device without PIPELINE_CACHE: {}", ctx.adapter);
        return;
    };
    assert_eq!(first.loaded_bytes, 0, "a new cache");
    let scene = epbr_core::synthetic::scene(32, 24);
    let composite = |cache: &epbr_gpu::context::PipelineCacheFile| {
        let mut c = epbr_gpu::Compositor::new(&ctx.device, &ctx.queue, Settings::default()).expect("compositor");
        c.set_pipeline_cache(Some(cache.cache.clone()));
        epbr_gpu::context::composite_image_with(ctx, &mut c, &scene).expect("composite").layers.image
    };
    let reference = composite(&first);
    let written = first.save().expect("save");
    assert!(written > 0 && first.path.is_file(), "{written} bytes at {}", first.path.display());
    let again = ctx.pipeline_cache(&dir).expect("cache");
    assert_eq!(again.loaded_bytes, written);
    assert_eq!(composite(&again), reference);
    for bad in [b"not a pipeline cache".to_vec(), std::fs::read(&first.path).expect("read")[..written / 2].to_vec()] {
        std::fs::write(&first.path, &bad).expect("write");
        let cache = ctx.pipeline_cache(&dir).expect("a cache despite the file");
        assert_eq!(composite(&cache), reference);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The engine path at the smallest frames (1×1, 2×1, 7×3) and after a size change: finite
/// frames, and the targets follow the size.
#[test]
fn the_engine_path_renders_tiny_frames() {
    use epbr_core::io::gltf::GltfScene;
    use epbr_core::lighting::{Environment, LightingSettings};
    let Some(ctx) = context() else { return };
    let scene = GltfScene::load(&common::repo("assets/gltf/gallery/scene.glb")).expect("gallery");
    let lighting = LightingSettings {
        shadows: epbr_core::lighting::shadow::ShadowSettings { resolution: 64, ..Default::default() },
        ..Default::default()
    };
    let mut r = epbr_gpu::SceneRenderer::new(
        &ctx.device,
        &ctx.queue,
        &scene,
        &Environment::Constant(Vec3::splat(0.3)),
        lighting,
        Settings::default(),
    )
    .expect("upload");
    for (w, h) in [(1u32, 1u32), (2, 1), (7, 3), (1, 1)] {
        let output = epbr_gpu::context::output_texture(ctx, "tiny frame", w, h);
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        r.encode(&mut encoder, &scene.cameras[0], w, h, &output.create_view(&Default::default())).expect("encode");
        ctx.queue.submit([encoder.finish()]);
        let image = epbr_gpu::context::download(ctx, &output).expect("download");
        assert_eq!(image.len(), (w * h) as usize);
        assert!(image.iter().all(|p| p.is_finite() && p.min_element() >= 0.0), "{w}x{h}: {image:?}");
        assert_eq!(r.targets().map(|t| t.irradiance.width()), Some(w));
    }
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    let out = epbr_gpu::context::output_texture(ctx, "zero", 1, 1);
    let zero = r.encode(&mut encoder, &scene.cameras[0], 0, 4, &out.create_view(&Default::default()));
    assert!(matches!(zero, Err(epbr_gpu::GpuError::InvalidFrame(_))), "{zero:?}");
}
