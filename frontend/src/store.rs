//! The state the tracker and the keyframe database share: recent camera-0 images by
//! IMU-clock time (a keyframe is created from a clone about a window old, so its image
//! must still be at hand), the log of accepted loop matches and the database counters.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

use nalgebra::Vector2;

use crate::image::GrayImage;

/// Largest difference between a requested time and a stored image's (ns).
pub const TIME_TOLERANCE_NS: i64 = 1_000_000;

/// One accepted loop match, as handed to the estimator (for audits against truth).
#[derive(Clone, Debug, PartialEq)]
pub struct LoopEvent {
    /// IMU-clock time of the query image (ns).
    pub t_ns: i64,
    /// Keyframe index.
    pub keyframe: usize,
    /// IMU-clock time of the keyframe image (ns).
    pub keyframe_t_ns: i64,
    /// Bag-of-words score of the keyframe.
    pub score: f32,
    /// Descriptor matches before the geometric check.
    pub matches: usize,
    /// `(track id, raw pixel in the query image, raw pixel in the keyframe image)`.
    pub pairs: Vec<(u64, Vector2<f64>, Vector2<f64>)>,
}

/// Keyframe-database counters.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct DatabaseStats {
    /// Keyframes added.
    pub keyframes: u64,
    /// Keyframes whose image was no longer (or never) available.
    pub keyframes_without_image: u64,
    /// Queries with at least one eligible keyframe.
    pub queries: u64,
    /// Candidates that went through the geometric check.
    pub candidates_verified: u64,
    /// Loop matches returned.
    pub accepted: u64,
    /// Total time adding keyframes (ms).
    pub keyframe_ms: f64,
    /// Total time of the queries (ms).
    pub query_ms: f64,
}

#[derive(Default)]
pub(crate) struct FrameStore {
    pub frames: VecDeque<(i64, Arc<GrayImage>)>,
    pub capacity: usize,
}

/// A described keyframe: index, IMU-clock time of its image and its corners (raw px).
#[derive(Clone, Debug, PartialEq)]
pub struct KeyframeRecord {
    /// Keyframe index (the estimator's).
    pub keyframe: usize,
    /// IMU-clock time of the keyframe image (ns).
    pub t_ns: i64,
    /// The described corners, raw pixels (what [`LoopEvent::pairs`] refer to).
    pub uv: Vec<Vector2<f64>>,
}

#[derive(Default)]
pub(crate) struct DbRecord {
    pub log: Vec<LoopEvent>,
    pub keyframes: Vec<KeyframeRecord>,
    pub stats: DatabaseStats,
}

/// Read access to a [`crate::KeyframeDatabase`]'s log and counters that stays valid after
/// the database moved into an estimator.
#[derive(Clone, Default)]
pub struct DatabaseHandle(pub(crate) Arc<Mutex<DbRecord>>);

impl DatabaseHandle {
    pub(crate) fn lock(&self) -> MutexGuard<'_, DbRecord> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The accepted loop matches so far.
    pub fn events(&self) -> Vec<LoopEvent> {
        self.lock().log.clone()
    }

    /// The accepted loop matches from the `n`-th on (for incremental audits).
    pub fn events_since(&self, n: usize) -> Vec<LoopEvent> {
        self.lock()
            .log
            .get(n..)
            .map(<[_]>::to_vec)
            .unwrap_or_default()
    }

    /// The keyframes described with an image, from the `n`-th on.
    pub fn keyframes_since(&self, n: usize) -> Vec<KeyframeRecord> {
        self.lock()
            .keyframes
            .get(n..)
            .map(<[_]>::to_vec)
            .unwrap_or_default()
    }

    /// The counters so far.
    pub fn stats(&self) -> DatabaseStats {
        self.lock().stats.clone()
    }
}

impl FrameStore {
    pub fn push(&mut self, t_ns: i64, image: Arc<GrayImage>) {
        self.frames.push_back((t_ns, image));
        while self.frames.len() > self.capacity.max(1) {
            self.frames.pop_front();
        }
    }

    pub fn image_at(&self, t_ns: i64) -> Option<Arc<GrayImage>> {
        self.frames
            .iter()
            .rev()
            .find(|(t, _)| (t - t_ns).abs() <= TIME_TOLERANCE_NS)
            .map(|(_, i)| Arc::clone(i))
    }
}

/// Handle to the shared store.
#[derive(Clone, Default)]
pub(crate) struct SharedStore(pub Arc<Mutex<FrameStore>>);

impl SharedStore {
    pub fn lock(&self) -> MutexGuard<'_, FrameStore> {
        // A panic while holding the lock leaves plain data behind; keep using it.
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}
