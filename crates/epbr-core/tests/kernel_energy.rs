//! A rough plane reflecting a small bright emitter, against direct numerical integration
//! of the GGX BRDF over the emitter: no path tracer needed. The plane faces the camera at
//! distance 1; the emitter is a disk of radiance 1 in the plane z = 1 behind the camera,
//! whose mirror image is a disk of 4 px radius in the frame's centre. The mirror channel
//! is given exactly (1 where the mirror ray meets the disk) with its travel distances, so
//! what is measured is the kernel: the composite's specular layer against
//! ∫ f_r(ω_i, ω_o)·L·(n·ω_i) dω_i over the disk, per pixel (the profile) and summed over
//! the frame (the energy). f = 750 px makes the footprint f·2α·d_m/(d_v + d_m) = 1000·α
//! px: 2.5 px at roughness 0.05, 1000 px at roughness 1. Off-frame lobe parts have no
//! emitter, so the coverage fill takes them as zero radiance (irradiance 0, irradiance
//! fill).

use epbr_core::bsdf::specular_brdf;
use epbr_core::camera::Camera;
use epbr_core::scene::Channels;
use epbr_core::settings::{CoverageFill, TailReads};
use epbr_core::{Scene, Settings};
use glam::Vec3;

const SIZE: usize = 160;
const FOCAL: f32 = 750.0;
const EMITTER_Z: f32 = 1.0;

/// The emitter's radius: a mirror image of 4 px radius on the plane (lateral scale
/// z_e + 2 from the plane at z = −1 to the emitter plane, through the mirror).
fn emitter_radius() -> f32 {
    4.0 / FOCAL * (EMITTER_Z + 2.0)
}

fn scene(roughness: f32) -> Scene {
    let fov = 2.0 * (SIZE as f32 * 0.5 / FOCAL).atan().to_degrees();
    let camera = Camera::looking_down_z(SIZE, SIZE, fov);
    let mut c = Channels::uniform(SIZE, SIZE, Vec3::ZERO, roughness, 1.0);
    c.irradiance = vec![Vec3::ZERO; c.len()];
    let mut mirror = vec![Vec3::ZERO; c.len()];
    let mut distance = vec![0.0; c.len()];
    for j in 0..SIZE {
        for i in 0..SIZE {
            let d = camera.ray_dir(i as f32, j as f32);
            let p = d / -d.z; // on the plane z = −1
            let idx = j * SIZE + i;
            c.depth[idx] = p.length();
            let lateral = Vec3::new(p.x, p.y, 0.0).length() * (EMITTER_Z + 2.0);
            mirror[idx] = if lateral < emitter_radius() { Vec3::ONE } else { Vec3::ZERO };
            distance[idx] = (EMITTER_Z + 1.0) * p.length();
        }
    }
    c.mirror = Some(mirror);
    c.mirror_distance = Some(distance);
    Scene::new(camera, c).0
}

/// Per pixel, over the disk (a polar grid of 24 × 48 cells): the BRDF integral
/// ∫ f_r·L·(n·ω_i) dω_i, and the split-sum's own reading of it, (A·F0 + B)(n·v, r) ×
/// ∫ L·D(h)(n·h)/(4 v·h) dω_i (the normalized GGX lobe: what the kernel K stands for). The
/// second isolates the kernel; the first adds the split-sum's error (at roughness 1 the
/// BRDF near the mirror direction is far above the table's directional average).
fn truth(scene: &Scene, settings: &Settings, roughness: f32) -> (Vec<f32>, Vec<f32>) {
    let alpha = epbr_core::bsdf::alpha_from_roughness(roughness);
    let lut = epbr_core::lut::SplitSumLut::cached(settings.lut);
    let n = Vec3::Z;
    let (rings, segments) = (24, 48);
    let re = emitter_radius();
    let mut cells = Vec::new();
    for a in 0..rings {
        let (r0, r1) = (re * a as f32 / rings as f32, re * (a + 1) as f32 / rings as f32);
        let area = std::f32::consts::PI * (r1 * r1 - r0 * r0) / segments as f32;
        for b in 0..segments {
            let phi = std::f32::consts::TAU * (b as f32 + 0.5) / segments as f32;
            let r = 0.5 * (r0 + r1);
            cells.push((Vec3::new(r * phi.cos(), r * phi.sin(), EMITTER_Z), area));
        }
    }
    (0..SIZE * SIZE)
        .map(|idx| {
            let (i, j) = (idx % SIZE, idx / SIZE);
            let d = scene.camera.ray_dir(i as f32, j as f32);
            let p = d / -d.z;
            let v = -d;
            let (mut brdf, mut lobe) = (0.0f32, 0.0f32);
            for (q, area) in &cells {
                let to = *q - p;
                let dist2 = to.length_squared();
                let l = to / dist2.sqrt();
                let d_omega = area * l.z.abs() / dist2;
                brdf += specular_brdf(n, v, l, Vec3::splat(0.04), alpha, settings.lut.masking).x
                    * n.dot(l).max(0.0)
                    * d_omega;
                let h = (v + l).normalize();
                lobe += epbr_core::bsdf::ggx_d(n.dot(h), alpha) * n.dot(h) / (4.0 * v.dot(h)) * d_omega;
            }
            let e = lut.sample(n.dot(v), roughness);
            (brdf, e.dielectric_reflectance(settings.fresnel) * lobe)
        })
        .unzip()
}

/// (energy ratio − 1, profile error) of the specular layer against the split-sum
/// truth (the kernel's error), and the energy ratio − 1 against the BRDF integral.
/// Energy: Σ ours / Σ truth − 1 over the frame; profile: max |ours − truth| / max truth.
fn errors(roughness: f32, settings: &Settings) -> (f32, f32, f32) {
    let s = scene(roughness);
    let out = epbr_core::reference::composite_scene(&s, settings).expect("composites");
    let ours: Vec<f32> = out.layers.specular.iter().map(|p| p.x).collect();
    let (brdf, t) = truth(&s, settings, roughness);
    let sum = |v: &[f32]| v.iter().map(|x| *x as f64).sum::<f64>();
    let peak = t.iter().copied().fold(0.0f32, f32::max);
    let profile = ours.iter().zip(&t).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max) / peak;
    ((sum(&ours) / sum(&t) - 1.0) as f32, profile, (sum(&ours) / sum(&brdf) - 1.0) as f32)
}

fn settings(tail: bool) -> Settings {
    Settings { tail_levels: if tail { 8 } else { 0 }, coverage_fill: CoverageFill::Irradiance, ..Settings::default() }
}

/// Stated tolerances, by roughness (footprint 1000·α px), on the kernel's error against
/// the split-sum truth; the BRDF integral's energy is reported beside it.
#[test]
fn the_energy_complete_kernel_integrates_the_emitter() {
    let cases = [(0.05, 0.05, 0.1), (0.1, 0.05, 0.25), (0.2, 0.05, 0.35), (0.5, 0.08, 0.9), (1.0, 0.16, 1.0)];
    let mut report = String::new();
    for (roughness, energy_tol, profile_tol) in cases {
        let (energy, profile, brdf) = errors(roughness, &settings(true));
        let (energy_cut, profile_cut, brdf_cut) = errors(roughness, &settings(false));
        let nearest = Settings { tail_reads: TailReads::Nearest, ..settings(true) };
        let (energy_nearest, profile_nearest, _) = errors(roughness, &nearest);
        let every_pixel = Settings { tail_stride: 1, ..settings(true) };
        let (energy_every, profile_every, _) = errors(roughness, &every_pixel);
        let full_resolution = Settings { tail_finest_level: 0, ..settings(true) };
        let (energy_full, profile_full, _) = errors(roughness, &full_resolution);
        let first_level = Settings { tail_finest_level: 1, ..settings(true) };
        let (energy_first, profile_first, _) = errors(roughness, &first_level);
        report += &format!(
            "r {roughness}: footprint {:.0} px | tail: energy {energy:+.3}, profile {profile:.3}, vs BRDF {brdf:+.3} | nearest reads: energy {energy_nearest:+.3}, profile {profile_nearest:.3} | gathered at every pixel: energy {energy_every:+.3}, profile {profile_every:.3} | full-resolution taps: energy {energy_full:+.3}, profile {profile_full:.3} | from level 1: energy {energy_first:+.3}, profile {profile_first:.3} | core only: energy {energy_cut:+.3}, profile {profile_cut:.3}, vs BRDF {brdf_cut:+.3}\n",
            1000.0 * epbr_core::bsdf::alpha_from_roughness(roughness)
        );
        assert!(energy.abs() <= energy_tol && profile <= profile_tol, "{report}");
        // Gathering the tail at every pixel (the default gathers its coarse rings at every
        // 4th) keeps the emitter's energy and profile within the same tolerances.
        assert!(energy_every.abs() <= energy_tol && profile_every <= profile_tol, "{report}");
        // So do reading full resolution and the first level where the default takes the core.
        assert!(energy_full.abs() <= energy_tol && profile_full <= profile_tol, "{report}");
        assert!(energy_first.abs() <= energy_tol && profile_first <= profile_tol, "{report}");
        // Where the tail matters, bilinear reads beat the nearest cell's blocks.
        if roughness >= 0.2 {
            assert!(profile < 0.8 * profile_nearest, "{report}");
        }
    }
    eprintln!("{report}");
}

/// The tail's cost is bounded and its mass complete, whatever the footprint: at most
/// `tail_rings` rings of 8 taps, and the taps' masses sum to 1 − m_core (the last ring
/// takes the rest), for footprints from 1 px to 10⁵ px, round and elongated, on a 4K frame.
#[test]
fn the_tail_has_bounded_rings_and_all_the_mass() {
    use epbr_core::kernel::Ellipse;
    use epbr_core::pyramid::TAIL_TAPS;
    use epbr_core::reference::tail::{core_mass, tail_taps};
    let reach = (3840.0f32 * 3840.0 + 2160.0 * 2160.0).sqrt();
    let mut taps = Vec::new();
    for rings in [1, 4, 8, 24] {
        let settings = Settings { tail_rings: rings, ..Settings::default() };
        let mut most = 0;
        for c in [1.0f32, 3.0, 10.0, 100.0, 1e3, 1e4, 1e5] {
            for (aspect, xy) in [(1.0, 0.0), (8.0, 0.3)] {
                let k = Ellipse { xx: c * c * aspect, xy: xy * c * c, yy: c * c / aspect };
                let m_core = core_mass(&k, &settings);
                tail_taps(&k, m_core, 12, reach, &settings, &mut taps);
                assert!(taps.len() <= TAIL_TAPS * rings as usize, "c {c}: {} taps", taps.len());
                assert!(taps.iter().all(|t| t.level >= settings.tail_finest_level as usize), "c {c}: a finer level");
                let mass: f32 = taps.iter().map(|t| t.mass).sum();
                if !taps.is_empty() {
                    assert!((mass + m_core - 1.0).abs() < 1e-4, "c {c}, {rings} rings: mass {mass} + core {m_core}");
                }
                most = most.max(taps.len() / TAIL_TAPS);
            }
        }
        // The widest lobes use every ring they are allowed (√2 rings from a 16 px core to
        // ρ ≈ 10 or the 4K frame's diagonal take 20: 24 are never needed).
        assert_eq!(most, (rings as usize).min(20), "{rings} rings allowed");
    }
}

/// A glossy plane seen at n·v 0.34–0.6 under two small lights (`synthetic::glossy_plane`),
/// against the GGX BRDF integrated over each light: the kernel's model (the footprint and
/// the 2D GGX profile) reproduces the highlight where its core is gathered whole, and the
/// peak-matched separable profile brings a small source's peak to it where the marginal
/// falls short by about the product of marginals' π/4.
#[test]
fn the_glossy_plane_matches_the_brdf() {
    use epbr_core::settings::{KernelMode, SeparableProfile};
    let planes = [0.1, 0.25].map(|r| (r, epbr_core::synthetic::glossy_plane(192, 192, r)));
    let run = |roughness: f32, settings: Settings| {
        let plane = &planes.iter().find(|(r, _)| *r == roughness).expect("a plane of that roughness").1;
        let out = epbr_core::reference::composite_scene(&plane.scene, &settings).expect("composites");
        plane.score(&out.layers.specular)
    };
    // The mean fill: the kernel's shape is what is measured, and the robust fill takes the
    // lobe's off-frame parts lower (energy 0.89 against 0.95 at roughness 0.25).
    let wide = Settings { taps: 64, coverage_fill: CoverageFill::LobeIrradiance, ..Settings::default() };
    let exact = run(0.25, Settings { kernel_mode: KernelMode::Exact2d, ..wide });
    let marginal = run(0.25, Settings { separable_profile: SeparableProfile::Marginal, ..wide });
    let matched = run(0.25, Settings { separable_profile: SeparableProfile::PeakMatched, ..wide });
    println!("roughness 0.25, 64 taps: exact 2D {exact:?}\n  marginal {marginal:?}\n  peak-matched {matched:?}");
    assert!(exact.psnr > 38.0, "exact 2D kernel {:.2} dB", exact.psnr);
    for (k, &p) in exact.peaks.iter().enumerate() {
        assert!((p - 1.0).abs() < 0.05, "exact 2D, light {k}: peak {p}");
        let (m, pm) = (marginal.peaks[k], matched.peaks[k]);
        assert!((pm - 1.0).abs() < 0.05, "peak-matched, light {k}: peak {pm}");
        assert!((m - 1.0).abs() > 3.0 * (pm - 1.0).abs(), "light {k}: marginal {m}, peak-matched {pm}");
    }
    assert!(matched.psnr > marginal.psnr + 0.5, "{:.2} against {:.2} dB", matched.psnr, marginal.psnr);
    // The default core (16 taps) at roughness 0.1 holds the whole lobe.
    let marginal = run(0.1, Settings { separable_profile: SeparableProfile::Marginal, ..Settings::default() });
    let matched = run(0.1, Settings { separable_profile: SeparableProfile::PeakMatched, ..Settings::default() });
    println!("roughness 0.1: marginal {marginal:?}\n  peak-matched {matched:?}");
    for (k, (&m, &pm)) in marginal.peaks.iter().zip(&matched.peaks).enumerate() {
        assert!((pm - 1.0).abs() < 0.03, "peak-matched, light {k}: peak {pm}");
        assert!(m < 0.92, "marginal, light {k}: peak {m}");
    }
    assert!(matched.psnr > marginal.psnr + 3.0, "{:.2} against {:.2} dB", matched.psnr, marginal.psnr);
    for score in [&marginal, &matched, &exact] {
        assert!((score.energy - 1.0).abs() < 0.06, "energy {}", score.energy);
    }
}

/// The robust fill ([`CoverageFill::LobeIrradianceRobust`]): a rough plane facing the
/// camera, a dim uniform mirror with a small bright source 4 px from the frame's left edge,
/// whose lobe runs off the frame there. The default fill takes the missing part at the
/// visible mean, which the source dominates (0.373 at the source's pixel); the robust one
/// at its square-root mean (0.159). Where the visible part is uniform the two are the same.
#[test]
fn the_robust_fill_does_not_extrapolate_a_small_source() {
    let (w, h) = (64usize, 48usize);
    let scene = |source: bool| {
        let camera = Camera::looking_down_z(w, h, 40.0);
        let mut c = Channels::uniform(w, h, Vec3::splat(0.5), 0.3, 1.0);
        c.irradiance = vec![Vec3::splat(0.1); c.len()];
        let mut mirror = vec![Vec3::splat(0.1); c.len()];
        if source {
            for j in 23..26 {
                for i in 3..6 {
                    mirror[j * w + i] = Vec3::splat(100.0);
                }
            }
        }
        c.mirror = Some(mirror);
        c.mirror_distance = Some(vec![2.0; c.len()]);
        Scene::new(camera, c).0
    };
    let lobe = Settings { coverage_fill: CoverageFill::LobeIrradiance, ..Settings::default() };
    let robust = Settings { coverage_fill: CoverageFill::LobeIrradianceRobust, ..lobe };
    let specular = |s: &Scene, settings: &Settings| {
        epbr_core::reference::composite_scene(s, settings).expect("composites").layers.specular
    };
    // A uniform mirror: identical, edges included.
    let uniform = scene(false);
    let (a, b) = (specular(&uniform, &lobe), specular(&uniform, &robust));
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| ((*x - *y).abs() / x.abs().max(Vec3::splat(1e-9))).max_element())
        .fold(0.0, f32::max);
    assert!(worst < 1e-5, "uniform mirror: robust differs by {worst}");
    // The source beside the edge: the robust fill is darker there, the same far from it.
    let lit = scene(true);
    let (a, b) = (specular(&lit, &lobe), specular(&lit, &robust));
    let at = 24 * w + 4;
    println!("source pixel: lobe fill {:.4}, robust {:.4}", a[at].x, b[at].x);
    assert!(b[at].x < 0.9 * a[at].x, "robust {} against {}", b[at].x, a[at].x);
    assert!(b[at].x > 0.3 * a[at].x, "robust {} against {}: lost the source", b[at].x, a[at].x);
    // Across the frame only the tail's far reach sees the source: within 5 %.
    let far = 24 * w + 60;
    assert!((a[far].x - b[far].x).abs() <= 0.05 * a[far].x, "far pixel {} against {}", b[far].x, a[far].x);
}
