//! Texture quality on frames of a room world (a Vicon-room-like layout): FAST-9 corner
//! count and 8x6 grid coverage, and KLT tracking against the true optical flow computed
//! from depth and poses. Prints the figures. Fails (does not skip) without a GPU adapter.
#![allow(missing_docs)]

mod common;

use nalgebra::{Isometry3, Point2};
use render::analysis::{Corner, LkParams, fast9, grid_coverage, track_lk};
use render::{CameraModel, RenderOptions, RenderedFrame, Renderer};

/// FAST threshold, gray levels (ORB's default).
const FAST_THRESHOLD: u8 = 20;
/// Camera rate of the issue: 20 Hz.
const DT_S: f64 = 0.05;

#[test]
fn corners_and_flow() {
    let scene = common::room_scene(1);
    let model = common::radtan();
    let mut r = Renderer::new(&scene, &[model], RenderOptions::default())
        .expect("renderer (GPU adapter needed)");
    let mut min_corners = usize::MAX;
    let mut min_cov = f64::MAX;
    let mut errors = Vec::new();
    for k in 0..5 {
        let t = 1.7 * k as f64;
        let (pa, pb) = (common::room_pose(t), common::room_pose(t + DT_S));
        let fa = r.render(&[pa], 0).unwrap();
        let fb = r.render(&[pb], 0).unwrap();
        let (img_a, img_b) = (&fa.images[0], &fb.images[0]);
        let corners = fast9(img_a, FAST_THRESHOLD);
        let cov = grid_coverage(&corners, img_a.width, img_a.height, 8, 6);
        eprintln!(
            "frame {k}: {} FAST-9 corners (t = {FAST_THRESHOLD}), grid coverage {:.2}",
            corners.len(),
            cov
        );
        min_corners = min_corners.min(corners.len());
        min_cov = min_cov.min(cov);

        let (pts, truth) = true_flow(&model, (&pa, &pb), (&fa, &fb), &corners);
        let tracked = track_lk(img_a, img_b, &pts, &LkParams::default());
        for (t, q) in tracked.iter().zip(&truth) {
            if let Some(t) = t {
                errors.push(((t[0] as f64 - q.x).powi(2) + (t[1] as f64 - q.y).powi(2)).sqrt());
            } else {
                errors.push(f64::INFINITY);
            }
        }
    }
    errors.sort_by(|a, b| a.total_cmp(b));
    let median = errors[errors.len() / 2];
    let p90 = errors[errors.len() * 9 / 10];
    eprintln!(
        "KLT vs true flow over {} tracks: median {:.3} px, 90th percentile {:.3} px; min corners {}, min coverage {:.2}",
        errors.len(),
        median,
        p90,
        min_corners,
        min_cov
    );
    assert!(min_corners >= 300, "only {min_corners} corners");
    assert!(min_cov >= 0.9, "grid coverage {min_cov}");
    assert!(median < 0.2, "KLT median error {median} px");
}

/// The strongest corners of frame a (at most 150) away from depth edges and visible in
/// frame b, with their true positions in frame b from depth and poses.
fn true_flow(
    model: &CameraModel,
    (pa, pb): (&Isometry3<f64>, &Isometry3<f64>),
    (fa, fb): (&RenderedFrame, &RenderedFrame),
    corners: &[Corner],
) -> (Vec<[f32; 2]>, Vec<Point2<f64>>) {
    let img_a = &fa.images[0];
    let mut strong = corners.to_vec();
    strong.sort_by(|a, b| b.score.total_cmp(&a.score));
    let (depth_a, depth_b) = (&fa.depths[0], &fb.depths[0]);
    let mut pts = Vec::new();
    let mut truth = Vec::new();
    for c in strong.iter() {
        if pts.len() >= 150 {
            break;
        }
        let (u, v) = (c.u, c.v);
        if u < 20 || v < 20 || u + 20 >= img_a.width || v + 20 >= img_a.height {
            continue;
        }
        let z = depth_a.get(u, v);
        let flat = [(-2i32, 0i32), (2, 0), (0, -2), (0, 2)]
            .iter()
            .all(|&(du, dv)| {
                (depth_a.get((u as i32 + du) as u32, (v as i32 + dv) as u32) - z).abs() < 0.02 * z
            });
        if !z.is_finite() || !flat {
            continue;
        }
        let ray = model.unproject(&Point2::new(u as f64, v as f64)).unwrap();
        let p_world = pa * nalgebra::Point3::from(ray * z as f64);
        let p_b = pb.inverse() * p_world;
        let Some(q) = model.project(&p_b.coords) else {
            continue;
        };
        if q.x < 20.0
            || q.y < 20.0
            || q.x > img_a.width as f64 - 21.0
            || q.y > img_a.height as f64 - 21.0
        {
            continue;
        }
        // Not occluded in frame b.
        let zb = depth_b.get(q.x.round() as u32, q.y.round() as u32) as f64;
        if (zb - p_b.z).abs() > 0.02 * p_b.z {
            continue;
        }
        pts.push([u as f32, v as f32]);
        truth.push(q);
    }
    (pts, truth)
}
