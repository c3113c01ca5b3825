//! Feature-track lengths of a camera stream: how long a landmark (or a front
//! end's track id) stays reported frame after frame.
//!
//! A track is a maximal run of consecutive frames of one camera in which the
//! same id is reported; its length is the number of frames. Tracks still
//! alive in the last frame count with the length they reached. This is the
//! statistic a KLT tracker is judged by (OpenVINS's simulator keeps a
//! visible feature, median about 28 frames at 20 Hz), and it makes the
//! simulator's feature-level camera and the rendered front end comparable.

use std::collections::HashMap;

use estimator::CameraFrame;
use serde::{Deserialize, Serialize};

/// Distribution of the track lengths of one camera \[frames\].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackLengths {
    /// Number of tracks.
    pub tracks: usize,
    /// Median length \[frames\].
    pub median: f64,
    /// 90th percentile \[frames\].
    pub p90: f64,
    /// Mean length \[frames\].
    pub mean: f64,
    /// Fraction of tracks one frame long.
    pub single_frame_fraction: f64,
}

impl TrackLengths {
    /// Track lengths of `camera` over `frames` (in time order); a frame
    /// without that camera's entry breaks every track.
    pub fn of_camera(frames: &[CameraFrame], camera: usize) -> Self {
        let mut counter = TrackCounter::new(camera);
        for f in frames {
            counter.push(f);
        }
        counter.finish()
    }

    /// The distribution of the given lengths.
    pub fn from_lengths(mut lengths: Vec<usize>) -> Self {
        if lengths.is_empty() {
            return Self::default();
        }
        lengths.sort_unstable();
        let n = lengths.len();
        let quantile = |q: f64| {
            // Linear interpolation between order statistics (type 7).
            let h = q * (n - 1) as f64;
            let lo = h.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            lengths[lo] as f64 + (h - lo as f64) * (lengths[hi] as f64 - lengths[lo] as f64)
        };
        Self {
            tracks: n,
            median: quantile(0.5),
            p90: quantile(0.9),
            mean: lengths.iter().sum::<usize>() as f64 / n as f64,
            single_frame_fraction: lengths.iter().filter(|l| **l == 1).count() as f64 / n as f64,
        }
    }
}

/// [`TrackLengths`] of a stream fed frame by frame (the rendered front end's
/// output is never held whole).
#[derive(Clone, Debug, Default)]
pub struct TrackCounter {
    camera: usize,
    alive: HashMap<u64, usize>,
    lengths: Vec<usize>,
}

impl TrackCounter {
    /// Counts the tracks of camera `camera`.
    pub fn new(camera: usize) -> Self {
        Self {
            camera,
            ..Self::default()
        }
    }

    /// The next frame in time order.
    pub fn push(&mut self, frame: &CameraFrame) {
        let obs = frame.cameras.get(self.camera).map_or(&[][..], |v| &v[..]);
        let mut next = HashMap::with_capacity(obs.len());
        for o in obs {
            let len = self.alive.get(&o.id).copied().unwrap_or(0) + 1;
            next.insert(o.id, len);
        }
        self.lengths.extend(
            self.alive
                .iter()
                .filter(|(id, _)| !next.contains_key(*id))
                .map(|(_, l)| *l),
        );
        self.alive = next;
    }

    /// The distribution, tracks still alive included.
    pub fn finish(mut self) -> TrackLengths {
        self.lengths.extend(self.alive.values().copied());
        TrackLengths::from_lengths(self.lengths)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use estimator::FeatureObservation;
    use nalgebra::Vector2;

    fn frame(ids: &[u64]) -> CameraFrame {
        CameraFrame {
            t_ns: 0,
            cameras: vec![
                ids.iter()
                    .map(|id| FeatureObservation {
                        id: *id,
                        uv: Vector2::zeros(),
                    })
                    .collect(),
            ],
        }
    }

    #[test]
    fn counts_maximal_runs() {
        // id 1: frames 0-2 (3) then 4 (1); id 2: frames 1-4 (4); id 3: frame 0 (1).
        let frames = [
            frame(&[1, 3]),
            frame(&[1, 2]),
            frame(&[1, 2]),
            frame(&[2]),
            frame(&[1, 2]),
        ];
        let t = TrackLengths::of_camera(&frames, 0);
        assert_eq!(t.tracks, 4);
        assert_eq!(t.mean, (3 + 1 + 4 + 1) as f64 / 4.0);
        assert_eq!(t.median, 2.0);
        assert_eq!(t.single_frame_fraction, 0.5);
        assert!((t.p90 - 3.7).abs() < 1e-12);
    }

    #[test]
    fn empty_stream_is_zero() {
        assert_eq!(TrackLengths::of_camera(&[], 0), TrackLengths::default());
    }
}
