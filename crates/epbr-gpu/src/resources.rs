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

/// One mip chain of a `levels`-level pyramid over the padded frame: level 1 at mip 0, so
/// mip m holds cells of 2^(m+1) pixels (as epbr_core::reference::fill_pull and tail_pull).
fn pyramid_chain(
    device: &wgpu::Device,
    label: &str,
    [width, height]: [u32; 2],
    levels: u32,
    format: wgpu::TextureFormat,
) -> wgpu::Texture {
    let [pw, ph] = pyramid_padding(width, height, levels);
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d { width: (pw / 2).max(1), height: (ph / 2).max(1), depth_or_array_layers: 1 },
        mip_level_count: levels.max(1),
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::TEXTURE_BINDING,
        view_formats: &[],
    })
}

/// The hole fill's three RGBA32F mip chains (colour, position, normal) of a `levels`-level
/// pyramid ([`pyramid_chain`]). `what` names them for debuggers.
pub(crate) fn pyramid_chains(
    device: &wgpu::Device,
    what: &str,
    width: u32,
    height: u32,
    levels: u32,
) -> [wgpu::Texture; 3] {
    ["colour", "position", "normal"].map(|part| {
        let label = format!("epbr {what} pyramid {part}");
        pyramid_chain(device, &label, [width, height], levels, wgpu::TextureFormat::Rgba32Float)
    })
}

/// The tail's two mip chains ([`pyramid_chain`]): colour and weight (`RGBA32F`), and the
/// geometry (`RGBA32Uint`: s·x as f32 bits and s·n as one 11/11/10-bit code; the weight s
/// is the colour's alpha).
pub(crate) fn tail_chains(device: &wgpu::Device, width: u32, height: u32, levels: u32) -> [wgpu::Texture; 2] {
    [("colour", wgpu::TextureFormat::Rgba32Float), ("geometry", wgpu::TextureFormat::Rgba32Uint)].map(
        |(part, format)| pyramid_chain(device, &format!("epbr tail pyramid {part}"), [width, height], levels, format),
    )
}

/// The frame padded to whole cells of the pyramid's coarsest level (a multiple of
/// 2^levels): a mip chain halves by flooring, so every level then has a cell over each
/// pixel of the frame, and the cells past the frame are empty, as the reference's.
/// A power of two would do too, at up to 4× the memory (2160 rows pad to 4096).
pub(crate) fn pyramid_padding(width: u32, height: u32, levels: u32) -> [u32; 2] {
    let cell = 1u32 << levels.max(1);
    [width, height].map(|v| v.max(1).div_ceil(cell) * cell)
}

/// Bytes of a texture: every mip, at its format's texel size.
pub(crate) fn texture_bytes(t: &wgpu::Texture) -> u64 {
    let texels: u64 = (0..t.mip_level_count())
        .map(|m| u64::from((t.width() >> m).max(1)) * u64::from((t.height() >> m).max(1)))
        .sum();
    texels * crate::passes::texel_bytes(t.format())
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
    pub distance_cells: bool,
    pub bounce: bool,
    pub tail: bool,
    pub linear_depth: bool,
    /// The diffuse estimate SSRT traces (`estimate_radiance`).
    pub diffuse: bool,
    /// The mirror's kernels (any blur) and the background's (background blurs).
    pub blur: bool,
    pub background_blur: bool,
    /// Full-resolution layers of the intermediates' format the plan's steps write
    /// ([`LayerSchedule::slots`]).
    pub layers: usize,
    /// The mirror blur's square-root means (`CoverageFill::LobeIrradianceRobust`).
    pub robust_fill: bool,
}

impl Needs {
    /// What `plan` reads, its layers placed by `schedule`; `environment`: the radiance
    /// transparent pixels with nothing to show through them show, where there are such pixels.
    pub fn of(plan: &Plan, schedule: &LayerSchedule, environment: Option<glam::Vec3>) -> Self {
        Self {
            environment,
            hiz: plan.runs(Pass::BuildHiz),
            hole_fill: plan.runs(Pass::FillPush),
            trace: plan.runs(Pass::TraceMirror),
            distance_cells: plan.runs(Pass::TraceDistanceCells),
            bounce: plan.bounces > 1,
            tail: plan.runs(Pass::TailPull) || plan.runs(Pass::TailPullBackground),
            linear_depth: plan.runs(Pass::LinearizeDepth),
            diffuse: plan.runs(Pass::EstimateRadiance),
            blur: plan.runs(Pass::Footprint),
            background_blur: plan.background_blurs > 0,
            layers: schedule.slots,
            robust_fill: plan.robust_fill(),
        }
    }
}

/// Where the plan's steps write their full-resolution layers (the separable blur's
/// temporary, the blurred mirror and background, each with its tail): slots of one pool
/// of textures of the intermediates' format, a slot taken again once no later step reads
/// what it holds. Derived from the plan alone, so the frame's memory is known before
/// anything is recorded, and every frame of one plan writes the same slots.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct LayerSchedule {
    /// Per plan step: the slot it writes, where it writes a pooled layer.
    pub writes: Vec<Option<usize>>,
    /// Slots the frame needs: the most layers alive at once.
    pub slots: usize,
}

impl LayerSchedule {
    pub fn of(plan: &Plan) -> Self {
        // What later steps may still read, by the slot holding it (None: not pooled: an
        // input, the trace's output, the bounce's gathered mirror, the source background).
        #[derive(Default)]
        struct Live {
            mirror: Option<usize>,
            mirror_tail_source: Option<usize>,
            background: Option<usize>,
            background_tail_source: Option<usize>,
            temp: Option<usize>,
        }
        impl Live {
            /// The first slot nothing alive holds (the step's sources among them).
            fn free(&self) -> usize {
                let held =
                    [self.mirror, self.mirror_tail_source, self.background, self.background_tail_source, self.temp];
                (0..).find(|k| !held.contains(&Some(*k))).unwrap_or(0)
            }
        }
        let mut live = Live::default();
        let mut slots = 0;
        let writes = plan
            .steps
            .iter()
            .map(|step| {
                let k = live.free();
                let layer = Some(k);
                match step.pass {
                    // Steps that write no layer but change what later steps read.
                    Pass::TailPull => {
                        live.mirror_tail_source = live.mirror;
                        return None;
                    }
                    Pass::TailPullBackground => {
                        live.background_tail_source = live.background;
                        return None;
                    }
                    Pass::GatherBounce => {
                        live.mirror = None;
                        return None;
                    }
                    Pass::BlurMirrorVertical | Pass::BlurBackgroundVertical => live.temp = layer,
                    Pass::BlurMirrorHorizontal | Pass::BlurMirrorExact2d => (live.mirror, live.temp) = (layer, None),
                    Pass::BlurBackgroundHorizontal | Pass::BlurBackgroundExact2d => {
                        (live.background, live.temp) = (layer, None)
                    }
                    Pass::BlurMirrorTail => (live.mirror, live.mirror_tail_source) = (layer, None),
                    Pass::BlurBackgroundTail => (live.background, live.background_tail_source) = (layer, None),
                    _ => return None,
                }
                slots = slots.max(k + 1);
                Some(k)
            })
            .collect();
        Self { writes, slots }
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
    /// The per-cell travel distances (`trace_distance_cells`).
    distance_cells: Option<wgpu::Texture>,
    /// The diffuse estimate SSRT traces (frames without a radiance image).
    diffuse: Option<wgpu::Texture>,
    /// The kernels of the mirror and background layers (frames that blur).
    ellipse_mirror: Option<wgpu::Texture>,
    ellipse_background: Option<wgpu::Texture>,
    /// What a frame without background blurs writes its unused background kernels to.
    sink: wgpu::Texture,
    /// The mirror blur's square-root means after its first pass and after its last
    /// (`R32Float`, robust fill), and what other blurs write their unused ones to.
    root_vertical: Option<wgpu::Texture>,
    root_horizontal: Option<wgpu::Texture>,
    root_sink: wgpu::Texture,
    /// The pool of full-resolution layers ([`LayerSchedule`]).
    layers: Vec<wgpu::Texture>,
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
            distance_cells: None,
            diffuse: None,
            ellipse_mirror: None,
            ellipse_background: None,
            sink: float_texture(device, "epbr unused kernels", 1, 1, wgpu::TextureFormat::Rgba32Float),
            root_vertical: None,
            root_horizontal: None,
            root_sink: float_texture(device, "epbr unused square-root means", 1, 1, wgpu::TextureFormat::R32Float),
            layers: Vec::new(),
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
        let r32 = wgpu::TextureFormat::R32Float;
        make(&mut self.root_vertical, needs.robust_fill, "epbr square-root means, first pass", r32);
        make(&mut self.root_horizontal, needs.robust_fill, "epbr square-root means", r32);
        while self.layers.len() < needs.layers {
            let label = format!("epbr layer {}", self.layers.len());
            self.layers.push(float_texture(d, &label, w, h, inter));
        }
        if needs.trace {
            self.trace();
        }
        if needs.distance_cells {
            self.distance_cells();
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

    /// The per-cell travel distances.
    pub fn distance_cells(&mut self) -> wgpu::Texture {
        let (d, w, h) = (&self.device, self.width, self.height);
        self.distance_cells.get_or_insert_with(|| ssrt::distance_cells_texture(d, w, h)).clone()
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
        let (d, w, h, s) = (&self.device, self.width, self.height, &self.settings);
        self.tail.get_or_insert_with(|| tail::Textures::new(d, w, h, s)).clone()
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
        let environment = self.environment.as_ref().map(|(_, t)| view(t));
        let or_dummy = |t: &Option<wgpu::Texture>| view(t.as_ref().unwrap_or(dummy));
        FrameViews {
            traced: or_dummy(&self.traced),
            distance_cells: or_dummy(&self.distance_cells),
            diffuse: or_dummy(&self.diffuse),
            ellipse_mirror: or_dummy(&self.ellipse_mirror),
            ellipse_background: view(self.ellipse_background.as_ref().unwrap_or(&self.sink)),
            root_vertical: or_dummy(&self.root_vertical),
            root_horizontal: or_dummy(&self.root_horizontal),
            root_sink: view(&self.root_sink),
            layers: self.layers.iter().map(view).collect(),
            environment,
            dummy: view(dummy),
        }
    }

    /// What these textures hold, by what they are for: (name, bytes), each summed over
    /// the textures themselves (every mip at its format's texel size); unallocated ones
    /// are left out.
    pub fn breakdown(&self) -> Vec<(&'static str, u64)> {
        let sum = |ts: &[Option<&wgpu::Texture>]| ts.iter().flatten().map(|t| texture_bytes(t)).sum::<u64>();
        let mut out = vec![
            ("layers", self.layers.iter().map(texture_bytes).sum()),
            ("mirror kernels", sum(&[self.ellipse_mirror.as_ref()])),
            ("background kernels", sum(&[self.ellipse_background.as_ref()])),
            ("robust fill roots", sum(&[self.root_vertical.as_ref(), self.root_horizontal.as_ref()])),
            ("traced mirror", sum(&[self.traced.as_ref()])),
            ("distance cells", sum(&[self.distance_cells.as_ref()])),
            ("diffuse estimate", sum(&[self.diffuse.as_ref()])),
            ("min-depth pyramid", sum(&[self.hiz.as_ref()])),
            ("linear depth", sum(&[self.linear_depth.as_ref()])),
            ("environment", sum(&[self.environment.as_ref().map(|(_, t)| t)])),
            ("trace", self.trace.as_ref().map_or(0, |t| sum(&[Some(&t.hit), Some(&t.fallback), Some(&t.fill)]))),
            ("bounce", self.bounce.as_ref().map_or(0, |b| sum(&[Some(&b.radiance), Some(&b.mirror)]))),
            (
                "hole fill",
                self.hole_fill
                    .as_ref()
                    .map_or(0, |f| f.chains.iter().chain([&f.fill, &f.fill_position]).map(texture_bytes).sum()),
            ),
            ("unused bindings", sum(&[Some(&self.sink), Some(&self.root_sink)])),
        ];
        if let Some(t) = &self.tail {
            out.extend(t.breakdown());
        }
        out.retain(|(_, b)| *b > 0);
        out
    }
}

/// Views of one frame's intermediates (an unallocated one reads as the 1×1 unused
/// binding; the background kernels a frame without background blurs writes go to a sink). They are owned, so that they keep
/// the textures alive without borrowing the compositor while passes are recorded.
pub(crate) struct FrameViews {
    pub traced: wgpu::TextureView,
    pub distance_cells: wgpu::TextureView,
    pub diffuse: wgpu::TextureView,
    pub ellipse_mirror: wgpu::TextureView,
    pub ellipse_background: wgpu::TextureView,
    /// The mirror blur's square-root means (robust fill; else the unused binding) and the
    /// sink other blurs write theirs to.
    pub root_vertical: wgpu::TextureView,
    pub root_horizontal: wgpu::TextureView,
    pub root_sink: wgpu::TextureView,
    /// The pool's layers, by slot ([`LayerSchedule`]).
    pub layers: Vec<wgpu::TextureView>,
    pub environment: Option<wgpu::TextureView>,
    pub dummy: wgpu::TextureView,
}

#[cfg(test)]
mod tests {
    use super::*;
    use epbr_core::plan::SceneFeatures;
    use epbr_core::settings::{KernelMode, TransmissionLobe};

    /// Every value a step reads is still in its slot: the schedule replayed with the
    /// compositor's reads, each slot holding the step that wrote it.
    fn assert_no_clobbered_reads(plan: &Plan, schedule: &LayerSchedule) {
        let mut held: Vec<Option<usize>> = vec![None; schedule.slots];
        let (mut mirror, mut background, mut temp) = (None, None, None);
        let (mut mirror_tail_source, mut background_tail_source) = (None, None);
        for (i, step) in plan.steps.iter().enumerate() {
            let reads: Vec<Option<(usize, usize)>> = match step.pass {
                Pass::BlurMirrorVertical | Pass::BlurMirrorExact2d | Pass::TailPull => vec![mirror],
                Pass::BlurBackgroundVertical | Pass::BlurBackgroundExact2d | Pass::TailPullBackground => {
                    vec![background]
                }
                Pass::BlurMirrorHorizontal | Pass::BlurBackgroundHorizontal => vec![temp],
                Pass::BlurMirrorTail => vec![mirror, mirror_tail_source],
                Pass::BlurBackgroundTail => vec![background, background_tail_source],
                Pass::Composite => vec![mirror, background],
                _ => vec![],
            };
            for (slot, writer) in reads.into_iter().flatten() {
                assert_eq!(
                    held[slot],
                    Some(writer),
                    "step {i} ({:?}) reads slot {slot} after it was rewritten",
                    step.pass
                );
            }
            let written = schedule.writes[i].map(|k| (k, i));
            if let Some((k, _)) = written {
                held[k] = Some(i);
            }
            match step.pass {
                Pass::TailPull => mirror_tail_source = mirror,
                Pass::TailPullBackground => background_tail_source = background,
                Pass::GatherBounce => mirror = None,
                Pass::BlurMirrorVertical | Pass::BlurBackgroundVertical => temp = written,
                Pass::BlurMirrorHorizontal | Pass::BlurMirrorExact2d | Pass::BlurMirrorTail => mirror = written,
                Pass::BlurBackgroundHorizontal | Pass::BlurBackgroundExact2d | Pass::BlurBackgroundTail => {
                    background = written
                }
                _ => assert_eq!(written, None, "{:?} writes no layer", step.pass),
            }
        }
    }

    #[test]
    fn pooled_layers_are_reused_once_nothing_reads_them() {
        let all = SceneFeatures::conservative(1 << 20);
        let mirror_only =
            SceneFeatures { transparent_pixels: 0, max_transparent_roughness: 0.0, mirror_given: true, ..all };
        let glass = SceneFeatures { mirror_given: true, ..all };
        let base = Settings::default();
        let double = Settings { transmission_lobe: TransmissionLobe::DoubleInterface, ..base };
        let exact = Settings { kernel_mode: KernelMode::Exact2d, ..base };
        let no_tail = Settings { tail_levels: 0, ..base };
        let bounces = Settings { ssrt: epbr_core::settings::SsrtSettings { bounces: 3, ..base.ssrt }, ..base };
        // (features, settings, layers the pool holds): a texture per role held 3 for a
        // mirror with its tail, 6 with glass (the second transmission blur keeps its source,
        // its core and the mirror alive beside its output).
        let cases = [
            (mirror_only, base, 2),
            (mirror_only, no_tail, 2),
            (mirror_only, exact, 2),
            (glass, base, 3),
            (glass, double, 4),
            (glass, exact, 3),
            (all, bounces, 3),
        ];
        for (k, (features, settings, slots)) in cases.into_iter().enumerate() {
            let plan = Plan::new(features, &settings);
            let schedule = LayerSchedule::of(&plan);
            assert_eq!(schedule.writes.len(), plan.steps.len());
            assert_eq!(schedule.slots, slots, "case {k}: {:?}", plan.steps);
            assert_no_clobbered_reads(&plan, &schedule);
        }
    }

    #[test]
    fn pyramids_pad_to_whole_cells_of_their_coarsest_level() {
        assert_eq!(pyramid_padding(3840, 2160, 8), [3840, 2304]);
        assert_eq!(pyramid_padding(1, 1, 1), [2, 2]);
        assert_eq!(pyramid_padding(320, 240, 0), [320, 240]);
        // Every level keeps a cell over the last pixel when its mip chain halves by flooring.
        for (w, levels) in [(2160u32, 8u32), (241, 5), (7, 3), (1, 4)] {
            let padded = pyramid_padding(w, w, levels)[0];
            for level in 1..=levels {
                assert!((padded / 2) >> (level - 1) >= w.div_ceil(1 << level), "{w} at level {level}");
            }
        }
    }
}
