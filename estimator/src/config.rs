//! Estimator configuration (maps 1:1 onto a scenario's `[estimator]` table)
//! and the filter variant.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

use crate::calibration::OnlineCalibrationConfig;
use crate::covariance::KeyframeMode;

/// A configuration field failed validation.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("invalid estimator config `{field}`: {message}")]
pub struct ConfigError {
    /// Dotted path of the offending field, e.g. `triangulation.min_depth_m`.
    pub field: String,
    /// What is wrong with it.
    pub message: String,
}

fn err(field: &str, message: impl Into<String>) -> ConfigError {
    ConfigError {
        field: field.to_string(),
        message: message.into(),
    }
}

fn positive(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(err(field, format!("must be finite and > 0, got {v}")))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(err(field, format!("must be finite and ≥ 0, got {v}")))
    }
}

/// When the oldest clone is promoted to a keyframe instead of marginalized.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KeyframePolicy {
    /// Every `keyframe_interval_s` (the paper's proof-of-concept policy, §IV-B.2).
    #[default]
    Interval,
    /// When the mean raw-pixel parallax of shared features to the last keyframe
    /// reaches `keyframe_min_parallax_px`, or the fraction of the last
    /// keyframe's features still seen drops below `keyframe_min_tracked_ratio`.
    Parallax,
}

/// Where the measurement Jacobians are evaluated when
/// `first_estimate_jacobians` is on (propagation's `Φ` is at the first
/// estimates either way).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MeasurementJacobians {
    /// At each pose's first estimate (Huang, Mourikis and Roumeliotis'
    /// FEJ, as in OpenVINS): the four unobservable directions stay exactly
    /// unobservable, but each Jacobian is off by however far its pose moved
    /// since it was cloned, which matters with a noisy IMU (a phone-grade
    /// one moves a clone ~1 cm before it leaves the window).
    #[default]
    FirstEstimate,
    /// At the current estimates, then changed as little as possible
    /// (Frobenius norm, per observation) so that `[H_pose H_f]` annihilates
    /// the four unobservable directions built from the first estimates: the
    /// observability-constrained Jacobian of Hesch, Kottas, Bowman and
    /// Roumeliotis (IEEE T-RO 30(1), 2014), kept on the nullspace that the
    /// first-estimate `Φ` propagates. The nullspace stays exact and the
    /// Jacobian is the best estimate's up to a change of the order of the
    /// poses' movement since cloning.
    ObservabilityConstrained,
}

/// Triangulation settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TriangulationConfig {
    /// Minimum accepted depth in every observing camera (m); OpenVINS uses 0.25.
    pub min_depth_m: f64,
    /// Maximum accepted depth in the anchor camera (m); OpenVINS uses 60.
    pub max_depth_m: f64,
    /// Maximum condition number of the 3×3 linear triangulation system; OpenVINS
    /// uses 10 000 (larger means a too-short baseline).
    pub max_condition: f64,
    /// Gauss-Newton iterations on the anchored inverse depth (OpenVINS: up to 20).
    pub gauss_newton_iterations: usize,
    /// Gauss-Newton iterations that then refine the point on the raw
    /// (distorted) pixel residuals, each whitened by its camera's pixel
    /// noise: the maximum-likelihood point under the update's own
    /// measurement model ([`crate::triangulation`], step 3). The
    /// normalized-coordinate refinement above weighs every observation
    /// alike, which across a distorted image (or between cameras of
    /// different focal length) is not the pixel metric; with the
    /// intrinsics estimated online that mismatch biases the focal lengths
    /// (`reports/online_calibration/README.md`). Default 0 (off: OpenVINS'
    /// behaviour, and the figures of scenarios that predate it).
    pub pixel_gauss_newton_iterations: usize,
    /// Reject the feature if its RMS reprojection error after refinement
    /// exceeds this many pixels (assuming ~1 px noise; chosen as 3σ-ish).
    pub max_rms_reprojection_px: f64,
    /// Largest relative depth uncertainty `σ_depth / depth` of a triangulated
    /// point, counting the pixel noise **and the clones' pose uncertainty**
    /// (`P`), above which the track is dropped: the update linearizes at the
    /// triangulated point, which is only valid when that point is known to a
    /// small fraction of its depth. The condition-number gate sees only the
    /// baseline the estimate believes in; with poorly known relative poses
    /// (e.g. velocity drifting while hovering on the IMU alone) the real
    /// baseline, and so the depth, can be off by more than 100 %. Default
    /// unset (off, OpenVINS' behaviour).
    pub max_depth_sigma_ratio: Option<f64>,
}

impl Default for TriangulationConfig {
    fn default() -> Self {
        Self {
            min_depth_m: 0.25,
            max_depth_m: 60.0,
            max_condition: 10_000.0,
            gauss_newton_iterations: 10,
            pixel_gauss_newton_iterations: 0,
            max_rms_reprojection_px: 5.0,
            max_depth_sigma_ratio: None,
        }
    }
}

/// Loop-closure settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopClosureConfig {
    /// Query the keyframe database each image (ignored by the `msckf` variant).
    pub enabled: bool,
    /// Minimum shared (and geometrically verified) features for a match; the
    /// paper's DBoW2 pipeline uses a similar small count (~20 inliers).
    pub min_shared_features: usize,
    /// Keyframes younger than this (s) are not loop candidates (the paper
    /// implicitly excludes recent history; 10 s ≈ a few keyframes at 2 s).
    pub exclude_recent_s: f64,
    /// Largest reprojection error (px) of a keyframe observation against the
    /// feature triangulated from the window; larger → the match is dropped.
    /// Generous because the estimate has drifted by the time a loop is seen.
    pub max_pixel_residual: f64,
    /// Epipolar (Sampson) inlier threshold of the geometric check (px).
    pub epipolar_threshold_px: f64,
    /// RANSAC iterations of the 8-point geometric check.
    pub ransac_iterations: usize,
}

impl Default for LoopClosureConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            min_shared_features: 20,
            exclude_recent_s: 10.0,
            max_pixel_residual: 40.0,
            epipolar_threshold_px: 2.0,
            ransac_iterations: 64,
        }
    }
}

/// Initial standard deviations of the IMU state (diagonal prior).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialSigma {
    /// Orientation (rad, per axis); 1e-3 ≈ a good static alignment.
    pub orientation_rad: f64,
    /// Position (m, per axis).
    pub position_m: f64,
    /// Velocity (m/s, per axis).
    pub velocity_mps: f64,
    /// Gyroscope bias (rad/s, per axis).
    pub gyro_bias: f64,
    /// Accelerometer bias (m/s², per axis).
    pub accel_bias: f64,
}

impl Default for InitialSigma {
    fn default() -> Self {
        Self {
            orientation_rad: 1e-3,
            position_m: 1e-3,
            velocity_mps: 1e-2,
            gyro_bias: 1e-3,
            accel_bias: 1e-2,
        }
    }
}

/// Estimator configuration; every field has a default (`impl Default`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Maximum number of clones in the sliding window (OpenVINS default 11).
    pub window_size: usize,
    /// Keyframe spacing for the `interval` policy (s); the paper's fixed interval.
    pub keyframe_interval_s: f64,
    /// Which keyframe policy decides promotion of the oldest clone.
    pub keyframe_policy: KeyframePolicy,
    /// Parallax threshold of the `parallax` policy (px); VINS-Mono uses 10.
    pub keyframe_min_parallax_px: f64,
    /// Tracked-ratio threshold of the `parallax` policy (fraction of the last
    /// keyframe's features still seen); 0.5 is a common choice.
    pub keyframe_min_tracked_ratio: f64,
    /// Keep a clone in the window only when its camera-0 features moved at
    /// least this many pixels on average against the clone before it, the
    /// rotation between them compensated (VINS-Mono's keyframe rule applied
    /// to the window; see `clone_policy`); a clone that adds less is
    /// marginalized after the next image's update. Unset (default): every
    /// image's clone stays, as in OpenVINS. For slowly translating cameras
    /// (hovering), where a window of consecutive images has no baseline.
    pub window_min_parallax_px: Option<f64>,
    /// With `window_min_parallax_px`: a clone this long (s) after the one
    /// before it is kept whatever its parallax, so the window never spans
    /// more than `window_size` times this.
    pub window_max_clone_interval_s: f64,
    /// Maximum feature tracks per update; the longest are kept (OpenVINS ~ 100-150).
    pub max_features_per_update: usize,
    /// Multiplier on the χ² threshold (OpenVINS default 1.0 for MSCKF features).
    pub chi2_multiplier: f64,
    /// Probability of the per-feature χ² gate (OpenVINS uses 0.95).
    pub chi2_probability: f64,
    /// Evaluate Jacobians at first estimates (FEJ, Huang et al.); see the
    /// crate docs for exactly which quantities are first-estimated.
    pub first_estimate_jacobians: bool,
    /// Where the measurement Jacobians are evaluated under FEJ (see
    /// [`MeasurementJacobians`]); `first_estimate` (OpenVINS) by default.
    pub measurement_jacobians: MeasurementJacobians,
    /// Triangulation settings.
    pub triangulation: TriangulationConfig,
    /// Loop-closure settings.
    pub loop_closure: LoopClosureConfig,
    /// Initial IMU standard deviations (used by [`crate::Estimator::initial_covariance`]).
    pub initial_sigma: InitialSigma,
    /// Longest gap between consecutive IMU samples that is bridged silently (s);
    /// longer gaps are still integrated but counted in the stats. 0.05 s ≈ 10
    /// missed samples at 200 Hz.
    pub max_imu_gap_s: f64,
    /// Online calibration (extrinsics, time offset, intrinsics as filter
    /// states); everything off by default.
    pub calibration: OnlineCalibrationConfig,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            window_size: 11,
            keyframe_interval_s: 2.0,
            keyframe_policy: KeyframePolicy::Interval,
            keyframe_min_parallax_px: 10.0,
            keyframe_min_tracked_ratio: 0.5,
            window_min_parallax_px: None,
            window_max_clone_interval_s: 0.5,
            max_features_per_update: 120,
            chi2_multiplier: 1.0,
            chi2_probability: 0.95,
            first_estimate_jacobians: true,
            measurement_jacobians: MeasurementJacobians::FirstEstimate,
            triangulation: TriangulationConfig::default(),
            loop_closure: LoopClosureConfig::default(),
            initial_sigma: InitialSigma::default(),
            max_imu_gap_s: 0.05,
            calibration: OnlineCalibrationConfig::default(),
        }
    }
}

impl EstimatorConfig {
    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.window_size < 2 {
            return Err(err("window_size", "must be ≥ 2"));
        }
        positive("keyframe_interval_s", self.keyframe_interval_s)?;
        non_negative("keyframe_min_parallax_px", self.keyframe_min_parallax_px)?;
        if !(0.0..=1.0).contains(&self.keyframe_min_tracked_ratio) {
            return Err(err("keyframe_min_tracked_ratio", "must be in [0, 1]"));
        }
        if let Some(px) = self.window_min_parallax_px {
            positive("window_min_parallax_px", px)?;
        }
        positive(
            "window_max_clone_interval_s",
            self.window_max_clone_interval_s,
        )?;
        if self.max_features_per_update == 0 {
            return Err(err("max_features_per_update", "must be ≥ 1"));
        }
        positive("chi2_multiplier", self.chi2_multiplier)?;
        if !(self.chi2_probability > 0.0 && self.chi2_probability < 1.0) {
            return Err(err("chi2_probability", "must be in (0, 1)"));
        }
        if self.measurement_jacobians == MeasurementJacobians::ObservabilityConstrained
            && !self.first_estimate_jacobians
        {
            return Err(err(
                "measurement_jacobians",
                "observability_constrained needs first_estimate_jacobians = true (its nullspace is the one the first-estimate Φ propagates)",
            ));
        }
        let t = &self.triangulation;
        positive("triangulation.min_depth_m", t.min_depth_m)?;
        positive("triangulation.max_depth_m", t.max_depth_m)?;
        if t.max_depth_m <= t.min_depth_m {
            return Err(err("triangulation.max_depth_m", "must exceed min_depth_m"));
        }
        positive("triangulation.max_condition", t.max_condition)?;
        if let Some(r) = t.max_depth_sigma_ratio {
            positive("triangulation.max_depth_sigma_ratio", r)?;
        }
        positive(
            "triangulation.max_rms_reprojection_px",
            t.max_rms_reprojection_px,
        )?;
        let l = &self.loop_closure;
        if l.min_shared_features < 8 {
            return Err(err(
                "loop_closure.min_shared_features",
                "must be ≥ 8 (8-point check)",
            ));
        }
        non_negative("loop_closure.exclude_recent_s", l.exclude_recent_s)?;
        positive("loop_closure.max_pixel_residual", l.max_pixel_residual)?;
        positive(
            "loop_closure.epipolar_threshold_px",
            l.epipolar_threshold_px,
        )?;
        if l.ransac_iterations == 0 {
            return Err(err("loop_closure.ransac_iterations", "must be ≥ 1"));
        }
        let s = &self.initial_sigma;
        positive("initial_sigma.orientation_rad", s.orientation_rad)?;
        positive("initial_sigma.position_m", s.position_m)?;
        positive("initial_sigma.velocity_mps", s.velocity_mps)?;
        positive("initial_sigma.gyro_bias", s.gyro_bias)?;
        positive("initial_sigma.accel_bias", s.accel_bias)?;
        positive("max_imu_gap_s", self.max_imu_gap_s)?;
        self.calibration.validate("calibration")?;
        Ok(())
    }
}

/// Which estimator runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Variant {
    /// Plain MSCKF: no keyframes, no loop closures.
    Msckf,
    /// Keyframes as full EKF states, loop closures (quadratic cost).
    FullLoops,
    /// Keyframes as Schmidt nuisance states (the paper).
    Schmidt,
    /// Keyframes fixed at their estimates with zero uncertainty (overconfident
    /// baseline, as in \[18\] of the paper).
    ExactKeyframes,
}

/// Unknown variant name.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown variant `{0}` (expected msckf, full_loops, schmidt, exact_keyframes)")]
pub struct UnknownVariant(pub String);

impl Variant {
    /// All variants in a fixed order.
    pub const ALL: [Variant; 4] = [
        Variant::Msckf,
        Variant::FullLoops,
        Variant::Schmidt,
        Variant::ExactKeyframes,
    ];

    /// Stable identifier used in scenario files and reports.
    pub fn id(self) -> &'static str {
        match self {
            Variant::Msckf => "msckf",
            Variant::FullLoops => "full_loops",
            Variant::Schmidt => "schmidt",
            Variant::ExactKeyframes => "exact_keyframes",
        }
    }

    /// True when keyframes are kept and loop closures are attempted.
    pub fn uses_keyframes(self) -> bool {
        !matches!(self, Variant::Msckf)
    }

    /// Covariance mode of the keyframe states (irrelevant for `Msckf`).
    pub fn keyframe_mode(self) -> KeyframeMode {
        match self {
            Variant::Msckf | Variant::FullLoops => KeyframeMode::Full,
            Variant::Schmidt => KeyframeMode::Schmidt,
            Variant::ExactKeyframes => KeyframeMode::Exact,
        }
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.id())
    }
}

impl FromStr for Variant {
    type Err = UnknownVariant;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Variant::ALL
            .into_iter()
            .find(|v| v.id() == s)
            .ok_or_else(|| UnknownVariant(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_validates_and_variants_roundtrip() {
        EstimatorConfig::default().validate().unwrap();
        for v in Variant::ALL {
            assert_eq!(v.id().parse::<Variant>().unwrap(), v);
        }
        assert!("nope".parse::<Variant>().is_err());
    }

    #[test]
    fn validate_names_the_field() {
        let mut c = EstimatorConfig::default();
        c.triangulation.max_depth_m = 0.1;
        assert_eq!(c.validate().unwrap_err().field, "triangulation.max_depth_m");
        let c = EstimatorConfig {
            chi2_probability: 1.0,
            ..Default::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "chi2_probability");
        let mut c = EstimatorConfig::default();
        c.initial_sigma.position_m = f64::NAN;
        assert_eq!(c.validate().unwrap_err().field, "initial_sigma.position_m");
    }
}
