//! A stable-Rust mutation fuzzer for the loaders: the channel folder, the multi-layer EXR,
//! `camera.json` and the radiance probe (`environment.*`).
//!
//! `cargo run --release -p epbr-core --example fuzz_loader -- [EXECUTIONS] [SEED_DIR] [CORPUS_OUT]`
//!
//! The seed (`tests/fuzz/seed`, made from the bundled `assets/shopfront` cropped to 8×6
//! by `--make-seed`) is copied into one work folder per thread. Each execution mutates one
//! seed file (bit flips, interesting bytes, truncation, duplicated or inserted runs; number
//! and NaN edits in JSON), runs every loader on it under `catch_unwind`, and restores the
//! file. It reports executions, outcomes by class, and panics; with CORPUS_OUT it writes the
//! first input of every new outcome class (and every panic) there, the corpus that
//! `crates/epbr-core/tests/fuzz_corpus.rs` replays in CI.

use epbr_core::io::{read_camera, read_probe, FolderSource};
use epbr_core::{ChannelSource, LoadOptions};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

#[path = "shared/rng.rs"]
mod rng;
use rng::Rng;

fn mutate(bytes: &[u8], json: bool, rng: &mut Rng) -> Vec<u8> {
    let mut b = bytes.to_vec();
    for _ in 0..1 + rng.below(4) {
        if b.is_empty() {
            b.push(rng.next() as u8);
            continue;
        }
        let at = rng.below(b.len());
        match rng.below(if json { 8 } else { 6 }) {
            0 => b[at] ^= 1 << rng.below(8),
            1 => b[at] = [0u8, 0xff, 0x7f, 0x80, 0x01][rng.below(5)],
            2 => b.truncate(at),
            3 => {
                let len = rng.below(64).min(b.len() - at);
                let run = b[at..at + len].to_vec();
                let to = rng.below(b.len());
                b.splice(to..to, run);
            }
            4 => {
                let run: Vec<u8> = (0..1 + rng.below(16)).map(|_| rng.next() as u8).collect();
                b.splice(at..at, run);
            }
            5 => {
                // A 4-byte little-endian field set to an extreme (sizes, offsets, counts).
                let v = [0u32, 1, 0x7fff_ffff, 0xffff_ffff, 0x0001_0000][rng.below(5)];
                for (k, byte) in v.to_le_bytes().iter().enumerate() {
                    if at + k < b.len() {
                        b[at + k] = *byte;
                    }
                }
            }
            6 => {
                let token: &[u8] = [&b"NaN"[..], b"1e40", b"-1", b"0", b"[]", b"null", b"\"z\""][rng.below(7)];
                let end = (at + 1 + rng.below(6)).min(b.len());
                b.splice(at..end, token.iter().copied());
            }
            _ => {
                let end = (at + 1 + rng.below(8)).min(b.len());
                b.drain(at..end);
            }
        }
    }
    b
}

/// Run the loaders that read `file` (relative to the work folder); the outcome class (Ok,
/// or each error's message with digits and paths dropped).
fn run_loaders(work: &Path, file: &Path) -> String {
    let options = LoadOptions { max_pixels: 1 << 16, strict: false, camera: None, view_layer: None };
    let strict = LoadOptions { max_pixels: 1 << 16, strict: true, camera: None, view_layer: None };
    let class = |r: Result<(), String>| match r {
        Ok(()) => "ok".to_string(),
        Err(e) => {
            let e = e.replace(&work.display().to_string(), "");
            e.chars().filter(|c| !c.is_ascii_digit()).take(90).collect()
        }
    };
    let mut out = Vec::new();
    if file.starts_with("multilayer") {
        let ml = FolderSource::new(work.join("multilayer/scene.exr"));
        out.push(class(ml.load(&options).map(|_| ()).map_err(|e| e.to_string())));
        out.push(class(ml.load(&strict).map(|_| ()).map_err(|e| e.to_string())));
    } else {
        let folder = FolderSource::new(work.join("folder"));
        out.push(class(folder.load(&options).map(|_| ()).map_err(|e| e.to_string())));
        out.push(class(folder.load(&strict).map(|_| ()).map_err(|e| e.to_string())));
        let name = file.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        if name == "camera.json" {
            out.push(class(read_camera(&work.join(file)).map(|_| ()).map_err(|e| e.to_string())));
        }
        if name.starts_with("environment") {
            out.push(class(read_probe(&work.join("folder"), &options).map(|_| ()).map_err(|e| e.to_string())));
        }
    }
    format!("{}: {}", file.display(), out.join(" / "))
}

fn copy_dir(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for e in std::fs::read_dir(from)? {
        let e = e?;
        let target = to.join(e.file_name());
        if e.file_type()?.is_dir() {
            copy_dir(&e.path(), &target)?;
        } else {
            std::fs::copy(e.path(), target)?;
        }
    }
    Ok(())
}

fn seed_files(seed: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    for sub in ["folder", "multilayer"] {
        if let Ok(d) = std::fs::read_dir(seed.join(sub)) {
            for e in d.flatten() {
                files.push(PathBuf::from(sub).join(e.file_name()));
            }
        }
    }
    files.sort();
    files
}

/// Write the seed: the bundled scene cropped to 8×6, as a folder with a probe and as one
/// multi-layer EXR.
fn make_seed(assets: &Path, seed: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let loaded = FolderSource::new(assets).load(&LoadOptions::default())?;
    let scene = loaded.scene;
    let (w, h, x0, y0) = (8usize, 6usize, 150usize, 150usize);
    let c = &scene.channels;
    let crop3 =
        |v: &[glam::Vec3]| -> Vec<glam::Vec3> { (0..w * h).map(|k| v[(y0 + k / w) * c.width + x0 + k % w]).collect() };
    let crop1 = |v: &[f32]| -> Vec<f32> { (0..w * h).map(|k| v[(y0 + k / w) * c.width + x0 + k % w]).collect() };
    let mut small = epbr_core::Channels::uniform(w, h, glam::Vec3::ONE, 0.5, 1.0);
    small.albedo = crop3(&c.albedo);
    small.normal = crop3(&c.normal);
    small.depth = crop1(&c.depth);
    small.roughness = crop1(&c.roughness);
    small.metallic = crop1(&c.metallic);
    small.transparency = crop1(&c.transparency);
    small.irradiance = crop3(&c.irradiance);
    small.mirror = c.mirror.as_deref().map(crop3);
    small.background = c.background.as_deref().map(crop3);
    let mut camera = scene.camera;
    camera.width = w;
    camera.height = h;
    let folder = seed.join("folder");
    epbr_core::io::write_folder(&folder, &camera, &small)?;
    let probe = epbr_core::synthetic::probe(8, 4);
    epbr_core::io::write_probe(&folder, &probe)?;
    let ml = seed.join("multilayer");
    std::fs::create_dir_all(&ml)?;
    std::fs::copy(folder.join("camera.json"), ml.join("camera.json"))?;
    use exr::prelude::*;
    let rgb = |name: &str, v: &[glam::Vec3]| {
        let chs = AnyChannels::sort(
            ["R", "G", "B"]
                .iter()
                .enumerate()
                .map(|(k, n)| AnyChannel::new(*n, FlatSamples::F32(v.iter().map(|p| p[k]).collect())))
                .collect(),
        );
        Layer::new((w, h), LayerAttributes::named(name), Encoding::FAST_LOSSLESS, chs)
    };
    let y = |name: &str, v: &[f32]| {
        let chs = AnyChannels::sort(std::iter::once(AnyChannel::new("Y", FlatSamples::F32(v.to_vec()))).collect());
        Layer::new((w, h), LayerAttributes::named(name), Encoding::FAST_LOSSLESS, chs)
    };
    let layers = vec![
        rgb("albedo", &small.albedo),
        rgb("normal", &small.normal),
        y("depth", &small.depth),
        y("roughness", &small.roughness),
        rgb("irradiance", &small.irradiance),
    ];
    Image::from_layers(ImageAttributes::new(IntegerBounds::from_dimensions((w, h))), layers)
        .write()
        .to_file(ml.join("scene.exr"))?;
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--make-seed") {
        let seed = PathBuf::from(args.get(1).map_or("tests/fuzz/seed", String::as_str));
        make_seed(Path::new("assets/shopfront"), &seed)?;
        println!("seed written to {}", seed.display());
        return Ok(());
    }
    let executions: usize = args.first().map_or(Ok(10_000), |a| a.parse())?;
    let seed = PathBuf::from(args.get(1).map_or("tests/fuzz/seed", String::as_str));
    let corpus_out = args.get(2).map(PathBuf::from);
    let files = seed_files(&seed);
    if files.is_empty() {
        return Err(format!("{}: no seed files (make them with --make-seed)", seed.display()).into());
    }
    let originals: Vec<Vec<u8>> = files.iter().map(|f| std::fs::read(seed.join(f))).collect::<Result<_, _>>()?;
    std::panic::set_hook(Box::new(|_| {}));
    let threads = rayon::current_num_threads();
    let classes: Mutex<BTreeMap<String, usize>> = Mutex::new(BTreeMap::new());
    let panics = Mutex::new(Vec::<(PathBuf, Vec<u8>)>::new());
    let saved = Mutex::new(0usize);
    // Work folders on tmpfs where there is one: each execution writes a file.
    let tmp = if Path::new("/dev/shm").is_dir() { PathBuf::from("/dev/shm") } else { std::env::temp_dir() };
    let root = tmp.join(format!("epbr-fuzz-{}", std::process::id()));
    let started = std::time::Instant::now();
    (0..threads).into_par_iter().try_for_each(|t| -> Result<(), String> {
        let work = root.join(format!("w{t}"));
        copy_dir(&seed, &work).map_err(|e| e.to_string())?;
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15 ^ (t as u64 + 1).wrapping_mul(0x1000_0000_01b3));
        let share = executions / threads + usize::from(t < executions % threads);
        for _ in 0..share {
            let k = rng.below(files.len());
            let json = files[k].extension().is_some_and(|e| e == "json");
            let input = mutate(&originals[k], json, &mut rng);
            let path = work.join(&files[k]);
            std::fs::write(&path, &input).map_err(|e| e.to_string())?;
            match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_loaders(&work, &files[k]))) {
                Ok(class) => {
                    let mut c = classes.lock().map_err(|e| e.to_string())?;
                    let n = c.entry(class).or_insert(0);
                    *n += 1;
                    if *n == 1 {
                        // At most 256 corpus entries: the first input of each outcome class.
                        if let Some(dir) = corpus_out.as_ref().filter(|_| saved.lock().is_ok_and(|s| *s < 256)) {
                            let mut s = saved.lock().map_err(|e| e.to_string())?;
                            let name = format!("{:04}_{}", *s, files[k].display().to_string().replace('/', "__"));
                            std::fs::create_dir_all(dir).map_err(|e| e.to_string())?;
                            std::fs::write(dir.join(name), &input).map_err(|e| e.to_string())?;
                            *s += 1;
                        }
                    }
                }
                Err(_) => panics.lock().map_err(|e| e.to_string())?.push((files[k].clone(), input.clone())),
            }
            std::fs::write(&path, &originals[k]).map_err(|e| e.to_string())?;
        }
        Ok(())
    })?;
    let _ = std::fs::remove_dir_all(&root);
    let classes = classes.into_inner().map_err(|e| e.to_string())?;
    let panics = panics.into_inner().map_err(|e| e.to_string())?;
    println!(
        "{executions} executions in {:.1} s on {threads} threads: {} outcome classes, {} panics",
        started.elapsed().as_secs_f64(),
        classes.len(),
        panics.len()
    );
    for (class, n) in classes.iter().rev().take(12) {
        println!("  {n:8}  {class}");
    }
    if let Some(dir) = &corpus_out {
        for (k, (file, input)) in panics.iter().enumerate() {
            let name = format!("panic_{k:04}_{}", file.display().to_string().replace('/', "__"));
            std::fs::write(dir.join(name), input)?;
        }
    }
    if !panics.is_empty() {
        return Err(format!("{} inputs panicked", panics.len()).into());
    }
    Ok(())
}
