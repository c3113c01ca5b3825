//! Seeded random inputs: SPD matrices, near-identity transition matrices,
//! sparse Jacobians and operation sequences. Every draw comes from a
//! [`SplitMix64`] seeded by proptest, so a failing case shrinks and repeats.
#![allow(dead_code)]

use estimator::covariance::{IMU_DIM, POSE_DIM, SparseJacobian, StateVar};
use nalgebra::{DMatrix, DVector, SMatrix};
use proptest::prelude::*;

pub use seeded::SplitMix64;

/// `rows × cols` matrix with entries uniform in `[-scale, scale)`, drawn column by column.
pub fn matrix(rng: &mut SplitMix64, rows: usize, cols: usize, scale: f64) -> DMatrix<f64> {
    DMatrix::from_fn(rows, cols, |_, _| rng.uniform(-scale, scale))
}

/// Random SPD `A Aᵀ / d + eps I`.
pub fn spd(rng: &mut SplitMix64, d: usize, eps: f64) -> DMatrix<f64> {
    let a = matrix(rng, d, d, 1.0);
    &a * a.transpose() / d as f64 + DMatrix::identity(d, d) * eps
}

/// Random IMU prior covariance (SPD).
pub fn p_imu(rng: &mut SplitMix64) -> SMatrix<f64, IMU_DIM, IMU_DIM> {
    SMatrix::from_column_slice(spd(rng, IMU_DIM, 0.05).as_slice())
}

/// Random `(Φ, Q)`: `Φ = I + 0.1·U(-1,1)`, `Q` small SPD.
pub fn phi_q(
    rng: &mut SplitMix64,
) -> (
    SMatrix<f64, IMU_DIM, IMU_DIM>,
    SMatrix<f64, IMU_DIM, IMU_DIM>,
) {
    let phi = DMatrix::identity(IMU_DIM, IMU_DIM) + matrix(rng, IMU_DIM, IMU_DIM, 0.1);
    let q = spd(rng, IMU_DIM, 0.01) * 0.05;
    (
        SMatrix::from_column_slice(phi.as_slice()),
        SMatrix::from_column_slice(q.as_slice()),
    )
}

/// A random measurement: Jacobian touching a random subset of the IMU and
/// clones plus up to two keyframes, residual and noise variance.
pub fn measurement(
    rng: &mut SplitMix64,
    num_clones: usize,
    num_keyframes: usize,
) -> (SparseJacobian, DVector<f64>, f64) {
    let rows = 1 + rng.below(10);
    let mut vars = Vec::new();
    if rng.chance(0.3) {
        vars.push(StateVar::Imu);
    }
    for i in 0..num_clones {
        if rng.chance(0.6) {
            vars.push(StateVar::Clone(i));
        }
    }
    if num_keyframes > 0 {
        for _ in 0..rng.below(3) {
            let k = StateVar::Keyframe(rng.below(num_keyframes));
            if !vars.contains(&k) {
                vars.push(k);
            }
        }
    }
    if vars.is_empty() {
        vars.push(StateVar::Imu);
    }
    // Shuffle so block order is arbitrary (the API must not rely on it).
    for i in (1..vars.len()).rev() {
        vars.swap(i, rng.below(i + 1));
    }
    let blocks = vars
        .into_iter()
        .map(|v| (v, matrix(rng, rows, v.dim(), 1.0)))
        .collect();
    let residual = DVector::from_fn(rows, |_, _| rng.uniform(-1.0, 1.0));
    let noise_var = rng.uniform(0.05, 1.0);
    (SparseJacobian { rows, blocks }, residual, noise_var)
}

/// Dense `m × dim` Jacobian in the `[IMU, clones, keyframes]` order.
pub fn dense_jacobian(
    jac: &SparseJacobian,
    num_clones: usize,
    num_keyframes: usize,
) -> DMatrix<f64> {
    let dim_a = IMU_DIM + POSE_DIM * num_clones;
    let mut h = DMatrix::zeros(jac.rows, dim_a + POSE_DIM * num_keyframes);
    for (v, b) in &jac.blocks {
        let off = match *v {
            StateVar::Imu => 0,
            StateVar::Calib(_) => unreachable!("no calibration blocks in these inputs"),
            StateVar::Clone(i) => IMU_DIM + POSE_DIM * i,
            StateVar::Keyframe(k) => dim_a + POSE_DIM * k,
        };
        h.columns_mut(off, v.dim()).copy_from(b);
    }
    h
}

/// One step of a random operation sequence; the payload seeds its data or
/// picks its clone (modulo the window size).
#[derive(Clone, Debug)]
pub enum Op {
    /// Propagate with a random `(Φ, Q)`.
    Propagate(u64),
    /// Stochastic cloning (turns into marginalizing the oldest clone when the
    /// window is full).
    Augment,
    /// A random measurement update.
    Update(u64),
    /// Promote clone `idx % num_clones` to a keyframe.
    Promote(usize),
    /// Marginalize clone `idx % num_clones`.
    Marginalize(usize),
}

/// Largest window the sequences build.
pub const MAX_CLONES: usize = 6;

/// Strategy for one operation (updates and propagations weighted up).
pub fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        2 => any::<u64>().prop_map(Op::Propagate),
        2 => Just(Op::Augment),
        3 => any::<u64>().prop_map(Op::Update),
        1 => any::<usize>().prop_map(Op::Promote),
        1 => any::<usize>().prop_map(Op::Marginalize),
    ]
}

/// A prelude that builds `1..=8` keyframes and a few clones through genuine
/// operations (propagate, clone, promote), so every covariance is a valid
/// filter covariance, followed by `ops`.
pub fn sequence(seed: u64, ops: Vec<Op>) -> Vec<Op> {
    let mut rng = SplitMix64::new(seed);
    let keyframes = 1 + rng.below(8);
    let clones = rng.below(MAX_CLONES);
    let mut seq = Vec::new();
    for _ in 0..keyframes {
        seq.push(Op::Propagate(rng.next_u64()));
        seq.push(Op::Augment);
        if rng.chance(0.5) {
            seq.push(Op::Update(rng.next_u64()));
        }
        seq.push(Op::Promote(0));
    }
    for _ in 0..clones {
        seq.push(Op::Propagate(rng.next_u64()));
        seq.push(Op::Augment);
    }
    seq.extend(ops);
    seq
}
