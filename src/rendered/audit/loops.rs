//! The loop-detection part of the audit: a stand-alone keyframe database queried every
//! frame as the estimator would, its detections scored by true view overlap, its
//! feature pairs by back-projection, and its recall on revisit frames.

use std::collections::HashMap;

use estimator::FeatureObservation;
use frontend::KeyframeDatabase;
use nalgebra::{Isometry3, Vector2, Vector3};
use render::{DepthImage, RenderedFrame};

use super::tracking::TrackPixels;
use super::{AuditReport, MIN_OVERLAP};
use crate::rendered::truth::{CornerTruth, MATCH_TOL_M, back_project, project_visible};
use crate::scenario::Scenario;

/// Spacing (px) of the keyframe surface sample, and its offset from the image corner.
const SAMPLE_STEP_PX: usize = 32;
const SAMPLE_OFFSET_PX: u32 = 8;

/// A revisit (for recall): an eligible keyframe within this distance (m)...
const REVISIT_DISTANCE_M: f64 = 4.0;
/// ...whose optical axis is within 60° of the frame's (cosine)...
const REVISIT_AXIS_COS: f64 = 0.5;
/// ...and that much of whose surface sample the frame sees.
const REVISIT_OVERLAP: f64 = 0.3;

/// Keyframe truth kept by the audit: pose, the world points under its described corners,
/// and a coarse surface sample for overlap tests.
struct KeyframeTruth {
    t_ns: i64,
    pose: Isometry3<f64>,
    corners: HashMap<(u64, u64), CornerTruth>,
    sample: Vec<Vector3<f64>>,
}

/// Fraction of the keyframe's surface sample visible in a frame (pose and depth).
fn overlap(
    cam: &render::CameraModel,
    pose: &Isometry3<f64>,
    depth: &DepthImage,
    kf: &KeyframeTruth,
) -> f64 {
    if kf.sample.is_empty() {
        return 0.0;
    }
    let seen = kf
        .sample
        .iter()
        .filter(|x| project_visible(cam, pose, depth, x).is_some())
        .count();
    seen as f64 / kf.sample.len() as f64
}

/// One frame as the loop audit sees it: IMU-clock time, camera 0's image, tracks and
/// render.
pub(super) struct LoopFrame<'a> {
    /// IMU-clock time (ns).
    pub t_imu: i64,
    /// Camera 0's image.
    pub image: &'a frontend::GrayImage,
    /// Camera 0's tracks.
    pub obs0: &'a [FeatureObservation],
    /// The same, by track id.
    pub pixels: &'a TrackPixels,
    /// The render (poses and depth).
    pub render: &'a RenderedFrame,
}

/// The database and the loop figures accumulated over the frames.
pub(super) struct LoopAudit {
    db: KeyframeDatabase,
    cam: render::CameraModel,
    keyframes: Vec<KeyframeTruth>,
    last_kf_t: Option<i64>,
    /// `estimator.keyframe_interval_s` (ns).
    kf_interval_ns: i64,
    /// `estimator.loop_closure.exclude_recent_s` (ns).
    exclude_ns: i64,
    loops_accepted: usize,
    loops_true: usize,
    pairs: usize,
    pairs_true: usize,
    pairs_on_edges: usize,
    revisit_frames: usize,
    revisit_detected: usize,
}

impl LoopAudit {
    /// Audits `db` (empty) with the scenario's keyframe interval and exclusion window.
    pub(super) fn new(db: KeyframeDatabase, cam: render::CameraModel, scenario: &Scenario) -> Self {
        Self {
            db,
            cam,
            keyframes: Vec::new(),
            last_kf_t: None,
            kf_interval_ns: (scenario.estimator.keyframe_interval_s * 1e9) as i64,
            exclude_ns: (scenario.estimator.loop_closure.exclude_recent_s * 1e9) as i64,
            loops_accepted: 0,
            loops_true: 0,
            pairs: 0,
            pairs_true: 0,
            pairs_on_edges: 0,
            revisit_frames: 0,
            revisit_detected: 0,
        }
    }

    /// Queries the database with the frame (before it may become a keyframe), scores
    /// the match, counts the frame for recall when `recall` and it is a revisit, and
    /// adds it as a keyframe when the interval has passed.
    pub(super) fn observe(&mut self, f: &LoopFrame, recall: bool) -> anyhow::Result<()> {
        let detected_true = self.query(f)?;
        if recall && self.is_revisit(f) {
            self.revisit_frames += 1;
            if detected_true {
                self.revisit_detected += 1;
            }
        }
        if self
            .last_kf_t
            .is_none_or(|t| f.t_imu - t >= self.kf_interval_ns)
        {
            self.add_keyframe(f)?;
        }
        Ok(())
    }

    /// Whether keyframe `k` is old enough to be a loop candidate at `t_imu`.
    fn eligible(keyframes: &[KeyframeTruth], exclude_ns: i64, t_imu: i64, k: usize) -> bool {
        keyframes
            .get(k)
            .is_some_and(|kf| t_imu - kf.t_ns >= exclude_ns)
    }

    /// The loop query; whether it accepted a truly overlapping keyframe.
    fn query(&mut self, f: &LoopFrame) -> anyhow::Result<bool> {
        let (keyframes, exclude_ns) = (&self.keyframes, self.exclude_ns);
        let ok = |k: usize| Self::eligible(keyframes, exclude_ns, f.t_imu, k);
        let Some(m) = self.db.query_image(f.t_imu, f.image, f.obs0, &ok)? else {
            return Ok(false);
        };
        self.loops_accepted += 1;
        let kf = &self.keyframes[m.keyframe];
        let (pose, depth) = (&f.render.world_from_camera[0], &f.render.depths[0]);
        let detected_true = overlap(&self.cam, pose, depth, kf) >= MIN_OVERLAP;
        if detected_true {
            self.loops_true += 1;
        }
        for (id, uv_kf) in &m.pairs {
            self.pairs += 1;
            let Some(uv_q) = f.pixels.get(id) else {
                continue;
            };
            let key = (uv_kf.x.to_bits(), uv_kf.y.to_bits());
            let xk = kf.corners.get(&key).copied().flatten();
            let xq = back_project(&self.cam, pose, depth, uv_q);
            match (xk, xq) {
                (Some((a, ea)), Some((b, eb))) => {
                    if (a - b).norm() <= MATCH_TOL_M {
                        self.pairs_true += 1;
                    } else if ea || eb {
                        self.pairs_on_edges += 1;
                    }
                }
                _ => self.pairs_on_edges += 1,
            }
        }
        Ok(detected_true)
    }

    /// Whether an eligible keyframe truly views what the frame views.
    fn is_revisit(&self, f: &LoopFrame) -> bool {
        let p = &f.render.world_from_camera[0];
        self.keyframes.iter().enumerate().any(|(k, kf)| {
            Self::eligible(&self.keyframes, self.exclude_ns, f.t_imu, k)
                && (kf.pose.translation.vector - p.translation.vector).norm() < REVISIT_DISTANCE_M
                && (kf.pose.rotation * Vector3::z()).dot(&(p.rotation * Vector3::z()))
                    > REVISIT_AXIS_COS
                && overlap(&self.cam, p, &f.render.depths[0], kf) >= REVISIT_OVERLAP
        })
    }

    /// Adds the frame as a keyframe, with the truth under its described corners and its
    /// surface sample.
    fn add_keyframe(&mut self, f: &LoopFrame) -> anyhow::Result<()> {
        let k = self.keyframes.len();
        self.db.add_keyframe_image(k, f.t_imu, f.image)?;
        let pose = f.render.world_from_camera[0];
        let depth = &f.render.depths[0];
        let corners = self
            .db
            .keyframe_features(k)
            .unwrap_or(&[])
            .iter()
            .map(|uv| {
                (
                    (uv.x.to_bits(), uv.y.to_bits()),
                    back_project(&self.cam, &pose, depth, uv),
                )
            })
            .collect();
        let mut sample = Vec::new();
        for v in (SAMPLE_OFFSET_PX..self.cam.height).step_by(SAMPLE_STEP_PX) {
            for u in (SAMPLE_OFFSET_PX..self.cam.width).step_by(SAMPLE_STEP_PX) {
                let uv = Vector2::new(u as f64, v as f64);
                if let Some((x, false)) = back_project(&self.cam, &pose, depth, &uv) {
                    sample.push(x);
                }
            }
        }
        self.keyframes.push(KeyframeTruth {
            t_ns: f.t_imu,
            pose,
            corners,
            sample,
        });
        self.last_kf_t = Some(f.t_imu);
        Ok(())
    }

    /// Writes the loop figures (and the query cost).
    pub(super) fn report(self, rep: &mut AuditReport) {
        rep.keyframes = self.keyframes.len();
        rep.loops_accepted = self.loops_accepted;
        rep.loops_true = self.loops_true;
        rep.pairs = self.pairs;
        rep.pairs_true = self.pairs_true;
        rep.pairs_on_edges = self.pairs_on_edges;
        rep.revisit_frames = self.revisit_frames;
        rep.revisit_detected = self.revisit_detected;
        let s = self.db.handle().stats();
        rep.query_ms = if s.queries > 0 {
            s.query_ms / s.queries as f64
        } else {
            0.0
        };
    }
}
