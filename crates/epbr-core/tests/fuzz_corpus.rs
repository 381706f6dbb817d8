//! The fuzzer's corpus as regression tests: every input in `tests/fuzz/corpus` (the first
//! input of each outcome class found by `examples/fuzz_loader.rs`, and any that panicked),
//! dropped over its seed file, must load or fail with a typed error — never panic; and
//! every glTF in `tests/fuzz/gltf` (the first input of each outcome class found by
//! `examples/fuzz_gltf.rs`) must load and render, or be refused with a typed error.

use epbr_core::io::{read_camera, read_probe, FolderSource};
use epbr_core::{ChannelSource, LoadOptions};
use std::path::{Path, PathBuf};

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for e in std::fs::read_dir(from).expect("read seed") {
        let e = e.expect("entry");
        let target = to.join(e.file_name());
        if e.file_type().expect("type").is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).expect("copy");
        }
    }
}

/// Every loader that reads `work/file`; Err(message) for the first that panics.
fn loaders_do_not_panic(work: &Path, file: &Path) -> Result<usize, String> {
    let options = LoadOptions { max_pixels: 1 << 16, strict: false, camera: None, view_layer: None };
    let strict = LoadOptions { max_pixels: 1 << 16, strict: true, camera: None, view_layer: None };
    let mut typed_errors = 0;
    let mut run = |what: &str, f: &dyn Fn() -> bool| -> Result<(), String> {
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
            Ok(ok) => {
                typed_errors += usize::from(!ok);
                Ok(())
            }
            Err(_) => Err(format!("{what} panicked on {}", file.display())),
        }
    };
    if file.starts_with("multilayer") {
        let ml = work.join("multilayer/scene.exr");
        run("multi-layer load", &|| FolderSource::new(&ml).load(&options).is_ok())?;
        run("multi-layer strict load", &|| FolderSource::new(&ml).load(&strict).is_ok())?;
    } else {
        let folder = work.join("folder");
        run("folder load", &|| FolderSource::new(&folder).load(&options).is_ok())?;
        run("folder strict load", &|| FolderSource::new(&folder).load(&strict).is_ok())?;
        run("camera.json", &|| read_camera(&folder.join("camera.json")).is_ok())?;
        run("probe", &|| read_probe(&folder, &options).is_ok())?;
    }
    Ok(typed_errors)
}

#[test]
fn fuzz_corpus_never_panics() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fuzz");
    let seed = root.join("seed");
    let mut cases: Vec<PathBuf> =
        std::fs::read_dir(root.join("corpus")).expect("corpus").filter_map(|e| e.ok().map(|e| e.path())).collect();
    cases.sort();
    assert!(cases.len() >= 50, "{} corpus inputs", cases.len());
    let work = std::env::temp_dir().join(format!("epbr-fuzz-corpus-{}", std::process::id()));
    copy_dir(&seed, &work);
    // The seed itself loads, in every form.
    assert_eq!(loaders_do_not_panic(&work, Path::new("folder/camera.json")), Ok(0), "seed folder");
    assert_eq!(loaders_do_not_panic(&work, Path::new("multilayer/scene.exr")), Ok(0), "seed multi-layer");
    std::panic::set_hook(Box::new(|_| {}));
    let mut typed = 0;
    let mut failures = Vec::new();
    for case in &cases {
        let name = case.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        // NNNN_dir__file or panic_NNNN_dir__file.
        let target = name.split_once('_').map(|(_, t)| t.trim_start_matches(|c: char| c.is_ascii_digit() || c == '_'));
        let Some(target) = target.map(|t| PathBuf::from(t.replace("__", "/"))) else { continue };
        let original =
            std::fs::read(work.join(&target)).unwrap_or_else(|_| panic!("{name}: no seed file {}", target.display()));
        std::fs::write(work.join(&target), std::fs::read(case).expect("case")).expect("write");
        match loaders_do_not_panic(&work, &target) {
            Ok(n) => typed += n,
            Err(e) => failures.push(format!("{name}: {e}")),
        }
        std::fs::write(work.join(&target), original).expect("restore");
    }
    let _ = std::panic::take_hook();
    let _ = std::fs::remove_dir_all(&work);
    println!("{} corpus inputs, {typed} typed errors, {} panics", cases.len(), failures.len());
    assert!(failures.is_empty(), "{failures:#?}");
    assert!(typed > 0, "the corpus holds inputs the loaders refuse");
}

#[test]
fn gltf_fuzz_corpus_loads_and_renders_or_is_refused() {
    use epbr_core::lighting::shadow::ShadowSettings;
    use epbr_core::lighting::LightingSettings;
    use epbr_core::render::{GltfSource, RenderOptions};
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fuzz/gltf");
    let mut cases: Vec<PathBuf> =
        std::fs::read_dir(&root).expect("gltf corpus").filter_map(|e| e.ok().map(|e| e.path())).collect();
    cases.sort();
    assert!(cases.len() >= 40, "{} glTF corpus inputs", cases.len());
    let options = RenderOptions {
        size: Some((24, 16)),
        lighting: LightingSettings {
            shadows: ShadowSettings { resolution: 32, ..Default::default() },
            ..Default::default()
        },
        ..Default::default()
    };
    std::panic::set_hook(Box::new(|_| {}));
    let (mut rendered, mut refused, mut panics) = (0, 0, Vec::new());
    for case in &cases {
        let source = GltfSource::new(case, options.clone());
        match std::panic::catch_unwind(|| source.render(&LoadOptions::default()).map(|r| r.loaded.scene.channels.len()))
        {
            Ok(Ok(n)) => {
                assert_eq!(n, 24 * 16, "{}", case.display());
                rendered += 1;
            }
            Ok(Err(_)) => refused += 1,
            Err(_) => panics.push(case.display().to_string()),
        }
    }
    let _ = std::panic::take_hook();
    println!("{} glTF corpus inputs: {rendered} rendered, {refused} refused, {} panics", cases.len(), panics.len());
    assert!(panics.is_empty(), "{panics:#?}");
    assert!(rendered >= 50 && refused >= 30, "{rendered} rendered, {refused} refused");
}
