// The kernel profile shared by the blurs (ggx_blur.wgsl) and the tail (tail.wgsl), as
// epbr_core::kernel::{weight_2d, Ellipse::mahalanobis2}. The ellipse texel is
// (C_xx, C_xy, C_yy, _).
// #import shared/common.wgsl

// The kernel profile (Settings::kernel_shape): 0 Gaussian, 1 GGX. A pipeline constant, so
// that the other profile's code is not built: lavapipe runs both sides of a branch on a
// uniform value.
override KERNEL_SHAPE: u32 = 1u;

// The core kernel's radius, px, along an axis of scale c (epbr_core::kernel::radius_px;
// params.max_radius_px is Settings::core_max_radius_px).
fn radius_px(c: f32) -> f32 {
    return min(params.radius_scale * c, params.max_radius_px);
}

// 2D kernel weight at squared Mahalanobis radius q: GGX (1 + q)⁻², or the Gaussian.
fn weight_2d(q: f32) -> f32 {
    if (KERNEL_SHAPE == 0u) {
        return exp(-q / (2.0 * GAUSSIAN_KAPPA * GAUSSIAN_KAPPA));
    }
    let t = 1.0 / (1.0 + q);
    return t * t;
}

// Δᵀ C⁻¹ Δ, as epbr_core::kernel::Ellipse::mahalanobis2 (degenerate C: axis scales).
fn mahalanobis2(e: vec4<f32>, d: vec2<f32>) -> f32 {
    let det = e.x * e.z - e.y * e.y;
    if (det <= 1e-12) {
        var qx = 0.0;
        if (e.x > 1e-12) {
            qx = d.x * d.x / e.x;
        } else if (d.x != 0.0) {
            qx = FAR;
        }
        var qy = 0.0;
        if (e.z > 1e-12) {
            qy = d.y * d.y / e.z;
        } else if (d.y != 0.0) {
            qy = FAR;
        }
        return qx + qy;
    }
    return (e.z * d.x * d.x - 2.0 * e.y * d.x * d.y + e.x * d.y * d.y) / det;
}
