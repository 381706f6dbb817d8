//! Accuracy metrics as defined in `shared/README.md`.

use crate::io::linear_to_srgb;
use glam::Vec3;

/// Luminance 0.2126R + 0.7152G + 0.0722B.
#[inline]
pub fn luminance(c: Vec3) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

/// Tonemap scale k = 0.8 / (99th percentile of the reference's luminance).
pub fn tonemap_scale(reference: &[Vec3]) -> f32 {
    let mut l: Vec<f32> = reference.iter().map(|c| luminance(*c)).filter(|x| x.is_finite()).collect();
    if l.is_empty() {
        return 1.0;
    }
    l.sort_by(f32::total_cmp);
    let p = l[((l.len() - 1) as f64 * 0.99).round() as usize];
    if p > 0.0 {
        0.8 / p
    } else {
        1.0
    }
}

/// sRGB(clamp(k·x, 0, 1)) per channel, as floats in [0, 1].
pub fn tonemap(pixels: &[Vec3], k: f32) -> Vec<Vec3> {
    pixels.iter().map(|p| (*p * k).to_array().map(linear_to_srgb).into()).collect()
}

/// PSNR (peak 1) of tonemapped sRGB images over all pixels and channels, with the
/// tonemap scale taken from `reference`.
pub fn psnr_tonemapped(image: &[Vec3], reference: &[Vec3]) -> f64 {
    let k = tonemap_scale(reference);
    let a = tonemap(image, k);
    let b = tonemap(reference, k);
    psnr(&a, &b)
}

/// PSNR with peak 1.
pub fn psnr(a: &[Vec3], b: &[Vec3]) -> f64 {
    let mse: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| {
            let d = *x - *y;
            (d.x as f64).powi(2) + (d.y as f64).powi(2) + (d.z as f64).powi(2)
        })
        .sum::<f64>()
        / (3 * a.len().max(1)) as f64;
    if mse <= 0.0 {
        f64::INFINITY
    } else {
        -10.0 * mse.log10()
    }
}

/// FLIP statistics of an error map.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FlipStats {
    /// Mean FLIP error, [0, 1].
    pub mean: f32,
    /// 95th percentile of the per-pixel FLIP error.
    pub p95: f32,
}

/// Pixels per degree of the FLIP viewing condition (`shared/README.md`).
pub const FLIP_PIXELS_PER_DEGREE: f32 = 67.0;

/// LDR FLIP (67 ppd) of the two tonemapped sRGB images, tonemap scale from `reference`.
#[cfg(feature = "flip")]
pub fn flip_tonemapped(image: &[Vec3], reference: &[Vec3], width: usize, height: usize) -> FlipStats {
    let k = tonemap_scale(reference);
    let test = nv_flip::FlipImageRgb8::with_data(width as u32, height as u32, &crate::io::to_srgb8(image, k));
    let refi = nv_flip::FlipImageRgb8::with_data(width as u32, height as u32, &crate::io::to_srgb8(reference, k));
    let map = nv_flip::flip(refi, test, FLIP_PIXELS_PER_DEGREE).to_vec();
    let mean = map.iter().sum::<f32>() / map.len().max(1) as f32;
    let mut sorted = map;
    sorted.sort_by(f32::total_cmp);
    let p95 = sorted.get(((sorted.len() as f64 - 1.0) * 0.95).round() as usize).copied().unwrap_or(0.0);
    FlipStats { mean, p95 }
}
