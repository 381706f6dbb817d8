//! The multi-scale pyramids' sizes (the hole fill's, the tail's, the probe's) and the
//! layout of the tail's rings: sizing rules both backends follow.

/// Taps per ring of the tail.
pub const TAIL_TAPS: usize = 8;
/// Most rings of the tail (a lobe reaching 2¹² core radii is beyond any frame).
pub const TAIL_MAX_RINGS: usize = 24;
/// The ring whose remaining mass beyond it falls under this is the last (it takes that
/// mass too): 1 % of the lobe, so rings stop at ρ ≈ 10 (GGX) however wide the footprint.
pub const TAIL_LAST_MASS: f32 = 0.01;

/// With `Settings::tail_stride` > 1, a pixel whose coarse cells around it weigh less than
/// this in all (bilinear × plane × normal weights: none on its surface) gathers its own tail.
pub const TAIL_UPSAMPLE_MIN_WEIGHT: f32 = 0.01;

/// cos = sin of the angle between a ring's taps, 2π/8.
pub const RING_STEP: f32 = std::f32::consts::FRAC_1_SQRT_2;
/// (cos, sin) of half that angle: odd rings are turned by it.
pub const RING_HALF_STEP: (f32, f32) = (0.923_879_5, 0.382_683_43);

/// Number of pyramid levels above the image: log₂ of the padded extent, at most
/// ⌈log₂ max_radius_px⌉ + 1 (`Settings::max_radius_px`), at least 1. A fill at pixel q is only gathered by pixels
/// within a kernel radius of q, so the hidden surface's visible part lies within
/// `max_radius_px` of it: cells of twice that size bring in nothing a blur can use.
pub fn fill_levels(width: usize, height: usize, max_radius_px: f32) -> usize {
    let p = width.max(height).max(1).next_power_of_two();
    let reach = max_radius_px.max(1.0).log2().ceil() as usize + 1;
    (p.trailing_zeros() as usize).min(reach).max(1)
}

/// Number of pyramid levels above full resolution for a frame: `wanted` (`Settings::tail_levels`),
/// at most until one cell covers the padded frame.
pub fn tail_levels(width: usize, height: usize, wanted: u32) -> usize {
    let p = width.max(height).max(1).next_power_of_two();
    (wanted as usize).min((p.trailing_zeros() as usize).max(1))
}

/// Number of pyramid levels for a `width`×`height` probe: `wanted`, at most one per mip.
pub fn probe_levels(width: usize, height: usize, wanted: u32) -> usize {
    let mips = usize::BITS - width.max(height).max(1).leading_zeros();
    (wanted.max(1) as usize).min(mips as usize)
}
