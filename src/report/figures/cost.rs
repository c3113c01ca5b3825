//! The per-image cost figures (the paper's Fig. 4): cost by component over time and
//! against the number of keyframes, from the traces' timing columns.

use std::collections::BTreeMap;

use super::t0_s;
use crate::report::plot::{self, Figure, Mark, Panel, Series, estimator_color};
use crate::report::trace::TraceData;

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

pub(super) fn cost_time(traces: &[TraceData]) -> Figure {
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

pub(super) fn cost_keyframes(traces: &[TraceData]) -> Option<Figure> {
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
