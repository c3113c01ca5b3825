//! The estimator's typed errors: rejected inputs ([`InputError`]) and frame
//! failures ([`EstimatorError`]).

use crate::config::ConfigError;
use crate::covariance::CovarianceError;
use crate::propagation::PropagationError;

/// Rejected IMU sample.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum InputError {
    /// NaN or infinity in the sample.
    #[error("non-finite IMU sample at t = {t_ns} ns")]
    NonFinite {
        /// Sample time.
        t_ns: i64,
    },
    /// Timestamp not strictly after the previous sample.
    #[error("IMU timestamp {t_ns} ns is not after the previous {last_ns} ns")]
    NotIncreasing {
        /// Sample time.
        t_ns: i64,
        /// Previous sample time.
        last_ns: i64,
    },
}

/// Estimator failure (the frame is skipped, the state is unchanged unless noted).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EstimatorError {
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Bad calibration.
    #[error("invalid calibration: {0}")]
    Calibration(String),
    /// Bad initial state or covariance.
    #[error("invalid initial state: {0}")]
    InvalidInitialState(String),
    /// A frame arrived before [`crate::Estimator::initialize`].
    #[error("estimator not initialized")]
    NotInitialized,
    /// Frame time (IMU clock) not after the current state.
    #[error("frame at {t_imu_ns} ns (IMU clock) is not after the state at {state_ns} ns")]
    FrameOutOfOrder {
        /// Frame time in the IMU clock.
        t_imu_ns: i64,
        /// State time.
        state_ns: i64,
    },
    /// More cameras in the frame than calibrated.
    #[error("frame has camera index {index}, only {num_cameras} calibrated")]
    CameraIndexOutOfRange {
        /// Offending index.
        index: usize,
        /// Calibrated cameras.
        num_cameras: usize,
    },
    /// Not enough IMU data to reach the frame time.
    #[error(transparent)]
    Propagation(#[from] PropagationError),
    /// The IMU propagation produced a non-finite state, transition or noise
    /// (the frame is skipped; nothing was changed).
    #[error("non-finite IMU propagation to {t_imu_ns} ns")]
    NonFinitePropagation {
        /// Frame time in the IMU clock.
        t_imu_ns: i64,
    },
    /// A stacked measurement Jacobian or residual was not finite (the state
    /// was propagated and cloned, not updated).
    #[error("non-finite measurement Jacobian or residual ({rows} rows)")]
    NonFiniteMeasurement {
        /// Rows of the stacked measurement.
        rows: usize,
    },
    /// The update produced a non-finite correction (the covariance was
    /// updated, the means were not: the state is no longer trustworthy).
    #[error("non-finite state correction")]
    NonFiniteCorrection,
    /// The covariance update failed (the state was propagated and cloned, not
    /// updated), or the covariance lost its health
    /// ([`CovarianceError::Unhealthy`]: the state is no longer trustworthy).
    #[error(transparent)]
    Covariance(#[from] CovarianceError),
}
