//! Reading EXR files: every channel of a single-part or multi-part file, the RGB and
//! single-channel picks, and one layer of a multilayer file.

use super::*;

/// One decoded EXR channel.
pub(crate) struct RawChannel {
    pub(crate) layer: String,
    pub(crate) name: String,
    pub(crate) values: Vec<f32>,
}

/// A decoded EXR: size plus its channels.
pub(crate) struct RawImage {
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) channels: Vec<RawChannel>,
}

impl RawImage {
    /// The layers' names, in file order (a layer's channels are adjacent).
    pub(crate) fn layer_names(&self) -> Vec<&str> {
        let mut names: Vec<&str> = self.channels.iter().map(|c| c.layer.as_str()).collect();
        names.dedup();
        names
    }
}

pub(crate) fn exr_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Exr { path: path.to_path_buf(), message: e.to_string() }
}

/// Read every channel of every layer, refusing oversized headers before allocating.
pub(crate) fn read_exr(path: &Path, max_pixels: u64) -> Result<RawImage> {
    let meta = exr::meta::MetaData::read_from_file(path, false).map_err(|e| exr_error(path, e))?;
    let mut size = None;
    let (mut channels, mut samples) = (0usize, 0u64);
    for header in &meta.headers {
        let n = header.channels.list.len();
        channels += n;
        samples =
            samples.saturating_add(n as u64 * header.layer_size.width() as u64 * header.layer_size.height() as u64);
    }
    let max_samples = max_pixels.saturating_mul(16);
    if samples > max_samples {
        let (w, h) = meta.headers.first().map_or((0, 0), |h| (h.layer_size.width(), h.layer_size.height()));
        return Err(Error::TooMuchData {
            path: path.to_path_buf(),
            channels,
            width: w,
            height: h,
            samples,
            max: max_samples,
        });
    }
    for header in &meta.headers {
        let (w, h) = (header.layer_size.width(), header.layer_size.height());
        let pixels = w as u64 * h as u64;
        if pixels > max_pixels {
            return Err(Error::TooLarge { path: path.to_path_buf(), width: w, height: h, pixels, max: max_pixels });
        }
        // Channels are full frames: a data window that is not the display window (a crop
        // or an offset) would be composited misaligned.
        let display = header.shared_attributes.display_window;
        let (position, layer) = (header.own_attributes.layer_position, header.layer_size);
        if position != display.position || layer != display.size {
            return Err(Error::ChannelLayout {
                path: path.to_path_buf(),
                message: format!(
                    "data window {}x{} at ({}, {}) is not the display window {}x{} at ({}, {}): epbr reads full-frame channels only",
                    layer.width(),
                    layer.height(),
                    position.x(),
                    position.y(),
                    display.size.width(),
                    display.size.height(),
                    display.position.x(),
                    display.position.y()
                ),
            });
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

/// Names for a message: the first 16, then how many more (a file of thousands of
/// channels gets a line, not kilobytes).
pub(crate) fn short_list<S: AsRef<str>>(names: &[S]) -> String {
    let shown: Vec<&str> = names.iter().take(16).map(AsRef::as_ref).collect();
    match names.len() {
        n if n > 16 => format!("{} and {} more", shown.join(", "), n - 16),
        _ => shown.join(", "),
    }
}

/// The channels' names for a message.
pub(crate) fn channel_names(chs: &[&RawChannel]) -> String {
    short_list(&chs.iter().map(|c| c.name.as_str()).collect::<Vec<_>>())
}

/// Pick an RGB triple from the channels of one layer: R,G,B or X,Y,Z (any order in the
/// file); a single channel is broadcast to grey.
pub(crate) fn pick_rgb(path: &Path, chs: &[&RawChannel], note: &mut Option<String>) -> Result<Vec<Vec3>> {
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
pub(crate) fn pick_scalar(path: &Path, chs: &[&RawChannel], note: &mut Option<String>) -> Result<Vec<f32>> {
    if chs.is_empty() {
        return Err(Error::ChannelLayout { path: path.to_path_buf(), message: "no channels".into() });
    }
    if chs.len() == 1 {
        return Ok(chs[0].values.clone());
    }
    let Some(pick) = ["Y", "R", "Z", "A"].iter().find_map(|n| chs.iter().find(|c| c.name.eq_ignore_ascii_case(n)))
    else {
        // Which of several unnamed channels is meant is not guessed.
        return Err(Error::ChannelLayout {
            path: path.to_path_buf(),
            message: format!(
                "{} channels ({}) where one is expected, and none is Y, R, Z or A",
                chs.len(),
                channel_names(chs)
            ),
        });
    };
    *note = Some(format!("channel '{}' of {} used", pick.name, chs.len()));
    Ok(pick.values.clone())
}

/// Read a single RGB EXR image (e.g. a `beauty.exr` reference).
pub fn read_rgb_exr(path: &Path, max_pixels: u64) -> Result<(usize, usize, Vec<Vec3>)> {
    let raw = read_exr(path, max_pixels)?;
    let chs: Vec<&RawChannel> = raw.channels.iter().collect();
    let mut note = None;
    Ok((raw.width, raw.height, pick_rgb(path, &chs, &mut note)?))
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
