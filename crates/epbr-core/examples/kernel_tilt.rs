//! What the separable pair's blindness to the ellipse's tilt costs: a plane with a
//! checkered mirror channel (8 px squares), seen at n·v ∈ {0.9, 0.5, 0.2} (the footprint
//! stretches along the plane of incidence by 1/(n·v)), with the plane of incidence
//! rotated by φ ∈ {0°, 22.5°, 45°} in the image (φ = 0: the ellipse is axis-aligned and the
//! separable pair is right up to its product-of-marginals profile). For roughness 0.1,
//! 0.3 and 0.6 it prints the PSNR of the separable composite against the exact 2D one
//! (both with the tail, which follows the tilt), over the specular layer.
//!
//! ```text
//! cargo run --release -p epbr-core --example kernel_tilt
//! ```

use epbr_core::camera::Camera;
use epbr_core::scene::Channels;
use epbr_core::settings::KernelMode;
use epbr_core::{Scene, Settings};
use glam::Vec3;

const SIZE: usize = 96;

fn scene(roughness: f32, n_dot_v: f32, phi_deg: f32) -> Scene {
    let camera = Camera::looking_down_z(SIZE, SIZE, 40.0);
    let beta = n_dot_v.clamp(0.05, 1.0).acos();
    let phi = phi_deg.to_radians();
    // Tilted towards +y by β, then the tilt's direction rotated by φ about the view axis.
    let n = Vec3::new(-phi.sin() * beta.sin(), phi.cos() * beta.sin(), beta.cos()).normalize();
    let p0 = Vec3::new(0.0, 0.0, -2.0);
    let mut c = Channels::uniform(SIZE, SIZE, Vec3::splat(0.5), roughness, 2.0);
    let mut mirror = vec![Vec3::ZERO; c.len()];
    for j in 0..SIZE {
        for i in 0..SIZE {
            let idx = j * SIZE + i;
            let d = camera.ray_dir(i as f32, j as f32);
            let t = n.dot(p0) / n.dot(d);
            c.depth[idx] = if t > 0.0 { t } else { 0.0 };
            c.normal[idx] = n;
            mirror[idx] = if (i / 8 + j / 8) % 2 == 0 { Vec3::ONE } else { Vec3::splat(0.1) };
        }
    }
    c.mirror = Some(mirror);
    c.mirror_distance = Some(vec![2.0; c.len()]);
    Scene::new(camera, c).0
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("separable against exact 2D (specular layer, PSNR dB), {SIZE}x{SIZE}, checkered mirror");
    println!("| roughness | n·v | φ = 0° | φ = 22.5° | φ = 45° |\n|---|---|---|---|---|");
    for roughness in [0.1f32, 0.3, 0.6] {
        for n_dot_v in [0.9f32, 0.5, 0.2] {
            let mut row = format!("| {roughness} | {n_dot_v} |");
            for phi in [0.0f32, 22.5, 45.0] {
                let s = scene(roughness, n_dot_v, phi);
                let separable = epbr_core::reference::composite_scene(&s, &Settings::default())?.layers.specular;
                let exact = Settings { kernel_mode: KernelMode::Exact2d, ..Settings::default() };
                let exact = epbr_core::reference::composite_scene(&s, &exact)?.layers.specular;
                let peak = exact.iter().map(|p| p.max_element()).fold(1e-6f32, f32::max);
                let scale = |v: &[Vec3]| v.iter().map(|p| *p / peak).collect::<Vec<_>>();
                row += &format!(" {:.1} |", epbr_core::metrics::psnr(&scale(&separable), &scale(&exact)));
            }
            println!("{row}");
        }
    }
    Ok(())
}
