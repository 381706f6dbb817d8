//! A chrome sphere before a plane mirror that faces the camera under an analytic sky
//! (`epbr_core::synthetic::facing_mirror`, ray-traced exactly): the traced path (SSRT over
//! the frame, then the exactly traced probe at the camera) against the exact image.

use epbr_core::metrics::psnr_tonemapped;
use epbr_core::reference::composite_scene;
use epbr_core::settings::{BackFaceHit, SsrtSettings};
use epbr_core::synthetic::{facing_mirror, facing_mirror_probe, facing_mirror_sees_the_sphere};
use epbr_core::Settings;
use glam::Vec3;

#[test]
fn a_sphere_before_a_mirror_that_faces_the_camera() {
    let (given, exact) = facing_mirror(128, 96);
    let back = facing_mirror_sees_the_sphere(&given);
    assert!(back.len() > 300, "{} wall pixels see the sphere", back.len());
    // With the exact mirror channel the composite is the exact image (F = 1).
    let out = composite_scene(&given, &Settings::default()).expect("composites");
    let with_given = psnr_tonemapped(&out.layers.image, &exact);
    let mut traced = given.clone().with_probe(facing_mirror_probe(512, 256));
    traced.channels.mirror = None;
    // Both marches: the Hi-Z walk (the default) and the linear march, which also detects
    // the exits of rays that went through the sphere.
    for hiz in [true, false] {
        let score = |back_faces: BackFaceHit| {
            let ssrt = SsrtSettings { back_faces, hiz, ..SsrtSettings::default() };
            let out = composite_scene(&traced, &Settings { ssrt, ..Settings::default() }).expect("composites");
            let pick = |v: &[Vec3]| back.iter().map(|&i| v[i]).collect::<Vec<_>>();
            let dark = back.iter().filter(|&&i| out.mirror[i].max_element() < 0.05).count();
            (psnr_tonemapped(&out.layers.image, &exact), psnr_tonemapped(&pick(&out.layers.image), &pick(&exact)), dark)
        };
        let (kept, kept_back, kept_dark) = score(BackFaceHit::MirroredNormal);
        let (passed, passed_back, passed_dark) = score(BackFaceHit::MarchOn);
        let march = if hiz { "Hi-Z" } else { "linear" };
        eprintln!(
            "given {with_given:.2} dB; traced, {march}: mirrored normal {kept:.2} dB ({kept_back:.2} dB on the {} pixels that see the sphere's back, {kept_dark} dark), march on {passed:.2} dB ({passed_back:.2} dB, {passed_dark} dark)",
            back.len()
        );
        // Measured: given 126.8 dB; kept and re-shaded as backs, Hi-Z 34.87 dB (20.64 on
        // the back pixels), linear 34.04 (19.65); marched past 32.29 (17.68) and 32.06 (17.45).
        assert!(with_given >= 40.0, "given mirror {with_given:.2} dB");
        assert!(kept >= 33.0 && kept >= passed + 1.0, "{march}: traced {kept:.2} dB against {passed:.2} marched past");
        assert!(kept_back >= passed_back + 1.5, "{march}: back pixels {kept_back:.2} dB against {passed_back:.2}");
        assert!(kept_dark == 0, "{march}: {kept_dark} pixels that see the sphere's back are dark");
    }
}
