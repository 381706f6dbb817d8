//! Every shader variant parses and validates with naga: a shader error fails here, on
//! the CPU, without a GPU.

#[test]
fn every_shader_variant_validates() {
    let mut variants = epbr_gpu::shaders::all_variants();
    variants.extend(epbr_gpu::shaders::raster_variants());
    assert!(variants.len() >= 6);
    for (label, src) in variants {
        let module =
            naga::front::wgsl::parse_str(&src).unwrap_or_else(|e| panic!("{label}: {}", e.emit_to_string(&src)));
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{label}: {}", e.emit_to_string(&src)));
        let entry_points: Vec<&str> = module.entry_points.iter().map(|e| e.name.as_str()).collect();
        assert!(!entry_points.is_empty(), "{label}");
    }
}

#[test]
fn entry_points_are_the_reference_pass_names() {
    let names: Vec<String> = epbr_gpu::shaders::all_variants()
        .iter()
        .flat_map(|(_, src)| {
            let m = naga::front::wgsl::parse_str(src).expect("parses");
            m.entry_points.iter().map(|e| e.name.clone()).collect::<Vec<_>>()
        })
        .collect();
    for pass in [
        "trace_mirror",
        "footprint",
        "linearize_depth",
        "blur_horizontal",
        "blur_vertical",
        "blur_exact_2d",
        "composite",
        "estimate_radiance",
        "fill_pull",
        "fill_push",
        "gather_bounce",
        "probe_import",
        "probe_import_cube",
        "probe_downsample",
        "prefilter_probe",
        "irradiance_probe",
        "tail_pull",
        "blur_tail",
        "light_direct",
        "trace_bounce",
        "filter_bounce",
        "shade_behind",
        "environment_background",
    ] {
        assert!(names.iter().any(|n| n == pass), "no entry point {pass}");
    }
}

/// `shaders/shared/interface.wgsl` is what `params.rs` generates: the uniform block, the
/// flags and the shared constants have one definition, in Rust. `EPBR_BLESS=1` rewrites
/// the file.
#[test]
fn interface_wgsl_is_generated() {
    let generated = epbr_gpu::params::interface_wgsl();
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shaders/shared/interface.wgsl");
    if std::env::var("EPBR_BLESS").is_ok_and(|v| v == "1") {
        std::fs::write(path, &generated).expect("write interface.wgsl");
    }
    assert_eq!(
        epbr_gpu::shaders::INTERFACE,
        generated,
        "shaders/shared/interface.wgsl is stale: EPBR_BLESS=1 cargo test -p epbr-gpu --test shaders"
    );
    // No shader declares what the interface defines.
    let mut names: Vec<&str> = epbr_gpu::params::FLAGS.iter().map(|f| f.0).collect();
    let shared = epbr_gpu::params::shared_constants();
    names.extend(shared.iter().map(|c| c.0));
    for (file, src) in epbr_gpu::shaders::files().into_iter().filter(|(f, _)| *f != "shared/interface.wgsl") {
        for name in &names {
            assert!(!src.contains(&format!("const {name}:")), "{file} declares {name}, which interface.wgsl defines");
        }
        assert!(!src.contains("struct Params"), "{file} declares Params");
    }
}

/// Rust and WGSL agree on the uniform block field by field: naga's layout of the generated
/// struct has Rust's offsets and size.
#[test]
fn params_fields_match_wgsl_layout() {
    let src =
        epbr_gpu::shaders::source(epbr_gpu::shaders::FOOTPRINT, epbr_gpu::shaders::StorageFormat::Rgba32Float, false);
    let module = naga::front::wgsl::parse_str(&src).expect("parses");
    let ty = module.types.iter().find(|(_, t)| t.name.as_deref() == Some("Params")).expect("Params struct").1;
    assert_eq!(ty.inner.size(module.to_ctx()) as usize, std::mem::size_of::<epbr_gpu::params::GpuParams>());
    let naga::TypeInner::Struct { members, .. } = &ty.inner else { panic!("Params is not a struct") };
    let rust = epbr_gpu::params::GpuParams::FIELDS;
    assert_eq!(members.len(), rust.len());
    for (m, (name, _, offset, _)) in members.iter().zip(rust) {
        assert_eq!(m.name.as_deref(), Some(*name));
        assert_eq!(m.offset as usize, *offset, "offset of {name}");
    }
}

/// Each pass names the shared files it needs; every import resolves, and a module holds
/// each shared file once.
#[test]
fn every_pass_declares_its_imports() {
    for (file, src) in epbr_gpu::shaders::files() {
        let imports = epbr_gpu::shaders::imports(src);
        if !["shared/common.wgsl", "shared/interface.wgsl"].contains(&file) {
            assert!(imports.contains(&"shared/common.wgsl"), "{file} does not import shared/common.wgsl");
        }
        if file == "shared/interface.wgsl" {
            continue;
        }
        let full = epbr_gpu::shaders::source(src, epbr_gpu::shaders::StorageFormat::Rgba32Float, false);
        assert_eq!(full.matches("struct Params {").count(), 1, "{file}");
    }
    // The storage switch is in the files that write intermediate layers, and resolves.
    for pass in [epbr_gpu::shaders::GGX_BLUR, epbr_gpu::shaders::TAIL] {
        let f16 = epbr_gpu::shaders::source(pass, epbr_gpu::shaders::StorageFormat::Rgba16Float, false);
        assert!(f16.contains("texture_storage_2d<rgba16float, write>") && !f16.contains("{{STORAGE_FORMAT}}"));
    }
}

/// Every entry point's bind-group layout is reflected from its WGSL (the only place the
/// binding numbers, resource types and storage formats are written): each reflects, binding
/// numbers are unique, and the storage format follows the variant.
#[test]
fn layouts_are_reflected_from_every_entry_point() {
    let mut reflected = 0;
    for (label, src) in epbr_gpu::shaders::all_variants() {
        let module = naga::front::wgsl::parse_str(&src).expect("parses");
        for e in &module.entry_points {
            let b = epbr_gpu::reflect::entry_point_bindings(&src, &e.name)
                .unwrap_or_else(|err| panic!("{label}/{}: {err}", e.name));
            assert!(!b.used.is_empty(), "{label}/{}: binds nothing", e.name);
            let mut numbers: Vec<u32> = b.used.iter().map(|x| x.binding).collect();
            numbers.dedup();
            assert_eq!(numbers.len(), b.used.len(), "{label}/{}: duplicate binding numbers", e.name);
            assert!(b.used.iter().all(|x| b.declared.contains(&x.name)));
            reflected += 1;
        }
        if label == "ggx_blur/rgba16float" {
            let b = epbr_gpu::reflect::entry_point_bindings(&src, "blur_vertical").expect("reflects");
            let dst = b.used.iter().find(|x| x.name == "dst").expect("dst");
            assert_eq!(
                dst.kind,
                epbr_gpu::reflect::BindingKind::StorageTexture { format: wgpu::TextureFormat::Rgba16Float }
            );
        }
    }
    assert!(reflected >= 19, "{reflected} entry points");
    // Unused bindings are not in an entry point's layout: build_hiz_level reads neither the
    // parameters nor the depth.
    let ssrt = epbr_gpu::shaders::source(epbr_gpu::shaders::SSRT, epbr_gpu::shaders::StorageFormat::Rgba32Float, false);
    let level = epbr_gpu::reflect::entry_point_bindings(&ssrt, "build_hiz_level").expect("reflects");
    let names: Vec<&str> = level.used.iter().map(|b| b.name.as_str()).collect();
    assert_eq!(names, ["hiz_src", "hiz_dst"]);
    assert!(epbr_gpu::reflect::entry_point_bindings(&ssrt, "no_such_pass").is_err());
}

/// Entry points without a same-named CPU twin, and where the CPU does their work.
const TWIN_EXEMPTIONS: &[(&str, &str)] = &[
    ("build_hiz_level", "ssrt: one level of the pyramid reference::build_hiz builds whole"),
    ("trace_mirror_hiz", "ssrt: reference::trace_mirror with ssrt.hiz (one function, two pipelines)"),
    ("fill_pull_base", "hole_fill: level 1 of reference::fill_pull"),
    ("tail_pull_base", "tail: level 1 of reference::tail_pull"),
    ("probe_import", "probe: epbr_core::probe::Probe::new (the sanitizing import)"),
    ("gbuffer_vertex", "gbuffer: the transform and near clip of epbr_core::raster::rasterize_where"),
    ("gbuffer_fragment", "gbuffer: the per-pixel shading of epbr_core::raster::rasterize_where"),
    ("emission_fragment", "gbuffer: the emission of epbr_core::raster::rasterize_where"),
    ("shadow_fragment", "gbuffer: the depth fill of epbr_core::lighting::shadow::ShadowMap::render"),
];

/// Each `reference/<shader>.rs` holds a CPU twin of every entry point of
/// `shaders/<shader>.wgsl`, same name, in the shader's order, or the entry point is a
/// listed exemption (which must name an entry point without a twin).
#[test]
fn reference_twins_follow_the_shaders_order() {
    let pairs = [
        ("ssrt", epbr_gpu::shaders::SSRT, include_str!("../../epbr-core/src/reference/ssrt.rs")),
        ("depth", epbr_gpu::shaders::DEPTH, include_str!("../../epbr-core/src/reference/depth.rs")),
        ("features", epbr_gpu::shaders::FEATURES, include_str!("../../epbr-core/src/reference/features.rs")),
        ("footprint", epbr_gpu::shaders::FOOTPRINT, include_str!("../../epbr-core/src/reference/footprint.rs")),
        ("ggx_blur", epbr_gpu::shaders::GGX_BLUR, include_str!("../../epbr-core/src/reference/ggx_blur.rs")),
        ("hole_fill", epbr_gpu::shaders::HOLE_FILL, include_str!("../../epbr-core/src/reference/hole_fill.rs")),
        ("composite", epbr_gpu::shaders::COMPOSITE, include_str!("../../epbr-core/src/reference/composite.rs")),
        ("probe", epbr_gpu::shaders::PROBE, include_str!("../../epbr-core/src/reference/probe.rs")),
        ("tail", epbr_gpu::shaders::TAIL, include_str!("../../epbr-core/src/reference/tail.rs")),
        ("lighting", epbr_gpu::shaders::LIGHTING, include_str!("../../epbr-core/src/reference/lighting.rs")),
        ("gbuffer", epbr_gpu::shaders::GBUFFER, include_str!("../../epbr-core/src/raster.rs")),
    ];
    assert_eq!(pairs.len(), epbr_gpu::shaders::files().iter().filter(|(f, _)| !f.starts_with("shared/")).count());
    let mut exempted = Vec::new();
    for (name, wgsl, rust) in pairs {
        // Entry points in file order: the function after each stage attribute.
        let mut starts: Vec<usize> = ["@compute", "@vertex", "@fragment"]
            .iter()
            .flat_map(|stage| wgsl.match_indices(stage).map(|(k, _)| k))
            .collect();
        starts.sort_unstable();
        let entries: Vec<&str> =
            starts.iter().filter_map(|k| wgsl[*k..].split("fn ").nth(1).and_then(|f| f.split('(').next())).collect();
        assert!(!entries.is_empty(), "{name}.wgsl has no entry point");
        let position = |f: &str| rust.find(&format!("\npub fn {f}("));
        let mut twins = Vec::new();
        for e in &entries {
            let exemption = TWIN_EXEMPTIONS.iter().find(|(x, _)| x == e);
            match (position(e), exemption) {
                (Some(p), None) => twins.push((*e, p)),
                (None, Some(_)) => exempted.push(*e),
                (Some(_), Some(_)) => panic!("{name}: {e} has a twin and an exemption"),
                (None, None) => panic!("{name}: entry point {e} has no `pub fn {e}` in reference/{name}.rs"),
            }
        }
        for w in twins.windows(2) {
            assert!(
                w[0].1 < w[1].1,
                "{name}: {} comes before {} in the shader but not in reference/{name}.rs",
                w[0].0,
                w[1].0
            );
        }
    }
    for (e, _) in TWIN_EXEMPTIONS {
        assert!(exempted.contains(e), "exemption {e} names no entry point without a twin");
    }
}
