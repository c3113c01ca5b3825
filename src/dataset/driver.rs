//! One estimator fed from a dataset: the feed rule of
//! [`crate::runner::EstimatorDriver`] (every IMU sample up to and including
//! the first at or after the frame's IMU-clock time, samples at or before
//! the initial state skipped, a refused sample or frame counted by the
//! estimator and skipped), on the dataset's IMU samples instead of a
//! simulation. `tests/dataset_roundtrip.rs` holds the two to the same bits.

use estimator::{CameraFrame, Estimator, ImuMeasurement, ImuState};
use frontend::DatabaseHandle;
use nalgebra::{SMatrix, Vector3};

use crate::metrics::PoseSample;
use crate::runner::EstimatorTrace;

/// Largest estimated position (m from the start) before a run counts as
/// diverged: without a shared world frame the truth cannot say it.
pub const DIVERGENCE_POS_M: f64 = 1e4;

/// One estimator following the dataset's frames.
pub struct DatasetDriver {
    est: Option<Estimator>,
    /// The trace (estimates on the rebased clock).
    pub trace: EstimatorTrace,
    /// The keyframe database's handle (keyframe variants).
    pub database: Option<DatabaseHandle>,
    next_imu: usize,
    first_t_ns: i64,
    start: Vector3<f64>,
    cam_offset_ns: i64,
    imu_period_ns: i64,
}

impl DatasetDriver {
    /// Initializes `est` at `init` with covariance `p0` (a failure is recorded in the trace).
    pub fn new(
        mut est: Estimator,
        id: &str,
        init: ImuState,
        p0: &SMatrix<f64, 15, 15>,
        imu: &[ImuMeasurement],
        cam_offset_ns: i64,
        database: Option<DatabaseHandle>,
    ) -> Self {
        let mut trace = EstimatorTrace {
            id: id.to_string(),
            ..Default::default()
        };
        let est = match est.initialize(init, p0) {
            Ok(()) => Some(est),
            Err(e) => {
                trace.failure = Some(format!("initialization failed: {e}"));
                None
            }
        };
        Self {
            est,
            trace,
            database,
            next_imu: 0,
            first_t_ns: init.t_ns,
            start: init.p_imu_in_world,
            cam_offset_ns,
            imu_period_ns: if imu.len() > 1 {
                imu[1].t_ns - imu[0].t_ns
            } else {
                0
            },
        }
    }

    /// Feeds the IMU up to `frame`, then `frame`; records the estimate.
    pub fn step(&mut self, imu: &[ImuMeasurement], frame: &CameraFrame) -> bool {
        if self.trace.failure.is_some() {
            return false;
        }
        let Some(est) = self.est.as_mut() else {
            return false;
        };
        let t_imu = frame.t_ns - self.cam_offset_ns;
        while self.next_imu < imu.len()
            && imu[self.next_imu].t_ns < t_imu + self.imu_period_ns.max(1)
        {
            let m = &imu[self.next_imu];
            self.next_imu += 1;
            if m.t_ns <= self.first_t_ns {
                continue;
            }
            let _ = est.feed_imu(m);
        }
        if t_imu <= self.first_t_ns {
            return false;
        }
        let report = match est.feed_frame(frame) {
            Ok(r) => r,
            Err(
                estimator::EstimatorError::FrameOutOfOrder { .. }
                | estimator::EstimatorError::Propagation(_),
            ) => return false,
            Err(e) => {
                self.trace.failure = Some(format!("frame at t = {} ns failed: {e}", frame.t_ns));
                return false;
            }
        };
        let s = est.state();
        self.trace.estimate.push(PoseSample {
            t_ns: s.t_ns,
            rot_world_from_imu: s.rot_world_from_imu,
            p_imu_in_world: s.p_imu_in_world,
        });
        self.trace.covariance.push(est.pose_covariance());
        if let Some(k) = report.loop_keyframe
            && report.loop_observations_used > 0
        {
            self.trace.loop_closures.push((s.t_ns, k));
        }
        self.trace.num_keyframes.push(report.num_keyframes);
        self.trace
            .camera_updated
            .push(report.features_used > 0 || report.loop_observations_used > 0);
        self.trace.timing.push(report.timing);
        self.trace
            .loop_outcomes
            .extend(est.loop_outcomes().iter().map(|o| (s.t_ns, *o)));
        let d = (s.p_imu_in_world - self.start).norm();
        if !d.is_finite() || d > DIVERGENCE_POS_M {
            self.trace.failure = Some(format!(
                "diverged at t = {:.2} s: {d:.1} m from the start",
                s.t_ns as f64 * 1e-9
            ));
        }
        true
    }

    /// The trace with the final keyframes and counters.
    pub fn finish(mut self) -> EstimatorTrace {
        if let Some(est) = &self.est {
            self.trace.keyframes = est
                .keyframes()
                .iter()
                .map(|k| (k.t_ns, k.p_imu_in_world))
                .collect();
            self.trace.stats = Some(est.stats().clone());
        }
        self.trace
    }
}
