//! What the estimator tells its caller: counters ([`EstimatorStats`],
//! [`SkipCounts`]), one [`FrameReport`] per image with its [`FrameTiming`],
//! the fate of each loop-closure observation ([`LoopObsOutcome`]) and the
//! keyframe poses ([`KeyframeInfo`]).

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Counted skips, by reason.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SkipCounts {
    /// IMU samples with NaN/inf.
    pub imu_non_finite: u64,
    /// IMU samples with non-increasing timestamps.
    pub imu_not_increasing: u64,
    /// IMU gaps longer than `max_imu_gap_s` that were bridged.
    pub imu_gaps: u64,
    /// Frames before initialization.
    pub frames_not_initialized: u64,
    /// Frames not after the state time.
    pub frames_out_of_order: u64,
    /// Frames with a camera index out of range.
    pub frames_bad_camera: u64,
    /// Frames without IMU data up to their time.
    pub frames_no_imu: u64,
    /// Observations dropped because their id repeated within one image.
    pub duplicate_feature_ids: u64,
    /// Observations with non-finite pixels or failed undistortion.
    pub invalid_observations: u64,
    /// Updates rejected because they produced non-finite values or failed.
    pub rejected_updates: u64,
    /// Of `imu_not_increasing`, the samples whose stamp repeated the
    /// previous one exactly (duplicates); the rest arrived out of order.
    #[serde(default)]
    pub imu_repeated_stamp: u64,
}

/// Running counters.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EstimatorStats {
    /// Frames processed (propagated and cloned).
    pub frames: u64,
    /// Covariance updates performed.
    pub updates: u64,
    /// Feature tracks used in updates.
    pub features_used: u64,
    /// Tracks rejected by the χ² gate.
    pub chi2_rejected: u64,
    /// Tracks whose triangulation failed.
    pub triangulation_failed: u64,
    /// Tracks dropped because their point's depth was too uncertain
    /// (`triangulation.max_depth_sigma_ratio`).
    #[serde(default)]
    pub depth_uncertain: u64,
    /// Loop-closure matches that attached at least one keyframe observation.
    pub loop_closures_accepted: u64,
    /// Keyframe observations attached to tracks.
    pub keyframe_obs_attached: u64,
    /// Keyframe observations that entered an accepted update.
    pub keyframe_obs_used: u64,
    /// Keyframe observations dropped by the pixel-residual sanity check.
    pub keyframe_obs_rejected: u64,
    /// Keyframes created.
    pub keyframes: u64,
    /// Clones marginalized from the middle of the window for too little
    /// parallax (`window_min_parallax_px`).
    #[serde(default)]
    pub clones_dropped: u64,
    /// Skipped inputs by reason.
    pub skipped: SkipCounts,
}

/// Wall-clock cost of one frame (ms).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameTiming {
    /// Mean and covariance propagation, cloning.
    pub propagation_ms: f64,
    /// Triangulation, linearization, gating and the covariance update.
    pub update_ms: f64,
    /// Marginalization / keyframe promotion.
    pub keyframe_ms: f64,
    /// Loop-closure query and association.
    pub loop_ms: f64,
    /// Whole frame.
    pub total_ms: f64,
}

/// What happened in one frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameReport {
    /// Frame time in the IMU clock (ns).
    pub t_ns: i64,
    /// Timing.
    pub timing: FrameTiming,
    /// Tracks used in this frame's update.
    pub features_used: usize,
    /// Tracks rejected by the χ² gate.
    pub chi2_rejected: usize,
    /// Measurement rows of the (compressed) update.
    pub update_rows: usize,
    /// Keyframe matched by the loop query this frame.
    pub loop_keyframe: Option<usize>,
    /// Keyframe observations that entered this frame's update.
    pub loop_observations_used: usize,
    /// Keyframes in the state after the frame.
    pub num_keyframes: usize,
    /// Clones in the window after the frame.
    pub num_clones: usize,
    /// Longest IMU gap bridged while propagating (s).
    pub max_imu_gap_s: f64,
}

/// What the update did with a track it evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TrackResult {
    /// Passed the χ² gate and entered the update.
    Used,
    /// Failed the χ² gate.
    Chi2,
    /// Dropped before the χ² gate: too few observations in the window,
    /// triangulation, the depth gate.
    NotUsed,
}

/// One track the frame's update evaluated ([`crate::Estimator::track_outcomes`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrackOutcome {
    /// Track (feature) id.
    pub track_id: u64,
    /// Observations it was evaluated with (in the window, all cameras).
    pub observations: usize,
    /// What became of it.
    pub result: TrackResult,
}

/// What the update did with a keyframe (loop-closure) observation attached to a track.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum LoopObsResult {
    /// Passed both gates; the track's update used it.
    Used,
    /// Dropped before the update: the keyframe pixel was farther than
    /// `loop_closure.max_pixel_residual` from the point triangulated from the window.
    PixelGate,
    /// The track, keyframe observation included, failed the χ² test and was not used.
    Chi2,
    /// The track was not used for another reason (triangulation failed, too few
    /// observations, reprojection too large).
    NotUsed,
}

/// One keyframe observation's fate (see [`LoopObsResult`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopObsOutcome {
    /// Track (feature) id.
    pub track_id: u64,
    /// Keyframe index.
    pub keyframe: usize,
    /// Raw pixel of the observation in the keyframe image.
    pub keyframe_uv: [f64; 2],
    /// The outcome.
    pub result: LoopObsResult,
}

/// A keyframe, for plots.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct KeyframeInfo {
    /// Keyframe index.
    pub index: usize,
    /// IMU-clock time (ns).
    pub t_ns: i64,
    /// Orientation estimate.
    pub rot_world_from_imu: UnitQuaternion<f64>,
    /// Position estimate (m).
    pub p_imu_in_world: Vector3<f64>,
}
