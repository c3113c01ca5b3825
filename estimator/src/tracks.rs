//! Feature-track bookkeeping: the store of the tracks seen in the window,
//! which tracks an image's update uses, and the clean-up after it.
//!
//! A track is the list of a feature id's observations, one per camera per
//! clone (by the clone's sequence number, so marginalizing a clone never
//! renumbers them), plus at most one keyframe (loop-closure) observation
//! attached by [`crate::loop_closure`].
//!
//! **Selection** (MSCKF): a track enters the update when it was not seen in
//! the current image (it ended) or when its first observation is on the
//! clone that leaves the window after this image; the longest tracks first,
//! ties by id, at most `max_features_per_update`. Used tracks are removed
//! afterwards, and so are tracks not seen in the current image (their
//! information is spent or lost).

use std::collections::{HashMap, HashSet};

use nalgebra::Vector2;

use crate::camera::CameraModel;
use crate::report::SkipCounts;
use crate::types::{CameraFrame, FeatureObservation};

/// One observation of a track.
#[derive(Clone, Copy, Debug)]
pub(crate) struct TrackObs {
    /// Sequence number of the clone (image) it was made in.
    pub clone_seq: u64,
    /// Camera index.
    pub cam: usize,
    /// Raw pixel.
    pub uv: Vector2<f64>,
    /// Undistorted normalized image point.
    pub xn: Vector2<f64>,
}

/// A keyframe observation attached to a track by a loop closure.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LoopObs {
    /// Keyframe index.
    pub keyframe: usize,
    /// Raw pixel in the keyframe's camera-0 image.
    pub uv: Vector2<f64>,
    /// Undistorted normalized point.
    pub xn: Vector2<f64>,
}

/// A feature track.
#[derive(Clone, Debug, Default)]
pub(crate) struct Track {
    /// Observations in the window, oldest first.
    pub obs: Vec<TrackObs>,
    /// At most one keyframe observation.
    pub loop_obs: Option<LoopObs>,
    /// Sequence number of the last image that saw it.
    pub last_seq: u64,
}

/// The tracks of the window, by feature id.
#[derive(Default)]
pub(crate) struct TrackStore {
    tracks: HashMap<u64, Track>,
    /// Observation buffers of removed tracks, reused by new ones (so a
    /// steady stream of tracks allocates nothing).
    spare: Vec<Vec<TrackObs>>,
    /// Scratch of [`TrackStore::add_frame`]'s duplicate check.
    seen: HashSet<u64>,
    dup: HashSet<u64>,
}

impl TrackStore {
    /// Drop every track.
    pub fn clear(&mut self) {
        self.tracks.clear();
    }

    /// The track of feature `id`.
    pub fn get(&self, id: &u64) -> Option<&Track> {
        self.tracks.get(id)
    }

    /// The track of feature `id`, mutable.
    pub fn get_mut(&mut self, id: &u64) -> Option<&mut Track> {
        self.tracks.get_mut(id)
    }

    /// Add image `seq`'s observations. Ids repeated within one camera's list
    /// and pixels that do not undistort are dropped (counted in `skipped`).
    /// The camera-0 observations that were kept are written into `cam0_obs`
    /// (cleared first, its allocation reused).
    pub fn add_frame(
        &mut self,
        frame: &CameraFrame,
        seq: u64,
        cameras: &[CameraModel],
        skipped: &mut SkipCounts,
        cam0_obs: &mut Vec<FeatureObservation>,
    ) {
        cam0_obs.clear();
        cam0_obs.reserve(frame.cameras.first().map_or(0, Vec::len));
        for (ci, obs) in frame.cameras.iter().enumerate() {
            self.seen.clear();
            self.dup.clear();
            for o in obs {
                if !self.seen.insert(o.id) {
                    self.dup.insert(o.id);
                }
            }
            for o in obs {
                if self.dup.contains(&o.id) {
                    skipped.duplicate_feature_ids += 1;
                    continue;
                }
                let Ok(xn) = cameras[ci].undistort(&o.uv) else {
                    skipped.invalid_observations += 1;
                    continue;
                };
                let spare = &mut self.spare;
                let tr = self.tracks.entry(o.id).or_insert_with(|| Track {
                    obs: spare.pop().unwrap_or_default(),
                    ..Track::default()
                });
                tr.obs.push(TrackObs {
                    clone_seq: seq,
                    cam: ci,
                    uv: o.uv,
                    xn,
                });
                tr.last_seq = seq;
                if ci == 0 {
                    cam0_obs.push(*o);
                }
            }
        }
    }

    /// The tracks image `seq`'s update uses (see the module docs); `leaving`
    /// is the sequence number of the clone that leaves the window after it.
    /// Written into `selected` (cleared first, its allocation reused).
    pub fn select(&self, seq: u64, leaving: Option<u64>, max: usize, selected: &mut Vec<u64>) {
        selected.clear();
        selected.extend(
            self.tracks
                .iter()
                .filter(|(_, t)| {
                    t.last_seq != seq
                        || leaving
                            .is_some_and(|s0| t.obs.first().is_some_and(|o| o.clone_seq == s0))
                })
                .map(|(id, _)| *id),
        );
        selected.sort_unstable_by_key(|id| (std::cmp::Reverse(self.tracks[id].obs.len()), *id));
        selected.truncate(max);
    }

    /// Remove the used tracks and those not seen in image `seq`.
    pub fn cleanup(&mut self, used: &[u64], seq: u64) {
        for id in used {
            if let Some(t) = self.tracks.remove(id) {
                Self::recycle(&mut self.spare, t);
            }
        }
        for (_, t) in self.tracks.extract_if(|_, t| t.last_seq != seq) {
            Self::recycle(&mut self.spare, t);
        }
    }

    /// Keep a removed track's observation buffer for a new track.
    fn recycle(spare: &mut Vec<Vec<TrackObs>>, mut t: Track) {
        t.obs.clear();
        spare.push(t.obs);
    }

    /// The clone `seq` left the window: drop its observations, and tracks
    /// left without any.
    pub fn forget_clone(&mut self, seq: u64) {
        for t in self.tracks.values_mut() {
            t.obs.retain(|o| o.clone_seq != seq);
        }
        for (_, t) in self.tracks.extract_if(|_, t| t.obs.is_empty()) {
            Self::recycle(&mut self.spare, t);
        }
    }
}
