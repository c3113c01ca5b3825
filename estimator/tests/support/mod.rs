//! A tiny self-contained synthetic generator for the estimator's end-to-end
//! tests (no dependency on the simulator crate).
//!
//! Trajectory: a closed loop (period [`PERIOD_S`]) with sum-of-sines position
//! and yaw rotating once per period (the IMU x axis, which carries the
//! camera's optical axis, points outward), with a small roll wobble. All
//! derivatives are analytic, so the IMU stream is exactly consistent:
//! `ω = Rᵀ Ṙ`, `a_m = Rᵀ(p̈ − g) + b_a`. Landmarks lie on a cylinder around
//! the path; ids are landmark indices (perfect visual words), so revisits
//! after one period give loop closures.
#![allow(dead_code)]

use ::estimator::{
    Calibration, CameraCalibration, CameraFrame, CameraModel, Distortion, Estimator,
    EstimatorConfig, EstimatorStats, FeatureObservation, FrameReport, ImuMeasurement, ImuNoise,
    ImuState, Variant,
};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Loop period (s).
pub const PERIOD_S: f64 = 30.0;
/// IMU rate (Hz).
pub const IMU_HZ: f64 = 200.0;
/// Camera rate (Hz).
pub const CAM_HZ: f64 = 20.0;

fn w() -> f64 {
    2.0 * std::f64::consts::PI / PERIOD_S
}

/// Σ a sin(k w t + φ) with first and second derivatives.
fn sines(terms: &[(f64, f64, f64)], t: f64) -> (f64, f64, f64) {
    let mut v = (0.0, 0.0, 0.0);
    for &(a, k, ph) in terms {
        let f = k * w();
        let s = (f * t + ph).sin();
        let c = (f * t + ph).cos();
        v.0 += a * s;
        v.1 += a * f * c;
        v.2 -= a * f * f * s;
    }
    v
}

const HALF_PI: f64 = std::f64::consts::FRAC_PI_2;

/// Position, velocity, acceleration in the world.
pub fn position(t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let x = sines(&[(5.0, 1.0, HALF_PI), (0.4, 3.0, HALF_PI)], t);
    let y = sines(&[(5.0, 1.0, 0.0), (0.3, 2.0, 0.0)], t);
    let z = sines(&[(0.5, 2.0, 0.0), (0.2, 5.0, 0.3)], t);
    (
        Vector3::new(x.0, y.0, z.0),
        Vector3::new(x.1, y.1, z.1),
        Vector3::new(x.2, y.2, z.2),
    )
}

/// Orientation and body angular velocity (R = Rz(ψ) Rx(φ)).
pub fn rotation(t: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
    let psi = w() * t;
    let psi_d = w();
    let phi = sines(&[(0.1, 2.0, 0.0), (0.05, 7.0, 0.0)], t);
    let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), psi);
    let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), phi.0);
    let r = rz * rx;
    let omega = rx.inverse() * Vector3::new(0.0, 0.0, psi_d) + Vector3::new(phi.1, 0.0, 0.0);
    (UnitQuaternion::from_rotation_matrix(&r), omega)
}

/// Ground-truth state at `t` (biases as given).
pub fn truth(t_ns: i64, gyro_bias: Vector3<f64>, accel_bias: Vector3<f64>) -> ImuState {
    let t = t_ns as f64 * 1e-9;
    let (p, v, _) = position(t);
    let (q, _) = rotation(t);
    ImuState {
        t_ns,
        rot_world_from_imu: q,
        p_imu_in_world: p,
        v_imu_in_world: v,
        gyro_bias,
        accel_bias,
    }
}

/// The synthetic dataset.
pub struct Dataset {
    /// Calibration matching the generated data.
    pub calib: Calibration,
    /// IMU stream.
    pub imu: Vec<ImuMeasurement>,
    /// Camera frames.
    pub frames: Vec<CameraFrame>,
    /// True (constant) biases.
    pub gyro_bias: Vector3<f64>,
    /// True (constant) accel bias.
    pub accel_bias: Vector3<f64>,
}

/// Generator options.
#[derive(Clone, Copy, Debug)]
pub struct GenOptions {
    /// Duration (s).
    pub duration_s: f64,
    /// Add IMU and pixel noise.
    pub noisy: bool,
    /// RNG seed.
    pub seed: u64,
    /// Number of landmarks.
    pub landmarks: usize,
    /// Use the equidistant model instead of radtan.
    pub fisheye: bool,
}

impl Default for GenOptions {
    fn default() -> Self {
        Self {
            duration_s: 40.0,
            noisy: false,
            seed: 1,
            landmarks: 1200,
            fisheye: false,
        }
    }
}

/// The camera: optical axis along IMU +x, slightly offset.
pub fn camera_calibration(fisheye: bool, pixel_noise_px: f64) -> CameraCalibration {
    let r_imu_from_cam = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    let rot =
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r_imu_from_cam))
            * UnitQuaternion::from_euler_angles(0.01, -0.02, 0.015);
    CameraCalibration {
        width: 640,
        height: 480,
        intrinsics: [420.0, 420.0, 320.0, 240.0],
        distortion: if fisheye {
            Distortion::Equidistant {
                k1: -0.01,
                k2: 0.003,
                k3: 0.0,
                k4: 0.0,
            }
        } else {
            Distortion::Radtan {
                k1: -0.1,
                k2: 0.01,
                p1: 1e-4,
                p2: -2e-4,
            }
        },
        imu_from_cam: Isometry3::from_parts(Translation3::new(0.05, -0.02, 0.01), rot),
        pixel_noise_px,
        time_offset_s: 0.0,
    }
}

/// Generate the dataset.
pub fn generate(o: &GenOptions) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(o.seed);
    let noise = ImuNoise {
        gyroscope_noise_density: 1.6968e-4,
        gyroscope_random_walk: 1.9393e-5,
        accelerometer_noise_density: 2.0e-3,
        accelerometer_random_walk: 3.0e-3,
    };
    let pixel_noise = 1.0;
    let calib = Calibration {
        imu: noise,
        gravity_mps2: 9.81,
        cameras: vec![camera_calibration(o.fisheye, pixel_noise)],
    };
    let g = calib.gravity();
    let (gyro_bias, accel_bias) = if o.noisy {
        (
            Vector3::new(1e-3, -2e-3, 5e-4),
            Vector3::new(0.02, -0.01, 0.015),
        )
    } else {
        (Vector3::zeros(), Vector3::zeros())
    };
    let std = Normal::new(0.0, 1.0).expect("valid normal");
    let dt = 1.0 / IMU_HZ;
    let n_imu = (o.duration_s * IMU_HZ) as i64 + 1;
    let mut imu = Vec::with_capacity(n_imu as usize);
    for i in 0..n_imu {
        let t_ns = (i as f64 * dt * 1e9).round() as i64;
        let t = t_ns as f64 * 1e-9;
        let (_, _, acc) = position(t);
        let (q, omega) = rotation(t);
        let mut gyro = omega + gyro_bias;
        let mut accel = q.inverse() * (acc - g) + accel_bias;
        if o.noisy {
            let sg = noise.gyroscope_noise_density / dt.sqrt();
            let sa = noise.accelerometer_noise_density / dt.sqrt();
            gyro += Vector3::from_fn(|_, _| std.sample(&mut rng) * sg);
            accel += Vector3::from_fn(|_, _| std.sample(&mut rng) * sa);
        }
        imu.push(ImuMeasurement { t_ns, gyro, accel });
    }
    // Landmarks on a cylinder of radius 11 m.
    let lms: Vec<Vector3<f64>> = (0..o.landmarks)
        .map(|_| {
            let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let z: f64 = rng.random_range(-3.0..3.0);
            let r: f64 = rng.random_range(10.0..12.0);
            Vector3::new(r * a.cos(), r * a.sin(), z)
        })
        .collect();
    let cam = CameraModel::new(&calib.cameras[0]);
    let c = &calib.cameras[0];
    let n_cam = (o.duration_s * CAM_HZ) as i64;
    let mut frames = Vec::with_capacity(n_cam as usize);
    for i in 1..=n_cam {
        let t_ns = (i as f64 / CAM_HZ * 1e9).round() as i64;
        let s = truth(t_ns, gyro_bias, accel_bias);
        let r = s.rot_world_from_imu.to_rotation_matrix().into_inner();
        let mut obs = Vec::new();
        for (id, l) in lms.iter().enumerate() {
            let p_c =
                cam.rot_cam_from_imu * (r.transpose() * (l - s.p_imu_in_world) - cam.p_cam_in_imu);
            if p_c.z < 0.5 || p_c.z > 30.0 {
                continue;
            }
            let (mut uv, _) = cam.project_normalized(&Vector2::new(p_c.x / p_c.z, p_c.y / p_c.z));
            if o.noisy {
                uv += Vector2::new(std.sample(&mut rng), std.sample(&mut rng)) * pixel_noise;
            }
            if uv.x < 0.0 || uv.y < 0.0 || uv.x > c.width as f64 || uv.y > c.height as f64 {
                continue;
            }
            obs.push(FeatureObservation { id: id as u64, uv });
        }
        frames.push(CameraFrame {
            t_ns,
            cameras: vec![obs],
        });
    }
    Dataset {
        calib,
        imu,
        frames,
        gyro_bias,
        accel_bias,
    }
}

/// Result of a run: per-frame errors.
pub struct RunResult {
    /// Max position error (m).
    pub max_pos_err_m: f64,
    /// Max orientation error (deg).
    pub max_rot_err_deg: f64,
    /// Final position error (m).
    pub final_pos_err_m: f64,
    /// Mean normalized estimation error squared of the 6-dof pose.
    pub mean_pose_nees: f64,
    /// Per-frame total time (ms).
    pub frame_ms: Vec<f64>,
    /// Final stats.
    pub stats: EstimatorStats,
    /// Reports.
    pub reports: Vec<FrameReport>,
}

/// Run `variant` over `d` from the truth at t = 0.
pub fn run(d: &Dataset, config: EstimatorConfig, variant: Variant) -> RunResult {
    let mut est = Estimator::new(config.clone(), d.calib.clone(), variant).expect("valid config");
    let p0 = Estimator::initial_covariance(&config);
    est.initialize(truth(0, d.gyro_bias, d.accel_bias), &p0)
        .expect("init");
    let mut k = 0;
    let mut res = RunResult {
        max_pos_err_m: 0.0,
        max_rot_err_deg: 0.0,
        final_pos_err_m: 0.0,
        mean_pose_nees: 0.0,
        frame_ms: Vec::new(),
        stats: EstimatorStats::default(),
        reports: Vec::new(),
    };
    let mut nees_sum = 0.0;
    for f in &d.frames {
        while k < d.imu.len() && d.imu[k].t_ns <= f.t_ns {
            est.feed_imu(&d.imu[k]).expect("valid imu");
            k += 1;
        }
        if k < d.imu.len() {
            est.feed_imu(&d.imu[k]).expect("valid imu");
            k += 1;
        }
        let rep = est.feed_frame(f).expect("frame ok");
        let s = est.state();
        let tr = truth(s.t_ns, d.gyro_bias, d.accel_bias);
        let dth = (s.rot_world_from_imu.inverse() * tr.rot_world_from_imu).scaled_axis();
        let dp = tr.p_imu_in_world - s.p_imu_in_world;
        let e = nalgebra::Vector6::new(dth.x, dth.y, dth.z, dp.x, dp.y, dp.z);
        let p = est.pose_covariance();
        nees_sum += p
            .cholesky()
            .map(|c| e.dot(&c.solve(&e)))
            .unwrap_or(f64::INFINITY);
        res.max_pos_err_m = res.max_pos_err_m.max(dp.norm());
        res.max_rot_err_deg = res.max_rot_err_deg.max(dth.norm().to_degrees());
        res.final_pos_err_m = dp.norm();
        res.frame_ms.push(rep.timing.total_ms);
        res.reports.push(rep);
    }
    res.mean_pose_nees = nees_sum / d.frames.len() as f64;
    res.stats = est.stats().clone();
    res
}
