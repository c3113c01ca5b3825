//! `testbed`: simulate, estimate, score and benchmark the Schmidt-MSCKF.
//!
//! Exit codes: 0 success, 2 bad input (scenario file, arguments), 1 anything else.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use estimator::Variant;
use testbed::commands;
use testbed::scenario::Scenario;

/// The system allocator, counting allocations for `bench estimator`.
#[global_allocator]
static GLOBAL: &stats_alloc::StatsAlloc<std::alloc::System> =
    &testbed::alloc_count::INSTRUMENTED_SYSTEM;

#[derive(Parser)]
#[command(name = "testbed", version, about = "Schmidt-MSCKF simulation test bed")]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Lift the size limits a scenario is checked against before any work
    /// (run length, IMU samples, landmarks, features, memory: see
    /// `testbed::scenario::SizeLimits`), for machines big enough.
    #[arg(long, global = true)]
    allow_large: bool,
}

/// `--allow-large`, set once from the command line.
static ALLOW_LARGE: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

#[derive(Subcommand)]
enum Command {
    /// One run of the estimators on a scenario (the built-in quick_loop when none is given).
    Run(RunArgs),
    /// Renders the scenario's camera images (PNG), depth (16-bit PNG, mm) and
    /// camera poses in the EuRoC layout.
    Render(RenderArgs),
    /// Scores the visual front end against the rendered truth: KLT error,
    /// surviving outliers, track lifetimes, loop-detection precision and recall.
    AuditFrontend(AuditArgs),
    /// Monte-Carlo runs in parallel; writes one result file per run, summary.json and the report.
    Montecarlo(MontecarloArgs),
    /// Merges result folders (e.g. the shards of a sweep) into one summary and report.
    Aggregate(AggregateArgs),
    /// What each real-world error source of a scenario costs: a Monte-Carlo
    /// sweep with every error off, with each source alone and with all, and
    /// one table (sensor_errors.md).
    SensorErrors(SensorErrorsArgs),
    /// Redraws report.md, report.html and figures/ of an output folder from its saved results.
    Report {
        /// Output folder of `run`, `montecarlo` or `aggregate`.
        dir: PathBuf,
    },
    /// Exports a scenario: the EuRoC dataset, or TUM ground truth + the estimators' trajectories.
    Export(ExportArgs),
    /// Writes the simulated dataset (EuRoC folder, TUM ground truth, landmarks, features).
    Simulate(SimulateArgs),
    /// Benchmarks that print figures.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
}

// The arguments of each sub-command (their help is the variant's doc comment above,
// so these structs carry none).

/// `--force`, for every command that writes an `--out` folder.
#[derive(Args)]
struct ForceArg {
    /// Replace the output of another scenario or configuration in `--out`
    /// (removes what testbed wrote there first, so nothing stale remains).
    #[arg(long)]
    force: bool,
}

/// What the filters are told (the NEES sensitivity study), for `run` and `montecarlo`.
#[derive(Args)]
struct FilterArgs {
    /// Scales every noise σ the filters are told (IMU densities and random
    /// walks, pixel noise) by K; the simulation is unchanged. K > 1 makes the
    /// filter underconfident, K < 1 overconfident: the NEES sensitivity study.
    #[arg(long, default_value_t = 1.0, value_parser = parse_noise_scale)]
    filter_noise_scale: f64,
    /// Feature-level keyframes: store the keyframe image's own pixels
    /// (`reused`, correlated with the window's update as in a real image) or an
    /// independent measurement by a keyframe detector of its own (`independent`).
    #[arg(long, value_enum, default_value = "reused")]
    keyframe_pixels: testbed::keyframe_pixels::KeyframePixels,
    /// `off` switches the scenario's online calibration
    /// (`[estimator.calibration]`) off: the filters then trust the nominal
    /// calibration, on the same data (the negative control of a
    /// calibration study). `on` (default) runs the scenario as written.
    #[arg(long, value_enum, default_value = "on")]
    online_calibration: OnOff,
    /// Keep every `[[dynamic_objects]]` entry at its starting pose for the
    /// whole run (sets `[dynamics] frozen`): the same scene with nothing
    /// moving, the control of a moving-objects study.
    #[arg(long)]
    freeze_objects: bool,
    /// Diagnostic: evaluate the filters' Jacobians (measurement and
    /// propagation) at the simulation's true states (the "ideal EKF" of the
    /// consistency literature; residuals and means stay the filters'). A
    /// filter that is overconfident while this one is not is so because of
    /// where it linearizes. Simulated runs only.
    #[arg(long)]
    jacobians_at_truth: bool,
}

/// A switch on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum OnOff {
    On,
    Off,
}

/// The scenario as `FilterArgs` asks it to be run: with
/// `--online-calibration off` every `[estimator.calibration]` block is off
/// (their σ kept), so the output's identity and `scenario.toml` say so.
fn filtered_scenario(mut sc: Scenario, f: &FilterArgs) -> anyhow::Result<Scenario> {
    if f.online_calibration == OnOff::Off {
        sc.estimator.calibration = sc.estimator.calibration.all_off();
    }
    if f.freeze_objects {
        if sc.dynamic_objects.is_empty() {
            return Err(bad(format!(
                "--freeze-objects: scenario {} has no [[dynamic_objects]]",
                sc.name
            )));
        }
        sc.dynamics.frozen = true;
    }
    Ok(sc)
}

#[derive(Args)]
struct RunArgs {
    /// Scenario file (TOML). Omit for the built-in default scenario.
    scenario: Option<PathBuf>,
    /// Comma-separated estimator ids (msckf, full_loops, schmidt, exact_keyframes) or `all`.
    #[arg(long)]
    estimators: Option<String>,
    /// Run index: selects the noise streams derived from the scenario's seeds.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long, default_value = "out/run")]
    out: PathBuf,
    /// Camera feeding the estimators: the feature-level camera, or rendered
    /// images through the visual front end.
    #[arg(long, value_enum, default_value = "features")]
    camera: commands::CameraSource,
    /// With `--camera rendered`: score every loop-closure feature pair against the
    /// rendered truth and report what the update did with the false ones
    /// (`loop_truth.json`; renders depth too).
    #[arg(long)]
    loop_truth: bool,
    /// Run on an EuRoC ASL or TUM-VI dataset folder (`mav0/imu0`,
    /// `mav0/cam0[,cam1]`, optional `state_groundtruth_estimate0` or
    /// `mocap0`) instead of simulating: its images go through the front end;
    /// the scenario, if given, only sets the estimator's configuration.
    #[arg(long, conflicts_with_all = ["camera", "loop_truth", "seed"])]
    dataset: Option<PathBuf>,
    /// With `--dataset`: how the filter starts: the static initializer (the
    /// data must begin at rest) or the dataset's first ground-truth state.
    #[arg(long, value_enum, default_value = "static", requires = "dataset")]
    init: testbed::dataset::InitMode,
    #[command(flatten)]
    filter: FilterArgs,
    #[command(flatten)]
    force: ForceArg,
}

#[derive(Args)]
struct RenderArgs {
    /// Scenario file (TOML). Omit for the built-in default scenario.
    scenario: Option<PathBuf>,
    /// Number of frames (default: all).
    #[arg(long)]
    frames: Option<usize>,
    /// Run index selecting the noise streams.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    force: ForceArg,
}

#[derive(Args)]
struct AuditArgs {
    /// Scenario file (TOML). Omit for the built-in default scenario.
    scenario: Option<PathBuf>,
    /// Run index selecting the noise streams.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Audit only the first this-many seconds.
    #[arg(long)]
    duration_s: Option<f64>,
    /// Audit the run with `[rendering]` at its default, with the scenario's profile, and
    /// with each of the profile's effects alone; print the figures as a Markdown table.
    #[arg(long)]
    by_effect: bool,
}

/// `--runs` and `--jobs` of a sweep (`montecarlo`, `sensor-errors`).
#[derive(Args)]
struct SweepArgs {
    /// Number of runs (default: the scenario's `montecarlo.runs`; per
    /// variant for `sensor-errors`).
    #[arg(long)]
    runs: Option<usize>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    jobs: Option<usize>,
}

#[derive(Args)]
struct MontecarloArgs {
    /// Scenario file (TOML).
    scenario: PathBuf,
    #[command(flatten)]
    sweep: SweepArgs,
    /// Comma-separated estimator ids or `all`.
    #[arg(long)]
    estimators: Option<String>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Only this shard's runs, `K/N` with 0-based K (run k belongs to shard k mod N):
    /// writes result files only; merge the shards with `testbed aggregate`.
    #[arg(long)]
    shard: Option<commands::Shard>,
    #[command(flatten)]
    filter: FilterArgs,
    #[command(flatten)]
    force: ForceArg,
}

#[derive(Args)]
struct SensorErrorsArgs {
    /// Scenario file (TOML) with `[imu.errors]` / `[cameras.errors]` tables.
    scenario: PathBuf,
    #[command(flatten)]
    sweep: SweepArgs,
    /// Comma-separated estimator ids or `all`.
    #[arg(long)]
    estimators: Option<String>,
    /// Output folder (one sub-folder per variant under `sources/`).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    force: ForceArg,
}

#[derive(Args)]
struct AggregateArgs {
    /// Result folders (each with a `runs/` folder).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Output folder (may be one of the inputs).
    #[arg(long)]
    out: PathBuf,
    /// Skip unreadable result files (named on stderr) instead of failing.
    #[arg(long)]
    skip_bad: bool,
}

#[derive(Args)]
struct ExportArgs {
    /// Scenario file (TOML). Omit for the built-in default scenario.
    scenario: Option<PathBuf>,
    /// `euroc` (the simulated dataset) or `tum` (ground truth and estimator trajectories, TUM and ov_eval).
    #[arg(long)]
    format: commands::ExportFormat,
    /// Comma-separated estimator ids or `all` (format tum).
    #[arg(long)]
    estimators: Option<String>,
    /// Run index selecting the noise streams.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// `rendered`: euroc gets the rendered PNG images; tum runs the estimators on them.
    #[arg(long, value_enum, default_value = "features")]
    camera: commands::CameraSource,
    /// With `--camera rendered`: leave the depth images (`mav0/depth{i}`) out.
    #[arg(long)]
    no_depth: bool,
    #[command(flatten)]
    force: ForceArg,
}

#[derive(Args)]
struct SimulateArgs {
    /// Scenario file (TOML). Omit for the built-in default scenario.
    scenario: Option<PathBuf>,
    /// Run index selecting the noise streams.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    force: ForceArg,
}

#[derive(Subcommand)]
enum BenchCommand {
    /// How much faster than real time the feature-level stream is simulated (one core).
    Sim {
        /// Scenario file (default: scenarios/vicon_loops.toml).
        #[arg(default_value = "scenarios/vicon_loops.toml")]
        scenario: PathBuf,
    },
    /// Per-frame estimator cost on a scenario (one core).
    Estimator {
        /// Scenario file (default: the built-in quick_loop).
        scenario: Option<PathBuf>,
        /// Comma-separated estimator ids or `all` (default): for example one
        /// estimator at a time under `valgrind --tool=callgrind`.
        #[arg(long)]
        estimators: Option<String>,
    },
    /// Per-image cost against the number of keyframes, Schmidt vs full EKF.
    Complexity {
        /// Also write the figures as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Comma-separated keyframe counts.
        #[arg(long)]
        n: Option<String>,
        /// Also time the same images with a stereo rig's full online
        /// calibration (29 states) in the active state, side by side.
        #[arg(long)]
        calibration: bool,
    },
    /// Frames per second of render + readback (752x480 and 1280x720, mono and stereo).
    Render {
        /// Frames rendered per configuration.
        #[arg(long, default_value_t = 60)]
        frames: usize,
        /// Also time this scenario's own world along its trajectory (`none` to skip).
        #[arg(long, default_value = "scenarios/vicon_loops.toml")]
        scenario: PathBuf,
    },
    /// The rendered pipeline's real-time factor: render alone, with the front
    /// end, with schmidt, with the four estimators in turn and on a thread each.
    Pipeline {
        /// Scenario file (default: scenarios/vicon_loops.toml).
        #[arg(default_value = "scenarios/vicon_loops.toml")]
        scenario: PathBuf,
        /// Seconds of the run timed.
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
    },
    /// Per-frame tracking cost and loop-query cost with 100 and 1,000 keyframes (one core).
    Frontend {
        /// Scenario file (default: scenarios/vicon_loops.toml).
        #[arg(default_value = "scenarios/vicon_loops.toml")]
        scenario: PathBuf,
        /// Frames rendered and tracked.
        #[arg(long, default_value_t = 100)]
        frames: usize,
    },
}

/// Bad input (exit code 2): the message on one line.
fn bad(msg: impl std::fmt::Display) -> anyhow::Error {
    commands::BadInput(msg.to_string()).into()
}

fn load(path: Option<&PathBuf>) -> anyhow::Result<Scenario> {
    let limits = if ALLOW_LARGE.load(std::sync::atomic::Ordering::Relaxed) {
        testbed::scenario::SizeLimits::unlimited()
    } else {
        testbed::scenario::SizeLimits::default()
    };
    Scenario::load_or_builtin_with_limits(path.map(|p| p.as_path()), &limits).map_err(bad)
}

fn estimators(list: Option<&str>) -> anyhow::Result<Vec<Variant>> {
    commands::parse_estimators(list).map_err(bad)
}

/// Readies `out` for `command` on `sc` with `details` (the options that
/// decide what it writes), before any computation: see `testbed::output_dir`.
fn prepare_out(
    out: &Path,
    command: &str,
    sc: &Scenario,
    details: String,
    force: bool,
) -> anyhow::Result<testbed::output_dir::OutputIdentity> {
    let id = testbed::output_dir::OutputIdentity::new(command, sc, &details);
    testbed::output_dir::prepare(out, &id, sc, force)?;
    Ok(id)
}

/// The estimator ids, comma-separated (part of an output's identity).
fn ids(variants: &[Variant]) -> String {
    variants
        .iter()
        .map(|v| v.id())
        .collect::<Vec<_>>()
        .join(",")
}

/// Most runs a sweep may ask for (each is a result file; a typo such as
/// `--runs 18446744073709551615` must not start).
const MAX_RUNS: usize = 1_000_000;

/// Prints where the summary and the report of `out` went.
fn print_wrote_summary(out: &Path) {
    println!(
        "wrote {} and {}",
        out.join("summary.json").display(),
        out.join("report.html").display()
    );
}

/// `--filter-noise-scale`: a finite number above zero.
fn parse_noise_scale(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(k) if k.is_finite() && k > 0.0 => Ok(k),
        _ => Err(format!("expected a finite number above 0, got `{s}`")),
    }
}

fn run_options(f: &FilterArgs) -> testbed::runner::RunOptions {
    testbed::runner::RunOptions {
        filter_noise_scale: f.filter_noise_scale,
        keyframe_pixels: f.keyframe_pixels,
        jacobians_at_truth: f.jacobians_at_truth,
        ..Default::default()
    }
}

/// `run --dataset DIR`.
fn run_dataset(a: RunArgs, dir: &Path) -> anyhow::Result<()> {
    let mut sc = filtered_scenario(load(a.scenario.as_ref())?, &a.filter)?;
    let variants = estimators(a.estimators.as_deref())?;
    if a.filter.filter_noise_scale != 1.0 {
        return Err(bad("--filter-noise-scale: not available with --dataset"));
    }
    if a.filter.jacobians_at_truth {
        return Err(bad(
            "--jacobians-at-truth: not available with --dataset (it needs the simulation's true states)",
        ));
    }
    let name = dir
        .canonicalize()
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| dir.display().to_string());
    sc.name = format!("dataset {name}");
    let id = prepare_out(
        &a.out,
        "run",
        &sc,
        format!(
            "dataset={};estimators={};init={:?}",
            dir.display(),
            ids(&variants),
            a.init
        ),
        a.force.force,
    )?;
    let options = testbed::dataset::DatasetOptions {
        init: a.init,
        ..Default::default()
    };
    let s = commands::run_dataset(dir, &sc, &variants, &a.out, &options)?;
    testbed::output_dir::finish(&a.out, &id)?;
    print!("{}", commands::format_summary(&s));
    print_wrote_summary(&a.out);
    Ok(())
}

fn run(a: RunArgs) -> anyhow::Result<()> {
    if let Some(dir) = a.dataset.clone() {
        return run_dataset(a, &dir);
    }
    let sc = filtered_scenario(load(a.scenario.as_ref())?, &a.filter)?;
    let variants = estimators(a.estimators.as_deref())?;
    if a.loop_truth && a.camera != commands::CameraSource::Rendered {
        return Err(bad("--loop-truth needs --camera rendered"));
    }
    let options = run_options(&a.filter);
    let id = prepare_out(
        &a.out,
        "run",
        &sc,
        format!(
            "camera={:?};estimators={};seed={};loop_truth={};settings={:?}",
            a.camera,
            ids(&variants),
            a.seed,
            a.loop_truth,
            options.settings()
        ),
        a.force.force,
    )?;
    let started = std::time::Instant::now();
    let s = commands::run_with_camera(
        &sc,
        &variants,
        a.seed,
        &a.out,
        a.camera,
        a.loop_truth,
        &options,
    )?;
    let wall_s = started.elapsed().as_secs_f64();
    testbed::output_dir::finish(&a.out, &id)?;
    print!("{}", commands::format_summary(&s));
    if a.camera == commands::CameraSource::Rendered {
        // Simulation, rendering, front end and every estimator, end to end.
        println!(
            "rendered run: {:.1} s of data in {wall_s:.1} s wall ({:.2}x real time, {} estimator(s))",
            s.duration_s,
            s.duration_s / wall_s.max(1e-9),
            variants.len()
        );
    }
    print_wrote_summary(&a.out);
    Ok(())
}

fn render(a: RenderArgs) -> anyhow::Result<()> {
    let sc = load(a.scenario.as_ref())?;
    let id = prepare_out(
        &a.out,
        "render",
        &sc,
        format!("frames={:?}", a.frames),
        a.force.force,
    )?;
    let r = testbed::imaging::render_dataset(&sc, a.seed, a.frames, &a.out)?;
    testbed::output_dir::finish(&a.out, &id)?;
    println!(
        "rendered {} frames x {} camera(s) on {} in {:.1} s ({:.1} frames/s rendering); wrote {}",
        r.frames,
        r.cameras,
        r.adapter,
        r.total_s,
        r.frames as f64 / r.render_s.max(1e-9),
        a.out.display()
    );
    Ok(())
}

fn audit_frontend(a: AuditArgs) -> anyhow::Result<()> {
    let sc = load(a.scenario.as_ref())?;
    let data = testbed::runner::simulate(&sc, a.seed)?;
    if let Some(d) = a.duration_s
        && !(d.is_finite() && d > 0.0)
    {
        return Err(bad(format!(
            "--duration-s: {d} must be a positive number of seconds"
        )));
    }
    let profiles = if a.by_effect {
        testbed::rendered::audit::by_effect::effect_profiles(&sc.rendering)
    } else {
        vec![(String::new(), sc.rendering.clone())]
    };
    let mut rows = Vec::new();
    for (name, rendering) in profiles {
        let mut sc = sc.clone();
        sc.rendering = rendering;
        let mut opts = testbed::rendered::RenderedOptions::for_scenario(&sc);
        opts.duration_s = a.duration_s;
        let r = testbed::rendered::audit_frontend(&sc, &data, &opts, 5)?;
        if a.by_effect {
            println!("## {name}\n");
        }
        println!("{r}");
        rows.push((name, r));
    }
    if a.by_effect {
        println!(
            "\n{}",
            testbed::rendered::audit::by_effect::effect_table(&rows)
        );
    }
    Ok(())
}

fn montecarlo(a: MontecarloArgs) -> anyhow::Result<()> {
    let sc = filtered_scenario(load(Some(&a.scenario))?, &a.filter)?;
    let variants = estimators(a.estimators.as_deref())?;
    let cfg = sweep_config(&sc, &a.sweep, a.shard)?;
    let options = run_options(&a.filter);
    let id = prepare_out(
        &a.out,
        "montecarlo",
        &sc,
        format!(
            "estimators={};settings={:?}",
            ids(&variants),
            options.settings()
        ),
        a.force.force,
    )?;
    commands::check_no_stale_runs(&a.out, &cfg)?;
    let s = commands::montecarlo_sweep(&sc, &variants, &cfg, &a.out, &options)?;
    testbed::output_dir::finish(&a.out, &id)?;
    print!("{}", commands::format_summary(&s));
    match a.shard {
        Some(sh) => println!(
            "shard {sh}: wrote {} result files under {}; merge the shards with `testbed aggregate DIR... --out DIR`",
            s.runs,
            a.out.join("runs").display()
        ),
        None => print_wrote_summary(&a.out),
    }
    Ok(())
}

/// `--runs` (default: the scenario's), `--jobs` (default: every core) and
/// `--shard` of a sweep, checked.
fn sweep_config(
    sc: &Scenario,
    args: &SweepArgs,
    shard: Option<commands::Shard>,
) -> anyhow::Result<commands::SweepConfig> {
    let (runs, jobs) = (args.runs, args.jobs);
    if runs == Some(0) {
        return Err(bad("--runs: must be at least 1"));
    }
    let runs = runs.unwrap_or(sc.montecarlo.runs);
    if runs > MAX_RUNS {
        return Err(bad(format!("--runs: {runs} is more than {MAX_RUNS}")));
    }
    if jobs == Some(0) {
        return Err(bad("--jobs: must be at least 1"));
    }
    let jobs = jobs.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    Ok(commands::SweepConfig { runs, jobs, shard })
}

fn sensor_errors(a: SensorErrorsArgs) -> anyhow::Result<()> {
    let sc = load(Some(&a.scenario))?;
    let variants = estimators(a.estimators.as_deref())?;
    let cfg = sweep_config(&sc, &a.sweep, None)?;
    let runs = cfg.runs;
    let options = testbed::runner::RunOptions::default();
    let id = prepare_out(
        &a.out,
        "sensor-errors",
        &sc,
        format!("estimators={};runs={runs}", ids(&variants)),
        a.force.force,
    )?;
    let rows = testbed::sensor_errors::run(&sc, &variants, &cfg, &a.out, &options, a.force.force)?;
    testbed::output_dir::finish(&a.out, &id)?;
    print!("{}", testbed::sensor_errors::table(&sc, &rows));
    println!("wrote {}", a.out.join("sensor_errors.md").display());
    Ok(())
}

fn aggregate(a: AggregateArgs) -> anyhow::Result<()> {
    let agg = commands::aggregate(&a.dirs, &a.out, a.skip_bad)?;
    for s in &agg.skipped {
        eprintln!("warning: skipped {s}");
    }
    print!("{}", commands::format_summary(&agg.summary));
    print_wrote_summary(&a.out);
    Ok(())
}

fn report(dir: &Path) -> anyhow::Result<()> {
    let f = commands::report(dir)?;
    println!("wrote {} and {}", f.markdown.display(), f.html.display());
    Ok(())
}

fn export(a: ExportArgs) -> anyhow::Result<()> {
    let sc = load(a.scenario.as_ref())?;
    let variants = estimators(a.estimators.as_deref())?;
    let id = prepare_out(
        &a.out,
        "export",
        &sc,
        format!(
            "format={:?};camera={:?};estimators={}{}",
            a.format,
            a.camera,
            ids(&variants),
            if a.no_depth { ";no_depth" } else { "" }
        ),
        a.force.force,
    )?;
    if a.no_depth && a.camera != commands::CameraSource::Rendered {
        return Err(bad(
            "--no-depth needs --camera rendered (only rendered exports have depth)",
        ));
    }
    commands::export_with(
        &sc,
        a.format,
        &variants,
        a.seed,
        &a.out,
        a.camera,
        !a.no_depth,
    )?;
    testbed::output_dir::finish(&a.out, &id)?;
    println!("wrote {}", a.out.display());
    Ok(())
}

fn simulate(a: SimulateArgs) -> anyhow::Result<()> {
    let sc = load(a.scenario.as_ref())?;
    let id = prepare_out(&a.out, "simulate", &sc, String::new(), a.force.force)?;
    commands::simulate(&sc, a.seed, &a.out)?;
    testbed::output_dir::finish(&a.out, &id)?;
    println!("wrote {}", a.out.display());
    Ok(())
}

fn bench(which: BenchCommand) -> anyhow::Result<()> {
    match which {
        BenchCommand::Sim { scenario } => testbed::bench::sim(&load(Some(&scenario))?),
        BenchCommand::Estimator {
            scenario,
            estimators: list,
        } => testbed::bench::estimator(&load(scenario.as_ref())?, &estimators(list.as_deref())?),
        BenchCommand::Render { frames, scenario } => {
            if scenario.as_os_str() == "none" {
                testbed::imaging::bench_render(frames, None)
            } else {
                let sc = load(Some(&scenario))?;
                testbed::imaging::bench_render(frames, Some(&sc))
            }
        }
        BenchCommand::Pipeline { scenario, seconds } => {
            if !(seconds.is_finite() && seconds > 0.0) {
                return Err(bad(format!(
                    "--seconds: expected a number above 0, got {seconds}"
                )));
            }
            testbed::rendered::bench_pipeline(&load(Some(&scenario))?, seconds).map(|_| ())
        }
        BenchCommand::Frontend { scenario, frames } => {
            let b = testbed::rendered::bench_frontend(&load(Some(&scenario))?, frames)?;
            println!("{b}");
            Ok(())
        }
        BenchCommand::Complexity {
            json,
            n,
            calibration,
        } => {
            let ns = n
                .as_deref()
                .map(|s| {
                    s.split(',')
                        .map(|x| x.trim().parse::<usize>())
                        .collect::<Result<Vec<_>, _>>()
                })
                .transpose()
                .map_err(|e| bad(format!("--n: {e}")))?;
            testbed::bench::complexity(ns, json.as_deref(), calibration)
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    ALLOW_LARGE.store(cli.allow_large, std::sync::atomic::Ordering::Relaxed);
    let result = match cli.command {
        Command::Run(a) => run(a),
        Command::Render(a) => render(a),
        Command::AuditFrontend(a) => audit_frontend(a),
        Command::Montecarlo(a) => montecarlo(a),
        Command::Aggregate(a) => aggregate(a),
        Command::SensorErrors(a) => sensor_errors(a),
        Command::Report { dir } => report(&dir),
        Command::Export(a) => export(a),
        Command::Simulate(a) => simulate(a),
        Command::Bench { which } => bench(which),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<commands::BadInput>().is_some() => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
