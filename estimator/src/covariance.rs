//! The covariance owner: the only code that reads or writes the filter covariance.
//!
//! # State and partition (paper eq. 10-11)
//!
//! The error state is `x = [x_A; x_S]` with the *active* state
//! `x_A = [x_I; x_K; x_C1 … x_Cm]` (IMU `[δθ, δp, δv, δb_g, δb_a]`, [`IMU_DIM`] = 15,
//! then the online-calibration blocks `x_K` that are enabled (none by
//! default; layout in [`crate::calibration`]: static states, `Φ = I` and no
//! noise on them, so propagation still changes the 15 IMU rows only; the IMU
//! intrinsics, first among them, add `Φ` columns to those rows), then
//! the stochastic clones of the sliding window, oldest first, each
//! `[δθ, δp]`, [`POSE_DIM`] = 6) and the *keyframe* (Schmidt nuisance) state
//! `x_S = [x_S1 … x_Sn]`, each a `[δθ, δp]` pose. The covariance is kept as
//! three separately stored matrices (eq. 11)
//!
//! ```text
//!     P = [ P_AA  P_AS ]      P_AA: dim_A × dim_A   (dim_A = 15 + dim_K + 6 m, bounded)
//!         [ P_SA  P_SS ]      P_AS: dim_A × 6n,  P_SS: 6n × 6n
//! ```
//!
//! # Operations
//!
//! * **Propagation** (eq. 12). With `Φ = blockdiag(Φ_II, I)` and noise on the
//!   IMU only: `P_AA ← Φ P_AA Φᵀ + Q`, `P_AS ← Φ P_AS` (only the 15 IMU rows
//!   change; in the factored form below only those of `T` and `X`: O(1) in
//!   n), `P_SS` untouched. `Φ_II` and `Q` are compounded over the IMU samples
//!   between two images by the caller.
//! * **Stochastic cloning**: a new clone whose error is exactly the IMU's
//!   `[δθ, δp]`, i.e. `P ← J P Jᵀ` with `J` copying those rows: the clone's
//!   rows/columns are copies of the IMU's first six (rows of `P_AA`, `T`, `X`:
//!   O(1) in n).
//! * **Marginalization** of a clone deletes its rows/columns of `P_AA` and its
//!   rows of `P_AS` (rows of `T`, `X`: O(1) in n; `P_SS` is never touched).
//! * **Keyframe insertion** (IV-B.4): clone `i`'s column of `P_AA` becomes the
//!   new block column of `P_AS`, its row of `P_AS` becomes the new block row of
//!   `P_SS` (with its `P_AA` diagonal block as the new diagonal block), then
//!   it leaves the active state. The `P_SS` row is O(n) storage; its part
//!   over the basis columns is deferred (below) and written at the next
//!   flush.
//! * **Update** (eq. 13-19). For `r = H_A x̃_A + H_S x̃_S + n`, `n ~ N(0, σ²I)`:
//!   `S = H P Hᵀ + σ²I` from the touched blocks only (O(1)),
//!   `L_A = P_AA H_Aᵀ + P_AS H_Sᵀ`, `L_S = P_SA H_Aᵀ + P_SS H_Sᵀ` (eq. 14),
//!   gain `K_A = L_A S⁻¹` (the optimal gain of the active state, eq. 15).
//!   - [`KeyframeMode::Schmidt`]: `K_S = 0`, `x_S` is not corrected (eq. 16),
//!     `P_AA ← P_AA − L_A S⁻¹ L_Aᵀ`, `P_AS ← P_AS − L_A S⁻¹ L_Sᵀ`,
//!     `P_SS` unchanged (eq. 18-19). O(n).
//!   - [`KeyframeMode::Full`]: the standard EKF (eq. 17): also
//!     `δx_S = L_S S⁻¹ r` and `P_SS ← P_SS − L_S S⁻¹ L_Sᵀ`. O(n²).
//!   - [`KeyframeMode::Exact`]: keyframes are treated as perfectly known (zero
//!     covariance, zero correlation): `S = H_A P_AA H_Aᵀ + σ²I`, only `x_A` is
//!     corrected, `P_AS = 0` and `P_SS = 0` are not even stored.
//!
//!   Numerically, `S = C Cᵀ` (Cholesky), `W_A = L_A C⁻ᵀ`, `P_AA −= W_A W_Aᵀ`
//!   (symmetric by construction, then re-symmetrized), and the `P_AS` term is
//!   `L_A S⁻¹ L_Sᵀ = F E` with `F = Zᵀ H_c`, `Z = S⁻¹ L_Aᵀ` and
//!   `E = [P_AS rows of the touched active blocks; P_SS rows of the touched
//!   keyframes]` (so `L_Sᵀ = H_c E`, with `H_c` the compacted Jacobian).
//!   Splitting `F = [F_A | F_S]` by those two row groups, eq. 19 is a *left*
//!   multiplication plus a rank-6-per-keyframe term,
//!   `P_AS ← (I − F_A J) P_AS − Σ_k F_k P_SS(k, :)` (`J` selects the touched
//!   active rows), which the factored storage applies without touching the
//!   O(n) data. The full EKF materializes `P_AS` and updates it eagerly
//!   (O(n²) anyway), in cache-sized chunks of keyframe columns.
//!
//! # Storage (chosen for the O(n) operations above)
//!
//! * `P_AA`: a dense `dim_A × dim_A` matrix (small, rebuilt on clone changes).
//! * `P_AS`: deferred and factored (`cross.rs`), because every operation on
//!   it is a left multiplication by a small `dim_A`-sized matrix, a few new
//!   rank-6 terms, or new columns:
//!
//!   ```text
//!       P_AS = [ T G | X ]     T: dim_A × r,  G: r × 6 n0,  X: dim_A × 6 p
//!       G    = [ B ; P_SS(k_1, 0..n0) ; … ; P_SS(k_u, 0..n0) ]   (r = nb + 6u)
//!   ```
//!
//!   `B` (`nb × 6 n0`) is `P_AS` as materialized at the last *flush* (then
//!   `T = I`), the `n0` keyframes present then; the `k_i` are the keyframes
//!   touched by Schmidt updates since (their `P_SS` rows over those columns
//!   copied into `G`, which is column-major with spare rows for them); `X`
//!   holds the explicit columns of the `p` keyframes inserted since. The
//!   `P_SS` row of such a keyframe is stored over the columns `n0..` only; over
//!   `0..n0` it is the snapshot `T(clone rows, :)` (`6 × r`, so the row is
//!   `snap · G`; `G`'s rows never change between flushes). Per operation
//!   (`dim_A` ≈ 87, `q` Jacobian columns, `q_A` of them active):
//!   - propagate, clone, marginalize: rows of `T`, `X`: O(dim_A · (r + 6p));
//!   - Schmidt update: `T ← T − F_A T(J, :)`, `X` likewise
//!     (O(dim_A · q_A · (r + 6p))); a touched keyframe `k < n0` appends
//!     `P_SS(k, 0..n0)` to `G` (an O(n) copy, no arithmetic) and `−F_k` to
//!     `T` (or adds to its existing coefficients); a touched pending
//!     keyframe only changes `T` (`−F_k snap_k`);
//!   - keyframe insertion: O(dim_A · 6) (a column of `X`, a snapshot);
//!   - reading a `P_AS` block column (`block`, `marginal`,
//!     `innovation_covariance`, the update's `L_A`): `T G(:, k)`,
//!     O(dim_A · r · 6), independent of n; a deferred `P_SS` block `snap G(:, j)`,
//!     O(36 r);
//!   - flush, when more than `c` ([`Covariance::with_basis_capacity`], default
//!     [`DEFAULT_BASIS_CAPACITY`]) row blocks are in `G` or column blocks in
//!     `X`: one product `[T; snaps] G` writing the new `B` and the deferred
//!     `P_SS` rows, O((dim_A + 6p) · r · 6 n0), then `X` appended to `B`.
//!
//!   In the benchmark's steady state (one loop closure and one insertion per
//!   image, `u ≈ p ≈ c`) the amortized cost is ≈ `(dim_A + 6c)² · 6n / c`
//!   multiply-adds per image, minimal near `6c = dim_A` (≈ 12.5 M at
//!   n = 1000, flat for c ∈ [12, 16]) against `dim_A · q · 6n` ≈ 41 M for
//!   the eager update, and as one large gemm instead of one per image. `to_dense`
//!   reads block column by block column, through the same code as `block`.
//! * `P_SS`: block lower-triangular rows, row `k` a `6 × 6(k+1)` matrix holding
//!   the blocks `(k, 0..=k)`; appending keyframe `k` allocates exactly row `k`
//!   (no reallocation of the O(n²) storage ever), and `P_SS(j, k)` for `j < k`
//!   is read as the transpose of `P_SS(k, j)`.

use std::fmt;

use nalgebra::{
    DMatrix, DMatrixViewMut, DVector, Dyn, Matrix, Matrix6, RawStorage, SMatrix, SVector, U1,
};

mod cross;
mod gain;

use cross::{CrossCovariance, p_ss_block, strided, strided_mut};
use gain::UpdateScratch;

use crate::calibration::{CalibVar, CalibrationLayout};
use crate::gemm::{ColMajor, ColMajorMut, gemm, gemm_nt};
use crate::kernels::{all_finite, fit, tr_mul_into};

/// Dimension of the IMU error state `[δθ, δp, δv, δb_g, δb_a]`.
pub const IMU_DIM: usize = 15;
/// Dimension of a pose error `[δθ, δp]` (clones and keyframes).
pub const POSE_DIM: usize = 6;

/// Default of [`Covariance::with_basis_capacity`]: at most this many
/// keyframe row blocks in the basis `G`, and as many pending keyframe column
/// blocks in `X`, before `P_AS` is materialized again (see the module docs
/// for how it was chosen).
pub const DEFAULT_BASIS_CAPACITY: usize = 16;
/// Keyframes per chunk of `P_AS` columns in the update (64 keyframes = 384
/// columns: the chunk of `E` stays in L2 for a ~80-row measurement).
const CHUNK_KEYFRAMES: usize = 64;

/// A block of the state vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StateVar {
    /// The IMU state `[δθ, δp, δv, δb_g, δb_a]` ([`IMU_DIM`]).
    Imu,
    /// A calibration block (active, right after the IMU; see
    /// [`crate::calibration`]).
    Calib(CalibVar),
    /// Clone at this position in the current window (0 = oldest), `[δθ, δp]`.
    Clone(usize),
    /// Keyframe with this insertion index (never changes), `[δθ, δp]`.
    Keyframe(usize),
}

impl StateVar {
    /// Dimension of the block ([`IMU_DIM`] or [`POSE_DIM`]).
    pub fn dim(self) -> usize {
        match self {
            StateVar::Imu => IMU_DIM,
            StateVar::Calib(c) => c.dim(),
            StateVar::Clone(_) | StateVar::Keyframe(_) => POSE_DIM,
        }
    }
}

/// How keyframe states are treated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum KeyframeMode {
    /// Standard EKF over the whole state: keyframes are corrected and `P_SS`
    /// is updated (eq. 17, O(n²) per update).
    Full,
    /// Schmidt-Kalman: keyframes are nuisance states, `K_S = 0`; only `P_AA`
    /// and the cross-covariance `P_AS` are updated (eq. 19, O(n)).
    Schmidt,
    /// Keyframes are assumed perfectly known (zero covariance and zero
    /// correlation with the active state): overconfident, O(1) in `n`.
    Exact,
}

/// Jacobian of a stacked measurement, stored by the few blocks it touches.
///
/// Each block is `rows × var.dim()`; a variable may appear at most once.
/// Blocks not listed are zero.
#[derive(Clone, Debug, Default)]
pub struct SparseJacobian {
    /// Number of (whitened) measurement rows `m`.
    pub rows: usize,
    /// The non-zero blocks `H_var` (each `rows × var.dim()`).
    pub blocks: Vec<(StateVar, DMatrix<f64>)>,
}

/// The error-state correction an update produced (`δx = K r`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Correction {
    /// Correction of the IMU state `[δθ, δp, δv, δb_g, δb_a]`.
    pub imu: SVector<f64, IMU_DIM>,
    /// One correction per estimated calibration block, in layout order
    /// (empty without online calibration).
    pub calib: Vec<(CalibVar, DVector<f64>)>,
    /// One `[δθ, δp]` correction per clone, in window order.
    pub clones: Vec<SVector<f64, POSE_DIM>>,
    /// `(keyframe index, [δθ, δp])`: every keyframe in [`KeyframeMode::Full`],
    /// empty in the Schmidt and Exact modes (eq. 16).
    pub keyframes: Vec<(usize, SVector<f64, POSE_DIM>)>,
}

/// A copy of every number a [`Covariance`] stores, part by part (`P_AA`, the
/// factored `P_AS`, each `P_SS` row), to count what an operation wrote:
/// [`StorageSnapshot::entries_written_since`]. It measures the work from the
/// data, not from the code, so a loop nobody counted cannot hide: an
/// operation that updates `P_SS` writes O(n²) entries whatever the code
/// path. A test-and-benchmark tool (the copy is as large as the covariance).
#[derive(Clone, Debug, Default)]
pub struct StorageSnapshot {
    /// `(part kind, index) → numbers`: `(0, k)` the `P_SS` row of keyframe
    /// `k`, `(1, i)` the parts of the factored `P_AS`, `(2, 0)` `P_AA`.
    parts: std::collections::BTreeMap<(u8, usize), Vec<f64>>,
}

impl StorageSnapshot {
    /// Entries written between `earlier` and `self`: parts whose size
    /// changed count whole (they were rebuilt), others count the entries
    /// whose bits differ; parts that appeared count whole.
    pub fn entries_written_since(&self, earlier: &StorageSnapshot) -> usize {
        self.parts
            .iter()
            .map(|(key, now)| match earlier.parts.get(key) {
                Some(before) if before.len() == now.len() => now
                    .iter()
                    .zip(before)
                    .filter(|(a, b)| a.to_bits() != b.to_bits())
                    .count(),
                _ => now.len(),
            })
            .sum()
    }

    /// Numbers stored.
    pub fn len(&self) -> usize {
        self.parts.values().map(Vec::len).sum()
    }

    /// Nothing stored.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Failure of a covariance operation. The covariance is left unchanged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CovarianceError {
    /// The innovation covariance `S = H P Hᵀ + R` is not (numerically)
    /// positive definite, or not finite.
    #[error("innovation covariance is not positive definite")]
    NotPositiveDefinite,
    /// The covariance failed [`Covariance::check_health`] (the state is no
    /// longer trustworthy).
    #[error("covariance unhealthy: {0}")]
    Unhealthy(String),
    /// A Jacobian block refers to a clone or keyframe that does not exist.
    #[error("Jacobian block refers to {var:?}, which is not in the state")]
    UnknownVar {
        /// The offending variable.
        var: StateVar,
    },
    /// The same variable appears in two Jacobian blocks.
    #[error("Jacobian has two blocks for {var:?}")]
    DuplicateVar {
        /// The repeated variable.
        var: StateVar,
    },
    /// A Jacobian block has the wrong shape.
    #[error("Jacobian block for {var:?} is {found:?}, expected {expected:?}")]
    BlockShape {
        /// The variable of the block.
        var: StateVar,
        /// `(rows, var.dim())`.
        expected: (usize, usize),
        /// The block's shape.
        found: (usize, usize),
    },
    /// The residual length differs from the Jacobian row count.
    #[error("residual has {found} rows, Jacobian has {expected}")]
    ResidualLength {
        /// Jacobian rows.
        expected: usize,
        /// Residual length.
        found: usize,
    },
}

/// The filter covariance, partitioned and stored as described in the module
/// docs. All mutation goes through its methods.
#[derive(Clone)]
pub struct Covariance {
    mode: KeyframeMode,
    /// The calibration blocks after the IMU (empty: no online calibration).
    calib: CalibrationLayout,
    num_clones: usize,
    num_keyframes: usize,
    /// `P_AA`, `dim_A × dim_A`.
    p_aa: DMatrix<f64>,
    /// `P_AS` in factored form `[T G | X]` (`None` in Exact mode).
    p_as: Option<CrossCovariance>,
    /// Deferral capacity of `p_as` (performance only).
    basis_capacity: usize,
    /// `P_SS` block lower-triangular rows: `p_ss[k]` is `6 × 6(k+1)` holding
    /// `[P_SS(k,0) … P_SS(k,k)]`. Empty in Exact mode.
    p_ss: Vec<DMatrix<f64>>,
    /// Keyframes per chunk of `P_AS` columns in the update (performance only).
    chunk_keyframes: usize,
    /// The update's buffers, reused from image to image (performance only).
    scratch: UpdateScratch,
}

impl fmt::Debug for Covariance {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Covariance")
            .field("mode", &self.mode)
            .field("num_clones", &self.num_clones)
            .field("num_keyframes", &self.num_keyframes)
            .field("p_aa", &self.p_aa)
            .field("p_ss_bytes", &self.p_ss_bytes())
            .finish_non_exhaustive()
    }
}

/// Each stored keyframe's factored `P_AS` column among a list of variables,
/// evaluated once per list (O(dim_A · r) each), in buffers kept between
/// calls ([`Covariance::pose_blocks_with`]; performance only: every column is
/// overwritten before it is read).
#[derive(Clone, Debug, Default)]
pub struct KeyframeColumns {
    /// `slot[i]`: the column of the list's variable `i`, an index into
    /// `cols` (`None` for other variables; empty when the list holds no
    /// keyframe).
    slot: Vec<Option<usize>>,
    cols: Vec<DMatrix<f64>>,
    /// `keys[j]`: the keyframe whose column `cols[j]` holds, for the
    /// `keys.len()` columns evaluated (for this list, or in a
    /// [`ColumnMemo`] for every list since the memo began).
    keys: Vec<usize>,
}

impl KeyframeColumns {
    /// The column of the list's variable `i`, if it is a stored keyframe.
    fn get(&self, i: usize) -> Option<&DMatrix<f64>> {
        self.slot.get(i).copied().flatten().map(|j| &self.cols[j])
    }
}

/// The keyframes' factored `P_AS` columns evaluated against one covariance,
/// kept for every later list of the same covariance: the χ² gates of one
/// image, where every track with a keyframe observation needs that
/// keyframe's column (`T G_k`, `dim_A · r · 6` multiply-adds) and most of
/// them observe the same keyframe.
///
/// The memo holds a shared borrow of the covariance. While it exists the
/// covariance cannot change, so a kept column is exactly what a fresh
/// evaluation would give, bit for bit: the memo is sound by construction,
/// with no stamp to keep up to date.
#[derive(Debug)]
pub struct ColumnMemo<'c> {
    cov: &'c Covariance,
    kc: KeyframeColumns,
}

impl ColumnMemo<'_> {
    /// [`Covariance::pose_blocks_with`], with each keyframe's column
    /// evaluated at most once over the memo's life.
    ///
    /// # Panics
    /// If a variable is not in the state or not a pose.
    pub fn pose_blocks(&mut self, vars: &[StateVar], out: &mut Vec<Matrix6<f64>>) {
        self.cov.pose_blocks_in(vars, out, &mut self.kc, true);
    }

    /// Distinct keyframe columns evaluated so far.
    pub fn evaluated(&self) -> usize {
        self.kc.keys.len()
    }

    /// The buffers, for the next memo ([`Covariance::column_memo`] forgets
    /// their columns).
    pub fn into_buffers(self) -> KeyframeColumns {
        self.kc
    }
}

/// `M ← (M + Mᵀ)/2` for the square view `m`.
fn symmetrize(m: &mut DMatrixViewMut<'_, f64>) {
    let d = m.nrows();
    for j in 0..d {
        for i in (j + 1)..d {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}

impl Covariance {
    /// A covariance whose active state is the IMU only, with `P_II = p_imu`.
    pub fn new(p_imu: &SMatrix<f64, IMU_DIM, IMU_DIM>, mode: KeyframeMode) -> Self {
        Self::with_calibration(
            p_imu,
            CalibrationLayout::default(),
            &DVector::zeros(0),
            mode,
        )
    }

    /// A covariance whose active state is the IMU and the calibration blocks
    /// of `calib` (uncorrelated), with `P_II = p_imu` and the calibration
    /// prior variances `calib_var` (in layout order).
    ///
    /// # Panics
    /// If `calib_var.len() != calib.dim()`.
    pub fn with_calibration(
        p_imu: &SMatrix<f64, IMU_DIM, IMU_DIM>,
        calib: CalibrationLayout,
        calib_var: &DVector<f64>,
        mode: KeyframeMode,
    ) -> Self {
        assert_eq!(
            calib_var.len(),
            calib.dim(),
            "one prior variance per calibration entry"
        );
        let base = IMU_DIM + calib.dim();
        let mut p_aa = DMatrix::zeros(base, base);
        p_aa.view_mut((0, 0), (IMU_DIM, IMU_DIM)).copy_from(p_imu);
        symmetrize(&mut p_aa.view_mut((0, 0), (IMU_DIM, IMU_DIM)));
        for (i, v) in calib_var.iter().enumerate() {
            p_aa[(IMU_DIM + i, IMU_DIM + i)] = *v;
        }
        Self {
            mode,
            calib,
            num_clones: 0,
            num_keyframes: 0,
            p_aa,
            p_as: (mode != KeyframeMode::Exact)
                .then(|| CrossCovariance::zeros(base, 0, DEFAULT_BASIS_CAPACITY, CHUNK_KEYFRAMES)),
            basis_capacity: DEFAULT_BASIS_CAPACITY,
            p_ss: Vec::new(),
            chunk_keyframes: CHUNK_KEYFRAMES,
            scratch: UpdateScratch::default(),
        }
    }

    /// Set how many keyframes' columns of `P_AS` the update processes per
    /// gemm chunk (default 64; clamped to ≥ 1). A performance knob only: the
    /// result does not depend on it beyond rounding (the tests use tiny
    /// chunks to exercise the chunk boundaries).
    pub fn with_chunk_keyframes(mut self, chunk_keyframes: usize) -> Self {
        self.chunk_keyframes = chunk_keyframes.max(1);
        if let Some(p_as) = &mut self.p_as {
            p_as.set_chunk_keyframes(self.chunk_keyframes);
        }
        self
    }

    /// Set how many keyframe row blocks the factored `P_AS = [T G | X]` may
    /// defer in its basis `G` (and how many new keyframe column blocks in
    /// `X`) before it is materialized again (default
    /// [`DEFAULT_BASIS_CAPACITY`]; 0 materializes after every update that
    /// touches a keyframe and after every keyframe insertion). A performance
    /// knob only: the result does not depend on it beyond rounding (the tests
    /// use tiny capacities to exercise the flush boundaries).
    pub fn with_basis_capacity(mut self, capacity: usize) -> Self {
        self.basis_capacity = capacity;
        if let Some(p_as) = &mut self.p_as {
            p_as.set_capacity(capacity, &mut self.p_ss);
        }
        self
    }

    /// The same covariance with keyframes treated as `mode` from now on.
    ///
    /// Schmidt ↔ Full keeps every block (the keyframe covariance is simply
    /// updated, or not, by later updates). To Exact drops `P_AS` and `P_SS`;
    /// from Exact the keyframes start perfectly known (zero blocks).
    pub fn with_mode(mut self, mode: KeyframeMode) -> Self {
        let n = self.num_keyframes;
        match (self.mode, mode) {
            (a, b) if a == b => {}
            (_, KeyframeMode::Exact) => {
                self.p_as = None;
                self.p_ss = Vec::new();
            }
            (KeyframeMode::Exact, _) => {
                self.p_as = Some(CrossCovariance::zeros(
                    self.active_dim(),
                    n,
                    self.basis_capacity,
                    self.chunk_keyframes,
                ));
                self.p_ss = (0..n)
                    .map(|k| DMatrix::zeros(POSE_DIM, POSE_DIM * (k + 1)))
                    .collect();
            }
            _ => {}
        }
        self.mode = mode;
        self
    }

    /// How keyframes are treated.
    pub fn mode(&self) -> KeyframeMode {
        self.mode
    }

    /// Number of clones in the sliding window.
    pub fn num_clones(&self) -> usize {
        self.num_clones
    }

    /// Number of keyframes ever inserted (they are never removed).
    pub fn num_keyframes(&self) -> usize {
        self.num_keyframes
    }

    /// Dimension of the active state, `15 + calibration + 6 · num_clones`.
    pub fn active_dim(&self) -> usize {
        self.clones_start() + POSE_DIM * self.num_clones
    }

    /// Offset of the first clone: after the IMU and the calibration blocks.
    fn clones_start(&self) -> usize {
        IMU_DIM + self.calib.dim()
    }

    /// The calibration blocks in the active state.
    pub fn calibration_layout(&self) -> &CalibrationLayout {
        &self.calib
    }

    /// Dimension of the whole error state, `active_dim + 6 · num_keyframes`.
    pub fn dim(&self) -> usize {
        self.active_dim() + POSE_DIM * self.num_keyframes
    }

    /// The active-state covariance `P_AA` (`[IMU, clones…]`).
    pub fn p_aa(&self) -> &DMatrix<f64> {
        &self.p_aa
    }

    /// Whether `var` is in the current state.
    pub fn contains(&self, var: StateVar) -> bool {
        match var {
            StateVar::Imu => true,
            StateVar::Calib(c) => self.calib.contains(c),
            StateVar::Clone(i) => i < self.num_clones,
            StateVar::Keyframe(k) => k < self.num_keyframes,
        }
    }

    /// Offset of `var` in the dense state ordering
    /// `[IMU, calibration…, clones…, keyframes…]` used by
    /// [`Covariance::to_dense`]. Panics if `var` is not in the state.
    pub fn offset(&self, var: StateVar) -> usize {
        assert!(self.contains(var), "{var:?} is not in the state");
        match var {
            StateVar::Imu => 0,
            StateVar::Calib(c) => IMU_DIM + self.calib.offset(c).expect("contained"),
            StateVar::Clone(i) => self.clones_start() + POSE_DIM * i,
            StateVar::Keyframe(k) => self.active_dim() + POSE_DIM * k,
        }
    }

    /// Number of keyframes whose blocks are stored (0 in Exact mode).
    fn stored_keyframes(&self) -> usize {
        if self.mode == KeyframeMode::Exact {
            0
        } else {
            self.num_keyframes
        }
    }

    /// The `dim_A × 6` block column of `P_AS` of stored keyframe `k`
    /// (O(dim_A · r), see the module docs).
    fn p_as_block(&self, k: usize) -> DMatrix<f64> {
        match &self.p_as {
            Some(p_as) => p_as.column_block(k),
            None => DMatrix::zeros(self.active_dim(), POSE_DIM),
        }
    }

    /// [`Covariance::p_as_block`] into `out` (`dim_A × 6`, every entry
    /// written).
    fn p_as_block_into(&self, k: usize, mut out: ColMajorMut<'_>) {
        match &self.p_as {
            Some(p_as) => p_as.column_block_into(k, out),
            None => out.view().fill(0.0),
        }
    }

    /// `P_SS(i, j)` (6×6) for stored keyframes.
    fn p_ss_block(&self, i: usize, j: usize) -> Matrix6<f64> {
        match &self.p_as {
            Some(p_as) => p_as.p_ss_block(&self.p_ss, i, j),
            None => p_ss_block(&self.p_ss, i, j),
        }
    }

    /// `P_SS(i, j)` read in place (the entries [`Covariance::p_ss_block`]
    /// copies) when it is stored; `None` when it is deferred to the next
    /// flush and must be computed.
    fn p_ss_block_stored(&self, i: usize, j: usize) -> Option<Matrix6<f64>> {
        if let Some(p_as) = &self.p_as
            && !p_as.p_ss_block_is_stored(i, j)
        {
            return None;
        }
        let row = |k: usize| self.p_ss.get(k);
        Some(if i >= j {
            let r = row(i)?;
            Matrix6::from_fn(|a, b| r[(a, POSE_DIM * j + b)])
        } else {
            let r = row(j)?;
            Matrix6::from_fn(|a, b| r[(b, POSE_DIM * i + a)])
        })
    }

    /// Covariance propagation, eq. (12): `P_AA ← Φ P_AA Φᵀ + Q`,
    /// `P_AS ← Φ P_AS`, `P_SS` unchanged, with `Φ = blockdiag(Φ_II, I)` and
    /// `Q` on the IMU block. Call once per image with `Φ_II`, `Q` compounded
    /// over the IMU samples. O(n).
    pub fn propagate(
        &mut self,
        phi_imu: &SMatrix<f64, IMU_DIM, IMU_DIM>,
        q_imu: &SMatrix<f64, IMU_DIM, IMU_DIM>,
    ) {
        let dim_a = self.active_dim();
        // P_AA: rows then columns of the IMU block (through reused buffers).
        let sc = &mut self.scratch;
        fit(&mut sc.prop_top, IMU_DIM, dim_a);
        gemm(
            ColMajorMut::of(&mut sc.prop_top),
            1.0,
            ColMajor::of_static(phi_imu),
            ColMajor::rows(&self.p_aa, 0, IMU_DIM),
            0.0,
        );
        self.p_aa.rows_mut(0, IMU_DIM).copy_from(&sc.prop_top);
        fit(&mut sc.prop_left, dim_a, IMU_DIM);
        gemm_nt(
            ColMajorMut::of(&mut sc.prop_left),
            1.0,
            ColMajor::columns(&self.p_aa, 0, IMU_DIM),
            ColMajor::of_static(phi_imu),
            0.0,
        );
        self.p_aa.columns_mut(0, IMU_DIM).copy_from(&sc.prop_left);
        let mut p_ii = self.p_aa.view_mut((0, 0), (IMU_DIM, IMU_DIM));
        p_ii += q_imu;
        symmetrize(&mut self.p_aa.view_mut((0, 0), (dim_a, dim_a)));

        // P_AS = [T G | X]: the 15 IMU rows of T and X (O(1) in n).
        if let Some(p_as) = &mut self.p_as {
            p_as.propagate(phi_imu);
        }
    }

    /// [`Covariance::propagate`] with the IMU calibration blocks online:
    /// `Φ = [Φ_II Φ_IX; 0 I]` where `Φ_IX` (`phi_calib`, its first
    /// [`CalibrationLayout::imu_dim`] columns used) couples the IMU rows to the
    /// IMU intrinsics right after them. O(n).
    pub fn propagate_calibrated(
        &mut self,
        phi_imu: &SMatrix<f64, IMU_DIM, IMU_DIM>,
        phi_calib: &SMatrix<f64, IMU_DIM, { crate::imu_intrinsics::IMU_CALIB_DIM }>,
        q_imu: &SMatrix<f64, IMU_DIM, IMU_DIM>,
    ) {
        let nx = self.calib.imu_dim();
        let phi_x = phi_calib.columns(0, nx);
        let dim_a = self.active_dim();
        // Rows: [Φ_II Φ_IX] times the first 15 + nx rows.
        let mut top = phi_imu * self.p_aa.rows(0, IMU_DIM);
        top.gemm(1.0, &phi_x, &self.p_aa.rows(IMU_DIM, nx), 1.0);
        self.p_aa.rows_mut(0, IMU_DIM).copy_from(&top);
        // Columns: the same from the right.
        let mut left = self.p_aa.columns(0, IMU_DIM) * phi_imu.transpose();
        left.gemm(
            1.0,
            &self.p_aa.columns(IMU_DIM, nx),
            &phi_x.transpose(),
            1.0,
        );
        self.p_aa.columns_mut(0, IMU_DIM).copy_from(&left);
        let mut p_ii = self.p_aa.view_mut((0, 0), (IMU_DIM, IMU_DIM));
        p_ii += q_imu;
        symmetrize(&mut self.p_aa.view_mut((0, 0), (dim_a, dim_a)));
        if let Some(p_as) = &mut self.p_as {
            let phi_x = DMatrix::from_fn(IMU_DIM, nx, |i, j| phi_x[(i, j)]);
            p_as.propagate_calibrated(phi_imu, &phi_x);
        }
    }

    /// Stochastic cloning: append a clone (at the end of the window) whose
    /// error is exactly the IMU's `[δθ, δp]`. O(n).
    pub fn augment_clone(&mut self) {
        let dim_a = self.active_dim();
        let new_a = dim_a + POSE_DIM;
        // Every entry of `p` is written below.
        let mut p = self.scratch.take_square(new_a);
        p.view_mut((0, 0), (dim_a, dim_a)).copy_from(&self.p_aa);
        p.view_mut((dim_a, 0), (POSE_DIM, dim_a))
            .copy_from(&self.p_aa.rows(0, POSE_DIM));
        p.view_mut((0, dim_a), (dim_a, POSE_DIM))
            .copy_from(&self.p_aa.columns(0, POSE_DIM));
        p.view_mut((dim_a, dim_a), (POSE_DIM, POSE_DIM))
            .copy_from(&self.p_aa.view((0, 0), (POSE_DIM, POSE_DIM)));
        let old = std::mem::replace(&mut self.p_aa, p);
        self.scratch.keep_square(old);

        if let Some(p_as) = &mut self.p_as {
            p_as.duplicate_pose_rows();
        }
        self.num_clones += 1;
    }

    /// Delete the six active rows/columns starting at `r0` from `P_AA` and
    /// the matching rows of `P_AS`. O(n).
    fn remove_active_block(&mut self, r0: usize) {
        // `P_AA` without rows and columns `r0..r0 + 6`, copied block by block
        // into a reused buffer.
        let d = self.p_aa.nrows();
        let n = d - POSE_DIM;
        let mut p = self.scratch.take_square(n);
        let tail = d - r0 - POSE_DIM;
        for (dst, src, len) in [(0, 0, r0), (r0, r0 + POSE_DIM, tail)] {
            for (dst_c, src_c, len_c) in [(0, 0, r0), (r0, r0 + POSE_DIM, tail)] {
                p.view_mut((dst, dst_c), (len, len_c))
                    .copy_from(&self.p_aa.view((src, src_c), (len, len_c)));
            }
        }
        let old = std::mem::replace(&mut self.p_aa, p);
        self.scratch.keep_square(old);
        if let Some(p_as) = &mut self.p_as {
            p_as.remove_pose_rows(r0);
        }
        self.num_clones -= 1;
    }

    /// Marginalize clone `index` (window position): drop its rows/columns of
    /// `P_AA` and its rows of `P_AS`. O(n); `P_SS` is not touched.
    ///
    /// # Panics
    /// If `index >= num_clones()`.
    pub fn marginalize_clone(&mut self, index: usize) {
        assert!(
            index < self.num_clones,
            "marginalize_clone({index}) with {} clones",
            self.num_clones
        );
        self.remove_active_block(self.clones_start() + POSE_DIM * index);
    }

    /// Move clone `index` into the keyframe state; returns its keyframe index
    /// `k = num_keyframes()` (before the call). O(n) (IV-B.4): its `P_AA`
    /// column becomes the new `P_AS` block column, its `P_AS` row the new
    /// `P_SS` block row. In Exact mode the keyframe gets zero covariance and
    /// correlation (nothing is stored).
    ///
    /// # Panics
    /// If `index >= num_clones()`.
    pub fn promote_clone_to_keyframe(&mut self, index: usize) -> usize {
        assert!(
            index < self.num_clones,
            "promote_clone_to_keyframe({index}) with {} clones",
            self.num_clones
        );
        let k = self.num_keyframes;
        let c = self.clones_start() + POSE_DIM * index;
        if let Some(p_as) = &mut self.p_as {
            debug_assert_eq!(p_as.keyframes(), k);
            // New P_SS row k: [P_SA(k, 0..k) | P_AA(c, c)], with P_SA(k, j) = P_AS(c, j).
            // (its columns over the basis keyframes deferred until the next
            // flush); new P_AS block column k: P_AA(:, c) (pending in X).
            let mut row = DMatrix::zeros(POSE_DIM, POSE_DIM * (k + 1));
            let col = self.p_aa.columns(c, POSE_DIM);
            p_as.insert_keyframe(c, &col, &mut row.columns_mut(0, POSE_DIM * k));
            row.columns_mut(POSE_DIM * k, POSE_DIM)
                .copy_from(&self.p_aa.view((c, c), (POSE_DIM, POSE_DIM)));
            symmetrize(&mut row.view_mut((0, POSE_DIM * k), (POSE_DIM, POSE_DIM)));
            self.p_ss.push(row);
        }
        self.num_keyframes += 1;
        self.remove_active_block(c);
        if let Some(p_as) = &mut self.p_as {
            p_as.maybe_flush(&mut self.p_ss);
        }
        k
    }

    /// The IMU state's covariance block `Cov(Imu, Imu)`, read in place: the
    /// entries [`Covariance::block`] copies, without allocating (the test
    /// bed reads it after every image).
    pub fn imu_block(&self) -> SMatrix<f64, IMU_DIM, IMU_DIM> {
        self.p_aa
            .fixed_view::<IMU_DIM, IMU_DIM>(self.offset(StateVar::Imu), 0)
            .into_owned()
    }

    /// The covariance block `Cov(a, b)` (`a.dim() × b.dim()`).
    ///
    /// # Panics
    /// If `a` or `b` is not in the state.
    pub fn block(&self, a: StateVar, b: StateVar) -> DMatrix<f64> {
        assert!(self.contains(a), "{a:?} is not in the state");
        assert!(self.contains(b), "{b:?} is not in the state");
        let col = |v: StateVar| match v {
            StateVar::Keyframe(k) if self.p_as.is_some() => Some(self.p_as_block(k)),
            _ => None,
        };
        self.block_with(a, b, col(a).as_ref(), col(b).as_ref())
    }

    /// [`Covariance::block`] given the `P_AS` block columns of `a` and `b`
    /// (`Some` for stored keyframes), so that [`Covariance::marginal`]
    /// evaluates each factored column once.
    fn block_with(
        &self,
        a: StateVar,
        b: StateVar,
        col_a: Option<&DMatrix<f64>>,
        col_b: Option<&DMatrix<f64>>,
    ) -> DMatrix<f64> {
        let exact = self.mode == KeyframeMode::Exact;
        match (a, b) {
            (StateVar::Keyframe(_), _) | (_, StateVar::Keyframe(_)) if exact => {
                DMatrix::zeros(a.dim(), b.dim())
            }
            (StateVar::Keyframe(i), StateVar::Keyframe(j)) => {
                DMatrix::from_column_slice(POSE_DIM, POSE_DIM, self.p_ss_block(i, j).as_slice())
            }
            (StateVar::Keyframe(_), _) => {
                let col = col_a.expect("keyframe column");
                col.rows(self.offset(b), b.dim()).transpose()
            }
            (_, StateVar::Keyframe(_)) => {
                let col = col_b.expect("keyframe column");
                col.rows(self.offset(a), a.dim()).into_owned()
            }
            _ => {
                let (ra, rb) = (self.offset(a), self.offset(b));
                self.p_aa.view((ra, rb), (a.dim(), b.dim())).into_owned()
            }
        }
    }

    /// Each stored keyframe's factored `P_AS` column among `vars` (`Some` at
    /// its position), evaluated once; empty, with no allocation, when `vars`
    /// holds no keyframe.
    ///
    /// With `memo`, the columns `kc` already holds (evaluated against this
    /// covariance, which the caller guarantees: [`ColumnMemo`]) are reused
    /// and only new keyframes are evaluated; without it, every column is
    /// evaluated afresh.
    fn keyframe_columns(&self, vars: &[StateVar], kc: &mut KeyframeColumns, memo: bool) {
        kc.slot.clear();
        if !memo {
            kc.keys.clear();
        }
        if !vars.iter().any(|v| matches!(v, StateVar::Keyframe(_))) {
            return;
        }
        let dim_a = self.active_dim();
        for &v in vars {
            let slot = match v {
                StateVar::Keyframe(k) if self.p_as.is_some() => {
                    Some(match kc.keys.iter().position(|&key| key == k) {
                        Some(j) => j,
                        None => {
                            let j = kc.keys.len();
                            if kc.cols.len() <= j {
                                kc.cols.push(DMatrix::zeros(0, 0));
                            }
                            fit(&mut kc.cols[j], dim_a, POSE_DIM);
                            self.p_as_block_into(k, ColMajorMut::of(&mut kc.cols[j]));
                            kc.keys.push(k);
                            j
                        }
                    })
                }
                _ => None,
            };
            kc.slot.push(slot);
        }
    }

    /// A [`ColumnMemo`] of this covariance in `buffers` (whose columns are
    /// forgotten: only the allocations carry over).
    pub fn column_memo(&self, mut buffers: KeyframeColumns) -> ColumnMemo<'_> {
        buffers.keys.clear();
        buffers.slot.clear();
        ColumnMemo {
            cov: self,
            kc: buffers,
        }
    }

    /// The 6×6 blocks `P(vars[i], vars[j])` of pose variables, row-major
    /// (`out[i · k + j]`, `k = vars.len()`), as the χ² gate of one feature
    /// needs them: each keyframe's factored `P_AS` column is evaluated once
    /// (not once per pair), clone pairs are read straight from `P_AA`, and
    /// nothing is allocated unless a keyframe is among `vars`.
    ///
    /// # Panics
    /// If a variable is not in the state or not a pose.
    pub fn pose_blocks(&self, vars: &[StateVar], out: &mut Vec<Matrix6<f64>>) {
        self.pose_blocks_with(vars, out, &mut KeyframeColumns::default());
    }

    /// [`Covariance::pose_blocks`] with the keyframes' columns evaluated in
    /// `kc`'s buffers (kept by the caller between calls: the per-image path
    /// then allocates nothing).
    pub fn pose_blocks_with(
        &self,
        vars: &[StateVar],
        out: &mut Vec<Matrix6<f64>>,
        kc: &mut KeyframeColumns,
    ) {
        self.pose_blocks_in(vars, out, kc, false);
    }

    /// [`Covariance::pose_blocks_with`], reusing `kc`'s columns with `memo`
    /// ([`Covariance::keyframe_columns`]).
    fn pose_blocks_in(
        &self,
        vars: &[StateVar],
        out: &mut Vec<Matrix6<f64>>,
        kc: &mut KeyframeColumns,
        memo: bool,
    ) {
        self.keyframe_columns(vars, kc, memo);
        let kc = &*kc;
        let col = |i: usize| kc.get(i);
        out.clear();
        for (i, &a) in vars.iter().enumerate() {
            for (j, &b) in vars.iter().enumerate() {
                out.push(match (a, b) {
                    (StateVar::Clone(_), StateVar::Clone(_)) => {
                        let (ra, rb) = (self.offset(a), self.offset(b));
                        let (ld, p) = (self.p_aa.nrows(), self.p_aa.as_slice());
                        Matrix6::from_fn(|r, c| p[(rb + c) * ld + ra + r])
                    }
                    _ => {
                        assert!(
                            self.contains(a) && self.contains(b),
                            "{a:?}, {b:?} not in the state"
                        );
                        let exact = self.mode == KeyframeMode::Exact;
                        match (a, b, col(i), col(j)) {
                            (StateVar::Keyframe(_), _, _, _) | (_, StateVar::Keyframe(_), _, _)
                                if exact =>
                            {
                                Matrix6::zeros()
                            }
                            // A clone's rows of a keyframe's P_AS column, read
                            // in place (the same entries `block_with` copies).
                            (StateVar::Clone(_), StateVar::Keyframe(_), _, Some(cb)) => {
                                let ra = self.offset(a);
                                Matrix6::from_fn(|r, c| cb[(ra + r, c)])
                            }
                            (StateVar::Keyframe(_), StateVar::Clone(_), Some(ca), _) => {
                                let rb = self.offset(b);
                                Matrix6::from_fn(|r, c| ca[(rb + c, r)])
                            }
                            _ => {
                                let stored = match (a, b) {
                                    (StateVar::Keyframe(ka), StateVar::Keyframe(kb)) => {
                                        self.p_ss_block_stored(ka, kb)
                                    }
                                    _ => None,
                                };
                                stored.unwrap_or_else(|| match (a, b) {
                                    // A deferred P_SS block, on the stack
                                    // (what `block_with` copies).
                                    (StateVar::Keyframe(ka), StateVar::Keyframe(kb)) => {
                                        self.p_ss_block(ka, kb)
                                    }
                                    _ => {
                                        let blk = self.block_with(a, b, col(i), col(j));
                                        Matrix6::from_fn(|r, c| blk[(r, c)])
                                    }
                                })
                            }
                        }
                    }
                });
            }
        }
    }

    /// The marginal covariance of `vars` (stacked in the given order), e.g.
    /// for the χ² gate of one feature. O(|vars|²), plus one factored `P_AS`
    /// column (O(dim_A · r)) per keyframe in `vars`.
    ///
    /// # Panics
    /// If a variable is not in the state.
    pub fn marginal(&self, vars: &[StateVar]) -> DMatrix<f64> {
        let mut out = DMatrix::zeros(0, 0);
        self.marginal_into(vars, &mut out, &mut KeyframeColumns::default());
        out
    }

    /// [`Covariance::marginal`] into `out` (its allocation reused when the
    /// shape repeats; every entry is written), the keyframes' columns in
    /// `kc`'s buffers.
    fn marginal_into(&self, vars: &[StateVar], out: &mut DMatrix<f64>, kc: &mut KeyframeColumns) {
        for &v in vars {
            assert!(self.contains(v), "{v:?} is not in the state");
        }
        self.keyframe_columns(vars, kc, false);
        let kc = &*kc;
        let col = |i: usize| kc.get(i);
        let q: usize = vars.iter().map(|v| v.dim()).sum();
        fit(out, q, q);
        let mut oa = 0;
        for (ia, &a) in vars.iter().enumerate() {
            let mut ob = oa;
            for (ib, &b) in vars.iter().enumerate().skip(ia) {
                let (da, db) = (a.dim(), b.dim());
                if matches!(a, StateVar::Keyframe(_)) || matches!(b, StateVar::Keyframe(_)) {
                    self.keyframe_pair_into(a, b, col(ia), col(ib), out, (oa, ob), ia == ib);
                } else {
                    // Active pairs straight from P_AA (no temporary).
                    let src = self.p_aa.view((self.offset(a), self.offset(b)), (da, db));
                    out.view_mut((oa, ob), (da, db)).copy_from(&src);
                    if ib != ia {
                        out.view_mut((ob, oa), (db, da)).tr_copy_from(&src);
                    }
                }
                ob += db;
            }
            oa += a.dim();
        }
    }

    /// The pair block `Cov(a, b)`, one of them a keyframe, into `out` at
    /// `(oa, ob)` and its transpose at `(ob, oa)` (unless `diagonal`): the
    /// entries of [`Covariance::block_with`], copied from the keyframe's
    /// `P_AS` column or `P_SS` in place, with no temporary unless the `P_SS`
    /// block is deferred.
    #[allow(clippy::too_many_arguments)]
    fn keyframe_pair_into(
        &self,
        a: StateVar,
        b: StateVar,
        col_a: Option<&DMatrix<f64>>,
        col_b: Option<&DMatrix<f64>>,
        out: &mut DMatrix<f64>,
        (oa, ob): (usize, usize),
        diagonal: bool,
    ) {
        let (da, db) = (a.dim(), b.dim());
        if self.mode == KeyframeMode::Exact {
            out.view_mut((oa, ob), (da, db)).fill(0.0);
            out.view_mut((ob, oa), (db, da)).fill(0.0);
            return;
        }
        match (a, b, col_a, col_b) {
            (StateVar::Keyframe(i), StateVar::Keyframe(j), _, _) => {
                // A deferred block on the stack (what `block_with` copies).
                let m = self
                    .p_ss_block_stored(i, j)
                    .unwrap_or_else(|| self.p_ss_block(i, j));
                put_pair(out, (oa, ob), &m.as_view::<Dyn, Dyn, U1, Dyn>(), diagonal);
            }
            // block_with gives the transpose of these rows: they go to
            // `(ob, oa)`, their transpose to `(oa, ob)` (a ≠ b here).
            (StateVar::Keyframe(_), _, Some(ca), _) => {
                put_pair(out, (ob, oa), &ca.rows(self.offset(b), db), false);
            }
            (_, StateVar::Keyframe(_), _, Some(cb)) => {
                put_pair(out, (oa, ob), &cb.rows(self.offset(a), da), diagonal);
            }
            _ => put_pair(
                out,
                (oa, ob),
                &self.block_with(a, b, col_a, col_b),
                diagonal,
            ),
        }
    }

    /// Validate `jacobian` and compact it into reused buffers: the used
    /// variables (active ones first, keyframes dropped in Exact mode) into
    /// `vars` and `H_c = [H_var …]` (`m × q`) into `h_c` (`order` is scratch).
    fn compact_into(
        &self,
        jacobian: &SparseJacobian,
        vars: &mut Vec<StateVar>,
        order: &mut Vec<usize>,
        h_c: &mut DMatrix<f64>,
    ) -> Result<(), CovarianceError> {
        let m = jacobian.rows;
        for (i, (var, h)) in jacobian.blocks.iter().enumerate() {
            let var = *var;
            if !self.contains(var) {
                return Err(CovarianceError::UnknownVar { var });
            }
            if h.shape() != (m, var.dim()) {
                return Err(CovarianceError::BlockShape {
                    var,
                    expected: (m, var.dim()),
                    found: h.shape(),
                });
            }
            if jacobian.blocks[..i].iter().any(|(v, _)| *v == var) {
                return Err(CovarianceError::DuplicateVar { var });
            }
        }
        let exact = self.mode == KeyframeMode::Exact;
        let blocks = &jacobian.blocks;
        order.clear();
        order.extend(
            (0..blocks.len()).filter(|&i| !(exact && matches!(blocks[i].0, StateVar::Keyframe(_)))),
        );
        // Stable: active blocks first, keyframes after, each in given order.
        order.sort_by_key(|&i| matches!(blocks[i].0, StateVar::Keyframe(_)));
        let q: usize = order.iter().map(|&i| blocks[i].0.dim()).sum();
        fit(h_c, m, q);
        let mut off = 0;
        vars.clear();
        for &i in order.iter() {
            let (v, h) = &blocks[i];
            h_c.columns_mut(off, v.dim()).copy_from(h);
            off += v.dim();
            vars.push(*v);
        }
        Ok(())
    }

    /// The innovation covariance `S = H P Hᵀ + noise_var · I` of a
    /// measurement (from the touched blocks only, O(1) in `n`), e.g. for a
    /// χ² gate `rᵀ S⁻¹ r`.
    pub fn innovation_covariance(
        &self,
        jacobian: &SparseJacobian,
        noise_var: f64,
    ) -> Result<DMatrix<f64>, CovarianceError> {
        let mut sc = UpdateScratch::default();
        let (mut vars, mut h_c) = (Vec::new(), DMatrix::zeros(0, 0));
        self.compact_into(jacobian, &mut vars, &mut sc.order, &mut h_c)?;
        self.innovation_into(&vars, &h_c, noise_var, &mut sc);
        Ok(sc.s)
    }

    /// Rows of `E = [P_AS rows of the active vars; P_SS rows of the keyframe
    /// vars]` restricted to the keyframe columns `kf0..kf1`, written into
    /// `e` (`q × 6(kf1 − kf0)`), so that `L_Sᵀ = H_c E`. `P_AS` must be
    /// materialized ([`CrossCovariance::flush`]).
    fn gather_e(&self, vars: &[StateVar], kf0: usize, kf1: usize, e: &mut DMatrixViewMut<'_, f64>) {
        let w = POSE_DIM * (kf1 - kf0);
        let mut row = 0;
        for &var in vars {
            match var {
                StateVar::Keyframe(k) => {
                    // Blocks (k, j) for j ≤ k are stored in row k.
                    let lo_end = (k + 1).clamp(kf0, kf1);
                    if lo_end > kf0 {
                        let cols = POSE_DIM * (lo_end - kf0);
                        e.view_mut((row, 0), (POSE_DIM, cols))
                            .copy_from(&self.p_ss[k].columns(POSE_DIM * kf0, cols));
                    }
                    // Blocks (k, j) for j > k are transposes of (j, k).
                    for j in lo_end..kf1 {
                        e.view_mut((row, POSE_DIM * (j - kf0)), (POSE_DIM, POSE_DIM))
                            .tr_copy_from(&self.p_ss[j].columns(POSE_DIM * k, POSE_DIM));
                    }
                }
                _ => {
                    let r = self.offset(var);
                    let (p_as, ld) = self
                        .p_as
                        .as_ref()
                        .expect("gather_e needs P_AS")
                        .materialized();
                    let src = strided(p_as, POSE_DIM * kf0 * ld + r, var.dim(), w, ld);
                    e.view_mut((row, 0), (var.dim(), w)).copy_from(&src);
                }
            }
            row += var.dim();
        }
    }

    /// EKF / Schmidt-KF update with `r = H x̃ + n`, `n ~ N(0, noise_var · I)`
    /// (eq. 13-19; see the module docs for the three modes). Returns the
    /// error-state correction `δx = K r`; the covariance is updated in place.
    /// On error nothing is changed.
    ///
    /// Cost: O(1) for `S`, O(n) for `P_AS` (Schmidt), O(n²) for `P_SS` (Full).
    pub fn update(
        &mut self,
        jacobian: &SparseJacobian,
        residual: &DVector<f64>,
        noise_var: f64,
    ) -> Result<Correction, CovarianceError> {
        let mut correction = Correction::default();
        self.update_into(jacobian, residual, noise_var, &mut correction)?;
        Ok(correction)
    }

    /// [`Covariance::update`] writing the correction into `out`, whose
    /// allocations it reuses (the estimator's per-image path allocates
    /// nothing for it). On error the covariance is unchanged and `out` holds
    /// no correction of this update.
    ///
    /// # Errors
    /// As [`Covariance::update`].
    pub fn update_into(
        &mut self,
        jacobian: &SparseJacobian,
        residual: &DVector<f64>,
        noise_var: f64,
        out: &mut Correction,
    ) -> Result<(), CovarianceError> {
        let m = jacobian.rows;
        if residual.len() != m {
            return Err(CovarianceError::ResidualLength {
                expected: m,
                found: residual.len(),
            });
        }
        let mut sc = std::mem::take(&mut self.scratch);
        let result = self.update_with(jacobian, residual, noise_var, &mut sc, out);
        self.scratch = sc;
        result
    }

    /// [`Covariance::update`] with its buffers in `sc` (taken out of `self`
    /// for the call, so that they can be borrowed next to it).
    fn update_with(
        &mut self,
        jacobian: &SparseJacobian,
        residual: &DVector<f64>,
        noise_var: f64,
        sc: &mut UpdateScratch,
        correction: &mut Correction,
    ) -> Result<(), CovarianceError> {
        let m = jacobian.rows;
        let mut vars = std::mem::take(&mut sc.vars);
        let mut h_c = std::mem::take(&mut sc.h_c);
        self.compact_into(jacobian, &mut vars, &mut sc.order, &mut h_c)?;
        let dim_a = self.active_dim();
        self.zero_correction(correction);
        if m == 0 {
            (sc.vars, sc.h_c) = (vars, h_c);
            return Ok(());
        }
        let g = self.gain(&vars, &h_c, residual, noise_var, sc)?;

        // From here on the covariance is modified.
        match (self.mode, &g.z) {
            (KeyframeMode::Schmidt, Some(z)) => self.update_p_as_schmidt(&vars, &h_c, z, sc),
            (KeyframeMode::Full, Some(z)) => {
                let dx_s = self.update_full(&vars, &h_c, z, &g.c_l, &g.v);
                for (k, dx) in correction.keyframes.iter_mut() {
                    *dx = SVector::from_column_slice(
                        &dx_s.as_slice()[POSE_DIM * *k..POSE_DIM * (*k + 1)],
                    );
                }
            }
            _ => {}
        }

        // P_AA −= W_A W_Aᵀ.
        let mut w_a = std::mem::take(&mut sc.w_a);
        fit(&mut w_a, g.w_at.ncols(), g.w_at.nrows());
        g.w_at.transpose_to(&mut w_a);
        gemm_nt(
            ColMajorMut::of(&mut self.p_aa),
            -1.0,
            ColMajor::of(&w_a),
            ColMajor::of(&w_a),
            1.0,
        );
        symmetrize(&mut self.p_aa.view_mut((0, 0), (dim_a, dim_a)));
        sc.w_a = w_a;

        correction.imu = SVector::from_column_slice(&g.dx_a.as_slice()[..IMU_DIM]);
        for (var, dx) in correction.calib.iter_mut() {
            let o = self.offset(StateVar::Calib(*var));
            dx.copy_from_slice(&g.dx_a.as_slice()[o..o + var.dim()]);
        }
        let c0 = self.clones_start();
        for (i, dx) in correction.clones.iter_mut().enumerate() {
            let o = c0 + POSE_DIM * i;
            *dx = SVector::from_column_slice(&g.dx_a.as_slice()[o..o + POSE_DIM]);
        }
        sc.give_back(g);
        (sc.vars, sc.h_c) = (vars, h_c);
        Ok(())
    }

    /// Make `c` a zero correction of the right shape: every clone, and every
    /// keyframe in [`KeyframeMode::Full`] (its allocations reused).
    fn zero_correction(&self, c: &mut Correction) {
        c.imu = SVector::zeros();
        c.calib.clear();
        c.calib.extend(
            self.calib
                .blocks()
                .iter()
                .map(|(v, _)| (*v, DVector::zeros(v.dim()))),
        );
        c.clones.clear();
        c.clones.resize(self.num_clones, SVector::zeros());
        c.keyframes.clear();
        if self.mode == KeyframeMode::Full {
            c.keyframes
                .extend((0..self.num_keyframes).map(|k| (k, SVector::zeros())));
        }
    }

    /// Schmidt `P_AS −= L_A S⁻¹ L_Sᵀ = F E` with `F = Zᵀ H_c` (eq. 19), applied
    /// to the factored form: O(dim_A · q · r) plus an O(n) row copy per
    /// touched keyframe (module docs).
    fn update_p_as_schmidt(
        &mut self,
        vars: &[StateVar],
        h_c: &DMatrix<f64>,
        z: &DMatrix<f64>,
        sc: &mut UpdateScratch,
    ) {
        tr_mul_into(z, h_c, &mut sc.f); // dim_A × q
        sc.active.clear();
        sc.keyframes.clear();
        let mut col = 0;
        for &var in vars {
            match var {
                StateVar::Keyframe(k) => sc.keyframes.push((k, col)),
                _ => sc.active.push((self.offset(var), var.dim())),
            }
            col += var.dim();
        }
        if let Some(p_as) = &mut self.p_as {
            p_as.schmidt_update(&sc.f, &sc.active, &sc.keyframes, &mut self.p_ss);
        }
    }

    /// Full-EKF `P_AS` and `P_SS` updates (eq. 17); returns `δx_S = L_S S⁻¹ r`.
    fn update_full(
        &mut self,
        vars: &[StateVar],
        h_c: &DMatrix<f64>,
        z: &DMatrix<f64>,
        c_l: &DMatrix<f64>,
        v: &DVector<f64>,
    ) -> DVector<f64> {
        let nk = self.stored_keyframes();
        let ncols = POSE_DIM * nk;
        let (m, q) = h_c.shape();
        let dim_a = self.active_dim();
        if nk == 0 {
            return DVector::zeros(0);
        }
        // The full EKF works on the materialized P_AS (the O(n) flush is
        // negligible next to the O(n²) P_SS update).
        self.p_as
            .as_mut()
            .expect("Full mode stores P_AS")
            .flush(&mut self.p_ss);
        // L_Sᵀ = H_c E (m × 6n) from the old P_AS, P_SS.
        let mut l_st = DMatrix::<f64>::zeros(m, ncols);
        let chunk = self.chunk_keyframes;
        let mut e = DMatrix::<f64>::zeros(q, POSE_DIM * chunk.min(nk));
        let mut kf0 = 0;
        while kf0 < nk {
            let kf1 = (kf0 + chunk).min(nk);
            let w = POSE_DIM * (kf1 - kf0);
            self.gather_e(vars, kf0, kf1, &mut e.columns_mut(0, w));
            l_st.columns_mut(POSE_DIM * kf0, w)
                .gemm(1.0, h_c, &e.columns(0, w), 0.0);
            kf0 = kf1;
        }
        // P_AS −= Zᵀ L_Sᵀ.
        let z_t = z.transpose();
        let (p_as, ld) = self
            .p_as
            .as_mut()
            .expect("Full mode stores P_AS")
            .materialized_mut();
        strided_mut(p_as, 0, dim_a, ncols, ld).gemm(-1.0, &z_t, &l_st, 1.0);
        // W_Sᵀ = C⁻¹ L_Sᵀ; δx_S = W_S v; P_SS −= W_S W_Sᵀ (lower block rows).
        let mut w_st = l_st;
        c_l.solve_lower_triangular_mut(&mut w_st);
        let dx_s = w_st.tr_mul(v);
        // Row-stride-1 copy of W_S (nalgebra's small-size gemv fallback
        // mishandles views with a row stride > 1).
        let w_s = w_st.transpose();
        for k in 0..nk {
            let wk = w_s.rows(POSE_DIM * k, POSE_DIM);
            let row = &mut self.p_ss[k];
            row.gemm(-1.0, &wk, &w_st.columns(0, POSE_DIM * (k + 1)), 1.0);
            symmetrize(&mut row.view_mut((0, POSE_DIM * k), (POSE_DIM, POSE_DIM)));
        }
        dx_s
    }

    /// The whole covariance as a dense matrix in the order
    /// `[IMU, clones…, keyframes…]`. O(n²): for tests and reports only.
    pub fn to_dense(&self) -> DMatrix<f64> {
        let dim_a = self.active_dim();
        let d = self.dim();
        let mut p = DMatrix::zeros(d, d);
        p.view_mut((0, 0), (dim_a, dim_a)).copy_from(&self.p_aa);
        let nk = self.stored_keyframes();
        if nk > 0 {
            // Column block by column block, through the same code path as
            // `block` (so the two agree bit for bit).
            for k in 0..nk {
                let col = self.p_as_block(k);
                let c = dim_a + POSE_DIM * k;
                p.view_mut((0, c), (dim_a, POSE_DIM)).copy_from(&col);
                p.view_mut((c, 0), (POSE_DIM, dim_a)).tr_copy_from(&col);
            }
            for k in 0..nk {
                let row = if self.p_as.as_ref().is_some_and(|x| x.p_ss_row_deferred(k)) {
                    // Deferred columns through `p_ss_block`, as `block` does.
                    let mut row = self.p_ss[k].clone();
                    for j in 0..k {
                        row.columns_mut(POSE_DIM * j, POSE_DIM)
                            .copy_from(&self.p_ss_block(k, j));
                    }
                    std::borrow::Cow::Owned(row)
                } else {
                    std::borrow::Cow::Borrowed(&self.p_ss[k])
                };
                let row = row.as_ref();
                let r = dim_a + POSE_DIM * k;
                p.view_mut((r, dim_a), (POSE_DIM, POSE_DIM * (k + 1)))
                    .copy_from(row);
                p.view_mut((dim_a, r), (POSE_DIM * (k + 1), POSE_DIM))
                    .tr_copy_from(row);
            }
        }
        p
    }

    /// The always-on health check, O(dim) in the keyframes: every `P_AA`
    /// entry finite, `P_AA` symmetric to `1e-9` of its largest diagonal
    /// entry, its diagonal > 0; the factored `P_AS`'s small parts (`T`, `X`)
    /// finite; every keyframe's `P_SS` diagonal finite and > 0. The estimator
    /// runs it after propagation and after every update; a full eigenvalue
    /// check is the tests' job (`to_dense`).
    pub fn check_health(&self) -> Result<(), CovarianceError> {
        let bad = |what: String| Err(CovarianceError::Unhealthy(what));
        let d = self.p_aa.nrows();
        if !all_finite(self.p_aa.as_slice())
            && let Some(i) = self.p_aa.iter().position(|v| !v.is_finite())
        {
            return bad(format!(
                "P_AA entry ({}, {}) is {}",
                i % d,
                i / d,
                self.p_aa[i]
            ));
        }
        let scale = (0..d).map(|i| self.p_aa[(i, i)]).fold(0.0, f64::max);
        // Column-major: entry (i, j) is p[j d + i]; column j's entries below
        // the diagonal against row j's right of it.
        let p = self.p_aa.as_slice();
        for j in 0..d {
            if p[j * d + j] <= 0.0 {
                return bad(format!("P_AA diagonal {j} is {}", p[j * d + j]));
            }
            if j + 1 == d {
                break;
            }
            let below = &p[j * d + j + 1..(j + 1) * d];
            let right = p[(j + 1) * d + j..].iter().step_by(d);
            if let Some(k) = below
                .iter()
                .zip(right)
                .position(|(a, b)| (a - b).abs() > 1e-9 * scale)
            {
                return bad(format!("P_AA not symmetric at ({}, {j})", j + 1 + k));
            }
        }
        if let Some(p_as) = &self.p_as
            && !p_as.small_parts_finite()
        {
            return bad("P_AS factor T or X not finite".into());
        }
        for (k, row) in self.p_ss.iter().enumerate() {
            for i in 0..POSE_DIM {
                let v = row[(i, POSE_DIM * k + i)];
                if !(v.is_finite() && v > 0.0) {
                    return bad(format!("P_SS diagonal of keyframe {k} ({i}) is {v}"));
                }
            }
        }
        Ok(())
    }

    /// Copy every stored number (see [`StorageSnapshot`]).
    pub fn snapshot(&self) -> StorageSnapshot {
        let mut parts = std::collections::BTreeMap::new();
        for (k, row) in self.p_ss.iter().enumerate() {
            parts.insert((0, k), row.as_slice().to_vec());
        }
        if let Some(p_as) = &self.p_as {
            for (i, part) in p_as.stored_parts().enumerate() {
                parts.insert((1, i), part.to_vec());
            }
        }
        parts.insert((2, 0), self.p_aa.as_slice().to_vec());
        StorageSnapshot { parts }
    }

    /// Bytes held by the `P_SS` storage, allocated capacity included.
    pub fn p_ss_bytes(&self) -> usize {
        self.p_ss
            .iter()
            .map(|r| r.len() * size_of::<f64>())
            .sum::<usize>()
            + self.p_ss.capacity() * size_of::<DMatrix<f64>>()
    }

    /// Bytes held by the `P_AS` storage, allocated capacity included.
    pub fn p_as_bytes(&self) -> usize {
        self.p_as.as_ref().map_or(0, CrossCovariance::bytes)
    }
}

/// `blk` into `out` at `(oa, ob)` and its transpose at `(ob, oa)` (unless
/// `diagonal`, when the two are the same block).
fn put_pair<S: RawStorage<f64, Dyn, Dyn>>(
    out: &mut DMatrix<f64>,
    (oa, ob): (usize, usize),
    blk: &Matrix<f64, Dyn, Dyn, S>,
    diagonal: bool,
) {
    let (r, c) = blk.shape();
    out.view_mut((oa, ob), (r, c)).copy_from(blk);
    if !diagonal {
        out.view_mut((ob, oa), (c, r)).tr_copy_from(blk);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The three keyframe modes, each test's outer loop.
    const MODES: [KeyframeMode; 3] = [
        KeyframeMode::Schmidt,
        KeyframeMode::Full,
        KeyframeMode::Exact,
    ];

    /// Deterministic pseudo-random numbers in `[-1, 1)` from the seeded
    /// stream.
    struct Draws(seeded::SplitMix64);
    impl Draws {
        fn next(&mut self) -> f64 {
            self.0.uniform(-1.0, 1.0)
        }
        fn matrix(&mut self, r: usize, c: usize) -> DMatrix<f64> {
            DMatrix::from_fn(r, c, |_, _| self.next())
        }
        fn imu(&mut self, spd: bool) -> SMatrix<f64, IMU_DIM, IMU_DIM> {
            let a = self.matrix(IMU_DIM, IMU_DIM);
            let m = if spd {
                &a * a.transpose() / IMU_DIM as f64 + DMatrix::identity(IMU_DIM, IMU_DIM) * 0.05
            } else {
                DMatrix::identity(IMU_DIM, IMU_DIM) + a * 0.1
            };
            SMatrix::from_column_slice(m.as_slice())
        }
    }

    /// `imu_block` reads the entries `block(Imu, Imu)` copies, in every
    /// mode, on a state with clones and keyframes.
    #[test]
    fn imu_block_is_the_imu_block() {
        for mode in MODES {
            let c = sample(mode);
            let b = c.block(StateVar::Imu, StateVar::Imu);
            assert_eq!(c.imu_block().as_slice(), b.as_slice(), "{mode:?}");
        }
    }

    /// The health check passes on a healthy covariance in every mode and
    /// fails (naming what) on a NaN, a non-positive diagonal and asymmetry.
    #[test]
    fn health_check_catches_nan_negative_and_asymmetric() {
        for mode in MODES {
            assert_eq!(sample(mode).check_health(), Ok(()), "{mode:?}");
        }
        let mut c = sample(KeyframeMode::Schmidt);
        c.p_aa[(3, 3)] = -1e-12;
        assert!(
            matches!(c.check_health(), Err(CovarianceError::Unhealthy(m)) if m.contains("diagonal 3"))
        );
        let mut c = sample(KeyframeMode::Schmidt);
        c.p_aa[(5, 2)] = f64::NAN;
        assert!(
            matches!(c.check_health(), Err(CovarianceError::Unhealthy(m)) if m.contains("(5, 2)"))
        );
        let mut c = sample(KeyframeMode::Full);
        c.p_aa[(7, 1)] += 1e-3;
        assert!(
            matches!(c.check_health(), Err(CovarianceError::Unhealthy(m)) if m.contains("symmetric at (7, 1)"))
        );
        // Above the diagonal, and in the last row: named by the lower entry.
        let mut c = sample(KeyframeMode::Full);
        let d = c.p_aa.nrows();
        c.p_aa[(2, d - 1)] += 1e-3;
        let want = format!("symmetric at ({}, 2)", d - 1);
        assert!(
            matches!(c.check_health(), Err(CovarianceError::Unhealthy(m)) if m.contains(&want))
        );
        let mut c = sample(KeyframeMode::Full);
        c.p_ss[1][(2, POSE_DIM + 2)] = 0.0;
        assert!(
            matches!(c.check_health(), Err(CovarianceError::Unhealthy(m)) if m.contains("keyframe 1"))
        );
    }

    /// With calibration blocks between the IMU and the clones, every
    /// operation (propagation touching the IMU rows only, cloning, promotion,
    /// marginalization, and an update whose Jacobian touches calibration,
    /// clones, a keyframe and the IMU) equals the dense formulas on
    /// `to_dense`: the full EKF `P − K S Kᵀ`, Schmidt with `K_S = 0` (`P_SS`
    /// unchanged, `P_AS ← P_AS − K_A (H P)_S`), and the corrections
    /// (`δx = K r`, calibration included) are the dense gain's.
    #[test]
    fn calibration_blocks_follow_the_dense_formulas() {
        use crate::calibration::{CalibVar, CalibrationLayout};
        for mode in [KeyframeMode::Full, KeyframeMode::Schmidt] {
            let mut rng = Draws(seeded::SplitMix64::new(7));
            let layout =
                CalibrationLayout::from_vars(&[CalibVar::TimeOffset, CalibVar::Extrinsics(0)]);
            let var = DVector::from_fn(7, |i, _| 0.01 * (1.0 + i as f64));
            let mut c = Covariance::with_calibration(&rng.imu(true), layout, &var, mode)
                .with_basis_capacity(1);
            for _ in 0..6 {
                let (phi, q) = (rng.imu(false), rng.imu(true) * 0.05);
                c.propagate(&phi, &q);
                c.augment_clone();
            }
            c.promote_clone_to_keyframe(0);
            c.marginalize_clone(0);
            c.promote_clone_to_keyframe(1);
            assert_eq!(c.active_dim(), IMU_DIM + 7 + 6 * 3);
            let before = c.to_dense();
            let vars = [
                StateVar::Calib(CalibVar::Extrinsics(0)),
                StateVar::Clone(2),
                StateVar::Keyframe(1),
                StateVar::Calib(CalibVar::TimeOffset),
                StateVar::Imu,
            ];
            let m = 9;
            let jac = SparseJacobian {
                rows: m,
                blocks: vars.iter().map(|v| (*v, rng.matrix(m, v.dim()))).collect(),
            };
            let r = DVector::from_fn(m, |_, _| rng.next());
            let noise = 0.4;
            let corr = c.update(&jac, &r, noise).unwrap();
            let after = c.to_dense();
            // Dense reference.
            let d = before.nrows();
            let mut h = DMatrix::zeros(m, d);
            for (v, b) in &jac.blocks {
                h.columns_mut(c.offset(*v), v.dim()).copy_from(b);
            }
            let s = &h * &before * h.transpose() + DMatrix::identity(m, m) * noise;
            let s_inv = s.clone().try_inverse().unwrap();
            let mut k = &before * h.transpose() * &s_inv;
            let da = c.active_dim();
            if mode == KeyframeMode::Schmidt {
                k.rows_mut(da, d - da).fill(0.0);
            }
            // Joseph-free forms: Full P − K H P; Schmidt keeps P_SS and
            // updates the active rows (and, by symmetry, the columns).
            let hp = &h * &before;
            let mut expected = &before - &k * &hp;
            if mode == KeyframeMode::Schmidt {
                let kt = k.transpose();
                let ph = &before * h.transpose();
                expected = &before - &k * &hp - &ph * &kt + &k * &s * &kt;
                expected
                    .view_mut((da, da), (d - da, d - da))
                    .copy_from(&before.view((da, da), (d - da, d - da)));
            }
            let scale = before.abs().max();
            assert!((&after - &expected).abs().max() < 1e-9 * scale, "{mode:?}");
            let dx = &k * &r;
            let o = c.offset(StateVar::Calib(CalibVar::Extrinsics(0)));
            let (cv, cd) = &corr.calib[1];
            assert_eq!(*cv, CalibVar::Extrinsics(0));
            assert!((cd - dx.rows(o, 6)).abs().max() < 1e-9, "{mode:?}");
            let o = c.offset(StateVar::Calib(CalibVar::TimeOffset));
            assert!((corr.calib[0].1[0] - dx[o]).abs() < 1e-9, "{mode:?}");
            let o = c.offset(StateVar::Clone(2));
            assert!(
                (corr.clones[2] - dx.rows(o, 6)).abs().max() < 1e-9,
                "{mode:?}"
            );
        }
    }

    /// With the IMU intrinsics online, propagation is the dense
    /// `Φ P Φᵀ + Q` with `Φ = [Φ_II Φ_IX; 0 I]` over the whole state
    /// (`P_AA`, `P_AS` through the factored storage, `P_SS` untouched), for
    /// the intrinsics alone (15 columns) and with the g-sensitivity (24), in
    /// the three keyframe modes.
    #[test]
    fn imu_calibration_columns_follow_the_dense_propagation() {
        use crate::calibration::{CalibVar, CalibrationLayout};
        use crate::imu_intrinsics::IMU_CALIB_DIM;
        let layouts = [
            vec![CalibVar::ImuIntrinsics, CalibVar::TimeOffset],
            vec![CalibVar::ImuIntrinsics, CalibVar::GSensitivity],
        ];
        for mode in [
            KeyframeMode::Full,
            KeyframeMode::Schmidt,
            KeyframeMode::Exact,
        ] {
            for vars in &layouts {
                let mut rng = Draws(seeded::SplitMix64::new(11));
                let layout = CalibrationLayout::from_vars(vars);
                let nx = layout.imu_dim();
                let var = DVector::from_fn(layout.dim(), |i, _| 0.01 * (1.0 + i as f64));
                let mut c = Covariance::with_calibration(&rng.imu(true), layout, &var, mode)
                    .with_basis_capacity(1);
                let phi_x = |rng: &mut Draws| {
                    SMatrix::<f64, IMU_DIM, IMU_CALIB_DIM>::from_fn(|_, _| 0.3 * rng.next())
                };
                for _ in 0..6 {
                    let (phi, q, px) = (rng.imu(false), rng.imu(true) * 0.05, phi_x(&mut rng));
                    c.propagate_calibrated(&phi, &px, &q);
                    c.augment_clone();
                }
                c.promote_clone_to_keyframe(0);
                c.promote_clone_to_keyframe(0);
                let before = c.to_dense();
                let mut plain = c.clone();
                let (phi, q, px) = (rng.imu(false), rng.imu(true) * 0.05, phi_x(&mut rng));
                c.propagate_calibrated(&phi, &px, &q);
                let after = c.to_dense();
                let d = before.nrows();
                let mut big = DMatrix::identity(d, d);
                big.view_mut((0, 0), (IMU_DIM, IMU_DIM)).copy_from(&phi);
                big.view_mut((0, IMU_DIM), (IMU_DIM, nx))
                    .copy_from(&px.columns(0, nx));
                let mut expected = &big * &before * big.transpose();
                let mut e_ii = expected.view_mut((0, 0), (IMU_DIM, IMU_DIM));
                e_ii += q;
                let scale = before.abs().max();
                assert!(
                    (&after - &expected).abs().max() < 1e-11 * scale,
                    "{mode:?} {vars:?}: {}",
                    (&after - &expected).abs().max()
                );
                // The columns beyond the IMU blocks are not the plain
                // propagation's: they matter.
                plain.propagate(&phi, &q);
                assert!((plain.to_dense() - &after).abs().max() > 1e-3 * scale);
            }
        }
    }

    /// A covariance with 4 clones and 3 keyframes built through operations.
    fn sample(mode: KeyframeMode) -> Covariance {
        let mut rng = Draws(seeded::SplitMix64::new(42));
        let mut c = Covariance::new(&rng.imu(true), mode);
        for _ in 0..7 {
            let (phi, q) = (rng.imu(false), rng.imu(true) * 0.05);
            c.propagate(&phi, &q);
            c.augment_clone();
        }
        for _ in 0..3 {
            c.promote_clone_to_keyframe(0);
        }
        let jac = SparseJacobian {
            rows: 8,
            blocks: vec![
                (StateVar::Clone(1), rng.matrix(8, 6)),
                (StateVar::Keyframe(1), rng.matrix(8, 6)),
                (StateVar::Imu, rng.matrix(8, 15)),
            ],
        };
        c.update(&jac, &DVector::from_fn(8, |_, _| rng.next()), 0.3)
            .unwrap();
        c
    }

    #[test]
    fn pose_blocks_are_the_blocks_bit_for_bit() {
        for mode in MODES {
            let c = sample(mode);
            let vars = [
                StateVar::Clone(0),
                StateVar::Keyframe(1),
                StateVar::Clone(2),
                StateVar::Keyframe(0),
            ];
            let mut out = Vec::new();
            c.pose_blocks(&vars, &mut out);
            assert_eq!(out.len(), vars.len() * vars.len());
            for (i, a) in vars.iter().enumerate() {
                for (j, b) in vars.iter().enumerate() {
                    let blk = c.block(*a, *b);
                    let got = &out[i * vars.len() + j];
                    for r in 0..POSE_DIM {
                        for col in 0..POSE_DIM {
                            assert_eq!(
                                got[(r, col)].to_bits(),
                                blk[(r, col)].to_bits(),
                                "{mode:?} {a:?} {b:?}"
                            );
                        }
                    }
                }
            }
        }
    }

    /// The pose blocks of `vars`, as bit patterns.
    fn block_bits(blocks: &[Matrix6<f64>]) -> Vec<u64> {
        blocks
            .iter()
            .flat_map(|b| b.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
            .collect()
    }

    #[test]
    fn a_column_memo_gives_fresh_blocks_and_evaluates_each_keyframe_once() {
        let lists: [&[StateVar]; 4] = [
            &[StateVar::Clone(0), StateVar::Keyframe(1)],
            &[
                StateVar::Keyframe(0),
                StateVar::Clone(2),
                StateVar::Keyframe(1),
            ],
            &[StateVar::Clone(1), StateVar::Clone(3)],
            &[
                StateVar::Keyframe(1),
                StateVar::Clone(0),
                StateVar::Keyframe(2),
            ],
        ];
        for mode in MODES {
            let c = sample(mode);
            let mut memo = c.column_memo(KeyframeColumns::default());
            let (mut fresh, mut kept) = (Vec::new(), Vec::new());
            for vars in lists {
                c.pose_blocks(vars, &mut fresh);
                memo.pose_blocks(vars, &mut kept);
                assert_eq!(block_bits(&kept), block_bits(&fresh), "{mode:?} {vars:?}");
            }
            // Keyframes 1, 0 and 2, each once (none is stored in Exact mode).
            let expected = if mode == KeyframeMode::Exact { 0 } else { 3 };
            assert_eq!(memo.evaluated(), expected, "{mode:?}");

            // A memo of another covariance in the same buffers forgets the
            // columns: its blocks are that covariance's, not the old ones.
            let buffers = memo.into_buffers();
            let mut d = c.clone();
            let h = |c: usize| DMatrix::from_fn(4, c, |i, j| ((i + 3 * j) as f64).sin());
            let jac = SparseJacobian {
                rows: 4,
                blocks: vec![(StateVar::Clone(0), h(6)), (StateVar::Keyframe(1), h(6))],
            };
            d.update(&jac, &DVector::from_element(4, 0.1), 0.3).unwrap();
            let mut memo = d.column_memo(buffers);
            for vars in lists {
                d.pose_blocks(vars, &mut fresh);
                memo.pose_blocks(vars, &mut kept);
                assert_eq!(block_bits(&kept), block_bits(&fresh), "{mode:?} {vars:?}");
                // The update moved these blocks, so the check above can fail.
                c.pose_blocks(vars, &mut fresh);
                assert_ne!(block_bits(&kept), block_bits(&fresh), "{mode:?} {vars:?}");
            }
        }
    }

    #[test]
    fn block_and_marginal_match_to_dense() {
        for mode in MODES {
            let c = sample(mode);
            let p = c.to_dense();
            let vars = [
                StateVar::Keyframe(2),
                StateVar::Clone(3),
                StateVar::Imu,
                StateVar::Keyframe(0),
                StateVar::Clone(0),
            ];
            for &a in &vars {
                for &b in &vars {
                    let dense = p.view((c.offset(a), c.offset(b)), (a.dim(), b.dim()));
                    assert_eq!(c.block(a, b), dense, "{mode:?} {a:?} {b:?}");
                }
            }
            let m = c.marginal(&vars);
            let mut r = 0;
            for &a in &vars {
                let mut s = 0;
                for &b in &vars {
                    assert_eq!(m.view((r, s), (a.dim(), b.dim())), c.block(a, b));
                    s += b.dim();
                }
                r += a.dim();
            }
            assert_eq!(m, m.transpose());
        }
    }

    #[test]
    fn clone_is_an_exact_copy_of_the_imu_pose() {
        let mut c = sample(KeyframeMode::Schmidt);
        c.augment_clone();
        let new = StateVar::Clone(c.num_clones() - 1);
        let p = c.to_dense();
        let (o, d) = (c.offset(new), c.dim());
        // The clone's rows equal the IMU's δθ, δp rows everywhere, and the
        // clone/IMU-pose joint covariance is singular (perfect correlation).
        for j in 0..d {
            for r in 0..POSE_DIM {
                let expect = if (o..o + POSE_DIM).contains(&j) {
                    p[(r, j - o)]
                } else {
                    p[(r, j)]
                };
                assert_eq!(p[(o + r, j)], expect);
            }
        }
        assert_eq!(
            c.block(new, StateVar::Keyframe(1)),
            c.block(StateVar::Imu, StateVar::Keyframe(1)).rows(0, 6)
        );
    }

    #[test]
    fn invalid_jacobians_are_errors() {
        let mut c = sample(KeyframeMode::Schmidt);
        let before = c.to_dense();
        let r = DVector::zeros(2);
        let bad = |blocks| SparseJacobian { rows: 2, blocks };
        let z = |c| DMatrix::zeros(2, c);
        assert_eq!(
            c.update(&bad(vec![(StateVar::Clone(9), z(6))]), &r, 1.0),
            Err(CovarianceError::UnknownVar {
                var: StateVar::Clone(9)
            })
        );
        assert_eq!(
            c.update(&bad(vec![(StateVar::Keyframe(3), z(6))]), &r, 1.0),
            Err(CovarianceError::UnknownVar {
                var: StateVar::Keyframe(3)
            })
        );
        assert!(matches!(
            c.update(&bad(vec![(StateVar::Imu, z(6))]), &r, 1.0),
            Err(CovarianceError::BlockShape { .. })
        ));
        assert_eq!(
            c.update(
                &bad(vec![(StateVar::Clone(0), z(6)), (StateVar::Clone(0), z(6))]),
                &r,
                1.0
            ),
            Err(CovarianceError::DuplicateVar {
                var: StateVar::Clone(0)
            })
        );
        assert_eq!(
            c.update(
                &bad(vec![(StateVar::Clone(0), z(6))]),
                &DVector::zeros(3),
                1.0
            ),
            Err(CovarianceError::ResidualLength {
                expected: 2,
                found: 3
            })
        );
        // A zero Jacobian with zero noise gives S = 0: not PD.
        assert_eq!(
            c.update(&bad(vec![(StateVar::Clone(0), z(6))]), &r, 0.0),
            Err(CovarianceError::NotPositiveDefinite)
        );
        assert_eq!(c.to_dense(), before);
    }

    #[test]
    fn propagate_and_marginalize_leave_p_ss_alone() {
        let mut c = sample(KeyframeMode::Schmidt);
        let a = c.active_dim();
        let p_ss = |c: &Covariance| {
            let p = c.to_dense();
            let a = c.active_dim();
            p.view((a, a), (p.nrows() - a, p.nrows() - a)).into_owned()
        };
        let before = p_ss(&c);
        let mut rng = Draws(seeded::SplitMix64::new(7));
        c.propagate(&rng.imu(false), &(rng.imu(true) * 0.01));
        c.marginalize_clone(1);
        assert_eq!(c.active_dim(), a - POSE_DIM);
        assert_eq!(p_ss(&c), before);
    }

    #[test]
    fn with_mode_keeps_or_drops_keyframe_blocks() {
        let c = sample(KeyframeMode::Schmidt);
        let p = c.to_dense();
        let full = c.clone().with_mode(KeyframeMode::Full);
        assert_eq!(full.mode(), KeyframeMode::Full);
        assert_eq!(full.to_dense(), p);
        let exact = c.with_mode(KeyframeMode::Exact);
        let a = exact.active_dim();
        let pe = exact.to_dense();
        assert_eq!(pe.view((0, 0), (a, a)), p.view((0, 0), (a, a)));
        assert_eq!(pe.columns(a, pe.ncols() - a).amax(), 0.0);
        let back = exact.with_mode(KeyframeMode::Schmidt);
        assert_eq!(back.to_dense(), pe);
    }

    #[test]
    fn exact_mode_stores_no_keyframe_covariance() {
        let c = sample(KeyframeMode::Exact);
        assert_eq!(c.num_keyframes(), 3);
        assert_eq!(c.p_ss_bytes(), 0);
        assert_eq!(c.p_as_bytes(), 0);
        let p = c.to_dense();
        let a = c.active_dim();
        assert_eq!(p.columns(a, p.ncols() - a).amax(), 0.0);
    }
}
