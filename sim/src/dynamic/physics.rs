//! The free bodies in rapier: the world's solids as fixed colliders, boxes
//! and balls as dynamic bodies, people and doors as kinematic bodies that
//! push them. One fixed step (`[dynamics] physics_rate_hz`), no randomness:
//! the same scenario gives the same poses, bit for bit, on one build.

use nalgebra::{Isometry3, Vector3};
use rapier3d_f64::math::{Pose, Rotation, Vector};
use rapier3d_f64::prelude::{ColliderBuilder, PhysicsWorld, RigidBodyBuilder, RigidBodyType};

use super::config::{DynamicKind, DynamicObjectConfig, DynamicsConfig};
use super::motion::{Motion, Swing, Walk, start_pose};
use crate::error::SimError;
use crate::world::{World, from_pose, to_pose, to_vec};

/// Spacing of the recorded free-body poses \[ns\] (interpolated between; a
/// body falling at 5 m/s is off the straight chord by `g h² / 8` = 5 µm).
pub const RECORD_STEP_NS: i64 = 2_000_000;

/// The collider of an entry in its body frame.
fn collider(cfg: &DynamicObjectConfig) -> ColliderBuilder {
    let b = match cfg.kind {
        DynamicKind::Box | DynamicKind::Door => {
            let h = cfg.half_extents_m;
            ColliderBuilder::cuboid(h[0], h[1], h[2])
        }
        DynamicKind::Ball => ColliderBuilder::ball(cfg.radius()),
        // rapier's cylinders are y-aligned: turn y onto the body's z.
        DynamicKind::Person => ColliderBuilder::cylinder(cfg.height_m / 2.0, cfg.radius())
            .position(Pose::from_rotation(Rotation::from_axis_angle(
                Vector::X,
                std::f64::consts::FRAC_PI_2,
            ))),
    };
    b.friction(cfg.friction)
        .restitution(cfg.restitution())
        .density(cfg.density())
}

/// Every entry's motion over `[0, duration_ns]` (`Fixed` at the start pose
/// for all of them when `dynamics.frozen`). Errors name the entry: a free
/// body that leaves the world (falls through a floor or out of the room).
pub fn simulate(
    cfgs: &[DynamicObjectConfig],
    dynamics: &DynamicsConfig,
    world: &World,
    gravity: Vector3<f64>,
    duration_ns: i64,
) -> Result<Vec<Motion>, SimError> {
    if dynamics.frozen {
        return Ok(cfgs.iter().map(|c| Motion::Fixed(start_pose(c))).collect());
    }
    let free: Vec<usize> = (0..cfgs.len())
        .filter(|&i| matches!(cfgs[i].kind, DynamicKind::Box | DynamicKind::Ball))
        .collect();
    let mut motions: Vec<Option<Motion>> = cfgs
        .iter()
        .map(|c| match c.kind {
            DynamicKind::Person => Walk::new(c).map(Motion::Walk),
            DynamicKind::Door => Some(Motion::Swing(Swing::new(c))),
            _ => None,
        })
        .collect();
    if free.is_empty() {
        return Ok(motions.into_iter().map(|m| m.expect("kinematic")).collect());
    }
    let step_ns = (1e9 / dynamics.physics_rate_hz).round() as i64;
    let mut pw = PhysicsWorld::new();
    pw.gravity = to_vec(&gravity);
    pw.integration_parameters.dt = step_ns as f64 * 1e-9;
    for (shape, pose) in world.solid_shapes() {
        pw.insert_collider(ColliderBuilder::new(shape.clone()).position(*pose), None);
    }
    let mut handles = Vec::with_capacity(cfgs.len());
    for (i, c) in cfgs.iter().enumerate() {
        let pose = to_pose(&start_pose(c));
        let released = free.contains(&i) && c.start_s <= 0.0;
        let body = if released {
            RigidBodyBuilder::dynamic()
                .linvel(to_vec(&Vector3::from(c.velocity_mps)))
                .linear_damping(c.linear_damping_per_s)
                .angular_damping(c.linear_damping_per_s)
                .ccd_enabled(true)
        } else {
            RigidBodyBuilder::kinematic_position_based()
        }
        .pose(pose)
        .can_sleep(false)
        .build();
        let (h, _) = pw.insert(body, collider(c));
        handles.push(h);
    }
    let (lo, hi) = world.bounds();
    let n = duration_ns / step_ns + 1;
    let every = (RECORD_STEP_NS / step_ns).max(1);
    let mut records: Vec<Vec<Isometry3<f64>>> = vec![Vec::new(); cfgs.len()];
    for k in 0..=n {
        let t_ns = k * step_ns;
        if k % every == 0 {
            for &i in &free {
                let p = from_pose(pw.bodies[handles[i]].position());
                let c = p.translation.vector;
                let outside = (0..3).any(|a| c[a] < lo[a] - 1.0 || c[a] > hi[a] + 1.0);
                if outside || !c.iter().all(|x| x.is_finite()) {
                    return Err(SimError::Config(crate::config::ConfigError::new(
                        format!("dynamic_objects[{i}]"),
                        format!(
                            "the {:?} left the world at t = {:.3} s (at {:?}): it fell through a solid or was pushed out",
                            cfgs[i].kind,
                            t_ns as f64 * 1e-9,
                            [c.x, c.y, c.z]
                        ),
                    )));
                }
                records[i].push(p);
            }
        }
        if k == n {
            break;
        }
        let t_next_s = (t_ns + step_ns) as f64 * 1e-9;
        for (i, c) in cfgs.iter().enumerate() {
            let b = &mut pw.bodies[handles[i]];
            if free.contains(&i) {
                if b.body_type() != RigidBodyType::Dynamic && t_next_s > c.start_s {
                    b.set_body_type(RigidBodyType::Dynamic, true);
                    b.set_linvel(to_vec(&Vector3::from(c.velocity_mps)), true);
                    b.set_linear_damping(c.linear_damping_per_s);
                    b.set_angular_damping(c.linear_damping_per_s);
                    b.enable_ccd(true);
                }
            } else if let Some(m) = &motions[i] {
                let next = m.pose_at(t_ns + step_ns);
                b.set_next_kinematic_position(to_pose(&next));
            }
        }
        pw.step();
    }
    for &i in &free {
        motions[i] = Some(Motion::Recorded {
            step_ns: every * step_ns,
            poses: std::mem::take(&mut records[i]),
        });
    }
    Ok(motions
        .into_iter()
        .map(|m| m.expect("every entry has a motion"))
        .collect())
}
