//! `summary.json`: the Monte-Carlo summary of a set of runs.
//!
//! The summary is a pure function of the per-run results ([`RunResult`]), so the
//! same summary comes out whether the runs were computed in one process, in
//! parallel, or in shards on different machines and merged later.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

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
    /// Mean number of loop closures used per run.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub loop_closures: f64,
    /// Mean number of keyframes at the end of a run.
    #[serde(deserialize_with = "serde_nan::f64_or_nan")]
    pub keyframes: f64,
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
    /// Per-estimator figures, by estimator id.
    pub estimators: BTreeMap<String, EstimatorSummary>,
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

/// Aggregates run results (in any order; they are sorted by run index first).
pub fn summarize(results: &[RunResult]) -> Summary {
    let mut results: Vec<&RunResult> = results.iter().collect();
    results.sort_by_key(|r| r.run);
    let first = results.first();
    let mut ids: Vec<String> = Vec::new();
    for r in &results {
        for (id, _) in &r.estimators {
            if !ids.contains(id) {
                ids.push(id.clone());
            }
        }
    }
    let mut estimators = BTreeMap::new();
    for id in &ids {
        let per_run: Vec<&RunMetrics> = results
            .iter()
            .filter_map(|r| r.estimators.iter().find(|(i, _)| i == id).map(|(_, m)| m))
            .collect();
        let ok: Vec<&RunMetrics> = per_run.iter().copied().filter(|m| !m.diverged).collect();
        let pick = |f: fn(&RunMetrics) -> f64| -> Vec<f64> { ok.iter().map(|m| f(m)).collect() };
        let (rmse_pos_m, rmse_pos_std_m) = mean_std(&pick(|m| m.rmse_pos_m));
        let (rmse_ori_deg, rmse_ori_std_deg) = mean_std(&pick(|m| m.rmse_ori_deg));
        let (final_pos_err_m, _) = mean_std(&pick(|m| m.final_pos_err_m));
        let (drift_pct, _) = mean_std(&pick(|m| m.drift_pct));
        let (mean_frame_ms, _) = mean_std(&pick(|m| m.mean_frame_ms));
        let (loop_closures, _) = mean_std(&pick(|m| m.loop_closures as f64));
        let (keyframes, _) = mean_std(&pick(|m| m.keyframes as f64));
        let (t_s, pos, ori) = mc_nees(&ok);
        let nees_pos = time_average(&t_s, &pos, NEES_WARMUP_S);
        let nees_ori = time_average(&t_s, &ori, NEES_WARMUP_S);
        let band = metrics::nees_band(ok.len().max(1), 3, 0.95)
            .map(|b| (b.lower, b.upper))
            .unwrap_or((f64::NAN, f64::NAN));
        estimators.insert(
            id.clone(),
            EstimatorSummary {
                rmse_pos_m,
                rmse_pos_std_m,
                rmse_ori_deg,
                rmse_ori_std_deg,
                nees_pos,
                nees_ori,
                nees_band: [band.0, band.1],
                final_pos_err_m,
                drift_pct,
                mean_frame_ms,
                diverged_runs: per_run.len() - ok.len(),
                loop_closures,
                keyframes,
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
        estimators,
    }
}
