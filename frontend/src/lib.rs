//! Visual front end of the Schmidt-MSCKF (paper §IV-B.2) on real (or rendered) images,
//! through OpenCV 4.6: KLT tracking with stable ids, and an ORB bag-of-words keyframe
//! database that finds loop closures and matches them to the active tracks.
//!
//! | module | what |
//! |---|---|
//! | [`tracker`] | FAST on a grid, pyramidal LK, forward-backward + F-RANSAC, stereo LK |
//! | [`features`] | grid FAST, upright ORB at given points, Hamming distance |
//! | [`geometry`] | undistortion to ideal pinhole pixels, F-RANSAC, stereo epipolar test |
//! | [`vocabulary`] | DBoW2-style hierarchical k-medians vocabulary, tf-idf, L1 score, file format |
//! | [`database`] | [`KeyframeDatabase`]: the image-based [`estimator::LoopRetrieval`] |
//! | [`front_end`] | [`FrontEnd`]: tracker + the image history the database reads |
//!
//! Output is the estimator's own [`estimator::CameraFrame`] (raw distorted pixels,
//! ids stable along a track); the crate knows nothing of the simulator or renderer.
//! Times: the tracker takes camera-clock stamps; the database, like the estimator's
//! retrieval interface, IMU-clock times (`t_imu = t_cam − time_offset_s` of camera 0).
//!
//! System packages: `libopencv-dev clang libclang-dev` (Debian 12: OpenCV 4.6).
#![deny(missing_docs)]

pub mod database;
pub mod error;
pub mod features;
pub mod front_end;
pub mod geometry;
pub mod image;
mod store;
pub mod tracker;
pub mod vocabulary;

pub use database::{DatabaseConfig, KeyframeDatabase};
pub use error::FrontendError;
pub use features::{Descriptor, DetectorConfig};
pub use front_end::{FrontEnd, FrontEndConfig};
pub use image::GrayImage;
pub use store::{DatabaseHandle, DatabaseStats, KeyframeRecord, LoopEvent, TIME_TOLERANCE_NS};
pub use tracker::{Tracker, TrackerConfig, TrackerStats};
pub use vocabulary::{DEFAULT_VOCABULARY_PATH, Vocabulary};

/// Limit OpenCV's worker threads (1 = the single-core figures of the benchmarks);
/// returns the previous count.
///
/// # Errors
/// OpenCV failures.
pub fn set_opencv_threads(n: i32) -> Result<i32, FrontendError> {
    let before = opencv::core::get_num_threads()?;
    opencv::core::set_num_threads(n)?;
    Ok(before)
}

#[cfg(test)]
mod send_check {
    fn is_send<T: Send>() {}
    #[test]
    fn database_is_send() {
        is_send::<super::KeyframeDatabase>();
    }
}
