//! The neutral scene description the renderer draws, and tessellation of primitive shapes
//! into textured triangle meshes.
//!
//! Every mesh carries *surface coordinates* in metres (`surface_m`), not texture
//! coordinates: the renderer turns them into texture coordinates at one fixed texel density
//! ([`crate::TextureStyle::texels_per_metre`]), so a texel has the same size on every
//! surface. The shapes are the simulator's own [`sim::ObjectShape`], with its conventions:
//! a cylinder's axis is its local `z`; the ground is the top face `z = 0` of its slab (z up;
//! only the top face is drawn).

use nalgebra::{Isometry3, Point3, Vector3};
use sim::ObjectShape;

use crate::texture::TextureSpec;

/// One textured triangle mesh in the world frame.
#[derive(Clone, Debug, PartialEq)]
pub struct TexturedMesh {
    /// Vertex positions in the world frame, metres.
    pub positions: Vec<Point3<f64>>,
    /// Per-vertex surface coordinates, metres (texture lookup = `surface_m · density`).
    pub surface_m: Vec<[f64; 2]>,
    /// Triangle list, three indices per triangle.
    pub indices: Vec<u32>,
    /// The surface's texture.
    pub texture: TextureSpec,
    /// Metric size `[u, v]` the texture must cover before it repeats (sets its resolution).
    pub texture_extent_m: [f64; 2],
}

/// Everything the renderer draws: static, textured, in the world frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scene {
    /// The meshes.
    pub meshes: Vec<TexturedMesh>,
}

/// Maximum chord-to-arc distance when tessellating curved surfaces, metres.
pub const TESSELLATION_TOLERANCE_M: f64 = 0.5e-3;
/// Quads per side of the ground grid (keeps triangles small for clipping precision).
pub const GROUND_SUBDIVISIONS: u32 = 16;

fn segments_for_radius(radius_m: f64) -> u32 {
    // Sagitta r (1 − cos(π / n)) ≤ tol.
    let ratio = (1.0 - TESSELLATION_TOLERANCE_M / radius_m.max(1e-6)).clamp(-1.0, 1.0);
    let n = (std::f64::consts::PI / ratio.acos()).ceil();
    (n as u32).clamp(16, 512)
}

/// Deterministic per-face offset (metres) so faces of one object show different texture.
fn face_offset(texture: &TextureSpec, face: u64, extent: [f64; 2]) -> [f64; 2] {
    let seed = match texture {
        TextureSpec::Procedural { seed } => *seed,
        TextureSpec::Solid { .. } => 0,
    };
    let h = |k: u64| {
        let mut z = seed ^ face.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ k;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    [h(1) * extent[0], h(2) * extent[1]]
}

struct Builder {
    positions: Vec<Point3<f64>>,
    surface_m: Vec<[f64; 2]>,
    indices: Vec<u32>,
}

impl Builder {
    fn new() -> Self {
        Self {
            positions: Vec::new(),
            surface_m: Vec::new(),
            indices: Vec::new(),
        }
    }
    fn vertex(&mut self, p: Point3<f64>, uv: [f64; 2]) -> u32 {
        self.positions.push(p);
        self.surface_m.push(uv);
        (self.positions.len() - 1) as u32
    }
    /// Grid over a parallelogram `origin + s·du + t·dv`, s, t ∈ [0, 1], n × m quads.
    /// With `transpose` the surface coordinates run along `dv` first (geometry unchanged).
    fn grid(
        &mut self,
        origin: Point3<f64>,
        du: Vector3<f64>,
        dv: Vector3<f64>,
        n: u32,
        m: u32,
        uv0: [f64; 2],
        transpose: bool,
    ) {
        let base = self.positions.len() as u32;
        let (lu, lv) = (du.norm(), dv.norm());
        for j in 0..=m {
            for i in 0..=n {
                let (s, t) = (i as f64 / n as f64, j as f64 / m as f64);
                let uv = if transpose {
                    [t * lv, s * lu]
                } else {
                    [s * lu, t * lv]
                };
                self.vertex(origin + du * s + dv * t, [uv0[0] + uv[0], uv0[1] + uv[1]]);
            }
        }
        for j in 0..m {
            for i in 0..n {
                let a = base + j * (n + 1) + i;
                let (b, c, d) = (a + 1, a + n + 1, a + n + 2);
                self.indices.extend_from_slice(&[a, b, d, a, d, c]);
            }
        }
    }
    fn finish(
        self,
        world_from_object: &Isometry3<f64>,
        texture: TextureSpec,
        extent: [f64; 2],
    ) -> TexturedMesh {
        TexturedMesh {
            positions: self
                .positions
                .iter()
                .map(|p| world_from_object * p)
                .collect(),
            surface_m: self.surface_m,
            indices: self.indices,
            texture,
            texture_extent_m: extent,
        }
    }
}

/// Tessellate a shape placed at `world_from_object` into a textured mesh.
pub fn shape_mesh(
    shape: &ObjectShape,
    world_from_object: &Isometry3<f64>,
    texture: TextureSpec,
) -> TexturedMesh {
    let mut b = Builder::new();
    let extent = match shape {
        ObjectShape::Ground { half_extent_m } => ground(&mut b, *half_extent_m),
        ObjectShape::Cuboid { half_extents_m } => cuboid(&mut b, half_extents_m, &texture),
        ObjectShape::Cylinder {
            half_height_m,
            radius_m,
        } => cylinder(&mut b, *half_height_m, *radius_m, &texture),
        ObjectShape::Ball { radius_m } => ball(&mut b, *radius_m),
        ObjectShape::TriMesh {
            vertices,
            triangles,
        } => tri_mesh(&mut b, vertices, triangles, &texture),
    };
    b.finish(world_from_object, texture, extent)
}

/// The ground's top face `[-l, l]²` at `z = 0`, a grid of [`GROUND_SUBDIVISIONS`]² quads.
/// Returns the texture extent.
fn ground(b: &mut Builder, l: f64) -> [f64; 2] {
    let n = GROUND_SUBDIVISIONS;
    b.grid(
        Point3::new(-l, -l, 0.0),
        Vector3::x() * 2.0 * l,
        Vector3::y() * 2.0 * l,
        n,
        n,
        [0.0, 0.0],
        false,
    );
    [2.0 * l, 2.0 * l]
}

/// The six faces of a centred box of half extents `h`, long faces subdivided. Returns the
/// texture extent.
fn cuboid(b: &mut Builder, h: &Vector3<f64>, texture: &TextureSpec) -> [f64; 2] {
    // Texture covers the longest side along u and the middle one along v; every face
    // maps its longer side to u.
    let mut sides = [2.0 * h.x, 2.0 * h.y, 2.0 * h.z];
    sides.sort_by(|a, b| b.total_cmp(a));
    let extent = [sides[0], sides[1]];
    let (x, y, z) = (h.x, h.y, h.z);
    // (origin, du, dv) per face, outward normal du × dv.
    let faces = [
        (
            Point3::new(x, -y, -z),
            Vector3::new(0.0, 2.0 * y, 0.0),
            Vector3::new(0.0, 0.0, 2.0 * z),
        ),
        (
            Point3::new(-x, y, -z),
            Vector3::new(0.0, -2.0 * y, 0.0),
            Vector3::new(0.0, 0.0, 2.0 * z),
        ),
        (
            Point3::new(x, y, -z),
            Vector3::new(-2.0 * x, 0.0, 0.0),
            Vector3::new(0.0, 0.0, 2.0 * z),
        ),
        (
            Point3::new(-x, -y, -z),
            Vector3::new(2.0 * x, 0.0, 0.0),
            Vector3::new(0.0, 0.0, 2.0 * z),
        ),
        (
            Point3::new(-x, -y, z),
            Vector3::new(2.0 * x, 0.0, 0.0),
            Vector3::new(0.0, 2.0 * y, 0.0),
        ),
        (
            Point3::new(-x, y, -z),
            Vector3::new(2.0 * x, 0.0, 0.0),
            Vector3::new(0.0, -2.0 * y, 0.0),
        ),
    ];
    for (k, (o, du, dv)) in faces.into_iter().enumerate() {
        // Subdivide long faces (walls of a room) so no triangle spans more than ~2 m.
        let n = (du.norm() / 2.0).ceil().max(1.0) as u32;
        let m = (dv.norm() / 2.0).ceil().max(1.0) as u32;
        let transpose = du.norm() < dv.norm();
        b.grid(
            o,
            du,
            dv,
            n,
            m,
            face_offset(texture, k as u64, extent),
            transpose,
        );
    }
    extent
}

/// A centred cylinder along z: the side in rows of at most 2 m, then the `+z` and `−z`
/// caps as fans. Returns the texture extent.
fn cylinder(b: &mut Builder, hh: f64, r: f64, texture: &TextureSpec) -> [f64; 2] {
    let n = segments_for_radius(r);
    let circ = std::f64::consts::TAU * r;
    let extent = [circ.max(2.0 * r), (2.0 * hh).max(2.0 * r)];
    let rows = (2.0 * hh / 2.0).ceil().max(1.0) as u32;
    let base = b.positions.len() as u32;
    for j in 0..=rows {
        let z = -hh + 2.0 * hh * j as f64 / rows as f64;
        for i in 0..=n {
            let phi = std::f64::consts::TAU * i as f64 / n as f64;
            b.vertex(
                Point3::new(r * phi.cos(), r * phi.sin(), z),
                [phi * r, z + hh],
            );
        }
    }
    for j in 0..rows {
        for i in 0..n {
            let a = base + j * (n + 1) + i;
            let (bb, c, d) = (a + 1, a + n + 1, a + n + 2);
            b.indices.extend_from_slice(&[a, bb, d, a, d, c]);
        }
    }
    for (k, z) in [(1u64, hh), (2, -hh)] {
        let off = face_offset(texture, k, extent);
        let centre = b.vertex(Point3::new(0.0, 0.0, z), [off[0] + r, off[1] + r]);
        let ring = b.positions.len() as u32;
        for i in 0..n {
            let phi = std::f64::consts::TAU * i as f64 / n as f64;
            let (px, py) = (r * phi.cos(), r * phi.sin());
            b.vertex(Point3::new(px, py, z), [off[0] + r + px, off[1] + r + py]);
        }
        for i in 0..n {
            let (p, q) = (ring + i, ring + (i + 1) % n);
            // Counter-clockwise seen from outside: +z cap (φ increasing), −z reversed.
            let tri = if z > 0.0 {
                [centre, p, q]
            } else {
                [centre, q, p]
            };
            b.indices.extend_from_slice(&tri);
        }
    }
    extent
}

/// A centred sphere as a latitude-longitude grid. Returns the texture extent.
fn ball(b: &mut Builder, r: f64) -> [f64; 2] {
    let n = segments_for_radius(r);
    let rings = n.div_ceil(2);
    let extent = [std::f64::consts::TAU * r, std::f64::consts::PI * r];
    let base = b.positions.len() as u32;
    for j in 0..=rings {
        let theta = std::f64::consts::PI * j as f64 / rings as f64;
        for i in 0..=n {
            let phi = std::f64::consts::TAU * i as f64 / n as f64;
            let p = Point3::new(
                r * theta.sin() * phi.cos(),
                r * theta.sin() * phi.sin(),
                r * theta.cos(),
            );
            b.vertex(p, [phi * r, theta * r]);
        }
    }
    for j in 0..rings {
        for i in 0..n {
            let a = base + j * (n + 1) + i;
            let (bb, c, d) = (a + 1, a + n + 1, a + n + 2);
            // φ̂ × θ̂ points inwards: reverse to keep outward faces counter-clockwise.
            b.indices.extend_from_slice(&[a, d, bb, a, c, d]);
        }
    }
    extent
}

/// An arbitrary triangle mesh, textured triplanar. Returns the texture extent.
fn tri_mesh(
    b: &mut Builder,
    vertices: &[Point3<f64>],
    triangles: &[[u32; 3]],
    texture: &TextureSpec,
) -> [f64; 2] {
    // Triplanar: each triangle is projected on the axis plane most facing it, with
    // unshared vertices so neighbouring triangles may use different planes.
    let (mut lo, mut hi) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
    for v in vertices {
        lo = lo.inf(&v.coords);
        hi = hi.sup(&v.coords);
    }
    let e = (hi - lo).max().max(1e-3);
    let extent = [e, e];
    for tri in triangles {
        let p = tri.map(|i| vertices[i as usize]);
        let nrm = (p[1] - p[0]).cross(&(p[2] - p[0]));
        let axis = nrm.iamax();
        let off = face_offset(texture, 10 + axis as u64, extent);
        for q in p {
            let d = q.coords - lo;
            let uv = match axis {
                0 => [d.y, d.z],
                1 => [d.x, d.z],
                _ => [d.x, d.y],
            };
            let idx = b.vertex(q, [uv[0] + off[0], uv[1] + off[1]]);
            b.indices.push(idx);
        }
    }
    extent
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cuboid_vertices_lie_on_the_box() {
        let h = Vector3::new(1.0, 2.0, 0.5);
        let m = shape_mesh(
            &ObjectShape::Cuboid { half_extents_m: h },
            &Isometry3::identity(),
            TextureSpec::Solid { gray: 1.0 },
        );
        for p in &m.positions {
            let on_face = (p.x.abs() - h.x).abs() < 1e-12
                || (p.y.abs() - h.y).abs() < 1e-12
                || (p.z.abs() - h.z).abs() < 1e-12;
            assert!(
                on_face
                    && p.x.abs() <= h.x + 1e-12
                    && p.y.abs() <= h.y + 1e-12
                    && p.z.abs() <= h.z + 1e-12
            );
        }
        assert_eq!(m.indices.len() % 3, 0);
    }

    #[test]
    fn ball_vertices_on_sphere() {
        let m = shape_mesh(
            &ObjectShape::Ball { radius_m: 0.3 },
            &Isometry3::translation(1.0, 0.0, 0.0),
            TextureSpec::Procedural { seed: 1 },
        );
        for p in &m.positions {
            assert!(((p - Point3::new(1.0, 0.0, 0.0)).norm() - 0.3).abs() < 1e-12);
        }
    }
}
