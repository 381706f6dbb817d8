//! A frame's radiance range and its pre-exposure: the power-of-two scale that puts the
//! brightest radiance input of a frame well inside f16's range before any layer is stored
//! in f16, undone on the way out (as engines pre-expose their lighting).
//!
//! Compositing is linear in every radiance input (irradiance, mirror, background,
//! radiance, emission, the probe, the environment), so scaling them all by `s` scales the
//! image by `s`. A power of two is exact in binary floating point: in f32 the scaled frame
//! rounds exactly as the unscaled one (outside f32's subnormals), so pre-exposure changes
//! what f16 layers can hold and nothing else.

use crate::plan::{Plan, SceneFeatures};
use crate::scene::Scene;
use crate::settings::Settings;
use glam::Vec3;

/// f16's largest finite value.
pub const F16_MAX: f32 = 65504.0;
/// f16's smallest normal value, 2⁻¹⁴: below it f16 loses relative precision (subnormals
/// step by 2⁻²⁴).
pub const F16_MIN_NORMAL: f32 = 6.103_515_6e-5;
/// Where pre-exposure puts the brightest radiance input: 2¹², so that the composite's sum
/// of its four terms (each at most the brightest input: every weight is ≤ 1) stays 4× below
/// [`F16_MAX`].
pub const PRE_EXPOSED_MAX: f32 = 4096.0;
/// The fraction of positive radiance values allowed below f16's normal range after
/// pre-exposure (they keep an absolute error of 2⁻²⁵ of the pre-exposed unit, ≤ 2⁻³⁷ of
/// the frame's brightest value).
pub const LOW_FRACTION: f64 = 0.01;
/// The widest range, brightest over [`RadianceRange::low`], that f16 layers hold at full
/// relative precision (2⁻¹¹) after pre-exposure: [`PRE_EXPOSED_MAX`] / [`F16_MIN_NORMAL`],
/// 2²⁶ ≈ 6.7·10⁷ (26 stops); a frame whose brightest value lands just above 2¹¹ keeps 25.
pub const F16_RANGE: f32 = PRE_EXPOSED_MAX / F16_MIN_NORMAL;

/// The span of a frame's radiance inputs.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct RadianceRange {
    /// The largest value of any channel of any radiance input (0 when all are black).
    pub max: f32,
    /// A robust low end: the lower edge of the octave holding the [`LOW_FRACTION`]
    /// quantile of the positive values (each texel's largest channel); 0 when none is
    /// positive.
    pub low: f32,
    /// Texels with a positive value, over all radiance inputs.
    pub positive: u64,
}

impl RadianceRange {
    /// The range of the radiance inputs compositing `scene` (whose features are
    /// `features`, [`SceneFeatures::of_scene`]) with `settings` reads: irradiance, mirror,
    /// radiance and emission; the background where anything reads it
    /// ([`SceneFeatures::background_read`]); the probe where the plan traces radiance
    /// through it ([`Plan::reads_probe`], [`Plan::trace_radiance`]); and the constant
    /// `settings.environment`. What nothing reads does not decide the pre-exposure or
    /// whether f16 layers hold the frame.
    pub fn of_scene(scene: &Scene, features: &SceneFeatures, settings: &Settings) -> Self {
        let c = &scene.channels;
        let plan = Plan::new(*features, &features.settings(settings));
        let background = c.background.as_ref().filter(|_| features.background_read());
        let mut acc = Accumulator::default();
        acc.add(&c.irradiance);
        for v in [c.mirror.as_ref(), background, c.radiance.as_ref(), c.emission.as_ref()].into_iter().flatten() {
            acc.add(v);
        }
        // A trace for travel distances alone reads the probe's distances, not its radiance.
        if let Some(p) = scene.probe.as_ref().filter(|_| plan.reads_probe && plan.trace_radiance) {
            acc.add(&p.radiance.texels);
        }
        acc.add(&[settings.environment]);
        acc.finish()
    }

    /// The range of a set of radiance images.
    pub fn of_images(images: &[&[Vec3]]) -> Self {
        let mut acc = Accumulator::default();
        for v in images {
            acc.add(v);
        }
        acc.finish()
    }

    /// The pre-exposure: the power of two `s` with `max·s` in (2¹¹, 2¹²]; 1 for a black
    /// frame. Kept within 2^±120 so that `s` and `1/s` are normal f32 values.
    pub fn pre_exposure(&self) -> f32 {
        if !(self.max > 0.0 && self.max.is_finite()) {
            return 1.0;
        }
        let k = (PRE_EXPOSED_MAX / self.max).log2().floor().clamp(-120.0, 120.0) as i32;
        let s = 2f32.powi(k);
        // log2 rounding: step down once if the brightest value lands above the target.
        if self.max * s > PRE_EXPOSED_MAX {
            s * 0.5
        } else {
            s
        }
    }

    /// Whether f16 layers hold the frame after pre-exposure: the low end stays in f16's
    /// normal range (the brightest value fits by construction).
    pub fn fits_f16(&self) -> bool {
        self.positive == 0 || self.low * self.pre_exposure() >= F16_MIN_NORMAL
    }

    /// The span in stops, log₂(max / low); 0 without positive values.
    pub fn stops(&self) -> f32 {
        if self.positive == 0 || self.low <= 0.0 {
            0.0
        } else {
            (self.max / self.low).log2()
        }
    }
}

/// Maximum and an octave histogram of positive texels (by f32 exponent).
struct Accumulator {
    max: f32,
    octaves: [u64; 256],
}

impl Default for Accumulator {
    fn default() -> Self {
        Self { max: 0.0, octaves: [0; 256] }
    }
}

impl Accumulator {
    fn add(&mut self, texels: &[Vec3]) {
        for t in texels {
            let m = t.max_element();
            if m > 0.0 && m.is_finite() {
                self.max = self.max.max(m);
                self.octaves[((m.to_bits() >> 23) & 0xff) as usize] += 1;
            }
        }
    }

    fn finish(self) -> RadianceRange {
        let positive: u64 = self.octaves.iter().sum();
        let mut low = 0.0;
        if positive > 0 {
            // The first octave at which the running count passes the quantile.
            let target = ((positive as f64 * LOW_FRACTION).floor() as u64).max(1);
            let mut seen = 0;
            for (e, n) in self.octaves.iter().enumerate() {
                seen += n;
                if seen >= target {
                    low = if e == 0 { 0.0 } else { f32::from_bits((e as u32) << 23) };
                    break;
                }
            }
        }
        RadianceRange { max: self.max, low, positive }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn range(values: &[f32]) -> RadianceRange {
        let v: Vec<Vec3> = values.iter().map(|x| Vec3::splat(*x)).collect();
        RadianceRange::of_images(&[&v])
    }

    #[test]
    fn what_compositing_does_not_read_does_not_decide_the_range() {
        use crate::camera::Camera;
        use crate::scene::Channels;
        let (w, h) = (4, 3);
        let camera = Camera::looking_down_z(w, h, 45.0);
        // Opaque surfaces everywhere, the mirror given: no pixel shows the background, and
        // the trace for the mirror's travel distances reads the probe's distances only.
        let mut c = Channels::uniform(w, h, Vec3::splat(0.5), 0.5, 2.0);
        c.background = Some(vec![Vec3::splat(1e9); w * h]);
        let probe = crate::synthetic::probe(16, 8);
        let probe_max = probe.radiance.texels.iter().map(|v| v.max_element()).fold(0.0, f32::max);
        assert!(probe_max > 2.0, "the probe is brighter than the channels ({probe_max})");
        let settings = Settings { environment: Vec3::ZERO, ..Settings::default() };
        let opaque = Scene::new(camera, c.clone()).0.with_probe(probe.clone());
        let r = RadianceRange::of_scene(&opaque, &SceneFeatures::of_scene(&opaque), &settings);
        assert_eq!(r.max, 1.0, "irradiance and mirror alone: {r:?}");
        assert!(r.fits_f16());
        // One transparent pixel shows the background: it is read, and it counts.
        let mut glass = c.clone();
        glass.transparency[5] = 1.0;
        let glass = Scene::new(camera, glass).0;
        let r = RadianceRange::of_scene(&glass, &SceneFeatures::of_scene(&glass), &settings);
        assert_eq!(r.max, 1e9);
        // Without the mirror the frame is traced, and the trace reads the probe.
        let mut traced = c;
        traced.mirror = None;
        let traced = Scene::new(camera, traced).0.with_probe(probe);
        let r = RadianceRange::of_scene(&traced, &SceneFeatures::of_scene(&traced), &settings);
        assert_eq!(r.max, probe_max);
    }

    #[test]
    fn pre_exposure_is_a_power_of_two_that_puts_the_maximum_just_below_the_target() {
        for max in [1e-30f32, 1e-10, 3e-8, 0.7, 1.0, 2048.0, 2049.0, 4096.0, 4097.0, 65504.0, 1e6, 1e10, 1e30] {
            let s = range(&[max]).pre_exposure();
            assert_eq!(s.to_bits() & 0x007f_ffff, 0, "{max}: {s} is not a power of two");
            let m = max * s;
            assert!(m > PRE_EXPOSED_MAX / 2.0 && m <= PRE_EXPOSED_MAX, "{max}: pre-exposed to {m}");
            assert!((1.0 / s).is_normal() && s.is_normal(), "{max}: {s}");
        }
        assert_eq!(range(&[0.0, 0.0]).pre_exposure(), 1.0);
        assert_eq!(range(&[]).pre_exposure(), 1.0);
        // The largest f32 still lands in range; beyond 2^±120 the scale stops.
        assert_eq!(range(&[f32::MAX]).pre_exposure(), 2f32.powi(-116));
        assert_eq!(range(&[1e-38]).pre_exposure(), 2f32.powi(120));
    }

    #[test]
    fn the_low_end_is_a_robust_quantile_and_decides_whether_f16_holds_the_frame() {
        // 1000 values at 1, one at 1e-20: the outlier is below the 1 % quantile.
        let mut v = vec![1.0f32; 1000];
        v.push(1e-20);
        let r = range(&v);
        assert_eq!((r.max, r.low, r.positive), (1.0, 1.0, 1001));
        assert!(r.fits_f16());
        // 5 % at 1e-9 of the maximum: beyond 2^26.
        let mut v = vec![1.0f32; 95];
        v.extend([1e-9; 5]);
        let r = range(&v);
        assert!(r.low <= 1e-9 && r.low > 0.5e-9, "{r:?}");
        assert!(!r.fits_f16(), "{r:?}");
        assert!(r.stops() > 29.0, "{r:?}");
        // 1e6 to 1e-1: 23 stops, held.
        let r = range(&[1e6, 1e-1, 1.0, 10.0]);
        assert!(r.fits_f16(), "{r:?}");
        // Zeros and non-finite values are ignored; all black fits.
        let r = range(&[0.0, f32::NAN, f32::INFINITY]);
        assert_eq!((r.max, r.positive), (0.0, 0));
        assert!(r.fits_f16());
        assert_eq!(r.stops(), 0.0);
    }

    #[test]
    fn a_frame_at_the_edge_of_the_f16_range_fits_and_one_octave_more_does_not() {
        // max·s = 2^12 exactly, low at 2^-14 after scaling: fits; half of it does not.
        let r = range(&[4096.0, F16_MIN_NORMAL]);
        assert_eq!(r.pre_exposure(), 1.0);
        assert!(r.fits_f16(), "{r:?}");
        let r = range(&[4096.0, F16_MIN_NORMAL * 0.5]);
        assert!(!r.fits_f16(), "{r:?}");
        assert!((F16_RANGE - 2f32.powi(26)).abs() < 1.0);
    }
}
