//! The report's text: one function per section (overview, accuracy, consistency, the
//! run's traces and figures, scenario and seeds, how to reproduce), each a list of
//! [`Block`]s.

use std::collections::BTreeMap;
use std::path::Path;

use super::doc::Block;
use super::figures::NamedFigure;
use super::trace::TraceData;
use super::{FIGURES_DIR, PAPER_TABLE_I, Provenance, shell_quote};
use crate::metrics;
use crate::runner::{NEES_WARMUP_S, RunResult};
use crate::scenario::Scenario;
use crate::summary::Summary;

/// What the report's text is drawn from.
pub(super) struct ReportInputs<'a> {
    /// The output folder.
    pub dir: &'a Path,
    /// The summary of `results`.
    pub summary: &'a Summary,
    /// Estimator ids in the report's order.
    pub ids: &'a [String],
    /// The run results, by run index.
    pub results: &'a [RunResult],
    /// The traces of the lowest run that has them.
    pub traces: &'a [TraceData],
    /// The figures, in the report's order.
    pub figures: &'a [NamedFigure],
    /// Figure file name → (caption, SVG).
    pub rendered: &'a BTreeMap<String, (String, String)>,
    /// The scenario as run, parsed and as text.
    pub scenario: Option<&'a Scenario>,
    /// The same, as text.
    pub scenario_text: Option<&'a str>,
    /// How the results were made.
    pub provenance: Option<&'a Provenance>,
}

impl ReportInputs<'_> {
    /// The figure `name` as a block (`None` when it was not drawn).
    pub(super) fn figure(&self, name: &str) -> Option<Block> {
        self.rendered.get(name).map(|(caption, svg)| Block::Figure {
            path: format!("{FIGURES_DIR}/{name}"),
            caption: caption.clone(),
            svg: svg.clone(),
        })
    }
}

/// The report's blocks, below its title.
pub(super) fn build_blocks(r: &ReportInputs) -> Vec<Block> {
    let cameras = r.scenario.map(|sc| sc.cameras.len());
    let camera_word = camera_word(cameras);
    let mut b = vec![overview(r, &camera_word)];
    b.extend(warnings(r));
    b.extend(accuracy(r, cameras, &camera_word));
    b.extend(camera_input(r));
    b.extend(consistency(r));
    b.extend(r.figure("nees.svg"));
    b.extend(super::calibration::calibration_section(r));
    b.extend(super::moving::moving_objects_section(r));
    b.extend(super::faults::faults_section(r));
    b.extend(run_section(r));
    b.extend(scenario_and_seeds(r));
    b.extend(reproduce(r));
    b
}

/// "monocular", "stereo", "3 cameras", or "camera" when the scenario is unknown.
fn camera_word(cameras: Option<usize>) -> String {
    match cameras {
        Some(1) => "monocular".to_string(),
        Some(2) => "stereo".to_string(),
        Some(n) => format!("{n} cameras"),
        None => "camera".to_string(),
    }
}

/// The opening paragraph: scenario, runs, duration and distance, camera, alignment.
fn overview(r: &ReportInputs, camera_word: &str) -> Block {
    let (s, scenario) = (r.summary, r.scenario);
    Block::Para(format!(
        "Scenario **{}**{}: {} run(s) (run indices {}), {:.0} s and {:.0} m each, {} {} camera; alignment for the ATE table: `{}`; NEES time averages skip the first {:.0} s.",
        s.scenario,
        scenario
            .map(|sc| format!(" ({})", sc.description.trim_end_matches('.')))
            .unwrap_or_default(),
        s.runs,
        run_ranges(&s.run_indices),
        s.duration_s,
        s.distance_m,
        camera_word,
        s.camera,
        s.alignment,
        s.nees_warmup_s,
    ))
}

/// What a reader must know before trusting the figures, per estimator.
fn warnings(r: &ReportInputs) -> Vec<Block> {
    let items: Vec<String> = r
        .ids
        .iter()
        .flat_map(|id| {
            r.summary.estimators[id]
                .warnings
                .iter()
                .map(move |w| format!("**Warning** `{id}`: {w}"))
        })
        .collect();
    if items.is_empty() {
        Vec::new()
    } else {
        vec![Block::List(items)]
    }
}

/// The paper's Table I beside ours.
fn accuracy(r: &ReportInputs, cameras: Option<usize>, camera_word: &str) -> Vec<Block> {
    let (s, ids) = (r.summary, r.ids);
    let mut b = vec![Block::Heading(2, "Accuracy (the paper's Table I)".into())];
    let paper = |id: &str| PAPER_TABLE_I.iter().find(|p| p.0 == id);
    let mut rows = Vec::new();
    for id in ids {
        let e = &s.estimators[id];
        let ok_runs = s.runs - e.diverged_runs;
        let p = paper(id);
        rows.push(vec![
            format!("`{id}`"),
            pm(e.rmse_pos_m, e.rmse_pos_std_m, ok_runs),
            pm(e.rmse_ori_deg, e.rmse_ori_std_deg, ok_runs),
            f3(e.rmse_ori_unaligned_deg),
            f3(e.final_pos_err_m),
            format!("{:.3}", e.drift_pct),
            format!("{:.1}", e.loop_closures),
            format!("{:.1}", e.keyframes),
            format!("{}/{}", e.diverged_runs, s.runs),
            if e.frames_without_update_pct.is_nan() {
                "—".into()
            } else {
                format!(
                    "{:.1} (≤ {:.1} s)",
                    e.frames_without_update_pct, e.longest_without_update_s
                )
            },
            p.map(|p| p.1.to_string()).unwrap_or_default(),
            p.and_then(|p| p.2).map(f3).unwrap_or_else(|| "—".into()),
            p.and_then(|p| p.3).map(f3).unwrap_or_else(|| "—".into()),
        ]);
    }
    b.push(Block::Table(
        vec![
            "estimator".into(),
            "RMSE position (m, aligned)".into(),
            "RMSE orientation (°, aligned)".into(),
            "RMSE orientation (°, unaligned)".into(),
            "final error (m)".into(),
            "drift (%)".into(),
            "loop-closure frames".into(),
            "keyframes".into(),
            "diverged".into(),
            "frames without camera update (%)".into(),
            "paper".into(),
            "paper mono (m)".into(),
            "paper stereo (m)".into(),
        ],
        rows,
    ));
    b.push(Block::Para(format!(
        "Ours: mean ± standard deviation over the runs that did not diverge (see *Failed runs* below), after `{}` (position + yaw) alignment of the whole run, on simulated data with exact truth; the aligned orientation RMSE applies the alignment fitted to the positions to the orientations too (as `evo_ape -a` and ov_eval do), so a run whose positions drifted can show a large aligned figure while its orientation is good: the unaligned column is the filter's own error (its world is the truth world in simulation); loop closures = frames whose update used keyframe observations. Paper: Table I of Geneva et al., ICRA 2019 — RMSE position averaged over 10 runs of the real **Vicon loops** dataset (about 13 min of hand-held loops, keyframes every 2 s), aligned on the first two minutes. The numbers compare in spirit only, and best with the `vicon_loops` scenario; this scenario is {}, so the **{}** column is the one to read. VINS-Mono (monocular only) stands beside `exact_keyframes`: the paper's example of treating keyframe poses as perfect.",
        s.alignment,
        camera_word,
        if cameras == Some(1) { "paper mono" } else { "paper stereo" }
    )));
    b
}

/// The track lengths of the camera stream the estimators were fed.
fn camera_input(r: &ReportInputs) -> Vec<Block> {
    let s = r.summary;
    if s.tracks.is_empty() {
        return Vec::new();
    }
    let rows = s
        .tracks
        .iter()
        .enumerate()
        .map(|(c, t)| {
            vec![
                format!("cam{c}"),
                t.tracks.to_string(),
                format!("{:.1}", t.median),
                format!("{:.1}", t.p90),
                format!("{:.1}", t.mean),
                format!("{:.1}", 100.0 * t.single_frame_fraction),
            ]
        })
        .collect();
    vec![
        Block::Heading(2, "Camera input: feature tracks".into()),
        Block::Table(
            vec![
                "camera".into(),
                "tracks".into(),
                "median length (frames)".into(),
                "p90 (frames)".into(),
                "mean (frames)".into(),
                "one frame long (%)".into(),
            ],
            rows,
        ),
        Block::Para(format!(
            "How long an id stays reported frame after frame in the `{}` stream the estimators were fed (per run, then the mean over the runs); a KLT tracker, or OpenVINS's simulator, keeps a visible feature about 28 frames at 20 Hz.",
            s.camera
        )),
    ]
}

/// Monte-Carlo NEES against its χ² band, and the sharp check.
fn consistency(r: &ReportInputs) -> Vec<Block> {
    let (s, ids) = (r.summary, r.ids);
    let mut b = vec![Block::Heading(2, "Consistency (NEES)".into())];
    let mut rows = Vec::new();
    let ci = |c: &Option<crate::metrics::SharpNees>| {
        c.as_ref()
            .map(|c| format!("[{:.2}, {:.2}]", c.ci[0], c.ci[1]))
            .unwrap_or_else(|| "—".into())
    };
    let fraction = |c: &Option<crate::metrics::SharpNees>| {
        c.as_ref()
            .map(|c| format!("{:.2} (≥ {:.2})", c.inside_fraction, c.inside_floor))
            .unwrap_or_else(|| "—".into())
    };
    for id in ids {
        let e = &s.estimators[id];
        let inside = |v: f64| (e.nees_band[0]..=e.nees_band[1]).contains(&v);
        rows.push(vec![
            format!("`{id}`"),
            format!("{:.2}", e.nees_pos),
            format!("{:.2}", e.nees_ori),
            format!("[{:.2}, {:.2}]", e.nees_band[0], e.nees_band[1]),
            if inside(e.nees_pos) && inside(e.nees_ori) {
                "yes".into()
            } else {
                "no".into()
            },
            ci(&e.nees_sharp_pos),
            ci(&e.nees_sharp_ori),
            fraction(&e.nees_sharp_pos),
            fraction(&e.nees_sharp_ori),
            match e.nees_consistent {
                Some(true) => "**consistent**".into(),
                Some(false) => "**inconsistent**".into(),
                None => "— (one run)".into(),
            },
        ]);
    }
    b.push(Block::Table(
        vec![
            "estimator".into(),
            "NEES position".into(),
            "NEES orientation".into(),
            "95% band".into(),
            "inside".into(),
            "95% CI position".into(),
            "95% CI orientation".into(),
            "steps inside, position".into(),
            "steps inside, orientation".into(),
            "sharp check".into(),
        ],
        rows,
    ));
    b.push(Block::Para(format!(
        "Monte-Carlo average NEES (3 DoF, expected 3), averaged over time after the first {NEES_WARMUP_S:.0} s over {}; the band is the two-sided 95% χ² interval of the average over {} run(s) (the OpenVINS convention: conservative for a time average). The sharp check (`metrics::sharp`) asks that 3 lies inside the 95% confidence interval of the time average, computed from the runs' own time averages (independent batches, so it accounts for the errors' correlation in time), and that the fraction of time steps inside the per-step band reaches its floor (0.95 less 1.645 standard deviations of a binomial fraction over the steps' effective number, from their autocorrelation time). The filters were told {} noise; feature-level keyframes stored {} pixels.{}{}",
        s.estimators
            .values()
            .next()
            .map(|e| e.statistics_over.clone())
            .unwrap_or_else(|| "all runs".into()),
        s.runs,
        if s.filter_noise_scale == 1.0 {
            "the true".to_string()
        } else {
            format!("σ × {} of the true", s.filter_noise_scale)
        },
        s.keyframe_pixels.id(),
        if s.jacobians_at_truth {
            " **Diagnostic run**: every Jacobian (measurement and propagation) was evaluated at the true states (`--jacobians-at-truth`, the ideal filter), which no real filter can do."
        } else {
            ""
        },
        if s.runs == 1 {
            " A single run's band is wide and the sharp check needs two runs or more: run `testbed montecarlo` for a real consistency check."
        } else {
            ""
        }
    )));
    let failures: Vec<Vec<String>> = ids
        .iter()
        .flat_map(|id| {
            s.estimators[id].failures.iter().map(move |f| {
                vec![
                    format!("`{id}`"),
                    f.run.to_string(),
                    format!("{:.2}", f.at_s),
                    f.reason.clone(),
                ]
            })
        })
        .collect();
    if !failures.is_empty() {
        b.push(Block::Heading(3, "Failed runs".into()));
        b.push(Block::Para(
            "Every figure above is over the surviving runs of each estimator; these runs failed or diverged and are excluded.".into(),
        ));
        b.push(Block::Table(
            vec![
                "estimator".into(),
                "run".into(),
                "last frame (s)".into(),
                "why".into(),
            ],
            failures,
        ));
    }
    b
}

/// The run with traces: its ATE table, the evo check, its figures.
fn run_section(r: &ReportInputs) -> Vec<Block> {
    let (dir, traces, figures) = (r.dir, r.traces, r.figures);
    let fig = |name: &str| r.figure(name);
    let mut b = Vec::new();
    if let Some(first) = traces.first() {
        let run = first.run;
        b.push(Block::Heading(
            2,
            format!("Run {run}: trajectories, errors, cost"),
        ));
        let mut rows = Vec::new();
        for t in traces {
            rows.push(vec![
                format!("`{}`", t.id),
                ate_se3_m(t)
                    .map(|v| format!("{v:.9}"))
                    .unwrap_or_else(|| "—".into()),
                t.len().to_string(),
                t.failure.clone().unwrap_or_else(|| "—".into()),
            ]);
        }
        b.push(Block::Table(
            vec![
                "estimator".into(),
                "ATE position RMSE, SE(3) alignment (m)".into(),
                "frames".into(),
                "failure".into(),
            ],
            rows,
        ));
        let has_tum = dir.join("groundtruth.txt").exists();
        if has_tum {
            b.push(Block::Para(
                "The SE(3) column is what evo reports on the exported TUM files; check one by hand with (run in this folder):".into(),
            ));
            b.push(Block::Code(
                traces
                    .iter()
                    .map(|t| format!("evo_ape tum groundtruth.txt traj_{}.txt -a", t.id))
                    .collect::<Vec<_>>()
                    .join("\n"),
            ));
        }
        for (name, _, _) in figures {
            if name != "nees.svg" {
                b.extend(fig(name));
            }
        }
    } else {
        b.push(Block::Para(
            "No per-frame traces are saved in this folder (`traces/`), so the trajectory, error and cost figures are left out.".into(),
        ));
    }
    b
}

/// The scenario's seeds, every run's derived seeds, the scenario file.
fn scenario_and_seeds(r: &ReportInputs) -> Vec<Block> {
    let (scenario, results, scenario_text) = (r.scenario, r.results, r.scenario_text);
    let mut b = vec![Block::Heading(2, "Scenario and seeds".into())];
    if let Some(sc) = scenario {
        b.push(Block::Para(format!(
            "Scenario seeds: world {}, trajectory {}, IMU {}, cameras {:?}. Every run flies the same world and trajectory; run `k` draws its IMU noise, camera noise and initial-state error from streams derived from these seeds and `k` (`RunSeeds::derive`).",
            sc.seeds.world, sc.seeds.trajectory, sc.seeds.imu, sc.seeds.cameras
        )));
    }
    const MAX_SEED_ROWS: usize = 50;
    let rows: Vec<Vec<String>> = results
        .iter()
        .take(MAX_SEED_ROWS)
        .map(|r| {
            vec![
                r.run.to_string(),
                r.seeds.sim.imu.to_string(),
                format!("{:?}", r.seeds.sim.cameras),
                r.seeds.init.to_string(),
            ]
        })
        .collect();
    b.push(Block::Table(
        vec![
            "run".into(),
            "IMU seed".into(),
            "camera seeds".into(),
            "initial-error seed".into(),
        ],
        rows,
    ));
    if results.len() > MAX_SEED_ROWS {
        b.push(Block::Para(format!(
            "(first {MAX_SEED_ROWS} of {} runs; every run's seeds are in its `runs/run_<k>.json`)",
            results.len()
        )));
    }
    if let Some(text) = scenario_text {
        b.push(Block::Para("The scenario as run (`scenario.toml`):".into()));
        b.push(Block::Code(text.to_string()));
    }
    b
}

/// The commands that recompute the results and redraw the report.
fn reproduce(r: &ReportInputs) -> Vec<Block> {
    let (dir, provenance) = (r.dir, r.provenance);
    let mut b = vec![Block::Heading(2, "Reproduce".into())];
    if let Some(p) = provenance {
        b.push(Block::Para(format!(
            "Recompute the results and this report ({}):",
            p.kind
        )));
        b.push(Block::Code(p.command.clone()));
    }
    b.push(Block::Para(
        "Redraw this report from the saved results only:".into(),
    ));
    b.push(Block::Code(format!(
        "testbed report {}",
        shell_quote(&dir.display().to_string())
    )));
    b
}

/// SE(3)-aligned position ATE RMSE of a trace (what `evo_ape tum gt est -a` reports).
pub fn ate_se3_m(t: &TraceData) -> Option<f64> {
    let m = metrics::associate(&t.estimate, &t.truth, metrics::DEFAULT_MAX_DT_NS).ok()?;
    let a = metrics::ate(
        &m,
        &metrics::AlignConfig {
            method: metrics::Alignment::Se3,
            align_first_s: None,
        },
    )
    .ok()?;
    Some(a.position_m.rmse)
}

fn f3(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3}")
    } else {
        "—".into()
    }
}

fn pm(mean: f64, std: f64, runs: usize) -> String {
    if runs > 1 {
        format!("{} ± {}", f3(mean), f3(std))
    } else {
        f3(mean)
    }
}

/// `0–19` style compression of sorted run indices.
pub fn run_ranges(runs: &[u64]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < runs.len() {
        let mut j = i;
        while j + 1 < runs.len() && runs[j + 1] == runs[j] + 1 {
            j += 1;
        }
        parts.push(if j > i {
            format!("{}–{}", runs[i], runs[j])
        } else {
            runs[i].to_string()
        });
        i = j + 1;
    }
    parts.join(", ")
}
