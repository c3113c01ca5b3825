//! Feature points on a moving object's surface, uniform by area, in the
//! body frame (they move with it).

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::world::ObjectShape;

/// A feature point fixed on a moving object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyLandmark {
    /// Landmark id (at least [`super::DYNAMIC_LANDMARK_ID_BASE`]).
    pub id: u64,
    /// The object it lies on (index into the `[[dynamic_objects]]` list).
    pub body: usize,
    /// Position in the body frame \[m\].
    pub p_in_body: Vector3<f64>,
    /// Outward unit normal in the body frame.
    pub normal_in_body: Vector3<f64>,
}

/// `count` points uniform by area on `shape` (cuboid, cylinder with its
/// axis along z, or ball; centred), with their outward normals.
pub fn sample_surface(
    shape: &ObjectShape,
    count: usize,
    seed: u64,
) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut u = move || rng.random::<f64>();
    let mut out = Vec::with_capacity(count);
    for _ in 0..count {
        let point = match shape {
            ObjectShape::Cuboid { half_extents_m: h } => {
                // Faces ±x, ±y, ±z with areas 4 h_y h_z, 4 h_x h_z, 4 h_x h_y.
                let areas = [h.y * h.z, h.x * h.z, h.x * h.y];
                let total: f64 = areas.iter().sum();
                let mut pick = u() * total;
                let mut axis = 2;
                for (k, a) in areas.iter().enumerate() {
                    if pick < *a {
                        axis = k;
                        break;
                    }
                    pick -= a;
                }
                let sign = if u() < 0.5 { -1.0 } else { 1.0 };
                let mut p = Vector3::zeros();
                for k in 0..3 {
                    p[k] = if k == axis {
                        sign * h[k]
                    } else {
                        (2.0 * u() - 1.0) * h[k]
                    };
                }
                let mut n = Vector3::zeros();
                n[axis] = sign;
                (p, n)
            }
            ObjectShape::Cylinder {
                half_height_m: hh,
                radius_m: r,
            } => {
                let side = 2.0 * std::f64::consts::PI * r * 2.0 * hh;
                let caps = 2.0 * std::f64::consts::PI * r * r;
                if u() * (side + caps) < side {
                    let phi = std::f64::consts::TAU * u();
                    let n = Vector3::new(phi.cos(), phi.sin(), 0.0);
                    (n * *r + Vector3::z() * ((2.0 * u() - 1.0) * hh), n)
                } else {
                    let (rho, phi) = (r * u().sqrt(), std::f64::consts::TAU * u());
                    let sign = if u() < 0.5 { -1.0 } else { 1.0 };
                    (
                        Vector3::new(rho * phi.cos(), rho * phi.sin(), sign * hh),
                        Vector3::z() * sign,
                    )
                }
            }
            ObjectShape::Ball { radius_m: r } => {
                let z = 2.0 * u() - 1.0;
                let phi = std::f64::consts::TAU * u();
                let s = (1.0 - z * z).max(0.0).sqrt();
                let n = Vector3::new(s * phi.cos(), s * phi.sin(), z);
                (n * *r, n)
            }
            ObjectShape::Ground { .. } | ObjectShape::TriMesh { .. } => {
                unreachable!("moving objects are cuboids, cylinders or balls")
            }
        };
        out.push(point);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every sample lies on the surface with a unit outward normal.
    #[test]
    fn samples_lie_on_the_surface() {
        let shapes = [
            ObjectShape::Cuboid {
                half_extents_m: Vector3::new(0.3, 0.2, 0.1),
            },
            ObjectShape::Cylinder {
                half_height_m: 0.8,
                radius_m: 0.2,
            },
            ObjectShape::Ball { radius_m: 0.11 },
        ];
        for s in &shapes {
            for (p, n) in sample_surface(s, 500, 7) {
                assert!((n.norm() - 1.0).abs() < 1e-12);
                let on = match s {
                    ObjectShape::Cuboid { half_extents_m: h } => {
                        (0..3).any(|k| (p[k].abs() - h[k]).abs() < 1e-12 && n[k] != 0.0)
                            && (0..3).all(|k| p[k].abs() <= h[k] + 1e-12)
                    }
                    ObjectShape::Cylinder {
                        half_height_m: hh,
                        radius_m: r,
                    } => {
                        let rho = p.x.hypot(p.y);
                        ((rho - r).abs() < 1e-12 && p.z.abs() <= hh + 1e-12)
                            || ((p.z.abs() - hh).abs() < 1e-12 && rho <= r + 1e-12)
                    }
                    ObjectShape::Ball { radius_m: r } => (p.norm() - r).abs() < 1e-12,
                    _ => false,
                };
                assert!(on, "{p:?} not on {s:?}");
                // Outward: the normal points away from the centre.
                assert!(p.dot(&n) > 0.0);
            }
        }
    }
}
