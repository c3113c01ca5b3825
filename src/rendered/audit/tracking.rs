//! The tracking part of the audit: frame-to-frame KLT error, drift of every observation
//! from its track's anchor point (the 3D point under the track's first observation), by
//! track age and for tracks born on one surface, stereo outliers, lifetimes.

use std::collections::HashMap;

use estimator::{CameraFrame, FeatureObservation};
use nalgebra::{Vector2, Vector3};
use render::RenderedFrame;

use super::{AuditReport, DRIFT_AGE_BUCKETS, KLT_HALF_WINDOW_PX, OUTLIER_PX};
use crate::rendered::percentile;
use crate::rendered::truth::{back_project, project, project_visible, window_on_depth_edge};

/// Camera-0 pixels of the tracks of one frame, by track id.
pub(super) type TrackPixels = HashMap<u64, Vector2<f64>>;

/// Tracking figures accumulated over the frames.
#[derive(Default)]
pub(super) struct TrackingAudit {
    /// The previous frame's camera-0 pixels and its render.
    prev: Option<(TrackPixels, RenderedFrame)>,
    /// Per track, its anchor point (`None`: the first observation was on a depth edge).
    anchors: HashMap<u64, Option<Vector3<f64>>>,
    /// Per track, whether its first KLT window straddled an occlusion boundary.
    window_edge: HashMap<u64, bool>,
    /// Per track, the frames it was seen in (camera 0).
    lifetimes: HashMap<u64, usize>,
    /// Frame-to-frame errors (px).
    klt: Vec<f64>,
    /// Steps farther than [`OUTLIER_PX`] from the true motion.
    step_outliers: usize,
    /// Observations checked against their anchor, and of them drifted.
    checked: usize,
    drifted: usize,
    /// Observations whose anchor lay on a depth edge.
    on_edges: usize,
    /// Of the checked, those of single-surface births, and of them drifted.
    interior_checked: usize,
    interior_drifted: usize,
    /// Anchor errors by track age (buckets [`DRIFT_AGE_BUCKETS`]).
    drift_ages: [Vec<f64>; DRIFT_AGE_BUCKETS.len()],
    /// Stereo observations checked, and of them outliers.
    stereo_checked: usize,
    stereo_outliers: usize,
    /// Camera-0 observations over all frames.
    tracks_total: usize,
    /// Frames whose camera 0 held fewer than [`FEW_TRACKS`](super::FEW_TRACKS) tracked features.
    frames_few_tracks: usize,
}

impl TrackingAudit {
    /// Checks one tracked frame against its render `rf` (`cams`: the render models).
    pub(super) fn observe(
        &mut self,
        frame: &CameraFrame,
        rf: &RenderedFrame,
        cams: &[render::CameraModel],
    ) {
        let obs0 = &frame.cameras[0];
        self.tracks_total += obs0.len();
        if obs0.len() < super::FEW_TRACKS {
            self.frames_few_tracks += 1;
        }
        self.steps(obs0, rf, &cams[0]);
        self.drift(obs0, rf, &cams[0]);
        if frame.cameras.len() > 1 && cams.len() > 1 {
            self.stereo(&frame.cameras[1], rf, &cams[1]);
        }
    }

    /// Keeps this frame's pixels and render for the next frame's steps.
    pub(super) fn advance(&mut self, cur: TrackPixels, rf: RenderedFrame) {
        self.prev = Some((cur, rf));
    }

    /// Frame-to-frame error: each track's previous pixel carried through the truth
    /// (both ends on a surface and visible) against where the tracker put it.
    fn steps(
        &mut self,
        obs0: &[FeatureObservation],
        rf: &RenderedFrame,
        cam: &render::CameraModel,
    ) {
        let Some((prev_obs, pf)) = &self.prev else {
            return;
        };
        for o in obs0 {
            if let Some(p) = prev_obs.get(&o.id)
                && let Some((x, false)) =
                    back_project(cam, &pf.world_from_camera[0], &pf.depths[0], p)
                && let Some(q) = project_visible(cam, &rf.world_from_camera[0], &rf.depths[0], &x)
            {
                let e = (q - o.uv).norm();
                if e > OUTLIER_PX {
                    self.step_outliers += 1;
                }
                self.klt.push(e);
            }
        }
    }

    /// Drift: each observation against the true projection of its track's anchor.
    fn drift(
        &mut self,
        obs0: &[FeatureObservation],
        rf: &RenderedFrame,
        cam: &render::CameraModel,
    ) {
        let (pose, depth) = (&rf.world_from_camera[0], &rf.depths[0]);
        for o in obs0 {
            let age = *self.lifetimes.get(&o.id).unwrap_or(&0);
            let on_edge = *self
                .window_edge
                .entry(o.id)
                .or_insert_with(|| window_on_depth_edge(depth, &o.uv, KLT_HALF_WINDOW_PX));
            *self.lifetimes.entry(o.id).or_default() += 1;
            let anchor = *self.anchors.entry(o.id).or_insert_with(|| {
                back_project(cam, pose, depth, &o.uv).and_then(|(x, edge)| (!edge).then_some(x))
            });
            let Some(x) = anchor else {
                self.on_edges += 1;
                continue;
            };
            let Some(q) = project(cam, pose, &x) else {
                continue;
            };
            self.checked += 1;
            let e = (q - o.uv).norm();
            if e > OUTLIER_PX {
                self.drifted += 1;
            }
            if !on_edge {
                self.interior_checked += 1;
                self.interior_drifted += usize::from(e > OUTLIER_PX);
            }
            if age > 0 {
                let b = DRIFT_AGE_BUCKETS.partition_point(|&lo| lo <= age) - 1;
                self.drift_ages[b].push(e);
            }
        }
    }

    /// Stereo: camera-1 observations against their track's (camera-0) anchor.
    fn stereo(
        &mut self,
        obs1: &[FeatureObservation],
        rf: &RenderedFrame,
        cam: &render::CameraModel,
    ) {
        for o in obs1 {
            if let Some(Some(x)) = self.anchors.get(&o.id)
                && let Some(q) = project(cam, &rf.world_from_camera[1], x)
            {
                self.stereo_checked += 1;
                if (q - o.uv).norm() > OUTLIER_PX {
                    self.stereo_outliers += 1;
                }
            }
        }
    }

    /// Writes the tracking figures.
    pub(super) fn report(mut self, rep: &mut AuditReport) {
        rep.observations_checked = self.checked;
        rep.observations_on_edges = self.on_edges;
        rep.stereo_checked = self.stereo_checked;
        rep.klt_steps = self.klt.len();
        rep.klt_median_px = percentile(&mut self.klt, 0.5);
        rep.klt_p90_px = percentile(&mut self.klt, 0.9);
        rep.outlier_fraction = self.step_outliers as f64 / rep.klt_steps.max(1) as f64;
        rep.drift_fraction = self.drifted as f64 / rep.observations_checked.max(1) as f64;
        rep.stereo_outlier_fraction =
            self.stereo_outliers as f64 / rep.stereo_checked.max(1) as f64;
        rep.drift_fraction_interior =
            self.interior_drifted as f64 / self.interior_checked.max(1) as f64;
        rep.interior_fraction =
            self.interior_checked as f64 / rep.observations_checked.max(1) as f64;
        rep.drift_by_age = self
            .drift_ages
            .iter_mut()
            .map(|e| {
                let n = e.len();
                let over = e.iter().filter(|&&x| x > OUTLIER_PX).count();
                let med = if n == 0 { f64::NAN } else { percentile(e, 0.5) };
                (n, med, over as f64 / n.max(1) as f64)
            })
            .collect();
        self.report_lifetimes(rep);
    }

    /// Lifetime histogram and median, tracks per frame (of `rep.frames`).
    fn report_lifetimes(&self, rep: &mut AuditReport) {
        let mut life: Vec<f64> = self.lifetimes.values().map(|&l| l as f64).collect();
        for &l in self.lifetimes.values() {
            let b = match l {
                1 => 0,
                2..=4 => 1,
                5..=9 => 2,
                10..=19 => 3,
                20..=49 => 4,
                _ => 5,
            };
            rep.lifetime_histogram[b] += 1;
        }
        rep.lifetime_median = percentile(&mut life, 0.5);
        rep.tracks_per_frame = self.tracks_total as f64 / rep.frames.max(1) as f64;
        rep.few_tracks_fraction = self.frames_few_tracks as f64 / rep.frames.max(1) as f64;
    }
}
