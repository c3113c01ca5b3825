//! Projection consistency between the camera model and the rendered images.
//!
//! * Depth: points on a (white, oblique) wall are projected with `CameraModel::project`; the
//!   rendered depth there (bilinear over the 4 neighbouring pixels, all on the wall) must
//!   match the point's true `z` in the camera frame to 1 cm.
//! * Marker: an 8 cm black square (turned 30° in the wall plane so its edges are slanted in
//!   the image: point-sampled edge positions are then not all quantized the same way), 1 mm
//!   proud of a white wall, is placed at a known 3D point;
//!   the intensity-weighted centroid of its darkness must lie within 0.5 px of the point's
//!   projection, for pinhole, radtan and equidistant cameras, with and without
//!   supersampling, at the image centre and near the corners (strongest distortion).
//!
//! Fails (does not skip) when no GPU adapter exists.
#![allow(missing_docs)]

mod common;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use render::{CameraModel, RenderOptions, Renderer, Scene, TextureSpec, shape_mesh};
use sim::ObjectShape;

/// The wall: plane through `wall_origin` with normal `wall_normal` (towards the camera).
struct Setup {
    wall_from_object: Isometry3<f64>,
}

impl Setup {
    fn new() -> Self {
        // A 60 x 20 m wall (filling the view) 4 m in front of the origin, turned 25° about the
        // vertical.
        let rot = UnitQuaternion::from_euler_angles(0.0, 0.0, 25f64.to_radians());
        Self {
            wall_from_object: Isometry3::from_parts(Translation3::new(4.0, 0.0, 1.5), rot),
        }
    }
    /// A point on the wall's front face (object frame: face at x = -0.05, spanning y, z).
    fn on_wall(&self, y: f64, z: f64, proud_m: f64) -> Point3<f64> {
        self.wall_from_object * Point3::new(-0.05 - proud_m, y, z)
    }
    fn scene(&self, markers: &[(f64, f64)]) -> Scene {
        let mut s = Scene::default();
        s.meshes.push(shape_mesh(
            &ObjectShape::Cuboid {
                half_extents_m: Vector3::new(0.05, 30.0, 10.0),
            },
            &self.wall_from_object,
            TextureSpec::Solid { gray: 1.0 },
        ));
        for &(y, z) in markers {
            // 8 cm square, 1 mm thick, front face 1 mm in front of the wall.
            let c = self.wall_from_object * Point3::new(-0.05 - 0.0005, y, z);
            let turn = UnitQuaternion::from_euler_angles(30f64.to_radians(), 0.0, 0.0);
            s.meshes.push(shape_mesh(
                &ObjectShape::Cuboid {
                    half_extents_m: Vector3::new(0.0005, 0.04, 0.04),
                },
                &Isometry3::from_parts(
                    Translation3::from(c.coords),
                    self.wall_from_object.rotation * turn,
                ),
                TextureSpec::Solid { gray: 0.0 },
            ));
        }
        s
    }
}

/// Camera at the origin looking along +x (world z up).
fn camera_pose() -> Isometry3<f64> {
    common::look_at(Point3::new(0.0, 0.0, 1.5), Point3::new(1.0, 0.0, 1.5))
}

fn cameras() -> Vec<(&'static str, CameraModel)> {
    vec![
        ("pinhole", common::pinhole()),
        ("radtan", common::radtan()),
        ("equidistant", common::equidistant()),
    ]
}

/// Points on the wall spread over the image, via the pixel grid: unproject a pixel, intersect
/// with the wall plane (so the test points also reach the distorted corners).
fn wall_points(
    setup: &Setup,
    model: &CameraModel,
    pose: &Isometry3<f64>,
    grid: &[(f64, f64)],
) -> Vec<Point3<f64>> {
    let n = setup.wall_from_object.rotation * -Vector3::x();
    let p0 = setup.on_wall(0.0, 0.0, 0.0);
    grid.iter()
        .map(|&(u, v)| {
            let ray_cam = model
                .unproject(&nalgebra::Point2::new(u, v))
                .expect("invertible");
            let dir = pose.rotation * ray_cam;
            let o = pose.translation.vector;
            let t = (p0.coords - o).dot(&n) / dir.dot(&n);
            Point3::from(o + dir * t)
        })
        .collect()
}

#[test]
fn rendered_depth_matches_projected_points() {
    let setup = Setup::new();
    let scene = setup.scene(&[]);
    let pose = camera_pose();
    let mut worst = 0.0f64;
    for (name, model) in cameras() {
        for supersample in [1.0, 2.0] {
            let opts = RenderOptions {
                supersample,
                ..Default::default()
            };
            let mut r =
                Renderer::new(&scene, &[model], opts).expect("renderer (GPU adapter needed)");
            let frame = r.render(&[pose], 0).unwrap();
            let depth = &frame.depths[0];
            let mut grid = Vec::new();
            for j in 0..7 {
                for i in 0..9 {
                    grid.push((20.0 + i as f64 * 88.7, 15.0 + j as f64 * 74.3));
                }
            }
            for p in wall_points(&setup, &model, &pose, &grid) {
                let p_cam = pose.inverse() * p;
                let uv = model.project(&p_cam.coords).unwrap();
                let (u0, v0) = (uv.x.floor(), uv.y.floor());
                let (fx, fy) = ((uv.x - u0) as f32, (uv.y - v0) as f32);
                let at = |du: f64, dv: f64| depth.get((u0 + du) as u32, (v0 + dv) as u32);
                let z = (at(0.0, 0.0) * (1.0 - fx) + at(1.0, 0.0) * fx) * (1.0 - fy)
                    + (at(0.0, 1.0) * (1.0 - fx) + at(1.0, 1.0) * fx) * fy;
                let err = (z as f64 - p_cam.z).abs();
                worst = worst.max(err);
                assert!(
                    err < 0.01,
                    "{name} s={supersample}: depth {z} vs {} at {uv}",
                    p_cam.z
                );
            }
        }
    }
    eprintln!(
        "depth: worst error over 63 points x 3 models x 2 supersampling = {:.2e} m",
        worst
    );
}

/// Intensity-weighted centroid of `255 - I` in a window around `(u, v)`.
fn dark_centroid(img: &render::GrayImage, u: f64, v: f64, half: i64) -> (f64, f64) {
    let (mut sw, mut su, mut sv) = (0.0, 0.0, 0.0);
    for dv in -half..=half {
        for du in -half..=half {
            let (x, y) = (u.round() as i64 + du, v.round() as i64 + dv);
            let w = 255.0 - img.get(x as u32, y as u32) as f64;
            sw += w;
            su += w * x as f64;
            sv += w * y as f64;
        }
    }
    (su / sw, sv / sw)
}

#[test]
fn marker_centroid_matches_projection() {
    let setup = Setup::new();
    let pose = camera_pose();
    let mut worst = 0.0f64;
    let mut report = Vec::new();
    for (name, model) in cameras() {
        // Markers at pixels spread to the corners, placed on the wall through the model.
        let targets = [
            (376.0, 240.0),
            (60.0, 50.0),
            (690.0, 60.0),
            (80.0, 420.0),
            (680.0, 430.0),
            (250.0, 330.0),
        ];
        let pts = wall_points(&setup, &model, &pose, &targets);
        let inv = setup.wall_from_object.inverse();
        let markers: Vec<(f64, f64)> = pts
            .iter()
            .map(|p| {
                let q = inv * p;
                (q.y, q.z)
            })
            .collect();
        let scene = setup.scene(&markers);
        for supersample in [1.0, 2.0] {
            let opts = RenderOptions {
                supersample,
                ..Default::default()
            };
            let mut r =
                Renderer::new(&scene, &[model], opts).expect("renderer (GPU adapter needed)");
            let img = &r.render(&[pose], 0).unwrap().images[0];
            let mut model_worst = 0.0f64;
            for &(y, z) in &markers {
                let p = setup.on_wall(y, z, 0.001);
                let uv = model.project(&(pose.inverse() * p).coords).unwrap();
                let (cu, cv) = dark_centroid(img, uv.x, uv.y, 14);
                let err = ((cu - uv.x).powi(2) + (cv - uv.y).powi(2)).sqrt();
                model_worst = model_worst.max(err);
                assert!(
                    err < 0.5,
                    "{name} s={supersample}: centroid ({cu:.3}, {cv:.3}) vs projection {uv}"
                );
            }
            worst = worst.max(model_worst);
            report.push(format!("{name} s={supersample}: {model_worst:.3} px"));
        }
    }
    eprintln!(
        "marker centroid, worst error over 6 markers: {}",
        report.join(", ")
    );
    assert!(worst < 0.5);
}
