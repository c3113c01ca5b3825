//! Test support: synthetic trajectories and seeded Gaussian vectors.

use nalgebra::{UnitQuaternion, Vector3};

use super::{PoseSample, SimTransform};

/// Start time of the synthetic trajectories (ns).
pub const T0_NS: i64 = 1_000_000_000;

/// A smooth 3-D Lissajous trajectory with varying attitude, `n` samples `dt_s` apart.
pub fn lissajous(n: usize, dt_s: f64) -> Vec<PoseSample> {
    let dt_ns = (dt_s * 1e9).round() as i64;
    (0..n)
        .map(|i| {
            let t = i as f64 * dt_s;
            PoseSample::new(
                T0_NS + i as i64 * dt_ns,
                UnitQuaternion::from_euler_angles(0.1 * t.sin(), 0.05 * (0.7 * t).cos(), 0.3 * t),
                Vector3::new(
                    10.0 * (0.3 * t).cos(),
                    6.0 * (0.6 * t).sin(),
                    1.5 + (0.45 * t).sin(),
                ),
            )
        })
        .collect()
}

/// A straight line along world x at `speed_mps`, identity attitude.
pub fn straight_line(n: usize, dt_s: f64, speed_mps: f64) -> Vec<PoseSample> {
    let dt_ns = (dt_s * 1e9).round() as i64;
    (0..n)
        .map(|i| {
            PoseSample::new(
                T0_NS + i as i64 * dt_ns,
                UnitQuaternion::identity(),
                Vector3::new(speed_mps * i as f64 * dt_s, 0.0, 0.0),
            )
        })
        .collect()
}

/// Applies `t` to every pose.
pub fn transform_traj(t: &SimTransform, traj: &[PoseSample]) -> Vec<PoseSample> {
    traj.iter().map(|p| t.apply_pose(p)).collect()
}

pub use seeded::SplitMix64;

/// Vector of three standard normals (Box–Muller), drawn x, y, z.
pub fn normal3(rng: &mut SplitMix64) -> Vector3<f64> {
    Vector3::new(rng.normal(), rng.normal(), rng.normal())
}
