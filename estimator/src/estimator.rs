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
//! With `measurement_jacobians = "observability_constrained"` the measurement
//! Jacobians are instead evaluated at the current estimates and then changed
//! as little as possible so that each observation's `[H_pose H_f]`
//! annihilates the unobservable directions built from the first estimates
//! ([`crate::update::constrain_to_nullspace`], Hesch et al. 2014); `Φ` stays
//! at the first estimates, so `H·Φ·N = 0` still holds exactly. It matters
//! when clones move far from their first estimates (a phone-grade IMU).
//!
//! With FEJ off all Jacobians use the current estimates. With true states
//! attached ([`Estimator::with_true_pose_jacobians`], a diagnostic) all
//! Jacobians, measurement and propagation, use those ([`crate::true_poses`]).
//!
//! The steps live in files named for them: `imu_buffer.rs` (IMU
//! samples), [`crate::propagation`] and [`crate::covariance`] (propagation,
//! cloning, the update, marginalization, promotion), `window.rs` (the
//! means and their first estimates), `tracks.rs` (track bookkeeping and
//! selection), `loop_closure.rs` (loop association), the per-feature
//! update `feature_update.rs`, the stacked update
//! `stacking.rs`, `clone_policy.rs` (which clone leaves when
//! `window_min_parallax_px` is set) and `keyframe_policy.rs`. This file is the
//! conductor that calls them in order for each image.

use std::time::Instant;

use nalgebra::{DMatrix, SMatrix, UnitQuaternion, Vector3};

use crate::calibration::{CalibrationLayout, CalibrationState};
use crate::clone_policy;
use crate::config::{EstimatorConfig, MeasurementJacobians, Variant};
use crate::covariance::{Correction, Covariance, KeyframeColumns, StateVar};
use crate::error::{EstimatorError, InputError};
use crate::feature_update::{FeatureScratch, FeatureUpdater, UpdateSummary};
use crate::imu_buffer::ImuBuffer;
use crate::keyframe_policy::should_promote;
use crate::loop_closure::LoopAssociation;
use crate::observability::LinearizationLog;
use crate::propagation::{self, Kinematic};
use crate::report::{EstimatorStats, FrameReport, FrameTiming, KeyframeInfo};
use crate::retrieval::{FeatureIdRetrieval, LoopRetrieval};
use crate::stacking::MeasurementStack;
use crate::tracks::TrackStore;
use crate::true_poses::TruePoses;
use crate::types::{Calibration, CameraFrame, FeatureObservation, ImuMeasurement, ImuState};
use crate::update::Chi2Table;
use crate::window::Window;

/// The estimator (see the module docs).
pub struct Estimator {
    config: EstimatorConfig,
    calib: Calibration,
    variant: Variant,
    /// The calibration blocks estimated online (empty: none).
    calib_layout: CalibrationLayout,
    /// The covariance owner; `None` until [`Estimator::initialize`].
    cov: Option<Covariance>,
    window: Window,
    imu_buf: ImuBuffer,
    tracks: TrackStore,
    loops: LoopAssociation,
    chi2: Chi2Table,
    stats: EstimatorStats,
    feature_scratch: FeatureScratch,
    /// The buffers of the χ² gates' keyframe columns, kept between images
    /// (performance only: a memo of one image's covariance forgets them).
    column_buffers: KeyframeColumns,
    /// What the last frame's update did with each track it evaluated.
    track_outcomes: Vec<crate::report::TrackOutcome>,
    /// The tracks selected for the current image's update (reused).
    selected: Vec<u64>,
    /// The last update's correction (performance only: its allocations are
    /// reused image after image).
    correction: Correction,
    stack: MeasurementStack,
    /// The Jacobians used, when [`Estimator::enable_linearization_log`] asked for them.
    linearization_log: Option<LinearizationLog>,
    /// The true poses, when [`Estimator::with_true_pose_jacobians`] asked
    /// for the ideal filter's Jacobians.
    true_poses: Option<Box<dyn TruePoses>>,
    /// The ideal filter's cameras, when it also knows the true calibration
    /// of the blocks estimated online ([`crate::true_poses::true_cameras`]).
    true_cameras: Option<Vec<crate::camera::CameraModel>>,
}

impl Estimator {
    /// A new, uninitialized estimator.
    pub fn new(
        config: EstimatorConfig,
        calib: Calibration,
        variant: Variant,
    ) -> Result<Self, EstimatorError> {
        config.validate()?;
        calib.validate().map_err(EstimatorError::Calibration)?;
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
            calib_layout: CalibrationLayout::new(&config.calibration, calib.cameras.len()),
            window: Window::new(zero, CalibrationState::new(&calib)),
            chi2: Chi2Table::new(config.chi2_probability),
            config,
            calib,
            variant,
            cov: None,
            imu_buf: ImuBuffer::default(),
            tracks: TrackStore::default(),
            loops: LoopAssociation::new(Box::new(retrieval)),
            stats: EstimatorStats::default(),
            feature_scratch: FeatureScratch::default(),
            column_buffers: KeyframeColumns::default(),
            track_outcomes: Vec::new(),
            selected: Vec::new(),
            correction: Correction::default(),
            stack: MeasurementStack::default(),
            linearization_log: None,
            true_poses: None,
            true_cameras: None,
        })
    }

    /// Evaluate every Jacobian, measurement and propagation, at the true
    /// states `truth` gives, and at the true calibration of the blocks
    /// estimated online when it gives one (the ideal EKF, a diagnostic: see
    /// [`crate::true_poses`]); the residuals and the means stay the filter's.
    pub fn with_true_pose_jacobians(mut self, truth: Box<dyn TruePoses>) -> Self {
        self.true_cameras = crate::true_poses::true_cameras(
            truth.as_ref(),
            &self.calib_layout,
            &self.window.calib.cameras,
        );
        self.true_poses = Some(truth);
        self
    }

    /// Replace the loop retrieval (default: [`FeatureIdRetrieval`] on camera 0).
    pub fn with_retrieval(mut self, r: Box<dyn LoopRetrieval + Send>) -> Self {
        self.loops.set_retrieval(r);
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
    /// keyframes and tracks are cleared; buffered IMU samples are kept. The
    /// calibration restarts at the one the filter was given, with its prior
    /// (`config.calibration`) when estimated online.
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
        self.cov = Some(Covariance::with_calibration(
            p_imu,
            self.calib_layout.clone(),
            &self.calib_layout.prior_variances(&self.config.calibration),
            self.variant.keyframe_mode(),
        ));
        self.window.reset(state);
        self.window.calib = CalibrationState::new(&self.calib);
        self.tracks.clear();
        self.loops.forget_used();
        self.imu_buf.prune(state.t_ns);
        Ok(())
    }

    /// Current IMU state.
    pub fn state(&self) -> &ImuState {
        &self.window.imu
    }

    /// True after [`Estimator::initialize`].
    pub fn is_initialized(&self) -> bool {
        self.cov.is_some()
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
            Some(c) => c.imu_block(),
            None => SMatrix::zeros(),
        }
    }

    /// The calibration means: the camera models and the time offset the
    /// filter uses now (the given calibration unless estimated online).
    pub fn calibration(&self) -> &CalibrationState {
        &self.window.calib
    }

    /// The calibration blocks estimated online, in state order.
    pub fn calibration_layout(&self) -> &CalibrationLayout {
        &self.calib_layout
    }

    /// The marginal covariance of the online-calibration blocks, in layout
    /// order (`None` before initialization or without online calibration).
    pub fn calibration_covariance(&self) -> Option<DMatrix<f64>> {
        let cov = self.cov.as_ref()?;
        if self.calib_layout.is_empty() {
            return None;
        }
        let vars: Vec<StateVar> = self
            .calib_layout
            .blocks()
            .iter()
            .map(|(v, _)| StateVar::Calib(*v))
            .collect();
        Some(cov.marginal(&vars))
    }

    /// Covariance of the current IMU pose `[δθ, δp]`.
    pub fn pose_covariance(&self) -> SMatrix<f64, 6, 6> {
        self.imu_covariance().fixed_view::<6, 6>(0, 0).into_owned()
    }

    /// Record, from now on, the propagation transitions and the projected
    /// pose Jacobians of up to `max_tracks` accepted clone-only features, for
    /// the FEJ observability check ([`crate::observability`]). Off by
    /// default; it does not change the estimates.
    pub fn enable_linearization_log(&mut self, max_tracks: usize) {
        self.linearization_log = Some(LinearizationLog::new(self.calib.gravity(), max_tracks));
    }

    /// The record started by [`Estimator::enable_linearization_log`].
    pub fn linearization_log(&self) -> Option<&LinearizationLog> {
        self.linearization_log.as_ref()
    }

    /// Keyframe pose estimates.
    pub fn keyframes(&self) -> Vec<KeyframeInfo> {
        self.window.keyframe_infos()
    }

    /// Buffer one IMU sample. NaN/inf and non-increasing timestamps are
    /// rejected (counted) and leave the estimator untouched.
    pub fn feed_imu(&mut self, m: &ImuMeasurement) -> Result<(), InputError> {
        let initialized = self.cov.is_some();
        self.imu_buf.push(
            m,
            self.config.max_imu_gap_s,
            initialized,
            &mut self.stats.skipped,
        )
    }

    /// What became of the keyframe observations of the tracks the last
    /// frame's update evaluated (for audits of loop closures against truth),
    /// in evaluation order; empty when that update failed as a whole. The
    /// list lives in the estimator, which reuses it from frame to frame: it
    /// is the last `feed_frame`'s until the next one starts.
    pub fn loop_outcomes(&self) -> &[crate::report::LoopObsOutcome] {
        self.loops.outcomes()
    }

    /// What the last frame's update did with each track it evaluated, in
    /// evaluation order (empty before the first update). When that update
    /// failed as a whole (`stats().skipped.rejected_updates`), none of them
    /// entered the state, whatever they say.
    pub fn track_outcomes(&self) -> &[crate::report::TrackOutcome] {
        &self.track_outcomes
    }

    /// Process one image (see the module docs).
    pub fn feed_frame(&mut self, f: &CameraFrame) -> Result<FrameReport, EstimatorError> {
        let t0 = Instant::now();
        // This frame's keyframe-observation outcomes start empty
        // (`Estimator::loop_outcomes`).
        self.loops.discard_outcomes();
        let t_imu = self.check_frame(f)?;
        // 1. Propagation and cloning.
        let (seq, max_imu_gap_s) = self.propagate_and_clone(t_imu)?;
        let t_prop = Instant::now();
        // 2. Track bookkeeping.
        let mut cam0_obs = self.window.spare_cam0_obs();
        self.tracks.add_frame(
            f,
            seq,
            &self.window.calib.cameras,
            &mut self.stats.skipped,
            &mut cam0_obs,
        );
        // 3. Loop-closure query and association.
        let loop_keyframe = self.associate_loops(t_imu, seq, &cam0_obs);
        self.window.set_newest_cam0_obs(cam0_obs);
        let t_loop = Instant::now();
        // 4. Update with the tracks that ended or span the window (none
        // spans it when the previous clone leaves instead of the oldest).
        let dropping = self.clone_to_drop();
        let leaving = match dropping {
            Some(_) => None,
            None => self.window.leaving_seq(self.config.window_size),
        };
        let mut selected = std::mem::take(&mut self.selected);
        self.tracks.select(
            seq,
            leaving,
            self.config.max_features_per_update,
            &mut selected,
        );
        let update = self.update_tracks(&selected);
        if update.is_err() {
            self.stats.skipped.rejected_updates += 1;
            self.loops.discard_outcomes();
        }
        self.tracks.cleanup(&selected, seq);
        self.selected = selected;
        let t_upd = Instant::now();
        // 5. Marginalize the previous clone (too little parallax) or
        // marginalize / promote the oldest.
        if let Some(i) = dropping {
            self.drop_clone(i);
        }
        self.marginalize_or_promote();
        let u = update?;
        let t_end = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        Ok(FrameReport {
            t_ns: t_imu,
            timing: FrameTiming {
                propagation_ms: ms(t0, t_prop),
                loop_ms: ms(t_prop, t_loop),
                update_ms: ms(t_loop, t_upd),
                keyframe_ms: ms(t_upd, t_end),
                total_ms: ms(t0, t_end),
            },
            features_used: u.features,
            chi2_rejected: u.chi2_rejected,
            update_rows: u.rows,
            loop_keyframe,
            loop_observations_used: u.loop_obs,
            num_keyframes: self.window.num_keyframes(),
            num_clones: self.window.num_clones(),
            max_imu_gap_s,
        })
    }

    /// The frame's IMU-clock time, after the checks that skip a frame
    /// (counted): not initialized, not after the state, unknown camera.
    fn check_frame(&mut self, f: &CameraFrame) -> Result<i64, EstimatorError> {
        if self.cov.is_none() {
            self.stats.skipped.frames_not_initialized += 1;
            return Err(EstimatorError::NotInitialized);
        };
        let offset_ns = (self.window.calib.time_offset_s * 1e9).round() as i64;
        let t_imu = f.t_ns.saturating_sub(offset_ns);
        if t_imu <= self.window.imu.t_ns {
            self.stats.skipped.frames_out_of_order += 1;
            return Err(EstimatorError::FrameOutOfOrder {
                t_imu_ns: t_imu,
                state_ns: self.window.imu.t_ns,
            });
        }
        let num_cameras = self.window.calib.cameras.len();
        if f.cameras.len() > num_cameras {
            self.stats.skipped.frames_bad_camera += 1;
            return Err(EstimatorError::CameraIndexOutOfRange {
                index: f.cameras.len() - 1,
                num_cameras,
            });
        }
        Ok(t_imu)
    }

    /// The unseen motion of an IMU gap longer than `max_imu_gap_s`
    /// ([`propagation::GapNoise`]): the spread of the recent measurements.
    fn gap_noise(&self) -> propagation::GapNoise {
        let (gyro_sigma, accel_sigma) = self.imu_buf.motion_spread();
        propagation::GapNoise {
            threshold_s: self.config.max_imu_gap_s,
            gyro_sigma,
            accel_sigma,
        }
    }

    /// Propagate mean and covariance to `t_imu` and clone the pose
    /// (§III-A.1, eq. 12). Returns the clone's sequence number and the
    /// longest IMU gap bridged (s).
    fn propagate_and_clone(&mut self, t_imu: i64) -> Result<(u64, f64), EstimatorError> {
        let fej_start = self
            .window
            .propagation_linearization(self.config.first_estimate_jacobians);
        let prop = match propagation::propagate(
            &self.window.imu,
            &fej_start,
            self.imu_buf.samples(),
            t_imu,
            &self.calib.gravity(),
            &self.calib.imu,
            self.config.max_imu_gap_s,
            &self.gap_noise(),
            self.true_poses.as_deref(),
            (self.calib_layout.imu_dim() > 0).then_some(&self.window.calib.imu),
        ) {
            Ok(p) => p,
            Err(e) => {
                self.stats.skipped.frames_no_imu += 1;
                return Err(e.into());
            }
        };
        let phi_calib_finite = prop
            .phi_calib
            .is_none_or(|p| p.iter().all(|v| v.is_finite()));
        if !prop.state.is_finite()
            || !prop.phi.iter().chain(prop.q.iter()).all(|v| v.is_finite())
            || !phi_calib_finite
        {
            self.stats.skipped.rejected_updates += 1;
            return Err(EstimatorError::NonFinitePropagation { t_imu_ns: t_imu });
        }
        let cov = self.cov.as_mut().expect("checked by check_frame");
        match &prop.phi_calib {
            Some(phi_calib) => cov.propagate_calibrated(&prop.phi, phi_calib, &prop.q),
            None => cov.propagate(&prop.phi, &prop.q),
        }
        cov.augment_clone();
        let (gyro, accel) = propagation::sample_at(self.imu_buf.samples(), t_imu);
        let omega_imu = match &prop.phi_calib {
            Some(_) => {
                let s = &prop.state;
                self.window
                    .calib
                    .imu
                    .correct(&gyro, &accel, &s.gyro_bias, &s.accel_bias)
                    .0
            }
            None => gyro - prop.state.gyro_bias,
        };
        let seq = self.window.push_clone(prop.state, t_imu, omega_imu);
        if let Some(log) = &mut self.linearization_log {
            // The state this image's Jacobians are linearized at: the prior
            // (the clone's first estimate), or the truth for the ideal filter.
            let at = match &self.true_poses {
                Some(t) => Kinematic::of(&t.imu_state_at(t_imu)),
                None => Kinematic::of(&prop.state),
            };
            log.record_image(seq, &prop.phi, at);
        }
        self.imu_buf.prune(t_imu);
        self.stats.frames += 1;
        self.cov.as_ref().expect("initialized").check_health()?;
        Ok((seq, prop.max_gap_s))
    }

    /// Query the keyframe database (keyframe variants with loop closure on)
    /// and attach keyframe observations; the keyframe matched, if any.
    fn associate_loops(
        &mut self,
        t_imu: i64,
        seq: u64,
        cam0_obs: &[FeatureObservation],
    ) -> Option<usize> {
        let lc = &self.config.loop_closure;
        if !(self.variant.uses_keyframes() && lc.enabled && self.window.num_keyframes() > 0) {
            return None;
        }
        self.loops.query_and_attach(
            t_imu,
            seq,
            cam0_obs,
            (lc.exclude_recent_s * 1e9) as i64,
            &self.window,
            &mut self.tracks,
            &self.window.calib.cameras[0],
            &mut self.stats,
        )
    }

    /// The per-feature update of every track in `ids`, then one stacked,
    /// compressed covariance update (eq. 13-19) and its correction applied
    /// to the means.
    fn update_tracks(&mut self, ids: &[u64]) -> Result<UpdateSummary, EstimatorError> {
        let mut summary = UpdateSummary::default();
        let cov = self.cov.as_ref().expect("initialized");
        let mut updater = FeatureUpdater {
            window: &self.window,
            cameras: &self.window.calib.cameras,
            calibration: &self.calib_layout,
            cov,
            columns: cov.column_memo(std::mem::take(&mut self.column_buffers)),
            tcfg: &self.config.triangulation,
            fej: self.config.first_estimate_jacobians,
            constrained: self.config.measurement_jacobians
                == MeasurementJacobians::ObservabilityConstrained,
            gravity: self.calib.gravity(),
            uses_keyframes: self.variant.uses_keyframes(),
            max_loop_px: self.config.loop_closure.max_pixel_residual,
            chi2_multiplier: self.config.chi2_multiplier,
            true_poses: self.true_poses.as_deref(),
            true_cameras: self.true_cameras.as_deref(),
        };
        self.stack.clear();
        self.track_outcomes.clear();
        for id in ids {
            let Some(track) = self.tracks.get(id) else {
                continue;
            };
            let (result, observations) = updater.process(
                *id,
                track,
                &mut self.feature_scratch,
                &mut self.chi2,
                &mut self.loops,
                &mut self.stack,
                &mut self.stats,
                &mut summary,
            );
            self.track_outcomes.push(crate::report::TrackOutcome {
                track_id: *id,
                observations,
                result,
            });
        }
        self.column_buffers = updater.columns.into_buffers();
        self.log_linearization();
        if self.stack.is_empty() {
            return Ok(summary);
        }
        let stacked_rows = self.stack.rows();
        let (jac, r) = self
            .stack
            .compress()
            .ok_or(EstimatorError::NonFiniteMeasurement { rows: stacked_rows })?;
        summary.rows = jac.rows;
        let cov = self.cov.as_mut().expect("initialized");
        cov.update_into(jac, r, 1.0, &mut self.correction)?;
        let corr = &self.correction;
        cov.check_health()?;
        let finite = corr.imu.iter().all(|v| v.is_finite())
            && corr
                .calib
                .iter()
                .all(|(_, c)| c.iter().all(|v| v.is_finite()))
            && corr.clones.iter().all(|c| c.iter().all(|v| v.is_finite()))
            && corr
                .keyframes
                .iter()
                .all(|(_, c)| c.iter().all(|v| v.is_finite()));
        if !finite {
            return Err(EstimatorError::NonFiniteCorrection);
        }
        self.window.apply(corr);
        self.stats.updates += 1;
        self.stats.features_used += summary.features as u64;
        self.stats.keyframe_obs_used += summary.loop_obs as u64;
        Ok(summary)
    }

    /// Hand this image's accepted clone-only features to the linearization
    /// log, if one is kept.
    fn log_linearization(&mut self) {
        let Some(log) = self.linearization_log.as_mut() else {
            return;
        };
        for (vars, h_x) in self.stack.accepted() {
            let seqs: Option<Vec<u64>> = vars
                .iter()
                .map(|v| match v {
                    StateVar::Clone(i) => Some(self.window.clone_seq(*i)),
                    _ => None,
                })
                .collect();
            if let Some(seqs) = seqs {
                log.record_track(seqs, h_x);
            }
        }
    }

    /// The window position of the previous image's clone when
    /// `window_min_parallax_px` says it adds too little parallax against the
    /// clone before it ([`crate::clone_policy`]); `None` to keep it.
    fn clone_to_drop(&self) -> Option<usize> {
        let n = self.window.num_clones();
        if self.config.window_min_parallax_px.is_none() || n < 3 {
            return None;
        }
        let older = self.window.clone_at(n - 3)?;
        let newer = self.window.clone_at(n - 2)?;
        let cam0 = &self.window.calib.cameras[0];
        (!clone_policy::keeps_clone(&self.config, cam0, older, newer)).then_some(n - 2)
    }

    /// Marginalize the clone at window position `i` and forget its
    /// observations.
    fn drop_clone(&mut self, i: usize) {
        let Some(cov) = self.cov.as_mut() else {
            return;
        };
        cov.marginalize_clone(i);
        let seq = self.window.remove_clone(i);
        self.tracks.forget_clone(seq);
        self.stats.clones_dropped += 1;
    }

    /// Move every clone beyond the window size out of the window: promoted
    /// to a keyframe (and handed to the loop database) or marginalized.
    fn marginalize_or_promote(&mut self) {
        let Some(cov) = self.cov.as_mut() else {
            return;
        };
        while self.window.num_clones() > self.config.window_size {
            let oldest = self.window.oldest_clone().expect("window not empty");
            let promote = should_promote(
                &self.config,
                self.variant.uses_keyframes(),
                self.window.last_keyframe(),
                oldest,
            );
            let (clone, seq) = self.window.pop_oldest_clone();
            if promote {
                let k = cov.promote_clone_to_keyframe(0);
                self.loops.on_keyframe(k, clone.t_ns, &clone.cam0_obs);
                self.window.push_keyframe(clone);
                self.stats.keyframes += 1;
            } else {
                cov.marginalize_clone(0);
                self.window.recycle(clone);
            }
            self.tracks.forget_clone(seq);
        }
    }
}
