//! `imu_intrinsics_loop` (issue #14's IMU intrinsics): `quick_loop` with the
//! ADIS16448 data sheet's scale factors, misalignments, gyro-to-accel
//! rotation and g-sensitivity drawn per run.
//!
//! - **The states on** (the scenario as shipped), 10 runs: msckf,
//!   full_loops and schmidt inside the band and passing the sharp check,
//!   and the calibration NEES at the end inside its χ² band (24 dof). (On
//!   five runs msckf's orientation NEES sits low even without IMU errors:
//!   `quick_loop`'s first five give a time-average CI of [1.46, 3.15], so
//!   five runs would test the draw, not the filter.)
//! - **Overconfident controls** (5 runs, the first five of the same data):
//!   with the IMU states off, position NEES above ten times the band's top;
//!   the IMU states' prior σ ÷ 3 puts the calibration NEES above its band
//!   (the g-sensitivity, barely observable in a minute, then holds an error
//!   three times its σ).
//! - **Underconfident control**: the filter told every noise σ × 1.5 fails
//!   the sharp check from below and puts the calibration NEES below its
//!   band. (A prior σ × 10 does not: after 60 s the 24 IMU states are
//!   data-dominated, measured 22.8 inside [18.3, 30.4] on five runs, so an
//!   over-wide prior is not something the end-of-run NEES can see.)

mod common;

use estimator::Variant;
use testbed::runner::RunOptions;
use testbed::summary::EstimatorSummary;

const RUNS: u64 = 10;
const CONTROL_RUNS: u64 = 5;
const ALL: [Variant; 3] = [Variant::Msckf, Variant::FullLoops, Variant::Schmidt];

/// The calibration NEES at the end and its band.
fn calibration_at_end(e: &EstimatorSummary) -> (f64, [f64; 2], Option<bool>) {
    let c = e.calibration.as_ref().expect("calibration summary");
    let last = c.last.as_ref().expect("last sample");
    let band = last.band.as_ref().expect("band");
    (last.nees, [band.lower, band.upper], last.consistent)
}

#[test]
fn imu_intrinsics_online_keep_the_filters_consistent_and_without_they_are_not() {
    let sc = common::scenario("imu_intrinsics_loop");
    let c = &sc.estimator.calibration;
    assert!(c.imu_intrinsics && c.imu_g_sensitivity);
    assert!(!(c.extrinsics || c.intrinsics || c.time_offset));
    let on = common::monte_carlo(&sc, &ALL, RUNS);
    let mut off_sc = sc.clone();
    off_sc.estimator.calibration = Default::default();
    let plain = [Variant::Msckf, Variant::Schmidt];
    let off = common::monte_carlo(&off_sc, &plain, CONTROL_RUNS);
    let wide = RunOptions {
        filter_noise_scale: 1.5,
        ..Default::default()
    };
    let under = common::monte_carlo_with(&sc, &[Variant::Msckf], CONTROL_RUNS, &wide);
    let prior_scaled = |k: f64| {
        let mut s = sc.clone();
        let c = &mut s.estimator.calibration;
        c.gyro_scale_sigma *= k;
        c.gyro_misalignment_sigma_rad *= k;
        c.accel_scale_sigma *= k;
        c.accel_misalignment_sigma_rad *= k;
        c.gyro_rotation_sigma_rad *= k;
        c.g_sensitivity_sigma *= k;
        common::monte_carlo(&s, &[Variant::Msckf], CONTROL_RUNS)
    };
    let tight = prior_scaled(1.0 / 3.0);
    common::print_summary("IMU intrinsics online", &on);
    common::print_summary("IMU intrinsics off", &off);
    common::print_summary("online, noise x1.5", &under);
    common::print_summary("online, IMU prior sigma / 3", &tight);
    for v in ALL {
        let e = &on.estimators[v.id()];
        let d = common::describe(v.id(), e);
        assert_eq!(e.diverged_runs, 0, "{d}");
        assert!(common::inside_band(e), "online: {d}");
        assert_eq!(e.nees_consistent, Some(true), "online: {d}");
        let (nees, band, consistent) = calibration_at_end(e);
        assert_eq!(
            consistent,
            Some(true),
            "calibration NEES {nees} vs {band:?}: {d}"
        );
    }
    for v in plain {
        let f = &off.estimators[v.id()];
        assert!(
            f.nees_pos > 10.0 * f.nees_band[1],
            "without the IMU states the filter must be overconfident: {}",
            common::describe(v.id(), f)
        );
    }
    let u = &under.estimators["msckf"];
    assert!(
        u.nees_consistent == Some(false) && u.nees_pos < u.nees_band[1] && u.nees_ori < 2.0,
        "σ x 1.5 must be underconfident: {}",
        common::describe("msckf", u)
    );
    let (nees, band, _) = calibration_at_end(&tight.estimators["msckf"]);
    assert!(
        nees > band[1],
        "prior σ / 3: calibration NEES {nees} vs {band:?}"
    );
    let (nees, band, _) = calibration_at_end(u);
    assert!(
        nees < band[0],
        "σ x 1.5: calibration NEES {nees} vs {band:?}"
    );
}

/// `imu_intrinsics_loop.toml` is `quick_loop.toml` plus its IMU errors and
/// `[estimator.calibration]`, nothing else (the same landmarks, trajectory,
/// camera and seeds, so its figures compare with `quick_loop`'s).
#[test]
fn imu_intrinsics_loop_is_quick_loop_plus_imu_errors() {
    let base = common::scenario("quick_loop");
    let mut sc = common::scenario("imu_intrinsics_loop");
    assert!(sc.imu.errors.gyro_scale_sigma > 0.0);
    sc.imu.errors = Default::default();
    sc.estimator.calibration = Default::default();
    sc.name = base.name.clone();
    sc.description = base.description.clone();
    assert_eq!(sc.to_toml_string(), base.to_toml_string());
}

/// `vicon_loops_real_calib.toml` is `vicon_loops_real.toml` plus
/// `[estimator.calibration]` (every block, the drawing σ as prior) and
/// `[estimator.initial_sigma]` (the turn-on bias σ), nothing else: the same
/// data, so its figures compare with `vicon_loops_real`'s
/// (`reports/online_calibration`, section 6).
#[test]
fn vicon_loops_real_calib_is_vicon_loops_real_estimating_its_errors() {
    let base = common::scenario("vicon_loops_real");
    let mut sc = common::scenario("vicon_loops_real_calib");
    let c = &sc.estimator.calibration;
    assert!(c.extrinsics && c.time_offset && c.intrinsics);
    assert!(c.imu_intrinsics && c.imu_g_sensitivity);
    let drawn = &base.imu.errors;
    assert_eq!(c.gyro_scale_sigma, drawn.gyro_scale_sigma);
    assert_eq!(
        c.gyro_misalignment_sigma_rad,
        drawn.gyro_misalignment_sigma_rad
    );
    assert_eq!(c.accel_scale_sigma, drawn.accel_scale_sigma);
    assert_eq!(
        c.accel_misalignment_sigma_rad,
        drawn.accel_misalignment_sigma_rad
    );
    assert_eq!(
        c.gyro_rotation_sigma_rad,
        drawn.gyro_to_accel_rotation_sigma_rad
    );
    assert_eq!(c.g_sensitivity_sigma, drawn.gyro_g_sensitivity_sigma);
    for cam in &base.cameras {
        let e = &cam.errors;
        assert_eq!(c.extrinsic_rotation_sigma_rad, e.rotation_sigma_rad);
        assert_eq!(c.extrinsic_translation_sigma_m, e.translation_sigma_m);
        assert_eq!(c.focal_length_sigma_px, e.focal_length_sigma_px);
        assert_eq!(c.principal_point_sigma_px, e.principal_point_sigma_px);
        assert_eq!(c.distortion_sigma.to_vec(), e.distortion_sigma.to_vec());
    }
    let s = &sc.estimator.initial_sigma;
    assert_eq!(s.gyro_bias, drawn.turn_on_gyro_bias_sigma);
    assert_eq!(s.accel_bias, drawn.turn_on_accel_bias_sigma);
    sc.estimator.calibration = Default::default();
    sc.estimator.initial_sigma = Default::default();
    sc.name = base.name.clone();
    sc.description = base.description.clone();
    assert_eq!(sc.to_toml_string(), base.to_toml_string());
}

/// `--online-calibration off` switches every block off, the IMU ones too
/// (before, it switched only the camera blocks and `imu_intrinsics_loop`
/// ran unchanged): the written `scenario.toml` says so and the summary has
/// no calibration.
#[test]
fn online_calibration_off_switches_the_imu_blocks_off() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("off");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_testbed"))
        .args([
            "run",
            "scenarios/imu_intrinsics_loop.toml",
            "--estimators",
            "msckf",
        ])
        .args([
            "--online-calibration",
            "off",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let written = testbed::scenario::Scenario::load(&out.join("scenario.toml")).unwrap();
    assert!(!written.estimator.calibration.any());
    let s: testbed::summary::Summary =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(s.estimators["msckf"].calibration.is_none());
}
