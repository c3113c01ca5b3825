//! The quadrotor in rapier: rotor mixing, motor lag, rotor drag, rotor
//! vibration, and the physics loop that flies the spline.
//!
//! Per physics step `h` (body frame = IMU frame, `+` layout of
//! [`QuadrotorConfig`], `d` the arm, `c = c_τf`):
//!
//! ```text
//! [f, M_x, M_y, M_z] = [Σ T_i, d (T_2 - T_4), d (T_3 - T_1), c (-T_1 + T_2 - T_3 + T_4)]
//! T_i ← T_i + (T_i,cmd - T_i) (1 - e^{-h/τ_m}),  T_i,cmd ∈ [0, T_max]         (motor lag)
//! F_world = R (f e3) - m R D Rᵀ v + m R a_vib(t),  τ_world = R M
//! a_vib(t) = A [sin(2π f_v t + φ_x), sin(2π f_v t + φ_y), sin(2π f_v t + φ_z)]  (rotor vibration)
//! ```
//!
//! gravity is rapier's, the gyroscopic term `Ω × JΩ` rapier's too. The
//! vibration phases are drawn from stream 5 of the trajectory seed. The
//! controller ([`super::controller`]) runs at every physics step on
//! rapier's state; a tracking error above `max_tracking_error_m` stops the
//! flight with [`SimError::TrackingFailed`], naming `max_rotor_thrust_n`
//! when a rotor was saturated during the last [`SATURATION_WINDOW_S`].

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier3d_f64::math::{Pose, Rotation, Vector};
use rapier3d_f64::prelude::{MassProperties, PhysicsWorld, RigidBodyBuilder};

use crate::error::SimError;
use crate::trajectory::Trajectory;
use crate::world::{from_vec, to_vec};

use super::config::{PlatformConfig, QuadrotorConfig};
use super::controller::{BodyState, FEED_FORWARD_STEP_S, Reference, SE3Controller, Wrench};
use super::flown::{FlownPath, PhysicsRecord};

/// A saturated rotor this recently before a tracking failure \[s\] names the
/// thrust limit as its cause.
pub const SATURATION_WINDOW_S: f64 = 1.0;

/// Stream of the trajectory seed the vibration phases come from.
pub const VIBRATION_STREAM: u64 = 5;

/// The four rotors: mixing and the thrust each produces.
#[derive(Debug, Clone)]
struct Rotors {
    arm: f64,
    c: f64,
    max: f64,
    lag: f64,
    thrust: [f64; 4],
}

impl Rotors {
    fn new(cfg: &QuadrotorConfig, step_s: f64) -> Self {
        Self {
            arm: cfg.arm_length_m,
            c: cfg.yaw_moment_per_thrust_m,
            max: cfg.max_rotor_thrust_n,
            lag: 1.0 - (-step_s / cfg.motor_time_constant_s).exp(),
            thrust: [0.0; 4],
        }
    }

    /// Rotor commands for a wrench, within `[0, T_max]`; true when the
    /// wrench had to be cut. The yaw moment (the weakest axis) is given up
    /// first, as flight-controller mixers do: it is reduced to the largest
    /// value the collective thrust and the roll and pitch moments leave
    /// room for, and only then are the rotors clamped.
    fn commands(&self, w: &Wrench) -> ([f64; 4], bool) {
        let (f, m) = (w.thrust_n / 4.0, w.moment_nm);
        let (x, y) = (m.x / (2.0 * self.arm), m.y / (2.0 * self.arm));
        let z_wanted = m.z / (4.0 * self.c);
        let base = [f - y, f + x, f + y, f - x];
        let sign = [-1.0, 1.0, -1.0, 1.0];
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for (b, s) in base.iter().zip(sign) {
            // 0 <= b + s z <= max
            let (a, c) = ((0.0 - b) * s, (self.max - b) * s);
            lo = lo.max(a.min(c));
            hi = hi.min(a.max(c));
        }
        let z = if lo <= hi {
            z_wanted.clamp(lo, hi)
        } else {
            0.0
        };
        let mut clamped = z != z_wanted;
        let cmd = std::array::from_fn(|i| {
            let t = base[i] + sign[i] * z;
            let c = t.clamp(0.0, self.max);
            clamped |= c != t;
            c
        });
        (cmd, clamped)
    }

    /// Advances the motors one step towards `cmd`.
    fn follow(&mut self, cmd: &[f64; 4]) {
        for (t, c) in self.thrust.iter_mut().zip(cmd) {
            *t += (c - *t) * self.lag;
        }
    }

    /// The wrench the rotors produce now.
    fn wrench(&self) -> Wrench {
        let [t1, t2, t3, t4] = self.thrust;
        Wrench {
            thrust_n: t1 + t2 + t3 + t4,
            moment_nm: Vector3::new(
                self.arm * (t2 - t4),
                self.arm * (t3 - t1),
                self.c * (-t1 + t2 - t3 + t4),
            ),
        }
    }
}

/// The spline's reference at `t_s` and its neighbours for the feed-forward.
fn references(commanded: &Trajectory, t_s: f64) -> [Reference; 3] {
    let d = FEED_FORWARD_STEP_S;
    [t_s - d, t_s, t_s + d].map(|t| Reference::of(&commanded.commanded_state_at_s(t)))
}

/// Flies `commanded` (its spline, rest start included) for `duration_ns`
/// and returns the flown truth.
pub fn fly(
    platform: &PlatformConfig,
    commanded: &Trajectory,
    gravity: Vector3<f64>,
    duration_ns: i64,
    seed: u64,
) -> Result<FlownPath, SimError> {
    let cfg = &platform.quadrotor;
    let step_ns = platform.step_ns();
    let h = step_ns as f64 * 1e-9;
    let n = (duration_ns / step_ns + 2) as usize;
    let ctrl = SE3Controller::new(cfg, gravity);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(VIBRATION_STREAM);
    let phases: [f64; 3] =
        std::array::from_fn(|_| rand::RngExt::random::<f64>(&mut rng) * std::f64::consts::TAU);

    let refs = references(commanded, 0.0);
    let rot0 = UnitQuaternion::from_matrix(&ctrl.reference_attitude(&refs[1]));
    let (w0, w0_dot) = ctrl.feed_forward([&refs[0], &refs[1], &refs[2]]);
    let mut rotors = Rotors::new(cfg, h);
    let start = BodyState {
        p: refs[1].p,
        v: refs[1].v,
        rot: rot0,
        omega: w0,
    };
    rotors.thrust = rotors
        .commands(&ctrl.wrench(&start, &refs[1], &w0, &w0_dot).0)
        .0;

    let mut world = PhysicsWorld::new();
    world.gravity = to_vec(&gravity);
    world.integration_parameters.dt = h;
    let q = rot0.quaternion();
    let body = RigidBodyBuilder::dynamic()
        .pose(Pose::from_parts(
            to_vec(&start.p),
            Rotation::from_xyzw(q.i, q.j, q.k, q.w),
        ))
        .linvel(to_vec(&start.v))
        .angvel(to_vec(&(rot0 * w0)))
        .additional_mass_properties(MassProperties::new(
            Vector::ZERO,
            cfg.mass_kg,
            Vector::from_array(cfg.inertia_kg_m2),
        ))
        .can_sleep(false)
        .build();
    let handle = world.insert_body(body);
    let drag = Matrix3::from_diagonal(&Vector3::from(cfg.drag_per_s));
    let w_vib = std::f64::consts::TAU * cfg.vibration_frequency_hz;

    let mut record = PhysicsRecord::default();
    let mut last_saturation_s = f64::NEG_INFINITY;
    for k in 0..n {
        let b = &world.bodies[handle];
        let pose = b.position();
        let r = pose.rotation;
        let rot = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z));
        let s = BodyState {
            p: from_vec(pose.translation),
            v: from_vec(b.linvel()),
            rot,
            omega: rot.inverse_transform_vector(&from_vec(b.angvel())),
        };
        record.v_world.push(s.v);
        record.omega_body.push(s.omega);
        record.p_world.push(s.p);
        record.rot_world_from_imu.push(s.rot);
        if k + 1 == n {
            break;
        }
        let t = k as f64 * h;
        let refs = references(commanded, t);
        let error_m = (s.p - refs[1].p).norm();
        if error_m > cfg.max_tracking_error_m || !error_m.is_finite() {
            let saturated = t - last_saturation_s <= SATURATION_WINDOW_S;
            return Err(SimError::TrackingFailed {
                field: if saturated {
                    "platform.quadrotor.max_rotor_thrust_n".into()
                } else {
                    "platform.quadrotor.max_tracking_error_m".into()
                },
                t_s: t,
                error_m,
                limit_m: cfg.max_tracking_error_m,
                cause: if saturated {
                    "a rotor was at its thrust limit (raise max_rotor_thrust_n or slow the spline)"
                } else {
                    "the gains cannot keep up with the spline (raise the gains or slow the spline)"
                }
                .into(),
            });
        }
        let (w_d, w_d_dot) = ctrl.feed_forward([&refs[0], &refs[1], &refs[2]]);
        let (wrench, _) = ctrl.wrench(&s, &refs[1], &w_d, &w_d_dot);
        let (cmd, clamped) = rotors.commands(&wrench);
        if clamped {
            last_saturation_s = t;
        }
        rotors.follow(&cmd);
        let produced = rotors.wrench();
        let a_vib = Vector3::from(phases.map(|p| (w_vib * t + p).sin())) * cfg.vibration_accel_mps2;
        let force = s.rot * (Vector3::z() * produced.thrust_n + a_vib * cfg.mass_kg)
            - s.rot * (drag * s.rot.inverse_transform_vector(&s.v)) * cfg.mass_kg;
        let torque = s.rot * produced.moment_nm;
        let b = &mut world.bodies[handle];
        b.reset_forces(true);
        b.reset_torques(true);
        b.add_force(to_vec(&force), true);
        b.add_torque(to_vec(&torque), true);
        world.step();
    }
    let (p0, r0) = (record.p_world[0], record.rot_world_from_imu[0]);
    Ok(FlownPath::new(step_ns, p0, r0, record))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rotors() -> Rotors {
        Rotors::new(&QuadrotorConfig::default(), 1e-3)
    }

    /// Unsaturated, the mixer is the exact inverse of the rotors' wrench.
    #[test]
    fn mixer_inverts_the_rotor_wrench() {
        let mut r = rotors();
        let want = Wrench {
            thrust_n: 45.0,
            moment_nm: Vector3::new(0.8, -0.5, 0.1),
        };
        let (cmd, clamped) = r.commands(&want);
        assert!(!clamped);
        r.thrust = cmd;
        let got = r.wrench();
        assert!((got.thrust_n - want.thrust_n).abs() < 1e-12);
        assert!((got.moment_nm - want.moment_nm).norm() < 1e-12, "{got:?}");
    }

    /// Saturated, the yaw moment is given up first: thrust, roll and pitch
    /// are kept exactly while the yaw moment is cut to what is left.
    #[test]
    fn saturation_gives_up_yaw_first() {
        let mut r = rotors();
        let want = Wrench {
            thrust_n: 90.0,
            moment_nm: Vector3::new(1.0, 0.0, 2.0),
        };
        let (cmd, clamped) = r.commands(&want);
        assert!(clamped);
        assert!(cmd.iter().all(|t| (0.0..=r.max).contains(t)), "{cmd:?}");
        r.thrust = cmd;
        let got = r.wrench();
        assert!((got.thrust_n - 90.0).abs() < 1e-9);
        assert!((got.moment_nm.x - 1.0).abs() < 1e-9 && got.moment_nm.y.abs() < 1e-9);
        assert!(got.moment_nm.z > 0.0 && got.moment_nm.z < 2.0, "{got:?}");
    }

    /// The motor lag is first order: after `k` steps `1 - exp(-k h / τ)` of
    /// a step is reached (63 % after about one time constant).
    #[test]
    fn motor_lag_is_first_order() {
        let mut r = rotors();
        let k = 12;
        for _ in 0..k {
            r.follow(&[10.0; 4]);
        }
        let reached = r.thrust[0] / 10.0;
        let expected = 1.0 - (-(k as f64) * 1e-3 / 0.0125).exp();
        assert!(
            (reached - expected).abs() < 1e-12,
            "{reached} vs {expected}"
        );
    }
}
