//! The renderer draws exactly the simulator's geometry: depth rendered from a `sim::World`
//! matches `World::ray_cast` (parry) along the same pixel rays to 1 cm, for every shape
//! kind, with the EuRoC radtan camera. Also: look-alike objects (same appearance group)
//! get the same texture. Fails (does not skip) without a GPU adapter.
#![allow(missing_docs)]

mod common;

use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3};
use render::sim_world::{scene_from_world, texture_for};
use render::{RenderOptions, Renderer};

fn object(
    shape: sim::ObjectShape,
    pose: Isometry3<f64>,
    seed: u64,
    group: Option<u32>,
) -> sim::WorldObject {
    sim::WorldObject {
        shape,
        world_from_object: pose,
        texture_seed: seed,
        appearance_group: group,
    }
}

fn world() -> sim::World {
    let wall = |c: Vector3<f64>, h: Vector3<f64>, seed| {
        object(
            sim::ObjectShape::Cuboid { half_extents_m: h },
            Isometry3::translation(c.x, c.y, c.z),
            seed,
            None,
        )
    };
    let tet = sim::ObjectShape::TriMesh {
        vertices: vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.6, 0.0, 0.0),
            Point3::new(0.0, 0.6, 0.0),
            Point3::new(0.0, 0.0, 0.6),
        ],
        triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
    };
    let objects = vec![
        object(
            sim::ObjectShape::Ground { half_extent_m: 8.0 },
            Isometry3::identity(),
            1,
            None,
        ),
        wall(Vector3::new(5.1, 0.0, 1.5), Vector3::new(0.1, 4.1, 1.5), 2),
        wall(Vector3::new(-5.1, 0.0, 1.5), Vector3::new(0.1, 4.1, 1.5), 3),
        wall(Vector3::new(0.0, 4.1, 1.5), Vector3::new(5.1, 0.1, 1.5), 4),
        wall(Vector3::new(0.0, -4.1, 1.5), Vector3::new(5.1, 0.1, 1.5), 5),
        object(
            sim::ObjectShape::Cylinder {
                half_height_m: 1.0,
                radius_m: 0.3,
            },
            Isometry3::translation(2.5, 0.8, 1.0),
            6,
            None,
        ),
        object(
            sim::ObjectShape::Ball { radius_m: 0.5 },
            Isometry3::translation(3.0, -1.2, 0.8),
            7,
            None,
        ),
        object(
            tet,
            Isometry3::from_parts(
                Translation3::new(2.0, -0.2, 0.0),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
            ),
            8,
            None,
        ),
        object(
            sim::ObjectShape::Cuboid {
                half_extents_m: Vector3::new(0.3, 0.3, 0.3),
            },
            Isometry3::translation(3.5, 2.0, 0.3),
            9,
            Some(1),
        ),
        object(
            sim::ObjectShape::Cuboid {
                half_extents_m: Vector3::new(0.3, 0.3, 0.3),
            },
            Isometry3::translation(-3.5, -2.0, 0.3),
            10,
            Some(1),
        ),
    ];
    sim::World::new(objects).expect("valid world")
}

#[test]
fn rendered_depth_matches_sim_ray_cast() {
    let w = world();
    assert_eq!(
        texture_for(&w.objects[8]),
        texture_for(&w.objects[9]),
        "appearance group shares the texture"
    );
    assert_ne!(texture_for(&w.objects[1]), texture_for(&w.objects[2]));
    let model = common::radtan();
    let mut r = Renderer::new(&scene_from_world(&w), &[model], RenderOptions::default())
        .expect("renderer (GPU adapter needed)");
    let pose = common::look_at(Point3::new(-0.5, 0.0, 1.2), Point3::new(3.0, -0.2, 0.5));
    let depth = &r.render(&[pose], 0).unwrap().depths[0];
    let (mut n, mut worst, mut skipped) = (0, 0.0f64, 0);
    for v in (4..476).step_by(9) {
        for u in (4..748).step_by(9) {
            let z = depth.get(u, v);
            // Skip occlusion edges (the pixel's ray grazes two surfaces).
            let edge = z.is_finite()
                && [(-1i32, 0i32), (1, 0), (0, -1), (0, 1)]
                    .iter()
                    .any(|&(du, dv)| {
                        (depth.get((u as i32 + du) as u32, (v as i32 + dv) as u32) - z).abs()
                            > 0.03 * z
                    });
            if edge {
                skipped += 1;
                continue;
            }
            let ray = model.unproject(&Point2::new(u as f64, v as f64)).unwrap();
            let dir_cam = ray.normalize();
            let dir = pose.rotation * dir_cam;
            let Some(toi) = w.ray_cast(&pose.translation.vector, &dir, 100.0) else {
                assert!(
                    z.is_infinite(),
                    "pixel ({u}, {v}): rendered {z} m where the ray cast misses"
                );
                continue;
            };
            let z_true = toi * dir_cam.z;
            let err = (z as f64 - z_true).abs();
            worst = worst.max(err);
            n += 1;
            assert!(
                err < 0.01,
                "pixel ({u}, {v}): rendered {z} m, ray cast {z_true} m"
            );
        }
    }
    eprintln!(
        "sim ray cast vs rendered depth: {n} pixels, worst {worst:.2e} m ({skipped} edge pixels skipped)"
    );
    assert!(n > 3000);
}
