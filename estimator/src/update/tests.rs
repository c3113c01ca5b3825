//! The in-place linear algebra of the hot path against nalgebra: the
//! Householder step and reflection, the staircase triangularization, and the
//! in-place Cholesky χ² on ill-conditioned matrices.

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

use super::*;
use crate::test_support::{Gen, close, dense_mahalanobis};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// One step equals the dense reflection `(I − τ v vᵀ)` applied to the
    /// whole matrix, and zeroes the column below the diagonal; applying the
    /// stored reflection to another matrix equals the dense product.
    #[test]
    fn householder_step_is_a_reflection(seed in any::<u64>(), rows in 2usize..20, cols in 1usize..8, j0 in 0usize..3) {
        let mut g = Gen::new(seed);
        let j = j0.min(rows - 1).min(cols - 1);
        let a0 = g.matrix(rows, cols);
        let mut a = a0.as_slice().to_vec();
        let mut v = vec![0.0; rows];
        let tau = householder_step(&mut a, rows, cols, j, rows, &mut v);
        let mut vfull = DVector::zeros(rows);
        vfull.rows_mut(j, rows - j).copy_from_slice(&v[..rows - j]);
        let refl = DMatrix::<f64>::identity(rows, rows) - tau * &vfull * vfull.transpose();
        prop_assert!(close(&(refl.transpose() * &refl), &DMatrix::identity(rows, rows), 1e-13));
        let want = &refl * &a0;
        let got = DMatrix::from_column_slice(rows, cols, &a);
        prop_assert!(close(&got.columns(j, cols - j).into_owned(), &want.columns(j, cols - j).into_owned(), 1e-13));
        for i in j + 1..rows {
            prop_assert_eq!(got[(i, j)], 0.0);
        }
        let b0 = g.matrix(rows, 3);
        let mut b = b0.as_slice().to_vec();
        apply_reflection(&mut b, rows, 3, j, &v[..rows - j], tau);
        prop_assert!(close(&DMatrix::from_column_slice(rows, 3, &b), &(&refl * &b0), 1e-13));
    }

    /// Triangularizing a staircase matrix with `row_end` skipping its zeros
    /// gives `R` with `RᵀR = AᵀA` (the dense QR's invariant) and zeros below.
    #[test]
    fn staircase_triangularization_matches_qr(seed in any::<u64>(), steps in 1usize..6, width in 1usize..4) {
        let mut g = Gen::new(seed);
        let k = steps * width;
        let mut ends = Vec::new();
        let mut rows = 0;
        for _ in 0..steps {
            rows += g.below(width, width + 5);
            ends.extend(std::iter::repeat_n(rows, width));
        }
        let a0 = DMatrix::from_fn(rows, k + 1, |i, c| {
            if c < k && i >= ends[c] { 0.0 } else { g.normal() * 10f64.powf(g.uniform(-3.0, 3.0)) }
        });
        let mut a = a0.as_slice().to_vec();
        let mut v = vec![0.0; rows];
        householder_triangularize(&mut a, rows, rows, k + 1, k, |j| ends[j], &mut v);
        let got = DMatrix::from_column_slice(rows, k + 1, &a);
        // Rounding of a product of columns is bounded by ε times the
        // product of their norms: compare against ‖A‖² (the columns are
        // scaled over six orders of magnitude).
        let ata = a0.transpose() * &a0;
        let top = got.rows(0, k.min(rows)).into_owned();
        // Rows 0..k of RᵀR: the H block and Hᵀr (the (k, k) entry is the
        // residual's, not preserved by the top rows alone).
        let err = (top.transpose() * &top - &ata).rows(0, k).abs().max();
        prop_assert!(err <= 1e-13 * a0.norm_squared(), "{err:e} vs ‖A‖² {:e}", a0.norm_squared());
        for c in 0..k {
            for i in c + 1..rows {
                prop_assert_eq!(got[(i, c)], 0.0);
            }
        }
    }

    /// The in-place Cholesky χ² equals nalgebra's on SPD matrices with
    /// condition numbers 1e2 to 1e10 (relative error bounded by cond · ε).
    #[test]
    fn cholesky_chi2_matches_nalgebra(seed in any::<u64>(), m in 1usize..16, log_cond in 2.0f64..10.0) {
        let mut g = Gen::new(seed);
        let cond = 10f64.powf(log_cond);
        let s0 = g.spd_with_condition(m, 1.0 / cond, 1.0);
        let r0 = DVector::from_fn(m, |_, _| g.normal());
        // Stored with a larger leading dimension, as the pipeline does.
        let ld = m + 2;
        let mut s = vec![f64::NAN; ld * m];
        for c in 0..m {
            for i in 0..m {
                s[c * ld + i] = s0[(i, c)];
            }
        }
        let mut r = r0.as_slice().to_vec();
        let got = cholesky_mahalanobis(&mut s, ld, m, &mut r).expect("SPD");
        let want = dense_mahalanobis(&s0, &r0).unwrap();
        prop_assert!((got - want).abs() <= 1e-15 * cond * 100.0 * (1.0 + want), "{got} vs {want}");
    }
}

/// Negative control: an indefinite or non-finite matrix gives `None`.
#[test]
fn cholesky_chi2_refuses_indefinite_matrices() {
    let mut s = vec![1.0, 2.0, 2.0, 1.0]; // eigenvalues 3 and −1
    assert_eq!(cholesky_mahalanobis(&mut s, 2, 2, &mut [1.0, 1.0]), None);
    let mut s = vec![f64::NAN, 0.0, 0.0, 1.0];
    assert_eq!(cholesky_mahalanobis(&mut s, 2, 2, &mut [1.0, 1.0]), None);
}
