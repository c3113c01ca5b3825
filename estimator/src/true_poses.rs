//! Measurement Jacobians at the true poses: the "ideal EKF" of the
//! consistency literature, a diagnostic that needs the truth.
//!
//! Huang, Mourikis and Roumeliotis ("Observability-based rules for
//! designing consistent EKF SLAM estimators", IJRR 29(5), 2010) compare
//! their estimators with an *ideal* EKF whose Jacobians are evaluated at the
//! true states: it has every error the real filter has except the
//! linearization's. A filter that is overconfident while its ideal twin on
//! the same data is not is overconfident *because of where it linearizes*,
//! not because of its noise model, its bookkeeping or its keyframes.
//!
//! With a [`TruePoses`] attached ([`crate::Estimator::with_true_pose_jacobians`]),
//! every observation's `[H_pose H_f]` (and its calibration rows) is
//! evaluated at the true IMU pose of its clone or keyframe, at the
//! estimated (triangulated) point, and propagation's `Φ` at the true states
//! ([`crate::propagation::propagate`]); the residuals, the mean
//! integration and `Q` stay the filter's, as in the real filter. It
//! replaces `first_estimate_jacobians` and `measurement_jacobians`. Both
//! Jacobians at the same (true) states keep the four unobservable
//! directions exactly, as FEJ does at the first estimates. A simulator
//! provides the states (`testbed ... --jacobians-at-truth`); no real run
//! can.
//!
//! When the truth also knows the calibration ([`TruePoses::calibration`])
//! and the filter estimates calibration blocks online, the measurement
//! Jacobians (pose, point and calibration rows) are evaluated with the true
//! values of the blocks it estimates (`true_cameras`): the extrinsics,
//! the intrinsics and distortion. A block the filter does not estimate keeps
//! the filter's value, as a calibration error the filter cannot see is a
//! model error, not a linearization point. The time offset enters the
//! Jacobians only through the pose it is cloned at and the image velocity,
//! which use the filter's motion estimate.

use nalgebra::{Matrix3, Vector3};

use crate::calibration::{CalibVar, CalibrationLayout};
use crate::camera::CameraModel;
use crate::types::{Calibration, ImuState};

/// The true IMU state at any time of the run.
pub trait TruePoses: Send {
    /// Orientation, position, velocity and biases at `t_ns` on the IMU clock
    /// (the clones' and keyframes' timestamps, and the IMU samples').
    fn imu_state_at(&self, t_ns: i64) -> ImuState;

    /// The true calibration (the cameras' extrinsics and intrinsics), when
    /// known; `None` keeps the calibration Jacobians at the filter's
    /// estimate.
    fn calibration(&self) -> Option<&Calibration> {
        None
    }
}

/// The cameras the ideal filter's measurement Jacobians use: each of the
/// filter's `cameras` (its calibration means) with the blocks `layout`
/// estimates replaced by their true values in `truth` (the extrinsics; the
/// intrinsics and distortion). The pixel noise stays the filter's. `None`
/// when nothing is estimated (the filter's cameras then serve) or the truth
/// has no calibration for every camera.
pub(crate) fn true_cameras(
    truth: &dyn TruePoses,
    layout: &CalibrationLayout,
    cameras: &[CameraModel],
) -> Option<Vec<CameraModel>> {
    let cal = truth.calibration()?;
    if layout.is_empty() || cal.cameras.len() < cameras.len() {
        return None;
    }
    let out = cameras
        .iter()
        .zip(&cal.cameras)
        .enumerate()
        .map(|(i, (est, t))| {
            let t = CameraModel::new(t);
            let mut c = est.clone();
            if layout.contains(CalibVar::Extrinsics(i)) {
                c.rot_cam_from_imu = t.rot_cam_from_imu;
                c.p_cam_in_imu = t.p_cam_in_imu;
            }
            if layout.contains(CalibVar::Intrinsics(i)) {
                c.intrinsics = t.intrinsics;
                c.distortion = t.distortion;
            }
            c
        })
        .collect();
    Some(out)
}

/// The linearization pose of a pose stamped `t_ns`: the true one.
pub(crate) fn linearization_pose(truth: &dyn TruePoses, t_ns: i64) -> (Matrix3<f64>, Vector3<f64>) {
    let s = truth.imu_state_at(t_ns);
    (
        s.rot_world_from_imu.to_rotation_matrix().into_inner(),
        s.p_imu_in_world,
    )
}
