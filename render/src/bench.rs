//! Frames per second of render + readback (+ remap), for `testbed bench render`.
//!
//! The scene is a 10 x 8 x 3 m textured room with a few objects; the camera circles inside
//! it. Timing covers [`Renderer::render`] end to end (GPU pass, readback, CPU remap of gray
//! and depth); texture generation and upload are excluded (reported separately).

use std::time::Instant;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use sim::ObjectShape;

use crate::camera::{CameraIntrinsics, CameraModel, Distortion};
use crate::error::RenderError;
use crate::mesh::{Scene, shape_mesh};
use crate::renderer::{RenderOptions, Renderer};
use crate::texture::TextureSpec;

/// One line of the benchmark table.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchRow {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Number of cameras (1 mono, 2 stereo).
    pub cameras: usize,
    /// Distortion model name.
    pub distortion: &'static str,
    /// Whether depth was read back and remapped.
    pub depth: bool,
    /// Frames (all cameras) per second.
    pub frames_per_s: f64,
    /// Scene setup (texture generation, upload, tables), seconds.
    pub setup_s: f64,
    /// Adapter name and backend.
    pub adapter: String,
}

/// The benchmark room (same layout as the render tests).
pub fn bench_scene(seed: u64) -> Scene {
    let tex = |k: u64| TextureSpec::Procedural {
        seed: seed.wrapping_mul(1000) + k,
    };
    let mut s = Scene::default();
    let (hx, hy, h, t) = (5.0, 4.0, 3.0, 0.1);
    s.meshes.push(shape_mesh(
        &ObjectShape::Ground { half_extent_m: 6.0 },
        &Isometry3::identity(),
        tex(0),
    ));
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
        &Isometry3::translation(2.0, 1.5, 0.5),
        tex(10),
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

fn look_at(eye: Point3<f64>, target: Point3<f64>) -> Isometry3<f64> {
    let z = (target - eye).normalize();
    let x = z.cross(&Vector3::z()).normalize();
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(
        Translation3::from(eye.coords),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// Camera of a given size with EuRoC-like intrinsics scaled to it (fx ≈ 0.61 · width).
pub fn bench_camera(width: u32, height: u32, distortion: Distortion) -> CameraModel {
    let s = width as f64 / 752.0;
    CameraModel {
        width,
        height,
        intrinsics: CameraIntrinsics {
            fx: 458.654 * s,
            fy: 457.296 * s,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
        },
        distortion,
    }
}

/// Frames/s of `frames` renders of `scene` by `cameras` at `poses(k)` (one pose per
/// camera), after one warm-up render (shader compilation, first touch); the renderer's
/// setup (texture generation, upload, tables) is timed apart.
///
/// # Errors
/// No GPU adapter (the error names the packages to install), a failed render.
pub fn measure(
    scene: &Scene,
    cameras: &[CameraModel],
    options: RenderOptions,
    frames: usize,
    poses: impl Fn(usize) -> Vec<Isometry3<f64>>,
    period_ns: i64,
) -> Result<BenchRow, RenderError> {
    let t0 = Instant::now();
    let depth = options.depth;
    let mut r = Renderer::new(scene, cameras, options)?;
    let setup_s = t0.elapsed().as_secs_f64();
    r.render(&poses(0), 0)?;
    let t0 = Instant::now();
    for k in 0..frames {
        r.render(&poses(k), k as i64 * period_ns)?;
    }
    Ok(BenchRow {
        width: cameras[0].width,
        height: cameras[0].height,
        cameras: cameras.len(),
        distortion: cameras[0].distortion.name(),
        depth,
        frames_per_s: frames as f64 / t0.elapsed().as_secs_f64(),
        setup_s,
        adapter: r.adapter_name(),
    })
}

/// Measure frames/s of `frames` renders for each size × {mono, stereo} × {pinhole, radtan}.
///
/// # Errors
/// No GPU adapter (the error names the packages to install).
pub fn bench(frames: usize, depth: bool) -> Result<Vec<BenchRow>, RenderError> {
    let scene = bench_scene(1);
    let radtan = Distortion::RadTan {
        coeffs: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05],
    };
    let mut rows = Vec::new();
    for (w, h) in [(752, 480), (1280, 720)] {
        for dist in [Distortion::None, radtan] {
            for cameras in [1usize, 2] {
                let cam = bench_camera(w, h, dist);
                let opts = RenderOptions {
                    depth,
                    ..Default::default()
                };
                let pose = |k: usize| {
                    let a = 0.02 * k as f64;
                    let eye = Point3::new(a.cos(), a.sin(), 1.3);
                    let left = look_at(
                        eye,
                        Point3::new(4.0 * (a + 0.9).cos(), 3.0 * (a + 0.9).sin(), 1.0),
                    );
                    let right = left * Translation3::new(0.11, 0.0, 0.0);
                    if cameras == 1 {
                        vec![left]
                    } else {
                        vec![left, right]
                    }
                };
                rows.push(measure(
                    &scene,
                    &vec![cam; cameras],
                    opts,
                    frames,
                    pose,
                    50_000_000,
                )?);
            }
        }
    }
    Ok(rows)
}

/// The rows as a plain-text table.
pub fn format_table(rows: &[BenchRow]) -> String {
    let mut s = String::from("size       cameras distortion depth  frames/s  setup_s  adapter\n");
    for r in rows {
        s += &format!(
            "{:>4}x{:<4}  {:>7} {:<10} {:<5} {:>9.1} {:>8.2}  {}\n",
            r.width,
            r.height,
            r.cameras,
            r.distortion,
            r.depth,
            r.frames_per_s,
            r.setup_s,
            r.adapter
        );
    }
    s
}
