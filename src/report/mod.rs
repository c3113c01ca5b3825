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

mod calibration;
pub mod doc;
mod faults;
mod figures;
mod moving;
pub mod platform;
pub mod plot;
mod sections;
pub mod trace;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};

use crate::io::{write_atomic, write_json_atomic};
use crate::runner::RunResult;
use crate::summary::{self, Summary};
use doc::Block;
use figures::NamedFigure;
pub use figures::mc_nees;
use sections::ReportInputs;
pub use sections::{ate_se3_m, run_ranges};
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
    let mut figures = figures::report_figures(&traces, &results, &ids, summary.runs);
    figures.extend(platform::platform_figures(dir));
    let (rendered, paths) = write_figures(dir, &figures)?;
    let blocks = sections::build_blocks(&ReportInputs {
        dir,
        summary: &summary,
        ids: &ids,
        results: &results,
        traces: &traces,
        figures: &figures,
        rendered: &rendered,
        scenario: scenario.as_ref(),
        scenario_text: scenario_text.as_deref(),
        provenance: provenance.as_ref(),
    });
    let (markdown, html) = write_documents(dir, &summary.scenario, blocks)?;
    Ok(ReportFiles {
        markdown,
        html,
        figures: paths,
    })
}

/// Figure file name → (caption, SVG).
type RenderedFigures = BTreeMap<String, (String, String)>;

/// Draws every figure into `dir/figures/` and removes the figures of an earlier report
/// that this one no longer shows: the drawn figures, and their paths.
fn write_figures(
    dir: &Path,
    figures: &[NamedFigure],
) -> anyhow::Result<(RenderedFigures, Vec<PathBuf>)> {
    let fig_dir = dir.join(FIGURES_DIR);
    std::fs::create_dir_all(&fig_dir)
        .with_context(|| format!("{}: cannot create", fig_dir.display()))?;
    let mut rendered: RenderedFigures = BTreeMap::new();
    let mut paths = Vec::new();
    for (name, caption, fig) in figures {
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
    Ok((rendered, paths))
}

/// Writes `report.md` and `report.html` (titled after the scenario) from the blocks:
/// their paths.
fn write_documents(
    dir: &Path,
    scenario: &str,
    blocks: Vec<Block>,
) -> anyhow::Result<(PathBuf, PathBuf)> {
    let title = format!("Schmidt-MSCKF test bed report: {scenario}");
    let md = format!("# {title}\n\n{}", doc::to_markdown(&blocks));
    let mut html_blocks = vec![Block::Heading(1, title.clone())];
    html_blocks.extend(blocks);
    let html = doc::to_html(&title, &html_blocks);
    let markdown = dir.join(REPORT_MD);
    let html_path = dir.join(REPORT_HTML);
    write_atomic(&markdown, md.as_bytes())?;
    write_atomic(&html_path, html.as_bytes())?;
    Ok((markdown, html_path))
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
