//! Online calibration: which calibration parameters are filter states, their
//! prior, their means and how a correction reaches them.
//!
//! # State layout
//!
//! The calibration blocks sit in the *active* state, between the IMU and the
//! clones (so they live in `P_AA`, have `P_AS` rows, and every Schmidt
//! operation stays O(n) in the keyframes):
//!
//! ```text
//! x_A = [ x_I (15) | IMU intr (15) | g-sens (9) | t_d (1) | cam0: ext (6), intr (8) | cam1: ext, intr | … | clones (6 each) ]
//! ```
//!
//! Only the enabled blocks are present ([`CalibrationLayout`]), in this
//! order. With every block off the layout is empty and the filter is the
//! plain one, bit for bit.
//!
//! - **IMU intrinsics** ([`CalibVar::ImuIntrinsics`], 15) and the gyro's
//!   **g-sensitivity** ([`CalibVar::GSensitivity`], 9): the scale factors,
//!   misalignments and triad rotation of [`crate::imu_intrinsics`], where
//!   the model and the error convention are. They come first, right after
//!   the IMU block, because propagation's transition has columns on them
//!   (the only calibration blocks it touches); the g-sensitivity needs the
//!   intrinsics on.
//! - **Time offset** `t_d` ([`CalibVar::TimeOffset`], 1): camera stamp minus
//!   IMU-clock time (Kalibr's `timeshift_cam_imu` with the opposite sign:
//!   `t_imu = t_cam − t_d`), one for the whole rig (the cameras of a rig share
//!   a clock and a trigger). Additive error `t_d,true = t_d + δt_d`.
//! - **Extrinsics** of camera `i` ([`CalibVar::Extrinsics`], 6):
//!   `[δφ, δp]` of `imu_from_cam`, `R_IC,true = R_IC Exp(δφ)` (camera-frame
//!   perturbation, as the simulator draws it), `p_C in I,true = p + δp`.
//!   Every camera's extrinsics are relative to the IMU, not the second to the
//!   first: that is how a Kalibr camera-IMU calibration reports them, how the
//!   simulator draws their errors (independently per camera) and how
//!   OpenVINS estimates them; the stereo baseline's tighter knowledge is then
//!   not used as a prior correlation (a conservative choice).
//! - **Intrinsics** of camera `i` ([`CalibVar::Intrinsics`], 8):
//!   `[fx, fy, cx, cy, d1, d2, d3, d4]`, additive, with `d` the four
//!   coefficients of the camera's distortion model (radtan `k1 k2 p1 p2`,
//!   equidistant `k1 k2 k3 k4`).
//!
//! Calibration states are static: propagation's `Φ` is the identity on them
//! and no process noise is added (the IMU blocks also have `Φ` columns in
//! the IMU rows). Their Jacobians are evaluated at the
//! current calibration estimate (FEJ applies to the poses, whose
//! linearization point decides the unobservable directions; calibration is
//! observable under general motion). Under degenerate motion (constant
//! velocity, planar motion, pure rotation) some directions are unobservable:
//! the prior then holds them, which is why the prior σ must be honest.

use nalgebra::{DVector, Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::CameraModel;
use crate::config::ConfigError;
use crate::imu_intrinsics::{G_SENSITIVITY_DIM, IMU_INTRINSICS_DIM, ImuIntrinsics};
use crate::types::{Calibration, Distortion};

/// Which calibration parameters the filter estimates, and their prior σ.
/// Every block is off by default (the filter trusts the calibration it is
/// given, as before).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OnlineCalibrationConfig {
    /// Estimate every camera's `imu_from_cam` (rotation and translation).
    pub extrinsics: bool,
    /// Prior σ of each axis of the extrinsic rotation error (rad). Default
    /// 0.0175 rad (1°), a hand-measured mount.
    pub extrinsic_rotation_sigma_rad: f64,
    /// Prior σ of each axis of the extrinsic translation (m). Default 0.02 m.
    pub extrinsic_translation_sigma_m: f64,
    /// Estimate the rig's camera-IMU time offset.
    pub time_offset: bool,
    /// Prior σ of the time offset (s). Default 0.01 s.
    pub time_offset_sigma_s: f64,
    /// Estimate every camera's intrinsics (focal lengths, principal point,
    /// the four distortion coefficients).
    pub intrinsics: bool,
    /// Prior σ of each focal length (px). Default 1 px.
    pub focal_length_sigma_px: f64,
    /// Prior σ of each principal-point coordinate (px). Default 1 px.
    pub principal_point_sigma_px: f64,
    /// Prior σ of each distortion coefficient. Default `[0.005; 4]`.
    pub distortion_sigma: [f64; 4],
    /// Estimate the IMU intrinsics: both triads' scale factors and
    /// misalignments and the gyro triad's rotation
    /// ([`crate::imu_intrinsics`]).
    pub imu_intrinsics: bool,
    /// Prior σ of each gyro scale factor (the diagonal of `D_w`) [-].
    /// Default 0.01 (ADIS16448 data sheet: sensitivity repeatability ±1 %).
    pub gyro_scale_sigma: f64,
    /// Prior σ of each gyro misalignment (below the diagonal of `D_w`) \[rad\].
    /// Default 8.73e-4 (ADIS16448: axis-to-axis misalignment ±0.05°).
    pub gyro_misalignment_sigma_rad: f64,
    /// Prior σ of each accelerometer scale factor [-]. Default 0.01
    /// (ADIS16448: ±1 %).
    pub accel_scale_sigma: f64,
    /// Prior σ of each accelerometer misalignment \[rad\]. Default 3.49e-3
    /// (ADIS16448: ±0.2°).
    pub accel_misalignment_sigma_rad: f64,
    /// Prior σ of each axis of the gyro triad's rotation \[rad\]. Default
    /// 8.73e-4 (both triads factory-aligned to the axis-to-axis level).
    pub gyro_rotation_sigma_rad: f64,
    /// Estimate the gyro's g-sensitivity `T_s` (needs `imu_intrinsics`).
    pub imu_g_sensitivity: bool,
    /// Prior σ of each entry of `T_s` [rad/s per m/s²]. Default 2.67e-5
    /// (ADIS16448: linear-acceleration effect on bias 0.015 °/s/g).
    pub g_sensitivity_sigma: f64,
}

impl Default for OnlineCalibrationConfig {
    fn default() -> Self {
        Self {
            extrinsics: false,
            extrinsic_rotation_sigma_rad: 0.0175,
            extrinsic_translation_sigma_m: 0.02,
            time_offset: false,
            time_offset_sigma_s: 0.01,
            intrinsics: false,
            focal_length_sigma_px: 1.0,
            principal_point_sigma_px: 1.0,
            distortion_sigma: [0.005; 4],
            imu_intrinsics: false,
            gyro_scale_sigma: 0.01,
            gyro_misalignment_sigma_rad: 8.73e-4,
            accel_scale_sigma: 0.01,
            accel_misalignment_sigma_rad: 3.49e-3,
            gyro_rotation_sigma_rad: 8.73e-4,
            imu_g_sensitivity: false,
            g_sensitivity_sigma: 2.67e-5,
        }
    }
}

impl OnlineCalibrationConfig {
    /// True when any block is estimated.
    pub fn any(&self) -> bool {
        self.extrinsics
            || self.time_offset
            || self.intrinsics
            || self.imu_intrinsics
            || self.imu_g_sensitivity
    }

    /// The same priors with every block off (the trusted-calibration
    /// control of a calibration study): `any()` is then false.
    pub fn all_off(&self) -> Self {
        Self {
            extrinsics: false,
            time_offset: false,
            intrinsics: false,
            imu_intrinsics: false,
            imu_g_sensitivity: false,
            ..self.clone()
        }
    }

    /// Every σ finite and > 0 (checked whether or not its block is on, so a
    /// typo never waits for the day the block is switched on).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let fields = [
            (
                "extrinsic_rotation_sigma_rad",
                self.extrinsic_rotation_sigma_rad,
            ),
            (
                "extrinsic_translation_sigma_m",
                self.extrinsic_translation_sigma_m,
            ),
            ("time_offset_sigma_s", self.time_offset_sigma_s),
            ("focal_length_sigma_px", self.focal_length_sigma_px),
            ("principal_point_sigma_px", self.principal_point_sigma_px),
            ("gyro_scale_sigma", self.gyro_scale_sigma),
            (
                "gyro_misalignment_sigma_rad",
                self.gyro_misalignment_sigma_rad,
            ),
            ("accel_scale_sigma", self.accel_scale_sigma),
            (
                "accel_misalignment_sigma_rad",
                self.accel_misalignment_sigma_rad,
            ),
            ("gyro_rotation_sigma_rad", self.gyro_rotation_sigma_rad),
            ("g_sensitivity_sigma", self.g_sensitivity_sigma),
        ];
        for (name, v) in fields {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError {
                    field: format!("{prefix}.{name}"),
                    message: format!("must be finite and > 0, got {v}"),
                });
            }
        }
        for (i, v) in self.distortion_sigma.iter().enumerate() {
            if !(v.is_finite() && *v > 0.0) {
                return Err(ConfigError {
                    field: format!("{prefix}.distortion_sigma[{i}]"),
                    message: format!("must be finite and > 0, got {v}"),
                });
            }
        }
        if self.imu_g_sensitivity && !self.imu_intrinsics {
            return Err(ConfigError {
                field: format!("{prefix}.imu_g_sensitivity"),
                message: "needs imu_intrinsics = true (the g-sensitivity acts through D_w)".into(),
            });
        }
        Ok(())
    }
}

/// One calibration block of the active state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CalibVar {
    /// The IMU intrinsics `[δD_w, δD_a, δθ_gyro]` (15, [`crate::imu_intrinsics`]).
    ImuIntrinsics,
    /// The gyro's g-sensitivity `δT_s` (9).
    GSensitivity,
    /// The rig's camera-IMU time offset `t_d` (1).
    TimeOffset,
    /// `imu_from_cam` of this camera, `[δφ, δp]` (6).
    Extrinsics(usize),
    /// `[fx, fy, cx, cy, d1..d4]` of this camera (8).
    Intrinsics(usize),
}

/// Dimension of [`CalibVar::Extrinsics`].
pub const EXTRINSICS_DIM: usize = 6;
/// Dimension of [`CalibVar::Intrinsics`].
pub const INTRINSICS_DIM: usize = 8;

impl CalibVar {
    /// Dimension of the block.
    pub fn dim(self) -> usize {
        match self {
            CalibVar::ImuIntrinsics => IMU_INTRINSICS_DIM,
            CalibVar::GSensitivity => G_SENSITIVITY_DIM,
            CalibVar::TimeOffset => 1,
            CalibVar::Extrinsics(_) => EXTRINSICS_DIM,
            CalibVar::Intrinsics(_) => INTRINSICS_DIM,
        }
    }

    /// Position of the block in the layout order (IMU intrinsics,
    /// g-sensitivity, time offset, then per camera extrinsics and
    /// intrinsics): the stacking sort key.
    pub fn order(self) -> usize {
        match self {
            CalibVar::ImuIntrinsics => 0,
            CalibVar::GSensitivity => 1,
            CalibVar::TimeOffset => 2,
            CalibVar::Extrinsics(i) => 3 + 2 * i,
            CalibVar::Intrinsics(i) => 4 + 2 * i,
        }
    }

    /// True for the blocks propagation acts on (the IMU's own).
    pub fn is_imu(self) -> bool {
        matches!(self, CalibVar::ImuIntrinsics | CalibVar::GSensitivity)
    }
}

/// The enabled calibration blocks and their offsets after the IMU block.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CalibrationLayout {
    blocks: Vec<(CalibVar, usize)>,
    dim: usize,
}

impl CalibrationLayout {
    /// The layout of `config` for a rig of `num_cameras` cameras.
    pub fn new(config: &OnlineCalibrationConfig, num_cameras: usize) -> Self {
        let mut vars = Vec::new();
        if config.imu_intrinsics {
            vars.push(CalibVar::ImuIntrinsics);
        }
        if config.imu_g_sensitivity {
            vars.push(CalibVar::GSensitivity);
        }
        if config.time_offset {
            vars.push(CalibVar::TimeOffset);
        }
        for i in 0..num_cameras {
            if config.extrinsics {
                vars.push(CalibVar::Extrinsics(i));
            }
            if config.intrinsics {
                vars.push(CalibVar::Intrinsics(i));
            }
        }
        Self::from_vars(&vars)
    }

    /// A layout of exactly these blocks, in this order.
    pub fn from_vars(vars: &[CalibVar]) -> Self {
        let mut dim = 0;
        let blocks = vars
            .iter()
            .map(|&v| {
                let o = dim;
                dim += v.dim();
                (v, o)
            })
            .collect();
        Self { blocks, dim }
    }

    /// Total dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// No block is estimated.
    pub fn is_empty(&self) -> bool {
        self.blocks.is_empty()
    }

    /// The blocks with their offsets (relative to the end of the IMU block).
    pub fn blocks(&self) -> &[(CalibVar, usize)] {
        &self.blocks
    }

    /// Offset of `var` after the IMU block, if it is estimated.
    pub fn offset(&self, var: CalibVar) -> Option<usize> {
        self.blocks.iter().find(|(v, _)| *v == var).map(|(_, o)| *o)
    }

    /// Whether `var` is estimated.
    pub fn contains(&self, var: CalibVar) -> bool {
        self.offset(var).is_some()
    }

    /// Dimension of the IMU blocks at the front of the layout (0, 15 or 24):
    /// the columns propagation's transition has beyond the IMU's.
    pub fn imu_dim(&self) -> usize {
        self.blocks
            .iter()
            .take_while(|(v, _)| v.is_imu())
            .map(|(v, _)| v.dim())
            .sum()
    }

    /// The prior variances of the layout's blocks, in layout order.
    pub fn prior_variances(&self, config: &OnlineCalibrationConfig) -> DVector<f64> {
        let mut d = Vec::with_capacity(self.dim);
        for (v, _) in &self.blocks {
            match v {
                CalibVar::ImuIntrinsics => {
                    for (scale, mis) in [
                        (config.gyro_scale_sigma, config.gyro_misalignment_sigma_rad),
                        (
                            config.accel_scale_sigma,
                            config.accel_misalignment_sigma_rad,
                        ),
                    ] {
                        // D = T⁻¹ ≈ I − (T − I): the diagonal carries the
                        // scale factors, the entries below it the misalignments.
                        for (i, j) in crate::imu_intrinsics::LOWER {
                            d.push(if i == j { scale } else { mis }.powi(2));
                        }
                    }
                    d.extend([config.gyro_rotation_sigma_rad.powi(2); 3]);
                }
                CalibVar::GSensitivity => {
                    d.extend([config.g_sensitivity_sigma.powi(2); G_SENSITIVITY_DIM])
                }
                CalibVar::TimeOffset => d.push(config.time_offset_sigma_s.powi(2)),
                CalibVar::Extrinsics(_) => {
                    d.extend([config.extrinsic_rotation_sigma_rad.powi(2); 3]);
                    d.extend([config.extrinsic_translation_sigma_m.powi(2); 3]);
                }
                CalibVar::Intrinsics(_) => {
                    d.extend([config.focal_length_sigma_px.powi(2); 2]);
                    d.extend([config.principal_point_sigma_px.powi(2); 2]);
                    d.extend(config.distortion_sigma.iter().map(|s| s * s));
                }
            }
        }
        DVector::from_vec(d)
    }
}

/// The four distortion coefficients of `d` in the state's order.
pub fn distortion_coefficients(d: &Distortion) -> [f64; 4] {
    match *d {
        Distortion::Radtan { k1, k2, p1, p2 } => [k1, k2, p1, p2],
        Distortion::Equidistant { k1, k2, k3, k4 } => [k1, k2, k3, k4],
    }
}

/// `d` with its four coefficients replaced by `c` (same model).
pub fn with_distortion_coefficients(d: &Distortion, c: [f64; 4]) -> Distortion {
    match d {
        Distortion::Radtan { .. } => Distortion::Radtan {
            k1: c[0],
            k2: c[1],
            p1: c[2],
            p2: c[3],
        },
        Distortion::Equidistant { .. } => Distortion::Equidistant {
            k1: c[0],
            k2: c[1],
            k3: c[2],
            k4: c[3],
        },
    }
}

/// The calibration means: one camera model per camera, the rig's time
/// offset and the IMU intrinsics. Without online calibration they stay the
/// calibration the filter was given.
#[derive(Clone, Debug)]
pub struct CalibrationState {
    /// Camera models at the current calibration estimate.
    pub cameras: Vec<CameraModel>,
    /// Time offset estimate `t_d` (s): `t_imu = t_cam − t_d`.
    pub time_offset_s: f64,
    /// IMU intrinsics estimate (nominal: the identity model).
    pub imu: ImuIntrinsics,
}

impl CalibrationState {
    /// The calibration the filter is given.
    pub fn new(calib: &Calibration) -> Self {
        Self {
            cameras: calib.cameras.iter().map(CameraModel::new).collect(),
            time_offset_s: calib.cameras[0].time_offset_s,
            imu: ImuIntrinsics::default(),
        }
    }

    /// `x ⊞ δ` for one block (the conventions of the module docs).
    pub fn apply(&mut self, var: CalibVar, d: &[f64]) {
        match var {
            CalibVar::ImuIntrinsics => self.imu.apply_intrinsics(d),
            CalibVar::GSensitivity => self.imu.apply_g_sensitivity(d),
            CalibVar::TimeOffset => self.time_offset_s += d[0],
            CalibVar::Extrinsics(i) => {
                let cam = &mut self.cameras[i];
                // R_CI = R_ICᵀ, R_IC ← R_IC Exp(δφ)  ⇒  R_CI ← Exp(−δφ) R_CI.
                let dphi = Vector3::new(d[0], d[1], d[2]);
                cam.rot_cam_from_imu =
                    Rotation3::from_scaled_axis(-dphi).into_inner() * cam.rot_cam_from_imu;
                cam.p_cam_in_imu += Vector3::new(d[3], d[4], d[5]);
            }
            CalibVar::Intrinsics(i) => {
                let cam = &mut self.cameras[i];
                for (k, x) in cam.intrinsics.iter_mut().enumerate() {
                    *x += d[k];
                }
                let mut c = distortion_coefficients(&cam.distortion);
                for (k, x) in c.iter_mut().enumerate() {
                    *x += d[4 + k];
                }
                cam.distortion = with_distortion_coefficients(&cam.distortion, c);
            }
        }
    }

    /// The current values of one block, in the state's order: the IMU
    /// blocks as [`ImuIntrinsics::intrinsics_values`] and
    /// [`ImuIntrinsics::g_sensitivity_values`]; `[t_d]`;
    /// extrinsics as the rotation vector `Log(R_IC)` and `p_C in I`;
    /// intrinsics as `[fx, fy, cx, cy, d1..d4]`.
    pub fn values(&self, var: CalibVar) -> Vec<f64> {
        match var {
            CalibVar::ImuIntrinsics => self.imu.intrinsics_values(),
            CalibVar::GSensitivity => self.imu.g_sensitivity_values(),
            CalibVar::TimeOffset => vec![self.time_offset_s],
            CalibVar::Extrinsics(i) => {
                let cam = &self.cameras[i];
                let r = rotation_vector(&cam.rot_cam_from_imu.transpose());
                let p = cam.p_cam_in_imu;
                vec![r.x, r.y, r.z, p.x, p.y, p.z]
            }
            CalibVar::Intrinsics(i) => {
                let cam = &self.cameras[i];
                let mut v = cam.intrinsics.to_vec();
                v.extend(distortion_coefficients(&cam.distortion));
                v
            }
        }
    }
}

/// `Log(R)` of a rotation matrix.
fn rotation_vector(r: &Matrix3<f64>) -> Vector3<f64> {
    UnitQuaternion::from_matrix(r).scaled_axis()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_orders_blocks_and_counts_dims() {
        let cfg = OnlineCalibrationConfig {
            extrinsics: true,
            time_offset: true,
            intrinsics: true,
            ..Default::default()
        };
        let l = CalibrationLayout::new(&cfg, 2);
        assert_eq!(l.dim(), 1 + 2 * (6 + 8));
        assert_eq!(l.offset(CalibVar::TimeOffset), Some(0));
        assert_eq!(l.offset(CalibVar::Extrinsics(0)), Some(1));
        assert_eq!(l.offset(CalibVar::Intrinsics(0)), Some(7));
        assert_eq!(l.offset(CalibVar::Extrinsics(1)), Some(15));
        assert_eq!(l.prior_variances(&cfg).len(), l.dim());
        assert!(CalibrationLayout::new(&OnlineCalibrationConfig::default(), 2).is_empty());
    }

    #[test]
    fn validate_names_the_sigma() {
        let cfg = OnlineCalibrationConfig {
            distortion_sigma: [0.1, 0.0, 0.1, 0.1],
            ..Default::default()
        };
        assert_eq!(
            cfg.validate("calibration").unwrap_err().field,
            "calibration.distortion_sigma[1]"
        );
    }
}
