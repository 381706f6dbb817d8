//! `epbr render`: a glTF scene rasterized, lit and composited; its `--channels` folder
//! composites to the same image; bad input is refused naming the file, without output.

#[path = "../../../tests/common/mod.rs"]
mod common;

use std::path::Path;
use std::process::{Command, Output};

fn epbr() -> Command {
    Command::new(env!("CARGO_BIN_EXE_epbr"))
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf8 path")
}

fn run(args: &[&str]) -> Output {
    epbr().args(args).output().expect("run epbr")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

fn fixture() -> String {
    common::repo("tests/fixtures/gltf/scene.gltf").to_string_lossy().to_string()
}

#[test]
fn the_channels_folder_composites_to_the_same_image() {
    let tmp = tempfile::tempdir().expect("tmp");
    let (out, dir, again) = (tmp.path().join("frame.exr"), tmp.path().join("channels"), tmp.path().join("again.exr"));
    let stats = tmp.path().join("stats.json");
    let o = run(&[
        "render",
        &fixture(),
        "-o",
        s(&out),
        "--size",
        "96x72",
        "--environment",
        "0.3,0.35,0.4",
        "--channels",
        s(&dir),
        "--stats",
        s(&stats),
        "--backend",
        "cpu",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "camera.json",
        "albedo.exr",
        "irradiance.exr",
        "background.exr",
        "emission.exr",
        "environment.exr",
        "environment.json",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing from the channels folder");
    }
    let o = run(&["composite", s(&dir), "-o", s(&again), "--backend", "cpu"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (w, h, a) = epbr_core::io::read_rgb_exr(&out, 1 << 20).expect("frame");
    let b = epbr_core::io::read_rgb_exr(&again, 1 << 20).expect("again").2;
    assert_eq!((w, h), (96, 72));
    assert_eq!(a, b, "the folder composites to another image");
    assert!(a.iter().any(|p| p.max_element() > 0.1), "the frame is lit");
    let json: serde_json::Value =
        serde_json::from_str(std::fs::read_to_string(&stats).expect("stats").trim()).expect("json");
    for key in ["adapter", "width", "height", "frame_ms", "render_ms", "shadow_map_bytes", "camera"] {
        assert!(json.get(key).is_some(), "--stats lacks {key}: {json}");
    }
    assert!(json["render_ms"]["lighting"].as_f64().is_some());
}

#[test]
fn the_default_size_is_1280_wide_at_the_cameras_aspect() {
    let tmp = tempfile::tempdir().expect("tmp");
    let out = tmp.path().join("frame.png");
    let o = run(&[
        "render",
        &fixture(),
        "-o",
        s(&out),
        "--backend",
        "cpu",
        "--bounce-rays",
        "0",
        "--shadow-resolution",
        "256",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = image::open(&out).expect("png");
    let cam = epbr_core::io::gltf::GltfScene::load(Path::new(&fixture())).expect("load").cameras[0].clone();
    let expected_h = (1280.0 / cam.aspect.unwrap_or(16.0 / 9.0)).round() as u32;
    assert_eq!((img.width(), img.height()), (1280, expected_h));
}

#[test]
fn bad_render_input_is_refused_naming_the_file_and_leaves_no_output() {
    let tmp = tempfile::tempdir().expect("tmp");
    let out = tmp.path().join("frame.exr");
    let bad_camera = run(&["render", &fixture(), "-o", s(&out), "--camera", "nowhere", "--backend", "cpu"]);
    assert_eq!(bad_camera.status.code(), Some(1));
    assert!(
        stderr(&bad_camera).contains("scene.gltf") && stderr(&bad_camera).contains("no camera named 'nowhere'"),
        "{}",
        stderr(&bad_camera)
    );
    let bad_index = run(&["render", &fixture(), "-o", s(&out), "--camera", "7", "--backend", "cpu"]);
    assert_eq!(bad_index.status.code(), Some(1));
    assert!(stderr(&bad_index).contains("no camera 7"), "{}", stderr(&bad_index));
    let missing_env = tmp.path().join("sky.exr");
    let env = run(&["render", &fixture(), "-o", s(&out), "--environment", s(&missing_env), "--backend", "cpu"]);
    assert_eq!(env.status.code(), Some(1));
    assert!(stderr(&env).contains("sky.exr"), "{}", stderr(&env));
    let folder = run(&["render", s(tmp.path()), "-o", s(&out)]);
    assert_eq!(folder.status.code(), Some(2), "a folder is not a glTF scene: {}", stderr(&folder));
    let size = run(&["render", &fixture(), "-o", s(&out), "--size", "0x10"]);
    assert_eq!(size.status.code(), Some(2));
    let missing = tmp.path().join("missing.glb");
    let gone = run(&["render", s(&missing), "-o", s(&out), "--backend", "cpu"]);
    assert_eq!(gone.status.code(), Some(1));
    assert!(stderr(&gone).contains("missing.glb"), "{}", stderr(&gone));
    assert!(!out.exists(), "a failed render wrote its output");
    // An output in the way, and a non-empty channels folder, need --force.
    std::fs::write(&out, b"keep").expect("write");
    let clobber = run(&["render", &fixture(), "-o", s(&out), "--size", "8x6", "--backend", "cpu"]);
    assert_eq!(clobber.status.code(), Some(1));
    assert_eq!(std::fs::read(&out).expect("read"), b"keep");
    let dir = tmp.path().join("channels");
    std::fs::create_dir(&dir).expect("mkdir");
    std::fs::write(dir.join("notes.txt"), b"mine").expect("write");
    let other = tmp.path().join("other.exr");
    let occupied =
        run(&["render", &fixture(), "-o", s(&other), "--size", "8x6", "--channels", s(&dir), "--backend", "cpu"]);
    assert_eq!(occupied.status.code(), Some(1));
    assert!(stderr(&occupied).contains("not empty"), "{}", stderr(&occupied));
    assert!(!other.exists() && dir.join("notes.txt").is_file());
}

/// `--raster device`: the engine path writes the frame (close to the CPU path's with the
/// camera probe off) and its stats; options it cannot honour are usage errors.
#[test]
fn the_device_raster_writes_the_frame_the_cpu_path_writes() {
    let tmp = tempfile::tempdir().expect("tmp");
    let scene = fixture();
    let (device, cpu, stats) = (tmp.path().join("device.exr"), tmp.path().join("cpu.exr"), tmp.path().join("s.json"));
    let common_args = ["--size", "96x72", "--environment", "0.3,0.35,0.4", "--quality", "reference"];
    let mut args = vec!["render", &scene, "-o", s(&device), "--raster", "device", "--stats", s(&stats)];
    args.extend(common_args);
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut args = vec!["render", &scene, "-o", s(&cpu), "--camera-probe", "0"];
    args.extend(common_args);
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let a = epbr_core::io::read_rgb_exr(&device, 1 << 20).expect("device frame").2;
    let b = epbr_core::io::read_rgb_exr(&cpu, 1 << 20).expect("cpu frame").2;
    let db = epbr_core::metrics::psnr_tonemapped(&a, &b);
    assert!(db >= 40.0, "device vs cpu raster {db:.2} dB");
    let line: serde_json::Value =
        serde_json::from_str(std::fs::read_to_string(&stats).expect("stats").lines().next().expect("a line"))
            .expect("json");
    assert_eq!(line["raster"], "device");
    assert_eq!(line["width"], 96);
    assert!(line["gpu_bytes_peak"].as_u64().is_some_and(|b| b > 0));
    assert!(line["render_ms"]["frame"].as_f64().is_some_and(|ms| ms > 0.0));
    for conflict in [["--channels", "dir"], ["--backend", "cpu"], ["--camera-probe", "64"]] {
        let out = tmp.path().join("conflict.exr");
        let mut args = vec!["render", &scene, "-o", s(&out), "--raster", "device"];
        args.extend(conflict);
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{conflict:?}: {}", stderr(&o));
        assert!(stderr(&o).contains("needs --raster cpu"), "{}", stderr(&o));
        assert!(!out.exists());
    }
}
