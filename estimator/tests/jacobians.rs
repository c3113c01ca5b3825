//! Analytic Jacobians against numerical differentiation, and triangulation.
//! (The update's in-place linear algebra is tested against nalgebra in the
//! estimator's unit tests: `update`, `feature_update` and `stacking`.)

use estimator::camera::CameraModel;
use estimator::config::TriangulationConfig;
use estimator::imu_intrinsics::{IMU_CALIB_DIM, IMU_INTRINSICS_DIM, ImuIntrinsics};
use estimator::propagation::{
    Kinematic, apply_correction, interval_transition, interval_transition_calibrated, rk4_step,
    rk4_step_calibrated, state_error,
};
use estimator::triangulation::{BearingObs, triangulate};
use estimator::update::{
    CalibrationTerms, ImageMotion, linearize, linearize_calibration, predict_pixel,
};
use estimator::{CalibVar, CalibrationState, Distortion, ImuNoise, ImuState};
use nalgebra::{DMatrix, Matrix3, SMatrix, UnitQuaternion, Vector2, Vector3};
use proptest::prelude::*;

fn vec3(r: f64) -> impl Strategy<Value = Vector3<f64>> {
    (-r..r, -r..r, -r..r).prop_map(|(a, b, c)| Vector3::new(a, b, c))
}

fn rot() -> impl Strategy<Value = UnitQuaternion<f64>> {
    vec3(3.0).prop_map(UnitQuaternion::from_scaled_axis)
}

const NOISE: ImuNoise = ImuNoise {
    gyroscope_noise_density: 1e-3,
    gyroscope_random_walk: 1e-4,
    accelerometer_noise_density: 1e-2,
    accelerometer_random_walk: 1e-3,
};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Φ of one IMU interval vs. central differences of the RK4 map under the
    /// local error convention. Orientation/position/velocity columns are exact
    /// in the model (tight tolerance); bias columns use trapezoid rules.
    #[test]
    fn propagation_phi_matches_numeric(
        q in rot(), p in vec3(10.0), v in vec3(3.0), bg in vec3(0.01), ba in vec3(0.1),
        w0 in vec3(2.0), w1 in vec3(2.0), a0 in vec3(5.0), a1 in vec3(5.0),
    ) {
        let g = Vector3::new(0.0, 0.0, -9.81);
        let dt = 0.005;
        let x0 = ImuState { t_ns: 0, rot_world_from_imu: q, p_imu_in_world: p, v_imu_in_world: v, gyro_bias: bg, accel_bias: ba };
        let x1 = rk4_step(&x0, &w0, &a0, &w1, &a1, dt, &g);
        let w_hat = (w0 + w1) * 0.5 - bg;
        let a_hat = (a0 + a1) * 0.5 - ba;
        let (phi, qd) = interval_transition(&Kinematic::of(&x0), &Kinematic::of(&x1), &w_hat, &a_hat, dt, &g, &NOISE);
        let eps = 1e-6;
        for j in 0..15 {
            let mut d = SMatrix::<f64, 15, 1>::zeros();
            d[j] = eps;
            let mut xp = x0;
            apply_correction(&mut xp, &d);
            let mut xm = x0;
            apply_correction(&mut xm, &(-d));
            let ep = state_error(&x1, &rk4_step(&xp, &w0, &a0, &w1, &a1, dt, &g));
            let em = state_error(&x1, &rk4_step(&xm, &w0, &a0, &w1, &a1, dt, &g));
            let num = (ep - em) / (2.0 * eps);
            let ana = phi.column(j);
            let err = (num - ana).norm();
            let tol = if j < 9 { 1e-7 } else { 1e-8 + 2e-2 * ana.norm() };
            prop_assert!(err < tol, "column {j}: err {err:e}, numeric {num:?} analytic {ana:?}");
        }
        prop_assert!((qd - qd.transpose()).norm() < 1e-18);
        // Q is PSD (position and velocity share the held accel noise: rank-deficient).
        let eig = qd.symmetric_eigen().eigenvalues;
        prop_assert!(eig.min() > -1e-12 * eig.max().max(1e-30));
        prop_assert!(eig.max() > 0.0);
    }

    /// With the IMU intrinsics online: every column of `Φ` (IMU and the 24
    /// calibration columns) against central differences of the calibrated
    /// RK4 map, at random intrinsics of a few times a MEMS data sheet's
    /// errors. The calibration columns share the bias columns' trapezoid
    /// rules (same tolerance).
    #[test]
    fn calibrated_propagation_phi_matches_numeric(
        q in rot(), p in vec3(10.0), v in vec3(3.0), bg in vec3(0.01), ba in vec3(0.1),
        w0 in vec3(2.0), w1 in vec3(2.0), a0 in vec3(5.0), a1 in vec3(5.0),
        d in proptest::collection::vec(-0.03f64..0.03, IMU_CALIB_DIM),
    ) {
        let g = Vector3::new(0.0, 0.0, -9.81);
        let dt = 0.005;
        let mut intr = ImuIntrinsics::default();
        intr.apply_intrinsics(&d[..IMU_INTRINSICS_DIM]);
        let ts: Vec<f64> = d[IMU_INTRINSICS_DIM..].iter().map(|x| x * 0.01).collect();
        intr.apply_g_sensitivity(&ts);
        let x0 = ImuState { t_ns: 0, rot_world_from_imu: q, p_imu_in_world: p, v_imu_in_world: v, gyro_bias: bg, accel_bias: ba };
        let step = |x: &ImuState, i: &ImuIntrinsics| rk4_step_calibrated(x, &w0, &a0, &w1, &a1, dt, &g, i);
        let x1 = step(&x0, &intr);
        let (w_mid, a_mid) = ((w0 + w1) * 0.5, (a0 + a1) * 0.5);
        let (w_hat, a_hat) = intr.correct(&w_mid, &a_mid, &bg, &ba);
        let jac = intr.jacobians(&w_mid, &a_mid, &bg, &ba);
        let ends = [intr.jacobians(&w0, &a0, &bg, &ba), intr.jacobians(&w1, &a1, &bg, &ba)];
        let (phi, qd, fx) = interval_transition_calibrated(
            &Kinematic::of(&x0), &Kinematic::of(&x1), &w_hat, &a_hat, &jac, [&ends[0], &ends[1]], dt, &g, &NOISE);
        let eps = 1e-6;
        for j in 0..15 {
            let mut dj = SMatrix::<f64, 15, 1>::zeros();
            dj[j] = eps;
            let (mut xp, mut xm) = (x0, x0);
            apply_correction(&mut xp, &dj);
            apply_correction(&mut xm, &(-dj));
            let num = (state_error(&x1, &step(&xp, &intr)) - state_error(&x1, &step(&xm, &intr))) / (2.0 * eps);
            let ana = phi.column(j);
            let err = (num - ana).norm();
            let tol = if j < 9 { 1e-7 } else { 1e-8 + 2e-2 * ana.norm() };
            prop_assert!(err < tol, "column {j}: err {err:e}, numeric {num:?} analytic {ana:?}");
        }
        for k in 0..IMU_CALIB_DIM {
            let perturbed = |e: f64| {
                let mut dk = [0.0; IMU_CALIB_DIM];
                dk[k] = e;
                let mut i = intr;
                i.apply_intrinsics(&dk[..IMU_INTRINSICS_DIM]);
                i.apply_g_sensitivity(&dk[IMU_INTRINSICS_DIM..]);
                step(&x0, &i)
            };
            let num = (state_error(&x1, &perturbed(eps)) - state_error(&x1, &perturbed(-eps))) / (2.0 * eps);
            let ana = fx.column(k);
            let err = (num - ana).norm();
            prop_assert!(err < 1e-8 + 2e-2 * ana.norm(), "calibration column {k}: err {err:e}, numeric {:?} analytic {:?}", num.as_slice(), ana.iter().collect::<Vec<_>>());
        }
        prop_assert!((qd - qd.transpose()).norm() < 1e-18);
        let eig = qd.symmetric_eigen().eigenvalues;
        prop_assert!(eig.min() > -1e-12 * eig.max().max(1e-30));
    }

    /// At the nominal intrinsics the calibrated step and transition are the
    /// plain ones (to rounding), so switching the block on changes the
    /// model only through what the filter learns.
    #[test]
    fn calibrated_propagation_at_nominal_is_the_plain_one(
        q in rot(), v in vec3(3.0), bg in vec3(0.01), ba in vec3(0.1),
        w0 in vec3(2.0), w1 in vec3(2.0), a0 in vec3(5.0), a1 in vec3(5.0),
    ) {
        let g = Vector3::new(0.0, 0.0, -9.81);
        let dt = 0.005;
        let nominal = ImuIntrinsics::default();
        let x0 = ImuState { t_ns: 0, rot_world_from_imu: q, p_imu_in_world: Vector3::zeros(), v_imu_in_world: v, gyro_bias: bg, accel_bias: ba };
        let x1 = rk4_step(&x0, &w0, &a0, &w1, &a1, dt, &g);
        prop_assert!(state_error(&x1, &rk4_step_calibrated(&x0, &w0, &a0, &w1, &a1, dt, &g, &nominal)).norm() < 1e-14);
        let (w_mid, a_mid) = ((w0 + w1) * 0.5, (a0 + a1) * 0.5);
        let (w_hat, a_hat) = (w_mid - bg, a_mid - ba);
        let jac = nominal.jacobians(&w_mid, &a_mid, &bg, &ba);
        let (k0, k1) = (Kinematic::of(&x0), Kinematic::of(&x1));
        let (phi, qd) = interval_transition(&k0, &k1, &w_hat, &a_hat, dt, &g, &NOISE);
        let (phi_c, qd_c, _) = interval_transition_calibrated(&k0, &k1, &w_hat, &a_hat, &jac, [&jac, &jac], dt, &g, &NOISE);
        prop_assert!((phi - phi_c).norm() < 1e-15 * (1.0 + phi.norm()));
        prop_assert!((qd - qd_c).norm() < 1e-12 * qd.norm());
    }

    /// Pose and feature Jacobians of the pixel measurement (both models).
    #[test]
    fn projection_jacobians_match_numeric(
        q in rot(), p in vec3(5.0), dir in vec3(0.4), depth in 2.0f64..20.0,
        ext in vec3(0.2), fisheye in any::<bool>(),
    ) {
        let cam = CameraModel {
            intrinsics: [400.0, 410.0, 320.0, 240.0],
            distortion: if fisheye {
                Distortion::Equidistant { k1: -0.02, k2: 0.01, k3: -0.003, k4: 0.0005 }
            } else {
                Distortion::Radtan { k1: -0.2, k2: 0.05, p1: 1e-3, p2: -5e-4 }
            },
            rot_cam_from_imu: UnitQuaternion::from_scaled_axis(ext).to_rotation_matrix().into_inner(),
            p_cam_in_imu: ext,
            pixel_noise_px: 1.5,
        };
        let r = q.to_rotation_matrix().into_inner();
        // A point in front of the camera.
        let p_c = Vector3::new(dir.x, dir.y, 1.0) * depth;
        let p_f = r * (cam.rot_cam_from_imu.transpose() * p_c + cam.p_cam_in_imu) + p;
        let z = predict_pixel(&cam, &r, &p, &p_f).unwrap();
        let lin = linearize(&cam, &z, &r, &p, &r, &p, &p_f).unwrap();
        prop_assert!(lin.residual.norm() < 1e-9);
        let eps = 1e-6;
        let h = |rr: &Matrix3<f64>, pp: &Vector3<f64>, f: &Vector3<f64>| predict_pixel(&cam, rr, pp, f).unwrap() / cam.pixel_noise_px;
        for j in 0..6 {
            let mut d = Vector3::zeros();
            d[j % 3] = eps;
            let (plus, minus) = if j < 3 {
                let rp = r * UnitQuaternion::from_scaled_axis(d).to_rotation_matrix().into_inner();
                let rm = r * UnitQuaternion::from_scaled_axis(-d).to_rotation_matrix().into_inner();
                (h(&rp, &p, &p_f), h(&rm, &p, &p_f))
            } else {
                (h(&r, &(p + d), &p_f), h(&r, &(p - d), &p_f))
            };
            let num = (plus - minus) / (2.0 * eps);
            prop_assert!((num - lin.h_pose.column(j)).norm() < 1e-5 * (1.0 + num.norm()), "pose col {j}");
        }
        for j in 0..3 {
            let mut d = Vector3::zeros();
            d[j] = eps;
            let num = (h(&r, &p, &(p_f + d)) - h(&r, &p, &(p_f - d))) / (2.0 * eps);
            prop_assert!((num - lin.h_feat.column(j)).norm() < 1e-5 * (1.0 + num.norm()), "feature col {j}");
        }
    }
}

/// A camera of either model with a generic extrinsic.
fn camera(fisheye: bool, ext: Vector3<f64>) -> CameraModel {
    CameraModel {
        intrinsics: [400.0, 410.0, 320.0, 240.0],
        distortion: if fisheye {
            Distortion::Equidistant {
                k1: -0.02,
                k2: 0.01,
                k3: -0.003,
                k4: 0.0005,
            }
        } else {
            Distortion::Radtan {
                k1: -0.2,
                k2: 0.05,
                p1: 1e-3,
                p2: -5e-4,
            }
        },
        rot_cam_from_imu: UnitQuaternion::from_scaled_axis(ext)
            .to_rotation_matrix()
            .into_inner(),
        p_cam_in_imu: ext,
        pixel_noise_px: 1.5,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// The online-calibration Jacobians (extrinsics, intrinsics of both
    /// distortion models, time offset) against central differences: each
    /// calibration entry is perturbed through `CalibrationState::apply` (so
    /// the error convention of the correction is tested too), the time
    /// offset by moving the image time along the motion `R(t) = R Exp(ω t)`,
    /// `p(t) = p + v t` (an image taken `δt_d` earlier than the clone).
    /// The pose is the one the Jacobian is evaluated at, as for a clone or a
    /// keyframe (a keyframe observation uses the same function at the
    /// keyframe's first estimate).
    #[test]
    fn calibration_jacobians_match_numeric(
        q in rot(), p in vec3(5.0), dir in vec3(0.4), depth in 2.0f64..20.0,
        ext in vec3(0.2), fisheye in any::<bool>(), omega in vec3(2.0), v in vec3(2.0),
    ) {
        let cam = camera(fisheye, ext);
        let r = q.to_rotation_matrix().into_inner();
        let p_c = Vector3::new(dir.x, dir.y, 1.0) * depth;
        let p_f = r * (cam.rot_cam_from_imu.transpose() * p_c + cam.p_cam_in_imu) + p;
        let terms = CalibrationTerms {
            extrinsics: true,
            intrinsics: true,
            time_offset: Some(ImageMotion { omega_imu: omega, v_world: v, td_shift_s: 0.0 }),
        };
        let rows = linearize_calibration(&cam, &r, &p, &p_f, &terms).unwrap();
        let w = 1.0 / cam.pixel_noise_px;
        let state = CalibrationState { cameras: vec![cam.clone()], time_offset_s: 0.0, imu: Default::default() };
        let pixel = |s: &CalibrationState| predict_pixel(&s.cameras[0], &r, &p, &p_f).unwrap() * w;
        let blocks: [(CalibVar, DMatrix<f64>, f64); 2] = [
            (CalibVar::Extrinsics(0), DMatrix::from_column_slice(2, 6, rows.h_extrinsics.unwrap().as_slice()), 1e-6),
            (CalibVar::Intrinsics(0), DMatrix::from_column_slice(2, 8, rows.h_intrinsics.unwrap().as_slice()), 1e-5),
        ];
        for (var, h, eps) in blocks {
            for j in 0..var.dim() {
                let mut d = vec![0.0; var.dim()];
                d[j] = eps;
                let mut plus = state.clone();
                plus.apply(var, &d);
                d[j] = -eps;
                let mut minus = state.clone();
                minus.apply(var, &d);
                let num = (pixel(&plus) - pixel(&minus)) / (2.0 * eps);
                let ana = h.column(j);
                prop_assert!((num - ana).norm() < 1e-5 * (1.0 + num.norm()), "{var:?} col {j}: {num} vs {ana}");
            }
        }
        // Time offset: the residual r = z − h moves by −ż per second of δt_d.
        let at = |t: f64| {
            let rt = r * UnitQuaternion::from_scaled_axis(omega * t).to_rotation_matrix().into_inner();
            predict_pixel(&cam, &rt, &(p + v * t), &p_f).unwrap() * w
        };
        let eps = 1e-6;
        // z(δt_d) = h(t = −δt_d): the image was taken δt_d before the clone.
        let num = (at(-eps) - at(eps)) / (2.0 * eps);
        let ana = rows.h_time_offset.unwrap();
        prop_assert!((num - ana).norm() < 1e-5 * (1.0 + num.norm()), "time offset: {num} vs {ana}");
        // The shift for a moved estimate: the residual of the pixel taken Δ
        // before the clone, with the shift added, is second order in Δ.
        let shift = 1e-4;
        let terms = CalibrationTerms {
            time_offset: Some(ImageMotion { omega_imu: omega, v_world: v, td_shift_s: shift }),
            ..CalibrationTerms::default()
        };
        let rows = linearize_calibration(&cam, &r, &p, &p_f, &terms).unwrap();
        let z = at(-shift) / w;
        let lin = linearize(&cam, &z, &r, &p, &r, &p, &p_f).unwrap();
        let first_order = lin.residual.norm();
        let corrected = (lin.residual + rows.residual_shift).norm();
        prop_assert!(corrected <= 1e-2 * first_order + 1e-9, "shifted residual {corrected} vs {first_order}");
    }
}

#[test]
fn triangulation_recovers_exact_point() {
    let cfg = TriangulationConfig::default();
    let p_f = Vector3::new(1.0, -0.5, 6.0);
    let obs: Vec<BearingObs> = (0..6)
        .map(|i| {
            let t = i as f64;
            let rot = UnitQuaternion::from_euler_angles(0.02 * t, -0.03 * t, 0.05 * t)
                .to_rotation_matrix()
                .into_inner();
            let c = Vector3::new(0.1 * t, 0.05 * t * t, -0.02 * t);
            let p_c = rot.transpose() * (p_f - c);
            BearingObs {
                rot_world_from_cam: rot,
                p_cam_in_world: c,
                xn: Vector2::new(p_c.x / p_c.z, p_c.y / p_c.z),
            }
        })
        .collect();
    let est = triangulate(&obs, &cfg).unwrap();
    assert!((est - p_f).norm() < 1e-6, "{est}");
    // Negative control: no baseline → rejected.
    let mut flat = obs.clone();
    for o in &mut flat {
        o.p_cam_in_world = Vector3::zeros();
        let p_c = o.rot_world_from_cam.transpose() * p_f;
        o.xn = Vector2::new(p_c.x / p_c.z, p_c.y / p_c.z);
    }
    assert!(triangulate(&flat, &cfg).is_err());
    assert!(triangulate(&obs[..1], &cfg).is_err());
}
