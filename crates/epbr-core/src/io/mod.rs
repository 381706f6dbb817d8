//! Channel folders of EXR files (the canonical format of `../shared/scenes/*`), one
//! multi-layer EXR holding the same channels as layers, and image writers.
//!
//! Written files go to a temporary name in the target folder and are renamed into place,
//! so a failure never leaves a partial output behind.

use crate::camera::{Camera, DepthKind, IrradianceKind, NormalSpace};
use crate::error::{Error, Result};
use crate::scene::{ChannelOrigin, ChannelSource, Channels, LoadOptions, LoadedScene, Scene};
use glam::{Mat4, Vec3, Vec4};
use std::path::{Path, PathBuf};

mod blender;
mod camera_json;
mod exr_read;
mod folder;
#[cfg(feature = "gltf")]
pub mod gltf;
mod probe_files;
mod write;

pub use blender::*;
pub use camera_json::*;
pub use exr_read::*;
pub use folder::*;
pub use probe_files::*;
pub use write::*;

/// Accepted file stems (case-insensitive) for each channel, canonical name first.
pub const CHANNEL_ALIASES: &[(&str, &[&str])] = &[
    ("albedo", &["albedo", "basecolor", "base_color", "diffuse_color", "diffusecolor"]),
    ("normal", &["normal", "normals", "n", "shading_normal"]),
    ("depth", &["depth", "z", "distance", "d"]),
    ("roughness", &["roughness", "rough", "r"]),
    ("metallic", &["metallic", "metalness", "metal", "m"]),
    ("transparency", &["transparency", "transmission", "spec_trans", "t"]),
    ("irradiance", &["irradiance", "diffuse_irradiance", "e", "shading"]),
    ("mirror", &["mirror", "mirror_reflectance", "a_mr", "reflection"]),
    ("background", &["background", "a_bg", "background_radiance"]),
    ("mirror_distance", &["mirror_distance", "reflection_distance"]),
    ("background_distance", &["background_distance", "transmission_distance"]),
    ("radiance", &["radiance", "lit", "direct"]),
    ("emission", &["emission", "emit", "emissive"]),
    ("coverage", &["coverage", "alpha"]),
];

/// Aliases of a canonical channel name.
pub fn aliases(channel: &str) -> &'static [&'static str] {
    CHANNEL_ALIASES.iter().find(|(c, _)| *c == channel).map(|(_, a)| *a).unwrap_or(&[])
}
