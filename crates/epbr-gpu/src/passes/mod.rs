//! The GPU passes, one module per shader (`shaders/<shader>.wgsl`), each owning its
//! pipeline keys, the textures only it uses and its record functions. This module holds
//! what they share: the pipeline key table, the recorder that builds pipelines on first use
//! and dispatches them, and what every pass of one frame reads.

pub(crate) mod composite;
pub(crate) mod depth;
pub(crate) mod features;
pub(crate) mod footprint;
pub(crate) mod ggx_blur;
pub(crate) mod hole_fill;
pub(crate) mod probe;
pub(crate) mod ssrt;
pub(crate) mod tail;

use crate::error::{GpuError, Result};
use crate::frame::{FrameInputs, Precision};
use crate::reflect;
use crate::resources::FrameViews;
use crate::shaders::{self, StorageFormat};
use epbr_core::plan::Pass;
use epbr_core::Settings;
use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The most dispatches a frame times (two timestamps each).
pub(crate) const MAX_PASSES: u32 = 64;

/// One pipeline specialization: which pass module, with its variant switches.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum PipelineKey {
    Ssrt(ssrt::Key),
    Depth,
    Features,
    Footprint,
    HoleFill(hole_fill::Key),
    Blur(ggx_blur::Key),
    Tail(tail::Key),
    Composite(composite::Key),
    Probe(probe::Key),
}

/// The shader module a pipeline is built from: a pass file with its variants resolved.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Module {
    /// The pass's WGSL (`shaders::*`).
    pub pass: &'static str,
    /// Storage format of the layers it writes.
    pub storage: StorageFormat,
    /// Keep the `// #if LAYERS` blocks.
    pub layers: bool,
    /// f16 accumulators (`Precision::F16Arithmetic`).
    pub f16_accumulator: bool,
}

impl Module {
    /// A pass with f32 storage and no layer outputs.
    pub fn f32(pass: &'static str) -> Self {
        Self { pass, storage: StorageFormat::Rgba32Float, layers: false, f16_accumulator: false }
    }

    /// The full WGSL source.
    pub fn source(self) -> String {
        if self.f16_accumulator {
            shaders::source_f16_accumulator(self.pass, self.storage)
        } else {
            shaders::source(self.pass, self.storage, self.layers)
        }
    }
}

/// What a pipeline key stands for: the one table the passes fill in.
pub(crate) struct PassDesc {
    /// The WGSL entry point: also the dispatch's name and the timestamp's.
    pub entry: &'static str,
    /// The plan step this dispatch belongs to (`None`: the probe's import, recorded by
    /// `set_probe` and not planned per frame).
    pub pass: Option<Pass>,
    /// The shader module.
    pub module: Module,
    /// The WGSL override values of this specialization.
    pub constants: Vec<(&'static str, f64)>,
}

impl PipelineKey {
    /// The pass module's description of this key.
    pub fn describe(self) -> PassDesc {
        match self {
            PipelineKey::Ssrt(k) => k.describe(),
            PipelineKey::Depth => depth::describe(),
            PipelineKey::Features => features::describe(),
            PipelineKey::Footprint => footprint::describe(),
            PipelineKey::HoleFill(k) => k.describe(),
            PipelineKey::Blur(k) => k.describe(),
            PipelineKey::Tail(k) => k.describe(),
            PipelineKey::Composite(k) => k.describe(),
            PipelineKey::Probe(k) => k.describe(),
        }
    }
}

/// Build the pipeline `desc` describes from its module, with the bind-group layout naga
/// reflected from its entry point.
fn build(
    device: &wgpu::Device,
    cache: Option<&wgpu::PipelineCache>,
    (reflected, module): &(reflect::Reflected, wgpu::ShaderModule),
    desc: PassDesc,
) -> Result<Built> {
    let entry = desc.entry;
    let (pipeline, layout, bindings) =
        reflect::compute_pipeline(device, cache, (reflected, module), entry, &desc.constants)?;
    Ok(Built { pipeline, layout, bindings, entry, pass: desc.pass })
}

/// [`build`] on a worker thread, inside its own error scopes: what the device reports
/// becomes a typed error, as `Compositor::encode`'s scopes make it on the caller's thread.
fn scoped_build(
    device: &wgpu::Device,
    cache: Option<&wgpu::PipelineCache>,
    module: &(reflect::Reflected, wgpu::ShaderModule),
    desc: PassDesc,
) -> Result<Built> {
    crate::error::error_scoped(device, "pipelines", &mut (), |_| build(device, cache, module, desc), |_| 0)
}

/// Bytes per texel of `format` (a depth format's depth aspect).
pub(crate) fn texel_bytes(format: wgpu::TextureFormat) -> u64 {
    let size = format.block_copy_size(None).or_else(|| format.block_copy_size(Some(wgpu::TextureAspect::DepthOnly)));
    u64::from(size.unwrap_or(4))
}

/// A WGSL boolean override value.
pub(crate) fn flag(v: bool) -> f64 {
    f64::from(u8::from(v))
}

/// The WGSL `KERNEL_SHAPE` override value of a kernel profile (`shared/kernel.wgsl`).
pub(crate) fn kernel_shape(shape: epbr_core::settings::KernelShape) -> f64 {
    match shape {
        epbr_core::settings::KernelShape::Gaussian => 0.0,
        _ => 1.0,
    }
}

/// The largest value a pass stores into a layer of `storage` (WGSL override `STORE_MAX`):
/// f16's largest finite for f16 layers, else f32's (no clamp, as the CPU reference).
pub(crate) fn store_max(storage: StorageFormat) -> f64 {
    match storage {
        StorageFormat::Rgba16Float => f64::from(epbr_core::exposure::F16_MAX),
        StorageFormat::Rgba32Float => f64::from(f32::MAX),
    }
}

/// A built pipeline with the bind-group layout reflected from its entry point.
struct Built {
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    bindings: reflect::EntryBindings,
    /// The key's entry point and plan step (from its [`PassDesc`]).
    entry: &'static str,
    pass: Option<Pass>,
}

/// Which uniform block a pass reads.
#[derive(Clone, Copy)]
pub(crate) enum Uniforms {
    /// The frame's parameters.
    Frame,
    /// The probe's (`set_probe`).
    Probe,
}

/// The GPU work size of a pass (one invocation per texel of a `width × height` target).
#[derive(Clone, Copy)]
pub(crate) struct Size(pub u32, pub u32);

/// How many invocations a dispatch runs.
#[derive(Clone, Copy)]
pub(crate) enum Work<'a> {
    /// One per texel of a `width × height` target, in workgroups of the entry point's
    /// `@workgroup_size`.
    Grid(Size),
    /// The workgroup counts an earlier pass wrote into the buffer (three `u32` at offset
    /// 0): how many run is decided on the GPU, so the traffic model counts no invocations.
    Indirect(&'a wgpu::Buffer),
}

/// Per-pass GPU timestamps.
pub(crate) struct Timestamps {
    pub query_set: wgpu::QuerySet,
    pub resolve: wgpu::Buffer,
    pub readback: wgpu::Buffer,
    pub period_ns: f32,
}

impl Timestamps {
    /// Query slots for [`MAX_PASSES`] passes, where the device has `TIMESTAMP_QUERY`.
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue) -> Option<Self> {
        device.features().contains(wgpu::Features::TIMESTAMP_QUERY).then(|| {
            let count = MAX_PASSES * 2;
            let buffer = |label, usage| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size: count as u64 * 8,
                    usage,
                    mapped_at_creation: false,
                })
            };
            Timestamps {
                query_set: device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("epbr pass timestamps"),
                    ty: wgpu::QueryType::Timestamp,
                    count,
                }),
                resolve: buffer(
                    "epbr timestamp resolve",
                    wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                ),
                readback: buffer(
                    "epbr timestamp readback",
                    wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                ),
                period_ns: queue.get_timestamp_period(),
            }
        })
    }
}

/// Builds pipelines on first use and records dispatches, keeping the list of what it
/// dispatched (names, plan steps) and, where the device has them, timestamps.
pub(crate) struct Recorder {
    pub(crate) device: wgpu::Device,
    pipelines: HashMap<PipelineKey, Built>,
    /// The frame's uniform block.
    pub params: wgpu::Buffer,
    /// The probe's uniform block.
    pub probe_params: wgpu::Buffer,
    nearest: wgpu::Sampler,
    /// `None` while the probe is recorded (`set_probe` passes are not timed: `encode`
    /// reuses the query slots).
    pub timestamps: Option<Timestamps>,
    /// Entry points dispatched since the last `clear`.
    pub dispatched: Vec<&'static str>,
    /// Their plan steps.
    pub dispatched_passes: Vec<Option<Pass>>,
    /// What each moved (the compulsory-traffic model of [`crate::PassTraffic`]).
    pub traffic: Vec<crate::PassTraffic>,
    /// Record only this many dispatches a frame (`Compositor::set_dispatch_limit`).
    pub dispatch_limit: Option<usize>,
    /// Pipelines are built through it (`Compositor::set_pipeline_cache`).
    pub cache: Option<wgpu::PipelineCache>,
    /// Each module source parsed, validated and made a shader module once.
    modules: HashMap<String, (reflect::Reflected, wgpu::ShaderModule)>,
    /// While `Some`, recording only lists the pipelines it would use (`Compositor::encode`
    /// walks a new plan so to build them together, [`Recorder::build_all`]).
    pub pending: Option<Vec<PipelineKey>>,
}

impl Recorder {
    /// A recorder with no pipelines built yet.
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue, params_size: u64) -> Self {
        let uniform = |label| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: params_size,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        Self {
            device: device.clone(),
            pipelines: HashMap::new(),
            params: uniform("epbr params"),
            probe_params: uniform("epbr probe params"),
            nearest: device.create_sampler(&wgpu::SamplerDescriptor {
                label: Some("epbr probe cube sampler"),
                ..Default::default()
            }),
            timestamps: Timestamps::new(device, queue),
            dispatched: Vec::new(),
            dispatched_passes: Vec::new(),
            traffic: Vec::new(),
            dispatch_limit: None,
            cache: None,
            modules: HashMap::new(),
            pending: None,
        }
    }

    /// Number of pipelines built so far.
    pub fn pipelines_built(&self) -> usize {
        self.pipelines.len()
    }

    /// Forget what was dispatched (a new frame or probe).
    pub fn clear(&mut self) {
        self.dispatched.clear();
        self.dispatched_passes.clear();
        self.traffic.clear();
    }

    /// The pipeline of `key`, built on first use with the bind-group layout that naga
    /// reflects from its entry point.
    fn pipeline(&mut self, key: PipelineKey) -> Result<&Built> {
        if !self.pipelines.contains_key(&key) {
            let desc = key.describe();
            let src = self.module(&desc)?;
            let built = build(&self.device, self.cache.as_ref(), &self.modules[&src], desc)?;
            self.pipelines.insert(key, built);
        }
        Ok(&self.pipelines[&key])
    }

    /// The source of `desc`'s module, parsed, validated and made a shader module once and
    /// shared by its entry points.
    fn module(&mut self, desc: &PassDesc) -> Result<String> {
        let src = desc.module.source();
        if !self.modules.contains_key(&src) {
            let entry = desc.entry;
            let reflected = reflect::Reflected::new(&src).map_err(|e| GpuError::Shader(format!("{entry}: {e}")))?;
            let module = self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(entry),
                source: wgpu::ShaderSource::Wgsl(src.as_str().into()),
            });
            self.modules.insert(src.clone(), (reflected, module));
        }
        Ok(src)
    }

    /// Build the pipelines of `keys` not built yet, on as many threads as there are cores
    /// (at most one per pipeline): creating a pipeline is CPU work in naga and the driver,
    /// which a first frame would otherwise wait for one pipeline after another. Each thread
    /// captures its own errors (error scopes are per thread).
    pub fn build_all(&mut self, keys: &[PipelineKey]) -> Result<()> {
        let mut jobs: Vec<(PipelineKey, String)> = Vec::new();
        for &key in keys {
            if !self.pipelines.contains_key(&key) && !jobs.iter().any(|j| j.0 == key) {
                let src = self.module(&key.describe())?;
                jobs.push((key, src));
            }
        }
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(jobs.len());
        let (device, cache, modules) = (&self.device, self.cache.as_ref(), &self.modules);
        // Each job is taken once, by whichever thread comes to it.
        let next = AtomicUsize::new(0);
        let work = || {
            let mut built = Vec::new();
            while let Some((key, src)) = jobs.get(next.fetch_add(1, Ordering::Relaxed)) {
                built.push((*key, scoped_build(device, cache, &modules[src], key.describe())));
            }
            built
        };
        let built: Vec<(PipelineKey, Result<Built>)> = if threads <= 1 {
            work()
        } else {
            std::thread::scope(|scope| {
                let workers: Vec<_> = (0..threads).map(|_| scope.spawn(work)).collect();
                workers.into_iter().flat_map(|w| w.join().unwrap_or_default()).collect()
            })
        };
        if built.len() < jobs.len() {
            return Err(GpuError::Shader("a pipeline-building thread panicked".into()));
        }
        for (key, result) in built {
            self.pipelines.insert(key, result?);
        }
        Ok(())
    }

    /// Record one pass: the pipeline of `key`, its bindings by WGSL name (uniform blocks
    /// and samplers are bound implicitly), one invocation per texel of `size`. A name the
    /// module does not declare, or a binding the entry point uses and `resources` lacks,
    /// is an error (a defect of the pass table, caught by the dispatch tests).
    pub fn record(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        key: PipelineKey,
        uniforms: Uniforms,
        resources: &[(&str, &wgpu::TextureView)],
        size: Size,
    ) -> Result<()> {
        self.record_with_buffers(encoder, key, uniforms, resources, &[], Work::Grid(size))
    }

    /// [`Recorder::record`] with storage buffers bound by WGSL name too.
    pub fn record_with_buffers(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        key: PipelineKey,
        uniforms: Uniforms,
        resources: &[(&str, &wgpu::TextureView)],
        buffers: &[(&str, &wgpu::Buffer)],
        work: Work,
    ) -> Result<()> {
        if self.dispatch_limit.is_some_and(|limit| self.dispatched.len() >= limit) {
            return Ok(());
        }
        if let Some(pending) = self.pending.as_mut() {
            pending.push(key);
            return Ok(());
        }
        self.pipeline(key)?;
        let built = &self.pipelines[&key];
        let entry = built.entry;
        let names = resources.iter().map(|(n, _)| *n).chain(buffers.iter().map(|(n, _)| *n));
        if let Some(name) = names.into_iter().find(|n| !built.bindings.declared.iter().any(|d| d == n)) {
            return Err(GpuError::Shader(format!("{entry}: the module declares no binding `{name}`")));
        }
        let buffer = match uniforms {
            Uniforms::Frame => &self.params,
            Uniforms::Probe => &self.probe_params,
        };
        let mut entries = Vec::with_capacity(built.bindings.used.len());
        let invocations = match work {
            Work::Grid(Size(w, h)) => u64::from(w) * u64::from(h),
            Work::Indirect(_) => 0,
        };
        let (mut bytes_read, mut bytes_written) = (0u64, 0u64);
        for b in &built.bindings.used {
            match b.kind {
                reflect::BindingKind::Texture { .. } | reflect::BindingKind::StorageTexture { .. } => {
                    if let Some((_, v)) = resources.iter().find(|(n, _)| *n == b.name) {
                        let bytes = invocations * texel_bytes(v.texture().format());
                        if matches!(b.kind, reflect::BindingKind::StorageTexture { .. }) {
                            bytes_written += bytes;
                        } else {
                            bytes_read += bytes;
                        }
                    }
                }
                reflect::BindingKind::StorageBuffer { read_only } => {
                    if let Some((_, buf)) = buffers.iter().find(|(n, _)| *n == b.name) {
                        bytes_read += buf.size();
                        if !read_only {
                            bytes_written += buf.size();
                        }
                    }
                }
                reflect::BindingKind::Uniform { .. } | reflect::BindingKind::Sampler => {}
            }
        }
        for b in &built.bindings.used {
            let resource = match b.kind {
                reflect::BindingKind::Uniform { .. } => buffer.as_entire_binding(),
                reflect::BindingKind::Sampler => wgpu::BindingResource::Sampler(&self.nearest),
                reflect::BindingKind::StorageBuffer { .. } => match buffers.iter().find(|(n, _)| *n == b.name) {
                    Some((_, buf)) => buf.as_entire_binding(),
                    None => return Err(GpuError::Shader(format!("{entry}: nothing bound to `{}`", b.name))),
                },
                reflect::BindingKind::Texture { .. } | reflect::BindingKind::StorageTexture { .. } => {
                    match resources.iter().find(|(n, _)| *n == b.name) {
                        Some((_, v)) => wgpu::BindingResource::TextureView(v),
                        None => return Err(GpuError::Shader(format!("{entry}: nothing bound to `{}`", b.name))),
                    }
                }
            };
            entries.push(wgpu::BindGroupEntry { binding: b.binding, resource });
        }
        let group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(entry),
            layout: &built.layout,
            entries: &entries,
        });
        let index = self.dispatched.len() as u32;
        let timestamp_writes =
            self.timestamps.as_ref().filter(|_| index < MAX_PASSES).map(|t| wgpu::ComputePassTimestampWrites {
                query_set: &t.query_set,
                beginning_of_pass_write_index: Some(2 * index),
                end_of_pass_write_index: Some(2 * index + 1),
            });
        let mut pass =
            encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(entry), timestamp_writes });
        pass.set_pipeline(&built.pipeline);
        pass.set_bind_group(0, &group, &[]);
        match work {
            Work::Grid(Size(w, h)) => {
                let [x, y, _] = built.bindings.workgroup_size;
                pass.dispatch_workgroups(w.div_ceil(x.max(1)), h.div_ceil(y.max(1)), 1)
            }
            Work::Indirect(args) => pass.dispatch_workgroups_indirect(args, 0),
        }
        drop(pass);
        self.dispatched.push(entry);
        self.dispatched_passes.push(built.pass);
        self.traffic.push(crate::PassTraffic { pass: entry, invocations, bytes_read, bytes_written });
        Ok(())
    }
}

/// Where the mirror layer that the next pass reads is.
#[derive(Clone)]
pub(crate) enum MirrorAt {
    /// The caller's `mirror` texture.
    Input,
    /// The traced mirror.
    Traced,
    /// The mirror gathered for the next bounce.
    BounceNext(wgpu::TextureView),
    /// Blurred (with or without its tail) into `FrameViews::layers[k]`.
    Layer(usize),
}

/// Where the background layer that the next pass reads is.
#[derive(Clone, Copy, PartialEq)]
pub(crate) enum BackgroundAt {
    /// Unblurred: the given background, else the radiance, else the environment.
    Source,
    /// Blurred (with or without its tail) into `FrameViews::layers[k]`.
    Layer(usize),
}

/// What every pass of one frame reads.
pub(crate) struct FramePass<'a> {
    pub inputs: &'a FrameInputs<'a>,
    pub fv: &'a FrameViews,
    pub size: Size,
    pub flags: u32,
    pub settings: &'a Settings,
    pub precision: Precision,
    /// The normal's alpha holds the distances (`Frame::depth_in_normal_w`, not with a
    /// hardware depth buffer).
    pub depth_in_normal: bool,
    /// The mirror blur keeps its square-root means for the composite's robust fill.
    pub robust_fill: bool,
    /// The split-sum table.
    pub lut: wgpu::TextureView,
    /// Burley's diffuse table.
    pub burley: wgpu::TextureView,
}

impl<'a> FramePass<'a> {
    /// The mirror layer at `at`.
    pub fn mirror<'b>(&'b self, at: &'b MirrorAt) -> &'b wgpu::TextureView {
        match at {
            MirrorAt::Input => self.inputs.mirror.unwrap_or(&self.fv.dummy),
            MirrorAt::Traced => &self.fv.traced,
            MirrorAt::BounceNext(v) => v,
            MirrorAt::Layer(k) => &self.fv.layers[*k],
        }
    }

    /// The background layer at `at`.
    pub fn background(&self, at: BackgroundAt) -> &'a wgpu::TextureView {
        match at {
            BackgroundAt::Source => self
                .inputs
                .background
                .or(self.inputs.radiance)
                .or(self.fv.environment.as_ref())
                .unwrap_or(&self.fv.dummy),
            BackgroundAt::Layer(k) => &self.fv.layers[k],
        }
    }

    /// Only the mirror layer counts off-image taps as missing coverage (as the reference).
    pub fn edges_missing(&self, bilateral: bool) -> bool {
        bilateral && self.settings.coverage_edges
    }
}
