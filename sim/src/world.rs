//! World geometry: solid objects backed by parry3d-f64 shapes, the layout
//! generators (`room`, `warehouse`, `multifloor`, explicit `shapes`) and the
//! geometric queries the simulator needs (ray casts, clearance tests).
//!
//! Every [`WorldObject`] is a *solid*; free space is everything outside all
//! objects. Geometry and appearance (`texture_seed`, `appearance_group`) live
//! in the same struct so the renderer builds meshes from exactly what the
//! simulator ray-casts against.
//!
//! Object-frame conventions of [`ObjectShape`]:
//! * `Ground { half_extent_m }`: a square slab `[-h, h]^2` in x/y whose top
//!   face is the object-frame plane z = 0 and which is
//!   [`GROUND_THICKNESS_M`] thick (it extends to z = -0.2 m).
//! * `Cuboid { half_extents_m }`: centred box.
//! * `Cylinder { half_height_m, radius_m }`: centred, axis along object z
//!   (parry's cylinders are y-aligned; the conversion is internal).
//! * `Ball { radius_m }`: centred sphere.
//! * `TriMesh`: closed, outward-oriented (counter-clockwise seen from
//!   outside) triangle mesh in the object frame.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::query::Ray;
use parry3d_f64::shape::{SharedShape, TriMeshFlags};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::{ConfigError, ConnectorKind, LayoutKind, ShapeKind, WorldConfig, splitmix64};

/// Thickness of the [`ObjectShape::Ground`] slab \[m\].
pub const GROUND_THICKNESS_M: f64 = 0.2;

/// Height of one stair step at most \[m\] (a comfortable riser height).
pub const MAX_STAIR_RISER_M: f64 = 0.18;

/// Geometry of one solid object, in its own frame (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub enum ObjectShape {
    /// Square ground slab, top face at object z = 0.
    Ground {
        /// Half side length in x and y \[m\].
        half_extent_m: f64,
    },
    /// Centred box.
    Cuboid {
        /// Half extents along object x, y, z \[m\].
        half_extents_m: Vector3<f64>,
    },
    /// Centred cylinder with its axis along object z.
    Cylinder {
        /// Half height along object z \[m\].
        half_height_m: f64,
        /// Radius \[m\].
        radius_m: f64,
    },
    /// Centred sphere.
    Ball {
        /// Radius \[m\].
        radius_m: f64,
    },
    /// Closed, outward-oriented triangle mesh.
    TriMesh {
        /// Vertices in the object frame \[m\].
        vertices: Vec<Point3<f64>>,
        /// Vertex indices per triangle, counter-clockwise seen from outside.
        triangles: Vec<[u32; 3]>,
    },
}

/// One solid object with its pose and appearance.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldObject {
    /// Geometry in the object frame.
    pub shape: ObjectShape,
    /// Pose of the object frame in the world frame.
    pub world_from_object: Isometry3<f64>,
    /// Seed the renderer uses for this object's procedural texture.
    pub texture_seed: u64,
    /// Objects sharing a group should look alike (look-alike places).
    pub appearance_group: Option<u32>,
}

/// A ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Distance along the (normalized) ray direction \[m\].
    pub toi_m: f64,
    /// Outward surface normal at the hit, world frame (unit).
    pub normal: Vector3<f64>,
    /// Index into [`World::objects`].
    pub object: usize,
}

/// Analytic segment tests for the common primitives (parry's cylinder ray
/// cast goes through GJK, which dominated the occlusion cost).
#[derive(Clone, Copy)]
enum Fast {
    Cuboid(Vector3<f64>),
    /// Cylinder with its axis along local z.
    Cylinder {
        half_height: f64,
        radius: f64,
    },
    Ball(f64),
    /// Fall back to parry.
    Parry,
}

#[derive(Clone)]
struct Collider {
    shape: SharedShape,
    pose: Pose,
    fast: Fast,
    local_from_world: Isometry3<f64>,
    mins: [f64; 3],
    maxs: [f64; 3],
}

impl Collider {
    /// Does the solid intersect the segment `o + t d`, `t in [0, max_t]`
    /// (`d` unit, world frame)?
    #[inline]
    fn intersects_segment(
        &self,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        ray: &Ray,
        max_t: f64,
    ) -> bool {
        let lo = || {
            self.local_from_world
                .transform_point(&Point3::from(*o))
                .coords
        };
        let ld = || self.local_from_world.rotation * d;
        match self.fast {
            Fast::Cuboid(h) => {
                let (o, d) = (lo(), ld());
                let (mut t0, mut t1) = (0.0f64, max_t);
                for k in 0..3 {
                    if !clip_slab(o[k], d[k], -h[k], h[k], &mut t0, &mut t1) {
                        return false;
                    }
                }
                true
            }
            Fast::Ball(r) => {
                let o = lo();
                let t = (-o.dot(d)).clamp(0.0, max_t);
                (o + d * t).norm_squared() <= r * r
            }
            Fast::Cylinder {
                half_height,
                radius,
            } => {
                let (o, d) = (lo(), ld());
                let (mut t0, mut t1) = (0.0f64, max_t);
                if !clip_slab(o.z, d.z, -half_height, half_height, &mut t0, &mut t1) {
                    return false;
                }
                let a = d.x * d.x + d.y * d.y;
                let b = o.x * d.x + o.y * d.y;
                let c = o.x * o.x + o.y * o.y - radius * radius;
                if a < 1e-300 {
                    return c <= 0.0;
                }
                let disc = b * b - a * c;
                if disc < 0.0 {
                    return false;
                }
                let sq = disc.sqrt();
                let (c0, c1) = ((-b - sq) / a, (-b + sq) / a);
                c0.max(t0) <= c1.min(t1)
            }
            Fast::Parry => self.shape.intersects_ray(&self.pose, ray, max_t),
        }
    }
}

/// Clips `[t0, t1]` to `lo <= o + t d <= hi`; false when empty.
#[inline]
fn clip_slab(o: f64, d: f64, lo: f64, hi: f64, t0: &mut f64, t1: &mut f64) -> bool {
    if d.abs() < 1e-300 {
        return o >= lo && o <= hi;
    }
    let inv = 1.0 / d;
    let (mut a, mut b) = ((lo - o) * inv, (hi - o) * inv);
    if a > b {
        std::mem::swap(&mut a, &mut b);
    }
    *t0 = t0.max(a);
    *t1 = t1.min(b);
    *t0 <= *t1
}

/// The world: solid objects plus their parry colliders.
#[derive(Clone)]
pub struct World {
    /// The solid objects (geometry and appearance).
    pub objects: Vec<WorldObject>,
    colliders: Vec<Collider>,
    /// The moving objects (`[[dynamic_objects]]`; empty by default), set by
    /// [`crate::Simulation::new`] once the trajectory's duration is known.
    dynamic: crate::dynamic::DynamicObjects,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("objects", &self.objects)
            .finish_non_exhaustive()
    }
}

// The boundary between nalgebra (the simulator's types) and parry/rapier's
// glam types, written once for the world, the moving objects and the
// physics platforms.

/// A nalgebra vector as parry's.
pub(crate) fn to_vec(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

/// A nalgebra isometry as parry's pose.
pub(crate) fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let q = iso.rotation;
    Pose::from_parts(
        to_vec(&iso.translation.vector),
        Rotation::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

/// A parry vector as nalgebra's.
pub(crate) fn from_vec(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

/// A parry pose as a nalgebra isometry.
pub(crate) fn from_pose(p: &Pose) -> Isometry3<f64> {
    let r = p.rotation;
    Isometry3::from_parts(
        Translation3::from(from_vec(p.translation)),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z)),
    )
}

/// Axis-angle constructor for rotations about a world axis.
fn rot(axis: Vector3<f64>, angle: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(axis * angle)
}

impl World {
    /// Builds colliders for `objects`. Errors (naming `world.objects[i]`) for
    /// degenerate shapes or an invalid triangle mesh.
    pub fn new(objects: Vec<WorldObject>) -> Result<World, ConfigError> {
        let mut colliders = Vec::with_capacity(objects.len());
        for (i, o) in objects.iter().enumerate() {
            let field = || format!("world.objects[{i}]");
            let pos = |v: f64, what: &str| {
                if v.is_finite() && v > 0.0 {
                    Ok(())
                } else {
                    Err(ConfigError::new(
                        field(),
                        format!("{what} must be > 0, got {v}"),
                    ))
                }
            };
            let base = to_pose(&o.world_from_object);
            let wfo = o.world_from_object;
            let (fast, world_from_local) = match &o.shape {
                ObjectShape::Ground { half_extent_m } => (
                    Fast::Cuboid(Vector3::new(
                        *half_extent_m,
                        *half_extent_m,
                        GROUND_THICKNESS_M / 2.0,
                    )),
                    wfo * Translation3::new(0.0, 0.0, -GROUND_THICKNESS_M / 2.0),
                ),
                ObjectShape::Cuboid { half_extents_m } => (Fast::Cuboid(*half_extents_m), wfo),
                ObjectShape::Cylinder {
                    half_height_m,
                    radius_m,
                } => (
                    Fast::Cylinder {
                        half_height: *half_height_m,
                        radius: *radius_m,
                    },
                    wfo,
                ),
                ObjectShape::Ball { radius_m } => (Fast::Ball(*radius_m), wfo),
                ObjectShape::TriMesh { .. } => (Fast::Parry, wfo),
            };
            let (shape, pose) = match &o.shape {
                ObjectShape::Ground { half_extent_m } => {
                    pos(*half_extent_m, "half_extent_m")?;
                    let h = GROUND_THICKNESS_M / 2.0;
                    (
                        SharedShape::cuboid(*half_extent_m, *half_extent_m, h),
                        base * Pose::from_translation(Vector::new(0.0, 0.0, -h)),
                    )
                }
                ObjectShape::Cuboid { half_extents_m: h } => {
                    pos(h.x.min(h.y).min(h.z), "half_extents_m")?;
                    (SharedShape::cuboid(h.x, h.y, h.z), base)
                }
                ObjectShape::Cylinder {
                    half_height_m,
                    radius_m,
                } => {
                    pos(*half_height_m, "half_height_m")?;
                    pos(*radius_m, "radius_m")?;
                    // parry cylinders are y-aligned: rotate y onto object z.
                    let y_to_z = Pose::from_rotation(Rotation::from_axis_angle(
                        Vector::X,
                        std::f64::consts::FRAC_PI_2,
                    ));
                    (
                        SharedShape::cylinder(*half_height_m, *radius_m),
                        base * y_to_z,
                    )
                }
                ObjectShape::Ball { radius_m } => {
                    pos(*radius_m, "radius_m")?;
                    (SharedShape::ball(*radius_m), base)
                }
                ObjectShape::TriMesh {
                    vertices,
                    triangles,
                } => {
                    let v = vertices
                        .iter()
                        .map(|p| Vector::new(p.x, p.y, p.z))
                        .collect();
                    let s = SharedShape::trimesh_with_flags(
                        v,
                        triangles.clone(),
                        TriMeshFlags::ORIENTED
                            | TriMeshFlags::HALF_EDGE_TOPOLOGY
                            | TriMeshFlags::MERGE_DUPLICATE_VERTICES,
                    )
                    .map_err(|e| ConfigError::new(field(), format!("invalid trimesh: {e:?}")))?;
                    (s, base)
                }
            };
            let aabb = shape.compute_aabb(&pose);
            colliders.push(Collider {
                shape,
                pose,
                fast,
                local_from_world: world_from_local.inverse(),
                mins: [aabb.mins.x, aabb.mins.y, aabb.mins.z],
                maxs: [aabb.maxs.x, aabb.maxs.y, aabb.maxs.z],
            });
        }
        Ok(World {
            objects,
            colliders,
            dynamic: Default::default(),
        })
    }

    /// Distance \[m\] along the ray from `origin` in direction `dir` (any
    /// non-zero length; distances are along the normalized direction) to the
    /// nearest surface within `max_toi_m`, or `None`. A ray starting inside a
    /// solid hits at 0.
    pub fn ray_cast(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        max_toi_m: f64,
    ) -> Option<f64> {
        self.ray_hit(origin, dir, max_toi_m).map(|h| h.toi_m)
    }

    /// Like [`World::ray_cast`] but also returns the surface normal and the
    /// index of the object hit.
    pub fn ray_hit(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        max_toi_m: f64,
    ) -> Option<RayHit> {
        let n = dir.norm();
        if n == 0.0 || !n.is_finite() {
            return None;
        }
        let d = dir / n;
        let ray = Ray::new(to_vec(origin), to_vec(&d));
        let inv = [1.0 / d.x, 1.0 / d.y, 1.0 / d.z];
        let o = [origin.x, origin.y, origin.z];
        let mut best = max_toi_m;
        let mut hit = None;
        for (i, c) in self.colliders.iter().enumerate() {
            if !slab_hit(&o, &inv, &c.mins, &c.maxs, best) {
                continue;
            }
            if let Some(h) = c.shape.cast_ray_and_get_normal(&c.pose, &ray, best, true)
                && h.time_of_impact <= best
            {
                best = h.time_of_impact;
                hit = Some(RayHit {
                    toi_m: h.time_of_impact,
                    normal: from_vec(h.normal),
                    object: i,
                });
            }
        }
        hit
    }

    /// True when the open segment from `a` to `b`, shortened by `margin_m` at
    /// the `b` end, touches no solid (used for occlusion tests of surface
    /// points: `b` is the landmark, `margin_m` a small tolerance).
    pub fn segment_is_clear(&self, a: &Vector3<f64>, b: &Vector3<f64>, margin_m: f64) -> bool {
        self.segment_is_clear_except(a, b, margin_m, None)
    }

    /// [`World::segment_is_clear`] ignoring object `skip` (used for a
    /// landmark on a convex object already known to face the camera: that
    /// object cannot occlude it).
    pub fn segment_is_clear_except(
        &self,
        a: &Vector3<f64>,
        b: &Vector3<f64>,
        margin_m: f64,
        skip: Option<usize>,
    ) -> bool {
        let v = b - a;
        let len = v.norm();
        let max_toi = len - margin_m;
        if max_toi <= 0.0 {
            return true;
        }
        let d = v / len;
        let ray = Ray::new(to_vec(a), to_vec(&d));
        let inv = [1.0 / d.x, 1.0 / d.y, 1.0 / d.z];
        let o = [a.x, a.y, a.z];
        !self.colliders.iter().enumerate().any(|(i, c)| {
            Some(i) != skip
                && slab_hit(&o, &inv, &c.mins, &c.maxs, max_toi)
                && c.intersects_segment(a, &d, &ray, max_toi)
        })
    }

    /// Reference version of [`World::segment_is_clear`] that uses parry's
    /// ray casts for every shape (slower; the fast path uses analytic tests
    /// for cuboids, cylinders and balls). Kept public for cross-checks.
    pub fn segment_is_clear_parry(
        &self,
        a: &Vector3<f64>,
        b: &Vector3<f64>,
        margin_m: f64,
    ) -> bool {
        let v = b - a;
        let len = v.norm();
        let max_toi = len - margin_m;
        if max_toi <= 0.0 {
            return true;
        }
        let ray = Ray::new(to_vec(a), to_vec(&(v / len)));
        !self
            .colliders
            .iter()
            .any(|c| c.shape.intersects_ray(&c.pose, &ray, max_toi))
    }

    /// True when `p` is inside (or on) some solid.
    pub fn contains_point(&self, p: &Vector3<f64>) -> bool {
        let q = to_vec(p);
        self.colliders
            .iter()
            .any(|c| aabb_distance(p, c) <= 0.0 && c.shape.contains_point(&c.pose, q))
    }

    /// Distance \[m\] from `p` to the nearest solid (0 inside a solid), capped
    /// at `max_m` (returned when nothing is closer).
    pub fn distance_to_solid(&self, p: &Vector3<f64>, max_m: f64) -> f64 {
        let q = to_vec(p);
        let mut best = max_m;
        for c in &self.colliders {
            if aabb_distance(p, c) >= best {
                continue;
            }
            let d = c.shape.distance_to_point(&c.pose, q, true);
            if d < best {
                best = d;
            }
        }
        best
    }

    /// True when `p` is at least `clearance_m` away from every solid.
    pub fn is_free(&self, p: &Vector3<f64>, clearance_m: f64) -> bool {
        if clearance_m <= 0.0 {
            return !self.contains_point(p);
        }
        self.distance_to_solid(p, clearance_m) >= clearance_m && !self.contains_point(p)
    }

    /// The moving objects (empty without `[[dynamic_objects]]`).
    pub fn dynamic(&self) -> &crate::dynamic::DynamicObjects {
        &self.dynamic
    }

    /// Sets the moving objects (built against this world's solids).
    pub(crate) fn set_dynamic(&mut self, dynamic: crate::dynamic::DynamicObjects) {
        self.dynamic = dynamic;
    }

    /// Every solid's parry shape and world pose (for the physics of the
    /// moving objects: the solids become fixed rapier colliders).
    pub fn solid_shapes(&self) -> impl Iterator<Item = (&SharedShape, &Pose)> {
        self.colliders.iter().map(|c| (&c.shape, &c.pose))
    }

    /// True when object `i` is convex (every shape except a triangle mesh).
    pub fn is_convex(&self, i: usize) -> bool {
        !matches!(self.objects[i].shape, ObjectShape::TriMesh { .. })
    }

    /// Axis-aligned bounds `(mins, maxs)` of all objects \[m\].
    pub fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for c in &self.colliders {
            for k in 0..3 {
                lo[k] = lo[k].min(c.mins[k]);
                hi[k] = hi[k].max(c.maxs[k]);
            }
        }
        (lo, hi)
    }
}

fn aabb_distance(p: &Vector3<f64>, c: &Collider) -> f64 {
    let mut d2 = 0.0;
    for k in 0..3 {
        let e = (c.mins[k] - p[k]).max(p[k] - c.maxs[k]).max(0.0);
        d2 += e * e;
    }
    d2.sqrt()
}

/// Ray / AABB slab test for t in [0, max_t].
#[inline]
fn slab_hit(o: &[f64; 3], inv: &[f64; 3], mins: &[f64; 3], maxs: &[f64; 3], max_t: f64) -> bool {
    let mut t0 = 0.0f64;
    let mut t1 = max_t;
    for k in 0..3 {
        let a = (mins[k] - o[k]) * inv[k];
        let b = (maxs[k] - o[k]) * inv[k];
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        // NaN (0 * inf when the origin lies on a slab plane) keeps the box.
        if lo > t0 {
            t0 = lo;
        }
        if hi < t1 {
            t1 = hi;
        }
        if t0 > t1 {
            return false;
        }
    }
    true
}

/// Appearance groups used when `look_alike` is set.
mod group {
    pub const WALL: u32 = 0;
    pub const SHELF: u32 = 1;
    pub const FLOOR: u32 = 2;
    pub const CONNECTOR: u32 = 3;
    pub const CLUTTER_BASE: u32 = 10;
}

struct Builder {
    rng: ChaCha8Rng,
    look_alike: bool,
    objects: Vec<WorldObject>,
}

impl Builder {
    fn push(&mut self, shape: ObjectShape, iso: Isometry3<f64>, g: u32) {
        let texture_seed = self.rng.random::<u64>();
        self.objects.push(WorldObject {
            shape,
            world_from_object: iso,
            texture_seed,
            appearance_group: self.look_alike.then_some(g),
        });
    }

    /// Axis-aligned box spanning `lo..hi`.
    fn add_box(&mut self, lo: Vector3<f64>, hi: Vector3<f64>, g: u32) {
        let c = (lo + hi) / 2.0;
        let h = (hi - lo) / 2.0;
        self.push(
            ObjectShape::Cuboid { half_extents_m: h },
            Isometry3::translation(c.x, c.y, c.z),
            g,
        );
    }
}

/// Free-space keep-out used while placing generated clutter: points of the
/// trajectory and the minimum distance clutter must keep from them.
#[derive(Debug, Clone, Default)]
pub struct KeepOut {
    /// Points to keep clear \[m\], world frame.
    pub points: Vec<Vector3<f64>>,
    /// Minimum distance from a clutter object to every point \[m\].
    pub clearance_m: f64,
}

/// Generates the world of `cfg` from `seed` (stream 0 of ChaCha8). Clutter
/// is rejection-sampled to keep `keep_out.clearance_m` from `keep_out.points`
/// (and, in multifloor layouts, off the connector strips); an object that
/// finds no free spot in [`CLUTTER_ATTEMPTS`] draws is skipped.
pub fn generate_world(
    cfg: &WorldConfig,
    seed: u64,
    keep_out: &KeepOut,
) -> Result<World, ConfigError> {
    cfg.validate("world")?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(0);
    let mut b = Builder {
        rng,
        look_alike: cfg.look_alike,
        objects: Vec::new(),
    };
    let [lx, ly, h] = cfg.size_m;
    let t = cfg.wall_thickness_m;
    let storeys = match cfg.layout {
        LayoutKind::Multifloor => cfg.floors,
        _ => 1,
    };
    let total_h = h * storeys as f64;
    // Clutter exclusion rectangles (x0, x1, y0, y1) in addition to the keep-out.
    let mut no_clutter: Vec<[f64; 4]> = Vec::new();
    if cfg.layout != LayoutKind::Shapes {
        // Ground, ceiling and four walls enclosing the interior.
        let ground_half = 0.5 * lx.max(ly) + t + 1.0;
        b.push(
            ObjectShape::Ground {
                half_extent_m: ground_half,
            },
            Isometry3::identity(),
            group::FLOOR,
        );
        let (hx, hy) = (lx / 2.0, ly / 2.0);
        b.add_box(
            Vector3::new(-hx - t, -hy - t, total_h),
            Vector3::new(hx + t, hy + t, total_h + t),
            group::WALL,
        );
        b.add_box(
            Vector3::new(-hx - t, -hy - t, 0.0),
            Vector3::new(-hx, hy + t, total_h),
            group::WALL,
        );
        b.add_box(
            Vector3::new(hx, -hy - t, 0.0),
            Vector3::new(hx + t, hy + t, total_h),
            group::WALL,
        );
        b.add_box(
            Vector3::new(-hx, -hy - t, 0.0),
            Vector3::new(hx, -hy, total_h),
            group::WALL,
        );
        b.add_box(
            Vector3::new(-hx, hy, 0.0),
            Vector3::new(hx, hy + t, total_h),
            group::WALL,
        );
    }
    match cfg.layout {
        LayoutKind::Room | LayoutKind::Shapes => {}
        LayoutKind::Warehouse => {
            let rows = cfg.shelf_rows;
            for j in 0..rows {
                let yc = -ly / 2.0 + (j as f64 + 1.0) * ly / (rows as f64 + 1.0);
                let lo = Vector3::new(
                    -lx / 2.0 + cfg.shelf_end_gap_m,
                    yc - cfg.shelf_depth_m / 2.0,
                    0.0,
                );
                let hi = Vector3::new(
                    lx / 2.0 - cfg.shelf_end_gap_m,
                    yc + cfg.shelf_depth_m / 2.0,
                    cfg.shelf_height_m,
                );
                b.add_box(lo, hi, group::SHELF);
                no_clutter.push([lo.x - 0.3, hi.x + 0.3, lo.y - 0.3, hi.y + 0.3]);
            }
        }
        LayoutKind::Multifloor => {
            add_multifloor(&mut b, cfg, &mut no_clutter);
        }
    }
    if cfg.layout != LayoutKind::Shapes {
        for k in 0..storeys {
            add_clutter(&mut b, cfg, k as f64 * h, keep_out, &no_clutter);
        }
    }
    for (i, s) in cfg.shapes.iter().enumerate() {
        let shape = match s.kind {
            ShapeKind::Ground => ObjectShape::Ground {
                half_extent_m: s.half_extent_m,
            },
            ShapeKind::Cuboid => ObjectShape::Cuboid {
                half_extents_m: Vector3::from(s.half_extents_m),
            },
            ShapeKind::Cylinder => ObjectShape::Cylinder {
                half_height_m: s.half_height_m,
                radius_m: s.radius_m,
            },
            ShapeKind::Ball => ObjectShape::Ball {
                radius_m: s.radius_m,
            },
            ShapeKind::Trimesh => ObjectShape::TriMesh {
                vertices: s.vertices_m.iter().map(|v| Point3::from(*v)).collect(),
                triangles: s.triangles.clone(),
            },
        };
        b.objects.push(WorldObject {
            shape,
            world_from_object: s.world_from_object(),
            texture_seed: s
                .texture_seed
                .unwrap_or_else(|| splitmix64(seed ^ 0x5A4E_0000_0000_0000 ^ i as u64)),
            appearance_group: s.appearance_group,
        });
    }
    let n_generated = b.objects.len() - cfg.shapes.len();
    World::new(b.objects).map_err(|e| {
        // Re-label errors of explicit shapes with their config path.
        match e
            .field
            .strip_prefix("world.objects[")
            .and_then(|s| s.strip_suffix(']'))
        {
            Some(idx) => match idx.parse::<usize>() {
                Ok(i) if i >= n_generated => {
                    ConfigError::new(format!("world.shapes[{}]", i - n_generated), e.message)
                }
                _ => e,
            },
            None => e,
        }
    })
}

/// Storey slabs with holes over the connector of the storey below, plus the
/// ramps or stairs. Connector `k` joins storey `k` to `k + 1`; even `k` use the
/// north strip (`y` near `+size_m[1]/2`) and rise towards +x, odd `k` use the
/// south strip and rise towards -x. Both span `x in [-L/2, L/2]` with
/// `L = connector_length_m`.
fn add_multifloor(b: &mut Builder, cfg: &WorldConfig, no_clutter: &mut Vec<[f64; 4]>) {
    let [lx, ly, h] = cfg.size_m;
    let t = cfg.wall_thickness_m;
    let w = cfg.connector_width_m;
    let a = cfg.connector_length_m / 2.0;
    let (hx, hy) = (lx / 2.0, ly / 2.0);
    let strip = |k: usize| -> (f64, f64) {
        if k.is_multiple_of(2) {
            (hy - w, hy)
        } else {
            (-hy, -hy + w)
        }
    };
    for (y0, y1) in [strip(0), strip(1)] {
        no_clutter.push([-a - 0.5, a + 0.5, y0 - 0.3, y1 + 0.3]);
    }
    for k in 1..cfg.floors {
        let z = k as f64 * h;
        let (y0, y1) = strip(k - 1);
        // Main slab: the full floor except the hole strip.
        let (my0, my1) = if !k.is_multiple_of(2) {
            (-hy, y0)
        } else {
            (y1, hy)
        };
        b.add_box(
            Vector3::new(-hx, my0, z - t),
            Vector3::new(hx, my1, z),
            group::FLOOR,
        );
        // The strip ends beside the hole.
        b.add_box(
            Vector3::new(-hx, y0, z - t),
            Vector3::new(-a, y1, z),
            group::FLOOR,
        );
        b.add_box(
            Vector3::new(a, y0, z - t),
            Vector3::new(hx, y1, z),
            group::FLOOR,
        );
    }
    for k in 0..cfg.floors - 1 {
        let z0 = k as f64 * h;
        let (y0, y1) = strip(k);
        let yc = (y0 + y1) / 2.0;
        let rising_plus_x = k.is_multiple_of(2);
        match cfg.connector {
            ConnectorKind::Ramp => {
                let len = (4.0 * a * a + h * h).sqrt();
                let theta = (h / (2.0 * a)).atan();
                let q = rot(Vector3::y(), if rising_plus_x { -theta } else { theta });
                let normal = q * Vector3::z();
                let top_centre = Vector3::new(0.0, yc, z0 + h / 2.0);
                let c = top_centre - normal * (t / 2.0);
                b.push(
                    ObjectShape::Cuboid {
                        half_extents_m: Vector3::new(len / 2.0, w / 2.0, t / 2.0),
                    },
                    Isometry3::from_parts(Translation3::from(c), q),
                    group::CONNECTOR,
                );
            }
            ConnectorKind::Stairs => {
                let n = (h / MAX_STAIR_RISER_M).ceil().max(1.0) as usize;
                let run = 2.0 * a / n as f64;
                for i in 0..n {
                    let top = z0 + (i as f64 + 1.0) * h / n as f64;
                    let (x0, x1) = if rising_plus_x {
                        (-a + i as f64 * run, -a + (i as f64 + 1.0) * run)
                    } else {
                        (a - (i as f64 + 1.0) * run, a - i as f64 * run)
                    };
                    let bottom = if k == 0 { 0.0 } else { z0 - t };
                    b.add_box(
                        Vector3::new(x0, y0, bottom),
                        Vector3::new(x1, y1, top),
                        group::CONNECTOR,
                    );
                }
            }
        }
    }
}

/// Attempts per clutter object before it is skipped.
pub const CLUTTER_ATTEMPTS: usize = 200;

fn add_clutter(
    b: &mut Builder,
    cfg: &WorldConfig,
    floor_z: f64,
    keep_out: &KeepOut,
    no_clutter: &[[f64; 4]],
) {
    let [lx, ly, h] = cfg.size_m;
    let [smin, smax] = cfg.clutter_size_m;
    for _ in 0..cfg.clutter_count {
        for _attempt in 0..CLUTTER_ATTEMPTS {
            let kind = b.rng.random_range(0..10u32);
            let s = [
                b.rng.random_range(smin..=smax),
                b.rng.random_range(smin..=smax),
                b.rng.random_range(smin..=smax).min(h * 0.8),
            ];
            let x = b.rng.random_range(-lx / 2.0..=lx / 2.0);
            let y = b.rng.random_range(-ly / 2.0..=ly / 2.0);
            let yaw = b.rng.random_range(0.0..std::f64::consts::TAU);
            let (shape, iso, g, r_xy) = if kind < 5 {
                let he = Vector3::new(s[0] / 2.0, s[1] / 2.0, s[2] / 2.0);
                (
                    ObjectShape::Cuboid { half_extents_m: he },
                    Isometry3::from_parts(
                        Translation3::new(x, y, floor_z + he.z),
                        rot(Vector3::z(), yaw),
                    ),
                    group::CLUTTER_BASE,
                    (he.x * he.x + he.y * he.y).sqrt(),
                )
            } else if kind < 8 {
                let r = s[0] / 2.0;
                let hh = s[2];
                (
                    ObjectShape::Cylinder {
                        half_height_m: hh / 2.0,
                        radius_m: r,
                    },
                    Isometry3::translation(x, y, floor_z + hh / 2.0),
                    group::CLUTTER_BASE + 1,
                    r,
                )
            } else {
                let r = s[0] / 2.0;
                (
                    ObjectShape::Ball { radius_m: r },
                    Isometry3::translation(x, y, floor_z + r),
                    group::CLUTTER_BASE + 2,
                    r,
                )
            };
            // Inside the walls?
            if x - r_xy < -lx / 2.0
                || x + r_xy > lx / 2.0
                || y - r_xy < -ly / 2.0
                || y + r_xy > ly / 2.0
            {
                continue;
            }
            if no_clutter
                .iter()
                .any(|z| x + r_xy > z[0] && x - r_xy < z[1] && y + r_xy > z[2] && y - r_xy < z[3])
            {
                continue;
            }
            let probe = World::new(vec![WorldObject {
                shape: shape.clone(),
                world_from_object: iso,
                texture_seed: 0,
                appearance_group: None,
            }]);
            let Ok(probe) = probe else { continue };
            let clear = keep_out
                .points
                .iter()
                .all(|p| probe.distance_to_solid(p, keep_out.clearance_m) >= keep_out.clearance_m);
            if clear {
                b.push(shape, iso, g);
                break;
            }
        }
    }
}
