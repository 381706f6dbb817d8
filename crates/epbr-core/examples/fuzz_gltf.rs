//! A structural mutation fuzzer for the glTF loader: each execution replaces one to three
//! values of the fixture's JSON (`tests/fixtures/gltf/scene.gltf`) — anywhere in the tree —
//! with an extreme number, a negative, a wrong type, null or an empty container, writes it,
//! and loads and renders it (24×16) under `catch_unwind`. Every input must load or be refused with a typed
//! error; panics are counted and the first few written out.
//!
//! `cargo run --release -p epbr-core --example fuzz_gltf -- [EXECUTIONS] [PANICS_OUT] [CORPUS_OUT]`
//!
//! With `CORPUS_OUT`, the first input of each outcome class is written there: the corpus
//! `tests/fuzz/gltf` is such a set, replayed by `tests/fuzz_corpus.rs`.

use epbr_core::io::gltf::GltfScene;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::PathBuf;

#[path = "shared/rng.rs"]
mod rng;
use rng::Rng;

/// Every path to a value in the tree (object keys and array indices).
fn paths(v: &Value, at: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    out.push(at.clone());
    match v {
        Value::Object(m) => {
            for (k, c) in m {
                at.push(k.clone());
                paths(c, at, out);
                at.pop();
            }
        }
        Value::Array(a) => {
            for (k, c) in a.iter().enumerate() {
                at.push(k.to_string());
                paths(c, at, out);
                at.pop();
            }
        }
        _ => {}
    }
}

fn get_mut<'a>(v: &'a mut Value, path: &[String]) -> Option<&'a mut Value> {
    path.iter().try_fold(v, |v, k| match v {
        Value::Object(m) => m.get_mut(k),
        Value::Array(a) => k.parse::<usize>().ok().and_then(|i| a.get_mut(i)),
        _ => None,
    })
}

fn wild(rng: &mut Rng) -> Value {
    match rng.below(12) {
        0 => Value::from(0),
        1 => Value::from(-1),
        2 => Value::from(u32::MAX),
        3 => Value::from(i64::MAX),
        4 => Value::from(1e300),
        5 => Value::from(-0.0),
        6 => Value::Null,
        7 => Value::from("x"),
        8 => Value::Array(vec![]),
        9 => serde_json::json!({}),
        10 => Value::from(rng.below(40)),
        _ => Value::from(0.5),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let executions: usize = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(2000);
    let out = args.get(2).map(PathBuf::from);
    let corpus = args.get(3).map(PathBuf::from);
    if let Some(one) = args.get(1).filter(|a| a.ends_with(".gltf")) {
        // Replay one input, with the panic's message.
        println!("{:?}", GltfScene::load(std::path::Path::new(one)).map(|s| s.primitives.len()));
        return;
    }
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/gltf/scene.gltf");
    let seed: Value = serde_json::from_str(&std::fs::read_to_string(&root).expect("fixture")).expect("json");
    let mut all = Vec::new();
    paths(&seed, &mut Vec::new(), &mut all);
    let work = std::env::temp_dir().join(format!("epbr-fuzz-gltf-{}", std::process::id()));
    std::fs::create_dir_all(&work).expect("work");
    let file = work.join("scene.gltf");
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut classes: BTreeMap<String, usize> = BTreeMap::new();
    let mut panics = 0;
    std::panic::set_hook(Box::new(|_| {}));
    for k in 0..executions {
        let mut j = seed.clone();
        // What was changed, array indices dropped: an input that loads is classed by it.
        let mut changed = Vec::new();
        for _ in 0..1 + rng.below(3) {
            let path = &all[rng.below(all.len())];
            if let Some(v) = get_mut(&mut j, path) {
                *v = wild(&mut rng);
                let named: Vec<&str> =
                    path.iter().map(String::as_str).filter(|k| k.parse::<usize>().is_err()).collect();
                changed.push(named.join("."));
            }
        }
        changed.sort();
        let text = serde_json::to_string(&j).expect("json");
        std::fs::write(&file, &text).expect("write");
        // A scene that loads is also rendered, small: its values reach the rasterizer,
        // the shadow maps and the lighting.
        let render = || {
            let scene = GltfScene::load(&file)?;
            let options = epbr_core::render::RenderOptions {
                size: Some((24, 16)),
                lighting: epbr_core::lighting::LightingSettings {
                    shadows: epbr_core::lighting::shadow::ShadowSettings { resolution: 32, ..Default::default() },
                    ..Default::default()
                },
                ..Default::default()
            };
            epbr_core::render::GltfSource::new(&file, options).render(&epbr_core::LoadOptions::default()).map(|_| scene)
        };
        let class = match std::panic::catch_unwind(render) {
            Ok(Ok(_)) => format!("loaded: {}", changed.join(" ")),
            Ok(Err(e)) => {
                let msg = e.to_string();
                let msg = msg.split(": ").nth(1).unwrap_or("").chars().take(40).collect::<String>();
                format!("refused: {msg}")
            }
            Err(_) => {
                panics += 1;
                if let Some(dir) = &out {
                    let _ = std::fs::create_dir_all(dir);
                    let _ = std::fs::write(dir.join(format!("panic_{k}.gltf")), &text);
                }
                "PANIC".to_string()
            }
        };
        if let (Some(dir), false) = (&corpus, classes.contains_key(&class)) {
            let _ = std::fs::create_dir_all(dir);
            let _ = std::fs::write(dir.join(format!("{:03}.gltf", classes.len())), &text);
        }
        *classes.entry(class).or_default() += 1;
    }
    let _ = std::fs::remove_dir_all(&work);
    println!("{executions} executions, {} outcome classes, {panics} panics", classes.len());
    let loaded: usize = classes.iter().filter(|(c, _)| c.starts_with("loaded")).map(|(_, n)| n).sum();
    println!("  loaded and rendered: {loaded}");
}
