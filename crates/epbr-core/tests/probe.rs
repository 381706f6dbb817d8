//! The radiance probe and the screen-space path: conventions against the shared scenes,
//! the distance-impostor march against analytic geometry, prefiltering invariants, the
//! sky probe, light bounces, emission, the plan, and hostile probes.

#[path = "../../../tests/common/mod.rs"]
mod common;

use epbr_core::plan::{Pass, Plan, SceneFeatures};
use epbr_core::probe::{equirect_dir, equirect_uv, MarchParams, Probe, ProbeFrame};
use epbr_core::reference::probe::{build_pyramid, probe_march};
use epbr_core::reference::{composite_scene, MissSource, NO_HIT};
use epbr_core::scene::sky_probe;
use epbr_core::{Scene, Settings};
use glam::{Mat3, Vec3};

fn march_params(probe: &Probe, steps: u32) -> MarchParams {
    MarchParams {
        steps,
        refine: 8,
        max_distance: probe.max_distance(),
        start_cos: probe.texel_angle().min(std::f32::consts::PI).cos(),
        thickness: 0.03,
        far_side: true,
    }
}

/// A probe at the origin whose distance map is `distance(dir)` (radiance = the direction's
/// colour, so lookups can be checked).
fn analytic_probe(w: usize, h: usize, distance: impl Fn(Vec3) -> f32) -> Probe {
    let mut rad = Vec::new();
    let mut dist = Vec::new();
    for j in 0..h {
        for i in 0..w {
            let d = equirect_dir((i as f32 + 0.5) / w as f32, (j as f32 + 0.5) / h as f32);
            rad.push(d * 0.5 + Vec3::splat(0.5));
            dist.push(distance(d));
        }
    }
    Probe::new(w, h, rad, Some(dist), Vec3::ZERO, Mat3::IDENTITY).0
}

#[test]
fn equirect_mapping_round_trips() {
    for k in 0..200 {
        let u = (k as f32 * 0.618_034).fract();
        let v = 0.02 + 0.96 * (k as f32 * 0.414_214).fract();
        let d = equirect_dir(u, v);
        assert!((d.length() - 1.0).abs() < 1e-5);
        let (u2, v2) = equirect_uv(d);
        let du = (u2 - u).abs().min(1.0 - (u2 - u).abs());
        assert!(du < 1e-4 && (v2 - v).abs() < 1e-4, "{u},{v} -> {u2},{v2}");
    }
    // Poles are defined (u = 0.5) whatever the sign of the zero components.
    assert_eq!(equirect_uv(Vec3::new(0.0, 1.0, -0.0)), (0.5, 0.0));
    assert_eq!(equirect_uv(Vec3::new(-0.0, -1.0, 0.0)), (0.5, 1.0));
}

/// The probes of the shared scenes were captured at the camera: along each pixel's view ray
/// their distance map must give the depth channel and their radiance the beauty image.
#[test]
fn shared_probes_agree_with_the_camera() {
    for name in ["hall", "shopfront", "table"] {
        let Some((scene, beauty)) = common::shared_scene_with_beauty(name) else { continue };
        let probe = scene.probe.as_ref().expect("environment.exr");
        let frame = ProbeFrame::new(probe, &scene.camera);
        let c = &scene.channels;
        let (mut rel, mut n) = (0.0f64, 0usize);
        let mut seen = Vec::with_capacity(c.len());
        for j in 0..c.height {
            for i in 0..c.width {
                let idx = j * c.width + i;
                let d = frame.rotation * scene.camera.ray_dir(i as f32, j as f32);
                seen.push(probe.radiance.sample(d));
                if c.is_surface(idx) {
                    rel += ((probe.distance_along(d) - c.depth[idx]).abs() / c.depth[idx]) as f64;
                    n += 1;
                }
            }
        }
        let rel = rel / n as f64;
        let db = epbr_core::metrics::psnr_tonemapped(&seen, &beauty);
        println!("{name}: probe distance vs depth mean rel {rel:.4}, probe vs beauty {db:.1} dB");
        assert!(rel < 0.02, "{name}: {rel}");
        assert!(db > 25.0, "{name}: {db} dB");
    }
}

#[test]
fn march_hits_a_plane_where_geometry_says() {
    // Ground plane y = −1 around a probe at the origin.
    let probe = analytic_probe(256, 128, |d| if d.y < -1e-3 { 1.0 / -d.y } else { f32::INFINITY });
    let m = march_params(&probe, 64);
    for (p, r) in [
        (Vec3::new(0.3, 0.0, -0.5), Vec3::new(0.2, -1.0, -0.3)),
        (Vec3::new(-0.4, -0.5, -1.0), Vec3::new(-0.5, -0.4, -1.0)),
        (Vec3::new(0.0, 0.5, 0.0), Vec3::new(1.0, -0.2, 0.0)),
    ] {
        let r = r.normalize();
        let exact = (-1.0 - p.y) / r.y;
        let hit = probe_march(&probe, &m, p, r);
        let rel = (hit.distance - exact).abs() / exact;
        let true_dir = (p + r * exact).normalize();
        println!(
            "p {p} r {r}: distance {} (exact {exact}), direction error {:.2e}",
            hit.distance,
            hit.dir.angle_between(true_dir)
        );
        assert!(rel < 0.02, "distance {} against {exact}", hit.distance);
        assert!(hit.dir.angle_between(true_dir) < 2.0 * probe.texel_angle());
        assert!(!hit.hidden);
    }
    // Upwards the ray escapes.
    let hit = probe_march(&probe, &m, Vec3::new(0.0, -0.5, 0.0), Vec3::new(0.3, 1.0, 0.0).normalize());
    assert!(hit.distance.is_infinite() && !hit.hidden);
}

#[test]
fn march_goes_behind_nearer_surfaces() {
    // A room of radius 5 with a near pillar (distance 1) in the directions |u − 0.5| < 0.02
    // (straight ahead, −z). A ray at z = −3 crossing x = 0 passes behind the pillar as the
    // probe sees it; it must reach the wall at |x| = 5 (t = 1 + 4), not stop at the pillar.
    let probe = analytic_probe(512, 256, |d| if equirect_uv(d).0.abs_diff_eq_half(0.02) { 1.0 } else { 5.0 });
    let p = Vec3::new(-1.0, 0.0, -3.0);
    let r = Vec3::X;
    let exact = (25.0f32 - 9.0).sqrt() + 1.0;
    let hit = probe_march(&probe, &march_params(&probe, 256), p, r);
    println!("behind the pillar: distance {} (wall at {exact})", hit.distance);
    assert!((hit.distance - exact).abs() / exact < 0.03, "{}", hit.distance);
    assert!(!hit.hidden, "it came out from behind the pillar");
}

#[test]
fn rays_that_end_hidden_take_the_far_side_of_the_silhouette() {
    // Open sky with a near wall (distance 2) in the directions |u − 0.5| < 0.05 (ahead, −z).
    // A ray from the sky's side whose direction lies within the wall's goes behind the wall
    // past its edge and stays there: the probe has nothing for it. It returns the sky just
    // beside the edge it went behind, not the wall's edge texels.
    let probe = analytic_probe(512, 256, |d| if equirect_uv(d).0.abs_diff_eq_half(0.05) { 2.0 } else { f32::INFINITY });
    let p = Vec3::new(-1.5, 0.0, -2.0);
    let r = Vec3::new(0.3, 0.0, -1.0).normalize();
    let far = probe_march(&probe, &march_params(&probe, 64), p, r);
    let occluder = probe_march(&probe, &MarchParams { far_side: false, ..march_params(&probe, 64) }, p, r);
    println!(
        "far side {} (u {}), occluder {} (u {})",
        far.dir,
        equirect_uv(far.dir).0,
        occluder.dir,
        equirect_uv(occluder.dir).0
    );
    assert!(probe.distance_along(occluder.dir).is_finite(), "the first rejected crossing lies on the wall");
    assert!(probe.distance_along(far.dir).is_infinite(), "the far side is the sky: {}", far.dir);
    // Beside the edge: within a few texels of it, on the side the ray came from.
    let edge = 0.5 - 0.05;
    let du = edge - equirect_uv(far.dir).0;
    assert!(du > 0.0 && du < 4.0 / 512.0, "u {} against the edge {edge}", equirect_uv(far.dir).0);
    // Both travel distances are the crossing's, and both say the march ended hidden.
    assert!((far.distance - occluder.distance).abs() < 1e-6);
    assert!(far.hidden && occluder.hidden);
}

trait HalfBand {
    fn abs_diff_eq_half(self, band: f32) -> bool;
}
impl HalfBand for f32 {
    fn abs_diff_eq_half(self, band: f32) -> bool {
        (self - 0.5).abs() < band
    }
}

#[test]
fn prefiltering_preserves_a_constant_probe_and_widens_with_roughness() {
    let constant = Probe::new(64, 32, vec![Vec3::new(0.2, 0.5, 3.0); 64 * 32], None, Vec3::ZERO, Mat3::IDENTITY).0;
    let pyr = build_pyramid(&constant, 6, 64);
    for level in pyr.prefiltered.iter().chain(std::iter::once(&pyr.irradiance)) {
        for t in &level.texels {
            assert!((*t - Vec3::new(0.2, 0.5, 3.0)).abs().max_element() < 1e-4, "{t}");
        }
    }
    // A single bright texel spreads more at higher roughness, and keeps its energy.
    let mut texels = vec![Vec3::ZERO; 64 * 32];
    texels[16 * 64 + 32] = Vec3::splat(1000.0);
    let spot = Probe::new(64, 32, texels, None, Vec3::ZERO, Mat3::IDENTITY).0;
    let pyr = build_pyramid(&spot, 6, 256);
    let spread = |img: &epbr_core::probe::ProbeImage| {
        let peak = img.texels.iter().map(|t| t.x).fold(0.0, f32::max);
        img.texels.iter().filter(|t| t.x > 0.1 * peak).count() as f32 / img.texels.len() as f32
    };
    let s: Vec<f32> = pyr.prefiltered.iter().map(spread).collect();
    println!("fraction of texels above 10% of the peak, per level: {s:?}");
    for k in 1..s.len() {
        assert!(s[k] >= s[k - 1], "{s:?}");
    }
    assert!(s[s.len() - 1] > 10.0 * s[0], "{s:?}");
}

#[test]
fn the_sky_probe_holds_the_sky_the_frame_shows() {
    let mut scene = epbr_core::synthetic::scene(64, 48);
    // Half the frame hits nothing: the upper rows show the background's sky.
    let c = &mut scene.channels;
    let sky = |j: usize| Vec3::new(0.2, 0.3 + 0.01 * j as f32, 0.9);
    let mut bg = c.background.clone().unwrap_or_else(|| vec![Vec3::ZERO; c.len()]);
    for j in 0..24 {
        for i in 0..64 {
            let idx = j * 64 + i;
            c.depth[idx] = 0.0;
            c.normal[idx] = Vec3::ZERO;
            bg[idx] = sky(j);
        }
    }
    c.background = Some(bg);
    let probe = sky_probe(&scene, None).expect("sky pixels");
    for j in [2usize, 10, 20] {
        let d = scene.camera.ray_dir(32.0, j as f32);
        let got = probe.radiance.sample(d);
        assert!((got - sky(j)).abs().max_element() < 0.02, "row {j}: {got} against {}", sky(j));
    }
    // Directions the frame does not show are extrapolated from the sky it shows, not black.
    let behind = probe.radiance.sample(Vec3::new(0.0, 0.3, 1.0));
    assert!(behind.min_element() > 0.1, "{behind}");
    // With a fill colour they take it.
    let filled = sky_probe(&scene, Some(Vec3::splat(7.0))).expect("sky");
    assert_eq!(filled.radiance.sample(Vec3::new(0.0, -0.9, 0.3).normalize()), Vec3::splat(7.0));
    assert!(sky_probe(&epbr_core::synthetic::scene(8, 8), None).is_none(), "no sky pixels, no probe");
}

fn traced_synthetic() -> Scene {
    let mut s = epbr_core::synthetic::scene(96, 64).with_probe(epbr_core::synthetic::probe(64, 32));
    s.channels.mirror = None;
    s.channels.mirror_distance = None;
    s.channels.radiance = None;
    s
}

#[test]
fn a_second_bounce_adds_what_hit_pixels_reflect() {
    // Without a probe: bounces gather the previous composite at the hits.
    let mut scene = traced_synthetic();
    scene.probe = None;
    let one =
        Settings { ssrt: epbr_core::settings::SsrtSettings { bounces: 1, ..Default::default() }, ..Default::default() };
    let two =
        Settings { ssrt: epbr_core::settings::SsrtSettings { bounces: 2, ..Default::default() }, ..Default::default() };
    let a = composite_scene(&scene, &one).expect("1 bounce");
    let b = composite_scene(&scene, &two).expect("2 bounces");
    let t = b.traced.as_ref().expect("traced");
    let (mut changed_hit, mut changed_miss, mut hits) = (0usize, 0usize, 0usize);
    for i in 0..scene.channels.len() {
        let moved = (b.mirror[i] - a.mirror[i]).abs().max_element() > 1e-6;
        if t.hit[i] == NO_HIT || t.confidence[i] == 0.0 {
            changed_miss += moved as usize;
        } else {
            hits += 1;
            changed_hit += moved as usize;
        }
    }
    println!(
        "{hits} pixels with hits, {changed_hit} changed by bounce 2; {changed_miss} misses changed; bounces {} {}",
        a.plan.bounces, b.plan.bounces
    );
    assert!(hits > 100 && changed_hit > hits / 2, "{changed_hit} of {hits}");
    assert_eq!(changed_miss, 0, "a miss's radiance does not depend on the bounce");
    // Bounce 2 gathers at least what bounce 1 had (it adds the specular term of hit pixels).
    let mean = |v: &[Vec3]| v.iter().map(|p| p.x + p.y + p.z).sum::<f32>() / v.len() as f32;
    assert!(mean(&b.mirror) > mean(&a.mirror));
    assert_eq!(b.plan.bounces, 2);
}

#[test]
fn emission_is_added_and_reflected() {
    let mut scene = epbr_core::synthetic::scene(96, 64);
    scene.channels.mirror = None;
    scene.channels.mirror_distance = None;
    scene.channels.radiance = None;
    let plain = composite_scene(&scene, &Settings::default()).expect("plain");
    let n = scene.channels.len();
    // An emitter: the upper 10 rows (the back wall) glow.
    let glow = Vec3::new(20.0, 10.0, 5.0);
    scene.channels.emission = Some((0..n).map(|i| if i / 96 < 10 { glow } else { Vec3::ZERO }).collect());
    let lit = composite_scene(&scene, &Settings::default()).expect("lit");
    for i in 0..96 * 10 {
        if scene.channels.is_surface(i) {
            let added = lit.layers.image[i] - plain.layers.image[i];
            assert!((added - glow).abs().max_element() < 0.05 * glow.max_element() + 1e-3, "pixel {i}: {added}");
        }
    }
    // Somewhere a traced mirror ray sees the emitter: the specular layer grows below it.
    let gain: f32 = (96 * 10..n).map(|i| (lit.layers.specular[i] - plain.layers.specular[i]).max_element()).sum();
    println!("specular gained {gain:.2} over the pixels below the emitter");
    assert!(gain > 1.0, "{gain}");
}

#[test]
fn the_plan_counts_bounces_and_probe_passes() {
    let scene = traced_synthetic();
    let f = SceneFeatures::of_scene(&scene);
    assert!(f.probe_given && f.probe_distance_given);
    let count = |p: &Plan, pass: Pass| p.steps.iter().filter(|s| s.pass == pass).count();
    // Re-shaded hits take their specular from the probe: no further bounce.
    let mut s = Settings::default();
    s.ssrt.bounces = 3;
    assert_eq!(count(&Plan::new(f, &s), Pass::GatherBounce), 0, "re-shaded hits");
    // Without re-shading (or over a given radiance.exr) bounces are gathered.
    let over_radiance = SceneFeatures { radiance_given: true, ..f };
    assert_eq!(count(&Plan::new(over_radiance, &s), Pass::GatherBounce), 2, "radiance.exr is not re-shaded");
    for bounces in 1..=4u32 {
        let mut s = Settings::default();
        s.ssrt.bounces = bounces;
        s.probe.reshade_hits = false;
        s.probe.prefilter_levels = 6;
        let plan = Plan::new(f, &s);
        assert_eq!(count(&plan, Pass::GatherBounce), bounces as usize - 1);
        assert_eq!(count(&plan, Pass::Composite), bounces as usize);
        assert_eq!(count(&plan, Pass::BlurMirrorHorizontal), bounces as usize);
        assert_eq!(count(&plan, Pass::PrefilterProbe), 1);
    }
    assert_eq!(count(&Plan::new(f, &Settings::default()), Pass::PrefilterProbe), 0, "prefiltering off (default)");
    let given = SceneFeatures { mirror_given: true, ..f };
    let mut prefiltered = Settings::default();
    prefiltered.probe.prefilter_levels = 6;
    assert_eq!(count(&Plan::new(given, &prefiltered), Pass::PrefilterProbe), 0, "nor the prefiltered probe");
    let plan = Plan::new(
        given,
        &Settings {
            ssrt: epbr_core::settings::SsrtSettings { bounces: 3, ..Default::default() },
            ..Default::default()
        },
    );
    assert_eq!(count(&plan, Pass::GatherBounce), 0, "a given mirror needs no bounce");
    let no_probe = SceneFeatures { probe_given: false, probe_distance_given: false, ..f };
    assert_eq!(count(&Plan::new(no_probe, &prefiltered), Pass::PrefilterProbe), 0);
    // What mirror rays that leave the screen return, per scene.
    assert_eq!(MissSource::of(&scene, &Settings::default()), MissSource::ProbeParallax);
    let mut inf = scene.clone();
    inf.probe.as_mut().expect("probe").distance = None;
    assert_eq!(MissSource::of(&inf, &Settings::default()), MissSource::ProbeAtInfinity);
    let mut none = scene.clone();
    none.probe = None;
    assert_eq!(MissSource::of(&none, &Settings::default()), MissSource::Irradiance);
}

/// Re-shading sees a chrome sphere from the floor as the probe shows the environment in the
/// direction the floor's ray mirrors to, not as the camera sees the sphere.
#[test]
fn reshaded_hits_take_the_view_of_the_ray() {
    let scene = traced_synthetic();
    let on = composite_scene(&scene, &Settings::default()).expect("re-shaded");
    let mut off_settings = Settings::default();
    off_settings.probe.reshade_hits = false;
    off_settings.ssrt.bounces = 1;
    let off = composite_scene(&scene, &off_settings).expect("plain");
    let t = on.traced.as_ref().expect("traced");
    let c = &scene.channels;
    let mut on_metal = 0;
    for i in 0..c.len() {
        let q = t.hit[i];
        if q == NO_HIT {
            assert!((on.mirror[i] - off.mirror[i]).abs().max_element() < 1e-6, "a miss is not re-shaded");
            continue;
        }
        if t.confidence[i] < 1.0 {
            continue;
        }
        let q = q as usize;
        // A hit on a metal pixel gains its (non-zero) specular; the diffuse part is shared.
        if c.metallic[q] > 0.5 && c.transparency[q] == 0.0 {
            on_metal += 1;
            assert!(on.mirror[i].max_element() > off.mirror[i].max_element(), "pixel {i}");
        }
    }
    println!("{on_metal} pixels see the metal sphere through a re-shaded hit");
    assert!(on_metal > 20, "{on_metal}");
}

#[test]
fn hostile_probes_stay_finite() {
    let mut rad = vec![Vec3::splat(1e30); 8 * 4];
    rad[3] = Vec3::splat(f32::NAN);
    rad[5] = Vec3::new(f32::INFINITY, -1.0, f32::NEG_INFINITY);
    let mut dist = vec![0.0f32; 8 * 4];
    dist[7] = f32::NAN;
    dist[9] = 1e9;
    dist[10] = -3.0;
    let (hostile, report) = Probe::new(8, 4, rad, Some(dist), Vec3::new(0.1, 0.2, 0.3), Mat3::IDENTITY);
    assert!(report.radiance >= 2 && report.distance >= 1, "{report:?}");
    let one = Probe::new(1, 1, vec![Vec3::splat(f32::NAN)], Some(vec![0.0]), Vec3::ZERO, Mat3::IDENTITY).0;
    let empty = Probe::new(0, 0, vec![], None, Vec3::ZERO, Mat3::IDENTITY).0;
    for (label, probe) in [("1e30/NaN/0 distances", hostile), ("1x1 NaN", one), ("0x0", empty)] {
        for case in epbr_core::stability::cases().into_iter().step_by(7) {
            let mut scene = epbr_core::stability::case_scene(case, 4, 3).with_probe(probe.clone());
            scene.channels.mirror = None;
            for settings in [
                Settings::default(),
                Settings {
                    probe: epbr_core::settings::ProbeSettings { prefilter_levels: 6, ..Default::default() },
                    ..Default::default()
                },
            ] {
                let out = composite_scene(&scene, &settings).expect("composite");
                for p in &out.layers.image {
                    assert!(p.is_finite() && p.min_element() >= 0.0, "{label} {case:?}: {p}");
                }
            }
        }
    }
}

/// A thin surface in the distance map (negative distance: an emitter plane) is hit only
/// through its front. A ray passing just behind its silhouette, within the thickness rule
/// that makes a solid surface there a hit, passes beside it and escapes.
#[test]
fn thin_probe_surfaces_are_hit_only_from_the_front() {
    let (w, h) = (256usize, 128usize);
    let disk = |signed: f32| {
        let mut d = vec![f32::INFINITY; w * h];
        for j in 0..h {
            for i in 0..w {
                let dir = epbr_core::probe::equirect_dir((i as f32 + 0.5) / w as f32, (j as f32 + 0.5) / h as f32);
                if dir.dot(Vec3::X) > 10f32.to_radians().cos() {
                    d[j * w + i] = signed;
                }
            }
        }
        Probe::new(w, h, vec![Vec3::splat(0.5); w * h], Some(d), Vec3::ZERO, glam::Mat3::IDENTITY).0
    };
    let (thin, solid) = (disk(-2.0), disk(2.0));
    assert_eq!(thin.max_distance(), 2.0);
    assert_eq!(thin.distance_along(Vec3::X), 2.0);
    assert!(thin.signed_distance_along(Vec3::X) < 0.0 && solid.signed_distance_along(Vec3::X) > 0.0);
    let m = march_params(&solid, 256);
    // Through the front: both hit, at the plane x = 2.
    let p = Vec3::new(0.0, 0.0, -1.0);
    let r = (Vec3::new(2.0, 0.0, 0.0) - p).normalize();
    for probe in [&thin, &solid] {
        let hit = probe_march(probe, &m, p, r);
        assert!((hit.distance - 5f32.sqrt()).abs() < 0.05, "frontal: {}", hit.distance);
    }
    // Behind the silhouette, 1 % behind the plane: a hit on the solid disk, none on the thin one.
    let p = Vec3::new(2.02, 0.0, -1.0);
    let r = Vec3::Z;
    assert!(probe_march(&solid, &m, p, r).distance.is_finite(), "solid surfaces have thickness");
    let passed = probe_march(&thin, &m, p, r);
    assert!(passed.distance.is_infinite(), "thin: {}", passed.distance);
    // Negative distances survive sanitizing and writing; -∞ and -1e9 escape.
    assert_eq!(epbr_core::probe::sanitize_probe_distance(-3.0), -3.0);
    assert_eq!(epbr_core::probe::sanitize_probe_distance(-2e9), f32::INFINITY);
    assert_eq!(epbr_core::probe::sanitize_probe_distance(f32::NAN), 0.0);
}
