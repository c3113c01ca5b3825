//! Trajectory evaluation: association, alignment, ATE, RPE, drift, NEES and
//! trajectory files (the test bed's counterpart of OpenVINS `ov_eval` / `evo`).
//!
//! # Conventions (written down once)
//!
//! * A [`PoseSample`] holds `rot_world_from_imu` (Hamilton unit quaternion that
//!   maps IMU-frame vectors into the world frame) and `p_imu_in_world`.
//!   World is z-up, gravity along −z. Time is integer nanoseconds.
//! * A similarity `world_gt_from_world_est` ([`SimTransform`]) maps an estimate
//!   into the ground-truth world: `p' = s·R·p + t`, `R'_world_from_imu = R·R_est`.
//! * Filter error (for NEES): `R_true = R_est·Exp(δθ)` so `δθ = Log(R_estᵀ R_true)`
//!   (local, IMU frame) and `δp = p_true − p_est`; covariance order `[δθ, δp]`.
//!
//! # Pipeline
//!
//! 1. [`associate`] pairs estimate and ground-truth samples by timestamp
//!    (nearest neighbour within a tolerance, one-to-one, no interpolation).
//! 2. [`align()`] fits `world_gt_from_world_est` ([`Alignment::PosYaw`],
//!    [`Alignment::Se3`], [`Alignment::Sim3`], [`Alignment::None`]), optionally
//!    on the first `align_first_s` seconds only.
//! 3. [`ate()`], [`rpe()`], [`drift`] score the aligned estimate; [`evaluate`] runs
//!    1–3 in one call and returns a serialisable [`TrajectoryReport`].
//! 4. [`nees_series`], [`mc_average_nees`] (on [`mc_average`]), [`time_averaged_nees`],
//!    [`nees_band`] check the filter's consistency on the *unaligned* estimate.
//! 5. [`read_tum`]/[`write_tum`] and [`read_ov_eval`]/[`write_ov_eval`] move
//!    trajectories to and from disk (atomic writes); [`evo_ape_translation`]
//!    runs evo as a golden reference when it is installed.

mod align;
mod assoc;
mod ate;
pub mod calibration;
mod error;
mod evo;
mod nees;
mod rpe;
pub mod sharp;
mod stats;
pub mod tracks;
mod trajio;

#[cfg(test)]
mod testutil;

use nalgebra::{Isometry3, SMatrix, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

pub use align::{AlignConfig, Alignment, SimTransform, align, align_pos_yaw, umeyama};
pub use assoc::{DEFAULT_MAX_DT_NS, Matched, associate, associate_timestamps};
pub use ate::{AteResult, AteSampleError, DriftResult, ate, ate_with_transform, drift};
pub use error::{MetricsError, Result};
pub use evo::{EvoApeStats, evo_ape_translation, evo_available};
pub use nees::{
    CovBlock, CovPoseSample, McNees, NeesBand, NeesSample, TimeAveragedNees, aligned_runs,
    mc_average, mc_average_nees, nees_3dof, nees_band, nees_series, pose_error, time_averaged_nees,
};
pub use rpe::{RpeConfig, RpeResult, RpeSegmentResult, rpe};
pub use sharp::{SharpNees, sharp_nees};
pub use stats::ErrorStats;
pub use trajio::{
    OV_EVAL_HEADER, OvEvalRecord, QUAT_NORM_TOLERANCE, TUM_HEADER, format_time_s, parse_time_s,
    read_ov_eval, read_tum, write_atomic, write_ov_eval, write_tum,
};

/// 6×6 covariance of the pose error `[δθ, δp]` (rad², m²).
pub type PoseCovariance = SMatrix<f64, 6, 6>;

/// One pose of a trajectory (estimate or ground truth).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseSample {
    /// Timestamp in nanoseconds.
    pub t_ns: i64,
    /// Orientation: maps IMU-frame vectors to world-frame vectors (Hamilton).
    pub rot_world_from_imu: UnitQuaternion<f64>,
    /// Position of the IMU origin in the world frame (m).
    pub p_imu_in_world: Vector3<f64>,
}

impl PoseSample {
    /// Builds a sample.
    pub fn new(
        t_ns: i64,
        rot_world_from_imu: UnitQuaternion<f64>,
        p_imu_in_world: Vector3<f64>,
    ) -> Self {
        Self {
            t_ns,
            rot_world_from_imu,
            p_imu_in_world,
        }
    }

    /// The pose as a rigid transform `world_from_imu`.
    pub fn world_from_imu(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.p_imu_in_world),
            self.rot_world_from_imu,
        )
    }

    /// True when every number of the sample is finite.
    pub fn is_finite(&self) -> bool {
        self.p_imu_in_world.iter().all(|v| v.is_finite())
            && self.rot_world_from_imu.coords.iter().all(|v| v.is_finite())
    }
}

/// All trajectory metrics of one run, ready for `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryReport {
    /// Number of associated estimate/ground-truth pairs.
    pub num_matched: usize,
    /// Absolute trajectory error after alignment.
    pub ate: AteResult,
    /// Relative pose error per segment length.
    pub rpe: RpeResult,
    /// Final drift.
    pub drift: DriftResult,
}

/// Configuration of [`evaluate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Association tolerance (ns); default [`DEFAULT_MAX_DT_NS`] (10 ms, evo's
    /// `max_diff` default).
    pub max_dt_ns: i64,
    /// Alignment method and window.
    pub align: AlignConfig,
    /// RPE segment lengths and tolerance.
    pub rpe: RpeConfig,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            max_dt_ns: DEFAULT_MAX_DT_NS,
            align: AlignConfig::default(),
            rpe: RpeConfig::default(),
        }
    }
}

/// Associates, aligns and scores `est` against `gt`: ATE, RPE and drift, all on
/// the same alignment transform.
pub fn evaluate(
    est: &[PoseSample],
    gt: &[PoseSample],
    config: &EvalConfig,
) -> Result<TrajectoryReport> {
    let matched = associate(est, gt, config.max_dt_ns)?;
    let transform = align(&matched, &config.align)?;
    let ate = ate_with_transform(&matched, &transform, &config.align)?;
    let rpe = rpe(&matched, &transform, &config.rpe)?;
    let drift = drift(&matched, &transform)?;
    Ok(TrajectoryReport {
        num_matched: matched.len(),
        ate,
        rpe,
        drift,
    })
}

#[cfg(test)]
mod tests {
    use super::testutil::{lissajous, transform_traj};
    use super::*;

    #[test]
    fn evaluate_identity_is_zero_and_serialises() {
        let gt = lissajous(400, 0.05);
        let report = evaluate(&gt, &gt, &EvalConfig::default()).unwrap();
        assert_eq!(report.num_matched, 400);
        assert!(report.ate.position_m.rmse < 1e-9);
        assert!(report.drift.final_error_unaligned_m < 1e-12);
        let json = serde_json::to_string(&report).unwrap();
        let back: TrajectoryReport = serde_json::from_str(&json).unwrap();
        assert_eq!(back.num_matched, 400);
        assert!(json.contains("\"rmse\""));
    }

    #[test]
    fn evaluate_recovers_offset_with_se3() {
        let gt = lissajous(400, 0.05);
        let t = SimTransform {
            rotation: UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7),
            translation: Vector3::new(1.0, -2.0, 0.5),
            scale: 1.0,
        };
        let est = transform_traj(&t.inverse(), &gt);
        let config = EvalConfig {
            align: AlignConfig {
                method: Alignment::Se3,
                align_first_s: None,
            },
            ..EvalConfig::default()
        };
        let report = evaluate(&est, &gt, &config).unwrap();
        assert!(report.ate.position_m.rmse < 1e-9);
        assert!(report.drift.final_error_unaligned_m > 1.0);
    }
}
