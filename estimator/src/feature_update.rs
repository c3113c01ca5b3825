//! The per-feature MSCKF update (paper §III-B, eq. 5-11): for one track,
//! triangulate, check its keyframe observation, linearize, project onto the
//! left nullspace of the feature Jacobian and χ²-gate on the marginal
//! covariance of the poses it involves. An accepted track hands its
//! projected rows to the [`MeasurementStack`].
//!
//! All buffers live in a reused [`FeatureScratch`]: no allocation per track
//! in steady state.
//!
//! - **Triangulation** uses the clones' current estimates. A keyframe
//!   observation is kept only when its pixel lies within
//!   `loop_closure.max_pixel_residual` of the point triangulated from the
//!   window ([`LoopObsResult::PixelGate`] otherwise); the point is then
//!   re-triangulated with it.
//! - **Linearization** ([`crate::update::linearize`]): residuals at the
//!   current estimates, Jacobians at the first estimates under FEJ. A track
//!   whose RMS reprojection exceeds `triangulation.max_rms_reprojection_px`
//!   is dropped (counted as a failed triangulation).
//! - **Nullspace projection**: `F = [H_f | H_x | r]` (`2n × (3 + 6k + 1)`,
//!   column-major); three in-place Householder reflections `Qᵀ` zero `H_f`
//!   below its triangle, and rows `3..` of `Qᵀ [H_x | r]` are the projected
//!   measurement (eq. 8-9).
//! - **χ² gate**: `S = Nᵀ H_x P H_xᵀ N + I` is formed as `Qᵀ A Q` with
//!   `A = H_x P H_xᵀ` built from the 2×6 pose blocks (each observation
//!   touches one pose) and the 6×6 blocks of the involved poses' marginal —
//!   far cheaper than the dense product with the projected Jacobian; the
//!   track passes when `rᵀ S⁻¹ r ≤ chi2_multiplier · χ²_m(p)`.

use nalgebra::{DMatrix, Matrix3, Matrix6, SMatrix, Vector2, Vector3};

use crate::calibration::{CalibVar, CalibrationLayout};
use crate::camera::CameraModel;
use crate::config::TriangulationConfig;
use crate::covariance::{ColumnMemo, Covariance, POSE_DIM, StateVar};
use crate::loop_closure::LoopAssociation;
use crate::report::TrackResult;
use crate::report::{EstimatorStats, LoopObsResult};
use crate::stacking::MeasurementStack;
use crate::tracks::Track;
use crate::triangulation::{BearingObs, PixelTerms, TriangulationError, triangulate_with};
use crate::true_poses::{TruePoses, linearization_pose};
use crate::update::{
    CalibrationRows, CalibrationTerms, Chi2Table, ImageMotion, LinearizedObs, apply_reflection,
    cholesky_mahalanobis, constrain_to_nullspace, householder_step, linearize_at,
    linearize_calibration, predict_pixel,
};
use crate::window::{PoseRef, PoseState, Window};

/// Columns of the feature Jacobian `H_f`.
pub(crate) const FEAT_COLS: usize = 3;

/// What one image's update did, for its [`crate::FrameReport`].
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct UpdateSummary {
    /// Tracks accepted.
    pub features: usize,
    /// Tracks rejected by the χ² gate.
    pub chi2_rejected: usize,
    /// Rows of the compressed update.
    pub rows: usize,
    /// Keyframe observations in accepted tracks.
    pub loop_obs: usize,
}

/// Buffers reused by every track (cleared, never shrunk).
#[derive(Default)]
pub(crate) struct FeatureScratch {
    /// `(pose, camera, raw pixel, normalized point)` of each observation used.
    obs: Vec<(PoseRef, usize, Vector2<f64>, Vector2<f64>)>,
    bearings: Vec<BearingObs>,
    /// `(camera, raw pixel)` behind each of `bearings`.
    pixels: Vec<(usize, Vector2<f64>)>,
    /// The distinct pose variables, in first-seen order, then the
    /// calibration blocks the track touches (layout order).
    vars: Vec<StateVar>,
    /// `(index into vars, linearized observation)`.
    lin: Vec<(usize, LinearizedObs)>,
    /// Per observation (parallel to `lin`), its calibration Jacobians; empty
    /// without online calibration.
    calib_rows: Vec<CalibrationRows>,
    /// Column of each of `vars` in `H_x` (prefix sums of their dims).
    var_cols: Vec<usize>,
    /// `F = [H_f | H_x | r]`, column-major, leading dimension `2n`.
    feat: Vec<f64>,
    /// The three Householder reflectors.
    refl: Vec<f64>,
    pblk: Vec<Matrix6<f64>>,
    t: Vec<SMatrix<f64, POSE_DIM, 2>>,
    a: Vec<f64>,
    at: Vec<f64>,
    rv: Vec<f64>,
}

/// What the filter holds that one track's update reads.
pub(crate) struct FeatureUpdater<'a> {
    /// The means.
    pub window: &'a Window,
    /// Camera models (the calibration means).
    pub cameras: &'a [CameraModel],
    /// The calibration blocks the filter estimates (empty: none).
    pub calibration: &'a CalibrationLayout,
    /// The covariance (for the χ² gate's marginal).
    pub cov: &'a Covariance,
    /// The keyframes' `P_AS` columns behind the gates' pose blocks, each
    /// evaluated once for all the tracks of this updater (a memo of
    /// [`Self::cov`]).
    pub columns: ColumnMemo<'a>,
    /// Triangulation settings.
    pub tcfg: &'a TriangulationConfig,
    /// First-estimate Jacobians.
    pub fej: bool,
    /// Under FEJ, whether the measurement Jacobians are the current
    /// estimates' constrained to the first-estimate nullspace
    /// ([`crate::MeasurementJacobians::ObservabilityConstrained`]).
    pub constrained: bool,
    /// World gravity (the yaw direction of that nullspace).
    pub gravity: Vector3<f64>,
    /// Whether this variant keeps keyframes (and so loop observations).
    pub uses_keyframes: bool,
    /// `loop_closure.max_pixel_residual`.
    pub max_loop_px: f64,
    /// `chi2_multiplier`.
    pub chi2_multiplier: f64,
    /// When set, the Jacobians are at these true poses
    /// ([`crate::true_poses`]), whatever `fej` and `constrained` say.
    pub true_poses: Option<&'a dyn TruePoses>,
    /// With `true_poses`, the cameras its Jacobians use when the true
    /// calibration of the estimated blocks is known
    /// ([`crate::true_poses::true_cameras`]); `None`: [`Self::cameras`].
    pub true_cameras: Option<&'a [CameraModel]>,
}

/// What became of a track's keyframe observation before linearization.
enum KeyframeObs {
    /// None to use (no observation, no keyframes in this variant, or a
    /// keyframe this filter does not hold).
    Absent,
    /// Dropped: its pixel is too far from the window's point, or the point
    /// does not re-triangulate with it.
    Gated,
    /// Added to the track's observations; the re-triangulated point.
    Attached(Vector3<f64>),
}

impl FeatureUpdater<'_> {
    /// Run the per-feature update for `track` (see the module docs); an
    /// accepted track is pushed onto `stack`. Returns what became of it and
    /// how many of its observations it was evaluated with.
    #[allow(clippy::too_many_arguments)]
    pub fn process(
        &mut self,
        id: u64,
        track: &Track,
        sc: &mut FeatureScratch,
        chi2: &mut Chi2Table,
        loops: &mut LoopAssociation,
        stack: &mut MeasurementStack,
        stats: &mut EstimatorStats,
        summary: &mut UpdateSummary,
    ) -> (TrackResult, usize) {
        // Recorded as NotUsed now, refined below when it reaches a gate.
        let slot = track
            .loop_obs
            .filter(|_| self.uses_keyframes)
            .map(|lo| loops.record(id, &lo));
        if !self.gather(track, sc) {
            return (TrackResult::NotUsed, track.obs.len());
        }
        let not_used = (TrackResult::NotUsed, sc.obs.len());
        let Ok(p_f) = self.triangulate(sc) else {
            stats.triangulation_failed += 1;
            return not_used;
        };
        let (p_f, has_loop) = match self.attach_keyframe_obs(track, &p_f, sc) {
            KeyframeObs::Absent => (p_f, false),
            KeyframeObs::Gated => {
                stats.keyframe_obs_rejected += 1;
                loops.set_result(slot, LoopObsResult::PixelGate);
                (p_f, false)
            }
            KeyframeObs::Attached(p2) => (p2, true),
        };
        if !self.linearize(&p_f, sc) {
            stats.triangulation_failed += 1;
            return not_used;
        }
        // The involved poses' covariance blocks, once per track (depth gate and χ² gate).
        self.columns
            .pose_blocks(&sc.vars[..num_pose_vars(&sc.vars)], &mut sc.pblk);
        if let Some(max_ratio) = self.tcfg.max_depth_sigma_ratio
            && !self.depth_known_to(&p_f, max_ratio, sc)
        {
            stats.depth_uncertain += 1;
            if has_loop {
                loops.set_result(slot, LoopObsResult::Chi2);
            }
            return not_used;
        }
        let taus = project_nullspace(sc);
        let rows = 2 * sc.obs.len();
        if rows == FEAT_COLS {
            return not_used;
        }
        let thr = self.chi2_multiplier * chi2.quantile(rows - FEAT_COLS);
        let calib_cov = (!sc.calib_rows.is_empty()).then(|| self.cov.marginal(&sc.vars));
        match projected_chi2_with(sc, &taus, calib_cov.as_ref()) {
            Some(d) if d.is_finite() && d <= thr => {
                summary.features += 1;
                if has_loop {
                    summary.loop_obs += 1;
                    loops.set_result(slot, LoopObsResult::Used);
                }
                let cols = FEAT_COLS + hx_cols(&sc.vars) + 1;
                stack.push(&sc.vars, &sc.feat, rows, FEAT_COLS, cols);
                (TrackResult::Used, sc.obs.len())
            }
            _ => {
                summary.chi2_rejected += 1;
                stats.chi2_rejected += 1;
                if has_loop {
                    loops.set_result(slot, LoopObsResult::Chi2);
                }
                (TrackResult::Chi2, sc.obs.len())
            }
        }
    }

    /// The track's observations on clones still in the window and their
    /// bearings; false when fewer than two.
    fn gather(&self, track: &Track, sc: &mut FeatureScratch) -> bool {
        sc.obs.clear();
        for o in &track.obs {
            if let Some(i) = self.window.clone_index(o.clone_seq) {
                sc.obs.push((PoseRef::Clone(i), o.cam, o.uv, o.xn));
            }
        }
        if sc.obs.len() < 2 {
            return false;
        }
        if self.intrinsics_estimated() {
            // The stored points were undistorted with the intrinsics of
            // their image; use the current estimate.
            let cams = self.cameras;
            sc.obs
                .retain_mut(|(_, c, uv, xn)| match cams[*c].undistort(uv) {
                    Ok(x) => {
                        *xn = x;
                        true
                    }
                    Err(_) => false,
                });
            if sc.obs.len() < 2 {
                return false;
            }
        }
        sc.bearings.clear();
        sc.pixels.clear();
        for (r, c, uv, xn) in &sc.obs {
            sc.bearings
                .push(self.window.bearing(*r, &self.cameras[*c], *xn));
            sc.pixels.push((*c, *uv));
        }
        true
    }

    /// The point of `sc.bearings` (refined on `sc.pixels` when
    /// `triangulation.pixel_gauss_newton_iterations` asks for it).
    fn triangulate(&self, sc: &FeatureScratch) -> Result<Vector3<f64>, TriangulationError> {
        let pixels = PixelTerms {
            cameras: self.cameras,
            obs: &sc.pixels,
        };
        triangulate_with(&sc.bearings, Some(pixels), self.tcfg)
    }

    /// Whether any camera's intrinsics are estimated online.
    fn intrinsics_estimated(&self) -> bool {
        self.calibration
            .blocks()
            .iter()
            .any(|(v, _)| matches!(v, CalibVar::Intrinsics(_)))
    }

    /// Add the track's keyframe observation when it passes the pixel gate
    /// against `p_f` (the window's point) and re-triangulates with it.
    fn attach_keyframe_obs(
        &self,
        track: &Track,
        p_f: &Vector3<f64>,
        sc: &mut FeatureScratch,
    ) -> KeyframeObs {
        let Some(lo) = track.loop_obs.filter(|_| self.uses_keyframes) else {
            return KeyframeObs::Absent;
        };
        let Some(kf) = self.window.keyframe(lo.keyframe) else {
            return KeyframeObs::Absent;
        };
        let cam0 = &self.cameras[0];
        let ok = predict_pixel(cam0, &kf.rot_matrix(), &kf.p, p_f)
            .is_some_and(|uv| (uv - lo.uv).norm() <= self.max_loop_px);
        if !ok {
            return KeyframeObs::Gated;
        }
        let r = PoseRef::Keyframe(lo.keyframe);
        let xn = if self.intrinsics_estimated() {
            match cam0.undistort(&lo.uv) {
                Ok(x) => x,
                Err(_) => return KeyframeObs::Gated,
            }
        } else {
            lo.xn
        };
        sc.bearings.push(self.window.bearing(r, cam0, xn));
        sc.pixels.push((0, lo.uv));
        match self.triangulate(sc) {
            Ok(p2) => {
                sc.obs.push((r, 0, lo.uv, xn));
                KeyframeObs::Attached(p2)
            }
            Err(_) => KeyframeObs::Gated,
        }
    }

    /// Linearize every observation at `p_f` into `sc.vars` / `sc.lin`; false
    /// when one fails or the RMS reprojection is too large.
    fn linearize(&self, p_f: &Vector3<f64>, sc: &mut FeatureScratch) -> bool {
        sc.vars.clear();
        for (r, _, _, _) in &sc.obs {
            let v = r.var();
            if !sc.vars.contains(&v) {
                sc.vars.push(v);
            }
        }
        for (var, _) in self.calibration.blocks() {
            let touched = match var {
                // The IMU blocks reach a measurement only through the poses.
                CalibVar::ImuIntrinsics | CalibVar::GSensitivity => false,
                CalibVar::TimeOffset => true,
                CalibVar::Extrinsics(i) | CalibVar::Intrinsics(i) => {
                    sc.obs.iter().any(|o| o.1 == *i)
                }
            };
            if touched {
                sc.vars.push(StateVar::Calib(*var));
            }
        }
        let n = sc.obs.len();
        sc.lin.clear();
        sc.calib_rows.clear();
        let mut sq_px = 0.0;
        for (pr, cam, uv, _) in &sc.obs {
            let ps = self.window.pose(*pr);
            let rot = ps.rot_matrix();
            let (rl, pl) = match self.true_poses {
                Some(truth) => linearization_pose(truth, ps.t_ns),
                None if self.fej && !self.constrained => (ps.rot_fej, ps.p_fej),
                None => (rot, ps.p),
            };
            let camera = &self.cameras[*cam];
            let camera_lin = self.true_cameras.map_or(camera, |c| &c[*cam]);
            // The residual at the estimates; the Jacobians at the
            // linearization pose and camera (`crate::update::linearize`).
            let lin = predict_pixel(camera, &rot, &ps.p, p_f).and_then(|pred| {
                linearize_at(
                    camera_lin,
                    camera.pixel_noise_px,
                    &(uv - pred),
                    &rl,
                    &pl,
                    p_f,
                )
            });
            let Some(mut lin) = lin else {
                return false;
            };
            if self.true_poses.is_none()
                && self.fej
                && self.constrained
                && !constrain_to_nullspace(&mut lin, &ps.rot_fej, &ps.p_fej, p_f, &self.gravity)
            {
                return false;
            }
            if !self.calibration.is_empty() {
                let terms = self.calibration_terms(*cam, ps);
                let Some(rows) = linearize_calibration(camera_lin, &rl, &pl, p_f, &terms) else {
                    return false;
                };
                lin.residual += rows.residual_shift;
                sc.calib_rows.push(rows);
            }
            let v = pr.var();
            let vi = sc.vars.iter().position(|x| *x == v).expect("var listed");
            sq_px += (lin.residual * camera.pixel_noise_px).norm_squared();
            sc.lin.push((vi, lin));
        }
        (sq_px / n as f64).sqrt() <= self.tcfg.max_rms_reprojection_px
    }

    /// Which calibration blocks an observation of camera `cam` from pose
    /// `ps` has (those the filter estimates), with the pose's motion for the
    /// time offset.
    fn calibration_terms(&self, cam: usize, ps: &PoseState) -> CalibrationTerms {
        let l = self.calibration;
        CalibrationTerms {
            extrinsics: l.contains(CalibVar::Extrinsics(cam)),
            intrinsics: l.contains(CalibVar::Intrinsics(cam)),
            time_offset: l.contains(CalibVar::TimeOffset).then_some(ImageMotion {
                omega_imu: ps.omega_imu,
                v_world: ps.v_world,
                td_shift_s: self.window.calib.time_offset_s - ps.time_offset_s,
            }),
        }
    }

    /// Whether the point `p_f` is known to `max_ratio` of its depth from the
    /// anchor camera, counting the pixel noise and the involved poses'
    /// covariance: with whitened Jacobians `M = H_fᵀ H_f` and `G = M⁻¹ H_fᵀ`,
    /// the least-squares point has covariance `M⁻¹ + G H_x P H_xᵀ Gᵀ` (the
    /// pose blocks are `sc.pblk`); its variance along the anchor's line of
    /// sight is the depth's.
    fn depth_known_to(&self, p_f: &Vector3<f64>, max_ratio: f64, sc: &mut FeatureScratch) -> bool {
        let mut m = Matrix3::zeros();
        for (_, lin) in &sc.lin {
            m += lin.h_feat.transpose() * lin.h_feat;
        }
        let Some(m_inv) = m.try_inverse() else {
            return false;
        };
        // G_s H_pose,s per observation: 3×6, grouped by pose variable (the
        // calibration's share of the uncertainty is not counted).
        let k = num_pose_vars(&sc.vars);
        let mut gh = vec![SMatrix::<f64, 3, POSE_DIM>::zeros(); k];
        for (v, lin) in &sc.lin {
            gh[*v] += m_inv * lin.h_feat.transpose() * lin.h_pose;
        }
        let mut cov = m_inv;
        for a in 0..k {
            for b in 0..k {
                cov += gh[a] * sc.pblk[a * k + b] * gh[b].transpose();
            }
        }
        let anchor = sc.bearings[0].p_cam_in_world;
        let ray = p_f - anchor;
        let depth = ray.norm();
        let Some(u) = ray.try_normalize(1e-12) else {
            return false;
        };
        let var = (u.transpose() * cov * u)[(0, 0)];
        var.is_finite() && var >= 0.0 && var.sqrt() <= max_ratio * depth
    }
}

/// How many of `vars` are poses (they lead; calibration blocks follow).
pub(crate) fn num_pose_vars(vars: &[StateVar]) -> usize {
    vars.iter()
        .take_while(|v| matches!(v, StateVar::Clone(_) | StateVar::Keyframe(_)))
        .count()
}

/// Columns of `H_x` over `vars`.
pub(crate) fn hx_cols(vars: &[StateVar]) -> usize {
    vars.iter().map(|v| v.dim()).sum()
}

/// Call `put(row, column, value)` for every entry of observation `o`'s
/// calibration Jacobian (`row` ∈ {0, 1} within the observation, `column` in
/// `H_x`); nothing without online calibration.
fn for_calibration_entries(sc: &FeatureScratch, o: usize, mut put: impl FnMut(usize, usize, f64)) {
    let Some(cr) = sc.calib_rows.get(o) else {
        return;
    };
    let cam = sc.obs[o].1;
    let col = |v: CalibVar| {
        sc.vars
            .iter()
            .position(|x| *x == StateVar::Calib(v))
            .map(|i| sc.var_cols[i])
    };
    if let (Some(h), Some(c0)) = (&cr.h_extrinsics, col(CalibVar::Extrinsics(cam))) {
        for (c, r) in (0..h.ncols()).flat_map(|c| [(c, 0), (c, 1)]) {
            put(r, c0 + c, h[(r, c)]);
        }
    }
    if let (Some(h), Some(c0)) = (&cr.h_intrinsics, col(CalibVar::Intrinsics(cam))) {
        for (c, r) in (0..h.ncols()).flat_map(|c| [(c, 0), (c, 1)]) {
            put(r, c0 + c, h[(r, c)]);
        }
    }
    if let (Some(h), Some(c0)) = (&cr.h_time_offset, col(CalibVar::TimeOffset)) {
        put(0, c0, h[0]);
        put(1, c0, h[1]);
    }
}

/// Add the calibration's share of `A = H_x P H_xᵀ` to `sc.a` (column-major,
/// `rows × rows`): with `H_c` the calibration columns, `P_pc`, `P_cc` the
/// pose-calibration and calibration blocks of the track's marginal `pm`
/// (over `sc.vars`) and `Y = H_p P_pc`, it is `Y H_cᵀ + H_c Yᵀ + H_c P_cc H_cᵀ
/// = W H_cᵀ + H_c Wᵀ` with `W = Y + ½ H_c P_cc`.
fn add_calibration_share(sc: &mut FeatureScratch, pm: &DMatrix<f64>) {
    let rows = 2 * sc.lin.len();
    let c0 = POSE_DIM * num_pose_vars(&sc.vars);
    let cd = hx_cols(&sc.vars) - c0;
    if cd == 0 {
        return;
    }
    let mut hc = DMatrix::<f64>::zeros(rows, cd);
    for o in 0..sc.lin.len() {
        for_calibration_entries(sc, o, |r, c, v| hc[(2 * o + r, c - c0)] = v);
    }
    let mut y = DMatrix::<f64>::zeros(rows, cd);
    for (o, (vi, lin)) in sc.lin.iter().enumerate() {
        let p_pc = pm.view((POSE_DIM * vi, c0), (POSE_DIM, cd));
        y.rows_mut(2 * o, 2).copy_from(&(lin.h_pose * p_pc));
    }
    let w = y + &hc * pm.view((c0, c0), (cd, cd)) * 0.5;
    let extra = &w * hc.transpose();
    for j in 0..rows {
        for i in 0..rows {
            sc.a[j * rows + i] += extra[(i, j)] + extra[(j, i)];
        }
    }
}

/// The χ² gate's `rᵀ S⁻¹ r` with `S = Qᵀ (H_x P H_xᵀ) Q + I` restricted to
/// rows `3..`, from the linearized observations (`sc.lin`), the projected
/// residual (`sc.feat`), the reflections of [`project_nullspace`] and the
/// 6×6 blocks of the involved poses' covariance (`sc.pblk`, `k × k`,
/// row-major). `None` when `S` is not numerically positive definite.
#[cfg(test)]
pub(crate) fn projected_chi2(sc: &mut FeatureScratch, taus: &[f64; FEAT_COLS]) -> Option<f64> {
    projected_chi2_with(sc, taus, None)
}

/// `projected_chi2` for a track that may touch calibration blocks: `pm`
/// is then the marginal covariance of all of `sc.vars` (poses first), whose
/// calibration share [`add_calibration_share`] adds to `H_x P H_xᵀ`.
pub(crate) fn projected_chi2_with(
    sc: &mut FeatureScratch,
    taus: &[f64; FEAT_COLS],
    pm: Option<&DMatrix<f64>>,
) -> Option<f64> {
    let n = sc.obs.len();
    let rows = 2 * n;
    let k = num_pose_vars(&sc.vars);
    // T = P H_xᵀ, as 6×2 blocks (var a, observation s).
    sc.t.clear();
    for a in 0..k {
        for (vs, lin) in &sc.lin {
            sc.t.push(sc.pblk[a * k + vs] * lin.h_pose.transpose());
        }
    }
    sc.a.clear();
    sc.a.resize(rows * rows, 0.0);
    for (r, (vr, lr)) in sc.lin.iter().enumerate() {
        for s in 0..n {
            let blk = lr.h_pose * sc.t[vr * n + s];
            for (i, j) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                sc.a[(2 * s + j) * rows + 2 * r + i] = blk[(i, j)];
            }
        }
    }
    if let Some(pm) = pm {
        add_calibration_share(sc, pm);
    }
    reflect_all(&mut sc.a, &sc.refl, rows, taus);
    // (Qᵀ A)ᵀ = Aᵀ Q = A Q; reflect again from the left.
    sc.at.clear();
    sc.at.resize(rows * rows, 0.0);
    for c in 0..rows {
        for r in 0..rows {
            sc.at[r * rows + c] = sc.a[c * rows + r];
        }
    }
    reflect_all(&mut sc.at, &sc.refl, rows, taus);
    for i in FEAT_COLS..rows {
        sc.at[i * rows + i] += 1.0;
    }
    let rcol = FEAT_COLS + hx_cols(&sc.vars);
    sc.rv.clear();
    sc.rv
        .extend_from_slice(&sc.feat[rcol * rows + FEAT_COLS..rcol * rows + rows]);
    cholesky_mahalanobis(
        &mut sc.at[FEAT_COLS * rows + FEAT_COLS..],
        rows,
        rows - FEAT_COLS,
        &mut sc.rv,
    )
}

/// Fill `F = [H_f | H_x | r]` from `sc.lin` and zero `H_f` below its
/// triangle with three Householder reflections (kept in `sc.refl`); returns
/// their `τ`.
pub(crate) fn project_nullspace(sc: &mut FeatureScratch) -> [f64; FEAT_COLS] {
    let rows = 2 * sc.lin.len();
    let cols = FEAT_COLS + hx_cols(&sc.vars) + 1;
    let rcol = cols - 1;
    sc.var_cols.clear();
    let mut c = 0;
    for v in &sc.vars {
        sc.var_cols.push(c);
        c += v.dim();
    }
    sc.feat.clear();
    sc.feat.resize(rows * cols, 0.0);
    for (o, (vi, lin)) in sc.lin.iter().enumerate() {
        for rr in 0..2 {
            let row = 2 * o + rr;
            for c in 0..FEAT_COLS {
                sc.feat[c * rows + row] = lin.h_feat[(rr, c)];
            }
            for c in 0..POSE_DIM {
                sc.feat[(FEAT_COLS + POSE_DIM * vi + c) * rows + row] = lin.h_pose[(rr, c)];
            }
            sc.feat[rcol * rows + row] = lin.residual[rr];
        }
    }
    let mut feat = std::mem::take(&mut sc.feat);
    for o in 0..sc.calib_rows.len() {
        for_calibration_entries(sc, o, |r, c, v| {
            feat[(FEAT_COLS + c) * rows + 2 * o + r] = v;
        });
    }
    sc.feat = feat;
    sc.refl.clear();
    sc.refl.resize(FEAT_COLS * rows, 0.0);
    let mut taus = [0.0; FEAT_COLS];
    for (j, tau) in taus.iter_mut().enumerate() {
        *tau = householder_step(
            &mut sc.feat,
            rows,
            cols,
            j,
            rows,
            &mut sc.refl[j * rows..(j + 1) * rows],
        );
    }
    taus
}

/// Apply the three reflections from the left to the `rows × rows` buffer `a`.
fn reflect_all(a: &mut [f64], refl: &[f64], rows: usize, taus: &[f64; FEAT_COLS]) {
    for (j, tau) in taus.iter().enumerate() {
        apply_reflection(
            a,
            rows,
            rows,
            j,
            &refl[j * rows..(j + 1) * rows][..rows - j],
            *tau,
        );
    }
}

#[cfg(test)]
mod tests;
