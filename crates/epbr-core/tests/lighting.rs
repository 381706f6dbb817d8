//! Deferred lighting of rasterized glTF views on synthetic scenes with known answers: a
//! directional and a point light on a plane give E exactly, a spot's cone, a box's shadow,
//! the environment's SH irradiance against brute-force integration, and occlusion.

use epbr_core::io::gltf::{CameraNode, GltfScene, Light, LightKind, Material, Primitive};
use epbr_core::lighting::sh::Sh9;
use epbr_core::lighting::shadow::{ShadowFilter, ShadowSettings};
use epbr_core::lighting::{light_view, BounceSettings, Environment, SceneLights};
use epbr_core::probe::{equirect_dir, ProbeImage};
use epbr_core::raster::rasterize;
use glam::{Mat3, Mat4, Vec3};
use std::f32::consts::PI;

fn material(albedo: Vec3) -> Material {
    Material { base_color: albedo.extend(1.0), metallic: 0.0, roughness: 0.5, ..Material::default() }
}

/// An axis-aligned quad at height `y` facing +Y over [−half, half]².
fn floor(y: f32, half: f32, material: usize) -> Primitive {
    let positions = vec![
        Vec3::new(-half, y, -half),
        Vec3::new(-half, y, half),
        Vec3::new(half, y, half),
        Vec3::new(half, y, -half),
    ];
    Primitive {
        mesh: "floor".into(),
        material: Some(material),
        normals: vec![Vec3::Y; 4],
        positions,
        indices: vec![0, 1, 2, 0, 2, 3],
        ..Primitive::default()
    }
}

/// A closed axis-aligned box with flat faces (outward, counter-clockwise).
fn cuboid(lo: Vec3, hi: Vec3, material: usize) -> Primitive {
    let mut p = Primitive { mesh: "box".into(), material: Some(material), ..Primitive::default() };
    for axis in 0..3 {
        for sign in [-1.0f32, 1.0] {
            let mut n = Vec3::ZERO;
            n[axis] = sign;
            let (u, v) = (
                Vec3::from(std::array::from_fn(|k| (k == (axis + 1) % 3) as u8 as f32)),
                n.cross(Vec3::from(std::array::from_fn(|k| (k == (axis + 1) % 3) as u8 as f32))),
            );
            let centre = (lo + hi) * 0.5 + n * ((hi - lo)[axis] * 0.5);
            let (hu, hv) = ((hi - lo).dot(u.abs()) * 0.5, (hi - lo).dot(v.abs()) * 0.5);
            let base = p.positions.len() as u32;
            for (a, b) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                p.positions.push(centre + u * (a * hu) + v * (b * hv));
                p.normals.push(n);
            }
            p.indices.extend([base, base + 1, base + 2, base, base + 2, base + 3]);
        }
    }
    p
}

fn scene(primitives: Vec<Primitive>, lights: Vec<Light>) -> GltfScene {
    GltfScene {
        path: "synthetic.gltf".into(),
        primitives,
        materials: vec![material(Vec3::splat(0.8)), material(Vec3::splat(0.5))],
        images: Vec::new(),
        textures: Vec::new(),
        cameras: Vec::new(),
        lights,
        extensions_used: Vec::new(),
        notes: Vec::new(),
    }
}

fn camera(eye: Vec3, target: Vec3) -> CameraNode {
    CameraNode {
        name: "test".into(),
        yfov: 0.9,
        aspect: None,
        znear: 0.01,
        zfar: None,
        camera_to_world: Mat4::look_at_rh(eye, target, Vec3::Y).inverse(),
    }
}

fn sun(direction: Vec3, intensity: f32, color: Vec3) -> Light {
    Light {
        name: "sun".into(),
        kind: LightKind::Directional,
        color,
        intensity,
        range: None,
        position: Vec3::ZERO,
        direction: direction.normalize(),
    }
}

const NO_BOUNCE: BounceSettings = BounceSettings { rays: 0, steps: 24, max_distance_scale: 1.0, thickness: 0.05 };

/// World position of pixel `idx` of a rasterized view.
fn world(view: &epbr_core::raster::Rasterized, idx: usize) -> Vec3 {
    let c = &view.camera;
    let (i, j) = (idx % c.width, idx / c.width);
    c.camera_to_world.transform_point3(c.ray_dir(i as f32, j as f32) * view.channels.depth[idx])
}

#[test]
fn a_directional_light_on_a_plane_gives_e_exactly() {
    let dir = Vec3::new(0.3, -1.0, 0.2).normalize();
    let color = Vec3::new(1.0, 0.5, 0.25);
    let s = scene(vec![floor(0.0, 50.0, 0)], vec![sun(dir, 2.0, color)]);
    let view = rasterize(&s, &camera(Vec3::new(0.0, 3.0, 4.0), Vec3::ZERO), 64, 48);
    let expected = color * (2.0 * (-dir).dot(Vec3::Y) / PI);
    for filter in [ShadowFilter::Pcf3, ShadowFilter::Hard, ShadowFilter::Off] {
        let lights =
            SceneLights::new(&s, &Environment::Constant(Vec3::ZERO), &ShadowSettings { resolution: 512, filter });
        for bounce in [NO_BOUNCE, BounceSettings::default()] {
            let lit = light_view(&view, &lights, &bounce);
            let surface: Vec<usize> = (0..view.channels.len()).filter(|k| view.channels.is_surface(*k)).collect();
            assert!(surface.len() > 1000, "the plane fills the lower frame");
            for k in surface {
                let e = lit.irradiance[k];
                assert!(
                    (e - expected).abs().max_element() <= 1e-5 * expected.max_element(),
                    "{filter:?} px {k}: E {e} ≠ {expected}"
                );
            }
        }
    }
}

#[test]
fn a_point_light_falls_off_with_the_square_of_distance_and_the_cosine() {
    let pos = Vec3::new(0.5, 2.0, -0.5);
    let bulb = Light {
        name: "bulb".into(),
        kind: LightKind::Point,
        color: Vec3::ONE,
        intensity: 30.0,
        range: None,
        position: pos,
        direction: Vec3::NEG_Z,
    };
    let s = scene(vec![floor(0.0, 20.0, 0)], vec![bulb.clone()]);
    let view = rasterize(&s, &camera(Vec3::new(0.0, 3.0, 4.0), Vec3::ZERO), 64, 48);
    let lights = SceneLights::new(
        &s,
        &Environment::Constant(Vec3::ZERO),
        &ShadowSettings { resolution: 256, filter: ShadowFilter::Pcf3 },
    );
    let lit = light_view(&view, &lights, &NO_BOUNCE);
    let mut checked = 0;
    for k in (0..view.channels.len()).filter(|k| view.channels.is_surface(*k)) {
        let p = world(&view, k);
        let to = pos - p;
        let expected = 30.0 * (to.normalize().dot(Vec3::Y)) / to.length_squared() / PI;
        let e = lit.irradiance[k].x;
        assert!((e - expected).abs() <= 1e-4 * expected, "px {k} at {p}: E {e} ≠ {expected}");
        checked += 1;
    }
    assert!(checked > 1000);
    // A range window: zero beyond it, 1 − (d/r)⁴ inside.
    let ranged = Light { range: Some(2.5), ..bulb };
    let s = scene(vec![floor(0.0, 20.0, 0)], vec![ranged]);
    let lights = SceneLights::new(&s, &Environment::Constant(Vec3::ZERO), &ShadowSettings::default());
    let lit = light_view(&view, &lights, &NO_BOUNCE);
    for k in (0..view.channels.len()).filter(|k| view.channels.is_surface(*k)) {
        let to = pos - world(&view, k);
        let window = (1.0 - (to.length() / 2.5).powi(4)).clamp(0.0, 1.0);
        let expected = 30.0 * to.normalize().dot(Vec3::Y) / to.length_squared() / PI * window;
        assert!((lit.irradiance[k].x - expected).abs() <= 1e-4 * expected.max(1e-3), "px {k}");
    }
}

#[test]
fn a_spot_light_is_full_inside_its_inner_cone_and_dark_outside_its_outer_cone() {
    let pos = Vec3::new(0.0, 2.0, 0.0);
    let (inner, outer) = (0.3f32, 0.5f32);
    let spot = Light {
        name: "spot".into(),
        kind: LightKind::Spot { inner, outer },
        color: Vec3::ONE,
        intensity: 10.0,
        range: None,
        position: pos,
        direction: Vec3::NEG_Y,
    };
    let s = scene(vec![floor(0.0, 20.0, 0)], vec![spot]);
    let view = rasterize(&s, &camera(Vec3::new(0.0, 6.0, 0.01), Vec3::ZERO), 96, 96);
    let lights = SceneLights::new(&s, &Environment::Constant(Vec3::ZERO), &ShadowSettings::default());
    let lit = light_view(&view, &lights, &NO_BOUNCE);
    let (mut inside, mut outside, mut between) = (0, 0, 0);
    for k in (0..view.channels.len()).filter(|k| view.channels.is_surface(*k)) {
        let to = pos - world(&view, k);
        let angle = (-to.normalize()).dot(Vec3::NEG_Y).acos();
        let full = 10.0 * to.normalize().dot(Vec3::Y) / to.length_squared() / PI;
        let e = lit.irradiance[k].x;
        if angle < inner - 0.01 {
            assert!((e - full).abs() <= 1e-4 * full, "inside: {e} ≠ {full}");
            inside += 1;
        } else if angle > outer + 0.01 {
            assert_eq!(e, 0.0, "outside the outer cone");
            outside += 1;
        } else {
            let t = ((angle.cos() - outer.cos()) / (inner.cos() - outer.cos())).clamp(0.0, 1.0);
            assert!((e - full * t * t).abs() <= 2e-3 * full, "between: {e} ≠ {}", full * t * t);
            between += 1;
        }
    }
    assert!(inside > 100 && outside > 100 && between > 50, "{inside} {outside} {between}");
}

#[test]
fn a_box_casts_its_shadow_along_the_sun() {
    // Sun at 45° toward +x: the unit box's shadow on the floor covers x ∈ [−0.5, 1.5],
    // |z| ≤ 0.5; the camera sees the part beyond the box.
    let dir = Vec3::new(1.0, -1.0, 0.0).normalize();
    let (lo, hi) = (Vec3::new(-0.5, 0.0, -0.5), Vec3::new(0.5, 1.0, 0.5));
    let s = scene(vec![floor(0.0, 3.0, 0), cuboid(lo, hi, 1)], vec![sun(dir, 1.0, Vec3::ONE)]);
    let view = rasterize(&s, &camera(Vec3::new(1.0, 4.0, 3.0), Vec3::new(0.5, 0.0, 0.0)), 160, 120);
    let full = (-dir).dot(Vec3::Y) / PI;
    for filter in [ShadowFilter::Hard, ShadowFilter::Pcf3] {
        let settings = ShadowSettings { resolution: 1024, filter };
        let lights = SceneLights::new(&s, &Environment::Constant(Vec3::ZERO), &settings);
        let lit = light_view(&view, &lights, &NO_BOUNCE);
        // A few shadow-map texels (the map spans the scene's ~8.5 units).
        let margin = 0.05;
        let (mut shadowed, mut lit_px) = (0, 0);
        for k in (0..view.channels.len()).filter(|k| view.channels.is_surface(*k)) {
            let p = world(&view, k);
            if p.y > 1e-3 {
                continue; // the box itself
            }
            let inside = p.x > 0.5 + margin && p.x < 1.5 - margin && p.z.abs() < 0.5 - margin;
            let outside = p.x > 1.5 + margin || p.x < -0.5 - margin || p.z.abs() > 0.5 + margin;
            let e = lit.direct[k].x;
            if inside {
                assert_eq!(e, 0.0, "{filter:?}: floor in the box's shadow at {p} is lit");
                shadowed += 1;
            } else if outside {
                assert!((e - full).abs() < 1e-5, "{filter:?}: open floor at {p}: {e} ≠ {full}");
                lit_px += 1;
            }
        }
        assert!(shadowed > 200 && lit_px > 2000, "{filter:?}: {shadowed} shadowed, {lit_px} lit pixels seen");
    }
}

/// A smooth test sky: a vertical gradient and a broad warm lobe.
fn test_sky(w: usize, h: usize) -> ProbeImage {
    let lobe = Vec3::new(0.5, 0.6, -0.62).normalize();
    let texels = (0..w * h)
        .map(|k| {
            let d = equirect_dir(((k % w) as f32 + 0.5) / w as f32, ((k / w) as f32 + 0.5) / h as f32);
            Vec3::new(0.4, 0.5, 0.7) * (1.0 + 0.6 * d.y) + Vec3::new(1.0, 0.8, 0.5) * d.dot(lobe).max(0.0).powi(2)
        })
        .collect();
    ProbeImage { width: w, height: h, texels }
}

#[test]
fn sh_irradiance_matches_brute_force_integration_within_one_percent() {
    let sky = test_sky(256, 128);
    let sh = Sh9::project(&sky, Mat3::IDENTITY);
    let (w, h) = (sky.width, sky.height);
    let mut worst = 0.0f32;
    for k in 0..64 {
        // Normals spread over the sphere (a Fibonacci spiral).
        let y = 1.0 - 2.0 * (k as f32 + 0.5) / 64.0;
        let phi = k as f32 * 2.399_963;
        let n = Vec3::new((1.0 - y * y).sqrt() * phi.cos(), y, (1.0 - y * y).sqrt() * phi.sin());
        let mut brute = Vec3::ZERO;
        for j in 0..h {
            let v = (j as f32 + 0.5) / h as f32;
            let d_omega = (2.0 * PI / w as f32) * (PI / h as f32) * (v * PI).sin();
            for i in 0..w {
                let d = equirect_dir((i as f32 + 0.5) / w as f32, v);
                brute += sky.texels[j * w + i] * (d.dot(n).max(0.0) * d_omega / PI);
            }
        }
        let e = sh.irradiance(n);
        worst = worst.max(((e - brute).abs() / brute).max_element());
    }
    assert!(worst < 0.01, "SH9 irradiance off by {:.2} % at worst", worst * 100.0);
    // A constant environment is exact.
    let c = Sh9::constant(Vec3::new(0.2, 0.4, 0.8));
    for n in [Vec3::X, Vec3::NEG_Y, Vec3::new(0.6, 0.0, 0.8)] {
        assert!((c.irradiance(n) - Vec3::new(0.2, 0.4, 0.8)).abs().max_element() < 1e-6);
    }
}

#[test]
fn open_ground_sees_the_whole_environment_and_a_corner_sees_less() {
    let env = Vec3::new(0.5, 0.6, 0.7);
    let eye = camera(Vec3::new(0.0, 3.0, 3.0), Vec3::ZERO);
    // Open ground: every bounce ray escapes, E is the sky's exactly.
    let plain = scene(vec![floor(0.0, 30.0, 0)], Vec::new());
    let view = rasterize(&plain, &eye, 128, 96);
    let lights = SceneLights::new(&plain, &Environment::Constant(env), &ShadowSettings::default());
    let lit = light_view(&view, &lights, &BounceSettings::default());
    for k in (0..view.channels.len()).filter(|k| view.channels.is_surface(*k)) {
        assert!((lit.irradiance[k] - env).abs().max_element() < 1e-5, "open ground px {k}: {}", lit.irradiance[k]);
    }
    // Beside a box the ground sees less sky.
    let s =
        scene(vec![floor(0.0, 30.0, 0), cuboid(Vec3::new(-0.5, 0.0, -0.5), Vec3::new(0.5, 1.0, 0.5), 1)], Vec::new());
    let view = rasterize(&s, &eye, 128, 96);
    let lights = SceneLights::new(&s, &Environment::Constant(env), &ShadowSettings::default());
    let open = light_view(&view, &lights, &BounceSettings::default());
    let mut corner = Vec::new();
    for k in (0..view.channels.len()).filter(|k| view.channels.is_surface(*k)) {
        let p = world(&view, k);
        let gap = (p.x.abs() - 0.5).max(p.z.abs() - 0.5);
        if p.y < 1e-3 && gap > 0.0 && gap < 0.1 && p.z > 0.0 {
            corner.push(open.visibility[k]);
        }
    }
    let mean = corner.iter().sum::<f32>() / corner.len().max(1) as f32;
    assert!(corner.len() > 10 && mean < 0.9, "ground beside the box: visibility {mean} over {} px", corner.len());
    // Without rays nothing is occluded.
    let none = light_view(&view, &lights, &NO_BOUNCE);
    assert!(none.visibility.iter().all(|v| *v == 1.0));
}

#[test]
fn a_camera_probe_sees_what_lies_behind_the_camera_at_its_distance() {
    // An emissive wall at z = +5 facing the probe at the origin; the sky elsewhere.
    let glow = Material {
        base_color: Vec3::ZERO.extend(1.0),
        metallic: 0.0,
        emissive: Vec3::new(2.0, 0.5, 0.25),
        double_sided: true,
        ..Material::default()
    };
    let mut s = scene(Vec::new(), Vec::new());
    s.materials.push(glow);
    let wall = Primitive {
        mesh: "wall".into(),
        material: Some(2),
        positions: vec![
            Vec3::new(-5.0, -5.0, 5.0),
            Vec3::new(5.0, -5.0, 5.0),
            Vec3::new(5.0, 5.0, 5.0),
            Vec3::new(-5.0, 5.0, 5.0),
        ],
        normals: vec![Vec3::NEG_Z; 4],
        indices: vec![0, 2, 1, 0, 3, 2],
        ..Primitive::default()
    };
    s.primitives.push(wall);
    let sky = Vec3::new(0.1, 0.2, 0.3);
    let env = Environment::Constant(sky);
    let lights = SceneLights::new(&s, &env, &ShadowSettings::default());
    let prefiltered = epbr_core::render::Prefiltered::new(&env, 16);
    let probe = epbr_core::render::camera_probe(&s, &lights, &prefiltered, Vec3::ZERO, 64, 0.01);
    assert_eq!((probe.radiance.width, probe.radiance.height), (256, 128));
    let distance = probe.distance.as_ref().expect("a distance map");
    let (w, h) = (probe.radiance.width, probe.radiance.height);
    let (mut wall_px, mut sky_px) = (0, 0);
    for (k, &dist) in distance.iter().enumerate() {
        let d = equirect_dir(((k % w) as f32 + 0.5) / w as f32, ((k / w) as f32 + 0.5) / h as f32);
        // Texels well inside the wall's cone and well outside it (nearest resampling).
        let t = 5.0 / d.z.max(1e-6);
        let hit = d.z > 0.0 && (d * t).x.abs() < 4.5 && (d * t).y.abs() < 4.5;
        let miss = d.z <= 0.0 || (d * t).x.abs() > 5.5 || (d * t).y.abs() > 5.5;
        if hit {
            // Its emission, and the dielectric's few per cent of the sky reflected.
            let extra = probe.radiance.texels[k] - Vec3::new(2.0, 0.5, 0.25);
            assert!(
                extra.min_element() >= 0.0 && extra.cmple(sky * 0.1).all(),
                "texel {k} ({d}): {}",
                probe.radiance.texels[k]
            );
            assert!((dist - t).abs() < 0.02 * t, "texel {k}: distance {dist} ≠ {t}");
            wall_px += 1;
        } else if miss {
            assert_eq!(probe.radiance.texels[k], sky, "texel {k}");
            assert!(dist.is_infinite(), "texel {k}: the sky is at infinity");
            sky_px += 1;
        }
    }
    assert!(wall_px > 3000 && sky_px > 20000, "{wall_px} wall and {sky_px} sky texels");
}
