//! `epbr info`.

use anyhow::Result;
use clap::Args;
use epbr_core::plan::{Plan, SceneFeatures};
use epbr_core::Settings;
use glam::Vec3;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `epbr info`.
#[derive(Args, Debug)]
#[command(after_help = "Examples:
  epbr info assets/shopfront
  epbr info scene/ --json | jq .plan.steps")]
pub struct InfoArgs {
    /// Channel folder (or multi-layer EXR file).
    pub input: PathBuf,
    /// Print JSON for scripts.
    #[arg(long)]
    pub json: bool,
    /// How the input is read.
    #[command(flatten)]
    pub load: crate::run::LoadArgs,
}

fn range_f(v: &[f32]) -> [f32; 2] {
    v.iter().fold([f32::INFINITY, f32::NEG_INFINITY], |[lo, hi], x| [lo.min(*x), hi.max(*x)])
}

fn range_v(v: &[Vec3]) -> [f32; 2] {
    v.iter().fold([f32::INFINITY, f32::NEG_INFINITY], |[lo, hi], x| [lo.min(x.min_element()), hi.max(x.max_element())])
}

/// Whether `path` names a glTF file (`.gltf`, `.glb`).
pub fn is_gltf(path: &std::path::Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("gltf") || e.eq_ignore_ascii_case("glb"))
}

/// Run `epbr info`.
pub fn info(args: InfoArgs) -> Result<ExitCode> {
    if is_gltf(&args.input) {
        return gltf_info(&args);
    }
    let loaded = crate::run::load(&args.input, &args.load.options(), true)?;
    let c = &loaded.scene.channels;
    let features = SceneFeatures::of_scene(&loaded.scene);
    let settings = Settings::default();
    let plan = Plan::new(features, &settings);
    let miss = epbr_core::reference::MissSource::of(&loaded.scene, &settings);
    let radiance = epbr_core::exposure::RadianceRange::of_scene(&loaded.scene, &features, &settings);
    let numeric = serde_json::json!({
        "max": radiance.max,
        "low": radiance.low,
        "stops": radiance.stops(),
        "pre_exposure": radiance.pre_exposure(),
        "f16_holds": radiance.fits_f16(),
    });
    let mut ranges: Vec<(&str, [f32; 2])> = vec![
        ("albedo", range_v(&c.albedo)),
        ("depth", range_f(&c.depth)),
        ("roughness", range_f(&c.roughness)),
        ("metallic", range_f(&c.metallic)),
        ("transparency", range_f(&c.transparency)),
        ("irradiance", range_v(&c.irradiance)),
    ];
    for (name, img) in [("mirror", &c.mirror), ("background", &c.background), ("radiance", &c.radiance)] {
        if let Some(i) = img {
            ranges.push((name, range_v(i)));
        }
    }
    if args.json {
        let j = serde_json::json!({
            "input": args.input.display().to_string(),
            "width": c.width,
            "height": c.height,
            "channels": loaded.origins,
            "ranges": ranges.iter().map(|(n, r)| (n.to_string(), serde_json::json!(r))).collect::<serde_json::Map<_, _>>(),
            "sanitized": loaded.sanitized,
            "features": features,
            "mirror_rays_leaving_the_screen": miss,
            "radiance_range": numeric,
            "probe": loaded.scene.probe.as_ref().map(|p| serde_json::json!({
                "width": p.radiance.width,
                "height": p.radiance.height,
                "position": p.position.to_array(),
                "distance_map": p.distance.is_some(),
                "max_distance": p.max_distance(),
            })),
            "plan": plan,
        });
        println!("{}", serde_json::to_string_pretty(&j)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!("{}: {}x{} ({} pixels)", args.input.display(), c.width, c.height, c.len());
    println!("channels:");
    for o in &loaded.origins {
        println!("  {:20} {}{}", o.channel, o.origin, if o.defaulted { " (default)" } else { "" });
    }
    println!("value ranges (after sanitizing):");
    for (n, [lo, hi]) in &ranges {
        println!("  {n:20} [{lo:.4}, {hi:.4}]");
    }
    let nf = loaded.sanitized.total_non_finite();
    println!(
        "NaN/Inf values: {nf}{}",
        if nf > 0 { format!(" {:?}", loaded.sanitized.non_finite) } else { String::new() }
    );
    let clamped: u64 = loaded.sanitized.out_of_range.iter().map(|(_, n)| n).sum();
    println!(
        "values outside their channel's range, clamped: {clamped}{}",
        if clamped > 0 { format!(" {:?}", loaded.sanitized.out_of_range) } else { String::new() }
    );
    println!(
        "surface pixels {}, empty pixels {}, transparent pixels {}, max roughness {:.3}",
        features.surface_pixels, features.sky_pixels, features.transparent_pixels, features.max_roughness
    );
    if let Some(p) = &loaded.scene.probe {
        println!(
            "radiance probe: {}x{} equirect at {:?}, {}",
            p.radiance.width,
            p.radiance.height,
            p.position.to_array(),
            if p.distance.is_some() {
                format!("distance map up to {:.3}", p.max_distance())
            } else {
                "no distance map (at infinity)".into()
            }
        );
    }
    println!("mirror rays that leave the screen: {}", miss.describe());
    println!("{}", describe_range(&radiance));
    println!("passes:");
    for s in &plan.steps {
        println!("  {:28} {}", format!("{:?}", s.pass), s.reason);
    }
    Ok(ExitCode::SUCCESS)
}

/// One line on the frame's radiance range and whether f16 layers hold it.
pub fn describe_range(r: &epbr_core::exposure::RadianceRange) -> String {
    use epbr_core::exposure::F16_RANGE;
    if r.positive == 0 {
        return "radiance range: all black (f16 layers hold it)".into();
    }
    let verdict = if r.fits_f16() {
        "f16 layers hold it".to_string()
    } else {
        format!(
            "wider than the {:.0} stops f16 layers hold: f16 presets composite it with f32 layers",
            F16_RANGE.log2()
        )
    };
    format!(
        "radiance range: brightest {:.4e}, 1 % of values below {:.4e} ({:.1} stops); pre-exposure 2^{}: {verdict}",
        r.max,
        r.low,
        r.stops(),
        r.pre_exposure().log2().round() as i32
    )
}

/// `epbr info SCENE.gltf|.glb`: cameras, lights, materials, geometry, extensions, and what
/// is ignored or approximated.
fn gltf_info(args: &InfoArgs) -> Result<ExitCode> {
    use anyhow::Context as _;
    use epbr_core::io::gltf::{AlphaMode, GltfScene, LightKind};
    let s = GltfScene::load(&args.input).with_context(|| format!("reading {}", args.input.display()))?;
    let bounds = s.bounds().map(|(lo, hi)| [lo.to_array(), hi.to_array()]);
    let position = |m: glam::Mat4| m.transform_point3(Vec3::ZERO).to_array();
    let tex = |t: &Option<epbr_core::io::gltf::TextureRef>| t.map(|t| t.texture);
    if args.json {
        let j = serde_json::json!({
            "input": args.input.display().to_string(),
            "primitives": s.primitives.len(),
            "triangles": s.triangles(),
            "bounds": bounds,
            "cameras": s.cameras.iter().map(|c| serde_json::json!({
                "name": c.name, "yfov": c.yfov, "aspect": c.aspect, "znear": c.znear, "zfar": c.zfar,
                "position": position(c.camera_to_world),
            })).collect::<Vec<_>>(),
            "lights": s.lights.iter().map(|l| serde_json::json!({
                "name": l.name, "kind": format!("{:?}", l.kind), "color": l.color.to_array(),
                "intensity": l.intensity, "range": l.range, "position": l.position.to_array(),
                "direction": l.direction.to_array(),
            })).collect::<Vec<_>>(),
            "materials": s.materials.iter().map(|m| serde_json::json!({
                "name": m.name, "base_color": m.base_color.to_array(), "base_color_texture": tex(&m.base_color_texture),
                "metallic": m.metallic, "roughness": m.roughness,
                "metallic_roughness_texture": tex(&m.metallic_roughness_texture),
                "normal_texture": m.normal_texture.map(|(t, scale)| serde_json::json!({"texture": t.texture, "scale": scale})),
                "emissive": m.emissive.to_array(), "transmission": m.transmission, "ior": m.ior,
                "alpha": format!("{:?}", m.alpha), "double_sided": m.double_sided,
            })).collect::<Vec<_>>(),
            "images": s.images.iter().map(|i| [i.width, i.height]).collect::<Vec<_>>(),
            "extensions_used": s.extensions_used,
            "notes": s.notes,
        });
        println!("{}", serde_json::to_string_pretty(&j)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!("{}: glTF scene", args.input.display());
    println!("geometry: {} primitives, {} triangles", s.primitives.len(), s.triangles());
    if let Some([lo, hi]) = bounds {
        println!("  bounds {lo:?} to {hi:?}");
    }
    let flat = s.primitives.iter().filter(|p| p.flat_normals).count();
    if flat > 0 {
        println!("  {flat} primitives without normals: flat normals");
    }
    println!("cameras:");
    if s.cameras.is_empty() {
        println!("  none");
    }
    for c in &s.cameras {
        println!(
            "  {:20} vertical fov {:.1}°, aspect {}, at {:?}",
            c.name,
            c.yfov.to_degrees(),
            c.aspect.map_or("not stated".into(), |a| format!("{a:.3}")),
            position(c.camera_to_world)
        );
    }
    println!("lights:");
    if s.lights.is_empty() {
        println!("  none");
    }
    for l in &s.lights {
        let kind = match l.kind {
            LightKind::Directional => format!("directional {:.3} lx along {:?}", l.intensity, l.direction.to_array()),
            LightKind::Point => format!("point {:.3} cd at {:?}", l.intensity, l.position.to_array()),
            LightKind::Spot { inner, outer } => format!(
                "spot {:.3} cd at {:?} along {:?}, cone {:.1}°–{:.1}°",
                l.intensity,
                l.position.to_array(),
                l.direction.to_array(),
                inner.to_degrees(),
                outer.to_degrees()
            ),
        };
        let range = l.range.map_or(String::new(), |r| format!(", range {r}"));
        println!("  {:20} {kind}, colour {:?}{range}", l.name, l.color.to_array());
    }
    println!("materials:");
    for m in &s.materials {
        let mut parts = vec![
            format!("base {:?}", m.base_color.to_array()),
            format!("metallic {}", m.metallic),
            format!("roughness {}", m.roughness),
        ];
        if m.base_color_texture.is_some() || m.metallic_roughness_texture.is_some() || m.normal_texture.is_some() {
            parts.push("textured".into());
        }
        if m.transmission > 0.0 {
            parts.push(format!("transmission {} (ior {}, F0 {:.3})", m.transmission, m.ior, m.f0()));
        }
        if m.emissive != Vec3::ZERO {
            parts.push(format!("emissive {:?}", m.emissive.to_array()));
        }
        match m.alpha {
            AlphaMode::Opaque => {}
            AlphaMode::Mask(c) => parts.push(format!("alpha mask at {c}")),
            AlphaMode::Blend => parts.push("alpha blend (as coverage)".into()),
        }
        if m.double_sided {
            parts.push("double-sided".into());
        }
        println!("  {:20} {}", m.name, parts.join(", "));
    }
    println!(
        "extensions used: {}",
        if s.extensions_used.is_empty() { "none".into() } else { s.extensions_used.join(", ") }
    );
    println!("ignored or approximated:");
    if s.notes.is_empty() {
        println!("  nothing");
    }
    for n in &s.notes {
        println!("  {n}");
    }
    println!(
        "render it with `epbr render {}` (rasterized and lit on the CPU, composited on the GPU)",
        args.input.display()
    );
    Ok(ExitCode::SUCCESS)
}
