//! The rover's path follower: pure pursuit on the spline's horizontal
//! projection and a speed PI loop that keeps to the spline's schedule.
//!
//! All in the horizontal plane, with `p` the IMU point (what the spline
//! commands), `ψ` the chassis heading, `ℓ = wheelbase_m`, `T = track_m`:
//!
//! ```text
//! target  p_T = p_cmd(t + T_la)                                  (look-ahead, lookahead_s)
//! α = ∠(p_T - p_r) - ψ,  L_d = |p_T - p_r|,  p_r the rear-axle centre
//! κ = 2 sin α / L_d                                              (pure pursuit, Coulter 1992)
//! δ_left,right = atan(ℓ κ / (1 ∓ κ T/2)),  |δ| <= max_steering_rad (Ackermann)
//! e_s = (p_cmd(t) - p) · t̂_cmd                                   (along-track error)
//! v_cmd = clamp(|v_cmd,h(t)| + k_p e_s, 0, max_speed_mps)
//! F = m (a_cmd,s + k_v (v_cmd - v_x) + k_i ∫(v_cmd - v_x) dt) + m g sin θ   (θ: chassis pitch, uphill > 0)
//! ```
//!
//! `F` is shared by the four driven wheels and clipped to
//! `4 max_wheel_torque_nm / wheel_radius_m` (the integral stops growing
//! while it is clipped); the steering angle moves towards its command at
//! `steering_rate_rad_per_s`. While the spline stands still (a rest start)
//! the robot brakes.

use nalgebra::{UnitQuaternion, Vector2, Vector3};

use crate::trajectory::RigState;

use super::config::GroundRobotConfig;

/// Below this commanded speed [m/s] the spline is at rest: brake, hold the
/// steering.
pub const REST_SPEED_MPS: f64 = 0.02;

/// The chassis as the follower sees it.
#[derive(Debug, Clone, Copy)]
pub struct ChassisState {
    /// IMU point in the world \[m\].
    pub p_imu: Vector3<f64>,
    /// Chassis (and IMU) velocity at the IMU point [m/s].
    pub v_imu: Vector3<f64>,
    /// `R_world_from_chassis`.
    pub world_from_chassis: UnitQuaternion<f64>,
}

/// What the follower asks of the wheels for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveCommand {
    /// Total traction force of the four wheels \[N\] (after the clip).
    pub force_n: f64,
    /// True when the force had to be clipped to the torque limit.
    pub saturated: bool,
    /// Steering angles of the front left and front right wheel \[rad\]
    /// (positive: to the left).
    pub steering_rad: [f64; 2],
    /// Brake (the spline is at rest).
    pub brake: bool,
}

/// The follower's state: the speed integral and the steering angle.
#[derive(Debug, Clone)]
pub struct PathFollower {
    cfg: GroundRobotConfig,
    gravity_mps2: f64,
    integral: f64,
    steering: f64,
}

fn horizontal(v: &Vector3<f64>) -> Vector2<f64> {
    Vector2::new(v.x, v.y)
}

impl PathFollower {
    /// A follower at rest with straight wheels.
    pub fn new(cfg: &GroundRobotConfig, gravity_mps2: f64) -> Self {
        Self {
            cfg: cfg.clone(),
            gravity_mps2,
            integral: 0.0,
            steering: 0.0,
        }
    }

    /// Horizontal distance of the IMU point from the commanded position \[m\].
    pub fn tracking_error_m(s: &ChassisState, now: &RigState) -> f64 {
        (horizontal(&s.p_imu) - horizontal(&now.p_imu_in_world)).norm()
    }

    /// Curvature of the pure-pursuit arc from the rear axle to `target`
    /// [1/m], with the heading `yaw`.
    pub fn pursuit_curvature(rear: &Vector2<f64>, yaw: f64, target: &Vector2<f64>) -> f64 {
        let d = target - rear;
        let l_d = d.norm();
        if l_d < 1e-6 {
            return 0.0;
        }
        let alpha = d.y.atan2(d.x) - yaw;
        2.0 * alpha.sin() / l_d
    }

    /// Ackermann steering angles (left, right) for curvature `kappa`.
    pub fn ackermann(&self, kappa: f64) -> [f64; 2] {
        let (l, t) = (self.cfg.wheelbase_m, self.cfg.track_m);
        let angle = |side: f64| {
            let den = 1.0 - side * kappa * t / 2.0;
            (l * kappa).atan2(den)
        };
        [angle(1.0), angle(-1.0)]
    }

    /// One step `h` \[s\]: `now` and `ahead` are the commanded states at
    /// `t` and `t + lookahead_s`.
    pub fn command(
        &mut self,
        s: &ChassisState,
        now: &RigState,
        ahead: &RigState,
        h: f64,
    ) -> DriveCommand {
        let c = &self.cfg;
        let max_force = 4.0 * c.max_wheel_force_n();
        let forward = s.world_from_chassis * Vector3::x();
        let yaw = forward.y.atan2(forward.x);
        let v_ref = horizontal(&now.v_imu_in_world);
        let speed_ref = v_ref.norm();
        if speed_ref < REST_SPEED_MPS {
            self.integral = 0.0;
            return DriveCommand {
                force_n: 0.0,
                saturated: false,
                steering_rad: self.ackermann_of_angle(),
                brake: true,
            };
        }
        // Steering: pure pursuit from the rear axle.
        let imu_fwd = c.imu_in_chassis_m[0] + c.wheelbase_m / 2.0;
        let f_h = horizontal(&forward);
        let f_h = if f_h.norm() > 1e-9 {
            f_h.normalize()
        } else {
            Vector2::x()
        };
        let rear = horizontal(&s.p_imu) - f_h * imu_fwd;
        let kappa = Self::pursuit_curvature(&rear, yaw, &horizontal(&ahead.p_imu_in_world));
        let want = (c.wheelbase_m * kappa)
            .atan()
            .clamp(-c.max_steering_rad, c.max_steering_rad);
        let step = c.steering_rate_rad_per_s * h;
        self.steering += (want - self.steering).clamp(-step, step);
        // Speed: keep to the schedule.
        let t_hat = v_ref / speed_ref;
        let e_s = (horizontal(&now.p_imu_in_world) - horizontal(&s.p_imu)).dot(&t_hat);
        let v_cmd = (speed_ref + c.position_gain_per_s * e_s).clamp(0.0, c.max_speed_mps);
        let v_x = s.v_imu.dot(&forward);
        let e_v = v_cmd - v_x;
        let a_ff = horizontal(&now.a_imu_in_world).dot(&t_hat);
        let slope = self.gravity_mps2 * forward.z;
        let wanted = c.mass_kg
            * (a_ff
                + c.speed_gain_per_s * e_v
                + c.speed_integral_gain_per_s2 * self.integral
                + slope);
        let saturated = wanted.abs() > max_force;
        if !saturated {
            self.integral += e_v * h;
        }
        DriveCommand {
            force_n: wanted.clamp(-max_force, max_force),
            saturated,
            steering_rad: self.ackermann_of_angle(),
            brake: false,
        }
    }

    /// The Ackermann pair of the current (bicycle) steering angle.
    fn ackermann_of_angle(&self) -> [f64; 2] {
        self.ackermann(self.steering.tan() / self.cfg.wheelbase_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A target straight ahead needs no curvature; one on a circle of
    /// radius R through the rear axle, tangent to the heading, needs 1/R.
    #[test]
    fn pure_pursuit_curvature_is_the_circle_through_the_target() {
        let rear = Vector2::new(1.0, 2.0);
        assert!(PathFollower::pursuit_curvature(&rear, 0.0, &Vector2::new(3.0, 2.0)).abs() < 1e-12);
        let r = 2.5;
        let phi: f64 = 0.7;
        // Heading +x, circle centre to the left at (1, 2 + r).
        let target = Vector2::new(1.0 + r * phi.sin(), 2.0 + r - r * phi.cos());
        let k = PathFollower::pursuit_curvature(&rear, 0.0, &target);
        assert!((k - 1.0 / r).abs() < 1e-12, "{k}");
    }

    /// Ackermann: both wheels' axes meet the rear axle's line at the turn
    /// centre; the inner (left, in a left turn) wheel steers more.
    #[test]
    fn ackermann_wheels_share_the_turn_centre() {
        let f = PathFollower::new(&GroundRobotConfig::default(), 9.81);
        let (l, t) = (0.512, 0.5708);
        let r = 1.7;
        let [dl, dr] = f.ackermann(1.0 / r);
        assert!(dl > dr && dr > 0.0);
        assert!((l / dl.tan() - (r - t / 2.0)).abs() < 1e-12);
        assert!((l / dr.tan() - (r + t / 2.0)).abs() < 1e-12);
    }

    /// The speed loop pushes forward when behind the schedule, brakes at
    /// rest, clips the force at the torque limit and then stops the
    /// integral.
    #[test]
    fn speed_loop_pushes_brakes_and_clips() {
        let cfg = GroundRobotConfig::default();
        let mut f = PathFollower::new(&cfg, 9.81);
        let s = ChassisState {
            p_imu: Vector3::zeros(),
            v_imu: Vector3::zeros(),
            world_from_chassis: UnitQuaternion::identity(),
        };
        let mut now = RigState {
            rot_world_from_imu: UnitQuaternion::identity(),
            p_imu_in_world: Vector3::new(0.1, 0.0, 0.5),
            v_imu_in_world: Vector3::new(0.5, 0.0, 0.0),
            a_imu_in_world: Vector3::zeros(),
            omega_imu: Vector3::zeros(),
        };
        let mut ahead = now;
        ahead.p_imu_in_world.x += 0.4;
        let c = f.command(&s, &now, &ahead, 1e-3);
        assert!(c.force_n > 0.0 && !c.saturated && !c.brake, "{c:?}");
        assert!(c.steering_rad[0].abs() < 1e-12);
        now.a_imu_in_world.x = 20.0;
        let c = f.command(&s, &now, &ahead, 1e-3);
        assert!(c.saturated && (c.force_n - 4.0 * cfg.max_wheel_force_n()).abs() < 1e-9);
        let i = f.integral;
        f.command(&s, &now, &ahead, 1e-3);
        assert_eq!(f.integral, i, "the integral winds up while clipped");
        now.a_imu_in_world.x = 0.0;
        now.v_imu_in_world = Vector3::zeros();
        assert!(f.command(&s, &now, &ahead, 1e-3).brake);
    }
}
