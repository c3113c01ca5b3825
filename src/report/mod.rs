//! Reports: `report.md` and a self-contained `report.html` (figures inline as
//! SVG) written next to `summary.json`, redrawn from the saved results alone
//! (`testbed report DIR`).
//!
//! What a report is made of, all inside the output folder:
//!
//! * `runs/run_<k>.json` — every run's [`RunResult`] (the Table I analogue and
//!   the Monte-Carlo NEES come from these);
//! * `traces/run_<k>_<id>.csv` — the per-frame traces of one run (the lowest
//!   run index that has them: run 0 of a sweep, the run of `testbed run`); see
//!   [`trace`] for the columns;
//! * `scenario.toml` — the scenario as run; `provenance.json` — the command
//!   that made the results ([`Provenance`]).
//!
//! The figures (`figures/*.svg`): trajectory top view and height over time
//! (keyframes and accepted loop closures marked), per-estimator position and
//! orientation error with ±3σ, Monte-Carlo NEES with the 95% χ² band, and the
//! per-image cost over time and against the number of keyframes broken down
//! by component (the paper's Fig. 4). Everything is a deterministic function
//! of the saved files: regenerating a report gives the same bytes.

pub mod doc;
pub mod plot;
pub mod trace;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use plotters::style::RGBColor;
use serde::{Deserialize, Serialize};

use crate::io::{write_atomic, write_json_atomic};
use crate::metrics;
use crate::runner::{NEES_WARMUP_S, RunResult};
use crate::summary::{self, Summary};
use doc::Block;
use plot::{Figure, Mark, Panel, Series, estimator_color};
use trace::TraceData;

/// File name of the Markdown report.
pub const REPORT_MD: &str = "report.md";
/// File name of the HTML report.
pub const REPORT_HTML: &str = "report.html";
/// Folder of the figures, relative to the output folder.
pub const FIGURES_DIR: &str = "figures";
/// File name of the provenance record.
pub const PROVENANCE_JSON: &str = "provenance.json";

/// The paper's Table I (RMSE position, metres, 10 runs of the Vicon loops
/// dataset): `(estimator id, the paper's name, monocular, stereo)`. VINS-Mono
/// sits beside `exact_keyframes`: it is the paper's example of treating
/// keyframe poses as perfect.
pub const PAPER_TABLE_I: [(&str, &str, Option<f64>, Option<f64>); 4] = [
    ("msckf", "MSCKF", Some(1.626), Some(1.555)),
    (
        "full_loops",
        "MSCKF w. Full Loops",
        Some(0.113),
        Some(0.093),
    ),
    ("schmidt", "Schmidt-MSCKF", Some(0.122), Some(0.172)),
    ("exact_keyframes", "VINS-Mono", Some(0.527), None),
];

/// How the results of an output folder were made.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Provenance {
    /// `run`, `montecarlo` or `aggregate`.
    pub kind: String,
    /// The command line that recomputes the results (and writes this report).
    pub command: String,
}

/// Writes `provenance.json` into `out`.
pub fn write_provenance(out: &Path, p: &Provenance) -> anyhow::Result<()> {
    write_json_atomic(&out.join(PROVENANCE_JSON), p)
}

/// Reads `provenance.json` from `dir` (`None` when absent or unreadable).
pub fn read_provenance(dir: &Path) -> Option<Provenance> {
    let text = std::fs::read_to_string(dir.join(PROVENANCE_JSON)).ok()?;
    serde_json::from_str(&text).ok()
}

/// The files a report consists of.
#[derive(Clone, Debug)]
pub struct ReportFiles {
    /// `report.md`.
    pub markdown: PathBuf,
    /// `report.html`.
    pub html: PathBuf,
    /// Every figure the report shows (`figures/*.svg`).
    pub figures: Vec<PathBuf>,
}

/// Quotes one command-line argument for a POSIX shell when it needs it.
pub fn shell_quote(arg: &str) -> String {
    if !arg.is_empty()
        && arg
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=,:+@%".contains(c))
    {
        arg.to_string()
    } else {
        format!("'{}'", arg.replace('\'', "'\\''"))
    }
}

/// Joins arguments into a shell command line.
pub fn command_line(args: &[String]) -> String {
    args.iter()
        .map(|a| shell_quote(a))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Regenerates the report of an output folder from its saved results
/// (`runs/`, `traces/`, `scenario.toml`, `provenance.json`).
pub fn write_report(dir: &Path) -> anyhow::Result<ReportFiles> {
    let loaded = crate::commands::read_results_dir(dir, false)?;
    if loaded.results.is_empty() {
        anyhow::bail!(
            "{}: no run results (runs/run_*.json) to report on",
            dir.display()
        );
    }
    write_report_for(dir, &loaded.results)
}

/// Writes the report of `dir` for these run results (the traces, scenario and
/// provenance are read from `dir`).
pub fn write_report_for(dir: &Path, results: &[RunResult]) -> anyhow::Result<ReportFiles> {
    let mut results: Vec<RunResult> = results.to_vec();
    results.sort_by_key(|r| r.run);
    let summary = summary::summarize(&results);
    let ids: Vec<String> = summary_ids(&summary);
    let traces = find_traces(dir, &results, &ids)?;
    let scenario_text = std::fs::read_to_string(dir.join("scenario.toml")).ok();
    let scenario = scenario_text
        .as_deref()
        .and_then(|t| crate::scenario::Scenario::from_toml_str(t, "scenario.toml").ok());
    let provenance = read_provenance(dir);

    let mut figures: Vec<(String, String, Figure)> = Vec::new();
    if !traces.is_empty() {
        let run = traces[0].run;
        figures.push((
            "trajectory_top.svg".into(),
            format!("Run {run}: top view of the truth and every estimate, with keyframes (dots) and accepted loop closures (crosses)."),
            trajectory_top(&traces),
        ));
        figures.push((
            "trajectory_height.svg".into(),
            format!("Run {run}: height over time, keyframes and loop closures marked."),
            trajectory_height(&traces),
        ));
        for t in &traces {
            figures.push((
                format!("error_{}.svg", t.id),
                format!(
                    "Run {run}, `{}`: position and orientation error (unaligned, filter error convention) with the filter's ±3σ bounds.",
                    t.id
                ),
                error_figure(t),
            ));
        }
        figures.push((
            "cost_time.svg".into(),
            format!("Run {run}: per-image cost over time by component, and the total per estimator (the analogue of the paper's Fig. 4)."),
            cost_time(&traces),
        ));
        if let Some(f) = cost_keyframes(&traces) {
            figures.push((
                "cost_keyframes.svg".into(),
                format!("Run {run}: per-image cost against the number of keyframes by component (mean over the frames with that many keyframes)."),
                f,
            ));
        }
    }
    figures.push((
        "nees.svg".into(),
        format!(
            "Monte-Carlo average NEES over {} run(s) (3 DoF each) with the two-sided 95% χ² band of that average.",
            summary.runs
        ),
        nees_figure(&results, &ids),
    ));

    let fig_dir = dir.join(FIGURES_DIR);
    std::fs::create_dir_all(&fig_dir)
        .with_context(|| format!("{}: cannot create", fig_dir.display()))?;
    let mut rendered: BTreeMap<String, (String, String)> = BTreeMap::new();
    let mut paths = Vec::new();
    for (name, caption, fig) in &figures {
        let svg = plot::render_svg(fig)
            .map_err(|e| anyhow::anyhow!("figure {name}: cannot draw: {e}"))?;
        let path = fig_dir.join(name);
        write_atomic(&path, svg.as_bytes())?;
        paths.push(path);
        rendered.insert(name.clone(), (caption.clone(), svg));
    }
    // Figures of an earlier report that this one no longer shows.
    if let Ok(entries) = std::fs::read_dir(&fig_dir) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.ends_with(".svg") && !rendered.contains_key(&name) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }

    let blocks = build_blocks(
        dir,
        &summary,
        &results,
        &traces,
        &figures,
        &rendered,
        scenario.as_ref(),
        scenario_text.as_deref(),
        provenance.as_ref(),
    );
    let title = format!("Schmidt-MSCKF test bed report: {}", summary.scenario);
    let md = format!("# {title}\n\n{}", doc::to_markdown(&blocks));
    let mut html_blocks = vec![Block::Heading(1, title.clone())];
    html_blocks.extend(blocks);
    let html = doc::to_html(&title, &html_blocks);
    let markdown = dir.join(REPORT_MD);
    let html_path = dir.join(REPORT_HTML);
    write_atomic(&markdown, md.as_bytes())?;
    write_atomic(&html_path, html.as_bytes())?;
    Ok(ReportFiles {
        markdown,
        html: html_path,
        figures: paths,
    })
}

/// Estimator ids in the paper's order, then any others.
fn summary_ids(s: &Summary) -> Vec<String> {
    let order = ["msckf", "full_loops", "schmidt", "exact_keyframes"];
    let mut ids: Vec<String> = order
        .iter()
        .filter(|id| s.estimators.contains_key(**id))
        .map(|s| s.to_string())
        .collect();
    ids.extend(
        s.estimators
            .keys()
            .filter(|k| !order.contains(&k.as_str()))
            .cloned(),
    );
    ids
}

/// The traces of the lowest run index that has any.
fn find_traces(
    dir: &Path,
    results: &[RunResult],
    ids: &[String],
) -> anyhow::Result<Vec<TraceData>> {
    for r in results {
        let mut found = Vec::new();
        for id in ids {
            if let Some(t) = trace::read_trace(dir, r.run, id)? {
                found.push(t);
            }
        }
        if !found.is_empty() {
            return Ok(found);
        }
    }
    Ok(Vec::new())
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

fn t0_s(traces: &[TraceData]) -> f64 {
    traces
        .iter()
        .filter_map(|t| t.truth.first())
        .map(|p| p.t_ns)
        .min()
        .map(|t| t as f64 * 1e-9)
        .unwrap_or(0.0)
}

fn trajectory_top(traces: &[TraceData]) -> Figure {
    let mut series = vec![Series::new(
        Some("truth"),
        estimator_color("truth"),
        Mark::Line(2),
        traces[0]
            .truth
            .iter()
            .map(|p| (p.p_imu_in_world.x, p.p_imu_in_world.y))
            .collect(),
    )];
    for t in traces {
        series.push(Series::new(
            Some(&t.id),
            estimator_color(&t.id),
            Mark::Line(1),
            t.estimate
                .iter()
                .map(|p| (p.p_imu_in_world.x, p.p_imu_in_world.y))
                .collect(),
        ));
    }
    for t in traces {
        push_markers(&mut series, t, |_, p| (p.x, p.y));
    }
    Figure {
        panels: vec![Panel {
            title: "Top view".into(),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            equal_aspect: true,
            series,
            ..Default::default()
        }],
        cols: 1,
        panel_size: (900, 720),
    }
}

/// Keyframe dots and loop-closure crosses of one trace, projected by `f(t_s, position)`.
fn push_markers(
    series: &mut Vec<Series>,
    t: &TraceData,
    f: impl Fn(f64, &nalgebra::Vector3<f64>) -> (f64, f64),
) {
    let color = estimator_color(&t.id);
    if !t.keyframes.is_empty() {
        series.push(Series::new(
            Some(&format!("{} keyframes", t.id)),
            color,
            Mark::Dots,
            t.keyframes
                .iter()
                .map(|(ts, p)| f(*ts as f64 * 1e-9, p))
                .collect(),
        ));
    }
    let loops: Vec<(f64, f64)> = (0..t.len())
        .filter(|&i| t.loop_keyframe[i].is_some())
        .map(|i| {
            let e = &t.estimate[i];
            f(e.t_ns as f64 * 1e-9, &e.p_imu_in_world)
        })
        .collect();
    if !loops.is_empty() {
        series.push(Series::new(
            Some(&format!("{} loop closures", t.id)),
            color,
            Mark::Crosses,
            loops,
        ));
    }
}

fn trajectory_height(traces: &[TraceData]) -> Figure {
    let t0 = t0_s(traces);
    let mut series = vec![Series::new(
        Some("truth"),
        estimator_color("truth"),
        Mark::Line(2),
        traces[0]
            .truth
            .iter()
            .map(|p| (p.t_ns as f64 * 1e-9 - t0, p.p_imu_in_world.z))
            .collect(),
    )];
    for t in traces {
        series.push(Series::new(
            Some(&t.id),
            estimator_color(&t.id),
            Mark::Line(1),
            t.estimate
                .iter()
                .map(|p| (p.t_ns as f64 * 1e-9 - t0, p.p_imu_in_world.z))
                .collect(),
        ));
    }
    for t in traces {
        push_markers(&mut series, t, |ts, p| (ts - t0, p.z));
    }
    Figure {
        panels: vec![Panel {
            title: "Height over time".into(),
            x_label: "time (s)".into(),
            y_label: "z (m)".into(),
            series,
            ..Default::default()
        }],
        cols: 1,
        panel_size: (1000, 380),
    }
}

fn error_figure(t: &TraceData) -> Figure {
    let t0 = t.truth.first().map(|p| p.t_ns as f64 * 1e-9).unwrap_or(0.0);
    let n = t.len();
    let mut err: Vec<[f64; 6]> = Vec::with_capacity(n);
    for i in 0..n {
        let (d_theta, d_p) = metrics::pose_error(&t.estimate[i], &t.truth[i]);
        err.push([d_theta.x, d_theta.y, d_theta.z, d_p.x, d_p.y, d_p.z]);
    }
    let names = ["δθx", "δθy", "δθz", "δpx", "δpy", "δpz"];
    let color = estimator_color(&t.id);
    let bound = RGBColor(90, 90, 90);
    let mut panels = Vec::new();
    // Position first (row 1), orientation (row 2), as OpenVINS' error plots.
    for k in [3, 4, 5, 0, 1, 2] {
        let scale = if k < 3 {
            180.0 / std::f64::consts::PI
        } else {
            1.0
        };
        let time = |i: usize| t.estimate[i].t_ns as f64 * 1e-9 - t0;
        panels.push(Panel {
            title: format!("{} {}", t.id, names[k]),
            x_label: "time (s)".into(),
            y_label: if k < 3 {
                "error (deg)".into()
            } else {
                "error (m)".into()
            },
            series: vec![
                Series::new(
                    Some("error"),
                    color,
                    Mark::Line(1),
                    (0..n).map(|i| (time(i), err[i][k] * scale)).collect(),
                ),
                Series::new(
                    Some("±3σ"),
                    bound,
                    Mark::Faint,
                    (0..n)
                        .map(|i| (time(i), 3.0 * t.sigma[i][k] * scale))
                        .collect(),
                ),
                Series::new(
                    None,
                    bound,
                    Mark::Faint,
                    (0..n)
                        .map(|i| (time(i), -3.0 * t.sigma[i][k] * scale))
                        .collect(),
                ),
            ],
            ..Default::default()
        });
    }
    Figure {
        panels,
        cols: 3,
        panel_size: (420, 280),
    }
}

/// Bin-averages `(x, [components])` rows into at most `max_bins` bins of
/// consecutive frames.
fn bin_rows(rows: &[(f64, [f64; 5])], max_bins: usize) -> Vec<(f64, [f64; 5])> {
    if rows.is_empty() {
        return Vec::new();
    }
    let per = rows.len().div_ceil(max_bins.max(1));
    rows.chunks(per)
        .map(|c| {
            let n = c.len() as f64;
            let x = c.iter().map(|r| r.0).sum::<f64>() / n;
            let v = std::array::from_fn(|k| c.iter().map(|r| r.1[k]).sum::<f64>() / n);
            (x, v)
        })
        .collect()
}

const COMPONENTS: [&str; 5] = [
    "propagation",
    "update",
    "keyframe insertion",
    "loop detection",
    "total",
];

fn timing_rows(t: &TraceData, x: impl Fn(usize) -> f64) -> Vec<(f64, [f64; 5])> {
    (0..t.len())
        .map(|i| {
            let m = &t.timing[i];
            (
                x(i),
                [
                    m.propagation_ms,
                    m.update_ms,
                    m.keyframe_ms,
                    m.loop_ms,
                    m.total_ms,
                ],
            )
        })
        .collect()
}

fn component_panel(title: String, x_label: &str, rows: &[(f64, [f64; 5])]) -> Panel {
    Panel {
        title,
        x_label: x_label.into(),
        y_label: "cost per image (ms)".into(),
        series: (0..5)
            .map(|k| {
                Series::new(
                    Some(COMPONENTS[k]),
                    plot::COMPONENT_COLORS[k],
                    Mark::Line(if k == 4 { 2 } else { 1 }),
                    rows.iter().map(|r| (r.0, r.1[k])).collect(),
                )
            })
            .collect(),
        ..Default::default()
    }
}

/// Bins used for the cost-over-time curves (each point is the mean of a bin of frames).
const COST_BINS: usize = 600;

fn cost_time(traces: &[TraceData]) -> Figure {
    let t0 = t0_s(traces);
    let mut panels = Vec::new();
    let mut totals = Vec::new();
    for t in traces {
        let rows = bin_rows(
            &timing_rows(t, |i| t.estimate[i].t_ns as f64 * 1e-9 - t0),
            COST_BINS,
        );
        panels.push(component_panel(
            format!("{}: cost by component (bin means)", t.id),
            "time (s)",
            &rows,
        ));
        totals.push(Series::new(
            Some(&t.id),
            estimator_color(&t.id),
            Mark::Line(1),
            rows.iter().map(|r| (r.0, r.1[4])).collect(),
        ));
    }
    panels.push(Panel {
        title: "Total cost per image".into(),
        x_label: "time (s)".into(),
        y_label: "cost per image (ms)".into(),
        series: totals,
        ..Default::default()
    });
    Figure {
        panels,
        cols: 1,
        panel_size: (1000, 300),
    }
}

/// Mean of each component over the frames with the same number of keyframes.
fn by_keyframes(t: &TraceData) -> Vec<(f64, [f64; 5])> {
    let mut acc: BTreeMap<usize, ([f64; 5], usize)> = BTreeMap::new();
    for (i, r) in timing_rows(t, |i| i as f64).into_iter().enumerate() {
        let e = acc.entry(t.num_keyframes[i]).or_insert(([0.0; 5], 0));
        for k in 0..5 {
            e.0[k] += r.1[k];
        }
        e.1 += 1;
    }
    acc.into_iter()
        .map(|(n, (s, c))| (n as f64, s.map(|v| v / c as f64)))
        .collect()
}

fn cost_keyframes(traces: &[TraceData]) -> Option<Figure> {
    let with_kf: Vec<&TraceData> = traces
        .iter()
        .filter(|t| t.num_keyframes.iter().any(|&n| n > 0))
        .collect();
    if with_kf.is_empty() {
        return None;
    }
    let mut panels = Vec::new();
    let mut totals = Vec::new();
    for t in &with_kf {
        let rows = by_keyframes(t);
        panels.push(component_panel(
            format!("{}: cost by component", t.id),
            "number of keyframes",
            &rows,
        ));
        totals.push(Series::new(
            Some(&t.id),
            estimator_color(&t.id),
            Mark::Line(1),
            rows.iter().map(|r| (r.0, r.1[4])).collect(),
        ));
    }
    panels.push(Panel {
        title: "Total cost per image".into(),
        x_label: "number of keyframes".into(),
        y_label: "cost per image (ms)".into(),
        series: totals,
        ..Default::default()
    });
    Some(Figure {
        panels,
        cols: 1,
        panel_size: (1000, 300),
    })
}

/// Monte-Carlo average NEES series of one estimator over its non-diverged runs:
/// `(t_s, position, orientation, runs)`.
pub fn mc_nees(results: &[RunResult], id: &str) -> (Vec<f64>, Vec<f64>, Vec<f64>, usize) {
    let ok: Vec<&crate::runner::RunMetrics> = results
        .iter()
        .filter_map(|r| r.estimators.iter().find(|(i, _)| i == id).map(|(_, m)| m))
        .filter(|m| !m.diverged)
        .collect();
    let (t, pos, ori) = summary::mc_nees(&ok);
    (t, pos, ori, ok.len())
}

fn nees_figure(results: &[RunResult], ids: &[String]) -> Figure {
    let runs = results.len();
    let band = metrics::nees_band(runs.max(1), 3, 0.95)
        .map(|b| [b.lower, b.upper])
        .unwrap_or([f64::NAN, f64::NAN]);
    let t0 = results
        .iter()
        .flat_map(|r| r.estimators.iter())
        .filter_map(|(_, m)| m.t_s.first().copied())
        .fold(f64::INFINITY, f64::min);
    let mut panels = Vec::new();
    for (which, name) in [(0, "position"), (1, "orientation")] {
        let mut series = Vec::new();
        let mut x_max: f64 = 0.0;
        for id in ids {
            let (t, pos, ori, _) = mc_nees(results, id);
            let v = if which == 0 { pos } else { ori };
            let pts: Vec<(f64, f64)> = t.iter().zip(&v).map(|(t, v)| (t - t0, *v)).collect();
            x_max = x_max.max(pts.last().map(|p| p.0).unwrap_or(0.0));
            series.push(Series::new(
                Some(id),
                estimator_color(id),
                Mark::Line(1),
                pts,
            ));
        }
        series.push(Series::new(
            Some("expected (3)"),
            RGBColor(0, 0, 0),
            Mark::Faint,
            vec![(0.0, 3.0), (x_max, 3.0)],
        ));
        let bands = if band.iter().all(|b| b.is_finite() && *b > 0.0) {
            vec![(band, RGBColor(44, 160, 44))]
        } else {
            Vec::new()
        };
        panels.push(Panel {
            title: format!(
                "{name} NEES, {runs} run(s); band [{:.2}, {:.2}]",
                band[0], band[1]
            ),
            x_label: "time (s)".into(),
            y_label: "average NEES (log)".into(),
            log_y: true,
            bands,
            series,
            ..Default::default()
        });
    }
    Figure {
        panels,
        cols: 1,
        panel_size: (1000, 340),
    }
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

#[allow(clippy::too_many_arguments)]
fn build_blocks(
    dir: &Path,
    s: &Summary,
    results: &[RunResult],
    traces: &[TraceData],
    figures: &[(String, String, Figure)],
    rendered: &BTreeMap<String, (String, String)>,
    scenario: Option<&crate::scenario::Scenario>,
    scenario_text: Option<&str>,
    provenance: Option<&Provenance>,
) -> Vec<Block> {
    let ids = summary_ids(s);
    let mut b = Vec::new();
    let cameras = scenario.map(|sc| sc.cameras.len());
    let camera_word = match cameras {
        Some(1) => "monocular".to_string(),
        Some(2) => "stereo".to_string(),
        Some(n) => format!("{n} cameras"),
        None => "camera".to_string(),
    };
    b.push(Block::Para(format!(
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
    )));

    // Table I analogue.
    b.push(Block::Heading(2, "Accuracy (the paper's Table I)".into()));
    let paper = |id: &str| PAPER_TABLE_I.iter().find(|p| p.0 == id);
    let mut rows = Vec::new();
    for id in &ids {
        let e = &s.estimators[id];
        let ok_runs = s.runs - e.diverged_runs;
        let p = paper(id);
        rows.push(vec![
            format!("`{id}`"),
            pm(e.rmse_pos_m, e.rmse_pos_std_m, ok_runs),
            pm(e.rmse_ori_deg, e.rmse_ori_std_deg, ok_runs),
            f3(e.final_pos_err_m),
            format!("{:.3}", e.drift_pct),
            format!("{:.1}", e.loop_closures),
            format!("{:.1}", e.keyframes),
            format!("{}/{}", e.diverged_runs, s.runs),
            p.map(|p| p.1.to_string()).unwrap_or_default(),
            p.and_then(|p| p.2).map(f3).unwrap_or_else(|| "—".into()),
            p.and_then(|p| p.3).map(f3).unwrap_or_else(|| "—".into()),
        ]);
    }
    b.push(Block::Table(
        vec![
            "estimator".into(),
            "RMSE position (m)".into(),
            "RMSE orientation (°)".into(),
            "final error (m)".into(),
            "drift (%)".into(),
            "loop-closure frames".into(),
            "keyframes".into(),
            "diverged".into(),
            "paper".into(),
            "paper mono (m)".into(),
            "paper stereo (m)".into(),
        ],
        rows,
    ));
    b.push(Block::Para(format!(
        "Ours: mean ± standard deviation over the runs that did not diverge, after `{}` (position + yaw) alignment of the whole run, on simulated data with exact truth; loop closures = frames whose update used keyframe observations. Paper: Table I of Geneva et al., ICRA 2019 — RMSE position averaged over 10 runs of the real **Vicon loops** dataset (about 13 min of hand-held loops, keyframes every 2 s), aligned on the first two minutes. The numbers compare in spirit only, and best with the `vicon_loops` scenario; this scenario is {}, so the **{}** column is the one to read. VINS-Mono (monocular only) stands beside `exact_keyframes`: the paper's example of treating keyframe poses as perfect.",
        s.alignment,
        camera_word,
        if cameras == Some(1) { "paper mono" } else { "paper stereo" }
    )));

    // Consistency.
    b.push(Block::Heading(2, "Consistency (NEES)".into()));
    let mut rows = Vec::new();
    for id in &ids {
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
        ]);
    }
    b.push(Block::Table(
        vec![
            "estimator".into(),
            "NEES position".into(),
            "NEES orientation".into(),
            "95% band".into(),
            "inside".into(),
        ],
        rows,
    ));
    b.push(Block::Para(format!(
        "Monte-Carlo average NEES (3 DoF, expected 3), averaged over time after the first {NEES_WARMUP_S:.0} s; the band is the two-sided 95% χ² interval of the average over {} run(s).{}",
        s.runs,
        if s.runs == 1 {
            " A single run's band is wide: run `testbed montecarlo` for a real consistency check."
        } else {
            ""
        }
    )));
    let fig = |name: &str| -> Option<Block> {
        rendered.get(name).map(|(caption, svg)| Block::Figure {
            path: format!("{FIGURES_DIR}/{name}"),
            caption: caption.clone(),
            svg: svg.clone(),
        })
    };
    b.extend(fig("nees.svg"));

    // Per-run traces.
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

    // Scenario and seeds.
    b.push(Block::Heading(2, "Scenario and seeds".into()));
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

    // Reproduce.
    b.push(Block::Heading(2, "Reproduce".into()));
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ranges_compress() {
        assert_eq!(run_ranges(&[0, 1, 2, 3, 5, 7, 8]), "0–3, 5, 7–8");
        assert_eq!(run_ranges(&[]), "");
    }

    #[test]
    fn shell_quote_only_when_needed() {
        assert_eq!(shell_quote("out/mc-1"), "out/mc-1");
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
    }
}
