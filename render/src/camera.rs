//! Camera models: pinhole projection with radial-tangential or equidistant distortion.
//!
//! # Conventions
//!
//! * Camera frame: x right, y down, z forward along the optical axis (OpenCV).
//! * Pixel coordinates: the centre of the top-left pixel is `(0, 0)`, so a `w`-wide image
//!   spans `u ∈ [-0.5, w - 0.5]` (OpenCV convention, the one `cx ≈ (w - 1) / 2` assumes).
//! * Normalized coordinates `(x, y) = (X / Z, Y / Z)` are undistorted; distortion maps them
//!   to distorted normalized coordinates `(x_d, y_d)`, and the intrinsics map those to pixels:
//!   `u = fx·x_d + cx`, `v = fy·y_d + cy`.
//!
//! # Distortion models
//!
//! * [`Distortion::RadTan`] (OpenCV `plumb_bob`, EuRoC `radial-tangential`), with
//!   `r² = x² + y²`:
//!   `x_d = x·(1 + k1·r² + k2·r⁴) + 2·p1·x·y + p2·(r² + 2x²)`,
//!   `y_d = y·(1 + k1·r² + k2·r⁴) + p1·(r² + 2y²) + 2·p2·x·y`.
//! * [`Distortion::Equidistant`] (Kannala-Brandt as in OpenCV `fisheye`, Kalibr `equidistant`),
//!   with `r = √(x² + y²)`, `θ = atan(r)`:
//!   `θ_d = θ·(1 + k1·θ² + k2·θ⁴ + k3·θ⁶ + k4·θ⁸)`, `(x_d, y_d) = (θ_d / r)·(x, y)`.
//!
//! The inverse (undistortion) has no closed form; [`CameraModel::undistort`] runs Newton's
//! method on the 2x2 Jacobian and checks the round trip, returning `None` where the model
//! is not invertible (outside its monotonic region).

use nalgebra::{Matrix2, Point2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::RenderError;

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraIntrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (pixel-centre convention, see the module docs).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

impl CameraIntrinsics {
    /// Build from `[fx, fy, cx, cy]` (the `sim::CameraConfig` layout).
    pub fn from_array(k: [f64; 4]) -> Self {
        Self {
            fx: k[0],
            fy: k[1],
            cx: k[2],
            cy: k[3],
        }
    }
}

/// Lens distortion applied to normalized coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum Distortion {
    /// Ideal pinhole.
    #[default]
    None,
    /// Radial-tangential (OpenCV plumb bob) with `k1, k2, p1, p2`.
    RadTan {
        /// Coefficients `[k1, k2, p1, p2]`.
        coeffs: [f64; 4],
    },
    /// Equidistant / Kannala-Brandt with `k1..k4`.
    Equidistant {
        /// Coefficients `[k1, k2, k3, k4]`.
        coeffs: [f64; 4],
    },
}

impl Distortion {
    /// The model's name (`none`, `radtan`, `equidistant`).
    pub fn name(&self) -> &'static str {
        match self {
            Distortion::None => "none",
            Distortion::RadTan { .. } => "radtan",
            Distortion::Equidistant { .. } => "equidistant",
        }
    }
}

/// One camera: image size, intrinsics and distortion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraModel {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Pinhole intrinsics.
    pub intrinsics: CameraIntrinsics,
    /// Lens distortion.
    pub distortion: Distortion,
}

impl Default for CameraModel {
    /// EuRoC MAV cam0 (752x480, radtan), from the dataset's `sensor.yaml`.
    fn default() -> Self {
        Self {
            width: 752,
            height: 480,
            intrinsics: CameraIntrinsics {
                fx: 458.654,
                fy: 457.296,
                cx: 367.215,
                cy: 248.375,
            },
            distortion: Distortion::RadTan {
                coeffs: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05],
            },
        }
    }
}

/// Newton iterations allowed when undistorting.
const UNDISTORT_MAX_ITERS: usize = 50;
/// Round-trip tolerance in normalized units accepted by [`CameraModel::undistort`].
const UNDISTORT_TOL: f64 = 1e-12;

impl CameraModel {
    /// Ideal pinhole camera with the given size and intrinsics.
    pub fn pinhole(width: u32, height: u32, intrinsics: CameraIntrinsics) -> Self {
        Self {
            width,
            height,
            intrinsics,
            distortion: Distortion::None,
        }
    }

    /// Check sizes and focal lengths; errors name the field.
    pub fn validate(&self) -> Result<(), RenderError> {
        let bad =
            |field: &'static str, reason: String| RenderError::InvalidCamera { field, reason };
        if self.width == 0 || self.height == 0 {
            return Err(bad(
                "width/height",
                format!("{}x{} is empty", self.width, self.height),
            ));
        }
        let k = &self.intrinsics;
        if !(k.fx.is_finite() && k.fx > 0.0 && k.fy.is_finite() && k.fy > 0.0) {
            return Err(bad(
                "intrinsics.fx/fy",
                format!("fx={} fy={} must be > 0", k.fx, k.fy),
            ));
        }
        if !(k.cx.is_finite() && k.cy.is_finite()) {
            return Err(bad("intrinsics.cx/cy", "must be finite".into()));
        }
        Ok(())
    }

    /// Distort undistorted normalized coordinates.
    pub fn distort(&self, p: Vector2<f64>) -> Vector2<f64> {
        self.distort_with_jacobian(p).0
    }

    /// Distortion and its 2x2 Jacobian `∂(x_d, y_d) / ∂(x, y)`.
    pub fn distort_with_jacobian(&self, p: Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let (x, y) = (p.x, p.y);
        match self.distortion {
            Distortion::None => (p, Matrix2::identity()),
            Distortion::RadTan {
                coeffs: [k1, k2, p1, p2],
            } => {
                let r2 = x * x + y * y;
                let radial = 1.0 + k1 * r2 + k2 * r2 * r2;
                let d_radial_dr2 = k1 + 2.0 * k2 * r2;
                let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
                let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
                let dxd_dx = radial + 2.0 * x * x * d_radial_dr2 + 2.0 * p1 * y + 6.0 * p2 * x;
                let dxd_dy = 2.0 * x * y * d_radial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y;
                let dyd_dx = 2.0 * x * y * d_radial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y;
                let dyd_dy = radial + 2.0 * y * y * d_radial_dr2 + 6.0 * p1 * y + 2.0 * p2 * x;
                (
                    Vector2::new(xd, yd),
                    Matrix2::new(dxd_dx, dxd_dy, dyd_dx, dyd_dy),
                )
            }
            Distortion::Equidistant {
                coeffs: [k1, k2, k3, k4],
            } => {
                let r2 = x * x + y * y;
                let r = r2.sqrt();
                if r < 1e-9 {
                    // θ_d / r → 1 at the centre; the Jacobian is the identity to first order.
                    return (p, Matrix2::identity());
                }
                let th = r.atan();
                let t2 = th * th;
                let poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)));
                let thd = th * poly;
                let dthd_dth =
                    1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
                let dth_dr = 1.0 / (1.0 + r2);
                let s = thd / r;
                // d(s)/dr = (dθd/dr · r − θd) / r²
                let ds_dr = (dthd_dth * dth_dr * r - thd) / r2;
                let (dr_dx, dr_dy) = (x / r, y / r);
                let j = Matrix2::new(
                    s + x * ds_dr * dr_dx,
                    x * ds_dr * dr_dy,
                    y * ds_dr * dr_dx,
                    s + y * ds_dr * dr_dy,
                );
                (Vector2::new(x * s, y * s), j)
            }
        }
    }

    /// Invert the distortion (Newton's method); `None` where it does not converge.
    pub fn undistort(&self, pd: Vector2<f64>) -> Option<Vector2<f64>> {
        if matches!(self.distortion, Distortion::None) {
            return Some(pd);
        }
        let mut p = pd;
        for _ in 0..UNDISTORT_MAX_ITERS {
            let (d, j) = self.distort_with_jacobian(p);
            let e = d - pd;
            if e.norm() < UNDISTORT_TOL {
                return Some(p);
            }
            let step = j.try_inverse()? * e;
            p -= step;
            if !p.x.is_finite() || !p.y.is_finite() {
                return None;
            }
        }
        let e = self.distort(p) - pd;
        (e.norm() < 1e-9).then_some(p)
    }

    /// Project a point in the camera frame to pixels; `None` behind the camera.
    pub fn project(&self, p_in_cam: &Vector3<f64>) -> Option<Point2<f64>> {
        if p_in_cam.z <= 0.0 {
            return None;
        }
        let n = Vector2::new(p_in_cam.x / p_in_cam.z, p_in_cam.y / p_in_cam.z);
        Some(self.normalized_to_pixel(self.distort(n)))
    }

    /// Ray (with `z = 1`) in the camera frame through a pixel; `None` if not invertible.
    pub fn unproject(&self, uv: &Point2<f64>) -> Option<Vector3<f64>> {
        let k = &self.intrinsics;
        let pd = Vector2::new((uv.x - k.cx) / k.fx, (uv.y - k.cy) / k.fy);
        self.undistort(pd).map(|n| Vector3::new(n.x, n.y, 1.0))
    }

    /// Distorted normalized coordinates to pixels.
    pub fn normalized_to_pixel(&self, pd: Vector2<f64>) -> Point2<f64> {
        let k = &self.intrinsics;
        Point2::new(k.fx * pd.x + k.cx, k.fy * pd.y + k.cy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn models() -> Vec<CameraModel> {
        let k = CameraIntrinsics {
            fx: 460.0,
            fy: 455.0,
            cx: 376.0,
            cy: 240.0,
        };
        vec![
            CameraModel::default(),
            CameraModel {
                width: 752,
                height: 480,
                intrinsics: k,
                distortion: Distortion::None,
            },
            CameraModel {
                width: 752,
                height: 480,
                intrinsics: k,
                distortion: Distortion::Equidistant {
                    coeffs: [-0.01, 0.02, -0.005, 0.001],
                },
            },
        ]
    }

    #[test]
    fn undistort_inverts_distort() {
        for m in models() {
            for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.6, 0.4), (0.7, 0.5)] {
                let p = Vector2::new(x, y);
                let back = m.undistort(m.distort(p)).unwrap();
                assert_relative_eq!(back, p, epsilon = 1e-10);
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        for m in models() {
            let p = Vector2::new(0.31, -0.27);
            let (_, j) = m.distort_with_jacobian(p);
            let h = 1e-7;
            for c in 0..2 {
                let mut dp = Vector2::zeros();
                dp[c] = h;
                let num = (m.distort(p + dp) - m.distort(p - dp)) / (2.0 * h);
                assert_relative_eq!(j.column(c).into_owned(), num, epsilon = 1e-6);
            }
        }
    }
}
