//! SO(3) helpers used by propagation and the measurement model.
//!
//! `exp(φ)` is the rotation `I + sin|φ|/|φ| [φ]× + (1 − cos|φ|)/|φ|² [φ]×²`
//! (Rodrigues). The right Jacobian `J_r(φ)` satisfies
//! `Exp(φ + δφ) ≈ Exp(φ) · Exp(J_r(φ) δφ)` and the left Jacobian
//! `J_l(φ) = J_r(−φ) = ∫₀¹ Exp(sφ) ds`. Both use a second-order series below
//! [`SMALL_ANGLE_RAD`] to stay accurate near zero.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Below this rotation angle the closed forms switch to their Taylor series.
pub const SMALL_ANGLE_RAD: f64 = 1e-6;

/// Skew-symmetric matrix `[v]×` with `[v]× w = v × w`.
#[inline]
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Rotation matrix `Exp(φ)`.
#[inline]
pub fn exp_so3(phi: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::new(*phi).into_inner()
}

/// Unit quaternion `Exp(φ)`.
#[inline]
pub fn exp_quat(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*phi)
}

/// Right Jacobian of SO(3), `J_r(φ)`.
pub fn right_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let k = skew(phi);
    if theta < SMALL_ANGLE_RAD {
        return Matrix3::identity() - 0.5 * k + (1.0 / 6.0) * k * k;
    }
    let t2 = theta * theta;
    Matrix3::identity() - (1.0 - theta.cos()) / t2 * k
        + (theta - theta.sin()) / (t2 * theta) * k * k
}

/// Left Jacobian of SO(3), `J_l(φ) = J_r(−φ)`.
#[inline]
pub fn left_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    right_jacobian(&(-phi))
}

/// `Log(R)` as a rotation vector.
#[inline]
pub fn log_quat(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    q.scaled_axis()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn right_jacobian_matches_numeric() {
        for phi in [
            Vector3::new(0.3, -0.2, 0.5),
            Vector3::new(1e-8, 0.0, 2e-8),
            Vector3::new(-1.2, 0.4, 0.9),
        ] {
            let jr = right_jacobian(&phi);
            let eps = 1e-5;
            for j in 0..3 {
                let mut d = Vector3::zeros();
                d[j] = eps;
                // Exp(φ)ᵀ Exp(φ ± d) ≈ Exp(±J_r d); quaternion log is accurate near identity.
                let lp = log_quat(&(exp_quat(&phi).inverse() * exp_quat(&(phi + d))));
                let lm = log_quat(&(exp_quat(&phi).inverse() * exp_quat(&(phi - d))));
                let col = (lp - lm) / (2.0 * eps);
                assert!(
                    (col - jr.column(j)).norm() < 1e-8,
                    "{col} vs {}",
                    jr.column(j)
                );
            }
        }
    }

    #[test]
    fn left_jacobian_is_integral_of_exp() {
        let phi = Vector3::new(0.7, -0.3, 0.2);
        let n = 2000;
        let mut acc = Matrix3::zeros();
        for i in 0..n {
            let s = (i as f64 + 0.5) / n as f64;
            acc += exp_so3(&(s * phi)) / n as f64;
        }
        assert!((acc - left_jacobian(&phi)).norm() < 1e-6);
    }
}
