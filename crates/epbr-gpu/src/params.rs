//! The uniform block every pass reads.

use bytemuck::{Pod, Zeroable};
use epbr_core::bsdf::{DiffuseModel, ThinSlab};
use epbr_core::settings::{KernelShape, Settings};

/// `distances.r` holds mirror travel distances.
pub const FLAG_MIRROR_DISTANCE: u32 = 1;
/// `distances.g` holds background distances.
pub const FLAG_BACKGROUND_DISTANCE: u32 = 2;
/// The traced texture's alpha holds SSRT hit distances.
pub const FLAG_TRACED_DISTANCE: u32 = 4;
/// Burley diffuse.
pub const FLAG_BURLEY: u32 = 8;
/// Diffuse weighted by 1 − E_spec.
pub const FLAG_ENERGY_CONSERVATION: u32 = 16;
/// Single-interface thin slab.
pub const FLAG_SINGLE_INTERFACE: u32 = 32;
/// A background image is bound for empty pixels.
pub const FLAG_BACKGROUND_GIVEN: u32 = 64;
/// The blurred mirror's alpha is coverage; fill the rest with irradiance.
pub const FLAG_FILL_IRRADIANCE: u32 = 128;
/// The fill of uncovered lobe parts is weighted by sin²(2·atan α).
pub const FLAG_FILL_LOBE: u32 = 512;
/// SSRT misses return the pixel's irradiance.
pub const FLAG_MISS_IRRADIANCE: u32 = 256;
/// Misses read the radiance probe.
pub const FLAG_PROBE: u32 = 1024;
/// The probe has a distance map (parallax-corrected lookups).
pub const FLAG_PROBE_DISTANCE: u32 = 2048;
/// Uncovered lobe parts take the prefiltered probe (`fill_out` / binding 16 of composite).
pub const FLAG_PROBE_FILL: u32 = 4096;
/// An emission image is bound.
pub const FLAG_EMISSION: u32 = 8192;
/// SSRT hits are re-shaded for the ray's view from the probe.
pub const FLAG_RESHADE: u32 = 16384;
/// The material texture's alpha is the pixel's coverage.
pub const FLAG_COVERAGE: u32 = 32768;

/// Every `FLAG_*` bit with its name: the test in tests/shaders.rs checks each against the
/// constant of the same name in shaders/shared/common.wgsl.
pub const FLAGS: &[(&str, u32)] = &[
    ("FLAG_MIRROR_DISTANCE", FLAG_MIRROR_DISTANCE),
    ("FLAG_BACKGROUND_DISTANCE", FLAG_BACKGROUND_DISTANCE),
    ("FLAG_TRACED_DISTANCE", FLAG_TRACED_DISTANCE),
    ("FLAG_BURLEY", FLAG_BURLEY),
    ("FLAG_ENERGY_CONSERVATION", FLAG_ENERGY_CONSERVATION),
    ("FLAG_SINGLE_INTERFACE", FLAG_SINGLE_INTERFACE),
    ("FLAG_BACKGROUND_GIVEN", FLAG_BACKGROUND_GIVEN),
    ("FLAG_FILL_IRRADIANCE", FLAG_FILL_IRRADIANCE),
    ("FLAG_FILL_LOBE", FLAG_FILL_LOBE),
    ("FLAG_MISS_IRRADIANCE", FLAG_MISS_IRRADIANCE),
    ("FLAG_PROBE", FLAG_PROBE),
    ("FLAG_PROBE_DISTANCE", FLAG_PROBE_DISTANCE),
    ("FLAG_PROBE_FILL", FLAG_PROBE_FILL),
    ("FLAG_EMISSION", FLAG_EMISSION),
    ("FLAG_COVERAGE", FLAG_COVERAGE),
    ("FLAG_RESHADE", FLAG_RESHADE),
];

/// Frame parameters. Keep in sync with `struct Params` in shaders/shared/common.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuParams {
    /// Width, height in pixels.
    pub size: [u32; 2],
    /// Focal length in pixels.
    pub focal_px: f32,
    /// Farthest surface distance in the frame.
    pub max_depth: f32,
    /// Environment radiance (rgb, a unused).
    pub environment: [f32; 4],
    /// Taps per side of a separable pass.
    pub taps: u32,
    /// 0 Gaussian, 1 GGX.
    pub kernel_shape: u32,
    /// Radius in units of the lobe scale.
    pub radius_scale: f32,
    /// Largest radius, px.
    pub max_radius_px: f32,
    /// Bilateral plane tolerance.
    pub depth_tolerance: f32,
    /// Bilateral normal exponent.
    pub normal_power: f32,
    /// Travel distance where nothing is known.
    pub fallback_far: f32,
    /// Background distance as a multiple of view distance.
    pub background_fallback: f32,
    /// Transmission roughness / surface roughness.
    pub transmission_roughness_scale: f32,
    /// `FLAG_*` bits.
    pub flags: u32,
    /// Split-sum table size.
    pub lut_size: u32,
    /// SSRT steps.
    pub ssrt_max_steps: u32,
    /// SSRT stride, px.
    pub ssrt_stride: f32,
    /// SSRT thickness, fraction of depth.
    pub ssrt_thickness: f32,
    /// SSRT bisection steps.
    pub ssrt_refine: u32,
    /// SSRT longest ray in units of max depth.
    pub ssrt_max_distance_scale: f32,
    /// Camera → probe rotation, column 0 (w unused).
    pub probe_x: [f32; 4],
    /// Column 1.
    pub probe_y: [f32; 4],
    /// Column 2.
    pub probe_z: [f32; 4],
    /// Camera centre in probe space (xyz); w: largest finite probe distance.
    pub probe_origin: [f32; 4],
    /// Probe march steps.
    pub probe_steps: u32,
    /// Probe march bisection steps.
    pub probe_refine: u32,
    /// Cosine of one probe texel's diagonal (crossings nearer the start are ignored).
    pub probe_start_cos: f32,
    /// Prefiltered probe levels.
    pub probe_levels: u32,
    /// GGX samples per prefiltered texel.
    pub probe_samples: u32,
    /// The radius, px, footprints are regularized to (`Settings::footprint_max_px`).
    pub footprint_max_px: f32,
    /// Most rings of the lobe's tail (`Settings::tail_rings`).
    pub tail_rings: u32,
    /// Padding to 16 bytes.
    pub pad: [u32; 1],
}

/// Byte offset of every field of [`GpuParams`], by name (the test in tests/shaders.rs
/// checks each against the WGSL `Params` member of that name; `pad` is WGSL's `pad0`).
pub fn field_offsets() -> Vec<(&'static str, usize)> {
    vec![
        ("size", std::mem::offset_of!(GpuParams, size)),
        ("focal_px", std::mem::offset_of!(GpuParams, focal_px)),
        ("max_depth", std::mem::offset_of!(GpuParams, max_depth)),
        ("environment", std::mem::offset_of!(GpuParams, environment)),
        ("taps", std::mem::offset_of!(GpuParams, taps)),
        ("kernel_shape", std::mem::offset_of!(GpuParams, kernel_shape)),
        ("radius_scale", std::mem::offset_of!(GpuParams, radius_scale)),
        ("max_radius_px", std::mem::offset_of!(GpuParams, max_radius_px)),
        ("depth_tolerance", std::mem::offset_of!(GpuParams, depth_tolerance)),
        ("normal_power", std::mem::offset_of!(GpuParams, normal_power)),
        ("fallback_far", std::mem::offset_of!(GpuParams, fallback_far)),
        ("background_fallback", std::mem::offset_of!(GpuParams, background_fallback)),
        ("transmission_roughness_scale", std::mem::offset_of!(GpuParams, transmission_roughness_scale)),
        ("flags", std::mem::offset_of!(GpuParams, flags)),
        ("lut_size", std::mem::offset_of!(GpuParams, lut_size)),
        ("ssrt_max_steps", std::mem::offset_of!(GpuParams, ssrt_max_steps)),
        ("ssrt_stride", std::mem::offset_of!(GpuParams, ssrt_stride)),
        ("ssrt_thickness", std::mem::offset_of!(GpuParams, ssrt_thickness)),
        ("ssrt_refine", std::mem::offset_of!(GpuParams, ssrt_refine)),
        ("ssrt_max_distance_scale", std::mem::offset_of!(GpuParams, ssrt_max_distance_scale)),
        ("probe_x", std::mem::offset_of!(GpuParams, probe_x)),
        ("probe_y", std::mem::offset_of!(GpuParams, probe_y)),
        ("probe_z", std::mem::offset_of!(GpuParams, probe_z)),
        ("probe_origin", std::mem::offset_of!(GpuParams, probe_origin)),
        ("probe_steps", std::mem::offset_of!(GpuParams, probe_steps)),
        ("probe_refine", std::mem::offset_of!(GpuParams, probe_refine)),
        ("probe_start_cos", std::mem::offset_of!(GpuParams, probe_start_cos)),
        ("probe_levels", std::mem::offset_of!(GpuParams, probe_levels)),
        ("probe_samples", std::mem::offset_of!(GpuParams, probe_samples)),
        ("footprint_max_px", std::mem::offset_of!(GpuParams, footprint_max_px)),
        ("tail_rings", std::mem::offset_of!(GpuParams, tail_rings)),
        ("pad", std::mem::offset_of!(GpuParams, pad)),
    ]
}

impl GpuParams {
    /// Parameters for a frame of `width`×`height` with focal length `focal_px`.
    pub fn new(
        settings: &Settings,
        width: u32,
        height: u32,
        focal_px: f32,
        max_depth: f32,
        flags: u32,
        lut_size: u32,
    ) -> Self {
        let mut flags = flags;
        if settings.diffuse == DiffuseModel::Burley {
            flags |= FLAG_BURLEY;
        }
        if settings.diffuse_energy_conservation {
            flags |= FLAG_ENERGY_CONSERVATION;
        }
        if settings.thin_slab == ThinSlab::SingleInterface {
            flags |= FLAG_SINGLE_INTERFACE;
        }
        if settings.ssrt.miss == epbr_core::settings::MissFallback::Irradiance {
            flags |= FLAG_MISS_IRRADIANCE;
        }
        let e = settings.environment;
        Self {
            size: [width, height],
            focal_px,
            max_depth,
            environment: [e.x, e.y, e.z, 0.0],
            taps: settings.taps,
            kernel_shape: match settings.kernel_shape {
                KernelShape::Gaussian => 0,
                _ => 1,
            },
            radius_scale: settings.radius_scale,
            max_radius_px: settings.core_max_radius_px(),
            depth_tolerance: settings.depth_tolerance,
            normal_power: settings.normal_power,
            fallback_far: settings.fallback_distance_scale * max_depth,
            background_fallback: settings.background_distance_fallback,
            transmission_roughness_scale: settings.transmission_lobe.lobe_roughness(1.0),
            flags,
            lut_size,
            ssrt_max_steps: settings.ssrt.max_steps,
            ssrt_stride: settings.ssrt.stride_px,
            ssrt_thickness: settings.ssrt.thickness,
            ssrt_refine: settings.ssrt.refine_steps,
            ssrt_max_distance_scale: settings.ssrt.max_distance_scale,
            probe_x: [0.0; 4],
            probe_y: [0.0; 4],
            probe_z: [0.0; 4],
            probe_origin: [0.0; 4],
            probe_steps: settings.probe.march_steps,
            probe_refine: settings.probe.refine_steps,
            probe_start_cos: 1.0,
            probe_levels: settings.probe.prefilter_levels,
            probe_samples: settings.probe.prefilter_samples,
            footprint_max_px: settings.footprint_max_px(width as usize, height as usize),
            tail_rings: settings.tail_rings,
            pad: [0; 1],
        }
    }

    /// Set the probe's frame and march limits (from [`epbr_core::reference::ProbeLookup`]'s
    /// parts, or an engine's own probe).
    pub fn with_probe(
        mut self,
        frame: &epbr_core::reference::probe::ProbeFrame,
        max_distance: f32,
        start_cos: f32,
    ) -> Self {
        let m = frame.rotation;
        self.probe_x = m.x_axis.extend(0.0).to_array();
        self.probe_y = m.y_axis.extend(0.0).to_array();
        self.probe_z = m.z_axis.extend(0.0).to_array();
        self.probe_origin = frame.origin.extend(max_distance).to_array();
        self.probe_start_cos = start_cos;
        self
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn size_matches_wgsl_layout() {
        // 8 + 4 + 4 + 16 + 16 × 4 + 4 × 16 + 8 × 4 bytes, a multiple of 16.
        assert_eq!(std::mem::size_of::<super::GpuParams>(), 192);
    }
}
