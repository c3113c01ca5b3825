//! Feature triangulation from bearing observations with known camera poses.
//!
//! 1. Linear: in the anchor camera {A} (the first observation), each
//!    observation i with unit bearing `b_i` (expressed in {A}) from camera
//!    origin `t_i` constrains `(I − b_i b_iᵀ)(p − t_i) = 0`; summing gives the
//!    3×3 system `Σ(I − b bᵀ) p = Σ(I − b bᵀ) t`. Its condition number
//!    measures the baseline (a too-short baseline → rejected).
//! 2. Gauss-Newton (Levenberg-Marquardt damped) on the anchored inverse depth
//!    `(α, β, ρ)`, `p_A = [α, β, 1]/ρ`, minimizing normalized-coordinate
//!    residuals `x_i − π(R_{C_i A}([α, β, 1] − ρ t_i))`.
//! 3. Optionally (`pixel_gauss_newton_iterations > 0`, with the raw pixels
//!    given as [`PixelTerms`]), the same refinement on the raw distorted
//!    pixel residuals `(uv_i − K d(π(·)))/σ_i`: the maximum-likelihood point
//!    under the measurement model the update itself weighs. Step 2 weighs
//!    every normalized residual alike, which in pixels means weighting by
//!    `1/(f·∂d/∂x)²`: across a distorted image, and between cameras, the
//!    weights differ, and the point is pulled towards the observations the
//!    update trusts least. With the intrinsics estimated online that pull
//!    correlates with the focal length the point's residuals inform, and
//!    biases it (`reports/online_calibration/README.md`).
//! 4. Depth checks in every observing camera.

use nalgebra::{Matrix2x3, Matrix3, Vector2, Vector3};

use crate::camera::CameraModel;
use crate::config::TriangulationConfig;

/// Observations whose relative poses are kept on the stack (more use the heap).
const REL_ON_STACK: usize = 32;

/// A camera pose and an undistorted normalized observation.
#[derive(Clone, Copy, Debug)]
pub struct BearingObs {
    /// `R_world_from_cam`.
    pub rot_world_from_cam: Matrix3<f64>,
    /// Camera origin in the world.
    pub p_cam_in_world: Vector3<f64>,
    /// Undistorted normalized coordinates.
    pub xn: Vector2<f64>,
}

/// The raw pixels behind a triangulation's bearings, for its pixel-metric
/// refinement (step 3 of the module docs).
#[derive(Clone, Copy, Debug)]
pub struct PixelTerms<'a> {
    /// The camera models (their intrinsics, distortion and pixel noise).
    pub cameras: &'a [CameraModel],
    /// Per bearing, in the same order: `(camera index, raw pixel)`.
    pub obs: &'a [(usize, Vector2<f64>)],
}

/// Triangulation failure.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum TriangulationError {
    /// Fewer than two observations.
    #[error("need at least two observations")]
    TooFewObservations,
    /// The linear system is ill-conditioned (short baseline).
    #[error("ill-conditioned linear triangulation (condition {0})")]
    IllConditioned(f64),
    /// Depth outside the configured range in some camera.
    #[error("bad depth {0} m")]
    BadDepth(f64),
    /// Non-finite intermediate result.
    #[error("non-finite triangulation")]
    NonFinite,
}

/// `(R_{A C_i}, t_i)`: each camera's rotation into the anchor camera {A}
/// and its origin in {A}.
type Rel = (Matrix3<f64>, Vector3<f64>);

/// Triangulate the world point seen by `obs` (steps 1, 2 and 4).
pub fn triangulate(
    obs: &[BearingObs],
    cfg: &TriangulationConfig,
) -> Result<Vector3<f64>, TriangulationError> {
    triangulate_with(obs, None, cfg)
}

/// Triangulate the world point seen by `obs`, refining it on the raw pixels
/// `pixels` (step 3) when given and `cfg.pixel_gauss_newton_iterations > 0`.
///
/// # Panics
/// When `pixels` is given with a length other than `obs`'.
pub fn triangulate_with(
    obs: &[BearingObs],
    pixels: Option<PixelTerms<'_>>,
    cfg: &TriangulationConfig,
) -> Result<Vector3<f64>, TriangulationError> {
    if obs.len() < 2 {
        return Err(TriangulationError::TooFewObservations);
    }
    let a0 = &obs[0];
    let r_aw = a0.rot_world_from_cam.transpose();
    let mut rel_stack = [(Matrix3::zeros(), Vector3::zeros()); REL_ON_STACK];
    let mut rel_heap = Vec::new();
    let rel: &mut [Rel] = if obs.len() <= REL_ON_STACK {
        &mut rel_stack[..obs.len()]
    } else {
        rel_heap.resize(obs.len(), (Matrix3::zeros(), Vector3::zeros()));
        &mut rel_heap
    };
    for (o, r) in obs.iter().zip(rel.iter_mut()) {
        *r = (
            r_aw * o.rot_world_from_cam,
            r_aw * (o.p_cam_in_world - a0.p_cam_in_world),
        );
    }
    let rel = &*rel;
    let p_lin = linear_in_anchor(obs, rel, cfg)?;
    let x0 = Vector3::new(p_lin.x / p_lin.z, p_lin.y / p_lin.z, 1.0 / p_lin.z);
    let normalized = Normalized { obs, rel };
    let mut x = refine_inverse_depth(&normalized, x0, cfg.gauss_newton_iterations);
    if let Some(px) = pixels.filter(|_| cfg.pixel_gauss_newton_iterations > 0) {
        assert_eq!(px.obs.len(), obs.len(), "one pixel per bearing");
        let model = Pixels { rel, px };
        x = refine_inverse_depth(&model, x, cfg.pixel_gauss_newton_iterations);
    }
    if !(x.iter().all(|v| v.is_finite()) && x.z > 0.0) {
        return Err(TriangulationError::NonFinite);
    }
    let p_a = Vector3::new(x.x, x.y, 1.0) / x.z;
    if p_a.z > cfg.max_depth_m {
        return Err(TriangulationError::BadDepth(p_a.z));
    }
    for (r_ac, t) in rel {
        let d = (r_ac.transpose() * (p_a - t)).z;
        if d < cfg.min_depth_m {
            return Err(TriangulationError::BadDepth(d));
        }
    }
    Ok(a0.rot_world_from_cam * p_a + a0.p_cam_in_world)
}

/// Step 1: the linear solution in the anchor frame, after the condition and
/// depth checks.
fn linear_in_anchor(
    obs: &[BearingObs],
    rel: &[Rel],
    cfg: &TriangulationConfig,
) -> Result<Vector3<f64>, TriangulationError> {
    let mut a = Matrix3::zeros();
    let mut rhs = Vector3::zeros();
    for (o, (r_ac, t)) in obs.iter().zip(rel) {
        let b = (r_ac * Vector3::new(o.xn.x, o.xn.y, 1.0)).normalize();
        let proj = Matrix3::identity() - b * b.transpose();
        a += proj;
        rhs += proj * t;
    }
    let eig = a.symmetric_eigen();
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for &e in eig.eigenvalues.iter() {
        lo = lo.min(e.abs());
        hi = hi.max(e.abs());
    }
    let cond = if lo > 0.0 { hi / lo } else { f64::INFINITY };
    if cond.is_nan() || cond > cfg.max_condition {
        return Err(TriangulationError::IllConditioned(cond));
    }
    let p_lin = a
        .lu()
        .solve(&rhs)
        .ok_or(TriangulationError::IllConditioned(f64::INFINITY))?;
    if !(p_lin.z >= cfg.min_depth_m && p_lin.z <= cfg.max_depth_m) {
        return Err(TriangulationError::BadDepth(p_lin.z));
    }
    Ok(p_lin)
}

/// The residuals a refinement minimizes: per observation, from the
/// predicted normalized point, its residual and Jacobian.
trait Residuals {
    /// The relative poses of the observations.
    fn rel(&self) -> &[Rel];
    /// Observation `i`'s residual at the predicted normalized point `xp`.
    fn residual(&self, i: usize, xp: &Vector2<f64>) -> Vector2<f64>;
    /// Observation `i`'s residual at `xp` and its Jacobian, given
    /// `j_xp = ∂xp/∂x` (the normalized point's Jacobian in the inverse depth).
    fn linearized(
        &self,
        i: usize,
        xp: &Vector2<f64>,
        j_xp: Matrix2x3<f64>,
    ) -> (Vector2<f64>, Matrix2x3<f64>);
}

/// Step 2's residuals: undistorted normalized coordinates, equal weights.
struct Normalized<'a> {
    obs: &'a [BearingObs],
    rel: &'a [Rel],
}

impl Residuals for Normalized<'_> {
    fn rel(&self) -> &[Rel] {
        self.rel
    }

    fn residual(&self, i: usize, xp: &Vector2<f64>) -> Vector2<f64> {
        self.obs[i].xn - xp
    }

    fn linearized(
        &self,
        i: usize,
        xp: &Vector2<f64>,
        j_xp: Matrix2x3<f64>,
    ) -> (Vector2<f64>, Matrix2x3<f64>) {
        (self.residual(i, xp), j_xp)
    }
}

/// Step 3's residuals: raw pixels, whitened by each camera's pixel noise.
struct Pixels<'a> {
    rel: &'a [Rel],
    px: PixelTerms<'a>,
}

impl Residuals for Pixels<'_> {
    fn rel(&self) -> &[Rel] {
        self.rel
    }

    fn residual(&self, i: usize, xp: &Vector2<f64>) -> Vector2<f64> {
        let (c, uv) = self.px.obs[i];
        let cam = &self.px.cameras[c];
        (uv - cam.project_normalized(xp).0) / cam.pixel_noise_px
    }

    fn linearized(
        &self,
        i: usize,
        xp: &Vector2<f64>,
        j_xp: Matrix2x3<f64>,
    ) -> (Vector2<f64>, Matrix2x3<f64>) {
        let (c, uv) = self.px.obs[i];
        let cam = &self.px.cameras[c];
        let (pred, j_uv) = cam.project_normalized(xp);
        let w = 1.0 / cam.pixel_noise_px;
        ((uv - pred) * w, j_uv * j_xp * w)
    }
}

/// Sum of squared residuals at inverse depth `x` (`+∞` when the point is
/// behind a camera).
fn inverse_depth_cost(model: &impl Residuals, x: &Vector3<f64>) -> f64 {
    let mut c = 0.0;
    for (i, (r_ac, t)) in model.rel().iter().enumerate() {
        let h = r_ac.transpose() * (Vector3::new(x.x, x.y, 1.0) - t * x.z);
        if h.z <= 0.0 {
            return f64::INFINITY;
        }
        c += model
            .residual(i, &Vector2::new(h.x / h.z, h.y / h.z))
            .norm_squared();
    }
    c
}

/// Gauss-Newton normal equations `(JᵀJ, Jᵀr)` at inverse depth `x`.
fn normal_equations(model: &impl Residuals, x: &Vector3<f64>) -> (Matrix3<f64>, Vector3<f64>) {
    let mut jtj = Matrix3::zeros();
    let mut jtr = Vector3::zeros();
    for (i, (r_ac, t)) in model.rel().iter().enumerate() {
        let r_ca = r_ac.transpose();
        let h = r_ca * (Vector3::new(x.x, x.y, 1.0) - t * x.z);
        let iz = 1.0 / h.z;
        let dpi = Matrix2x3::new(iz, 0.0, -h.x * iz * iz, 0.0, iz, -h.y * iz * iz);
        let mut dh = Matrix3::zeros();
        dh.set_column(0, &r_ca.column(0));
        dh.set_column(1, &r_ca.column(1));
        dh.set_column(2, &(-r_ca * t));
        let (res, j) = model.linearized(i, &Vector2::new(h.x * iz, h.y * iz), dpi * dh);
        jtj += j.transpose() * j;
        jtr += j.transpose() * res;
    }
    (jtj, jtr)
}

/// Steps 2 and 3: Levenberg-Marquardt-damped Gauss-Newton on the anchored
/// inverse depth from `x`.
fn refine_inverse_depth(
    model: &impl Residuals,
    mut x: Vector3<f64>,
    iterations: usize,
) -> Vector3<f64> {
    let mut c = inverse_depth_cost(model, &x);
    let mut lambda = 1e-3;
    for _ in 0..iterations {
        let (jtj, jtr) = normal_equations(model, &x);
        let mut damped = jtj;
        for i in 0..3 {
            damped[(i, i)] *= 1.0 + lambda;
        }
        let Some(dx) = damped.lu().solve(&jtr) else {
            break;
        };
        let cand = x + dx;
        let cc = inverse_depth_cost(model, &cand);
        if cc < c {
            let converged = dx.norm() < 1e-12 * (1.0 + x.norm()) || (c - cc) < 1e-24;
            x = cand;
            c = cc;
            lambda = (lambda * 0.1).max(1e-10);
            if converged {
                break;
            }
        } else {
            lambda *= 10.0;
        }
    }
    x
}
