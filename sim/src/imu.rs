//! IMU synthesis.
//!
//! Model (Kalibr / EuRoC convention, `g = [0, 0, -gravity_mps2]`):
//!
//! ```text
//! w_m = w_I + b_g + n_g                        (w_I: body rate in the IMU frame)
//! a_m = R_world_from_imu^T (a_world - g) + b_a + n_a
//! n ~ N(0, (sigma_density / sqrt(dt))^2) per axis and sample
//! b_{k+1} = b_k + sigma_walk * sqrt(dt) * N(0, I)
//! ```
//!
//! Sample `k` is at `t_k = k * period_ns` (exactly), uses bias `b_k`, and its
//! true state (pose, velocity, both biases) is recorded in the same index of
//! [`ImuStream::truth`]. White noise comes from stream 0 of the IMU seed,
//! the bias random walks from stream 1, so the bias track (and `truth_at`)
//! does not depend on how the white noise is drawn.
//!
//! `cfg.errors` ([`crate::imu_errors`]) adds scale, misalignment,
//! g-sensitivity and digitizing to the measurements, and turn-on bias
//! (stream 2) and Gauss-Markov bias instability (stream 3) to the bias
//! track; [`BiasTrack`] and the truth hold the total additive bias. With
//! every error off the streams are bit-identical to the model above.

use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::config::ImuConfig;
use crate::imu_errors::{BiasInstability, ImuErrorModel, ImuIntrinsicsTruth};
use crate::trajectory::Trajectory;

/// One IMU measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Timestamp \[ns\] (IMU clock = truth clock).
    pub t_ns: i64,
    /// Measured angular rate, IMU frame [rad/s].
    pub gyro: Vector3<f64>,
    /// Measured specific force, IMU frame [m/s²].
    pub accel: Vector3<f64>,
}

/// Ground-truth state at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthState {
    /// Timestamp \[ns\].
    pub t_ns: i64,
    /// `R_world_from_imu` (Hamilton).
    pub rot_world_from_imu: UnitQuaternion<f64>,
    /// IMU position in the world \[m\].
    pub p_imu_in_world: Vector3<f64>,
    /// IMU velocity in the world [m/s].
    pub v_imu_in_world: Vector3<f64>,
    /// True gyro bias [rad/s].
    pub gyro_bias: Vector3<f64>,
    /// True accelerometer bias [m/s²].
    pub accel_bias: Vector3<f64>,
}

impl TruthState {
    /// The truth at `t_ns`: pose and velocity from `trajectory`, biases from
    /// `biases` (what [`crate::Simulation::truth_at`] reads; also for a
    /// caller that keeps only these two, without the rest of a simulation).
    pub fn from_tracks(trajectory: &Trajectory, biases: &BiasTrack, t_ns: i64) -> Self {
        let s = trajectory.state_at(t_ns);
        let (gyro_bias, accel_bias) = biases.at(t_ns);
        Self {
            t_ns,
            rot_world_from_imu: s.rot_world_from_imu,
            p_imu_in_world: s.p_imu_in_world,
            v_imu_in_world: s.v_imu_in_world,
            gyro_bias,
            accel_bias,
        }
    }
}

/// IMU measurements and the matching truth, same length and timestamps.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuStream {
    /// Measurements.
    pub samples: Vec<ImuSample>,
    /// Truth at each measurement time.
    pub truth: Vec<TruthState>,
}

/// True bias at every IMU sample.
#[derive(Debug, Clone, PartialEq)]
pub struct BiasTrack {
    /// Sample period \[ns\].
    pub period_ns: i64,
    /// Gyro bias per sample [rad/s].
    pub gyro: Vec<Vector3<f64>>,
    /// Accelerometer bias per sample [m/s²].
    pub accel: Vec<Vector3<f64>>,
}

impl BiasTrack {
    /// Draws the bias random walks for `n` samples (stream 1 of `seed`),
    /// starting from `initial_*_bias` plus the turn-on bias (stream 2), with
    /// the Gauss-Markov bias instability (stream 3) added: the total bias.
    pub fn generate(cfg: &ImuConfig, period_ns: i64, n: usize, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(1);
        let sq = (period_ns as f64 * 1e-9).sqrt();
        let (sg, sa) = (
            cfg.gyroscope_random_walk * sq,
            cfg.accelerometer_random_walk * sq,
        );
        let mut bg = Vector3::from(cfg.initial_gyro_bias);
        let mut ba = Vector3::from(cfg.initial_accel_bias);
        let errors = &cfg.errors;
        if errors.turn_on_gyro_bias_sigma > 0.0 || errors.turn_on_accel_bias_sigma > 0.0 {
            let turn_on = ImuIntrinsicsTruth::draw(errors, seed);
            if errors.turn_on_gyro_bias_sigma > 0.0 {
                bg += turn_on.turn_on_gyro_bias;
            }
            if errors.turn_on_accel_bias_sigma > 0.0 {
                ba += turn_on.turn_on_accel_bias;
            }
        }
        let mut instability = BiasInstability::new(errors, period_ns as f64 * 1e-9, seed);
        let mut gyro = Vec::with_capacity(n);
        let mut accel = Vec::with_capacity(n);
        for _ in 0..n {
            if let Some(gm) = instability.as_mut() {
                let (g, a) = gm.add_to(bg, ba);
                gyro.push(g);
                accel.push(a);
                gm.advance();
            } else {
                gyro.push(bg);
                accel.push(ba);
            }
            for k in 0..3 {
                let z: f64 = StandardNormal.sample(&mut rng);
                bg[k] += sg * z;
            }
            for k in 0..3 {
                let z: f64 = StandardNormal.sample(&mut rng);
                ba[k] += sa * z;
            }
        }
        Self {
            period_ns,
            gyro,
            accel,
        }
    }

    /// Biases at `t_ns`, linearly interpolated between samples (clamped at
    /// the ends).
    pub fn at(&self, t_ns: i64) -> (Vector3<f64>, Vector3<f64>) {
        let n = self.gyro.len();
        if n == 0 {
            return (Vector3::zeros(), Vector3::zeros());
        }
        if t_ns <= 0 {
            return (self.gyro[0], self.accel[0]);
        }
        let k = (t_ns / self.period_ns) as usize;
        if k + 1 >= n {
            return (self.gyro[n - 1], self.accel[n - 1]);
        }
        let f = (t_ns - k as i64 * self.period_ns) as f64 / self.period_ns as f64;
        (
            self.gyro[k] * (1.0 - f) + self.gyro[k + 1] * f,
            self.accel[k] * (1.0 - f) + self.accel[k + 1] * f,
        )
    }
}

/// Synthesizes the IMU stream over the bias track's samples (white noise
/// from stream 0 of `seed`, intrinsics from stream 2). With zero noise
/// densities and no `cfg.errors` the measurements are the exact rates and
/// specific forces plus the biases.
pub fn synthesize(traj: &Trajectory, cfg: &ImuConfig, biases: &BiasTrack, seed: u64) -> ImuStream {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(0);
    let dt = biases.period_ns as f64 * 1e-9;
    let sg = cfg.gyroscope_noise_density / dt.sqrt();
    let sa = cfg.accelerometer_noise_density / dt.sqrt();
    let g = cfg.gravity();
    let model = ImuErrorModel::from_seed(&cfg.errors, seed);
    let n = biases.gyro.len();
    let mut samples = Vec::with_capacity(n);
    let mut truth = Vec::with_capacity(n);
    for k in 0..n {
        let t_ns = k as i64 * biases.period_ns;
        let s = traj.state_at(t_ns);
        let mut ng = Vector3::zeros();
        let mut na = Vector3::zeros();
        for i in 0..3 {
            let z: f64 = StandardNormal.sample(&mut rng);
            ng[i] = sg * z;
        }
        for i in 0..3 {
            let z: f64 = StandardNormal.sample(&mut rng);
            na[i] = sa * z;
        }
        let (bg, ba) = (biases.gyro[k], biases.accel[k]);
        let f_imu = s
            .rot_world_from_imu
            .inverse_transform_vector(&(s.a_imu_in_world - g));
        samples.push(ImuSample {
            t_ns,
            gyro: model
                .gyro_digitizer
                .apply(model.measure_gyro(&s.omega_imu, &f_imu) + bg + ng),
            accel: model
                .accel_digitizer
                .apply(model.measure_accel(&f_imu) + ba + na),
        });
        truth.push(TruthState {
            t_ns,
            rot_world_from_imu: s.rot_world_from_imu,
            p_imu_in_world: s.p_imu_in_world,
            v_imu_in_world: s.v_imu_in_world,
            gyro_bias: bg,
            accel_bias: ba,
        });
    }
    ImuStream { samples, truth }
}
