//! `shaders/features.wgsl`: what the frame's pixels hold (`measure_features`), copied to a
//! readback buffer that maps when the caller submits the frame, and read at a later frame's
//! encode: the features the caller stated are checked one frame late, and later frames are
//! planned with what the pixels held.

use super::{FramePass, Module, PassDesc, PipelineKey, Recorder, Uniforms, Work};
use crate::error::Result;
use crate::frame::FeatureWarning;
use crate::shaders;
use epbr_core::plan::{MeasuredFeatures, SceneFeatures};
use epbr_core::Settings;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;

pub(crate) fn describe() -> PassDesc {
    PassDesc { entry: "measure_features", pass: None, module: Module::f32(shaders::FEATURES), constants: Vec::new() }
}

/// The counts buffer's size: five u32 (surface, sky, transparent, two roughness maxima),
/// rounded up to the map alignment.
const BYTES: u64 = 24;
/// Readbacks in flight at most (frames submitted but not yet read).
const RING: usize = 3;

const FREE: u8 = 0;
const IN_FLIGHT: u8 = 1;
const MAPPED: u8 = 2;
const FAILED: u8 = 3;

/// One frame's measurement on its way back.
struct Readback {
    buffer: wgpu::Buffer,
    state: Arc<AtomicU8>,
    /// The features the frame was planned with.
    used: SceneFeatures,
}

/// The measurement's buffers and what it has found.
pub(crate) struct FeatureCheck {
    counts: wgpu::Buffer,
    readbacks: Vec<Readback>,
    /// The last measurement read back.
    pub last: Option<MeasuredFeatures>,
    /// Every measurement read back, combined: later frames are planned with at least this.
    pub held: Option<MeasuredFeatures>,
    /// Frames found composited with understated features, oldest first.
    pub warnings: Vec<FeatureWarning>,
}

impl FeatureCheck {
    pub fn new(device: &wgpu::Device) -> Self {
        let counts = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("epbr measured features"),
            size: BYTES,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Self { counts, readbacks: Vec::new(), last: None, held: None, warnings: Vec::new() }
    }

    /// Read every measurement that has arrived (polling the device without waiting): each
    /// is compared with the features its frame was planned with, and joins `held`.
    pub fn collect(&mut self, device: &wgpu::Device, settings: &Settings) {
        if self.readbacks.iter().any(|r| r.state.load(Ordering::Acquire) == IN_FLIGHT) {
            let _ = device.poll(wgpu::PollType::Poll);
        }
        for r in &mut self.readbacks {
            match r.state.load(Ordering::Acquire) {
                MAPPED => {
                    let words: Option<Vec<u32>> = r
                        .buffer
                        .slice(..)
                        .get_mapped_range()
                        .ok()
                        .map(|view| bytemuck::cast_slice::<u8, u32>(&view).to_vec());
                    r.buffer.unmap();
                    r.state.store(FREE, Ordering::Release);
                    let Some(words) = words else { continue };
                    let m = MeasuredFeatures {
                        surface_pixels: u64::from(words[0]),
                        sky_pixels: u64::from(words[1]),
                        transparent_pixels: u64::from(words[2]),
                        max_roughness: f32::from_bits(words[3]),
                        max_transparent_roughness: f32::from_bits(words[4]),
                    };
                    let fields = m.understated(&r.used, settings);
                    if !fields.is_empty() {
                        self.warnings.push(FeatureWarning { fields });
                    }
                    self.held = Some(self.held.map_or(m, |h| h.union(&m)));
                    self.last = Some(m);
                }
                FAILED => r.state.store(FREE, Ordering::Release),
                _ => {}
            }
        }
    }

    /// Record the measurement of a frame planned with `used`. With `scratch` (an encoder
    /// that is never submitted: `Compositor::prepare`) only the dispatch is recorded.
    pub fn record(
        &mut self,
        rec: &mut Recorder,
        encoder: &mut wgpu::CommandEncoder,
        fp: &FramePass,
        used: SceneFeatures,
        scratch: bool,
    ) -> Result<()> {
        let free = self.readbacks.iter().position(|r| r.state.load(Ordering::Acquire) == FREE);
        if free.is_none() && self.readbacks.len() >= RING && !scratch {
            // Every readback is still on its way (frames not yet submitted or done): this
            // frame goes unmeasured.
            return Ok(());
        }
        encoder.clear_buffer(&self.counts, 0, None);
        let r =
            [("normal_tex", fp.inputs.normal), ("depth_tex", fp.inputs.depth), ("material_tex", fp.inputs.material)];
        let before = rec.dispatched.len();
        rec.record_with_buffers(
            encoder,
            PipelineKey::Features,
            Uniforms::Frame,
            &r,
            &[("measured", &self.counts)],
            Work::Grid(fp.size),
        )?;
        if scratch || rec.dispatched.len() == before {
            return Ok(());
        }
        let k = match free {
            Some(k) => k,
            None => {
                self.readbacks.push(Readback {
                    buffer: rec.device.create_buffer(&wgpu::BufferDescriptor {
                        label: Some("epbr measured features readback"),
                        size: BYTES,
                        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                        mapped_at_creation: false,
                    }),
                    state: Arc::new(AtomicU8::new(FREE)),
                    used,
                });
                self.readbacks.len() - 1
            }
        };
        let slot = &mut self.readbacks[k];
        slot.used = used;
        slot.state.store(IN_FLIGHT, Ordering::Release);
        encoder.copy_buffer_to_buffer(&self.counts, 0, &slot.buffer, 0, BYTES);
        let state = slot.state.clone();
        encoder.map_buffer_on_submit(&slot.buffer, wgpu::MapMode::Read, .., move |result| {
            state.store(if result.is_ok() { MAPPED } else { FAILED }, Ordering::Release);
        });
        Ok(())
    }
}
