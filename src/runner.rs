//! The scenario runner: simulate once, feed the same data to every estimator,
//! and score each against the exact ground truth.
//!
//! One *run* is one draw of the sensor noise (and of the initial state error)
//! for the scenario's fixed world and trajectory. Run `k` derives every noise
//! stream from the scenario's seeds and `k` ([`RunSeeds::derive`]), so runs are
//! independent, reproducible, and can be computed in any order or on any machine.

use estimator::{
    Calibration, CalibrationState, CameraCalibration, CameraFrame, Distortion, Estimator,
    FeatureObservation, ImuMeasurement, ImuNoise, ImuState, Variant,
};
use nalgebra::{Matrix6, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::keyframe_pixels::{IndependentKeyframes, KeyframePixels};
use crate::metrics::calibration::{CalibrationMetrics, CalibrationRecorder};
use crate::metrics::{self, PoseSample};
use crate::scenario::Scenario;

/// Position error (m) above which an estimator counts as diverged.
pub const DIVERGENCE_POS_ERR_M: f64 = 25.0;

/// Seconds at the start of a run excluded from time-averaged NEES.
pub const NEES_WARMUP_S: f64 = 5.0;

use sim::config::splitmix64;

/// The seeds of one Monte-Carlo run, derived from the scenario seeds and the run index.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RunSeeds {
    /// The run index (0-based).
    pub run: u64,
    /// Seeds handed to the simulator (world and trajectory kept, noise streams derived).
    pub sim: sim::SeedConfig,
    /// Seed of the initial-state error draw.
    pub init: u64,
    /// Seed of the keyframe detector's independent pixel-noise draw
    /// ([`SensorData::keyframe_detector`]).
    #[serde(default)]
    pub keyframe_camera: u64,
}

impl RunSeeds {
    /// Derives run `run`'s seeds. The world and trajectory seeds are kept (every run
    /// flies the same trajectory through the same world, so runs can be averaged
    /// sample by sample); the IMU noise, each camera's noise and the initial error
    /// get independent streams.
    pub fn derive(base: &sim::SeedConfig, num_cameras: usize, run: u64) -> Self {
        let mix = |seed: u64, stream: u64| {
            splitmix64(seed ^ splitmix64(run.wrapping_mul(0x1000_0001) ^ stream))
        };
        let mut seeds = base.clone();
        seeds.imu = mix(base.imu, 1);
        let cams: Vec<u64> = (0..num_cameras)
            .map(|i| {
                let b = base
                    .cameras
                    .get(i)
                    .copied()
                    .unwrap_or(base.imu.wrapping_add(1000 + i as u64));
                mix(b, 2 + i as u64)
            })
            .collect();
        seeds.cameras = cams;
        Self {
            run,
            init: mix(base.imu, 77),
            keyframe_camera: mix(base.imu, 78),
            sim: seeds,
        }
    }
}

/// The simulated sensor data of one run.
pub struct SensorData {
    /// The simulation (world, trajectory, landmarks, truth queries).
    pub sim: sim::Simulation,
    /// IMU samples and their truth.
    pub imu: sim::ImuStream,
    /// Camera frames, grouped by timestamp (all cameras of one instant together).
    pub frames: Vec<CameraFrame>,
    /// Camera 0's frames measured a second time with independent pixel noise
    /// (its own seeded stream): the feature-level keyframe detector that
    /// [`crate::keyframe_pixels::KeyframePixels::Independent`] hands to loop
    /// retrieval. Same timestamps and features as camera 0 of `frames`.
    pub keyframe_detector: Vec<sim::FeatureFrame>,
    /// The truth labels of the observations on moving objects, by reported
    /// frame time ([`crate::moving_objects::labels_by_time`]); empty without
    /// `[[dynamic_objects]]`.
    pub dynamic_labels: std::collections::HashMap<i64, Vec<sim::DynamicObservation>>,
    /// The run's seeds.
    pub seeds: RunSeeds,
    /// The streams as the scenario's `[faults]` deliver them (`None` without
    /// faults: the estimators read `imu.samples` and `frames`); see
    /// [`crate::faults`].
    pub delivered: Option<crate::faults::Delivered>,
}

impl SensorData {
    /// The IMU samples the estimators are fed, in delivery order.
    pub fn imu_delivered(&self) -> &[sim::ImuSample] {
        self.delivered
            .as_ref()
            .map_or(&self.imu.samples, |d| &d.imu)
    }

    /// The frames the estimators are fed, in delivery order.
    pub fn frames_delivered(&self) -> &[CameraFrame] {
        self.delivered.as_ref().map_or(&self.frames, |d| &d.frames)
    }
}

/// Builds the simulation for run `run` of `scenario`.
pub fn simulate(scenario: &Scenario, run: u64) -> anyhow::Result<SensorData> {
    let seeds = RunSeeds::derive(&scenario.seeds, scenario.cameras.len(), run);
    let mut cfg = scenario.sim_config();
    cfg.seeds = seeds.sim.clone();
    let sim = sim::Simulation::new(&cfg)?;
    let imu = sim.imu_stream();
    let (camera_frames, keyframe_detector) =
        sim.camera_frames_with_keyframe_draw(seeds.keyframe_camera);
    let frames = group_frames(&camera_frames, scenario.cameras.len());
    let delivered = crate::faults::Delivered::from_sim(&sim, &imu, &camera_frames);
    let dynamic_labels = crate::moving_objects::labels_by_time(&camera_frames);
    Ok(SensorData {
        sim,
        imu,
        frames,
        keyframe_detector,
        dynamic_labels,
        seeds,
        delivered,
    })
}

/// Groups the simulator's per-camera frames into the estimator's multi-camera frames.
pub fn group_frames(frames: &[sim::FeatureFrame], num_cameras: usize) -> Vec<CameraFrame> {
    let mut out: Vec<CameraFrame> = Vec::new();
    for f in frames {
        if out.last().map(|l| l.t_ns) != Some(f.t_ns) {
            out.push(CameraFrame {
                t_ns: f.t_ns,
                cameras: vec![Vec::new(); num_cameras],
            });
        }
        let frame = out.last_mut().expect("pushed above");
        if f.camera < num_cameras {
            frame.cameras[f.camera] = f
                .features
                .iter()
                .map(|m| FeatureObservation {
                    id: m.landmark_id,
                    uv: m.uv,
                })
                .collect();
        }
    }
    out
}

/// The estimator's calibration, taken from the scenario's sensors (the estimator is
/// told the true noise and calibration; tests scale it to build broken filters).
pub fn calibration_from_scenario(scenario: &Scenario) -> Calibration {
    calibration_from_cameras(scenario, &scenario.cameras)
}

/// The run's true calibration in the estimator's types: the simulator's
/// drawn cameras (`[cameras.errors]`; the nominal ones without), the
/// scenario's IMU noise. What online calibration is scored against.
pub fn true_calibration(scenario: &Scenario, sim: &sim::Simulation) -> Calibration {
    calibration_from_cameras(scenario, sim.true_cameras())
}

/// The run's true IMU intrinsics in the estimator's model
/// ([`estimator::imu_intrinsics`]): `D_w = T_g⁻¹`, `D_a = T_a⁻¹`,
/// `R_imu_from_gyro = R_gyro_from_imuᵀ`, `T_s` as drawn (the identity model
/// without `[imu.errors]`).
pub fn true_imu_intrinsics(t: &sim::ImuIntrinsicsTruth) -> estimator::ImuIntrinsics {
    let inv = |m: &nalgebra::Matrix3<f64>| m.try_inverse().expect("scale-misalignment invertible");
    estimator::ImuIntrinsics {
        d_w: inv(&t.gyro_scale_misalignment),
        d_a: inv(&t.accel_scale_misalignment),
        rot_imu_from_gyro: t
            .rot_gyro_from_imu
            .to_rotation_matrix()
            .into_inner()
            .transpose(),
        t_s: t.gyro_g_sensitivity,
    }
}

fn calibration_from_cameras(scenario: &Scenario, cameras: &[sim::CameraConfig]) -> Calibration {
    let imu = &scenario.imu;
    Calibration {
        imu: ImuNoise {
            gyroscope_noise_density: imu.gyroscope_noise_density,
            gyroscope_random_walk: imu.gyroscope_random_walk,
            accelerometer_noise_density: imu.accelerometer_noise_density,
            accelerometer_random_walk: imu.accelerometer_random_walk,
        },
        gravity_mps2: imu.gravity_mps2,
        cameras: cameras
            .iter()
            .map(|c| CameraCalibration {
                width: c.width,
                height: c.height,
                intrinsics: c.intrinsics,
                distortion: distortion_from_sim(&c.distortion),
                imu_from_cam: c.imu_from_cam_isometry(),
                pixel_noise_px: c.pixel_noise_px,
                time_offset_s: c.time_offset_s,
            })
            .collect(),
    }
}

fn distortion_from_sim(d: &sim::DistortionConfig) -> Distortion {
    let k = |i: usize| d.coefficients.get(i).copied().unwrap_or(0.0);
    match d.model {
        // An ideal pinhole is radtan with zero coefficients.
        sim::DistortionModel::None | sim::DistortionModel::Radtan => Distortion::Radtan {
            k1: k(0),
            k2: k(1),
            p1: k(2),
            p2: k(3),
        },
        sim::DistortionModel::Equidistant => Distortion::Equidistant {
            k1: k(0),
            k2: k(1),
            k3: k(2),
            k4: k(3),
        },
    }
}

/// Converts a simulator truth state to a pose sample.
pub fn pose_of_truth(t: &sim::TruthState) -> PoseSample {
    PoseSample {
        t_ns: t.t_ns,
        rot_world_from_imu: t.rot_world_from_imu,
        p_imu_in_world: t.p_imu_in_world,
    }
}

/// One estimator's output on one run, sampled at every camera frame.
#[derive(Clone, Debug, Default)]
pub struct EstimatorTrace {
    /// Estimator id (`msckf`, `full_loops`, `schmidt`, `exact_keyframes`).
    pub id: String,
    /// Estimated pose after each frame's update.
    pub estimate: Vec<PoseSample>,
    /// True pose at the same instants.
    pub truth: Vec<PoseSample>,
    /// 6x6 `[δθ, δp]` covariance of the estimated pose.
    pub covariance: Vec<Matrix6<f64>>,
    /// Per-frame cost breakdown.
    pub timing: Vec<estimator::FrameTiming>,
    /// Number of keyframes after each frame.
    pub num_keyframes: Vec<usize>,
    /// Whether each frame's update accepted any camera measurement (tracks or
    /// keyframe observations); `false` means the frame's estimate is IMU-only.
    pub camera_updated: Vec<bool>,
    /// Frames at which a loop closure was used: `(t_ns, keyframe)`.
    pub loop_closures: Vec<(i64, usize)>,
    /// Every keyframe observation the update evaluated and what became of it, with the
    /// frame time (ns).
    pub loop_outcomes: Vec<(i64, estimator::LoopObsOutcome)>,
    /// Keyframe times and estimated positions at the end of the run.
    pub keyframes: Vec<(i64, Vector3<f64>)>,
    /// Estimator counters at the end.
    pub stats: Option<estimator::EstimatorStats>,
    /// Set when the estimator failed or diverged.
    pub failure: Option<String>,
    /// The online calibration against the truth (None when the filter
    /// estimates no calibration).
    pub calibration: Option<CalibrationMetrics>,
    /// What the estimator did with the moving objects' observations (None
    /// without moving objects).
    pub moving_objects: Option<crate::moving_objects::MovingObjectUse>,
    /// Heap allocations inside the estimator's `feed_imu` and `feed_frame`
    /// calls over the run ([`crate::alloc_count`]; 0 unless the process
    /// counts them, and only meaningful when nothing else allocates
    /// meanwhile, as in `bench estimator`).
    pub estimator_allocations: u64,
    /// The same per frame fed, in order (its sum is
    /// `estimator_allocations`): what `bench estimator` reads past the
    /// warm-up.
    pub frame_allocations: Vec<u32>,
}

/// Options that change how an estimator is run (used by tests for negative controls).
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Multiplies the IMU noise densities and random walks the estimator is told.
    pub imu_noise_scale: f64,
    /// Multiplies every noise σ the estimator is told: the four IMU densities
    /// and random walks and each camera's pixel noise (`--filter-noise-scale`).
    /// The simulation is unchanged; `K > 1` makes the filter's covariance too
    /// large (about `K²`), `K < 1` too small.
    pub filter_noise_scale: f64,
    /// Which pixels loop retrieval stores for a keyframe at feature level
    /// (`--keyframe-pixels`); the rendered camera always uses its image's.
    pub keyframe_pixels: KeyframePixels,
    /// Draw the initial state error from the initial covariance (true: honest NEES).
    pub perturb_initial_state: bool,
    /// Calibration to hand the estimator instead of the scenario's sensors
    /// (e.g. nominal noise for a filter fed noiseless data).
    pub calibration: Option<Calibration>,
    /// Evaluate the filters' Jacobians (measurement and propagation) at the
    /// simulation's true states (`--jacobians-at-truth`;
    /// [`estimator::true_poses`]): the ideal filter, which has every error
    /// of the real one but the linearization's.
    pub jacobians_at_truth: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            imu_noise_scale: 1.0,
            filter_noise_scale: 1.0,
            keyframe_pixels: KeyframePixels::default(),
            perturb_initial_state: true,
            calibration: None,
            jacobians_at_truth: false,
        }
    }
}

/// The calibration the filter is told: the scenario's sensors (or
/// `options.calibration`), every noise σ scaled by `filter_noise_scale` and
/// the IMU's also by `imu_noise_scale`.
fn filter_calibration(scenario: &Scenario, options: &RunOptions) -> Calibration {
    let mut calib = options
        .calibration
        .clone()
        .unwrap_or_else(|| calibration_from_scenario(scenario));
    let k = options.imu_noise_scale * options.filter_noise_scale;
    calib.imu.gyroscope_noise_density *= k;
    calib.imu.gyroscope_random_walk *= k;
    calib.imu.accelerometer_noise_density *= k;
    calib.imu.accelerometer_random_walk *= k;
    for c in &mut calib.cameras {
        c.pixel_noise_px *= options.filter_noise_scale;
    }
    calib
}

/// The feature-level loop retrieval `options.keyframe_pixels` asks for
/// (`None`: the estimator's default, which stores the window's pixels).
fn keyframe_retrieval(
    scenario: &Scenario,
    data: &SensorData,
    options: &RunOptions,
    cam0: Option<&CameraCalibration>,
) -> Option<Box<dyn estimator::LoopRetrieval + Send>> {
    match (options.keyframe_pixels, cam0) {
        (KeyframePixels::Independent, Some(cam0)) => Some(Box::new(IndependentKeyframes::new(
            &scenario.estimator.loop_closure,
            cam0,
            &data.keyframe_detector,
        ))),
        _ => None,
    }
}

/// Draws an initial state `truth ⊞ δx` with `δx ~ N(0, P0)` (the filter's own error convention).
fn perturbed_initial_state(
    truth: &sim::TruthState,
    p0: &nalgebra::SMatrix<f64, 15, 15>,
    seed: u64,
) -> ImuState {
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let chol = nalgebra::Cholesky::new(*p0);
    let z = nalgebra::SVector::<f64, 15>::from_fn(|_, _| StandardNormal.sample(&mut rng));
    let dx = chol
        .map(|c| c.l() * z)
        .unwrap_or_else(nalgebra::SVector::zeros);
    // True = estimate ⊞ δx  ⇒  estimate = truth ⊟ δx.
    let dtheta = Vector3::new(dx[0], dx[1], dx[2]);
    ImuState {
        t_ns: truth.t_ns,
        rot_world_from_imu: truth.rot_world_from_imu * UnitQuaternion::from_scaled_axis(-dtheta),
        p_imu_in_world: truth.p_imu_in_world - dx.fixed_rows::<3>(3),
        v_imu_in_world: truth.v_imu_in_world - dx.fixed_rows::<3>(6),
        gyro_bias: truth.gyro_bias - dx.fixed_rows::<3>(9),
        accel_bias: truth.accel_bias - dx.fixed_rows::<3>(12),
    }
}

/// Runs one estimator variant over a run's data.
pub fn run_estimator(
    scenario: &Scenario,
    data: &SensorData,
    variant: Variant,
    options: &RunOptions,
) -> EstimatorTrace {
    run_estimator_observed(scenario, data, variant, options, &mut |_| {})
}

/// [`run_estimator`], calling `after_frame` with the estimator after every frame
/// (tests use it to check the covariance at every step).
pub fn run_estimator_observed(
    scenario: &Scenario,
    data: &SensorData,
    variant: Variant,
    options: &RunOptions,
    after_frame: &mut dyn FnMut(&Estimator),
) -> EstimatorTrace {
    let mut driver = EstimatorDriver::new(scenario, data, variant, options, None);
    for frame in data.frames_delivered() {
        if driver.step(data, frame)
            && let Some(est) = driver.estimator()
        {
            after_frame(est);
        }
        if driver.failed() {
            break;
        }
    }
    driver.finish()
}

/// One estimator fed frame by frame from a run's IMU stream: the one feed loop
/// of the test bed, used for the feature-level camera ([`run_estimator`]) and
/// for the rendered camera (several drivers following one front end).
pub struct EstimatorDriver {
    est: Option<Estimator>,
    trace: EstimatorTrace,
    next_imu: usize,
    first_t_ns: i64,
    imu_period_ns: i64,
    /// The online calibration's record (None without online calibration).
    calibration: Option<CalibrationRecorder>,
    /// What it did with the moving objects' observations (None without
    /// moving objects, or when the frames are not the simulator's).
    moving: Option<crate::moving_objects::MovingObjectTally>,
}

impl EstimatorDriver {
    /// Builds and initializes the estimator (a failure is recorded in the trace).
    /// `retrieval` replaces the default feature-id loop-closure oracle.
    pub fn new(
        scenario: &Scenario,
        data: &SensorData,
        variant: Variant,
        options: &RunOptions,
        retrieval: Option<Box<dyn estimator::LoopRetrieval + Send>>,
    ) -> Self {
        let calib = filter_calibration(scenario, options);
        let samples = &data.imu.samples;
        let mut driver = Self {
            est: None,
            trace: EstimatorTrace {
                id: variant.id().to_string(),
                ..Default::default()
            },
            next_imu: 0,
            first_t_ns: 0,
            calibration: None,
            moving: (!data.sim.world().dynamic().is_empty())
                .then(crate::moving_objects::MovingObjectTally::default),
            imu_period_ns: if samples.len() > 1 {
                samples[1].t_ns - samples[0].t_ns
            } else {
                0
            },
        };
        let Some(first) = data.imu.truth.first() else {
            driver.trace.failure = Some("empty IMU stream".into());
            return driver;
        };
        driver.first_t_ns = first.t_ns;
        let mut est = match build_estimator(scenario, data, variant, options, calib, retrieval) {
            Ok(e) => e,
            Err(e) => {
                driver.trace.failure = Some(format!("estimator rejected its configuration: {e}"));
                return driver;
            }
        };
        let p0 = Estimator::initial_covariance(&scenario.estimator);
        // The filter starts from the nominal biases (what a factory
        // calibration says), not the run's true turn-on bias or Gauss-Markov
        // state ([imu.errors]); with those off the two are the same bits.
        let first = &sim::TruthState {
            gyro_bias: Vector3::from(scenario.imu.initial_gyro_bias),
            accel_bias: Vector3::from(scenario.imu.initial_accel_bias),
            ..*first
        };
        let init = if options.perturb_initial_state {
            perturbed_initial_state(first, &p0, data.seeds.init)
        } else {
            imu_state_of(first)
        };
        match est.initialize(init, &p0) {
            Ok(()) => {
                let mut truth = CalibrationState::new(&true_calibration(scenario, &data.sim));
                truth.imu = true_imu_intrinsics(data.sim.imu_intrinsics_truth());
                driver.calibration = CalibrationRecorder::new(est.calibration_layout(), truth);
                if let (Some(rec), Some(cov)) =
                    (driver.calibration.as_mut(), est.calibration_covariance())
                {
                    rec.record_prior(init.t_ns as f64 * 1e-9, est.calibration(), &cov);
                }
                driver.est = Some(est);
            }
            Err(e) => driver.trace.failure = Some(format!("initialization failed: {e}")),
        }
        driver
    }

    /// The estimator (None when it could not be built or initialized).
    pub fn estimator(&self) -> Option<&Estimator> {
        self.est.as_ref()
    }

    /// The estimator, mutable (e.g. to enable its diagnostics before the
    /// first frame).
    pub fn estimator_mut(&mut self) -> Option<&mut Estimator> {
        self.est.as_mut()
    }

    /// Whether the estimator failed or diverged (later frames are ignored).
    pub fn failed(&self) -> bool {
        self.trace.failure.is_some()
    }

    /// Feeds every IMU sample up to (and including the first at or after) the
    /// frame time, then the frame; records the estimate against the truth.
    /// Returns whether the frame reached the estimator.
    pub fn step(&mut self, data: &SensorData, frame: &CameraFrame) -> bool {
        self.step_classified(data, frame, None)
    }

    /// [`EstimatorDriver::step`] with the moving-object class of each
    /// observation given by track id (`None`: the feature-level truth
    /// labels, where track ids are landmark ids).
    pub fn step_classified(
        &mut self,
        data: &SensorData,
        frame: &CameraFrame,
        classes: Option<&dyn Fn(u64) -> crate::moving_objects::ObservationClass>,
    ) -> bool {
        if self.failed() {
            return false;
        }
        let Some(est) = self.est.as_mut() else {
            return false;
        };
        let samples = data.imu_delivered();
        // The IMU-clock time of the frame by the filter's own time offset
        // (its estimate, with online calibration).
        let cam_offset_ns = (est.calibration().time_offset_s * 1e9).round() as i64;
        let t_imu = frame.t_ns - cam_offset_ns;
        let limit_ns = t_imu + self.imu_period_ns.max(1);
        let allocs_before = crate::alloc_count::allocations();
        feed_imu_before(est, samples, &mut self.next_imu, self.first_t_ns, limit_ns);
        if t_imu <= self.first_t_ns {
            return false;
        }
        let fed = est.feed_frame(frame);
        let allocs = crate::alloc_count::allocations() - allocs_before;
        self.trace.estimator_allocations += allocs;
        self.trace
            .frame_allocations
            .push(u32::try_from(allocs).unwrap_or(u32::MAX));
        let report = match fed {
            Ok(r) => r,
            // Counted by the estimator, state untouched: a faulty log's
            // frame out of order or inside an IMU dropout is skipped.
            Err(
                estimator::EstimatorError::FrameOutOfOrder { .. }
                | estimator::EstimatorError::Propagation(_),
            ) => return false,
            Err(e) => {
                self.trace.failure = Some(format!("frame at t = {} ns failed: {e}", frame.t_ns));
                return false;
            }
        };
        let s = est.state();
        let truth = data.sim.truth_at(s.t_ns);
        let pose = PoseSample {
            t_ns: s.t_ns,
            rot_world_from_imu: s.rot_world_from_imu,
            p_imu_in_world: s.p_imu_in_world,
        };
        let err = (pose.p_imu_in_world - truth.p_imu_in_world).norm();
        self.trace.estimate.push(pose);
        self.trace.truth.push(pose_of_truth(&truth));
        self.trace.covariance.push(est.pose_covariance());
        if let (Some(rec), Some(cov)) = (self.calibration.as_mut(), est.calibration_covariance()) {
            rec.record(s.t_ns as f64 * 1e-9, est.calibration(), &cov);
        }
        if let Some(k) = report.loop_keyframe
            && report.loop_observations_used > 0
        {
            self.trace.loop_closures.push((s.t_ns, k));
        }
        if let Some(tally) = self.moving.as_mut() {
            tally_frame(tally, data, frame, classes, est.track_outcomes());
        }
        self.trace.num_keyframes.push(report.num_keyframes);
        self.trace
            .camera_updated
            .push(report.features_used > 0 || report.loop_observations_used > 0);
        self.trace.timing.push(report.timing);
        self.trace
            .loop_outcomes
            .extend(est.loop_outcomes().iter().map(|o| (s.t_ns, *o)));
        if !err.is_finite() || err > DIVERGENCE_POS_ERR_M {
            self.trace.failure = Some(format!(
                "diverged at t = {:.2} s: position error {err:.2} m",
                s.t_ns as f64 * 1e-9
            ));
        }
        true
    }

    /// The trace, with the final keyframes and counters.
    pub fn finish(mut self) -> EstimatorTrace {
        if let Some(est) = &self.est {
            self.trace.keyframes = est
                .keyframes()
                .iter()
                .map(|k| (k.t_ns, k.p_imu_in_world))
                .collect();
            self.trace.stats = Some(est.stats().clone());
        }
        self.trace.calibration = self.calibration.map(CalibrationRecorder::finish);
        self.trace.moving_objects = self.moving.map(|t| t.finish());
        self.trace
    }
}

/// Feeds `samples[*next..]` after `first_t_ns` and before `limit_ns` to
/// `est`, advancing `*next`; a refused sample (non-finite, duplicate, out
/// of order) is counted by the estimator and leaves it untouched.
fn feed_imu_before(
    est: &mut Estimator,
    samples: &[sim::ImuSample],
    next: &mut usize,
    first_t_ns: i64,
    limit_ns: i64,
) {
    while *next < samples.len() && samples[*next].t_ns < limit_ns {
        let s = &samples[*next];
        *next += 1;
        if s.t_ns <= first_t_ns {
            continue;
        }
        let _ = est.feed_imu(&ImuMeasurement {
            t_ns: s.t_ns,
            gyro: s.gyro,
            accel: s.accel,
        });
    }
}

/// Counts one fed frame's observations and the update's outcomes in
/// `tally`, classed by `classes` or, without it, by the feature-level truth
/// labels of the frame's instant.
fn tally_frame(
    tally: &mut crate::moving_objects::MovingObjectTally,
    data: &SensorData,
    frame: &CameraFrame,
    classes: Option<&dyn Fn(u64) -> crate::moving_objects::ObservationClass>,
    outcomes: &[estimator::TrackOutcome],
) {
    let labels = data
        .dynamic_labels
        .get(&frame.t_ns)
        .map_or(&[][..], |v| v.as_slice());
    let feature_class = |id| crate::moving_objects::feature_class(id, labels);
    tally.record(frame, classes.unwrap_or(&feature_class), outcomes);
}

/// Scalar metrics of one estimator on one run (what a run's result file holds).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RunMetrics {
    /// Position ATE RMSE after 4-DoF (position + yaw) alignment, metres.
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub rmse_pos_m: f64,
    /// Orientation ATE RMSE after the same alignment, degrees: the alignment
    /// fitted to the positions rotates the orientations too (as `evo_ape -a`
    /// and ov_eval do), so a run whose positions drifted can show a large
    /// figure here while its orientation is good; see `rmse_ori_unaligned_deg`.
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub rmse_ori_deg: f64,
    /// Orientation RMSE without any alignment (the filter's world is the
    /// truth world in simulation), degrees: `√mean |Log(R_estᵀ R_true)|²`.
    #[serde(
        default = "crate::summary::nan",
        deserialize_with = "crate::summary::serde_nan::f64_or_nan"
    )]
    pub rmse_ori_unaligned_deg: f64,
    /// Position error at the last frame, unaligned (the filter's own frame is the truth frame), metres.
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub final_pos_err_m: f64,
    /// `final_pos_err_m` as a percentage of the distance travelled.
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub drift_pct: f64,
    /// Mean per-frame estimator cost, milliseconds.
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub mean_frame_ms: f64,
    /// Whether the estimator failed or diverged.
    pub diverged: bool,
    /// Why it failed, if it did.
    pub failure: Option<String>,
    /// Loop closures used.
    pub loop_closures: usize,
    /// Keyframes at the end.
    pub keyframes: usize,
    /// Frame timestamps (s) of the NEES series.
    #[serde(deserialize_with = "crate::summary::serde_nan::vec_f64_or_nan")]
    pub t_s: Vec<f64>,
    /// Orientation NEES at each frame (3 DoF).
    #[serde(deserialize_with = "crate::summary::serde_nan::vec_f64_or_nan")]
    pub nees_ori: Vec<f64>,
    /// Position NEES at each frame (3 DoF).
    #[serde(deserialize_with = "crate::summary::serde_nan::vec_f64_or_nan")]
    pub nees_pos: Vec<f64>,
    /// Camera updates: how many frames ran on the IMU alone ([`CameraUpdates`];
    /// absent from older result files).
    #[serde(default)]
    pub camera_updates: Option<CameraUpdates>,
    /// Inputs refused by reason and the divergence verdict
    /// ([`crate::faults::Robustness`]; absent from older result files).
    #[serde(default)]
    pub robustness: Option<crate::faults::Robustness>,
    /// The online calibration against the truth (absent when the filter
    /// estimates none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<CalibrationMetrics>,
    /// What the estimator did with the moving objects' observations
    /// ([`crate::moving_objects`]; absent without moving objects).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moving_objects: Option<crate::moving_objects::MovingObjectUse>,
}

/// How much of a run an estimator spent without any accepted camera update.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct CameraUpdates {
    /// Frames that reached the estimator.
    pub frames: usize,
    /// Frames whose update accepted no camera measurement (no track and no
    /// keyframe observation passed triangulation and the χ² gate).
    pub frames_without_update: usize,
    /// Longest stretch of consecutive frames without an update, seconds
    /// (from the last updated frame, or the start, to the next one).
    pub longest_without_update_s: f64,
}

impl CameraUpdates {
    /// From the per-frame flags and times (s).
    pub fn from_frames(t_s: &[f64], updated: &[bool]) -> Self {
        let frames = t_s.len().min(updated.len());
        let mut longest = 0.0f64;
        let mut last = t_s.first().copied();
        let mut without = 0;
        for (t, u) in t_s.iter().zip(updated).take(frames) {
            if *u {
                last = Some(*t);
            } else {
                without += 1;
                if let Some(l) = last {
                    longest = longest.max(t - l);
                }
            }
        }
        Self {
            frames,
            frames_without_update: without,
            longest_without_update_s: longest,
        }
    }

    /// Percentage of frames without an update.
    pub fn without_update_pct(&self) -> f64 {
        100.0 * self.frames_without_update as f64 / self.frames.max(1) as f64
    }
}

/// Scores a trace against the truth.
pub fn score(trace: &EstimatorTrace, distance_m: f64) -> RunMetrics {
    let mean_frame_ms = if trace.timing.is_empty() {
        0.0
    } else {
        trace.timing.iter().map(|t| t.total_ms).sum::<f64>() / trace.timing.len() as f64
    };
    let ate = metrics::associate(&trace.estimate, &trace.truth, 0).and_then(|m| {
        metrics::ate(
            &m,
            &metrics::AlignConfig {
                method: metrics::Alignment::PosYaw,
                align_first_s: None,
            },
        )
    });
    let ate = ate.ok();
    let final_pos_err_m = match (trace.estimate.last(), trace.truth.last()) {
        (Some(e), Some(t)) => (e.p_imu_in_world - t.p_imu_in_world).norm(),
        _ => f64::NAN,
    };
    let mut t_s = Vec::with_capacity(trace.estimate.len());
    let mut nees_ori = Vec::with_capacity(trace.estimate.len());
    let mut nees_pos = Vec::with_capacity(trace.estimate.len());
    let mut sum_sq_ori = 0.0;
    for ((e, t), p) in trace
        .estimate
        .iter()
        .zip(&trace.truth)
        .zip(&trace.covariance)
    {
        let (d_theta, d_p) = metrics::pose_error(e, t);
        sum_sq_ori += d_theta.norm_squared();
        let p_tt = p.fixed_view::<3, 3>(0, 0).into_owned();
        let p_pp = p.fixed_view::<3, 3>(3, 3).into_owned();
        t_s.push(e.t_ns as f64 * 1e-9);
        nees_ori.push(
            metrics::nees_3dof(&d_theta, &p_tt, e.t_ns, metrics::CovBlock::Orientation)
                .unwrap_or(f64::INFINITY),
        );
        nees_pos.push(
            metrics::nees_3dof(&d_p, &p_pp, e.t_ns, metrics::CovBlock::Position)
                .unwrap_or(f64::INFINITY),
        );
    }
    let camera_updates = CameraUpdates::from_frames(&t_s, &trace.camera_updated);
    let robustness = crate::faults::Robustness::new(
        trace.stats.as_ref(),
        &camera_updates,
        nees_pos.last().copied(),
        trace.failure.is_some(),
    );
    RunMetrics {
        rmse_pos_m: ate.as_ref().map(|a| a.position_m.rmse).unwrap_or(f64::NAN),
        rmse_ori_deg: ate
            .as_ref()
            .map(|a| a.orientation_deg.rmse)
            .unwrap_or(f64::NAN),
        rmse_ori_unaligned_deg: if t_s.is_empty() {
            f64::NAN
        } else {
            (sum_sq_ori / t_s.len() as f64).sqrt().to_degrees()
        },
        final_pos_err_m,
        drift_pct: 100.0 * final_pos_err_m / distance_m.max(1e-9),
        mean_frame_ms,
        diverged: trace.failure.is_some(),
        failure: trace.failure.clone(),
        loop_closures: trace.loop_closures.len(),
        keyframes: trace.keyframes.len(),
        camera_updates: Some(camera_updates),
        robustness: Some(robustness),
        calibration: trace.calibration.clone(),
        moving_objects: trace.moving_objects,
        t_s,
        nees_ori,
        nees_pos,
    }
}

/// The result of one run: every estimator's metrics.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RunResult {
    /// Scenario name.
    pub scenario: String,
    /// Run index.
    pub run: u64,
    /// Seeds used.
    pub seeds: RunSeeds,
    /// Simulated duration, seconds.
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub duration_s: f64,
    /// Distance travelled, metres.
    #[serde(deserialize_with = "crate::summary::serde_nan::f64_or_nan")]
    pub distance_m: f64,
    /// Which camera fed the estimators (`features` = the simulator's feature-level camera).
    pub camera: String,
    /// Metrics per estimator id, in the order run.
    pub estimators: Vec<(String, RunMetrics)>,
    /// How the estimators were run (absent in older result files: the defaults).
    #[serde(default)]
    pub settings: RunSettings,
    /// Hash of the scenario's content, the camera and the settings
    /// ([`RunResult::stamp`]): `aggregate` and `report` refuse to mix results
    /// of different identities (empty in older result files).
    #[serde(default)]
    pub identity: String,
    /// Track lengths of the camera stream the estimators were fed, one entry
    /// per camera (absent in older result files).
    #[serde(default)]
    pub tracks: Vec<crate::metrics::tracks::TrackLengths>,
    /// Faults injected into this run's streams, per class
    /// ([`crate::faults::Delivered::injected`]); absent without `[faults]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub faults_injected: Option<std::collections::BTreeMap<String, u64>>,
}

impl RunResult {
    /// Sets [`RunResult::identity`] from `scenario` and the result's camera
    /// and settings.
    pub fn stamp(&mut self, scenario: &Scenario) {
        self.identity = result_identity(scenario, &self.camera, &self.settings);
    }
}

/// The identity a result of `scenario` on `camera` with `settings` carries.
pub fn result_identity(scenario: &Scenario, camera: &str, settings: &RunSettings) -> String {
    let mut details = format!(
        "camera={camera};filter_noise_scale={};keyframe_pixels={}",
        settings.filter_noise_scale,
        settings.keyframe_pixels.id()
    );
    // Only when set, so that every other result keeps its identity.
    if settings.jacobians_at_truth {
        details.push_str(";jacobians_at_truth=true");
    }
    crate::output_dir::experiment_hash(scenario, &details)
}

/// The [`RunOptions`] a result file records: what changes its figures.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct RunSettings {
    /// [`RunOptions::filter_noise_scale`].
    pub filter_noise_scale: f64,
    /// [`RunOptions::keyframe_pixels`] (`reused` for the rendered camera,
    /// whose keyframes keep their image's pixels).
    pub keyframe_pixels: KeyframePixels,
    /// [`RunOptions::jacobians_at_truth`] (written only when set).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub jacobians_at_truth: bool,
}

impl Default for RunSettings {
    fn default() -> Self {
        Self {
            filter_noise_scale: 1.0,
            keyframe_pixels: KeyframePixels::Reused,
            jacobians_at_truth: false,
        }
    }
}

impl RunOptions {
    /// What a result file records of these options.
    pub fn settings(&self) -> RunSettings {
        RunSettings {
            filter_noise_scale: self.filter_noise_scale,
            keyframe_pixels: self.keyframe_pixels,
            jacobians_at_truth: self.jacobians_at_truth,
        }
    }
}

/// The estimator `options` ask for on `data`: its loop retrieval
/// (`retrieval`, else the feature-level one) and, for the ideal filter, the
/// run's true poses.
fn build_estimator(
    scenario: &Scenario,
    data: &SensorData,
    variant: Variant,
    options: &RunOptions,
    calib: Calibration,
    retrieval: Option<Box<dyn estimator::LoopRetrieval + Send>>,
) -> Result<Estimator, estimator::EstimatorError> {
    let cam0 = calib.cameras.first().cloned();
    let mut est = Estimator::new(scenario.estimator.clone(), calib, variant)?;
    let retrieval =
        retrieval.or_else(|| keyframe_retrieval(scenario, data, options, cam0.as_ref()));
    if let Some(r) = retrieval {
        est = est.with_retrieval(r);
    }
    if options.jacobians_at_truth {
        est = est.with_true_pose_jacobians(Box::new(TrueStates::of(scenario, data)));
    }
    Ok(est)
}

/// A simulated truth state in the estimator's type.
fn imu_state_of(t: &sim::TruthState) -> ImuState {
    ImuState {
        t_ns: t.t_ns,
        rot_world_from_imu: t.rot_world_from_imu,
        p_imu_in_world: t.p_imu_in_world,
        v_imu_in_world: t.v_imu_in_world,
        gyro_bias: t.gyro_bias,
        accel_bias: t.accel_bias,
    }
}

/// A run's truth as the ideal filter's true states: the trajectory and the
/// bias track, read as `sim::Simulation::truth_at` reads them
/// (`sim::TruthState::from_tracks`, without the
/// world and landmarks a clone of the whole simulation would carry), and
/// the run's true calibration (what online calibration is scored against).
struct TrueStates {
    trajectory: sim::Trajectory,
    biases: sim::imu::BiasTrack,
    calibration: Calibration,
}

impl TrueStates {
    fn of(scenario: &Scenario, data: &SensorData) -> Self {
        Self {
            trajectory: data.sim.trajectory().clone(),
            biases: data.sim.biases().clone(),
            calibration: true_calibration(scenario, &data.sim),
        }
    }
}

impl estimator::true_poses::TruePoses for TrueStates {
    fn imu_state_at(&self, t_ns: i64) -> ImuState {
        imu_state_of(&sim::TruthState::from_tracks(
            &self.trajectory,
            &self.biases,
            t_ns,
        ))
    }

    fn calibration(&self) -> Option<&Calibration> {
        Some(&self.calibration)
    }
}

/// Runs every listed estimator on one run's data and scores them.
pub fn run_on_data(
    scenario: &Scenario,
    data: &SensorData,
    variants: &[Variant],
    options: &RunOptions,
) -> (RunResult, Vec<EstimatorTrace>) {
    let traces: Vec<EstimatorTrace> = variants
        .iter()
        .map(|v| run_estimator(scenario, data, *v, options))
        .collect();
    let mut result = result_from_traces(scenario, data, &traces);
    result.settings = options.settings();
    result.stamp(scenario);
    (result, traces)
}

/// Scores every trace of one run into the run's result.
pub fn result_from_traces(
    scenario: &Scenario,
    data: &SensorData,
    traces: &[EstimatorTrace],
) -> RunResult {
    let distance_m = data.sim.distance_m();
    let estimators = traces
        .iter()
        .map(|t| (t.id.clone(), score(t, distance_m)))
        .collect();
    RunResult {
        scenario: scenario.name.clone(),
        run: data.seeds.run,
        seeds: data.seeds.clone(),
        duration_s: data.sim.duration_s(),
        distance_m,
        camera: "features".to_string(),
        estimators,
        settings: RunSettings::default(),
        identity: String::new(),
        tracks: (0..scenario.cameras.len())
            .map(|c| crate::metrics::tracks::TrackLengths::of_camera(data.frames_delivered(), c))
            .collect(),
        faults_injected: data.delivered.as_ref().map(|d| d.injected()),
    }
}

/// Simulates run `run` and runs every listed estimator on it.
pub fn run_once(
    scenario: &Scenario,
    run: u64,
    variants: &[Variant],
    options: &RunOptions,
) -> anyhow::Result<(RunResult, Vec<EstimatorTrace>, SensorData)> {
    let data = simulate(scenario, run)?;
    let (result, traces) = run_on_data(scenario, &data, variants, options);
    Ok((result, traces, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact orientations, positions drifting sideways along a straight
    /// line: a position-fitted yaw alignment turns the orientations away from
    /// the truth, the unaligned orientation error stays zero.
    #[test]
    fn unaligned_orientation_rmse_is_the_filters_own_error() {
        let mut trace = EstimatorTrace::default();
        for k in 0..200 {
            let t_ns = k * 50_000_000;
            let x = k as f64 * 0.05;
            let rot = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3 * (k as f64 * 0.01).sin());
            let truth = PoseSample {
                t_ns,
                rot_world_from_imu: rot,
                p_imu_in_world: Vector3::new(x, 0.0, 1.0),
            };
            // The estimate drifts 30° off the true direction of travel.
            let est = PoseSample {
                p_imu_in_world: Vector3::new(x * 0.866, x * 0.5, 1.0),
                ..truth
            };
            trace.truth.push(truth);
            trace.estimate.push(est);
            trace.covariance.push(Matrix6::identity());
            trace.camera_updated.push(true);
        }
        let m = score(&trace, 10.0);
        assert!(m.rmse_ori_deg > 20.0, "aligned {}", m.rmse_ori_deg);
        assert!(
            m.rmse_ori_unaligned_deg < 1e-9,
            "unaligned {}",
            m.rmse_ori_unaligned_deg
        );
    }
}
