//! Loop association (paper §IV-B.2): query the keyframe database with the
//! current image, attach at most one keyframe observation to each active
//! track, never the same keyframe pixel twice, and record what the update
//! later does with each attached observation ([`LoopObsOutcome`]).
//!
//! The attached observation joins its track's normal MSCKF update (see
//! [`crate::feature_update`]), where it passes a pixel gate against the point
//! triangulated from the window and the track's χ² test. Keyframes newer
//! than `loop_closure.exclude_recent_s` are not candidates (they are the
//! current trajectory, not a loop).

use std::collections::HashSet;

use crate::camera::CameraModel;
use crate::report::{EstimatorStats, LoopObsOutcome, LoopObsResult};
use crate::retrieval::{LoopMatch, LoopRetrieval};
use crate::tracks::{LoopObs, TrackStore};
use crate::types::FeatureObservation;
use crate::window::Window;

/// The keyframe database, the keyframe pixels already used and the outcomes
/// of this image's keyframe observations.
pub(crate) struct LoopAssociation {
    retrieval: Box<dyn LoopRetrieval + Send>,
    /// `(keyframe, u bits, v bits)` of every keyframe pixel attached so far.
    used: HashSet<(usize, u64, u64)>,
    /// The keyframe pixels taken in this image's query (kept between
    /// queries for its allocation only).
    taken: HashSet<(u64, u64)>,
    /// The last query's match (its pairs' allocation reused).
    matched: LoopMatch,
    outcomes: Vec<LoopObsOutcome>,
}

impl LoopAssociation {
    /// Association over the database `retrieval`.
    pub fn new(retrieval: Box<dyn LoopRetrieval + Send>) -> Self {
        Self {
            retrieval,
            used: HashSet::new(),
            taken: HashSet::new(),
            matched: LoopMatch::default(),
            outcomes: Vec::new(),
        }
    }

    /// Replace the database.
    pub fn set_retrieval(&mut self, retrieval: Box<dyn LoopRetrieval + Send>) {
        self.retrieval = retrieval;
    }

    /// Forget the used keyframe pixels (the filter restarted).
    pub fn forget_used(&mut self) {
        self.used.clear();
    }

    /// A clone became keyframe `k`: hand it to the database.
    pub fn on_keyframe(&mut self, k: usize, t_ns: i64, cam0_obs: &[FeatureObservation]) {
        self.retrieval.on_keyframe(k, t_ns, cam0_obs);
    }

    /// Query the database with image `seq` (IMU time `t_imu`) and attach the
    /// matched keyframe pixels to the tracks seen in it that have none yet.
    /// Returns the matched keyframe when at least one observation was attached.
    #[allow(clippy::too_many_arguments)]
    pub fn query_and_attach(
        &mut self,
        t_imu: i64,
        seq: u64,
        cam0_obs: &[FeatureObservation],
        exclude_recent_ns: i64,
        window: &Window,
        tracks: &mut TrackStore,
        cam0: &CameraModel,
        stats: &mut EstimatorStats,
    ) -> Option<usize> {
        let ok = |k: usize| {
            window
                .keyframe(k)
                .is_some_and(|kf| t_imu - kf.t_ns >= exclude_recent_ns)
        };
        let m = &mut self.matched;
        if !self.retrieval.query_into(t_imu, cam0_obs, &ok, m) {
            return None;
        }
        let m = &*m;
        if m.keyframe >= window.num_keyframes() || !ok(m.keyframe) {
            return None;
        }
        let mut attached = 0;
        let taken_this = &mut self.taken;
        taken_this.clear();
        for (id, uv) in &m.pairs {
            let key = (m.keyframe, uv.x.to_bits(), uv.y.to_bits());
            if self.used.contains(&key) || !taken_this.insert((key.1, key.2)) {
                continue;
            }
            let Some(tr) = tracks.get_mut(id) else {
                continue;
            };
            if tr.last_seq != seq || tr.loop_obs.is_some() {
                continue;
            }
            let Ok(xn) = cam0.undistort(uv) else {
                continue;
            };
            tr.loop_obs = Some(LoopObs {
                keyframe: m.keyframe,
                uv: *uv,
                xn,
            });
            self.used.insert(key);
            attached += 1;
        }
        if attached == 0 {
            return None;
        }
        stats.loop_closures_accepted += 1;
        stats.keyframe_obs_attached += attached;
        Some(m.keyframe)
    }

    /// Record track `track_id`'s keyframe observation as evaluated in this
    /// image's update ([`LoopObsResult::NotUsed`] until [`Self::set_result`]).
    /// Returns its slot.
    pub fn record(&mut self, track_id: u64, lo: &LoopObs) -> usize {
        self.outcomes.push(LoopObsOutcome {
            track_id,
            keyframe: lo.keyframe,
            keyframe_uv: [lo.uv.x, lo.uv.y],
            result: LoopObsResult::NotUsed,
        });
        self.outcomes.len() - 1
    }

    /// The outcome of the observation in `slot` (see [`Self::record`]).
    pub fn set_result(&mut self, slot: Option<usize>, result: LoopObsResult) {
        if let Some(i) = slot {
            self.outcomes[i].result = result;
        }
    }

    /// This image's outcomes (until [`Self::discard_outcomes`] empties the
    /// list for the next image).
    pub fn outcomes(&self) -> &[LoopObsOutcome] {
        &self.outcomes
    }

    /// Drop this image's outcomes (its update failed).
    pub fn discard_outcomes(&mut self) {
        self.outcomes.clear();
    }
}
