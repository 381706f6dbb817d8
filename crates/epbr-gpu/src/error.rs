//! Typed errors of the GPU pipeline.

/// What can go wrong on the GPU.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GpuError {
    /// No adapter could be found.
    #[error(
        "no GPU adapter found ({0}); for a CPU Vulkan driver install lavapipe: apt-get install -y mesa-vulkan-drivers"
    )]
    NoAdapter(String),
    /// The device could not be created.
    #[error("cannot create a device on {adapter}: {message}")]
    RequestDevice {
        /// Adapter name.
        adapter: String,
        /// What wgpu said.
        message: String,
    },
    /// A required feature is missing on the device.
    #[error("the device lacks the feature {0}")]
    MissingFeature(&'static str),
    /// A size exceeds the device's limits.
    #[error("{what} is {value}, more than the device's limit of {limit}")]
    LimitsExceeded {
        /// What was too large.
        what: &'static str,
        /// Its value.
        value: u64,
        /// The limit.
        limit: u64,
    },
    /// The device was lost or a GPU operation failed.
    #[error("device lost or GPU operation failed: {0}")]
    DeviceLost(String),
    /// A caller's texture cannot be used as given.
    #[error("texture '{name}': {reason}")]
    InvalidTexture {
        /// Which input or output.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A `Frame` field out of range (a non-finite or non-positive field of view, a
    /// negative or non-finite scene extent).
    #[error("invalid frame: {0}")]
    InvalidFrame(String),
    /// An input the plan needs was not given.
    #[error("missing input texture: {0}")]
    MissingInput(&'static str),
    /// A shader could not be reflected, or a pass binds what its shader does not declare
    /// (a defect of the pipeline, not of the input).
    #[error("shader binding: {0}")]
    Shader(String),
    /// The GPU could not allocate what a frame needs.
    #[error("the GPU is out of memory allocating {what} ({bytes} bytes): use a smaller image or f16 precision")]
    OutOfMemory {
        /// What was being allocated.
        what: &'static str,
        /// Bytes the compositor needed for it.
        bytes: u64,
    },
    /// wgpu rejected an operation (caught by an error scope instead of the device's
    /// uncaptured-error handler).
    #[error("GPU validation failed during {during}: {message}")]
    Validation {
        /// The compositor operation.
        during: &'static str,
        /// What wgpu said.
        message: String,
    },
    /// A core error (settings, input).
    #[error(transparent)]
    Core(#[from] epbr_core::Error),
}

/// Result with [`GpuError`].
pub type Result<T, E = GpuError> = std::result::Result<T, E>;

/// Run `f(state)` inside the device's out-of-memory and validation error scopes (wgpu keeps
/// them per thread): an allocation failure becomes [`GpuError::OutOfMemory`] of `during`,
/// holding `bytes(state)` read after `f`, and a validation error [`GpuError::Validation`],
/// instead of the uncaptured-error handler, which panics by default; else `f`'s result.
pub(crate) fn error_scoped<S, T>(
    device: &wgpu::Device,
    during: &'static str,
    state: &mut S,
    f: impl FnOnce(&mut S) -> Result<T>,
    bytes: impl FnOnce(&S) -> u64,
) -> Result<T> {
    let oom = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
    let validation = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let result = f(state);
    let validation = pollster::block_on(validation.pop());
    let oom = pollster::block_on(oom.pop());
    if oom.is_some() {
        return Err(GpuError::OutOfMemory { what: during, bytes: bytes(state) });
    }
    if let Some(e) = validation {
        return Err(GpuError::Validation { during, message: e.to_string() });
    }
    result
}
