//! `trajectory.rest_start_s`: the rig stands still (IMU and cameras running),
//! then ramps smoothly onto the same path; off by default, and then the
//! trajectory, the world and every stream are the same bits as without it.

mod common;

use sim::Simulation;
use sim::trajectory::REST_RAMP_S;

fn with_rest(rest_s: f64) -> Simulation {
    let mut cfg = common::scenario("quick_loop");
    cfg.trajectory.laps = 1;
    cfg.trajectory.rest_start_s = rest_s;
    Simulation::new(&cfg).unwrap()
}

#[test]
fn rest_start_off_by_default_is_bit_identical() {
    let mut cfg = common::scenario("quick_loop");
    cfg.trajectory.laps = 1;
    assert_eq!(cfg.trajectory.rest_start_s, 0.0);
    let a = Simulation::new(&cfg).unwrap();
    let b = with_rest(0.0);
    assert_eq!(a.imu_stream().samples, b.imu_stream().samples);
    assert_eq!(a.camera_frames(), b.camera_frames());
    // Not serialized at its default, so scenario identities do not move.
    let text = toml::to_string(&cfg).unwrap();
    assert!(!text.contains("rest_start_s"), "{text}");
}

#[test]
fn rig_stands_still_then_joins_the_same_path() {
    let rest = 3.0;
    let moving = with_rest(0.0);
    let resting = with_rest(rest);
    let (tm, tr) = (moving.trajectory(), resting.trajectory());
    let extra = rest + 0.5 * REST_RAMP_S;
    assert!((tr.duration_s() - tm.duration_s() - extra).abs() < 1e-8);
    // The world and its landmarks do not depend on the rest.
    assert_eq!(moving.landmarks(), resting.landmarks());
    let start = tm.state_at_s(0.0);
    for k in 0..=30 {
        let s = tr.state_at_s(k as f64 * rest / 30.0);
        assert_eq!(s.p_imu_in_world, start.p_imu_in_world);
        assert_eq!(s.rot_world_from_imu, start.rot_world_from_imu);
        assert_eq!(s.v_imu_in_world.norm(), 0.0);
        assert_eq!(s.a_imu_in_world.norm(), 0.0);
        assert_eq!(s.omega_imu.norm(), 0.0);
    }
    // After the ramp: the moving path, shifted by rest + ramp / 2.
    for t in [rest + REST_RAMP_S + 0.01, 10.0, 20.0] {
        let a = tr.state_at_s(t);
        let b = tm.state_at_s(t - extra);
        assert!((a.p_imu_in_world - b.p_imu_in_world).norm() < 1e-9, "{t}");
        assert!((a.v_imu_in_world - b.v_imu_in_world).norm() < 1e-9, "{t}");
    }
    // During the ramp the derivatives are consistent (central differences).
    let h = 1e-5;
    for k in 0..=10 {
        let t = rest + REST_RAMP_S * k as f64 / 10.0;
        let s = tr.state_at_s(t);
        let (sp, sm) = (tr.state_at_s(t + h), tr.state_at_s(t - h));
        let v = (sp.p_imu_in_world - sm.p_imu_in_world) / (2.0 * h);
        let a = (sp.v_imu_in_world - sm.v_imu_in_world) / (2.0 * h);
        assert!((v - s.v_imu_in_world).norm() < 1e-5, "v at {t}");
        assert!((a - s.a_imu_in_world).norm() < 1e-3, "a at {t}");
        let dr =
            (sm.rot_world_from_imu.inverse() * sp.rot_world_from_imu).scaled_axis() / (2.0 * h);
        assert!((dr - s.omega_imu).norm() < 1e-4, "omega at {t}");
    }
}

#[test]
fn imu_at_rest_measures_gravity_and_cameras_run() {
    let rest = 2.0;
    let sim = with_rest(rest);
    let imu = sim.imu_stream();
    let at_rest: Vec<_> = imu
        .samples
        .iter()
        .filter(|m| (m.t_ns as f64) < rest * 1e9)
        .collect();
    assert!(at_rest.len() >= 399, "{}", at_rest.len());
    let n = at_rest.len() as f64;
    let mean_a = at_rest
        .iter()
        .map(|m| m.accel)
        .sum::<nalgebra::Vector3<f64>>()
        / n;
    let mean_w = at_rest
        .iter()
        .map(|m| m.gyro)
        .sum::<nalgebra::Vector3<f64>>()
        / n;
    assert!((mean_a.norm() - 9.81).abs() < 0.01, "{}", mean_a.norm());
    assert!(mean_w.norm() < 2e-3, "{}", mean_w.norm());
    let frames_at_rest = sim
        .camera_frames()
        .iter()
        .filter(|f| (f.t_ns as f64) < rest * 1e9)
        .count();
    assert!(frames_at_rest >= 39, "{frames_at_rest}");
}

#[test]
fn bad_rest_start_names_the_field() {
    for v in [-1.0, f64::NAN, 1e9] {
        let mut cfg = common::scenario("quick_loop");
        cfg.trajectory.rest_start_s = v;
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("trajectory.rest_start_s"), "{v}: {e}");
    }
}
