//! The update's factors (`Covariance::gain`) and the buffers the update
//! reuses from image to image, so that a steady stream of updates of the
//! same shape allocates nothing. Every product is the same nalgebra call as
//! before on the same operands (`gemm` into a buffer is what `*` does into a
//! fresh matrix), so the bits do not change (`tests/bit_identical.rs`).

use nalgebra::{Cholesky, DMatrix, DVector};

use super::{
    Covariance, CovarianceError, KeyframeColumns, KeyframeMode, POSE_DIM, StateVar, symmetrize,
};
use crate::gemm::{ColMajorMut, mul_nt_into};
use crate::kernels::{fit, fit_vec, solve_lower_in_place, tr_solve_lower_in_place};

/// The factors of one update (see [`Covariance::gain`]).
pub(super) struct Gain {
    /// Cholesky factor `C` of `S` (lower triangle; the upper one is not
    /// read).
    pub c_l: DMatrix<f64>,
    /// `W_Aᵀ = C⁻¹ L_Aᵀ`.
    pub w_at: DMatrix<f64>,
    /// `v = C⁻¹ r`.
    pub v: DVector<f64>,
    /// `Z = S⁻¹ L_Aᵀ`, when a keyframe's cross-covariance needs it (not
    /// computed without stored keyframes, where no `P_AS` exists to update).
    pub z: Option<DMatrix<f64>>,
    /// `δx_A`.
    pub dx_a: DVector<f64>,
}

/// Buffers of [`Covariance::update`], of propagation's two products and of
/// the `P_AA` rebuilds of cloning and marginalization, kept between calls
/// (performance only; their contents never carry over: each is overwritten
/// before it is read).
#[derive(Clone, Debug, Default)]
pub(super) struct UpdateScratch {
    /// The compacted variables, their block order and `H_c`.
    pub vars: Vec<StateVar>,
    pub order: Vec<usize>,
    pub h_c: DMatrix<f64>,
    p_qq: DMatrix<f64>,
    keyframe_cols: KeyframeColumns,
    hp: DMatrix<f64>,
    pub s: DMatrix<f64>,
    p_aq: DMatrix<f64>,
    l_a: DMatrix<f64>,
    w_at: DMatrix<f64>,
    pub w_a: DMatrix<f64>,
    v: DVector<f64>,
    z: DMatrix<f64>,
    dx_a: DVector<f64>,
    /// `F = Zᵀ H_c` and the split of its columns (Schmidt).
    pub f: DMatrix<f64>,
    pub active: Vec<(usize, usize)>,
    pub keyframes: Vec<(usize, usize)>,
    /// Propagation's `Φ P_AA(IMU rows, :)` and `P_AA(:, IMU cols) Φᵀ`.
    pub prop_top: DMatrix<f64>,
    pub prop_left: DMatrix<f64>,
    /// Square matrices `P_AA` was kept in before cloning or marginalizing
    /// changed its size (the window alternates between two sizes).
    spare_squares: Vec<DMatrix<f64>>,
}

/// At most this many spare `P_AA` buffers are kept.
const SPARE_SQUARES: usize = 4;

impl UpdateScratch {
    /// An `n × n` matrix with arbitrary contents: a spare one of that size,
    /// or a new one (zero).
    pub fn take_square(&mut self, n: usize) -> DMatrix<f64> {
        match self.spare_squares.iter().position(|m| m.nrows() == n) {
            Some(i) => self.spare_squares.swap_remove(i),
            None => DMatrix::zeros(n, n),
        }
    }

    /// Keep a square matrix no longer in use for [`UpdateScratch::take_square`].
    pub fn keep_square(&mut self, m: DMatrix<f64>) {
        if self.spare_squares.len() == SPARE_SQUARES {
            self.spare_squares.remove(0);
        }
        self.spare_squares.push(m);
    }

    /// Keep the factors' buffers for the next update.
    pub fn give_back(&mut self, g: Gain) {
        self.s = g.c_l;
        self.w_at = g.w_at;
        self.v = g.v;
        if let Some(z) = g.z {
            self.z = z;
        }
        self.dx_a = g.dx_a;
    }
}

impl Covariance {
    /// `S = H_c P_qq H_cᵀ + noise_var · I` (symmetrized) into `sc.s`.
    pub(super) fn innovation_into(
        &self,
        vars: &[StateVar],
        h_c: &DMatrix<f64>,
        noise_var: f64,
        sc: &mut UpdateScratch,
    ) {
        self.marginal_into(vars, &mut sc.p_qq, &mut sc.keyframe_cols);
        let m = h_c.nrows();
        // P_qq is symmetric entry for entry (a marginal of the symmetric
        // covariance), so H_c P_qq = H_c P_qqᵀ, the form whose rows the
        // product reads in place.
        mul_nt_into(&mut sc.hp, h_c, &sc.p_qq);
        mul_nt_into(&mut sc.s, &sc.hp, h_c);
        for i in 0..m {
            sc.s[(i, i)] += noise_var;
        }
        symmetrize(&mut sc.s.view_mut((0, 0), (m, m)));
    }

    /// The update's factors, computed before anything is modified:
    /// `S = C Cᵀ`, `L_A = P_Aq H_cᵀ`, `W_Aᵀ = C⁻¹ L_Aᵀ`, `v = C⁻¹ r`,
    /// `Z = C⁻ᵀ W_Aᵀ = S⁻¹ L_Aᵀ` and `δx_A = W_A v`.
    pub(super) fn gain(
        &self,
        vars: &[StateVar],
        h_c: &DMatrix<f64>,
        residual: &DVector<f64>,
        noise_var: f64,
        sc: &mut UpdateScratch,
    ) -> Result<Gain, CovarianceError> {
        let dim_a = self.active_dim();
        let (m, q) = h_c.shape();
        self.innovation_into(vars, h_c, noise_var, sc);
        if !sc.s.iter().all(|x| x.is_finite()) || !residual.iter().all(|x| x.is_finite()) {
            return Err(CovarianceError::NotPositiveDefinite);
        }
        let s = std::mem::take(&mut sc.s);
        let c_l = Cholesky::new(s)
            .ok_or(CovarianceError::NotPositiveDefinite)?
            .unpack_dirty();

        // L_A = P_Aq H_cᵀ, P_Aq = [P_AA(:, active vars) | P_AS(:, keyframe vars)].
        // A stored keyframe's P_AS column is the one the innovation's
        // marginal evaluated (nothing has changed since), copied, not
        // evaluated again.
        fit(&mut sc.p_aq, dim_a, q);
        let mut off = 0;
        for (i, &var) in vars.iter().enumerate() {
            match var {
                StateVar::Keyframe(k) => match sc.keyframe_cols.get(i) {
                    Some(col) => sc.p_aq.columns_mut(off, POSE_DIM).copy_from(col),
                    None => {
                        self.p_as_block_into(k, ColMajorMut::columns(&mut sc.p_aq, off, POSE_DIM));
                    }
                },
                _ => sc
                    .p_aq
                    .columns_mut(off, var.dim())
                    .copy_from(&self.p_aa.columns(self.offset(var), var.dim())),
            }
            off += var.dim();
        }
        mul_nt_into(&mut sc.l_a, &sc.p_aq, h_c);

        let mut w_at = std::mem::take(&mut sc.w_at);
        fit(&mut w_at, m, dim_a);
        sc.l_a.transpose_to(&mut w_at);
        let mut v = std::mem::take(&mut sc.v);
        fit_vec(&mut v, m);
        v.copy_from(residual);
        if !solve_lower_in_place(&c_l, w_at.as_mut_slice())
            || !solve_lower_in_place(&c_l, v.as_mut_slice())
        {
            return Err(CovarianceError::NotPositiveDefinite);
        }
        // Z only feeds the keyframes' cross-covariance (Schmidt, Full).
        let z = if self.mode != KeyframeMode::Exact && self.stored_keyframes() > 0 {
            let mut z = std::mem::take(&mut sc.z);
            fit(&mut z, m, dim_a);
            z.copy_from(&w_at);
            if !tr_solve_lower_in_place(&c_l, z.as_mut_slice()) {
                return Err(CovarianceError::NotPositiveDefinite);
            }
            Some(z)
        } else {
            None
        };
        // δx_A = K_A r = W_A C⁻¹ r.
        let mut dx_a = std::mem::take(&mut sc.dx_a);
        fit_vec(&mut dx_a, dim_a);
        w_at.tr_mul_to(&v, &mut dx_a);
        if !dx_a.iter().all(|x| x.is_finite()) {
            return Err(CovarianceError::NotPositiveDefinite);
        }
        Ok(Gain {
            c_l,
            w_at,
            v,
            z,
            dx_a,
        })
    }
}
