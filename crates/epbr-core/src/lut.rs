//! Split-sum tables over (n·v, roughness), generated deterministically and cached.
//!
//! * Reflection (A, B): the GGX directional albedo with Schlick Fresnel factors as
//!   ∫ f_s (n·l) dl = A·F0 + B, with A = ∫ (1−F_w)·D·G/(4 n·v), B = ∫ F_w·D·G/(4 n·v),
//!   F_w = (1 − v·h)⁵ (the split-sum of Karis 2013).
//! * Thin transmission W_t: the directional transmittance of the mirrored lobe,
//!   W_t = ∫ T_slab(F(v·h))·D·G/(4 n·v) dl over the far hemisphere, for both slab models
//!   of [`ThinSlab`]. The paper's summary prints (A·F0+B) there, which is the
//!   *reflectance* (≈ 0.04 at normal incidence): it would turn clear glass black.
//! * Dielectric reflectance with the exact Fresnel: ∫ F_η(v·h)·D·G/(4 n·v) dl at η = 1.5
//!   ([`crate::bsdf::fresnel_dielectric`]), the specular weight of dielectrics with
//!   [`crate::settings::Fresnel::Exact`] (A·0.04 + B is its Schlick reading).
//! * Burley diffuse albedo: ∫ f_Burley/(A/π)·(n·l)/π dl, so that under uniform light the
//!   Burley diffuse is A·E·table; 1 everywhere for Lambert.
//!
//! Samples are VNDF-distributed (Heitz 2018) over a Hammersley set, so the estimator is
//! W·G(v,l)/G₁,exact(v): low variance even at roughness 1 and grazing view.
//!
//! Grid: `size` points per axis on [0, 1] inclusive (node k at k/(size−1)); lookups are
//! bilinear; n·v at node 0 is evaluated at [`COS_MIN`].

use crate::bsdf::{
    alpha_from_roughness, diffuse_factor, f0_from_metallic, fresnel_dielectric, fresnel_schlick_scalar, hammersley,
    sample_cosine_hemisphere, sample_ggx_vndf, schlick_weight, smith_g1_ggx, DiffuseModel, Masking, ThinSlab, COS_MIN,
    DIELECTRIC_ETA, DIELECTRIC_F0,
};
use crate::settings::Fresnel;
use glam::Vec3;
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

/// f32 channels per entry in [`SplitSumLut::to_bytes`]' layout: [`LutEntry`]'s fields.
const CHANNELS: usize = 6;

/// [`SplitSumLut::committed`]'s bytes: the default settings' table.
const COMMITTED_TABLE: &[u8] = include_bytes!("../../../assets/lut/split_sum_32x1024_smith_ggx.f32le");

/// Table resolution and quadrature.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct LutSettings {
    /// Grid points per axis (n·v and roughness). Range 2–256; default 32. Cost: none for
    /// the default settings (their table is committed), else size² × samples BSDF
    /// evaluations once per process (32² × 1024: about 100 ms of CPU time).
    pub size: u32,
    /// Quadrature samples per grid point. Range 16–65536; default 1024. Error ~ 1/samples
    /// (low-discrepancy): 1024 keeps entries within 1e-3 of exact quadrature.
    pub samples: u32,
    /// Masking-shadowing function integrated into the tables. Default exact Smith-GGX.
    pub masking: Masking,
}

impl Default for LutSettings {
    fn default() -> Self {
        Self { size: 32, samples: 1024, masking: Masking::SmithGgx }
    }
}

/// One table entry's channels.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LutEntry {
    /// Scale of F0 in the directional albedo.
    pub a: f32,
    /// Bias of the directional albedo.
    pub b: f32,
    /// Thin-slab transmittance, two interfaces.
    pub transmit_two: f32,
    /// Thin-slab transmittance, single interface.
    pub transmit_single: f32,
    /// Burley diffuse directional albedo (relative to Lambert).
    pub burley: f32,
    /// Dielectric directional albedo with the exact Fresnel at η = 1.5.
    pub dielectric: f32,
}

impl LutEntry {
    /// The specular weight (directional albedo) of a dielectric: A·0.04 + B with Schlick,
    /// the table's exact-Fresnel channel with [`Fresnel::Exact`].
    #[inline]
    pub fn dielectric_reflectance(&self, fresnel: Fresnel) -> f32 {
        match fresnel {
            Fresnel::Exact => self.dielectric,
            _ => self.a * DIELECTRIC_F0 + self.b,
        }
    }

    /// The specular weight of the metallic workflow, A·F0 + B with F0 = mix(0.04, albedo,
    /// metallic); with [`Fresnel::Exact`] the dielectric's share (1 − metallic) takes the
    /// exact-Fresnel channel instead of A·0.04 + B (metals keep Schlick's F0 = albedo).
    /// Mirrors `specular_weight` in lut.wgsl.
    #[inline]
    pub fn specular_weight(&self, albedo: Vec3, metallic: f32, fresnel: Fresnel) -> Vec3 {
        let m = metallic.clamp(0.0, 1.0);
        let schlick = f0_from_metallic(albedo, m) * self.a + Vec3::splat(self.b);
        let correction = self.dielectric_reflectance(fresnel) - self.dielectric_reflectance(Fresnel::Schlick);
        schlick + Vec3::splat(correction * (1.0 - m))
    }
}

/// The split-sum tables.
#[derive(Clone, Debug)]
pub struct SplitSumLut {
    /// Resolution and quadrature used.
    pub settings: LutSettings,
    /// Row-major entries: index = roughness_index · size + nv_index.
    pub entries: Vec<LutEntry>,
}

/// Integrate one grid entry (n·v, roughness) with `samples` Hammersley points.
pub fn integrate_entry(n_dot_v: f32, roughness: f32, samples: u32, masking: Masking) -> LutEntry {
    let nv = n_dot_v.clamp(COS_MIN, 1.0);
    let alpha = alpha_from_roughness(roughness);
    let v = Vec3::new((1.0 - nv * nv).max(0.0).sqrt(), 0.0, nv);
    let g1v = smith_g1_ggx(nv, alpha);
    let (mut a, mut b, mut t2, mut t1, mut burley, mut dielectric) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for i in 0..samples {
        let u = hammersley(i, samples);
        let h = sample_ggx_vndf(v, alpha, u);
        let vh = v.dot(h);
        let l = 2.0 * vh * h - v;
        if l.z > 0.0 && vh > 0.0 {
            // Estimator of ∫ D G /(4 nv) dl with VNDF pdf: G(v,l)/G1(v).
            let w = (masking.g(nv, l.z, alpha) / g1v) as f64;
            let fw = schlick_weight(vh) as f64;
            a += (1.0 - fw) * w;
            b += fw * w;
            dielectric += fresnel_dielectric(vh, DIELECTRIC_ETA) as f64 * w;
            // The transmitted direction is l mirrored through the surface: same weights.
            let r = fresnel_schlick_scalar(DIELECTRIC_F0, vh);
            t2 += ThinSlab::TwoInterfaces.transmittance(r) as f64 * w;
            t1 += ThinSlab::SingleInterface.transmittance(r) as f64 * w;
        }
        let ld = sample_cosine_hemisphere(u);
        let hd = (v + ld).normalize_or(Vec3::Z);
        burley += diffuse_factor(DiffuseModel::Burley, nv, ld.z, ld.dot(hd), roughness) as f64;
    }
    let n = samples as f64;
    LutEntry {
        a: (a / n) as f32,
        b: (b / n) as f32,
        transmit_two: (t2 / n) as f32,
        transmit_single: (t1 / n) as f32,
        burley: (burley / n) as f32,
        dielectric: (dielectric / n) as f32,
    }
}

impl SplitSumLut {
    /// Generate the tables (parallel over entries). Deterministic for given settings.
    pub fn generate(settings: LutSettings) -> Self {
        let size = settings.size.clamp(2, 256);
        let samples = settings.samples.clamp(16, 65536);
        let entries = (0..size * size)
            .into_par_iter()
            .map(|k| {
                let nv = (k % size) as f32 / (size - 1) as f32;
                let r = (k / size) as f32 / (size - 1) as f32;
                integrate_entry(nv, r, samples, settings.masking)
            })
            .collect();
        Self { settings: LutSettings { size, samples, masking: settings.masking }, entries }
    }

    /// The process-wide cached table for `settings`: the committed table for the default
    /// settings ([`SplitSumLut::committed`]), else generated on first use.
    pub fn cached(settings: LutSettings) -> Arc<SplitSumLut> {
        static CACHE: OnceLock<Mutex<HashMap<LutSettings, Arc<SplitSumLut>>>> = OnceLock::new();
        let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
        let mut map = match cache.lock() {
            Ok(m) => m,
            Err(poisoned) => poisoned.into_inner(),
        };
        map.entry(settings)
            .or_insert_with(|| {
                Arc::new(
                    Self::committed()
                        .filter(|lut| lut.settings == settings)
                        .unwrap_or_else(|| Self::generate(settings)),
                )
            })
            .clone()
    }

    /// The default settings' table as [`SplitSumLut::generate`] makes it, committed in
    /// `assets/lut/` so that no process integrates it (about 100 ms of CPU time): the test
    /// `committed_table_is_what_generate_makes` checks it, and `EPBR_BLESS=1 cargo test
    /// --release -p epbr-core --lib committed_table` rewrites it. `None` if the file does not
    /// hold a whole table.
    pub fn committed() -> Option<Self> {
        Self::from_bytes(LutSettings::default(), COMMITTED_TABLE)
    }

    /// The entries as little-endian f32, six per entry in [`LutEntry`]'s field order.
    pub fn to_bytes(&self) -> Vec<u8> {
        self.entries
            .iter()
            .flat_map(|e| [e.a, e.b, e.transmit_two, e.transmit_single, e.burley, e.dielectric])
            .flat_map(f32::to_le_bytes)
            .collect()
    }

    /// The table of `settings` from [`SplitSumLut::to_bytes`]'s layout; `None` unless
    /// `bytes` holds exactly size² entries.
    pub fn from_bytes(settings: LutSettings, bytes: &[u8]) -> Option<Self> {
        let count = (settings.size as usize).pow(2);
        if settings.size != settings.size.clamp(2, 256) || bytes.len() != count * 4 * CHANNELS {
            return None;
        }
        let float = |k: usize| f32::from_le_bytes([bytes[4 * k], bytes[4 * k + 1], bytes[4 * k + 2], bytes[4 * k + 3]]);
        let entries = (0..count)
            .map(|i| LutEntry {
                a: float(CHANNELS * i),
                b: float(CHANNELS * i + 1),
                transmit_two: float(CHANNELS * i + 2),
                transmit_single: float(CHANNELS * i + 3),
                burley: float(CHANNELS * i + 4),
                dielectric: float(CHANNELS * i + 5),
            })
            .collect();
        Some(Self { settings, entries })
    }

    /// Bilinear lookup at (n·v, roughness), both clamped to [0, 1]; NaN reads as 0.
    pub fn sample(&self, n_dot_v: f32, roughness: f32) -> LutEntry {
        let size = self.settings.size as usize;
        let coord = |x: f32| {
            let x = if x.is_nan() { 0.0 } else { x.clamp(0.0, 1.0) };
            let f = x * (size - 1) as f32;
            let i = (f.floor() as usize).min(size - 2);
            (i, f - i as f32)
        };
        let (i, fx) = coord(n_dot_v);
        let (j, fy) = coord(roughness);
        let e = |ii: usize, jj: usize| self.entries[jj * size + ii];
        let lerp = |p: LutEntry, q: LutEntry, t: f32| LutEntry {
            a: p.a + (q.a - p.a) * t,
            b: p.b + (q.b - p.b) * t,
            transmit_two: p.transmit_two + (q.transmit_two - p.transmit_two) * t,
            transmit_single: p.transmit_single + (q.transmit_single - p.transmit_single) * t,
            burley: p.burley + (q.burley - p.burley) * t,
            dielectric: p.dielectric + (q.dielectric - p.dielectric) * t,
        };
        lerp(lerp(e(i, j), e(i + 1, j), fx), lerp(e(i, j + 1), e(i + 1, j + 1), fx), fy)
    }

    /// Thin-slab transmittance W_t for the chosen slab model.
    pub fn transmittance(&self, n_dot_v: f32, roughness: f32, slab: ThinSlab) -> f32 {
        let e = self.sample(n_dot_v, roughness);
        match slab {
            ThinSlab::TwoInterfaces => e.transmit_two,
            ThinSlab::SingleInterface => e.transmit_single,
        }
    }

    /// The table as RGBA f32 texels (A, B, W_t two-interface, W_t single) and RG f32 texels
    /// (Burley, exact-Fresnel dielectric), row-major by roughness: the layout the GPU uploads.
    pub fn texels(&self) -> (Vec<[f32; 4]>, Vec<[f32; 2]>) {
        (
            self.entries.iter().map(|e| [e.a, e.b, e.transmit_two, e.transmit_single]).collect(),
            self.entries.iter().map(|e| [e.burley, e.dielectric]).collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bsdf::{specular_brdf, thin_transmission_btdf};
    use std::f64::consts::PI;

    /// Independent quadrature: midpoint rule over (θ, φ) of the BSDF itself.
    fn brute_force(nv: f32, roughness: f32, f0: f32, transmit: bool, masking: Masking) -> f64 {
        brute_force_with(nv, roughness, f0, transmit, masking, false)
    }

    /// [`brute_force`], with `exact` the reflection weighted by the exact dielectric
    /// Fresnel at η = 1.5 instead of Schlick's (F0 = 1 leaves D·G/(4 n·v n·l)).
    fn brute_force_with(nv: f32, roughness: f32, f0: f32, transmit: bool, masking: Masking, exact: bool) -> f64 {
        let alpha = alpha_from_roughness(roughness);
        let v = Vec3::new((1.0 - nv * nv).sqrt(), 0.0, nv);
        // Substitute θ = (π/2)·s² to resolve the narrow lobes near the mirror direction.
        let (nt, np) = (1200, 720);
        let mut sum = 0.0f64;
        for i in 0..nt {
            let s = (i as f64 + 0.5) / nt as f64;
            let th = PI / 2.0 * s * s;
            let dth = PI * s / nt as f64;
            for j in 0..np {
                let ph = (j as f64 + 0.5) / np as f64 * 2.0 * PI;
                let dph = 2.0 * PI / np as f64;
                let mut l = Vec3::new((th.sin() * ph.cos()) as f32, (th.sin() * ph.sin()) as f32, th.cos() as f32);
                let f = if transmit {
                    l.z = -l.z;
                    thin_transmission_btdf(Vec3::Z, v, l, alpha, ThinSlab::SingleInterface, masking) as f64
                } else if exact {
                    let h = (v + l).normalize();
                    let f = fresnel_dielectric(v.dot(h), DIELECTRIC_ETA) as f64;
                    specular_brdf(Vec3::Z, v, l, Vec3::ONE, alpha, masking).x as f64 * f
                } else {
                    specular_brdf(Vec3::Z, v, l, Vec3::splat(f0), alpha, masking).x as f64
                };
                sum += f * th.cos() * th.sin() * dth * dph;
            }
        }
        sum
    }

    #[test]
    fn lut_matches_independent_quadrature() {
        for masking in [Masking::SmithSchlick, Masking::SmithGgx] {
            let lut = SplitSumLut::cached(LutSettings { masking, ..LutSettings::default() });
            // Grid nodes only, so that bilinear interpolation is not part of the error; lobes
            // with α ≥ 0.04 (r ≥ 0.2) are resolved by the quadrature grid.
            let size = lut.settings.size as f32 - 1.0;
            for &(ni, ri) in &[(31u32, 31u32), (16, 16), (8, 24), (31, 8), (4, 31), (24, 12)] {
                let nv = ni as f32 / size;
                let r = ri as f32 / size;
                let e = lut.sample(nv, r);
                for &f0 in &[0.04f32, 1.0] {
                    let exact = brute_force(nv, r, f0, false, masking);
                    let ours = (e.a * f0 + e.b) as f64;
                    assert!((exact - ours).abs() < 1e-3, "nv {nv} r {r} f0 {f0}: lut {ours} quad {exact}");
                }
                let exact_d = brute_force_with(nv, r, 1.0, false, masking, true);
                assert!(
                    (exact_d - e.dielectric as f64).abs() < 1e-3,
                    "nv {nv} r {r}: dielectric {} vs {exact_d}",
                    e.dielectric
                );
                let exact_t = brute_force(nv, r, 0.0, true, masking);
                assert!(
                    (exact_t - e.transmit_single as f64).abs() < 1e-3,
                    "nv {nv} r {r}: {} vs {exact_t}",
                    e.transmit_single
                );
            }
        }
    }

    /// The committed table is the default settings' generated one, to 1e-6 (entries are in
    /// [0, 1]; a changed integrator moves them by far more). `EPBR_BLESS=1` rewrites it.
    #[test]
    fn committed_table_is_what_generate_makes() {
        let generated = SplitSumLut::generate(LutSettings::default());
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/lut/split_sum_32x1024_smith_ggx.f32le");
        if std::env::var("EPBR_BLESS").is_ok_and(|v| v == "1") {
            std::fs::write(path, generated.to_bytes()).expect("write the committed table");
        }
        let committed = SplitSumLut::from_bytes(LutSettings::default(), &std::fs::read(path).expect("read the table"))
            .expect("assets/lut holds a whole 32×32 table");
        let worst = generated
            .entries
            .iter()
            .zip(&committed.entries)
            .flat_map(|(g, c)| {
                [
                    g.a - c.a,
                    g.b - c.b,
                    g.transmit_two - c.transmit_two,
                    g.transmit_single - c.transmit_single,
                    g.burley - c.burley,
                    g.dielectric - c.dielectric,
                ]
            })
            .fold(0.0f32, |m, d| m.max(d.abs()));
        assert!(
            worst <= 1e-6,
            "assets/lut is stale ({worst:e}): EPBR_BLESS=1 cargo test --release -p epbr-core --lib committed_table"
        );
        // What `cached` serves for the default settings is that file (it is compiled in).
        let served = SplitSumLut::cached(LutSettings::default());
        assert_eq!(served.to_bytes(), committed.to_bytes());
        // Other settings are generated, and a wrong length is no table.
        let small = LutSettings { size: 8, samples: 64, masking: Masking::SmithGgx };
        assert_eq!(SplitSumLut::cached(small).entries, SplitSumLut::generate(small).entries);
        assert!(SplitSumLut::from_bytes(LutSettings::default(), &committed.to_bytes()[4..]).is_none());
    }

    /// The exact dielectric Fresnel at η = 1.5: 0.04 at normal incidence, 0.0892 at cos 0.5
    /// (s 0.1766, p 0.0018), 1 at grazing; Schlick's 0.0700 at cos 0.5. The exact table
    /// channel equals Schlick's A·0.04 + B where v·h is 1 (a mirror seen head-on) and is
    /// larger between.
    #[test]
    fn exact_fresnel_is_the_dielectric_interface() {
        use crate::bsdf::fresnel_schlick_scalar;
        assert!((fresnel_dielectric(1.0, 1.5) - 0.04).abs() < 1e-6);
        assert!((fresnel_dielectric(0.5, 1.5) - 0.0892).abs() < 1e-4, "{}", fresnel_dielectric(0.5, 1.5));
        assert!((fresnel_schlick_scalar(0.04, 0.5) - 0.07).abs() < 1e-6);
        assert_eq!(fresnel_dielectric(0.0, 1.5), 1.0);
        assert_eq!(fresnel_dielectric(f32::NAN, 1.5), 1.0);
        let lut = SplitSumLut::cached(LutSettings::default());
        let head_on = lut.sample(1.0, 0.0);
        assert!(
            (head_on.dielectric_reflectance(Fresnel::Exact) - head_on.dielectric_reflectance(Fresnel::Schlick)).abs()
                < 1e-3
        );
        let mid = lut.sample(0.5, 0.0);
        assert!(mid.dielectric_reflectance(Fresnel::Exact) > 1.2 * mid.dielectric_reflectance(Fresnel::Schlick));
        // The metallic end is Schlick's with F0 = albedo whatever the dielectric's Fresnel.
        let albedo = Vec3::new(0.9, 0.6, 0.3);
        assert_eq!(
            mid.specular_weight(albedo, 1.0, Fresnel::Exact),
            mid.specular_weight(albedo, 1.0, Fresnel::Schlick)
        );
    }

    #[test]
    fn lut_is_deterministic_and_bounded() {
        let s = LutSettings { size: 8, samples: 64, masking: Masking::SmithSchlick };
        let a = SplitSumLut::generate(s);
        let b = SplitSumLut::generate(s);
        for (x, y) in a.entries.iter().zip(&b.entries) {
            assert_eq!(x, y);
        }
        let lut = SplitSumLut::cached(LutSettings::default());
        for e in &lut.entries {
            assert!(e.a >= 0.0 && e.b >= 0.0 && e.a + e.b <= 1.0 + 1e-4, "{e:?}");
            assert!(e.transmit_two <= e.transmit_single + 1e-6);
            assert!(e.transmit_single + e.a * DIELECTRIC_F0 + e.b <= 1.0 + 1e-4 || e.transmit_single <= 1.0);
        }
        // Smooth surface at normal incidence: A·0.04 + B → Schlick F(1) = 0.04, W → 0.96.
        let e = lut.sample(1.0, 0.0);
        assert!((e.a * 0.04 + e.b - 0.04).abs() < 2e-3, "{e:?}");
        assert!((e.transmit_single - 0.96).abs() < 2e-3, "{e:?}");
        assert!((e.transmit_two - 0.96 / 1.04).abs() < 2e-3, "{e:?}");
    }
}
