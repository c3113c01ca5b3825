//! Shared scenes and helpers for the render tests.
#![allow(dead_code, missing_docs)]

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use render::{CameraIntrinsics, CameraModel, Distortion, Scene, TextureSpec, shape_mesh};
use sim::ObjectShape;

/// A 10 x 8 x 3 m room (ground, four walls, ceiling) with a few boxes, a pillar and a ball,
/// z up, like the `room` layout (a Vicon room).
pub fn room_scene(seed: u64) -> Scene {
    let tex = |k: u64| TextureSpec::Procedural {
        seed: seed.wrapping_mul(1000) + k,
    };
    let mut s = Scene::default();
    let (hx, hy, h) = (5.0, 4.0, 3.0);
    s.meshes.push(shape_mesh(
        &ObjectShape::Ground { half_extent_m: 6.0 },
        &Isometry3::identity(),
        tex(0),
    ));
    let t = 0.1;
    let walls = [
        (
            Vector3::new(hx + t, 0.0, h / 2.0),
            Vector3::new(t, hy + t, h / 2.0),
        ),
        (
            Vector3::new(-hx - t, 0.0, h / 2.0),
            Vector3::new(t, hy + t, h / 2.0),
        ),
        (
            Vector3::new(0.0, hy + t, h / 2.0),
            Vector3::new(hx + t, t, h / 2.0),
        ),
        (
            Vector3::new(0.0, -hy - t, h / 2.0),
            Vector3::new(hx + t, t, h / 2.0),
        ),
        (
            Vector3::new(0.0, 0.0, h + t),
            Vector3::new(hx + t, hy + t, t),
        ),
    ];
    for (k, (c, he)) in walls.iter().enumerate() {
        s.meshes.push(shape_mesh(
            &ObjectShape::Cuboid {
                half_extents_m: *he,
            },
            &Isometry3::translation(c.x, c.y, c.z),
            tex(1 + k as u64),
        ));
    }
    s.meshes.push(shape_mesh(
        &ObjectShape::Cuboid {
            half_extents_m: Vector3::new(0.4, 0.3, 0.5),
        },
        &Isometry3::from_parts(
            Translation3::new(2.0, 1.5, 0.5),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4),
        ),
        tex(10),
    ));
    s.meshes.push(shape_mesh(
        &ObjectShape::Cuboid {
            half_extents_m: Vector3::new(0.6, 0.6, 0.3),
        },
        &Isometry3::translation(-2.5, -1.0, 0.3),
        tex(11),
    ));
    s.meshes.push(shape_mesh(
        &ObjectShape::Cylinder {
            half_height_m: 1.5,
            radius_m: 0.25,
        },
        &Isometry3::translation(-1.0, 2.5, 1.5),
        tex(12),
    ));
    s.meshes.push(shape_mesh(
        &ObjectShape::Ball { radius_m: 0.4 },
        &Isometry3::translation(1.5, -2.0, 0.4),
        tex(13),
    ));
    s
}

/// Camera pose looking from `eye` at `target` (camera z forward, y down, world z up).
pub fn look_at(eye: Point3<f64>, target: Point3<f64>) -> Isometry3<f64> {
    let z = (target - eye).normalize();
    let x = z.cross(&Vector3::z()).normalize();
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(
        Translation3::from(eye.coords),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

pub fn euroc_intrinsics() -> CameraIntrinsics {
    CameraIntrinsics {
        fx: 458.654,
        fy: 457.296,
        cx: 367.215,
        cy: 248.375,
    }
}

pub fn pinhole() -> CameraModel {
    CameraModel {
        distortion: Distortion::None,
        ..CameraModel::default()
    }
}

pub fn radtan() -> CameraModel {
    CameraModel::default()
}

pub fn equidistant() -> CameraModel {
    CameraModel {
        distortion: Distortion::Equidistant {
            coeffs: [-0.013, 0.021, -0.011, 0.002],
        },
        ..CameraModel::default()
    }
}

/// Poses along a loop in the room at time `t_s` (1 m radius circle, looking outwards-ish).
pub fn room_pose(t_s: f64) -> Isometry3<f64> {
    let a = 0.5 * t_s;
    let eye = Point3::new(1.0 * a.cos(), 1.0 * a.sin(), 1.3 + 0.2 * (0.7 * t_s).sin());
    let target = Point3::new(4.0 * (a + 0.9).cos(), 3.0 * (a + 0.9).sin(), 1.0);
    look_at(eye, target)
}
