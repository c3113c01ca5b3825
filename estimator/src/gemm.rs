//! `C ← α A B + β C` with the bits of nalgebra's `gemm`, without its
//! allocation (issue #17: no allocation in the per-image path).
//!
//! nalgebra hands every product with a dynamically sized operand and all of
//! `m`, `n` and `k` above 5 to `matrixmultiply`, which allocates a packing
//! buffer on every call: six per msckf frame, most of schmidt's. This module
//! computes the same products and gives the same bits, because it repeats
//! what `matrixmultiply` 0.3 computes for each output on the CPUs this
//! project runs on (AVX-512F, or AVX2 with FMA: its fused kernels):
//!
//! - the products are accumulated over `k` in order, in blocks of
//!   [`KC`] = 256 (its `kc`), each block from `+0` by fused multiply-adds:
//!   `acc ← fma(a_ik, b_kj, acc)`;
//! - each block then lands in `C` with `β` for the first block and 1 after
//!   it; how depends on the output's tile and on the kernel:
//!   - in a whole `8 × NR` tile (`NR` = 8 for AVX-512, 4 for AVX2): `c ←
//!     fma(α, acc, β c)`, or for `β = 0` `c ← α acc` (AVX-512) or `c ←
//!     fma(α, acc, +0)` (AVX2; the two differ only in the sign of a zero);
//!   - in the partial tiles of the last `m mod 8` rows and `n mod NR`
//!     columns: the kernel's `β = 0` value `p`, then `c ← p` for `β = 0`
//!     and `c ← β c + p` (two roundings) otherwise.
//!
//! Products with a dimension of 5 or less go to nalgebra's `gemm` itself
//! (its own loops, which do not allocate), and so does everything on a CPU
//! whose `matrixmultiply` kernel is an unfused one (no FMA): there the bits
//! are `matrixmultiply`'s, whatever they are. The property tests below
//! compare [`gemm`] and [`gemm_nt`] with nalgebra's bit for bit (signed
//! zeros, partial tiles and `k > 256` included), in every copy this CPU can
//! run.
//!
//! How it runs: `a` and `b` are packed into panels as `matrixmultiply` packs
//! them, but into one buffer per thread that is kept between calls
//! (`PANELS`: it grows only when a product is larger than every one before
//! it), and the tiles of outputs (8 × 8 with AVX-512, 8 × 4 with AVX2) are
//! computed by loops compiled for each instruction set and chosen at run
//! time like the other dense kernels (`kernels.rs`; the third `unsafe` block
//! of the workspace). [`gemm_nt`] takes `b = xᵀ` as `x`: `b`'s rows are then
//! `x`'s columns, which the tiles read where they are, so only a last panel
//! of fewer than `NR` columns is packed, and the caller needs no transposed
//! copy. `set_dense_kernels(Baseline)` forces the baseline copy here too,
//! where each `mul_add` is a call to libm's `fma` (the same value, slower).

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, Dyn, SMatrix, U1};

/// `matrixmultiply`'s `kc` for `f64` (its `D_KC`).
const KC: usize = 256;
/// Rows of `matrixmultiply`'s `f64` tiles (its `MR`).
const MM_MR: usize = 8;
/// nalgebra's `SMALL_DIM`: products with `m`, `n` or `k` at most this take
/// its own loops.
const SMALL_DIM: usize = 5;

/// A column-major matrix in a slice: entry `(i, j)` at `data[i + j ld]`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ColMajor<'a> {
    data: &'a [f64],
    rows: usize,
    cols: usize,
    ld: usize,
}

/// The mutable counterpart of [`ColMajor`].
#[derive(Debug)]
pub(crate) struct ColMajorMut<'a> {
    data: &'a mut [f64],
    rows: usize,
    cols: usize,
    ld: usize,
}

/// The slice length a `rows × cols` matrix with leading dimension `ld` spans.
fn span(rows: usize, cols: usize, ld: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        (cols - 1) * ld + rows
    }
}

impl<'a> ColMajor<'a> {
    /// `rows × cols` from `data[offset..]` with leading dimension `ld`.
    ///
    /// # Panics
    /// If `ld < rows` or the slice is too short.
    pub(crate) fn new(data: &'a [f64], offset: usize, rows: usize, cols: usize, ld: usize) -> Self {
        assert!(
            ld >= rows || cols <= 1,
            "leading dimension {ld} < {rows} rows"
        );
        let data = &data[offset..offset + span(rows, cols, ld)];
        Self {
            data,
            rows,
            cols,
            ld: ld.max(rows),
        }
    }

    /// All of `m`.
    pub(crate) fn of(m: &'a DMatrix<f64>) -> Self {
        Self::new(m.as_slice(), 0, m.nrows(), m.ncols(), m.nrows())
    }

    /// All of the static `m`.
    pub(crate) fn of_static<const R: usize, const C: usize>(m: &'a SMatrix<f64, R, C>) -> Self {
        Self::new(m.as_slice(), 0, R, C, R)
    }

    /// Rows `r0..r0 + n` of `m`.
    pub(crate) fn rows(m: &'a DMatrix<f64>, r0: usize, n: usize) -> Self {
        assert!(
            r0 + n <= m.nrows(),
            "rows {r0}..{} of {}",
            r0 + n,
            m.nrows()
        );
        Self::new(m.as_slice(), r0, n, m.ncols(), m.nrows())
    }

    /// Columns `c0..c0 + n` of `m`.
    pub(crate) fn columns(m: &'a DMatrix<f64>, c0: usize, n: usize) -> Self {
        assert!(
            c0 + n <= m.ncols(),
            "columns {c0}..{} of {}",
            c0 + n,
            m.ncols()
        );
        Self::new(m.as_slice(), c0 * m.nrows(), m.nrows(), n, m.nrows())
    }

    /// Column `j` from row `i0` on.
    #[inline(always)]
    fn col(&self, j: usize, i0: usize) -> &'a [f64] {
        &self.data[j * self.ld + i0..j * self.ld + self.rows]
    }

    /// The same matrix as a nalgebra view.
    fn view(&self) -> DMatrixView<'a, f64> {
        DMatrixView::from_slice_with_strides_generic(
            self.data,
            Dyn(self.rows),
            Dyn(self.cols),
            U1,
            Dyn(self.ld),
        )
    }
}

impl<'a> ColMajorMut<'a> {
    /// `rows × cols` from `data[offset..]` with leading dimension `ld`.
    ///
    /// # Panics
    /// If `ld < rows` or the slice is too short.
    pub(crate) fn new(
        data: &'a mut [f64],
        offset: usize,
        rows: usize,
        cols: usize,
        ld: usize,
    ) -> Self {
        assert!(
            ld >= rows || cols <= 1,
            "leading dimension {ld} < {rows} rows"
        );
        let data = &mut data[offset..offset + span(rows, cols, ld)];
        Self {
            data,
            rows,
            cols,
            ld: ld.max(rows),
        }
    }

    /// All of `m`.
    pub(crate) fn of(m: &'a mut DMatrix<f64>) -> Self {
        let (rows, cols) = m.shape();
        Self::new(m.as_mut_slice(), 0, rows, cols, rows)
    }

    /// All of the static `m`.
    pub(crate) fn of_static<const R: usize, const C: usize>(m: &'a mut SMatrix<f64, R, C>) -> Self {
        Self::new(m.as_mut_slice(), 0, R, C, R)
    }

    /// Columns `c0..c0 + n` of `m`.
    pub(crate) fn columns(m: &'a mut DMatrix<f64>, c0: usize, n: usize) -> Self {
        let (rows, cols) = m.shape();
        assert!(c0 + n <= cols, "columns {c0}..{} of {cols}", c0 + n);
        Self::new(m.as_mut_slice(), c0 * rows, rows, n, rows)
    }

    /// The same matrix as a nalgebra view.
    pub(crate) fn view(&mut self) -> DMatrixViewMut<'_, f64> {
        DMatrixViewMut::from_slice_with_strides_generic(
            self.data,
            Dyn(self.rows),
            Dyn(self.cols),
            U1,
            Dyn(self.ld),
        )
    }
}

/// The `matrixmultiply` kernel that nalgebra's `f64` `gemm` runs here.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Fused {
    /// AVX-512F: tiles of 8 × 8, `β = 0` stores `α acc`.
    Avx512,
    /// AVX2 with FMA: tiles of 8 × 4, `β = 0` stores `fma(α, acc, +0)`.
    Avx2,
}

/// The fused kernel `matrixmultiply` selects on this CPU, or `None` where it
/// selects an unfused one.
fn fused_kernel() -> Option<Fused> {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return Some(Fused::Avx512);
        }
        if std::arch::is_x86_feature_detected!("fma") && std::arch::is_x86_feature_detected!("avx2")
        {
            return Some(Fused::Avx2);
        }
    }
    None
}

/// `c ← alpha a b + beta c`, bit for bit as nalgebra's `c.gemm(alpha, &a,
/// &b, beta)`, without allocating.
///
/// # Panics
/// If the shapes do not match.
pub(crate) fn gemm(c: ColMajorMut<'_>, alpha: f64, a: ColMajor<'_>, b: ColMajor<'_>, beta: f64) {
    assert_eq!(b.rows, a.cols, "gemm: inner dimensions differ");
    product(c, alpha, a, Rhs::Plain(b), beta);
}

/// `c ← alpha a xᵀ + beta c`, bit for bit as nalgebra's `c.gemm(alpha, &a,
/// &x.transpose(), beta)`, without allocating and without the transposed
/// copy: row `k` of `xᵀ` is column `k` of `x`, which the tiles read where it
/// is.
///
/// # Panics
/// If the shapes do not match.
pub(crate) fn gemm_nt(c: ColMajorMut<'_>, alpha: f64, a: ColMajor<'_>, x: ColMajor<'_>, beta: f64) {
    assert_eq!(x.cols, a.cols, "gemm_nt: inner dimensions differ");
    product(c, alpha, a, Rhs::TransposeOf(x), beta);
}

/// `c ← a xᵀ` ([`gemm_nt`] with `α = 1`, `β = 0`), `c` fitted to its shape
/// (its allocation kept).
pub(crate) fn mul_nt_into(c: &mut DMatrix<f64>, a: &DMatrix<f64>, x: &DMatrix<f64>) {
    crate::kernels::fit(c, a.nrows(), x.nrows());
    gemm_nt(
        ColMajorMut::of(c),
        1.0,
        ColMajor::of(a),
        ColMajor::of(x),
        0.0,
    );
}

/// The right-hand factor `b` of a product.
#[derive(Clone, Copy, Debug)]
enum Rhs<'a> {
    /// `b` itself.
    Plain(ColMajor<'a>),
    /// `b = xᵀ`, given as `x`.
    TransposeOf(ColMajor<'a>),
}

impl Rhs<'_> {
    /// `b`'s rows and columns.
    fn shape(&self) -> (usize, usize) {
        match self {
            Rhs::Plain(b) => (b.rows, b.cols),
            Rhs::TransposeOf(x) => (x.cols, x.rows),
        }
    }

    /// `b`'s rows `k0..k0 + kn` of columns `j0..j0 + NR` into `rows`, one row
    /// of `NR` per step of `k`, zeros past the last column.
    #[inline(always)]
    fn pack<const NR: usize>(&self, k0: usize, j0: usize, rows: &mut [[f64; NR]]) {
        let n = self.shape().1;
        match self {
            Rhs::Plain(b) if j0 + NR <= n => {
                // NR whole columns: 8 × NR blocks transposed in registers.
                let kn = rows.len();
                let cols: [&[f64]; NR] = std::array::from_fn(|jj| &b.col(j0 + jj, 0)[k0..k0 + kn]);
                let mut blocks = rows.chunks_exact_mut(8);
                let mut kk0 = 0;
                for block in blocks.by_ref() {
                    let v: [[f64; 8]; NR] = std::array::from_fn(|jj| {
                        cols[jj][kk0..kk0 + 8].try_into().expect("8 rows")
                    });
                    for (kk, row) in block.iter_mut().enumerate() {
                        *row = std::array::from_fn(|jj| v[jj][kk]);
                    }
                    kk0 += 8;
                }
                for (kk, row) in blocks.into_remainder().iter_mut().enumerate() {
                    *row = std::array::from_fn(|jj| cols[jj][kk0 + kk]);
                }
            }
            Rhs::Plain(b) => {
                for jj in 0..NR {
                    if j0 + jj < n {
                        let col = &b.col(j0 + jj, 0)[k0..k0 + rows.len()];
                        rows.iter_mut().zip(col).for_each(|(row, &v)| row[jj] = v);
                    } else {
                        rows.iter_mut().for_each(|row| row[jj] = 0.0);
                    }
                }
            }
            Rhs::TransposeOf(x) => {
                let nj = NR.min(n - j0);
                for (kk, row) in rows.iter_mut().enumerate() {
                    row[..nj].copy_from_slice(&x.col(k0 + kk, j0)[..nj]);
                    row[nj..].fill(0.0);
                }
            }
        }
    }
}

/// [`gemm`] and [`gemm_nt`].
fn product(mut c: ColMajorMut<'_>, alpha: f64, a: ColMajor<'_>, b: Rhs<'_>, beta: f64) {
    let (m, k) = (a.rows, a.cols);
    let n = b.shape().1;
    assert_eq!((c.rows, c.cols), (m, n), "gemm: output shape differs");
    match fused_kernel() {
        Some(kernel) if m > SMALL_DIM && n > SMALL_DIM && k > SMALL_DIM => {
            // The panels' buffer leaves the thread-local for the call (the
            // copies compiled for AVX2 and AVX-512 must not run inside a
            // closure, which would not inherit their instruction sets).
            let mut buf = PANELS.take();
            run_fused(kernel, &mut c, &Operands { alpha, a, b, beta }, &mut buf);
            PANELS.set(buf);
        }
        _ => match b {
            Rhs::Plain(b) => c.view().gemm(alpha, &a.view(), &b.view(), beta),
            Rhs::TransposeOf(x) => c.view().gemm(alpha, &a.view(), &x.view().transpose(), beta),
        },
    }
}

/// The factors and scalars of one product `c ← α a b + β c`.
#[derive(Clone, Copy, Debug)]
struct Operands<'a> {
    alpha: f64,
    a: ColMajor<'a>,
    b: Rhs<'a>,
    beta: f64,
}

/// The copy of [`fused`] this CPU runs (the baseline when forced).
fn run_fused(kernel: Fused, c: &mut ColMajorMut<'_>, p: &Operands<'_>, buf: &mut Vec<f64>) {
    #[cfg(target_arch = "x86_64")]
    if crate::kernels::avx2_enabled() {
        #[target_feature(enable = "avx512f,avx2,fma")]
        fn wide512(c: &mut ColMajorMut<'_>, p: &Operands<'_>, buf: &mut Vec<f64>) {
            fused::<8, 8, true>(c, p, buf);
        }
        #[target_feature(enable = "avx2,fma")]
        fn wide256(c: &mut ColMajorMut<'_>, p: &Operands<'_>, buf: &mut Vec<f64>) {
            fused::<8, 4, false>(c, p, buf);
        }
        // SAFETY: `fused_kernel` found AVX2 and FMA on this CPU for either
        // kernel, and AVX-512F for `Fused::Avx512`.
        #[allow(unsafe_code)]
        unsafe {
            match kernel {
                Fused::Avx512 => wide512(c, p, buf),
                Fused::Avx2 => wide256(c, p, buf),
            }
        }
        return;
    }
    baseline(kernel, c, p, buf);
}

/// [`fused`] in 8 × 4 tiles compiled for baseline x86-64 (each `mul_add` a
/// call to libm's `fma`), with `kernel`'s landing rules.
fn baseline(kernel: Fused, c: &mut ColMajorMut<'_>, p: &Operands<'_>, buf: &mut Vec<f64>) {
    match kernel {
        Fused::Avx512 => fused::<8, 4, true>(c, p, buf),
        Fused::Avx2 => fused::<8, 4, false>(c, p, buf),
    }
}

/// How one block's `acc` lands on `c` (see the module doc), for the
/// kernel whose `β = 0` value is `α acc` (`MUL_ZERO`, AVX-512) or `fma(α,
/// acc, +0)` (AVX2). `col` holds a column's outputs of the tile's rows, all
/// in whole tiles of `matrixmultiply` (`whole`) or all in partial ones; the
/// lanes whose `keep` mask is all ones keep their values (rows the tile
/// before wrote), bit for bit.
#[inline(always)]
fn land<const MR: usize, const MUL_ZERO: bool>(
    alpha: f64,
    acc: &[f64; MR],
    beta: f64,
    col: &mut [f64; MR],
    whole: bool,
    keep: &[u64; MR],
) {
    let kept = *col;
    if whole {
        land_whole::<MR, MUL_ZERO>(alpha, acc, beta, col);
    } else {
        // A partial tile stores the β = 0 value, then adds β c.
        let mut new = [0.0; MR];
        for ii in 0..MR {
            let plain = if MUL_ZERO {
                alpha * acc[ii]
            } else {
                alpha.mul_add(acc[ii], 0.0)
            };
            new[ii] = if beta == 0.0 {
                plain
            } else {
                kept[ii] * beta + plain
            };
        }
        *col = new;
    }
    for ((c, k), &mask) in col.iter_mut().zip(kept).zip(keep) {
        *c = f64::from_bits((k.to_bits() & mask) | (c.to_bits() & !mask));
    }
}

/// [`land`] for a column of a tile whose outputs are all in whole tiles of
/// `matrixmultiply`'s and none is kept: `fma(α, acc, β c)`.
#[inline(always)]
fn land_whole<const MR: usize, const MUL_ZERO: bool>(
    alpha: f64,
    acc: &[f64; MR],
    beta: f64,
    col: &mut [f64; MR],
) {
    // Whole arrays in and out, so that each step is one vector operation.
    let old: [f64; MR] = *col;
    let mut new = [0.0; MR];
    if beta == 0.0 {
        for ii in 0..MR {
            new[ii] = if MUL_ZERO {
                alpha * acc[ii]
            } else {
                alpha.mul_add(acc[ii], 0.0)
            };
        }
    } else {
        for ii in 0..MR {
            new[ii] = alpha.mul_add(acc[ii], old[ii] * beta);
        }
    }
    *col = new;
}

std::thread_local! {
    /// [`fused`]'s packed copies of `a` and `b`, kept between calls so that
    /// a product allocates only when it is larger than every one before it
    /// on this thread (the first frames).
    static PANELS: std::cell::RefCell<Vec<f64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// [`gemm`]'s fused path in `MR × NR` register tiles, `a` and `b` in panels
/// as `matrixmultiply` packs them, in a buffer kept between calls
/// ([`PANELS`]). For each block of `k`: `b`'s rows of the block, in panels
/// of `NR` columns row by row (zeros past the last column; a `b = xᵀ` reads
/// its rows where they are, in `x`'s columns, and packs only a last panel of
/// fewer than `NR` columns); then for each row of tiles `a`'s `MR` rows of
/// the block, column by column. A tile's step of `k` loads `MR` rows of the
/// `a` panel and broadcasts the `NR` entries of a row of a `b` panel.
#[inline(always)]
fn fused<const MR: usize, const NR: usize, const MUL_ZERO: bool>(
    c: &mut ColMajorMut<'_>,
    p: &Operands<'_>,
    buf: &mut Vec<f64>,
) {
    let Operands { alpha, a, b, beta } = *p;
    let (m, k, n) = (a.rows, a.cols, c.cols);
    // matrixmultiply's tiles: 8 × 8 for AVX-512, 8 × 4 for AVX2.
    let mm_nr = if MUL_ZERO { 8 } else { 4 };
    // Outputs in matrixmultiply's whole tiles.
    let whole = (m - m % MM_MR, n - n % mm_nr);
    let n_tiles = n.div_ceil(NR);
    let kb = KC.min(k);
    // The packed panels of b: all of them, or only the last one.
    let b_panels = match b {
        Rhs::Plain(_) => n_tiles,
        Rhs::TransposeOf(_) => usize::from(n % NR != 0),
    };
    let first_packed = n_tiles - b_panels;
    // The panels start on a 64-byte boundary (a cache line; an AVX-512
    // register), as matrixmultiply's do: a row of a panel then never
    // straddles two lines.
    let b_len = (b_panels * kb * NR).next_multiple_of(8);
    let need = b_len + kb * MR + 8;
    if buf.len() < need {
        buf.resize(need, 0.0);
    }
    let align = buf.as_ptr().align_offset(64).min(7);
    let (b_buf, a_buf) = buf[align..].split_at_mut(b_len);
    let mut k0 = 0;
    while k0 < k {
        let kn = KC.min(k - k0);
        let beta = if k0 == 0 { beta } else { 1.0 };
        let (b_rows, _) = b_buf[..b_panels * kn * NR].as_chunks_mut::<NR>();
        for (q, rows) in b_rows.chunks_exact_mut(kn).enumerate() {
            b.pack(k0, (first_packed + q) * NR, rows);
        }
        let b_rows = &*b_rows;
        let (a_cols, _) = a_buf[..kn * MR].as_chunks_mut::<MR>();
        let mut i0 = 0;
        while i0 < m {
            // A last tile of fewer than MR rows is computed as the MR rows
            // ending at row m (when m ≥ MR).
            let mi = MR.min(m - i0);
            let t0 = if mi < MR && m >= MR { m - MR } else { i0 };
            let rows = mi.max(MR.min(m));
            pack_rows(&a, k0, t0, rows, a_cols);
            let a_cols = &*a_cols;
            for t in 0..n_tiles {
                let j0 = t * NR;
                let acc = match b {
                    Rhs::TransposeOf(x) if t < first_packed => {
                        tile::<MR, NR>(a_cols, &x.data[k0 * x.ld + j0..], x.ld)
                    }
                    _ => {
                        let panel = &b_rows[(t - first_packed) * kn..][..kn];
                        tile::<MR, NR>(a_cols, panel.as_flattened(), NR)
                    }
                };
                let at = TileAt {
                    i0,
                    t0,
                    rows,
                    j0,
                    whole,
                };
                land_tile::<MR, NR, MUL_ZERO>(c, &at, &acc, alpha, beta);
            }
            i0 += MR;
        }
        k0 += kn;
    }
}

/// Where a tile of [`fused`] lies in `c`: its first row `t0` (`i0` but for
/// an overlapping last tile, whose rows `t0..i0` the tile before wrote), its
/// `rows` (`MR` unless all of `c` has fewer), its first column `j0`, and the
/// extent `(m, n)` of `matrixmultiply`'s whole tiles.
struct TileAt {
    i0: usize,
    t0: usize,
    rows: usize,
    j0: usize,
    whole: (usize, usize),
}

/// One tile's accumulators onto `c`, each output by its landing rule.
#[inline(always)]
fn land_tile<const MR: usize, const NR: usize, const MUL_ZERO: bool>(
    c: &mut ColMajorMut<'_>,
    at: &TileAt,
    acc: &[[f64; MR]; NR],
    alpha: f64,
    beta: f64,
) {
    let TileAt {
        i0,
        t0,
        rows,
        j0,
        whole: (m_whole, n_whole),
    } = *at;
    let nj = NR.min(c.cols - j0);
    let skip = i0 - t0;
    let rows_whole = t0 + MR <= m_whole;
    if rows_whole && skip == 0 && j0 + NR <= n_whole {
        // The common tile: every output in a whole tile of matrixmultiply's,
        // one vector per column.
        for (jj, acc) in acc.iter().enumerate() {
            let off = (j0 + jj) * c.ld + t0;
            let col: &mut [f64; MR] = (&mut c.data[off..off + MR]).try_into().expect("MR rows");
            land_whole::<MR, MUL_ZERO>(alpha, acc, beta, col);
        }
        return;
    }
    // The others keep their first `skip` rows; their other rows are in
    // partial tiles (rows m_whole..m) unless the columns are.
    let keep: [u64; MR] = std::array::from_fn(|ii| if ii < skip { u64::MAX } else { 0 });
    for (jj, acc) in acc.iter().enumerate().take(nj) {
        let j = j0 + jj;
        let off = j * c.ld + t0;
        let whole = rows_whole && j < n_whole;
        if rows == MR {
            let col: &mut [f64; MR] = (&mut c.data[off..off + MR]).try_into().expect("MR rows");
            land::<MR, MUL_ZERO>(alpha, acc, beta, col, whole, &keep);
        } else {
            // Fewer than MR rows in all of c.
            let mut col = [0.0; MR];
            col[..rows].copy_from_slice(&c.data[off..off + rows]);
            land::<MR, MUL_ZERO>(alpha, acc, beta, &mut col, whole, &keep);
            c.data[off..off + rows].copy_from_slice(&col[..rows]);
        }
    }
}

/// `a`'s rows `i0..i0 + rows` (`rows ≤ MR`) of columns `k0..k0 + cols.len()`
/// into `cols`, one column of `MR` per step of `k`, zeros past the last row.
#[inline(always)]
fn pack_rows<const MR: usize>(
    a: &ColMajor<'_>,
    k0: usize,
    i0: usize,
    rows: usize,
    cols: &mut [[f64; MR]],
) {
    for (kk, col) in cols.iter_mut().enumerate() {
        let src = &a.col(k0 + kk, i0)[..rows];
        if rows == MR {
            col.copy_from_slice(src);
        } else {
            col[..rows].copy_from_slice(src);
            col[rows..].fill(0.0);
        }
    }
}

/// The `MR × NR` accumulators of a tile over the packed `a_cols` and `b`'s
/// rows of the block: row `kk` is `b_rows[kk ldb..kk ldb + NR]`, for as many
/// steps of `k` as `a_cols` has.
#[inline(always)]
fn tile<const MR: usize, const NR: usize>(
    a_cols: &[[f64; MR]],
    b_rows: &[f64],
    ldb: usize,
) -> [[f64; MR]; NR] {
    let mut acc = [[0.0f64; MR]; NR];
    let step = |acc: &mut [[f64; MR]; NR], av: &[f64; MR], bk: &[f64; NR]| {
        for (acc, &b) in acc.iter_mut().zip(bk) {
            fma_column(acc, av, b);
        }
    };
    let Some((a_last, a_body)) = a_cols.split_last() else {
        return acc;
    };
    // Every row but the last is a whole `ldb` long in `b_rows`; the last at
    // least NR.
    let (body, last) = b_rows.split_at(a_body.len() * ldb);
    for (av, bk) in a_body.iter().zip(body.chunks_exact(ldb)) {
        step(&mut acc, av, bk[..NR].try_into().expect("NR columns"));
    }
    step(&mut acc, a_last, last[..NR].try_into().expect("NR columns"));
    acc
}

/// `acc ← fma(a, b, acc)` lane by lane: one vector instruction per
/// register's worth of rows.
#[inline(always)]
fn fma_column<const MR: usize>(acc: &mut [f64; MR], a: &[f64; MR], b: f64) {
    for (x, &ai) in acc.iter_mut().zip(a) {
        *x = ai.mul_add(b, *x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Entries with exact zeros of both signs and a wide range of scales.
    fn entries(len: usize) -> impl Strategy<Value = Vec<f64>> {
        prop::collection::vec(
            prop_oneof![
                3 => -1e3f64..1e3,
                1 => Just(0.0),
                1 => Just(-0.0),
                1 => -1e-8f64..1e-8,
            ],
            len,
        )
    }

    type Case = (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, f64, f64);

    fn case() -> impl Strategy<Value = Case> {
        (1usize..40, 1usize..300, 1usize..30).prop_flat_map(|(m, k, n)| {
            (
                entries(m * k).prop_map(move |v| DMatrix::from_vec(m, k, v)),
                entries(k * n).prop_map(move |v| DMatrix::from_vec(k, n, v)),
                entries(m * n).prop_map(move |v| DMatrix::from_vec(m, n, v)),
                prop_oneof![Just(1.0), Just(-1.0), Just(0.5), Just(-0.3)],
                prop_oneof![Just(0.0), Just(1.0), Just(0.7), Just(-0.0)],
            )
        })
    }

    /// `a` (`m × k`), `b` (`k × n`) and `c` (`m × n`) with mixed signs.
    pub(super) fn fixture(
        m: usize,
        k: usize,
        n: usize,
    ) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        (
            DMatrix::from_fn(m, k, |i, j| ((i * 7 + j * 13) % 17) as f64 - 8.3),
            DMatrix::from_fn(k, n, |i, j| ((i * 3 + j * 5) % 11) as f64 * 0.27 - 1.0),
            DMatrix::from_fn(m, n, |i, j| (i as f64 - j as f64) * 0.1),
        )
    }

    fn bits(m: &DMatrix<f64>) -> Vec<u64> {
        m.iter().map(|x| x.to_bits()).collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]
        #[test]
        fn gemm_is_nalgebras_bit_for_bit((a, b, c, alpha, beta) in case(), baseline in any::<bool>()) {
            let mut want = c.clone();
            want.gemm(alpha, &a, &b, beta);
            let mut got = c.clone();
            if baseline {
                // The baseline copy: each `mul_add` a call to libm's `fma`.
                crate::kernels::set_dense_kernels(crate::kernels::DenseKernels::Baseline);
            }
            gemm(ColMajorMut::of(&mut got), alpha, ColMajor::of(&a), ColMajor::of(&b), beta);
            // The same product with b given as the transpose of bᵀ.
            let x = b.transpose();
            let mut got_nt = c.clone();
            gemm_nt(ColMajorMut::of(&mut got_nt), alpha, ColMajor::of(&a), ColMajor::of(&x), beta);
            crate::kernels::set_dense_kernels(crate::kernels::DenseKernels::Auto);
            prop_assert_eq!(bits(&got), bits(&want));
            prop_assert_eq!(bits(&got_nt), bits(&want));
        }
    }

    #[test]
    fn the_8x4_tiles_are_nalgebras_too() {
        // `run_fused` takes the 8 × 8 tiles on a CPU with AVX-512; run the
        // 8 × 4 tiles of the others directly on the same products (with
        // this CPU's landing rules: the AVX2 ones need an AVX2 machine).
        if fused_kernel().is_none() {
            eprintln!("skipped: no fused matrixmultiply kernel on this CPU");
            return;
        }
        let kernel = fused_kernel().expect("checked");
        for (m, k, n) in [
            (15, 15, 81),
            (81, 15, 15),
            (33, 260, 9),
            (6, 6, 6),
            (17, 40, 23),
        ] {
            let (a, b, c0) = fixture(m, k, n);
            for (alpha, beta) in [(1.0, 0.0), (-1.0, 1.0), (0.5, 0.7)] {
                let mut want = c0.clone();
                want.gemm(alpha, &a, &b, beta);
                let mut got = c0.clone();
                let p = Operands {
                    alpha,
                    a: ColMajor::of(&a),
                    b: Rhs::Plain(ColMajor::of(&b)),
                    beta,
                };
                baseline(kernel, &mut ColMajorMut::of(&mut got), &p, &mut Vec::new());
                assert_eq!(bits(&got), bits(&want), "{m}x{k}x{n} {alpha} {beta}");
                let x = b.transpose();
                let mut got = c0.clone();
                let p = Operands {
                    b: Rhs::TransposeOf(ColMajor::of(&x)),
                    ..p
                };
                baseline(kernel, &mut ColMajorMut::of(&mut got), &p, &mut Vec::new());
                assert_eq!(
                    bits(&got),
                    bits(&want),
                    "{m}x{k}x{n} {alpha} {beta}, b = xᵀ"
                );
            }
        }
    }

    #[test]
    fn blocks_of_larger_matrices_are_nalgebras_bit_for_bit() {
        let big = DMatrix::from_fn(50, 40, |i, j| ((i * 7 + j * 13) % 17) as f64 - 8.3);
        let rhs = DMatrix::from_fn(40, 30, |i, j| ((i * 3 + j * 5) % 11) as f64 * 0.27 - 1.0);
        let c0 = DMatrix::from_fn(50, 30, |i, j| (i as f64 - j as f64) * 0.1);
        let mut want = c0.clone();
        want.columns_mut(3, 20)
            .gemm(-1.0, &big.columns(1, 33), &rhs.view((4, 2), (33, 20)), 1.0);
        let mut got = c0.clone();
        let b = ColMajor::new(rhs.as_slice(), 4 + 2 * 40, 33, 20, 40);
        gemm(
            ColMajorMut::columns(&mut got, 3, 20),
            -1.0,
            ColMajor::columns(&big, 1, 33),
            b,
            1.0,
        );
        assert_eq!(bits(&got), bits(&want));
        assert_ne!(bits(&got), bits(&c0));
        // Rows of a taller matrix.
        let mut want = DMatrix::zeros(12, 30);
        want.gemm(1.0, &big.rows(7, 12).columns(0, 40), &rhs, 0.0);
        let mut got = DMatrix::zeros(12, 30);
        gemm(
            ColMajorMut::of(&mut got),
            1.0,
            ColMajor::rows(&big, 7, 12),
            ColMajor::of(&rhs),
            0.0,
        );
        assert_eq!(bits(&got), bits(&want));
    }
}

/// Time per product against nalgebra's, on the shapes `bench estimator`'s
/// `quick_loop` runs (issue #17; a figure to read, not a pass/fail check:
/// `cargo test --release -p estimator --lib gemm::timing -- --ignored
/// --nocapture`, on one core with `taskset -c 1`). The three agree bit for
/// bit, which it asserts.
#[cfg(test)]
mod timing {
    use super::*;

    #[test]
    #[ignore = "prints timings; run on an idle core"]
    fn products_of_the_update_against_nalgebra() {
        // propagation (Φ P_AA rows, P_AA columns Φᵀ); H P, S, L_A with
        // q = m = 72; P_AA −= W_A W_Aᵀ with dim_A = 87.
        for (m, k, n) in [
            (15, 15, 81),
            (81, 15, 15),
            (72, 72, 72),
            (87, 72, 72),
            (87, 72, 87),
        ] {
            let (a, b, c0) = super::tests::fixture(m, k, n);
            let x = b.transpose();
            let run = |which: usize, c: &mut DMatrix<f64>| match which {
                0 => c.gemm(1.0, &a, &b, 0.5),
                1 => gemm(
                    ColMajorMut::of(c),
                    1.0,
                    ColMajor::of(&a),
                    ColMajor::of(&b),
                    0.5,
                ),
                _ => gemm_nt(
                    ColMajorMut::of(c),
                    1.0,
                    ColMajor::of(&a),
                    ColMajor::of(&x),
                    0.5,
                ),
            };
            let once: Vec<Vec<u64>> = (0..3)
                .map(|w| {
                    let mut c = c0.clone();
                    run(w, &mut c);
                    c.iter().map(|v| v.to_bits()).collect()
                })
                .collect();
            assert!(once[1] == once[0] && once[2] == once[0], "{m}x{k}x{n}");
            let reps = 20_000;
            let mut best = [f64::MAX; 3];
            for _ in 0..5 {
                for (w, best) in best.iter_mut().enumerate() {
                    let mut c = c0.clone();
                    let t = std::time::Instant::now();
                    for _ in 0..reps {
                        run(w, &mut c);
                    }
                    *best = best.min(t.elapsed().as_secs_f64() / reps as f64 * 1e9);
                }
            }
            eprintln!(
                "{m}x{k}x{n}: nalgebra {:.0} ns, gemm {:.0} ns ({:.2}x), gemm_nt {:.0} ns ({:.2}x)",
                best[0],
                best[1],
                best[1] / best[0],
                best[2],
                best[2] / best[0]
            );
        }
    }
}
