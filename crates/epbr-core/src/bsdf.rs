//! The ePBR BSDF: Lambert or Burley diffuse, GGX specular with Schlick Fresnel and
//! Smith-Schlick masking, and the thin-surface transmission lobe.
//!
//! All directions are unit vectors pointing *away* from the surface; `v` is towards the
//! viewer, `l` towards the light. Cosines are clamped to [`COS_MIN`] so that grazing
//! configurations stay finite.

use glam::Vec3;
use std::f32::consts::PI;

/// Smallest GGX α used anywhere. Roughness → 0 is handled by a **clamp**, not by the delta
/// limit: α = max(r², 1e-3) (the same floor Mitsuba uses), so D stays finite (≤ 1/(π·1e-6)).
pub const ALPHA_MIN: f32 = 1e-3;

/// Smallest cosine (n·v, n·l) used in a denominator: grazing angles are clamped to 1e-4.
pub const COS_MIN: f32 = 1e-4;

/// Normal-incidence reflectance of the dielectric interface (index 1.5): ((η−1)/(η+1))² = 0.04.
pub const DIELECTRIC_F0: f32 = 0.04;

/// Index of refraction assumed for dielectrics and thin glass.
pub const DIELECTRIC_ETA: f32 = 1.5;

/// GGX α from perceptual roughness: α = clamp(r, 0, 1)², floored at [`ALPHA_MIN`].
/// NaN roughness is treated as 0.
#[inline]
pub fn alpha_from_roughness(roughness: f32) -> f32 {
    let r = if roughness.is_nan() { 0.0 } else { roughness.clamp(0.0, 1.0) };
    (r * r).max(ALPHA_MIN)
}

/// Clamp a cosine into [COS_MIN, 1]; NaN maps to COS_MIN.
#[inline]
pub fn clamp_cos(c: f32) -> f32 {
    if c.is_nan() {
        COS_MIN
    } else {
        c.clamp(COS_MIN, 1.0)
    }
}

/// GGX (Trowbridge-Reitz) normal distribution:
/// D(h) = α² / (π ((n·h)²(α²−1) + 1)²).
#[inline]
pub fn ggx_d(n_dot_h: f32, alpha: f32) -> f32 {
    let a2 = alpha * alpha;
    let c = n_dot_h.clamp(0.0, 1.0);
    let d = c * c * (a2 - 1.0) + 1.0;
    a2 / (PI * d * d)
}

/// Schlick-GGX masking constant: k = α/2 (Karis 2013, the value that matches Smith-GGX
/// for image-based lighting).
#[inline]
pub fn schlick_k(alpha: f32) -> f32 {
    alpha * 0.5
}

/// Smith-Schlick single-direction masking: G₁(x) = (n·x) / ((n·x)(1−k) + k), k = α/2.
#[inline]
pub fn smith_g1_schlick(n_dot_x: f32, alpha: f32) -> f32 {
    let c = clamp_cos(n_dot_x);
    let k = schlick_k(alpha);
    c / (c * (1.0 - k) + k)
}

/// Separable Smith-Schlick masking-shadowing: G(v, l) = G₁(v)·G₁(l).
#[inline]
pub fn smith_g_schlick(n_dot_v: f32, n_dot_l: f32, alpha: f32) -> f32 {
    smith_g1_schlick(n_dot_v, alpha) * smith_g1_schlick(n_dot_l, alpha)
}

/// Exact Smith masking of GGX: G₁(v) = 2(n·v) / ((n·v) + √(α² + (1−α²)(n·v)²)).
/// Needed because VNDF sampling draws from D_v(h) = G₁(v)·max(0, v·h)·D(h)/(n·v).
#[inline]
pub fn smith_g1_ggx(n_dot_v: f32, alpha: f32) -> f32 {
    let c = clamp_cos(n_dot_v);
    let a2 = alpha * alpha;
    2.0 * c / (c + (a2 + (1.0 - a2) * c * c).sqrt())
}

/// Masking-shadowing function of the specular lobe.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum Masking {
    /// Smith-Schlick, G = G₁(v)G₁(l), G₁(x) = (n·x)/((n·x)(1−k)+k), k = α/2: the paper's.
    /// Matches Smith-GGX in the grazing limit (slope 2/α) but is up to 14% low in between
    /// (n·x = 0.2, α = 0.16).
    SmithSchlick,
    /// Separable Smith for GGX, exact: G₁(x) = 2(n·x)/((n·x) + √(α² + (1−α²)(n·x)²)), the
    /// masking of Mitsuba's and Cycles' GGX.
    SmithGgx,
}

impl Masking {
    /// G(v, l) for this masking model.
    #[inline]
    pub fn g(self, n_dot_v: f32, n_dot_l: f32, alpha: f32) -> f32 {
        match self {
            Masking::SmithSchlick => smith_g_schlick(n_dot_v, n_dot_l, alpha),
            Masking::SmithGgx => smith_g1_ggx(n_dot_v, alpha) * smith_g1_ggx(n_dot_l, alpha),
        }
    }
}

/// Schlick's Fresnel weight (1 − cos θ)⁵.
#[inline]
pub fn schlick_weight(cos_theta: f32) -> f32 {
    let m = (1.0 - cos_theta.clamp(0.0, 1.0)).clamp(0.0, 1.0);
    let m2 = m * m;
    m2 * m2 * m
}

/// Schlick Fresnel: F = F0 + (1 − F0)(1 − cos θ)⁵.
#[inline]
pub fn fresnel_schlick(f0: Vec3, cos_theta: f32) -> Vec3 {
    let w = schlick_weight(cos_theta);
    f0 + (Vec3::ONE - f0) * w
}

/// Scalar Schlick Fresnel.
#[inline]
pub fn fresnel_schlick_scalar(f0: f32, cos_theta: f32) -> f32 {
    f0 + (1.0 - f0) * schlick_weight(cos_theta)
}

/// The exact (unpolarized) Fresnel reflectance of a dielectric interface of relative
/// index `eta` (> 1, light arriving from outside) at incidence cosine `cos_i`: the mean of
/// the s and p reflectances; 1 past the critical angle. At η = 1.5 it equals Schlick's
/// 0.04 at normal incidence but is up to 27 % higher between (0.089 against 0.070 at
/// cos 0.5) and 5 % lower near grazing.
#[inline]
pub fn fresnel_dielectric(cos_i: f32, eta: f32) -> f32 {
    let c = if cos_i.is_nan() { 0.0 } else { cos_i.clamp(0.0, 1.0) };
    let sin_t2 = (1.0 - c * c) / (eta * eta);
    if sin_t2 >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin_t2).sqrt();
    let rs = (c - eta * cos_t) / (c + eta * cos_t);
    let rp = (eta * c - cos_t) / (eta * c + cos_t);
    0.5 * (rs * rs + rp * rp)
}

/// F0 of the metallic workflow: F0 = mix(0.04, albedo, metallic).
#[inline]
pub fn f0_from_metallic(albedo: Vec3, metallic: f32) -> Vec3 {
    Vec3::splat(DIELECTRIC_F0).lerp(albedo, metallic.clamp(0.0, 1.0))
}

/// Diffuse model.
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum DiffuseModel {
    /// Lambert, f_d = A/π (the paper's model; energy conserving).
    Lambert,
    /// Burley/Disney diffuse with retro-reflection:
    /// f_d = A/π · (1 + (F_D90−1)(1−n·l)⁵)(1 + (F_D90−1)(1−n·v)⁵), F_D90 = ½ + 2r(h·l)².
    /// What Mitsuba's `principled` and Blender's Principled BSDF use. Not energy
    /// conserving (its directional albedo exceeds 1 at grazing view on rough surfaces).
    Burley,
}

/// Burley's diffuse factor (the multiplier of A/π); 1 for Lambert.
#[inline]
pub fn diffuse_factor(model: DiffuseModel, n_dot_v: f32, n_dot_l: f32, l_dot_h: f32, roughness: f32) -> f32 {
    match model {
        DiffuseModel::Lambert => 1.0,
        DiffuseModel::Burley => {
            let r = if roughness.is_nan() { 0.0 } else { roughness.clamp(0.0, 1.0) };
            let fd90 = 0.5 + 2.0 * r * l_dot_h * l_dot_h;
            let fl = 1.0 + (fd90 - 1.0) * schlick_weight(n_dot_l);
            let fv = 1.0 + (fd90 - 1.0) * schlick_weight(n_dot_v);
            fl * fv
        }
    }
}

/// GGX specular BRDF: f_s = D(h)·G(v,l)·F(v·h) / (4 (n·v)(n·l)); zero below the horizon.
pub fn specular_brdf(n: Vec3, v: Vec3, l: Vec3, f0: Vec3, alpha: f32, masking: Masking) -> Vec3 {
    let nl = n.dot(l);
    let nv = n.dot(v);
    if nl <= 0.0 || nv <= 0.0 {
        return Vec3::ZERO;
    }
    let h = (v + l).normalize_or_zero();
    if h == Vec3::ZERO {
        return Vec3::ZERO;
    }
    let nv = clamp_cos(nv);
    let nl = clamp_cos(nl);
    let d = ggx_d(n.dot(h), alpha);
    let g = masking.g(nv, nl, alpha);
    let f = fresnel_schlick(f0, v.dot(h));
    f * (d * g / (4.0 * nv * nl))
}

/// How light passes the thin slab (the directional transmittance weight W_t).
///
/// A thin slab has two parallel interfaces with reflectance R each. Light that is not
/// reflected at the first enters, and bounces between the two: the slab transmits
/// (1−R)²·Σ R²ᵏ = (1−R)²/(1−R²) = (1−R)/(1+R) and reflects R + (1−R)²R/(1−R²) = 2R/(1+R).
/// Renderers' thin BSDFs (Mitsuba `principledthin`, Blender) use one interface instead:
/// transmit 1−R, reflect R. Both are energy conserving; the data decides the default.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum ThinSlab {
    /// Two interfaces with inter-reflection: T = (1−R)/(1+R).
    TwoInterfaces,
    /// A single interface: T = 1 − R (Disney/Mitsuba/Blender thin surface).
    SingleInterface,
}

impl ThinSlab {
    /// Slab transmittance for interface reflectance `r` ∈ [0, 1].
    #[inline]
    pub fn transmittance(self, r: f32) -> f32 {
        let r = r.clamp(0.0, 1.0);
        match self {
            ThinSlab::TwoInterfaces => (1.0 - r) / (1.0 + r),
            ThinSlab::SingleInterface => 1.0 - r,
        }
    }
}

/// Thin-surface transmission BTDF: the specular lobe mirrored to the far side (the two
/// refractions of a zero-thickness slab cancel). With l' = l − 2(n·l)n mirrored back to
/// the viewer's side and h = normalize(v + l'):
/// f_t = W(v·h)·D(h)·G(v,l') / (4 (n·v)|n·l|), W = the slab transmittance of R = F_Schlick(0.04, v·h).
pub fn thin_transmission_btdf(n: Vec3, v: Vec3, l: Vec3, alpha: f32, slab: ThinSlab, masking: Masking) -> f32 {
    let nl = n.dot(l);
    let nv = n.dot(v);
    if nl >= 0.0 || nv <= 0.0 {
        return 0.0;
    }
    let l_mirrored = l - 2.0 * nl * n;
    let h = (v + l_mirrored).normalize_or_zero();
    if h == Vec3::ZERO {
        return 0.0;
    }
    let nv = clamp_cos(nv);
    let nl = clamp_cos(-nl);
    let d = ggx_d(n.dot(h), alpha);
    let g = masking.g(nv, nl, alpha);
    let w = slab.transmittance(fresnel_schlick_scalar(DIELECTRIC_F0, v.dot(h)));
    w * d * g / (4.0 * nv * nl)
}

/// An ePBR material at one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Base colour A, [0, 1] per channel.
    pub albedo: Vec3,
    /// Perceptual roughness r, [0, 1]; α = r².
    pub roughness: f32,
    /// Metallic M, [0, 1]; forced to 0 where transparency > 0.
    pub metallic: f32,
    /// Transparency T (specular transmission weight), [0, 1].
    pub transparency: f32,
}

impl Material {
    /// The model's rule: M is forced to 0 where T > 0.
    #[inline]
    pub fn effective_metallic(&self) -> f32 {
        if self.transparency > 0.0 {
            0.0
        } else {
            self.metallic.clamp(0.0, 1.0)
        }
    }
}

/// The lobe models an [`epbr_bsdf`] evaluation uses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BsdfModel {
    /// Diffuse lobe.
    pub diffuse: DiffuseModel,
    /// Thin-slab transmittance model.
    pub slab: ThinSlab,
    /// Masking-shadowing function.
    pub masking: Masking,
    /// Transmission-lobe roughness as a multiple of the surface roughness (1 for the
    /// paper's lobe, 0.65η − 0.35 for Disney's thin surface).
    pub transmission_roughness_scale: f32,
}

/// Full ePBR BSDF (cosine not included):
/// f = (1−t)(1−m)·f_d + f_s + t·A·f_t, with m forced to 0 where t > 0.
pub fn epbr_bsdf(mat: &Material, n: Vec3, v: Vec3, l: Vec3, model: &BsdfModel) -> Vec3 {
    let t = mat.transparency.clamp(0.0, 1.0);
    let m = mat.effective_metallic();
    let alpha = alpha_from_roughness(mat.roughness);
    let nl = n.dot(l);
    if nl > 0.0 {
        let h = (v + l).normalize_or_zero();
        let fd = mat.albedo / PI * diffuse_factor(model.diffuse, n.dot(v), nl, l.dot(h), mat.roughness);
        let fs = specular_brdf(n, v, l, f0_from_metallic(mat.albedo, m), alpha, model.masking);
        fd * ((1.0 - t) * (1.0 - m)) + fs
    } else {
        let alpha_t = alpha_from_roughness(mat.roughness * model.transmission_roughness_scale);
        mat.albedo * (t * thin_transmission_btdf(n, v, l, alpha_t, model.slab, model.masking))
    }
}

/// Build an orthonormal basis (t, b, n) around `n` (Duff et al. 2017), n must be unit.
#[inline]
pub fn orthonormal_basis(n: Vec3) -> (Vec3, Vec3) {
    let sign = 1.0f32.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x), Vec3::new(b, sign + n.y * n.y * a, -n.y))
}

/// Sample a GGX visible normal (Heitz 2018) for `v_local` (z = normal, v_local.z > 0).
/// `u` ∈ [0,1)². Returns h in the same local frame; pdf(h) = G₁(v)·max(0,v·h)·D(h)/(n·v).
pub fn sample_ggx_vndf(v_local: Vec3, alpha: f32, u: [f32; 2]) -> Vec3 {
    let vh = Vec3::new(alpha * v_local.x, alpha * v_local.y, v_local.z).normalize();
    let lensq = vh.x * vh.x + vh.y * vh.y;
    let t1 = if lensq > 0.0 { Vec3::new(-vh.y, vh.x, 0.0) / lensq.sqrt() } else { Vec3::X };
    let t2 = vh.cross(t1);
    let r = u[0].sqrt();
    let phi = 2.0 * PI * u[1];
    let p1 = r * phi.cos();
    let mut p2 = r * phi.sin();
    let s = 0.5 * (1.0 + vh.z);
    p2 = (1.0 - s) * (1.0 - p1 * p1).max(0.0).sqrt() + s * p2;
    let nh = t1 * p1 + t2 * p2 + vh * (1.0 - p1 * p1 - p2 * p2).max(0.0).sqrt();
    Vec3::new(alpha * nh.x, alpha * nh.y, nh.z.max(0.0)).normalize_or(Vec3::Z)
}

/// Cosine-weighted hemisphere sample around +z; pdf = cos θ / π.
pub fn sample_cosine_hemisphere(u: [f32; 2]) -> Vec3 {
    let r = u[0].sqrt();
    let phi = 2.0 * PI * u[1];
    Vec3::new(r * phi.cos(), r * phi.sin(), (1.0 - u[0]).max(0.0).sqrt())
}

/// Van der Corput radical inverse in base 2 (the second Hammersley coordinate).
#[inline]
pub fn radical_inverse_base2(i: u32) -> f32 {
    (i.reverse_bits() as f64 / 4_294_967_296.0) as f32
}

/// The i-th of n points of the 2D Hammersley set: ((i+½)/n, radical_inverse₂(i)).
#[inline]
pub fn hammersley(i: u32, n: u32) -> [f32; 2] {
    [(i as f32 + 0.5) / n as f32, radical_inverse_base2(i)]
}

/// Perfect mirror direction of the view vector: reflect(−v, n) = 2(n·v)n − v.
#[inline]
pub fn mirror_direction(n: Vec3, v: Vec3) -> Vec3 {
    2.0 * n.dot(v) * n - v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(theta: f32, phi: f32) -> Vec3 {
        Vec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos())
    }

    #[test]
    fn specular_is_reciprocal() {
        let n = Vec3::Z;
        for &alpha in &[ALPHA_MIN, 0.01, 0.1, 0.5, 1.0] {
            for i in 0..20 {
                let v = dir(0.07 * i as f32, 0.3 * i as f32);
                let l = dir(1.5 - 0.07 * i as f32, 2.0 + 0.5 * i as f32);
                let f0 = Vec3::new(0.04, 0.5, 1.0);
                for masking in [Masking::SmithSchlick, Masking::SmithGgx] {
                    let a = specular_brdf(n, v, l, f0, alpha, masking);
                    let b = specular_brdf(n, l, v, f0, alpha, masking);
                    assert!((a - b).abs().max_element() <= 1e-5 * a.max_element().max(1.0), "{a} {b}");
                }
            }
        }
    }

    #[test]
    fn roughness_clamps_and_nan() {
        assert_eq!(alpha_from_roughness(0.0), ALPHA_MIN);
        assert_eq!(alpha_from_roughness(f32::NAN), ALPHA_MIN);
        assert_eq!(alpha_from_roughness(2.0), 1.0);
        assert!((alpha_from_roughness(0.5) - 0.25).abs() < 1e-7);
        assert!(ggx_d(1.0, ALPHA_MIN).is_finite());
    }

    #[test]
    fn ggx_d_is_normalized() {
        // ∫ D(h)(n·h) dω = 1, midpoint rule in θ.
        for &alpha in &[0.05f32, 0.3, 1.0] {
            let nt = 20000;
            let mut sum = 0.0f64;
            for i in 0..nt {
                let th = (i as f64 + 0.5) / nt as f64 * std::f64::consts::FRAC_PI_2;
                let d = ggx_d(th.cos() as f32, alpha) as f64;
                sum += d * th.cos() * th.sin() * (std::f64::consts::FRAC_PI_2 / nt as f64) * 2.0 * std::f64::consts::PI;
            }
            assert!((sum - 1.0).abs() < 2e-3, "alpha {alpha}: {sum}");
        }
    }

    #[test]
    fn vndf_samples_are_upper_hemisphere_unit() {
        for &alpha in &[ALPHA_MIN, 0.2, 1.0] {
            for i in 0..256 {
                let v = dir(1.5, 0.0);
                let h = sample_ggx_vndf(v, alpha, hammersley(i, 256));
                assert!((h.length() - 1.0).abs() < 1e-4);
                assert!(h.z >= 0.0);
            }
        }
    }

    #[test]
    fn metallic_forced_to_zero_with_transparency() {
        let m = Material { albedo: Vec3::ONE, roughness: 0.5, metallic: 1.0, transparency: 0.1 };
        assert_eq!(m.effective_metallic(), 0.0);
        let slab = ThinSlab::TwoInterfaces;
        assert!((slab.transmittance(0.04) - 0.96 / 1.04).abs() < 1e-6);
        assert!((ThinSlab::SingleInterface.transmittance(0.04) - 0.96).abs() < 1e-6);
    }
}
