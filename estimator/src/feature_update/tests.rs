//! The per-feature hot path against dense references: the in-place
//! Householder nullspace projection ([`project_nullspace`]) and the χ² gate
//! ([`projected_chi2`]) the pipeline runs, on random tracks and on pose
//! covariances with condition numbers up to 1e12.

use nalgebra::{DMatrix, DVector, Matrix2x3, SMatrix, Vector2};
use proptest::prelude::*;

use super::*;
use crate::test_support::{Gen, close, dense_mahalanobis, left_nullspace};
use crate::update::Mat2x6;

/// A random track: `n` observations over `k` pose variables, a pose
/// covariance `P` (6k × 6k) with condition number `cond`.
struct Problem {
    sc: FeatureScratch,
    h_f: DMatrix<f64>,
    h_x: DMatrix<f64>,
    r: DVector<f64>,
    p: DMatrix<f64>,
}

fn problem(seed: u64, n: usize, k: usize, cond: f64) -> Problem {
    let mut g = Gen::new(seed);
    let k = k.min(n);
    let mut sc = FeatureScratch {
        vars: (0..k).map(StateVar::Clone).collect(),
        ..FeatureScratch::default()
    };
    let rows = 2 * n;
    let mut h_f = DMatrix::zeros(rows, 3);
    let mut h_x = DMatrix::zeros(rows, POSE_DIM * k);
    let mut r = DVector::zeros(rows);
    for o in 0..n {
        // Every variable is used at least once.
        let vi = if o < k { o } else { g.below(0, k) };
        let lin = LinearizedObs {
            residual: Vector2::new(g.normal(), g.normal()),
            h_pose: Mat2x6::from_fn(|_, _| g.normal()),
            h_feat: Matrix2x3::from_fn(|_, _| g.normal()),
        };
        h_f.view_mut((2 * o, 0), (2, 3)).copy_from(&lin.h_feat);
        h_x.view_mut((2 * o, POSE_DIM * vi), (2, POSE_DIM))
            .copy_from(&lin.h_pose);
        r.rows_mut(2 * o, 2).copy_from(&lin.residual);
        sc.obs
            .push((PoseRef::Clone(vi), 0, Vector2::zeros(), Vector2::zeros()));
        sc.lin.push((vi, lin));
    }
    let p = g.spd_with_condition(POSE_DIM * k, 1e4 / cond, 1e4);
    for a in 0..k {
        for b in 0..k {
            sc.pblk.push(SMatrix::from_fn(|i, j| {
                p[(POSE_DIM * a + i, POSE_DIM * b + j)]
            }));
        }
    }
    Problem { sc, h_f, h_x, r, p }
}

/// The projected `[H_x | r]` (rows `3..` of `F` after the reflections).
fn projected(sc: &FeatureScratch) -> (DMatrix<f64>, DVector<f64>) {
    let rows = 2 * sc.lin.len();
    let q = POSE_DIM * sc.vars.len();
    let col = |c: usize| &sc.feat[c * rows + FEAT_COLS..c * rows + rows];
    let h = DMatrix::from_fn(rows - FEAT_COLS, q, |i, j| col(FEAT_COLS + j)[i]);
    let r = DVector::from_column_slice(col(FEAT_COLS + q));
    (h, r)
}

/// `Qᵀ` zeroes `H_f` below a triangle `R` with `RᵀR = H_fᵀH_f`, and the
/// projected rows are `Nᵀ[H_x | r]` for an orthonormal basis `N` of the left
/// nullspace: `(NᵀH_x)ᵀ(NᵀH_x) = H_xᵀ N Nᵀ H_x` and the same for `r`
/// (basis-independent invariants). Both the Householder path and the SVD
/// reference are backward stable, so their nullspace projectors agree to
/// `O(ε·κ(H_f))`: the tolerance of the projected products scales with the
/// drawn `H_f`'s condition number (a random 4×3 `H_f` can be nearly rank 2).
fn check_projection(seed: u64, n: usize, k: usize) -> Result<(), TestCaseError> {
    let mut pb = problem(seed, n, k, 1e8);
    project_nullspace(&mut pb.sc);
    let rows = 2 * n;
    let tri = DMatrix::from_fn(rows, 3, |i, j| pb.sc.feat[j * rows + i]);
    for j in 0..3 {
        for i in j + 1..rows {
            prop_assert_eq!(tri[(i, j)], 0.0);
        }
    }
    let r3 = tri.rows(0, 3).into_owned();
    prop_assert!(close(
        &(r3.transpose() * &r3),
        &(pb.h_f.transpose() * &pb.h_f),
        1e-12
    ));
    let nb = left_nullspace(&pb.h_f);
    prop_assert_eq!(nb.ncols(), rows - 3);
    let sv = pb.h_f.singular_values();
    let kappa = sv.max() / sv.min();
    let tol = 1e-11_f64.max(100.0 * f64::EPSILON * kappa);
    let (hp, rp) = projected(&pb.sc);
    let (hn, rn) = (nb.transpose() * &pb.h_x, nb.transpose() * &pb.r);
    prop_assert!(
        close(&(hp.transpose() * &hp), &(hn.transpose() * &hn), tol),
        "κ(H_f) = {kappa:e}"
    );
    prop_assert!(
        close(&(hp.transpose() * &rp), &(hn.transpose() * &rn), tol),
        "κ(H_f) = {kappa:e}"
    );
    prop_assert!((rp.norm_squared() - rn.norm_squared()).abs() < tol * (1.0 + rn.norm_squared()));
    Ok(())
}

/// The case a CI run drew (seed 4280979756689393401, n = 2, k = 2), kept.
#[test]
fn projection_of_a_nearly_rank_deficient_feature_jacobian() {
    check_projection(4_280_979_756_689_393_401, 2, 2).unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// See [`check_projection`].
    #[test]
    fn householder_projection_is_the_nullspace_projection(
        seed in any::<u64>(), n in 2usize..12, k in 1usize..5,
    ) {
        check_projection(seed, n, k)?;
    }

    /// The gate's `rᵀ S⁻¹ r` equals the dense `(Nᵀr)ᵀ (Nᵀ H_x P H_xᵀ N + I)⁻¹ (Nᵀr)`
    /// for pose covariances with condition numbers 1e4 to 1e12.
    #[test]
    fn chi2_gate_matches_dense_reference(
        seed in any::<u64>(), n in 2usize..12, k in 1usize..5, log_cond in 4.0f64..12.0,
    ) {
        let mut pb = problem(seed, n, k, 10f64.powf(log_cond));
        let taus = project_nullspace(&mut pb.sc);
        let chi2 = projected_chi2(&mut pb.sc, &taus).expect("S ≥ I is positive definite");
        let nb = left_nullspace(&pb.h_f);
        let hn = nb.transpose() * &pb.h_x;
        let s = &hn * &pb.p * hn.transpose() + DMatrix::<f64>::identity(nb.ncols(), nb.ncols());
        let reference = dense_mahalanobis(&s, &(nb.transpose() * &pb.r)).unwrap();
        prop_assert!(
            (chi2 - reference).abs() <= 1e-9 * (1.0 + reference),
            "pipeline {chi2} vs dense {reference}"
        );
    }
}

/// Negative control: a covariance that is not positive semi-definite
/// (a negative eigenvalue large enough to make `S` indefinite) is refused
/// by the gate instead of giving a χ² value.
#[test]
fn chi2_gate_refuses_an_indefinite_innovation() {
    let mut pb = problem(7, 6, 2, 1e2);
    for blk in &mut pb.sc.pblk {
        *blk *= -1e6;
    }
    let taus = project_nullspace(&mut pb.sc);
    assert_eq!(projected_chi2(&mut pb.sc, &taus), None);
}
