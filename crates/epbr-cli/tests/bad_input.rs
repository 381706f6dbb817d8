//! Bad input, clobbering and interrupted runs, one case per defect: nothing is guessed,
//! nothing is lost, usage errors exit 2 and input errors 1 with a message naming the file
//! and the problem, and a failed run leaves no file behind.

#[path = "../../../tests/common/mod.rs"]
mod common;

use glam::Vec3;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn epbr() -> Command {
    Command::new(env!("CARGO_BIN_EXE_epbr"))
}

/// A small valid channel folder `dir/name`.
fn scene(dir: &Path, name: &str) -> PathBuf {
    let s = epbr_core::synthetic::scene(16, 12);
    let path = dir.join(name);
    epbr_core::io::write_folder(&path, &s.camera, &s.channels).expect("write folder");
    path
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf8 path")
}

/// Every file below `dir`, sorted.
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() && !p.is_symlink() {
                stack.push(p.clone());
            }
            out.push(p);
        }
    }
    out.sort();
    out
}

/// Run with a time limit (a hang is a failure, not a stuck test).
fn run(args: &[&str]) -> Output {
    run_env(args, &[])
}

fn run_env(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut child = epbr()
        .args(args)
        .envs(env.iter().copied())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run epbr");
    let start = Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("epbr {args:?} ran for 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("output")
}

/// One case: set up a folder, run, expect `code` and every `needles` in stderr, and no
/// file created or removed in the folder.
struct Case {
    name: &'static str,
    code: i32,
    needles: &'static [&'static str],
    setup: fn(&Path) -> Vec<String>,
}

fn check(case: &Case) {
    let tmp = tempfile::tempdir().expect("tmp");
    let args = (case.setup)(tmp.path());
    let before = files(tmp.path());
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = run(&argv);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(case.code), "{}: {argv:?}\n{stderr}", case.name);
    for n in case.needles {
        assert!(stderr.contains(n), "{}: stderr lacks '{n}':\n{stderr}", case.name);
    }
    assert!(stderr.len() < 2000, "{}: a {}-byte message", case.name, stderr.len());
    assert_eq!(files(tmp.path()), before, "{}: files created or removed", case.name);
}

fn composite(input: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut v: Vec<String> =
        ["composite", s(input), "-o", s(out), "--backend", "cpu"].iter().map(|x| x.to_string()).collect();
    v.extend(extra.iter().map(|x| x.to_string()));
    v
}

fn camera_json(dir: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = dir.join("camera.json");
    let mut j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("camera.json")).expect("json");
    edit(&mut j);
    std::fs::write(&path, j.to_string()).expect("write camera.json");
}

fn probe_folder(t: &Path) -> PathBuf {
    let d = scene(t, "scene");
    let probe = epbr_core::synthetic::probe(32, 16);
    epbr_core::io::write_probe(&d, &probe).expect("probe");
    d
}

const CASES: &[Case] = &[
    // D4: conventions are never guessed.
    Case {
        name: "camera.json without normal_space",
        code: 1,
        needles: &["camera.json", "normal_space"],
        setup: |t| {
            let d = scene(t, "scene");
            camera_json(&d, |j| {
                j.as_object_mut().expect("object").remove("normal_space");
            });
            composite(&d, &t.join("out.exr"), &[])
        },
    },
    Case {
        name: "camera.json with depth misspelled",
        code: 1,
        needles: &["camera.json", "depth"],
        setup: |t| {
            let d = scene(t, "scene");
            camera_json(&d, |j| {
                let o = j.as_object_mut().expect("object");
                let v = o.remove("depth").expect("depth");
                o.insert("dpeth".into(), v);
            });
            composite(&d, &t.join("out.exr"), &[])
        },
    },
    // D5: degenerate matrices.
    Case {
        name: "all-zero camera_to_world",
        code: 1,
        needles: &["camera.json", "singular"],
        setup: |t| {
            let d = scene(t, "scene");
            camera_json(&d, |j| j["camera_to_world"] = serde_json::json!([[0.0f32; 4]; 4].to_vec()));
            composite(&d, &t.join("out.exr"), &[])
        },
    },
    Case {
        name: "all-zero probe to_world, labelled as the probe's",
        code: 1,
        needles: &["environment.json", "malformed probe description", "singular"],
        setup: |t| {
            let d = probe_folder(t);
            let p = d.join("environment.json");
            let mut j: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&p).expect("read")).expect("json");
            j["to_world"] = serde_json::json!([[0.0f32; 3]; 3].to_vec());
            std::fs::write(&p, j.to_string()).expect("write");
            composite(&d, &t.join("out.exr"), &[])
        },
    },
    // D17: environment.json errors are the probe's, not the camera's.
    Case {
        name: "malformed environment.json",
        code: 1,
        needles: &["environment.json", "malformed probe description"],
        setup: |t| {
            let d = probe_folder(t);
            std::fs::write(d.join("environment.json"), "{\"projection\": \"equirect\"}").expect("write");
            composite(&d, &t.join("out.exr"), &[])
        },
    },
    // D7 / D15: bad arguments are usage errors, found before any I/O.
    Case {
        name: "negative --environment",
        code: 2,
        needles: &["--environment"],
        setup: |t| composite(&scene(t, "scene"), &t.join("out.exr"), &["--environment", "-1"]),
    },
    Case {
        name: "--exposure nan",
        code: 2,
        needles: &["--exposure"],
        setup: |t| composite(&scene(t, "scene"), &t.join("out.png"), &["--exposure", "nan"]),
    },
    Case {
        name: "--set irradiance=3e38",
        code: 2,
        needles: &["irradiance"],
        setup: |t| composite(&scene(t, "scene"), &t.join("out.exr"), &["--set", "irradiance=3e38"]),
    },
    Case {
        name: "--set roughness=3",
        code: 2,
        needles: &["roughness", "[0, 1]"],
        setup: |t| composite(&scene(t, "scene"), &t.join("out.exr"), &["--set", "roughness=3"]),
    },
    Case {
        name: "--taps 0",
        code: 2,
        needles: &["taps"],
        setup: |t| composite(&scene(t, "scene"), &t.join("out.exr"), &["--taps", "0"]),
    },
    Case {
        name: "--bounces 0",
        code: 2,
        needles: &["bounces"],
        setup: |t| composite(&scene(t, "scene"), &t.join("out.exr"), &["--bounces", "0"]),
    },
    Case {
        name: "--set depth=1",
        code: 2,
        needles: &["depth", "cannot be edited"],
        setup: |t| composite(&scene(t, "scene"), &t.join("out.exr"), &["--set", "depth=1"]),
    },
    Case {
        name: "--mask without --set",
        code: 2,
        needles: &["--mask"],
        setup: |t| composite(&scene(t, "scene"), &t.join("out.exr"), &["--mask", "mask.png"]),
    },
    // D20: output problems before any work.
    Case {
        name: ".jpg output",
        code: 2,
        needles: &["out.jpg", ".exr or .png"],
        setup: |t| composite(&t.join("nope"), &t.join("out.jpg"), &[]),
    },
    Case {
        name: "output without an extension",
        code: 2,
        needles: &[".exr or .png"],
        setup: |t| composite(&t.join("nope"), &t.join("out"), &[]),
    },
    Case {
        name: "a 250-byte output name",
        code: 2,
        needles: &["bytes"],
        setup: |t| composite(&scene(t, "scene"), &t.join(format!("{}.exr", "n".repeat(246))), &[]),
    },
    // D11: batch outputs that collide are refused before any work.
    Case {
        name: "two inputs named alike",
        code: 2,
        needles: &["same output"],
        setup: |t| {
            let (a, c) = (scene(&t.join("a"), "scene"), scene(&t.join("c"), "scene"));
            let out = t.join("renders");
            std::fs::create_dir(&out).expect("mkdir");
            vec!["composite".into(), s(&a).into(), s(&c).into(), "-o".into(), s(&out).into(), "--force".into()]
        },
    },
    // D12: --force replaces regular files that are not inputs, nothing else.
    Case {
        name: "--force over a symbolic link",
        code: 1,
        needles: &["not a regular file"],
        setup: |t| {
            std::fs::write(t.join("precious.exr"), b"not yours").expect("write");
            std::os::unix::fs::symlink(t.join("precious.exr"), t.join("out.exr")).expect("symlink");
            composite(&scene(t, "scene"), &t.join("out.exr"), &["--force"])
        },
    },
    Case {
        name: "--force over a FIFO",
        code: 1,
        needles: &["not a regular file"],
        setup: |t| {
            let fifo = t.join("out.exr");
            assert!(Command::new("mkfifo").arg(&fifo).status().expect("mkfifo").success());
            composite(&scene(t, "scene"), &fifo, &["--force"])
        },
    },
    Case {
        name: "--force over an input channel",
        code: 2,
        needles: &["albedo.exr", "is an input"],
        setup: |t| {
            let d = scene(t, "scene");
            composite(&d, &d.join("albedo.exr"), &["--force"])
        },
    },
    Case {
        name: "the image and its layers one file",
        code: 2,
        needles: &["same output"],
        setup: |t| {
            let out = t.join("out.exr");
            composite(&scene(t, "scene"), &out, &["--layers", s(&out)])
        },
    },
    // D13: every output checked first; a failure writes none of them.
    Case {
        name: "a layer output that cannot be written",
        code: 1,
        needles: &["scene_diffuse.exr", "not a regular file"],
        setup: |t| {
            let layers = t.join("layers");
            std::fs::create_dir_all(layers.join("scene_diffuse.exr")).expect("mkdir");
            composite(&scene(t, "scene"), &t.join("out.exr"), &["--layers", s(&layers), "--force"])
        },
    },
    // D18: --strict refuses −Inf depth (only +Inf means "nothing hit").
    Case {
        name: "--strict with −Inf depth",
        code: 1,
        needles: &["depth.exr", "strict"],
        setup: |t| {
            let d = scene(t, "scene");
            let mut depth = vec![2.0f32; 16 * 12];
            depth[5] = f32::NEG_INFINITY;
            epbr_core::io::write_scalar_exr(&d.join("depth.exr"), 16, 12, "Y", &depth).expect("depth");
            composite(&d, &t.join("out.exr"), &["--strict"])
        },
    },
    // D3: out-of-range values are reported, and refused with --strict.
    Case {
        name: "--strict with albedo stored ×255",
        code: 1,
        needles: &["albedo", "outside the channel's range"],
        setup: |t| {
            let d = scene(t, "scene");
            epbr_core::io::write_rgb_exr(&d.join("albedo.exr"), 16, 12, &vec![Vec3::splat(128.0); 16 * 12], false)
                .expect("albedo");
            composite(&d, &t.join("out.exr"), &["--strict"])
        },
    },
    // D19: JSON files are read only if small and regular.
    Case {
        name: "camera.json a FIFO",
        code: 1,
        needles: &["camera.json", "not a regular file"],
        setup: |t| {
            let d = scene(t, "scene");
            std::fs::remove_file(d.join("camera.json")).expect("rm");
            assert!(Command::new("mkfifo").arg(d.join("camera.json")).status().expect("mkfifo").success());
            composite(&d, &t.join("out.exr"), &[])
        },
    },
    Case {
        name: "camera.json of 2 MB",
        code: 1,
        needles: &["camera.json", "bytes"],
        setup: |t| {
            let d = scene(t, "scene");
            std::fs::write(d.join("camera.json"), " ".repeat(2 << 20)).expect("write");
            composite(&d, &t.join("out.exr"), &[])
        },
    },
    // D9: ambiguous inputs are refused, naming both.
    Case {
        name: "Albedo.exr beside albedo.exr",
        code: 1,
        needles: &["Albedo.exr", "albedo.exr", "could each be"],
        setup: |t| {
            let d = scene(t, "scene");
            std::fs::copy(d.join("albedo.exr"), d.join("Albedo.exr")).expect("copy");
            composite(&d, &t.join("out.exr"), &[])
        },
    },
    Case {
        name: "basecolor.exr beside albedo.exr",
        code: 1,
        needles: &["basecolor.exr", "albedo.exr", "could each be"],
        setup: |t| {
            let d = scene(t, "scene");
            std::fs::copy(d.join("albedo.exr"), d.join("basecolor.exr")).expect("copy");
            composite(&d, &t.join("out.exr"), &[])
        },
    },
    // D17: a file of 2000 channels gets a short message.
    Case {
        name: "a roughness file of 2000 channels",
        code: 1,
        needles: &["roughness.exr", "and 1984 more"],
        setup: |t| {
            use exr::prelude::*;
            let d = scene(t, "scene");
            let chs = AnyChannels::sort(
                (0..2000)
                    .map(|k| AnyChannel::new(format!("c{k:04}").as_str(), FlatSamples::F32(vec![0.5; 192])))
                    .collect(),
            );
            Image::from_layer(Layer::new((16, 12), LayerAttributes::default(), Encoding::UNCOMPRESSED, chs))
                .write()
                .to_file(d.join("roughness.exr"))
                .expect("write");
            composite(&d, &t.join("out.exr"), &[])
        },
    },
    // D1: what a file would decode to is checked from its header, before decoding.
    Case {
        name: "a file of 40 channels under a small pixel limit",
        code: 1,
        needles: &["roughness.exr", "40 channels", "values"],
        setup: |t| {
            use exr::prelude::*;
            let d = scene(t, "scene");
            let chs = AnyChannels::sort(
                (0..40)
                    .map(|k| AnyChannel::new(format!("c{k:02}").as_str(), FlatSamples::F32(vec![0.5; 192])))
                    .collect(),
            );
            Image::from_layer(Layer::new((16, 12), LayerAttributes::default(), Encoding::UNCOMPRESSED, chs))
                .write()
                .to_file(d.join("roughness.exr"))
                .expect("write");
            composite(&d, &t.join("out.exr"), &["--max-pixels", "200"])
        },
    },
    // D8: a channel whose data window is offset is refused, not composited misaligned.
    Case {
        name: "an offset data window",
        code: 1,
        needles: &["roughness.exr", "data window"],
        setup: |t| {
            use exr::prelude::*;
            let d = scene(t, "scene");
            let chs =
                AnyChannels::sort(vec![AnyChannel::new("Y", FlatSamples::F32(vec![0.5; 192]))].into_iter().collect());
            let mut layer = Layer::new((16, 12), LayerAttributes::default(), Encoding::UNCOMPRESSED, chs);
            layer.attributes.layer_position = Vec2(3, 0);
            let mut image = Image::from_layer(layer);
            image.attributes.display_window = IntegerBounds::new((0, 0), (16, 12));
            image.write().to_file(d.join("roughness.exr")).expect("write");
            composite(&d, &t.join("out.exr"), &[])
        },
    },
];

#[test]
fn every_defect_case_fails_as_documented() {
    for case in CASES {
        check(case);
    }
}

/// D6: `--half` never writes +Inf: values above 65504 are written as 65504 and counted.
#[test]
fn half_outputs_saturate_and_say_so() {
    let tmp = tempfile::tempdir().expect("tmp");
    let d = scene(tmp.path(), "scene");
    epbr_core::io::write_rgb_exr(&d.join("mirror.exr"), 16, 12, &vec![Vec3::splat(1e6); 16 * 12], false)
        .expect("mirror");
    let out = tmp.path().join("out.exr");
    let o = run(&composite(&d, &out, &["--half"]).iter().map(String::as_str).collect::<Vec<_>>());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("65504"), "{stderr}");
    let (_, _, px) = epbr_core::io::read_rgb_exr(&out, 1 << 20).expect("read");
    assert!(px.iter().all(|p| p.is_finite() && p.max_element() <= 65504.0));
    assert!(px.iter().any(|p| p.max_element() == 65504.0));
}

/// D10: two runs racing for one new output: exactly one wins, the other says so.
#[test]
fn concurrent_runs_to_one_output_never_both_succeed() {
    let tmp = tempfile::tempdir().expect("tmp");
    let s_ = epbr_core::synthetic::scene(160, 120);
    let d = tmp.path().join("scene");
    epbr_core::io::write_folder(&d, &s_.camera, &s_.channels).expect("write folder");
    let out = tmp.path().join("out.exr");
    let args = composite(&d, &out, &[]);
    let spawn = || epbr().args(&args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().expect("spawn");
    let (a, b) = (spawn(), spawn());
    let (a, b) = (a.wait_with_output().expect("a"), b.wait_with_output().expect("b"));
    let wins = [&a, &b].iter().filter(|o| o.status.success()).count();
    let loser = if a.status.success() { &b } else { &a };
    assert_eq!(wins, 1, "{} / {}", String::from_utf8_lossy(&a.stderr), String::from_utf8_lossy(&b.stderr));
    assert!(String::from_utf8_lossy(&loser.stderr).contains("already exists"));
    assert_eq!(
        files(tmp.path()).iter().filter(|p| p.parent() == Some(tmp.path())).count(),
        2,
        "scene and out.exr only"
    );
}

/// D11: folders whose names differ only after a dot keep their whole names.
#[test]
fn dotted_folder_names_do_not_collide() {
    let tmp = tempfile::tempdir().expect("tmp");
    let (a, b) = (scene(tmp.path(), "hall.v1"), scene(tmp.path(), "hall.v2"));
    let out = tmp.path().join("renders");
    std::fs::create_dir(&out).expect("mkdir");
    let o = run(&["composite", s(&a), s(&b), "-o", s(&out), "--backend", "cpu"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("hall.v1.exr").is_file() && out.join("hall.v2.exr").is_file());
}

/// D16: a batch glob that matched one folder writes into the output folder; `epbr info`
/// takes `--camera`.
#[test]
fn one_input_into_a_folder_and_info_with_a_camera_file() {
    let tmp = tempfile::tempdir().expect("tmp");
    let d = scene(tmp.path(), "scene");
    let out = tmp.path().join("renders");
    std::fs::create_dir(&out).expect("mkdir");
    let o = run(&["composite", s(&d), "-o", s(&out), "--backend", "cpu"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("scene.exr").is_file());
    let camera = tmp.path().join("elsewhere.json");
    std::fs::rename(d.join("camera.json"), &camera).expect("move camera");
    let o = run(&["info", s(&d), "--camera", s(&camera), "--strict", "--max-pixels", "1000"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(&["info", s(&d), "--camera", s(&camera), "--max-pixels", "100"]);
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
}

/// D14: a run stopped by SIGTERM, SIGINT or SIGHUP while its outputs are staged leaves
/// nothing behind.
#[test]
fn a_stopped_run_leaves_nothing() {
    for signal in ["TERM", "INT", "HUP"] {
        let tmp = tempfile::tempdir().expect("tmp");
        let d = scene(tmp.path(), "scene");
        let out_dir = tmp.path().join("out");
        std::fs::create_dir(&out_dir).expect("mkdir");
        let args = composite(&d, &out_dir.join("out.exr"), &["--layers", s(&out_dir.join("layers"))]);
        let child = epbr()
            .args(&args)
            .env("EPBR_TEST_COMMIT_DELAY_MS", "30000")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn");
        // Wait until the outputs are staged.
        let start = Instant::now();
        while !files(&out_dir).iter().any(|p| p.to_string_lossy().ends_with(".part")) {
            assert!(start.elapsed() < Duration::from_secs(60), "nothing was staged");
            std::thread::sleep(Duration::from_millis(20));
        }
        let pid = child.id().to_string();
        assert!(Command::new("kill").args([&format!("-{signal}"), &pid]).status().expect("kill").success());
        let o = child.wait_with_output().expect("wait");
        assert_eq!(o.status.code(), Some(130), "SIG{signal}: {}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(files(&out_dir), Vec::<PathBuf>::new(), "SIG{signal} left files");
    }
}

/// Mesa's "XDG_RUNTIME_DIR is invalid or not set" does not reach a user's stderr.
#[test]
fn gpu_runs_print_only_what_epbr_has_to_say() {
    let tmp = tempfile::tempdir().expect("tmp");
    let d = scene(tmp.path(), "scene");
    let out = tmp.path().join("out.exr");
    let o = epbr().args(["composite", s(&d), "-o", s(&out)]).env_remove("XDG_RUNTIME_DIR").output().expect("run");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(!stderr.contains("XDG_RUNTIME_DIR"), "{stderr}");
}
