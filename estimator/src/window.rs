//! The state's means: the IMU state with the first estimate its propagation
//! is linearized at, the sliding window of clones and the keyframe poses,
//! each with the first estimate its measurement Jacobians use under FEJ.
//!
//! The covariance of the same variables lives in [`crate::covariance`]; the
//! two are kept in step by the conductor ([`crate::Estimator`]): a clone is
//! pushed here when the covariance is augmented, removed when it is
//! marginalized or promoted, and an update's [`Correction`] is applied to
//! every mean by the one [`Window::apply`].
//!
//! **First estimates.** A clone's `rot_fej`/`p_fej` are its values when it
//! was cloned (before any update); a keyframe keeps those of the clone it
//! came from. `imu_fej` is the IMU prior at the last image (before its
//! update), the linearization point of the next interval's `Φ`.

use nalgebra::{Matrix3, SVector, UnitQuaternion, Vector2, Vector3};

use crate::calibration::CalibrationState;
use crate::camera::CameraModel;
use crate::covariance::{Correction, IMU_DIM, POSE_DIM, StateVar};
use crate::propagation::{self, Kinematic};
use crate::report::KeyframeInfo;
use crate::triangulation::BearingObs;
use crate::types::{FeatureObservation, ImuState};

/// A clone's or keyframe's pose estimate, its first estimate and (for
/// keyframe selection and the loop database) what its camera 0 saw.
#[derive(Clone, Debug)]
pub(crate) struct PoseState {
    /// IMU-clock time (ns).
    pub t_ns: i64,
    /// `rot_world_from_imu` estimate.
    pub rot: UnitQuaternion<f64>,
    /// `p_imu_in_world` estimate (m).
    pub p: Vector3<f64>,
    /// First estimate of the rotation (FEJ linearization point).
    pub rot_fej: Matrix3<f64>,
    /// First estimate of the position.
    pub p_fej: Vector3<f64>,
    /// Camera-0 observations of this image (emptied for a keyframe once a
    /// newer keyframe exists: see [`Window::push_keyframe`]).
    pub cam0_obs: Vec<FeatureObservation>,
    /// Bias-corrected angular rate (IMU frame) at the image, as estimated
    /// when cloned (the time-offset Jacobian's image velocity).
    pub omega_imu: Vector3<f64>,
    /// World velocity at the image, as estimated when cloned.
    pub v_world: Vector3<f64>,
    /// The time-offset estimate the pose was cloned with (`t_cam − t_d`).
    pub time_offset_s: f64,
}

impl PoseState {
    /// The rotation as a matrix.
    pub fn rot_matrix(&self) -> Matrix3<f64> {
        self.rot.to_rotation_matrix().into_inner()
    }

    /// `x ⊞ δ` with `δ = [δθ, δp]` (local orientation error).
    fn apply(&mut self, d: &SVector<f64, POSE_DIM>) {
        self.rot *= UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
        self.rot.renormalize();
        self.p += Vector3::new(d[3], d[4], d[5]);
    }
}

/// Where an observation's pose lives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum PoseRef {
    /// Clone at this window position (0 = oldest).
    Clone(usize),
    /// Keyframe with this index.
    Keyframe(usize),
}

impl PoseRef {
    /// The covariance variable of this pose.
    pub fn var(self) -> StateVar {
        match self {
            PoseRef::Clone(i) => StateVar::Clone(i),
            PoseRef::Keyframe(k) => StateVar::Keyframe(k),
        }
    }
}

/// The means of the whole state (see the module docs).
pub(crate) struct Window {
    /// Current IMU state.
    pub imu: ImuState,
    /// Calibration means (the given calibration unless estimated online).
    pub calib: CalibrationState,
    /// IMU prior at the last image: the next propagation's first estimate.
    pub imu_fej: Kinematic,
    clones: Vec<PoseState>,
    clone_seqs: Vec<u64>,
    next_seq: u64,
    keyframes: Vec<PoseState>,
    /// Camera-0 observation lists of clones that left the window without
    /// becoming keyframes, cleared, for the next images (performance only:
    /// no allocation per image).
    spare_cam0_obs: Vec<Vec<FeatureObservation>>,
}

impl Window {
    /// An empty window at `imu` with the calibration `calib`.
    pub fn new(imu: ImuState, calib: CalibrationState) -> Self {
        Self {
            imu,
            calib,
            imu_fej: Kinematic::of(&imu),
            clones: Vec::new(),
            clone_seqs: Vec::new(),
            next_seq: 0,
            keyframes: Vec::new(),
            spare_cam0_obs: Vec::new(),
        }
    }

    /// Restart at `imu`: clones and keyframes are dropped (clone sequence
    /// numbers keep counting, so tracks never see a reused number).
    pub fn reset(&mut self, imu: ImuState) {
        self.imu = imu;
        self.imu_fej = Kinematic::of(&imu);
        self.clones.clear();
        self.clone_seqs.clear();
        self.keyframes.clear();
    }

    /// Where the next propagation's `Φ` is linearized: the first estimate
    /// under FEJ, else the current state.
    pub fn propagation_linearization(&self, fej: bool) -> Kinematic {
        if fej {
            self.imu_fej
        } else {
            Kinematic::of(&self.imu)
        }
    }

    /// Take the IMU state propagated to the image time `t_ns` (it is also the
    /// next first estimate) and clone its pose, with the angular rate
    /// `omega_imu` (bias-corrected, IMU frame) at that time; returns the
    /// clone's sequence number.
    pub fn push_clone(&mut self, propagated: ImuState, t_ns: i64, omega_imu: Vector3<f64>) -> u64 {
        self.imu = propagated;
        self.imu_fej = Kinematic::of(&self.imu);
        let seq = self.next_seq;
        self.next_seq += 1;
        let rot_m = self
            .imu
            .rot_world_from_imu
            .to_rotation_matrix()
            .into_inner();
        self.clones.push(PoseState {
            t_ns,
            rot: self.imu.rot_world_from_imu,
            p: self.imu.p_imu_in_world,
            rot_fej: rot_m,
            p_fej: self.imu.p_imu_in_world,
            cam0_obs: Vec::new(),
            omega_imu,
            v_world: self.imu.v_imu_in_world,
            time_offset_s: self.calib.time_offset_s,
        });
        self.clone_seqs.push(seq);
        seq
    }

    /// Record what the newest clone's camera 0 saw.
    pub fn set_newest_cam0_obs(&mut self, obs: Vec<FeatureObservation>) {
        self.clones.last_mut().expect("a clone was pushed").cam0_obs = obs;
    }

    /// Number of clones in the window.
    pub fn num_clones(&self) -> usize {
        self.clones.len()
    }

    /// Number of keyframes.
    pub fn num_keyframes(&self) -> usize {
        self.keyframes.len()
    }

    /// Keyframe `k`.
    pub fn keyframe(&self, k: usize) -> Option<&PoseState> {
        self.keyframes.get(k)
    }

    /// The newest keyframe.
    pub fn last_keyframe(&self) -> Option<&PoseState> {
        self.keyframes.last()
    }

    /// The oldest clone.
    pub fn oldest_clone(&self) -> Option<&PoseState> {
        self.clones.first()
    }

    /// Sequence number of the oldest clone when the window holds more than
    /// `window_size` clones (it leaves after this image).
    pub fn leaving_seq(&self, window_size: usize) -> Option<u64> {
        (self.clones.len() > window_size).then(|| self.clone_seqs[0])
    }

    /// Window position of the clone with sequence number `seq`, if it is
    /// still in the window.
    /// (Sequence numbers increase along the window; a clone dropped from its
    /// middle leaves a gap.)
    pub fn clone_index(&self, seq: u64) -> Option<usize> {
        let seq0 = self.clone_seqs.first().copied().unwrap_or(0);
        let i = seq.checked_sub(seq0)? as usize;
        if self.clone_seqs.get(i) == Some(&seq) {
            return Some(i);
        }
        self.clone_seqs.binary_search(&seq).ok()
    }

    /// The clone at window position `i`.
    pub fn clone_at(&self, i: usize) -> Option<&PoseState> {
        self.clones.get(i)
    }

    /// Remove the clone at window position `i`; returns its sequence number.
    pub fn remove_clone(&mut self, i: usize) -> u64 {
        let clone = self.clones.remove(i);
        self.recycle(clone);
        self.clone_seqs.remove(i)
    }

    /// Keep the observation list of `clone`, which is gone from the state,
    /// for [`Window::spare_cam0_obs`].
    pub fn recycle(&mut self, clone: PoseState) {
        self.recycle_obs(clone.cam0_obs);
    }

    /// Keep `obs`'s allocation (up to four lists) for the next image.
    fn recycle_obs(&mut self, mut obs: Vec<FeatureObservation>) {
        obs.clear();
        if self.spare_cam0_obs.len() < 4 {
            self.spare_cam0_obs.push(obs);
        }
    }

    /// An empty observation list for the next image, reusing a recycled
    /// one's allocation when there is one.
    pub fn spare_cam0_obs(&mut self) -> Vec<FeatureObservation> {
        self.spare_cam0_obs.pop().unwrap_or_default()
    }

    /// Sequence number of the clone at window position `i`.
    pub fn clone_seq(&self, i: usize) -> u64 {
        self.clone_seqs[i]
    }

    /// Remove the oldest clone; returns it with its sequence number.
    pub fn pop_oldest_clone(&mut self) -> (PoseState, u64) {
        (self.clones.remove(0), self.clone_seqs.remove(0))
    }

    /// Append a keyframe (a promoted clone).
    ///
    /// Only the newest keyframe's observations are read again (the parallax
    /// keyframe policy; the loop database keeps its own copy), so the
    /// previous newest keyframe's list goes back to the spares for the next
    /// image.
    pub fn push_keyframe(&mut self, pose: PoseState) {
        if let Some(last) = self.keyframes.last_mut() {
            let obs = std::mem::take(&mut last.cam0_obs);
            self.recycle_obs(obs);
        }
        self.keyframes.push(pose);
    }

    /// The pose an observation refers to.
    pub fn pose(&self, r: PoseRef) -> &PoseState {
        match r {
            PoseRef::Clone(i) => &self.clones[i],
            PoseRef::Keyframe(k) => &self.keyframes[k],
        }
    }

    /// World-frame bearing of the normalized point `xn` seen by camera `cam`
    /// from pose `r` (for triangulation).
    pub fn bearing(&self, r: PoseRef, cam: &CameraModel, xn: Vector2<f64>) -> BearingObs {
        let ps = self.pose(r);
        let rot = ps.rot_matrix();
        BearingObs {
            rot_world_from_cam: rot * cam.rot_cam_from_imu.transpose(),
            p_cam_in_world: ps.p + rot * cam.p_cam_in_imu,
            xn,
        }
    }

    /// Apply an update's correction to every mean it touches: the IMU state,
    /// the estimated calibration, each clone, and (full EKF only) the
    /// keyframes.
    pub fn apply(&mut self, corr: &Correction) {
        let mut imu_dx = SVector::<f64, IMU_DIM>::zeros();
        imu_dx.copy_from(&corr.imu);
        propagation::apply_correction(&mut self.imu, &imu_dx);
        for (var, d) in &corr.calib {
            self.calib.apply(*var, d.as_slice());
        }
        for (c, d) in self.clones.iter_mut().zip(&corr.clones) {
            c.apply(d);
        }
        for (k, d) in &corr.keyframes {
            if let Some(kf) = self.keyframes.get_mut(*k) {
                kf.apply(d);
            }
        }
    }

    /// Keyframe pose estimates, for plots.
    pub fn keyframe_infos(&self) -> Vec<KeyframeInfo> {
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
}
