//! The sub-commands of the `testbed` binary, as library functions (the binary
//! only parses arguments; tests call these directly).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::Context;
use estimator::Variant;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use crate::io::{write_atomic, write_json_atomic};
use crate::keyframe_pixels::KeyframePixels;
use crate::metrics;
use crate::report;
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
/// A camera that sees no landmark during the whole run is an error too
/// ([`check_cameras_see`]).
pub fn simulate_checked(scenario: &Scenario, run: u64) -> anyhow::Result<runner::SensorData> {
    let data =
        runner::simulate(scenario, run).map_err(|e| match e.downcast_ref::<sim::SimError>() {
            Some(se) => anyhow::Error::from(BadInput(format!("{}: {se}", scenario.source))),
            None => e,
        })?;
    check_cameras_see(scenario, &data)?;
    Ok(data)
}

/// Refuses a run in which a camera never produces a feature: the estimators
/// would report an IMU-only result as if normal. Visibility does not depend
/// on the noise draw, so one run decides for all.
pub fn check_cameras_see(scenario: &Scenario, data: &runner::SensorData) -> anyhow::Result<()> {
    for i in 0..scenario.cameras.len() {
        let seen: usize = data
            .frames
            .iter()
            .map(|f| f.cameras.get(i).map_or(0, Vec::len))
            .sum();
        if seen == 0 {
            return Err(BadInput(format!(
                "{}: cameras[{i}]: sees no landmark during the whole run (check its imu_from_cam, min_depth_m, max_range_m and world.landmark_count)",
                scenario.source
            ))
            .into());
        }
    }
    Ok(())
}

/// Parses a comma-separated estimator list (`msckf,schmidt`); `all` or no
/// flag = all four. An empty list, an unknown id or an id given twice is an
/// error naming `--estimators`.
pub fn parse_estimators(list: Option<&str>) -> anyhow::Result<Vec<Variant>> {
    match list.map(str::trim) {
        None | Some("all") => Ok(Variant::ALL.to_vec()),
        Some("") => Err(BadInput(
            "--estimators: empty list (give ids such as msckf,schmidt, or all)".into(),
        )
        .into()),
        Some(l) => {
            let mut out: Vec<Variant> = Vec::new();
            for s in l.split(',').map(str::trim) {
                let v = s.parse::<Variant>().map_err(|_| {
                    BadInput(format!(
                        "--estimators: unknown estimator `{s}` (expected msckf, full_loops, schmidt, exact_keyframes or all)"
                    ))
                })?;
                if out.contains(&v) {
                    return Err(BadInput(format!("--estimators: `{s}` is listed twice")).into());
                }
                out.push(v);
            }
            Ok(out)
        }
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

/// The regeneration command of a run: `testbed run [SCENARIO] --estimators .. --seed k --out DIR`.
fn scenario_arg(scenario: &Scenario) -> Vec<String> {
    if scenario.source.is_empty() || scenario.source == crate::scenario::DEFAULT_SCENARIO_PATH {
        Vec::new()
    } else {
        vec![scenario.source.clone()]
    }
}

fn estimators_arg(variants: &[Variant]) -> String {
    variants
        .iter()
        .map(|v| v.id())
        .collect::<Vec<_>>()
        .join(",")
}

/// Writes the ground truth (`groundtruth.txt`, TUM, IMU rate) and every
/// estimator's trajectory (`traj_<id>.txt` TUM, `traj_<id>_cov.txt` ov_eval).
pub fn write_trajectories(
    out: &Path,
    data: &runner::SensorData,
    traces: &[runner::EstimatorTrace],
) -> anyhow::Result<()> {
    let truth: Vec<metrics::PoseSample> =
        data.imu.truth.iter().map(runner::pose_of_truth).collect();
    metrics::write_tum(&out.join("groundtruth.txt"), &truth)?;
    for t in traces {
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
    Ok(())
}

/// Simulates run `seed` (with a spinner) and runs every estimator on it, one
/// after the other (so the per-frame timings are not disturbed), with a
/// per-estimator frame progress bar.
fn simulate_and_estimate(
    scenario: &Scenario,
    variants: &[Variant],
    seed: u64,
    camera: CameraSource,
    loop_truth: bool,
    options: &RunOptions,
) -> anyhow::Result<(
    runner::SensorData,
    RunResult,
    Vec<runner::EstimatorTrace>,
    Vec<crate::rendered::LoopTruthReport>,
)> {
    let spinner = ProgressBar::new_spinner();
    spinner.set_message(format!("simulating {} (run {seed})", scenario.name));
    spinner.enable_steady_tick(std::time::Duration::from_millis(200));
    let data = simulate_checked(scenario, seed);
    spinner.finish_and_clear();
    let data = data?;
    if camera == CameraSource::Rendered {
        // render → front end → estimators, rendering on a producer thread.
        let rr = crate::rendered::run_rendered(
            scenario,
            &data,
            variants,
            options,
            &crate::rendered::RenderedOptions {
                loop_truth,
                ..crate::rendered::RenderedOptions::for_scenario(scenario)
            },
        )?;
        return Ok((data, rr.result, rr.traces, rr.loop_truth));
    }
    let traces: Vec<runner::EstimatorTrace> = variants
        .iter()
        .map(|v| {
            let pb = progress(data.frames.len() as u64, v.id());
            let t =
                runner::run_estimator_observed(scenario, &data, *v, options, &mut |_| pb.inc(1));
            pb.finish_and_clear();
            t
        })
        .collect();
    let mut result = runner::result_from_traces(scenario, &data, &traces);
    result.settings = options.settings();
    result.stamp(scenario);
    Ok((data, result, traces, Vec::new()))
}

/// Saves the traces of one run under `traces/`.
fn write_traces(out: &Path, run: u64, traces: &[runner::EstimatorTrace]) -> anyhow::Result<()> {
    for t in traces {
        report::trace::write_trace(out, &report::trace::TraceData::from_trace(t, run))?;
    }
    Ok(())
}

/// `testbed run`: one run of every selected estimator; writes the summary, the
/// run's result file, each estimator's trajectory (TUM and ov_eval formats),
/// its trace (`traces/`), and the report (`report.md`, `report.html`, `figures/`).
pub fn run(
    scenario: &Scenario,
    variants: &[Variant],
    seed: u64,
    out: &Path,
) -> anyhow::Result<Summary> {
    run_with_camera(
        scenario,
        variants,
        seed,
        out,
        CameraSource::Features,
        false,
        &RunOptions::default(),
    )
}

/// Which camera feeds the estimators.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CameraSource {
    /// The simulator's feature-level camera (exact data association by landmark id).
    Features,
    /// Rendered images through the visual front end (KLT tracks, bag-of-words loop closures).
    Rendered,
}

/// [`run`] with a choice of camera.
pub fn run_with_camera(
    scenario: &Scenario,
    variants: &[Variant],
    seed: u64,
    out: &Path,
    camera: CameraSource,
    loop_truth: bool,
    options: &RunOptions,
) -> anyhow::Result<Summary> {
    let (data, result, traces, truth) =
        simulate_and_estimate(scenario, variants, seed, camera, loop_truth, options)?;
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    if loop_truth {
        for t in &truth {
            eprintln!("{t}");
        }
        write_json_atomic(&out.join("loop_truth.json"), &truth)?;
    }
    write_scenario_copy(out, scenario)?;
    report::platform::write_platform_csv(out, &data.sim)?;
    write_trajectories(out, &data, &traces)?;
    let path = run_result_path(out, seed);
    write_json_atomic(&path, &result)?;
    write_traces(out, seed, &traces)?;
    let mut args = vec!["testbed".to_string(), "run".to_string()];
    args.extend(scenario_arg(scenario));
    args.extend([
        "--estimators".into(),
        estimators_arg(variants),
        "--seed".into(),
        seed.to_string(),
        "--out".into(),
        out.display().to_string(),
    ]);
    if camera == CameraSource::Rendered {
        args.extend(["--camera".into(), "rendered".into()]);
    }
    if loop_truth {
        args.push("--loop-truth".into());
    }
    args.extend(options_args(options));
    finish_run(out, &path, &args)
}

/// The end of a `testbed run`: its provenance (`args`, the command line), then the summary
/// and the report, made from the result file `path` as read back, exactly as `testbed
/// report` and `testbed aggregate` would see it.
fn finish_run(out: &Path, path: &Path, args: &[String]) -> anyhow::Result<Summary> {
    report::write_provenance(
        out,
        &report::Provenance {
            kind: "run".into(),
            command: report::command_line(args),
        },
    )?;
    let results = vec![read_run_result(path)?];
    let summary = summary::summarize(&results);
    write_json_atomic(&out.join("summary.json"), &summary)?;
    report::write_report_for(out, &results)?;
    Ok(summary)
}

/// The command-line flags that reproduce `options` (none for the defaults).
fn options_args(options: &RunOptions) -> Vec<String> {
    let mut args = Vec::new();
    if options.filter_noise_scale != 1.0 {
        args.extend([
            "--filter-noise-scale".into(),
            options.filter_noise_scale.to_string(),
        ]);
    }
    if options.keyframe_pixels != KeyframePixels::default() {
        args.extend([
            "--keyframe-pixels".into(),
            options.keyframe_pixels.id().to_string(),
        ]);
    }
    if options.jacobians_at_truth {
        args.push("--jacobians-at-truth".into());
    }
    args
}

/// Result file of run `k` inside an output folder.
pub fn run_result_path(out: &Path, run: u64) -> PathBuf {
    out.join("runs").join(format!("run_{run:05}.json"))
}

/// One shard of a sweep: run `k` belongs to shard `k mod count` (0-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard, `0 ≤ index < count`.
    pub index: u64,
    /// Number of shards.
    pub count: u64,
}

impl Shard {
    /// Whether run `k` is this shard's.
    pub fn owns(&self, run: u64) -> bool {
        run % self.count == self.index
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    /// Parses `K/N` (0-based `K`, `0 ≤ K < N`), e.g. `0/4` … `3/4`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| format!("--shard: expected K/N (e.g. 0/4), got `{s}`"))?;
        let parse = |v: &str, what: &str| {
            v.trim()
                .parse::<u64>()
                .map_err(|_| format!("--shard: {what} `{v}` is not a whole number"))
        };
        let (index, count) = (parse(k, "K")?, parse(n, "N")?);
        if count == 0 || index >= count {
            return Err(format!(
                "--shard: need 0 <= K < N (shards are 0-based: 0/{count} … {}/{count}), got {s}",
                count.max(1) - 1
            ));
        }
        Ok(Self { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Refuses a sweep into a folder whose `runs/` holds runs outside this
/// sweep (an unsharded sweep of `runs` runs owns `0..runs`): `report` and
/// `aggregate` would count them. `--force` clears them first.
pub fn check_no_stale_runs(out: &Path, cfg: &SweepConfig) -> anyhow::Result<()> {
    let Ok(loaded) = read_results_dir(out, true) else {
        return Ok(());
    };
    let stale: Vec<String> = loaded
        .results
        .iter()
        .filter(|r| r.run >= cfg.runs as u64)
        .map(|r| r.run.to_string())
        .collect();
    if stale.is_empty() {
        Ok(())
    } else {
        Err(BadInput(format!(
            "--out {}: holds run(s) {} beyond the {} asked for (a report would count them); pass --force to replace the folder's results",
            out.display(),
            stale.join(", "),
            cfg.runs
        ))
        .into())
    }
}

/// How `testbed montecarlo` runs.
#[derive(Clone, Debug)]
pub struct SweepConfig {
    /// Runs of the whole sweep (indices `0..runs`).
    pub runs: usize,
    /// Worker threads.
    pub jobs: usize,
    /// Only this shard's runs (`None`: all). A sharded sweep writes result
    /// files only; `testbed aggregate` makes the summary and the report.
    pub shard: Option<Shard>,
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
    let cfg = SweepConfig {
        runs,
        jobs,
        shard: None,
    };
    montecarlo_sweep(scenario, variants, &cfg, out, options)
}

/// `testbed montecarlo` with sharding: computes (or reuses) this shard's runs,
/// one atomic result file each, saves the traces of run 0 when it is one of
/// them, and — when not sharded — writes `summary.json` and the report.
/// Returns the summary of the runs of this call (the shard's runs when sharded).
pub fn montecarlo_sweep(
    scenario: &Scenario,
    variants: &[Variant],
    cfg: &SweepConfig,
    out: &Path,
    options: &RunOptions,
) -> anyhow::Result<Summary> {
    let existed = out.exists();
    std::fs::create_dir_all(out.join("runs"))
        .with_context(|| format!("{}: cannot create", out.display()))?;
    write_scenario_copy(out, scenario)?;
    let swept = sweep_runs(scenario, variants, cfg, out, options);
    if swept.is_err() && !existed {
        // Nothing of a sweep that could not run stays behind.
        let _ = std::fs::remove_dir_all(out);
    }
    let indices = swept?;
    // Everything downstream is made from the result files as read back.
    let results: Vec<RunResult> = indices
        .iter()
        .map(|&k| read_run_result(&run_result_path(out, k)))
        .collect::<anyhow::Result<_>>()?;
    let summary = summary::summarize(&results);
    let mut args = vec!["testbed".to_string(), "montecarlo".to_string()];
    args.extend(scenario_arg(scenario));
    args.extend([
        "--runs".into(),
        cfg.runs.to_string(),
        "--estimators".into(),
        estimators_arg(variants),
        "--out".into(),
        out.display().to_string(),
    ]);
    args.extend(options_args(options));
    if cfg.shard.is_none() {
        report::write_provenance(
            out,
            &report::Provenance {
                kind: "montecarlo".into(),
                command: report::command_line(&args),
            },
        )?;
        write_json_atomic(&out.join("summary.json"), &summary)?;
        report::write_report_for(out, &results)?;
    }
    Ok(summary)
}

/// Computes (or reuses) the sweep's runs in parallel; returns their indices.
fn sweep_runs(
    scenario: &Scenario,
    variants: &[Variant],
    cfg: &SweepConfig,
    out: &Path,
    options: &RunOptions,
) -> anyhow::Result<Vec<u64>> {
    let indices: Vec<u64> = (0..cfg.runs as u64)
        .filter(|k| cfg.shard.is_none_or(|s| s.owns(*k)))
        .collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.jobs.max(1))
        .build()
        .context("cannot start the worker threads")?;
    let label = match cfg.shard {
        Some(s) => format!("shard {s}"),
        None => "montecarlo".to_string(),
    };
    let pb = progress(indices.len() as u64, &label);
    let done = AtomicUsize::new(0);
    let outcomes: Vec<anyhow::Result<()>> = pool.install(|| {
        indices
            .par_iter()
            .map(|&k| {
                let r = compute_run(scenario, variants, k, out, options);
                done.fetch_add(1, Ordering::Relaxed);
                pb.inc(1);
                r
            })
            .collect()
    });
    pb.finish_and_clear();
    outcomes.into_iter().collect::<anyhow::Result<()>>()?;
    Ok(indices)
}

/// Run `k` of a sweep: its result file, unless `out` already holds one of the same run
/// and scenario with every selected estimator (then it is reused); run 0 also saves
/// its traces.
fn compute_run(
    scenario: &Scenario,
    variants: &[Variant],
    k: u64,
    out: &Path,
    options: &RunOptions,
) -> anyhow::Result<()> {
    let path = run_result_path(out, k);
    let reusable = read_run_result(&path).ok().is_some_and(|r| {
        r.run == k
            && r.scenario == scenario.name
            && r.identity == runner::result_identity(scenario, "features", &options.settings())
            && variants
                .iter()
                .all(|v| r.estimators.iter().any(|(id, _)| id == v.id()))
    });
    if reusable {
        return Ok(());
    }
    let data = simulate_checked(scenario, k)?;
    let (res, traces) = runner::run_on_data(scenario, &data, variants, options);
    if k == 0 {
        write_traces(out, k, &traces)?;
    }
    write_json_atomic(&path, &res)
}

/// Reads one run's result file.
pub fn read_run_result(path: &Path) -> anyhow::Result<RunResult> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    serde_json::from_str(&text)
        .map_err(|e| anyhow::anyhow!("{}:{}: malformed run result: {e}", path.display(), e.line()))
}

/// The run results of one output folder.
#[derive(Clone, Debug, Default)]
pub struct LoadedResults {
    /// The results, sorted by run index.
    pub results: Vec<RunResult>,
    /// The file each result came from (same order).
    pub files: Vec<PathBuf>,
    /// Files that could not be read, with the reason (only with `skip_bad`).
    pub skipped: Vec<String>,
}

/// Reads every `runs/run_*.json` of a result folder. A file that cannot be read
/// or parsed, or whose run index disagrees with its name, is an error naming
/// the file (and the line), unless `skip_bad`, which lists it in `skipped`.
pub fn read_results_dir(dir: &Path, skip_bad: bool) -> anyhow::Result<LoadedResults> {
    let runs_dir = dir.join("runs");
    let entries = std::fs::read_dir(&runs_dir).map_err(|e| {
        BadInput(format!(
            "{}: not a result folder (cannot read {}: {e})",
            dir.display(),
            runs_dir.display()
        ))
    })?;
    let mut names: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("run_") && n.ends_with(".json"))
        })
        .collect();
    names.sort();
    let mut loaded = LoadedResults::default();
    for path in names {
        let stem_run = path
            .file_stem()
            .and_then(|s| s.to_str())
            .and_then(|s| s.strip_prefix("run_"))
            .and_then(|s| s.parse::<u64>().ok());
        let r = read_run_result(&path).and_then(|r| match stem_run {
            Some(k) if k == r.run => Ok(r),
            _ => Err(anyhow::anyhow!(
                "{}: holds run {} but its name says otherwise",
                path.display(),
                r.run
            )),
        });
        match r {
            Ok(r) => {
                loaded.results.push(r);
                loaded.files.push(path);
            }
            Err(e) if skip_bad => loaded.skipped.push(format!("{e:#}")),
            Err(e) => {
                return Err(BadInput(format!(
                    "{e:#} (pass --skip-bad to aggregate the other files)"
                ))
                .into());
            }
        }
    }
    Ok(loaded)
}

/// The run indices a folder's `summary.json` lists (`None` without one),
/// after checking it: a summary that cannot be read, or that lists runs the
/// folder's `runs/` does not hold, is an error naming it.
fn checked_summary_indices(dir: &Path, held: &[u64]) -> anyhow::Result<Option<Vec<u64>>> {
    let path = dir.join("summary.json");
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path)
        .map_err(|e| BadInput(format!("{}: cannot read: {e}", path.display())))?;
    let s: Summary = serde_json::from_str(&text).map_err(|e| {
        BadInput(format!(
            "{}:{}: malformed summary: {e} (delete it to rebuild it from runs/)",
            path.display(),
            e.line()
        ))
    })?;
    let missing: Vec<String> = s
        .run_indices
        .iter()
        .filter(|k| !held.contains(k))
        .map(|k| k.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(BadInput(format!(
            "{}: lists run(s) {} that {} does not hold (the summary disagrees with the run files)",
            path.display(),
            missing.join(", "),
            dir.join("runs").display()
        ))
        .into());
    }
    Ok(Some(s.run_indices))
}

/// `testbed report DIR`: redraws `report.md`, `report.html` and `figures/`
/// from the saved results of an output folder (the runs its `summary.json`
/// lists, or every run file when there is no summary). Results of different
/// experiments, or a summary that disagrees with the run files, are refused.
pub fn report(dir: &Path) -> anyhow::Result<report::ReportFiles> {
    let (merged, _) = merge_results(&[dir.to_path_buf()], false)?;
    let held: Vec<u64> = merged.keys().copied().collect();
    let indices = checked_summary_indices(dir, &held)?;
    let results: Vec<RunResult> = merged
        .into_values()
        .map(|(r, _, _)| r)
        .filter(|r| indices.as_ref().is_none_or(|ix| ix.contains(&r.run)))
        .collect();
    if results.is_empty() {
        return Err(BadInput(format!("{}: no run results to report on", dir.display())).into());
    }
    report::write_report_for(dir, &results)
}

fn same_dir(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// What `testbed aggregate` did.
#[derive(Clone, Debug)]
pub struct Aggregated {
    /// The merged summary.
    pub summary: Summary,
    /// Result files skipped as unreadable (with `skip_bad`), with the reason.
    pub skipped: Vec<String>,
}

/// `testbed aggregate DIR... --out OUT`: merges the run results of several
/// result folders (e.g. the shards of a sweep) into `OUT`: the result files,
/// `summary.json`, the traces of the lowest run that has them, and the report.
/// The same run in two folders must hold the same result; runs of different
/// scenarios cannot be merged. A malformed result file is an error naming it,
/// unless `skip_bad`.
pub fn aggregate(dirs: &[PathBuf], out: &Path, skip_bad: bool) -> anyhow::Result<Aggregated> {
    if dirs.is_empty() {
        return Err(BadInput("aggregate: give at least one result folder".into()).into());
    }
    crate::output_dir::check_path(out)?;
    let (merged, skipped) = merge_results(dirs, skip_bad)?;
    if merged.is_empty() {
        return Err(BadInput("aggregate: no run results found".into()).into());
    }
    for dir in dirs {
        let held: Vec<u64> = read_results_dir(dir, true)?
            .results
            .iter()
            .map(|r| r.run)
            .collect();
        checked_summary_indices(dir, &held)?;
    }
    if !dirs.iter().any(|d| same_dir(d, out)) {
        let stale: Vec<String> = read_results_dir(out, true)
            .map(|l| l.results)
            .unwrap_or_default()
            .iter()
            .filter(|r| !merged.contains_key(&r.run))
            .map(|r| r.run.to_string())
            .collect();
        if !stale.is_empty() {
            return Err(BadInput(format!(
                "--out {}: already holds run(s) {} that are not among the merged results; use an empty folder",
                out.display(),
                stale.join(", ")
            ))
            .into());
        }
    }
    std::fs::create_dir_all(out.join("runs"))
        .with_context(|| format!("{}: cannot create", out.display()))?;
    for (k, (_, file, bytes)) in &merged {
        let dest = run_result_path(out, *k);
        if !same_dir(file, &dest) {
            write_atomic(&dest, bytes)?;
        }
    }
    // The scenario copy and the traces of the lowest run that has them.
    if let Some(src) = dirs.iter().find(|d| d.join("scenario.toml").exists())
        && !same_dir(src, out)
    {
        let text = std::fs::read(src.join("scenario.toml"))
            .with_context(|| format!("{}: cannot read", src.join("scenario.toml").display()))?;
        write_atomic(&out.join("scenario.toml"), &text)?;
    }
    copy_lowest_traces(dirs, out, merged.keys())?;
    let mut args = vec!["testbed".to_string(), "aggregate".to_string()];
    args.extend(dirs.iter().map(|d| d.display().to_string()));
    args.extend(["--out".into(), out.display().to_string()]);
    if skip_bad {
        args.push("--skip-bad".into());
    }
    report::write_provenance(
        out,
        &report::Provenance {
            kind: "aggregate".into(),
            command: report::command_line(&args),
        },
    )?;
    let results: Vec<RunResult> = merged.into_values().map(|(r, _, _)| r).collect();
    let summary = summary::summarize(&results);
    write_json_atomic(&out.join("summary.json"), &summary)?;
    report::write_report_for(out, &results)?;
    Ok(Aggregated { summary, skipped })
}

/// Run index → the result, the file it came from and the file's bytes.
type MergedResults = std::collections::BTreeMap<u64, (RunResult, PathBuf, Vec<u8>)>;

/// The run results of every folder, one per run index, and the files skipped as
/// unreadable (with `skip_bad`). A run found twice must hold the same bytes, and every
/// run the same scenario with the same settings (the same identity).
fn merge_results(dirs: &[PathBuf], skip_bad: bool) -> anyhow::Result<(MergedResults, Vec<String>)> {
    let mut merged = MergedResults::default();
    let mut skipped = Vec::new();
    let mut scenario_of: Option<(String, PathBuf)> = None;
    let mut identity_of: Option<(String, Vec<String>, PathBuf)> = None;
    for dir in dirs {
        let loaded = read_results_dir(dir, skip_bad)?;
        skipped.extend(loaded.skipped);
        for (r, file) in loaded.results.into_iter().zip(loaded.files) {
            let bytes =
                std::fs::read(&file).with_context(|| format!("{}: cannot read", file.display()))?;
            match &scenario_of {
                Some((name, first)) if *name != r.scenario => {
                    return Err(BadInput(format!(
                        "{}: scenario `{}` differs from `{name}` of {}",
                        file.display(),
                        r.scenario,
                        first.display()
                    ))
                    .into());
                }
                None => scenario_of = Some((r.scenario.clone(), file.clone())),
                _ => {}
            }
            let mut ids: Vec<String> = r.estimators.iter().map(|(id, _)| id.clone()).collect();
            ids.sort();
            match &identity_of {
                Some((identity, _, first)) if *identity != r.identity => {
                    return Err(BadInput(format!(
                        "{}: a different experiment from {} (scenario content, camera or settings differ: identity {} vs {})",
                        file.display(),
                        first.display(),
                        if r.identity.is_empty() { "none" } else { &r.identity },
                        if identity.is_empty() { "none" } else { identity }
                    ))
                    .into());
                }
                Some((_, first_ids, first)) if *first_ids != ids => {
                    return Err(BadInput(format!(
                        "{}: estimators {} differ from {} of {}",
                        file.display(),
                        ids.join(","),
                        first_ids.join(","),
                        first.display()
                    ))
                    .into());
                }
                None => identity_of = Some((r.identity.clone(), ids, file.clone())),
                _ => {}
            }
            if let Some((_, other, other_bytes)) = merged.get(&r.run) {
                if *other_bytes != bytes {
                    return Err(BadInput(format!(
                        "run {} is in both {} and {} with different results",
                        r.run,
                        other.display(),
                        file.display()
                    ))
                    .into());
                }
                continue;
            }
            merged.insert(r.run, (r, file, bytes));
        }
    }
    Ok((merged, skipped))
}

/// Copies into `out/traces/` the traces of the lowest of `runs` that has any, from the
/// first folder that has them (nothing to copy when that folder is `out`).
fn copy_lowest_traces<'a>(
    dirs: &[PathBuf],
    out: &Path,
    runs: impl Iterator<Item = &'a u64>,
) -> anyhow::Result<()> {
    for k in runs {
        for dir in dirs {
            let prefix = format!("run_{k:05}_");
            let Ok(entries) = std::fs::read_dir(dir.join("traces")) else {
                continue;
            };
            let files: Vec<PathBuf> = entries
                .flatten()
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with(&prefix) && n.ends_with(".csv"))
                })
                .collect();
            if files.is_empty() {
                continue;
            }
            if !same_dir(dir, out) {
                for f in files {
                    let bytes = std::fs::read(&f)
                        .with_context(|| format!("{}: cannot read", f.display()))?;
                    write_atomic(
                        &out.join("traces").join(f.file_name().expect("a file")),
                        &bytes,
                    )?;
                }
            }
            return Ok(());
        }
    }
    Ok(())
}

/// Output format of `testbed export`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExportFormat {
    /// The simulator's EuRoC/ASL folder (`mav0/`), TUM ground truth, landmarks, features.
    Euroc,
    /// The EuRoC folder in the TUM-VI variant: the ground truth in
    /// `mav0/mocap0` (pose only); the lens is the scenario's (TUM-VI's is
    /// equidistant).
    TumVi,
    /// TUM ground truth plus every estimator's TUM and ov_eval trajectories.
    Tum,
    /// A rosbag2 folder (MCAP) of the rendered EuRoC export ([`crate::ros2`]).
    Ros2,
}

impl std::str::FromStr for ExportFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "euroc" => Ok(Self::Euroc),
            "tum-vi" => Ok(Self::TumVi),
            "tum" => Ok(Self::Tum),
            "ros2" => Ok(Self::Ros2),
            _ => Err(format!(
                "--format: expected euroc, tum-vi, tum or ros2, got `{s}`"
            )),
        }
    }
}

/// `testbed export`: the simulated dataset (`euroc`, with rendered images in
/// `mav0/cam{i}/data/` when `camera` is `Rendered`) or ground truth and the
/// estimators' trajectories (`tum`: `groundtruth.txt`, `traj_<id>.txt`,
/// `traj_<id>_cov.txt`), ready for `evo_ape tum` and OpenVINS' ov_eval.
/// [`export_with`] with depth images (rendered datasets).
pub fn export(
    scenario: &Scenario,
    format: ExportFormat,
    variants: &[Variant],
    seed: u64,
    out: &Path,
    camera: CameraSource,
) -> anyhow::Result<()> {
    export_with(scenario, format, variants, seed, out, camera, true)
}

/// [`export`]; `depth` = false leaves the rendered depth out (`--no-depth`).
pub fn export_with(
    scenario: &Scenario,
    format: ExportFormat,
    variants: &[Variant],
    seed: u64,
    out: &Path,
    camera: CameraSource,
    depth: bool,
) -> anyhow::Result<()> {
    match format {
        ExportFormat::Euroc | ExportFormat::TumVi => {
            let opts = crate::dataset::DatasetExport {
                rendered: camera == CameraSource::Rendered,
                depth,
                layout: if format == ExportFormat::TumVi {
                    sim::export::GroundTruthLayout::TumVi
                } else {
                    sim::export::GroundTruthLayout::Euroc
                },
                ..Default::default()
            };
            crate::dataset::export_dataset(scenario, seed, out, &opts)?;
            write_scenario_copy(out, scenario)
        }
        ExportFormat::Ros2 => export_ros2(scenario, seed, out),
        ExportFormat::Tum => {
            let (data, _, traces, _) = simulate_and_estimate(
                scenario,
                variants,
                seed,
                camera,
                false,
                &RunOptions::default(),
            )?;
            std::fs::create_dir_all(out)
                .with_context(|| format!("{}: cannot create", out.display()))?;
            write_scenario_copy(out, scenario)?;
            write_trajectories(out, &data, &traces)
        }
    }
}

/// `testbed export --format ros2`: the rendered EuRoC export (no depth) in
/// a temporary folder `out/.euroc-for-bag`, read back and written as the
/// rosbag2 folder `out` ([`crate::ros2::write_bag`]), then removed.
fn export_ros2(scenario: &Scenario, seed: u64, out: &Path) -> anyhow::Result<()> {
    let tmp = out.join(".euroc-for-bag");
    let opts = crate::dataset::DatasetExport {
        rendered: true,
        depth: false,
        ..Default::default()
    };
    crate::dataset::export_dataset(scenario, seed, &tmp, &opts)?;
    let ds = crate::dataset::read_dataset(&tmp).map_err(|e| anyhow::anyhow!("{e}"))?;
    crate::ros2::write_bag(&ds, out)?;
    std::fs::remove_dir_all(&tmp).with_context(|| format!("{}: cannot remove", tmp.display()))?;
    write_scenario_copy(out, scenario)
}

/// `testbed run --dataset DIR`: reads the EuRoC / TUM-VI folder `dir`
/// ([`crate::dataset::read_dataset`]; a bad folder is [`BadInput`]), runs
/// `variants` on it ([`crate::dataset::run_dataset`], `scenario` gives the
/// estimator's configuration) and writes the usual outputs: the ground
/// truth (`groundtruth.txt`, when the folder has one) and trajectories on
/// the dataset's clock, the run's result file and traces, the summary and
/// the report.
pub fn run_dataset(
    dir: &Path,
    scenario: &Scenario,
    variants: &[Variant],
    out: &Path,
    options: &crate::dataset::DatasetOptions,
) -> anyhow::Result<Summary> {
    let ds = crate::dataset::read_dataset(dir).map_err(|e| BadInput(e.to_string()))?;
    let run = crate::dataset::run_dataset(&ds, scenario, variants, options).map_err(|e| {
        match e.downcast_ref::<crate::dataset::DatasetError>() {
            Some(de) => BadInput(de.to_string()).into(),
            None => e,
        }
    })?;
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    write_scenario_copy(out, scenario)?;
    if !run.ground_truth.is_empty() {
        metrics::write_tum(&out.join("groundtruth.txt"), &run.ground_truth)?;
    }
    for t in &run.traces {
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
    let path = run_result_path(out, 0);
    write_json_atomic(&path, &run.result)?;
    write_traces(out, 0, &run.scored)?;
    let mut args = vec!["testbed".to_string(), "run".to_string()];
    args.extend(scenario_arg(scenario));
    args.extend([
        "--dataset".into(),
        dir.display().to_string(),
        "--estimators".into(),
        estimators_arg(variants),
        "--out".into(),
        out.display().to_string(),
    ]);
    if options.init == crate::dataset::InitMode::GroundTruth {
        args.extend(["--init".into(), "ground-truth".into()]);
    }
    finish_run(out, &path, &args)
}

/// `testbed simulate`: writes the EuRoC folder, TUM ground truth, landmarks and features.
pub fn simulate(scenario: &Scenario, seed: u64, out: &Path) -> anyhow::Result<()> {
    let data = simulate_checked(scenario, seed)?;
    // With `[faults]` the IMU and camera files are the faulty log the
    // estimators are fed, `faults.csv` its truth; the ground truth is clean.
    match &data.delivered {
        Some(d) => sim::export::write_faulty_dataset(
            &data.sim,
            &data.imu,
            &d.imu,
            &d.camera_frames,
            &d.log,
            out,
        ),
        None => sim::export::write_dataset(&data.sim, &data.imu, &data.sim.camera_frames(), out),
    }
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
        "{:<16} {:>10} {:>10} {:>9} {:>9} {:>15} {:>7} {:>6} {:>9} {:>8} {:>9} {:>6} {:>5}\n",
        "estimator",
        "rmse_pos_m",
        "rmse_ori°",
        "nees_pos",
        "nees_ori",
        "nees_band",
        "inside",
        "sharp",
        "final_m",
        "drift%",
        "frame_ms",
        "loops",
        "div"
    ));
    for (id, e) in &s.estimators {
        out.push_str(&format!(
            "{:<16} {:>10.3} {:>10.3} {:>9.2} {:>9.2} {:>15} {:>7.3} {:>6} {:>9.3} {:>8.3} {:>9.3} {:>6.0} {:>5}\n",
            id,
            e.rmse_pos_m,
            e.rmse_ori_deg,
            e.nees_pos,
            e.nees_ori,
            format!("[{:.2}, {:.2}]", e.nees_band[0], e.nees_band[1]),
            e.nees_inside_fraction,
            match e.nees_consistent {
                Some(true) => "pass",
                Some(false) => "FAIL",
                None => "-",
            },
            e.final_pos_err_m,
            e.drift_pct,
            e.mean_frame_ms,
            e.loop_closures,
            e.diverged_runs
        ));
    }
    for (id, e) in &s.estimators {
        for w in &e.warnings {
            out.push_str(&format!("warning: {id}: {w}\n"));
        }
        for f in &e.failures {
            out.push_str(&format!(
                "failed: {id}: run {} at {:.2} s: {}\n",
                f.run, f.at_s, f.reason
            ));
        }
        if let Some(m) = &e.moving_objects {
            let moving = if m.moving.fed == 0 {
                "no observation on moving objects".to_string()
            } else {
                format!(
                    "{:.1} % of {} observations on moving objects used ({:.1} % χ²-rejected)",
                    m.moving.used_pct(),
                    m.moving.fed,
                    m.moving.rejected_pct()
                )
            };
            out.push_str(&format!(
                "moving objects: {id}: {moving}, objects at rest {:.1} % used, static world {:.1} % used\n",
                m.resting.used_pct(),
                m.world.used_pct()
            ));
        }
    }
    if !s.faults_injected.is_empty() {
        let list = |m: &std::collections::BTreeMap<String, u64>| {
            m.iter()
                .filter(|(_, n)| **n > 0)
                .map(|(k, n)| format!("{k} {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        out.push_str(&format!(
            "faults injected: {}
",
            list(&s.faults_injected)
        ));
        for (id, e) in &s.estimators {
            out.push_str(&format!(
                "faults: {id}: diverged {}/{}; refused {}\n",
                e.diverged,
                s.runs,
                list(&e.input_rejects)
            ));
        }
    }
    out
}
