//! Dense textbook reference of the same filter: one full `P` in the order
//! `[IMU, clones…, keyframes…]`, every operation written as the matrix
//! formula it stands for (`P ← Φ P Φᵀ + G Q Gᵀ`, `P ← J P Jᵀ`, gains
//! `K = P Hᵀ S⁻¹`), with no block bookkeeping.
#![allow(dead_code)]

use estimator::covariance::{
    Correction, Covariance, CovarianceError, IMU_DIM, KeyframeMode, POSE_DIM, SparseJacobian,
};
use nalgebra::{DMatrix, DVector, SMatrix, SVector};

use super::inputs::{MAX_CLONES, Op, SplitMix64, dense_jacobian, measurement, phi_q};

/// Which covariance formula a dense Schmidt update uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SchmidtForm {
    /// Eq. (19): `P − [[L_A S⁻¹ L_Aᵀ, L_A S⁻¹ L_Sᵀ], [·ᵀ, 0]]`.
    Eq19,
    /// Joseph form with the suboptimal gain `K = [K_A; 0]`:
    /// `(I − K H) P (I − K H)ᵀ + K R Kᵀ` (the exact covariance of the
    /// Schmidt estimator).
    Joseph,
}

/// Dense reference filter.
#[derive(Clone, Debug)]
pub struct DenseFilter {
    /// Keyframe treatment.
    pub mode: KeyframeMode,
    /// Schmidt covariance formula (ignored in the other modes).
    pub form: SchmidtForm,
    /// The full covariance.
    pub p: DMatrix<f64>,
    /// Clones in the window.
    pub num_clones: usize,
    /// Keyframes.
    pub num_keyframes: usize,
}

impl DenseFilter {
    /// IMU-only filter.
    pub fn new(
        p_imu: &SMatrix<f64, IMU_DIM, IMU_DIM>,
        mode: KeyframeMode,
        form: SchmidtForm,
    ) -> Self {
        Self {
            mode,
            form,
            p: DMatrix::from_column_slice(IMU_DIM, IMU_DIM, p_imu.as_slice()),
            num_clones: 0,
            num_keyframes: 0,
        }
    }

    fn active_dim(&self) -> usize {
        IMU_DIM + POSE_DIM * self.num_clones
    }

    fn dim(&self) -> usize {
        self.p.nrows()
    }

    /// `P ← Φ P Φᵀ + G Q Gᵀ` with the full `Φ = blockdiag(Φ_II, I)`.
    pub fn propagate(
        &mut self,
        phi: &SMatrix<f64, IMU_DIM, IMU_DIM>,
        q: &SMatrix<f64, IMU_DIM, IMU_DIM>,
    ) {
        let d = self.dim();
        let mut phi_full = DMatrix::identity(d, d);
        phi_full.view_mut((0, 0), (IMU_DIM, IMU_DIM)).copy_from(phi);
        let mut g = DMatrix::<f64>::zeros(d, IMU_DIM);
        g.view_mut((0, 0), (IMU_DIM, IMU_DIM)).fill_with_identity();
        let q = DMatrix::from_column_slice(IMU_DIM, IMU_DIM, q.as_slice());
        self.p = &phi_full * &self.p * phi_full.transpose() + &g * q * g.transpose();
    }

    /// `P ← J P Jᵀ`, `J` inserting a copy of the IMU `[δθ, δp]` after the
    /// last clone.
    pub fn augment(&mut self) {
        let (d, a) = (self.dim(), self.active_dim());
        let mut j = DMatrix::zeros(d + POSE_DIM, d);
        for r in 0..a {
            j[(r, r)] = 1.0;
        }
        for r in 0..POSE_DIM {
            j[(a + r, r)] = 1.0;
        }
        for r in a..d {
            j[(r + POSE_DIM, r)] = 1.0;
        }
        self.p = &j * &self.p * j.transpose();
        self.num_clones += 1;
    }

    /// Remove clone `i`'s rows and columns.
    pub fn marginalize(&mut self, i: usize) {
        let o = IMU_DIM + POSE_DIM * i;
        self.p = self
            .p
            .clone()
            .remove_rows(o, POSE_DIM)
            .remove_columns(o, POSE_DIM);
        self.num_clones -= 1;
    }

    /// `P ← T P Tᵀ` with the permutation `T` moving clone `i` to the end; in
    /// Exact mode its rows/columns are then zeroed (perfectly known).
    pub fn promote(&mut self, i: usize) -> usize {
        let d = self.dim();
        let o = IMU_DIM + POSE_DIM * i;
        let order: Vec<usize> = (0..d)
            .filter(|r| !(o..o + POSE_DIM).contains(r))
            .chain(o..o + POSE_DIM)
            .collect();
        let mut t = DMatrix::zeros(d, d);
        for (r, &c) in order.iter().enumerate() {
            t[(r, c)] = 1.0;
        }
        self.p = &t * &self.p * t.transpose();
        if self.mode == KeyframeMode::Exact {
            self.p.rows_mut(d - POSE_DIM, POSE_DIM).fill(0.0);
            self.p.columns_mut(d - POSE_DIM, POSE_DIM).fill(0.0);
        }
        self.num_clones -= 1;
        self.num_keyframes += 1;
        self.num_keyframes - 1
    }

    /// Textbook update; returns the correction in the same shape as
    /// [`Covariance::update`].
    pub fn update(
        &mut self,
        jac: &SparseJacobian,
        r: &DVector<f64>,
        noise_var: f64,
    ) -> Result<Correction, CovarianceError> {
        let (d, a) = (self.dim(), self.active_dim());
        let mut h = dense_jacobian(jac, self.num_clones, self.num_keyframes);
        if self.mode == KeyframeMode::Exact {
            // Perfectly known keyframes: their error is zero, H_S drops out.
            h.columns_mut(a, d - a).fill(0.0);
        }
        let m = h.nrows();
        let rmat = DMatrix::identity(m, m) * noise_var;
        let s = &h * &self.p * h.transpose() + &rmat;
        let s_inv = s
            .clone()
            .cholesky()
            .ok_or(CovarianceError::NotPositiveDefinite)?
            .inverse();
        let mut k = &self.p * h.transpose() * &s_inv;
        match (self.mode, self.form) {
            (KeyframeMode::Full, _) | (KeyframeMode::Exact, _) => {
                self.p -= &k * &s * k.transpose();
            }
            (KeyframeMode::Schmidt, SchmidtForm::Eq19) => {
                let k_a = k.rows(0, a).into_owned();
                let hp_s = &h * self.p.columns(a, d - a);
                let aa = &k_a * &s * k_a.transpose();
                let as_ = &k_a * hp_s;
                let mut delta = DMatrix::zeros(d, d);
                delta.view_mut((0, 0), (a, a)).copy_from(&aa);
                delta.view_mut((0, a), (a, d - a)).copy_from(&as_);
                delta
                    .view_mut((a, 0), (d - a, a))
                    .copy_from(&as_.transpose());
                self.p -= delta;
                k.rows_mut(a, d - a).fill(0.0);
            }
            (KeyframeMode::Schmidt, SchmidtForm::Joseph) => {
                k.rows_mut(a, d - a).fill(0.0);
                let ikh = DMatrix::identity(d, d) - &k * &h;
                self.p = &ikh * &self.p * ikh.transpose() + &k * &rmat * k.transpose();
            }
        }
        let dx = &k * r;
        let seg6 =
            |o: usize| SVector::<f64, POSE_DIM>::from_column_slice(&dx.as_slice()[o..o + POSE_DIM]);
        Ok(Correction {
            imu: SVector::from_column_slice(&dx.as_slice()[..IMU_DIM]),
            calib: Vec::new(),
            clones: (0..self.num_clones)
                .map(|i| seg6(IMU_DIM + POSE_DIM * i))
                .collect(),
            keyframes: if self.mode == KeyframeMode::Full {
                (0..self.num_keyframes)
                    .map(|kf| (kf, seg6(a + POSE_DIM * kf)))
                    .collect()
            } else {
                Vec::new()
            },
        })
    }
}

/// The operations both implementations support, for the sequence driver.
pub trait Filter {
    /// Clones in the window.
    fn clones(&self) -> usize;
    /// Keyframes.
    fn keyframes(&self) -> usize;
    /// See [`Covariance::propagate`].
    fn propagate(
        &mut self,
        phi: &SMatrix<f64, IMU_DIM, IMU_DIM>,
        q: &SMatrix<f64, IMU_DIM, IMU_DIM>,
    );
    /// See [`Covariance::augment_clone`].
    fn augment(&mut self);
    /// See [`Covariance::marginalize_clone`].
    fn marginalize(&mut self, i: usize);
    /// See [`Covariance::promote_clone_to_keyframe`].
    fn promote(&mut self, i: usize) -> usize;
    /// See [`Covariance::update`].
    fn update(
        &mut self,
        jac: &SparseJacobian,
        r: &DVector<f64>,
        nv: f64,
    ) -> Result<Correction, CovarianceError>;
    /// Dense covariance `[IMU, clones, keyframes]`.
    fn dense(&self) -> DMatrix<f64>;
}

impl Filter for Covariance {
    fn clones(&self) -> usize {
        self.num_clones()
    }
    fn keyframes(&self) -> usize {
        self.num_keyframes()
    }
    fn propagate(
        &mut self,
        phi: &SMatrix<f64, IMU_DIM, IMU_DIM>,
        q: &SMatrix<f64, IMU_DIM, IMU_DIM>,
    ) {
        Covariance::propagate(self, phi, q)
    }
    fn augment(&mut self) {
        self.augment_clone()
    }
    fn marginalize(&mut self, i: usize) {
        self.marginalize_clone(i)
    }
    fn promote(&mut self, i: usize) -> usize {
        self.promote_clone_to_keyframe(i)
    }
    fn update(
        &mut self,
        jac: &SparseJacobian,
        r: &DVector<f64>,
        nv: f64,
    ) -> Result<Correction, CovarianceError> {
        Covariance::update(self, jac, r, nv)
    }
    fn dense(&self) -> DMatrix<f64> {
        self.to_dense()
    }
}

impl Filter for DenseFilter {
    fn clones(&self) -> usize {
        self.num_clones
    }
    fn keyframes(&self) -> usize {
        self.num_keyframes
    }
    fn propagate(
        &mut self,
        phi: &SMatrix<f64, IMU_DIM, IMU_DIM>,
        q: &SMatrix<f64, IMU_DIM, IMU_DIM>,
    ) {
        DenseFilter::propagate(self, phi, q)
    }
    fn augment(&mut self) {
        DenseFilter::augment(self)
    }
    fn marginalize(&mut self, i: usize) {
        DenseFilter::marginalize(self, i)
    }
    fn promote(&mut self, i: usize) -> usize {
        DenseFilter::promote(self, i)
    }
    fn update(
        &mut self,
        jac: &SparseJacobian,
        r: &DVector<f64>,
        nv: f64,
    ) -> Result<Correction, CovarianceError> {
        DenseFilter::update(self, jac, r, nv)
    }
    fn dense(&self) -> DMatrix<f64> {
        self.p.clone()
    }
}

/// What one step of [`run`] did, passed to the checker.
#[derive(Debug)]
pub enum Step {
    /// A non-update operation.
    Other,
    /// An update and the corrections each filter returned.
    Update(Vec<Result<Correction, CovarianceError>>),
}

/// Apply `ops` to every filter in lock-step (same data for all), calling
/// `check` after each step. Filters must start identical in structure.
pub fn run<E>(
    filters: &mut [&mut dyn Filter],
    ops: &[Op],
    mut check: impl FnMut(&[&mut dyn Filter], &Step) -> Result<(), E>,
) -> Result<(), E> {
    for op in ops {
        let (clones, keyframes) = (filters[0].clones(), filters[0].keyframes());
        let step = match *op {
            Op::Propagate(seed) => {
                let (phi, q) = phi_q(&mut SplitMix64::new(seed));
                filters.iter_mut().for_each(|f| f.propagate(&phi, &q));
                Step::Other
            }
            Op::Augment if clones >= MAX_CLONES => {
                filters.iter_mut().for_each(|f| f.marginalize(0));
                Step::Other
            }
            Op::Augment => {
                filters.iter_mut().for_each(|f| f.augment());
                Step::Other
            }
            Op::Promote(_) | Op::Marginalize(_) if clones == 0 => Step::Other,
            Op::Promote(i) => {
                filters.iter_mut().for_each(|f| {
                    f.promote(i % clones);
                });
                Step::Other
            }
            Op::Marginalize(i) => {
                filters.iter_mut().for_each(|f| f.marginalize(i % clones));
                Step::Other
            }
            Op::Update(seed) => {
                let (jac, r, nv) = measurement(&mut SplitMix64::new(seed), clones, keyframes);
                Step::Update(filters.iter_mut().map(|f| f.update(&jac, &r, nv)).collect())
            }
        };
        check(filters, &step)?;
    }
    Ok(())
}

/// `max |a − b| / max(1, max |b|)` (∞ when the shapes differ).
pub fn rel_diff(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    if a.shape() != b.shape() {
        return f64::INFINITY;
    }
    (a - b).amax() / b.amax().max(1.0)
}

/// Relative difference of two corrections (∞ when their shapes differ).
pub fn correction_diff(a: &Correction, b: &Correction) -> f64 {
    if a.clones.len() != b.clones.len() || a.keyframes.len() != b.keyframes.len() {
        return f64::INFINITY;
    }
    let mut d = (a.imu - b.imu).amax() / b.imu.amax().max(1.0);
    for (x, y) in a.clones.iter().zip(&b.clones) {
        d = d.max((x - y).amax() / y.amax().max(1.0));
    }
    for ((ka, x), (kb, y)) in a.keyframes.iter().zip(&b.keyframes) {
        if ka != kb {
            return f64::INFINITY;
        }
        d = d.max((x - y).amax() / y.amax().max(1.0));
    }
    d
}
