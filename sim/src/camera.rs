//! Feature-level camera: projection with lens distortion, landmark sampling
//! on the surfaces the cameras look at, and per-frame visibility (frustum,
//! range, occlusion), pixel noise and grid-bucketed selection.
//!
//! # Projection
//! A point `p_c = (x, y, z)` in the camera frame (z forward, x right, y down)
//! with `z > 0` has normalized coordinates `m = (x / z, y / z)`, distorted
//! coordinates `d = D(m)` and pixel `u = fx d_x + cx`, `v = fy d_y + cy`.
//!
//! * `radtan` (OpenCV `k1, k2, p1, p2`): `r² = m_x² + m_y²`,
//!   `d_x = m_x (1 + k1 r² + k2 r⁴) + 2 p1 m_x m_y + p2 (r² + 2 m_x²)`,
//!   `d_y = m_y (1 + k1 r² + k2 r⁴) + p1 (r² + 2 m_y²) + 2 p2 m_x m_y`.
//! * `equidistant` (OpenCV fisheye `k1..k4`): `r = |m|`, `theta = atan(r)`,
//!   `theta_d = theta (1 + k1 theta² + k2 theta⁴ + k3 theta⁶ + k4 theta⁸)`,
//!   `d = (theta_d / r) m` (`d = m` at `r = 0`).
//!
//! Distortion polynomials fold over at large radii; a point is only
//! projected when its normalized radius is below the first radius where the
//! radial map stops increasing ([`CameraModel::max_normalized_radius`]), so
//! no point from outside the field of view can wrap into the image.
//!
//! A pixel is inside the image when `0 <= u <= width - 1` and
//! `0 <= v <= height - 1` (pixel centres at integers, OpenCV convention).

use nalgebra::{Isometry3, Matrix2, Matrix3, Vector2, Vector3};
use rand::RngExt;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::camera_errors::{CorrelatedNoise, WRONG_ASSOCIATION_STREAM};
use crate::config::{CameraConfig, ConfigError, DistortionModel, FeatureTracks, splitmix64};
use crate::trajectory::Trajectory;
use crate::world::World;

/// Largest half field of view considered for equidistant lenses \[rad\]
/// (85 degrees: points must be in front of the camera).
pub const MAX_FISHEYE_THETA_RAD: f64 = 1.483_529_864_195_180_3;

/// Occlusion tolerance at the landmark end of the camera-landmark segment \[m\].
pub const OCCLUSION_MARGIN_M: f64 = 1e-3;

/// A 3D point feature on a world surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Landmark {
    /// Stable id (index of the landmark; the same across laps).
    pub id: u64,
    /// Position in the world \[m\].
    pub p_in_world: Vector3<f64>,
}

/// One observed feature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureMeasurement {
    /// Id of the observed landmark.
    pub landmark_id: u64,
    /// Raw (distorted, noisy) pixel coordinates \[px\].
    pub uv: Vector2<f64>,
}

/// All features of one camera at one time.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureFrame {
    /// Reported timestamp \[ns\] = true time + the camera's `time_offset_s`.
    pub t_ns: i64,
    /// Camera index.
    pub camera: usize,
    /// Features, sorted by landmark id.
    pub features: Vec<FeatureMeasurement>,
    /// Truth: the observations of `features` labelled with the wrong id
    /// (empty unless `errors.wrong_association_rate > 0`).
    pub wrong_associations: Vec<WrongAssociation>,
    /// Truth: the observations of `features` that lie on a moving object
    /// (`[[dynamic_objects]]`; empty without them), sorted by id.
    pub dynamic_observations: Vec<DynamicObservation>,
}

/// One observation of a point on a moving object (truth of a
/// [`FeatureFrame`], see [`crate::dynamic`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DynamicObservation {
    /// The reported landmark id (at least
    /// [`crate::dynamic::DYNAMIC_LANDMARK_ID_BASE`]).
    pub landmark_id: u64,
    /// The object (index into `[[dynamic_objects]]`).
    pub object: usize,
    /// Whether the object was moving at the frame's true time
    /// ([`crate::dynamic::DynamicBody::is_moving`]); a box at rest or a shut
    /// door is a static point at that instant.
    pub moving: bool,
}

/// Calibrated camera model built from a [`CameraConfig`].
#[derive(Debug, Clone)]
pub struct CameraModel {
    /// Image width \[px\].
    pub width: u32,
    /// Image height \[px\].
    pub height: u32,
    /// `[fx, fy, cx, cy]` \[px\].
    pub intrinsics: [f64; 4],
    /// Distortion model.
    pub model: DistortionModel,
    /// Distortion coefficients (zero-padded to 4).
    pub coefficients: [f64; 4],
    /// `imu_from_cam` (orthonormalized, see [`CameraConfig::imu_from_cam_isometry`]).
    pub imu_from_cam: Isometry3<f64>,
    max_r: f64,
    cone_r: f64,
}

impl CameraModel {
    /// Builds the model; `name` prefixes error fields (e.g. `cameras[0]`).
    pub fn new(cfg: &CameraConfig, name: &str) -> Result<Self, ConfigError> {
        cfg.validate(name)?;
        let mut coefficients = [0.0; 4];
        for (c, v) in coefficients.iter_mut().zip(&cfg.distortion.coefficients) {
            *c = *v;
        }
        let mut cam = Self {
            width: cfg.width,
            height: cfg.height,
            intrinsics: cfg.intrinsics,
            model: cfg.distortion.model,
            coefficients,
            imu_from_cam: cfg.imu_from_cam_isometry(),
            max_r: f64::INFINITY,
            cone_r: f64::INFINITY,
        };
        cam.max_r = cam.monotonic_radius();
        // Conservative cone around the optical axis containing the preimage
        // of the image border.
        let (w, h) = (cfg.width as f64 - 1.0, cfg.height as f64 - 1.0);
        let mut cone: f64 = 0.0;
        let steps = 64;
        for i in 0..=steps {
            let f = i as f64 / steps as f64;
            for uv in [
                Vector2::new(f * w, 0.0),
                Vector2::new(f * w, h),
                Vector2::new(0.0, f * h),
                Vector2::new(w, f * h),
            ] {
                match cam.unproject_normalized(&uv) {
                    Some(m) => cone = cone.max(m.norm()),
                    None => cone = f64::INFINITY,
                }
            }
        }
        cam.cone_r = (cone * 1.02).min(cam.max_r);
        if cam.cone_r.is_nan() || cam.cone_r <= 0.0 {
            return Err(ConfigError::new(
                format!("{name}.distortion.coefficients"),
                "the distortion leaves no valid field of view",
            ));
        }
        Ok(cam)
    }

    /// Largest normalized radius that is projected (the radial distortion
    /// map is strictly increasing below it; see the module docs).
    pub fn max_normalized_radius(&self) -> f64 {
        self.max_r
    }

    fn monotonic_radius(&self) -> f64 {
        let k = self.coefficients;
        match self.model {
            DistortionModel::None => 1e6,
            DistortionModel::Radtan => {
                // d/dr [r (1 + k1 r^2 + k2 r^4)] = 1 + 3 k1 r^2 + 5 k2 r^4
                let limit = 5.0;
                let mut r = 0.0;
                while r < limit {
                    let r2 = r * r;
                    if 1.0 + 3.0 * k[0] * r2 + 5.0 * k[1] * r2 * r2 <= 0.0 {
                        return r * 0.98;
                    }
                    r += 1e-3;
                }
                limit
            }
            DistortionModel::Equidistant => {
                let mut th: f64 = 0.0;
                while th < MAX_FISHEYE_THETA_RAD {
                    let t2 = th * th;
                    let d = 1.0
                        + 3.0 * k[0] * t2
                        + 5.0 * k[1] * t2 * t2
                        + 7.0 * k[2] * t2 * t2 * t2
                        + 9.0 * k[3] * t2 * t2 * t2 * t2;
                    if d <= 0.0 {
                        return (th * 0.98).tan();
                    }
                    th += 1e-3;
                }
                MAX_FISHEYE_THETA_RAD.tan()
            }
        }
    }

    /// Applies the distortion to normalized coordinates.
    pub fn distort(&self, m: &Vector2<f64>) -> Vector2<f64> {
        let k = self.coefficients;
        match self.model {
            DistortionModel::None => *m,
            DistortionModel::Radtan => {
                let (x, y) = (m.x, m.y);
                let r2 = x * x + y * y;
                let radial = 1.0 + k[0] * r2 + k[1] * r2 * r2;
                Vector2::new(
                    x * radial + 2.0 * k[2] * x * y + k[3] * (r2 + 2.0 * x * x),
                    y * radial + k[2] * (r2 + 2.0 * y * y) + 2.0 * k[3] * x * y,
                )
            }
            DistortionModel::Equidistant => {
                let r = m.norm();
                if r < 1e-12 {
                    return *m;
                }
                let th = r.atan();
                let t2 = th * th;
                let thd = th * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))));
                m * (thd / r)
            }
        }
    }

    /// Pixel of normalized coordinates `m` (no validity checks).
    pub fn pixel_of_normalized(&self, m: &Vector2<f64>) -> Vector2<f64> {
        let d = self.distort(m);
        let [fx, fy, cx, cy] = self.intrinsics;
        Vector2::new(fx * d.x + cx, fy * d.y + cy)
    }

    /// Projects a camera-frame point to pixels; `None` when it is behind the
    /// camera, outside the valid distortion radius, or outside the image.
    pub fn project(&self, p_in_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p_in_cam.z <= 0.0 {
            return None;
        }
        let m = Vector2::new(p_in_cam.x / p_in_cam.z, p_in_cam.y / p_in_cam.z);
        if m.norm() > self.max_r {
            return None;
        }
        let uv = self.pixel_of_normalized(&m);
        self.in_image(&uv).then_some(uv)
    }

    /// True when `uv` lies inside the image (see the module docs).
    pub fn in_image(&self, uv: &Vector2<f64>) -> bool {
        uv.x >= 0.0
            && uv.y >= 0.0
            && uv.x <= self.width as f64 - 1.0
            && uv.y <= self.height as f64 - 1.0
    }

    /// Inverts the distortion for a pixel (Newton iterations); `None` when
    /// it does not converge to 1e-10 px inside the valid radius.
    pub fn unproject_normalized(&self, uv: &Vector2<f64>) -> Option<Vector2<f64>> {
        let [fx, fy, cx, cy] = self.intrinsics;
        let target = Vector2::new((uv.x - cx) / fx, (uv.y - cy) / fy);
        let mut m = target;
        for _ in 0..50 {
            let f = self.distort(&m) - target;
            if f.norm() * fx.max(fy) < 1e-10 {
                return (m.norm() <= self.max_r).then_some(m);
            }
            let e = 1e-7;
            let jx = (self.distort(&(m + Vector2::new(e, 0.0)))
                - self.distort(&(m - Vector2::new(e, 0.0))))
                / (2.0 * e);
            let jy = (self.distort(&(m + Vector2::new(0.0, e)))
                - self.distort(&(m - Vector2::new(0.0, e))))
                / (2.0 * e);
            let j = Matrix2::from_columns(&[jx, jy]);
            let step = j.try_inverse()? * f;
            m -= step;
            if !m.x.is_finite() || m.norm() > 10.0 * self.max_r.min(1e3) {
                return None;
            }
        }
        None
    }
}

/// Landmark sampling: from poses every `pose_interval_s` along the first lap,
/// every camera casts rays through uniformly random pixels; the first
/// surface hit within `max_range_m` becomes a landmark. Poses are visited
/// round-robin until `count` landmarks exist (or 20 x `count` rays missed).
/// Ids are `0..count` in creation order.
pub fn sample_landmarks(
    world: &World,
    traj: &Trajectory,
    cams: &[(CameraModel, &CameraConfig)],
    count: usize,
    pose_interval_s: f64,
    seed: u64,
) -> (Vec<Landmark>, Vec<LandmarkSurface>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    let mut out = Vec::with_capacity(count);
    let mut surf = Vec::with_capacity(count);
    if count == 0 || cams.is_empty() {
        return (out, surf);
    }
    let lap = traj.lap_s().min(traj.duration_s());
    let k = ((lap / pose_interval_s).floor() as usize).max(1);
    let poses: Vec<_> = (0..k)
        .map(|i| traj.motion_state_at_s(i as f64 * pose_interval_s))
        .collect();
    let mut attempts = 0usize;
    let max_attempts = count.saturating_mul(20);
    'outer: while out.len() < count && attempts < max_attempts {
        for s in &poses {
            for (cam, cfg) in cams {
                attempts += 1;
                let uv = Vector2::new(
                    rng.random_range(0.0..=cam.width as f64 - 1.0),
                    rng.random_range(0.0..=cam.height as f64 - 1.0),
                );
                let Some(m) = cam.unproject_normalized(&uv) else {
                    continue;
                };
                let world_from_cam =
                    Isometry3::from_parts(s.p_imu_in_world.into(), s.rot_world_from_imu)
                        * cam.imu_from_cam;
                let dir = world_from_cam.rotation * Vector3::new(m.x, m.y, 1.0).normalize();
                let origin = world_from_cam.translation.vector;
                if let Some(hit) = world.ray_hit(&origin, &dir, cfg.max_range_m)
                    && hit.toi_m > cfg.min_depth_m
                {
                    out.push(Landmark {
                        id: out.len() as u64,
                        p_in_world: origin + dir * hit.toi_m,
                    });
                    surf.push(LandmarkSurface {
                        normal: hit.normal,
                        object: hit.object,
                    });
                    if out.len() == count {
                        break 'outer;
                    }
                }
            }
        }
    }
    (out, surf)
}

/// Where a landmark was sampled: outward surface normal and object index
/// (used for back-face culling and to skip the landmark's own convex object
/// in occlusion tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkSurface {
    /// Outward unit normal of the surface at the landmark, world frame.
    pub normal: Vector3<f64>,
    /// Index into [`World::objects`] of the object the landmark lies on.
    pub object: usize,
}

/// A visible candidate before selection.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    key: u64,
    index: usize,
    uv: Vector2<f64>,
}

/// One observation labelled with the wrong landmark id (truth of a
/// [`FeatureFrame`], see [`crate::camera_errors`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WrongAssociation {
    /// The id the observation is reported with (the tracked landmark).
    pub landmark_id: u64,
    /// The landmark whose pixel was actually reported.
    pub true_landmark_id: u64,
}

/// Per-camera frame simulator (holds the model and its noise stream).
#[derive(Debug, Clone)]
pub struct CameraSim<'a> {
    /// Camera index.
    pub index: usize,
    /// Model (the camera's true calibration).
    pub model: &'a CameraModel,
    /// Config (ranges, noise, feature cap; the true calibration and time offset).
    pub cfg: &'a CameraConfig,
    /// Frame period \[ns\] (validated from `cfg.rate_hz`).
    pub period_ns: i64,
}

/// The camera's pose at one instant, in the form the visibility tests use.
struct View {
    /// Camera centre in the world \[m\].
    c: Vector3<f64>,
    /// `R_cam_from_world`.
    r_cam_from_world: Matrix3<f64>,
    /// True time \[ns\] (where the moving objects are).
    t_ns: i64,
}

impl View {
    fn at(traj: &Trajectory, imu_from_cam: &Isometry3<f64>, t_ns: i64) -> Self {
        let s = traj.state_at(t_ns);
        let world_from_cam =
            Isometry3::from_parts(s.p_imu_in_world.into(), s.rot_world_from_imu) * imu_from_cam;
        Self {
            c: world_from_cam.translation.vector,
            r_cam_from_world: world_from_cam
                .rotation
                .inverse()
                .to_rotation_matrix()
                .into_inner(),
            t_ns,
        }
    }
}

/// What one frame's selection produced, before noise.
struct Selection {
    /// `(landmark index, noiseless uv)`, sorted by id.
    chosen: Vec<(usize, Vector2<f64>)>,
    /// Every projected candidate `(landmark index, uv)` (for wrong
    /// associations), or empty when they are not needed.
    candidates: Vec<(usize, Vector2<f64>)>,
}

impl CameraSim<'_> {
    /// Grid of `cols x rows` buckets for `max_features` (about 2 per bucket).
    fn grid(&self) -> (usize, usize) {
        let (w, h) = (self.model.width as f64, self.model.height as f64);
        let nb = (self.cfg.max_features / 2).max(1) as f64;
        let cols = ((nb * w / h).sqrt().round() as usize).max(1);
        let rows = ((nb / cols as f64).ceil() as usize).max(1);
        (cols, rows)
    }

    /// Every landmark in range, front-facing, inside the view cone and the
    /// image (occlusion not yet tested), bucketed on the grid; each bucket
    /// sorted so that `pop` yields ascending `splitmix64(id)`.
    fn bucketed_candidates(
        &self,
        view: &View,
        landmarks: &[Landmark],
        surfaces: &[LandmarkSurface],
    ) -> Vec<Vec<Candidate>> {
        let max_r2 = self.cfg.max_range_m * self.cfg.max_range_m;
        let cone2 = self.model.cone_r * self.model.cone_r;
        let min_z = self.cfg.min_depth_m;
        let (w, h) = (self.model.width as f64, self.model.height as f64);
        let (cols, rows) = self.grid();
        let mut buckets: Vec<Vec<Candidate>> = vec![Vec::new(); cols * rows];
        for (index, l) in landmarks.iter().enumerate() {
            let d = l.p_in_world - view.c;
            let d2 = d.norm_squared();
            if d2 > max_r2 || surfaces[index].normal.dot(&d) >= 0.0 {
                continue; // out of range or back-facing
            }
            let p = view.r_cam_from_world * d;
            if p.z < min_z || p.x * p.x + p.y * p.y > cone2 * p.z * p.z {
                continue;
            }
            let Some(uv) = self.model.project(&p) else {
                continue;
            };
            let bx = ((uv.x / w * cols as f64) as usize).min(cols - 1);
            let by = ((uv.y / h * rows as f64) as usize).min(rows - 1);
            buckets[by * cols + bx].push(Candidate {
                key: splitmix64(l.id),
                index,
                uv,
            });
        }
        for b in &mut buckets {
            b.sort_unstable_by_key(|c| std::cmp::Reverse(c.key));
        }
        buckets
    }

    /// Noiseless visible features at true time `t_ns`, after occlusion tests
    /// and grid-bucketed selection from scratch (no memory of earlier
    /// frames): `(landmark index, uv)` sorted by id.
    pub fn visible(
        &self,
        world: &World,
        traj: &Trajectory,
        landmarks: &[Landmark],
        surfaces: &[LandmarkSurface],
        t_ns: i64,
    ) -> Vec<(usize, Vector2<f64>)> {
        // With no earlier tracks the refill is the plain grid round-robin.
        self.visible_tracked(world, traj, landmarks, surfaces, t_ns, &Default::default())
    }

    /// Noiseless visible features at true time `t_ns` for a camera that
    /// keeps its tracks: every landmark of `tracked` (indices reported in the
    /// previous frame) that is still a visible, unoccluded candidate is kept;
    /// the free slots up to `max_features` are refilled on the grid, cells
    /// with the fewest features first (in round `r` a cell holding fewer
    /// than `r` features takes its next unoccluded candidate in per-id hash
    /// order). Sorted by id.
    #[allow(clippy::too_many_arguments)]
    pub fn visible_tracked(
        &self,
        world: &World,
        traj: &Trajectory,
        landmarks: &[Landmark],
        surfaces: &[LandmarkSurface],
        t_ns: i64,
        tracked: &std::collections::HashSet<usize>,
    ) -> Vec<(usize, Vector2<f64>)> {
        let view = View::at(traj, &self.model.imu_from_cam, t_ns);
        let (landmarks, surfaces) = landmarks_at(world, landmarks, surfaces, t_ns);
        let buckets = self.bucketed_candidates(&view, &landmarks, &surfaces);
        self.select_tracked(world, &view, &landmarks, &surfaces, buckets, tracked)
    }

    fn select_tracked(
        &self,
        world: &World,
        view: &View,
        landmarks: &[Landmark],
        surfaces: &[LandmarkSurface],
        mut buckets: Vec<Vec<Candidate>>,
        tracked: &std::collections::HashSet<usize>,
    ) -> Vec<(usize, Vector2<f64>)> {
        let max = self.cfg.max_features;
        let mut out = Vec::with_capacity(max);
        let mut occupancy = vec![0usize; buckets.len()];
        if !tracked.is_empty() {
            for (b, bucket) in buckets.iter_mut().enumerate() {
                bucket.retain(|cand| {
                    if !tracked.contains(&cand.index) {
                        return true;
                    }
                    if out.len() < max && clear_line(world, view, landmarks, surfaces, cand.index) {
                        out.push((cand.index, cand.uv));
                        occupancy[b] += 1;
                    }
                    false // kept or lost: not a new candidate either way
                });
            }
        }
        let mut round = 1usize;
        while out.len() < max {
            let mut any = false;
            for (b, bucket) in buckets.iter_mut().enumerate() {
                if occupancy[b] >= round {
                    any |= !bucket.is_empty();
                    continue;
                }
                while let Some(cand) = bucket.pop() {
                    if clear_line(world, view, landmarks, surfaces, cand.index) {
                        out.push((cand.index, cand.uv));
                        occupancy[b] += 1;
                        break;
                    }
                }
                any |= !bucket.is_empty();
                if out.len() == max {
                    break;
                }
            }
            if !any {
                break;
            }
            round += 1;
        }
        out.sort_unstable_by_key(|(i, _)| landmarks[*i].id);
        out
    }

    /// One frame's selection at true time `t_ns` (per the camera's
    /// `feature_tracks`), with the rolling-shutter pixels when the camera
    /// has a readout time, and the candidate list when wrong associations
    /// need it.
    #[allow(clippy::too_many_arguments)]
    fn select(
        &self,
        world: &World,
        traj: &Trajectory,
        landmarks: &[Landmark],
        surfaces: &[LandmarkSurface],
        t_ns: i64,
        tracked: &std::collections::HashSet<usize>,
        want_candidates: bool,
    ) -> Selection {
        let view = View::at(traj, &self.model.imu_from_cam, t_ns);
        let (landmarks, surfaces) = landmarks_at(world, landmarks, surfaces, t_ns);
        let (landmarks, surfaces) = (&landmarks[..], &surfaces[..]);
        let buckets = self.bucketed_candidates(&view, landmarks, surfaces);
        let mut candidates: Vec<(usize, Vector2<f64>)> = if want_candidates {
            buckets.iter().flatten().map(|c| (c.index, c.uv)).collect()
        } else {
            Vec::new()
        };
        let no_tracks = Default::default();
        let tracked = match self.cfg.feature_tracks {
            FeatureTracks::Persistent => tracked,
            FeatureTracks::PerFrame => &no_tracks,
        };
        let mut chosen = self.select_tracked(world, &view, landmarks, surfaces, buckets, tracked);
        let readout_s = self.cfg.errors.rolling_shutter_readout_s;
        if readout_s > 0.0 {
            let shutter = |(i, uv): (usize, Vector2<f64>)| {
                self.rolling_shutter_pixel(traj, &landmarks[i].p_in_world, t_ns, uv)
                    .map(|uv| (i, uv))
            };
            chosen = chosen.into_iter().filter_map(shutter).collect();
            candidates = candidates.into_iter().filter_map(shutter).collect();
        }
        Selection { chosen, candidates }
    }

    /// The pixel of `p_in_world` under the rolling shutter: projected from
    /// the pose at its own row's time `t_ns + v / (height − 1) · readout`,
    /// starting from the global-shutter pixel `uv` (fixed-point iteration
    /// on the row). `None` when it leaves the image or the view.
    pub fn rolling_shutter_pixel(
        &self,
        traj: &Trajectory,
        p_in_world: &Vector3<f64>,
        t_ns: i64,
        uv: Vector2<f64>,
    ) -> Option<Vector2<f64>> {
        let readout_ns = self.cfg.errors.rolling_shutter_readout_s * 1e9;
        let rows = (self.model.height as f64 - 1.0).max(1.0);
        let mut uv = uv;
        for _ in 0..8 {
            let t_row = t_ns + (uv.y / rows * readout_ns).round() as i64;
            let view = View::at(traj, &self.model.imu_from_cam, t_row);
            let next = self
                .model
                .project(&(view.r_cam_from_world * (p_in_world - view.c)))?;
            let moved = (next - uv).norm();
            uv = next;
            if moved < 1e-6 {
                break;
            }
        }
        Some(uv)
    }

    /// All frames of this camera over the trajectory (true times
    /// `0, period, ..` up to the duration), with pixel noise from `seed`.
    pub fn frames(
        &self,
        world: &World,
        traj: &Trajectory,
        landmarks: &[Landmark],
        surfaces: &[LandmarkSurface],
        seed: u64,
    ) -> Vec<FeatureFrame> {
        self.frames_with_draws(world, traj, landmarks, surfaces, &[seed])
            .swap_remove(0)
    }

    /// [`CameraSim::frames`] with one independent pixel-noise draw per seed
    /// over the same visible features: draw `i` uses its own streams seeded
    /// by `seeds[i]` (white noise, correlated noise, wrong associations), so
    /// draw 0 is exactly `frames(.., seeds[0])` and the others are
    /// independent measurements of the same points (what a second detector
    /// on the same image would report). Visibility is computed once.
    pub fn frames_with_draws(
        &self,
        world: &World,
        traj: &Trajectory,
        landmarks: &[Landmark],
        surfaces: &[LandmarkSurface],
        seeds: &[u64],
    ) -> Vec<Vec<FeatureFrame>> {
        let period = self.period_ns.max(1);
        let offset = self.cfg.time_offset_ns();
        let errors = &self.cfg.errors;
        let mut draws: Vec<Draw> = seeds
            .iter()
            .map(|s| Draw::new(errors, period as f64 * 1e-9, *s))
            .collect();
        let sigma = self.cfg.pixel_noise_px;
        let wrong_rate = errors.wrong_association_rate;
        let n = traj.duration_ns() / period + 1;
        let mut out: Vec<Vec<FeatureFrame>> = vec![Vec::with_capacity(n as usize); seeds.len()];
        let mut tracked = std::collections::HashSet::new();
        for k in 0..n {
            let t = k * period;
            let sel = self.select(
                world,
                traj,
                landmarks,
                surfaces,
                t,
                &tracked,
                wrong_rate > 0.0,
            );
            if self.cfg.feature_tracks == FeatureTracks::Persistent {
                tracked.clear();
                tracked.extend(sel.chosen.iter().map(|(i, _)| *i));
            }
            let id_of = |i: usize| landmark_id(landmarks, i);
            let ids: Vec<u64> = sel.chosen.iter().map(|(i, _)| id_of(*i)).collect();
            let dynamic_observations = dynamic_observations(world, landmarks.len(), &sel.chosen, t);
            for (draw, frames) in draws.iter_mut().zip(out.iter_mut()) {
                let correlated = draw.correlated.as_mut().map(|c| c.step(&ids));
                let mut wrong_associations = Vec::new();
                let features = sel
                    .chosen
                    .iter()
                    .enumerate()
                    .map(|(j, &(i, uv))| {
                        let mut uv = uv;
                        if wrong_rate > 0.0
                            && draw.wrong.random::<f64>() < wrong_rate
                            && let Some((other, other_uv)) = nearest_other(&sel.candidates, i, &uv)
                        {
                            uv = other_uv;
                            wrong_associations.push(WrongAssociation {
                                landmark_id: id_of(i),
                                true_landmark_id: id_of(other),
                            });
                        }
                        if sigma > 0.0 {
                            let nu: f64 = StandardNormal.sample(&mut draw.white);
                            let nv: f64 = StandardNormal.sample(&mut draw.white);
                            uv += Vector2::new(nu, nv) * sigma;
                        }
                        if let Some(c) = &correlated {
                            uv += c[j];
                        }
                        FeatureMeasurement {
                            landmark_id: id_of(i),
                            uv,
                        }
                    })
                    .collect();
                frames.push(FeatureFrame {
                    t_ns: t + offset,
                    camera: self.index,
                    features,
                    wrong_associations,
                    dynamic_observations: dynamic_observations.clone(),
                });
            }
        }
        out
    }
}

/// The random streams of one pixel-noise draw.
struct Draw {
    white: ChaCha8Rng,
    correlated: Option<CorrelatedNoise>,
    wrong: ChaCha8Rng,
}

impl Draw {
    fn new(errors: &crate::camera_errors::CameraErrorsConfig, period_s: f64, seed: u64) -> Self {
        let mut wrong = ChaCha8Rng::seed_from_u64(seed);
        wrong.set_stream(WRONG_ASSOCIATION_STREAM);
        Self {
            white: ChaCha8Rng::seed_from_u64(seed),
            correlated: CorrelatedNoise::new(errors, period_s, seed),
            wrong,
        }
    }
}

/// The candidate nearest to `uv` in the image other than landmark `index`.
fn nearest_other(
    candidates: &[(usize, Vector2<f64>)],
    index: usize,
    uv: &Vector2<f64>,
) -> Option<(usize, Vector2<f64>)> {
    candidates
        .iter()
        .filter(|(i, _)| *i != index)
        .min_by(|a, b| {
            (a.1 - uv)
                .norm_squared()
                .total_cmp(&(b.1 - uv).norm_squared())
        })
        .copied()
}

/// True when nothing blocks the line from the camera centre to landmark
/// `index` (its own convex object excepted): neither the world's solids
/// nor, at the view's time, the moving objects.
fn clear_line(
    world: &World,
    view: &View,
    landmarks: &[Landmark],
    surfaces: &[LandmarkSurface],
    index: usize,
) -> bool {
    let own = surfaces[index].object;
    let dynamic = world.dynamic();
    let own_body = dynamic.body_of_surface(own);
    let skip = (own_body.is_none() && world.is_convex(own)).then_some(own);
    let p = &landmarks[index].p_in_world;
    world.segment_is_clear_except(&view.c, p, OCCLUSION_MARGIN_M, skip)
        && (dynamic.is_empty()
            || dynamic.segment_is_clear(&view.c, p, OCCLUSION_MARGIN_M, view.t_ns, own_body))
}

/// The static landmarks with, when the world has moving objects, theirs
/// appended, posed at true time `t_ns` (index `landmarks.len() + k` is body
/// landmark `k`, id `DYNAMIC_LANDMARK_ID_BASE + k`).
fn landmarks_at<'l>(
    world: &World,
    landmarks: &'l [Landmark],
    surfaces: &'l [LandmarkSurface],
    t_ns: i64,
) -> (
    std::borrow::Cow<'l, [Landmark]>,
    std::borrow::Cow<'l, [LandmarkSurface]>,
) {
    use std::borrow::Cow;
    let dynamic = world.dynamic();
    if dynamic.is_empty() {
        return (Cow::Borrowed(landmarks), Cow::Borrowed(surfaces));
    }
    let posed = dynamic.posed_landmarks(t_ns);
    let mut l = landmarks.to_vec();
    let mut s = surfaces.to_vec();
    l.extend(posed.iter().map(|p| p.0));
    s.extend(posed.iter().map(|p| p.1));
    (Cow::Owned(l), Cow::Owned(s))
}

/// The id of landmark index `i` of [`landmarks_at`]'s list.
fn landmark_id(landmarks: &[Landmark], i: usize) -> u64 {
    match landmarks.get(i) {
        Some(l) => l.id,
        None => crate::dynamic::DYNAMIC_LANDMARK_ID_BASE + (i - landmarks.len()) as u64,
    }
}

/// The truth labels of the chosen features that lie on moving objects.
fn dynamic_observations(
    world: &World,
    static_count: usize,
    chosen: &[(usize, Vector2<f64>)],
    t_ns: i64,
) -> Vec<DynamicObservation> {
    let dynamic = world.dynamic();
    if dynamic.is_empty() {
        return Vec::new();
    }
    let moving: Vec<bool> = dynamic.bodies().iter().map(|b| b.is_moving(t_ns)).collect();
    chosen
        .iter()
        .filter(|(i, _)| *i >= static_count)
        .map(|(i, _)| {
            let l = &dynamic.landmarks()[i - static_count];
            DynamicObservation {
                landmark_id: l.id,
                object: l.body,
                moving: moving[l.body],
            }
        })
        .collect()
}
