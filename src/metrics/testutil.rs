//! Test support: synthetic trajectories and a tiny seeded Gaussian generator.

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

/// SplitMix64 with Box–Muller normals: deterministic, dependency-free.
pub struct Rng(u64);

impl Rng {
    /// Seeded generator.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// Next raw 64-bit value.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Vector of three standard normals.
    pub fn normal3(&mut self) -> Vector3<f64> {
        Vector3::new(self.normal(), self.normal(), self.normal())
    }
}
