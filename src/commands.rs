//! The sub-commands of the `testbed` binary, as library functions (the binary
//! only parses arguments; tests call these directly).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::Context;
use estimator::Variant;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use crate::io::{write_atomic, write_json_atomic};
use crate::metrics;
use crate::runner::{self, RunOptions, RunResult};
use crate::scenario::Scenario;
use crate::summary::{self, Summary};

/// Bad input (a scenario whose world or trajectory cannot be built, a bad
/// argument): the binary reports it on one line with exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// Simulates run `run`, turning a simulator configuration error into [`BadInput`]
/// that names the scenario file.
fn simulate_checked(scenario: &Scenario, run: u64) -> anyhow::Result<runner::SensorData> {
    runner::simulate(scenario, run).map_err(|e| match e.downcast_ref::<sim::SimError>() {
        Some(se) => BadInput(format!("{}: {se}", scenario.source)).into(),
        None => e,
    })
}

/// Parses a comma-separated estimator list (`msckf,schmidt`); `all` or empty = all four.
pub fn parse_estimators(list: Option<&str>) -> anyhow::Result<Vec<Variant>> {
    match list.map(str::trim) {
        None | Some("") | Some("all") => Ok(Variant::ALL.to_vec()),
        Some(l) => l
            .split(',')
            .map(|s| {
                s.trim().parse::<Variant>().map_err(|_| {
                    anyhow::anyhow!(
                        "--estimators: unknown estimator `{}` (expected msckf, full_loops, schmidt, exact_keyframes or all)",
                        s.trim()
                    )
                })
            })
            .collect(),
    }
}

/// A progress bar on stderr, hidden when stderr is not a terminal.
pub fn progress(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{msg:>12} [{bar:40}] {pos}/{len} ({elapsed}, eta {eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

fn write_scenario_copy(out: &Path, scenario: &Scenario) -> anyhow::Result<()> {
    write_atomic(
        &out.join("scenario.toml"),
        scenario.to_toml_string().as_bytes(),
    )
    .with_context(|| format!("{}: cannot write", out.join("scenario.toml").display()))
}

/// `testbed run`: one run of every selected estimator; writes the summary, the
/// run's result file, and each estimator's trajectory (TUM and ov_eval formats).
pub fn run(
    scenario: &Scenario,
    variants: &[Variant],
    seed: u64,
    out: &Path,
) -> anyhow::Result<Summary> {
    let data = simulate_checked(scenario, seed)?;
    let (result, traces) = runner::run_on_data(scenario, &data, variants, &RunOptions::default());
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    write_scenario_copy(out, scenario)?;
    let truth: Vec<metrics::PoseSample> =
        data.imu.truth.iter().map(runner::pose_of_truth).collect();
    metrics::write_tum(&out.join("groundtruth.txt"), &truth)?;
    for t in &traces {
        metrics::write_tum(&out.join(format!("traj_{}.txt", t.id)), &t.estimate)?;
        let with_cov: Vec<metrics::CovPoseSample> = t
            .estimate
            .iter()
            .zip(&t.covariance)
            .map(|(pose, covariance)| metrics::CovPoseSample {
                pose: *pose,
                covariance: *covariance,
            })
            .collect();
        metrics::write_ov_eval(&out.join(format!("traj_{}_cov.txt", t.id)), &with_cov)?;
    }
    write_json_atomic(
        &out.join("runs").join(format!("run_{seed:05}.json")),
        &result,
    )?;
    let summary = summary::summarize(std::slice::from_ref(&result));
    write_json_atomic(&out.join("summary.json"), &summary)?;
    Ok(summary)
}

/// Result file of run `k` inside an output folder.
pub fn run_result_path(out: &Path, run: u64) -> PathBuf {
    out.join("runs").join(format!("run_{run:05}.json"))
}

/// `testbed montecarlo`: `runs` runs in parallel (`jobs` threads), one result file
/// per run (atomic; finished runs are not redone on resume), then the summary.
pub fn montecarlo(
    scenario: &Scenario,
    variants: &[Variant],
    runs: usize,
    jobs: usize,
    out: &Path,
    options: &RunOptions,
) -> anyhow::Result<Summary> {
    std::fs::create_dir_all(out.join("runs"))
        .with_context(|| format!("{}: cannot create", out.display()))?;
    write_scenario_copy(out, scenario)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.max(1))
        .build()
        .context("cannot start the worker threads")?;
    let pb = progress(runs as u64, "montecarlo");
    let done = AtomicUsize::new(0);
    let results: Vec<anyhow::Result<RunResult>> = pool.install(|| {
        (0..runs as u64)
            .into_par_iter()
            .map(|k| {
                let path = run_result_path(out, k);
                let r = if let Some(existing) = read_run_result(&path).ok().filter(|r| {
                    r.scenario == scenario.name
                        && variants
                            .iter()
                            .all(|v| r.estimators.iter().any(|(id, _)| id == v.id()))
                }) {
                    Ok(existing)
                } else {
                    runner::run_once(scenario, k, variants, options).and_then(|(res, _, _)| {
                        write_json_atomic(&path, &res)?;
                        Ok(res)
                    })
                };
                done.fetch_add(1, Ordering::Relaxed);
                pb.inc(1);
                r
            })
            .collect()
    });
    pb.finish_and_clear();
    let results: Vec<RunResult> = results.into_iter().collect::<anyhow::Result<_>>()?;
    let summary = summary::summarize(&results);
    write_json_atomic(&out.join("summary.json"), &summary)?;
    Ok(summary)
}

/// Reads one run's result file.
pub fn read_run_result(path: &Path) -> anyhow::Result<RunResult> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    serde_json::from_str(&text)
        .map_err(|e| anyhow::anyhow!("{}:{}: malformed run result: {e}", path.display(), e.line()))
}

/// `testbed simulate`: writes the EuRoC folder, TUM ground truth, landmarks and features.
pub fn simulate(scenario: &Scenario, seed: u64, out: &Path) -> anyhow::Result<()> {
    let data = simulate_checked(scenario, seed)?;
    let frames = data.sim.camera_frames();
    sim::export::write_dataset(&data.sim, &data.imu, &frames, out)
        .with_context(|| format!("{}: export failed", out.display()))?;
    write_scenario_copy(out, scenario)?;
    Ok(())
}

/// A one-line text table of a summary for the terminal.
pub fn format_summary(s: &Summary) -> String {
    let mut out = format!(
        "scenario {} | runs {} | {:.0} s | {:.0} m | camera {}\n",
        s.scenario, s.runs, s.duration_s, s.distance_m, s.camera
    );
    out.push_str(&format!(
        "{:<16} {:>10} {:>10} {:>9} {:>9} {:>15} {:>9} {:>8} {:>9} {:>6} {:>5}\n",
        "estimator",
        "rmse_pos_m",
        "rmse_ori°",
        "nees_pos",
        "nees_ori",
        "nees_band",
        "final_m",
        "drift%",
        "frame_ms",
        "loops",
        "div"
    ));
    for (id, e) in &s.estimators {
        out.push_str(&format!(
            "{:<16} {:>10.3} {:>10.3} {:>9.2} {:>9.2} {:>15} {:>9.3} {:>8.3} {:>9.3} {:>6.0} {:>5}\n",
            id,
            e.rmse_pos_m,
            e.rmse_ori_deg,
            e.nees_pos,
            e.nees_ori,
            format!("[{:.2}, {:.2}]", e.nees_band[0], e.nees_band[1]),
            e.final_pos_err_m,
            e.drift_pct,
            e.mean_frame_ms,
            e.loop_closures,
            e.diverged_runs
        ));
    }
    out
}
