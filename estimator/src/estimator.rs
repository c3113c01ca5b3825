//! The MSCKF / Schmidt-MSCKF pipeline (paper Algorithm 1).
//!
//! Per image: propagate to the image time and clone (§III-A.1, eq. 12),
//! bookkeep feature tracks, query the keyframe database and append at most one
//! keyframe observation per active track (§IV-B.2), update with the tracks
//! that ended or span the window (triangulate, linearize, nullspace-project,
//! χ²-gate on the marginal, stack, compress, one [`Covariance::update`],
//! eq. 13-19), then marginalize the oldest clone or promote it to a keyframe.
//!
//! **First-estimate Jacobians** (`first_estimate_jacobians = true`):
//! - propagation: `Φ_θθ, Φ_pθ, Φ_vθ` of the first IMU interval after an image
//!   use the IMU orientation/position/velocity *prior* at that image (before
//!   its update); see [`crate::propagation`];
//! - measurements: every clone's Jacobian is evaluated at the clone's first
//!   estimate (its value when cloned, before any update), every keyframe's at
//!   its first estimate (that of the clone it came from); the feature point is
//!   the one triangulated with the current estimates; residuals always use the
//!   current estimates.
//!
//! With FEJ off all Jacobians use the current estimates.

use std::collections::{HashMap, HashSet};
use std::time::Instant;

use nalgebra::{DMatrix, DVector, Matrix3, Matrix6, SMatrix, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::CameraModel;
use crate::config::{ConfigError, EstimatorConfig, KeyframePolicy, Variant};
use crate::covariance::{Covariance, CovarianceError, IMU_DIM, POSE_DIM, SparseJacobian, StateVar};
use crate::propagation::{self, Kinematic, PropagationError};
use crate::retrieval::{FeatureIdRetrieval, LoopRetrieval};
use crate::triangulation::{BearingObs, triangulate};
use crate::types::{Calibration, CameraFrame, FeatureObservation, ImuMeasurement, ImuState};
use crate::update::{
    Chi2Table, LinearizedObs, apply_reflection, cholesky_mahalanobis, householder_step,
    householder_triangularize, linearize, predict_pixel,
};

/// Samples kept while not initialized (bounded memory for a caller that
/// streams IMU before initializing).
const PRE_INIT_BUFFER: usize = 4096;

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
    /// A frame arrived before [`Estimator::initialize`].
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
    /// The covariance update failed (the state was propagated and cloned, not updated).
    #[error(transparent)]
    Covariance(#[from] CovarianceError),
}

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
    /// What became of the keyframe observations of the tracks evaluated in this frame's
    /// update (for audits of loop closures against truth).
    pub loop_outcomes: Vec<LoopObsOutcome>,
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

#[derive(Clone, Debug)]
struct PoseState {
    t_ns: i64,
    rot: UnitQuaternion<f64>,
    p: Vector3<f64>,
    rot_fej: Matrix3<f64>,
    p_fej: Vector3<f64>,
    cam0_obs: Vec<FeatureObservation>,
}

impl PoseState {
    fn rot_matrix(&self) -> Matrix3<f64> {
        self.rot.to_rotation_matrix().into_inner()
    }
    fn apply(&mut self, d: &SMatrix<f64, 6, 1>) {
        self.rot *= UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
        self.rot.renormalize();
        self.p += Vector3::new(d[3], d[4], d[5]);
    }
}

#[derive(Clone, Copy, Debug)]
struct TrackObs {
    clone_seq: u64,
    cam: usize,
    uv: Vector2<f64>,
    xn: Vector2<f64>,
}

#[derive(Clone, Copy, Debug)]
struct LoopObs {
    keyframe: usize,
    uv: Vector2<f64>,
    xn: Vector2<f64>,
}

#[derive(Clone, Debug, Default)]
struct Track {
    obs: Vec<TrackObs>,
    loop_obs: Option<LoopObs>,
    last_seq: u64,
}

/// Where an observation's pose lives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum PoseRef {
    Clone(usize),
    Keyframe(usize),
}

/// The estimator (see the module docs).
pub struct Estimator {
    config: EstimatorConfig,
    calib: Calibration,
    variant: Variant,
    cameras: Vec<CameraModel>,
    retrieval: Box<dyn LoopRetrieval + Send>,
    cov: Option<Covariance>,
    imu: ImuState,
    imu_fej: Kinematic,
    imu_buf: Vec<ImuMeasurement>,
    last_imu_ns: Option<i64>,
    clones: Vec<PoseState>,
    clone_seqs: Vec<u64>,
    next_seq: u64,
    keyframes: Vec<PoseState>,
    tracks: HashMap<u64, Track>,
    used_loop_obs: HashSet<(usize, u64, u64)>,
    loop_outcomes: Vec<LoopObsOutcome>,
    chi2: Chi2Table,
    stats: EstimatorStats,
    scratch: UpdateScratch,
}

impl Estimator {
    /// A new, uninitialized estimator.
    pub fn new(
        config: EstimatorConfig,
        calib: Calibration,
        variant: Variant,
    ) -> Result<Self, EstimatorError> {
        config.validate()?;
        if calib.cameras.is_empty() {
            return Err(EstimatorError::Calibration("no cameras".into()));
        }
        if !(calib.gravity_mps2.is_finite() && calib.gravity_mps2 > 0.0) {
            return Err(EstimatorError::Calibration(
                "gravity_mps2 must be > 0".into(),
            ));
        }
        let n = &calib.imu;
        for (name, v) in [
            ("gyroscope_noise_density", n.gyroscope_noise_density),
            ("gyroscope_random_walk", n.gyroscope_random_walk),
            ("accelerometer_noise_density", n.accelerometer_noise_density),
            ("accelerometer_random_walk", n.accelerometer_random_walk),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(EstimatorError::Calibration(format!(
                    "imu.{name} must be finite and ≥ 0"
                )));
            }
        }
        for (i, c) in calib.cameras.iter().enumerate() {
            let [fx, fy, cx, cy] = c.intrinsics;
            if !(fx > 0.0
                && fy > 0.0
                && cx.is_finite()
                && cy.is_finite()
                && fx.is_finite()
                && fy.is_finite())
            {
                return Err(EstimatorError::Calibration(format!(
                    "camera {i}: bad intrinsics"
                )));
            }
            if !(c.pixel_noise_px.is_finite() && c.pixel_noise_px > 0.0) {
                return Err(EstimatorError::Calibration(format!(
                    "camera {i}: pixel_noise_px must be > 0"
                )));
            }
            if !c.time_offset_s.is_finite() {
                return Err(EstimatorError::Calibration(format!(
                    "camera {i}: time_offset_s not finite"
                )));
            }
        }
        let lc = &config.loop_closure;
        let retrieval = FeatureIdRetrieval::new(
            &calib.cameras[0],
            lc.min_shared_features,
            lc.epipolar_threshold_px,
            lc.ransac_iterations,
        );
        let zero = ImuState {
            t_ns: 0,
            rot_world_from_imu: UnitQuaternion::identity(),
            p_imu_in_world: Vector3::zeros(),
            v_imu_in_world: Vector3::zeros(),
            gyro_bias: Vector3::zeros(),
            accel_bias: Vector3::zeros(),
        };
        Ok(Self {
            cameras: calib.cameras.iter().map(CameraModel::new).collect(),
            chi2: Chi2Table::new(config.chi2_probability),
            config,
            calib,
            variant,
            retrieval: Box::new(retrieval),
            cov: None,
            imu: zero,
            imu_fej: Kinematic::of(&zero),
            imu_buf: Vec::new(),
            last_imu_ns: None,
            clones: Vec::new(),
            clone_seqs: Vec::new(),
            next_seq: 0,
            keyframes: Vec::new(),
            tracks: HashMap::new(),
            used_loop_obs: HashSet::new(),
            loop_outcomes: Vec::new(),
            stats: EstimatorStats::default(),
            scratch: UpdateScratch::default(),
        })
    }

    /// Replace the loop retrieval (default: [`FeatureIdRetrieval`] on camera 0).
    pub fn with_retrieval(mut self, r: Box<dyn LoopRetrieval + Send>) -> Self {
        self.retrieval = r;
        self
    }

    /// Diagonal initial IMU covariance from `config.initial_sigma`.
    pub fn initial_covariance(config: &EstimatorConfig) -> SMatrix<f64, 15, 15> {
        let s = &config.initial_sigma;
        let mut p = SMatrix::<f64, 15, 15>::zeros();
        for i in 0..3 {
            p[(i, i)] = s.orientation_rad.powi(2);
            p[(3 + i, 3 + i)] = s.position_m.powi(2);
            p[(6 + i, 6 + i)] = s.velocity_mps.powi(2);
            p[(9 + i, 9 + i)] = s.gyro_bias.powi(2);
            p[(12 + i, 12 + i)] = s.accel_bias.powi(2);
        }
        p
    }

    /// (Re)start the filter at `state` with IMU covariance `p_imu`. Clones,
    /// keyframes and tracks are cleared; buffered IMU samples are kept.
    pub fn initialize(
        &mut self,
        state: ImuState,
        p_imu: &SMatrix<f64, 15, 15>,
    ) -> Result<(), EstimatorError> {
        if !state.is_finite() {
            return Err(EstimatorError::InvalidInitialState(
                "non-finite state".into(),
            ));
        }
        if !p_imu.iter().all(|v| v.is_finite())
            || (p_imu - p_imu.transpose()).abs().max() > 1e-9 * (1.0 + p_imu.abs().max())
        {
            return Err(EstimatorError::InvalidInitialState(
                "covariance not finite and symmetric".into(),
            ));
        }
        if p_imu.cholesky().is_none() {
            return Err(EstimatorError::InvalidInitialState(
                "covariance not positive definite".into(),
            ));
        }
        self.cov = Some(Covariance::new(p_imu, self.variant.keyframe_mode()));
        self.imu = state;
        self.imu_fej = Kinematic::of(&state);
        self.clones.clear();
        self.clone_seqs.clear();
        self.keyframes.clear();
        self.tracks.clear();
        self.used_loop_obs.clear();
        self.prune_imu(state.t_ns);
        Ok(())
    }

    /// True after [`Estimator::initialize`].
    pub fn is_initialized(&self) -> bool {
        self.cov.is_some()
    }

    /// Current IMU state.
    pub fn state(&self) -> &ImuState {
        &self.imu
    }

    /// The variant this estimator runs.
    pub fn variant(&self) -> Variant {
        self.variant
    }

    /// The configuration.
    pub fn config(&self) -> &EstimatorConfig {
        &self.config
    }

    /// Counters.
    pub fn stats(&self) -> &EstimatorStats {
        &self.stats
    }

    /// The covariance owner (read-only), `None` before initialization.
    pub fn covariance(&self) -> Option<&Covariance> {
        self.cov.as_ref()
    }

    /// Covariance of the current IMU state `[δθ, δp, δv, δb_g, δb_a]` (zeros before initialization).
    pub fn imu_covariance(&self) -> SMatrix<f64, 15, 15> {
        match &self.cov {
            Some(c) => {
                let b = c.block(StateVar::Imu, StateVar::Imu);
                SMatrix::<f64, 15, 15>::from_fn(|i, j| b[(i, j)])
            }
            None => SMatrix::zeros(),
        }
    }

    /// Covariance of the current IMU pose `[δθ, δp]`.
    pub fn pose_covariance(&self) -> SMatrix<f64, 6, 6> {
        self.imu_covariance().fixed_view::<6, 6>(0, 0).into_owned()
    }

    /// Keyframe pose estimates.
    pub fn keyframes(&self) -> Vec<KeyframeInfo> {
        self.keyframes
            .iter()
            .enumerate()
            .map(|(index, k)| KeyframeInfo {
                index,
                t_ns: k.t_ns,
                rot_world_from_imu: k.rot,
                p_imu_in_world: k.p,
            })
            .collect()
    }

    /// Buffer one IMU sample. NaN/inf and non-increasing timestamps are
    /// rejected (counted) and leave the estimator untouched.
    pub fn feed_imu(&mut self, m: &ImuMeasurement) -> Result<(), InputError> {
        if !m.gyro.iter().chain(m.accel.iter()).all(|v| v.is_finite()) {
            self.stats.skipped.imu_non_finite += 1;
            return Err(InputError::NonFinite { t_ns: m.t_ns });
        }
        if let Some(last) = self.last_imu_ns {
            if m.t_ns <= last {
                self.stats.skipped.imu_not_increasing += 1;
                return Err(InputError::NotIncreasing {
                    t_ns: m.t_ns,
                    last_ns: last,
                });
            }
            if (m.t_ns - last) as f64 * 1e-9 > self.config.max_imu_gap_s {
                self.stats.skipped.imu_gaps += 1;
            }
        }
        self.last_imu_ns = Some(m.t_ns);
        self.imu_buf.push(*m);
        if self.cov.is_none() && self.imu_buf.len() > PRE_INIT_BUFFER {
            let drop = self.imu_buf.len() - PRE_INIT_BUFFER;
            self.imu_buf.drain(..drop);
        }
        Ok(())
    }

    /// Drop samples no longer needed to interpolate at `t_ns`.
    fn prune_imu(&mut self, t_ns: i64) {
        let i = self.imu_buf.partition_point(|m| m.t_ns <= t_ns);
        if i > 1 {
            self.imu_buf.drain(..i - 1);
        }
    }

    /// Process one image (see the module docs).
    pub fn feed_frame(&mut self, f: &CameraFrame) -> Result<FrameReport, EstimatorError> {
        let t0 = Instant::now();
        if self.cov.is_none() {
            self.stats.skipped.frames_not_initialized += 1;
            return Err(EstimatorError::NotInitialized);
        };
        let offset_ns = (self.calib.cameras[0].time_offset_s * 1e9).round() as i64;
        let t_imu = f.t_ns.saturating_sub(offset_ns);
        if t_imu <= self.imu.t_ns {
            self.stats.skipped.frames_out_of_order += 1;
            return Err(EstimatorError::FrameOutOfOrder {
                t_imu_ns: t_imu,
                state_ns: self.imu.t_ns,
            });
        }
        if f.cameras.len() > self.cameras.len() {
            self.stats.skipped.frames_bad_camera += 1;
            return Err(EstimatorError::CameraIndexOutOfRange {
                index: f.cameras.len() - 1,
                num_cameras: self.cameras.len(),
            });
        }
        // 1. Propagation and cloning.
        let fej_start = if self.config.first_estimate_jacobians {
            self.imu_fej
        } else {
            Kinematic::of(&self.imu)
        };
        let prop = match propagation::propagate(
            &self.imu,
            &fej_start,
            &self.imu_buf,
            t_imu,
            &self.calib.gravity(),
            &self.calib.imu,
            self.config.max_imu_gap_s,
        ) {
            Ok(p) => p,
            Err(e) => {
                self.stats.skipped.frames_no_imu += 1;
                return Err(e.into());
            }
        };
        if !prop.state.is_finite() || !prop.phi.iter().chain(prop.q.iter()).all(|v| v.is_finite()) {
            self.stats.skipped.rejected_updates += 1;
            return Err(EstimatorError::Covariance(
                CovarianceError::NotPositiveDefinite,
            ));
        }
        let cov = self.cov.as_mut().expect("checked above");
        cov.propagate(&prop.phi, &prop.q);
        cov.augment_clone();
        self.imu = prop.state;
        self.imu_fej = Kinematic::of(&self.imu);
        self.prune_imu(t_imu);
        let seq = self.next_seq;
        self.next_seq += 1;
        let rot_m = self
            .imu
            .rot_world_from_imu
            .to_rotation_matrix()
            .into_inner();
        self.clones.push(PoseState {
            t_ns: t_imu,
            rot: self.imu.rot_world_from_imu,
            p: self.imu.p_imu_in_world,
            rot_fej: rot_m,
            p_fej: self.imu.p_imu_in_world,
            cam0_obs: Vec::new(),
        });
        self.clone_seqs.push(seq);
        self.stats.frames += 1;
        let t_prop = Instant::now();

        // 2. Track bookkeeping.
        let mut cam0_obs = Vec::new();
        for (ci, obs) in f.cameras.iter().enumerate() {
            let mut seen: HashSet<u64> = HashSet::with_capacity(obs.len());
            let mut dup: HashSet<u64> = HashSet::new();
            for o in obs {
                if !seen.insert(o.id) {
                    dup.insert(o.id);
                }
            }
            for o in obs {
                if dup.contains(&o.id) {
                    self.stats.skipped.duplicate_feature_ids += 1;
                    continue;
                }
                let Ok(xn) = self.cameras[ci].undistort(&o.uv) else {
                    self.stats.skipped.invalid_observations += 1;
                    continue;
                };
                let tr = self.tracks.entry(o.id).or_default();
                tr.obs.push(TrackObs {
                    clone_seq: seq,
                    cam: ci,
                    uv: o.uv,
                    xn,
                });
                tr.last_seq = seq;
                if ci == 0 {
                    cam0_obs.push(*o);
                }
            }
        }

        // 3. Loop-closure query.
        let mut report = FrameReport {
            t_ns: t_imu,
            ..Default::default()
        };
        if self.variant.uses_keyframes()
            && self.config.loop_closure.enabled
            && !self.keyframes.is_empty()
        {
            let exclude_ns = (self.config.loop_closure.exclude_recent_s * 1e9) as i64;
            let kf_times: Vec<i64> = self.keyframes.iter().map(|k| k.t_ns).collect();
            let ok = |k: usize| kf_times.get(k).is_some_and(|&t| t_imu - t >= exclude_ns);
            if let Some(m) = self.retrieval.query(t_imu, &cam0_obs, &ok)
                && m.keyframe < self.keyframes.len()
                && ok(m.keyframe)
            {
                let mut attached = 0;
                let mut taken_this: HashSet<(u64, u64)> = HashSet::new();
                for (id, uv) in &m.pairs {
                    let key = (m.keyframe, uv.x.to_bits(), uv.y.to_bits());
                    if self.used_loop_obs.contains(&key) || !taken_this.insert((key.1, key.2)) {
                        continue;
                    }
                    let Some(tr) = self.tracks.get_mut(id) else {
                        continue;
                    };
                    if tr.last_seq != seq || tr.loop_obs.is_some() {
                        continue;
                    }
                    let Ok(xn) = self.cameras[0].undistort(uv) else {
                        continue;
                    };
                    tr.loop_obs = Some(LoopObs {
                        keyframe: m.keyframe,
                        uv: *uv,
                        xn,
                    });
                    self.used_loop_obs.insert(key);
                    attached += 1;
                }
                if attached > 0 {
                    self.stats.loop_closures_accepted += 1;
                    self.stats.keyframe_obs_attached += attached;
                    report.loop_keyframe = Some(m.keyframe);
                }
            }
        }
        self.clones.last_mut().expect("clone just pushed").cam0_obs = cam0_obs;
        let t_loop = Instant::now();

        // 4. Update with tracks that ended or span the window.
        let leaving = (self.clones.len() > self.config.window_size).then(|| self.clone_seqs[0]);
        let mut selected: Vec<u64> = self
            .tracks
            .iter()
            .filter(|(_, t)| {
                t.last_seq != seq
                    || leaving.is_some_and(|s0| t.obs.first().is_some_and(|o| o.clone_seq == s0))
            })
            .map(|(id, _)| *id)
            .collect();
        selected.sort_unstable_by_key(|id| (std::cmp::Reverse(self.tracks[id].obs.len()), *id));
        selected.truncate(self.config.max_features_per_update);
        let upd = self.update_tracks(&selected);
        match upd {
            Ok(u) => {
                report.features_used = u.features;
                report.chi2_rejected = u.chi2_rejected;
                report.update_rows = u.rows;
                report.loop_observations_used = u.loop_obs;
            }
            Err(e) => {
                self.stats.skipped.rejected_updates += 1;
                self.loop_outcomes.clear();
                self.cleanup_tracks(&selected, seq);
                self.marginalize_or_promote();
                return Err(e);
            }
        }
        self.cleanup_tracks(&selected, seq);
        let t_upd = Instant::now();

        // 5. Marginalize or promote the oldest clone.
        self.marginalize_or_promote();
        let t_end = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        report.timing = FrameTiming {
            propagation_ms: ms(t0, t_prop),
            loop_ms: ms(t_prop, t_loop),
            update_ms: ms(t_loop, t_upd),
            keyframe_ms: ms(t_upd, t_end),
            total_ms: ms(t0, t_end),
        };
        report.num_keyframes = self.keyframes.len();
        report.num_clones = self.clones.len();
        report.max_imu_gap_s = prop.max_gap_s;
        report.loop_outcomes = std::mem::take(&mut self.loop_outcomes);
        Ok(report)
    }

    /// Remove used tracks and tracks that were not seen this frame.
    fn cleanup_tracks(&mut self, used: &[u64], seq: u64) {
        for id in used {
            self.tracks.remove(id);
        }
        self.tracks.retain(|_, t| t.last_seq == seq);
    }

    fn should_promote(&self, clone: &PoseState) -> bool {
        if !self.variant.uses_keyframes() {
            return false;
        }
        let Some(last) = self.keyframes.last() else {
            return true;
        };
        match self.config.keyframe_policy {
            KeyframePolicy::Interval => {
                (clone.t_ns - last.t_ns) as f64 * 1e-9 >= self.config.keyframe_interval_s - 1e-6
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
                    || sum / n as f64 >= self.config.keyframe_min_parallax_px
                    || ratio < self.config.keyframe_min_tracked_ratio
            }
        }
    }

    fn marginalize_or_promote(&mut self) {
        if self.cov.is_none() {
            return;
        }
        while self.clones.len() > self.config.window_size {
            let promote = self.should_promote(&self.clones[0]);
            let cov = self.cov.as_mut().expect("initialized");
            let clone = self.clones.remove(0);
            let seq = self.clone_seqs.remove(0);
            if promote {
                let k = cov.promote_clone_to_keyframe(0);
                self.retrieval.on_keyframe(k, clone.t_ns, &clone.cam0_obs);
                self.keyframes.push(clone);
                self.stats.keyframes += 1;
            } else {
                cov.marginalize_clone(0);
            }
            for t in self.tracks.values_mut() {
                t.obs.retain(|o| o.clone_seq != seq);
            }
            self.tracks.retain(|_, t| !t.obs.is_empty());
        }
    }

    fn pose(&self, r: PoseRef) -> &PoseState {
        match r {
            PoseRef::Clone(i) => &self.clones[i],
            PoseRef::Keyframe(k) => &self.keyframes[k],
        }
    }

    fn bearing(&self, r: PoseRef, cam: usize, xn: Vector2<f64>) -> BearingObs {
        let ps = self.pose(r);
        let c = &self.cameras[cam];
        let rot = ps.rot_matrix();
        BearingObs {
            rot_world_from_cam: rot * c.rot_cam_from_imu.transpose(),
            p_cam_in_world: ps.p + rot * c.p_cam_in_imu,
            xn,
        }
    }

    /// The pose variable of an observation.
    fn var_of(r: PoseRef) -> StateVar {
        match r {
            PoseRef::Clone(i) => StateVar::Clone(i),
            PoseRef::Keyframe(k) => StateVar::Keyframe(k),
        }
    }

    /// Build, gate, stack and apply the update for `ids`.
    ///
    /// Per track (all in the reused [`UpdateScratch`], no allocation in
    /// steady state): triangulate; linearize into `F = [H_f | H_x | r]`
    /// (`2n × (3 + 6k + 1)`); three in-place Householder reflections `Qᵀ`
    /// zero `H_f` below its triangle, and rows `3..` of `Qᵀ [H_x | r]` are the
    /// nullspace-projected measurement (eq. 8-9). The χ² gate needs
    /// `S = Nᵀ H_x P H_xᵀ N + I`: `A = H_x P H_xᵀ` is built from the 2×6 pose
    /// blocks (each observation touches one pose) and the 6×6 blocks of the
    /// marginal of the involved poses, then `Qᵀ A Q` is formed with the same
    /// three reflections — far cheaper than the dense product with the
    /// projected (dense) Jacobian. Accepted tracks are stacked with their
    /// columns in state order and rows sorted by their first column, so the
    /// stack has a staircase profile that the compression QR exploits.
    fn update_tracks(&mut self, ids: &[u64]) -> Result<UpdateSummary, EstimatorError> {
        let mut summary = UpdateSummary::default();
        let mut sc = std::mem::take(&mut self.scratch);
        let result = self.update_tracks_with(ids, &mut sc, &mut summary);
        self.scratch = sc;
        result.map(|()| summary)
    }

    fn update_tracks_with(
        &mut self,
        ids: &[u64],
        sc: &mut UpdateScratch,
        summary: &mut UpdateSummary,
    ) -> Result<(), EstimatorError> {
        let fej = self.config.first_estimate_jacobians;
        let tcfg = self.config.triangulation.clone();
        let max_loop_px = self.config.loop_closure.max_pixel_residual;
        let seq0 = self.clone_seqs.first().copied().unwrap_or(0);
        sc.acc.clear();
        sc.acc_vars.clear();
        sc.acc_data.clear();
        for id in ids {
            let Some(track) = self.tracks.get(id) else {
                continue;
            };
            // Recorded as NotUsed now, refined below when it reaches a gate.
            let outcome_at = track
                .loop_obs
                .filter(|_| self.variant.uses_keyframes())
                .map(|lo| {
                    self.loop_outcomes.push(LoopObsOutcome {
                        track_id: *id,
                        keyframe: lo.keyframe,
                        keyframe_uv: [lo.uv.x, lo.uv.y],
                        result: LoopObsResult::NotUsed,
                    });
                    self.loop_outcomes.len() - 1
                });
            sc.obs.clear();
            for o in &track.obs {
                if let Some(i) = o.clone_seq.checked_sub(seq0).map(|d| d as usize)
                    && self.clone_seqs.get(i) == Some(&o.clone_seq)
                {
                    sc.obs.push((PoseRef::Clone(i), o.cam, o.uv, o.xn));
                }
            }
            if sc.obs.len() < 2 {
                continue;
            }
            sc.bearings.clear();
            for (r, c, _, xn) in &sc.obs {
                sc.bearings.push(self.bearing(*r, *c, *xn));
            }
            let mut p_f = match triangulate(&sc.bearings, &tcfg) {
                Ok(p) => p,
                Err(_) => {
                    self.stats.triangulation_failed += 1;
                    continue;
                }
            };
            let mut has_loop = false;
            if let Some(lo) = track.loop_obs
                && self.variant.uses_keyframes()
                && lo.keyframe < self.keyframes.len()
            {
                let kf = &self.keyframes[lo.keyframe];
                let ok = predict_pixel(&self.cameras[0], &kf.rot_matrix(), &kf.p, &p_f)
                    .is_some_and(|uv| (uv - lo.uv).norm() <= max_loop_px);
                if ok {
                    sc.bearings
                        .push(self.bearing(PoseRef::Keyframe(lo.keyframe), 0, lo.xn));
                    if let Ok(p2) = triangulate(&sc.bearings, &tcfg) {
                        p_f = p2;
                        sc.obs
                            .push((PoseRef::Keyframe(lo.keyframe), 0, lo.uv, lo.xn));
                        has_loop = true;
                    }
                }
                if !has_loop {
                    self.stats.keyframe_obs_rejected += 1;
                    if let Some(i) = outcome_at {
                        self.loop_outcomes[i].result = LoopObsResult::PixelGate;
                    }
                }
            }
            // Linearize.
            sc.vars.clear();
            for (r, _, _, _) in &sc.obs {
                let v = Self::var_of(*r);
                if !sc.vars.contains(&v) {
                    sc.vars.push(v);
                }
            }
            let n = sc.obs.len();
            sc.lin.clear();
            let mut ok = true;
            let mut sq_px = 0.0;
            for (pr, cam, uv, _) in &sc.obs {
                let ps = self.pose(*pr);
                let rot = ps.rot_matrix();
                let (rl, pl) = if fej {
                    (ps.rot_fej, ps.p_fej)
                } else {
                    (rot, ps.p)
                };
                let Some(lin) = linearize(&self.cameras[*cam], uv, &rot, &ps.p, &rl, &pl, &p_f)
                else {
                    ok = false;
                    break;
                };
                let v = Self::var_of(*pr);
                let vi = sc.vars.iter().position(|x| *x == v).expect("var listed");
                sq_px += (lin.residual * self.cameras[*cam].pixel_noise_px).norm_squared();
                sc.lin.push((vi, lin));
            }
            if !ok || (sq_px / n as f64).sqrt() > tcfg.max_rms_reprojection_px {
                self.stats.triangulation_failed += 1;
                continue;
            }
            let k = sc.vars.len();
            let rows = 2 * n;
            let cols = FEAT_COLS + POSE_DIM * k + 1;
            let rcol = cols - 1;
            // F = [H_f | H_x | r], column-major, leading dimension `rows`.
            sc.feat.clear();
            sc.feat.resize(rows * cols, 0.0);
            for (o, (vi, lin)) in sc.lin.iter().enumerate() {
                for rr in 0..2 {
                    let row = 2 * o + rr;
                    for c in 0..FEAT_COLS {
                        sc.feat[c * rows + row] = lin.h_feat[(rr, c)];
                    }
                    for c in 0..POSE_DIM {
                        sc.feat[(FEAT_COLS + POSE_DIM * vi + c) * rows + row] = lin.h_pose[(rr, c)];
                    }
                    sc.feat[rcol * rows + row] = lin.residual[rr];
                }
            }
            // Nullspace projection: Householder on the three H_f columns.
            sc.refl.clear();
            sc.refl.resize(FEAT_COLS * rows, 0.0);
            let mut taus = [0.0; FEAT_COLS];
            for (j, tau) in taus.iter_mut().enumerate() {
                *tau = householder_step(
                    &mut sc.feat,
                    rows,
                    cols,
                    j,
                    rows,
                    &mut sc.refl[j * rows..(j + 1) * rows],
                );
            }
            let m = rows - FEAT_COLS;
            if m == 0 {
                continue;
            }
            // χ² gate: S = [Qᵀ (H_x P H_xᵀ) Q]_{3.., 3..} + I.
            let cov = self.cov.as_ref().expect("initialized");
            sc.pblk.clear();
            for a in 0..k {
                for b in 0..k {
                    sc.pblk.push(pose_block(cov, sc.vars[a], sc.vars[b]));
                }
            }
            // T = P H_xᵀ, as 6×2 blocks (var a, observation s).
            sc.t.clear();
            for a in 0..k {
                for (vs, lin) in &sc.lin {
                    sc.t.push(sc.pblk[a * k + vs] * lin.h_pose.transpose());
                }
            }
            sc.a.clear();
            sc.a.resize(rows * rows, 0.0);
            for (r, (vr, lr)) in sc.lin.iter().enumerate() {
                for s in 0..n {
                    let blk = lr.h_pose * sc.t[vr * n + s];
                    for (i, j) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        sc.a[(2 * s + j) * rows + 2 * r + i] = blk[(i, j)];
                    }
                }
            }
            for (j, tau) in taus.iter().enumerate() {
                apply_reflection(
                    &mut sc.a,
                    rows,
                    rows,
                    j,
                    &sc.refl[j * rows..(j + 1) * rows][..rows - j],
                    *tau,
                );
            }
            // (Qᵀ A)ᵀ = Aᵀ Q = A Q; reflect again from the left.
            sc.at.clear();
            sc.at.resize(rows * rows, 0.0);
            for c in 0..rows {
                for r in 0..rows {
                    sc.at[r * rows + c] = sc.a[c * rows + r];
                }
            }
            for (j, tau) in taus.iter().enumerate() {
                apply_reflection(
                    &mut sc.at,
                    rows,
                    rows,
                    j,
                    &sc.refl[j * rows..(j + 1) * rows][..rows - j],
                    *tau,
                );
            }
            for i in FEAT_COLS..rows {
                sc.at[i * rows + i] += 1.0;
            }
            sc.rv.clear();
            sc.rv
                .extend_from_slice(&sc.feat[rcol * rows + FEAT_COLS..rcol * rows + rows]);
            let chi2 = cholesky_mahalanobis(
                &mut sc.at[FEAT_COLS * rows + FEAT_COLS..],
                rows,
                m,
                &mut sc.rv,
            );
            let thr = self.config.chi2_multiplier * self.chi2.quantile(m);
            match chi2 {
                Some(chi2) if chi2.is_finite() && chi2 <= thr => {
                    summary.features += 1;
                    if has_loop {
                        summary.loop_obs += 1;
                        if let Some(i) = outcome_at {
                            self.loop_outcomes[i].result = LoopObsResult::Used;
                        }
                    }
                    let data_start = sc.acc_data.len();
                    for c in FEAT_COLS..cols {
                        sc.acc_data
                            .extend_from_slice(&sc.feat[c * rows + FEAT_COLS..c * rows + rows]);
                    }
                    sc.acc.push(Accepted {
                        var_start: sc.acc_vars.len(),
                        num_vars: k,
                        rows: m,
                        data_start,
                        first_col: 0,
                    });
                    sc.acc_vars.extend_from_slice(&sc.vars);
                }
                _ => {
                    summary.chi2_rejected += 1;
                    self.stats.chi2_rejected += 1;
                    if has_loop && let Some(i) = outcome_at {
                        self.loop_outcomes[i].result = LoopObsResult::Chi2;
                    }
                }
            }
        }
        if sc.acc.is_empty() {
            return Ok(());
        }
        // Union of the involved variables in state order (clones, then keyframes).
        sc.all_vars.clear();
        sc.all_vars.extend_from_slice(&sc.acc_vars);
        sc.all_vars.sort_unstable_by_key(|v| var_key(*v));
        sc.all_vars.dedup();
        let q = POSE_DIM * sc.all_vars.len();
        let col_of = |all: &[StateVar], v: StateVar| -> usize {
            POSE_DIM
                * all
                    .binary_search_by_key(&var_key(v), |x| var_key(*x))
                    .expect("listed")
        };
        for f in sc.acc.iter_mut() {
            f.first_col = sc.acc_vars[f.var_start..f.var_start + f.num_vars]
                .iter()
                .map(|v| col_of(&sc.all_vars, *v))
                .min()
                .unwrap_or(0);
        }
        sc.acc.sort_by_key(|f| f.first_col);
        let total: usize = sc.acc.iter().map(|f| f.rows).sum();
        let ncols = q + 1;
        sc.stack.clear();
        sc.stack.resize(total * ncols, 0.0);
        sc.row_end.clear();
        sc.row_end.resize(q, 0);
        let mut row = 0;
        for f in &sc.acc {
            let fcols = POSE_DIM * f.num_vars + 1;
            for c in 0..fcols {
                let dst_col = if c + 1 == fcols {
                    q
                } else {
                    col_of(&sc.all_vars, sc.acc_vars[f.var_start + c / POSE_DIM]) + c % POSE_DIM
                };
                let src = &sc.acc_data[f.data_start + c * f.rows..f.data_start + (c + 1) * f.rows];
                sc.stack[dst_col * total + row..dst_col * total + row + f.rows]
                    .copy_from_slice(src);
            }
            row += f.rows;
            // Columns from this track's first on may have rows up to `row`.
            for e in &mut sc.row_end[f.first_col..] {
                *e = row;
            }
        }
        let out_rows = if total > q {
            sc.v.clear();
            sc.v.resize(total, 0.0);
            let ends = &sc.row_end;
            householder_triangularize(
                &mut sc.stack,
                total,
                total,
                ncols,
                q,
                |j| ends[j],
                &mut sc.v,
            );
            q
        } else {
            total
        };
        summary.rows = out_rows;
        let at = |c: usize, r: usize| sc.stack[c * total + r];
        if !(0..ncols).all(|c| (0..out_rows).all(|r| at(c, r).is_finite())) {
            return Err(EstimatorError::Covariance(
                CovarianceError::NotPositiveDefinite,
            ));
        }
        let jac = SparseJacobian {
            rows: out_rows,
            blocks: sc
                .all_vars
                .iter()
                .enumerate()
                .map(|(j, v)| {
                    (
                        *v,
                        DMatrix::from_fn(out_rows, POSE_DIM, |r, c| at(POSE_DIM * j + c, r)),
                    )
                })
                .collect(),
        };
        let r = DVector::from_fn(out_rows, |i, _| at(q, i));
        let cov = self.cov.as_mut().expect("initialized");
        let corr = cov.update(&jac, &r, 1.0)?;
        let finite = corr.imu.iter().all(|v| v.is_finite())
            && corr.clones.iter().all(|c| c.iter().all(|v| v.is_finite()))
            && corr
                .keyframes
                .iter()
                .all(|(_, c)| c.iter().all(|v| v.is_finite()));
        if !finite {
            return Err(EstimatorError::Covariance(
                CovarianceError::NotPositiveDefinite,
            ));
        }
        let mut imu_dx = SMatrix::<f64, IMU_DIM, 1>::zeros();
        imu_dx.copy_from(&corr.imu);
        propagation::apply_correction(&mut self.imu, &imu_dx);
        for (c, d) in self.clones.iter_mut().zip(&corr.clones) {
            c.apply(&SMatrix::<f64, 6, 1>::from_iterator(d.iter().copied()));
        }
        for (k, d) in &corr.keyframes {
            if let Some(kf) = self.keyframes.get_mut(*k) {
                kf.apply(&SMatrix::<f64, 6, 1>::from_iterator(d.iter().copied()));
            }
        }
        self.stats.updates += 1;
        self.stats.features_used += summary.features as u64;
        self.stats.keyframe_obs_used += summary.loop_obs as u64;
        Ok(())
    }
}

/// Columns of the feature Jacobian `H_f`.
const FEAT_COLS: usize = 3;

/// Sort key of a pose variable in the stacked update: clones in window
/// order, then keyframes.
fn var_key(v: StateVar) -> (u8, usize) {
    match v {
        StateVar::Imu => (0, 0),
        StateVar::Clone(i) => (1, i),
        StateVar::Keyframe(k) => (2, k),
    }
}

/// The 6×6 covariance block of two pose variables (clone blocks straight
/// from `P_AA`, keyframe blocks through [`Covariance::block`]).
fn pose_block(cov: &Covariance, a: StateVar, b: StateVar) -> Matrix6<f64> {
    match (a, b) {
        (StateVar::Clone(_), StateVar::Clone(_)) => cov
            .p_aa()
            .fixed_view::<POSE_DIM, POSE_DIM>(cov.offset(a), cov.offset(b))
            .into_owned(),
        _ => {
            let blk = cov.block(a, b);
            Matrix6::from_fn(|i, j| blk[(i, j)])
        }
    }
}

/// One χ²-accepted track in [`UpdateScratch`].
#[derive(Clone, Copy, Debug)]
struct Accepted {
    var_start: usize,
    num_vars: usize,
    rows: usize,
    data_start: usize,
    first_col: usize,
}

/// Buffers reused by every update (cleared, never shrunk).
#[derive(Default)]
struct UpdateScratch {
    obs: Vec<(PoseRef, usize, Vector2<f64>, Vector2<f64>)>,
    bearings: Vec<BearingObs>,
    vars: Vec<StateVar>,
    lin: Vec<(usize, LinearizedObs)>,
    feat: Vec<f64>,
    refl: Vec<f64>,
    pblk: Vec<Matrix6<f64>>,
    t: Vec<SMatrix<f64, POSE_DIM, 2>>,
    a: Vec<f64>,
    at: Vec<f64>,
    rv: Vec<f64>,
    acc: Vec<Accepted>,
    acc_vars: Vec<StateVar>,
    acc_data: Vec<f64>,
    all_vars: Vec<StateVar>,
    stack: Vec<f64>,
    row_end: Vec<usize>,
    v: Vec<f64>,
}

#[derive(Clone, Copy, Debug, Default)]
struct UpdateSummary {
    features: usize,
    chi2_rejected: usize,
    rows: usize,
    loop_obs: usize,
}
