//! Checks that go beyond each table's own range checks: values the simulator
//! accepts but that would make the estimator refuse its configuration, a
//! camera that can see nothing, or a hand-held shake no real IMU could
//! measure. Each failure names the field.

use super::Scenario;

/// Largest peak angular rate the shake may imply [rad/s]: 35 rad/s is about
/// 2000 °/s, the largest full-scale range of common MEMS gyroscopes (e.g.
/// ±2000 °/s on the Bosch BMI088 and TDK ICM-42688 datasheets). A faster
/// shake would saturate any such gyro, and its samples would be garbage.
pub const MAX_SHAKE_RATE_RADPS: f64 = 35.0;

/// Largest peak acceleration the shake may imply [m/s²]: 16 g, the largest
/// full-scale range of common MEMS accelerometers (±16 g on the same
/// datasheets, e.g. ADXL345, BMI088).
pub const MAX_SHAKE_ACCEL_MPS2: f64 = 16.0 * 9.81;

/// Peak first and second derivative per axis of the simulator's shake with
/// amplitude `amp` and base frequency `f_hz`, per unit of amplitude summed
/// over its harmonics (`sim::trajectory::SHAKE_WEIGHTS` × `SHAKE_HARMONICS`).
fn shake_peaks(amp: f64, f_hz: f64) -> (f64, f64) {
    let w = std::f64::consts::TAU * f_hz;
    let (mut d1, mut d2) = (0.0, 0.0);
    for k in 0..3 {
        let wk = w * sim::trajectory::SHAKE_HARMONICS[k];
        d1 += sim::trajectory::SHAKE_WEIGHTS[k] * wk;
        d2 += sim::trajectory::SHAKE_WEIGHTS[k] * wk * wk;
    }
    // The norm over three axes is at most √3 times the per-axis peak.
    (amp * d1 * 3f64.sqrt(), amp * d2 * 3f64.sqrt())
}

/// The shake must be sampled properly by the IMU (its highest harmonic at
/// most half the Nyquist frequency, i.e. a quarter of `imu.rate_hz`) and
/// stay within a MEMS IMU's full scale.
fn check_shake(s: &Scenario) -> Result<(), (String, String)> {
    let t = &s.trajectory;
    if t.shake_position_m == 0.0 && t.shake_rotation_rad == 0.0 {
        return Ok(());
    }
    let top = t.shake_frequency_hz * sim::trajectory::SHAKE_HARMONICS[2];
    if top > s.imu.rate_hz / 4.0 {
        return Err((
            "trajectory.shake_frequency_hz".into(),
            format!(
                "its highest harmonic ({top:.4e} Hz) must be at most half the IMU's Nyquist frequency ({} Hz)",
                s.imu.rate_hz / 4.0
            ),
        ));
    }
    let (rate, _) = shake_peaks(t.shake_rotation_rad, t.shake_frequency_hz);
    if rate > MAX_SHAKE_RATE_RADPS {
        let field = if t.shake_rotation_rad > 1.0 {
            "trajectory.shake_rotation_rad"
        } else {
            "trajectory.shake_frequency_hz"
        };
        return Err((
            field.into(),
            format!(
                "the shake would turn at up to {rate:.4e} rad/s (limit {MAX_SHAKE_RATE_RADPS} rad/s, a MEMS gyro's 2000 °/s full scale)"
            ),
        ));
    }
    let (_, accel) = shake_peaks(t.shake_position_m, t.shake_frequency_hz);
    if accel > MAX_SHAKE_ACCEL_MPS2 {
        let field = if t.shake_position_m > 1.0 {
            "trajectory.shake_position_m"
        } else {
            "trajectory.shake_frequency_hz"
        };
        return Err((
            field.into(),
            format!(
                "the shake would accelerate at up to {accel:.4e} m/s² (limit {MAX_SHAKE_ACCEL_MPS2:.1} m/s², a MEMS accelerometer's 16 g full scale)"
            ),
        ));
    }
    Ok(())
}

/// A camera must be able to see something: landmarks exist and lie between
/// its smallest depth and its range.
fn check_visibility(s: &Scenario) -> Result<(), (String, String)> {
    if s.world.landmark_count == 0 {
        return Err((
            "world.landmark_count".into(),
            "must be >= 1 (no camera would ever see a feature)".into(),
        ));
    }
    for (i, c) in s.cameras.iter().enumerate() {
        if c.max_range_m <= c.min_depth_m {
            return Err((
                format!("cameras[{i}].max_range_m"),
                format!(
                    "must exceed min_depth_m ({} m), got {} m: the camera would see nothing",
                    c.min_depth_m, c.max_range_m
                ),
            ));
        }
    }
    Ok(())
}

/// The scenario field behind a `Calibration::validate` message
/// (`gravity_mps2 must be > 0`, `imu.x must ...`, `camera 1: pixel_noise_px ...`).
fn calibration_field(message: &str) -> String {
    if let Some(rest) = message.strip_prefix("camera ") {
        let (index, what) = rest.split_once(':').unwrap_or((rest, ""));
        let what = what.trim();
        let key = if what.contains("intrinsics") {
            "intrinsics"
        } else {
            what.split_whitespace().next().unwrap_or("")
        };
        return format!("cameras[{index}].{key}");
    }
    if message.starts_with("gravity_mps2") {
        return "imu.gravity_mps2".into();
    }
    if message.starts_with("no cameras") {
        return "cameras".into();
    }
    message
        .split_whitespace()
        .next()
        .unwrap_or("calibration")
        .to_string()
}

/// Everything `estimator::Estimator::new` would refuse, checked on the
/// calibration the runner builds (`runner::calibration_from_scenario`).
fn check_estimator_inputs(s: &Scenario) -> Result<(), (String, String)> {
    crate::runner::calibration_from_scenario(s)
        .validate()
        .map_err(|m| {
            (
                calibration_field(&m),
                format!("the estimator refuses it: {m}"),
            )
        })
}

/// The checks of this module, in order; the first failure is returned.
pub(super) fn check(s: &Scenario) -> Result<(), (String, String)> {
    check_visibility(s)?;
    check_estimator_inputs(s)?;
    check_shake(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibration_messages_map_to_fields() {
        assert_eq!(
            calibration_field("camera 1: pixel_noise_px must be > 0"),
            "cameras[1].pixel_noise_px"
        );
        assert_eq!(
            calibration_field("camera 0: bad intrinsics"),
            "cameras[0].intrinsics"
        );
        assert_eq!(
            calibration_field("gravity_mps2 must be > 0"),
            "imu.gravity_mps2"
        );
        assert_eq!(
            calibration_field("imu.gyroscope_random_walk must be finite and ≥ 0"),
            "imu.gyroscope_random_walk"
        );
    }

    #[test]
    fn shipped_shakes_are_far_inside_the_limits() {
        let (rate, accel) = shake_peaks(0.04, 0.9);
        assert!(rate < MAX_SHAKE_RATE_RADPS / 10.0, "{rate}");
        let (_, accel_p) = shake_peaks(0.03, 0.9);
        assert!(accel_p < MAX_SHAKE_ACCEL_MPS2 / 10.0, "{accel} {accel_p}");
    }
}
