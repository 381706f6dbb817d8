//! The radiance probe an engine gives the compositor for mirror rays that leave the
//! screen: its layouts, and its import (`Compositor::set_probe`).

use crate::compositor::Compositor;
use crate::error::{GpuError, Result};
use crate::params::{self, GpuParams};
use crate::passes::{self, Size};

/// A radiance probe on the caller's device, for mirror rays that leave the screen.
#[derive(Clone, Copy)]
pub struct ProbeInput<'a> {
    /// Radiance, in the frame's units: an equirect 2D view of a one-layer texture, or a
    /// cube view (`TextureViewDimension::Cube` of a 6-layer texture). Equirect layout, in
    /// the probe's frame: a local direction l is at u = 0.5 + atan2(l.x, −l.z)/(2π),
    /// v = acos(l.y)/π, texel (i, j) covering [i/W, (i+1)/W) × [j/H, (j+1)/H), row 0 at
    /// +y. Cube faces are +X, −X, +Y, −Y, +Z, −Z in the probe's frame with Vulkan's (and
    /// wgpu's) orientation: on face +X columns run toward −Z and rows toward −Y
    /// (`epbr_core::probe::cube_texel_dir` gives every texel's direction).
    pub radiance: &'a wgpu::TextureView,
    /// Distance from `position` to the first surface (r), the same kind of view; ≥ 1e9 =
    /// escapes. `None` puts the probe at infinity.
    pub distance: Option<&'a wgpu::TextureView>,
    /// Largest finite value of `distance` (bounds the parallax march; an engine passes its
    /// scene extent).
    pub max_distance: f32,
    /// Equirect or cube views.
    pub layout: ProbeLayout,
    /// Where the probe was captured (world space).
    pub position: glam::Vec3,
    /// Columns: the probe's local axes in world space.
    pub to_world: glam::Mat3,
}

/// How a [`ProbeInput`]'s views are laid out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProbeLayout {
    /// 2D equirect views (W×H, u over 2π, v over π).
    Equirect,
    /// Cube views of face size S: resampled to a 4S×2S equirect (nearest texel).
    Cube,
}

/// The compositor's copy of the probe: box mips, distance map, prefiltered levels.
pub(crate) struct ProbeTextures {
    pub mips: wgpu::Texture,
    pub distance: wgpu::Texture,
    pub prefiltered: wgpu::Texture,
    pub irradiance: wgpu::Texture,
    pub has_distance: bool,
    pub max_distance: f32,
    pub start_cos: f32,
    pub position: glam::Vec3,
    pub to_world: glam::Mat3,
    pub tag: u64,
}

impl Compositor {
    /// Give the compositor a radiance probe for mirror rays that leave the screen (used by
    /// frames whose `features.probe_given` is set). Records into `encoder`, once per probe:
    /// `probe_import` (or `probe_import_cube`, resampling a cube to a 4S×2S equirect), one
    /// `probe_downsample` per mip and, with `probe.prefilter_levels` > 1, one
    /// `prefilter_probe` per level. Submit it before or with the frames that use the probe;
    /// call again whenever the probe's content changes.
    pub fn set_probe(&mut self, encoder: &mut wgpu::CommandEncoder, probe: &ProbeInput) -> Result<()> {
        self.set_probe_tagged(encoder, probe, 0)
    }

    /// As [`Compositor::set_probe`], remembering `tag` (see [`Compositor::probe_tag`]).
    pub fn set_probe_tagged(&mut self, encoder: &mut wgpu::CommandEncoder, probe: &ProbeInput, tag: u64) -> Result<()> {
        let t = probe.radiance.texture();
        let check = |name: &'static str, t: &wgpu::Texture| -> Result<()> {
            if !t.usage().contains(wgpu::TextureUsages::TEXTURE_BINDING) {
                return Err(GpuError::InvalidTexture { name, reason: "lacks TEXTURE_BINDING usage".into() });
            }
            if !matches!(t.format().sample_type(None, None), Some(wgpu::TextureSampleType::Float { .. })) {
                return Err(GpuError::InvalidTexture {
                    name,
                    reason: format!("format {:?} is not a float format", t.format()),
                });
            }
            // A view's dimension cannot be read back: a cube view declared as equirect
            // (or the reverse) would invalidate the caller's encoder when bound, so the
            // texture's layers must say which it is.
            if probe.layout == ProbeLayout::Equirect && t.depth_or_array_layers() != 1 {
                return Err(GpuError::InvalidTexture {
                    name,
                    reason: format!(
                        "an equirect probe is a 2D texture of one layer, this one has {} (a cube? use ProbeLayout::Cube)",
                        t.depth_or_array_layers()
                    ),
                });
            }
            if probe.layout == ProbeLayout::Cube && t.depth_or_array_layers() < 6 {
                return Err(GpuError::InvalidTexture { name, reason: "a cube probe needs 6 layers".into() });
            }
            Ok(())
        };
        check("probe radiance", t)?;
        if let Some(d) = probe.distance {
            check("probe distance", d.texture())?;
        }
        if !(probe.max_distance.is_finite() && probe.max_distance >= 0.0) {
            return Err(GpuError::InvalidTexture {
                name: "probe",
                reason: "max_distance must be finite and ≥ 0".into(),
            });
        }
        let (w, h) = match probe.layout {
            ProbeLayout::Equirect => (t.width(), t.height()),
            ProbeLayout::Cube => (4 * t.width(), 2 * t.width()),
        };
        let limit = self.device.limits().max_texture_dimension_2d;
        if w > limit || h > limit {
            let (what, value) = if w > limit { ("probe width", w) } else { ("probe height", h) };
            return Err(GpuError::LimitsExceeded { what, value: value as u64, limit: limit as u64 });
        }
        // An allocation failure (a probe too large for the adapter) leaves the previous
        // probe installed and the encoder untouched.
        self.scoped("probe", |c| c.install_probe(encoder, probe, tag, w, h))
    }

    fn install_probe(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        probe: &ProbeInput,
        tag: u64,
        w: u32,
        h: u32,
    ) -> Result<()> {
        let mip_count = 32 - w.max(h).leading_zeros();
        let levels =
            epbr_core::pyramid::probe_levels(w as usize, h as usize, self.settings.probe.prefilter_levels) as u32;
        let chain = |label: &str, format, mips, usage| {
            self.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
                mip_level_count: mips,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::TEXTURE_BINDING | usage,
                view_formats: &[],
            })
        };
        let f32s = wgpu::TextureFormat::Rgba32Float;
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let mips = chain("epbr probe mips", f32s, mip_count, wgpu::TextureUsages::COPY_SRC);
        let distance = chain("epbr probe distance", wgpu::TextureFormat::R32Float, 1, wgpu::TextureUsages::empty());
        let prefiltered = chain(
            "epbr probe prefiltered",
            f32s,
            levels,
            wgpu::TextureUsages::COPY_DST | wgpu::TextureUsages::COPY_SRC,
        );
        let oom = pollster::block_on(oom.pop());
        if oom.is_some() {
            let texels = u64::from(w) * u64::from(h);
            // Box mips and prefiltered levels (≤ 4/3 of level 0 each), the distance map.
            return Err(GpuError::OutOfMemory { what: "probe", bytes: texels * 16 * 8 / 3 + texels * 4 });
        }
        let mut flags = 0;
        if probe.distance.is_some() {
            flags |= params::FLAG_PROBE_DISTANCE;
        }
        let p = GpuParams::new(&self.settings, w, h, 1.0, 0.0, flags, self.lut.settings.size);
        self.queue.write_buffer(&self.recorder.probe_params, 0, bytemuck::bytes_of(&p));
        self.recorder.clear();
        let irradiance_mip = (epbr_core::probe::IRRADIANCE_MIP as u32).min(mip_count - 1);
        let (iw, ih) = ((w >> irradiance_mip).max(1), (h >> irradiance_mip).max(1));
        let irradiance = self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("epbr probe irradiance"),
            size: wgpu::Extent3d { width: iw, height: ih, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba32Float,
            usage: wgpu::TextureUsages::STORAGE_BINDING
                | wgpu::TextureUsages::TEXTURE_BINDING
                | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let targets = passes::probe::Targets {
            mips: &mips,
            distance: &distance,
            prefiltered: &prefiltered,
            irradiance: &irradiance,
            dummy_r32: &self.dummy_r32,
            dummy_cube: &self.dummy_cube,
        };
        // Probe passes are not timed: encode() reuses the query slots.
        let timestamps = self.recorder.timestamps.take();
        let with_irradiance = self.settings.probe.prefilter_levels > 1;
        let recorded = passes::probe::record(&mut self.recorder, encoder, probe, &targets, with_irradiance, Size(w, h));
        self.recorder.timestamps = timestamps;
        recorded?;
        let texel = {
            let (du, dv) = (2.0 * std::f32::consts::PI / w as f32, std::f32::consts::PI / h as f32);
            (du * du + dv * dv).sqrt().min(std::f32::consts::PI)
        };
        self.probe = Some(ProbeTextures {
            mips,
            distance,
            prefiltered,
            irradiance,
            has_distance: probe.distance.is_some(),
            max_distance: probe.max_distance,
            start_cos: texel.cos(),
            position: probe.position,
            to_world: probe.to_world,
            tag,
        });
        Ok(())
    }

    /// The tag of the installed probe (`None` without one): lets a caller that switches
    /// between probes skip re-installing the one already there.
    pub fn probe_tag(&self) -> Option<u64> {
        self.probe.as_ref().map(|p| p.tag)
    }

    /// The installed probe's box mips, distance map and prefiltered levels (tests compare
    /// them with `epbr_core::reference::probe`).
    pub fn probe_textures(&self) -> Option<[&wgpu::Texture; 4]> {
        self.probe.as_ref().map(|p| [&p.mips, &p.distance, &p.prefiltered, &p.irradiance])
    }

    /// Forget the probe of [`Compositor::set_probe`].
    pub fn clear_probe(&mut self) {
        self.probe = None;
    }
}
