//! The `[platform]` table: what carries the sensors.

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;

pub use super::ground_config::GroundRobotConfig;

/// What carries the sensor rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PlatformKind {
    /// The rig follows the spline exactly (the spline is the truth).
    #[default]
    Spline,
    /// A rigid-body quadrotor flies the spline with an SE(3) controller; the
    /// truth is its physics state.
    Quadrotor,
    /// A four-wheeled rover drives the spline's horizontal projection over
    /// the world's floors, ramps and humps; the truth is its physics state.
    GroundRobot,
}

/// The `[platform]` table. With `kind = "spline"` nothing else is read and
/// the table is not serialized (scenario identities stay as they were).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlatformConfig {
    /// What carries the rig. Default `spline`.
    pub kind: PlatformKind,
    /// Physics step rate \[Hz\]; its period is rounded to whole ns and must
    /// divide the IMU period. Default 1000 Hz (the floor; 5 physics
    /// steps per 200 Hz IMU sample).
    pub physics_rate_hz: f64,
    /// The quadrotor (`kind = "quadrotor"`).
    pub quadrotor: QuadrotorConfig,
    /// The rover (`kind = "ground_robot"`); not written when default, so
    /// the other kinds serialize as before.
    #[serde(skip_serializing_if = "GroundRobotConfig::is_default")]
    pub ground_robot: GroundRobotConfig,
}

impl Default for PlatformConfig {
    fn default() -> Self {
        Self {
            kind: PlatformKind::Spline,
            physics_rate_hz: 1000.0,
            quadrotor: QuadrotorConfig::default(),
            ground_robot: GroundRobotConfig::default(),
        }
    }
}

impl PlatformConfig {
    /// True for the default table (then it is not serialized).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Physics step \[ns\].
    pub fn step_ns(&self) -> i64 {
        (1e9 / self.physics_rate_hz).round() as i64
    }

    /// Checks every field; `name` is the path prefix (normally `platform`),
    /// `imu_period_ns` the IMU period the physics step must divide.
    pub fn validate(&self, name: &str, imu_period_ns: i64) -> Result<(), ConfigError> {
        if self.kind == PlatformKind::Spline {
            return Ok(());
        }
        let field = format!("{name}.physics_rate_hz");
        if !self.physics_rate_hz.is_finite() || self.physics_rate_hz < 1000.0 {
            return Err(ConfigError::new(
                field,
                format!("must be >= 1000 Hz, got {}", self.physics_rate_hz),
            ));
        }
        if self.physics_rate_hz > 20_000.0 {
            return Err(ConfigError::new(
                field,
                format!("must be <= 20000 Hz, got {}", self.physics_rate_hz),
            ));
        }
        let step = self.step_ns();
        if imu_period_ns % step != 0 {
            return Err(ConfigError::new(
                field,
                format!("its period {step} ns must divide the IMU period {imu_period_ns} ns"),
            ));
        }
        if self.kind == PlatformKind::GroundRobot {
            return self.ground_robot.validate(&format!("{name}.ground_robot"));
        }
        self.quadrotor.validate(&format!("{name}.quadrotor"))?;
        let f_vib = self.quadrotor.vibration_frequency_hz;
        if f_vib > self.physics_rate_hz / 4.0 {
            return Err(ConfigError::new(
                format!("{name}.quadrotor.vibration_frequency_hz"),
                format!(
                    "must be <= a quarter of physics_rate_hz ({} Hz) so the physics resolves it, got {f_vib}",
                    self.physics_rate_hz / 4.0
                ),
            ));
        }
        Ok(())
    }
}

/// A quadrotor in `+` configuration: rotors on the body x and y axes at
/// `arm_length_m`, thrust along body z (up), rotors 1 and 3 (on ±x) turning
/// the other way from 2 and 4 (on ±y). The IMU frame is the body frame, at
/// the centre of mass.
///
/// The airframe and the gains are the numerical example of Lee, Leok and
/// McClamroch, "Geometric tracking control of a quadrotor UAV on SE(3)",
/// CDC 2010 (arXiv:1003.2005), §V, unless a field says otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QuadrotorConfig {
    /// Mass \[kg\]. Default 4.34 (Lee et al. 2010, §V).
    pub mass_kg: f64,
    /// Principal moments of inertia about body x, y, z [kg m²].
    /// Default [0.0820, 0.0845, 0.1377] (Lee et al. 2010, §V).
    pub inertia_kg_m2: [f64; 3],
    /// Distance from the centre of mass to each rotor \[m\]. Default 0.315
    /// (Lee et al. 2010, §V).
    pub arm_length_m: f64,
    /// Rotor drag torque per unit thrust `c_τf` \[m\]. Default 0.016 (RotorS,
    /// Furrer et al. 2016, the AscTec Firefly model's `momentConstant`;
    /// Lee et al.'s 8.004e-4 leaves too little yaw authority to turn with
    /// the heading at 3 m/s).
    pub yaw_moment_per_thrust_m: f64,
    /// Largest thrust of one rotor \[N\]. Default 26.6: a thrust-to-weight
    /// ratio of 2.5 (4 x 26.6 N / (4.34 kg x 9.81)), inside the 2 to 3 that
    /// multicopter design guides recommend (Quan, "Introduction to
    /// Multicopter Design and Control", Springer 2017, ch. 4).
    pub max_rotor_thrust_n: f64,
    /// First-order time constant from commanded to produced rotor thrust
    /// \[s\]. Default 0.0125 (RotorS, Furrer et al. 2016, the AscTec Firefly
    /// model's `timeConstantUp`).
    pub motor_time_constant_s: f64,
    /// Rotor drag `F_d = -m R D Rᵀ v`, diagonal `D` in body x, y, z [1/s].
    /// Default [0.5, 0.5, 0.0]: the order Faessler, Franchi and Scaramuzza
    /// identified ("Differential flatness of quadrotor dynamics subject to
    /// rotor drag", RA-L 2018: ≈ 0.4 to 0.55 s⁻¹ in x and y, z neglected).
    pub drag_per_s: [f64; 3],
    /// Position gain `k_x` per kg of mass [N/m/kg] (`k_x = 16 m`).
    /// Default 16 (Lee et al. 2010, §V).
    pub position_gain: f64,
    /// Velocity gain `k_v` per kg of mass [N s/m/kg] (`k_v = 5.6 m`).
    /// Default 5.6 (Lee et al. 2010, §V).
    pub velocity_gain: f64,
    /// Attitude gain `k_R` [N m/rad]. Default 8.81 (Lee et al. 2010, §V).
    pub attitude_gain: f64,
    /// Angular-rate gain `k_Ω` [N m s/rad]. Default 2.54 (Lee et al. 2010, §V).
    pub rate_gain: f64,
    /// Rotor vibration: amplitude of the sinusoidal specific force it adds on
    /// each body axis [m/s²]. Default 2.0: a well-isolated autopilot, well
    /// below the 30 m/s² that ArduPilot's "Measuring Vibration" guide calls
    /// the acceptable limit of its vibration metric. 0 turns it off.
    pub vibration_accel_mps2: f64,
    /// Rotor vibration frequency \[Hz\]. Default 83: the once-per-revolution
    /// imbalance of a propeller at about 5000 rpm, the hover speed of the
    /// 10 to 12 inch propellers an airframe of this mass carries (APC
    /// propeller performance data). At most a quarter of the physics rate.
    pub vibration_frequency_hz: f64,
    /// Tracking error at which the flight is declared failed \[m\]: the
    /// controller cannot follow the spline. Default 0.5 m.
    pub max_tracking_error_m: f64,
}

impl Default for QuadrotorConfig {
    fn default() -> Self {
        Self {
            mass_kg: 4.34,
            inertia_kg_m2: [0.0820, 0.0845, 0.1377],
            arm_length_m: 0.315,
            yaw_moment_per_thrust_m: 0.016,
            max_rotor_thrust_n: 26.6,
            motor_time_constant_s: 0.0125,
            drag_per_s: [0.5, 0.5, 0.0],
            position_gain: 16.0,
            velocity_gain: 5.6,
            attitude_gain: 8.81,
            rate_gain: 2.54,
            vibration_accel_mps2: 2.0,
            vibration_frequency_hz: 83.0,
            max_tracking_error_m: 0.5,
        }
    }
}

fn positive(field: String, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(field, format!("must be > 0, got {v}")))
    }
}

fn non_negative(field: String, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(field, format!("must be >= 0, got {v}")))
    }
}

impl QuadrotorConfig {
    /// Checks every field; `name` is the path prefix (`platform.quadrotor`).
    pub fn validate(&self, name: &str) -> Result<(), ConfigError> {
        let f = |s: &str| format!("{name}.{s}");
        positive(f("mass_kg"), self.mass_kg)?;
        for (i, j) in self.inertia_kg_m2.iter().enumerate() {
            positive(format!("{name}.inertia_kg_m2[{i}]"), *j)?;
        }
        let [a, b, c] = self.inertia_kg_m2;
        if a + b < c || b + c < a || a + c < b {
            return Err(ConfigError::new(
                f("inertia_kg_m2"),
                format!("principal moments {a}, {b}, {c} violate the triangle inequality"),
            ));
        }
        positive(f("arm_length_m"), self.arm_length_m)?;
        positive(f("yaw_moment_per_thrust_m"), self.yaw_moment_per_thrust_m)?;
        positive(f("max_rotor_thrust_n"), self.max_rotor_thrust_n)?;
        positive(f("motor_time_constant_s"), self.motor_time_constant_s)?;
        for (i, d) in self.drag_per_s.iter().enumerate() {
            non_negative(format!("{name}.drag_per_s[{i}]"), *d)?;
        }
        positive(f("position_gain"), self.position_gain)?;
        positive(f("velocity_gain"), self.velocity_gain)?;
        positive(f("attitude_gain"), self.attitude_gain)?;
        positive(f("rate_gain"), self.rate_gain)?;
        non_negative(f("vibration_accel_mps2"), self.vibration_accel_mps2)?;
        positive(f("vibration_frequency_hz"), self.vibration_frequency_hz)?;
        positive(f("max_tracking_error_m"), self.max_tracking_error_m)?;
        Ok(())
    }

    /// The hover thrust of one rotor as a fraction of its limit.
    pub fn hover_fraction(&self, gravity_mps2: f64) -> f64 {
        self.mass_kg * gravity_mps2 / (4.0 * self.max_rotor_thrust_n)
    }
}
