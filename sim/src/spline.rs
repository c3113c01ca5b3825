//! Splines with analytic derivatives.
//!
//! # Position: closed C² cubic spline through the waypoints
//!
//! Given waypoints `P_0 .. P_{n-1}` and knot times `tau_0 = 0`,
//! `tau_{i+1} = tau_i + h_i` (the lap closes at `T = sum h_i`), the periodic
//! cubic interpolant on segment `i` (`t in [tau_i, tau_{i+1}]`,
//! `a = (tau_{i+1} - t) / h_i`, `b = 1 - a`) is
//!
//! ```text
//! S(t) = a P_i + b P_{i+1} + ((a^3 - a) M_i + (b^3 - b) M_{i+1}) h_i^2 / 6
//! ```
//!
//! with the knot second derivatives `M_i` solving the cyclic tridiagonal system
//! `h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1}
//!  = 6 ((P_{i+1} - P_i) / h_i - (P_i - P_{i-1}) / h_{i-1})` (indices mod n),
//! which enforces C¹ and C² continuity at every knot, including the closing
//! one. This is the periodic non-uniform cubic B-spline interpolant written
//! in its piecewise-polynomial (second-derivative) form: the B-spline control
//! points are an affine function of `P` and `M`, and the curve, its C²
//! continuity and its derivatives are the same. Velocity and acceleration
//! are the exact derivatives of the polynomial pieces.
//!
//! # Orientation: cumulative cubic B-spline on SO(3)
//!
//! Uniform knots `R_j` at times `t_j = t_0 + (j - 1) dt` (Kim et al. 1995,
//! Sommer et al. 2020). For `t in [t_0 + i dt, t_0 + (i + 1) dt)`,
//! `u = (t - t_0) / dt - i`:
//!
//! ```text
//! R(t) = R_i Exp(B1(u) d_1) Exp(B2(u) d_2) Exp(B3(u) d_3),  d_j = Log(R_{i+j-1}^T R_{i+j})
//! B1 = (5 + 3u - 3u^2 + u^3) / 6,  B2 = (1 + 3u + 3u^2 - 2u^3) / 6,  B3 = u^3 / 6
//! ```
//!
//! The body angular velocity (`R' = R [w]x`) follows the recursion
//! `w_0 = 0`, `w_j = A_j^T w_{j-1} + Bj'(u) / dt * d_j` with `A_j = Exp(Bj d_j)`.
//! The curve is C² on SO(3) (w is C¹), and it approximates (does not pass
//! through) the knots.

use nalgebra::{DMatrix, UnitQuaternion, Vector3};

/// Closed cubic spline in R³ with C² continuity and analytic derivatives
/// (see the module docs).
#[derive(Debug, Clone)]
pub struct PeriodicCubicSpline {
    points: Vec<Vector3<f64>>,
    m: Vec<Vector3<f64>>,
    knots_s: Vec<f64>,
    period_s: f64,
}

/// Position, velocity and acceleration of a curve at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// Position \[m\].
    pub p: Vector3<f64>,
    /// First time derivative [m/s].
    pub v: Vector3<f64>,
    /// Second time derivative [m/s²].
    pub a: Vector3<f64>,
    /// Third time derivative [m/s³] (piecewise constant for the cubic part).
    pub j: Vector3<f64>,
}

impl PeriodicCubicSpline {
    /// Interpolates `points` (n >= 2, cyclic) with knot intervals
    /// `intervals_s[i]` between point `i` and `i + 1 mod n` (all > 0).
    /// Returns `None` on bad input (length mismatch, non-positive intervals).
    pub fn new(points: &[Vector3<f64>], intervals_s: &[f64]) -> Option<Self> {
        let n = points.len();
        if n < 2 || intervals_s.len() != n || intervals_s.iter().any(|h| h.is_nan() || *h <= 0.0) {
            return None;
        }
        let h = intervals_s;
        let mut a = DMatrix::<f64>::zeros(n, n);
        let mut rhs = DMatrix::<f64>::zeros(n, 3);
        for i in 0..n {
            let im = (i + n - 1) % n;
            let ip = (i + 1) % n;
            a[(i, im)] += h[im];
            a[(i, i)] += 2.0 * (h[im] + h[i]);
            a[(i, ip)] += h[i];
            let r = 6.0 * ((points[ip] - points[i]) / h[i] - (points[i] - points[im]) / h[im]);
            for k in 0..3 {
                rhs[(i, k)] = r[k];
            }
        }
        let lu = a.lu();
        let sol = lu.solve(&rhs)?;
        let m = (0..n)
            .map(|i| Vector3::new(sol[(i, 0)], sol[(i, 1)], sol[(i, 2)]))
            .collect();
        let mut knots_s = Vec::with_capacity(n + 1);
        let mut acc = 0.0;
        knots_s.push(0.0);
        for hi in h {
            acc += hi;
            knots_s.push(acc);
        }
        Some(Self {
            points: points.to_vec(),
            m,
            knots_s,
            period_s: acc,
        })
    }

    /// Lap duration T \[s\].
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Knot times within one lap, `tau_0 = 0 .. tau_n = T` \[s\].
    pub fn knots_s(&self) -> &[f64] {
        &self.knots_s
    }

    /// Evaluates the curve at `t_s` (any real time; the curve is T-periodic).
    pub fn eval(&self, t_s: f64) -> Kinematics {
        let n = self.points.len();
        let tl = t_s.rem_euclid(self.period_s);
        // Segment search (few knots: binary search on the knot list).
        let i = match self
            .knots_s
            .binary_search_by(|k| k.partial_cmp(&tl).unwrap_or(std::cmp::Ordering::Less))
        {
            Ok(i) => i.min(n - 1),
            Err(i) => i.saturating_sub(1).min(n - 1),
        };
        self.eval_segment(i, tl - self.knots_s[i])
    }

    /// Evaluates segment `i` at local time `dt_s` from its start knot (may be
    /// outside `[0, h_i]`: the segment's polynomial is extrapolated; used by
    /// the continuity tests).
    pub fn eval_segment(&self, i: usize, dt_s: f64) -> Kinematics {
        let n = self.points.len();
        let ip = (i + 1) % n;
        let h = self.knots_s[i + 1] - self.knots_s[i];
        let b = dt_s / h;
        let a = 1.0 - b;
        let (p0, p1, m0, m1) = (self.points[i], self.points[ip], self.m[i], self.m[ip]);
        let p = p0 * a + p1 * b + (m0 * (a * a * a - a) + m1 * (b * b * b - b)) * (h * h / 6.0);
        let v = (p1 - p0) / h + (m1 * (3.0 * b * b - 1.0) - m0 * (3.0 * a * a - 1.0)) * (h / 6.0);
        let acc = m0 * a + m1 * b;
        let j = (m1 - m0) / h;
        Kinematics { p, v, a: acc, j }
    }

    /// Number of segments (= number of waypoints).
    pub fn segments(&self) -> usize {
        self.points.len()
    }
}

/// Cumulative cubic B-spline on SO(3) with uniform knots (see the module docs).
#[derive(Debug, Clone)]
pub struct So3BSpline {
    knots: Vec<UnitQuaternion<f64>>,
    /// d_j = Log(R_{j-1}^T R_j) for j >= 1 (index 0 unused).
    deltas: Vec<Vector3<f64>>,
    t0_s: f64,
    dt_s: f64,
}

impl So3BSpline {
    /// Builds the spline from knots `R_j` at times `t0_s + (j - 1) dt_s`.
    /// Valid for `t in [t0_s, t0_s + (len - 3) dt_s)`. `None` when fewer than
    /// 4 knots or `dt_s <= 0`.
    pub fn new(knots: Vec<UnitQuaternion<f64>>, t0_s: f64, dt_s: f64) -> Option<Self> {
        if knots.len() < 4 || dt_s.is_nan() || dt_s <= 0.0 {
            return None;
        }
        let mut deltas = vec![Vector3::zeros(); knots.len()];
        for j in 1..knots.len() {
            deltas[j] = (knots[j - 1].inverse() * knots[j]).scaled_axis();
        }
        Some(Self {
            knots,
            deltas,
            t0_s,
            dt_s,
        })
    }

    /// First valid time \[s\].
    pub fn start_s(&self) -> f64 {
        self.t0_s
    }

    /// End of the valid time range \[s\] (exclusive).
    pub fn end_s(&self) -> f64 {
        self.t0_s + (self.knots.len() - 3) as f64 * self.dt_s
    }

    /// Knot interval \[s\].
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// Rotation and body angular velocity [rad/s] at `t_s` (clamped to the
    /// valid range).
    pub fn eval(&self, t_s: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
        let x = (t_s - self.t0_s) / self.dt_s;
        let nseg = self.knots.len() - 3;
        let i = (x.floor().max(0.0) as usize).min(nseg - 1);
        self.eval_segment(i, x - i as f64)
    }

    /// Evaluates segment `i` at normalized time `u` (may be outside [0, 1):
    /// the segment's formula is extrapolated; used by the continuity tests).
    pub fn eval_segment(&self, i: usize, u: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
        let u2 = u * u;
        let u3 = u2 * u;
        let b = [
            (5.0 + 3.0 * u - 3.0 * u2 + u3) / 6.0,
            (1.0 + 3.0 * u + 3.0 * u2 - 2.0 * u3) / 6.0,
            u3 / 6.0,
        ];
        let db = [
            (3.0 - 6.0 * u + 3.0 * u2) / 6.0,
            (3.0 + 6.0 * u - 6.0 * u2) / 6.0,
            3.0 * u2 / 6.0,
        ];
        let mut r = self.knots[i];
        let mut w = Vector3::zeros();
        for j in 0..3 {
            let d = self.deltas[i + j + 1];
            let a = UnitQuaternion::from_scaled_axis(d * b[j]);
            r *= a;
            w = a.inverse() * w + d * (db[j] / self.dt_s);
        }
        (r, w)
    }
}
