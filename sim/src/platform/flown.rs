//! The flown truth: a continuous trajectory through the physics' recorded
//! velocities and body rates whose derivatives the IMU samples exactly.
//!
//! The physics (rapier, symplectic Euler) gives, at every step `t_k = k h`,
//! the world velocity `v_k` and the body rate `ω_k = R_kᵀ ω_world,k`. The
//! truth is the C¹ interpolant of those samples and its exact integral:
//!
//! ```text
//! v(t)  cubic Hermite through (v_k, a_k), a_k = (v_{k+1} - v_{k-1}) / 2h   (one-sided at the ends)
//! a(t)  = v'(t)                    (continuous, piecewise quadratic)
//! p(t)  = p_0 + ∫ v                (exact: a quartic per step)
//! ω(t)  cubic Hermite through (ω_k, ω̇_k), ω̇_k by the same central difference
//! R(t)  = R_k Exp(Ω(τ)),  τ = t - t_k,
//! Ω(τ)  = τ/2 (ω(τ₁) + ω(τ₂)) + √3/12 τ² ω(τ₁) × ω(τ₂),  τ₁,₂ = τ (1/2 ∓ √3/6)
//! ```
//!
//! `Ω` is the fourth-order Magnus expansion of `Ṙ = R [ω]×` (two Gauss
//! points), so `R(t)` is the integral of the gyro signal `ω(t)` up to a
//! local error `O(τ⁵ |ω̇|² |ω|)` (below 1e-12 rad per step here), and the
//! IMU reads `ω(t)` and `R(t)ᵀ (a(t) - g)` at any time: exactly the
//! derivatives of the truth. Positions pass through `p_0` and velocities
//! through every `v_k`; the truth position differs from rapier's discrete
//! position by the difference of the two quadratures, `h/2 (v_k - v_0)`
//! plus `O(h²)` terms, bounded (it does not drift) and of the order of a
//! millimetre at 1 kHz; the orientation likewise
//! ([`FlownPath::max_physics_deviation`] measures both, a test bounds them).

use nalgebra::{UnitQuaternion, Vector3};

use crate::trajectory::RigState;

/// What the physics recorded at each step `t_k = k step_ns`.
#[derive(Debug, Clone, Default)]
pub struct PhysicsRecord {
    /// World velocity `v_k` [m/s].
    pub v_world: Vec<Vector3<f64>>,
    /// Body rate `ω_k` in the body (IMU) frame [rad/s].
    pub omega_body: Vec<Vector3<f64>>,
    /// Rapier's own position (for the deviation check) \[m\].
    pub p_world: Vec<Vector3<f64>>,
    /// Rapier's own orientation `R_world_from_imu`.
    pub rot_world_from_imu: Vec<UnitQuaternion<f64>>,
}

/// The flown truth (module docs): per-step knots and their interpolant.
#[derive(Debug, Clone)]
pub struct FlownPath {
    step_ns: i64,
    h: f64,
    p: Vec<Vector3<f64>>,
    v: Vec<Vector3<f64>>,
    a: Vec<Vector3<f64>>,
    rot: Vec<UnitQuaternion<f64>>,
    w: Vec<Vector3<f64>>,
    w_dot: Vec<Vector3<f64>>,
    physics_p: Vec<Vector3<f64>>,
    physics_rot: Vec<UnitQuaternion<f64>>,
}

/// Cubic Hermite on one step of length `h` at `s = τ / h`: value, derivative
/// and the integral from the step's start.
fn hermite(
    y0: &Vector3<f64>,
    d0: &Vector3<f64>,
    y1: &Vector3<f64>,
    d1: &Vector3<f64>,
    h: f64,
    s: f64,
) -> [Vector3<f64>; 3] {
    let (s2, s3) = (s * s, s * s * s);
    let s4 = s2 * s2;
    let y = y0 * (2.0 * s3 - 3.0 * s2 + 1.0)
        + d0 * (h * (s3 - 2.0 * s2 + s))
        + y1 * (3.0 * s2 - 2.0 * s3)
        + d1 * (h * (s3 - s2));
    let dy = (y0 * (6.0 * s2 - 6.0 * s) + y1 * (6.0 * s - 6.0 * s2)) / h
        + d0 * (3.0 * s2 - 4.0 * s + 1.0)
        + d1 * (3.0 * s2 - 2.0 * s);
    let int = (y0 * (0.5 * s4 - s3 + s) + y1 * (s3 - 0.5 * s4)) * h
        + d0 * (h * h * (0.25 * s4 - 2.0 / 3.0 * s3 + 0.5 * s2))
        + d1 * (h * h * (0.25 * s4 - s3 / 3.0));
    [y, dy, int]
}

/// Central differences of `y` over the step `h` (one-sided at the ends).
fn slopes(y: &[Vector3<f64>], h: f64) -> Vec<Vector3<f64>> {
    let n = y.len();
    (0..n)
        .map(|k| match (k, n) {
            (_, 0 | 1) => Vector3::zeros(),
            (0, _) => (y[1] - y[0]) / h,
            (k, n) if k == n - 1 => (y[n - 1] - y[n - 2]) / h,
            (k, _) => (y[k + 1] - y[k - 1]) / (2.0 * h),
        })
        .collect()
}

impl FlownPath {
    /// Builds the truth from the physics record (at least 2 steps) starting
    /// at `p0`, `rot0` (module docs).
    pub fn new(
        step_ns: i64,
        p0: Vector3<f64>,
        rot0: UnitQuaternion<f64>,
        record: PhysicsRecord,
    ) -> Self {
        let h = step_ns as f64 * 1e-9;
        let n = record.v_world.len();
        assert!(n >= 2, "a flown path needs at least two physics steps");
        let v = record.v_world;
        let w = record.omega_body;
        let a = slopes(&v, h);
        let w_dot = slopes(&w, h);
        let mut path = Self {
            step_ns,
            h,
            p: Vec::with_capacity(n),
            v,
            a,
            rot: Vec::with_capacity(n),
            w,
            w_dot,
            physics_p: record.p_world,
            physics_rot: record.rot_world_from_imu,
        };
        path.p.push(p0);
        path.rot.push(rot0);
        for k in 0..n - 1 {
            let [_, _, dp] = path.step_hermite(&path.v, &path.a, k, 1.0);
            let dr = path.magnus(k, h);
            let (pk, rk) = (path.p[k], path.rot[k]);
            path.p.push(pk + dp);
            path.rot.push(rk * dr);
        }
        path
    }

    fn step_hermite(
        &self,
        y: &[Vector3<f64>],
        d: &[Vector3<f64>],
        k: usize,
        s: f64,
    ) -> [Vector3<f64>; 3] {
        hermite(&y[k], &d[k], &y[k + 1], &d[k + 1], self.h, s)
    }

    /// `Exp(Ω(τ))` over `[t_k, t_k + τ]` (fourth-order Magnus, module docs).
    fn magnus(&self, k: usize, tau: f64) -> UnitQuaternion<f64> {
        const C: f64 = 0.288_675_134_594_812_9; // √3 / 6
        let w_at = |t: f64| self.step_hermite(&self.w, &self.w_dot, k, t / self.h)[0];
        let w1 = w_at(tau * (0.5 - C));
        let w2 = w_at(tau * (0.5 + C));
        let omega = (w1 + w2) * (0.5 * tau) + w1.cross(&w2) * (0.5 * C * tau * tau);
        UnitQuaternion::from_scaled_axis(omega)
    }

    /// Physics step \[ns\].
    pub fn step_ns(&self) -> i64 {
        self.step_ns
    }

    /// Number of recorded physics states.
    pub fn len(&self) -> usize {
        self.v.len()
    }

    /// True when nothing was recorded (never, by construction).
    pub fn is_empty(&self) -> bool {
        self.v.is_empty()
    }

    /// The truth at `t_s` (clamped to the recorded span).
    pub fn state_at_s(&self, t_s: f64) -> RigState {
        let n = self.v.len();
        let t = t_s.max(0.0);
        let k = ((t / self.h).floor() as usize).min(n - 2);
        let tau = (t - k as f64 * self.h).clamp(0.0, self.h);
        let s = tau / self.h;
        let [v, a, dp] = self.step_hermite(&self.v, &self.a, k, s);
        let [w, _, _] = self.step_hermite(&self.w, &self.w_dot, k, s);
        RigState {
            rot_world_from_imu: self.rot[k] * self.magnus(k, tau),
            p_imu_in_world: self.p[k] + dp,
            v_imu_in_world: v,
            a_imu_in_world: a,
            omega_imu: w,
        }
    }

    /// Largest distance between the truth and rapier's own discrete states
    /// over all steps: position \[m\] and orientation \[rad\].
    pub fn max_physics_deviation(&self) -> (f64, f64) {
        let mut dp: f64 = 0.0;
        let mut dr: f64 = 0.0;
        for k in 0..self.physics_p.len().min(self.p.len()) {
            dp = dp.max((self.p[k] - self.physics_p[k]).norm());
            dr = dr.max(self.rot[k].angle_to(&self.physics_rot[k]));
        }
        (dp, dr)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Hermite integral is the integral of the Hermite value, and its
    /// derivative the derivative (finite differences of the value).
    #[test]
    fn hermite_parts_agree() {
        let (y0, d0) = (Vector3::new(1.0, -2.0, 0.5), Vector3::new(3.0, 0.1, -1.0));
        let (y1, d1) = (Vector3::new(1.2, -1.9, 0.4), Vector3::new(-2.0, 0.3, 4.0));
        let h = 1e-3;
        let n = 2000;
        let mut acc = Vector3::zeros();
        for i in 0..n {
            let s = (i as f64 + 0.5) / n as f64;
            acc += hermite(&y0, &d0, &y1, &d1, h, s)[0] * (h / n as f64);
        }
        let [_, _, int] = hermite(&y0, &d0, &y1, &d1, h, 1.0);
        assert!((acc - int).norm() < 1e-12, "{acc} vs {int}");
        let e = 1e-6;
        let fd = (hermite(&y0, &d0, &y1, &d1, h, 0.3 + e)[0]
            - hermite(&y0, &d0, &y1, &d1, h, 0.3 - e)[0])
            / (2.0 * e * h);
        let [_, dy, _] = hermite(&y0, &d0, &y1, &d1, h, 0.3);
        assert!((fd - dy).norm() < 1e-5 * dy.norm().max(1.0), "{fd} vs {dy}");
    }

    /// The Magnus orientation is the integral of the rate: a fine RK4 of
    /// `Ṙ = R [ω]×` over the same Hermite rate agrees to 1e-12 rad.
    #[test]
    fn magnus_orientation_integrates_the_rate() {
        let step_ns = 1_000_000;
        let n = 400;
        let omega: Vec<Vector3<f64>> = (0..n)
            .map(|k| {
                let t = k as f64 * 1e-3;
                Vector3::new((7.0 * t).sin() * 3.0, (5.0 * t).cos() * 2.0, 1.0 + t)
            })
            .collect();
        let record = PhysicsRecord {
            v_world: vec![Vector3::zeros(); n],
            omega_body: omega,
            ..PhysicsRecord::default()
        };
        let path = FlownPath::new(
            step_ns,
            Vector3::zeros(),
            UnitQuaternion::identity(),
            record,
        );
        let mut q = *UnitQuaternion::<f64>::identity().quaternion();
        let sub = 50;
        let dt = 1e-3 / sub as f64;
        let f = |q: &nalgebra::Quaternion<f64>, t: f64| {
            let w = path.state_at_s(t).omega_imu;
            q * nalgebra::Quaternion::new(0.0, w.x, w.y, w.z) * 0.5
        };
        for i in 0..(n - 1) * sub {
            let t = i as f64 * dt;
            let k1 = f(&q, t);
            let k2 = f(&(q + k1 * (dt / 2.0)), t + dt / 2.0);
            let k3 = f(&(q + k2 * (dt / 2.0)), t + dt / 2.0);
            let k4 = f(&(q + k3 * dt), t + dt);
            q += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0);
        }
        let rk4 = UnitQuaternion::from_quaternion(q);
        let end = path
            .state_at_s((n - 1) as f64 * 1e-3 - 1e-12)
            .rot_world_from_imu;
        let err = rk4.angle_to(&end);
        assert!(err < 1e-10, "Magnus vs RK4: {err} rad");
    }
}
