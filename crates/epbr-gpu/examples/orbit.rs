//! An engine-style loop: load a .glb, orbit the camera around the scene over N frames on a
//! headless device, record each frame's G-buffer, lighting and composite into one
//! encoder, and print the milliseconds per frame and the GPU memory held.
//!
//! `cargo run --release -p epbr-gpu --example orbit -- SCENE.glb [--environment ENV.exr|R,G,B]
//! [--size WxH] [--frames N] [--out DIR] [--split]`
//!
//! Frame 0 also rasterizes the shadow maps and installs the environment probe; each
//! frame's time is encode to GPU idle (wall time: what an engine waits for), the frames
//! are downloaded and written (`--out`) outside it. `--split` submits the lit G-buffer and
//! the composite apart and times each (a frame is then two submissions).

use epbr_core::io::gltf::{CameraNode, GltfScene};
use epbr_core::lighting::{Environment, LightingSettings};
use epbr_core::probe::ProbeImage;
use epbr_gpu::{Context, SceneRenderer, Settings};
use glam::{Mat4, Vec3};
use std::path::PathBuf;
use std::time::Instant;

struct Args {
    scene: PathBuf,
    environment: Environment,
    size: (u32, u32),
    frames: usize,
    out: Option<PathBuf>,
    split: bool,
}

fn parse() -> Result<Args, Box<dyn std::error::Error>> {
    let mut it = std::env::args().skip(1);
    let mut a = Args {
        scene: PathBuf::new(),
        environment: Environment::Constant(Vec3::ZERO),
        size: (1280, 720),
        frames: 24,
        out: None,
        split: false,
    };
    while let Some(arg) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{arg} needs a value"));
        match arg.as_str() {
            "--environment" => {
                let v = value()?;
                a.environment = if v.ends_with(".exr") {
                    let (width, height, texels) = epbr_core::io::read_rgb_exr(v.as_ref(), 1 << 26)?;
                    Environment::Image(ProbeImage { width, height, texels })
                } else {
                    let c: Vec<f32> = v.split(',').map(str::parse).collect::<Result<_, _>>()?;
                    let [r, g, b] = c[..] else { return Err(format!("--environment {v}: R,G,B or an .exr").into()) };
                    Environment::Constant(Vec3::new(r, g, b))
                };
            }
            "--size" => {
                let v = value()?;
                let (w, h) = v.split_once('x').ok_or(format!("--size {v}: WxH"))?;
                a.size = (w.parse()?, h.parse()?);
            }
            "--frames" => a.frames = value()?.parse()?,
            "--out" => a.out = Some(value()?.into()),
            "--split" => a.split = true,
            _ if a.scene.as_os_str().is_empty() => a.scene = arg.into(),
            _ => return Err(format!("unexpected argument {arg}").into()),
        }
    }
    if a.scene.as_os_str().is_empty() {
        return Err(
            "usage: orbit SCENE.glb [--environment ENV.exr|R,G,B] [--size WxH] [--frames N] [--out DIR] [--split]"
                .into(),
        );
    }
    Ok(a)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = parse()?;
    let scene = GltfScene::load(&args.scene)?;
    let ctx = Context::headless()?;
    println!("{} on {}", args.scene.display(), ctx.adapter);
    let start = scene.cameras.first().cloned().unwrap_or_else(|| epbr_core::render::framing_camera(&scene));
    let (lo, hi) = scene.bounds().unwrap_or((Vec3::splat(-1.0), Vec3::splat(1.0)));
    let centre = (lo + hi) * 0.5;
    let t = Instant::now();
    let mut renderer = SceneRenderer::new(
        &ctx.device,
        &ctx.queue,
        &scene,
        &args.environment,
        LightingSettings::default(),
        Settings::default(),
    )?;
    println!("upload and pipelines: {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    let (w, h) = args.size;
    let output = epbr_gpu::context::output_texture(&ctx, "orbit frame", w, h);
    let output_view = output.create_view(&Default::default());
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir)?;
    }
    let mut times = Vec::new();
    for k in 0..args.frames {
        // A quarter turn about the vertical through the scene's centre, over the frames.
        let angle = std::f32::consts::FRAC_PI_2 * k as f32 / args.frames.max(1) as f32;
        let orbit = Mat4::from_translation(centre) * Mat4::from_rotation_y(angle) * Mat4::from_translation(-centre);
        let camera = CameraNode { camera_to_world: orbit * start.camera_to_world, ..start.clone() };
        let t = Instant::now();
        let mut encoder = ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("frame") });
        if args.split {
            // The two halves submitted and waited for apart, to time each.
            renderer.encode_lit_gbuffer(&mut encoder, &camera, w, h)?;
            ctx.queue.submit([encoder.finish()]);
            ctx.device.poll(wgpu::PollType::wait_indefinitely())?;
            let lit = t.elapsed().as_secs_f64() * 1e3;
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            renderer.encode_composite(&mut encoder, &output_view)?;
            ctx.queue.submit([encoder.finish()]);
            ctx.device.poll(wgpu::PollType::wait_indefinitely())?;
            let ms = t.elapsed().as_secs_f64() * 1e3;
            times.push(ms);
            println!("frame {k:3}: {ms:8.1} ms (G-buffer and lighting {lit:.1} ms, composite {:.1} ms)", ms - lit);
        } else {
            renderer.encode(&mut encoder, &camera, w, h, &output_view)?;
            ctx.queue.submit([encoder.finish()]);
            ctx.device.poll(wgpu::PollType::wait_indefinitely())?;
            let ms = t.elapsed().as_secs_f64() * 1e3;
            times.push(ms);
            println!("frame {k:3}: {ms:8.1} ms");
        }
        if let Some(dir) = &args.out {
            let image = epbr_gpu::context::download(&ctx, &output)?;
            epbr_core::io::write_rgb_exr(&dir.join(format!("frame{k:04}.exr")), w as usize, h as usize, &image, true)?;
        }
    }
    let steady = &times[1.min(times.len())..];
    if !steady.is_empty() {
        let mut sorted = steady.to_vec();
        sorted.sort_by(f64::total_cmp);
        let median = if sorted.len() % 2 == 0 {
            (sorted[sorted.len() / 2 - 1] + sorted[sorted.len() / 2]) * 0.5
        } else {
            sorted[sorted.len() / 2]
        };
        println!(
            "{w}x{h}: first frame {:.1} ms, then median {:.1} ms over {} frames; GPU memory {:.1} MB",
            times[0],
            median,
            steady.len(),
            renderer.allocated_bytes() as f64 / 1e6
        );
    }
    Ok(())
}
