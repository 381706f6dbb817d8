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

/// The tail pyramid's mean normals are stored as codes of 11, 11 and 10 bits in one word
/// (x, y, z; [`tail_normal_code`]): each component v ∈ [−1, 1] as ⌊v·h + h + ½⌋ with h
/// these half-ranges, so that 0 and ±1 are exact (an empty cell's zero stays zero).
pub const TAIL_NORMAL_HALF_STEPS: [u32; 3] = [1023, 1023, 511];

/// A tail cell's mean normal (each component in [−1, 1], clamped) as one word:
/// x in bits 21–31, y in 10–20, z in 0–9 (`normal_code` in tail.wgsl).
pub fn tail_normal_code(n: [f32; 3]) -> u32 {
    let q: [u32; 3] = std::array::from_fn(|k| {
        let h = TAIL_NORMAL_HALF_STEPS[k] as f32;
        (n[k].clamp(-1.0, 1.0) * h + h + 0.5).floor() as u32
    });
    (q[0] << 21) | (q[1] << 10) | q[2]
}

/// The mean normal a code stands for (`normal_of_code` in tail.wgsl).
pub fn tail_normal_of_code(code: u32) -> [f32; 3] {
    let q = [code >> 21, (code >> 10) & 2047, code & 1023];
    std::array::from_fn(|k| {
        let h = TAIL_NORMAL_HALF_STEPS[k] as f32;
        (q[k] as f32 - h) / h
    })
}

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

#[cfg(test)]
mod normal_code_tests {
    use super::*;

    #[test]
    fn normal_codes_keep_zero_and_unit_components_exact_and_round_to_the_nearest_step() {
        for n in [[0.0, 0.0, 0.0], [1.0, -1.0, 1.0], [-1.0, 1.0, -1.0]] {
            assert_eq!(tail_normal_of_code(tail_normal_code(n)), n);
        }
        let mut worst = [0.0f32; 3];
        for i in 0..=4000 {
            let v = -1.0 + i as f32 / 2000.0;
            let n = [v, -v * 0.7, v * 0.3];
            let back = tail_normal_of_code(tail_normal_code(n));
            for k in 0..3 {
                worst[k] = worst[k].max((back[k] - n[k]).abs());
            }
        }
        // Half a step: 1/(2·1023) for x and y, 1/(2·511) for z.
        assert!(worst[0] <= 0.5 / 1023.0 + 1e-6 && worst[1] <= 0.5 / 1023.0 + 1e-6, "{worst:?}");
        assert!(worst[2] <= 0.5 / 511.0 + 1e-6 && worst[2] > 0.4 / 511.0, "{worst:?}");
        // Out-of-range components clamp.
        assert_eq!(tail_normal_of_code(tail_normal_code([2.0, -3.0, f32::MAX])), [1.0, -1.0, 1.0]);
    }
}
