//! IMU intrinsics estimated online: scale factors and axis misalignments of
//! both triads, the gyro triad's rotation, and the gyro's g-sensitivity
//! (OpenVINS's `calib_imu_intrinsics` / `calib_imu_g_sensitivity` with its
//! "kalibr" model; Yang, Geneva, Huang, "Online IMU Intrinsic Calibration:
//! Is It Necessary?", RSS 2020).
//!
//! # Model
//!
//! The IMU frame `I` is the accelerometer frame (as in Kalibr and the
//! simulator's `[imu.errors]`). From the raw measurements `w_m`, `a_m` and
//! the biases `b_g`, `b_a` (raw units, in the triads' own axes):
//!
//! ```text
//! f = D_a (a_m − b_a)                               specific force in I
//! ω = R_imu_from_gyro D_w (w_m − T_s f − b_g)       body rate in I
//! ```
//!
//! `D_w`, `D_a` are lower triangular (6 entries each: scale on the diagonal,
//! misalignment below it), the inverses of a sensor's lower-triangular
//! scale-misalignment matrices; `R_imu_from_gyro` turns the gyro triad onto
//! the accelerometer's; `T_s` (full 3×3, rad/s per m/s²) is the gyro's
//! sensitivity to specific force. Together they represent any linear
//! gyro/accel error (a 3×3 gyro matrix is a lower-triangular one times a
//! rotation), so the simulator's truth maps onto them exactly:
//! `D_w = T_g⁻¹`, `D_a = T_a⁻¹`, `R_imu_from_gyro = R_gyro_from_imuᵀ`,
//! `T_s = T_s`. The nominal values are `D = I`, `R = I`, `T_s = 0`.
//!
//! # Error state
//!
//! - [`crate::CalibVar::ImuIntrinsics`] (15): `[δD_w (6), δD_a (6), δθ (3)]`,
//!   the lower-triangular entries in the order `(0,0) (1,0) (1,1) (2,0)
//!   (2,1) (2,2)`, additive; `R_imu_from_gyro,true = R Exp(δθ)`.
//! - [`crate::CalibVar::GSensitivity`] (9): `δT_s` row-major, additive.
//!
//! Both are static (no process noise). Unlike the camera blocks they enter
//! through propagation: the transition gains columns on them
//! ([`RateJacobians`], [`crate::propagation`]) and the measurement
//! Jacobians have none.

use nalgebra::{Matrix3, SMatrix, Vector3};

use crate::so3::skew;

/// Dimension of [`crate::CalibVar::ImuIntrinsics`].
pub const IMU_INTRINSICS_DIM: usize = 15;
/// Dimension of [`crate::CalibVar::GSensitivity`].
pub const G_SENSITIVITY_DIM: usize = 9;
/// Both IMU blocks together (the columns of [`RateJacobians`]).
pub const IMU_CALIB_DIM: usize = IMU_INTRINSICS_DIM + G_SENSITIVITY_DIM;

/// The lower-triangular entries `(row, column)` in state order.
pub const LOWER: [(usize, usize); 6] = [(0, 0), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2)];

/// The IMU intrinsics' means (module docs for the model).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuIntrinsics {
    /// Gyro scale-misalignment correction `D_w` (lower triangular).
    pub d_w: Matrix3<f64>,
    /// Accelerometer scale-misalignment correction `D_a` (lower triangular).
    pub d_a: Matrix3<f64>,
    /// `R_imu_from_gyro`: gyro-triad vectors into the IMU (accelerometer) frame.
    pub rot_imu_from_gyro: Matrix3<f64>,
    /// Gyro g-sensitivity `T_s` [rad/s per m/s²].
    pub t_s: Matrix3<f64>,
}

impl Default for ImuIntrinsics {
    fn default() -> Self {
        Self {
            d_w: Matrix3::identity(),
            d_a: Matrix3::identity(),
            rot_imu_from_gyro: Matrix3::identity(),
            t_s: Matrix3::zeros(),
        }
    }
}

/// Derivatives of the corrected rates `ω`, `f` (module docs) with respect
/// to the biases and the IMU calibration error state (`[ImuIntrinsics (15) |
/// GSensitivity (9)]`). The white noise adds to the raw measurements, where
/// the biases subtract, so its maps are the bias maps negated (`∂ω/∂n_g =
/// −w_bg`, `∂ω/∂n_a = −w_ba`, `∂f/∂n_a = −a_ba`); the noise covariance,
/// quadratic in them, uses the bias maps as they are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RateJacobians {
    /// The corrected specific force `f` they are evaluated at.
    pub f: Vector3<f64>,
    /// `∂ω/∂b_g`.
    pub w_bg: Matrix3<f64>,
    /// `∂ω/∂b_a`.
    pub w_ba: Matrix3<f64>,
    /// `∂f/∂b_a`.
    pub a_ba: Matrix3<f64>,
    /// `∂ω/∂x_calib`.
    pub w_calib: SMatrix<f64, 3, IMU_CALIB_DIM>,
    /// `∂f/∂x_calib`.
    pub a_calib: SMatrix<f64, 3, IMU_CALIB_DIM>,
}

impl ImuIntrinsics {
    /// The corrected body rate and specific force in `I` from raw
    /// measurements and biases.
    pub fn correct(
        &self,
        w_m: &Vector3<f64>,
        a_m: &Vector3<f64>,
        b_g: &Vector3<f64>,
        b_a: &Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let f = self.d_a * (a_m - b_a);
        let w = self.rot_imu_from_gyro * (self.d_w * (w_m - self.t_s * f - b_g));
        (w, f)
    }

    /// The derivatives of [`ImuIntrinsics::correct`] at these measurements.
    pub fn jacobians(
        &self,
        w_m: &Vector3<f64>,
        a_m: &Vector3<f64>,
        b_g: &Vector3<f64>,
        b_a: &Vector3<f64>,
    ) -> RateJacobians {
        let u_a = a_m - b_a;
        let f = self.d_a * u_a;
        let u_w = w_m - self.t_s * f - b_g;
        let v = self.d_w * u_w;
        let r = self.rot_imu_from_gyro;
        let r_dw = r * self.d_w;
        let r_dw_ts = r_dw * self.t_s;
        let mut w_calib = SMatrix::<f64, 3, IMU_CALIB_DIM>::zeros();
        let mut a_calib = SMatrix::<f64, 3, IMU_CALIB_DIM>::zeros();
        for (k, &(i, j)) in LOWER.iter().enumerate() {
            // ∂ω/∂D_w(i,j) = R e_i u_w[j].
            w_calib.column_mut(k).copy_from(&(r.column(i) * u_w[j]));
            // ∂f/∂D_a(i,j) = e_i u_a[j]; ω follows through −R D_w T_s.
            a_calib[(i, 6 + k)] = u_a[j];
            w_calib
                .column_mut(6 + k)
                .copy_from(&(-r_dw_ts.column(i) * u_a[j]));
        }
        w_calib
            .fixed_view_mut::<3, 3>(0, 12)
            .copy_from(&(-r * skew(&v)));
        for i in 0..3 {
            for j in 0..3 {
                // ∂ω/∂T_s(i,j) = −R D_w e_i f[j].
                w_calib
                    .column_mut(IMU_INTRINSICS_DIM + 3 * i + j)
                    .copy_from(&(-r_dw.column(i) * f[j]));
            }
        }
        RateJacobians {
            f,
            w_bg: -r_dw,
            w_ba: r_dw_ts * self.d_a,
            a_ba: -self.d_a,
            w_calib,
            a_calib,
        }
    }

    /// `x ⊞ δ` for the [`crate::CalibVar::ImuIntrinsics`] block.
    pub fn apply_intrinsics(&mut self, d: &[f64]) {
        for (k, &(i, j)) in LOWER.iter().enumerate() {
            self.d_w[(i, j)] += d[k];
            self.d_a[(i, j)] += d[6 + k];
        }
        let dth = Vector3::new(d[12], d[13], d[14]);
        self.rot_imu_from_gyro = orthonormalized(
            &(self.rot_imu_from_gyro * nalgebra::Rotation3::from_scaled_axis(dth).into_inner()),
        );
    }

    /// `x ⊞ δ` for the [`crate::CalibVar::GSensitivity`] block.
    pub fn apply_g_sensitivity(&mut self, d: &[f64]) {
        for i in 0..3 {
            for j in 0..3 {
                self.t_s[(i, j)] += d[3 * i + j];
            }
        }
    }

    /// The [`crate::CalibVar::ImuIntrinsics`] values in state order, the
    /// rotation as `Log(R_imu_from_gyro)`.
    pub fn intrinsics_values(&self) -> Vec<f64> {
        let mut v: Vec<f64> = LOWER.iter().map(|&(i, j)| self.d_w[(i, j)]).collect();
        v.extend(LOWER.iter().map(|&(i, j)| self.d_a[(i, j)]));
        let r = nalgebra::Rotation3::from_matrix_unchecked(self.rot_imu_from_gyro).scaled_axis();
        v.extend([r.x, r.y, r.z]);
        v
    }

    /// The [`crate::CalibVar::GSensitivity`] values, row-major.
    pub fn g_sensitivity_values(&self) -> Vec<f64> {
        (0..9).map(|k| self.t_s[(k / 3, k % 3)]).collect()
    }

    /// `truth ⊟ self` for the intrinsics block (the error convention:
    /// entries subtract, `δθ = Log(Rᵀ R_true)`).
    pub fn intrinsics_error(&self, truth: &ImuIntrinsics) -> Vec<f64> {
        let mut e: Vec<f64> = LOWER
            .iter()
            .map(|&(i, j)| truth.d_w[(i, j)] - self.d_w[(i, j)])
            .collect();
        e.extend(
            LOWER
                .iter()
                .map(|&(i, j)| truth.d_a[(i, j)] - self.d_a[(i, j)]),
        );
        let d = nalgebra::Rotation3::from_matrix_unchecked(
            self.rot_imu_from_gyro.transpose() * truth.rot_imu_from_gyro,
        )
        .scaled_axis();
        e.extend([d.x, d.y, d.z]);
        e
    }
}

/// The rotation nearest to `m` (polar factor through SVD); keeps
/// `R_imu_from_gyro` a rotation after many small corrections.
fn orthonormalized(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v_t"));
    u * vt
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> ImuIntrinsics {
        let mut x = ImuIntrinsics::default();
        x.apply_intrinsics(&[
            0.01, 0.002, -0.008, -0.001, 0.003, 0.005, -0.004, 0.001, 0.006, 0.002, -0.003, 0.01,
            0.002, -0.001, 0.003,
        ]);
        x.apply_g_sensitivity(&[1e-4, -2e-5, 3e-5, 0.0, 5e-5, -1e-4, 2e-5, 0.0, 8e-5]);
        x
    }

    /// Every column of `∂(ω, f)/∂(b_g, b_a, x_calib, n)` equals a central
    /// difference of [`ImuIntrinsics::correct`] under the ⊞ of the module docs.
    #[test]
    fn rate_jacobians_match_central_differences() {
        let x = sample();
        let (w_m, a_m) = (Vector3::new(0.3, -1.2, 0.7), Vector3::new(1.5, -0.4, 9.7));
        let (b_g, b_a) = (
            Vector3::new(0.01, -0.02, 0.005),
            Vector3::new(0.1, 0.05, -0.2),
        );
        let j = x.jacobians(&w_m, &a_m, &b_g, &b_a);
        let eps = 1e-6;
        let diff = |f: &dyn Fn(f64) -> (Vector3<f64>, Vector3<f64>)| {
            let (wp, ap) = f(eps);
            let (wm, am) = f(-eps);
            ((wp - wm) / (2.0 * eps), (ap - am) / (2.0 * eps))
        };
        for k in 0..IMU_CALIB_DIM {
            let (nw, na) = diff(&|e| {
                let mut y = x;
                let mut d = [0.0; IMU_CALIB_DIM];
                d[k] = e;
                y.apply_intrinsics(&d[..IMU_INTRINSICS_DIM]);
                y.apply_g_sensitivity(&d[IMU_INTRINSICS_DIM..]);
                y.correct(&w_m, &a_m, &b_g, &b_a)
            });
            assert!((nw - j.w_calib.column(k)).norm() < 1e-7, "ω column {k}");
            assert!((na - j.a_calib.column(k)).norm() < 1e-7, "f column {k}");
        }
        for i in 0..3 {
            let e_i = |e: f64| Vector3::ith(i, e);
            let (nw, _) = diff(&|e| x.correct(&w_m, &a_m, &(b_g + e_i(e)), &b_a));
            assert!((nw - j.w_bg.column(i)).norm() < 1e-7, "∂ω/∂b_g {i}");
            let (nw, na) = diff(&|e| x.correct(&w_m, &a_m, &b_g, &(b_a + e_i(e))));
            assert!((nw - j.w_ba.column(i)).norm() < 1e-7, "∂ω/∂b_a {i}");
            assert!((na - j.a_ba.column(i)).norm() < 1e-7, "∂f/∂b_a {i}");
            // Noise adds to the raw measurements.
            let (nw, _) = diff(&|e| x.correct(&(w_m + e_i(e)), &a_m, &b_g, &b_a));
            assert!((nw + j.w_bg.column(i)).norm() < 1e-7, "∂ω/∂n_g {i}");
            let (nw, na) = diff(&|e| x.correct(&w_m, &(a_m + e_i(e)), &b_g, &b_a));
            assert!((nw + j.w_ba.column(i)).norm() < 1e-7, "∂ω/∂n_a {i}");
            assert!((na + j.a_ba.column(i)).norm() < 1e-7, "∂f/∂n_a {i}");
        }
    }

    /// The nominal intrinsics are the identity on the rates, and the values
    /// and errors follow the state order.
    #[test]
    fn nominal_is_identity_and_errors_invert_apply() {
        let n = ImuIntrinsics::default();
        let (w, a) = (Vector3::new(0.1, 0.2, 0.3), Vector3::new(1.0, 2.0, 9.0));
        let (b_g, b_a) = (Vector3::new(0.01, 0.0, 0.0), Vector3::new(0.0, 0.1, 0.0));
        assert_eq!(n.correct(&w, &a, &b_g, &b_a), (w - b_g, a - b_a));
        let x = sample();
        let e = n.intrinsics_error(&x);
        let mut y = n;
        y.apply_intrinsics(&e);
        assert!((y.d_w - x.d_w).norm() < 1e-15 && (y.d_a - x.d_a).norm() < 1e-15);
        assert!((y.rot_imu_from_gyro - x.rot_imu_from_gyro).norm() < 1e-12);
        assert_eq!(x.intrinsics_values()[0], x.d_w[(0, 0)]);
        assert_eq!(x.g_sensitivity_values()[5], x.t_s[(1, 2)]);
    }
}
