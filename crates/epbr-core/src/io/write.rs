//! Writers: EXR (RGB, single-channel, multilayer), PNG, channel folders, all atomic.

use super::*;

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

/// RLE in 64×64 tiles (exr's fast lossless encoding), with the tiles stored in increasing
/// order: the same pixels give the same bytes however the compression threads finish (a
/// sharded dataset run is byte-identical to a sequential one).
const ENCODING: exr::prelude::Encoding =
    exr::prelude::Encoding { line_order: exr::prelude::LineOrder::Increasing, ..exr::prelude::Encoding::FAST_LOSSLESS };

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
            Image::from_encoded_channels((width, height), ENCODING, ch).write().to_file(tmp).map_err(err)
        } else {
            let ch = SpecificChannels::rgb(|p: Vec2<usize>| {
                let v = pixels[p.y() * width + p.x()];
                (v.x, v.y, v.z)
            });
            Image::from_encoded_channels((width, height), ENCODING, ch).write().to_file(tmp).map_err(err)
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
            ENCODING,
            AnyChannels::sort(std::iter::once(ch).collect()),
        );
        Image::from_layer(layer)
            .write()
            .to_file(tmp)
            .map_err(|e| crate::error::Error::Write { path: path.to_path_buf(), message: e.to_string() })
    })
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
            ENCODING,
            AnyChannels::sort(channels.into_iter().collect()),
        );
        Image::from_layer(layer)
            .write()
            .to_file(tmp)
            .map_err(|e| crate::error::Error::Write { path: path.to_path_buf(), message: e.to_string() })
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
pub(crate) const DISTANCE_ESCAPE_WRITE: f32 = 1e9;

/// Linear → sRGB transfer function, for x in [0, 1].
#[inline]
pub fn linear_to_srgb(x: f32) -> f32 {
    let x = if x.is_nan() { 0.0 } else { x.clamp(0.0, 1.0) };
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// 8-bit sRGB of `scale·x` clamped to [0, 1].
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
