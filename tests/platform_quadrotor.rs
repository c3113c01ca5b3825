//! The quadrotor platform (issue #15): the truth is the physics state, and
//! the IMU is its exact derivative, so a noiseless IMU integrated by the
//! estimator's RK4 reproduces the physics truth; the physics is bit-for-bit
//! deterministic per seed.
//!
//! `cargo test --release --test platform_quadrotor -- --nocapture` prints the
//! measured errors.

mod common;

use std::path::Path;

use sim::{Simulation, Trajectory};
use testbed::scenario::Scenario;

fn drone(laps: u32) -> Scenario {
    let mut s = Scenario::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenarios/drone_warehouse.toml"
    )))
    .unwrap();
    s.trajectory.laps = laps;
    s
}

fn flown_truth(traj: &Trajectory) -> impl Fn(i64) -> sim::RigState + '_ {
    move |t_ns| traj.state_at(t_ns)
}

/// Errors of one noiseless flight: RK4 against the physics truth, the
/// truth against rapier's discrete states, RK4 against the commanded spline.
fn flight_errors(rate_hz: f64, vibration_mps2: f64) -> [(f64, f64); 3] {
    let mut s = common::platform::noiseless(drone(1));
    s.imu.rate_hz = rate_hz;
    s.platform.quadrotor.vibration_accel_mps2 = vibration_mps2;
    let sim = Simulation::new(&s.sim_config()).unwrap();
    let imu = sim.imu_stream();
    let g = s.imu.gravity();
    let traj = sim.trajectory();
    let window = rate_hz as usize; // 1 s
    let flown = common::platform::integration_error(&imu, &flown_truth(traj), window, g);
    let physics = traj.flown().unwrap().max_physics_deviation();
    let commanded = |t_ns: i64| traj.commanded_state_at_s(t_ns as f64 * 1e-9);
    let control = common::platform::integration_error(&imu, &commanded, window, g);
    eprintln!(
        "IMU {rate_hz} Hz, vibration {vibration_mps2} m/s²: RK4 vs physics truth over 1 s windows {:.2e} m, {:.2e} rad | truth vs rapier's states {:.2e} m, {:.2e} rad | control, RK4 vs the commanded spline {:.2e} m, {:.2e} rad",
        flown.0, flown.1, physics.0, physics.1, control.0, control.1
    );
    [flown, physics, control]
}

/// The stated bound (`reports/physics/README.md`), one lap of
/// `drone_warehouse` (16 s, 3 m/s, up to 26° of bank): over every 1 s
/// window a noiseless 200 Hz IMU integrated by the estimator's RK4 stays
/// within 3 mm and 0.6 mrad of the physics truth without rotor vibration,
/// and within 6 mm and 0.6 mrad with it. What is left is the RK4's own
/// discretization (it interpolates the samples linearly): at 1 kHz both
/// errors shrink at least 15-fold (25 for an O(h²) error), which an
/// inconsistent IMU could not do. The truth stays within 2 mm and 0.5 mrad
/// of rapier's discrete states (the two quadratures, `flown.rs`). Negative
/// control: the same IMU against the commanded spline misses by > 10x.
#[test]
fn noiseless_imu_integrates_to_the_quadrotor_truth() {
    let [still, physics, control] = flight_errors(200.0, 0.0);
    assert!(still.0 < 3e-3 && still.1 < 6e-4, "200 Hz: {still:?}");
    assert!(
        physics.0 < 2e-3 && physics.1 < 5e-4,
        "truth vs rapier: {physics:?}"
    );
    assert!(
        control.0 > 10.0 * 3e-3,
        "the control does not fail: {control:?}"
    );
    let [fast, _, _] = flight_errors(1000.0, 0.0);
    assert!(
        fast.0 * 15.0 < still.0 && fast.1 * 15.0 < still.1,
        "no O(h²) convergence: 200 Hz {still:?}, 1 kHz {fast:?}"
    );
    let [shaken, _, _] = flight_errors(200.0, 2.0);
    assert!(
        shaken.0 < 6e-3 && shaken.1 < 6e-4,
        "with vibration: {shaken:?}"
    );
}

fn export(s: &Scenario, dir: &Path) -> Vec<(String, Vec<u8>)> {
    let sim = Simulation::new(&s.sim_config()).unwrap();
    let imu = sim.imu_stream();
    let frames = sim.camera_frames();
    sim::write_dataset(&sim, &imu, &frames, dir).unwrap();
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let name = p.strip_prefix(dir).unwrap().display().to_string();
                files.push((name, std::fs::read(&p).unwrap()));
            }
        }
    }
    files.sort();
    files
}

/// The same seed gives the same exported dataset, byte for byte; another
/// trajectory seed (other vibration phases) changes the IMU file.
#[test]
fn drone_dataset_is_bit_identical_per_seed() {
    let mut s = drone(1);
    s.world.landmark_count = 1000;
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    let first = export(&s, a.path());
    let second = export(&s, b.path());
    assert!(first.len() >= 4, "only {} files", first.len());
    assert_eq!(
        first.iter().map(|f| &f.0).collect::<Vec<_>>(),
        second.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for (x, y) in first.iter().zip(&second) {
        assert!(x.1 == y.1, "{} differs between two runs of one seed", x.0);
    }
    s.seeds.trajectory += 1;
    let other = export(&s, c.path());
    let imu = |files: &[(String, Vec<u8>)]| {
        files
            .iter()
            .find(|f| f.0.ends_with("imu0/data.csv"))
            .map(|f| f.1.clone())
            .expect("imu0/data.csv exported")
    };
    assert!(imu(&first) != imu(&other), "another seed, the same IMU");
}

const DRONE: &str = include_str!("../scenarios/drone_warehouse.toml");

fn with_quadrotor_line(line: &str) -> String {
    DRONE.replace(
        "physics_rate_hz = 1000.0\n",
        &format!("physics_rate_hz = 1000.0\n\n[platform.quadrotor]\n{line}\n"),
    )
}

/// Bad platform parameters: one line naming the file and the field, exit 2.
#[test]
fn bad_platform_parameters_are_named() {
    for (name, text, field) in [
        (
            "negative_mass",
            with_quadrotor_line("mass_kg = -1.0"),
            "platform.quadrotor.mass_kg",
        ),
        (
            "slow_physics",
            DRONE.replace("physics_rate_hz = 1000.0", "physics_rate_hz = 500.0"),
            "platform.physics_rate_hz",
        ),
        (
            "unknown_kind",
            DRONE.replace("kind = \"quadrotor\"", "kind = \"blimp\""),
            "platform.kind",
        ),
        (
            "bad_inertia",
            with_quadrotor_line("inertia_kg_m2 = [0.01, 0.01, 0.5]"),
            "platform.quadrotor.inertia_kg_m2",
        ),
    ] {
        let (code, lines) = common::run_rejected(name, &text);
        assert_eq!(code, 2, "{name}: {lines:?}");
        assert_eq!(lines.len(), 1, "{name}: {lines:?}");
        assert!(lines[0].contains(&format!("{name}.toml")), "{lines:?}");
        assert!(
            lines[0].contains(field),
            "{name}: no `{field}` in {lines:?}"
        );
    }
}

/// A thrust limit too low for the spline is reported as a tracking failure
/// naming the field, the time and the tracking error, not silently flown.
#[test]
fn a_controller_that_cannot_follow_is_reported() {
    // Thrust-to-weight 1.15: it hovers, but cannot bank into the turns.
    let (code, lines) = common::run_rejected(
        "weak_rotors",
        &with_quadrotor_line("max_rotor_thrust_n = 12.2"),
    );
    assert_eq!(code, 2, "{lines:?}");
    assert_eq!(lines.len(), 1, "{lines:?}");
    let l = &lines[0];
    for m in [
        "weak_rotors.toml",
        "platform.quadrotor.max_rotor_thrust_n",
        "tracking error",
        "at t = ",
    ] {
        assert!(l.contains(m), "no `{m}` in {l}");
    }
}

/// The rendered camera flies the physics poses: the renderer's camera poses are the
/// flown truth's (composed with the camera's extrinsics), not the commanded spline's.
#[test]
fn rendered_camera_flies_the_physics_poses() {
    let sc = drone(1);
    let sim = Simulation::new(&sc.sim_config()).unwrap();
    let cam = &sim.cameras()[0];
    let mut farthest: f64 = 0.0;
    for k in 1..40 {
        let t_ns = k * 200_000_000;
        let truth = sim.truth_at(t_ns);
        let flown = render::sim_world::world_from_camera(&truth, cam);
        let rendered = render::sim_world::camera_poses(&sim, t_ns)[0];
        assert!((rendered.translation.vector - flown.translation.vector).norm() < 1e-12);
        assert!(rendered.rotation.angle_to(&flown.rotation) < 1e-12);
        let c = sim.trajectory().commanded_state_at_s(t_ns as f64 * 1e-9);
        farthest = farthest.max((c.p_imu_in_world - truth.p_imu_in_world).norm());
    }
    // The flown path is not the commanded one (the controller's tracking error).
    assert!(farthest > 1e-4, "flown equals commanded ({farthest} m)");
}
