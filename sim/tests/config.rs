//! Config validation: every bad input is an error value naming the field.

mod common;

use sim::{ShapeConfig, ShapeKind, SimConfig, SimError, Simulation};

fn field_of(src: &str) -> String {
    SimConfig::from_toml_str(src)
        .expect_err("must be rejected")
        .field
}

#[test]
fn unknown_field_is_named() {
    assert_eq!(field_of("[imu]\nrate_hz = 200.0\nfoo = 1\n"), "imu.foo");
    assert_eq!(
        field_of("[[cameras]]\nwidth = 640\nfocal = 3\n"),
        "cameras.focal"
    );
    assert_eq!(field_of("bogus = 1\n"), "bogus");
}

#[test]
fn wrong_type_is_named() {
    assert_eq!(field_of("[imu]\nrate_hz = \"fast\"\n"), "imu.rate_hz");
    assert_eq!(field_of("[trajectory]\nlaps = 2.5\n"), "trajectory.laps");
}

#[test]
fn zero_or_negative_rates_are_rejected() {
    assert_eq!(field_of("[imu]\nrate_hz = 0.0\n"), "imu.rate_hz");
    assert_eq!(
        field_of("[[cameras]]\nrate_hz = -20.0\n"),
        "cameras[0].rate_hz"
    );
    assert_eq!(
        field_of("[trajectory]\nspeed_mps = 0.0\n"),
        "trajectory.speed_mps"
    );
    // A camera period that is not a multiple of the IMU period.
    assert_eq!(
        field_of("[[cameras]]\nrate_hz = 30.0\n"),
        "cameras[0].rate_hz"
    );
}

#[test]
fn zero_laps_and_empty_waypoints_are_rejected() {
    assert_eq!(field_of("[trajectory]\nlaps = 0\n"), "trajectory.laps");
    assert_eq!(
        field_of("[trajectory]\nwaypoints = []\n"),
        "trajectory.waypoints"
    );
    assert_eq!(
        field_of("[trajectory]\nwaypoints = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 0.0, 1.0]]\n"),
        "trajectory.waypoints[2]"
    );
}

#[test]
fn non_finite_numbers_are_rejected() {
    assert_eq!(
        field_of("[trajectory]\nspeed_mps = nan\n"),
        "trajectory.speed_mps"
    );
    assert_eq!(field_of("[imu]\ngravity_mps2 = inf\n"), "imu.gravity_mps2");
    assert_eq!(
        field_of("[trajectory]\nwaypoints = [[0.0, 0.0, 1.0], [1.0, inf, 1.0], [0.0, 1.0, 1.0]]\n"),
        "trajectory.waypoints[1][1]"
    );
    let mut cfg = SimConfig::default();
    cfg.cameras[0].intrinsics[2] = f64::NAN;
    assert_eq!(
        cfg.validate().unwrap_err().field,
        "cameras[0].intrinsics[2]"
    );
}

#[test]
fn bad_extrinsics_and_distortion_are_rejected() {
    let mut cfg = SimConfig::default();
    cfg.cameras[0].imu_from_cam[0] = 1.5;
    assert_eq!(cfg.validate().unwrap_err().field, "cameras[0].imu_from_cam");
    let mut cfg = SimConfig::default();
    cfg.cameras[0].imu_from_cam[15] = 2.0;
    assert_eq!(cfg.validate().unwrap_err().field, "cameras[0].imu_from_cam");
    let mut cfg = SimConfig::default();
    cfg.cameras[0].distortion.coefficients.pop();
    assert_eq!(
        cfg.validate().unwrap_err().field,
        "cameras[0].distortion.coefficients"
    );
    assert!(SimConfig::default().validate().is_ok());
}

#[test]
fn error_display_is_field_colon_message() {
    let e = SimConfig::from_toml_str("[trajectory]\nlaps = 0\n").unwrap_err();
    assert_eq!(e.to_string(), format!("trajectory.laps: {}", e.message));
}

/// A box around waypoint 3 of the default loop: the error names it.
#[test]
fn waypoint_inside_a_box_is_named() {
    let mut cfg = SimConfig::default();
    let w = cfg.trajectory.waypoints[3];
    cfg.world.shapes.push(ShapeConfig {
        kind: ShapeKind::Cuboid,
        position_m: w,
        half_extents_m: [0.3, 0.3, 0.3],
        ..ShapeConfig::default()
    });
    let err = Simulation::new(&cfg).unwrap_err();
    assert!(
        matches!(err, SimError::WaypointInCollision { index: 3, distance_m, .. } if distance_m == 0.0),
        "{err}"
    );
    assert_eq!(err.field(), "trajectory.waypoints[3]");
    assert!(
        err.to_string().starts_with("trajectory.waypoints[3]:"),
        "{err}"
    );
}

/// A thin pillar between waypoints 0 and 1 (both clear): the path check
/// reports the time and the segment.
#[test]
fn spline_through_a_box_is_reported_with_time() {
    let mut cfg = SimConfig::default();
    let a = nalgebra::Vector3::from(cfg.trajectory.waypoints[0]);
    let b = nalgebra::Vector3::from(cfg.trajectory.waypoints[1]);
    let mid = (a + b) / 2.0;
    cfg.world.shapes.push(ShapeConfig {
        kind: ShapeKind::Cylinder,
        position_m: [mid.x, mid.y, 1.5],
        half_height_m: 1.5,
        radius_m: 0.05,
        ..ShapeConfig::default()
    });
    let err = Simulation::new(&cfg).unwrap_err();
    match err {
        SimError::PathInCollision { t_s, segment, .. } => {
            assert_eq!(segment, 0);
            assert!(t_s > 0.0 && t_s < 3.0, "t = {t_s}");
        }
        other => panic!("expected a path collision, got {other}"),
    }
}

#[test]
fn bad_explicit_shape_is_named() {
    let mut cfg = SimConfig::default();
    cfg.world.shapes.push(ShapeConfig {
        kind: ShapeKind::Ball,
        radius_m: -1.0,
        ..ShapeConfig::default()
    });
    assert_eq!(
        cfg.validate().unwrap_err().field,
        "world.shapes[0].radius_m"
    );
}

/// The scenario files parse (ignoring the test bed's tables), build, and
/// have the advertised size.
#[test]
fn scenario_files_build_with_advertised_sizes() {
    for (name, dur_min, dist_m) in [
        ("quick_loop", 1.0, 65.0),
        ("vicon_loops", 13.0, 1200.0),
        ("spencer_multifloor", 20.0, 1500.0),
    ] {
        let cfg = common::scenario(name);
        let sim = Simulation::new(&cfg).unwrap();
        let d = sim.duration_s() / 60.0;
        let l = sim.distance_m();
        println!(
            "{name}: {d:.2} min, {l:.0} m, {} landmarks",
            sim.landmarks().len()
        );
        assert!((d / dur_min - 1.0).abs() < 0.1, "{name}: {d} min");
        assert!((l / dist_m - 1.0).abs() < 0.1, "{name}: {l} m");
        // Returns to the start.
        let p0 = sim.truth_at(0).p_imu_in_world;
        let p1 = sim.truth_at(sim.duration_ns()).p_imu_in_world;
        assert!((p0 - p1).norm() < 0.2, "{name}: end {p1} vs start {p0}");
    }
    // The multifloor run climbs two storeys and comes back down.
    let sim = Simulation::new(&common::scenario("spencer_multifloor")).unwrap();
    let zs: Vec<f64> = sim
        .imu_stream()
        .truth
        .iter()
        .map(|t| t.p_imu_in_world.z)
        .collect();
    let (lo, hi) = zs
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), z| (a.min(*z), b.max(*z)));
    assert!(lo < 2.0 && hi > 8.0, "z range {lo}..{hi}");
}

#[test]
fn scenario_parser_rejects_unknown_top_level_tables() {
    let e = SimConfig::from_scenario_toml(
        "name = \"x\"\n[estimator]\nkeyframe_interval_s = 1.0\n[imuu]\nrate_hz = 1.0\n",
    )
    .unwrap_err();
    assert_eq!(e.field, "imuu");
    assert!(SimConfig::from_scenario_toml("name = \"x\"\n[montecarlo]\nruns = 3\n").is_ok());
}
