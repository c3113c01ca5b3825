//! Moving objects (issue #15): boxes that slide or fall, rolling balls,
//! walking people and doors, simulated in rapier against the world's solids
//! and seen by the cameras.
//!
//! * [`config`]: the `[[dynamic_objects]]` entries and the `[dynamics]` table.
//! * [`physics`]: the free bodies (boxes, balls) in rapier, pushed by the
//!   kinematic ones (people, doors); [`motion`]: every object's
//!   `world_from_body` over time, recorded or closed-form.
//! * [`surface`]: feature points fixed on each object's surface.
//!
//! [`DynamicObjects`] is what the rest of the simulator sees: it lives in the
//! [`crate::World`] (so the feature-level camera finds it where it tests
//! occlusion), poses each object and its landmarks at any time, occludes
//! the lines of sight it crosses, and tells whether an object is moving,
//! which is the truth label of the observations on it
//! ([`crate::camera::DynamicObservation`]). With no `[[dynamic_objects]]`
//! it is empty and nothing the simulator produces changes.
//!
//! The rig is not a physics body: an object that comes closer to it than
//! `[dynamics] rig_clearance_m` is a scenario error, not a collision.

pub mod config;
pub mod motion;
pub mod physics;
pub mod surface;

use nalgebra::{Isometry3, Point3, Vector3};

pub use config::{DynamicKind, DynamicObjectConfig, DynamicsConfig};
pub use motion::Motion;
pub use surface::BodyLandmark;

use crate::camera::{Landmark, LandmarkSurface};
use crate::config::{ConfigError, splitmix64};
use crate::error::SimError;
use crate::world::{ObjectShape, World, WorldObject};

/// Ids of landmarks on moving objects start here (static landmarks are
/// `0..world.landmark_count`), so an id alone tells the two apart.
pub const DYNAMIC_LANDMARK_ID_BASE: u64 = 1 << 40;

/// An object counts as moving at `t` when it moves by more than
/// [`MOVING_SPEED_MPS`] (or turns faster than [`MOVING_RATE_RADPS`]) over
/// the next [`MOVING_PROBE_NS`].
pub const MOVING_SPEED_MPS: f64 = 0.02;
/// See [`MOVING_SPEED_MPS`].
pub const MOVING_RATE_RADPS: f64 = 0.02;
/// See [`MOVING_SPEED_MPS`].
pub const MOVING_PROBE_NS: i64 = 10_000_000;

/// One moving object.
#[derive(Debug, Clone)]
pub struct DynamicBody {
    /// Its label (`name`, or `dynamic_objects[i]`).
    pub name: String,
    /// What it is.
    pub kind: DynamicKind,
    /// Geometry in the body frame (centred cuboid, z-axis cylinder or ball).
    pub shape: ObjectShape,
    /// The renderer's texture seed.
    pub texture_seed: u64,
    motion: Motion,
    /// The shape alone, in the body frame, for occlusion and ray tests.
    solid: World,
    /// Bounding radius about the body origin \[m\].
    radius_m: f64,
}

impl DynamicBody {
    /// `world_from_body` at true time `t_ns`.
    pub fn pose_at(&self, t_ns: i64) -> Isometry3<f64> {
        self.motion.pose_at(t_ns)
    }

    /// True when the object moves at `t_ns` (see [`MOVING_SPEED_MPS`]).
    pub fn is_moving(&self, t_ns: i64) -> bool {
        let a = self.pose_at(t_ns);
        let b = self.pose_at(t_ns + MOVING_PROBE_NS);
        let dt = MOVING_PROBE_NS as f64 * 1e-9;
        let dp = (b.translation.vector - a.translation.vector).norm();
        let dr = a.rotation.angle_to(&b.rotation);
        dp > MOVING_SPEED_MPS * dt || dr > MOVING_RATE_RADPS * dt
    }

    /// Bounding radius about the body origin \[m\].
    pub fn radius_m(&self) -> f64 {
        self.radius_m
    }

    /// Distance \[m\] from `p_in_body` (a point in the body frame) to the
    /// object's surface, from outside or inside; at most 10 m.
    pub fn distance_to_surface(&self, p_in_body: &Vector3<f64>) -> f64 {
        if p_in_body.norm() > self.radius_m + 10.0 {
            return 10.0;
        }
        let outside = self.solid.distance_to_solid(p_in_body, 10.0);
        if outside > 0.0 {
            return outside;
        }
        // Inside: the distance to the boundary along the six axis rays is an
        // upper bound, exact for the cuboids and close for the others.
        let mut best: f64 = 10.0;
        for d in [
            Vector3::x(),
            -Vector3::x(),
            Vector3::y(),
            -Vector3::y(),
            Vector3::z(),
            -Vector3::z(),
        ] {
            let far = p_in_body + d * 20.0;
            if let Some(t) = self.solid.ray_cast(&far, &(-d), 20.0) {
                best = best.min(20.0 - t);
            }
        }
        best
    }
}

/// The moving objects of a simulation and the landmarks on them.
#[derive(Debug, Clone, Default)]
pub struct DynamicObjects {
    bodies: Vec<DynamicBody>,
    landmarks: Vec<BodyLandmark>,
    /// `world.objects.len()` of the static world: a landmark surface's
    /// `object` of `static_objects + b` means body `b`.
    static_objects: usize,
}

fn shape_of(cfg: &DynamicObjectConfig) -> ObjectShape {
    match cfg.kind {
        DynamicKind::Box | DynamicKind::Door => ObjectShape::Cuboid {
            half_extents_m: Vector3::from(cfg.half_extents_m),
        },
        DynamicKind::Ball => ObjectShape::Ball {
            radius_m: cfg.radius(),
        },
        DynamicKind::Person => ObjectShape::Cylinder {
            half_height_m: cfg.height_m / 2.0,
            radius_m: cfg.radius(),
        },
    }
}

impl DynamicObjects {
    /// Simulates `cfgs` over `[0, duration_ns]` in `world` and samples their
    /// landmarks (seeded by `world_seed` and the entry's index). Errors name
    /// the entry (`dynamic_objects[i]...`).
    pub fn build(
        cfgs: &[DynamicObjectConfig],
        dynamics: &DynamicsConfig,
        world: &World,
        gravity: Vector3<f64>,
        duration_ns: i64,
        world_seed: u64,
    ) -> Result<Self, SimError> {
        if cfgs.is_empty() {
            return Ok(Self::default());
        }
        for (i, c) in cfgs.iter().enumerate() {
            let start = motion::start_pose(c);
            let centre = start.translation.vector;
            if world.contains_point(&centre) {
                return Err(ConfigError::new(
                    format!("dynamic_objects[{i}]"),
                    format!(
                        "starts inside a solid of the world (centre {:?})",
                        [centre.x, centre.y, centre.z]
                    ),
                )
                .into());
            }
        }
        for (i, c) in cfgs.iter().enumerate() {
            if c.kind == DynamicKind::Person {
                check_walk_is_free(c, world, &format!("dynamic_objects[{i}]"))?;
            }
        }
        let motions = physics::simulate(cfgs, dynamics, world, gravity, duration_ns)?;
        let mut bodies = Vec::with_capacity(cfgs.len());
        let mut landmarks = Vec::new();
        for (i, (c, motion)) in cfgs.iter().zip(motions).enumerate() {
            let shape = shape_of(c);
            let texture_seed = c
                .texture_seed
                .unwrap_or_else(|| splitmix64(world_seed ^ splitmix64(0xd1a_0000 + i as u64)));
            let solid = World::new(vec![WorldObject {
                shape: shape.clone(),
                world_from_object: Isometry3::identity(),
                texture_seed,
                appearance_group: None,
            }])
            .map_err(|e| ConfigError::new(format!("dynamic_objects[{i}]"), e.message))?;
            let (lo, hi) = solid.bounds();
            let radius_m = lo.norm().max(hi.norm());
            let seed = splitmix64(world_seed ^ splitmix64(0x1a4d_0000 + i as u64));
            for (p, n) in surface::sample_surface(&shape, c.landmark_count, seed) {
                landmarks.push(BodyLandmark {
                    id: DYNAMIC_LANDMARK_ID_BASE + landmarks.len() as u64,
                    body: i,
                    p_in_body: p,
                    normal_in_body: n,
                });
            }
            bodies.push(DynamicBody {
                name: if c.name.is_empty() {
                    format!("dynamic_objects[{i}]")
                } else {
                    c.name.clone()
                },
                kind: c.kind,
                shape,
                texture_seed,
                motion,
                solid,
                radius_m,
            });
        }
        Ok(Self {
            bodies,
            landmarks,
            static_objects: world.objects.len(),
        })
    }

    /// True when there are no moving objects.
    pub fn is_empty(&self) -> bool {
        self.bodies.is_empty()
    }

    /// The objects, in `[[dynamic_objects]]` order.
    pub fn bodies(&self) -> &[DynamicBody] {
        &self.bodies
    }

    /// The landmarks on them (ids from [`DYNAMIC_LANDMARK_ID_BASE`] up).
    pub fn landmarks(&self) -> &[BodyLandmark] {
        &self.landmarks
    }

    /// The body a landmark surface's `object` index refers to, if it is a
    /// moving object.
    pub fn body_of_surface(&self, object: usize) -> Option<usize> {
        object
            .checked_sub(self.static_objects)
            .filter(|b| *b < self.bodies.len())
    }

    /// The body landmark with this id, if it is one.
    pub fn landmark(&self, id: u64) -> Option<&BodyLandmark> {
        let k = id.checked_sub(DYNAMIC_LANDMARK_ID_BASE)? as usize;
        self.landmarks.get(k)
    }

    /// Every body landmark at true time `t_ns` as a world landmark and its
    /// surface (whose `object` is `static_objects + body`).
    pub fn posed_landmarks(&self, t_ns: i64) -> Vec<(Landmark, LandmarkSurface)> {
        let poses: Vec<Isometry3<f64>> = self.bodies.iter().map(|b| b.pose_at(t_ns)).collect();
        self.landmarks
            .iter()
            .map(|l| {
                let pose = &poses[l.body];
                (
                    Landmark {
                        id: l.id,
                        p_in_world: pose.transform_point(&Point3::from(l.p_in_body)).coords,
                    },
                    LandmarkSurface {
                        normal: pose.rotation * l.normal_in_body,
                        object: self.static_objects + l.body,
                    },
                )
            })
            .collect()
    }

    /// True when no object (body `skip` excepted) touches the segment from
    /// `a` to `b` (shortened by `margin_m` at `b`) at true time `t_ns`.
    pub fn segment_is_clear(
        &self,
        a: &Vector3<f64>,
        b: &Vector3<f64>,
        margin_m: f64,
        t_ns: i64,
        skip: Option<usize>,
    ) -> bool {
        self.bodies.iter().enumerate().all(|(i, body)| {
            if Some(i) == skip {
                return true;
            }
            let pose = body.pose_at(t_ns);
            let c = pose.translation.vector;
            if point_segment_distance(&c, a, b) > body.radius_m {
                return true;
            }
            let inv = pose.inverse();
            let (la, lb) = (
                inv.transform_point(&Point3::from(*a)).coords,
                inv.transform_point(&Point3::from(*b)).coords,
            );
            body.solid.segment_is_clear(&la, &lb, margin_m)
        })
    }

    /// The nearest object hit by the ray (`dir` any non-zero length) within
    /// `max_toi_m` at true time `t_ns`: `(distance, body)`.
    pub fn ray_hit(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        max_toi_m: f64,
        t_ns: i64,
    ) -> Option<(f64, usize)> {
        let mut best: Option<(f64, usize)> = None;
        for (i, body) in self.bodies.iter().enumerate() {
            let inv = body.pose_at(t_ns).inverse();
            let o = inv.transform_point(&Point3::from(*origin)).coords;
            let d = inv.rotation * dir;
            let limit = best.map_or(max_toi_m, |b| b.0);
            if let Some(h) = body.solid.ray_cast(&o, &d, limit)
                && best.is_none_or(|b| h < b.0)
            {
                best = Some((h, i));
            }
        }
        best
    }

    /// The closest any object comes to a point of `path` (sampled every
    /// `step_ns` over `[0, duration_ns]`): `(distance, body, t_ns)`.
    pub fn closest_approach(
        &self,
        path: impl Fn(i64) -> Vector3<f64>,
        duration_ns: i64,
        step_ns: i64,
    ) -> Option<(f64, usize, i64)> {
        let mut best: Option<(f64, usize, i64)> = None;
        let mut t = 0;
        while t <= duration_ns {
            let p = path(t);
            for (i, body) in self.bodies.iter().enumerate() {
                let local = body.pose_at(t).inverse().transform_point(&Point3::from(p));
                let d = body.solid.distance_to_solid(&local.coords, 10.0);
                if best.is_none_or(|b| d < b.0) {
                    best = Some((d, i, t));
                }
            }
            t += step_ns.max(1);
        }
        best
    }
}

/// Errors (naming `name.path`) when a person's walk passes through a
/// solid of the world: its axis, sampled every 5 cm of path from a radius
/// above the floor to a radius below its top, must stay a radius away from
/// every solid (people walk around the furniture, not through it).
fn check_walk_is_free(
    cfg: &DynamicObjectConfig,
    world: &World,
    name: &str,
) -> Result<(), SimError> {
    let Some(walk) = motion::Walk::new(cfg) else {
        return Err(ConfigError::new(format!("{name}.path"), "no closed spline through it").into());
    };
    let r = cfg.radius();
    let lap_s = walk.lap_s();
    let steps = ((lap_s * cfg.speed_mps / 0.05).ceil() as usize).max(1);
    let levels = (((cfg.height_m - 2.0 * r) / 0.25).ceil() as usize).max(1);
    for k in 0..steps {
        let t = cfg.start_s + lap_s * k as f64 / steps as f64;
        let p = walk.pose_at(t).translation.vector;
        for j in 0..=levels {
            let z = cfg.floor_z_m
                + r
                + 0.02
                + (cfg.height_m - 2.0 * r - 0.04) * j as f64 / levels as f64;
            let q = Vector3::new(p.x, p.y, z);
            let d = world.distance_to_solid(&q, r);
            if d < r || world.contains_point(&q) {
                return Err(ConfigError::new(
                    format!("{name}.path"),
                    format!(
                        "the walk passes through a solid near [{:.2}, {:.2}] ({:.1} s into the lap, {d:.3} m from it at height {z:.2} m; radius {r} m)",
                        p.x,
                        p.y,
                        t - cfg.start_s
                    ),
                )
                .into());
            }
        }
    }
    Ok(())
}

/// Distance from `p` to the segment `ab`.
fn point_segment_distance(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    let s = if l2 > 0.0 {
        ((p - a).dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * s - p).norm()
}
