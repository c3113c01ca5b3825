//! The per-feature hot path against dense references: the in-place
//! Householder nullspace projection ([`project_nullspace`]) and the χ² gate
//! ([`projected_chi2`]) the pipeline runs, on random tracks and on pose
//! covariances with condition numbers up to 1e12.

use nalgebra::{DMatrix, DVector, Matrix2x3, SMatrix, Vector2};
use proptest::prelude::*;

use super::*;
use crate::test_support::{Gen, close, dense_mahalanobis, left_nullspace};
use crate::update::Mat2x6;

/// A random track: `n` observations over `k` pose variables, a pose
/// covariance `P` (6k × 6k) with condition number `cond`.
struct Problem {
    sc: FeatureScratch,
    h_f: DMatrix<f64>,
    h_x: DMatrix<f64>,
    r: DVector<f64>,
    p: DMatrix<f64>,
}

fn problem(seed: u64, n: usize, k: usize, cond: f64) -> Problem {
    let mut g = Gen::new(seed);
    let k = k.min(n);
    let mut sc = FeatureScratch {
        vars: (0..k).map(StateVar::Clone).collect(),
        ..FeatureScratch::default()
    };
    let rows = 2 * n;
    let mut h_f = DMatrix::zeros(rows, 3);
    let mut h_x = DMatrix::zeros(rows, POSE_DIM * k);
    let mut r = DVector::zeros(rows);
    for o in 0..n {
        // Every variable is used at least once.
        let vi = if o < k { o } else { g.below(0, k) };
        let lin = LinearizedObs {
            residual: Vector2::new(g.normal(), g.normal()),
            h_pose: Mat2x6::from_fn(|_, _| g.normal()),
            h_feat: Matrix2x3::from_fn(|_, _| g.normal()),
        };
        h_f.view_mut((2 * o, 0), (2, 3)).copy_from(&lin.h_feat);
        h_x.view_mut((2 * o, POSE_DIM * vi), (2, POSE_DIM))
            .copy_from(&lin.h_pose);
        r.rows_mut(2 * o, 2).copy_from(&lin.residual);
        sc.obs
            .push((PoseRef::Clone(vi), 0, Vector2::zeros(), Vector2::zeros()));
        sc.lin.push((vi, lin));
    }
    let p = g.spd_with_condition(POSE_DIM * k, 1e4 / cond, 1e4);
    for a in 0..k {
        for b in 0..k {
            sc.pblk.push(SMatrix::from_fn(|i, j| {
                p[(POSE_DIM * a + i, POSE_DIM * b + j)]
            }));
        }
    }
    Problem { sc, h_f, h_x, r, p }
}

/// The projected `[H_x | r]` (rows `3..` of `F` after the reflections).
fn projected(sc: &FeatureScratch) -> (DMatrix<f64>, DVector<f64>) {
    let rows = 2 * sc.lin.len();
    let q = POSE_DIM * sc.vars.len();
    let col = |c: usize| &sc.feat[c * rows + FEAT_COLS..c * rows + rows];
    let h = DMatrix::from_fn(rows - FEAT_COLS, q, |i, j| col(FEAT_COLS + j)[i]);
    let r = DVector::from_column_slice(col(FEAT_COLS + q));
    (h, r)
}

/// `Qᵀ` zeroes `H_f` below a triangle `R` with `RᵀR = H_fᵀH_f`, and the
/// projected rows are `Nᵀ[H_x | r]` for an orthonormal basis `N` of the left
/// nullspace: `(NᵀH_x)ᵀ(NᵀH_x) = H_xᵀ N Nᵀ H_x` and the same for `r`
/// (basis-independent invariants). Both the Householder path and the SVD
/// reference are backward stable, so their nullspace projectors agree to
/// `O(ε·κ(H_f))`: the tolerance of the projected products scales with the
/// drawn `H_f`'s condition number (a random 4×3 `H_f` can be nearly rank 2).
fn check_projection(seed: u64, n: usize, k: usize) -> Result<(), TestCaseError> {
    let mut pb = problem(seed, n, k, 1e8);
    project_nullspace(&mut pb.sc);
    let rows = 2 * n;
    let tri = DMatrix::from_fn(rows, 3, |i, j| pb.sc.feat[j * rows + i]);
    for j in 0..3 {
        for i in j + 1..rows {
            prop_assert_eq!(tri[(i, j)], 0.0);
        }
    }
    let r3 = tri.rows(0, 3).into_owned();
    prop_assert!(close(
        &(r3.transpose() * &r3),
        &(pb.h_f.transpose() * &pb.h_f),
        1e-12
    ));
    let nb = left_nullspace(&pb.h_f);
    prop_assert_eq!(nb.ncols(), rows - 3);
    let sv = pb.h_f.singular_values();
    let kappa = sv.max() / sv.min();
    let tol = 1e-11_f64.max(100.0 * f64::EPSILON * kappa);
    let (hp, rp) = projected(&pb.sc);
    let (hn, rn) = (nb.transpose() * &pb.h_x, nb.transpose() * &pb.r);
    prop_assert!(
        close(&(hp.transpose() * &hp), &(hn.transpose() * &hn), tol),
        "κ(H_f) = {kappa:e}"
    );
    prop_assert!(
        close(&(hp.transpose() * &rp), &(hn.transpose() * &rn), tol),
        "κ(H_f) = {kappa:e}"
    );
    prop_assert!((rp.norm_squared() - rn.norm_squared()).abs() < tol * (1.0 + rn.norm_squared()));
    Ok(())
}

/// The case a CI run drew (seed 4280979756689393401, n = 2, k = 2), kept.
#[test]
fn projection_of_a_nearly_rank_deficient_feature_jacobian() {
    check_projection(4_280_979_756_689_393_401, 2, 2).unwrap();
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// See [`check_projection`].
    #[test]
    fn householder_projection_is_the_nullspace_projection(
        seed in any::<u64>(), n in 2usize..12, k in 1usize..5,
    ) {
        check_projection(seed, n, k)?;
    }

    /// The gate's `rᵀ S⁻¹ r` equals the dense `(Nᵀr)ᵀ (Nᵀ H_x P H_xᵀ N + I)⁻¹ (Nᵀr)`
    /// for pose covariances with condition numbers 1e4 to 1e12.
    #[test]
    fn chi2_gate_matches_dense_reference(
        seed in any::<u64>(), n in 2usize..12, k in 1usize..5, log_cond in 4.0f64..12.0,
    ) {
        let mut pb = problem(seed, n, k, 10f64.powf(log_cond));
        let taus = project_nullspace(&mut pb.sc);
        let chi2 = projected_chi2(&mut pb.sc, &taus).expect("S ≥ I is positive definite");
        let nb = left_nullspace(&pb.h_f);
        let hn = nb.transpose() * &pb.h_x;
        let s = &hn * &pb.p * hn.transpose() + DMatrix::<f64>::identity(nb.ncols(), nb.ncols());
        let reference = dense_mahalanobis(&s, &(nb.transpose() * &pb.r)).unwrap();
        prop_assert!(
            (chi2 - reference).abs() <= 1e-9 * (1.0 + reference),
            "pipeline {chi2} vs dense {reference}"
        );
    }
}

/// Negative control: a covariance that is not positive semi-definite
/// (a negative eigenvalue large enough to make `S` indefinite) is refused
/// by the gate instead of giving a χ² value.
#[test]
fn chi2_gate_refuses_an_indefinite_innovation() {
    let mut pb = problem(7, 6, 2, 1e2);
    for blk in &mut pb.sc.pblk {
        *blk *= -1e6;
    }
    let taus = project_nullspace(&mut pb.sc);
    assert_eq!(projected_chi2(&mut pb.sc, &taus), None);
}

/// A random track over `k` poses whose observations (all of camera 0) also
/// touch the time offset and camera 0's extrinsics and intrinsics, with a
/// joint covariance over poses and calibration of condition `cond`.
fn problem_with_calibration(seed: u64, n: usize, k: usize, cond: f64) -> (Problem, DMatrix<f64>) {
    use crate::calibration::CalibVar;
    let mut pb = problem(seed, n, k, cond);
    let mut g = Gen::new(seed ^ 0xCA11B);
    let k = pb.sc.vars.len();
    let calib = [
        CalibVar::TimeOffset,
        CalibVar::Extrinsics(0),
        CalibVar::Intrinsics(0),
    ];
    pb.sc.vars.extend(calib.iter().map(|c| StateVar::Calib(*c)));
    let c0 = POSE_DIM * k;
    let q = c0 + 15;
    let rows = 2 * n;
    let mut h_x = DMatrix::zeros(rows, q);
    h_x.columns_mut(0, c0).copy_from(&pb.h_x);
    for o in 0..n {
        let cr = CalibrationRows {
            h_extrinsics: Some(SMatrix::from_fn(|_, _| g.normal())),
            h_intrinsics: Some(SMatrix::from_fn(|_, _| 0.1 * g.normal())),
            h_time_offset: Some(Vector2::new(g.normal(), g.normal()) * 30.0),
            residual_shift: Vector2::zeros(),
        };
        // Layout of the track's calibration columns: t_d, extrinsics, intrinsics.
        h_x.view_mut((2 * o, c0), (2, 1))
            .copy_from(&cr.h_time_offset.unwrap());
        h_x.view_mut((2 * o, c0 + 1), (2, 6))
            .copy_from(&cr.h_extrinsics.unwrap());
        h_x.view_mut((2 * o, c0 + 7), (2, 8))
            .copy_from(&cr.h_intrinsics.unwrap());
        pb.sc.calib_rows.push(cr);
    }
    // A joint covariance whose pose part is the problem's.
    let mut p = g.spd_with_condition(q, 1e4 / cond, 1e4);
    p.view_mut((0, 0), (c0, c0)).copy_from(&pb.p);
    let p = {
        // Keep it SPD: the pose block replaced, so add to the diagonal what it takes.
        let min = p.clone().symmetric_eigen().eigenvalues.min();
        if min <= 0.0 {
            p + DMatrix::identity(q, q) * (1e-3 - min)
        } else {
            p
        }
    };
    pb.sc.pblk.clear();
    for a in 0..k {
        for b in 0..k {
            pb.sc.pblk.push(SMatrix::from_fn(|i, j| {
                p[(POSE_DIM * a + i, POSE_DIM * b + j)]
            }));
        }
    }
    pb.h_x = h_x;
    pb.p = p.clone();
    (pb, p)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(100))]

    /// With calibration blocks: the projected `[H_x | r]` (calibration
    /// columns included) is `Nᵀ[H_x | r]`, and the gate's `rᵀ S⁻¹ r` (pose
    /// blocks plus the calibration share) equals the dense reference over
    /// the joint covariance.
    #[test]
    fn chi2_gate_with_calibration_matches_dense_reference(
        seed in any::<u64>(), n in 2usize..10, k in 1usize..4, log_cond in 2.0f64..8.0,
    ) {
        let (mut pb, pm) = problem_with_calibration(seed, n, k, 10f64.powf(log_cond));
        let taus = project_nullspace(&mut pb.sc);
        let nb = left_nullspace(&pb.h_f);
        let rows = 2 * n;
        let q = pb.h_x.ncols();
        let col = |c: usize| &pb.sc.feat[c * rows + FEAT_COLS..c * rows + rows];
        let hp = DMatrix::from_fn(rows - FEAT_COLS, q, |i, j| col(FEAT_COLS + j)[i]);
        let hn = nb.transpose() * &pb.h_x;
        let sv = pb.h_f.singular_values();
        let tol = 1e-9_f64.max(100.0 * f64::EPSILON * sv.max() / sv.min());
        prop_assert!(close(&(hp.transpose() * &hp), &(hn.transpose() * &hn), tol));
        let chi2 = projected_chi2_with(&mut pb.sc, &taus, Some(&pm)).expect("S ≥ I");
        let s = &hn * &pb.p * hn.transpose() + DMatrix::<f64>::identity(nb.ncols(), nb.ncols());
        let reference = dense_mahalanobis(&s, &(nb.transpose() * &pb.r)).unwrap();
        prop_assert!(
            (chi2 - reference).abs() <= 1e-7 * (1.0 + reference),
            "pipeline {chi2} vs dense {reference}"
        );
    }
}

/// Two clones and one keyframe (cloned with another time-offset estimate
/// than the current one) seen by an equidistant camera; the calibration.
fn keyframe_fixture() -> (Window, crate::calibration::CalibrationState) {
    use crate::calibration::CalibrationState;
    use crate::types::{Distortion, ImuState};
    use nalgebra::{UnitQuaternion, Vector3};

    let cam = crate::camera::CameraModel {
        intrinsics: [450.0, 452.0, 320.0, 240.0],
        distortion: Distortion::Equidistant {
            k1: -0.01,
            k2: 0.02,
            k3: -0.004,
            k4: 0.001,
        },
        rot_cam_from_imu: UnitQuaternion::from_euler_angles(0.02, -0.03, 0.01)
            .to_rotation_matrix()
            .into_inner(),
        p_cam_in_imu: Vector3::new(0.05, -0.02, 0.01),
        pixel_noise_px: 1.0,
    };
    let calib = CalibrationState {
        cameras: vec![cam.clone()],
        time_offset_s: 0.003,
        imu: Default::default(),
    };
    let imu = |t: f64, x: f64| ImuState {
        t_ns: (t * 1e9) as i64,
        rot_world_from_imu: UnitQuaternion::from_euler_angles(0.1, -0.05, 0.3 * t),
        p_imu_in_world: Vector3::new(x, 0.2 * t, 1.2),
        v_imu_in_world: Vector3::new(1.0, 0.2, 0.0),
        gyro_bias: Vector3::zeros(),
        accel_bias: Vector3::zeros(),
    };
    let mut window = Window::new(imu(0.0, 0.0), calib.clone());
    let omega = Vector3::new(0.0, 0.1, 0.3);
    window.push_clone(imu(0.0, 0.0), 0, omega);
    let (kf, _) = window.pop_oldest_clone();
    window.push_keyframe(kf);
    // The time-offset estimate moved since the keyframe was cloned.
    window.calib.time_offset_s = 0.005;
    window.push_clone(imu(1.0, 1.0), 1_000_000_000, omega);
    window.push_clone(imu(1.1, 1.1), 1_100_000_000, omega);
    (window, calib)
}

/// The extrinsic and intrinsic rows of `rows` against central differences
/// of the pixel predicted from `(rot, p)` through `CalibrationState::apply`.
fn assert_rows_match_numeric(
    calib: &crate::calibration::CalibrationState,
    rot: &nalgebra::Matrix3<f64>,
    p: &nalgebra::Vector3<f64>,
    p_f: &nalgebra::Vector3<f64>,
    rows: &CalibrationRows,
) {
    use crate::calibration::{CalibVar, CalibrationState};
    use crate::update::predict_pixel;
    let (rot, p, p_f) = (*rot, *p, *p_f);
    let pixel = |s: &CalibrationState| predict_pixel(&s.cameras[0], &rot, &p, &p_f).unwrap();
    for (var, h) in [
        (
            CalibVar::Extrinsics(0),
            DMatrix::from_column_slice(2, 6, rows.h_extrinsics.unwrap().as_slice()),
        ),
        (
            CalibVar::Intrinsics(0),
            DMatrix::from_column_slice(2, 8, rows.h_intrinsics.unwrap().as_slice()),
        ),
    ] {
        for j in 0..var.dim() {
            let eps = 1e-6;
            let mut d = vec![0.0; var.dim()];
            d[j] = eps;
            let mut plus = calib.clone();
            plus.apply(var, &d);
            d[j] = -eps;
            let mut minus = calib.clone();
            minus.apply(var, &d);
            let num = (pixel(&plus) - pixel(&minus)) / (2.0 * eps);
            assert!(
                (num - h.column(j)).norm() < 1e-5 * (1.0 + num.norm()),
                "{var:?} {j}"
            );
        }
    }
}

/// A keyframe observation of a track gets camera 0's calibration blocks,
/// evaluated at the keyframe's first estimate with the keyframe's own
/// motion for the time offset: its rows equal central differences of the
/// predicted pixel through `CalibrationState::apply`, and they land in the
/// columns of the track's calibration variables.
#[test]
fn keyframe_observation_has_its_calibration_blocks() {
    use crate::calibration::{CalibVar, CalibrationLayout, OnlineCalibrationConfig};
    use crate::covariance::{Covariance, KeyframeMode};
    use crate::update::{image_velocity, predict_pixel};
    use nalgebra::{Matrix3, Vector3};

    let (window, calib) = keyframe_fixture();
    let cam = calib.cameras[0].clone();
    let cfg = OnlineCalibrationConfig {
        extrinsics: true,
        time_offset: true,
        intrinsics: true,
        ..Default::default()
    };
    let layout = CalibrationLayout::new(&cfg, 1);
    let cov = Covariance::with_calibration(
        &SMatrix::identity(),
        layout.clone(),
        &layout.prior_variances(&cfg),
        KeyframeMode::Schmidt,
    );
    let tcfg = crate::config::TriangulationConfig::default();
    let updater = fixture_updater(&window, &layout, &cov, &tcfg, false, None);
    let p_f = Vector3::new(1.0, 0.4, 6.0);
    let mut sc = FeatureScratch::default();
    for r in [PoseRef::Clone(0), PoseRef::Clone(1), PoseRef::Keyframe(0)] {
        let ps = window.pose(r);
        let uv = predict_pixel(&cam, &ps.rot_matrix(), &ps.p, &p_f).expect("in front");
        sc.obs.push((r, 0, uv, Vector2::zeros()));
    }
    assert!(updater.linearize(&p_f, &mut sc));
    assert_eq!(
        &sc.vars[3..],
        &[
            StateVar::Calib(CalibVar::TimeOffset),
            StateVar::Calib(CalibVar::Extrinsics(0)),
            StateVar::Calib(CalibVar::Intrinsics(0)),
        ]
    );
    let kf = window.pose(PoseRef::Keyframe(0));
    let rows = sc.calib_rows[2];
    let (rot, p): (Matrix3<f64>, Vector3<f64>) = (kf.rot_fej, kf.p_fej);
    assert_rows_match_numeric(&calib, &rot, &p, &p_f, &rows);
    // Time offset: −ż of the keyframe's own motion; the shift is ż Δ with Δ = 2 ms.
    let zdot = image_velocity(&cam, &rot, &p, &p_f, &kf.omega_imu, &kf.v_world).unwrap();
    assert!((rows.h_time_offset.unwrap() + zdot).norm() < 1e-12);
    assert!((rows.residual_shift - zdot * 0.002).norm() < 1e-12);
    // The keyframe row's entries land in the calibration variables' columns.
    project_nullspace(&mut sc);
    let mut cols = Vec::new();
    for_calibration_entries(&sc, 2, |_, c, _| cols.push(c));
    cols.sort_unstable();
    cols.dedup();
    assert_eq!(cols, (18..33).collect::<Vec<_>>());
}

/// An updater over the fixture's means with FEJ on.
fn fixture_updater<'a>(
    window: &'a Window,
    layout: &'a crate::calibration::CalibrationLayout,
    cov: &'a crate::covariance::Covariance,
    tcfg: &'a crate::config::TriangulationConfig,
    constrained: bool,
    true_poses: Option<&'a dyn crate::true_poses::TruePoses>,
) -> FeatureUpdater<'a> {
    FeatureUpdater {
        window,
        cameras: &window.calib.cameras,
        calibration: layout,
        cov,
        columns: cov.column_memo(Default::default()),
        tcfg,
        fej: true,
        constrained,
        gravity: nalgebra::Vector3::new(0.0, 0.0, -9.81),
        uses_keyframes: true,
        max_loop_px: 10.0,
        chi2_multiplier: 1.0,
        true_poses,
        true_cameras: None,
    }
}

/// The true poses of the ideal filter: each pose of the fixture, moved.
struct MovedPoses(Vec<(i64, nalgebra::UnitQuaternion<f64>, nalgebra::Vector3<f64>)>);

impl crate::true_poses::TruePoses for MovedPoses {
    fn imu_state_at(&self, t_ns: i64) -> crate::types::ImuState {
        let (_, q, p) = self
            .0
            .iter()
            .find(|(t, _, _)| *t == t_ns)
            .expect("a fixture pose");
        crate::types::ImuState {
            t_ns,
            rot_world_from_imu: *q,
            p_imu_in_world: *p,
            v_imu_in_world: nalgebra::Vector3::zeros(),
            gyro_bias: nalgebra::Vector3::zeros(),
            accel_bias: nalgebra::Vector3::zeros(),
        }
    }
}

/// With true poses attached, every observation's Jacobians (clones and
/// keyframe) are `linearize`'s at the true pose and the estimated point,
/// its residual the estimate's; without them the same observations give
/// other Jacobians (the poses differ by 3 cm and 0.6°), so the check can fail.
#[test]
fn true_pose_jacobians_are_evaluated_at_the_true_poses() {
    use crate::covariance::{Covariance, KeyframeMode};
    use crate::update::{linearize, predict_pixel};
    use nalgebra::{UnitQuaternion, Vector3};

    let (window, calib) = keyframe_fixture();
    let cam = calib.cameras[0].clone();
    let layout = crate::calibration::CalibrationLayout::default();
    let cov = Covariance::new(&SMatrix::identity(), KeyframeMode::Schmidt);
    let tcfg = crate::config::TriangulationConfig::default();
    let refs = [PoseRef::Clone(0), PoseRef::Clone(1), PoseRef::Keyframe(0)];
    let moved = MovedPoses(
        refs.iter()
            .map(|r| {
                let ps = window.pose(*r);
                let turn = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.01));
                (
                    ps.t_ns,
                    ps.rot * turn,
                    ps.p + Vector3::new(0.03, -0.01, 0.02),
                )
            })
            .collect(),
    );
    let p_f = Vector3::new(1.0, 0.4, 6.0);
    let noisy = Vector2::new(0.7, -0.4);
    let linearized = |truth: Option<&dyn crate::true_poses::TruePoses>| {
        let mut sc = FeatureScratch::default();
        for r in refs {
            let ps = window.pose(r);
            let uv = predict_pixel(&cam, &ps.rot_matrix(), &ps.p, &p_f).expect("in front") + noisy;
            sc.obs.push((r, 0, uv, Vector2::zeros()));
        }
        let updater = fixture_updater(&window, &layout, &cov, &tcfg, true, truth);
        assert!(updater.linearize(&p_f, &mut sc));
        sc
    };
    let ideal = linearized(Some(&moved));
    let real = linearized(None);
    for (k, r) in refs.iter().enumerate() {
        let ps = window.pose(*r);
        let (_, q, p) = moved.0[k];
        let want = linearize(
            &cam,
            &ideal.obs[k].2,
            &ps.rot_matrix(),
            &ps.p,
            &q.to_rotation_matrix().into_inner(),
            &p,
            &p_f,
        )
        .expect("in front");
        let got = &ideal.lin[k].1;
        assert_eq!(got.h_pose, want.h_pose, "{r:?}");
        assert_eq!(got.h_feat, want.h_feat, "{r:?}");
        assert_eq!(
            got.residual, real.lin[k].1.residual,
            "{r:?}: the residual stays at the estimates"
        );
        assert!(
            (got.h_pose - real.lin[k].1.h_pose).norm() > 1e-3 * got.h_pose.norm(),
            "{r:?}: the estimate's Jacobian must differ"
        );
    }
}

/// The ideal filter's truth with the fixture's own poses and a calibration.
struct TrueRig {
    poses: MovedPoses,
    calibration: crate::types::Calibration,
}

impl crate::true_poses::TruePoses for TrueRig {
    fn imu_state_at(&self, t_ns: i64) -> crate::types::ImuState {
        self.poses.imu_state_at(t_ns)
    }

    fn calibration(&self) -> Option<&crate::types::Calibration> {
        Some(&self.calibration)
    }
}

/// The fixture's poses as the truth, with a calibration 0.6° and 2 cm off
/// in the extrinsics, a few px in the intrinsics, another distortion and
/// another pixel noise (which must not be used) than `est`.
fn true_rig(window: &Window, est: &crate::camera::CameraModel) -> TrueRig {
    use crate::types::{Calibration, CameraCalibration, Distortion, ImuNoise};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

    let poses = MovedPoses(
        [PoseRef::Clone(0), PoseRef::Clone(1), PoseRef::Keyframe(0)]
            .iter()
            .map(|r| {
                let ps = window.pose(*r);
                (ps.t_ns, ps.rot, ps.p)
            })
            .collect(),
    );
    let rot_imu_from_cam = UnitQuaternion::from_matrix(&est.rot_cam_from_imu.transpose())
        * UnitQuaternion::from_euler_angles(0.01, -0.004, 0.006);
    let camera = CameraCalibration {
        width: 640,
        height: 480,
        intrinsics: [455.0, 449.0, 322.0, 237.5],
        distortion: Distortion::Equidistant {
            k1: -0.012,
            k2: 0.019,
            k3: -0.003,
            k4: 0.0015,
        },
        imu_from_cam: Isometry3::from_parts(
            Translation3::from(est.p_cam_in_imu + Vector3::new(0.02, 0.01, -0.015)),
            rot_imu_from_cam,
        ),
        pixel_noise_px: 2.5,
        time_offset_s: 0.0,
    };
    let imu = ImuNoise {
        gyroscope_noise_density: 1e-4,
        gyroscope_random_walk: 1e-5,
        accelerometer_noise_density: 1e-3,
        accelerometer_random_walk: 1e-4,
    };
    TrueRig {
        poses,
        calibration: Calibration {
            imu,
            gravity_mps2: 9.81,
            cameras: vec![camera],
        },
    }
}

fn extrinsics_and_intrinsics() -> crate::calibration::OnlineCalibrationConfig {
    crate::calibration::OnlineCalibrationConfig {
        extrinsics: true,
        intrinsics: true,
        ..Default::default()
    }
}

/// `true_poses::true_cameras` gives the true values of the blocks the filter
/// estimates and keeps the filter's elsewhere and its pixel noise; without
/// an estimated block there is nothing to replace.
#[test]
fn true_cameras_take_the_estimated_blocks_from_the_truth() {
    use crate::calibration::{CalibrationLayout, OnlineCalibrationConfig};
    use crate::true_poses::true_cameras;

    let (window, calib) = keyframe_fixture();
    let est = &calib.cameras[0];
    let truth = true_rig(&window, est);
    let both = CalibrationLayout::new(&extrinsics_and_intrinsics(), 1);
    let cams = true_cameras(&truth, &both, &window.calib.cameras).expect("blocks estimated");
    assert_eq!(cams[0].intrinsics, [455.0, 449.0, 322.0, 237.5]);
    assert_eq!(
        cams[0].pixel_noise_px, est.pixel_noise_px,
        "the filter's noise"
    );
    assert!((cams[0].rot_cam_from_imu - est.rot_cam_from_imu).norm() > 1e-3);
    assert!((cams[0].p_cam_in_imu - est.p_cam_in_imu).norm() > 1e-2);
    let extrinsics_only = CalibrationLayout::new(
        &OnlineCalibrationConfig {
            extrinsics: true,
            ..Default::default()
        },
        1,
    );
    let e = &true_cameras(&truth, &extrinsics_only, &window.calib.cameras).unwrap()[0];
    assert_eq!(e.intrinsics, est.intrinsics);
    assert_eq!(e.distortion, est.distortion);
    assert_eq!(e.rot_cam_from_imu, cams[0].rot_cam_from_imu);
    assert_eq!(e.p_cam_in_imu, cams[0].p_cam_in_imu);
    let none = CalibrationLayout::default();
    assert!(true_cameras(&truth, &none, &window.calib.cameras).is_none());
}

/// With the true cameras attached, every observation's pose, point and
/// calibration Jacobians are those at the true camera (whitened by the
/// filter's pixel noise), its residual stays the estimate's. The negative
/// control: at the estimated calibration the Jacobians differ.
#[test]
fn true_calibration_jacobians_use_the_true_cameras() {
    use crate::calibration::CalibrationLayout;
    use crate::covariance::{Covariance, KeyframeMode};
    use crate::true_poses::true_cameras;
    use crate::update::{CalibrationTerms, linearize_at, linearize_calibration, predict_pixel};
    use nalgebra::Vector3;

    let (window, calib) = keyframe_fixture();
    let est = calib.cameras[0].clone();
    let truth = true_rig(&window, &est);
    let cfg = extrinsics_and_intrinsics();
    let layout = CalibrationLayout::new(&cfg, 1);
    let cams = true_cameras(&truth, &layout, &window.calib.cameras).expect("blocks estimated");
    let prior = layout.prior_variances(&cfg);
    let cov = Covariance::with_calibration(
        &SMatrix::identity(),
        layout.clone(),
        &prior,
        KeyframeMode::Schmidt,
    );
    let tcfg = crate::config::TriangulationConfig::default();
    let refs = [PoseRef::Clone(0), PoseRef::Clone(1), PoseRef::Keyframe(0)];
    let p_f = Vector3::new(1.0, 0.4, 6.0);
    let linearized = |true_cameras: Option<&[crate::camera::CameraModel]>| {
        let mut sc = FeatureScratch::default();
        for r in refs {
            let ps = window.pose(r);
            let uv = predict_pixel(&est, &ps.rot_matrix(), &ps.p, &p_f).expect("in front")
                + Vector2::new(0.7, -0.4);
            sc.obs.push((r, 0, uv, Vector2::zeros()));
        }
        let mut updater = fixture_updater(&window, &layout, &cov, &tcfg, true, Some(&truth));
        updater.true_cameras = true_cameras;
        assert!(updater.linearize(&p_f, &mut sc));
        sc
    };
    let (ideal, at_estimate) = (linearized(Some(&cams)), linearized(None));
    let terms = CalibrationTerms {
        extrinsics: true,
        intrinsics: true,
        time_offset: None,
    };
    for (k, r) in refs.iter().enumerate() {
        let ps = window.pose(*r);
        let (rot, p) = (ps.rot_matrix(), ps.p);
        let innovation = ideal.obs[k].2 - predict_pixel(&est, &rot, &p, &p_f).unwrap();
        let want = linearize_at(&cams[0], 1.0, &innovation, &rot, &p, &p_f).unwrap();
        let (got, real) = (&ideal.lin[k].1, &at_estimate.lin[k].1);
        assert_eq!(
            (got.h_pose, got.h_feat),
            (want.h_pose, want.h_feat),
            "{r:?}"
        );
        let rows = linearize_calibration(&cams[0], &rot, &p, &p_f, &terms).unwrap();
        assert_eq!(ideal.calib_rows[k], rows, "{r:?}");
        assert_eq!(got.residual, real.residual, "{r:?}: the residual stays");
        assert!(
            (got.h_pose - real.h_pose).norm() > 1e-3 * got.h_pose.norm(),
            "{r:?}: the estimated calibration's Jacobian must differ"
        );
        let (hi, hr) = (
            ideal.calib_rows[k].h_intrinsics.unwrap(),
            at_estimate.calib_rows[k].h_intrinsics.unwrap(),
        );
        assert!(
            (hi - hr).norm() > 1e-4 * hi.norm(),
            "{r:?}: intrinsics rows"
        );
    }
}
