//! Measurement stacking and compression: the χ²-accepted tracks of one
//! image become one update `(H, r)` over the union of their pose variables.
//!
//! Each accepted track contributes its nullspace-projected rows
//! `[H_x | r]` (`m × (6k + c + 1)`, `c` its calibration columns). The stack
//! puts every track's columns at its variables' place (clones in window
//! order, then keyframes, then the calibration blocks: last, because nearly
//! every track touches them and a dense column first would spoil the
//! staircase) and sorts the tracks by their first column, so the stacked `H`
//! has a staircase profile: a column's rows end where the last track
//! touching it ends. When the stack has more rows than columns, Householder QR
//! ([`crate::update::householder_triangularize`], which skips the zeros
//! below the staircase) compresses it to its `R` factor and `Q₁ᵀ r` (exact:
//! `HᵀH` and `Hᵀr` are preserved).

use nalgebra::{DMatrix, DVector};

use crate::covariance::{SparseJacobian, StateVar};
use crate::kernels::{fit, fit_vec};
use crate::update::householder_triangularize;

/// One accepted track in the stack.
#[derive(Clone, Copy, Debug)]
struct Accepted {
    /// Its variables: `vars[var_start..var_start + num_vars]`.
    var_start: usize,
    num_vars: usize,
    /// Projected rows.
    rows: usize,
    /// Its `H_x` columns (the residual column not counted).
    cols: usize,
    /// Its `[H_x | r]` columns start at `data[data_start]` (column-major, `rows` each).
    data_start: usize,
    /// Its first column in the stacked `H`.
    first_col: usize,
}

/// The accepted tracks of one image and the buffers of the stacked update
/// (cleared, never shrunk).
#[derive(Default)]
pub(crate) struct MeasurementStack {
    acc: Vec<Accepted>,
    vars: Vec<StateVar>,
    data: Vec<f64>,
    all_vars: Vec<StateVar>,
    /// Column of each of `all_vars` in the stacked `H`.
    all_cols: Vec<usize>,
    stack: Vec<f64>,
    row_end: Vec<usize>,
    v: Vec<f64>,
    /// The last compressed update (its blocks reused when the shapes repeat).
    jac: SparseJacobian,
    /// Blocks an update with fewer variables than the one before left over,
    /// kept with their allocations for the next update with more.
    spare_blocks: Vec<DMatrix<f64>>,
    r: DVector<f64>,
}

/// Sort key of a variable in the stacked update: clones in window order,
/// then keyframes, then calibration blocks (layout order).
fn var_key(v: StateVar) -> (u8, usize) {
    match v {
        StateVar::Imu => (0, 0),
        StateVar::Clone(i) => (1, i),
        StateVar::Keyframe(k) => (2, k),
        StateVar::Calib(c) => (3, c.order()),
    }
}

/// Column of `v` in a stack over the sorted variables `all` whose columns
/// start at `cols`.
fn col_of(all: &[StateVar], cols: &[usize], v: StateVar) -> usize {
    cols[all
        .binary_search_by_key(&var_key(v), |x| var_key(*x))
        .expect("listed")]
}

impl MeasurementStack {
    /// Start a new image.
    pub fn clear(&mut self) {
        self.acc.clear();
        self.vars.clear();
        self.data.clear();
    }

    /// Each accepted track's variables and projected Jacobian
    /// (`rows × cols`, the residual column left out), for diagnostics.
    pub fn accepted(&self) -> impl Iterator<Item = (&[StateVar], DMatrix<f64>)> {
        self.acc.iter().map(|f| {
            let vars = &self.vars[f.var_start..f.var_start + f.num_vars];
            let data = &self.data[f.data_start..f.data_start + f.rows * f.cols];
            (vars, DMatrix::from_column_slice(f.rows, f.cols, data))
        })
    }

    /// Rows of the accepted tracks, stacked.
    pub fn rows(&self) -> usize {
        self.acc.iter().map(|f| f.rows).sum()
    }

    /// No track was accepted.
    pub fn is_empty(&self) -> bool {
        self.acc.is_empty()
    }

    /// Add an accepted track over `vars`: rows `skip..ld` of columns
    /// `skip..cols` of the column-major buffer `f` (leading dimension `ld`),
    /// i.e. the projected `[H_x | r]` below the feature triangle.
    pub fn push(&mut self, vars: &[StateVar], f: &[f64], ld: usize, skip: usize, cols: usize) {
        let data_start = self.data.len();
        for c in skip..cols {
            self.data.extend_from_slice(&f[c * ld + skip..c * ld + ld]);
        }
        self.acc.push(Accepted {
            var_start: self.vars.len(),
            num_vars: vars.len(),
            rows: ld - skip,
            cols: cols - skip - 1,
            data_start,
            first_col: 0,
        });
        self.vars.extend_from_slice(vars);
    }

    /// Stack the accepted tracks in state order and compress (see the module
    /// docs). Returns the Jacobian and the residual; `None` when a value is
    /// not finite.
    pub fn compress(&mut self) -> Option<(&SparseJacobian, &DVector<f64>)> {
        self.all_vars.clear();
        self.all_vars.extend_from_slice(&self.vars);
        self.all_vars.sort_unstable_by_key(|v| var_key(*v));
        self.all_vars.dedup();
        self.all_cols.clear();
        let mut q = 0;
        for v in &self.all_vars {
            self.all_cols.push(q);
            q += v.dim();
        }
        for f in self.acc.iter_mut() {
            f.first_col = self.vars[f.var_start..f.var_start + f.num_vars]
                .iter()
                .map(|v| col_of(&self.all_vars, &self.all_cols, *v))
                .min()
                .unwrap_or(0);
        }
        self.acc.sort_by_key(|f| f.first_col);
        let total = self.fill_stack(q);
        let ncols = q + 1;
        let out_rows = if total > q {
            self.v.clear();
            self.v.resize(total, 0.0);
            let ends = &self.row_end;
            householder_triangularize(
                &mut self.stack,
                total,
                total,
                ncols,
                q,
                |j| ends[j],
                &mut self.v,
            );
            q
        } else {
            total
        };
        let at = |c: usize, r: usize| self.stack[c * total + r];
        if !(0..ncols).all(|c| (0..out_rows).all(|r| at(c, r).is_finite())) {
            return None;
        }
        // Write the blocks into the previous image's matrices where the
        // shapes repeat (the steady state), so nothing is allocated.
        let (stack, all_vars, all_cols) = (&self.stack, &self.all_vars, &self.all_cols);
        let at = |c: usize, r: usize| stack[c * total + r];
        self.jac.rows = out_rows;
        while self.jac.blocks.len() > all_vars.len() {
            let (_, h) = self.jac.blocks.pop().expect("longer than all_vars");
            self.spare_blocks.push(h);
        }
        for (j, v) in all_vars.iter().enumerate() {
            let c0 = all_cols[j];
            if j == self.jac.blocks.len() {
                let h = self
                    .spare_blocks
                    .pop()
                    .unwrap_or_else(|| DMatrix::zeros(0, 0));
                self.jac.blocks.push((*v, h));
            }
            let (var, h) = &mut self.jac.blocks[j];
            *var = *v;
            fit(h, out_rows, v.dim());
            for c in 0..v.dim() {
                h.column_mut(c)
                    .as_mut_slice()
                    .copy_from_slice(&stack[(c0 + c) * total..(c0 + c) * total + out_rows]);
            }
        }
        fit_vec(&mut self.r, out_rows);
        for (i, x) in self.r.iter_mut().enumerate() {
            *x = at(q, i);
        }
        Some((&self.jac, &self.r))
    }

    /// Copy the sorted tracks into the column-major stack `[H | r]` (`q`
    /// columns of `H`) and its staircase profile; returns the number of rows.
    fn fill_stack(&mut self, q: usize) -> usize {
        let total: usize = self.acc.iter().map(|f| f.rows).sum();
        let ncols = q + 1;
        self.stack.clear();
        self.stack.resize(total * ncols, 0.0);
        self.row_end.clear();
        self.row_end.resize(q, 0);
        let mut row = 0;
        for f in &self.acc {
            // (source column, destination column) of every H_x column, then r.
            let mut c = 0;
            for v in &self.vars[f.var_start..f.var_start + f.num_vars] {
                let dst0 = col_of(&self.all_vars, &self.all_cols, *v);
                for d in 0..v.dim() {
                    let src = &self.data
                        [f.data_start + (c + d) * f.rows..f.data_start + (c + d + 1) * f.rows];
                    let dst = dst0 + d;
                    self.stack[dst * total + row..dst * total + row + f.rows].copy_from_slice(src);
                }
                c += v.dim();
            }
            let src = &self.data[f.data_start + c * f.rows..f.data_start + (c + 1) * f.rows];
            self.stack[q * total + row..q * total + row + f.rows].copy_from_slice(src);
            row += f.rows;
            // Columns from this track's first on may have rows up to `row`.
            for e in &mut self.row_end[f.first_col..] {
                *e = row;
            }
        }
        total
    }
}

#[cfg(test)]
mod tests;
