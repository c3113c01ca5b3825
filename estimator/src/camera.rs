//! Camera models: pinhole intrinsics with radial-tangential or equidistant
//! distortion on normalized image coordinates, analytic Jacobians and
//! iterative undistortion.
//!
//! A camera point `p_c = [X, Y, Z]` has normalized coordinates
//! `x = [X/Z, Y/Z]`; the raw pixel is `uv = [fx·d(x)₀ + cx, fy·d(x)₁ + cy]`
//! where `d` is
//! - radtan (OpenCV): `d(x) = x(1 + k1 r² + k2 r⁴) + [2p1xy + p2(r²+2x²), p1(r²+2y²) + 2p2xy]`;
//! - equidistant (Kannala-Brandt): `θ = atan r`, `θ_d = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸)`,
//!   `d(x) = (θ_d / r) x`.
//!
//! `duv/dx = diag(fx, fy) · ∂d/∂x` is returned analytically. Undistortion
//! solves `K d(x) = uv` by Newton's method with that Jacobian, starting from
//! the distorted normalized point, until the pixel residual is below
//! [`UNDISTORT_TOL_PX`].

use nalgebra::{Matrix2, Matrix3, SMatrix, Vector2, Vector3};

use crate::types::{CameraCalibration, Distortion};

/// Convergence tolerance of [`CameraModel::undistort`] (px).
pub const UNDISTORT_TOL_PX: f64 = 1e-10;
/// Newton iterations allowed in [`CameraModel::undistort`].
pub const UNDISTORT_MAX_ITERS: usize = 50;

/// Camera-model failure.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// The pixel or the model produced a non-finite value.
    #[error("non-finite pixel or distortion result")]
    NonFinite,
    /// Newton's method did not reach [`UNDISTORT_TOL_PX`].
    #[error("undistortion did not converge (residual {residual_px} px)")]
    NotConverged {
        /// Final pixel residual.
        residual_px: f64,
    },
}

/// A calibrated camera, ready for projection.
#[derive(Clone, Debug)]
pub struct CameraModel {
    /// `[fx, fy, cx, cy]`.
    pub intrinsics: [f64; 4],
    /// Distortion model.
    pub distortion: Distortion,
    /// Rotation camera-from-IMU (`R_IC^T`).
    pub rot_cam_from_imu: Matrix3<f64>,
    /// Camera origin in the IMU frame.
    pub p_cam_in_imu: Vector3<f64>,
    /// Pixel noise σ (px).
    pub pixel_noise_px: f64,
}

impl CameraModel {
    /// Build from a calibration.
    pub fn new(c: &CameraCalibration) -> Self {
        Self {
            intrinsics: c.intrinsics,
            distortion: c.distortion,
            rot_cam_from_imu: c
                .imu_from_cam
                .rotation
                .to_rotation_matrix()
                .into_inner()
                .transpose(),
            p_cam_in_imu: c.imu_from_cam.translation.vector,
            pixel_noise_px: c.pixel_noise_px,
        }
    }

    /// Distorted normalized coordinates `d(x)` and `∂d/∂x`.
    pub fn distort_normalized(&self, x: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        match self.distortion {
            Distortion::Radtan { k1, k2, p1, p2 } => {
                let (u, v) = (x.x, x.y);
                let r2 = u * u + v * v;
                let radial = 1.0 + k1 * r2 + k2 * r2 * r2;
                let drad_dr2 = k1 + 2.0 * k2 * r2;
                let xd = u * radial + 2.0 * p1 * u * v + p2 * (r2 + 2.0 * u * u);
                let yd = v * radial + p1 * (r2 + 2.0 * v * v) + 2.0 * p2 * u * v;
                let dr_du = drad_dr2 * 2.0 * u;
                let dr_dv = drad_dr2 * 2.0 * v;
                let j = Matrix2::new(
                    radial + u * dr_du + 2.0 * p1 * v + 6.0 * p2 * u,
                    u * dr_dv + 2.0 * p1 * u + 2.0 * p2 * v,
                    v * dr_du + 2.0 * p1 * u + 2.0 * p2 * v,
                    radial + v * dr_dv + 6.0 * p1 * v + 2.0 * p2 * u,
                );
                (Vector2::new(xd, yd), j)
            }
            Distortion::Equidistant { k1, k2, k3, k4 } => {
                let r = x.norm();
                if r < 1e-12 {
                    return (*x, Matrix2::identity());
                }
                let th = r.atan();
                let t2 = th * th;
                let poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)));
                let thd = th * poly;
                let dthd_dth =
                    1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
                let dth_dr = 1.0 / (1.0 + r * r);
                let s = thd / r;
                let ds_dr = (dthd_dth * dth_dr * r - thd) / (r * r);
                // ∂(s x)/∂x = s I + x (ds/dr) xᵀ / r
                let j = Matrix2::identity() * s + (x * x.transpose()) * (ds_dr / r);
                (x * s, j)
            }
        }
    }

    /// Raw pixel of normalized point `x` and `duv/dx`.
    pub fn project_normalized(&self, x: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let [fx, fy, cx, cy] = self.intrinsics;
        let (d, j) = self.distort_normalized(x);
        let uv = Vector2::new(fx * d.x + cx, fy * d.y + cy);
        let jac = Matrix2::new(
            fx * j[(0, 0)],
            fx * j[(0, 1)],
            fy * j[(1, 0)],
            fy * j[(1, 1)],
        );
        (uv, jac)
    }

    /// `∂uv/∂[fx, fy, cx, cy, d1, d2, d3, d4]` at the normalized point `x`
    /// (`d` the model's four coefficients, [`crate::calibration`] order):
    /// `[[d₀, 0, 1, 0], [0, d₁, 0, 1]]` for the pinhole part and
    /// `diag(fx, fy) ∂d/∂coefficients` for the distortion part, with
    /// radtan `∂d/∂(k1, k2) = x r², x r⁴`, `∂d/∂p1 = [2xy, r² + 2y²]`,
    /// `∂d/∂p2 = [r² + 2x², 2xy]` and equidistant
    /// `∂d/∂k_j = (θ^(2j+1) / r) x`.
    pub fn intrinsics_jacobian(&self, x: &Vector2<f64>) -> SMatrix<f64, 2, 8> {
        let [fx, fy, _, _] = self.intrinsics;
        let (d, _) = self.distort_normalized(x);
        let mut j = SMatrix::<f64, 2, 8>::zeros();
        j[(0, 0)] = d.x;
        j[(1, 1)] = d.y;
        j[(0, 2)] = 1.0;
        j[(1, 3)] = 1.0;
        let (u, v) = (x.x, x.y);
        let dd: [Vector2<f64>; 4] = match self.distortion {
            Distortion::Radtan { .. } => {
                let r2 = u * u + v * v;
                [
                    x * r2,
                    x * (r2 * r2),
                    Vector2::new(2.0 * u * v, r2 + 2.0 * v * v),
                    Vector2::new(r2 + 2.0 * u * u, 2.0 * u * v),
                ]
            }
            Distortion::Equidistant { .. } => {
                let r = x.norm();
                if r < 1e-12 {
                    [Vector2::zeros(); 4]
                } else {
                    let th = r.atan();
                    let t2 = th * th;
                    let t3 = th * t2;
                    let t5 = t3 * t2;
                    let t7 = t5 * t2;
                    let t9 = t7 * t2;
                    [x * (t3 / r), x * (t5 / r), x * (t7 / r), x * (t9 / r)]
                }
            }
        };
        for (k, dk) in dd.iter().enumerate() {
            j[(0, 4 + k)] = fx * dk.x;
            j[(1, 4 + k)] = fy * dk.y;
        }
        j
    }

    /// Undistorted normalized coordinates of a raw pixel.
    pub fn undistort(&self, uv: &Vector2<f64>) -> Result<Vector2<f64>, CameraError> {
        if !uv.iter().all(|v| v.is_finite()) {
            return Err(CameraError::NonFinite);
        }
        let [fx, fy, cx, cy] = self.intrinsics;
        let target = Vector2::new((uv.x - cx) / fx, (uv.y - cy) / fy);
        let mut x = target;
        let mut residual_px = f64::INFINITY;
        for _ in 0..UNDISTORT_MAX_ITERS {
            let (d, j) = self.distort_normalized(&x);
            let e = d - target;
            residual_px = (e.x * fx).hypot(e.y * fy);
            if !residual_px.is_finite() {
                return Err(CameraError::NonFinite);
            }
            if residual_px < UNDISTORT_TOL_PX {
                return Ok(x);
            }
            let Some(jinv) = j.try_inverse() else {
                break;
            };
            x -= jinv * e;
        }
        Err(CameraError::NotConverged { residual_px })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cams() -> Vec<CameraModel> {
        let base = CameraModel {
            intrinsics: [450.0, 455.0, 320.0, 240.0],
            distortion: Distortion::Radtan {
                k1: -0.28,
                k2: 0.07,
                p1: 2e-4,
                p2: -1e-4,
            },
            rot_cam_from_imu: Matrix3::identity(),
            p_cam_in_imu: Vector3::zeros(),
            pixel_noise_px: 1.0,
        };
        let mut fish = base.clone();
        fish.distortion = Distortion::Equidistant {
            k1: -0.01,
            k2: 0.02,
            k3: -0.005,
            k4: 0.001,
        };
        vec![base, fish]
    }

    #[test]
    fn undistort_inverts_distort_and_jacobian_is_right() {
        for cam in cams() {
            for &(a, b) in &[
                (0.0, 0.0),
                (0.3, -0.2),
                (-0.5, 0.4),
                (1e-9, 2e-9),
                (0.1, 0.55),
            ] {
                let x = Vector2::new(a, b);
                let (uv, j) = cam.project_normalized(&x);
                let back = cam.undistort(&uv).unwrap();
                assert!((back - x).norm() < 1e-11, "{back} vs {x}");
                let eps = 1e-7;
                for k in 0..2 {
                    let mut d = Vector2::zeros();
                    d[k] = eps;
                    let num = (cam.project_normalized(&(x + d)).0
                        - cam.project_normalized(&(x - d)).0)
                        / (2.0 * eps);
                    assert!((num - j.column(k)).norm() < 1e-4 * (1.0 + num.norm()));
                }
            }
        }
    }

    #[test]
    fn undistort_rejects_nan() {
        assert_eq!(
            cams()[0].undistort(&Vector2::new(f64::NAN, 1.0)),
            Err(CameraError::NonFinite)
        );
    }
}
