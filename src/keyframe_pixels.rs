//! Which pixels a keyframe keeps for loop closures at feature level.
//!
//! When a clone becomes a keyframe, loop retrieval stores what its camera-0
//! image saw; a later loop closure adds those stored pixels as the keyframe's
//! observation of a track. By default ([`KeyframePixels::Reused`], today's
//! behaviour and what a real image gives) they are the very pixels the window
//! already used for that image's features: the same noise then enters the
//! filter twice while the update models it as independent.
//!
//! [`KeyframePixels::Independent`] gives the feature-level camera a keyframe
//! detector of its own: the simulator measures camera 0's visible landmarks a
//! second time with pixel noise from an independent seeded stream
//! ([`sim::Simulation::camera_frames_with_keyframe_draw`]), and
//! [`IndependentKeyframes`] stores those pixels instead, so every measurement
//! the filter sees is an independent draw, exactly as its model assumes. The
//! consistency evidence (`tests/nees_consistency.rs`) uses it; reports can run
//! both side by side (`--keyframe-pixels`).

use std::collections::HashMap;

use estimator::{
    CameraCalibration, FeatureIdRetrieval, FeatureObservation, LoopClosureConfig, LoopMatch,
    LoopRetrieval,
};
use serde::{Deserialize, Serialize};

/// Where a keyframe's stored loop-closure pixels come from (feature level).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum KeyframePixels {
    /// The keyframe image's own pixels, already used by the window's update
    /// (correlated with it, as with a real image). Default: keeps every
    /// existing figure unchanged.
    #[default]
    Reused,
    /// An independent measurement of the same landmarks by the keyframe
    /// detector (its own noise stream): the measurement model the filter assumes.
    Independent,
}

impl KeyframePixels {
    /// The CLI / JSON spelling.
    pub fn id(self) -> &'static str {
        match self {
            Self::Reused => "reused",
            Self::Independent => "independent",
        }
    }
}

/// [`FeatureIdRetrieval`] that stores the keyframe detector's independent
/// pixels for each keyframe instead of the window's own.
pub struct IndependentKeyframes {
    inner: FeatureIdRetrieval,
    /// Keyframe-detector observations by image time in the IMU clock (the
    /// time the estimator gives a keyframe).
    by_time_ns: HashMap<i64, Vec<FeatureObservation>>,
    /// Keyframes whose image the detector had not measured (kept with the
    /// window's pixels; zero when the detector covers every camera-0 image).
    missing: usize,
    /// [`LoopRetrieval::on_keyframe`]'s buffers (for their allocations only).
    seen: std::collections::HashSet<u64>,
    kept: Vec<FeatureObservation>,
}

impl IndependentKeyframes {
    /// Retrieval over `detector` (camera 0's independent draw, camera-clock
    /// times), verified like [`FeatureIdRetrieval`] with `config`.
    pub fn new(
        config: &LoopClosureConfig,
        camera: &CameraCalibration,
        detector: &[sim::FeatureFrame],
    ) -> Self {
        // The estimator stamps an image `t_cam − offset` (its calibrated
        // offset), exactly as here.
        let offset_ns = (camera.time_offset_s * 1e9).round() as i64;
        let by_time_ns = crate::runner::group_frames(detector, 1)
            .into_iter()
            .map(|mut f| (f.t_ns.saturating_sub(offset_ns), f.cameras.swap_remove(0)))
            .collect();
        Self {
            inner: FeatureIdRetrieval::new(
                camera,
                config.min_shared_features,
                config.epipolar_threshold_px,
                config.ransac_iterations,
            ),
            by_time_ns,
            missing: 0,
            seen: Default::default(),
            kept: Vec::new(),
        }
    }

    /// Keyframes stored with the window's pixels because the detector had no
    /// image at their time.
    pub fn missing(&self) -> usize {
        self.missing
    }
}

impl LoopRetrieval for IndependentKeyframes {
    fn on_keyframe(&mut self, keyframe: usize, t_ns: i64, observations: &[FeatureObservation]) {
        match self.by_time_ns.get(&t_ns) {
            Some(detected) => {
                // The same features the keyframe image saw, independently measured.
                self.seen.clear();
                self.seen.extend(observations.iter().map(|o| o.id));
                self.kept.clear();
                let seen = &self.seen;
                self.kept
                    .extend(detected.iter().filter(|o| seen.contains(&o.id)).copied());
                self.inner.on_keyframe(keyframe, t_ns, &self.kept);
            }
            None => {
                self.missing += 1;
                self.inner.on_keyframe(keyframe, t_ns, observations);
            }
        }
    }

    fn query(
        &mut self,
        t_ns: i64,
        observations: &[FeatureObservation],
        candidates_ok: &dyn Fn(usize) -> bool,
    ) -> Option<LoopMatch> {
        self.inner.query(t_ns, observations, candidates_ok)
    }

    fn query_into(
        &mut self,
        t_ns: i64,
        observations: &[FeatureObservation],
        candidates_ok: &dyn Fn(usize) -> bool,
        out: &mut LoopMatch,
    ) -> bool {
        self.inner
            .query_into(t_ns, observations, candidates_ok, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner;
    use crate::scenario::Scenario;

    #[test]
    fn detector_sees_the_same_features_with_independent_noise() {
        let sc = Scenario::builtin();
        let data = runner::simulate(&sc, 0).expect("simulate");
        assert_eq!(data.keyframe_detector.len(), data.frames.len());
        let sigma = sc.cameras[0].pixel_noise_px;
        let (mut n, mut sum_sq) = (0usize, 0.0);
        for (frame, det) in data.frames.iter().zip(&data.keyframe_detector) {
            assert_eq!(frame.t_ns, det.t_ns);
            let cam0 = &frame.cameras[0];
            assert_eq!(cam0.len(), det.features.len());
            for (a, b) in cam0.iter().zip(&det.features) {
                assert_eq!(a.id, b.landmark_id);
                sum_sq += (a.uv - b.uv).norm_squared();
                n += 2;
            }
        }
        // The difference of two independent draws has variance 2σ² per axis;
        // identical pixels (the reused case) would give 0.
        let var = sum_sq / n as f64;
        assert!(
            (var / (2.0 * sigma * sigma) - 1.0).abs() < 0.05,
            "difference variance {var} vs 2σ² = {}",
            2.0 * sigma * sigma
        );
    }

    #[test]
    fn stored_pixels_are_the_detectors() {
        let sc = Scenario::builtin();
        let data = runner::simulate(&sc, 0).expect("simulate");
        let calib = runner::calibration_from_scenario(&sc);
        let mut r = IndependentKeyframes::new(
            &sc.estimator.loop_closure,
            &calib.cameras[0],
            &data.keyframe_detector,
        );
        let offset_ns = (calib.cameras[0].time_offset_s * 1e9).round() as i64;
        let frame = &data.frames[40];
        let t_imu = frame.t_ns - offset_ns;
        r.on_keyframe(0, t_imu, &frame.cameras[0]);
        assert_eq!(r.missing(), 0);
        // Querying with the window's pixels matches the keyframe, and the
        // returned keyframe pixels are the detector's, not the window's.
        let later = &data.frames[50];
        let m = r
            .query(later.t_ns - offset_ns, &later.cameras[0], &|_| true)
            .expect("a keyframe matches an image half a second later");
        let det = &data.keyframe_detector[40];
        for (id, uv) in &m.pairs {
            let d = det
                .features
                .iter()
                .find(|f| f.landmark_id == *id)
                .expect("detected");
            assert_eq!(*uv, d.uv);
            let own = frame.cameras[0].iter().find(|o| o.id == *id).expect("seen");
            assert_ne!(*uv, own.uv);
        }
        r.on_keyframe(1, t_imu + 7, &frame.cameras[0]);
        assert_eq!(r.missing(), 1);
    }
}
