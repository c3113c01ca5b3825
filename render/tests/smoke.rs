#![allow(missing_docs)]
mod common;
use render::*;
fn run(name: &str, scene: &Scene, cam: CameraModel, opts: RenderOptions) {
    let mut r = Renderer::new(scene, &[cam], opts).unwrap();
    let f = r.render(&[common::room_pose(0.0)], 0).unwrap();
    let t0 = std::time::Instant::now();
    for i in 0..40 {
        r.render(&[common::room_pose(i as f64 * 0.05)], i).unwrap();
    }
    let fps = 40.0 / t0.elapsed().as_secs_f64();
    eprintln!("{name}: fps {fps:.1}");
    let _ = f;
}
#[test]
fn smoke() {
    let o = RenderOptions::default();
    let empty = Scene::default();
    run("empty pin", &empty, common::pinhole(), o);
}
