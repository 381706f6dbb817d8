//! The Rust↔WGSL interface, defined once here: the uniform block every pass reads, the
//! flag bits, and the constants shared with the CPU reference; `shaders/shared/interface.wgsl`
//! is generated from them ([`interface_wgsl`]).

use bytemuck::{Pod, Zeroable};
use epbr_core::bsdf::{DiffuseModel, ThinSlab};
use epbr_core::settings::Settings;

/// Defines the `FLAG_*` bits once: Rust constants, and [`FLAGS`] (name, bit, meaning) from
/// which the WGSL constants are generated.
macro_rules! flags {
    ($($(#[doc = $doc:literal])+ $name:ident = $bit:expr;)+) => {
        $($(#[doc = $doc])+ pub const $name: u32 = $bit;)+
        /// Every `FLAG_*` bit: (name, value, meaning), in declaration order.
        pub const FLAGS: &[(&str, u32, &str)] = &[$((stringify!($name), $name, concat!($($doc),+))),+];
    };
}

flags! {
    /// `distances.r` holds mirror travel distances.
    FLAG_MIRROR_DISTANCE = 1;
    /// `distances.g` holds background distances.
    FLAG_BACKGROUND_DISTANCE = 2;
    /// The traced texture's alpha holds SSRT hit distances.
    FLAG_TRACED_DISTANCE = 4;
    /// Burley diffuse.
    FLAG_BURLEY = 8;
    /// Diffuse weighted by 1 − E_spec.
    FLAG_ENERGY_CONSERVATION = 16;
    /// Single-interface thin slab.
    FLAG_SINGLE_INTERFACE = 32;
    /// A background image is bound for empty pixels.
    FLAG_BACKGROUND_GIVEN = 64;
    /// The blurred mirror's alpha is coverage; fill the rest with irradiance.
    FLAG_FILL_IRRADIANCE = 128;
    /// SSRT misses return the pixel's irradiance.
    FLAG_MISS_IRRADIANCE = 256;
    /// The fill of uncovered lobe parts is weighted by sin²(2·atan α).
    FLAG_FILL_LOBE = 512;
    /// Misses read the radiance probe.
    FLAG_PROBE = 1024;
    /// The probe has a distance map (parallax-corrected lookups).
    FLAG_PROBE_DISTANCE = 2048;
    /// Uncovered lobe parts take the prefiltered probe.
    FLAG_PROBE_FILL = 4096;
    /// An emission image is bound.
    FLAG_EMISSION = 8192;
    /// SSRT hits are re-shaded for the ray's view from the probe.
    FLAG_RESHADE = 16384;
    /// The material texture's alpha is the pixel's coverage.
    FLAG_COVERAGE = 32768;
    /// SSRT compares rays with each pixel's tangent plane (`ssrt.tangent_planes`).
    FLAG_SSRT_TANGENT_PLANES = 65536;
    /// SSRT hits on pixels facing away from the ray are kept and a ray leaving a surface from behind hits it (`BackFaceHit::MirroredNormal`); else both march on.
    FLAG_SSRT_BACK_FACES = 131072;
    /// SSRT hits read the radiance bilinearly where the ray met the surface (`HitFilter::Bilinear`).
    FLAG_SSRT_BILINEAR_HITS = 262144;
    /// A probe march that ends hidden returns the far side of the silhouette it went behind (`HiddenRay::FarSide`); else the nearer surface at the crossing.
    FLAG_PROBE_FAR_SIDE = 524288;
    /// The mirror's travel distances are per 2×2 cell (`trace_distance_cells`, `DistanceResolution::Half`).
    FLAG_DISTANCE_CELLS = 1048576;
    /// Dielectrics reflect with the exact Fresnel (the tables' dielectric channel, `Fresnel::Exact`); else Schlick's A·0.04 + B.
    FLAG_EXACT_FRESNEL = 2097152;
    /// The separable passes' GGX profile is the marginal at scale PEAK_MATCHED_PROFILE_SCALE·c (`SeparableProfile::PeakMatched`); else at c.
    FLAG_PEAK_MATCHED_PROFILE = 4194304;
    /// Uncovered lobe parts take the visible part at its square-root mean's luminance (`CoverageFill::LobeIrradianceRobust`; `mirror_root_tex`).
    FLAG_FILL_ROBUST = 8388608;
    /// E holds the material's own diffuse response (`SceneFeatures::irradiance_shaded`): the coverage fill takes E / max(B_d, BURLEY_MIN).
    FLAG_IRRADIANCE_SHADED = 16777216;
}

/// Defines the uniform block once: the Rust struct, and [`GpuParams::FIELDS`] (name, WGSL
/// type, byte offset, meaning) from which the WGSL `struct Params` is generated.
macro_rules! gpu_params {
    ($(#[$meta:meta])* pub struct $name:ident { $($(#[doc = $doc:literal])+ $field:ident: $ty:ty => $wgsl:literal,)+ }) => {
        $(#[$meta])*
        pub struct $name { $($(#[doc = $doc])+ pub $field: $ty,)+ }
        impl $name {
            /// Every field: (name, WGSL type, byte offset, meaning), in order.
            pub const FIELDS: &'static [(&'static str, &'static str, usize, &'static str)] =
                &[$((stringify!($field), $wgsl, std::mem::offset_of!($name, $field), concat!($($doc),+))),+];
        }
    };
}

gpu_params! {
    /// Frame parameters: the uniform block every pass reads (WGSL `Params`, generated).
    #[repr(C)]
    #[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
    pub struct GpuParams {
        /// Width, height in pixels.
        size: [u32; 2] => "vec2<u32>",
        /// Focal length in pixels.
        focal_px: f32 => "f32",
        /// Farthest surface distance in the frame.
        max_depth: f32 => "f32",
        /// Environment radiance (rgb, a unused).
        environment: [f32; 4] => "vec4<f32>",
        /// Taps per side of a separable pass.
        taps: u32 => "u32",
        /// Unused (the kernel profile is the blur and tail pipelines' `KERNEL_SHAPE`
        /// constant); keeps the vec4 fields 16-byte aligned.
        reserved: u32 => "u32",
        /// Radius in units of the lobe scale.
        radius_scale: f32 => "f32",
        /// Largest radius, px.
        max_radius_px: f32 => "f32",
        /// Bilateral plane tolerance.
        depth_tolerance: f32 => "f32",
        /// Bilateral normal exponent.
        normal_power: f32 => "f32",
        /// Travel distance where nothing is known.
        fallback_far: f32 => "f32",
        /// Background distance as a multiple of view distance.
        background_fallback: f32 => "f32",
        /// Transmission roughness / surface roughness.
        transmission_roughness_scale: f32 => "f32",
        /// `FLAG_*` bits.
        flags: u32 => "u32",
        /// Split-sum table size.
        lut_size: u32 => "u32",
        /// SSRT steps.
        ssrt_max_steps: u32 => "u32",
        /// SSRT stride, px.
        ssrt_stride: f32 => "f32",
        /// SSRT thickness, fraction of depth.
        ssrt_thickness: f32 => "f32",
        /// SSRT bisection steps.
        ssrt_refine: u32 => "u32",
        /// SSRT longest ray in units of max depth.
        ssrt_max_distance_scale: f32 => "f32",
        /// Camera → probe rotation, column 0 (w unused): local = mat3(probe_x, probe_y,
        /// probe_z)·x + probe_origin.xyz.
        probe_x: [f32; 4] => "vec4<f32>",
        /// Column 1.
        probe_y: [f32; 4] => "vec4<f32>",
        /// Column 2.
        probe_z: [f32; 4] => "vec4<f32>",
        /// Camera centre in probe space (xyz); w: largest finite probe distance.
        probe_origin: [f32; 4] => "vec4<f32>",
        /// Probe march steps.
        probe_steps: u32 => "u32",
        /// Probe march bisection steps.
        probe_refine: u32 => "u32",
        /// Cosine of one probe texel's diagonal (crossings nearer the start are ignored).
        probe_start_cos: f32 => "f32",
        /// Prefiltered probe levels.
        probe_levels: u32 => "u32",
        /// GGX samples per prefiltered texel.
        probe_samples: u32 => "u32",
        /// The radius, px, footprints are regularized to (`Settings::footprint_max_px`).
        footprint_max_px: f32 => "f32",
        /// Most rings of the lobe's tail (`Settings::tail_rings`).
        tail_rings: u32 => "u32",
        /// Pixels between the pixels the tail is gathered at (`Settings::tail_stride`).
        tail_stride: u32 => "u32",
        /// Which channel of the material texture holds roughness, metallic, transparency
        /// and coverage (0 = r … 3 = a).
        material_channels: [u32; 4] => "vec4<u32>",
        /// Clip space → camera space (the inverse projection), for a hardware depth buffer.
        clip_to_view: [[f32; 4]; 4] => "mat4x4<f32>",
        /// x: the value the hardware depth buffer was cleared to (nothing hit); yzw unused.
        depth_clear: [f32; 4] => "vec4<f32>",
    }
}

/// A constant the CPU reference and the shaders share, as WGSL writes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SharedConstant {
    /// An `f32`.
    F32(f32),
    /// A `u32`.
    U32(u32),
    /// A `vec2<f32>`.
    Vec2(f32, f32),
    /// A `vec3<u32>`.
    Vec3U([u32; 3]),
}

/// The constants the shaders share with the CPU reference, defined in `epbr_core`:
/// (name, value, where the Rust one lives).
pub fn shared_constants() -> Vec<(&'static str, SharedConstant, &'static str)> {
    use epbr_core::pyramid as tail;
    use SharedConstant::{Vec2, Vec3U, F32, U32};
    vec![
        ("ALPHA_MIN", F32(epbr_core::bsdf::ALPHA_MIN), "epbr_core::bsdf::ALPHA_MIN"),
        ("COS_MIN", F32(epbr_core::bsdf::COS_MIN), "epbr_core::bsdf::COS_MIN"),
        ("BURLEY_MIN", F32(epbr_core::reference::composite::BURLEY_MIN), "epbr_core::reference::composite::BURLEY_MIN"),
        ("DIELECTRIC_F0", F32(epbr_core::bsdf::DIELECTRIC_F0), "epbr_core::bsdf::DIELECTRIC_F0"),
        ("DISTANCE_ESCAPE", F32(epbr_core::sanitize::DISTANCE_ESCAPE), "epbr_core::sanitize::DISTANCE_ESCAPE"),
        ("GAUSSIAN_KAPPA", F32(epbr_core::kernel::GAUSSIAN_KAPPA), "epbr_core::kernel::GAUSSIAN_KAPPA"),
        (
            "PEAK_MATCHED_PROFILE_SCALE",
            F32(epbr_core::kernel::PEAK_MATCHED_PROFILE_SCALE),
            "epbr_core::kernel::PEAK_MATCHED_PROFILE_SCALE",
        ),
        ("F16_MAX", F32(epbr_core::exposure::F16_MAX), "epbr_core::exposure::F16_MAX"),
        ("TAIL_TAPS", U32(tail::TAIL_TAPS as u32), "epbr_core::pyramid::TAIL_TAPS"),
        ("TAIL_MAX_RINGS", U32(tail::TAIL_MAX_RINGS as u32), "epbr_core::pyramid::TAIL_MAX_RINGS"),
        ("TAIL_LAST_MASS", F32(tail::TAIL_LAST_MASS), "epbr_core::pyramid::TAIL_LAST_MASS"),
        (
            "TAIL_UPSAMPLE_MIN_WEIGHT",
            F32(tail::TAIL_UPSAMPLE_MIN_WEIGHT),
            "epbr_core::pyramid::TAIL_UPSAMPLE_MIN_WEIGHT",
        ),
        ("RING_STEP", F32(tail::RING_STEP), "epbr_core::pyramid::RING_STEP"),
        ("TAIL_NORMAL_HALF_STEPS", Vec3U(tail::TAIL_NORMAL_HALF_STEPS), "epbr_core::pyramid::TAIL_NORMAL_HALF_STEPS"),
        ("FAR_SIDE_HALF_STEPS", U32(epbr_core::probe::FAR_SIDE_HALF_STEPS), "epbr_core::probe::FAR_SIDE_HALF_STEPS"),
        ("RING_HALF_STEP", Vec2(tail::RING_HALF_STEP.0, tail::RING_HALF_STEP.1), "epbr_core::pyramid::RING_HALF_STEP"),
    ]
}

/// An `f32` as a WGSL literal that parses to the same value (Rust's shortest round-trip
/// decimal, with a decimal point).
fn wgsl_f32(v: f32) -> String {
    let s = format!("{v:?}");
    if s.contains('.') || s.contains('e') {
        s
    } else {
        format!("{s}.0")
    }
}

/// `shaders/shared/interface.wgsl`: the uniform block, the flag bits and the shared
/// constants, generated from their Rust definitions (the test `interface_wgsl_is_generated`
/// checks the committed file; `EPBR_BLESS=1 cargo test -p epbr-gpu --test shaders`
/// rewrites it).
pub fn interface_wgsl() -> String {
    let mut out = String::from(
        "// Generated from crates/epbr-gpu/src/params.rs by `epbr_gpu::params::interface_wgsl`: do not edit.\n\
         // The uniform block, the FLAG_* bits and the constants the shaders share with the CPU reference.\n\n\
         struct Params {\n",
    );
    for (name, ty, offset, doc) in GpuParams::FIELDS {
        out += &format!("    {name}: {ty}, // @{offset}: {}\n", doc.trim());
    }
    out += "}\n\n";
    for (name, bit, doc) in FLAGS {
        out += &format!("const {name}: u32 = {bit}u; // {}\n", doc.trim());
    }
    out += "\n";
    for (name, value, rust) in shared_constants() {
        let (ty, v) = match value {
            SharedConstant::F32(v) => ("f32", wgsl_f32(v)),
            SharedConstant::U32(v) => ("u32", format!("{v}u")),
            SharedConstant::Vec2(x, y) => ("vec2<f32>", format!("vec2<f32>({}, {})", wgsl_f32(x), wgsl_f32(y))),
            SharedConstant::Vec3U([x, y, z]) => ("vec3<u32>", format!("vec3<u32>({x}u, {y}u, {z}u)")),
        };
        out += &format!("const {name}: {ty} = {v}; // {rust}\n");
    }
    out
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
        if settings.fresnel == epbr_core::settings::Fresnel::Exact {
            flags |= FLAG_EXACT_FRESNEL;
        }
        if epbr_core::kernel::separable_profile_scale(settings) != 1.0 {
            flags |= FLAG_PEAK_MATCHED_PROFILE;
        }
        if settings.thin_slab == ThinSlab::SingleInterface {
            flags |= FLAG_SINGLE_INTERFACE;
        }
        if settings.ssrt.miss == epbr_core::settings::MissFallback::Irradiance {
            flags |= FLAG_MISS_IRRADIANCE;
        }
        if settings.ssrt.tangent_planes {
            flags |= FLAG_SSRT_TANGENT_PLANES;
        }
        if settings.ssrt.back_faces == epbr_core::settings::BackFaceHit::MirroredNormal {
            flags |= FLAG_SSRT_BACK_FACES;
        }
        if settings.ssrt.hit_filter == epbr_core::settings::HitFilter::Bilinear {
            flags |= FLAG_SSRT_BILINEAR_HITS;
        }
        if settings.probe.hidden_rays == epbr_core::settings::HiddenRay::FarSide {
            flags |= FLAG_PROBE_FAR_SIDE;
        }
        let e = settings.environment;
        Self {
            size: [width, height],
            focal_px,
            max_depth,
            environment: [e.x, e.y, e.z, 0.0],
            taps: settings.taps,
            reserved: 0,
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
            tail_stride: settings.tail_stride.max(1),
            material_channels: [0, 1, 2, 3],
            clip_to_view: glam::Mat4::IDENTITY.to_cols_array_2d(),
            depth_clear: [1.0, 0.0, 0.0, 0.0],
        }
    }

    /// Set the probe's frame and march limits (from [`epbr_core::reference::ProbeLookup`]'s
    /// parts, or an engine's own probe).
    pub fn with_probe(mut self, frame: &epbr_core::probe::ProbeFrame, max_distance: f32, start_cos: f32) -> Self {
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
        // 8 + 4 + 4 + 16 + 16 × 4 + 4 × 16 + 8 × 4 + 16 + 64 + 16 bytes, a multiple of 16.
        assert_eq!(std::mem::size_of::<super::GpuParams>(), 288);
    }

    #[test]
    fn wgsl_literals_round_trip() {
        for v in [1e-3f32, 1e-4, 0.04, 1e9, 0.849_321_8, std::f32::consts::FRAC_1_SQRT_2, 0.01, 2.0] {
            let s = super::wgsl_f32(v);
            assert!(s.contains('.') || s.contains('e'), "{s}");
            assert_eq!(s.parse::<f32>().ok(), Some(v), "{s}");
        }
    }
}
