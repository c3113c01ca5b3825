//! Absolute trajectory error and final drift.
//!
//! After fitting `T = world_gt_from_world_est = (s, R, t)` (see `align`):
//!
//! * position error `eᵢ = ‖p_gt,i − (s·R·p_est,i + t)‖` (m) — exactly evo's APE
//!   "translation part" (`‖trans(T_gt⁻¹·T_est,aligned)‖` has the same norm), so
//!   the RMSE equals `evo_ape tum gt est -a` when the alignment is
//!   [`Alignment::Se3`] on the same pairs;
//! * orientation error `∠(R_gtᵀ · R·R_est)` (deg), the angle of the relative
//!   rotation (evo's `angle_deg`, ov_eval's `‖log(R_estᵀ R_gt)‖`).
//!
//! Drift: final position error (aligned and unaligned) over the ground-truth
//! path length `Σ‖p_gt,i+1 − p_gt,i‖` of the associated samples.

use serde::{Deserialize, Serialize};

use super::align::{AlignConfig, Alignment, SimTransform, align};
use super::assoc::Matched;
use super::error::{MetricsError, Result};
use super::stats::ErrorStats;

/// Error of one associated sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AteSampleError {
    /// Timestamp of the estimate sample (ns).
    pub t_ns: i64,
    /// Position error after alignment (m).
    pub position_m: f64,
    /// Orientation error after alignment (deg).
    pub orientation_deg: f64,
}

/// Absolute trajectory error of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AteResult {
    /// Alignment method used.
    pub alignment: Alignment,
    /// Fitting window used (s), `None` = whole run.
    pub align_first_s: Option<f64>,
    /// The transform `world_gt_from_world_est` applied to the estimate.
    pub transform: SimTransform,
    /// Position error statistics (m).
    pub position_m: ErrorStats,
    /// Orientation error statistics (deg).
    pub orientation_deg: ErrorStats,
    /// Per-sample errors (not serialised: summaries stay small).
    #[serde(skip)]
    pub samples: Vec<AteSampleError>,
}

/// Final drift of one run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DriftResult {
    /// Ground-truth path length over the associated samples (m).
    pub distance_travelled_m: f64,
    /// Final position error after alignment (m).
    pub final_error_aligned_m: f64,
    /// Final position error without alignment (m).
    pub final_error_unaligned_m: f64,
    /// `100 · final_error_aligned_m / distance_travelled_m`; `None` if no motion.
    pub drift_aligned_pct: Option<f64>,
    /// `100 · final_error_unaligned_m / distance_travelled_m`; `None` if no motion.
    pub drift_unaligned_pct: Option<f64>,
}

/// Aligns per `config` and computes the ATE.
pub fn ate(matched: &Matched, config: &AlignConfig) -> Result<AteResult> {
    let transform = align(matched, config)?;
    ate_with_transform(matched, &transform, config)
}

/// ATE with a given transform (`config` is only recorded in the result).
pub fn ate_with_transform(
    matched: &Matched,
    transform: &SimTransform,
    config: &AlignConfig,
) -> Result<AteResult> {
    let samples: Vec<AteSampleError> = matched
        .est
        .iter()
        .zip(&matched.gt)
        .map(|(est, gt)| {
            let aligned = transform.apply_pose(est);
            AteSampleError {
                t_ns: est.t_ns,
                position_m: (gt.p_imu_in_world - aligned.p_imu_in_world).norm(),
                orientation_deg: (gt.rot_world_from_imu.inverse() * aligned.rot_world_from_imu)
                    .angle()
                    .to_degrees(),
            }
        })
        .collect();
    let stats = |f: fn(&AteSampleError) -> f64| {
        let values: Vec<f64> = samples.iter().map(f).collect();
        ErrorStats::from_values(&values).ok_or(MetricsError::TooFewSamples {
            what: "ATE (finite errors)",
            found: 0,
            min: 1,
        })
    };
    Ok(AteResult {
        alignment: config.method,
        align_first_s: config.align_first_s,
        transform: *transform,
        position_m: stats(|s| s.position_m)?,
        orientation_deg: stats(|s| s.orientation_deg)?,
        samples,
    })
}

/// Cumulative ground-truth path length at each associated sample (m).
pub(crate) fn accumulated_distance(matched: &Matched) -> Vec<f64> {
    let mut acc = Vec::with_capacity(matched.len());
    let mut total = 0.0;
    for (k, s) in matched.gt.iter().enumerate() {
        if k > 0 {
            total += (s.p_imu_in_world - matched.gt[k - 1].p_imu_in_world).norm();
        }
        acc.push(total);
    }
    acc
}

/// Final drift of the run (last associated pair).
pub fn drift(matched: &Matched, transform: &SimTransform) -> Result<DriftResult> {
    let (Some(est), Some(gt)) = (matched.est.last(), matched.gt.last()) else {
        return Err(MetricsError::TooFewSamples {
            what: "drift",
            found: 0,
            min: 1,
        });
    };
    let distance = accumulated_distance(matched).last().copied().unwrap_or(0.0);
    let aligned = (gt.p_imu_in_world - transform.apply_point(&est.p_imu_in_world)).norm();
    let unaligned = (gt.p_imu_in_world - est.p_imu_in_world).norm();
    let pct = |e: f64| (distance > 0.0).then(|| 100.0 * e / distance);
    Ok(DriftResult {
        distance_travelled_m: distance,
        final_error_aligned_m: aligned,
        final_error_unaligned_m: unaligned,
        drift_aligned_pct: pct(aligned),
        drift_unaligned_pct: pct(unaligned),
    })
}

#[cfg(test)]
mod tests {
    use super::super::testutil::{lissajous, straight_line};
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::{UnitQuaternion, Vector3};

    const NONE: AlignConfig = AlignConfig {
        method: Alignment::None,
        align_first_s: None,
    };
    const SE3: AlignConfig = AlignConfig {
        method: Alignment::Se3,
        align_first_s: None,
    };

    #[test]
    fn ate_of_trajectory_against_itself_is_zero() {
        let gt = lissajous(300, 0.1);
        let m = Matched::new(gt.clone(), gt).unwrap();
        for cfg in [NONE, SE3, AlignConfig::default()] {
            let r = ate(&m, &cfg).unwrap();
            assert!(r.position_m.rmse < 1e-9, "{cfg:?}: {}", r.position_m.rmse);
            assert!(r.orientation_deg.max < 1e-6, "{cfg:?}");
        }
    }

    #[test]
    fn constant_offset_is_the_offset_unaligned_and_zero_aligned() {
        let gt = lissajous(300, 0.1);
        let offset = Vector3::new(0.3, -0.4, 1.2);
        let tilt = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.05);
        let est: Vec<_> = gt
            .iter()
            .map(|s| {
                let mut e = *s;
                e.p_imu_in_world += offset;
                e.rot_world_from_imu = tilt * e.rot_world_from_imu;
                e
            })
            .collect();
        let m = Matched::new(est, gt).unwrap();
        let r = ate(&m, &NONE).unwrap();
        assert_relative_eq!(r.position_m.rmse, offset.norm(), epsilon = 1e-12);
        assert_relative_eq!(r.position_m.min, offset.norm(), epsilon = 1e-12);
        assert_relative_eq!(r.orientation_deg.mean, 0.05f64.to_degrees(), epsilon = 1e-9);
        let d = drift(&m, &r.transform).unwrap();
        assert_relative_eq!(d.final_error_unaligned_m, offset.norm(), epsilon = 1e-12);
        // Translation-only offset: Se3 removes it entirely.
        let m2 = Matched::new(
            m.gt.iter()
                .map(|s| {
                    let mut e = *s;
                    e.p_imu_in_world += offset;
                    e
                })
                .collect(),
            m.gt.clone(),
        )
        .unwrap();
        let r2 = ate(&m2, &SE3).unwrap();
        assert!(r2.position_m.rmse < 1e-9);
        assert!(r2.orientation_deg.max < 1e-6);
        let d2 = drift(&m2, &r2.transform).unwrap();
        assert!(d2.final_error_aligned_m < 1e-9);
        assert_relative_eq!(d2.final_error_unaligned_m, offset.norm(), epsilon = 1e-12);
    }

    #[test]
    fn drift_percent_of_distance() {
        // 100 m straight line; estimate ends 2 m ahead: 2 % drift.
        let gt = straight_line(101, 1.0, 1.0);
        let est: Vec<_> = gt
            .iter()
            .map(|s| {
                let mut e = *s;
                e.p_imu_in_world.x *= 1.02;
                e
            })
            .collect();
        let m = Matched::new(est, gt).unwrap();
        let d = drift(&m, &SimTransform::identity()).unwrap();
        assert_relative_eq!(d.distance_travelled_m, 100.0, epsilon = 1e-9);
        assert_relative_eq!(d.drift_unaligned_pct.unwrap(), 2.0, epsilon = 1e-9);
        let still = Matched::new(vec![m.gt[0]; 1], vec![m.gt[0]; 1]).unwrap();
        assert_eq!(
            drift(&still, &SimTransform::identity())
                .unwrap()
                .drift_aligned_pct,
            None
        );
        assert!(matches!(
            drift(&Matched::default(), &SimTransform::identity()),
            Err(MetricsError::TooFewSamples { .. })
        ));
    }
}
