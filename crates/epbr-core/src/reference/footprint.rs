//! CPU twin of `shaders/footprint.wgsl`: the travel distances the kernels use and the
//! `footprint` pass.

use super::*;

/// Travel distances for the kernels: the channels when given, else SSRT hit distances
/// (when `traced` is given), else the documented fallbacks of [`Settings`].
pub fn travel_distances(scene: &Scene, settings: &Settings, traced: Option<&Traced>) -> (Vec<f32>, Vec<f32>) {
    let c = &scene.channels;
    let max_depth = c.depth.iter().copied().fold(0.0f32, f32::max);
    let far = settings.fallback_distance_scale * max_depth;
    let mirror = match (&c.mirror_distance, traced) {
        (Some(d), _) => d.iter().map(|&x| if x.is_infinite() { f32::INFINITY } else { x }).collect(),
        (None, Some(t)) => t.distance.iter().map(|&x| if x.is_finite() { x } else { far }).collect(),
        (None, None) => vec![far; c.len()],
    };
    let background = match &c.background_distance {
        Some(d) => d
            .iter()
            .zip(&c.depth)
            .map(|(&x, &dv)| if x > 0.0 { x } else { settings.background_distance_fallback * dv })
            .collect(),
        None => c.depth.iter().map(|&dv| settings.background_distance_fallback * dv).collect(),
    };
    (mirror, background)
}

/// The `footprint` pass (see [`kernel::footprint`]).
pub fn footprint(
    scene: &Scene,
    settings: &Settings,
    mirror_distance: &[f32],
    background_distance: &[f32],
) -> Vec<Footprint> {
    kernel::footprint(scene, settings, mirror_distance, background_distance)
}
