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

/// Run `epbr info`.
pub fn info(args: InfoArgs) -> Result<ExitCode> {
    let loaded = crate::run::load(&args.input, &args.load.options(), true)?;
    let c = &loaded.scene.channels;
    let features = SceneFeatures::of_scene(&loaded.scene);
    let settings = Settings::default();
    let plan = Plan::new(features, &settings);
    let miss = epbr_core::reference::MissSource::of(&loaded.scene, &settings);
    let radiance = epbr_core::exposure::RadianceRange::of_scene(&loaded.scene, settings.environment);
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
