//! Spline continuity (C² across knots, including the closing knot) and
//! analytic derivatives vs finite differences, for the position spline, the
//! SO(3) spline and the full trajectory (shake included).

mod common;

use nalgebra::{UnitQuaternion, Vector3};
use proptest::prelude::*;
use sim::spline::{PeriodicCubicSpline, So3BSpline};
use sim::{Simulation, Trajectory};

fn spline_from(points: &[[f64; 3]], speed: f64) -> PeriodicCubicSpline {
    let p: Vec<Vector3<f64>> = points.iter().map(|w| Vector3::from(*w)).collect();
    let n = p.len();
    let h: Vec<f64> = (0..n)
        .map(|i| (p[(i + 1) % n] - p[i]).norm() / speed)
        .collect();
    PeriodicCubicSpline::new(&p, &h).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    /// Interpolation and C0/C1/C2 continuity at every knot (including the
    /// wrap-around), for random waypoint loops.
    #[test]
    fn position_spline_interpolates_and_is_c2(
        pts in prop::collection::vec(prop::array::uniform3(-5.0f64..5.0), 3..12),
        speed in 0.3f64..3.0,
    ) {
        // Skip loops with (nearly) coincident consecutive points.
        let n = pts.len();
        for i in 0..n {
            let d = (Vector3::from(pts[(i + 1) % n]) - Vector3::from(pts[i])).norm();
            prop_assume!(d > 0.2);
        }
        let s = spline_from(&pts, speed);
        let k = s.knots_s().to_vec();
        for i in 0..n {
            let h = k[i + 1] - k[i];
            let end = s.eval_segment(i, h);
            let start = s.eval_segment((i + 1) % n, 0.0);
            let scale = 1.0 + end.a.norm();
            prop_assert!((end.p - Vector3::from(pts[(i + 1) % n])).norm() < 1e-9);
            prop_assert!((s.eval_segment(i, 0.0).p - Vector3::from(pts[i])).norm() < 1e-9);
            prop_assert!((end.p - start.p).norm() < 1e-9);
            prop_assert!((end.v - start.v).norm() < 1e-9 * scale);
            prop_assert!((end.a - start.a).norm() < 1e-8 * scale);
        }
    }
}

#[test]
fn position_spline_derivatives_match_finite_differences() {
    let cfg = common::scenario("quick_loop");
    let s = spline_from(&cfg.trajectory.waypoints, cfg.trajectory.speed_mps);
    let h = 1e-5;
    let mut worst = [0.0f64; 3];
    for i in 0..500 {
        let t = 0.0371 + i as f64 * s.period_s() / 500.0;
        let k = s.eval(t);
        let (kp, km) = (s.eval(t + h), s.eval(t - h));
        worst[0] = worst[0].max(((kp.p - km.p) / (2.0 * h) - k.v).norm());
        worst[1] = worst[1].max(((kp.v - km.v) / (2.0 * h) - k.a).norm());
        worst[2] = worst[2].max(((kp.a - km.a) / (2.0 * h) - k.j).norm());
    }
    println!(
        "max |FD - analytic|: v {:.2e}, a {:.2e}, jerk {:.2e}",
        worst[0], worst[1], worst[2]
    );
    assert!(worst[0] < 1e-7 && worst[1] < 1e-7, "{worst:?}");
    // Jerk is piecewise constant; FD across a knot would differ, the sampled
    // times avoid knots by far more than h.
    assert!(worst[2] < 1e-5, "{worst:?}");
    // Negative control: the spline is not C3 (jerk jumps somewhere).
    let k = s.knots_s();
    let jump = (0..s.segments())
        .map(|i| {
            (s.eval_segment(i, k[i + 1] - k[i]).j - s.eval_segment((i + 1) % s.segments(), 0.0).j)
                .norm()
        })
        .fold(0.0, f64::max);
    assert!(jump > 1e-3, "jerk jump {jump}");
}

fn so3_test_spline() -> So3BSpline {
    let knots: Vec<UnitQuaternion<f64>> = (0..20)
        .map(|j| {
            let t = j as f64 * 0.1;
            UnitQuaternion::from_euler_angles(
                0.3 * (2.0 * t).sin(),
                0.2 * t.cos(),
                0.9 * t + 0.1 * (5.0 * t).sin(),
            )
        })
        .collect();
    So3BSpline::new(knots, 0.0, 0.1).unwrap()
}

#[test]
fn so3_spline_is_continuous_with_continuous_rate() {
    let s = so3_test_spline();
    let nseg = ((s.end_s() - s.start_s()) / s.dt_s()).round() as usize;
    for i in 0..nseg - 1 {
        let (r0, w0) = s.eval_segment(i, 1.0);
        let (r1, w1) = s.eval_segment(i + 1, 0.0);
        assert!((r0.inverse() * r1).angle() < 1e-12, "R jump at knot {i}");
        assert!(
            (w0 - w1).norm() < 1e-10,
            "omega jump at knot {i}: {}",
            (w0 - w1).norm()
        );
        // Angular acceleration (FD inside each segment) is continuous too (C²).
        let e = 1e-4;
        let dw0 = (s.eval_segment(i, 1.0).1 - s.eval_segment(i, 1.0 - e).1) / (e * s.dt_s());
        let dw1 = (s.eval_segment(i + 1, e).1 - s.eval_segment(i + 1, 0.0).1) / (e * s.dt_s());
        assert!(
            (dw0 - dw1).norm() < 1e-2 * (1.0 + dw0.norm()),
            "alpha jump at knot {i}: {dw0} vs {dw1}"
        );
    }
}

#[test]
fn so3_spline_rate_matches_finite_differences() {
    let s = so3_test_spline();
    let h = 1e-6;
    let mut worst: f64 = 0.0;
    let mut t = s.start_s() + 0.013;
    while t < s.end_s() - 0.01 {
        let (r, w) = s.eval(t);
        let (rp, _) = s.eval(t + h);
        let (rm, _) = s.eval(t - h);
        let _ = r;
        let w_fd = (rm.inverse() * rp).scaled_axis() / (2.0 * h);
        worst = worst.max((w_fd - w).norm());
        t += 0.0173;
    }
    println!("SO(3) spline max |w_fd - w| = {worst:.2e} rad/s");
    assert!(worst < 1e-7, "{worst}");
}

fn check_trajectory_derivatives(tr: &Trajectory) -> (f64, f64, f64) {
    let h = 1e-5;
    let (mut ev, mut ea, mut ew) = (0.0f64, 0.0f64, 0.0f64);
    let n = 2000;
    for i in 0..n {
        let t = 0.011 + i as f64 * (tr.duration_s() - 0.03) / n as f64;
        let s = tr.state_at_s(t);
        let (sp, sm) = (tr.state_at_s(t + h), tr.state_at_s(t - h));
        ev =
            ev.max(((sp.p_imu_in_world - sm.p_imu_in_world) / (2.0 * h) - s.v_imu_in_world).norm());
        ea =
            ea.max(((sp.v_imu_in_world - sm.v_imu_in_world) / (2.0 * h) - s.a_imu_in_world).norm());
        let w_fd =
            (sm.rot_world_from_imu.inverse() * sp.rot_world_from_imu).scaled_axis() / (2.0 * h);
        ew = ew.max((w_fd - s.omega_imu).norm());
    }
    (ev, ea, ew)
}

/// The full trajectory (spline + shake + SO(3) spline + analytic shake
/// rotation): v, a and omega are the derivatives of p, v and R.
#[test]
fn trajectory_derivatives_match_finite_differences() {
    let cfg = common::scenario("quick_loop");
    let sim = Simulation::new(&cfg).unwrap();
    let (ev, ea, ew) = check_trajectory_derivatives(sim.trajectory());
    println!("trajectory max |FD - analytic|: v {ev:.2e} m/s, a {ea:.2e} m/s^2, w {ew:.2e} rad/s");
    assert!(ev < 1e-7 && ea < 1e-6 && ew < 1e-7, "{ev} {ea} {ew}");
}

/// The trajectory is periodic in position (without shake) and covers laps.
#[test]
fn laps_repeat_the_path() {
    let mut cfg = common::scenario("quick_loop");
    cfg.trajectory.shake_position_m = 0.0;
    let sim = Simulation::new(&cfg).unwrap();
    let tr = sim.trajectory();
    let lap = tr.lap_s();
    assert!((tr.duration_s() - lap * cfg.trajectory.laps as f64).abs() < 1e-8);
    for t in [0.3, 2.7, 9.1] {
        let a = tr.state_at_s(t).p_imu_in_world;
        let b = tr.state_at_s(t + 2.0 * lap).p_imu_in_world;
        assert!((a - b).norm() < 1e-9);
    }
    // Chord-length knots: the mean speed is close to the nominal speed.
    let mean = sim.distance_m() / sim.duration_s();
    assert!(
        (mean / cfg.trajectory.speed_mps - 1.0).abs() < 0.1,
        "mean speed {mean}"
    );
}
