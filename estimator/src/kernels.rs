//! Dense kernels of the per-image path, written so that they are fast *and*
//! give the same bits as the simple loops they replace (issue #17: nothing
//! changes numerically; `tests/bit_identical.rs` pins it).
//!
//! Floating-point addition is not associative, so a kernel may not change
//! the order in which any one output is accumulated. What it may change is
//! the order *between* outputs: each routine here interleaves independent
//! outputs (several columns' dot products, several right-hand sides of a
//! triangular solve) so that their dependency chains overlap in the
//! pipeline, while every single output sees exactly the operations, in
//! exactly the order, of its reference:
//!
//! - [`dot`]: four accumulators over chunks of four, `(a₀ + a₁) + (a₂ + a₃)`,
//!   then the tail in order (the estimator's own dot product since its
//!   first version; a column's dot product is latency-bound on one chain,
//!   so [`reflect_columns`] runs four columns at once);
//! - [`solve_lower_in_place`]: nalgebra's `solve_lower_triangular_mut`
//!   (forward substitution, `b_i ← b_i / L_ii`, then `b_r −= b_i L_ri`);
//! - [`tr_solve_lower_in_place`]: nalgebra's `tr_solve_lower_triangular_mut`
//!   (back substitution with nalgebra's eight-accumulator dot product:
//!   `res = 0; res += a₀ + a₄; res += a₁ + a₅; res += a₂ + a₆;
//!   res += a₃ + a₇`, then the tail in order).
//!
//! The property tests below compare them bit for bit with those references.

use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{DMatrix, DVector};

/// Define a kernel whose body is compiled twice, for the baseline target and
/// with AVX2, and run the AVX2 copy when this CPU has it (std caches the
/// check) and [`set_dense_kernels`] has not asked for the baseline. The bits
/// are the same: AVX2 only widens the lanes of the same IEEE-754 additions
/// and multiplications in the same order (no fused multiply-add is enabled,
/// and Rust never contracts `a * b + c`), which `tests/bit_identical.rs`
/// (both copies against the golden digest) and the property tests below
/// pin. A binary built for the baseline x86-64 thus runs everywhere and
/// still uses the wider lanes where they exist.
macro_rules! avx2_dispatch {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                fn wide($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                // One of the workspace's two unsafe blocks (the other is the
                // rendered noise's, `render::effects::shade_row`): a call into code
                // compiled for a target feature is sound exactly when the
                // CPU has it.
                if avx2_enabled() {
                    // SAFETY: this CPU has AVX2 (`avx2_enabled` checked it).
                    #[allow(unsafe_code)]
                    return unsafe { wide($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}

/// Which copy of the dense kernels runs (see [`set_dense_kernels`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DenseKernels {
    /// The AVX2 copy where the CPU has AVX2, else the baseline one.
    #[default]
    Auto,
    /// The baseline x86-64 copy everywhere (what a CPU without AVX2 runs).
    Baseline,
}

/// Set true by [`set_dense_kernels`] with [`DenseKernels::Baseline`].
static FORCE_BASELINE: AtomicBool = AtomicBool::new(false);

/// Choose the copy of the dense kernels every estimator in this process
/// runs from now on. Both give the same bits; the baseline one is slower.
/// It exists so that the equality can be checked (`tests/bit_identical.rs`
/// runs the golden digest both ways) and so that a result can be
/// reproduced exactly as a CPU without AVX2 computes it.
pub fn set_dense_kernels(kernels: DenseKernels) {
    FORCE_BASELINE.store(kernels == DenseKernels::Baseline, Ordering::Relaxed);
}

/// The AVX2 copies may run: the CPU has AVX2 and the baseline is not forced.
#[inline]
pub(crate) fn avx2_enabled() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        !FORCE_BASELINE.load(Ordering::Relaxed) && std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The instruction set the dense kernels run on now: `"avx2"` or
/// `"baseline"` (what `bench estimator` measured; the bits are the same).
pub fn instruction_set() -> &'static str {
    if avx2_enabled() { "avx2" } else { "baseline" }
}

/// Resize `m` to `rows × cols` when its shape differs (the entries are then
/// zero); otherwise leave it alone. Either way its allocation is kept (it
/// only grows), so the buffers of the per-image path, whose shapes change
/// from image to image, allocate only when they meet a larger shape.
pub(crate) fn fit(m: &mut DMatrix<f64>, rows: usize, cols: usize) {
    if m.shape() != (rows, cols) {
        let mut data: Vec<f64> = std::mem::replace(m, DMatrix::zeros(0, 0)).data.into();
        data.clear();
        data.resize(rows * cols, 0.0);
        *m = DMatrix::from_vec(rows, cols, data);
    }
}

/// [`fit`] for a vector.
pub(crate) fn fit_vec(v: &mut DVector<f64>, len: usize) {
    if v.len() != len {
        let mut data: Vec<f64> = std::mem::replace(v, DVector::zeros(0)).data.into();
        data.clear();
        data.resize(len, 0.0);
        *v = DVector::from_vec(data);
    }
}

/// Every entry is finite. It scans all of `x` without stopping early, so
/// that it vectorizes; the health checks run it over every covariance
/// factor after every update.
pub(crate) fn all_finite(x: &[f64]) -> bool {
    let (chunks, tail) = x.as_chunks::<8>();
    let mut ok = [true; 8];
    for c in chunks {
        for l in 0..8 {
            ok[l] &= c[l].is_finite();
        }
    }
    ok.iter().all(|b| *b) && tail.iter().all(|v| v.is_finite())
}

/// Dot product of two equal-length slices (four accumulators, so it
/// vectorizes); the reference order of every kernel built on it.
#[inline(always)]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let (ac, at) = a.as_chunks::<4>();
    let (bc, bt) = b.as_chunks::<4>();
    for (x, y) in ac.iter().zip(bc) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in at.iter().zip(bt) {
        s += x * y;
    }
    s
}

/// [`dot`] of `v` with four columns at once, each bit for bit `dot(v, c)`.
#[inline(always)]
fn dot4(v: &[f64], c: [&[f64]; 4]) -> [f64; 4] {
    let n = v.len();
    let c = c.map(|x| &x[..n]);
    let (vc, vt) = v.as_chunks::<4>();
    let cc = c.map(|x| x.as_chunks::<4>().0);
    let mut acc = [[0.0f64; 4]; 4];
    for (i, vv) in vc.iter().enumerate() {
        for k in 0..4 {
            let x = &cc[k][i];
            for l in 0..4 {
                acc[k][l] += vv[l] * x[l];
            }
        }
    }
    let acc = lanes_per_column(acc);
    let t0 = 4 * vc.len();
    let mut out = [0.0; 4];
    for k in 0..4 {
        let mut s = (acc[k][0] + acc[k][1]) + (acc[k][2] + acc[k][3]);
        for (i, vi) in vt.iter().enumerate() {
            s += vi * c[k][t0 + i];
        }
        out[k] = s;
    }
    out
}

/// The accumulators of several dot products, unchanged, behind an
/// optimization barrier ([`std::hint::black_box`]; no arithmetic changes, so
/// no bit does).
///
/// Why: the sums that combine the accumulators land in one output array,
/// and LLVM's SLP vectorizer seeds its vectors from those adjacent stores,
/// so it packed the vector registers of the loop *across* the dot products
/// (one lane per column, a shuffle for every loaded chunk) instead of along
/// each column's contiguous entries. Behind the barrier the loop's vectors
/// are the columns' own chunks: a load, a multiply and an add per chunk. On
/// an AMD EPYC (Zen 3, AVX2) that took `reflect_columns` from 26 % to 23 %
/// of the samples of `bench estimator --estimators msckf`, and the msckf's
/// frame down by about 10 % (`reports/speed/README.md`, "Session 23"). The
/// barrier costs one store and one load of the accumulators per call.
#[inline(always)]
fn lanes_per_column<T>(acc: T) -> T {
    std::hint::black_box(acc)
}

avx2_dispatch! {
/// Apply the reflection `I − τ v vᵀ` (acting on rows `j..j + v.len()`) to
/// the columns `cols` of the column-major `a` (leading dimension `ld`): per
/// column `s = τ · dot(v, col)`, `col −= s v`, four columns at a time.
pub(crate) fn reflect_columns(
    a: &mut [f64],
    ld: usize,
    cols: std::ops::Range<usize>,
    j: usize,
    v: &[f64],
    tau: f64,
) {
    let len = v.len();
    let at = |c: usize| c * ld + j;
    let mut c = cols.start;
    while c + 4 <= cols.end {
        let s = {
            let col = |k: usize| &a[at(c + k)..at(c + k) + len];
            dot4(v, [col(0), col(1), col(2), col(3)])
        };
        for (k, s) in s.iter().enumerate() {
            let s = tau * s;
            let col = &mut a[at(c + k)..at(c + k) + len];
            for (x, vi) in col.iter_mut().zip(v) {
                *x -= s * vi;
            }
        }
        c += 4;
    }
    for c in c..cols.end {
        let col = &mut a[at(c)..at(c) + len];
        let s = tau * dot(v, col);
        for (x, vi) in col.iter_mut().zip(v) {
            *x -= s * vi;
        }
    }
}
}

/// `(m, l's entries)` of the square factor `l` when no diagonal entry is
/// zero (the case nalgebra's solves refuse), else `None`.
fn nonsingular_lower(l: &DMatrix<f64>, b_len: usize) -> Option<(usize, &[f64])> {
    let m = l.nrows();
    debug_assert_eq!(b_len % m.max(1), 0);
    let ls = l.as_slice();
    (0..m).all(|i| ls[i * m + i] != 0.0).then_some((m, ls))
}

avx2_dispatch! {
/// `B ← L⁻¹ B` for the lower triangle of the square `l` and every column of
/// the column-major `b` (`m` rows, `m = l.nrows()`; nalgebra's
/// `solve_lower_triangular_mut`, bit for bit); false, with `b` unchanged,
/// when a diagonal entry is zero.
pub(crate) fn solve_lower_in_place(l: &DMatrix<f64>, b: &mut [f64]) -> bool {
    let Some((m, ls)) = nonsingular_lower(l, b.len()) else {
        return false;
    };
    let mut quads = b.chunks_exact_mut(4 * m.max(1));
    for group in quads.by_ref() {
        solve_group::<4>(ls, m, group);
    }
    for group in quads.into_remainder().chunks_exact_mut(m.max(1)) {
        solve_group::<1>(ls, m, group);
    }
    true
}
}

/// Forward substitution of `G` columns (`group`, `m` rows each) at once:
/// their divisions, which chain each column's steps, overlap; each column
/// sees exactly nalgebra's operations.
#[inline(always)]
fn solve_group<const G: usize>(ls: &[f64], m: usize, group: &mut [f64]) {
    let mut cols = group
        .get_disjoint_mut(std::array::from_fn::<_, G, _>(|k| k * m..(k + 1) * m))
        .expect("disjoint columns");
    for i in 0..m {
        let diag = ls[i * m + i];
        let li = &ls[i * m + i + 1..(i + 1) * m];
        for col in cols.iter_mut() {
            let coeff = col[i] / diag;
            col[i] = coeff;
            for (x, l) in col[i + 1..].iter_mut().zip(li) {
                *x -= coeff * l;
            }
        }
    }
}

avx2_dispatch! {
/// `B ← L⁻ᵀ B` for the lower triangle of the square `l` and every column of
/// the column-major `b` (`m` rows; nalgebra's `tr_solve_lower_triangular_mut`,
/// bit for bit, [`TR_SOLVE_GROUP`] columns at a time); false, with `b`
/// unchanged, when a diagonal entry is zero.
pub(crate) fn tr_solve_lower_in_place(l: &DMatrix<f64>, b: &mut [f64]) -> bool {
    let Some((m, ls)) = nonsingular_lower(l, b.len()) else {
        return false;
    };
    let mut wide = b.chunks_exact_mut(TR_SOLVE_GROUP * m.max(1));
    for group in wide.by_ref() {
        tr_solve_group::<TR_SOLVE_GROUP>(ls, m, group);
    }
    let mut quads = wide.into_remainder().chunks_exact_mut(4 * m.max(1));
    for group in quads.by_ref() {
        tr_solve_group::<4>(ls, m, group);
    }
    for group in quads.into_remainder().chunks_exact_mut(m.max(1)) {
        tr_solve_group::<1>(ls, m, group);
    }
    true
}
}

/// Right-hand sides [`tr_solve_lower_in_place`] solves together.
const TR_SOLVE_GROUP: usize = 8;

/// Back substitution of `G` columns (`group`, `m` rows each) at once: the
/// `G` dot products of each row run interleaved, each bit for bit
/// nalgebra's.
#[inline(always)]
fn tr_solve_group<const G: usize>(ls: &[f64], m: usize, group: &mut [f64]) {
    let lcol = |i: usize| &ls[i * m + i + 1..(i + 1) * m];
    let mut cols = group
        .get_disjoint_mut(std::array::from_fn::<_, G, _>(|k| k * m..(k + 1) * m))
        .expect("disjoint columns");
    for i in (0..m).rev() {
        let tails: [&[f64]; G] = std::array::from_fn(|k| &cols[k][i + 1..]);
        let d = nalgebra_dots_prefix(lcol(i), tails, m - i - 1);
        let diag = ls[i * m + i];
        for (c, d) in cols.iter_mut().zip(d) {
            c[i] = (c[i] - d) / diag;
        }
    }
}

avx2_dispatch! {
/// `out ← aᵀ b` (nalgebra's `tr_mul`, bit for bit: entry `(i, j)` is the
/// eight-accumulator dot product of column `i` of `a` and column `j` of `b`),
/// two columns of `a` by two of `b` at a time. `out` is resized to
/// `a.ncols() × b.ncols()`.
///
/// The zeros at the end of a column of `b` are skipped (a compressed
/// Jacobian is triangular up to a column permutation, so about half its
/// entries are such zeros). That keeps the bits when `a` is finite: a
/// skipped product is `±0`, and adding `±0` to an accumulator that started
/// at `+0` never changes it (no accumulator can become `−0`). What is
/// skipped is whole chunks of eight and tail entries, so every remaining
/// product lands in the same accumulator as in the full sum. With a
/// non-finite `a` nothing is skipped (`∞ · 0` is NaN).
pub(crate) fn tr_mul_into(a: &DMatrix<f64>, b: &DMatrix<f64>, out: &mut DMatrix<f64>) {
    let (m, p, q) = (a.nrows(), a.ncols(), b.ncols());
    assert_eq!(b.nrows(), m, "tr_mul_into: row counts differ");
    fit(out, p, q);
    let (asl, bsl) = (a.as_slice(), b.as_slice());
    let col = |j: usize| j * m..(j + 1) * m;
    let skip = all_finite(asl);
    // Rows of column j of b up to its last non-zero entry.
    let used = |j: usize| {
        let c = &bsl[col(j)];
        if skip { c.iter().rposition(|x| *x != 0.0).map_or(0, |r| r + 1) } else { m }
    };
    const W: usize = 2;
    let mut j = 0;
    while j + W <= q {
        let len = (0..W).map(|k| used(j + k)).max().unwrap_or(m);
        let bj: [&[f64]; W] = std::array::from_fn(|k| &bsl[col(j + k)]);
        let mut i = 0;
        while i + W <= p {
            let ai: [&[f64]; W] = std::array::from_fn(|r| &asl[col(i + r)]);
            let d = nalgebra_dot_block(ai, bj, len);
            for (r, d) in d.into_iter().enumerate() {
                for (k, d) in d.into_iter().enumerate() {
                    out[(i + r, j + k)] = d;
                }
            }
            i += W;
        }
        for i in i..p {
            let d = nalgebra_dots_prefix(&asl[col(i)], bj, len);
            for (k, d) in d.into_iter().enumerate() {
                out[(i, j + k)] = d;
            }
        }
        j += W;
    }
    for j in j..q {
        let len = used(j);
        for i in 0..p {
            out[(i, j)] = nalgebra_dots_prefix(&asl[col(i)], [&bsl[col(j)]], len)[0];
        }
    }
}
}

/// nalgebra's dot product of two dynamic vectors (eight accumulators,
/// combined as in `Matrix::dotx`) of `a` with `N` vectors at once, each bit
/// for bit, where the `b` are zero from entry `len` on (and `a` finite): the
/// chunks of eight and tail entries past `len` are left out (see
/// [`tr_mul_into`]; `len = a.len()` is the plain dot product).
#[inline(always)]
fn nalgebra_dots_prefix<const N: usize>(a: &[f64], b: [&[f64]; N], len: usize) -> [f64; N] {
    nalgebra_dot_block([a], b, len)[0]
}

/// [`nalgebra_dots_prefix`] of `P` vectors `a` with `N` vectors `b` (all of
/// one length): the `P × N` dot products, each bit for bit, computed
/// together so that every loaded chunk serves several of them.
#[inline(always)]
fn nalgebra_dot_block<const P: usize, const N: usize>(
    a: [&[f64]; P],
    b: [&[f64]; N],
    len: usize,
) -> [[f64; N]; P] {
    let n = a.first().map_or(0, |x| x.len());
    let a = a.map(|x| &x[..n]);
    let b = b.map(|x| &x[..n]);
    let ac = a.map(|x| x.as_chunks::<8>().0);
    let bc = b.map(|x| x.as_chunks::<8>().0);
    let nchunks = n / 8;
    let chunks = len.div_ceil(8).min(nchunks);
    let mut acc = [[[0.0f64; 8]; N]; P];
    for i in 0..chunks {
        for p in 0..P {
            let x = &ac[p][i];
            for k in 0..N {
                let y = &bc[k][i];
                for l in 0..8 {
                    acc[p][k][l] += x[l] * y[l];
                }
            }
        }
    }
    let acc = lanes_per_column(acc);
    let t0 = 8 * nchunks;
    let t1 = len.clamp(t0, n);
    let mut out = [[0.0; N]; P];
    for p in 0..P {
        for k in 0..N {
            let acc = &acc[p][k];
            let mut res = 0.0;
            res += acc[0] + acc[4];
            res += acc[1] + acc[5];
            res += acc[2] + acc[6];
            res += acc[3] + acc[7];
            for t in t0..t1 {
                res += a[p][t] * b[k][t];
            }
            out[p][k] = res;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use nalgebra::DMatrix;
    use proptest::prelude::*;

    use super::*;

    /// `fit` zeroes on a change of shape, keeps the entries otherwise, and
    /// keeps its allocation when shrinking.
    #[test]
    fn fit_zeroes_on_reshape_and_keeps_the_allocation() {
        let mut m = DMatrix::from_element(8, 6, 3.0);
        let ptr = m.as_ptr();
        fit(&mut m, 8, 6);
        assert!(m.iter().all(|&v| v == 3.0));
        fit(&mut m, 5, 4);
        assert_eq!(m.shape(), (5, 4));
        assert!(m.iter().all(|&v| v == 0.0));
        assert_eq!(m.as_ptr(), ptr, "shrinking reallocated");
        m.fill(2.0);
        fit(&mut m, 6, 8);
        assert!(m.iter().all(|&v| v == 0.0));
        assert_eq!(m.as_ptr(), ptr, "the same size reallocated");
        let mut v = DVector::from_element(9, 1.0);
        let vptr = v.as_ptr();
        fit_vec(&mut v, 4);
        assert_eq!(v.len(), 4);
        assert!(v.iter().all(|&x| x == 0.0));
        assert_eq!(v.as_ptr(), vptr);
    }

    /// A random lower-triangular factor with a well-scaled diagonal, or an
    /// ill-conditioned one (diagonal spanning `1e-4..1e4`).
    fn factor(seed: u64, m: usize, ill: bool) -> DMatrix<f64> {
        let mut s = seed | 1;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        DMatrix::from_fn(m, m, |r, c| {
            if r < c {
                0.0
            } else if r == c {
                let d = 1.0 + next().abs();
                if ill { d * 10f64.powf(4.0 * next()) } else { d }
            } else {
                next()
            }
        })
    }

    fn rhs(seed: u64, m: usize, k: usize) -> DMatrix<f64> {
        let l = factor(seed ^ 0x9e37_79b9, m.max(k), false);
        DMatrix::from_fn(m, k, |r, c| l[(r.max(c), r.min(c))] * 3.0 - 0.5)
    }

    fn bits(m: &DMatrix<f64>) -> Vec<u64> {
        m.iter().map(|v| v.to_bits()).collect()
    }

    proptest! {
        #[test]
        fn solves_match_nalgebra_bit_for_bit(seed in any::<u64>(), m in 1usize..40, k in 1usize..30, ill in any::<bool>()) {
            let l = factor(seed, m, ill);
            let b = rhs(seed, m, k);
            let (mut want, mut got) = (b.clone(), b.clone());
            prop_assert!(l.solve_lower_triangular_mut(&mut want));
            prop_assert!(solve_lower_in_place(&l, got.as_mut_slice()));
            prop_assert_eq!(bits(&want), bits(&got));
            let (mut want, mut got) = (b.clone(), b);
            prop_assert!(l.tr_solve_lower_triangular_mut(&mut want));
            prop_assert!(tr_solve_lower_in_place(&l, got.as_mut_slice()));
            prop_assert_eq!(bits(&want), bits(&got));
        }

        #[test]
        fn tr_mul_matches_nalgebra_bit_for_bit(seed in any::<u64>(), m in 1usize..40, p in 1usize..20, q in 1usize..30) {
            let a = rhs(seed, m, p);
            let b = rhs(seed.rotate_left(17), m, q);
            let mut got = DMatrix::zeros(0, 0);
            tr_mul_into(&a, &b, &mut got);
            prop_assert_eq!(bits(&a.tr_mul(&b)), bits(&got));
        }

        /// The skipped zeros of `b` (a triangular factor, its columns
        /// permuted, with zeros of both signs) keep the bits; so does a
        /// non-finite `a`, where nothing is skipped.
        #[test]
        fn tr_mul_skips_trailing_zeros_bit_for_bit(seed in any::<u64>(), m in 1usize..40, p in 1usize..20, q in 1usize..30, shift in 0usize..40, nonfinite in any::<bool>()) {
            let mut a = rhs(seed, m, p);
            let b0 = rhs(seed.rotate_left(17), m, q);
            let b = DMatrix::from_fn(m, q, |r, c| {
                let last = (c * 7 + shift) % (m + 1);
                if r < last { b0[(r, c)] } else if (r + c) % 2 == 0 { 0.0 } else { -0.0 }
            });
            if nonfinite {
                a[(seed as usize % m, seed as usize % p)] = f64::INFINITY;
            }
            let mut got = DMatrix::zeros(0, 0);
            tr_mul_into(&a, &b, &mut got);
            prop_assert_eq!(bits(&a.tr_mul(&b)), bits(&got));
        }

        /// The AVX2 and the baseline copy of every kernel give the same
        /// bits (on a CPU without AVX2 both runs take the baseline copy).
        #[test]
        fn avx2_and_baseline_copies_give_the_same_bits(seed in any::<u64>(), m in 1usize..40, k in 1usize..30, ill in any::<bool>()) {
            let l = factor(seed, m, ill);
            let b = rhs(seed, m, k);
            let h = rhs(seed.rotate_left(9), m, k);
            let v: Vec<f64> = (0..m).map(|r| b[(r, 0)] + 0.25).collect();
            let run = |kernels: DenseKernels| {
                set_dense_kernels(kernels);
                let (mut x, mut y, mut f, mut r) = (b.clone(), b.clone(), DMatrix::zeros(0, 0), h.clone());
                assert!(solve_lower_in_place(&l, x.as_mut_slice()));
                assert!(tr_solve_lower_in_place(&l, y.as_mut_slice()));
                tr_mul_into(&x, &h, &mut f);
                reflect_columns(r.as_mut_slice(), m, 0..k, 0, &v, 2.0 / dot(&v, &v));
                set_dense_kernels(DenseKernels::Auto);
                [bits(&x), bits(&y), bits(&f), bits(&r)]
            };
            prop_assert_eq!(run(DenseKernels::Auto), run(DenseKernels::Baseline));
        }

        #[test]
        fn reflect_columns_matches_one_column_at_a_time(seed in any::<u64>(), rows in 1usize..40, cols in 0usize..13, j0 in 0usize..40) {
            let j = j0 % rows;
            let a0 = rhs(seed, rows, cols.max(1));
            let v: Vec<f64> = (j..rows).map(|r| a0[(r, 0)] + 0.25).collect();
            let tau = 2.0 / dot(&v, &v);
            let mut want = a0.as_slice().to_vec();
            for c in 0..cols.max(1) {
                let col = &mut want[c * rows + j..(c + 1) * rows];
                let s = tau * dot(&v, col);
                for (x, vi) in col.iter_mut().zip(&v) {
                    *x -= s * vi;
                }
            }
            let mut got = a0.as_slice().to_vec();
            reflect_columns(&mut got, rows, 0..cols.max(1), j, &v, tau);
            let b = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!(b(&want), b(&got));
        }
    }

    #[test]
    fn zero_diagonal_is_refused() {
        let mut l = factor(3, 4, false);
        l[(2, 2)] = 0.0;
        let mut b = rhs(3, 4, 2);
        let b0 = b.clone();
        assert!(!solve_lower_in_place(&l, b.as_mut_slice()));
        assert!(!tr_solve_lower_in_place(&l, b.as_mut_slice()));
        assert_eq!(b, b0);
    }
}
