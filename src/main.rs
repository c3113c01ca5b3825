//! `testbed`: simulate, estimate, score and benchmark the Schmidt-MSCKF.
//!
//! Exit codes: 0 success, 2 bad input (scenario file, arguments), 1 anything else.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use testbed::commands;
use testbed::scenario::{Scenario, ScenarioError};

#[derive(Parser)]
#[command(name = "testbed", version, about = "Schmidt-MSCKF simulation test bed")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// One run of the estimators on a scenario (the built-in quick_loop when none is given).
    Run {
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
    },
    /// Renders the scenario's camera images (PNG), depth (16-bit PNG, mm) and
    /// camera poses in the EuRoC layout.
    Render {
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
    },
    /// Scores the visual front end against the rendered truth: KLT error,
    /// surviving outliers, track lifetimes, loop-detection precision and recall.
    AuditFrontend {
        /// Scenario file (TOML). Omit for the built-in default scenario.
        scenario: Option<PathBuf>,
        /// Run index selecting the noise streams.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Audit only the first this-many seconds.
        #[arg(long)]
        duration_s: Option<f64>,
    },
    /// Monte-Carlo runs in parallel; writes one result file per run, summary.json and the report.
    Montecarlo {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// Number of runs (default: the scenario's `montecarlo.runs`).
        #[arg(long)]
        runs: Option<usize>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        jobs: Option<usize>,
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
    },
    /// Merges result folders (e.g. the shards of a sweep) into one summary and report.
    Aggregate {
        /// Result folders (each with a `runs/` folder).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output folder (may be one of the inputs).
        #[arg(long)]
        out: PathBuf,
        /// Skip unreadable result files (named on stderr) instead of failing.
        #[arg(long)]
        skip_bad: bool,
    },
    /// Redraws report.md, report.html and figures/ of an output folder from its saved results.
    Report {
        /// Output folder of `run`, `montecarlo` or `aggregate`.
        dir: PathBuf,
    },
    /// Exports a scenario: the EuRoC dataset, or TUM ground truth + the estimators' trajectories.
    Export {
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
    },
    /// Writes the simulated dataset (EuRoC folder, TUM ground truth, landmarks, features).
    Simulate {
        /// Scenario file (TOML). Omit for the built-in default scenario.
        scenario: Option<PathBuf>,
        /// Run index selecting the noise streams.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Benchmarks that print figures.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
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
    },
    /// Per-image cost against the number of keyframes, Schmidt vs full EKF.
    Complexity {
        /// Also write the figures as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Comma-separated keyframe counts.
        #[arg(long)]
        n: Option<String>,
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

fn load(path: Option<&PathBuf>) -> Result<Scenario, ScenarioError> {
    Scenario::load_or_builtin(path.map(|p| p.as_path()))
}

fn bad_input(msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(2)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run {
            scenario,
            estimators,
            seed,
            out,
            camera,
            loop_truth,
        } => {
            let sc = match load(scenario.as_ref()) {
                Ok(s) => s,
                Err(e) => return bad_input(e),
            };
            let variants = match commands::parse_estimators(estimators.as_deref()) {
                Ok(v) => v,
                Err(e) => return bad_input(e),
            };
            if loop_truth && camera != commands::CameraSource::Rendered {
                return bad_input("--loop-truth needs --camera rendered");
            }
            commands::run_with_camera(&sc, &variants, seed, &out, camera, loop_truth).map(|s| {
                print!("{}", commands::format_summary(&s));
                println!(
                    "wrote {} and {}",
                    out.join("summary.json").display(),
                    out.join("report.html").display()
                );
            })
        }
        Command::Render {
            scenario,
            frames,
            seed,
            out,
        } => match load(scenario.as_ref()) {
            Ok(sc) => testbed::imaging::render_dataset(&sc, seed, frames, &out).map(|r| {
                println!(
                    "rendered {} frames x {} camera(s) on {} in {:.1} s ({:.1} frames/s rendering); wrote {}",
                    r.frames,
                    r.cameras,
                    r.adapter,
                    r.total_s,
                    r.frames as f64 / r.render_s.max(1e-9),
                    out.display()
                )
            }),
            Err(e) => return bad_input(e),
        },
        Command::AuditFrontend {
            scenario,
            seed,
            duration_s,
        } => match load(scenario.as_ref()) {
            Ok(sc) => testbed::runner::simulate(&sc, seed).and_then(|data| {
                let mut opts = testbed::rendered::RenderedOptions::default();
                if duration_s.is_some() {
                    opts.duration_s = duration_s;
                }
                testbed::rendered::audit_frontend(&sc, &data, &opts, 5).map(|r| println!("{r}"))
            }),
            Err(e) => return bad_input(e),
        },
        Command::Montecarlo {
            scenario,
            runs,
            jobs,
            estimators,
            out,
            shard,
        } => {
            let sc = match load(Some(&scenario)) {
                Ok(s) => s,
                Err(e) => return bad_input(e),
            };
            let variants = match commands::parse_estimators(estimators.as_deref()) {
                Ok(v) => v,
                Err(e) => return bad_input(e),
            };
            if runs == Some(0) {
                return bad_input("--runs: must be at least 1");
            }
            let runs = runs.unwrap_or(sc.montecarlo.runs);
            let jobs = jobs.unwrap_or_else(|| {
                std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1)
            });
            let cfg = commands::SweepConfig { runs, jobs, shard };
            commands::montecarlo_sweep(&sc, &variants, &cfg, &out, &Default::default()).map(|s| {
                print!("{}", commands::format_summary(&s));
                match shard {
                    Some(sh) => println!(
                        "shard {sh}: wrote {} result files under {}; merge the shards with `testbed aggregate DIR... --out DIR`",
                        s.runs,
                        out.join("runs").display()
                    ),
                    None => println!(
                        "wrote {} and {}",
                        out.join("summary.json").display(),
                        out.join("report.html").display()
                    ),
                }
            })
        }
        Command::Aggregate {
            dirs,
            out,
            skip_bad,
        } => commands::aggregate(&dirs, &out, skip_bad).map(|a| {
            for s in &a.skipped {
                eprintln!("warning: skipped {s}");
            }
            print!("{}", commands::format_summary(&a.summary));
            println!(
                "wrote {} and {}",
                out.join("summary.json").display(),
                out.join("report.html").display()
            );
        }),
        Command::Report { dir } => commands::report(&dir).map(|f| {
            println!("wrote {} and {}", f.markdown.display(), f.html.display());
        }),
        Command::Export {
            scenario,
            format,
            estimators,
            seed,
            out,
            camera,
        } => {
            let sc = match load(scenario.as_ref()) {
                Ok(s) => s,
                Err(e) => return bad_input(e),
            };
            let variants = match commands::parse_estimators(estimators.as_deref()) {
                Ok(v) => v,
                Err(e) => return bad_input(e),
            };
            commands::export(&sc, format, &variants, seed, &out, camera)
                .map(|_| println!("wrote {}", out.display()))
        }
        Command::Simulate {
            scenario,
            seed,
            out,
        } => {
            let sc = match load(scenario.as_ref()) {
                Ok(s) => s,
                Err(e) => return bad_input(e),
            };
            commands::simulate(&sc, seed, &out).map(|_| println!("wrote {}", out.display()))
        }
        Command::Bench { which } => match which {
            BenchCommand::Sim { scenario } => match load(Some(&scenario)) {
                Ok(sc) => testbed::bench::sim(&sc),
                Err(e) => return bad_input(e),
            },
            BenchCommand::Estimator { scenario } => match load(scenario.as_ref()) {
                Ok(sc) => testbed::bench::estimator(&sc),
                Err(e) => return bad_input(e),
            },
            BenchCommand::Render { frames, scenario } => {
                if scenario.as_os_str() == "none" {
                    testbed::imaging::bench_render(frames, None)
                } else {
                    match Scenario::load(&scenario) {
                        Ok(sc) => testbed::imaging::bench_render(frames, Some(&sc)),
                        Err(e) => return bad_input(e),
                    }
                }
            }
            BenchCommand::Frontend { scenario, frames } => match load(Some(&scenario)) {
                Ok(sc) => testbed::rendered::bench_frontend(&sc, frames).map(|b| println!("{b}")),
                Err(e) => return bad_input(e),
            },
            BenchCommand::Complexity { json, n } => {
                let ns = match n
                    .as_deref()
                    .map(|s| {
                        s.split(',')
                            .map(|x| x.trim().parse::<usize>())
                            .collect::<Result<Vec<_>, _>>()
                    })
                    .transpose()
                {
                    Ok(v) => v,
                    Err(e) => return bad_input(format!("--n: {e}")),
                };
                testbed::bench::complexity(ns, json.as_deref())
            }
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<commands::BadInput>().is_some() => bad_input(e),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}
