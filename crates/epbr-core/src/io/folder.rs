//! The channel folder (and multilayer EXR) source: which file is which channel, and
//! the loader behind [`ChannelSource`] for both.

use super::*;
use rayon::prelude::*;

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
pub(crate) enum Data {
    Rgb(Vec<Vec3>),
    Scalar(Vec<f32>),
}

pub(crate) const RGB_CHANNELS: &[&str] =
    &["albedo", "normal", "irradiance", "mirror", "background", "radiance", "emission"];

/// `--strict`: refuse NaN, and Inf except where +Inf means "nothing hit" / "escaped"
/// (depth and distances).
pub(crate) fn check_strict(path: &Path, canon: &str, data: &Data, options: &LoadOptions) -> Result<()> {
    if !options.strict {
        return Ok(());
    }
    // +Inf means "nothing hit" / "escaped" there; −Inf means nothing.
    let inf_ok = matches!(canon, "depth" | "mirror_distance" | "background_distance");
    let bad = match data {
        Data::Rgb(v) => v.iter().filter(|x| !x.is_finite()).count(),
        Data::Scalar(v) => v.iter().filter(|x| !(x.is_finite() || (inf_ok && **x == f32::INFINITY))).count(),
    } as u64;
    if bad > 0 {
        return Err(Error::NonFinite { path: path.to_path_buf(), count: bad });
    }
    Ok(())
}

/// What the files hold, before the channels are assembled.
struct Gathered {
    found: Vec<(&'static str, PathBuf, Data)>,
    origins: Vec<ChannelOrigin>,
    /// The frame size and the file that set it.
    size: Option<(usize, usize, String)>,
    /// Where `camera.json` and the probe lie.
    camera_dir: PathBuf,
    /// The layers of a single multi-layer file, for messages.
    layers_found: Option<Vec<String>>,
}

impl Gathered {
    /// Every file (or layer) must have the frame's size, set by the first one read.
    fn check_size(&mut self, path: &Path, w: usize, h: usize) -> Result<()> {
        match &self.size {
            None => {
                self.size = Some((w, h, path.display().to_string()));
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
    }

    /// Channel `canon` from the EXR channels `chs` of `path`, described as `origin`.
    fn add(
        &mut self,
        path: &Path,
        canon: &'static str,
        chs: &[&RawChannel],
        origin: String,
        options: &LoadOptions,
    ) -> Result<()> {
        let mut note = None;
        let data = if RGB_CHANNELS.contains(&canon) {
            Data::Rgb(pick_rgb(path, chs, &mut note)?)
        } else {
            Data::Scalar(pick_scalar(path, chs, &mut note)?)
        };
        check_strict(path, canon, &data, options)?;
        let origin = match note {
            Some(n) => format!("{origin}: {n}"),
            None => origin,
        };
        self.origins.push(ChannelOrigin { channel: canon, origin, defaulted: false });
        self.found.push((canon, path.to_path_buf(), data));
        Ok(())
    }

    /// Take an RGB channel (a single-channel file is spread to grey).
    fn take_rgb(&mut self, name: &str) -> Option<Vec<Vec3>> {
        let pos = self.found.iter().position(|(c, _, _)| *c == name)?;
        match self.found.swap_remove(pos).2 {
            Data::Rgb(v) => Some(v),
            Data::Scalar(v) => Some(v.into_iter().map(Vec3::splat).collect()),
        }
    }

    /// Take a single-channel channel (an RGB file gives its red channel).
    fn take_scalar(&mut self, name: &str) -> Option<Vec<f32>> {
        let pos = self.found.iter().position(|(c, _, _)| *c == name)?;
        match self.found.swap_remove(pos).2 {
            Data::Scalar(v) => Some(v),
            Data::Rgb(v) => Some(v.into_iter().map(|x| x.x).collect()),
        }
    }
}

impl FolderSource {
    /// Read every channel the folder (or the multi-layer file) has.
    fn gather(&self, options: &LoadOptions) -> Result<Gathered> {
        let meta = std::fs::metadata(&self.path).map_err(|source| Error::Io { path: self.path.clone(), source })?;
        let mut g = Gathered {
            found: Vec::new(),
            origins: Vec::new(),
            size: None,
            camera_dir: self.path.clone(),
            layers_found: None,
        };
        if meta.is_file() {
            // One multi-layer EXR: layers named after channels.
            g.camera_dir = self.path.parent().map(Path::to_path_buf).unwrap_or_default();
            let raw = read_exr(&self.path, options.max_pixels)?;
            g.check_size(&self.path, raw.width, raw.height)?;
            let layer_names = raw.layer_names();
            g.layers_found = Some(layer_names.iter().map(|l| l.to_string()).collect());
            let blender = blender_view_layer(&self.path, &raw, options.view_layer.as_deref())?;
            if let Some(view_layer) = &blender {
                map_blender(&self.path, &raw, view_layer, options, &mut g.origins, &mut g.found)?;
            }
            for (canon, names) in CHANNEL_ALIASES.iter().filter(|_| blender.is_none()) {
                let layers: Vec<&str> =
                    layer_names.iter().copied().filter(|l| names.iter().any(|n| l.eq_ignore_ascii_case(n))).collect();
                if layers.len() > 1 {
                    return Err(Error::Ambiguous {
                        path: self.path.clone(),
                        what: format!("layers {} could each be the '{canon}' channel", layers.join(" and ")),
                    });
                }
                let layer = layers.first().map(|l| {
                    let chs: Vec<&RawChannel> = raw.channels.iter().filter(|c| c.layer == *l).collect();
                    (*l, chs)
                });
                if let Some((name, chs)) = layer {
                    let origin = format!("{} (layer '{name}')", self.path.display());
                    g.add(&self.path, canon, &chs, origin, options)?;
                }
            }
        } else {
            let entries =
                std::fs::read_dir(&self.path).map_err(|source| Error::Io { path: self.path.clone(), source })?;
            let mut files: Vec<PathBuf> = entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("exr")))
                .collect();
            files.sort();
            let mut wanted: Vec<(&'static str, PathBuf)> = Vec::new();
            for (canon, names) in CHANNEL_ALIASES {
                let hits: Vec<&PathBuf> = files
                    .iter()
                    .filter(|p| {
                        p.file_stem().is_some_and(|s| names.iter().any(|n| s.to_string_lossy().eq_ignore_ascii_case(n)))
                    })
                    .collect();
                if hits.len() > 1 {
                    let names: Vec<String> =
                        hits.iter().filter_map(|p| p.file_name()).map(|n| n.to_string_lossy().to_string()).collect();
                    return Err(Error::Ambiguous {
                        path: self.path.clone(),
                        what: format!("{} could each be the '{canon}' channel", names.join(" and ")),
                    });
                }
                if let Some(path) = hits.first() {
                    wanted.push((canon, path.to_path_buf()));
                }
            }
            // Decoded side by side; checked and added in the channels' order, so the error a
            // folder gets does not depend on which file finished first.
            let decoded: Vec<Result<_>> =
                wanted.par_iter().map(|(_, path)| read_exr(path, options.max_pixels)).collect();
            for ((canon, path), raw) in wanted.iter().zip(decoded) {
                let raw = raw?;
                g.check_size(path, raw.width, raw.height)?;
                let chs: Vec<&RawChannel> = raw.channels.iter().collect();
                g.add(path, canon, &chs, path.display().to_string(), options)?;
            }
        }
        Ok(g)
    }

    /// The channels from what was gathered: required ones or an error naming what was
    /// looked for, optional ones defaulted (and said so in `g.origins`).
    fn assemble(&self, g: &mut Gathered) -> Result<Channels> {
        let albedo = g.take_rgb("albedo");
        let normal = g.take_rgb("normal");
        let irradiance = g.take_rgb("irradiance");
        let mirror = g.take_rgb("mirror");
        let background = g.take_rgb("background");
        let radiance = g.take_rgb("radiance");
        let emission = g.take_rgb("emission");
        let depth = g.take_scalar("depth");
        let roughness = g.take_scalar("roughness");
        let metallic = g.take_scalar("metallic");
        let transparency = g.take_scalar("transparency");
        let mirror_distance = g.take_scalar("mirror_distance");
        let background_distance = g.take_scalar("background_distance");
        let coverage = g.take_scalar("coverage");
        let layers_found = &g.layers_found;
        let missing = |channel: &'static str| Error::MissingChannel {
            dir: self.path.clone(),
            channel,
            candidates: match layers_found {
                // One file: layers, not file names, and what the file has.
                Some(found) => format!(
                    "layers {}; the file has {}",
                    aliases(channel).join(", "),
                    if found.is_empty() { "no layers".to_string() } else { short_list(found) }
                ),
                None => aliases(channel).iter().map(|a| format!("{a}.exr")).collect::<Vec<_>>().join(", "),
            },
        };
        let albedo = albedo.ok_or_else(|| missing("albedo"))?;
        let normal = normal.ok_or_else(|| missing("normal"))?;
        let depth = depth.ok_or_else(|| missing("depth"))?;
        let roughness = roughness.ok_or_else(|| missing("roughness"))?;
        let irradiance = irradiance.ok_or_else(|| missing("irradiance"))?;
        let (width, height, _) = g.size.clone().unwrap_or((0, 0, String::new()));
        let n = width * height;
        let mut default = |channel: &'static str, what: &str| {
            g.origins.push(ChannelOrigin { channel, origin: what.to_string(), defaulted: true });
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
        Ok(Channels {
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
        })
    }

    /// The camera of a frame of `width × height`: `--camera`, else `camera.json` beside
    /// the channels. Conventions are never guessed: renderers differ (Blender writes
    /// world-space normals and planar z, others camera space and distance).
    fn camera(&self, g: &Gathered, options: &LoadOptions, width: usize, height: usize) -> Result<Camera> {
        let camera_path = options.camera.clone().unwrap_or_else(|| g.camera_dir.join("camera.json"));
        if !camera_path.exists() {
            const FIELDS: &str = "with fov_y_deg (vertical field of view, degrees), camera_to_world (row-major 4×4, column 3 = position, the camera looks down −Z with +Y up), normal_space (\"world\" or \"camera\") and depth (\"distance\" or \"z\"); see docs/channels.md";
            let how = if options.camera.is_some() {
                "the --camera file does not exist".to_string()
            } else if g.layers_found.is_some() {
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
        Ok(camera)
    }
}

impl ChannelSource for FolderSource {
    fn describe(&self) -> String {
        self.path.display().to_string()
    }

    fn load(&self, options: &LoadOptions) -> Result<LoadedScene> {
        let mut g = self.gather(options)?;
        let channels = self.assemble(&mut g)?;
        let camera = self.camera(&g, options, channels.width, channels.height)?;
        let mut origins = std::mem::take(&mut g.origins);
        if channels.transparency.iter().any(|t| *t > 0.0) && channels.background.is_none() {
            origins.push(ChannelOrigin {
                channel: "background",
                origin: "transparency > 0 but no background file: what shows through is radiance.exr if given, else the environment colour".to_string(),
                defaulted: true,
            });
        }
        let (mut scene, mut sanitized) = Scene::new(camera, channels);
        if let (true, Some((channel, count))) = (options.strict, sanitized.out_of_range.first()) {
            return Err(Error::OutOfRange { path: self.path.clone(), channel, count: *count });
        }
        if let Some((probe, report, origin)) = read_probe(&g.camera_dir, options)? {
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
