//! The screen-space path against the given mirror: composite every shared scene with its
//! `mirror.exr`, then without it (SSRT) under the fallback chain's variants, and print
//! tonemapped-sRGB PSNR and FLIP against `beauty.exr`.
//!
//! `cargo run --release -p epbr-core --features flip --example traced_scenes -- INPUT... [--variants a,b]`
//!
//! Each INPUT is a folder of scene folders (`../shared/scenes`, scored against each one's
//! `beauty.exr`) or a Blender `channels.exr` rendered with `epbr_passes.py --mirror`
//! (scored against its Combined pass; the given mirror is the `epbr_mirror` layer).
//! `--variants` keeps the variants whose label contains one of the comma-separated words.
//!
//! With `--attribute` it prints instead where the traced composite loses against the given
//! mirror: the PSNR it would have with one class of pixels taken from the given-mirror
//! composite (bright reflections, glass, metal, dielectric), and by what each pixel's own
//! mirror ray met (an SSRT hit, faded or not; a probe hit; a probe march that ended hidden
//! behind a surface; nothing).

use epbr_core::io::{blender_view_layer_of, read_layer_rgb, read_rgb_exr, FolderSource};
use epbr_core::metrics::{flip_tonemapped, psnr_tonemapped};
use epbr_core::reference::composite_scene;
use epbr_core::settings::{BackFaceHit, HiddenRay, HitFilter, MissFallback};
use epbr_core::{ChannelSource, LoadOptions, Scene, Settings};
use std::path::PathBuf;

fn traced(scene: &Scene) -> Scene {
    let mut s = scene.clone();
    s.channels.mirror = None;
    s.channels.mirror_distance = None;
    s
}

/// The sky pixels' mean background radiance: what a user of a scene without a probe
/// passes as `--environment` (its open sky's colour).
fn sky_colour(scene: &Scene) -> Option<glam::Vec3> {
    let c = &scene.channels;
    let bg = c.background.as_ref()?;
    let sky: Vec<glam::Vec3> = (0..c.len()).filter(|&i| !c.is_surface(i)).map(|i| bg[i]).collect();
    (!sky.is_empty()).then(|| sky.iter().copied().sum::<glam::Vec3>() / sky.len() as f32)
}

/// Which pixels the traced composite loses its PSNR on: the PSNR the traced image would have
/// if the pixels of one class took the given-mirror composite's values instead. Classes:
/// material (glass, metal, dielectric) and the pixels within 8 px of a reflection brighter
/// than 4× the beauty's 99th-percentile luminance.
fn attribute(
    name: &str,
    given: &Scene,
    traced: &Scene,
    beauty: &[glam::Vec3],
) -> Result<(), Box<dyn std::error::Error>> {
    let s = Settings::default();
    let a = composite_scene(given, &s)?.layers.image;
    let out = composite_scene(traced, &s)?;
    let b = out.layers.image;
    let c = &given.channels;
    let (w, h) = (c.width, c.height);
    let mut lum: Vec<f32> = beauty.iter().map(|v| v.dot(glam::Vec3::new(0.2126, 0.7152, 0.0722))).collect();
    lum.sort_by(f32::total_cmp);
    let p99 = lum[((lum.len() as f32 * 0.99) as usize).min(lum.len() - 1)];
    let mirror = c.mirror.as_ref().ok_or("attribution needs mirror.exr")?;
    let mut near = vec![false; w * h];
    for (i, m) in mirror.iter().enumerate() {
        if m.max_element() > 4.0 * p99 {
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            for dy in -8..=8i64 {
                for dx in -8..=8i64 {
                    let (xx, yy) = (x + dx, y + dy);
                    if xx >= 0 && yy >= 0 && xx < w as i64 && yy < h as i64 {
                        near[yy as usize * w + xx as usize] = true;
                    }
                }
            }
        }
    }
    let class = |i: usize| -> &'static str {
        if !c.is_surface(i) {
            "sky"
        } else if c.transparency[i] > 0.0 {
            "glass"
        } else if c.metallic[i] > 0.5 {
            "metal"
        } else {
            "dielectric"
        }
    };
    let base = psnr_tonemapped(&b, beauty);
    print!("{name:10} | traced {base:.2} dB, given {:.2} dB | if given on:", psnr_tonemapped(&a, beauty));
    let with = |pick: &dyn Fn(usize) -> bool| {
        let mixed: Vec<glam::Vec3> = (0..w * h).map(|i| if pick(i) { a[i] } else { b[i] }).collect();
        psnr_tonemapped(&mixed, beauty)
    };
    let n_near = near.iter().filter(|x| **x).count();
    print!(" bright reflections ({n_near} px) {:.2} |", with(&|i| near[i]));
    for k in ["glass", "metal", "dielectric"] {
        let n = (0..w * h).filter(|&i| class(i) == k).count();
        if n > 0 {
            print!(" {k} ({n} px) {:.2} |", with(&|i| class(i) == k));
        }
    }
    println!();
    if let Some(t) = &out.traced {
        let source = ray_sources(traced, &s, t);
        print!("{:10} | by what the pixel's own mirror ray met, if given on:", "");
        for k in RaySource::ALL {
            let n = source.iter().filter(|x| **x == Some(k)).count();
            if n > 0 {
                print!(" {} ({n} px) {:.2} |", k.label(), with(&|i| source[i] == Some(k)));
            }
        }
        println!();
    }
    Ok(())
}

/// What a surface pixel's own mirror ray met in the traced composite.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RaySource {
    /// An SSRT hit at full confidence.
    Screen,
    /// An SSRT hit faded toward the fallback (near the screen's border).
    ScreenFaded,
    /// The probe march met a surface the probe sees.
    ProbeHit,
    /// The probe march ended hidden behind a surface (`probe.hidden_rays`).
    ProbeHidden,
    /// Nothing: the probe or the environment at infinity.
    Escaped,
}

impl RaySource {
    const ALL: [RaySource; 5] =
        [RaySource::Screen, RaySource::ScreenFaded, RaySource::ProbeHit, RaySource::ProbeHidden, RaySource::Escaped];

    fn label(self) -> &'static str {
        match self {
            RaySource::Screen => "SSRT hits",
            RaySource::ScreenFaded => "faded SSRT hits",
            RaySource::ProbeHit => "probe hits",
            RaySource::ProbeHidden => "probe rays ended hidden",
            RaySource::Escaped => "escaped",
        }
    }
}

/// Each pixel's [`RaySource`] (`None` off a surface): the trace's hit and confidence, and
/// where SSRT has none, the probe march again along the pixel's mirror direction.
fn ray_sources(scene: &Scene, s: &Settings, t: &epbr_core::reference::ssrt::Traced) -> Vec<Option<RaySource>> {
    let c = &scene.channels;
    let geometry = epbr_core::reference::Geometry::of(scene);
    let probe = epbr_core::reference::ssrt::ProbeLookup::new(scene, s);
    (0..c.len())
        .map(|i| {
            if !c.is_surface(i) {
                return None;
            }
            if t.hit[i] != epbr_core::reference::ssrt::NO_HIT {
                return Some(if t.confidence[i] >= 1.0 { RaySource::Screen } else { RaySource::ScreenFaded });
            }
            let Some(pl) = &probe else { return Some(RaySource::Escaped) };
            let (p, n) = (geometry.position[i], geometry.normal[i]);
            let v = -scene.camera.ray_dir((i % c.width) as f32, (i / c.width) as f32);
            let r = epbr_core::bsdf::mirror_direction(n, v).normalize_or(n);
            let hit = pl.march_from(p, n, r);
            Some(if hit.hidden {
                RaySource::ProbeHidden
            } else if hit.distance.is_finite() {
                RaySource::ProbeHit
            } else {
                RaySource::Escaped
            })
        })
        .collect()
}

/// A scene to score: its name, its input and the reference image.
type Input = (String, PathBuf, Vec<glam::Vec3>);

/// The scenes to score.
fn inputs(args: &[String]) -> Result<Vec<Input>, Box<dyn std::error::Error>> {
    let max_pixels = LoadOptions::default().max_pixels;
    let mut out = Vec::new();
    for arg in args {
        let path = PathBuf::from(arg);
        if path.is_file() {
            let layer =
                blender_view_layer_of(&path, max_pixels)?.ok_or_else(|| format!("{arg}: not a Blender file"))?;
            let (_, _, combined) = read_layer_rgb(&path, &format!("{layer}.Combined"), max_pixels)?;
            let name = path.parent().and_then(|d| d.file_name()).map(|n| n.to_string_lossy().to_string());
            out.push((name.unwrap_or_else(|| arg.clone()), path, combined));
            continue;
        }
        let mut dirs: Vec<PathBuf> =
            std::fs::read_dir(&path)?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()).collect();
        dirs.sort();
        for dir in dirs {
            let name = dir.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
            let (_, _, beauty) = read_rgb_exr(&dir.join("beauty.exr"), max_pixels)?;
            out.push((name, dir, beauty));
        }
    }
    Ok(out)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let only = args.iter().position(|a| a == "--variants").and_then(|i| args.get(i + 1)).cloned();
    let positional: Vec<String> = args
        .iter()
        .enumerate()
        .filter(|(i, a)| !a.starts_with("--") && (*i == 0 || args[i - 1] != "--variants"))
        .map(|(_, a)| a.clone())
        .collect();
    let positional = if positional.is_empty() { vec!["../shared/scenes".to_string()] } else { positional };
    for (name, input, beauty) in inputs(&positional)? {
        let loaded = FolderSource::new(&input).load(&LoadOptions::default())?;
        let given = loaded.scene.clone();
        let with_probe = traced(&given);
        let mut at_infinity = with_probe.clone();
        if let Some(p) = at_infinity.probe.as_mut() {
            p.distance = None;
        }
        let mut no_probe = with_probe.clone();
        no_probe.probe = None;
        let base = Settings::default();
        let mut variants: Vec<(String, Scene, Settings)> = vec![("given mirror".into(), given.clone(), base)];
        let full = Settings { distance_resolution: epbr_core::settings::DistanceResolution::Full, ..base };
        variants.push(("given mirror, distances at full resolution".into(), given.clone(), full));
        // The defaults before the exact Fresnel, the peak-matched profile and the robust
        // fill, one at a time and all three.
        let schlick = Settings { fresnel: epbr_core::settings::Fresnel::Schlick, ..base };
        variants.push(("given mirror, Schlick Fresnel".into(), given.clone(), schlick));
        let marginal = Settings { separable_profile: epbr_core::settings::SeparableProfile::Marginal, ..base };
        variants.push(("given mirror, marginal profile".into(), given.clone(), marginal));
        let mean_fill = Settings { coverage_fill: epbr_core::settings::CoverageFill::LobeIrradiance, ..base };
        variants.push(("given mirror, mean fill".into(), given.clone(), mean_fill));
        let before = Settings {
            fresnel: epbr_core::settings::Fresnel::Schlick,
            separable_profile: epbr_core::settings::SeparableProfile::Marginal,
            ..mean_fill
        };
        variants.push(("given mirror, Schlick Fresnel, marginal profile, mean fill".into(), given.clone(), before));
        let every_pixel = Settings { tail_stride: 1, ..base };
        variants.push(("given mirror, tail at every pixel".into(), given.clone(), every_pixel));
        let full_resolution = Settings { tail_finest_level: 0, ..every_pixel };
        variants.push(("given mirror, tail at every pixel from full resolution".into(), given, full_resolution));
        variants.push(("traced, no probe".into(), no_probe.clone(), base));
        if with_probe.probe.as_ref().is_some_and(|p| p.distance.is_some()) {
            variants.push(("traced, probe".into(), with_probe.clone(), base));
            variants.push(("traced, probe at infinity".into(), at_infinity, base));
            let mut s = base;
            s.probe.prefilter_levels = 6;
            variants.push(("traced, probe, prefiltered (6 levels)".into(), with_probe.clone(), s));
            for bounces in [1, 2, 3] {
                let mut s = base;
                s.probe.reshade_hits = false;
                s.ssrt.bounces = bounces;
                variants.push((format!("traced, probe, not re-shaded, {bounces} bounce(s)"), with_probe.clone(), s));
            }
            let mut s = base;
            s.ssrt.tangent_planes = false;
            variants.push(("traced, probe, depth steps (no tangent planes)".into(), with_probe.clone(), s));
            let mut s = base;
            s.ssrt.hit_filter = HitFilter::Nearest;
            variants.push(("traced, probe, nearest hit pixel".into(), with_probe.clone(), s));
            let mut s = base;
            s.ssrt.back_faces = BackFaceHit::MarchOn;
            variants.push(("traced, probe, back faces marched on".into(), with_probe.clone(), s));
            let mut s = base;
            s.probe.hidden_rays = HiddenRay::Occluder;
            variants.push(("traced, probe, hidden rays at the occluder".into(), with_probe.clone(), s));
            variants.push(("traced, probe, Schlick Fresnel".into(), with_probe.clone(), schlick));
            variants.push(("traced, probe, mean fill".into(), with_probe.clone(), mean_fill));
            variants.push((
                "traced, probe, Schlick Fresnel, marginal profile, mean fill".into(),
                with_probe.clone(),
                before,
            ));
            let mut s = base;
            s.ssrt.hiz = false;
            variants.push(("traced, probe, linear march".into(), with_probe.clone(), s));
            for steps in [8, 16, 64] {
                let mut s = base;
                s.probe.march_steps = steps;
                variants.push((format!("traced, probe, {steps} march steps"), with_probe.clone(), s));
            }
        } else if let Some(sky) = sky_colour(&no_probe) {
            let mut s = base;
            s.environment = sky;
            s.ssrt.miss = MissFallback::Environment;
            variants.push((
                format!("traced, constant sky {:.3},{:.3},{:.3}", sky.x, sky.y, sky.z),
                no_probe.clone(),
                s,
            ));
            if let Some(p) = epbr_core::scene::sky_probe(&no_probe, None) {
                variants.push(("traced, probe from sky pixels (default)".into(), no_probe.clone().with_probe(p), base));
            }
            if let Some(p) = epbr_core::scene::sky_probe(&no_probe, Some(sky)) {
                variants.push(("traced, sky pixels + constant".into(), no_probe.with_probe(p), base));
            }
        }
        if std::env::args().any(|a| a == "--attribute") {
            attribute(&name, &loaded.scene, &with_probe, &beauty)?;
            continue;
        }
        for (label, scene, settings) in variants {
            if only.as_deref().is_some_and(|o| !o.split(',').any(|o| label.contains(o))) {
                continue;
            }
            let t = std::time::Instant::now();
            let out = composite_scene(&scene, &settings)?;
            let ms = t.elapsed().as_secs_f64() * 1e3;
            let p = psnr_tonemapped(&out.layers.image, &beauty);
            let (w, h) = (scene.channels.width, scene.channels.height);
            let f = flip_tonemapped(&out.layers.image, &beauty, w, h);
            println!("{name:10} | {label:36} | {p:6.2} dB | FLIP {:.4} / {:.4} | {ms:5.0} ms", f.mean, f.p95);
        }
    }
    Ok(())
}
