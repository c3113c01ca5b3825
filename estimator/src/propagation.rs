//! IMU propagation: RK4 mean integration and the error-state transition.
//!
//! Kinematics (paper eq. 4): `Ṙ = R [ω_m − b_g]×`, `ṗ = v`,
//! `v̇ = R (a_m − b_a) + g`, biases constant (random walk in the noise).
//! The mean is integrated with classical RK4 over each IMU interval with the
//! measurements linearly interpolated inside the step (the quaternion is
//! integrated as `q̇ = ½ q ⊗ [0, ω]` and re-normalized).
//!
//! Error state (local orientation error `R_true = R Exp(δθ)`), order
//! `[δθ, δp, δv, δb_g, δb_a]`. Over one interval `k → k+1` of length `Δt`
//! with bias-corrected mid-interval rates `ω̂`, `â`, and `ΔR = Exp(ω̂Δt)`:
//!
//! - `Φ_θθ = R_{k+1}ᵀ R_k` (the error rotates with the body, exact for any ω(t)),
//! - `Φ_vθ = −[v_{k+1} − v_k − gΔt]× R_k`,
//!   `Φ_pθ = −[p_{k+1} − p_k − v_kΔt − ½gΔt²]× R_k` (exact for any a(t): the
//!   integrand `R_k [ΔR(τ) â(τ)]×` integrates to the velocity/position change),
//! - `Φ_pv = IΔt`,
//! - `Φ_θbg = −J_r(ω̂Δt)Δt`, `Φ_vbg = ½Δt² R_{k+1}[â]× J_r`, `Φ_pbg = ⅙Δt³ R_{k+1}[â]× J_r`,
//! - `Φ_vba = −R_k J_l(ω̂Δt)Δt`, `Φ_pba = −Δt² (R_k/3 + R_{k+1}/6)` (trapezoid rules).
//!
//! Discrete noise with white measurement noise held over the interval
//! (variance `σ²/Δt`) and bias random walks (`σ_w²Δt`):
//! `Q = G diag(σ_g²/Δt, σ_a²/Δt) Gᵀ + diag(0, 0, 0, σ_wg²Δt, σ_wa²Δt)` with
//! `G_θ = −J_rΔt`, `G_v = −R_k J_l Δt`, `G_p = −Δt²(R_k/3 + R_{k+1}/6)`.
//!
//! Between two images the per-interval `Φ_k, Q_k` are compounded
//! (`Φ ← Φ_k Φ`, `Q ← Φ_k Q Φ_kᵀ + Q_k`) and applied once (paper eq. 12).
//!
//! **FEJ.** With first-estimate Jacobians the start-of-interval quantities
//! `R_k, p_k, v_k` in `Φ_θθ, Φ_vθ, Φ_pθ` are the *first estimates* of the IMU
//! state at that time (OpenVINS style): for the first interval after an image
//! that is the propagated prior before the image's update; inside a
//! propagation every intermediate state is computed once, so it is its own
//! first estimate. This keeps `Φ(k+2,k+1)Φ(k+1,k) = Φ(k+2,k)` and hence the
//! four unobservable directions (yaw, position) of the linearized system.
//! The bias blocks use the current estimates.

use nalgebra::{Matrix3, Quaternion, SMatrix, UnitQuaternion, Vector3};

use crate::imu_intrinsics::{IMU_CALIB_DIM, ImuIntrinsics, RateJacobians};
use crate::so3::{exp_so3, left_jacobian, right_jacobian, skew};
use crate::true_poses::TruePoses;
use crate::types::{ImuMeasurement, ImuNoise, ImuState};

/// 15×15 error-state matrix.
pub type Mat15 = SMatrix<f64, 15, 15>;

/// Offsets of the IMU error blocks.
pub mod idx {
    /// Orientation error.
    pub const TH: usize = 0;
    /// Position error.
    pub const P: usize = 3;
    /// Velocity error.
    pub const V: usize = 6;
    /// Gyroscope bias error.
    pub const BG: usize = 9;
    /// Accelerometer bias error.
    pub const BA: usize = 12;
}

/// Orientation, position and velocity at one time (the FEJ linearization point).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kinematic {
    /// `R_world_from_imu`.
    pub rot: Matrix3<f64>,
    /// Position in world.
    pub p: Vector3<f64>,
    /// Velocity in world.
    pub v: Vector3<f64>,
}

impl Kinematic {
    /// The kinematic part of an IMU state.
    pub fn of(s: &ImuState) -> Self {
        Self {
            rot: s.rot_world_from_imu.to_rotation_matrix().into_inner(),
            p: s.p_imu_in_world,
            v: s.v_imu_in_world,
        }
    }
}

fn deriv(
    q: &Quaternion<f64>,
    v: &Vector3<f64>,
    w: &Vector3<f64>,
    a: &Vector3<f64>,
    g: &Vector3<f64>,
) -> (Quaternion<f64>, Vector3<f64>, Vector3<f64>) {
    let dq = q * Quaternion::new(0.0, w.x, w.y, w.z) * 0.5;
    let r = UnitQuaternion::from_quaternion(*q);
    (dq, *v, r * a + g)
}

/// One RK4 step of the mean from `s` over `dt_s` with measurements linearly
/// interpolated from `(w0, a0)` to `(w1, a1)` (raw, biases are subtracted here).
pub fn rk4_step(
    s: &ImuState,
    w0: &Vector3<f64>,
    a0: &Vector3<f64>,
    w1: &Vector3<f64>,
    a1: &Vector3<f64>,
    dt_s: f64,
    g: &Vector3<f64>,
) -> ImuState {
    let (bg, ba) = (s.gyro_bias, s.accel_bias);
    let wm = (w0 + w1) * 0.5 - bg;
    let am = (a0 + a1) * 0.5 - ba;
    let (wa, aa) = (w0 - bg, a0 - ba);
    let (wb, ab) = (w1 - bg, a1 - ba);
    rk4_rates(s, [wa, wm, wb], [aa, am, ab], dt_s, g)
}

/// [`rk4_step`] with the IMU intrinsics of [`crate::imu_intrinsics`]: the
/// rates at the start, middle and end of the interval are the corrected ones
/// ([`ImuIntrinsics::correct`] of the interpolated raw measurements).
#[allow(clippy::too_many_arguments)]
pub fn rk4_step_calibrated(
    s: &ImuState,
    w0: &Vector3<f64>,
    a0: &Vector3<f64>,
    w1: &Vector3<f64>,
    a1: &Vector3<f64>,
    dt_s: f64,
    g: &Vector3<f64>,
    intrinsics: &ImuIntrinsics,
) -> ImuState {
    let (bg, ba) = (s.gyro_bias, s.accel_bias);
    let c = |w: &Vector3<f64>, a: &Vector3<f64>| intrinsics.correct(w, a, &bg, &ba);
    let (wa, aa) = c(w0, a0);
    let (wm, am) = c(&((w0 + w1) * 0.5), &((a0 + a1) * 0.5));
    let (wb, ab) = c(w1, a1);
    rk4_rates(s, [wa, wm, wb], [aa, am, ab], dt_s, g)
}

/// The RK4 step on corrected rates at the interval's start, middle and end.
fn rk4_rates(
    s: &ImuState,
    [wa, wm, wb]: [Vector3<f64>; 3],
    [aa, am, ab]: [Vector3<f64>; 3],
    dt_s: f64,
    g: &Vector3<f64>,
) -> ImuState {
    let (bg, ba) = (s.gyro_bias, s.accel_bias);
    let q0 = *s.rot_world_from_imu.quaternion();
    let (p0, v0) = (s.p_imu_in_world, s.v_imu_in_world);
    let h = dt_s;
    let (k1q, k1p, k1v) = deriv(&q0, &v0, &wa, &aa, g);
    let q2 = q0 + k1q * (h / 2.0);
    let v2 = v0 + k1v * (h / 2.0);
    let (k2q, k2p, k2v) = deriv(&q2, &v2, &wm, &am, g);
    let q3 = q0 + k2q * (h / 2.0);
    let v3 = v0 + k2v * (h / 2.0);
    let (k3q, k3p, k3v) = deriv(&q3, &v3, &wm, &am, g);
    let q4 = q0 + k3q * h;
    let v4 = v0 + k3v * h;
    let (k4q, k4p, k4v) = deriv(&q4, &v4, &wb, &ab, g);
    let q = q0 + (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (h / 6.0);
    ImuState {
        t_ns: s.t_ns,
        rot_world_from_imu: UnitQuaternion::from_quaternion(q),
        p_imu_in_world: p0 + (k1p + k2p * 2.0 + k3p * 2.0 + k4p) * (h / 6.0),
        v_imu_in_world: v0 + (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (h / 6.0),
        gyro_bias: bg,
        accel_bias: ba,
    }
}

/// Error-state transition `Φ_k` and discrete noise `Q_k` of one interval.
///
/// `start` is the linearization point at the interval start (first estimate
/// under FEJ), `end` the propagated state, `w_hat`/`a_hat` the bias-corrected
/// mid-interval measurements.
pub fn interval_transition(
    start: &Kinematic,
    end: &Kinematic,
    w_hat: &Vector3<f64>,
    a_hat: &Vector3<f64>,
    dt_s: f64,
    g: &Vector3<f64>,
    noise: &ImuNoise,
) -> (Mat15, Mat15) {
    use idx::*;
    let dt = dt_s;
    let phi_w = w_hat * dt;
    let jr = right_jacobian(&phi_w);
    let jl = left_jacobian(&phi_w);
    let r0 = start.rot;
    let r1 = end.rot;
    let ax = skew(a_hat);
    let mut f = Mat15::identity();
    f.fixed_view_mut::<3, 3>(TH, TH)
        .copy_from(&(r1.transpose() * r0));
    f.fixed_view_mut::<3, 3>(TH, BG).copy_from(&(-jr * dt));
    let dv = end.v - start.v - g * dt;
    let dp = end.p - start.p - start.v * dt - g * (0.5 * dt * dt);
    f.fixed_view_mut::<3, 3>(V, TH)
        .copy_from(&(-skew(&dv) * r0));
    f.fixed_view_mut::<3, 3>(P, TH)
        .copy_from(&(-skew(&dp) * r0));
    f.fixed_view_mut::<3, 3>(P, V)
        .copy_from(&(Matrix3::identity() * dt));
    let r1ax_jr = r1 * ax * jr;
    f.fixed_view_mut::<3, 3>(V, BG)
        .copy_from(&(r1ax_jr * (0.5 * dt * dt)));
    f.fixed_view_mut::<3, 3>(P, BG)
        .copy_from(&(r1ax_jr * (dt * dt * dt / 6.0)));
    let gv = -r0 * jl * dt;
    let gp = -(r0 / 3.0 + r1 / 6.0) * (dt * dt);
    f.fixed_view_mut::<3, 3>(V, BA).copy_from(&gv);
    f.fixed_view_mut::<3, 3>(P, BA).copy_from(&gp);

    let mut q = Mat15::zeros();
    let sg2 = noise.gyroscope_noise_density.powi(2);
    let sa2 = noise.accelerometer_noise_density.powi(2);
    let gth = -jr * dt;
    q.fixed_view_mut::<3, 3>(TH, TH)
        .copy_from(&(gth * gth.transpose() * (sg2 / dt)));
    let ka = sa2 / dt;
    q.fixed_view_mut::<3, 3>(V, V)
        .copy_from(&(gv * gv.transpose() * ka));
    q.fixed_view_mut::<3, 3>(P, P)
        .copy_from(&(gp * gp.transpose() * ka));
    let pv = gp * gv.transpose() * ka;
    q.fixed_view_mut::<3, 3>(P, V).copy_from(&pv);
    q.fixed_view_mut::<3, 3>(V, P).copy_from(&pv.transpose());
    let wg = noise.gyroscope_random_walk.powi(2) * dt;
    let wa = noise.accelerometer_random_walk.powi(2) * dt;
    for i in 0..3 {
        q[(BG + i, BG + i)] = wg;
        q[(BA + i, BA + i)] = wa;
    }
    (f, q)
}

/// `Φ_k` and `Q_k` of one interval with the IMU intrinsics online, and
/// `Φ_k`'s columns on the IMU calibration blocks (`[ImuIntrinsics |
/// GSensitivity]`, 24; see [`crate::imu_intrinsics`]).
///
/// The kinematic blocks are [`interval_transition`]'s. A perturbation `δω`
/// of the corrected mid-interval rate and `δf` of the specific force reach
/// the state through `E_ω = [J_rΔt; −½Δt² R_{k+1}[â]×J_r; −⅙Δt³ R_{k+1}[â]×J_r]`
/// (orientation, velocity, position rows) and `E_f = [0; R_k J_lΔt;
/// Δt²(R_k/3 + R_{k+1}/6)]`, the maps the bias columns of the plain model
/// already use (there `∂ω/∂b_g = −I`, `∂f/∂b_a = −I`). So every column is
/// `E_ω ∂ω/∂x + E_f ∂f/∂x` with the rate Jacobians of `jac`: the biases,
/// the calibration, and the white noise (`Q`, with the gyro noise on the
/// orientation rows only, as in the plain model). A bias error is constant
/// over the interval, a calibration error is not: `∂f/∂x` follows the
/// measured specific force (and `∂ω/∂x` the measured rates), so the
/// orientation row integrates `R_{k+1}ᵀR(τ) ∂ω/∂x(τ)` and the velocity and
/// position rows `R(τ) ∂f/∂x(τ)` by Simpson's rule over the interval's start, middle and
/// end (`jac_ends`, the start and end Jacobians, `jac` the middle's), which
/// keeps them right when the specific force changes sign inside an
/// interval. Likewise the orientation
/// error a calibration error builds up, `δθ(τ) = ∫ ∂ω/∂x`, meets the
/// specific force of the same instant in the velocity and position rows:
/// with both linear between their end values `f_k, f_{k+1}`, `W_k, W_{k+1}`
/// (`W = ∂ω/∂x`), `−∫R[f]×δθ` integrates to
/// `−R_{k+1}Δt²([f_k]×(W_k/8 + W_{k+1}/24) + [f_{k+1}]×(5W_k/24 + W_{k+1}/8))`
/// and its double integral to
/// `−R_{k+1}Δt³([f_k]×(W_k/15 + W_{k+1}/60) + [f_{k+1}]×(7W_k/120 + W_{k+1}/40))`
/// (the plain model's `½Δt²`, `⅙Δt³` when nothing varies).
#[allow(clippy::too_many_arguments)]
pub fn interval_transition_calibrated(
    start: &Kinematic,
    end: &Kinematic,
    w_hat: &Vector3<f64>,
    a_hat: &Vector3<f64>,
    jac: &RateJacobians,
    jac_ends: [&RateJacobians; 2],
    dt_s: f64,
    g: &Vector3<f64>,
    noise: &ImuNoise,
) -> (Mat15, Mat15, SMatrix<f64, 15, IMU_CALIB_DIM>) {
    use idx::*;
    let (mut f, _) = interval_transition(start, end, w_hat, a_hat, dt_s, g, noise);
    let dt = dt_s;
    let phi_w = w_hat * dt;
    let jr = right_jacobian(&phi_w);
    let jl = left_jacobian(&phi_w);
    let (r0, r1) = (start.rot, end.rot);
    let r1ax_jr = r1 * skew(a_hat) * jr;
    let ew = [
        (TH, jr * dt),
        (V, -r1ax_jr * (0.5 * dt * dt)),
        (P, -r1ax_jr * (dt * dt * dt / 6.0)),
    ];
    let ea = [(V, r0 * jl * dt), (P, (r0 / 3.0 + r1 / 6.0) * (dt * dt))];
    // The bias columns.
    for (row, e) in &ew {
        f.fixed_view_mut::<3, 3>(*row, BG)
            .copy_from(&(e * jac.w_bg));
        f.fixed_view_mut::<3, 3>(*row, BA)
            .copy_from(&(e * jac.w_ba));
    }
    for (row, e) in &ea {
        let mut b = f.fixed_view_mut::<3, 3>(*row, BA);
        b += e * jac.a_ba;
    }
    // The calibration columns, with both rates linear over the interval
    // between their end values (module docs of this function).
    let [j0, j1] = jac_ends;
    let mut fx = SMatrix::<f64, 15, IMU_CALIB_DIM>::zeros();
    let r_mid = r0 * exp_so3(&(w_hat * (0.5 * dt)));
    let r1t = r1.transpose();
    fx.fixed_view_mut::<3, IMU_CALIB_DIM>(TH, 0).copy_from(
        &((r1t * r0 * j0.w_calib + r1t * r_mid * jac.w_calib * 4.0 + j1.w_calib) * (dt / 6.0)),
    );
    let (f0x, f1x) = (skew(&j0.f), skew(&j1.f));
    let (w0, w1) = (&j0.w_calib, &j1.w_calib);
    let v_gyro = (f0x * (w0 / 8.0 + w1 / 24.0) + f1x * (w0 * (5.0 / 24.0) + w1 / 8.0)) * (dt * dt);
    let p_gyro =
        (f0x * (w0 / 15.0 + w1 / 60.0) + f1x * (w0 * (7.0 / 120.0) + w1 / 40.0)) * (dt * dt * dt);
    // Simpson's rule over the rotated specific-force Jacobian (exact for
    // the velocity's quadratic and the position's cubic integrand).
    let (a0, am, a1) = (r0 * j0.a_calib, r_mid * jac.a_calib, r1 * j1.a_calib);
    fx.fixed_view_mut::<3, IMU_CALIB_DIM>(V, 0)
        .copy_from(&((a0 + am * 4.0 + a1) * (dt / 6.0) - r1 * v_gyro));
    fx.fixed_view_mut::<3, IMU_CALIB_DIM>(P, 0)
        .copy_from(&((a0 + am * 2.0) * (dt * dt / 6.0) - r1 * p_gyro));
    // The noise n = [n_g; n_a], held over the interval, enters where the
    // biases do, sign flipped (RateJacobians): n W nᵀ does not see it.
    let mut n = SMatrix::<f64, 15, 6>::zeros();
    n.fixed_view_mut::<3, 3>(TH, 0)
        .copy_from(&(ew[0].1 * jac.w_bg));
    n.fixed_view_mut::<3, 3>(TH, 3)
        .copy_from(&(ew[0].1 * jac.w_ba));
    for (row, e) in &ea {
        n.fixed_view_mut::<3, 3>(*row, 3).copy_from(&(e * jac.a_ba));
    }
    let sg2 = noise.gyroscope_noise_density.powi(2) / dt;
    let sa2 = noise.accelerometer_noise_density.powi(2) / dt;
    let w =
        SMatrix::<f64, 6, 6>::from_diagonal(&nalgebra::Vector6::new(sg2, sg2, sg2, sa2, sa2, sa2));
    let mut q = n * w * n.transpose();
    let wg = noise.gyroscope_random_walk.powi(2) * dt;
    let wa = noise.accelerometer_random_walk.powi(2) * dt;
    for i in 0..3 {
        q[(BG + i, BG + i)] += wg;
        q[(BA + i, BA + i)] += wa;
    }
    (f, q, fx)
}

/// Propagation failure.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PropagationError {
    /// No IMU sample at or after the target time (within the allowed gap).
    #[error("no IMU data up to t = {target_ns} ns (last sample at {last_ns:?} ns)")]
    NoImuData {
        /// Target time.
        target_ns: i64,
        /// Last buffered sample.
        last_ns: Option<i64>,
    },
    /// The target is not after the state time.
    #[error("target time {target_ns} ns is not after the state time {state_ns} ns")]
    NotForward {
        /// Target time.
        target_ns: i64,
        /// State time.
        state_ns: i64,
    },
}

/// Result of propagating over all IMU intervals between two images.
#[derive(Clone, Debug)]
pub struct Propagated {
    /// State at the target time.
    pub state: ImuState,
    /// Compounded transition `Φ_total`.
    pub phi: Mat15,
    /// Compounded noise `Q_total`.
    pub q: Mat15,
    /// With the IMU intrinsics online, `Φ_total`'s columns on the IMU
    /// calibration blocks (`[ImuIntrinsics | GSensitivity]`; the calibration
    /// rows are the identity and are not stored).
    pub phi_calib: Option<SMatrix<f64, 15, IMU_CALIB_DIM>>,
    /// Largest gap between consecutive samples that was bridged (s).
    pub max_gap_s: f64,
}

fn lerp(a: &ImuMeasurement, b: &ImuMeasurement, t_ns: i64) -> (Vector3<f64>, Vector3<f64>) {
    if b.t_ns == a.t_ns {
        return (b.gyro, b.accel);
    }
    let s = ((t_ns - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64).clamp(0.0, 1.0);
    (
        a.gyro + (b.gyro - a.gyro) * s,
        a.accel + (b.accel - a.accel) * s,
    )
}

/// Measurement (gyro, accel) at `t_ns` by linear interpolation in `buf`
/// (sorted by time), held constant beyond the ends.
pub(crate) fn sample_at(buf: &[ImuMeasurement], t_ns: i64) -> (Vector3<f64>, Vector3<f64>) {
    let i = buf.partition_point(|m| m.t_ns <= t_ns);
    if i == 0 {
        (buf[0].gyro, buf[0].accel)
    } else if i == buf.len() {
        (buf[i - 1].gyro, buf[i - 1].accel)
    } else {
        lerp(&buf[i - 1], &buf[i], t_ns)
    }
}

/// How propagation accounts for the motion an IMU gap hides: an interval
/// between consecutive samples longer than `threshold_s` uses the
/// measurements interpolated across it, whose error is the motion nobody
/// measured; it is modelled as a constant per-axis error of σ (`gyro_sigma`,
/// `accel_sigma`: the spread of the recent measurements) over the interval,
/// i.e. the noise densities become `sqrt(n² + σ² dt)` for that interval, so
/// the angle error grows by `σ_g dt`, the velocity error by `σ_a dt` and the
/// position error by `σ_a dt² / 2`. Intervals at the IMU's own rate are
/// unchanged.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GapNoise {
    /// Longest interval treated as an ordinary sample interval \[s\].
    pub threshold_s: f64,
    /// Per-axis σ of the unseen angular rate [rad/s].
    pub gyro_sigma: f64,
    /// Per-axis σ of the unseen specific force [m/s²].
    pub accel_sigma: f64,
}

impl GapNoise {
    /// The noise of one interval of `dt_s` (inflated when it is a gap).
    fn noise_for(&self, noise: &ImuNoise, dt_s: f64) -> ImuNoise {
        if self.threshold_s <= 0.0 || dt_s <= self.threshold_s {
            return *noise;
        }
        ImuNoise {
            gyroscope_noise_density: (noise.gyroscope_noise_density.powi(2)
                + self.gyro_sigma.powi(2) * dt_s)
                .sqrt(),
            accelerometer_noise_density: (noise.accelerometer_noise_density.powi(2)
                + self.accel_sigma.powi(2) * dt_s)
                .sqrt(),
            ..*noise
        }
    }
}

/// Propagate `state` to `target_ns` with the samples in `buf` (sorted, strictly
/// increasing). `fej_start` is the linearization point used for the first
/// interval (pass `Kinematic::of(state)` without FEJ). The target may lie up to
/// `max_extrapolation_s` past the last sample (measurement held). With
/// `truth` (the ideal filter of [`crate::true_poses`]) every interval's `Φ`
/// is at the true states instead: start and end kinematics and the biases of
/// the bias-corrected rates are the truth's; the mean and `Q` are the
/// filter's as always.
#[allow(clippy::too_many_arguments)]
pub fn propagate(
    state: &ImuState,
    fej_start: &Kinematic,
    buf: &[ImuMeasurement],
    target_ns: i64,
    g: &Vector3<f64>,
    noise: &ImuNoise,
    max_extrapolation_s: f64,
    gap: &GapNoise,
    truth: Option<&dyn TruePoses>,
    intrinsics: Option<&ImuIntrinsics>,
) -> Result<Propagated, PropagationError> {
    check_target(state, buf, target_ns, max_extrapolation_s)?;
    let mut phi = Mat15::identity();
    let mut q = Mat15::zeros();
    let mut phi_calib = intrinsics.map(|_| SMatrix::<f64, 15, IMU_CALIB_DIM>::zeros());
    let mut s = *state;
    let mut lin = *fej_start;
    let (mut w_prev, mut a_prev) = sample_at(buf, state.t_ns);
    let mut t_prev = state.t_ns;
    let first_inside = buf.partition_point(|m| m.t_ns <= state.t_ns);
    let mut max_gap_s: f64 = 0.0;
    let mut knots = buf[first_inside..]
        .iter()
        .take_while(|m| m.t_ns < target_ns)
        .map(|m| (m.t_ns, m.gyro, m.accel));
    loop {
        let (t_next, w_next, a_next) = match knots.next() {
            Some(k) => k,
            None => {
                let (w, a) = sample_at(buf, target_ns);
                (target_ns, w, a)
            }
        };
        let dt = (t_next - t_prev) as f64 * 1e-9;
        if dt > 0.0 {
            // The gap between real samples is what matters; interpolated knots
            // only split an interval.
            max_gap_s = max_gap_s.max(dt);
            let iv = Interval {
                t: (t_prev, t_next),
                w: (w_prev, w_next),
                a: (a_prev, a_next),
                dt,
            };
            let interval_noise = gap.noise_for(noise, dt);
            let step = match intrinsics {
                None => plain_interval(&s, &lin, &iv, g, &interval_noise, truth),
                Some(intr) => calibrated_interval(&s, &lin, &iv, g, &interval_noise, truth, intr),
            };
            let fk = step.phi;
            if let (Some(phi_x), Some(fx)) = (phi_calib.as_mut(), step.phi_calib) {
                *phi_x = fk * *phi_x + fx;
            }
            phi = fk * phi;
            q = fk * q * fk.transpose() + step.q;
            lin = step.end;
            let next = step.state;
            s = next;
        }
        t_prev = t_next;
        w_prev = w_next;
        a_prev = a_next;
        if t_next >= target_ns {
            break;
        }
    }
    s.t_ns = target_ns;
    q = (q + q.transpose()) * 0.5;
    Ok(Propagated {
        state: s,
        phi,
        q,
        phi_calib,
        max_gap_s,
    })
}

/// One IMU interval: its ends' times and raw measurements, and its length.
struct Interval {
    t: (i64, i64),
    w: (Vector3<f64>, Vector3<f64>),
    a: (Vector3<f64>, Vector3<f64>),
    dt: f64,
}

/// One interval's mean step and transition.
struct IntervalStep {
    state: ImuState,
    /// The linearization point at the interval's end.
    end: Kinematic,
    phi: Mat15,
    q: Mat15,
    phi_calib: Option<SMatrix<f64, 15, IMU_CALIB_DIM>>,
}

/// The plain model's interval (module docs).
fn plain_interval(
    s: &ImuState,
    lin: &Kinematic,
    iv: &Interval,
    g: &Vector3<f64>,
    noise: &ImuNoise,
    truth: Option<&dyn TruePoses>,
) -> IntervalStep {
    let ((w0, w1), (a0, a1)) = (&iv.w, &iv.a);
    let next = rk4_step(s, w0, a0, w1, a1, iv.dt, g);
    let w_mid = (w0 + w1) * 0.5;
    let a_mid = (a0 + a1) * 0.5;
    let (w_hat, a_hat, start, end) = match truth {
        None => (
            w_mid - s.gyro_bias,
            a_mid - s.accel_bias,
            *lin,
            Kinematic::of(&next),
        ),
        Some(t) => true_interval(t, iv.t.0, iv.t.1, &w_mid, &a_mid),
    };
    let (phi, q) = interval_transition(&start, &end, &w_hat, &a_hat, iv.dt, g, noise);
    IntervalStep {
        state: next,
        end,
        phi,
        q,
        phi_calib: None,
    }
}

/// The interval with the IMU intrinsics online ([`rk4_step_calibrated`],
/// [`interval_transition_calibrated`]). The ideal filter's truth gives the
/// kinematics and the biases; the intrinsics stay the filter's estimate.
fn calibrated_interval(
    s: &ImuState,
    lin: &Kinematic,
    iv: &Interval,
    g: &Vector3<f64>,
    noise: &ImuNoise,
    truth: Option<&dyn TruePoses>,
    intr: &ImuIntrinsics,
) -> IntervalStep {
    let ((w0, w1), (a0, a1)) = (&iv.w, &iv.a);
    let next = rk4_step_calibrated(s, w0, a0, w1, a1, iv.dt, g, intr);
    let (bg, ba, start, end) = match truth {
        None => (s.gyro_bias, s.accel_bias, *lin, Kinematic::of(&next)),
        Some(t) => {
            let (a, b) = (t.imu_state_at(iv.t.0), t.imu_state_at(iv.t.1));
            (
                a.gyro_bias,
                a.accel_bias,
                Kinematic::of(&a),
                Kinematic::of(&b),
            )
        }
    };
    let w_mid = (w0 + w1) * 0.5;
    let a_mid = (a0 + a1) * 0.5;
    let (w_hat, a_hat) = intr.correct(&w_mid, &a_mid, &bg, &ba);
    let jac = intr.jacobians(&w_mid, &a_mid, &bg, &ba);
    let ends = [
        intr.jacobians(w0, a0, &bg, &ba),
        intr.jacobians(w1, a1, &bg, &ba),
    ];
    let (phi, q, fx) = interval_transition_calibrated(
        &start,
        &end,
        &w_hat,
        &a_hat,
        &jac,
        [&ends[0], &ends[1]],
        iv.dt,
        g,
        noise,
    );
    IntervalStep {
        state: next,
        end,
        phi,
        q,
        phi_calib: Some(fx),
    }
}

/// A propagation to `target_ns` goes forward and has IMU data up to within
/// `max_extrapolation_s` of it.
fn check_target(
    state: &ImuState,
    buf: &[ImuMeasurement],
    target_ns: i64,
    max_extrapolation_s: f64,
) -> Result<(), PropagationError> {
    if target_ns <= state.t_ns {
        return Err(PropagationError::NotForward {
            target_ns,
            state_ns: state.t_ns,
        });
    }
    let last = buf.last().map(|m| m.t_ns);
    match last {
        Some(l) if (target_ns - l) as f64 * 1e-9 <= max_extrapolation_s => Ok(()),
        _ => Err(PropagationError::NoImuData {
            target_ns,
            last_ns: last,
        }),
    }
}

/// The ideal filter's linearization of the interval `t0 → t1`: the rates
/// corrected by the true biases at its start, and the true kinematics at
/// both ends.
fn true_interval(
    truth: &dyn TruePoses,
    t0: i64,
    t1: i64,
    w_mid: &Vector3<f64>,
    a_mid: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>, Kinematic, Kinematic) {
    let (a, b) = (truth.imu_state_at(t0), truth.imu_state_at(t1));
    (
        w_mid - a.gyro_bias,
        a_mid - a.accel_bias,
        Kinematic::of(&a),
        Kinematic::of(&b),
    )
}

/// Boxminus of two IMU states in the error convention:
/// `δθ = Log(R_aᵀ R_b)`, other components `b − a`.
pub fn state_error(a: &ImuState, b: &ImuState) -> SMatrix<f64, 15, 1> {
    let mut e = SMatrix::<f64, 15, 1>::zeros();
    let dq = a.rot_world_from_imu.inverse() * b.rot_world_from_imu;
    e.fixed_rows_mut::<3>(idx::TH).copy_from(&dq.scaled_axis());
    e.fixed_rows_mut::<3>(idx::P)
        .copy_from(&(b.p_imu_in_world - a.p_imu_in_world));
    e.fixed_rows_mut::<3>(idx::V)
        .copy_from(&(b.v_imu_in_world - a.v_imu_in_world));
    e.fixed_rows_mut::<3>(idx::BG)
        .copy_from(&(b.gyro_bias - a.gyro_bias));
    e.fixed_rows_mut::<3>(idx::BA)
        .copy_from(&(b.accel_bias - a.accel_bias));
    e
}

/// Apply an error-state correction: `R ← R Exp(δθ)`, others additive.
pub fn apply_correction(s: &mut ImuState, dx: &SMatrix<f64, 15, 1>) {
    let dth = Vector3::new(dx[0], dx[1], dx[2]);
    s.rot_world_from_imu *= UnitQuaternion::from_scaled_axis(dth);
    s.rot_world_from_imu.renormalize();
    s.p_imu_in_world += dx.fixed_rows::<3>(idx::P);
    s.v_imu_in_world += dx.fixed_rows::<3>(idx::V);
    s.gyro_bias += dx.fixed_rows::<3>(idx::BG);
    s.accel_bias += dx.fixed_rows::<3>(idx::BA);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise() -> ImuNoise {
        ImuNoise {
            gyroscope_noise_density: 1.7e-4,
            gyroscope_random_walk: 1.9e-5,
            accelerometer_noise_density: 2e-3,
            accelerometer_random_walk: 3e-3,
        }
    }

    fn state() -> ImuState {
        ImuState {
            t_ns: 0,
            rot_world_from_imu: nalgebra::UnitQuaternion::identity(),
            p_imu_in_world: Vector3::zeros(),
            v_imu_in_world: Vector3::new(1.0, 0.0, 0.0),
            gyro_bias: Vector3::zeros(),
            accel_bias: Vector3::zeros(),
        }
    }

    /// Samples every 5 ms over 1 s, missing `gap` (start, end) ns.
    fn buffer(gap: (i64, i64)) -> Vec<ImuMeasurement> {
        (0..=200)
            .map(|k| k * 5_000_000)
            .filter(|t| *t <= gap.0 || *t >= gap.1)
            .map(|t_ns| ImuMeasurement {
                t_ns,
                gyro: Vector3::new(0.0, 0.0, 0.3),
                accel: Vector3::new(0.0, 0.0, 9.81),
            })
            .collect()
    }

    fn angle_var(buf: &[ImuMeasurement], gap: &GapNoise) -> (f64, f64) {
        let g = Vector3::new(0.0, 0.0, -9.81);
        let s = state();
        let p = propagate(
            &s,
            &Kinematic::of(&s),
            buf,
            1_000_000_000,
            &g,
            &noise(),
            0.05,
            gap,
            None,
            None,
        )
        .unwrap();
        // Yaw and vertical velocity: gravity couples neither into the other.
        (p.q[(2, 2)], p.q[(8, 8)])
    }

    /// A 0.5 s gap with the gap model adds σ_g² dt² to the angle variance and
    /// σ_a² dt² to the velocity variance (to first order: the rest of the
    /// interval's transition rotates it); without a gap, or with the model
    /// off, nothing changes.
    #[test]
    fn a_gap_adds_the_unseen_motion_and_nothing_else_does() {
        let model = GapNoise {
            threshold_s: 0.05,
            gyro_sigma: 0.2,
            accel_sigma: 1.5,
        };
        let clean = buffer((0, 0));
        assert_eq!(
            angle_var(&clean, &model),
            angle_var(&clean, &GapNoise::default())
        );
        let gappy = buffer((300_000_000, 800_000_000));
        let (th_off, v_off) = angle_var(&gappy, &GapNoise::default());
        let (th_on, v_on) = angle_var(&gappy, &model);
        let dt: f64 = 0.5;
        let (want_th, want_v) = (0.2f64.powi(2) * dt * dt, 1.5f64.powi(2) * dt * dt);
        assert!(
            ((th_on - th_off) / want_th - 1.0).abs() < 0.05,
            "angle: +{} vs {want_th}",
            th_on - th_off
        );
        assert!(
            ((v_on - v_off) / want_v - 1.0).abs() < 0.05,
            "velocity: +{} vs {want_v}",
            v_on - v_off
        );
    }
}
