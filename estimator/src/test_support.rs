//! Random inputs and dense references for the unit tests of the hand-written
//! hot path (`feature_update`, `stacking`, `update`): what the pipeline runs
//! is compared against plain nalgebra on the same numbers.

use nalgebra::{DMatrix, DVector, Dim, Matrix, RawStorage};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// A seeded source of the random inputs.
pub(crate) struct Gen(ChaCha8Rng);

impl Gen {
    /// Generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self(ChaCha8Rng::seed_from_u64(seed))
    }

    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        StandardNormal.sample(&mut self.0)
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0.random_range(lo..hi)
    }

    /// Uniform integer in `lo..hi`.
    pub fn below(&mut self, lo: usize, hi: usize) -> usize {
        self.0.random_range(lo..hi)
    }

    /// `rows × cols` of standard normals.
    pub fn matrix(&mut self, rows: usize, cols: usize) -> DMatrix<f64> {
        DMatrix::from_fn(rows, cols, |_, _| self.normal())
    }

    /// A random orthogonal `d × d` matrix (Q of a Gaussian matrix).
    pub fn orthogonal(&mut self, d: usize) -> DMatrix<f64> {
        self.matrix(d, d).qr().q()
    }

    /// SPD `d × d` with eigenvalues spread log-uniformly over
    /// `[lo, hi]`, both ends included: condition number `hi / lo`.
    pub fn spd_with_condition(&mut self, d: usize, lo: f64, hi: f64) -> DMatrix<f64> {
        let u = self.orthogonal(d);
        let mut ev = DVector::from_fn(d, |_, _| {
            (lo.ln() + (hi / lo).ln() * self.uniform(0.0, 1.0)).exp()
        });
        ev[0] = hi;
        if d > 1 {
            ev[d - 1] = lo;
        }
        let p = &u * DMatrix::from_diagonal(&ev) * u.transpose();
        (&p + p.transpose()) * 0.5
    }
}

/// Orthonormal basis of the left nullspace of `a` (`n × k`, rank `k`):
/// the eigenvectors of the projector `I − A (AᵀA)⁻¹ Aᵀ` with eigenvalue 1.
pub(crate) fn left_nullspace(a: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let ata_inv = (a.transpose() * a).try_inverse().expect("full column rank");
    let proj = DMatrix::<f64>::identity(n, n) - a * ata_inv * a.transpose();
    let eig = proj.symmetric_eigen();
    let cols: Vec<_> = (0..n)
        .filter(|&i| eig.eigenvalues[i] > 0.5)
        .map(|i| eig.eigenvectors.column(i).into_owned())
        .collect();
    DMatrix::from_columns(&cols)
}

/// `rᵀ S⁻¹ r` by nalgebra's Cholesky; `None` when `S` is not PD.
pub(crate) fn dense_mahalanobis(s: &DMatrix<f64>, r: &DVector<f64>) -> Option<f64> {
    let ch = s.clone().cholesky()?;
    Some(r.dot(&ch.solve(r)))
}

/// Same shape and `‖a − b‖ ≤ tol · (1 + ‖b‖)` (Frobenius), for matrices and vectors.
pub(crate) fn close<R: Dim, C: Dim, S1: RawStorage<f64, R, C>, S2: RawStorage<f64, R, C>>(
    a: &Matrix<f64, R, C, S1>,
    b: &Matrix<f64, R, C, S2>,
    tol: f64,
) -> bool {
    let diff: f64 = a.iter().zip(b.iter()).map(|(x, y)| (x - y) * (x - y)).sum();
    let nb: f64 = b.iter().map(|y| y * y).sum();
    a.shape() == b.shape() && diff.sqrt() <= tol * (1.0 + nb.sqrt())
}
