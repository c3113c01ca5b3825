//! Geometric tracking control on SE(3): Lee, Leok and McClamroch,
//! "Geometric tracking control of a quadrotor UAV on SE(3)", CDC 2010
//! (arXiv:1003.2005), written for a z-up world and body z along the thrust.
//!
//! ```text
//! e_x = x - x_d,  e_v = v - v_d
//! F   = -k_x e_x - k_v e_v + m (ẍ_d - g) + m R D Rᵀ v      (g = [0, 0, -9.81]; last term: rotor drag)
//! b3d = F / |F|,  b2d = b3d × b1c / |b3d × b1c|,  b1d = b2d × b3d,  b1c = [cos ψ_d, sin ψ_d, 0]
//! f   = F · R e3                                                        (eq. 15 of the paper)
//! e_R = ½ (R_dᵀ R - Rᵀ R_d)^∨,  e_Ω = Ω - Rᵀ R_d Ω_d                   (eq. 10, 11)
//! M   = -k_R e_R - k_Ω e_Ω + Ω × JΩ - J ([Ω]× Rᵀ R_d Ω_d - Rᵀ R_d Ω̇_d)  (eq. 16)
//! ```
//!
//! `Ω_d` and `Ω̇_d` are the feed-forward of the *reference* attitude (the
//! attitude above with `e_x = e_v = 0`, so from the spline alone), by
//! central differences over [`FEED_FORWARD_STEP_S`] of the spline.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::trajectory::RigState;

use super::config::QuadrotorConfig;

/// Step of the central differences of the reference attitude \[s\].
pub const FEED_FORWARD_STEP_S: f64 = 1e-3;

/// The desired motion at one instant, from the spline.
#[derive(Debug, Clone, Copy)]
pub struct Reference {
    /// Position, velocity, acceleration (world) [m, m/s, m/s²].
    pub p: Vector3<f64>,
    /// Velocity [m/s].
    pub v: Vector3<f64>,
    /// Acceleration [m/s²].
    pub a: Vector3<f64>,
    /// Heading ψ_d \[rad\]: of the spline rig's IMU x axis.
    pub yaw_rad: f64,
}

impl Reference {
    /// The reference of a spline rig state.
    pub fn of(s: &RigState) -> Self {
        let x = s.rot_world_from_imu * Vector3::x();
        Self {
            p: s.p_imu_in_world,
            v: s.v_imu_in_world,
            a: s.a_imu_in_world,
            yaw_rad: x.y.atan2(x.x),
        }
    }
}

/// The body's state as the controller sees it.
#[derive(Debug, Clone, Copy)]
pub struct BodyState {
    /// Position \[m\].
    pub p: Vector3<f64>,
    /// Velocity (world) [m/s].
    pub v: Vector3<f64>,
    /// `R_world_from_imu`.
    pub rot: UnitQuaternion<f64>,
    /// Body rate (body frame) [rad/s].
    pub omega: Vector3<f64>,
}

/// Collective thrust and body moment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wrench {
    /// Collective thrust along body z \[N\].
    pub thrust_n: f64,
    /// Moment in the body frame [N m].
    pub moment_nm: Vector3<f64>,
}

/// Lee's controller with the airframe it flies.
#[derive(Debug, Clone)]
pub struct SE3Controller {
    mass: f64,
    inertia: Matrix3<f64>,
    drag: Matrix3<f64>,
    k_x: f64,
    k_v: f64,
    k_r: f64,
    k_w: f64,
    gravity: Vector3<f64>,
}

fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(m[(2, 1)], m[(0, 2)], m[(1, 0)])
}

impl SE3Controller {
    /// The controller of `cfg` under `gravity` (world, m/s²).
    pub fn new(cfg: &QuadrotorConfig, gravity: Vector3<f64>) -> Self {
        Self {
            mass: cfg.mass_kg,
            inertia: Matrix3::from_diagonal(&Vector3::from(cfg.inertia_kg_m2)),
            drag: Matrix3::from_diagonal(&Vector3::from(cfg.drag_per_s)),
            k_x: cfg.position_gain * cfg.mass_kg,
            k_v: cfg.velocity_gain * cfg.mass_kg,
            k_r: cfg.attitude_gain,
            k_w: cfg.rate_gain,
            gravity,
        }
    }

    /// The desired force `F` (world) for the errors and the reference.
    fn force(
        &self,
        r: &Reference,
        e_x: Vector3<f64>,
        e_v: Vector3<f64>,
        rot: &Matrix3<f64>,
        v: &Vector3<f64>,
    ) -> Vector3<f64> {
        -e_x * self.k_x - e_v * self.k_v
            + (r.a - self.gravity) * self.mass
            + rot * self.drag * rot.transpose() * v * self.mass
    }

    /// `R_d` from the desired force direction and the heading.
    fn attitude(force: &Vector3<f64>, yaw_rad: f64) -> Matrix3<f64> {
        let b3 = force.normalize();
        let b1c = Vector3::new(yaw_rad.cos(), yaw_rad.sin(), 0.0);
        let b2 = b3.cross(&b1c).normalize();
        let b1 = b2.cross(&b3);
        Matrix3::from_columns(&[b1, b2, b3])
    }

    /// The reference attitude (no tracking error), for the feed-forward and
    /// the initial state.
    pub fn reference_attitude(&self, r: &Reference) -> Matrix3<f64> {
        let rot = Self::attitude(&((r.a - self.gravity) * self.mass), r.yaw_rad);
        let f = self.force(r, Vector3::zeros(), Vector3::zeros(), &rot, &r.v);
        Self::attitude(&f, r.yaw_rad)
    }

    /// Feed-forward `Ω_d`, `Ω̇_d` (body of the reference attitude) from the
    /// references at `t - δ`, `t`, `t + δ`, `δ = FEED_FORWARD_STEP_S`.
    pub fn feed_forward(&self, refs: [&Reference; 3]) -> (Vector3<f64>, Vector3<f64>) {
        let d = FEED_FORWARD_STEP_S;
        let [r0, r1, r2] =
            refs.map(|r| Rotation3::from_matrix_unchecked(self.reference_attitude(r)));
        let w01 = (r0.inverse() * r1).scaled_axis() / d;
        let w12 = (r1.inverse() * r2).scaled_axis() / d;
        ((w01 + w12) * 0.5, (w12 - w01) / d)
    }

    /// The wrench (eq. 15, 16) for the body state, the reference and its
    /// feed-forward; also returns `R_d`.
    pub fn wrench(
        &self,
        s: &BodyState,
        r: &Reference,
        omega_d: &Vector3<f64>,
        omega_d_dot: &Vector3<f64>,
    ) -> (Wrench, Matrix3<f64>) {
        let rot = s.rot.to_rotation_matrix().into_inner();
        let f = self.force(r, s.p - r.p, s.v - r.v, &rot, &s.v);
        let rd = Self::attitude(&f, r.yaw_rad);
        let thrust = f.dot(&(rot * Vector3::z()));
        let e_r = vee(&(rd.transpose() * rot - rot.transpose() * rd)) * 0.5;
        let rt_rd = rot.transpose() * rd;
        let w_d = rt_rd * omega_d;
        let e_w = s.omega - w_d;
        let jw = self.inertia * s.omega;
        let moment = -e_r * self.k_r - e_w * self.k_w + s.omega.cross(&jw)
            - self.inertia * (s.omega.cross(&w_d) - rt_rd * omega_d_dot);
        (
            Wrench {
                thrust_n: thrust,
                moment_nm: moment,
            },
            rd,
        )
    }
}
