//! Blender multilayer EXRs: Cycles' passes and the AOVs of `tools/blender/epbr_passes.py`
//! mapped to channels.

use super::*;

/// The Cycles passes a Blender multi-layer EXR is read from (`<view layer>.<pass>.<channel>`),
/// with the AOVs `tools/blender/epbr_passes.py` adds.
pub const BLENDER_PASSES: &[&str] = &[
    "Combined",
    "Depth",
    "Normal",
    "DiffCol",
    "DiffDir",
    "DiffInd",
    "Emit",
    "Env",
    "basecolor",
    "roughness",
    "metallic",
    "transmission",
];
/// The passes a Blender file must have.
pub(crate) const BLENDER_REQUIRED: &[&str] = &["basecolor", "Normal", "Depth", "roughness", "DiffDir", "DiffInd"];
/// The view layer `epbr_passes.py` renders the background in (transmissive objects
/// excluded): its Combined is A_bg, the radiance behind transparent surfaces.
pub const BLENDER_BACKGROUND_LAYER: &str = "epbr_background";
/// The view layer `epbr_passes.py --mirror` renders the mirror channel in (every
/// Principled BSDF a perfect mirror for camera rays): its GlossDir + GlossInd is A_mr.
pub const BLENDER_MIRROR_LAYER: &str = "epbr_mirror";

/// The view layer of a Blender multi-layer EXR that holds the ePBR passes: `wanted`, else
/// the one with the most of [`BLENDER_PASSES`] (other than the background layer), if any
/// has DiffDir or basecolor. Two view layers with every required pass are refused (name
/// one with `wanted`), as is a `wanted` layer the file lacks.
pub(crate) fn blender_view_layer(path: &Path, raw: &RawImage, wanted: Option<&str>) -> Result<Option<String>> {
    let candidates = blender_view_layers(raw);
    let has = |v: &str, pass: &str| raw.channels.iter().any(|c| c.layer == format!("{v}.{pass}"));
    if let Some(w) = wanted {
        if candidates.iter().any(|c| c == w) {
            return Ok(Some(w.to_string()));
        }
        return Err(Error::Ambiguous {
            path: path.to_path_buf(),
            what: format!("no Blender view layer '{w}' with ePBR passes (found {})", short_list(&candidates)),
        });
    }
    let complete: Vec<&String> = candidates.iter().filter(|v| BLENDER_REQUIRED.iter().all(|p| has(v, p))).collect();
    if complete.len() > 1 {
        return Err(Error::Ambiguous {
            path: path.to_path_buf(),
            what: format!(
                "view layers {} each hold every ePBR pass: choose one with --view-layer",
                short_list(&complete)
            ),
        });
    }
    Ok(candidates.into_iter().next())
}

/// The view layers that hold ePBR passes, most passes first.
fn blender_view_layers(raw: &RawImage) -> Vec<String> {
    let mut counts: Vec<(String, usize)> = Vec::new();
    for c in &raw.channels {
        let Some((view_layer, pass)) = c.layer.rsplit_once('.') else { continue };
        if view_layer == BLENDER_BACKGROUND_LAYER
            || view_layer == BLENDER_MIRROR_LAYER
            || !BLENDER_PASSES.contains(&pass)
        {
            continue;
        }
        match counts.iter_mut().find(|(v, _)| v == view_layer) {
            Some((_, n)) => *n += 1,
            None => counts.push((view_layer.to_string(), 1)),
        }
    }
    let has = |v: &str, pass: &str| raw.channels.iter().any(|c| c.layer == format!("{v}.{pass}"));
    counts.sort_by_key(|c| std::cmp::Reverse(c.1));
    counts.into_iter().map(|(v, _)| v).filter(|v| has(v, "DiffDir") || has(v, "basecolor")).collect()
}

/// Map a Blender multi-layer EXR: albedo = basecolor (AOV), irradiance = DiffDir + DiffInd
/// (Cycles' diffuse is DiffCol × (DiffDir + DiffInd), and DiffCol = basecolor × (1 − M) ×
/// (1 − T) for the Principled BSDF, so (1 − T)(1 − M)·A·E is Cycles' diffuse), normal =
/// Normal, depth = Depth, roughness / metallic / transparency = the AOVs, emission = Emit,
/// coverage = the basecolor AOV's alpha (the AOVs and Emit divided by it), background =
/// the `epbr_background` layer's Combined, else Env where no pixel is transparent (and
/// Env/(1 − coverage) where a pixel is partly covered), mirror = the `epbr_mirror` layer's
/// GlossDir + GlossInd where the file has it. Combined of the main layer is the reference
/// image and never an input.
pub(crate) fn map_blender(
    path: &Path,
    raw: &RawImage,
    view_layer: &str,
    options: &LoadOptions,
    origins: &mut Vec<ChannelOrigin>,
    found: &mut Vec<(&'static str, PathBuf, Data)>,
) -> Result<()> {
    let pass = |layer: &str, pass: &str| -> Vec<&RawChannel> {
        raw.channels.iter().filter(|c| c.layer == format!("{layer}.{pass}")).collect()
    };
    let missing: Vec<&str> = BLENDER_REQUIRED.iter().copied().filter(|p| pass(view_layer, p).is_empty()).collect();
    if !missing.is_empty() {
        let layers = raw.layer_names();
        return Err(Error::ChannelLayout {
            path: path.to_path_buf(),
            message: format!(
                "Blender view layer '{view_layer}' lacks {} (expected {}; optional metallic, transmission, Emit, Env; found layers {}): render it with tools/blender/epbr_passes.py, which enables the passes and adds the AOVs",
                missing.join(", "),
                BLENDER_REQUIRED.join(", "),
                short_list(&layers)
            ),
        });
    }
    let mut push = |canon: &'static str, what: String, data: Data| -> Result<()> {
        check_strict(path, canon, &data, options)?;
        let what = if what.contains("view layer") { what } else { format!("view layer '{view_layer}', {what}") };
        origins.push(ChannelOrigin {
            channel: canon,
            origin: format!("{} (Blender {what})", path.display()),
            defaulted: false,
        });
        found.push((canon, path.to_path_buf(), data));
        Ok(())
    };
    let mut note = None;
    // The box filter averages AOVs and Emit with the empty part of a pixel (zero); the AOV
    // alpha is the fraction covered. Divided out, the channels hold the surface's own
    // values and the coverage mixes in what shows behind (DiffDir and DiffInd are ratios
    // to DiffCol, so the coverage cancels in them already).
    let basecolor = pass(view_layer, "basecolor");
    let coverage: Option<Vec<f32>> = basecolor
        .iter()
        .find(|c| c.name.eq_ignore_ascii_case("A"))
        .map(|a| a.values.iter().map(|x| x.clamp(0.0, 1.0)).collect());
    let unpremultiply = |i: usize| coverage.as_ref().map_or(1.0, |c| if c[i] > 0.0 { 1.0 / c[i] } else { 1.0 });
    let scalar = |p: &str, note: &mut Option<String>| -> Result<Vec<f32>> {
        let v = pick_scalar(path, &pass(view_layer, p), note)?;
        Ok(v.iter().enumerate().map(|(i, x)| x * unpremultiply(i)).collect())
    };
    let rgb = |p: &str, note: &mut Option<String>| -> Result<Vec<Vec3>> {
        let v = pick_rgb(path, &pass(view_layer, p), note)?;
        Ok(v.iter().enumerate().map(|(i, x)| *x * unpremultiply(i)).collect())
    };
    push("albedo", "basecolor AOV".into(), Data::Rgb(rgb("basecolor", &mut note)?))?;
    push("normal", "Normal".into(), Data::Rgb(pick_rgb(path, &pass(view_layer, "Normal"), &mut note)?))?;
    let mut depth = pick_scalar(path, &pass(view_layer, "Depth"), &mut note)?;
    let filled = fill_silhouette_depth(&mut depth, raw.width, raw.height, coverage.as_deref());
    let what = if filled > 0 {
        format!("Depth; {filled} partly covered silhouette pixels had Cycles' no-hit depth and took their nearest neighbour's")
    } else {
        "Depth".into()
    };
    push("depth", what, Data::Scalar(depth))?;
    push("roughness", "roughness AOV".into(), Data::Scalar(scalar("roughness", &mut note)?))?;
    // Direct + indirect light of one BSDF component (ratios to its colour pass).
    let light = |direct: &[&RawChannel], indirect: &[&RawChannel], note: &mut Option<String>| -> Result<Vec<Vec3>> {
        let (d, i) = (pick_rgb(path, direct, note)?, pick_rgb(path, indirect, note)?);
        Ok(d.iter().zip(&i).map(|(d, i)| *d + *i).collect())
    };
    let irradiance = light(&pass(view_layer, "DiffDir"), &pass(view_layer, "DiffInd"), &mut note)?;
    push("irradiance", "DiffDir + DiffInd".into(), Data::Rgb(irradiance))?;
    let mut transparent = false;
    for (canon, aov) in [("metallic", "metallic"), ("transparency", "transmission")] {
        let chs = pass(view_layer, aov);
        if !chs.is_empty() {
            let v = scalar(aov, &mut note)?;
            transparent |= canon == "transparency" && v.iter().any(|t| *t > 0.0);
            push(canon, format!("{aov} AOV"), Data::Scalar(v))?;
        }
    }
    let emit = pass(view_layer, "Emit");
    if !emit.is_empty() {
        push("emission", "Emit".into(), Data::Rgb(rgb("Emit", &mut note)?))?;
    }
    if let Some(c) = &coverage {
        push("coverage", "basecolor AOV alpha".into(), Data::Scalar(c.clone()))?;
    }
    let (gloss_direct, gloss_indirect) =
        (pass(BLENDER_MIRROR_LAYER, "GlossDir"), pass(BLENDER_MIRROR_LAYER, "GlossInd"));
    match (gloss_direct.is_empty(), gloss_indirect.is_empty()) {
        (true, true) => {}
        (false, false) => {
            // Ratios to GlossCol, like DiffDir and DiffInd: the coverage cancels in them.
            let mirror = light(&gloss_direct, &gloss_indirect, &mut note)?;
            let what = format!(
                "view layer '{BLENDER_MIRROR_LAYER}', GlossDir + GlossInd: camera-ray hits made perfect mirrors"
            );
            push("mirror", what, Data::Rgb(mirror))?;
        }
        _ => {
            return Err(Error::ChannelLayout {
                path: path.to_path_buf(),
                message: format!(
                    "Blender view layer '{BLENDER_MIRROR_LAYER}' has only one of GlossDir and GlossInd: the mirror channel is their sum (render it with tools/blender/epbr_passes.py --mirror)"
                ),
            });
        }
    }
    let background = pass(BLENDER_BACKGROUND_LAYER, "Combined");
    let env = pass(view_layer, "Env");
    // Env is the world's share of the pixel, (1 − coverage)·sky: where a pixel is partly
    // covered, the sky behind it is Env/(1 − coverage).
    let env_rgb = if env.is_empty() { None } else { Some(pick_rgb(path, &env, &mut note)?) };
    let sky_behind = |bg: &mut [Vec3]| {
        if let (Some(c), Some(e)) = (&coverage, &env_rgb) {
            for i in 0..bg.len() {
                if c[i] > 0.0 && c[i] < 1.0 {
                    bg[i] = e[i] / (1.0 - c[i]);
                }
            }
        }
    };
    if !background.is_empty() {
        let what =
            format!("view layer '{BLENDER_BACKGROUND_LAYER}', Combined: the scene without its transmissive objects");
        let mut bg = pick_rgb(path, &background, &mut note)?;
        sky_behind(&mut bg);
        push("background", what, Data::Rgb(bg))?;
    } else if let Some(e) = env_rgb.as_ref().filter(|_| !transparent) {
        // Nothing is transparent: the background is read only where nothing (or not all)
        // is hit, where the world Env shows.
        let mut bg = e.clone();
        sky_behind(&mut bg);
        push("background", "Env: the world where nothing is hit".into(), Data::Rgb(bg))?;
    }
    Ok(())
}

/// Cycles' Depth where a pixel's sample that sets it met nothing.
const CYCLES_NO_HIT_DEPTH: f32 = 1e10;

/// Cycles writes its no-hit depth on silhouette pixels that are partly covered (up to about
/// half: the Depth pass is not averaged), though their normal and AOVs hold the surface:
/// such a pixel takes the nearest depth among its 8 neighbours that have one (the object
/// it belongs to), else it is left as no surface. Returns how many were filled.
fn fill_silhouette_depth(depth: &mut [f32], width: usize, height: usize, coverage: Option<&[f32]>) -> usize {
    let no_hit = |d: f32| d >= 0.5 * CYCLES_NO_HIT_DEPTH || d.is_nan();
    let Some(coverage) = coverage else { return 0 };
    let source = depth.to_vec();
    let mut filled = 0;
    for j in 0..height {
        for i in 0..width {
            let idx = j * width + i;
            if !no_hit(source[idx]) || coverage[idx] <= 0.0 {
                continue;
            }
            let mut nearest = f32::INFINITY;
            for (dx, dy) in [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)] {
                let (x, y) = (i as i64 + dx, j as i64 + dy);
                if x >= 0 && y >= 0 && (x as usize) < width && (y as usize) < height {
                    let d = source[y as usize * width + x as usize];
                    if d > 0.0 && !no_hit(d) {
                        nearest = nearest.min(d);
                    }
                }
            }
            depth[idx] = if nearest.is_finite() { nearest } else { 0.0 };
            filled += usize::from(nearest.is_finite());
        }
    }
    filled
}

/// The view layer of a Blender multi-layer EXR that holds the ePBR passes (see
/// `tools/blender/epbr_passes.py`), `None` for other files.
pub fn blender_view_layer_of(path: &Path, max_pixels: u64) -> Result<Option<String>> {
    blender_view_layer(path, &read_exr(path, max_pixels)?, None)
}
