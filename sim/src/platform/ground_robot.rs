//! The rover in rapier: a dynamic chassis on four ray-cast wheels with tyre
//! springs (rapier's `DynamicRayCastVehicleController`, a port of Bullet's
//! `btRaycastVehicle`), driven over the world's static colliders by the
//! path follower of [`super::drive`].
//!
//! Per physics step `h` (chassis frame x forward, y left, z up, origin at
//! the centre of mass; wheel `i` at `(±ℓ/2, ±T/2)`):
//!
//! ```text
//! each wheel casts a ray down from its hard point; on a hit at tyre length l:
//!   N_i = max(0, k (l_0 - l) - c l̇)            tyre spring and damper, along the contact normal
//!   the drive force F/4 along the rolling direction and the side force that
//!   stops the wheel sliding sideways, together within μ N_i (friction circle)
//! gravity, and the chassis box's contacts with the world, are rapier's
//! ```
//!
//! `k = tyre_stiffness_n_per_m`, `c = tyre_damping_n_s_per_m`, `μ =
//! friction_coefficient` (rapier's controller takes them per unit of chassis
//! mass: `k/m`, `c/m`). The chassis inertia is that of a uniform box of
//! `chassis_size_m` (an assumption). The floors, ramps and humps are the
//! world's own parry shapes, so the tyres ride their profile and the IMU
//! reads the jolts where a wheel meets a hump or a ramp's kink. The ray
//! meets the floor under the wheel's centre (the ray-cast wheel's
//! simplification): a sharp kerb or step is felt only when the axle is over
//! its edge, and then at once, the tyre compressed by the edge's height in
//! one step (a jolt no real tyre gives: give the rover ramps and round-top
//! humps).
//!
//! The truth is the IMU point's velocity and the chassis' body rate at every
//! step, made continuous by [`FlownPath`]. The drive stops with
//! [`SimError::TrackingFailed`] when the IMU point is more than
//! `max_tracking_error_m` from the commanded position (horizontally), naming
//! `max_wheel_torque_nm` when the wheels were at their torque limit during
//! the last [`SATURATION_WINDOW_S`], and when the chassis tilts beyond
//! `max_tilt_rad` (tipped over).

use nalgebra::{UnitQuaternion, Vector3};
use rapier3d_f64::control::{DynamicRayCastVehicleController, WheelTuning};
use rapier3d_f64::math::{Pose, Rotation, Vector};
use rapier3d_f64::prelude::{
    ColliderBuilder, MassProperties, PhysicsWorld, QueryFilter, RigidBodyBuilder, RigidBodyHandle,
};

use crate::config::{ConfigError, SimConfig};
use crate::error::SimError;
use crate::trajectory::Trajectory;
use crate::world::{World, from_vec, generate_world, to_vec};

use super::config::{GroundRobotConfig, PlatformConfig};
use super::drive::{ChassisState, PathFollower};
use super::flown::{FlownPath, PhysicsRecord};

/// Wheels at their torque limit this recently before a tracking failure
/// \[s\] name the torque limit as its cause.
pub const SATURATION_WINDOW_S: f64 = 1.0;

/// Tyre length at rest beyond its travel \[m\]: the ray starts this far above
/// the most compressed tyre, so it never starts inside the floor.
pub const HARD_POINT_MARGIN_M: f64 = 0.05;

/// rapier's cap on one tyre's force, in robot weights: high enough never to
/// act (the tyre's travel limits it first).
pub const TYRE_FORCE_CAP_WEIGHTS: f64 = 100.0;

/// Friction between the chassis box and the world (when it scrapes a wall
/// or a kerb) [-]: steel on concrete, an assumption.
pub const CHASSIS_FRICTION: f64 = 0.5;

/// The world the rover drives in: exactly the one [`crate::Simulation::new`]
/// generates afterwards, whose clutter keep-out is laid along the commanded
/// spline's motion path (`simulation::keep_out_for`) and so does
/// not depend on how it is driven.
pub fn world_for(cfg: &SimConfig, commanded: &Trajectory) -> Result<World, SimError> {
    let keep_out = crate::simulation::keep_out_for(cfg, commanded);
    Ok(generate_world(&cfg.world, cfg.seeds.world, &keep_out)?)
}

/// The rover's fixed geometry in its chassis frame (module docs).
struct Geometry {
    /// Hard points of the wheels FL, FR, RL, RR.
    hard_points: [Vector3<f64>; 4],
    rest_length: f64,
    imu: Vector3<f64>,
}

impl Geometry {
    fn new(c: &GroundRobotConfig) -> Self {
        let rest_length = c.tyre_travel_m + HARD_POINT_MARGIN_M;
        let z = c.wheel_radius_m - c.com_height_m + rest_length;
        let (x, y) = (c.wheelbase_m / 2.0, c.track_m / 2.0);
        Self {
            hard_points: [
                Vector3::new(x, y, z),
                Vector3::new(x, -y, z),
                Vector3::new(-x, y, z),
                Vector3::new(-x, -y, z),
            ],
            rest_length,
            imu: Vector3::from(c.imu_in_chassis_m),
        }
    }
}

/// The chassis body and its collider, standing on the floor under the
/// commanded start, facing the commanded heading, moving with the commanded
/// horizontal velocity (at rest after a rest start).
fn insert_chassis(
    pw: &mut PhysicsWorld,
    c: &GroundRobotConfig,
    world: &World,
    commanded: &Trajectory,
    geo: &Geometry,
    g: f64,
) -> Result<RigidBodyHandle, SimError> {
    let start = commanded.commanded_state_at_s(0.0);
    let fwd = start.rot_world_from_imu * Vector3::x();
    let yaw = fwd.y.atan2(fwd.x);
    let rot = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
    let mut com = start.p_imu_in_world - rot * geo.imu;
    let probe = Vector3::new(com.x, com.y, start.p_imu_in_world.z);
    let floor = world
        .ray_cast(&probe, &-Vector3::z(), 10.0)
        .map(|d| probe.z - d)
        .ok_or_else(|| {
            SimError::Config(ConfigError::new(
                "trajectory.waypoints[0]",
                "no floor within 10 m below the ground robot's start",
            ))
        })?;
    com.z = floor + c.com_height_m - c.static_deflection_m(g);
    let [lx, ly, lz] = c.chassis_size_m;
    let m = c.mass_kg;
    let inertia = Vector::new(
        m / 12.0 * (ly * ly + lz * lz),
        m / 12.0 * (lx * lx + lz * lz),
        m / 12.0 * (lx * lx + ly * ly),
    );
    let q = rot.quaternion();
    let v0 = Vector3::new(start.v_imu_in_world.x, start.v_imu_in_world.y, 0.0);
    let body = RigidBodyBuilder::dynamic()
        .pose(Pose::from_parts(
            to_vec(&com),
            Rotation::from_xyzw(q.i, q.j, q.k, q.w),
        ))
        .linvel(to_vec(&v0))
        .additional_mass_properties(MassProperties::new(Vector::ZERO, m, inertia))
        .can_sleep(false)
        .build();
    let handle = pw.insert_body(body);
    let (z_lo, z_hi) = (c.ground_clearance_m - c.com_height_m, lz - c.com_height_m);
    let collider = ColliderBuilder::cuboid(lx / 2.0, ly / 2.0, (z_hi - z_lo) / 2.0)
        .position(Pose::from_translation(Vector::new(
            0.0,
            0.0,
            (z_lo + z_hi) / 2.0,
        )))
        .density(0.0)
        .friction(CHASSIS_FRICTION);
    pw.insert_collider(collider, Some(handle));
    Ok(handle)
}

/// The four ray-cast wheels (module docs).
fn vehicle(
    c: &GroundRobotConfig,
    geo: &Geometry,
    chassis: RigidBodyHandle,
) -> DynamicRayCastVehicleController {
    let mut v = DynamicRayCastVehicleController::new(chassis);
    v.index_up_axis = 2;
    v.index_forward_axis = 0;
    let tuning = WheelTuning {
        suspension_stiffness: c.tyre_stiffness_n_per_m / c.mass_kg,
        suspension_compression: c.tyre_damping_n_s_per_m / c.mass_kg,
        suspension_damping: c.tyre_damping_n_s_per_m / c.mass_kg,
        max_suspension_travel: c.tyre_travel_m,
        side_friction_stiffness: 1.0,
        friction_slip: c.friction_coefficient,
        max_suspension_force: TYRE_FORCE_CAP_WEIGHTS * c.mass_kg * 9.81,
    };
    for hp in &geo.hard_points {
        v.add_wheel(
            to_vec(hp),
            -Vector::Z,
            -Vector::Y,
            geo.rest_length,
            c.wheel_radius_m,
            &tuning,
        );
    }
    v
}

/// Why a drive stops, checked at every step.
struct Watch {
    last_saturation_s: f64,
    last_moving_s: f64,
}

impl Watch {
    fn check(
        &mut self,
        c: &GroundRobotConfig,
        t: f64,
        s: &ChassisState,
        error_m: f64,
        commanded_speed: f64,
    ) -> Result<(), SimError> {
        let field = |f: &str| format!("platform.ground_robot.{f}");
        let up = s.world_from_chassis * Vector3::z();
        let tilt = up.z.clamp(-1.0, 1.0).acos();
        let fail = |field: String, cause: String| SimError::TrackingFailed {
            field,
            t_s: t,
            error_m,
            limit_m: c.max_tracking_error_m,
            cause,
        };
        if tilt > c.max_tilt_rad || !tilt.is_finite() {
            return Err(fail(
                field("max_tilt_rad"),
                format!(
                    "the chassis tipped over ({:.0}° of tilt, limit {:.0}°)",
                    tilt.to_degrees(),
                    c.max_tilt_rad.to_degrees()
                ),
            ));
        }
        if s.v_imu.norm() > 0.05 || commanded_speed < 0.1 {
            self.last_moving_s = t;
        }
        if error_m <= c.max_tracking_error_m && error_m.is_finite() {
            return Ok(());
        }
        Err(if t - self.last_saturation_s <= SATURATION_WINDOW_S {
            fail(
                field("max_wheel_torque_nm"),
                "the wheels were at their torque limit (a ramp too steep or a step too high for the motors: raise max_wheel_torque_nm or lower the obstacle)".into(),
            )
        } else if t - self.last_moving_s >= SATURATION_WINDOW_S {
            fail(
                field("max_tracking_error_m"),
                "the robot is stuck (its chassis hangs on an obstacle higher than its ground clearance, or it drove into a wall)".into(),
            )
        } else {
            fail(
                field("max_tracking_error_m"),
                "the path follower cannot keep to the spline (turns tighter than max_steering_rad allows, or faster than max_speed_mps)".into(),
            )
        })
    }
}

/// Drives `commanded` (its horizontal projection, rest start included) over
/// `world` for `duration_ns` and returns the driven truth.
pub fn drive(
    platform: &PlatformConfig,
    commanded: &Trajectory,
    world: &World,
    gravity: Vector3<f64>,
    duration_ns: i64,
) -> Result<FlownPath, SimError> {
    let c = &platform.ground_robot;
    let step_ns = platform.step_ns();
    let h = step_ns as f64 * 1e-9;
    let n = (duration_ns / step_ns + 2) as usize;
    let g = gravity.norm();
    let geo = Geometry::new(c);
    let mut pw = PhysicsWorld::new();
    pw.gravity = to_vec(&gravity);
    pw.integration_parameters.dt = h;
    for (shape, pose) in world.solid_shapes() {
        let c = ColliderBuilder::new(shape.clone())
            .position(*pose)
            .friction(CHASSIS_FRICTION);
        pw.insert_collider(c, None);
    }
    let chassis = insert_chassis(&mut pw, c, world, commanded, &geo, g)?;
    let mut wheels = vehicle(c, &geo, chassis);
    pw.detect_collisions(&(), &());
    let mut follower = PathFollower::new(c, g);
    let mut watch = Watch {
        last_saturation_s: f64::NEG_INFINITY,
        last_moving_s: 0.0,
    };
    let brake_impulse = c.max_wheel_force_n() * h;
    let mut record = PhysicsRecord::default();
    for k in 0..n {
        let b = &pw.bodies[chassis];
        let pose = b.position();
        let r = pose.rotation;
        let rot = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z));
        let p_imu = from_vec(pose.translation) + rot * geo.imu;
        let s = ChassisState {
            p_imu,
            v_imu: from_vec(b.velocity_at_point(to_vec(&p_imu))),
            world_from_chassis: rot,
        };
        record.v_world.push(s.v_imu);
        record
            .omega_body
            .push(rot.inverse_transform_vector(&from_vec(b.angvel())));
        record.p_world.push(p_imu);
        record.rot_world_from_imu.push(rot);
        if k + 1 == n {
            break;
        }
        let t = k as f64 * h;
        let now = commanded.commanded_state_at_s(t);
        let ahead = commanded.commanded_state_at_s(t + c.lookahead_s);
        let error_m = PathFollower::tracking_error_m(&s, &now);
        let speed = now.v_imu_in_world.xy().norm();
        watch.check(c, t, &s, error_m, speed)?;
        let cmd = follower.command(&s, &now, &ahead, h);
        if cmd.saturated {
            watch.last_saturation_s = t;
        }
        for (i, w) in wheels.wheels_mut().iter_mut().enumerate() {
            w.engine_force = cmd.force_n / 4.0;
            w.brake = if cmd.brake { brake_impulse } else { 0.0 };
            w.steering = if i < 2 { cmd.steering_rad[i] } else { 0.0 };
        }
        let queries = pw.broad_phase.as_query_pipeline_mut(
            pw.narrow_phase.query_dispatcher(),
            &mut pw.bodies,
            &mut pw.colliders,
            QueryFilter::default().exclude_rigid_body(chassis),
        );
        wheels.update_vehicle(h, queries);
        pw.step();
    }
    rates_from_poses(&mut record, h);
    let (p0, r0) = (record.p_world[0], record.rot_world_from_imu[0]);
    Ok(FlownPath::new(step_ns, p0, r0, record))
}

/// Replaces the recorded velocities and body rates by the central
/// differences of rapier's poses (one-sided at the ends):
///
/// ```text
/// v_k = (p_{k+1} - p_{k-1}) / 2h,   ω_k = Log(R_{k-1}ᵀ R_{k+1}) / 2h
/// ```
///
/// rapier applies the wheels' impulses at the start of a step and gravity
/// over its substeps, so its end-of-step velocity is not the one its
/// position moved with: at rest on the tyres the two differ by a steady
/// `0.375 g h` (3.7 mm/s at 1 kHz), and the integral of the raw velocities
/// would sink through the floor. The differences of the poses integrate
/// back to rapier's own poses (the truth stays on the floor, within
/// `O(h² a)`).
fn rates_from_poses(record: &mut PhysicsRecord, h: f64) {
    let p = &record.p_world;
    let r = &record.rot_world_from_imu;
    let n = p.len();
    if n < 2 {
        return;
    }
    let (mut v, mut w) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for k in 0..n {
        let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
        let dt = (b - a) as f64 * h;
        v.push((p[b] - p[a]) / dt);
        w.push((r[a].inverse() * r[b]).scaled_axis() / dt);
    }
    record.v_world = v;
    record.omega_body = w;
}
