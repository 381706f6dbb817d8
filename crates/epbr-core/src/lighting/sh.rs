//! Order-2 spherical harmonics (9 coefficients) of an environment and the diffuse
//! irradiance they predict (Ramamoorthi & Hanrahan 2001): the environment term of E.
//!
//! Nine coefficients reproduce the cosine-convolved environment to within a few per cent
//! for skies without a small bright source; a sun painted into the environment rings (the
//! clamped-cosine's order-4 and higher bands are lost), which `irradiance` clamps at 0.

use crate::probe::{equirect_dir, ProbeImage};
use glam::{Mat3, Vec3};
use std::f32::consts::PI;

/// The nine real SH basis functions at a unit direction, in the order
/// (0,0), (1,−1), (1,0), (1,1), (2,−2), (2,−1), (2,0), (2,1), (2,2).
#[inline]
pub fn basis(d: Vec3) -> [f32; 9] {
    let (x, y, z) = (d.x, d.y, d.z);
    [
        0.282_094_8,
        0.488_602_5 * y,
        0.488_602_5 * z,
        0.488_602_5 * x,
        1.092_548_4 * x * y,
        1.092_548_4 * y * z,
        0.315_391_57 * (3.0 * z * z - 1.0),
        1.092_548_4 * x * z,
        0.546_274_2 * (x * x - y * y),
    ]
}

/// The clamped cosine's band weights Â_l divided by π (so that irradiance comes out as
/// E/π, the irradiance channel's Lambert scale).
const BAND_OVER_PI: [f32; 9] = [1.0, 2.0 / 3.0, 2.0 / 3.0, 2.0 / 3.0, 0.25, 0.25, 0.25, 0.25, 0.25];

/// An environment's radiance projected on the first nine SH functions, in world axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sh9 {
    /// Coefficient per basis function (RGB).
    pub coefficients: [Vec3; 9],
}

impl Sh9 {
    /// A constant environment of radiance `c`.
    pub fn constant(c: Vec3) -> Self {
        let mut coefficients = [Vec3::ZERO; 9];
        coefficients[0] = c * (4.0 * PI).sqrt();
        Self { coefficients }
    }

    /// Project an equirect image whose local axes map to world by `to_world`: each texel
    /// weighs by its solid angle (2π/W)·(π/H)·sin θ at its centre.
    pub fn project(image: &ProbeImage, to_world: Mat3) -> Self {
        let (w, h) = (image.width.max(1), image.height.max(1));
        let mut coefficients = [Vec3::ZERO; 9];
        let mut total = 0.0f64;
        for j in 0..h {
            let v = (j as f32 + 0.5) / h as f32;
            let d_omega = (2.0 * PI / w as f32) * (PI / h as f32) * (v * PI).sin();
            for i in 0..w {
                let u = (i as f32 + 0.5) / w as f32;
                let d = to_world * equirect_dir(u, v);
                let l = image.texels[j * w + i] * d_omega;
                for (c, y) in coefficients.iter_mut().zip(basis(d)) {
                    *c += l * y;
                }
                total += d_omega as f64;
            }
        }
        // The midpoint rule's solid angles sum to 4π only as H grows: renormalize so that
        // a constant environment projects exactly.
        let fix = (4.0 * std::f64::consts::PI / total) as f32;
        coefficients.iter_mut().for_each(|c| *c *= fix);
        Self { coefficients }
    }

    /// The coefficients times each band's cosine-lobe factor over π: E/π at n is
    /// max(Σ c′ₖ·Yₖ(n), 0) (what a GPU pass evaluates).
    pub fn irradiance_coefficients(&self) -> [Vec3; 9] {
        std::array::from_fn(|k| self.coefficients[k] * BAND_OVER_PI[k])
    }

    /// E/π at world normal `n`: the cosine-weighted mean radiance over the hemisphere
    /// around it, clamped at 0 (ringing).
    pub fn irradiance(&self, n: Vec3) -> Vec3 {
        let y = basis(n.normalize_or(Vec3::Y));
        let mut e = Vec3::ZERO;
        for k in 0..9 {
            e += self.coefficients[k] * (y[k] * BAND_OVER_PI[k]);
        }
        e.max(Vec3::ZERO)
    }
}
