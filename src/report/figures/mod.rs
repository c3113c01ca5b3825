//! The report's figures (`figures/*.svg`), drawn from the saved traces and run results:
//! trajectory top view and height, per-estimator error with ±3σ, per-image cost over
//! time and against the number of keyframes (the paper's Fig. 4), Monte-Carlo NEES.

mod calibration;
mod cost;

use plotters::style::RGBColor;

use super::plot::{Figure, Mark, Panel, Series, estimator_color};
use super::trace::TraceData;
use crate::metrics;
use crate::runner::RunResult;
use crate::summary;
use cost::{cost_keyframes, cost_time};

/// One figure of the report: file name (under `figures/`), caption, figure.
pub(super) type NamedFigure = (String, String, Figure);

/// Every figure of a report, in the order the report shows them: the per-run figures
/// when there are traces (all from the run of the first), then the Monte-Carlo NEES
/// over `runs` runs.
pub(super) fn report_figures(
    traces: &[TraceData],
    results: &[RunResult],
    ids: &[String],
    runs: usize,
) -> Vec<NamedFigure> {
    let mut figures = if traces.is_empty() {
        Vec::new()
    } else {
        run_figures(traces)
    };
    figures.push((
        "nees.svg".into(),
        format!(
            "Monte-Carlo average NEES over {runs} run(s) (3 DoF each) with the two-sided 95% χ² band of that average."
        ),
        nees_figure(results, ids),
    ));
    figures.extend(calibration::calibration_figures(results, ids));
    figures
}

/// The figures of one run's traces (not empty).
fn run_figures(traces: &[TraceData]) -> Vec<NamedFigure> {
    let run = traces[0].run;
    let mut figures: Vec<NamedFigure> = vec![
        (
            "trajectory_top.svg".into(),
            format!(
                "Run {run}: top view of the truth and every estimate, with keyframes (dots) and accepted loop closures (crosses)."
            ),
            trajectory_top(traces),
        ),
        (
            "trajectory_height.svg".into(),
            format!("Run {run}: height over time, keyframes and loop closures marked."),
            trajectory_height(traces),
        ),
    ];
    for t in traces {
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
        cost_time(traces),
    ));
    if let Some(f) = cost_keyframes(traces) {
        figures.push((
            "cost_keyframes.svg".into(),
            format!("Run {run}: per-image cost against the number of keyframes by component (mean over the frames with that many keyframes)."),
            f,
        ));
    }
    figures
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
