//! What a scenario will cost, estimated from the file alone (nothing is
//! simulated), and the limits it is checked against before any work starts.
//!
//! The run's duration is exact for unperturbed waypoints: the simulator's
//! position spline takes `chord / speed_mps` per chord (`sim::Trajectory::new`),
//! so one lap lasts `Σ chords / speed_mps` and the run `laps` times that. With
//! `waypoint_sigma_m > 0` each waypoint moves by a Gaussian draw; the estimate
//! then adds `2 · 3σ·√3` per chord (a 3σ move of both ends), an upper bound
//! in practice.
//!
//! [`SizeLimits::default`] is what `Scenario::load` enforces; every shipped
//! scenario stays far inside it (checked by a test). Big machines may use
//! [`SizeLimits::unlimited`] through `Scenario::load_with_limits`.

use super::{Scenario, ScenarioError};

/// Bytes of one stored IMU-rate item, counted generously: the bias track
/// (2 × 24 B per sample) and `sim::ImuStream`'s sample (56 B) and truth state
/// (about 150 B), all held for the whole run.
const BYTES_PER_IMU_SAMPLE: f64 = 320.0;
/// Bytes of one stored feature: `sim::FeatureMeasurement` (id + pixel, 24 B),
/// kept twice (the frame and the independent keyframe draw).
const BYTES_PER_FEATURE: f64 = 48.0;
/// Bytes per camera frame besides its features: frame header, the truth and
/// the four estimators' estimates with their covariance diagonals.
const BYTES_PER_FRAME: f64 = 2048.0;
/// Bytes per landmark: `sim::Landmark` and `sim::LandmarkSurface` (32 B each).
const BYTES_PER_LANDMARK: f64 = 64.0;
/// Bytes per orientation-spline knot (a unit quaternion).
const BYTES_PER_KNOT: f64 = 32.0;
/// Bytes per pose the landmark rays are cast from (a rig state).
const BYTES_PER_POSE: f64 = 160.0;
/// Collision checks per metre of path: the simulator samples the path every
/// `sim::simulation::COLLISION_STEP_M / 2` metres.
const COLLISION_CHECKS_PER_M: f64 = 2.0 / sim::simulation::COLLISION_STEP_M;

/// What a scenario will cost, computed from its values without simulating.
#[derive(Clone, Debug, PartialEq)]
pub struct SizeEstimate {
    /// Length of one lap of the closed path \[m\] (nominal chords, see the module docs).
    pub lap_length_m: f64,
    /// Path length over all laps \[m\] (shake not counted).
    pub path_length_m: f64,
    /// Duration of the run \[s\]: `laps × lap_length_m / speed_mps`, plus
    /// `rest_start_s + REST_RAMP_S / 2` with a rest start.
    pub duration_s: f64,
    /// IMU samples: `duration_s × imu.rate_hz + 1`.
    pub imu_samples: f64,
    /// Camera frames, all cameras together.
    pub camera_frames: f64,
    /// Frames of the camera that produces the fewest (a run needs 2 of each).
    pub min_camera_frames: f64,
    /// Landmarks sampled (`world.landmark_count`).
    pub landmarks: f64,
    /// Upper bound on the features reported: Σ frames × `max_features`.
    pub features: f64,
    /// Bytes of the rendered 8-bit images of a `--camera rendered` run:
    /// Σ width × height × frames (not held in memory at once).
    pub image_bytes: f64,
    /// Largest image side of any camera \[px\].
    pub max_image_side_px: f64,
    /// Knots of the orientation spline: `duration_s / orientation_knot_s`.
    pub orientation_knots: f64,
    /// Poses of the first lap the landmark rays are cast from.
    pub landmark_poses: f64,
    /// Points of the path checked for collisions (cost of `Simulation::new`).
    pub collision_checks: f64,
    /// Generated and explicit world objects (clutter per storey + shapes).
    pub world_objects: f64,
    /// Keyframes the estimator may create: min(frames of camera 0,
    /// `duration_s / estimator.keyframe_interval_s`).
    pub keyframes: f64,
    /// A rough upper bound on the memory one run holds \[bytes\]: IMU items
    /// (320 B each), features (48 B), frames (2 KiB), landmarks (64 B), spline
    /// knots (32 B), ray poses (160 B) and one dense covariance over the IMU,
    /// window and keyframes (`(15 + 6·window + 6·keyframes)² × 8 B`, the
    /// `full_loops` estimator's).
    pub memory_bytes: f64,
    /// Simulated seconds over the file's Monte-Carlo runs: `runs × duration_s`.
    pub montecarlo_s: f64,
}

/// Documented limits a scenario is checked against before any work starts.
/// Each is far above every shipped scenario (the longest, `spencer_multifloor`,
/// lasts about 20 min; `vicon_loops` about 13 min).
#[derive(Clone, Debug, PartialEq)]
pub struct SizeLimits {
    /// Longest run \[s\]. Default 14 400 s (4 h).
    pub max_duration_s: f64,
    /// Shortest run \[s\]: shorter runs report nothing meaningful. Default 1 s.
    pub min_duration_s: f64,
    /// Fewest frames of every camera. Default 2 (one pair of poses).
    pub min_camera_frames: f64,
    /// Most IMU samples. Default 1e8 (4 h at about 7 kHz).
    pub max_imu_samples: f64,
    /// Most camera frames, all cameras. Default 1e7 (4 h of two 350 Hz cameras).
    pub max_camera_frames: f64,
    /// Most landmarks. Default 2e6 (each is ray cast up to 20 times).
    pub max_landmarks: f64,
    /// Most features (frames × `max_features`). Default 2.5e8 (about 12 GB
    /// at 48 B, so in practice `max_memory_bytes` binds first).
    pub max_features: f64,
    /// Largest image side \[px\]. Default 16 384 (a 268-megapixel image).
    pub max_image_side_px: f64,
    /// Most rendered image bytes over the run. Default 1e12 (1 TB).
    pub max_image_bytes: f64,
    /// Longest path over all laps \[m\]: collision checks cost 40 per metre.
    /// Default 1e5 m (100 km).
    pub max_path_length_m: f64,
    /// Most orientation-spline knots. Default 2e7 (4 h at 1 ms knots is 1.4e7).
    pub max_orientation_knots: f64,
    /// Most poses the landmark rays are cast from. Default 1e6.
    pub max_landmark_poses: f64,
    /// Most world objects (clutter × storeys + shapes). Default 10 000.
    pub max_world_objects: f64,
    /// Most memory per run \[bytes\], against `SizeEstimate::memory_bytes`.
    /// Default 8 GiB.
    pub max_memory_bytes: f64,
    /// Largest `estimator.window_size` (the covariance grows with its
    /// square). Default 1000.
    pub max_window_size: f64,
    /// Most iterations of any estimator loop setting
    /// (`triangulation.gauss_newton_iterations`,
    /// `triangulation.pixel_gauss_newton_iterations`,
    /// `loop_closure.ransac_iterations`).
    /// Default 100 000.
    pub max_iterations: f64,
    /// Most Monte-Carlo runs in the file. Default 100 000.
    pub max_montecarlo_runs: f64,
    /// Most simulated seconds over the file's Monte-Carlo runs. Default 1e7 s
    /// (about 2 800 h).
    pub max_montecarlo_s: f64,
}

impl Default for SizeLimits {
    fn default() -> Self {
        Self {
            max_duration_s: 4.0 * 3600.0,
            min_duration_s: 1.0,
            min_camera_frames: 2.0,
            max_imu_samples: 1e8,
            max_camera_frames: 1e7,
            max_landmarks: 2e6,
            max_features: 2.5e8,
            max_image_side_px: 16384.0,
            max_image_bytes: 1e12,
            max_path_length_m: 1e5,
            max_orientation_knots: 2e7,
            max_landmark_poses: 1e6,
            max_world_objects: 1e4,
            max_memory_bytes: 8.0 * 1024.0 * 1024.0 * 1024.0,
            max_window_size: 1000.0,
            max_iterations: 1e5,
            max_montecarlo_runs: 1e5,
            max_montecarlo_s: 1e7,
        }
    }
}

impl SizeLimits {
    /// No upper limit (for big machines: `--allow-large`). The lower limits
    /// (a run of at least 1 s with 2 frames per camera) still apply: below
    /// them a run reports nothing meaningful, whatever the machine.
    pub fn unlimited() -> Self {
        let inf = f64::INFINITY;
        Self {
            max_duration_s: inf,
            max_imu_samples: inf,
            max_camera_frames: inf,
            max_landmarks: inf,
            max_features: inf,
            max_image_side_px: inf,
            max_image_bytes: inf,
            max_path_length_m: inf,
            max_orientation_knots: inf,
            max_landmark_poses: inf,
            max_world_objects: inf,
            max_memory_bytes: inf,
            max_window_size: inf,
            max_iterations: inf,
            max_montecarlo_runs: inf,
            max_montecarlo_s: inf,
            ..Self::default()
        }
    }
}

/// Length of one lap \[m\] from the waypoint chords (see the module docs).
fn lap_length_m(s: &Scenario) -> f64 {
    let w = &s.trajectory.waypoints;
    let n = w.len();
    let margin = 2.0 * 3.0 * s.trajectory.waypoint_sigma_m * 3f64.sqrt();
    (0..n)
        .map(|i| {
            let (a, b) = (w[i], w[(i + 1) % n]);
            let d2: f64 = (0..3).map(|k| (b[k] - a[k]).powi(2)).sum();
            d2.sqrt() + margin
        })
        .sum()
}

impl SizeEstimate {
    /// The estimate of `s` (whose values were validated).
    pub fn of(s: &Scenario) -> Self {
        let t = &s.trajectory;
        let lap_length_m = lap_length_m(s);
        let path_length_m = lap_length_m * f64::from(t.laps);
        // A rest start adds the rest and half its ramp (`sim::trajectory`).
        let rest_s = if t.rest_start_s > 0.0 {
            t.rest_start_s + 0.5 * sim::trajectory::REST_RAMP_S
        } else {
            0.0
        };
        let duration_s = path_length_m / t.speed_mps + rest_s;
        let frames: Vec<f64> = s
            .cameras
            .iter()
            .map(|c| (duration_s * c.rate_hz).floor() + 1.0)
            .collect();
        let camera_frames: f64 = frames.iter().sum();
        let features: f64 = s
            .cameras
            .iter()
            .zip(&frames)
            .map(|(c, f)| f * c.max_features as f64)
            .sum();
        let image_bytes: f64 = s
            .cameras
            .iter()
            .zip(&frames)
            .map(|(c, f)| f64::from(c.width) * f64::from(c.height) * f)
            .sum();
        let max_image_side_px = s
            .cameras
            .iter()
            .map(|c| f64::from(c.width.max(c.height)))
            .fold(0.0, f64::max);
        let w = &s.world;
        let storeys = if w.layout == sim::LayoutKind::Multifloor {
            w.floors as f64
        } else {
            1.0
        };
        let lap_s = lap_length_m / t.speed_mps;
        let e = &s.estimator;
        let keyframes = frames
            .first()
            .copied()
            .unwrap_or(0.0)
            .min(duration_s / e.keyframe_interval_s);
        let mut est = Self {
            lap_length_m,
            path_length_m,
            duration_s,
            imu_samples: (duration_s * s.imu.rate_hz).floor() + 1.0,
            camera_frames,
            min_camera_frames: frames.iter().copied().fold(f64::INFINITY, f64::min),
            landmarks: w.landmark_count as f64,
            features,
            image_bytes,
            max_image_side_px,
            orientation_knots: duration_s / t.orientation_knot_s + 5.0,
            landmark_poses: (lap_s.min(duration_s) / w.landmark_pose_interval_s).floor() + 1.0,
            collision_checks: path_length_m * COLLISION_CHECKS_PER_M + 1.0,
            world_objects: w.clutter_count as f64 * storeys + w.shapes.len() as f64,
            keyframes,
            memory_bytes: 0.0,
            montecarlo_s: s.montecarlo.runs as f64 * duration_s,
        };
        let dim = 15.0 + 6.0 * e.window_size as f64 + 6.0 * keyframes;
        est.memory_bytes = est.imu_samples * BYTES_PER_IMU_SAMPLE
            + est.features * BYTES_PER_FEATURE
            + est.camera_frames * BYTES_PER_FRAME
            + est.landmarks * BYTES_PER_LANDMARK
            + est.orientation_knots * BYTES_PER_KNOT
            + est.landmark_poses * BYTES_PER_POSE
            + dim * dim * 8.0;
        est
    }
}

/// One check: the field held responsible, the figure, its limit, and whether
/// the limit is an upper (true) or lower bound.
struct Check {
    field: String,
    what: &'static str,
    value: f64,
    limit: f64,
    upper: bool,
}

impl Check {
    fn failed(&self) -> bool {
        // NaN fails either way.
        let ok = if self.upper {
            self.value <= self.limit
        } else {
            self.value >= self.limit
        };
        !ok
    }
}

/// The field behind a too long lap: the waypoint perturbation when its
/// margin is most of the lap, else the waypoints.
fn lap_field(s: &Scenario, e: &SizeEstimate) -> &'static str {
    let n = s.trajectory.waypoints.len() as f64;
    let margin = n * 2.0 * 3.0 * s.trajectory.waypoint_sigma_m * 3f64.sqrt();
    if margin > 0.5 * e.lap_length_m {
        "trajectory.waypoint_sigma_m"
    } else {
        "trajectory.waypoints"
    }
}

/// The field most responsible for the run's length: the waypoints when one
/// lap alone is too long a path, the speed when one lap lasts too long (or the
/// run is too short), else `laps`.
fn duration_field(s: &Scenario, e: &SizeEstimate, l: &SizeLimits, too_long: bool) -> &'static str {
    let lap_s = e.lap_length_m / s.trajectory.speed_mps;
    if !too_long {
        "trajectory.speed_mps"
    } else if e.lap_length_m > l.max_path_length_m {
        lap_field(s, e)
    } else if lap_s > l.max_duration_s || s.trajectory.laps == 1 {
        "trajectory.speed_mps"
    } else {
        "trajectory.laps"
    }
}

/// The camera with the most (or fewest) of `key` and its index.
fn camera_by(s: &Scenario, key: impl Fn(&sim::CameraConfig) -> f64, most: bool) -> usize {
    let mut best = 0;
    for (i, c) in s.cameras.iter().enumerate() {
        let (v, b) = (key(c), key(&s.cameras[best]));
        if (most && v > b) || (!most && v < b) {
            best = i;
        }
    }
    best
}

/// An upper-bound check.
fn up(field: &str, what: &'static str, value: f64, limit: f64) -> Check {
    Check {
        field: field.to_string(),
        what,
        value,
        limit,
        upper: true,
    }
}

/// The checks of the run's length and its images, then [`stream_checks`].
fn checks(s: &Scenario, e: &SizeEstimate, l: &SizeLimits) -> Vec<Check> {
    let slowest = camera_by(s, |c| c.rate_hz, false);
    let widest = camera_by(s, |c| f64::from(c.width.max(c.height)), true);
    let side = if s.cameras[widest].width >= s.cameras[widest].height {
        "width"
    } else {
        "height"
    };
    let dur_long = duration_field(s, e, l, true);
    let mut v = vec![
        Check {
            field: duration_field(s, e, l, false).to_string(),
            what: "the run would last {v} s (at least {l} s needed)",
            value: e.duration_s,
            limit: l.min_duration_s,
            upper: false,
        },
        Check {
            field: format!("cameras[{slowest}].rate_hz"),
            what: "the camera would give {v} frames (at least {l} needed)",
            value: e.min_camera_frames,
            limit: l.min_camera_frames,
            upper: false,
        },
        up(
            &format!("cameras[{widest}].{side}"),
            "image side {v} px (limit {l} px)",
            e.max_image_side_px,
            l.max_image_side_px,
        ),
        up(
            dur_long,
            "the run would last {v} s (limit {l} s)",
            e.duration_s,
            l.max_duration_s,
        ),
        up(
            if e.lap_length_m <= l.max_path_length_m {
                "trajectory.laps"
            } else {
                lap_field(s, e)
            },
            "the path would be {v} m long (limit {l} m)",
            e.path_length_m,
            l.max_path_length_m,
        ),
        up(
            "imu.rate_hz",
            "{v} IMU samples (limit {l})",
            e.imu_samples,
            l.max_imu_samples,
        ),
    ];
    v.extend(stream_checks(s, e, l));
    v
}

/// The checks of the streams, the world and the estimator's settings.
fn stream_checks(s: &Scenario, e: &SizeEstimate, l: &SizeLimits) -> Vec<Check> {
    let fastest = camera_by(s, |c| c.rate_hz, true);
    let widest = camera_by(s, |c| f64::from(c.width.max(c.height)), true);
    let side = if s.cameras[widest].width >= s.cameras[widest].height {
        "width"
    } else {
        "height"
    };
    let most_features = camera_by(s, |c| c.max_features as f64, true);
    let e_cfg = &s.estimator;
    let tri = &e_cfg.triangulation;
    let (iter_field, iterations) = [
        (
            "estimator.triangulation.gauss_newton_iterations",
            tri.gauss_newton_iterations,
        ),
        (
            "estimator.triangulation.pixel_gauss_newton_iterations",
            tri.pixel_gauss_newton_iterations,
        ),
        (
            "estimator.loop_closure.ransac_iterations",
            e_cfg.loop_closure.ransac_iterations,
        ),
    ]
    .into_iter()
    // The largest; on a tie the first listed.
    .min_by_key(|&(_, n)| std::cmp::Reverse(n))
    .expect("three settings");
    let iterations = iterations as f64;
    vec![
        up(
            &format!("cameras[{fastest}].rate_hz"),
            "{v} camera frames (limit {l})",
            e.camera_frames,
            l.max_camera_frames,
        ),
        up(
            "world.landmark_count",
            "{v} landmarks (limit {l})",
            e.landmarks,
            l.max_landmarks,
        ),
        up(
            &format!("cameras[{most_features}].max_features"),
            "up to {v} features over the run (limit {l})",
            e.features,
            l.max_features,
        ),
        up(
            &format!("cameras[{widest}].{side}"),
            "{v} bytes of rendered images (limit {l})",
            e.image_bytes,
            l.max_image_bytes,
        ),
        up(
            "trajectory.orientation_knot_s",
            "{v} orientation knots (limit {l})",
            e.orientation_knots,
            l.max_orientation_knots,
        ),
        up(
            "world.landmark_pose_interval_s",
            "{v} poses to cast landmark rays from (limit {l})",
            e.landmark_poses,
            l.max_landmark_poses,
        ),
        up(
            if s.world.layout == sim::LayoutKind::Multifloor
                && s.world.floors as f64 > s.world.clutter_count as f64
            {
                "world.floors"
            } else {
                "world.clutter_count"
            },
            "{v} world objects (limit {l})",
            e.world_objects,
            l.max_world_objects,
        ),
        up(
            "estimator.window_size",
            "window of {v} clones (limit {l})",
            e_cfg.window_size as f64,
            l.max_window_size,
        ),
        up(
            iter_field,
            "{v} iterations (limit {l})",
            iterations,
            l.max_iterations,
        ),
        up(
            memory_field(s, e),
            "the run would hold about {v} bytes (limit {l} bytes)",
            e.memory_bytes,
            l.max_memory_bytes,
        ),
        up(
            "montecarlo.runs",
            "{v} Monte-Carlo runs (limit {l})",
            s.montecarlo.runs as f64,
            l.max_montecarlo_runs,
        ),
        up(
            "montecarlo.runs",
            "the Monte-Carlo runs would simulate {v} s (limit {l} s)",
            e.montecarlo_s,
            l.max_montecarlo_s,
        ),
    ]
}

/// The field behind the largest part of the memory estimate.
fn memory_field(s: &Scenario, e: &SizeEstimate) -> &'static str {
    let dim = 15.0 + 6.0 * s.estimator.window_size as f64 + 6.0 * e.keyframes;
    let parts = [
        (e.imu_samples * BYTES_PER_IMU_SAMPLE, "imu.rate_hz"),
        (e.features * BYTES_PER_FEATURE, "cameras[0].max_features"),
        (e.camera_frames * BYTES_PER_FRAME, "cameras[0].rate_hz"),
        (e.landmarks * BYTES_PER_LANDMARK, "world.landmark_count"),
        (
            e.orientation_knots * BYTES_PER_KNOT,
            "trajectory.orientation_knot_s",
        ),
        (dim * dim * 8.0, "estimator.keyframe_interval_s"),
    ];
    parts
        .iter()
        .fold((f64::NEG_INFINITY, "trajectory.laps"), |best, p| {
            if p.0 > best.0 { *p } else { best }
        })
        .1
}

/// `v` for an error message: integers as such, large or small values in
/// scientific notation.
fn show(v: f64) -> String {
    if v.is_finite() && v.abs() < 1e7 && (v.fract() == 0.0 || v.abs() >= 1e-3) {
        let r = (v * 1000.0).round() / 1000.0;
        format!("{r}")
    } else {
        format!("{v:.3e}")
    }
}

impl Scenario {
    /// Estimates what the scenario will cost (without simulating) and checks
    /// the estimate against `limits`; the error names the file and the field
    /// responsible. Assumes the values were validated (`Scenario::validate`).
    pub fn check_size(&self, limits: &SizeLimits) -> Result<SizeEstimate, ScenarioError> {
        let est = SizeEstimate::of(self);
        if let Some(c) = checks(self, &est, limits).into_iter().find(Check::failed) {
            return Err(ScenarioError::Invalid {
                path: self.source.clone(),
                field: c.field,
                message: {
                    let m = c
                        .what
                        .replace("{v}", &show(c.value))
                        .replace("{l}", &show(c.limit));
                    if c.upper {
                        format!("{m}; --allow-large lifts the limit")
                    } else {
                        m
                    }
                },
            });
        }
        Ok(est)
    }
}
