//! The compositor's own textures: the frame's intermediates, kept across frames of the
//! same size and precision, with each optional group allocated the first time a planned
//! pass asks for it (the passes' getters cannot fail: what a pass needs, it gets).

use crate::frame::Precision;
use crate::passes::{hole_fill, ssrt, tail};
use epbr_core::plan::{Pass, Plan};
use epbr_core::Settings;

/// A single-level float texture the passes read and write.
pub(crate) fn float_texture(
    device: &wgpu::Device,
    label: &str,
    w: u32,
    h: u32,
    format: wgpu::TextureFormat,
) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d { width: w.max(1), height: h.max(1), depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::STORAGE_BINDING
            | wgpu::TextureUsages::TEXTURE_BINDING
            | wgpu::TextureUsages::COPY_SRC
            | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    })
}

/// The three RGBA32F mip chains (colour, position, normal) of a pyramid over the
/// power-of-two padded frame: level 1 at mip 0, so mip m holds cells of 2^(m+1) pixels (as
/// epbr_core::reference::fill_pull and tail_pull). `what` names them for debuggers.
pub(crate) fn pyramid_chains(
    device: &wgpu::Device,
    what: &str,
    width: u32,
    height: u32,
    levels: u32,
) -> [wgpu::Texture; 3] {
    let (pw, ph) = (width.next_power_of_two(), height.next_power_of_two());
    ["colour", "position", "normal"].map(|part| {
        device.create_texture(&wgpu::TextureDescriptor {
            label: Some(&format!("epbr {what} pyramid {part}")),
            size: wgpu::Extent3d { width: (pw / 2).max(1), height: (ph / 2).max(1), depth_or_array_layers: 1 },
            mip_level_count: levels.max(1),
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba32Float,
            usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::TEXTURE_BINDING,
            view_formats: &[],
        })
    })
}

/// Bytes of a pyramid's three RGBA32F chains: 4/3 of their level 0.
pub(crate) fn pyramid_bytes(chains: &[wgpu::Texture; 3]) -> u64 {
    let (w, h) = (chains[0].width() as u64, chains[0].height() as u64);
    w * h * 16 * 3 * 4 / 3
}

/// A view of one mip.
pub(crate) fn mip_view(t: &wgpu::Texture, level: u32) -> wgpu::TextureView {
    t.create_view(&wgpu::TextureViewDescriptor {
        base_mip_level: level,
        mip_level_count: Some(1),
        ..Default::default()
    })
}

/// A view of every mip.
pub(crate) fn view(t: &wgpu::Texture) -> wgpu::TextureView {
    t.create_view(&wgpu::TextureViewDescriptor::default())
}

/// Which optional groups a frame's plan needs.
#[derive(Clone, Copy)]
pub(crate) struct Needs {
    /// The environment image, holding this radiance (the pre-exposed environment).
    pub environment: Option<glam::Vec3>,
    pub hiz: bool,
    pub hole_fill: bool,
    pub trace: bool,
    pub bounce: bool,
    pub tail: bool,
    pub background_tail: bool,
    pub linear_depth: bool,
    /// The diffuse estimate SSRT traces (`estimate_radiance`).
    pub diffuse: bool,
    /// The kernels and the blur's temporary (any blur), the blurred mirror, the blurred
    /// background's buffers.
    pub blur: bool,
    pub mirror_blur: bool,
    pub background_blur: bool,
}

impl Needs {
    /// What `plan` reads; `environment`: the radiance transparent pixels with nothing to
    /// show through them show, where there are such pixels.
    pub fn of(plan: &Plan, environment: Option<glam::Vec3>) -> Self {
        Self {
            environment,
            hiz: plan.runs(Pass::BuildHiz),
            hole_fill: plan.runs(Pass::FillPush),
            trace: plan.trace_radiance || plan.trace_distance_only,
            bounce: plan.bounces > 1,
            tail: plan.runs(Pass::TailPull) || plan.runs(Pass::TailPullBackground),
            background_tail: plan.runs(Pass::BlurBackgroundTail),
            linear_depth: plan.runs(Pass::LinearizeDepth),
            diffuse: plan.runs(Pass::EstimateRadiance),
            blur: plan.runs(Pass::Footprint),
            mirror_blur: plan.blur_mirror,
            background_blur: plan.background_blurs > 0,
        }
    }
}

/// The intermediates of frames of one size and precision.
pub(crate) struct FrameTextures {
    device: wgpu::Device,
    queue: wgpu::Queue,
    settings: Settings,
    pub width: u32,
    pub height: u32,
    pub precision: Precision,
    /// The trace's radiance and hit distance (traced frames).
    traced: Option<wgpu::Texture>,
    /// The diffuse estimate SSRT traces (frames without a radiance image).
    diffuse: Option<wgpu::Texture>,
    /// The kernels of the mirror and background layers (frames that blur).
    ellipse_mirror: Option<wgpu::Texture>,
    ellipse_background: Option<wgpu::Texture>,
    /// What a frame without background blurs writes its unused background kernels to.
    sink: wgpu::Texture,
    temp: Option<wgpu::Texture>,
    mirror_blurred: Option<wgpu::Texture>,
    background_a: Option<wgpu::Texture>,
    background_b: Option<wgpu::Texture>,
    /// The third background buffer, for the background's tail (its source, its core and
    /// its output are three textures).
    background_c: Option<wgpu::Texture>,
    /// The environment image and the radiance it holds.
    environment: Option<(glam::Vec3, wgpu::Texture)>,
    hiz: Option<wgpu::Texture>,
    hole_fill: Option<hole_fill::Textures>,
    /// (hit, fallback, prefiltered fill) of `trace_mirror`.
    pub trace: Option<ssrt::TraceTextures>,
    bounce: Option<ssrt::BounceTextures>,
    tail: Option<tail::Textures>,
    /// Distances from an engine's hardware depth buffer.
    linear_depth: Option<wgpu::Texture>,
}

impl FrameTextures {
    /// The intermediates of a `width × height` frame: none allocated yet (each group is
    /// made the first time a frame's plan needs it, [`FrameTextures::prepare`]).
    pub fn new(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        settings: &Settings,
        width: u32,
        height: u32,
        precision: Precision,
    ) -> Self {
        Self {
            device: device.clone(),
            queue: queue.clone(),
            settings: *settings,
            width,
            height,
            precision,
            traced: None,
            diffuse: None,
            ellipse_mirror: None,
            ellipse_background: None,
            sink: float_texture(device, "epbr unused kernels", 1, 1, wgpu::TextureFormat::Rgba32Float),
            temp: None,
            mirror_blurred: None,
            background_a: None,
            background_b: None,
            background_c: None,
            environment: None,
            hiz: None,
            hole_fill: None,
            trace: None,
            bounce: None,
            tail: None,
            linear_depth: None,
        }
    }

    /// The textures in `slot`, made anew when they are missing or of another size or
    /// precision than the frame's.
    pub fn fit<'s>(
        slot: &'s mut Option<FrameTextures>,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        settings: &Settings,
        width: u32,
        height: u32,
        precision: Precision,
    ) -> &'s mut FrameTextures {
        if slot.as_ref().is_some_and(|t| t.width != width || t.height != height || t.precision != precision) {
            *slot = None;
        }
        slot.get_or_insert_with(|| FrameTextures::new(device, queue, settings, width, height, precision))
    }

    /// Allocate every group `needs` names (so that an allocation failure surfaces before
    /// anything is recorded). The getters below return the group (cheap handles),
    /// allocating it if a frame's pass asks for one `prepare` did not.
    pub fn prepare(&mut self, needs: Needs) {
        let (d, w, h) = (&self.device, self.width, self.height);
        let (f32s, inter) = (wgpu::TextureFormat::Rgba32Float, self.precision.texture_format());
        let make = |slot: &mut Option<wgpu::Texture>, on: bool, label: &str, format| {
            if on && slot.is_none() {
                *slot = Some(float_texture(d, label, w, h, format));
            }
        };
        make(&mut self.traced, needs.trace, "epbr traced mirror", f32s);
        make(&mut self.diffuse, needs.diffuse, "epbr diffuse radiance", f32s);
        make(&mut self.ellipse_mirror, needs.blur, "epbr mirror kernels", f32s);
        make(&mut self.ellipse_background, needs.background_blur, "epbr background kernels", f32s);
        make(&mut self.temp, needs.blur, "epbr blur temp", inter);
        make(&mut self.mirror_blurred, needs.mirror_blur, "epbr blurred mirror", inter);
        make(&mut self.background_a, needs.background_blur, "epbr blurred background a", inter);
        make(&mut self.background_b, needs.background_blur, "epbr blurred background b", inter);
        if needs.trace {
            self.trace();
        }
        if needs.bounce {
            self.bounce();
        }
        if needs.hole_fill {
            self.hole_fill();
        }
        if needs.tail {
            self.tail();
        }
        if needs.background_tail {
            self.background_c();
        }
        if needs.hiz {
            self.hiz();
        }
        if let Some(radiance) = needs.environment {
            self.environment(radiance);
        }
        if needs.linear_depth {
            self.linear_depth();
        }
    }

    /// The trace's auxiliary outputs.
    pub fn trace(&mut self) -> ssrt::TraceTextures {
        let (d, w, h) = (&self.device, self.width, self.height);
        self.trace.get_or_insert_with(|| ssrt::TraceTextures::new(d, w, h)).clone()
    }

    /// The bounce's radiance and mirror.
    pub fn bounce(&mut self) -> ssrt::BounceTextures {
        let (d, w, h) = (&self.device, self.width, self.height);
        self.bounce.get_or_insert_with(|| ssrt::BounceTextures::new(d, w, h)).clone()
    }

    /// The hole fill's pyramid and per-pixel fill.
    pub fn hole_fill(&mut self) -> hole_fill::Textures {
        let (d, w, h, s) = (&self.device, self.width, self.height, &self.settings);
        self.hole_fill.get_or_insert_with(|| hole_fill::Textures::new(d, w, h, s)).clone()
    }

    /// The tail's pyramid and output.
    pub fn tail(&mut self) -> tail::Textures {
        let (d, w, h, s, p) = (&self.device, self.width, self.height, &self.settings, self.precision);
        self.tail.get_or_insert_with(|| tail::Textures::new(d, w, h, s, p)).clone()
    }

    /// Distances from an engine's hardware depth buffer.
    pub fn linear_depth(&mut self) -> wgpu::Texture {
        let (d, w, h) = (&self.device, self.width, self.height);
        self.linear_depth.get_or_insert_with(|| crate::passes::depth::texture(d, w, h)).clone()
    }

    /// The min-depth pyramid.
    pub fn hiz(&mut self) -> wgpu::Texture {
        let (d, w, h) = (&self.device, self.width, self.height);
        self.hiz.get_or_insert_with(|| ssrt::hiz_texture(d, w, h)).clone()
    }

    fn background_c(&mut self) -> &wgpu::Texture {
        let (d, w, h, f) = (&self.device, self.width, self.height, self.precision.texture_format());
        self.background_c.get_or_insert_with(|| float_texture(d, "epbr blurred background c", w, h, f))
    }

    /// The environment colour as an image (what transparent pixels show without a
    /// background or radiance image), rewritten when the frame's radiance differs.
    fn environment(&mut self, e: glam::Vec3) {
        let (d, q, w, h) = (&self.device, &self.queue, self.width, self.height);
        if self.environment.as_ref().is_some_and(|(held, _)| *held == e) {
            return;
        }
        let tex = match self.environment.take() {
            Some((_, tex)) => tex,
            None => float_texture(d, "epbr environment", w, h, wgpu::TextureFormat::Rgba32Float),
        };
        let data: Vec<[f32; 4]> = vec![[e.x, e.y, e.z, 1.0]; (w * h) as usize];
        q.write_texture(
            tex.as_image_copy(),
            bytemuck::cast_slice(&data),
            wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(w * 16), rows_per_image: Some(h) },
            wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        );
        self.environment = Some((e, tex));
    }

    /// The views every pass of a frame may read (after [`FrameTextures::prepare`]);
    /// `dummy` stands for unused bindings.
    pub fn views(&self, dummy: &wgpu::Texture) -> FrameViews {
        let background_c = view(self.background_c.as_ref().unwrap_or(dummy));
        let environment = self.environment.as_ref().map(|(_, t)| view(t));
        let or_dummy = |t: &Option<wgpu::Texture>| view(t.as_ref().unwrap_or(dummy));
        FrameViews {
            traced: or_dummy(&self.traced),
            diffuse: or_dummy(&self.diffuse),
            ellipse_mirror: or_dummy(&self.ellipse_mirror),
            ellipse_background: view(self.ellipse_background.as_ref().unwrap_or(&self.sink)),
            temp: or_dummy(&self.temp),
            mirror_blurred: or_dummy(&self.mirror_blurred),
            background: [or_dummy(&self.background_a), or_dummy(&self.background_b), background_c],
            environment,
            dummy: view(dummy),
        }
    }

    /// Bytes of GPU memory these textures hold.
    pub fn bytes(&self) -> u64 {
        let px = self.width as u64 * self.height as u64;
        let inter = match self.precision {
            Precision::F32 => 16,
            Precision::F16 | Precision::F16Arithmetic => 8,
        };
        let held = |t: &Option<wgpu::Texture>, bytes: u64| t.as_ref().map_or(0, |_| px * bytes);
        let mut total = held(&self.traced, 16) + held(&self.diffuse, 16);
        total += held(&self.ellipse_mirror, 16) + held(&self.ellipse_background, 16) + 16;
        total += held(&self.temp, inter) + held(&self.mirror_blurred, inter);
        total += held(&self.background_a, inter) + held(&self.background_b, inter);
        total += held(&self.background_c, inter) + self.environment.as_ref().map_or(0, |_| px * 16);
        total += self.trace.as_ref().map_or(0, |_| px * 16 * 3) + self.bounce.as_ref().map_or(0, |_| px * 16 * 2);
        // The Hi-Z chain: 4 bytes a texel, 4/3 of level 0 over all mips.
        total += self.hiz.as_ref().map_or(0, |t| t.width() as u64 * t.height() as u64 * 4 * 4 / 3);
        // The tail: three RGBA32F chains of level 1 and below, its output layer.
        total += self.tail.as_ref().map_or(0, |t| pyramid_bytes(&t.chains) + px * inter);
        // Pull-push: three RGBA32F chains and two full-resolution RGBA32F images.
        total += self.hole_fill.as_ref().map_or(0, |f| pyramid_bytes(&f.chains) + px * 16 * 2);
        total += self.linear_depth.as_ref().map_or(0, |_| px * 4);
        total
    }
}

/// Views of one frame's intermediates (an unallocated one reads as the 1×1 unused
/// binding; the background kernels a frame without background blurs writes go to a sink). They are owned, so that they keep
/// the textures alive without borrowing the compositor while passes are recorded.
pub(crate) struct FrameViews {
    pub traced: wgpu::TextureView,
    pub diffuse: wgpu::TextureView,
    pub ellipse_mirror: wgpu::TextureView,
    pub ellipse_background: wgpu::TextureView,
    pub temp: wgpu::TextureView,
    pub mirror_blurred: wgpu::TextureView,
    pub background: [wgpu::TextureView; 3],
    pub environment: Option<wgpu::TextureView>,
    pub dummy: wgpu::TextureView,
}
