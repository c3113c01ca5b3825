//! The stacked, staircase-compressed update against the dense stack: the
//! compression keeps `HᵀH` and `Hᵀr` (the information the update uses) on
//! random accepted tracks with badly scaled columns.

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

use super::*;
use crate::calibration::CalibVar;
use crate::test_support::Gen;

/// Variables a track may touch: clones 0..6, keyframes 0..2, and the
/// calibration blocks (time offset, camera 0's extrinsics and intrinsics:
/// dims 1, 6 and 8), which always follow the poses of a track.
const POOL: usize = 11;
fn pool(i: usize) -> StateVar {
    match i {
        0..6 => StateVar::Clone(i),
        6..8 => StateVar::Keyframe(i - 6),
        8 => StateVar::Calib(CalibVar::TimeOffset),
        9 => StateVar::Calib(CalibVar::Extrinsics(0)),
        _ => StateVar::Calib(CalibVar::Intrinsics(0)),
    }
}

/// Columns of `vars` in order.
fn offsets(vars: &[StateVar]) -> Vec<usize> {
    vars.iter()
        .scan(0, |c, v| {
            let o = *c;
            *c += v.dim();
            Some(o)
        })
        .collect()
}

/// Random tracks pushed onto a stack (each in a buffer with `skip` leading
/// rows and columns the stack must ignore), and the dense `[H | r]` they
/// stack to with columns in state order.
fn stacked(
    seed: u64,
    tracks: usize,
    scale_spread: f64,
) -> (MeasurementStack, DMatrix<f64>, DVector<f64>) {
    let mut g = Gen::new(seed);
    let col_scale: Vec<f64> = (0..POOL)
        .map(|_| 10f64.powf(scale_spread * g.uniform(-1.0, 1.0)))
        .collect();
    let with_calibration = g.below(0, 2) == 1;
    let mut stack = MeasurementStack::default();
    stack.clear();
    let mut blocks: Vec<(Vec<StateVar>, DMatrix<f64>)> = Vec::new();
    for _ in 0..tracks {
        let nv = g.below(1, 5);
        let mut vars: Vec<StateVar> = Vec::new();
        while vars.len() < nv {
            let v = pool(g.below(0, 8));
            if !vars.contains(&v) {
                vars.push(v);
            }
        }
        if with_calibration {
            for i in 8..POOL {
                if g.below(0, 2) == 1 {
                    vars.push(pool(i));
                }
            }
        }
        // A track of `o ≥ nv` observations projects to 2o − 3 rows.
        let m = 2 * g.below(nv.max(2), nv + 6) - 3;
        let offs = offsets(&vars);
        let cols = vars.iter().map(|v| v.dim()).sum::<usize>() + 1;
        let mut blk = g.matrix(m, cols);
        for (j, v) in vars.iter().enumerate() {
            let s = col_scale[(0..POOL).position(|i| pool(i) == *v).expect("in the pool")];
            blk.columns_mut(offs[j], v.dim()).scale_mut(s);
        }
        let skip = 3;
        let ld = m + skip;
        let mut f = vec![f64::NAN; ld * (cols + skip)];
        for c in 0..cols {
            for i in 0..m {
                f[(c + skip) * ld + skip + i] = blk[(i, c)];
            }
        }
        stack.push(&vars, &f, ld, skip, cols + skip);
        blocks.push((vars, blk));
    }
    let mut all: Vec<StateVar> = blocks.iter().flat_map(|(v, _)| v.clone()).collect();
    all.sort_unstable_by_key(|v| var_key(*v));
    all.dedup();
    let total: usize = blocks.iter().map(|(_, b)| b.nrows()).sum();
    let all_cols = offsets(&all);
    let q: usize = all.iter().map(|v| v.dim()).sum();
    let mut h = DMatrix::zeros(total, q);
    let mut r = DVector::zeros(total);
    let mut row = 0;
    for (vars, blk) in &blocks {
        let offs = offsets(vars);
        for (j, v) in vars.iter().enumerate() {
            let c = col_of(&all, &all_cols, *v);
            h.view_mut((row, c), (blk.nrows(), v.dim()))
                .copy_from(&blk.columns(offs[j], v.dim()));
        }
        r.rows_mut(row, blk.nrows())
            .copy_from(&blk.column(blk.ncols() - 1));
        row += blk.nrows();
    }
    (stack, h, r)
}

/// The compressed `(J, r_c)` as dense matrices over the same columns.
fn dense_of(jac: &SparseJacobian) -> DMatrix<f64> {
    let vars: Vec<StateVar> = jac.blocks.iter().map(|(v, _)| *v).collect();
    let offs = offsets(&vars);
    let q: usize = vars.iter().map(|v| v.dim()).sum();
    let mut j = DMatrix::zeros(jac.rows, q);
    for (b, (v, blk)) in jac.blocks.iter().enumerate() {
        j.columns_mut(offs[b], v.dim()).copy_from(blk);
    }
    j
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// `JᵀJ = HᵀH`, `Jᵀr_c = Hᵀr` and `‖r_c‖ ≤ ‖r‖`; `J` is upper triangular
    /// when the stack was taller than wide (compressed), else the stack itself.
    #[test]
    fn compression_keeps_the_information(
        seed in any::<u64>(), tracks in 1usize..40, spread in 0.0f64..4.0,
    ) {
        let (mut stack, h, r) = stacked(seed, tracks, spread);
        let (jac, rc) = stack.compress().expect("finite input");
        let j = dense_of(jac);
        prop_assert_eq!(j.ncols(), h.ncols());
        prop_assert_eq!(jac.rows, h.nrows().min(h.ncols()));
        // Rounding is bounded by ε times the product of the column norms:
        // compare against ‖[H | r]‖² (columns scaled over eight orders).
        let hth = h.transpose() * &h;
        let scale = h.norm_squared() + r.norm_squared();
        prop_assert!((j.transpose() * &j - &hth).abs().max() <= 1e-13 * scale);
        prop_assert!((j.transpose() * rc - h.transpose() * &r).abs().max() <= 1e-13 * scale);
        prop_assert!(rc.norm() <= r.norm() * (1.0 + 1e-12));
        if h.nrows() > h.ncols() {
            for c in 0..j.ncols() {
                for i in c + 1..j.nrows() {
                    prop_assert!(j[(i, c)].abs() <= 1e-13 * scale.sqrt());
                }
            }
        }
        // The block list is the union of the variables, in state order.
        let keys: Vec<_> = jac.blocks.iter().map(|(v, _)| var_key(*v)).collect();
        prop_assert!(keys.windows(2).all(|w| w[0] < w[1]));
    }
}

/// A non-finite value in an accepted track is refused, not passed on.
#[test]
fn compression_refuses_non_finite_rows() {
    let (mut stack, _, _) = stacked(3, 4, 1.0);
    stack.data[0] = f64::NAN;
    assert!(stack.compress().is_none());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(50))]

    /// The compressed blocks are written into the previous image's buffers:
    /// a stack that compressed other tracks before gives the same bits as a
    /// fresh one.
    #[test]
    fn reused_buffers_give_the_same_bits(a in any::<u64>(), b in any::<u64>(), ta in 1usize..30, tb in 1usize..30) {
        let (mut fresh, _, _) = stacked(a, ta, 1.0);
        let (mut reused, _, _) = stacked(b, tb, 1.0);
        reused.compress().expect("finite input");
        let (s, _, _) = stacked(a, ta, 1.0);
        reused.clear();
        reused.acc.clone_from(&s.acc);
        reused.vars.clone_from(&s.vars);
        reused.data.clone_from(&s.data);
        let bits = |m: &DMatrix<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let (jf, rf) = fresh.compress().expect("finite input");
        let (df, rf) = (dense_of(jf), rf.clone());
        let (jr, rr) = reused.compress().expect("finite input");
        prop_assert_eq!(bits(&df), bits(&dense_of(jr)));
        prop_assert_eq!(bits(&DMatrix::from_column_slice(rf.len(), 1, rf.as_slice())),
            bits(&DMatrix::from_column_slice(rr.len(), 1, rr.as_slice())));
    }
}
