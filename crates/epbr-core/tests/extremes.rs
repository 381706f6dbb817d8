//! Numerical stability where the formulas break: the extremes matrix, NaN/Inf input,
//! degenerate normals and depths, tiny images, and the white furnace.

use epbr_core::bsdf::DiffuseModel;
use epbr_core::reference::composite_scene;
use epbr_core::settings::{KernelMode, KernelShape};
use epbr_core::stability::Case;
use epbr_core::{Camera, Channels, Scene, Settings};
use glam::Vec3;

fn frame(w: usize, h: usize, roughness: f32, n_dot_v: f32, metallic: f32, transparency: f32, radiance: f32) -> Scene {
    epbr_core::stability::case_scene(Case { roughness, n_dot_v, metallic, transparency, radiance }, w, h)
}

fn assert_all_finite_non_negative(img: &[Vec3], what: &str) {
    for (k, p) in img.iter().enumerate() {
        assert!(p.is_finite() && p.min_element() >= 0.0, "{what}: pixel {k} = {p}");
    }
}

#[test]
fn extremes_matrix_is_finite_and_non_negative() {
    let settings = [
        Settings::default(),
        Settings { kernel_mode: KernelMode::Exact2d, kernel_shape: KernelShape::Gaussian, ..Settings::default() },
        Settings { hole_fill: epbr_core::settings::HoleFill::PullPush, ..Settings::default() },
    ];
    let r = epbr_core::stability::run_matrix(&settings);
    println!("extremes matrix: {r:?}");
    assert!(r.cases >= 500, "{} cases", r.cases);
    assert_eq!((r.non_finite, r.negative, r.over_bound), (0, 0, 0), "{r:?}");
    assert!(r.furnace_conserving <= 1.0 + 1e-4, "{r:?}");
}

#[test]
fn nan_and_inf_inputs_are_sanitized_and_counted() {
    let bad = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY];
    for &x in &bad {
        let mut c = Channels::uniform(5, 4, Vec3::splat(0.5), 0.3, 2.0);
        c.albedo[1] = Vec3::splat(x);
        c.normal[2] = Vec3::new(x, 0.0, 1.0);
        c.depth[3] = x;
        c.roughness[4] = x;
        c.metallic[5] = x;
        c.transparency[6] = x;
        c.irradiance[7] = Vec3::splat(x);
        c.mirror.as_mut().expect("mirror")[8] = Vec3::splat(x);
        c.background = Some(vec![Vec3::splat(x); 20]);
        c.transparency[9] = 1.0;
        let (scene, report) = Scene::new(Camera::looking_down_z(5, 4, 40.0), c);
        assert!(report.total_non_finite() >= 8, "{x}: {report:?}");
        for s in [Settings::default(), Settings { kernel_mode: KernelMode::Exact2d, ..Settings::default() }] {
            let out = composite_scene(&scene, &s).expect("composite");
            assert_all_finite_non_negative(&out.layers.image, &format!("input {x}"));
        }
    }
}

#[test]
fn degenerate_geometry() {
    let mut c = Channels::uniform(4, 3, Vec3::splat(0.5), 0.5, 2.0);
    c.normal[0] = Vec3::ZERO; // zero length: no surface
    c.normal[1] = Vec3::new(0.0, 0.0, 7.0); // non-unit: normalized
    c.normal[2] = Vec3::new(0.0, 0.0, -1.0); // facing away: n·v clamped
    c.depth[3] = 0.0; // nothing hit
    c.depth[4] = f32::INFINITY; // nothing hit
    c.depth[5] = 1e-30; // at the eye
    c.depth[6] = 1e30; // very far
    c.background = Some(vec![Vec3::new(0.1, 0.2, 0.3); 12]);
    let (scene, report) = Scene::new(Camera::looking_down_z(4, 3, 40.0), c);
    assert_eq!(report.sky_pixels, 3);
    assert_eq!(scene.channels.normal[1], Vec3::Z);
    let out = composite_scene(&scene, &Settings::default()).expect("composite");
    assert_all_finite_non_negative(&out.layers.image, "degenerate");
    // No-surface pixels show the background.
    for idx in [0, 3, 4] {
        assert_eq!(out.layers.image[idx], Vec3::new(0.1, 0.2, 0.3));
    }
}

#[test]
fn tiny_images() {
    for (w, h) in [(1, 1), (1, 9), (9, 1), (2, 1), (1, 2)] {
        for r in [0.0, 0.5, 1.0] {
            let scene = frame(w, h, r, 0.7, 0.0, 0.5, 1.0);
            for s in [Settings::default(), Settings { kernel_mode: KernelMode::Exact2d, ..Settings::default() }] {
                let out = composite_scene(&scene, &s).expect("composite");
                assert_eq!(out.layers.image.len(), w * h);
                assert_all_finite_non_negative(&out.layers.image, &format!("{w}x{h}"));
            }
        }
    }
    // 0×0 composites to nothing.
    let scene = Scene::new(Camera::looking_down_z(0, 0, 40.0), Channels::uniform(0, 0, Vec3::ONE, 0.5, 1.0)).0;
    assert!(composite_scene(&scene, &Settings::default()).expect("empty").layers.image.is_empty());
}

/// White furnace: E = A_mr = A_bg = 1, albedo 1: the energy-conserving Lambert model's
/// directional albedo never exceeds 1 + 1e-4, at any roughness, angle, M and T.
#[test]
fn white_furnace() {
    use epbr_core::stability::furnace;
    let conserving = Settings {
        diffuse: DiffuseModel::Lambert,
        diffuse_energy_conservation: true,
        fresnel: epbr_core::settings::Fresnel::Schlick,
        ..Settings::default()
    };
    let worst = furnace(&conserving).expect("furnace composites");
    // With the exact dielectric Fresnel the coat reflects its own channel and the diffuse
    // keeps the rest: still no more than the light that arrives.
    let exact = Settings { fresnel: epbr_core::settings::Fresnel::Exact, ..conserving };
    let worst_exact = furnace(&exact).expect("furnace composites");
    println!("white furnace: conserving, exact Fresnel max {worst_exact:.5}");
    assert!(worst_exact <= 1.0 + 1e-4, "furnace, exact Fresnel {worst_exact}");
    assert!(worst_exact >= 0.5, "furnace, exact Fresnel {worst_exact}: lost its light");
    let worst_default = furnace(&Settings::default()).expect("furnace composites");
    // A furnace that cannot composite is an error, not a pass.
    assert!(furnace(&Settings { taps: 0, ..Settings::default() }).is_err());
    println!("white furnace: conserving max {worst:.5}, default (Burley, no conservation) max {worst_default:.5}");
    assert!(worst <= 1.0 + 1e-4, "furnace {worst}");
    // Burley with an unweighted specular exceeds 1 (retro-reflection at grazing view on
    // rough surfaces plus the coat): the composite must add nothing beyond its tables.
    let lut = epbr_core::lut::SplitSumLut::cached(Settings::default().lut);
    let fresnel = Settings::default().fresnel;
    let table_max = lut.entries.iter().map(|e| e.burley + e.dielectric_reflectance(fresnel)).fold(0.0f32, f32::max);
    let metal_max = lut.entries.iter().map(|e| e.a + e.b).fold(0.0f32, f32::max);
    println!("tables: Burley + coat max {table_max:.4}, metal max {metal_max:.4}");
    assert!(metal_max <= 1.0 + 1e-4);
    assert!(worst_default <= table_max.max(metal_max) + 1e-4, "default furnace {worst_default} > {table_max}");
}

/// The CPU reference computes in f32 end to end and needs no pre-exposure: every radiance
/// input scaled by k from 1e-10 to 1e10 scales the image by k (1e-5 relative), given and
/// traced, on the matrix frame of 270 material cases.
#[test]
fn the_cpu_reference_is_linear_in_radiance_from_1e_minus_10_to_1e10() {
    for traced in [false, true] {
        let frame = |k: f32| {
            let mut s = epbr_core::stability::matrix_frame(k);
            if traced {
                s.channels.mirror = None;
                s.channels.mirror_distance = None;
            }
            s
        };
        let unit = composite_scene(&frame(1.0), &Settings::default()).expect("composite").layers.image;
        for k in [1e-10f32, 1e-5, 1e5, 1e10] {
            let img = composite_scene(&frame(k), &Settings::default()).expect("composite").layers.image;
            let worst = img
                .iter()
                .zip(&unit)
                .map(|(a, b)| ((*a / k - *b).abs() / (b.abs() + Vec3::splat(1e-6))).max_element())
                .fold(0.0f32, f32::max);
            println!("traced {traced}, x {k:e}: largest relative departure from linearity {worst:.2e}");
            assert!(worst <= 1e-5, "traced {traced}, x {k:e}: {worst:.2e}");
        }
    }
}
