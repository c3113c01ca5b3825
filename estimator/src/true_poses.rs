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
//! estimated (triangulated) point; the residual stays at the estimates, as
//! in the real filter. It replaces `first_estimate_jacobians` and
//! `measurement_jacobians` for the measurement rows; propagation's `Φ` is
//! unchanged. A simulator provides the poses (`testbed ... --jacobians-at-truth`);
//! no real run can.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// The true IMU pose at any time of the run.
pub trait TruePoses: Send {
    /// `(R_world_from_imu, IMU position in the world)` at `t_ns` on the IMU
    /// clock (the clones' and keyframes' timestamps).
    fn imu_pose_at(&self, t_ns: i64) -> (UnitQuaternion<f64>, Vector3<f64>);
}

/// The linearization pose of a pose stamped `t_ns`: the true one.
pub(crate) fn linearization_pose(truth: &dyn TruePoses, t_ns: i64) -> (Matrix3<f64>, Vector3<f64>) {
    let (rot, p) = truth.imu_pose_at(t_ns);
    (rot.to_rotation_matrix().into_inner(), p)
}
