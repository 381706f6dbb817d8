//! Pull-push hole filling (`Settings::hole_fill`): a glossy wall partly hidden by a nearer
//! box. The wall's own blurred reflection near the box needs the wall's mirror image where
//! the box hides it; the truth is the same wall composited without the box.

use epbr_core::reference::{composite_scene, fill_pull, fill_push, Geometry};
use epbr_core::settings::{CoverageFill, HoleFill};
use epbr_core::{Camera, Channels, Scene, Settings};
use glam::Vec3;

const W: usize = 96;
const H: usize = 64;
const WALL_Z: f32 = -5.0;
const BOX_Z: f32 = -2.5;

fn in_box(i: usize, j: usize) -> bool {
    (36..60).contains(&i) && (20..44).contains(&j)
}

/// Mirror radiance of the wall: linear in the wall position, so the hidden part is
/// exactly what an extrapolation of the visible part predicts.
fn wall_mirror(p: Vec3) -> Vec3 {
    Vec3::new(1.0 + 0.3 * p.x + 0.2 * p.y, 1.0 + 0.1 * p.x, 1.0 - 0.2 * p.y)
}

fn scene(with_box: bool) -> Scene {
    let camera = Camera::looking_down_z(W, H, 40.0);
    let mut c = Channels::uniform(W, H, Vec3::splat(0.5), 0.3, 1.0);
    c.mirror_distance = Some(vec![2.0; W * H]);
    let mirror = c.mirror.as_mut().expect("uniform has a mirror");
    for j in 0..H {
        for i in 0..W {
            let idx = j * W + i;
            let ray = camera.ray_dir(i as f32, j as f32);
            let occluded = with_box && in_box(i, j);
            let z = if occluded { BOX_Z } else { WALL_Z };
            let d = z / ray.z;
            c.depth[idx] = d;
            c.normal[idx] = Vec3::Z;
            mirror[idx] = if occluded { Vec3::splat(10.0) } else { wall_mirror(ray * d) };
        }
    }
    Scene::new(camera, c).0
}

/// Wall pixels within `reach` pixels of the box (outside it).
fn near_box(reach: usize) -> Vec<usize> {
    (0..W * H)
        .filter(|&idx| {
            let (i, j) = (idx % W, idx / W);
            !in_box(i, j) && (36 - reach..60 + reach).contains(&i) && (20 - reach..44 + reach).contains(&j)
        })
        .collect()
}

fn mean_rel_error(settings: &Settings) -> f64 {
    let truth = composite_scene(&scene(false), settings).expect("truth").layers.specular;
    let ours = composite_scene(&scene(true), settings).expect("occluded").layers.specular;
    let px = near_box(12);
    px.iter().map(|&k| ((ours[k] - truth[k]).length() / truth[k].length()) as f64).sum::<f64>() / px.len() as f64
}

#[test]
fn push_finds_the_hidden_wall_plane_behind_the_box() {
    let s = scene(true);
    let settings = Settings::default();
    let g = Geometry::of(&s);
    let mirror = s.channels.mirror.clone().expect("mirror");
    let fill = fill_push(&s, &fill_pull(&s, &g, &mirror, &settings), &settings);
    let mut box_pixels = 0;
    for idx in 0..W * H {
        let (i, j) = (idx % W, idx / W);
        if in_box(i, j) {
            box_pixels += 1;
            assert_eq!(fill.color[idx].w, 1.0, "box pixel ({i}, {j}) found nothing behind it");
            // The point on the hidden plane along this pixel's ray: exactly on the wall.
            assert!((fill.position[idx].z - WALL_Z).abs() < 1e-3, "({i}, {j}): z {}", fill.position[idx].z);
            let truth = wall_mirror(fill.position[idx]);
            let rel = (fill.color[idx].truncate() - truth).length() / truth.length();
            // Coarse levels average the ring of visible wall around the box: linear data
            // is reproduced up to the ring's asymmetry.
            assert!(rel < 0.15, "({i}, {j}): fill {:?} vs wall {truth:?}", fill.color[idx]);
        } else {
            // Nothing lies behind the wall.
            assert_eq!(fill.color[idx].w, 0.0, "wall pixel ({i}, {j}) got a fill");
        }
    }
    assert_eq!(box_pixels, 24 * 24);
}

#[test]
fn pull_push_recovers_the_reflection_a_box_hides() {
    // The fill serves the core's taps; the tail's rings reject occluders without filling
    // (with the tail on, the gain near the box is 36 % instead of more than half).
    for coverage_fill in [CoverageFill::LobeIrradiance, CoverageFill::Renormalize] {
        let off = Settings { coverage_fill, tail_levels: 0, ..Settings::default() };
        let on = Settings { hole_fill: HoleFill::PullPush, ..off };
        let (e_off, e_on) = (mean_rel_error(&off), mean_rel_error(&on));
        println!("{coverage_fill:?}: mean relative error near the box {e_off:.4} off, {e_on:.4} pull-push");
        assert!(e_on < 0.5 * e_off, "{coverage_fill:?}: pull-push {e_on:.4} vs off {e_off:.4}");
    }
}

#[test]
fn pull_push_changes_nothing_without_occluders() {
    let s = scene(false);
    let off = composite_scene(&s, &Settings::default()).expect("off").layers.image;
    let on = composite_scene(&s, &Settings { hole_fill: HoleFill::PullPush, ..Settings::default() })
        .expect("on")
        .layers
        .image;
    assert_eq!(off, on);
}

#[test]
fn fill_passes_run_only_when_set_and_a_mirror_blur_needs_them() {
    use epbr_core::plan::{Pass, Plan, SceneFeatures};
    let rough = SceneFeatures::from_channels(&scene(true).channels);
    let mut smooth_channels = scene(true).channels;
    smooth_channels.roughness.iter_mut().for_each(|r| *r = 0.0);
    let smooth = SceneFeatures::from_channels(&smooth_channels);
    let on = Settings { hole_fill: HoleFill::PullPush, ..Settings::default() };
    let runs = |f: SceneFeatures, s: &Settings| {
        let p = Plan::new(f, s);
        (p.runs(Pass::FillPull), p.runs(Pass::FillPush))
    };
    assert_eq!(runs(rough, &on), (true, true));
    assert_eq!(runs(rough, &Settings::default()), (false, false), "off by default");
    assert_eq!(runs(smooth, &on), (false, false), "no mirror blur, nothing to fill");
}

#[test]
fn pull_push_stays_finite_on_hdr_and_degenerate_input() {
    let on = Settings { hole_fill: HoleFill::PullPush, ..Settings::default() };
    // HDR far beyond f16 and near f32's range: the pyramid's weighted sums must not overflow.
    // Input passes the sanitizer (radiance clamps to 1e30), as every loaded scene does.
    for scale in [1e4f32, 1e30, 3e38] {
        let base = scene(true);
        let mut c = base.channels.clone();
        c.mirror.iter_mut().flatten().for_each(|m| *m = (*m * scale).min(Vec3::splat(f32::MAX)));
        c.irradiance.iter_mut().for_each(|e| *e = (*e * scale).min(Vec3::splat(f32::MAX)));
        let s = Scene::new(base.camera, c).0;
        let out = composite_scene(&s, &on).expect("composite");
        let bad = out.layers.image.iter().filter(|p| !p.is_finite() || p.min_element() < 0.0).count();
        assert_eq!(bad, 0, "mirror × {scale:e}: {bad} non-finite or negative pixels");
    }
    // 1×1, 1×N and N×1 frames, and a frame that is all sky but one pixel.
    for (w, h) in [(1, 1), (1, 9), (9, 1)] {
        let c = Channels::uniform(w, h, Vec3::splat(0.5), 0.5, 2.0);
        let s = Scene::new(Camera::looking_down_z(w, h, 40.0), c).0;
        let out = composite_scene(&s, &on).expect("composite");
        assert!(out.layers.image.iter().all(|p| p.is_finite()), "{w}x{h}");
    }
    let mut c = Channels::uniform(8, 8, Vec3::splat(0.5), 0.5, 2.0);
    c.depth.iter_mut().skip(1).for_each(|d| *d = 0.0);
    let s = Scene::new(Camera::looking_down_z(8, 8, 40.0), c).0;
    let out = composite_scene(&s, &on).expect("composite");
    assert!(out.layers.image.iter().all(|p| p.is_finite()), "lone pixel");
}

#[test]
fn pyramid_depth_stops_at_the_largest_kernel_reach() {
    use epbr_core::pyramid::fill_levels;
    let s = Settings::default(); // max_radius_px = 64: cells up to 128 px
    assert_eq!(fill_levels(3840, 2160, s.max_radius_px), 7);
    assert_eq!(fill_levels(32, 24, s.max_radius_px), 5, "32 px padded: 5 levels to 1×1");
    assert_eq!(fill_levels(1, 1, s.max_radius_px), 1);
    assert_eq!(fill_levels(3840, 2160, 8.0), 4);
}
