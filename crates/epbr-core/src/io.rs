//! Channel folders of EXR files (the canonical format of `../shared/scenes/*`), one
//! multi-layer EXR holding the same channels as layers, and image writers.
//!
//! Written files go to a temporary name in the target folder and are renamed into place,
//! so a failure never leaves a partial output behind.

use crate::camera::{Camera, DepthKind, IrradianceKind, NormalSpace};
use crate::error::{Error, Result};
use crate::scene::{ChannelOrigin, ChannelSource, Channels, LoadOptions, LoadedScene, Scene};
use glam::{Mat4, Vec3, Vec4};
use std::path::{Path, PathBuf};

/// Accepted file stems (case-insensitive) for each channel, canonical name first.
pub const CHANNEL_ALIASES: &[(&str, &[&str])] = &[
    ("albedo", &["albedo", "basecolor", "base_color", "diffuse_color", "diffusecolor"]),
    ("normal", &["normal", "normals", "n", "shading_normal"]),
    ("depth", &["depth", "z", "distance", "d"]),
    ("roughness", &["roughness", "rough", "r"]),
    ("metallic", &["metallic", "metalness", "metal", "m"]),
    ("transparency", &["transparency", "transmission", "spec_trans", "t"]),
    ("irradiance", &["irradiance", "diffuse_irradiance", "e", "shading"]),
    ("mirror", &["mirror", "mirror_reflectance", "a_mr", "reflection"]),
    ("background", &["background", "a_bg", "background_radiance"]),
    ("mirror_distance", &["mirror_distance", "reflection_distance"]),
    ("background_distance", &["background_distance", "transmission_distance"]),
    ("radiance", &["radiance", "lit", "direct"]),
    ("emission", &["emission", "emit", "emissive"]),
    ("coverage", &["coverage", "alpha"]),
];

/// Aliases of a canonical channel name.
pub fn aliases(channel: &str) -> &'static [&'static str] {
    CHANNEL_ALIASES.iter().find(|(c, _)| *c == channel).map(|(_, a)| *a).unwrap_or(&[])
}

/// One decoded EXR channel.
struct RawChannel {
    layer: String,
    name: String,
    values: Vec<f32>,
}

/// A decoded EXR: size plus its channels.
struct RawImage {
    width: usize,
    height: usize,
    channels: Vec<RawChannel>,
}

impl RawImage {
    /// The layers' names, in file order (a layer's channels are adjacent).
    fn layer_names(&self) -> Vec<&str> {
        let mut names: Vec<&str> = self.channels.iter().map(|c| c.layer.as_str()).collect();
        names.dedup();
        names
    }
}

fn exr_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Exr { path: path.to_path_buf(), message: e.to_string() }
}

/// Read every channel of every layer, refusing oversized headers before allocating.
fn read_exr(path: &Path, max_pixels: u64) -> Result<RawImage> {
    let meta = exr::meta::MetaData::read_from_file(path, false).map_err(|e| exr_error(path, e))?;
    let mut size = None;
    for header in &meta.headers {
        let (w, h) = (header.layer_size.width(), header.layer_size.height());
        let pixels = w as u64 * h as u64;
        if pixels > max_pixels {
            return Err(Error::TooLarge { path: path.to_path_buf(), width: w, height: h, pixels, max: max_pixels });
        }
        size.get_or_insert((w, h));
    }
    let image = exr::prelude::read_all_flat_layers_from_file(path).map_err(|e| exr_error(path, e))?;
    let (width, height) = size.unwrap_or((0, 0));
    let mut channels = Vec::new();
    for layer in &image.layer_data {
        if (layer.size.width(), layer.size.height()) != (width, height) {
            return Err(Error::ChannelLayout {
                path: path.to_path_buf(),
                message: format!(
                    "layers of different sizes ({}x{} and {width}x{height})",
                    layer.size.width(),
                    layer.size.height()
                ),
            });
        }
        let layer_name = layer.attributes.layer_name.as_ref().map(|t| t.to_string()).unwrap_or_default();
        for ch in &layer.channel_data.list {
            let full = ch.name.to_string();
            // "albedo.R" in a single-part file is layer "albedo", channel "R".
            let (sub_layer, name) = match full.rsplit_once('.') {
                Some((l, n)) => (l.to_string(), n.to_string()),
                None => (String::new(), full.clone()),
            };
            let layer = match (layer_name.is_empty(), sub_layer.is_empty()) {
                (true, _) => sub_layer,
                (false, true) => layer_name.clone(),
                (false, false) => format!("{layer_name}.{sub_layer}"),
            };
            channels.push(RawChannel { layer, name, values: ch.sample_data.values_as_f32().collect() });
        }
    }
    Ok(RawImage { width, height, channels })
}

fn channel_names(chs: &[&RawChannel]) -> String {
    chs.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", ")
}

/// Pick an RGB triple from the channels of one layer: R,G,B or X,Y,Z (any order in the
/// file); a single channel is broadcast to grey.
fn pick_rgb(path: &Path, chs: &[&RawChannel], note: &mut Option<String>) -> Result<Vec<Vec3>> {
    let find = |names: &[&str]| -> Option<&RawChannel> {
        chs.iter().copied().find(|c| names.iter().any(|n| c.name.eq_ignore_ascii_case(n)))
    };
    let triple = match (find(&["R", "red"]), find(&["G", "green"]), find(&["B", "blue"])) {
        (Some(r), Some(g), Some(b)) => Some((r, g, b)),
        _ => match (find(&["X"]), find(&["Y"]), find(&["Z"])) {
            (Some(x), Some(y), Some(z)) => Some((x, y, z)),
            _ => None,
        },
    };
    if let Some((r, g, b)) = triple {
        return Ok(r.values.iter().zip(&g.values).zip(&b.values).map(|((r, g), b)| Vec3::new(*r, *g, *b)).collect());
    }
    if chs.len() == 1 {
        *note = Some(format!("single channel '{}' used as grey", chs[0].name));
        return Ok(chs[0].values.iter().map(|v| Vec3::splat(*v)).collect());
    }
    Err(Error::ChannelLayout {
        path: path.to_path_buf(),
        message: format!("{} channels ({}) where RGB is expected", chs.len(), channel_names(chs)),
    })
}

/// Pick a scalar: the only channel, else Y, else R, else the first.
fn pick_scalar(path: &Path, chs: &[&RawChannel], note: &mut Option<String>) -> Result<Vec<f32>> {
    if chs.is_empty() {
        return Err(Error::ChannelLayout { path: path.to_path_buf(), message: "no channels".into() });
    }
    if chs.len() == 1 {
        return Ok(chs[0].values.clone());
    }
    let pick = ["Y", "R", "Z", "A"]
        .iter()
        .find_map(|n| chs.iter().find(|c| c.name.eq_ignore_ascii_case(n)))
        .unwrap_or(&chs[0]);
    *note = Some(format!("channel '{}' of {} used", pick.name, chs.len()));
    Ok(pick.values.clone())
}

/// Parsed `camera.json`.
#[derive(serde::Deserialize)]
struct CameraJson {
    width: Option<usize>,
    height: Option<usize>,
    fov_y_deg: f32,
    camera_to_world: [[f32; 4]; 4],
    #[serde(default = "default_normal_space")]
    normal_space: NormalSpace,
    #[serde(default = "default_depth")]
    depth: DepthKind,
    #[serde(default)]
    irradiance: IrradianceKind,
}

fn default_normal_space() -> NormalSpace {
    NormalSpace::World
}
fn default_depth() -> DepthKind {
    DepthKind::Distance
}

/// Read `camera.json` (row-major camera-to-world, column 3 = position).
pub fn read_camera(path: &Path) -> Result<Camera> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
    let c: CameraJson =
        serde_json::from_str(&text).map_err(|e| Error::Camera { path: path.to_path_buf(), message: e.to_string() })?;
    if !(c.fov_y_deg.is_finite() && c.fov_y_deg > 0.0 && c.fov_y_deg < 180.0) {
        return Err(Error::Camera {
            path: path.to_path_buf(),
            message: format!("fov_y_deg must be in (0, 180), got {}", c.fov_y_deg),
        });
    }
    let m = c.camera_to_world;
    if m.iter().flatten().any(|x| !x.is_finite()) {
        return Err(Error::Camera {
            path: path.to_path_buf(),
            message: "camera_to_world has non-finite entries".into(),
        });
    }
    let rows = m.map(Vec4::from_array);
    let camera_to_world = Mat4::from_cols(rows[0], rows[1], rows[2], rows[3]).transpose();
    Ok(Camera {
        width: c.width.unwrap_or(0),
        height: c.height.unwrap_or(0),
        fov_y: c.fov_y_deg.to_radians(),
        camera_to_world,
        normal_space: c.normal_space,
        depth: c.depth,
        irradiance: c.irradiance,
    })
}

/// A folder of per-channel EXR files, or a single multi-layer EXR file.
#[derive(Clone, Debug)]
pub struct FolderSource {
    /// The folder (or `.exr` file).
    pub path: PathBuf,
}

impl FolderSource {
    /// Source reading `path`.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self { path: path.into() }
    }
}

/// Channel data gathered from files before assembly.
enum Data {
    Rgb(Vec<Vec3>),
    Scalar(Vec<f32>),
}

const RGB_CHANNELS: &[&str] = &["albedo", "normal", "irradiance", "mirror", "background", "radiance", "emission"];

/// `--strict`: refuse NaN, and Inf except where +Inf means "nothing hit" / "escaped"
/// (depth and distances).
fn check_strict(path: &Path, canon: &str, data: &Data, options: &LoadOptions) -> Result<()> {
    if !options.strict {
        return Ok(());
    }
    let inf_ok = matches!(canon, "depth" | "mirror_distance" | "background_distance");
    let bad = match data {
        Data::Rgb(v) => v.iter().filter(|x| !x.is_finite()).count(),
        Data::Scalar(v) => v.iter().filter(|x| x.is_nan() || !(inf_ok || x.is_finite())).count(),
    } as u64;
    if bad > 0 {
        return Err(Error::NonFinite { path: path.to_path_buf(), count: bad });
    }
    Ok(())
}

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
const BLENDER_REQUIRED: &[&str] = &["basecolor", "Normal", "Depth", "roughness", "DiffDir", "DiffInd"];
/// The view layer `epbr_passes.py` renders the background in (transmissive objects
/// excluded): its Combined is A_bg, the radiance behind transparent surfaces.
pub const BLENDER_BACKGROUND_LAYER: &str = "epbr_background";

/// The view layer of a Blender multi-layer EXR that holds the ePBR passes: the one with
/// the most of [`BLENDER_PASSES`] (other than the background layer), if any has DiffDir or
/// basecolor.
fn blender_view_layer(raw: &RawImage) -> Option<String> {
    let mut counts: Vec<(String, usize)> = Vec::new();
    for c in &raw.channels {
        let Some((view_layer, pass)) = c.layer.rsplit_once('.') else { continue };
        if view_layer == BLENDER_BACKGROUND_LAYER || !BLENDER_PASSES.contains(&pass) {
            continue;
        }
        match counts.iter_mut().find(|(v, _)| v == view_layer) {
            Some((_, n)) => *n += 1,
            None => counts.push((view_layer.to_string(), 1)),
        }
    }
    let has = |v: &str, pass: &str| raw.channels.iter().any(|c| c.layer == format!("{v}.{pass}"));
    counts.sort_by_key(|c| std::cmp::Reverse(c.1));
    counts.into_iter().map(|(v, _)| v).find(|v| has(v, "DiffDir") || has(v, "basecolor"))
}

/// Map a Blender multi-layer EXR: albedo = basecolor (AOV), irradiance = DiffDir + DiffInd
/// (Cycles' diffuse is DiffCol × (DiffDir + DiffInd), and DiffCol = basecolor × (1 − M) ×
/// (1 − T) for the Principled BSDF, so (1 − T)(1 − M)·A·E is Cycles' diffuse), normal =
/// Normal, depth = Depth, roughness / metallic / transparency = the AOVs, emission = Emit,
/// coverage = the basecolor AOV's alpha (the AOVs and Emit divided by it), background =
/// the `epbr_background` layer's Combined, else Env where no pixel is transparent (and
/// Env/(1 − coverage) where a pixel is partly covered). Combined of the main layer is the
/// reference image and never an input.
fn map_blender(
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
                layers.join(", ")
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
    push("depth", "Depth".into(), Data::Scalar(pick_scalar(path, &pass(view_layer, "Depth"), &mut note)?))?;
    push("roughness", "roughness AOV".into(), Data::Scalar(scalar("roughness", &mut note)?))?;
    let direct = pick_rgb(path, &pass(view_layer, "DiffDir"), &mut note)?;
    let indirect = pick_rgb(path, &pass(view_layer, "DiffInd"), &mut note)?;
    let irradiance = direct.iter().zip(&indirect).map(|(d, i)| *d + *i).collect();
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

impl ChannelSource for FolderSource {
    fn describe(&self) -> String {
        self.path.display().to_string()
    }

    fn load(&self, options: &LoadOptions) -> Result<LoadedScene> {
        let meta = std::fs::metadata(&self.path).map_err(|source| Error::Io { path: self.path.clone(), source })?;
        let mut origins = Vec::new();
        let mut found: Vec<(&'static str, PathBuf, Data)> = Vec::new();
        let mut size: Option<(usize, usize, String)> = None;
        let mut check_size = |path: &Path, w: usize, h: usize| -> Result<()> {
            match &size {
                None => {
                    size = Some((w, h, path.display().to_string()));
                    Ok(())
                }
                Some((ew, eh, reference)) if (*ew, *eh) != (w, h) => Err(Error::SizeMismatch {
                    path: path.to_path_buf(),
                    width: w,
                    height: h,
                    reference: reference.clone(),
                    expected_width: *ew,
                    expected_height: *eh,
                }),
                Some(_) => Ok(()),
            }
        };
        let camera_dir;
        // The layers of a single multi-layer file, for messages.
        let mut layers_found: Option<Vec<String>> = None;
        if meta.is_file() {
            // One multi-layer EXR: layers named after channels.
            camera_dir = self.path.parent().map(Path::to_path_buf).unwrap_or_default();
            let raw = read_exr(&self.path, options.max_pixels)?;
            check_size(&self.path, raw.width, raw.height)?;
            layers_found = Some(raw.layer_names().into_iter().map(str::to_string).collect());
            let blender = blender_view_layer(&raw);
            if let Some(view_layer) = &blender {
                map_blender(&self.path, &raw, view_layer, options, &mut origins, &mut found)?;
            }
            for (canon, names) in CHANNEL_ALIASES.iter().filter(|_| blender.is_none()) {
                let layer = names.iter().find_map(|n| {
                    let chs: Vec<&RawChannel> =
                        raw.channels.iter().filter(|c| c.layer.eq_ignore_ascii_case(n)).collect();
                    (!chs.is_empty()).then_some((n, chs))
                });
                if let Some((name, chs)) = layer {
                    let mut note = None;
                    let data = if RGB_CHANNELS.contains(canon) {
                        Data::Rgb(pick_rgb(&self.path, &chs, &mut note)?)
                    } else {
                        Data::Scalar(pick_scalar(&self.path, &chs, &mut note)?)
                    };
                    check_strict(&self.path, canon, &data, options)?;
                    let mut origin = format!("{} (layer '{name}')", self.path.display());
                    if let Some(n) = note {
                        origin = format!("{origin}: {n}");
                    }
                    origins.push(ChannelOrigin { channel: canon, origin, defaulted: false });
                    found.push((canon, self.path.clone(), data));
                }
            }
        } else {
            camera_dir = self.path.clone();
            let entries =
                std::fs::read_dir(&self.path).map_err(|source| Error::Io { path: self.path.clone(), source })?;
            let mut files: Vec<PathBuf> = entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("exr")))
                .collect();
            files.sort();
            for (canon, names) in CHANNEL_ALIASES {
                let hit = names.iter().find_map(|n| {
                    files.iter().find(|p| p.file_stem().is_some_and(|s| s.to_string_lossy().eq_ignore_ascii_case(n)))
                });
                let Some(path) = hit else { continue };
                let raw = read_exr(path, options.max_pixels)?;
                check_size(path, raw.width, raw.height)?;
                let chs: Vec<&RawChannel> = raw.channels.iter().collect();
                let mut note = None;
                let data = if RGB_CHANNELS.contains(canon) {
                    Data::Rgb(pick_rgb(path, &chs, &mut note)?)
                } else {
                    Data::Scalar(pick_scalar(path, &chs, &mut note)?)
                };
                check_strict(path, canon, &data, options)?;
                let mut origin = path.display().to_string();
                if let Some(n) = note {
                    origin = format!("{origin}: {n}");
                }
                origins.push(ChannelOrigin { channel: canon, origin, defaulted: false });
                found.push((canon, path.clone(), data));
            }
        }

        let mut take_rgb = |name: &str| -> Option<Vec<Vec3>> {
            let pos = found.iter().position(|(c, _, _)| *c == name)?;
            match found.swap_remove(pos).2 {
                Data::Rgb(v) => Some(v),
                Data::Scalar(v) => Some(v.into_iter().map(Vec3::splat).collect()),
            }
        };
        let albedo = take_rgb("albedo");
        let normal = take_rgb("normal");
        let irradiance = take_rgb("irradiance");
        let mirror = take_rgb("mirror");
        let background = take_rgb("background");
        let radiance = take_rgb("radiance");
        let emission = take_rgb("emission");
        let mut take_scalar = |name: &str| -> Option<Vec<f32>> {
            let pos = found.iter().position(|(c, _, _)| *c == name)?;
            match found.swap_remove(pos).2 {
                Data::Scalar(v) => Some(v),
                Data::Rgb(v) => Some(v.into_iter().map(|x| x.x).collect()),
            }
        };
        let depth = take_scalar("depth");
        let roughness = take_scalar("roughness");
        let metallic = take_scalar("metallic");
        let transparency = take_scalar("transparency");
        let mirror_distance = take_scalar("mirror_distance");
        let background_distance = take_scalar("background_distance");
        let coverage = take_scalar("coverage");

        let layers_found = &layers_found;
        let missing = |channel: &'static str| Error::MissingChannel {
            dir: self.path.clone(),
            channel,
            candidates: match layers_found {
                // One file: layers, not file names, and what the file has.
                Some(found) => format!(
                    "layers {}; the file has {}",
                    aliases(channel).join(", "),
                    if found.is_empty() { "no layers".to_string() } else { found.join(", ") }
                ),
                None => aliases(channel).iter().map(|a| format!("{a}.exr")).collect::<Vec<_>>().join(", "),
            },
        };
        let albedo = albedo.ok_or_else(|| missing("albedo"))?;
        let normal = normal.ok_or_else(|| missing("normal"))?;
        let depth = depth.ok_or_else(|| missing("depth"))?;
        let roughness = roughness.ok_or_else(|| missing("roughness"))?;
        let irradiance = irradiance.ok_or_else(|| missing("irradiance"))?;
        let (width, height, _) = size.unwrap_or((0, 0, String::new()));
        let n = width * height;
        let mut default = |channel: &'static str, what: &str| {
            origins.push(ChannelOrigin { channel, origin: what.to_string(), defaulted: true });
        };
        let metallic = metallic.unwrap_or_else(|| {
            default("metallic", "no metallic file: M = 0");
            vec![0.0; n]
        });
        let transparency = transparency.unwrap_or_else(|| {
            default("transparency", "no transparency file: T = 0");
            vec![0.0; n]
        });
        if mirror.is_none() {
            default("mirror", "no mirror file: traced by SSRT");
        }
        let channels = Channels {
            width,
            height,
            albedo,
            normal,
            depth,
            roughness,
            metallic,
            transparency,
            irradiance,
            mirror,
            background,
            mirror_distance,
            background_distance,
            radiance,
            emission,
            coverage,
        };
        let camera_path = options.camera.clone().unwrap_or_else(|| camera_dir.join("camera.json"));
        // Conventions are never guessed: renderers differ (Blender writes world-space
        // normals and planar z, others camera space and distance).
        if !camera_path.exists() {
            const FIELDS: &str = "with fov_y_deg (vertical field of view, degrees), camera_to_world (row-major 4×4, column 3 = position, the camera looks down −Z with +Y up), normal_space (\"world\" or \"camera\") and depth (\"distance\" or \"z\"); see docs/channels.md";
            let how = if options.camera.is_some() {
                "the --camera file does not exist".to_string()
            } else if layers_found.is_some() {
                format!("missing beside the file: pass --camera FILE, or write a camera.json beside it (tools/blender/epbr_passes.py writes one from the scene camera) {FIELDS}")
            } else {
                format!("missing: write a camera.json beside the channels {FIELDS}")
            };
            return Err(Error::Camera { path: camera_path, message: how });
        }
        let mut camera = read_camera(&camera_path)?;
        if (camera.width != 0 && camera.width != width) || (camera.height != 0 && camera.height != height) {
            return Err(Error::Camera {
                path: camera_path,
                message: format!("says {}x{} but the channels are {width}x{height}", camera.width, camera.height),
            });
        }
        camera.width = width;
        camera.height = height;
        let needs_background = channels.transparency.iter().any(|t| *t > 0.0);
        if needs_background && channels.background.is_none() {
            default("background", "transparency > 0 but no background file: what shows through is radiance.exr if given, else the environment colour");
        }
        let (mut scene, mut sanitized) = Scene::new(camera, channels);
        if let Some((probe, report, origin)) = read_probe(&camera_dir, options)? {
            if report.radiance > 0 {
                sanitized.non_finite.push(("environment", report.radiance));
            }
            if report.distance > 0 {
                sanitized.non_finite.push(("environment_distance", report.distance));
            }
            origins.push(ChannelOrigin { channel: "environment", origin, defaulted: false });
            scene = scene.with_probe(probe);
        } else if let Some(probe) = crate::scene::sky_probe(&scene, None) {
            // No probe: the frame's own sky is a partial probe at infinity.
            let origin = format!(
                "no environment.exr: {}x{} probe at infinity from the {} sky pixels' {} (the rest extrapolated)",
                probe.radiance.width,
                probe.radiance.height,
                sanitized.sky_pixels,
                if scene.channels.background.is_some() { "background" } else { "radiance" }
            );
            origins.push(ChannelOrigin { channel: "environment", origin, defaulted: true });
            scene = scene.with_probe(probe);
        }
        Ok(LoadedScene { scene, origins, sanitized })
    }
}

/// Parsed `environment.json`.
#[derive(serde::Deserialize)]
struct ProbeJson {
    projection: String,
    position: [f32; 3],
    #[serde(default = "identity3")]
    to_world: [[f32; 3]; 3],
}

fn identity3() -> [[f32; 3]; 3] {
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
}

/// Read the radiance probe of a folder: `environment.exr` (equirect RGB) with
/// `environment.json` (`projection`, `position`, row-major `to_world`) and, optionally,
/// `environment_distance.exr` (same size, one channel). `None` when the folder has no
/// `environment.exr`; an error names the file when one part is missing or malformed.
pub fn read_probe(
    dir: &Path,
    options: &LoadOptions,
) -> Result<Option<(crate::probe::Probe, crate::probe::ProbeSanitized, String)>> {
    let exr_path = dir.join("environment.exr");
    if !exr_path.is_file() {
        return Ok(None);
    }
    let json_path = dir.join("environment.json");
    let text = std::fs::read_to_string(&json_path).map_err(|source| Error::Io { path: json_path.clone(), source })?;
    let bad = |message: String| Error::Camera { path: json_path.clone(), message };
    let j: ProbeJson = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    if !j.projection.eq_ignore_ascii_case("equirect") {
        return Err(bad(format!("projection '{}' is not supported (only \"equirect\")", j.projection)));
    }
    if j.position.iter().chain(j.to_world.iter().flatten()).any(|x| !x.is_finite()) {
        return Err(bad("position and to_world must be finite".into()));
    }
    let rows = j.to_world.map(Vec3::from_array);
    let to_world = glam::Mat3::from_cols(rows[0], rows[1], rows[2]).transpose();
    let raw = read_exr(&exr_path, options.max_pixels)?;
    let chs: Vec<&RawChannel> = raw.channels.iter().collect();
    let mut note = None;
    let radiance = pick_rgb(&exr_path, &chs, &mut note)?;
    let dist_path = dir.join("environment_distance.exr");
    let distance = if dist_path.is_file() {
        let raw_d = read_exr(&dist_path, options.max_pixels)?;
        if (raw_d.width, raw_d.height) != (raw.width, raw.height) {
            return Err(Error::SizeMismatch {
                path: dist_path,
                width: raw_d.width,
                height: raw_d.height,
                reference: exr_path.display().to_string(),
                expected_width: raw.width,
                expected_height: raw.height,
            });
        }
        let chs: Vec<&RawChannel> = raw_d.channels.iter().collect();
        Some(pick_scalar(&dist_path, &chs, &mut note)?)
    } else {
        None
    };
    if options.strict {
        let bad = radiance.iter().filter(|x| !x.is_finite()).count() as u64;
        if bad > 0 {
            return Err(Error::NonFinite { path: exr_path, count: bad });
        }
        let bad = distance.as_ref().map_or(0, |d| d.iter().filter(|x| x.is_nan()).count()) as u64;
        if bad > 0 {
            return Err(Error::NonFinite { path: dist_path, count: bad });
        }
    }
    let origin = match &distance {
        Some(_) => format!("{} + {} (parallax-corrected)", exr_path.display(), dist_path.display()),
        None => format!("{} (at infinity: no environment_distance.exr)", exr_path.display()),
    };
    let position = Vec3::from_array(j.position);
    let (probe, report) = crate::probe::Probe::new(raw.width, raw.height, radiance, distance, position, to_world);
    Ok(Some((probe, report, origin)))
}

/// Read a single RGB EXR image (e.g. a `beauty.exr` reference).
pub fn read_rgb_exr(path: &Path, max_pixels: u64) -> Result<(usize, usize, Vec<Vec3>)> {
    let raw = read_exr(path, max_pixels)?;
    let chs: Vec<&RawChannel> = raw.channels.iter().collect();
    let mut note = None;
    Ok((raw.width, raw.height, pick_rgb(path, &chs, &mut note)?))
}

/// Write through a temporary file in the same folder, then rename into place; on error
/// the temporary file is removed and `path` is untouched.
pub fn write_atomic(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !dir.is_dir() {
        return Err(Error::Io {
            path: dir.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "output folder does not exist"),
        });
    }
    let file_name = path.file_name().map(|f| f.to_string_lossy().to_string()).unwrap_or_else(|| "out".into());
    let tmp = dir.join(format!(".{file_name}.{}.tmp", std::process::id()));
    let result = write(&tmp)
        .and_then(|()| std::fs::rename(&tmp, path).map_err(|source| Error::Io { path: path.to_path_buf(), source }));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Write an RGB EXR (f32, or f16 with `half`), atomically.
pub fn write_rgb_exr(path: &Path, width: usize, height: usize, pixels: &[Vec3], half: bool) -> Result<()> {
    use exr::prelude::*;
    write_atomic(path, |tmp| {
        let err =
            |e: exr::error::Error| crate::error::Error::Write { path: path.to_path_buf(), message: e.to_string() };
        if half {
            let ch = SpecificChannels::rgb(|p: Vec2<usize>| {
                let v = pixels[p.y() * width + p.x()];
                (f16::from_f32(v.x), f16::from_f32(v.y), f16::from_f32(v.z))
            });
            Image::from_channels((width, height), ch).write().to_file(tmp).map_err(err)
        } else {
            let ch = SpecificChannels::rgb(|p: Vec2<usize>| {
                let v = pixels[p.y() * width + p.x()];
                (v.x, v.y, v.z)
            });
            Image::from_channels((width, height), ch).write().to_file(tmp).map_err(err)
        }
    })
}

/// Write a single-channel f32 EXR whose channel is named `channel` (e.g. "Y"), atomically.
pub fn write_scalar_exr(path: &Path, width: usize, height: usize, channel: &str, values: &[f32]) -> Result<()> {
    use exr::prelude::*;
    write_atomic(path, |tmp| {
        let ch = AnyChannel::new(channel, FlatSamples::F32(values.to_vec()));
        let layer = Layer::new(
            (width, height),
            LayerAttributes::default(),
            Encoding::FAST_LOSSLESS,
            AnyChannels::sort(std::iter::once(ch).collect()),
        );
        Image::from_layer(layer)
            .write()
            .to_file(tmp)
            .map_err(|e| crate::error::Error::Write { path: path.to_path_buf(), message: e.to_string() })
    })
}

/// The RGB of one layer of a multi-layer EXR (`layer` as in `ViewLayer.DiffCol`).
pub fn read_layer_rgb(path: &Path, layer: &str, max_pixels: u64) -> Result<(usize, usize, Vec<Vec3>)> {
    let raw = read_exr(path, max_pixels)?;
    let chs: Vec<&RawChannel> = raw.channels.iter().filter(|c| c.layer == layer).collect();
    if chs.is_empty() {
        let layers = raw.layer_names();
        return Err(Error::ChannelLayout {
            path: path.to_path_buf(),
            message: format!("no layer '{layer}' (the file has {})", layers.join(", ")),
        });
    }
    let mut note = None;
    Ok((raw.width, raw.height, pick_rgb(path, &chs, &mut note)?))
}

/// The view layer of a Blender multi-layer EXR that holds the ePBR passes (see
/// `tools/blender/epbr_passes.py`), `None` for other files.
pub fn blender_view_layer_of(path: &Path, max_pixels: u64) -> Result<Option<String>> {
    Ok(blender_view_layer(&read_exr(path, max_pixels)?))
}

/// One layer of a multi-layer EXR: RGB pixels, or one scalar channel.
pub enum LayerPixels<'a> {
    /// Written as `<layer>.R`, `<layer>.G`, `<layer>.B`.
    Rgb(&'a [Vec3]),
    /// Written as `<layer>.<channel>` (e.g. `Depth.Z`).
    Scalar(&'a str, &'a [f32]),
}

/// Write one single-part EXR whose channels are `<layer>.<channel>`, the naming Blender's
/// compositor and Nuke show as passes, atomically (f32, or f16 with `half`).
pub fn write_multilayer_exr(
    path: &Path,
    width: usize,
    height: usize,
    layers: &[(&str, LayerPixels)],
    half: bool,
) -> Result<()> {
    use exr::prelude::*;
    let samples = |v: Vec<f32>| {
        if half {
            FlatSamples::F16(v.into_iter().map(f16::from_f32).collect())
        } else {
            FlatSamples::F32(v)
        }
    };
    let mut channels = Vec::new();
    for (name, pixels) in layers {
        match pixels {
            LayerPixels::Rgb(px) => {
                for (c, k) in [("R", 0), ("G", 1), ("B", 2)] {
                    let v: Vec<f32> = px.iter().map(|p| p[k]).collect();
                    channels.push(AnyChannel::new(format!("{name}.{c}").as_str(), samples(v)));
                }
            }
            LayerPixels::Scalar(c, v) => {
                channels.push(AnyChannel::new(format!("{name}.{c}").as_str(), samples(v.to_vec())))
            }
        }
    }
    write_atomic(path, |tmp| {
        let layer = Layer::new(
            (width, height),
            LayerAttributes::default(),
            Encoding::FAST_LOSSLESS,
            AnyChannels::sort(channels.into_iter().collect()),
        );
        Image::from_layer(layer)
            .write()
            .to_file(tmp)
            .map_err(|e| crate::error::Error::Write { path: path.to_path_buf(), message: e.to_string() })
    })
}

/// Write a radiance probe into a folder as `environment.exr`, `environment.json` and,
/// with a distance map, `environment_distance.exr` (+∞ written as the 1e9 convention).
pub fn write_probe(dir: &Path, probe: &crate::probe::Probe) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.to_path_buf(), source })?;
    let (w, h) = (probe.radiance.width, probe.radiance.height);
    write_rgb_exr(&dir.join("environment.exr"), w, h, &probe.radiance.texels, false)?;
    if let Some(d) = &probe.distance {
        let d: Vec<f32> = d.iter().map(|x| if x.is_finite() { *x } else { crate::scene::DISTANCE_ESCAPE }).collect();
        write_scalar_exr(&dir.join("environment_distance.exr"), w, h, "Y", &d)?;
    }
    let m = probe.to_world;
    let json = serde_json::json!({
        "projection": "equirect",
        "position": probe.position.to_array(),
        "to_world": [
            [m.x_axis.x, m.y_axis.x, m.z_axis.x],
            [m.x_axis.y, m.y_axis.y, m.z_axis.y],
            [m.x_axis.z, m.y_axis.z, m.z_axis.z],
        ],
    });
    let path = dir.join("environment.json");
    write_atomic(&path, |tmp| {
        std::fs::write(tmp, serde_json::to_string_pretty(&json).unwrap_or_default())
            .map_err(|source| Error::Io { path: path.clone(), source })
    })
}

/// Write a whole channel folder (the canonical file names and `camera.json`) from
/// `channels` as given (no normalization is undone: normals are written in the space
/// they are in, with `normal_space` and `depth` set to match `camera`).
pub fn write_folder(dir: &Path, camera: &Camera, channels: &Channels) -> Result<()> {
    let (w, h) = (channels.width, channels.height);
    std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.to_path_buf(), source })?;
    write_rgb_exr(&dir.join("albedo.exr"), w, h, &channels.albedo, false)?;
    write_rgb_exr(&dir.join("normal.exr"), w, h, &channels.normal, false)?;
    write_rgb_exr(&dir.join("irradiance.exr"), w, h, &channels.irradiance, false)?;
    for (name, v) in [
        ("depth", &channels.depth),
        ("roughness", &channels.roughness),
        ("metallic", &channels.metallic),
        ("transparency", &channels.transparency),
    ] {
        write_scalar_exr(&dir.join(format!("{name}.exr")), w, h, "Y", v)?;
    }
    if let Some(c) = &channels.coverage {
        write_scalar_exr(&dir.join("coverage.exr"), w, h, "Y", c)?;
    }
    for (name, img) in [
        ("mirror", &channels.mirror),
        ("background", &channels.background),
        ("radiance", &channels.radiance),
        ("emission", &channels.emission),
    ] {
        if let Some(i) = img {
            write_rgb_exr(&dir.join(format!("{name}.exr")), w, h, i, false)?;
        }
    }
    for (name, d) in
        [("mirror_distance", &channels.mirror_distance), ("background_distance", &channels.background_distance)]
    {
        if let Some(d) = d {
            let v: Vec<f32> = d.iter().map(|x| if x.is_finite() { *x } else { DISTANCE_ESCAPE_WRITE }).collect();
            write_scalar_exr(&dir.join(format!("{name}.exr")), w, h, "Y", &v)?;
        }
    }
    let m = camera.camera_to_world.transpose().to_cols_array_2d();
    let json = serde_json::json!({
        "width": w,
        "height": h,
        "fov_y_deg": camera.fov_y.to_degrees(),
        "camera_to_world": m,
        "normal_space": match camera.normal_space { NormalSpace::World => "world", NormalSpace::Camera => "camera" },
        "depth": match camera.depth { DepthKind::Distance => "distance", DepthKind::Z => "z" },
        "irradiance": match camera.irradiance { IrradianceKind::Lambert => "lambert", IrradianceKind::Shaded => "shaded" },
    });
    let path = dir.join("camera.json");
    write_atomic(&path, |tmp| {
        std::fs::write(tmp, serde_json::to_string_pretty(&json).unwrap_or_default())
            .map_err(|source| Error::Io { path: path.clone(), source })
    })
}

/// Escaped distances are written as 1e9 (the channel-folder convention).
const DISTANCE_ESCAPE_WRITE: f32 = 1e9;

/// Linear → sRGB transfer function, for x in [0,1].
#[inline]
pub fn linear_to_srgb(x: f32) -> f32 {
    let x = if x.is_nan() { 0.0 } else { x.clamp(0.0, 1.0) };
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// 8-bit sRGB of `scale·x` clamped to [0,1].
pub fn to_srgb8(pixels: &[Vec3], scale: f32) -> Vec<u8> {
    pixels
        .iter()
        .flat_map(|p| {
            let q = *p * scale;
            [q.x, q.y, q.z].map(|c| (linear_to_srgb(c) * 255.0 + 0.5) as u8)
        })
        .collect()
}

/// Write an 8-bit sRGB PNG of `pixels·2^exposure`, atomically.
pub fn write_png(path: &Path, width: usize, height: usize, pixels: &[Vec3], exposure: f32) -> Result<()> {
    let bytes = to_srgb8(pixels, exposure.exp2());
    write_png_bytes(path, width, height, bytes)
}

/// Write 8-bit RGB bytes as PNG, atomically.
pub fn write_png_bytes(path: &Path, width: usize, height: usize, bytes: Vec<u8>) -> Result<()> {
    write_atomic(path, |tmp| {
        let img = image::RgbImage::from_raw(width as u32, height as u32, bytes)
            .ok_or_else(|| Error::Write { path: path.to_path_buf(), message: "buffer size mismatch".into() })?;
        img.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(|e| Error::Write { path: path.to_path_buf(), message: e.to_string() })
    })
}
