//! Schmidt-MSCKF visual-inertial estimator.
//!
//! A multi-state constraint Kalman filter (Mourikis & Roumeliotis 2007) whose
//! state can hold keyframe poses as Schmidt nuisance states (Geneva, Eckenhoff
//! & Huang, "A Linear-Complexity EKF for Visual-Inertial Navigation with Loop
//! Closures", ICRA 2019). The crate knows nothing about the simulator: feed it
//! IMU samples and camera frames of `(feature id, u, v)` in raw pixels.
//!
//! Conventions (written once, used everywhere; see ARCHITECTURE.md):
//! - time is integer nanoseconds (`t_ns: i64`);
//! - `rot_world_from_imu` maps IMU-frame vectors to the world frame; the world
//!   frame is z-up with gravity `g = [0, 0, -9.81]` m/s²;
//! - orientation error is local: `R_true = R_est · Exp(δθ)`; position,
//!   velocity and bias errors are additive (`x_true = x_est + δx`);
//! - IMU error-state layout `[δθ, δp, δv, δb_g, δb_a]` (15), pose layout
//!   `[δθ, δp]` (6) for clones and keyframes.
//!
//! Modules, in the order one image flows through them (ARCHITECTURE.md has
//! the picture):
//! - [`estimator`]: the conductor, [`Estimator::feed_frame`];
//! - `imu_buffer`: IMU samples between images;
//! - [`propagation`]: IMU mean and error transition; [`covariance`]: the only
//!   owner of the covariance (propagation, cloning, update, marginalization,
//!   promotion);
//! - `window`: the means of the IMU state, the calibration, clones and
//!   keyframes, their first estimates, and the one place a correction is
//!   applied; [`calibration`]: which calibration parameters are online
//!   states (layout, prior, how a correction reaches them);
//!   [`imu_intrinsics`]: the IMU's scale, misalignment and g-sensitivity
//!   model that propagation applies when they are online states;
//! - `tracks`: feature-track store, selection and clean-up;
//! - `loop_closure`: loop association over a [`retrieval`] database;
//! - `feature_update`: per track, [`triangulation`], linearization,
//!   nullspace projection and the χ² gate (math in [`update`], camera models
//!   in [`camera`]);
//! - `stacking`: the accepted tracks stacked and compressed into one update;
//! - `keyframe_policy`: which leaving clone becomes a keyframe;
//! - [`report`] and [`error`]: what the caller is told;
//! - [`observability`]: the FEJ check `H·Φ·N ≈ 0` on a record of the
//!   Jacobians the filter used;
//! - [`true_poses`]: the ideal filter's measurement Jacobians, at true poses
//!   the caller supplies (a diagnostic of linearization errors).
//!
//! Also: [`types`] (sensor data, calibration), [`config`] (configuration,
//! variants), [`init`] (static initializer), [`so3`].

pub mod covariance;

pub mod calibration;
pub mod camera;
mod clone_policy;
pub mod config;
pub mod error;
pub mod estimator;
mod feature_update;
mod gemm;
mod imu_buffer;
pub mod imu_intrinsics;
pub mod init;
mod kernels;
mod keyframe_policy;
mod loop_closure;
pub mod observability;
pub mod propagation;
pub mod report;
pub mod retrieval;
pub mod so3;
mod stacking;
#[cfg(test)]
mod test_support;
mod tracks;
pub mod triangulation;
pub mod true_poses;
pub mod types;
pub mod update;
mod window;

pub use calibration::{CalibVar, CalibrationLayout, CalibrationState, OnlineCalibrationConfig};
pub use camera::{CameraError, CameraModel};
pub use config::{
    ConfigError, EstimatorConfig, InitialSigma, KeyframePolicy, LoopClosureConfig,
    MeasurementJacobians, TriangulationConfig, UnknownVariant, Variant,
};
pub use covariance::{KeyframeMode, StateVar, StorageSnapshot};
pub use error::{EstimatorError, InputError};
pub use estimator::Estimator;
pub use imu_intrinsics::ImuIntrinsics;
pub use init::{InitError, StaticInitConfig, static_initialize};
pub use kernels::{
    DenseKernels, instruction_set as dense_kernel_instruction_set, set_dense_kernels,
};
pub use report::{
    EstimatorStats, FrameReport, FrameTiming, KeyframeInfo, LoopObsOutcome, LoopObsResult,
    SkipCounts, TrackOutcome, TrackResult,
};
pub use retrieval::{FeatureIdRetrieval, LoopMatch, LoopRetrieval};
pub use types::{
    Calibration, CameraCalibration, CameraFrame, Distortion, FeatureObservation, ImuMeasurement,
    ImuNoise, ImuState,
};
