//! Loop-closure feature pairs against truth, joined with the update's outcomes: a
//! `LoopJudge` per keyframe database scores every pair the database hands over
//! (keyframe corners and query pixels back-projected through the rendered depth of
//! their frames, kept in a `TruthRing`), and [`LoopTruthReport`] says what the
//! estimator's update did with the true and the false ones
//! (`Estimator::loop_outcomes`: used, pixel gate, χ², not used).

use std::collections::{HashMap, VecDeque};
use std::fmt;

use estimator::LoopObsResult;
use frontend::{DatabaseHandle, KeyframeRecord, LoopEvent};
use nalgebra::Isometry3;
use render::DepthImage;
use serde::Serialize;

use super::percentile;
use super::truth::{CornerTruth, MATCH_TOL_M, back_project, project};
use crate::runner::EstimatorTrace;

/// Recent frames' camera-0 pose and depth by IMU-clock time (keyframes are promoted
/// from clones about a window old, so their frame must still be at hand).
pub(super) struct TruthRing {
    frames: VecDeque<(i64, Isometry3<f64>, Option<DepthImage>)>,
    capacity: usize,
}

impl TruthRing {
    /// A ring of the last `capacity` frames (at least one).
    pub(super) fn new(capacity: usize) -> Self {
        Self {
            frames: Default::default(),
            capacity: capacity.max(1),
        }
    }

    /// Keeps the frame at IMU-clock time `t_ns`, dropping the oldest beyond capacity.
    pub(super) fn push(&mut self, t_ns: i64, pose: Isometry3<f64>, depth: Option<DepthImage>) {
        self.frames.push_back((t_ns, pose, depth));
        while self.frames.len() > self.capacity {
            self.frames.pop_front();
        }
    }

    /// The pose and depth of the frame at `t_ns` (within the front end's tolerance).
    fn at(&self, t_ns: i64) -> Option<(&Isometry3<f64>, &DepthImage)> {
        self.frames
            .iter()
            .rev()
            .find(|(t, _, _)| (t - t_ns).abs() <= frontend::TIME_TOLERANCE_NS)
            .and_then(|(_, p, d)| d.as_ref().map(|d| (p, d)))
    }
}

/// Truth of one loop-closure feature pair.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum PairTruth {
    /// Both pixels back-project to the same 3D point within [`MATCH_TOL_M`].
    True,
    /// They do not (neither on a depth edge).
    False,
    /// Undecidable: a pixel on a depth edge or off any surface, or the keyframe's frame
    /// was not at hand.
    Unknown,
}

impl PairTruth {
    /// Row of [`LoopTruthReport::pairs`].
    fn row(self) -> usize {
        match self {
            PairTruth::True => 0,
            PairTruth::False => 1,
            PairTruth::Unknown => 2,
        }
    }
}

/// `(track id, keyframe, keyframe pixel x bits, y bits)`.
type PairKey = (u64, usize, u64, u64);

/// Follows one keyframe database: keyframe corners and accepted pairs against truth.
#[derive(Default)]
pub(super) struct LoopJudge {
    keyframes_seen: usize,
    events_seen: usize,
    corners: HashMap<(usize, u64, u64), CornerTruth>,
    keyframe_poses: HashMap<usize, Isometry3<f64>>,
    /// `(track id, keyframe, keyframe uv bits)` → truth, and the distance (px) of the
    /// keyframe pixel from the true projection of the query pixel's 3D point into the
    /// keyframe (the error the filter actually sees).
    pairs: HashMap<PairKey, (PairTruth, Option<f64>)>,
    /// Per accepted loop match: (pairs known true, pairs known false).
    events: Vec<(usize, usize)>,
}

impl LoopJudge {
    /// Scores what the database `h` recorded since the last call: its new keyframes'
    /// corners, then its new loop matches' pairs.
    pub(super) fn observe(
        &mut self,
        h: &DatabaseHandle,
        cam: &render::CameraModel,
        ring: &TruthRing,
    ) {
        for k in h.keyframes_since(self.keyframes_seen) {
            self.keyframes_seen += 1;
            self.observe_keyframe(&k, cam, ring);
        }
        for e in h.events_since(self.events_seen) {
            self.events_seen += 1;
            self.observe_event(&e, cam, ring);
        }
    }

    /// The keyframe's pose and the world points under its described corners.
    fn observe_keyframe(
        &mut self,
        k: &KeyframeRecord,
        cam: &render::CameraModel,
        ring: &TruthRing,
    ) {
        let at = ring.at(k.t_ns);
        if let Some((pose, _)) = at {
            self.keyframe_poses.insert(k.keyframe, *pose);
        }
        for uv in &k.uv {
            let truth = at.and_then(|(pose, depth)| back_project(cam, pose, depth, uv));
            self.corners
                .insert((k.keyframe, uv.x.to_bits(), uv.y.to_bits()), truth);
        }
    }

    /// Every pair of an accepted loop match against truth, and the match's tally.
    fn observe_event(&mut self, e: &LoopEvent, cam: &render::CameraModel, ring: &TruthRing) {
        let at = ring.at(e.t_ns);
        let (mut n_true, mut n_false) = (0, 0);
        for (id, uv_q, uv_kf) in &e.pairs {
            let key = (e.keyframe, uv_kf.x.to_bits(), uv_kf.y.to_bits());
            let xk = self.corners.get(&key).copied().flatten();
            let xq = at.and_then(|(pose, depth)| back_project(cam, pose, depth, uv_q));
            let truth = match (xk, xq) {
                (Some((a, _)), Some((b, _))) if (a - b).norm() <= MATCH_TOL_M => PairTruth::True,
                (Some((_, false)), Some((_, false))) => PairTruth::False,
                _ => PairTruth::Unknown,
            };
            n_true += usize::from(truth == PairTruth::True);
            n_false += usize::from(truth == PairTruth::False);
            let err_px = match (xq, self.keyframe_poses.get(&e.keyframe)) {
                (Some((x, _)), Some(pose)) => project(cam, pose, &x).map(|q| (q - uv_kf).norm()),
                _ => None,
            };
            self.pairs
                .insert((*id, key.0, key.1, key.2), (truth, err_px));
        }
        self.events.push((n_true, n_false));
    }

    /// The pairs against truth joined with the outcomes in `trace`.
    pub(super) fn report(&self, trace: &EstimatorTrace) -> LoopTruthReport {
        let mut rep = LoopTruthReport {
            estimator: trace.id.clone(),
            loops_accepted: self.events.len(),
            loops_false: self.events.iter().filter(|(t, f)| f > t).count(),
            ..Default::default()
        };
        for (truth, _) in self.pairs.values() {
            rep.pairs[truth.row()][0] += 1;
        }
        let mut used_false_px = Vec::new();
        for (_, o) in &trace.loop_outcomes {
            let key = (
                o.track_id,
                o.keyframe,
                o.keyframe_uv[0].to_bits(),
                o.keyframe_uv[1].to_bits(),
            );
            let (truth, err_px) = self
                .pairs
                .get(&key)
                .copied()
                .unwrap_or((PairTruth::Unknown, None));
            if truth == PairTruth::False
                && o.result == LoopObsResult::Used
                && let Some(e) = err_px
            {
                used_false_px.push(e);
            }
            let col = match o.result {
                LoopObsResult::Used => 1,
                LoopObsResult::PixelGate => 2,
                LoopObsResult::Chi2 => 3,
                LoopObsResult::NotUsed => 4,
            };
            rep.pairs[truth.row()][col] += 1;
        }
        rep.used_false_over_3px = used_false_px.iter().filter(|&&e| e > 3.0).count();
        rep.used_false_median_px = percentile(&mut used_false_px, 0.5);
        rep.used_false_max_px = used_false_px.iter().copied().fold(f64::NAN, f64::max);
        rep
    }
}

/// Loop-closure feature pairs against truth and what one estimator did with them.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LoopTruthReport {
    /// Estimator id.
    pub estimator: String,
    /// Loop matches the database handed to the estimator.
    pub loops_accepted: usize,
    /// Of them, matches with more pairs known false than known true.
    pub loops_false: usize,
    /// Rows: pairs known true, known false, unknown (a pixel on a depth edge). Columns:
    /// handed over, then of the keyframe observations the update evaluated: used,
    /// dropped by the pixel gate, rejected with their track by χ², not used otherwise.
    /// Pairs handed over but never evaluated were not attached (the track already had a
    /// keyframe observation, or the keyframe feature was taken) or ended unused.
    pub pairs: [[usize; 5]; 3],
    /// Known-false keyframe observations the update used: median and largest distance
    /// (px) of the keyframe pixel from the true projection of the track's 3D point
    /// (what the filter actually sees; a false 3D match can be a near-exact pixel when
    /// the two points lie on nearly the same keyframe ray).
    pub used_false_median_px: f64,
    /// Largest of the same.
    pub used_false_max_px: f64,
    /// How many of them were more than 3 px off (3 σ of the 1 px pixel noise).
    pub used_false_over_3px: usize,
}

impl LoopTruthReport {
    /// Fraction of the evaluated known-false keyframe observations that the update used.
    pub fn false_used_fraction(&self) -> f64 {
        let f = &self.pairs[1];
        let evaluated = f[1] + f[2] + f[3] + f[4];
        if evaluated == 0 {
            0.0
        } else {
            f[1] as f64 / evaluated as f64
        }
    }
}

impl fmt::Display for LoopTruthReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{}: {} loop matches accepted, {} false (more false than true pairs)",
            self.estimator, self.loops_accepted, self.loops_false
        )?;
        writeln!(
            f,
            "  pairs          handed over      used  pixel gate       chi2  not used"
        )?;
        for (name, r) in ["true", "false", "unknown"].iter().zip(&self.pairs) {
            writeln!(
                f,
                "  {name:<8} {:>17} {:>9} {:>11} {:>10} {:>9}",
                r[0], r[1], r[2], r[3], r[4]
            )?;
        }
        write!(
            f,
            "  false keyframe observations used: {:.1} % of those evaluated; their keyframe pixel vs the true projection: median {:.2} px, max {:.2} px, {} over 3 px",
            100.0 * self.false_used_fraction(),
            self.used_false_median_px,
            self.used_false_max_px,
            self.used_false_over_3px
        )
    }
}
