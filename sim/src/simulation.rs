//! [`Simulation`]: world, trajectory, landmarks and the sensor streams.

use std::time::{Duration, Instant};

use nalgebra::Vector3;

use crate::camera::{
    CameraModel, CameraSim, FeatureFrame, Landmark, LandmarkSurface, sample_landmarks,
};
use crate::camera_errors::draw_true_cameras;
use crate::config::{CameraConfig, SimConfig};
use crate::error::{SimError, arr};
use crate::imu::{BiasTrack, ImuStream, TruthState, synthesize};
use crate::imu_errors::ImuIntrinsicsTruth;
use crate::platform::PlatformKind;
use crate::trajectory::Trajectory;
use crate::world::{KeepOut, World, generate_world};

/// Spacing of the trajectory samples used as clutter keep-out points \[m\].
pub const KEEP_OUT_SPACING_M: f64 = 0.1;
/// Largest spacing of the collision-check samples along the path \[m\]
/// (assuming the speed stays below twice `speed_mps`).
pub const COLLISION_STEP_M: f64 = 0.05;

/// The trajectory as the configured platform flies it: the spline itself
/// for `spline`, the physics truth for a quadrotor or a ground robot
/// ([`crate::platform`]).
fn fly_platform(cfg: &SimConfig, trajectory: Trajectory) -> Result<Trajectory, SimError> {
    match cfg.platform.kind {
        PlatformKind::Spline => Ok(trajectory),
        PlatformKind::Quadrotor => {
            let flown = crate::platform::quadrotor::fly(
                &cfg.platform,
                &trajectory,
                cfg.imu.gravity(),
                trajectory.duration_ns(),
                cfg.seeds.trajectory,
            )?;
            Ok(trajectory.with_flown(flown))
        }
        PlatformKind::GroundRobot => {
            // The rover needs the floors: the world is generated here the
            // same way `Simulation::new` does below (its keep-out follows the
            // commanded spline, not the driven truth).
            let world = crate::platform::ground_robot::world_for(cfg, &trajectory)?;
            let driven = crate::platform::ground_robot::drive(
                &cfg.platform,
                &trajectory,
                &world,
                cfg.imu.gravity(),
                trajectory.duration_ns(),
            )?;
            Ok(trajectory.with_flown(driven))
        }
    }
}

/// Where generated clutter may not go: the first lap of the trajectory's
/// motion path (every [`KEEP_OUT_SPACING_M`]), with the world's clutter
/// clearance plus the hand-held shake's reach.
pub(crate) fn keep_out_for(cfg: &SimConfig, trajectory: &Trajectory) -> KeepOut {
    let tc = &cfg.trajectory;
    let dt = KEEP_OUT_SPACING_M / tc.speed_mps;
    let n_keep = (trajectory.lap_s() / dt).ceil() as usize;
    KeepOut {
        points: (0..n_keep)
            .map(|i| trajectory.motion_state_at_s(i as f64 * dt).p_imu_in_world)
            .collect(),
        clearance_m: cfg.world.clutter_clearance_m + tc.shake_position_m * 3f64.sqrt(),
    }
}

/// Spacing of the rig-clearance checks of the moving objects \[ns\].
pub const RIG_CLEARANCE_STEP_NS: i64 = 20_000_000;

/// Errors (naming the object) when a moving object comes closer to the rig
/// than `clearance_m` at any check time.
fn check_rig_clearance(
    dynamic: &crate::dynamic::DynamicObjects,
    trajectory: &Trajectory,
    clearance_m: f64,
) -> Result<(), SimError> {
    if dynamic.is_empty() {
        return Ok(());
    }
    let path = |t: i64| trajectory.state_at(t).p_imu_in_world;
    match dynamic.closest_approach(path, trajectory.duration_ns(), RIG_CLEARANCE_STEP_NS) {
        Some((d, body, t_ns)) if d < clearance_m => Err(crate::config::ConfigError::new(
            format!("dynamic_objects[{body}]"),
            format!(
                "passes {d:.3} m from the sensor rig at t = {:.2} s (dynamics.rig_clearance_m = {clearance_m} m): move it or its path away from the trajectory",
                t_ns as f64 * 1e-9
            ),
        )
        .into()),
        _ => Ok(()),
    }
}

/// A fully built simulation. Construction does the expensive one-off work
/// (world, collision checks, landmarks, bias track); the streams are
/// generated on demand and are bit-identical for identical configs.
#[derive(Debug, Clone)]
pub struct Simulation {
    cfg: SimConfig,
    world: World,
    trajectory: Trajectory,
    landmarks: Vec<Landmark>,
    surfaces: Vec<LandmarkSurface>,
    cameras: Vec<CameraModel>,
    true_cameras: Vec<CameraConfig>,
    camera_periods_ns: Vec<i64>,
    biases: BiasTrack,
    imu_intrinsics: ImuIntrinsicsTruth,
    distance_m: f64,
}

impl Simulation {
    /// Validates `cfg`, builds the trajectory, generates the world (clutter
    /// kept off the path), checks the waypoints and the path for collisions
    /// (clearance `trajectory.clearance_m`), samples the landmarks and draws
    /// the IMU bias track.
    pub fn new(cfg: &SimConfig) -> Result<Simulation, SimError> {
        cfg.validate()?;
        let mut nominal_cameras = Vec::with_capacity(cfg.cameras.len());
        let mut camera_periods_ns = Vec::with_capacity(cfg.cameras.len());
        for (i, c) in cfg.cameras.iter().enumerate() {
            let name = format!("cameras[{i}]");
            nominal_cameras.push(CameraModel::new(c, &name)?);
            camera_periods_ns.push(c.period_ns(&name)?);
        }
        let camera_seeds: Vec<u64> = (0..cfg.cameras.len()).map(|i| cfg.camera_seed(i)).collect();
        let true_cameras = draw_true_cameras(&cfg.cameras, &camera_seeds);
        let mut cameras = Vec::with_capacity(true_cameras.len());
        for (i, c) in true_cameras.iter().enumerate() {
            let name = format!("cameras[{i}] (true calibration drawn from cameras[{i}].errors)");
            cameras.push(CameraModel::new(c, &name)?);
        }
        // The rig moves as its nominal calibration says: the trajectory and
        // the landmarks do not depend on the per-run calibration draw.
        let trajectory = Trajectory::new(
            &cfg.trajectory,
            &nominal_cameras[0].imu_from_cam,
            cfg.seeds.trajectory,
        )?;
        let trajectory = fly_platform(cfg, trajectory)?;

        let tc = &cfg.trajectory;
        let lap = trajectory.lap_s();
        let keep_out = keep_out_for(cfg, &trajectory);
        let mut world = generate_world(&cfg.world, cfg.seeds.world, &keep_out)?;

        let clearance = tc.clearance_m;
        let probe = clearance.max(1.0);
        for (index, w) in trajectory.waypoints().iter().enumerate() {
            let d = world.distance_to_solid(w, probe);
            if d < clearance || world.contains_point(w) {
                return Err(SimError::WaypointInCollision {
                    index,
                    position: arr(w),
                    distance_m: if world.contains_point(w) { 0.0 } else { d },
                    clearance_m: clearance,
                });
            }
        }
        let step = COLLISION_STEP_M / (2.0 * tc.speed_mps);
        let n_check = (trajectory.duration_s() / step).ceil() as usize + 1;
        for i in 0..n_check {
            let t = (i as f64 * step).min(trajectory.duration_s());
            let p = trajectory.state_at_s(t).p_imu_in_world;
            let d = world.distance_to_solid(&p, probe);
            let inside = world.contains_point(&p);
            if d < clearance || inside {
                let knots = trajectory.position_spline().knots_s();
                let tl = t.rem_euclid(lap);
                let segment = knots
                    .iter()
                    .rposition(|k| *k <= tl)
                    .unwrap_or(0)
                    .min(knots.len() - 2);
                return Err(SimError::PathInCollision {
                    t_s: t,
                    segment,
                    position: arr(&p),
                    distance_m: if inside { 0.0 } else { d },
                    clearance_m: clearance,
                });
            }
        }

        let pairs: Vec<_> = nominal_cameras
            .iter()
            .cloned()
            .zip(cfg.cameras.iter())
            .collect();
        let (landmarks, surfaces) = sample_landmarks(
            &world,
            &trajectory,
            &pairs,
            cfg.world.landmark_count,
            cfg.world.landmark_pose_interval_s,
            cfg.seeds.world,
        );
        let dynamic = crate::dynamic::DynamicObjects::build(
            &cfg.dynamic_objects,
            &cfg.dynamics,
            &world,
            cfg.imu.gravity(),
            trajectory.duration_ns(),
            cfg.seeds.world,
        )?;
        check_rig_clearance(&dynamic, &trajectory, cfg.dynamics.rig_clearance_m)?;
        world.set_dynamic(dynamic);
        let imu_period = cfg.imu.period_ns()?;
        let n = (trajectory.duration_ns() / imu_period + 1) as usize;
        let biases = BiasTrack::generate(&cfg.imu, imu_period, n, cfg.seeds.imu);
        let imu_intrinsics = ImuIntrinsicsTruth::draw(&cfg.imu.errors, cfg.seeds.imu);
        let distance_m = trajectory.distance_m();
        cfg.faults
            .check_duration("faults", trajectory.duration_s())?;
        Ok(Simulation {
            cfg: cfg.clone(),
            world,
            trajectory,
            landmarks,
            surfaces,
            cameras,
            true_cameras,
            camera_periods_ns,
            biases,
            imu_intrinsics,
            distance_m,
        })
    }

    /// The configuration this simulation was built from.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The trajectory.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The true biases at every IMU sample (what [`Self::truth_at`]
    /// interpolates).
    pub fn biases(&self) -> &BiasTrack {
        &self.biases
    }

    /// The landmarks (ids `0..len`, index = id).
    pub fn landmarks(&self) -> &[Landmark] {
        &self.landmarks
    }

    /// Surface normal and object of every landmark (same order as
    /// [`Simulation::landmarks`]).
    pub fn landmark_surfaces(&self) -> &[LandmarkSurface] {
        &self.surfaces
    }

    /// Camera models of the true calibration (what the cameras really
    /// are this run), one per `cfg.cameras` entry. Equal to the nominal ones
    /// unless `[cameras.errors]` draws a calibration error.
    pub fn cameras(&self) -> &[CameraModel] {
        &self.cameras
    }

    /// The true calibration of every camera this run (intrinsics,
    /// distortion, `imu_from_cam`, `time_offset_s` drawn around the nominal
    /// `config().cameras`, see [`crate::camera_errors`]).
    pub fn true_cameras(&self) -> &[CameraConfig] {
        &self.true_cameras
    }

    /// Duration \[s\].
    pub fn duration_s(&self) -> f64 {
        self.trajectory.duration_s()
    }

    /// Duration \[ns\].
    pub fn duration_ns(&self) -> i64 {
        self.trajectory.duration_ns()
    }

    /// Path length over all laps \[m\].
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }

    /// IMU period \[ns\].
    pub fn imu_period_ns(&self) -> i64 {
        self.biases.period_ns
    }

    /// The true bias track (one entry per IMU sample).
    pub fn bias_track(&self) -> &BiasTrack {
        &self.biases
    }

    /// The realized per-run IMU intrinsics and turn-on biases (zero and
    /// identity where `[imu.errors]` is off).
    pub fn imu_intrinsics_truth(&self) -> &ImuIntrinsicsTruth {
        &self.imu_intrinsics
    }

    /// The IMU stream: samples at `k * period` for `k = 0 ..= duration / period`.
    pub fn imu_stream(&self) -> ImuStream {
        synthesize(
            &self.trajectory,
            &self.cfg.imu,
            &self.biases,
            self.cfg.seeds.imu,
        )
    }

    /// All cameras' feature frames, sorted by `(t_ns, camera)`.
    pub fn camera_frames(&self) -> Vec<FeatureFrame> {
        let mut all = Vec::new();
        for i in 0..self.cameras.len() {
            all.extend(self.camera_sim(i).frames(
                &self.world,
                &self.trajectory,
                &self.landmarks,
                &self.surfaces,
                self.cfg.camera_seed(i),
            ));
        }
        all.sort_by_key(|f| (f.t_ns, f.camera));
        all
    }

    /// [`Simulation::camera_frames`] together with an independent second
    /// measurement of camera 0's frames (same visible features, pixel noise
    /// from its own stream seeded by `keyframe_seed`): what a keyframe
    /// detector of its own would report, so that a keyframe's stored pixels
    /// need not be the pixels its window already used. The first value is
    /// exactly [`Simulation::camera_frames`].
    pub fn camera_frames_with_keyframe_draw(
        &self,
        keyframe_seed: u64,
    ) -> (Vec<FeatureFrame>, Vec<FeatureFrame>) {
        let mut all = Vec::new();
        let mut keyframe_draw = Vec::new();
        for i in 0..self.cameras.len() {
            let mut seeds = vec![self.cfg.camera_seed(i)];
            if i == 0 {
                seeds.push(keyframe_seed);
            }
            let mut draws = self.camera_sim(i).frames_with_draws(
                &self.world,
                &self.trajectory,
                &self.landmarks,
                &self.surfaces,
                &seeds,
            );
            if i == 0 {
                keyframe_draw = draws.pop().unwrap_or_default();
            }
            all.extend(draws.swap_remove(0));
        }
        all.sort_by_key(|f| (f.t_ns, f.camera));
        (all, keyframe_draw)
    }

    /// Frame simulator of camera `i` (panics if `i` is out of range; use
    /// [`Simulation::cameras`] for the count).
    pub fn camera_sim(&self, i: usize) -> CameraSim<'_> {
        CameraSim {
            index: i,
            model: &self.cameras[i],
            cfg: &self.true_cameras[i],
            period_ns: self.camera_periods_ns[i],
        }
    }

    /// Truth at any time: pose and velocity from the splines, biases
    /// linearly interpolated between the IMU samples' true biases (clamped
    /// outside the stream).
    pub fn truth_at(&self, t_ns: i64) -> TruthState {
        TruthState::from_tracks(&self.trajectory, &self.biases, t_ns)
    }

    /// The share of camera `i`'s image that moving objects cover at true
    /// time `t_ns`: of the rays through a pixel grid of spacing `step_px`,
    /// those whose first hit is a moving object (0 without any).
    pub fn moving_view_share(&self, i: usize, t_ns: i64, step_px: u32) -> f64 {
        let dynamic = self.world.dynamic();
        if dynamic.is_empty() {
            return 0.0;
        }
        let cam = &self.cameras[i];
        let s = self.trajectory.state_at(t_ns);
        let world_from_cam =
            nalgebra::Isometry3::from_parts(s.p_imu_in_world.into(), s.rot_world_from_imu)
                * cam.imu_from_cam;
        let o = world_from_cam.translation.vector;
        let (mut hit, mut total) = (0usize, 0usize);
        let step = step_px.max(1) as usize;
        for v in (0..cam.height).step_by(step) {
            for u in (0..cam.width).step_by(step) {
                let Some(m) = cam.unproject_normalized(&nalgebra::Vector2::new(u as f64, v as f64))
                else {
                    continue;
                };
                let dir = world_from_cam.rotation * Vector3::new(m.x, m.y, 1.0);
                let far = self.world.ray_cast(&o, &dir, 100.0).unwrap_or(100.0);
                total += 1;
                if dynamic.ray_hit(&o, &dir, far, t_ns).is_some() {
                    hit += 1;
                }
            }
        }
        hit as f64 / total.max(1) as f64
    }

    /// Camera `i`'s centre in the world at true time `t_ns` \[m\].
    pub fn camera_centre_at(&self, i: usize, t_ns: i64) -> Vector3<f64> {
        let s = self.trajectory.state_at(t_ns);
        s.p_imu_in_world + s.rot_world_from_imu * self.cameras[i].imu_from_cam.translation.vector
    }
}

/// Wall-clock timings of the simulator pipeline (for `testbed bench sim`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PipelineTimings {
    /// `Simulation::new`.
    pub build: Duration,
    /// `imu_stream`.
    pub imu: Duration,
    /// `camera_frames`.
    pub cameras: Duration,
    /// Simulated duration \[s\].
    pub simulated_s: f64,
    /// Number of IMU samples.
    pub imu_samples: usize,
    /// Number of frames (all cameras).
    pub frames: usize,
    /// Number of feature measurements (all frames).
    pub features: usize,
}

impl PipelineTimings {
    /// Simulated seconds per wall-clock second for the whole pipeline.
    pub fn realtime_factor(&self) -> f64 {
        self.simulated_s / (self.build + self.imu + self.cameras).as_secs_f64()
    }
}

/// Runs and times `Simulation::new`, `imu_stream` and `camera_frames` once
/// (single thread).
pub fn time_pipeline(cfg: &SimConfig) -> Result<PipelineTimings, SimError> {
    let t0 = Instant::now();
    let sim = Simulation::new(cfg)?;
    let t1 = Instant::now();
    let imu = sim.imu_stream();
    let t2 = Instant::now();
    let frames = sim.camera_frames();
    let t3 = Instant::now();
    Ok(PipelineTimings {
        build: t1 - t0,
        imu: t2 - t1,
        cameras: t3 - t2,
        simulated_s: sim.duration_s(),
        imu_samples: imu.samples.len(),
        frames: frames.len(),
        features: frames.iter().map(|f| f.features.len()).sum(),
    })
}
