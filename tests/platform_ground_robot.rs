//! The ground-robot platform (issue #15): a rover on rapier's ray-cast
//! wheels drives `rover_multifloor`'s floors, ramp and bumps; the truth is
//! the physics state and the IMU its exact derivative, so a noiseless IMU
//! integrated by the estimator's RK4 reproduces the physics truth; the
//! floors decide the height and their contacts give the IMU its bumps; the
//! physics is bit-for-bit deterministic per seed; a drive that cannot
//! follow is reported.
//!
//! All on one lap of `rover_multifloor` (124 s, the ramp up and down, the
//! three speed bumps and the kerb strip).
//! `cargo test --release --test platform_ground_robot -- --nocapture`
//! prints the measured figures.

mod common;

use std::path::Path;

use nalgebra::Vector3;
use sim::Simulation;
use testbed::scenario::Scenario;

fn rover() -> Scenario {
    let mut s = Scenario::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenarios/rover_multifloor.toml"
    )))
    .unwrap();
    s.trajectory.laps = 1;
    s.world.landmark_count = 1000;
    s
}

/// Errors of one noiseless drive: RK4 against the physics truth, the
/// truth against rapier's discrete states, RK4 against the commanded spline.
fn drive_errors(rate_hz: f64) -> [(f64, f64); 3] {
    let mut s = common::platform::noiseless(rover());
    s.imu.rate_hz = rate_hz;
    let sim = Simulation::new(&s.sim_config()).unwrap();
    let imu = sim.imu_stream();
    let g = s.imu.gravity();
    let traj = sim.trajectory();
    let window = rate_hz as usize; // 1 s
    let driven = common::platform::integration_error(&imu, &|t_ns| traj.state_at(t_ns), window, g);
    let physics = traj.flown().unwrap().max_physics_deviation();
    let commanded = |t_ns: i64| traj.commanded_state_at_s(t_ns as f64 * 1e-9);
    let control = common::platform::integration_error(&imu, &commanded, window, g);
    eprintln!(
        "IMU {rate_hz} Hz: RK4 vs physics truth over 1 s windows {:.2e} m, {:.2e} rad | truth vs rapier's states {:.2e} m, {:.2e} rad | control, RK4 vs the commanded spline {:.2e} m, {:.2e} rad",
        driven.0, driven.1, physics.0, physics.1, control.0, control.1
    );
    [driven, physics, control]
}

/// The stated bound (`reports/physics/README.md`), one lap of
/// `rover_multifloor` (124 s: three humps, the ramp's feet and crests up and
/// down): over every 1 s window a noiseless 200 Hz IMU integrated by the
/// estimator's RK4 stays within 20 mm and 0.2 mrad of the physics truth, and
/// a 1 kHz IMU (one sample per physics step) within 0.2 mm and 0.01 mrad,
/// at least 20 times closer in both: the IMU is the truth's exact
/// derivative, and what the 200 Hz RK4 misses is the truth's content above
/// its 100 Hz Nyquist rate (the ray-cast tyres' 1 ms load and friction
/// transients where a wheel meets a hump's edge or a ramp's kink, which a
/// 200 Hz IMU without an anti-alias filter samples as it finds them). The
/// truth stays within 0.1 mm and 0.1 mrad of rapier's discrete states
/// (`rates_from_poses`). Negative control: the same IMU against the
/// commanded spline misses by more than 10 times the bound.
#[test]
fn noiseless_imu_integrates_to_the_rover_truth() {
    let [slow, physics, control] = drive_errors(200.0);
    assert!(slow.0 < 2e-2 && slow.1 < 2e-4, "200 Hz: {slow:?}");
    assert!(
        physics.0 < 1e-4 && physics.1 < 1e-4,
        "truth vs rapier: {physics:?}"
    );
    assert!(
        control.0 > 10.0 * 2e-2,
        "the control does not fail: {control:?}"
    );
    let [fast, _, _] = drive_errors(1000.0);
    assert!(fast.0 < 2e-4 && fast.1 < 1e-5, "1 kHz: {fast:?}");
    assert!(
        fast.0 * 20.0 < slow.0 && fast.1 * 20.0 < slow.1,
        "no convergence: 200 Hz {slow:?}, 1 kHz {fast:?}"
    );
}

/// The robot stays on the floor: over the lap the IMU point's height over
/// the floor below it stays within 1 cm of its rest height wherever the
/// chassis is level and not bouncing (on a hump the floor under the IMU is
/// not the one under the wheels), and within 8 cm on the ramp (measured
/// along the chassis' z there); it follows both floors and the ramp, from
/// z ≈ 0.55 to z ≈ 3.55 m. The vertical acceleration shows the contacts:
/// jolts of several m/s² at the humps and the ramp's feet and crests, where
/// the commanded spline's stays below 0.3 m/s².
#[test]
fn rover_stays_on_the_floor_and_feels_the_bumps() {
    let s = rover();
    let sim = Simulation::new(&s.sim_config()).unwrap();
    let traj = sim.trajectory();
    let world = sim.world();
    let rest = 0.2 - s.platform.ground_robot.static_deflection_m(9.81) + 0.35;
    let (mut z_lo, mut z_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut worst_level, mut worst_ramp): (f64, f64) = (0.0, 0.0);
    let (mut az_truth, mut az_cmd): (f64, f64) = (0.0, 0.0);
    let mut jolts = 0;
    let mut in_jolt = false;
    let n = (traj.duration_s() / 0.001) as usize;
    for i in 0..n {
        let t = i as f64 * 0.001;
        let x = traj.state_at_s(t);
        let c = traj.commanded_state_at_s(t);
        az_truth = az_truth.max(x.a_imu_in_world.z.abs());
        az_cmd = az_cmd.max(c.a_imu_in_world.z.abs());
        let jolt = x.a_imu_in_world.z.abs() > 3.0;
        if jolt && !in_jolt {
            jolts += 1;
        }
        in_jolt = jolt;
        if i % 20 != 0 {
            continue;
        }
        let p = x.p_imu_in_world;
        z_lo = z_lo.min(p.z);
        z_hi = z_hi.max(p.z);
        let up = x.rot_world_from_imu * Vector3::z();
        let h = world
            .ray_cast(&p, &-Vector3::z(), 5.0)
            .expect("a floor below");
        if up.z > 0.9999 && x.a_imu_in_world.z.abs() < 0.5 {
            worst_level = worst_level.max((h - rest).abs());
        } else if up.z < 0.97 {
            worst_ramp = worst_ramp.max((h * up.z - rest).abs());
        }
    }
    eprintln!(
        "height over the floor: level within {worst_level:.4} m of {rest:.3} m, on the ramp within {worst_ramp:.4} m; z from {z_lo:.3} to {z_hi:.3} m; max |a_z| truth {az_truth:.2} m/s², commanded {az_cmd:.3} m/s²; {jolts} jolts above 3 m/s²"
    );
    assert!(worst_level < 0.01, "off the floor by {worst_level} m");
    assert!(worst_ramp < 0.08, "off the ramp by {worst_ramp} m");
    assert!(z_lo < 0.6 && z_hi > 3.5, "z from {z_lo} to {z_hi}");
    assert!(az_cmd < 0.3, "the command's a_z {az_cmd}");
    assert!(az_truth > 5.0, "no bumps: max |a_z| {az_truth}");
    // Humps A, B and C and the ramp's four kinks, each met by two axles.
    assert!(jolts >= 5, "only {jolts} jolts");
}

/// The rover drives in exactly the world the simulation builds (its clutter
/// keep-out follows the commanded spline, not the driven truth).
#[test]
fn the_drive_sees_the_simulation_world() {
    let s = rover();
    let cfg = s.sim_config();
    let sim = Simulation::new(&cfg).unwrap();
    let world = sim::platform::ground_robot::world_for(&cfg, sim.trajectory()).unwrap();
    assert!(world.objects == sim.world().objects);
    assert!(world.objects.len() > 10);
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

/// The same seed gives the same exported dataset, byte for byte (one lap of
/// `rover_multifloor`); a lighter robot drives another truth (the
/// comparison can fail).
#[test]
fn rover_dataset_is_bit_identical_per_seed() {
    let s = rover();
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
    let mut other = s.clone();
    other.platform.ground_robot.mass_kg = 45.0;
    let other = export(&other, c.path());
    let truth = |files: &[(String, Vec<u8>)]| {
        files
            .iter()
            .find(|f| f.0.ends_with("state_groundtruth_estimate0/data.csv"))
            .map(|f| f.1.clone())
            .expect("the ground truth exported")
    };
    assert!(
        truth(&first) != truth(&other),
        "another robot, the same truth"
    );
}

const ROVER: &str = include_str!("../scenarios/rover_multifloor.toml");

fn rover_with(line: &str) -> String {
    ROVER.replacen(
        "[platform.ground_robot]\n",
        &format!("[platform.ground_robot]\n{line}\n"),
        1,
    )
}

/// A drive that cannot follow is reported (a one-line error naming the
/// field, the time and the tracking error, exit 2), not silently driven:
/// motors too weak for the 17° ramp (48 N of traction where 141 N are
/// needed) stall on it; a top speed below the spline's falls behind; a
/// tilt limit below the ramp's slope reports a tip-over.
#[test]
fn a_drive_that_cannot_follow_is_reported() {
    for (name, text, field, cause) in [
        (
            "weak_motors",
            rover_with("max_wheel_torque_nm = 2.0"),
            "platform.ground_robot.max_wheel_torque_nm",
            "torque limit",
        ),
        (
            "slow_robot",
            ROVER.replace("max_speed_mps = 1.0", "max_speed_mps = 0.5"),
            "platform.ground_robot.max_tracking_error_m",
            "cannot keep to the spline",
        ),
        (
            "tippy_robot",
            rover_with("max_tilt_rad = 0.2"),
            "platform.ground_robot.max_tilt_rad",
            "tipped over",
        ),
    ] {
        let (code, lines) = common::run_rejected(name, &text);
        assert_eq!(code, 2, "{name}: {lines:?}");
        assert_eq!(lines.len(), 1, "{name}: {lines:?}");
        let l = &lines[0];
        let file = format!("{name}.toml");
        for m in [file.as_str(), field, cause, "at t = "] {
            assert!(l.contains(m), "{name}: no `{m}` in {l}");
        }
        eprintln!("{l}");
    }
}
