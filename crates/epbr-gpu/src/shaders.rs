//! WGSL sources: one file per pass in `shaders/`, with `shaders/shared/common.wgsl`
//! prepended, and the two variant switches resolved.

/// Shared code prepended to every pass.
pub const COMMON: &str = include_str!("../../../shaders/shared/common.wgsl");
/// The `footprint` pass.
pub const FOOTPRINT: &str = include_str!("../../../shaders/footprint.wgsl");
/// The `blur_vertical` / `blur_horizontal` passes.
pub const GGX_BLUR: &str = include_str!("../../../shaders/ggx_blur.wgsl");
/// The `composite` / `estimate_radiance` passes.
pub const COMPOSITE: &str = include_str!("../../../shaders/composite.wgsl");
/// The `trace_mirror`, `build_hiz` and `gather_bounce` passes.
pub const SSRT: &str = include_str!("../../../shaders/ssrt.wgsl");
/// The split-sum table lookup shared by the passes that read the tables.
pub const LUT_SHARED: &str = include_str!("../../../shaders/shared/lut.wgsl");
/// The kernel profile shared by the blurs and the tail.
pub const KERNEL_SHARED: &str = include_str!("../../../shaders/shared/kernel.wgsl");
/// Probe lookups shared by the passes that read the radiance probe.
pub const PROBE_SHARED: &str = include_str!("../../../shaders/shared/probe.wgsl");
/// The `probe_import`, `probe_import_cube`, `probe_downsample` and `prefilter_probe` passes.
pub const PROBE: &str = include_str!("../../../shaders/probe.wgsl");
/// The `tail_pull_base` / `tail_pull` / `blur_tail` passes (the lobe's tail, multi-scale).
pub const TAIL: &str = include_str!("../../../shaders/tail.wgsl");
/// The `fill_pull_base` / `fill_pull` / `fill_push` passes (pull-push hole filling).
pub const HOLE_FILL: &str = include_str!("../../../shaders/hole_fill.wgsl");

/// Storage format of intermediate layers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StorageFormat {
    /// 32-bit float.
    Rgba32Float,
    /// 16-bit float (values clamped to 65504 before the store).
    Rgba16Float,
}

impl StorageFormat {
    /// The WGSL spelling.
    pub fn wgsl(self) -> &'static str {
        match self {
            StorageFormat::Rgba32Float => "rgba32float",
            StorageFormat::Rgba16Float => "rgba16float",
        }
    }
}

/// Keep or drop the `// #if LAYERS` … `// #endif` blocks.
fn resolve_layers(src: &str, layers: bool) -> String {
    let mut out = String::with_capacity(src.len());
    let mut keep = true;
    for line in src.lines() {
        match line.trim() {
            "// #if LAYERS" => keep = layers,
            "// #endif" => keep = true,
            _ if keep => {
                out.push_str(line);
                out.push('\n');
            }
            _ => {}
        }
    }
    out
}

/// `src` with every `from` replaced by `to`; panics when `from` is absent, so an edit of
/// the shader that removes a substitution target fails every build of that module (and the
/// CPU-only naga test) instead of silently compiling the other variant.
fn substitute(src: &str, from: &str, to: &str) -> String {
    assert!(src.contains(from), "shader substitution target `{from}` is missing");
    src.replace(from, to)
}

/// The full source of a pass: common code + the pass with variants resolved.
pub fn source(pass: &str, storage: StorageFormat, layers: bool) -> String {
    let resolved = resolve_layers(pass, layers);
    let body = if pass == GGX_BLUR || pass == TAIL {
        substitute(&resolved, "{{STORAGE_FORMAT}}", storage.wgsl())
    } else {
        resolved
    };
    let lut = if pass == SSRT || pass == COMPOSITE { LUT_SHARED } else { "" };
    let probe = if pass == SSRT || pass == PROBE { PROBE_SHARED } else { "" };
    let kernel = if pass == GGX_BLUR || pass == TAIL { KERNEL_SHARED } else { "" };
    format!("{COMMON}\n{lut}\n{probe}\n{kernel}\n{body}")
}

/// The blur passes with f16 accumulators (`Precision::F16Arithmetic`): `enable f16;`
/// first, `alias acc = f16`. Needs the device feature `SHADER_F16`.
pub fn source_f16_accumulator(pass: &str, storage: StorageFormat) -> String {
    let src = substitute(&source(pass, storage, false), "alias acc = f32;", "alias acc = f16;");
    format!("enable f16;\n{src}")
}

/// Every shader module the pipeline can build, with a label: the list the naga test
/// validates.
pub fn all_variants() -> Vec<(String, String)> {
    let mut v = vec![("footprint".to_string(), source(FOOTPRINT, StorageFormat::Rgba32Float, false))];
    v.push(("ssrt".into(), source(SSRT, StorageFormat::Rgba32Float, false)));
    v.push(("hole_fill".into(), source(HOLE_FILL, StorageFormat::Rgba32Float, false)));
    v.push(("probe".into(), source(PROBE, StorageFormat::Rgba32Float, false)));
    for s in [StorageFormat::Rgba32Float, StorageFormat::Rgba16Float] {
        v.push((format!("ggx_blur/{}", s.wgsl()), source(GGX_BLUR, s, false)));
    }
    v.push(("ggx_blur/f16-accumulator".into(), source_f16_accumulator(GGX_BLUR, StorageFormat::Rgba16Float)));
    for s in [StorageFormat::Rgba32Float, StorageFormat::Rgba16Float] {
        v.push((format!("tail/{}", s.wgsl()), source(TAIL, s, false)));
    }
    for layers in [false, true] {
        v.push((format!("composite/layers={layers}"), source(COMPOSITE, StorageFormat::Rgba32Float, layers)));
    }
    v
}
