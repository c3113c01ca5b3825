//! The cross-covariance `P_AS` in deferred, factored form
//! `P_AS = [T G | X]` (see the parent module docs for the algebra and the
//! per-operation costs).

use nalgebra::{
    DMatrix, DMatrixView, DMatrixViewMut, Dyn, Matrix6, MatrixView, MatrixViewMut, SMatrix,
};

use super::{IMU_DIM, POSE_DIM};
use crate::gemm::{ColMajor, ColMajorMut, gemm};
use crate::kernels::{all_finite, fit};

/// A dynamically sized view with arbitrary row and column strides.
pub(super) type StridedView<'a> = MatrixView<'a, f64, Dyn, Dyn, Dyn, Dyn>;
/// Mutable counterpart of [`StridedView`].
pub(super) type StridedViewMut<'a> = MatrixViewMut<'a, f64, Dyn, Dyn, Dyn, Dyn>;

/// Spare basis rows allocated beyond `nb + 6 (capacity + 1)`, so that a few
/// extra clones at the next flush do not force a re-layout of `G`.
const ROW_SLACK: usize = 4 * POSE_DIM;

/// Column-major view of `nrows × ncols` starting at `offset` with leading
/// dimension `ld`.
pub(super) fn strided(
    data: &[f64],
    offset: usize,
    nrows: usize,
    ncols: usize,
    ld: usize,
) -> StridedView<'_> {
    let len = if nrows == 0 || ncols == 0 {
        0
    } else {
        (ncols - 1) * ld + nrows
    };
    let data = if len == 0 {
        &[]
    } else {
        &data[offset..offset + len]
    };
    StridedView::from_slice_with_strides(data, nrows, ncols, 1, ld.max(nrows))
}

/// Mutable counterpart of [`strided`].
pub(super) fn strided_mut(
    data: &mut [f64],
    offset: usize,
    nrows: usize,
    ncols: usize,
    ld: usize,
) -> StridedViewMut<'_> {
    let len = if nrows == 0 || ncols == 0 {
        0
    } else {
        (ncols - 1) * ld + nrows
    };
    let data = if len == 0 {
        &mut []
    } else {
        &mut data[offset..offset + len]
    };
    StridedViewMut::from_slice_with_strides_mut(data, nrows, ncols, 1, ld.max(nrows))
}

/// `P_SS(i, j)` (6×6) from the block lower-triangular rows `p_ss`, all
/// explicit (no factored `P_AS`, e.g. Exact mode, or after a flush).
pub(super) fn p_ss_block(p_ss: &[DMatrix<f64>], i: usize, j: usize) -> Matrix6<f64> {
    if i >= j {
        Matrix6::from_fn(|a, b| p_ss[i][(a, POSE_DIM * j + b)])
    } else {
        Matrix6::from_fn(|a, b| p_ss[j][(b, POSE_DIM * i + a)])
    }
}

/// `P_AS = [T G | X]`: `T` (`rows × r`) times the basis `G` (`r × 6 n0`) for
/// the `n0` keyframes present at the last flush, then the explicit columns
/// `X` (`rows × 6 p`) of the `p` keyframes inserted since.
///
/// `G` is stored column-major with leading dimension `ld`: rows `0..nb` are
/// `P_AS` as materialized at the last flush, rows `nb + 6 i ..` the
/// `P_SS(basis_keyframes[i], 0..n0)` block rows copied in by Schmidt updates.
#[derive(Clone, Debug)]
pub(super) struct CrossCovariance {
    /// Basis `G`, column-major, `ld` rows allocated per column, `6 n0` columns.
    g: Vec<f64>,
    /// Leading dimension of `g`.
    ld: usize,
    /// Rows of `G` holding the materialized base.
    nb: usize,
    /// Keyframes covered by `G` (present at the last flush).
    n0: usize,
    /// Keyframes whose `P_SS` rows are basis rows `nb + 6 i ..`.
    basis_keyframes: Vec<usize>,
    /// `T`: `rows × (nb + 6 · basis_keyframes.len())`.
    t: DMatrix<f64>,
    /// `X`: `rows × 6 p`, the columns of keyframes `n0..n0 + p`.
    x: DMatrix<f64>,
    /// Deferred `P_SS` rows of the pending keyframes: `P_SS(n0 + i, 0..n0) =
    /// snaps[i] G(0..snaps[i].ncols(), :)` (the promoted clone's row of `T`
    /// at insertion; `G`'s rows never change between flushes). The stored
    /// `P_SS` row holds only its columns `n0..` until the next flush.
    snaps: Vec<DMatrix<f64>>,
    /// Snapshots a flush released, for the next ones' allocations
    /// (performance only: overwritten before read).
    spare_snaps: Vec<DMatrix<f64>>,
    /// Flush when more than this many basis row blocks or pending column
    /// blocks are deferred.
    capacity: usize,
    /// Keyframe columns per chunk of the flush product.
    chunk_keyframes: usize,
    /// Scratch of [`CrossCovariance::schmidt_update`]: the selected rows of
    /// `T` or `X`, or a keyframe's `P_SS` row blocks (performance only: it
    /// is overwritten before it is read).
    scratch: DMatrix<f64>,
    /// Spare buffers for `T` and `X`, which rebuilds of their rows fill and
    /// trade places with (performance only: overwritten before read).
    spare_t: DMatrix<f64>,
    spare_x: DMatrix<f64>,
    /// Scratch of [`CrossCovariance::flush`]: `[T; snaps]` and one chunk of
    /// its product with `G` (performance only: overwritten before read).
    flush_a: DMatrix<f64>,
    flush_out: DMatrix<f64>,
}

impl CrossCovariance {
    /// `rows × 6 n` zeros (`n` keyframes), nothing deferred.
    ///
    /// With no keyframe (`n = 0`) there is no basis: `G` has no columns, so
    /// `T G` is empty whatever `T` is, and `T` is kept with no columns
    /// (`nb = 0`) until the first flush makes one; propagation, cloning and
    /// marginalization then cost nothing here (the msckf never has a
    /// keyframe).
    pub(super) fn zeros(rows: usize, n: usize, capacity: usize, chunk_keyframes: usize) -> Self {
        let ld = Self::ld_for(rows, capacity);
        let nb = if n == 0 { 0 } else { rows };
        Self {
            g: vec![0.0; ld * POSE_DIM * n],
            ld,
            nb,
            n0: n,
            basis_keyframes: Vec::new(),
            t: DMatrix::identity(rows, nb),
            x: DMatrix::zeros(rows, 0),
            snaps: Vec::new(),
            spare_snaps: Vec::new(),
            capacity,
            chunk_keyframes,
            scratch: DMatrix::zeros(0, 0),
            spare_t: DMatrix::zeros(0, 0),
            spare_x: DMatrix::zeros(0, 0),
            flush_a: DMatrix::zeros(0, 0),
            flush_out: DMatrix::zeros(0, 0),
        }
    }

    /// `T` and `X` (the parts every operation rewrites) are finite.
    pub(super) fn small_parts_finite(&self) -> bool {
        all_finite(self.t.as_slice()) && all_finite(self.x.as_slice())
    }

    /// Every stored number of the factored form, by part: `T`, `G` (its
    /// whole allocation), `X` and the deferred snapshots (for
    /// [`super::StorageSnapshot`]).
    pub(super) fn stored_parts(&self) -> impl Iterator<Item = &[f64]> {
        [self.t.as_slice(), self.g.as_slice(), self.x.as_slice()]
            .into_iter()
            .chain(self.snaps.iter().map(|m| m.as_slice()))
    }

    /// Leading dimension with room for `capacity + 1` basis row blocks.
    fn ld_for(rows: usize, capacity: usize) -> usize {
        rows + POSE_DIM * (capacity + 1) + ROW_SLACK
    }

    /// Set the deferral capacity (flushing first if it is exceeded).
    pub(super) fn set_capacity(&mut self, capacity: usize, p_ss: &mut [DMatrix<f64>]) {
        self.capacity = capacity;
        self.maybe_flush(p_ss);
    }

    /// `P_SS(i, j)` (6×6): deferred blocks (row of a pending keyframe,
    /// column of a basis keyframe) as `snap G(:, j)` (O(r)), the rest read
    /// from `p_ss`.
    pub(super) fn p_ss_block(&self, p_ss: &[DMatrix<f64>], i: usize, j: usize) -> Matrix6<f64> {
        let (hi, lo) = if i >= j { (i, j) } else { (j, i) };
        if self.p_ss_block_is_stored(i, j) {
            return p_ss_block(p_ss, i, j);
        }
        let snap = &self.snaps[hi - self.n0];
        let g = ColMajor::new(
            &self.g,
            POSE_DIM * lo * self.ld,
            snap.ncols(),
            POSE_DIM,
            self.ld,
        );
        // On the stack, with nalgebra's bits (`gemm`).
        let mut blk = Matrix6::zeros();
        gemm(
            ColMajorMut::of_static(&mut blk),
            1.0,
            ColMajor::of(snap),
            g,
            0.0,
        );
        if i >= j { blk } else { blk.transpose() }
    }

    /// Whether block `P_SS(i, j)` is stored as it is (not deferred to the
    /// next flush, where [`CrossCovariance::p_ss_block`] computes it).
    pub(super) fn p_ss_block_is_stored(&self, i: usize, j: usize) -> bool {
        let (hi, lo) = if i >= j { (i, j) } else { (j, i) };
        hi < self.n0 || lo >= self.n0
    }

    /// Whether `P_SS` row `k` is deferred (its columns `0..6 n0` are not
    /// stored yet).
    pub(super) fn p_ss_row_deferred(&self, k: usize) -> bool {
        k >= self.n0 && self.n0 > 0
    }

    /// Set the flush chunk size.
    pub(super) fn set_chunk_keyframes(&mut self, chunk_keyframes: usize) {
        self.chunk_keyframes = chunk_keyframes.max(1);
    }

    /// Rows of `P_AS` (`dim_A`).
    pub(super) fn rows(&self) -> usize {
        self.t.nrows()
    }

    /// Basis rows `r`.
    fn r(&self) -> usize {
        self.t.ncols()
    }

    /// Keyframe columns pending in `X`.
    fn pending(&self) -> usize {
        self.x.ncols() / POSE_DIM
    }

    /// Keyframes (column blocks) of `P_AS`.
    pub(super) fn keyframes(&self) -> usize {
        self.n0 + self.pending()
    }

    /// `P_AS ← Φ P_AS` with `Φ = blockdiag(Φ_II, I)`: the 15 IMU rows of `T`
    /// and `X`. O(r + p).
    pub(super) fn propagate(&mut self, phi_imu: &SMatrix<f64, IMU_DIM, IMU_DIM>) {
        // Through the reused scratch (the product of `Φ_II * rows`, the same
        // bits).
        let mut top = std::mem::take(&mut self.scratch);
        for m in [&mut self.t, &mut self.x] {
            fit(&mut top, IMU_DIM, m.ncols());
            gemm(
                ColMajorMut::of(&mut top),
                1.0,
                ColMajor::of_static(phi_imu),
                ColMajor::rows(m, 0, IMU_DIM),
                0.0,
            );
            m.rows_mut(0, IMU_DIM).copy_from(&top);
        }
        self.scratch = top;
    }

    /// [`Self::propagate`] with `Φ_IX` on the rows right after the IMU's
    /// (the IMU calibration blocks): `top ← Φ_II top + Φ_IX rows(15..)`.
    pub(super) fn propagate_calibrated(
        &mut self,
        phi_imu: &SMatrix<f64, IMU_DIM, IMU_DIM>,
        phi_x: &DMatrix<f64>,
    ) {
        let nx = phi_x.ncols();
        for m in [&mut self.t, &mut self.x] {
            let mut top = phi_imu * m.rows(0, IMU_DIM);
            top.gemm(1.0, phi_x, &m.rows(IMU_DIM, nx), 1.0);
            m.rows_mut(0, IMU_DIM).copy_from(&top);
        }
    }

    /// Append six rows copying rows `0..6` (stochastic cloning). O(r + p).
    pub(super) fn duplicate_pose_rows(&mut self) {
        let rows = self.rows();
        for (m, spare) in [
            (&mut self.t, &mut self.spare_t),
            (&mut self.x, &mut self.spare_x),
        ] {
            // Rebuilt in the spare buffer, which then trades places with
            // `m` (so that the two allocations are reused, not replaced).
            fit(spare, rows + POSE_DIM, m.ncols());
            spare.rows_mut(0, rows).copy_from(m);
            spare
                .rows_mut(rows, POSE_DIM)
                .copy_from(&m.rows(0, POSE_DIM));
            std::mem::swap(m, spare);
        }
    }

    /// Delete the six rows starting at `r0`. O(r + p).
    pub(super) fn remove_pose_rows(&mut self, r0: usize) {
        let rows = self.rows();
        let tail = rows - r0 - POSE_DIM;
        for (m, spare) in [
            (&mut self.t, &mut self.spare_t),
            (&mut self.x, &mut self.spare_x),
        ] {
            fit(spare, rows - POSE_DIM, m.ncols());
            spare.rows_mut(0, r0).copy_from(&m.rows(0, r0));
            spare
                .rows_mut(r0, tail)
                .copy_from(&m.rows(r0 + POSE_DIM, tail));
            std::mem::swap(m, spare);
        }
    }

    /// The `rows × 6` block column of keyframe `k`: `T G(:, k)` (`rows·r·6`
    /// multiply-adds) or a copy from `X`.
    pub(super) fn column_block(&self, k: usize) -> DMatrix<f64> {
        let mut out = DMatrix::zeros(self.rows(), POSE_DIM);
        self.column_block_into(k, ColMajorMut::of(&mut out));
        out
    }

    /// [`CrossCovariance::column_block`] into `out` (`rows × 6`; every entry
    /// is written, none is read).
    pub(super) fn column_block_into(&self, k: usize, mut out: ColMajorMut<'_>) {
        if k >= self.n0 {
            out.view()
                .copy_from(&self.x.columns(POSE_DIM * (k - self.n0), POSE_DIM));
            return;
        }
        let g = ColMajor::new(&self.g, POSE_DIM * k * self.ld, self.r(), POSE_DIM, self.ld);
        gemm(out, 1.0, ColMajor::of(&self.t), g, 0.0);
    }

    /// Insert a keyframe from the six active rows starting at `r0`: its
    /// `P_SS` row over the pending columns is written into `out` (`6 × 6 p`,
    /// from `X`), its row over the basis columns is deferred as the snapshot
    /// `T(r0.., :)` (O(r)), and `col` (`rows × 6`) becomes its `P_AS` block
    /// column in `X`. The rows themselves are removed by the caller.
    ///
    /// The snapshot reuses one a flush released, and `X` grows in place (its
    /// storage is column-major, so new columns append to it), so a keyframe
    /// allocates here only when a buffer reaches a new size.
    pub(super) fn insert_keyframe(
        &mut self,
        r0: usize,
        col: &DMatrixView<'_, f64>,
        out: &mut DMatrixViewMut<'_, f64>,
    ) {
        let base = POSE_DIM * self.n0;
        out.columns_mut(base, self.x.ncols())
            .copy_from(&self.x.rows(r0, POSE_DIM));
        if self.n0 > 0 {
            let mut snap = self
                .spare_snaps
                .pop()
                .unwrap_or_else(|| DMatrix::zeros(0, 0));
            fit(&mut snap, POSE_DIM, self.t.ncols());
            snap.copy_from(&self.t.rows(r0, POSE_DIM));
            self.snaps.push(snap);
        }
        let (rows, p) = self.x.shape();
        assert_eq!(col.shape(), (rows, POSE_DIM), "a P_AS block column");
        let mut data: Vec<f64> = std::mem::replace(&mut self.x, DMatrix::zeros(0, 0))
            .data
            .into();
        data.reserve(rows * POSE_DIM);
        for c in col.column_iter() {
            data.extend(c.iter());
        }
        self.x = DMatrix::from_vec(rows, p + POSE_DIM, data);
    }

    /// Schmidt update `P_AS ← P_AS − F E` (eq. 19), with `F = L_A S⁻¹ H_c`
    /// (`rows × q`) and `E` the `P_AS` rows of the touched active blocks
    /// followed by the `P_SS` rows of the touched keyframes. `active` lists
    /// `(row offset, dim)` of the active blocks (columns `0..q_A` of `f`, in
    /// order), `keyframes` `(k, column of f)` of the keyframe blocks.
    ///
    /// `T ← T − F_A T(active rows, :)`, `X` likewise (O(rows·q_A·(r + 6p)));
    /// each touched keyframe adds its `P_SS` row to the basis (an O(n) copy)
    /// and `−F_k` to `T`, or adds to the coefficients of a basis row already
    /// there.
    pub(super) fn schmidt_update(
        &mut self,
        f: &DMatrix<f64>,
        active: &[(usize, usize)],
        keyframes: &[(usize, usize)],
        p_ss: &mut [DMatrix<f64>],
    ) {
        let q_a: usize = active.iter().map(|a| a.1).sum();
        // The selected rows of T or X, then a keyframe's P_SS row blocks.
        let mut scratch = std::mem::take(&mut self.scratch);
        for m in [&mut self.t, &mut self.x] {
            if m.ncols() == 0 || q_a == 0 {
                continue;
            }
            fit(&mut scratch, q_a, m.ncols());
            let mut row = 0;
            for &(o, d) in active {
                scratch.rows_mut(row, d).copy_from(&m.rows(o, d));
                row += d;
            }
            gemm(
                ColMajorMut::of(m),
                -1.0,
                ColMajor::columns(f, 0, q_a),
                ColMajor::of(&scratch),
                1.0,
            );
        }
        for &(k, col) in keyframes {
            let f_k = f.columns(col, POSE_DIM);
            // Pending columns: X −= F_k P_SS(k, n0..).
            let p = self.pending();
            if p > 0 {
                fit(&mut scratch, POSE_DIM, POSE_DIM * p);
                for j in 0..p {
                    scratch
                        .columns_mut(POSE_DIM * j, POSE_DIM)
                        .copy_from(&self.p_ss_block(p_ss, k, self.n0 + j));
                }
                gemm(
                    ColMajorMut::of(&mut self.x),
                    -1.0,
                    ColMajor::columns(f, col, POSE_DIM),
                    ColMajor::of(&scratch),
                    1.0,
                );
            }
            if self.n0 == 0 {
                continue;
            }
            // Basis columns: T G −= F_k P_SS(k, 0..n0); for a pending
            // keyframe that row is snaps[k − n0] G, so only T changes.
            if k >= self.n0 {
                let snap = &self.snaps[k - self.n0];
                gemm(
                    ColMajorMut::columns(&mut self.t, 0, snap.ncols()),
                    -1.0,
                    ColMajor::columns(f, col, POSE_DIM),
                    ColMajor::of(snap),
                    1.0,
                );
                continue;
            }
            let c = match self.basis_keyframes.iter().position(|&b| b == k) {
                Some(i) => self.nb + POSE_DIM * i,
                None => self.push_basis_row(k, p_ss),
            };
            let mut t_k = self.t.columns_mut(c, POSE_DIM);
            t_k -= &f_k;
        }
        self.scratch = scratch;
        self.maybe_flush(p_ss);
    }

    /// Copy `P_SS(k, 0..n0)` into the next basis rows and give `T` six zero
    /// columns for it; returns the first new column of `T`. O(n0).
    fn push_basis_row(&mut self, k: usize, p_ss: &[DMatrix<f64>]) -> usize {
        let r = self.r();
        if r + POSE_DIM > self.ld {
            self.relayout(Self::ld_for(self.nb, self.capacity).max(r + POSE_DIM));
        }
        let ld = self.ld;
        // Blocks (k, j), j ≤ k: columns of row k, contiguous six-vectors.
        let lo = (k + 1).min(self.n0);
        let row_k = p_ss[k].as_slice();
        for c in 0..POSE_DIM * lo {
            self.g[c * ld + r..c * ld + r + POSE_DIM]
                .copy_from_slice(&row_k[c * POSE_DIM..(c + 1) * POSE_DIM]);
        }
        // Blocks (k, j), j > k: transposes of P_SS(j, k).
        for j in lo..self.n0 {
            let row_j = p_ss[j].as_slice();
            for b in 0..POSE_DIM {
                let c = POSE_DIM * j + b;
                for a in 0..POSE_DIM {
                    self.g[c * ld + r + a] = row_j[(POSE_DIM * k + a) * POSE_DIM + b];
                }
            }
        }
        self.basis_keyframes.push(k);
        // Six zero columns appended to the column-major storage. `Vec`'s
        // growth is amortized; nalgebra's `resize_horizontally_mut` reserves
        // exactly, so it reallocated `T` for every basis row.
        let rows = self.t.nrows();
        debug_assert_eq!(self.t.ncols(), r, "T has a column per basis entry");
        let mut data: Vec<f64> = std::mem::replace(&mut self.t, DMatrix::zeros(0, 0))
            .data
            .into();
        data.resize(rows * (r + POSE_DIM), 0.0);
        self.t = DMatrix::from_vec(rows, r + POSE_DIM, data);
        r
    }

    /// Re-layout `G` with leading dimension `ld` (≥ r). O(n0).
    fn relayout(&mut self, ld: usize) {
        let r = self.r();
        let ncols = POSE_DIM * self.n0;
        let mut g = vec![0.0; ld * ncols];
        for c in 0..ncols {
            g[c * ld..c * ld + r].copy_from_slice(&self.g[c * self.ld..c * self.ld + r]);
        }
        self.g = g;
        self.ld = ld;
    }

    /// Flush if more than `capacity` row or column blocks are deferred.
    pub(super) fn maybe_flush(&mut self, p_ss: &mut [DMatrix<f64>]) {
        if self.basis_keyframes.len() > self.capacity || self.pending() > self.capacity {
            self.flush(p_ss);
        }
    }

    /// Materialize: `G ← [T G | X]`, the deferred `P_SS` rows
    /// `P_SS(n0 + i, 0..n0) ← snaps[i] G`, `T ← I`, nothing deferred. One
    /// product `[T; snaps] G`: O((rows + 6p) · r · 6 n0), chunked, in place.
    pub(super) fn flush(&mut self, p_ss: &mut [DMatrix<f64>]) {
        let rows = self.rows();
        if self.basis_keyframes.is_empty()
            && self.x.ncols() == 0
            && (self.n0 == 0 || self.t == DMatrix::identity(rows, rows))
        {
            return;
        }
        let r = self.r();
        let needed = rows + POSE_DIM * (self.capacity + 1);
        let ld = if needed <= self.ld {
            self.ld
        } else {
            Self::ld_for(rows, self.capacity)
        };
        let n0 = self.n0;
        let mut g = if ld == self.ld {
            std::mem::take(&mut self.g)
        } else {
            vec![0.0; ld * POSE_DIM * n0]
        };
        let chunk = self.chunk_keyframes.max(1);
        let ns = self.snaps.len();
        let a = self.stacked_t_and_snaps();
        let mut tmp = std::mem::take(&mut self.flush_out);
        let mut kf0 = 0;
        while kf0 < n0 {
            let kf1 = (kf0 + chunk).min(n0);
            let w = POSE_DIM * (kf1 - kf0);
            let off = POSE_DIM * kf0;
            fit(&mut tmp, a.nrows(), w);
            {
                let src = if ld == self.ld {
                    ColMajor::new(&g, off * ld, r, w, ld)
                } else {
                    ColMajor::new(&self.g, off * self.ld, r, w, self.ld)
                };
                // nalgebra's bits, without its packing allocation.
                gemm(ColMajorMut::of(&mut tmp), 1.0, ColMajor::of(&a), src, 0.0);
            }
            // Slice copies (contiguous columns) into the new base and the
            // deferred P_SS rows.
            let tmp_rows = tmp.nrows();
            let t = tmp.as_slice();
            for c in 0..w {
                let src = &t[c * tmp_rows..(c + 1) * tmp_rows];
                let dst = (off + c) * ld;
                g[dst..dst + rows].copy_from_slice(&src[..rows]);
                for i in 0..ns {
                    let s0 = rows + POSE_DIM * i;
                    let row = p_ss[n0 + i].as_mut_slice();
                    row[(off + c) * POSE_DIM..(off + c + 1) * POSE_DIM]
                        .copy_from_slice(&src[s0..s0 + POSE_DIM]);
                }
            }
            kf0 = kf1;
        }
        // Append X.
        let p = self.pending();
        g.resize(ld * POSE_DIM * (n0 + p), 0.0);
        for c in 0..POSE_DIM * p {
            let dst = (POSE_DIM * n0 + c) * ld;
            g[dst..dst + rows].copy_from_slice(self.x.column(c).as_slice());
        }
        self.g = g;
        self.ld = ld;
        self.nb = rows;
        self.n0 = n0 + p;
        self.basis_keyframes.clear();
        self.spare_snaps.append(&mut self.snaps);
        self.flush_a = a;
        self.flush_out = tmp;
        // T ← I in its own allocation (which the basis rows to come grow).
        fit(&mut self.t, rows, rows);
        self.t.fill(0.0);
        self.t.fill_diagonal(1.0);
        // X keeps its allocation for the pending columns to come.
        fit(&mut self.x, rows, 0);
    }

    /// The flush's left factor `[T; snaps]` (each snapshot zero-padded to
    /// `r` columns) in the kept scratch, which the caller puts back.
    fn stacked_t_and_snaps(&mut self) -> DMatrix<f64> {
        let (rows, r) = (self.rows(), self.r());
        let mut a = std::mem::take(&mut self.flush_a);
        fit(&mut a, rows + POSE_DIM * self.snaps.len(), r);
        a.fill(0.0);
        a.rows_mut(0, rows).copy_from(&self.t);
        for (i, snap) in self.snaps.iter().enumerate() {
            a.view_mut((rows + POSE_DIM * i, 0), (POSE_DIM, snap.ncols()))
                .copy_from(snap);
        }
        a
    }

    /// After [`CrossCovariance::flush`]: `P_AS` itself, as `(data, ld)` with
    /// `P_AS(i, c) = data[c · ld + i]`.
    pub(super) fn materialized(&self) -> (&[f64], usize) {
        debug_assert!(self.basis_keyframes.is_empty() && self.x.ncols() == 0);
        (&self.g, self.ld)
    }

    /// After [`CrossCovariance::flush`]: `P_AS` itself, as `(data, ld)` with
    /// `P_AS(i, c) = data[c · ld + i]`.
    pub(super) fn materialized_mut(&mut self) -> (&mut [f64], usize) {
        debug_assert!(self.basis_keyframes.is_empty() && self.x.ncols() == 0);
        debug_assert!(self.t == DMatrix::identity(self.rows(), self.rows()));
        (&mut self.g, self.ld)
    }

    /// Bytes held (allocated capacity of `G`, plus `T` and `X`).
    pub(super) fn bytes(&self) -> usize {
        (self.g.capacity()
            + self.t.len()
            + self.x.len()
            + self.snaps.iter().map(DMatrix::len).sum::<usize>())
            * size_of::<f64>()
    }
}
