//! What the estimators did with the observations of moving objects
//! (`[[dynamic_objects]]`, issue #15), scored against the simulator's truth
//! labels ([`sim::DynamicObservation`]).
//!
//! Every observation the estimator is fed is counted in one of three
//! classes: on a **moving** object at that instant, on an object **at rest**
//! (a box that has stopped, a shut door), or on the static **world**. When
//! the update evaluates a track with `n` observations
//! ([`estimator::Estimator::track_outcomes`]), those are the track's last
//! `n` observations (earlier ones left the window unused), and they count as
//! *used* when the track passed the χ² gate, *rejected* when it failed it.
//! Observations never evaluated (tracks too short, out of the window) are
//! neither. The headline is `moving_used_pct`: the share of moving-object
//! observations that reached an update, which a filter that rejects moving
//! points keeps low.

use std::collections::{HashMap, VecDeque};

use estimator::{CameraFrame, TrackOutcome, TrackResult};
use serde::{Deserialize, Serialize};

/// Observation counts per class (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClassCounts {
    /// Observations fed to the estimator.
    pub fed: usize,
    /// Of those, in tracks the update used.
    pub used: usize,
    /// Of those, in tracks the χ² gate rejected.
    pub rejected: usize,
}

impl ClassCounts {
    /// `used` as a percentage of `fed` (NaN when nothing was fed).
    pub fn used_pct(&self) -> f64 {
        100.0 * self.used as f64 / self.fed as f64
    }

    /// `rejected` as a percentage of `fed`.
    pub fn rejected_pct(&self) -> f64 {
        100.0 * self.rejected as f64 / self.fed as f64
    }
}

/// One estimator's use of the moving objects' observations over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MovingObjectUse {
    /// Points on objects moving at that instant.
    pub moving: ClassCounts,
    /// Points on objects at rest at that instant.
    pub resting: ClassCounts,
    /// Points of the static world.
    pub world: ClassCounts,
}

/// What an observation is of (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObservationClass {
    /// A point on an object moving at that instant.
    Moving,
    /// A point on an object at rest at that instant.
    Resting,
    /// A point of the static world.
    World,
}

/// The class of a feature-level observation: object landmarks by their
/// truth label (`labels` of its instant, sorted by id), the rest world.
pub fn feature_class(id: u64, labels: &[sim::DynamicObservation]) -> ObservationClass {
    if id < sim::dynamic::DYNAMIC_LANDMARK_ID_BASE {
        return ObservationClass::World;
    }
    match labels.binary_search_by_key(&id, |l| l.landmark_id) {
        Ok(k) if labels[k].moving => ObservationClass::Moving,
        _ => ObservationClass::Resting,
    }
}

/// The running tally of one estimator.
#[derive(Debug, Default)]
pub struct MovingObjectTally {
    counts: MovingObjectUse,
    /// Per track id, the class of each of its observations not yet
    /// evaluated, oldest first.
    history: HashMap<u64, VecDeque<ObservationClass>>,
}

impl MovingObjectTally {
    fn class_mut(&mut self, c: ObservationClass) -> &mut ClassCounts {
        match c {
            ObservationClass::Moving => &mut self.counts.moving,
            ObservationClass::Resting => &mut self.counts.resting,
            ObservationClass::World => &mut self.counts.world,
        }
    }

    /// Counts the observations of `frame` (`class_of` classes them by track
    /// id) and the outcome of the update that followed.
    pub fn record(
        &mut self,
        frame: &CameraFrame,
        class_of: &dyn Fn(u64) -> ObservationClass,
        outcomes: &[TrackOutcome],
    ) {
        for obs in frame.cameras.iter().flatten() {
            let class = class_of(obs.id);
            self.class_mut(class).fed += 1;
            self.history.entry(obs.id).or_default().push_back(class);
        }
        for o in outcomes {
            let Some(h) = self.history.remove(&o.track_id) else {
                continue;
            };
            for class in h.iter().rev().take(o.observations) {
                let c = self.class_mut(*class);
                match o.result {
                    TrackResult::Used => c.used += 1,
                    TrackResult::Chi2 => c.rejected += 1,
                    TrackResult::NotUsed => {}
                }
            }
        }
        // The estimator drops every track this frame did not see, after its
        // update: their observations can never be evaluated.
        let seen: std::collections::HashSet<u64> =
            frame.cameras.iter().flatten().map(|o| o.id).collect();
        self.history.retain(|id, _| seen.contains(id));
    }

    /// The counts so far.
    pub fn finish(&self) -> MovingObjectUse {
        self.counts
    }
}

/// The counts of several runs added up (`None` when there are none).
pub fn sum<'a>(runs: impl Iterator<Item = &'a MovingObjectUse>) -> Option<MovingObjectUse> {
    let add = |a: &mut ClassCounts, b: &ClassCounts| {
        a.fed += b.fed;
        a.used += b.used;
        a.rejected += b.rejected;
    };
    runs.fold(None, |acc, r| {
        let mut t = acc.unwrap_or_default();
        add(&mut t.moving, &r.moving);
        add(&mut t.resting, &r.resting);
        add(&mut t.world, &r.world);
        Some(t)
    })
}

/// The truth labels of every frame of a simulation, by reported frame time
/// (all cameras of an instant merged, sorted by id); empty without moving
/// objects.
pub fn labels_by_time(frames: &[sim::FeatureFrame]) -> HashMap<i64, Vec<sim::DynamicObservation>> {
    let mut out: HashMap<i64, Vec<sim::DynamicObservation>> = HashMap::new();
    for f in frames.iter().filter(|f| !f.dynamic_observations.is_empty()) {
        out.entry(f.t_ns)
            .or_default()
            .extend_from_slice(&f.dynamic_observations);
    }
    for v in out.values_mut() {
        v.sort_by_key(|l| l.landmark_id);
    }
    out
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
                    .map(|&id| FeatureObservation {
                        id,
                        uv: Vector2::zeros(),
                    })
                    .collect(),
            ],
        }
    }

    /// A track's last `n` observations are the evaluated ones; the label of
    /// each decides its class; the world is counted apart.
    #[test]
    fn counts_follow_the_labels_and_the_outcomes() {
        let base = sim::dynamic::DYNAMIC_LANDMARK_ID_BASE;
        let label = |moving| {
            vec![sim::DynamicObservation {
                landmark_id: base,
                object: 0,
                moving,
            }]
        };
        let mut t = MovingObjectTally::default();
        // Three frames of object point `base` (at rest, moving, moving) and world point 7.
        let (resting, moving) = (label(false), label(true));
        let at_rest = |id| feature_class(id, &resting);
        let in_motion = |id| feature_class(id, &moving);
        t.record(&frame(&[7, base]), &at_rest, &[]);
        t.record(&frame(&[7, base]), &in_motion, &[]);
        let outcomes = [
            TrackOutcome {
                track_id: base,
                observations: 2,
                result: TrackResult::Chi2,
            },
            TrackOutcome {
                track_id: 7,
                observations: 3,
                result: TrackResult::Used,
            },
        ];
        t.record(&frame(&[7, base]), &in_motion, &outcomes);
        let c = t.finish();
        assert_eq!(c.moving.fed, 2);
        assert_eq!(c.resting.fed, 1);
        assert_eq!(c.world.fed, 3);
        // The last two (both moving) were rejected; the resting one left unused.
        assert_eq!((c.moving.rejected, c.moving.used), (2, 0));
        assert_eq!((c.resting.rejected, c.resting.used), (0, 0));
        assert_eq!(c.world.used, 3);
        assert!((c.moving.rejected_pct() - 100.0).abs() < 1e-12);
    }
}
