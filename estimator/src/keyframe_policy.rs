//! Which clones leaving the window become keyframes (the rest are
//! marginalized).
//!
//! - [`KeyframePolicy::Interval`]: one every `keyframe_interval_s` of IMU time.
//! - [`KeyframePolicy::Parallax`]: when the clone's camera-0 features moved by
//!   at least `keyframe_min_parallax_px` on average against the last keyframe,
//!   or fewer than `keyframe_min_tracked_ratio` of the keyframe's features are
//!   still seen, or none is.
//!
//! The first leaving clone of a keyframe variant always becomes a keyframe;
//! `msckf` never keeps one.

use std::collections::HashMap;

use nalgebra::Vector2;

use crate::config::{EstimatorConfig, KeyframePolicy};
use crate::window::PoseState;

/// Whether `clone` becomes a keyframe, given the newest keyframe `last`.
pub(crate) fn should_promote(
    config: &EstimatorConfig,
    uses_keyframes: bool,
    last: Option<&PoseState>,
    clone: &PoseState,
) -> bool {
    if !uses_keyframes {
        return false;
    }
    let Some(last) = last else {
        return true;
    };
    match config.keyframe_policy {
        KeyframePolicy::Interval => {
            (clone.t_ns - last.t_ns) as f64 * 1e-9 >= config.keyframe_interval_s - 1e-6
        }
        KeyframePolicy::Parallax => {
            let prev: HashMap<u64, Vector2<f64>> =
                last.cam0_obs.iter().map(|o| (o.id, o.uv)).collect();
            let mut n = 0usize;
            let mut sum = 0.0;
            for o in &clone.cam0_obs {
                if let Some(uv) = prev.get(&o.id) {
                    n += 1;
                    sum += (o.uv - uv).norm();
                }
            }
            let ratio = if prev.is_empty() {
                0.0
            } else {
                n as f64 / prev.len() as f64
            };
            n == 0
                || sum / n as f64 >= config.keyframe_min_parallax_px
                || ratio < config.keyframe_min_tracked_ratio
        }
    }
}
