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
//! Modules: [`types`] (sensor data, calibration), [`config`] (configuration,
//! variants), [`camera`] (distortion models), [`propagation`] (IMU mean and
//! error transition), [`triangulation`], [`update`] (measurement Jacobians,
//! nullspace projection, compression, χ²), [`retrieval`] (loop-closure
//! database), [`init`] (static initializer), [`estimator`] (the pipeline),
//! [`covariance`] (the only owner of the covariance).

pub mod complexity;
pub mod covariance;

pub mod camera;
pub mod config;
pub mod estimator;
pub mod init;
pub mod propagation;
pub mod retrieval;
pub mod so3;
pub mod triangulation;
pub mod types;
pub mod update;

pub use camera::{CameraError, CameraModel};
pub use config::{
    ConfigError, EstimatorConfig, InitialSigma, KeyframePolicy, LoopClosureConfig,
    TriangulationConfig, UnknownVariant, Variant,
};
pub use covariance::{KeyframeMode, StateVar};
pub use estimator::{
    Estimator, EstimatorError, EstimatorStats, FrameReport, FrameTiming, InputError, KeyframeInfo,
    LoopObsOutcome, LoopObsResult, SkipCounts,
};
pub use init::{InitError, StaticInitConfig, static_initialize};
pub use retrieval::{FeatureIdRetrieval, LoopMatch, LoopRetrieval};
pub use types::{
    Calibration, CameraCalibration, CameraFrame, Distortion, FeatureObservation, ImuMeasurement,
    ImuNoise, ImuState,
};
