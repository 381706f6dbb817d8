//! Shadow maps for punctual lights: a depth image of the scene from the light (one
//! orthographic map fitted to the scene's bounds for a directional light, one perspective
//! map over the outer cone for a spot, six cube faces for a point light), looked up with a
//! slope- and normal-offset bias and an optional 3×3 percentage-closer filter.

use crate::io::gltf::{AlphaMode, GltfScene, Light, LightKind, Material};
use crate::raster::{alpha, clip_near, covered_pixels, interpolate2};
use glam::{Mat4, Vec2, Vec3};

/// How a shadow map is looked up.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum ShadowFilter {
    /// No shadows: every light reaches every surface facing it (cost 0).
    Off,
    /// One texel compare: hard, aliased edges (1 read per light and pixel).
    Hard,
    /// 3×3 percentage-closer filter: edges one texel soft (9 reads per light and pixel).
    #[default]
    Pcf3,
}

/// Shadow-map settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShadowSettings {
    /// Texels along each side of a map (16–16384; default 2048): memory 4 bytes a texel
    /// per map (×6 for a point light); a texel spans the scene's extent / resolution for a
    /// directional light.
    pub resolution: u32,
    /// Lookup filter (default 3×3 PCF).
    pub filter: ShadowFilter,
}

impl Default for ShadowSettings {
    fn default() -> Self {
        Self { resolution: 2048, filter: ShadowFilter::Pcf3 }
    }
}

/// How a map projects light-space points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// Orthographic over [−half, half] in light-space x and y.
    Ortho {
        /// Half the extent along light-space x and y.
        half: Vec2,
    },
    /// Perspective with tan(half field of view) on both axes.
    Perspective {
        /// tan(half the field of view).
        tan_half: f32,
    },
}

/// Where one shadow map looks: what a GPU shadow pass rasterizes with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShadowFrustum {
    /// World → light space (the light looks down its −Z).
    pub world_to_light: Mat4,
    /// The projection.
    pub projection: Projection,
    /// Near plane (perspective maps clip there).
    pub near: f32,
    /// Texels along each side.
    pub size: usize,
}

/// One depth image from a light.
#[derive(Clone, Debug)]
pub struct ShadowMap {
    /// World → light space (the light looks down its −Z).
    world_to_light: Mat4,
    projection: Projection,
    near: f32,
    size: usize,
    /// Light-space depth (−z) of the nearest caster per texel, +∞ where none.
    depth: Vec<f32>,
}

impl ShadowMap {
    /// Continuous texel coordinates and depth of a light-space point (`None` behind a
    /// perspective map's near plane).
    fn project(&self, q: Vec3) -> Option<(Vec2, f32)> {
        let d = -q.z;
        let ndc = match self.projection {
            Projection::Ortho { half } => Vec2::new(q.x / half.x, q.y / half.y),
            Projection::Perspective { tan_half } => {
                if d <= self.near * 0.5 {
                    return None;
                }
                Vec2::new(q.x, q.y) / (d * tan_half)
            }
        };
        let s = self.size as f32;
        Some((Vec2::new((ndc.x * 0.5 + 0.5) * s, (0.5 - ndc.y * 0.5) * s), d))
    }

    /// World size of one texel at light-space depth `d`.
    fn texel_world(&self, d: f32) -> f32 {
        match self.projection {
            Projection::Ortho { half } => 2.0 * half.max_element() / self.size as f32,
            Projection::Perspective { tan_half } => 2.0 * d * tan_half / self.size as f32,
        }
    }

    /// Whether the map covers world point `p` (inside its frustum).
    fn covers(&self, p: Vec3) -> bool {
        let q = self.world_to_light.transform_point3(p);
        self.project(q).is_some_and(|(t, _)| {
            let s = self.size as f32;
            (0.0..=s).contains(&t.x) && (0.0..=s).contains(&t.y)
        })
    }

    /// Fraction of the light reaching world point `p` with world normal `n`, whose
    /// direction toward the light is `l`.
    fn visibility(&self, p: Vec3, n: Vec3, l: Vec3, filter: ShadowFilter) -> f32 {
        let d0 = -self.world_to_light.transform_point3(p).z;
        let texel = self.texel_world(d0.max(self.near));
        // Normal offset (one and a half texels, less at normal incidence) and a slope bias
        // of one texel per unit tangent: the surface's own depth never shadows itself.
        let cos = n.dot(l).clamp(0.05, 1.0);
        let sin = (1.0 - cos * cos).sqrt();
        let p = p + n * (1.5 * texel * sin);
        let Some((t, d)) = self.project(self.world_to_light.transform_point3(p)) else {
            return 1.0;
        };
        let bias = texel * (1.0 + (sin / cos).min(10.0));
        let size = self.size as i64;
        let lit = |i: i64, j: i64| -> f32 {
            let (i, j) = (i.clamp(0, size - 1), j.clamp(0, size - 1));
            (d <= self.depth[(j * size + i) as usize] + bias) as u8 as f32
        };
        let (ci, cj) = (t.x.floor() as i64, t.y.floor() as i64);
        match filter {
            ShadowFilter::Off => 1.0,
            ShadowFilter::Hard => lit(ci, cj),
            ShadowFilter::Pcf3 => {
                let mut sum = 0.0;
                for dj in -1..=1 {
                    for di in -1..=1 {
                        sum += lit(ci + di, cj + dj);
                    }
                }
                sum / 9.0
            }
        }
    }

    /// Rasterize every primitive's depth into a new map (no face culling: a thin pane casts
    /// from both sides; MASK materials are cut at their cutoff).
    fn render(scene: &GltfScene, world_to_light: Mat4, projection: Projection, near: f32, size: usize) -> Self {
        let mut map = Self { world_to_light, projection, near, size, depth: vec![f32::INFINITY; size * size] };
        let default_material = Material::default();
        for prim in &scene.primitives {
            let m = prim.material.and_then(|k| scene.materials.get(k)).unwrap_or(&default_material);
            let light: Vec<Vec3> = prim.positions.iter().map(|p| world_to_light.transform_point3(*p)).collect();
            for idx in prim.indices.chunks_exact(3) {
                let tri = [idx[0] as usize, idx[1] as usize, idx[2] as usize];
                let corners = [light[tri[0]], light[tri[1]], light[tri[2]]];
                let poly = match projection {
                    Projection::Perspective { .. } => clip_near(corners, near),
                    Projection::Ortho { .. } => clip_near(corners, f32::NEG_INFINITY),
                };
                for k in 1..poly.len().saturating_sub(1) {
                    let verts = [poly[0], poly[k], poly[k + 1]];
                    let Some(s) = verts.iter().map(|v| map.project(v.p)).collect::<Option<Vec<_>>>() else {
                        continue;
                    };
                    map.fill(scene, m, prim, tri, &verts, &s);
                }
            }
        }
        map
    }

    /// Depth-test one projected triangle into the map.
    fn fill(
        &mut self,
        scene: &GltfScene,
        m: &Material,
        prim: &crate::io::gltf::Primitive,
        tri: [usize; 3],
        verts: &[crate::raster::Clipped; 3],
        s: &[(Vec2, f32)],
    ) {
        let p = [s[0].0, s[1].0, s[2].0];
        let perspective = matches!(self.projection, Projection::Perspective { .. });
        let size = self.size;
        covered_pixels(p, size, size, |i, j, l| {
            // Depth is affine in screen space for an orthographic map, its reciprocal for a
            // perspective one.
            let (depth, lw) = if perspective {
                let lw = l / Vec3::new(s[0].1, s[1].1, s[2].1);
                let sum = lw.x + lw.y + lw.z;
                (1.0 / sum, lw / sum)
            } else {
                (l.x * s[0].1 + l.y * s[1].1 + l.z * s[2].1, l)
            };
            let k = j * size + i;
            if depth >= self.depth[k] {
                return;
            }
            if let AlphaMode::Mask(cutoff) = m.alpha {
                let b = verts[0].b * lw.x + verts[1].b * lw.y + verts[2].b * lw.z;
                let uv = [interpolate2(&prim.uv0, tri, b), interpolate2(&prim.uv1, tri, b)];
                if alpha(scene, m, uv) < cutoff {
                    return;
                }
            }
            self.depth[k] = depth;
        });
    }
}

/// The eight corners of the axis-aligned box [lo, hi].
pub fn box_corners(lo: Vec3, hi: Vec3) -> [Vec3; 8] {
    std::array::from_fn(|k| {
        Vec3::new(
            if k & 1 == 0 { lo.x } else { hi.x },
            if k & 2 == 0 { lo.y } else { hi.y },
            if k & 4 == 0 { lo.z } else { hi.z },
        )
    })
}

/// A look-at transform (world → light space looking along `forward`).
pub(crate) fn look_along(eye: Vec3, forward: Vec3) -> Mat4 {
    let up = if forward.y.abs() > 0.99 { Vec3::Z } else { Vec3::Y };
    Mat4::look_to_rh(eye, forward, up)
}

/// The shadow maps of one light.
#[derive(Clone, Debug)]
pub struct LightShadow {
    maps: Vec<ShadowMap>,
    filter: ShadowFilter,
}

impl LightShadow {
    /// Render the maps `light` needs for `scene` (none with [`ShadowFilter::Off`] or an
    /// empty scene).
    pub fn render(scene: &GltfScene, light: &Light, settings: &ShadowSettings) -> Self {
        let frusta = Self::frusta(scene, light, settings);
        if frusta.is_empty() {
            return Self { maps: Vec::new(), filter: ShadowFilter::Off };
        }
        let maps =
            frusta.iter().map(|f| ShadowMap::render(scene, f.world_to_light, f.projection, f.near, f.size)).collect();
        Self { maps, filter: settings.filter }
    }

    /// The maps `light` needs for `scene`, in lookup order (cube faces +X, −X, +Y, −Y, +Z,
    /// −Z); none with [`ShadowFilter::Off`] or an empty scene.
    pub fn frusta(scene: &GltfScene, light: &Light, settings: &ShadowSettings) -> Vec<ShadowFrustum> {
        let size = settings.resolution.clamp(16, 16384) as usize;
        let Some((lo, hi)) = scene.bounds().filter(|_| settings.filter != ShadowFilter::Off) else {
            return Vec::new();
        };
        let extent = (hi - lo).length().max(1e-6);
        let near = (extent * 1e-4).max(1e-5);
        let frustum = |world_to_light, projection| ShadowFrustum { world_to_light, projection, near, size };
        match light.kind {
            LightKind::Directional => {
                let centre = (lo + hi) * 0.5;
                let dir = light.direction.normalize_or(Vec3::NEG_Y);
                let view = look_along(centre - dir * extent, dir);
                let half = box_corners(lo, hi)
                    .iter()
                    .map(|c| view.transform_point3(*c).truncate().abs())
                    .fold(Vec2::splat(1e-6), Vec2::max)
                    * 1.01;
                vec![frustum(view, Projection::Ortho { half })]
            }
            LightKind::Spot { outer, .. } => {
                let tan_half = outer.clamp(1e-3, 1.48).tan();
                let view = look_along(light.position, light.direction.normalize_or(Vec3::NEG_Z));
                vec![frustum(view, Projection::Perspective { tan_half })]
            }
            LightKind::Point => [Vec3::X, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Y, Vec3::Z, Vec3::NEG_Z]
                .into_iter()
                .map(|f| {
                    // A hair wider than 90° so that the 3×3 filter at a face's edge reads
                    // texels that exist.
                    let tan_half = 1.0 + 3.0 / size as f32;
                    frustum(look_along(light.position, f), Projection::Perspective { tan_half })
                })
                .collect(),
        }
    }

    /// Fraction of the light reaching world point `p` (normal `n`, unit direction to the
    /// light `l`): 1 where no map covers it.
    pub fn visibility(&self, p: Vec3, n: Vec3, l: Vec3) -> f32 {
        if self.maps.len() == 6 {
            // Cube: the face whose axis is nearest the direction from the light.
            let d = -l;
            let axis = [d.x, -d.x, d.y, -d.y, d.z, -d.z];
            let face = (0..6).max_by(|a, b| axis[*a].total_cmp(&axis[*b])).unwrap_or(0);
            return self.maps[face].visibility(p, n, l, self.filter);
        }
        self.maps.iter().find(|m| m.covers(p)).map_or(1.0, |m| m.visibility(p, n, l, self.filter))
    }

    /// Bytes the maps hold (4 a texel).
    pub fn bytes(&self) -> usize {
        self.maps.iter().map(|m| m.depth.len() * 4).sum()
    }
}
