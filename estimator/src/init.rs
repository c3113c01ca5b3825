//! Static (standstill) initialization from a window of IMU samples.
//!
//! At rest `a_m = Rᵀ(0 − g) + b_a = Rᵀ [0, 0, |g|] + b_a`, so the mean
//! specific force points along world +z in the IMU frame: the orientation is
//! the minimal rotation taking the normalized mean accel to `e_z` (yaw is
//! unobservable and set by that choice). The gyro bias is the mean gyro, the
//! velocity zero, the accel bias zero (not separable from tilt at rest).
//! Motion is detected by the standard deviation of the accel samples.

use nalgebra::{UnitQuaternion, Vector3};

use crate::types::{ImuMeasurement, ImuState};

/// Static-initialization failure.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum InitError {
    /// Fewer samples than required.
    #[error("need at least {needed} IMU samples, got {got}")]
    TooFewSamples {
        /// Required.
        needed: usize,
        /// Given.
        got: usize,
    },
    /// A sample is NaN/inf.
    #[error("non-finite IMU sample")]
    NonFinite,
    /// The accel spread says the platform moved.
    #[error("platform not still: accel std {accel_std_mps2} m/s² > {max_mps2}")]
    NotStill {
        /// Measured standard deviation (norm of the per-axis std).
        accel_std_mps2: f64,
        /// Threshold.
        max_mps2: f64,
    },
    /// The mean specific force is far from the gravity magnitude.
    #[error("mean specific force {norm_mps2} m/s² is inconsistent with gravity {gravity_mps2}")]
    GravityMismatch {
        /// Mean accel norm.
        norm_mps2: f64,
        /// Configured gravity.
        gravity_mps2: f64,
    },
}

/// Settings of [`static_initialize`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StaticInitConfig {
    /// Gravity magnitude (m/s²).
    pub gravity_mps2: f64,
    /// Largest accel standard deviation still considered "still" (m/s²);
    /// OpenVINS uses an excitation threshold of similar size (0.25).
    pub max_accel_std_mps2: f64,
    /// Minimum number of samples (e.g. 0.5 s at 200 Hz = 100).
    pub min_samples: usize,
    /// Largest relative deviation of the mean accel norm from gravity.
    pub max_gravity_relative_error: f64,
}

impl Default for StaticInitConfig {
    fn default() -> Self {
        Self {
            gravity_mps2: 9.81,
            max_accel_std_mps2: 0.25,
            min_samples: 100,
            max_gravity_relative_error: 0.05,
        }
    }
}

/// Initialize the IMU state from a still window (see the module docs). The
/// state time is the last sample's.
pub fn static_initialize(
    samples: &[ImuMeasurement],
    cfg: &StaticInitConfig,
) -> Result<ImuState, InitError> {
    let needed = cfg.min_samples.max(2);
    if samples.len() < needed {
        return Err(InitError::TooFewSamples {
            needed,
            got: samples.len(),
        });
    }
    if !samples
        .iter()
        .all(|m| m.gyro.iter().chain(m.accel.iter()).all(|v| v.is_finite()))
    {
        return Err(InitError::NonFinite);
    }
    let n = samples.len() as f64;
    let mean_a: Vector3<f64> = samples.iter().map(|m| m.accel).sum::<Vector3<f64>>() / n;
    let mean_w: Vector3<f64> = samples.iter().map(|m| m.gyro).sum::<Vector3<f64>>() / n;
    let var: Vector3<f64> = samples
        .iter()
        .map(|m| (m.accel - mean_a).component_mul(&(m.accel - mean_a)))
        .sum::<Vector3<f64>>()
        / (n - 1.0);
    let accel_std = var.sum().sqrt();
    if accel_std > cfg.max_accel_std_mps2 {
        return Err(InitError::NotStill {
            accel_std_mps2: accel_std,
            max_mps2: cfg.max_accel_std_mps2,
        });
    }
    let norm = mean_a.norm();
    let rel_ok =
        (norm - cfg.gravity_mps2).abs() <= cfg.max_gravity_relative_error * cfg.gravity_mps2;
    if !rel_ok {
        return Err(InitError::GravityMismatch {
            norm_mps2: norm,
            gravity_mps2: cfg.gravity_mps2,
        });
    }
    let rot = UnitQuaternion::rotation_between(&mean_a, &Vector3::z()).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    Ok(ImuState {
        t_ns: samples[samples.len() - 1].t_ns,
        rot_world_from_imu: rot,
        p_imu_in_world: Vector3::zeros(),
        v_imu_in_world: Vector3::zeros(),
        gyro_bias: mean_w,
        accel_bias: Vector3::zeros(),
    })
}
