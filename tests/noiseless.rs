//! Noiseless data: with a perfect IMU and perfect pixels, the estimator started
//! at the true state stays within 1 cm and 0.05° of the truth over the whole of
//! `quick_loop`, for every variant. The estimator is told the nominal noise
//! (its covariance needs some), the simulator produces none.

use estimator::Variant;
use testbed::runner::{self, RunOptions};
use testbed::scenario::Scenario;

#[test]
fn estimators_track_truth_on_noiseless_quick_loop() {
    let nominal = Scenario::builtin();
    let mut noiseless = nominal.clone();
    noiseless.imu.gyroscope_noise_density = 0.0;
    noiseless.imu.gyroscope_random_walk = 0.0;
    noiseless.imu.accelerometer_noise_density = 0.0;
    noiseless.imu.accelerometer_random_walk = 0.0;
    for c in &mut noiseless.cameras {
        c.pixel_noise_px = 0.0;
    }
    let options = RunOptions {
        perturb_initial_state: false,
        calibration: Some(runner::calibration_from_scenario(&nominal)),
        ..RunOptions::default()
    };
    let data = runner::simulate(&noiseless, 0).unwrap();
    for v in Variant::ALL {
        let trace = runner::run_estimator(&noiseless, &data, v, &options);
        assert!(trace.failure.is_none(), "{}: {:?}", v.id(), trace.failure);
        assert!(
            trace.estimate.len() > 1000,
            "{}: only {} frames",
            v.id(),
            trace.estimate.len()
        );
        let mut max_pos: f64 = 0.0;
        let mut max_ori: f64 = 0.0;
        for (e, t) in trace.estimate.iter().zip(&trace.truth) {
            max_pos = max_pos.max((e.p_imu_in_world - t.p_imu_in_world).norm());
            max_ori = max_ori.max(
                (e.rot_world_from_imu.inverse() * t.rot_world_from_imu)
                    .angle()
                    .to_degrees(),
            );
        }
        eprintln!(
            "{}: max position error {max_pos:.2e} m, max orientation error {max_ori:.2e} deg",
            v.id()
        );
        assert!(max_pos < 0.01, "{}: position error {max_pos} m", v.id());
        assert!(
            max_ori < 0.05,
            "{}: orientation error {max_ori} deg",
            v.id()
        );
    }
}
