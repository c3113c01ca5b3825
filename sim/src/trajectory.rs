//! Rig trajectory: position from a closed C² cubic spline through the
//! waypoints plus analytic hand-held shake; orientation from a cumulative
//! cubic B-spline on SO(3) whose knots follow the orientation rule.
//!
//! # Speed profile
//! Knot intervals are `h_i = |P_{i+1} - P_i| / speed_mps` (chord-length
//! parametrisation), so the rig covers each chord in the time it would take
//! at `speed_mps`; the instantaneous speed varies smoothly around it (faster
//! on long straight chords' middles, slower in tight turns), which gives the
//! accelerations VIO needs. All laps are identical in position except for
//! the shake, which is not lap-periodic.
//!
//! # Orientation
//! At every SO(3) knot `t_j` the rule gives the optical axis `z_c` of camera
//! 0 (or the IMU z axis when there is no camera): towards `look_at_m`, or
//! along the horizontal velocity rotated by `yaw_offset_rad` and pitched
//! down by `pitch_down_rad`. The image x axis is kept horizontal
//! (`x_c = z_c × z_world`, `y_c = z_c × x_c`) and
//! `R_rule = R_world_from_cam R_cam_from_imu`. The SO(3) spline `R_s(t)`
//! through these knots, times the analytic hand-held shake `Exp(theta(t))`
//! (a sum of sinusoids, applied in the IMU frame), *is* the orientation:
//!
//! ```text
//! R_world_from_imu(t) = R_s(t) Exp(theta(t))
//! omega_imu(t)        = Exp(theta)^T omega_s(t) + J_r(theta) theta'(t)
//! J_r(theta) = I - (1 - cos a) / a² [theta]x + (a - sin a) / a³ [theta]x²,  a = |theta|
//! ```
//!
//! Both factors have analytic derivatives, so the IMU is exactly consistent
//! with the pose. The shake is kept out of the spline knots because a
//! sampled shake would make the angular acceleration jump at every knot.
//!
//! # Rest start
//! With `rest_start_s = T_r > 0` the rig first stands still, then accelerates
//! onto the path: the path above is flown in *motion time* `s(t)`,
//!
//! ```text
//! s(t) = 0                                  t <= T_r              (at rest)
//! s(t) = T (u³ - u⁴/2),  u = (t - T_r) / T   T_r < t < T_r + T     (ramp, T = REST_RAMP_S)
//! s(t) = t - T_r - T/2                      t >= T_r + T
//! p(t) = p(s),  v = p'(s) ṡ,  a = p''(s) ṡ² + p'(s) s̈,  R(t) = R(s),  ω = ω(s) ṡ
//! ```
//!
//! with `ṡ = 3u² - 2u³` and `s̈ = 6(u - u²) / T`: velocity, acceleration and
//! angular velocity are continuous (zero at rest), the IMU stays exactly
//! consistent with the pose, and the run lasts `T_r + T/2` longer. With
//! `T_r = 0` there is no warp at all (the trajectory bit for bit as before).

use nalgebra::{Isometry3, Matrix3, Rotation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use std::sync::Arc;

use crate::config::{OrientationRule, TrajectoryConfig};
use crate::error::SimError;
use crate::platform::FlownPath;
use crate::spline::{PeriodicCubicSpline, So3BSpline};

/// Shake harmonics relative to the base frequency (incommensurate).
pub const SHAKE_HARMONICS: [f64; 3] = [1.0, 1.618_033_988_75, 2.414_213_562_37];
/// Weights of the shake harmonics (sum 1, so each axis stays within the amplitude).
pub const SHAKE_WEIGHTS: [f64; 3] = [0.6, 0.3, 0.1];

/// Full kinematic state of the rig at one instant (IMU frame origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigState {
    /// `R_world_from_imu`.
    pub rot_world_from_imu: UnitQuaternion<f64>,
    /// IMU position in the world \[m\].
    pub p_imu_in_world: Vector3<f64>,
    /// IMU velocity in the world [m/s].
    pub v_imu_in_world: Vector3<f64>,
    /// IMU acceleration in the world [m/s²].
    pub a_imu_in_world: Vector3<f64>,
    /// Angular velocity of the IMU frame w.r.t. the world, in the IMU frame [rad/s].
    pub omega_imu: Vector3<f64>,
}

#[derive(Debug, Clone)]
struct Shake {
    amp: f64,
    omega: [f64; 3],
    phase: [[f64; 3]; 3], // [axis][harmonic]
}

impl Shake {
    fn new(amp: f64, f_hz: f64, rng: &mut ChaCha8Rng) -> Self {
        let mut phase = [[0.0; 3]; 3];
        for axis in phase.iter_mut() {
            for p in axis.iter_mut() {
                let u: f64 = rand::RngExt::random(rng);
                *p = u * std::f64::consts::TAU;
            }
        }
        let w = std::f64::consts::TAU * f_hz;
        Self {
            amp,
            omega: [
                w * SHAKE_HARMONICS[0],
                w * SHAKE_HARMONICS[1],
                w * SHAKE_HARMONICS[2],
            ],
            phase,
        }
    }

    /// Value, first and second derivative.
    fn eval(&self, t: f64) -> [Vector3<f64>; 3] {
        let mut out = [Vector3::zeros(); 3];
        if self.amp == 0.0 {
            return out;
        }
        for axis in 0..3 {
            for k in 0..3 {
                let w = self.omega[k];
                let c = self.amp * SHAKE_WEIGHTS[k];
                let (s, co) = (w * t + self.phase[axis][k]).sin_cos();
                out[0][axis] += c * s;
                out[1][axis] += c * w * co;
                out[2][axis] -= c * w * w * s;
            }
        }
        out
    }
}

/// Duration of the smooth start that follows a rest
/// ([`TrajectoryConfig::rest_start_s`]) \[s\]: from standing still to the
/// path's own speed, peak `s̈ = 1.5 / REST_RAMP_S`.
pub const REST_RAMP_S: f64 = 1.0;

/// The time warp of a rest start (module docs).
#[derive(Debug, Clone, Copy)]
struct RestStart {
    rest_s: f64,
    ramp_s: f64,
}

impl RestStart {
    /// Motion time `s(t)` and its first two derivatives `ṡ`, `s̈`.
    fn warp(&self, t: f64) -> (f64, f64, f64) {
        let tr = self.rest_s;
        let ramp = self.ramp_s;
        if t <= tr {
            (0.0, 0.0, 0.0)
        } else if t < tr + ramp {
            let u = (t - tr) / ramp;
            let (u2, u3) = (u * u, u * u * u);
            (
                ramp * (u3 - 0.5 * u2 * u2),
                3.0 * u2 - 2.0 * u3,
                6.0 * (u - u2) / ramp,
            )
        } else {
            (t - tr - 0.5 * ramp, 1.0, 0.0)
        }
    }

    /// How much longer the run lasts than the path in motion time \[s\].
    fn extra_s(&self) -> f64 {
        self.rest_s + 0.5 * self.ramp_s
    }
}

/// Right Jacobian of SO(3): `d Exp(theta) = Exp(theta) [J_r(theta) d theta]x`.
pub fn right_jacobian(theta: &Vector3<f64>) -> Matrix3<f64> {
    let a2 = theta.norm_squared();
    let k = theta.cross_matrix();
    if a2 < 1e-10 {
        return Matrix3::identity() - k * 0.5 + k * k * (1.0 / 6.0);
    }
    let a = a2.sqrt();
    Matrix3::identity() - k * ((1.0 - a.cos()) / a2) + k * k * ((a - a.sin()) / (a2 * a))
}

/// The rig trajectory over all laps.
#[derive(Debug, Clone)]
pub struct Trajectory {
    position: PeriodicCubicSpline,
    orientation: So3BSpline,
    shake_pos: Shake,
    shake_rot: Shake,
    waypoints: Vec<Vector3<f64>>,
    laps: u32,
    duration_ns: i64,
    rest: Option<RestStart>,
    /// The physics truth when a platform flies the spline
    /// ([`crate::platform`]); `None`: the spline is the truth.
    flown: Option<Arc<FlownPath>>,
}

impl Trajectory {
    /// Builds the trajectory of `cfg` (already validated). `imu_from_cam0` is
    /// the extrinsic of the camera the orientation rule aims (identity: the
    /// IMU z axis is aimed). `seed` drives waypoint perturbation (stream 0)
    /// and shake phases (stream 1).
    pub fn new(
        cfg: &TrajectoryConfig,
        imu_from_cam0: &Isometry3<f64>,
        seed: u64,
    ) -> Result<Self, SimError> {
        cfg.validate("trajectory")?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(0);
        let waypoints: Vec<Vector3<f64>> = cfg
            .waypoints
            .iter()
            .map(|w| {
                let mut p = Vector3::from(*w);
                if cfg.waypoint_sigma_m > 0.0 {
                    for k in 0..3 {
                        let z: f64 = StandardNormal.sample(&mut rng);
                        p[k] += cfg.waypoint_sigma_m * z;
                    }
                }
                p
            })
            .collect();
        let n = waypoints.len();
        let intervals: Vec<f64> = (0..n)
            .map(|i| (waypoints[(i + 1) % n] - waypoints[i]).norm() / cfg.speed_mps)
            .collect();
        let position = PeriodicCubicSpline::new(&waypoints, &intervals).ok_or_else(|| {
            SimError::Config(crate::config::ConfigError::new(
                "trajectory.waypoints",
                "cannot fit a closed spline (degenerate waypoints)",
            ))
        })?;
        let mut rng1 = ChaCha8Rng::seed_from_u64(seed);
        rng1.set_stream(1);
        let shake_pos = Shake::new(cfg.shake_position_m, cfg.shake_frequency_hz, &mut rng1);
        let shake_rot = Shake::new(cfg.shake_rotation_rad, cfg.shake_frequency_hz, &mut rng1);
        let duration_s = position.period_s() * cfg.laps as f64;
        let duration_ns = (duration_s * 1e9).floor() as i64;

        let dt_ns = (cfg.orientation_knot_s * 1e9).round() as i64;
        let dt_s = dt_ns as f64 * 1e-9;
        // Segments needed to cover [0, duration] inclusive, plus one spare.
        let nseg = (duration_ns / dt_ns + 2) as usize;
        let r_cam_from_imu = imu_from_cam0.rotation.inverse();
        let mut knots = Vec::with_capacity(nseg + 3);
        let pos_at = |t: f64| {
            let k = position.eval(t);
            let s = shake_pos.eval(t);
            (k.p + s[0], k.v + s[1])
        };
        for j in 0..nseg + 3 {
            let t = (j as f64 - 1.0) * dt_s;
            let (p, v) = pos_at(t);
            let z_c = match cfg.orientation {
                OrientationRule::LookAt => Vector3::from(cfg.look_at_m) - p,
                OrientationRule::Heading => {
                    let vh = Vector3::new(v.x, v.y, 0.0);
                    if vh.norm() < 1e-3 {
                        return Err(SimError::DegenerateOrientation {
                            t_s: t,
                            reason: "horizontal velocity vanishes (heading undefined)".into(),
                        });
                    }
                    let yaw = UnitQuaternion::from_scaled_axis(Vector3::z() * cfg.yaw_offset_rad);
                    let h = (yaw * vh).normalize();
                    h * cfg.pitch_down_rad.cos() - Vector3::z() * cfg.pitch_down_rad.sin()
                }
            };
            let zn = z_c.norm();
            let x_c = z_c.cross(&Vector3::z());
            if zn < 1e-6 || x_c.norm() < 0.05 * zn {
                return Err(SimError::DegenerateOrientation {
                    t_s: t,
                    reason: "optical axis (nearly) vertical or look-at target reached".into(),
                });
            }
            let z_c = z_c / zn;
            let x_c = x_c.normalize();
            let y_c = z_c.cross(&x_c);
            let r_wc = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                Matrix3::from_columns(&[x_c, y_c, z_c]),
            ));
            knots.push(r_wc * r_cam_from_imu);
        }
        let orientation =
            So3BSpline::new(knots, 0.0, dt_s).expect("at least 4 knots by construction");
        let rest = (cfg.rest_start_s > 0.0).then_some(RestStart {
            rest_s: cfg.rest_start_s,
            ramp_s: REST_RAMP_S,
        });
        // The rest and the ramp lengthen the run; the motion-time path (and
        // its orientation knots above) is the same as without them.
        let duration_ns = match rest {
            Some(r) => ((duration_s + r.extra_s()) * 1e9).floor() as i64,
            None => duration_ns,
        };
        Ok(Self {
            position,
            orientation,
            shake_pos,
            shake_rot,
            waypoints,
            laps: cfg.laps,
            duration_ns,
            rest,
            flown: None,
        })
    }

    /// The (possibly perturbed) waypoints the spline interpolates \[m\].
    pub fn waypoints(&self) -> &[Vector3<f64>] {
        &self.waypoints
    }

    /// The position spline (without shake).
    pub fn position_spline(&self) -> &PeriodicCubicSpline {
        &self.position
    }

    /// The orientation spline.
    pub fn orientation_spline(&self) -> &So3BSpline {
        &self.orientation
    }

    /// Number of laps.
    pub fn laps(&self) -> u32 {
        self.laps
    }

    /// Duration of one lap \[s\].
    pub fn lap_s(&self) -> f64 {
        self.position.period_s()
    }

    /// Total duration \[ns\] (laps x lap, floored to whole ns).
    pub fn duration_ns(&self) -> i64 {
        self.duration_ns
    }

    /// Total duration \[s\].
    pub fn duration_s(&self) -> f64 {
        self.duration_ns as f64 * 1e-9
    }

    /// How long the rig stands still at the start \[s\] (0 without a rest
    /// start); the motion ramps up over [`REST_RAMP_S`] after it.
    pub fn rest_start_s(&self) -> f64 {
        self.rest.map_or(0.0, |r| r.rest_s)
    }

    /// The same spline flown by a physics platform: from now on
    /// [`Trajectory::state_at_s`] is `flown` (the commanded spline stays
    /// [`Trajectory::commanded_state_at_s`]).
    pub fn with_flown(mut self, flown: FlownPath) -> Self {
        self.flown = Some(Arc::new(flown));
        self
    }

    /// The physics truth, when a platform flies the spline.
    pub fn flown(&self) -> Option<&FlownPath> {
        self.flown.as_deref()
    }

    /// Rig state at time `t_s` \[s\]: the truth. The flown physics state when a
    /// platform flies the spline, otherwise the spline itself
    /// ([`Trajectory::commanded_state_at_s`]).
    pub fn state_at_s(&self, t_s: f64) -> RigState {
        match &self.flown {
            Some(f) => f.state_at_s(t_s),
            None => self.commanded_state_at_s(t_s),
        }
    }

    /// The spline's state at time `t_s` \[s\] (with a rest start: the
    /// motion-time state at `s(t)`, chained through the warp; see the module
    /// docs): what a platform is commanded to fly, and the truth without one.
    pub fn commanded_state_at_s(&self, t_s: f64) -> RigState {
        let Some(rest) = self.rest else {
            return self.motion_state_at_s(t_s);
        };
        let (s, s_dot, s_ddot) = rest.warp(t_s);
        let m = self.motion_state_at_s(s);
        RigState {
            rot_world_from_imu: m.rot_world_from_imu,
            p_imu_in_world: m.p_imu_in_world,
            v_imu_in_world: m.v_imu_in_world * s_dot,
            a_imu_in_world: m.a_imu_in_world * (s_dot * s_dot) + m.v_imu_in_world * s_ddot,
            omega_imu: m.omega_imu * s_dot,
        }
    }

    /// Rig state at motion time `s` \[s\]: the path without the rest start
    /// (the same as [`Trajectory::state_at_s`] when there is none). The
    /// world's keep-out zone and the landmarks are laid along it, so a rest
    /// start does not change the world.
    pub fn motion_state_at_s(&self, t_s: f64) -> RigState {
        let k = self.position.eval(t_s);
        let s = self.shake_pos.eval(t_s);
        let (r_s, w_s) = self.orientation.eval(t_s);
        let [theta, theta_dot, _] = self.shake_rot.eval(t_s);
        let e = UnitQuaternion::from_scaled_axis(theta);
        let r = r_s * e;
        let w = e.inverse_transform_vector(&w_s) + right_jacobian(&theta) * theta_dot;
        RigState {
            rot_world_from_imu: r,
            p_imu_in_world: k.p + s[0],
            v_imu_in_world: k.v + s[1],
            a_imu_in_world: k.a + s[2],
            omega_imu: w,
        }
    }

    /// Rig state at time `t_ns`.
    pub fn state_at(&self, t_ns: i64) -> RigState {
        self.state_at_s(t_ns as f64 * 1e-9)
    }

    /// Path length over all laps \[m\], by Gauss-Legendre quadrature of the
    /// speed (5 nodes per 0.1 s).
    pub fn distance_m(&self) -> f64 {
        const X: [f64; 5] = [
            -0.906_179_845_938_664,
            -0.538_469_310_105_683,
            0.0,
            0.538_469_310_105_683,
            0.906_179_845_938_664,
        ];
        const W: [f64; 5] = [
            0.236_926_885_056_189,
            0.478_628_670_499_366,
            0.568_888_888_888_889,
            0.478_628_670_499_366,
            0.236_926_885_056_189,
        ];
        let total = self.duration_s();
        let n = (total / 0.1).ceil().max(1.0) as usize;
        let h = total / n as f64;
        let mut acc = 0.0;
        for i in 0..n {
            let c = (i as f64 + 0.5) * h;
            for k in 0..5 {
                acc += W[k] * self.state_at_s(c + 0.5 * h * X[k]).v_imu_in_world.norm();
            }
        }
        acc * 0.5 * h
    }
}
