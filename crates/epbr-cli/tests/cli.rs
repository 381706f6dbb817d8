//! The `epbr` command line: it composites, and bad input gets a clear error naming the
//! file and the problem, a non-zero exit, and no output file, not even a partial one.

#[path = "../../../tests/common/mod.rs"]
mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn epbr() -> Command {
    Command::new(env!("CARGO_BIN_EXE_epbr"))
}

/// A small valid channel folder.
fn scene_folder(dir: &Path) -> PathBuf {
    let scene = epbr_core::synthetic::scene(16, 12);
    let path = dir.join("scene");
    epbr_core::io::write_folder(&path, &scene.camera, &scene.channels).expect("write folder");
    path
}

/// Run and expect failure with exit code 1; returns stderr. Asserts no file appeared in
/// `out_dir`.
fn fails(args: &[&str], out_dir: &Path) -> String {
    fails_with(1, args, out_dir)
}

/// Run and expect failure with exit code `code` (1: input/output, 2: usage); returns
/// stderr. Asserts no file appeared in `out_dir`.
fn fails_with(code: i32, args: &[&str], out_dir: &Path) -> String {
    let before: Vec<_> =
        std::fs::read_dir(out_dir).map(|d| d.filter_map(|e| e.ok()).map(|e| e.path()).collect()).unwrap_or_default();
    let out = epbr().args(args).output().expect("run epbr");
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success(), "expected failure for {args:?}, stderr: {stderr}");
    assert_eq!(out.status.code(), Some(code), "{stderr}");
    let after: Vec<_> =
        std::fs::read_dir(out_dir).map(|d| d.filter_map(|e| e.ok()).map(|e| e.path()).collect()).unwrap_or_default();
    assert_eq!(before.len(), after.len(), "output left behind: {after:?}");
    stderr
}

#[test]
fn composites_a_folder_to_exr_and_png() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene = scene_folder(tmp.path());
    for (name, extra) in [
        ("out.exr", vec!["--backend", "cpu"]),
        ("out.png", vec!["--backend", "cpu", "--exposure", "1"]),
        ("half.exr", vec!["--backend", "cpu", "--half"]),
    ] {
        let out = tmp.path().join(name);
        let mut args = vec!["composite", scene.to_str().expect("utf8"), "-o", out.to_str().expect("utf8")];
        args.extend(extra);
        let status = epbr().args(&args).output().expect("run");
        assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
        assert!(out.metadata().expect("written").len() > 100);
    }
    let (w, h, px) = epbr_core::io::read_rgb_exr(&tmp.path().join("out.exr"), 1 << 20).expect("read back");
    assert_eq!((w, h), (16, 12));
    assert!(px.iter().all(|p| p.is_finite()) && px.iter().any(|p| p.max_element() > 0.0));
}

#[test]
fn gpu_and_cpu_backends_agree() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene = scene_folder(tmp.path());
    let (gpu, cpu) = (tmp.path().join("gpu.exr"), tmp.path().join("cpu.exr"));
    let run = |backend: &str, out: &Path| {
        epbr()
            .args(["composite", scene.to_str().expect("utf8"), "-o", out.to_str().expect("utf8"), "--backend", backend])
            .output()
            .expect("run")
    };
    let g = run("gpu", &gpu);
    if !g.status.success() {
        let err = String::from_utf8_lossy(&g.stderr);
        assert!(std::env::var("EPBR_REQUIRE_GPU").is_err(), "gpu backend failed: {err}");
        eprintln!("skipping: {err}");
        return;
    }
    assert!(run("cpu", &cpu).status.success());
    let a = epbr_core::io::read_rgb_exr(&gpu, 1 << 20).expect("gpu").2;
    let b = epbr_core::io::read_rgb_exr(&cpu, 1 << 20).expect("cpu").2;
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| ((*x - *y).abs() / (y.abs() + glam::Vec3::splat(1e-3))).max_element())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-2, "worst relative difference {worst}");
}

/// Without an adapter (`WGPU_BACKEND` naming one that is not built in), `--backend gpu` is
/// an error that writes nothing, whether the engine opens while the first frame decodes
/// (`--prefetch`, the default) or before it; without `--backend` the CPU reference
/// composites the frame and says so.
#[test]
fn no_adapter_is_an_error_with_backend_gpu_and_a_said_fallback_without() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene = scene_folder(tmp.path());
    let out_dir = tmp.path().join("out");
    std::fs::create_dir_all(&out_dir).expect("out dir");
    let out = out_dir.join("a.exr");
    let (scene, out_path) = (scene.to_str().expect("utf8"), out.to_str().expect("utf8"));
    for prefetch in ["0", "2"] {
        let args = ["composite", scene, "-o", out_path, "--backend", "gpu", "--prefetch", prefetch];
        let before = std::fs::read_dir(&out_dir).expect("out dir").count();
        let run = epbr().args(args).env("WGPU_BACKEND", "metal").output().expect("run epbr");
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(1), "--prefetch {prefetch}: {stderr}");
        assert!(stderr.contains("--backend gpu") && stderr.contains("no GPU adapter"), "{stderr}");
        assert_eq!(std::fs::read_dir(&out_dir).expect("out dir").count(), before, "output left behind");
    }
    let run = epbr().args(["composite", scene, "-o", out_path]).env("WGPU_BACKEND", "metal").output().expect("run");
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(stderr.contains("compositing on the CPU reference instead"), "{stderr}");
    let (w, h, _) = epbr_core::io::read_rgb_exr(&out, 1 << 20).expect("read back");
    assert_eq!((w, h), (16, 12));
}

#[test]
fn material_edits_change_the_image_and_respect_the_mask() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene = scene_folder(tmp.path());
    let base = tmp.path().join("base.exr");
    let rough = tmp.path().join("rough.exr");
    let masked = tmp.path().join("masked.exr");
    let s = scene.to_str().expect("utf8");
    assert!(epbr()
        .args(["composite", s, "-o", base.to_str().expect("utf8"), "--backend", "cpu"])
        .status()
        .expect("run")
        .success());
    assert!(epbr()
        .args([
            "composite",
            s,
            "-o",
            rough.to_str().expect("utf8"),
            "--backend",
            "cpu",
            "--set",
            "roughness=1",
            "--set",
            "transparency=0"
        ])
        .status()
        .expect("run")
        .success());
    // An all-black mask: the edit has no effect.
    let mask = tmp.path().join("mask.png");
    epbr_core::io::write_png_bytes(&mask, 16, 12, vec![0; 16 * 12 * 3]).expect("mask");
    assert!(epbr()
        .args([
            "composite",
            s,
            "-o",
            masked.to_str().expect("utf8"),
            "--backend",
            "cpu",
            "--set",
            "roughness=1",
            "--mask",
            mask.to_str().expect("utf8")
        ])
        .status()
        .expect("run")
        .success());
    let read = |p: &Path| epbr_core::io::read_rgb_exr(p, 1 << 20).expect("read").2;
    let (b, r, m) = (read(&base), read(&rough), read(&masked));
    let diff = |x: &[glam::Vec3], y: &[glam::Vec3]| {
        x.iter().zip(y).map(|(a, b)| (*a - *b).abs().max_element()).fold(0.0f32, f32::max)
    };
    assert!(diff(&b, &r) > 1e-3, "edit changed nothing");
    assert_eq!(diff(&b, &m), 0.0, "a zero mask must leave the image unchanged");
}

#[test]
fn layers_and_contact_sheet() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene = scene_folder(tmp.path());
    let layers = tmp.path().join("layers");
    let out = tmp.path().join("out.exr");
    let st = epbr()
        .args([
            "composite",
            scene.to_str().expect("utf8"),
            "-o",
            out.to_str().expect("utf8"),
            "--backend",
            "cpu",
            "--layers",
            layers.to_str().expect("utf8"),
        ])
        .output()
        .expect("run");
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    for f in ["scene_diffuse.exr", "scene_specular.exr", "scene_transmission.exr", "scene_contact_sheet.png"] {
        assert!(layers.join(f).exists(), "{f}");
    }
}

#[test]
fn batch_writes_a_folder_and_reports_failures() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene = scene_folder(tmp.path());
    let bad = tmp.path().join("empty");
    std::fs::create_dir(&bad).expect("mkdir");
    let outdir = tmp.path().join("renders");
    std::fs::create_dir(&outdir).expect("mkdir");
    let out = epbr()
        .args([
            "composite",
            scene.to_str().expect("utf8"),
            bad.to_str().expect("utf8"),
            "-o",
            outdir.to_str().expect("utf8"),
            "--backend",
            "cpu",
            "--format",
            "png",
        ])
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(outdir.join("scene.png").exists(), "the good item still completes");
    assert!(stderr.contains("1 of 2 composited"), "{stderr}");
    assert!(stderr.contains("albedo"), "{stderr}");
}

/// A channel folder without a mirror channel, with a radiance probe.
fn traced_folder_with_probe(dir: &Path) -> PathBuf {
    let mut scene = epbr_core::synthetic::scene(24, 16);
    scene.channels.mirror = None;
    scene.channels.mirror_distance = None;
    scene.channels.radiance = None;
    let path = dir.join("traced");
    epbr_core::io::write_folder(&path, &scene.camera, &scene.channels).expect("write folder");
    epbr_core::io::write_probe(&path, &epbr_core::synthetic::probe(32, 16)).expect("write probe");
    path
}

#[test]
fn traced_scenes_use_the_probe_and_say_so() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene = traced_folder_with_probe(tmp.path());
    let s = scene.to_str().expect("utf8");
    let out = epbr().args(["info", s, "--json"]).output().expect("run");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(j["mirror_rays_leaving_the_screen"], "ProbeParallax");
    assert_eq!(j["probe"]["width"], 32);
    let text = String::from_utf8_lossy(&epbr().args(["info", s]).output().expect("run").stdout).to_string();
    assert!(text.contains("radiance probe: 32x16") && text.contains("parallax-corrected"), "{text}");
    // GPU and CPU agree with the probe; without it (and with a constant sky) the image changes.
    let run = |name: &str, extra: &[&str]| {
        let o = tmp.path().join(name);
        let mut args = vec!["composite", s, "-o", o.to_str().expect("utf8")];
        args.extend(extra);
        let r = epbr().args(&args).output().expect("run");
        assert!(r.status.success(), "{extra:?}: {}", String::from_utf8_lossy(&r.stderr));
        epbr_core::io::read_rgb_exr(&o, 1 << 20).expect("read").2
    };
    let gpu = run("gpu.exr", &["--quality", "reference"]);
    let cpu = run("cpu.exr", &["--quality", "reference", "--backend", "cpu"]);
    let peak = cpu.iter().map(|p| p.max_element()).fold(0.0f32, f32::max);
    let worst = gpu.iter().zip(&cpu).map(|(g, c)| (*g - *c).abs().max_element()).fold(0.0f32, f32::max);
    assert!(worst <= 1e-2 * peak, "GPU and CPU differ by {worst} (peak {peak})");
    let no_probe = run("no_probe.exr", &["--backend", "cpu", "--no-probe"]);
    let sky = run("sky.exr", &["--backend", "cpu", "--no-probe", "--environment", "5,5,5"]);
    let default = run("default.exr", &["--backend", "cpu"]);
    let differs =
        |a: &[glam::Vec3], b: &[glam::Vec3]| a.iter().zip(b).any(|(x, y)| (*x - *y).abs().max_element() > 1e-3);
    assert!(differs(&default, &no_probe), "the probe changes what misses return");
    assert!(differs(&no_probe, &sky), "--environment changes what misses return without a probe");
    let one = run("one.exr", &["--backend", "cpu", "--no-probe", "--bounces", "1"]);
    assert!(differs(&no_probe, &one), "a second bounce changes the image");
    // A probe missing its description is refused with the file named, and no output.
    std::fs::remove_file(scene.join("environment.json")).expect("rm");
    let out_dir = tmp.path().join("bad_out");
    std::fs::create_dir_all(&out_dir).expect("mkdir");
    let o = out_dir.join("x.exr");
    let err = fails(&["composite", s, "-o", o.to_str().expect("utf8"), "--backend", "cpu"], &out_dir);
    assert!(err.contains("environment.json"), "{err}");
    std::fs::write(scene.join("environment.json"), r#"{"projection": "cube", "position": [0, 0, 0]}"#).expect("write");
    let err = fails(&["composite", s, "-o", o.to_str().expect("utf8"), "--backend", "cpu"], &out_dir);
    assert!(err.contains("environment.json") && err.contains("equirect"), "{err}");
}

#[test]
fn info_reports_channels_and_passes() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene = scene_folder(tmp.path());
    let out = epbr().args(["info", scene.to_str().expect("utf8"), "--json"]).output().expect("run");
    assert!(out.status.success());
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(j["width"], 16);
    let steps: Vec<String> = j["plan"]["steps"]
        .as_array()
        .expect("steps")
        .iter()
        .map(|s| s["pass"].as_str().unwrap_or("").to_string())
        .collect();
    assert!(steps.contains(&"Composite".to_string()));
    assert!(!steps.contains(&"TraceMirror".to_string()), "mirror is given");
}

#[test]
fn bad_inputs_fail_clearly_and_leave_nothing() {
    let tmp = tempfile::tempdir().expect("tmp");
    let t = tmp.path();
    let out = t.join("out.exr");
    let o = out.to_str().expect("utf8");
    let cpu = ["--backend", "cpu"];
    let run = |dir: &Path, extra: &[&str]| {
        let mut a = vec!["composite", dir.to_str().expect("utf8"), "-o", o];
        a.extend_from_slice(&cpu);
        a.extend_from_slice(extra);
        fails(&a, t)
    };

    // Missing folder.
    let e = run(&t.join("nope"), &[]);
    assert!(e.contains("nope"), "{e}");

    // Folder without albedo.
    let s = scene_folder(&t.join("a"));
    std::fs::remove_file(s.join("albedo.exr")).expect("rm");
    let e = run(&s, &[]);
    assert!(e.contains("albedo") && e.contains("basecolor"), "{e}");

    // A non-EXR file named .exr.
    let s = scene_folder(&t.join("b"));
    std::fs::write(s.join("roughness.exr"), b"this is not an exr file").expect("write");
    let e = run(&s, &[]);
    assert!(e.contains("roughness.exr") && e.contains("not a readable EXR"), "{e}");

    // A truncated EXR.
    let s = scene_folder(&t.join("c"));
    let bytes = std::fs::read(s.join("albedo.exr")).expect("read");
    std::fs::write(s.join("albedo.exr"), &bytes[..bytes.len() / 2]).expect("write");
    let e = run(&s, &[]);
    assert!(e.contains("albedo.exr"), "{e}");

    // Channels of different sizes.
    let s = scene_folder(&t.join("d"));
    epbr_core::io::write_scalar_exr(&s.join("roughness.exr"), 5, 5, "Y", &[0.5; 25]).expect("write");
    let e = run(&s, &[]);
    assert!(e.contains("roughness.exr") && e.contains("5x5"), "{e}");

    // A 2-channel file where RGB is expected.
    let s = scene_folder(&t.join("e"));
    {
        use exr::prelude::*;
        let chs = AnyChannels::sort(
            vec![
                AnyChannel::new("R", FlatSamples::F32(vec![0.5; 192])),
                AnyChannel::new("G", FlatSamples::F32(vec![0.5; 192])),
            ]
            .into_iter()
            .collect(),
        );
        Image::from_layer(Layer::new((16, 12), LayerAttributes::default(), Encoding::FAST_LOSSLESS, chs))
            .write()
            .to_file(s.join("irradiance.exr"))
            .expect("write");
    }
    let e = run(&s, &[]);
    assert!(e.contains("irradiance.exr") && e.contains("2 channels"), "{e}");

    // A header claiming 100000×100000 pixels, refused before allocating.
    let s = scene_folder(&t.join("f"));
    let huge = s.join("metallic.exr");
    let mut bytes = std::fs::read(&huge).expect("read");
    let key = b"dataWindow\0box2i\0";
    let at = bytes.windows(key.len()).position(|w| w == key).expect("dataWindow attribute") + key.len() + 4;
    for (k, v) in [0i32, 0, 99_999, 99_999].iter().enumerate() {
        bytes[at + 4 * k..at + 4 * k + 4].copy_from_slice(&v.to_le_bytes());
    }
    std::fs::write(&huge, bytes).expect("write");
    let e = run(&s, &["--max-pixels", "1000000"]);
    assert!(e.contains("metallic.exr") && e.contains("100000x100000"), "{e}");

    // NaN pixels: sanitized and reported; --strict refuses them.
    let s = scene_folder(&t.join("g"));
    let mut r = vec![0.5f32; 192];
    r[3] = f32::NAN;
    r[4] = f32::INFINITY;
    epbr_core::io::write_scalar_exr(&s.join("roughness.exr"), 16, 12, "Y", &r).expect("write");
    let e = run(&s, &["--strict"]);
    assert!(e.contains("roughness.exr") && e.contains("2 NaN/Inf"), "{e}");
    let ok = epbr().args(["composite", s.to_str().expect("utf8"), "-o", o, "--backend", "cpu"]).output().expect("run");
    assert!(ok.status.success());
    assert!(String::from_utf8_lossy(&ok.stderr).contains("roughness: 2 NaN/Inf values sanitized"));
    std::fs::remove_file(&out).expect("rm");

    // Malformed camera.json.
    let s = scene_folder(&t.join("h"));
    std::fs::write(s.join("camera.json"), "{ \"fov_y_deg\": 40 ").expect("write");
    let e = run(&s, &[]);
    assert!(e.contains("camera.json") && e.contains("malformed"), "{e}");

    // No camera.json: refused with what to write, no conventions guessed.
    let s = scene_folder(&t.join("h2"));
    std::fs::remove_file(s.join("camera.json")).expect("rm");
    let e = run(&s, &[]);
    assert!(e.contains("camera.json") && e.contains("fov_y_deg") && e.contains("normal_space"), "{e}");

    // A beauty-like color.exr is not taken for the albedo.
    let s = scene_folder(&t.join("h3"));
    std::fs::rename(s.join("albedo.exr"), s.join("color.exr")).expect("mv");
    let e = run(&s, &[]);
    assert!(e.contains("albedo"), "{e}");

    // Output path in a missing folder.
    let s = scene_folder(&t.join("i"));
    let e = fails(
        &[
            "composite",
            s.to_str().expect("utf8"),
            "-o",
            t.join("missing/out.exr").to_str().expect("utf8"),
            "--backend",
            "cpu",
        ],
        t,
    );
    assert!(e.contains("does not exist"), "{e}");

    // An existing output is overwritten only with --force.
    std::fs::write(&out, b"keep me").expect("write");
    let e = fails(&["composite", s.to_str().expect("utf8"), "-o", o, "--backend", "cpu"], t);
    assert!(e.contains("already exists"), "{e}");
    assert_eq!(std::fs::read(&out).expect("read"), b"keep me");
    assert!(epbr()
        .args(["composite", s.to_str().expect("utf8"), "-o", o, "--backend", "cpu", "--force"])
        .status()
        .expect("run")
        .success());
}

#[test]
fn multi_layer_exr_is_a_scene() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene = epbr_core::synthetic::scene(8, 6);
    let c = &scene.channels;
    let file = tmp.path().join("frame.exr");
    {
        use exr::prelude::*;
        let rgb = |name: &str, v: &[glam::Vec3]| {
            let chs = AnyChannels::sort(
                ["R", "G", "B"]
                    .iter()
                    .enumerate()
                    .map(|(k, n)| AnyChannel::new(*n, FlatSamples::F32(v.iter().map(|p| p[k]).collect())))
                    .collect(),
            );
            Layer::new((8, 6), LayerAttributes::named(name), Encoding::FAST_LOSSLESS, chs)
        };
        let y = |name: &str, v: &[f32]| {
            let chs = AnyChannels::sort(std::iter::once(AnyChannel::new("Y", FlatSamples::F32(v.to_vec()))).collect());
            Layer::new((8, 6), LayerAttributes::named(name), Encoding::FAST_LOSSLESS, chs)
        };
        let layers = vec![
            rgb("albedo", &c.albedo),
            rgb("normal", &c.normal),
            y("depth", &c.depth),
            y("roughness", &c.roughness),
            rgb("irradiance", &c.irradiance),
            rgb("mirror", c.mirror.as_ref().expect("mirror")),
        ];
        Image::from_layers(ImageAttributes::new(IntegerBounds::from_dimensions((8, 6))), layers)
            .write()
            .to_file(&file)
            .expect("write");
    }
    std::fs::write(
        tmp.path().join("camera.json"),
        r#"{"fov_y_deg": 45, "camera_to_world": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "normal_space": "camera", "depth": "distance"}"#,
    )
    .expect("camera");
    let out = tmp.path().join("out.exr");
    let st = epbr()
        .args(["composite", file.to_str().expect("utf8"), "-o", out.to_str().expect("utf8"), "--backend", "cpu"])
        .output()
        .expect("run");
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let info = epbr().args(["info", file.to_str().expect("utf8")]).output().expect("run");
    assert!(String::from_utf8_lossy(&info.stdout).contains("layer 'albedo'"));
}

/// A frame the GPU cannot hold (wider than the adapter's texture limit) fails with the
/// limit named, a non-zero exit, no new file, and an existing output left as it was even
/// with `--force`. Needs the GPU backend: without an adapter it fails the test under
/// `EPBR_REQUIRE_GPU=1` (CI) and is skipped otherwise.
#[test]
fn gpu_limits_fail_cleanly_and_leave_nothing() {
    let limit = match epbr_gpu::Context::headless() {
        Ok(ctx) => ctx.device.limits().max_texture_dimension_2d,
        Err(e) if std::env::var("EPBR_REQUIRE_GPU").is_ok_and(|v| v == "1") => panic!("EPBR_REQUIRE_GPU=1 but {e}"),
        Err(e) => {
            eprintln!("skipping: {e}");
            return;
        }
    };
    let tmp = tempfile::tempdir().expect("tmp");
    let t = tmp.path();
    let scene = epbr_core::synthetic::scene(limit as usize + 1, 1);
    let dir = t.join("wide");
    epbr_core::io::write_folder(&dir, &scene.camera, &scene.channels).expect("write folder");
    let out = t.join("out.exr");
    let o = out.to_str().expect("utf8");
    let d = dir.to_str().expect("utf8");
    let e = fails(&["composite", d, "-o", o, "--backend", "gpu"], t);
    assert!(e.contains(&format!("image width is {}", limit + 1)) && e.contains(&limit.to_string()), "{e}");
    std::fs::write(&out, b"keep me").expect("write");
    let e = fails(&["composite", d, "-o", o, "--backend", "gpu", "--force"], t);
    assert!(e.contains("limit"), "{e}");
    assert_eq!(std::fs::read(&out).expect("read"), b"keep me", "a failed run must not touch the output");
}

/// A Blender multi-layer EXR composites as it comes, and `--layers FILE.exr` writes the
/// result back as one multi-layer EXR whose passes Blender's compositor and Nuke show:
/// diffuse, specular, transmission, emission, background and composite, their sum.
#[test]
fn blender_multilayer_in_and_out() {
    let tmp = tempfile::tempdir().expect("tmp");
    let fixture = common::repo("tests/fixtures/blender/channels.exr");
    let out = tmp.path().join("out.exr");
    let layers = tmp.path().join("layers.exr");
    let status = epbr()
        .args(["composite", fixture.to_str().expect("utf8"), "-o", out.to_str().expect("utf8"), "--backend", "cpu"])
        .args(["--layers", layers.to_str().expect("utf8")])
        .output()
        .expect("run");
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let read = |p: &Path, layer: &str| epbr_core::io::read_layer_rgb(p, layer, 1 << 28).expect(layer).2;
    let image = epbr_core::io::read_rgb_exr(&out, 1 << 28).expect("image").2;
    let composite = read(&layers, "composite");
    assert_eq!(composite, image);
    let parts: Vec<Vec<glam::Vec3>> =
        ["diffuse", "specular", "transmission", "emission", "background"].iter().map(|l| read(&layers, l)).collect();
    let worst = (0..image.len())
        .map(|i| (parts.iter().map(|p| p[i]).sum::<glam::Vec3>() - image[i]).abs().max_element())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-4, "layers do not sum to the composite: {worst}");
    // Several inputs cannot share one layers file: a usage error.
    let e = fails_with(
        2,
        &[
            "composite",
            fixture.to_str().expect("utf8"),
            fixture.to_str().expect("utf8"),
            "-o",
            tmp.path().join("many").to_str().expect("utf8"),
        ]
        .iter()
        .copied()
        .chain(["--layers", layers.to_str().expect("utf8"), "--backend", "cpu"])
        .collect::<Vec<_>>(),
        tmp.path(),
    );
    assert!(e.contains("--layers FILE.exr takes one input"), "{e}");
}

/// A frame wider than f16 layers hold (a sun 1e12 times the rest) is composited with f32
/// layers, said once on stderr naming the file; `epbr info` reports the range; the image
/// matches the CPU reference.
#[test]
fn a_frame_too_wide_for_f16_layers_falls_back_to_f32_and_says_so() {
    let tmp = tempfile::tempdir().expect("tmp");
    let mut scene = epbr_core::synthetic::scene(16, 12);
    scene.channels.mirror.as_mut().expect("mirror")[0] = glam::Vec3::splat(1e12);
    let path = tmp.path().join("sun");
    epbr_core::io::write_folder(&path, &scene.camera, &scene.channels).expect("write folder");
    let p = path.to_str().expect("utf8");
    let info = epbr().args(["info", p, "--json"]).output().expect("run");
    let j: serde_json::Value = serde_json::from_slice(&info.stdout).expect("json");
    assert_eq!(j["radiance_range"]["f16_holds"], false, "{j}");
    assert!(j["radiance_range"]["stops"].as_f64().expect("stops") > 26.0, "{j}");
    let text = epbr().args(["info", p]).output().expect("run");
    assert!(String::from_utf8_lossy(&text.stdout).contains("wider than the 26 stops"));
    let gpu = tmp.path().join("gpu.exr");
    let out =
        epbr().args(["composite", p, "-o", gpu.to_str().expect("utf8"), "--backend", "gpu"]).output().expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert_eq!(stderr.matches("this frame used F32 instead of F16").count(), 1, "{stderr}");
    assert!(stderr.contains("sun"), "{stderr}");
    let cpu = tmp.path().join("cpu.exr");
    let out =
        epbr().args(["composite", p, "-o", cpu.to_str().expect("utf8"), "--backend", "cpu"]).output().expect("run");
    assert!(out.status.success());
    let (_, _, g) = epbr_core::io::read_rgb_exr(&gpu, 1 << 20).expect("gpu image");
    let (_, _, c) = epbr_core::io::read_rgb_exr(&cpu, 1 << 20).expect("cpu image");
    let db = epbr_core::metrics::psnr_tonemapped(&g, &c);
    assert!(db >= 60.0, "{db:.1} dB");
    // Without the sun the frame keeps its f16 layers, silently.
    let plain = scene_folder(tmp.path());
    let out = epbr()
        .args(["composite", plain.to_str().expect("utf8"), "-o", tmp.path().join("plain.exr").to_str().expect("utf8")])
        .output()
        .expect("run");
    assert!(!String::from_utf8_lossy(&out.stderr).contains("instead of"));
}

/// A manifest of `n` small synthetic scenes (sizes vary) in `dir`/scenes, with entries
/// written relative to the manifest; returns its path.
fn manifest_of(dir: &Path, n: usize) -> PathBuf {
    let scenes = dir.join("scenes");
    std::fs::create_dir_all(&scenes).expect("scenes");
    let mut text = String::from("# a dataset\n");
    for k in 0..n {
        let scene = epbr_core::synthetic::scene(12 + k % 3, 9 + k % 2);
        epbr_core::io::write_folder(&scenes.join(format!("f{k:02}")), &scene.camera, &scene.channels)
            .expect("write folder");
        text += &format!("scenes/f{k:02}\n");
    }
    let path = dir.join("frames.txt");
    std::fs::write(&path, text).expect("manifest");
    path
}

fn log_lines(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path).expect("log").lines().map(|l| serde_json::from_str(l).expect("a JSON line")).collect()
}

#[test]
fn manifest_shards_cover_every_frame_once_and_resume() {
    let tmp = tempfile::tempdir().expect("tmp");
    let manifest = manifest_of(tmp.path(), 7);
    let m = manifest.to_str().expect("utf8");
    // The whole manifest, one frame after another.
    let sequential = tmp.path().join("sequential");
    let out = epbr()
        .args(["composite", "--manifest", m, "-o", sequential.to_str().expect("utf8"), "--prefetch", "0"])
        .output()
        .expect("run");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // Three shards, pipelined, into one folder, each with its log.
    let sharded = tmp.path().join("sharded");
    for i in 0..3 {
        let log = tmp.path().join(format!("shard{i}.jsonl"));
        let out = epbr()
            .args(["composite", "--manifest", m, "-o", sharded.to_str().expect("utf8")])
            .args(["--shard", &format!("{i}/3"), "--log", log.to_str().expect("utf8")])
            .output()
            .expect("run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
        assert!(stderr.contains(&format!("(shard {i}/3)")), "{stderr}");
        let lines = log_lines(&log);
        // Entry k belongs to shard k mod 3.
        let expect: Vec<String> = (0..7).filter(|k| k % 3 == i).map(|k| format!("f{k:02}.exr")).collect();
        let got: Vec<String> = lines
            .iter()
            .map(|l| {
                Path::new(l["output"].as_str().expect("output")).file_name().expect("name").to_string_lossy().into()
            })
            .collect();
        assert_eq!(got, expect);
        assert!(lines.iter().all(|l| l["status"] == "done" && l["shard"] == format!("{i}/3")), "{lines:?}");
        assert!(lines.iter().all(|l| l["ms"]["composite"].as_f64().is_some_and(|v| v > 0.0)), "{lines:?}");
    }
    for k in 0..7 {
        let name = format!("f{k:02}.exr");
        let a = std::fs::read(sequential.join(&name)).expect("sequential frame");
        let b = std::fs::read(sharded.join(&name)).expect("sharded frame");
        assert!(a == b, "{name}: the sharded frame differs from the sequential one");
    }
    assert_eq!(std::fs::read_dir(&sharded).expect("dir").count(), 7, "one file per frame, no staging left");
    // Two frames lost: a rerun of every shard with --skip-existing redoes exactly those.
    std::fs::remove_file(sharded.join("f01.exr")).expect("rm");
    std::fs::remove_file(sharded.join("f05.exr")).expect("rm");
    let log = tmp.path().join("resume.jsonl");
    for i in 0..3 {
        let out = epbr()
            .args(["composite", "--manifest", m, "-o", sharded.to_str().expect("utf8"), "--skip-existing"])
            .args(["--shard", &format!("{i}/3"), "--log", log.to_str().expect("utf8")])
            .output()
            .expect("run");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let lines = log_lines(&log);
    let done: Vec<&str> =
        lines.iter().filter(|l| l["status"] == "done").map(|l| l["input"].as_str().unwrap_or("")).collect();
    assert_eq!(done.len(), 2, "{lines:?}");
    assert!(done.iter().any(|d| d.ends_with("f01")) && done.iter().any(|d| d.ends_with("f05")), "{done:?}");
    assert_eq!(lines.iter().filter(|l| l["status"] == "skipped").count(), 5);
    for name in ["f01.exr", "f05.exr"] {
        assert!(
            std::fs::read(sharded.join(name)).expect("redone") == std::fs::read(sequential.join(name)).expect("seq")
        );
    }
}

#[test]
fn shard_auto_reads_the_scheduler_and_says_which() {
    let tmp = tempfile::tempdir().expect("tmp");
    let manifest = manifest_of(tmp.path(), 4);
    let m = manifest.to_str().expect("utf8");
    let dir = tmp.path().join("out");
    let o = dir.to_str().expect("utf8");
    let run = |env: &[(&str, &str)]| {
        let mut c = epbr();
        c.args(["composite", "--manifest", m, "-o", o, "--shard", "auto", "--skip-existing"]);
        for v in ["SLURM_ARRAY_TASK_ID", "SLURM_ARRAY_TASK_COUNT", "SLURM_ARRAY_TASK_MIN", "SLURM_ARRAY_TASK_MAX"] {
            c.env_remove(v);
        }
        c.env_remove("JOB_COMPLETION_INDEX").env_remove("EPBR_SHARD_COUNT");
        c.envs(env.iter().copied()).output().expect("run")
    };
    let out = run(&[("SLURM_ARRAY_TASK_ID", "1"), ("SLURM_ARRAY_TASK_COUNT", "2")]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && stderr.contains("shard 1/2 from SLURM_ARRAY_TASK_ID=1"), "{stderr}");
    assert!(dir.join("f01.exr").is_file() && dir.join("f03.exr").is_file() && !dir.join("f00.exr").exists());
    let out = run(&[("JOB_COMPLETION_INDEX", "0"), ("EPBR_SHARD_COUNT", "2")]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && stderr.contains("JOB_COMPLETION_INDEX=0"), "{stderr}");
    assert_eq!(std::fs::read_dir(&dir).expect("dir").count(), 4);
    // No scheduler: a usage error.
    let out = run(&[]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no scheduler found"));
}

#[test]
fn bad_manifests_and_failing_frames() {
    let tmp = tempfile::tempdir().expect("tmp");
    let manifest = manifest_of(tmp.path(), 3);
    let out_dir = tmp.path().join("out");
    std::fs::create_dir_all(&out_dir).expect("out");
    let o = out_dir.to_str().expect("utf8");
    // Two entries with one output: refused before any work, naming both lines.
    let clash = tmp.path().join("clash.txt");
    std::fs::write(&clash, "scenes/f00\nscenes/f01\tf00.exr\n").expect("write");
    let err = fails_with(2, &["composite", "--manifest", clash.to_str().expect("utf8"), "-o", o], &out_dir);
    assert!(err.contains("clash.txt:2: output f00.exr is also line 1's"), "{err}");
    let err = fails_with(
        2,
        &["composite", "--manifest", manifest.to_str().expect("utf8"), "-o", o, "--shard", "3/3"],
        &out_dir,
    );
    assert!(err.contains("0 ≤ I < N"), "{err}");
    // A missing frame fails alone: the others are written, the log says which, exit 1.
    let broken = tmp.path().join("broken.txt");
    std::fs::write(&broken, "scenes/f00\nscenes/missing\nscenes/f02\tsub/two.png\n").expect("write");
    let log = tmp.path().join("log.jsonl");
    let out = epbr()
        .args([
            "composite",
            "--manifest",
            broken.to_str().expect("utf8"),
            "-o",
            o,
            "--log",
            log.to_str().expect("utf8"),
        ])
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("missing") && stderr.contains("2 of 3 composited"), "{stderr}");
    assert!(out_dir.join("f00.exr").is_file() && out_dir.join("sub/two.png").is_file());
    let lines = log_lines(&log);
    let status: Vec<&str> = lines.iter().map(|l| l["status"].as_str().unwrap_or("")).collect();
    assert_eq!(status, ["done", "failed", "done"]);
    assert!(lines[1]["error"].as_str().is_some_and(|e| e.contains("missing")), "{lines:?}");
    // The log may not be an output, and --shard needs a manifest.
    let err = fails_with(
        2,
        &[
            "composite",
            "--manifest",
            manifest.to_str().expect("utf8"),
            "-o",
            o,
            "--log",
            out_dir.join("f01.exr").to_str().expect("utf8"),
        ],
        &out_dir,
    );
    assert!(err.contains("is an input or output"), "{err}");
    let scene = scene_folder(tmp.path());
    let err = fails_with(2, &["composite", scene.to_str().expect("utf8"), "-o", o, "--shard", "0/2"], &out_dir);
    assert!(err.contains("--manifest"), "{err}");
}

/// `tools/k8s/epbr-job.yaml` as its pods would run it: the container's command (the
/// folded `args` scalar) with `/data` in a temporary folder, once per completion index;
/// `completions` equals `EPBR_SHARD_COUNT`, and the shards write every frame once.
#[test]
fn the_kubernetes_job_runs_its_shards() {
    let yaml = std::fs::read_to_string(common::repo("tools/k8s/epbr-job.yaml")).expect("job yaml");
    let field = |key: &str| {
        yaml.lines().find_map(|l| l.trim().strip_prefix(key)).map(|v| v.trim().trim_matches('"').to_string())
    };
    let completions: usize = field("completions:").expect("completions").parse().expect("a number");
    let after = yaml.split("name: EPBR_SHARD_COUNT").nth(1).expect("EPBR_SHARD_COUNT");
    let count: usize = after
        .lines()
        .find_map(|l| l.trim().strip_prefix("value:"))
        .expect("value")
        .trim()
        .trim_matches('"')
        .parse()
        .expect("a number");
    assert_eq!(completions, count, "completions and EPBR_SHARD_COUNT must agree");
    // The folded scalar after `- >-`: its lines joined by spaces.
    let block = yaml.split("- >-").nth(1).expect("args").split("env:").next().expect("block");
    let script = block.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join(" ");
    let tmp = tempfile::tempdir().expect("tmp");
    let manifest = manifest_of(tmp.path(), 10);
    let data = tmp.path().join("data");
    std::fs::create_dir_all(&data).expect("data");
    std::fs::write(
        data.join("frames.txt"),
        std::fs::read_to_string(&manifest).expect("m").replace("scenes/", &format!("{}/scenes/", tmp.path().display())),
    )
    .expect("manifest");
    let script = script
        .replace("/data", data.to_str().expect("utf8"))
        .replace("exec epbr", &format!("exec {}", env!("CARGO_BIN_EXE_epbr")));
    for index in 0..completions {
        let out = Command::new("sh")
            .args(["-c", &script])
            .env("JOB_COMPLETION_INDEX", index.to_string())
            .env("EPBR_SHARD_COUNT", count.to_string())
            .env_remove("SLURM_ARRAY_TASK_ID")
            .output()
            .expect("sh");
        assert!(out.status.success(), "index {index}: {}", String::from_utf8_lossy(&out.stderr));
    }
    assert_eq!(std::fs::read_dir(data.join("out")).expect("out").count(), 10);
    let logs = std::fs::read_dir(data.join("logs")).expect("logs").count();
    assert_eq!(logs, completions);
}

/// `--layers DIR` with a manifest: each item's layers under DIR at its output's path.
#[test]
fn manifest_layers_follow_the_output_paths() {
    let tmp = tempfile::tempdir().expect("tmp");
    let manifest = manifest_of(tmp.path(), 2);
    std::fs::write(&manifest, "scenes/f00\tsub/x.exr\nscenes/f01\n").expect("manifest");
    let (out, layers) = (tmp.path().join("out"), tmp.path().join("layers"));
    let run = epbr()
        .args(["composite", "--manifest", manifest.to_str().expect("utf8"), "-o", out.to_str().expect("utf8")])
        .args(["--layers", layers.to_str().expect("utf8")])
        .output()
        .expect("run");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    for f in ["sub/x_diffuse.exr", "sub/x_contact_sheet.png", "f01_specular.exr", "f01_transmission.exr"] {
        assert!(layers.join(f).is_file(), "{f}");
    }
    assert!(out.join("sub/x.exr").is_file() && out.join("f01.exr").is_file());
}

/// `--stats`: one JSON object per composited frame (a file of one line for one input),
/// with the fields engines and researchers read.
#[test]
fn stats_describe_each_frame() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene = scene_folder(tmp.path());
    let stats = tmp.path().join("stats.json");
    let out = epbr()
        .args(["composite", scene.to_str().expect("utf8"), "-o", tmp.path().join("one.exr").to_str().expect("utf8")])
        .args(["--stats", stats.to_str().expect("utf8"), "--backend", "gpu"])
        .output()
        .expect("run");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).expect("stats")).expect("one object");
    assert_eq!((j["width"].as_u64(), j["height"].as_u64()), (Some(16), Some(12)));
    assert!(j["frame_ms"].as_f64().is_some_and(|v| v > 0.0), "{j}");
    assert!(j["gpu_bytes_peak"].as_u64().is_some_and(|v| v > 16 * 12 * 16), "{j}");
    let by_use = j["compositor_memory"].as_array().expect("compositor_memory");
    let held: u64 = by_use.iter().map(|m| m["bytes"].as_u64().unwrap_or(0)).sum();
    assert_eq!(Some(held), j["compositor_bytes"].as_u64(), "{j}");
    assert!(by_use.iter().any(|m| m["name"] == "layers" && m["bytes"].as_u64() > Some(0)), "{j}");
    assert!(j["adapter"].as_str().is_some_and(|a| !a.is_empty()));
    let passes = j["passes"].as_array().expect("passes");
    assert!(passes.iter().any(|p| p["name"] == "composite"), "{j}");
    for p in passes {
        assert!(p["bytes_read"].as_u64().is_some() && p["bytes_written"].as_u64().is_some(), "{p}");
    }
    let moved: u64 =
        passes.iter().map(|p| p["bytes_read"].as_u64().unwrap_or(0) + p["bytes_written"].as_u64().unwrap_or(0)).sum();
    assert_eq!(j["bytes_moved"].as_u64(), Some(moved));
    assert!(j["floor_bytes"].as_u64().is_some_and(|f| f > 0 && f <= moved), "{j}");
    // A batch appends one line per frame.
    let manifest = manifest_of(tmp.path(), 3);
    let lines = tmp.path().join("batch.json");
    let out = epbr()
        .args([
            "composite",
            "--manifest",
            manifest.to_str().expect("utf8"),
            "-o",
            tmp.path().join("b").to_str().expect("utf8"),
        ])
        .args(["--stats", lines.to_str().expect("utf8")])
        .output()
        .expect("run");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(log_lines(&lines).len(), 3);
}

/// `epbr info SCENE.gltf` lists what the scene holds (text and JSON); `epbr composite` on
/// a glTF file says it is not composited yet and writes nothing; a broken glTF is refused
/// naming the file.
#[test]
fn gltf_scenes_are_described_and_not_yet_composited() {
    let scene = common::repo("tests/fixtures/gltf/scene.gltf");
    let s = scene.to_str().expect("utf8");
    let out = epbr().args(["info", s]).output().expect("run");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for says in
        ["main camera", "spot", "transmission 1 (ior 1.45", "alpha mask at 0.3", "KHR_lights_punctual", "18 triangles"]
    {
        assert!(text.contains(says), "{says}: {text}");
    }
    let out = epbr().args(["info", s, "--json"]).output().expect("run");
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(j["lights"].as_array().map(Vec::len), Some(3));
    assert_eq!(j["triangles"], 18);
    let tmp = tempfile::tempdir().expect("tmp");
    let err = fails(&["composite", s, "-o", tmp.path().join("x.exr").to_str().expect("utf8")], tmp.path());
    assert!(err.contains("a glTF scene: `epbr render"), "{err}");
    let bad = tmp.path().join("bad.gltf");
    std::fs::write(
        &bad,
        std::fs::read_to_string(&scene)
            .expect("read")
            .replace("\"extensionsUsed\"", "\"extensionsRequired\": [\"EXT_meshopt_compression\"], \"extensionsUsed\""),
    )
    .expect("write");
    let err = fails(&["info", bad.to_str().expect("utf8")], tmp.path());
    assert!(err.contains("bad.gltf") && err.contains("requires EXT_meshopt_compression"), "{err}");
}
