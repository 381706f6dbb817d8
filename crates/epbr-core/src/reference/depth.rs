//! CPU twin of `shaders/depth.wgsl`: an engine's hardware depth buffer to distances.

use glam::{Mat4, Vec4};

/// The `linearize_depth` pass: the hardware depth `z` (z/w of a wgpu projection, row 0 at
/// the top) of each pixel of a `width × height` frame to the Euclidean distance from the
/// camera centre, through `clip_to_view` (the inverse of the projection). A pixel whose
/// depth is `clear` (the value the buffer was cleared to: 1 for a standard projection, 0
/// for reversed Z) or whose point lies at infinity is "nothing hit" (distance 0).
pub fn linearize_depth(z: &[f32], width: usize, height: usize, clip_to_view: Mat4, clear: f32) -> Vec<f32> {
    (0..width * height)
        .map(|idx| {
            let (i, j) = (idx % width, idx / width);
            let x = 2.0 * (i as f32 + 0.5) / width as f32 - 1.0;
            let y = 1.0 - 2.0 * (j as f32 + 0.5) / height as f32;
            distance_from_depth(clip_to_view, x, y, z[idx], clear)
        })
        .collect()
}

/// The distance of the point at NDC (x, y) and hardware depth `z`; 0 where nothing was hit.
/// Mirrors `distance_from_depth` in depth.wgsl.
pub fn distance_from_depth(clip_to_view: Mat4, x: f32, y: f32, z: f32, clear: f32) -> f32 {
    if !z.is_finite() || z == clear {
        return 0.0;
    }
    let p = clip_to_view * Vec4::new(x, y, z, 1.0);
    if p.w.abs() < 1e-20 {
        return 0.0;
    }
    let d = (p.truncate() / p.w).length();
    if d.is_finite() && d < crate::sanitize::DISTANCE_ESCAPE {
        d
    } else {
        0.0
    }
}
