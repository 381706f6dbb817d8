//! Embedding epbr in an engine: composite on *your* device and queue, from *your*
//! textures, recording into *your* command encoder. Copy this file as a starting point.
//!
//! `cargo run --release -p epbr-gpu --example headless`
//!
//! Here the "engine" is a headless wgpu device whose G-buffer textures are filled from
//! the synthetic scene; in an engine they are the render targets of your G-buffer pass.
//! It shows what an engine has: a hardware depth buffer (z/w of its projection), its own
//! material packing, an Rgba16Float output, features it states without counting pixels,
//! and one encoder per frame shared with its own passes.

use epbr_gpu::{
    Compositor, Frame, FrameInputs, FrameOutputs, HardwareDepth, MaterialChannels, ProbeInput, ProbeLayout,
    SceneFeatures, Settings,
};
use wgpu::util::DeviceExt;

fn gbuffer_texture(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    label: &str,
    w: u32,
    h: u32,
    texels: &[[f32; 4]],
) -> wgpu::Texture {
    device.create_texture_with_data(
        queue,
        &wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba32Float,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        },
        wgpu::util::TextureDataOrder::LayerMajor,
        bytemuck::cast_slice(texels),
    )
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // 1. Your engine's device and queue (here: a headless one).
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))?;
    let features = adapter.features() & wgpu::Features::TIMESTAMP_QUERY;
    let (device, queue) = pollster::block_on(
        adapter.request_device(&wgpu::DeviceDescriptor { required_features: features, ..Default::default() }),
    )?;
    println!("adapter: {}", adapter.get_info().name);

    // 2. Your G-buffer. Normals in camera space; depth as your depth pass left it (z/w of
    //    your projection, here a standard one cleared to 1); material packed your way,
    //    here (metallic, roughness, transparency, _).
    let (w, h) = (640u32, 360u32);
    let scene = epbr_core::synthetic::scene(w as usize, h as usize);
    let c = &scene.channels;
    let rgb = |v: &[glam::Vec3]| v.iter().map(|p| [p.x, p.y, p.z, 1.0]).collect::<Vec<_>>();
    let albedo = gbuffer_texture(&device, &queue, "albedo", w, h, &rgb(&c.albedo));
    let normal = gbuffer_texture(&device, &queue, "normal", w, h, &rgb(&c.normal));
    let projection = glam::Mat4::perspective_rh(scene.camera.fov_y, w as f32 / h as f32, 0.1, 100.0);
    let hardware_z: Vec<[f32; 4]> = (0..c.len())
        .map(|idx| {
            if c.depth[idx] <= 0.0 {
                return [1.0, 0.0, 0.0, 0.0];
            }
            let p = scene.camera.ray_dir((idx % w as usize) as f32, (idx / w as usize) as f32) * c.depth[idx];
            let q = projection * p.extend(1.0);
            [q.z / q.w, 0.0, 0.0, 0.0]
        })
        .collect();
    let depth = gbuffer_texture(&device, &queue, "depth", w, h, &hardware_z);
    let material_texels: Vec<[f32; 4]> =
        (0..c.len()).map(|i| [c.metallic[i], c.roughness[i], c.transparency[i], 0.0]).collect();
    let material = gbuffer_texture(&device, &queue, "material", w, h, &material_texels);
    let irradiance = gbuffer_texture(&device, &queue, "irradiance", w, h, &rgb(&c.irradiance));
    let background = gbuffer_texture(&device, &queue, "background", w, h, &rgb(c.background.as_deref().unwrap_or(&[])));
    // The radiance of your lit opaque pass: SSRT traces the mirror direction over it.
    let radiance = gbuffer_texture(&device, &queue, "radiance", w, h, &rgb(c.radiance.as_deref().unwrap_or(&[])));
    let output = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("epbr output"),
        size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba16Float,
        usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::TEXTURE_BINDING,
        view_formats: &[],
    });
    let v = |t: &wgpu::Texture| t.create_view(&Default::default());
    let (albedo_v, normal_v, depth_v, material_v, irradiance_v, background_v, radiance_v, output_v) =
        (v(&albedo), v(&normal), v(&depth), v(&material), v(&irradiance), v(&background), v(&radiance), v(&output));

    // 3. Your reflection probe, as engines keep them: a cube map (here 32² faces sampled
    //    from the synthetic environment; no distance map, so it lies at infinity).
    let env = epbr_core::synthetic::probe(128, 64);
    let face = 32usize;
    let cube_texels: Vec<[f32; 4]> = (0..6)
        .flat_map(|f| (0..face * face).map(move |k| (f, k)))
        .map(|(f, k)| {
            let d = epbr_core::probe::cube_texel_dir(f, k % face, k / face, face);
            let v = env.radiance.sample(d);
            [v.x, v.y, v.z, 1.0]
        })
        .collect();
    let cube = device.create_texture_with_data(
        &queue,
        &wgpu::TextureDescriptor {
            label: Some("reflection probe"),
            size: wgpu::Extent3d { width: face as u32, height: face as u32, depth_or_array_layers: 6 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba32Float,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        },
        wgpu::util::TextureDataOrder::LayerMajor,
        bytemuck::cast_slice(&cube_texels),
    );
    let cube_view = cube.create_view(&wgpu::TextureViewDescriptor {
        dimension: Some(wgpu::TextureViewDimension::Cube),
        ..Default::default()
    });

    // 4. What the frame contains, as an engine knows it without counting pixels: the safe
    //    statement, narrowed by what it knows (a background and a lit radiance image are
    //    given, rays that leave the screen read the probe). No mirror image: it is traced.
    let features = SceneFeatures {
        background_given: true,
        radiance_given: true,
        probe_given: true,
        ..SceneFeatures::conservative(u64::from(w * h))
    };
    let frame = Frame {
        width: w,
        height: h,
        fov_y: scene.camera.fov_y,
        max_depth: 10.0,
        features,
        camera_to_world: scene.camera.camera_to_world,
        hardware_depth: Some(HardwareDepth { clip_to_view: projection.inverse(), clear: 1.0 }),
        depth_in_normal_w: false,
        pre_exposure: 1.0,
    };

    // 5. Once: the compositor on your device, and the probe (again whenever it changes).
    //    Every frame: encode, submit with your work.
    let mut compositor = Compositor::new(&device, &queue, Settings::default())?;
    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("probe") });
    compositor.set_probe(
        &mut encoder,
        &ProbeInput {
            radiance: &cube_view,
            distance: None,
            max_distance: 0.0,
            layout: ProbeLayout::Cube,
            position: env.position,
            to_world: env.to_world,
        },
    )?;
    queue.submit([encoder.finish()]);
    println!("probe prepared: passes {:?}", compositor.dispatched());
    // Build the pipelines these frames need now, not in the first frame.
    let started = std::time::Instant::now();
    let pipelines = compositor.prepare(&frame, wgpu::TextureFormat::Rgba16Float, false)?;
    println!("{pipelines} pipelines built in {:.0} ms", started.elapsed().as_secs_f64() * 1e3);
    for frame_index in 0..3 {
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("frame") });
        // ... your G-buffer and lighting passes ...
        compositor.encode(
            &mut encoder,
            &frame,
            &FrameInputs {
                albedo: &albedo_v,
                normal: &normal_v,
                depth: &depth_v,
                material: &material_v,
                material_channels: MaterialChannels { roughness: 1, metallic: 0, transparency: 2, coverage: 3 },
                irradiance: &irradiance_v,
                mirror: None,
                background: Some(&background_v),
                distances: None,
                radiance: Some(&radiance_v),
                emission: None,
            },
            &FrameOutputs { image: &output_v, layers: None },
        )?;
        // ... your tonemapping / present pass reads `output` ...
        queue.submit([encoder.finish()]);
        let timings = compositor.read_timings()?;
        let total: f64 = timings.iter().map(|t| t.ms).sum();
        println!("frame {frame_index}: passes {:?}, GPU {total:.3} ms", compositor.dispatched());
        for t in &timings {
            println!("    {:18} {:.3} ms", t.pass, t.ms);
        }
    }
    println!("compositor memory: {:.1} MiB", compositor.allocated_bytes() as f64 / (1 << 20) as f64);
    Ok(())
}
