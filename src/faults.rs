//! Fault injection in the test bed: the faulty streams the estimators are
//! fed ([`Delivered`]), what each estimator made of them ([`Robustness`]),
//! and the divergence criterion.
//!
//! `runner::simulate` builds [`Delivered`] from the scenario's `[faults]`
//! (`sim::faults`); the clean `SensorData::imu` (samples aligned with the
//! truth) and `SensorData::frames` stay as they are, and
//! [`crate::runner::EstimatorDriver`] reads the delivered ones
//! (`SensorData::imu_delivered`, `SensorData::frames_delivered`), exactly as
//! a faulty log would reach it. The estimator's input guard (its IMU buffer
//! and frame checks) drops what it cannot use and counts each drop by reason
//! in `estimator::SkipCounts`; the driver skips the frames the estimator
//! refused (out of order, no IMU up to them) instead of failing the run.
//!
//! The rendered camera (`rendered::run_rendered`) gets the same faults: its
//! images are rendered at the true frame times, a dropped instant is not
//! rendered, a jittered one carries the delivered stamp and a featureless
//! one is rendered blank (`rendered::source`).
//!
//! An IMU dropout is bridged by the estimator's propagation as one RK4
//! interval with the measurements interpolated linearly across the gap; an
//! interval longer than `max_imu_gap_s` also carries the motion it did not
//! see in its covariance (`estimator::propagation::GapNoise`: a constant
//! per-axis error of the recent measurements' spread over the gap). On one
//! `quick_loop` lap a 0.6 s gap ends msckf 0.06 m off at 2.6σ (13.6 m at
//! 102σ without the gap model); a 1 s gap still diverges (the linearization
//! across it fails: that is a re-initialization, not implemented).
//!
//! How each injected class shows in the estimator's counters
//! ([`RESPONSES`]):
//!
//! | class | estimator counter |
//! |---|---|
//! | `imu_dropout` | `imu_gaps` (gaps bridged), `frames_no_imu` (frames skipped waiting for IMU) |
//! | `imu_jitter`, `imu_out_of_order` | `imu_out_of_order` (stamp before the previous sample) |
//! | `imu_duplicate` | `imu_duplicate` (stamp equal to the previous sample) |
//! | `imu_non_finite` | `imu_non_finite` |
//! | `camera_drop_*` | none (the frame never arrives) |
//! | `camera_jitter` | `frames_out_of_order` (frame not after the state) |
//! | `featureless` | `frames_without_update` |

use std::collections::BTreeMap;

use estimator::{CameraFrame, EstimatorStats};
use serde::{Deserialize, Serialize};

use crate::runner::{CameraUpdates, RunMetrics, RunResult};

/// A run's streams as a faulty log delivers them.
#[derive(Clone, Debug)]
pub struct Delivered {
    /// IMU samples in delivery order.
    pub imu: Vec<sim::ImuSample>,
    /// Per-camera feature frames in delivery order (what `export` writes).
    pub camera_frames: Vec<sim::FeatureFrame>,
    /// The same grouped by timestamp into the estimator's frames.
    pub frames: Vec<CameraFrame>,
    /// Every fault injected (the truth file `faults.csv`).
    pub log: sim::FaultLog,
}

impl Delivered {
    /// The faulty copies of the clean `imu` and `camera_frames` under the
    /// simulation's `[faults]`; `None` without faults.
    pub fn from_sim(
        sim: &sim::Simulation,
        imu: &sim::ImuStream,
        camera_frames: &[sim::FeatureFrame],
    ) -> Option<Self> {
        if sim.config().faults.is_none() {
            return None;
        }
        let f = sim.faulty_streams(imu, camera_frames);
        let frames = crate::runner::group_frames(&f.frames, sim.cameras().len());
        Some(Self {
            imu: f.imu,
            camera_frames: f.frames,
            frames,
            log: f.log,
        })
    }

    /// Injected faults per class id (every class, zeros included).
    pub fn injected(&self) -> BTreeMap<String, u64> {
        self.log
            .counts()
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect()
    }
}

/// An estimator counts as **diverged** on a run when it failed (a frame
/// error, or the position error above
/// [`crate::runner::DIVERGENCE_POS_ERR_M`]), when its final state or
/// covariance is not finite, or when its final position error lies outside
/// [`DIVERGENCE_SIGMAS`] σ of its own covariance: the Mahalanobis distance
/// `sqrt(δpᵀ P_pp⁻¹ δp)` of the final position error under the final 3×3
/// position covariance exceeds 5 (for a consistent filter that happens with
/// probability 1.7e-5, `P(χ²₃ > 25)`).
pub const DIVERGENCE_SIGMAS: f64 = 5.0;

/// What one estimator made of one run's inputs (stored in `runs/run_k.json`).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Robustness {
    /// Inputs the estimator dropped or refused, by reason (see the module docs).
    pub rejected: BTreeMap<String, u64>,
    /// Mahalanobis distance of the final position error under the filter's
    /// final position covariance \[σ\]; infinite when not finite or no frame.
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub final_pos_sigmas: f64,
    /// Diverged by the definition of [`DIVERGENCE_SIGMAS`].
    pub diverged: bool,
}

impl Robustness {
    /// From the estimator's counters, its camera updates, its final
    /// position NEES (3 DoF) and whether it failed.
    pub fn new(
        stats: Option<&EstimatorStats>,
        updates: &CameraUpdates,
        final_nees_pos: Option<f64>,
        failed: bool,
    ) -> Self {
        let s = stats.map(|s| s.skipped.clone()).unwrap_or_default();
        let rejected = [
            ("imu_non_finite", s.imu_non_finite),
            ("imu_duplicate", s.imu_repeated_stamp),
            (
                "imu_out_of_order",
                s.imu_not_increasing.saturating_sub(s.imu_repeated_stamp),
            ),
            ("imu_gaps", s.imu_gaps),
            ("frames_out_of_order", s.frames_out_of_order),
            ("frames_no_imu", s.frames_no_imu),
            (
                "frames_without_update",
                updates.frames_without_update as u64,
            ),
            ("rejected_updates", s.rejected_updates),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let final_pos_sigmas = final_nees_pos
            .filter(|v| v.is_finite())
            .map_or(f64::INFINITY, f64::sqrt);
        Self {
            rejected,
            final_pos_sigmas,
            diverged: failed || final_pos_sigmas > DIVERGENCE_SIGMAS,
        }
    }
}

/// Each fault class and the estimator counters it shows in (module docs).
pub const RESPONSES: [(sim::FaultClass, &[&str]); 10] = {
    use sim::FaultClass as C;
    [
        (C::ImuDropout, &["imu_gaps", "frames_no_imu"]),
        (C::ImuJitter, &["imu_out_of_order"]),
        (C::ImuDuplicate, &["imu_duplicate"]),
        (C::ImuOutOfOrder, &["imu_out_of_order"]),
        (C::ImuNonFinite, &["imu_non_finite"]),
        (C::CameraDropRandom, &[]),
        (C::CameraDropBurst, &[]),
        (C::CameraDropWindow, &[]),
        (C::CameraJitter, &["frames_out_of_order"]),
        (C::Featureless, &["frames_without_update"]),
    ]
};

/// Sums per-key counts (runs' injected faults or an estimator's rejects).
pub fn add_counts(total: &mut BTreeMap<String, u64>, more: &BTreeMap<String, u64>) {
    for (k, v) in more {
        *total.entry(k.clone()).or_default() += v;
    }
}

/// The faults injected into `results`, per class, summed (empty without faults).
pub fn injected_totals<'a>(results: impl Iterator<Item = &'a RunResult>) -> BTreeMap<String, u64> {
    let mut total = BTreeMap::new();
    for f in results.filter_map(|r| r.faults_injected.as_ref()) {
        add_counts(&mut total, f);
    }
    total
}

/// One estimator over its runs: how many diverged ([`DIVERGENCE_SIGMAS`])
/// and, when `with_rejects` (faults were injected), its rejects summed by reason.
pub fn robustness_totals<'a>(
    runs: impl Iterator<Item = &'a RunMetrics>,
    with_rejects: bool,
) -> (usize, BTreeMap<String, u64>) {
    let mut diverged = 0;
    let mut rejects = BTreeMap::new();
    for r in runs.filter_map(|m| m.robustness.as_ref()) {
        diverged += usize::from(r.diverged);
        if with_rejects {
            add_counts(&mut rejects, &r.rejected);
        }
    }
    (diverged, rejects)
}
