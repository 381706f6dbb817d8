//! Screen-space ray tracing against the path tracer's own mirror channel on the shared
//! scenes: where SSRT reports an on-screen hit, its hit distance and radiance are
//! compared with `mirror_distance.exr` and `mirror.exr`.

#[path = "../../../tests/common/mod.rs"]
mod common;

use epbr_core::lut::SplitSumLut;
use epbr_core::metrics::luminance;
use epbr_core::reference::{estimate_radiance, trace_mirror};
use epbr_core::settings::SsrtSettings;
use epbr_core::Settings;

struct Report {
    hit_fraction: f64,
    distance_median_rel: f64,
    radiance_median_rel: f64,
}

fn evaluate(name: &str, ssrt: SsrtSettings) -> Option<Report> {
    let scene = common::shared_scene(name)?;
    let c = &scene.channels;
    let settings = Settings { ssrt, ..Settings::default() };
    let lut = SplitSumLut::cached(settings.lut);
    // What the tool traces over when the folder has no radiance image: the composite without specular.
    let radiance = c.radiance.clone().unwrap_or_else(|| estimate_radiance(&scene, &lut, &settings));
    // The pipeline's own trace: the scene's probe for misses and for re-shading hits.
    let probe = epbr_core::reference::ProbeLookup::new(&scene, &settings);
    let traced = trace_mirror(&scene, &radiance, &settings, probe.as_ref());
    let given = c.mirror.as_ref().expect("mirror.exr");
    let given_d = c.mirror_distance.as_ref();
    let mut dist_err = Vec::new();
    let mut rad_err = Vec::new();
    let mut hits = 0usize;
    let mut surfaces = 0usize;
    for i in 0..c.len() {
        if !c.is_surface(i) {
            continue;
        }
        surfaces += 1;
        if traced.confidence[i] < 1.0 {
            continue;
        }
        hits += 1;
        if let Some(d) = given_d {
            if d[i].is_finite() {
                dist_err.push(((traced.distance[i] - d[i]) / d[i]).abs() as f64);
            }
        }
        let (a, b) = (luminance(traced.radiance[i]), luminance(given[i]));
        rad_err.push(((a - b) / b.max(1e-3)).abs() as f64);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let r = Report {
        hit_fraction: hits as f64 / surfaces.max(1) as f64,
        distance_median_rel: median(&mut dist_err),
        radiance_median_rel: median(&mut rad_err),
    };
    println!(
        "{name} ({}{} steps, stride {}): on-screen hits {:.1}% of surface pixels; median |Δd|/d {:.3}; median |ΔL|/L {:.3} (traced over the composite without specular, hits re-shaded from the probe)",
        if ssrt.hiz { "Hi-Z, " } else { "" },
        ssrt.max_steps,
        ssrt.stride_px,
        100.0 * r.hit_fraction,
        r.distance_median_rel,
        r.radiance_median_rel
    );
    Some(r)
}

#[test]
fn traced_hits_agree_with_the_path_tracer() {
    // (scene, max median distance error, max median radiance error), about 1.5× the
    // linear march's measured medians (hall 0.006 / 0.030, shopfront 0.003 / 0.152, table
    // 0.081 / 0.452 with hits re-shaded from the probe; the default Hi-Z walk 0.005 / 0.031,
    // 0.002 / 0.134, 0.063 / 0.071). In `table` most hits land on the glass top:
    // SSRT stops at the pane, whose composite is what the camera sees through it, while the
    // path tracer's mirror ray passes through it; hence its looser bounds.
    for (name, max_d, max_l) in [("hall", 0.01, 0.05), ("table", 0.12, 0.6), ("shopfront", 0.01, 0.25)] {
        let Some(r) = evaluate(name, SsrtSettings::default()) else { continue };
        assert!(r.hit_fraction > 0.02, "{name}: SSRT found almost no hits");
        assert!(r.distance_median_rel < max_d, "{name}: distance error {}", r.distance_median_rel);
        assert!(r.radiance_median_rel < max_l, "{name}: radiance error {}", r.radiance_median_rel);
    }
    // Fewer steps find fewer hits: the knob does what it says.
    if let (Some(few), Some(many)) = (
        evaluate("hall", SsrtSettings { max_steps: 8, ..SsrtSettings::default() }),
        evaluate("hall", SsrtSettings { max_steps: 256, stride_px: 1.0, ..SsrtSettings::default() }),
    ) {
        assert!(few.hit_fraction < many.hit_fraction);
    }
    // Hi-Z finds the hits of a long linear march with a fraction of the steps, as
    // accurately.
    for name in ["hall", "shopfront"] {
        let hiz = SsrtSettings { hiz: true, max_steps: 48, ..SsrtSettings::default() };
        let linear = SsrtSettings { max_steps: 256, stride_px: 1.0, hiz: false, ..SsrtSettings::default() };
        if let (Some(h), Some(l)) = (evaluate(name, hiz), evaluate(name, linear)) {
            assert!(
                h.hit_fraction > 0.8 * l.hit_fraction,
                "{name}: Hi-Z {} vs linear {}",
                h.hit_fraction,
                l.hit_fraction
            );
            assert!(h.distance_median_rel < 0.02, "{name}: Hi-Z distance error {}", h.distance_median_rel);
        }
    }
}

/// A wall mirror facing the camera with a chrome ball and a red box before it (the Blender
/// fixture `tests/fixtures/blender_facing_mirror`, Cycles' Combined as the reference): its
/// rays come back toward the camera and meet the backs of the ball and the box, which SSRT
/// finds as their fronts' pixels from behind. Kept and re-shaded as backs
/// (`BackFaceHit::MirroredNormal`, with the linear march the exits of rays that went through a surface) they
/// must beat marching past them, and no mirror pixel may go black where Cycles' is lit.
#[test]
fn a_mirror_facing_the_camera_shows_the_backs_of_what_stands_before_it() {
    use epbr_core::settings::BackFaceHit;
    use epbr_core::{ChannelSource, LoadOptions};
    let path = common::repo("tests/fixtures/blender_facing_mirror/channels.exr");
    let loaded = epbr_core::io::FolderSource::new(&path).load(&LoadOptions::default()).expect("loads");
    let (_, _, combined) = epbr_core::io::read_layer_rgb(&path, "ViewLayer.Combined", 1 << 28).expect("Combined");
    let given = loaded.scene.channels.mirror.clone().expect("the fixture's mirror layer");
    let mut scene = loaded.scene.clone();
    scene.channels.mirror = None;
    let c = &scene.channels;
    let run = |back_faces: BackFaceHit, hiz: bool| {
        let settings =
            Settings { ssrt: SsrtSettings { back_faces, hiz, ..SsrtSettings::default() }, ..Settings::default() };
        let out = epbr_core::reference::composite_scene(&scene, &settings).expect("composites");
        let psnr = epbr_core::metrics::psnr_tonemapped(&out.layers.image, &combined);
        // Mirror pixels (metallic, smooth) lit in Cycles' mirror channel whose trace is black.
        let black = (0..c.len())
            .filter(|&i| c.is_surface(i) && c.metallic[i] > 0.5 && c.roughness[i] < 0.1)
            .filter(|&i| luminance(given[i]) > 0.05 && luminance(out.mirror[i]) < 0.02 * luminance(given[i]))
            .count();
        (psnr, black)
    };
    // Both marches: the Hi-Z walk (the default; measured 24.09 against 22.54 dB) and the
    // linear one, which also detects exits (23.91 against 22.55 dB).
    for hiz in [true, false] {
        let march = if hiz { "Hi-Z" } else { "linear" };
        let (kept, kept_black) = run(BackFaceHit::MirroredNormal, hiz);
        let (passed, passed_black) = run(BackFaceHit::MarchOn, hiz);
        eprintln!(
            "{march}: mirrored normal {kept:.2} dB ({kept_black} black), march on {passed:.2} dB ({passed_black} black)"
        );
        assert!(kept >= passed + 0.8, "{march}: mirrored normal {kept:.2} dB against march on {passed:.2} dB");
        assert!(kept >= 23.0, "{march}: {kept:.2} dB against Combined");
        assert!(kept_black <= 5, "{march}: {kept_black} black mirror pixels");
    }
}

/// A long stride crosses more than the thickness in one step where a ray meets a surface
/// steeply: the step after one in front of the same surface is a hit however deep it
/// lands, so a 16 px stride still finds most of the hits a 1 px march finds, at the same
/// distances (hall: 27.5 % of the surface pixels against 35.0 %; 16.2 % when such steps
/// marched on behind the surface). What it still misses are thin objects it strides past.
/// The linear march's (the Hi-Z walk has no stride).
#[test]
fn a_long_stride_does_not_step_through_surfaces() {
    for name in ["hall", "shopfront"] {
        let fine = SsrtSettings { max_steps: 1024, stride_px: 1.0, hiz: false, ..SsrtSettings::default() };
        let coarse = SsrtSettings { max_steps: 64, stride_px: 16.0, hiz: false, ..SsrtSettings::default() };
        let (Some(f), Some(c)) = (evaluate(name, fine), evaluate(name, coarse)) else { continue };
        assert!(c.hit_fraction > 0.7 * f.hit_fraction, "{name}: 16 px {} vs 1 px {}", c.hit_fraction, f.hit_fraction);
        assert!(c.distance_median_rel < 0.02, "{name}: 16 px distance error {}", c.distance_median_rel);
    }
}

/// A hit reads the radiance bilinearly where the ray met the surface, over the pixels on
/// the hit's plane only: halfway between two pixels of a plane it reads their mean, and a
/// neighbour on another surface (a depth edge) is left out.
#[test]
fn a_hit_reads_its_surface_bilinearly_and_not_across_an_edge() {
    use epbr_core::reference::{hit_radiance, Geometry};
    use epbr_core::settings::HitFilter;
    use glam::{Vec2, Vec3};
    let camera = epbr_core::Camera::looking_down_z(4, 1, 45.0);
    let mut c = epbr_core::Channels::uniform(4, 1, Vec3::splat(0.5), 0.5, 1.0);
    for i in 0..4 {
        let d = camera.ray_dir(i as f32, 0.0);
        // Pixels 0, 1 and 3 on the plane z = −2, pixel 2 on a wall 3 m behind it.
        let z = if i == 2 { 5.0 } else { 2.0 };
        c.depth[i] = z / -d.z;
        c.normal[i] = Vec3::Z;
    }
    let (scene, _) = epbr_core::Scene::new(camera, c);
    let g = Geometry::of(&scene);
    let radiance = [Vec3::splat(0.0), Vec3::splat(1.0), Vec3::splat(10.0), Vec3::splat(3.0)];
    let s = SsrtSettings::default();
    assert_eq!(s.hit_filter, HitFilter::Bilinear);
    let at = |x: f32| Vec2::new(x, 0.5);
    let read = |pixel: usize, x: f32, s: &SsrtSettings| hit_radiance(&scene, &g, &radiance, pixel, at(x), s).x;
    assert!((read(1, 1.0, &s) - 0.5).abs() < 1e-6, "halfway between pixels 0 and 1: {}", read(1, 1.0, &s));
    assert!((read(1, 1.25, &s) - 0.75).abs() < 1e-6, "a quarter past pixel 0's centre: {}", read(1, 1.25, &s));
    assert!((read(1, 2.0, &s) - 1.0).abs() < 1e-6, "pixel 2 is another surface: {}", read(1, 2.0, &s));
    let nearest = SsrtSettings { hit_filter: HitFilter::Nearest, ..SsrtSettings::default() };
    assert_eq!(read(1, 1.0, &nearest), 1.0);
}

/// A floor (y = −1) and a wall (z = −6) seen from the origin down −z: a mirror's travel
/// distances vary smoothly over each.
fn floor_and_wall(w: usize, h: usize) -> epbr_core::Scene {
    use glam::Vec3;
    let camera = epbr_core::Camera::looking_down_z(w, h, 45.0);
    let mut c = epbr_core::Channels::uniform(w, h, Vec3::splat(0.5), 0.4, 1.0);
    c.mirror = Some(vec![Vec3::ZERO; w * h]);
    for idx in 0..w * h {
        let d = camera.ray_dir((idx % w) as f32, (idx / w) as f32);
        let floor = if d.y < 0.0 { -1.0 / d.y } else { f32::INFINITY };
        let wall = -6.0 / d.z;
        (c.depth[idx], c.normal[idx]) = if floor < wall { (floor, Vec3::Y) } else { (wall, Vec3::Z) };
    }
    epbr_core::Scene::new(camera, c).0
}

/// A given mirror's travel distances traced a ray per 2×2 cell
/// (`DistanceResolution::Half`): each cell's ray is the full trace's ray of the cell's first
/// surface pixel, bit for bit, and where distances vary smoothly (a floor and a wall) a
/// pixel's interpolated distance is within 0.5 % of its own ray's at the median and 5 % at
/// 90 % of the pixels whose ray found a surface. Odd sizes have partial cells. The cells
/// march linearly whatever `ssrt.hiz` says: they are compared with a linear full trace.
#[test]
fn distance_cells_cast_the_first_surface_pixels_ray_and_interpolate_over_a_surface() {
    use epbr_core::reference::{cell_distance, cell_pixel, trace_distance_cells};
    let mut settings = Settings::default();
    settings.ssrt.hiz = false;
    for (w, h) in [(64, 48), (1, 1), (3, 1), (5, 3)] {
        let mut scene = epbr_core::synthetic::scene(w, h);
        scene.channels.mirror_distance = None;
        let full = trace_mirror(&scene, &vec![glam::Vec3::ONE; w * h], &settings, None);
        let cells = trace_distance_cells(&scene, &settings, None);
        assert_eq!((cells.width, cells.height), (w.div_ceil(2), h.div_ceil(2)));
        for k in 0..cells.width * cells.height {
            match cell_pixel(&scene, k % cells.width, k / cells.width) {
                Some(p) => {
                    assert_eq!(cells.distance[k].to_bits(), full.distance[p].to_bits(), "{w}x{h} cell {k}");
                    assert_eq!(cells.depth[k], scene.channels.depth[p]);
                }
                None => assert_eq!(cells.depth[k], 0.0, "{w}x{h} cell {k} holds no surface"),
            }
        }
    }
    let (w, h) = (64, 48);
    let scene = floor_and_wall(w, h);
    let full = trace_mirror(&scene, &vec![glam::Vec3::ONE; w * h], &settings, None);
    let cells = trace_distance_cells(&scene, &settings, None);
    let c = &scene.channels;
    let mut errors: Vec<f32> = (0..w * h)
        .filter(|&i| c.is_surface(i) && full.distance[i].is_finite())
        .map(|i| {
            ((cell_distance(&scene, &cells, i, settings.ssrt.thickness) - full.distance[i]) / full.distance[i]).abs()
        })
        .collect();
    errors.sort_by(f32::total_cmp);
    let n = errors.len();
    assert!(n > 500, "{n} pixels found a surface");
    // Measured: median 0.13 %, 94 % within 5 %; the rest are the floor's rows beside the
    // wall, whose cells' rays were cast from the wall or a row farther from it.
    assert!(errors[n / 2] < 0.005, "median {}", errors[n / 2]);
    let within = errors.iter().filter(|e| **e < 0.05).count();
    assert!(within as f64 >= 0.9 * n as f64, "{within} of {n} within 5 %");
}
