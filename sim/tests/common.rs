//! Shared helpers for the integration tests.
#![allow(dead_code)]

use sim::SimConfig;

/// Reads a scenario file from the workspace `scenarios/` folder.
pub fn scenario(name: &str) -> SimConfig {
    let path = format!("{}/../scenarios/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    let src = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    SimConfig::from_scenario_toml(&src).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// The quick_loop scenario with all IMU noise switched off (biases stay at
/// their initial values).
pub fn quick_loop_noiseless_imu() -> SimConfig {
    let mut cfg = scenario("quick_loop");
    cfg.imu.gyroscope_noise_density = 0.0;
    cfg.imu.gyroscope_random_walk = 0.0;
    cfg.imu.accelerometer_noise_density = 0.0;
    cfg.imu.accelerometer_random_walk = 0.0;
    cfg
}
