//! Shared by the physics-platform tests (`platform_quadrotor`,
//! `platform_ground_robot`): a noiseless IMU and its RK4 integration
//! against a truth.
#![allow(dead_code)] // not every test file that includes `common` uses it

use estimator::ImuState;
use estimator::propagation::rk4_step;
use nalgebra::Vector3;
use sim::ImuStream;
use testbed::scenario::Scenario;

/// `s` with every IMU noise density and random walk at zero.
pub fn noiseless(mut s: Scenario) -> Scenario {
    s.imu.gyroscope_noise_density = 0.0;
    s.imu.gyroscope_random_walk = 0.0;
    s.imu.accelerometer_noise_density = 0.0;
    s.imu.accelerometer_random_walk = 0.0;
    s
}

/// Largest position \[m\] and orientation \[rad\] error of the RK4 integration
/// of `imu` over windows of `window` samples, each started from `truth` at
/// its first sample and compared with `truth` at every later sample.
pub fn integration_error(
    imu: &ImuStream,
    truth: &dyn Fn(i64) -> sim::RigState,
    window: usize,
    g: Vector3<f64>,
) -> (f64, f64) {
    let (mut dp, mut dr): (f64, f64) = (0.0, 0.0);
    let s = &imu.samples;
    for start in (0..s.len() - window).step_by(window) {
        let t0 = truth(s[start].t_ns);
        let mut x = ImuState {
            t_ns: s[start].t_ns,
            rot_world_from_imu: t0.rot_world_from_imu,
            p_imu_in_world: t0.p_imu_in_world,
            v_imu_in_world: t0.v_imu_in_world,
            gyro_bias: Vector3::zeros(),
            accel_bias: Vector3::zeros(),
        };
        for k in start..start + window {
            let (a, b) = (&s[k], &s[k + 1]);
            let dt = (b.t_ns - a.t_ns) as f64 * 1e-9;
            x = rk4_step(&x, &a.gyro, &a.accel, &b.gyro, &b.accel, dt, &g);
            let t = truth(b.t_ns);
            dp = dp.max((x.p_imu_in_world - t.p_imu_in_world).norm());
            dr = dr.max(x.rot_world_from_imu.angle_to(&t.rot_world_from_imu));
        }
    }
    (dp, dr)
}
