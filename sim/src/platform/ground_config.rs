//! The `[platform.ground_robot]` table: a four-wheeled rover whose chassis
//! rapier drives over the world's floors, ramps and humps.
//!
//! The chassis, wheels and top speed are those of a Clearpath Husky A200
//! unless a field says otherwise: the datasheet ("Husky unmanned ground
//! vehicle", Clearpath Robotics: 990 x 670 x 390 mm, 50 kg, 1.0 m/s, 130 mm
//! ground clearance) and the `husky_description` URDF (wheelbase 0.512 m,
//! track 0.5708 m, wheel radius 0.1651 m). What a datasheet does not give
//! (tyre stiffness and damping, motor torque, the controller's gains) is a
//! labelled assumption.

use serde::{Deserialize, Serialize};

use crate::config::ConfigError;

/// A four-wheeled rover (module docs). The chassis frame is x forward,
/// y left, z up, its origin at the centre of mass; the IMU's axes are the
/// chassis axes and its origin is `imu_in_chassis_m`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GroundRobotConfig {
    /// Mass of the whole robot \[kg\]. Default 50 (Husky A200 datasheet).
    pub mass_kg: f64,
    /// Chassis length, width and height over the ground \[m\] (the box the
    /// chassis collider spans from `ground_clearance_m` to the height).
    /// Default [0.99, 0.67, 0.39] (Husky A200 datasheet).
    pub chassis_size_m: [f64; 3],
    /// Height of the chassis' underside over flat ground \[m\]. Default 0.13
    /// (Husky A200 datasheet).
    pub ground_clearance_m: f64,
    /// Height of the centre of mass over flat ground \[m\]. Default 0.20
    /// (assumption: half the body height plus a battery-low mass centre;
    /// the datasheet gives none).
    pub com_height_m: f64,
    /// Distance between the front and the rear axle \[m\]. Default 0.512
    /// (`husky_description`, `wheelbase`).
    pub wheelbase_m: f64,
    /// Distance between the left and the right wheels' centres \[m\]. Default
    /// 0.5708 (`husky_description`, `track`).
    pub track_m: f64,
    /// Wheel radius \[m\]. Default 0.1651 (`husky_description`, 13 in tyres).
    pub wheel_radius_m: f64,
    /// Vertical stiffness of one tyre (the Husky has no suspension: the
    /// pneumatic tyres are its springs) [N/m]. Default 30000 (assumption:
    /// the order of small pneumatic tyres at low pressure; 4.1 mm static
    /// deflection, a 7.8 Hz bounce of the 50 kg body).
    pub tyre_stiffness_n_per_m: f64,
    /// Vertical damping of one tyre [N s/m]. Default 370 (assumption: a
    /// damping ratio of 0.3 of one corner, `2 ζ √(k m / 4)`).
    pub tyre_damping_n_s_per_m: f64,
    /// Largest compression or extension of a tyre from its rest length \[m\]
    /// (the ray-cast wheel's travel). Default 0.08 (assumption: beyond it
    /// the tyre's force stops growing; the humps and ramp kinks of
    /// `rover_multifloor` compress a tyre by at most a few cm).
    pub tyre_travel_m: f64,
    /// Friction coefficient between tyre and floor. Default 0.8 (rubber on
    /// dry concrete, 0.6 to 0.85 in engineering tables).
    pub friction_coefficient: f64,
    /// Largest drive torque of one wheel [N m]; all four wheels drive.
    /// Default 30 (assumption: 727 N of traction at the tyres, 1.5 times
    /// the weight; a 17° ramp needs 140 N).
    pub max_wheel_torque_nm: f64,
    /// Top speed [m/s]: the speed command is clipped to it. Default 1.0
    /// (Husky A200 datasheet).
    pub max_speed_mps: f64,
    /// Largest steering angle of the front wheels \[rad\]. Default 0.6
    /// (assumption: the ray-cast wheels of rapier cannot skid-steer as the
    /// Husky does, so the front wheels steer, Ackermann geometry, with
    /// a 0.75 m smallest turning radius).
    pub max_steering_rad: f64,
    /// Fastest steering rate [rad/s]. Default 2.0 (assumption: a hobby-grade
    /// steering servo turns about 1 rad in 0.5 s under load).
    pub steering_rate_rad_per_s: f64,
    /// Pure-pursuit look-ahead along the commanded spline \[s\] (the target
    /// is the spline's position this far ahead of now). Default 0.8
    /// (assumption: 0.6 m at the scenario's 0.75 m/s, about the wheelbase).
    pub lookahead_s: f64,
    /// Gain from the along-track position error to the speed command
    /// [1/s]. Default 1.0 (assumption: a 1 s time constant to catch up).
    pub position_gain_per_s: f64,
    /// Proportional gain of the speed loop (acceleration per speed error)
    /// [1/s]. Default 4.0 (assumption: a 0.25 s speed time constant).
    pub speed_gain_per_s: f64,
    /// Integral gain of the speed loop [1/s²]. Default 4.0 (assumption:
    /// critically damped with the proportional gain).
    pub speed_integral_gain_per_s2: f64,
    /// Sensor rig (IMU origin) in the chassis frame \[m\]. Default
    /// [0.25, 0.0, 0.35] (assumption: a sensor mast on the front of the
    /// top plate, 0.55 m over the floor).
    pub imu_in_chassis_m: [f64; 3],
    /// Horizontal distance from the commanded position at which the drive
    /// is declared failed \[m\]. Default 0.5.
    pub max_tracking_error_m: f64,
    /// Tilt of the chassis (angle of its z axis from the vertical) at which
    /// the robot has tipped over \[rad\]. Default 0.7 (40°; the ramps of a
    /// multifloor world are about 17°).
    pub max_tilt_rad: f64,
}

impl Default for GroundRobotConfig {
    fn default() -> Self {
        Self {
            mass_kg: 50.0,
            chassis_size_m: [0.99, 0.67, 0.39],
            ground_clearance_m: 0.13,
            com_height_m: 0.20,
            wheelbase_m: 0.512,
            track_m: 0.5708,
            wheel_radius_m: 0.1651,
            tyre_stiffness_n_per_m: 30_000.0,
            tyre_damping_n_s_per_m: 370.0,
            tyre_travel_m: 0.08,
            friction_coefficient: 0.8,
            max_wheel_torque_nm: 30.0,
            max_speed_mps: 1.0,
            max_steering_rad: 0.6,
            steering_rate_rad_per_s: 2.0,
            lookahead_s: 0.8,
            position_gain_per_s: 1.0,
            speed_gain_per_s: 4.0,
            speed_integral_gain_per_s2: 4.0,
            imu_in_chassis_m: [0.25, 0.0, 0.35],
            max_tracking_error_m: 0.5,
            max_tilt_rad: 0.7,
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

impl GroundRobotConfig {
    /// True for the default table (then it is not serialized).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Checks every field; `name` is the path prefix
    /// (`platform.ground_robot`).
    pub fn validate(&self, name: &str) -> Result<(), ConfigError> {
        let f = |s: &str| format!("{name}.{s}");
        positive(f("mass_kg"), self.mass_kg)?;
        for (i, s) in self.chassis_size_m.iter().enumerate() {
            positive(format!("{name}.chassis_size_m[{i}]"), *s)?;
        }
        positive(f("ground_clearance_m"), self.ground_clearance_m)?;
        positive(f("com_height_m"), self.com_height_m)?;
        let [len, width, height] = self.chassis_size_m;
        if self.ground_clearance_m >= height {
            return Err(ConfigError::new(
                f("ground_clearance_m"),
                format!(
                    "must be below the chassis height chassis_size_m[2] = {height} m, got {}",
                    self.ground_clearance_m
                ),
            ));
        }
        if self.com_height_m >= height {
            return Err(ConfigError::new(
                f("com_height_m"),
                format!(
                    "must be below the chassis height {height} m, got {}",
                    self.com_height_m
                ),
            ));
        }
        positive(f("wheelbase_m"), self.wheelbase_m)?;
        if self.wheelbase_m >= len {
            return Err(ConfigError::new(
                f("wheelbase_m"),
                format!(
                    "must be shorter than the chassis ({len} m), got {}",
                    self.wheelbase_m
                ),
            ));
        }
        positive(f("track_m"), self.track_m)?;
        if self.track_m >= width + 0.2 {
            return Err(ConfigError::new(
                f("track_m"),
                format!(
                    "must be at most the chassis width + 0.2 m ({width} m), got {}",
                    self.track_m
                ),
            ));
        }
        positive(f("wheel_radius_m"), self.wheel_radius_m)?;
        if self.wheel_radius_m >= self.com_height_m + self.tyre_travel_m {
            return Err(ConfigError::new(
                f("wheel_radius_m"),
                format!(
                    "must be below com_height_m + tyre_travel_m ({} m), got {}",
                    self.com_height_m + self.tyre_travel_m,
                    self.wheel_radius_m
                ),
            ));
        }
        positive(f("tyre_stiffness_n_per_m"), self.tyre_stiffness_n_per_m)?;
        positive(f("tyre_damping_n_s_per_m"), self.tyre_damping_n_s_per_m)?;
        positive(f("tyre_travel_m"), self.tyre_travel_m)?;
        if self.static_deflection_m(9.81) >= self.tyre_travel_m {
            return Err(ConfigError::new(
                f("tyre_stiffness_n_per_m"),
                format!(
                    "too soft: the static deflection {:.3} m exceeds tyre_travel_m {} m",
                    self.static_deflection_m(9.81),
                    self.tyre_travel_m
                ),
            ));
        }
        positive(f("friction_coefficient"), self.friction_coefficient)?;
        positive(f("max_wheel_torque_nm"), self.max_wheel_torque_nm)?;
        positive(f("max_speed_mps"), self.max_speed_mps)?;
        positive(f("max_steering_rad"), self.max_steering_rad)?;
        if self.max_steering_rad >= 1.2 {
            return Err(ConfigError::new(
                f("max_steering_rad"),
                format!("must be < 1.2 rad, got {}", self.max_steering_rad),
            ));
        }
        positive(f("steering_rate_rad_per_s"), self.steering_rate_rad_per_s)?;
        positive(f("lookahead_s"), self.lookahead_s)?;
        positive(f("position_gain_per_s"), self.position_gain_per_s)?;
        positive(f("speed_gain_per_s"), self.speed_gain_per_s)?;
        if !(self.speed_integral_gain_per_s2.is_finite() && self.speed_integral_gain_per_s2 >= 0.0)
        {
            return Err(ConfigError::new(
                f("speed_integral_gain_per_s2"),
                format!("must be >= 0, got {}", self.speed_integral_gain_per_s2),
            ));
        }
        if self.imu_in_chassis_m.iter().any(|v| !v.is_finite()) {
            return Err(ConfigError::new(
                f("imu_in_chassis_m"),
                format!("must be finite, got {:?}", self.imu_in_chassis_m),
            ));
        }
        positive(f("max_tracking_error_m"), self.max_tracking_error_m)?;
        positive(f("max_tilt_rad"), self.max_tilt_rad)?;
        Ok(())
    }

    /// Static tyre deflection under the robot's weight \[m\].
    pub fn static_deflection_m(&self, gravity_mps2: f64) -> f64 {
        self.mass_kg * gravity_mps2 / (4.0 * self.tyre_stiffness_n_per_m)
    }

    /// Largest traction force of one wheel \[N\].
    pub fn max_wheel_force_n(&self) -> f64 {
        self.max_wheel_torque_nm / self.wheel_radius_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The defaults validate, and each documented derived figure holds.
    #[test]
    fn defaults_are_valid_and_documented() {
        let c = GroundRobotConfig::default();
        c.validate("platform.ground_robot").unwrap();
        assert!((c.static_deflection_m(9.81) - 4.1e-3).abs() < 1e-4);
        let bounce_hz = (4.0 * c.tyre_stiffness_n_per_m / c.mass_kg).sqrt() / std::f64::consts::TAU;
        assert!((bounce_hz - 7.8).abs() < 0.05, "{bounce_hz}");
        let zeta =
            c.tyre_damping_n_s_per_m / (2.0 * (c.tyre_stiffness_n_per_m * c.mass_kg / 4.0).sqrt());
        assert!((zeta - 0.3).abs() < 0.01, "{zeta}");
        assert!((4.0 * c.max_wheel_force_n() - 727.0).abs() < 1.0);
        let r_min = c.wheelbase_m / c.max_steering_rad.tan();
        assert!((r_min - 0.75).abs() < 0.01, "{r_min}");
    }

    /// A bad field is named.
    #[test]
    fn bad_fields_are_named() {
        let mut c = GroundRobotConfig {
            wheel_radius_m: -0.1,
            ..Default::default()
        };
        let e = c.validate("p").unwrap_err();
        assert_eq!(e.field, "p.wheel_radius_m");
        c.wheel_radius_m = 0.1651;
        c.tyre_stiffness_n_per_m = 1000.0;
        let e = c.validate("p").unwrap_err();
        assert_eq!(e.field, "p.tyre_stiffness_n_per_m");
    }
}
