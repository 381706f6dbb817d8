//! CPU twin of `shaders/hole_fill.wgsl`: the pull-push hole fill (`fill_pull_base` and
//! `fill_pull` build the farther-surface pyramid, `fill_push` reads it).

use super::*;
use crate::pyramid::fill_levels;

/// One level of the farther-surface pyramid of [`fill_pull`].
#[derive(Clone, Debug)]
pub struct FillLevel {
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// rgb = mean mirror radiance of the cell's farthest surface, a = the fraction of the
    /// cell it covers (0 = no surface).
    pub color: Vec<Vec4>,
    /// Mean camera-space position of that surface.
    pub position: Vec<Vec3>,
    /// Its mean unit normal.
    pub normal: Vec<Vec3>,
}

/// The farther-surface pyramid: level ℓ (ℓ = 1…L, `levels[ℓ−1]`) has cells of 2^ℓ pixels
/// over the image padded to powers of two (padding = no surface), as the GPU's mip chain.
#[derive(Clone, Debug)]
pub struct FillPyramid {
    /// Levels 1…L.
    pub levels: Vec<FillLevel>,
}

/// Output of [`fill_push`]: per pixel, the estimate of a surface hidden behind it.
#[derive(Clone, Debug)]
pub struct HoleFillImage {
    /// rgb = extrapolated mirror radiance of the hidden surface, a = 1 where one was
    /// found, 0 else.
    pub color: Vec<Vec4>,
    /// Its camera-space position at this pixel.
    pub position: Vec<Vec3>,
}

/// Merge up to four children (colour with coverage, position, normal) into one cell:
/// keep the farthest child's surface f and the children on its tangent plane, weighted
/// by coverage × exp(−(|n_f·(x_k − x_f)| / (tol·d_f))²)·max(0, n_f·n_k)^p (the blur's
/// bilateral weight), coverage = Σ weights / 4. Mirrors `merge` in hole_fill.wgsl.
fn merge(children: &[(Vec4, Vec3, Vec3)], settings: &Settings) -> (Vec4, Vec3, Vec3) {
    let mut far: Option<usize> = None;
    for (k, c) in children.iter().enumerate() {
        if c.0.w > 0.0 && far.is_none_or(|f| c.1.length() > children[f].1.length()) {
            far = Some(k);
        }
    }
    let Some(f) = far else { return (Vec4::ZERO, Vec3::ZERO, Vec3::ZERO) };
    let (xf, nf) = (children[f].1, children[f].2);
    let tol = settings.depth_tolerance * xf.length();
    let (mut rgb, mut pos, mut nrm, mut wsum) = (Vec3::ZERO, Vec3::ZERO, Vec3::ZERO, 0.0);
    for c in children.iter().filter(|c| c.0.w > 0.0) {
        let plane = nf.dot(c.1 - xf).abs() / tol;
        let w = c.0.w * (-plane * plane).exp() * nf.dot(c.2).max(0.0).powf(settings.normal_power);
        rgb += c.0.truncate() * w;
        pos += c.1 * w;
        nrm += c.2 * w;
        wsum += w;
    }
    // wsum ≥ the far child's own coverage > 0.
    (((rgb / wsum).extend(wsum / 4.0)), pos / wsum, nrm.normalize_or(nf))
}

/// The `fill_pull` pass (one GPU dispatch per level): build the farther-surface pyramid of
/// the mirror layer. Level 1 merges 2×2 pixels (sky pixels have no surface), each further
/// level 2×2 cells of the one below, by `merge`: a cell keeps the farthest surface among
/// its children, so a nearer occluder gives way to the surface it hides.
pub fn fill_pull(scene: &Scene, geometry: &Geometry, mirror: &[Vec3], settings: &Settings) -> FillPyramid {
    let c = &scene.channels;
    let (w, h) = (c.width, c.height);
    let levels = fill_levels(w, h, settings.max_radius_px);
    let (pw, ph) = (w.max(1).next_power_of_two(), h.max(1).next_power_of_two());
    let mut out: Vec<FillLevel> = Vec::with_capacity(levels);
    for l in 1..=levels {
        let (lw, lh) = ((pw >> l).max(1), (ph >> l).max(1));
        let cells: Vec<(Vec4, Vec3, Vec3)> = (0..lw * lh)
            .into_par_iter()
            .map(|cell| {
                let (ci, cj) = (cell % lw, cell / lw);
                let mut children = Vec::with_capacity(4);
                for (a, b) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let (i, j) = (2 * ci + a, 2 * cj + b);
                    if l == 1 {
                        if i < w && j < h {
                            let idx = j * w + i;
                            let cover = if geometry.depth[idx] > 0.0 { 1.0 } else { 0.0 };
                            children.push((mirror[idx].extend(cover), geometry.position[idx], geometry.normal[idx]));
                        }
                    } else {
                        let below = &out[l - 2];
                        if i < below.width && j < below.height {
                            let k = j * below.width + i;
                            children.push((below.color[k], below.position[k], below.normal[k]));
                        }
                    }
                }
                merge(&children, settings)
            })
            .collect();
        out.push(FillLevel {
            width: lw,
            height: lh,
            color: cells.iter().map(|c| c.0).collect(),
            position: cells.iter().map(|c| c.1).collect(),
            normal: cells.iter().map(|c| c.2).collect(),
        });
    }
    FillPyramid { levels: out }
}

/// The `fill_push` pass: for every surface pixel, walk the pyramid from the finest level
/// up and take the first level whose bilinear neighbourhood holds a surface this pixel
/// hides: a cell whose tangent plane (mean position x_c, normal n_c) meets the pixel's
/// view ray r at t = n_c·x_c / n_c·r > d·(1 + `ssrt.thickness`). The fill is the
/// coverage- and bilinear-weighted mean of those cells' colour and of the points r·t on
/// their planes. Sky pixels and pixels that hide nothing get coverage 0.
pub fn fill_push(scene: &Scene, pyramid: &FillPyramid, settings: &Settings) -> HoleFillImage {
    let c = &scene.channels;
    let w = c.width;
    let px: Vec<(Vec4, Vec3)> = (0..c.len())
        .into_par_iter()
        .map(|idx| {
            let d = c.depth[idx];
            if d <= 0.0 {
                return (Vec4::ZERO, Vec3::ZERO);
            }
            let (i, j) = ((idx % w) as f32, (idx / w) as f32);
            let ray = scene.camera.ray_dir(i, j);
            let behind = d * (1.0 + settings.ssrt.thickness);
            for (k, level) in pyramid.levels.iter().enumerate() {
                let scale = (1u32 << (k + 1)) as f32;
                let (u, v) = ((i + 0.5) / scale - 0.5, (j + 0.5) / scale - 0.5);
                let (x0, y0) = (u.floor(), v.floor());
                let (fx, fy) = (u - x0, v - y0);
                let (mut rgb, mut t_sum, mut wsum) = (Vec3::ZERO, 0.0, 0.0);
                for (dx, dy, bw) in
                    [(0, 0, (1.0 - fx) * (1.0 - fy)), (1, 0, fx * (1.0 - fy)), (0, 1, (1.0 - fx) * fy), (1, 1, fx * fy)]
                {
                    let cx = (x0 as i64 + dx).clamp(0, level.width as i64 - 1) as usize;
                    let cy = (y0 as i64 + dy).clamp(0, level.height as i64 - 1) as usize;
                    let cell = cy * level.width + cx;
                    let col = level.color[cell];
                    let n = level.normal[cell];
                    let facing = n.dot(ray);
                    if col.w <= 0.0 || facing > -crate::bsdf::COS_MIN {
                        continue;
                    }
                    let t = n.dot(level.position[cell]) / facing;
                    if t > behind && t.is_finite() {
                        let a = bw * col.w;
                        rgb += col.truncate() * a;
                        t_sum += t * a;
                        wsum += a;
                    }
                }
                if wsum > 0.0 {
                    return ((rgb / wsum).extend(1.0), ray * (t_sum / wsum));
                }
            }
            (Vec4::ZERO, Vec3::ZERO)
        })
        .collect();
    HoleFillImage { color: px.iter().map(|p| p.0).collect(), position: px.iter().map(|p| p.1).collect() }
}
