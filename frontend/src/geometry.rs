//! Two-view geometry on undistorted points: the fundamental-matrix RANSAC used to drop
//! tracking outliers and to verify loop candidates, and the known-extrinsics epipolar
//! test for stereo matches.
//!
//! Points are undistorted with the estimator's camera model (the same Newton inversion
//! the filter uses) and expressed as *ideal pinhole pixels* `K·x_n`, so the RANSAC
//! threshold keeps its meaning in pixels for any distortion model (radtan or fisheye).

use estimator::CameraModel;
use nalgebra::{Matrix3, Vector2, Vector3};
use opencv::core::{Mat, Point2f, Vector};
use opencv::prelude::*;

use crate::error::FrontendError;

/// Ideal pinhole pixel `K·x_n` of a raw pixel, `None` where undistortion fails.
pub fn undistorted_px(camera: &CameraModel, uv: &Vector2<f64>) -> Option<Point2f> {
    let xn = camera.undistort(uv).ok()?;
    let [fx, fy, cx, cy] = camera.intrinsics;
    Some(Point2f::new(
        (fx * xn.x + cx) as f32,
        (fy * xn.y + cy) as f32,
    ))
}

/// Normalized undistorted coordinates of a raw pixel.
pub fn normalized(camera: &CameraModel, uv: &Vector2<f64>) -> Option<Vector2<f64>> {
    camera.undistort(uv).ok()
}

/// Fundamental-matrix RANSAC (OpenCV `FM_RANSAC`) between two sets of ideal pinhole
/// pixels; returns the inlier flags. Fewer than `min_points` correspondences: all are
/// kept as inliers when `keep_if_few`, otherwise none.
pub fn fundamental_inliers(
    a: &[Point2f],
    b: &[Point2f],
    threshold_px: f64,
    confidence: f64,
    max_iterations: i32,
    keep_if_few: bool,
) -> Result<Vec<bool>, FrontendError> {
    const MIN_POINTS: usize = 10;
    if a.len() < MIN_POINTS {
        return Ok(vec![keep_if_few; a.len()]);
    }
    let pa: Vector<Point2f> = a.iter().copied().collect();
    let pb: Vector<Point2f> = b.iter().copied().collect();
    let mut mask = Mat::default();
    let f = opencv::calib3d::find_fundamental_mat(
        &pa,
        &pb,
        opencv::calib3d::FM_RANSAC,
        threshold_px,
        confidence,
        max_iterations,
        &mut mask,
    )?;
    if f.empty() || mask.empty() {
        // Degenerate (e.g. all points identical): nothing can be verified.
        return Ok(vec![keep_if_few; a.len()]);
    }
    let m = mask.data_typed::<u8>()?;
    Ok((0..a.len())
        .map(|i| m.get(i).copied().unwrap_or(0) != 0)
        .collect())
}

/// Essential matrix `E = [t]× R` of `cam1_from_cam0` (`x1ᵀ E x0 = 0` on normalized points).
pub fn essential_from_pose(rot_1_0: &Matrix3<f64>, t_1_0: &Vector3<f64>) -> Matrix3<f64> {
    t_1_0.cross_matrix() * rot_1_0
}

/// Sampson distance (in normalized units, squared) of `x1ᵀ E x0 = 0`.
pub fn sampson_sq(e: &Matrix3<f64>, x0: &Vector2<f64>, x1: &Vector2<f64>) -> f64 {
    let a = Vector3::new(x0.x, x0.y, 1.0);
    let b = Vector3::new(x1.x, x1.y, 1.0);
    let ea = e * a;
    let etb = e.transpose() * b;
    let num = b.dot(&ea);
    let den = ea.x * ea.x + ea.y * ea.y + etb.x * etb.x + etb.y * etb.y;
    if den <= 0.0 {
        f64::INFINITY
    } else {
        num * num / den
    }
}
