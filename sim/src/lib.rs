//! Visual-inertial simulator: the test bed's ground truth.
//!
//! Pipeline: [`config`] (serde TOML) → [`world`] (parry3d-f64 solids) →
//! [`trajectory`] (closed C² position spline + SO(3) B-spline orientation) →
//! [`imu`] (exact rates and specific forces plus Kalibr noise) and
//! [`camera`] (landmarks on surfaces, projection, occlusion, noise) →
//! [`export`] (EuRoC / TUM files). [`Simulation`] wires them; [`faults`]
//! derives faulty copies of the clean streams (the `[faults]` table).
//!
//! # Conventions (shared with the estimator)
//! * Time: integer nanoseconds `t_ns: i64`. IMU sample `k` is at
//!   `k * imu_period_ns`; camera frames at multiples of the camera period
//!   (a multiple of the IMU period), reported at
//!   `t_imu_truth + time_offset_s` (so Kalibr's `timeshift_cam_imu`,
//!   `t_imu = t_cam + shift`, equals `-time_offset_s`).
//! * World frame z-up, gravity `g = [0, 0, -gravity_mps2]`.
//! * `rot_world_from_imu` maps IMU-frame vectors to the world (Hamilton
//!   quaternions, nalgebra); `p_imu_in_world`, `v_imu_in_world`.
//! * Gyro `w_m = w_I + b_g + n_g`; accel
//!   `a_m = R_world_from_imu^T (a_world - g) + b_a + n_a`; with
//!   `[imu.errors]` also scale, misalignment, g-sensitivity, turn-on bias,
//!   Gauss-Markov bias instability, quantization and range
//!   ([`imu_errors`]; the IMU frame is the accelerometer frame).
//! * Cameras: `imu_from_cam` (Kalibr `T_BS`), camera frame z forward,
//!   x right, y down; pixels are raw distorted coordinates.
//! * Randomness: ChaCha8 streams per purpose, see [`config::SeedConfig`].
//!
//! The simulator does not depend on the estimator (nor the reverse).

pub mod camera;
pub mod camera_errors;
pub mod config;
pub mod dynamic;
pub mod error;
pub mod export;
pub mod faults;
pub mod imu;
pub mod imu_errors;
pub mod platform;
pub mod simulation;
pub mod spline;
pub mod trajectory;
pub mod world;

pub use camera::{
    CameraModel, DynamicObservation, FeatureFrame, FeatureMeasurement, Landmark, LandmarkSurface,
    WrongAssociation,
};
pub use camera_errors::CameraErrorsConfig;
pub use config::{
    CameraConfig, ConfigError, DistortionConfig, DistortionModel, FeatureTracks, ImuConfig,
    LayoutKind, OrientationRule, SeedConfig, ShapeConfig, ShapeKind, SimConfig, TrajectoryConfig,
    WorldConfig,
};
pub use dynamic::{DynamicKind, DynamicObjectConfig, DynamicObjects, DynamicsConfig};
pub use error::SimError;
pub use export::{ExportError, write_dataset};
pub use faults::{FaultClass, FaultLog, FaultWindow, FaultsConfig, FaultyStreams, InjectedFault};
pub use imu::{ImuSample, ImuStream, TruthState};
pub use imu_errors::{ImuErrorsConfig, ImuIntrinsicsTruth};
pub use platform::{FlownPath, PlatformConfig, PlatformKind, QuadrotorConfig};
pub use simulation::{PipelineTimings, Simulation, time_pipeline};
pub use trajectory::{RigState, Trajectory};
pub use world::{ObjectShape, RayHit, World, WorldObject};
