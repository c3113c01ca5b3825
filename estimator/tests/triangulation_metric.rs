//! The pixel-metric refinement of triangulation
//! (`triangulation.pixel_gauss_newton_iterations`): it finds the point that
//! minimizes the whitened raw-pixel residuals (the update's own metric),
//! which the normalized-coordinate refinement does not when the cameras'
//! focal lengths or local distortion differ; off, it leaves the point's bits
//! alone.

use estimator::Distortion;
use estimator::camera::CameraModel;
use estimator::config::TriangulationConfig;
use estimator::triangulation::{BearingObs, PixelTerms, triangulate, triangulate_with};
use nalgebra::{Matrix3, UnitQuaternion, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const P_WORLD: Vector3<f64> = Vector3::new(1.2, -0.9, 5.0);

/// Two cameras unlike in the pixel metric: a short wide-angle lens with
/// strong barrel distortion and a long one, with different pixel noise.
fn cameras() -> Vec<CameraModel> {
    let cam = |f: f64, k1: f64, sigma: f64| CameraModel {
        intrinsics: [f, 1.05 * f, 320.0, 240.0],
        distortion: Distortion::Radtan {
            k1,
            k2: 0.08,
            p1: 1e-3,
            p2: -5e-4,
        },
        rot_cam_from_imu: Matrix3::identity(),
        p_cam_in_imu: Vector3::zeros(),
        pixel_noise_px: sigma,
    };
    vec![cam(250.0, -0.35, 0.7), cam(900.0, -0.02, 1.5)]
}

/// Eight camera poses around the point, alternating between the cameras.
fn poses() -> Vec<(usize, Matrix3<f64>, Vector3<f64>)> {
    (0..8)
        .map(|i| {
            let t = i as f64;
            let rot = UnitQuaternion::from_euler_angles(0.04 * t, -0.05 * t, 0.03 * t)
                .to_rotation_matrix()
                .into_inner();
            let c = Vector3::new(0.25 * t - 0.8, 0.1 * t, -0.05 * t * t);
            (i % 2, rot, c)
        })
        .collect()
}

/// The raw pixel of `p_world` in camera `cam` at pose `(rot, c)`.
fn project(
    cam: &CameraModel,
    rot: &Matrix3<f64>,
    c: &Vector3<f64>,
    p: &Vector3<f64>,
) -> Vector2<f64> {
    let p_c = rot.transpose() * (p - c);
    cam.project_normalized(&Vector2::new(p_c.x / p_c.z, p_c.y / p_c.z))
        .0
}

/// Bearings and raw pixels of `P_WORLD`, with each camera's pixel noise
/// drawn from `seed` (no noise: `seed = None`).
fn observations(seed: Option<u64>) -> (Vec<BearingObs>, Vec<(usize, Vector2<f64>)>) {
    let cams = cameras();
    let mut rng = ChaCha8Rng::seed_from_u64(seed.unwrap_or(0));
    let mut bearings = Vec::new();
    let mut pixels = Vec::new();
    for (ci, rot, c) in poses() {
        let cam = &cams[ci];
        let mut uv = project(cam, &rot, &c, &P_WORLD);
        if seed.is_some() {
            let n = Normal::new(0.0, cam.pixel_noise_px).unwrap();
            uv += Vector2::new(n.sample(&mut rng), n.sample(&mut rng));
        }
        bearings.push(BearingObs {
            rot_world_from_cam: rot,
            p_cam_in_world: c,
            xn: cam.undistort(&uv).unwrap(),
        });
        pixels.push((ci, uv));
    }
    (bearings, pixels)
}

/// The whitened raw-pixel cost of the world point `p`.
fn pixel_cost(pixels: &[(usize, Vector2<f64>)], p: &Vector3<f64>) -> f64 {
    let cams = cameras();
    poses()
        .iter()
        .zip(pixels)
        .map(|((ci, rot, c), (_, uv))| {
            let cam = &cams[*ci];
            ((uv - project(cam, rot, c, p)) / cam.pixel_noise_px).norm_squared()
        })
        .sum()
}

/// The largest cost decrease (≥ 0 when `p` is a local minimum along every
/// axis to step `h`) over the six axis steps from `p`.
fn best_axis_descent(pixels: &[(usize, Vector2<f64>)], p: &Vector3<f64>, h: f64) -> f64 {
    let c0 = pixel_cost(pixels, p);
    let mut best: f64 = 0.0;
    for k in 0..3 {
        for s in [-h, h] {
            let mut q = *p;
            q[k] += s;
            best = best.max(c0 - pixel_cost(pixels, &q));
        }
    }
    best
}

fn pixel_cfg() -> TriangulationConfig {
    TriangulationConfig {
        pixel_gauss_newton_iterations: 10,
        ..TriangulationConfig::default()
    }
}

#[test]
fn noise_free_pixels_give_the_exact_point_either_way() {
    let (bearings, pixels) = observations(None);
    let terms = PixelTerms {
        cameras: &cameras(),
        obs: &pixels,
    };
    let normalized = triangulate(&bearings, &TriangulationConfig::default()).unwrap();
    let in_pixels = triangulate_with(&bearings, Some(terms), &pixel_cfg()).unwrap();
    assert!((normalized - P_WORLD).norm() < 1e-8, "{normalized}");
    assert!((in_pixels - P_WORLD).norm() < 1e-8, "{in_pixels}");
}

#[test]
fn off_by_default_leaves_the_point_bit_identical() {
    let (bearings, pixels) = observations(Some(3));
    let cams = cameras();
    let terms = PixelTerms {
        cameras: &cams,
        obs: &pixels,
    };
    let cfg = TriangulationConfig::default();
    assert_eq!(cfg.pixel_gauss_newton_iterations, 0);
    let plain = triangulate(&bearings, &cfg).unwrap();
    let with_pixels_off = triangulate_with(&bearings, Some(terms), &cfg).unwrap();
    assert_eq!(plain, with_pixels_off);
    let refined = triangulate_with(&bearings, Some(terms), &pixel_cfg()).unwrap();
    assert_ne!(plain, refined, "on, the refinement moves the point");
}

/// On noisy pixels the refined point is the pixel-metric minimum (no axis
/// step of 0.1 mm lowers the whitened pixel cost); the normalized point is
/// not (negative control: the same check fails on it), and costs more.
#[test]
fn the_refined_point_minimizes_the_whitened_pixel_cost() {
    let h = 1e-4;
    let mut normalized_failures = 0;
    for seed in 0..20 {
        let (bearings, pixels) = observations(Some(seed));
        let cams = cameras();
        let terms = PixelTerms {
            cameras: &cams,
            obs: &pixels,
        };
        let normalized = triangulate(&bearings, &TriangulationConfig::default()).unwrap();
        let refined = triangulate_with(&bearings, Some(terms), &pixel_cfg()).unwrap();
        let c_norm = pixel_cost(&pixels, &normalized);
        let c_ref = pixel_cost(&pixels, &refined);
        assert!(c_ref <= c_norm + 1e-9, "seed {seed}: {c_ref} > {c_norm}");
        let descent = best_axis_descent(&pixels, &refined, h);
        assert!(
            descent <= 1e-9 * (1.0 + c_ref),
            "seed {seed}: a step lowers the cost by {descent}"
        );
        if best_axis_descent(&pixels, &normalized, h) > 1e-6 {
            normalized_failures += 1;
        }
    }
    assert!(
        normalized_failures >= 15,
        "the normalized point should not be the pixel-metric minimum ({normalized_failures} of 20)"
    );
}
