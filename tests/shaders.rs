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
