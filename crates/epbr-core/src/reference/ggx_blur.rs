//! CPU twin of `shaders/ggx_blur.wgsl`: `blur_vertical`, `blur_horizontal` (the separable
//! pair) and `blur_exact_2d`, sharing one weighted gather with coverage accounting.

use super::*;

/// What the robust fill's square-root mean gathers from a pass's taps
/// ([`CoverageFill::LobeIrradianceRobust`]): √luminance of the radiance the first pass (or
/// the exact kernel) reads, the first pass's own square-root mean in the second.
#[derive(Clone, Copy)]
pub enum RootSource<'a> {
    /// √Y of each tap's radiance.
    Radiance,
    /// The first pass's square-root mean at each tap.
    Given(&'a [f32]),
}

/// Weighted gather of one output pixel with coverage accounting (shared by the
/// separable and the exact kernels).
struct Gather<'a> {
    src: &'a [Vec4],
    geometry: Option<&'a Geometry>,
    fill: Option<&'a HoleFillImage>,
    settings: &'a Settings,
    centre: usize,
    /// What a filled tap contributes: mix(F, E_c, w_c) = F + (E_c − F)·w_c.
    fill_irradiance: Vec3,
    fill_irradiance_weight: f32,
    sum: Vec3,
    wsum: f32,
    wall: f32,
    /// Σ w·√Y with the weights of `sum` (with a root source).
    root: Option<(RootSource<'a>, f32)>,
}

impl<'a> Gather<'a> {
    fn new(
        scene: &Scene,
        src: &'a [Vec4],
        geometry: Option<&'a Geometry>,
        fill: Option<&'a HoleFillImage>,
        settings: &'a Settings,
        centre: usize,
        root: Option<RootSource<'a>>,
    ) -> Self {
        let c = &scene.channels;
        let (fill_irradiance, fill_irradiance_weight) = match fill {
            Some(_) => (c.irradiance[centre], uncovered_irradiance_weight(settings, c.roughness[centre])),
            None => (Vec3::ZERO, 0.0),
        };
        Self {
            src,
            geometry,
            fill,
            settings,
            centre,
            fill_irradiance,
            fill_irradiance_weight,
            sum: Vec3::ZERO,
            wsum: 0.0,
            wall: 0.0,
            root: root.map(|r| (r, 0.0)),
        }
    }

    /// Add `w`·√Y of a value to the root sum: `value`'s own, or the given source's at
    /// `tap` (a hole-filled tap adds its fill value's).
    #[inline]
    fn add_root(&mut self, value: Vec3, tap: Option<usize>, w: f32) {
        if let Some((source, sum)) = self.root.as_mut() {
            let r = match (source, tap) {
                (RootSource::Given(g), Some(t)) => g[t],
                _ => root_of(value),
            };
            *sum += r * w;
        }
    }

    /// A tap at pixel `tap` (None = off the image) with profile weight `weight`.
    #[inline]
    fn add(&mut self, tap: Option<usize>, weight: f32) {
        let Some(t) = tap else {
            if self.settings.coverage_edges {
                self.wall += weight;
            }
            return;
        };
        self.wall += weight;
        let mut w = weight * self.src[t].w;
        if let Some(g) = self.geometry {
            if t != self.centre {
                let b = g.bilateral(self.centre, t, self.settings);
                w *= b;
                // The rejected part of the tap takes the hidden surface's extrapolated
                // value where that lies on the centre's tangent plane.
                if let Some(f) = self.fill.filter(|f| f.color[t].w > 0.0 && g.occludes(self.centre, t, self.settings)) {
                    let wf = weight * (1.0 - b) * g.plane_weight(self.centre, f.position[t], self.settings);
                    let v = f.color[t].truncate();
                    let filled = v + (self.fill_irradiance - v) * self.fill_irradiance_weight;
                    self.sum += filled * wf;
                    self.wsum += wf;
                    self.add_root(filled, None, wf);
                }
            }
        }
        self.sum += self.src[t].truncate() * w;
        self.wsum += w;
        self.add_root(self.src[t].truncate(), Some(t), w);
    }

    /// rgb = Σ w·b·a·rgb / Σ w·b·a, alpha = coverage Σ w·b·a / Σ w; None when nothing
    /// was gathered.
    fn finish(&self) -> Option<Vec4> {
        (self.wsum > 0.0).then(|| (self.sum / self.wsum).extend(self.wsum / self.wall))
    }

    /// The square-root mean Σ w·√Y / Σ w, when gathered.
    fn root_mean(&self) -> Option<f32> {
        self.root.filter(|_| self.wsum > 0.0).map(|(_, sum)| sum / self.wsum)
    }
}

/// A blur pass's output: the layer (rgb, coverage) and, for the robust fill, each pixel's
/// square-root mean of its covered taps' luminance.
#[derive(Clone, Debug, PartialEq)]
pub struct Blurred {
    /// rgb normalized over the covered taps, alpha the coverage.
    pub layer: Vec<Vec4>,
    /// Σ w·√Y / Σ w (the robust fill's estimate, [`CoverageFill::LobeIrradianceRobust`]).
    pub root_mean: Option<Vec<f32>>,
}

/// The root source a blur pass starts from where `settings` ask for the robust fill on the
/// mirror layer (`geometry` present): `given` in the second pass, else the radiance's.
fn root_source<'a>(
    geometry: Option<&Geometry>,
    settings: &Settings,
    given: Option<&'a [f32]>,
) -> Option<RootSource<'a>> {
    (geometry.is_some() && settings.coverage_fill == CoverageFill::LobeIrradianceRobust)
        .then(|| given.map_or(RootSource::Radiance, RootSource::Given))
}

/// √Y of a radiance, as the robust fill gathers it.
#[inline]
fn root_of(v: Vec3) -> f32 {
    crate::metrics::luminance(v).max(0.0).sqrt()
}

/// The square-root mean each pixel keeps where its pass gathers nothing (its own: the
/// given one, or its radiance's √Y); zeros, never read, without a root source.
fn own_roots(src: &[Vec4], root: Option<RootSource>) -> Vec<f32> {
    match root {
        Some(RootSource::Given(g)) => g.to_vec(),
        Some(RootSource::Radiance) => src.iter().map(|v| root_of(v.truncate())).collect(),
        None => vec![0.0; src.len()],
    }
}

/// One separable 1D pass along `axis` (0 = x, 1 = y) with per-pixel kernels.
///
/// Alpha carries coverage: the fraction of the kernel's weight that found data on the
/// pixel's own surface. out.rgb = Σ w·b·a·rgb / Σ w·b·a, out.a = Σ w·b·a / Σ w, where w is
/// the profile, b the bilateral weight and the sums in the denominator of a run over all
/// taps the kernel asks for (off-image taps count as missing when `edges_missing`). With
/// the robust fill on the mirror layer it also keeps Σ w·b·a·r / Σ w·b·a, r the taps' √Y
/// (`root`: the first pass's square-root means in the second).
#[allow(clippy::too_many_arguments)]
fn blur_axis(
    scene: &Scene,
    geometry: Option<&Geometry>,
    fill: Option<&HoleFillImage>,
    src: &[Vec4],
    root: Option<&[f32]>,
    kernels: &[Ellipse],
    settings: &Settings,
    axis: usize,
) -> Blurred {
    let (w, h) = (scene.channels.width, scene.channels.height);
    let source = root_source(geometry, settings, root);
    let mut out = src.to_vec();
    let mut roots = own_roots(src, source);
    out.par_chunks_mut(w.max(1)).zip(roots.par_chunks_mut(w.max(1))).enumerate().for_each(|(j, (row, root_row))| {
        for (i, (px, r)) in row.iter_mut().zip(root_row.iter_mut()).enumerate() {
            let idx = j * w + i;
            let k = kernels[idx];
            let c = if axis == 0 { k.scale_x() } else { k.scale_y() };
            let radius = radius_px(c, settings);
            if radius < 0.5 || c <= 0.0 {
                continue;
            }
            let stride = (radius / settings.taps as f32).max(1.0);
            let n = (radius / stride).floor() as i32;
            let profile = c * kernel::separable_profile_scale(settings);
            let mut gather = Gather::new(scene, src, geometry, fill, settings, idx, source);
            for t in -n..=n {
                // floor(x + ½), not round(): the shader's round() is half-to-even.
                let off = (t as f32 * stride + 0.5).floor() as isize;
                let (ti, tj) = if axis == 0 { (i as isize + off, j as isize) } else { (i as isize, j as isize + off) };
                let inside = ti >= 0 && tj >= 0 && ti < w as isize && tj < h as isize;
                gather.add(
                    inside.then(|| tj as usize * w + ti as usize),
                    weight_1d(settings.kernel_shape, t as f32 * stride / profile),
                );
            }
            if let Some(v) = gather.finish() {
                *px = v;
            }
            if let Some(m) = gather.root_mean() {
                *r = m;
            }
        }
    });
    Blurred { layer: out, root_mean: source.map(|_| roots) }
}

/// The `blur_vertical` pass: 1D blur along y with each pixel's kernel scale √C_yy.
pub fn blur_vertical(
    scene: &Scene,
    geometry: Option<&Geometry>,
    fill: Option<&HoleFillImage>,
    src: &[Vec4],
    kernels: &[Ellipse],
    settings: &Settings,
) -> Blurred {
    blur_axis(scene, geometry, fill, src, None, kernels, settings, 1)
}

/// The `blur_horizontal` pass: 1D blur along x with each pixel's kernel scale √C_xx, over
/// the vertical pass's output (`src`, with its square-root means for the robust fill).
/// `geometry` enables the bilateral weights (mirror layer); `None` gathers freely.
pub fn blur_horizontal(
    scene: &Scene,
    geometry: Option<&Geometry>,
    fill: Option<&HoleFillImage>,
    src: &Blurred,
    kernels: &[Ellipse],
    settings: &Settings,
) -> Blurred {
    blur_axis(scene, geometry, fill, &src.layer, src.root_mean.as_deref(), kernels, settings, 0)
}

/// The exact, oriented, non-separable 2D convolution: every pixel within the radius,
/// weight = profile(Δᵀ C⁻¹ Δ) × bilateral. The accuracy reference of the separable pair.
pub fn blur_exact_2d(
    scene: &Scene,
    geometry: Option<&Geometry>,
    fill: Option<&HoleFillImage>,
    src: &[Vec4],
    kernels: &[Ellipse],
    settings: &Settings,
) -> Blurred {
    let (w, h) = (scene.channels.width, scene.channels.height);
    let source = root_source(geometry, settings, None);
    let mut out = src.to_vec();
    let mut roots = own_roots(src, source);
    out.par_chunks_mut(w.max(1)).zip(roots.par_chunks_mut(w.max(1))).enumerate().for_each(|(j, (row, root_row))| {
        for (i, (px, r)) in row.iter_mut().zip(root_row.iter_mut()).enumerate() {
            let idx = j * w + i;
            let k = kernels[idx];
            let rx = radius_px(k.scale_x(), settings);
            let ry = radius_px(k.scale_y(), settings);
            if rx < 0.5 && ry < 0.5 {
                continue;
            }
            let (rx, ry) = (rx.floor() as isize, ry.floor() as isize);
            let mut gather = Gather::new(scene, src, geometry, fill, settings, idx, source);
            for dy in -ry..=ry {
                let tj = j as isize + dy;
                for dx in -rx..=rx {
                    let ti = i as isize + dx;
                    let inside = ti >= 0 && tj >= 0 && ti < w as isize && tj < h as isize;
                    let q = k.mahalanobis2(Vec2::new(dx as f32, dy as f32));
                    gather.add(inside.then(|| tj as usize * w + ti as usize), weight_2d(settings.kernel_shape, q));
                }
            }
            if let Some(v) = gather.finish() {
                *px = v;
            }
            if let Some(m) = gather.root_mean() {
                *r = m;
            }
        }
    });
    Blurred { layer: out, root_mean: source.map(|_| roots) }
}
