//! Material edits: `--set name=value`, `--scale name=factor`, limited by `--mask`.

use crate::usage::usage_bail;
use anyhow::{bail, Context, Result};
use epbr_core::Channels;
use glam::Vec3;
use std::path::Path;

/// One edit of a material channel.
#[derive(Clone, Debug, PartialEq)]
pub enum Edit {
    /// Replace the channel's value.
    Set(String, Vec3),
    /// Multiply the channel's value.
    Scale(String, Vec3),
}

const EDITABLE: &[&str] = &["roughness", "metallic", "transparency", "albedo", "irradiance"];

/// Parse `name=v` or `name=r,g,b` (`scale`: a factor). Values must lie in the channel's
/// range — [0, 1] for roughness, metallic, transparency and albedo, [0, 1e30] for
/// irradiance — and factors must be finite and ≥ 0: a bad value is a usage error, never
/// clamped in silence.
pub fn parse_assignment(text: &str, scale: bool) -> Result<(String, Vec3)> {
    let Some((name, value)) = text.split_once('=') else { usage_bail!("'{text}': expected NAME=VALUE") };
    let name = name.trim().to_ascii_lowercase();
    if !EDITABLE.contains(&name.as_str()) {
        usage_bail!("'{name}' cannot be edited (one of {})", EDITABLE.join(", "));
    }
    let mut parts = Vec::new();
    for p in value.split(',') {
        match p.trim().parse::<f32>() {
            Ok(x) => parts.push(x),
            Err(_) => usage_bail!("'{text}': '{p}' is not a number"),
        }
    }
    let v = match parts.as_slice() {
        [x] => Vec3::splat(*x),
        [r, g, b] => Vec3::new(*r, *g, *b),
        _ => usage_bail!("'{text}': give one value or three (r,g,b)"),
    };
    if !v.is_finite() {
        usage_bail!("'{text}': value must be finite");
    }
    let max = if name == "irradiance" { epbr_core::sanitize::RADIANCE_MAX } else { 1.0 };
    if scale && v.min_element() < 0.0 {
        usage_bail!("'{text}': a factor must be ≥ 0");
    }
    if !scale && (v.min_element() < 0.0 || v.max_element() > max) {
        usage_bail!("'{text}': {name} must lie in [0, {max}]");
    }
    Ok((name, v))
}

/// Load a mask image: luminance in [0, 1], resized check against the frame.
pub fn load_mask(path: &Path, width: usize, height: usize) -> Result<Vec<f32>> {
    let img = image::open(path).with_context(|| format!("{}: cannot read mask image", path.display()))?.to_luma32f();
    if (img.width() as usize, img.height() as usize) != (width, height) {
        bail!("{}: mask is {}x{}, the scene is {width}x{height}", path.display(), img.width(), img.height());
    }
    Ok(img.into_raw().into_iter().map(|x| x.clamp(0.0, 1.0)).collect())
}

/// Apply edits in order; where `mask` is given, each pixel moves by its mask weight.
/// The model's rules still hold afterwards: factors stay in [0, 1] (the compositor forces
/// M = 0 where T > 0).
pub fn apply(channels: &mut Channels, edits: &[Edit], mask: Option<&[f32]>) {
    for edit in edits {
        let (name, value, scale) = match edit {
            Edit::Set(n, v) => (n.as_str(), *v, false),
            Edit::Scale(n, v) => (n.as_str(), *v, true),
        };
        let weight = |idx: usize| mask.map_or(1.0, |m| m[idx]);
        let scalar = |x: f32, idx: usize| {
            let target = if scale { x * value.x } else { value.x };
            (x + (target - x) * weight(idx)).clamp(0.0, 1.0)
        };
        let colour = |x: Vec3, idx: usize, clamp: bool| {
            let target = if scale { x * value } else { value };
            let y = x + (target - x) * weight(idx);
            if clamp {
                y.clamp(Vec3::ZERO, Vec3::ONE)
            } else {
                // A factor may push radiance past the sanitizer's largest value.
                y.clamp(Vec3::ZERO, Vec3::splat(epbr_core::sanitize::RADIANCE_MAX))
            }
        };
        match name {
            "roughness" => channels.roughness.iter_mut().enumerate().for_each(|(i, x)| *x = scalar(*x, i)),
            "metallic" => channels.metallic.iter_mut().enumerate().for_each(|(i, x)| *x = scalar(*x, i)),
            "transparency" => channels.transparency.iter_mut().enumerate().for_each(|(i, x)| *x = scalar(*x, i)),
            "albedo" => channels.albedo.iter_mut().enumerate().for_each(|(i, x)| *x = colour(*x, i, true)),
            "irradiance" => channels.irradiance.iter_mut().enumerate().for_each(|(i, x)| *x = colour(*x, i, false)),
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_and_apply() {
        assert_eq!(parse_assignment("roughness=0.2", false).expect("ok"), ("roughness".into(), Vec3::splat(0.2)));
        assert_eq!(parse_assignment("albedo=1,0.5,0", false).expect("ok").1, Vec3::new(1.0, 0.5, 0.0));
        assert_eq!(parse_assignment("roughness=3", true).expect("a factor").1, Vec3::splat(3.0));
        for bad in ["depth=1", "roughness", "roughness=x", "roughness=3", "albedo=-1", "irradiance=3e38"] {
            assert!(parse_assignment(bad, false).is_err(), "{bad}");
        }
        assert!(parse_assignment("roughness=-1", true).is_err());
        let mut c = Channels::uniform(2, 1, Vec3::splat(0.5), 0.4, 1.0);
        apply(&mut c, &[Edit::Scale("roughness".into(), Vec3::splat(0.5))], Some(&[1.0, 0.0]));
        assert_eq!(c.roughness, vec![0.2, 0.4]);
        apply(&mut c, &[Edit::Set("transparency".into(), Vec3::splat(3.0))], None);
        assert_eq!(c.transparency, vec![1.0, 1.0]);
    }
}
