//! CPU twin of `shaders/features.wgsl`: `measure_features`, what a frame's pixels hold
//! (the part of [`SceneFeatures`](crate::plan::SceneFeatures) the pixels decide), against
//! which a compositor checks the features an engine stated.

use crate::plan::MeasuredFeatures;
use crate::scene::Channels;

/// The pass `measure_features`: surface, sky and transparent pixels and the largest
/// roughness of each kind, by the rule of [`MeasuredFeatures::of_channels`].
pub fn measure_features(c: &Channels) -> MeasuredFeatures {
    MeasuredFeatures::of_channels(c)
}
