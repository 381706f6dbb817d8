//! epbr-core: the extended-PBR material model, its split-sum tables, the screen-space GGX
//! kernel and the CPU reference compositor. No GPU dependency.
//!
//! The composite (one pixel, camera-space vectors):
//!
//! ```text
//! I = (1−T)(1−M)·A·E·[B_d]  +  (A_lut·F0 + B_lut)·Conv(K, A_mr)
//!     + T·W_t·Conv(K_t, A_bg)·A,        F0 = mix(0.04, A, M)
//! ```

pub mod bsdf;
pub mod camera;
pub mod error;
pub mod exposure;
#[cfg(feature = "io")]
pub mod io;
pub mod lut;
pub mod sanitize;
pub mod scene;

pub use camera::Camera;
pub use error::{Error, Result};
pub use scene::{ChannelSource, Channels, LoadOptions, LoadedScene, Scene};
pub mod kernel;
#[cfg(feature = "gltf")]
pub mod lighting;
#[cfg(feature = "io")]
pub mod metrics;
pub mod plan;
pub mod probe;
pub mod pyramid;
#[cfg(feature = "gltf")]
pub mod raster;
pub mod reference;
#[cfg(feature = "gltf")]
pub mod render;
pub mod settings;

pub use settings::Settings;
pub mod stability;
pub mod synthetic;
