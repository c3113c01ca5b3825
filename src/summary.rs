//! `summary.json`: the Monte-Carlo summary of a set of runs.
//!
//! The summary is a pure function of the per-run results ([`RunResult`]), so the
//! same summary comes out whether the runs were computed in one process, in
//! parallel, or in shards on different machines and merged later.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::keyframe_pixels::KeyframePixels;
use crate::metrics;
use crate::runner::{NEES_WARMUP_S, RunMetrics, RunResult};

/// Reading back numbers that JSON cannot hold: serde_json writes NaN and ±∞ as
/// `null`; these read `null` as NaN, so a result file with a failed metric
/// (an infinite NEES, an undefined RMSE) still loads.
pub mod serde_nan {
    use serde::{Deserialize, Deserializer};

    /// `f64`, `null` read as NaN.
    pub fn f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }

    /// `Vec<f64>`, `null` entries read as NaN.
    pub fn vec_f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Ok(Vec::<Option<f64>>::deserialize(d)?
            .into_iter()
            .map(|v| v.unwrap_or(f64::NAN))
            .collect())
    }

    /// `[f64; 2]`, `null` entries read as NaN.
    pub fn pair_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
        let [a, b] = <[Option<f64>; 2]>::deserialize(d)?;
        Ok([a.unwrap_or(f64::NAN), b.unwrap_or(f64::NAN)])
    }
}

/// Per-estimator figures over all runs.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct EstimatorSummary {
    /// Mean over runs of the position ATE RMSE (4-DoF aligned), metres.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub rmse_pos_m: f64,
    /// Standard deviation over runs of the position ATE RMSE, metres.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub rmse_pos_std_m: f64,
    /// Mean over runs of the orientation ATE RMSE, degrees.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub rmse_ori_deg: f64,
    /// Standard deviation over runs of the orientation ATE RMSE, degrees.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub rmse_ori_std_deg: f64,
    /// Mean over runs of the unaligned orientation RMSE, degrees
    /// ([`RunMetrics::rmse_ori_unaligned_deg`]).
    #[serde(default = "nan", deserialize_with = "serde_nan::f64_or_nan")]
    pub rmse_ori_unaligned_deg: f64,
    /// Monte-Carlo average position NEES (3 DoF), averaged over time after the warm-up.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub nees_pos: f64,
    /// Monte-Carlo average orientation NEES (3 DoF), averaged over time after the warm-up.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub nees_ori: f64,
    /// Two-sided 95% band of the Monte-Carlo average NEES for this many runs.
    #[serde(deserialize_with = "serde_nan::pair_or_nan")]
    pub nees_band: [f64; 2],
    /// Mean final position error, metres.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub final_pos_err_m: f64,
    /// Mean final position error as a percentage of distance travelled.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub drift_pct: f64,
    /// Mean per-frame estimator cost, milliseconds.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub mean_frame_ms: f64,
    /// Runs in which the estimator failed or diverged (excluded from the means).
    pub diverged_runs: usize,
    /// Every failed or diverged run: when and why.
    #[serde(default)]
    pub failures: Vec<RunFailure>,
    /// Runs every figure here is computed over: all runs, or the survivors
    /// when some failed (`statistics_over` says which).
    #[serde(default)]
    pub statistics_runs: usize,
    /// `"all runs"`, or `"survivors: N of M runs (K failed, excluded)"`.
    #[serde(default)]
    pub statistics_over: String,
    /// The sharp check ([`metrics::sharp`]) of the position NEES; `null` with one run.
    #[serde(default)]
    pub nees_sharp_pos: Option<metrics::SharpNees>,
    /// The sharp check of the orientation NEES; `null` with one run.
    #[serde(default)]
    pub nees_sharp_ori: Option<metrics::SharpNees>,
    /// The smaller of the position and orientation fractions of time steps
    /// whose Monte-Carlo average NEES lies inside the per-step band (≈ 0.95
    /// for a consistent filter); NaN with one run.
    #[serde(default = "nan", deserialize_with = "serde_nan::f64_or_nan")]
    pub nees_inside_fraction: f64,
    /// The sharp check's verdict: position and orientation both pass; `null`
    /// when it cannot be decided (one run).
    #[serde(default)]
    pub nees_consistent: Option<bool>,
    /// Mean number of loop closures used per run.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub loop_closures: f64,
    /// Mean number of keyframes at the end of a run.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub keyframes: f64,
    /// Mean percentage of frames whose update accepted no camera measurement
    /// (the estimate ran on the IMU alone); NaN when the results predate it.
    #[serde(default = "nan", deserialize_with = "serde_nan::f64_or_nan")]
    pub frames_without_update_pct: f64,
    /// Longest stretch without a camera update in any run, seconds.
    #[serde(default = "nan", deserialize_with = "serde_nan::f64_or_nan")]
    pub longest_without_update_s: f64,
    /// What a reader must know before trusting the figures (e.g. an
    /// estimator that ran without camera updates).
    #[serde(default)]
    pub warnings: Vec<String>,
    /// Runs in which the estimator diverged by [`crate::faults::DIVERGENCE_SIGMAS`]'s
    /// definition (failed, non-finite, or final position error outside 5σ of
    /// its own covariance), over the runs whose results record it.
    #[serde(default)]
    pub diverged: usize,
    /// Inputs the estimator dropped or refused, summed over the runs, by
    /// reason ([`crate::faults::Robustness::rejected`]); written only when
    /// faults were injected.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub input_rejects: BTreeMap<String, u64>,
    /// The online calibration against the truth over the runs that did not
    /// diverge ([`metrics::calibration`]); absent when the filter estimates
    /// no calibration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<metrics::calibration::CalibrationSummary>,
    /// What the estimator did with the moving objects' observations, summed
    /// over the runs the statistics cover ([`crate::moving_objects`]);
    /// absent without moving objects.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moving_objects: Option<crate::moving_objects::MovingObjectUse>,
}

/// The mean share of frames without a camera update and the longest
/// stretch without one over `per_run` (NaN when some run predates them).
fn camera_update_figures(per_run: &[(u64, &RunMetrics)]) -> (f64, f64) {
    let updates: Vec<crate::runner::CameraUpdates> = per_run
        .iter()
        .filter_map(|(_, m)| m.camera_updates)
        .collect();
    if updates.is_empty() || updates.len() < per_run.len() {
        return (f64::NAN, f64::NAN);
    }
    (
        updates.iter().map(|u| u.without_update_pct()).sum::<f64>() / updates.len() as f64,
        updates
            .iter()
            .map(|u| u.longest_without_update_s)
            .fold(0.0, f64::max),
    )
}

/// A stretch without camera updates longer than this (s) is warned about:
/// at 20 Hz it is 20 frames of pure IMU dead reckoning.
pub const WARN_WITHOUT_UPDATE_S: f64 = 1.0;
/// A share of frames without camera updates above this (%) is warned about.
pub const WARN_WITHOUT_UPDATE_PCT: f64 = 10.0;

/// The warnings about camera updates, from the figures of [`EstimatorSummary`].
pub fn camera_warnings(pct: f64, longest_s: f64) -> Vec<String> {
    let mut w = Vec::new();
    if pct >= 99.5 {
        w.push(format!(
            "no camera update was accepted in {pct:.0}% of frames: the estimate is IMU-only (every feature rejected; check `triangulation` and the χ² gate)"
        ));
    } else if pct > WARN_WITHOUT_UPDATE_PCT || longest_s > WARN_WITHOUT_UPDATE_S {
        w.push(format!(
            "{pct:.1}% of frames had no camera update (longest stretch {longest_s:.1} s of IMU-only dead reckoning)"
        ));
    }
    w
}

fn one() -> f64 {
    1.0
}

/// NaN, for `#[serde(default)]` of figures older files lack.
pub fn nan() -> f64 {
    f64::NAN
}

/// One failed or diverged run of an estimator.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RunFailure {
    /// Run index.
    pub run: u64,
    /// Time of the last frame the estimator produced (s; NaN if none).
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub at_s: f64,
    /// Why it failed.
    pub reason: String,
}

/// The whole summary.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Number of runs aggregated.
    pub runs: usize,
    /// Simulated duration of one run, seconds.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub duration_s: f64,
    /// Distance travelled in one run, metres.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub distance_m: f64,
    /// Which camera fed the estimators.
    pub camera: String,
    /// Trajectory alignment used for the ATE figures.
    pub alignment: String,
    /// Seconds excluded from the start of the NEES time average.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub nees_warmup_s: f64,
    /// Run indices aggregated.
    pub run_indices: Vec<u64>,
    /// Noise σ scale the filters were told ([`crate::runner::RunOptions::filter_noise_scale`]).
    #[serde(default = "one", deserialize_with = "serde_nan::f64_or_nan")]
    pub filter_noise_scale: f64,
    /// Keyframe pixels of the feature-level loop closures.
    #[serde(default)]
    pub keyframe_pixels: KeyframePixels,
    /// Measurement Jacobians at the true poses (the ideal filter,
    /// [`crate::runner::RunOptions::jacobians_at_truth`]); written only when set.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub jacobians_at_truth: bool,
    /// Per-estimator figures, by estimator id.
    pub estimators: BTreeMap<String, EstimatorSummary>,
    /// Faults injected, per class, summed over the runs (`[faults]`;
    /// the same for every estimator); written only when faults were injected.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub faults_injected: BTreeMap<String, u64>,
    /// Track lengths of the camera stream the estimators were fed, per
    /// camera: each field the mean over the runs of the per-run figure
    /// (empty when the result files predate it).
    #[serde(default)]
    pub tracks: Vec<crate::metrics::tracks::TrackLengths>,
}

/// Per camera, the mean over `results` of each per-run track-length figure
/// (empty unless every run has them).
fn mean_tracks(results: &[&RunResult]) -> Vec<crate::metrics::tracks::TrackLengths> {
    let cams = results.first().map_or(0, |r| r.tracks.len());
    if cams == 0 || results.iter().any(|r| r.tracks.len() != cams) {
        return Vec::new();
    }
    let n = results.len() as f64;
    (0..cams)
        .map(|c| {
            let mean = |f: fn(&crate::metrics::tracks::TrackLengths) -> f64| {
                results.iter().map(|r| f(&r.tracks[c])).sum::<f64>() / n
            };
            crate::metrics::tracks::TrackLengths {
                tracks: mean(|t| t.tracks as f64).round() as usize,
                median: mean(|t| t.median),
                p90: mean(|t| t.p90),
                mean: mean(|t| t.mean),
                single_frame_fraction: mean(|t| t.single_frame_fraction),
            }
        })
        .collect()
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, var.sqrt())
}

/// Monte-Carlo average NEES of `runs` ([`metrics::mc_average`]) at the frame
/// times every run has: `(t_s, position, orientation)`.
pub fn mc_nees(runs: &[&RunMetrics]) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let average = |figure: fn(&RunMetrics) -> &[f64]| {
        let series: Vec<(&[f64], &[f64])> =
            runs.iter().map(|m| (m.t_s.as_slice(), figure(m))).collect();
        metrics::mc_average(&series)
    };
    let (t_s, position) = average(|m| m.nees_pos.as_slice());
    let (_, orientation) = average(|m| m.nees_ori.as_slice());
    (t_s, position, orientation)
}

/// Time average of a series over the samples whose time is past the warm-up.
pub fn time_average(t_s: &[f64], v: &[f64], warmup_s: f64) -> f64 {
    let t0 = t_s.first().copied().unwrap_or(0.0);
    let kept: Vec<f64> = t_s
        .iter()
        .zip(v)
        .filter(|(t, _)| **t - t0 >= warmup_s)
        .map(|(_, x)| *x)
        .collect();
    if kept.is_empty() {
        f64::NAN
    } else {
        kept.iter().sum::<f64>() / kept.len() as f64
    }
}

/// Every estimator id of `results`, in first-seen order.
fn estimator_ids(results: &[&RunResult]) -> Vec<String> {
    let mut ids: Vec<String> = Vec::new();
    for (id, _) in results.iter().flat_map(|r| &r.estimators) {
        if !ids.contains(id) {
            ids.push(id.clone());
        }
    }
    ids
}

/// Aggregates run results (in any order; they are sorted by run index first).
pub fn summarize(results: &[RunResult]) -> Summary {
    let mut results: Vec<&RunResult> = results.iter().collect();
    results.sort_by_key(|r| r.run);
    let first = results.first();
    let ids = estimator_ids(&results);
    let faults_injected = crate::faults::injected_totals(results.iter().copied());
    let mut estimators = BTreeMap::new();
    for id in &ids {
        let per_run: Vec<(u64, &RunMetrics)> = results
            .iter()
            .filter_map(|r| {
                r.estimators
                    .iter()
                    .find(|(i, _)| i == id)
                    .map(|(_, m)| (r.run, m))
            })
            .collect();
        let failures: Vec<RunFailure> = per_run
            .iter()
            .filter(|(_, m)| m.diverged)
            .map(|(run, m)| RunFailure {
                run: *run,
                at_s: m.t_s.last().copied().unwrap_or(f64::NAN),
                reason: m.failure.clone().unwrap_or_else(|| "diverged".into()),
            })
            .collect();
        let ok: Vec<&RunMetrics> = per_run
            .iter()
            .map(|(_, m)| *m)
            .filter(|m| !m.diverged)
            .collect();
        let pick = |f: fn(&RunMetrics) -> f64| -> Vec<f64> { ok.iter().map(|m| f(m)).collect() };
        let (rmse_pos_m, rmse_pos_std_m) = mean_std(&pick(|m| m.rmse_pos_m));
        let (rmse_ori_deg, rmse_ori_std_deg) = mean_std(&pick(|m| m.rmse_ori_deg));
        let (rmse_ori_unaligned_deg, _) = mean_std(&pick(|m| m.rmse_ori_unaligned_deg));
        let (final_pos_err_m, _) = mean_std(&pick(|m| m.final_pos_err_m));
        let (drift_pct, _) = mean_std(&pick(|m| m.drift_pct));
        let (mean_frame_ms, _) = mean_std(&pick(|m| m.mean_frame_ms));
        let (loop_closures, _) = mean_std(&pick(|m| m.loop_closures as f64));
        let (keyframes, _) = mean_std(&pick(|m| m.keyframes as f64));
        let (frames_without_update_pct, longest_without_update_s) = camera_update_figures(&per_run);
        let warnings = camera_warnings(frames_without_update_pct, longest_without_update_s);
        let (diverged, input_rejects) = crate::faults::robustness_totals(
            per_run.iter().map(|(_, m)| *m),
            !faults_injected.is_empty(),
        );
        let (t_s, pos, ori) = mc_nees(&ok);
        let nees_pos = time_average(&t_s, &pos, NEES_WARMUP_S);
        let nees_ori = time_average(&t_s, &ori, NEES_WARMUP_S);
        let band = metrics::nees_band(ok.len().max(1), 3, 0.95)
            .map(|b| (b.lower, b.upper))
            .unwrap_or((f64::NAN, f64::NAN));
        let sharp = |figure: fn(&RunMetrics) -> &[f64]| {
            let series: Vec<(&[f64], &[f64])> =
                ok.iter().map(|m| (m.t_s.as_slice(), figure(m))).collect();
            metrics::sharp_nees(&series, NEES_WARMUP_S, 3)
        };
        let nees_sharp_pos = sharp(|m| m.nees_pos.as_slice());
        let nees_sharp_ori = sharp(|m| m.nees_ori.as_slice());
        let (nees_inside_fraction, nees_consistent) = match (&nees_sharp_pos, &nees_sharp_ori) {
            (Some(p), Some(o)) => (
                p.inside_fraction.min(o.inside_fraction),
                Some(p.pass && o.pass),
            ),
            _ => (f64::NAN, None),
        };
        let moving_objects =
            crate::moving_objects::sum(ok.iter().filter_map(|m| m.moving_objects.as_ref()));
        let statistics_over = if failures.is_empty() {
            "all runs".to_string()
        } else {
            format!(
                "survivors: {} of {} runs ({} failed, excluded)",
                ok.len(),
                per_run.len(),
                failures.len()
            )
        };
        estimators.insert(
            id.clone(),
            EstimatorSummary {
                rmse_pos_m,
                rmse_pos_std_m,
                rmse_ori_deg,
                rmse_ori_std_deg,
                rmse_ori_unaligned_deg,
                nees_pos,
                nees_ori,
                nees_band: [band.0, band.1],
                final_pos_err_m,
                drift_pct,
                mean_frame_ms,
                diverged_runs: per_run.len() - ok.len(),
                failures,
                statistics_runs: ok.len(),
                statistics_over,
                nees_sharp_pos,
                nees_sharp_ori,
                nees_inside_fraction,
                nees_consistent,
                loop_closures,
                keyframes,
                frames_without_update_pct,
                longest_without_update_s,
                warnings,
                diverged,
                input_rejects,
                calibration: metrics::calibration::summarize(
                    &ok.iter()
                        .filter_map(|m| m.calibration.as_ref())
                        .collect::<Vec<_>>(),
                ),
                moving_objects,
            },
        );
    }
    Summary {
        scenario: first.map(|r| r.scenario.clone()).unwrap_or_default(),
        runs: results.len(),
        duration_s: first.map(|r| r.duration_s).unwrap_or(0.0),
        distance_m: first.map(|r| r.distance_m).unwrap_or(0.0),
        camera: first
            .map(|r| r.camera.clone())
            .unwrap_or_else(|| "features".into()),
        alignment: "posyaw".into(),
        nees_warmup_s: NEES_WARMUP_S,
        run_indices: results.iter().map(|r| r.run).collect(),
        filter_noise_scale: first.map(|r| r.settings.filter_noise_scale).unwrap_or(1.0),
        keyframe_pixels: first
            .map(|r| r.settings.keyframe_pixels)
            .unwrap_or_default(),
        jacobians_at_truth: first.is_some_and(|r| r.settings.jacobians_at_truth),
        estimators,
        tracks: mean_tracks(&results),
        faults_injected,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner::{RunSeeds, RunSettings};

    fn metrics(diverged: bool, nees: f64, frames: usize) -> RunMetrics {
        let t_s: Vec<f64> = (0..frames).map(|k| k as f64 * 0.05).collect();
        RunMetrics {
            rmse_pos_m: if diverged { 30.0 } else { 0.1 },
            rmse_ori_deg: 1.0,
            rmse_ori_unaligned_deg: 1.0,
            final_pos_err_m: 0.2,
            drift_pct: 0.5,
            mean_frame_ms: 1.0,
            diverged,
            failure: diverged.then(|| "diverged at t = 4.95 s: position error 26.00 m".into()),
            loop_closures: 0,
            keyframes: 0,
            nees_ori: vec![nees; frames],
            nees_pos: vec![nees; frames],
            camera_updates: None,
            robustness: None,
            calibration: None,
            moving_objects: None,
            t_s,
        }
    }

    fn result(run: u64, m: RunMetrics) -> RunResult {
        RunResult {
            scenario: "s".into(),
            run,
            seeds: RunSeeds::derive(&sim::SeedConfig::default(), 1, run),
            duration_s: 10.0,
            distance_m: 10.0,
            camera: "features".into(),
            estimators: vec![("msckf".into(), m)],
            settings: RunSettings::default(),
            identity: String::new(),
            tracks: Vec::new(),
            faults_injected: None,
        }
    }

    #[test]
    fn failed_runs_are_listed_and_the_statistics_say_over_what() {
        let results = vec![
            result(0, metrics(false, 3.0, 200)),
            result(1, metrics(true, 1e6, 100)),
            result(2, metrics(false, 3.2, 200)),
        ];
        let s = summarize(&results);
        let e = &s.estimators["msckf"];
        assert_eq!(e.diverged_runs, 1);
        assert_eq!(e.statistics_runs, 2);
        assert_eq!(
            e.statistics_over,
            "survivors: 2 of 3 runs (1 failed, excluded)"
        );
        assert_eq!(e.failures.len(), 1);
        assert_eq!(e.failures[0].run, 1);
        assert!((e.failures[0].at_s - 4.95).abs() < 1e-9);
        assert!(e.failures[0].reason.contains("diverged"));
        // The means are over the survivors only.
        assert!((e.rmse_pos_m - 0.1).abs() < 1e-12);
        assert!(e.nees_pos < 4.0);
        // Round trip through JSON keeps it all.
        let back: Summary = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!(back.estimators["msckf"].failures, e.failures);

        let all_ok = summarize(&[result(0, metrics(false, 3.0, 200))]);
        let e = &all_ok.estimators["msckf"];
        assert_eq!(e.statistics_over, "all runs");
        assert!(e.failures.is_empty());
        // One run: the sharp check cannot decide.
        assert_eq!(e.nees_consistent, None);
    }
}
