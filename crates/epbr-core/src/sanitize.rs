//! The input-sanitizing rule: what non-finite and out-of-range values become (every
//! replacement is counted by [`crate::scene::SanitizeReport`]).

/// Largest radiance kept: +Inf and values above become 1e30 (finite in f32 even after
/// the kernel's weighted sums and the composite's three terms).
pub const RADIANCE_MAX: f32 = 1e30;

/// Distances at or above this mean "escaped": the renderer's 1e9 convention.
pub const DISTANCE_ESCAPE: f32 = 1e9;

/// Sanitize a factor in [0, 1]: NaN → 0, ±Inf → clamp (+Inf → 1, −Inf → 0).
#[inline]
pub fn sanitize_unit(x: f32) -> f32 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(0.0, 1.0)
    }
}

/// Sanitize radiance: NaN and −Inf → 0, negatives → 0, +Inf and > 1e30 → 1e30.
#[inline]
pub fn sanitize_radiance(x: f32) -> f32 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(0.0, RADIANCE_MAX)
    }
}

/// Sanitize a distance: NaN → 0 (contact: no blur, the conservative choice), negatives →
/// 0, ≥ 1e9 or +Inf → +Inf (escaped).
#[inline]
pub fn sanitize_distance(x: f32) -> f32 {
    if x.is_nan() || x <= 0.0 {
        0.0
    } else if x >= DISTANCE_ESCAPE {
        f32::INFINITY
    } else {
        x
    }
}
