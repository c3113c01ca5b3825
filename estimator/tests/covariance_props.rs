//! Property tests of the block O(n) covariance owner against dense
//! references (`tests/support`), for the three keyframe modes.
//!
//! (a) one Schmidt update equals the full EKF on `P_AA`, `P_AS` and leaves
//!     `P_SS`, `x_S` alone; (b) over random operation sequences the Schmidt
//!     covariance is the exact (Joseph-form) covariance of its own
//!     suboptimal estimator; (c) Schmidt − full EKF stays PSD (consistency);
//!     (d) the block implementation equals a dense textbook implementation,
//!     corrections included. Each property has a negative control showing a
//!     deliberately wrong filter fails it.

// The dense reference lives in tests/support but is included by path: the
// support/mod.rs there belongs to the end-to-end tests.
#[path = "support/dense.rs"]
mod dense;
#[path = "support/inputs.rs"]
mod inputs;

use dense::{DenseFilter, SchmidtForm, Step, correction_diff, rel_diff, run};
use estimator::covariance::{Covariance, CovarianceError, KeyframeMode, POSE_DIM};
use inputs::{Op, SplitMix64, measurement, op, p_imu, sequence};
use nalgebra::{DMatrix, SymmetricEigen};
use proptest::prelude::*;

/// Relative tolerance of the block-vs-dense comparisons.
const TOL: f64 = 1e-9;

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 64,
        ..ProptestConfig::default()
    }
}

/// Build a Covariance in `mode` by running `ops` (no checks).
fn built(seed: u64, mode: KeyframeMode, ops: &[Op]) -> Covariance {
    let mut c = Covariance::new(&p_imu(&mut SplitMix64::new(seed)), mode);
    run::<()>(&mut [&mut c], ops, |_, _| Ok(())).unwrap();
    c
}

fn smallest_eigenvalue(m: &DMatrix<f64>) -> f64 {
    SymmetricEigen::new(m.clone()).eigenvalues.min()
}

/// (c)'s check: `min eig(P_a − P_b) ≥ −1e-9 · max|P_b|`.
fn psd_gap(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    smallest_eigenvalue(&(a - b)) / b.amax().max(1.0)
}

proptest! {
    #![proptest_config(config())]

    /// (a) One update: Schmidt P_AA, P_AS and δx_A equal the full EKF's;
    /// P_SS bit-identical to before; no keyframe correction.
    #[test]
    fn a_schmidt_update_matches_full_ekf_on_active_blocks(
        seed in any::<u64>(), meas_seed in any::<u64>(), ops in prop::collection::vec(op(), 0..8)
    ) {
        // Without updates the two modes build the same covariance.
        let mut seq = sequence(seed, ops);
        seq.retain(|o| !matches!(o, Op::Update(_)));
        let mut schmidt = built(seed, KeyframeMode::Schmidt, &seq);
        let mut full = built(seed, KeyframeMode::Full, &seq);
        let before = schmidt.to_dense();
        prop_assert_eq!(&before, &full.to_dense());
        let (jac, r, nv) =
            measurement(&mut SplitMix64::new(meas_seed), schmidt.num_clones(), schmidt.num_keyframes());
        let cs = schmidt.update(&jac, &r, nv).unwrap();
        let cf = full.update(&jac, &r, nv).unwrap();
        let (ps, pf) = (schmidt.to_dense(), full.to_dense());
        let a = schmidt.active_dim();
        let d = ps.nrows();
        prop_assert!(rel_diff(&ps.view((0, 0), (a, d)).into_owned(), &pf.view((0, 0), (a, d)).into_owned()) < TOL);
        prop_assert_eq!(
            ps.view((a, a), (d - a, d - a)).into_owned(),
            before.view((a, a), (d - a, d - a)).into_owned()
        );
        prop_assert!(cs.keyframes.is_empty());
        prop_assert_eq!(cf.keyframes.len(), full.num_keyframes());
        let mut cf_active = cf.clone();
        cf_active.keyframes.clear();
        prop_assert!(correction_diff(&cs, &cf_active) < TOL);
    }

    /// (b) Over random sequences the Schmidt covariance is the Joseph-form
    /// covariance of the estimator with gain [K_A; 0].
    #[test]
    fn b_schmidt_is_exact_covariance_of_its_estimator(
        seed in any::<u64>(), cap in 0usize..4, ops in prop::collection::vec(op(), 1..30)
    ) {
        let seq = sequence(seed, ops);
        let p0 = p_imu(&mut SplitMix64::new(seed));
        // Tiny basis capacities so the flushes of the factored P_AS are exercised.
        let mut block = Covariance::new(&p0, KeyframeMode::Schmidt).with_basis_capacity(cap);
        let mut joseph = DenseFilter::new(&p0, KeyframeMode::Schmidt, SchmidtForm::Joseph);
        run(&mut [&mut block, &mut joseph], &seq, |f, step| {
            let diff = rel_diff(&f[0].dense(), &f[1].dense());
            prop_assert!(diff < TOL, "covariance differs by {diff:e} after {step:?}");
            if let Step::Update(c) = step {
                prop_assert!(correction_diff(c[0].as_ref().unwrap(), c[1].as_ref().unwrap()) < TOL);
            }
            Ok(())
        })?;
    }

    /// (c) Schmidt covariance − full-EKF covariance stays PSD.
    #[test]
    fn c_schmidt_is_conservative_wrt_full_ekf(
        seed in any::<u64>(), ops in prop::collection::vec(op(), 1..30)
    ) {
        let seq = sequence(seed, ops);
        let p0 = p_imu(&mut SplitMix64::new(seed));
        let mut schmidt = Covariance::new(&p0, KeyframeMode::Schmidt);
        let mut full = Covariance::new(&p0, KeyframeMode::Full);
        run(&mut [&mut schmidt, &mut full], &seq, |f, step| {
            let gap = psd_gap(&f[0].dense(), &f[1].dense());
            prop_assert!(gap >= -TOL, "min eig(P_schmidt − P_full) = {gap:e} after {step:?}");
            Ok(())
        })?;
    }

    /// (d) Block implementation == dense textbook implementation, all modes,
    /// covariance and corrections after every step.
    #[test]
    fn d_block_equals_dense_reference(
        seed in any::<u64>(), mode_ix in 0usize..3, chunk in 1usize..5, cap in 0usize..4,
        ops in prop::collection::vec(op(), 1..30)
    ) {
        let mode = [KeyframeMode::Schmidt, KeyframeMode::Full, KeyframeMode::Exact][mode_ix];
        let seq = sequence(seed, ops);
        let p0 = p_imu(&mut SplitMix64::new(seed));
        // Tiny update chunks and basis capacities so the chunk boundaries and
        // the flushes of the factored P_AS are exercised.
        let mut block = Covariance::new(&p0, mode)
            .with_chunk_keyframes(chunk)
            .with_basis_capacity(cap);
        let mut dense = DenseFilter::new(&p0, mode, SchmidtForm::Eq19);
        run(&mut [&mut block, &mut dense], &seq, |f, step| {
            let diff = rel_diff(&f[0].dense(), &f[1].dense());
            prop_assert!(diff < TOL, "{mode:?}: covariance differs by {diff:e} after {step:?}");
            if let Step::Update(c) = step {
                let cd = correction_diff(c[0].as_ref().unwrap(), c[1].as_ref().unwrap());
                prop_assert!(cd < TOL, "{mode:?}: correction differs by {cd:e}");
            }
            Ok(())
        })?;
    }
}

/// A fixed sequence with correlated keyframes and loop-closure updates.
fn control_sequence() -> Vec<Op> {
    let mut ops = sequence(7, Vec::new());
    for s in 0..6u64 {
        ops.extend([
            Op::Propagate(100 + s),
            Op::Augment,
            Op::Update(200 + s),
            Op::Update(300 + s),
        ]);
    }
    ops
}

fn final_dense(mode: KeyframeMode, form: Option<SchmidtForm>, ops: &[Op]) -> DMatrix<f64> {
    let p0 = p_imu(&mut SplitMix64::new(7));
    match form {
        None => {
            let mut c = Covariance::new(&p0, mode);
            run::<()>(&mut [&mut c], ops, |_, _| Ok(())).unwrap();
            c.to_dense()
        }
        Some(form) => {
            let mut d = DenseFilter::new(&p0, mode, form);
            run::<()>(&mut [&mut d], ops, |_, _| Ok(())).unwrap();
            d.p
        }
    }
}

/// Negative control for (a)/(b): a filter that also updates P_SS (the full
/// EKF) is *not* the covariance of the Schmidt estimator.
#[test]
fn negative_control_full_ekf_fails_joseph_schmidt_check() {
    let ops = control_sequence();
    let joseph = final_dense(KeyframeMode::Schmidt, Some(SchmidtForm::Joseph), &ops);
    let full = final_dense(KeyframeMode::Full, None, &ops);
    let schmidt = final_dense(KeyframeMode::Schmidt, None, &ops);
    assert!(rel_diff(&schmidt, &joseph) < TOL);
    assert!(
        rel_diff(&full, &joseph) > 1e-4,
        "diff {}",
        rel_diff(&full, &joseph)
    );
}

/// Negative control for (c): the overconfident Exact filter is not
/// conservative w.r.t. the full EKF.
#[test]
fn negative_control_exact_is_not_conservative() {
    let ops = control_sequence();
    let exact = final_dense(KeyframeMode::Exact, None, &ops);
    let full = final_dense(KeyframeMode::Full, None, &ops);
    let schmidt = final_dense(KeyframeMode::Schmidt, None, &ops);
    assert!(psd_gap(&schmidt, &full) >= -TOL);
    assert!(
        psd_gap(&exact, &full) < -1e-3,
        "gap {}",
        psd_gap(&exact, &full)
    );
}

/// Negative control for (d): the comparison notices a mode mix-up.
#[test]
fn negative_control_dense_reference_distinguishes_modes() {
    let ops = control_sequence();
    let dense_full = final_dense(KeyframeMode::Full, Some(SchmidtForm::Eq19), &ops);
    let block_full = final_dense(KeyframeMode::Full, None, &ops);
    let block_schmidt = final_dense(KeyframeMode::Schmidt, None, &ops);
    assert!(rel_diff(&block_full, &dense_full) < TOL);
    assert!(rel_diff(&block_schmidt, &dense_full) > 1e-4);
}

/// A non-PD innovation covariance is an error and leaves the state alone.
#[test]
fn non_pd_innovation_is_an_error_and_changes_nothing() {
    let ops = sequence(3, Vec::new());
    let mut c = built(3, KeyframeMode::Schmidt, &ops);
    let before = c.to_dense();
    let (jac, r, _) = measurement(&mut SplitMix64::new(9), c.num_clones(), c.num_keyframes());
    assert_eq!(
        c.update(&jac, &r, -1e6).unwrap_err(),
        CovarianceError::NotPositiveDefinite
    );
    assert_eq!(
        c.update(&jac, &r, f64::NAN).unwrap_err(),
        CovarianceError::NotPositiveDefinite
    );
    assert_eq!(c.to_dense(), before);
}

/// Exact mode never stores or produces keyframe covariance.
#[test]
fn exact_mode_keeps_keyframe_blocks_zero() {
    let mut ops = sequence(5, Vec::new());
    ops.extend((0..10u64).flat_map(|s| {
        [
            Op::Propagate(s),
            Op::Augment,
            Op::Update(50 + s),
            Op::Promote(0),
        ]
    }));
    let c = built(5, KeyframeMode::Exact, &ops);
    assert!(c.num_keyframes() > 1);
    let p = c.to_dense();
    let a = c.active_dim();
    assert_eq!(p.columns(a, p.ncols() - a).amax(), 0.0);
    assert_eq!(p.rows(a, p.nrows() - a).amax(), 0.0);
    assert_eq!(c.p_ss_bytes(), 0);
    assert!(c.num_keyframes() * POSE_DIM == p.nrows() - a);
}
