//! The covariance owner (API skeleton; implementation in progress).
#![allow(missing_docs, unused_variables)]

use nalgebra::{DMatrix, DVector, SMatrix, SVector};

/// Dimension of the IMU error state `[δθ, δp, δv, δb_g, δb_a]`.
pub const IMU_DIM: usize = 15;
/// Dimension of a pose error `[δθ, δp]` (clones and keyframes).
pub const POSE_DIM: usize = 6;

/// A block of the state vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StateVar {
    Imu,
    Clone(usize),
    Keyframe(usize),
}

/// How keyframe states are treated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KeyframeMode {
    Full,
    Schmidt,
    Exact,
}

/// Jacobian of a stacked measurement, stored by the few blocks it touches.
#[derive(Clone, Debug)]
pub struct SparseJacobian {
    pub rows: usize,
    pub blocks: Vec<(StateVar, DMatrix<f64>)>,
}

/// The error-state correction an update produced.
#[derive(Clone, Debug)]
pub struct Correction {
    pub imu: SVector<f64, IMU_DIM>,
    pub clones: Vec<SVector<f64, POSE_DIM>>,
    pub keyframes: Vec<(usize, SVector<f64, POSE_DIM>)>,
}

#[derive(Debug, thiserror::Error)]
pub enum CovarianceError {
    #[error("innovation covariance is not positive definite")]
    NotPositiveDefinite,
}

pub struct Covariance;

impl Covariance {
    pub fn new(p_imu: &SMatrix<f64, IMU_DIM, IMU_DIM>, mode: KeyframeMode) -> Self {
        todo!()
    }
    pub fn mode(&self) -> KeyframeMode {
        todo!()
    }
    pub fn num_clones(&self) -> usize {
        todo!()
    }
    pub fn num_keyframes(&self) -> usize {
        todo!()
    }
    pub fn active_dim(&self) -> usize {
        todo!()
    }
    pub fn propagate(
        &mut self,
        phi_imu: &SMatrix<f64, IMU_DIM, IMU_DIM>,
        q_imu: &SMatrix<f64, IMU_DIM, IMU_DIM>,
    ) {
        todo!()
    }
    pub fn augment_clone(&mut self) {
        todo!()
    }
    pub fn marginalize_clone(&mut self, index: usize) {
        todo!()
    }
    pub fn promote_clone_to_keyframe(&mut self, index: usize) -> usize {
        todo!()
    }
    pub fn block(&self, a: StateVar, b: StateVar) -> DMatrix<f64> {
        todo!()
    }
    pub fn marginal(&self, vars: &[StateVar]) -> DMatrix<f64> {
        todo!()
    }
    pub fn update(
        &mut self,
        jacobian: &SparseJacobian,
        residual: &DVector<f64>,
        noise_var: f64,
    ) -> Result<Correction, CovarianceError> {
        todo!()
    }
    pub fn to_dense(&self) -> DMatrix<f64> {
        todo!()
    }
    pub fn p_ss_bytes(&self) -> usize {
        todo!()
    }
}
