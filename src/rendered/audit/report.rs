//! The front-end audit's figures ([`AuditReport`]) and their text form.

use std::fmt;

use serde::Serialize;

use super::{
    DRIFT_AGE_BUCKETS, FAST_AUDIT_EVERY, FAST_AUDIT_THRESHOLD, FEW_TRACKS, KLT_HALF_WINDOW_PX,
    OUTLIER_PX,
};

/// Tracking and loop-detection quality against truth (see [`super::audit_frontend`]).
#[derive(Clone, Debug, Default, Serialize)]
pub struct AuditReport {
    /// Scenario name.
    pub scenario: String,
    /// Frames tracked.
    pub frames: usize,
    /// Seconds covered.
    pub duration_s: f64,
    /// Renderer adapter.
    pub adapter: String,
    /// Frame-to-frame steps of camera-0 tracks checked (both ends on a surface, visible).
    pub klt_steps: usize,
    /// Median frame-to-frame KLT error (px).
    pub klt_median_px: f64,
    /// 90th percentile of it (px).
    pub klt_p90_px: f64,
    /// Camera-0 observations checked against their track's anchor point (the 3D point
    /// under the track's first observation).
    pub observations_checked: usize,
    /// Observations whose track's anchor lay on a depth edge (not checked).
    pub observations_on_edges: usize,
    /// Fraction of the frame-to-frame steps that moved a track more than [`OUTLIER_PX`]
    /// away from its true motion (an outlier the RANSAC let through).
    pub outlier_fraction: f64,
    /// Fraction of checked observations more than [`OUTLIER_PX`] from the true
    /// projection of their track's anchor point (accumulated drift along the track).
    pub drift_fraction: f64,
    /// Drift fraction of the tracks born with their whole KLT window on one surface
    /// (no occlusion boundary within [`KLT_HALF_WINDOW_PX`]).
    pub drift_fraction_interior: f64,
    /// Fraction of the checked observations that belong to such tracks.
    pub interior_fraction: f64,
    /// Drift along the track by age (frames since the track's first observation), in the
    /// buckets [`DRIFT_AGE_BUCKETS`]: (observations, median error px, fraction > [`OUTLIER_PX`]).
    pub drift_by_age: Vec<(usize, f64, f64)>,
    /// Stereo (camera 1) observations checked and their outlier fraction.
    pub stereo_checked: usize,
    /// Outlier fraction of the stereo observations.
    pub stereo_outlier_fraction: f64,
    /// Track lifetimes (frames): counts for 1, 2–4, 5–9, 10–19, 20–49, ≥ 50.
    pub lifetime_histogram: [usize; 6],
    /// Median track lifetime (frames).
    pub lifetime_median: f64,
    /// Track lengths of cam0 in the front end's output ([`crate::metrics::tracks`]).
    pub tracks_rendered: crate::metrics::tracks::TrackLengths,
    /// Track lengths of the feature-level camera's cam0 over the same frames.
    pub tracks_feature_level: crate::metrics::tracks::TrackLengths,
    /// Mean camera-0 tracks per frame.
    pub tracks_per_frame: f64,
    /// Share of the frames with fewer than [`FEW_TRACKS`] camera-0 tracks.
    pub few_tracks_fraction: f64,
    /// Tracker time per frame (ms, mean).
    pub tracking_ms: f64,
    /// Keyframes in the database.
    pub keyframes: usize,
    /// Loop matches accepted.
    pub loops_accepted: usize,
    /// Of them, truly overlapping views (≥ [`MIN_OVERLAP`](super::MIN_OVERLAP)).
    pub loops_true: usize,
    /// Feature pairs returned in accepted loops.
    pub pairs: usize,
    /// Of them, true matches (same 3D point within [`MATCH_TOL_M`](crate::rendered::MATCH_TOL_M)).
    pub pairs_true: usize,
    /// Pairs on a depth edge in either image (counted as false above).
    pub pairs_on_edges: usize,
    /// Evaluated frames with a truly overlapping eligible keyframe.
    pub revisit_frames: usize,
    /// Of them, frames with an accepted true loop.
    pub revisit_detected: usize,
    /// Query cost (ms, mean over queries with eligible keyframes).
    pub query_ms: f64,
    /// Texture: FAST-9 corners (threshold [`FAST_AUDIT_THRESHOLD`]) per camera-0 image,
    /// every [`FAST_AUDIT_EVERY`]-th frame: minimum, median.
    pub fast_corners_min: usize,
    /// Median of the same.
    pub fast_corners_median: f64,
    /// 10th percentile of the same.
    pub fast_corners_p10: f64,
    /// Lowest fraction of the 8x6 grid cells holding ≥ 1 corner over those frames.
    pub fast_coverage_min: f64,
    /// Mean fraction of the 8x6 grid cells holding ≥ 5 corners.
    pub fast_coverage5_mean: f64,
}

impl AuditReport {
    /// Precision of accepted loop detections.
    pub fn loop_precision(&self) -> f64 {
        if self.loops_accepted == 0 {
            f64::NAN
        } else {
            self.loops_true as f64 / self.loops_accepted as f64
        }
    }
    /// Precision of returned feature pairs.
    pub fn pair_precision(&self) -> f64 {
        if self.pairs == 0 {
            f64::NAN
        } else {
            self.pairs_true as f64 / self.pairs as f64
        }
    }
    /// Recall over revisit frames.
    pub fn recall(&self) -> f64 {
        if self.revisit_frames == 0 {
            f64::NAN
        } else {
            self.revisit_detected as f64 / self.revisit_frames as f64
        }
    }

    /// The tracking section: KLT error, outliers, drift, stereo, lifetimes.
    fn fmt_tracking(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "tracking")?;
        writeln!(
            f,
            "  KLT error, frame to frame   median {:.3} px  p90 {:.3} px  ({} steps; target median <= 0.3 px)",
            self.klt_median_px, self.klt_p90_px, self.klt_steps
        )?;
        writeln!(
            f,
            "  outliers surviving RANSAC   {:.2} %  (steps > {OUTLIER_PX} px from the true motion; target <= 1 %)",
            100.0 * self.outlier_fraction
        )?;
        writeln!(
            f,
            "  drifted observations        {:.2} %  (> {OUTLIER_PX} px from the true projection of the track's first 3D point; {} obs checked, {} with the anchor on a depth edge skipped)",
            100.0 * self.drift_fraction,
            self.observations_checked,
            self.observations_on_edges
        )?;
        writeln!(
            f,
            "  drift, single-surface births {:.2} %  ({:.0} % of the checked observations: tracks born with no occlusion boundary within {KLT_HALF_WINDOW_PX} px)",
            100.0 * self.drift_fraction_interior,
            100.0 * self.interior_fraction
        )?;
        self.fmt_drift_by_age(f)?;
        if self.stereo_checked > 0 {
            writeln!(
                f,
                "  stereo outliers             {:.2} %  ({} obs)",
                100.0 * self.stereo_outlier_fraction,
                self.stereo_checked
            )?;
        }
        let h = &self.lifetime_histogram;
        writeln!(
            f,
            "  lifetimes (frames)          1: {}  2-4: {}  5-9: {}  10-19: {}  20-49: {}  >=50: {}  median {:.0}",
            h[0], h[1], h[2], h[3], h[4], h[5], self.lifetime_median
        )?;
        for (what, t) in [
            ("front end", &self.tracks_rendered),
            ("feature-level camera", &self.tracks_feature_level),
        ] {
            writeln!(
                f,
                "  track length, {what:<21} median {:.0}  p90 {:.0}  mean {:.1}  ({} tracks, {:.1} % one frame long)",
                t.median,
                t.p90,
                t.mean,
                t.tracks,
                100.0 * t.single_frame_fraction
            )?;
        }
        writeln!(
            f,
            "  tracks per frame            {:.0};  frames with < {FEW_TRACKS} tracks {:.1} %;  tracking {:.2} ms/frame",
            self.tracks_per_frame,
            100.0 * self.few_tracks_fraction,
            self.tracking_ms
        )
    }

    /// One line of drift by track age (nothing when there are no buckets).
    fn fmt_drift_by_age(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.drift_by_age.is_empty() {
            return Ok(());
        }
        write!(f, "  drift by track age (frames) ")?;
        for (k, (n, med, frac)) in self.drift_by_age.iter().enumerate() {
            let lo = DRIFT_AGE_BUCKETS[k];
            let label = DRIFT_AGE_BUCKETS
                .get(k + 1)
                .map_or(format!("{lo}+"), |hi| format!("{lo}-{}", hi - 1));
            write!(f, " {label}: {med:.2} px / {:.1} % ({n});", 100.0 * frac)?;
        }
        writeln!(f)
    }

    /// The loop-detection section: precision of loops and pairs, recall, query cost.
    fn fmt_loops(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "loop detection ({} keyframes)", self.keyframes)?;
        writeln!(
            f,
            "  accepted loops              {}  true {}  precision {:.1} %  (target >= 99 %)",
            self.loops_accepted,
            self.loops_true,
            100.0 * self.loop_precision()
        )?;
        writeln!(
            f,
            "  feature pairs               {}  true {}  precision {:.1} %  ({} on depth edges)",
            self.pairs,
            self.pairs_true,
            100.0 * self.pair_precision(),
            self.pairs_on_edges
        )?;
        writeln!(
            f,
            "  recall                      {:.1} %  ({} of {} evaluated revisit frames)",
            100.0 * self.recall(),
            self.revisit_detected,
            self.revisit_frames
        )?;
        writeln!(f, "  query cost                  {:.2} ms", self.query_ms)
    }

    /// The texture section (no newline at the end).
    fn fmt_texture(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "texture (camera 0, every {FAST_AUDIT_EVERY}th frame)")?;
        write!(
            f,
            "  FAST-9 corners (t = {FAST_AUDIT_THRESHOLD})       min {}  p10 {:.0}  median {:.0}  (target >= 300);  8x6 grid coverage min {:.2}, cells with >= 5 corners {:.0} % (mean)",
            self.fast_corners_min,
            self.fast_corners_p10,
            self.fast_corners_median,
            self.fast_coverage_min,
            100.0 * self.fast_coverage5_mean
        )
    }
}

impl fmt::Display for AuditReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "front-end audit: {} ({} frames, {:.1} s, {})",
            self.scenario, self.frames, self.duration_s, self.adapter
        )?;
        self.fmt_tracking(f)?;
        self.fmt_loops(f)?;
        self.fmt_texture(f)
    }
}
