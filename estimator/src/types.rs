//! Sensor data, calibration and state types shared with callers.
//!
//! Frame names follow `<target>_from_<source>`: `rot_world_from_imu` maps
//! IMU-frame vectors into the world frame, `imu_from_cam` maps camera-frame
//! points into the IMU frame. Positions are `p_<what>_in_<frame>`.

use nalgebra::{Isometry3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// One IMU sample. `gyro` in rad/s, `accel` (specific force) in m/s², both in
/// the IMU frame: `ω_m = ω + b_g + n_g`, `a_m = Rᵀ(a_world − g) + b_a + n_a`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImuMeasurement {
    /// IMU-clock timestamp in nanoseconds.
    pub t_ns: i64,
    /// Measured angular velocity (rad/s).
    pub gyro: Vector3<f64>,
    /// Measured specific force (m/s²).
    pub accel: Vector3<f64>,
}

/// One feature observation in one image.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FeatureObservation {
    /// Track id given by the front end (globally consistent ids enable
    /// [`crate::FeatureIdRetrieval`]).
    pub id: u64,
    /// Raw (distorted) pixel coordinates.
    pub uv: Vector2<f64>,
}

/// All observations of one (possibly multi-camera) image.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraFrame {
    /// Camera-clock timestamp (ns): `t_imu = t_cam − time_offset_s` of camera 0.
    pub t_ns: i64,
    /// Observations per camera; index = camera index (mono: one entry).
    pub cameras: Vec<Vec<FeatureObservation>>,
}

/// IMU noise in Kalibr's convention (continuous-time densities).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImuNoise {
    /// Gyroscope white noise density (rad/s/√Hz).
    pub gyroscope_noise_density: f64,
    /// Gyroscope bias random walk (rad/s²/√Hz).
    pub gyroscope_random_walk: f64,
    /// Accelerometer white noise density (m/s²/√Hz).
    pub accelerometer_noise_density: f64,
    /// Accelerometer bias random walk (m/s³/√Hz).
    pub accelerometer_random_walk: f64,
}

/// Lens distortion applied to normalized image coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum Distortion {
    /// OpenCV radial-tangential (plumb bob) with `k1, k2, p1, p2`.
    Radtan {
        /// Radial coefficient of r².
        k1: f64,
        /// Radial coefficient of r⁴.
        k2: f64,
        /// First tangential coefficient.
        p1: f64,
        /// Second tangential coefficient.
        p2: f64,
    },
    /// Kannala-Brandt / OpenCV fisheye `θ_d = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸)`.
    Equidistant {
        /// Coefficient of θ³.
        k1: f64,
        /// Coefficient of θ⁵.
        k2: f64,
        /// Coefficient of θ⁷.
        k3: f64,
        /// Coefficient of θ⁹.
        k4: f64,
    },
}

/// Calibration of one camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraCalibration {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Pinhole intrinsics `[fx, fy, cx, cy]` (px).
    pub intrinsics: [f64; 4],
    /// Distortion model on normalized coordinates.
    pub distortion: Distortion,
    /// Camera pose in the IMU frame (maps camera points into the IMU frame).
    pub imu_from_cam: Isometry3<f64>,
    /// Pixel measurement noise standard deviation (px).
    pub pixel_noise_px: f64,
    /// Camera stamp minus IMU-clock time (s): `t_imu = t_cam − time_offset_s`.
    pub time_offset_s: f64,
}

/// Everything the estimator knows about the sensor rig.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// IMU noise densities.
    pub imu: ImuNoise,
    /// Gravity magnitude (m/s²); the world gravity vector is `[0, 0, −g]`.
    pub gravity_mps2: f64,
    /// Cameras, by index (mono: one, stereo: two).
    pub cameras: Vec<CameraCalibration>,
}

impl Calibration {
    /// World gravity vector `[0, 0, −gravity_mps2]`.
    pub fn gravity(&self) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, -self.gravity_mps2)
    }

    /// What the estimator needs of a calibration: at least one camera,
    /// gravity > 0, finite non-negative IMU noise, positive finite focal
    /// lengths, a finite principal point and time offset, pixel noise > 0.
    /// The error names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.cameras.is_empty() {
            return Err("no cameras".into());
        }
        if !(self.gravity_mps2.is_finite() && self.gravity_mps2 > 0.0) {
            return Err("gravity_mps2 must be > 0".into());
        }
        let n = &self.imu;
        for (name, v) in [
            ("gyroscope_noise_density", n.gyroscope_noise_density),
            ("gyroscope_random_walk", n.gyroscope_random_walk),
            ("accelerometer_noise_density", n.accelerometer_noise_density),
            ("accelerometer_random_walk", n.accelerometer_random_walk),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("imu.{name} must be finite and ≥ 0"));
            }
        }
        for (i, c) in self.cameras.iter().enumerate() {
            let [fx, fy, cx, cy] = c.intrinsics;
            if !(fx > 0.0
                && fy > 0.0
                && cx.is_finite()
                && cy.is_finite()
                && fx.is_finite()
                && fy.is_finite())
            {
                return Err(format!("camera {i}: bad intrinsics"));
            }
            if !(c.pixel_noise_px.is_finite() && c.pixel_noise_px > 0.0) {
                return Err(format!("camera {i}: pixel_noise_px must be > 0"));
            }
            if !c.time_offset_s.is_finite() {
                return Err(format!("camera {i}: time_offset_s not finite"));
            }
        }
        Ok(())
    }
}

/// The IMU navigation state.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImuState {
    /// IMU-clock time of the state (ns).
    pub t_ns: i64,
    /// Orientation mapping IMU vectors into the world frame.
    pub rot_world_from_imu: UnitQuaternion<f64>,
    /// IMU position in the world frame (m).
    pub p_imu_in_world: Vector3<f64>,
    /// IMU velocity in the world frame (m/s).
    pub v_imu_in_world: Vector3<f64>,
    /// Gyroscope bias (rad/s).
    pub gyro_bias: Vector3<f64>,
    /// Accelerometer bias (m/s²).
    pub accel_bias: Vector3<f64>,
}

impl ImuState {
    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        let q = self.rot_world_from_imu.coords;
        q.iter()
            .chain(self.p_imu_in_world.iter())
            .chain(self.v_imu_in_world.iter())
            .chain(self.gyro_bias.iter())
            .chain(self.accel_bias.iter())
            .all(|x| x.is_finite())
    }
}
