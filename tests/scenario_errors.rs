//! Bad scenario files: a one-line error naming the file and the field or line,
//! exit code 2, no panic, and nothing written to `--out`.

mod common;

use std::process::Command;

const QUICK: &str = include_str!("../scenarios/quick_loop.toml");

fn testbed(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_testbed"))
        .args(args)
        .output()
        .expect("the testbed binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Writes `text` as a scenario, runs `testbed run` on it, and checks the failure.
fn expect_rejected(name: &str, text: &str, must_mention: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    let out = dir.path().join("out");
    let (code, stderr) = testbed(&[
        "run",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{name}: exit code {code}, stderr: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(
        lines.len(),
        1,
        "{name}: expected a one-line error, got: {stderr}"
    );
    assert!(
        lines[0].contains(&format!("{name}.toml")),
        "{name}: error does not name the file: {stderr}"
    );
    for m in must_mention {
        assert!(
            lines[0].contains(m),
            "{name}: error does not mention `{m}`: {stderr}"
        );
    }
    assert!(!stderr.contains("panicked"), "{name}: panicked: {stderr}");
    assert!(!out.exists(), "{name}: something was written to --out");
}

/// Replaces the first line starting with `key =` inside `[table]` by `new_line`.
fn with_line(table: &str, key: &str, new_line: &str) -> String {
    let mut in_table = false;
    let mut done = false;
    let mut out = String::new();
    for line in QUICK.lines() {
        let t = line.trim();
        // A table header (not an array value such as a waypoint line `[2.6, ...`).
        if t.starts_with('[')
            && t.chars()
                .nth(1)
                .is_some_and(|c| c.is_ascii_alphabetic() || c == '[')
        {
            in_table = t == format!("[{table}]") || t == format!("[[{table}]]");
        }
        if in_table
            && !done
            && (t.starts_with(&format!("{key} ")) || t.starts_with(&format!("{key}=")))
        {
            out.push_str(new_line);
            done = true;
        } else {
            out.push_str(line);
        }
        out.push('\n');
    }
    assert!(done, "quick_loop.toml has no `{key}` in [{table}]");
    out
}

/// Bad `[[dynamic_objects]]` and `[dynamics]` values, a walk through the
/// furniture and an object that runs into the rig: one line naming the
/// entry and the field, exit 2.
#[test]
fn bad_dynamic_objects_are_named() {
    let with = |body: &str| format!("{QUICK}\n{body}\n");
    let person = "[[dynamic_objects]]\nkind = \"person\"\n";
    let cases: [(&str, String, &[&str]); 9] = [
        (
            "dyn_kind",
            with("[[dynamic_objects]]\nkind = \"car\""),
            &["dynamic_objects", "car"],
        ),
        (
            "dyn_radius",
            with("[[dynamic_objects]]\nkind = \"ball\"\nradius_m = -0.1"),
            &["dynamic_objects[0].radius_m"],
        ),
        (
            "dyn_restitution",
            with("[[dynamic_objects]]\nkind = \"ball\"\nrestitution = 1.5"),
            &["dynamic_objects[0].restitution"],
        ),
        (
            "dyn_path",
            with(&format!("{person}path = [[0.0, 0.0], [1.0, 0.0]]")),
            &["dynamic_objects[0].path", "at least 3"],
        ),
        (
            "dyn_speed",
            with(&format!(
                "{person}path = [[1.8, 0.6], [1.9, 0.9], [2.0, 0.6]]\nspeed_mps = 9.0"
            )),
            &["dynamic_objects[0].speed_mps"],
        ),
        (
            "dyn_door",
            with(
                "[[dynamic_objects]]\nkind = \"door\"\nswing_s = 2.0\nhold_open_s = 3.0\nperiod_s = 4.0",
            ),
            &["dynamic_objects[0].period_s"],
        ),
        (
            "dyn_rate",
            with("[dynamics]\nphysics_rate_hz = 10.0"),
            &["dynamics.physics_rate_hz"],
        ),
        (
            // Straight through the clutter at the room's centre.
            "dyn_walk_solid",
            with(&format!(
                "{person}path = [[-2.2, 0.2], [1.9, 0.2], [0.0, -1.5]]"
            )),
            &["dynamic_objects[0].path", "passes through a solid"],
        ),
        (
            // A ball rolling across the rig's loop.
            "dyn_rig",
            with("[[dynamic_objects]]\nkind = \"ball\"\nposition_m = [2.6, 0.0, 1.2]\n"),
            &["dynamic_objects[0]", "from the sensor rig"],
        ),
    ];
    for (name, text, mention) in &cases {
        expect_rejected(name, text, mention);
    }
}

#[test]
fn builtin_and_shipped_scenarios_are_valid() {
    testbed::scenario::Scenario::builtin();
    for name in ["quick_loop", "vicon_loops", "spencer_multifloor"] {
        let s = common::scenario(name);
        assert_eq!(s.name, name);
    }
}

#[test]
fn unknown_field_is_named_with_its_line() {
    let text = QUICK.replacen("[trajectory]", "[trajectory]\nlapz = 3", 1);
    let line = text.lines().position(|l| l.starts_with("lapz")).unwrap() + 1;
    expect_rejected("unknown_field", &text, &["lapz", &format!(":{line}:")]);
}

#[test]
fn wrong_type_is_named() {
    let text = with_line("trajectory", "laps", "laps = \"three\"");
    expect_rejected("wrong_type", &text, &["laps"]);
}

#[test]
fn zero_and_negative_rates_are_named() {
    expect_rejected(
        "zero_rate",
        &with_line("imu", "rate_hz", "rate_hz = 0.0"),
        &["imu.rate_hz"],
    );
    expect_rejected(
        "negative_rate",
        &with_line("cameras", "rate_hz", "rate_hz = -20.0"),
        &["rate_hz"],
    );
}

#[test]
fn zero_laps_is_named() {
    expect_rejected(
        "zero_laps",
        &with_line("trajectory", "laps", "laps = 0"),
        &["trajectory.laps"],
    );
}

#[test]
fn empty_waypoints_are_named() {
    let start = QUICK.find("waypoints = [").unwrap();
    let end = start + QUICK[start..].find("\n]\n").unwrap() + 3;
    let text = format!("{}waypoints = []\n{}", &QUICK[..start], &QUICK[end..]);
    expect_rejected("empty_waypoints", &text, &["trajectory.waypoints"]);
}

#[test]
fn non_finite_number_is_named() {
    expect_rejected(
        "non_finite",
        &with_line("trajectory", "speed_mps", "speed_mps = nan"),
        &["trajectory.speed_mps"],
    );
}

#[test]
fn unreadable_path_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("does_not_exist.toml");
    let out = dir.path().join("out");
    let (code, stderr) = testbed(&[
        "run",
        missing.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("does_not_exist.toml"), "{stderr}");
    assert_eq!(
        stderr.lines().filter(|l| !l.trim().is_empty()).count(),
        1,
        "{stderr}"
    );
    assert!(!out.exists());
}

#[test]
fn waypoint_inside_a_box_is_named() {
    // Put the first waypoint at the centre of an explicit box added to the world.
    let scenario = testbed::scenario::Scenario::builtin();
    let w = scenario.trajectory.waypoints[0];
    let text = format!(
        "{QUICK}\n[[world.shapes]]\nkind = \"cuboid\"\nhalf_extents_m = [0.3, 0.3, 0.3]\nposition_m = [{}, {}, {}]\n",
        w[0], w[1], w[2]
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("waypoint_in_box.toml");
    std::fs::write(&path, &text).unwrap();
    let out = dir.path().join("out");
    let (code, stderr) = testbed(&[
        "run",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("waypoint"), "{stderr}");
    assert!(stderr.contains("waypoint_in_box.toml"), "{stderr}");
    assert!(!out.exists());
}

#[test]
fn shipped_scenarios_are_well_inside_the_size_limits() {
    use testbed::scenario::{Scenario, SizeLimits};
    let limits = SizeLimits::default();
    // A tenth of each limit: every shipped scenario has a wide margin.
    let tight = SizeLimits {
        max_duration_s: limits.max_duration_s / 10.0,
        max_imu_samples: limits.max_imu_samples / 10.0,
        max_camera_frames: limits.max_camera_frames / 10.0,
        max_landmarks: limits.max_landmarks / 10.0,
        max_features: limits.max_features / 10.0,
        max_image_bytes: limits.max_image_bytes / 10.0,
        max_path_length_m: limits.max_path_length_m / 10.0,
        max_memory_bytes: limits.max_memory_bytes / 8.0,
        max_montecarlo_s: limits.max_montecarlo_s / 10.0,
        ..limits.clone()
    };
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let s = Scenario::load(&p).unwrap_or_else(|e| panic!("{e}"));
            let est = s.check_size(&tight).unwrap_or_else(|e| panic!("{e}"));
            println!("{}: {est:?}", p.display());
            assert!(est.duration_s > 10.0, "{}", p.display());
            n += 1;
        }
    }
    assert!(n >= 6, "{n} scenarios found");
    // The unlimited limits accept what the defaults refuse.
    let text = with_line("trajectory", "laps", "laps = 4294967295");
    let s = Scenario::from_toml_str(&text, "big.toml").unwrap();
    assert!(s.check_size(&SizeLimits::default()).is_err());
    assert!(s.check_size(&SizeLimits::unlimited()).is_ok());
}

#[test]
fn huge_runs_are_refused_before_any_work() {
    expect_rejected(
        "huge_laps",
        &with_line("trajectory", "laps", "laps = 4294967295"),
        &["trajectory.laps", "limit"],
    );
    expect_rejected(
        "huge_landmarks",
        &with_line("world", "landmark_count", "landmark_count = 1000000000"),
        &["world.landmark_count"],
    );
    expect_rejected(
        "huge_imu_rate",
        &with_line("imu", "rate_hz", "rate_hz = 1e9"),
        &["imu.rate_hz"],
    );
    expect_rejected(
        "huge_clutter",
        &with_line("world", "clutter_count", "clutter_count = 1000000000"),
        &["world.clutter_count"],
    );
    expect_rejected(
        "huge_pixel_iterations",
        &format!(
            "{QUICK}\n[estimator.triangulation]\npixel_gauss_newton_iterations = 1000000000\n"
        ),
        &[
            "estimator.triangulation.pixel_gauss_newton_iterations",
            "limit",
        ],
    );
}

#[test]
fn senseless_values_are_named() {
    let cam = |line: &str| {
        with_line(
            "cameras",
            "max_features",
            &format!("max_features = 150\n{line}"),
        )
    };
    expect_rejected(
        "zero_pixel_noise",
        &cam("pixel_noise_px = 0.0"),
        &["cameras[0].pixel_noise_px"],
    );
    expect_rejected("huge_image", &cam("width = 65536"), &["cameras[0].width"]);
    expect_rejected(
        "blind_camera",
        &cam("max_range_m = 0.05\nmin_depth_m = 0.1"),
        &["cameras[0].max_range_m"],
    );
    expect_rejected(
        "zero_gravity",
        &with_line("imu", "rate_hz", "rate_hz = 200.0\ngravity_mps2 = 0.0"),
        &["imu.gravity_mps2"],
    );
    expect_rejected(
        "instant_run",
        &with_line("trajectory", "speed_mps", "speed_mps = 1e12"),
        &["trajectory.speed_mps"],
    );
    expect_rejected(
        "no_landmarks",
        &with_line("world", "landmark_count", "landmark_count = 0"),
        &["world.landmark_count"],
    );
    expect_rejected(
        "fast_shake",
        &with_line(
            "trajectory",
            "shake_frequency_hz",
            "shake_frequency_hz = 1e6",
        ),
        &["trajectory.shake_frequency_hz"],
    );
    let jacobians = |lines: &str| {
        with_line(
            "estimator",
            "keyframe_interval_s",
            &format!("keyframe_interval_s = 1.0\n{lines}"),
        )
    };
    expect_rejected(
        "unknown_jacobians",
        &jacobians("measurement_jacobians = \"latest\""),
        &["estimator.measurement_jacobians", "first_estimate"],
    );
    expect_rejected(
        "constrained_without_fej",
        &jacobians(
            "measurement_jacobians = \"observability_constrained\"\nfirst_estimate_jacobians = false",
        ),
        &[
            "estimator.measurement_jacobians",
            "first_estimate_jacobians",
        ],
    );
    expect_rejected(
        "negative_window_parallax",
        &jacobians("window_min_parallax_px = -5.0"),
        &["estimator.window_min_parallax_px"],
    );
    expect_rejected(
        "zero_clone_interval",
        &jacobians("window_max_clone_interval_s = 0.0"),
        &["estimator.window_max_clone_interval_s"],
    );
}

#[test]
fn toml_errors_point_at_their_field() {
    let text = with_line("trajectory", "look_at_m", "look_at_m = [0.0, 0.0, 1.0");
    let line = text
        .lines()
        .position(|l| l.starts_with("look_at_m"))
        .unwrap()
        + 1;
    expect_rejected(
        "unclosed_array",
        &text,
        &["trajectory.look_at_m", &format!(":{line}:")],
    );
    let text = QUICK.replacen("    [0.6, 2.1, 1.3],", "    [0.6, 2.1],", 1);
    expect_rejected("short_waypoint", &text, &["trajectory.waypoints[2]"]);
    let text = format!("{QUICK}\n[imu]\nrate_hz = 200.0\n");
    expect_rejected("duplicate_table", &text, &["imu", "duplicate"]);
}

#[test]
fn bad_faults_are_named() {
    expect_rejected(
        "fault_negative_duration",
        &format!(
            "{QUICK}\n[faults]\nimu_dropouts = [{{ start_s = 1.0, duration_s = 0.5 }}, {{ start_s = 3.0, duration_s = -1.0 }}]\n"
        ),
        &["faults.imu_dropouts[1].duration_s"],
    );
    expect_rejected(
        "fault_rate",
        &format!("{QUICK}\n[faults]\ncamera_drop_rate = 1.5\n"),
        &["faults.camera_drop_rate"],
    );
    expect_rejected(
        "fault_overlap",
        &format!(
            "{QUICK}\n[faults]\nfeatureless_windows = [{{ start_s = 1.0, duration_s = 2.0 }}, {{ start_s = 2.0, duration_s = 1.0 }}]\n"
        ),
        &["faults.featureless_windows[1].start_s"],
    );
    expect_rejected(
        "fault_after_the_end",
        &format!(
            "{QUICK}\n[faults]\nfeatureless_windows = [{{ start_s = 100.0, duration_s = 1.0 }}]\n"
        ),
        &["faults.featureless_windows[0].start_s"],
    );
    expect_rejected(
        "fault_unknown",
        &format!("{QUICK}\n[faults]\nimu_dropout_rate = 0.1\n"),
        &["imu_dropout_rate"],
    );
}

#[test]
fn bad_sensor_errors_are_named() {
    let cam = |line: &str| {
        QUICK.replace(
            "\n[seeds]",
            &format!("\n[cameras.errors]\n{line}\n\n[seeds]"),
        )
    };
    expect_rejected(
        "imu_error_negative",
        &format!("{QUICK}\n[imu.errors]\ngyro_scale_sigma = -0.01\n"),
        &["imu.errors.gyro_scale_sigma"],
    );
    expect_rejected(
        "imu_error_tau",
        &format!("{QUICK}\n[imu.errors]\ngyro_bias_instability_sigma = 1e-4\n"),
        &["imu.errors.gyro_bias_instability_tau_s"],
    );
    expect_rejected(
        "imu_error_unknown",
        &format!("{QUICK}\n[imu.errors]\ngyro_scale = 0.01\n"),
        &["gyro_scale"],
    );
    expect_rejected(
        "camera_error_distortion_count",
        &cam("distortion_sigma = [1e-3, 1e-3]"),
        &["cameras[0].errors.distortion_sigma"],
    );
    expect_rejected(
        "camera_error_rate",
        &cam("wrong_association_rate = 0.8"),
        &["cameras[0].errors.wrong_association_rate"],
    );
    expect_rejected(
        "camera_error_readout",
        &cam("rolling_shutter_readout_s = -0.01"),
        &["cameras[0].errors.rolling_shutter_readout_s"],
    );
}

#[test]
fn bad_rendering_values_are_named() {
    let section = |body: &str| format!("{QUICK}\n{body}\n");
    expect_rejected(
        "render_plain",
        &section("[rendering.texture]\nplain_share = 1.5"),
        &["rendering.texture.plain_share"],
    );
    expect_rejected(
        "render_contrast",
        &section("[rendering.texture]\ncontrast = -0.1"),
        &["rendering.texture.contrast"],
    );
    expect_rejected(
        "render_maxdim",
        &section("[rendering.texture]\nmax_dim = 1000"),
        &["rendering.texture.max_dim"],
    );
    expect_rejected(
        "render_vignetting",
        &section("[rendering.sensor]\nvignetting = 1.0"),
        &["rendering.sensor.vignetting"],
    );
    expect_rejected(
        "render_ae",
        &section(
            "[rendering.sensor]\nexposure_s = 0.01\n[rendering.sensor.auto_exposure]\nenabled = true",
        ),
        &["rendering.sensor.full_scale_exposure_s"],
    );
    expect_rejected(
        "render_gain",
        &section("[rendering.sensor.auto_exposure]\nmax_gain = 0.5"),
        &["rendering.sensor.auto_exposure.max_gain"],
    );
    expect_rejected(
        "render_group",
        &section("[[rendering.groups]]\nappearance_group = 1\ntexture = { contrast = 2.0 }"),
        &["rendering.groups[0].texture.contrast"],
    );
    expect_rejected(
        "render_group_twice",
        &section(
            "[[rendering.groups]]\nappearance_group = 1\n[[rendering.groups]]\nappearance_group = 1",
        ),
        &["rendering.groups[1].appearance_group", "twice"],
    );
    expect_rejected(
        "render_unknown",
        &section("[rendering.sensor]\nexposure = 0.01"),
        &["exposure"],
    );
    let rs = QUICK.replacen(
        "[[cameras]]",
        "[[cameras]]\nerrors = { rolling_shutter_readout_s = 0.02 }",
        1,
    );
    expect_rejected(
        "render_blur_rs",
        &format!("{rs}\n[rendering.sensor]\nexposure_s = 0.01\n"),
        &["rendering.sensor.exposure_s", "rolling shutter"],
    );
}

const ROVER: &str = include_str!("../scenarios/rover_multifloor.toml");

/// `rover_multifloor` with `line` added to its `[platform.ground_robot]`
/// table (it must not be there already: the table's keys are unique).
fn rover_with(line: &str) -> String {
    ROVER.replacen(
        "[platform.ground_robot]\n",
        &format!("[platform.ground_robot]\n{line}\n"),
        1,
    )
}

/// Bad ground-robot parameters (issue #15): a one-line error naming the
/// file and the field, exit 2, nothing written.
#[test]
fn bad_ground_robot_parameters_are_named() {
    for (name, text, field) in [
        (
            "rover_negative_torque",
            rover_with("max_wheel_torque_nm = -5.0"),
            "platform.ground_robot.max_wheel_torque_nm",
        ),
        (
            "rover_soft_tyres",
            rover_with("tyre_stiffness_n_per_m = 1000.0"),
            "platform.ground_robot.tyre_stiffness_n_per_m",
        ),
        (
            "rover_low_chassis",
            rover_with("ground_clearance_m = 0.5"),
            "platform.ground_robot.ground_clearance_m",
        ),
        (
            "rover_long_wheelbase",
            ROVER.replace("wheelbase_m = 0.512", "wheelbase_m = 1.5"),
            "platform.ground_robot.wheelbase_m",
        ),
        (
            "rover_bad_size",
            rover_with("chassis_size_m = [0.99, 0.0, 0.39]"),
            "platform.ground_robot.chassis_size_m[1]",
        ),
        (
            "rover_unknown_field",
            rover_with("wheel_count = 6"),
            "wheel_count",
        ),
        (
            "rover_slow_physics",
            ROVER.replace("physics_rate_hz = 1000.0", "physics_rate_hz = 400.0"),
            "platform.physics_rate_hz",
        ),
    ] {
        expect_rejected(name, &text, &[field]);
    }
}
