//! Every shader variant parses and validates with naga: a shader error fails here, on
//! the CPU, without a GPU.

#[test]
fn every_shader_variant_validates() {
    let variants = epbr_gpu::shaders::all_variants();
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
    ] {
        assert!(names.iter().any(|n| n == pass), "no entry point {pass}");
    }
}

#[test]
fn params_block_matches_wgsl_size() {
    let src =
        epbr_gpu::shaders::source(epbr_gpu::shaders::FOOTPRINT, epbr_gpu::shaders::StorageFormat::Rgba32Float, false);
    let module = naga::front::wgsl::parse_str(&src).expect("parses");
    let ty = module.types.iter().find(|(_, t)| t.name.as_deref() == Some("Params")).expect("Params struct").1;
    let size = ty.inner.size(module.to_ctx());
    assert_eq!(size as usize, std::mem::size_of::<epbr_gpu::params::GpuParams>());
}

/// Rust and WGSL agree on the uniform block field by field, and on every flag bit.
#[test]
fn params_fields_and_flags_match_wgsl() {
    let src =
        epbr_gpu::shaders::source(epbr_gpu::shaders::FOOTPRINT, epbr_gpu::shaders::StorageFormat::Rgba32Float, false);
    let module = naga::front::wgsl::parse_str(&src).expect("parses");
    let ty = module.types.iter().find(|(_, t)| t.name.as_deref() == Some("Params")).expect("Params struct").1;
    let naga::TypeInner::Struct { members, .. } = &ty.inner else { panic!("Params is not a struct") };
    let rust = epbr_gpu::params::field_offsets();
    for (name, offset) in &rust {
        let wgsl_name = if *name == "pad" { "pad0" } else { name };
        let m = members
            .iter()
            .find(|m| m.name.as_deref() == Some(wgsl_name))
            .unwrap_or_else(|| panic!("WGSL Params has no member {wgsl_name}"));
        assert_eq!(m.offset as usize, *offset, "offset of {name}");
    }
    // Every WGSL member is a Rust field (or part of the padding).
    for m in members {
        let n = m.name.as_deref().unwrap_or("");
        assert!(n.starts_with("pad") || rust.iter().any(|(r, _)| *r == n), "Rust GpuParams lacks {n}");
    }
    let common = epbr_gpu::shaders::COMMON;
    for (name, value) in epbr_gpu::params::FLAGS {
        let decl = format!("const {name}: u32 = {value}u;");
        assert!(common.contains(&decl), "common.wgsl lacks `{decl}`");
    }
    let declared = common.matches("const FLAG_").count();
    assert_eq!(declared, epbr_gpu::params::FLAGS.len(), "common.wgsl declares flags Rust does not have");
}
