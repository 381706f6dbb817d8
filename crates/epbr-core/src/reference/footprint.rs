//! CPU twin of `shaders/footprint.wgsl`: the travel distances the kernels use and the
//! `footprint` pass.

use super::*;

/// Travel distances for the kernels: the channels when given, else SSRT hit distances
/// (`traced`'s, or per 2×2 cell `cells`'), else the documented fallbacks of [`Settings`].
pub fn travel_distances(
    scene: &Scene,
    settings: &Settings,
    traced: Option<&Traced>,
    cells: Option<&DistanceCells>,
) -> (Vec<f32>, Vec<f32>) {
    let c = &scene.channels;
    let max_depth = c.depth.iter().copied().fold(0.0f32, f32::max);
    let far = settings.fallback_distance_scale * max_depth;
    let finite_or_far = |x: f32| if x.is_finite() { x } else { far };
    let mirror = match (&c.mirror_distance, traced, cells) {
        (Some(d), _, _) => d.iter().map(|&x| if x.is_infinite() { f32::INFINITY } else { x }).collect(),
        (None, Some(t), _) => t.distance.iter().map(|&x| finite_or_far(x)).collect(),
        (None, None, Some(cells)) => (0..c.len())
            .map(|idx| match c.is_surface(idx) {
                true => finite_or_far(cell_distance(scene, cells, idx, settings.ssrt.thickness)),
                false => far,
            })
            .collect(),
        (None, None, None) => vec![far; c.len()],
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

/// The travel distance surface pixel `idx` takes from `cells`: bilinear between the rays
/// of the cells around it, as if each were cast from its cell's first pixel, over the cells
/// whose ray was cast from the pixel's own surface (the casting depth within the SSRT
/// thickness of the pixel's tangent plane there), +∞ where escaped rays weigh more than the
/// rest; without such a cell, that of the cell, its own or the nearest one across each of
/// its sides and corner, cast from the depth nearest its own. Mirrors `cell_distance` in
/// footprint.wgsl.
pub fn cell_distance(scene: &Scene, cells: &DistanceCells, idx: usize, thickness: f32) -> f32 {
    let c = &scene.channels;
    let (i, j) = (idx % c.width, idx / c.width);
    let (depth, n) = (c.depth[idx], c.normal[idx]);
    let p = scene.camera.ray_dir(i as f32, j as f32) * depth;
    let (ci, cj) = (i / 2, j / 2);
    let (fx, fy) = ((i % 2) as f32 * 0.5, (j % 2) as f32 * 0.5);
    let (mut sum, mut finite, mut escaped) = (0.0f32, 0.0f32, 0.0f32);
    for k in 0..4 {
        let (dx, dy) = (k & 1, k >> 1);
        let (x, y) = (ci + dx, cj + dy);
        let weight = if dx == 1 { fx } else { 1.0 - fx } * if dy == 1 { fy } else { 1.0 - fy };
        if weight == 0.0 || x >= cells.width || y >= cells.height {
            continue;
        }
        let cell = y * cells.width + x;
        let ray = scene.camera.ray_dir((2 * x) as f32, (2 * y) as f32);
        let along = n.dot(ray);
        let on_plane = n.dot(p) / along;
        if cells.depth[cell] <= 0.0
            || along.abs() <= 1e-6
            || (cells.depth[cell] - on_plane).abs() > thickness * on_plane
        {
            continue;
        }
        if cells.distance[cell].is_finite() {
            sum += weight * cells.distance[cell];
            finite += weight;
        } else {
            escaped += weight;
        }
    }
    if finite > 0.0 && finite >= escaped {
        return sum / finite;
    }
    if escaped > 0.0 {
        return f32::INFINITY;
    }
    let (ci, cj) = (ci as i64, cj as i64);
    let nx = if i % 2 == 1 { ci + 1 } else { ci - 1 };
    let ny = if j % 2 == 1 { cj + 1 } else { cj - 1 };
    let mut best = (f32::INFINITY, f32::INFINITY);
    for (x, y) in [(ci, cj), (nx, cj), (ci, ny), (nx, ny)] {
        if x < 0 || y < 0 || x >= cells.width as i64 || y >= cells.height as i64 {
            continue;
        }
        let k = y as usize * cells.width + x as usize;
        let gap = (cells.depth[k] - depth).abs();
        if cells.depth[k] > 0.0 && gap < best.0 {
            best = (gap, cells.distance[k]);
        }
    }
    best.1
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
