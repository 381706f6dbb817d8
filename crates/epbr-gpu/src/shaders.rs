//! WGSL sources: one file per pass in `shaders/`, shared code in `shaders/shared/`. Each
//! file names the shared files it needs with `// #import shared/<file>.wgsl` lines, which
//! are resolved here (depth first, each file once, before the file that imports it), and
//! the variant switches (`{{STORAGE_FORMAT}}`, `// #if LAYERS`) are resolved per pipeline.

/// Frame parameters' binding, camera rays and BSDF helpers (imported by every pass).
pub const COMMON: &str = include_str!("../../../shaders/shared/common.wgsl");
/// The uniform block, flag bits and shared constants, generated from `params.rs`.
pub const INTERFACE: &str = include_str!("../../../shaders/shared/interface.wgsl");
/// The `linearize_depth` pass (an engine's hardware depth buffer to distances).
pub const DEPTH: &str = include_str!("../../../shaders/depth.wgsl");
/// The `measure_features` pass (what the frame's pixels hold, checked against the stated
/// features).
pub const FEATURES: &str = include_str!("../../../shaders/features.wgsl");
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
/// The engine path's raster passes: `gbuffer_vertex` with `gbuffer_fragment` (a G-buffer)
/// or `shadow_fragment` (a shadow map).
pub const GBUFFER: &str = include_str!("../../../shaders/gbuffer.wgsl");
/// The engine path's lighting passes: `light_direct`, `trace_bounce`, `filter_bounce`,
/// `shade_behind`, `environment_background`.
pub const LIGHTING: &str = include_str!("../../../shaders/lighting.wgsl");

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

/// Every WGSL file by its path under `shaders/`: the passes, then the shared files.
pub fn files() -> [(&'static str, &'static str); 16] {
    [
        ("composite.wgsl", COMPOSITE),
        ("depth.wgsl", DEPTH),
        ("features.wgsl", FEATURES),
        ("footprint.wgsl", FOOTPRINT),
        ("gbuffer.wgsl", GBUFFER),
        ("ggx_blur.wgsl", GGX_BLUR),
        ("hole_fill.wgsl", HOLE_FILL),
        ("lighting.wgsl", LIGHTING),
        ("probe.wgsl", PROBE),
        ("ssrt.wgsl", SSRT),
        ("tail.wgsl", TAIL),
        ("shared/common.wgsl", COMMON),
        ("shared/interface.wgsl", INTERFACE),
        ("shared/lut.wgsl", LUT_SHARED),
        ("shared/kernel.wgsl", KERNEL_SHARED),
        ("shared/probe.wgsl", PROBE_SHARED),
    ]
}

/// The shared file `shared/<name>.wgsl`, for `// #import` lines.
fn shared_file(path: &str) -> Option<&'static str> {
    Some(match path {
        "shared/common.wgsl" => COMMON,
        "shared/interface.wgsl" => INTERFACE,
        "shared/lut.wgsl" => LUT_SHARED,
        "shared/kernel.wgsl" => KERNEL_SHARED,
        "shared/probe.wgsl" => PROBE_SHARED,
        _ => return None,
    })
}

/// The `// #import` paths of a file, in order.
pub fn imports(src: &str) -> Vec<&str> {
    src.lines().filter_map(|l| l.trim().strip_prefix("// #import ")).map(str::trim).collect()
}

/// `src` after the shared files it imports (recursively, each once), into `out`.
fn append_with_imports(src: &str, seen: &mut Vec<String>, out: &mut String) {
    for path in imports(src) {
        let Some(file) = shared_file(path) else {
            panic!("shader imports `{path}`, which is not a shared file");
        };
        if !seen.iter().any(|p| p == path) {
            seen.push(path.to_string());
            append_with_imports(file, seen, out);
        }
    }
    out.push_str(src);
    out.push('\n');
}

/// The full source of a pass: its imports, then the pass with variants resolved.
pub fn source(pass: &str, storage: StorageFormat, layers: bool) -> String {
    // The passes that write intermediate layers name their format `{{STORAGE_FORMAT}}`
    // (checked by the shader tests); the others have none to replace.
    let body = resolve_layers(pass, layers).replace("{{STORAGE_FORMAT}}", storage.wgsl());
    let mut out = String::new();
    append_with_imports(&body, &mut Vec::new(), &mut out);
    out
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
    v.push(("depth".into(), source(DEPTH, StorageFormat::Rgba32Float, false)));
    v.push(("features".into(), source(FEATURES, StorageFormat::Rgba32Float, false)));
    v.push(("hole_fill".into(), source(HOLE_FILL, StorageFormat::Rgba32Float, false)));
    v.push(("probe".into(), source(PROBE, StorageFormat::Rgba32Float, false)));
    v.push(("lighting".into(), source(LIGHTING, StorageFormat::Rgba32Float, false)));
    for s in [StorageFormat::Rgba32Float, StorageFormat::Rgba16Float] {
        v.push((format!("ggx_blur/{}", s.wgsl()), source(GGX_BLUR, s, false)));
    }
    v.push(("ggx_blur/f16-accumulator".into(), source_f16_accumulator(GGX_BLUR, StorageFormat::Rgba16Float)));
    for s in [StorageFormat::Rgba32Float, StorageFormat::Rgba16Float] {
        v.push((format!("tail/{}", s.wgsl()), source(TAIL, s, false)));
    }
    for layers in [false, true] {
        for s in [StorageFormat::Rgba32Float, StorageFormat::Rgba16Float] {
            v.push((format!("composite/layers={layers}/{}", s.wgsl()), source(COMPOSITE, s, layers)));
        }
    }
    v
}

/// The raster modules (vertex and fragment stages, two bind groups, explicit layouts in
/// `render/gbuffer.rs`): validated by the naga test beside [`all_variants`].
pub fn raster_variants() -> Vec<(String, String)> {
    vec![("gbuffer".to_string(), source(GBUFFER, StorageFormat::Rgba32Float, false))]
}
