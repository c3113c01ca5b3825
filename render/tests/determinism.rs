//! Same scene + seeds → identical image bytes and depth bits (two renderers, repeated
//! renders, photometric noise); a different texture seed changes the image.
//! Fails (does not skip) when no GPU adapter exists.
#![allow(missing_docs)]

mod common;

use render::{Photometric, RenderOptions, Renderer};

fn render_once(seed: u64, opts: RenderOptions) -> render::RenderedFrame {
    let scene = common::room_scene(seed);
    let mut r = Renderer::new(&scene, &[common::radtan(), common::radtan()], opts)
        .expect("renderer (GPU adapter needed)");
    let right = common::room_pose(0.3) * nalgebra::Translation3::new(0.11, 0.0, 0.0);
    r.render(&[common::room_pose(0.3), right], 300_000_000)
        .unwrap()
}

fn depth_bits(f: &render::RenderedFrame) -> Vec<Vec<u32>> {
    f.depths
        .iter()
        .map(|d| d.data.iter().map(|z| z.to_bits()).collect())
        .collect()
}

#[test]
fn same_seed_same_bytes() {
    let opts = RenderOptions {
        photometric: Some(Photometric {
            gain: 1.1,
            vignetting: 0.3,
            full_well_e: 5000.0,
            read_noise_sigma: 2.0,
            seed: 9,
            defocus_sigma_px: 0.7,
        }),
        ..Default::default()
    };
    let a = render_once(3, opts.clone());
    let b = render_once(3, opts.clone());
    assert_eq!(
        a.images, b.images,
        "images differ between two renderers of the same scene"
    );
    assert_eq!(depth_bits(&a), depth_bits(&b));

    // Same renderer, same pose twice.
    let scene = common::room_scene(3);
    let mut r = Renderer::new(&scene, &[common::radtan()], opts.clone()).unwrap();
    let f1 = r.render(&[common::room_pose(1.0)], 7).unwrap();
    let _ = r.render(&[common::room_pose(2.0)], 8).unwrap();
    let f2 = r.render(&[common::room_pose(1.0)], 7).unwrap();
    assert_eq!(f1.images, f2.images);

    // Negative controls: another texture seed or noise seed changes the bytes.
    let c = render_once(4, opts.clone());
    let differ = a.images[0]
        .data
        .iter()
        .zip(&c.images[0].data)
        .filter(|(x, y)| x != y)
        .count();
    assert!(
        differ > a.images[0].data.len() / 2,
        "texture seed had no effect ({differ} px differ)"
    );
    let mut opts2 = opts.clone();
    opts2.photometric.as_mut().unwrap().seed = 10;
    let d = render_once(3, opts2);
    assert_ne!(a.images, d.images, "noise seed had no effect");
}
